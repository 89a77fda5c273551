"""Loading a test rig for the stage runner (:mod:`warpdem.procedures.rig`): the description of a
rig's USD file (cached per content), its ``scene`` parameter ``[path, digest]``, its stopping
rules, and :class:`LoadedRig`, the description with the builder of its scene: the procedures'
(:func:`paper_rig`: the paper's materials) or the file's own (:func:`usd_rig`)."""

from __future__ import annotations

import copy
import functools
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from warpdem.errors import InputError, SceneError
from warpdem.fidelity import stage_cap
from warpdem.scene import Scene

__all__ = [
    "LoadedRig",
    "load_description",
    "scene_param",
    "checked_scene",
    "rig_rules",
    "paper_rig",
    "usd_rig",
    "load_paper_rig",
    "write_temporary_rig",
    "particle_materials",
    "setting_overrides",
    "check_settings",
]


# --- the description --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _cached(path: str, digest: str, overrides: tuple):
    from warpdem.usd import load_stage

    return load_stage(path, list(overrides))


def load_description(path, overrides=()):
    """``(description, digest)`` of the rig at ``path`` with ``overrides`` (``PRIM.ATTR=VALUE``):
    :func:`warpdem.usd.load_stage` once per content (:func:`warpdem.usd.rig.scene_digest`) and
    overrides in a process, a fresh copy each call. InputError when the stage has no stage list."""
    from warpdem.usd.rig import scene_digest

    path = Path(path).resolve()
    if not path.is_file():
        raise InputError(f"{path}: no such USD file")
    digest = scene_digest(path)
    desc = copy.deepcopy(_cached(str(path), digest, tuple(overrides)))
    if not desc.is_rig:
        raise InputError(
            f"{path}: no stage list (no prim with WarpDemStageAPI): not a test rig; "
            "warpdem simulate runs such a stage as its PhysicsScene says"
        )
    return desc, digest


def scene_param(path) -> list[str]:
    """``[absolute path, digest]`` of a rig file: the ``scene`` parameter of a run of a procedure on
    a USD rig (its content, with the layers it references, in the run's cache key)."""
    from warpdem.usd.rig import scene_digest

    path = Path(path).resolve()
    return [str(path), scene_digest(path)]


def checked_scene(value) -> Path:
    """The rig file of a run's ``scene`` parameter (a path, or ``[path, digest]`` whose digest must
    still be the file's: a rig edited since its runs were specified is refused, not silently run)."""
    from warpdem.usd.rig import scene_digest

    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise InputError(f"scene = {value!r}: expected a path or [path, digest]")
        path, digest = Path(value[0]), str(value[1])
        now = scene_digest(path)
        if now != digest:
            raise InputError(
                f"scene = {path}: its content changed since the run was specified (digest {now[:12]}, "
                f"the run's {digest[:12]}): specify the run again"
            )
        return path
    return Path(value)


def rig_rules(desc) -> dict:
    """The rig's stopping rules as :class:`Fidelity` fields (what a preset's ``None`` fields take,
    :meth:`Fidelity.resolved`): the first fill's, swap/trim's and final's caps, the PhysicsScene's
    rest criterion, the first move's frame interval, the measurement's pixel size."""
    out = {
        "settle_ke_ratio": desc.procedure.rest_energy_ratio,
        "settle_checks": desc.procedure.rest_checks,
        "check_interval": desc.procedure.check_interval,
    }
    for key, kinds in (("fill_cap", ("fill",)), ("swap_cap", ("swap", "trim")), ("final_cap", ("final",))):
        caps = [s.cap for s in desc.stages if s.kind in kinds]
        if caps:
            out[key] = caps[0]
    moves = [s.frame_interval for s in desc.stages if s.kind == "move"]
    if moves:
        out["frame_interval"] = moves[0]
    if desc.measurement is not None:
        out["pixel_size"] = desc.measurement.pixel_size
    return out


COUNT_FIELDS = {"clumpCount": "clump_count", "plateClumpCount": "plate_clump_count"}
"""``warpdem:factory:fidelityCount`` -> the :class:`~warpdem.fidelity.Fidelity` field of
its piece count (``"none"``: a lanes factory whose count no preset changes)."""


@dataclass
class LoadedRig:
    """A rig ready to run: its description, where it came from, how its scene is built."""

    description: object
    """The :class:`~warpdem.usd.StageDescription` (with its stages and measurement)."""
    path: Path | None
    """The USD file (None for a rig written from a dataclass into a temporary folder)."""
    digest: str
    """:func:`warpdem.usd.rig.scene_digest` of the file."""
    materials: dict
    """The rig's material names -> the scene's (the procedure route maps them onto stalk/steel)."""
    scene_builder: object
    """``builder(params, *, shear_modulus, seed, rayleigh_fraction, max_overlap_fraction)`` ->
    ``(scene, template indices)``, for :class:`~warpdem.procedures.run.ProcedureRun`."""
    rules: dict
    """:func:`rig_rules` of the description."""
    dims: object = None
    """The rig's dataclass read back from the file (:class:`~warpdem.procedures.CylinderRig`,
    :class:`~warpdem.procedures.PlateRig`, :class:`~warpdem.procedures.drop_test.DropRig`,
    :class:`~warpdem.procedures.throw_test.ThrowRig`), or None when the rig has another form."""
    user_counts: set = field(default_factory=set)
    """Factory paths whose count a ``--set`` gives (a preset leaves them alone)."""
    user_caps: set = field(default_factory=set)
    """Stage paths whose cap a ``--set`` gives (a preset leaves them alone)."""

    def cap(self, preset, stage) -> float:
        """The cap [s] of ``stage`` under ``preset``: the stage's where a ``--set`` gives it, else
        :func:`~warpdem.fidelity.stage_cap`."""
        return stage.cap if stage.path in self.user_caps else stage_cap(preset, stage.kind, stage.cap)

    def to_dict(self) -> dict:
        """The rig for a run's record: the dataclass's fields when there is one (the keys
        ``warpdem measure`` and the benchmarks read), else the measured region's size (a free-flight
        rig: its piece count)."""
        if self.dims is not None:
            return self.dims.to_dict()
        m = self.description.measurement
        if self.description.stages and self.description.stages[0].kind == "flight":
            # the count the file declares (None for a factory sized by its mass); what ran is the
            # record's own "pieces" (after --set and the factory's mass)
            counts = [f.count for f in self.description.factories]
            return {"pieces": sum(counts) if all(c > 0 for c in counts) else None}
        if m is not None and m.instrument == "boxSlope":
            return {
                "length": 2 * m.region_half[0],
                "width": 2 * m.region_half[1],
                "height": 2 * m.region_half[2],
            }
        if m is not None:
            tube = self.description.walls[m.walls[0]]
            return {"radius": tube.radius, "height": tube.height, "thickness": tube.thickness}
        return {}

    def scene_record(self) -> dict:
        """Where the rig came from and what it runs, for a run's record."""
        d = self.description
        return {
            "path": str(self.path) if self.path is not None else None,
            "digest": self.digest,
            "stages": [s.to_dict() for s in d.stages],
            "measurement": d.measurement.to_dict() if d.measurement is not None else None,
        }


def particle_materials(desc) -> list[str]:
    """The materials of a rig's particles (its factories' and PointInstancer bodies'), in the
    description's order."""
    names = {f.material for f in desc.factories} | set(desc.bodies.get("material", []))
    return [m.name for m in desc.materials if m.name in names]


def _settings(desc, rayleigh_fraction: float | None, max_overlap_fraction: float | None):
    st = desc.settings
    kw = {}
    if rayleigh_fraction is not None:
        kw["rayleigh_fraction"] = float(rayleigh_fraction)
    if max_overlap_fraction is not None:
        kw["max_overlap_fraction"] = float(max_overlap_fraction)
    return replace(st, **kw) if kw else replace(st)


def _dims(desc):
    """The rig's dataclass read back from the description, or None."""
    m = desc.measurement
    if m is None:
        return None
    try:
        if m.instrument == "pileSilhouettes":
            from warpdem.procedures.cylinder_lift import CylinderRig

            return CylinderRig.from_description(desc)
        if m.instrument == "rebound":
            from warpdem.procedures.drop_test import DropRig

            return DropRig.from_description(desc)
        if m.instrument == "touchdown":
            from warpdem.procedures.throw_test import ThrowRig

            return ThrowRig.from_description(desc)
        from warpdem.procedures.plate_draw import PlateRig

        return PlateRig.from_description(desc)
    except (SceneError, InputError, IndexError, KeyError, ValueError):
        return None  # a rig of another form: its record names the measured region instead


def paper_rig(desc, path, digest) -> LoadedRig:
    """The procedure route: ``desc`` with the paper's materials (:mod:`warpdem.procedures.stalks`):
    its one particle material becomes "stalk", every wall material "steel"; its templates stay."""
    from warpdem.procedures.stalks import add_stalk_materials

    particle = particle_materials(desc)
    if len(particle) != 1:
        raise InputError(
            f"{desc.file}: the procedure's materials are the paper's stalk and steel: the rig must fill "
            f"one particle material (it fills {particle})"
        )
    names = {w.material: "steel" for w in desc.walls} | {particle[0]: "stalk"}

    def builder(params, *, shear_modulus, seed, rayleigh_fraction, max_overlap_fraction):
        scene = Scene(
            gravity=desc.gravity, settings=_settings(desc, rayleigh_fraction, max_overlap_fraction), seed=seed
        )
        add_stalk_materials(scene, params, shear_modulus)
        return scene, [scene.add_template(t) for t in desc.templates]

    return LoadedRig(desc, path, digest, names, builder, rig_rules(desc), _dims(desc))


def usd_rig(desc, path, digest) -> LoadedRig:
    """The rig as written: materials, pairs and templates from ``desc`` (its overrides applied)."""
    from warpdem.usd.load import _interaction

    particle = particle_materials(desc)
    used = set(particle) | {w.material for w in desc.walls}
    mats = [m for m in desc.materials if m.name in used]

    def builder(params, *, shear_modulus, seed, rayleigh_fraction, max_overlap_fraction):
        scene = Scene(gravity=desc.gravity, settings=_settings(desc, None, None), seed=seed)
        for m in mats:
            scene.add_material(copy.deepcopy(m))
        others = sorted(used)
        for a in particle:
            for b in others:
                try:
                    scene.set_interaction(a, b, **_interaction(desc, a, b))
                except SceneError as exc:
                    raise InputError(f"{desc.file}: materials {a}/{b}: {exc}") from None
        return scene, [scene.add_template(t) for t in desc.templates]

    # the preset's own changes never touch counts or caps (plan_fidelity(counts=False)): these are --set's
    counts = {
        o["prim"]
        for o in desc.overrides
        if o["attribute"] in ("warpdem:factory:count", "warpdem:factory:mass")
    }
    caps = {o["prim"] for o in desc.overrides if o["attribute"] == "warpdem:stage:cap"}
    names = {m.name: m.name for m in mats}
    return LoadedRig(desc, path, digest, names, builder, rig_rules(desc), _dims(desc), counts, caps)


def rig_loader(asset: str, rig_type, writer: str):
    """The ``load_rig(rig, scene)`` of a procedure whose rig is the packaged ``asset``
    (:func:`load_paper_rig` with these arguments; a ``rig`` given is checked by its writer)."""

    def load(rig, scene):
        return load_paper_rig(asset, rig, scene, rig_type, writer)

    load.__doc__ = f"The {rig_type.__name__} procedure's rig (:func:`load_paper_rig` of {asset})."
    return load


def load_paper_rig(asset: str, rig, scene, rig_type, writer: str) -> LoadedRig:
    """The rig of a procedure (:func:`paper_rig`): the packaged ``asset`` (``scene`` None, ``rig``
    None), the USD file ``scene``, or ``rig`` (a ``rig_type`` dataclass) written by ``writer``
    (a function of :mod:`warpdem.usd.rig_assets` by name, or ``"module:function"``) into a
    temporary folder and read from there."""
    import importlib

    if rig is not None and scene is not None:
        raise SceneError("rig", rig, "give rig= (a dataclass) or scene= (a USD file), not both")
    if rig is not None:
        if not isinstance(rig, rig_type):
            raise SceneError("rig", rig, f"must be a {rig_type.__name__} (or give scene=, a USD file)")
        module, _, name = writer.rpartition(":")
        write = getattr(importlib.import_module(module or "warpdem.usd.rig_assets"), name)
        path, folder = write_temporary_rig(write, rig)
        try:
            desc, digest = load_description(path)
        finally:
            folder.cleanup()
        return paper_rig(desc, None, digest)
    if scene is None:
        from warpdem.assets import asset_path

        path = asset_path(asset)
    else:
        path = Path(scene)
    desc, digest = load_description(path)
    return paper_rig(desc, path.resolve(), digest)


def write_temporary_rig(write, rig) -> tuple[Path, tempfile.TemporaryDirectory]:
    """A rig dataclass written as USD (``write(path, rig, materials=..., stalks=...)``) in a
    temporary folder, referencing the packaged materials and templates: ``(file, folder)`` (keep
    the folder object alive while the file is read)."""
    from warpdem.assets import asset_path

    folder = tempfile.TemporaryDirectory(prefix="warpdem-rig-")
    path = Path(folder.name) / "rig.usda"
    write(path, rig, materials=str(asset_path("materials.usda")), stalks=str(asset_path("stalks.usda")))
    return path, folder


# --- a rig's settings by name (a calibration's parameters) ----------------------------------------
_ROLES = {
    "density": ("particle", "physics:density"),
    "rolling_friction_stalk_stalk": ("self", "warpdem:pair:rollingFriction"),
    "static_friction_stalk_stalk": ("self", "warpdem:pair:staticFriction"),
    "restitution_stalk_stalk": ("self", "warpdem:pair:restitution"),
    "rolling_friction_stalk_steel": ("wall", "warpdem:pair:rollingFriction"),
    "static_friction_stalk_steel": ("wall", "warpdem:pair:staticFriction"),
    "restitution_stalk_steel": ("wall", "warpdem:pair:restitution"),
}
"""The paper's factors on any rig with one particle material: the particle material's density, its
pair with itself ("stalk-stalk"), its pairs with the walls' materials ("stalk-steel")."""


def _role_targets(desc, name: str) -> list[str]:
    """The ``PRIM.ATTR`` settings the paper's factor ``name`` is on ``desc``'s rig."""
    role, attr = _ROLES[name]
    particle = particle_materials(desc)
    if len(particle) != 1:
        raise InputError(
            f"{desc.file}: the paper's factor {name!r} acts on one particle material; "
            f"the rig fills {particle}"
        )
    p = particle[0]
    if role == "particle":
        return [f"{desc.material_paths[[m.name for m in desc.materials].index(p)]}.{attr}"]
    others = [p] if role == "self" else sorted({w.material for w in desc.walls} - {p})
    out = []
    for other in others:
        pair = desc.pairs.get(tuple(sorted((p, other))))
        if pair is None:
            raise InputError(
                f"{desc.file}: the paper's factor {name!r} is the {p}/{other} pair's {attr}, and the rig "
                "authors no WarpDemMaterialPairAPI prim for that pair"
            )
        out.append(f"{pair['path']}.{attr}")
    return out


def setting_overrides(desc, params: dict) -> list[str]:
    """``PRIM.ATTR=VALUE`` overrides (``--set``'s) that give a rig as written the values ``params``
    names: a ``PRIM.ATTR`` name as it is (the paths ``--set`` takes, e.g.
    ``stalk_stalk.staticFriction``, ``CottonStalk.density``), or one of the paper's factors (a name
    or a code x0..x6: :data:`_ROLES`, on the rig's particle material and its pairs). A float
    attribute (``physics:staticFriction``, the pairs' values) holds float32: the value is rounded
    to 7 digits. InputError for any other name."""
    from warpdem.procedures.stalks import FACTOR_ALIASES, PAPER_FACTORS

    out = []
    for key, value in params.items():
        name = FACTOR_ALIASES.get(key, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{desc.file}: parameter {key} = {value!r}: expected a number")
        if name in PAPER_FACTORS:
            out += [f"{t}={float(value)!r}" for t in _role_targets(desc, name)]
        elif "." in key:
            out.append(f"{key}={float(value)!r}")
        else:
            raise InputError(
                f"{desc.file}: parameter {key!r} = {value!r} is not a setting of the rig: expected PRIM.ATTR "
                f"(as --set takes it, e.g. stalk_stalk.staticFriction) or one of the paper's factors "
                f"{sorted(PAPER_FACTORS)}"
            )
    return out


def check_settings(path, names) -> None:
    """InputError, naming the rig and the name, for a parameter name that :func:`setting_overrides`
    could not apply to the rig at ``path`` (a ``PRIM.ATTR`` the stage lacks, a factor whose pair it
    does not author)."""
    from warpdem.usd.stage import StageReader, open_stage, resolve_setting

    desc, _ = load_description(path)
    rd = StageReader(open_stage(path), str(path))
    for key in names:
        for item in setting_overrides(desc, {key: 1.0}):
            resolve_setting(rd, item.rsplit("=", 1)[0])
