"""The paper's cylinder-lifting test (section 2.2), run end to end and measured as the paper did.

Rig (``docs/paper.md``): a Q235 steel tube, inner diameter 120 mm, 240 mm high,
3 mm wall, standing on a steel platform. The platform is the infinite plane z = 0, so no piece can
fall off; pieces farther than 0.3 m from the axis (off a test-bench platform of the LIGGGHTS peer's
size, 0.6 x 0.6 m) are counted and not measured.

Sequence (as the LIGGGHTS peer ``docs/liggghts_peer.md``):

1. **fill**: the pieces are placed without overlap (orientations as
   :func:`~warpdem.packing.clumps_in_cylinder` draws them), in a column
   inside a *fill tube* of the same radius but taller than the 240 mm cylinder (500 loosely placed
   stalks stand about 1.2 m high; settled they overfill 240 mm, ``docs/rigs.md`` section 1), and fall
   and settle (rest criterion of :mod:`warpdem.procedures.stages`);
2. **swap**: the tube is cut to 240 mm (same wall, new height); pieces with their centre of mass
   above the rim are counted, and the bed settles again, for at most ``swap_cap`` (pieces above the
   rim roll off meanwhile; some may still be rolling at the cap, which is recorded, not warned);
3. **lift**: the cylinder rises at 50 mm/s until its bottom edge is one sphere diameter above every
   piece outside it and no sphere is left inside it, or 250 mm (the peer's lift), whichever first;
4. **final**: the cylinder is held and the pile settles;
5. **measure**: the angle of repose from three side silhouettes (0, 60, 120 deg; the paper's three
   photos, :func:`~warpdem.measure.measure_angle_from_spheres`) and, as an independent check, from
   the height map (:func:`~warpdem.measure.measure_angle_heightmap`), about the cylinder's axis.
   Pieces still above the cylinder's bottom edge (carried up, on the rim or jammed) and spheres
   outside the 0.3 m radius (off a real bench platform) are not part of the pile.

The run folder holds ``frames.npz`` (frames at each stage's end and every 0.5 s while lifting; the
last one is the measured pile), ``angle.png`` (silhouettes with the fitted lines) and ``result.json``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from warpdem.errors import InputError
from warpdem.packing import pack_column
from warpdem.procedures.fidelity import Fidelity
from warpdem.procedures.run import (
    ProcedureResult,
    ProcedureRun,
    procedure,
    procedure_runner,
    require_positive,
)
from warpdem.procedures.stages import bed_height
from warpdem.scene import CylinderShell, Motion, Plane

__all__ = ["CylinderRig", "LiftResult", "run_cylinder_lift", "run_for_runner"]

CYLINDER = 1
"""Wall index of the cylinder (0 is the platform)."""


@dataclass(frozen=True)
class CylinderRig:
    """Dimensions and motion of the cylinder-lifting rig (the paper's by default)."""

    radius: float = 0.060
    """Inner radius of the tube [m] (ID 120 mm)."""
    height: float = 0.240
    """Height of the tube [m]."""
    thickness: float = 0.003
    """Wall thickness [m]."""
    lift_speed: float = 0.05
    """Lifting speed [m/s] (50 mm/s)."""
    max_lift: float = 0.25
    """Longest lift [m] (the LIGGGHTS peer's 250 mm); the lift ends earlier once the tube is clear."""
    stop_when_clear: bool = True
    """End the lift once the tube is clear of the pile (True) or always lift ``max_lift`` (False:
    the full-length procedure; once clear the tube touches nothing, so the pile is the same within
    the seed scatter, ``tests/test_procedures.py``)."""
    platform_radius: float = 0.30
    """Reach of a real test-bench platform from the axis [m] (the LIGGGHTS peer's 0.6 x 0.6 m
    domain has its edges at 0.3 m). The simulated platform is infinite: pieces farther out are
    counted and left out of the measurement, as if they had fallen off."""

    def __post_init__(self):
        require_positive(self, ("radius", "height", "thickness", "lift_speed", "max_lift", "platform_radius"))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class LiftResult(ProcedureResult):
    """Outcome of one cylinder-lifting run (one replicate): the angle is the mean over the three
    views, ``sd_deg`` their sample standard deviation."""

    view_angles_deg: list[float] = field(default_factory=list)
    """Angle per view [deg]."""
    clumps_in_pile: int = 0
    """Pieces measured as the pile (not carried up by the cylinder)."""
    pile_height: float = 0.0
    """Pile height above the platform [m]."""


@procedure("cylinder_lift", CylinderRig)
def run_cylinder_lift(run: ProcedureRun, rig: CylinderRig, device: str) -> LiftResult:
    """Run the cylinder-lifting test once (one replicate) and measure its pile.

    ``params``: overrides of the paper's factors by name (``density`` [kg/m^3],
    ``rolling_friction_stalk_stalk``, ``static_friction_stalk_stalk``, ``restitution_stalk_stalk``,
    and the ``_stalk_steel`` ones; or the codes x0..x6), Table 2's centre otherwise; a bad name or
    value raises :class:`~warpdem.errors.SceneError` naming it. ``fidelity``: a preset name or a
    :class:`Fidelity`. ``out_dir``: the run folder (None: nothing is written). ``progress``: called
    with one line of text per stage (``print`` for a console). ``effects``: effects to enable on the
    scene before the pieces are added, ``[{"name": "liquid_bridge", "params": {"bridge_volume": 2e-9}}]``
    (:mod:`warpdem.effects`; a name, a ``(name, params)`` pair or ``{name, <parameter>: value}`` also
    do); ``conditions``: the test conditions the property laws read (``{"moisture": 35.0}``). Both are
    recorded in ``result.json``; through :func:`run_for_runner` they are keys ``effects`` and
    ``conditions`` of the run's ``params``, so part of its cache key. ``rig``: the paper's by default.
    """
    with run:
        fid = run.fid
        kinds, pos, quat, top = pack_column(run.templates, fid.clump_count, rig.radius, 5e-4, seed=run.seed)
        run.add_pieces(kinds, pos, quat)
        run.scene.add_wall(Plane(material="steel", name="platform"))

        def tube(height: float, motion: Motion | None = None) -> CylinderShell:
            return CylinderShell(
                material="steel",
                radius=rig.radius,
                height=height,
                thickness=rig.thickness,
                motion=motion or Motion.still(),
                name="cylinder",
            )

        fill_height = max(top + 0.05, rig.height)
        run.scene.add_wall(tube(fill_height))
        sim = run.start(device)
        radii = run.radii
        run.say(
            f"fill: {fid.clump_count} pieces placed in a {fill_height * 1e3:.0f} mm fill tube "
            f"(column top {top * 1e3:.0f} mm); dt {sim.dt * 1e6:.3g} us"
        )

        # 1. fill: not at rest before the top piece could have fallen to the platform
        g = float(np.linalg.norm(run.scene.gravity))
        s_fill = run.settle("fill", fid.fill_cap, min_time=math.sqrt(2 * top / g))
        run.end_stage("fill", s_fill, fill_tube_height_m=fill_height, column_top_m=top)

        # 2. swap to the 240 mm cylinder
        above_at_swap = _clumps_above(sim, rig.height)
        sim.update_wall(CYLINDER, tube(rig.height))
        # pieces heaped above the rim may still be rolling off at the cap: no warning for that
        s_swap = run.settle("swap", fid.swap_cap, warn=False)
        above_before_lift = _clumps_above(sim, rig.height)
        p = sim.sphere_positions()
        bed = bed_height(p, radii, np.hypot(p[:, 0], p[:, 1]) < rig.radius)
        run.say(
            f"swap: {above_at_swap} pieces above the 240 mm rim at the swap, {above_before_lift} before "
            f"the lift; settled bed {bed * 1e3:.0f} mm"
        )
        run.end_stage(
            "swap",
            s_swap,
            clumps_above_rim_at_swap=above_at_swap,
            clumps_above_rim_before_lift=above_before_lift,
            bed_height_m=bed,
        )

        # 3. lift until clear: nothing inside the tube, its bottom a sphere diameter above the pile
        clearance = 2 * float(radii.max())

        def clear(p: np.ndarray, lifted: float) -> bool:
            near = np.hypot(p[:, 0], p[:, 1]) < rig.radius + rig.thickness + radii
            inside = near & (p[:, 2] > lifted) & (p[:, 2] < lifted + rig.height)
            below = near & (p[:, 2] <= lifted)
            top_below = float(np.max(p[below, 2] + radii[below])) if below.any() else 0.0
            return not inside.any() and lifted >= top_below + clearance

        lifted, _ = run.move_stage(
            "lift",
            CYLINDER,
            lambda motion: tube(rig.height, motion),
            rig.lift_speed,
            max_distance=rig.max_lift,
            done=clear if rig.stop_when_clear else (lambda p, lifted: False),
        )

        # 4. final settle
        run.final_stage()

        # 5. measure the pieces below the cylinder's bottom edge
        p, body_p = sim.sphere_positions(), sim.body_positions()
        carried = np.zeros(sim.model.body_count, dtype=bool)
        carried[run.sphere_body[p[:, 2] > lifted]] = True
        in_pile = ~carried[run.sphere_body]
        pile_p, pile_r = p[in_pile], radii[in_pile]
        # about the cylinder's axis; pieces off a real bench platform are not part of the pile
        selection = {"z_max": lifted, "r_max": rig.platform_radius, "center": (0.0, 0.0)}
        counts = {
            "clumps": int(sim.model.body_count),
            "clumps_in_pile": int((~carried).sum()),
            "clumps_carried_by_cylinder": int(carried.sum()),
            "clumps_below_platform": int((body_p[:, 2] < 0).sum()),
            "clumps_beyond_platform_radius": int(
                (np.hypot(body_p[:, 0], body_p[:, 1]) > rig.platform_radius).sum()
            ),
        }
        try:
            sil, hm, hm_error, surf = _measure(pile_p, pile_r, fid, selection)
            measure_error = None
        except InputError as exc:
            measure_error = str(exc)

    record = run.record(rig, counts=counts, measure_selection=selection)
    if measure_error is not None:
        run.fail(record, measure_error)
    record.update(
        {
            "angle_deg": sil.angle_deg,
            "sd_deg": sil.sd_deg,
            "sd_of": sil.sd_of,
            "view_angles_deg": [v.angle_deg for v in sil.views],
            "silhouette": sil.to_dict(),
            "heightmap_angle_deg": hm.angle_deg if hm is not None else None,
            "heightmap_sd_deg": hm.sd_deg if hm is not None else None,
            "heightmap": hm.to_dict() if hm is not None else {"error": hm_error},
            "methods_difference_deg": (sil.angle_deg - hm.angle_deg) if hm is not None else None,
            "surface_angle_deg": surf.angle_deg if surf is not None else None,
            "surface": surf.to_dict() if surf is not None else {"error": hm_error},
            "pile_height_m": float(np.max(pile_p[:, 2] + pile_r)),
        }
    )
    run.say(
        f"angle of repose {sil.angle_deg:.2f} +- {sil.sd_deg:.2f} deg (3 views); height map "
        + (f"{hm.angle_deg:.2f} +- {hm.sd_deg:.2f} deg" if hm is not None else f"failed ({hm_error})")
    )
    return run.finish(
        record,
        sil,
        LiftResult,
        view_angles_deg=record["view_angles_deg"],
        clumps_in_pile=counts["clumps_in_pile"],
        pile_height=record["pile_height_m"],
    )


run_for_runner = procedure_runner(run_cylinder_lift, "The cylinder-lifting test")


def _measure(pos: np.ndarray, radii: np.ndarray, fid: Fidelity, selection: dict):
    """Silhouettes (3 views) and, as checks, the height map in sectors and the whole surface in
    one fit; a failed check is reported, not fatal. ``selection``: ``z_max``, ``r_max``, ``center``
    of :func:`warpdem.measure.select_spheres`. Returns ``(sil, hm, hm_error, surface)``."""
    from warpdem.measure import measure_angle_from_spheres, measure_angle_heightmap, measure_angle_surface

    sil = measure_angle_from_spheres(pos, radii, views=3, pixel_size=fid.pixel_size, **selection)
    try:
        hm = measure_angle_heightmap(pos, radii, **selection)
        return sil, hm, None, measure_angle_surface(pos, radii, **selection)
    except InputError as exc:
        return sil, None, str(exc), None


def _clumps_above(sim, height: float) -> int:
    """Clumps whose centre of mass is above ``height`` [m]."""
    return int((sim.body_positions()[:, 2] > height).sum())
