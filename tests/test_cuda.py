"""The same kernels on a CUDA device (skipped where Warp finds none: run them on a GPU machine with
``python -m pytest -q tests/test_cuda.py``, or all GPU checks at once with
``bash studies/benchmarks/gpu_session.sh``)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import warp as wp

wp.init()
pytestmark = pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="no CUDA device")


def test_verification_passes_on_cuda():
    """Chung-Ooi 1-8 and MFiX DEM02/DEM04 through the engine on the GPU."""
    from warpdem import engine
    from warpdem.verify import run_all

    engine.set_default_device("cuda")
    try:
        checks = run_all()
    finally:
        engine.set_default_device("cpu")
    failed = [c for c in checks if not c.passed]
    assert not failed, failed


def test_batched_worlds_on_cuda_agree_with_separate_runs():
    """Two cylinder lifts as one batch on the GPU give the angles of separate GPU runs within the
    seed-to-seed scatter (atomic sums are unordered on a GPU: not bit-identical)."""
    from warpdem.procedures import run_cylinder_lift
    from warpdem.procedures.batched import run_batched
    from warpdem.procedures.fidelity import PRESETS

    fid = replace(PRESETS["smoke"], name="smoke-60", clump_count=60)
    jobs = [
        {"params": {"static_friction_stalk_stalk": mu}, "fidelity": fid, "seed": 7, "device": "cuda"}
        for mu in (0.3, 0.6)
    ]
    batched = run_batched(run_cylinder_lift, jobs)
    for b, job in zip(batched, jobs):
        assert not isinstance(b, BaseException), b
        alone = run_cylinder_lift(**job)
        assert abs(b.angle_deg - alone.angle_deg) < 8.0  # smoke-60 piles scatter by several degrees
