"""Diagnosis: which physical effect is missing (``calibration.md`` §3.2, ``calibration-anchors.md``
§3.5–3.6).

At the current calibration theta (the spec's free coefficients):

1. whitened residuals r = (y - eta) / u_val and sensitivities J0 = d eta / d theta / u_val, J_k =
   d eta / d phi_k / u_val of every candidate effect k (one scalar phi_k each, 0 = off), by finite
   differences over simulations with common random numbers (one batch for all of them);
2. projection of what the calibrated coefficients can absorb: J~_k = (I - J0 J0^+) J_k, r~ likewise;
3. the score (Lagrange-multiplier) statistic LM_k = (J~_k' r~)^2 / (J~_k' J~_k) ~ chi^2(1) under
   "nothing missing", its p value and the Bonferroni-adjusted q over the candidates;
4. nested refits of the candidates (theta and phi_k together; linearised, then checked by a
   simulation of the refitted point when ``verify``): chi^2, Delta chi^2, Delta AIC = Delta chi^2 + 2,
   Delta BIC = Delta chi^2 + ln n, leave-one-condition-out cross-validated RMSE, phi_k with its
   95 % interval and whether the effect's parameter then lies in its plausible range;
5. collinearity: |cos(J~_a, J~_b)| > ``collinear`` means the tests cannot tell a from b; the test
   that would separate them is the one (of the spec's tests) whose simulated sensitivities make the
   projected columns least collinear.

Verdict: ``effect_found`` (one admissible candidate explains the residual), ``indistinguishable``
(the best is collinear with another admissible one), ``nothing_missing`` (no candidate is
significant and the residuals are inside the uncertainty band), ``unexplained`` (the residuals are
outside the band but no candidate of the catalogue explains them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from warpdem.calib.linear_tests import (  # noqa: F401 (lstsq: also read from here)
    collinearity,
    loo_rmse,
    lstsq,
    nested_linear,
    project_out,
    score_statistics,
)
from warpdem.calib.spec import EffectSpec, Evaluator, Expression, Free, ModelSpec, Point

__all__ = [
    "CANDIDATE_FORMS",
    "rank_candidates",
    "Candidate",
    "candidates_for",
    "project_out",
    "score_statistics",
    "nested_linear",
    "loo_rmse",
    "collinearity",
    "decide",
    "Diagnosis",
    "diagnose",
]


def _catalogue_forms() -> dict[str, tuple[str, str]]:
    from warpdem.effects.catalogue import CATALOGUE

    return {e.name: e.diagnosis for e in CATALOGUE if e.diagnosis}


CANDIDATE_FORMS = _catalogue_forms()
"""How diagnosis parametrises each catalogue effect by one scalar phi (0 = off): the parameter it
sets and its form in phi and the conditions, as each effect declares it (``Effect.diagnosis``;
cohesion grows with moisture, H = moisture / 100; ``Effect.switch``: an effect that is on or off).
A view of the catalogue: a registered effect (a user's too) is read from its own ``diagnosis``
and ``switch``."""


@dataclass
class Candidate:
    """One candidate effect with its scalar phi."""

    effect: str
    parameter: str
    form: str
    step: float
    """Finite-difference step of phi."""
    bounds: tuple[float, float]
    """Physically allowed phi (from the parameter's limits)."""
    plausible: tuple[float, float]
    """Plausible range of the *parameter* (the effect's own)."""
    scale: float
    """max over the conditions of |parameter| at phi = 1."""
    switch: bool = False
    fixed: dict = field(default_factory=dict)
    scale_min: float | None = None
    """min over the conditions of the parameter at phi = 1 (None: same as ``scale``)."""
    condition_free: bool | None = None
    """``[candidates.NAME] condition_free``: whether its parameters ignore the conditions (None:
    decided from its form and effect, :func:`warpdem.calib.screen.condition_free`)."""

    @property
    def phi(self) -> str:
        return f"phi_{self.effect}"

    def effect_spec(self) -> EffectSpec:
        params = {self.parameter: Expression(self.form.replace("phi", self.phi), f"candidate {self.effect}")}
        params |= {k: Expression(v, f"candidate {self.effect}.{k}") for k, v in self.fixed.items()}
        return EffectSpec(self.effect, params)

    def free(self, value: float = 0.0) -> Free:
        return Free(self.phi, value, self.bounds, self.step)

    def parameter_range(self, phi: float) -> tuple[float, float]:
        """Range of the effect's parameter over the conditions at ``phi`` (forms linear in phi)."""
        lo = self.scale if self.scale_min is None else self.scale_min
        a, b = phi * lo, phi * self.scale
        return (min(a, b), max(a, b))


def candidates_for(spec: ModelSpec, summary, names=None, step_fraction: float = 0.5) -> list[Candidate]:
    """The candidates to test: every registered effect marked a candidate and not already enabled
    in ``spec`` (:func:`warpdem.effects.candidate_names`; or ``names``), parametrised by
    each effect's own ``diagnosis`` and ``switch`` (:data:`CANDIDATE_FORMS`; by default its first
    parameter as a constant), by the spec's ``[candidates.NAME]`` tables (``parameter``, ``form``,
    ``step``, ``fixed``, ``enabled = false``). The finite-difference step takes the parameter to
    ``step_fraction`` of the way to the far end of its plausible range (big steps: DEM is noisy)."""
    from warpdem import effects as registry

    enabled = {e.name for e in spec.effects}
    pool = names if names is not None else registry.candidate_names(enabled)
    conds = [c for c in summary.columns if c not in ("test", "response", "n", "mean", "sd", "u")]
    envs = [
        {c: float(v) for c, v in zip(conds, row) if not math.isnan(float(v))}
        for row in summary[conds].to_numpy()
    ]
    out = []
    for name in pool:
        eff = registry.get(name)
        user = dict(spec.candidates.get(name, {}))
        if user.get("enabled", True) is False:
            continue
        param, form = eff.diagnosis or (eff.parameters[0].name, "phi")
        param = user.get("parameter", param)
        form = user.get("form", form)
        p = next((q for q in eff.parameters if q.name == param), None)
        if p is None:
            continue
        expr = Expression(form.replace("phi", "phi_"), f"[candidates.{name}].form")
        at_one = [abs(expr(env | {"phi_": 1.0})) for env in envs] or [1.0]
        scale, scale_min = (max(at_one) or 1.0), min(at_one)
        lo, hi = p.limits
        bounds = (
            lo / scale if math.isfinite(lo) else -math.inf,
            hi / scale if math.isfinite(hi) else math.inf,
        )
        far = max(p.plausible, key=lambda v: abs(v - p.default))
        step = float(user.get("step", step_fraction * (far - p.default) / scale or 1.0 / scale))
        switch = bool(eff.switch)
        if switch:
            step = 1.0
        out.append(
            Candidate(
                name,
                param,
                form,
                step,
                bounds,
                tuple(p.plausible),
                scale,
                switch,
                dict(user.get("fixed", {})),
                scale_min,
                _flag(user, name, "condition_free"),
            )
        )
    return out


def _flag(user: dict, name: str, key: str):
    v = user.get(key)
    if v is not None and not isinstance(v, bool):
        from warpdem.errors import InputError

        raise InputError(f"[candidates.{name}].{key} = {v!r} is not allowed: expected true or false")
    return v


# --- the statistical core (pure linear algebra) -------------------------------------------------


def decide(
    rows: list[dict], chi2_base: float, dof: int, *, alpha: float = 0.01, collinear: float = 0.95, cos=None
):
    """The verdict from ranked candidate rows (best first): returns (verdict, group of names)."""
    p_fit = float(stats.chi2.sf(chi2_base, dof)) if dof > 0 else math.nan
    # significance is the score test's q. A simulated refit's likelihood ratio (q_refit) is not
    # used: its chi2 is the least of the few noisy points the refit evaluated, and a pile at a new
    # parameter value is a new random realisation (common random numbers do not carry across a
    # chaotic pile), so it is optimistic by the selection; it is reported with fitted_z. The Delta
    # BIC that must be negative is the refit's where there is one (against the baseline refitted the
    # same way, refits.refit_null), else the linearised refit's
    significant = [r for r in rows if r["admissible"] and r["q"] < alpha and r["delta_bic"] < 0]
    if not significant:
        verdict = "nothing_missing" if (dof <= 0 or p_fit > alpha) else "unexplained"
        return verdict, []
    best = significant[0]
    group = [best["effect"]]
    for r in significant[1:]:
        if cos is not None and cos[best["_index"], r["_index"]] > collinear:
            group.append(r["effect"])
    return ("indistinguishable" if len(group) > 1 else "effect_found"), group


def rank_candidates(cands, r, J0, Jk, sigma, names_free) -> tuple[list[dict], np.ndarray]:
    """The candidate rows, best first, from whitened residuals ``r`` [C], whitened sensitivities
    ``J0`` [C, p] (None for p = 0) and ``Jk`` [C, K], and ``sigma`` [C]: projected score, p, q,
    linearised nested refit (Delta chi2, AIC, BIC, CV RMSE, fitted phi and its interval,
    plausibility); and the |cos| matrix of the projected columns. Pure linear algebra."""
    nC = len(r)
    sc = score_statistics(r, J0, Jk)
    cos = collinearity(sc["J_tilde"])
    K = len(cands)
    rows = []
    for i, c in enumerate(cands):
        nl = nested_linear(r, J0, Jk[:, i], sigma, c.switch)
        phi = nl["phi"]
        d_chi2 = nl["chi2"] - nl["chi2_base"]
        lo, hi = c.parameter_range(phi)
        in_bounds = c.bounds[0] - 1e-12 <= phi <= c.bounds[1] + 1e-12
        plausible = bool(c.plausible[0] - 1e-12 <= lo and hi <= c.plausible[1] + 1e-12) and in_bounds
        ci = (phi - 1.96 * nl["phi_sd"], phi + 1.96 * nl["phi_sd"]) if not c.switch else (1.0, 1.0)
        rows.append(
            {
                "effect": c.effect,
                "parameter": c.parameter,
                "form": c.form,
                "score": float(sc["lm"][i]),
                "p": float(sc["p"][i]),
                "q": float(min(1.0, sc["p"][i] * K)),
                "chi2_base": nl["chi2_base"],
                "chi2": nl["chi2"],
                "delta_chi2": d_chi2,
                "delta_aic": d_chi2 + 2 * (0 if c.switch else 1),
                "delta_bic": d_chi2 + (0 if c.switch else 1) * math.log(nC),
                "cv_rmse_base": nl["cv_rmse_base"],
                "cv_rmse": nl["cv_rmse"],
                "fitted": phi,
                "fitted_sd": nl["phi_sd"],
                "fitted_ci": list(ci),
                "parameter_range": [lo, hi],
                "plausible_range": list(c.plausible),
                "plausible": plausible,
                "admissible": bool(in_bounds),
                "refit": "linearised",
                "d_theta": dict(zip(names_free, map(float, nl["d_theta"]))),
                "switch": c.switch,
                "_index": i,
            }
        )
    rows.sort(key=lambda row: (not row["admissible"], -row["score"]))
    return rows, cos


# --- the workflow over simulations --------------------------------------------------------------


@dataclass
class Diagnosis:
    verdict: str
    candidates: list[dict]
    """Ranked best first: effect, parameter, form, score (LM), p, q, delta_chi2, delta_aic,
    delta_bic, cv_rmse, fitted (phi), fitted_sd, fitted_ci, parameter_range, plausible,
    admissible, ..."""
    group: list[str]
    """The best candidate and those indistinguishable from it."""
    separating: list[dict]
    """For an indistinguishable pair: per test, the |cos| its sensitivities would leave."""
    baseline: dict
    cosines: dict
    runs: int = 0
    runs_cached: int = 0
    residual_patterns: dict = field(default_factory=dict)
    """Per candidate, the linearised change of the simulated means it would bring, the free
    coefficients refitted beside it [response units]."""
    notes: list[str] = field(default_factory=list)
    screen: str = "full"
    """How the candidates' sensitivities were found (:mod:`warpdem.calib.screen`)."""
    seeds_added: list[dict] = field(default_factory=list)
    """What :func:`warpdem.calib.screen_rank.settle` added where a decision was close."""
    left_out: list[dict] = field(default_factory=list)
    """Candidates (and refits) a budget left out: {effect, stage, reason}."""
    cost: dict = field(default_factory=dict)
    """The screen's estimated cost before it ran (:func:`warpdem.calib.cost.estimate`)."""
    forms: list[dict] | None = None
    """The winning effect's moisture-law forms compared by BIC (None: not compared)."""
    null_refit: dict | None = None
    """The reference of the simulated refits' Delta chi2: the baseline refitted the same way
    (:func:`warpdem.calib.refits.refit_null`); None when nothing was refitted."""

    def best(self) -> dict | None:
        return self.candidates[0] if self.candidates else None

    def to_dict(self) -> dict:
        return {
            "verdict": self.verdict,
            "group": self.group,
            "candidates": [{k: v for k, v in c.items() if not k.startswith("_")} for c in self.candidates],
            "separating_tests": self.separating,
            "baseline": self.baseline,
            "cosines": self.cosines,
            "runs": self.runs,
            "runs_cached": self.runs_cached,
            "notes": self.notes,
            "screen": self.screen,
            "seeds_added": self.seeds_added,
            "left_out": self.left_out,
            "cost": self.cost,
            "forms": self.forms,
            "null_refit": self.null_refit,
        }


def diagnose(
    spec: ModelSpec,
    summary,
    *,
    evaluator: Evaluator | None = None,
    candidates: list[Candidate] | None = None,
    names=None,
    alpha: float = 0.01,
    collinear: float = 0.95,
    verify: int = 3,
    refit_iterations: int = 4,
    separate: bool = True,
    cache=None,
    progress: bool = False,
    log=None,
    screen: str = "shared",
    budget_s: float | None = None,
    max_extra_seeds: int = 3,
    on_estimate=None,
    forms: bool = True,
) -> Diagnosis:
    """Diagnose the spec (at its current free values) against the measurement summary.

    Sensitivities by :class:`warpdem.calib.screen.Screen` (``screen="shared"``: a condition-free
    candidate at one condition per test and setup, emulated elsewhere, its error in sigma;
    ``"full"``: 1 + p + K points at every condition x the spec's seeds), then up to
    ``max_extra_seeds`` rounds of seeds where a decision is close (:func:`~warpdem.calib.screen_rank.settle`);
    for each of the ``verify`` best candidates a refit over simulations of at most
    ``refit_iterations`` Levenberg-Marquardt iterations (at most
    :func:`warpdem.calib.calibrate.planned_points` points: one finite-difference batch, then one
    point an iteration with Broyden updates), and, for an
    indistinguishable pair, 3 + p points per other test. ``budget_s``: the candidates screened are
    chosen cheapest first to fit (:func:`~warpdem.calib.cost.within_budget`), refits and seeds only
    while the budget lasts; what it leaves out is in ``left_out``. ``on_estimate(cost, left_out)``
    is called with the estimate before the first run. ``forms``: when the verdict is effect_found,
    compare the winner's moisture-law forms (:func:`warpdem.calib.refits.compare_winning_forms`,
    three refits over simulations)."""
    ev = (evaluator or Evaluator(spec, summary, cache=cache, progress=progress)).with_spec(spec)
    runs0, cached0 = ev.runs, ev.cached
    cands = candidates if candidates is not None else candidates_for(spec, ev.summary, names)
    names_free = list(spec.free)
    theta = spec.values()
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)

    from warpdem.calib.calibrate import _steps
    from warpdem.calib.cost import plan_screen
    from warpdem.calib.screen import Screen
    from warpdem.calib.screen_rank import residual_patterns, settle

    h = _steps(spec, names_free, theta)
    t_start = time.monotonic()
    scr, left_out, cost = plan_screen(
        Screen(ev, spec, cands, theta, h, screen), budget_s, verify, refit_iterations
    )
    cands = scr.cands
    if on_estimate:
        on_estimate(cost, left_out)
    elif log:
        log(f"diagnose: the screen needs {cost['text']}")

    def afford(batches) -> bool:
        if budget_s is None:
            return True
        from warpdem.calib.cost import estimate

        return time.monotonic() - t_start + estimate(ev, batches).seconds <= budget_s

    scr.run()
    p = len(names_free)
    nC = len(y)
    dof = nC - p
    ranked = settle(
        scr,
        y,
        u_meas,
        names_free,
        alpha,
        max_extra_seeds=max_extra_seeds if screen == "shared" else 0,
        afford=afford,
        log=log,
    )
    rows, cos, sigma, added = ranked.rows, ranked.cos, ranked.sigma0, ranked.added
    eta0, K = scr.eta0, len(cands)
    J0 = scr.dEta0 / sigma[:, None] if p else None
    Jk = scr.dEtak / sigma[:, None]
    r = (y - eta0) / sigma
    chi2_now = float(np.sum(r**2))
    patterns = residual_patterns(scr, rows, names_free)

    # refit the top candidates over simulations (nonlinear effects, noise): the real nested models
    from warpdem.calib.refits import compare_winning_forms, refit_top

    def seconds_left():
        return None if budget_s is None else budget_s - (time.monotonic() - t_start)

    notes: list[str] = []
    chi2_ref = nested_linear(r, J0, np.zeros(nC), sigma)["chi2_base"]  # the baseline refitted (linearised)
    null_refit = None
    if verify and rows:
        null_refit = refit_top(
            ev,
            spec,
            scr,
            rows,
            r,
            sigma,
            chi2_now,
            verify,
            refit_iterations,
            left_out,
            seconds_left,
            chi2_ref,
        )

    verdict, group = decide(rows, chi2_ref, dof, alpha=alpha, collinear=collinear, cos=cos)
    separating = []
    if verdict == "indistinguishable" and separate:
        separating = separating_tests(ev, spec, cands, group, theta, h, sigma, J0, Jk, log=log)
    cos_named = {
        cands[i].effect: {cands[j].effect: float(cos[i, j]) for j in range(K) if j != i} for i in range(K)
    }
    baseline = baseline_fit(y, eta0, sigma, chi2_now, dof, names_free)
    found_forms = None
    if forms:
        found_forms = compare_winning_forms(
            spec, ev, verdict, group, rows, cands, refit_iterations=refit_iterations,
            seconds_left=seconds_left, notes=notes, log=log,
        )  # fmt: skip
    return Diagnosis(
        verdict=verdict,
        candidates=rows,
        group=group,
        separating=separating,
        baseline=baseline,
        cosines=cos_named,
        runs=ev.runs - runs0,
        runs_cached=ev.cached - cached0,
        residual_patterns=patterns,
        screen=screen,
        seeds_added=added,
        left_out=left_out,
        cost=cost,
        forms=found_forms,
        notes=notes,
        null_refit=null_refit,
    )


def rows_phi(rows, effect) -> float:
    for r in rows:
        if r["effect"] == effect:
            return r["fitted"]
    return 0.0


def separating_tests(ev: Evaluator, spec, cands, group, theta, h, sigma, J0, Jk, log=None) -> list[dict]:
    """For the two best indistinguishable candidates: per test and response of the spec that was
    not measured (another test, or another response of a measured test: the steel plate of a drop
    test measured on its stalk plate), the |cos| between their projected sensitivities when it is
    added at the measured conditions (one batch of simulations; a measured test's runs come from
    the cache). Lowest first: the first names the measurement that separates them best."""
    import pandas as pd

    a, b = (next(c for c in cands if c.effect == g) for g in group[:2])
    ia, ib = cands.index(a), cands.index(b)
    base = ev.summary
    conds = [c for c in base.columns if c not in ("test", "response", "n", "mean", "sd", "u")]
    out = []
    measured = set(zip(base["test"], base["response"]))
    for test, response in ((t, r) for t, ts in spec.tests.items() for r in ts.responses):
        if (test, response) in measured:
            continue  # measured already: it did not separate them
        rows = base[conds].drop_duplicates().copy()
        rows = rows.assign(test=test, response=response, n=1, mean=np.nan, sd=np.nan, u=np.nan)
        pts = [Point(dict(theta))]
        pts += [Point(dict(theta) | {k: theta[k] + h[k]}) for k in spec.free]
        pts += [Point(dict(theta) | {c.phi: c.step}, (c.effect_spec(),), (c.free(),)) for c in (a, b)]
        try:
            m, _, _ = ev.evaluate(pts, rows=pd.DataFrame(rows))
        except Exception as exc:  # a test that cannot be simulated here names why
            out.append({"test": test, "response": response, "cos": None, "error": str(exc)})
            continue
        s_new = np.full(len(rows), float(np.median(sigma)))
        p = len(spec.free)
        J0n = (
            np.stack([(m[1 + i] - m[0]) / h[k] / s_new for i, k in enumerate(spec.free)], axis=1)
            if p
            else None
        )
        ja = (m[1 + p] - m[0]) / a.step / s_new
        jb = (m[2 + p] - m[0]) / b.step / s_new
        J0a = np.vstack([J0, J0n]) if p else None
        X = np.column_stack([np.concatenate([Jk[:, ia], ja]), np.concatenate([Jk[:, ib], jb])])
        Jt = project_out(J0a, X)
        c = float(collinearity(Jt)[0, 1])
        out.append({"test": test, "response": response, "cos": c})
        if log:
            log(f"diagnose: adding {test}/{response} leaves |cos({a.effect}, {b.effect})| = {c:.3f}")
    out.sort(key=lambda d: (d["cos"] is None, d["cos"] if d["cos"] is not None else 2.0))
    return [d | {"separates": a.effect + " / " + b.effect} for d in out]


def baseline_fit(y, eta0, sigma, chi2: float, dof: int, names_free, *, skip_nan: bool = False) -> dict:
    """The calibrated baseline's fit as a diagnosis reports it: chi2, dof, chi2/dof, its p value,
    the RMSE [response units] (``skip_nan``: over the conditions that have a simulated mean), the
    conditions and those beyond 2 sigma, and the free coefficients."""
    mean = np.nanmean if skip_nan else np.mean
    return {
        "chi2": chi2,
        "dof": dof,
        "chi2_dof": chi2 / dof if dof > 0 else math.nan,
        "p_fit": float(stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan,
        "rmse": float(np.sqrt(mean((y - eta0) ** 2))),
        "conditions": len(y),
        "conditions_failing": int(np.sum(np.abs(y - eta0) > 2 * sigma)),
        "free": names_free,
    }
