"""Errors that warpdem raises on purpose: each names the field (or file, step, body), the value and
what is allowed, so the CLI can print it without a traceback."""

from __future__ import annotations

__all__ = ["WarpDemError", "SceneError", "SimulationError", "InputError"]


class WarpDemError(Exception):
    """Base class of every error warpdem raises deliberately."""


class SceneError(WarpDemError, ValueError):
    """A scene field is out of its physical range or inconsistent with the rest of the scene."""

    def __init__(self, field: str, value, allowed: str, hint: str = ""):
        self.field, self.value, self.allowed = field, value, allowed
        msg = f"{field} = {value!r} is not allowed: {allowed}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


class InputError(WarpDemError, ValueError):
    """A file (CSV, USD, image, ...) cannot be read or holds an invalid value."""


class SimulationError(WarpDemError, RuntimeError):
    """A run blew up (NaN, runaway overlap, buffer overflow): names the step, the time and the body."""

    def __init__(self, what: str, step: int, time: float, body: int | None = None, detail: str = ""):
        self.what, self.step, self.time, self.body = what, step, time, body
        where = f"at step {step} (t = {time:.6g} s)"
        if body is not None and body >= 0:
            where += f", body {body}"
        msg = f"{what} {where}"
        if detail:
            msg += f": {detail}"
        super().__init__(msg)
