"""The throw test: stalk pieces launched like a thrower's, measured where they first touch down.

A test of the flight alone (no machine, no sliding on the ground): ``pieces`` stalk pieces (the
five lengths, 20 % each, random orientations, no spin) leave a launch line ``height`` above a
ground plane, each in its own lane across the throw (``lane_spacing`` apart, so they do not meet),
with a speed drawn uniformly from ``speed`` and an elevation from ``elevation_deg``, straight along
+x. The run ends when every piece has touched the ground; the response is the **touchdown
distance** x_touch - x_launch [m] of each piece, and its mean over the pieces
(``throw_distance_m``), with the sample sd and the standard error of that mean.

Physics: gravity and whatever the scene's effects add (the baseline has none; ``air_drag`` is the
catalogue's quadratic drag, F = -1/2 rho_air C_d A |v| v). In vacuum the touchdown distance is the
ballistic range x = v cos(e) t, t = (v sin(e) + sqrt(v^2 sin^2(e) + 2 g h')) / g, with h' the
height of the piece's lowest point above the ground at launch: the test checks this (the
``vacuum_distance_m`` it records) and warns when a piece ends more than 2 % away from it without
any body-force effect enabled. Contact parameters (frictions, restitution) do not act until
touchdown, so this test separates effects of the flight (drag, density with drag) from those of
the piles.

Default rig: 60 pieces, 0.6 m (the throwing machine's axis height, ``rigs.md`` §3), 8-10 m/s and
5-15 deg (a piece leaving a 250 mm auger at 1000 r/min between 0.6 and 0.75 of the tip speed,
13.1 m/s), lanes 0.25 m apart. Everything is recorded in ``result.json`` with the fidelity (the
stalk's shear modulus sets the time step; the flight itself does not depend on it).

**The rig is the USD asset** ``assets/throw_test.usda`` (installed as ``warpdem.assets``): the
ground plane, the materials (by reference), the lanes factory (``fill = "lanes"``: the launch line,
speeds, elevations, random orientations), the one ``flight`` stage (until every piece has touched
down, at most ``time_cap``, sampled every 0.2 ms) and the ``touchdown`` measurement. The procedure
reads it (or ``scene=``; ``rig=ThrowRig(...)`` is written as USD first) and runs it through the
stage runner of :mod:`warpdem.procedures.rig` (:mod:`warpdem.procedures.rig_flight`), the one
``warpdem simulate assets/throw_test.usda`` uses. The file is written from :class:`ThrowRig`
(``python -m warpdem.procedures.assets assets``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from warpdem.errors import InputError
from warpdem.procedures.rig_flight_measure import GRAVITY, vacuum_range  # noqa: F401 (also read from here)
from warpdem.procedures.rig_load import rig_loader
from warpdem.procedures.run import procedure, procedure_runner

__all__ = ["ThrowRig", "ThrowResult", "run_throw_test", "run_for_runner", "vacuum_range", "ASSET"]

ASSET = "throw_test.usda"
"""The packaged asset (:func:`warpdem.assets.asset_path`) the procedure runs by default."""


@dataclass(frozen=True)
class ThrowRig:
    """The launch: piece count, height, speed and elevation ranges, lanes: what
    ``assets/throw_test.usda`` holds (:func:`warpdem.usd.flight_assets.write_throw_test` writes it,
    :meth:`from_description` reads it back)."""

    pieces: int = 60
    """Pieces launched [-]."""
    height: float = 0.6
    """Height of the launch line (the pieces' centres of mass) above the ground [m]."""
    speed: tuple[float, float] = (8.0, 10.0)
    """Launch speed, uniform in [lo, hi] [m/s]."""
    elevation_deg: tuple[float, float] = (5.0, 15.0)
    """Launch elevation above the horizontal, uniform in [lo, hi] [deg]."""
    lane_spacing: float = 0.25
    """Distance between the pieces' lanes across the throw [m] (> the longest piece)."""
    time_cap: float = 3.0
    """Simulated time after which pieces still in the air are reported as not landed [s]."""

    def validate(self) -> None:
        def bad(field, value, allowed):
            return InputError(f"ThrowRig.{field} = {value!r} is not allowed: {allowed}")

        if not isinstance(self.pieces, int) or not 1 <= self.pieces <= 10000:
            raise bad("pieces", self.pieces, "expected an integer in [1, 10000]")
        if not (math.isfinite(self.height) and 0.05 <= self.height <= 10.0):
            raise bad("height", self.height, "expected 0.05-10 m")
        lo, hi = self.speed
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi <= 50.0):
            raise bad("speed", self.speed, "expected 0 < lo <= hi <= 50 m/s")
        lo, hi = self.elevation_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and -45.0 <= lo <= hi <= 80.0):
            raise bad("elevation_deg", self.elevation_deg, "expected -45 <= lo <= hi <= 80 deg")
        if not (math.isfinite(self.lane_spacing) and self.lane_spacing >= 0.06):
            raise bad("lane_spacing", self.lane_spacing, "expected >= 0.06 m (longer than a 50 mm piece)")
        if not (math.isfinite(self.time_cap) and 0.0 < self.time_cap <= 30.0):
            raise bad("time_cap", self.time_cap, "expected 0-30 s")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_description(cls, desc) -> ThrowRig:
        """The rig a loaded asset describes (laid out as
        :func:`~warpdem.usd.flight_assets.write_throw_test` writes it: one launched lanes factory
        without targets, random orientations). ValueError when it has another form."""
        (f,) = desc.factories
        (stage,) = desc.stages
        lanes = f.lanes
        if lanes is None or lanes.targets or lanes.orientation != "random" or not lanes.launched:
            raise ValueError("not a throw-test rig")
        return cls(
            pieces=f.count,
            height=float(f.position[2]),
            speed=tuple(lanes.speed_range),
            elevation_deg=tuple(lanes.elevation_range),
            lane_spacing=lanes.spacing,
            time_cap=stage.cap,
        )


@dataclass
class ThrowResult:
    """One throw test: the mean touchdown distance and what it was measured on."""

    throw_distance_m: float
    throw_distance_sd_m: float
    landed: int
    record: dict
    run_dir: Path | None = None

    def to_dict(self) -> dict:
        return self.record


_load = rig_loader(ASSET, ThrowRig, "warpdem.usd.flight_assets:write_throw_test")


@procedure("throw_test", ThrowRig, fidelity="smoke", load_rig=_load)
def run_throw_test(run, rig, device: str) -> ThrowResult:
    """Run the throw test once; arguments as :func:`~warpdem.procedures.run_cylinder_lift`
    (``fidelity.clump_count`` is not used: the rig's ``pieces`` are; ``scene``: the rig's USD file,
    None for the packaged ``assets/throw_test.usda``; ``rig``: a :class:`ThrowRig` instead). The
    record (``result.json``): per piece its launch, touchdown point and time and ballistic range;
    ``throw_distance_m`` with its ``_sd_m`` and ``_se_m``; the warnings of pieces still in the air
    and of landings off the ballistic range; the picture ``throw.png``. A run in which no piece
    landed fails (InputError; its ``result.json`` holds the error)."""
    from warpdem.procedures.rig import run_rig

    record = run_rig(run, rig, device).record
    return ThrowResult(
        throw_distance_m=record["throw_distance_m"],
        throw_distance_sd_m=record["throw_distance_sd_m"],
        landed=record["landed"],
        record=record,
        run_dir=run.out,
    )


run_for_runner = procedure_runner(run_throw_test, "The throw test")
