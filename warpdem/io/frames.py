"""Frames: particle states every N steps, kept in memory and written atomically as ``frames.npz``.

Keys (SI units; F frames, S spheres, B bodies, W walls):

====================  ===========  =====================================================
``time``              (F,)         simulated time [s]
``sphere_pos``        (F, S, 3)    sphere centres [m] (float32)
``sphere_radius``     (S,)         [m]
``sphere_body``       (S,)         body (clump) index of each sphere
``body_pos``          (F, B, 3)    centres of mass [m]
``body_quat``         (F, B, 4)    principal-frame orientation (x, y, z, w)
``body_vel``          (F, B, 3)    [m/s]
``body_omega``        (F, B, 3)    angular velocity, world frame [rad/s]
``body_mass``         (B,)         [kg]
``body_template``     (B,)         clump template index
``wall_pos``          (F, W, 3)    wall origins [m]
``wall_quat``         (F, W, 4)    wall orientations (x, y, z, w)
``wall_force``        (F, W, 3)    force of the particles on each wall, last step [N]
``wall_names``        (W,)         str
====================  ===========  =====================================================

The file is written to a temporary name in the same folder and renamed, so a killed run never
leaves a half-written ``frames.npz``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from warpdem.errors import InputError
from warpdem.io.records import atomic_file

__all__ = ["FrameRecorder", "save_frames", "load_frames", "FRAME_KEYS"]

FRAME_KEYS = (
    "time",
    "sphere_pos",
    "body_pos",
    "body_quat",
    "body_vel",
    "body_omega",
    "wall_pos",
    "wall_quat",
    "wall_force",
)
STATIC_KEYS = ("sphere_radius", "sphere_body", "body_mass", "body_template", "wall_names")


class FrameRecorder:
    """Collects frames of a :class:`~warpdem.engine.Simulation` (one device read per frame)."""

    def __init__(self, sim):
        self.sim = sim
        self.frames: dict[str, list] = {k: [] for k in FRAME_KEYS}
        if hasattr(sim, "frame_state"):  # one world of a batch (warpdem.engine.batch.WorldSim)
            self.static = sim.frame_static()
            return
        m = sim.model
        self._spheres = m.sphere_user_order
        self.static = {
            "sphere_radius": m.sphere_radius.numpy()[self._spheres].copy(),
            "sphere_body": m.body_user[m.sphere_body.numpy()[self._spheres]].astype(np.int32),
            "body_mass": m.to_user(m.body_mass.numpy()),
            "body_template": np.asarray(m.body_template).copy(),
            "wall_names": np.array(m.wall_names, dtype=str),
        }

    def record(self) -> None:
        if hasattr(self.sim, "frame_state"):
            self.frames["time"].append(self.sim.time)
            for key, value in self.sim.frame_state().items():
                self.frames[key].append(value)
            return
        s, m, w = self.sim.state, self.sim.model, self.sim.model.wall_count
        self.frames["time"].append(self.sim.time)
        self.frames["sphere_pos"].append(s.sphere_pos.numpy()[self._spheres])
        for key, arr in (
            ("body_pos", s.body_pos),
            ("body_quat", s.body_quat),
            ("body_vel", s.body_vel),
            ("body_omega", s.body_omega),
        ):
            self.frames[key].append(m.to_user(arr.numpy()))
        self.frames["wall_pos"].append(s.wall_pos.numpy()[:w].copy())
        self.frames["wall_quat"].append(s.wall_quat.numpy()[:w].copy())
        self.frames["wall_force"].append(s.wall_force.numpy()[:w].copy())

    def __len__(self) -> int:
        return len(self.frames["time"])

    def arrays(self) -> dict[str, np.ndarray]:
        out = dict(self.static)
        for k, v in self.frames.items():
            out[k] = np.asarray(v)
        return out

    def save(self, path: str | os.PathLike) -> Path:
        return save_frames(path, self.arrays())


def save_frames(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` as an npz file atomically (temporary file + rename)."""
    with atomic_file(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return Path(path)


def load_frames(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a frames file (or ``RUN/frames.npz``); raises InputError naming what is missing."""
    path = Path(path)
    if path.is_dir():
        path = path / "frames.npz"
    if not path.exists():
        raise InputError(f"{path}: no such frames file (a run folder holds frames.npz)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/pickle/format errors
        raise InputError(f"{path}: not a readable frames file ({exc})") from None
    missing = [k for k in ("time", "sphere_pos", "sphere_radius") if k not in data]
    if missing:
        raise InputError(f"{path}: missing arrays {missing}; expected the keys of warpdem.io.frames")
    return data
