"""Small impact scenes shared by the verification benchmarks: one or many spheres hitting a plane,
or sphere pairs, each case far from the others so that a whole sweep runs as one scene."""

from __future__ import annotations

import dataclasses
import math

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation
from warpdem.materials import effective_youngs_modulus, hertz_contact_time
from warpdem.scene import Material, Plane, Scene, SolverSettings

__all__ = ["Case", "plane_sweep", "RIGID"]

RIGID = Material("rigid", density=1.0, poisson=0.3, youngs_modulus=math.inf)
"""A rigid plane (its compliance is zero in E* and G*)."""

GAP = 1e-4
"""Initial surface gap as a fraction of the radius."""


@dataclasses.dataclass
class Case:
    material: Material
    radius: float
    velocity: tuple
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    friction: float = 0.0
    restitution: float = 1.0


def _t_contact(case: Case, e_eff: float, m_eff: float, r_eff: float) -> tuple[float, float]:
    v_n = abs(case.velocity[2])
    return GAP * case.radius / v_n, hertz_contact_time(m_eff, r_eff, e_eff, v_n)


def plane_sweep(
    cases: list[Case],
    wall: Material = RIGID,
    steps_per_contact: int = 1500,
    device: str = "cpu",
    rolling_model: str = "none",
):
    """Every case is a sphere of ``radius`` falling onto the rigid plane z = 0 (no gravity) with
    ``velocity`` (its z component < 0) and ``angular_velocity``; runs until all contacts ended.
    Returns (simulation, final velocities (N, 3), final angular velocities (N, 3))."""
    spacing = 4.0 * max(c.radius for c in cases)
    times, t_h = [], []
    for c in cases:
        m = c.material.density * 4.0 / 3.0 * math.pi * c.radius**3
        e = effective_youngs_modulus(
            c.material.youngs_modulus, c.material.poisson, wall.youngs_modulus, wall.poisson
        )
        a, h = _t_contact(c, e, m, c.radius)
        times.append(a)
        t_h.append(h)
    dt = min(t_h) / steps_per_contact
    t_end = max(times) + 1.6 * max(t_h)
    scene = Scene(
        gravity=(0, 0, 0),
        settings=SolverSettings(dt=dt, rolling_model=rolling_model, skin=0.05 * min(c.radius for c in cases)),
    )
    scene.add_material(wall.renamed("wall"))
    for k, c in enumerate(cases):
        name = f"case{k}"
        scene.add_material(c.material.renamed(name))
        scene.set_interaction(
            name, "wall", friction=c.friction, rolling_friction=0.0, restitution=c.restitution
        )
        for j in range(k):  # never meet, but every pair must be defined
            scene.set_interaction(name, f"case{j}", friction=0.0, rolling_friction=0.0, restitution=1.0)
        scene.set_interaction(name, name, friction=0.0, rolling_friction=0.0, restitution=1.0)
        tpl = scene.add_template(ClumpTemplate.sphere(c.radius))
        # the plane sits at z = -r so that the centre stays near 0, where float32 is finest
        scene.add_body(
            tpl,
            (0.0, k * spacing, c.radius * GAP),
            name,
            velocity=c.velocity,
            angular_velocity=c.angular_velocity,
        )
    scene.add_wall(Plane(material="wall", position=(0, 0, -cases[0].radius)))
    if len({c.radius for c in cases}) > 1:
        raise ValueError("plane_sweep: all cases need the same radius (one plane height)")
    sim = Simulation(scene, device=device)
    sim.step(int(math.ceil(t_end / dt)))
    if sim.solver.diagnostics().contacts:
        raise RuntimeError("plane_sweep: a contact had not ended at the end of the run")
    return sim, sim.body_velocities(), sim.body_angular_velocities()
