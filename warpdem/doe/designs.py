"""Experimental designs in coded units, with the factor list that turns them into actual values.

Coded units: a factor's low level is −1, its high level +1, the centre 0 (Design-Expert's convention);
axial points of a central composite design lie at ±α outside that box. The generators wrap pyDOE3
(``pbdesign``, ``bbdesign``, ``ccdesign``, ``lhs``); the steepest-ascent paths are built here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from warpdem.errors import InputError

__all__ = [
    "Factor",
    "Design",
    "PB12_PAPER_TABLE5",
    "plackett_burman",
    "box_behnken",
    "central_composite",
    "latin_hypercube",
    "steepest_ascent_path",
    "stepped_path",
    "path_relative_errors",
]


@dataclass(frozen=True)
class Factor:
    """One design factor: its name and the actual values of its coded −1 and +1 levels."""

    name: str
    """Column name; also the term name in response-surface equations."""
    low: float
    """Actual value at coded −1 [units]."""
    high: float
    """Actual value at coded +1 [units]."""
    units: str = ""
    """Unit of the actual values, for tables and plot labels ("" for dimensionless)."""

    def __post_init__(self):
        if not np.isfinite(self.low) or not np.isfinite(self.high) or not self.high > self.low:
            raise InputError(
                f"factor {self.name!r}: low = {self.low!r}, high = {self.high!r} is not allowed: "
                "both must be finite with high > low"
            )

    @property
    def centre(self) -> float:
        """Actual value at coded 0 [units]."""
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        """Actual change per coded unit [units]."""
        return 0.5 * (self.high - self.low)

    def code(self, actual):
        """Actual value(s) → coded value(s)."""
        return (np.asarray(actual, dtype=float) - self.centre) / self.half_range

    def decode(self, coded):
        """Coded value(s) → actual value(s)."""
        return self.centre + np.asarray(coded, dtype=float) * self.half_range


def code_matrix(factors: Sequence[Factor], actual) -> np.ndarray:
    """Actual-unit matrix [n, k] → coded matrix [n, k] (columns in the order of ``factors``)."""
    a = np.atleast_2d(np.asarray(actual, dtype=float))
    return np.column_stack([f.code(a[:, j]) for j, f in enumerate(factors)])


def decode_matrix(factors: Sequence[Factor], coded) -> np.ndarray:
    """Coded matrix [n, k] → actual-unit matrix [n, k]."""
    z = np.atleast_2d(np.asarray(coded, dtype=float))
    return np.column_stack([f.decode(z[:, j]) for j, f in enumerate(factors)])


@dataclass(frozen=True)
class Design:
    """A design: coded matrix, its factors and the order in which to run it."""

    kind: str
    """Which generator made it ("plackett-burman", "box-behnken", ...)."""
    factors: tuple[Factor, ...]
    """The factors, one per column of ``coded``."""
    coded: np.ndarray
    """Coded factor levels, shape [n_runs, n_factors], in standard order."""
    run_order: np.ndarray | None = None
    """Run number (1-based) of each standard-order row, shape [n_runs]; standard order if omitted."""

    def __post_init__(self):
        coded = np.atleast_2d(np.asarray(self.coded, dtype=float))
        if coded.shape[1] != len(self.factors):
            raise InputError(
                f"design {self.kind!r}: {coded.shape[1]} columns for {len(self.factors)} factors"
            )
        object.__setattr__(self, "coded", coded)
        object.__setattr__(self, "factors", tuple(self.factors))
        order = np.arange(1, len(coded) + 1) if self.run_order is None else np.asarray(self.run_order)
        if sorted(order.tolist()) != list(range(1, len(coded) + 1)):
            raise InputError(f"design {self.kind!r}: run_order must be a permutation of 1..{len(coded)}")
        object.__setattr__(self, "run_order", order.astype(int))

    @property
    def n_runs(self) -> int:
        return self.coded.shape[0]

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def actual(self) -> np.ndarray:
        """Factor levels in actual units, shape [n_runs, n_factors], standard order."""
        return decode_matrix(self.factors, self.coded)

    def randomized(self, seed: int | None = 0) -> Design:
        """The same runs in a random (seeded) run order."""
        perm = np.random.default_rng(seed).permutation(self.n_runs) + 1
        return Design(self.kind, self.factors, self.coded, perm)

    def to_frame(self, *, coded: bool = False) -> pd.DataFrame:
        """One row per run, sorted by run order: columns ``std``, ``run`` and one per factor."""
        values = self.coded if coded else self.actual
        frame = pd.DataFrame(values, columns=self.names)
        frame.insert(0, "run", self.run_order)
        frame.insert(0, "std", np.arange(1, self.n_runs + 1))
        return frame.sort_values("run").reset_index(drop=True)


# The paper's Table 5 (cotton stalk, 12-run Plackett–Burman, factors x0..x6), in its run order.
# It is a column/row rearrangement of a 12-run Plackett–Burman, not pyDOE3's pbdesign(11)[:, :7].
PB12_PAPER_TABLE5 = np.array(
    [
        [-1, 1, -1, 1, 1, -1, 1],
        [1, 1, -1, 1, 1, 1, -1],
        [1, 1, -1, -1, -1, 1, -1],
        [1, -1, -1, -1, 1, -1, 1],
        [-1, 1, 1, -1, 1, 1, 1],
        [1, -1, 1, 1, 1, -1, -1],
        [1, -1, 1, 1, -1, 1, 1],
        [-1, -1, -1, 1, -1, 1, 1],
        [-1, -1, -1, -1, -1, -1, -1],
        [-1, 1, 1, 1, -1, -1, -1],
        [1, 1, 1, -1, -1, -1, 1],
        [-1, -1, 1, -1, 1, 1, -1],
    ],
    dtype=float,
)


def plackett_burman(factors: Sequence[Factor], *, order: str = "pydoe3") -> Design:
    """Plackett–Burman screening design: 12 runs for up to 11 factors (pyDOE3 ``pbdesign(11)[:, :k]``).

    The unused columns are dummy factors; their sums of squares are the error term of the effects
    analysis. More than 11 factors use ``pbdesign(k)`` (the next multiple of 4 runs).
    ``order="paper"`` gives the run order of the cotton-stalk paper's Table 5 (at most 7 factors).
    """
    import pyDOE3

    k = len(factors)
    if k < 1:
        raise InputError("plackett_burman: at least one factor is needed")
    if order == "paper":
        if k > PB12_PAPER_TABLE5.shape[1]:
            raise InputError(f"plackett_burman(order='paper'): {k} factors given, the paper's design has 7")
        return Design("plackett-burman (paper Table 5)", tuple(factors), PB12_PAPER_TABLE5[:, :k])
    if order != "pydoe3":
        raise InputError(f"plackett_burman: order = {order!r} is not allowed: 'pydoe3' or 'paper'")
    coded = pyDOE3.pbdesign(11)[:, :k] if k <= 11 else pyDOE3.pbdesign(k)[:, :k]
    return Design("plackett-burman", tuple(factors), coded)


def box_behnken(factors: Sequence[Factor], *, centre_points: int = 5) -> Design:
    """Box–Behnken design with ``centre_points`` centre runs (3 factors, 5 centre points → 17 runs)."""
    import pyDOE3

    if len(factors) < 3:
        raise InputError(f"box_behnken: {len(factors)} factors given, at least 3 are needed")
    if centre_points < 0:
        raise InputError(f"box_behnken: centre_points = {centre_points} is not allowed: >= 0")
    coded = pyDOE3.bbdesign(len(factors), center=centre_points)
    return Design("box-behnken", tuple(factors), coded)


def central_composite(
    factors: Sequence[Factor],
    *,
    centre_points: tuple[int, int] = (4, 4),
    alpha: str = "orthogonal",
    face: str = "circumscribed",
) -> Design:
    """Central composite design (pyDOE3 ``ccdesign``): factorial ±1, axial ±α, centre points.

    ``centre_points`` = (in the factorial block, in the axial block); ``alpha`` "orthogonal" or
    "rotatable"; ``face`` "circumscribed" (axial outside the box), "inscribed" or "faced" (α = 1).
    """
    import pyDOE3

    if len(factors) < 2:
        raise InputError(f"central_composite: {len(factors)} factors given, at least 2 are needed")
    if alpha not in ("orthogonal", "o", "rotatable", "r"):
        raise InputError(f"central_composite: alpha = {alpha!r} is not allowed: 'orthogonal' or 'rotatable'")
    coded = pyDOE3.ccdesign(len(factors), center=tuple(centre_points), alpha=alpha, face=face)
    return Design(f"central-composite ({face})", tuple(factors), coded)


def latin_hypercube(
    factors: Sequence[Factor], n_runs: int, *, seed: int = 0, criterion: str | None = None
) -> Design:
    """Latin hypercube of ``n_runs`` points filling the coded box [−1, 1]^k (pyDOE3 ``lhs``, seeded)."""
    import pyDOE3

    if n_runs < 2:
        raise InputError(f"latin_hypercube: n_runs = {n_runs} is not allowed: >= 2")
    unit = pyDOE3.lhs(len(factors), samples=n_runs, criterion=criterion, seed=seed)
    return Design("latin-hypercube", tuple(factors), 2.0 * unit - 1.0)


def _start_point(factors: Sequence[Factor], start) -> np.ndarray:
    if isinstance(start, str):
        levels = {"low": -1.0, "centre": 0.0, "center": 0.0, "high": 1.0}
        if start not in levels:
            raise InputError(
                f"path start = {start!r} is not allowed: 'low', 'centre', 'high' or coded values"
            )
        return np.full(len(factors), levels[start])
    z = np.asarray(start, dtype=float).ravel()
    if z.shape != (len(factors),):
        raise InputError(f"path start has {z.size} values for {len(factors)} factors")
    return z


def steepest_ascent_path(
    factors: Sequence[Factor],
    coefficients: Sequence[float],
    *,
    base_step: float,
    base_factor: str | None = None,
    n_steps: int = 5,
    start="centre",
    direction: int = +1,
) -> pd.DataFrame:
    """Path of steepest ascent (``direction=+1``) or descent (−1) from fitted linear coefficients.

    In coded units every factor moves ``Δz_i = b_i / |b_base| · Δz_base`` per step, so the steps are
    proportional to the coefficients (NIST/e-Handbook 5.5.3.1); the base factor (default: the largest
    |b|) moves ``base_step`` per step in its actual units. ``coefficients`` are coded-unit slopes
    (b_i = effect_i / 2), one per factor. Returns ``n_steps`` rows, step 1 at ``start``: ``step``,
    the factors in actual units, and ``<name>_coded`` columns.
    """
    b = np.asarray(coefficients, dtype=float).ravel()
    if b.shape != (len(factors),):
        raise InputError(f"steepest_ascent_path: {b.size} coefficients for {len(factors)} factors")
    names = [f.name for f in factors]
    if base_factor is None:
        ibase = int(np.argmax(np.abs(b)))
    elif base_factor in names:
        ibase = names.index(base_factor)
    else:
        raise InputError(f"steepest_ascent_path: base_factor = {base_factor!r} is not one of {names}")
    if b[ibase] == 0.0:
        raise InputError(f"steepest_ascent_path: base factor {names[ibase]!r} has a zero coefficient")
    if direction not in (1, -1):
        raise InputError(f"steepest_ascent_path: direction = {direction!r} is not allowed: +1 or -1")
    dz_base = abs(base_step) / factors[ibase].half_range
    dz = direction * b / abs(b[ibase]) * dz_base
    return _path_frame(factors, _start_point(factors, start), dz, n_steps)


def stepped_path(
    factors: Sequence[Factor], start_actual: Sequence[float], steps_actual: Sequence[float], *, n_steps: int
) -> pd.DataFrame:
    """A path with explicit per-factor steps in actual units, as the paper's Table 7 uses
    (x1 from 0.05 by 0.01, x2 and x5 from 0.30 by 0.05, five steps)."""
    start = np.asarray(start_actual, dtype=float).ravel()
    steps = np.asarray(steps_actual, dtype=float).ravel()
    if start.shape != (len(factors),) or steps.shape != (len(factors),):
        raise InputError(f"stepped_path: start and steps need {len(factors)} values each")
    z0 = code_matrix(factors, start[None, :])[0]
    dz = steps / np.array([f.half_range for f in factors])
    return _path_frame(factors, z0, dz, n_steps)


def _path_frame(factors, z0, dz, n_steps) -> pd.DataFrame:
    if n_steps < 1:
        raise InputError(f"path: n_steps = {n_steps} is not allowed: >= 1")
    steps = np.arange(n_steps)
    z = z0[None, :] + steps[:, None] * dz[None, :]
    frame = pd.DataFrame(decode_matrix(factors, z), columns=[f.name for f in factors])
    for j, f in enumerate(factors):
        frame[f"{f.name}_coded"] = z[:, j]
    frame.insert(0, "step", steps + 1)
    return frame


def path_relative_errors(responses: Sequence[float], target: float) -> tuple[np.ndarray, int]:
    """Relative error |y − target| / target [%] of each step and the index of the step nearest the
    target (the centre of the next design, as in the paper's Table 7)."""
    y = np.asarray(responses, dtype=float)
    if target == 0:
        raise InputError("path_relative_errors: target = 0 is not allowed (relative error undefined)")
    rel = 100.0 * np.abs(y - target) / abs(target)
    return rel, int(np.argmin(rel))
