"""The DEM engine: the only part of warpdem that launches Warp kernels.

``build(scene, device)`` finalises a :class:`~warpdem.scene.Scene` into a :class:`Model` and a
:class:`State`; :class:`Solver` advances them; :class:`Simulation` bundles the three.
"""

import warp as _wp

# no init banner or per-module load lines on stdout (the CLI's JSON output stays clean)
_wp.config.quiet = True
_wp.config.log_level = max(_wp.config.log_level, _wp.LOG_WARNING)

from warpdem.engine.builder import TimeStepWarning, build  # noqa: E402
from warpdem.engine.model import Model, State  # noqa: E402
from warpdem.engine.solver import (  # noqa: E402
    Diagnostics,
    Simulation,
    Solver,
    default_device,
    set_default_device,
)

__all__ = [
    "build",
    "Model",
    "State",
    "Solver",
    "Simulation",
    "Diagnostics",
    "TimeStepWarning",
    "default_device",
    "set_default_device",
]
