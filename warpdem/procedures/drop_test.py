"""The drop test: stalk pieces dropped end-on onto a stalk plate and a steel plate, measured by how
high they rebound.

The classic bench test of a restitution coefficient (a piece released from rest above a plate,
its rebound filmed; e.g. the stalk-stalk and stalk-steel coefficients of cotton-stalk, maize-stalk
and straw DEM papers), with the rebound measured on the piece's centre of mass:

    e_app = sqrt((z_apex - z_touch) / (z_release - z_touch)),

z_release the centre of mass at release, z_touch where it is when the piece first touches the plate
(exact: the piece falls without turning, so z_touch = z_release - gap, gap the height of its lowest
point above the plate), z_apex the highest point of the centre of mass after that touch. For a
sphere (or a rod landing exactly flat) under Hertz-Mindlin with EDEM's damping, e_app is the pair's
restitution coefficient e whatever the drop height; a tilted rod lands on one end, turns, and
rebounds lower. The responses are the means of e_app over the pieces on each plate:
``restitution_stalk`` (on a stalk plate: the stalk-stalk pair, factor x3) and
``restitution_steel`` (on the steel plate: stalk-steel, factor x6), with their sample sd.

Default rig: 40 pieces (the five lengths, 20 % each), half over each plate, in lanes 0.12 m apart
so that no two meet; released from rest with their lowest point 0.1 m above the plate, turned about
the vertical at random and their axis tilted by 0-5 deg from the vertical (a hand release is never
exactly aligned). Every number is in ``result.json`` with the fidelity (the stalk's shear modulus
sets the time step: e_app does not depend on it, the test checks this).

**The rig is the USD asset** ``assets/drop_test.usda`` (installed as ``warpdem.assets``): the two
plates, the materials (by reference), the lanes factory (``fill = "lanes"``: the release), the one
``flight`` stage (a free run for :meth:`DropRig.time_cap`, sampled every 0.2 ms) and the
``rebound`` measurement. The procedure reads it (or ``scene=``, a user's copy; ``rig=DropRig(...)``
is written as USD into a temporary folder first) and runs it through the stage runner of
:mod:`warpdem.procedures.rig` (:mod:`warpdem.procedures.rig_flight`), the one ``warpdem simulate
assets/drop_test.usda`` uses; the materials are the procedure's parameters (the paper's factors).
The file is written from :class:`DropRig` (``python -m warpdem.procedures.assets assets``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from warpdem.errors import InputError
from warpdem.procedures.rig_flight_measure import GRAVITY
from warpdem.procedures.rig_load import rig_loader
from warpdem.procedures.run import procedure, procedure_runner

__all__ = ["DropRig", "DropResult", "run_drop_test", "run_for_runner", "PLATES", "ASSET"]

PLATES = ("stalk", "steel")
"""The plates' labels (``warpdem:measure:labels``), in lane order: the responses are
``restitution_<plate>``."""
ASSET = "drop_test.usda"
"""The packaged asset (:func:`warpdem.assets.asset_path`) the procedure runs by default."""


@dataclass(frozen=True)
class DropRig:
    """The release: piece count, drop height, tilt, lanes: what ``assets/drop_test.usda`` holds
    (:func:`warpdem.usd.flight_assets.write_drop_test` writes it, :meth:`from_description` reads it
    back)."""

    pieces: int = 40
    """Pieces dropped [-], split evenly over the two plates (the stalk plate gets the odd one)."""
    height: float = 0.1
    """Fall of each piece's lowest point to the plate [m]."""
    tilt_deg: tuple[float, float] = (0.0, 5.0)
    """Tilt of the piece's axis from the vertical, uniform in [lo, hi] [deg] (90 = flat)."""
    lane_spacing: float = 0.12
    """Distance between neighbouring pieces over a plate [m] (> the longest piece)."""

    def validate(self) -> None:
        def bad(field, value, allowed):
            return InputError(f"DropRig.{field} = {value!r} is not allowed: {allowed}")

        if isinstance(self.pieces, bool) or not isinstance(self.pieces, int) or not 2 <= self.pieces <= 10000:
            raise bad("pieces", self.pieces, "expected an integer in [2, 10000] (at least one per plate)")
        if not (math.isfinite(self.height) and 0.01 <= self.height <= 2.0):
            raise bad("height", self.height, "expected 0.01-2 m")
        lo, hi = self.tilt_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= 90.0):
            raise bad("tilt_deg", self.tilt_deg, "expected 0 <= lo <= hi <= 90 deg")
        if not (math.isfinite(self.lane_spacing) and self.lane_spacing >= 0.06):
            raise bad("lane_spacing", self.lane_spacing, "expected >= 0.06 m (longer than a 50 mm piece)")

    def to_dict(self) -> dict:
        return asdict(self)

    def time_cap(self) -> float:
        """Simulated time [s]: the fall plus the rise and fall of an elastic rebound, plus 20 %."""
        t_fall = math.sqrt(2.0 * self.height / GRAVITY)
        return 1.2 * 3.0 * t_fall

    @classmethod
    def from_description(cls, desc) -> DropRig:
        """The rig a loaded asset describes (a :class:`~warpdem.usd.StageDescription` of a file
        laid out as :func:`~warpdem.usd.flight_assets.write_drop_test` writes it: one lanes factory
        over the two plates, upright). ValueError when it has another form."""
        (f,) = desc.factories
        lanes = f.lanes
        if lanes is None or len(lanes.targets) != 2 or lanes.orientation != "upright" or lanes.launched:
            raise ValueError("not a drop-test rig")
        return cls(
            pieces=f.count,
            height=lanes.drop_height,
            tilt_deg=tuple(lanes.tilt_range),
            lane_spacing=lanes.spacing,
        )


@dataclass
class DropResult:
    """One drop test: the mean apparent restitution on each plate."""

    restitution_stalk: float
    restitution_steel: float
    record: dict
    run_dir: Path | None = None

    def to_dict(self) -> dict:
        return self.record


_load = rig_loader(ASSET, DropRig, "warpdem.usd.flight_assets:write_drop_test")


@procedure("drop_test", DropRig, fidelity="smoke", load_rig=_load)
def run_drop_test(run, rig, device: str) -> DropResult:
    """Run the drop test once; arguments as :func:`~warpdem.procedures.run_cylinder_lift`
    (``fidelity.clump_count`` is not used: the rig's ``pieces`` are; ``scene``: the rig's USD file,
    None for the packaged ``assets/drop_test.usda``; ``rig``: a :class:`DropRig` instead). The
    record (``result.json``): per piece its plate, tilt, release, touch and apex heights and
    ``e_app``; ``restitution_stalk`` and ``restitution_steel`` with their ``_sd`` and ``_se``; the
    picture ``drop.png``."""
    from warpdem.procedures.rig import run_rig

    result = run_rig(run, rig, device)
    record = result.record
    return DropResult(
        restitution_stalk=record["restitution_stalk"],
        restitution_steel=record["restitution_steel"],
        record=record,
        run_dir=run.out,
    )


run_for_runner = procedure_runner(run_drop_test, "The drop test")
