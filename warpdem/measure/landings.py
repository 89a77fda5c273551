"""Where the pieces of a run came to rest on the ground: the input of the throwing-uniformity measurement.

:func:`find_landings` takes the bodies' centre positions and velocities over the frames and finds,
for each body, the frame after which it stays on the ground at rest (a bounce or a later kick
resets it), its position there and its mass; :func:`landings_from_run` reads them from a run's
``frames.npz`` through :mod:`warpdem.io.frames`. Nothing here touches the engine.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from warpdem.errors import InputError
from warpdem.io.frames import load_frames

__all__ = [
    "Landing",
    "find_landings",
    "landings_from_run",
    "frames_path",
    "DEFAULT_SPEED_THRESHOLD",
    "DEFAULT_DENSITY",
]

DEFAULT_SPEED_THRESHOLD = 0.05
"""Speed below which a piece on the ground counts as at rest [m/s]: far below throw speeds (~10 m/s)
and the machine's 2.2 m/s, above the residual jitter of a settled DEM contact."""

DEFAULT_DENSITY = 1170.0
"""Stalk density used only when a run has no ``body_mass`` [kg/m^3] (the paper's centre value);
Y does not depend on it, the cell masses in kg do."""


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
    pos = finite_array(body_pos, "body_pos", ndim=3, last=3)
    vel = finite_array(body_vel, "body_vel", ndim=3, last=3)
    if vel.shape != pos.shape:
        raise InputError(f"body_vel has shape {vel.shape}: expected body_pos's shape {pos.shape}")
    if not (np.isfinite(height) and height > 0):
        raise InputError(f"height = {height!r} is not allowed: a height threshold > 0 m")
    if not (np.isfinite(speed) and speed > 0):
        raise InputError(f"speed = {speed!r} is not allowed: a speed threshold > 0 m/s")
    n_frames, n_bodies, _ = pos.shape
    if n_frames == 0 or n_bodies == 0:
        raise InputError(f"body_pos has shape {pos.shape}: expected at least one frame and one body")
    m = np.ones(n_bodies) if mass is None else check_mass(mass, n_bodies, "mass")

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
    """Read ``RUN/frames.npz`` (through :func:`warpdem.io.frames.load_frames`, the frames contract)
    and find where each body came to rest (:func:`find_landings`).

    ``height`` defaults to 2x the largest sphere radius: a clump lying on the ground (centre at about
    one radius) or on one layer of others is counted, one in the machine is not. Masses come from
    ``body_mass`` when the run has it, otherwise from the summed sphere volumes x ``density``.
    """
    path = frames_path(run)
    data = load_frames(path)
    body_pos = _read(data, path, "body_pos")
    body_vel = _read(data, path, "body_vel")
    radius = finite_array(_read(data, path, "sphere_radius"), f"{path}: sphere_radius", ndim=1)
    if radius.size == 0 or np.any(radius <= 0):
        raise InputError(f"{path}: sphere_radius must hold at least one radius, all > 0 m")
    n_bodies = np.shape(body_pos)[1] if np.ndim(body_pos) == 3 else 0
    if "body_mass" in data:
        mass = check_mass(data["body_mass"], n_bodies, f"{path}: body_mass")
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


def frames_path(run) -> Path:
    """``RUN/frames.npz`` of a run folder, or the ``.npz`` file itself."""
    p = Path(run)
    return p if p.suffix == ".npz" else p / "frames.npz"


def _read(data: dict, path, key):
    if key not in data:
        raise InputError(f"{path}: field {key!r} is missing; the file has {sorted(data)}")
    return data[key]


def finite_array(value, name, *, ndim, last=None) -> np.ndarray:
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


def check_mass(mass, n, name) -> np.ndarray:
    m = finite_array(mass, name, ndim=1)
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
