"""Test procedures (warpdem.procedures): fidelity presets, parameters, settling, the cylinder-lifting
and plate-drawing runs at smoke fidelity (and, marked slow, at quick fidelity against the paper)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from warpdem.assets import asset_path
from warpdem.doe import PB12_PAPER_TABLE5
from warpdem.errors import InputError, SceneError
from warpdem.measure import load_frame, measure_angle_from_spheres
from warpdem.packing import pack_column
from warpdem.procedures import (
    PAPER_FACTORS,
    PRESETS,
    SettleWarning,
    centre_parameters,
    coded_parameters,
    get_fidelity,
    resolve_parameters,
    run_cylinder_lift,
    run_plate_draw,
    run_replicates,
    stalk_scene,
)
from warpdem.procedures.rig import load_description, rig_rules
from warpdem.procedures.stages import settle
from warpdem.procedures.stalks import stalk_templates

RESULT_KEYS = {
    "procedure",
    "angle_deg",
    "sd_deg",
    "heightmap_angle_deg",
    "heightmap_sd_deg",
    "stages",
    "clump_count",
    "counts",
    "fidelity",
    "seed",
    "parameters",
    "overrides",
    "rig",
    "environment",
    "warnings",
    "wall_seconds",
    "cpu_seconds",
    "effects",
    "conditions",
    "files",
}


# -- fidelity and parameters ------------------------------------------------------------------- #


def test_fidelity_describe_lists_shear_modulus_change():
    """A preset that softens the stalk says so (and by how much), and records it with the run."""
    for name in ("smoke", "quick"):
        fid = PRESETS[name]
        lines = fid.describe()
        changed = [ln for ln in lines if "changed: stalk shear modulus" in ln]
        assert changed and f"{fid.shear_modulus:.3g} Pa" in changed[0] and "6.9e+08" in changed[0]
        assert any("kept: rig geometry" in ln for ln in lines)
        d = fid.to_dict()
        assert d["describe"] == lines and d["shear_modulus"] == fid.shear_modulus
        assert d["time_step_s"] == pytest.approx(fid.time_step())
    paper = PRESETS["paper"].describe()
    assert any("kept: stalk shear modulus 6.9e+08" in ln for ln in paper)
    assert any("kept: 5 replicates" in ln for ln in paper)


def test_time_step_follows_the_shear_modulus():
    """dt = 0.2 T_R scales as 1/sqrt(G): the paper's 0.69 GPa needs 8.3x more steps than 1e7 Pa."""
    ratio = PRESETS["quick"].time_step() / PRESETS["paper"].time_step()
    assert ratio == pytest.approx(math.sqrt(0.69e9 / 1e7), rel=1e-9)
    assert PRESETS["paper"].time_step() == pytest.approx(4.38e-6, rel=0.01)


def test_unknown_fidelity_is_refused():
    """A fidelity name that is not a preset raises a SceneError naming the field."""
    with pytest.raises(SceneError) as exc:
        get_fidelity("fast")
    assert exc.value.field == "fidelity"
    with pytest.raises(SceneError, match="replicates"):
        PRESETS["quick"].with_(replicates=0)


def test_parameters_default_to_table2_centre_and_accept_codes():
    """No overrides give Table 2's centre; the paper's codes x0..x6 are aliases of the names."""
    assert resolve_parameters(None) == centre_parameters()
    assert centre_parameters()["density"] == 1170.0
    p = resolve_parameters({"x2": 0.6, "rolling_friction_stalk_steel": 0.1})
    assert p["static_friction_stalk_stalk"] == 0.6 and p["rolling_friction_stalk_steel"] == 0.1
    assert list(PAPER_FACTORS) == [
        "density",
        "rolling_friction_stalk_stalk",
        "static_friction_stalk_stalk",
        "restitution_stalk_stalk",
        "rolling_friction_stalk_steel",
        "static_friction_stalk_steel",
        "restitution_stalk_steel",
    ]


def test_coded_rows_decode_like_the_paper():
    """Plackett-Burman run 5 of Table 5 is x0 = 1.06 g/cm^3, x1 = 0.10, x2 = 0.60, x3 = 0.30, ..."""
    p = coded_parameters(PB12_PAPER_TABLE5[4])
    assert p == {
        "density": 1060.0,
        "rolling_friction_stalk_stalk": 0.10,
        "static_friction_stalk_stalk": 0.60,
        "restitution_stalk_stalk": 0.30,
        "rolling_friction_stalk_steel": 0.10,
        "static_friction_stalk_steel": 0.60,
        "restitution_stalk_steel": 0.70,
    }


@pytest.mark.parametrize(
    "params, field, text",
    [
        ({"friction": 0.4}, "params.friction", "is not a parameter"),
        ({"density": 1.17}, "params.density", "kg/m^3"),
        ({"restitution_stalk_stalk": 0.0}, "params.restitution_stalk_stalk", "(0, 1]"),
        ({"static_friction_stalk_steel": -0.1}, "params.static_friction_stalk_steel", "[0, 2]"),
        ({"rolling_friction_stalk_stalk": "high"}, "params.rolling_friction_stalk_stalk", "a number"),
        ({"x1": float("nan")}, "params.x1", "a number"),
        ({"x3": True}, "params.x3", "a number"),
        ({"x2": 0.4, "static_friction_stalk_stalk": 0.5}, "params.static_friction_stalk_stalk", "twice"),
    ],
)
def test_bad_parameters_raise_scene_error_naming_the_field(params, field, text):
    """An unknown name or an impossible value is refused with the field, the value and the range."""
    with pytest.raises(SceneError) as exc:
        resolve_parameters(params)
    assert exc.value.field == field
    assert text in str(exc.value)


def test_bad_parameters_are_refused_before_any_simulation(tmp_path):
    """A run with a bad override fails at once and writes nothing."""
    with pytest.raises(SceneError, match="params.bogus"):
        run_cylinder_lift({"bogus": 1.0}, fidelity="smoke", out_dir=tmp_path / "run")
    with pytest.raises(SceneError, match="params.density"):
        run_plate_draw({"density": -5}, fidelity="smoke", out_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


# -- effects and conditions (the procedures' hook) ------------------------------------------------ #


def test_effects_go_on_the_scene_before_the_pieces_and_are_recorded():
    """``effects=`` enables contact terms on the procedure's scene and applies property laws for the
    ``conditions`` (here the density rising with moisture), before any body is added."""
    from warpdem.procedures.run import ProcedureRun

    base = ProcedureRun("cylinder_lift", None, "smoke", 0, None)
    run = ProcedureRun(
        "cylinder_lift",
        None,
        "smoke",
        0,
        None,
        effects=[
            {"name": "liquid_bridge", "params": {"bridge_volume": 2e-9}},
            ("moisture_density", {"swelling": 1.0}),
        ],
        conditions={"moisture": 40.0},
    )
    assert [e.name for e, _ in run.scene.effects] == ["liquid_bridge"]
    assert run.scene.effects[0][1]["bridge_volume"] == pytest.approx(2e-9)
    rho = {m.name: m.density for m in run.scene.materials}
    rho0 = {m.name: m.density for m in base.scene.materials}
    assert rho["stalk"] == pytest.approx(rho0["stalk"] * 1.4)
    assert run.effects[1] == {"name": "moisture_density", "params": {"swelling": 1.0}, "kind": "property"}
    assert run.conditions == {"moisture": 40.0}


@pytest.mark.parametrize(
    "effects, conditions, field",
    [
        ("liquid_bridge", None, "effects"),
        ([{"name": "magic"}], None, "magic"),
        ([{"name": "liquid_bridge", "params": {"volume": 1e-9}}], None, "volume"),
        ([{"name": "liquid_bridge", "params": {"bridge_volume": "big"}}], None, "bridge_volume"),
        (None, {"moisture": "wet"}, "conditions.moisture"),
    ],
)
def test_bad_effects_or_conditions_are_refused_naming_them(effects, conditions, field):
    from warpdem.procedures.run import ProcedureRun

    with pytest.raises(Exception, match=field) as exc:
        ProcedureRun("cylinder_lift", None, "smoke", 0, None, effects=effects, conditions=conditions)
    assert (
        isinstance(exc.value, (SceneError, KeyError, ValueError)) or "InputError" in type(exc.value).__name__
    )


def test_runner_params_carry_effects_and_conditions_into_the_run_key():
    """Through ``run_for_runner`` the effects and conditions are keys of the RunSpec's params, so
    two runs that differ only in them are different cache entries."""
    from warpdem.procedures.run import split_runner_params
    from warpdem.run import RunSpec

    p = {"static_friction_stalk_stalk": 0.4}
    lb = p | {
        "effects": [{"name": "liquid_bridge", "params": {"bridge_volume": 2e-9}}],
        "conditions": {"moisture": 40},
    }
    assert split_runner_params(lb) == (p, lb["effects"], lb["conditions"])
    proc = "warpdem.procedures.cylinder_lift:run_for_runner"
    assert RunSpec(proc, params=p).key() != RunSpec(proc, params=lb).key()


# -- the tests registry (warpdem.procedures.registry) ------------------------------------------ #


def user_procedure(params, fidelity, seed, out_dir, device):
    """A procedure of one's own (for the registry's rule): it reads nothing."""
    return {}


def test_the_registry_tests_resolve_and_their_results_hold_their_responses(tmp_path):
    """Every test of TESTS names a procedure that resolves to a callable, and a tiny run of it (a
    few pieces, short caps: under a second each) gives a result with every response's field, a
    number; all four are declared to read the conditions only through their effects."""
    import dataclasses
    import shutil

    from warpdem.procedures.drop_test import DropRig
    from warpdem.procedures.registry import TESTS, Test, conditions_via_effects, resolve_procedure
    from warpdem.procedures.rig import scene_param
    from warpdem.procedures.throw_test import ThrowRig
    from warpdem.usd.flight_assets import write_drop_test, write_throw_test

    assert set(TESTS) == {"cylinder_lift", "plate_draw", "throw_test", "drop_test"}
    for f in ("materials.usda", "stalks.usda"):
        shutil.copy(asset_path(f), tmp_path / f)
    tiny = dataclasses.replace(
        get_fidelity("smoke"), clump_count=30, plate_clump_count=30, fill_cap=0.3, swap_cap=0.3, final_cap=0.3
    )
    drop = write_drop_test(tmp_path / "drop.usda", DropRig(pieces=2))
    throw = write_throw_test(tmp_path / "throw.usda", ThrowRig(pieces=2, speed=(5.0, 6.0)))
    runs = {
        "cylinder_lift": ({}, tiny),
        "plate_draw": ({}, tiny),
        "drop_test": ({"scene": scene_param(drop)}, "smoke"),
        "throw_test": ({"scene": scene_param(throw)}, "smoke"),
    }
    for name, test in TESTS.items():
        assert isinstance(test, Test) and test.name == name and test.description
        fn = test.resolve()
        assert conditions_via_effects(fn)
        assert callable(fn) and fn is resolve_procedure(test.procedure)
        params, fidelity = runs[name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = fn(params, fidelity, 0, None, "cpu")
        for response, field in test.responses.items():
            assert isinstance(result.get(field), float) and math.isfinite(result[field]), (name, response)


@pytest.mark.parametrize(
    "name, error, fragment",
    [
        ("no_colon", "InputError", "procedure = 'no_colon' is not allowed: expected \"package.module:"),
        ("a b:c", "InputError", 'expected "package.module:function"'),
        (3, "InputError", "procedure = 3 is not allowed"),
        (
            "warpdem.procedures.cylinder_lift:nope",
            "InputError",
            "procedure = 'warpdem.procedures.cylinder_lift:nope' is not allowed: "
            "module 'warpdem.procedures.cylinder_lift' has no function 'nope'",
        ),
        ("warpdem.procedures.registry:TESTS", "InputError", "has no function 'TESTS'"),
        ("warpdem.no_such_module:run", "ModuleNotFoundError", "warpdem.no_such_module"),
    ],
)
def test_a_bad_procedure_string_is_refused_naming_it(name, error, fragment):
    """The one resolver (every run's, the calibration's) names the string and what is allowed; a
    missing module is the import's own error, as it was."""
    from warpdem.procedures.registry import resolve_procedure

    with pytest.raises(Exception) as exc:
        resolve_procedure(name)
    assert type(exc.value).__name__ == error and fragment in str(exc.value)


def test_a_run_of_a_bad_procedure_records_the_resolver_error(tmp_path):
    """The run layer resolves through the registry: a run of a missing function fails with its
    InputError in the record."""
    from warpdem.run.worker import execute

    out = execute("warpdem.procedures.cylinder_lift:nope", {}, "smoke", 0, tmp_path, "cpu")
    assert not out["ok"] and out["error"].startswith("InputError: procedure = ")
    assert "has no function 'nope'" in out["error"]


def test_conditions_via_effects_follows_the_functions_declarations(tmp_path):
    """The registry's rule, keyed by the procedure function: the procedures of procedure_runner (the
    four tests) and the USD scene tests are declared; a procedure of one's own reads the conditions
    (the safe default) until it is declared; two specification folders' ``rig.py`` with the same
    ``rig:run``, one declared, are told apart; a name in place of the function is refused. The
    calibration's request follows it."""
    from warpdem.calib.scene_test import run_scene_test
    from warpdem.calib.spec import _procedure_function, _reads_conditions
    from warpdem.procedures import registry

    for test in registry.TESTS.values():
        fn = _procedure_function(test.procedure, None)
        assert registry.conditions_via_effects(fn) and not _reads_conditions([], fn)
    assert registry.conditions_via_effects(run_scene_test) and registry.takes_whole_request(run_scene_test)
    mine = _procedure_function("test_procedures:user_procedure", None)
    assert mine is user_procedure and _reads_conditions([], mine)
    assert not registry.conditions_via_effects(None) and _reads_conditions([], None)
    folders = {}
    for name, declare in (("a", True), ("b", False)):
        folder = tmp_path / name
        folder.mkdir()
        head = "from warpdem.procedures.registry import declare_conditions_via_effects\n"
        deco = "@declare_conditions_via_effects\n" if declare else ""
        (folder / "rig.py").write_text(
            head + deco + "def run(params, fidelity, seed, out_dir, device):\n    return {}\n"
        )
        folders[name] = _procedure_function("rig:run", folder / "rig.py")
    assert folders["a"] is not folders["b"]
    assert not _reads_conditions([], folders["a"]) and _reads_conditions([], folders["b"])
    assert not registry.takes_whole_request(folders["a"])
    for bad in ("test_procedures:user_procedure", 3):
        with pytest.raises(InputError, match=r"it takes the procedure's function"):
            registry.declare_conditions_via_effects(bad)


# -- settling ------------------------------------------------------------------------------------ #


def _small_pile(count: int = 30, seed: int = 1):
    from warpdem.engine import Simulation
    from warpdem.scene import CylinderShell, Plane

    scene, tpl = stalk_scene(shear_modulus=1e6, seed=seed)
    templates = [scene.templates[k] for k in tpl]
    kinds, pos, quat, top = pack_column(templates, count, 0.06, 5e-4, seed=seed)
    scene.add_bodies(np.asarray(tpl)[kinds], pos, "stalk", orientations=quat)
    scene.add_wall(Plane(material="steel"))
    scene.add_wall(CylinderShell(material="steel", radius=0.06, height=top + 0.05))
    return Simulation(scene), top


def test_settle_converges_on_a_small_pile():
    """Stalks dropped into a tube come to rest: KE per clump falls below the threshold before the cap."""
    sim, top = _small_pile()
    res = settle(sim, cap=2.0, min_time=math.sqrt(2 * top / 9.81))
    assert res.converged and res.duration < 2.0
    assert res.duration >= math.sqrt(2 * top / 9.81) - 0.01  # not "at rest" before they even fell
    assert res.ke_per_clump < res.threshold
    assert sim.body_positions()[:, 2].min() > 0


def test_settle_warns_when_the_cap_is_reached():
    """A bed still falling at the cap gives a SettleWarning and converged = False, not an error."""
    sim, _ = _small_pile()
    with pytest.warns(SettleWarning, match="not at rest after the cap"):
        res = settle(sim, cap=0.05)
    assert not res.converged and res.duration == pytest.approx(0.05, abs=2 * sim.dt)
    assert res.ke_per_clump > res.threshold
    with pytest.raises(SceneError, match="settle.cap"):
        settle(sim, cap=0.0)


# -- cylinder lift -------------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def smoke_lift(tmp_path_factory):
    out = tmp_path_factory.mktemp("lift") / "run"
    lines = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_cylinder_lift(fidelity="smoke", seed=0, out_dir=out, progress=lines.append)
    return res, out, lines


def test_smoke_lift_makes_a_pile_with_a_slope(smoke_lift):
    """Lifting the cylinder leaves a cone whose silhouette angle lies between 5 and 60 deg."""
    res, _, _ = smoke_lift
    assert 5.0 < res.angle_deg < 60.0
    assert len(res.view_angles_deg) == 3 and all(5 < a < 70 for a in res.view_angles_deg)
    assert res.pile_height > 0.02


def test_smoke_lift_conserves_the_pieces(smoke_lift):
    """Every piece is accounted for: none lost through the platform, none left in the cylinder."""
    res, out, _ = smoke_lift
    c = res.record["counts"]
    assert c["clumps"] == PRESETS["smoke"].clump_count == res.clump_count
    assert c["clumps_in_pile"] + c["clumps_carried_by_cylinder"] == c["clumps"]
    assert c["clumps_below_platform"] == 0 and c["clumps_carried_by_cylinder"] == 0
    frame = load_frame(out)
    assert frame.sphere_pos.shape[0] == res.record["environment"]["spheres"]
    assert frame.sphere_pos[:, 2].min() > 0.0


def test_smoke_lift_methods_agree(smoke_lift):
    """The silhouette and the independent height map see the same slope (within 8 deg for 200 pieces)."""
    res, _, _ = smoke_lift
    assert res.heightmap_angle_deg is not None and res.heightmap_angle_deg > 5
    assert abs(res.angle_deg - res.heightmap_angle_deg) < 8.0


def test_smoke_lift_run_folder(smoke_lift):
    """The run folder holds frames of every stage, a picture and result.json with every field."""
    res, out, lines = smoke_lift
    rec = json.loads((out / "result.json").read_text())
    assert RESULT_KEYS <= set(rec)
    assert [s["name"] for s in rec["stages"]] == ["fill", "swap", "lift", "final"]
    assert rec["angle_deg"] == pytest.approx(res.angle_deg)
    # the preset with the rig's stopping rules (its asset's) filled in: what the run used
    smoke = PRESETS["smoke"].resolved(rig_rules(load_description(asset_path("cylinder_lift.usda"))[0]))
    assert rec["fidelity"]["name"] == "smoke" and rec["fidelity"]["describe"] == smoke.describe()
    assert rec["fidelity"]["fill_cap"] == 1.5 and rec["fidelity"]["pixel_size"] == 5e-4
    assert rec["scene"]["path"] == str(asset_path("cylinder_lift.usda")) and len(rec["scene"]["digest"]) == 64
    assert rec["parameters"] == centre_parameters() and rec["seed"] == 0
    assert rec["environment"]["device"] == "cpu" and rec["environment"]["warpdem_version"]
    lift = rec["stages"][2]["info"]
    assert 0 < lift["distance_m"] <= 0.25 and lift["clear_of_pieces"]
    assert rec["stages"][1]["info"]["clumps_above_walls_after"] >= 0
    assert (out / "angle.png").stat().st_size > 1000 and res.picture == out / "angle.png"
    frame = load_frame(out)
    assert frame.frame_count >= 5
    # the last frame is the measured pile: the CLI's measurement of it gives the recorded angle
    sel = rec["measure_selection"]
    again = measure_angle_from_spheres(
        frame.sphere_pos,
        frame.sphere_radius,
        z_max=sel["z_max"],
        r_max=sel["r_max"],
        center=tuple(sel["center"]),
    )
    assert again.angle_deg == pytest.approx(res.angle_deg, abs=1e-6)
    assert lines[: len(smoke.describe())] == smoke.describe()
    assert any(line.startswith("angle of repose") for line in lines)


# -- plate draw ----------------------------------------------------------------------------------- #


def test_smoke_plate_draw_leaves_a_slope(tmp_path):
    """Drawing the front plate lets part of the fill out and leaves a slope with a positive angle."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_plate_draw(fidelity="smoke", seed=0, out_dir=tmp_path)
    assert 5.0 < res.angle_deg < 60.0
    assert res.heightmap_angle_deg is not None and res.heightmap_angle_deg > 0
    c = res.record["counts"]
    assert c["clumps_in_box"] + c["clumps_out_of_box"] == c["clumps"] == PRESETS["smoke"].plate_clump_count
    assert c["clumps_below_platform"] == 0 and c["clumps_out_of_box"] > 0
    rec = json.loads((tmp_path / "result.json").read_text())
    assert RESULT_KEYS <= set(rec)
    assert [s["name"] for s in rec["stages"]] == ["fill", "trim", "draw", "final"]
    assert (tmp_path / "angle.png").exists() and (tmp_path / "frames.npz").exists()


def test_replicates_are_aggregated(tmp_path):
    """Replicates run with consecutive seeds; the summary is their mean and sample sd."""

    class Fake:
        def __init__(self, angle):
            self.angle_deg = angle

        def to_dict(self):
            return {"angle_deg": self.angle_deg}

    seen = []

    def proc(fidelity, seed, out_dir):
        seen.append((fidelity.name, seed, out_dir.name))
        return Fake(20.0 + seed)

    s = run_replicates(proc, fidelity="paper", seed=10, out_dir=tmp_path)
    assert seen == [("paper", 10 + k, f"rep{k}") for k in range(5)]
    assert s.angle_deg == pytest.approx(32.0) and s.sd_deg == pytest.approx(
        np.std([30, 31, 32, 33, 34], ddof=1)
    )
    assert json.loads((tmp_path / "summary.json").read_text())["seeds"] == [10, 11, 12, 13, 14]


# -- quick fidelity against the paper (slow) ----------------------------------------------------- #


@pytest.mark.slow
def test_quick_lift_at_the_centre_is_near_the_paper(tmp_path):
    """At Table 2's centre the quick pile stands at 25-50 deg, around the paper's 32-42 deg at the
    nearby Box-Behnken centre (x1 0.07, x2 0.40, x5 0.40), and both methods agree within 6 deg."""
    res = run_cylinder_lift(fidelity="quick", seed=0, out_dir=tmp_path)
    assert 25.0 < res.angle_deg < 50.0
    assert abs(res.angle_deg - res.heightmap_angle_deg) < 6.0
    assert res.record["counts"]["clumps_below_platform"] == 0


@pytest.mark.slow
def test_quick_lift_ranks_plackett_burman_runs_5_and_9_like_the_paper(tmp_path):
    """PB run 5 (high friction, 49.44 deg in EDEM) stands much steeper than run 9 (all low, 26.63 deg)."""
    steep = run_cylinder_lift(
        coded_parameters(PB12_PAPER_TABLE5[4]), fidelity="quick", out_dir=tmp_path / "5"
    )
    flat = run_cylinder_lift(coded_parameters(PB12_PAPER_TABLE5[8]), fidelity="quick", out_dir=tmp_path / "9")
    assert steep.angle_deg > flat.angle_deg + 8.0
    assert 15.0 < flat.angle_deg < 40.0 and 35.0 < steep.angle_deg < 65.0


def test_lift_ending_when_clear_leaves_the_full_length_pile():
    """The lift ends once the tube is clear of the pile (lever 3 of issue 13): against the
    full-length procedure (the tube always lifted 250 mm) the same seeds give the same pile within
    a fraction of the seed scatter (measured at this 100-piece smoke preset on 8 seeds: silhouette
    7.8 deg, height map 2.7 deg; studies/benchmarks/PERF.md), for less than half the simulated time."""
    from warpdem.fidelity import with_overrides
    from warpdem.procedures import CylinderRig

    fid = with_overrides("smoke", {"clump_count": 100})
    for seed in (0, 1):
        early = run_cylinder_lift(None, fid, seed, None, "cpu")
        full = run_cylinder_lift(None, fid, seed, None, "cpu", rig=CylinderRig(stop_when_clear=False))
        e, f = early.to_dict(), full.to_dict()
        assert e["stages"][2]["info"]["clear_of_pieces"] and not f["stages"][2]["info"]["clear_of_pieces"]
        assert f["stages"][2]["info"]["distance_m"] == pytest.approx(0.25, abs=1e-3)
        assert abs(early.angle_deg - full.angle_deg) < 2.5
        assert abs(e["heightmap_angle_deg"] - f["heightmap_angle_deg"]) < 2.0
        assert e["simulated_seconds"] < 0.6 * f["simulated_seconds"]


def test_a_column_narrower_than_a_piece_keeps_every_sphere_inside_or_says_how_many_fit():
    """Random addition in a tube narrower than the longest piece (50 mm rods, radius 20 mm): every
    sphere of every placed clump lies inside the tube; in a 12 mm tube the column grows, then the
    refusal names the largest count that fit (and 4 mm, thinner than a sphere, fits none)."""
    from scipy.spatial.transform import Rotation

    templates = stalk_templates()
    kinds, pos, quat, _top = pack_column(templates, 30, 0.02, 0.0, seed=0)
    for k, p, q in zip(kinds, pos, quat, strict=True):
        t = templates[int(k)]
        c = p + Rotation.from_quat(q).apply(np.array(t.offsets))
        assert np.all(np.hypot(c[:, 0], c[:, 1]) + np.asarray(t.radii) <= 0.02 + 1e-12)
    with pytest.raises(SceneError, match=r"at most (\d+) fit") as info:
        pack_column(templates, 30, 0.012, 0.0, seed=0)
    assert 0 < info.value.placed < 30 and f"at most {info.value.placed} fit" in str(info.value)
    with pytest.raises(SceneError, match=r"at most 0 fit"):
        pack_column(templates, 3, 0.004, 0.0, seed=0)


def test_a_procedure_whose_module_fails_on_import_is_refused_saying_so(tmp_path, monkeypatch):
    """A specification's procedure whose module raises on import (even an InputError of its own)
    is refused at load as a module that cannot be imported, with its error; a module without the
    function is the resolver's 'has no function'."""
    from warpdem.calib.spec_check import check_procedure

    pkg = tmp_path / "mylab"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "broken.py").write_text(
        "from warpdem.errors import InputError\nraise InputError('lab.toml: no calibration table')\n"
    )
    (pkg / "empty.py").write_text("x = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr("warpdem.calib.spec_check._TRUSTED", ("mylab",))
    with pytest.raises(InputError) as exc:
        check_procedure("mylab.broken:run", "[tests.t] procedure", None)
    assert str(exc.value) == (
        "[tests.t] procedure = 'mylab.broken:run': the module cannot be imported "
        "(InputError: lab.toml: no calibration table)"
    )
    with pytest.raises(InputError, match=r"module 'mylab.empty' has no function 'run'"):
        check_procedure("mylab.empty:run", "[tests.t] procedure", None)
