"""The plate-drawing (plate-pulling, 抽板法) angle-of-repose test: a box of stalks whose front plate
is drawn up; the angle is that of the slope left inside the box.

Rig (``docs/rigs.md`` section 2; the paper gives no dimensions): inner length 250 mm
along the outflow (x), width 150 mm (y), height 250 mm; back and side walls 5 mm steel (the paper's
stalk-steel pair parameters are used for the side windows too); the front plate, 3 mm steel, is
drawn vertically up at 50 mm/s. The box stands on the platform z = 0, an infinite steel plane, so
the run-out floor in front of the box is unlimited. Origin: the inner back-bottom edge, centred in y;
the box's inside is 0 < x < 250 mm, |y| < 75 mm.

Sequence: **fill** (pieces placed without overlap over the whole floor of the box, the walls raised
to the column's height so that no piece leaves, then settled to about 80 mm, ``docs/rigs.md``'s 84 mm),
**trim** (walls cut to 250 mm, settled), **draw** (the front plate rises at 50 mm/s until its bottom
edge is one sphere diameter above every piece under or beside it, or 300 mm, then is held),
**final** (settle), then **measure** the slope of the spheres left inside the box (centre
0 < x < L), with :func:`warpdem.measure.box.measure_box_slope`:

* silhouette: the side view normal to the side walls (where a photo through the window looks),
  rendered like the cylinder's views; the rows below the *cut height* (where the slope passes
  under the drawn plate, if it does not reach the floor inside the box) are cropped, then the
  flank facing the front is fitted between ``lo`` and ``hi`` of the remaining height;
* height map: the upper envelope of the spheres, averaged across the width in three strips
  (leaving one sphere diameter along each side wall), ``h = a + b x`` fitted robustly in each strip
  between ``lo`` and ``hi`` of the slope's height above its cut; the angle is ``atan(-b)``, mean and
  sample sd over the strips.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from warpdem.errors import InputError
from warpdem.measure.box import measure_box_slope
from warpdem.packing import pack_box
from warpdem.procedures.run import (
    ProcedureResult,
    ProcedureRun,
    procedure,
    procedure_runner,
    require_positive,
)
from warpdem.procedures.stages import bed_height
from warpdem.scene import Box, Motion, Plane

__all__ = ["PlateRig", "PlateDrawResult", "run_plate_draw", "run_for_runner", "measure_box_slope"]


@dataclass(frozen=True)
class PlateRig:
    """Dimensions and motion of the plate-drawing box (``docs/rigs.md`` §2 by default)."""

    length: float = 0.250
    """Inner length along the outflow, back wall to front plate [m]."""
    width: float = 0.150
    """Inner width between the side walls [m]."""
    height: float = 0.250
    """Height of the walls and of the plate [m]."""
    wall_thickness: float = 0.005
    """Back and side walls [m]."""
    plate_thickness: float = 0.003
    """Front plate [m]."""
    pull_speed: float = 0.05
    """Drawing speed, vertically up [m/s]."""
    max_pull: float = 0.30
    """Longest draw [m]; the draw ends earlier once the plate is clear of the pieces."""

    def __post_init__(self):
        names = ("length", "width", "height", "wall_thickness", "plate_thickness", "pull_speed", "max_pull")
        require_positive(self, names)

    def to_dict(self) -> dict:
        return asdict(self)

    def walls(self, wall_height: float, plate_motion: Motion | None = None) -> list[Box]:
        """Back wall, the two side walls and the front plate, ``wall_height`` [m] tall."""
        L, W, t, tp, hz = self.length, self.width, self.wall_thickness, self.plate_thickness, wall_height / 2

        def box(half, centre, name, motion=None):
            return Box(
                "steel", position=centre, motion=motion or Motion.still(), name=name, half_extents=half
            )

        return [
            box((t / 2, W / 2 + t, hz), (-t / 2, 0.0, hz), "back_wall"),
            box(((L + t) / 2, t / 2, hz), ((L - t) / 2, W / 2 + t / 2, hz), "side_left"),
            box(((L + t) / 2, t / 2, hz), ((L - t) / 2, -W / 2 - t / 2, hz), "side_right"),
            box((tp / 2, W / 2 + t, hz), (L + tp / 2, 0.0, hz), "front_plate", plate_motion),
        ]


BACK_WALL = 1
"""Wall index of the back wall (0 is the platform; then the side walls, then the plate)."""
PLATE = 4
"""Wall index of the front plate."""


@dataclass
class PlateDrawResult(ProcedureResult):
    """Outcome of one plate-drawing run (one replicate): the angle is the side silhouette's (one
    view: photos through a side window), ``sd_deg`` the sample spread over the height map's strips."""

    clumps_in_box: int = 0
    """Pieces left inside the box."""


@procedure("plate_draw", PlateRig)
def run_plate_draw(run: ProcedureRun, rig: PlateRig, device: str) -> PlateDrawResult:
    """Run the plate-drawing test once and measure the slope left in the box; arguments as
    :func:`~warpdem.procedures.run_cylinder_lift` (the piece count is ``fidelity.plate_clump_count``;
    ``effects`` and ``conditions`` as there)."""
    with run:
        fid = run.fid
        kinds, pos, quat, top = pack_box(
            run.templates, fid.plate_clump_count, rig.length, rig.width, 5e-4, seed=run.seed
        )
        run.add_pieces(kinds, pos, quat)
        run.scene.add_wall(Plane(material="steel", name="platform"))
        fill_height = max(top + 0.05, rig.height)
        for w in rig.walls(fill_height):
            run.scene.add_wall(w)
        sim = run.start(device)
        radii = run.radii
        run.say(
            f"fill: {fid.plate_clump_count} pieces placed over the box, walls raised to "
            f"{fill_height * 1e3:.0f} mm (column top {top * 1e3:.0f} mm); dt {sim.dt * 1e6:.3g} us"
        )

        g = float(np.linalg.norm(run.scene.gravity))
        s_fill = run.settle("fill", fid.fill_cap, min_time=math.sqrt(2 * top / g))
        run.end_stage("fill", s_fill, wall_height_during_fill_m=fill_height, column_top_m=top)

        for k, w in enumerate(rig.walls(rig.height)):
            sim.update_wall(BACK_WALL + k, w)
        above = int((sim.body_positions()[:, 2] > rig.height).sum())
        s_trim = run.settle("trim", fid.swap_cap)
        p = sim.sphere_positions()
        level = bed_height(p, radii, (p[:, 0] > 0) & (p[:, 0] < rig.length))
        run.say(f"trim: walls cut to {rig.height * 1e3:.0f} mm; settled fill {level * 1e3:.0f} mm")
        run.end_stage("trim", s_trim, clumps_above_walls=above, fill_level_m=level)

        # draw until the plate's bottom edge is a sphere diameter above every piece near it
        clearance = 2 * float(radii.max())
        x_plate = rig.length + rig.plate_thickness / 2

        def clear(p: np.ndarray, lifted: float) -> bool:
            near = np.abs(p[:, 0] - x_plate) < rig.plate_thickness / 2 + radii + clearance
            top_near = float(np.max(p[near, 2] + radii[near])) if near.any() else 0.0
            return lifted >= top_near + clearance

        run.move_stage(
            "draw",
            PLATE,
            lambda motion: rig.walls(rig.height, motion)[PLATE - BACK_WALL],
            rig.pull_speed,
            max_distance=rig.max_pull,
            done=clear,
        )
        run.final_stage()

        p, body_p = sim.sphere_positions(), sim.body_positions()
        in_box = (body_p[:, 0] > 0) & (body_p[:, 0] < rig.length) & (np.abs(body_p[:, 1]) < rig.width / 2)
        counts = {
            "clumps": int(sim.model.body_count),
            "clumps_in_box": int(in_box.sum()),
            "clumps_out_of_box": int((~in_box).sum()),
            "clumps_below_platform": int((body_p[:, 2] < 0).sum()),
        }
        keep = in_box[run.sphere_body] & (p[:, 0] < rig.length)
        try:
            slope = measure_box_slope(p[keep], radii[keep], rig, pixel_size=fid.pixel_size)
            measure_error = None
        except InputError as exc:
            measure_error = str(exc)

    record = run.record(rig, counts=counts)
    if measure_error is not None:
        run.fail(record, measure_error)
    sil = slope["silhouette"]
    record.update(
        {
            "angle_deg": sil.angle_deg,
            "sd_deg": slope["heightmap_sd_deg"],
            "sd_of": "heightmap strips",
            "silhouette": sil.to_dict(),
            "heightmap_angle_deg": slope["heightmap_angle_deg"],
            "heightmap_sd_deg": slope["heightmap_sd_deg"],
            "heightmap": slope["heightmap"],
            "methods_difference_deg": sil.angle_deg - slope["heightmap_angle_deg"],
            "window": slope["window"],
        }
    )
    run.say(
        f"slope in the box {sil.angle_deg:.2f} deg (side silhouette); height map "
        f"{slope['heightmap_angle_deg']:.2f} +- {slope['heightmap_sd_deg']:.2f} deg (3 strips)"
    )
    return run.finish(record, sil, PlateDrawResult, clumps_in_box=counts["clumps_in_box"])


run_for_runner = procedure_runner(run_plate_draw, "The plate-drawing test")
