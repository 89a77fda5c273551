"""Clump templates (rigid unions of possibly overlapping spheres) and their mass properties.

A :class:`ClumpTemplate` lists sphere centres and radii in the template's own frame.
:func:`mass_properties` integrates over the *union* of the spheres (overlaps counted once, as
docs/physics.md §4 requires) and returns the volume, mass, centre of mass and principal inertia,
with the principal frame in which the engine stores the body. Three methods, picked automatically:

- ``"exact"``: no two spheres overlap (touching allowed): sum of spheres and the parallel-axis
  theorem; exact up to floating-point rounding.
- ``"axial-quadrature"``: all centres on one line (the cut-stalk case): the union's cross-section
  is a disc, so the volume integral reduces to 1-D integrals along the axis, which are piecewise
  polynomial and integrated to rounding error.
- ``"voxel"``: anything else: midpoint quadrature on randomly shifted, refined 2-D grids of
  columns, each column's chord through the union integrated exactly; refined until the spread
  between shifted grids bounds the error below ``rel_tol``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from warpdem.errors import SceneError

__all__ = ["ClumpTemplate", "MassProperties", "mass_properties", "METHODS"]

METHODS = ("exact", "axial-quadrature", "voxel")
"""Names of the mass-property methods, as reported in :attr:`MassProperties.method`."""

# Two spheres "touch" when their centre distance equals r_i + r_j to within this fraction of it;
# a lens that thin is ~1e-18 of a sphere's volume, so "touching" spheres count as disjoint.
_TOUCH_RTOL = 1e-9
# Centres count as collinear when none lies farther than this fraction of the clump's size from the
# fitted line; treating them as collinear moves the surface by at most that much.
_COLLINEAR_RTOL = 1e-9
# Voxel method: columns across the wider transverse side at the first level; randomly shifted grids
# per level and the error bar in standard errors of their mean; the cap on (shifts x columns x
# spheres) per level, 2^26 (four 256^3 voxel grids' worth of point tests).
_VOXEL_START_CELLS = 32
_VOXEL_SHIFTS = 8
_VOXEL_SIGMAS = 3.0
_VOXEL_SEED = 20240607
_VOXEL_WORK_CAP = 4 * 256**3
_VOXEL_CHUNK = 1 << 20  # column x sphere entries per vectorised chunk (memory ~ 100 MB)


def _read_only(value) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    arr.flags.writeable = False
    return arr


def _is_real(value) -> bool:
    """True for a finite real number (bools and strings excluded)."""
    try:
        return not isinstance(value, (bool, str)) and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _as_float_array(field: str, value, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SceneError(field, value, "must be an array of numbers [m]") from exc
    if arr.ndim != ndim:
        shape = "(n, 3)" if ndim == 2 else "(n,)"
        raise SceneError(field, f"array of shape {arr.shape}", f"must have shape {shape}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class ClumpTemplate:
    """A rigid union of spheres, possibly overlapping, described in its own frame.

    The union must be connected: every sphere overlaps or touches another (unless there is only
    one). Templates compare equal when name, offsets and radii are identical, and are hashable, so
    a scene can deduplicate them.
    """

    name: str
    """Template name, used in error messages and outputs."""
    offsets: np.ndarray
    """Sphere centres in the template frame [m], shape [n, 3], float64 (read-only)."""
    radii: np.ndarray
    """Sphere radii [m], shape [n], float64 (read-only)."""

    def __post_init__(self):
        where = f"ClumpTemplate[{self.name}]"
        offsets = _as_float_array(f"{where}.offsets", self.offsets, 2)
        radii = _as_float_array(f"{where}.radii", self.radii, 1)
        n = radii.shape[0]
        if n < 1:
            raise SceneError(f"{where}.radii", radii.tolist(), "must hold at least one sphere")
        if offsets.shape != (n, 3):
            raise SceneError(
                f"{where}.offsets",
                f"array of shape {offsets.shape}",
                f"must have shape ({n}, 3), one row per radius",
            )
        bad_offset = np.flatnonzero(~np.isfinite(offsets).all(axis=1))
        if bad_offset.size:
            i = int(bad_offset[0])
            raise SceneError(f"{where}.offsets[{i}]", offsets[i].tolist(), "must be finite [m]")
        bad_radius = np.flatnonzero(~(np.isfinite(radii) & (radii > 0.0)))
        if bad_radius.size:
            i = int(bad_radius[0])
            raise SceneError(f"{where}.radii[{i}]", float(radii[i]), "must be > 0 m and finite")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "radii", radii)
        _check_connected(where, offsets, radii)

    @property
    def n_spheres(self) -> int:
        """Number of spheres in the template."""
        return int(self.radii.shape[0])

    def __eq__(self, other) -> bool:
        if not isinstance(other, ClumpTemplate):
            return NotImplemented
        return (
            self.name == other.name
            and np.array_equal(self.offsets, other.offsets)
            and np.array_equal(self.radii, other.radii)
        )

    def __hash__(self) -> int:
        return hash((self.name, self.offsets.tobytes(), self.radii.tobytes()))

    @classmethod
    def sphere(cls, radius: float, name: str = "sphere") -> ClumpTemplate:
        """A single sphere of ``radius`` [m] centred at the origin."""
        return cls(name, np.zeros((1, 3)), np.array([radius], dtype=np.float64))

    @classmethod
    def row(cls, n: int, radius: float, spacing: float, name: str | None = None) -> ClumpTemplate:
        """``n`` equal spheres of ``radius`` [m] on the x axis, centred at 0, centre distance ``spacing`` [m].

        ``spacing <= 2 * radius`` keeps the row connected (equality: touching spheres).
        """
        name = f"row{n}" if name is None else name
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise SceneError(f"ClumpTemplate[{name}].n", n, "must be an integer >= 1")
        n = int(n)
        if not (_is_real(spacing) and spacing >= 0.0):
            raise SceneError(f"ClumpTemplate[{name}].spacing", spacing, "must be >= 0 m and finite")
        offsets = np.zeros((n, 3))
        offsets[:, 0] = (np.arange(n) - 0.5 * (n - 1)) * spacing
        return cls(name, offsets, np.full(n, radius, dtype=np.float64))

    @classmethod
    def stalk(
        cls, length: float, diameter: float = 0.010, spacing: float | None = None, name: str | None = None
    ) -> ClumpTemplate:
        """A cut cotton stalk: spheres of ``diameter`` [m] in a row along x, ``length`` [m] end to end.

        The outermost sphere surfaces sit exactly at x = ±length/2.

        Default spacing: ``n = round(2 (length - diameter) / diameter) + 1`` spheres at spacing
        ``(length - diameter) / (n - 1)``, i.e. as close to half-overlapping (spacing = diameter/2)
        as the length allows. Half overlap is the usual multi-sphere practice: the surface ripple
        (the ridge depth between neighbours) is 1 - sqrt(3)/2 ≈ 13 % of the radius instead of 100 %
        for touching spheres, so contacts with walls and other stalks slide rather than catch.

        Explicit ``spacing``: ``n = round((length - diameter) / spacing) + 1`` and the spacing is
        adjusted to ``(length - diameter) / (n - 1)`` so that the ends stay at ±length/2 (one more
        sphere is added if rounding down would pull neighbours apart).

        ``length == diameter`` gives one sphere; ``length < diameter`` is rejected.
        """
        where = f"ClumpTemplate[{'stalk' if name is None else name}]"
        if not (_is_real(diameter) and diameter > 0.0):
            raise SceneError(f"{where}.diameter", diameter, "must be > 0 m and finite")
        if not _is_real(length) or length < diameter * (1.0 - 1e-12):
            raise SceneError(
                f"{where}.length",
                length,
                f"must be >= diameter = {diameter!r} m",
                "a stalk holds at least one sphere",
            )
        name = f"stalk_{length * 1e3:g}mm" if name is None else name
        span = length - diameter  # centre-to-centre distance of the two end spheres
        if span <= 1e-12 * diameter:
            return cls(name, np.zeros((1, 3)), np.array([0.5 * diameter]))
        if spacing is None:
            n = max(2, round(2.0 * span / diameter) + 1)
        else:
            if not (_is_real(spacing) and 0.0 < spacing <= diameter):
                raise SceneError(
                    f"{where}.spacing",
                    spacing,
                    f"must be in (0, diameter = {diameter!r}] m",
                    "neighbouring spheres must touch or overlap",
                )
            n = max(2, round(span / spacing) + 1)
            if span / (n - 1) > diameter:
                n += 1
        offsets = np.zeros((n, 3))
        offsets[:, 0] = np.linspace(-0.5 * span, 0.5 * span, n)
        return cls(name, offsets, np.full(n, 0.5 * diameter))


def _pair_gaps(offsets: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre distances and radius sums ``r_i + r_j`` of all pairs, each shape [n, n]."""
    return cdist(offsets, offsets), radii[:, None] + radii[None, :]


def _check_connected(where: str, offsets: np.ndarray, radii: np.ndarray) -> None:
    n = radii.shape[0]
    if n == 1:
        return
    d, rsum = _pair_gaps(offsets, radii)
    linked = d <= rsum * (1.0 + _TOUCH_RTOL)
    reached = np.zeros(n, dtype=bool)
    reached[0] = True
    frontier = reached.copy()
    while frontier.any():
        new = linked[frontier].any(axis=0) & ~reached
        reached |= new
        frontier = new
    if reached.all():
        return
    # Name the unreached sphere closest to the connected part, with its gap.
    gap = np.where(reached[:, None] & ~reached[None, :], d - rsum, np.inf)
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    raise SceneError(
        f"{where}.offsets[{j}]",
        offsets[j].tolist(),
        "must overlap or touch another sphere (the union must be connected)",
        f"its surface is {gap[i, j]:.6g} m from sphere {i}'s",
    )


@dataclass(frozen=True, eq=False)
class MassProperties:
    """Mass properties of a clump template's sphere union at a given density."""

    volume: float
    """Volume of the union of the spheres [m^3]."""
    mass: float
    """Mass [kg]."""
    com: np.ndarray
    """Centre of mass in the template frame [m], shape [3]."""
    principal_inertia: np.ndarray
    """Principal moments of inertia about the centre of mass [kg m^2], shape [3], ascending."""
    principal_axes: np.ndarray
    """Principal axes in the template frame [-], shape [3, 3]: column k belongs to moment k;
    orthonormal and right-handed (det = +1). It maps body-frame vectors to the template frame."""
    rel_error: float
    """Estimated bound on the relative error of the volume and of each principal moment [-]."""
    method: str
    """Method used: "exact", "axial-quadrature" or "voxel"."""

    @property
    def inertia_tensor(self) -> np.ndarray:
        """Inertia tensor about the centre of mass in the template frame [kg m^2], shape [3, 3]."""
        return self.principal_axes @ np.diag(self.principal_inertia) @ self.principal_axes.T

    def body_offsets(self, template: ClumpTemplate) -> np.ndarray:
        """Sphere centres in the principal body frame [m], shape [n, 3]: R^T (offsets - com)."""
        return (template.offsets - self.com) @ self.principal_axes


def mass_properties(
    template: ClumpTemplate, density: float, rel_tol: float = 1e-5, *, method: str = "auto"
) -> MassProperties:
    """Volume, mass, centre of mass and principal inertia of ``template``'s sphere union.

    ``density`` [kg/m^3] must be > 0. ``rel_tol`` is the target relative error of the quadrature
    methods. ``method="auto"`` picks, in this order:

    - ``"exact"`` when no two spheres overlap (touching allowed): sphere masses, 2/5 m r^2 and the
      parallel-axis theorem. Exact up to rounding; ``rel_error = 0``.
    - ``"axial-quadrature"`` when all centres are collinear: the cross-section at axial coordinate
      s is a disc of radius rho(s) = max_i sqrt(r_i^2 - (s - s_i)^2), so V = ∫ pi rho^2 ds,
      I_axial = rho_m ∫ (pi/2) rho^4 ds and I_perp = rho_m ∫ pi rho^2 (rho^2/4 + (s - s_c)^2) ds.
      rho^2 is one quadratic between the breakpoints (sphere ends and the kinks of the upper
      envelope of the profiles), so Gauss–Legendre per piece is exact; 8- and 16-point rules are
      compared (doubled further if needed) and their difference, ~1e-16, is ``rel_error``.
    - ``"voxel"`` otherwise: midpoint quadrature on a 2-D grid of columns along the bounding box's
      longest side, each column's chord through the union (a union of intervals) integrated
      exactly in closed form. A grid aligned with the sphere centres converges erratically (its
      error stalls and jumps with the cell size, so two agreeing levels prove nothing), hence each
      level averages 8 grids with uniformly random sub-cell shifts (fixed seed), which makes the
      estimate unbiased, and ``rel_error`` is 3 standard errors of that mean (relative; the COM
      relative to the radius of gyration). The cell size is halved from 32 across until
      ``rel_error <= rel_tol`` or (shifts x columns x spheres) would exceed 2^26; then the finest
      level is returned with its larger ``rel_error`` and a RuntimeWarning. Measured: the true
      error is 0.06-0.9 of ``rel_error``; 1e-5 takes about 1 s for 10 spheres, 1e-4 about 0.3 s.

    A specific method may be forced with ``method`` ("exact" needs non-overlapping spheres,
    "axial-quadrature" collinear centres; "voxel" works for all).
    """
    if not (_is_real(density) and density > 0.0):
        raise SceneError("density", density, "must be > 0 kg/m^3 and finite")
    if not (_is_real(rel_tol) and 0.0 < rel_tol <= 0.1):
        raise SceneError("rel_tol", rel_tol, "must be in (0, 0.1]")
    density, rel_tol = float(density), float(rel_tol)
    offsets, radii = template.offsets, template.radii
    disjoint = _disjoint(offsets, radii)
    line = _fit_line(offsets, radii)
    if method == "auto":
        method = "exact" if disjoint else ("axial-quadrature" if line is not None else "voxel")
    if method == "exact":
        if not disjoint:
            raise SceneError(
                "method", method, "needs spheres that do not overlap", f"template {template.name}"
            )
        volume, com, tensor, rel_error = _exact(offsets, radii)
        inertia, axes = _principal(tensor)
    elif method == "axial-quadrature":
        if line is None:
            raise SceneError("method", method, "needs collinear sphere centres", f"template {template.name}")
        volume, com, inertia, axes, rel_error = _axial(offsets, radii, line, rel_tol)
    elif method == "voxel":
        volume, com, tensor, rel_error = _voxel(offsets, radii, rel_tol)
        inertia, axes = _principal(tensor)
    else:
        raise SceneError("method", method, f"must be 'auto' or one of {METHODS}")
    return MassProperties(
        volume=float(volume),
        mass=float(density * volume),
        com=_read_only(com),
        principal_inertia=_read_only(density * np.asarray(inertia)),
        principal_axes=_read_only(axes),
        rel_error=float(rel_error),
        method=method,
    )


def _disjoint(offsets: np.ndarray, radii: np.ndarray) -> bool:
    """True when no two spheres overlap by more than the touching tolerance."""
    if radii.shape[0] == 1:
        return True
    d, rsum = _pair_gaps(offsets, radii)
    np.fill_diagonal(d, np.inf)
    return bool(np.all(d >= rsum * (1.0 - _TOUCH_RTOL)))


def _fit_line(offsets: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(point, unit direction) of the line through all centres, or None if they are not collinear."""
    p0 = offsets.mean(axis=0)
    rel = offsets - p0
    scale = max(float(np.abs(rel).max()), float(radii.max()))
    if radii.shape[0] == 1 or np.abs(rel).max() <= _COLLINEAR_RTOL * scale:
        return p0, np.array([1.0, 0.0, 0.0])  # coincident centres: any axis will do
    u = np.linalg.svd(rel, full_matrices=False)[2][0]
    u = u * np.sign(u[np.argmax(np.abs(u))])  # deterministic sign: largest component positive
    perp = rel - np.outer(rel @ u, u)
    if np.linalg.norm(perp, axis=1).max() > _COLLINEAR_RTOL * scale:
        return None
    return p0, u


def _principal(tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ascending principal moments and right-handed principal axes (columns) of a symmetric tensor."""
    tensor = 0.5 * (tensor + tensor.T)
    moments, axes = np.linalg.eigh(tensor)
    if moments[-1] - moments[0] <= 1e-12 * abs(moments[-1]):
        return np.full(3, moments.mean()), np.eye(3)  # isotropic: every frame is principal
    for k in range(3):  # deterministic signs: each axis' largest component positive
        if axes[np.argmax(np.abs(axes[:, k])), k] < 0.0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


def _exact(offsets: np.ndarray, radii: np.ndarray):
    """Disjoint spheres: volume, COM, geometric inertia tensor (per unit density), rel_error = 0."""
    vols = 4.0 / 3.0 * math.pi * radii**3
    volume = float(vols.sum())
    com = vols @ offsets / volume
    d = offsets - com
    own = 0.4 * vols * radii**2
    shift = vols * np.einsum("ij,ij->i", d, d)
    tensor = np.eye(3) * float((own + shift).sum()) - np.einsum("i,ij,ik->jk", vols, d, d)
    return volume, com, tensor, 0.0


def _upper_envelope_breaks(slopes: np.ndarray, icepts: np.ndarray) -> np.ndarray:
    """Abscissae where the maximum of the lines y = m x + b switches from one line to another."""
    order = np.lexsort((icepts, slopes))
    hull: list[tuple[float, float]] = []
    for m, b in zip(slopes[order], icepts[order], strict=True):
        if hull and hull[-1][0] == m:
            hull.pop()  # equal slope: sorted by intercept, the later one is higher
        while len(hull) >= 2:
            (m1, b1), (m2, b2) = hull[-2], hull[-1]
            # hull[-1] is never on top if the new line overtakes hull[-2] before hull[-1] does
            if (b1 - b) * (m2 - m1) <= (b1 - b2) * (m - m1):
                hull.pop()
            else:
                break
        hull.append((m, b))
    return np.array([(b1 - b2) / (m2 - m1) for (m1, b1), (m2, b2) in zip(hull[:-1], hull[1:], strict=True)])


def _axial_integrals(s_i: np.ndarray, r2: np.ndarray, breaks: np.ndarray, q: int):
    """V, s_c, ∫(pi/2) rho^4, ∫ pi rho^2 (rho^2/4 + (s-s_c)^2) with q-point Gauss–Legendre per piece."""
    x, w = np.polynomial.legendre.leggauss(q)
    a, b = breaks[:-1], breaks[1:]
    half = 0.5 * (b - a)
    s = (0.5 * (a + b))[:, None] + half[:, None] * x[None, :]  # [pieces, q]
    wt = half[:, None] * w[None, :]
    # The sphere that forms the surface on each piece (argmax at its midpoint), and, in case a
    # breakpoint is off, its neighbours' too: the max over these three is rho^2 on the piece.
    mid = 0.5 * (a + b)
    top = np.array([np.argmax(r2 - (m - s_i) ** 2) for m in mid])
    cand = np.stack([np.roll(top, 1), top, np.roll(top, -1)], axis=1)  # [pieces, 3]
    rho2 = r2[cand][:, None, :] - (s[..., None] - s_i[cand][:, None, :]) ** 2
    rho2 = np.maximum(rho2.max(axis=-1), 0.0)
    area = math.pi * rho2
    volume = float((wt * area).sum())
    s_c = float((wt * s * area).sum()) / volume
    i_axial = float((wt * 0.5 * math.pi * rho2**2).sum())
    i_perp = float((wt * area * (0.25 * rho2 + (s - s_c) ** 2)).sum())
    return volume, s_c, i_axial, i_perp


def _axial(offsets: np.ndarray, radii: np.ndarray, line, rel_tol: float):
    """Collinear centres: exact 1-D integrals along the line (see :func:`mass_properties`)."""
    p0, u = line
    s_i = (offsets - p0) @ u
    r2 = radii**2
    lo, hi = float((s_i - radii).min()), float((s_i + radii).max())
    # rho^2 = max_i(r_i^2 - s_i^2 + 2 s_i s) - s^2: the max of lines in s decides which sphere's
    # cap forms the surface, so its kinks and the domain ends bound the polynomial pieces.
    kinks = _upper_envelope_breaks(2.0 * s_i, r2 - s_i**2)
    breaks = np.unique(np.concatenate([[lo, hi], kinks[(kinks > lo) & (kinks < hi)]]))
    q = 8
    prev = _axial_integrals(s_i, r2, breaks, q)
    while True:
        cur = _axial_integrals(s_i, r2, breaks, 2 * q)
        volume, s_c, i_axial, i_perp = cur
        gyration = math.sqrt(i_perp / volume)
        err = max(
            abs(cur[0] - prev[0]) / volume,
            abs(cur[1] - prev[1]) / gyration,
            abs(cur[2] - prev[2]) / i_axial,
            abs(cur[3] - prev[3]) / i_perp,
        )
        q *= 2
        if err <= rel_tol or q >= 128:
            break
        prev = cur
    com = p0 + s_c * u
    # Perpendicular axes by Gram–Schmidt of the coordinate axis least aligned with u, so that an
    # x-aligned row gets the identity frame.
    e1 = np.eye(3)[np.argmin(np.abs(u))]
    e1 = e1 - (e1 @ u) * u
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    if i_axial <= i_perp:
        inertia, axes = np.array([i_axial, i_perp, i_perp]), np.column_stack([u, e1, e2])
    else:
        inertia, axes = np.array([i_perp, i_perp, i_axial]), np.column_stack([e1, e2, u])
    return volume, com, inertia, axes, max(err, np.finfo(float).eps)


def _column_moments(cx, cp, cq, r2, grid_p, grid_q):
    """Integrals over the union along x for each column (p, q): ∫dx, ∫x dx, ∫x^2 dx, each [columns]."""
    length = np.zeros(grid_p.shape[0])
    first = np.zeros(grid_p.shape[0])
    second = np.zeros(grid_p.shape[0])
    disc = r2[None, :] - (grid_p[:, None] - cp[None, :]) ** 2 - (grid_q[:, None] - cq[None, :]) ** 2
    hit = disc > 0.0
    cols = np.flatnonzero(hit.any(axis=1))  # columns that pass through the union
    if cols.size == 0:
        return length, first, second
    hit = hit[cols]
    half = np.sqrt(np.maximum(disc[cols], 0.0))
    a = cx[None, :] - half
    b = cx[None, :] + half
    # A sphere the column misses becomes the empty interval at the column's first start, so it
    # sorts first and merges away without opening a gap.
    start = np.where(hit, a, np.inf).min(axis=1, keepdims=True)
    a = np.where(hit, a, start)
    b = np.where(hit, b, start)
    order = np.argsort(a, axis=1)
    a = np.take_along_axis(a, order, axis=1)
    b = np.take_along_axis(b, order, axis=1)
    sums = np.zeros((3, cols.size))

    def flush(lo, hi):
        dl = hi - lo
        sums[0] += dl
        sums[1] += dl * 0.5 * (lo + hi)
        sums[2] += dl * (lo * lo + lo * hi + hi * hi) / 3.0

    cur_a, cur_b = a[:, 0].copy(), b[:, 0].copy()
    for k in range(1, a.shape[1]):  # sweep the intervals sorted by start, merging overlaps
        ak, bk = a[:, k], b[:, k]
        gap = ak > cur_b
        if gap.any():
            flush(np.where(gap, cur_a, 0.0), np.where(gap, cur_b, 0.0))
            cur_a = np.where(gap, ak, cur_a)
        cur_b = np.where(gap, bk, np.maximum(cur_b, bk))
    flush(cur_a, cur_b)
    length[cols], first[cols], second[cols] = sums
    return length, first, second


def _voxel_level(c: np.ndarray, r2: np.ndarray, ext: np.ndarray, axis: int, h: float, shift: np.ndarray):
    """Volume, first moments [3] and second moments [3, 3] (about the box centre) on one shifted grid.

    Column centres sit at -ext/2 + (j + shift) h, j = 0 .. ceil(ext/h), which covers the box for any
    shift in [0, 1)^2; a uniformly random shift makes the midpoint sum an unbiased estimate.
    """
    p, q = [k for k in range(3) if k != axis]
    gp = -0.5 * ext[p] + (np.arange(math.ceil(ext[p] / h) + 1) + shift[0]) * h
    gq = -0.5 * ext[q] + (np.arange(math.ceil(ext[q] / h) + 1) + shift[1]) * h
    # sums: 1, x, p, q, xx, pp, qq, xp, xq, pq
    sums = np.zeros(10)
    rows_per_chunk = max(1, _VOXEL_CHUNK // (r2.shape[0] * gq.shape[0]))
    for start in range(0, gp.shape[0], rows_per_chunk):
        pp, qq = np.meshgrid(gp[start : start + rows_per_chunk], gq, indexing="ij")
        pp, qq = pp.ravel(), qq.ravel()
        length, first, second = _column_moments(c[:, axis], c[:, p], c[:, q], r2, pp, qq)
        sums += [
            length.sum(),
            first.sum(),
            pp @ length,
            qq @ length,
            second.sum(),
            (pp * pp) @ length,
            (qq * qq) @ length,
            pp @ first,
            qq @ first,
            (pp * qq) @ length,
        ]
    sums *= h * h
    first_m = np.zeros(3)
    first_m[[axis, p, q]] = sums[1:4]
    second_m = np.zeros((3, 3))
    second_m[axis, axis], second_m[p, p], second_m[q, q] = sums[4:7]
    second_m[axis, p] = second_m[p, axis] = sums[7]
    second_m[axis, q] = second_m[q, axis] = sums[8]
    second_m[p, q] = second_m[q, p] = sums[9]
    return sums[0], first_m, second_m


def _derived(volume: float, first_m: np.ndarray, second_m: np.ndarray):
    """COM [3], inertia tensor about the COM per unit density [3, 3], its ascending eigenvalues [3]."""
    com = first_m / volume
    central = second_m - volume * np.outer(com, com)
    tensor = np.eye(3) * np.trace(central) - central
    return com, tensor, np.linalg.eigvalsh(tensor)


def _voxel(offsets: np.ndarray, radii: np.ndarray, rel_tol: float):
    """General union: randomly shifted column grids, refined (see :func:`mass_properties`)."""
    lo = (offsets - radii[:, None]).min(axis=0)
    hi = (offsets + radii[:, None]).max(axis=0)
    centre, ext = 0.5 * (lo + hi), hi - lo
    c = offsets - centre  # work about the box centre to keep second moments well conditioned
    r2 = radii**2
    n = radii.shape[0]
    axis = int(np.argmax(ext))  # integrate exactly along the longest side: fewest columns
    p, q = [k for k in range(3) if k != axis]
    rng = np.random.default_rng(_VOXEL_SEED)  # fixed seed: the same template gives the same numbers
    cells = _VOXEL_START_CELLS
    best = None
    while True:
        h = max(ext[p], ext[q]) / cells
        work = _VOXEL_SHIFTS * (math.ceil(ext[p] / h) + 1) * (math.ceil(ext[q] / h) + 1) * n
        if best is not None and work > _VOXEL_WORK_CAP:
            break
        raw = [_voxel_level(c, r2, ext, axis, h, rng.random(2)) for _ in range(_VOXEL_SHIFTS)]
        volumes = np.array([v for v, _, _ in raw])
        per_shift = [_derived(*r) for r in raw]
        volume = float(volumes.mean())
        com, tensor, moments = _derived(
            volume, np.mean([f for _, f, _ in raw], axis=0), np.mean([s for _, _, s in raw], axis=0)
        )
        # Standard errors of the mean over the shifts, relative; COM relative to the gyration radius.
        k = _VOXEL_SHIFTS
        se_v = volumes.std(ddof=1) / math.sqrt(k) / volume
        se_c = np.std([d[0] for d in per_shift], axis=0, ddof=1).max() / math.sqrt(k)
        se_c /= math.sqrt(moments[-1] / volume)
        se_m = (np.std([d[2] for d in per_shift], axis=0, ddof=1) / math.sqrt(k) / moments).max()
        err = _VOXEL_SIGMAS * float(max(se_v, se_c, se_m))
        best = (volume, com, tensor, err)
        if err <= rel_tol:
            break
        cells *= 2
    volume, com, tensor, err = best
    if err > rel_tol:
        warnings.warn(
            f"voxel mass properties stopped at the work cap with rel_error {err:.3g} > rel_tol {rel_tol:.3g}",
            RuntimeWarning,
            stacklevel=3,
        )
    return volume, com + centre, tensor, err
