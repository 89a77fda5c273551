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
