"""The DEM engine: the only part of warpdem that launches Warp kernels.

``build(scene, device)`` finalises a :class:`~warpdem.scene.Scene` into a :class:`Model` and a
:class:`State`; :class:`Solver` advances them; :class:`Simulation` bundles the three.
"""

import warp as _wp

_wp.config.quiet = True  # no banner or per-module load lines on stdout (CLI JSON stays clean)

from warpdem.engine.builder import TimeStepWarning, build  # noqa: E402
from warpdem.engine.model import Model, State  # noqa: E402
from warpdem.engine.solver import Diagnostics, Simulation, Solver  # noqa: E402

__all__ = ["build", "Model", "State", "Solver", "Simulation", "Diagnostics", "TimeStepWarning"]
