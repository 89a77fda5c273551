"""Stage -> scene. :func:`load_stage` reads what a stage describes into plain dataclasses
(:class:`StageDescription`); :func:`load_scene` turns that into a :class:`~warpdem.scene.Scene`
plus the test :class:`Procedure`, or refuses what the engine cannot run.

What a stage holds, and where warpdem looks (schema: ``warpdem/usd/schema/generatedSchema.usda``):

* stage metadata: ``metersPerUnit = 1`` and ``upAxis = "Z"`` authored, ``kilogramsPerUnit = 1``;
  time codes map to seconds as (tc - startTimeCode) / timeCodesPerSecond;
* one ``PhysicsScene``: gravity (``physics:gravityDirection``/``Magnitude``; fallbacks: -upAxis and
  9.81 m/s^2), solver settings (``WarpDemSceneAPI``), the procedure (``WarpDemProcedureAPI``);
* materials: ``UsdShade.Material`` prims with ``PhysicsMaterialAPI`` (``physics:density``,
  ``physics:staticFriction``, ``physics:restitution``) and ``WarpDemMaterialAPI`` (moduli,
  Poisson's ratio, rolling friction); pairs: prims with ``WarpDemMaterialPairAPI``;
* clump templates: the prototypes of ``PointInstancer`` prims (an Xform with ``Sphere``
  children; ``WarpDemClumpAPI`` records a stalk recipe); bodies: the instancers' instances;
* walls: gprims with ``PhysicsCollisionAPI`` (``physics:collisionEnabled`` true) outside the
  prototypes: ``Plane`` (solid on the side opposite its axis), ``Cube`` (a solid box),
  ``Cylinder`` (a tube with ``warpdem:wall:thickness``, else a solid rod), ``Mesh`` (its faces
  fan-triangulated into a :class:`~warpdem.scene.MeshWall` in the prim's frame, scale applied;
  spheres touch both sides of each triangle, so an open sheet such as a trough is fine; a degenerate
  face is refused naming ``faceVertexIndices`` and the face). A gprim without the collision API is
  visual only.
  The material is the physics-purpose material binding; the motion comes from
  :mod:`warpdem.usd.motion`;
* factories: Cube or Cylinder prims with ``WarpDemFactoryAPI`` (:mod:`warpdem.usd.factory`).

Overrides (``name=value``) are applied in the stage's session layer before reading (the file
is not touched): ``/Abs/Prim.attr`` or ``PrimName.attr``, where ``attr`` may be the full name
(``warpdem:factory:count``) or its last part when that is unique on the prim (``count``).
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from warpdem.clumps import ClumpTemplate
from warpdem.errors import InputError, SceneError, did_you_mean
from warpdem.scene import (
    Box,
    CylinderShell,
    Material,
    MeshWall,
    Motion,
    Plane,
    Scene,
    SolverSettings,
    Wall,
)
from warpdem.usd.factory import factory_count, place_factory, read_factories
from warpdem.usd.motion import wall_motion
from warpdem.usd.stage import (
    AXES,
    AXIS_QUAT,
    SCHEMA_NAMES,
    StageReader,
    _specs,
    apply_overrides,
    has_api,
    open_stage,
    schema_attributes,
)

__all__ = [
    "load_stage",
    "load_scene",
    "StageDescription",
    "MeshWallDescription",
    "Procedure",
    "LoadedScene",
    "apply_overrides",
    "schema_attributes",
]

_SOLID_ROD_HOLE = 1e-6  # [m] a solid Cylinder is a tube with this hole (no sphere fits in it)
_PAIR_KEYS = ("friction", "rolling_friction", "restitution", "rolling_damping")
_PAIR_ATTRS = {
    "friction": "warpdem:pair:staticFriction",
    "rolling_friction": "warpdem:pair:rollingFriction",
    "restitution": "warpdem:pair:restitution",
    "rolling_damping": "warpdem:pair:rollingDamping",
}
_MAT_ATTRS = {
    "friction": "physics:staticFriction",
    "rolling_friction": "warpdem:rollingFriction",
    "restitution": "physics:restitution",
    "rolling_damping": "warpdem:rollingDamping",
}
_SETTINGS_ATTRS = {
    "dt": "warpdem:timeStep",
    "rayleigh_fraction": "warpdem:rayleighFraction",
    "end_time": "warpdem:endTime",
    "skin": "warpdem:neighborSkin",
    "rolling_model": "warpdem:rollingModel",
    "max_overlap_fraction": "warpdem:maxOverlapFraction",
    "contact_capacity": "warpdem:contactCapacity",
    "diagnostics_interval": "warpdem:diagnosticsInterval",
}
_COMBINE = {
    "average": lambda a, b: 0.5 * (a + b),
    "min": min,
    "max": max,
    "multiply": lambda a, b: a * b,
}


@dataclass
class MeshWallDescription:
    """A triangle-mesh wall as the stage describes it (the :class:`~warpdem.scene.MeshWall` built
    from it is in :attr:`StageDescription.walls` at index ``wall_index``)."""

    name: str
    path: str
    material: str
    points: np.ndarray
    """Vertices in the wall frame [m] (scale applied), shape [N, 3]."""
    triangles: np.ndarray
    """Vertex indices of the fan-triangulated faces, shape [M, 3]."""
    position: tuple
    orientation: tuple
    motion: Motion
    trigger: str
    approximation: str
    """``physics:approximation`` of PhysicsMeshCollisionAPI ("none" = exact triangles)."""
    face_of_triangle: np.ndarray = None
    """Index of the USD face each triangle comes from, shape [M]."""
    wall_index: int = -1
    """Index of the MeshWall in :attr:`StageDescription.walls`."""


@dataclass
class Procedure:
    """Fill, settle until at rest, then start the motions that wait for rest and run on."""

    rest_energy_ratio: float = 1e-5
    """Rest threshold: kinetic energy per clump / (mean clump mass x g x smallest diameter) [-]."""
    rest_checks: int = 5
    """Consecutive checks below the threshold that count as rest."""
    check_interval: float = 0.01
    """Simulated time between rest checks [s]."""
    settle_min_time: float = 0.1
    """Shortest settling phase [s]."""
    settle_max_time: float = 2.0
    """Longest settling phase [s]."""
    after_rest_time: float = 1.0
    """Simulated time after the trigger [s]."""
    triggered: list = field(default_factory=list)
    """(wall index, Motion with times counted from the trigger) of each waiting wall."""

    @property
    def active(self) -> bool:
        return bool(self.triggered)


@dataclass
class StageDescription:
    """Everything a stage says, in SI units and world coordinates, before it becomes a Scene."""

    file: str
    gravity: tuple
    settings: SolverSettings
    seed: int
    output_interval: float
    pair_combine_mode: str
    procedure: Procedure
    fidelity_min_shear_modulus: float = 0.0
    """Softest particle shear modulus a fidelity preset may use [Pa] (0: no limit)."""
    physics_scene_path: str = ""
    """Path of the PhysicsScene prim ("" when the stage has none)."""
    materials: list = field(default_factory=list)
    material_paths: list = field(default_factory=list)
    material_modulus_attr: dict = field(default_factory=dict)
    """Material name -> the modulus attribute its prim authors (``warpdem:shearModulus`` or
    ``warpdem:youngsModulus``)."""
    material_pair_defaults: dict = field(default_factory=dict)
    """Material name -> its own friction, rolling friction, restitution, rolling damping."""
    pairs: dict = field(default_factory=dict)
    """(a, b) sorted names -> {key: value} of what the pair prim authors, plus "path"."""
    templates: list = field(default_factory=list)
    template_paths: list = field(default_factory=list)
    walls: list = field(default_factory=list)
    wall_paths: list = field(default_factory=list)
    wall_triggers: list = field(default_factory=list)
    mesh_walls: list = field(default_factory=list)
    """:class:`MeshWallDescription` of the Mesh colliders (their MeshWall is also in ``walls``)."""
    bodies: dict = field(default_factory=dict)
    """Arrays template (B,), position (B, 3), orientation (B, 4), velocity, angular_velocity
    (B, 3) [rad/s], and the list material (B,) of names, from the PointInstancers."""
    factories: list = field(default_factory=list)
    visual_only: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    overrides: list = field(default_factory=list)

    def unsupported(self) -> list[str]:
        """What the engine cannot run, one line each (a timed release from a rotating region or
        from one that moves only after rest; :mod:`warpdem.usd.factory`)."""
        out = []
        for f in self.factories:
            timed = f.rate > 0
            if timed and f.rotating:
                out.append(
                    f"{f.path}.warpdem:factory:rate = {f.rate:g} kg/s: a timed release needs a region that "
                    f"does not rotate ({f.rotating} turns it); set the rate to 0 (--set {f.path}.rate=0) "
                    "or move the factory out of the rotating prim"
                )
            if (timed or f.start_time > 0) and f.translation is not None and f.motion_trigger != "time":
                out.append(
                    f"{f.path}.warpdem:factory:startTime/rate: a delayed or timed release needs a region "
                    "whose motion runs on simulated time (the prims above it wait for rest)"
                )
        return out


@dataclass
class LoadedScene:
    """A scene ready to run, with its procedure and where it came from."""

    scene: Scene
    procedure: Procedure
    description: StageDescription
    output_interval: float
    notes: list
    releases: list = field(default_factory=list)
    """:class:`~warpdem.usd.factory.ReleaseSchedule` of each factory, in stage order."""


# -- pieces ------------------------------------------------------------------------------------------
def _physics_scene(rd: StageReader, desc_notes: list):
    scenes = [p for p in rd.stage.Traverse() if p.IsA(UsdPhysics.Scene)]
    if len(scenes) > 1:
        raise rd.fail(
            scenes[1],
            None,
            "<PhysicsScene>",
            f"only one PhysicsScene is allowed (also {scenes[0].GetPath()})",
        )
    if not scenes:
        desc_notes.append("no PhysicsScene: gravity 9.81 m/s^2 along -z and default solver settings")
        return None
    return scenes[0]


def _settings(rd: StageReader, sp) -> tuple[SolverSettings, dict]:
    g = rd.get
    st = SolverSettings(
        dt=(g(sp, "warpdem:timeStep") or None),
        rayleigh_fraction=g(sp, "warpdem:rayleighFraction"),
        allow_unsafe_dt=bool(g(sp, "warpdem:allowUnsafeTimeStep")),
        end_time=g(sp, "warpdem:endTime"),
        skin=(g(sp, "warpdem:neighborSkin") or None),
        rolling_model=str(g(sp, "warpdem:rollingModel")),
        clip_attractive=bool(g(sp, "warpdem:clipAttractive")),
        max_overlap_fraction=g(sp, "warpdem:maxOverlapFraction"),
        contact_capacity=(int(g(sp, "warpdem:contactCapacity")) or None),
        diagnostics_interval=int(g(sp, "warpdem:diagnosticsInterval")),
    )
    rd.scene_call(sp, _SETTINGS_ATTRS, st.validate)
    model = str(g(sp, "warpdem:contactModel"))
    if model != "hertzMindlin":
        raise rd.fail(
            sp, "warpdem:contactModel", model, 'must be "hertzMindlin" (the only contact law so far)'
        )
    extra = {
        "seed": int(g(sp, "warpdem:seed")),
        "min_g": rd.number(sp, "warpdem:fidelity:minShearModulus", lo=0, unit="Pa"),
        "output_interval": rd.number(sp, "warpdem:outputInterval", lo=0, lo_open=True, unit="s"),
        "combine": str(g(sp, "warpdem:pairCombineMode")),
    }
    if extra["combine"] not in (*_COMBINE, "none"):
        raise rd.fail(
            sp, "warpdem:pairCombineMode", extra["combine"], f"must be one of {[*_COMBINE, 'none']}"
        )
    return st, extra


def _gravity(rd: StageReader, sp) -> tuple:
    if sp is None:
        return (0.0, 0.0, -9.81)
    d = rd.vector(sp, "physics:gravityDirection")
    mag = float(rd.get(sp, "physics:gravityMagnitude"))
    if not np.any(d):
        d = np.array([0.0, 0.0, -1.0])  # UsdPhysics: zero means -upAxis
    if math.isinf(mag) and mag < 0:
        mag = 9.81  # UsdPhysics: -inf means earth gravity
    if not math.isfinite(mag) or mag < 0:
        raise rd.fail(sp, "physics:gravityMagnitude", mag, "must be >= 0 m/s^2 (or -inf for earth gravity)")
    return tuple(float(x) for x in d / np.linalg.norm(d) * mag)


def _procedure(rd: StageReader, sp) -> Procedure:
    if sp is None:
        return Procedure()
    n = rd.number
    p = Procedure(
        rest_energy_ratio=n(sp, "warpdem:procedure:restEnergyRatio", lo=0, lo_open=True),
        rest_checks=int(n(sp, "warpdem:procedure:restChecks", lo=1)),
        check_interval=n(sp, "warpdem:procedure:checkInterval", lo=0, lo_open=True, unit="s"),
        settle_min_time=n(sp, "warpdem:procedure:settleMinTime", lo=0, unit="s"),
        settle_max_time=n(sp, "warpdem:procedure:settleMaxTime", lo=0, lo_open=True, unit="s"),
        after_rest_time=n(sp, "warpdem:procedure:afterRestTime", lo=0, lo_open=True, unit="s"),
    )
    if p.settle_max_time < p.settle_min_time:
        raise rd.fail(
            sp,
            "warpdem:procedure:settleMaxTime",
            p.settle_max_time,
            "must be >= warpdem:procedure:settleMinTime",
        )
    return p


def _materials(rd: StageReader, desc: StageDescription) -> dict[str, str]:
    """Fills desc.materials and desc.material_pair_defaults; returns prim path -> name."""
    by_path: dict[str, str] = {}
    for prim in rd.stage.Traverse():
        if not prim.HasAPI(UsdPhysics.MaterialAPI):
            continue
        name = prim.GetName()
        if name in by_path.values():
            name = str(prim.GetPath())
        rho = rd.number(prim, "physics:density", lo=0, lo_open=True, unit="kg/m^3 (0 is UsdPhysics' 'unset')")
        nu = rd.number(prim, "warpdem:poissonsRatio", lo=-1, hi=0.5, lo_open=True, hi_open=True)
        g_mod = rd.number(prim, "warpdem:shearModulus", lo=0, unit="Pa")
        e_mod = rd.number(prim, "warpdem:youngsModulus", lo=0, unit="Pa")
        if (g_mod > 0) == (e_mod > 0):
            raise rd.fail(
                prim,
                "warpdem:shearModulus",
                g_mod,
                "give exactly one of warpdem:shearModulus and warpdem:youngsModulus "
                f"(now {g_mod:g} and {e_mod:g} Pa)",
            )
        mat = rd.scene_call(
            prim,
            {
                "density": "physics:density",
                "poisson": "warpdem:poissonsRatio",
                "shear_modulus": "warpdem:shearModulus",
                "youngs_modulus": "warpdem:youngsModulus",
            },
            Material,
            name,
            rho,
            nu,
            shear_modulus=g_mod or None,
            youngs_modulus=e_mod or None,
        )
        desc.materials.append(mat)
        desc.material_paths.append(str(prim.GetPath()))
        desc.material_modulus_attr[name] = "warpdem:shearModulus" if g_mod > 0 else "warpdem:youngsModulus"
        desc.material_pair_defaults[name] = {
            "friction": rd.number(prim, "physics:staticFriction", lo=0),
            "rolling_friction": rd.number(prim, "warpdem:rollingFriction", lo=0),
            "restitution": rd.number(prim, "physics:restitution", lo=0, hi=1),
            "rolling_damping": rd.number(prim, "warpdem:rollingDamping", lo=0, hi=1),
        }
        by_path[str(prim.GetPath())] = name
    return by_path


def _pairs(rd: StageReader, desc: StageDescription, mats: dict[str, str]) -> None:
    for prim in rd.stage.Traverse():
        if not (has_api(prim, "WarpDemMaterialPairAPI") or prim.GetRelationship("warpdem:pair:materials")):
            continue
        tg = rd.targets(prim, "warpdem:pair:materials")
        if len(tg) not in (1, 2):
            raise rd.fail(
                prim,
                "warpdem:pair:materials",
                [str(t.GetPath()) for t in tg],
                "must target two materials (one for a self pair: USD keeps a target once)",
            )
        allowed = "Materials with PhysicsMaterialAPI"
        names = [mats[p] for p in rd.targets_in(prim, "warpdem:pair:materials", mats, allowed)]
        key = tuple(sorted(names * (3 - len(names))))
        if key in desc.pairs:
            raise rd.fail(
                prim, "warpdem:pair:materials", list(key), f"pair already set by {desc.pairs[key]['path']}"
            )
        vals = {"path": str(prim.GetPath())}
        for k, a in _PAIR_ATTRS.items():
            if rd.authored(prim, a):
                hi = 1 if k in ("restitution", "rolling_damping") else None
                vals[k] = rd.number(prim, a, lo=0, hi=hi, lo_open=(k == "restitution"))
        desc.pairs[key] = vals


def _local_transform(rd: StageReader, prim, root) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = rd.world(prim) * rd.world(root).GetInverse()
    return rd.decompose(prim, m)


def _template(rd: StageReader, proto) -> ClumpTemplate:
    name = proto.GetName()
    offsets, radii = [], []
    for d in Usd.PrimRange(proto):
        if d == proto:
            continue
        if d.IsA(UsdGeom.Sphere):
            p, _, s = _local_transform(rd, d, proto)
            if not np.allclose(s, s[0], rtol=1e-9):
                raise rd.fail(d, "xformOp:scale", s.tolist(), "a clump sphere must be scaled uniformly")
            r = rd.number(d, "radius", lo=0, lo_open=True, unit="m")
            offsets.append(p)
            radii.append(r * s[0])
        elif d.IsA(UsdGeom.Gprim) and d.HasAPI(UsdPhysics.CollisionAPI):
            raise rd.fail(d, None, f"<{d.GetTypeName()}>", "clump templates are made of Spheres only")
    recipe = str(rd.get(proto, "warpdem:clump:recipe"))
    if recipe == "stalk":
        length = rd.number(proto, "warpdem:clump:length", lo=0, lo_open=True, unit="m")
        diameter = rd.number(proto, "warpdem:clump:diameter", lo=0, lo_open=True, unit="m")
        spacing = rd.number(proto, "warpdem:clump:spacing", lo=0, unit="m") or None
        gen = rd.scene_call(
            proto,
            {
                "length": "warpdem:clump:length",
                "diameter": "warpdem:clump:diameter",
                "spacing": "warpdem:clump:spacing",
            },
            ClumpTemplate.stalk,
            length,
            diameter,
            spacing,
            name=name,
        )
        if not offsets:
            return gen
        o = np.asarray(offsets)
        order = np.lexsort(o.T[::-1])
        g_order = np.lexsort(gen.offsets.T[::-1])
        if len(o) != gen.n_spheres or not (
            np.allclose(o[order], gen.offsets[g_order], atol=1e-9)
            and np.allclose(np.asarray(radii)[order], gen.radii, atol=1e-9)
        ):
            raise rd.fail(
                proto,
                "warpdem:clump:spacing",
                spacing or 0.0,
                f"the {len(o)} Sphere children disagree with the stalk recipe (length {length:g}, "
                f"diameter {diameter:g}: {gen.n_spheres} spheres); regenerate the spheres "
                "(python -m warpdem.usd.assets stalks FILE --spacing S) or fix the recipe",
            )
    elif recipe != "spheres":
        raise rd.fail(proto, "warpdem:clump:recipe", recipe, 'must be "spheres" or "stalk"')
    if not offsets:
        raise rd.fail(
            proto,
            None,
            "<no spheres>",
            'a clump template needs Sphere children (or warpdem:clump:recipe = "stalk")',
        )
    return rd.scene_call(
        proto, {"offsets": "xformOp:translate", "radii": "radius"}, ClumpTemplate, name, offsets, radii
    )


def _instancers(rd: StageReader, desc: StageDescription, mats: dict[str, str]) -> list[str]:
    """Templates from every PointInstancer's prototypes, bodies from their instances; returns the
    prototype root paths."""
    roots: list[str] = []
    cols = {
        k: [] for k in ("template", "position", "orientation", "velocity", "angular_velocity", "material")
    }
    for prim in rd.stage.Traverse():
        if not prim.IsA(UsdGeom.PointInstancer) or any(
            Sdf.Path(r) in prim.GetPath().GetPrefixes() for r in roots
        ):
            continue
        protos = rd.targets(prim, "prototypes")
        index = []
        for proto in protos:
            path = str(proto.GetPath())
            if path not in desc.template_paths:
                desc.templates.append(_template(rd, proto))
                desc.template_paths.append(path)
                roots.append(path)
            index.append(desc.template_paths.index(path))
        pos = rd.get(prim, "positions", default=None)
        n = 0 if pos is None else len(pos)
        if n == 0:
            continue
        pos = np.asarray(pos, dtype=np.float64).reshape(n, 3)
        ids = rd.get(prim, "protoIndices", required=True)
        ids = np.asarray(ids, dtype=np.int64)
        if ids.shape != (n,) or np.any(ids < 0) or np.any(ids >= len(protos)):
            raise rd.fail(
                prim, "protoIndices", ids.tolist()[:8], f"must hold {n} indices in [0, {len(protos)})"
            )
        q = rd.get(prim, "orientationsf", default=None)
        if q is None or len(q) == 0:
            q = rd.get(prim, "orientations", default=None)
        quat = (
            np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
            if q is None or len(q) == 0
            else np.asarray(q, dtype=np.float64)
        )
        vel = rd.get(prim, "velocities", default=None)
        vel = np.zeros((n, 3)) if vel is None or len(vel) == 0 else np.asarray(vel, dtype=np.float64)
        om = rd.get(prim, "angularVelocities", default=None)
        om = np.zeros((n, 3)) if om is None or len(om) == 0 else np.radians(np.asarray(om, dtype=np.float64))
        for a, arr, w in (("orientations", quat, 4), ("velocities", vel, 3), ("angularVelocities", om, 3)):
            if arr.shape != (n, w):
                raise rd.fail(prim, a, f"<{len(arr)} values>", f"must hold one value per instance ({n})")
        keep = np.ones(n, bool)
        inactive = rd.get(prim, "inactiveIds", default=None)
        if inactive is not None and len(inactive):
            all_ids = rd.get(prim, "ids", default=None)
            all_ids = np.arange(n) if all_ids is None or len(all_ids) == 0 else np.asarray(all_ids)
            keep &= ~np.isin(all_ids, np.asarray(inactive))
        t, qw, s = rd.decompose(prim, rd.world(prim), "PointInstancer transform")
        if not np.allclose(s, 1.0, rtol=1e-9):
            raise rd.fail(
                prim, "xformOp:scale", s.tolist(), "a PointInstancer holding bodies must not be scaled"
            )
        from scipy.spatial.transform import Rotation

        rw = Rotation.from_quat(qw)
        mat = rd.material_of(prim, required=False)
        if mat is None:
            found = {
                str(m.GetPath()) for m in (rd.material_of(p, required=False) for p in protos) if m is not None
            }
            if len(found) != 1:
                raise rd.fail(
                    prim,
                    "material:binding:physics",
                    "<missing>" if not found else sorted(found),
                    "bind one physics material to the PointInstancer (or the same one to all its prototypes)",
                )
            mat_name = mats[found.pop()]
        else:
            mat_name = mats[str(mat.GetPath())]
        cols["template"].append(np.asarray(index)[ids][keep])
        cols["position"].append(rw.apply(pos)[keep] + t)
        cols["orientation"].append((rw * Rotation.from_quat(quat)).as_quat()[keep])
        cols["velocity"].append(rw.apply(vel)[keep])
        cols["angular_velocity"].append(rw.apply(om)[keep])
        cols["material"].extend([mat_name] * int(keep.sum()))
    for k, v in cols.items():
        if k == "material":
            desc.bodies[k] = list(v)
        else:
            width = {"template": 0, "orientation": 4}.get(k, 3)
            empty = np.zeros((0,) if width == 0 else (0, width))
            desc.bodies[k] = np.concatenate(v) if v else empty
    return roots


def _faces(rd: StageReader, prim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points [N, 3], fan triangles [M, 3] and the face index of each triangle [M] of a Mesh."""
    pts = np.asarray(rd.get(prim, "points", required=True), dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(rd.get(prim, "faceVertexCounts", required=True), dtype=np.int64)
    idx = np.asarray(rd.get(prim, "faceVertexIndices", required=True), dtype=np.int64)
    if np.any(counts < 3) or counts.sum() != len(idx):
        raise rd.fail(
            prim,
            "faceVertexCounts",
            counts.tolist()[:8],
            f"must be >= 3 each and sum to len(faceVertexIndices) = {len(idx)}",
        )
    if len(idx) and (idx.min() < 0 or idx.max() >= len(pts)):
        raise rd.fail(prim, "faceVertexIndices", int(idx.max()), f"must index the {len(pts)} points")
    tris, face = [], []
    start = 0
    for j, c in enumerate(counts):
        f = idx[start : start + c]
        tris.extend((f[0], f[k], f[k + 1]) for k in range(1, c - 1))
        face.extend([j] * (c - 2))
        start += c
    return pts, np.asarray(tris, dtype=np.int64).reshape(-1, 3), np.asarray(face, dtype=np.int64)


def _check_mesh(rd: StageReader, prim, wall: MeshWall, face: np.ndarray, name: str) -> None:
    """Validate a MeshWall; a SceneError becomes an InputError naming the prim's attribute (a
    degenerate triangle: ``faceVertexIndices`` and the USD face it comes from)."""
    try:
        wall.validate(f"wall[{name}]")
    except SceneError as exc:
        m = re.search(r"\.triangles\[(\d+)\]$", exc.field)
        if m:
            t = int(m.group(1))
            j = int(face[t]) if face is not None and t < len(face) else t
            raise rd.fail(
                prim,
                "faceVertexIndices",
                exc.value,
                f"face {j} (triangle {t} of the fan triangulation) {exc.allowed}; remove or merge the "
                "zero-area faces (points repeated or in a line)",
            ) from None
        field_name = exc.field.rsplit(".", 1)[-1]
        attr = {"vertices": "points", "triangles": "faceVertexIndices"}.get(field_name, exc.field)
        raise rd.fail(prim, attr, exc.value, exc.allowed) from None


def _qmul(a, b):
    from scipy.spatial.transform import Rotation

    return (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()


def _wall(rd: StageReader, desc: StageDescription, prim, mats: dict[str, str]) -> None:
    m = rd.world(prim)
    p, q, s = rd.decompose(prim, m, "collider transform")
    mat = mats.get(str(rd.material_of(prim).GetPath()))
    name = prim.GetName()
    if name in [w.name for w in desc.walls] + [w.name for w in desc.mesh_walls]:
        name = str(prim.GetPath())
    mesh_face = None
    if prim.IsA(UsdGeom.Mesh):
        pts, tris, mesh_face = _faces(rd, prim)
        wall: Wall = MeshWall(
            material=mat,
            vertices=pts * s,
            triangles=tris,
            position=tuple(p),
            orientation=tuple(q),
            name=name,
        )
    elif prim.IsA(UsdGeom.Plane):
        ax = str(rd.get(prim, "axis"))
        wall: Wall = Plane(
            material=mat, position=tuple(p), orientation=tuple(_qmul(q, AXIS_QUAT[ax])), name=name
        )
    elif prim.IsA(UsdGeom.Cube):
        size = rd.number(prim, "size", lo=0, lo_open=True, unit="m")
        wall = Box(
            material=mat,
            half_extents=tuple(0.5 * size * s),
            position=tuple(p),
            orientation=tuple(q),
            name=name,
        )
    elif prim.IsA(UsdGeom.Cylinder):
        ax = str(rd.get(prim, "axis"))
        k = "XYZ".index(ax)
        radial = [s[i] for i in range(3) if i != k]
        if not math.isclose(radial[0], radial[1], rel_tol=1e-9):
            raise rd.fail(
                prim, "xformOp:scale", s.tolist(), "a Cylinder must be scaled equally across its axis"
            )
        r = rd.number(prim, "radius", lo=0, lo_open=True, unit="m") * radial[0]
        h = rd.number(prim, "height", lo=0, lo_open=True, unit="m")
        th = rd.number(prim, "warpdem:wall:thickness", lo=0, unit="m") * radial[0]
        bottom = np.array(m.Transform(Gf.Vec3d(*(-0.5 * h * AXES[ax]))))
        inner, thick = (r, th) if th > 0 else (_SOLID_ROD_HOLE, r - _SOLID_ROD_HOLE)
        wall = CylinderShell(
            material=mat,
            radius=inner,
            height=h * s[k],
            thickness=thick,
            position=tuple(bottom),
            orientation=tuple(_qmul(q, AXIS_QUAT[ax])),
            name=name,
        )
    else:
        raise rd.fail(
            prim, None, f"<{prim.GetTypeName()} collider>", "a wall must be a Plane, Cube, Cylinder or Mesh"
        )
    motion, trigger = wall_motion(rd, prim, np.asarray(wall.position))
    wall.motion = motion if trigger == "time" else Motion.still()
    if isinstance(wall, MeshWall):
        _check_mesh(rd, prim, wall, mesh_face, name)
        approx = str(rd.get(prim, "physics:approximation", default="none"))
        desc.mesh_walls.append(
            MeshWallDescription(
                name,
                str(prim.GetPath()),
                mat,
                np.asarray(wall.vertices),
                np.asarray(wall.triangles, dtype=np.int64),
                tuple(wall.position),
                tuple(wall.orientation),
                motion,
                trigger,
                approx,
                mesh_face,
                len(desc.walls),
            )
        )
    else:
        rd.scene_call(
            prim,
            {
                "radius": "radius",
                "height": "height",
                "thickness": "warpdem:wall:thickness",
                "half_extents": "size",
            },
            wall.validate,
            f"wall[{name}]",
        )
    if trigger == "rest":
        desc.procedure.triggered.append((len(desc.walls), motion))
    desc.walls.append(wall)
    desc.wall_paths.append(str(prim.GetPath()))
    desc.wall_triggers.append(trigger)


def _rigid_owner(prim):
    p = prim
    while p and not p.IsPseudoRoot():
        if p.HasAPI(UsdPhysics.RigidBodyAPI):
            return p
        p = p.GetParent()
    return None


def _colliders(rd: StageReader, desc: StageDescription, mats: dict[str, str], roots: list[str]) -> None:
    root_paths = [Sdf.Path(r) for r in roots]
    it = iter(Usd.PrimRange.Stage(rd.stage))
    for prim in it:
        if any(prim.GetPath().HasPrefix(r) for r in root_paths):
            it.PruneChildren()
            continue
        has_factory = has_api(prim, "WarpDemFactoryAPI")
        if not prim.HasAPI(UsdPhysics.CollisionAPI):
            if prim.IsA(UsdGeom.Gprim) and not has_factory and prim.IsA(UsdGeom.Mesh):
                desc.visual_only.append(str(prim.GetPath()))
            continue
        if has_factory:
            raise rd.fail(prim, None, "<PhysicsCollisionAPI>", "a factory region must not be a collider")
        if not rd.get(prim, "physics:collisionEnabled"):
            desc.visual_only.append(str(prim.GetPath()))
            continue
        owner = _rigid_owner(prim)
        if owner is not None and not rd.get(owner, "physics:kinematicEnabled"):
            raise rd.fail(
                owner,
                "physics:kinematicEnabled",
                False,
                "a dynamic rigid body outside a PointInstancer is not supported: make it a prototype of a "
                "PointInstancer (particles) or set physics:kinematicEnabled = 1 (a moving wall)",
            )
        _wall(rd, desc, prim, mats)


# -- entry points -------------------------------------------------------------------------------------
def load_stage(path, overrides=()) -> StageDescription:
    """Read the stage at ``path`` (with ``overrides`` in its session layer) into a description."""
    file = os.fspath(path)
    if os.path.isdir(file):
        scenes = sorted(n for n in os.listdir(file) if n.endswith((".usda", ".usdc", ".usd")))
        raise InputError(
            f"{file}: is a folder, not a USD file; give a scene file"
            + (f" (this folder has {scenes})" if scenes else " (this folder has no .usda/.usdc/.usd file)")
        )
    stage = open_stage(file)
    _check_composition(stage, file)
    rd = StageReader(stage, file)
    rd.check_units()
    applied = apply_overrides(rd, overrides)
    rd.check_namespace()
    notes: list[str] = []
    _check_api_schemas(rd, notes)
    sp = _physics_scene(rd, notes)
    if sp is not None:
        settings, extra = _settings(rd, sp)
    else:
        settings = SolverSettings()
        extra = {"seed": 0, "output_interval": 0.01, "combine": "average", "min_g": 0.0}
    desc = StageDescription(
        file=file,
        gravity=_gravity(rd, sp),
        settings=settings,
        seed=extra["seed"],
        output_interval=extra["output_interval"],
        pair_combine_mode=extra["combine"],
        fidelity_min_shear_modulus=extra["min_g"],
        procedure=_procedure(rd, sp),
        notes=notes,
        overrides=applied,
        physics_scene_path=str(sp.GetPath()) if sp is not None else "",
    )
    mats = _materials(rd, desc)
    _pairs(rd, desc, mats)
    roots = _instancers(rd, desc, mats)
    _colliders(rd, desc, mats, roots)
    desc.factories, notes = read_factories(rd, desc.template_paths, mats)
    desc.notes.extend(notes)
    for mw in desc.mesh_walls:
        if mw.approximation not in ("none", ""):
            desc.notes.append(
                f"{mw.path}: physics:approximation = {mw.approximation!r}; warpdem uses the exact triangles"
            )
    return desc


_ASSET_ERROR = re.compile(r"Could not open asset @([^@]*)@ for (\w+) introduced by @[^@]*@<([^>]*)>")


def _check_composition(stage, file: str) -> None:
    """A reference, payload or sublayer USD could not open (a missing or misspelt file) is named as
    such, before its absence shows up as an unbound material or a missing prim."""
    errors = stage.GetCompositionErrors()
    if not errors:
        return
    msg = " ".join(str(errors[0]).split())
    m = _ASSET_ERROR.search(msg)
    if m:
        asset, arc, prim = m.groups()
        folder = os.path.dirname(asset) or "."
        beside = sorted(n for n in os.listdir(folder) if n.endswith((".usda", ".usdc", ".usd")))
        hint = did_you_mean(os.path.basename(asset), beside)
        raise InputError(
            f"{file}: {prim} {arc} = @{asset}@: no such file (a missing or misspelt referenced file)"
            + (hint or (f"; that folder has {beside}" if beside else ""))
        )
    raise InputError(
        f"{file}: the stage does not compose: {msg}"
        + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")
    )


@functools.cache
def _known_api_schemas() -> frozenset[str]:
    from pxr import Tf

    types = Tf.Type.Find(Usd.APISchemaBase).GetAllDerivedTypes()
    names = {Usd.SchemaRegistry.GetSchemaTypeName(t) for t in types}
    return frozenset(n for n in names if n) | frozenset(SCHEMA_NAMES)


def _check_api_schemas(rd: StageReader, notes: list[str]) -> None:
    """An ``apiSchemas`` name USD does not know is a typo when it is close to a known one or claims
    warpdem's or UsdPhysics' prefix: refused (USD would silently ignore it, and with it the prim's
    role). Other unknown names (another application's schemas) are noted."""
    known = _known_api_schemas()
    for prim in rd.stage.Traverse():
        ops = prim.GetMetadata("apiSchemas")
        if not ops:
            continue
        for name in [*ops.explicitItems, *ops.prependedItems, *ops.appendedItems]:
            if name.split(":")[0] in known:
                continue
            hint = did_you_mean(name, known)
            if hint or name.startswith(("WarpDem", "Physics")):
                raise rd.fail(
                    prim,
                    "apiSchemas",
                    name,
                    f"is not a registered API schema{hint or ''} (see warpdem/usd/schema)",
                )
            notes.append(f"{prim.GetPath()}: apiSchemas {name!r} is not a schema warpdem knows (ignored)")


def _interaction(desc: StageDescription, a: str, b: str) -> dict:
    """Pair values: authored on the pair prim, else (mode "none") an error, except the rolling
    damping (the schema's fallback), else combined from the two materials."""
    key = tuple(sorted((a, b)))
    if desc.pair_combine_mode == "none" and key not in desc.pairs:
        raise InputError(
            f"{desc.file}: materials {a} and {b} meet but no WarpDemMaterialPairAPI prim targets them, and "
            "warpdem:pairCombineMode is 'none': author the pair (or choose a combine mode)"
        )
    pair = desc.pairs.get(key, {})
    out = {}
    for k in _PAIR_KEYS:
        if k in pair:
            out[k] = pair[k]
        elif desc.pair_combine_mode == "none":
            if k != "rolling_damping":  # no silent zero friction: the three must be authored
                raise InputError(
                    f"{desc.file}: {pair['path']}.{_PAIR_ATTRS[k]} = <missing>: must be authored "
                    "(warpdem:pairCombineMode is 'none')"
                )
            out[k] = float(_specs()[_PAIR_ATTRS[k]][1])
        else:
            da, db = desc.material_pair_defaults[a][k], desc.material_pair_defaults[b][k]
            out[k] = _COMBINE[desc.pair_combine_mode](da, db)
    return out


def load_scene(path, overrides=(), *, seed: int | None = None) -> LoadedScene:
    """Read the stage at ``path`` and build the Scene it describes (bodies of the PointInstancers
    and of the factories, placed now; a timed factory's pieces parked until their release time,
    :mod:`warpdem.usd.factory`). Raises InputError for anything the engine cannot run (a timed
    release from a rotating region, ...), listing every such prim, and for a factory whose region
    cannot take its pieces (a rate above the highest feasible one)."""
    desc = load_stage(path, overrides)
    bad = desc.unsupported()
    if bad:
        raise InputError(f"{desc.file}: the engine cannot run this scene:\n  " + "\n  ".join(bad))
    run_seed = desc.seed if seed is None else int(seed)
    scene = Scene(gravity=desc.gravity, settings=desc.settings, seed=run_seed)
    for m in desc.materials:
        scene.add_material(m)
    for t in desc.templates:
        scene.add_template(t)
    for w in desc.walls:
        scene.add_wall(w)
    b = desc.bodies
    for k in range(len(b.get("material", []))):
        scene.add_body(
            int(b["template"][k]),
            b["position"][k],
            b["material"][k],
            b["orientation"][k],
            b["velocity"][k],
            b["angular_velocity"][k],
        )
    notes = list(desc.notes)
    releases = []
    for f in desc.factories:
        density = scene.materials[scene.material_index(f.material)].density
        try:
            placed = place_factory(f, desc.templates, density, run_seed, gravity=desc.gravity)
        except SceneError as exc:
            where = "" if str(exc).startswith(f.path) else f"{f.path}: "
            raise InputError(f"{desc.file}: {where}{exc}") from None
        for k in range(len(placed["template"])):
            scene.add_body(
                int(placed["template"][k]),
                placed["position"][k],
                f.material,
                placed["orientation"][k],
                placed["velocity"][k],
                release_time=float(placed["release_time"][k]),
            )
        if f.count == 0:
            notes.append(
                f"{f.path}: {factory_count(f, desc.templates, density)} clumps for a {f.mass:g} kg target"
            )
        sched = placed["schedule"]
        releases.append(sched)
        if f.rate > 0 or f.start_time > 0:
            notes.append(sched.describe())
            notes.append(
                f"{f.path}: release schedule (t [s] x pieces): "
                + ", ".join(f"{t:.4g} x {n}" for t, n in zip(sched.times, sched.counts))
            )
    if scene.body_count == 0:
        raise InputError(
            f"{desc.file}: no particles: add a PointInstancer with instances or a WarpDemFactoryAPI prim"
        )
    particle = sorted({scene.materials[int(i)].name for i in scene.body_material})
    others = sorted(set(particle) | {w.material for w in scene.walls})
    for a in particle:
        for other in others:
            vals = _interaction(desc, a, other)
            key = tuple(sorted((a, other)))
            where = desc.pairs.get(key, {}).get("path") or f"materials {a}/{other} ({desc.pair_combine_mode})"
            try:
                scene.set_interaction(a, other, **vals)
            except SceneError as exc:
                field_name = exc.field.rsplit(".", 1)[-1]
                attr = _PAIR_ATTRS.get(field_name, field_name)
                if key not in desc.pairs or field_name not in desc.pairs[key]:
                    attr = f"{attr} (combined from {_MAT_ATTRS.get(field_name, field_name)})"
                raise InputError(f"{desc.file}: {where}: {attr} = {exc.value!r}: {exc.allowed}") from None
    return LoadedScene(scene, desc.procedure, desc, desc.output_interval, notes, releases)
