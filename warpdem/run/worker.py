"""The worker side of :mod:`warpdem.run.executors`: what a worker process (local pool, Dask
worker, or this process) does with one run: import the procedure (by its string:
:func:`warpdem.procedures.registry.resolve_procedure`), call it in a run folder, catch
its errors and warnings, and report the outcome as plain data (``ok``, ``result`` as JSON text or
``error`` and ``traceback``, times, host). Nothing here touches the run cache.
"""

from __future__ import annotations

import copy
import json
import os
import socket
import tempfile
import time
import traceback
import warnings
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

__all__ = [
    "execute",
    "execute_shipped",
    "execute_batched",
    "pool_worker_init",
    "init_warp",
    "cuda_driver_loadable",
    "CUDA_DRIVER_WARNING",
]

CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"
"""What Warp's native library prints on stderr when it initialises on a machine without the
NVIDIA driver (``Warp CUDA warning: ... GPU execution will not be available.``)."""


def cuda_driver_loadable() -> bool:
    """Whether the NVIDIA CUDA driver library loads here, as Warp looks for it (``libcuda.so``,
    else ``libcuda.so.1``; ``nvcuda.dll`` on Windows): where it does not, Warp's initialisation
    prints :data:`CUDA_DRIVER_WARNING`."""
    import ctypes

    names = ("nvcuda.dll",) if os.name == "nt" else ("libcuda.so", "libcuda.so.1")
    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def init_warp(*, quiet_driver_warning: bool) -> str:
    """Initialise Warp in this process (no banner: its log level at least warnings, as
    :mod:`warpdem.engine` sets it) and return what its native library printed on stderr.

    Warp prints its CUDA-driver warning from C (``fprintf(stderr, ...)``) whatever its settings
    (``warp.config.log_level``, the deprecated ``warp.config.quiet``, govern its Python-side
    messages only), so with ``quiet_driver_warning`` the process's stderr (file descriptor 2) is
    caught while ``wp.init()`` runs and given back after it, less the lines of that warning:
    every other line Warp prints reaches stderr as before."""
    import sys

    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    if not quiet_driver_warning:
        wp.init()
        return ""
    try:
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):
        pass
    saved = os.dup(2)
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 2)
        try:
            wp.init()
        finally:
            try:
                sys.stderr.flush()  # what Python wrote meanwhile goes through the same descriptor
            except (AttributeError, OSError, ValueError):
                pass
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            text = caught.read().decode("utf-8", errors="replace")
    rest = "".join(ln for ln in text.splitlines(keepends=True) if CUDA_DRIVER_WARNING not in ln)
    if rest:
        os.write(2, rest.encode("utf-8"))
    return text


def pool_worker_init() -> None:
    """The initializer of a local pool's worker processes: where the CUDA driver is missing,
    Warp is initialised with its driver warning left out (every worker would print it, twice a
    batch with two workers; the driving process says once what it means for runs on a GPU,
    :func:`warpdem.run.backends.report_device`). Where the driver loads, Warp prints no such line
    and nothing is done (Warp is imported when a run needs it)."""
    if cuda_driver_loadable():
        return
    try:
        init_warp(quiet_driver_warning=True)
    except Exception:  # noqa: BLE001 - a run that needs Warp reports its own error
        pass


def _json_default(obj: Any) -> Any:
    if type(obj).__module__ == "numpy" and hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, PurePath):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} {obj!r} is not JSON-serialisable")


def execute(
    procedure: str, params: Mapping[str, Any], fidelity: str, seed: int, out_dir: str | Path, device: str
) -> dict[str, Any]:
    """Call the procedure once and report what happened, never raising for the procedure's own
    errors (KeyboardInterrupt excepted): ``ok``, ``result`` (JSON text) or ``error`` and
    ``traceback``, ``started``/``finished`` (Unix time), ``wall_s``, ``host``, ``pid``."""
    out: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()}
    t0 = time.perf_counter()
    caught: list = []
    try:
        from warpdem.procedures.registry import resolve_procedure  # here: `import warpdem.run` stays light

        fn = resolve_procedure(procedure)
        # a run's warnings go with its record (``warnings``; the procedures also keep them in their
        # result), not onto the console once per run of a design
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = fn(copy.deepcopy(dict(params)), fidelity, seed, Path(out_dir), device)
        if not isinstance(result, Mapping):
            raise TypeError(f"procedure {procedure} returned {type(result).__name__}, expected a dict")
        try:
            text = json.dumps(result, default=_json_default, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"the result of {procedure} is not JSON-serialisable: {exc}") from exc
        out.update(ok=True, result=text)
    except (Exception, SystemExit) as exc:
        # SimulationError's message names the step, the time and the body.
        out.update(ok=False, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    out["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    out["wall_s"] = time.perf_counter() - t0
    out["finished"] = time.time()
    return out


def execute_shipped(
    procedure: str, params: Mapping[str, Any], fidelity: str, seed: int, device: str
) -> dict[str, Any]:
    """:func:`execute` in a temporary folder whose files come back as ``files`` (relative path ->
    bytes): for workers that do not share the cache's file system."""
    with tempfile.TemporaryDirectory(prefix="warpdem-run-") as tmp:
        out = execute(procedure, params, fidelity, seed, tmp, device)
        root = Path(tmp)
        out["files"] = {
            p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
        }
    return out


def _failure(error: str, started: float) -> dict[str, Any]:
    now = time.time()
    return {
        "ok": False,
        "error": error,
        "traceback": None,
        "started": started,
        "finished": now,
        "wall_s": now - started,
        "host": socket.gethostname(),
    }


def execute_batched(jobs: list[tuple]) -> list[dict[str, Any]]:
    """:func:`execute` for several runs at once, as the worlds of one batched model per time step
    (:func:`warpdem.procedures.batched.run_batched`): ``jobs`` are :func:`execute`'s positional
    arguments per run; returns one outcome per job. A run whose procedure does not build its
    simulation through :class:`~warpdem.procedures.run.ProcedureRun` runs on its own, in turn."""
    from warpdem.procedures.batched import run_batched

    keys = ("procedure", "params", "fidelity", "seed", "out_dir", "device")
    t0 = time.time()
    outcomes = run_batched(execute, [dict(zip(keys, job)) for job in jobs])
    for out in outcomes:
        if isinstance(out, BaseException):  # execute() never raises but for KeyboardInterrupt
            raise out
        out["batched"] = {"runs": len(jobs), "started": t0}
    return outcomes
