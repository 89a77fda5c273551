"""The sphere–wall contact kernel (the walls' motion and geometry: :mod:`warpdem.engine.wall_geometry`).

Each sphere gets at most one contact per analytic wall (plane, cylinder shell, box), with the
wall's closest point, and up to MESH_SLOTS per triangle-mesh wall. The wall's velocity at the
contact point, v_w + omega_w x (x_c - x_w), enters the relative velocity; the reaction force and its
torque about the wall origin are accumulated per wall. Wall contacts use R* = R_sphere and
m* = m_body (EDEM, LIGGGHTS).
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.contact import (
    ERR_OVERLAP,
    NONNEG,
    ROLL_EPSD,
    forget_springs,
    law_response,
    no_extra_normal,
    report_error,
)
from warpdem.engine.kernel_inputs import (
    BodyState,
    ContactLaw,
    Flags,
    Particles,
    Sums,
    WallHistory,
    Walls,
    WallState,
)
from warpdem.engine.wall_geometry import (
    MESH_SLOTS,
    WALL_CYLINDER,
    WALL_MESH,
    WALL_PLANE,
    closest_on_triangle,
    cylinder_far,
    pick4,
    wall_closest,
)

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})


def make_wall_kernel(extra_normal=no_extra_normal, unique: bool = False):
    """The sphere-wall force kernel with the effects' composed normal term (see
    :func:`warpdem.engine.contact.make_pair_kernel`); wall contacts use R* = R_sphere, and the
    terms get r_i = R_sphere, r_j = 0 (the mark of a wall contact).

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
        wx: wp.vec3,
        particles: Particles,
        law: ContactLaw,
        state_in: BodyState,
        walls_in: WallState,
        history: WallHistory,
        sums_out: Sums,
        flags_out: Flags,
    ):
        """Force of one sphere-wall contact (n: unit normal from the sphere into the wall, world; wx
        the wall's origin)."""
        rolling_model = law.rolling_model
        pair_e_eff = law.pair_e_eff
        wall_shear = history.wall_shear
        wall_roll = history.wall_roll
        body_mass = particles.body_mass
        delta = r - dist
        if delta <= 0.0:
            forget_springs(wall_shear, wall_roll, h, rolling_model)
            if delta <= -law.reach:
                return
        if delta > law.max_overlap_fraction * r:
            report_error(flags_out.error, flags_out.error_step, state_in.step, ERR_OVERLAP, b)
        x_c = x + n * (r - 0.5 * delta)
        arm = x_c - state_in.body_pos[b]
        om = state_in.body_omega[b]
        w_wall = walls_in.wall_omega[w]
        v_wall = walls_in.wall_vel[w] + wp.cross(w_wall, x_c - wx)
        v_rel = state_in.body_vel[b] + wp.cross(om, arm) - v_wall
        f = -extra_normal(delta, r, pair_e_eff[k], wp.dot(v_rel, n), law.effect_params, r, 0.0) * n
        t = wp.cross(arm, f)
        if delta > 0.0:
            roll_in = wp.vec3(0.0)
            inertia_r = float(0.0)
            if rolling_model == ROLL_EPSD:
                roll_in = wall_roll[h]
                la = wp.length(arm)
                inertia_r = 1.4 * body_mass[b] * la * la
            f_hm, m, s, th, fr = law_response(
                law, k, n, delta, v_rel, om - w_wall, wall_shear[h], roll_in, r, body_mass[b], inertia_r
            )
            wall_shear[h] = s
            if rolling_model == ROLL_EPSD:
                wall_roll[h] = th
            f = f + f_hm
            t = wp.cross(arm, f) + m
            if fr > 0.0:
                wp.atomic_add(sums_out.body_roll, b, fr * wp.length(arm))
        wp.atomic_add(sums_out.body_force, b, f)
        wp.atomic_add(sums_out.body_torque, b, t)
        wp.atomic_add(sums_out.wall_force, w, -f)
        wp.atomic_add(sums_out.wall_torque, w, wp.cross(x_c - wx, -f))

    def wall_forces(
        particles: Particles,
        law: ContactLaw,
        walls: Walls,
        state_in: BodyState,
        walls_in: WallState,
        history: WallHistory,
        sums_out: Sums,
        flags_out: Flags,
        chunk: int,
    ):
        sphere_radius = particles.sphere_radius
        sphere_body = particles.sphere_body
        sphere_material = particles.sphere_material
        body_release = particles.body_release
        wall_count = walls.wall_count
        wall_kind = walls.wall_kind
        wall_params = walls.wall_params
        wall_material = walls.wall_material
        wall_mesh = walls.wall_mesh
        wall_slot_start = walls.wall_slot_start
        slots_total = walls.slots_total
        material_count = law.material_count
        pair_e_eff = law.pair_e_eff
        rolling_model = law.rolling_model
        reach = law.reach
        sphere_pos = state_in.sphere_pos
        step = state_in.step
        wall_pos = walls_in.wall_pos
        wall_quat = walls_in.wall_quat
        wall_rt = walls_in.wall_rt
        wall_shear = history.wall_shear
        wall_roll = history.wall_roll
        wall_slot_normal = history.wall_slot_normal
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
                        forget_springs(wall_shear, wall_roll, h0, rolling_model)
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
                        wx,
                        particles,
                        law,
                        state_in,
                        walls_in,
                        history,
                        sums_out,
                        flags_out,
                    )
                    continue
                k = sphere_material[i] * material_count + wall_material[w]
                if pair_e_eff[k] <= 0.0:  # no interaction with this wall (another batched world)
                    continue
                wq = wall_quat[w]
                wx = wall_pos[w]
                # a triangle mesh: collect the distinct contacts (local frame), faces first
                pl = wp.quat_rotate_inv(wq, x - wx)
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
                for rnd in range(2):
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
                    dist = wp.length(pl - pj)
                    # history slot: the one that held this contact last step (same normal), else a free one
                    slot = int(-1)
                    for q in range(MESH_SLOTS):
                        if slot < 0 and (used & (1 << q)) == 0 and wp.dot(wall_slot_normal[h0 + q], nl) > 0.9:
                            slot = q
                    for q in range(MESH_SLOTS):
                        free = wp.length_sq(wall_slot_normal[h0 + q]) == 0.0
                        if slot < 0 and (used & (1 << q)) == 0 and free:
                            slot = q
                    for q in range(MESH_SLOTS):
                        if slot < 0 and (used & (1 << q)) == 0:
                            slot = q
                    used = used | (1 << slot)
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
                        wx,
                        particles,
                        law,
                        state_in,
                        walls_in,
                        history,
                        sums_out,
                        flags_out,
                    )
                for q in range(MESH_SLOTS):
                    if (used & (1 << q)) == 0 and wp.length_sq(wall_slot_normal[h0 + q]) > 0.0:
                        wall_slot_normal[h0 + q] = wp.vec3(0.0)
                        wall_shear[h0 + q] = wp.vec3(0.0)
                        wall_roll[h0 + q] = wp.vec3(0.0)

    if unique:
        return wp.kernel(module="unique", enable_backward=False)(wall_forces)
    return wp.kernel(wall_forces)


wall_forces = make_wall_kernel()
