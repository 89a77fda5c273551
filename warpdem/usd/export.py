"""Scene and frames -> USD, written atomically (a temporary file in the same folder, renamed).

* :func:`export_scene`: a :class:`~warpdem.scene.Scene` as a stage that
  :func:`warpdem.usd.load_scene` reads back to the same numbers (float32 attributes aside):
  materials with PhysicsMaterialAPI + WarpDemMaterialAPI, every pair as a WarpDemMaterialPairAPI
  prim (``warpdem:pairCombineMode = "none"``), templates as PointInstancer prototypes, bodies as
  one PointInstancer per material, walls as an Xform carrying the pose and motion (time samples, or
  constant rates on a kinematic rigid body) with the collider gprim below it.
* :func:`write_frames_usd`: a run's frames as an animation any USD viewer plays: a PointInstancer
  whose prototypes are the clump templates (spheres), with time-sampled ``positions``,
  ``orientationsf``, ``velocities`` and ``angularVelocities`` [deg/s] of each clump's *template
  frame* (the frame of the prototype), static ``protoIndices`` and ``ids``; and the walls as
  time-sampled Xforms (translate + orient).
* :func:`read_frames_usd`: the arrays back from such a file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdPhysics, UsdShade, Vt
from scipy.spatial.transform import Rotation

from warpdem.clumps import ClumpTemplate, mass_properties
from warpdem.errors import InputError, SceneError
from warpdem.io.records import replace_atomically, temporary_beside
from warpdem.scene import Box, CylinderShell, MeshWall, Plane, Scene, Wall
from warpdem.usd.stage import apply_api, author

__all__ = ["export_scene", "write_frames_usd", "read_frames_usd", "save_stage_atomically", "new_stage"]


def new_stage(path: str | os.PathLike, doc: str = "", tcps: float = 100.0) -> tuple[Usd.Stage, Path, Path]:
    """A new SI, Z-up stage written to a temporary file beside ``path``; finish with
    :func:`save_stage_atomically`. Returns (stage, temporary path, final path)."""
    path = Path(path)
    tmp = str(temporary_beside(path, suffix=path.suffix or ".usda"))
    stage = Usd.Stage.CreateNew(tmp)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(tcps)
    stage.SetFramesPerSecond(tcps)
    if doc:
        stage.GetRootLayer().documentation = doc
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    return stage, Path(tmp), path


def save_stage_atomically(stage: Usd.Stage, tmp: Path, path: Path) -> Path:
    replace_atomically(tmp, path, write=stage.GetRootLayer().Save)
    stale = Sdf.Layer.Find(str(path.resolve()))
    if stale is not None:  # an earlier open of the same file in this process
        stale.Reload(force=True)
    return path


def _ident(name: str, taken: set) -> str:
    base = Tf.MakeValidIdentifier(name or "item")
    out, k = base, 1
    while out in taken:
        k += 1
        out = f"{base}_{k}"
    taken.add(out)
    return out


# -- scene ---------------------------------------------------------------------------------------------
def _spheres(stage, parent: str, tpl: ClumpTemplate, physics: bool) -> None:
    taken: set = set()
    for k, (c, r) in enumerate(zip(tpl.offsets, tpl.radii)):
        s = UsdGeom.Sphere.Define(stage, f"{parent}/{_ident(f's{k}', taken)}")
        s.CreateRadiusAttr(float(r))
        s.AddTranslateOp().Set(Gf.Vec3d(*map(float, c)))
        if physics:
            UsdPhysics.CollisionAPI.Apply(s.GetPrim())


def _prototypes(stage, instancer_path: str, templates, physics: bool) -> list[str]:
    UsdGeom.Scope.Define(stage, f"{instancer_path}/Prototypes")
    taken: set = set()
    paths = []
    for tpl in templates:
        p = f"{instancer_path}/Prototypes/{_ident(tpl.name, taken)}"
        x = UsdGeom.Xform.Define(stage, p)
        if physics:
            UsdPhysics.RigidBodyAPI.Apply(x.GetPrim())
        _spheres(stage, p, tpl, physics)
        paths.append(p)
    return paths


def _bind(prim, material_prim) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(
        UsdShade.Material(material_prim), UsdShade.Tokens.weakerThanDescendants, "physics"
    )


def _motion_ops(stage, xf: UsdGeom.Xform, wall: Wall, tcps: float) -> None:
    """Pose at t = 0 and motion of ``wall`` on ``xf`` (see the module docstring)."""
    m = wall.motion
    pos = np.asarray(wall.position, dtype=np.float64)
    quat = np.asarray(wall.orientation, dtype=np.float64)
    lists = [s for s in (m.translation, m.angle) if s is not None]
    forever = [s for s in lists if np.any(s.rates[-1] != 0)]
    prim = xf.GetPrim()
    name = wall.name or wall.kind
    if not forever:
        for s in lists:
            jump = s.values[1:] - (
                s.values[:-1] + s.rates[:-1] * np.diff(s.times).reshape((-1,) + (1,) * (s.values.ndim - 1))
            )
            if np.any(np.abs(jump) > 1e-12):
                raise SceneError(
                    f"wall[{name}].motion", "jumps", "cannot be exported as time samples (not continuous)"
                )
        times = np.unique(np.concatenate([s.times for s in lists])) if lists else np.zeros(0)
        t_op = xf.AddTranslateOp()
        if m.translation is not None and len(times):
            for t in times:
                t_op.Set(Gf.Vec3d(*map(float, pos + m.translation(t))), Usd.TimeCode(t * tcps))
        else:
            t_op.Set(Gf.Vec3d(*map(float, pos)))
        if m.angle is not None and len(times):
            _angle_ops(
                xf,
                np.asarray(m.axis, dtype=np.float64),
                [(t * tcps, math.degrees(float(m.angle(t)))) for t in times],
            )
        xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(float(quat[3]), *map(float, quat[:3])))
        return
    # constant rates for ever: one start for both, no stop
    starts = {float(s.times[0]) for s in lists}
    if any(len(s.times) != 1 or np.any(s.values[0] != 0) for s in lists) or len(starts) != 1:
        raise SceneError(
            f"wall[{name}].motion",
            "mixed",
            "cannot be exported: a constant rate for ever next to keyframes or other windows",
        )
    xf.AddTranslateOp().Set(Gf.Vec3d(*map(float, pos)))
    xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(float(quat[3]), *map(float, quat[:3])))
    rb = UsdPhysics.RigidBodyAPI.Apply(prim)
    rb.CreateKinematicEnabledAttr(True)
    v = m.translation.rates[0] if m.translation is not None else np.zeros(3)
    w = np.asarray(m.axis) * float(m.angle.rates[0]) if m.angle is not None else np.zeros(3)
    rb.CreateVelocityAttr(Gf.Vec3f(*map(float, v)))
    rb.CreateAngularVelocityAttr(Gf.Vec3f(*map(float, np.degrees(w))))
    apply_api(prim, "WarpDemMotionAPI")
    author(prim, "warpdem:motion:startTime", starts.pop())


def _angle_ops(xf: UsdGeom.Xform, axis: np.ndarray, samples) -> None:
    """Rotation about a fixed world ``axis`` by time-sampled angles [deg] (multi-turn safe)."""
    for k, kind in enumerate(("X", "Y", "Z")):
        if abs(abs(axis[k]) - 1.0) < 1e-12:
            op = getattr(xf, f"AddRotate{kind}Op")(UsdGeom.XformOp.PrecisionDouble, "motion")
            sign = float(np.sign(axis[k]))
            for tc, deg in samples:
                op.Set(sign * deg, Usd.TimeCode(tc))
            return
    z = np.array([0.0, 0.0, 1.0])
    c = np.cross(z, axis)
    q = np.array([c[0], c[1], c[2], 1.0 + float(np.dot(z, axis))])
    q /= np.linalg.norm(q)
    frame = xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble, opSuffix="axisFrame")
    frame.Set(Gf.Quatd(float(q[3]), *map(float, q[:3])))
    op = xf.AddRotateZOp(UsdGeom.XformOp.PrecisionDouble, "motion")
    for tc, deg in samples:
        op.Set(deg, Usd.TimeCode(tc))
    xf.AddXformOp(UsdGeom.XformOp.TypeOrient, UsdGeom.XformOp.PrecisionDouble, "axisFrame", isInverseOp=True)


def _wall_geometry(stage, path: str, wall: Wall, physics: bool, size: float = 1.0):
    if isinstance(wall, Plane):
        g = UsdGeom.Plane.Define(stage, path)
        g.CreateAxisAttr("Z")
        g.CreateWidthAttr(size)
        g.CreateLengthAttr(size)
    elif isinstance(wall, CylinderShell):
        g = UsdGeom.Cylinder.Define(stage, path)
        g.CreateAxisAttr("Z")
        g.CreateRadiusAttr(float(wall.radius))
        g.CreateHeightAttr(float(wall.height))
        g.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.5 * float(wall.height)))
        apply_api(g.GetPrim(), "WarpDemWallAPI")
        author(g.GetPrim(), "warpdem:wall:thickness", float(wall.thickness))
    elif isinstance(wall, Box):
        g = UsdGeom.Cube.Define(stage, path)
        g.CreateSizeAttr(1.0)
        g.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(
            Gf.Vec3d(*(2.0 * float(h) for h in wall.half_extents))
        )
    elif isinstance(wall, MeshWall):
        g = UsdGeom.Mesh.Define(stage, path)
        tris = np.asarray(wall.triangles, dtype=np.int32)
        g.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(wall.vertices, dtype=np.float32)))
        g.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(tris), 3, dtype=np.int32)))
        g.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(tris.ravel()))
        g.CreateSubdivisionSchemeAttr("none")
        g.CreateDoubleSidedAttr(True)
        if physics:
            UsdPhysics.MeshCollisionAPI.Apply(g.GetPrim()).CreateApproximationAttr("none")
    else:
        raise SceneError("wall.kind", wall.kind, "must be a plane, cylinder, box or mesh to be exported")
    if physics:
        UsdPhysics.CollisionAPI.Apply(g.GetPrim())
    return g


def export_scene(scene: Scene, path: str | os.PathLike, *, output_interval: float = 0.01) -> Path:
    """Write ``scene`` as a USD stage (``.usda`` or ``.usdc`` by extension); returns the path."""
    st = scene.settings
    tcps = 1000.0
    stage, tmp, path = new_stage(path, "warpdem scene exported by warpdem.usd.export_scene", tcps)
    ps = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    g = np.asarray(scene.gravity, dtype=np.float64)
    gmag = float(np.linalg.norm(g))
    ps.CreateGravityDirectionAttr(Gf.Vec3f(*(g / gmag if gmag > 0 else np.array([0.0, 0.0, -1.0]))))
    ps.CreateGravityMagnitudeAttr(gmag)
    sp = ps.GetPrim()
    apply_api(sp, "WarpDemSceneAPI")
    for name, value in (
        ("warpdem:timeStep", st.dt or 0.0),
        ("warpdem:rayleighFraction", st.rayleigh_fraction),
        ("warpdem:allowUnsafeTimeStep", bool(st.allow_unsafe_dt)),
        ("warpdem:endTime", st.end_time),
        ("warpdem:outputInterval", output_interval),
        ("warpdem:neighborSkin", st.skin or 0.0),
        ("warpdem:rollingModel", st.rolling_model),
        ("warpdem:pairCombineMode", "none"),
        ("warpdem:clipAttractive", bool(st.clip_attractive)),
        ("warpdem:maxOverlapFraction", st.max_overlap_fraction),
        ("warpdem:contactCapacity", int(st.contact_capacity or 0)),
        ("warpdem:diagnosticsInterval", int(st.diagnostics_interval)),
        ("warpdem:seed", int(scene.seed)),
    ):
        author(sp, name, value)
    # materials and pairs
    UsdGeom.Scope.Define(stage, "/World/Materials")
    taken: set = {"Pairs"}
    mat_prim = {}
    for m in scene.materials:
        mp = UsdShade.Material.Define(stage, f"/World/Materials/{_ident(m.name, taken)}").GetPrim()
        UsdPhysics.MaterialAPI.Apply(mp).CreateDensityAttr(float(m.density))
        apply_api(mp, "WarpDemMaterialAPI")
        author(mp, "warpdem:shearModulus", float(m.shear_modulus))
        author(mp, "warpdem:poissonsRatio", float(m.poisson))
        mat_prim[m.name] = mp
    UsdGeom.Scope.Define(stage, "/World/Materials/Pairs")
    taken_pairs: set = set()
    for (a, b), inter in scene.interactions.items():
        pp = UsdGeom.Scope.Define(
            stage, f"/World/Materials/Pairs/{_ident(f'{a}_{b}', taken_pairs)}"
        ).GetPrim()
        apply_api(pp, "WarpDemMaterialPairAPI")
        pp.CreateRelationship("warpdem:pair:materials").SetTargets(
            [mat_prim[a].GetPath(), mat_prim[b].GetPath()]
        )
        author(pp, "warpdem:pair:staticFriction", float(inter.friction))
        author(pp, "warpdem:pair:rollingFriction", float(inter.rolling_friction))
        author(pp, "warpdem:pair:restitution", float(inter.restitution))
        author(pp, "warpdem:pair:rollingDamping", float(inter.rolling_damping))
    # templates and bodies
    pi = UsdGeom.PointInstancer.Define(stage, "/World/Templates")
    protos = _prototypes(stage, "/World/Templates", scene.templates, physics=True)
    pi.CreatePrototypesRel().SetTargets([Sdf.Path(p) for p in protos])
    UsdGeom.Scope.Define(stage, "/World/Bodies")
    mats = scene.body_material
    taken_b: set = set()
    for k, m in enumerate(scene.materials):
        sel = np.flatnonzero(mats == k)
        if not sel.size:
            continue
        bi = UsdGeom.PointInstancer.Define(stage, f"/World/Bodies/{_ident(m.name, taken_b)}")
        bi.CreatePrototypesRel().SetTargets([Sdf.Path(p) for p in protos])
        bi.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(scene.body_template[sel].astype(np.int32)))
        bi.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(scene.body_position[sel].astype(np.float32)))
        bi.CreateOrientationsfAttr(Vt.QuatfArray.FromNumpy(scene.body_orientation[sel].astype(np.float32)))
        bi.CreateVelocitiesAttr(Vt.Vec3fArray.FromNumpy(scene.body_velocity[sel].astype(np.float32)))
        bi.CreateAngularVelocitiesAttr(
            Vt.Vec3fArray.FromNumpy(np.degrees(scene.body_angular_velocity[sel]).astype(np.float32))
        )
        _bind(bi.GetPrim(), mat_prim[m.name])
    # walls
    UsdGeom.Scope.Define(stage, "/World/Walls")
    taken_w: set = set()
    for k, w in enumerate(scene.walls):
        base = f"/World/Walls/{_ident(w.name or f'{w.kind}{k}', taken_w)}"
        xf = UsdGeom.Xform.Define(stage, base)
        _motion_ops(stage, xf, w, tcps)
        geo = _wall_geometry(stage, f"{base}/{base.rsplit('/', 1)[1]}", w, physics=True)
        _bind(geo.GetPrim(), mat_prim[w.material])
    return save_stage_atomically(stage, tmp, path)


# -- frames --------------------------------------------------------------------------------------------
def template_frames(
    frames: dict, scene: Scene, template_quat=None, template_com=None
) -> dict[str, np.ndarray]:
    """Per-frame pose and velocity of each clump's template frame (the prototype's frame) from the
    principal-frame arrays of :mod:`warpdem.io.frames`. ``template_quat``/``template_com`` (B, 4)
    and (B, 3) are the model's ``body_template_quat``/``body_template_com``; without them they are
    recomputed from the scene's templates and materials the way the engine's builder does."""
    tpl = np.asarray(frames["body_template"], dtype=np.int64)
    nb = len(tpl)
    if template_quat is None:
        template_quat = frames.get("body_template_quat")
        template_com = frames.get("body_template_com")
    if template_quat is None:
        mat = scene.body_material if scene.body_count == nb else np.zeros(nb, dtype=np.int64)
        cache = {}
        template_quat, template_com = np.zeros((nb, 4)), np.zeros((nb, 3))
        for b in range(nb):
            key = (int(tpl[b]), int(mat[b]))
            if key not in cache:
                mp = mass_properties(scene.templates[key[0]], scene.materials[key[1]].density)
                cache[key] = (Rotation.from_matrix(np.array(mp.principal_axes)).as_quat(), np.array(mp.com))
            template_quat[b], template_com[b] = cache[key]
    tq = Rotation.from_quat(np.asarray(template_quat, dtype=np.float64))
    com = np.asarray(template_com, dtype=np.float64)
    bq, bp = np.asarray(frames["body_quat"], np.float64), np.asarray(frames["body_pos"], np.float64)
    bv, bw = np.asarray(frames["body_vel"], np.float64), np.asarray(frames["body_omega"], np.float64)
    nf = bq.shape[0]
    out = {k: np.zeros((nf, nb, d)) for k, d in (("position", 3), ("orientation", 4), ("velocity", 3))}
    for f in range(nf):
        r = Rotation.from_quat(bq[f]) * tq.inv()
        arm = -r.apply(com)
        out["position"][f] = bp[f] + arm
        out["orientation"][f] = r.as_quat()
        out["velocity"][f] = bv[f] + np.cross(bw[f], arm)
    out["angular_velocity"] = bw
    return out


def write_frames_usd(
    path: str | os.PathLike,
    frames: dict,
    scene: Scene,
    *,
    template_quat=None,
    template_com=None,
    doc: str = "",
) -> Path:
    """Write the frames (``warpdem.io.frames`` arrays) as a USD animation; returns the path.
    The time code of a frame is t * tcps (t the simulated time [s]), with tcps = timeCodesPerSecond
    = 1 / (median frame interval), rounded to an integer."""
    t = np.asarray(frames["time"], dtype=np.float64)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    tcps = 1.0 / dt if dt > 0 else 1.0
    if tcps >= 1.0:
        tcps = float(round(tcps))  # viewers play integer frames; time codes stay exact: tc = t * tcps
    stage, tmp, path = new_stage(
        path, doc or "warpdem frames: clumps as a PointInstancer, walls as Xforms", tcps
    )
    tf = template_frames(frames, scene, template_quat, template_com)
    stage.SetStartTimeCode(float(t[0] * tcps) if len(t) else 0.0)
    stage.SetEndTimeCode(float(t[-1] * tcps) if len(t) else 0.0)
    pi = UsdGeom.PointInstancer.Define(stage, "/World/Particles")
    protos = _prototypes(stage, "/World/Particles", scene.templates, physics=False)
    pi.CreatePrototypesRel().SetTargets([Sdf.Path(p) for p in protos])
    tpl = np.asarray(frames["body_template"], dtype=np.int32)
    pi.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(tpl))
    pi.CreateIdsAttr(Vt.Int64Array.FromNumpy(np.arange(len(tpl), dtype=np.int64)))
    pos_a, ori_a = pi.CreatePositionsAttr(), pi.CreateOrientationsfAttr()
    vel_a, ang_a = pi.CreateVelocitiesAttr(), pi.CreateAngularVelocitiesAttr()
    names = [str(n) for n in np.asarray(frames.get("wall_names", []))]
    walls = []
    UsdGeom.Scope.Define(stage, "/World/Walls")
    taken: set = set()
    for k, name in enumerate(names):
        xf = UsdGeom.Xform.Define(stage, f"/World/Walls/{_ident(name, taken)}")
        tr, ori = xf.AddTranslateOp(), xf.AddOrientOp()
        if k < len(scene.walls):
            _wall_geometry(stage, f"{xf.GetPath()}/{xf.GetPath().name}", scene.walls[k], physics=False)
        walls.append((tr, ori))
    wp_, wq = frames.get("wall_pos"), frames.get("wall_quat")
    with Sdf.ChangeBlock():
        for f, time in enumerate(t):
            tc = Usd.TimeCode(float(time * tcps))
            pos_a.Set(Vt.Vec3fArray.FromNumpy(tf["position"][f].astype(np.float32)), tc)
            ori_a.Set(Vt.QuatfArray.FromNumpy(tf["orientation"][f].astype(np.float32)), tc)
            vel_a.Set(Vt.Vec3fArray.FromNumpy(tf["velocity"][f].astype(np.float32)), tc)
            ang_a.Set(Vt.Vec3fArray.FromNumpy(np.degrees(tf["angular_velocity"][f]).astype(np.float32)), tc)
            for k, (tr, ori) in enumerate(walls):
                tr.Set(Gf.Vec3d(*map(float, wp_[f, k])), tc)
                q = wq[f, k]
                ori.Set(Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])), tc)
    return save_stage_atomically(stage, tmp, path)


def read_frames_usd(path: str | os.PathLike, instancer: str = "/World/Particles") -> dict[str, np.ndarray]:
    """Arrays of a frames file written by :func:`write_frames_usd`: time [s] (F,), position,
    velocity (F, B, 3) [m, m/s], orientation (F, B, 4) x y z w, angular_velocity (F, B, 3) [rad/s]
    (all of the template frame), proto_indices (B,), ids (B,), prototypes (names)."""
    from warpdem.usd.stage import open_stage

    stage = open_stage(path)
    prim = stage.GetPrimAtPath(instancer)
    if not prim or not prim.IsA(UsdGeom.PointInstancer):
        raise InputError(f"{path}: no PointInstancer at {instancer}")
    pi = UsdGeom.PointInstancer(prim)
    tcs = pi.GetPositionsAttr().GetTimeSamples() or [Usd.TimeCode.Default()]
    tcps = stage.GetTimeCodesPerSecond()

    def stack(attr, width):
        vals = [np.asarray(attr.Get(tc), dtype=np.float64).reshape(-1, width) for tc in tcs]
        return np.stack(vals) if vals else np.zeros((0, 0, width))

    return {
        "time": np.array([float(tc) / tcps if not isinstance(tc, Usd.TimeCode) else 0.0 for tc in tcs]),
        "position": stack(pi.GetPositionsAttr(), 3),
        "orientation": stack(pi.GetOrientationsfAttr(), 4),
        "velocity": stack(pi.GetVelocitiesAttr(), 3),
        "angular_velocity": np.radians(stack(pi.GetAngularVelocitiesAttr(), 3)),
        "proto_indices": np.asarray(pi.GetProtoIndicesAttr().Get(), dtype=np.int64),
        "ids": np.asarray(pi.GetIdsAttr().Get(), dtype=np.int64),
        "prototypes": [p.name for p in pi.GetPrototypesRel().GetTargets()],
    }
