"""Angle of repose, measured the way the cotton-stalk paper did it, on photos or on simulated piles.

The paper (section 2.2) photographs the pile from three views, binarises the photos, extracts the
edge contour, fits a line to it, and takes ``angle = atan(slope)``. Here:

1. **binarise**: a rendered silhouette is binary already; a photo is median-filtered and thresholded
   (Otsu by default, or a given threshold), with the pile's polarity (darker or lighter than the
   background) given or detected from the image border;
2. **outer contour**: the largest external contour (``cv2.findContours``) filled, which removes specks
   and holes;
3. **flanks**: the pile height ``H`` runs from the lowest to the highest row of the contour; the rows
   between ``lo * H`` and ``hi * H`` (default 0.2 and 0.8: no rounded top, no toe) give one edge point
   each on the left and on the right of the apex column;
4. **robust line fit** per flank: the edge's horizontal position as a linear function of height,
   ``x = a + b t``, with a soft-L1 loss (scipy ``least_squares``). Regressing ``x`` on ``t`` keeps the
   window (a cut on ``t``) from biasing the slope; ``angle = atan(1 / |b|)``. A flank that is vertical
   (a wall) or cut by the image border is dropped;
5. per view the mean of its flanks; over views the mean and the sample standard deviation.

The line fit is :func:`warpdem.measure.fits.edge_line`. When a result is no free slope (a wall, the
container, noise, views that disagree) :mod:`warpdem.measure.checks` says so. The independent 3-D
check (the height map, :mod:`warpdem.measure.heightmap`) and the picture
(:mod:`warpdem.measure.picture`) live in their own modules; their names are importable from here.

Nothing here touches the DEM engine: inputs are arrays and files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.fits import MIN_FLANK_POINTS, check_fractions, edge_line
from warpdem.measure.images import read_image, render_silhouette

__all__ = [
    "FlankFit",
    "ViewAngle",
    "ReposeResult",
    "SectorFit",
    "HeightMapResult",
    "binarise",
    "measure_mask",
    "measure_angle_from_image",
    "measure_angle_from_spheres",
    "measure_angle_heightmap",
    "measure_angle_surface",
    "height_map",
    "draw_result",
    "write_picture",
]

VERTICAL_DEG = 80.0
"""A flank steeper than this [deg] is a wall (a box side, a wedge's cut), not a slope: dropped."""

MIN_HEIGHT_PX = 20
"""Smallest pile height [px] the fit accepts; below it the picture has no pile worth the name."""


@dataclass(frozen=True)
class FlankFit:
    """A line fitted to one flank of one view; coordinates in pixels of that view's image."""

    side: str
    """``"left"`` or ``"right"``."""
    angle_deg: float
    """Slope angle against the horizontal [deg]."""
    dx_dt: float
    """Fitted horizontal edge position per unit height, ``b`` in ``x = a + b t`` [px/px]."""
    x_at_base: float
    """Fitted edge column at the pile's base, ``a`` [px] (column edges at integers)."""
    n_points: int
    """Edge points (image rows) in the fit."""
    rms_px: float
    """Root-mean-square horizontal residual of the fit [px]."""


@dataclass(frozen=True)
class ViewAngle:
    """The angle measured on one view (one photo or one rendered azimuth)."""

    angle_deg: float
    """Mean of the kept flanks' angles [deg]."""
    flanks: tuple[FlankFit, ...]
    """The kept flank fits."""
    dropped: dict[str, str]
    """Flanks left out, side -> reason (vertical wall, cut by the image border, too few points)."""
    height_px: float
    """Pile height in this view [px]."""
    base_row: int
    """Image row of the pile's base (its lowest pile row)."""
    apex_col: float
    """Column that splits the left flank from the right one [px]."""
    azimuth_deg: float | None = None
    """View azimuth [deg] for rendered views; None for photos."""
    source: str | None = None
    """The file the view came from, if any."""
    image: np.ndarray | None = field(default=None, repr=False, compare=False)
    """The binary pile mask that was measured (kept for the picture; not in :meth:`to_dict`)."""
    fill_fraction: float | None = field(default=None, compare=False)
    """Share of the pile region's filled outline that the binarised image covers (1 for a solid
    silhouette; :mod:`warpdem.measure.checks` refuses a view below ``MIN_FILL``)."""
    top_row: int | None = field(default=None, compare=False)
    """Image row of the pile's top (0: the region touches the top edge of the image)."""
    s0: float | None = field(default=None, compare=False)
    """For a rendered view: the horizontal coordinate ``s`` of column 0's left edge [m]
    (:class:`~warpdem.measure.images.Silhouette`); None for photos."""
    pixel_size: float | None = field(default=None, compare=False)
    """For a rendered view: its pixel size [m/px]; None for photos."""

    def to_dict(self) -> dict:
        """Plain, JSON-ready form (no image)."""
        return {
            "azimuth_deg": self.azimuth_deg,
            "source": self.source,
            "angle_deg": self.angle_deg,
            "flanks": [asdict(f) for f in self.flanks],
            "dropped": dict(self.dropped),
            "height_px": self.height_px,
            "n_points": sum(f.n_points for f in self.flanks),
        }


@dataclass(frozen=True)
class ReposeResult:
    """Angle of repose over several views, with what it was measured on and how."""

    angle_deg: float
    """Mean of the per-view angles [deg]."""
    sd_deg: float
    """Sample standard deviation [deg] of the per-view angles (of the flanks for a single view)."""
    sd_of: str
    """What ``sd_deg`` is the spread of: ``"views"``, ``"flanks"`` or ``"none"`` (one flank only)."""
    views: tuple[ViewAngle, ...]
    """Per-view results."""
    lo: float
    """Lower height fraction of the fitted part of each flank."""
    hi: float
    """Upper height fraction of the fitted part of each flank."""
    pixel_size: float | None
    """Pixel size [m/px] of rendered views; None for photos (the angle is scale-free)."""
    method: str
    """``"silhouette"`` (rendered from spheres) or ``"image"`` (photos)."""

    @property
    def n_points(self) -> int:
        """Edge points fitted over all views and flanks."""
        return sum(f.n_points for v in self.views for f in v.flanks)

    def to_dict(self) -> dict:
        """Plain, JSON-ready form."""
        out = {
            "angle_deg": self.angle_deg,
            "sd_deg": self.sd_deg,
            "sd_of": self.sd_of,
            "method": self.method,
            "n_views": len(self.views),
            "views": [v.to_dict() for v in self.views],
            "lo": self.lo,
            "hi": self.hi,
            "pixel_size": self.pixel_size,
            "n_points": self.n_points,
        }
        if self.pixel_size is not None:
            out["pile_height_m"] = float(np.mean([v.height_px for v in self.views]) * self.pixel_size)
        return out


# ---------------------------------------------------------------------------------------------- #
# Binarising and flank fitting
# ---------------------------------------------------------------------------------------------- #


def _to_gray(image: np.ndarray, name: str) -> np.ndarray:
    """Any 2-D/3-D numeric array as a grey uint8 image."""
    import cv2

    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = (
            cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_BGR2GRAY)
            if a.dtype == np.uint8
            else (a[..., :3].mean(axis=2))
        )
    if a.ndim != 2 or a.size == 0:
        raise InputError(f"{name}: image of shape {np.shape(image)}: expected a 2-D grey or 3-D colour array")
    if a.dtype == bool:
        return a.astype(np.uint8) * 255
    if a.dtype == np.uint8:
        return a
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: image holds NaN or inf: expected finite pixel values")
    lo, hi = float(a.min()), float(a.max())
    if hi == lo:
        return np.zeros(a.shape, dtype=np.uint8)
    return np.round((a - lo) * (255.0 / (hi - lo))).astype(np.uint8)


def binarise(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    polarity: str = "auto",
    median_ksize: int = 3,
    name: str = "image",
) -> np.ndarray:
    """Pile mask (uint8, 255 = pile) of a grey or colour picture.

    ``threshold`` is a grey level 0-255 (None: Otsu's). ``polarity`` is ``"dark"`` (pile darker than
    the background), ``"light"``, or ``"auto"``: the background is the class that holds most of the
    top row and the side columns (the pile stands on the bottom edge). ``median_ksize`` (odd, 0 = off)
    removes salt-and-pepper noise before the threshold.
    """
    import cv2

    if polarity not in ("auto", "dark", "light"):
        raise InputError(f"polarity = {polarity!r} is not allowed: expected 'auto', 'dark' or 'light'")
    gray = _to_gray(image, name)
    if median_ksize and median_ksize > 1:
        if median_ksize % 2 == 0:
            raise InputError(f"median_ksize = {median_ksize} is not allowed: expected an odd size or 0")
        gray = cv2.medianBlur(gray, int(median_ksize))
    if threshold is None:
        thr, _ = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    else:
        if not 0 <= threshold <= 255:
            raise InputError(f"threshold = {threshold!r} is not allowed: expected a grey level in 0..255")
        thr = float(threshold)
    light = gray > thr
    if polarity == "auto":
        border = np.concatenate([light[0, :], light[:-1, 0], light[:-1, -1]])
        dark_pile = border.mean() > 0.5
    else:
        dark_pile = polarity == "dark"
    mask = ~light if dark_pile else light
    return np.where(mask, 255, 0).astype(np.uint8)


def _largest_blob(mask: np.ndarray, name: str) -> np.ndarray:
    """The largest outer contour of a mask, filled (holes and specks gone)."""
    import cv2

    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise InputError(
            f"{name}: no pile found (the binarised image is empty): expected a pile on a plain background"
        )
    best = max(contours, key=cv2.contourArea)
    blob = np.zeros_like(mask)
    cv2.drawContours(blob, [best], -1, 255, thickness=cv2.FILLED)
    if blob.all():
        raise InputError(
            f"{name}: no pile found (the whole image is one region): expected a pile on a plain background"
        )
    return blob


def measure_mask(
    mask: np.ndarray,
    *,
    lo: float = 0.2,
    hi: float = 0.8,
    flanks: str = "auto",
    name: str = "image",
    azimuth_deg: float | None = None,
    source: str | None = None,
) -> ViewAngle:
    """Fit both flanks of the pile in a binary mask (non-zero = pile) and return the view's angle.

    ``flanks``: ``"auto"`` (both, less any that is a vertical wall or cut by the image border),
    ``"both"``, ``"left"`` or ``"right"``.
    """
    check_fractions(lo, hi)
    if flanks not in ("auto", "both", "left", "right"):
        raise InputError(f"flanks = {flanks!r} is not allowed: expected 'auto', 'both', 'left' or 'right'")
    m = np.where(np.asarray(mask) > 0, 255, 0).astype(np.uint8)
    if m.ndim != 2:
        raise InputError(f"{name}: mask of shape {m.shape}: expected a 2-D array")
    blob = _largest_blob(m, name) > 0
    fill_fraction = float(np.count_nonzero(blob & (m > 0)) / np.count_nonzero(blob))
    rows_any = np.flatnonzero(blob.any(axis=1))
    top_row, base_row = int(rows_any[0]), int(rows_any[-1])
    height = float(base_row + 1 - top_row)
    if height < MIN_HEIGHT_PX:
        raise InputError(
            f"{name}: the largest region is only {height:.0f} px tall: expected a pile at least "
            f"{MIN_HEIGHT_PX} px high"
        )
    cols = blob.shape[1]

    # The apex column: the middle of the pile's top (a plateau's centre, not its first pixel).
    top_band = blob[top_row : top_row + max(1, int(round(0.02 * height)))]
    apex_col = float(np.median(np.nonzero(top_band)[1])) + 0.5

    # Height t of each row centre above the base's bottom edge; the window is a cut on t.
    rows = np.arange(top_row, base_row + 1)
    t = (base_row + 1) - (rows + 0.5)
    win = (t >= lo * height) & (t <= hi * height)
    rows, t = rows[win], t[win]
    band = blob[rows]
    has = band.any(axis=1)
    left_x = np.argmax(band, axis=1).astype(np.float64)  # left edge of the first pile pixel
    right_x = cols - np.argmax(band[:, ::-1], axis=1).astype(np.float64)  # right edge of the last one

    wanted = ("left", "right") if flanks in ("auto", "both") else (flanks,)
    fits: list[FlankFit] = []
    dropped: dict[str, str] = {}
    for side in wanted:
        x = left_x if side == "left" else right_x
        ok = has & ((x < apex_col) if side == "left" else (x > apex_col))
        if ok.sum() < MIN_FLANK_POINTS:
            dropped[side] = f"only {int(ok.sum())} edge points between {lo:g} H and {hi:g} H"
            continue
        at_border = (x[ok] <= 0) if side == "left" else (x[ok] >= cols)
        if flanks == "auto" and at_border.mean() > 0.5:
            dropped[side] = "cut by the image border"
            continue
        a, b, rms = edge_line(t[ok], x[ok])
        angle = math.degrees(math.atan2(1.0, abs(b)))
        if flanks == "auto" and angle > VERTICAL_DEG:
            dropped[side] = f"vertical ({angle:.1f} deg > {VERTICAL_DEG:g} deg): a wall, not a slope"
            continue
        fits.append(
            FlankFit(side=side, angle_deg=angle, dx_dt=b, x_at_base=a, n_points=int(ok.sum()), rms_px=rms)
        )
    if not fits:
        reasons = "; ".join(f"{k}: {v}" for k, v in dropped.items())
        raise InputError(f"{name}: no sloping flank found ({reasons}): expected a pile with a free slope")
    return ViewAngle(
        angle_deg=float(np.mean([f.angle_deg for f in fits])),
        flanks=tuple(fits),
        dropped=dropped,
        height_px=height,
        base_row=base_row,
        apex_col=apex_col,
        azimuth_deg=azimuth_deg,
        source=source,
        image=np.where(blob, 255, 0).astype(np.uint8),
        fill_fraction=fill_fraction,
        top_row=top_row,
    )


def _combine(views: list[ViewAngle], *, lo: float, hi: float, pixel_size: float | None, method: str):
    """Mean and sample spread over views (over flanks when there is one view)."""
    angles = np.array([v.angle_deg for v in views])
    if len(views) > 1:
        sd, sd_of = float(np.std(angles, ddof=1)), "views"
    elif len(views[0].flanks) > 1:
        sd, sd_of = float(np.std([f.angle_deg for f in views[0].flanks], ddof=1)), "flanks"
    else:
        sd, sd_of = 0.0, "none"
    return ReposeResult(
        angle_deg=float(angles.mean()),
        sd_deg=sd,
        sd_of=sd_of,
        views=tuple(views),
        lo=lo,
        hi=hi,
        pixel_size=pixel_size,
        method=method,
    )


def measure_angle_from_image(
    image: str | Path | np.ndarray | Sequence[str | Path | np.ndarray],
    *,
    threshold: float | None = None,
    polarity: str = "auto",
    median_ksize: int = 3,
    lo: float = 0.2,
    hi: float = 0.8,
    flanks: str = "auto",
) -> ReposeResult:
    """Angle of repose from one or more photos (a path or an array each; several = several views).

    Scale-free: only the pixels' aspect (square) matters. ``threshold`` None uses Otsu's; see
    :func:`binarise` for ``polarity`` and ``median_ksize`` and :func:`measure_mask` for ``lo``, ``hi``
    and ``flanks``.
    """
    items = [image] if isinstance(image, (str, Path, np.ndarray)) else list(image)
    if not items:
        raise InputError("no image given: expected at least one photo of the pile")
    views = []
    for k, item in enumerate(items):
        if isinstance(item, (str, Path)):
            name = source = str(item)
            gray = read_image(item)
        else:
            name, source, gray = f"image {k}", None, np.asarray(item)
        mask = binarise(gray, threshold=threshold, polarity=polarity, median_ksize=median_ksize, name=name)
        views.append(measure_mask(mask, lo=lo, hi=hi, flanks=flanks, name=name, source=source))
    return _combine(views, lo=lo, hi=hi, pixel_size=None, method="image")


def measure_angle_from_spheres(
    positions: np.ndarray,
    radii: np.ndarray,
    *,
    views: int = 3,
    azimuths_deg: Sequence[float] | None = None,
    pixel_size: float = 5e-4,
    lo: float = 0.2,
    hi: float = 0.8,
    flanks: str = "auto",
    base_z: float = 0.0,
    z_max: float | None = None,
    r_max: float | None = None,
    center: tuple[float, float] | None = None,
) -> ReposeResult:
    """Angle of repose of a pile of spheres from rendered side silhouettes.

    ``views`` azimuths equally spaced over 180 deg (0, 60, 120 for three), or ``azimuths_deg``;
    ``pixel_size`` [m/px]; ``z_max`` / ``r_max`` [m] drop spheres stuck in a lifted cylinder or far
    from the pile (see :func:`~warpdem.measure.images.select_spheres`).
    """
    if azimuths_deg is None:
        if int(views) < 1:
            raise InputError(f"views = {views!r} is not allowed: expected at least 1")
        azimuths_deg = [180.0 * k / int(views) for k in range(int(views))]
    out = []
    for az in azimuths_deg:
        sil = render_silhouette(
            positions,
            radii,
            azimuth_deg=float(az),
            pixel_size=pixel_size,
            base_z=base_z,
            z_max=z_max,
            r_max=r_max,
            center=center,
        )
        view = measure_mask(
            sil.image, lo=lo, hi=hi, flanks=flanks, name=f"view {az:g} deg", azimuth_deg=float(az)
        )
        view = replace(view, s0=sil.s0, pixel_size=sil.pixel_size)
        gap = (sil.image.shape[0] - 1 - view.base_row) * sil.pixel_size
        if gap > max(2 * sil.pixel_size, 0.5 * float(np.min(radii))):
            raise InputError(
                f"view {az:g} deg: the largest cluster of spheres floats {gap * 1e3:.1f} mm above the "
                f"platform z = {base_z} m: expected a pile resting on it (a frame before the pile formed?)"
            )
        out.append(view)
    return _combine(out, lo=lo, hi=hi, pixel_size=float(pixel_size), method="silhouette")


# The height map and the picture live in their own modules; their names stay importable from here.
from warpdem.measure.heightmap import (  # noqa: E402
    HeightMapResult,
    SectorFit,
    height_map,
    measure_angle_heightmap,
    measure_angle_surface,
)
from warpdem.measure.picture import draw_result, write_picture  # noqa: E402
