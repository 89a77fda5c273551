"""When a factory's clumps appear: the release schedule of a timed factory (``warpdem:factory:rate``
> 0), batches at least the region's clear time apart, and how many clumps a factory makes. The
rules are those of :mod:`warpdem.usd.factory` (its module docstring, "When the clumps appear")."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from warpdem.clumps import ClumpTemplate, mass_properties
from warpdem.errors import SceneError

if TYPE_CHECKING:
    from warpdem.usd.factory import FactoryDescription

__all__ = [
    "ReleaseSchedule",
    "release_schedule",
    "clear_time",
    "factory_count",
    "mean_piece_mass",
    "RELEASE_MARGIN",
    "RELEASE_MARGIN_S",
]

RELEASE_MARGIN = 0.01
"""Relative margin on the clear time between batches (plus at least :data:`RELEASE_MARGIN_S`)."""
RELEASE_MARGIN_S = 1e-3
"""Least absolute margin on the clear time [s]: the engine rounds release times up to whole steps."""


def mean_piece_mass(desc: FactoryDescription, templates: list[ClumpTemplate], density: float) -> float:
    """Mean clump mass of the factory's template mix [kg] (number fractions ``weights``)."""
    masses = np.array([mass_properties(templates[t], density).mass for t in desc.templates])
    return float(np.dot(np.asarray(desc.weights), masses))


def factory_count(desc: FactoryDescription, templates: list[ClumpTemplate], density: float) -> int:
    """Clumps the factory creates: ``count``, or ceil(mass / mean clump mass of the mix)."""
    if desc.count > 0:
        return int(desc.count)
    return max(1, math.ceil(desc.mass / mean_piece_mass(desc, templates, density) - 1e-9))


@dataclass(frozen=True)
class ReleaseSchedule:
    """When a factory's pieces appear: batches at ``times`` holding ``counts`` pieces (``masses``)."""

    path: str
    """Prim path of the factory."""
    rate: float
    """Requested mass rate [kg/s]; 0 = everything at ``start_time``."""
    start_time: float
    """First release [s]."""
    mean_piece_mass: float
    """Mean piece mass of the template mix [kg]; pieces are due every mean_piece_mass / rate s."""
    clear_time: float
    """Time a piece needs to leave the region from anywhere in it [s] (inf: never; 0: rate 0)."""
    interval: float
    """Shortest time between two batches [s]: clear_time with its margin."""
    times: np.ndarray
    """Release time of each batch [s], shape [K]."""
    counts: np.ndarray
    """Pieces in each batch, shape [K]."""
    masses: np.ndarray
    """Mass of each batch [kg], shape [K]."""

    @property
    def count(self) -> int:
        return int(np.sum(self.counts))

    @property
    def end_time(self) -> float:
        """Time of the last batch [s]."""
        return float(self.times[-1])

    @property
    def achieved_rate(self) -> float:
        """Mass released per time over the feed [kg/s]: total mass / (number of batches x the mean
        time between them), i.e. the requested rate up to the template draw; 0 for a single batch."""
        k = len(self.times)
        if k < 2:
            return 0.0
        return float(np.sum(self.masses)) * (k - 1) / k / (self.times[-1] - self.times[0])

    def describe(self) -> str:
        if self.rate <= 0:
            return (
                f"{self.path}: {self.count} pieces ({np.sum(self.masses):.4g} kg) all at t = "
                f"{self.start_time:g} s (warpdem:factory:rate = 0)"
            )
        k = len(self.times)
        gaps = np.diff(self.times)
        return (
            f"{self.path}: timed release at {self.rate:g} kg/s ({self.rate / self.mean_piece_mass:.4g} "
            f"pieces/s of {self.mean_piece_mass * 1e3:.3g} g): {self.count} pieces "
            f"({np.sum(self.masses):.4g} kg) "
            f"in {k} batch(es) from t = {self.times[0]:.4g} to {self.times[-1]:.4g} s, "
            f"{np.min(self.counts)}-{np.max(self.counts)} pieces each"
            + (f", {np.min(gaps):.4g}-{np.max(gaps):.4g} s apart" if k > 1 else "")
            + f" (clear time of the region {self.clear_time:.4g} s: a batch has left it before the next)"
        )

    def to_dict(self) -> dict:
        return {
            "factory": self.path,
            "rate_kg_s": float(self.rate),
            "start_time_s": float(self.start_time),
            "mean_piece_mass_kg": float(self.mean_piece_mass),
            "clear_time_s": float(self.clear_time) if math.isfinite(self.clear_time) else None,
            "interval_s": float(self.interval) if math.isfinite(self.interval) else None,
            "pieces": self.count,
            "mass_kg": float(np.sum(self.masses)),
            "achieved_rate_kg_s": self.achieved_rate,
            "batches": [
                [float(t), int(n), float(m)] for t, n, m in zip(self.times, self.counts, self.masses)
            ],
        }


def _translation_at(desc: FactoryDescription, t) -> np.ndarray:
    """Displacement of the region's origin since t = 0 [m] at the times ``t`` (shape [K, 3])."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if desc.translation is None:
        return np.zeros((t.size, 3))
    tr = desc.translation
    base = np.asarray(tr(0.0), dtype=np.float64)
    return np.array([np.asarray(tr(float(x)), dtype=np.float64) - base for x in t]).reshape(t.size, 3)


def _outside(desc: FactoryDescription, d_world: np.ndarray) -> np.ndarray:
    """Whether a displacement [..., 3] (world) takes any piece of the region entirely out of it."""
    d = Rotation.from_quat(desc.orientation).inv().apply(d_world.reshape(-1, 3)).reshape(d_world.shape)
    h = np.asarray(desc.half_extents, dtype=np.float64)
    if desc.region == "cylinder":
        return (np.hypot(d[..., 0], d[..., 1]) >= 2 * h[0]) | (np.abs(d[..., 2]) >= 2 * h[2])
    return np.any(np.abs(d) >= 2 * h, axis=-1)


def _free_flight(desc: FactoryDescription, gravity, since) -> np.ndarray:
    """Displacement of a freely flying piece [m] ``since`` [s] (array) after its release."""
    s = np.asarray(since, dtype=np.float64)[..., None]
    return np.asarray(desc.velocity) * s + 0.5 * np.asarray(gravity, dtype=np.float64) * s * s


def clear_time(desc: FactoryDescription, gravity, at: float | None = None, horizon: float = 60.0) -> float:
    """Time a piece needs, from anywhere in the region, to be entirely out of it [s]: the first
    time its free flight (the factory's velocity and ``gravity``) relative to the region (moving as
    from ``at``, default the start time) has carried it the region's full size along one of the
    region's axes (a cylinder: its diameter across or its height). inf when that does not happen
    within ``horizon`` s (no velocity relative to the region and no gravity)."""
    t0 = desc.start_time if at is None else float(at)
    grid = np.geomspace(1e-6, horizon, 4000)

    def rel(s):
        s = np.atleast_1d(s)
        if desc.translation is None:
            return _free_flight(desc, gravity, s)
        region = _translation_at(desc, t0 + s) - _translation_at(desc, t0)
        return _free_flight(desc, gravity, s) - region

    out = _outside(desc, rel(grid))
    if not out.any():
        return math.inf
    k = int(np.argmax(out))
    lo, hi = (0.0 if k == 0 else float(grid[k - 1])), float(grid[k])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _outside(desc, rel(mid))[0]:
            hi = mid
        else:
            lo = mid
    return hi


def release_schedule(
    desc: FactoryDescription, templates: list[ClumpTemplate], density: float, gravity=(0.0, 0.0, -9.81)
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The batches of a factory: (release times [K], pieces per batch [K], clear time, interval).

    Piece j is due at ``startTime + j * m_mean / rate``; a batch starts at the first piece not yet
    released and takes every piece due before ``interval`` later (``interval`` = the clear time +
    its margin); so each piece is released at most ``interval`` before it is due and the released
    mass follows the rate to within one batch. ``rate`` = 0: one batch at ``startTime``."""
    n = factory_count(desc, templates, density)
    if desc.rate <= 0:
        return np.array([desc.start_time]), np.array([n]), 0.0, 0.0
    where = f"{desc.path}.warpdem:factory:rate"
    if desc.rotating:
        raise SceneError(
            where,
            desc.rate,
            f"a timed release needs a region that does not rotate ({desc.rotating} turns it); "
            "move the factory out of the rotating prim or set the rate to 0",
        )
    if desc.motion_trigger != "time" and desc.translation is not None:
        raise SceneError(
            where,
            desc.rate,
            "a timed release needs a region whose motion runs on simulated time, not one that waits for "
            'rest (warpdem:motion:trigger = "rest" above it)',
        )
    m_mean = mean_piece_mass(desc, templates, density)
    due = desc.start_time + np.arange(n) * (m_mean / desc.rate)
    t_clear = clear_time(desc, gravity, horizon=max(60.0, 2 * float(due[-1] - due[0])))
    if not math.isfinite(t_clear):
        raise SceneError(
            where,
            desc.rate,
            "the pieces never leave the region (no initial velocity relative to it and no gravity), so "
            "a later batch would land on an earlier one; give warpdem:factory:velocity or use rate 0",
        )
    interval = t_clear * (1.0 + RELEASE_MARGIN) + RELEASE_MARGIN_S
    times, counts = [], []
    j = 0
    while j < n:
        t_b = float(due[j])
        k = int(np.searchsorted(due, t_b + interval, side="left")) - j
        times.append(t_b)
        counts.append(max(k, 1))
        j += max(k, 1)
    times = np.asarray(times)
    # every earlier batch must be out of the region at each later release (exact kinematics:
    # a region on keyframes, or pieces that come back into it, fail here)
    tr = _translation_at(desc, times)
    for k in range(1, len(times)):
        since = times[k] - times[:k]
        d = _free_flight(desc, gravity, since) - (tr[k] - tr[:k])
        inside = ~_outside(desc, d)
        if inside.any():
            m = int(np.flatnonzero(inside)[0])
            raise SceneError(
                where,
                desc.rate,
                f"the batch released at t = {times[m]:.4g} s is still in the region at the release of the "
                f"batch at t = {times[k]:.4g} s (the region moves with its pieces, or they come back "
                "into it); give the pieces a velocity that takes them out of the region for good",
            )
    return times, np.asarray(counts, dtype=np.int64), t_clear, interval
