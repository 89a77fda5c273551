"""Throughput benchmarks on standard scenes: a settled pile of cotton-stalk-like clumps in the
paper's 120 mm cylinder, and close-packed sphere piles of N spheres.

Physics settings are those of the LIGGGHTS peer case (``docs/liggghts_peer.md``): 10 mm
spheres, rho = 1170 kg/m^3, E = 2.7e7 Pa, nu = 0.35; steel E = 2e11 Pa, nu = 0.3; mu_s = 0.4,
mu_r = 0.07 (0.075 on steel), e = 0.5; Hertz-Mindlin with tangential history and constant-torque
rolling friction; dt = 3.6e-5 s (0.198 T_R).
"""

from __future__ import annotations

import math
import platform
import resource
import time
from dataclasses import asdict, dataclass

import numpy as np

from warpdem.clumps import ClumpTemplate
from warpdem.packing import clumps_in_cylinder, sphere_lattice
from warpdem.scene import CylinderShell, Material, Plane, Scene, SolverSettings

__all__ = ["BenchResult", "peer_materials", "stalk_pile_scene", "sphere_pile_scene", "measure", "machine"]

DT = 3.6e-5
DIAMETER = 0.010


@dataclass
class BenchResult:
    scene: str
    device: str
    spheres: int
    bodies: int
    steps: int
    seconds: float
    sphere_steps_per_s: float
    steps_per_s: float
    contacts_per_sphere: float
    rebuilds: int
    engine_bytes: int
    bytes_per_sphere: float
    peak_rss_bytes: int

    def to_dict(self) -> dict:
        return asdict(self)


def peer_materials(scene: Scene) -> None:
    """The LIGGGHTS peer case's materials and pairs ("stalk" particles, "steel" walls)."""
    scene.add_material(Material("stalk", density=1170, poisson=0.35, youngs_modulus=2.7e7))
    scene.add_material(Material("steel", density=7850, poisson=0.30, youngs_modulus=2.0e11))
    scene.set_interaction("stalk", "stalk", friction=0.4, rolling_friction=0.07, restitution=0.5)
    scene.set_interaction("stalk", "steel", friction=0.4, rolling_friction=0.075, restitution=0.5)


def stalk_pile_scene(count: int = 500, seed: int = 0, fill_height: float = 1.2) -> Scene:
    """``count`` stalk clumps (10 mm spheres, 30-50 mm long, 20 % each length) poured into a 120 mm
    steel cylinder standing on a steel platform."""
    scene = Scene(settings=SolverSettings(dt=DT, end_time=1.0), seed=seed)
    peer_materials(scene)
    from warpdem.procedures.stalks import STALK_LENGTHS

    templates = [ClumpTemplate.stalk(L, DIAMETER) for L in STALK_LENGTHS]
    for t in templates:
        scene.add_template(t)
    kinds, pos, quat = clumps_in_cylinder(
        templates, count, 0.0595, 0.001, fill_height, seed=seed, max_tilt_deg=20.0
    )
    scene.add_bodies(kinds, pos, "stalk", orientations=quat)
    scene.add_wall(Plane(material="steel", name="platform"))
    scene.add_wall(CylinderShell(material="steel", radius=0.060, height=fill_height + 0.05, name="cylinder"))
    return scene


def sphere_pile_scene(n: int, seed: int = 0, layers: int = 10) -> Scene:
    """``n`` 10 mm spheres close-packed in ``layers`` layers in a rectangular box (floor + four side
    planes). Every size has the same height, so the piles differ only in width and the per-sphere
    cost can be compared across sizes."""
    scene = Scene(settings=SolverSettings(dt=DT, end_time=1.0), seed=seed)
    peer_materials(scene)
    per_layer = max(1, math.ceil(n / layers))
    side = math.sqrt(per_layer * DIAMETER**2 * math.sqrt(3) / 2) + DIAMETER
    pos = sphere_lattice(n, DIAMETER, side, seed=seed)
    tpl = scene.add_template(ClumpTemplate.sphere(DIAMETER / 2))
    scene.add_bodies(np.full(n, tpl), pos, "stalk")
    # side walls tight around the packing in x and in y, so that edge spheres have no gap to fall into
    half = np.abs(pos[:, :2]).max(axis=0) + DIAMETER / 2 + 1e-5
    scene.add_wall(Plane(material="steel", name="floor"))
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            nrm = np.zeros(3)
            nrm[axis] = sign
            scene.add_wall(Plane.facing(nrm, point=tuple(-nrm * half[axis]), material="steel"))
    return scene


def _engine_bytes(sim) -> int:
    import warp as wp

    total = 0
    seen = set()
    for owner in (sim.model, sim.state, sim.solver, sim.solver.broadphase, *sim.solver.broadphase.lists):
        for v in vars(owner).values():
            if isinstance(v, wp.array) and id(v) not in seen:
                seen.add(id(v))
                total += v.capacity
    return total


def measure(scene: Scene, name: str, steps: int, settle_steps: int = 0, device: str = "cpu") -> BenchResult:
    """Build, settle ``settle_steps`` (untimed), then time ``steps`` steps."""
    from warpdem.engine import Simulation

    sim = Simulation(scene, device=device)
    sim.step(max(settle_steps, 1))
    import warp as wp

    wp.synchronize_device(sim.model.device)
    rebuilds0 = sim.solver.broadphase.builds
    t0 = time.perf_counter()
    sim.step(steps)
    wp.synchronize_device(sim.model.device)
    sec = time.perf_counter() - t0
    d = sim.solver.diagnostics()
    ns = sim.model.sphere_count
    eb = _engine_bytes(sim)
    return BenchResult(
        scene=name,
        device=str(sim.model.device),
        spheres=ns,
        bodies=sim.model.body_count,
        steps=steps,
        seconds=sec,
        sphere_steps_per_s=ns * steps / sec,
        steps_per_s=steps / sec,
        contacts_per_sphere=(2.0 * d.contacts) / ns,
        rebuilds=sim.solver.broadphase.builds - rebuilds0,
        engine_bytes=eb,
        bytes_per_sphere=eb / ns,
        peak_rss_bytes=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    )


def machine() -> dict:
    import os

    info = {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info
