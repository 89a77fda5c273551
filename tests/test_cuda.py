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
    from warpdem.fidelity import PRESETS
    from warpdem.procedures import run_cylinder_lift
    from warpdem.procedures.batched import run_batched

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


def test_captured_step_loop_on_cuda():
    """Solver.step through CUDA graphs (a conditional while node per pair-list buffer, the host
    rebuilding the list between replays): spheres falling apart (no contacts, so no unordered
    atomic sums) end bit-identical to the plain loop, with the same step and rebuild counts; a pile
    settles to the plain loop's kinetic energy. Needs CUDA 12.4+ for conditional nodes; without
    them the solver must fall back to the plain loop (use_graphs False)."""
    import numpy as np

    from warpdem.bench import peer_materials, sphere_pile_scene
    from warpdem.clumps import ClumpTemplate
    from warpdem.engine import Simulation
    from warpdem.engine.solver import _graphs_supported
    from warpdem.scene import Plane, Scene, SolverSettings

    def falling(use_graphs):
        scene = Scene(settings=SolverSettings(dt=2e-5, skin=0.002))
        peer_materials(scene)
        tpl = ClumpTemplate.sphere(0.005)
        scene.add_template(tpl)
        pos = np.array([[0.05 * i, 0.05 * j, 1.0] for i in range(8) for j in range(8)])
        vel = np.tile([0.0, 0.0, -2.0], (len(pos), 1))
        scene.add_bodies(np.zeros(len(pos), int), pos, "stalk", velocities=vel)
        scene.add_wall(Plane(material="steel", name="floor"))
        sim = Simulation(scene, device="cuda")
        sim.solver.use_graphs = use_graphs and sim.solver.use_graphs
        sim.step(3)
        sim.step(997)
        return sim

    a, b = falling(False), falling(True)
    assert b.solver.use_graphs == _graphs_supported("cuda")
    if b.solver.use_graphs:
        assert b.solver._graphs
    assert a.solver.steps == b.solver.steps == 1000 == int(b.state.step.numpy()[0])
    assert a.solver.broadphase.builds == b.solver.broadphase.builds > 2
    assert np.array_equal(a.body_positions(), b.body_positions())
    assert np.array_equal(a.body_velocities(), b.body_velocities())

    energies = []
    for use_graphs in (False, True):
        sim = Simulation(sphere_pile_scene(1000), device="cuda")
        sim.solver.use_graphs = use_graphs and sim.solver.use_graphs
        sim.step(2000)
        energies.append(sim.solver.diagnostics().kinetic_energy)
    assert abs(energies[0] - energies[1]) <= 0.05 * max(energies) + 1e-9
