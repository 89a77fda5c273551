"""Generators of the parametric assets in ``assets/`` (installed as :mod:`warpdem.assets`): the
stalk clump templates and the simplified throwing machine (its auger flight and trough are
triangle meshes computed here).

Regenerate after changing a dimension (the test rigs, written from the procedures' dataclasses by
:mod:`warpdem.usd.rig_assets` and :mod:`warpdem.usd.flight_assets`, have their own entry point,
``python -m warpdem.procedures.assets assets``)::

    python -m warpdem.usd.assets stalks assets/stalks.usda [--spacing 0.005]
    python -m warpdem.usd.assets throwing-machine assets/throwing_machine.usda [--auger-diameter 0.25 ...]

Every dimension is a keyword of :func:`write_throwing_machine` (SI units; it lives in
:mod:`warpdem.usd.machine_asset`, with the machine's uniformity measurement among its keywords); the
values used are also recorded in the meshes' ``customData["warpdemGenerator"]`` so the file says how
it was made.
Dimensions: ``docs/rigs.md`` §3.
"""

from __future__ import annotations

import argparse
import inspect
import os
from pathlib import Path

from pxr import Gf, Sdf, UsdGeom, UsdPhysics, Vt

from warpdem.clumps import ClumpTemplate
from warpdem.stalk_constants import STALK_LENGTHS
from warpdem.usd.export import new_stage, save_stage_atomically
from warpdem.usd.stage import apply_api, author

__all__ = [
    "write_stalks",
    "write_throwing_machine",
    "auger_flight_mesh",
    "trough_mesh",
    "housing_mesh",
    "paddle_mesh",
    "hood_mesh",
    "STALK_LENGTHS",
]

_STALK_DOC = """Cotton-stalk clump templates: the five cut lengths of the paper (30, 35, 40, 45, 50 mm, 20 %
each; diameter 10 mm, the measured mean 10.29 mm rounded as in the paper). Each template is a row of
10 mm spheres along x whose outer surfaces sit at +-L/2. Sphere spacing (a documented choice, the
paper does not give it): as close to half-overlapping (5 mm) as the length allows, which keeps the
surface ripple at 13 % of the radius so stalks slide on each other and on walls rather than catch
(warpdem.clumps.ClumpTemplate.stalk). The recipe is kept on each prototype (WarpDemClumpAPI:
length, diameter, spacing; 0 = the default spacing); after editing it, regenerate the spheres with
    python -m warpdem.usd.assets stalks assets/stalks.usda --spacing S
(the loader refuses spheres that disagree with the recipe). Referenced by the rig files as
</Stalks> (a PointInstancer without instances: its prototypes are the templates)."""


def write_stalks(
    path: str | os.PathLike, lengths=STALK_LENGTHS, diameter: float = 0.010, spacing: float | None = None
) -> Path:
    """Write the stalk templates as a PointInstancer ``/Stalks`` with one prototype per length."""
    stage, tmp, path = new_stage(path, _STALK_DOC)
    stage.RemovePrim("/World")
    pi = UsdGeom.PointInstancer.Define(stage, "/Stalks")
    stage.SetDefaultPrim(pi.GetPrim())
    UsdGeom.Scope.Define(stage, "/Stalks/Prototypes")
    protos = []
    for length in lengths:
        tpl = ClumpTemplate.stalk(length, diameter, spacing)
        p = f"/Stalks/Prototypes/{tpl.name}"
        x = UsdGeom.Xform.Define(stage, p)
        prim = x.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        apply_api(prim, "WarpDemClumpAPI")
        author(prim, "warpdem:clump:recipe", "stalk")
        author(prim, "warpdem:clump:length", float(length))
        author(prim, "warpdem:clump:diameter", float(diameter))
        author(prim, "warpdem:clump:spacing", float(spacing or 0.0))
        for k, (c, r) in enumerate(zip(tpl.offsets, tpl.radii)):
            s = UsdGeom.Sphere.Define(stage, f"{p}/s{k}")
            s.CreateRadiusAttr(float(r))
            s.AddTranslateOp().Set(Gf.Vec3d(*map(float, c)))
            s.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.55, 0.42, 0.25)]))
            UsdPhysics.CollisionAPI.Apply(s.GetPrim())
        protos.append(Sdf.Path(p))
    pi.CreatePrototypesRel().SetTargets(protos)
    return save_stage_atomically(stage, tmp, path)


# -- meshes: warpdem.usd.machine_meshes (re-exported: the public names of this module) -----------
from warpdem.usd.machine_meshes import auger_flight_mesh, hood_mesh, housing_mesh  # noqa: E402, I001
from warpdem.usd.machine_meshes import paddle_mesh, trough_mesh  # noqa: E402, I001


# -- the throwing machine: warpdem.usd.machine_asset (re-exported) ---------------------------------
from warpdem.usd.machine_asset import write_throwing_machine  # noqa: E402, I001


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m warpdem.usd.assets", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("stalks")
    s.add_argument("path")
    s.add_argument("--diameter", type=float, default=0.010)
    s.add_argument("--spacing", type=float, default=None)
    sub.add_parser("rigs", help="moved: python -m warpdem.procedures.assets [folder]").add_argument(
        "folder", nargs="?"
    )
    m = sub.add_parser("throwing-machine")
    m.add_argument("path")
    for name, par in inspect.signature(write_throwing_machine).parameters.items():
        if par.kind is par.KEYWORD_ONLY:
            m.add_argument("--" + name.replace("_", "-"), type=type(par.default), default=par.default)
    args = ap.parse_args(argv)
    if args.what == "rigs":  # the test rigs' defaults are the procedures': written from there
        ap.error("the test rigs are written by `python -m warpdem.procedures.assets [folder]` now")
    if args.what == "stalks":
        print(write_stalks(args.path, diameter=args.diameter, spacing=args.spacing))
    else:
        kw = {k: v for k, v in vars(args).items() if k not in ("what", "path")}
        print(write_throwing_machine(args.path, **kw))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
