"""Evaluation of a model specification over simulations: a :class:`Point` (free-coefficient values
and extra effects) simulated at every measured condition x the spec's seeds through the run cache
(:mod:`warpdem.run`), with the simulations' scatter pooled per test and response
(:func:`pooled_sim_uncertainty`) into u_sim.
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from warpdem.calib.spec import ModelSpec, _file_digest, _isnan, _worker_died, sim_sd_lookup
from warpdem.calib.spec_check import check_measured_conditions
from warpdem.errors import InputError, RunsFailedError

__all__ = ["Point", "Evaluator", "pooled_sim_uncertainty"]


@dataclass(frozen=True)
class Point:
    """One model variant to simulate at every condition: free-coefficient values and effects
    (the spec's own, replaced by name by ``effects``)."""

    values: dict = field(default_factory=dict)
    effects: tuple = ()
    """Extra :class:`EffectSpec` objects (replace the spec's effect of the same name)."""
    free: tuple = ()
    """Extra :class:`Free` coefficients the extra effects use."""
    seeds: int | None = None
    """Seeds of this point (the first ``seeds`` of the spec's: common random numbers with the
    points that have more); None: the spec's ``seeds``."""


@dataclass
class _Tally:
    """What the evaluators of one session (an :class:`Evaluator` and every :meth:`Evaluator.with_spec`
    of it) asked for, counted together."""

    runs: int = 0
    cached: int = 0
    failed: int = 0
    records: dict = field(default_factory=dict)


class Evaluator:
    """Simulates a :class:`ModelSpec` at the conditions of a :class:`~warpdem.calib.measurements.Measurements`
    summary: every point x condition x seed is one cached run of :func:`run_condition`; all points
    of one call are run in one batch (parallel). Seeds are shared between points (common random
    numbers), so differences between points are sharper than their scatter.

    The spec is fixed (:attr:`spec` is read-only): to simulate another spec with the same session
    (summary, run cache, executor, counts of runs), take :meth:`with_spec`.

    A specification that reads a condition the summary lacks (a moisture law on measurements
    without a ``moisture`` column) is refused here, before any run, and again for each point's
    added effects (:func:`~warpdem.calib.spec_check.check_measured_conditions`)."""

    def __init__(
        self,
        spec: ModelSpec,
        summary,
        *,
        cache=None,
        progress: bool = False,
        executor=None,
        strict: bool = False,
    ):
        self._spec = spec
        self.strict = strict
        """Raise :class:`~warpdem.errors.RunsFailedError` when a run of a batch fails (the commands:
        no verdict on missing runs); False: a failed run's value is NaN (design studies)."""
        self.summary = summary.reset_index(drop=True)
        self.cache = Path(cache) if cache else spec.cache_root()
        self.progress = progress
        self.executor = executor or spec.executor
        self._tally = _Tally()
        self.condition_columns = [
            c for c in self.summary.columns if c not in ("test", "response", "n", "mean", "sd", "u")
        ]
        check_measured_conditions(spec, self.summary)

    @property
    def spec(self) -> ModelSpec:
        """The specification this evaluator simulates (read-only: see :meth:`with_spec`)."""
        return self._spec

    def with_spec(self, spec: ModelSpec) -> Evaluator:
        """This evaluator for ``spec`` (``self`` when ``spec`` is already its spec), leaving this one
        as it is. Shared with this one: what belongs to the session, the measurement summary and
        its condition columns, the run cache, executor, progress and ``strict`` it was made with
        (for a cache or executor not given: those of the spec it was made for), and the tally:
        :attr:`runs`, :attr:`cached`, :attr:`failed` and :attr:`records` count the runs of every
        evaluator of the session together, so a caller's counts before and after a call include
        what the call asked for. From ``spec``: everything read per evaluation, the runs' requests
        (effects, values, fidelity, device, base seed, seeds), the workers and scheduler of the
        batch, the responses' fields and the ``sim_sd`` prior. ``spec``'s measured conditions are
        checked at each evaluation, before any run (:meth:`run_specs`). A shallow copy: a
        subclass's own mutable attributes (a list, a dict) are shared with this one, its numbers
        and strings are copies that then go their own way (count in :attr:`runs` and the other
        tallies, which are shared)."""
        if spec is self._spec:
            return self
        out = copy.copy(self)
        out._spec = spec
        return out

    @property
    def runs(self) -> int:
        """Runs requested so far by this session's evaluators (cached or not)."""
        return self._tally.runs

    @property
    def cached(self) -> int:
        """Runs of :attr:`runs` served from the cache."""
        return self._tally.cached

    @property
    def failed(self) -> int:
        """Runs that failed (their value is left out), a done run whose response is not a number
        included."""
        return self._tally.failed

    @property
    def records(self) -> dict:
        """Every run this session's evaluators asked for, by key, as first returned (``cached``
        False: computed by this session)."""
        return self._tally.records

    def _conditions(self, row) -> dict:
        return {c: float(row[c]) for c in self.condition_columns if not _isnan(float(row[c]))}

    def run_specs(self, spec: ModelSpec, values: dict, rows=None, seeds: int | None = None) -> list[list]:
        from warpdem.run import RunSpec

        files = [[str(f), _file_digest(f)] for f in spec.resolved_effect_files()]
        check_measured_conditions(spec, self.summary, coefficients=values or ())  # a point's effects too
        out = []
        for _, row in (self.summary if rows is None else rows).iterrows():
            req = spec.request(row["test"], self._conditions(row), values)
            req["effect_files"] = files
            out.append(
                [
                    RunSpec(
                        "warpdem.calib.runner:run_condition",
                        scene=row["test"],
                        params=req,
                        seed=spec.base_seed + k,
                        fidelity=spec.fidelity,
                        device=spec.device,
                    )
                    for k in range(spec.seeds if seeds is None else seeds)
                ]
            )
        return out

    def evaluate(self, points: list[Point], rows=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean, sd, n) per point and condition, shapes [P, C]; sd is NaN with one seed."""
        values = self.values(points, rows)
        P, C = values.shape[:2]
        n = np.sum(np.isfinite(values), axis=2)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(values, axis=2)
            sd = np.where(n > 1, np.nanstd(values, axis=2, ddof=1), np.nan)
        return mean, sd, n

    def values(self, points: list[Point], rows=None) -> np.ndarray:
        """The result of every seed, shape [P, C, seeds]; NaN for a failed run."""
        from warpdem.run import result_value, run_all

        summary = self.summary if rows is None else rows.reset_index(drop=True)
        grid = []
        for p in points:
            spec = self.spec
            for e in p.effects:
                spec = spec.with_effect(e, list(p.free))
            grid.append(self.run_specs(spec, p.values, summary, self._seeds(p)))
        flat = [s for per_point in grid for per_cond in per_point for s in per_cond]
        records = run_all(
            flat,
            self.cache,
            executor=self.executor,
            workers=self.spec.workers,
            scheduler=self.spec.scheduler,
            progress=self.progress,
        )
        # a run whose worker was killed (Ctrl-C, a killed job, out of memory) did not fail on its own:
        # compute it again instead of serving the failure from the cache
        died = {r.spec.key(): r.spec for r in records if r.status == "failed" and _worker_died(r)}
        if died:
            again = run_all(
                list(died.values()),
                self.cache,
                executor=self.executor,
                workers=self.spec.workers,
                scheduler=self.spec.scheduler,
                progress=self.progress,
                retry_failed=True,
            )
            fresh = {r.spec.key(): r for r in again}
            records = [fresh.get(r.spec.key(), r) for r in records]
        by_key = {r.spec.key(): r for r in records}
        for k, r in by_key.items():
            self.records.setdefault(k, r)
        # a run shared by several conditions (same simulation) counts once
        self._tally.runs += len(by_key)
        self._tally.cached += sum(bool(r.cached) for r in by_key.values())
        out = np.full((len(points), len(summary), max([self._seeds(p) for p in points] or [1])), np.nan)
        unmeasured: dict[str, dict] = {}  # done runs whose response is not a number: failed too
        for i, per_point in enumerate(grid):
            for j, per_cond in enumerate(per_point):
                test, resp = summary.loc[j, "test"], summary.loc[j, "response"]
                field_ = self.spec.tests[test].responses.get(resp)
                if field_ is None:
                    raise InputError(
                        f"{self.spec._name()}: test {test!r} has no response {resp!r} "
                        f"(its responses: {sorted(self.spec.tests[test].responses)})"
                    )
                for k, s in enumerate(per_cond):
                    rec = by_key[s.key()]
                    if rec.status == "done":
                        v = result_value(rec.result, field_)
                        out[i, j, k] = math.nan if v is None else float(v)
                        if not math.isfinite(out[i, j, k]) and s.key() not in unmeasured:
                            why = rec.result.get("silhouette_error") or rec.result.get("measurement_error")
                            unmeasured[s.key()] = {
                                "test": str(test),
                                "conditions": self._conditions(summary.loc[j]),
                                "seed": s.seed,
                                "key": s.key(),
                                "error": f"response {resp!r} ({field_}) is {v!r}, not a number"
                                + (f": {why}" if why else ""),
                            }
        self._tally.failed += sum(r.status != "done" for r in by_key.values()) + len(unmeasured)
        if self.strict and (unmeasured or any(r.status != "done" for r in by_key.values())):
            failures = self._failures(grid, summary, by_key) + list(unmeasured.values())
            raise RunsFailedError(failures, len(by_key), self.spec._name())
        return out

    def _failures(self, grid, summary, by_key) -> list[dict]:
        """One entry per failed run: its test, the conditions of its first row, seed, key, error."""
        out, seen = [], set()
        for per_point in grid:
            for j, per_cond in enumerate(per_point):
                for s in per_cond:
                    rec = by_key[s.key()]
                    if rec.status == "done" or s.key() in seen:
                        continue
                    seen.add(s.key())
                    row = summary.loc[j]
                    out.append(
                        {
                            "test": str(row["test"]),
                            "conditions": self._conditions(row),
                            "seed": s.seed,
                            "key": s.key(),
                            "error": rec.error or rec.status,
                        }
                    )
        return out

    def _seeds(self, point: Point) -> int:
        if point.seeds is None:
            return self.spec.seeds
        if isinstance(point.seeds, bool) or not isinstance(point.seeds, int) or point.seeds < 1:
            raise InputError(f"Point.seeds = {point.seeds!r} is not allowed: expected an integer >= 1")
        return point.seeds

    def sim_uncertainty(self, sd: np.ndarray, n: np.ndarray, rows=None) -> np.ndarray:
        """u_sim of each condition's simulated mean: the scatter over seeds pooled per test and
        response (a few seeds per condition give a poor sd each) with the spec's ``sim_sd`` prior
        (:func:`pooled_sim_uncertainty`), over sqrt(n); 0 where nothing is known."""
        summary = self.summary if rows is None else rows.reset_index(drop=True)
        n = np.asarray(n)
        u = pooled_sim_uncertainty(
            summary, [(np.asarray(sd, float), n)], n, self.spec.sim_sd, self.spec.sim_sd_dof
        )
        return np.where(np.isfinite(u), u, 0.0)


def pooled_sim_uncertainty(
    summary, scatter: list, n: np.ndarray, prior: dict | None = None, prior_dof: int = 0
) -> np.ndarray:
    """u_sim [C] of a point simulated with ``n`` [C] seeds from the seed scatter of several points,
    ``scatter`` = [(sd [C], n [C]), ...]: the variance pooled per test and response with n - 1
    degrees of freedom each, conditions that share their runs (equal sd within a point) counted
    once, plus the spec's ``sim_sd`` prior of the test and response (``prior``, keyed as
    ModelSpec.sim_sd: ``"test.response"`` before ``"response"``) worth ``prior_dof``; over
    sqrt(n). With no scatter at all, the prior alone;
    NaN where nothing is known of a response."""
    keys = (summary["test"].astype(str) + "/" + summary["response"].astype(str)).to_numpy()
    test = summary["test"].astype(str).to_numpy()
    resp = summary["response"].astype(str).to_numpy()
    prior = prior or {}
    out = np.full(len(keys), np.nan)
    for g in set(keys):
        sel = np.flatnonzero(keys == g)
        s0 = sim_sd_lookup(prior, test[sel[0]], resp[sel[0]])
        ss, dof = (prior_dof * s0**2, prior_dof) if s0 is not None else (0.0, 0)
        for sd_p, n_p in scatter:
            seen = set()
            for c in sel:
                if not (n_p[c] > 1 and np.isfinite(sd_p[c])):
                    continue
                tag = float(f"{sd_p[c]:.12g}")
                if tag in seen:
                    continue
                seen.add(tag)
                ss += (n_p[c] - 1) * sd_p[c] ** 2
                dof += n_p[c] - 1
        if dof > 0:
            out[sel] = math.sqrt(ss / dof) / np.sqrt(np.maximum(n[sel], 1))
        elif s0 is not None:
            out[sel] = s0 / np.sqrt(np.maximum(n[sel], 1))
    return out
