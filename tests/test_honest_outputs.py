"""Honest outputs (issue 16): a specification is checked completely when it is loaded, no verdict is
given on failed runs, every error is a clear message (JSON with --json), messages name the real
cause, reports link their pictures relative to their folder, and outputs are written atomically and
world-readable."""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
from helpers import RIG_MEASUREMENTS, rig_spec

from warpdem.calib import load_measurements, load_spec
from warpdem.cli import main
from warpdem.errors import InputError

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"

RIG = '''
def run(params, fidelity, seed, out_dir, device):
    """A rig whose runs fail at moisture above {limit} (the failure a bad value gives at run time)."""
    if params.get("conditions", {{}}).get("moisture", 0.0) > {limit}:
        raise ValueError("static friction 9.0 is outside [0, 2]")
    return {{"angle_deg": 40.0 + 0.2 * params["static_friction_stalk_stalk"] + 0.01 * seed}}
'''


def _spec(tmp: Path, name="spec.toml", *, fidelity="smoke", procedure="rig:run", limit=-1.0, **kw) -> Path:
    """A spec in ``tmp`` whose procedure is ``rig.py`` of its own folder (failing above ``limit``)."""
    (tmp / "rig.py").write_text(RIG.format(limit=limit))
    return rig_spec(tmp, name, fidelity=fidelity, procedure=procedure, **kw)


def _json_error(capsys) -> dict:
    out = capsys.readouterr().out
    return json.loads(out)["error"]


# --- 1. the specification, checked at load ------------------------------------------------------


def test_misspelt_parameter_exits_2_at_load_naming_file_field_value_and_known_names(tmp_path, capsys):
    """A [parameters] name no procedure knows: exit 2 before any run, with the known names."""
    spec = _spec(
        tmp_path,
        procedure="warpdem.procedures.cylinder_lift:run_for_runner",
        parameter="static_friction_stalk_stal",
    )
    assert main(["compare", str(spec), str(tmp_path / "meas.csv")]) == 2
    err = capsys.readouterr().err
    assert str(spec) in err and "[parameters].static_friction_stalk_stal" in err
    assert "'static_friction_stalk_stalk'" in err and "rolling_friction_stalk_steel" in err
    assert not (tmp_path / "runs").exists()
    assert main(["compare", str(spec), str(tmp_path / "meas.csv"), "--json"]) == 2
    e = _json_error(capsys)
    assert e["type"] == "InputError" and e["exit_code"] == 2 and "static_friction_stalk_stal" in e["message"]


def test_unknown_fidelity_is_refused_at_load_with_the_presets(tmp_path):
    """fidelity = "smok" names the presets (and the likely one)."""
    with pytest.raises(InputError, match=r"\[model\].fidelity = 'smok'.*smoke"):
        load_spec(_spec(tmp_path, fidelity="smok"))


def test_fidelity_option_is_checked_too(tmp_path, capsys):
    """--fidelity smok is refused like the spec's own value."""
    spec = _spec(tmp_path)
    assert main(["compare", str(spec), str(tmp_path / "meas.csv"), "--fidelity", "smok"]) == 2
    assert "--fidelity = 'smok'" in capsys.readouterr().err


@pytest.mark.parametrize("procedure", ["os:system", "subprocess:run", "warpdem.cli:main"])
def test_procedure_from_an_untrusted_place_is_refused(tmp_path, procedure):
    """Only warpdem.procedures, the spec's folder or an entry point may provide a procedure."""
    with pytest.raises(InputError, match="warpdem.procedures, a module in the specification's folder"):
        load_spec(_spec(tmp_path, procedure=procedure))


def test_procedure_that_does_not_exist_is_refused(tmp_path):
    """A trusted module without the named function is refused at load."""
    with pytest.raises(InputError, match="has no function 'nope'"):
        load_spec(_spec(tmp_path, procedure="warpdem.procedures.cylinder_lift:nope"))


def test_own_folder_procedure_is_part_of_the_run_request(tmp_path):
    """A procedure of the spec's folder is accepted and its file's digest keys its runs."""
    spec = load_spec(_spec(tmp_path))
    req = spec.request("cylinder_lift", {"moisture": 30.0})
    path, digest = req["procedure_file"]
    assert Path(path) == (tmp_path / "rig.py").resolve()
    (tmp_path / "rig.py").write_text((tmp_path / "rig.py").read_text() + "\n# fixed\n")
    assert spec.request("cylinder_lift", {"moisture": 30.0})["procedure_file"][1] != digest


@pytest.mark.parametrize(
    "effect, match",
    [
        ('name = "liquid_brige"', "unknown effect.*did you mean 'liquid_bridge'"),
        ('name = "liquid_bridge"\nbridge_volum = 1e-9', "liquid_bridge.bridge_volum.*unknown parameter"),
        ('name = "air_drag"\ndrag_coefficient = -1.0', r"air_drag.drag_coefficient = -1.0 is not allowed"),
    ],
)
def test_effect_names_and_parameters_are_checked_at_load(tmp_path, effect, match):
    """Misspelt effect or parameter names and impossible constant values are refused at load."""
    path = _spec(tmp_path)
    path.write_text(path.read_text() + f"\n[[effects]]\n{effect}\n")
    with pytest.raises(InputError, match=match):
        load_spec(path)


def test_reversed_bounds_are_reported_as_reversed(tmp_path):
    """bounds = [0.9, 0.2] is named as reversed, not as a value outside them."""
    with pytest.raises(InputError, match=r"\[free\].mus.bounds = \[0.9, 0.2\].*reversed"):
        load_spec(_spec(tmp_path, bounds="[0.9, 0.2]"))


# --- 1. no verdict without runs -----------------------------------------------------------------


@pytest.mark.parametrize("command", ["compare", "diagnose", "calibrate"])
def test_every_run_failing_gives_no_verdict(tmp_path, capsys, command):
    """All runs fail: exit 3, the failed runs and their error listed, no verdict; --json: an error."""
    spec = _spec(tmp_path)
    args = [command, str(spec), str(tmp_path / "meas.csv"), "--quiet"]
    assert main(args) == 3
    captured = capsys.readouterr()
    assert "static friction 9.0 is outside [0, 2]" in captured.err and "no verdict" in captured.err
    assert "agrees" not in captured.out and "verdict:" not in captured.out
    assert main(args + ["--json"]) == 3
    e = _json_error(capsys)
    assert e["type"] == "RunsFailedError" and e["exit_code"] == 3 and e["command"] == command
    assert e["runs_failed"] == e["runs"] >= 4  # 2 moistures x 2 seeds (diagnose: x its candidates)
    assert e["failed"][0]["error"].endswith("static friction 9.0 is outside [0, 2]")
    assert e["failed"][0]["test"] == "cylinder_lift" and "moisture" in e["failed"][0]["conditions"]
    assert not (tmp_path / "spec.calibrated.toml").exists()


def test_some_runs_failing_gives_no_verdict(tmp_path, capsys):
    """Runs failing at the wet condition only: still no verdict, the failed ones named."""
    spec = _spec(tmp_path, limit=40.0)
    assert main(["compare", str(spec), str(tmp_path / "meas.csv"), "--json"]) == 3
    e = _json_error(capsys)
    assert e["runs"] == 4 and e["runs_failed"] == 2
    assert {f["conditions"]["moisture"] for f in e["failed"]} == {50.0}


def test_a_run_whose_response_is_not_a_number_gives_no_verdict(tmp_path, capsys):
    """A run that finished but could not measure the response the spec reads (NaN, with the
    procedure's reason, as a plate run whose side view has no slope) counts as failed: no verdict,
    the response and the reason named, never a mean over the seeds that happened to measure."""
    spec = _spec(tmp_path)
    (tmp_path / "rig.py").write_text(
        "def run(params, fidelity, seed, out_dir, device):\n"
        "    wet = params.get('conditions', {}).get('moisture', 0.0) > 40.0\n"
        "    out = {'angle_deg': float('nan') if wet and seed % 2 else 40.0 + 0.01 * seed}\n"
        "    if wet and seed % 2:\n"
        "        out['silhouette_error'] = 'side view: the largest region is only 3 px tall'\n"
        "    return out\n"
    )
    assert main(["compare", str(spec), str(tmp_path / "meas.csv"), "--json"]) == 3
    e = _json_error(capsys)
    assert e["type"] == "RunsFailedError" and e["runs_failed"] == 1 and e["runs"] == 4
    (f,) = e["failed"]
    assert f["conditions"]["moisture"] == 50.0 and f["seed"] % 2 == 1
    assert f["error"] == (
        "response 'angle_deg' (angle_deg) is nan, not a number: side view: "
        "the largest region is only 3 px tall"
    )


def test_library_comparison_text_gives_no_verdict_without_runs(tmp_path):
    """compare() (tolerant, for studies) says 'no verdict', never 'agrees', when runs are missing."""
    from warpdem.calib import compare

    spec = load_spec(_spec(tmp_path, limit=40.0))
    cmp = compare(spec, load_measurements(tmp_path / "meas.csv").summary())
    text = cmp.format_text()
    assert cmp.without_run == 1 and "no verdict" in text and "agrees" not in text
    assert cmp.to_dict()["without_run"] == 1


# --- 2. and 3. errors in every format, no tracebacks --------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "nope.usda"],
        ["measure", "angle", "nope.png"],
        ["measure", "uniformity", "nope"],
        ["compare", "nope.toml", "nope.csv"],
        ["calibrate", "nope.toml", "nope.csv"],
        ["study", "nope"],
        ["doe", "analyze", "nope.csv", "--response", "angle"],
        ["verify", "--device", "gpu0"],
        ["bench", "--device", "gpu0"],
        ["simulate", "nope.usda", "--fidelity", "smok"],
    ],
)
def test_json_errors_are_json_on_stdout(tmp_path, capsys, monkeypatch, argv):
    """With --json a load or usage error is one JSON object on stdout; exit 2."""
    monkeypatch.chdir(tmp_path)
    assert _exit_status(argv + ["--json"]) == 2
    e = _json_error(capsys)
    assert e["exit_code"] == 2 and e["message"] and e["command"].split()[0] == argv[0]


def _exit_status(argv) -> int:
    """main()'s status, also when argparse exits (a usage error)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_simulate_bad_device_is_a_clear_message(capsys):
    """--device gpu0: exit 2 naming the value and the allowed forms, no traceback."""
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(ASSETS / "cylinder_lift.usda"), "--device", "gpu0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'gpu0' is not a Warp device" in err and '"cuda:N"' in err and "Traceback" not in err


def test_calibrate_unknown_free_coefficient_is_a_clear_message(tmp_path, capsys):
    """--free nope: exit 2 naming the value and the spec's free coefficients, before any run."""
    spec = _spec(tmp_path)
    assert main(["calibrate", str(spec), str(tmp_path / "meas.csv"), "--free", "nope"]) == 2
    err = capsys.readouterr().err
    assert "'nope' is not a free coefficient" in err and "['mus']" in err
    assert not (tmp_path / "runs").exists()


# --- 4. messages that name the real cause -------------------------------------------------------


def _scene_copy(tmp: Path) -> Path:
    for f in ("cylinder_lift.usda", "materials.usda", "stalks.usda"):
        shutil.copy(ASSETS / f, tmp / f)
    return tmp / "cylinder_lift.usda"


def test_misspelt_referenced_usd_file_is_named_as_missing(tmp_path):
    """@./materails.usda@ is reported as a missing referenced file, not as an unbound material."""
    from warpdem.usd.load import load_stage

    scene = _scene_copy(tmp_path)
    scene.write_text(scene.read_text().replace("@./materials.usda@", "@./materails.usda@"))
    with pytest.raises(InputError, match=r"materails.usda@: no such file.*did you mean 'materials.usda'"):
        load_stage(scene)


def test_folder_given_as_scene_is_named_as_a_folder(tmp_path):
    """A directory is 'a folder, not a USD file', listing the scenes in it."""
    from warpdem.usd.load import load_stage

    _scene_copy(tmp_path)
    with pytest.raises(InputError, match=r"is a folder, not a USD file.*cylinder_lift.usda"):
        load_stage(tmp_path)


def test_misspelt_api_schema_is_refused(tmp_path):
    """apiSchemas = ["WarpDemWalAPI"] is refused with the likely name, not silently ignored."""
    from warpdem.usd.load import load_stage

    scene = _scene_copy(tmp_path)
    text = scene.read_text()
    assert '"WarpDemWallAPI"' in text
    scene.write_text(text.replace('"WarpDemWallAPI"', '"WarpDemWalAPI"', 1))
    with pytest.raises(InputError, match=r"apiSchemas = 'WarpDemWalAPI'.*did you mean 'WarpDemWallAPI'"):
        load_stage(scene)


def test_blank_moisture_cell_is_reported_as_a_blank_cell(tmp_path):
    """A blank moisture on one row of a test names the line and the column, not 'a single replicate'."""
    path = tmp_path / "m.csv"
    path.write_text(
        RIG_MEASUREMENTS.replace("cylinder_lift,50,angle_deg,46.0,2", "cylinder_lift,,angle_deg,46.0,2")
    )
    with pytest.raises(InputError, match=r"line 5, column 'moisture': blank"):
        load_measurements(path)


# --- 5. reports link their pictures; outputs are atomic and world-readable ----------------------


@pytest.mark.parametrize("absolute", [False, True])
def test_report_links_pictures_relative_to_its_folder(tmp_path, monkeypatch, absolute):
    """A figure under --out is linked relative to the report, for a relative and an absolute --out."""
    from warpdem.report import Report

    monkeypatch.chdir(tmp_path)
    out = (tmp_path / "out" / "job") if absolute else Path("out") / "job"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "a.png").write_bytes(b"\x89PNG")
    r = Report("T").figure(out / "figures" / "a.png", "a")
    md, html = r.write(out)
    assert "](figures/a.png)" in md.read_text() and 'src="figures/a.png"' in html.read_text()
    page = Path(html).resolve()
    monkeypatch.chdir("/")  # a browser resolves the link against the page's folder only
    assert (page.parent / "figures" / "a.png").is_file()


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_outputs_are_atomic_and_world_readable(tmp_path):
    """Reports, frames, run.json, .vtp and written specs are 0644 under umask 022, no temp files left."""
    from warpdem.io.frames import save_frames
    from warpdem.io.vtk import write_text_atomically, write_vtp
    from warpdem.report import Report

    old = os.umask(0o022)
    try:
        files = list(Report("T").text("x").write(tmp_path / "rep"))
        files.append(save_frames(tmp_path / "frames.npz", {"time": np.zeros(1)}))
        files.append(write_text_atomically(tmp_path / "run.json", "{}"))
        pos = np.zeros((2, 3), np.float32)
        files.append(write_vtp(tmp_path / "p.vtp", pos, {"radius": np.ones(2, np.float32)}))
        files.append(load_spec(_spec(tmp_path)).write(tmp_path / "cal.toml"))
    finally:
        os.umask(old)
    for f in files:
        assert _mode(Path(f)) == 0o644, f
    assert not [p for p in tmp_path.rglob(".*.tmp")]


def test_a_failed_atomic_write_leaves_nothing(tmp_path):
    """An error while writing leaves neither the target nor a temporary file."""
    from warpdem.io.records import atomic_file

    with pytest.raises(RuntimeError):
        with atomic_file(tmp_path / "x.json") as f:
            f.write("{")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
