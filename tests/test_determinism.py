"""Same scene and seed on the same device give bit-identical states."""

import numpy as np

from warpdem.bench import stalk_pile_scene
from warpdem.engine import Simulation


def _run():
    scene = stalk_pile_scene(40, seed=5, fill_height=0.25)
    sim = Simulation(scene)
    sim.step(1500)
    return sim.body_positions(), sim.body_orientations(), sim.body_velocities()


def test_two_runs_are_bit_identical_on_cpu():
    """Two runs of a 40-clump pour (contacts, rebuilds, walls) agree to the last bit."""
    a, b = _run(), _run()
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_a_different_seed_gives_a_different_pile():
    """The seed enters the placement: another seed, another pile."""
    sim = Simulation(stalk_pile_scene(40, seed=6, fill_height=0.25))
    assert not np.array_equal(
        sim.body_positions(), Simulation(stalk_pile_scene(40, seed=5, fill_height=0.25)).body_positions()
    )


def _pile_states(use_graphs: bool):
    from warpdem.bench import sphere_pile_scene

    sim = Simulation(sphere_pile_scene(300))
    sim.solver.use_graphs = use_graphs
    for n in (1, 2, 3, 60, 7, 150):  # plain steps below GRAPH_MIN_STEPS, captured loops above
        sim.step(n)
    s = sim.state
    return (
        [a.numpy() for a in (s.body_pos, s.body_vel, s.body_omega, s.body_force, s.wall_force)],
        (sim.solver.steps, int(s.step.numpy()[0]), sim.solver.broadphase.builds),
        bool(sim.solver._graphs) and sim.solver.use_graphs,
    )


def test_captured_step_loop_is_bit_identical_to_the_plain_loop():
    """Solver.step through captured graphs (the host rebuilding the list between replays) gives the
    plain loop's states, forces, step count and rebuilds to the last bit."""
    a, ca, ga = _pile_states(False)
    b, cb, gb = _pile_states(True)
    assert gb and not ga  # the second run went through captured graphs
    assert ca == cb and ca[0] == 223 and ca[2] >= 1
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_captured_step_loop_stops_at_an_error_like_the_plain_loop():
    """A NaN injected mid-run stops the captured loop at the same step, naming the same body."""
    import pytest
    from helpers import soft_scene, sphere

    from warpdem.errors import SimulationError

    for use_graphs in (False, True):
        scene = soft_scene()
        scene.add_body(sphere(), (0, 0, 0.5), "p")
        scene.add_body(sphere(), (0.1, 0, 0.5), "p")
        sim = Simulation(scene)
        sim.solver.use_graphs = use_graphs
        sim.step(10)
        v = sim.body_velocities()
        v[1, 0] = np.nan
        sim.set_body_velocities(v)
        with pytest.raises(SimulationError, match=r"non-finite .* at step 10 .*body 1"):
            sim.step(50)
        assert sim.solver.steps == 11
