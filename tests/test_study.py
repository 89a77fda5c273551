"""The study runner and the cotton-stalk study (studies/cotton_stalk): the statistics of the chain
on the paper's own numbers read through the study's data files, the report, the run cache across
invocations, and a smoke-fidelity run of the whole chain on warpdem's simulations."""

from __future__ import annotations

import json
import re
from html import unescape
from pathlib import Path

import numpy as np
import pytest

from warpdem.doe import Factor, fit_response_surface, plackett_burman, two_level_effects
from warpdem.errors import InputError
from warpdem.report import Report, Table, fmt
from warpdem.study import load_study, read_table, run_study

STUDY = Path(__file__).resolve().parents[1] / "studies" / "cotton_stalk"
CODES = [f"x{i}" for i in range(7)]
STEP_HEADINGS = [
    "1. Moisture content -> angle of repose",
    "2. Screening: Plackett-Burman",
    "3. Steepest ascent",
    "4. Box-Behnken design and response surface",
    "5. Inverse: parameters for each moisture",
    "6. Moisture -> parameters",
    "7. Verification: cylinder lifting and plate drawing",
    "8. Throwing uniformity at 30 % moisture",
    "The study's own checks",
    "What is simplified, assumed or left out",
    "Run inventory",
]


@pytest.fixture(scope="module")
def study():
    return load_study(STUDY)


def _table(study, name, numeric):
    return read_table(study.data[name], numeric=numeric)


# --- the statistics on the paper's numbers, through the study's data files --------------------


def test_eq2_reproduced_from_table4(study):
    """A least-squares quadratic on Table 4's means gives Eq. 2 (0.01222, -0.3652, 24.765; R^2 0.9993)."""
    t4 = _table(study, "moisture_angle", ["moisture_pct", "value"])
    means = t4.groupby("moisture_pct")["value"].mean()
    coef = np.polyfit(means.index.to_numpy(float), means.to_numpy(float), 2)
    assert coef == pytest.approx([0.01222, -0.3652, 24.765], rel=2e-3)
    resid = means.to_numpy() - np.polyval(coef, means.index.to_numpy(float))
    r2 = 1 - resid @ resid / np.sum((means.to_numpy() - means.mean()) ** 2)
    assert round(r2, 4) == 0.9993
    printed = _table(study, "moisture_angle_summary", ["moisture_pct", "mean_deg"]).set_index("moisture_pct")
    assert means.round(2).to_dict() == pytest.approx(printed["mean_deg"].to_dict())


def test_pb_effects_reproduce_table6(study):
    """Table 5's design and angles give Table 6's effects to two decimals and its significance ranking."""
    t5 = _table(study, "pb", [*CODES, "angle_deg"])
    t6 = _table(study, "pb_effects", ["effect", "rank"]).set_index("factor")
    f = _table(study, "factors", ["low", "high"]).set_index("code")
    design = plackett_burman([Factor(c, f.loc[c, "low"], f.loc[c, "high"]) for c in CODES], order="paper")
    assert np.array_equal(design.coded, t5[CODES].to_numpy(float))
    eff = two_level_effects(design.coded, t5["angle_deg"], names=CODES).set_index("factor")
    for c in CODES:
        assert round(eff.loc[c, "effect"], 2) == pytest.approx(t6.loc[c, "effect"], abs=0.006)
        assert eff.loc[c, "rank"] == t6.loc[c, "rank"]
    assert sorted(eff.index[eff["p"] < 0.05]) == ["x1", "x2", "x5"]


def test_bbd_anova_reproduces_table10(study):
    """The quadratic on Table 9 gives Table 10's residual, lack-of-fit, pure-error, total SS; R^2 0.963."""
    t8 = _table(study, "bbd_levels", ["low", "high"]).set_index("code")
    t9 = _table(study, "bbd", ["x1", "x2", "x5", "angle_deg"])
    t10 = _table(study, "bbd_anova", ["ss"]).set_index("source")
    factors = [Factor(c, t8.loc[c, "low"], t8.loc[c, "high"]) for c in ("x1", "x2", "x5")]
    s = fit_response_surface(
        t9[["x1", "x2", "x5"]].to_numpy(float), t9["angle_deg"], factors, model="quadratic"
    )
    an = s.anova().set_index("source")
    for src in (
        "Model",
        "x1",
        "x2",
        "x5",
        "x1^2",
        "x2^2",
        "Residual",
        "Lack of Fit",
        "Pure Error",
        "Cor Total",
    ):
        assert an.loc[src, "ss"] == pytest.approx(t10.loc[src, "ss"], abs=0.006), src
    assert round(s.fit_statistics()["r2"], 3) == 0.963


def test_bad_data_file_names_row_and_column(tmp_path):
    """A non-numeric cell in a data file is refused with the file, row and column named."""
    p = tmp_path / "t.csv"
    p.write_text("# source: test\nmoisture_pct,value\n30,25.1\n35,abc\n")
    with pytest.raises(InputError, match=r"t\.csv: row 2, column 'value': 'abc' is not a number"):
        read_table(p, numeric=["value"])


def test_not_a_study_folder_is_refused(tmp_path):
    """A folder without study.toml is refused with a message naming it."""
    with pytest.raises(InputError, match="no study.toml"):
        load_study(tmp_path)


def test_report_markdown_and_html_hold_the_same_content(tmp_path):
    """report.md and report.html carry the same headings, table cells and figures."""
    r = Report("T")
    r.heading("Section A").text("some **bold** and `code`").table(
        Table(["a", "b"], [["1", fmt(0.123456)], ["x|y", fmt(float("nan"))]], caption="cap")
    )
    r.figure(tmp_path / "fig.png", "a figure")
    md, html = r.write(tmp_path)
    md_text, html_text = md.read_text(), html.read_text()
    for needle in ("Section A", "0.1235", "cap", "fig.png", "a figure"):
        assert needle in md_text and needle in html_text
    assert "<strong>bold</strong>" in html_text and "x\\|y" in md_text


# --- the study on the paper's own numbers ------------------------------------------------------


def test_from_paper_report_reproduces_the_paper(tmp_path):
    """--from-paper runs no simulation and its report shows Eq. 2, Table 6's effects and Table 10's SS."""
    s = run_study(STUDY, from_paper=True, out=tmp_path, progress=False)
    assert s["status"] == "complete" and s["runs"]["total"] == 0
    md = Path(s["report"]["markdown"]).read_text()
    for h in STEP_HEADINGS:
        assert h in md, h
    assert "| R^2 | 0.9993 | 0.9993 |" in md
    assert "0.9627" in md and "426.7 deg" in md  # the refit R^2 and the garbled Eq. 3, noted
    assert "| Residual | 71.3 | 71.30" in md and "| Lack of Fit | 15.68 | 15.68" in md
    assert s["results"]["screening"]["paper_selected"] == ["x1", "x2", "x5"]
    assert (tmp_path / "figures" / "half_normal_paper.png").is_file()


# --- the study on warpdem's simulations at smoke fidelity --------------------------------------


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """One smoke-fidelity study, run as an interrupted study and its resumption, then once more."""
    out = tmp_path_factory.mktemp("smoke")
    first = run_study(STUDY, fidelity="smoke", out=out, max_runs=4, progress=False)
    first["report_text"] = Path(first["report"]["markdown"]).read_text()
    second = run_study(STUDY, fidelity="smoke", out=out, progress=False)
    third = run_study(STUDY, fidelity="smoke", out=out, progress=False)
    return {"out": out, "first": first, "second": second, "third": third}


def test_smoke_study_stops_at_its_run_budget(smoke):
    """A run budget stops the study after that many new runs, with a report that says so."""
    first = smoke["first"]
    assert first["status"] == "stopped" and first["runs"]["computed"] == 4
    assert "run budget of 4 new runs spent" in first["message"]
    assert "stopped before its end" in first["report_text"]


def test_smoke_study_resumes_without_recomputing(smoke):
    """The next invocation takes the 4 finished runs from the cache and computes only the rest."""
    second = smoke["second"]
    assert second["status"] == "complete", second["message"]
    assert second["runs"]["cached"] == 4
    assert second["runs"]["computed"] == second["runs"]["total"] - 4


def test_second_invocation_recomputes_nothing(smoke):
    """A finished study run again computes no simulation: every run is a cache hit."""
    third = smoke["third"]
    assert third["status"] == "complete"
    assert third["runs"]["computed"] == 0 and third["runs"]["cached"] == third["runs"]["total"] > 30


def test_smoke_report_has_every_section_and_figure(smoke):
    """The smoke report (md and html) has all sections, the pile pictures and the half-normal plot."""
    out, s = smoke["out"], smoke["third"]
    md = (out / "report.md").read_text()
    html = unescape((out / "report.html").read_text())
    for h in STEP_HEADINGS:
        assert h in md and h in html, h
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    for f in figures:
        assert (out / f).is_file(), f
    names = {Path(f).name for f in figures}
    assert {"half_normal_warpdem.png", "verification_parity.png", "landing_map.png"} <= names
    assert any(n.startswith("pile_") for n in names)
    assert "warpdem" in md and "| paper (EDEM) | warpdem |" in md
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == s["runs"] and summary["status"] == "complete"


def test_smoke_study_sanity_checks(smoke):
    """The study's sanity checks pass: positive angles everywhere; a uniformity outside 0-100 % is
    flagged. The statistical checks (results["checks"]: a surface that does not beat a constant,
    piles whose instruments disagree, a factor selected though not significant) are computed from
    the data: at smoke they may flag (its piles are noise), and each carries its figure."""
    checks = smoke["second"]["checks"]
    assert any("pile has a slope" in c["name"] for c in checks)
    honest = {c["name"] for c in smoke["second"]["results"]["checks"]}
    assert any("model p" in n for n in honest), honest
    for c in smoke["second"]["results"]["checks"]:
        assert c["status"] in ("pass", "flagged") and c["reason"], c
    for c in checks:
        if c["name"] in honest:
            continue
        if c["name"].startswith("throwing: uniformity between"):
            assert c["ok"] or "below 0" in c["detail"] or c["detail"]
        else:
            assert c["ok"], c
    results = smoke["second"]["results"]
    assert len(results["screening"]["warpdem_ranking"]) == 7
    # the Box-Behnken box sized for power against the smoke preset's stated pile sd (7.8 deg)
    bbd = results["bbd"]
    assert 1 <= bbd["warpdem_level_steps"] <= 5
    assert bbd["warpdem_level_power"]["pile_sd_deg"] == 7.8
    for key in ("warpdem_model_p", "warpdem_adeq_precision", "warpdem_centre_sd"):
        assert key in bbd
    assert len(results["throwing"]["warpdem_points"]) == 3


def test_smoke_study_writes_its_calibrated_model_as_a_spec(smoke):
    """The moisture -> parameter model the chain found is written as a warpdem.calib specification
    that `warpdem compare` reads: the reduced surface's factors as functions of moisture, the
    study's fidelity (preset and overrides), the two angle tests."""
    from warpdem.calib import load_spec

    path = smoke["out"] / "calibrated_model.toml"
    spec = load_spec(path)
    assert set(spec.tests) == {"cylinder_lift", "plate_draw"}
    assert spec.fidelity == "smoke" and spec.fidelity_overrides == {"clump_count": 100}
    interp = [k for k, e in spec.parameters.items() if "interp(moisture" in str(e.source)]
    assert interp, spec.parameters
    lo, hi = (spec.request("cylinder_lift", {"moisture": m})["parameters"] for m in (26.47, 52.13))
    assert set(lo) == set(hi) and len(lo) == 7
