"""The paper's cylinder-lifting test (section 2.2), run end to end and measured as the paper did.

**The rig is the USD asset** ``assets/cylinder_lift.usda`` (installed as ``warpdem.assets``): the
procedure reads its geometry, factory, stage list and measurement from that file (or from
``scene=``, a user's copy), and runs them through the stage runner of
:mod:`warpdem.procedures.rig`, the one ``warpdem simulate assets/cylinder_lift.usda`` uses. The
file is written from :class:`CylinderRig` (``python -m warpdem.procedures.assets assets``;
``rig=CylinderRig(...)`` runs a changed rig the same way, written
into a temporary folder first); the materials are the procedure's parameters (the paper's
factors, :mod:`warpdem.procedures.stalks`).

Rig (``docs/paper.md``): a Q235 steel tube, inner diameter 120 mm, 240 mm high,
3 mm wall, standing on a steel platform. The platform is the infinite plane z = 0, so no piece can
fall off; pieces farther than 0.3 m from the axis (off a test-bench platform of the LIGGGHTS peer's
size, 0.6 x 0.6 m) are counted and not measured.

Sequence (the asset's ``/World/Procedure``; as the LIGGGHTS peer ``docs/liggghts_peer.md``):

1. **fill**: the pieces are placed without overlap (orientations as
   :func:`~warpdem.packing.clumps_in_cylinder` draws them), in a column inside a *fill tube* of
   the same radius but taller than the 240 mm cylinder (the tube raised to 50 mm above the column:
   500 loosely placed stalks stand about 1.2 m high; settled they overfill 240 mm, ``docs/rigs.md``
   section 1), and fall and settle (rest criterion of :mod:`warpdem.procedures.stages`);
2. **swap**: the tube is cut to 240 mm (same wall, its authored height); pieces with their centre
   of mass above the rim are counted, and the bed settles again, for at most the swap cap (pieces
   above the rim roll off meanwhile; some may still be rolling at the cap, which is recorded, not
   warned);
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

from dataclasses import asdict, dataclass, field

from warpdem.procedures.rig_load import rig_loader
from warpdem.procedures.run import (
    ProcedureResult,
    procedure,
    procedure_runner,
    require_count,
    require_positive,
    require_window,
)

__all__ = ["CylinderRig", "LiftResult", "run_cylinder_lift", "run_for_runner", "ASSET"]

ASSET = "cylinder_lift.usda"
"""The packaged asset (:func:`warpdem.assets.asset_path`) the procedure runs by default."""


@dataclass(frozen=True)
class CylinderRig:
    """Dimensions, fill, stages and measurement of the cylinder-lifting rig (the paper's by
    default): what ``assets/cylinder_lift.usda`` holds (:func:`warpdem.usd.rig_assets.write_cylinder_lift`
    writes it, :meth:`from_description` reads it back)."""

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
    pieces: int = 500
    """Pieces the factory places (the paper's 500; a fidelity preset's other count replaces it)."""
    max_tilt_deg: float = 20.0
    """Placement tilt of the pieces (:func:`~warpdem.packing.clumps_in_cylinder`) [deg]."""
    fill_bottom: float = 5e-4
    """Bottom of the fill column above the platform [m]."""
    fill_margin: float = 0.05
    """The fill tube stands this far above the column's top [m]."""
    fill_cap: float = 3.0
    """Longest settling of the fill [s]."""
    swap_cap: float = 1.0
    """Longest settling after the swap [s]."""
    final_cap: float = 3.0
    """Longest settling of the pile after the lift [s]."""
    views: int = 3
    """Side silhouettes of the measurement (the paper's three photos)."""
    pixel_size: float = 5e-4
    """Pixel size of the rendered silhouettes [m/px]."""
    window: tuple = (0.2, 0.8)
    """Fit window, fractions of the pile's height."""

    def __post_init__(self):
        names = ("radius", "height", "thickness", "lift_speed", "max_lift", "platform_radius")
        require_positive(self, names + ("fill_bottom", "fill_cap", "swap_cap", "final_cap", "pixel_size"))
        require_count(self, ("pieces", "views"))
        require_window(self)

    def to_dict(self) -> dict:
        """The fields, JSON-ready (a run's record ``rig``)."""
        out = asdict(self)
        out["window"] = list(self.window)
        return out

    @classmethod
    def from_description(cls, desc) -> CylinderRig:
        """The rig a loaded asset describes (a :class:`~warpdem.usd.StageDescription` of a file
        laid out as :func:`~warpdem.usd.rig_assets.write_cylinder_lift` writes it): the measured
        tube, the lift stage, the caps, the factory. ValueError when it has another form."""
        m = desc.measurement
        tube = desc.walls[m.walls[0]]
        by_kind = {s.kind: s for s in desc.stages}
        lift, fill, swap = by_kind["move"], by_kind["fill"], by_kind["swap"]
        (f,) = desc.factories
        return cls(
            radius=float(tube.radius),
            height=float(tube.height),
            thickness=float(tube.thickness),
            lift_speed=lift.velocity[2],
            max_lift=lift.max_distance,
            stop_when_clear=lift.until == "clear",
            platform_radius=m.platform_radius,
            pieces=f.count,
            max_tilt_deg=f.max_tilt_deg,
            fill_bottom=float(f.position[2] - f.half_extents[2]),
            fill_margin=fill.wall_margin,
            fill_cap=fill.cap,
            swap_cap=swap.cap,
            final_cap=by_kind["final"].cap,
            views=m.views,
            pixel_size=m.pixel_size,
            window=(m.lo, m.hi),
        )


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


_load = rig_loader(ASSET, CylinderRig, "write_cylinder_lift")


@procedure("cylinder_lift", CylinderRig, load_rig=_load)
def run_cylinder_lift(run, rig, device: str) -> LiftResult:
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
    ``conditions`` of the run's ``params``, so part of its cache key. ``scene``: the rig's USD file
    (None: the packaged ``assets/cylinder_lift.usda``; through :func:`run_for_runner` the key
    ``scene`` as :func:`~warpdem.procedures.rig.scene_param` gives it, so its content is part of the
    key); ``rig``: a :class:`CylinderRig` instead (written as USD, then run the same way).
    """
    from warpdem.procedures.rig import run_rig

    return run_rig(
        run,
        rig,
        device,
        LiftResult,
        view_angles_deg=lambda r: r["view_angles_deg"],
        clumps_in_pile=lambda r: r["counts"]["clumps_in_pile"],
        pile_height=lambda r: r["pile_height_m"],
    )


run_for_runner = procedure_runner(run_cylinder_lift, "The cylinder-lifting test")
