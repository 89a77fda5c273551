"""Walls' prescribed motion and geometry: the pose and velocity of each wall at a step, the
closest point, outward normal and signed distance of the analytic shapes, the triangle distance of
mesh walls, and the count of sphere-wall contacts (diagnostics).

Shapes, in the wall's local frame (``warpdem.scene``): plane (solid below z = 0, normal +z),
cylinder shell (the solid annulus a <= rho <= b, 0 <= z <= h), box (solid, half extents), triangle
mesh (``wp.Mesh`` in the wall frame).
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.kernel_inputs import WallPaths, WallState

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})

WALL_PLANE = wp.constant(0)
WALL_CYLINDER = wp.constant(1)
WALL_BOX = wp.constant(2)

WALL_MESH = wp.constant(3)

WALL_KINDS = {"plane": 0, "cylinder": 1, "box": 2, "mesh": 3}
MESH_SLOTS = wp.constant(4)
"""Contacts (and history slots) one sphere may have with one triangle-mesh wall."""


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
def wall_kinematics(paths: WallPaths, dt: wp.float64, step: wp.array(dtype=wp.int64), walls_out: WallState):
    """Pose and velocity of each wall at the current step; wall_rt = R^T, the transposed rotation
    matrix of wall_quat (the contact kernel's world -> local map: 9 products instead of a
    quaternion rotation per sphere; exact for an unrotated wall, as the rotation is)."""
    w = wp.tid()
    t = wp.float64(step[0]) * dt
    p, v = segment_eval(
        t, paths.wall_tr_start[w], paths.wall_tr_count[w], paths.seg_t, paths.seg_v, paths.seg_r
    )
    a, ar = segment_eval(
        t, paths.wall_an_start[w], paths.wall_an_count[w], paths.seg_t, paths.seg_v, paths.seg_r
    )
    axis = paths.wall_axis[w]
    q = wp.mul(wp.quat_from_axis_angle(axis, a[0]), paths.wall_base_quat[w])
    pos = paths.wall_base_pos[w] + p
    walls_out.wall_pos[w] = wp.vec3(float(pos[0]), float(pos[1]), float(pos[2]))
    qf = wp.quat(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    walls_out.wall_quat[w] = qf
    walls_out.wall_rt[w] = wp.transpose(wp.quat_to_matrix(qf))
    walls_out.wall_vel[w] = wp.vec3(float(v[0]), float(v[1]), float(v[2]))
    om = axis * ar[0]
    walls_out.wall_omega[w] = wp.vec3(float(om[0]), float(om[1]), float(om[2]))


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
