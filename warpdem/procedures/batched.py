"""Several runs of a test procedure advanced together as the worlds of one batched model
(:mod:`warpdem.engine.batch`): the way a GPU runs a whole design (the 17 Box-Behnken points, or the
replicates of one point) in one launch sequence.

Each run is the ordinary procedure (:func:`~warpdem.procedures.run_cylinder_lift`,
:func:`~warpdem.procedures.run_plate_draw`: fill, settle by its own rest criterion, move the steel,
settle, measure), executed in its own host thread against a :class:`~warpdem.engine.batch.WorldSim`.
A lock-step coordinator advances the batch only when every unfinished run waits for steps, by the
fewest steps any of them asked for; a run whose procedure ends is parked (its bodies frozen) while
the others go on. Only one run's host code executes at a time, and each run reads and changes only
its own world, so the order in which the threads are scheduled cannot change a number: on the CPU
every run gives, bit for bit, what it gives alone (``tests/test_batched_procedures.py``); on a GPU,
where atomic sums are unordered, runs agree within the seed-to-seed scatter.

The worlds of one batch share one time step (one kernel sequence): runs whose time steps differ
(a design that varies the density) go into one batch per time step (:func:`group_by_time_step`).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

__all__ = ["run_batched", "current_slot", "group_by_time_step"]

_local = threading.local()


def current_slot():
    """The batch slot of the calling thread (None outside :func:`run_batched`): how
    :meth:`ProcedureRun.start <warpdem.procedures.run.ProcedureRun.start>` finds its world.

    An execution context, like the device, and the one piece of thread state of the procedures:
    a run reaches its ProcedureRun through whatever a :class:`warpdem.run.RunSpec` procedure is
    (``procedure(params, fidelity, seed, out_dir, device)``: the run worker's ``execute``, a
    calibration's ``run_condition``, a user's own procedure), and that contract has no simulation
    argument to pass a world through. Set only by :func:`run_batched`, for run k's own thread, and
    read only by ``ProcedureRun.start``."""
    return getattr(_local, "slot", None)


class _Slot:
    def __init__(self, lockstep: _Lockstep, k: int):
        self.lockstep, self.k = lockstep, k

    def start(self, scene, device: str):
        return self.lockstep.start(self.k, scene, device)


class _Lockstep:
    """The coordinator: builds the batch once every run has its scene, then steps it."""

    def __init__(self, n: int):
        self.n = n
        self.cond = threading.Condition()
        self.host = threading.Lock()  # one run's host code at a time
        self.scenes: dict[int, object] = {}
        self.device = None
        self.batches: list = []
        self._world: dict[int, tuple[int, int]] = {}
        self.views: dict[int, object] = {}
        self.waiting_start: set[int] = set()
        self.pending: dict[int, int] = {}
        self.running = set(range(n))
        self.finished: set[int] = set()
        self.failure: BaseException | None = None

    # -- called from the run threads (holding ``host``) -----------------------------------------
    def start(self, k: int, scene, device: str):
        with self.cond:
            self.scenes[k] = scene
            self.device = device
            self.waiting_start.add(k)
            self.running.discard(k)
            self.cond.notify_all()
        self.host.release()
        with self.cond:
            while k in self.waiting_start and self.failure is None:
                self.cond.wait()
        self.host.acquire()
        if self.failure is not None:
            raise RuntimeError("batched run: the batch failed") from self.failure
        return self.views[k]

    def step(self, k: int, n: int) -> None:
        with self.cond:
            self.pending[k] = n
            self.running.discard(k)
            self.cond.notify_all()
        self.host.release()
        with self.cond:
            while k in self.pending and self.failure is None:
                self.cond.wait()
        self.host.acquire()
        if self.failure is not None:
            raise RuntimeError("batched run: the batch failed") from self.failure

    def finish(self, k: int) -> None:
        with self.cond:
            if k in self._world:
                b, w = self._world[k]
                self.batches[b].park_world(w)
            self.finished.add(k)
            self.running.discard(k)
            self.pending.pop(k, None)
            self.waiting_start.discard(k)
            self.cond.notify_all()

    # -- the coordinator (main thread) -----------------------------------------------------------
    def _build(self) -> None:
        """One batch per time step among the runs waiting to start (called holding ``cond``)."""
        from warpdem.engine.batch import BatchedSimulation
        from warpdem.engine.builder import scene_time_step

        ks = sorted(self.waiting_start)
        for group in group_by_time_step([scene_time_step(self.scenes[k]) for k in ks]):
            members = [ks[i] for i in group]
            batch = BatchedSimulation([self.scenes[k] for k in members], device=self.device)
            for w, k in enumerate(members):
                self._world[k] = (len(self.batches), w)
            self.batches.append(batch)
        for k, (b, w) in self._world.items():
            # the world's steps are run k's requests (made from run k's thread)
            self.views[k] = self.batches[b].world(w, functools.partial(self._step_request, k))

    def loop(self) -> None:
        while True:
            with self.cond:
                while self.running:
                    self.cond.wait()
                if not self.batches and self.waiting_start:
                    try:
                        self._build()
                    except BaseException as exc:  # noqa: BLE001 - handed to every run
                        self.failure = exc
                        self.cond.notify_all()
                        return
                    self.running |= self.waiting_start
                    self.waiting_start.clear()
                    self.cond.notify_all()
                    continue
                if not self.pending:
                    if len(self.finished) == self.n:
                        return
                    continue
                n = min(self.pending.values())
                live = sorted({self._world[k][0] for k in self.pending})
            try:
                for b in live:
                    self.batches[b].step(n)
            except BaseException as exc:  # noqa: BLE001 - a guard of one world stops the batch
                with self.cond:
                    self.failure = exc
                    self.cond.notify_all()
                return
            with self.cond:
                for k in list(self.pending):
                    self.pending[k] -= n
                    if self.pending[k] == 0:
                        del self.pending[k]
                        self.running.add(k)
                self.cond.notify_all()

    def _step_request(self, k: int, _world: int, n: int) -> None:
        self.step(k, n)


def run_batched(procedure: Callable, jobs: list[dict]) -> list:
    """Run ``procedure(**job)`` for every job as one batched model; returns the results in order
    (an exception instance for a run that raised). ``procedure``: a procedure function that builds
    its simulation through :class:`~warpdem.procedures.run.ProcedureRun` (the cylinder-lifting
    and plate-drawing tests); each job its keyword arguments (``params``, ``fidelity``, ``seed``,
    ``out_dir``, ``device``, ``effects``, ``conditions``). Runs with different time steps go into
    separate batches (:func:`group_by_time_step`), advanced side by side. A runaway guard in any
    world stops the whole batch: every run then ends with that error (run them separately to
    isolate it)."""
    n = len(jobs)
    if n == 0:
        return []
    lockstep = _Lockstep(n)
    results: list = [None] * n

    def worker(k: int) -> None:
        _local.slot = _Slot(lockstep, k)
        lockstep.host.acquire()
        try:
            results[k] = procedure(**jobs[k])
        except BaseException as exc:  # noqa: BLE001 - returned to the caller, run by run
            results[k] = exc
        finally:
            lockstep.finish(k)
            _local.slot = None
            lockstep.host.release()

    threads = [threading.Thread(target=worker, args=(k,), name=f"warpdem-world-{k}") for k in range(n)]
    for t in threads:
        t.start()
    try:
        lockstep.loop()
    finally:
        for t in threads:
            t.join()
    return results


def group_by_time_step(scenes_dt: list[float]) -> list[list[int]]:
    """Indices grouped by equal time step (batches that one kernel sequence can advance)."""
    groups: dict[float, list[int]] = {}
    for i, dt in enumerate(scenes_dt):
        groups.setdefault(float(dt), []).append(i)
    return list(groups.values())
