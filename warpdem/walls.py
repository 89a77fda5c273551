"""Walls and their motion: the analytic walls (:class:`Plane`, :class:`CylinderShell`,
:class:`Box`), triangle meshes (:class:`MeshWall`), and the prescribed motion they follow
(:class:`Motion`, piecewise linear in time through :class:`Segments`). Plain Python objects in SI
units, validated on construction; part of a :class:`~warpdem.scene.Scene`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.errors import SceneError
from warpdem.values import finite as _finite
from warpdem.values import positive as _positive
from warpdem.values import quaternion as _quat
from warpdem.values import unit_vector as _unit
from warpdem.values import vec3 as _vec3

__all__ = ["Segments", "Motion", "Wall", "Plane", "CylinderShell", "Box", "MeshWall"]


@dataclass(frozen=True)
class Segments:
    """A piecewise-linear function of time built from segments: from ``times[k]`` on, the value is
    ``values[k] + rates[k] * (t - times[k])``; before ``times[0]`` it is ``values[0]``. The last
    segment goes on for ever at its rate. ``values`` has shape (K,) or (K, 3)."""

    times: np.ndarray
    values: np.ndarray
    rates: np.ndarray

    @classmethod
    def keyframes(cls, times, values) -> Segments:
        """Linear interpolation between keyframes, constant before the first and after the last."""
        t = np.asarray(times, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        if t.ndim != 1 or t.size < 1 or v.shape[0] != t.size:
            raise SceneError("Motion keyframes", (times, values), "need K >= 1 times and K values")
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)) or np.any(np.diff(t) <= 0):
            raise SceneError("Motion keyframes.times", times, "must be finite and strictly increasing")
        r = np.zeros_like(v)
        r[:-1] = (v[1:] - v[:-1]) / np.diff(t).reshape((-1,) + (1,) * (v.ndim - 1))
        return cls(t, v, r)

    @classmethod
    def constant_rate(cls, rate, start: float = 0.0, stop: float = math.inf, dim: int = 3) -> Segments:
        """Moves at ``rate`` from ``start`` to ``stop`` (inf: for ever), still before and after."""
        rate = np.asarray(rate, dtype=np.float64).reshape((dim,) if dim > 1 else ())
        zero = np.zeros_like(rate)
        if math.isinf(stop):
            return cls(np.array([start]), zero[None], rate[None])
        if stop <= start:
            raise SceneError("Motion.stop", stop, f"must be > start = {start}")
        return cls(np.array([start, stop]), np.stack([zero, rate * (stop - start)]), np.stack([rate, zero]))

    def __call__(self, t: float):
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        if k < 0:
            return self.values[0]
        return self.values[k] + self.rates[k] * (t - self.times[k])

    def rate(self, t: float):
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return np.zeros_like(self.rates[0]) if k < 0 else self.rates[k]

    @property
    def max_rate(self) -> float:
        r = self.rates.reshape(self.rates.shape[0], -1)
        return float(np.max(np.linalg.norm(r, axis=1)))


@dataclass(frozen=True)
class Motion:
    """Prescribed kinematics of a wall: ``translation(t)`` [m] added to the wall's position, and a
    rotation by ``angle(t)`` [rad] about ``axis`` (a world direction) through the wall's current
    origin (the pivot is explicit: the origin moves with the translation)."""

    translation: Segments | None = None
    angle: Segments | None = None
    axis: tuple = (0.0, 0.0, 1.0)

    @classmethod
    def still(cls) -> Motion:
        return cls()

    @classmethod
    def constant(
        cls,
        velocity=(0.0, 0.0, 0.0),
        angular_speed: float = 0.0,
        axis=(0, 0, 1),
        start: float = 0.0,
        stop: float = math.inf,
    ) -> Motion:
        """Constant velocity [m/s] and spin [rad/s] about ``axis`` between ``start`` and ``stop`` [s]."""
        v = _vec3("Motion.velocity", velocity)
        w = _finite("Motion.angular_speed", angular_speed)
        return cls(
            translation=Segments.constant_rate(v, start, stop) if np.any(v) else None,
            angle=Segments.constant_rate(w, start, stop, dim=1) if w else None,
            axis=tuple(_unit("Motion.axis", axis)),
        )

    @classmethod
    def keyframes(cls, times, positions=None, angles=None, axis=(0, 0, 1)) -> Motion:
        """Piecewise-linear keyframes of the translation [m] and/or of the angle [rad]."""
        return cls(
            translation=Segments.keyframes(times, positions) if positions is not None else None,
            angle=Segments.keyframes(times, angles) if angles is not None else None,
            axis=tuple(_unit("Motion.axis", axis)),
        )

    @property
    def max_speed_factor(self) -> tuple[float, float]:
        """(max linear speed [m/s], max angular speed [rad/s])."""
        v = self.translation.max_rate if self.translation is not None else 0.0
        w = self.angle.max_rate if self.angle is not None else 0.0
        return v, w


@dataclass
class Wall:
    """Base of the analytic kinematic walls. ``position`` [m] and ``orientation`` (x, y, z, w) place
    the wall's local frame at t = 0; ``motion`` moves it."""

    material: str
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    motion: Motion = field(default_factory=Motion.still)
    name: str = ""

    kind = "wall"

    def _check_frame(self, pre: str) -> None:
        self.position = tuple(_vec3(f"{pre}.position", self.position))
        self.orientation = tuple(_quat(f"{pre}.orientation", self.orientation))
        if not isinstance(self.motion, Motion):
            raise SceneError(f"{pre}.motion", self.motion, "must be a warpdem.scene.Motion")

    def params(self) -> tuple[float, float, float, float]:
        raise NotImplementedError

    def validate(self, pre: str) -> None:
        self._check_frame(pre)

    def size(self) -> float:
        """A length scale for sizing the contact grid [m]."""
        return 0.0

    def extreme_points(self) -> np.ndarray | None:
        """Points of the wall's local frame whose convex hull holds its solid [m], shape [P, 3]
        (None: unbounded, a Plane)."""
        return None

    def spin_radius(self) -> float:
        """Largest distance of the wall's solid from the line its motion turns it about [m] (along
        ``motion.axis`` through the wall's origin, orientation at t = 0): the lever arm of its
        fastest surface speed, max angular speed x spin_radius (a spinning auger flight: its outer
        radius, not its length). 0 for a wall that does not turn; :meth:`size` for an unbounded
        wall (a Plane)."""
        if self.motion.angle is None:
            return 0.0
        pts = self.extreme_points()
        if pts is None:
            return float(self.size())
        q = np.asarray(self.orientation, dtype=np.float64)
        u, w = q[:3], q[3]
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        t = 2.0 * np.cross(u, p)
        world = p + w * t + np.cross(u, t)  # the orientation applied
        a = np.asarray(self.motion.axis, dtype=np.float64)
        a = a / np.linalg.norm(a)
        radial = world - np.outer(world @ a, a)
        return float(np.max(np.linalg.norm(radial, axis=1), initial=0.0))


@dataclass
class Plane(Wall):
    """An infinite half-space: solid below the local z = 0 plane, its outward normal is local +z.
    Use ``orientation`` (or :meth:`facing`) to turn it."""

    kind = "plane"

    @classmethod
    def facing(cls, normal, point=(0, 0, 0), **kw) -> Plane:
        n = _unit("Plane.normal", normal)
        z = np.array([0.0, 0.0, 1.0])
        c = float(np.dot(z, n))
        if c < -1 + 1e-12:
            q = np.array([1.0, 0.0, 0.0, 0.0])
        else:
            a = np.cross(z, n)
            q = np.array([a[0], a[1], a[2], 1.0 + c])
            q /= np.linalg.norm(q)
        return cls(position=tuple(point), orientation=tuple(q), **kw)

    def params(self):
        return (0.0, 0.0, 0.0, 0.0)


@dataclass
class CylinderShell(Wall):
    """A steel tube: the solid annulus radius <= rho <= radius + thickness, 0 <= z <= height in the
    local frame (axis local +z, bottom rim at the local origin). Spheres touch its inner face, outer
    face and rims, one contact each (closest point on the annular cross-section).
    radius [m] > 0 (inner), thickness [m] > 0, height [m] > 0."""

    radius: float = 0.06
    height: float = 0.24
    thickness: float = 0.003

    kind = "cylinder"

    def validate(self, pre):
        self._check_frame(pre)
        self.radius = _positive(f"{pre}.radius", self.radius, "m")
        self.height = _positive(f"{pre}.height", self.height, "m")
        self.thickness = _positive(f"{pre}.thickness", self.thickness, "m")

    def params(self):
        return (self.radius, self.radius + self.thickness, self.height, 0.0)

    def size(self):
        return 2 * (self.radius + self.thickness) + self.height

    def extreme_points(self):
        # the outer rims, on polygons that circumscribe them (so the hull holds the circles)
        n = 256
        phi = 2 * math.pi * np.arange(n) / n
        r = (self.radius + self.thickness) / math.cos(math.pi / n)
        ring = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(n)], axis=1)
        return np.concatenate([ring, ring + np.array([0.0, 0.0, self.height])])


@dataclass
class Box(Wall):
    """A solid box of half extents (hx, hy, hz) [m] centred at the local origin (a plate, a gate,
    a block). Spheres outside it get one contact with its closest point (faces, edges, corners)."""

    half_extents: tuple = (0.1, 0.1, 0.005)

    kind = "box"

    def validate(self, pre):
        self._check_frame(pre)
        h = _vec3(f"{pre}.half_extents", self.half_extents)
        if np.any(h <= 0):
            raise SceneError(f"{pre}.half_extents", self.half_extents, "must all be > 0 m")
        self.half_extents = tuple(h)

    def params(self):
        return (*self.half_extents, 0.0)

    def size(self):
        return 2 * float(max(self.half_extents))

    def extreme_points(self):
        h = np.asarray(self.half_extents, dtype=np.float64)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h


@dataclass
class MeshWall(Wall):
    """A triangle-mesh wall (the auger flight, a hopper, an outlet): ``vertices`` (V, 3) [m] in the
    wall's local frame and ``triangles`` (T, 3) vertex indices. Checked with trimesh when added:
    degenerate triangles are refused (naming the index); ``closed=True`` also requires a watertight
    mesh with consistent winding. Spheres touch its faces, edges and vertices (one contact per
    flat surface, see :mod:`warpdem.engine.walls`)."""

    vertices: object = None
    triangles: object = None
    closed: bool = False

    kind = "mesh"

    def validate(self, pre):
        import trimesh

        self._check_frame(pre)
        v = np.asarray(self.vertices, dtype=np.float64)
        t = np.asarray(self.triangles)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise SceneError(
                f"{pre}.vertices",
                getattr(self.vertices, "shape", self.vertices),
                "must be (V >= 3, 3) finite numbers [m]",
            )
        if t.ndim != 2 or t.shape[1] != 3 or len(t) < 1 or not np.issubdtype(t.dtype, np.integer):
            raise SceneError(
                f"{pre}.triangles",
                getattr(self.triangles, "shape", self.triangles),
                "must be (T >= 1, 3) integer vertex indices",
            )
        if t.min() < 0 or t.max() >= len(v):
            raise SceneError(f"{pre}.triangles", int(t.max()), f"indices must lie in [0, {len(v) - 1}]")
        area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
        scale = float(np.ptp(v, axis=0).max()) or 1.0
        bad = np.nonzero(area <= 1e-12 * scale * scale)[0]
        if bad.size:
            raise SceneError(
                f"{pre}.triangles[{int(bad[0])}]",
                t[bad[0]].tolist(),
                f"is degenerate (zero area); {bad.size} such triangle(s)",
            )
        if self.closed:
            mesh = trimesh.Trimesh(v, t, process=False)
            if not mesh.is_watertight:
                raise SceneError(
                    f"{pre}.triangles", f"{len(t)} triangles", "must form a watertight mesh (closed=True)"
                )
            if not mesh.is_winding_consistent:
                raise SceneError(f"{pre}.triangles", f"{len(t)} triangles", "must have a consistent winding")
        self.vertices, self.triangles = v, t.astype(np.int32)

    def params(self):
        return (0.0, 0.0, 0.0, 0.0)

    def size(self):
        return float(np.ptp(np.asarray(self.vertices), axis=0).max())

    def extreme_points(self):
        return np.asarray(self.vertices, dtype=np.float64)
