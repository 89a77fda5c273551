"""Analytic kinematic walls: their prescribed motion, their geometry (closest point, outward
normal, signed distance) and the sphere–wall contact kernel.

Shapes, in the wall's local frame (``warpdem.scene``): plane (solid below z = 0, normal +z),
cylinder shell (the solid annulus a <= rho <= b, 0 <= z <= h), box (solid, half extents). Each
sphere gets at most one contact per wall, with the wall's closest point. The wall's velocity at the
contact point, v_w + omega_w x (x_c - x_w), enters the relative velocity; the reaction force and its
torque about the wall origin are accumulated per wall. Wall contacts use R* = R_sphere and
m* = m_body (EDEM, LIGGGHTS).
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.contact import (
    ERR_OVERLAP,
    ROLL_EPSD,
    ROLL_STANDARD,
    epsd_torque,
    hertz_mindlin,
    no_extra_normal,
    report_error,
)

WALL_PLANE = wp.constant(0)
WALL_CYLINDER = wp.constant(1)
WALL_BOX = wp.constant(2)

WALL_KINDS = {"plane": 0, "cylinder": 1, "box": 2}


@wp.func
def segment_eval(
    t: wp.float64,
    start: int,
    count: int,
    seg_t: wp.array(dtype=wp.float64),
    seg_v: wp.array(dtype=wp.vec3d),
    seg_r: wp.array(dtype=wp.vec3d),
):
    """Value and rate of a piecewise-linear segment list at time t (see scene.Segments)."""
    if count == 0:
        return wp.vec3d(), wp.vec3d()
    if t < seg_t[start]:
        return seg_v[start], wp.vec3d()
    k = start
    for m in range(1, count):
        if t >= seg_t[start + m]:
            k = start + m
    return seg_v[k] + seg_r[k] * (t - seg_t[k]), seg_r[k]


@wp.kernel
def wall_kinematics(
    # Model:
    dt: wp.float64,
    wall_base_pos: wp.array(dtype=wp.vec3d),
    wall_base_quat: wp.array(dtype=wp.quatd),
    wall_axis: wp.array(dtype=wp.vec3d),
    wall_tr_start: wp.array(dtype=wp.int32),
    wall_tr_count: wp.array(dtype=wp.int32),
    wall_an_start: wp.array(dtype=wp.int32),
    wall_an_count: wp.array(dtype=wp.int32),
    seg_t: wp.array(dtype=wp.float64),
    seg_v: wp.array(dtype=wp.vec3d),
    seg_r: wp.array(dtype=wp.vec3d),
    # State in:
    step: wp.array(dtype=wp.int64),
    # State out:
    wall_pos: wp.array(dtype=wp.vec3),
    wall_quat: wp.array(dtype=wp.quat),
    wall_vel: wp.array(dtype=wp.vec3),
    wall_omega: wp.array(dtype=wp.vec3),
):
    w = wp.tid()
    t = wp.float64(step[0]) * dt
    p, v = segment_eval(t, wall_tr_start[w], wall_tr_count[w], seg_t, seg_v, seg_r)
    a, ar = segment_eval(t, wall_an_start[w], wall_an_count[w], seg_t, seg_v, seg_r)
    axis = wall_axis[w]
    q = wp.mul(wp.quat_from_axis_angle(axis, a[0]), wall_base_quat[w])
    pos = wall_base_pos[w] + p
    wall_pos[w] = wp.vec3(float(pos[0]), float(pos[1]), float(pos[2]))
    wall_quat[w] = wp.quat(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    wall_vel[w] = wp.vec3(float(v[0]), float(v[1]), float(v[2]))
    om = axis * ar[0]
    wall_omega[w] = wp.vec3(float(om[0]), float(om[1]), float(om[2]))


@wp.func
def box_closest(p: wp.vec3, h: wp.vec3):
    """Outward normal, signed distance (< 0 inside) and closest surface point of a solid box."""
    q = wp.vec3(wp.abs(p[0]) - h[0], wp.abs(p[1]) - h[1], wp.abs(p[2]) - h[2])
    if q[0] > 0.0 or q[1] > 0.0 or q[2] > 0.0:
        c = wp.vec3(wp.clamp(p[0], -h[0], h[0]), wp.clamp(p[1], -h[1], h[1]), wp.clamp(p[2], -h[2], h[2]))
        d = p - c
        dist = wp.length(d)
        return d / dist, dist, c
    # inside: leave through the nearest face
    ax = int(0)
    if q[1] > q[ax]:
        ax = 1
    if q[2] > q[ax]:
        ax = 2
    n = wp.vec3(0.0)
    c = p
    sgn = wp.sign(p[ax])
    if sgn == 0.0:
        sgn = 1.0
    n[ax] = sgn
    c[ax] = sgn * h[ax]
    return n, q[ax], c


@wp.func
def wall_closest(kind: int, prm: wp.vec4, p: wp.vec3):
    """Outward normal, signed distance and closest point of a wall, all in its local frame."""
    if kind == WALL_PLANE:
        return wp.vec3(0.0, 0.0, 1.0), p[2], wp.vec3(p[0], p[1], 0.0)
    if kind == WALL_CYLINDER:
        rho = wp.sqrt(p[0] * p[0] + p[1] * p[1])
        e_r = wp.vec3(1.0, 0.0, 0.0)
        if rho > 0.0:
            e_r = wp.vec3(p[0] / rho, p[1] / rho, 0.0)
        a = prm[0]
        b = prm[1]
        h = prm[2]
        # the annulus cross-section is a rectangle in (rho, z)
        q2 = wp.vec3(rho - 0.5 * (a + b), p[2] - 0.5 * h, 0.0)
        n2, dist, c2 = box_closest(q2, wp.vec3(0.5 * (b - a), 0.5 * h, 1.0))
        n = n2[0] * e_r + wp.vec3(0.0, 0.0, n2[1])
        c_rho = c2[0] + 0.5 * (a + b)
        c = c_rho * e_r + wp.vec3(0.0, 0.0, c2[1] + 0.5 * h)
        return n, dist, c
    return box_closest(p, wp.vec3(prm[0], prm[1], prm[2]))


def make_wall_kernel(extra_normal=no_extra_normal, unique: bool = False):
    """The sphere-wall force kernel with the effects' composed normal term (see
    :func:`warpdem.engine.contact.make_pair_kernel`); wall contacts use R* = R_sphere."""

    def wall_forces(
        # Model:
        sphere_radius: wp.array(dtype=float),
        sphere_body: wp.array(dtype=wp.int32),
        sphere_material: wp.array(dtype=wp.int32),
        body_mass: wp.array(dtype=float),
        wall_count: int,
        wall_kind: wp.array(dtype=wp.int32),
        wall_params: wp.array(dtype=wp.vec4),
        wall_material: wp.array(dtype=wp.int32),
        material_count: int,
        pair_e_eff: wp.array(dtype=float),
        pair_g_eff: wp.array(dtype=float),
        pair_beta: wp.array(dtype=float),
        pair_mu: wp.array(dtype=float),
        pair_mu_r: wp.array(dtype=float),
        pair_eta_r: wp.array(dtype=float),
        rolling_model: int,
        clip: int,
        max_overlap_fraction: float,
        dt: float,
        reach: float,
        effect_params: wp.array(dtype=wp.vec4),
        # State in:
        sphere_pos: wp.array(dtype=wp.vec3),
        body_pos: wp.array(dtype=wp.vec3),
        body_vel: wp.array(dtype=wp.vec3),
        body_omega: wp.array(dtype=wp.vec3),
        wall_pos: wp.array(dtype=wp.vec3),
        wall_quat: wp.array(dtype=wp.quat),
        wall_vel: wp.array(dtype=wp.vec3),
        wall_omega: wp.array(dtype=wp.vec3),
        step: wp.array(dtype=wp.int64),
        # Contacts (history per sphere and wall, updated in place):
        wall_shear: wp.array(dtype=wp.vec3),
        wall_roll: wp.array(dtype=wp.vec3),
        # Out:
        body_force: wp.array(dtype=wp.vec3),
        body_torque: wp.array(dtype=wp.vec3),
        body_roll: wp.array(dtype=float),
        wall_force: wp.array(dtype=wp.vec3),
        wall_torque: wp.array(dtype=wp.vec3),
        error: wp.array(dtype=wp.int32),
        error_step: wp.array(dtype=wp.int64),
    ):
        i = wp.tid()
        x = sphere_pos[i]
        r = sphere_radius[i]
        b = sphere_body[i]
        for w in range(wall_count):
            h = i * wall_count + w
            k = sphere_material[i] * material_count + wall_material[w]
            if pair_e_eff[k] <= 0.0:  # no interaction with this wall (another batched world)
                continue
            wq = wall_quat[w]
            wx = wall_pos[w]
            n_out, dist, c = wall_closest(wall_kind[w], wall_params[w], wp.quat_rotate_inv(wq, x - wx))
            delta = r - dist
            if delta <= 0.0:
                if wp.length_sq(wall_shear[h]) > 0.0:
                    wall_shear[h] = wp.vec3(0.0)
                if rolling_model == ROLL_EPSD:
                    wall_roll[h] = wp.vec3(0.0)
                if delta <= -reach:
                    continue
            if delta > max_overlap_fraction * r:
                report_error(error, error_step, step, ERR_OVERLAP, b)
            n = -wp.quat_rotate(wq, n_out)  # from the sphere into the wall
            x_c = x + n * (r - 0.5 * delta)
            arm = x_c - body_pos[b]
            om = body_omega[b]
            v_wall = wall_vel[w] + wp.cross(wall_omega[w], x_c - wx)
            v_rel = body_vel[b] + wp.cross(om, arm) - v_wall
            f = -extra_normal(delta, r, pair_e_eff[k], wp.dot(v_rel, n), effect_params) * n
            t = wp.cross(arm, f)
            f_n = float(0.0)
            mu_r = float(0.0)
            if delta > 0.0:
                f_hm, s, f_n_el = hertz_mindlin(
                    n,
                    delta,
                    v_rel,
                    wall_shear[h],
                    r,
                    body_mass[b],
                    pair_e_eff[k],
                    pair_g_eff[k],
                    pair_beta[k],
                    pair_mu[k],
                    dt,
                    clip,
                )
                wall_shear[h] = s
                f = f + f_hm
                t = wp.cross(arm, f)
                f_n = f_n_el
                mu_r = pair_mu_r[k]
            if rolling_model == ROLL_STANDARD and mu_r > 0.0:
                wp.atomic_add(body_roll, b, mu_r * f_n * wp.length(arm))
            elif rolling_model == ROLL_EPSD and mu_r > 0.0:
                la = wp.length(arm)
                m, th = epsd_torque(
                    n,
                    delta,
                    f_n,
                    om - wall_omega[w],
                    wall_roll[h],
                    r,
                    pair_e_eff[k],
                    mu_r,
                    pair_eta_r[k],
                    1.4 * body_mass[b] * la * la,
                    dt,
                )
                wall_roll[h] = th
                t = t + m
            wp.atomic_add(body_force, b, f)
            wp.atomic_add(body_torque, b, t)
            wp.atomic_add(wall_force, w, -f)
            wp.atomic_add(wall_torque, w, wp.cross(x_c - wx, -f))

    return wp.kernel(module="unique")(wall_forces) if unique else wp.kernel(wall_forces)


wall_forces = make_wall_kernel()


@wp.kernel
def count_wall_contacts(
    sphere_radius: wp.array(dtype=float),
    sphere_material: wp.array(dtype=wp.int32),
    wall_material: wp.array(dtype=wp.int32),
    material_count: int,
    pair_e_eff: wp.array(dtype=float),
    wall_count: int,
    wall_kind: wp.array(dtype=wp.int32),
    wall_params: wp.array(dtype=wp.vec4),
    sphere_pos: wp.array(dtype=wp.vec3),
    wall_pos: wp.array(dtype=wp.vec3),
    wall_quat: wp.array(dtype=wp.quat),
    out: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    for w in range(wall_count):
        if pair_e_eff[sphere_material[i] * material_count + wall_material[w]] <= 0.0:
            continue
        p = wp.quat_rotate_inv(wall_quat[w], sphere_pos[i] - wall_pos[w])
        n, dist, c = wall_closest(wall_kind[w], wall_params[w], p)
        if dist < sphere_radius[i]:
            wp.atomic_add(out, 0, 1)
