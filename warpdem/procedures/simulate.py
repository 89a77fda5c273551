"""Run a USD scene through its procedure: load it (with ``--set`` overrides and a fidelity preset),
fill, settle until at rest when the stage asks for it (the rest criterion and the settling loop of
every stage runner: :func:`warpdem.procedures.stages.settle`), start the motions that wait for
rest, run on, and write the frames and ``run.json``. :func:`simulate` is ``warpdem simulate`` (the
command is a thin wrapper, :mod:`warpdem.commands.simulate`) and the simulation of every procedure
built on a USD asset (:mod:`warpdem.procedures.throwing`).

Outputs in ``out``: ``frames.npz`` (:mod:`warpdem.io.frames`), ``frames.usdc`` (a PointInstancer
animation), ``vtk/particles.pvd`` + ``vtk/particles_NNNNNN.vtp`` (ParaView), and ``run.json``:
scene, overrides, fidelity (the preset and what it changed, :mod:`warpdem.usd.fidelity`), seed,
device, warpdem/warp/usd versions, dt, T_R, steps, simulated and wall time, final kinetic
energy, the procedure's rest time, notes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from warpdem.io.records import write_atomically

__all__ = ["simulate", "FORMATS"]

FORMATS = ("npz", "usd", "vtk")
"""Frame formats :func:`simulate` can write."""


def simulate(
    scene_path,
    overrides=(),
    *,
    out=None,
    device: str = "cpu",
    seed: int | None = None,
    formats=FORMATS,
    progress=None,
    fidelity=None,
) -> dict:
    """Load ``scene_path`` with ``overrides``, run it on ``device`` and write the frames and
    ``run.json`` into ``out``; returns the summary (the content of run.json). ``progress`` is
    called with one line of text at each phase. ``fidelity`` (``"smoke"``, ``"quick"``,
    ``"paper"`` or a :class:`~warpdem.fidelity.Fidelity`) applies a preset as overrides
    before ``overrides`` (:mod:`warpdem.usd.fidelity`); None runs the stage as written."""
    import warnings

    from warpdem.engine import Simulation
    from warpdem.errors import InputError
    from warpdem.io.frames import FrameRecorder
    from warpdem.usd import load_scene
    from warpdem.usd.motion import shift_motion

    say = progress or (lambda _s: None)
    formats = tuple(formats)
    unknown = sorted(set(formats) - set(FORMATS))
    if unknown:
        raise InputError(f"--formats {','.join(formats)}: unknown {unknown}; choose from {list(FORMATS)}")
    t_start = time.perf_counter()
    from warpdem.usd import load_stage

    if load_stage(scene_path, overrides).is_rig:  # a test rig: its stage list and measurement
        return _simulate_rig(scene_path, overrides, out, device, seed, formats, say, fidelity, t_start)
    plan = None
    all_overrides = list(overrides)
    if fidelity is not None:
        from warpdem.errors import SceneError
        from warpdem.usd import load_stage
        from warpdem.usd.fidelity import plan_fidelity

        try:
            plan = plan_fidelity(load_stage(scene_path, overrides), fidelity)
        except SceneError as exc:
            raise InputError(f"--fidelity {fidelity!r}: {exc.allowed}") from None
        for line in plan.lines:
            say(line)
        all_overrides = plan.overrides + all_overrides
    loaded = load_scene(scene_path, all_overrides, seed=seed)
    scene, proc = loaded.scene, loaded.procedure
    out = Path(out) if out is not None else Path("runs") / Path(scene_path).stem
    notes = list(loaded.notes)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = Simulation(scene, device=device)
    notes += [str(w.message) for w in caught]
    t_built = time.perf_counter()
    dt = sim.dt
    frame_steps = max(1, int(round(loaded.output_interval / dt)))
    say(
        f"{scene_path}: {sim.model.body_count} clumps, {sim.model.sphere_count} spheres, "
        f"{sim.model.wall_count} walls on {sim.model.device}; dt = {dt:.4g} s "
        f"({dt / sim.model.rayleigh_time:.0%} of T_R = {sim.model.rayleigh_time:.4g} s), "
        f"a frame every {frame_steps} steps"
    )
    rec = FrameRecorder(sim)
    rec.record()
    last = {"frame": 0}

    def tick(s) -> None:
        if s.solver.steps - last["frame"] >= frame_steps:
            rec.record()
            last["frame"] = s.solver.steps

    def record(s, diag):
        tick(s)
        return False

    rest = {"rest_time": None, "at_rest": None}
    threshold = None
    t_run = time.perf_counter()
    if proc.active:
        from warpdem.procedures.stages import rest_energy_scale, settle

        # the rest criterion of every stage runner (warpdem.procedures.stages.settle): kinetic
        # energy per clump below ratio * m g d at `rest_checks` checks in a row
        threshold = proc.rest_energy_ratio * rest_energy_scale(sim)
        say(
            f"settling until the kinetic energy per clump < {threshold:.3g} J at {proc.rest_checks} checks "
            f"in a row ({proc.settle_min_time:g}-{proc.settle_max_time:g} s)"
        )
        result = settle(
            sim,
            cap=proc.settle_max_time,
            threshold=threshold,
            check_interval=proc.check_interval,
            min_time=proc.settle_min_time,
            consecutive=proc.rest_checks,
            warn=False,
            on_tick=tick,
            tick_steps=frame_steps,
        )
        rest["rest_time"] = sim.time
        rest["at_rest"] = result.converged
        if not rest["at_rest"]:
            notes.append(
                "the fill was not at rest after warpdem:procedure:settleMaxTime = "
                f"{proc.settle_max_time:g} s; the triggered motions started anyway"
            )
        say(
            f"t = {sim.time:.4g} s: starting {len(proc.triggered)} triggered motion(s), "
            f"{proc.after_rest_time:g} s more"
        )
        for k, motion in proc.triggered:
            wall = scene.walls[k]
            wall.motion = shift_motion(motion, sim.time)
            sim.update_wall(k, wall)
        sim.run(proc.after_rest_time, record, frame_steps)
    else:
        say(f"running {scene.settings.end_time:g} s")
        sim.run(scene.settings.end_time, record, frame_steps)
    if last["frame"] != sim.solver.steps:
        rec.record()
    t_done = time.perf_counter()
    final = sim.solver.diagnostics()
    out.mkdir(parents=True, exist_ok=True)
    outputs = _write_frames(out, rec.arrays(), sim, scene, scene_path, formats)
    summary = {
        "scene": str(scene_path),
        "overrides": loaded.description.overrides,
        "user_overrides": list(overrides),
        "fidelity": plan.to_dict() if plan is not None else None,
        "seed": scene.seed,
        **_run_facts(sim, dt),
        "frames": len(rec),
        "output_interval": loaded.output_interval,
        "rest_time": rest["rest_time"],
        "at_rest": rest["at_rest"],
        "rest_threshold_per_clump_J": threshold if proc.active else None,
        "final_kinetic_energy": final.kinetic_energy,
        "final_contacts": final.contacts,
        "wall_time_s": {
            "load": t_built - t_start,
            "run": t_done - t_run,
            "total": time.perf_counter() - t_start,
        },
        "sphere_steps_per_s": sim.model.sphere_count * sim.solver.steps / max(t_done - t_run, 1e-9),
        "outputs": outputs,
        "notes": notes,
        "releases": [r.to_dict() for r in getattr(loaded, "releases", [])],
    }
    _write_json(out / "run.json", summary)
    summary["outputs"]["run"] = str(out / "run.json")
    return summary


def _simulate_rig(scene_path, overrides, out, device, seed, formats, say, fidelity, t_start) -> dict:
    """:func:`simulate` of a test rig (a stage with a stage list, :mod:`warpdem.usd.rig`): the
    stages and the measurement through :func:`warpdem.procedures.rig.run_scene` (the stage runner
    of the procedures), the frames at the stages' ends and while a wall moves; ``run.json`` holds
    the run's record under ``procedure`` (the measured angle, or ``measurement_error``)."""

    from warpdem.procedures.rig import run_scene

    out = Path(out) if out is not None else Path("runs") / Path(scene_path).stem
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    t_run = time.perf_counter()
    result = run_scene(
        scene_path,
        overrides,
        fidelity=fidelity,
        seed=seed,
        out_dir=out,
        device=device,
        progress=say,
        strict=False,
        hook=lambda run: done.update(run=run),
    )
    t_done = time.perf_counter()
    run = done["run"]
    sim, rec = run.sim, result.record
    outputs = _write_frames(out, run.frames.arrays(), sim, run.scene, scene_path, formats)
    outputs["result"] = str(out / "result.json")
    final = sim.solver.diagnostics()
    stages = rec.get("stages", [])
    plan = rec.get("fidelity_plan")
    summary = {
        "scene": str(scene_path),
        "overrides": (plan["overrides"] if plan else []) + list(overrides),
        "user_overrides": list(overrides),
        "fidelity": plan,
        "seed": run.seed,
        **_run_facts(sim, sim.dt),
        "frames": len(run.frames),
        "stages": [{k: s[k] for k in ("name", "end_time", "converged")} for s in stages],
        "rest_time": stages[0]["end_time"] if stages else None,
        "at_rest": stages[0]["converged"] if stages else None,
        "angle_deg": rec.get("angle_deg"),
        "measurement_error": rec.get("measurement_error"),
        "final_kinetic_energy": final.kinetic_energy,
        "final_contacts": final.contacts,
        "wall_time_s": {"run": t_done - t_run, "total": time.perf_counter() - t_start},
        "sphere_steps_per_s": sim.model.sphere_count * sim.solver.steps / max(t_done - t_run, 1e-9),
        "outputs": outputs,
        "notes": list(rec.get("notes", [])),
        "warnings": rec.get("warnings", []),
        "procedure": rec,
    }
    _write_json(out / "run.json", summary)
    summary["outputs"]["run"] = str(out / "run.json")
    return summary


def _write_frames(out: Path, frames: dict, sim, scene, scene_path, formats) -> dict:
    """``frames`` (a recorder's arrays, completed with the model's template frames) written into
    ``out`` in each of ``formats``; the written paths by format."""
    import numpy as np

    frames["body_template_quat"] = np.asarray(sim.model.body_template_quat)
    frames["body_template_com"] = np.asarray(sim.model.body_template_com)
    outputs = {}
    if "npz" in formats:
        from warpdem.io.frames import save_frames

        outputs["npz"] = str(save_frames(out / "frames.npz", frames))
    if "usd" in formats:
        from warpdem.usd import write_frames_usd

        doc = f"warpdem simulate {scene_path}"
        outputs["usd"] = str(write_frames_usd(out / "frames.usdc", frames, scene, doc=doc))
    if "vtk" in formats:
        from warpdem.io.vtk import write_frames_vtk

        outputs["vtk"] = str(write_frames_vtk(out / "vtk", frames))
    return outputs


def _run_facts(sim, dt: float) -> dict:
    """The part of ``run.json`` that describes the simulation ``sim`` ran with time step ``dt``:
    device, versions, time scales, steps, simulated time, bodies, spheres, walls."""
    from warpdem.io.records import versions
    from warpdem.usd import usd_version

    env = {**versions(), "usd": usd_version()}
    return {
        "device": str(sim.model.device),
        "versions": env,
        "warpdem_version": env["warpdem"],
        "dt": dt,
        "rayleigh_time": sim.model.rayleigh_time,
        "dt_over_rayleigh": dt / sim.model.rayleigh_time,
        "hertz_time": sim.model.hertz_time,
        "steps": sim.solver.steps,
        "simulated_time": sim.time,
        "bodies": sim.model.body_count,
        "spheres": sim.model.sphere_count,
        "walls": sim.model.wall_names,
    }


def _write_json(path: Path, data: dict) -> None:
    write_atomically(path, json.dumps(data, indent=1, default=str))
