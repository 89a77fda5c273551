"""Rigid-body integration: free rotation invariants, free fall, clump restitution, rolling friction."""

import numpy as np
import pytest
from helpers import soft_scene, sphere
from scipy.spatial.transform import Rotation

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation


def _L_and_E(sim):
    q = sim.body_orientations()[0]
    w = sim.body_angular_velocities()[0]
    inertia = sim.model.body_inertia.numpy()[0].astype(float)
    R = Rotation.from_quat(q).as_matrix()
    Iw = R @ np.diag(inertia) @ R.T
    return Iw @ w, 0.5 * w @ Iw @ w


def test_free_rotation_of_an_asymmetric_clump_conserves_L_and_energy():
    """An L-shaped clump spinning about a non-principal axis keeps its angular momentum and energy."""
    offs = np.array([[0, 0, 0], [0.006, 0, 0], [0.012, 0, 0], [0, 0.006, 0], [0, 0.012, 0.003]])
    tpl = ClumpTemplate("L", offs, np.full(5, 0.004))
    scene = soft_scene(gravity=(0, 0, 0), plane=False, dt=5e-5)
    scene.add_body(tpl, (0, 0, 0), "p", angular_velocity=(200.0, 70.0, -120.0))
    sim = Simulation(scene)
    L0, E0 = _L_and_E(sim)
    w0 = sim.body_angular_velocities()[0]
    turns, max_tilt = 0.0, 0.0
    for _ in range(20):
        sim.step(500)
        w = sim.body_angular_velocities()[0]
        turns += np.linalg.norm(w) * 500 * sim.dt / (2 * np.pi)
        max_tilt = max(
            max_tilt, np.degrees(np.arccos(np.dot(w, w0) / np.linalg.norm(w) / np.linalg.norm(w0)))
        )
        L, E = _L_and_E(sim)
        assert np.linalg.norm(L - L0) < 1e-5 * np.linalg.norm(L0)
        assert abs(E - E0) < 1e-4 * E0
    assert turns > 15  # many precession periods
    assert max_tilt > 10  # omega wanders about L: the clump tumbles, the test is not trivial


def test_free_fall_is_exact_for_symplectic_euler():
    """Without contacts, x(n) = x0 + g dt^2 n(n+1)/2 (semi-implicit Euler), to float32 precision."""
    scene = soft_scene(plane=False)
    scene.add_body(sphere(), (0, 0, 1.0), "p")
    sim = Simulation(scene)
    n = 1000
    sim.step(n)
    z_ref = 1.0 - 9.81 * sim.dt**2 * n * (n + 1) / 2
    assert sim.body_positions()[0, 2] == pytest.approx(z_ref, abs=2e-6)


@pytest.mark.parametrize("e", [0.3, 0.7])
def test_clump_bouncing_end_on_rebounds_with_e(e):
    """A stalk clump falling end-on (one sphere contact through its centre of mass) rebounds at e.

    (Falling flat it touches with all its spheres at once; with EDEM's convention m* = clump mass for
    every contact, the damping of n parallel contacts is sqrt(n) too strong and the clump rebounds
    below e: a known property of multi-sphere models, see the next test.)"""
    scene = soft_scene(gravity=(0, 0, 0), friction=0.3, restitution=e, rolling_model="none", dt=2e-6)
    stalk = ClumpTemplate.stalk(0.040)
    down = (0.0, -np.sqrt(0.5), 0.0, np.sqrt(0.5))  # template x axis -> world +z
    scene.add_body(stalk, (0, 0, 0.020 + 1e-5), "p", velocity=(0, 0, -1.0), orientation=down)
    sim = Simulation(scene)
    sim.step(4000)
    assert sim.solver.diagnostics().contacts == 0
    assert sim.body_velocities()[0, 2] == pytest.approx(e, rel=0.01)
    assert np.linalg.norm(sim.body_angular_velocities()[0]) < 1e-2


def test_clump_bouncing_flat_rebounds_below_e():
    """Falling flat, the n simultaneous contacts share the clump mass: the rebound is below e but the
    clump leaves the plane without spin."""
    scene = soft_scene(gravity=(0, 0, 0), friction=0.3, restitution=0.7, rolling_model="none", dt=2e-6)
    scene.add_body(ClumpTemplate.stalk(0.040), (0, 0, 0.00501), "p", velocity=(0, 0, -1.0))
    sim = Simulation(scene)
    sim.step(4000)
    v = sim.body_velocities()[0, 2]
    assert 0.0 < v < 0.7
    assert np.linalg.norm(sim.body_angular_velocities()[0]) < 1e-2


@pytest.mark.parametrize("model", ["standard", "epsd", "cdt"])
def test_rolling_friction_decelerates_a_rolling_sphere_at_5_7_mu_r_g(model):
    """Fully mobilised rolling resistance mu_r F_n R on a rolling sphere gives dv/dt = -(5/7) mu_r g,
    and the sphere comes to rest without spinning backwards."""
    mu_r, g, r, v0 = 0.05, 9.81, 0.005, 0.2
    scene = soft_scene(friction=0.8, rolling=mu_r, restitution=0.5, rolling_model=model)
    e_eff = 1.0 / ((1 - 0.09) / 1e7 + (1 - 0.09) / 2e11)
    m = 2500 * 4 / 3 * np.pi * r**3
    delta = (m * g / (4 / 3 * e_eff * np.sqrt(r))) ** (2 / 3)
    scene.add_body(sphere(r), (0, 0, r - delta), "p", velocity=(v0, 0, 0), angular_velocity=(0, v0 / r, 0))
    sim = Simulation(scene)
    sim.step(int(0.02 / sim.dt))  # past the start of the contact (the EPSD spring builds up)
    v1, n = sim.body_velocities()[0, 0], int(0.08 / sim.dt)
    sim.step(n)
    a = (sim.body_velocities()[0, 0] - v1) / (n * sim.dt)
    assert a == pytest.approx(-5 / 7 * mu_r * g, rel=0.01)
    sim.step(int(0.5 / sim.dt))
    assert abs(sim.body_velocities()[0, 0]) < 1e-3
    assert abs(sim.body_angular_velocities()[0, 1]) < 0.2


def test_parked_bodies_wait_for_their_release_time():
    """A body with release_time stays put, touches nothing, and then falls like a fresh one."""
    scene = soft_scene(plane=False)
    scene.add_body(sphere(), (0, 0, 1.0), "p")
    scene.add_body(sphere(), (0, 0, 1.0), "p", release_time=0.05)  # overlaps the first: parked, no contact
    sim = Simulation(scene)
    n_release = int(np.ceil(0.05 / sim.dt - 1e-9))
    sim.step(n_release)
    assert np.array_equal(sim.body_positions()[1], [0, 0, 1.0])
    assert sim.body_velocities()[1, 2] == 0.0
    sim.step(1000)
    z0, z1 = sim.body_positions()[:, 2]
    n0, n1 = n_release + 1000, 1000
    assert z1 == pytest.approx(1.0 - 9.81 * sim.dt**2 * n1 * (n1 + 1) / 2, abs=2e-6)
    assert z0 == pytest.approx(1.0 - 9.81 * sim.dt**2 * n0 * (n0 + 1) / 2, abs=2e-6)
