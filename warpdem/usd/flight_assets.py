"""Writers of the free-flight rigs' USD assets from their dataclasses: ``assets/drop_test.usda``
from :class:`~warpdem.procedures.drop_test.DropRig` and ``assets/throw_test.usda`` from
:class:`~warpdem.procedures.throw_test.ThrowRig` (geometry, materials by reference, the lanes
factory, the one ``flight`` stage, the measurement). The asset is the rig: the procedures and
``warpdem simulate`` read these files. Regenerate after changing a dataclass default::

    python -m warpdem.procedures.assets assets

Every number the loader reads back is written from the arithmetic the Python rigs used (a plate's
scale is twice its half extents, the drop's time cap is :meth:`DropRig.time_cap`), so a run of
the file is, bit for bit, the run the Python rig gave (``tests/test_flight_rigs.py``).
"""

from __future__ import annotations

import os
from pathlib import Path

from pxr import Gf, Sdf, UsdGeom, UsdPhysics, Vt

from warpdem.usd.assets import STALK_LENGTHS
from warpdem.usd.export import new_stage, save_stage_atomically
from warpdem.usd.rig_assets import _STALK, _STEEL, _bind, _common, _cube, _stage
from warpdem.usd.stage import apply_api, author

__all__ = ["write_drop_test", "write_throw_test", "SAMPLE_INTERVAL", "DROP_SEED", "THROW_SEED"]

SAMPLE_INTERVAL = 2e-4
"""The flight stages' sampling [s]: the drop's apex misses the true one by at most g (0.1 ms)^2 / 2
= 5e-8 m; a touchdown is found within 2 mm at 10 m/s. Reading the bodies every step cost 60 % of a
drop run."""
DROP_SEED = 11
"""The drop test's factory seed: its stream is ``default_rng([seed, 11])``, as in Python."""
THROW_SEED = 7
"""The throw test's: ``default_rng([seed, 7])``."""


def _lanes_factory(stage, centre, cell: float, seed: int, count: int, spacing: float, doc: str, **values):
    """The lanes factory: a guide Cube ``cell`` wide around lane 0's point ``centre``."""
    c = _cube(stage, "/World/Factory", centre, (0.5 * cell,) * 3, doc, material=None)
    prim = c.GetPrim()
    UsdGeom.Imageable(prim).CreateVisibilityAttr("invisible")
    apply_api(prim, "WarpDemFactoryAPI")
    author(prim, "warpdem:factory:count", int(count))
    author(prim, "warpdem:factory:fill", "lanes")
    author(prim, "warpdem:factory:fidelityCount", "none")
    author(prim, "warpdem:factory:seed", int(seed))
    author(prim, "warpdem:factory:laneSpacing", float(spacing))
    for key, value in values.items():
        author(prim, f"warpdem:factory:{key}", value)
    prim.CreateRelationship("warpdem:factory:templates").SetTargets(
        [Sdf.Path(f"/World/Stalks/Prototypes/stalk_{L * 1e3:g}mm") for L in STALK_LENGTHS]
    )
    author(prim, "warpdem:factory:weights", Vt.FloatArray([0.2] * len(STALK_LENGTHS)))
    _bind(prim, _STALK)
    return prim


def _procedure(stage, name: str, until: str, cap: float, doc: str) -> None:
    UsdGeom.Scope.Define(stage, "/World/Procedure").GetPrim().SetDocumentation(
        "The one stage (WarpDemStageAPI, kind flight)."
    )
    _stage(stage, name, "flight", doc, until=until, cap=float(cap), sampleInterval=float(SAMPLE_INTERVAL))


_DROP_DOC = """Drop test: the restitution of stalk on stalk and on steel from the rebound of dropped pieces.
THE RIG OF warpdem.procedures.run_drop_test: the procedure, the calibration and `warpdem simulate`
read this file (written from warpdem.procedures.drop_test.DropRig by
`python -m warpdem.procedures.assets assets`).

Two plates 20 mm thick with their top faces at z = 0: a stalk plate (CottonStalk, x = -0.25 m: the
stalk-stalk pair, factor x3) and a Q235 steel plate (x = +0.25 m: stalk-steel, x6), each 0.4 m
wide and as long as its lanes. The factory (/World/Factory, fill = "lanes") releases {n} pieces
(the five stalk lengths, 20 % each) at rest, in turn over the two plates (the stalk plate gets the
odd one), {s_mm:g} mm apart along +y over each plate so that no two meet, each with its lowest
point {h_mm:g} mm above its plate, its axis tilted from the vertical by {lo:g}-{hi:g} deg at random
and turned about the vertical at random (warpdem:factory:orientation = "upright"; a hand release is
never exactly level). Random stream: default_rng([seed, 11]).

Procedure (/World/Procedure/drop, kind flight): the pieces fall, strike and rebound for
{cap:.4g} s (the fall plus the rise and fall of an elastic rebound, + 20 %), sampled every 0.2 ms.
Measurement (/World/Measurement, rebound): e_app = sqrt((z_apex - z_touch) / h) of each piece's
centre of mass (z_touch = z_release - h: the piece falls without turning); the responses are
restitution_stalk and restitution_steel, the means over each plate's pieces, with their sd and se.

What a user edits: /World/Factory.warpdem:factory:count, :dropHeight (with
/World/Procedure/drop.warpdem:stage:cap, which does not follow it), :tiltRangeDeg, :laneSpacing
(the plates' length with it), materials.usda. No fidelity preset changes the count
(fidelityCount = "none"); a preset's stalk modulus sets the time step."""


def write_drop_test(
    path: str | os.PathLike, rig, *, materials: str = "./materials.usda", stalks: str = "./stalks.usda"
) -> Path:
    """Write the drop-test rig ``rig`` (a :class:`~warpdem.procedures.drop_test.DropRig`; the
    packaged one is its default, :mod:`warpdem.procedures.assets`) at ``path``; ``materials`` and
    ``stalks``: the referenced layers (beside the file by default, as in ``assets/``)."""
    rig.validate()
    lo, hi = rig.tilt_deg
    cap = rig.time_cap()
    doc = _DROP_DOC.format(
        n=rig.pieces, s_mm=1e3 * rig.lane_spacing, h_mm=1e3 * rig.height, lo=lo, hi=hi, cap=cap
    )
    stage, tmp, path = new_stage(path, doc)
    _common(stage, materials, stalks)
    lanes = (rig.pieces - 1) // 2 + 1
    width = rig.lane_spacing * lanes
    plates = []
    for xp, name, mat in ((-0.25, "stalk_plate", _STALK), (0.25, "steel_plate", _STEEL)):
        plates.append(f"/World/{name}")
        _cube(
            stage,
            plates[-1],
            (xp, 0.5 * width - 0.5 * rig.lane_spacing, -0.01),
            (0.2, 0.5 * width + 0.1, 0.01),
            f"The {name.split('_')[0]} plate, its top face at z = 0, under its row of lanes.",
            material=mat,
        )
    prim = _lanes_factory(
        stage,
        (0.0, 0.0, float(rig.height)),
        rig.lane_spacing,
        DROP_SEED,
        rig.pieces,
        rig.lane_spacing,
        "The release: lanes along +y from this cell's centre (lane 0), in turn over the two plates "
        "(warpdem:factory:targets: x from the plate, the lowest point dropHeight above its top face).",
        dropHeight=float(rig.height),
        orientation="upright",
        tiltRangeDeg=Gf.Vec2d(float(lo), float(hi)),
    )
    prim.CreateRelationship("warpdem:factory:targets").SetTargets([Sdf.Path(p) for p in plates])
    _procedure(stage, "drop", "cap", cap, "Fall, strike, rebound for the time cap; apexes sampled.")
    meas = UsdGeom.Scope.Define(stage, "/World/Measurement").GetPrim()
    apply_api(meas, "WarpDemMeasurementAPI")
    author(meas, "warpdem:measure:instrument", "rebound")
    meas.CreateRelationship("warpdem:measure:walls").SetTargets([Sdf.Path(p) for p in plates])
    author(meas, "warpdem:measure:labels", Vt.TokenArray(["stalk", "steel"]))
    meas.SetDocumentation("The rebound over each plate: restitution_stalk, restitution_steel.")
    return save_stage_atomically(stage, tmp, path)


_THROW_DOC = """Throw test: stalk pieces launched like a thrower's, measured where they first touch down.
THE RIG OF warpdem.procedures.run_throw_test: the procedure, the calibration and `warpdem simulate`
read this file (written from warpdem.procedures.throw_test.ThrowRig by
`python -m warpdem.procedures.assets assets`).

A steel ground plane at z = 0 (/World/ground). The factory (/World/Factory, fill = "lanes") launches
{n} pieces (the five stalk lengths, 20 % each, uniformly random orientations, no spin) from a launch
line {h_mm:g} mm above the ground (their centres of mass), each in its own lane {s_mm:g} mm apart along
+y, along +x at a speed uniform in {v0:g}-{v1:g} m/s and an elevation uniform in {e0:g}-{e1:g} deg.
Random stream: default_rng([seed, 7]). Skin 0.05 m (warpdem:neighborSkin: pieces fly at up to
10 m/s, and a skin of a few cm keeps the contact list from being rebuilt every step).

Procedure (/World/Procedure/flight, kind flight): the pieces fly until every one has touched the
ground (its lowest point at z = 0), at most {cap:g} s, sampled every 0.2 ms.
Measurement (/World/Measurement, touchdown): the touchdown distance x_touch - x_launch of each piece,
its mean throw_distance_m (with sd and se), and the ballistic range in vacuum as a check (a warning
when a piece lands more than 2 % from it with no body-force effect enabled).

What a user edits: /World/Factory.translate (the launch line's height),
.warpdem:factory:speedRange, :elevationRangeDeg, :count, :laneSpacing,
/World/Procedure/flight.warpdem:stage:cap. No fidelity preset changes the count."""


def write_throw_test(
    path: str | os.PathLike, rig, *, materials: str = "./materials.usda", stalks: str = "./stalks.usda"
) -> Path:
    """Write the throw-test rig ``rig`` (a :class:`~warpdem.procedures.throw_test.ThrowRig`; the
    packaged one is its default) at ``path`` (``materials``, ``stalks`` as :func:`write_drop_test`)."""
    rig.validate()
    (v0, v1), (e0, e1) = rig.speed, rig.elevation_deg
    doc = _THROW_DOC.format(
        n=rig.pieces, h_mm=1e3 * rig.height, s_mm=1e3 * rig.lane_spacing, v0=v0, v1=v1, e0=e0, e1=e1,
        cap=rig.time_cap,
    )  # fmt: skip
    stage, tmp, path = new_stage(path, doc)
    _common(stage, materials, stalks)
    author(stage.GetPrimAtPath("/World/PhysicsScene"), "warpdem:neighborSkin", 0.05)
    ground = UsdGeom.Plane.Define(stage, "/World/ground")
    ground.CreateAxisAttr("Z")
    ground.CreateWidthAttr(2.0)
    ground.CreateLengthAttr(20.0)
    UsdPhysics.CollisionAPI.Apply(ground.GetPrim())
    _bind(ground.GetPrim(), _STEEL)
    ground.GetPrim().SetDocumentation("The ground (solid below z = 0); drawn 20 m by 2 m.")
    _lanes_factory(
        stage,
        (0.0, 0.0, float(rig.height)),
        0.06,
        THROW_SEED,
        rig.pieces,
        rig.lane_spacing,
        "The launch line: lane k's piece starts with its centre of mass at this cell's centre + k "
        "laneSpacing along +y.",
        orientation="random",
        speedRange=Gf.Vec2d(float(v0), float(v1)),
        elevationRangeDeg=Gf.Vec2d(float(e0), float(e1)),
    )
    _procedure(stage, "flight", "touchdown", rig.time_cap, "Fly until every piece has touched the ground.")
    meas = UsdGeom.Scope.Define(stage, "/World/Measurement").GetPrim()
    apply_api(meas, "WarpDemMeasurementAPI")
    author(meas, "warpdem:measure:instrument", "touchdown")
    meas.CreateRelationship("warpdem:measure:walls").SetTargets([Sdf.Path("/World/ground")])
    author(meas, "warpdem:measure:vacuumTolerance", 0.02)
    meas.SetDocumentation("Where each piece first touches the ground: throw_distance_m.")
    return save_stage_atomically(stage, tmp, path)
