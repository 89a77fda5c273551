"""Errors that warpdem raises on purpose: each names the field (or file, step, body), the value and
what is allowed, so the CLI can print it without a traceback."""

from __future__ import annotations

__all__ = [
    "WarpDemError",
    "SceneError",
    "SimulationError",
    "InputError",
    "RunsFailedError",
    "error_object",
    "did_you_mean",
]


class WarpDemError(Exception):
    """Base class of every error warpdem raises deliberately."""

    exit_code = 2
    """The ``warpdem`` command's exit status for this error (2: the input is wrong)."""

    def details(self) -> dict:
        """Machine-readable fields of the error beyond its message (``--json``)."""
        return {}


def did_you_mean(value, known) -> str:
    """``"; did you mean 'x'?"`` for the known name closest to ``value``, or ``""``."""
    import difflib

    close = difflib.get_close_matches(str(value), [str(k) for k in known], n=1, cutoff=0.75)
    return f"; did you mean {close[0]!r}?" if close else ""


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


class RunsFailedError(WarpDemError, RuntimeError):
    """Some of the simulations a verdict needs failed: no verdict is given. ``failures``: one dict
    per failed run (``test``, ``conditions``, ``seed``, ``key``, ``error``); ``total``: the runs of
    the batch."""

    exit_code = 3

    def __init__(self, failures: list[dict], total: int, what: str = "the model"):
        self.failures, self.total = list(failures), int(total)
        lines = [
            f"{len(self.failures)} of {total} runs of {what} failed: no verdict "
            "(fix the cause and run again: a changed specification or procedure gives new runs)"
        ]
        for f in self.failures[:10]:
            conds = ", ".join(f"{k} {v:g}" for k, v in f.get("conditions", {}).items())
            lines.append(
                f"  {f.get('test')}{' ' + conds if conds else ''} seed {f.get('seed')}: {f.get('error')}"
            )
        if len(self.failures) > 10:
            lines.append(f"  ... and {len(self.failures) - 10} more")
        super().__init__("\n".join(lines))

    def details(self) -> dict:
        return {"runs_failed": len(self.failures), "runs": self.total, "failed": self.failures}


def error_object(exc: BaseException, command: str | None = None) -> dict:
    """The ``--json`` form of an error: ``{"error": {"type", "message", "exit_code", "command",
    ...details}}`` (:meth:`WarpDemError.details`), printed on stdout instead of the result."""
    code = getattr(exc, "exit_code", 2)
    body = {"type": type(exc).__name__, "message": str(exc), "exit_code": code, "command": command}
    if isinstance(exc, WarpDemError):
        body |= exc.details()
    return {"error": body}
