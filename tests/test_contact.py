"""Contact law: momentum conservation, tangential history across list rebuilds, pair tables."""

import numpy as np
import pytest
from helpers import soft_scene, sphere

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation


def test_isolated_pair_conserves_momentum():
    """An oblique, spinning, frictional, damped sphere-clump impact keeps total linear and angular
    momentum."""
    scene = soft_scene(gravity=(0, 0, 0), plane=False, friction=0.4, restitution=0.6, rolling_model="none")
    scene.add_body(
        sphere(0.005), (-0.0051, 0.001, 0), "p", velocity=(1.0, 0.1, 0), angular_velocity=(0, 30, 5)
    )
    scene.add_body(
        ClumpTemplate.row(3, 0.004, 0.004),
        (0.008, 0, 0),
        "p",
        velocity=(-0.5, 0, 0.2),
        orientation=(0, 0, 0.3826834, 0.9238795),
    )
    sim = Simulation(scene)
    m = sim.body_masses()
    inertia = sim.model.to_user(sim.model.body_inertia.numpy()).astype(float)

    def momenta():
        x, v, w, q = (
            sim.body_positions(),
            sim.body_velocities(),
            sim.body_angular_velocities(),
            sim.body_orientations(),
        )
        from scipy.spatial.transform import Rotation

        p = (m[:, None] * v).sum(0)
        L = np.zeros(3)
        for b in range(2):
            R = Rotation.from_quat(q[b]).as_matrix()
            L += R @ np.diag(inertia[b]) @ R.T @ w[b] + m[b] * np.cross(x[b], v[b])
        return p, L

    p0, L0 = momenta()
    contacts = 0
    for _ in range(40):
        sim.step(25)
        contacts += sim.solver.diagnostics().contacts
    p1, L1 = momenta()
    assert contacts > 0
    assert np.allclose(p1, p0, atol=1e-6 * np.abs(p0).max())
    assert np.allclose(L1, L0, atol=2e-4 * np.linalg.norm(L0))


def test_tangential_history_survives_rebuild():
    """A rebuild of the contact list copies each surviving pair's tangential spring unchanged."""
    scene = soft_scene(gravity=(0, 0, 0), plane=False, friction=0.8, restitution=0.9)
    scene.add_body(sphere(), (0, 0, 0), "p")
    scene.add_body(sphere(), (0.0099, 0, 0), "p", velocity=(0, 0.05, 0))  # overlapping, sliding sideways
    sim = Simulation(scene)
    sim.step(5)
    bp = sim.solver.broadphase
    before = bp.pairs.shear.numpy()[0].copy()
    assert np.linalg.norm(before) > 0
    sim.solver.rebuild_flag.fill_(1)
    builds = bp.builds
    sim.solver._rebuild()
    assert bp.builds == builds + 1
    assert int(bp.pair_count.numpy()[0]) == 1
    assert np.array_equal(bp.pairs.shear.numpy()[0], before)


def test_rebuild_every_step_matches_lazy_rebuilds():
    """Rebuilding the list at every step changes nothing but rounding: history is not lost."""

    def run(force: bool):
        scene = soft_scene(friction=0.6, rolling=0.05)
        rng = np.random.default_rng(3)
        for k in range(30):
            scene.add_body(
                sphere(), (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.006 + 0.011 * k), "p"
            )
        sim = Simulation(scene)
        for _ in range(1500):
            if force:
                sim.solver.rebuild_flag.fill_(1)
            sim.step(1)
        return sim.body_positions(), sim.solver.broadphase.builds

    lazy, n_lazy = run(False)
    forced, n_forced = run(True)
    assert n_forced > 10 * n_lazy
    assert np.max(np.abs(lazy - forced)) < 1e-5


@pytest.mark.parametrize("e_pp,e_pw", [(0.8, 0.3)])
def test_pair_table_has_separate_particle_and_wall_values(e_pp, e_pw):
    """Particle-particle and particle-wall pairs each use their own restitution (paper Table 2)."""
    scene = soft_scene(gravity=(0, 0, 0), rolling_model="none")
    scene.set_interaction("p", "p", friction=0.0, rolling_friction=0.0, restitution=e_pp)
    scene.set_interaction("p", "w", friction=0.0, rolling_friction=0.0, restitution=e_pw)
    scene.add_body(sphere(), (0, 0, 0.00501), "p", velocity=(0, 0, -0.5))  # onto the floor
    scene.add_body(sphere(), (0.1, 0, 0.0601), "p", velocity=(0, 0, -0.5))  # onto a free sphere, far above
    scene.add_body(sphere(), (0.1, 0, 0.0500), "p")
    scene.settings.dt = 2e-6
    sim = Simulation(scene)
    sim.step(3000)
    v = sim.body_velocities()
    assert v[0, 2] / 0.5 == pytest.approx(e_pw, rel=0.02)
    # two equal masses: relative rebound speed / impact speed = e
    assert (v[1, 2] - v[2, 2]) / 0.5 == pytest.approx(e_pp, rel=0.02)
