"""The picture of an angle-of-repose measurement: each view's pile mask with its fit window, the
fitted flank lines and the angles, side by side, and the result in a band on top."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.repose import ReposeResult, ViewAngle

__all__ = ["draw_result", "write_picture"]


def _draw_view(view: ViewAngle, target_h: int, lo: float, hi: float) -> np.ndarray:
    """One view as a BGR image of height ``target_h``: pile, fit window, fitted lines, angles."""
    import cv2

    mask = view.image
    f = target_h / mask.shape[0]
    width = max(1, int(round(mask.shape[1] * f)))
    small = cv2.resize(mask, (width, target_h), interpolation=cv2.INTER_AREA)
    img = np.full((target_h, width, 3), 255, dtype=np.uint8)
    img[small > 127] = (150, 150, 150)
    thick = max(1, int(round(target_h / 250)))
    sh = 4  # fractional bits of cv2's drawing coordinates

    def pt(x: float, t: float) -> tuple[int, int]:
        return int(round(x * f * 16)), int(round((view.base_row + 1 - t) * f * 16))

    for frac in (lo, hi):
        y = pt(0, frac * view.height_px)[1]
        cv2.line(img, (0, y), (width * 16, y), (230, 180, 120), 1, cv2.LINE_AA, sh)
    for fit in view.flanks:
        t0, t1 = 0.0, view.height_px
        cv2.line(
            img,
            pt(fit.x_at_base + fit.dx_dt * t0, t0),
            pt(fit.x_at_base + fit.dx_dt * t1, t1),
            (60, 60, 230),
            max(1, thick // 2),
            cv2.LINE_AA,
            sh,
        )
        t0, t1 = lo * view.height_px, hi * view.height_px
        cv2.line(
            img,
            pt(fit.x_at_base + fit.dx_dt * t0, t0),
            pt(fit.x_at_base + fit.dx_dt * t1, t1),
            (0, 0, 200),
            thick + 1,
            cv2.LINE_AA,
            sh,
        )
    if view.azimuth_deg is not None:
        label = f"view {view.azimuth_deg:g} deg"
    else:
        label = Path(view.source).name if view.source else "image"
    parts = ", ".join(f"{fl.side[0].upper()} {fl.angle_deg:.1f}" for fl in view.flanks)
    scale = max(0.4, target_h / 700)
    for k, text in enumerate((label, f"{view.angle_deg:.2f} deg ({parts})")):
        cv2.putText(
            img,
            text,
            (8, int((k + 1) * 28 * scale)),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            (20, 20, 20),
            max(1, int(round(scale * 1.5))),
            cv2.LINE_AA,
        )
    return img


def draw_result(result: ReposeResult, *, height_px: int = 480) -> np.ndarray:
    """The measured silhouettes side by side (BGR uint8), with the fitted lines and the angles."""
    import cv2

    if any(v.image is None for v in result.views):
        raise InputError("the result holds no images to draw (views built without their masks)")
    target = int(min(height_px, max(v.image.shape[0] for v in result.views)))
    target = max(target, 120)
    tiles = [_draw_view(v, target, result.lo, result.hi) for v in result.views]
    per_row = min(3, len(tiles))
    tile_w = max(t.shape[1] for t in tiles)
    gap = 6
    grid_rows = -(-len(tiles) // per_row)
    grid = np.full((grid_rows * (target + gap) - gap, per_row * (tile_w + gap) - gap, 3), 60, dtype=np.uint8)
    for k, tile in enumerate(tiles):
        y, x = (k // per_row) * (target + gap), (k % per_row) * (tile_w + gap)
        grid[y : y + target, x : x + tile_w] = 255
        grid[y : y + target, x : x + tile.shape[1]] = tile
    band_h = max(30, target // 10)
    band = np.full((band_h, grid.shape[1], 3), 235, dtype=np.uint8)
    spread = f" +- {result.sd_deg:.2f} (sd over {result.sd_of})" if result.sd_of != "none" else ""
    text = (
        f"angle of repose {result.angle_deg:.2f}{spread} deg, {len(result.views)} view(s), "
        f"fit {result.lo:g}-{result.hi:g} H"
    )
    scale = band_h / 45
    cv2.putText(
        band,
        text,
        (8, int(band_h * 0.7)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (0, 0, 0),
        max(1, int(round(scale * 1.5))),
        cv2.LINE_AA,
    )
    return np.vstack([band, grid])


def write_picture(result: ReposeResult, path: str | Path, *, height_px: int = 480) -> Path:
    """Write :func:`draw_result` to ``path`` (png, jpg, ...); returns the path."""
    import cv2

    p = Path(path)
    if not p.parent.is_dir():
        raise InputError(
            f"{p}: folder {p.parent} does not exist (expected an existing folder for the picture)"
        )
    try:
        ok, buf = cv2.imencode(p.suffix or ".png", draw_result(result, height_px=height_px))
    except cv2.error:
        ok = False
    if not ok:
        raise InputError(f"{p}: cannot encode a picture with suffix {p.suffix!r} (expected .png or .jpg)")
    buf.tofile(str(p))
    return p
