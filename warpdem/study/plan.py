"""A study's plan: the runs each step of its chain will request, declared before anything runs.

A chain module may define ``plan(ctx) -> list[PlannedStep]`` next to its ``run(ctx)``: one
:class:`PlannedStep` per call of ``ctx.run(step, specs)``, named as that call names its step, with
the runs it will request per procedure. Where a count depends on earlier results (a step that
simulates only the moistures its surface reaches), ``least`` says the fewest it may be, and the
study's total is then "about". The plan must not compute anything the chain reports: it reads
the settings and the data, nothing else.

While the study runs, :class:`StudyPlan` keeps the count up to date: a step that has requested
its runs counts what it requested (its batch is known exactly), a planned step that has not
started counts its plan, and a planned step passed over (a later one started first) counts
nothing. The time the later steps will take is, per run, the median wall time of the run cache's
newest finished runs of the same procedure, fidelity and device (:func:`run_seconds`, the rule
of :mod:`warpdem.calib.cost`; :data:`~warpdem.calib.cost.DEFAULT_RUN_S` where none is finished,
and said), each step's runs queued in order on the executor's workers. A later step's runs that
the previous invocation of the study requested and the run cache holds, finished by the same
code, are counted as cached (a resumed or repeated study takes the time of its new runs only).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

from warpdem.errors import InputError

__all__ = ["PlannedStep", "StudyPlan", "recent_walls", "run_seconds"]


@dataclass
class PlannedStep:
    """The runs one step of a study will request (one ``ctx.run`` call)."""

    name: str
    """The step's name, as the chain passes it to ``ctx.run``."""
    runs: dict[str, int] = field(default_factory=dict)
    """Procedure (``"package.module:function"``) -> runs the step will request, in the order it
    requests them."""
    least: int | None = None
    """The fewest runs the step may request when its count depends on earlier results (None:
    exactly :attr:`total`)."""
    depends: str = ""
    """What the count depends on (for the plan's text)."""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"PlannedStep.name = {self.name!r} is not allowed: expected a step name")
        runs = {}
        for proc, n in dict(self.runs).items():
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise InputError(
                    f"PlannedStep {self.name!r}: runs[{proc!r}] = {n!r}: expected an integer >= 0"
                )
            if n:
                runs[str(proc)] = n
        self.runs = runs
        if self.least is not None:
            if isinstance(self.least, bool) or not isinstance(self.least, int) or not 0 <= self.least:
                raise InputError(
                    f"PlannedStep {self.name!r}: least = {self.least!r}: expected an integer >= 0"
                )
            self.least = min(self.least, self.total)

    @property
    def total(self) -> int:
        return sum(self.runs.values())

    @property
    def fewest(self) -> int:
        return self.total if self.least is None else self.least

    @property
    def exact(self) -> bool:
        return self.fewest == self.total

    def text(self) -> str:
        if self.exact:
            return f"{self.name} {self.total}"
        why = f": {self.depends}" if self.depends else ""
        return f"{self.name} {self.least}-{self.total}{why}"

    def to_dict(self) -> dict:
        return {
            "step": self.name,
            "planned": self.total,
            "least": self.fewest,
            "procedures": {p.rpartition(":")[2]: n for p, n in self.runs.items()},
            "depends": self.depends,
        }


def _name(proc: str) -> str:
    return proc.rpartition(":")[2]


def recent_walls(records, kinds: set[str], kind_of, limit: int | None = None) -> dict[str, list[float]]:
    """kind -> wall times [s] of the newest ``limit`` (default
    :data:`~warpdem.calib.cost.RECENT`) finished runs of that kind among ``records``, oldest
    first: :func:`warpdem.calib.cost.run_seconds`'s sample, by procedure, fidelity and device (a
    study's runs have no scene to tell them apart)."""
    from warpdem.calib.cost import RECENT

    limit = RECENT if limit is None else limit
    by_kind: dict[str, list[tuple[float, float]]] = {}
    for r in records:
        if r.wall_s is None or not math.isfinite(r.wall_s):
            continue
        k = kind_of(r.spec)
        if k in kinds:
            by_kind.setdefault(k, []).append((r.finished or 0.0, float(r.wall_s)))
    return {k: [w for _, w in sorted(v)[-limit:]] for k, v in by_kind.items()}


def run_seconds(records, kinds: set[str], kind_of) -> dict[str, tuple[float, int]]:
    """kind -> (median wall time [s] of its :func:`recent_walls`, how many): the time of one run
    as :mod:`warpdem.calib.cost` takes it."""
    return {k: (statistics.median(v), len(v)) for k, v in recent_walls(records, kinds, kind_of).items() if v}


class StudyPlan:
    """A study's planned steps and what it has requested so far (see the module's text).

    ``previous``: step -> the run keys the study's previous invocation requested there (from
    its ``summary.json``), for the later steps' runs that the cache already holds.
    """

    def __init__(self, steps: list[PlannedStep], previous: dict[str, list[str]] | None = None):
        steps = list(steps)
        for s in steps:
            if not isinstance(s, PlannedStep):
                raise InputError(f"a study's plan(ctx) returned {s!r}: expected PlannedStep entries")
        names = [s.name for s in steps]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(
                f"a study's plan(ctx) names the steps {dup} twice: one PlannedStep per ctx.run call"
            )
        self.steps = steps
        self.previous = dict(previous or {})
        self.requested: dict[str, int] = {}
        self.keys: dict[str, list[str]] = {}
        self.unplanned: list[str] = []
        self._latest = -1  # index of the latest planned step that has requested its runs

    def index(self, step: str) -> int | None:
        return next((i for i, s in enumerate(self.steps) if s.name == step), None)

    def start(self, step: str, keys: list[str]) -> None:
        """The study's step ``step`` requests the runs ``keys`` (one ``ctx.run`` call)."""
        i = self.index(step)
        if i is None:
            if step not in self.unplanned:
                self.unplanned.append(step)
        else:
            self._latest = max(self._latest, i)
        self.requested[step] = self.requested.get(step, 0) + len(keys)
        self.keys.setdefault(step, []).extend(keys)

    def later(self) -> list[PlannedStep]:
        """The planned steps after the latest one started (those still to request their runs)."""
        return [s for i, s in enumerate(self.steps) if i > self._latest and s.name not in self.requested]

    def count(self) -> tuple[int, int]:
        """(runs the study will request in all, the fewest it may): requested counts for the steps
        started, the plan for those still to come, nothing for planned steps passed over."""
        later = self.later()
        done = sum(self.requested.values())
        return done + sum(s.total for s in later), done + sum(s.fewest for s in later)

    @property
    def total(self) -> int:
        return sum(s.total for s in self.steps)

    @property
    def least(self) -> int:
        return sum(s.fewest for s in self.steps)

    def text(self) -> str:
        n = f"{self.total}" if self.least == self.total else f"{self.least}-{self.total}"
        return f"{n} runs planned: " + ", ".join(s.text() for s in self.steps)

    def cached_of(self, step: PlannedStep, done: dict, current_code) -> dict[str, int]:
        """procedure -> runs of ``step`` the previous invocation requested that the run cache holds
        finished (``done``: key -> record) by the code that would run them now (``current_code``:
        procedure -> code version)."""
        out: dict[str, int] = {}
        for key in self.previous.get(step.name, []):
            rec = done.get(key)
            if rec is None or rec.spec.procedure not in step.runs:
                continue
            if rec.spec.code_version != current_code(rec.spec.procedure):
                continue
            out[rec.spec.procedure] = out.get(rec.spec.procedure, 0) + 1
        return {p: min(n, step.runs[p]) for p, n in out.items()}

    def to_compute(
        self, steps: list[PlannedStep], *, done: dict, kind, current_code
    ) -> list[list[tuple[str, int]]]:
        """Per step of ``steps``, its planned runs not known to be cached as (kind, runs) in order
        (see :meth:`cached_of`; ``kind``: procedure -> kind)."""
        out = []
        for s in steps:
            hit = self.cached_of(s, done, current_code)
            out.append([(kind(p), n - hit.get(p, 0)) for p, n in s.runs.items() if n - hit.get(p, 0)])
        return out

    def estimate(
        self, steps: list[PlannedStep], *, done: dict, timing: dict, kind, current_code, workers, ledger=None
    ):
        """The time of ``steps``' planned runs that are not known to be cached, as a
        :class:`warpdem.calib.cost.Estimate` (``per_test``: by procedure) and how many of the new
        runs are timed by :data:`~warpdem.calib.cost.DEFAULT_RUN_S` (no finished run of theirs).
        ``done``: key -> finished record of the cache; ``timing``: kind -> (seconds, runs) of
        :func:`run_seconds`; ``kind``: procedure -> kind; ``current_code``: procedure -> code
        version; ``workers``: runs of a step -> workers running them at once; ``ledger``: kind ->
        (seconds, runs) from this machine's ledger (:mod:`warpdem.run.costs`) for kinds the cache
        has not timed."""
        from warpdem.calib.cost import DEFAULT_RUN_S, Estimate
        from warpdem.run.costs import source_text
        from warpdem.run.progress import makespan

        ledger = ledger or {}

        per_test: dict[str, dict] = {}
        seconds, runs, cached, assumed, most = 0.0, 0, 0, 0, 1
        for s in steps:
            hit = self.cached_of(s, done, current_code)
            queue = []
            for proc, n in s.runs.items():
                from_ledger = kind(proc) not in timing and kind(proc) in ledger
                sec, measured = (ledger if from_ledger else timing).get(kind(proc), (DEFAULT_RUN_S, 0))
                new = n - hit.get(proc, 0)
                queue += [sec] * new
                d = per_test.setdefault(_name(proc), {"runs": 0, "new": 0})
                d["runs"] += n
                d["new"] += new
                d["seconds_per_run"] = sec
                if from_ledger:
                    d["source"] = source_text(measured)
                else:
                    d["source"] = f"measured ({measured} cached runs)" if measured else "default"
                assumed += 0 if measured else new
                runs += n
                cached += n - new
            w = workers(len(queue)) if queue else 1
            most = max(most, w)
            seconds += makespan(queue, w)
        return Estimate(runs, cached, seconds, most, per_test), assumed

    def to_dict(self) -> dict:
        total, least = self.count()
        return {
            "planned": self.total,
            "least": self.least,
            "total": total,
            "total_least": least,
            "requested": sum(self.requested.values()),
            "steps": [
                {
                    **s.to_dict(),
                    "requested": self.requested.get(s.name, 0),
                    "keys": self.keys.get(s.name, []),
                }
                for s in self.steps
            ]
            + [
                {
                    "step": u,
                    "planned": 0,
                    "least": 0,
                    "unplanned": True,
                    "requested": self.requested[u],
                    "keys": self.keys.get(u, []),
                }
                for u in self.unplanned
            ],
        }
