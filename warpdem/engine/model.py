"""Model (read-only during a run) and State (what changes): Warp arrays on one device.

Every field is documented on the line after it with its unit and shape. Bodies are stored in their
principal frame: ``body_pos`` is the centre of mass, ``body_quat`` (x, y, z, w) rotates principal
body coordinates to world, ``body_inertia`` is diagonal in that frame. Spheres of a body are
contiguous: body b owns spheres ``body_sphere_start[b] .. body_sphere_start[b+1]-1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

__all__ = ["Model", "State"]


@dataclass
class Model:
    device: str
    """Warp device the arrays live on ("cpu", "cuda:0")."""
    sphere_count: int
    """Number of spheres S."""
    body_count: int
    """Number of bodies (clumps) B."""
    wall_count: int
    """Number of walls W."""
    material_count: int
    """Number of materials M (particles and walls)."""
    dt: float
    """Time step [s]."""
    gravity: tuple
    """Gravity [m/s^2], 3 floats."""
    rolling_model: int
    """``contact.ROLL_*``: 0 none, 1 standard (EDEM constant directional torque), 2 EPSD (EDEM type C),
    3 cdt (LIGGGHTS constant directional torque on the relative rotation)."""
    clip_attractive: int
    """1: the damped normal force is clipped at 0."""
    max_overlap_fraction: float
    """Overlap/radius above which the run stops [-]."""
    skin: float
    """Verlet skin of the contact list [m]."""
    contact_capacity: int
    """Slots of the sphere-pair list."""
    rayleigh_time: float
    """Rayleigh time step T_R of the smallest particle sphere [s]."""
    hertz_time: float
    """Hertz contact time T_H at the fastest expected impact speed [s]."""

    sphere_radius: wp.array = None
    """Sphere radius [m], shape [S]."""
    sphere_body: wp.array = None
    """Body (clump) index of each sphere, shape [S]."""
    sphere_material: wp.array = None
    """Material index of each sphere, shape [S]."""
    sphere_world: wp.array = None
    """World of each sphere (0 unless worlds are batched), shape [S]; the broad phase pairs spheres
    of the same world only."""
    sphere_local: wp.array = None
    """Sphere centre in its body's principal frame [m], shape [S]."""
    body_mass: wp.array = None
    """Body mass [kg], shape [B]."""
    body_inertia: wp.array = None
    """Principal moments of inertia about the centre of mass [kg m^2], shape [B]."""
    body_inv_inertia: wp.array = None
    """Inverse principal moments [1/(kg m^2)], shape [B]."""
    body_release: wp.array = None
    """Step from which each body moves and touches (0 = from the start), int64, shape [B]."""
    body_sphere_start: wp.array = None
    """First sphere of each body, shape [B+1]."""
    body_template: np.ndarray = None
    """Template index of each body (host, scene order), shape [B]."""
    body_user: np.ndarray = None
    """Scene (user) index of each engine body (host), shape [B]: the engine stores bodies in a
    spatial (Morton) order for memory locality; host views translate back with :meth:`to_user`."""
    body_template_quat: np.ndarray = None
    """Rotation from the template frame to the principal frame (host, scene order, x y z w), shape [B, 4]."""
    body_template_com: np.ndarray = None
    """Centre of mass in the template frame [m] (host, scene order), shape [B, 3]."""
    pair_e_eff: wp.array = None
    """E* of each material pair [Pa], shape [M*M]."""
    pair_g_eff: wp.array = None
    """G* of each material pair [Pa], shape [M*M]."""
    pair_beta: wp.array = None
    """Damping ratio beta(e) of each pair [-], shape [M*M]."""
    pair_mu: wp.array = None
    """Sliding friction mu_s of each pair [-], shape [M*M]."""
    pair_mu_r: wp.array = None
    """Rolling friction mu_r of each pair [-], shape [M*M]."""
    pair_eta_r: wp.array = None
    """EPSD rolling damping ratio of each pair [-], shape [M*M]."""
    wall_kind: wp.array = None
    """0 plane, 1 cylinder shell, 2 box, shape [W]."""
    wall_params: wp.array = None
    """Shape parameters (cylinder: r_in, r_out, height; box: half extents) [m], shape [W]."""
    wall_material: wp.array = None
    """Material index of each wall, shape [W]."""
    wall_base_pos: wp.array = None
    """Wall origin at t = 0 [m], float64, shape [W]."""
    wall_base_quat: wp.array = None
    """Wall orientation at t = 0, float64, shape [W]."""
    wall_axis: wp.array = None
    """Rotation axis of the wall's motion (world), float64, shape [W]."""
    wall_tr_start: wp.array = None
    """First translation segment of each wall, shape [W]."""
    wall_tr_count: wp.array = None
    """Number of translation segments, shape [W]."""
    wall_an_start: wp.array = None
    """First angle segment of each wall, shape [W]."""
    wall_an_count: wp.array = None
    """Number of angle segments, shape [W]."""
    seg_t: wp.array = None
    """Segment start times [s], float64, shape [K]."""
    seg_v: wp.array = None
    """Segment start values (translation [m], or angle [rad] in x), float64, shape [K]."""
    seg_r: wp.array = None
    """Segment rates ([m/s] or [rad/s] in x), float64, shape [K]."""
    body_radius: wp.array = None
    """Volume-equivalent radius of each body [m], shape [B] (for body-force effects such as drag)."""
    effect_params: wp.array = None
    """Parameter vector of each enabled effect, shape [max(E, 1)]."""
    contact_reach: float = 0.0
    """Largest gap [m] across which an enabled contact effect acts (0 without effects)."""
    kernels: tuple = ()
    """(pair, wall, integrate) kernels, composed with the enabled effects."""
    effect_names: list = field(default_factory=list)
    """Names of the enabled contact and body effects, in parameter order."""
    wall_mesh: wp.array = None
    """wp.Mesh id of each triangle-mesh wall (0 for analytic walls), shape [W]."""
    wall_slot_start: wp.array = None
    """First history slot of each wall (1 slot per analytic wall, MESH_SLOTS per mesh), shape [W]."""
    wall_slots: int = 0
    """History slots per sphere over all walls."""
    wall_meshes: list = field(default_factory=list)
    """The wp.Mesh objects (kept alive with the model)."""
    material_names: list = field(default_factory=list)
    """Material names by index."""
    wall_names: list = field(default_factory=list)
    """Wall names by index."""


@dataclass
class State:
    body_pos: wp.array
    """Centre of mass [m], shape [B]."""
    body_quat: wp.array
    """Principal frame to world rotation (x, y, z, w), shape [B]."""
    body_vel: wp.array
    """Centre-of-mass velocity [m/s], shape [B]."""
    body_omega: wp.array
    """Angular velocity in the world frame [rad/s], shape [B]."""
    body_angmom: wp.array
    """Angular momentum about the centre of mass, world frame [kg m^2/s], shape [B]; the integrated
    variable (so that it is conserved exactly when no torque acts), omega is derived from it."""
    sphere_pos: wp.array
    """Sphere centre [m], shape [S]."""
    body_force: wp.array
    """Contact force of the last step [N] (gravity excluded), shape [B]."""
    body_torque: wp.array
    """Contact torque about the centre of mass of the last step [N m], shape [B]."""
    body_roll: wp.array
    """Sum of the standard rolling-torque magnitudes of the last step [N m], shape [B]."""
    wall_pos: wp.array
    """Wall origin [m], shape [W]."""
    wall_quat: wp.array
    """Wall orientation, shape [W]."""
    wall_vel: wp.array
    """Wall origin velocity [m/s], shape [W]."""
    wall_omega: wp.array
    """Wall angular velocity [rad/s], shape [W]."""
    wall_force: wp.array
    """Force of the particles on each wall during the last step [N], shape [W]."""
    wall_torque: wp.array
    """Torque of the particles about each wall's origin, last step [N m], shape [W]."""
    step: wp.array
    """Steps done, int64, shape [1]; the time is step * dt."""


def _to_user(model: Model, a: np.ndarray) -> np.ndarray:
    """A per-body array in engine order -> scene order."""
    out = np.empty_like(a)
    out[model.body_user] = a
    return out


def _sphere_user_order(model: Model) -> np.ndarray:
    """Engine sphere indices listed body by body in scene order (cached on the model)."""
    cached = getattr(model, "_sphere_user_order", None)
    if cached is None:
        start = model.body_sphere_start.numpy()
        inv = np.argsort(model.body_user)
        cached = (
            np.concatenate([np.arange(start[k], start[k + 1]) for k in inv]) if len(inv) else np.zeros(0, int)
        )
        model._sphere_user_order = cached
    return cached


Model.to_user = _to_user
Model.sphere_user_order = property(_sphere_user_order)
