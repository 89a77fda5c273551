"""USD is the rig: the angle tests' assets are what the procedures run.

- ``assets/cylinder_lift.usda`` and ``assets/plate_draw.usda`` are exactly what
  ``python -m warpdem.procedures.assets`` writes from :class:`CylinderRig` and :class:`PlateRig`, and
  read back into the same dataclasses;
- the same seed through the USD rig (``warpdem simulate``'s route: the file's own materials) and
  through the procedure (:func:`run_cylinder_lift`, :func:`run_plate_draw`: the paper's parameters)
  gives the same frames and angles bit for bit, and the procedures give what they gave before the
  rig moved into the asset (digests recorded with the Python rigs);
- an edited copy of the asset (tube radius 60 -> 50 mm) is a different run: another cache key and
  another result;
- a user's own rig, USD only, in a temporary folder, is a test of a model specification
  (``[tests.my_lift] scene = "my_rig.usda"``), and ``warpdem compare`` runs on measurements made
  from it.

Cheap: 60-150 pieces at the smoke preset with short caps (a few CPU seconds per run).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import beads_rig

pytest.importorskip("pxr")

from warpdem.assets import asset_path  # noqa: E402
from warpdem.fidelity import PRESETS  # noqa: E402
from warpdem.procedures import CylinderRig, PlateRig, run_cylinder_lift, run_plate_draw  # noqa: E402

ASSETS = Path(__file__).resolve().parents[1] / "assets"
TINY = PRESETS["smoke"].with_(
    name="tiny", clump_count=60, plate_clump_count=150, fill_cap=0.4, swap_cap=0.2, final_cap=0.3
)
"""60 pieces in the cylinder, 150 in the box, short caps: a few CPU seconds a run, still a pile."""
PROCEDURES = {"cylinder_lift": (run_cylinder_lift, 3), "plate_draw": (run_plate_draw, 4)}

RECORDED = {
    "cylinder_lift": "fb2454167614edd133097b51aa68c9fd",
    "plate_draw": "11d727d8206977f407cd906f041341ad",
}
"""md5 of frames.npz's arrays of :data:`TINY` runs (seeds 3 and 4) made by the procedures when their
rigs were Python code (before this file's assets were their rigs): the refactoring left the physics
as it was. Recorded on znver1, the same on znver5 (the processors of ``tests/test_bit_identical.py``,
skipped elsewhere, as there)."""
RECORDED_ANGLES = {
    "znver1": {"cylinder_lift": 35.622300175699884, "plate_draw": 14.410711267221869},
    "znver5": {"cylinder_lift": 35.6223001834659, "plate_draw": 14.410711003823613},
}
"""The angles [deg] measured on those frames, per processor (LLVM's name): the same frames measure
the same to 8 digits on both, not to the last bit (the image fit's floating point is the host's)."""


def _frames_md5(path: Path, skip=()) -> str:
    f = np.load(path)
    h = hashlib.md5()
    for k in sorted(f.files):
        if k in skip:
            continue
        h.update(k.encode())
        h.update(np.ascontiguousarray(f[k]).tobytes())
    return h.hexdigest()


def _copy_assets(tmp: Path, name: str) -> Path:
    for f in ("materials.usda", "stalks.usda", name):
        shutil.copy(ASSETS / f, tmp / f)
    return tmp / name


# -- the asset is the dataclass ---------------------------------------------------------------------
def test_assets_are_the_rig_dataclasses(tmp_path):
    """The packaged rigs are byte for byte what the generator writes from the dataclasses' defaults,
    and read back into those dataclasses exactly."""
    import warpdem.usd as wu
    from warpdem.procedures.assets import main

    for f in ("materials.usda", "stalks.usda"):
        shutil.copy(ASSETS / f, tmp_path / f)
    assert main([str(tmp_path)]) == 0
    for name, cls in (("cylinder_lift.usda", CylinderRig), ("plate_draw.usda", PlateRig)):
        assert (tmp_path / name).read_text() == (ASSETS / name).read_text(), (
            f"assets/{name} differs from its dataclass: run `python -m warpdem.procedures.assets assets`"
        )
        assert cls.from_description(wu.load_stage(ASSETS / name)) == cls()
    edited = CylinderRig(radius=0.05, lift_speed=0.1, pieces=80, window=(0.25, 0.75))
    from warpdem.usd.rig_assets import write_cylinder_lift

    path = write_cylinder_lift(tmp_path / "edited.usda", edited)
    assert CylinderRig.from_description(wu.load_stage(path)) == edited


# -- the same run by both routes, and as before -----------------------------------------------------
@pytest.fixture(scope="module", params=sorted(PROCEDURES))
def both_routes(request, tmp_path_factory):
    """One :data:`TINY` run of a rig through its procedure and through ``warpdem simulate``."""
    from warpdem.procedures.simulate import simulate

    name = request.param
    proc, seed = PROCEDURES[name]
    root = tmp_path_factory.mktemp(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        by_procedure = proc(None, TINY, seed, root / "procedure")
        by_usd = simulate(
            asset_path(f"{name}.usda"), out=root / "usd", fidelity=TINY, seed=seed, formats=("npz",)
        )
    return name, root, by_procedure, by_usd


def test_usd_rig_and_procedure_give_the_same_run_bit_for_bit(both_routes):
    """The USD route (the file's materials CottonStalk/Q235, ``warpdem simulate``) and the procedure
    (the paper's stalk/steel from its parameters at Table 2's centre) run the same stages to the same
    frames, bit for bit, and measure the same angles."""
    name, root, proc, usd = both_routes
    skip = ("wall_names", "body_template_quat", "body_template_com")  # the latter: simulate's extras
    assert _frames_md5(root / "procedure" / "frames.npz", skip) == _frames_md5(
        root / "usd" / "frames.npz", skip
    )
    rec = usd["procedure"]
    assert rec["angle_deg"] == proc.angle_deg and rec["heightmap_angle_deg"] == proc.heightmap_angle_deg
    assert [s["end_time"] for s in rec["stages"]] == [s.end_time for s in proc.stages]
    assert rec["counts"] == proc.record["counts"] and rec["rig"] == proc.record["rig"]
    assert rec["scene"]["digest"] == proc.record["scene"]["digest"]
    assert usd["fidelity"]["name"] == "tiny" and usd["bodies"] == proc.clump_count


def test_procedures_give_what_they_gave_before_the_rig_was_usd(both_routes):
    """The procedures' runs are those of the Python rigs before (:data:`RECORDED`)."""
    from test_bit_identical import _skip_reason

    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    from test_bit_identical import _host_cpu

    name, root, proc, _ = both_routes
    assert _frames_md5(root / "procedure" / "frames.npz") == RECORDED[name]
    angles = RECORDED_ANGLES.get(_host_cpu())
    if angles is None:
        pytest.skip(f"angles recorded on {sorted(RECORDED_ANGLES)}; this processor is {_host_cpu()}")
    assert proc.angle_deg == angles[name]


# -- an edited asset is another run -----------------------------------------------------------------
def test_edited_radius_changes_the_cache_key_and_the_result(tmp_path):
    """A copy of cylinder_lift.usda with the tube (and its fill column) at 50 mm instead of 60 mm:
    its run (``scene`` in the params: the path and the content digest of the file and the layers it
    references) has another cache key than the packaged rig's and another result (run through
    :func:`warpdem.run.run_all` at smoke, 200 pieces); a second call takes both from the cache; a
    copy edited after its run was specified is refused rather than run under the old key."""
    from warpdem.errors import InputError
    from warpdem.procedures.cylinder_lift import run_for_runner
    from warpdem.procedures.rig import scene_param
    from warpdem.run import RunSpec, run_all

    proc = "warpdem.procedures.cylinder_lift:run_for_runner"
    copy = _copy_assets(tmp_path, "cylinder_lift.usda")
    before = scene_param(copy)
    text = copy.read_text()
    assert text.count("double radius = 0.06\n") == 2  # the tube and the fill column
    copy.write_text(text.replace("double radius = 0.06\n", "double radius = 0.05\n"))
    packaged = RunSpec(
        proc, params={"scene": scene_param(asset_path("cylinder_lift.usda"))}, seed=3, fidelity="smoke"
    )
    edited = RunSpec(proc, params={"scene": scene_param(copy)}, seed=3, fidelity="smoke")
    assert packaged.key() != edited.key() and before[1] != edited.params["scene"][1]
    assert RunSpec(proc, params={"scene": before}, seed=3, fidelity="smoke").key() != edited.key()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        records = run_all([packaged, edited], tmp_path / "cache", executor="serial", progress=False)
        again = run_all([packaged, edited], tmp_path / "cache", executor="serial", progress=False)
    a, b = (r.result for r in records)
    assert all(r.status == "done" for r in records) and all(r.cached for r in again)
    assert a["rig"]["radius"] == 0.06 and b["rig"]["radius"] == 0.05
    assert a["angle_deg"] != b["angle_deg"] and a["counts"]["clumps"] == b["counts"]["clumps"] == 200
    assert b["scene"]["digest"] == edited.params["scene"][1] and b["scene"]["path"] == str(copy.resolve())
    with pytest.raises(InputError, match="content changed since the run was specified"):
        run_for_runner({"scene": before}, "smoke", 3, None, "cpu")


# -- a user's own rig, USD only, as a test of a model specification ---------------------------------
def my_rig_usda(final_min_time: float | None = None) -> str:
    """A user's rig as USD only (:func:`helpers.beads_rig`): glass beads (one 8 mm sphere, not the
    stalks), a 60 mm tube (not 120), lifted at 80 mm/s (not 50), its own materials and pairs, stages
    and measurement; ``final_min_time`` [s]: the final stage's ``warpdem:stage:minTime`` (None:
    none)."""
    min_time = "" if final_min_time is None else f"double warpdem:stage:minTime = {final_min_time!r}"
    prims = """
    def Plane "platform" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        uniform token axis = "Z"
        rel material:binding:physics = </World/Materials/Steel>
    }

    def Cylinder "tube" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI", "WarpDemWallAPI"])
    {
        uniform token axis = "Z"
        double radius = 0.03
        double height = 0.1
        double warpdem:wall:thickness = 0.002
        double3 xformOp:translate = (0, 0, 0.05)
        uniform token[] xformOpOrder = ["xformOp:translate"]
        rel material:binding:physics = </World/Materials/Steel>
    }

    def Cylinder "Fill" (prepend apiSchemas = ["WarpDemFactoryAPI", "MaterialBindingAPI"])
    {
        uniform token axis = "Z"
        double radius = 0.03
        double height = 0.001
        double3 xformOp:translate = (0, 0, 0.001)
        uniform token[] xformOpOrder = ["xformOp:translate"]
        uniform token purpose = "guide"
        int warpdem:factory:count = 250
        uniform token warpdem:factory:fill = "column"
        rel warpdem:factory:templates = </World/Beads/Prototypes/bead>
        rel material:binding:physics = </World/Materials/Beads>
    }

    def Scope "Procedure"
    {
        def Scope "fill" (prepend apiSchemas = ["WarpDemStageAPI"])
        {
            uniform token warpdem:stage:kind = "fill"
            rel warpdem:stage:walls = </World/tube>
            double warpdem:stage:wallMargin = 0.02
            double warpdem:stage:cap = 1
        }
        def Scope "cut" (prepend apiSchemas = ["WarpDemStageAPI"])
        {
            uniform token warpdem:stage:kind = "swap"
            rel warpdem:stage:walls = </World/tube>
            double warpdem:stage:cap = 0.3
            bool warpdem:stage:warnAtCap = 0
        }
        def Scope "lift" (prepend apiSchemas = ["WarpDemStageAPI"])
        {
            uniform token warpdem:stage:kind = "move"
            rel warpdem:stage:walls = </World/tube>
            double3 warpdem:stage:velocity = (0, 0, 0.08)
            uniform token warpdem:stage:until = "clear"
            double warpdem:stage:maxDistance = 0.12
        }
        def Scope "final" (prepend apiSchemas = ["WarpDemStageAPI"])
        {
            uniform token warpdem:stage:kind = "final"
            double warpdem:stage:cap = 1
            MIN_TIME
        }
    }

    def Scope "Measurement" (prepend apiSchemas = ["WarpDemMeasurementAPI"])
    {
        uniform token warpdem:measure:instrument = "pileSilhouettes"
        rel warpdem:measure:walls = </World/tube>
        double warpdem:measure:platformRadius = 0.2
    }
"""
    return beads_rig(
        "A user's own lifting rig: 8 mm glass beads in a 60 mm tube lifted at 80 mm/s (USD only).",
        prims.replace("MIN_TIME", min_time),
        pairs={"Beads": (0.5, 0.2, 0.4), "Steel": (0.4, 0.1, 0.4)},
        scene_apis=("WarpDemSceneAPI", "WarpDemProcedureAPI"),
    )


MY_RIG = my_rig_usda()
"""The user's rig (:func:`my_rig_usda`)."""
FID = {"clump_count": 250, "fill_cap": 0.6, "swap_cap": 0.2, "final_cap": 0.3}
"""The specification's fidelity_overrides on smoke: the rig's 250 beads, short caps."""
SPEC = """
[model]
fidelity = "smoke"
fidelity_overrides = { clump_count = 250, fill_cap = 0.6, swap_cap = 0.2, final_cap = 0.3 }
seeds = 1

[tests.my_lift]
scene = "my_rig.usda"
responses = { angle_deg = "angle_deg" }

[tests.my_lift.parameters]
"beads_beads.staticFriction" = "mu"
"beads_steel.rollingFriction" = 0.1

[free]
mu = { value = MU, bounds = [0.1, 0.9] }
"""


@pytest.fixture(scope="module")
def my_rig(tmp_path_factory):
    """The user's folder: ``my_rig.usda`` only (no asset of warpdem's referenced)."""
    folder = tmp_path_factory.mktemp("user")
    (folder / "my_rig.usda").write_text(MY_RIG)
    return folder


def test_a_users_usd_rig_is_a_test_of_a_specification_and_compare_runs_on_it(my_rig, capsys):
    """``[tests.my_lift] scene = "my_rig.usda"``: the spec loads (its parameters checked against the
    rig), each condition runs the rig as written with the parameters as --set overrides, and
    ``warpdem compare`` on measurements made from the rig (a run at mu = 0.6) finds the spec at
    mu = 0.6 exact (the same run, from the cache) and the spec at mu = 0.2 off; the rig's own beads,
    tube and lift speed are what ran."""
    from warpdem.calib.scene_test import SceneTestSpec
    from warpdem.calib.spec import load_spec
    from warpdem.cli import main
    from warpdem.errors import InputError
    from warpdem.fidelity import with_overrides
    from warpdem.procedures.rig import run_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        truth = run_scene(
            my_rig / "my_rig.usda",
            ["beads_beads.staticFriction=0.6", "beads_steel.rollingFriction=0.1"],
            fidelity=with_overrides("smoke", FID),
            seed=0,
        )
    rec = truth.record
    rig = rec["rig"]
    assert (rig["radius"], rig["height"], rig["thickness"], rig["lift_speed"]) == (0.03, 0.1, 0.002, 0.08)
    assert rec["counts"]["clumps"] == 250 and rec["environment"]["spheres"] == 250
    assert rec["stages"][2]["info"]["clear_of_pieces"]
    lift = rec["stages"][2]
    assert lift["info"]["distance_m"] / (lift["end_time"] - lift["start_time"]) == pytest.approx(0.08)
    angle = truth.angle_deg
    assert 5 < angle < 60
    (my_rig / "meas.csv").write_text(
        f"test,moisture,response,value,sd,n\nmy_lift,30,angle_deg,{angle!r},3,1\n"
    )
    results = {}
    for mu in (0.6, 0.2):
        spec = my_rig / f"spec_{mu}.toml"
        spec.write_text(SPEC.replace("MU", str(mu)))
        loaded = load_spec(spec)
        test = loaded.tests["my_lift"]
        assert isinstance(test, SceneTestSpec) and test.scene_file == str((my_rig / "my_rig.usda").resolve())
        req = loaded.request("my_lift", {"moisture": 30.0})
        assert req["scene"][0] == test.scene_file and req["conditions"] == {}
        assert 'scene = "my_rig.usda"' in loaded.to_toml()
        argv = ["compare", str(spec), str(my_rig / "meas.csv"), "--json", "--executor", "serial"]
        assert main(argv + ["--cache", str(my_rig / "runs")]) == 0
        results[mu] = json.loads(capsys.readouterr().out)
    (row,) = results[0.6]["conditions"]
    assert row["simulated"] == angle and results[0.6]["rmse"] == 0.0
    (row,) = results[0.2]["conditions"]
    assert row["simulated"] != angle and results[0.2]["rmse"] > 0
    # a setting the rig does not have is refused at load, naming it
    bad = my_rig / "bad.toml"
    bad.write_text(SPEC.replace("MU", "0.5").replace("beads_steel.rolling", "beads_glass.rolling"))
    with pytest.raises(InputError, match=r"\[tests.my_lift\].parameters.*beads_glass"):
        load_spec(bad)


def test_the_final_stage_keeps_its_min_time(my_rig):
    """A rig's final stage with ``warpdem:stage:minTime`` settles at least that long (the stage
    runner hands the final stage its minTime and warnAtCap like every other settling stage); the
    same rig without it ends as soon as the pile is at rest."""
    from warpdem.fidelity import with_overrides
    from warpdem.procedures.rig import run_scene

    text = my_rig_usda(final_min_time=0.8)
    assert "double warpdem:stage:minTime = 0.8" in text and "minTime" not in MY_RIG
    (my_rig / "my_rig_min.usda").write_text(text)
    durations = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("my_rig.usda", "my_rig_min.usda"):
            fid = with_overrides("smoke", {**FID, "final_cap": 1.0})
            rec = run_scene(my_rig / name, [], fidelity=fid, seed=0).record
            final = rec["stages"][-1]
            assert final["name"] == "final"
            durations[name] = final["end_time"] - final["start_time"]
    assert durations["my_rig_min.usda"] >= 0.8 - 1e-9, durations
    assert durations["my_rig.usda"] < 0.8, durations
