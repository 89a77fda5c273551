"""The free-flight rigs' measurements (``WarpDemMeasurementAPI`` after a ``flight`` stage,
:mod:`warpdem.procedures.rig_flight`), with the records and pictures of the drop and throw
procedures (their ``result.json`` keys unchanged):

* ``rebound`` (the drop test): e_app = sqrt((z_apex - z_touch) / h) of each piece's centre of mass,
  z_touch = z_release - h (exact: the piece falls without turning), h its ``dropHeight``; per plate
  (``warpdem:measure:labels``) the mean ``restitution_<label>`` with its sample sd and standard
  error; ``drop.png``. A run that ends before a piece reached its plate fails;
* ``touchdown`` (the throw test): the touchdown distance x_touch - x_launch of each piece, the mean
  ``throw_distance_m`` with its sd and se, the ballistic range in vacuum of each piece
  (:func:`vacuum_range`: a warning when, with no body-force effect, a piece lands farther than
  ``vacuumTolerance`` from it), the pieces still in the air at the cap (a warning); ``throw.png``. A
  run in which no piece landed fails.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["measure_flight", "vacuum_range", "response_line", "GRAVITY"]

GRAVITY = 9.81
"""The packaged rigs' gravity [m/s^2] (a rig's own is its PhysicsScene's)."""


def vacuum_range(speed, elevation_rad, drop, gravity: float = GRAVITY) -> np.ndarray:
    """Ballistic range [m] of a launch at ``speed`` [m/s] and ``elevation_rad`` falling ``drop`` [m]
    (no air): x = v cos(e) (v sin(e) + sqrt(v^2 sin^2(e) + 2 g drop)) / g."""
    v = np.asarray(speed, dtype=float)
    e = np.asarray(elevation_rad, dtype=float)
    return _range(v * np.cos(e), v * np.sin(e), drop, gravity)


def _range(vx, vz, drop, gravity: float) -> np.ndarray:
    return vx * (vz + np.sqrt(vz * vz + 2.0 * gravity * np.asarray(drop))) / gravity


def _error(run, record: dict, error: str, strict: bool, responses) -> None:
    """A run the measurement cannot use: raise (strict), or record it with the responses NaN."""
    if strict:
        run.fail(record, error)
    for k in responses:
        record[k] = math.nan
    record["measurement_error"] = error
    run.say(f"not measured: {error}")


# --- rebound ----------------------------------------------------------------------------------------
def _tilts(state) -> np.ndarray:
    """The tilt of each piece's axis (the template's x) from the vertical [deg]: the placement's
    for an upright release, else from the orientation."""
    from scipy.spatial.transform import Rotation

    out = []
    for p in state.placed:
        if p.tilt_deg is not None:
            out.append(p.tilt_deg)
        else:
            axis_z = Rotation.from_quat(p.orientation).apply([1.0, 0.0, 0.0])[:, 2]
            out.append(np.degrees(np.arccos(np.clip(np.abs(axis_z), 0.0, 1.0))))
    return np.concatenate(out)


def _rebound(run, loaded, state, strict: bool) -> tuple[dict, Path | None]:
    m = loaded.description.measurement
    tr = state.tracker
    n = len(tr.apex)
    label_of = dict(zip(m.walls, m.labels))
    plate = [label_of[int(k)] for k in state.column("target")]
    tilt = _tilts(state)
    rise = np.maximum(tr.apex - tr.touch_z, 0.0)
    e_app = np.sqrt(rise / tr.drop)
    record = run.record(
        loaded,
        scene=loaded.scene_record(),
        pieces=n,
        plate=plate,
        tilt_deg=tilt.tolist(),
        release_z_m=tr.release_z.tolist(),
        touch_z_m=tr.touch_z.tolist(),
        apex_z_m=tr.apex.tolist(),
        e_app=e_app.tolist(),
        simulated_s=float(run.sim.time),
    )
    summary = []
    labels = np.asarray(plate)
    for label in m.labels:
        e = e_app[labels == label]
        record[f"restitution_{label}"] = float(e.mean())
        record[f"restitution_{label}_sd"] = float(e.std(ddof=1)) if len(e) > 1 else 0.0
        record[f"restitution_{label}_se"] = record[f"restitution_{label}_sd"] / math.sqrt(len(e))
        sd = record[f"restitution_{label}_sd"]
        summary.append(f"{label} plate e = {e.mean():.3f} +- {sd:.3f}")
    if not np.all(np.isfinite(tr.apex)):
        _error(run, record, "the run ended before the pieces reached the plate", strict, m.responses())
    run.say("drop: " + ", ".join(summary) + f" ({n} pieces)")
    picture = None
    if run.out is not None:
        pair = _pair_restitution(run, loaded)
        picture = _rebound_picture(run.out / "drop.png", labels, tilt, e_app, record, m.labels, pair)
    return record, picture


def _pair_restitution(run, loaded) -> dict:
    """label -> the restitution of the particle material with that plate's material in the scene."""
    desc, names = loaded.description, loaded.materials
    m = desc.measurement
    particle = names.get(desc.factories[0].material, desc.factories[0].material)
    out = {}
    for k, label in zip(m.walls, m.labels):
        wall = names.get(desc.walls[k].material, desc.walls[k].material)
        out[label] = float(run.scene.interaction(particle, wall).restitution)
    return out


def _rebound_picture(path: Path, plate, tilt_deg, e_app, record, labels, pair) -> Path:
    """Each piece's apparent restitution against its tilt, per plate, with the plates' means and
    the pair restitution set in the scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for p, label in enumerate(labels):
        sel = plate == label
        ax.scatter(tilt_deg[sel], e_app[sel], s=16, color=f"C{p}", label=f"on the {label} plate")
        ax.axhline(record[f"restitution_{label}"], color=f"C{p}", ls="--", lw=1)
        ax.axhline(pair[label], color=f"C{p}", ls=":", lw=1)
    ax.set_xlabel("tilt of the piece's axis from the vertical [deg]")
    ax.set_ylabel("apparent restitution e_app [-]")
    ax.set_title(
        f"drop test, seed {record['seed']}: dashed = means, dotted = the scene's pair restitution", fontsize=9
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    from warpdem.io.records import save_figure

    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


# --- touchdown --------------------------------------------------------------------------------------
def _touchdown(run, loaded, state, strict: bool) -> tuple[dict, Path | None]:
    m = loaded.description.measurement
    (stage,) = loaded.description.stages
    tr = state.tracker
    n = len(tr.x)
    g = state.gravity
    pos, vel = state.column("position"), state.column("velocity")
    launched = all(p.speed is not None for p in state.placed)
    if launched:
        speed = state.column("speed")
        elev = state.column("elevation")
    else:
        speed = np.linalg.norm(vel, axis=1)
        elev = np.arctan2(vel[:, 2], np.hypot(vel[:, 0], vel[:, 1]))
    landed = np.isfinite(tr.x)
    d = tr.x[landed] - pos[landed, 0]
    vac = _range(vel[:, 0], vel[:, 2], tr.drop, g)
    record = run.record(
        loaded,
        scene=loaded.scene_record(),
        pieces=n,
        landed=int(landed.sum()),
        launch={
            "speed_m_s": speed.tolist(),
            "elevation_deg": np.degrees(elev).tolist(),
            "drop_m": tr.drop.tolist(),  # fall of each piece's lowest point to the ground
        },
        touchdown_x_m=[None if not ok else float(x) for ok, x in zip(landed, tr.x, strict=True)],
        touchdown_time_s=[None if not ok else float(t) for ok, t in zip(landed, tr.t, strict=True)],
        vacuum_distance_m=vac.tolist(),
        check_interval_s=state.interval * run.sim.dt,
    )
    if not landed.any():
        error = f"no piece touched the ground within the time cap of {stage.cap:g} s"
        _error(run, record, error, strict, m.responses() + ("vacuum_distance_mean_m", "max_vacuum_deviation"))
        return record, None
    record["throw_distance_m"] = float(d.mean())
    record["throw_distance_sd_m"] = float(d.std(ddof=1)) if len(d) > 1 else 0.0
    record["throw_distance_se_m"] = record["throw_distance_sd_m"] / math.sqrt(len(d))
    record["vacuum_distance_mean_m"] = float(vac[landed].mean())
    record["distance_over_vacuum"] = float(d.mean() / vac[landed].mean())
    if not landed.all():
        msg = (
            f"throw test (seed {run.seed}): {int((~landed).sum())} of {n} pieces were still in the air "
            f"after {stage.cap:g} s; the mean is over the {int(landed.sum())} that landed"
        )
        record["warnings"].append(msg)
        run.say(msg)
    body_forces = [e for e in run.effects if e.get("kind") == "body"]
    ok = vac[landed] > 0
    worst = float(np.max(np.abs(d[ok] / vac[landed][ok] - 1.0))) if ok.any() else math.nan
    record["max_vacuum_deviation"] = worst
    if not body_forces and worst > m.tolerance:
        msg = (
            f"throw test (seed {run.seed}): with no body force a piece landed {worst:.1%} away from its "
            f"ballistic range (expected within {m.tolerance:.0%}: a collision in flight?)"
        )
        record["warnings"].append(msg)
        run.say(msg)
    run.say(
        f"throw: {int(landed.sum())}/{n} pieces landed, touchdown {d.mean():.3f} +- "
        f"{record['throw_distance_sd_m']:.3f} m (vacuum {record['vacuum_distance_mean_m']:.3f} m)"
    )
    picture = None
    if run.out is not None:
        picture = _touchdown_picture(run.out / "throw.png", tr.x, pos[:, 1], vac, record)
    return record, picture


def _touchdown_picture(path: Path, x_touch, lane_y, vac, record) -> Path:
    """Touchdown points (x along the throw, y the lane) with the ballistic ranges and the mean."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.scatter(vac, lane_y, marker="|", color="0.6", label="ballistic range (no air)")
    ok = np.isfinite(x_touch)
    ax.scatter(x_touch[ok], lane_y[ok], s=14, color="C0", label="touchdown")
    ax.axvline(
        record["throw_distance_m"], color="C0", ls="--", label=f"mean {record['throw_distance_m']:.2f} m"
    )
    ax.set_xlabel("distance along the throw [m]")
    ax.set_ylabel("lane [m]")
    ax.set_title(f"throw test, seed {record['seed']}: {record['landed']}/{record['pieces']} landed")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    from warpdem.io.records import save_figure

    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


# --- the measurement --------------------------------------------------------------------------------
def response_line(record: dict) -> str:
    """One line of a flight rig's responses from its record (``warpdem simulate`` prints it)."""
    m = (record.get("scene") or {}).get("measurement") or {}
    if m.get("instrument") == "rebound":
        parts = [f"restitution_{lb} {record[f'restitution_{lb}']:.4f}" for lb in m["labels"]]
    else:
        landed = f"{record['landed']}/{record['pieces']} landed"
        parts = [f"throw_distance_m {record['throw_distance_m']:.4f} ({landed})"]
    return ", ".join(parts) + " (result.json)"


def measure_flight(run, loaded, state, *, strict: bool = True):
    """The measurement of a flight rig's run (``state``: what
    :func:`~warpdem.procedures.rig_flight.run_flight` left): the record, ``result.json`` and the
    picture written into the run folder; returns the
    :class:`~warpdem.procedures.rig_flight.FlightResult`."""
    from warpdem.io.records import write_json
    from warpdem.procedures.rig_flight import FlightResult

    m = loaded.description.measurement
    picture = None
    if m is None:
        record = run.record(loaded, scene=loaded.scene_record(), pieces=int(run.sim.model.body_count))
        _error(run, record, "the rig has no measurement", strict, ())
    elif m.instrument == "rebound":
        record, picture = _rebound(run, loaded, state, strict)
    else:
        record, picture = _touchdown(run, loaded, state, strict)
    if run.out is not None:
        record["files"] = {"frames": "frames.npz", "picture": picture.name if picture is not None else None}
        write_json(run.out / "result.json", record)
    return FlightResult(record, run.out, run.stages, run.warnings, picture)
