"""The command line: discoverable subcommands, bench JSON, README and CI agreeing."""

import json
import re
import subprocess
import sys
from pathlib import Path

from warpdem.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_help_lists_the_subcommands(capsys):
    """``warpdem --help`` names verify and bench."""
    try:
        main(["--help"])
    except SystemExit:
        pass
    out = capsys.readouterr().out
    assert "verify" in out and "bench" in out


def test_bench_json_smoke(capsys):
    """``warpdem bench --json`` on a tiny configuration gives the documented keys with sane numbers."""
    assert (
        main(
            [
                "bench",
                "--json",
                "--clumps",
                "20",
                "--settle",
                "0.01",
                "--steps",
                "50",
                "--sizes",
                "300",
                "--budget",
                "30000",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert {"device", "spheres", "steps", "sphere_steps_per_s", "results"} <= set(out)
    assert out["device"] == "cpu" and out["steps"] == 50 and out["sphere_steps_per_s"] > 0
    assert len(out["results"]) == 2


def test_bad_cli_input_is_an_error_without_traceback():
    """A malformed option value gives exit status 2 and one line naming it, not a traceback."""
    p = subprocess.run(
        [sys.executable, "-m", "warpdem.cli", "verify", "--tests", "x"], capture_output=True, text=True
    )
    assert p.returncode == 2
    assert "--tests" in p.stderr and "Traceback" not in p.stderr


def test_ci_runs_the_readme_test_command():
    """.ci/run installs and tests exactly as the README's test set-up command says."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    block = re.search(r"<!-- tests-command -->\s*```(?:bash|sh)?\n(.*?)```", readme, re.S)
    assert block, "README must mark its test command with <!-- tests-command -->"
    cmd = block.group(1).strip().splitlines()[-1].strip()
    assert cmd in ci


def test_readme_main_command_runs_the_cotton_stalk_study():
    """The README's main job is the cotton-stalk study at its default fidelity, and that study's
    folder and its default fidelity exist (the command line parses it)."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- main-command -->\s*```(?:bash|sh)?\n(.*?)```", readme, re.S)
    assert block, "README must mark its main command with <!-- main-command -->"
    cmd = block.group(1).strip().splitlines()[-1].strip()
    assert cmd.endswith("warpdem study studies/cotton_stalk"), cmd
    import tomllib

    study = tomllib.loads((ROOT / "studies" / "cotton_stalk" / "study.toml").read_text())
    assert study["study"]["default_fidelity"] in study["fidelity"]
