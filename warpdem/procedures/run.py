"""One run of a test procedure: the skeleton every procedure shares (fidelity, parameters, the
scene with its effects and conditions, the simulation and its frames, the stage records, the
warnings, ``result.json``), the :func:`procedure` decorator that gives every procedure the same
signature, and the adapter that runs a procedure for :class:`warpdem.run.RunSpec`."""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError
from warpdem.io.records import json_ready, write_json
from warpdem.io.records import run_environment as environment
from warpdem.procedures.registry import declare_conditions_via_effects
from warpdem.procedures.stages import SettleResult, move_wall_until, settle
from warpdem.values import require_positive

__all__ = [
    "require_positive",
    "require_count",
    "require_window",
    "StageRecord",
    "ProcedureResult",
    "ProcedureRun",
    "procedure",
    "normalize_effects",
    "split_runner_params",
    "procedure_runner",
    "RUNNER_KEYS",
]


def require_count(owner, names) -> None:
    """Raise :class:`SceneError` naming ``Owner.field`` for the first of ``names`` that is not an
    integer >= 1 (booleans are refused)."""
    for k in names:
        v = getattr(owner, k)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise SceneError(f"{type(owner).__name__}.{k}", v, "must be an integer >= 1")


def require_window(owner, name: str = "window") -> None:
    """Raise :class:`SceneError` naming ``Owner.window`` unless it is a fit window (lo, hi) of
    fractions with 0 < lo < hi < 1."""
    window = getattr(owner, name)
    lo, hi = window
    if not 0 < lo < hi < 1:
        raise SceneError(f"{type(owner).__name__}.{name}", window, "must be (lo, hi) with 0 < lo < hi < 1")


@dataclass
class StageRecord:
    """One stage of a procedure, for ``result.json``."""

    name: str
    """Stage name (fill, swap, lift, final, ...)."""
    start_time: float
    """Simulated start [s]."""
    end_time: float
    """Simulated end [s]."""
    wall_seconds: float
    """Wall-clock time the stage took [s]."""
    converged: bool | None = None
    """For settling stages: whether the rest criterion held (None for moving stages)."""
    ke_per_clump: float | None = None
    """Kinetic energy per clump at the end [J]."""
    info: dict | None = None
    """Stage-specific numbers (lift distance, pieces above the rim, ...)."""

    def to_dict(self) -> dict:
        out = asdict(self)
        out["duration"] = self.end_time - self.start_time
        return out


@dataclass
class ProcedureResult:
    """Outcome of one run (one replicate) of a test procedure; the procedures add their own fields."""

    angle_deg: float
    """Angle of repose from the silhouette(s) [deg]."""
    sd_deg: float
    """Its spread [deg] (what over: ``record["sd_of"]``)."""
    heightmap_angle_deg: float | None
    """Angle from the height map, the independent 3-D check [deg]; None if it could not be fitted."""
    heightmap_sd_deg: float | None
    """Sample standard deviation over the height map's sectors or strips [deg]."""
    clump_count: int
    """Pieces simulated."""
    stages: list[StageRecord]
    """Stage records, in order."""
    warnings: list[str]
    """Warnings raised during the run (settling caps, time step), as "Category: message"."""
    run_dir: Path | None
    """Run folder, or None when nothing was written."""
    picture: Path | None
    """Picture of the measured silhouette(s) with the fitted lines, or None."""
    record: dict = field(default_factory=dict, repr=False)
    """Everything in ``result.json``."""

    def to_dict(self) -> dict:
        return self.record


class ProcedureRun:
    """One run of a test procedure, the skeleton every procedure shares: the fidelity and the full
    parameter set, the scene (from ``scene_builder``), then (after :meth:`start`) the simulation,
    its frames, the stage records and the warnings. Use it as a context manager: warnings raised
    inside are recorded (and passed on to the caller's filters at the end).

    ``parameters(overrides)`` gives the full parameter set from the overrides (a bad name or value
    raises); ``scene_builder(params, *, shear_modulus, seed, rayleigh_fraction,
    max_overlap_fraction)`` returns ``(scene, template indices)``, the indices being the scene
    templates the pieces are drawn from. Both default to the cotton-stalk materials of
    :mod:`warpdem.procedures.stalks` (:func:`~warpdem.procedures.stalks.resolve_parameters`,
    :func:`~warpdem.procedures.stalks.stalk_scene`)."""

    def __init__(
        self,
        procedure: str,
        params,
        fidelity,
        seed: int,
        out_dir,
        progress=None,
        *,
        effects=None,
        conditions=None,
        scene_builder: Callable | None = None,
        parameters: Callable[[dict | None], dict] | None = None,
        rules: dict | None = None,
        preset=True,
        describe: list[str] | None = None,
    ):
        from warpdem.fidelity import get_fidelity

        if scene_builder is None or parameters is None:
            from warpdem.procedures.stalks import resolve_parameters, stalk_scene

            scene_builder = scene_builder or stalk_scene
            parameters = parameters or resolve_parameters
        self.procedure = procedure
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()
        fid = get_fidelity(fidelity)
        self.preset = fid if preset is True else preset
        """The preset as given (None fields: the rig's), or None for a rig run as written: what
        :func:`~warpdem.fidelity.stage_cap` and ``piece_count`` read."""
        self.fid = fid.resolved(rules)
        """The fidelity with the rig's stopping rules filled in (``rules``; the defaults of
        :data:`~warpdem.fidelity.RIG_DEFAULTS` without a rig): what the run uses and
        records."""
        self.params = parameters(params)
        self.overrides = dict(params or {})
        self.seed = int(seed)
        self.out = Path(out_dir) if out_dir is not None else None
        self.progress = progress
        self.scene, tpl = scene_builder(
            self.params,
            shear_modulus=self.fid.shear_modulus,
            seed=self.seed,
            rayleigh_fraction=self.fid.rayleigh_fraction,
            max_overlap_fraction=self.fid.max_overlap_fraction,
        )
        self.template_index = np.asarray(tpl)
        """Scene template index of each kind of piece."""
        self.templates = [self.scene.templates[k] for k in tpl]
        # effects go on the scene before any body: property laws change the materials and pairs
        self.conditions = _conditions(conditions)
        self.effects = normalize_effects(effects)
        for e in self.effects:
            eff = self.scene.add_effect(e["name"], conditions=self.conditions, **e["params"])
            e["kind"] = eff.kind
        self.stages: list[StageRecord] = []
        self.warnings: list[str] = []
        self.sim = None
        self.frames = None
        for line in self.fid.describe() if describe is None else describe:
            self.say(line)

    def __enter__(self) -> ProcedureRun:
        self._catcher = warnings.catch_warnings(record=True)
        self._caught = self._catcher.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc) -> None:
        self._catcher.__exit__(*exc)
        self.warnings = [f"{w.category.__name__}: {w.message}" for w in self._caught]
        for w in self._caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    def say(self, line: str) -> None:
        """Pass one line of progress to the ``progress`` callback (if any)."""
        if self.progress is not None:
            self.progress(line)

    def add_pieces(self, kinds, positions, orientations, material: str = "stalk", velocities=None) -> None:
        """Add clumps of ``material`` (``kinds`` index :attr:`templates`; ``velocities`` [m/s], None:
        at rest) to the scene. The packing draws each piece's template at random (20 % of each
        stalk length on average); the counts per template are recorded (added up over the calls)."""
        self.scene.add_bodies(
            self.template_index[kinds], positions, material, orientations=orientations, velocities=velocities
        )
        n = np.bincount(np.asarray(kinds), minlength=len(self.templates))
        counts = getattr(self, "pieces_per_template", {})
        for t, c in zip(self.templates, n):
            counts[t.name] = counts.get(t.name, 0) + int(c)
        self.pieces_per_template = counts

    def start(self, device: str = "cpu"):
        """Build the simulation on ``device``; records the first frame. Returns the Simulation."""
        from warpdem.engine import Simulation
        from warpdem.io.frames import FrameRecorder
        from warpdem.procedures.batched import current_slot

        slot = current_slot()  # inside warpdem.procedures.batched.run_batched: one world of a batch
        self.sim = Simulation(self.scene, device=device) if slot is None else slot.start(self.scene, device)
        self.frames = FrameRecorder(self.sim)
        self.frames.record()
        self.radii = self.sim.sphere_radii()
        """Sphere radii [m], shape [S], in the scene's order (that of ``sim.sphere_positions()``)."""
        self.sphere_body = self.sim.sphere_bodies()
        """Body of each sphere (scene numbering, that of ``sim.body_positions()``), shape [S]."""
        self._t0, self._w0 = self.sim.time, time.perf_counter()
        return self.sim

    def settle(self, stage: str, cap: float, min_time: float = 0.0, warn: bool = True) -> SettleResult:
        """:func:`settle` with the fidelity's rest criterion, then a frame."""
        f = self.fid
        result = settle(
            self.sim,
            cap=cap,
            ke_ratio=f.settle_ke_ratio,
            check_interval=f.check_interval,
            consecutive=f.settle_checks,
            min_time=min_time,
            stage=stage,
            progress=self.progress,
            warn=warn,
        )
        self.frames.record()
        return result

    def move_stage(
        self, name: str, index: int, make_wall, velocity, *, max_distance: float, done
    ) -> tuple[float, bool]:
        """Stage ``name``: :func:`move_wall_until` at ``velocity`` [m/s] (a vector; a number is a
        speed straight up) with the fidelity's intervals and frames; records the stage. Returns
        (distance [m], clear)."""
        if np.ndim(velocity) == 0:
            velocity = (0.0, 0.0, velocity)
        velocity = tuple(velocity)
        distance, cleared = move_wall_until(
            self.sim,
            index,
            make_wall,
            velocity,
            max_distance=max_distance,
            done=done,
            check_interval=self.fid.check_interval,
            frame_interval=self.fid.frame_interval,
            recorder=self.frames,
        )
        self.frames.record()
        speed = float(np.linalg.norm(velocity))
        way = "up" if velocity[:2] == (0.0, 0.0) and velocity[2] > 0 else f"along {list(velocity)}"
        self.say(
            f"{name}: {way} {distance * 1e3:.0f} mm at {speed * 1e3:g} mm/s"
            + (" (clear of the pieces)" if cleared else f" (cap {max_distance * 1e3:g} mm reached)")
        )
        self.end_stage(name, None, distance_m=distance, clear_of_pieces=cleared)
        return distance, cleared

    def final_stage(
        self, name: str = "final", cap: float | None = None, *, min_time: float = 0.0, warn: bool = True
    ) -> SettleResult:
        """The last settling (``name``, capped by ``cap`` [s], by default the fidelity's
        ``final_cap``; at least ``min_time`` [s]; ``warn``: a SettleWarning at the cap); saves the
        frames."""
        settled = self.settle(name, self.fid.final_cap if cap is None else cap, min_time=min_time, warn=warn)
        self.end_stage(name, settled)
        self.save_frames()
        return settled

    def end_stage(self, name: str, settled: SettleResult | None = None, **info) -> StageRecord:
        """Close the stage that began at the end of the previous one (or at :meth:`start`)."""
        rec = StageRecord(
            name=name,
            start_time=self._t0,
            end_time=self.sim.time,
            wall_seconds=time.perf_counter() - self._w0,
            converged=None if settled is None else settled.converged,
            ke_per_clump=None if settled is None else settled.ke_per_clump,
            info=info or None,
        )
        self.stages.append(rec)
        self._t0, self._w0 = self.sim.time, time.perf_counter()
        return rec

    def save_frames(self) -> None:
        """Write ``frames.npz`` into the run folder (nothing without one)."""
        if self.out is not None:
            self.frames.save(self.out / "frames.npz")

    def record(self, rig, **extra) -> dict:
        """The run's record: what was run, how, where, and ``extra``."""
        out = {
            "procedure": self.procedure,
            "seed": self.seed,
            "parameters": self.params,
            "overrides": self.overrides,
            "effects": [dict(e) for e in self.effects],
            "conditions": dict(self.conditions),
            "fidelity": self.fid.to_dict(),
            "rig": rig.to_dict(),
            "clump_count": int(self.sim.model.body_count),
            "pieces_per_template": getattr(self, "pieces_per_template", {}),
            "stages": [s.to_dict() for s in self.stages],
            "environment": environment(self.sim),
            "batch": (
                {"worlds": self.sim.model.batch_worlds, "world": self.sim.model.batch_world}
                if hasattr(self.sim.model, "batch_worlds")
                else None
            ),
            "warnings": list(self.warnings),
            "wall_seconds": time.perf_counter() - self.wall0,
            # the process's CPU time: what the run costs on a machine nobody else shares
            "cpu_seconds": time.process_time() - self.cpu0,
            "simulated_seconds": self.sim.time,
        }
        out.update(extra)
        return out

    def fail(self, record: dict, error: str) -> None:
        """Write the record with its error and raise :class:`InputError`."""
        from warpdem.errors import InputError

        record["error"] = error
        if self.out is not None:
            write_json(self.out / "result.json", record)
        raise InputError(f"{self.procedure} (seed {self.seed}): the pile could not be measured: {error}")

    def finish(self, record: dict, silhouette, result_type=ProcedureResult, **extra) -> ProcedureResult:
        """Write the picture of ``silhouette`` and ``result.json``; returns the ``result_type``
        built from ``record`` (which must hold the angles) and ``extra`` fields."""
        picture = None
        if self.out is not None and silhouette is not None:
            from warpdem.measure import write_picture

            picture = write_picture(silhouette, self.out / "angle.png")
        record["files"] = {
            "frames": "frames.npz" if self.out is not None else None,
            "picture": "angle.png" if picture is not None else None,
        }
        if self.out is not None:
            write_json(self.out / "result.json", record)
        return result_type(
            angle_deg=record["angle_deg"],
            sd_deg=record["sd_deg"],
            heightmap_angle_deg=record["heightmap_angle_deg"],
            heightmap_sd_deg=record["heightmap_sd_deg"],
            clump_count=record["clump_count"],
            stages=self.stages,
            warnings=self.warnings,
            run_dir=self.out,
            picture=picture,
            record=record,
            **extra,
        )


def procedure(
    name: str,
    rig: Callable[[], object],
    *,
    fidelity="quick",
    scene_builder=None,
    parameters=None,
    load_rig: Callable | None = None,
):
    """Decorator giving a test procedure the signature every procedure shares::

        run_x(params=None, fidelity=<default>, seed=0, out_dir=None, device="cpu", progress=None,
              *, effects=None, conditions=None, rig=None, scene=None)

    The decorated ``body(run, rig, device)`` gets the :class:`ProcedureRun` (not yet entered: the
    body runs its stages inside ``with run:``), the rig (``rig()`` when the caller gave none,
    checked by its ``validate()`` where it has one, before the parameters are) and the device.
    ``scene_builder`` and ``parameters``: as :class:`ProcedureRun` (the cotton-stalk ones by
    default). ``load_rig(rig, scene)``, for a procedure whose rig is a USD asset
    (:func:`warpdem.procedures.rig.paper_rig`): the loaded rig (``scene``: a USD file, None for the
    packaged asset; ``rig``: the rig's dataclass instead, written as USD first), which the body gets
    and which gives the scene builder and the stopping rules."""
    make_rig = rig

    def wrap(body):
        @functools.wraps(body)
        def run_procedure(
            params: dict | None = None,
            fidelity=fidelity,
            seed: int = 0,
            out_dir=None,
            device: str = "cpu",
            progress: Callable[[str], None] | None = None,
            *,
            effects: list | None = None,
            conditions: dict | None = None,
            rig=None,
            scene=None,
        ):
            builder, rules = scene_builder, None
            if load_rig is not None:
                rig = load_rig(rig, scene)
                builder, rules = rig.scene_builder, rig.rules
            else:
                if scene is not None:
                    raise SceneError("scene", scene, f"the {name} procedure has no USD rig: give rig=")
                rig = rig or make_rig()
                if hasattr(rig, "validate"):
                    rig.validate()
            run = ProcedureRun(
                name,
                params,
                fidelity,
                seed,
                out_dir,
                progress,
                effects=effects,
                conditions=conditions,
                scene_builder=builder,
                parameters=parameters,
                rules=rules,
            )
            return body(run, rig, device)

        del run_procedure.__wrapped__  # the signature callers see is this one, not the body's
        return run_procedure

    return wrap


def normalize_effects(effects) -> list[dict]:
    """The ``effects=`` argument of the procedures as ``[{"name", "params"}]``.

    Accepted: None; a list whose items are a name, ``{"name": ..., "params": {...}}``, ``{"name":
    ..., <parameter>: value, ...}`` or a ``(name, params)`` pair. Unknown names and parameters are
    refused by :meth:`warpdem.scene.Scene.add_effect` (SceneError naming them)."""
    if effects is None:
        return []
    if isinstance(effects, (str, dict)) or not isinstance(effects, (list, tuple)):
        raise SceneError(
            "effects",
            effects,
            "must be a list of effects, e.g. [{'name': 'liquid_bridge', 'params': {'bridge_volume': 2e-9}}]",
        )
    out = []
    for i, e in enumerate(effects):
        if isinstance(e, str):
            name, params = e, {}
        elif isinstance(e, dict) and "params" in e:
            name, params = e.get("name"), e["params"]
            extra = sorted(set(e) - {"name", "params", "kind"})
            if extra:
                raise SceneError(f"effects[{i}].{extra[0]}", e[extra[0]], "unknown key (name, params)")
        elif isinstance(e, dict):
            name, params = e.get("name"), {k: v for k, v in e.items() if k not in ("name", "kind")}
        elif isinstance(e, (list, tuple)) and len(e) == 2:
            name, params = e
        else:
            raise SceneError(f"effects[{i}]", e, "must be a name, a {name, params} table or a pair")
        if not isinstance(name, str) or not name:
            raise SceneError(f"effects[{i}].name", name, "must be a registered effect's name")
        if not isinstance(params, dict):
            raise SceneError(f"effects[{i}].params", params, "must be a table of parameter values")
        for k, v in params.items():
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise SceneError(f"effects[{i}] {name}.{k}", v, "must be a number")
            if not math.isfinite(float(v)):
                raise SceneError(f"effects[{i}] {name}.{k}", v, "must be finite")
        out.append({"name": name, "params": {str(k): float(v) for k, v in params.items()}})
    return out


def _conditions(conditions) -> dict:
    if conditions is None:
        return {}
    if not isinstance(conditions, dict):
        raise SceneError(
            "conditions", conditions, "must be a table of test conditions, e.g. {'moisture': 35.0}"
        )
    out = {}
    for k, v in conditions.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise SceneError(f"conditions.{k}", v, "must be a number")
        out[str(k)] = float(v)
    return out


RUNNER_KEYS = ("effects", "conditions", "scene")
"""Keys of a :class:`warpdem.run.RunSpec`'s ``params`` that the procedures' ``run_for_runner``
take as their ``effects=``, ``conditions=`` and (the procedures on a USD rig) ``scene=`` (so they
are part of the run's cache key; a scene as ``[path, digest]``, :func:`warpdem.procedures.rig.scene_param`,
so that its content is too); every other key is a parameter override."""


def split_runner_params(params: dict | None) -> tuple[dict, list | None, dict | None]:
    """``(overrides, effects, conditions)`` of a runner's ``params`` (see :data:`RUNNER_KEYS`)."""
    params = dict(params or {})
    effects = params.pop("effects", None)
    conditions = params.pop("conditions", None)
    return params, effects, conditions


def procedure_runner(run, what: str, *, conditions_via_effects: bool = True):
    """``run`` (a procedure: ``run(params, fidelity, seed, out_dir, device, *, effects,
    conditions)`` returning a result with ``to_dict()``) as a :class:`warpdem.run.RunSpec`
    procedure: the runner's positional arguments, ``params`` split by :func:`split_runner_params`,
    the JSON-ready record (``result.json``'s content) returned. Each procedure module exposes it as
    ``run_for_runner``, the name its RunSpec strings use. ``conditions_via_effects``: the runner is
    declared to read the test conditions only through its effects
    (:func:`warpdem.procedures.registry.declare_conditions_via_effects`; true of the skeleton's
    procedures, whose scene applies the property laws for the conditions; give False for a ``run``
    that reads ``conditions`` itself)."""

    def run_for_runner(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
        params = dict(params or {})
        scene = params.pop("scene", None)
        overrides, effects, conditions = split_runner_params(params)
        kw = {}
        if scene is not None:
            from warpdem.procedures.rig import checked_scene

            kw["scene"] = checked_scene(scene)
        result = run(overrides, fidelity, seed, out_dir, device, effects=effects, conditions=conditions, **kw)
        return json_ready(result.to_dict())

    run_for_runner.__doc__ = (
        f"{what} as a :class:`warpdem.run.RunSpec` procedure (``params``: parameter overrides plus "
        "the optional keys ``effects`` and ``conditions``); see "
        ":func:`warpdem.procedures.run.procedure_runner`."
    )
    run_for_runner.__module__ = run.__module__
    if conditions_via_effects:
        declare_conditions_via_effects(run_for_runner)
    return run_for_runner
