"""Executors: run a list of :class:`RunSpec` through the run cache, serially, on a local process
pool or on Dask, and return one :class:`RunRecord` per spec in the input order.

- ``local`` (default): a ``ProcessPoolExecutor`` of spawned processes (Warp is not fork-safe),
  one run per process at a time; on a CPU that is one Warp process per core.
- ``dask``: ``dask.distributed`` on a cluster (``scheduler="tcp://host:8786"``) or on a
  ``LocalCluster`` of single-threaded worker processes. A worker runs the procedure in a local
  temporary folder and sends the files back, so it needs no file system shared with the cache.
- ``serial``: in this process (debugging, tests).
- ``batched`` (default when every run is on a CUDA device): the queued runs in one worker process
  as the worlds of one batched model per time step (:mod:`warpdem.procedures.batched`), so that a
  whole design advances in one launch sequence; on the CPU it gives what ``local`` gives, bit for
  bit, in one process.

The executor changes where a run happens, never what it computes: seeds come from the specs and
the runner adds no randomness. A finished run is never recomputed; an interrupted batch
(Ctrl-C, a killed process) leaves its finished runs done and the next call computes only the
rest. A procedure that raises marks its run failed with the error text and the batch goes on; a
worker process that dies takes the runs it had in flight with it, which are retried one at a time
so that the culprit alone is marked failed.

Scripts using ``local`` or ``dask`` must guard their entry point with
``if __name__ == "__main__":`` (spawned workers import the main module).
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import importlib
import importlib.util
import json
import multiprocessing
import os
import shutil
import socket
import tempfile
import threading
import time
import traceback
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path, PurePath
from typing import Any

from warpdem.errors import InputError, WarpDemError
from warpdem.run.cache import Owner, RunCache, RunRecord
from warpdem.run.progress import Progress
from warpdem.run.spec import RunSpec

__all__ = [
    "EXECUTORS",
    "RunFailures",
    "ExecutorUnavailable",
    "run_all",
    "run_one",
    "execute",
    "resolve_procedure",
]

EXECUTORS = ("local", "serial", "dask", "batched")
BATCH_WORLDS = 64
"""Most runs the ``batched`` executor packs into one model (``workers`` overrides it)."""
POLL_S = 0.5
"""How often the driver looks at its runs when none finishes [s]."""
BUSY_RECHECK_S = 2.0
"""How often it looks again at a run another live process is computing [s]."""


class RunFailures(WarpDemError):
    """Some runs of a batch failed; ``records`` are the failed ones, ``total`` the batch size."""

    def __init__(self, records: list[RunRecord], total: int, cache_root: Path | None = None):
        self.records, self.total = records, total
        lines = [f"{len(records)} of {total} runs failed:"]
        for rec in records[:10]:
            lines.append(f"  {rec.key[:12]}  {rec.spec.describe(60)}: {rec.message}")
        if len(records) > 10:
            lines.append(f"  ... and {len(records) - 10} more")
        where = f" ({cache_root})" if cache_root is not None else ""
        lines.append(f"Errors and tracebacks are kept in the run cache{where}; retry with retry_failed=True.")
        super().__init__("\n".join(lines))


class ExecutorUnavailable(WarpDemError, ImportError):
    """The chosen executor needs a package that is not installed."""


# --- the worker side --------------------------------------------------------------------------

_PROCEDURES: dict[str, Callable] = {}


def resolve_procedure(name: str) -> Callable:
    """The function a ``"package.module:function"`` name refers to (imported once per process)."""
    fn = _PROCEDURES.get(name)
    if fn is None:
        module_name, _, func_name = name.partition(":")
        module = importlib.import_module(module_name)
        fn = getattr(module, func_name, None)
        if not callable(fn):
            raise InputError(f"procedure {name!r}: module {module_name!r} has no function {func_name!r}")
        _PROCEDURES[name] = fn
    return fn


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


# --- backends: where a run happens ------------------------------------------------------------


class _WorkerDied(Exception):
    """The process running a run died (crash, out of memory, os._exit)."""


class _SerialBackend:
    def __init__(self):
        self.name = "serial (in this process)"

    def capacity(self) -> int:
        return 1

    def submit(self, spec: RunSpec, staging: Path) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_result(execute(spec.procedure, spec.params, spec.fidelity, spec.seed, staging, spec.device))
        return fut

    def wait(self, handles: list, timeout: float, *, every: bool = False) -> list:
        return [h for h in handles if h.done()]

    def outcome(self, handle: cf.Future, staging: Path) -> dict:
        return handle.result()

    def restart(self) -> None:
        pass

    def close(self, *, cancel: bool = False) -> None:
        pass


class _LocalBackend:
    def __init__(self, workers: int):
        self.workers = workers
        self.name = f"local ({workers} worker process{'es' if workers > 1 else ''})"
        self.pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        spawn = multiprocessing.get_context("spawn")  # Warp is not fork-safe
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=spawn)

    def capacity(self) -> int:
        return self.workers

    def submit(self, spec: RunSpec, staging: Path) -> cf.Future:
        args = (spec.procedure, spec.params, spec.fidelity, spec.seed, str(staging), spec.device)
        try:
            return self.pool.submit(execute, *args)
        except BrokenProcessPool as exc:
            # a worker died since the driver last looked: this run joins the ones in flight with it
            # (outcome() -> _WorkerDied; the driver retries them one at a time)
            fut: cf.Future = cf.Future()
            fut.set_exception(exc)
            return fut

    def wait(self, handles: list, timeout: float, *, every: bool = False) -> list:
        mode = cf.ALL_COMPLETED if every else cf.FIRST_COMPLETED
        done, _ = cf.wait(handles, timeout=timeout, return_when=mode)
        return list(done)

    def outcome(self, handle: cf.Future, staging: Path) -> dict:
        try:
            return handle.result()
        except BrokenProcessPool as exc:
            raise _WorkerDied(str(exc)) from exc

    def restart(self) -> None:
        self.close(cancel=True)
        self.pool = self._new_pool()

    def close(self, *, cancel: bool = False) -> None:
        if not cancel:
            self.pool.shutdown(wait=True)
            return
        terminate = getattr(self.pool, "terminate_workers", None)  # Python >= 3.14
        if terminate is not None:
            terminate()
        else:
            # Before 3.14 the pool has no public way to stop a running worker; without this a
            # cancelled batch would leave its workers computing until their current run ends.
            procs = list((getattr(self.pool, "_processes", None) or {}).values())
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(timeout=2.0)
        self.pool.shutdown(wait=False, cancel_futures=True)


def execute_batched(jobs: list[tuple]) -> list[dict[str, Any]]:
    """:func:`execute` for several runs at once, as the worlds of one batched model per time step
    (:func:`warpdem.procedures.batched.run_batched`): ``jobs`` are :func:`execute`'s positional
    arguments per run; returns one outcome per job. A run whose procedure does not build its
    simulation through :class:`~warpdem.procedures.settle.ProcedureRun` runs on its own, in turn."""
    from warpdem.procedures.batched import run_batched

    keys = ("procedure", "params", "fidelity", "seed", "out_dir", "device")
    t0 = time.time()
    outcomes = run_batched(execute, [dict(zip(keys, job)) for job in jobs])
    for out in outcomes:
        if isinstance(out, BaseException):  # execute() never raises but for KeyboardInterrupt
            raise out
        out["batched"] = {"runs": len(jobs), "started": t0}
    return outcomes


class _BatchedBackend(_LocalBackend):
    """All runs of the queue in one worker process as batched worlds (the GPU path: a whole design
    advances in one launch sequence). Runs submitted while a batch computes form the next one."""

    def __init__(self, max_batch: int):
        super().__init__(1)
        self.max_batch = max_batch
        self.name = f"batched (one process, up to {max_batch} worlds per batch)"
        self._unsent: list[tuple[cf.Future, RunSpec, Path]] = []

    def capacity(self) -> int:
        return self.max_batch

    def submit(self, spec: RunSpec, staging: Path) -> cf.Future:
        fut: cf.Future = cf.Future()
        self._unsent.append((fut, spec, staging))
        return fut

    def _send(self) -> None:
        if not self._unsent:
            return
        group, self._unsent = self._unsent, []
        jobs = [(s.procedure, s.params, s.fidelity, s.seed, str(st), s.device) for _, s, st in group]
        whole = self.pool.submit(execute_batched, jobs)

        def deliver(done: cf.Future, group=group) -> None:
            try:
                outcomes = done.result()
            except BaseException as exc:  # noqa: BLE001 - the worker died: every run of the batch
                for fut, _, _ in group:
                    fut.set_exception(exc)
                return
            for (fut, _, _), out in zip(group, outcomes, strict=True):
                fut.set_result(out)

        whole.add_done_callback(deliver)

    def wait(self, handles: list, timeout: float, *, every: bool = False) -> list:
        self._send()
        return super().wait(handles, timeout, every=every)


class _DaskBackend:
    def __init__(self, workers: int | None, scheduler: str | None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:
            raise ExecutorUnavailable(
                "executor='dask' needs dask.distributed, which is not installed: pip install 'warpdem[dask]'"
            ) from exc
        self.cluster = None
        if scheduler:
            self.client = Client(scheduler)
            where = scheduler
        else:
            n = workers or os.cpu_count() or 1
            self.cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
            )
            self.client = Client(self.cluster)
            self.client.wait_for_workers(n)
            where = f"a LocalCluster of {n} worker process{'es' if n > 1 else ''}"
        self.name = f"dask ({where}; dashboard {self.client.dashboard_link})"
        self._threads, self._threads_t = 1, -1.0
        self.futures: set = set()

    def capacity(self) -> int:
        now = time.monotonic()
        if now - self._threads_t > 5.0:  # the cluster may grow or shrink (adaptive deployments)
            self._threads = max(1, sum(self.client.nthreads().values()))
            self._threads_t = now
        return self._threads

    def submit(self, spec: RunSpec, staging: Path):
        fut = self.client.submit(
            execute_shipped,
            spec.procedure,
            spec.params,
            spec.fidelity,
            spec.seed,
            spec.device,
            pure=False,
            key=f"warpdem-run-{spec.key()[:16]}-{os.urandom(4).hex()}",
        )
        self.futures.add(fut)
        return fut

    def wait(self, handles: list, timeout: float, *, every: bool = False) -> list:
        from dask.distributed import wait

        try:
            wait(handles, timeout=timeout, return_when="ALL_COMPLETED" if every else "FIRST_COMPLETED")
        except TimeoutError:
            pass
        return [h for h in handles if h.done()]

    def outcome(self, handle, staging: Path) -> dict:
        self.futures.discard(handle)
        started = time.time()
        try:
            out = handle.result()
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # KilledWorker, CancelledError, a worker without warpdem, ...
            return _failure(f"{type(exc).__name__} from the dask cluster: {exc}", started)
        for rel, data in out.pop("files", {}).items():
            path = staging / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        return out

    def restart(self) -> None:
        pass

    def close(self, *, cancel: bool = False) -> None:
        if cancel and self.futures:
            self.client.cancel(list(self.futures))
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _backend(executor: str, workers: int | None, scheduler: str | None, n_runs: int):
    if executor == "serial":
        return _SerialBackend()
    if executor == "local":
        return _LocalBackend(max(1, min(workers or os.cpu_count() or 1, n_runs)))
    if executor == "batched":
        return _BatchedBackend(max(1, min(workers or BATCH_WORLDS, n_runs)))
    return _DaskBackend(workers, scheduler)


# --- the driver -------------------------------------------------------------------------------


class _Heartbeat(threading.Thread):
    """Renews the leases of this batch's claims while it runs (its own database connection)."""

    def __init__(self, cache: RunCache, owner: Owner):
        super().__init__(name="warpdem-run-heartbeat", daemon=True)
        self.cache, self.owner = cache, owner
        self.stop_event = threading.Event()

    def run(self) -> None:
        conn = self.cache.connect()
        try:
            while not self.stop_event.wait(self.cache.lease_s / 4):
                self.cache.renew(self.owner, conn)
        finally:
            conn.close()

    def stop(self) -> None:
        self.stop_event.set()
        self.join(timeout=5)


class _Batch:
    """One :func:`run_all` call's bookkeeping: the queue, the runs in flight, the claims held."""

    def __init__(self, cache, backend, specs, records, bar, retry_failed):
        self.cache, self.backend, self.specs = cache, backend, specs
        self.records, self.bar, self.retry_failed = records, bar, retry_failed
        self.owner = Owner.current()
        self.queue: deque[str] = deque()
        self.inflight: dict[Any, tuple[str, Path, float]] = {}
        self.owned: set[str] = set()
        self.staging: set[Path] = set()
        self.suspects: set[str] = set()
        self.busy: dict[str, float] = {}
        self.announced: set[str] = set()

    def run(self, keys: Iterable[str]) -> None:
        self.queue.extend(keys)
        heartbeat = _Heartbeat(self.cache, self.owner)
        heartbeat.start()
        try:
            while self.queue or self.inflight or self.busy:
                self._requeue_busy()
                self._fill()
                if self.inflight:
                    self._collect(self.backend.wait(list(self.inflight), POLL_S))
                elif self.busy and not self.queue:
                    time.sleep(max(0.0, min(min(self.busy.values()) - time.monotonic(), POLL_S)))
        except BaseException:
            # Interrupted (Ctrl-C, a KeyboardInterrupt from a procedure) or broken: stop the
            # workers, give the unfinished claims back, leave every finished run done.
            self.backend.close(cancel=True)
            self.cache.release(self.owned, self.owner, self.staging)
            raise
        finally:
            heartbeat.stop()

    def _requeue_busy(self) -> None:
        now = time.monotonic()
        for key in [k for k, t in self.busy.items() if t <= now]:
            del self.busy[key]
            self.queue.append(key)

    def _fill(self) -> None:
        while self.queue and len(self.inflight) < self.backend.capacity():
            key = self.queue[0]
            # A run that was in flight when a worker died runs alone, so a second death names it.
            if any(k in self.suspects for k, _, _ in self.inflight.values()):
                return
            if key in self.suspects and self.inflight:
                return
            self.queue.popleft()
            spec = self.specs[key]
            if key not in self.owned:
                state, rec = self.cache.claim(spec, self.owner, retry_failed=self.retry_failed)
                if state == "busy":  # another live process is computing it: look again later
                    if key not in self.announced:
                        self.announced.add(key)
                        self.bar.log(
                            f"warpdem.run: {key[:12]} is being computed by another process "
                            f"(on {rec.host}); waiting for its result"
                        )
                    self.busy[key] = time.monotonic() + BUSY_RECHECK_S
                    continue
                if state != "claimed":  # finished by another process meanwhile
                    rec.cached = True
                    self.records[key] = rec
                    self.bar.done(rec, was_running=False)
                    continue
                self.owned.add(key)
            staging = self.cache.stage(key)
            self.staging.add(staging)
            self.bar.started()
            t0 = time.time()
            handle = self.backend.submit(spec, staging)
            self.inflight[handle] = (key, staging, t0)

    def _collect(self, done: list) -> None:
        crashed: list[tuple[str, Path, float, str]] = []
        todo = list(done)
        while todo:
            handle = todo.pop(0)
            if handle not in self.inflight:
                continue
            key, staging, t0 = self.inflight.pop(handle)
            try:
                outcome = self.backend.outcome(handle, staging)
            except _WorkerDied as exc:
                crashed.append((key, staging, t0, str(exc)))
                # The whole pool is broken: every other run in flight is lost with it.
                rest = list(self.inflight)
                todo.extend(h for h in self.backend.wait(rest, 60.0, every=True) if h not in todo)
                continue
            self._finish(key, staging, outcome)
        if not crashed:
            return
        self.backend.restart()
        if len(crashed) == 1:
            key, staging, t0, why = crashed[0]
            msg = (
                "WorkerDied: the worker process died while running this run "
                f"(a crash, out of memory or an exit): {why}"
            )
            self._finish(key, staging, _failure(msg, t0))
            return
        for key, staging, _, _ in reversed(crashed):
            self.suspects.add(key)
            self.staging.discard(staging)
            shutil.rmtree(staging, ignore_errors=True)
            self.queue.appendleft(key)
            self.bar.requeued()
        self.bar.log(
            f"warpdem.run: a worker process died with {len(crashed)} runs in flight; "
            "retrying them one at a time"
        )

    def _finish(self, key: str, staging: Path, outcome: dict) -> None:
        rec = self.cache.finish(self.specs[key], self.owner, staging, outcome)
        self.staging.discard(staging)
        self.owned.discard(key)
        if rec is None:  # the claim was lost to another process that is still running it
            self.bar.requeued()
            self.busy[key] = time.monotonic() + BUSY_RECHECK_S
            return
        self.records[key] = rec
        self.bar.done(rec)


def _check_procedures(specs: Iterable[RunSpec]) -> None:
    for name in sorted({s.procedure for s in specs}):
        module = name.partition(":")[0]
        try:
            found = importlib.util.find_spec(module)
        except (ImportError, ValueError) as exc:
            raise InputError(f"procedure {name!r}: module {module!r} cannot be imported ({exc})") from exc
        if found is None:
            raise InputError(f"procedure {name!r}: no module {module!r} (is it installed, or on sys.path?)")


def _elapsed(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def run_all(
    specs: Iterable[RunSpec],
    cache: RunCache | str | Path,
    *,
    executor: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    raise_on_failure: bool = False,
) -> list[RunRecord]:
    """Run every spec not yet finished in ``cache`` and return their records in the input order
    (a spec given twice is run once).

    ``executor``: ``"local"`` (default; ``workers`` processes, default one per core),
    ``"dask"`` (default when ``scheduler``, a Dask scheduler address, is given; without one a
    LocalCluster of ``workers`` processes) or ``"serial"``. ``progress``: a bar on a terminal and
    one line per finished run. ``retry_failed``: run again the runs that failed before (otherwise
    their failed records are returned). ``raise_on_failure``: raise :class:`RunFailures` after
    all runs if any failed, instead of returning records with ``status == "failed"``.
    """
    specs = list(specs)
    for i, spec in enumerate(specs):
        if not isinstance(spec, RunSpec):
            raise InputError(f"specs[{i}] = {spec!r} is not allowed: expected a RunSpec")
    if executor is None:
        on_gpu = bool(specs) and all(str(s.device).startswith("cuda") for s in specs)
        executor = "dask" if scheduler else ("batched" if on_gpu else "local")
    if executor not in EXECUTORS:
        raise InputError(f"executor = {executor!r} is not allowed: expected one of {EXECUTORS}")
    if scheduler and executor != "dask":
        raise InputError(f"scheduler = {scheduler!r} is only used by executor='dask' (got {executor!r})")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers = {workers!r} is not allowed: expected an integer >= 1 or None")
    if not isinstance(cache, RunCache):
        with RunCache(cache) as opened:
            return run_all(
                specs,
                opened,
                executor=executor,
                workers=workers,
                progress=progress,
                retry_failed=retry_failed,
                raise_on_failure=raise_on_failure,
                scheduler=scheduler,
            )

    keys = [s.key() for s in specs]
    unique = dict(zip(keys, specs))
    records: dict[str, RunRecord] = {}
    for key, rec in cache.lookup(unique).items():
        if rec.status == "done" or (rec.status == "failed" and not retry_failed):
            rec.cached = True
            records[key] = rec
    todo = [k for k in unique if k not in records]
    old_failures = [r for r in records.values() if not r.ok]

    bar = Progress(len(unique), cached=len(records), failed=len(old_failures), enabled=progress)
    t_start = time.perf_counter()
    try:
        if todo:
            _check_procedures(unique[k] for k in todo)
            cache.add_pending(unique[k] for k in todo)
            backend = _backend(executor, workers, scheduler, len(todo))
            bar.log(
                f"warpdem.run: {len(unique)} runs, {len(records)} from the cache, {len(todo)} to run "
                f"on {backend.name}; cache {cache.root}"
            )
            _Batch(cache, backend, unique, records, bar, retry_failed).run(todo)
            backend.close()
        if old_failures:
            bar.log(
                f"warpdem.run: {len(old_failures)} runs failed before and are not retried "
                "(retry_failed=True retries them):"
            )
            for rec in old_failures[:5]:
                bar.log(f"    {rec.key[:12]}  {rec.spec.describe(60)}: {rec.message}")
    finally:
        bar.close()
    failed = [r for r in (records[k] for k in unique) if not r.ok]
    n_cached = sum(r.cached and r.ok for r in records.values())
    bar.log(
        f"warpdem.run: {len(unique) - len(failed)} done ({n_cached} from the cache), {len(failed)} failed, "
        f"in {_elapsed(time.perf_counter() - t_start)}"
    )
    if raise_on_failure and failed:
        raise RunFailures(failed, len(unique), cache.root)
    return [records[k] for k in keys]


def run_one(spec: RunSpec, cache: RunCache | str | Path, **options: Any) -> RunRecord:
    """:func:`run_all` of one spec, in this process unless ``executor`` says otherwise."""
    options.setdefault("executor", "serial")
    return run_all([spec], cache, **options)[0]
