"""Calibration: fit the free coefficients of a model specification to measurements by a direct
optimiser over simulations (damped Gauss–Newton / Levenberg–Marquardt with finite-difference
Jacobians; each iteration is one batch of 1 + p points, run in parallel and cached, with common
random numbers between the points), and the error waterfall.

Weighted least squares: chi^2 = sum_i ((y_i - eta_i) / u_val,i)^2 with u_val^2 = u_meas^2 + u_sim^2
(ASME V&V 20; ``calibration-anchors.md`` §3.2), over the conditions' means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.calib.spec import Evaluator, ModelSpec, Point
from warpdem.errors import InputError, did_you_mean

__all__ = ["Fit", "residuals", "jacobian", "calibrate", "waterfall_step", "rmse"]


def rmse(residual: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(residual))))


@dataclass
class Fit:
    """Result of :func:`calibrate`."""

    spec: ModelSpec
    """The specification with the fitted values."""
    values: dict[str, float]
    sd: dict[str, float]
    """Standard errors of the fitted values (from the last Jacobian)."""
    chi2: float
    dof: int
    rmse: float
    rmse_start: float
    chi2_start: float
    iterations: list[dict] = field(default_factory=list)
    runs: int = 0
    runs_cached: int = 0
    y: np.ndarray | None = None
    eta: np.ndarray | None = None
    sigma: np.ndarray | None = None
    jac: np.ndarray | None = None
    """Whitened Jacobian d eta / d theta / sigma at the fit, shape [C, p]."""

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    def to_dict(self) -> dict:
        return {
            "values": self.values,
            "sd": self.sd,
            "chi2": self.chi2,
            "dof": self.dof,
            "chi2_dof": self.chi2_dof,
            "rmse": self.rmse,
            "rmse_start": self.rmse_start,
            "chi2_start": self.chi2_start,
            "iterations": self.iterations,
            "runs": self.runs,
            "runs_cached": self.runs_cached,
        }


def residuals(evaluator: Evaluator, points: list[Point]):
    """Simulate ``points``; returns (eta [P, C], u_sim [C] of the first point)."""
    mean, sd, n = evaluator.evaluate(points)
    return mean, evaluator.sim_uncertainty(sd[0], n[0])


def jacobian(evaluator: Evaluator, base: dict, names: list[str], steps: dict[str, float], extra=()):
    """Forward differences of the simulated means in the free coefficients ``names`` at ``base``
    (one batch: base + one point per name, plus the ``extra`` points). Returns (eta0 [C],
    dEta [C, p], u_sim [C], etas of the extra points [E, C])."""
    pts = [Point(dict(base))]
    for k in names:
        pts.append(Point(dict(base) | {k: base[k] + steps[k]}))
    pts += list(extra)
    mean, sd, n = evaluator.evaluate(pts)
    d = np.stack([(mean[1 + i] - mean[0]) / steps[k] for i, k in enumerate(names)], axis=1) if names else None
    return mean[0], d, evaluator.sim_uncertainty(sd[0], n[0]), mean[1 + len(names) :]


def _steps(spec: ModelSpec, names, base) -> dict[str, float]:
    out = {}
    for k in names:
        f = spec.free[k]
        h = f.fd_step()
        lo, hi = f.bounds
        if base[k] + h > hi:  # step backwards at an upper bound
            h = -h
        out[k] = h
    return out


def calibrate(
    spec: ModelSpec,
    summary,
    *,
    evaluator: Evaluator | None = None,
    free: list[str] | None = None,
    max_iter: int = 6,
    tol: float = 1e-3,
    cache=None,
    progress: bool = False,
    log=None,
) -> Fit:
    """Fit the free coefficients ``free`` (default: all of the spec's) to the measurement summary
    (:func:`~warpdem.calib.measurements.summarize`). Levenberg–Marquardt on finite differences;
    ``max_iter`` Jacobians at most (each 1 + p simulated points); stops when chi^2 changes by less
    than ``tol`` relative. Bounds are respected by clipping."""
    ev = evaluator or Evaluator(spec, summary, cache=cache, progress=progress)
    ev.spec = spec
    names = list(spec.free) if free is None else list(free)
    for k in names:
        if k not in spec.free:
            raise InputError(
                f"--free {','.join(names)}: {k!r} is not a free coefficient of {spec._name()}; "
                f"its [free] table has {sorted(spec.free)}" + did_you_mean(k, spec.free)
            )
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)
    theta = spec.values()
    lam = 1e-3
    history = []
    runs0, cached0 = ev.runs, ev.cached

    def chi2_of(eta, sigma):
        return float(np.sum(((y - eta) / sigma) ** 2))

    eta, dEta, u_sim, _ = jacobian(ev, theta, names, _steps(spec, names, theta))
    sigma = np.sqrt(u_meas**2 + u_sim**2)
    sigma = np.where(sigma > 0, sigma, 1.0)
    chi2 = chi2_of(eta, sigma)
    chi2_start, rmse_start = chi2, rmse(y - eta)
    history.append({"iteration": 0, "values": dict(theta), "chi2": chi2, "rmse": rmse_start})
    if log:
        log(f"calibrate: start chi2 {chi2:.4g}, RMSE {rmse_start:.4g}, free {names}")
    for it in range(1, max_iter + 1):
        if not names:
            break
        # in units of the finite-difference steps: the coefficients' scales may differ by 1e9
        hs = np.array([abs(_steps(spec, names, theta)[k]) for k in names])
        J = dEta / sigma[:, None] * hs
        r = (y - eta) / sigma
        A, g = J.T @ J, J.T @ r
        accepted = False
        for _ in range(6):
            delta = hs * np.linalg.lstsq(A + lam * np.diag(np.maximum(np.diag(A), 1e-12)), g, rcond=None)[0]
            trial = dict(theta)
            for k, dk in zip(names, delta):
                lo, hi = spec.free[k].bounds
                trial[k] = float(min(max(theta[k] + dk, lo), hi))
            if all(abs(trial[k] - theta[k]) < 1e-12 * (1 + abs(theta[k])) for k in names):
                break
            # the trial point and its finite differences in one batch
            eta_t, dEta_t, u_t, _ = jacobian(ev, trial, names, _steps(spec, names, trial))
            sig_t = np.sqrt(u_meas**2 + u_t**2)
            sig_t = np.where(sig_t > 0, sig_t, 1.0)
            chi2_t = chi2_of(eta_t, sig_t)
            if chi2_t < chi2:
                rel = (chi2 - chi2_t) / max(chi2, 1e-300)
                theta, eta, dEta, sigma, chi2 = trial, eta_t, dEta_t, sig_t, chi2_t
                lam = max(lam / 10, 1e-7)
                accepted = True
                break
            lam *= 10
        history.append(
            {"iteration": it, "values": dict(theta), "chi2": chi2, "rmse": rmse(y - eta), "lambda": lam}
        )
        if log:
            log(f"calibrate: iteration {it}: chi2 {chi2:.4g}, RMSE {rmse(y - eta):.4g}, {theta}")
        if not accepted or rel < tol:
            break
    J = dEta / sigma[:, None] if names else np.zeros((len(y), 0))
    hs = np.array([abs(_steps(spec, names, theta)[k]) for k in names])
    try:
        cov = np.linalg.pinv((J * hs).T @ (J * hs)) * np.outer(hs, hs) if names else np.zeros((0, 0))
    except np.linalg.LinAlgError:
        cov = np.full((len(names), len(names)), np.nan)
    dof = len(y) - len(names)
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    sd = {k: float(math.sqrt(max(cov[i, i] * scale, 0.0))) for i, k in enumerate(names)}
    return Fit(
        spec=spec.with_values(theta),
        values={k: theta[k] for k in names},
        sd=sd,
        chi2=chi2,
        dof=dof,
        rmse=rmse(y - eta),
        rmse_start=rmse_start,
        chi2_start=chi2_start,
        iterations=history,
        runs=ev.runs - runs0,
        runs_cached=ev.cached - cached0,
        y=y,
        eta=eta,
        sigma=sigma,
        jac=J,
    )


def waterfall_step(fit: Fit, label: str) -> dict:
    """One row of the error waterfall: the error after a calibration step."""
    return {
        "step": label,
        "effects": [e.name for e in fit.spec.effects],
        "n_free": len(fit.values),
        "rmse": fit.rmse,
        "chi2_dof": fit.chi2_dof,
        "max_abs_e_over_uval": float(np.max(np.abs(fit.y - fit.eta) / fit.sigma)),
    }
