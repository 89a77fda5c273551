"""The angle of repose from the spheres' upper envelope (a laser scan): a 3-D check of the silhouettes.

:func:`height_map` is the envelope of the spheres on a square grid; :func:`measure_angle_heightmap`
fits its radial slope ``h = a + b r`` (robustly, :func:`~warpdem.measure.fits.robust_line`) in
azimuthal sectors about the pile's axis, over the radial window where the sector's mean profile
falls from ``hi * H`` to ``lo * H``; :func:`measure_angle_surface` does one fit all round (every
cell of the whole surface), the least noisy instrument on a 500-piece cylinder pile
(``studies/benchmarks/PERF.md``, "Pile tests"). No projection, no image; nothing touches the engine.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.fits import MIN_FLANK_POINTS, check_fractions, robust_line
from warpdem.measure.images import select_spheres

__all__ = ["SectorFit", "HeightMapResult", "height_map", "measure_angle_heightmap", "measure_angle_surface"]


@dataclass(frozen=True)
class SectorFit:
    """The radial slope of the height map in one azimuthal sector."""

    azimuth_from_deg: float
    """Sector start [deg], counter-clockwise from +x."""
    azimuth_to_deg: float
    """Sector end [deg]."""
    angle_deg: float
    """Slope angle of ``h = a + b r`` against the horizontal, ``atan(-b)`` [deg]."""
    slope: float
    """Fitted ``b`` [m/m] (negative on a pile)."""
    r_from: float
    """Inner radius of the fitted window [m]."""
    r_to: float
    """Outer radius of the fitted window [m]."""
    n_points: int
    """Grid cells in the fit."""


@dataclass(frozen=True)
class HeightMapResult:
    """Angle of repose from the upper envelope of the spheres (a 3-D check of the silhouettes)."""

    angle_deg: float
    """Mean of the sector angles [deg]."""
    sd_deg: float
    """Sample standard deviation of the sector angles [deg]."""
    sectors: tuple[SectorFit, ...]
    """Per-sector fits (sectors with too few points are left out)."""
    height: float
    """Pile height above the platform [m]."""
    center: tuple[float, float]
    """Pile axis (x, y) the radii are measured from [m]."""
    cell: float
    """Grid spacing of the height map [m]."""
    lo: float
    """Lower height fraction of the fitted window."""
    hi: float
    """Upper height fraction of the fitted window."""
    method: str = "heightmap"
    """``"heightmap"`` (sectors) or ``"surface"`` (:func:`measure_angle_surface`: one fit)."""

    def to_dict(self) -> dict:
        """Plain, JSON-ready form."""
        out = asdict(self)
        out["center"] = list(self.center)
        out["n_sectors"] = len(self.sectors)
        return out


def height_map(
    positions: np.ndarray, radii: np.ndarray, *, cell: float = 1e-3, center: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upper envelope of the spheres on a square grid about ``center`` (like a laser scan).

    ``h(X, Y) = max_p z_p + sqrt(R_p^2 - (X - x_p)^2 - (Y - y_p)^2)``, NaN where no sphere covers the
    grid point. Returns ``(X, Y, h)`` [m], each of shape [n, n], X and Y relative to ``center``.
    """
    pos = np.asarray(positions, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    x, y, z = pos[:, 0] - center[0], pos[:, 1] - center[1], pos[:, 2]
    half = float(np.max(np.maximum(np.abs(x), np.abs(y)) + rad))
    n = int(math.ceil(half / cell))
    g = np.arange(-n, n + 1) * cell
    size = g.size
    h = np.full(size * size, -np.inf)
    width = int(math.ceil(2 * float(rad.max()) / cell)) + 2
    off = np.arange(width)
    step = max(1, 2_000_000 // (width * width))
    for k0 in range(0, len(x), step):
        xk, yk = x[k0 : k0 + step, None, None], y[k0 : k0 + step, None, None]
        zk, rk = z[k0 : k0 + step, None, None], rad[k0 : k0 + step, None, None]
        i = np.floor((xk - rk) / cell).astype(np.int64) + n + off[None, :, None]
        j = np.floor((yk - rk) / cell).astype(np.int64) + n + off[None, None, :]
        q = rk * rk - (g[np.clip(i, 0, size - 1)] - xk) ** 2 - (g[np.clip(j, 0, size - 1)] - yk) ** 2
        ok = (q >= 0) & (i >= 0) & (i < size) & (j >= 0) & (j < size)
        cap = zk + np.sqrt(np.where(ok, q, 0.0))
        idx = np.broadcast_to(i * size + j, ok.shape)
        np.maximum.at(h, idx[ok], np.broadcast_to(cap, ok.shape)[ok])
    h = h.reshape(size, size)
    h[~np.isfinite(h)] = np.nan
    X, Y = np.meshgrid(g, g, indexing="ij")
    return X, Y, h


def _radial_window(r: np.ndarray, h: np.ndarray, lo_h: float, hi_h: float, bin_w: float):
    """Radii where the binned mean profile falls from ``hi_h`` to ``lo_h`` (window on r, not on h)."""
    k = (r / bin_w).astype(np.int64)
    cnt = np.bincount(k)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(k, weights=h) / cnt
    valid = cnt > 0
    below_hi = np.flatnonzero(valid & (mean < hi_h))
    if below_hi.size == 0:
        return None
    ka = below_hi[0]
    below_lo = np.flatnonzero(valid & (mean < lo_h) & (np.arange(mean.size) > ka))
    kb = below_lo[0] if below_lo.size else mean.size - 1
    return (ka + 0.5) * bin_w, (kb + 0.5) * bin_w


def measure_angle_heightmap(
    positions: np.ndarray,
    radii: np.ndarray,
    *,
    sectors: int = 8,
    cell: float = 1e-3,
    lo: float = 0.2,
    hi: float = 0.8,
    base_z: float = 0.0,
    z_max: float | None = None,
    r_max: float | None = None,
    center: tuple[float, float] | None = None,
) -> HeightMapResult:
    """Angle of repose from the radial slope of the spheres' upper envelope, in azimuthal sectors.

    The height map (grid ``cell`` [m]) is split into ``sectors`` about ``center`` (default: the
    centroid of the selected spheres). In each, the window is the radial range where the binned mean
    profile lies between ``lo * H`` and ``hi * H`` (``H``: pile height above ``base_z``); ``h = a + b r``
    is fitted robustly to all cells in it and ``angle = atan(-b)``. Independent of the silhouettes: 3-D,
    no projection, no image.
    """
    check_fractions(lo, hi)
    if not cell > 0 or int(sectors) < 1:
        raise InputError(f"cell = {cell!r} m, sectors = {sectors!r}: expected cell > 0 and at least 1 sector")
    pos, rad, center = select_spheres(positions, radii, z_max=z_max, r_max=r_max, center=center)
    X, Y, h = height_map(pos, rad, cell=cell, center=center)
    ok = np.isfinite(h) & (h > base_z)
    r, hh = np.hypot(X, Y)[ok], h[ok] - base_z
    phi = np.mod(np.arctan2(Y, X)[ok], 2 * np.pi)
    height = float(hh.max())
    sec = np.minimum((phi / (2 * np.pi / sectors)).astype(int), sectors - 1)
    bin_w = max(2 * cell, float(np.mean(rad)))
    fits = []
    for k in range(int(sectors)):
        m = sec == k
        window = _radial_window(r[m], hh[m], lo * height, hi * height, bin_w) if m.any() else None
        if window is None:
            continue
        rs, hs = r[m], hh[m]
        w = (rs >= window[0]) & (rs <= window[1])
        if w.sum() < MIN_FLANK_POINTS:
            continue
        b = robust_line(rs[w], hs[w], float(np.mean(rad)) / 2)[1]
        fits.append(
            SectorFit(
                azimuth_from_deg=360.0 * k / sectors,
                azimuth_to_deg=360.0 * (k + 1) / sectors,
                angle_deg=math.degrees(math.atan(-b)),
                slope=b,
                r_from=float(window[0]),
                r_to=float(window[1]),
                n_points=int(w.sum()),
            )
        )
    if not fits:
        raise InputError(
            f"height map of {len(pos)} spheres: no sector has a flank between {lo:g} H and {hi:g} H "
            "(expected a pile)"
        )
    angles = np.array([f.angle_deg for f in fits])
    return HeightMapResult(
        angle_deg=float(angles.mean()),
        sd_deg=float(np.std(angles, ddof=1)) if len(fits) > 1 else 0.0,
        sectors=tuple(fits),
        height=height,
        center=(float(center[0]), float(center[1])),
        cell=float(cell),
        lo=lo,
        hi=hi,
    )


def measure_angle_surface(positions: np.ndarray, radii: np.ndarray, **options) -> HeightMapResult:
    """Angle of repose from one robust fit of the whole upper envelope: ``h = a + b r`` over every
    grid cell round the pile (all azimuths) whose radius lies in the window where the azimuthally
    averaged profile falls from ``hi * H`` to ``lo * H``; ``angle = atan(-b)``.

    The same estimator as :func:`measure_angle_heightmap` with one sector, so it reads the mean
    slope of the surface rather than the outermost silhouette edge; its ``sd_deg`` is 0 (one fit).
    ``options``: those of :func:`measure_angle_heightmap` (``cell``, ``lo``, ``hi``, ``base_z``,
    ``z_max``, ``r_max``, ``center``), all but ``sectors``."""
    if "sectors" in options:
        raise InputError(
            f"sectors = {options['sectors']!r}: the surface fit is one fit all round (no sectors)"
        )
    return replace(measure_angle_heightmap(positions, radii, sectors=1, **options), method="surface")
