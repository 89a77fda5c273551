"""Guards: a blown-up run stops with an error naming the step, the time and the body."""

import numpy as np
import pytest
from helpers import soft_scene, sphere

from warpdem.engine import Simulation
from warpdem.errors import SimulationError


def test_runaway_overlap_stops_the_run_naming_the_body():
    """Two spheres created deeply overlapping stop the run at the first step, naming a body."""
    scene = soft_scene(gravity=(0, 0, 0), plane=False)
    scene.add_body(sphere(), (0, 0, 0), "p")
    scene.add_body(sphere(), (0.0, 0, 0.5), "p")
    scene.add_body(sphere(), (0.004, 0, 0), "p")  # 6 mm overlap on 5 mm spheres
    sim = Simulation(scene)
    with pytest.raises(SimulationError, match=r"runaway overlap at step 0 \(t = 0 s\), body 0"):
        sim.step(3)


def test_nan_stops_the_run():
    """A non-finite velocity (here injected) stops the run with the step and the body."""
    scene = soft_scene()
    scene.add_body(sphere(), (0, 0, 0.5), "p")
    scene.add_body(sphere(), (0.1, 0, 0.5), "p")
    sim = Simulation(scene)
    sim.step(10)
    v = sim.body_velocities()
    v[1, 0] = np.nan
    sim.set_body_velocities(v)
    with pytest.raises(SimulationError, match=r"non-finite .* at step 10 .*body 1") as err:
        sim.step(5)
    assert err.value.body == 1 and err.value.step == 10


def test_contact_list_overflow_is_a_clear_error():
    """A contact list too small for the pile raises an error that says how to fix it."""
    scene = soft_scene(contact_capacity=3)
    for k in range(10):
        scene.add_body(sphere(), (0.0101 * k, 0, 0.0051), "p")
    sim = Simulation(scene)
    with pytest.raises(SimulationError, match="contact list overflow.*contact_capacity"):
        sim.step(1)
