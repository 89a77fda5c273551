"""``warpdem diagnose --scheduler tcp://...``: the runs of a diagnosis go to a Dask cluster started in
another process (as a user's cluster would be), and the verdict, the ranking and the scores are those
of the local process pool. The simulator is test_calib's analytic stand-in (milliseconds a run), so
this checks the plumbing: scheduler address -> executor -> workers that import the procedure -> the
run cache -> the same statistics."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from test_calib import _specs  # noqa: E402

from warpdem.cli import main  # noqa: E402

TESTS = Path(__file__).resolve().parent

CLUSTER = """
import sys, time
from distributed import LocalCluster
cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, scheduler_port=0,
                       dashboard_address=None)
print(cluster.scheduler_address, flush=True)
while True:
    time.sleep(1)
"""


@pytest.fixture
def cluster():
    """A two-worker Dask cluster in a separate process; yields its scheduler address."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen(
        [sys.executable, "-c", CLUSTER], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
    )
    try:
        t0 = time.time()
        line = proc.stdout.readline().strip()
        assert line.startswith("tcp://"), f"no scheduler address after {time.time() - t0:.0f} s: {line!r}"
        yield line
    finally:
        proc.kill()
        proc.wait(timeout=30)


def _diagnose(capsys, base, meas, cache, *extra) -> dict:
    args = ["diagnose", str(base), str(meas), "--json", "--quiet", "--cache", str(cache)]
    args += [
        "--candidates",
        "air_drag,liquid_bridge",
        "--verify",
        "0",
        "--seeds",
        "1",
        "--max-extra-seeds",
        "0",
    ]
    args += list(extra)
    rc = main(args)
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    return out


DRAG = '\n[[effects]]\nname = "air_drag"\ndrag_coefficient = 1.0\n'


def test_diagnose_on_a_dask_cluster_gives_the_local_pools_verdict(tmp_path, capsys, cluster):
    """Hidden air drag (cylinder + throwing on the stand-in, 92 runs): the cluster's diagnosis finds
    it as the local pool's does, with the same runs, ranking and scores."""
    truth, base = _specs(tmp_path, DRAG, ["cylinder_lift", "throwing"])
    meas = tmp_path / "meas.csv"
    assert main(["synth", str(truth), "--out", str(meas), "--quiet"]) == 0
    capsys.readouterr()
    local = _diagnose(capsys, base, meas, tmp_path / "local", "--executor", "local", "--workers", "2")
    dask = _diagnose(capsys, base, meas, tmp_path / "dask", "--scheduler", cluster)
    assert dask["runs"] == local["runs"] > 0 and dask["runs_cached"] == local["runs_cached"]
    assert dask["verdict"] == local["verdict"] == "effect_found" and dask["group"] == local["group"] == [
        "air_drag"
    ]
    assert [c["effect"] for c in dask["candidates"]] == [c["effect"] for c in local["candidates"]]
    assert [c["score"] for c in dask["candidates"]] == pytest.approx(
        [c["score"] for c in local["candidates"]]
    )


def test_scheduler_with_another_executor_is_refused(tmp_path, capsys):
    truth, base = _specs(tmp_path, DRAG, ["cylinder_lift"])
    args = [
        "diagnose",
        str(base),
        str(truth),
        "--json",
        "--scheduler",
        "tcp://127.0.0.1:1",
        "--executor",
        "local",
    ]
    rc = main(args)
    out = json.loads(capsys.readouterr().out)
    assert rc == 2 and "--scheduler is only used by --executor dask" in out["error"]["message"]
