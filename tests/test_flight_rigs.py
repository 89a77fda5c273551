"""USD is the rig, for the free-flight tests too: the drop test and the throw test.

- bit for bit: the results of a few seeds at the smoke preset, recorded before their rigs became
  USD assets (``assets/drop_test.usda``, ``assets/throw_test.usda``), pinned by a digest of every
  per-piece value and the responses' exact floats, through the packaged asset and through
  ``rig=`` (a dataclass written as USD first);
- the assets are what ``python -m warpdem.procedures.assets`` writes from DropRig and ThrowRig, and
  read back into them;
- ``warpdem simulate`` of an asset and a calibration scene test's run of it give the procedure's
  frames and responses exactly; a run the measurement cannot use is recorded, not raised, there;
- bad values in the file are refused naming the file, the prim, the attribute, the value and what
  is allowed.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import beads_rig

from warpdem.errors import InputError
from warpdem.procedures.drop_test import DropRig, run_drop_test
from warpdem.procedures.throw_test import ThrowRig, run_throw_test

DROP_KEYS = ("e_app", "apex_z_m", "release_z_m", "touch_z_m", "tilt_deg")
THROW_KEYS = (
    "touchdown_x_m",
    "touchdown_time_s",
    "launch.speed_m_s",
    "launch.elevation_deg",
    "launch.drop_m",
    "vacuum_distance_m",
)


def digest(record: dict, keys) -> str:
    """sha256 (16 hex digits) of the float64 bytes of each listed per-piece value, in order."""
    h = hashlib.sha256()
    for key in keys:
        v = record
        for part in key.split("."):
            v = v[part]
        h.update(np.asarray([np.nan if x is None else x for x in v], dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


SMALL_DROP = DropRig(pieces=6, height=0.15, tilt_deg=(0.0, 10.0))
SMALL_THROW = ThrowRig(pieces=5, height=0.8, speed=(5.0, 6.0))

# (rig, seed) -> (digest, restitution_stalk, restitution_steel, simulated s), recorded at commit
# caa1200 (the Python-only rig)
DROP_PINS = [
    (None, 0, "e9a0caf2b88c9176", "0x1.f40327e046f8ap-2", "0x1.f9e7b0acabfabp-2", 0.5140581987683641),
    (None, 1, "2fff247ab3cf3c7e", "0x1.f37186c969aa5p-2", "0x1.f9e5827a87463p-2", 0.5140581987683641),
    (SMALL_DROP, 2, "4e34fa6dbff69313", "0x1.f21c7904b4b8bp-2", "0x1.f29df9e23dc6dp-2", 0.629511567048866),
]
# (rig, seed) -> (digest, throw_distance_m, landed, simulated s)
THROW_PINS = [
    (None, 0, "5606bb08fa52c53a", "0x1.35b76beeeeeefp+2", 60, 0.6799289731972578),
    (None, 1, "9615453f76b63d69", "0x1.39edd7c888889p+2", 60, 0.6663071369397021),
    (SMALL_THROW, 2, "fd86a7019c02bb6b", "0x1.58aa3eccccccdp+1", 5, 0.5347401330862381),
]


@pytest.mark.parametrize("rig, seed, dig, stalk, steel, simulated", DROP_PINS)
def test_the_drop_test_gives_its_pinned_results(rig, seed, dig, stalk, steel, simulated):
    r = run_drop_test(None, "smoke", seed, rig=rig)
    assert digest(r.record, DROP_KEYS) == dig
    assert r.restitution_stalk == float.fromhex(stalk)
    assert r.restitution_steel == float.fromhex(steel)
    assert r.record["simulated_seconds"] == simulated


@pytest.mark.parametrize("rig, seed, dig, mean, landed, simulated", THROW_PINS)
def test_the_throw_test_gives_its_pinned_results(rig, seed, dig, mean, landed, simulated):
    r = run_throw_test(None, "smoke", seed, rig=rig)
    assert digest(r.record, THROW_KEYS) == dig
    assert r.throw_distance_m == float.fromhex(mean)
    assert r.landed == landed
    assert r.record["simulated_seconds"] == simulated


# -- the asset is the dataclass ---------------------------------------------------------------------
ASSETS = Path(__file__).resolve().parents[1] / "assets"


def _copy(tmp: Path, name: str) -> Path:
    for f in ("materials.usda", "stalks.usda", name):
        shutil.copy(ASSETS / f, tmp / f)
    return tmp / name


def test_assets_are_the_rig_dataclasses(tmp_path):
    """assets/drop_test.usda and throw_test.usda are byte for byte what ``python -m
    warpdem.procedures.assets`` writes from DropRig and ThrowRig, and read back into them exactly;
    so does an edited rig."""
    import warpdem.usd as wu
    from warpdem.procedures.assets import main
    from warpdem.usd.flight_assets import write_drop_test, write_throw_test

    for f in ("materials.usda", "stalks.usda"):
        shutil.copy(ASSETS / f, tmp_path / f)
    assert main([str(tmp_path)]) == 0
    for name, cls in (("drop_test.usda", DropRig), ("throw_test.usda", ThrowRig)):
        assert (tmp_path / name).read_text() == (ASSETS / name).read_text(), (
            f"assets/{name} differs from its dataclass: run `python -m warpdem.procedures.assets assets`"
        )
        assert cls.from_description(wu.load_stage(ASSETS / name)) == cls()
    for rig, write in ((SMALL_DROP, write_drop_test), (SMALL_THROW, write_throw_test)):
        path = write(tmp_path / "edited.usda", rig)
        assert type(rig).from_description(wu.load_stage(path)) == rig


# -- the same run by the rig as written, warpdem simulate and a calibration run ---------------------
@pytest.fixture(scope="module")
def routes(tmp_path_factory):
    """Seed 1 of each rig at smoke: the procedure, ``warpdem simulate`` of the packaged asset and a
    calibration scene test's run of it."""
    from warpdem.assets import asset_path
    from warpdem.calib.scene_test import run_scene_test
    from warpdem.procedures.rig import scene_param
    from warpdem.procedures.simulate import simulate

    root = tmp_path_factory.mktemp("flight")
    out = {}
    for name, proc in (("drop_test", run_drop_test), ("throw_test", run_throw_test)):
        path = asset_path(f"{name}.usda")
        out[name] = (
            proc(None, "smoke", 1, root / f"{name}_procedure"),
            simulate(path, out=root / f"{name}_usd", fidelity="smoke", seed=1, formats=("npz",)),
            run_scene_test({"scene": scene_param(path)}, "smoke", 1, None, "cpu"),
        )
    return root, out


@pytest.mark.parametrize("name", ["drop_test", "throw_test"])
def test_the_usd_rig_gives_the_procedures_run_bit_for_bit(routes, name):
    """``warpdem simulate`` of the asset (its own materials CottonStalk/Q235) and a calibration
    scene test of it give the procedure's frames and responses exactly, and the pinned digest."""
    from warpdem.io.records import json_ready

    root, out = routes
    proc, summary, calib = out[name]
    usd = summary["procedure"]
    keys, pin = (DROP_KEYS, DROP_PINS[1][2]) if name == "drop_test" else (THROW_KEYS, THROW_PINS[1][2])
    assert digest(proc.record, keys) == digest(usd, keys) == digest(calib, keys) == pin
    responses = (
        ("restitution_stalk", "restitution_steel", "restitution_stalk_sd", "restitution_steel_se")
        if name == "drop_test"
        else ("throw_distance_m", "throw_distance_sd_m", "distance_over_vacuum", "max_vacuum_deviation")
    )
    for k in responses:
        assert usd[k] == proc.record[k] == calib[k], k
    assert usd["rig"] == proc.record["rig"] and calib["rig"] == json_ready(proc.record["rig"])
    assert [s["end_time"] for s in usd["stages"]] == [s["end_time"] for s in proc.record["stages"]]
    assert usd["stages"][0]["info"] == proc.record["stages"][0]["info"]
    assert usd["procedure"] == "rig" and proc.record["procedure"] == name
    a, b = np.load(root / f"{name}_procedure" / "frames.npz"), np.load(root / f"{name}_usd" / "frames.npz")
    for k in a.files:
        if k != "wall_names":
            assert np.array_equal(a[k], b[k]), k
    picture = "drop.png" if name == "drop_test" else "throw.png"
    for folder in (f"{name}_procedure", f"{name}_usd"):
        assert (root / folder / picture).is_file()
        saved = json.loads((root / folder / "result.json").read_text())
        assert saved["files"] == {"frames": "frames.npz", "picture": picture}


def test_a_specification_takes_the_drop_rig_as_a_scene_test(tmp_path):
    from warpdem.calib.spec import load_spec

    rig = _copy(tmp_path, "drop_test.usda")
    spec = tmp_path / "spec.toml"
    spec.write_text(
        f'[model]\nfidelity = "smoke"\n[tests.drop]\nscene = "{rig.name}"\n'
        'responses = { e_stalk = "restitution_stalk" }\n'
    )
    assert load_spec(spec).tests["drop"].scene_file == str(rig.resolve())
    spec.write_text(spec.read_text().replace('"restitution_stalk"', '"restitution_glass"'))
    with pytest.raises(InputError, match=r"restitution_glass.*restitution_stalk"):
        load_spec(spec)  # a response the rig's plates do not give, refused with the ones they do


def test_a_throw_in_which_nothing_lands_is_recorded_by_simulate(tmp_path):
    """The rig as written, not strict (``warpdem simulate``): a throw from 3 m cut at 0.05 s is
    recorded with its measurement_error and NaN responses instead of raising."""
    from warpdem.assets import asset_path
    from warpdem.procedures.rig import run_scene

    r = run_scene(
        asset_path("throw_test.usda"),
        ["Factory.count=2", "Factory.translate=0,0,3", "flight.cap=0.05"],
        fidelity="smoke",
        out_dir=tmp_path / "run",
        strict=False,
    )
    rec = r.record
    assert rec["landed"] == 0 and "no piece touched the ground" in rec["measurement_error"]
    assert math.isnan(rec["throw_distance_m"]) and rec["rig"]["pieces"] == 2 and rec["rig"]["height"] == 3.0
    assert json.loads((tmp_path / "run" / "result.json").read_text())["measurement_error"]


# -- bad input in the USD file ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, overrides, words",
    [
        ("drop_test", ["Measurement.instrument=bounce"], "Measurement.warpdem:measure:instrument = 'bounce': "
         r"must be one of \['pileSilhouettes', 'boxSlope', 'rebound', 'touchdown', 'uniformity'\]"),
        ("drop_test", ["Factory.dropHeight=-0.1"],
         "Factory.warpdem:factory:dropHeight = -0.1: must be > 0 m"),
        ("drop_test", ["drop.sampleInterval=-0.001"],
         "drop.warpdem:stage:sampleInterval = -0.001: must be > 0 s"),
        ("drop_test", ["Factory.tiltRangeDeg=10,5"],
         r"tiltRangeDeg = \(10.0, 5.0\): must be 0 <= lo <= hi <= 90"),
        ("drop_test", ["drop.until=touchdown"], "until = 'touchdown': needs the \"touchdown\" measurement"),
        ("throw_test", ["Factory.speedRange=-1,2"], r"speedRange = \(-1.0, 2.0\): must be 0 <= lo"),
        ("throw_test", ["flight.until=rest"], "until = 'rest': must be \"cap\" or \"touchdown\""),
        ("throw_test", ["Factory.fill=column"], "places factories with warpdem:factory:fill = \"lanes\""),
    ],
)  # fmt: skip
def test_bad_values_in_the_rig_are_refused_naming_file_prim_and_attribute(name, overrides, words):
    import warpdem.usd as wu
    from warpdem.assets import asset_path
    from warpdem.errors import InputError

    with pytest.raises(InputError, match=rf"{name}\.usda: .*{words}"):
        wu.load_stage(asset_path(f"{name}.usda"), overrides)


def test_a_missing_plate_or_label_is_refused(tmp_path):
    """The rebound measurement must name every plate the pieces are released over, and one label
    per plate; a target must exist; a lanes factory outside a flight rig is refused."""
    import warpdem.usd as wu
    from warpdem.errors import InputError

    rig = _copy(tmp_path, "drop_test.usda")
    text = rig.read_text()
    plates = "            </World/stalk_plate>,\n            </World/steel_plate>,\n        ]\n"
    walls = "        rel warpdem:measure:walls = [\n" + plates
    assert text.count(walls) == 1 and text.count(plates) == 2
    cases = [
        (
            text.replace(walls, walls.replace("            </World/steel_plate>,\n", "")).replace(
                '["stalk", "steel"]', '["stalk"]'
            ),
            r"/World/Measurement\.warpdem:measure:walls = \['/World/stalk_plate'\]: must be the plates the "
            r"pieces are released over",
        ),
        (
            text.replace('["stalk", "steel"]', '["stalk"]'),
            r"/World/Measurement\.warpdem:measure:labels = \['stalk'\]: must be 2 distinct names",
        ),
        (
            text.replace(plates, plates.replace("steel_plate", "nowhere"), 1),
            r"/World/Factory\.warpdem:factory:targets = </World/nowhere>: targets a prim that does not exist",
        ),
        (
            text[: text.index('    def Scope "Procedure"')] + "}\n",  # no stage list, no measurement
            r"/World/Factory\.warpdem:factory:fill = 'lanes': a lanes factory is placed by a test rig's "
            r'"flight" stage',
        ),
    ]
    for edited, words in cases:
        rig.write_text(edited)
        with pytest.raises(InputError, match=rf"drop_test\.usda: {words}"):
            wu.load_stage(rig)


# -- a user's own drop rig, USD only ----------------------------------------------------------------
MY_DROP = beads_rig(
    "A user's drop rig: 8 mm glass beads onto a glass and a steel plate from 200 mm (USD only).",
    pairs={"Beads": (0.5, 0.01, 0.9), "Glass": (0.4, 0.01, 0.8), "Steel": (0.4, 0.01, 0.4)},
    prims="""
    def Cube "glass" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        double size = 1
        double3 xformOp:translate = (-0.2, 0.4, -0.01)
        double3 xformOp:scale = (0.3, 1.0, 0.02)
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:scale"]
        rel material:binding:physics = </World/Materials/Glass>
    }

    def Cube "steel" (prepend apiSchemas = ["PhysicsCollisionAPI", "MaterialBindingAPI"])
    {
        double size = 1
        double3 xformOp:translate = (0.2, 0.4, -0.01)
        double3 xformOp:scale = (0.3, 1.0, 0.02)
        uniform token[] xformOpOrder = ["xformOp:translate", "xformOp:scale"]
        rel material:binding:physics = </World/Materials/Steel>
    }

    def Cube "Release" (prepend apiSchemas = ["WarpDemFactoryAPI", "MaterialBindingAPI"])
    {
        double size = 0.05
        double3 xformOp:translate = (0, 0, 0.2)
        uniform token[] xformOpOrder = ["xformOp:translate"]
        uniform token purpose = "guide"
        uniform token warpdem:factory:fill = "lanes"
        int warpdem:factory:count = 20
        uniform token warpdem:factory:fidelityCount = "none"
        rel warpdem:factory:targets = [</World/glass>, </World/steel>]
        double warpdem:factory:dropHeight = 0.2
        double warpdem:factory:laneSpacing = 0.08
        uniform token warpdem:factory:orientation = "upright"
        double2 warpdem:factory:tiltRangeDeg = (0, 2)
        rel warpdem:factory:templates = </World/Beads/Prototypes/bead>
        rel material:binding:physics = </World/Materials/Beads>
    }

    def Scope "Procedure"
    {
        def Scope "drop" (prepend apiSchemas = ["WarpDemStageAPI"])
        {
            uniform token warpdem:stage:kind = "flight"
            uniform token warpdem:stage:until = "cap"
            double warpdem:stage:cap = 0.73
        }
    }

    def Scope "Measurement" (prepend apiSchemas = ["WarpDemMeasurementAPI"])
    {
        uniform token warpdem:measure:instrument = "rebound"
        rel warpdem:measure:walls = [</World/glass>, </World/steel>]
    }
""",
)
"""docs/rigs.md section 8.1's example: beads (one 8 mm sphere, :func:`helpers.beads_rig`), two plates
of its own materials, the labels left to the plates' prim names."""


def test_a_users_drop_rig_measures_its_own_pairs(tmp_path, capsys):
    """``warpdem simulate`` of the user's rig at smoke: 10 beads over each plate, each rebounding by
    its plate's pair restitution (a sphere: e_app is e, a little less at the soft smoke modulus),
    the responses named by the plates' prims."""
    from warpdem.cli import main

    (tmp_path / "my_drop.usda").write_text(MY_DROP)
    argv = ["simulate", str(tmp_path / "my_drop.usda"), "--fidelity", "smoke", "--out", str(tmp_path / "run")]
    assert main(argv + ["--formats", "npz"]) == 0
    assert re.search(r"restitution_glass 0\.\d{4}, restitution_steel 0\.\d{4}", capsys.readouterr().out)
    rec = json.loads((tmp_path / "run" / "result.json").read_text())
    assert rec["plate"] == ["glass", "steel"] * 10 and rec["rig"]["pieces"] == 20
    assert rec["restitution_glass"] == pytest.approx(0.8, abs=0.05)
    assert rec["restitution_steel"] == pytest.approx(0.4, abs=0.05)
    assert rec["restitution_glass_sd"] < 0.01 and (tmp_path / "run" / "drop.png").is_file()


@pytest.mark.parametrize(
    "asset, sets, words",
    [
        (
            "cylinder_lift.usda",
            ["Factory.fidelityCount=none"],
            r'fidelityCount = .none.*lanes factory of a "flight" rig',
        ),
        (
            "drop_test.usda",
            ["Factory.count=1"],
            r"drop_test\.usda: /World/Factory\.warpdem:factory:count = 1 .*2 plates",
        ),
        (
            "drop_test.usda",
            ["Factory.count=200"],
            r"count = 200 .*lane\(s\) fall beyond the plate /World/stalk_plate",
        ),
    ],
)
def test_a_count_the_rig_cannot_measure_is_refused(asset, sets, words):
    """Counts that would give a wrong measurement instead of an error: a settling fill that no preset
    may size ("none" is a lanes factory's), fewer pieces than plates (a plate without a rebound), more
    lanes than the plates are long (pieces dropped past their plate)."""
    from warpdem.assets import asset_path
    from warpdem.errors import SceneError
    from warpdem.procedures.rig import run_scene

    with pytest.raises((InputError, SceneError), match=words):
        run_scene(asset_path(asset), sets, fidelity="smoke")
