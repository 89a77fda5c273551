"""Stages every test procedure shares: fill a column with clumps, settle until at rest, and keep the
run's record (stage times, frames, warnings, environment, ``result.json``).

**Rest criterion.** The bed is at rest when the kinetic energy per clump, ``KE / B``, stays below a
threshold at ``consecutive`` checks in a row (every ``check_interval`` seconds of simulated time).
The default threshold is ``ke_ratio * m g d``: ``m`` the mean clump mass, ``g`` gravity, ``d`` the
smallest sphere diameter, and ``ke_ratio = 1e-5``; for the paper's pieces (m = 3.2 g, d = 10 mm)
that is 3.2e-9 J per clump, a mean speed of about sqrt(2 ke_ratio g d) = 1.4 mm/s (a resting
pile under the standard rolling friction jitters at about 1e-7 m g d). A time cap
ends a stage that never comes to rest, with a :class:`SettleWarning` (the run goes on, and the
warning is recorded with it).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from warpdem.clumps import mass_properties
from warpdem.errors import SceneError
from warpdem.io.records import json_ready, write_json
from warpdem.io.records import run_environment as environment
from warpdem.packing import clumps_in_cylinder

__all__ = [
    "require_positive",
    "SettleWarning",
    "SettleResult",
    "StageRecord",
    "ProcedureResult",
    "ProcedureRun",
    "bed_height",
    "rest_energy_scale",
    "settle",
    "pack_column",
    "pack_box",
    "write_json",
    "json_ready",
    "environment",
    "normalize_effects",
    "split_runner_params",
]


def require_positive(owner, names, allowed: str = "must be a finite number > 0 (SI units)") -> None:
    """Raise :class:`SceneError` naming ``Owner.field`` for the first of ``names`` that is not a
    finite number > 0 (booleans are refused)."""
    for k in names:
        v = getattr(owner, k)
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise SceneError(f"{type(owner).__name__}.{k}", v, allowed)


class SettleWarning(UserWarning):
    """A settling stage reached its time cap before the bed came to rest."""


@dataclass(frozen=True)
class SettleResult:
    """How a settling stage ended."""

    converged: bool
    """True when the rest criterion held; False when the cap ended the stage."""
    duration: float
    """Simulated time the stage took [s]."""
    start_time: float
    """Simulated time at the start [s]."""
    end_time: float
    """Simulated time at the end [s]."""
    kinetic_energy: float
    """Kinetic energy of all bodies at the end [J]."""
    ke_per_clump: float
    """Kinetic energy per clump at the end [J]."""
    threshold: float
    """Rest threshold on the kinetic energy per clump [J]."""
    checks: int
    """Rest checks made."""

    def to_dict(self) -> dict:
        return asdict(self)


def rest_energy_scale(sim) -> float:
    """``m g d`` [J]: mean clump mass times gravity times the smallest sphere diameter."""
    m = float(np.mean(sim.model.body_mass.numpy()))
    g = float(np.linalg.norm(sim.scene.gravity))
    d = 2.0 * float(np.min(sim.model.sphere_radius.numpy()))
    return m * g * d


def settle(
    sim,
    *,
    cap: float,
    threshold: float | None = None,
    ke_ratio: float = 1e-5,
    check_interval: float = 0.01,
    min_time: float = 0.0,
    consecutive: int = 5,
    stage: str = "settle",
    progress: Callable[[str], None] | None = None,
    warn: bool = True,
) -> SettleResult:
    """Run ``sim`` until the kinetic energy per clump stays below ``threshold`` [J] (default
    ``ke_ratio * m g d``, see :func:`rest_energy_scale`) at ``consecutive`` checks in a row, checked
    every ``check_interval`` [s], but not before ``min_time`` [s] of the stage has passed (bodies
    released at rest have no kinetic energy yet) and for at most ``cap`` [s]. Reaching the cap warns
    with :class:`SettleWarning` (unless ``warn`` is False: a stage whose cap is expected, e.g. pieces
    still rolling off a rim) and returns ``converged=False``."""
    for name, v in (("cap", cap), ("check_interval", check_interval)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise SceneError(f"settle.{name}", v, "must be a finite number > 0 [s]")
    if threshold is None:
        if not (math.isfinite(ke_ratio) and ke_ratio > 0):
            raise SceneError("settle.ke_ratio", ke_ratio, "must be a finite number > 0")
        threshold = ke_ratio * rest_energy_scale(sim)
    elif not (math.isfinite(threshold) and threshold > 0):
        raise SceneError("settle.threshold", threshold, "must be a finite number > 0 [J per clump]")
    if int(consecutive) < 1:
        raise SceneError("settle.consecutive", consecutive, "must be >= 1")
    n_bodies = max(int(sim.model.body_count), 1)
    t0 = sim.time
    interval = max(1, int(round(check_interval / sim.dt)))
    state = {"below": 0, "checks": 0, "converged": False, "diag": None}

    def check(_sim, diag) -> bool:
        state["checks"] += 1
        state["diag"] = diag
        if diag.kinetic_energy / n_bodies < threshold:
            state["below"] += 1
        else:
            state["below"] = 0
        if state["below"] >= consecutive and diag.time - t0 >= min_time - 0.5 * sim.dt:
            state["converged"] = True
            return True
        return False

    sim.run(cap, callback=check, interval=interval)
    diag = state["diag"] or sim.solver.diagnostics()
    ke = float(diag.kinetic_energy)
    result = SettleResult(
        converged=state["converged"],
        duration=sim.time - t0,
        start_time=t0,
        end_time=sim.time,
        kinetic_energy=ke,
        ke_per_clump=ke / n_bodies,
        threshold=float(threshold),
        checks=state["checks"],
    )
    if warn and not result.converged:
        warnings.warn(
            f"{stage}: not at rest after the cap of {cap:g} s (kinetic energy per clump "
            f"{result.ke_per_clump:.3g} J, threshold {threshold:.3g} J); going on with the bed as it is",
            SettleWarning,
            stacklevel=2,
        )
    if progress is not None:
        how = "at rest" if result.converged else "CAP reached"
        progress(
            f"{stage}: {how} after {result.duration:.3f} s (KE per clump {result.ke_per_clump:.3g} J, "
            f"threshold {threshold:.3g} J)"
        )
    return result


def pack_column(
    templates, count: int, radius: float, z_min: float, *, seed: int, max_tilt_deg: float = 20.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``count`` clumps without overlap in the vertical column ``rho < radius``, ``z > z_min``
    (random sequential addition, 20 % of each template; ``max_tilt_deg`` as in
    :func:`warpdem.packing.clumps_in_cylinder`, which does not bound the rods' elevation by it).
    The column is made as short as random addition allows: its top starts at a loose-packing
    estimate and grows by 25 % until the clumps fit. Returns (template index, positions,
    orientations x y z w, column top [m])."""
    volume = float(np.mean([mass_properties(t, 1.0).volume for t in templates]))
    # Random sequential addition of rods jams near a solid fraction of 0.2-0.25 in a narrow tube.
    top = z_min + max(count * volume / (0.2 * math.pi * radius * radius), 4 * _extent(templates))
    for _ in range(12):
        try:
            kinds, pos, quat = clumps_in_cylinder(
                templates, count, radius, z_min, top, seed=seed, max_tilt_deg=max_tilt_deg
            )
            return kinds, pos, quat, top
        except SceneError:
            top = z_min + 1.25 * (top - z_min)
    raise SceneError("fill.count", count, f"could not place the clumps in a column of radius {radius} m")


def pack_box(
    templates, count: int, length: float, width: float, z_min: float, *, seed: int, max_tilt_deg: float = 20.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``count`` clumps without overlap over the rectangle ``0 < x < length``, ``|y| < width / 2``
    (every sphere inside it), ``z > z_min``: a column circumscribing the rectangle is filled with
    more clumps than needed (:func:`pack_column`) and the first ``count`` that lie wholly inside the
    rectangle are kept (the order of random addition is random, so the kept ones are uniform).
    Returns as :func:`pack_column`, with x shifted so that the rectangle starts at x = 0."""
    radius = math.hypot(length / 2, width / 2)
    frac = length * width / (math.pi * radius * radius)
    n_req = int(math.ceil(count / frac * 1.15))
    for _ in range(8):
        kinds, pos, quat, top = pack_column(
            templates, n_req, radius, z_min, seed=seed, max_tilt_deg=max_tilt_deg
        )
        keep = np.zeros(len(kinds), dtype=bool)
        for k in range(len(kinds)):
            tpl = templates[int(kinds[k])]
            c = pos[k] + Rotation.from_quat(quat[k]).apply(np.array(tpl.offsets))
            r = np.asarray(tpl.radii)
            keep[k] = bool(
                np.all(np.abs(c[:, 0]) + r <= length / 2) and np.all(np.abs(c[:, 1]) + r <= width / 2)
            )
        idx = np.flatnonzero(keep)[:count]
        if len(idx) == count:
            pos = pos[idx].copy()
            pos[:, 0] += length / 2
            top_kept = float(np.max(pos[:, 2])) + _extent(templates)
            return kinds[idx], pos, quat[idx], min(top, top_kept)
        n_req = int(math.ceil(n_req * 1.25 * count / max(len(idx), 1)))
    raise SceneError("fill.count", count, f"could not place the clumps over a {length} x {width} m box")


def _extent(templates) -> float:
    return max(float(np.max(np.linalg.norm(t.offsets, axis=1) + t.radii)) for t in templates)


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
    """One run of a test procedure, the skeleton both tests share: the fidelity and the full
    parameter set, the stalk scene, then (after :meth:`start`) the simulation, its frames, the
    stage records and the warnings. Use it as a context manager: warnings raised inside are
    recorded (and passed on to the caller's filters at the end)."""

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
    ):
        from warpdem.procedures.fidelity import get_fidelity
        from warpdem.procedures.stalks import resolve_parameters, stalk_scene

        self.procedure = procedure
        self.wall0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.fid = get_fidelity(fidelity)
        self.params = resolve_parameters(params)
        self.overrides = dict(params or {})
        self.seed = int(seed)
        self.out = Path(out_dir) if out_dir is not None else None
        self.progress = progress
        self.scene, tpl = stalk_scene(
            self.params,
            shear_modulus=self.fid.shear_modulus,
            seed=self.seed,
            rayleigh_fraction=self.fid.rayleigh_fraction,
            max_overlap_fraction=self.fid.max_overlap_fraction,
        )
        self.template_index = np.asarray(tpl)
        """Scene template index of each stalk length."""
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
        for line in self.fid.describe():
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
        if self.progress is not None:
            self.progress(line)

    def add_pieces(self, kinds, positions, orientations) -> None:
        """Add stalk clumps (``kinds`` index :attr:`templates`) to the scene. The packing draws each
        piece's length at random (20 % each on average); the counts per length are recorded."""
        self.scene.add_bodies(self.template_index[kinds], positions, "stalk", orientations=orientations)
        n = np.bincount(np.asarray(kinds), minlength=len(self.templates))
        self.pieces_per_template = {t.name: int(c) for t, c in zip(self.templates, n)}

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
        self, name: str, index: int, make_wall, speed: float, *, max_distance: float, done
    ) -> tuple[float, bool]:
        """Stage ``name``: :func:`move_wall_until` straight up at ``speed`` [m/s] with the
        fidelity's intervals and frames; records the stage. Returns (distance [m], clear)."""
        distance, cleared = move_wall_until(
            self.sim,
            index,
            make_wall,
            (0.0, 0.0, speed),
            max_distance=max_distance,
            done=done,
            check_interval=self.fid.check_interval,
            frame_interval=self.fid.frame_interval,
            recorder=self.frames,
        )
        self.frames.record()
        self.say(
            f"{name}: up {distance * 1e3:.0f} mm at {speed * 1e3:g} mm/s"
            + (" (clear of the pieces)" if cleared else f" (cap {max_distance * 1e3:g} mm reached)")
        )
        self.end_stage(name, None, distance_m=distance, clear_of_pieces=cleared)
        return distance, cleared

    def final_stage(self) -> SettleResult:
        """The last settling ("final", capped by the fidelity's ``final_cap``); saves the frames."""
        settled = self.settle("final", self.fid.final_cap)
        self.end_stage("final", settled)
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
        if self.out is not None:
            from warpdem.measure import write_picture

            picture = write_picture(silhouette, self.out / "angle.png")
        record["files"] = {
            "frames": "frames.npz" if self.out is not None else None,
            "picture": "angle.png" if self.out is not None else None,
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


RUNNER_KEYS = ("effects", "conditions")
"""Keys of a :class:`warpdem.run.RunSpec`'s ``params`` that the procedures' ``run_for_runner``
take as their ``effects=`` and ``conditions=`` (so they are part of the run's cache key); every
other key is a parameter override."""


def split_runner_params(params: dict | None) -> tuple[dict, list | None, dict | None]:
    """``(overrides, effects, conditions)`` of a runner's ``params`` (see :data:`RUNNER_KEYS`)."""
    params = dict(params or {})
    effects = params.pop("effects", None)
    conditions = params.pop("conditions", None)
    return params, effects, conditions


def procedure_runner(run, what: str):
    """``run`` (a procedure: ``run(params, fidelity, seed, out_dir, device, *, effects,
    conditions)`` returning a result with ``to_dict()``) as a :class:`warpdem.run.RunSpec`
    procedure: the runner's positional arguments, ``params`` split by :func:`split_runner_params`,
    the JSON-ready record (``result.json``'s content) returned. Each procedure module exposes it as
    ``run_for_runner``, the name its RunSpec strings use."""

    def run_for_runner(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
        overrides, effects, conditions = split_runner_params(params)
        result = run(overrides, fidelity, seed, out_dir, device, effects=effects, conditions=conditions)
        return json_ready(result.to_dict())

    run_for_runner.__doc__ = (
        f"{what} as a :class:`warpdem.run.RunSpec` procedure (``params``: parameter overrides plus "
        "the optional keys ``effects`` and ``conditions``); see "
        ":func:`warpdem.procedures.settle.procedure_runner`."
    )
    run_for_runner.__module__ = run.__module__
    run_for_runner.conditions_via_effects = True
    """The conditions reach the run only through the property laws of its effects (warpdem.calib
    leaves them out of a run's key when no property law is enabled)."""
    return run_for_runner


def bed_height(pos: np.ndarray, radii: np.ndarray, inside: np.ndarray, cell: float = 0.01) -> float:
    """Median top of a bed [m]: the highest sphere top in each ``cell`` x ``cell`` column over the
    spheres selected by ``inside``, the median over the columns."""
    if not inside.any():
        return 0.0
    p, top = pos[inside], pos[inside, 2] + radii[inside]
    _, inv = np.unique(np.floor(p[:, :2] / cell).astype(np.int64), axis=0, return_inverse=True)
    best = np.full(int(inv.max()) + 1, -np.inf)
    np.maximum.at(best, inv.ravel(), top)
    return float(np.median(best))


def move_wall_until(
    sim,
    index: int,
    make_wall: Callable,
    velocity,
    *,
    max_distance: float,
    done: Callable[[np.ndarray, float], bool],
    check_interval: float = 0.01,
    frame_interval: float = 0.5,
    recorder=None,
) -> tuple[float, bool]:
    """Move wall ``index`` at constant ``velocity`` [m/s] from now on until ``done(sphere_positions,
    distance)`` is true (checked every ``check_interval`` [s]) or ``max_distance`` [m] is covered,
    then hold it there. ``make_wall(motion)`` returns the wall (same kind and shape) with a given
    :class:`~warpdem.scene.Motion`. Frames go to ``recorder`` every ``frame_interval`` [s].
    Returns (distance moved [m], whether ``done`` ended the move)."""
    from warpdem.scene import Motion

    v = np.asarray(velocity, dtype=np.float64)
    speed = float(np.linalg.norm(v))
    if not speed > 0:
        raise SceneError("move.velocity", velocity, "must be a non-zero velocity [m/s]")
    t0 = sim.time
    sim.update_wall(index, make_wall(Motion.constant(velocity=tuple(v), start=t0)))
    interval = max(1, int(round(check_interval / sim.dt)))
    state = {"done": False, "next_frame": t0 + frame_interval}

    def check(_sim, diag) -> bool:
        distance = speed * (diag.time - t0)
        if recorder is not None and diag.time >= state["next_frame"] - 0.5 * sim.dt:
            recorder.record()
            state["next_frame"] += frame_interval
        if done(sim.sphere_positions(), distance):
            state["done"] = True
            return True
        return False

    sim.run(max_distance / speed, callback=check, interval=interval)
    t1 = sim.time
    if t1 > t0:
        sim.update_wall(index, make_wall(Motion.constant(velocity=tuple(v), start=t0, stop=t1)))
    return speed * (t1 - t0), state["done"]
