"""USD scenes: the assets load, a scene survives export and reload, motions and units are read
right, bad stages fail naming prim and attribute, frames export as USD and VTK, and
``warpdem simulate`` runs a scene end to end."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")

from pxr import Gf, Sdf, Usd, UsdGeom  # noqa: E402

import warpdem.usd as wu  # noqa: E402
from warpdem.clumps import ClumpTemplate  # noqa: E402
from warpdem.errors import InputError  # noqa: E402
from warpdem.fidelity import PRESETS  # noqa: E402
from warpdem.scene import (  # noqa: E402
    Box,
    CylinderShell,
    Material,
    MeshWall,
    Motion,
    Plane,
    Scene,
    SolverSettings,
)

ASSETS = Path(__file__).resolve().parents[1] / "assets"
SMALL = ["Factory.count=12", "CottonStalk.shearModulus=1e7"]


def _stage(
    tmp_path,
    body: str,
    header: str = 'metersPerUnit = 1\n    upAxis = "Z"\n    kilogramsPerUnit = 1',
    edit=None,
) -> Path:
    """A stage file with the standard materials (referenced) and ``body`` under /World;
    ``edit = (prim path, attribute, type name, value)`` is then authored on it (an over)."""
    for name in ("materials.usda", "stalks.usda"):
        if not (tmp_path / name).exists():
            shutil.copy(ASSETS / name, tmp_path / name)
    text = f"""#usda 1.0
(
    {header}
    timeCodesPerSecond = 100
)
def Xform "World"
{{
    def Scope "Materials" (prepend references = @./materials.usda@</Materials>)
    {{
    }}
    def PointInstancer "Stalks" (prepend references = @./stalks.usda@</Stalks>)
    {{
    }}
{body}
}}
"""
    path = tmp_path / f"s{len(list(tmp_path.glob('s*.usda')))}.usda"
    path.write_text(text)
    if edit is not None:
        stage = Usd.Stage.Open(str(path))
        prim_path, attr, type_name, value = edit
        stage.GetPrimAtPath(prim_path).CreateAttribute(attr, getattr(Sdf.ValueTypeNames, type_name)).Set(
            value
        )
        stage.GetRootLayer().Save()
    return path


FACTORY = """
    def Cube "Factory" (prepend apiSchemas = ["WarpDemFactoryAPI", "MaterialBindingAPI"])
    {
        double size = 0.2
        double3 xformOp:translate = (0, 0, 0.2)
        uniform token[] xformOpOrder = ["xformOp:translate"]
        int warpdem:factory:count = 4
        rel warpdem:factory:templates = </World/Stalks/Prototypes/stalk_30mm>
        rel material:binding:physics = </World/Materials/CottonStalk>
    }
"""
FLOOR = """
    def Plane "Floor" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        rel material:binding:physics = </World/Materials/Q235>
    }
"""


# -- assets -----------------------------------------------------------------------------------------
def test_materials_and_stalks_assets():
    """materials.usda holds the paper's stalk and Q235 values and pairs; stalks.usda the 5 lengths."""
    d = wu.load_stage(_copy_rig("cylinder_lift.usda"))
    mats = {m.name: m for m in d.materials}
    assert mats["CottonStalk"].density == 1170 and mats["CottonStalk"].poisson == 0.35
    assert mats["CottonStalk"].shear_modulus == pytest.approx(0.69e9)
    assert mats["Q235"].density == 7850 and mats["Q235"].shear_modulus == pytest.approx(79.4e9)
    pair = d.pairs[("CottonStalk", "Q235")]
    assert (pair["friction"], pair["rolling_friction"], pair["restitution"]) == (0.45, 0.075, 0.5)
    assert d.pairs[("CottonStalk", "CottonStalk")]["friction"] == 0.45
    lengths = [t.offsets[:, 0].max() - t.offsets[:, 0].min() + 2 * t.radii[0] for t in d.templates]
    assert [t.name for t in d.templates] == [f"stalk_{L}mm" for L in (30, 35, 40, 45, 50)]
    np.testing.assert_allclose(lengths, [0.030, 0.035, 0.040, 0.045, 0.050], atol=1e-12)
    assert all(np.all(t.radii == 0.005) for t in d.templates)


def _copy_rig(name: str, tmp: Path | None = None) -> Path:
    if tmp is None:
        return ASSETS / name
    for f in ("materials.usda", "stalks.usda", name):
        shutil.copy(ASSETS / f, tmp / f)
    return tmp / name


def test_cylinder_lift_asset():
    """cylinder_lift.usda is the procedure's rig: a 120 x 240 mm steel tube on a platform, a column
    fill of 500 stalks, the stages fill / swap / lift (50 mm/s until clear, at most 250 mm) / final,
    the three-view measurement about the tube's axis."""
    d = wu.load_stage(ASSETS / "cylinder_lift.usda")
    assert [(w.name, w.kind) for w in d.walls] == [("platform", "plane"), ("cylinder", "cylinder")]
    tube = d.walls[1]
    assert (tube.radius, tube.height, tube.thickness) == (0.06, 0.24, 0.003)
    np.testing.assert_allclose(tube.position, (0, 0, 0), atol=0)
    assert tube.material == "Q235" and d.walls[0].material == "Q235"
    (f,) = d.factories
    assert f.count == 500 and f.material == "CottonStalk" and f.weights == (0.2,) * 5
    assert f.fill == "column" and f.half_extents[0] == 0.06 and f.position[2] - f.half_extents[2] == 5e-4
    assert [(s.name, s.kind, s.walls) for s in d.stages] == [
        ("fill", "fill", (1,)),
        ("swap", "swap", (1,)),
        ("lift", "move", (1,)),
        ("final", "final", ()),
    ]
    lift = d.stages[2]
    assert lift.velocity == (0, 0, 0.05) and lift.max_distance == 0.25 and lift.until == "clear"
    assert [s.cap for s in d.stages if s.kind != "move"] == [3.0, 1.0, 3.0] and not d.stages[1].warn_at_cap
    m = d.measurement
    assert (m.instrument, m.walls, m.views, m.pixel_size) == ("pileSilhouettes", (1,), 3, 5e-4)
    assert m.platform_radius == 0.3
    assert not d.procedure.active  # the stages move the tube, no motion waits for rest
    ls = wu.load_scene(ASSETS / "cylinder_lift.usda", SMALL)
    assert ls.scene.body_count == 12
    r = np.hypot(ls.scene.body_position[:, 0], ls.scene.body_position[:, 1])
    assert np.all(r < 0.06) and np.all(ls.scene.body_position[:, 2] > 0)


def test_plate_draw_asset():
    """plate_draw.usda is the procedure's rig: a 250 x 150 x 250 mm box with its origin at the inner
    back edge, a 3 mm front plate drawn up at 50 mm/s until clear (at most 300 mm), the stages fill /
    trim / draw / final, the slope measured in /World/BoxInside."""
    d = wu.load_stage(ASSETS / "plate_draw.usda")
    names = [w.name for w in d.walls]
    assert names == ["platform", "back_wall", "side_left", "side_right", "front_plate"]
    back, left, plate = d.walls[1], d.walls[2], d.walls[4]
    np.testing.assert_allclose(plate.half_extents, (0.0015, 0.08, 0.125), rtol=1e-12)
    assert back.position[0] + back.half_extents[0] == 0.0
    assert left.position[1] - left.half_extents[1] == pytest.approx(0.075)
    assert plate.position[0] - plate.half_extents[0] == pytest.approx(0.25)
    kinds = [("fill", "fill"), ("trim", "trim"), ("draw", "move"), ("final", "final")]
    assert [(s.name, s.kind) for s in d.stages] == kinds
    assert d.stages[0].walls == d.stages[1].walls == (1, 2, 3, 4) and d.stages[2].walls == (4,)
    assert d.stages[2].velocity == (0, 0, 0.05) and d.stages[2].max_distance == 0.3
    m = d.measurement
    assert m.instrument == "boxSlope" and m.region_centre == (0.125, 0.0, 0.125)
    assert m.region_half == (0.125, 0.075, 0.125)
    (f,) = d.factories
    assert f.fidelity_count == "plateClumpCount" and f.fill == "column" and f.count == 500
    ls = wu.load_scene(ASSETS / "plate_draw.usda", SMALL)
    p = ls.scene.body_position
    assert ls.scene.body_count == 12 and np.all((p[:, 0] > 0) & (p[:, 0] < 0.25))
    assert np.all(np.abs(p[:, 1]) < 0.075)


def test_throwing_machine_asset():
    """throwing_machine.usda loads (auger 1000 r/min, machine 8 km/h, 8 kg fed at 0.8 kg/s); its
    housing and auger flight become MeshWalls whose triangles lie where USD puts the faces and that
    move as their prims do; the feed is a timed release over the paper's 10 s."""
    from scipy.spatial.transform import Rotation

    path = ASSETS / "throwing_machine.usda"
    d = wu.load_stage(path)
    assert {m.name for m in d.mesh_walls} == {
        "Trough",
        "Flight",
        "Paddles",
        "Lid",
        "Apron",
        "DuctFront",
        "DuctRear",
        "Skirt",
        "Hood",
    }
    flight = next(m for m in d.mesh_walls if m.name == "Flight")
    assert flight.motion.angle.rate(1.0) == pytest.approx(1000 * 2 * math.pi / 60, rel=1e-6)
    np.testing.assert_allclose(flight.motion.axis, (0, 1, 0), atol=1e-9)
    np.testing.assert_allclose(flight.motion.translation.rate(1.0), (8 / 3.6, 0, 0), rtol=1e-6)
    shaft = next(w for w in d.walls if w.name == "Shaft")
    assert shaft.kind == "cylinder" and shaft.radius + shaft.thickness == pytest.approx(0.03)
    (f,) = d.factories
    assert (f.mass, f.rate, f.count) == (8.0, 0.8, 0)
    ls = wu.load_scene(path, ["Feed.count=10", "CottonStalk.shearModulus=1e7"])
    walls = {w.name: w for w in ls.scene.walls}
    assert ls.scene.body_count == 10 and walls["Flight"].kind == walls["Trough"].kind == "mesh"
    m = walls["Flight"].motion
    assert float(m.angle.rate(0.5)) == pytest.approx(1000 * 2 * math.pi / 60, rel=1e-6)
    np.testing.assert_allclose(m.translation.rate(0.5), (8 / 3.6, 0, 0), rtol=1e-6)
    assert walls["Trough"].motion.angle is None
    np.testing.assert_allclose(walls["Trough"].motion.translation.rate(0.5), (8 / 3.6, 0, 0), rtol=1e-6)
    stage = Usd.Stage.Open(str(path))
    for name, prim_path in (("Flight", "/World/Machine/Auger/Flight"), ("Trough", "/World/Machine/Trough")):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path))
        xf = mesh.ComputeLocalToWorldTransform(Usd.TimeCode(0))
        usd = np.array([xf.Transform(Gf.Vec3d(*map(float, p))) for p in mesh.GetPointsAttr().Get()])
        w = walls[name]
        placed = Rotation.from_quat(w.orientation).apply(w.vertices) + np.asarray(w.position)
        np.testing.assert_allclose(placed, usd, atol=1e-6)
        assert len(w.triangles) == 2 * len(mesh.GetFaceVertexCountsAttr().Get())  # quads, fanned
    np.testing.assert_allclose(walls["Flight"].position, (0, 0, 0.6), atol=1e-12)  # on the spin axis
    (sched,) = ls.releases  # 10 pieces at 0.8 kg/s: one batch (a clear time holds ~45 pieces)
    assert sched.rate == 0.8 and sched.count == 10 and len(sched.times) == 1
    full = wu.load_scene(path, ["CottonStalk.shearModulus=1e7"]).releases[0]
    from warpdem.usd.factory import factory_count

    assert full.count == factory_count(f, d.templates, 1170.0) > 2000  # CottonStalk, 1170 kg/m^3
    assert 9.5 < full.end_time < 10.0 and full.achieved_rate == pytest.approx(0.8, rel=0.02)


# -- round trip -------------------------------------------------------------------------------------
def _scene() -> Scene:
    scene = Scene(
        gravity=(0, 0.5, -9.81), settings=SolverSettings(dt=2e-5, end_time=0.3, rolling_model="epsd"), seed=7
    )
    scene.add_material(Material("stalk", 1170, 0.35, shear_modulus=1e7))
    scene.add_material(Material("steel", 7850, 0.3, shear_modulus=79.4e9))
    scene.set_interaction("stalk", "stalk", 0.45, 0.075, 0.5)
    scene.set_interaction("stalk", "steel", 0.36, 0.07, 0.45, rolling_damping=0.2)
    scene.add_template(ClumpTemplate.stalk(0.03))
    scene.add_template(ClumpTemplate("tri", [[0, 0, 0], [0.004, 0, 0], [0, 0.004, 0]], [0.003, 0.003, 0.002]))
    scene.add_body(
        0, (0.01, 0.02, 0.1), "stalk", (0, 0, math.sin(0.3), math.cos(0.3)), (0.1, 0, 0), (0, 0, 1.5)
    )
    scene.add_body(1, (0.0, -0.02, 0.12), "stalk")
    scene.add_wall(Plane(material="steel", name="floor"))
    scene.add_wall(
        CylinderShell(
            material="steel",
            radius=0.06,
            height=0.24,
            thickness=0.003,
            name="tube",
            position=(0, 0, 0.001),
            motion=Motion.constant(velocity=(0, 0, 0.05), start=0.2),
        )
    )
    scene.add_wall(
        Box(
            material="steel",
            half_extents=(0.0015, 0.075, 0.125),
            position=(0.125, 0, 0.125),
            name="plate",
            motion=Motion.keyframes(
                [0.1, 0.4, 1.0],
                positions=[(0, 0, 0), (0, 0, 0.1), (0, 0, 0.2)],
                angles=[0, 0.5, 7.0],
                axis=(1, 0, 0),
            ),
        )
    )
    scene.add_wall(
        Box(
            material="steel",
            half_extents=(0.01, 0.02, 0.03),
            position=(0.3, 0, 0.1),
            orientation=(0, 0, math.sin(0.2), math.cos(0.2)),
            name="spinner",
            motion=Motion.constant(angular_speed=104.7, axis=(0.6, 0, 0.8)),
        )
    )
    scene.add_wall(
        Box(
            material="steel",
            half_extents=(0.01, 0.02, 0.03),
            position=(0.5, 0, 0.1),
            name="tilted",
            motion=Motion.keyframes([0, 1], angles=[0, 10.0], axis=(0.6, 0, 0.8)),
        )
    )
    scene.add_wall(
        MeshWall(
            material="steel",
            vertices=[(0, 0, 0), (0.05, 0, 0), (0.05, 0.04, 0), (0, 0.04, 0.01)],
            triangles=[(0, 1, 2), (0, 2, 3)],
            position=(0.7, 0, 0.05),
            orientation=(0, math.sin(0.1), 0, math.cos(0.1)),
            name="sheet",
            motion=Motion.constant(angular_speed=20.0, axis=(0, 1, 0)),
        )
    )
    return scene


def _same_rotation(a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert min(np.abs(a - b).max(), np.abs(a + b).max()) < tol


@pytest.mark.parametrize("ext", ["usda", "usdc"])
def test_round_trip(tmp_path, ext):
    """Scene -> export_scene -> load_scene gives the same materials, pairs, templates, bodies,
    walls (a triangle-mesh sheet among them) and motions (to float32 precision where USD stores
    float32)."""
    a = _scene()
    b = wu.load_scene(wu.export_scene(a, tmp_path / f"scene.{ext}")).scene
    np.testing.assert_allclose(b.gravity, a.gravity, rtol=1e-7)
    assert b.seed == 7 and b.settings == a.settings
    assert [(m.name, m.density, m.poisson, m.shear_modulus) for m in b.materials] == [
        (m.name, m.density, m.poisson, m.shear_modulus) for m in a.materials
    ]
    assert b.interactions == a.interactions
    for ta, tb in zip(a.templates, b.templates):
        assert ta.name == tb.name
        np.testing.assert_array_equal(ta.offsets, tb.offsets)
        np.testing.assert_array_equal(ta.radii, tb.radii)
    np.testing.assert_array_equal(b.body_template, a.body_template)
    np.testing.assert_allclose(b.body_position, a.body_position, atol=1e-8)
    np.testing.assert_allclose(b.body_velocity, a.body_velocity, atol=1e-7)
    np.testing.assert_allclose(b.body_angular_velocity, a.body_angular_velocity, rtol=1e-6, atol=1e-6)
    for qa, qb in zip(a.body_orientation, b.body_orientation):
        _same_rotation(qa, qb, 1e-7)
    ts = np.linspace(-0.1, 2.0, 43)
    for wa, wb in zip(a.walls, b.walls):
        assert (wa.kind, wa.name, wa.material) == (wb.kind, wb.name, wb.material)
        np.testing.assert_allclose(wb.params(), wa.params(), rtol=1e-12, atol=1e-15)
        if wa.kind == "mesh":  # float32 points in USD
            np.testing.assert_allclose(wb.vertices, wa.vertices, atol=1e-8)
            np.testing.assert_array_equal(wb.triangles, wa.triangles)
        np.testing.assert_allclose(wb.position, wa.position, atol=1e-12)
        _same_rotation(wa.orientation, wb.orientation, 1e-12)
        for part in ("translation", "angle"):
            sa, sb = getattr(wa.motion, part), getattr(wb.motion, part)
            assert (sa is None) == (sb is None), (wa.name, part)
            if sa is not None:
                for t in ts:
                    np.testing.assert_allclose(sb(t), sa(t), rtol=1e-6, atol=1e-9)
                    np.testing.assert_allclose(sb.rate(t), sa.rate(t), rtol=1e-6, atol=1e-9)
        if wa.motion.angle is not None:
            np.testing.assert_allclose(wb.motion.axis, wa.motion.axis, atol=1e-7)


# -- motion -------------------------------------------------------------------------------------------
def test_time_sampled_translate_and_rotate(tmp_path):
    """Time-sampled translate and rotateZ give, between samples, USD's interpolated position and
    angle, and their exact rates; two turns in one segment stay two turns."""
    body = (
        FLOOR
        + FACTORY
        + """
    def Xform "Lift" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
    {
        bool physics:kinematicEnabled = 1
        double3 xformOp:translate.timeSamples = { 0: (0, 0, 0.1), 50: (0, 0, 0.3), 150: (0.2, 0, 0.3) }
        double xformOp:rotateZ.timeSamples = { 0: 0, 100: 720 }
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:rotateZ"]
        def Cube "Plate" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
        {
            double size = 0.1
            rel material:binding:physics = </World/Materials/Q235>
        }
    }
"""
    )
    path = _stage(tmp_path, body)
    d = wu.load_stage(path)
    plate = next(w for w in d.walls if w.name == "Plate")
    stage = Usd.Stage.Open(str(path))
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Lift/Plate"))
    m = plate.motion
    for t in (0.0, 0.125, 0.37, 0.5, 0.8, 1.2, 1.6):
        usd = np.array(xf.ComputeLocalToWorldTransform(Usd.TimeCode(100 * t)).ExtractTranslation())
        np.testing.assert_allclose(np.asarray(plate.position) + m.translation(t), usd, atol=1e-12)
    np.testing.assert_allclose(m.translation.rate(0.3), (0, 0, 0.4), rtol=1e-12)
    np.testing.assert_allclose(m.translation.rate(0.9), (0.2, 0, 0), rtol=1e-12)
    np.testing.assert_allclose(m.translation.rate(2.0), (0, 0, 0), atol=1e-15)
    np.testing.assert_allclose(m.axis, (0, 0, 1), atol=1e-12)
    assert float(m.angle(0.125)) == pytest.approx(math.pi / 2, rel=1e-12)
    assert float(m.angle(1.0)) == pytest.approx(4 * math.pi, rel=1e-12)
    assert float(m.angle.rate(0.5)) == pytest.approx(4 * math.pi, rel=1e-12)


def _sampled_wall(tmp_path, ops: str, order: str):
    body = (
        FLOOR
        + FACTORY
        + f"""
    def Cube "Gate" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {{
        double size = 0.1
{ops}
        uniform token[] xformOpOrder = {order}
        rel material:binding:physics = </World/Materials/Q235>
    }}
"""
    )
    return _stage(tmp_path, body)


def test_orient_samples_and_multi_axis_rotation(tmp_path):
    """Time-sampled orient (slerp) becomes a rotation about its fixed axis at the slerp's rate; a
    rotation about changing axes is refused naming the prim and xformOpOrder."""
    c, s = math.cos(math.radians(60)), math.sin(math.radians(60))  # 120 deg about (0.6, 0, 0.8)
    q1 = f"({c}, {0.6 * s}, 0, {0.8 * s})"
    path = _sampled_wall(
        tmp_path,
        f"        quatd xformOp:orient.timeSamples = {{ 0: (1, 0, 0, 0), 200: {q1} }}",
        '["xformOp:orient"]',
    )
    gate = next(w for w in wu.load_stage(path).walls if w.name == "Gate")
    np.testing.assert_allclose(gate.motion.axis, (0.6, 0, 0.8), atol=1e-9)
    assert float(gate.motion.angle.rate(1.0)) == pytest.approx(math.radians(60), rel=1e-9)
    assert float(gate.motion.angle(5.0)) == pytest.approx(math.radians(120), rel=1e-9)
    bad = _sampled_wall(
        tmp_path,
        "        float3 xformOp:rotateXYZ.timeSamples = { 0: (0, 0, 0), 100: (90, 90, 0) }",
        '["xformOp:rotateXYZ"]',
    )
    with pytest.raises(InputError, match=r"/World/Gate.xformOpOrder.*more than one axis"):
        wu.load_stage(bad)


def test_constant_spin_from_degrees(tmp_path):
    """physics:angularVelocity is read in deg/s and becomes rad/s; a translating parent adds its
    velocity; start and stop times bound the motion."""
    body = (
        FLOOR
        + FACTORY
        + """
    def Xform "Cart" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
    {
        bool physics:kinematicEnabled = 1
        vector3f physics:velocity = (0.5, 0, 0)
        def Xform "Rotor" (prepend apiSchemas = ["PhysicsRigidBodyAPI", "WarpDemMotionAPI"])
        {
            bool physics:kinematicEnabled = 1
            vector3f physics:angularVelocity = (0, 0, 360)
            double warpdem:motion:startTime = 0.5
            double warpdem:motion:stopTime = 2.5
            double3 xformOp:translate = (0.3, 0, 0.2)
            uniform token[] xformOpOrder = ["xformOp:translate"]
            def Cube "Blade" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
            {
                rel material:binding:physics = </World/Materials/Q235>
            }
        }
    }
"""
    )
    d = wu.load_stage(_stage(tmp_path, body))
    blade = next(w for w in d.walls if w.name == "Blade")
    m = blade.motion
    assert float(m.angle.rate(1.0)) == pytest.approx(2 * math.pi, rel=1e-7)
    assert float(m.angle.rate(0.2)) == 0.0 and float(m.angle(3.0)) == pytest.approx(4 * math.pi, rel=1e-7)
    np.testing.assert_allclose(m.translation.rate(7.0), (0.5, 0, 0))
    np.testing.assert_allclose(blade.position, (0.3, 0, 0.2), atol=1e-12)


def test_rotation_off_the_origin_is_refused(tmp_path):
    """A collider whose origin is off its body's spin axis is refused, naming the prim."""
    body = (
        FLOOR
        + FACTORY
        + """
    def Xform "Rotor" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
    {
        bool physics:kinematicEnabled = 1
        vector3f physics:angularVelocity = (0, 0, 360)
        def Cube "Paddle" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
        {
            double3 xformOp:translate = (0.2, 0, 0)
            uniform token[] xformOpOrder = ["xformOp:translate"]
            rel material:binding:physics = </World/Materials/Q235>
        }
    }
"""
    )
    with pytest.raises(InputError, match=r"/World/Rotor/Paddle.*rotation axis"):
        wu.load_stage(_stage(tmp_path, body))


# -- errors -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "header, match",
    [
        ('metersPerUnit = 1\n    upAxis = "Y"', r"upAxis = 'Y'.*must be \"Z\""),
        ('metersPerUnit = 0.01\n    upAxis = "Z"', r"metersPerUnit = 0.01.*must be 1"),
        ('upAxis = "Z"', r"metersPerUnit = <not authored>"),
        ('metersPerUnit = 1\n    upAxis = "Z"\n    kilogramsPerUnit = 0.001', r"kilogramsPerUnit = 0.001"),
    ],
)
def test_units_rejected(tmp_path, header, match):
    """Y-up, centimetre, unauthored-unit and gram stages are refused with the metadata named."""
    path = _stage(tmp_path, FLOOR + FACTORY, header)
    with pytest.raises(InputError, match=match) as e:
        wu.load_stage(path)
    assert str(path) in str(e.value)


BALL = """
    def Sphere "Ball" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        rel material:binding:physics = </World/Materials/Q235>
    }
"""
NO_BINDING = """
    def Plane "Floor" (prepend apiSchemas = ["PhysicsCollisionAPI"])
    {
    }
"""
BAD_BINDING = """
    def Plane "Floor" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        rel material:binding:physics = </World/Materials/Unobtainium>
    }
"""
TUBE = """
    def Cylinder "Tube" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        double warpdem:wall:thickness = 0.003
        rel material:binding:physics = </World/Materials/Q235>
    }
"""
FOAM = """
    def Material "Foam" (prepend apiSchemas = ["PhysicsMaterialAPI", "WarpDemMaterialAPI"])
    {
        double warpdem:youngsModulus = 1e6
    }
    def Plane "Floor" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        rel material:binding:physics = </World/Foam>
    }
"""
RUBBER = """
    def PhysicsScene "PhysicsScene" (prepend apiSchemas = ["WarpDemSceneAPI"])
    {
        uniform token warpdem:pairCombineMode = "none"
    }
    def Material "Rubber" (prepend apiSchemas = ["PhysicsMaterialAPI", "WarpDemMaterialAPI"])
    {
        float physics:density = 1100
        double warpdem:youngsModulus = 1e7
    }
    def Scope "stalk_rubber" (prepend apiSchemas = ["WarpDemMaterialPairAPI"])
    {
        rel warpdem:pair:materials = [</World/Materials/CottonStalk>, </World/Rubber>]
        float warpdem:pair:staticFriction = 0.8
        float warpdem:pair:rollingFriction = 0.1
    }
    def Plane "Floor" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        rel material:binding:physics = </World/Rubber>
    }
"""
SHEET = """
    def Mesh "Sheet" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        point3f[] points = [(0, 0, 0), (0.1, 0, 0), (0.1, 0.1, 0), (0, 0.1, 0), (0.2, 0, 0)]
        int[] faceVertexCounts = [4, 3]
        int[] faceVertexIndices = [0, 1, 2, 3, 0, 1, 4]
        rel material:binding:physics = </World/Materials/Q235>
    }
"""
S0 = "/World/Stalks/Prototypes/stalk_30mm/s0"
PAIR = "/World/Materials/Pairs/stalk_steel"
BAD_STAGES = {
    "no-binding": (NO_BINDING, None, "/World/Floor.material:binding:physics = <missing>"),
    "unknown-material": (
        BAD_BINDING,
        None,
        "/World/Floor.material:binding:physics = </World/Materials/Unobtainium>",
    ),
    "missing-density": (FOAM, None, "/World/Foam.physics:density = 0.0: must be > 0"),
    "pair-missing-value": (RUBBER, None, "/World/stalk_rubber.warpdem:pair:restitution = <missing>"),
    "negative-radius": (FLOOR, (S0, "radius", "Double", -0.005), f"{S0}.radius = -0.005"),
    "negative-friction": (
        FLOOR,
        (PAIR, "warpdem:pair:staticFriction", "Float", -0.2),
        f"{PAIR}.warpdem:pair:staticFriction = -0.2",
    ),
    "unknown-attribute": (
        FLOOR,
        ("/World/Floor", "warpdem:rolingFriction", "Float", 0.1),
        "warpdem:rolingFriction",
    ),
    "wrong-type": (
        FLOOR + TUBE.replace("double warpdem", "float warpdem"),
        None,
        "/World/Tube.warpdem:wall:thickness = <float value>: must be of type double",
    ),
    "sphere-wall": (FLOOR + BALL, None, "/World/Ball"),
    "degenerate-mesh": (
        FLOOR + SHEET,
        None,
        "/World/Sheet.faceVertexIndices = [0, 1, 4]: face 1 (triangle 2",
    ),
    "empty-factory": (
        FLOOR,
        ("/World/Factory", "warpdem:factory:count", "Int", 0),
        "/World/Factory.warpdem:factory:count = 0",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_STAGES))
def test_bad_stage_names_prim_and_attribute(tmp_path, case):
    """A malformed stage raises InputError naming the file, the prim path and the attribute."""
    body, edit, where = BAD_STAGES[case]
    path = _stage(tmp_path, body + FACTORY, edit=edit)
    with pytest.raises(InputError) as e:
        wu.load_scene(path)
    assert where in str(e.value) and str(path) in str(e.value)


def test_unknown_attribute_suggests_the_right_one(tmp_path):
    """A misspelt warpdem: attribute is refused with the closest schema attribute suggested."""
    path = _stage(tmp_path, FLOOR + FACTORY, edit=("/World/Factory", "warpdem:factory:cont", "Int", 3))
    with pytest.raises(InputError, match="did you mean warpdem:factory:count"):
        wu.load_stage(path)


def test_overrides_and_edited_copy(tmp_path):
    """--set overrides and an edited copy of an asset change the loaded scene (tube radius, lift
    speed, pair friction); bad override names fail clearly."""
    src = _copy_rig("cylinder_lift.usda", tmp_path)
    text = src.read_text().replace("double radius = 0.06", "double radius = 0.07")
    src.write_text(text)
    sets = ["lift.velocity=0,0,0.1", "stalk_steel.staticFriction=0.3", "/World/Factory.seed=9"]
    d = wu.load_stage(src, sets)
    tube = d.walls[1]
    assert tube.radius == 0.07 and d.factories[0].half_extents[0] == 0.07
    assert d.stages[2].velocity == (0, 0, 0.1)
    assert d.pairs[("CottonStalk", "Q235")]["friction"] == 0.3 and d.factories[0].seed == 9
    assert [o["attribute"] for o in d.overrides] == [
        "warpdem:stage:velocity",
        "warpdem:pair:staticFriction",
        "warpdem:factory:seed",
    ]
    assert "0.06" not in str(wu.load_stage(src).walls[1].radius)  # the file itself holds the edit
    for bad, match in (
        ("Nope.count=1", "no prim of that name"),
        ("Factory.zzz=1", "matches no attribute"),
        ("Factory.count=abc", "cannot be parsed"),
        ("Factory.count", "NAME=VALUE"),
    ):
        with pytest.raises(InputError, match=match):
            wu.load_stage(src, [bad])


def test_schema_is_documented():
    """Every warpdem: schema attribute has a type, a fallback and a documentation string."""
    rows = wu.schema_attributes()
    names = {r["name"] for r in rows}
    assert {
        "warpdem:shearModulus",
        "warpdem:factory:count",
        "warpdem:motion:trigger",
        "warpdem:timeStep",
        "warpdem:pair:materials",
        "warpdem:procedure:restEnergyRatio",
        "warpdem:wall:thickness",
    } <= names
    assert all(r["doc"] for r in rows)
    assert (wu.SCHEMA_DIR / "plugInfo.json").is_file() and (wu.SCHEMA_DIR / "generatedSchema.usda").is_file()
    assert Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("WarpDemFactoryAPI") is not None


def test_late_registration_still_loads():
    """Importing warpdem.usd after pxr opened a stage warns, and stages still load and export."""
    import subprocess
    import sys

    code = (
        f"from pxr import Usd; s = Usd.Stage.Open({str(ASSETS / 'plate_draw.usda')!r})\n"
        "import warnings; warnings.simplefilter('always')\n"
        "import warpdem.usd as wu\n"
        f"ls = wu.load_scene({str(ASSETS / 'cylinder_lift.usda')!r}, ['Factory.count=3'])\n"
        "print(ls.scene.body_count, ls.scene.walls[1].radius, ls.description.is_rig)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["3", "0.06", "True"] and "ignores warpdem's schemas" in r.stderr


# -- export -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_run():
    """A few stalk clumps dropped into a tube: 150 steps, a frame every 30."""
    from warpdem.engine import Simulation
    from warpdem.io.frames import FrameRecorder

    ls = wu.load_scene(
        ASSETS / "cylinder_lift.usda",
        [
            "Factory.count=6",
            "CottonStalk.shearModulus=1e7",
            "Factory.height=0.2",
            "Factory.translate=0,0,0.12",
        ],
    )
    sim = Simulation(ls.scene)
    rec = FrameRecorder(sim)
    rec.record()
    sim.run(150 * sim.dt, lambda s, d: rec.record(), 30)
    frames = rec.arrays()
    return ls.scene, sim, frames


def test_frames_usd_export(tmp_path, short_run):
    """write_frames_usd writes a PointInstancer whose positions and orientations at each time code
    are the clumps' template frames of the frame arrays; walls are time-sampled Xforms."""
    scene, sim, frames = short_run
    path = wu.write_frames_usd(
        tmp_path / "frames.usdc",
        frames,
        scene,
        template_quat=sim.model.body_template_quat,
        template_com=sim.model.body_template_com,
    )
    stage = Usd.Stage.Open(str(path))
    pi = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Particles"))
    tcs = pi.GetPositionsAttr().GetTimeSamples()
    assert len(tcs) == len(frames["time"]) == 6
    tf = wu.export.template_frames(frames, scene, sim.model.body_template_quat, sim.model.body_template_com)
    tcps = stage.GetTimeCodesPerSecond()
    for f, t in enumerate(frames["time"]):
        tc = Usd.TimeCode(t * tcps)
        np.testing.assert_allclose(np.asarray(pi.GetPositionsAttr().Get(tc)), tf["position"][f], atol=1e-7)
        np.testing.assert_allclose(
            np.asarray(pi.GetPositionsAttr().Get(tc)), frames["body_pos"][f], atol=1e-6
        )
    # the prototype frame: spheres of the templates placed by the instance transforms = sphere_pos
    last = Usd.TimeCode(frames["time"][-1] * tcps)
    xforms = pi.ComputeInstanceTransformsAtTime(last, last)
    sb = frames["sphere_body"]
    first = np.searchsorted(sb, np.arange(len(frames["body_template"])))
    for b, m in enumerate(xforms):
        c = scene.templates[int(frames["body_template"][b])].offsets[0]
        p = np.array(Gf.Matrix4d(m).Transform(Gf.Vec3d(*c)))
        np.testing.assert_allclose(p, frames["sphere_pos"][-1][first[b]], atol=2e-6)
    assert len(pi.GetProtoIndicesAttr().Get()) == len(frames["body_template"])
    wall = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Walls/cylinder"))
    assert wall.TransformMightBeTimeVarying() or len(frames["time"]) == 1
    back = wu.read_frames_usd(path)
    np.testing.assert_allclose(back["time"], frames["time"], rtol=1e-9)
    np.testing.assert_allclose(back["position"], tf["position"], atol=1e-7)


def test_frames_vtk_export(tmp_path, short_run):
    """write_frames_vtk writes a .pvd index and one .vtp per frame, valid XML with one point per
    sphere and the sphere positions and radii as data."""
    import xml.etree.ElementTree as ET

    from warpdem.io.vtk import read_pvd, read_vtp, write_frames_vtk

    _, _, frames = short_run
    for encoding in ("binary", "ascii"):
        pvd = write_frames_vtk(tmp_path / encoding, frames, encoding=encoding)
        entries = read_pvd(pvd)
        assert len(entries) == len(frames["time"])
        n = frames["sphere_pos"].shape[1]
        for f, (t, vtp) in enumerate(entries):
            assert t == pytest.approx(frames["time"][f])
            piece = ET.parse(vtp).getroot().find("PolyData/Piece")
            assert int(piece.get("NumberOfPoints")) == n == int(piece.get("NumberOfVerts"))
            data = read_vtp(vtp)
            np.testing.assert_allclose(data["Points"], frames["sphere_pos"][f], atol=1e-6)
            np.testing.assert_allclose(data["radius"], frames["sphere_radius"])


# -- the command ------------------------------------------------------------------------------------
def test_simulate_command(tmp_path, capsys):
    """`warpdem simulate assets/cylinder_lift.usda --set ... --json` runs the rig's stage list at a
    tiny configuration (5 pieces, caps cut by --set) and writes frames (npz, USD with time samples
    for every clump, VTK), run.json and the procedure's result.json."""
    from warpdem.cli import main

    out = tmp_path / "run"
    sets = ["Factory.count=5", "CottonStalk.shearModulus=1e7", *SHORT_CYLINDER]
    argv = ["simulate", str(ASSETS / "cylinder_lift.usda"), "--out", str(out), "--device", "cpu", "--json"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in (
        "scene",
        "overrides",
        "seed",
        "device",
        "warpdem_version",
        "dt",
        "rayleigh_time",
        "steps",
        "wall_time_s",
        "final_kinetic_energy",
        "stages",
        "procedure",
    ):
        assert key in summary
    assert summary["bodies"] == 5 and summary["steps"] > 0 and summary["dt"] < summary["rayleigh_time"]
    assert [s["name"] for s in summary["stages"]] == ["fill", "swap", "lift", "final"]
    assert summary["rest_time"] == pytest.approx(0.02, abs=2 * summary["dt"])  # the --set fill cap
    assert summary["procedure"]["stages"][2]["info"]["distance_m"] == pytest.approx(0.002, abs=1e-4)
    assert json.loads((out / "run.json").read_text())["steps"] == summary["steps"]
    assert (out / "frames.npz").is_file() and (out / "vtk" / "particles.pvd").is_file()
    assert json.loads((out / "result.json").read_text())["procedure"] == "rig"
    stage = Usd.Stage.Open(str(out / "frames.usdc"))
    pi = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Particles"))
    tcs = pi.GetPositionsAttr().GetTimeSamples()
    assert len(tcs) == summary["frames"] > 2 and len(pi.GetPositionsAttr().Get(tcs[-1])) == 5
    assert Sdf.Layer.FindOrOpen(str(out / "frames.usdc")) is not None


GATE = """
    def PhysicsScene "PhysicsScene" (prepend apiSchemas = ["WarpDemSceneAPI", "WarpDemProcedureAPI"])
    {
        uniform token warpdem:pairCombineMode = "none"
        double warpdem:procedure:settleMinTime = 0.005
        double warpdem:procedure:settleMaxTime = 0.03
        double warpdem:procedure:afterRestTime = 0.04
        double warpdem:outputInterval = 0.01
    }
    def Xform "Gate" (prepend apiSchemas = ["PhysicsRigidBodyAPI", "WarpDemMotionAPI"])
    {
        bool physics:kinematicEnabled = 1
        vector3f physics:velocity = (0, 0, 0.05)
        uniform token warpdem:motion:trigger = "rest"
        double3 xformOp:translate = (0.15, 0, 0.05)
        uniform token[] xformOpOrder = ["xformOp:translate"]
        def Cube "Plate" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
        {
            double size = 0.1
            rel material:binding:physics = </World/Materials/Q235>
        }
    }
"""


def test_simulate_starts_the_triggered_motion(tmp_path):
    """simulate() on a stage without a stage list whose gate waits for rest (warpdem:motion:trigger)
    settles the fill, then moves the gate at 50 mm/s from the moment of rest."""
    from warpdem.commands.simulate import simulate
    from warpdem.io.frames import load_frames

    scene = _stage(tmp_path, FLOOR + FACTORY + GATE)
    sets = ["Factory.count=4", "CottonStalk.shearModulus=1e7"]
    summary = simulate(scene, sets, out=tmp_path / "r", formats=("npz",))
    f = load_frames(tmp_path / "r")
    k = list(f["wall_names"]).index("Plate")
    t, z = f["time"], f["wall_pos"][:, k, 2]
    expected = 0.05 + 0.05 * np.clip(t - summary["rest_time"], 0.0, None)
    np.testing.assert_allclose(z, expected, atol=1e-6)
    assert z[-1] > 0.05 + 0.0015


def test_simulate_rests_by_the_stage_runners_criterion(tmp_path):
    """The settling of a stage without a stage list is the stage runner's (one rest criterion:
    warpdem.procedures.stages.settle): the rest time simulate() reports is where settle() on the
    same scene, with the PhysicsScene's rest settings, finds the bed at rest (frames every 2.5 ms,
    rest checks every 10 ms: the frames do not count as checks)."""
    from warpdem.commands.simulate import simulate
    from warpdem.engine import Simulation
    from warpdem.procedures.stages import rest_energy_scale, settle
    from warpdem.usd import load_scene

    scene = _stage(tmp_path, FLOOR + FACTORY + GATE)
    sets = [
        "Factory.count=4",
        "CottonStalk.shearModulus=1e7",
        "PhysicsScene.outputInterval=0.0025",
        "PhysicsScene.settleMaxTime=2",
        "PhysicsScene.restEnergyRatio=1e-3",  # at rest after about 0.67 s
        "PhysicsScene.afterRestTime=0.01",
    ]
    summary = simulate(scene, sets, out=tmp_path / "r", formats=("npz",), seed=3)
    loaded = load_scene(scene, sets, seed=3)
    proc = loaded.procedure
    sim = Simulation(loaded.scene, device="cpu")
    threshold = proc.rest_energy_ratio * rest_energy_scale(sim)
    res = settle(
        sim,
        cap=proc.settle_max_time,
        threshold=threshold,
        check_interval=proc.check_interval,
        min_time=proc.settle_min_time,
        consecutive=proc.rest_checks,
        warn=False,
    )
    assert res.converged and summary["at_rest"] and summary["rest_time"] == sim.time < 1.9
    assert summary["frames"] > summary["rest_time"] / 0.0025  # frames were recorded while settling
    assert summary["rest_threshold_per_clump_J"] == threshold


# -- every asset through `warpdem simulate --fidelity smoke` ----------------------------------------
SHORT_CYLINDER = ["fill.cap=0.02", "swap.cap=0.01", "lift.maxDistance=0.002", "final.cap=0.01"]
"""The cylinder rig's stages cut short by --set (which wins over a preset's caps)."""
SHORT_PLATE = ["fill.cap=0.02", "trim.cap=0.01", "draw.maxDistance=0.002", "final.cap=0.01"]
THROW = [  # 60 pieces (at 0.8 kg/s: 3 batches) over the last 0.5 m of the feed, the first 0.25 s (the
    # asset loads, runs and records; the whole machine's feed, throw and landing: tests/test_throwing.py)
    "Feed.count=60",
    "Feed.translate=-0.0645,1.25,0.86",
    "Feed.scale=0.109,0.5,0.2",
    "PhysicsScene.endTime=0.25",
    "PhysicsScene.outputInterval=0.05",
]
SMOKE = PRESETS["smoke"]
SMOKE_RUNS = {  # sets, pieces, stalk shear modulus
    "cylinder_lift.usda": (SHORT_CYLINDER, 200, SMOKE.shear_modulus),  # the smoke preset's 200 pieces and G
    "plate_draw.usda": (SHORT_PLATE, 500, SMOKE.shear_modulus),  # the plate keeps 500 at every preset
    # --set wins over the preset's 200; the stage's warpdem:fidelity:minShearModulus over its 1 MPa
    "throwing_machine.usda": (THROW, 60, 2e8),
}


def _simulate_cli(name: str, out: Path, sets) -> tuple[dict, str]:
    from warpdem.cli import main

    argv = ["simulate", str(ASSETS / name), "--out", str(out), "--fidelity", "smoke", "--formats", "npz,usd"]
    for s in sets:
        argv += ["--set", s]
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return json.loads((out / "run.json").read_text()), buf.getvalue()


@pytest.fixture(scope="module")
def throwing_run(tmp_path_factory):
    """The throwing machine at smoke fidelity: auger and trough as mesh walls, 60 pieces, 0.25 s."""
    out = tmp_path_factory.mktemp("throwing")
    summary, printed = _simulate_cli("throwing_machine.usda", out, THROW)
    return out, summary, printed


@pytest.mark.parametrize("name", sorted(SMOKE_RUNS))
def test_asset_runs_at_smoke_fidelity(name, tmp_path, request):
    """`warpdem simulate ASSET --fidelity smoke` (short times by --set) prints and records what the
    preset changed (the stalk's shear modulus, the piece count) and writes a USD file whose
    PointInstancer has one time sample per frame and one instance per piece."""
    sets, count, g = SMOKE_RUNS[name]
    if name == "throwing_machine.usda":
        out, summary, printed = request.getfixturevalue("throwing_run")
    else:
        out = tmp_path / "run"
        summary, printed = _simulate_cli(name, out, sets)
    assert "fidelity 'smoke'" in printed and f"changed: CottonStalk shear modulus {g:.3g} Pa" in printed
    fid = summary["fidelity"]
    assert fid["name"] == "smoke" and fid["shear_modulus_Pa"] == SMOKE.shear_modulus
    assert f"/World/Materials/CottonStalk.warpdem:shearModulus={g!r}" in fid["overrides"]
    assert (g > SMOKE.shear_modulus) == ("warpdem:fidelity:minShearModulus" in printed)
    assert summary["bodies"] == count and summary["steps"] > 0
    # the preset's fraction of the Rayleigh time
    assert summary["dt"] == pytest.approx(SMOKE.rayleigh_fraction * summary["rayleigh_time"], rel=1e-6)
    stage = Usd.Stage.Open(str(out / "frames.usdc"))
    pi = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Particles"))
    tcs = pi.GetPositionsAttr().GetTimeSamples()
    assert len(tcs) == summary["frames"] >= 3
    assert len(pi.GetPositionsAttr().Get(tcs[-1])) == count == len(pi.GetProtoIndicesAttr().Get())
    assert len(pi.GetOrientationsfAttr().GetTimeSamples()) == len(tcs)


def test_smoke_fidelity_count_for_a_mass_target():
    """At smoke fidelity the throwing machine's 8 kg feed becomes the preset's 200 pieces; at quick
    and paper the stage's 8 kg stays; an explicit --set of the count wins over the preset."""
    from warpdem.usd.fidelity import plan_fidelity

    path = ASSETS / "throwing_machine.usda"
    smoke = plan_fidelity(wu.load_stage(path), "smoke")
    assert "/World/Machine/Feed.warpdem:factory:count=200" in smoke.overrides
    assert any("200 pieces" in line and "8 kg" in line for line in smoke.lines)
    for name in ("quick", "paper"):
        plan = plan_fidelity(wu.load_stage(path), name)
        assert not any("factory:count" in o for o in plan.overrides)
    paper = plan_fidelity(wu.load_stage(path), "paper")
    assert not paper.overrides  # the assets hold the paper's values
    mine = plan_fidelity(wu.load_stage(path, ["Feed.count=7", "CottonStalk.shearModulus=5e7"]), "smoke")
    assert mine.overrides == ["/World/PhysicsScene.warpdem:rayleighFraction=0.25"]  # the preset's step
    assert sum("as --set gives it" in line for line in mine.lines) == 2


def test_edited_asset_copy_changes_the_simulation(tmp_path):
    """An edited copy of cylinder_lift.usda (tube and fill radius 60 -> 50 mm, lift speed 50 -> 100
    mm/s) runs accordingly: no sphere leaves the narrower tube while the original's spheres reach
    beyond 50 mm (before the lift), and the tube rises at the edited speed."""
    from warpdem.commands.simulate import simulate
    from warpdem.io.frames import load_frames

    copy = _copy_rig("cylinder_lift.usda", tmp_path)
    text = copy.read_text()
    for a, b, n in (
        ("double radius = 0.06\n", "double radius = 0.05\n", 2),
        ("double3 warpdem:stage:velocity = (0, 0, 0.05)", "double3 warpdem:stage:velocity = (0, 0, 0.1)", 1),
    ):
        assert text.count(a) == n
        text = text.replace(a, b)
    copy.write_text(text)
    sets = ["Factory.count=40", "fill.cap=0.15", "swap.cap=0.02", "lift.maxDistance=0.01", "final.cap=0.01"]
    reach, slope = {}, {}
    for key, path in (("original", ASSETS / "cylinder_lift.usda"), ("edited", copy)):
        out = tmp_path / key
        summary = simulate(path, sets, out=out, formats=("npz",), fidelity="smoke")
        f = load_frames(out)
        t = f["time"]
        fill = t <= summary["rest_time"] + 1e-9  # before the lift: afterwards pieces run out under the tube
        r = np.hypot(f["sphere_pos"][fill, :, 0], f["sphere_pos"][fill, :, 1]) + f["sphere_radius"]
        reach[key] = float(r.max())
        k = list(f["wall_names"]).index("cylinder")
        lift = summary["procedure"]["stages"][2]
        slope[key] = lift["info"]["distance_m"] / (lift["end_time"] - lift["start_time"])
        np.testing.assert_allclose(f["wall_pos"][fill, k, 2], 0.0, atol=1e-12)
    assert reach["original"] > 0.051 and reach["edited"] < 0.05 + 0.0005  # 10 % of R overlap at most
    assert slope["original"] == pytest.approx(0.05, rel=1e-6)
    assert slope["edited"] == pytest.approx(0.1, rel=1e-6)
