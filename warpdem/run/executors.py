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

A failed run is served from the cache as failed (its error kept) until it is retried on request:
``retry_failed=True`` of one call, or every call inside ``with retrying_failed():`` (what the
commands' ``--retry-failed`` does). Either way a run that failed before is computed again once, not
again after it fails anew in the same call or block.

The driver is here; where a run happens is :mod:`warpdem.run.backends`, what a worker does with
one run :mod:`warpdem.run.worker`.

Scripts using ``local`` or ``dask`` must guard their entry point with
``if __name__ == "__main__":`` (spawned workers import the main module).
"""

from __future__ import annotations

import contextvars
import importlib.util
import shutil
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from warpdem.errors import InputError, WarpDemError
from warpdem.run.backends import BATCH_WORLDS, ExecutorUnavailable, _WorkerDied, make_backend
from warpdem.run.cache import Owner, RunCache, RunRecord
from warpdem.run.progress import Progress
from warpdem.run.spec import RunSpec
from warpdem.run.worker import _failure, execute

__all__ = [
    "EXECUTORS",
    "BATCH_WORLDS",
    "RunFailures",
    "ExecutorUnavailable",
    "run_all",
    "run_one",
    "retrying_failed",
    "execute",
]

EXECUTORS = ("local", "serial", "dask", "batched")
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
        lines.append(
            f"Errors and tracebacks are kept in the run cache{where} (warpdem runs list/show); retry "
            "with retry_failed=True (--retry-failed)."
        )
        super().__init__("\n".join(lines))


# --- retrying failed runs ---------------------------------------------------------------------


class _RetryScope:
    """Failed runs to compute again: those not yet attempted in this scope."""

    def __init__(self):
        self.attempted: set[str] = set()
        """Keys claimed in this scope: a failure of one of them is this scope's own, not retried."""


_RETRY: contextvars.ContextVar[_RetryScope | None] = contextvars.ContextVar("warpdem_retry", default=None)


@contextmanager
def retrying_failed(enabled: bool = True) -> Iterator[None]:
    """Inside the block, :func:`run_all` (without an explicit ``retry_failed``) computes again the
    runs that failed before it, once each: a run that fails again in the block is then served as
    failed, not retried at every later request. ``enabled=False`` does nothing (for a command's
    ``--retry-failed`` flag)."""
    if not enabled:
        yield
        return
    token = _RETRY.set(_RetryScope())
    try:
        yield
    finally:
        _RETRY.reset(token)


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

    def __init__(self, cache, backend, specs, records, bar, retry: set[str], scope: _RetryScope | None):
        self.cache, self.backend, self.specs = cache, backend, specs
        self.records, self.bar = records, bar
        self.retry, self.scope = retry, scope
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
                retry = key in self.retry and (self.scope is None or key not in self.scope.attempted)
                state, rec = self.cache.claim(spec, self.owner, retry_failed=retry)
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
                if self.scope is not None:
                    self.scope.attempted.add(key)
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
    retry_failed: bool | None = None,
    raise_on_failure: bool = False,
) -> list[RunRecord]:
    """Run every spec not yet finished in ``cache`` and return their records in the input order
    (a spec given twice is run once).

    ``executor``: ``"local"`` (default; ``workers`` processes, default one per core),
    ``"dask"`` (default when ``scheduler``, a Dask scheduler address, is given; without one a
    LocalCluster of ``workers`` processes) or ``"serial"``. ``progress``: a bar on a terminal and
    one line per finished run. ``retry_failed``: True runs again, once, the runs that failed
    before (otherwise their failed records are returned); None (default): as the enclosing
    :func:`retrying_failed` block says (no retry outside one). ``raise_on_failure``: raise
    :class:`RunFailures` after all runs if any failed, instead of returning records with
    ``status == "failed"``.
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

    if retry_failed is None:
        scope = _RETRY.get()
    else:
        scope = _RetryScope() if retry_failed else None
    keys = [s.key() for s in specs]
    unique = dict(zip(keys, specs))
    records: dict[str, RunRecord] = {}
    retry: set[str] = set()
    for key, rec in cache.lookup(unique).items():
        if rec.status == "failed" and scope is not None and key not in scope.attempted:
            retry.add(key)
        elif rec.status in ("done", "failed"):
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
            backend = make_backend(executor, workers, scheduler, len(todo))
            bar.log(
                f"warpdem.run: {len(unique)} runs, {len(records)} from the cache, {len(todo)} to run "
                f"on {backend.name}; cache {cache.root}"
            )
            if retry:
                bar.log(f"warpdem.run: {len(retry)} runs that failed before are computed again")
            _Batch(cache, backend, unique, records, bar, retry, scope).run(todo)
            backend.close()
        if old_failures:
            if scope is None:
                why = "failed before and are not retried (--retry-failed or retry_failed=True retries them"
            else:
                why = "failed again in this invocation and are not retried (runs clear --failed forgets them"
            bar.log(
                f"warpdem.run: {len(old_failures)} runs {why}; warpdem runs show CACHE KEY gives their "
                "tracebacks):"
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
