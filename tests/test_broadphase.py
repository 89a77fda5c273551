"""Broad phase: the hash-grid pair list against an O(N^2) brute force."""

import numpy as np
from helpers import soft_scene

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation


def _brute_pairs(pos, rad, body, skin):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(d < rad[:, None] + rad[None, :] + skin, k=1))
    keep = body[i] != body[j]
    return set(zip(i[keep].tolist(), j[keep].tolist()))


def test_pair_list_matches_brute_force_on_random_polydisperse_clumps():
    """Every sphere pair closer than the skin is listed once, and no other; same-clump pairs never."""
    rng = np.random.default_rng(7)
    scene = soft_scene(gravity=(0, 0, 0), plane=False, skin=0.002)
    templates = [
        scene.add_template(ClumpTemplate.sphere(0.004)),
        scene.add_template(ClumpTemplate.sphere(0.0015)),
        scene.add_template(ClumpTemplate.row(4, 0.003, 0.003)),
    ]
    n = 400
    scene.add_bodies(
        rng.choice(templates, n), rng.uniform(-0.06, 0.06, (n, 3)), "p", orientations=rng.normal(size=(n, 4))
    )
    sim = Simulation(scene)
    sim.solver._rebuild()
    bp = sim.solver.broadphase
    k = int(bp.pair_count.numpy()[0])
    got = list(zip(bp.pairs.pair_i.numpy()[:k].tolist(), bp.pairs.pair_j.numpy()[:k].tolist()))
    pos = sim.state.sphere_pos.numpy().astype(float)  # engine order, as the pair indices
    ref = _brute_pairs(pos, sim.model.sphere_radius.numpy(), sim.model.sphere_body.numpy(), sim.model.skin)
    assert len(got) == len(set(got)), "a pair is listed twice"
    assert set(got) == ref
    assert len(ref) > 100


def test_spheres_of_one_clump_never_contact():
    """A clump of heavily overlapping spheres falls freely: no self-contact forces, no rebuild churn."""
    scene = soft_scene(plane=False)
    scene.add_body(ClumpTemplate.row(6, 0.005, 0.002), (0, 0, 0), "p", angular_velocity=(1, 2, 3))
    sim = Simulation(scene)
    sim.step(200)
    assert sim.solver.diagnostics().contacts == 0
    assert np.allclose(sim.body_forces(), 0.0)
    assert np.allclose(sim.body_velocities()[0], [0, 0, -9.81 * 200 * sim.dt], rtol=1e-5)


def test_pair_list_matches_brute_force_with_crowded_spheres():
    """Small spheres packed around big ones give some spheres more partners than the counting pass
    keeps (broadphase.SCRATCH): those are queried again, and the list still matches brute force."""
    from warpdem.engine.broadphase import SCRATCH

    rng = np.random.default_rng(3)
    scene = soft_scene(gravity=(0, 0, 0), plane=False, skin=0.002)
    big = scene.add_template(ClumpTemplate.sphere(0.01))
    small = scene.add_template(ClumpTemplate.sphere(0.001))
    centres = rng.uniform(-0.05, 0.05, (6, 3))
    scene.add_bodies(np.full(len(centres), big), centres, "p")
    for c in centres:
        u = rng.normal(size=(60, 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        scene.add_bodies(np.full(60, small), c + u * 0.0115, "p")
    sim = Simulation(scene)
    sim.solver._rebuild()
    bp = sim.solver.broadphase
    assert bp.counts.numpy().max() > SCRATCH  # the fallback path runs
    k = int(bp.pair_count.numpy()[0])
    got = list(zip(bp.pairs.pair_i.numpy()[:k].tolist(), bp.pairs.pair_j.numpy()[:k].tolist()))
    pos = sim.state.sphere_pos.numpy().astype(float)
    ref = _brute_pairs(pos, sim.model.sphere_radius.numpy(), sim.model.sphere_body.numpy(), sim.model.skin)
    assert len(got) == len(set(got)) and set(got) == ref


def test_automatic_skin_grows_with_the_time_step_and_leaves_the_results_alone():
    """The default skin is max(0.4 r_min, 36 m/s x dt) (builder.auto_skin): at a coarse step it is
    wider, the list is rebuilt less often, and the final state is the same to the last bit as with
    the 0.4 r skin (pairs are listed sorted by partner: the extra pairs exert no force)."""
    from warpdem.engine.builder import auto_skin

    assert auto_skin(0.005, 4.4e-6) == 0.4 * 0.005  # the paper's step: the fixed fraction
    assert auto_skin(0.005, 8.3e-5) == 36.0 * 8.3e-5  # the softened presets' step: wider

    def pile(skin):
        rng = np.random.default_rng(5)
        scene = soft_scene(dt=1e-4, skin=skin)
        t = scene.add_template(ClumpTemplate.row(3, 0.005, 0.005))
        g = np.arange(3) * 0.035
        pos = np.array([(x, y, 0.02 + z) for x in g for y in g for z in np.arange(6) * 0.035])
        n = len(pos)
        scene.add_bodies(np.full(n, t), pos, "p", orientations=rng.normal(size=(n, 4)))
        sim = Simulation(scene)
        sim.step(3000)
        return sim

    auto, narrow = pile(None), pile(0.4 * 0.005)
    assert auto.model.skin == 36.0 * 1e-4 > narrow.model.skin
    assert auto.solver.broadphase.builds < 0.85 * narrow.solver.broadphase.builds
    assert np.array_equal(auto.state.body_pos.numpy(), narrow.state.body_pos.numpy())
    assert np.array_equal(auto.state.body_vel.numpy(), narrow.state.body_vel.numpy())
    assert auto.solver.diagnostics().contacts > 50  # a pile in contact, not a free fall
