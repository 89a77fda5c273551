"""Compare, diagnose, calibrate, synth (warpdem.calib): the statistical core on an analytic stand-in
simulator (fast, deterministic), the real simulator's adapter at smoke fidelity, and bad input."""

from __future__ import annotations

import json
import math
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest

from warpdem.calib import calibrate, compare, diagnose, load_measurements, load_spec, synth
from warpdem.calib.diagnose import collinearity, nested_linear, score_statistics
from warpdem.cli import main
from warpdem.errors import InputError
from warpdem.procedures.registry import declare_whole_request

MOISTURES = [26.47, 32.01, 39.61, 46.79, 52.13]
REPO = Path(__file__).resolve().parents[1]


# --- the analytic stand-in simulator (tests only; the CLI always runs what the spec names) ------


def standin(request, fidelity, seed, out_dir, device):
    """Algebraic stand-in for the three tests: angle / uniformity as smooth functions of the paper's
    factors and of the effects' parameters, each effect with its own signature across the tests,
    plus a seed-dependent scatter of 0.3."""
    test = request["test"]
    H = request["conditions"].get("moisture", 0.0) / 100
    p = request["parameters"]
    mus = p.get("static_friction_stalk_stalk", 0.45)
    mur = p.get("rolling_friction_stalk_stalk", 0.075)
    muw = p.get("static_friction_stalk_steel", 0.45)
    e = p.get("restitution_stalk_stalk", 0.5)
    eff = {x["name"]: x["params"] for x in request["effects"]}
    lb = eff.get("liquid_bridge", {}).get("bridge_volume", 0.0) / 1e-9
    jkr = eff.get("jkr_cohesion", {}).get("surface_energy", 0.0) / 0.1
    sj = eff.get("linear_cohesion", {}).get("cohesion_energy_density", 0.0) / 5e4
    cd = eff.get("air_drag", {}).get("drag_coefficient", 0.0)
    rho = 1 + eff.get("moisture_density", {}).get("swelling", 0.0) * H
    e += eff.get("moisture_restitution", {}).get("slope", 0.0) * H
    muw += eff.get("moisture_wall_friction", {}).get("slope", 0.0) * H
    mur += eff.get("moisture_rolling_friction", {}).get("slope", 0.0) * H
    epsd = eff.get("epsd_rolling", {}).get("enabled", 0.0)
    point = int(request["conditions"].get("point", 0))
    rng = np.random.default_rng([seed, int(1e4 * H), zlib.crc32(test.encode()), point])

    def sat(c):
        return c / (1 + 0.1 * c)

    if test == "cylinder_lift":
        v = 15 + 30 * math.tanh(mus) + 40 * mur + 12 * muw + 8 * sat(lb) + 10 * sat(jkr) + 9 * sat(sj)
        return {"angle_deg": v + 2 * epsd - 2 * (rho - 1) + rng.normal(0, 0.3)}
    if test == "plate_draw":
        v = 5 + 10 * mus + 2 * mur + 4 * muw + 14 * sat(lb) + 6 * sat(jkr) + 3 * sat(sj)
        return {"angle_deg": v + 0.5 * epsd - (rho - 1) + rng.normal(0, 0.3)}
    if test == "throwing":
        # drag costs more at the far measuring points (the pieces fly longer), less for wet, heavy ones
        drag = cd * (2 + 3 * max(point, 1)) * (1 - 0.5 * H)
        return {"uniformity_pct": 70 + 10 * e - drag + 3 * mus + 4 * (rho - 1) + rng.normal(0, 0.3)}
    raise ValueError(test)


declare_whole_request(standin)  # it takes the request: effects, conditions, parameters

BASE = """
[model]
fidelity = "smoke"
seeds = 2
base_seed = {base_seed}
executor = "serial"
cache = "runs"
{files}

[tests.cylinder_lift]
procedure = "test_calib:standin"
responses = {{ angle_deg = "angle_deg" }}
[tests.plate_draw]
procedure = "test_calib:standin"
responses = {{ angle_deg = "angle_deg" }}
[tests.throwing]
procedure = "test_calib:standin"
responses = {{ uniformity_pct = "uniformity_pct" }}

[parameters]
static_friction_stalk_stalk = "mus"
rolling_friction_stalk_stalk = "mur"

[free]
mus = {{ value = 0.45, bounds = [0.1, 1.5], step = 0.02 }}
mur = {{ value = 0.075, bounds = [0.0, 0.5], step = 0.01 }}
"""


def _specs(tmp: Path, hidden: str, tests, files: str = "", noise: float = 0.5):
    extra = "\n[synth.conditions.throwing]\npoint = [1, 2, 3]\n" if "throwing" in tests else ""
    """(truth spec path, baseline spec path) in ``tmp``; ``hidden``: [[effects]] TOML of the truth."""
    synth_table = (
        f"""
[synth]
tests = {json.dumps(list(tests))}
moisture = {MOISTURES}
replicates = 3
noise_sd = {{ angle_deg = {noise}, uniformity_pct = {noise} }}
seed = 3
"""
        + extra
    )
    truth = tmp / "truth.toml"
    truth.write_text(BASE.format(base_seed=100, files=files) + hidden + synth_table)
    base = tmp / "baseline.toml"
    base.write_text(BASE.format(base_seed=0, files=files))
    return truth, base


def _story(tmp: Path, hidden: str, tests, files: str = "", add: bool = True):
    truth, base = _specs(tmp, hidden, tests, files)
    synth(load_spec(truth), tmp / "meas.csv")
    summary = load_measurements(tmp / "meas.csv").summary()
    fit = calibrate(load_spec(base), summary)
    before = compare(fit.spec, summary)
    diag = diagnose(fit.spec, summary)
    out = {"fit": fit, "before": before, "diag": diag, "summary": summary}
    if add and diag.verdict == "effect_found":
        from warpdem.calib.diagnose import candidates_for

        c = candidates_for(fit.spec, summary, [diag.group[0]])[0]
        fit2 = calibrate(fit.spec.with_effect(c.effect_spec(), [c.free(0.0)]), summary)
        out["after"] = compare(fit2.spec, summary)
        out["fit2"] = fit2
    return out


LB_HIDDEN = """
[[effects]]
name = "liquid_bridge"
bridge_volume = "2e-9 * moisture / 100"
"""


# --- the statistical core ----------------------------------------------------------------------


def test_score_statistic_predicts_the_refit_and_flags_the_aor_only_confound():
    """The anchors' toy (§3.6): with AoR only, cohesion ∝ MC and rolling friction ∝ MC have the same
    projected score (|cos| = 1); adding the drawdown test separates them, and the projected LM is
    the chi^2 drop of the linear nested refit."""
    mc = np.repeat(np.linspace(5, 35, 7), 3)
    rng = np.random.default_rng(1)
    coh_true = 0.9 * (mc / 35) ** 1.5

    def aor(mus, mur, coh):
        return 15 + 30 * np.tanh(2 * mus) + 40 * mur + 10 * coh

    def draw(mus, mur, coh):
        return 5 + 10 * mus + 2 * mur + 12 * coh

    sigma = 0.7
    y_aor = aor(0.4, 0.15, coh_true) + rng.normal(0, sigma, mc.size)
    y_dd = draw(0.4, 0.15, coh_true) + rng.normal(0, sigma, mc.size)
    for tests in (["aor"], ["aor", "dd"]):
        fns = {"aor": aor, "dd": draw}
        ys = {"aor": y_aor, "dd": y_dd}
        y = np.concatenate([ys[t] for t in tests])

        def model(mus, mur, a=0.0, b=0.0, fns=fns, tests=tests):
            return np.concatenate([fns[t](mus, mur + b * mc / 35, a * mc / 35) for t in tests])

        from scipy.optimize import least_squares

        th = least_squares(lambda t, y=y: (y - model(*t)) / sigma, [0.4, 0.1]).x
        eta = model(*th)
        h = 1e-6
        J0 = (
            np.stack([(model(th[0] + h, th[1]) - eta) / h, (model(th[0], th[1] + h) - eta) / h], axis=1)
            / sigma
        )
        Jk = np.stack([(model(*th, a=h) - eta) / h, (model(*th, b=h) - eta) / h], axis=1) / sigma
        r = (y - eta) / sigma
        sc = score_statistics(r, J0, Jk)
        cos = collinearity(sc["J_tilde"])[0, 1]
        for k in range(2):
            nl = nested_linear(r, J0, Jk[:, k], np.full(len(y), sigma))
            assert sc["lm"][k] == pytest.approx(nl["chi2_base"] - nl["chi2"], rel=1e-6)
        if tests == ["aor"]:
            assert cos > 0.999
            assert sc["lm"][0] == pytest.approx(sc["lm"][1], rel=1e-3)
        else:
            assert cos < 0.95
            assert sc["lm"][0] > 1.5 * sc["lm"][1]


# --- the workflow on the stand-in ---------------------------------------------------------------


def test_hidden_liquid_bridge_is_found_and_adding_it_brings_the_error_into_the_noise(tmp_path):
    """Liquid-bridge cohesion rising with moisture, two tests x five moistures x 3 replicates: the
    baseline fails, liquid_bridge ranks first, and with it the RMSE falls >= 3x and chi2/dof < 2."""
    s = _story(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    assert s["before"].failing >= 5
    d = s["diag"]
    assert d.verdict == "effect_found", d.to_dict()
    assert d.candidates[0]["effect"] == "liquid_bridge"
    assert d.candidates[0]["plausible"] and d.candidates[0]["delta_bic"] < -10
    # the winner's moisture law: the truth's is linear, and the data support linear
    assert [f["form"] for f in d.forms] == ["linear", "hinge", "saturating"]
    assert d.forms[0]["supported"] == "linear"
    assert s["before"].rmse / s["after"].rmse >= 3
    assert s["fit2"].chi2_dof < 2
    phi = s["fit2"].values["phi_liquid_bridge"]
    assert phi == pytest.approx(2e-9, rel=0.2)


def test_hidden_air_drag_in_the_throw_is_found(tmp_path):
    """Air drag that only the throw feels (cylinder + throwing data): air_drag ranks first."""
    hidden = '\n[[effects]]\nname = "air_drag"\ndrag_coefficient = 1.0\n'
    s = _story(tmp_path, hidden, ["cylinder_lift", "throwing"])
    d = s["diag"]
    assert d.candidates[0]["effect"] == "air_drag", [c["effect"] for c in d.candidates]
    assert d.verdict == "effect_found"
    assert d.candidates[0]["plausible"] and d.candidates[0]["fitted"] == pytest.approx(1.0, rel=0.2)
    assert s["before"].rmse / s["after"].rmse >= 3
    assert s["fit2"].chi2_dof < 2


def test_null_case_flags_nothing(tmp_path):
    """Truth = baseline: the diagnosis says nothing is missing."""
    s = _story(tmp_path, "", ["cylinder_lift", "plate_draw"], add=False)
    assert s["diag"].verdict == "nothing_missing", s["diag"].to_dict()["candidates"][:2]
    assert s["before"].chi2_dof < 3


def test_one_test_type_says_indistinguishable_and_names_the_separating_test(tmp_path):
    """Cylinder-lifting data only: the moisture-proportional candidates are collinear; the tool says
    so and names a test (of the spec, unmeasured) that would separate the two best."""
    s = _story(tmp_path, LB_HIDDEN, ["cylinder_lift"], add=False)
    d = s["diag"]
    assert d.verdict == "indistinguishable", d.verdict
    assert "liquid_bridge" in d.group and len(d.group) >= 2
    assert d.separating and d.separating[0]["test"] == "plate_draw"
    assert d.separating[0]["cos"] < 0.95


USER_EFFECT = '''
"""A user's effect: stalk-stalk rolling friction rising with moisture, mu_r(H) = mu_r0 + slope H."""
import dataclasses
from warpdem.effects import Effect, Parameter


def _apply(scene, params, conditions):
    h = float(conditions.get("moisture", 0.0)) / 100
    key = ("stalk", "stalk")
    inter = scene.interactions[key]
    scene.interactions[key] = dataclasses.replace(
        inter, rolling_friction=inter.rolling_friction + params["slope"] * h
    )


MOISTURE_ROLLING = Effect(
    name="moisture_rolling_friction",
    kind="property",
    parameters=(Parameter("slope", "1/(unit moisture)", 0.0, (0.0, 0.5), (-1.0, 1.0), "d mu_r / dH"),),
    description="rolling friction rising with moisture",
    apply=_apply,
)
'''


def test_a_users_effect_file_as_hidden_truth_is_found(tmp_path):
    """A user-written effect (a file here, not in the catalogue), registered as a candidate through
    the spec's effect_files, is found when it is the hidden truth."""
    (tmp_path / "my_effect.py").write_text(USER_EFFECT)
    files = 'effect_files = ["my_effect.py"]'
    hidden = '\n[[effects]]\nname = "moisture_rolling_friction"\nslope = 0.3\n'
    s = _story(tmp_path, hidden, ["cylinder_lift", "plate_draw"], files=files, add=False)
    d = s["diag"]
    assert d.candidates[0]["effect"] == "moisture_rolling_friction", [c["effect"] for c in d.candidates]
    assert d.verdict == "effect_found"
    assert d.candidates[0]["fitted"] == pytest.approx(0.3, rel=0.25)


def test_cli_json_outputs(tmp_path, capsys):
    """compare, diagnose and calibrate --json give the documented keys; calibrate --add writes a
    spec with the error waterfall; synth writes a loadable file."""
    truth, base = _specs(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    meas = tmp_path / "meas.csv"
    assert main(["synth", str(truth), "--out", str(meas), "--quiet"]) == 0
    capsys.readouterr()
    assert "2e-9" not in meas.read_text() and "liquid" not in meas.read_text()
    cal = tmp_path / "cal.toml"
    assert main(["calibrate", str(base), str(meas), "--out", str(cal), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"values", "chi2_dof", "rmse", "waterfall", "out"} <= set(out)
    assert main(["compare", str(cal), str(meas), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"conditions", "rmse", "chi2_dof", "bias", "failing"} <= set(out)
    assert out["failing"] > 0 and {"E", "u_val", "fails"} <= set(out["conditions"][0])
    assert main(["diagnose", str(cal), str(meas), "--json", "--plots", str(tmp_path / "p")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] in ("effect_found", "nothing_missing", "indistinguishable")
    assert {"effect", "score", "delta_bic", "fitted", "plausible"} <= set(out["candidates"][0])
    assert out["candidates"][0]["effect"] == "liquid_bridge"
    cal2 = tmp_path / "cal2.toml"
    assert (
        main(["calibrate", str(cal), str(meas), "--add", "liquid_bridge", "--out", str(cal2), "--json"]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    steps = out["waterfall"]
    assert [s["step"] for s in steps] == ["baseline", "+ liquid_bridge"]
    assert steps[0]["rmse"] / steps[1]["rmse"] >= 3
    assert load_spec(cal2).effects[0].name == "liquid_bridge"
    # --add on a spec with no waterfall yet: its first row is the model as given
    cal3 = tmp_path / "cal3.toml"
    assert (
        main(["calibrate", str(base), str(meas), "--add", "liquid_bridge", "--out", str(cal3), "--json"]) == 0
    )
    steps = json.loads(capsys.readouterr().out)["waterfall"]
    assert [s["step"] for s in steps] == ["as given", "+ liquid_bridge"]
    assert steps[0]["rmse"] > steps[1]["rmse"] and steps[0]["effects"] == []
    assert [w["step"] for w in load_spec(cal3).waterfall] == ["as given", "+ liquid_bridge"]


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "body, expected",
    [
        ("test,moisture,value,replicate\ncylinder_lift,30,25,1\n", "'response' is missing"),
        (
            "test,moisture,response,value\ncylinder_lift,30,angle_deg,25\n",
            "neither a 'replicate' nor an 'sd'",
        ),
        ("test,moisture,response,value,replicate\ndrum,30,angle_deg,25,1\n", "line 3, column 'test': 'drum'"),
        (
            "test,moisture,response,value,replicate\ncylinder_lift,30,height,25,1\n",
            "column 'response': 'height'",
        ),
        ("test,moisture,response,value,sd\ncylinder_lift,30,angle_deg,25,-1\n", "column 'sd': '-1'"),
        (
            "test,moisture,response,value,replicate\ncylinder_lift,3O,angle_deg,25,1\n",
            "column 'moisture': '3O'",
        ),
        ("test,moisture,response,value,replicate\ncylinder_lift,30,angle_deg,1\n", "line 3: 4 fields"),
    ],
)
def test_bad_measurement_files_name_line_column_and_value(tmp_path, body, expected):
    """A malformed measurement CSV is refused with the file, line, column and value named."""
    f = tmp_path / "m.csv"
    f.write_text("# units: moisture = %\n" + body)
    with pytest.raises(InputError, match="m.csv") as exc:
        load_measurements(f)
    assert expected in str(exc.value)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("[model\nseeds = 2", "not valid TOML"),
        ("[model]\nseeds = 0", "[model].seeds = 0"),
        ("[model]\ncolour = 1", "unknown key"),
        ('[parameters]\ndensity = "__import__(1)"', "only the functions"),
        ('[parameters]\ndensity = "1 +"', "not a valid expression"),
        ('[[effects]]\nname = "magic"', "unknown effect"),
        ('[[effects]]\nname = "air_drag"\ncd = 1', "unknown parameter"),
        ("[free]\nmu = { value = 2, bounds = [0, 1] }", "inside bounds"),
        ("[model]\nfidelity_overrides = { pieces = 100 }", "[model].fidelity_overrides.pieces"),
        ("[model]\nfidelity_overrides = { clump_count = -5 }", "expected a positive number"),
        ("[model]\nfidelity_overrides = 3", "expected a table of Fidelity fields"),
        ("[model]\nsim_sd = { angle_deg = -1 }", "[model].sim_sd.angle_deg = -1"),
        ('[model]\nsim_sd = { angle_deg = "big" }', "expected a finite number > 0"),
        ("[model]\nsim_sd_dof = -2", "[model].sim_sd_dof = -2"),
    ],
)
def test_bad_specifications_are_refused(tmp_path, text, expected):
    """A bad model specification names the file, the key and the value."""
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(InputError, match="s.toml") as exc:
        load_spec(f)
    assert expected in str(exc.value)


def test_the_sim_sd_prior_is_pooled_with_the_runs_scatter():
    """A spec's sim_sd (the measured sd of one run between seeds) enters the pooled seed scatter as
    a prior worth sim_sd_dof degrees of freedom; the design's points are pooled per test and
    response, conditions that share their runs counted once."""
    import pandas as pd

    from warpdem.calib.spec import Evaluator, ModelSpec
    from warpdem.calib.story import pooled_sim_uncertainty

    summary = pd.DataFrame(
        {"test": ["cylinder_lift"] * 3, "response": ["angle_deg"] * 3, "moisture": [30.0, 40.0, 50.0]}
    )
    sd = np.array([1.0, 1.0, 1.0])  # one pair of seeds shared by the three moistures
    n = np.array([2, 2, 2])
    plain = pooled_sim_uncertainty(summary, [(sd, n)], n)
    assert plain == pytest.approx(np.full(3, 1 / math.sqrt(2)))
    # a prior sd of 6 worth 15 dof against the shared pair's 1 dof
    u = pooled_sim_uncertainty(summary, [(sd, n)], n, prior={"angle_deg": 6.0}, prior_dof=15)
    assert u == pytest.approx(np.full(3, math.sqrt((15 * 36 + 1) / 16) / math.sqrt(2)))
    # two points: their scatter pools (1 + 1 dof)
    u2 = pooled_sim_uncertainty(summary, [(sd, n), (3 * sd, n)], n)
    assert u2 == pytest.approx(np.full(3, math.sqrt((1 + 9) / 2) / math.sqrt(2)))
    ev = Evaluator(ModelSpec(None, {}, {}, {}, [], sim_sd={"angle_deg": 6.0}, sim_sd_dof=15), summary)
    got = ev.sim_uncertainty(np.array([1.0, 2.0, 3.0]), n)
    assert got == pytest.approx(np.full(3, math.sqrt((15 * 36 + 1 + 4 + 9) / 18) / math.sqrt(2)))


def test_fidelity_overrides_reach_the_run_and_its_key(tmp_path):
    """[model] fidelity_overrides change the procedure's preset (recorded in the run) and are part
    of the run's request, so of its cache key."""
    from warpdem.calib.spec import run_condition

    spec_text = '[model]\nfidelity = "smoke"\nfidelity_overrides = { clump_count = 7 }\n[tests.throw_test]\n'
    f = tmp_path / "s.toml"
    f.write_text(spec_text)
    spec = load_spec(f)
    req = spec.request("throw_test", {"moisture": 30.0})
    assert req["fidelity_overrides"] == {"clump_count": 7}
    plain = load_spec(f.write_text('[model]\nfidelity = "smoke"\n[tests.throw_test]\n') and f)
    assert "fidelity_overrides" not in plain.request("throw_test", {"moisture": 30.0})
    rec = run_condition(req | {"parameters": {}}, "smoke", 0, None, "cpu")
    assert rec["fidelity"]["name"] == "smoke*" and rec["fidelity"]["clump_count"] == 7
    assert "fidelity_overrides = { clump_count = 7 }" in spec.to_toml()


def test_cotton_stalk_measurements_load():
    """The paper's Tables 4, 12, 13, 14 in the §2 format: 25 + 3 + 3 + 3 rows, and Table 4's means."""
    m = load_measurements(REPO / "studies" / "cotton_stalk" / "measurements.csv")
    s = m.summary()
    assert len(m.frame) == 34
    t4 = s[(s["test"] == "cylinder_lift") & (s["n"] == 5) & s["moisture"].isin([52.13, 26.47])]
    assert sorted(round(v, 2) for v in t4["mean"]) == [23.58, 38.92]
    assert set(s["test"]) == {"cylinder_lift", "plate_draw", "throwing"}


# --- the real simulator ------------------------------------------------------------------------


def test_real_adapter_runs_the_procedure_with_an_effect_and_caches(tmp_path, capsys):
    """`warpdem compare` on the real cylinder-lifting procedure at smoke fidelity, with a liquid
    bridge enabled through the spec: it runs, its result records the effect, and a second call
    comes entirely from the run cache."""
    (tmp_path / "spec.toml").write_text(
        textwrap.dedent(
            """
            [model]
            fidelity = "smoke"
            fidelity_overrides = { clump_count = 100 }
            seeds = 1
            cache = "runs"
            sim_sd = { angle_deg = 1.5 }
            [tests.cylinder_lift]
            [parameters]
            static_friction_stalk_stalk = 0.4
            [[effects]]
            name = "liquid_bridge"
            bridge_volume = "4e-9 * moisture / 100"
            """
        )
    )
    (tmp_path / "m.csv").write_text(
        "test,moisture,response,value,sd,n\ncylinder_lift,40,angle_deg,29.3,1.2,5\ncylinder_lift,50,angle_deg,37,1.2,5\n"
    )
    args = ["compare", str(tmp_path / "spec.toml"), str(tmp_path / "m.csv"), "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 2 and out["runs_cached"] == 0
    for row in out["conditions"]:
        assert 5 < row["simulated"] < 80
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["runs_cached"] == 2
    from warpdem.run import RunCache

    with RunCache(tmp_path / "runs") as cache:
        recs = cache.records("done")
    vols = sorted(r.result["calib_effects"][0]["params"]["bridge_volume"] for r in recs)
    assert vols == pytest.approx([1.6e-9, 2e-9])


# --- the budget route (warpdem.calib.story) on the stand-in ------------------------------------


def _budget_story(tmp: Path, hidden: str, tests, names=None):
    from warpdem.calib.story import run_story

    truth, base = _specs(tmp, hidden, tests)
    synth(load_spec(truth), tmp / "meas.csv")
    summary = load_measurements(tmp / "meas.csv").summary()
    return run_story(load_spec(base), summary, names=names)


def test_budget_route_finds_the_liquid_bridge_and_verifies_the_refit_on_real_runs(tmp_path):
    """The design / surrogate route: baseline on a 2^2 design, candidates by one finite difference
    each, the refit by secant steps; before and after are the simulator's own numbers."""
    s = _budget_story(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    d = s.diagnosis
    assert d.verdict == "effect_found", d.to_dict()["candidates"][:3]
    assert d.candidates[0]["effect"] == "liquid_bridge"
    assert s.added == "liquid_bridge"
    assert s.before.rmse / s.after.rmse >= 3
    assert s.after.chi2_dof < 2
    assert s.fit.values["phi_liquid_bridge"] == pytest.approx(2e-9, rel=0.25)
    # "after" is the simulator's own result at the refitted values, not the surrogate's
    again = compare(s.fit.spec, s.summary)
    assert again.runs_cached == again.runs
    assert again.rmse == pytest.approx(s.after.rmse, rel=1e-9)


def test_budget_route_null_case_flags_nothing(tmp_path):
    s = _budget_story(tmp_path, "", ["cylinder_lift", "plate_draw"])
    assert s.diagnosis.verdict == "nothing_missing", s.diagnosis.to_dict()["candidates"][:2]
    assert s.added is None and s.after is None


def test_conditions_enter_a_run_only_where_the_simulation_reads_them(tmp_path):
    """The real procedures read the conditions only through property laws: the baseline at two
    moistures is one run per seed; a contact effect resolved per moisture, or a property law, makes
    them different runs; the effects and conditions are in the run's params (its key)."""
    import pandas as pd

    from warpdem.calib.diagnose import candidates_for
    from warpdem.calib.spec import Evaluator

    (tmp_path / "spec.toml").write_text("[model]\nseeds = 1\n[tests.cylinder_lift]\n[free]\nmu = 0.4\n")
    spec = load_spec(tmp_path / "spec.toml")
    rows = pd.DataFrame(
        [
            {
                "test": "cylinder_lift",
                "moisture": h,
                "response": "angle_deg",
                "n": 1,
                "mean": 0,
                "sd": 0,
                "u": 1,
            }
            for h in (30.0, 50.0)
        ]
    )
    ev = Evaluator(spec, rows, cache=tmp_path / "runs")

    def keys(s):
        return [per[0].key() for per in ev.run_specs(s, s.values())]

    a, b = keys(spec)
    assert a == b
    lb = candidates_for(spec, rows, ["liquid_bridge"])[0]
    s2 = spec.with_effect(lb.effect_spec(), [lb.free(1e-9)])
    k = ev.run_specs(s2, s2.values())
    assert k[0][0].key() != k[1][0].key()
    assert k[0][0].params["effects"][0]["params"]["bridge_volume"] == pytest.approx(0.3e-9)
    assert k[0][0].params["conditions"] == {}
    from warpdem.calib.spec import EffectSpec

    s3 = spec.with_effect(EffectSpec("moisture_restitution", {}))
    k3 = ev.run_specs(s3, s3.values())
    assert k3[0][0].params["conditions"] == {"moisture": 30.0} and k3[0][0].key() != k3[1][0].key()


def test_an_evaluator_for_another_spec_shares_the_session_and_leaves_the_first_as_it_was(tmp_path):
    """Evaluator.spec is read-only; with_spec gives an evaluator of another spec with the same
    summary, cache and executor whose runs count in the first's tally (runs, cached, records); a
    calibration handed an evaluator of another spec leaves that evaluator's spec alone."""
    from warpdem.calib.spec import Evaluator, Point

    truth, base = _specs(tmp_path, "", ["cylinder_lift"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    spec = load_spec(base)
    ev = Evaluator(spec, summary, cache=tmp_path / "runs")
    with pytest.raises(AttributeError):
        ev.spec = spec.with_values({"mus": 0.5})
    assert ev.with_spec(spec) is ev
    s2 = spec.with_values({"mus": 0.5})
    ev2 = ev.with_spec(s2)
    assert ev2.spec is s2 and ev.spec is spec
    assert ev2.summary is ev.summary and ev2.cache == ev.cache and ev2.executor == ev.executor
    ev2.evaluate([Point(s2.values())])
    n = ev.runs
    assert n == ev2.runs > 0 and ev.records is ev2.records and len(ev.records) == n
    ev.evaluate([Point(spec.values())])
    assert ev2.runs == 2 * n and len(ev.records) == 2 * n
    fit = calibrate(s2, summary, evaluator=ev, max_iter=1)
    assert ev.spec is spec and fit.spec.values()["mus"] != spec.values()["mus"]
    assert fit.runs > 0 and ev.runs == 2 * n + fit.runs


def test_the_calibrate_estimate_is_of_the_spec_with_the_added_effects(tmp_path):
    """warpdem calibrate --add: the evaluator is made for the spec as read, the estimate is of the
    spec with the effect added (a moisture law runs at every moisture: more runs than the baseline's)."""
    from warpdem.calib.diagnose import candidates_for
    from warpdem.calib.spec import Evaluator
    from warpdem.commands.calib import calibrate_estimate

    truth, base = _specs(tmp_path, "", ["cylinder_lift", "plate_draw"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    spec = load_spec(base)
    c = candidates_for(spec, summary, ["liquid_bridge"])[0]
    added = spec.with_effect(c.effect_spec(), [c.free(0.0)])
    ev = Evaluator(spec, summary, cache=tmp_path / "runs")
    est = calibrate_estimate(added, ev, None, 5)
    own = calibrate_estimate(added, Evaluator(added, summary, cache=tmp_path / "runs"), None, 5)
    assert (
        est["text"] == own["text"]
        and est["runs"] == own["runs"] > calibrate_estimate(spec, ev, None, 5)["runs"]
    )
    assert ev.spec is spec


def test_a_simulated_refit_is_compared_with_the_baseline_refitted_the_same_way(tmp_path):
    """A baseline handed in off its optimum (mus 0.60 where the data say about 0.45) and nothing
    missing: refitting any candidate lowers chi2 a lot from the start, all of it the baseline's own
    move; against the baseline refitted over simulations the same way (null_refit) the candidates
    gain next to nothing, and the verdict names no effect."""
    truth, base = _specs(tmp_path, "", ["cylinder_lift", "plate_draw"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    spec = load_spec(base)
    spec = spec.with_values({"mus": 0.60})
    diag = diagnose(spec, summary, verify=1, names=["liquid_bridge", "moisture_wall_friction"])
    nr = diag.null_refit
    assert nr is not None and nr["reference"].startswith("the baseline refitted over simulations")
    assert nr["chi2"] < nr["chi2_start"] - 50, nr
    refitted = [r for r in diag.candidates if r["refit"].startswith("simulated")]
    assert [r["effect"] for r in refitted] == ["moisture_wall_friction"]  # the admissible one
    for r in refitted:
        assert r["delta_chi2_from_start"] < -50, r
        assert abs(r["delta_chi2"]) < 3 and r["q_refit"] > 0.01, r
        assert r["delta_chi2_reference"] == nr["reference"]
    assert diag.verdict == "nothing_missing", diag.to_dict()["candidates"][:2]
    assert diag.to_dict()["null_refit"]["chi2"] == nr["chi2"]


def test_the_verdict_is_the_score_tests_not_a_simulated_refits_likelihood_ratio():
    """decide(): a candidate whose score test is not significant (q 0.5) stays unnamed even when its
    refit over simulations reports q_refit 1e-4 (a refit's chi2 is the least of the noisy points it
    tried: optimistic); the same row with a significant score is found."""
    from warpdem.calib.diagnose import decide

    row = {"effect": "x", "admissible": True, "q": 0.5, "delta_bic": -10.0, "_index": 0, "q_refit": 1e-4}
    chi2, dof = 40.0, 8  # p_fit 2e-6: the baseline does not fit
    assert decide([row], chi2, dof) == ("unexplained", [])
    assert decide([row | {"q": 1e-4}], chi2, dof) == ("effect_found", ["x"])
    assert decide([row | {"q": 1e-4, "delta_bic": 1.0}], chi2, dof) == ("unexplained", [])


def test_calibrate_and_compare_state_the_same_degrees_of_freedom(tmp_path, capsys):
    """The text of calibrate states its dof (N residuals - K fitted, named), and compare of the
    calibrated spec, which knows the coefficients were fitted, states the same one."""
    truth, base = _specs(tmp_path, "", ["cylinder_lift", "plate_draw"])
    meas = tmp_path / "meas.csv"
    assert main(["synth", str(truth), "--out", str(meas), "--quiet"]) == 0
    cal = tmp_path / "cal.toml"
    capsys.readouterr()
    assert main(["calibrate", str(base), str(meas), "--out", str(cal), "--quiet"]) == 0
    text = capsys.readouterr().out
    statement = "dof = 10 residuals − 2 fitted coefficients (mus, mur) = 8"
    assert statement in text, text
    assert main(["compare", str(cal), str(meas), "--quiet"]) == 0
    assert statement in capsys.readouterr().out


def test_the_null_refit_runs_only_with_time_for_the_first_candidate_after_it(tmp_path, monkeypatch):
    """refit_null within a budget: its points (null_points: 1 + p per Jacobian, no starts) and the
    first candidate's refit must both fit what is left, or the reference falls back to the
    linearised refit of the baseline and left_out says why."""
    import warpdem.calib.cost as cost
    from warpdem.calib.refits import null_points, refit_null

    truth, base = _specs(tmp_path, "", ["cylinder_lift"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    spec = load_spec(base)
    monkeypatch.setattr(cost, "point_seconds", lambda ev, point: 1.0)
    need = null_points(2, 2)
    assert need == 9
    from warpdem.calib.spec import Evaluator

    ev = Evaluator(spec, summary)
    left_out = []
    skipped = refit_null(ev, spec, 2, 123.0, left_out, lambda: need + 1.0, then_s=5.0)
    assert skipped == {"chi2": 123.0, "reference": "the baseline refitted, linearised (budget)"}
    assert left_out and left_out[0]["stage"] == "null refit" and "first candidate" in left_out[0]["reason"]
    ran = refit_null(ev, spec, 2, 123.0, [], lambda: need + 1.0, then_s=0.0)
    assert ran["reference"].startswith("the baseline refitted over simulations") and ran["chi2"] < 123.0
