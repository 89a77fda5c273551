"""Walls from a stage: gprims with ``PhysicsCollisionAPI`` outside the prototypes (``Plane``,
``Cube``, ``Cylinder``, ``Mesh``), their material binding and motion (:mod:`warpdem.usd.motion`),
for :func:`warpdem.usd.load_stage`. The rules are those of :mod:`warpdem.usd.load`'s docstring."""

from __future__ import annotations

import math
import re

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

from warpdem.errors import SceneError
from warpdem.scene import (
    Box,
    CylinderShell,
    MeshWall,
    Motion,
    Plane,
    Wall,
)
from warpdem.usd.description import MeshWallDescription, StageDescription
from warpdem.usd.motion import wall_motion
from warpdem.usd.stage import (
    AXES,
    AXIS_QUAT,
    StageReader,
    has_api,
)

__all__ = ["read_wall", "read_colliders"]


_SOLID_ROD_HOLE = 1e-6  # [m] a solid Cylinder is a tube with this hole (no sphere fits in it)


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


def read_wall(rd: StageReader, desc: StageDescription, prim, mats: dict[str, str]) -> None:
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


def read_colliders(rd: StageReader, desc: StageDescription, mats: dict[str, str], roots: list[str]) -> None:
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
        read_wall(rd, desc, prim, mats)
