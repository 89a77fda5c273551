"""Rigid-body integration of clumps, sphere updates and diagnostics.

Each body is integrated in its principal frame (diagonal inertia I, stored in the Model):

* translation, semi-implicit (symplectic) Euler:  v += (F/m + g) dt,  x += v dt;
* rotation through the world-frame angular momentum L (a state variable): L += tau dt (so L is
  conserved exactly when no torque acts), omega = R I^-1 R^T L is derived from it, and the
  orientation is advanced with an explicit midpoint rule on the exact exponential map, q_half =
  exp(omega(q) dt/2) q, q' = exp(omega(q_half) dt) q with omega(q) = R(q) I^-1 R(q)^T L, which is
  second order for the torque-free precession of an asymmetric clump (energy drift tested in
  tests/test_integrate.py);
* the EDEM "standard" rolling torque sum M = sum mu_r F_n R_i acts along -omega_hat (omega at the start
  of the step, as in the contact evaluation) and is capped so that it brings the spin component
  along omega_hat to zero at most: it never reverses the spin within one step.

A body that is a single sphere at its centre keeps its orientation unless the solver is asked to
integrate it (``Solver(..., sphere_orientation=True)``): nothing physical depends on it (LIGGGHTS'
nve/sphere does not integrate it either), and skipping it saves a large part of the integrator's
work.

The same kernel then places the body's spheres, flags a contact-list rebuild when a sphere has moved
more than half the skin since the last build, and stops on NaN or infinite values.
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.contact import ERR_NAN, NONNEG, report_error
from warpdem.engine.kernel_inputs import BodyState, Flags, Motion, Particles, Sums

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})


@wp.func
def rotate_exp(q: wp.quat, w: wp.vec3, h: float):
    """exp(w h) q: q rotated by the angle |w| h about w (world frame)."""
    wl = wp.length(w)
    if wl * h <= 0.0:
        return q
    return wp.normalize(wp.mul(wp.quat_from_axis_angle(w / wl, wl * h), q))


@wp.func
def rotate_iso(q: wp.quat, w: wp.vec3, h: float):
    """exp(w h) q for a constant omega w (an isotropic body), without square root, division or
    sin/cos while the half angle a = |w| h / 2 is below 0.1 rad (always, at DEM time steps):
    cos a and sin(a) / |w| by their Taylor series to a^6 (truncation below 1e-12, far under float
    rounding), and a Newton step for the normalisation 1 / |q'| (q' is unit to rounding, so the
    step leaves it unit to rounding); above 0.1 rad, rotate_exp."""
    a2 = 0.25 * h * h * wp.dot(w, w)
    if a2 >= 0.01:
        return rotate_exp(q, w, h)
    c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0)))
    s = 0.5 * h * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0))))
    r = wp.mul(wp.quat(w[0] * s, w[1] * s, w[2] * s, c), q)
    n2 = wp.dot(r, r)
    return r * (0.5 * (3.0 - n2))


@wp.func
def omega_from_l(q: wp.quat, inv_inertia: wp.vec3, L: wp.vec3):
    lb = wp.quat_rotate_inv(q, L)
    return wp.quat_rotate(q, wp.cw_mul(inv_inertia, lb))


FLT_MAX = wp.constant(3.4028234663852886e38)


@wp.func
def is_finite3(v: wp.vec3):
    """All components finite: |x| <= FLT_MAX is false exactly for NaN and +-inf (a comparison, where
    wp.isfinite is a library call with a float -> double conversion on the CPU)."""
    return wp.abs(v[0]) <= FLT_MAX and wp.abs(v[1]) <= FLT_MAX and wp.abs(v[2]) <= FLT_MAX


@wp.func
def no_extra_body(v: wp.vec3, m: float, r_eq: float, prm: wp.array(dtype=wp.vec4)):
    """The default: no body force beyond gravity and contacts."""
    return wp.vec3(0.0)


def make_integrate_kernel(extra_body=no_extra_body, unique: bool = False):
    """The body integrator with ``extra_body(v, m, r_eq, params) -> F [N]``, the composed body
    forces of the enabled effects (air drag, ...), evaluated at the start-of-step velocity."""

    def integrate_bodies(
        particles: Particles,
        motion: Motion,
        sums_in: Sums,
        sphere_ref: wp.array(dtype=wp.vec3),
        state: BodyState,
        flags_out: Flags,
        chunk: int,
    ):
        # (state: each thread reads and writes its own body and that body's spheres)
        body_mass = particles.body_mass
        body_inv_inertia = particles.body_inv_inertia
        body_release = particles.body_release
        body_sphere_start = particles.body_sphere_start
        sphere_local = particles.sphere_local
        body_radius = particles.body_radius
        gravity = motion.gravity
        dt = motion.dt
        body_force = sums_in.body_force
        body_torque = sums_in.body_torque
        body_roll = sums_in.body_roll
        step = state.step
        body_pos = state.body_pos
        body_quat = state.body_quat
        body_vel = state.body_vel
        body_omega = state.body_omega
        body_angmom = state.body_angmom
        sphere_pos = state.sphere_pos
        # thread t handles bodies [t * chunk, (t + 1) * chunk) (chunk = 1 on a GPU)
        t = wp.tid()
        for b0 in range(t * chunk, wp.min(t * chunk + chunk, body_pos.shape[0])):
            b = b0 & NONNEG  # (known >= 0: no negative-index wrap in the array accesses)
            if body_release[b] > step[0]:  # parked until its release step
                continue
            m = body_mass[b]
            v0 = body_vel[b]
            v = (
                v0
                + ((body_force[b] + extra_body(v0, m, body_radius[b], motion.effect_params)) / m + gravity)
                * dt
            )
            x = body_pos[b] + v * dt
            w0 = body_omega[b]
            inv_i = body_inv_inertia[b]
            L = body_angmom[b] + body_torque[b] * dt
            roll = body_roll[b]
            # isotropic bodies (single spheres): omega = L / I in every frame, the rotation is exact
            iso = inv_i[0] == inv_i[1] and inv_i[1] == inv_i[2]
            w_new = wp.vec3(0.0)
            s0 = body_sphere_start[b] & NONNEG
            s1 = body_sphere_start[b + 1] & NONNEG
            q = wp.quat_identity()
            q_new = q
            rotate = bool(True)
            if iso:
                inv0 = inv_i[0]
                if roll > 0.0:
                    w0sq = wp.dot(w0, w0)
                    if w0sq > 0.0:
                        # the cap along u = omega_0 / |omega_0|: the spin component of L / I along u
                        # is brought to 0 at most (dot(L, u) is that spin times I)
                        u = w0 * (1.0 / wp.sqrt(w0sq))
                        along = wp.dot(L, u)
                        if along > 0.0:
                            L = L - wp.min(roll * dt, along) * u
                w_new = inv0 * L
                # a body that is one sphere at its centre: no physics reads its orientation, which
                # is integrated only when asked for (sphere_orientation; else it keeps its value)
                if motion.sphere_orientation == 0 and s1 - s0 == 1:
                    loc = sphere_local[s0]
                    rotate = loc[0] != 0.0 or loc[1] != 0.0 or loc[2] != 0.0
                if rotate:
                    q = body_quat[b]
                    q_new = rotate_iso(q, w_new, dt)
            else:
                q = body_quat[b]
                w0l = wp.length(w0)
                if roll > 0.0 and w0l > 0.0:
                    u = w0 / w0l
                    w1 = omega_from_l(q, inv_i, L)
                    ub = wp.quat_rotate_inv(q, u)
                    mob = wp.dot(ub, wp.cw_mul(inv_i, ub))
                    along = wp.dot(w1, u)
                    if along > 0.0:
                        L = L - wp.min(roll * dt, along / mob) * u
                q_half = rotate_exp(q, omega_from_l(q, inv_i, L), 0.5 * dt)
                q_new = rotate_exp(q, omega_from_l(q_half, inv_i, L), dt)
                w_new = omega_from_l(q_new, inv_i, L)
            if not (is_finite3(x) and is_finite3(v) and is_finite3(w_new)):
                report_error(flags_out.error, flags_out.error_step, step, ERR_NAN, b)
                continue
            body_pos[b] = x
            body_vel[b] = v
            if rotate:
                body_quat[b] = q_new
            body_omega[b] = w_new
            body_angmom[b] = L
            for s in range(s0, s1):
                loc = sphere_local[s]
                p = x
                if loc[0] != 0.0 or loc[1] != 0.0 or loc[2] != 0.0:  # (a single sphere sits at x exactly)
                    p = x + wp.quat_rotate(q_new, loc)
                sphere_pos[s] = p
                d = p - sphere_ref[s]
                if wp.dot(d, d) > motion.half_skin_sq:
                    flags_out.rebuild[0] = 1

    if unique:
        return wp.kernel(module="unique", enable_backward=False)(integrate_bodies)
    return wp.kernel(integrate_bodies)


integrate_bodies = make_integrate_kernel()


@wp.kernel
def place_spheres(
    body_pos: wp.array(dtype=wp.vec3),
    body_quat: wp.array(dtype=wp.quat),
    sphere_body: wp.array(dtype=wp.int32),
    sphere_local: wp.array(dtype=wp.vec3),
    sphere_pos: wp.array(dtype=wp.vec3),
):
    s = wp.tid()
    b = sphere_body[s]
    sphere_pos[s] = body_pos[b] + wp.quat_rotate(body_quat[b], sphere_local[s])


@wp.kernel
def zero_accumulators(sums_out: Sums, chunk: int):
    """Zero the per-step sums (body force, torque, rolling-torque magnitude; wall force, torque)
    before the contact kernels add to them: one launch instead of five memsets; thread t clears
    entries [t * chunk, (t + 1) * chunk)."""
    t = wp.tid()
    body_force = sums_out.body_force
    wall_force = sums_out.wall_force
    for k in range(t * chunk, wp.min(t * chunk + chunk, body_force.shape[0])):
        body_force[k] = wp.vec3(0.0)
        sums_out.body_torque[k] = wp.vec3(0.0)
        sums_out.body_roll[k] = 0.0
    for k in range(t * chunk, wp.min(t * chunk + chunk, wall_force.shape[0])):
        wall_force[k] = wp.vec3(0.0)
        sums_out.wall_torque[k] = wp.vec3(0.0)


@wp.kernel
def advance_clock(step: wp.array(dtype=wp.int64)):
    step[0] = step[0] + wp.int64(1)


@wp.kernel
def graph_gate(
    remaining: wp.array(dtype=wp.int32),
    rebuild: wp.array(dtype=wp.int32),
    error: wp.array(dtype=wp.int32),
    go: wp.array(dtype=wp.int32),
    dec: int,
):
    """The condition of a captured step loop (``Solver`` graph stepping): count ``dec`` steps off
    ``remaining``; go on while steps remain, the contact list is valid and no error is flagged."""
    r = remaining[0] - dec
    remaining[0] = r
    go[0] = wp.where(r > 0 and rebuild[0] == 0 and error[0] == 0, 1, 0)


@wp.kernel
def kinetic_energy(
    body_release: wp.array(dtype=wp.int64),
    step: wp.array(dtype=wp.int64),
    body_mass: wp.array(dtype=float),
    body_inertia: wp.array(dtype=wp.vec3),
    body_quat: wp.array(dtype=wp.quat),
    body_vel: wp.array(dtype=wp.vec3),
    body_omega: wp.array(dtype=wp.vec3),
    out: wp.array(dtype=wp.float64),
):
    """out += [translational, rotational] kinetic energy [J] of the released bodies (float64 sums)."""
    b = wp.tid()
    if body_release[b] > step[0]:
        return
    v = body_vel[b]
    wb = wp.quat_rotate_inv(body_quat[b], body_omega[b])
    wp.atomic_add(out, 0, wp.float64(0.5 * body_mass[b] * wp.dot(v, v)))
    wp.atomic_add(out, 1, wp.float64(0.5 * wp.dot(wb, wp.cw_mul(body_inertia[b], wb))))


@wp.kernel
def count_pair_contacts(
    pair_count: wp.array(dtype=wp.int32),
    pair_i: wp.array(dtype=wp.int32),
    pair_j: wp.array(dtype=wp.int32),
    sphere_pos: wp.array(dtype=wp.vec3),
    sphere_radius: wp.array(dtype=float),
    out: wp.array(dtype=wp.int32),
):
    p = wp.tid()
    if p >= pair_count[0]:
        return
    i = pair_i[p]
    j = pair_j[p]
    if wp.length(sphere_pos[j] - sphere_pos[i]) < sphere_radius[i] + sphere_radius[j]:
        wp.atomic_add(out, 0, 1)
