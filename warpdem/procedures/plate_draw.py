"""The plate-drawing (plate-pulling, 抽板法) angle-of-repose test: a box of stalks whose front plate
is drawn up; the angle is that of the slope left inside the box.

**The rig is the USD asset** ``assets/plate_draw.usda`` (installed as ``warpdem.assets``), written
from :class:`PlateRig` (``python -m warpdem.procedures.assets assets``) and run
through the stage runner of :mod:`warpdem.procedures.rig`, as ``warpdem simulate
assets/plate_draw.usda`` runs it; ``scene=`` runs a user's copy, ``rig=PlateRig(...)`` a changed
dataclass. The materials are the procedure's parameters (the paper's factors).

Rig (``docs/rigs.md`` section 2; the paper gives no dimensions): inner length 250 mm
along the outflow (x), width 150 mm (y), height 250 mm; back and side walls 5 mm steel (the paper's
stalk-steel pair parameters are used for the side windows too); the front plate, 3 mm steel, is
drawn vertically up at 50 mm/s. The box stands on the platform z = 0, an infinite steel plane, so
the run-out floor in front of the box is unlimited. Origin: the inner back-bottom edge, centred in y;
the box's inside is 0 < x < 250 mm, |y| < 75 mm (the asset's ``/World/BoxInside``, where the
slope is measured).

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

from dataclasses import asdict, dataclass

from warpdem.measure.box import measure_box_slope
from warpdem.procedures.rig_load import rig_loader
from warpdem.procedures.run import (
    ProcedureResult,
    procedure,
    procedure_runner,
    require_count,
    require_positive,
    require_window,
)
from warpdem.scene import Box, Motion

__all__ = ["PlateRig", "PlateDrawResult", "run_plate_draw", "run_for_runner", "measure_box_slope", "ASSET"]

ASSET = "plate_draw.usda"
"""The packaged asset the procedure runs by default."""


@dataclass(frozen=True)
class PlateRig:
    """Dimensions, fill, stages and measurement of the plate-drawing box (``docs/rigs.md`` §2 by
    default): what ``assets/plate_draw.usda`` holds (:func:`warpdem.usd.rig_assets.write_plate_draw`
    writes it, :meth:`from_description` reads it back)."""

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
    pieces: int = 500
    """Pieces the factory places (a fidelity preset's other plate count replaces it)."""
    max_tilt_deg: float = 20.0
    """Placement tilt of the pieces [deg]."""
    fill_bottom: float = 5e-4
    """Bottom of the fill column above the floor [m]."""
    fill_margin: float = 0.05
    """The raised walls stand this far above the column's top during the fill [m]."""
    fill_cap: float = 3.0
    """Longest settling of the fill [s]."""
    trim_cap: float = 1.0
    """Longest settling after the walls are trimmed to ``height`` [s]."""
    final_cap: float = 3.0
    """Longest settling after the draw [s]."""
    pixel_size: float = 5e-4
    """Pixel size of the side silhouette [m/px]."""
    window: tuple = (0.2, 0.8)
    """Fit window, fractions of the slope's height above its cut."""
    strips: int = 3
    """Strips of the height-map estimate across the width."""

    def __post_init__(self):
        names = ("length", "width", "height", "wall_thickness", "plate_thickness", "pull_speed", "max_pull")
        require_positive(self, names + ("fill_bottom", "fill_cap", "trim_cap", "final_cap", "pixel_size"))
        require_count(self, ("pieces", "strips"))
        require_window(self)

    def to_dict(self) -> dict:
        """The fields, JSON-ready (a run's record ``rig``: ``warpdem measure angle --method box``
        reads its ``length`` and ``width``)."""
        out = asdict(self)
        out["window"] = list(self.window)
        return out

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

    @classmethod
    def from_description(cls, desc) -> PlateRig:
        """The rig a loaded asset describes (laid out as
        :func:`~warpdem.usd.rig_assets.write_plate_draw` writes it): the measured inside, the back
        and side walls and the drawn plate (the draw stage's wall), the caps, the factory."""
        m = desc.measurement
        by_kind = {s.kind: s for s in desc.stages}
        draw, fill, trim = by_kind["move"], by_kind["fill"], by_kind["trim"]
        plate = desc.walls[draw.walls[0]]
        back = desc.walls[fill.walls[0]]
        (f,) = desc.factories
        return cls(
            length=2 * m.region_half[0],
            width=2 * m.region_half[1],
            height=2 * m.region_half[2],
            wall_thickness=float(2 * back.half_extents[0]),
            plate_thickness=float(2 * plate.half_extents[0]),
            pull_speed=draw.velocity[2],
            max_pull=draw.max_distance,
            pieces=f.count,
            max_tilt_deg=f.max_tilt_deg,
            fill_bottom=float(f.position[2] - f.half_extents[2]),
            fill_margin=fill.wall_margin,
            fill_cap=fill.cap,
            trim_cap=trim.cap,
            final_cap=by_kind["final"].cap,
            pixel_size=m.pixel_size,
            window=(m.lo, m.hi),
            strips=m.strips,
        )


@dataclass
class PlateDrawResult(ProcedureResult):
    """Outcome of one plate-drawing run (one replicate): the angle is the side silhouette's (one
    view: photos through a side window), ``sd_deg`` the sample spread over the height map's strips."""

    clumps_in_box: int = 0
    """Pieces left inside the box."""


_load = rig_loader(ASSET, PlateRig, "write_plate_draw")


@procedure("plate_draw", PlateRig, load_rig=_load)
def run_plate_draw(run, rig, device: str) -> PlateDrawResult:
    """Run the plate-drawing test once and measure the slope left in the box; arguments as
    :func:`~warpdem.procedures.run_cylinder_lift` (the piece count is ``fidelity.plate_clump_count``
    where it is not the paper's 500, else the rig's; ``effects``, ``conditions``, ``scene`` and
    ``rig`` as there)."""
    from warpdem.procedures.rig import run_rig

    return run_rig(run, rig, device, PlateDrawResult, clumps_in_box=lambda r: r["counts"]["clumps_in_box"])


run_for_runner = procedure_runner(run_plate_draw, "The plate-drawing test")
