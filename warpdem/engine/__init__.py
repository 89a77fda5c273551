"""The DEM engine: the only part of warpdem that launches Warp kernels.

``build(scene, device)`` finalises a :class:`~warpdem.scene.Scene` into a :class:`Model` and a
:class:`State`; :class:`Solver` advances them; :class:`Simulation` bundles the three.
"""

from warpdem.engine.builder import TimeStepWarning, build
from warpdem.engine.model import Model, State
from warpdem.engine.solver import Diagnostics, Simulation, Solver

__all__ = ["build", "Model", "State", "Solver", "Simulation", "Diagnostics", "TimeStepWarning"]
