"""Calibration: fit the free coefficients of a model specification to measurements by a direct
optimiser over simulations (damped Gauss–Newton / Levenberg–Marquardt), and the error waterfall.

Weighted least squares: chi^2 = sum_i ((y_i - eta_i) / u_val,i)^2 with u_val^2 = u_meas^2 + u_sim^2
(ASME V&V 20; ``calibration-anchors.md`` §3.2), over the conditions' means.

The Jacobian d eta / d theta (``jacobian="broyden"``, the default) is a finite-difference batch of
1 + p simulated points (run in parallel, cached, common random numbers between the points) at the
start; after each accepted step it is updated by Broyden's rank-one secant update from the step
just simulated, so an iteration costs one simulated point (the trial, which is the next iterate:
every accepted point is a real simulation, never an extrapolation). The finite-difference batch is
evaluated again (p new points: the base point is the accepted iterate, already simulated) when

- two trial steps in a row from a Broyden Jacobian fail to lower chi^2 (the secant model has gone
  stale; the damping is reset to what it was before those failures),
- a step from a Broyden Jacobian changes chi^2 by less than ``tol`` (unless it was the last
  iteration), or the secant model promises less than that for its next step: convergence is
  declared only on a finite-difference Jacobian, so the fit stops where the simulations, not the
  secants, say it is stationary,
- ``refresh_every`` steps have been accepted since the last batch (None: never on a count).

The fit is converged when a step from a finite-difference Jacobian changes chi^2 by less than
``tol`` relative, or when that Jacobian's linear model promises less than that for the next
(unclipped) step. A coefficient at a bound that the step would push out of is held there and the step solved
for the others (an active set).

``jacobian="full"`` is the plain method: every trial is simulated together with its own
finite-difference batch (1 + p points per trial). Both are deterministic: same inputs and seeds,
same cache, the same points and the same fit. :func:`planned_points` bounds the cost before it
is spent.

Degrees of freedom: dof = N residuals − K fitted coefficients (the coefficients fitted here),
the definition ``compare`` uses too (:func:`warpdem.calib.compare.degrees_of_freedom`); the
waterfall row of a fit records the fitted coefficients' names, so that ``compare`` of the
calibrated specification subtracts the same K.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from warpdem.calib.compare import DegreesOfFreedom, degrees_of_freedom, residual_sigma
from warpdem.calib.spec import Evaluator, ModelSpec, Point
from warpdem.errors import InputError, did_you_mean

__all__ = [
    "Fit",
    "residuals",
    "jacobian",
    "Differences",
    "calibrate",
    "planned_points",
    "expected_points",
    "runs_per_point",
    "waterfall_step",
    "rmse",
    "MAX_TRIALS",
    "JACOBIANS",
]

MAX_TRIALS = 6
"""Trial steps per iteration at most (the damping grows tenfold after each failed one); an iteration
none of whose trials lowers chi^2 ends the fit."""

JACOBIANS = ("broyden", "full")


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
    """N residuals − K fitted coefficients (``dof_of`` holds both)."""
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
    points: int = 0
    """Distinct points (every condition x seed each) this calibration simulated or took from the
    cache: its cost in the unit of :func:`planned_points`."""
    jacobians_full: int = 0
    """Finite-difference Jacobian batches evaluated."""
    jacobians_broyden: int = 0
    """Broyden rank-one updates made (a step shorter than ``min_secant`` makes none)."""
    jacobian_at_fit: str = ""
    """The Jacobian ``jac`` and ``sd`` come from: "full" (finite differences at the fitted point) or
    "broyden" (updated or carried over from an earlier point)."""
    stopped: str = ""
    """Why the iterations ended: "converged", "no trial step lowered chi2", "max_iter",
    "budget: ..." (``budget_s``), "no free coefficients"."""
    dof_of: DegreesOfFreedom | None = None
    """How ``dof`` was counted (:func:`~warpdem.calib.compare.degrees_of_freedom`)."""

    def dof_text(self) -> str:
        of = self.dof_of or DegreesOfFreedom(
            self.dof + len(self.values), len(self.values), tuple(self.values)
        )
        return of.text()

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    def to_dict(self) -> dict:
        return {
            "values": self.values,
            "sd": self.sd,
            "chi2": self.chi2,
            "dof": self.dof,
            "dof_definition": self.dof_text(),
            "n_residuals": self.dof + len(self.values),
            "n_fitted": len(self.values),
            "chi2_dof": self.chi2_dof,
            "rmse": self.rmse,
            "rmse_start": self.rmse_start,
            "chi2_start": self.chi2_start,
            "iterations": self.iterations,
            "runs": self.runs,
            "runs_cached": self.runs_cached,
            "points": self.points,
            "jacobians_full": self.jacobians_full,
            "jacobians_broyden": self.jacobians_broyden,
            "jacobian_at_fit": self.jacobian_at_fit,
            "stopped": self.stopped,
        }


def residuals(evaluator: Evaluator, points: list[Point]):
    """Simulate ``points``; returns (eta [P, C], u_sim [C] of the first point)."""
    mean, sd, n = evaluator.evaluate(points)
    return mean, evaluator.sim_uncertainty(sd[0], n[0])


@dataclass(frozen=True)
class Differences:
    """What :func:`jacobian` returns: one batch of forward differences of the simulated means."""

    eta0: np.ndarray
    """[C] the simulated mean at the base point, per condition (response units)."""
    d_eta: np.ndarray | None
    """[C, p] d eta / d theta_k, the forward differences in the free coefficients (response units
    per unit of the coefficient, columns in the order of ``names``); None without names."""
    u_sim: np.ndarray
    """[C] u_sim of the base point's mean (response units, :meth:`Evaluator.sim_uncertainty`)."""
    extra: np.ndarray
    """[E, C] the simulated means of the extra points (response units); E may be 0."""


def jacobian(
    evaluator: Evaluator, base: dict, names: list[str], steps: dict[str, float], extra=()
) -> Differences:
    """Forward differences of the simulated means in the free coefficients ``names`` at ``base``
    (one batch: base + one point per name, plus the ``extra`` points), :class:`Differences`."""
    pts = [Point(dict(base))]
    for k in names:
        pts.append(Point(dict(base) | {k: base[k] + steps[k]}))
    pts += list(extra)
    mean, sd, n = evaluator.evaluate(pts)
    d = np.stack([(mean[1 + i] - mean[0]) / steps[k] for i, k in enumerate(names)], axis=1) if names else None
    return Differences(mean[0], d, evaluator.sim_uncertainty(sd[0], n[0]), mean[1 + len(names) :])


_fd_batch = jacobian  # calibrate's argument ``jacobian`` names the method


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


def _free_names(spec: ModelSpec, free) -> list[str]:
    names = list(spec.free) if free is None else list(free)
    for k in names:
        if k not in spec.free:
            raise InputError(
                f"--free {','.join(names)}: {k!r} is not a free coefficient of {spec._name()}; "
                f"its [free] table has {sorted(spec.free)}" + did_you_mean(k, spec.free)
            )
    return names


def _check_jacobian(jacobian: str) -> None:
    if jacobian not in JACOBIANS:
        raise InputError(
            f"calibrate: jacobian = {jacobian!r} is not allowed; expected one of {list(JACOBIANS)}"
        )


def planned_points(
    spec: ModelSpec,
    summary=None,
    free: list[str] | None = None,
    max_iter: int = 6,
    *,
    jacobian: str = "broyden",
) -> int:
    """The number of points :func:`calibrate` evaluates at most (each point = every condition of
    the summary x the spec's seeds, see :func:`runs_per_point`), for ``free`` (default: all of the
    spec's) and ``max_iter``.

    ``"broyden"``: the first batch (1 + p), at most :data:`MAX_TRIALS` trials per iteration, and at
    most one refreshed batch (p) per iteration after the first: 1 + p + max_iter * MAX_TRIALS +
    (max_iter - 1) * p. ``"full"``: 1 + p + max_iter * MAX_TRIALS * (1 + p). Points already in the
    run cache count (they cost no time: the runs' cache status says which). ``summary`` is not
    needed for the count; it is accepted so that a caller can pass what it passes to calibrate."""
    _check_jacobian(jacobian)
    p = len(_free_names(spec, free))
    if p == 0:
        return 1
    if jacobian == "full":
        return 1 + p + max_iter * MAX_TRIALS * (1 + p)
    return 1 + p + max_iter * MAX_TRIALS + max(max_iter - 1, 0) * p


def expected_points(
    spec: ModelSpec, free: list[str] | None = None, max_iter: int = 6, *, jacobian: str = "broyden"
) -> int:
    """The usual cost in points of :func:`calibrate` (a cost estimate, not a bound): every iteration's
    first trial accepted, and with ``"broyden"`` one refreshed batch (the one that confirms
    convergence): 1 + p + max_iter + p; ``"full"``: (1 + p) (1 + max_iter)."""
    _check_jacobian(jacobian)
    p = len(_free_names(spec, free))
    if p == 0:
        return 1
    if jacobian == "full":
        return (1 + p) * (1 + max_iter)
    return 1 + p + max_iter + (p if max_iter > 1 else 0)


def runs_per_point(spec: ModelSpec, summary, evaluator: Evaluator | None = None) -> int:
    """Distinct runs of one point of ``spec`` at its current values over the summary's conditions
    (conditions x seeds, less the conditions that simulate the same thing and share their runs)."""
    ev = evaluator or Evaluator(spec, summary)
    keys = {s.key() for per_cond in ev.run_specs(spec, spec.values()) for s in per_cond}
    return len(keys)


def _at_bound(bounds, v: float) -> int:
    """-1 at the lower bound, +1 at the upper, 0 inside."""
    lo, hi = bounds
    return -1 if v <= lo else (1 if v >= hi else 0)


def _lm_step(J: np.ndarray, r: np.ndarray, lam: float, hs: np.ndarray, at_bound: np.ndarray) -> np.ndarray:
    """The damped Gauss-Newton step (in the coefficients' units) of the whitened residual ``r`` on the
    Jacobian ``J`` (in the units of the steps ``hs``); a coefficient at a bound that the step would
    push out of it is held there and the step solved again for the others (an active set: clipping
    it alone would leave the others' step as if it had moved)."""
    free = np.ones(len(hs), bool)
    for _ in range(len(hs) + 1):
        delta = np.zeros(len(hs))
        if free.any():
            Jf = J[:, free]
            A, g = Jf.T @ Jf, Jf.T @ r
            delta[free] = np.linalg.lstsq(A + lam * np.diag(np.maximum(np.diag(A), 1e-12)), g, rcond=None)[0]
        out = free & (at_bound != 0) & (np.sign(delta) == at_bound)
        if not out.any():
            break
        free &= ~out
    return hs * delta


def _point_key(theta: dict) -> tuple:
    return tuple(sorted((k, float(v)) for k, v in theta.items()))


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
    jacobian: str = "broyden",
    refresh_every: int | None = None,
    budget_s: float | None = None,
    min_secant: float = 0.25,
) -> Fit:
    """Fit the free coefficients ``free`` (default: all of the spec's) to the measurement summary
    (:func:`~warpdem.calib.measurements.summarize`) by Levenberg–Marquardt over simulations, with
    the Jacobian of ``jacobian`` ("broyden" or "full", see the module docstring). ``max_iter``
    iterations (accepted steps) at most; stops when an accepted step changes chi^2 by less than
    ``tol`` relative. Bounds are respected by clipping. ``budget_s``: wall-clock seconds; an
    iteration is not started when the time spent plus the longest iteration so far (before the
    first: the first batch's time per point) would exceed it, and ``Fit.stopped`` says so.
    ``min_secant``: an accepted step shorter than this, in units of the finite-difference steps
    (Euclidean), does not update the Jacobian (over noisy simulations a secant much shorter than the
    finite-difference steps is more scatter than slope); it is carried over to the new point.
    Cost: at most :func:`planned_points` points."""
    _check_jacobian(jacobian)
    if refresh_every is not None and (isinstance(refresh_every, bool) or int(refresh_every) < 1):
        raise InputError(
            f"calibrate: refresh_every = {refresh_every!r} is not allowed; expected None or an integer >= 1"
        )
    if budget_s is not None and not (budget_s >= 0):
        raise InputError(f"calibrate: budget_s = {budget_s!r} is not allowed; expected seconds >= 0")
    ev = (evaluator or Evaluator(spec, summary, cache=cache, progress=progress)).with_spec(spec)
    names = _free_names(spec, free)
    p = len(names)
    y = ev.summary["mean"].to_numpy(float)
    u_meas = ev.summary["u"].to_numpy(float)
    theta = spec.values()
    lam = 1e-3
    history = []
    runs0, cached0 = ev.runs, ev.cached
    seen: set[tuple] = set()
    counts = {"full": 0, "broyden": 0}
    t_start = time.perf_counter()

    def chi2_of(eta, sigma):
        return float(np.sum(((y - eta) / sigma) ** 2))

    def sigma_of(u_sim):
        return residual_sigma(u_meas, u_sim)

    def note(th: dict, extra: int = 0):
        """Count the distinct points of this calibration: th and, for a batch, its p neighbours."""
        seen.add(_point_key(th))
        if extra:
            st = _steps(spec, names, th)
            for k in names:
                seen.add(_point_key(dict(th) | {k: th[k] + st[k]}))

    def full_batch(th):
        fd = _fd_batch(ev, th, names, _steps(spec, names, th))
        note(th, extra=1)
        counts["full"] += 1
        return fd.eta0, (fd.d_eta if fd.d_eta is not None else np.zeros((len(y), 0))), sigma_of(fd.u_sim)

    eta, D, sigma = full_batch(theta)
    kind = "full"
    chi2 = chi2_of(eta, sigma)
    chi2_start, rmse_start = chi2, rmse(y - eta)
    t_first = time.perf_counter() - t_start
    history.append(
        {
            "iteration": 0,
            "values": dict(theta),
            "chi2": chi2,
            "rmse": rmse_start,
            "jacobian": kind,
            "points": len(seen),
        }
    )
    if log:
        log(f"calibrate: start chi2 {chi2:.4g}, RMSE {rmse_start:.4g}, free {names} ({jacobian} Jacobian)")
    # in units of the finite-difference steps: the coefficients' scales may differ by 1e9
    hs = np.array([abs(spec.free[k].fd_step()) for k in names])
    stopped = "max_iter"
    longest = 0.0
    since_full = 0

    def refresh(reason: str):
        nonlocal eta, D, sigma, kind, since_full
        eta, D, sigma = full_batch(theta)  # the base point is the accepted iterate: from the cache
        kind, since_full = "full", 0
        if log:
            log(f"calibrate: finite-difference Jacobian again ({reason})")

    for it in range(1, max_iter + 1):
        if not names:
            stopped = "no free coefficients"
            break
        if budget_s is not None:
            spent = time.perf_counter() - t_start
            need = longest if longest > 0 else t_first / (1 + p)
            if spent + need > budget_s:
                stopped = (
                    f"budget: {budget_s:.0f} s; {spent:.0f} s spent and the next iteration would take about "
                    f"{need:.0f} s ({it - 1} of {max_iter} iterations done)"
                )
                break
        t_it = time.perf_counter()
        refreshed = None
        if jacobian == "broyden" and kind == "broyden" and refresh_every and since_full >= refresh_every:
            refresh(f"{since_full} accepted steps since the last batch")
            refreshed = "every"
        lam_it = lam
        fails = trials = 0
        accepted, converged, rel, step_kind = False, False, math.inf, kind
        at_bound = np.array([_at_bound(spec.free[k].bounds, theta[k]) for k in names])
        while trials < MAX_TRIALS:
            J = D / sigma[:, None] * hs
            r = (y - eta) / sigma
            delta = _lm_step(J, r, lam, hs, at_bound)
            trial, clipped = dict(theta), False
            for k, dk in zip(names, delta):
                lo, hi = spec.free[k].bounds
                trial[k] = float(min(max(theta[k] + dk, lo), hi))
                clipped |= trial[k] != theta[k] + dk
            # what the linear model promises for an unclipped step: below tol, a finite-difference
            # Jacobian says the fit is stationary; a Broyden one is refreshed first (a step clipped
            # at a bound is simulated: the linear model does not know the bounds)
            dx = np.array([trial[k] - theta[k] for k in names]) / hs
            promised = chi2 - float(np.sum((r - J @ dx) ** 2))
            tiny = all(abs(trial[k] - theta[k]) < 1e-12 * (1 + abs(theta[k])) for k in names)
            if tiny or (not clipped and promised < tol * chi2):
                if jacobian == "broyden" and kind == "broyden":
                    why = "the step is below resolution" if tiny else "the secant model promises < tol"
                    refresh(why)
                    refreshed = "small step"
                    lam, fails = lam_it, 0
                    continue
                converged = True
                break
            trials += 1
            step_kind = kind
            if jacobian == "full":  # the trial point and its finite differences in one batch
                eta_t, D_t, sig_t = full_batch(trial)
            else:
                mean_t, sd_t, n_t = ev.evaluate([Point(dict(trial))])
                note(trial)
                eta_t, D_t, sig_t = mean_t[0], None, sigma_of(ev.sim_uncertainty(sd_t[0], n_t[0]))
            chi2_t = chi2_of(eta_t, sig_t)
            if chi2_t < chi2:
                rel = (chi2 - chi2_t) / max(chi2, 1e-300)
                if D_t is None:  # Broyden's rank-one update in the units of the steps
                    s = np.array([(trial[k] - theta[k]) for k in names]) / hs
                    D_t = D
                    if float(np.linalg.norm(s)) >= min_secant:
                        Ds = D * hs
                        Ds = Ds + np.outer((eta_t - eta) - Ds @ s, s) / float(s @ s)
                        D_t = Ds / hs
                        counts["broyden"] += 1
                    kind = "broyden"  # not a finite-difference Jacobian at the new point
                    since_full += 1
                theta, eta, D, sigma, chi2 = trial, eta_t, D_t, sig_t, chi2_t
                lam = max(lam / 10, 1e-7)
                accepted = True
                break
            lam *= 10
            fails += 1
            if jacobian == "broyden" and kind == "broyden" and fails >= 2:
                refresh("two failed steps")
                refreshed = "failed steps"
                lam, fails = lam_it, 0
        history.append(
            {
                "iteration": it,
                "values": dict(theta),
                "chi2": chi2,
                "rmse": rmse(y - eta),
                "lambda": lam,
                "jacobian": step_kind,
                "trials": trials,
                "refreshed": refreshed,
                "points": len(seen),
            }
        )
        longest = max(longest, time.perf_counter() - t_it)
        if log:
            log(
                f"calibrate: iteration {it}: chi2 {chi2:.4g}, RMSE {rmse(y - eta):.4g}, {theta} "
                f"({step_kind} Jacobian, {len(seen)} points)"
            )
        if converged:
            stopped = "converged"
            break
        if not accepted:
            stopped = "no trial step lowered chi2"
            break
        if rel < tol:
            if step_kind == "broyden" and it < max_iter:
                history[-1]["refreshed"] = "small step"
                refresh(f"chi2 changed by {rel:.2g} < tol on a Broyden step")
                continue
            stopped = "converged"
            break
    J = D / sigma[:, None] if names else np.zeros((len(y), 0))
    try:
        cov = np.linalg.pinv((J * hs).T @ (J * hs)) * np.outer(hs, hs) if names else np.zeros((0, 0))
    except np.linalg.LinAlgError:
        cov = np.full((len(names), len(names)), np.nan)
    dof_of = degrees_of_freedom(y - eta, names)
    dof = dof_of.value
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    sd = {k: float(math.sqrt(max(cov[i, i] * scale, 0.0))) for i, k in enumerate(names)}
    if log:
        log(
            f"calibrate: {stopped}; {len(seen)} points ({counts['full']} finite-difference Jacobian(s), "
            f"{counts['broyden']} Broyden update(s)); chi2/dof {chi2:.4g}/{dof} ({dof_of.text()})"
        )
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
        points=len(seen),
        jacobians_full=counts["full"],
        jacobians_broyden=counts["broyden"],
        jacobian_at_fit=kind,
        stopped=stopped,
        dof_of=dof_of,
    )


def waterfall_step(fit: Fit, label: str) -> dict:
    """One row of the error waterfall: the error after a calibration step (``fitted``: the
    coefficients it fitted, which ``compare`` of the written specification counts in its dof)."""
    return {
        "step": label,
        "effects": [e.name for e in fit.spec.effects],
        "n_free": len(fit.values),
        "fitted": list(fit.values),
        "rmse": fit.rmse,
        "chi2_dof": fit.chi2_dof,
        "max_abs_e_over_uval": float(np.max(np.abs(fit.y - fit.eta) / fit.sigma)),
    }
