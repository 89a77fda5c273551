"""Kinematic analytic walls: contact geometry, wall velocity at the contact point, wall forces."""

import math

import numpy as np
import pytest
from helpers import soft_scene, sphere

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation
from warpdem.scene import Box, CylinderShell, Motion, Plane


def test_wall_force_of_a_resting_sphere_equals_its_weight():
    """A sphere at rest on the floor pushes on it with m g, and the wall force is readable."""
    scene = soft_scene(restitution=0.3)
    scene.add_body(sphere(), (0, 0, 0.0051), "p")
    sim = Simulation(scene)
    sim.step(int(0.3 / sim.dt))
    m = float(sim.model.body_mass.numpy()[0])
    assert sim.wall_forces()[0] == pytest.approx([0, 0, -m * 9.81], rel=1e-3, abs=1e-9)


def test_moving_wall_velocity_enters_the_contact():
    """A sphere resting on a plate that slides at constant speed is carried along (friction on the
    relative velocity v_sphere - v_wall) and ends up rolling/moving with the plate."""
    scene = soft_scene(friction=0.8, restitution=0.3, plane=False, rolling_model="none")
    scene.add_wall(
        Box(
            material="w",
            half_extents=(1.0, 0.1, 0.005),
            position=(0, 0, -0.005),
            motion=Motion.constant(velocity=(0.1, 0, 0)),
        )
    )
    scene.add_body(sphere(), (0, 0, 0.0051), "p")
    sim = Simulation(scene)
    sim.step(int(0.5 / sim.dt))
    v = sim.body_velocities()[0]
    w = sim.body_angular_velocities()[0]
    # no slip at the contact point: v + w x (-r z) = plate velocity; a free sphere on an accelerated-
    # then-uniform belt ends at 2/7 of the belt speed with rolling (mu large, no rolling friction)
    slip = v[0] + np.cross(w, [0, 0, -0.005])[0]
    assert slip == pytest.approx(0.1, abs=2e-3)
    assert v[0] == pytest.approx(2 / 7 * 0.1, rel=0.02)


def test_rotating_wall_velocity_is_omega_cross_r():
    """A plate spinning about z drags a sphere at radius rho along the local surface speed omega rho."""
    omega, rho = 2.0, 0.05
    scene = soft_scene(friction=0.8, restitution=0.3, plane=False, rolling_model="none")
    scene.add_wall(
        Box(
            material="w",
            half_extents=(0.2, 0.2, 0.005),
            position=(0, 0, -0.005),
            motion=Motion.constant(angular_speed=omega, axis=(0, 0, 1)),
        )
    )
    scene.add_body(sphere(), (rho, 0, 0.0051), "p")
    sim = Simulation(scene)
    sim.step(int(0.05 / sim.dt))  # settle on the plate (not yet far round)
    x = sim.body_positions()[0]
    v = sim.body_velocities()[0]
    w = sim.body_angular_velocities()[0]
    cp = v + np.cross(w, [0, 0, -0.005])
    wall_v = np.cross([0, 0, omega], [x[0], x[1], 0.0])
    assert np.linalg.norm(cp - wall_v) < 0.05 * np.linalg.norm(wall_v)


def test_wall_keyframe_motion_is_piecewise_linear():
    """Keyframed translation gives the interpolated position and the segment's velocity."""
    scene = soft_scene(plane=False)
    scene.add_wall(
        Plane(
            material="w",
            position=(0, 0, -1),
            motion=Motion.keyframes([0.0, 0.01, 0.02], positions=[(0, 0, 0), (0, 0, 0.1), (0, 0, 0.1)]),
        )
    )
    scene.add_body(sphere(), (0, 0, 0.5), "p")
    sim = Simulation(scene)
    n = int(round(0.005 / sim.dt))
    sim.step(n)
    t = n * sim.dt
    assert sim.state.wall_pos.numpy()[0, 2] == pytest.approx(-1 + 10 * t, abs=1e-6)
    assert sim.state.wall_vel.numpy()[0, 2] == pytest.approx(10.0, rel=1e-6)
    sim.step(int(0.02 / sim.dt))
    assert sim.state.wall_pos.numpy()[0, 2] == pytest.approx(-0.9, abs=1e-6)
    assert sim.state.wall_vel.numpy()[0, 2] == 0.0


@pytest.mark.parametrize("inside", [True, False])
def test_cylinder_shell_holds_spheres_inside_and_repels_outside(inside):
    """Spheres thrown radially at the tube from inside or outside bounce off its inner or outer face."""
    scene = soft_scene(gravity=(0, 0, 0), plane=False, restitution=0.5, rolling_model="none")
    scene.add_wall(CylinderShell(material="w", radius=0.05, height=0.1, thickness=0.003))
    rho = 0.03 if inside else 0.08
    vel = 0.5 if inside else -0.5
    for k in range(6):
        a = 2 * math.pi * k / 6
        scene.add_body(
            sphere(),
            (rho * math.cos(a), rho * math.sin(a), 0.05),
            "p",
            velocity=(vel * math.cos(a), vel * math.sin(a), 0),
        )
    sim = Simulation(scene)
    sim.step(int(0.15 / sim.dt))
    r = np.linalg.norm(sim.body_positions()[:, :2], axis=1)
    vr = np.sum(sim.body_velocities()[:, :2] * sim.body_positions()[:, :2], axis=1) / r
    if inside:
        assert np.all(r < 0.05 - 0.004) and np.all(vr < 0)
    else:
        assert np.all(r > 0.053 + 0.004) and np.all(vr > 0)
    assert np.allclose(np.abs(vr), 0.25, rtol=0.05)  # e = 0.5


def test_cylinder_rim_and_box_edge_give_one_contact():
    """A sphere on the tube's rim, or on a box edge, gets a single contact with the closest point."""
    scene = soft_scene(plane=False)
    scene.add_wall(CylinderShell(material="w", radius=0.05, height=0.1, thickness=0.004))
    scene.add_wall(Box(material="w", half_extents=(0.02, 0.02, 0.02), position=(0.5, 0, 0)))
    scene.add_body(sphere(), (0.052, 0, 0.1049), "p")  # on the rim
    scene.add_body(sphere(), (0.5 + 0.0234, 0, 0.0234), "p")  # on an edge, overlapping 1.7 mm
    sim = Simulation(scene)
    assert sim.solver.diagnostics().contacts == 2


def test_clump_pile_in_a_box_made_of_plates_stays_put():
    """A pile of clumps in a container built from solid Box plates settles and stays inside."""
    scene = soft_scene(friction=0.5, rolling=0.05, restitution=0.3)
    for x, y, hx, hy in (
        (0.06, 0, 0.005, 0.065),
        (-0.06, 0, 0.005, 0.065),
        (0, 0.06, 0.065, 0.005),
        (0, -0.06, 0.065, 0.005),
    ):
        scene.add_wall(Box(material="w", half_extents=(hx, hy, 0.05), position=(x, y, 0.05)))
    rng = np.random.default_rng(1)
    tpl = scene.add_template(ClumpTemplate.stalk(0.030))
    for k in range(30):
        scene.add_body(
            tpl,
            (rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.01 + 0.012 * k),
            "p",
            orientation=(0, 0, math.sin(k), math.cos(k)),
        )
    sim = Simulation(scene)
    sim.run(0.8)
    p = sim.sphere_positions()
    assert np.all(np.abs(p[:, :2]) < 0.055) and np.all(p[:, 2] > 0)
    assert sim.history[-1].kinetic_energy < 1e-4
