"""Single-particle checks with gravity (MFiX DEM verification set, VVUQ manual §4.3):

* DEM02, bouncing sphere: apex heights h_k = (h_0 - r) e^(2k) + r (hard-sphere limit; stiff material
  so that the contact time is negligible against the flight time);
* DEM04, sphere sliding on a rough plane: slip ends at t_s = 2 u_0 / (7 mu g), after which it rolls
  at u = 5 u_0 / 7 (omega_0 = 0, no rolling friction).
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation
from warpdem.materials import effective_youngs_modulus
from warpdem.scene import Material, Plane, Scene, SolverSettings
from warpdem.verify.checks import Check, check

__all__ = ["bounce", "slide_to_roll", "run"]


def bounce(e: float = 0.9, h0: float = 0.5, r: float = 0.005) -> list[Check]:
    """A steel-like sphere dropped from h0 on a plane; first two apex heights against theory."""
    mat = Material("ball", density=7800, poisson=0.3, youngs_modulus=2.0e9)
    g = 9.81
    scene = Scene(gravity=(0, 0, -g), settings=SolverSettings(rolling_model="none"))
    scene.add_material(mat)
    scene.set_interaction("ball", "ball", friction=0.3, rolling_friction=0.0, restitution=e)
    scene.add_body(ClumpTemplate.sphere(r), (0, 0, h0), "ball")
    scene.add_wall(Plane(material="ball"))
    sim = Simulation(scene)
    apex, z_prev, v_prev = [], h0, 0.0
    t_end = 2 * math.sqrt(2 * h0 / g) * (1 + 2 * e + 2 * e * e) + 0.05
    n = int(t_end / sim.dt)
    chunk = 5
    for _ in range(n // chunk):
        sim.step(chunk)
        z, vz = sim.body_positions()[0, 2], sim.body_velocities()[0, 2]
        if v_prev > 0 >= vz:  # passed the apex within this chunk: interpolate the parabola
            apex.append(z + vz * vz / (2 * g) if vz < 0 else z)
            apex[-1] = max(apex[-1], z_prev)
            if len(apex) == 2:
                break
        z_prev, v_prev = z, vz
    rows = []
    for k in (1, 2):
        ref = (h0 - r) * e ** (2 * k) + r
        val = apex[k - 1] if len(apex) >= k else float("nan")
        rows.append(
            check(
                "mfix-dem02 bounce",
                f"apex height {k} [m] (e = {e:g})",
                val,
                ref,
                0.01,
                "MFiX VVUQ DEM02, hard-sphere limit",
            )
        )
    return rows


def slide_to_roll(u0: float = 1.0, mu: float = 0.3, r: float = 0.005) -> list[Check]:
    """A sphere resting on a plane is launched at u0 without spin: slip time and final speed."""
    mat = Material("ball", density=2500, poisson=0.3, youngs_modulus=1.0e8)
    g = 9.81
    m = mat.density * 4 / 3 * math.pi * r**3
    e_eff = effective_youngs_modulus(mat.youngs_modulus, mat.poisson, mat.youngs_modulus, mat.poisson)
    delta_eq = (m * g / (4 / 3 * e_eff * math.sqrt(r))) ** (2 / 3)
    scene = Scene(gravity=(0, 0, -g), settings=SolverSettings(rolling_model="none"))
    scene.add_material(mat)
    scene.set_interaction("ball", "ball", friction=mu, rolling_friction=0.0, restitution=0.5)
    scene.add_body(ClumpTemplate.sphere(r), (0, 0, r - delta_eq), "ball", velocity=(u0, 0, 0))
    scene.add_wall(Plane(material="ball"))
    sim = Simulation(scene)
    t_s_ref = 2 * u0 / (7 * mu * g)
    n = int(1.5 * t_s_ref / sim.dt)
    slip = np.zeros(n)
    for k in range(n):
        sim.step(1)
        v, w = sim.body_velocities()[0], sim.body_angular_velocities()[0]
        slip[k] = v[0] + np.cross(w, [0, 0, -r])[0]  # contact-point speed
    moving = np.nonzero(slip > 1e-3 * u0)[0]
    t_s = (moving[-1] + 1) * sim.dt if moving.size else 0.0
    u_end = sim.body_velocities()[0, 0]
    return [
        check("mfix-dem04 slide-to-roll", "end of slip t_s [s]", t_s, t_s_ref, 0.02, "t_s = 2 u0 / (7 mu g)"),
        check("mfix-dem04 slide-to-roll", "rolling speed [m/s]", u_end, 5 * u0 / 7, 0.01, "u = 5 u0 / 7"),
    ]


def run() -> list[Check]:
    return bounce() + slide_to_roll()
