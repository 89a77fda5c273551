"""Batched worlds running whole procedures (warpdem.procedures.batched): each world, with its own
parameters, rest criterion and stage times, ends exactly where it ends alone (CPU)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from warpdem.fidelity import PRESETS
from warpdem.io.frames import load_frames
from warpdem.procedures import run_cylinder_lift
from warpdem.procedures.batched import run_batched

FID = replace(PRESETS["smoke"], name="smoke-60", clump_count=60)
POINTS = [
    {"static_friction_stalk_stalk": 0.3, "rolling_friction_stalk_stalk": 0.05},
    {"static_friction_stalk_stalk": 0.5, "rolling_friction_stalk_stalk": 0.09},
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("batched")
    jobs = [
        {"params": p, "fidelity": FID, "seed": 3 + k, "out_dir": root / f"batch{k}", "device": "cpu"}
        for k, p in enumerate(POINTS)
    ]
    batched = run_batched(run_cylinder_lift, jobs)
    alone = [run_cylinder_lift(**{**j, "out_dir": root / f"alone{k}"}) for k, j in enumerate(jobs)]
    return root, batched, alone


def test_each_world_gives_what_it_gives_alone(runs):
    root, batched, alone = runs
    for k, (b, a) in enumerate(zip(batched, alone)):
        assert not isinstance(b, BaseException), b
        assert b.angle_deg == a.angle_deg and b.view_angles_deg == a.view_angles_deg
        fb, fa = (
            load_frames(root / f"batch{k}" / "frames.npz"),
            load_frames(root / f"alone{k}" / "frames.npz"),
        )
        assert np.array_equal(fb["time"], fa["time"])  # same stage ends (rest criteria decided alike)
        assert np.array_equal(fb["sphere_pos"], fa["sphere_pos"])
        assert np.array_equal(fb["wall_pos"], fa["wall_pos"])
        assert [s.end_time for s in b.stages] == [s.end_time for s in a.stages]
    # the worlds differ (their parameters act), and the stages ended at different times
    assert batched[0].angle_deg != batched[1].angle_deg


def test_a_failing_world_fails_its_run_only_at_setup():
    """A run whose parameters are refused before the batch is built ends with its own error; the
    others still run."""
    jobs = [
        {"params": {"static_friction_stalk_stalk": -1.0}, "fidelity": FID, "seed": 1},
        {"params": POINTS[0], "fidelity": FID, "seed": 1},
    ]
    out = run_batched(run_cylinder_lift, jobs)
    assert isinstance(out[0], Exception) and "static_friction" in str(out[0])
    assert not isinstance(out[1], BaseException) and 0 < out[1].angle_deg < 90


def test_runs_with_different_time_steps_go_into_separate_batches(tmp_path):
    """A density change changes the Rayleigh time step: those runs are batched apart, and each
    still gives what it gives alone."""
    jobs = [
        {"params": {"density": d}, "fidelity": FID, "seed": 5, "out_dir": tmp_path / f"b{k}"}
        for k, d in enumerate((1000.0, 1200.0, 1000.0))
    ]
    batched = run_batched(run_cylinder_lift, jobs)
    for k, job in enumerate(jobs):
        alone = run_cylinder_lift(**{**job, "out_dir": None})
        assert batched[k].angle_deg == alone.angle_deg
    import json

    batch = [json.loads((tmp_path / f"b{k}" / "result.json").read_text())["batch"] for k in range(3)]
    assert batch == [{"worlds": 2, "world": 0}, {"worlds": 1, "world": 0}, {"worlds": 2, "world": 1}]


@pytest.mark.slow
def test_batched_executor_gives_the_local_pool_results(tmp_path):
    """run_all(executor="batched") — the GPU path's runner, here on the CPU — stores, run by run,
    the results a pool of separate processes gives."""
    from warpdem.run import RunSpec, run_all

    specs = [
        RunSpec(
            "warpdem.procedures.cylinder_lift:run_for_runner",
            params=dict(p),
            seed=11,
            fidelity="smoke",
        )
        for p in POINTS
    ]
    batched = run_all(specs, tmp_path / "batched", executor="batched", progress=False)
    local = run_all(specs, tmp_path / "local", executor="local", workers=2, progress=False)
    for b, a in zip(batched, local):
        assert b.ok and a.ok
        assert b.result["angle_deg"] == a.result["angle_deg"]
        assert b.result["batch"] == {"worlds": 2, "world": specs.index(b.spec)} and a.result["batch"] is None


def test_the_drop_and_throw_tests_batch_bit_for_bit():
    """The drop test and the throw test (their own stopping rules, per-step callbacks) give, as the
    worlds of one batched model, exactly what each gives alone."""
    from warpdem.procedures.drop_test import DropRig, run_drop_test
    from warpdem.procedures.throw_test import ThrowRig, run_throw_test

    drops = [
        dict(params={"restitution_stalk_stalk": e}, fidelity="smoke", seed=s, rig=DropRig(pieces=6))
        for e, s in ((0.3, 0), (0.6, 1))
    ]
    for job, got in zip(drops, run_batched(run_drop_test, drops), strict=True):
        alone = run_drop_test(**job)
        assert got.record["e_app"] == alone.record["e_app"]
    throws = [dict(params=None, fidelity="smoke", seed=s, rig=ThrowRig(pieces=4)) for s in (0, 1)]
    for job, got in zip(throws, run_batched(run_throw_test, throws), strict=True):
        alone = run_throw_test(**job)
        assert got.record["touchdown_x_m"] == alone.record["touchdown_x_m"]
