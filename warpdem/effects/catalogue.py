"""The built-in effects (``docs/calibration.md`` §4). Each states its law, units and
source; contact terms return the normal force F [N] added to Hertz–Mindlin (positive = repulsive).
"""

from __future__ import annotations

import math

import warp as wp

from warpdem.effects.base import Effect, Parameter

__all__ = ["CATALOGUE", "jkr_force", "willett_force", "willett_rupture"]


# -- JKR cohesion --------------------------------------------------------------------------------
# Classic JKR with gamma the work of adhesion (Johnson, Kendall & Roberts 1971):
#   F = 4 E* a^3 / (3 R*) - sqrt(8 pi gamma E* a^3),   delta = a^2 / R* - sqrt(2 pi gamma a / E*),
# whose pull-off force is -1.5 pi gamma R*, the value EDEM's "Hertz-Mindlin with JKR" page gives.
# (That page prints the force as -4 sqrt(pi gamma E*) a^1.5 + ..., i.e. with gamma doubled, which
# would pull off at -3 pi gamma R*; warpdem follows the stated pull-off so that a gamma taken from
# EDEM gives the same adhesion.) The contact breaks, under displacement control, at the smallest
# overlap delta_c = delta(a_min) of the outer branch, a_min = (pi gamma R*^2 / (8 E*))^(1/3).
@wp.func
def _jkr_radius(delta: float, r_eff: float, e_eff: float, gamma: float, a_min: float):
    """Contact radius a on the outer branch of delta(a) (Newton from above)."""
    a = wp.max(wp.sqrt(r_eff * wp.max(delta, 0.0)), a_min) * 1.5
    for _ in range(30):
        g = wp.sqrt(2.0 * wp.pi * gamma * a / e_eff)
        f = a * a / r_eff - g - delta
        df = 2.0 * a / r_eff - 0.5 * g / a
        a = wp.max(a - f / df, a_min)
    return a


@wp.func
def jkr_term(delta: float, r_eff: float, e_eff: float, v_n: float, p: wp.vec4):
    """F_JKR(delta) - F_Hertz(delta) [N] (see the block comment above); zero below delta_c."""
    gamma = p[0]
    if gamma <= 0.0:
        return 0.0
    a_min = wp.pow(wp.pi * gamma * r_eff * r_eff / (8.0 * e_eff), 1.0 / 3.0)
    delta_c = a_min * a_min / r_eff - wp.sqrt(2.0 * wp.pi * gamma * a_min / e_eff)
    if delta < delta_c:
        return 0.0
    a = _jkr_radius(delta, r_eff, e_eff, gamma, a_min)
    f_jkr = 4.0 * e_eff * a * a * a / (3.0 * r_eff) - wp.sqrt(8.0 * wp.pi * gamma * e_eff * a * a * a)
    f_hertz = float(0.0)
    if delta > 0.0:
        f_hertz = 4.0 / 3.0 * e_eff * wp.sqrt(r_eff) * wp.pow(delta, 1.5)
    return f_jkr - f_hertz


def jkr_force(delta: float, r_eff: float, e_eff: float, gamma: float) -> float:
    """Host version of the JKR normal force [N] (for tests and plots)."""
    a_min = (math.pi * gamma * r_eff**2 / (8 * e_eff)) ** (1 / 3)
    if delta < a_min**2 / r_eff - math.sqrt(2 * math.pi * gamma * a_min / e_eff):
        return 0.0
    a = max(math.sqrt(r_eff * max(delta, 0.0)), a_min) * 1.5
    for _ in range(60):
        g = math.sqrt(2 * math.pi * gamma * a / e_eff)
        a = max(a - (a * a / r_eff - g - delta) / (2 * a / r_eff - 0.5 * g / a), a_min)
    return 4 * e_eff * a**3 / (3 * r_eff) - math.sqrt(8 * math.pi * gamma * e_eff * a**3)


def _jkr_reach(params: dict) -> float:
    # the break-off separation scales like (gamma^2 R / E^2)^(1/3): a few um for stalks; bounded
    # generously here (the engine only needs an upper bound)
    g = params["surface_energy"]
    return 0.0 if g <= 0 else 1e-3


JKR = Effect(
    name="jkr_cohesion",
    diagnosis=("surface_energy", "phi * moisture / 100"),
    kind="contact",
    parameters=(
        Parameter("surface_energy", "J/m^2", 0.0, (0.0, 2.0), (0.0, 100.0), "JKR surface energy gamma"),
    ),
    description=(
        "JKR cohesion (EDEM's Hertz-Mindlin with JKR, gamma = work of adhesion): adhesive normal force"
    ),
    source="EDEM help 'Hertz-Mindlin with JKR'; Johnson, Kendall & Roberts, Proc. R. Soc. A 324 (1971)",
    func=jkr_term,
    reach=_jkr_reach,
    tags=("cohesion", "moisture"),
)


# -- linear cohesion on the Hertz contact area -----------------------------------------------------
# warpdem's own convention (also named hertz_area_cohesion): F = -k pi R* delta, k the cohesion
# energy density, pi R* delta = pi a^2 the area of the Hertz contact circle (a^2 = R* delta), with
# R* = R_sphere on a wall. It is not LIGGGHTS' "cohesion sjkr", whose area (the intersection circle
# of the undeformed spheres) is about twice as large between spheres and on walls: a k taken from
# a LIGGGHTS input belongs in liggghts_sjkr (warpdem/effects/cohesion.py, docs/physics.md §6).
@wp.func
def hertz_area_cohesion_term(delta: float, r_eff: float, e_eff: float, v_n: float, p: wp.vec4):
    """F = -k pi R* delta [N] (the Hertz contact area pi a^2 = pi R* delta [m^2]; k the cohesion
    energy density [J/m^3]); zero apart."""
    if delta <= 0.0:
        return 0.0
    return -p[0] * wp.pi * r_eff * delta


SJKR = Effect(
    name="linear_cohesion",
    diagnosis=("cohesion_energy_density", "phi * moisture / 100"),
    kind="contact",
    parameters=(
        Parameter(
            "cohesion_energy_density", "J/m^3", 0.0, (0.0, 3e5), (0.0, 1e8), "cohesion energy density k"
        ),
    ),
    description=(
        "Linear cohesion on the Hertz contact area, F = k pi R* delta (R* = R on a wall); "
        "warpdem's convention, half of LIGGGHTS sjkr's force (that is liggghts_sjkr)"
    ),
    source=(
        "warpdem's own convention (docs/physics.md §6): the force law F = k A of LIGGGHTS "
        "doc/gran_cohesion_sjkr.txt with the Hertz area A = pi R* delta instead of its intersection circle"
    ),
    func=hertz_area_cohesion_term,
    reach=lambda p: 0.0,
    tags=("cohesion", "moisture"),
)


# -- liquid bridge (Willett) -----------------------------------------------------------------------
@wp.func
def willett_term(delta: float, r_eff: float, e_eff: float, v_n: float, p: wp.vec4):
    """Capillary bridge force F = -2 pi R gamma cos(theta) / (1 + 2.1 S + 10 S^2), S = (s/2) sqrt(R/V),
    with s the gap [m] (0 in contact), R = 2 R* the Derjaguin radius, V the bridge volume [m^3],
    gamma the surface tension [N/m], theta the contact angle [rad]; zero beyond the rupture distance
    s_c = (1 + theta/2) V^(1/3) (Willett et al., Langmuir 16 (2000) 9396, Eq. 12; Lian et al. 1993)."""
    vol = p[0]
    gamma = p[1]
    theta = p[2]
    if vol <= 0.0 or gamma <= 0.0:
        return 0.0
    s = wp.max(-delta, 0.0)
    if s > (1.0 + 0.5 * theta) * wp.pow(vol, 1.0 / 3.0):
        return 0.0
    r_d = 2.0 * r_eff
    sh = 0.5 * s * wp.sqrt(r_d / vol)
    return -2.0 * wp.pi * r_d * gamma * wp.cos(theta) / (1.0 + 2.1 * sh + 10.0 * sh * sh)


def willett_force(gap: float, r_eff: float, volume: float, gamma: float, theta: float) -> float:
    """Host version of the Willett bridge force [N] (negative = attractive)."""
    if gap > willett_rupture(volume, theta):
        return 0.0
    r_d = 2 * r_eff
    sh = 0.5 * max(gap, 0.0) * math.sqrt(r_d / volume)
    return -2 * math.pi * r_d * gamma * math.cos(theta) / (1 + 2.1 * sh + 10 * sh * sh)


def willett_rupture(volume: float, theta: float) -> float:
    """Rupture distance s_c = (1 + theta/2) V^(1/3) [m] (Lian, Thornton & Adams 1993)."""
    return (1 + 0.5 * theta) * volume ** (1 / 3)


LIQUID_BRIDGE = Effect(
    name="liquid_bridge",
    diagnosis=("bridge_volume", "phi * moisture / 100"),
    kind="contact",
    parameters=(
        Parameter("bridge_volume", "m^3", 0.0, (0.0, 5e-9), (0.0, 1e-6), "liquid volume per bridge"),
        Parameter("surface_tension", "N/m", 0.072, (0.02, 0.08), (0.0, 1.0), "liquid surface tension"),
        Parameter("contact_angle", "rad", 0.0, (0.0, 1.2), (0.0, math.pi / 2), "wetting angle"),
    ),
    description="Pendular liquid bridges between wet pieces (Willett), acting up to the rupture gap",
    source=(
        "Willett et al., Langmuir 16 (2000) 9396; "
        "Lian, Thornton & Adams, J. Colloid Interface Sci. 161 (1993)"
    ),
    func=willett_term,
    reach=lambda p: (
        willett_rupture(p["bridge_volume"], p["contact_angle"]) if p["bridge_volume"] > 0 else 0.0
    ),
    tags=("cohesion", "moisture"),
)


# -- air drag --------------------------------------------------------------------------------------
@wp.func
def drag_term(v: wp.vec3, m: float, r_eq: float, p: wp.vec4):
    """F = -1/2 rho_air C_d A |v| v, A = pi r_eq^2 (volume-equivalent sphere), still air."""
    return -0.5 * p[1] * p[0] * wp.pi * r_eq * r_eq * wp.length(v) * v


AIR_DRAG = Effect(
    name="air_drag",
    diagnosis=("drag_coefficient", "phi"),
    kind="body",
    parameters=(
        Parameter("drag_coefficient", "-", 0.0, (0.3, 2.0), (0.0, 100.0), "C_d on the equivalent sphere"),
        Parameter("air_density", "kg/m^3", 1.2, (1.0, 1.3), (0.0, 10.0), "rho_air"),
    ),
    description="Quadratic air drag on every piece (matters for the throw, not for slow piles)",
    source="standard quadratic drag, F = 1/2 rho C_d A v^2",
    func=drag_term,
    tags=("throw",),
)


# -- property laws ---------------------------------------------------------------------------------
def _moisture(conditions: dict) -> float:
    """Moisture on a dry basis as a fraction (conditions give percent, paper Eq. 1)."""
    return float(conditions.get("moisture", 0.0)) / 100.0


def _particle_material(scene, conditions: dict) -> str:
    """The material a property law acts on: the one it names, else "stalk"; never another one
    (:func:`warpdem.effects.materials.law_material`)."""
    from warpdem.effects.materials import law_material

    return law_material(scene, conditions)


def _apply_density(scene, params, conditions):
    k = scene.material_index(_particle_material(scene, conditions))
    m = scene.materials[k]
    rho = m.density * (1.0 + params["swelling"] * _moisture(conditions))
    # the scene's own Material class (an effect acts on a scene, it does not import the scene module)
    scene.materials[k] = type(m)(m.name, rho, m.poisson, shear_modulus=m.shear_modulus)


MOISTURE_DENSITY = Effect(
    name="moisture_density",
    diagnosis=("swelling", "phi"),
    kind="property",
    parameters=(
        Parameter(
            "swelling",
            "-",
            0.0,
            (0.0, 1.0),
            (0.0, 5.0),
            "d(rho/rho_dry)/dH: 1 = water fills the pores at constant volume",
        ),
    ),
    description="Particle density rising with moisture, rho = rho_dry (1 + s H) (H dry basis)",
    source="paper Eq. 1 (dry-basis moisture); docs/calibration.md §4",
    apply=_apply_density,
    tags=("moisture",),
)


RESTITUTION_FLOOR = 1e-3
"""The smallest restitution a moisture law gives (e = 0 has no damping ratio: ln e diverges)."""


def _apply_pair(field: str):
    def apply(scene, params, conditions, walls=False):
        import dataclasses

        material = _particle_material(scene, conditions)
        for key, inter in list(scene.interactions.items()):
            if material not in key:
                continue
            other = key[1] if key[0] == material else key[0]
            is_wall = other != material
            if is_wall != walls:
                continue
            value = getattr(inter, field) + params["slope"] * _moisture(conditions)
            # the law saturates at the physical bounds (stated in the effects' descriptions)
            if field == "restitution":
                value = min(max(value, RESTITUTION_FLOOR), 1.0)
            else:
                value = max(value, 0.0)
            scene.interactions[key] = dataclasses.replace(inter, **{field: value})

    return apply


MOISTURE_RESTITUTION = Effect(
    name="moisture_restitution",
    diagnosis=("slope", "phi"),
    kind="property",
    parameters=(Parameter("slope", "1/(unit moisture)", 0.0, (-1.0, 0.0), (-5.0, 5.0), "de/dH"),),
    description=(
        "Stalk-stalk restitution falling with moisture, e(H) = e_0 + slope H, held within "
        "[0.001, 1] (it saturates there)"
    ),
    source="docs/calibration.md §4",
    apply=_apply_pair("restitution"),
    tags=("moisture",),
)


def _wall_friction(scene, params, conditions):
    _apply_pair("friction")(scene, params, conditions, walls=True)


MOISTURE_WALL_FRICTION = Effect(
    name="moisture_wall_friction",
    diagnosis=("slope", "phi"),
    kind="property",
    parameters=(Parameter("slope", "1/(unit moisture)", 0.0, (0.0, 1.0), (-5.0, 5.0), "d mu_wall/dH"),),
    description="Stalk-steel sliding friction rising with moisture, mu_w(H) = mu_0 + slope H, at least 0",
    source="docs/calibration.md §4",
    apply=_wall_friction,
    tags=("moisture",),
)


def _epsd(scene, params, conditions):
    if params["enabled"] > 0.5:
        scene.settings.rolling_model = "epsd"


EPSD_ROLLING = Effect(
    name="epsd_rolling",
    diagnosis=("enabled", "phi"),
    switch=True,
    kind="property",
    parameters=(Parameter("enabled", "-", 0.0, (0.0, 1.0), (0.0, 1.0), "1 = EPSD (EDEM type C) rolling"),),
    description="Elastic-plastic spring-dashpot rolling resistance instead of the constant torque",
    source="Ai et al., Powder Technol. 206 (2011) 269",
    apply=_epsd,
    tags=("rolling",),
)

CATALOGUE = (
    JKR,
    SJKR,
    LIQUID_BRIDGE,
    AIR_DRAG,
    MOISTURE_DENSITY,
    MOISTURE_RESTITUTION,
    MOISTURE_WALL_FRICTION,
    EPSD_ROLLING,
)
