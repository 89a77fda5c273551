"""The whole hidden-effect story at a budget of simulations (``calibration.md`` §5):
compare -> diagnose -> add -> recalibrate -> compare, with a small design and local surrogates in
place of finite differences and Levenberg-Marquardt over simulations.

Why: at ``smoke`` fidelity one DEM run costs tens of CPU seconds; the direct workflow
(``calibrate`` then ``diagnose`` with refits over simulations) needs about a thousand runs. The
route here needs about a hundred, and every number it reports as "before" or "after" is measured on
real DEM runs at the parameters the surrogate proposed, with the runs' own scatter in u_val:

1. **baseline calibration on a design** (:func:`design_calibrate`): a 2-level factorial in the
   free coefficients (plus a centre point) around their start, one seed per corner, the spec's
   seeds at the centre; per condition a linear surrogate eta_c(theta) = a_c + b_c . (theta -
   theta_0) by least squares; the weighted chi^2 of the surrogate minimised within the bounds and a
   trust box (``trust`` half-widths); then the **real** simulation of the proposed point (the
   spec's seeds). A proposal on the edge of the trust box starts another round there.
   Runs of the baseline are shared between conditions that simulate the same thing (no
   moisture-dependent effect: one run per test and seed, :meth:`ModelSpec.request`).
2. **diagnosis** (:func:`~warpdem.calib.story_diagnose.design_diagnose`): the calibrated
   sensitivities J0 are the surrogate's slopes (no new run); each candidate's column J_k is a
   finite difference with common random numbers, (eta(theta^, phi_k = step) - eta(theta^)) /
   step, from the shared diagnosis screen (``docs/diagnosis.md``): a condition-free candidate at
   one condition per test and setup, a moisture-reading one at three moistures per group (over
   the first ``candidate_seeds`` seeds), emulated at the other conditions with the emulator's
   error in its sigma; the projected score test, linearised nested refits, collinearity and the
   verdict are those of :mod:`warpdem.calib.diagnose` / :mod:`warpdem.calib.screen`.
3. **recalibration with the effect** (:func:`secant_refit`): Gauss-Newton in (theta, phi) on the
   Jacobian [J0, J_k] from the linearised nested refit, updated after each real simulation
   (Broyden's rank-one secant update), one simulated point (every condition, the spec's seeds) per
   iteration; the result is the real simulated point with the lowest chi^2.

The price of the shortcuts, stated in the story's result: the surrogate is linear (it is checked,
not trusted: the real runs say where it was wrong); the finite differences are secants over large
steps (DEM is noisy), so the score test sees the effect's average slope; the best of the refit's
real points is kept (with one or two points the selection bias is small against the scatter).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from warpdem.calib.calibrate import Fit, rmse, waterfall_step
from warpdem.calib.compare import Comparison, comparison_from_arrays
from warpdem.calib.diagnose import (
    Candidate,
    Diagnosis,
)
from warpdem.calib.spec import Evaluator, ModelSpec, Point, pooled_sim_uncertainty
from warpdem.calib.story_diagnose import _chi2, _sigma, design_diagnose
from warpdem.errors import InputError

__all__ = [
    "factorial",
    "design_calibrate",
    "design_diagnose",
    "secant_refit",
    "Story",
    "run_story",
    "FAIL_ALPHA",
]

FAIL_ALPHA = 0.01
"""A response "failed" in the baseline's comparison when its chi2 over its conditions has p below
this (the story's RMSE ratio is taken over those responses)."""


def factorial(p: int) -> np.ndarray:
    """A 2-level design in coded units (rows of +-1): the full 2^p factorial for p <= 3, a
    Plackett-Burman design (pyDOE3) beyond."""
    if p < 1:
        return np.zeros((0, 0))
    if p <= 3:
        return np.array(list(itertools.product([-1.0, 1.0], repeat=p)))
    from pyDOE3 import pbdesign

    return np.asarray(pbdesign(p), dtype=float)


def _rank_chi2(y, eta, sigma) -> float:
    """chi^2 for choosing between points: inf where a condition has no finished run (a chi^2 over
    fewer conditions is not comparable)."""
    return _chi2(y, eta, sigma) if np.all(np.isfinite(eta)) else math.inf


@dataclass(frozen=True)
class _RealPoint:
    """A point of the free coefficients simulated for real (every condition, its seeds): the best
    one :func:`design_calibrate` and :func:`secant_refit` keep."""

    rank_chi2: float
    """chi^2 for choosing between points (:func:`_rank_chi2`): inf where a condition has no
    finished run."""
    x: np.ndarray
    """[p] the coefficients' values, in the order of the fit's names (each in its own units)."""
    mean: np.ndarray
    """[C] the simulated mean per condition (response units)."""
    sigma: np.ndarray
    """[C] the residual's sigma, sqrt(u_meas^2 + u_sim^2) (response units)."""
    u_sim: np.ndarray | None = None
    """[C] u_sim of the mean (response units); None where not kept (the secant refit pools it)."""
    sd: np.ndarray | None = None
    """[C] the sd over the point's seeds (response units; NaN with one seed); None where not kept."""
    n: np.ndarray | None = None
    """[C] the point's finished seeds; None where not kept."""


@dataclass
class Surrogate:
    """Per-condition linear model eta = a + B (x - x0) from a design; ``resid_sd`` the pooled
    residual standard deviation of the design's runs about it (scatter + curvature)."""

    names: list[str]
    x0: np.ndarray
    a: np.ndarray
    """[C]"""
    B: np.ndarray
    """[C, p]"""
    resid_sd: float
    dof: int
    points: int

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.a + self.B @ (np.asarray(x, float) - self.x0)


def fit_surrogate(names, X: np.ndarray, Y: np.ndarray, x0: np.ndarray) -> Surrogate:
    """Least squares of every column of Y [N, C] on [1, X - x0] (X [N, p]); NaN runs are left out
    per condition."""
    N, C = Y.shape
    p = X.shape[1]
    D = np.column_stack([np.ones(N), X - x0])
    a, B = np.zeros(C), np.zeros((C, p))
    ss, dof = 0.0, 0
    seen = []
    for c in range(C):
        ok = np.isfinite(Y[:, c])
        if ok.sum() < p + 1:
            a[c], B[c] = np.nan, np.nan
            continue
        coef, *_ = np.linalg.lstsq(D[ok], Y[ok, c], rcond=None)
        a[c], B[c] = coef[0], coef[1:]
        # conditions that share their runs (the baseline at five moistures) count once
        if any(np.array_equal(Y[:, c], Y[:, k], equal_nan=True) for k in seen):
            continue
        seen.append(c)
        e = Y[ok, c] - D[ok] @ coef
        ss += float(e @ e)
        dof += int(ok.sum()) - p - 1
    return Surrogate(
        list(names), np.asarray(x0, float), a, B, math.sqrt(ss / dof) if dof > 0 else math.nan, dof, N
    )


def _minimise(sur: Surrogate, y, sigma, lo, hi) -> np.ndarray:
    """argmin of sum(((y - sur(x)) / sigma)^2) within [lo, hi] (bounded linear least squares)."""
    from scipy.optimize import lsq_linear

    ok = np.isfinite(sur.a)
    A = sur.B[ok] / sigma[ok, None]
    b = (y[ok] - sur.a[ok]) / sigma[ok]
    # in units of the box: the coefficients' scales may differ by orders of magnitude
    w = np.where(hi - lo > 0, hi - lo, 1.0)
    res = lsq_linear(A * w, b, bounds=((lo - sur.x0) / w, (hi - sur.x0) / w))
    return sur.x0 + res.x * w


def _fit_of(spec, names, x, y, eta, sigma, J, chi2_start, rmse_start, history, ev, runs0, cached0) -> Fit:
    dof = len(y) - len(names)
    chi2 = _chi2(y, eta, sigma)
    sd = {}
    if len(names) and J is not None:
        Jw = J / sigma[:, None]
        try:
            cov = np.linalg.pinv(Jw.T @ Jw) * max(1.0, chi2 / dof if dof > 0 else 1.0)
            sd = {k: float(math.sqrt(max(cov[i, i], 0.0))) for i, k in enumerate(names)}
        except np.linalg.LinAlgError:
            sd = {k: math.nan for k in names}
    values = {k: float(v) for k, v in zip(names, x)}
    return Fit(
        spec=spec.with_values(values),
        values=values,
        sd=sd,
        chi2=chi2,
        dof=dof,
        rmse=rmse((y - eta)[np.isfinite(eta)]),
        rmse_start=rmse_start,
        chi2_start=chi2_start,
        iterations=history,
        runs=ev.runs - runs0,
        runs_cached=ev.cached - cached0,
        y=y,
        eta=eta,
        sigma=sigma,
        jac=(J / sigma[:, None]) if J is not None else None,
    )


def design_calibrate(
    spec: ModelSpec,
    summary,
    *,
    evaluator: Evaluator | None = None,
    free: list[str] | None = None,
    rounds: int = 2,
    trust: float = 2.0,
    log=None,
) -> tuple[Fit, Surrogate, dict]:
    """Fit the free coefficients on a linear surrogate of a 2-level design (module docstring, 1).

    Returns (fit at the real simulated point with the lowest chi^2, the last surrogate, the real
    simulation of that point: {mean, sd, n, u_sim}). The half-widths of the design are the
    coefficients' finite-difference steps."""
    ev = (evaluator or Evaluator(spec, summary)).with_spec(spec)
    names = list(spec.free) if free is None else list(free)
    if not names:
        raise InputError(f"{spec._name()}: design calibration needs at least one free coefficient")
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)
    runs0, cached0 = ev.runs, ev.cached
    lo = np.array([spec.free[k].bounds[0] for k in names])
    hi = np.array([spec.free[k].bounds[1] for k in names])
    h = np.array([abs(spec.free[k].fd_step()) for k in names])
    x0 = np.array([spec.values()[k] for k in names])
    base_vals = spec.values()
    history, best, sur = [], None, None
    Xall, Yall = [], []
    scatter = []  # (sd, n) of every point run with several seeds
    for rnd in range(1, max(1, rounds) + 1):
        # the design about x0 (shifted inside the bounds), one seed a corner
        corners = np.clip(x0 + factorial(len(names)) * h, lo, hi)
        pts = [Point(base_vals | dict(zip(names, x0)))]
        pts += [Point(base_vals | dict(zip(names, c)), seeds=1) for c in corners]
        values = ev.values(pts)  # [P, C, S]
        # the surrogate on the first seed of every point (common random numbers) plus the design's
        # earlier rounds
        Xall += [x0] + list(corners)
        Yall += [values[0, :, 0]] + [values[1 + i, :, 0] for i in range(len(corners))]
        sur = fit_surrogate(names, np.array(Xall), np.array(Yall), x0)
        centre = values[0]
        n = np.sum(np.isfinite(centre), axis=1)
        with np.errstate(invalid="ignore"):
            sd = np.where(n > 1, np.nanstd(centre, axis=1, ddof=1), np.nan)
        u_sim = ev.sim_uncertainty(sd, n)
        sigma = _sigma(u_meas, u_sim)
        scatter.append((sd, n))
        mean0 = np.nanmean(centre, axis=1)
        if rnd == 1:
            chi2_start, rmse_start = _chi2(y, mean0, sigma), rmse((y - mean0)[np.isfinite(mean0)])
            history.append(
                {
                    "iteration": 0,
                    "values": dict(zip(names, map(float, x0))),
                    "chi2": chi2_start,
                    "rmse": rmse_start,
                    "kind": "design centre (real)",
                }
            )
        box_lo, box_hi = np.maximum(lo, x0 - trust * h), np.minimum(hi, x0 + trust * h)
        x_new = _minimise(sur, y, sigma, box_lo, box_hi)
        chi2_sur = _chi2(y, sur(x_new), sigma)
        # the real simulation of the proposal
        m, s_, n_ = ev.evaluate([Point(base_vals | dict(zip(names, x_new)))])
        u_new = ev.sim_uncertainty(s_[0], n_[0])
        sig_new = _sigma(u_meas, u_new)
        scatter.append((s_[0], n_[0]))
        chi2_real = _chi2(y, m[0], sig_new)
        history.append(
            {
                "iteration": rnd,
                "values": dict(zip(names, map(float, x_new))),
                "chi2": chi2_real,
                "chi2_surrogate": chi2_sur,
                "rmse": rmse((y - m[0])[np.isfinite(m[0])]),
                "kind": "surrogate proposal (real)",
                "surrogate_resid_sd": sur.resid_sd,
            }
        )
        if log:
            log(
                f"design calibration round {rnd}: {dict(zip(names, np.round(x_new, 4)))}: chi2 surrogate "
                f"{chi2_sur:.3g}, real {chi2_real:.3g}"
            )
        for cand in (
            _RealPoint(_rank_chi2(y, mean0, sigma), x0, mean0, sigma, u_sim, sd, n),
            _RealPoint(_rank_chi2(y, m[0], sig_new), x_new, m[0], sig_new, u_new, s_[0], n_[0]),
        ):
            if best is None or cand.rank_chi2 < best.rank_chi2:
                best = cand
        on_edge = np.any((np.abs(x_new - box_lo) < 1e-9 * (1 + np.abs(x_new))) & (box_lo > lo)) or np.any(
            (np.abs(x_new - box_hi) < 1e-9 * (1 + np.abs(x_new))) & (box_hi < hi)
        )
        if not on_edge:
            break
        x0 = x_new
    x, eta, u_sim, sd, n = best.x, best.mean, best.u_sim, best.sd, best.n
    # the seed scatter of the chosen point, pooled per test and response over every point of the
    # design that ran with several seeds (each round's centre and proposal): one point's own
    # scatter has one degree of freedom per run set, and a test the baseline runs identically at
    # every moisture (the cylinder without a moisture law) has only that one
    pooled = pooled_sim_uncertainty(ev.summary, scatter, n, prior=spec.sim_sd, prior_dof=spec.sim_sd_dof)
    u_sim = np.where(np.isfinite(pooled), pooled, u_sim)  # else the point's own (or the sim_sd prior)
    sigma = _sigma(u_meas, u_sim)
    fit = _fit_of(spec, names, x, y, eta, sigma, sur.B, chi2_start, rmse_start, history, ev, runs0, cached0)
    return fit, sur, {"mean": eta, "sd": sd, "n": n, "u_sim": u_sim}


def secant_refit(
    spec: ModelSpec,
    summary,
    cand: Candidate,
    row: dict,
    sur: Surrogate,
    jk: np.ndarray,
    at: dict,
    *,
    evaluator: Evaluator,
    iterations: int = 2,
    tol: float = 0.05,
    log=None,
) -> Fit:
    """Recalibrate the spec's free coefficients and the candidate's phi together (module
    docstring, 3): Gauss-Newton on [J0 | J_k] with Broyden updates, each iterate simulated for real
    (every condition, the spec's seeds). Returns the fit at the best real point."""
    names = list(sur.names) + [cand.phi]
    spec2 = spec.with_effect(cand.effect_spec(), [cand.free(0.0)])
    ev = evaluator.with_spec(spec2)
    runs0, cached0 = ev.runs, ev.cached
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)
    lo = np.array([spec2.free[k].bounds[0] for k in names])
    hi = np.array([spec2.free[k].bounds[1] for k in names])
    theta = spec.values()
    x_prev = np.array([theta[k] for k in sur.names] + [0.0])
    eta_prev = np.asarray(at["mean"], float)
    sig_prev = _sigma(u_meas, np.asarray(at["u_sim"], float))
    J = np.column_stack([sur.B, jk])  # response units
    x = np.clip(
        np.array([theta[k] + row["d_theta"].get(k, 0.0) for k in sur.names] + [row["fitted"]]), lo, hi
    )
    chi2_start = _chi2(y, eta_prev, sig_prev)
    history = [
        {
            "iteration": 0,
            "values": dict(zip(names, map(float, x_prev))),
            "chi2": chi2_start,
            "rmse": rmse(y - eta_prev),
            "kind": "baseline (real)",
        }
    ]
    best = None
    base_vals = spec2.values()
    # the simulation's seed scatter is pooled per test and response over the calibrated point and
    # every iterate (a point's own 2-seed scatter is too noisy to rank points by, and a point whose
    # two seeds happen to disagree would look better than it is)
    groups = (ev.summary["test"].astype(str) + "/" + ev.summary["response"].astype(str)).to_numpy()
    u_sims = [np.asarray(at["u_sim"], float)]
    tried = []

    def pooled(u_list):
        u2 = np.nanmean(np.vstack([np.square(u) for u in u_list]), axis=0)
        out = np.empty_like(u2)
        for g in set(groups):
            sel = groups == g
            out[sel] = math.sqrt(float(np.nanmean(u2[sel]))) if np.isfinite(u2[sel]).any() else math.nan
        return out

    for it in range(1, max(1, iterations) + 1):
        m, s_, n_ = ev.evaluate([Point(base_vals | dict(zip(names, x)))])
        eta = m[0]
        u_sims.append(ev.sim_uncertainty(s_[0], n_[0]))
        sigma = _sigma(u_meas, pooled(u_sims))
        tried.append((x.copy(), eta))
        chi2 = _chi2(y, eta, sigma)
        history.append(
            {
                "iteration": it,
                "values": dict(zip(names, map(float, x))),
                "chi2": chi2,
                "rmse": rmse((y - eta)[np.isfinite(eta)]),
                "kind": "Gauss-Newton/Broyden step (real)",
            }
        )
        if log:
            log(
                f"refit with {cand.effect}, iteration {it}: {dict(zip(names, [f'{v:.4g}' for v in x]))}: "
                f"chi2 {chi2:.3g} (chi2/dof {chi2 / max(len(y) - len(names), 1):.3g})"
            )
        if best is None or _rank_chi2(y, eta, sigma) < best.rank_chi2:
            best = _RealPoint(_rank_chi2(y, eta, sigma), x.copy(), eta, sigma)
        if it == iterations or chi2 / max(len(y) - len(names), 1) < 1.0:
            break
        # Broyden's update of the Jacobian along the step just simulated, then the next step from
        # the best point
        dx, de = x - x_prev, eta - eta_prev
        known = np.isfinite(de)
        if float(dx @ dx) > 0 and known.any():
            scale = np.where(hi - lo > 0, hi - lo, 1.0)
            dxs = dx / scale
            # rows of conditions without a finished run keep their slopes
            J = J + np.outer(np.where(known, de - J @ dx, 0.0), dxs / scale) / float(dxs @ dxs)
        x_prev, eta_prev = x, eta
        cb, xb, eb, sb = best.rank_chi2, best.x, best.mean, best.sigma
        ok = np.isfinite(eb)
        from scipy.optimize import lsq_linear

        w = np.where(hi - lo > 0, hi - lo, 1.0)
        res = lsq_linear(
            (J[ok] / sb[ok, None]) * w, (y[ok] - eb[ok]) / sb[ok], bounds=((lo - xb) / w, (hi - xb) / w)
        )
        x_next = xb + res.x * w
        if np.all(np.abs(x_next - xb) <= tol * np.abs(w)) and cb / max(len(y) - len(names), 1) < 2:
            break
        x = x_next
    # the best real point under the final pooled scatter
    sigma = _sigma(u_meas, pooled(u_sims))
    x, eta = min(tried, key=lambda p: _rank_chi2(y, p[1], sigma))
    fit = _fit_of(
        spec2, names, x, y, eta, sigma, J, chi2_start, history[0]["rmse"], history, ev, runs0, cached0
    )
    return fit


@dataclass
class Story:
    """Everything :func:`run_story` did, for the report and ``--json``."""

    summary: object
    baseline_fit: Fit
    before: Comparison
    diagnosis: Diagnosis
    added: str | None = None
    fit: Fit | None = None
    after: Comparison | None = None
    waterfall: list[dict] = field(default_factory=list)
    surrogate: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)

    def rmse_by_response(self) -> dict[str, dict]:
        """Per test and response (``"test/response"``): RMSE before and after, their ratio and
        whether the baseline failed there: its chi2 over the response's conditions rejects it at
        :data:`FAIL_ALPHA` (``p_before``). A count of conditions with |E| > 2 u_val would flag a
        well-fitted response of 5 conditions one time in five. Responses in different units
        (degrees, metres) are only comparable one by one."""
        out = {}
        for key, b in self.before.bias.items():
            a = self.after.bias.get(key) if self.after is not None else None
            after = a["rmse"] if a is not None else None
            out[key] = {
                "before": b["rmse"],
                "after": after,
                "ratio": b["rmse"] / after if after else None,
                "failed_before": b["p_fit"] < FAIL_ALPHA,
                "p_before": b["p_fit"],
                "conditions_failing_before": b["failing"],
            }
        return out

    def rmse_ratio(self) -> float:
        """How much lower the error is after the effect: with one response, the overall RMSE's
        ratio; with several (different units), the smallest ratio over the responses where the
        baseline failed (every failing response fell at least this much), else the overall one."""
        if self.after is None:
            return math.nan
        failing = [v for v in self.rmse_by_response().values() if v["failed_before"] and v["after"]]
        if len(self.before.bias) > 1 and failing:
            return min(v["ratio"] for v in failing)
        return self.before.rmse / self.after.rmse if self.after.rmse > 0 else math.nan


def _comparison(ev, fit: Fit, n_sim, u_sim, n_free) -> Comparison:
    return comparison_from_arrays(ev.summary, fit.eta, u_sim, n_sim, ev.condition_columns, n_free=n_free)


def run_story(
    spec: ModelSpec,
    summary,
    *,
    evaluator: Evaluator | None = None,
    names=None,
    candidate_seeds: int = 1,
    rounds: int = 2,
    refit_iterations: int = 3,
    alpha: float = 0.01,
    collinear: float = 0.95,
    separate: bool = True,
    screen: str = "shared",
    log=None,
) -> Story:
    """Calibrate the baseline on a design, compare, diagnose (``screen``: "shared" or "full", see
    :func:`~warpdem.calib.story_diagnose.design_diagnose`), add the best candidate when the verdict
    is ``effect_found``, recalibrate and compare again (module docstring)."""
    ev = evaluator or Evaluator(spec, summary)
    t0 = time.perf_counter()
    r0 = ev.runs
    fit, sur, at = design_calibrate(spec, summary, evaluator=ev, rounds=rounds, log=log)
    before = _comparison(ev, fit, at["n"], at["u_sim"], len(fit.values))
    t1 = time.perf_counter()
    r1 = ev.runs
    diag, cands, Jk = design_diagnose(
        fit.spec,
        summary,
        sur,
        at,
        evaluator=ev,
        names=names,
        candidate_seeds=candidate_seeds,
        alpha=alpha,
        collinear=collinear,
        separate=separate,
        screen=screen,
        log=log,
    )
    t2 = time.perf_counter()
    r2 = ev.runs
    story = Story(
        summary=ev.summary,
        baseline_fit=fit,
        before=before,
        diagnosis=diag,
        surrogate={
            "points": sur.points,
            "resid_sd": sur.resid_sd,
            "dof": sur.dof,
            "slopes": {k: sur.B[:, i].tolist() for i, k in enumerate(sur.names)},
        },
    )
    story.waterfall.append(waterfall_step(fit, "baseline"))
    if diag.verdict == "effect_found":
        top = diag.candidates[0]
        cand = next(c for c in cands if c.effect == top["effect"])
        jk = Jk[:, [c.effect for c in cands].index(cand.effect)]
        fit2 = secant_refit(
            fit.spec, summary, cand, top, sur, jk, at, evaluator=ev, iterations=refit_iterations, log=log
        )
        u_sim = np.sqrt(np.maximum(fit2.sigma**2 - ev.summary["u"].to_numpy(float) ** 2, 0.0))
        n_sim = np.full(len(fit2.eta), fit2.spec.seeds)
        story.added = cand.effect
        story.fit = fit2
        story.after = _comparison(ev, fit2, n_sim, u_sim, len(fit2.values))
        story.waterfall.append(waterfall_step(fit2, f"+ {cand.effect}"))
    t3 = time.perf_counter()
    story.runs = {
        "calibrate": r1 - r0,
        "diagnose": r2 - r1,
        "recalibrate": ev.runs - r2,
        "total": ev.runs - r0,
    }
    story.seconds = {"calibrate": t1 - t0, "diagnose": t2 - t1, "recalibrate": t3 - t2, "total": t3 - t0}
    return story
