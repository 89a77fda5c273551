"""The step kernels' inputs, grouped: each ``wp.struct`` is one part of the data a kernel reads or
writes, its fields named as the attributes of :class:`~warpdem.engine.model.Model`,
:class:`~warpdem.engine.model.State` or the solver they come from, so that
:func:`warpdem.engine.binding.bind` fills them by name.

A kernel takes them in the order model (read only), state in, contact history (read and updated
in place), out; a parameter's name says which: ``state_in``, ``sums_out``, ``flags_out``, ``state``
for the integrator's bodies (each thread reads and writes its own). Units and shapes are those of
the Model and State fields of the same name.
"""

from __future__ import annotations

import warp as wp

__all__ = [
    "Particles",
    "ContactLaw",
    "Walls",
    "WallPaths",
    "Motion",
    "BodyState",
    "WallState",
    "PairHistory",
    "WallHistory",
    "Sums",
    "Flags",
    "SphereSet",
    "PairBuffer",
]


@wp.struct
class Particles:
    """Model: the spheres and the bodies (clumps) they belong to."""

    sphere_radius: wp.array(dtype=float)
    sphere_body: wp.array(dtype=wp.int32)
    sphere_material: wp.array(dtype=wp.int32)
    sphere_local: wp.array(dtype=wp.vec3)
    body_mass: wp.array(dtype=float)
    body_inv_inertia: wp.array(dtype=wp.vec3)
    body_release: wp.array(dtype=wp.int64)
    body_sphere_start: wp.array(dtype=wp.int32)
    body_radius: wp.array(dtype=float)


@wp.struct
class ContactLaw:
    """Model: the material-pair tables (index material_i * material_count + material_j) and the
    contact settings."""

    material_count: int
    pair_e_eff: wp.array(dtype=float)
    pair_g_eff: wp.array(dtype=float)
    pair_beta: wp.array(dtype=float)
    pair_mu: wp.array(dtype=float)
    pair_mu_r: wp.array(dtype=float)
    pair_eta_r: wp.array(dtype=float)
    rolling_model: int
    """``contact.ROLL_*``."""
    clip: int
    """1: the damped normal force is clipped at 0 (Model.clip_attractive)."""
    max_overlap_fraction: float
    dt: float
    reach: float
    """Largest gap across which an effect's contact term acts [m] (Model.contact_reach)."""
    effect_params: wp.array(dtype=wp.vec4)


@wp.struct
class Walls:
    """Model: the walls' shapes and materials, and the layout of their history slots."""

    wall_count: int
    wall_kind: wp.array(dtype=wp.int32)
    wall_params: wp.array(dtype=wp.vec4)
    wall_material: wp.array(dtype=wp.int32)
    wall_mesh: wp.array(dtype=wp.uint64)
    wall_slot_start: wp.array(dtype=wp.int32)
    slots_total: int
    """History slots per sphere over all walls (Model.wall_slots)."""


@wp.struct
class WallPaths:
    """Model: the walls' prescribed motion (pose at t = 0 and piecewise-linear segments, float64)."""

    wall_base_pos: wp.array(dtype=wp.vec3d)
    wall_base_quat: wp.array(dtype=wp.quatd)
    wall_axis: wp.array(dtype=wp.vec3d)
    wall_tr_start: wp.array(dtype=wp.int32)
    wall_tr_count: wp.array(dtype=wp.int32)
    wall_an_start: wp.array(dtype=wp.int32)
    wall_an_count: wp.array(dtype=wp.int32)
    seg_t: wp.array(dtype=wp.float64)
    seg_v: wp.array(dtype=wp.vec3d)
    seg_r: wp.array(dtype=wp.vec3d)


@wp.struct
class Motion:
    """Model: what the integrator needs beyond the bodies."""

    gravity: wp.vec3
    dt: float
    half_skin_sq: float
    """(skin / 2)^2 [m^2]: a sphere that moved farther since the last build flags a rebuild."""
    sphere_orientation: int
    """1: integrate the orientation of single-sphere bodies too (Solver.sphere_orientation)."""
    effect_params: wp.array(dtype=wp.vec4)


@wp.struct
class BodyState:
    """State: the bodies, their spheres and the step counter."""

    sphere_pos: wp.array(dtype=wp.vec3)
    body_pos: wp.array(dtype=wp.vec3)
    body_quat: wp.array(dtype=wp.quat)
    body_vel: wp.array(dtype=wp.vec3)
    body_omega: wp.array(dtype=wp.vec3)
    body_angmom: wp.array(dtype=wp.vec3)
    step: wp.array(dtype=wp.int64)


@wp.struct
class WallState:
    """State: the walls' pose and velocity now; wall_rt = R^T, world -> wall frame (the solver's)."""

    wall_pos: wp.array(dtype=wp.vec3)
    wall_quat: wp.array(dtype=wp.quat)
    wall_vel: wp.array(dtype=wp.vec3)
    wall_omega: wp.array(dtype=wp.vec3)
    wall_rt: wp.array(dtype=wp.mat33)


@wp.struct
class PairHistory:
    """The sphere-pair contact list of the current buffer and its springs (tangential [m], EPSD
    rolling [rad]), updated in place."""

    pair_count: wp.array(dtype=wp.int32)
    pair_i: wp.array(dtype=wp.int32)
    pair_j: wp.array(dtype=wp.int32)
    pair_shear: wp.array(dtype=wp.vec3)
    pair_roll: wp.array(dtype=wp.vec3)


@wp.struct
class WallHistory:
    """The sphere-wall springs, per sphere and wall slot (shape [S * slots_total]), and the local
    normal a mesh slot holds (0 = free), updated in place."""

    wall_shear: wp.array(dtype=wp.vec3)
    wall_roll: wp.array(dtype=wp.vec3)
    wall_slot_normal: wp.array(dtype=wp.vec3)


@wp.struct
class Sums:
    """The per-step sums the contact kernels add to (atomically) and the integrator reads: body
    force [N], torque [N m], standard rolling-torque magnitude [N m]; wall force and torque."""

    body_force: wp.array(dtype=wp.vec3)
    body_torque: wp.array(dtype=wp.vec3)
    body_roll: wp.array(dtype=float)
    wall_force: wp.array(dtype=wp.vec3)
    wall_torque: wp.array(dtype=wp.vec3)


@wp.struct
class Flags:
    """Out: the guard (error code, body; first step flagged) and the rebuild flag."""

    error: wp.array(dtype=wp.int32)
    error_step: wp.array(dtype=wp.int64)
    rebuild: wp.array(dtype=wp.int32)


@wp.struct
class SphereSet:
    """What the broad phase reads of the spheres (State's centres, Model's radii, bodies and
    worlds) and its reach: the largest radius and the skin [m] (the BroadPhase's)."""

    sphere_pos: wp.array(dtype=wp.vec3)
    sphere_radius: wp.array(dtype=float)
    sphere_body: wp.array(dtype=wp.int32)
    sphere_world: wp.array(dtype=wp.int32)
    r_max: float
    skin: float


@wp.struct
class PairBuffer:
    """One buffer of the double-buffered pair list (:class:`warpdem.engine.broadphase.PairList`):
    the pairs (i, j > i) with their tangential [m] and EPSD rolling [rad] springs, and each sphere's
    first pair and pair count (as first sphere)."""

    pair_i: wp.array(dtype=wp.int32)
    pair_j: wp.array(dtype=wp.int32)
    shear: wp.array(dtype=wp.vec3)
    roll: wp.array(dtype=wp.vec3)
    sphere_start: wp.array(dtype=wp.int32)
    sphere_count: wp.array(dtype=wp.int32)
