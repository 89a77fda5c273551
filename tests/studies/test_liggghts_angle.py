"""The LIGGGHTS peer case rebuilt in warpdem gives the peer's angle of repose within 2 deg, both final
piles measured by warpdem's own instrument (slow: LIGGGHTS ~3-4 min, then warpdem ~3-4 min on 2 CPU
cores; skipped without the ``liggghts`` executable)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("liggghts") is None, reason="liggghts not installed (apt-get install liggghts)"
)
def test_liggghts_peer_angle_within_2_deg(tmp_path):
    """``studies/benchmarks/liggghts_angle.py`` runs the peer's ``./run.sh full 1`` in a scratch copy,
    then the same 7.2 s sequence in warpdem with the peer's rolling law (``cdt``), and measures both
    final states the same way: silhouette and height-map angles agree within 2 deg."""
    p = subprocess.run(
        [sys.executable, str(ROOT / "studies/benchmarks/liggghts_angle.py"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads((tmp_path / "results.json").read_text())
    lig, wd = res["liggghts"], res["warpdem_cdt"]
    assert wd["rolling_model"] == "cdt" and wd["total_steps"] == 200_001
    assert lig["on_pile"] >= 2990 and wd["on_pile"] >= 2990
    d = res["difference_cdt_minus_liggghts"]
    assert abs(d["silhouette_deg"]) <= 2.0, (lig["silhouette_deg"], wd["silhouette_deg"])
    assert abs(d["heightmap_deg"]) <= 2.0, (lig["heightmap_deg"], wd["heightmap_deg"])
    assert (tmp_path / "angle_liggghts.png").is_file() and (tmp_path / "angle_warpdem_cdt.png").is_file()
