"""What the user describes: materials, material pairs, clump templates, bodies, walls and their
motion, gravity and solver settings. Plain Python objects in SI units (m, kg, s, Pa, rad), validated
on construction and again as a whole by :meth:`Scene.validate`; every error names the field, the
value and the allowed range (:class:`warpdem.errors.SceneError`).

The engine (:mod:`warpdem.engine`) finalises a scene into device arrays; nothing here imports Warp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from warpdem.clumps import ClumpTemplate
from warpdem.errors import SceneError

__all__ = [
    "Material",
    "Interaction",
    "Segments",
    "Motion",
    "Wall",
    "Plane",
    "CylinderShell",
    "Box",
    "MeshWall",
    "SolverSettings",
    "Scene",
    "ROLLING_MODELS",
]

ROLLING_MODELS = ("standard", "epsd", "cdt", "none")
"""Rolling-friction laws: EDEM "standard" (constant directional torque, the default), EDEM "type C"
(EPSD), LIGGGHTS "cdt" (relative omega, R*, for cross-checks with LIGGGHTS), none."""


def _finite(name: str, value, allowed: str = "a finite number") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, allowed) from None
    if not math.isfinite(v):
        raise SceneError(name, value, allowed)
    return v


def _positive(name: str, value, unit: str, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, f"must be a number > 0 {unit}") from None
    if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
        allowed = f"must be > 0 {unit}" + (" (inf means rigid)" if allow_inf else " and finite")
        raise SceneError(name, value, allowed)
    return v


def _vec3(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise SceneError(name, value, "must be 3 finite numbers")
    return a


def _unit(name: str, value) -> np.ndarray:
    a = _vec3(name, value)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise SceneError(name, value, "must be a non-zero vector")
    return a / n


def _quat(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise SceneError(name, value, "must be a non-zero quaternion (x, y, z, w)")
    return a / np.linalg.norm(a)


@dataclass(frozen=True)
class Material:
    """A solid material. Give either ``shear_modulus`` or ``youngs_modulus`` (E = 2 G (1 + nu));
    ``inf`` makes the material rigid (walls of the Chung–Ooi rigid-plane tests).

    Fields: name; density [kg/m^3]; poisson [-] in (-1, 0.5); shear_modulus G [Pa];
    youngs_modulus E [Pa] (derived from the other when not given).
    """

    name: str
    density: float
    poisson: float
    shear_modulus: float | None = None
    youngs_modulus: float | None = None

    def __post_init__(self):
        pre = f"Material[{self.name}]"
        if not isinstance(self.name, str) or not self.name:
            raise SceneError("Material.name", self.name, "must be a non-empty string")
        object.__setattr__(self, "density", _positive(f"{pre}.density", self.density, "kg/m^3"))
        nu = _finite(f"{pre}.poisson", self.poisson)
        if not -1.0 < nu < 0.5:
            raise SceneError(f"{pre}.poisson", self.poisson, "must lie in (-1, 0.5)")
        object.__setattr__(self, "poisson", nu)
        G, E = self.shear_modulus, self.youngs_modulus
        if (G is None) == (E is None):
            raise SceneError(
                f"{pre}.shear_modulus", G, "give exactly one of shear_modulus and youngs_modulus"
            )
        if G is not None:
            G = _positive(f"{pre}.shear_modulus", G, "Pa", allow_inf=True)
            E = 2.0 * G * (1.0 + nu)
        else:
            E = _positive(f"{pre}.youngs_modulus", E, "Pa", allow_inf=True)
            G = E / (2.0 * (1.0 + nu))
        object.__setattr__(self, "shear_modulus", G)
        object.__setattr__(self, "youngs_modulus", E)

    def renamed(self, name: str) -> Material:
        """The same material under another name (to give it its own interactions)."""
        return Material(name, self.density, self.poisson, youngs_modulus=self.youngs_modulus)

    @property
    def rigid(self) -> bool:
        return math.isinf(self.shear_modulus)


@dataclass(frozen=True)
class Interaction:
    """Parameters of a material pair (the paper's Table 2: particle–particle and particle–wall each
    have their own). friction mu_s [-] >= 0; rolling_friction mu_r [-] >= 0; restitution e in (0, 1];
    rolling_damping eta_r [-] in [0, 1] (viscous part of the EPSD law only)."""

    friction: float
    rolling_friction: float
    restitution: float
    rolling_damping: float = 0.3

    def validate(self, pair: str) -> None:
        pre = f"Interaction[{pair}]"
        if _finite(f"{pre}.friction", self.friction) < 0:
            raise SceneError(f"{pre}.friction", self.friction, "must be >= 0")
        if _finite(f"{pre}.rolling_friction", self.rolling_friction) < 0:
            raise SceneError(f"{pre}.rolling_friction", self.rolling_friction, "must be >= 0")
        e = _finite(f"{pre}.restitution", self.restitution)
        if not 0.0 < e <= 1.0:
            raise SceneError(f"{pre}.restitution", self.restitution, "must lie in (0, 1]")
        eta = _finite(f"{pre}.rolling_damping", self.rolling_damping)
        if not 0.0 <= eta <= 1.0:
            raise SceneError(f"{pre}.rolling_damping", self.rolling_damping, "must lie in [0, 1]")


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


@dataclass
class SolverSettings:
    """Time stepping and contact settings.

    dt [s]: None = ``rayleigh_fraction`` * T_R (EDEM's default 20 %); a dt above T_R is rejected
    unless ``allow_unsafe_dt``. end_time [s]. skin [m]: Verlet skin of the contact list (None = 0.2 x
    the smallest sphere diameter); the list is rebuilt when a sphere moved more than skin/2.
    rolling_model: "standard" | "epsd" | "cdt" | "none". clip_attractive: clip the damped normal force at 0
    (raises the effective restitution; off by default, as in EDEM). max_overlap_fraction: overlap /
    radius above which the run stops. contact_capacity: sphere-pair slots (None = 8 per sphere).
    diagnostics_interval: steps between host reads of kinetic energy and contact count.
    """

    dt: float | None = None
    rayleigh_fraction: float = 0.2
    allow_unsafe_dt: bool = False
    end_time: float = 1.0
    skin: float | None = None
    rolling_model: str = "standard"
    clip_attractive: bool = False
    max_overlap_fraction: float = 0.25
    contact_capacity: int | None = None
    diagnostics_interval: int = 200

    def validate(self) -> None:
        if self.dt is not None:
            self.dt = _positive("SolverSettings.dt", self.dt, "s")
        f = _finite("SolverSettings.rayleigh_fraction", self.rayleigh_fraction)
        if not 0.0 < f <= 1.0:
            raise SceneError("SolverSettings.rayleigh_fraction", f, "must lie in (0, 1]")
        self.end_time = _positive("SolverSettings.end_time", self.end_time, "s")
        if self.skin is not None:
            self.skin = _positive("SolverSettings.skin", self.skin, "m")
        if self.rolling_model not in ROLLING_MODELS:
            raise SceneError(
                "SolverSettings.rolling_model", self.rolling_model, f"must be one of {ROLLING_MODELS}"
            )
        m = _finite("SolverSettings.max_overlap_fraction", self.max_overlap_fraction)
        if not 0.0 < m <= 1.0:
            raise SceneError("SolverSettings.max_overlap_fraction", m, "must lie in (0, 1]")
        if self.contact_capacity is not None and int(self.contact_capacity) < 1:
            raise SceneError("SolverSettings.contact_capacity", self.contact_capacity, "must be >= 1")
        if int(self.diagnostics_interval) < 1:
            raise SceneError("SolverSettings.diagnostics_interval", self.diagnostics_interval, "must be >= 1")


class Scene:
    """A DEM scene: materials, interactions, clump templates, bodies, walls, gravity, settings.

    Bodies are stored as arrays: ``body_template`` (B,) template index, ``body_position`` (B, 3)
    [m] position of the clump's template origin, ``body_orientation`` (B, 4) (x, y, z, w) of the
    template frame, ``body_velocity`` (B, 3) [m/s] of the centre of mass, ``body_angular_velocity``
    (B, 3) [rad/s] in the world frame, ``body_material`` (B,) material index.
    """

    def __init__(self, gravity=(0.0, 0.0, -9.81), settings: SolverSettings | None = None, seed: int = 0):
        self.gravity = tuple(_vec3("Scene.gravity", gravity))
        self.settings = settings or SolverSettings()
        self.seed = int(seed)
        self.materials: list[Material] = []
        self.interactions: dict[tuple[str, str], Interaction] = {}
        self.templates: list[ClumpTemplate] = []
        self.walls: list[Wall] = []
        self.effects: list[tuple] = []
        """Enabled contact and body effects: (Effect, validated parameters)."""
        self.material_groups: dict[str, int] = {}
        """Material name -> group; materials of different groups never interact (batched worlds,
        :mod:`warpdem.engine.batch`). Empty: one group."""
        self._bodies: list[tuple] = []

    # -- materials -------------------------------------------------------------------------
    def add_material(self, material: Material) -> int:
        if any(m.name == material.name for m in self.materials):
            raise SceneError("Material.name", material.name, "must be unique in the scene")
        self.materials.append(material)
        return len(self.materials) - 1

    def material_index(self, name: str | int) -> int:
        if isinstance(name, (int, np.integer)):
            if not 0 <= int(name) < len(self.materials):
                raise SceneError("material", name, f"must index one of {len(self.materials)} materials")
            return int(name)
        for k, m in enumerate(self.materials):
            if m.name == name:
                return k
        raise SceneError("material", name, f"must be one of {[m.name for m in self.materials]}")

    def set_interaction(
        self,
        a: str,
        b: str,
        friction: float,
        rolling_friction: float,
        restitution: float,
        rolling_damping: float = 0.3,
    ) -> Interaction:
        """Pair parameters of materials ``a`` and ``b`` (symmetric)."""
        for n in (a, b):
            self.material_index(n)
        inter = Interaction(friction, rolling_friction, restitution, rolling_damping)
        inter.validate(f"{a}/{b}")
        self.interactions[tuple(sorted((a, b)))] = inter
        return inter

    def interaction(self, a: str, b: str) -> Interaction:
        key = tuple(sorted((a, b)))
        if key not in self.interactions:
            raise SceneError(
                f"Interaction[{a}/{b}]", None, "must be set with Scene.set_interaction before the run"
            )
        return self.interactions[key]

    # -- templates and bodies --------------------------------------------------------------
    def add_template(self, template: ClumpTemplate) -> int:
        self.templates.append(template)
        return len(self.templates) - 1

    def add_body(
        self,
        template: int | ClumpTemplate,
        position,
        material: str | int,
        orientation=(0.0, 0.0, 0.0, 1.0),
        velocity=(0.0, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
        release_time: float = 0.0,
    ) -> int:
        """Add one clump; returns its body index. A ``release_time`` > 0 [s] keeps the body parked
        (no motion, no contacts) until then: a factory feeding pieces at a rate. Placing it where
        the earlier pieces have gone (no overlap at its release) is the factory's job."""
        rt = _finite("body.release_time", release_time)
        if rt < 0:
            raise SceneError("body.release_time", release_time, "must be >= 0 s")
        if isinstance(template, ClumpTemplate):
            template = self.add_template(template)
        if not 0 <= int(template) < len(self.templates):
            raise SceneError("body.template", template, f"must index one of {len(self.templates)} templates")
        k = len(self._bodies)
        self._bodies.append(
            (
                int(template),
                _vec3(f"body[{k}].position", position),
                _quat(f"body[{k}].orientation", orientation),
                _vec3(f"body[{k}].velocity", velocity),
                _vec3(f"body[{k}].angular_velocity", angular_velocity),
                self.material_index(material),
                rt,
            )
        )
        return k

    def add_bodies(
        self, templates, positions, material, orientations=None, velocities=None, angular_velocities=None
    ) -> range:
        positions = np.asarray(positions, dtype=np.float64)
        n = len(positions)
        templates = np.broadcast_to(np.asarray(templates), (n,))
        start = len(self._bodies)
        for k in range(n):
            self.add_body(
                int(templates[k]),
                positions[k],
                material,
                orientation=orientations[k] if orientations is not None else (0, 0, 0, 1),
                velocity=velocities[k] if velocities is not None else (0, 0, 0),
                angular_velocity=angular_velocities[k] if angular_velocities is not None else (0, 0, 0),
            )
        return range(start, start + n)

    @property
    def body_count(self) -> int:
        return len(self._bodies)

    def _body_column(self, k: int, dtype) -> np.ndarray:
        if not self._bodies:
            return np.zeros((0,), dtype=dtype)
        return np.array([b[k] for b in self._bodies], dtype=dtype)

    body_template = property(lambda self: self._body_column(0, np.int64))
    body_position = property(lambda self: self._body_column(1, np.float64).reshape(-1, 3))
    body_orientation = property(lambda self: self._body_column(2, np.float64).reshape(-1, 4))
    body_velocity = property(lambda self: self._body_column(3, np.float64).reshape(-1, 3))
    body_angular_velocity = property(lambda self: self._body_column(4, np.float64).reshape(-1, 3))
    body_material = property(lambda self: self._body_column(5, np.int64))
    body_release_time = property(lambda self: self._body_column(6, np.float64))

    # -- walls -----------------------------------------------------------------------------
    def add_wall(self, wall: Wall) -> int:
        k = len(self.walls)
        wall.validate(f"wall[{k}:{wall.name or wall.kind}]")
        self.material_index(wall.material)
        self.walls.append(wall)
        return k

    # -- effects -----------------------------------------------------------------------------
    def add_effect(self, effect, conditions: dict | None = None, **params):
        """Enable an effect (a name from :mod:`warpdem.effects` or an Effect) with its parameters.
        Contact and body terms go into the engine's kernels; a property law is applied to this
        scene now, for the test ``conditions`` (e.g. ``{"moisture": 35.0}``)."""
        from warpdem import effects as registry

        eff = registry.get(effect)
        values = eff.resolve(params)
        if eff.kind == "property":
            eff.apply(self, values, dict(conditions or {}))
        else:
            if any(e.name == eff.name for e, _ in self.effects):
                raise SceneError("Scene.effects", eff.name, "is already enabled")
            self.effects.append((eff, values))
        return eff

    # -- whole-scene validation --------------------------------------------------------------
    def validate(self) -> None:
        """Check the whole scene before it is built: every material pair that can meet has an
        interaction, no two rigid materials meet, the settings are in range."""
        self.settings.validate()
        if not self._bodies:
            raise SceneError("Scene.bodies", 0, "a scene needs at least one body")
        used = sorted({self.materials[int(m)].name for m in self.body_material})
        group = self.material_groups
        for a in used:
            if self.materials[self.material_index(a)].rigid:
                raise SceneError(f"Material[{a}].shear_modulus", math.inf, "particles must not be rigid")
            for b in used:
                if group.get(a) == group.get(b):
                    self.interaction(a, b).validate(f"{a}/{b}")
            for w in self.walls:
                if group.get(a) == group.get(w.material):
                    self.interaction(a, w.material).validate(f"{a}/{w.material}")
