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
larger Y means a more even spread (``docs/paper.md``). We follow Eq. 6 with M the
mean, so Y = 1 - CV: this is the only reading under which the paper's 83-87 % fits the few tens of
pieces per cell it had (with M the sum, Y would be ~97 % for any spread). Y is 100 % for equal cells
and has no lower bound: it is negative whenever s > m_bar, e.g. (1 - sqrt(5)) * 100 = -123.6 % when
all the mass lies in one of five cells.

Everything here is a function of where the pieces came to rest (:mod:`warpdem.measure.landings`
reads that from a run's frames; :mod:`warpdem.measure.landing_map` draws it); nothing touches the
engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.landings import (
    DEFAULT_DENSITY,
    DEFAULT_SPEED_THRESHOLD,
    Landing,
    check_mass,
    find_landings,
    finite_array,
    frames_path,
    landings_from_run,
)
from warpdem.measure.runs import THROWING_TESTS, read_run_record

__all__ = [
    "Landing",
    "UniformityResult",
    "uniformity_index",
    "find_landings",
    "landings_from_run",
    "throwing_uniformity",
    "uniformity_from_run",
    "measurement_options",
    "landing_map",
    "auto_point_length",
    "landed_extent_centres",
    "landed_quantiles",
    "PIECES_PER_POINT",
    "DEFAULT_SPEED_THRESHOLD",
    "DEFAULT_SPREAD_QUANTILES",
    "DEFAULT_DENSITY",
]

DEFAULT_SPREAD_QUANTILES = (0.025, 0.975)
"""Mass quantiles that bound the spread (lateral) and the landed extent (along travel): the central
95 % of the mass, so that a few far bouncers do not widen the strips into empty edge cells."""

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
    xy = finite_array(landing_xy, "landing_xy", ndim=2, last=2)
    m = check_mass(mass, xy.shape[0], "mass")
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
        if n_points > 1 and (t_hi - t_lo) / (n_points + 1) < point_length * (1.0 - 1e-9):
            raise InputError(
                f"the landings span only {t_hi - t_lo:.3g} m along {travel_axis} (the central "
                f"{q_hi - q_lo:.0%} of the landed mass): too short for {int(n_points)} measuring points of "
                f"{point_length:g} m, which would overlap (a throwing machine spreads its pieces metres "
                "along its travel: is this a throwing run?); give centres explicitly or a shorter "
                "point_length"
            )
        centres = t_lo + (t_hi - t_lo) * np.arange(1, n_points + 1) / (n_points + 1)
    centres = np.sort(finite_array(centres, "centres", ndim=1))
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


def landed_quantiles(fraction: float = 0.95) -> tuple[float, float]:
    """The quantiles ``((1 - f) / 2, (1 + f) / 2)`` that bound the central ``fraction`` f of the
    landings, rounded to 1e-12 (so that 0.95 gives exactly 0.025 and 0.975)."""
    f = float(fraction)
    if not 0.0 < f <= 1.0:
        raise InputError(f"landed fraction = {fraction!r} is not allowed: a fraction in (0, 1]")
    return round(0.5 * (1.0 - f), 12), round(0.5 * (1.0 + f), 12)


def landed_extent_centres(along, points: int = 3, fraction: float = 0.95) -> np.ndarray:
    """Centres [m] of ``points`` measuring points at k / (points + 1) of the landed extent along the
    travel (the central ``fraction`` of ``along``, the landed coordinates along the travel, by count):
    1/4, 1/2, 3/4 for three points (the throwing machine's ``placement = "landedExtent"``)."""
    if int(points) != points or points < 1:
        raise InputError(f"points = {points!r} is not allowed: an integer >= 1 (the paper uses 3)")
    lo, hi = np.quantile(np.asarray(along, dtype=float), landed_quantiles(fraction))
    return lo + (hi - lo) * np.arange(1, int(points) + 1) / (int(points) + 1)


def auto_point_length(
    along: np.ndarray, pieces: int = PIECES_PER_POINT, *, points: int = 3, fraction: float = 0.95
) -> float:
    """Length [m] of a measuring point expected to hold ``pieces`` landings: the landings'
    density along the travel over their central ``fraction`` (95 %: the 2.5-97.5 % quantiles of
    ``along``, the landed coordinates along the travel [m]), at least the paper's 1 m and at most
    the ``points`` points' spacing (a quarter of that extent for three). With the ~2500 pieces of
    the paper's feed a 1 m point holds ~100; with the 200-500 of a smoke or quick run it would hold
    a handful and Y would measure counting noise."""
    along = np.asarray(along, dtype=float)
    lo, hi = np.quantile(along, landed_quantiles(fraction))
    per_m = along.size / max(hi - lo, 1e-9)
    return float(np.clip(pieces / per_m, 1.0, max((hi - lo) / (int(points) + 1), 1.0)))


def uniformity_from_run(
    run,
    *,
    travel_axis: str = "x",
    height: float | None = None,
    speed: float = DEFAULT_SPEED_THRESHOLD,
    ground_z: float = 0.0,
    density: float = DEFAULT_DENSITY,
    placement: str | None = None,
    landed_fraction: float = 0.95,
    pieces_per_point: int = PIECES_PER_POINT,
    **options,
) -> UniformityResult:
    """Throwing uniformity of a run folder: :func:`landings_from_run` then :func:`throwing_uniformity`.

    Pieces that never landed are excluded and counted (``n_airborne``); ``options`` go to
    :func:`throwing_uniformity` (``centres``, ``n_points``, ``point_length``, ``n_cells``,
    ``spread``, ``outlet``, ...); ``point_length="auto"``: :func:`auto_point_length` of the landings
    (``pieces_per_point``, over the central ``landed_fraction``). ``placement="landedExtent"``
    without ``centres``: the points at k / (n_points + 1) of the landed extent by count
    (:func:`landed_extent_centres`, the throwing machine's measurement); None: by landed mass
    (:func:`throwing_uniformity`'s default).

    A run whose record (``result.json``) names another test than a throwing one (a pile, a plate
    drawing, a drop) is refused, saying so: its pieces were never thrown.

    This is the one measurement of a run: the throwing procedure
    (:func:`warpdem.procedures.throwing.measure_throwing`) and ``warpdem measure uniformity`` both
    call it, with a measurement's settings turned into options by :func:`measurement_options`.
    """
    record = read_run_record(run)
    if record is not None and record.kind is not None and record.kind not in THROWING_TESTS:
        raise InputError(
            f"{run}: not a throwing run: it is a {record.kind} run ({record.where}); the throwing "
            "uniformity measures where a travelling machine's thrown pieces landed (warpdem's throwing "
            "test, or warpdem simulate of a throwing machine such as assets/throwing_machine.usda)"
        )
    landing = landings_from_run(run, height=height, speed=speed, ground_z=ground_z, density=density)
    if not landing.landed.any():
        raise InputError(
            f"{frames_path(run)}: none of the {landing.landed.size} pieces is on the ground at the last "
            f"frame (centre below {landing.height:g} m): the run has not finished throwing"
        )
    along = landing.position[landing.landed][:, 0 if travel_axis == "x" else 1]
    n_points = options.get("n_points", 3)
    if placement not in (None, "landedExtent"):
        raise InputError(f"placement = {placement!r} is not allowed: 'landedExtent' or None")
    if placement == "landedExtent" and options.get("centres") is None:
        options["centres"] = landed_extent_centres(along, n_points, landed_fraction)
    if options.get("point_length") == "auto":
        options["point_length"] = auto_point_length(
            along, pieces_per_point, points=n_points, fraction=landed_fraction
        )
    try:
        return throwing_uniformity(
            landing.position[landing.landed],
            landing.mass[landing.landed],
            travel_axis=travel_axis,
            n_airborne=landing.n_airborne,
            n_moving=landing.n_moving,
            mass_source=landing.mass_source,
            **options,
        )
    except InputError as exc:
        raise InputError(f"{frames_path(run)}: {exc}") from None


def measurement_options(measurement: dict) -> dict:
    """:func:`uniformity_from_run`'s options for a uniformity measurement's settings as
    ``UniformityMeasurement.to_dict()`` writes them (:mod:`warpdem.usd.uniformity_rig`; what a
    throwing run's result.json records under ``measurement``): ``points``, ``placement``,
    ``landed_fraction``, ``cells``, ``point_length_m`` ([m] or ``"auto"``), ``pieces_per_point``,
    ``outlet_m`` and ``travel_axis`` (``"x"`` where a record lacks it). The one translation from a
    measurement to the arithmetic, so that the procedure's run and the command's measurement of it
    again agree to the bit."""
    m = measurement
    return {
        "travel_axis": m.get("travel_axis", "x"),
        "n_points": m["points"],
        "placement": m["placement"],
        "landed_fraction": m["landed_fraction"],
        "n_cells": m["cells"],
        "point_length": m["point_length_m"],
        "pieces_per_point": m["pieces_per_point"],
        "outlet": float(m["outlet_m"]),
    }


# --------------------------------------------------------------------------------------------------
# Helpers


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


# The landing map lives in its own module; its name stays importable from here.
from warpdem.measure.landing_map import landing_map  # noqa: E402
