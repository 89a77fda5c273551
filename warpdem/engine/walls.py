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

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})

from warpdem.engine.contact import (
    ERR_OVERLAP,
    NONNEG,
    ROLL_CDT,
    ROLL_EPSD,
    ROLL_STANDARD,
    cdt_torque,
    epsd_torque,
    hertz_mindlin,
    no_extra_normal,
    report_error,
)

WALL_PLANE = wp.constant(0)
WALL_CYLINDER = wp.constant(1)
WALL_BOX = wp.constant(2)

WALL_KINDS = {"plane": 0, "cylinder": 1, "box": 2, "mesh": 3}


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
    wall_rt: wp.array(dtype=wp.mat33),
):
    """Pose and velocity of each wall at the current step; wall_rt = R^T, the transposed rotation
    matrix of wall_quat (the contact kernel's world -> local map: 9 products instead of a
    quaternion rotation per sphere; exact for an unrotated wall, as the rotation is)."""
    w = wp.tid()
    t = wp.float64(step[0]) * dt
    p, v = segment_eval(t, wall_tr_start[w], wall_tr_count[w], seg_t, seg_v, seg_r)
    a, ar = segment_eval(t, wall_an_start[w], wall_an_count[w], seg_t, seg_v, seg_r)
    axis = wall_axis[w]
    q = wp.mul(wp.quat_from_axis_angle(axis, a[0]), wall_base_quat[w])
    pos = wall_base_pos[w] + p
    wall_pos[w] = wp.vec3(float(pos[0]), float(pos[1]), float(pos[2]))
    qf = wp.quat(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    wall_quat[w] = qf
    wall_rt[w] = wp.transpose(wp.quat_to_matrix(qf))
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


@wp.func
def cylinder_far(p: wp.vec3, prm: wp.vec4, reach_r: float):
    """True if point p (local frame) is certainly farther than reach_r from the solid annulus
    a <= rho <= b, 0 <= z <= h (inside the bore, outside the shell, above or below it), with a
    margin far above float rounding, so that it never rejects what wall_closest would keep; no
    square root. Points it does not reject go through wall_closest."""
    rho_sq = p[0] * p[0] + p[1] * p[1]
    inner = prm[0] - reach_r
    outer = prm[1] + reach_r
    m = 1.0e-6 * reach_r
    if inner > 0.0 and rho_sq < inner * inner * (1.0 - 1.0e-5):
        return True
    if rho_sq > outer * outer * (1.0 + 1.0e-5):
        return True
    return p[2] > prm[2] + reach_r + m or p[2] < -reach_r - m


WALL_MESH = wp.constant(3)
MESH_SLOTS = wp.constant(4)
"""Contacts (and history slots) one sphere may have with one triangle-mesh wall."""


@wp.func
def pick4(j: int, a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3):
    if j == 0:
        return a
    if j == 1:
        return b
    if j == 2:
        return c
    return d


@wp.func
def closest_on_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Closest point of triangle abc to p and its region: 0 face interior, 1 an edge or a vertex
    (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, 1
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b, 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + ab * (d1 / (d1 - d3)), 1
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c, 1
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + ac * (d2 / (d2 - d6)), 1
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))), 1
    denom = 1.0 / (va + vb + vc)
    return a + ab * (vb * denom) + ac * (vc * denom), 0


def make_wall_kernel(extra_normal=no_extra_normal, unique: bool = False):
    """The sphere-wall force kernel with the effects' composed normal term (see
    :func:`warpdem.engine.contact.make_pair_kernel`); wall contacts use R* = R_sphere.

    Triangle-mesh walls (``wp.Mesh`` in the wall frame): every triangle within reach gives a
    candidate; face-interior candidates are kept first, then edge and vertex candidates that do not
    lie in the plane of a kept face or on a kept point, so a sphere on a flat surface made of several
    triangles gets exactly one contact, and one in a concave corner one per face. Up to MESH_SLOTS
    contacts per sphere and mesh, each with its own history slot, matched from step to step by the
    contact normal."""

    @wp.func
    def one_contact(
        i: int,
        b: int,
        w: int,
        h: int,
        k: int,
        x: wp.vec3,
        r: float,
        n: wp.vec3,
        dist: float,
        reach: float,
        body_mass: wp.array(dtype=float),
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
        effect_params: wp.array(dtype=wp.vec4),
        body_pos: wp.array(dtype=wp.vec3),
        body_vel: wp.array(dtype=wp.vec3),
        body_omega: wp.array(dtype=wp.vec3),
        wx: wp.vec3,
        wall_vel: wp.array(dtype=wp.vec3),
        wall_omega: wp.array(dtype=wp.vec3),
        step: wp.array(dtype=wp.int64),
        wall_shear: wp.array(dtype=wp.vec3),
        wall_roll: wp.array(dtype=wp.vec3),
        body_force: wp.array(dtype=wp.vec3),
        body_torque: wp.array(dtype=wp.vec3),
        body_roll: wp.array(dtype=float),
        wall_force: wp.array(dtype=wp.vec3),
        wall_torque: wp.array(dtype=wp.vec3),
        error: wp.array(dtype=wp.int32),
        error_step: wp.array(dtype=wp.int64),
    ):
        """Force of one sphere-wall contact (n: unit normal from the sphere into the wall, world)."""
        delta = r - dist
        if delta <= 0.0:
            if wp.length_sq(wall_shear[h]) > 0.0:
                wall_shear[h] = wp.vec3(0.0)
            if rolling_model == ROLL_EPSD:
                wall_roll[h] = wp.vec3(0.0)
            if delta <= -reach:
                return
        if delta > max_overlap_fraction * r:
            report_error(error, error_step, step, ERR_OVERLAP, b)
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
        elif rolling_model == ROLL_CDT and mu_r > 0.0:
            t = t + cdt_torque(n, f_n, om - wall_omega[w], r, mu_r)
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

    def wall_forces(
        # Model:
        sphere_radius: wp.array(dtype=float),
        sphere_body: wp.array(dtype=wp.int32),
        sphere_material: wp.array(dtype=wp.int32),
        body_mass: wp.array(dtype=float),
        body_release: wp.array(dtype=wp.int64),
        wall_count: int,
        wall_kind: wp.array(dtype=wp.int32),
        wall_params: wp.array(dtype=wp.vec4),
        wall_material: wp.array(dtype=wp.int32),
        wall_mesh: wp.array(dtype=wp.uint64),
        wall_slot_start: wp.array(dtype=wp.int32),
        slots_total: int,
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
        wall_rt: wp.array(dtype=wp.mat33),
        step: wp.array(dtype=wp.int64),
        # Contacts (history per sphere and wall slot, updated in place):
        wall_shear: wp.array(dtype=wp.vec3),
        wall_roll: wp.array(dtype=wp.vec3),
        wall_slot_normal: wp.array(dtype=wp.vec3),
        # Out:
        body_force: wp.array(dtype=wp.vec3),
        body_torque: wp.array(dtype=wp.vec3),
        body_roll: wp.array(dtype=float),
        wall_force: wp.array(dtype=wp.vec3),
        wall_torque: wp.array(dtype=wp.vec3),
        error: wp.array(dtype=wp.int32),
        error_step: wp.array(dtype=wp.int64),
        chunk: int,
    ):
        # thread t handles spheres [t * chunk, (t + 1) * chunk) (chunk = 1 on a GPU)
        t = wp.tid()
        for i0 in range(t * chunk, wp.min(t * chunk + chunk, sphere_pos.shape[0])):
            i = i0 & NONNEG
            x = sphere_pos[i]
            r = sphere_radius[i]
            b = sphere_body[i] & NONNEG
            if body_release[b] > step[0]:  # parked (not yet fed)
                continue
            for w0 in range(wall_count):
                w = w0 & NONNEG
                h0 = (i * slots_total + wall_slot_start[w]) & NONNEG
                kind = wall_kind[w]
                if kind != WALL_MESH:
                    # an analytic wall: one contact with its closest point (signed distance); the
                    # common case, a sphere beyond reach, costs the distance and one history read
                    wx = wall_pos[w]
                    prm = wall_params[w]
                    rt = wall_rt[w]  # local frame = rt (x - wx) (the wall's rotation, transposed)
                    dx = x - wx
                    far = bool(False)
                    d_wall = float(0.0)
                    n_out = wp.vec3(0.0, 0.0, 1.0)
                    if kind == WALL_PLANE:
                        d_wall = wp.dot(rt[2], dx)  # height above the plane (wall_closest's p[2])
                    else:
                        pl = rt * dx
                        if kind == WALL_CYLINDER:
                            far = cylinder_far(pl, prm, r + reach)
                        if not far:
                            n_out, d_wall, c_wall = wall_closest(kind, prm, pl)
                    if far or r - d_wall <= -reach:
                        # out of reach: the contact (if any) is over, forget its springs
                        if wp.length_sq(wall_shear[h0]) > 0.0:
                            wall_shear[h0] = wp.vec3(0.0)
                        if rolling_model == ROLL_EPSD:
                            wall_roll[h0] = wp.vec3(0.0)
                        continue
                    ka = (sphere_material[i] * material_count + wall_material[w]) & NONNEG
                    if pair_e_eff[ka] <= 0.0:  # no interaction with this wall (another batched world)
                        continue
                    one_contact(
                        i,
                        b,
                        w,
                        h0,
                        ka,
                        x,
                        r,
                        -wp.quat_rotate(wall_quat[w], n_out),
                        d_wall,
                        reach,
                        body_mass,
                        pair_e_eff,
                        pair_g_eff,
                        pair_beta,
                        pair_mu,
                        pair_mu_r,
                        pair_eta_r,
                        rolling_model,
                        clip,
                        max_overlap_fraction,
                        dt,
                        effect_params,
                        body_pos,
                        body_vel,
                        body_omega,
                        wx,
                        wall_vel,
                        wall_omega,
                        step,
                        wall_shear,
                        wall_roll,
                        body_force,
                        body_torque,
                        body_roll,
                        wall_force,
                        wall_torque,
                        error,
                        error_step,
                    )
                    continue
                k = sphere_material[i] * material_count + wall_material[w]
                if pair_e_eff[k] <= 0.0:  # no interaction with this wall (another batched world)
                    continue
                wq = wall_quat[w]
                wx = wall_pos[w]
                pl = wp.quat_rotate_inv(wq, x - wx)
                is_mesh = wall_kind[w] == WALL_MESH
                mid = wall_mesh[w]
                reach_r = r + reach
                ext = wp.vec3(reach_r)
                p0 = wp.vec3(0.0)
                p1 = wp.vec3(0.0)
                p2 = wp.vec3(0.0)
                p3 = wp.vec3(0.0)
                n0 = wp.vec3(0.0)
                n1 = wp.vec3(0.0)
                n2 = wp.vec3(0.0)
                n3 = wp.vec3(0.0)
                count = int(0)
                d_analytic = float(0.0)
                if not is_mesh:
                    # an analytic wall: one contact with its closest point (signed distance)
                    n_out, d_analytic, c = wall_closest(wall_kind[w], wall_params[w], pl)
                    p0 = c
                    n0 = n_out
                    count = 1
                for rnd in range(2):
                    if not is_mesh:
                        break
                    # triangle mesh: collect the distinct contacts (local frame), faces first
                    query = wp.mesh_query_aabb(mid, pl - ext, pl + ext)
                    for f in query:
                        a = wp.mesh_get_point(mid, f * 3 + 0)
                        bb = wp.mesh_get_point(mid, f * 3 + 1)
                        cc = wp.mesh_get_point(mid, f * 3 + 2)
                        cp, region = closest_on_triangle(pl, a, bb, cc)
                        if region != rnd:
                            continue
                        d = pl - cp
                        dist = wp.length(d)
                        if dist >= reach_r or dist <= 0.0 or count >= MESH_SLOTS:
                            continue
                        nn = d / dist
                        keep = bool(True)
                        for j in range(count):
                            pj = pick4(j, p0, p1, p2, p3)
                            nj = pick4(j, n0, n1, n2, n3)
                            if wp.length(cp - pj) < 1e-6 * r:
                                keep = False  # the same point reached through a neighbouring triangle
                            if (
                                rnd == 1
                                and wp.abs(wp.dot(cp - pj, nj)) < 1e-6 * r + 1e-9
                                and wp.dot(nn, nj) > 0.0
                            ):
                                keep = False  # an edge of a face already in contact (same flat surface)
                            if (
                                rnd == 0
                                and wp.dot(nn, nj) > 0.9999
                                and wp.abs(wp.dot(cp - pj, nj)) < 1e-6 * r + 1e-9
                            ):
                                keep = False  # coplanar faces
                        if keep:
                            if count == 0:
                                p0 = cp
                                n0 = nn
                            elif count == 1:
                                p1 = cp
                                n1 = nn
                            elif count == 2:
                                p2 = cp
                                n2 = nn
                            else:
                                p3 = cp
                                n3 = nn
                            count += 1
                used = int(0)
                for j in range(count):
                    nl = pick4(j, n0, n1, n2, n3)
                    pj = pick4(j, p0, p1, p2, p3)
                    n_world = -wp.quat_rotate(wq, nl)
                    dist = d_analytic
                    # history slot: the one that held this contact last step (same normal), else a free one
                    slot = int(-1)
                    if not is_mesh:
                        slot = 0
                    else:
                        dist = wp.length(pl - pj)
                    for q in range(MESH_SLOTS):
                        if slot < 0 and (used & (1 << q)) == 0 and wp.dot(wall_slot_normal[h0 + q], nl) > 0.9:
                            slot = q
                    for q in range(MESH_SLOTS):
                        if slot < 0 and (used & (1 << q)) == 0 and wp.length_sq(wall_slot_normal[h0 + q]) == 0.0:
                            slot = q
                    for q in range(MESH_SLOTS):
                        if slot < 0 and (used & (1 << q)) == 0:
                            slot = q
                    used = used | (1 << slot)
                    if is_mesh:
                        wall_slot_normal[h0 + slot] = nl
                    one_contact(
                        i,
                        b,
                        w,
                        h0 + slot,
                        k,
                        x,
                        r,
                        n_world,
                        dist,
                        reach,
                        body_mass,
                        pair_e_eff,
                        pair_g_eff,
                        pair_beta,
                        pair_mu,
                        pair_mu_r,
                        pair_eta_r,
                        rolling_model,
                        clip,
                        max_overlap_fraction,
                        dt,
                        effect_params,
                        body_pos,
                        body_vel,
                        body_omega,
                        wx,
                        wall_vel,
                        wall_omega,
                        step,
                        wall_shear,
                        wall_roll,
                        body_force,
                        body_torque,
                        body_roll,
                        wall_force,
                        wall_torque,
                        error,
                        error_step,
                    )
                for q in range(MESH_SLOTS):
                    if is_mesh and (used & (1 << q)) == 0 and wp.length_sq(wall_slot_normal[h0 + q]) > 0.0:
                        wall_slot_normal[h0 + q] = wp.vec3(0.0)
                        wall_shear[h0 + q] = wp.vec3(0.0)
                        wall_roll[h0 + q] = wp.vec3(0.0)

    return wp.kernel(module="unique", enable_backward=False)(wall_forces) if unique else wp.kernel(wall_forces)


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
    wall_mesh: wp.array(dtype=wp.uint64),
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
        if wall_kind[w] == WALL_MESH:
            q = wp.mesh_query_point_no_sign(wall_mesh[w], p, sphere_radius[i])
            if q.result:
                wp.atomic_add(out, 0, 1)
            continue
        n, dist, c = wall_closest(wall_kind[w], wall_params[w], p)
        if dist < sphere_radius[i]:
            wp.atomic_add(out, 0, 1)
