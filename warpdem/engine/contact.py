"""Contact laws and the kernels that apply them to sphere pairs and to sphere–wall contacts.

Hertz–Mindlin (no slip), EDEM conventions (``docs/physics.md``; EDEM help "Hertz-Mindlin
(no slip)"; the same constants as LIGGGHTS ``normal_model_hertz.h`` and Chrono DEM-Engine
``FullHertzianForceModel.cu``). Per contact with overlap delta [m], unit normal n (from body i
towards body j, or from the sphere into the wall), relative velocity v = v_i - v_j at the contact
point [m/s]:

* F_n   = 4/3 E* sqrt(R*) delta^1.5 - 2 sqrt(5/6) beta sqrt(S_n m*) v_n,  S_n = 2 E* sqrt(R* delta)  [N]
* F_t   = -S_t delta_t + 2 sqrt(5/6) beta sqrt(S_t m*) v_t,               S_t = 8 G* sqrt(R* delta)  [N]
  (beta = ln e / sqrt(ln^2 e + pi^2) <= 0: both damping terms oppose the relative motion; they are
  docs/physics.md's EDEM vector forms F^d = -2 sqrt(5/6) beta sqrt(S m*) v^rel on body i, v^rel = -v)
* |F_t| <= mu_s F_n,el with the elastic normal force F_n,el = 4/3 E* sqrt(R*) delta^1.5 (docs/physics.md's
  F_n; it is never negative, and since the damping force integrates to zero over a contact,
  integral F_n,el dt is the normal impulse, so a sliding impact transmits exactly mu_s times the
  normal impulse); when sliding, F_t is scaled back to the limit and delta_t is reset so that the
  spring alone carries it (delta_t = -F_t / S_t).
* delta_t [m], the tangential spring, is kept in the contact history: every step it is projected on
  the current tangent plane (its length kept, as LIGGGHTS does) and incremented by v_t dt.
* the force on i is -F_n n + F_t; on j the opposite. F_n is not clipped at 0 unless ``clip`` is set
  (clipping raises the effective restitution: e = 0.1 gives 0.25, see docs/physics.md §1).

Rolling resistance (``docs/physics.md`` §2):

* "standard" (EDEM, constant directional torque): tau_i = -mu_r F_n,el R_i omega_i/|omega_i|,
  R_i the distance from body i's centre of mass to the contact point. Every contact's torque on a
  body points along that body's own -omega, so the kernels add the scalar mu_r F_n R_i to the body
  and the integrator applies the sum, capped so that it never reverses the spin within a step.
* "epsd" (EDEM "type C", Ai et al. 2011, Powder Technol. 206:269): a rolling spring on the relative
  rotation theta_r (history, tangential part of omega_i - omega_j integrated over time), stiffness
  k_r = 2.25 k_n mu_r^2 R*^2 with the secant normal stiffness k_n = F_n,el / delta, capped at
  mu_r F_n,el R* (then theta_r is reset to the cap), plus a viscous torque
  -eta_r 2 sqrt(I_r k_r) omega_rel,t while below the cap; I_r is the sphere-equivalent inertia about
  the contact point, 1/I_r = sum 1/(1.4 m R_arm^2) (Ai's choice for spheres, applied to the clump's
  mass and lever arm).

* "cdt" (LIGGGHTS ``rolling_friction cdt``, offered for cross-checks with LIGGGHTS, not as a silent
  substitute): tau_i = -mu_r F_n,el R* w_r/|w_r| with w_r the relative angular velocity
  omega_i - omega_j without its normal (torsion) part, tau_j = -tau_i (wall: omega_j = the wall's).

Rolling torques are not added to wall torques (EDEM's default since v2018: they would make the
geometry torque mesh-size dependent).
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.kernel_inputs import BodyState, ContactLaw, Flags, PairHistory, Particles, Sums

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})

ROLL_NONE = wp.constant(0)
ROLL_STANDARD = wp.constant(1)
ROLL_EPSD = wp.constant(2)
ROLL_CDT = wp.constant(3)

ERR_NAN = wp.constant(1)
ERR_OVERLAP = wp.constant(2)
ERR_OVERFLOW = wp.constant(3)

SQRT_5_6 = wp.constant(0.9128709291752769)
NONNEG = wp.constant(0x7FFFFFFF)
"""Mask for an index known to be >= 0 (i & NONNEG == i): Warp's CPU array access wraps negative
indices (i < 0 -> i + n), a few instructions on each chain of dependent loads (pair -> sphere ->
body); with the sign bit masked off the compiler drops the wrap."""


@wp.func
def report_error(
    error: wp.array(dtype=wp.int32),
    error_step: wp.array(dtype=wp.int64),
    step: wp.array(dtype=wp.int64),
    code: int,
    body: int,
):
    """First error wins: error = [code, body], error_step = [step]."""
    if wp.atomic_cas(error, 0, 0, code) == 0:
        error[1] = body
        error_step[0] = step[0]


@wp.func
def carry_into_plane(h: wp.vec3, n: wp.vec3):
    """A contact's history vector (tangential spring, rolling angle) carried into the current
    tangent plane (normal n), its length kept, as LIGGGHTS does."""
    h_len = wp.length(h)
    p = h - wp.dot(h, n) * n
    p_len = wp.length(p)
    if p_len > 0.0:
        p = p * (h_len / p_len)
    return p


@wp.func
def hertz_mindlin(
    n: wp.vec3,
    delta: float,
    v_rel: wp.vec3,
    shear_in: wp.vec3,
    r_eff: float,
    m_eff: float,
    e_eff: float,
    g_eff: float,
    beta: float,
    mu: float,
    dt: float,
    clip: int,
):
    """Hertz–Mindlin (no slip) force on body i [N] (see the module docstring), the updated
    tangential spring [m] and the elastic normal force F_n = 4/3 E* sqrt(R*) delta^1.5 [N], which
    sets the Coulomb and rolling limits."""
    sqrt_rd = wp.sqrt(r_eff * delta)
    s_n = 2.0 * e_eff * sqrt_rd
    s_t = 8.0 * g_eff * sqrt_rd
    damp = -2.0 * SQRT_5_6 * beta
    v_n = wp.dot(v_rel, n)
    v_t = v_rel - v_n * n
    f_el = (4.0 / 3.0) * e_eff * sqrt_rd * delta
    f_n = f_el + damp * wp.sqrt(s_n * m_eff) * v_n
    if clip != 0:
        f_n = wp.max(f_n, 0.0)
    s = carry_into_plane(shear_in, n) + v_t * dt
    f_t = -s_t * s - damp * wp.sqrt(s_t * m_eff) * v_t
    f_lim = mu * f_el
    f_t_sq = wp.dot(f_t, f_t)
    # sticking for certain (a margin far above float rounding): no square root; else the exact test
    if f_t_sq < f_lim * f_lim * 0.99999:
        return -f_n * n + f_t, s, f_el
    f_t_len = wp.sqrt(f_t_sq)
    if f_t_len > f_lim:
        if f_t_len > 0.0:
            f_t = f_t * (f_lim / f_t_len)
        if s_t > 0.0:
            s = -f_t / s_t
    return -f_n * n + f_t, s, f_el


@wp.func
def epsd_torque(
    n: wp.vec3,
    delta: float,
    f_n: float,
    w_rel: wp.vec3,
    roll_in: wp.vec3,
    r_eff: float,
    e_eff: float,
    mu_r: float,
    eta_r: float,
    inertia_r: float,
    dt: float,
):
    """EPSD rolling torque on body i [N m] (see the module docstring) and the updated rolling
    spring angle [rad]."""
    w_t = w_rel - wp.dot(w_rel, n) * n
    th = carry_into_plane(roll_in, n) + w_t * dt
    k_n = (4.0 / 3.0) * e_eff * wp.sqrt(r_eff * delta)
    k_r = 2.25 * k_n * mu_r * mu_r * r_eff * r_eff
    m = -k_r * th
    m_lim = mu_r * f_n * r_eff
    m_len = wp.length(m)
    if m_len > m_lim:
        if m_len > 0.0:
            m = m * (m_lim / m_len)
        if k_r > 0.0:
            th = -m / k_r
    else:
        m = m - eta_r * 2.0 * wp.sqrt(inertia_r * k_r) * w_t
    return m, th


@wp.func
def cdt_torque(n: wp.vec3, f_n: float, w_rel: wp.vec3, r_eff: float, mu_r: float):
    """LIGGGHTS' constant directional torque on body i [N m] (see the module docstring)."""
    w_r = w_rel - wp.dot(w_rel, n) * n
    wl = wp.length(w_r)
    if wl <= 0.0:
        return wp.vec3(0.0)
    return -mu_r * f_n * r_eff * w_r / wl


@wp.func
def forget_springs(shear: wp.array(dtype=wp.vec3), roll: wp.array(dtype=wp.vec3), h: int, rolling_model: int):
    """A contact that is over (or apart): zero its tangential spring (written only if needed: most
    stay 0) and, for EPSD, its rolling spring."""
    if wp.length_sq(shear[h]) > 0.0:
        shear[h] = wp.vec3(0.0)
    if rolling_model == ROLL_EPSD:
        roll[h] = wp.vec3(0.0)


@wp.func
def contact_response(
    n: wp.vec3,
    delta: float,
    v_rel: wp.vec3,
    w_rel: wp.vec3,
    shear_in: wp.vec3,
    roll_in: wp.vec3,
    r_eff: float,
    m_eff: float,
    e_eff: float,
    g_eff: float,
    beta: float,
    mu: float,
    mu_r: float,
    eta_r: float,
    inertia_r: float,
    rolling_model: int,
    clip: int,
    dt: float,
):
    """One overlapping contact (delta > 0), pair or wall: the Hertz–Mindlin force on body i [N],
    the rolling torque on i of the cdt and EPSD models [N m] (0 otherwise), the updated tangential
    [m] and rolling [rad] springs (roll_in unless EPSD), and the standard model's torque per unit
    lever arm mu_r F_n,el [N] (0 otherwise; the caller adds it times each body's arm to the body's
    rolling sum). w_rel = omega_i - omega_j; inertia_r: EPSD's I_r (module docstring)."""
    f, s, f_n = hertz_mindlin(n, delta, v_rel, shear_in, r_eff, m_eff, e_eff, g_eff, beta, mu, dt, clip)
    m = wp.vec3(0.0)
    th = roll_in
    fr = float(0.0)
    if rolling_model == ROLL_STANDARD and mu_r > 0.0:
        fr = mu_r * f_n
    elif rolling_model == ROLL_CDT and mu_r > 0.0:
        m = cdt_torque(n, f_n, w_rel, r_eff, mu_r)
    elif rolling_model == ROLL_EPSD and mu_r > 0.0:
        m, th = epsd_torque(n, delta, f_n, w_rel, roll_in, r_eff, e_eff, mu_r, eta_r, inertia_r, dt)
    return f, m, s, th, fr


@wp.func
def law_response(
    law: ContactLaw,
    k: int,
    n: wp.vec3,
    delta: float,
    v_rel: wp.vec3,
    w_rel: wp.vec3,
    shear_in: wp.vec3,
    roll_in: wp.vec3,
    r_eff: float,
    m_eff: float,
    inertia_r: float,
):
    """:func:`contact_response` with the parameters of material pair ``k`` of ``law`` (the pair
    and the wall kernels' one call of it)."""
    return contact_response(
        n,
        delta,
        v_rel,
        w_rel,
        shear_in,
        roll_in,
        r_eff,
        m_eff,
        law.pair_e_eff[k],
        law.pair_g_eff[k],
        law.pair_beta[k],
        law.pair_mu[k],
        law.pair_mu_r[k],
        law.pair_eta_r[k],
        inertia_r,
        law.rolling_model,
        law.clip,
        law.dt,
    )


@wp.func
def no_extra_normal(
    delta: float,
    r_eff: float,
    e_eff: float,
    v_n: float,
    prm: wp.array(dtype=wp.vec4),
    r_i: float,
    r_j: float,
):
    """The default: no effect adds a normal force."""
    return 0.0


def make_pair_kernel(extra_normal=no_extra_normal, unique: bool = False):
    """The sphere-pair force kernel with ``extra_normal(delta, r_eff, e_eff, v_n, params, r_i, r_j)
    -> F [N]`` (positive = repulsive; r_i, r_j the two radii, r_j = 0 on a wall contact) added along
    the normal: the composed contact terms of the enabled effects (:mod:`warpdem.effects`). It is
    evaluated for every listed pair with delta > -reach, so cohesive terms act across a gap;
    Hertz-Mindlin only where delta > 0."""

    def pair_forces(
        particles: Particles,
        law: ContactLaw,
        state_in: BodyState,
        pairs: PairHistory,
        sums_out: Sums,
        flags_out: Flags,
        chunk: int,
    ):
        sphere_radius = particles.sphere_radius
        sphere_body = particles.sphere_body
        sphere_material = particles.sphere_material
        body_mass = particles.body_mass
        body_release = particles.body_release
        material_count = law.material_count
        pair_e_eff = law.pair_e_eff
        rolling_model = law.rolling_model
        max_overlap_fraction = law.max_overlap_fraction
        reach = law.reach
        sphere_pos = state_in.sphere_pos
        body_pos = state_in.body_pos
        body_vel = state_in.body_vel
        body_omega = state_in.body_omega
        step = state_in.step
        pair_count = pairs.pair_count
        pair_i = pairs.pair_i
        pair_j = pairs.pair_j
        pair_shear = pairs.pair_shear
        pair_roll = pairs.pair_roll
        body_force = sums_out.body_force
        body_torque = sums_out.body_torque
        body_roll = sums_out.body_roll
        # thread t handles pairs [t * chunk, (t + 1) * chunk): chunk = 1 on a GPU, large on the
        # CPU, where one thread runs the launch and a loop is cheaper than a thread per pair
        t = wp.tid()
        for p0 in range(t * chunk, wp.min(t * chunk + chunk, pair_count[0])):
            p = p0 & NONNEG
            i = pair_i[p] & NONNEG
            j = pair_j[p] & NONNEG
            xi = sphere_pos[i]
            xj = sphere_pos[j]
            ri = sphere_radius[i]
            rj = sphere_radius[j]
            d = xj - xi
            dd = wp.dot(d, d)
            far = ri + rj + reach
            if dd > far * far * 1.00001:
                # certainly apart by more than the reach (no square root; a margin far above
                # float rounding, the pairs it keeps take the exact test below): forget the springs
                forget_springs(pair_shear, pair_roll, p, rolling_model)
                continue
            dist = wp.length(d)
            delta = ri + rj - dist
            if delta <= 0.0 or dist <= 0.0:
                # a pair within the skin but apart: forget its springs
                forget_springs(pair_shear, pair_roll, p, rolling_model)
                if delta <= -reach or dist <= 0.0:
                    continue
            k = (sphere_material[i] * material_count + sphere_material[j]) & NONNEG
            if pair_e_eff[k] <= 0.0:  # materials without an interaction (separate batched worlds)
                continue
            n = d / dist
            bi = sphere_body[i] & NONNEG
            bj = sphere_body[j] & NONNEG
            if body_release[bi] > step[0] or body_release[bj] > step[0]:  # a parked body (not yet fed)
                continue
            if delta > max_overlap_fraction * wp.min(ri, rj):
                report_error(flags_out.error, flags_out.error_step, step, ERR_OVERLAP, bi)
            x_c = xi + n * (ri - 0.5 * delta)
            arm_i = x_c - body_pos[bi]
            arm_j = x_c - body_pos[bj]
            wi = body_omega[bi]
            wj = body_omega[bj]
            v_rel = (body_vel[bi] + wp.cross(wi, arm_i)) - (body_vel[bj] + wp.cross(wj, arm_j))
            mi = body_mass[bi]
            mj = body_mass[bj]
            m_eff = mi * mj / (mi + mj)
            r_eff = ri * rj / (ri + rj)
            f = -extra_normal(delta, r_eff, pair_e_eff[k], wp.dot(v_rel, n), law.effect_params, ri, rj) * n
            if delta > 0.0:
                roll_in = wp.vec3(0.0)
                inertia_r = float(0.0)
                if rolling_model == ROLL_EPSD:
                    roll_in = pair_roll[p]
                    la = wp.length(arm_i)
                    lb = wp.length(arm_j)
                    inertia_r = 1.0 / (1.0 / (1.4 * mi * la * la) + 1.0 / (1.4 * mj * lb * lb))
                f_hm, m, s, th, fr = law_response(
                    law, k, n, delta, v_rel, wi - wj, pair_shear[p], roll_in, r_eff, m_eff, inertia_r
                )
                pair_shear[p] = s
                if rolling_model == ROLL_EPSD:
                    pair_roll[p] = th
                f = f + f_hm
                if fr > 0.0:
                    wp.atomic_add(body_roll, bi, fr * wp.length(arm_i))
                    wp.atomic_add(body_roll, bj, fr * wp.length(arm_j))
                wp.atomic_add(body_torque, bi, wp.cross(arm_i, f) + m)
                wp.atomic_add(body_torque, bj, wp.cross(arm_j, -f) - m)
            else:
                wp.atomic_add(body_torque, bi, wp.cross(arm_i, f))
                wp.atomic_add(body_torque, bj, wp.cross(arm_j, -f))
            wp.atomic_add(body_force, bi, f)
            wp.atomic_add(body_force, bj, -f)

    if unique:
        return wp.kernel(module="unique", enable_backward=False)(pair_forces)
    return wp.kernel(pair_forces)


pair_forces = make_pair_kernel()
