"""The rate-fed factory and the throwing machine: timed releases follow the rate and never place a
piece on an earlier one, infeasible rates are refused naming the highest feasible one, a spinning
wall's speed bound uses its radius about the axis, and the machine runs at smoke fidelity from the
feed to a landing map and three uniformity values."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pxr")

import warpdem.usd as wu  # noqa: E402
from warpdem.assets import asset_path  # noqa: E402
from warpdem.clumps import mass_properties  # noqa: E402
from warpdem.errors import InputError  # noqa: E402
from warpdem.scene import Box, CylinderShell, MeshWall, Motion, Plane  # noqa: E402
from warpdem.usd.factory import clumps_in_box  # noqa: E402

MACHINE = asset_path("throwing_machine.usda")
ASSETS = MACHINE.parent
G = 9.81


def _stage(tmp_path, body: str) -> Path:
    """A stage with the standard materials and stalk templates (referenced) and ``body`` under /World."""
    for name in ("materials.usda", "stalks.usda"):
        if not (tmp_path / name).exists():
            shutil.copy(ASSETS / name, tmp_path / name)
    text = f"""#usda 1.0
(
    metersPerUnit = 1
    upAxis = "Z"
    kilogramsPerUnit = 1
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
    def PhysicsScene "PhysicsScene" (prepend apiSchemas = ["WarpDemSceneAPI"])
    {{
        double warpdem:endTime = 0.5
    }}
{body}
}}
"""
    path = tmp_path / f"s{len(list(tmp_path.glob('s*.usda')))}.usda"
    path.write_text(text)
    return path


def _factory(count=40, rate=0.05, velocity="(0, 0, -1)", size=0.2, start=0.0, z=1.0, extra="") -> str:
    return f"""
    def Cube "Factory" (prepend apiSchemas = ["WarpDemFactoryAPI", "MaterialBindingAPI"])
    {{
        double size = {size}
        double3 xformOp:translate = (0, 0, {z})
        uniform token[] xformOpOrder = ["xformOp:translate"]
        int warpdem:factory:count = {count}
        double warpdem:factory:rate = {rate}
        double warpdem:factory:startTime = {start}
        vector3f warpdem:factory:velocity = {velocity}
        rel warpdem:factory:templates = [
            </World/Stalks/Prototypes/stalk_30mm>, </World/Stalks/Prototypes/stalk_50mm>]
        rel material:binding:physics = </World/Materials/CottonStalk>
{extra}
    }}
"""


def _sphere_centres(scene, k: int, shift=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    tpl = scene.templates[int(scene.body_template[k])]
    c = Rotation.from_quat(scene.body_orientation[k]).apply(np.array(tpl.offsets)) + scene.body_position[k]
    c = c + np.asarray(shift)
    return c, np.asarray(tpl.radii)


def _min_gap_at_releases(scene) -> float:
    """Smallest sphere-sphere gap [m] between a piece at its release and every piece released
    before it, those flying freely (their velocity and gravity) since their own release."""
    rt = scene.body_release_time
    vel, g = scene.body_velocity, np.asarray(scene.gravity)
    worst = math.inf
    for t in np.unique(rt):
        new = np.flatnonzero(rt == t)
        old = np.flatnonzero(rt < t)
        a = [_sphere_centres(scene, k) for k in new]
        for j in old:
            s = t - rt[j]
            cj, rj = _sphere_centres(scene, j, vel[j] * s + 0.5 * g * s * s)
            for ci, ri in a:
                d = np.linalg.norm(ci[:, None] - cj[None], axis=2) - ri[:, None] - rj[None]
                worst = min(worst, float(d.min()))
    return worst


# -- timed release ---------------------------------------------------------------------------------
def test_timed_release_follows_the_rate(tmp_path):
    """A rate-fed box factory: the released mass follows the rate to within one batch, batches are
    the region's clear time apart (the analytic free fall through its 0.2 m height at 1 m/s down),
    and no piece is placed on an earlier one at its release."""
    rate = 0.05
    ls = wu.load_scene(_stage(tmp_path, _factory(count=40, rate=rate)))
    scene, (sched,) = ls.scene, ls.releases
    rt = scene.body_release_time
    assert scene.body_count == sched.count == 40 and len(sched.times) > 3
    clear = (-1.0 + math.sqrt(1.0 + 2 * G * 0.2)) / G  # 1 t + g t^2 / 2 = 0.2 m
    assert sched.clear_time == pytest.approx(clear, rel=1e-6)
    assert np.all(np.diff(sched.times) >= clear * 1.01)
    np.testing.assert_array_equal(np.unique(rt), sched.times)
    np.testing.assert_array_equal([np.sum(rt == t) for t in sched.times], sched.counts)
    masses = np.array(
        [mass_properties(scene.templates[int(k)], 1170.0).mass for k in scene.body_template]
    )  # CottonStalk's density
    np.testing.assert_allclose([masses[rt == t].sum() for t in sched.times], sched.masses, rtol=1e-9)
    m_mean = sched.mean_piece_mass
    assert m_mean == pytest.approx(0.5 * masses.min() + 0.5 * masses.max(), rel=1e-9)  # two lengths, 50/50
    # count released by each batch (inclusive) vs the pieces due by then at rate / mean mass
    due = (sched.times - sched.start_time) * rate / m_mean
    released = np.cumsum(sched.counts)
    assert np.all(released >= due) and np.all(released - due <= np.max(sched.counts) + 1e-9)
    span = sched.times[-1] - sched.times[0]
    assert span == pytest.approx((40 - np.max(sched.counts[-1:])) * m_mean / rate, abs=sched.interval)
    assert _min_gap_at_releases(scene) >= -1e-9
    # positions inside the region, pieces parked until their release
    z = scene.body_position[:, 2]
    assert np.all((z > 0.9) & (z < 1.1))
    d = sched.to_dict()
    assert d["pieces"] == 40 and len(d["batches"]) == len(sched.times)
    assert any("timed release at 0.05 kg/s" in n for n in ls.notes)
    assert any(n.startswith("/World/Factory: release schedule") for n in ls.notes)


def test_timed_release_in_a_moving_region(tmp_path):
    """Under a prim moving at 2 m/s, each batch is placed where the region is at its release; the
    clear time is that of the velocity relative to the region (the region's own speed does not
    carry the pieces out of it)."""
    body = (
        """
    def Xform "Cart" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
    {
        bool physics:kinematicEnabled = 1
        vector3f physics:velocity = (2, 0, 0)
"""
        + _factory(count=30, rate=0.05, velocity="(2, 0, -1)")
        + """
    }
"""
    )
    ls = wu.load_scene(_stage(tmp_path, body))
    (sched,) = ls.releases
    clear = (-1.0 + math.sqrt(1.0 + 2 * G * 0.2)) / G
    assert sched.clear_time == pytest.approx(clear, rel=1e-6)
    rt, x = ls.scene.body_release_time, ls.scene.body_position[:, 0]
    for t in sched.times:
        sel = rt == t
        assert np.all(np.abs(x[sel] - 2.0 * t) <= 0.1 + 1e-9)  # inside the region, moved with it
    assert sched.times[-1] > 0.5 and _min_gap_at_releases(ls.scene) >= -1e-9


def test_rate_zero_is_all_at_once_as_before(tmp_path):
    """rate = 0 keeps the old placement (one batch, the factory's own seed) at t = 0; a start time
    > 0 releases that one batch then."""
    from warpdem.usd.factory import _seed

    ls = wu.load_scene(_stage(tmp_path, _factory(count=12, rate=0)))
    assert np.all(ls.scene.body_release_time == 0.0) and len(ls.releases[0].times) == 1
    (f,) = ls.description.factories
    local = [ls.scene.templates[t] for t in f.templates]
    seed = _seed(ls.scene.seed, f.seed)
    kinds, pos, _ = clumps_in_box(local, 12, f.half_extents, seed=seed, weights=f.weights)
    np.testing.assert_allclose(ls.scene.body_position, pos + np.asarray(f.position), atol=1e-12)
    later = wu.load_scene(_stage(tmp_path, _factory(count=12, rate=0, start=0.3)))
    assert np.all(later.scene.body_release_time == 0.3)


def test_infeasible_rate_is_refused_with_the_highest_feasible_rate(tmp_path):
    """A rate needing more pieces per clear time than the region takes is refused naming prim,
    attribute, value and the highest feasible rate; a rate below that one loads."""
    with pytest.raises(InputError) as e:
        wu.load_scene(_stage(tmp_path, _factory(count=150, rate=50.0, size=0.1)))
    msg = str(e.value)
    assert "/World/Factory.warpdem:factory:rate = 50.0 is not allowed" in msg
    best = float(msg.split("the highest feasible rate is about ")[1].split(" kg/s")[0])
    assert 0 < best < 50
    ls = wu.load_scene(_stage(tmp_path, _factory(count=150, rate=0.8 * best, size=0.1)))
    assert ls.scene.body_count == 150 and _min_gap_at_releases(ls.scene) >= -1e-9


def test_timed_release_refusals(tmp_path):
    """Pieces that never leave the region (no velocity, no gravity) and a rotating region are
    refused for a timed release, naming the prim and attribute."""
    still = _stage(tmp_path, _factory(velocity="(0, 0, 0)"))
    with pytest.raises(InputError, match=r"/World/Factory\.warpdem:factory:rate = 0\.05.*never leave"):
        wu.load_scene(still, ["PhysicsScene.gravityMagnitude=0"])
    body = (
        """
    def Xform "Drum" (prepend apiSchemas = ["PhysicsRigidBodyAPI"])
    {
        bool physics:kinematicEnabled = 1
        vector3f physics:angularVelocity = (0, 0, 90)
"""
        + _factory()
        + """
    }
"""
    )
    with pytest.raises(InputError, match=r"/World/Drum/Factory\.warpdem:factory:rate = 0\.05 kg/s.*rotate"):
        wu.load_scene(_stage(tmp_path, body))


def test_parked_pieces_wait_for_their_release(tmp_path):
    """In the engine, a rate-fed factory's pieces stay where they were placed until their batch's
    release time, then fall (checked on the frames of a short run)."""
    from warpdem.io.frames import load_frames
    from warpdem.procedures.simulate import simulate

    path = _stage(tmp_path, _factory(count=20, rate=0.04, z=0.5))
    summary = simulate(
        path,
        ["CottonStalk.shearModulus=1e7", "PhysicsScene.outputInterval=0.02"],
        out=tmp_path / "run",
        formats=("npz",),
    )
    f = load_frames(tmp_path / "run")
    rt = wu.load_scene(path, ["CottonStalk.shearModulus=1e7"]).scene.body_release_time
    z0 = f["body_pos"][0, :, 2]
    moved = np.abs(f["body_pos"][:, :, 2] - z0) > 1e-9
    t = f["time"][:, None]
    assert not np.any(moved & (t < rt[None] - 1e-9))  # nobody moves before its release
    late = (t > rt[None] + 0.05) & (t <= rt[None] + 0.2)
    assert np.all(moved[late])  # ... and everybody falls after it
    assert len(np.unique(rt)) > 2 and summary["bodies"] == 20
    assert any("release schedule" in n for n in summary["notes"])


# -- fidelity ---------------------------------------------------------------------------------------
def test_smoke_scales_the_rate_with_the_count():
    """At smoke the machine's 8 kg at 0.8 kg/s become fewer pieces fed over the same 10 s: the
    rate scales with the count, and the plan says so."""
    from warpdem.usd.fidelity import plan_fidelity

    desc = wu.load_stage(MACHINE)
    (f,) = desc.factories
    assert (f.mass, f.rate) == (8.0, 0.8)
    plan = plan_fidelity(desc, "smoke")
    cap = next(c["new_pieces"] for c in plan.changes if c["attribute"] == "warpdem:factory:count")
    n = next(c["old_pieces"] for c in plan.changes if c["attribute"] == "warpdem:factory:count")
    rate = next(c["new_rate_kg_s"] for c in plan.changes if c["attribute"] == "warpdem:factory:rate")
    assert rate == pytest.approx(0.8 * cap / n, rel=1e-12)
    assert any("changed: /World/Machine/Feed rate" in line for line in plan.lines)
    ls = wu.load_scene(MACHINE, plan.overrides)
    (sched,) = ls.releases
    assert sched.count == cap and 9.0 < sched.end_time <= 10.0  # the feed still lasts ~10 s
    mine = plan_fidelity(wu.load_stage(MACHINE, ["Feed.rate=0.3"]), "smoke")
    assert any("kept: /World/Machine/Feed rate 0.3 kg/s as --set gives it" in line for line in mine.lines)


# -- wall speed of a spinning mesh ---------------------------------------------------------------------
def test_spin_radius_is_the_radius_about_the_axis():
    """The auger flight spins about its axis: its lever arm is its outer radius (0.125 m), not its
    2.2 m length; boxes and tubes give the farthest corner/rim from the axis; still walls 0."""
    desc = wu.load_stage(MACHINE)
    flight = next(w for w in desc.walls if w.name == "Flight")
    assert flight.size() == pytest.approx(2.2, rel=1e-3)
    assert flight.spin_radius() == pytest.approx(0.125, rel=1e-4)
    trough = next(w for w in desc.walls if w.name == "Trough")
    assert trough.spin_radius() == 0.0  # it only travels
    spin = Motion.constant(angular_speed=3.0, axis=(0, 0, 1))
    box = Box("steel", half_extents=(0.3, 0.1, 2.0), motion=spin)
    assert box.spin_radius() == pytest.approx(math.hypot(0.3, 0.1), rel=1e-12)
    tilted = Box(
        "steel",
        half_extents=(0.3, 0.1, 2.0),
        orientation=(math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)),
        motion=spin,
    )  # its long side now along -y
    assert tilted.spin_radius() == pytest.approx(math.hypot(0.3, 2.0), rel=1e-12)
    tube = CylinderShell("steel", radius=0.06, thickness=0.003, height=0.24, motion=spin)
    assert tube.spin_radius() == pytest.approx(0.063, rel=1e-3)
    tri = MeshWall("steel", vertices=[[1, 0, 0], [0, 2, 0], [0, 0, 5]], triangles=[[0, 1, 2]], motion=spin)
    assert tri.spin_radius() == pytest.approx(2.0)
    assert Plane("steel", motion=spin).spin_radius() == 0.0  # unbounded: its size() (0)


def test_expected_wall_speed_of_the_spinning_flight():
    """The time-step check's fastest wall speed for the machine is the fastest tip speed on the shaft
    plus the travel (the thrower's paddles, 0.22 m x 1000 r/min = 23.0 m/s, + 2.2 m/s; the flight's
    rim runs at 13.1 m/s), not 1000 r/min x the flight's 2.2 m length (230 m/s)."""
    from warpdem.engine.builder import _expected_speed

    ls = wu.load_scene(MACHINE, ["Feed.count=5", "CottonStalk.shearModulus=1e7"])
    v = _expected_speed(ls.scene, ls.scene.body_position)
    omega = 1000 * 2 * math.pi / 60
    assert v == pytest.approx(0.22 * omega + 8 / 3.6, rel=1e-3)  # the paddles' outer corner (0.22 m)


# -- the machine at smoke fidelity ------------------------------------------------------------------
FAST = [  # 60 pieces fed over the first 2 s of travel (30 pieces/s, 1.5x smoke's 200 in 10 s),
    # 3.5 s in all: released, conveyed, thrown out of the outlet, landed
    "Feed.count=60",
    f"Feed.rate={0.8 * 60 / 2549 * 10 / 2!r}",
    "PhysicsScene.endTime=3.5",
    "PhysicsScene.outputInterval=0.05",
]


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    from warpdem.procedures.simulate import simulate

    out = tmp_path_factory.mktemp("throw_fast")
    summary = simulate(MACHINE, FAST, out=out, formats=("npz",), fidelity="smoke")
    return out, summary


@pytest.mark.slow  # the whole machine, 3.5 s simulated: ~200 s; smoke versions: test_usd's asset
# run at smoke (0.25 s), this module's feed and release checks, test_uniformity on landings
def test_machine_fast_feeds_throws_and_lands(fast_run):
    """CI-size machine run (the whole machine, 60 pieces, 3.5 s): pieces stay parked until their
    batch's release, pass through the auger and leave at its outlet end (they land beyond y = 2.2 m,
    the auger's end, not under the feed), most have landed by the end, and the run records its
    release schedule."""
    from warpdem.io.frames import load_frames
    from warpdem.measure.uniformity import landings_from_run

    out, summary = fast_run
    assert summary["bodies"] == 60
    assert any("/World/Machine/Feed: timed release" in n for n in summary["notes"])
    sched = next(n for n in summary["notes"] if "release schedule" in n)
    times = [float(b.split(" x ")[0]) for b in sched.split(": ", 2)[2].split(", ")]
    assert times[0] == 0.0 and 1.5 < times[-1] < 2.0 and np.all(np.diff(times) > 0.17)
    import json

    recorded = json.loads((out / "run.json").read_text())["releases"]  # the structured schedule too
    assert len(recorded) == 1 and recorded[0]["pieces"] == 60 and recorded[0]["factory"].endswith("Feed")
    f = load_frames(out)
    pos, t = f["body_pos"], f["time"]
    ls = wu.load_scene(MACHINE, summary["fidelity"]["overrides"] + FAST)
    rt = ls.scene.body_release_time
    np.testing.assert_allclose(np.unique(rt), times, rtol=1e-3)
    parked = t[:, None] < rt[None] - 1e-9
    moved = np.linalg.norm(pos - pos[0][None], axis=2) > 1e-9
    assert parked.any() and not np.any(moved & parked)
    land = landings_from_run(out)
    assert land.landed.sum() >= 0.6 * 60
    y = land.position[land.landed, 1]
    assert np.mean(y > 2.2) >= 0.9  # thrown out past the auger's end
    x = land.position[land.landed, 0]
    assert np.ptp(x) > 2.0  # spread along the travel (the machine moves 2.2 m/s)


@pytest.mark.slow  # the whole machine, 3.5 s simulated: ~200 s; smoke versions: test_usd's asset
# run at smoke (0.25 s), this module's feed and release checks, test_uniformity on landings
def test_machine_fast_landing_map_and_uniformity(fast_run, tmp_path):
    """The landing of the CI-size run gives a map and three Y values (Eqs. 5-6) on points laid over
    its short landed strip; with ~40 landed pieces a point holds about 10, so Y is bounded by the
    counting noise (random floor): Y is only required to lie in (0, 100) where that floor is above
    50 %, and to be at most 100 always."""
    from warpdem.measure.uniformity import landing_map, landings_from_run, uniformity_from_run

    out, _ = fast_run
    land = landings_from_run(out)
    x = land.position[land.landed, 0]
    lo, hi = np.quantile(x, [0.025, 0.975])
    res = uniformity_from_run(
        out, centres=lo + (hi - lo) * np.arange(1, 4) / 4, point_length=0.25 * (hi - lo), outlet=2.2
    )
    assert len(res.points) == 3 and all(np.isfinite(res.points)) and max(res.points) <= 100
    assert np.all(res.cell_count.sum(axis=1) > 0) and res.n_landed == land.landed.sum()
    for y, floor in zip(res.points, res.random_floor_pct):
        if floor > 50:
            assert 0 < y < 100
    png = landing_map(res, tmp_path / "landing.png")
    assert png.stat().st_size > 1000


@pytest.mark.slow
def test_machine_smoke_full_uniformity(tmp_path):
    """The whole smoke run (the preset's 200 pieces fed over 10 s, 13 s simulated: 1.28 M steps of
    1388 spheres, 1351 CPU s measured 2026-12-18, 79 min wall on 2 cores shared at load 8-12)
    through warpdem.procedures.throwing: no jam, every piece lands, a map and result.json with three
    Y values, each in (0, 100) %: the paddle thrower and its spout throw the pieces sideways, a
    median 2.6 m past the outlet (measured then: Y 22.8, 10.5, 25.6 %, 198 of 200 landed; an earlier
    engine gave 23.2, 29.6, 26.6 %; with the bare auger outlet before the thrower the pieces
    dribbled out at ~3.4 m/s, a 1.65 m median throw, and Y was 16, -38, -23 %)."""
    from warpdem.procedures.throwing import run_throwing

    r = run_throwing(fidelity="smoke", out_dir=tmp_path / "run")
    assert r["bodies"] == 200 and r["landed"] >= 190
    (rel,) = r["release"]
    assert 9.0 < rel["batches"][-1][0] <= 10.0
    assert Path(r["picture"]).stat().st_size > 1000
    assert json.loads((tmp_path / "run" / "result.json").read_text())["uniformity_pct"] == r["uniformity_pct"]
    ys = r["uniformity_pct"]
    assert len(ys) == 3 and all(np.isfinite(ys))
    assert all(0 < y < 100 for y in ys), f"smoke uniformity outside (0, 100) %: {np.round(ys, 1).tolist()}"
    assert r["uniformity"]["throw_distance_m"]["percentiles"]["p50"] > 2.0  # thrown, not dribbled


# -- the impeller's clearances ---------------------------------------------------------------------
def _world_points(w) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(w.orientation).apply(np.asarray(w.vertices)) + np.asarray(w.position)


def _min_distance_to_sweep(w, radius: float, y0: float, y1: float, axis_z: float, step=0.004) -> float:
    """Smallest distance [m] from a fixed wall (a mesh's triangles or a box's faces, sampled every
    ``step``) to the solid swept by a part turning about the auger's axis: r <= radius, y0 <= y <= y1."""
    if w.kind == "mesh":
        v, tri = _world_points(w), np.asarray(w.triangles)
        faces = [v[t] for t in tri]
    else:  # a box: its 6 faces as triangle pairs
        from itertools import product

        from scipy.spatial.transform import Rotation

        h = np.asarray(w.half_extents)
        c = np.array(list(product((-1, 1), repeat=3)), dtype=float) * h
        c = Rotation.from_quat(w.orientation).apply(c) + np.asarray(w.position)
        quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
        faces = [c[[q[0], q[1], q[2]]] for q in quads] + [c[[q[0], q[2], q[3]]] for q in quads]
    best = math.inf
    for a, b, c in faces:
        n = max(
            1, int(math.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)) / step))
        )
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, s = i[keep] / n, j[keep] / n
        p = a + u[:, None] * (b - a) + s[:, None] * (c - a)
        dr = np.maximum(np.hypot(p[:, 0], p[:, 2] - axis_z) - radius, 0.0)
        dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
        best = min(best, float(np.hypot(dr, dy).min()))
    return best


def test_the_machine_is_the_packaged_asset():
    """The procedure's machine is warpdem.assets' file (the checkout's assets/ in a development
    install, the installed copy otherwise: tests/test_install.py); a name that is not an asset is
    refused naming the ones there are."""
    from warpdem.procedures.throwing import THROWING_ASSET

    assert THROWING_ASSET == MACHINE and MACHINE.is_file()
    with pytest.raises(InputError, match=r"no 'throwing.usda'.*throwing_machine\.usda"):
        asset_path("throwing.usda")


def test_impeller_is_clear_of_every_fixed_part():
    """The outlet's design rule, checked on the asset's geometry: no fixed part (housing, chute, lid,
    spout) comes within 60 mm of the paddles' sweep (more than the longest 50 mm piece), so a paddle
    can strike a piece but never pinch it against an edge; the chute's lid stays 60 mm above the
    flight's rim; the paddles turn with the flight (one kinematic body, the auger's 1000 r/min)."""
    ls = wu.load_scene(MACHINE, ["Feed.count=5"])
    walls = {w.name: w for w in ls.scene.walls}
    paddles, flight = walls["Paddles"], walls["Flight"]
    assert float(paddles.motion.angle.rate(1.0)) == pytest.approx(float(flight.motion.angle.rate(1.0)))
    pv = _world_points(paddles)
    axis_z = 0.6
    rp = float(np.hypot(pv[:, 0], pv[:, 2] - axis_z).max())
    y0, y1 = float(pv[:, 1].min()), float(pv[:, 1].max())
    assert rp == pytest.approx(0.22, abs=0.01) and y0 > 2.2
    fixed = [w for w in ls.scene.walls if w.motion.angle is None and w.kind in ("mesh", "box")]
    assert {"Trough", "Lid", "Apron", "DuctFront", "DuctRear", "Skirt", "Hood"} <= {w.name for w in fixed}
    gaps = {w.name: _min_distance_to_sweep(w, rp, y0, y1, axis_z) for w in fixed}
    assert min(gaps.values()) >= 0.06, {k: round(v, 4) for k, v in gaps.items()}
    fv = _world_points(flight)
    lid = _min_distance_to_sweep(walls["Lid"], 0.125, float(fv[:, 1].min()), float(fv[:, 1].max()), axis_z)
    assert lid >= 0.06
