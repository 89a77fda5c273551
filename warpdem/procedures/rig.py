"""The stage runner of the test rigs whose USD asset is the rig (``assets/cylinder_lift.usda``,
``assets/plate_draw.usda``, ``assets/drop_test.usda``, ``assets/throw_test.usda``, or a user's own
file): one code path for every route that runs a rig.

A rig's stage (:mod:`warpdem.usd.rig`) holds its geometry (the walls), its materials, its factory,
its stage list (fill, settle, swap/trim, move, final: ``WarpDemStageAPI``; or one free ``flight``)
and its measurement (``WarpDemMeasurementAPI``). Two routes run it, through the same
:func:`run_rig`: :func:`run_stages` and :func:`measure_rig` for the settling rigs,
:mod:`warpdem.procedures.rig_flight` for the free-flight rigs (the drop and throw tests):

* **a procedure** (:func:`~warpdem.procedures.run_cylinder_lift`, :func:`~warpdem.procedures.run_plate_draw`,
  :func:`~warpdem.procedures.drop_test.run_drop_test`, :func:`~warpdem.procedures.throw_test.run_throw_test`;
  :func:`paper_rig`): the rig as its asset says, the materials from the procedure's parameters
  (the paper's factors, :mod:`warpdem.procedures.stalks`): the particle material is "stalk", every
  wall material "steel" (the asset's own material values are not read: the packaged
  ``materials.usda`` holds Table 2's centre, so at the centre both are the same);
* **the rig as written** (``warpdem simulate RIG.usda``, a calibration test ``scene = "RIG.usda"``;
  :func:`run_scene`): every value from the USD file (materials, pairs, templates; ``--set``
  overrides; the paper's factors do not apply).

The same seed and fidelity give the same run bit for bit by either route (``tests/test_usd_rig.py``,
``tests/test_flight_rigs.py``).
A fidelity preset applies in one place: its shear modulus and time step to the particle material
and the solver (the procedure's builder, or :func:`warpdem.usd.fidelity.plan_fidelity` for a rig as
written), its piece count to the fill (:func:`~warpdem.fidelity.piece_count`), its caps
to the settling stages (:func:`~warpdem.fidelity.stage_cap`), its other stopping rules
where it sets them (:meth:`~warpdem.fidelity.Fidelity.resolved`).

The fill packs a ``fill = "column"`` factory with the run's seed plus ``warpdem:factory:seed``
(:func:`warpdem.usd.factory.pack_column_factory`), the procedures' packing since the first of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError
from warpdem.fidelity import PAPER_CLUMPS, Fidelity, get_fidelity, piece_count
from warpdem.procedures.rig_load import (  # noqa: F401 (the loading names, also read from here)
    COUNT_FIELDS,
    LoadedRig,
    checked_scene,
    load_description,
    load_paper_rig,
    paper_rig,
    particle_materials,
    rig_rules,
    scene_param,
    usd_rig,
    write_temporary_rig,
)
from warpdem.procedures.rig_measure import measure_rig
from warpdem.procedures.stages import bed_height
from warpdem.scene import CylinderShell

__all__ = [
    "LoadedRig",
    "load_description",
    "scene_param",
    "checked_scene",
    "rig_rules",
    "paper_rig",
    "usd_rig",
    "run_stages",
    "measure_rig",
    "run_rig",
    "run_scene",
    "RigState",
    "load_paper_rig",
    "write_temporary_rig",
]


# --- the stages -----------------------------------------------------------------------------------
@dataclass
class RigState:
    """What the stages leave for the measurement."""

    walls: dict
    """Wall index -> the wall as it is now (its position where a move left it)."""
    moved: dict = field(default_factory=dict)
    """Wall index -> its displacement [m] (3,) by the move stages."""
    column_top: float = 0.0
    """Top of the placed pieces [m]."""


def _wall_top(w) -> float:
    return float(w.position[2]) + (
        float(w.height) if isinstance(w, CylinderShell) else float(w.half_extents[2])
    )


def _raised(w, height: float):
    """Wall ``w`` (a tube or an upright box standing on its bottom face) ``height`` tall."""
    if isinstance(w, CylinderShell):
        return replace(w, height=height)
    bottom = float(w.position[2]) - float(w.half_extents[2])
    hx, hy, _ = w.half_extents
    return replace(
        w, half_extents=(hx, hy, height / 2), position=(w.position[0], w.position[1], bottom + height / 2)
    )


def _wall_height(w) -> float:
    return float(w.height) if isinstance(w, CylinderShell) else 2.0 * float(w.half_extents[2])


def _inside(desc, walls: dict):
    """Mask of the spheres inside the measured region (the bed's footprint), or None."""
    m = desc.measurement
    if m is None:
        return lambda p: np.ones(len(p), dtype=bool)
    if m.instrument == "pileSilhouettes":
        tube = walls[m.walls[0]]
        cx, cy = float(tube.position[0]), float(tube.position[1])
        return lambda p: np.hypot(p[:, 0] - cx, p[:, 1] - cy) < tube.radius
    x0 = m.region_centre[0] - m.region_half[0]
    x1 = x0 + 2 * m.region_half[0]
    return lambda p: (p[:, 0] > x0) & (p[:, 0] < x1)


def _clear(wall, radii: np.ndarray, clearance: float):
    """``done(p, lifted)`` of a wall lifted straight up: a tube when its bottom edge is
    ``clearance`` above every piece under or beside it and no piece is inside it; a box when its
    bottom edge is ``clearance`` above every piece within ``clearance`` of its thin faces."""
    if isinstance(wall, CylinderShell):
        cx, cy, z0 = (float(x) for x in wall.position)
        reach, height = wall.radius + wall.thickness, wall.height

        def done(p, lifted):
            bottom = z0 + lifted
            near = np.hypot(p[:, 0] - cx, p[:, 1] - cy) < reach + radii
            inside = near & (p[:, 2] > bottom) & (p[:, 2] < bottom + height)
            below = near & (p[:, 2] <= bottom)
            top_below = float(np.max(p[below, 2] + radii[below])) if below.any() else z0
            return not inside.any() and bottom >= top_below + clearance

        return done
    h = np.asarray(wall.half_extents, dtype=np.float64)
    k = int(np.argmin(h[:2]))  # the plate's thin axis
    c, hk, z0 = float(wall.position[k]), float(h[k]), float(wall.position[2]) - float(h[2])

    def done(p, lifted):
        bottom = z0 + lifted
        near = np.abs(p[:, k] - c) < hk + radii + clearance
        top_near = float(np.max(p[near, 2] + radii[near])) if near.any() else z0
        return bottom >= top_near + clearance

    return done


def _fill(run, loaded: LoadedRig, stage, device: str) -> RigState:
    from warpdem.usd.factory import factory_count, pack_column_factory, place_factory

    desc, names = loaded.description, loaded.materials
    density = {m.name: m.density for m in run.scene.materials}
    top = 0.0
    placed = []
    for f in desc.factories:
        mat = names.get(f.material, f.material)
        n0 = factory_count(f, desc.templates, density[mat])
        which = COUNT_FIELDS[f.fidelity_count]
        n = n0 if f.path in loaded.user_counts else piece_count(run.preset, n0, which)
        if f.fill == "column":
            tpl, pos, quat, t = pack_column_factory(f, desc.templates, n, run.seed + f.seed)
            run.add_pieces(np.searchsorted(run.template_index, tpl), pos, quat, material=mat)
            top = max(top, t)
        else:
            got = place_factory(
                replace(f, count=n, mass=0.0), desc.templates, density[mat], run.seed, desc.gravity
            )
            for k in range(len(got["template"])):
                run.scene.add_body(
                    int(got["template"][k]),
                    got["position"][k],
                    mat,
                    got["orientation"][k],
                    got["velocity"][k],
                    release_time=float(got["release_time"][k]),
                )
            ext = max(float(np.max(np.linalg.norm(t.offsets, axis=1) + t.radii)) for t in desc.templates)
            top = max(top, float(np.max(got["position"][:, 2])) + ext)
        placed.append(f"{n} pieces from {f.path}")
    b = desc.bodies
    for k in range(len(b.get("material", []))):
        run.scene.add_body(
            int(b["template"][k]),
            b["position"][k],
            names.get(b["material"][k], b["material"][k]),
            b["orientation"][k],
            b["velocity"][k],
            b["angular_velocity"][k],
        )
        top = max(top, float(b["position"][k][2]))
    walls = {}
    for k, w in enumerate(desc.walls):
        w = replace(w, material=names.get(w.material, w.material))
        walls[k] = w
        if k in stage.walls:
            w = _raised(w, max(top + stage.wall_margin, _wall_height(w)))
        run.scene.add_wall(w)
    raised = max((_wall_height(run.scene.walls[k]) for k in stage.walls), default=0.0)
    sim = run.start(device)
    run.say(
        f"{stage.name}: {', '.join(placed) or 'no factory'}, "
        + (f"walls raised to {raised * 1e3:.0f} mm " if stage.walls else "")
        + f"(top of the pieces {top * 1e3:.0f} mm); dt {sim.dt * 1e6:.3g} us"
    )
    g = float(np.linalg.norm(run.scene.gravity))
    fall = math.sqrt(2 * max(top, 0.0) / g) if g > 0 else 0.0
    cap = loaded.cap(run.preset, stage)
    settled = run.settle(stage.name, cap, min_time=max(stage.min_time, fall), warn=stage.warn_at_cap)
    run.end_stage(stage.name, settled, wall_height_during_fill_m=raised, column_top_m=top)
    return RigState(walls, {}, top)


def run_stages(run, loaded: LoadedRig, device: str = "cpu") -> RigState:
    """Run every stage of ``loaded``'s rig on ``run`` (a :class:`~warpdem.procedures.run.ProcedureRun`
    whose scene its ``scene_builder`` made, not yet started); the final stage saves the frames.
    Returns what the measurement needs. (A free-flight rig's one stage:
    :func:`warpdem.procedures.rig_flight.run_flight`.)"""
    desc = loaded.description
    stages = desc.stages
    if stages[0].kind == "flight":
        raise SceneError("stage.kind", "flight", "a free-flight rig runs through rig_flight.run_flight")
    state = _fill(run, loaded, stages[0], device)
    sim, radii = run.sim, run.radii
    inside = _inside(desc, state.walls)
    for st in stages[1:]:
        if st.kind in ("swap", "trim"):
            cut = max(_wall_top(state.walls[k]) for k in st.walls)
            above = int((sim.body_positions()[:, 2] > cut).sum())
            for k in st.walls:
                sim.update_wall(k, state.walls[k])
            cap = loaded.cap(run.preset, st)
            settled = run.settle(st.name, cap, min_time=st.min_time, warn=st.warn_at_cap)
            after = int((sim.body_positions()[:, 2] > cut).sum())
            p = sim.sphere_positions()
            bed = bed_height(p, radii, inside(p))
            run.say(
                f"{st.name}: walls cut to {cut * 1e3:.0f} mm; {above} pieces above them at the cut, {after} "
                f"after; settled bed {bed * 1e3:.0f} mm"
            )
            run.end_stage(
                st.name,
                settled,
                clumps_above_walls_at_cut=above,
                clumps_above_walls_after=after,
                bed_height_m=bed,
            )
        elif st.kind in ("settle", "final"):
            cap = loaded.cap(run.preset, st)
            if st.kind == "final":
                run.final_stage(st.name, cap, min_time=st.min_time, warn=st.warn_at_cap)
            else:
                settled = run.settle(st.name, cap, min_time=st.min_time, warn=st.warn_at_cap)
                run.end_stage(st.name, settled)
        elif st.kind == "move":
            (k,) = st.walls
            wall = state.walls[k]
            clearance = st.clearance or 2 * float(radii.max())
            done = _clear(wall, radii, clearance) if st.until == "clear" else (lambda p, lifted: False)
            v = np.asarray(st.velocity, dtype=np.float64)
            distance, _ = run.move_stage(
                st.name,
                k,
                lambda motion, w=wall: replace(w, motion=motion),
                st.velocity,
                max_distance=st.max_distance,
                done=done,
            )
            shift = distance * (v / float(np.linalg.norm(v)))
            state.moved[k] = state.moved.get(k, np.zeros(3)) + shift
            state.walls[k] = replace(
                wall, position=tuple(float(a) + float(b) for a, b in zip(wall.position, shift))
            )
        else:  # pragma: no cover - the reader refuses other kinds
            raise SceneError("stage.kind", st.kind, "unknown")
    return state


def run_rig(run, loaded: LoadedRig, device: str, result_type=None, *, strict: bool = True, **fields):
    """Run ``loaded``'s stages on ``run``, measure, write the run folder and return the
    ``result_type`` (a :class:`~warpdem.procedures.run.ProcedureResult`). ``fields(record) -> dict``
    callables in ``fields`` give the result type's extra fields. ``strict``: a pile that cannot be
    measured raises (the procedures); otherwise it is recorded (``measurement_error``) and the
    result's angles are NaN (``warpdem simulate``). A free-flight rig (one ``flight`` stage: the
    drop and throw tests) runs through :func:`warpdem.procedures.rig_flight.run_flight_rig` and
    returns its :class:`~warpdem.procedures.rig_flight.FlightResult` (``result_type`` and ``fields``
    are not used)."""
    from warpdem.procedures.run import ProcedureResult

    stages = loaded.description.stages
    if stages and stages[0].kind == "flight":
        from warpdem.procedures.rig_flight import run_flight_rig

        return run_flight_rig(run, loaded, device, strict=strict)

    with run:
        state = run_stages(run, loaded, device)
        extra, sil, error = measure_rig(run, loaded, state)
    record = run.record(loaded, scene=loaded.scene_record(), **extra)
    if error is not None:
        if strict:
            run.fail(record, error)
        record.update(
            {"angle_deg": math.nan, "sd_deg": math.nan, "heightmap_angle_deg": None, "heightmap_sd_deg": None}
        )
        record["measurement_error"] = error
        run.say(f"not measured: {error}")
        result_type = ProcedureResult
        fields = {}
    return run.finish(
        record, sil, result_type or ProcedureResult, **{k: f(record) for k, f in fields.items()}
    )


# --- the rig as written ---------------------------------------------------------------------------
def _as_written(desc) -> Fidelity:
    """The fidelity a rig run without a preset records: its own modulus and time step."""
    g = [m.shear_modulus for m in desc.materials if m.name in particle_materials(desc)]
    return Fidelity(
        "as written",
        shear_modulus=float(min(g)) if g else 1.0,
        clump_count=PAPER_CLUMPS,
        plate_clump_count=PAPER_CLUMPS,
        replicates=1,
        rayleigh_fraction=float(desc.settings.rayleigh_fraction),
        max_overlap_fraction=min(float(desc.settings.max_overlap_fraction), 0.5),
    )


def run_scene(
    path,
    overrides=(),
    *,
    fidelity=None,
    seed: int | None = None,
    out_dir=None,
    device: str = "cpu",
    progress=None,
    effects=None,
    conditions=None,
    strict: bool = True,
    hook=None,
):
    """Run the rig at ``path`` as written (its materials, ``overrides`` as ``PRIM.ATTR=VALUE``),
    through its stage list and measurement; ``fidelity``: a preset name or a
    :class:`Fidelity` (None: the file's own values). ``seed``: None for the stage's
    ``warpdem:seed``. Returns the :class:`~warpdem.procedures.run.ProcedureResult` (a free-flight
    rig: the :class:`~warpdem.procedures.rig_flight.FlightResult`; ``record``: what
    ``result.json`` holds, with ``fidelity_plan`` the preset's changes). ``strict``: as
    :func:`run_rig`; ``hook(run)``: called with the finished
    :class:`~warpdem.procedures.run.ProcedureRun` (its simulation, scene and frames)."""
    from warpdem.procedures.run import ProcedureRun

    overrides = list(overrides)
    user_sets = list(overrides)
    base, _ = load_description(path, overrides)
    plan, lines, preset = None, ["fidelity: none, the rig as written"], None
    if fidelity is not None:
        from warpdem.usd.fidelity import plan_fidelity

        preset = get_fidelity(fidelity)
        plan = plan_fidelity(base, preset, counts=False)
        lines = plan.lines
        overrides = plan.overrides + overrides
    desc, digest = load_description(path, overrides)
    loaded = usd_rig(desc, Path(path).resolve(), digest)
    run = ProcedureRun(
        "rig",
        None,
        preset or _as_written(desc),
        desc.seed if seed is None else int(seed),
        out_dir,
        progress,
        effects=effects,
        conditions=conditions,
        scene_builder=loaded.scene_builder,
        parameters=lambda _p: {"set": list(user_sets)},
        rules=loaded.rules,
        preset=preset,
        describe=lines,
    )
    result = run_rig(run, loaded, device, strict=strict)
    result.record["fidelity_plan"] = plan.to_dict() if plan is not None else None
    result.record["notes"] = list(desc.notes)
    if hook is not None:
        hook(run)
    return result
