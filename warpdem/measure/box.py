"""The plate-drawing (plate-pulling) instrument: the slope left inside a box whose front plate was drawn.

A box of inner length ``L`` along the outflow (x, from the back wall at 0 to the front at ``L``)
and width ``W`` (|y| < W/2) held a bed of pieces; the front plate rose and part of the bed ran out.
The slope runs from the undisturbed top near the back wall down to the front, where it either meets
the floor inside the box or passes under the drawn plate at the *cut height* ``h_c`` (the surface
height over the last sphere diameter before the front). Below ``h_c`` the edge is the box front, not
a slope, so the fit window is ``lo`` to ``hi`` of the slope's height above the cut,
``h_c + f (H - h_c)``. Two estimates:

* silhouette: the side view normal to the side walls (where a photo through the window looks),
  rows below the cut cropped, then the paper's flank fit (:func:`~warpdem.measure.repose.measure_mask`)
  on the flank facing the front;
* height map: the spheres' upper envelope averaged across the width in ``strips`` strips (leaving
  one sphere diameter along each side wall), ``h = a + b x`` fitted robustly
  (:func:`~warpdem.measure.fits.robust_line`) in each strip over the x-window where its profile
  rises from ``lo`` to ``hi`` of the span; ``angle = atan(-b)``, mean and sample sd over the strips.

:func:`box_spheres` selects what is measured: the spheres of the pieces whose centre lies inside
the box, less any sphere past the front. Nothing here touches the engine.
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.checks import VerticalFace
from warpdem.measure.fits import robust_line
from warpdem.measure.heightmap import height_map
from warpdem.measure.images import render_silhouette
from warpdem.measure.repose import ReposeResult, measure_mask

__all__ = ["box_size", "box_faces", "box_spheres", "measure_box_slope"]


def box_size(rig) -> tuple[float, float]:
    """``(length, width)`` [m] of a box given as an object with ``length`` and ``width`` attributes
    (:class:`~warpdem.procedures.plate_draw.PlateRig`) or a mapping with those keys (``result.json``'s
    ``rig``); :class:`InputError` naming the field otherwise."""
    values = []
    for name in ("length", "width"):
        raw = rig.get(name) if isinstance(rig, dict) else getattr(rig, name, None)
        try:
            v = float(raw)
        except (TypeError, ValueError):
            v = float("nan")
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"box {name} = {raw!r} is not allowed: expected the box's inner {name} > 0 m")
        values.append(v)
    return values[0], values[1]


def box_faces(rig) -> list[VerticalFace]:
    """The box's inner vertical faces: the back wall (x = 0), the front plate's place (x = L, open
    once the plate is drawn, where a bed that did not flow still stands) and the side walls
    (y = +-W/2), for :func:`warpdem.measure.checks.angle_refusals`."""
    length, width = box_size(rig)
    return [
        VerticalFace("back wall (x = 0)", (1.0, 0.0), 0.0),
        VerticalFace(f"front (x = {length * 1e3:g} mm, the drawn plate's place)", (1.0, 0.0), length),
        VerticalFace(f"side wall (y = {width / 2 * 1e3:g} mm)", (0.0, 1.0), width / 2),
        VerticalFace(f"side wall (y = {-width / 2 * 1e3:g} mm)", (0.0, 1.0), -width / 2),
    ]


def box_spheres(sphere_pos: np.ndarray, sphere_body: np.ndarray, body_pos: np.ndarray, rig) -> np.ndarray:
    """Mask of the spheres the plate-drawing test measures: those of the pieces whose centre of mass
    lies inside the box (``0 < x < L``, ``|y| < W/2``), less any sphere whose centre is past the
    front (``x >= L``: the end of a piece that pokes under the drawn plate). With the box's
    ``height`` given (``rig.height`` or ``rig["height"]``), a piece above it (carried up by the drawn
    plate, lying on a wall's top) is not in the box either (``0 < z < height``)."""
    length, width = box_size(rig)
    body_pos = np.asarray(body_pos)
    in_box = (body_pos[:, 0] > 0) & (body_pos[:, 0] < length) & (np.abs(body_pos[:, 1]) < width / 2)
    height = rig.get("height") if isinstance(rig, dict) else getattr(rig, "height", None)
    if isinstance(height, (int, float)) and math.isfinite(height) and height > 0:
        in_box &= (body_pos[:, 2] > 0) & (body_pos[:, 2] < height)
    return in_box[np.asarray(sphere_body)] & (np.asarray(sphere_pos)[:, 0] < length)


def measure_box_slope(
    pos: np.ndarray,
    radii: np.ndarray,
    rig,
    *,
    pixel_size: float = 5e-4,
    lo: float = 0.2,
    hi: float = 0.8,
    strips: int = 3,
    cell: float = 1e-3,
) -> dict:
    """Angle of the slope of the spheres left in the box (``pos``, ``radii``: those spheres only).

    The slope runs from the undisturbed top near the back wall down to the front, where it either
    meets the floor inside the box or passes under the drawn plate at the *cut height* ``h_c`` (the
    surface height over the last sphere diameter before the front). The fit window is ``lo`` to
    ``hi`` of the slope's height above the cut, ``h_c + f (H - h_c)``; below ``h_c`` the edge is the
    box front, not a slope. Two estimates: the side silhouette (rows below ``h_c`` cropped, then the
    paper's flank fit) and the height map in ``strips`` strips across the width (module docstring).

    ``rig``: the box, an object with ``length`` and ``width`` [m] or a mapping (:func:`box_size`).
    Returns a dict: ``silhouette`` (a :class:`~warpdem.measure.repose.ReposeResult`, or None when
    the side view has no slope above the cut: then ``silhouette_error`` says why),
    ``heightmap_angle_deg``, ``heightmap_sd_deg``, ``heightmap`` (the strips) and ``window``.
    Raises InputError only when neither instrument finds a slope."""
    length, width = box_size(rig)
    if len(pos) == 0:
        raise InputError("no piece is left in the box: expected a slope inside it")
    d = 2 * float(radii.max())
    L = length

    # side silhouette: azimuth 90 looks along +y, image right = -x, so the front is the left flank
    sil = render_silhouette(pos, radii, azimuth_deg=90.0, pixel_size=pixel_size)
    img = sil.image
    col_x = -(sil.s0 + (np.arange(img.shape[1]) + 0.5) * pixel_size)
    filled = img.any(axis=0)
    col_h = np.where(filled, img.shape[0] - np.argmax(img > 0, axis=0), 0) * pixel_size
    front = filled & (col_x > L - d)
    h_cut_sil = float(np.median(col_h[front])) if front.any() else 0.0
    keep_rows = img.shape[0] - int(round(h_cut_sil / pixel_size))
    silhouette, silhouette_error = None, None
    try:
        view = measure_mask(img[:keep_rows], lo=lo, hi=hi, flanks="left", name="side view", azimuth_deg=90.0)
    except InputError as exc:  # no side slope above the cut: the height map may still have one
        silhouette_error = str(exc)
    else:
        silhouette = ReposeResult(
            angle_deg=view.angle_deg,
            sd_deg=0.0,
            sd_of="none",
            views=(view,),
            lo=lo,
            hi=hi,
            pixel_size=pixel_size,
            method="silhouette",
        )

    # height map: mean profile across the width, in strips clear of the side walls
    X, Y, h = height_map(pos, radii, cell=cell, center=(L / 2, 0.0))
    X = X + L / 2
    h = np.where(np.isfinite(h), h, 0.0)
    band = width / 2 - d
    inside = (X > 0) & (X < L) & (np.abs(Y) < band)
    edges = np.linspace(-band, band, strips + 1)
    fits = []
    for k in range(strips):
        m = inside & (Y >= edges[k]) & (Y < edges[k + 1])
        xs, hs = X[m], h[m]
        if xs.size == 0:
            continue
        bin_w = d / 2
        col = np.floor(xs / bin_w).astype(np.int64)
        cnt = np.bincount(col)
        valid = cnt > 0
        prof = np.bincount(col, weights=hs) / np.maximum(cnt, 1)
        x_bins = (np.arange(prof.size) + 0.5) * bin_w
        h_top = float(prof[valid].max())
        near_front = valid & (x_bins > L - d)
        h_cut = float(np.mean(prof[near_front])) if near_front.any() else 0.0
        span = h_top - h_cut
        if span <= d:
            continue
        # window on x (a cut on h would bias the slope), found from the front backwards: from
        # where the profile first rises above the lower fraction to where it first rises above
        # the upper one (the rough plateau near the back wall never enters)
        order = np.flatnonzero(valid)[::-1]
        above_lo = order[prof[order] > h_cut + lo * span]
        above_hi = order[prof[order] > h_cut + hi * span]
        if above_lo.size == 0 or above_hi.size == 0:
            continue
        x_a, x_b = x_bins[above_hi[0]], x_bins[above_lo[0]]
        w = (xs >= x_a) & (xs <= x_b)
        if w.sum() < 20 or x_b - x_a < d:
            continue
        x_mid = 0.5 * (x_a + x_b)
        slope = robust_line(xs[w] - x_mid, hs[w], float(np.mean(radii)) / 2)[1]
        fits.append(
            {
                "y_from_m": float(edges[k]),
                "y_to_m": float(edges[k + 1]),
                "x_from_m": float(x_a),
                "x_to_m": float(x_b),
                "top_m": h_top,
                "cut_m": h_cut,
                "slope": slope,
                "angle_deg": math.degrees(math.atan(-slope)),
                "n_points": int(w.sum()),
            }
        )
    if not fits:
        raise InputError(
            "height map of the box: no strip has a slope to fit (expected a slope in the box)"
            + (f"; {silhouette_error}" if silhouette_error else "")
        )
    angles = np.array([f["angle_deg"] for f in fits])
    return {
        "silhouette": silhouette,
        "silhouette_error": silhouette_error,
        "heightmap_angle_deg": float(angles.mean()),
        "heightmap_sd_deg": float(np.std(angles, ddof=1)) if len(fits) > 1 else 0.0,
        "heightmap": {"strips": fits, "cell": cell},
        "window": {
            "lo": lo,
            "hi": hi,
            "silhouette_cut_height_m": h_cut_sil,
            "silhouette_top_m": float(col_h.max()),
        },
    }
