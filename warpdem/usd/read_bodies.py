"""Clump templates and bodies from a stage: the prototypes of ``PointInstancer`` prims (an Xform
with ``Sphere`` children; ``WarpDemClumpAPI`` records a stalk recipe) and the instancers'
instances, for :func:`warpdem.usd.load_stage`."""

from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdPhysics

from warpdem.clumps import ClumpTemplate
from warpdem.usd.description import StageDescription
from warpdem.usd.stage import (
    StageReader,
)

__all__ = ["read_template", "read_instancers"]


def _local_transform(rd: StageReader, prim, root) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = rd.world(prim) * rd.world(root).GetInverse()
    return rd.decompose(prim, m)


def read_template(rd: StageReader, proto) -> ClumpTemplate:
    name = proto.GetName()
    offsets, radii = [], []
    for d in Usd.PrimRange(proto):
        if d == proto:
            continue
        if d.IsA(UsdGeom.Sphere):
            p, _, s = _local_transform(rd, d, proto)
            if not np.allclose(s, s[0], rtol=1e-9):
                raise rd.fail(d, "xformOp:scale", s.tolist(), "a clump sphere must be scaled uniformly")
            r = rd.number(d, "radius", lo=0, lo_open=True, unit="m")
            offsets.append(p)
            radii.append(r * s[0])
        elif d.IsA(UsdGeom.Gprim) and d.HasAPI(UsdPhysics.CollisionAPI):
            raise rd.fail(d, None, f"<{d.GetTypeName()}>", "clump templates are made of Spheres only")
    recipe = str(rd.get(proto, "warpdem:clump:recipe"))
    if recipe == "stalk":
        length = rd.number(proto, "warpdem:clump:length", lo=0, lo_open=True, unit="m")
        diameter = rd.number(proto, "warpdem:clump:diameter", lo=0, lo_open=True, unit="m")
        spacing = rd.number(proto, "warpdem:clump:spacing", lo=0, unit="m") or None
        gen = rd.scene_call(
            proto,
            {
                "length": "warpdem:clump:length",
                "diameter": "warpdem:clump:diameter",
                "spacing": "warpdem:clump:spacing",
            },
            ClumpTemplate.stalk,
            length,
            diameter,
            spacing,
            name=name,
        )
        if not offsets:
            return gen
        o = np.asarray(offsets)
        order = np.lexsort(o.T[::-1])
        g_order = np.lexsort(gen.offsets.T[::-1])
        if len(o) != gen.n_spheres or not (
            np.allclose(o[order], gen.offsets[g_order], atol=1e-9)
            and np.allclose(np.asarray(radii)[order], gen.radii, atol=1e-9)
        ):
            raise rd.fail(
                proto,
                "warpdem:clump:spacing",
                spacing or 0.0,
                f"the {len(o)} Sphere children disagree with the stalk recipe (length {length:g}, "
                f"diameter {diameter:g}: {gen.n_spheres} spheres); regenerate the spheres "
                "(python -m warpdem.usd.assets stalks FILE --spacing S) or fix the recipe",
            )
    elif recipe != "spheres":
        raise rd.fail(proto, "warpdem:clump:recipe", recipe, 'must be "spheres" or "stalk"')
    if not offsets:
        raise rd.fail(
            proto,
            None,
            "<no spheres>",
            'a clump template needs Sphere children (or warpdem:clump:recipe = "stalk")',
        )
    return rd.scene_call(
        proto, {"offsets": "xformOp:translate", "radii": "radius"}, ClumpTemplate, name, offsets, radii
    )


def read_instancers(rd: StageReader, desc: StageDescription, mats: dict[str, str]) -> list[str]:
    """Templates from every PointInstancer's prototypes, bodies from their instances; returns the
    prototype root paths."""
    roots: list[str] = []
    cols = {
        k: [] for k in ("template", "position", "orientation", "velocity", "angular_velocity", "material")
    }
    for prim in rd.stage.Traverse():
        if not prim.IsA(UsdGeom.PointInstancer) or any(
            Sdf.Path(r) in prim.GetPath().GetPrefixes() for r in roots
        ):
            continue
        protos = rd.targets(prim, "prototypes")
        index = []
        for proto in protos:
            path = str(proto.GetPath())
            if path not in desc.template_paths:
                desc.templates.append(read_template(rd, proto))
                desc.template_paths.append(path)
                roots.append(path)
            index.append(desc.template_paths.index(path))
        pos = rd.get(prim, "positions", default=None)
        n = 0 if pos is None else len(pos)
        if n == 0:
            continue
        pos = np.asarray(pos, dtype=np.float64).reshape(n, 3)
        ids = rd.get(prim, "protoIndices", required=True)
        ids = np.asarray(ids, dtype=np.int64)
        if ids.shape != (n,) or np.any(ids < 0) or np.any(ids >= len(protos)):
            raise rd.fail(
                prim, "protoIndices", ids.tolist()[:8], f"must hold {n} indices in [0, {len(protos)})"
            )
        q = rd.get(prim, "orientationsf", default=None)
        if q is None or len(q) == 0:
            q = rd.get(prim, "orientations", default=None)
        quat = (
            np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
            if q is None or len(q) == 0
            else np.asarray(q, dtype=np.float64)
        )
        vel = rd.get(prim, "velocities", default=None)
        vel = np.zeros((n, 3)) if vel is None or len(vel) == 0 else np.asarray(vel, dtype=np.float64)
        om = rd.get(prim, "angularVelocities", default=None)
        om = np.zeros((n, 3)) if om is None or len(om) == 0 else np.radians(np.asarray(om, dtype=np.float64))
        for a, arr, w in (("orientations", quat, 4), ("velocities", vel, 3), ("angularVelocities", om, 3)):
            if arr.shape != (n, w):
                raise rd.fail(prim, a, f"<{len(arr)} values>", f"must hold one value per instance ({n})")
        keep = np.ones(n, bool)
        inactive = rd.get(prim, "inactiveIds", default=None)
        if inactive is not None and len(inactive):
            all_ids = rd.get(prim, "ids", default=None)
            all_ids = np.arange(n) if all_ids is None or len(all_ids) == 0 else np.asarray(all_ids)
            keep &= ~np.isin(all_ids, np.asarray(inactive))
        t, qw, s = rd.decompose(prim, rd.world(prim), "PointInstancer transform")
        if not np.allclose(s, 1.0, rtol=1e-9):
            raise rd.fail(
                prim, "xformOp:scale", s.tolist(), "a PointInstancer holding bodies must not be scaled"
            )
        from scipy.spatial.transform import Rotation

        rw = Rotation.from_quat(qw)
        mat = rd.material_of(prim, required=False)
        if mat is None:
            found = {
                str(m.GetPath()) for m in (rd.material_of(p, required=False) for p in protos) if m is not None
            }
            if len(found) != 1:
                raise rd.fail(
                    prim,
                    "material:binding:physics",
                    "<missing>" if not found else sorted(found),
                    "bind one physics material to the PointInstancer (or the same one to all its prototypes)",
                )
            mat_name = mats[found.pop()]
        else:
            mat_name = mats[str(mat.GetPath())]
        cols["template"].append(np.asarray(index)[ids][keep])
        cols["position"].append(rw.apply(pos)[keep] + t)
        cols["orientation"].append((rw * Rotation.from_quat(quat)).as_quat()[keep])
        cols["velocity"].append(rw.apply(vel)[keep])
        cols["angular_velocity"].append(rw.apply(om)[keep])
        cols["material"].extend([mat_name] * int(keep.sum()))
    for k, v in cols.items():
        if k == "material":
            desc.bodies[k] = list(v)
        else:
            width = {"template": 0, "orientation": 4}.get(k, 3)
            empty = np.zeros((0,) if width == 0 else (0, width))
            desc.bodies[k] = np.concatenate(v) if v else empty
    return roots
