"""The hidden-effect story's diagnosis step (:func:`design_diagnose`, ``calibration.md`` §5): the
candidates' sensitivities from the shared diagnosis screen (:class:`warpdem.calib.screen.Screen`,
``docs/diagnosis.md``) at the calibrated point, with the free coefficients' sensitivities J0 taken
from the baseline's design surrogate (no new run for them), then the projected score test,
linearised nested refits, collinearity and the verdict of :mod:`warpdem.calib.diagnose`.

``screen="shared"`` (default): a condition-free candidate is simulated at one condition per test
and setup (one seed), a moisture-reading one at the driest, middle and wettest moisture of each
group (``candidate_seeds`` seeds); the other conditions are emulated and the emulator's error
enters each candidate's sigma; seeds are added where a decision is close
(:func:`warpdem.calib.screen_rank.settle`). ``screen="full"``: each candidate's finite difference at
every condition over ``candidate_seeds`` seeds, paired with the baseline's runs of the same seeds
(common random numbers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from warpdem.calib.compare import residual_sigma
from warpdem.calib.diagnose import (
    Candidate,
    Diagnosis,
    baseline_fit,
    candidates_for,
    decide,
    separating_tests,
)
from warpdem.calib.spec import Evaluator, ModelSpec
from warpdem.errors import InputError

if TYPE_CHECKING:
    from warpdem.calib.story import Surrogate

__all__ = ["design_diagnose"]


def _sigma(u_meas: np.ndarray, u_sim: np.ndarray) -> np.ndarray:
    return residual_sigma(u_meas, u_sim)


def _chi2(y, eta, sigma) -> float:
    ok = np.isfinite(eta)
    return float(np.sum(((y[ok] - eta[ok]) / sigma[ok]) ** 2))


def design_diagnose(
    spec: ModelSpec,
    summary,
    sur: Surrogate,
    at: dict,
    *,
    evaluator: Evaluator,
    names=None,
    candidates: list[Candidate] | None = None,
    candidate_seeds: int = 1,
    alpha: float = 0.01,
    collinear: float = 0.95,
    separate: bool = True,
    screen: str = "shared",
    max_extra_seeds: int = 3,
    log=None,
) -> tuple[Diagnosis, list[Candidate], np.ndarray]:
    """Diagnose at the spec's free values with J0 from the surrogate (module docstring).
    ``at``: the real simulation of that point (:func:`~warpdem.calib.story.design_calibrate`'s
    third result: mean, u_sim, n per condition). Returns (diagnosis, candidates, Jk in response
    units [C, K], the screen's columns, emulated where the screen emulates)."""
    from warpdem.calib.screen import Screen
    from warpdem.calib.screen_rank import residual_patterns, settle

    ev = evaluator.with_spec(spec)
    runs0, cached0 = ev.runs, ev.cached
    cands = candidates if candidates is not None else candidates_for(spec, ev.summary, names)
    if not cands:
        raise InputError(f"{spec._name()}: no candidate effect to test")
    theta = spec.values()
    names_free = list(sur.names)
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)
    eta0 = np.asarray(at["mean"], float)
    nS = int(candidate_seeds)
    h = {k: abs(spec.free[k].fd_step()) for k in names_free}
    scr = Screen(ev, spec, cands, theta, h, screen, cand_seeds=nS)
    n_at = np.asarray(at.get("n", np.full(len(y), spec.seeds)), float)
    scr.run_candidates(eta0, sur.B, np.asarray(at["u_sim"], float), n_at)
    ranked = settle(
        scr,
        y,
        u_meas,
        names_free,
        alpha,
        max_extra_seeds=max_extra_seeds if screen == "shared" else 0,
        log=log,
    )
    rows, cos, sigma, added = ranked.rows, ranked.cos, ranked.sigma0, ranked.added
    Jk = scr.dEtak
    for row in rows:
        row["refit"] = "linearised (design surrogate + finite difference with common random numbers)"
    nC = len(y)
    dof = nC - len(names_free)
    chi2_now = _chi2(y, eta0, sigma)
    # "nothing missing" is judged on the real chi^2 at the calibrated point (the baseline is
    # calibrated already; the surrogate's linearised refit of theta alone would claim what no
    # simulation showed)
    verdict, group = decide(rows, chi2_now, dof, alpha=alpha, collinear=collinear, cos=cos)
    separating = []
    J0 = sur.B / sigma[:, None]
    if verdict == "indistinguishable" and separate:
        separating = separating_tests(
            ev, spec, cands, group, theta, h, sigma, J0, Jk / sigma[:, None], log=log
        )
    K = len(cands)
    baseline = baseline_fit(y, eta0, sigma, chi2_now, dof, names_free, skip_nan=True)
    how = (
        "the shared screen (condition-free candidates at one condition per test and setup, "
        "moisture-reading ones at three moistures, emulated elsewhere, the emulator's error in sigma)"
        if screen == "shared"
        else "one finite difference per candidate at every condition"
    )
    diag = Diagnosis(
        verdict=verdict,
        candidates=rows,
        group=group,
        separating=separating,
        baseline=baseline,
        cosines={
            cands[i].effect: {cands[j].effect: float(cos[i, j]) for j in range(K) if j != i} for i in range(K)
        },
        runs=ev.runs - runs0,
        runs_cached=ev.cached - cached0,
        residual_patterns=residual_patterns(scr, rows, names_free),
        screen=screen,
        seeds_added=added,
        notes=[
            f"sensitivities: J0 from the baseline's design surrogate; the candidates by {how}, over "
            f"{nS} seed(s) with common random numbers (step = the candidate's)"
        ],
    )
    if log:
        log(
            f"diagnosis: {verdict}; ranking "
            + ", ".join(f"{r_['effect']} ({r_['score']:.3g})" for r_ in rows)
        )
    return diag, cands, Jk
