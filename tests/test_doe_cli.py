"""``warpdem doe analyze`` / ``warpdem doe solve`` on CSV files written in a temporary folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_doe import BB_FACTORS, BB_TABLE9, PB_ANGLES, PB_FACTORS

import warpdem.cli as cli
from warpdem.doe import PB12_PAPER_TABLE5, read_design_csv
from warpdem.errors import InputError


@pytest.fixture
def main(monkeypatch):
    """``warpdem.cli.main`` with only the doe command registered (independent of other commands)."""
    monkeypatch.setattr(cli, "COMMAND_MODULES", ["warpdem.commands.doe"])
    return cli.main


def _write(path, header, rows, comment="# source: cotton-stalk paper"):
    lines = [comment, ",".join(header)] + [",".join(f"{v:g}" for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def bbd_csv(tmp_path):
    actual = np.column_stack([f.decode(BB_TABLE9[:, j]) for j, f in enumerate(BB_FACTORS)])
    rows = np.column_stack([np.arange(1, 18), actual, BB_TABLE9[:, 3]])
    return _write(tmp_path / "bbd.csv", ["run", "x1", "x2", "x5", "angle"], rows)


def test_doe_is_a_registered_command():
    """The doe command is in the CLI's module list."""
    from warpdem.commands import COMMAND_MODULES

    assert "warpdem.commands.doe" in COMMAND_MODULES


def test_analyze_json_reproduces_table10(main, bbd_csv, capsys):
    """analyze --json on Table 9 (actual units, run column ignored) gives Table 10's SS and R² 0.963."""
    assert main(["doe", "analyze", str(bbd_csv), "--response", "angle", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "quadratic" and [f["name"] for f in out["factors"]] == ["x1", "x2", "x5"]
    assert out["factors"][0]["low"] == pytest.approx(0.06) and out["factors"][0]["high"] == pytest.approx(
        0.08
    )
    anova = {r["source"]: r for r in out["anova"]}
    assert anova["Residual"]["ss"] == pytest.approx(71.30, abs=0.006)
    assert anova["Lack of Fit"]["ss"] == pytest.approx(15.68, abs=0.006)
    assert anova["Pure Error"]["df"] == 4 and anova["Residual"]["f"] is None
    assert out["fit_statistics"]["r2"] == pytest.approx(0.963, abs=5e-4)
    actual = {r["term"]: r["estimate"] for r in out["coefficients_actual"]}
    assert actual["x1^2"] == pytest.approx(43812.5)
    assert out["effects"] is None


def test_analyze_text_and_reduced_model(main, bbd_csv, capsys):
    """The text output shows the ANOVA, the fit statistics and the removed terms of the reduced model."""
    assert main(["doe", "analyze", str(bbd_csv), "--response", "angle", "--model", "reduced"]) == 0
    text = capsys.readouterr().out
    for expected in (
        "Lack of Fit",
        "Pure Error",
        "Cor Total",
        "Adeq Precision",
        "Predicted R²",
        "x5^2 (0.1725)",
    ):
        assert expected in text


def test_analyze_two_level_design_prints_effects_and_plots(main, tmp_path, capsys):
    """A coded Plackett–Burman table gives the effects of Table 6 and writes half-normal/Pareto PNGs."""
    rows = np.column_stack([PB12_PAPER_TABLE5, PB_ANGLES])
    path = _write(tmp_path / "pb.csv", [f.name for f in PB_FACTORS] + ["angle"], rows)
    args = [
        "doe",
        "analyze",
        str(path),
        "--response",
        "angle",
        "--coded",
        "--json",
        "--plots",
        str(tmp_path / "p"),
    ]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    effects = {e["factor"]: e for e in out["effects"]}
    assert effects["x2"]["effect"] == pytest.approx(15.91, abs=0.006) and effects["x2"]["rank"] == 1
    assert out["model"] == "linear"
    assert (tmp_path / "p" / "half_normal.png").stat().st_size > 1000
    assert str(tmp_path / "p" / "pareto.png") in out["plots"]


def test_solve_json_hits_target(main, bbd_csv, capsys):
    """solve --json returns a chosen point predicting the target, inside the box, with samples."""
    assert main(["doe", "solve", str(bbd_csv), "--response", "angle", "--target", "29.26", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["chosen"]["predicted"] == pytest.approx(29.26, abs=1e-6)
    for f in BB_FACTORS:
        assert f.low <= out["chosen"][f.name] <= f.high
    assert out["n_samples"] > 5 and len(out["samples"]) == 5
    assert "nearest to the design centre" in out["rule"]


def test_solve_unreachable_target_is_a_clear_error(main, bbd_csv, capsys):
    """An unreachable target exits 2 with the reachable range, no traceback."""
    assert main(["doe", "solve", str(bbd_csv), "--response", "angle", "--target", "90"]) == 2
    err = capsys.readouterr().err
    assert "outside the reachable range" in err and "63.1" in err and "Traceback" not in err


def test_malformed_csv_names_row_and_column(main, tmp_path, capsys):
    """A non-numeric cell and a missing column are rejected naming the file, row, line and column."""
    bad = tmp_path / "bad.csv"
    bad.write_text("# comment\nx1,x2,angle\n1,0,30\n-1,abc,31\n0,1,32\n")
    with pytest.raises(InputError, match=r"bad\.csv: row 2 \(line 4\), column 'x2': 'abc' is not allowed"):
        read_design_csv(bad, "angle")
    assert main(["doe", "analyze", str(bad), "--response", "angle"]) == 2
    assert "row 2 (line 4), column 'x2'" in capsys.readouterr().err
    empty = tmp_path / "empty_cell.csv"
    empty.write_text("x1,x2,angle\n1,0,\n")
    with pytest.raises(InputError, match="column 'angle': an empty cell"):
        read_design_csv(empty, "angle")
    with pytest.raises(InputError, match=r"factor column\(s\) \['x3'\] not found"):
        read_design_csv(bad, "angle", ["x1", "x3"])
    assert main(["doe", "analyze", str(bad), "--response", "y"]) == 2
    assert "response column 'y' not found" in capsys.readouterr().err


def test_coded_input_with_ranges_and_reference_point(main, tmp_path, bbd_csv, capsys):
    """Coded columns with --range give the same actual-unit equation as actual columns; --reference
    moves the chosen solution towards the reference."""
    coded = _write(tmp_path / "coded.csv", ["x1", "x2", "x5", "angle"], BB_TABLE9)
    ranges = [f"--range={f.name}={f.low}:{f.high}" for f in BB_FACTORS]
    assert main(["doe", "analyze", str(coded), "--response", "angle", "--coded", "--json", *ranges]) == 0
    from_coded = json.loads(capsys.readouterr().out)["coefficients_actual"]
    assert main(["doe", "analyze", str(bbd_csv), "--response", "angle", "--json"]) == 0
    from_actual = json.loads(capsys.readouterr().out)["coefficients_actual"]
    assert [r["estimate"] for r in from_coded] == pytest.approx([r["estimate"] for r in from_actual])
    base = ["doe", "solve", str(bbd_csv), "--response", "angle", "--target", "35", "--json"]
    assert main(base) == 0
    centre = json.loads(capsys.readouterr().out)["chosen"]
    assert main([*base, "--reference", "x5=0.45"]) == 0
    near = json.loads(capsys.readouterr().out)
    assert near["chosen"]["x5"] > centre["x5"] and near["chosen"]["predicted"] == pytest.approx(35, abs=1e-6)
    assert "reference point" in near["rule"]
