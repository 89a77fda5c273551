"""The throwing machine's uniformity measurement: the result of a short run of
:func:`warpdem.procedures.throwing.run_throwing` pinned to the float (the numbers it gave before the
measurement's settings moved from Python into the asset)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pxr")

from warpdem.assets import asset_path  # noqa: E402

MACHINE = asset_path("throwing_machine.usda")

FAST = [  # tests/test_throwing.py's CI-size feed: 60 pieces over the first 2 s of travel, 3.5 s in all
    "Feed.count=60",
    f"Feed.rate={0.8 * 60 / 2549 * 10 / 2!r}",
    "PhysicsScene.endTime=3.5",
    "PhysicsScene.outputInterval=0.05",
]

# run_throwing(fidelity="smoke", overrides=FAST) before the measurement was in the asset (~30 s CPU)
PIN_UNIFORMITY = [32.63260477599362, -34.21510811264401, -45.455864322791115]
PIN_LENGTH = 1.3917030408978464
PIN_CENTRES = [3.863557268679142, 5.255260309576988, 6.646963350474834]
PIN_COUNTS = [[3, 3, 4, 2, 0], [1, 3, 10, 1, 0], [0, 1, 9, 3, 0]]
PIN_OUTLET = 2.200000047683716


@pytest.fixture(scope="module")
def fast_throw(tmp_path_factory):
    from warpdem.procedures.throwing import run_throwing

    out = tmp_path_factory.mktemp("throw_pin") / "run"
    return out, run_throwing(fidelity="smoke", overrides=FAST, out_dir=out)


def test_short_run_is_pinned(fast_throw):
    """The short run's uniformity, point length, centres, counts and outlet are exactly the pinned
    floats (the 3 points at 1/4, 1/2, 3/4 of the central 95 % of the landed extent, 5 cells, the
    automatic length for 40 pieces a point, the outlet at the auger flight's end)."""
    out, r = fast_throw
    u = r["uniformity"]
    assert r["uniformity_pct"] == PIN_UNIFORMITY
    assert r["mean_uniformity_pct"] == float(np.mean(PIN_UNIFORMITY))
    assert r["point_length_m"] == PIN_LENGTH and r["point_length_rule"] == "auto"
    assert u["point_centres_m"] == PIN_CENTRES
    assert u["cell_count"] == PIN_COUNTS
    assert u["outlet_m"] == PIN_OUTLET
    assert r["landed"] == 52 and r["bodies"] == 60
    assert json.loads((out / "result.json").read_text())["uniformity_pct"] == PIN_UNIFORMITY


# -- the measurement is the asset's ------------------------------------------------------------------
def test_measurement_read_from_the_asset():
    """The packaged machine's /World/MeasuringStrips is its measurement (WarpDemMeasurementAPI,
    instrument uniformity) with the paper's layout and the automatic length; the machine has no
    stage list (simulate runs it whole); the outlet is the auger flight's far end (y = 2.2 m)."""
    import warpdem.usd as wu
    from warpdem.usd.rig import INSTRUMENTS
    from warpdem.usd.uniformity_rig import UniformityMeasurement

    d = wu.load_stage(MACHINE)
    m = d.measurement
    assert isinstance(m, UniformityMeasurement) and not d.is_rig and "uniformity" in INSTRUMENTS
    assert (m.path, m.instrument, m.points, m.placement) == (
        "/World/MeasuringStrips",
        "uniformity",
        3,
        "landedExtent",
    )
    assert (m.landed_fraction, m.cells, m.point_length, m.pieces_per_point) == (0.95, 5, 0.0, 40)
    assert m.automatic and m.outlet_path == "/World/Machine/Auger/Flight" and m.outlet == PIN_OUTLET
    assert m.to_dict()["point_length_m"] == "auto" and m.responses() == ("mean_uniformity_pct",)
    e = wu.load_stage(MACHINE, ["MeasuringStrips.cells=4", "MeasuringStrips.pointLength=1.5"]).measurement
    assert (e.cells, e.point_length, e.automatic) == (4, 1.5, False)


def test_asset_is_what_the_generator_writes(tmp_path):
    """assets/throwing_machine.usda is what ``python -m warpdem.usd.assets throwing-machine`` writes
    with its defaults (the writer lives in warpdem.usd.machine_asset, re-exported by assets)."""
    from warpdem.usd import assets, machine_asset

    assert assets.write_throwing_machine is machine_asset.write_throwing_machine
    out = tmp_path / "throwing_machine.usda"
    assert assets.main(["throwing-machine", str(out)]) == 0
    assert out.read_text() == MACHINE.read_text()


def test_the_run_records_the_measurement(fast_throw):
    """result.json records the asset's measurement (the settings the run was measured with)."""
    import warpdem.usd as wu

    out, r = fast_throw
    assert r["measurement"] == wu.load_stage(MACHINE).measurement.to_dict()
    assert json.loads((out / "result.json").read_text())["measurement"]["cells"] == 5


def test_edited_measurement_changes_the_result(fast_throw):
    """Edited settings measure the same landing accordingly (measure_throwing is run_throwing's
    measurement): 4 cells and a fixed 1.2 m length give throwing_uniformity's values for those on
    the same centres; 4 points sit at k/5 of the extent; 10 pieces a point shorten the automatic
    points (40 reach the cap, the points' spacing); run_throwing's point_length= replaces the asset's."""
    import warpdem.usd as wu
    from warpdem.measure.uniformity import auto_point_length, landings_from_run, throwing_uniformity
    from warpdem.procedures.throwing import measure_throwing

    out, _ = fast_throw
    sets = ["MeasuringStrips.cells=4", "MeasuringStrips.pointLength=1.2"]
    res, rule = measure_throwing(out, wu.load_stage(MACHINE, sets).measurement)
    assert (res.point_length, rule) == (1.2, "given") and res.cell_count.shape == (3, 4)
    assert res.point_centres == PIN_CENTRES and res.outlet == PIN_OUTLET
    land = landings_from_run(out)
    ok = land.landed
    assert res.n_landed == ok.sum()
    ref = throwing_uniformity(
        land.position[ok], land.mass[ok], centres=PIN_CENTRES, point_length=1.2, n_cells=4, outlet=PIN_OUTLET
    )
    assert res.points == ref.points and res.points != PIN_UNIFORMITY
    x = land.position[ok, 0]
    lo, hi = np.quantile(x, [0.025, 0.975])
    four, _ = measure_throwing(out, wu.load_stage(MACHINE, ["MeasuringStrips.points=4"]).measurement)
    np.testing.assert_allclose(four.point_centres, lo + (hi - lo) * np.arange(1, 5) / 5, rtol=1e-15)
    assert len(four.points) == 4 and four.point_length == auto_point_length(x, 40, points=4)
    ten = wu.load_stage(MACHINE, ["MeasuringStrips.piecesPerPoint=10"]).measurement
    more, rule = measure_throwing(out, ten)
    assert more.point_length == auto_point_length(x, 10) < PIN_LENGTH and rule == "auto"
    given, rule = measure_throwing(out, wu.load_stage(MACHINE).measurement, point_length=1.0)
    assert (given.point_length, rule) == (1.0, "given") and given.point_centres == PIN_CENTRES


def test_measure_command_uses_the_recorded_settings(fast_throw, capsys):
    """``warpdem measure uniformity RUN`` of the procedure's run measures it as the procedure did
    (the recorded measurement: same Y, length, centres, outlet); an option replaces its setting."""
    from warpdem.cli import main

    out, r = fast_throw
    assert main(["measure", "uniformity", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["settings"] == "recorded" and d["points"] == PIN_UNIFORMITY
    assert (
        d["point_length_m"] == PIN_LENGTH
        and d["point_centres_m"] == PIN_CENTRES
        and d["outlet_m"] == PIN_OUTLET
    )
    assert main(["measure", "uniformity", str(out), "--json", "--cells", "4", "--point-length", "1.2"]) == 0
    e = json.loads(capsys.readouterr().out)
    assert len(e["cell_count"][0]) == 4 and e["point_length_m"] == 1.2 and e["point_centres_m"] == PIN_CENTRES


# -- refusals --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "setting, shown, allowed",
    [
        ("points=0", "0", r"must be an integer >= 1"),
        ("cells=1", "1", r"must be an integer >= 2"),
        ("placement=grid", "'grid'", r"must be one of \['landedExtent'\]"),
        ("landedFraction=0", "0.0", r"must be > 0 and <= 1"),
        ("landedFraction=1.5", "1.5", r"must be > 0 and <= 1"),
        ("pointLength=-1", "-1.0", r"must be >= 0 m \(0 = automatic\)"),
        ("pointLength=inf", "inf", r"must be a finite length >= 0 m"),
        ("piecesPerPoint=0", "0", r"must be an integer >= 1"),
    ],
)
def test_bad_settings_are_refused(setting, shown, allowed):
    """A bad measurement setting is refused naming the file, the prim, the attribute, the value and
    what is allowed."""
    import warpdem.usd as wu
    from warpdem.errors import InputError

    attr = setting.split("=")[0]
    pat = rf"throwing_machine\.usda: /World/MeasuringStrips\.warpdem:measure:{attr} = {shown}: {allowed}"
    with pytest.raises(InputError, match=pat):
        wu.load_stage(MACHINE, [f"MeasuringStrips.{setting}"])


def _copy_machine(tmp_path, old: str, new: str):
    import shutil

    for name in ("materials.usda", "stalks.usda"):
        shutil.copy(MACHINE.parent / name, tmp_path / name)
    text = MACHINE.read_text()
    assert old in text
    path = tmp_path / "machine.usda"
    path.write_text(text.replace(old, new))
    return path


def test_bad_outlet_and_instrument_placement_are_refused(tmp_path):
    """The outlet must be a Mesh collider; the uniformity instrument measures a stage without a
    stage list (a rig with one is refused), and another instrument on the machine needs one;
    run_throwing refuses a machine without the uniformity measurement before running it."""
    import warpdem.usd as wu
    from warpdem.errors import InputError
    from warpdem.procedures.throwing import run_throwing

    ground = _copy_machine(tmp_path, "outlet = </World/Machine/Auger/Flight>", "outlet = </World/Ground>")
    with pytest.raises(
        InputError,
        match=r"machine\.usda: /World/MeasuringStrips\.warpdem:measure:outlet = </World/Ground>: must target",
    ):
        wu.load_stage(ground)
    with pytest.raises(
        InputError, match=r"/World/MeasuringStrips\.apiSchemas = 'WarpDemMeasurementAPI': .*stage list"
    ):
        wu.load_stage(MACHINE, ["MeasuringStrips.instrument=touchdown"])
    with pytest.raises(
        InputError,
        match=r"/World/Measurement\.warpdem:measure:instrument = 'uniformity': measures a stage without",
    ):
        wu.load_stage(asset_path("cylinder_lift.usda"), ["Measurement.instrument=uniformity"])
    bare = _copy_machine(tmp_path, 'prepend apiSchemas = ["WarpDemMeasurementAPI"]', "")
    assert wu.load_stage(bare).measurement is None
    with pytest.raises(InputError, match=r"machine\.usda: a throwing machine needs a uniformity measurement"):
        run_throwing(asset=bare, out_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_given_point_length_is_recorded_as_applied():
    """run_throwing(point_length=1.0) on the automatic asset records the length it measured with,
    so that `warpdem measure uniformity RUN` (which reads the recorded settings) measures again with
    1.0 m, not the automatic length; without it the record keeps "auto", and point_length="auto"
    on an asset of fixed length records "auto", not the asset's length."""
    import argparse

    import warpdem.usd as wu
    from warpdem.commands.measure_uniformity import _options
    from warpdem.procedures.throwing import applied_measurement

    m = wu.load_stage(MACHINE).measurement
    given, auto = applied_measurement(m, 1.0, "given"), applied_measurement(m, PIN_LENGTH, "auto")
    assert given["point_length_m"] == 1.0 and auto["point_length_m"] == "auto"
    args = argparse.Namespace(
        travel_axis=None, outlet=None, point_length=None, cells=None, centres=None, spread=None, speed=None
    )
    assert _options(args, given)["point_length"] == 1.0
    assert _options(args, auto)["point_length"] == "auto"
    fixed = wu.load_stage(MACHINE, ["MeasuringStrips.pointLength=1.2"]).measurement
    assert applied_measurement(fixed, 1.2, "given")["point_length_m"] == 1.2
    assert applied_measurement(fixed, PIN_LENGTH, "auto")["point_length_m"] == "auto"


def test_a_simulated_machine_is_measured_by_its_scenes_measurement(fast_throw, tmp_path, capsys):
    """A throwing machine run by ``warpdem simulate`` has no result.json: ``warpdem measure
    uniformity`` takes the measurement of the scene its run.json names, so it measures the run as
    the procedure does (the same Y, centres, outlet), not with the by-mass defaults and outlet 0."""
    import shutil

    from warpdem.cli import main

    out, _ = fast_throw
    sim = tmp_path / "simulated"
    sim.mkdir()
    for name in ("frames.npz", "run.json"):
        shutil.copy(out / name, sim / name)
    assert main(["measure", "uniformity", str(sim), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["settings"] == "recorded" and d["points"] == PIN_UNIFORMITY
    assert d["point_centres_m"] == PIN_CENTRES and d["outlet_m"] == PIN_OUTLET
