"""Inputs of the angle-of-repose instrument: a run's frames, photos, and side silhouettes of spheres.

A silhouette is what a camera far away sees of the pile: every sphere projected orthographically on
the vertical plane of a view azimuth as a disc at its true size, rasterised at a stated pixel size.
A pixel is "pile" when its centre lies inside a disc, so the picture is exact up to the pixel grid
(no anti-aliasing, no line-drawing rounding) and the same for any number of spheres.

Conventions: z is up, the platform is ``z = base_z`` (0 by default). A view at azimuth ``psi`` looks
along ``(cos psi, sin psi, 0)``; the image's horizontal axis is ``u = (-sin psi, cos psi, 0)``, so
``s = -x sin psi + y cos psi`` grows to the right. Row 0 is the top of the image; the bottom edge of
the last row is the platform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpdem.errors import InputError

__all__ = ["Silhouette", "Frame", "render_silhouette", "select_spheres", "read_image", "load_frame"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
"""File name endings read as photos."""

_MAX_PIXELS = 40_000_000
"""Largest silhouette rendered [px]; beyond it a stray sphere far away is the likely cause."""

_CHUNK = 2_000_000
"""Sphere-column (or sphere-cell) pairs handled per vectorised batch, to bound memory."""


@dataclass(frozen=True)
class Silhouette:
    """A binary side view of spheres."""

    image: np.ndarray
    """Pile mask, uint8, 255 = pile and 0 = background, shape [rows, cols]; row 0 at the top."""
    pixel_size: float
    """Edge of a square pixel [m/px]."""
    s0: float
    """Horizontal coordinate ``s`` of the left edge of column 0 [m]."""
    base_z: float
    """Height of the bottom edge of the last row (the platform) [m]."""
    azimuth_deg: float
    """View azimuth [deg]: the camera looks along (cos, sin, 0) of it."""
    n_spheres: int
    """Spheres drawn (after the height / radius selection)."""


@dataclass(frozen=True)
class Frame:
    """The spheres of one frame of a run."""

    sphere_pos: np.ndarray
    """Sphere centres [m], shape [sphere_count, 3], float64."""
    sphere_radius: np.ndarray
    """Sphere radii [m], shape [sphere_count]."""
    time: float
    """Simulated time of the frame [s]."""
    index: int
    """Frame index in the file (non-negative)."""
    frame_count: int
    """Frames in the file."""
    path: Path
    """The frames file."""
    body_speed: np.ndarray | None = None
    """Speed of each body in the frame [m/s], shape [body_count]; None when the file has no body_vel."""
    body_pos: np.ndarray | None = None
    """Centre of mass of each body in the frame [m], shape [body_count, 3]; None when the file has
    no body_pos."""
    sphere_body: np.ndarray | None = None
    """Body index of each sphere, shape [sphere_count]; None when the file has no sphere_body."""


def ground_connected(
    positions: np.ndarray, radii: np.ndarray, *, base_z: float = 0.0, gap: float | None = None
) -> np.ndarray:
    """Mask of the spheres connected to the ground: the connected components of the contact graph
    (two spheres linked when their surfaces are closer than ``gap``, default a tenth of the smallest
    radius; the spheres of one clump overlap, so a piece is one piece) that hold a sphere within
    ``gap`` of the base plane ``z = base_z``. Pieces carried up by a lifted cylinder, left on its rim
    or flying are not connected to the ground and drop out; a pile, and pieces lying on the ground
    beside it, stay. (scipy cKDTree pairs and sparse connected components.)"""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rad = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(pos),))
    if len(pos) == 0:
        return np.zeros(0, dtype=bool)
    g = 0.1 * float(rad.min()) if gap is None else float(gap)
    pairs = cKDTree(pos).query_pairs(2.0 * float(rad.max()) + g, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        pairs = pairs[d < rad[pairs[:, 0]] + rad[pairs[:, 1]] + g]
    n = len(pos)
    graph = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else coo_matrix((n, n))
    )
    _, label = connected_components(graph, directed=False)
    grounded = np.unique(label[pos[:, 2] - rad <= base_z + g])
    return np.isin(label, grounded)


def select_spheres(
    positions: np.ndarray,
    radii: np.ndarray,
    *,
    z_max: float | None = None,
    r_max: float | None = None,
    center: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Drop spheres whose centre is above ``z_max`` [m] or farther than ``r_max`` [m] horizontally
    from ``center`` (default: the centroid of the spheres left after the height cut).

    Particles stuck in a lifted cylinder or rolled away across the platform are not part of the
    pile. Returns ``(positions, radii, center)``; raises :class:`InputError` when nothing is left.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
        raise InputError(f"sphere positions have shape {pos.shape}: expected (sphere_count, 3), not empty")
    rad = np.asarray(radii, dtype=np.float64)
    if rad.shape not in ((), (len(pos),)):
        raise InputError(f"sphere radii have shape {rad.shape}: expected ({len(pos)},) or one radius")
    rad = np.broadcast_to(rad, (len(pos),)).copy()
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(rad))):
        raise InputError("sphere positions or radii hold NaN or inf: expected finite values")
    if np.any(rad <= 0):
        raise InputError(f"sphere radius {float(rad.min())!r} is not allowed: expected > 0 m")
    keep = np.ones(len(pos), dtype=bool)
    if z_max is not None:
        keep &= pos[:, 2] <= z_max
    if center is None:
        c = pos[keep, :2].mean(axis=0) if keep.any() else np.zeros(2)
        center = (float(c[0]), float(c[1]))
    if r_max is not None:
        keep &= np.hypot(pos[:, 0] - center[0], pos[:, 1] - center[1]) <= r_max
    if not keep.any():
        raise InputError(
            f"no sphere left to measure ({len(pos)} given, z_max = {z_max!r} m, r_max = {r_max!r} m): "
            "expected at least one sphere in the pile"
        )
    return pos[keep], rad[keep], center


def render_silhouette(
    positions: np.ndarray,
    radii: np.ndarray,
    *,
    azimuth_deg: float = 0.0,
    pixel_size: float = 5e-4,
    base_z: float = 0.0,
    z_max: float | None = None,
    r_max: float | None = None,
    center: tuple[float, float] | None = None,
    margin_px: int = 8,
) -> Silhouette:
    """Orthographic side silhouette of spheres at ``pixel_size`` [m/px] seen from ``azimuth_deg``.

    Spheres are selected with :func:`select_spheres` (``z_max``, ``r_max``, ``center``); parts below
    the platform ``base_z`` are cut off. The image has ``margin_px`` of background on the top, left and
    right; its bottom edge is the platform.
    """
    if not pixel_size > 0:
        raise InputError(f"pixel_size = {pixel_size!r} is not allowed: expected > 0 m/px")
    pos, rad, _ = select_spheres(positions, radii, z_max=z_max, r_max=r_max, center=center)
    psi = math.radians(azimuth_deg)
    s = -pos[:, 0] * math.sin(psi) + pos[:, 1] * math.cos(psi)
    z = pos[:, 2]
    above = z + rad > base_z
    if not above.any():
        raise InputError(f"every sphere lies below the platform z = {base_z} m: expected a pile on it")
    s, z, rad = s[above], z[above], rad[above]

    px = float(pixel_size)
    s0 = float((s - rad).min()) - margin_px * px
    cols = int(math.ceil((float((s + rad).max()) - s0) / px)) + margin_px
    rows = int(math.ceil((float((z + rad).max()) - base_z) / px)) + margin_px
    if rows * cols > _MAX_PIXELS:
        raise InputError(
            f"silhouette of {rows} x {cols} px at {px} m/px is too large: spheres span "
            f"{cols * px:.3g} m across; pass r_max / z_max to drop strays or a coarser pixel_size"
        )
    z_top = base_z + rows * px

    # Each disc fills, in every column whose centre it covers, one run of rows: mark the run's start
    # with +1 and the row after its end with -1 in a difference image, then a cumulative sum along
    # the rows gives the cover count of every pixel.
    diff = np.zeros((rows + 1) * cols, dtype=np.int32)
    width = int(math.ceil(2 * float(rad.max()) / px)) + 2
    step = max(1, _CHUNK // width)
    offsets = np.arange(width)
    for k0 in range(0, len(s), step):
        sk, zk, rk = s[k0 : k0 + step, None], z[k0 : k0 + step, None], rad[k0 : k0 + step, None]
        j = np.floor((sk - rk - s0) / px - 0.5).astype(np.int64) + 1 + offsets
        dx = s0 + (j + 0.5) * px - sk
        q = rk * rk - dx * dx
        ok = (q > 0) & (j >= 0) & (j < cols)
        half = np.sqrt(np.where(ok, q, 0.0))
        i_start = np.ceil((z_top - (zk + half)) / px - 0.5).astype(np.int64)
        i_end = np.floor((z_top - (zk - half)) / px - 0.5).astype(np.int64)
        i_start = np.maximum(i_start, 0)
        i_end = np.minimum(i_end, rows - 1)
        ok &= i_start <= i_end
        np.add.at(diff, (i_start * cols + j)[ok], 1)
        np.add.at(diff, ((i_end + 1) * cols + j)[ok], -1)
    cover = np.cumsum(diff.reshape(rows + 1, cols)[:rows], axis=0)
    image = np.where(cover > 0, 255, 0).astype(np.uint8)
    return Silhouette(
        image=image,
        pixel_size=px,
        s0=s0,
        base_z=float(base_z),
        azimuth_deg=float(azimuth_deg),
        n_spheres=int(len(s)),
    )


def read_image(path: str | Path) -> np.ndarray:
    """Read a photo (png, jpg, tif, ...) as a grey uint8 array; :class:`InputError` if it cannot."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such image file (expected a png, jpg or tif photo of the pile)")
    data = np.fromfile(str(p), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if image is None or image.size == 0:
        raise InputError(f"{p}: cannot be read as an image (expected a png, jpg or tif photo of the pile)")
    return image


def load_frame(run_dir: str | Path, frame: int = -1) -> Frame:
    """Read the spheres of frame ``frame`` (default the last) from ``RUN/frames.npz``.

    The file is read with :func:`warpdem.io.frames.load_frames` (the frames contract): ``time (F,)``,
    ``sphere_pos (F, S, 3)``, ``sphere_radius (S,)`` and, when present, ``body_vel`` (the speeds).
    A missing, truncated or inconsistent file, or a frame index out of range, raises
    :class:`InputError` naming the file.
    """
    from warpdem.io.frames import load_frames

    run = Path(run_dir)
    path = run / "frames.npz" if run.is_dir() else run
    if not path.is_file():
        raise InputError(f"{run}: no frames.npz in this folder (expected a run folder written by warpdem)")
    data = load_frames(path)
    pos_all = data["sphere_pos"]
    radius = np.asarray(data["sphere_radius"], dtype=np.float64)
    times = np.asarray(data["time"], dtype=np.float64)
    vel = data.get("body_vel")
    if pos_all.ndim != 3 or pos_all.shape[2] != 3 or pos_all.shape[1] != radius.shape[0]:
        raise InputError(
            f"{path}: sphere_pos has shape {pos_all.shape} and sphere_radius {radius.shape}: "
            "expected (frames, spheres, 3) and (spheres,)"
        )
    count = pos_all.shape[0]
    if count == 0 or pos_all.shape[1] == 0:
        raise InputError(f"{path}: holds {count} frames of {pos_all.shape[1]} spheres: expected at least one")
    if not -count <= frame < count:
        raise InputError(
            f"{path}: frame {frame} does not exist (the file has {count} frames, 0..{count - 1})"
        )
    index = frame % count
    pos = np.asarray(pos_all[index], dtype=np.float64)
    if not np.all(np.isfinite(pos)):
        raise InputError(f"{path}: frame {index} holds NaN or inf positions (the run blew up?)")
    t = float(times[index]) if times is not None and times.shape == (count,) else float("nan")
    speed = None
    if vel is not None and vel.ndim == 3 and vel.shape[0] == count and vel.shape[2] == 3:
        speed = np.linalg.norm(np.asarray(vel[index], dtype=np.float64), axis=1)
    body_pos, sphere_body = data.get("body_pos"), data.get("sphere_body")
    if body_pos is not None and body_pos.ndim == 3 and body_pos.shape[0] == count:
        body_pos = np.asarray(body_pos[index], dtype=np.float64)
    else:
        body_pos = None
    if sphere_body is not None and sphere_body.shape != radius.shape:
        sphere_body = None
    return Frame(
        sphere_pos=pos,
        sphere_radius=radius,
        time=t,
        index=index,
        frame_count=count,
        path=path,
        body_speed=speed,
        body_pos=body_pos,
        sphere_body=sphere_body,
    )
