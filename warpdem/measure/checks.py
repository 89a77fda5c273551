"""When an angle-of-repose measurement must refuse to give a number: walls, noise, views that disagree.

The silhouette instrument (:mod:`warpdem.measure.repose`) fits a straight line to whatever edge it
is given. :func:`angle_refusals` lists the reasons a result is not the angle of a free pile slope,
and :func:`check_angle` raises :class:`MeasurementRefused` with all of them; ``warpdem measure
angle`` calls it on every result (exit status 2, the reasons in the message and, with ``--json``,
in the error object's ``reasons``). The thresholds and why:

* **a wall**, :data:`WALL_DEG` = 80 deg: a fitted flank steeper than that is a container's side
  (a box wall, a wedge's cut), not a slope. It is the instrument's own wall criterion
  (``repose.VERTICAL_DEG``: ``--flanks auto`` drops such a flank), here applied to a flank the user
  asked for by name too. Free piles stay well below it: over 36 views of 8 smoke cylinder piles
  (576 flanks) the steepest flank was 73.4 deg, the mean 35 deg.
* **the silhouette follows the container**: when the container's vertical faces are known (a
  plate-drawing run's box, from its ``result.json``), a flank whose fitted segment lies within two
  sphere diameters of a face, at both ends of the fit window, is that face seen edge-on, whatever
  its angle (the front of a bed that did not flow reads 73 deg).
* **no pile silhouette**, :data:`MIN_FILL` = 0.95: the pile region (the largest outer contour,
  filled) must be solid, at least 95 % of it covered by the binarised image. A pile's silhouette
  is: 0.994 or more over 36 views of 8 smoke piles, 1.000 on the test suite's noisy photos; white
  or Gaussian noise gives 0.58-0.87 (a percolating cluster whose outline encloses its gaps). A
  region that touches the image's top edge is refused too: the top of the pile is not in the
  picture (the height fractions would be wrong), as in noise, where it always touches.
* **views that disagree**, :data:`MAX_VIEW_SD_DEG` = 20 deg: the sample sd over views of one pile
  is the pile's own asymmetry: at most 11.0 deg over 3 views and 8.0 deg over 36 views on 8 smoke
  cylinder piles, 12.5 deg over 3 views on the 100-piece piles of ``studies/benchmarks/PERF.md``
  (4.7 deg on average at 500 pieces). An sd of 20 deg (two views 28 deg apart) is far beyond that:
  the views do not see one slope (a wall in one of them, a box seen end-on and side-on). Applied to
  the spread over views only: the two flanks of one view of a small pile differ by up to ~30 deg.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from warpdem.errors import InputError
from warpdem.measure.repose import VERTICAL_DEG, ReposeResult, ViewAngle

__all__ = [
    "WALL_DEG",
    "MIN_FILL",
    "MAX_VIEW_SD_DEG",
    "VerticalFace",
    "MeasurementRefused",
    "angle_refusals",
    "check_angle",
]

WALL_DEG = VERTICAL_DEG
"""A fitted flank steeper than this [deg] is a wall, not a slope (module docstring)."""

MIN_FILL = 0.95
"""Smallest share of the pile region's outline a silhouette must cover (module docstring)."""

MAX_VIEW_SD_DEG = 20.0
"""Largest sample sd of the per-view angles [deg] of one pile (module docstring)."""

_EDGE_ON = math.sin(math.radians(10.0))
"""A face is seen edge-on by a view when its normal lies within 10 deg of the image's horizontal."""


@dataclass(frozen=True)
class VerticalFace:
    """A vertical plane face of a container, ``nx x + ny y = offset`` (unit normal, z up)."""

    name: str
    normal: tuple[float, float]
    offset: float
    """[m]"""


class MeasurementRefused(InputError):
    """The measurement has no honest number to give; ``reasons`` lists why (one line each)."""

    def __init__(self, what: str, reasons: Sequence[str]):
        self.reasons = list(reasons)
        super().__init__(f"{what}: no angle of repose measured: " + "; ".join(self.reasons))

    def details(self) -> dict:
        return {"reasons": self.reasons}


def _view_label(view: ViewAngle, k: int) -> str:
    if view.azimuth_deg is not None:
        return f"view {view.azimuth_deg:g} deg"
    return view.source or f"image {k}"


def _follows(view: ViewAngle, fit, faces: Sequence[VerticalFace], tol: float, lo: float, hi: float):
    """The face whose edge-on line the flank's fitted segment stays within ``tol`` [m] of, or None."""
    if view.s0 is None or view.pixel_size is None or view.azimuth_deg is None:
        return None
    psi = math.radians(view.azimuth_deg)
    u = (-math.sin(psi), math.cos(psi))  # the image's horizontal axis (warpdem.measure.images)
    for face in faces:
        nu = face.normal[0] * u[0] + face.normal[1] * u[1]
        if math.sqrt(max(0.0, 1.0 - nu * nu)) > _EDGE_ON:
            continue
        s_face = face.offset / nu
        ends = [
            view.s0 + (fit.x_at_base + fit.dx_dt * f * view.height_px) * view.pixel_size for f in (lo, hi)
        ]
        if all(abs(s - s_face) <= tol for s in ends):
            return face
    return None


def angle_refusals(
    result: ReposeResult,
    *,
    faces: Sequence[VerticalFace] = (),
    sphere_diameter: float | None = None,
    max_view_sd_deg: float = MAX_VIEW_SD_DEG,
) -> list[str]:
    """The reasons ``result`` is not the angle of a free pile slope (empty: none); see the module
    docstring. ``faces``: the container's vertical faces, when known, with ``sphere_diameter`` [m]
    (the largest sphere's) for the distance to a face."""
    reasons = []
    tol = 2.0 * sphere_diameter if sphere_diameter else 0.0
    for k, view in enumerate(result.views):
        label = _view_label(view, k)
        if view.fill_fraction is not None and view.fill_fraction < MIN_FILL:
            reasons.append(
                f"{label}: no pile silhouette: the largest region covers only {view.fill_fraction:.0%} of "
                f"its outline (a pile's silhouette is solid, >= {MIN_FILL:.0%}; noise or clutter?)"
            )
        if view.top_row == 0:
            reasons.append(
                f"{label}: the pile region touches the top edge of the image: its top is not in the "
                "picture (expected background above the pile)"
            )
        for fit in view.flanks:
            if fit.angle_deg > WALL_DEG:
                reasons.append(
                    f"{label}: the {fit.side} flank is {fit.angle_deg:.1f} deg, steeper than {WALL_DEG:g} "
                    "deg: a wall, not a slope (no pile stands that steep)"
                )
                continue
            face = _follows(view, fit, faces, tol, result.lo, result.hi) if faces and tol else None
            if face is not None:
                reasons.append(
                    f"{label}: the {fit.side} flank ({fit.angle_deg:.1f} deg) follows the container's "
                    f"{face.name} (within {tol * 1e3:.0f} mm of it over the fit window): the silhouette of "
                    "the container, not of a slope"
                )
    if result.sd_of == "views" and result.sd_deg > max_view_sd_deg:
        angles = ", ".join(f"{v.angle_deg:.1f}" for v in result.views)
        reasons.append(
            f"the views disagree: {angles} deg, sample sd {result.sd_deg:.1f} deg > {max_view_sd_deg:g} deg "
            "(the views of one pile differ by its asymmetry, sd up to ~12 deg): they do not see one slope"
        )
    return reasons


def check_angle(result: ReposeResult, what: str, **options) -> ReposeResult:
    """``result`` when :func:`angle_refusals` finds nothing, else :class:`MeasurementRefused`
    naming ``what`` (the file or run) and every reason. ``options``: those of
    :func:`angle_refusals`."""
    reasons = angle_refusals(result, **options)
    if reasons:
        raise MeasurementRefused(what, reasons)
    return result
