"""The benchmark study runs end to end (smoke size, without LIGGGHTS) and writes its outputs."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_benchmark_study_smoke(tmp_path):
    """``studies/benchmarks/benchmark.py --smoke`` prints a table, writes results.json, RESULTS.md and
    the throughput plot, with positive throughputs and the machine recorded."""
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "studies/benchmarks/benchmark.py"),
            "--smoke",
            "--no-liggghts",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["machine"]["cpu_count"] >= 1
    assert res["warpdem_peer_case"]["one"]["pstep_per_s"] > 0
    assert all(r["sphere_steps_per_s"] > 0 for r in res["scaling"])
    assert (tmp_path / "throughput.png").stat().st_size > 1000
    assert "particle-steps/s" in (tmp_path / "RESULTS.md").read_text()
