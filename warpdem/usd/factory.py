"""Particle factories: the description read from USD (``WarpDemFactoryAPI``, :func:`read_factories`)
and the placement (:func:`place_factory`).

A factory is a Cube (box region) or a Cylinder (cylinder region, axis vertical) that has no
collision API. It creates ``count`` clumps, or as many as ``mass`` [kg] needs, drawn from its
templates with the given number fractions, at random positions and orientations inside the region
without overlaps (random sequential addition), all at once at t = 0. Cylinder regions use
:func:`warpdem.packing.clumps_in_cylinder`; box regions use :func:`clumps_in_box` below (the same
acceptance rule, with a NumPy cell hash). A timed release (``rate`` > 0) is described here but the
engine cannot add bodies during a run yet, so :func:`warpdem.usd.load_scene` refuses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pxr import UsdGeom, UsdPhysics
from scipy.spatial.transform import Rotation

from warpdem.clumps import ClumpTemplate, mass_properties
from warpdem.errors import SceneError
from warpdem.packing import clumps_in_cylinder
from warpdem.usd.stage import AXES, has_api

__all__ = ["FactoryDescription", "read_factories", "place_factory", "clumps_in_box", "factory_count"]


@dataclass(frozen=True)
class FactoryDescription:
    """What a ``WarpDemFactoryAPI`` prim says, in SI units and world coordinates."""

    path: str
    """Prim path of the factory."""
    region: str
    """"box" or "cylinder"."""
    position: tuple
    """Centre of the region [m] (world)."""
    orientation: tuple
    """Orientation of the region (x, y, z, w); a cylinder region's axis is world z."""
    half_extents: tuple
    """Box: half extents [m] in the region frame; cylinder: (radius, radius, height / 2)."""
    count: int
    """Clumps to create; 0 = derive from ``mass``."""
    mass: float
    """Target total mass [kg] when ``count`` is 0."""
    templates: tuple
    """Scene template indices to draw from."""
    weights: tuple
    """Number fraction of each template (sums to 1)."""
    seed: int
    """The factory's own seed (combined with the scene seed)."""
    rate: float
    """Mass rate [kg/s]; 0 = all at once."""
    start_time: float
    """Creation time [s]."""
    velocity: tuple
    """Initial velocity [m/s] (world)."""
    max_tilt_deg: float
    """90 = uniformly random orientations; less = template x axis at most this far from horizontal."""
    max_attempts: int
    """Placements tried per clump."""
    material: str
    """Material name of the clumps."""


def factory_count(desc: FactoryDescription, templates: list[ClumpTemplate], density: float) -> int:
    """Clumps the factory creates: ``count``, or ceil(mass / mean clump mass of the mix)."""
    if desc.count > 0:
        return int(desc.count)
    masses = np.array([mass_properties(templates[t], density).mass for t in desc.templates])
    mean = float(np.dot(np.asarray(desc.weights), masses))
    return max(1, math.ceil(desc.mass / mean - 1e-9))


def _seed(scene_seed: int, factory_seed: int) -> int:
    return int(
        np.random.SeedSequence([int(scene_seed) & 0xFFFFFFFF, int(factory_seed) & 0xFFFFFFFF]).generate_state(
            1
        )[0]
    )


def _rotations(rng, n: int, max_tilt_deg: float) -> Rotation:
    if max_tilt_deg >= 90.0:
        return Rotation.random(n, random_state=rng)
    tilt = np.radians(max_tilt_deg) * (2 * rng.random(n) - 1)
    return Rotation.from_euler(
        "zyx", np.stack([2 * np.pi * rng.random(n), tilt, 2 * np.pi * rng.random(n)], axis=1)
    )


def clumps_in_box(
    templates: list[ClumpTemplate],
    count: int,
    half_extents,
    seed: int = 0,
    weights=None,
    max_attempts: int = 400,
    max_tilt_deg: float = 90.0,
):
    """``count`` clumps fully inside the box |x_i| <= h_i (region frame) without overlaps.

    Returns (template index (N,), positions (N, 3), orientations (N, 4) x y z w) in the region
    frame. Raises SceneError when the box cannot take them."""
    rng = np.random.default_rng(seed)
    h = np.asarray(half_extents, dtype=np.float64)
    w = np.full(len(templates), 1.0 / len(templates)) if weights is None else np.asarray(weights, float)
    choice = rng.choice(len(templates), size=count, p=w / w.sum())
    cell = 2.0 * max(float(t.radii.max()) for t in templates)
    extents = [float(np.max(np.linalg.norm(t.offsets, axis=1) + t.radii)) for t in templates]
    table: dict[tuple, list[int]] = {}
    centres: list[np.ndarray] = []
    radii: list[float] = []
    pos = np.zeros((count, 3))
    quat = np.zeros((count, 4))
    for k in range(count):
        tpl, ext = templates[choice[k]], extents[choice[k]]
        room = h - ext
        if np.any(room < 0):
            raise SceneError("factory.half_extents", h.tolist(), f"must exceed the clump extent {ext:g} m")
        for _ in range(max_attempts):
            p = rng.uniform(-room, room)
            rot = _rotations(rng, 1, max_tilt_deg)[0]
            c = p + rot.apply(np.array(tpl.offsets))
            if np.any(np.abs(c) + tpl.radii[:, None] > h + 1e-12):
                continue
            keys = np.floor(c / cell).astype(int)
            near = [
                m
                for key in map(tuple, keys)
                for d in np.ndindex(3, 3, 3)
                for m in table.get((key[0] + d[0] - 1, key[1] + d[1] - 1, key[2] + d[2] - 1), ())
            ]
            if near:
                idx = np.unique(near)
                other = np.asarray(centres)[idx]
                gap = np.linalg.norm(c[:, None, :] - other[None], axis=2)
                if np.any(gap < tpl.radii[:, None] + np.asarray(radii)[idx][None]):
                    continue
            for ci, ri, key in zip(c, tpl.radii, map(tuple, keys)):
                table.setdefault(key, []).append(len(centres))
                centres.append(ci)
                radii.append(float(ri))
            pos[k], quat[k] = p, rot.as_quat()
            break
        else:
            raise SceneError(
                "factory.count",
                count,
                f"only {k} clumps fit in the box of half extents {h.tolist()} m; enlarge it",
            )
    return choice, pos, quat


def place_factory(
    desc: FactoryDescription, templates: list[ClumpTemplate], density: float, scene_seed: int = 0
) -> dict[str, np.ndarray]:
    """Positions, orientations, velocities and template indices of the factory's clumps (world).

    ``templates`` are the scene's templates (``desc.templates`` index them); ``density`` [kg/m^3]
    is the clump material's (for a mass target). Deterministic in (scene_seed, desc.seed)."""
    n = factory_count(desc, templates, density)
    local = [templates[t] for t in desc.templates]
    seed = _seed(scene_seed, desc.seed)
    if desc.region == "cylinder":
        r, _, hz = desc.half_extents
        kinds, pos, quat = clumps_in_cylinder(
            local,
            n,
            r,
            -hz,
            hz,
            seed=seed,
            weights=desc.weights,
            max_attempts=desc.max_attempts,
            max_tilt_deg=desc.max_tilt_deg,
        )
    else:
        kinds, pos, quat = clumps_in_box(
            local,
            n,
            desc.half_extents,
            seed=seed,
            weights=desc.weights,
            max_attempts=desc.max_attempts,
            max_tilt_deg=desc.max_tilt_deg,
        )
    frame = Rotation.from_quat(desc.orientation)
    return {
        "template": np.asarray(desc.templates)[kinds],
        "position": frame.apply(pos) + np.asarray(desc.position),
        "orientation": (frame * Rotation.from_quat(quat)).as_quat(),
        "velocity": np.tile(np.asarray(desc.velocity, dtype=np.float64), (n, 1)),
    }


# -- reading the description from USD ---------------------------------------------------------------
def read_factories(rd, template_paths: list[str], mats: dict[str, str]) -> tuple[list, list[str]]:
    """The :class:`FactoryDescription` of every ``WarpDemFactoryAPI`` prim of ``rd``'s stage
    (a :class:`warpdem.usd.stage.StageReader`), and notes; ``template_paths`` are the prototype
    paths in scene-template order, ``mats`` maps material prim paths to names."""
    found, notes = [], []
    for prim in rd.stage.Traverse():
        if not (has_api(prim, "WarpDemFactoryAPI") or prim.GetPropertiesInNamespace("warpdem:factory")):
            continue
        p, q, s = rd.decompose(prim, rd.world(prim), "factory region transform")
        if prim.IsA(UsdGeom.Cube):
            region, half = "box", 0.5 * rd.number(prim, "size", lo=0, lo_open=True, unit="m") * s
        elif prim.IsA(UsdGeom.Cylinder):
            ax = str(rd.get(prim, "axis"))
            world_axis = Rotation.from_quat(q).apply(AXES[ax])
            if abs(world_axis[2]) < 1 - 1e-9:
                raise rd.fail(prim, "axis", ax, "a cylinder factory region must be vertical (world z)")
            k = "XYZ".index(ax)
            radial = [s[i] for i in range(3) if i != k]
            r = rd.number(prim, "radius", lo=0, lo_open=True, unit="m") * radial[0]
            h = rd.number(prim, "height", lo=0, lo_open=True, unit="m") * s[k]
            region, half, q = "cylinder", np.array([r, r, 0.5 * h]), np.array([0.0, 0.0, 0.0, 1.0])
        else:
            raise rd.fail(
                prim, None, f"<{prim.GetTypeName()}>", "a factory region must be a Cube or a Cylinder"
            )
        paths = rd.targets_in(prim, "warpdem:factory:templates", template_paths, "PointInstancer prototypes")
        tpl = [template_paths.index(p) for p in paths]
        if not tpl:
            raise rd.fail(
                prim, "warpdem:factory:templates", "<none>", "must target at least one clump template"
            )
        w = np.asarray(rd.get(prim, "warpdem:factory:weights"), dtype=np.float64).ravel()
        if w.size == 0:
            w = np.full(len(tpl), 1.0 / len(tpl))
        if w.size != len(tpl) or np.any(w < 0) or w.sum() <= 0:
            raise rd.fail(
                prim, "warpdem:factory:weights", w.tolist(), f"must be {len(tpl)} numbers >= 0, not all 0"
            )
        count = int(rd.get(prim, "warpdem:factory:count"))
        mass = rd.number(prim, "warpdem:factory:mass", lo=0, unit="kg")
        if count < 0 or (count == 0 and mass <= 0):
            raise rd.fail(
                prim, "warpdem:factory:count", count, "must be > 0, or 0 with warpdem:factory:mass > 0 kg"
            )
        mat = mats[str(rd.material_of(prim).GetPath())]
        found.append(
            FactoryDescription(
                path=str(prim.GetPath()),
                region=region,
                position=tuple(p),
                orientation=tuple(q),
                half_extents=tuple(float(x) for x in half),
                count=count,
                mass=mass,
                templates=tuple(tpl),
                weights=tuple(float(x) for x in w / w.sum()),
                seed=int(rd.get(prim, "warpdem:factory:seed")),
                rate=rd.number(prim, "warpdem:factory:rate", lo=0, unit="kg/s"),
                start_time=rd.number(prim, "warpdem:factory:startTime", lo=0, unit="s"),
                velocity=tuple(rd.vector(prim, "warpdem:factory:velocity")),
                max_tilt_deg=rd.number(prim, "warpdem:factory:maxTiltDeg", lo=0, hi=90, unit="deg"),
                max_attempts=int(rd.number(prim, "warpdem:factory:maxAttempts", lo=1)),
                material=mat,
            )
        )
        if any(
            UsdGeom.Xformable(a).TransformMightBeTimeVarying() or a.HasAPI(UsdPhysics.RigidBodyAPI)
            for a in _ancestors(prim)
        ):
            notes.append(
                f"{prim.GetPath()}: the factory region sits under a moving prim; clumps are placed in "
                "the region at t = 0 and do not inherit its motion (give warpdem:factory:velocity)"
            )
    return found, notes


def _ancestors(prim):
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        if UsdGeom.Xformable(p):
            yield p
        p = p.GetParent()
