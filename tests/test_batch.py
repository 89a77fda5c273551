"""Batched worlds: several runs packed into one model give each world the result of its own run."""

import numpy as np
import pytest
from helpers import gated_world

from warpdem.engine import Simulation
from warpdem.engine.batch import BatchedSimulation, combine_scenes
from warpdem.errors import SceneError


def _world(friction: float, seed: int):
    return gated_world(friction, seed)


def test_batched_worlds_match_separate_runs():
    """Three worlds with different frictions (and a moving gate) advanced together end exactly
    where each ends when run alone."""
    params = [(0.2, 1), (0.5, 2), (0.8, 3)]
    steps = 3000
    batch = BatchedSimulation([_world(*p) for p in params])
    batch.step(steps)
    for k, p in enumerate(params):
        alone = Simulation(_world(*p))
        alone.step(steps)
        assert np.array_equal(batch.body_positions(k), alone.body_positions())
    # the worlds really differ (their frictions matter)
    assert np.max(np.abs(batch.body_positions(0) - batch.body_positions(2))) > 1e-3


def test_worlds_do_not_interact():
    """The floor plane of one world does not touch the particles of another (material groups)."""
    scene, ranges, spacing = combine_scenes([_world(0.5, 1), _world(0.5, 1)])
    assert scene.material_groups["w0:p"] != scene.material_groups["w1:p"]
    assert len(ranges[0]) == len(ranges[1]) == 12 and spacing == 0.0


def test_worlds_must_share_the_time_step():
    """Worlds with different time steps cannot share one kernel sequence: a clear error."""
    a, b = _world(0.5, 1), _world(0.5, 1)
    b.settings.dt = 2e-5
    with pytest.raises(SceneError, match="dt"):
        combine_scenes([a, b])
