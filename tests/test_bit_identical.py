"""Engine results pinned to the last bit: the md5 of the final states of small runs that together
go through every contact path (sphere pairs, clumps, analytic and moving walls, a triangle mesh, an
effect's normal term, batched worlds, the rolling models none/standard/EPSD/cdt).

Refactoring the engine (or a procedure that builds runs) must leave these digests unchanged. A
float array's md5 depends on the device and on the compiler that built the kernels (Warp compiles
CPU kernels for the host processor), so the digests are recorded for Warp's CPU backend with the
Warp version and the LLVM host CPUs below; on another device, Warp version or processor the test is
skipped with the reason, not silently passed. To record new digests after an
intended change of the physics: ``python tests/test_bit_identical.py`` prints them.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest
import warp as wp
from helpers import gated_world, grid_mesh, soft_scene, sphere

from warpdem.engine import Simulation, default_device

WARP_VERSION = "1.20.1"
"""The Warp version the digests were recorded with (its CPU compiler decides the last bits)."""
HOST_CPUS = ("znver1", "znver5")
"""LLVM's names of the processors the digests were recorded or checked on (the CPU kernels'
target): recorded on znver1 (commit 9f8f9b1), the same on znver5 at 9f8f9b1 and a9a431e."""

DIGESTS = {
    "peer_fill_lift": "8fad0628e712206306e3956dd6924302",
    "sphere_pile": "ae50c01b4e207e9a861c9cbd5535f8d5",
    "sphere_pile_epsd": "4b862d92c6712eeecaf83cfb144bcf4e",
    "clump_pile": "99b86ab8610fcf951fcf7745e7140511",
    "mesh_cohesion": "a3c97048e970d64aa8439470f35cc966",
    "batch": "b10f00d2bc445feade26e082cdcee2db",
}


def _digest(arrays, counters) -> str:
    h = hashlib.md5()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr(tuple(int(c) for c in counters)).encode())
    return h.hexdigest()


def _sim_digest(sim) -> str:
    s = sim.state
    arrays = [s.body_pos.numpy(), s.body_quat.numpy(), s.body_vel.numpy(), s.body_omega.numpy()]
    arrays += [s.body_force.numpy(), s.wall_force.numpy()]
    return _digest(arrays, (sim.solver.steps, sim.solver.broadphase.builds))


def _touched(sim) -> None:
    """The run got where it is meant to: contacts now, the wall forces and tangential springs in
    use (a digest of a run that never touched anything would pin nothing)."""
    d = sim.solver.diagnostics()
    assert d.contacts > 0 and d.rebuilds >= 1, d
    assert np.abs(sim.state.wall_force.numpy()).sum() > 0
    assert np.abs(sim.solver.wall_shear.numpy()).sum() > 0


def peer_fill_lift() -> str:
    """The LIGGGHTS peer case in miniature (``studies/benchmarks/liggghts_angle.py``): 120 spheres
    poured into the fill tube with cdt rolling, the tube swapped for a short one, then lifted."""
    from warpdem.bench import peer_materials
    from warpdem.clumps import ClumpTemplate
    from warpdem.packing import clumps_in_cylinder
    from warpdem.scene import CylinderShell, Motion, Plane, Scene, SolverSettings

    dt = 3.6e-5
    scene = Scene(settings=SolverSettings(dt=dt, skin=0.003, rolling_model="cdt"), seed=7)
    peer_materials(scene)
    tpl = ClumpTemplate.sphere(0.005)
    n = 120
    _, pos, _ = clumps_in_cylinder([tpl], n, 0.054, 0.001, 0.25, seed=7)
    scene.add_template(tpl)
    scene.add_bodies(np.zeros(n, int), pos, "stalk", velocities=np.tile([0.0, 0.0, -0.5], (n, 1)))
    scene.add_wall(Plane(material="steel", name="platform"))

    def tube(height, motion=None):
        kw = {"motion": motion} if motion is not None else {}
        return CylinderShell(
            material="steel", radius=0.060, height=height, thickness=0.003, name="tube", **kw
        )

    scene.add_wall(tube(0.30))
    sim = Simulation(scene)
    sim.step(4000)
    sim.update_wall(1, tube(0.10))
    sim.step(200)
    t = sim.time
    sim.update_wall(1, tube(0.10, Motion.constant(velocity=(0, 0, 0.5), start=t, stop=t + 0.05)))
    sim.step(1500)
    _touched(sim)
    return _sim_digest(sim)


def _sphere_pile(rolling_model: str) -> str:
    from warpdem.bench import sphere_pile_scene

    scene = sphere_pile_scene(150, seed=3, layers=5)
    scene.settings = replace(scene.settings, rolling_model=rolling_model)
    sim = Simulation(scene)
    sim.step(600)
    _touched(sim)
    return _sim_digest(sim)


def sphere_pile() -> str:
    """150 spheres close-packed in a box of five planes, standard rolling, settling."""
    return _sphere_pile("standard")


def sphere_pile_epsd() -> str:
    """The same pile with EPSD rolling (the rolling springs of pairs and walls)."""
    return _sphere_pile("epsd")


def clump_pile() -> str:
    """30 stalk clumps poured into the steel cylinder (clump bodies, rebuilds, plane and shell)."""
    from warpdem.bench import stalk_pile_scene

    sim = Simulation(stalk_pile_scene(30, seed=5, fill_height=0.12))
    sim.step(3000)
    _touched(sim)
    return _sim_digest(sim)


def mesh_cohesion() -> str:
    """Spheres and a clump with JKR cohesion dropped on a triangulated floor (faces, edges and
    vertices) next to a box, EPSD rolling."""
    from warpdem.clumps import ClumpTemplate
    from warpdem.scene import Box, MeshWall

    scene = soft_scene(
        plane=False, friction=0.4, rolling=0.05, restitution=0.2, rolling_model="epsd", dt=2e-5
    )
    scene.add_effect("jkr_cohesion", surface_energy=0.05)
    v, tri = grid_mesh(4, 0.04, height=lambda x, y: 0.002 * np.sin(40 * x))
    scene.add_wall(MeshWall(material="w", vertices=v, triangles=tri))
    scene.add_wall(Box(material="w", half_extents=(0.005, 0.03, 0.01), position=(0.025, 0, 0.01)))
    rng = np.random.default_rng(11)
    tpl = scene.add_template(sphere())
    for k in range(12):
        scene.add_body(
            tpl,
            (-0.018 + 0.0105 * (k % 4), -0.0055 + 0.011 * (k // 4 % 2), 0.0075 + 0.011 * (k // 8))
            + rng.uniform(0, 0.002, 3),
            "p",
            velocity=tuple(rng.uniform(-0.2, 0.2, 3)),
            angular_velocity=tuple(rng.uniform(-20, 20, 3)),
        )
    stalk = scene.add_template(ClumpTemplate.stalk(0.030))
    scene.add_body(stalk, (0.0, 0.0, 0.04), "p", orientation=(0, 0, np.sin(0.3), np.cos(0.3)))
    sim = Simulation(scene)
    sim.step(4000)
    _touched(sim)
    return _sim_digest(sim)


def batch() -> str:
    """Two batched worlds of clumps with a moving gate (tests/test_batch.py's worlds, shorter)."""
    from warpdem.engine.batch import BatchedSimulation

    def world(friction, seed):
        return gated_world(friction, seed, pieces=8, gate_start=0.02)

    b = BatchedSimulation([world(0.3, 1), world(0.7, 2)])
    b.step(1200)
    arrays = []
    for k in range(2):
        arrays += [b.body_positions(k), b.body_orientations(k), b.body_velocities(k)]
    return _digest(arrays, ())


CASES = {
    f.__name__: f for f in (peer_fill_lift, sphere_pile, sphere_pile_epsd, clump_pile, mesh_cohesion, batch)
}


def _skip_reason() -> str | None:
    if not str(default_device()).startswith("cpu"):
        return f"digests are recorded for the CPU backend; the default device here is {default_device()}"
    if wp.config.version != WARP_VERSION:
        return f"digests are recorded with Warp {WARP_VERSION}; this is Warp {wp.config.version}"
    cpu = _host_cpu()
    if cpu is not None and cpu not in HOST_CPUS:
        return f"digests are checked on {', '.join(HOST_CPUS)} processors (LLVM's names); this one is {cpu}"
    return None


def _host_cpu() -> str | None:
    """LLVM's name of this processor (Warp's CPU kernel target), None where Warp does not say."""
    try:
        from warp._src.context import _get_host_cpu_name

        wp.init()
        return _get_host_cpu_name()
    except Exception:
        return None


@pytest.mark.parametrize("name", list(CASES))
def test_engine_results_are_bit_identical_to_the_recorded_ones(name):
    """The final state of each small run hashes to the digest recorded before the refactoring."""
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    got = CASES[name]()
    assert got == DIGESTS[name], (
        f"{name}: md5 {got} != recorded {DIGESTS[name]}: the engine's results changed (if the "
        "physics was meant to change, record new digests with `python tests/test_bit_identical.py`)"
    )


if __name__ == "__main__":
    for name, fn in CASES.items():
        print(f'    "{name}": "{fn()}",')
