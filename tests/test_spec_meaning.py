"""A number must mean what the user thinks it means (issue 16): a specification that reads a
condition the measurements lack is refused (``moisture_pct`` / ``moisture_%`` are read as
``moisture``); the seed-scatter prior ``sim_sd`` is keyed by test and response; ``calibrate`` and
``compare`` count the degrees of freedom one way and say how; a moisture law acts on the material
it names. Fast: specification loading and validation, constructed residuals, no DEM run."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from warpdem.calib import load_measurements, load_spec
from warpdem.calib.compare import (
    compare,
    comparison_from_arrays,
    degrees_of_freedom,
    fitted_coefficients,
)
from warpdem.calib.evaluator import Evaluator, pooled_sim_uncertainty
from warpdem.calib.spec import EffectSpec, run_condition
from warpdem.calib.spec_check import trust_procedures
from warpdem.errors import InputError, SceneError
from warpdem.scene import Material, Scene

trust_procedures("test_spec_meaning")


def recorder(params, fidelity, seed, out_dir, device):
    """A procedure that simulates nothing: it enables its effects on a scene of "hull" and "steel"
    (as a procedure's scene building does) and returns them with the materials' densities."""
    scene = _scene("hull", "steel")
    conditions = params.get("conditions", {})
    for e in params.get("effects", []):
        scene.add_effect(e["name"], conditions=conditions, **e["params"])
    return {"effects": params.get("effects", []), "density": [m.density for m in scene.materials]}


recorder.materials = ("hull", "steel")


def undeclared(params, fidelity, seed, out_dir, device):
    """:func:`recorder` without its ``materials``: checked only when the scene is built."""
    return recorder(params, fidelity, seed, out_dir, device)


def _meas(tmp: Path, header: str = "moisture", rows=None) -> Path:
    rows = rows or [
        ("cylinder_lift", 30, 40.0, 1),
        ("cylinder_lift", 30, 41.0, 2),
        ("cylinder_lift", 50, 45.0, 1),
        ("cylinder_lift", 50, 46.0, 2),
    ]
    lines = [f"test,{header},response,value,replicate"]
    lines += [f"{t},{h},angle_deg,{v},{r}" for t, h, v, r in rows]
    path = tmp / "meas.csv"
    path.write_text(f"# units: {header} = %\n" + "\n".join(lines) + "\n")
    return path


def _spec(tmp: Path, body: str, name: str = "spec.toml") -> Path:
    path = tmp / name
    path.write_text(body)
    return path


LAW = """\
[model]
seeds = 1
[tests.cylinder_lift]
[free]
mus = 0.45
[parameters]
static_friction_stalk_stalk = "mus"
[[effects]]
name = "moisture_restitution"
slope = -0.5
"""


# --- 1. the conditions a specification reads are the measurements' ------------------------------


def test_a_moisture_law_on_measurements_without_moisture_is_refused_naming_all(tmp_path):
    """A moisture law with a file whose moisture column has another name: refused before any run,
    naming the condition, the effect, the measurement file and the columns it has."""
    summary = load_measurements(_meas(tmp_path, "water_content")).summary()
    spec = load_spec(_spec(tmp_path, LAW))
    with pytest.raises(InputError) as exc:
        Evaluator(spec, summary, cache=tmp_path / "runs")
    msg = str(exc.value)
    for part in ("'moisture'", "moisture_restitution", "meas.csv", "'water_content'", "spec.toml"):
        assert part in msg, msg


@pytest.mark.parametrize("column", ["moisture_pct", "moisture_%"])
def test_moisture_pct_and_percent_columns_are_read_as_moisture(tmp_path, column):
    """``moisture_pct`` and ``moisture_%`` are stated aliases of ``moisture``: the law sees the
    measured moisture (in the run's request), and the unit follows the column."""
    m = load_measurements(_meas(tmp_path, column))
    assert m.conditions == ["moisture"] and m.aliases == {column: "moisture"}
    assert m.units["moisture"] == "%" and m.columns[1] == column
    summary = m.summary()
    spec = load_spec(_spec(tmp_path, LAW))
    ev = Evaluator(spec, summary, cache=tmp_path / "runs")
    reqs = [per[0].params for per in ev.run_specs(spec, spec.values())]
    assert [r["conditions"] for r in reqs] == [{"moisture": 30.0}, {"moisture": 50.0}]


def test_a_file_with_moisture_and_its_alias_is_refused(tmp_path):
    path = tmp_path / "meas.csv"
    path.write_text(
        "test,moisture,moisture_pct,response,value,replicate\ncylinder_lift,30,30,angle_deg,40,1\n"
    )
    with pytest.raises(InputError, match=r"meas.csv, line 1: columns 'moisture_pct' and 'moisture'"):
        load_measurements(path)


def test_an_aliased_columns_bad_cell_is_named_by_the_files_own_column(tmp_path):
    path = tmp_path / "meas.csv"
    path.write_text("test,moisture_pct,response,value,replicate\ncylinder_lift,3O,angle_deg,40,1\n")
    with pytest.raises(InputError, match=r"line 2, column 'moisture_pct': '3O'"):
        load_measurements(path)


def test_an_expression_reading_a_condition_the_file_lacks_is_refused(tmp_path):
    """A name in an expression that is neither a free coefficient nor a column: refused naming the
    expression's place, the file and its columns."""
    body = LAW.replace('"mus"', '"mus + 0.001 * diameter"')
    summary = load_measurements(_meas(tmp_path)).summary()
    with pytest.raises(InputError) as exc:
        Evaluator(load_spec(_spec(tmp_path, body)), summary, cache=tmp_path / "runs")
    msg = str(exc.value)
    assert "[parameters].static_friction_stalk_stalk" in msg and "'diameter'" in msg
    assert "meas.csv" in msg and "'moisture'" in msg


def test_a_moisture_law_on_a_test_whose_moisture_is_blank_is_refused(tmp_path):
    """Blank on every row of a test is "does not apply": a moisture law would see no moisture there."""
    rows = [
        ("cylinder_lift", 30, 40.0, 1),
        ("cylinder_lift", 30, 41.0, 2),
        ("plate_draw", "", 25.0, 1),
        ("plate_draw", "", 26.0, 2),
    ]
    summary = load_measurements(_meas(tmp_path, rows=rows)).summary()
    spec = load_spec(
        _spec(tmp_path, LAW.replace("[tests.cylinder_lift]", "[tests.cylinder_lift]\n[tests.plate_draw]"))
    )
    with pytest.raises(InputError, match=r"blank on every row of test plate_draw"):
        Evaluator(spec, summary, cache=tmp_path / "runs")


def test_an_added_moisture_law_is_refused_too_and_a_spec_reading_nothing_is_accepted(tmp_path):
    """A baseline that reads no condition works with a file without moisture; a moisture law added
    to it later (a diagnosis candidate, calibrate --add) is refused before its runs."""
    summary = load_measurements(_meas(tmp_path, "water_content")).summary()
    spec = load_spec(_spec(tmp_path, LAW.split("[[effects]]")[0]))
    ev = Evaluator(spec, summary, cache=tmp_path / "runs")
    assert len(ev.run_specs(spec, spec.values())) == 2
    added = spec.with_effect(EffectSpec("moisture_density", {}))
    with pytest.raises(InputError, match=r"moisture_density.*'moisture'.*water_content"):
        ev.run_specs(added, added.values())


# --- 2. sim_sd keyed by test and response -------------------------------------------------------

SIM_SD = """\
[model]
sim_sd = {{ angle_deg = 5.0 }}
{tests}
"""


def test_sim_sd_per_test_and_response_with_the_old_form_as_the_default(tmp_path):
    """[tests.NAME].sim_sd gives a test's own prior; [model].sim_sd stays every test's."""
    tests = "[tests.cylinder_lift]\nsim_sd = { angle_deg = 3.1 }\n[tests.plate_draw]\n"
    spec = load_spec(_spec(tmp_path, SIM_SD.format(tests=tests)))
    assert spec.sim_sd_of("cylinder_lift", "angle_deg") == 3.1
    assert spec.sim_sd_of("plate_draw", "angle_deg") == 5.0
    summary = pd.DataFrame({"test": ["cylinder_lift", "plate_draw"], "response": ["angle_deg"] * 2})
    n = np.array([1, 1])
    no_scatter = [(np.array([np.nan, np.nan]), n)]
    u = pooled_sim_uncertainty(summary, no_scatter, n, spec.sim_sd, spec.sim_sd_dof)
    assert u == pytest.approx([3.1, 5.0])
    again = load_spec(_spec(tmp_path, spec.to_toml(), "again.toml"))
    assert again.sim_sd == spec.sim_sd == {"angle_deg": 5.0, "cylinder_lift.angle_deg": 3.1}
    old = load_spec(
        _spec(tmp_path, SIM_SD.format(tests="[tests.cylinder_lift]\n[tests.plate_draw]\n"), "old.toml")
    )
    assert old.sim_sd_of("cylinder_lift", "angle_deg") == old.sim_sd_of("plate_draw", "angle_deg") == 5.0


@pytest.mark.parametrize(
    "body, match",
    [
        (
            "[model]\nsim_sd = { angle_dg = 3 }\n[tests.cylinder_lift]\n",
            r"\[model\].sim_sd.angle_dg = 3 is not allowed: 'angle_dg' is not a response of the tests; "
            r"known: \['angle_deg'\]; did you mean 'angle_deg'",
        ),
        (
            "[tests.cylinder_lift]\nsim_sd = { throw_distance_m = 3 }\n",
            r"\[tests.cylinder_lift\].sim_sd.throw_distance_m = 3 is not allowed: 'throw_distance_m' is "
            r"not a response of test cylinder_lift; its responses: \['angle_deg'\]",
        ),
        (
            "[model]\nsim_sd = { cylinder_lift.angle_deg = 3 }\n[tests.cylinder_lift]\n",
            r"a test's own goes in its table: \[tests.cylinder_lift\] sim_sd = \{ angle_deg = \.\.\. \}",
        ),
        (
            "[tests.cylinder_lift]\nsim_sd = { angle_deg = 0 }\n",
            r"sim_sd.angle_deg = 0 is not allowed: expected a finite",
        ),
        (
            "[tests.cylinder_lift]\nsim_sdd = 3\n",
            r"unknown key; known: procedure, responses, parameters, sim_sd",
        ),
    ],
)
def test_a_sim_sd_naming_an_unknown_test_or_response_is_refused_with_the_known(tmp_path, body, match):
    with pytest.raises(InputError, match="spec.toml") as exc:
        load_spec(_spec(tmp_path, body))
    assert re.search(match, str(exc.value)), str(exc.value)


# --- 3. one definition of the degrees of freedom ------------------------------------------------


def _summary(n: int) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "test": ["cylinder_lift"] * n,
            "moisture": np.linspace(25.0, 55.0, n),
            "response": ["angle_deg"] * n,
            "n": [3] * n,
            "mean": np.linspace(30.0, 40.0, n),
            "sd": [1.0] * n,
            "u": [0.5] * n,
        }
    )


def test_dof_is_residuals_minus_fitted_coefficients_and_says_so():
    """8 conditions, one without a run, 3 fitted coefficients: dof = 7 − 3 = 4, stated with the
    numbers in the text and the JSON."""
    s = _summary(8)
    sim = s["mean"].to_numpy() + 0.3
    sim[2] = np.nan
    cmp = comparison_from_arrays(s, sim, np.full(8, 0.2), np.full(8, 2), ["moisture"], fitted=("a", "b", "c"))
    assert cmp.dof == 4
    text = "dof = 7 residuals − 3 fitted coefficients (a, b, c) = 4"
    assert text in cmp.format_text()
    d = cmp.to_dict()
    assert d["dof"] == 4 and d["dof_definition"] == text and d["n_residuals"] == 7 and d["n_fitted"] == 3
    assert degrees_of_freedom(7, 3).value == 4


class _Linear:
    """A stand-in evaluator: eta = base + slopes . theta at every condition, no scatter, no runs."""

    def __init__(self, spec, summary):
        self.spec, self.summary = spec, summary.reset_index(drop=True)
        self.condition_columns = ["moisture"]
        self.runs = self.cached = 0
        x = self.summary["moisture"].to_numpy() / 50
        self.basis = {"a": np.ones_like(x), "b": x, "c": x**2, "d": np.sin(3 * x), "e": np.cos(5 * x)}

    def evaluate(self, points):
        mean = np.array([sum(p.values[k] * self.basis[k] for k in self.basis) for p in points])
        return mean, np.full(mean.shape, np.nan), np.ones(mean.shape, int)

    def sim_uncertainty(self, sd, n, rows=None):
        return np.full(len(self.summary), 0.3)

    def with_spec(self, spec):
        return self  # eta does not depend on the spec


def test_calibrate_and_compare_of_its_spec_give_the_same_dof(tmp_path):
    """The issue's case: 8 conditions, a spec with 5 free coefficients, 3 of them fitted
    (--free a,b,c): calibrate said dof 5, compare of the calibrated spec 3; now both 8 − 3 = 5."""
    from warpdem.calib.calibrate import calibrate, waterfall_step

    body = "[tests.cylinder_lift]\n[free]\n" + "".join(f"{k} = 0.5\n" for k in "abcde")
    spec = load_spec(_spec(tmp_path, body))
    summary = _summary(8)
    fit = calibrate(spec, summary, evaluator=_Linear(spec, summary), free=["a", "b", "c"])
    assert fit.dof == 5 and fit.to_dict()["dof_definition"].startswith("dof = 8 residuals − 3 fitted")
    out = fit.spec
    out.waterfall = [waterfall_step(fit, "baseline")]
    written = load_spec(_spec(tmp_path, out.to_toml(), "cal.toml"))
    assert fitted_coefficients(written) == ("a", "b", "c")
    cmp = compare(written, summary, evaluator=_Linear(written, summary))
    assert cmp.dof == fit.dof == 5
    assert "dof = 8 residuals − 3 fitted coefficients (a, b, c) = 5" in cmp.format_text()
    # an older calibrated file: its row gives only the number; a spec no calibration wrote: all
    written.waterfall = [{"step": "baseline", "n_free": 3}]
    assert fitted_coefficients(written) == 3
    written.waterfall = []
    assert fitted_coefficients(written) == tuple("abcde")


# --- 4. the material of a moisture law ----------------------------------------------------------


def _scene(*names: str) -> Scene:
    scene = Scene()
    for n in names:
        scene.add_material(Material(n, 1000.0, 0.3, youngs_modulus=1e7))
    for a in names:
        for b in names:
            if a <= b:
                scene.set_interaction(a, b, friction=0.4, rolling_friction=0.07, restitution=0.5)
    return scene


def test_a_moisture_law_acts_on_stalk_by_default_and_refuses_a_scene_without_it():
    scene = _scene("steel", "stalk")
    scene.add_effect("moisture_density", conditions={"moisture": 50.0}, swelling=1.0)
    assert [m.density for m in scene.materials] == [1000.0, 1500.0]
    with pytest.raises(SceneError) as exc:
        _scene("steel", "hull").add_effect("moisture_density", conditions={"moisture": 50.0}, swelling=1.0)
    msg = str(exc.value)
    assert "'stalk'" in msg and "['steel', 'hull']" in msg and 'material = "..."' in msg


def test_a_moisture_law_names_its_material():
    from warpdem.effects.materials import on_material

    law = on_material("moisture_density", "hull")
    scene = _scene("steel", "hull")
    scene.add_effect(law.name, conditions={"moisture": 50.0}, swelling=1.0)
    assert [m.density for m in scene.materials] == [1000.0, 1500.0]
    with pytest.raises(SceneError, match=r"moisture_density\]\.material = 'hull'.*\['steel', 'stalk'\]"):
        _scene("steel", "stalk").add_effect(law.name, conditions={"moisture": 50.0}, swelling=1.0)
    with pytest.raises(SceneError, match="only a property law"):
        on_material("liquid_bridge", "hull")


MATERIAL = """\
[model]
seeds = 1
[tests.cylinder_lift]
procedure = "{procedure}"
responses = {{ angle_deg = "angle_deg" }}
[[effects]]
name = "{effect}"
{param}
material = {material}
"""


@pytest.mark.parametrize(
    "procedure, effect, material, match",
    [
        (
            "warpdem.procedures.cylinder_lift:run_for_runner",
            "moisture_density",
            '"hull"',
            r"\[\[effects\]\] moisture_density.material = 'hull' is not allowed: the scene of test "
            r"cylinder_lift has no such material; its materials: \['stalk', 'steel'\]",
        ),
        (
            "test_spec_meaning:recorder",
            "moisture_density",
            '"stalk"',
            r"its materials: \['hull', 'steel'\]",
        ),
        (
            "test_spec_meaning:recorder",
            "liquid_bridge",
            '"hull"',
            r"liquid_bridge.material = 'hull' is not allowed: only a property law acts on one material",
        ),
        (
            "test_spec_meaning:recorder",
            "moisture_density",
            "3",
            r"material = 3 is not allowed: expected the name",
        ),
    ],
)
def test_a_laws_material_is_checked_at_load(tmp_path, procedure, effect, material, match):
    param = "swelling = 0.2" if effect == "moisture_density" else "bridge_volume = 1e-9"
    body = MATERIAL.format(procedure=procedure, effect=effect, param=param, material=material)
    with pytest.raises(InputError, match=match):
        load_spec(_spec(tmp_path, body))


def test_a_laws_material_reaches_the_run_and_its_key(tmp_path):
    """The named material is in the run's request (its cache key) and the run enables the law on
    that material; a law that names none keeps its request (and its cached runs) as before."""
    from warpdem import effects as registry

    body = MATERIAL.format(
        procedure="test_spec_meaning:recorder",
        effect="moisture_density",
        param="swelling = 1.0",
        material='"hull"',
    )
    spec = load_spec(_spec(tmp_path, body))
    assert spec.effects[0].material == "hull" and 'material = "hull"' in spec.to_toml()
    req = spec.request("cylinder_lift", {"moisture": 50.0})
    assert req["effects"] == [{"name": "moisture_density", "params": {"swelling": 1.0}, "material": "hull"}]
    out = run_condition(req, "smoke", 0, None, "cpu")
    assert [e["name"] for e in out["effects"]] == ["moisture_density@hull"]
    assert out["density"] == pytest.approx([1500.0, 1000.0])
    # registered only while the run lasted: never a candidate of a diagnosis
    assert "moisture_density@hull" not in registry.names()
    # a law that names no material keeps its request (and its cached runs) as before
    builtin = body.replace("test_spec_meaning:recorder", "warpdem.procedures.cylinder_lift:run_for_runner")
    plain = load_spec(_spec(tmp_path, builtin.replace('material = "hull"\n', ""), "plain.toml"))
    assert plain.request("cylinder_lift", {"moisture": 50.0})["effects"] == [
        {"name": "moisture_density", "params": {"swelling": 1.0}}
    ]


def test_a_law_naming_no_material_on_a_scene_without_stalk_is_refused(tmp_path):
    """At load where the procedure says its materials; else when its scene is built."""
    body = MATERIAL.format(
        procedure="test_spec_meaning:recorder",
        effect="moisture_density",
        param="swelling = 1.0",
        material='"hull"',
    ).replace('material = "hull"\n', "")
    with pytest.raises(InputError, match=r"names no material, so it acts on 'stalk'.*\['hull', 'steel'\]"):
        load_spec(_spec(tmp_path, body))
    spec = load_spec(_spec(tmp_path, body.replace(":recorder", ":undeclared"), "undeclared.toml"))
    with pytest.raises(SceneError, match=r"'stalk'.*\['hull', 'steel'\]"):
        run_condition(spec.request("cylinder_lift", {"moisture": 50.0}), "smoke", 0, None, "cpu")
