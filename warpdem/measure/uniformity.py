"""Throwing uniformity: how evenly a machine spreads pieces over the ground (the paper's Eqs. 5-6).

The measurement follows section 3.7 of the cotton-stalk paper (Processes 2024, 12(8), 1770), whose
field method matches GB/T 24675.6 / NY/T 500: three measuring points equally spaced along the
machine's travel, each as wide as the spread and 1 m long, each split into 5 equal cells across the
travel; the pieces in each cell are weighed and

    m_bar = (1/n) * sum_i M_i                              (Eq. 5, read as the mean)
    s     = sqrt( sum_i (M_i - m_bar)^2 / (n - 1) )        (sample standard deviation, n - 1 = 4)
    Y     = (1 - s / m_bar) * 100 %                        (Eq. 6)

The paper's Eq. 5 defines M as the *sum* of the five cell masses, but Eq. 6 subtracts M from each
cell mass, which only makes sense if M is the *mean*; and the paper calls Y "unevenness" although a
larger Y means a more even spread (``shared/reference/paper-data.md``). We follow Eq. 6 with M the
mean, so Y = 1 - CV: this is the only reading under which the paper's 83-87 % fits the few tens of
pieces per cell it had (with M the sum, Y would be ~97 % for any spread). Y is 100 % for equal cells
and has no lower bound: it is negative whenever s > m_bar, e.g. (1 - sqrt(5)) * 100 = -123.6 % when
all the mass lies in one of five cells.

Everything here is a function of where the pieces came to rest (:func:`find_landings` reads that
from a run's frames); nothing touches the engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from warpdem.errors import InputError

__all__ = [
    "Landing",
    "UniformityResult",
    "uniformity_index",
    "find_landings",
    "landings_from_run",
    "throwing_uniformity",
    "uniformity_from_run",
    "landing_map",
    "DEFAULT_SPEED_THRESHOLD",
    "DEFAULT_SPREAD_QUANTILES",
    "DEFAULT_DENSITY",
]

DEFAULT_SPEED_THRESHOLD = 0.05
"""Speed below which a piece on the ground counts as at rest [m/s]: far below throw speeds (~10 m/s)
and the machine's 2.2 m/s, above the residual jitter of a settled DEM contact."""

DEFAULT_SPREAD_QUANTILES = (0.025, 0.975)
"""Mass quantiles that bound the spread (lateral) and the landed extent (along travel): the central
95 % of the mass, so that a few far bouncers do not widen the strips into empty edge cells."""

DEFAULT_DENSITY = 1170.0
"""Stalk density used only when a run has no ``body_mass`` [kg/m^3] (the paper's centre value);
Y does not depend on it, the cell masses in kg do."""

_TRAVEL_AXES = ("x", "y")


# --------------------------------------------------------------------------------------------------
# Eqs. 5-6


def uniformity_index(cell_mass) -> float:
    """Throwing uniformity Y [%] of one measuring point from its cell masses (Eqs. 5-6).

    ``Y = (1 - s / m_bar) * 100`` with ``m_bar`` the mean and ``s`` the sample standard deviation
    (ddof = 1) of the cell masses; see the module docstring for the paper's sum/mean slip. Y is 100 for
    equal cells and negative when ``s > m_bar``. Raises :class:`InputError` for fewer than 2 cells,
    a negative or non-finite mass, or cells that hold no mass at all (Y is undefined there).
    """
    m = np.asarray(cell_mass, dtype=float).ravel()
    if m.size < 2:
        raise InputError(f"cell_mass has {m.size} cell(s): a uniformity needs at least 2 (the paper uses 5)")
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise InputError(f"cell_mass = {m.tolist()} is not allowed: masses must be finite and >= 0 kg")
    mean = m.mean()
    if mean <= 0:
        raise InputError("cell_mass are all 0 kg: the measuring point holds no pieces, Y is undefined")
    return float((1.0 - m.std(ddof=1) / mean) * 100.0)


# --------------------------------------------------------------------------------------------------
# Where the pieces came to rest


@dataclass(frozen=True)
class Landing:
    """Where each body of a run came to rest on the ground."""

    position: np.ndarray
    """Ground position (x, y) of each body where it came to rest [m], shape [body_count, 2]; NaN where
    the body never landed."""
    landed: np.ndarray
    """Whether the body ends the run on the ground, shape [body_count] (bool)."""
    moving: np.ndarray
    """Landed bodies still faster than the speed threshold at the last frame, shape [body_count]
    (bool); their position is the last frame's."""
    frame: np.ndarray
    """Frame index of the landing, shape [body_count] (int); -1 where the body never landed."""
    mass: np.ndarray
    """Body mass [kg], shape [body_count]."""
    height: float
    """Height threshold used: a body is on the ground while its centre is below it [m]."""
    speed: float
    """Speed threshold used: a body on the ground is at rest while slower than it [m/s]."""
    mass_source: str = "given"
    """Where the masses came from ("body_mass", "sphere volume x density", or "given")."""

    @property
    def n_airborne(self) -> int:
        """Bodies not on the ground at the last frame (still in the machine or in the air)."""
        return int(np.count_nonzero(~self.landed))

    @property
    def n_moving(self) -> int:
        """Bodies on the ground at the last frame but not yet at rest."""
        return int(np.count_nonzero(self.moving))


def find_landings(
    body_pos,
    body_vel,
    *,
    height: float,
    speed: float = DEFAULT_SPEED_THRESHOLD,
    ground_z: float = 0.0,
    mass=None,
) -> Landing:
    """Find where each body came to rest, from its centre positions and velocities over the frames.

    A body is *on the ground* in a frame while its centre is less than ``height`` above ``ground_z``
    and *at rest* while it is also slower than ``speed``. Its landing is the first frame after which
    it stays at rest to the end (a bounce or a later kick resets it); a body that ends on the ground
    but still moving lands at its last-frame position and is flagged ``moving``. A body not on the
    ground at the last frame has not landed (``n_airborne``).

    ``body_pos``, ``body_vel``: [m], [m/s], shape [frame_count, body_count, 3], z up.
    """
    pos = _finite_array(body_pos, "body_pos", ndim=3, last=3)
    vel = _finite_array(body_vel, "body_vel", ndim=3, last=3)
    if vel.shape != pos.shape:
        raise InputError(f"body_vel has shape {vel.shape}: expected body_pos's shape {pos.shape}")
    if not (np.isfinite(height) and height > 0):
        raise InputError(f"height = {height!r} is not allowed: a height threshold > 0 m")
    if not (np.isfinite(speed) and speed > 0):
        raise InputError(f"speed = {speed!r} is not allowed: a speed threshold > 0 m/s")
    n_frames, n_bodies, _ = pos.shape
    if n_frames == 0 or n_bodies == 0:
        raise InputError(f"body_pos has shape {pos.shape}: expected at least one frame and one body")
    m = np.ones(n_bodies) if mass is None else _check_mass(mass, n_bodies, "mass")

    low = (pos[:, :, 2] - ground_z) < height
    rest = low & (np.linalg.norm(vel, axis=2) < speed)
    # The landing frame is one past the last frame that was not at rest.
    not_rest = ~rest
    last_not_rest = np.where(not_rest.any(axis=0), n_frames - 1 - np.argmax(not_rest[::-1], axis=0), -1)
    at_rest = rest[-1]
    moving = low[-1] & ~at_rest
    landed = at_rest | moving
    frame = np.where(at_rest, last_not_rest + 1, np.where(moving, n_frames - 1, -1))
    position = np.full((n_bodies, 2), np.nan)
    idx = np.flatnonzero(landed)
    position[idx] = pos[frame[idx], idx, :2]
    return Landing(
        position=position,
        landed=landed,
        moving=moving,
        frame=frame,
        mass=m,
        height=float(height),
        speed=float(speed),
    )


def landings_from_run(
    run,
    *,
    height: float | None = None,
    speed: float = DEFAULT_SPEED_THRESHOLD,
    ground_z: float = 0.0,
    density: float = DEFAULT_DENSITY,
) -> Landing:
    """Read ``RUN/frames.npz`` and find where each body came to rest (:func:`find_landings`).

    ``height`` defaults to 2x the largest sphere radius: a clump lying on the ground (centre at about
    one radius) or on one layer of others is counted, one in the machine is not. Masses come from
    ``body_mass`` when the run has it, otherwise from the summed sphere volumes x ``density``.
    """
    path, data = _open_frames(run)
    with data:
        body_pos = _read(data, path, "body_pos")
        body_vel = _read(data, path, "body_vel")
        radius = _finite_array(_read(data, path, "sphere_radius"), f"{path}: sphere_radius", ndim=1)
        if radius.size == 0 or np.any(radius <= 0):
            raise InputError(f"{path}: sphere_radius must hold at least one radius, all > 0 m")
        n_bodies = np.shape(body_pos)[1] if np.ndim(body_pos) == 3 else 0
        if "body_mass" in data.files:
            mass = _check_mass(data["body_mass"], n_bodies, f"{path}: body_mass")
            source = "body_mass"
        else:
            mass = _mass_from_spheres(_read(data, path, "sphere_body"), radius, n_bodies, density, path)
            source = f"sphere volume x {density:g} kg/m^3 (no body_mass in the run)"
    if height is None:
        height = 2.0 * float(radius.max())
    try:
        landing = find_landings(body_pos, body_vel, height=height, speed=speed, ground_z=ground_z, mass=mass)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    return replace(landing, mass_source=source)


# --------------------------------------------------------------------------------------------------
# The measurement


@dataclass(frozen=True)
class UniformityResult:
    """Throwing uniformity of a spread: Y per measuring point, the spread and the throw distances."""

    points: list[float]
    """Uniformity Y of each measuring point [%] (Eqs. 5-6), in travel order."""
    mean_pct: float
    """Mean of ``points`` [%]."""
    point_centres: list[float]
    """Centre of each measuring point along the travel direction [m]."""
    point_length: float
    """Length of each measuring point along the travel direction [m]."""
    cell_mass: np.ndarray
    """Mass in each cell [kg], shape [point_count, cell_count], cells ordered by lateral coordinate."""
    cell_count: np.ndarray
    """Pieces in each cell, shape [point_count, cell_count]."""
    random_floor_pct: list[float]
    """Y that pieces dropped independently at random would give, per point [%]: (1 - sqrt((1 + cv_m^2)
    / n_bar)) * 100 with n_bar the mean pieces per cell and cv_m the pieces' mass CV (an estimate of
    the counting-noise ceiling; a measured Y near it means the point holds too few pieces to say more)."""
    spread: tuple[float, float]
    """Lateral bounds of the measuring points [m] (coordinate across the travel)."""
    spread_width: float
    """Width of the spread, ``spread[1] - spread[0]`` [m]."""
    travel_axis: str
    """Ground axis of the machine's travel ("x" or "y"); the lateral axis is the other one."""
    outlet: float
    """Lateral coordinate of the machine's outlet (or centreline) the throw distance is taken from [m]."""
    throw_percentiles: dict[str, float]
    """Mass-weighted percentiles of the throw distance |lateral - outlet| [m]: keys p5, p25, p50, p75,
    p95, and mean."""
    throw_hist_edges: np.ndarray
    """Bin edges of the throw-distance histogram [m], shape [bin_count + 1]."""
    throw_hist_mass: np.ndarray
    """Landed mass per throw-distance bin [kg], shape [bin_count]."""
    throw_hist_count: np.ndarray
    """Landed pieces per throw-distance bin, shape [bin_count]."""
    n_total: int
    """Pieces in the run (landed or not)."""
    n_landed: int
    """Pieces that came to rest on the ground (the only ones measured)."""
    n_airborne: int
    """Pieces excluded because they were not on the ground at the end (in the machine or in the air)."""
    n_moving: int
    """Landed pieces still moving at the end, measured at their last-frame position."""
    n_in_points: int
    """Landed pieces inside a measuring point's cells."""
    mass_landed: float
    """Total landed mass [kg]."""
    mass_source: str = "given"
    """Where the masses came from."""
    positions: np.ndarray = field(default=None, repr=False)
    """Landed positions in (travel, lateral) coordinates [m], shape [n_landed, 2] (for the map)."""
    masses: np.ndarray = field(default=None, repr=False)
    """Landed masses [kg], shape [n_landed] (for the map)."""

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (lists and floats); the per-piece positions are left out."""
        return {
            "points": [float(y) for y in self.points],
            "mean_pct": float(self.mean_pct),
            "point_centres_m": [float(c) for c in self.point_centres],
            "point_length_m": float(self.point_length),
            "cell_mass_kg": self.cell_mass.tolist(),
            "cell_count": self.cell_count.astype(int).tolist(),
            "random_floor_pct": [float(y) for y in self.random_floor_pct],
            "spread_m": [float(v) for v in self.spread],
            "spread_width_m": float(self.spread_width),
            "travel_axis": self.travel_axis,
            "outlet_m": float(self.outlet),
            "throw_distance_m": {
                "percentiles": {k: float(v) for k, v in self.throw_percentiles.items()},
                "hist_edges": self.throw_hist_edges.tolist(),
                "hist_mass_kg": self.throw_hist_mass.tolist(),
                "hist_count": self.throw_hist_count.astype(int).tolist(),
            },
            "n_total": self.n_total,
            "n_landed": self.n_landed,
            "n_airborne": self.n_airborne,
            "n_moving": self.n_moving,
            "n_in_points": self.n_in_points,
            "mass_landed_kg": float(self.mass_landed),
            "mass_source": self.mass_source,
        }


def throwing_uniformity(
    landing_xy,
    mass,
    *,
    travel_axis: str = "x",
    centres=None,
    n_points: int = 3,
    point_length: float = 1.0,
    n_cells: int = 5,
    spread=None,
    spread_quantiles=DEFAULT_SPREAD_QUANTILES,
    outlet: float = 0.0,
    hist_bins: int = 20,
    n_airborne: int = 0,
    n_moving: int = 0,
    mass_source: str = "given",
) -> UniformityResult:
    """Throwing uniformity of landed pieces, as the paper measured it (section 3.7, Eqs. 5-6).

    ``landing_xy``: ground positions (x, y) [m], shape [N, 2]; ``mass``: [kg], shape [N], all > 0.
    ``travel_axis``: the machine's travel direction on the ground; the other axis is lateral.
    ``centres``: travel coordinates of the measuring points [m]; by default ``n_points`` points
    equally spaced inside the landed extent along travel (its ``spread_quantiles`` mass quantiles),
    at 1/4, 1/2 and 3/4 of it for three points, which keeps them off the start-up and the tail.
    Each point is ``point_length`` long (centred on its centre) and spans ``spread`` across: by
    default the ``spread_quantiles`` mass quantiles of the lateral coordinate. It is split into
    ``n_cells`` equal cells; a piece counts in the cell holding its centre (as a weighed pick-up
    would). ``outlet``: lateral coordinate of the machine's outlet or centreline [m]; the throw
    distance is ``|lateral - outlet|``. ``n_airborne``/``n_moving`` are carried into the result.
    """
    xy = _finite_array(landing_xy, "landing_xy", ndim=2, last=2)
    m = _check_mass(mass, xy.shape[0], "mass")
    if travel_axis not in _TRAVEL_AXES:
        raise InputError(f"travel_axis = {travel_axis!r} is not allowed: one of {_TRAVEL_AXES}")
    if xy.shape[0] == 0:
        raise InputError(
            f"no piece landed ({n_airborne} still off the ground): nothing to measure the uniformity on"
        )
    if not (np.isfinite(point_length) and point_length > 0):
        raise InputError(
            f"point_length = {point_length!r} is not allowed: a length > 0 m (the paper uses 1 m)"
        )
    if not np.isfinite(outlet):
        raise InputError(f"outlet = {outlet!r} is not allowed: a finite lateral coordinate [m]")
    if int(n_cells) != n_cells or n_cells < 2:
        raise InputError(f"n_cells = {n_cells!r} is not allowed: an integer >= 2 (the paper uses 5)")
    if int(hist_bins) != hist_bins or hist_bins < 1:
        raise InputError(f"hist_bins = {hist_bins!r} is not allowed: an integer >= 1")
    q_lo, q_hi = _check_quantiles(spread_quantiles)
    n_cells, hist_bins = int(n_cells), int(hist_bins)

    i_travel = _TRAVEL_AXES.index(travel_axis)
    along, across = xy[:, i_travel], xy[:, 1 - i_travel]

    if spread is None:
        lo, hi = _weighted_quantile(across, m, [q_lo, q_hi])
    else:
        lo, hi = _pair(spread, "spread")
    if not hi > lo:
        raise InputError(
            f"spread = ({lo:g}, {hi:g}) m has no width: the pieces landed on one line across the travel; "
            "give spread=(low, high) explicitly"
        )

    if centres is None:
        if int(n_points) != n_points or n_points < 1:
            raise InputError(f"n_points = {n_points!r} is not allowed: an integer >= 1 (the paper uses 3)")
        t_lo, t_hi = _weighted_quantile(along, m, [q_lo, q_hi])
        centres = t_lo + (t_hi - t_lo) * np.arange(1, n_points + 1) / (n_points + 1)
    centres = np.sort(_finite_array(centres, "centres", ndim=1))
    if centres.size == 0:
        raise InputError("centres is empty: give at least one measuring point")
    if centres.size > 1 and np.min(np.diff(centres)) < point_length * (1.0 - 1e-9):
        raise InputError(
            f"measuring points at {np.round(centres, 3).tolist()} m along {travel_axis} are closer than "
            f"their length {point_length:g} m and would overlap: the landed extent is too short for the "
            "default spacing; give centres explicitly or a shorter point_length"
        )

    width = (hi - lo) / n_cells
    cell_mass = np.zeros((centres.size, n_cells))
    cell_count = np.zeros((centres.size, n_cells), dtype=int)
    floors = []
    in_points = 0
    inside_lateral = (across >= lo) & (across <= hi)
    cell_of = np.clip(np.floor((across - lo) / width).astype(int), 0, n_cells - 1)
    for k, c in enumerate(centres):
        sel = inside_lateral & (along >= c - 0.5 * point_length) & (along < c + 0.5 * point_length)
        in_points += int(np.count_nonzero(sel))
        np.add.at(cell_mass[k], cell_of[sel], m[sel])
        np.add.at(cell_count[k], cell_of[sel], 1)
        floors.append(_random_floor(m[sel], n_cells))
    ys = []
    for k, c in enumerate(centres):
        try:
            ys.append(uniformity_index(cell_mass[k]))
        except InputError:
            raise InputError(
                f"measuring point {k + 1} at {travel_axis} = {c:g} m holds no landed piece: move it into the "
                f"landed extent or widen it (point_length = {point_length:g} m)"
            ) from None

    dist = np.abs(across - outlet)
    pct = dict(
        zip(
            ("p5", "p25", "p50", "p75", "p95"),
            _weighted_quantile(dist, m, [0.05, 0.25, 0.5, 0.75, 0.95]),
            strict=True,
        )
    )
    pct["mean"] = float(np.average(dist, weights=m))
    d_max = float(dist.max())
    edges = np.linspace(0.0, d_max if d_max > 0 else 1.0, hist_bins + 1)
    hist_mass, _ = np.histogram(dist, bins=edges, weights=m)
    hist_count, _ = np.histogram(dist, bins=edges)

    return UniformityResult(
        points=ys,
        mean_pct=float(np.mean(ys)),
        point_centres=[float(c) for c in centres],
        point_length=float(point_length),
        cell_mass=cell_mass,
        cell_count=cell_count,
        random_floor_pct=floors,
        spread=(float(lo), float(hi)),
        spread_width=float(hi - lo),
        travel_axis=travel_axis,
        outlet=float(outlet),
        throw_percentiles={k: float(v) for k, v in pct.items()},
        throw_hist_edges=edges,
        throw_hist_mass=hist_mass,
        throw_hist_count=hist_count,
        n_total=int(xy.shape[0] + n_airborne),
        n_landed=int(xy.shape[0]),
        n_airborne=int(n_airborne),
        n_moving=int(n_moving),
        n_in_points=in_points,
        mass_landed=float(m.sum()),
        mass_source=mass_source,
        positions=np.column_stack([along, across]),
        masses=m,
    )


PIECES_PER_POINT = 40
"""Pieces a measuring point is expected to hold with ``point_length="auto"`` (5 cells of ~8: a
random floor of Y near 65 %)."""


def auto_point_length(along: np.ndarray, pieces: int = PIECES_PER_POINT) -> float:
    """Length [m] of a measuring point expected to hold ``pieces`` landings: the landings'
    density along the travel over their central 95 % (2.5-97.5 % quantiles of ``along``, the
    landed coordinates along the travel [m]), at least the paper's 1 m and at most a quarter of
    that extent (the three points' spacing). With the ~2500 pieces of the paper's feed a 1 m point
    holds ~100; with the 200-500 of a smoke or quick run it would hold a handful and Y would
    measure counting noise."""
    along = np.asarray(along, dtype=float)
    lo, hi = np.quantile(along, [0.025, 0.975])
    per_m = along.size / max(hi - lo, 1e-9)
    return float(np.clip(pieces / per_m, 1.0, max(0.25 * (hi - lo), 1.0)))


def uniformity_from_run(
    run,
    *,
    travel_axis: str = "x",
    height: float | None = None,
    speed: float = DEFAULT_SPEED_THRESHOLD,
    ground_z: float = 0.0,
    density: float = DEFAULT_DENSITY,
    **options,
) -> UniformityResult:
    """Throwing uniformity of a run folder: :func:`landings_from_run` then :func:`throwing_uniformity`.

    Pieces that never landed are excluded and counted (``n_airborne``); ``options`` go to
    :func:`throwing_uniformity` (``centres``, ``point_length``, ``spread``, ``outlet``, ...);
    ``point_length="auto"``: :func:`auto_point_length` of the landings.
    """
    landing = landings_from_run(run, height=height, speed=speed, ground_z=ground_z, density=density)
    if not landing.landed.any():
        raise InputError(
            f"{_frames_path(run)}: none of the {landing.landed.size} pieces is on the ground at the last "
            f"frame (centre below {landing.height:g} m): the run has not finished throwing"
        )
    if options.get("point_length") == "auto":
        along = landing.position[landing.landed][:, 0 if travel_axis == "x" else 1]
        options["point_length"] = auto_point_length(along)
    return throwing_uniformity(
        landing.position[landing.landed],
        landing.mass[landing.landed],
        travel_axis=travel_axis,
        n_airborne=landing.n_airborne,
        n_moving=landing.n_moving,
        mass_source=landing.mass_source,
        **options,
    )


# --------------------------------------------------------------------------------------------------
# The picture


def landing_map(
    result: UniformityResult, path, *, bin_size: float | None = None, title: str | None = None
) -> Path:
    """Write a landing map to ``path`` (PNG): landed mass per ground cell as a heat map, travel
    left to right, with the measuring points, their cells and each point's Y drawn on it.

    ``bin_size``: side of the square map cells [m]; by default half a measuring cell's width (so the
    map resolves what the cells average), coarsened if the map would exceed 400 cells a side.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    if result.positions is None or result.masses is None:
        raise InputError("result holds no landing positions: compute it with throwing_uniformity()")
    n_cells = result.cell_mass.shape[1]
    cell_w = result.spread_width / n_cells
    if bin_size is None:
        bin_size = 0.5 * cell_w
    if not (np.isfinite(bin_size) and bin_size > 0):
        raise InputError(f"bin_size = {bin_size!r} is not allowed: a map cell size > 0 m")
    t, lat = result.positions[:, 0], result.positions[:, 1]
    half = 0.5 * result.point_length
    t_lo = min(t.min(), result.point_centres[0] - half)
    t_hi = max(t.max(), result.point_centres[-1] + half)
    l_lo = min(lat.min(), result.spread[0], result.outlet)
    l_hi = max(lat.max(), result.spread[1], result.outlet)
    bin_size = max(bin_size, (t_hi - t_lo) / 400, (l_hi - l_lo) / 400)
    t_edges = np.arange(t_lo - bin_size, t_hi + 2 * bin_size, bin_size)
    l_edges = np.arange(l_lo - bin_size, l_hi + 2 * bin_size, bin_size)
    hist, _, _ = np.histogram2d(t, lat, bins=[t_edges, l_edges], weights=result.masses)

    span_t, span_l = t_edges[-1] - t_edges[0], l_edges[-1] - l_edges[0]
    fig_w = 11.0
    fig_h = float(np.clip(fig_w * span_l / span_t + 1.6, 3.0, 9.0))
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=110)
    try:
        mesh = ax.pcolormesh(
            t_edges, l_edges, np.ma.masked_equal(hist.T, 0.0), cmap="viridis", shading="flat"
        )
        cax = make_axes_locatable(ax).append_axes("right", size="2%", pad=0.1)  # as tall as the map
        cbar = fig.colorbar(mesh, cax=cax)
        cbar.set_label(f"landed mass per {bin_size:.3g} x {bin_size:.3g} m cell [kg]")
        lateral_axis = "y" if result.travel_axis == "x" else "x"
        for k, (c, y) in enumerate(zip(result.point_centres, result.points, strict=True)):
            x0 = c - half
            ax.add_patch(
                Rectangle(
                    (x0, result.spread[0]),
                    result.point_length,
                    result.spread_width,
                    fill=False,
                    ec="red",
                    lw=1.6,
                )
            )
            for j in range(1, n_cells):
                yy = result.spread[0] + j * cell_w
                ax.plot([x0, x0 + result.point_length], [yy, yy], color="red", lw=0.8)
            ax.text(
                c,
                result.spread[1] + 0.02 * span_l,
                f"P{k + 1}: Y = {y:.1f} %",
                ha="center",
                va="bottom",
                color="red",
                fontsize=9,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5},
            )
        ax.axhline(result.outlet, color="0.4", ls="--", lw=0.8)
        ax.text(t_edges[0], result.outlet, " outlet", color="0.3", fontsize=8, va="bottom")
        ax.set_xlim(t_edges[0], t_edges[-1])
        ax.set_ylim(l_edges[0], l_edges[-1] + 0.08 * span_l)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{result.travel_axis} (travel) [m]")
        ax.set_ylabel(f"{lateral_axis} (lateral) [m]")
        ax.set_title(
            title
            or f"Landing map: mean Y = {result.mean_pct:.1f} %, spread {result.spread_width:.2f} m, "
            f"{result.n_landed} landed, {result.n_airborne} excluded (not landed)",
            fontsize=10,
        )
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


# --------------------------------------------------------------------------------------------------
# Helpers


def _frames_path(run) -> Path:
    p = Path(run)
    return p if p.suffix == ".npz" else p / "frames.npz"


def _open_frames(run):
    path = _frames_path(run)
    if not path.is_file():
        raise InputError(f"{path}: no such file: a run folder holds frames.npz (written by the engine)")
    try:
        return path, np.load(path, allow_pickle=False)
    except Exception as exc:  # a truncated or foreign file: name it, do not traceback
        raise InputError(
            f"{path}: cannot be read as an .npz frames file ({type(exc).__name__}: {exc})"
        ) from None


def _read(data, path, key):
    if key not in data.files:
        raise InputError(f"{path}: field {key!r} is missing; the file has {sorted(data.files)}")
    try:
        return data[key]
    except Exception as exc:
        raise InputError(f"{path}: field {key!r} cannot be read ({type(exc).__name__}: {exc})") from None


def _finite_array(value, name, *, ndim, last=None) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} cannot be read as numbers") from None
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        want = f"{ndim}-D" + (f" with last axis {last}" if last is not None else "")
        raise InputError(f"{name} has shape {a.shape}: expected a {want} array")
    bad = ~np.isfinite(a)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(
            f"{name} holds {int(bad.sum())} non-finite value(s) (first at index {where}): "
            "expected finite numbers"
        )
    return a


def _check_mass(mass, n, name) -> np.ndarray:
    m = _finite_array(mass, name, ndim=1)
    if m.shape[0] != n:
        raise InputError(f"{name} has {m.shape[0]} entries: expected one per piece ({n})")
    if np.any(m <= 0):
        i = int(np.flatnonzero(m <= 0)[0])
        raise InputError(f"{name}[{i}] = {m[i]!r} kg is not allowed: masses must be > 0 kg")
    return m


def _mass_from_spheres(sphere_body, radius, n_bodies, density, path) -> np.ndarray:
    body = np.asarray(sphere_body)
    if body.shape != radius.shape or not np.issubdtype(body.dtype, np.integer):
        raise InputError(f"{path}: sphere_body must be integers of sphere_radius's shape {radius.shape}")
    if body.size and (body.min() < 0 or body.max() >= n_bodies):
        raise InputError(f"{path}: sphere_body holds ids outside 0..{n_bodies - 1}")
    if not (np.isfinite(density) and density > 0):
        raise InputError(f"density = {density!r} is not allowed: > 0 kg/m^3")
    # Overlapping spheres of one clump are counted whole: the masses are then proportional to the
    # pieces' lengths for a fixed sphere spacing, which is all Y needs.
    mass = np.bincount(body, weights=4.0 / 3.0 * np.pi * radius**3, minlength=n_bodies) * density
    if np.any(mass <= 0):
        raise InputError(f"{path}: body {int(np.flatnonzero(mass <= 0)[0])} has no sphere and no body_mass")
    return mass


def _check_quantiles(q) -> tuple[float, float]:
    lo, hi = _pair(q, "spread_quantiles")
    if not 0.0 <= lo < hi <= 1.0:
        raise InputError(f"spread_quantiles = ({lo:g}, {hi:g}) is not allowed: 0 <= low < high <= 1")
    return lo, hi


def _pair(value, name) -> tuple[float, float]:
    a = np.asarray(value, dtype=float).ravel()
    if a.size != 2 or not np.all(np.isfinite(a)):
        raise InputError(f"{name} = {value!r} is not allowed: two finite numbers (low, high)")
    return float(a[0]), float(a[1])


def _weighted_quantile(values, weights, q) -> np.ndarray:
    """Quantiles of ``values`` weighted by ``weights``: the mass-midpoint CDF, linearly interpolated
    (equal weights give numpy's 'hazen' quantiles)."""
    order = np.argsort(values)
    v, w = values[order], weights[order]
    cdf = (np.cumsum(w) - 0.5 * w) / w.sum()
    return np.interp(q, cdf, v)


def _random_floor(m, n_cells) -> float:
    """Y that the same pieces would give if each fell in a cell at random (compound Poisson)."""
    if m.size == 0:
        return float("nan")
    cv2 = float(np.var(m) / np.mean(m) ** 2)
    return float((1.0 - np.sqrt((1.0 + cv2) * n_cells / m.size)) * 100.0)
