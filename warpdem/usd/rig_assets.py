"""Writers of the angle-test rigs' USD assets from their dataclasses: ``assets/cylinder_lift.usda``
from :class:`~warpdem.procedures.CylinderRig`, ``assets/plate_draw.usda`` from
:class:`~warpdem.procedures.PlateRig` (geometry, factory, the stage list, the measurement); the
free-flight rigs (``drop_test.usda``, ``throw_test.usda``) are :mod:`warpdem.usd.flight_assets`'s.
The asset is the rig: the procedures and ``warpdem simulate`` read these files.

Regenerate after changing a dataclass default::

    python -m warpdem.procedures.assets assets

Every number the loader reads back (walls, factory region, stages, measurement) is written from the
same arithmetic the dataclass's geometry uses (a box's scale is twice its half extents), so a run
of the file is, bit for bit, a run of the dataclass (``tests/test_usd_rig.py``).
"""

from __future__ import annotations

import os
from pathlib import Path

from pxr import Gf, Sdf, UsdGeom, UsdPhysics, UsdShade, Vt

from warpdem.fidelity import RIG_DEFAULTS
from warpdem.usd.assets import STALK_LENGTHS
from warpdem.usd.export import new_stage, save_stage_atomically
from warpdem.usd.stage import apply_api, author

__all__ = ["write_cylinder_lift", "write_plate_draw"]

_STEEL, _STALK = "/World/Materials/Q235", "/World/Materials/CottonStalk"


def _bind(prim, material: str) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim)
    prim.CreateRelationship("material:binding:physics").SetTargets([Sdf.Path(material)])


def _common(stage, materials: str, stalks: str) -> None:
    """PhysicsScene (gravity, rolling model, pairs as authored, the rest criterion), materials and
    the stalk templates by reference."""
    sp = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    sp.CreateGravityDirectionAttr(Gf.Vec3f(0, 0, -1))
    sp.CreateGravityMagnitudeAttr(9.81)
    prim = sp.GetPrim()
    apply_api(prim, "WarpDemSceneAPI")
    apply_api(prim, "WarpDemProcedureAPI")
    author(prim, "warpdem:rollingModel", "standard")
    author(prim, "warpdem:pairCombineMode", "none")
    author(prim, "warpdem:seed", 0)
    author(prim, "warpdem:procedure:restEnergyRatio", float(RIG_DEFAULTS["settle_ke_ratio"]))
    author(prim, "warpdem:procedure:restChecks", int(RIG_DEFAULTS["settle_checks"]))
    author(prim, "warpdem:procedure:checkInterval", float(RIG_DEFAULTS["check_interval"]))
    mats = stage.DefinePrim("/World/Materials", "Scope")
    mats.GetReferences().AddReference(materials, "/Materials")
    st = stage.DefinePrim("/World/Stalks", "PointInstancer")
    st.GetReferences().AddReference(stalks, "/Stalks")
    st.SetDocumentation("The clump templates (no instances): the factory draws from their prototypes.")


def _platform(stage, doc: str, size: float = 0.6) -> None:
    p = UsdGeom.Plane.Define(stage, "/World/platform")
    p.CreateAxisAttr("Z")
    p.CreateWidthAttr(size)
    p.CreateLengthAttr(size)
    UsdPhysics.CollisionAPI.Apply(p.GetPrim())
    _bind(p.GetPrim(), _STEEL)
    p.GetPrim().SetDocumentation(doc)


def _cube(stage, path: str, centre, half, doc: str, material: str | None = _STEEL):
    """A Cube of size 1 at ``centre`` scaled to twice ``half`` (a collider of ``material``, or a
    guide region when ``material`` is None)."""
    c = UsdGeom.Cube.Define(stage, path)
    c.CreateSizeAttr(1.0)
    c.AddTranslateOp().Set(Gf.Vec3d(*map(float, centre)))
    c.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*(2.0 * float(h) for h in half)))
    prim = c.GetPrim()
    prim.SetDocumentation(doc)
    if material is not None:
        UsdPhysics.CollisionAPI.Apply(prim)
        _bind(prim, material)
    else:
        c.CreatePurposeAttr("guide")
    return c


def _factory(stage, prim, count: int, tilt: float, which: str, doc: str) -> None:
    apply_api(prim, "WarpDemFactoryAPI")
    author(prim, "warpdem:factory:count", int(count))
    author(prim, "warpdem:factory:fill", "column")
    author(prim, "warpdem:factory:fidelityCount", which)
    author(prim, "warpdem:factory:maxTiltDeg", float(tilt))
    author(prim, "warpdem:factory:seed", 0)
    prim.CreateRelationship("warpdem:factory:templates").SetTargets(
        [Sdf.Path(f"/World/Stalks/Prototypes/stalk_{L * 1e3:g}mm") for L in STALK_LENGTHS]
    )
    author(prim, "warpdem:factory:weights", Vt.FloatArray([0.2] * len(STALK_LENGTHS)))
    _bind(prim, _STALK)
    UsdGeom.Imageable(prim).CreateVisibilityAttr("invisible")
    prim.SetDocumentation(doc)


def _stage(stage, name: str, kind: str, doc: str, walls=(), **values) -> None:
    prim = UsdGeom.Scope.Define(stage, f"/World/Procedure/{name}").GetPrim()
    apply_api(prim, "WarpDemStageAPI")
    author(prim, "warpdem:stage:kind", kind)
    if walls:
        prim.CreateRelationship("warpdem:stage:walls").SetTargets([Sdf.Path(w) for w in walls])
    for key, value in values.items():
        author(prim, f"warpdem:stage:{key}", value)
    prim.SetDocumentation(doc)


_CYLINDER_DOC = """Cylinder-lifting angle-of-repose test (the paper's section 2.2).
THE RIG OF warpdem.procedures.run_cylinder_lift: the procedure, the calibration and
`warpdem simulate` read this file (written from warpdem.procedures.CylinderRig by
`python -m warpdem.procedures.assets assets`).

A Q235 steel tube of inner diameter {d_mm:g} mm, {h_mm:g} mm high (wall {t_mm:g} mm: an assumption, the
paper gives none), stands on a steel platform (the plane z = 0). The factory fills it with {n} cotton-
stalk pieces (10 mm diameter, 30/35/40/45/50 mm, 20 % each: stalks.usda) placed at random without
overlap in a column of the tube's radius standing {z0_mm:g} mm above the platform, as tall as the
pieces need (warpdem:factory:fill = "column": 500 loose pieces stand about 1.2 m high; settled they
fill the tube to the brim or past it, docs/rigs.md section 1).

Procedure (/World/Procedure, WarpDemStageAPI, in order):
  fill   the tube stands {margin_mm:g} mm above the column (a fill tube), the pieces fall and settle
         until at rest (kinetic energy per piece below 1e-5 m g d at 5 checks in a row, one every
         0.01 s: /World/PhysicsScene warpdem:procedure:*), at most {fill_cap:g} s;
  swap   the tube is cut back to its {h_mm:g} mm (the fill tube swapped for the test cylinder); the
         bed settles, at most {swap_cap:g} s (pieces above the rim may still roll off then);
  lift   the cylinder rises at {v_mm:g} mm/s until it is clear of the pile (its bottom edge one sphere
         diameter above every piece beside it, none inside it), at most {lift_mm:g} mm;
  final  the pile settles, at most {final_cap:g} s.
Measurement (/World/Measurement, WarpDemMeasurementAPI): the angle of repose from {views} side
silhouettes about the tube's axis ({px_mm:g} mm pixels, fit between {lo:g} and {hi:g} of the pile's
height), of the pieces below the tube's bottom edge within {r_mm:g} mm of its axis (a bench platform);
the height map and the whole-surface fit as checks.

What a user edits (attribute -> meaning):
  /World/cylinder.radius, .height, .warpdem:wall:thickness     tube inner radius, height, wall [m]
  /World/Factory.radius (= the tube's), .warpdem:factory:count   the fill column, pieces
  /World/Stalks prototypes (stalks.usda) or the factory's templates   the pieces
  /World/Procedure/lift.warpdem:stage:velocity, :maxDistance    lift velocity [m/s], longest lift [m]
  /World/Procedure/*.warpdem:stage:cap                          settling caps [s]
  /World/Measurement.warpdem:measure:*                          views, pixel size, window, platform
  materials.usda                                                stalk and steel parameters and pairs
From the command line: warpdem simulate assets/cylinder_lift.usda --fidelity smoke
--set cylinder.radius=0.05 --set Factory.radius=0.05 --set lift.velocity=0,0,0.1.
A fidelity preset replaces the piece count where it is not the paper's 500 and the caps where it
sets them (warpdem.fidelity); the procedure takes its materials from its parameters."""


def write_cylinder_lift(
    path: str | os.PathLike, rig, *, materials: str = "./materials.usda", stalks: str = "./stalks.usda"
) -> Path:
    """Write the cylinder-lifting rig ``rig`` (a :class:`~warpdem.procedures.CylinderRig`; the
    paper's is its default, :mod:`warpdem.procedures.assets`) as a USD stage at ``path``;
    ``materials`` and ``stalks``: the referenced layers (beside the file by default, as in
    ``assets/``)."""
    lo, hi = rig.window
    doc = _CYLINDER_DOC.format(
        d_mm=2e3 * rig.radius, h_mm=1e3 * rig.height, t_mm=1e3 * rig.thickness, n=rig.pieces,
        z0_mm=1e3 * rig.fill_bottom, margin_mm=1e3 * rig.fill_margin, fill_cap=rig.fill_cap,
        swap_cap=rig.swap_cap, v_mm=1e3 * rig.lift_speed, lift_mm=1e3 * rig.max_lift,
        final_cap=rig.final_cap, views=rig.views, px_mm=1e3 * rig.pixel_size, lo=lo, hi=hi,
        r_mm=1e3 * rig.platform_radius,
    )  # fmt: skip
    stage, tmp, path = new_stage(path, doc)
    _common(stage, materials, stalks)
    _platform(stage, "The test bench platform (solid below z = 0); drawn 0.6 m square.")
    tube = UsdGeom.Cylinder.Define(stage, "/World/cylinder")
    tube.CreateAxisAttr("Z")
    tube.CreateRadiusAttr(float(rig.radius))
    tube.CreateHeightAttr(float(rig.height))
    tube.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.5 * rig.height))
    tp = tube.GetPrim()
    UsdPhysics.CollisionAPI.Apply(tp)
    _bind(tp, _STEEL)
    apply_api(tp, "WarpDemWallAPI")
    author(tp, "warpdem:wall:thickness", float(rig.thickness))
    tp.SetDocumentation(
        "The test cylinder (a tube, its bottom rim on the platform); the fill raises it, the swap cuts "
        "it back, the lift moves it."
    )
    region = UsdGeom.Cylinder.Define(stage, "/World/Factory")
    region.CreateAxisAttr("Z")
    region.CreateRadiusAttr(float(rig.radius))
    region.CreateHeightAttr(2.0 * rig.fill_bottom)
    region.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 2.0 * rig.fill_bottom))
    region.CreatePurposeAttr("guide")
    _factory(
        stage,
        region.GetPrim(),
        rig.pieces,
        rig.max_tilt_deg,
        "clumpCount",
        "The fill: a column of the tube's radius standing on this disc's bottom face "
        f"({rig.fill_bottom * 1e3:g} mm "
        "above the platform), as tall as the pieces need.",
    )
    UsdGeom.Scope.Define(stage, "/World/Procedure").GetPrim().SetDocumentation(
        "The stages, in order (WarpDemStageAPI)."
    )
    cyl = ["/World/cylinder"]
    _stage(stage, "fill", "fill", "Fill tube raised above the column; settle until at rest.", cyl,
           wallMargin=float(rig.fill_margin), cap=float(rig.fill_cap))  # fmt: skip
    _stage(stage, "swap", "swap", "The tube cut back to its height; settle (a cap is expected).", cyl,
           cap=float(rig.swap_cap), warnAtCap=False)  # fmt: skip
    _stage(stage, "lift", "move", "Lift until clear of the pile, at most maxDistance.", cyl,
           velocity=Gf.Vec3d(0.0, 0.0, float(rig.lift_speed)), maxDistance=float(rig.max_lift),
           until="clear" if rig.stop_when_clear else "distance",
           frameInterval=float(RIG_DEFAULTS["frame_interval"]))  # fmt: skip
    _stage(stage, "final", "final", "The pile settles; then the measurement.", cap=float(rig.final_cap))
    meas = UsdGeom.Scope.Define(stage, "/World/Measurement").GetPrim()
    apply_api(meas, "WarpDemMeasurementAPI")
    author(meas, "warpdem:measure:instrument", "pileSilhouettes")
    meas.CreateRelationship("warpdem:measure:walls").SetTargets([Sdf.Path(cyl[0])])
    author(meas, "warpdem:measure:views", int(rig.views))
    author(meas, "warpdem:measure:pixelSize", float(rig.pixel_size))
    author(meas, "warpdem:measure:lo", float(lo))
    author(meas, "warpdem:measure:hi", float(hi))
    author(meas, "warpdem:measure:platformRadius", float(rig.platform_radius))
    author(meas, "warpdem:measure:sectors", 8)
    meas.SetDocumentation(
        "The paper's photos: side silhouettes about the tube's axis; height map as a check."
    )
    return save_stage_atomically(stage, tmp, path)


_PLATE_DOC = """Plate-drawing (plate-pulling, 抽板法) angle-of-repose test (the paper's Fig. 7, Tables 12-13).
THE RIG OF warpdem.procedures.run_plate_draw: the procedure, the calibration and `warpdem simulate`
read this file (written from warpdem.procedures.PlateRig by
`python -m warpdem.procedures.assets assets`).

The paper gives no dimensions; these follow docs/rigs.md section 2 (variant (a)): a box of inner
length {L_mm:g} mm (x, the outflow), width {W_mm:g} mm (y) and height {H_mm:g} mm on the steel platform
z = 0 (the run-out floor in front of the box is unlimited). Origin: the inner back-bottom edge,
centred in y (the inside: 0 < x < {L_mm:g} mm, |y| < {hw_mm:g} mm, /World/BoxInside). Back wall and side
walls {t_mm:g} mm Q235 (the side walls stand for the PMMA photo windows and use the stalk-steel pair);
the front plate {tp_mm:g} mm Q235 in vertical guides.

Procedure (/World/Procedure, in order):
  fill   {n} pieces (the five stalk lengths) placed without overlap over the whole floor of the
         box in a column as tall as they need, the walls raised {margin_mm:g} mm above it; settle until
         at rest, at most {fill_cap:g} s;
  trim   the walls cut back to {H_mm:g} mm; settle, at most {trim_cap:g} s;
  draw   the front plate rises at {v_mm:g} mm/s until its bottom edge is one sphere diameter above
         every piece within a diameter of it, at most {pull_mm:g} mm, then is held;
  final  settle, at most {final_cap:g} s.
Measurement (/World/BoxInside, WarpDemMeasurementAPI boxSlope): the slope of the spheres left
inside the box, seen normal to a side wall ({px_mm:g} mm pixels, window {lo:g}-{hi:g} of the slope's
height above its cut), and the height map in {strips} strips (warpdem.measure.box).

What a user edits: the walls' xformOp:translate / xformOp:scale with /World/BoxInside and the
factory's footprint to match (the box), /World/Procedure/draw.warpdem:stage:velocity, :maxDistance,
/World/Factory.warpdem:factory:count (about 900 pieces fill to 150 mm), the stages' caps,
materials.usda. A fidelity preset's plate count replaces the count where it is not the paper's 500."""


def write_plate_draw(
    path: str | os.PathLike, rig, *, materials: str = "./materials.usda", stalks: str = "./stalks.usda"
) -> Path:
    """Write the plate-drawing rig ``rig`` (a :class:`~warpdem.procedures.PlateRig`;
    ``docs/rigs.md``'s is its default) as a USD stage at ``path`` (``materials``, ``stalks`` as
    :func:`write_cylinder_lift`)."""
    lo, hi = rig.window
    doc = _PLATE_DOC.format(
        L_mm=1e3 * rig.length, W_mm=1e3 * rig.width, H_mm=1e3 * rig.height, hw_mm=0.5e3 * rig.width,
        t_mm=1e3 * rig.wall_thickness, tp_mm=1e3 * rig.plate_thickness, n=rig.pieces,
        margin_mm=1e3 * rig.fill_margin, fill_cap=rig.fill_cap, trim_cap=rig.trim_cap,
        v_mm=1e3 * rig.pull_speed, pull_mm=1e3 * rig.max_pull, final_cap=rig.final_cap,
        px_mm=1e3 * rig.pixel_size, lo=lo, hi=hi, strips=rig.strips,
    )  # fmt: skip
    stage, tmp, path = new_stage(path, doc)
    _common(stage, materials, stalks)
    _platform(stage, "Floor of the box and the run-out beyond the front plate (solid below z = 0).", 1.0)
    docs = {
        "back_wall": "Back wall, inner face at x = 0.",
        "side_left": "Side wall (a photo window) at +y, from the back wall to the plate's outer face.",
        "side_right": "Side wall at -y.",
        "front_plate": "The drawn plate: the fill raises it, the trim cuts it back, the draw lifts it.",
    }
    paths = []
    for w in rig.walls(rig.height):
        paths.append(f"/World/{w.name}")
        _cube(stage, paths[-1], w.position, w.half_extents, docs[w.name])
    L, W, H = rig.length, rig.width, rig.height
    region = _cube(
        stage,
        "/World/Factory",
        (0.5 * L, 0.0, 2.0 * rig.fill_bottom),
        (0.5 * L, 0.5 * W, rig.fill_bottom),
        "The fill: a column over the box's floor on this plate's bottom face, as tall as the pieces need.",
        material=None,
    )
    _factory(
        stage,
        region.GetPrim(),
        rig.pieces,
        rig.max_tilt_deg,
        "plateClumpCount",
        region.GetPrim().GetDocumentation(),
    )
    UsdGeom.Scope.Define(stage, "/World/Procedure").GetPrim().SetDocumentation(
        "The stages, in order (WarpDemStageAPI)."
    )
    _stage(stage, "fill", "fill", "Walls raised above the column; settle until at rest.", paths,
           wallMargin=float(rig.fill_margin), cap=float(rig.fill_cap))  # fmt: skip
    _stage(
        stage, "trim", "trim", "Walls cut back to the box's height; settle.", paths, cap=float(rig.trim_cap)
    )
    _stage(stage, "draw", "move", "The front plate drawn up until clear of the pieces, at most maxDistance.",
           [paths[-1]], velocity=Gf.Vec3d(0.0, 0.0, float(rig.pull_speed)), maxDistance=float(rig.max_pull),
           until="clear", frameInterval=float(RIG_DEFAULTS["frame_interval"]))  # fmt: skip
    _stage(stage, "final", "final", "Settle; then the measurement.", cap=float(rig.final_cap))
    inside = _cube(
        stage,
        "/World/BoxInside",
        (0.5 * L, 0.0, 0.5 * H),
        (0.5 * L, 0.5 * W, 0.5 * H),
        "The inside of the box, where the slope is measured (WarpDemMeasurementAPI).",
        material=None,
    )
    mp = inside.GetPrim()
    UsdGeom.Imageable(mp).CreateVisibilityAttr("invisible")
    apply_api(mp, "WarpDemMeasurementAPI")
    author(mp, "warpdem:measure:instrument", "boxSlope")
    author(mp, "warpdem:measure:views", 1)
    author(mp, "warpdem:measure:pixelSize", float(rig.pixel_size))
    author(mp, "warpdem:measure:lo", float(lo))
    author(mp, "warpdem:measure:hi", float(hi))
    author(mp, "warpdem:measure:strips", int(rig.strips))
    return save_stage_atomically(stage, tmp, path)
