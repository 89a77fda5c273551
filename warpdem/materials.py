"""Material and material-pair parameters, mixing rules and time-step estimates (EDEM conventions).

Equations (``docs/physics.md``; EDEM "Hertz-Mindlin (no slip)" help page; LIGGGHTS
``global_properties.cpp`` and Chrono DEM-Engine ``matProxy2ContactParam`` for G*):

* effective Young's modulus   1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j          [Pa]
* effective shear modulus     1/G* = (2 - nu_i)/G_i + (2 - nu_j)/G_j              [Pa]
* damping ratio               beta = ln e / sqrt(ln^2 e + pi^2)                   [-], beta <= 0
* Rayleigh time step          T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766)       [s]
* Hertz contact time          T_H = 2.87 (m*^2 / (R* E*^2 v))^(1/5)               [s]

A rigid material (infinite modulus) contributes nothing to the compliances above.
"""

from __future__ import annotations

import math

__all__ = [
    "effective_youngs_modulus",
    "effective_shear_modulus",
    "damping_ratio",
    "rayleigh_time_step",
    "hertz_contact_time",
]


def _compliance(term_numerator: float, modulus: float) -> float:
    return 0.0 if math.isinf(modulus) else term_numerator / modulus


def effective_youngs_modulus(E_i: float, nu_i: float, E_j: float, nu_j: float) -> float:
    """E* [Pa] from 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j; infinite moduli are rigid."""
    c = _compliance(1.0 - nu_i * nu_i, E_i) + _compliance(1.0 - nu_j * nu_j, E_j)
    if c <= 0.0:
        raise ValueError("two rigid materials cannot meet in a contact: E* would be infinite")
    return 1.0 / c


def effective_shear_modulus(G_i: float, nu_i: float, G_j: float, nu_j: float) -> float:
    """G* [Pa] from 1/G* = (2-nu_i)/G_i + (2-nu_j)/G_j (LIGGGHTS, DEM-Engine); infinite = rigid."""
    c = _compliance(2.0 - nu_i, G_i) + _compliance(2.0 - nu_j, G_j)
    if c <= 0.0:
        raise ValueError("two rigid materials cannot meet in a contact: G* would be infinite")
    return 1.0 / c


def damping_ratio(restitution: float) -> float:
    """beta = ln e / sqrt(ln^2 e + pi^2) [-] (Tsuji-type, as EDEM and LIGGGHTS); 0 for e = 1."""
    le = math.log(restitution)
    return le / math.sqrt(le * le + math.pi * math.pi)


def rayleigh_time_step(radius: float, density: float, shear_modulus: float, poisson: float) -> float:
    """T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) [s] (EDEM "Time Steps"; LIGGGHTS check/timestep/gran)."""
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson + 0.8766)


def hertz_contact_time(m_eff: float, r_eff: float, e_eff: float, speed: float) -> float:
    """T_H = 2.87 (m*^2 / (R* E*^2 v))^(1/5) [s], the duration of an elastic Hertz impact at speed v."""
    return 2.87 * (m_eff * m_eff / (r_eff * e_eff * e_eff * speed)) ** 0.2
