"""What the user describes: materials, material pairs, clump templates, bodies, walls and their
motion, gravity and solver settings. Plain Python objects in SI units (m, kg, s, Pa, rad), validated
on construction and again as a whole by :meth:`Scene.validate`; every error names the field, the
value and the allowed range (:class:`warpdem.errors.SceneError`).

The walls and their motion are defined in :mod:`warpdem.walls` (re-exported here), the field checks
in :mod:`warpdem.values`. The engine (:mod:`warpdem.engine`) finalises a scene into device arrays;
nothing here imports Warp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.clumps import ClumpTemplate
from warpdem.errors import SceneError
from warpdem.values import finite as _finite
from warpdem.values import positive as _positive
from warpdem.values import quaternion as _quat
from warpdem.values import vec3 as _vec3
from warpdem.walls import Box, CylinderShell, MeshWall, Motion, Plane, Segments, Wall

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


@dataclass
class SolverSettings:
    """Time stepping and contact settings.

    dt [s]: None = ``rayleigh_fraction`` * T_R (EDEM's default 20 %); a dt above T_R is rejected
    unless ``allow_unsafe_dt``. end_time [s]. skin [m]: Verlet skin of the contact list (None = the
    larger of 0.2 x the smallest sphere diameter and 36 m/s x dt,
    :func:`warpdem.engine.builder.auto_skin`); the list is rebuilt when a sphere moved more than
    skin/2.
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
