"""warpdem: a discrete element method simulator and calibration workbench on NVIDIA Warp.

The data flow runs one way: a :class:`~warpdem.scene.Scene` (plain, validated Python objects in SI
units) is finalised by :func:`warpdem.engine.build` into device arrays (a :class:`~warpdem.engine.Model`
and a :class:`~warpdem.engine.State`), advanced by :class:`warpdem.engine.Solver` (or both at once:
:class:`warpdem.engine.Simulation`), and its frames are measured and fed to the studies.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
