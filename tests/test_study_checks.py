"""The cotton-stalk study's honest checks (studies/cotton_stalk/checks.py), on constructed data and
on the paper's own tables, without a simulation: a response surface that does not beat a constant,
piles whose instruments or views disagree beyond their scatter, and a factor carried on from the
screening although not significant ("selected", not "significant")."""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from warpdem.doe import Factor, fit_response_surface, plackett_burman, two_level_effects
from warpdem.study import load_study, read_table

STUDY = Path(__file__).resolve().parents[1] / "studies" / "cotton_stalk"
CODES = [f"x{i}" for i in range(7)]
BBD = ["x1", "x2", "x5"]


@pytest.fixture(scope="module")
def study():
    return load_study(STUDY)


@pytest.fixture(scope="module")
def checks(study):
    return importlib.import_module(f"{study.package}.checks")


@pytest.fixture(scope="module")
def table9(study):
    return read_table(study.data["bbd"], numeric=["run", *BBD, "angle_deg"])


def _surface(z, y):
    return fit_response_surface(z, y, [Factor(c, -1.0, 1.0) for c in BBD], model="quadratic")


def _by_figure(findings):
    return {f.figure: f for f in findings}


# --- a response surface that does not beat a constant -------------------------------------------


def test_noise_only_surface_is_flagged_on_each_condition(checks, table9):
    """Pure noise on the paper's 17-run Box-Behnken design: model p, adequate precision and adj. R^2
    are each flagged, by name, with the figure and its threshold in the reason."""
    z = table9[BBD].to_numpy(float)
    y = np.random.default_rng(1).normal(30.0, 2.0, len(z))
    found = _by_figure(checks.surface_findings(_surface(z, y), "noise"))
    assert set(found) == {"model_p", "adeq_precision", "adj_r2"}
    assert len({f.name for f in found.values()}) == 3
    for f in found.values():
        assert not f.ok, f
        assert f.to_dict()["status"] == "flagged"
    assert found["model_p"].value > 0.05 and "> 0.05" in found["model_p"].reason
    assert found["adeq_precision"].value < 4 and "< 4" in found["adeq_precision"].reason
    assert found["adj_r2"].value < 0 and "< 0" in found["adj_r2"].reason


def test_table9_surface_is_not_flagged(checks, table9):
    """The paper's Table 9 beats a constant: model p < 0.05, adequate precision >= 4, adj. R^2 >= 0."""
    z = table9[BBD].to_numpy(float)
    found = _by_figure(checks.surface_findings(_surface(z, table9["angle_deg"]), "paper"))
    assert all(f.ok for f in found.values()), found
    assert found["model_p"].value < 0.001
    assert found["adj_r2"].value == pytest.approx(0.915, abs=0.001)
    stats = checks.surface_statistics(_surface(z, table9["angle_deg"]))
    assert stats["r2"] == pytest.approx(0.9627, abs=1e-4)


def test_model_p_check_is_calibrated_on_noise(checks, table9):
    """Under pure noise the model-p check passes about 5 % of the time (an F test at 0.05): it can
    fail and it can pass, and it does not cry wolf on signal (Table 9 plus the same noise)."""
    z = table9[BBD].to_numpy(float)
    rng = np.random.default_rng(7)
    noise_pass = signal_pass = 0
    n = 100
    for _ in range(n):
        e = rng.normal(0.0, 2.0, len(z))
        noise_pass += _by_figure(checks.surface_findings(_surface(z, 30.0 + e), "n"))["model_p"].ok
        signal_pass += _by_figure(checks.surface_findings(_surface(z, table9["angle_deg"] + e), "s"))[
            "model_p"
        ].ok
    assert noise_pass <= 15
    assert signal_pass == n


# --- piles whose instruments or views disagree ------------------------------------------------


def _cylinder(sil_views, hm_angle, hm_sd=2.0, sectors=8, **extra):
    views = list(sil_views)
    return {
        "angle_deg": float(np.mean(views)),
        "sd_deg": float(np.std(views, ddof=1)),
        "sd_of": "views",
        "view_angles_deg": views,
        "heightmap_angle_deg": hm_angle,
        "heightmap_sd_deg": hm_sd,
        "heightmap": {"n_sectors": sectors},
        "methods_difference_deg": float(np.mean(views)) - hm_angle,
        **extra,
    }


def test_pile_whose_silhouette_and_height_map_disagree_is_flagged(checks):
    """A cylinder pile at 45 deg by its views (sd 1) and 30 deg by its height map (sd 2 over 8
    sectors) disagrees by ~12 combined s.e.: flagged, with the run, both angles and z named."""
    g = checks.pile_agreement([_cylinder([44, 45, 46], 30.0)], ["BBD run 1"], view_sd_max=4.7)
    assert g["disagree"] == ["BBD run 1"] and g["worst"]["z"] > 10
    inst = _by_figure(checks.pile_findings(g, "box-behnken"))["instrument_z"]
    assert not inst.ok
    assert "1 of 1 runs disagree beyond 3 combined s.e." in inst.reason
    assert "BBD run 1" in inst.reason and "45.0 vs 30.0" in inst.reason


def test_pile_whose_instruments_agree_is_not_flagged(checks):
    """Views at 44-46 deg and a height map at 45.5 deg agree within 3 s.e.; views sd 1 deg is plausible."""
    g = checks.pile_agreement([_cylinder([44, 45, 46], 45.5)], ["run"], view_sd_max=4.7)
    found = _by_figure(checks.pile_findings(g, "step"))
    assert found["instrument_z"].ok and found["views_sd_deg"].ok
    assert g["checked"] == 1 and g["disagree"] == []


def test_pile_whose_views_scatter_implausibly_is_flagged(checks):
    """Views at 30, 45, 60 deg (sd 15) exceed the views' limit: flagged, even where the height map
    agrees with their mean."""
    g = checks.pile_agreement([_cylinder([30, 45, 60], 45.0)], ["PB run 4"], view_sd_max=4.7)
    views = _by_figure(checks.pile_findings(g, "plackett-burman"))["views_sd_deg"]
    assert not views.ok and views.value == pytest.approx(15.0) and "PB run 4" in views.reason


def test_standard_error_is_pooled_over_the_steps_piles(checks):
    """The instruments' scatter is pooled over a step's piles: a pile whose own views happen to
    agree closely is judged with the step's scatter, not its own lucky sd."""
    piles = [_cylinder([40, 45, 50], 45.0, hm_sd=5.0) for _ in range(5)]
    piles.append(_cylinder([44.9, 45.0, 45.1], 40.0, hm_sd=5.0))  # 5 deg off, own views sd 0.1
    g = checks.pile_agreement(piles, [f"r{i}" for i in range(6)], view_sd_max=20.0)
    assert g["disagree"] == []  # pooled s.e. ~3.2 deg: 5 deg is 1.6 s.e.
    assert g["pooled_sd_deg"]["silhouette"] == pytest.approx(np.sqrt((5 * 2 * 25 + 2 * 0.01) / 12))


def test_plate_pile_borrows_the_height_map_scatter_for_its_single_view(checks):
    """A plate-drawing record (one side view, no scatter of its own; height map over 3 strips) is
    still checked: the side view takes the strips' sd; 35 vs 25 deg with strips sd 1 is flagged."""
    rec = {
        "angle_deg": 35.0,
        "sd_deg": 1.0,
        "sd_of": "heightmap strips",
        "silhouette": {"angle_deg": 35.0, "sd_deg": 0.0, "sd_of": "none", "n_views": 1},
        "heightmap_angle_deg": 25.0,
        "heightmap_sd_deg": 1.0,
        "heightmap": {"strips": [{}, {}, {}]},
    }
    g = checks.pile_agreement([rec], ["plate 35.67 %"], view_sd_max=4.7)
    assert g["checked"] == 1 and g["disagree"] == ["plate 35.67 %"]
    assert g["views_checked"] == 0
    found = _by_figure(checks.pile_findings(g, "verification plate_draw"))
    assert set(found) == {"instrument_z"}  # no views to judge: no views check
    rec["heightmap_angle_deg"] = 35.5
    assert checks.pile_agreement([rec], ["p"], view_sd_max=4.7)["disagree"] == []


def test_new_instrument_fields_are_used_and_missing_ones_tolerated(checks):
    """An instrument another engineer adds (surface_angle_deg with its sd and sectors) is compared
    too; a failed run (None) and a record with only an angle are tolerated; a step in which no pile
    can be checked is flagged, not passed."""
    rec = _cylinder(
        [44, 45, 46],
        45.0,
        surface_angle_deg=30.0,
        surface_sd_deg=1.0,
        surface={"n_sectors": 16},
    )
    g = checks.pile_agreement([rec, None, {"angle_deg": 40.0}], ["a", "b", "c"], view_sd_max=4.7)
    assert g["runs"] == 2 and g["checked"] == 1
    assert g["worst"]["pair"] == "silhouette - surface" and g["disagree"] == ["a"]
    bare = checks.pile_agreement([{"angle_deg": 40.0}], ["c"], view_sd_max=4.7)
    inst = _by_figure(checks.pile_findings(bare, "s"))["instrument_z"]
    assert not inst.ok and "cannot be checked" in inst.reason
    assert checks.pile_readings({"angle_deg": None, "heightmap_angle_deg": None}) == {}


def test_views_limit_comes_from_table4(checks, study):
    """The views' limit is 3 x the largest sd between Table 4's repeated physical piles (1.57 deg)."""
    t4 = read_table(study.data["moisture_angle"], numeric=["moisture_pct", "value"])
    assert checks.view_sd_limit(t4) == pytest.approx(3 * 1.57, abs=0.02)


# --- selected, not significant ------------------------------------------------------------------


def _table5_effects(study, angles=None):
    t5 = read_table(study.data["pb"], numeric=["run", *CODES, "angle_deg"])
    design = plackett_burman([Factor(c, -1.0, 1.0) for c in CODES], order="paper")
    return two_level_effects(design.coded, t5["angle_deg"] if angles is None else angles, names=CODES)


def test_paper_selection_is_significant(checks, study):
    """The paper's x1, x2, x5 all have p < 0.05 on Table 5: the selection check passes."""
    eff = _table5_effects(study)
    assert sorted(checks.significant_factors(eff, 0.05)) == ["x1", "x2", "x5"]
    (f,) = checks.selection_findings(eff, ["x1", "x2", "x5"], 0.05, "paper")
    assert f.ok and "every one significant" in f.reason


def test_factor_selected_although_not_significant_is_flagged(checks, study):
    """A factor filled in by |effect| at p = 0.093 is flagged as selected, not significant; the
    report's wording says 'selected' for the carried factors and 'significant' only for p < alpha."""
    from cotton_stalk.screening import _selection_line, select_factors

    eff = _table5_effects(study)
    eff = eff.assign(p=np.where(eff["factor"] == "x5", 0.093, eff["p"]))
    chosen = select_factors(eff, 0.05, 3)
    assert chosen == ["x1", "x2", "x5"]
    (f,) = checks.selection_findings(eff, chosen, 0.05, "warpdem")
    assert not f.ok and f.value == pytest.approx(0.093)
    assert "x5 is not significant at alpha = 0.05" in f.reason
    sig = checks.significant_factors(eff, 0.05)
    line = _selection_line("warpdem", chosen, sorted(sig), 0.05)
    assert line.startswith("selected (warpdem): x1, x2, x5; significant at p < 0.05: x1, x2")
    assert "selected although not significant: x5" in line


def test_saturated_screening_has_no_significant_factor(checks):
    """NaN p values (no residual df) count as not significant: the selection is flagged."""
    eff = pd.DataFrame({"factor": ["a", "b"], "p": [np.nan, np.nan], "rank": [1, 2]})
    assert checks.significant_factors(eff, 0.05) == []
    (f,) = checks.selection_findings(eff, ["a"], 0.05, "t")
    assert not f.ok


def test_record_findings_reaches_checks_and_summary(checks):
    """record_findings hands each finding to the study's checks and to results.checks and
    results.<section>.checks of summary.json, with status pass/flagged and the reason."""

    class Ctx:
        def __init__(self):
            self.summary, self.checks = {}, []

        def check(self, name, ok, detail=""):
            self.checks.append((name, ok, detail))

    ctx = Ctx()
    f = checks.Finding("x: model p <= 0.05", False, "model p = 0.57 > 0.05", "model_p", 0.57, 0.05, "x")
    checks.record_findings(ctx, [f], "bbd")
    assert ctx.checks == [("x: model p <= 0.05", False, "model p = 0.57 > 0.05")]
    row = ctx.summary["bbd"]["checks"][0]
    assert row["status"] == "flagged" and row["reason"] == "model p = 0.57 > 0.05"
    assert ctx.summary["checks"] == [row]


def test_offset_common_to_the_steps_piles_is_flagged(checks):
    """Twelve piles whose height map reads 3 deg below the silhouette each agree within their
    scatter one by one, but the common offset (t >> 3) is flagged; offsets of either sign that
    average out are not."""
    rng = np.random.default_rng(3)
    angles = rng.uniform(30, 45, 12)
    low = [_cylinder([a - 3, a, a + 3], a - 3 + rng.normal(0, 0.5), hm_sd=4.0) for a in angles]
    g = checks.pile_agreement(low, [f"r{i}" for i in range(12)], view_sd_max=10.0)
    found = _by_figure(checks.pile_findings(g, "s"))
    assert found["instrument_z"].ok and not found["offset_t"].ok
    assert g["bias"]["silhouette - heightmap"]["mean_difference_deg"] == pytest.approx(3.0, abs=0.5)
    both = [_cylinder([a - 3, a, a + 3], a + (3 if i % 2 else -3), hm_sd=4.0) for i, a in enumerate(angles)]
    g = checks.pile_agreement(both, [f"r{i}" for i in range(12)], view_sd_max=10.0)
    assert _by_figure(checks.pile_findings(g, "s"))["offset_t"].ok
    few = checks.pile_agreement(low[:3], ["a", "b", "c"], view_sd_max=10.0)
    assert "offset_t" not in _by_figure(checks.pile_findings(few, "s"))  # too few piles to judge


def test_box_behnken_box_is_sized_for_power(study):
    """RULE_BBD: the box is the fewest path steps (1..5) whose Box-Behnken design, on the
    Plackett-Burman effects, expects a model F >= F(0.01; 9, 7) against the stated pile sd; one
    step without a stated sd; 5 (and 'not reached') when even the widest box stays in the noise;
    a pile_sd_deg that is not a positive number is refused."""
    from types import SimpleNamespace

    from warpdem.study import StudyError

    surface = importlib.import_module(f"{study.package}.surface")
    d = {"factor": {c: Factor(c, 0.0, 1.0) for c in ("x1", "x2")}}
    path = pd.DataFrame({"x1": [0.1, 0.2, 0.3, 0.4, 0.5], "x2": [0.5, 0.4, 0.3, 0.2, 0.1]})
    effects = pd.DataFrame({"factor": ["x1", "x2"], "effect": [20.0, -10.0]})
    warp = {"selected": ["x1", "x2"], "path": path, "pb_effects": effects}

    def steps(sd):
        return surface._steps_for_power(SimpleNamespace(settings={"pile_sd_deg": sd}), d, warp)

    # per step: b = 2.0 and -1.0 deg, SS of one step 8 x 5 = 40; m^2 x 40 / 9 >= 6.72 sd^2
    m, power = steps(1.0)
    assert m == 2 and power["reached"] and power["expected_model_f"] == pytest.approx(40 * 4 / 9)
    m, power = steps(3.0)
    assert m == 4 and power["reached"]
    m, power = steps(20.0)
    assert m == 5 and not power["reached"]
    assert surface._steps_for_power(SimpleNamespace(settings={}), d, warp)[0] == 1
    for bad in (0.0, -1.0, "3", float("nan")):
        with pytest.raises(StudyError, match="pile_sd_deg"):
            steps(bad)


# --- the Plackett-Burman ranking against warpdem's own paper-fidelity runs ---------------------


class _Ctx:
    """What ranking_against_paper_fidelity needs of a study context: checks and a data path."""

    def __init__(self):
        self.checks = []

    def check(self, name, ok, detail=""):
        self.checks.append((name, bool(ok), detail))
        return bool(ok)

    def data_path(self, name):
        return Path(f"{name}.csv")


def _pb_effects(angles):
    design = plackett_burman([Factor(c, -1.0, 1.0) for c in CODES], order="paper")
    return design, two_level_effects(design.coded, np.asarray(angles, float), names=CODES)


@pytest.mark.parametrize("same", [True, False])
def test_pb_top_three_is_checked_against_the_paper_fidelity_runs(study, same):
    """The check passes when this fidelity's three largest effects come in the paper fidelity's
    order, and fails (naming both rankings) when two of them swap."""
    screening = importlib.import_module(f"{study.package}.screening")
    design, _ = _pb_effects(np.zeros(12))
    z = design.coded
    ref = 30 + 6 * z[:, 2] - 3 * z[:, 4] + 1.5 * z[:, 1]  # x2 > x4 > x1
    other = 30 + 6 * z[:, 2] + (-3 if same else -1) * z[:, 4] + (1.5 if same else 2.5) * z[:, 1]
    _, pf = _pb_effects(ref)
    _, warp = _pb_effects(other)
    ctx = _Ctx()
    out, finding = screening.ranking_against_paper_fidelity(ctx, {}, warp, pf)
    assert out["top3_as_paper_fidelity"] is same
    assert out["top3_set_as_paper_fidelity"] is True
    assert out["paper_fidelity_ranking"][:3] == ["x2", "x4", "x1"]
    assert finding.ok is same and "paper fidelity" in finding.name
    assert finding.value == (3.0 if same else 1.0) and finding.threshold == 3.0
    assert "x2 +12.0" in finding.reason and "pb_paper_fidelity.csv" in finding.reason
    assert finding.to_dict()["status"] == ("pass" if same else "flagged")


def test_the_throw_model_setting_picks_the_procedure_and_refuses_a_misspelling(checks):
    """``throw_model``: "machine" runs the DEM of the whole machine (the study's
    procedures.throwing_machine on assets/throwing_machine.usda), "ejection" the simplified
    ejection model; anything else is refused naming the setting, the value and what is allowed."""
    from warpdem.study import StudyError

    class Ctx:
        def __init__(self, **settings):
            self.settings = settings

    assert checks._throw_procedure(Ctx(throw_model="machine")) == "throwing_machine"
    assert checks._throw_procedure(Ctx(throw_model="ejection")) == "throwing"
    assert checks._throw_procedure(Ctx()) == "throwing"
    with pytest.raises(
        StudyError, match=r"throw_model = 'machin' is not allowed: expected one of \['ejection', 'machine'\]"
    ):
        checks._throw_procedure(Ctx(throw_model="machin"))


def test_the_machine_throw_gives_the_keys_the_study_reads(study, monkeypatch):
    """procedures.throwing_machine hands the DEM machine's record to the study with the keys its
    throwing step reads for either model (a stand-in for run_throwing: its record's own keys)."""
    import warpdem.procedures.throwing as machine

    procs = importlib.import_module(f"{study.package}.procedures")
    seen = {}

    def fake(params, fidelity, seed, out_dir, device, *, point_length="auto", **_):
        seen.update(params=params, fidelity=fidelity, seed=seed, point_length=point_length)
        uni = {"n_total": 12, "n_landed": 10, "n_airborne": 2, "n_moving": 1, "mass_landed_kg": 0.3}
        return {
            "uniformity_pct": [70.0, 60.0, 50.0],
            "mean_uniformity_pct": 60.0,
            "uniformity": uni,
            "release": [{"mass_kg": 0.2}, {"mass_kg": 0.16}],
            "simulated_time_s": 11.5,
        }

    monkeypatch.setattr(machine, "run_throwing", fake)
    rec = procs.throwing_machine({"x2": 0.4, "_throw": {"point_length": 1.0}}, "smoke", 7, ".", "cpu")
    assert seen == {"params": {"x2": 0.4}, "fidelity": "smoke", "seed": 7, "point_length": 1.0}
    assert rec["points"] == [70.0, 60.0, 50.0] and rec["mean_pct"] == 60.0
    assert (rec["pieces"], rec["n_landed"], rec["n_airborne"], rec["n_moving"]) == (12, 10, 2, 1)
    assert rec["feed_mass_kg"] == pytest.approx(0.36) and rec["simulated_seconds"] == 11.5
    assert rec["files"]["landing_map"] == "landing.png"


def test_throwing_bunching_is_told_from_counting_noise(checks):
    """A point less even than random drops of as many pieces is named as bunched, not noise."""
    warp = {"points": [13.1, 70.0, -6.6], "uniformity": {"random_floor_pct": [62.7, 63.9, 64.9]}}
    text = checks._bunching(warp)
    assert text.startswith("points 1, 3 are less even than random drops") and "63 %, 64 %, 65 %" in text
    warp["points"] = [70.0, 70.0, 70.0]
    assert "at least as even as random drops" in checks._bunching(warp)
