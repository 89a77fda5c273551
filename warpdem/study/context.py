"""What a study's chain works with: its settings and data, the runs (through :mod:`warpdem.run`,
cached in the study's output folder), the report it fills, the key numbers and its own checks,
and the study's plan (:mod:`warpdem.study.plan`: the runs its steps will request, for the
progress lines' totals and time left)."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpdem.errors import InputError, WarpDemError
from warpdem.report import Report
from warpdem.study.config import Study, read_table

__all__ = ["StudyContext", "StudyStopped", "StudyError", "Check", "InventoryRow"]


class StudyStopped(WarpDemError):
    """The run budget (``max_runs``) was spent: the finished runs are cached, run again to go on."""


class StudyError(WarpDemError):
    """A step of the chain cannot go on (failed runs, an unusable design); the report says which."""


@dataclass
class Check:
    """One of the study's own sanity checks."""

    name: str
    ok: bool
    detail: str = ""


@dataclass
class InventoryRow:
    """One run of the study, for the run inventory."""

    step: str
    label: str
    key: str
    procedure: str
    seed: int
    fidelity: str
    device: str
    status: str
    cached: bool
    wall_s: float | None
    host: str | None
    code_version: str
    params: dict = field(default_factory=dict)


class StudyContext:
    """Handed to the chain's ``run(ctx)``.

    ``ctx.settings``: ``[chain]`` merged with ``[fidelity.<name>]`` of ``study.toml``;
    ``ctx.report``: the :class:`~warpdem.report.Report` the chain fills, section by section;
    ``ctx.summary``: key numbers for ``--json``; ``ctx.from_paper``: statistics on the paper's
    numbers only, no simulation.
    """

    def __init__(
        self,
        study: Study,
        *,
        fidelity: str,
        out: Path,
        device: str = "cpu",
        executor: str | None = None,
        workers: int | None = None,
        scheduler: str | None = None,
        from_paper: bool = False,
        max_runs: int | None = None,
        progress: bool = True,
        cache: Path | None = None,
    ):
        self.study = study
        self.fidelity = fidelity
        self.settings = study.settings(fidelity)
        self.out = Path(out)
        self.figures_dir = self.out / "figures"
        self.cache_dir = Path(cache) if cache is not None else self.out / "cache"
        self.device = device
        # default: a local process pool on a CPU; on a GPU the whole queue as batched worlds
        self.executor = executor or (
            "dask" if scheduler else ("batched" if str(device).startswith("cuda") else "local")
        )
        self.workers = workers
        self.scheduler = scheduler
        self.from_paper = from_paper
        self.max_runs = max_runs
        self.progress = progress
        self.report = Report(study.title)
        self.summary: dict[str, Any] = {}
        self.steps: list[dict] = []
        self.checks: list[Check] = []
        self.inventory: list[InventoryRow] = []
        self.notes: list[str] = []
        self.computed = 0
        self.cached = 0
        self.t0 = time.perf_counter()
        self._cache = None
        self.plan = None
        """The chain's :class:`~warpdem.study.plan.StudyPlan` (None: the chain declares none)."""
        self.plan_estimate: dict | None = None
        self._code: dict[str, str] = {}

    # -- data ----------------------------------------------------------------------------------

    def data_path(self, name: str) -> Path:
        if name not in self.study.data:
            raise InputError(
                f"{self.study.root / 'study.toml'}: no data file {name!r} in [data] "
                f"(it has {sorted(self.study.data)})"
            )
        return self.study.data[name]

    def table(self, name: str, numeric: list[str] | None = None):
        """The data file ``name`` of ``[data]`` as a DataFrame (source notes in ``attrs``)."""
        return read_table(self.data_path(name), numeric=numeric)

    def figure_path(self, name: str) -> Path:
        self.figures_dir.mkdir(parents=True, exist_ok=True)
        return self.figures_dir / name

    def copy_run_file(self, record, filename: str, dest: str) -> Path | None:
        """Copy ``filename`` of a finished run's folder into ``figures/dest``; None if absent."""
        if record is None or record.run_dir is None:
            return None
        src = Path(record.run_dir) / filename
        if not src.is_file():
            return None
        dst = self.figure_path(dest)
        shutil.copyfile(src, dst)
        return dst

    # -- runs ----------------------------------------------------------------------------------

    def procedure(self, function: str, module: str = "procedures") -> str:
        """``"<study package>.<module>:<function>"``: a procedure in the study's own folder."""
        return f"{self.study.package}.{module}:{function}"

    def spec(self, procedure: str, params: dict, seed: int):
        """A :class:`~warpdem.run.RunSpec` at this study's fidelity and device."""
        from warpdem.run import RunSpec

        return RunSpec(
            procedure, params=params, seed=int(seed), fidelity=self.fidelity_name, device=self.device
        )

    @property
    def fidelity_name(self) -> str:
        """The fidelity string handed to procedures (``procedure_fidelity`` of the settings)."""
        return str(self.settings.get("procedure_fidelity", self.fidelity))

    def cache(self):
        from warpdem.run import RunCache

        if self._cache is None:
            self._cache = RunCache(self.cache_dir)
        return self._cache

    def close(self) -> None:
        if self._cache is not None:
            self._cache.close()
            self._cache = None

    def run(self, step: str, specs: list, labels: list[str] | None = None) -> list:
        """Run ``specs`` (cached in ``<out>/cache``) and return their records in order.

        With a run budget (``max_runs``), only as many not-yet-finished runs as the budget has left
        are computed; then :class:`StudyStopped` is raised (the finished ones stay cached)."""
        from warpdem.run import run_all

        if self.from_paper:
            raise StudyError(f"{step}: no simulation in --from-paper mode (a chain bug)")
        labels = labels or [f"{step} {i + 1}" for i in range(len(specs))]
        if self.plan is not None:
            self.plan.start(step, [s.key() for s in specs])
        cache = self.cache()
        known = cache.lookup([s.key() for s in specs])
        todo = [s for s in specs if not (s.key() in known and known[s.key()].status in ("done", "failed"))]
        stop = False
        if self.max_runs is not None:
            left = max(0, self.max_runs - self.computed)
            if len(todo) > left:
                keep = {s.key() for s in todo[:left]}
                specs_now = [s for s in specs if s.key() not in {t.key() for t in todo} or s.key() in keep]
                stop = True
            else:
                specs_now = specs
        else:
            specs_now = specs
        records = []
        if specs_now:
            with self._stage(step, specs_now, labels, specs, todo, cache):
                records = run_all(
                    specs_now,
                    cache,
                    executor=self.executor,
                    workers=self.workers,
                    scheduler=self.scheduler,
                    progress=self.progress,
                )
        by_key = {r.key: r for r in records}
        for spec, label in zip(specs, labels, strict=True):
            rec = by_key.get(spec.key())
            if rec is None:
                continue
            if rec.cached:
                self.cached += 1
            else:
                self.computed += 1
            self.inventory.append(
                InventoryRow(
                    step=step,
                    label=label,
                    key=rec.key,
                    procedure=spec.procedure.rpartition(":")[2],
                    seed=spec.seed,
                    fidelity=spec.fidelity,
                    device=rec.device or spec.device,
                    status=rec.status,
                    cached=bool(rec.cached),
                    wall_s=rec.wall_s,
                    host=rec.host,
                    code_version=spec.code_version,
                    params=dict(spec.params),
                )
            )
        if stop:
            raise StudyStopped(
                f"run budget of {self.max_runs} new runs spent during {step!r}: {self.computed} runs "
                f"computed, cached in {self.cache_dir}; run the study again to go on"
            )
        return [by_key[s.key()] for s in specs]

    def _stage(self, step: str, specs_now: list, labels: list[str], specs: list, todo: list, cache):
        """The progress stage of one batch: the step, the study's runs so far, the runs' labels and
        the recorded wall times of earlier runs of the same procedure, fidelity and device; with a
        plan, the study's planned total and the time its later steps will take."""
        from warpdem.calib.cost import DEFAULT_RUN_S
        from warpdem.run.progress import kind_of, stage

        todo_keys = {s.key() for s in todo}
        kinds = {s.key(): kind_of(s) for s in specs_now if s.key() in todo_keys}
        later = self.plan.later() if self.plan is not None else []
        history: dict[str, list[float]] = {}
        records = cache.records("done") if kinds or self.plan is not None else []
        if kinds:
            wanted = set(kinds.values())
            for rec in records:
                k = kind_of(rec.spec)
                if k in wanted and rec.wall_s is not None and rec.key not in todo_keys:
                    history.setdefault(k, []).append(float(rec.wall_s))
        planned = {}
        if self.plan is not None:
            from warpdem.calib.cost import RECENT
            from warpdem.study.plan import recent_walls

            total, least = self.plan.count()
            runs = self.plan.to_compute(
                later, done={r.key: r for r in records}, kind=self._kind, current_code=self._code_version
            )
            # the step's runs a run budget leaves out of this batch come next (in a later invocation)
            now = {s.key() for s in specs_now}
            left_out: dict[str, int] = {}
            for s in todo:
                if s.key() not in now:
                    left_out[kind_of(s)] = left_out.get(kind_of(s), 0) + 1
            if left_out:
                runs = [list(left_out.items()), *runs]
            wanted = {k for step_runs in runs for k, _ in step_runs} | set(kinds.values())
            planned = {
                "workers": self._workers(len(kinds)) if kinds else None,
                "planned": total,
                "planned_about": least < total,
                "later": runs,
                "later_workers": [self._workers(sum(n for _, n in r)) for r in runs],
                "recent": recent_walls(records, wanted, kind_of),
                "recent_limit": RECENT,
                "assumed": {k: DEFAULT_RUN_S for k in wanted},
            }
        return stage(
            step,
            runs_before=self.computed + self.cached,
            cached_before=self.cached,
            started=self.t0,
            labels={s.key(): label for s, label in zip(specs, labels, strict=True)},
            kinds=kinds,
            history=history,
            **planned,
        )

    # -- the plan ------------------------------------------------------------------------------

    def plan_from(self, chain) -> None:
        """The plan of the chain module ``chain`` (its ``plan(ctx)``, when it has one), before its
        ``run(ctx)``; none in ``--from-paper`` mode (no run)."""
        fn = getattr(chain, "plan", None)
        if fn is not None and not self.from_paper:
            self.set_plan(fn(self))

    def set_plan(self, steps: list) -> None:
        """Keep the chain's plan (the :class:`~warpdem.study.plan.PlannedStep` list its ``plan(ctx)``
        returns) and print it with its time estimate."""
        from warpdem.run.progress import say
        from warpdem.study.plan import StudyPlan

        self.plan = StudyPlan(steps, previous=self._previous_keys())
        est, assumed = self._estimate(self.plan.steps, self.cache().records("done"))
        self.plan_estimate = est.to_dict() | {"text": est.text(), "assumed": assumed}
        say(
            f"== study {self.study.name} ({self.fidelity}): {self.plan.text()} | {est.text()}",
            enabled=self.progress,
        )

    def plan_summary(self) -> dict | None:
        """The plan for ``summary.json``: planned and requested runs per step, the estimate made
        before the first run (None: no plan)."""
        if self.plan is None:
            return None
        return self.plan.to_dict() | {"estimate": self.plan_estimate}

    def _kind(self, procedure: str) -> str:
        """What a run of ``procedure`` of this study runs (:func:`warpdem.run.progress.kind_of`)."""
        return f"{procedure}|{self.fidelity_name}|{self.device}"

    def _code_version(self, procedure: str) -> str:
        from warpdem.run.spec import code_version

        if procedure not in self._code:
            self._code[procedure] = code_version(procedure)
        return self._code[procedure]

    def _workers(self, n_runs: int) -> int:
        """How many runs of a batch of ``n_runs`` the executor runs at once (as the backends
        choose it)."""
        from warpdem.run.backends import BATCH_WORLDS

        if self.executor == "serial":
            return 1
        if self.executor == "batched":
            return max(1, min(self.workers or BATCH_WORLDS, n_runs))
        return max(1, min(self.workers or os.cpu_count() or 1, max(n_runs, 1)))

    def _estimate(self, steps: list, records: list):
        """:meth:`StudyPlan.estimate` of ``steps`` from the cache's finished ``records``."""
        from warpdem.run import costs
        from warpdem.run.progress import kind_of
        from warpdem.study.plan import run_seconds

        kinds = {self._kind(p) for s in steps for p in s.runs}
        timing = run_seconds(records, kinds, kind_of)
        ledger = {}
        for proc in {p for s in steps for p in s.runs}:
            if self._kind(proc) not in timing:  # never run in this cache: this machine's ledger
                hit = costs.lookup_latest(proc, self.fidelity_name, self.device)
                if hit is not None:
                    ledger[self._kind(proc)] = hit[:2]
        return self.plan.estimate(
            steps,
            done={r.key: r for r in records},
            timing=timing,
            kind=self._kind,
            current_code=self._code_version,
            workers=self._workers,
            ledger=ledger,
        )

    def _previous_keys(self) -> dict[str, list[str]]:
        """step -> the run keys the previous invocation of this study at this fidelity requested
        there (its ``summary.json`` in the output folder; empty without one)."""
        try:
            prev = json.loads((self.out / "summary.json").read_text())
        except (OSError, ValueError):
            return {}
        if not isinstance(prev, dict) or prev.get("fidelity") != self.fidelity:
            return {}
        steps = (prev.get("plan") or {}).get("steps") if isinstance(prev.get("plan"), dict) else None
        out = {}
        for s in steps or []:
            if isinstance(s, dict) and isinstance(s.get("step"), str) and isinstance(s.get("keys"), list):
                out[s["step"]] = [k for k in s["keys"] if isinstance(k, str)]
        return out

    # -- results -------------------------------------------------------------------------------

    def check(self, name: str, ok: bool, detail: str = "") -> bool:
        """Record one of the study's own sanity checks (it does not stop the study)."""
        self.checks.append(Check(name, bool(ok), detail))
        return bool(ok)

    def note(self, text: str) -> None:
        """A note on what is simplified or assumed, gathered into the report's notes section."""
        if text not in self.notes:
            self.notes.append(text)

    def step(self, name: str, **numbers) -> None:
        """Mark a step of the chain as done, with its key numbers (for ``--json``)."""
        self.steps.append({"step": name, "seconds": round(time.perf_counter() - self.t0, 3), **numbers})

    @staticmethod
    def finite(v) -> float | None:
        try:
            v = float(v)
        except (TypeError, ValueError):
            return None
        return v if math.isfinite(v) else None
