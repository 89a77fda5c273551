"""Inverse solving: the factor settings inside the design box whose predicted response is a target.

With k factors and one target the solutions form a (k−1)-dimensional level set, not a point. The
solver returns a sample of that set (roots of f(z) − target along random lines through the box, found
with Brent's method) and one chosen point with its rule stated: by default the point of the level set
nearest to the design centre in coded units (scipy SLSQP with the equality constraint, polished by
Newton steps). A target outside the reachable range inside the box is reported with that range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize

from warpdem.doe.designs import Factor, code_matrix, decode_matrix
from warpdem.doe.rsm import ResponseSurface
from warpdem.errors import InputError

__all__ = [
    "UnreachableTargetError",
    "InverseSolution",
    "reachable_range",
    "sample_level_set",
    "solve_target",
    "nearest_reachable",
    "moisture_to_parameters",
]

_TOL = 1e-9  # |prediction − target| accepted for a solution, in response units


class UnreachableTargetError(InputError):
    """The target response lies outside what the surface reaches inside the design box."""

    def __init__(self, target: float, low: float, high: float, what: str = "target"):
        self.target, self.low, self.high = target, low, high
        super().__init__(
            f"{what} = {target:g} is outside the reachable range of the response surface inside the "
            f"design box: [{low:.6g}, {high:.6g}] (coded factors in [-1, 1])"
        )


@dataclass
class InverseSolution:
    """Result of :func:`solve_target`."""

    target: float
    """The response asked for."""
    factors: tuple[Factor, ...]
    """The factors (columns of the coded arrays)."""
    chosen_coded: np.ndarray
    """The chosen solution in coded units, shape [n_factors]."""
    chosen_prediction: float
    """The surface's prediction at the chosen solution (= target within 1e-9)."""
    rule: str
    """How the chosen solution was picked, in words."""
    samples_coded: np.ndarray
    """Other points of the level set inside the box, coded, shape [n_samples, n_factors]."""
    reachable: tuple[float, float]
    """Minimum and maximum of the prediction inside the box."""

    @property
    def chosen_actual(self) -> np.ndarray:
        return decode_matrix(self.factors, self.chosen_coded[None, :])[0]

    def chosen(self) -> dict:
        """The chosen solution: actual and coded value per factor, and the prediction there."""
        out = {f.name: float(v) for f, v in zip(self.factors, self.chosen_actual, strict=True)}
        out.update(
            {f"{f.name}_coded": float(v) for f, v in zip(self.factors, self.chosen_coded, strict=True)}
        )
        out["predicted"] = float(self.chosen_prediction)
        return out

    def samples(self) -> pd.DataFrame:
        """The level-set samples: factors in actual units, ``<name>_coded`` columns."""
        frame = pd.DataFrame(
            decode_matrix(self.factors, self.samples_coded), columns=[f.name for f in self.factors]
        )
        for j, f in enumerate(self.factors):
            frame[f"{f.name}_coded"] = self.samples_coded[:, j]
        return frame

    def to_dict(self, *, max_samples: int | None = None) -> dict:
        """Keys ``target``, ``rule``, ``chosen`` (see :meth:`chosen`), ``reachable`` {min, max},
        ``n_samples``, ``samples`` (list of {factor: actual value, <factor>_coded: coded value})."""
        frame = self.samples()
        if max_samples is not None:
            frame = frame.iloc[:max_samples]
        return {
            "target": float(self.target),
            "rule": self.rule,
            "chosen": self.chosen(),
            "reachable": {"min": float(self.reachable[0]), "max": float(self.reachable[1])},
            "n_samples": int(len(self.samples_coded)),
            "samples": frame.to_dict(orient="records"),
        }


def _corners(k: int) -> np.ndarray:
    if k > 10:
        return np.empty((0, k))
    grid = np.array(np.meshgrid(*[[-1.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
    return grid


_RANGES: dict[tuple, tuple[float, float]] = {}
"""reachable_range's results by (terms, coefficients, n_starts, seed): a study solves one surface
for many targets, and the box's range of a polynomial does not depend on the target."""


def reachable_range(surface: ResponseSurface, *, n_starts: int = 32, seed: int = 0) -> tuple[float, float]:
    """(min, max) of the prediction over the coded box [−1, 1]^k, by multi-start L-BFGS-B
    (computed once per surface polynomial, start count and seed in a process)."""
    key = (
        tuple(map(tuple, surface.terms)),
        np.asarray(surface.params, float).tobytes(),
        int(n_starts),
        int(seed),
    )
    if key not in _RANGES:
        if len(_RANGES) > 256:
            _RANGES.clear()
        _RANGES[key] = _reachable_range(surface, n_starts=n_starts, seed=seed)
    return _RANGES[key]


def _reachable_range(surface: ResponseSurface, *, n_starts: int, seed: int) -> tuple[float, float]:
    k = len(surface.factors)
    rng = np.random.default_rng(seed)
    starts = np.vstack([np.zeros((1, k)), _corners(k), rng.uniform(-1, 1, (n_starts, k))])
    bounds = [(-1.0, 1.0)] * k
    best = []
    for sign in (1.0, -1.0):

        def fun(z, sign=sign):
            return sign * float(surface.predict(z)[0]), sign * surface.gradient(z)[0]

        vals = surface.predict(starts)
        # polish the few most promising starts (a quadratic has at most one interior extremum)
        order = np.argsort(sign * vals)[: min(8, len(starts))]
        found = [sign * vals[order[0]]]
        for i in order:
            res = optimize.minimize(fun, starts[i], jac=True, method="L-BFGS-B", bounds=bounds)
            found.append(res.fun)
        best.append(sign * min(found))
    return float(best[0]), float(best[1])


def _roots_on_rays(surface, target, rng, n_rays, n_grid=65) -> np.ndarray:
    k = len(surface.factors)
    p = rng.uniform(-1, 1, (n_rays, k))
    d = rng.normal(size=(n_rays, k))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        t1, t2 = (-1.0 - p) / d, (1.0 - p) / d
    t_lo = np.max(np.minimum(t1, t2), axis=1)
    t_hi = np.min(np.maximum(t1, t2), axis=1)
    s = np.linspace(0.0, 1.0, n_grid)
    t = t_lo[:, None] + s[None, :] * (t_hi - t_lo)[:, None]
    pts = p[:, None, :] + t[:, :, None] * d[:, None, :]
    g = (surface.predict(pts.reshape(-1, k)) - target).reshape(n_rays, n_grid)
    roots = []
    for r, c in zip(*np.nonzero(np.sign(g[:, :-1]) * np.sign(g[:, 1:]) <= 0), strict=True):
        if g[r, c] == 0.0:
            roots.append(pts[r, c])
            continue
        if g[r, c + 1] == 0.0:
            continue  # counted as the left end of the next interval
        tr = optimize.brentq(
            lambda tt, r=r: float(surface.predict(p[r] + tt * d[r])[0]) - target,
            t[r, c],
            t[r, c + 1],
            xtol=1e-14,
        )
        roots.append(p[r] + tr * d[r])
    return np.clip(np.asarray(roots).reshape(-1, k), -1.0, 1.0)


def _newton_polish(surface, target, z, iters: int = 30) -> np.ndarray:
    for _ in range(iters):
        r = float(surface.predict(z)[0]) - target
        if abs(r) <= _TOL * 1e-3:
            break
        g = surface.gradient(z)[0]
        gg = float(g @ g)
        if gg == 0.0:
            break
        z = np.clip(z - r * g / gg, -1.0, 1.0)
    return z


def _nearest_on_level_set(surface, target, reference, starts) -> np.ndarray | None:
    k = len(surface.factors)
    cons = {
        "type": "eq",
        "fun": lambda z: np.array([float(surface.predict(z)[0]) - target]),
        "jac": lambda z: surface.gradient(z),
    }
    best, best_d = None, np.inf
    for z0 in starts:
        res = optimize.minimize(
            lambda z: (float((z - reference) @ (z - reference)), 2.0 * (z - reference)),
            z0,
            jac=True,
            method="SLSQP",
            bounds=[(-1.0, 1.0)] * k,
            constraints=[cons],
            options={"maxiter": 200, "ftol": 1e-12},
        )
        z = _newton_polish(surface, target, np.clip(res.x, -1.0, 1.0))
        if abs(float(surface.predict(z)[0]) - target) > _TOL:
            continue
        dist = float(np.linalg.norm(z - reference))
        if dist < best_d - 1e-12:
            best, best_d = z, dist
    return best


def sample_level_set(
    surface: ResponseSurface, target: float, *, n_samples: int = 200, seed: int = 0, max_rounds: int = 20
) -> np.ndarray:
    """Up to ``n_samples`` coded points in [−1, 1]^k with prediction = target (within 1e-9):
    roots of f − target along random lines through the box (seeded)."""
    rng = np.random.default_rng(seed)
    found = np.empty((0, len(surface.factors)))
    for _ in range(max_rounds):
        if len(found) >= n_samples:
            break
        found = np.vstack([found, _roots_on_rays(surface, target, rng, max(n_samples, 16))])
    if len(found):
        ok = np.abs(surface.predict(found) - target) <= _TOL
        found = found[ok]
    return found[:n_samples]


def solve_target(
    surface: ResponseSurface,
    target: float,
    *,
    reference: Sequence[float] | None = None,
    n_samples: int = 200,
    seed: int = 0,
) -> InverseSolution:
    """Factor settings inside the design box whose predicted response equals ``target``.

    Returns the sampled level set and one chosen point: the solution nearest (Euclidean distance in
    coded units) to ``reference`` (coded; default the design centre, 0). Raises
    :class:`UnreachableTargetError` when the target is outside the reachable range in the box.
    """
    target = float(target)
    if not np.isfinite(target):
        raise InputError(f"target = {target!r} is not allowed: a finite number")
    k = len(surface.factors)
    lo, hi = reachable_range(surface, seed=seed)
    if not lo - _TOL <= target <= hi + _TOL:
        raise UnreachableTargetError(target, lo, hi)
    ref = np.zeros(k) if reference is None else np.asarray(reference, dtype=float).ravel()
    if ref.shape != (k,):
        raise InputError(f"solve_target: reference has {ref.size} values for {k} factors")
    samples = sample_level_set(surface, target, n_samples=max(n_samples, 32), seed=seed)
    nearest = samples[np.argsort(np.linalg.norm(samples - ref, axis=1))[:4]] if len(samples) else samples
    starts = [np.clip(ref, -1.0, 1.0), *nearest]
    chosen = _nearest_on_level_set(surface, target, ref, starts)
    if chosen is None:
        if not len(samples):
            raise UnreachableTargetError(target, lo, hi)
        chosen = nearest[0]
    where = (
        "the design centre (coded 0)" if reference is None else f"the reference point (coded {ref.tolist()})"
    )
    rule = f"the point of the level set nearest to {where}, Euclidean distance in coded units"
    return InverseSolution(
        target=target,
        factors=surface.factors,
        chosen_coded=chosen,
        chosen_prediction=float(surface.predict(chosen)[0]),
        rule=rule,
        samples_coded=samples[:n_samples],
        reachable=(lo, hi),
    )


def nearest_reachable(
    surface: ResponseSurface,
    target: float,
    *,
    reference: Sequence[float] | None = None,
    seed: int = 0,
) -> InverseSolution:
    """The best the box can do for a target it cannot reach: the factor settings inside the design
    box whose prediction is closest to ``target`` (the box's extreme of the response on the target's
    side, as Design-Expert's numerical optimisation returns when a goal is unattainable), and among
    those the one nearest to ``reference`` (coded; default the design centre). For a reachable
    target this is :func:`solve_target`'s chosen solution. ``chosen_prediction`` says how far off the
    target the point is; ``samples_coded`` is empty.
    """
    target = float(target)
    if not np.isfinite(target):
        raise InputError(f"target = {target!r} is not allowed: a finite number")
    lo, hi = reachable_range(surface, seed=seed)
    if lo - _TOL <= target <= hi + _TOL:
        return solve_target(surface, target, reference=reference, seed=seed)
    k = len(surface.factors)
    ref = np.zeros(k) if reference is None else np.asarray(reference, dtype=float).ravel()
    edge = hi if target > hi else lo
    # the extreme value ``edge`` is a level set of its own (often a single corner or face point):
    # nearest point to the reference on {f = edge}, accepted within a small response tolerance
    sign = 1.0 if target > hi else -1.0
    rng = np.random.default_rng(seed)
    starts = np.vstack([np.clip(ref, -1, 1)[None, :], _corners(k), rng.uniform(-1, 1, (16, k))])
    tol = 1e-6 * max(1.0, abs(edge))
    best, best_key = None, (np.inf, np.inf)
    for z0 in starts:
        res = optimize.minimize(
            lambda z: (-sign * float(surface.predict(z)[0]), -sign * surface.gradient(z)[0]),
            z0,
            jac=True,
            method="L-BFGS-B",
            bounds=[(-1.0, 1.0)] * k,
        )
        z = np.clip(res.x, -1.0, 1.0)
        gap = abs(float(surface.predict(z)[0]) - edge)
        key = (0.0 if gap <= tol else gap, float(np.linalg.norm(z - ref)))
        if key < best_key:
            best, best_key = z, key
    pred = float(surface.predict(best)[0])
    side = "maximum" if sign > 0 else "minimum"
    return InverseSolution(
        target=target,
        factors=surface.factors,
        chosen_coded=best,
        chosen_prediction=pred,
        rule=f"target unreachable in the box: the box's {side} of the prediction ({pred:.6g}), the point "
        "nearest to the design centre among those reaching it",
        samples_coded=np.empty((0, k)),
        reachable=(lo, hi),
    )


def moisture_to_parameters(
    angle_coefficients: Sequence[float],
    surface: ResponseSurface,
    moistures: Sequence[float],
    *,
    reference: Sequence[float] | None = None,
    reference_actual: Sequence[float] | None = None,
    n_samples: int = 64,
    seed: int = 0,
) -> pd.DataFrame:
    """Compose a moisture → response fit with the inverse of a response surface (the paper's Eq. 4).

    ``angle_coefficients``: polynomial in moisture, highest power first (``numpy.polyval`` order;
    Eq. 2 is ``[0.01222, -0.3652, 24.765]``). For each moisture the target is the polynomial's value
    and the parameters are :func:`solve_target`'s chosen solution (nearest to ``reference``, coded, or
    ``reference_actual``, actual units; default the design centre). Returns one row per moisture:
    ``moisture``, ``target``, the factors in actual units, ``<name>_coded``, ``predicted``.
    """
    coeffs = np.asarray(angle_coefficients, dtype=float).ravel()
    if coeffs.size == 0 or not np.all(np.isfinite(coeffs)):
        raise InputError("moisture_to_parameters: angle_coefficients must be finite numbers")
    if reference_actual is not None:
        reference = code_matrix(surface.factors, np.asarray(reference_actual, dtype=float)[None, :])[0]
    rows = []
    for m in np.asarray(moistures, dtype=float).ravel():
        target = float(np.polyval(coeffs, m))
        try:
            sol = solve_target(surface, target, reference=reference, n_samples=n_samples, seed=seed)
        except UnreachableTargetError as exc:
            raise UnreachableTargetError(
                target, exc.low, exc.high, what=f"target at moisture {m:g}"
            ) from None
        rows.append({"moisture": float(m), "target": target, **sol.chosen()})
    return pd.DataFrame(rows)
