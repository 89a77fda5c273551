"""The study's simulations as :class:`warpdem.run.RunSpec` procedures (``f(params, fidelity, seed,
out_dir, device) -> dict``). All of them live in this one file so that the run cache's code
version (the warpdem sources plus this file's content) covers every line that computes a result.

- :func:`cylinder_lift`, :func:`plate_draw`: the angle-of-repose tests of
  :mod:`warpdem.procedures`, with the study's changes to a fidelity preset passed in
  ``params["_fidelity"]`` (a dict of :class:`~warpdem.procedures.Fidelity` fields, e.g.
  ``{"clump_count": 300}``; hashed with the run like any parameter, and recorded in its result);
- :func:`throwing_machine`: the throwing test (section 3.7) as the DEM of the whole machine (the
  triangle-mesh auger, housing and paddles of ``assets/throwing_machine.usda``, its uniformity
  measurement too), :func:`warpdem.procedures.throwing.run_throwing`: Table 14 at the quick and
  paper fidelities (``throw_model = "machine"``);
- :func:`throwing`: a **simplified ejection model** of the machine, not a DEM of the auger, labelled
  as such wherever it is used: Table 14 at smoke and in the tests (``throw_model = "ejection"``,
  minutes cheaper). See :func:`throwing` for what it keeps and drops.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

__all__ = ["cylinder_lift", "plate_draw", "throwing", "throwing_machine", "study_fidelity", "THROW_DEFAULTS"]


def study_fidelity(name: str, overrides: dict | None):
    """The procedures' preset ``name`` with the study's ``overrides`` (renamed ``name*`` when any)."""
    from warpdem.fidelity import with_overrides

    return with_overrides(name, overrides)


def _split(params: dict) -> tuple[dict, dict]:
    """(material parameters, study options): keys starting with ``_`` are options."""
    phys = {k: v for k, v in params.items() if not k.startswith("_")}
    opts = {k[1:]: v for k, v in params.items() if k.startswith("_")}
    return phys, opts


def _angle_test(run, params, fidelity, seed, out_dir, device) -> dict:
    from warpdem.io.records import json_ready

    phys, opts = _split(params)
    fid = study_fidelity(fidelity, opts.get("fidelity"))
    record = json_ready(run(phys, fid, seed, out_dir, device).to_dict())
    record["study_fidelity_overrides"] = dict(opts.get("fidelity") or {})
    return record


def cylinder_lift(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
    """The paper's cylinder-lifting test (:func:`warpdem.procedures.run_cylinder_lift`)."""
    from warpdem.procedures import run_cylinder_lift

    return _angle_test(run_cylinder_lift, params, fidelity, seed, out_dir, device)


def plate_draw(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
    """The plate-drawing test (:func:`warpdem.procedures.run_plate_draw`)."""
    from warpdem.procedures import run_plate_draw

    return _angle_test(run_plate_draw, params, fidelity, seed, out_dir, device)


def throwing_machine(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
    """The paper's throwing test on the **DEM of the whole machine**
    (:func:`warpdem.procedures.throwing.run_throwing` on ``assets/throwing_machine.usda``: the
    stalks fed at the paper's 8 kg over 10 s into the triangle-mesh auger, conveyed, struck by the
    paddles and thrown while the machine travels at 8 km/h; the uniformity measured on where they
    land). ``params``: the paper's factors; ``params["_throw"]``: ``point_length`` (m or
    ``"auto"``), the ejection model's other settings ignored (the stalks' shear modulus is the
    fidelity preset's, not below the asset's minimum of 2e8 Pa). Returns run_throwing's record with
    the keys the study reads for either model (``points``, ``mean_pct``, ``pieces``, ``n_landed``,
    ...)."""
    from warpdem.procedures.throwing import run_throwing

    phys, opts = _split(params)
    cfg = dict(opts.get("throw") or {})
    rec = run_throwing(phys, fidelity, seed, out_dir, device, point_length=cfg.get("point_length", "auto"))
    u = rec["uniformity"]
    rec.update(
        {
            "procedure": "throwing (DEM of the machine, warpdem.procedures.throwing)",
            "points": list(rec["uniformity_pct"]),
            "mean_pct": float(rec["mean_uniformity_pct"]),
            "pieces": int(u["n_total"]),
            "feed_mass_kg": float(sum(r["mass_kg"] for r in rec["release"])),
            "n_landed": int(u["n_landed"]),
            "n_airborne": int(u["n_airborne"]),
            "n_moving": int(u["n_moving"]),
            "simulated_seconds": float(rec["simulated_time_s"]),
            "files": {"frames": "frames.npz", "landing_map": "landing.png"},
        }
    )
    return rec


# --- the throwing machine: simplified ejection model ------------------------------------------

THROW_DEFAULTS = {
    # the paper's working parameters (section 3.7)
    "forward_speed": 8.0 / 3.6,  # 8 km/h [m/s]
    "auger_speed_rpm": 1000.0,
    "feed_mass": 8.0,  # [kg]
    "work_time": 10.0,  # [s]
    # the auger of assets/throwing_machine.usda (docs/rigs.md §3; the paper gives no dimensions)
    "auger_tip_radius": 0.125,  # OD 250 mm [m]
    "auger_shaft_radius": 0.030,  # [m]
    "axis_height": 0.60,  # [m]
    "outlet_y": 2.2,  # the auger's open end, across the travel [m]
    # the ejection assumptions (not from the paper: stated in the report)
    "azimuth_deg": [-15.0, 15.0],  # exit direction from +y (sideways), towards +x, uniform
    "elevation_deg": [-10.0, 20.0],  # exit direction above the horizontal, uniform
    # air and ground
    "drag_coefficient": 1.1,  # broadside cylinder (docs/rigs.md §3)
    "air_density": 1.2,  # [kg/m^3]
    "soil": {"density": 1600.0, "poisson": 0.3, "shear_modulus": 1e7},  # assets/materials.usda
    "stalk_soil": {"friction": 0.5, "rolling_friction": 0.1, "restitution": 0.3},  # materials.usda
    # numerics
    "shear_modulus": 1e7,  # stalk [Pa] (the study fidelity sets it)
    "rayleigh_fraction": 0.3,  # time step / Rayleigh time: a dilute spray, impacts only
    "max_overlap_fraction": 0.4,  # overlap guard (impacts at up to 13 m/s on soft soil)
    "skin": 0.02,  # Verlet skin [m]: pieces fly at up to 16 m/s, a 2 mm skin would rebuild every step
    "lane_capacity": 100,  # pieces launched side by side per lane (see throwing())
    "lane_spacing": 40.0,  # [m] between lanes
    "frame_interval": 0.1,  # [s]
    "rest_speed": 0.05,  # [m/s] (warpdem.measure.uniformity's default)
    "time_cap": 3.0,  # [s] after the launch; pieces still sliding then are measured where they are
}
"""Settings of :func:`throwing`; ``params["_throw"]`` overrides any of them."""


def _random_quaternions(rng, n: int) -> np.ndarray:
    """Uniformly random rotations (x, y, z, w) (Shoemake)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    return np.column_stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ]
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` [n, k, 3] by quaternions ``q`` [n, 4] (x, y, z, w)."""
    u, w = q[:, None, :3], q[:, None, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _draw_launch(t_rel: float, cfg: dict, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position [3], velocity [3] and orientation (x, y, z, w) of one piece released at ``t_rel``
    (see :func:`throwing`)."""
    omega = cfg["auger_speed_rpm"] * 2.0 * np.pi / 60.0
    speed = omega * rng.uniform(cfg["auger_shaft_radius"], cfg["auger_tip_radius"])
    az = math.radians(rng.uniform(*cfg["azimuth_deg"]))
    el = math.radians(rng.uniform(*cfg["elevation_deg"]))
    direction = np.array([math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)])
    vel = speed * direction + np.array([cfg["forward_speed"], 0.0, 0.0])
    R = cfg["auger_tip_radius"]
    pos = np.array([cfg["forward_speed"] * t_rel + rng.uniform(-R, R), cfg["outlet_y"], cfg["axis_height"]])
    return pos, vel, _random_quaternions(rng, 1)[0]


def _launch(templates, kinds, cfg, rng):
    """Release time, lane, position, velocity and orientation of every piece.

    All pieces are launched at t = 0 from where the outlet was at their release time, in lanes
    (round robin in release order) ``lane_spacing`` apart across the travel; a piece too close to
    one already placed in its lane is drawn again (release angle, speeds, orientation; at most 50
    tries), so that no two pieces start overlapping."""
    from scipy.spatial import cKDTree

    n = len(kinds)
    t_rel = np.sort(rng.uniform(0.0, cfg["work_time"], n))
    lanes = max(1, math.ceil(n / cfg["lane_capacity"]))
    lane = np.arange(n) % lanes
    offsets = [np.asarray(t.offsets, dtype=float) for t in templates]
    reach = 2.0 * max(float(np.max(t.radii)) for t in templates) + 1e-3
    pos, vel, quat = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4))
    placed: list[list[np.ndarray]] = [[] for _ in range(lanes)]
    retries = 0
    for i in range(n):
        recent = placed[lane[i]][-40:]  # release order: only recent pieces are near
        tree = cKDTree(np.vstack(recent)) if recent else None
        for _attempt in range(50):
            p, v, q = _draw_launch(float(t_rel[i]), cfg, rng)
            centres = p + _rotate(q[None], offsets[kinds[i]][None])[0]
            if tree is None or not np.any(tree.query_ball_point(centres, reach, return_length=True)):
                break
            retries += 1
        else:
            raise RuntimeError(f"throwing: piece {i} overlaps its neighbours after 50 tries")
        pos[i], vel[i], quat[i] = p, v, q
        placed[lane[i]].append(centres)
    return t_rel, lane, lanes, pos, vel, quat, retries


def throwing(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
    """Simplified ejection model of the stalk-throwing machine at the paper's working parameters.

    **What it is.** The machine travels +x at 8 km/h for 10 s and throws 8 kg of the five stalk
    pieces (20 % each length, the study's material parameters) sideways (+y) out of the auger's
    open end (``assets/throwing_machine.usda``: axis 0.6 m above the ground, outlet at y = 2.2 m).
    Each piece is released at a time drawn uniformly over the 10 s, from where the outlet is then
    (x jittered over the auger's 250 mm diameter), with the velocity of the machine plus

        speed    uniform in [omega r_shaft, omega R] = [3.1, 13.1] m/s at 1000 r/min (a piece
                 leaves the flight at any radius between the 30 mm shaft and the 125 mm tip);
        azimuth  uniform within +-15 deg of +y (the flight's helix scatters it along the travel);
        elevation uniform in [-10, +20] deg above the horizontal (docs/rigs.md §3: a near-horizontal
                 launch at tip speed from 0.6 m throws 2.5-4.5 m, the spreads of such machines).

    It flies under gravity with the engine's quadratic air drag (C_d 1.1 on the volume-equivalent
    sphere, ``scene.add_effect("air_drag")``) onto a soil plane (the assumed soil and stalk-soil
    values of ``assets/materials.usda``), where the DEM makes it bounce, slide and roll to rest.

    **What it is not.** No auger or trough is simulated here (the machine's DEM is
    :mod:`warpdem.procedures.throwing`): the flights' conveying, the pieces' collisions in the trough and
    with the steel play no part, so the calibrated stalk-steel parameters do not act and the stalk-stalk
    ones hardly (the pieces rarely meet). The release distribution above is an assumption, not a result,
    and it sets the spread. Pieces are independent in flight and on the ground (8 kg over about 22 m x 5 m
    covers about 1 % of it), which lets all of them be launched at t = 0 from where the outlet was at
    their release time, in lanes ``lane_spacing`` apart across the travel so that none starts overlapping
    another (landings are shifted back from their lane); the simulated time is then one flight and the
    settling (``time_cap`` at most), not 10 s.

    The run folder holds ``frames.npz`` (ground frame: lanes shifted back), ``landing_map.png``
    and ``result.json``.
    """
    from warpdem.engine import Simulation
    from warpdem.io.frames import FrameRecorder
    from warpdem.io.records import json_ready, run_environment, write_json
    from warpdem.procedures import stalk_scene
    from warpdem.scene import Material, Plane

    wall0 = time.perf_counter()
    phys, opts = _split(params)
    cfg = {**THROW_DEFAULTS, **(opts.get("throw") or {})}
    unknown = sorted(set(opts.get("throw") or {}) - set(THROW_DEFAULTS))
    if unknown:
        raise ValueError(f"throwing: unknown settings {unknown}; expected some of {sorted(THROW_DEFAULTS)}")
    rng = np.random.default_rng(seed)
    scene, tpl = stalk_scene(
        phys, shear_modulus=cfg["shear_modulus"], seed=seed, rayleigh_fraction=cfg["rayleigh_fraction"]
    )
    scene.settings.max_overlap_fraction = cfg["max_overlap_fraction"]
    scene.settings.skin = cfg["skin"]
    templates = [scene.templates[k] for k in tpl]
    scene.add_material(Material("soil", **cfg["soil"]))
    scene.set_interaction("stalk", "soil", **cfg["stalk_soil"])
    scene.add_effect("air_drag", drag_coefficient=cfg["drag_coefficient"], air_density=cfg["air_density"])
    scene.add_wall(Plane(material="soil", name="ground"))

    from warpdem.clumps import mass_properties

    density = scene.materials[scene.material_index("stalk")].density
    masses = np.array([mass_properties(t, density).mass for t in templates])
    n = max(1, int(round(cfg["feed_mass"] / masses.mean())))
    kinds = rng.integers(0, len(templates), n)
    t_rel, lane, n_lanes, pos, vel, quat, retries = _launch(templates, kinds, cfg, rng)
    lane_y = lane * cfg["lane_spacing"]
    pos[:, 1] += lane_y
    scene.add_bodies(np.asarray(tpl)[kinds], pos, "stalk", orientations=quat, velocities=vel)

    sim = Simulation(scene, device=device)
    frames = FrameRecorder(sim)
    frames.record()
    radii = sim.sphere_radii()
    ground_height = 2.0 * float(radii.max())
    state = {"next": cfg["frame_interval"], "rest": False}

    def check(_sim, diag) -> bool:
        if diag.time >= state["next"] - 0.5 * sim.dt:
            frames.record()
            state["next"] += cfg["frame_interval"]
        p, v = sim.body_positions(), sim.body_velocities()
        down = p[:, 2] < ground_height
        slow = np.linalg.norm(v, axis=1) < cfg["rest_speed"]
        state["rest"] = bool(np.all(down & slow))
        return state["rest"]

    sim.run(cfg["time_cap"], callback=check, interval=max(1, int(round(0.02 / sim.dt))))
    frames.record()
    arrays = frames.arrays()
    # back to the ground frame: each lane shifted to y = 0
    body_shift = lane_y
    arrays["body_pos"][:, :, 1] -= body_shift[None, :]
    sphere_body = arrays["sphere_body"]
    arrays["sphere_pos"][:, :, 1] -= body_shift[sphere_body][None, :].astype(arrays["sphere_pos"].dtype)

    from warpdem.io.frames import save_frames
    from warpdem.measure.uniformity import find_landings, landing_map, throwing_uniformity

    landing = find_landings(
        arrays["body_pos"],
        arrays["body_vel"],
        height=ground_height,
        speed=cfg["rest_speed"],
        mass=arrays["body_mass"],
    )
    outlet = float(cfg["outlet_y"])
    record = {
        "procedure": "throwing (simplified ejection model)",
        "seed": int(seed),
        "fidelity": fidelity,
        "parameters": phys,
        "settings": cfg,
        "pieces": int(n),
        "pieces_per_template": {
            t.name: int(c) for t, c in zip(templates, np.bincount(kinds, minlength=len(templates)))
        },
        "feed_mass_kg": float(arrays["body_mass"].sum()),
        "lanes": int(n_lanes),
        "placement_retries": int(retries),
        "simulated_seconds": float(sim.time),
        "at_rest": state["rest"],
        "n_landed": int(landing.landed.sum()),
        "n_airborne": landing.n_airborne,
        "n_moving": landing.n_moving,
        "release_time_s": {"min": float(t_rel.min()), "max": float(t_rel.max())},
        "launch_speed_m_s": {
            "mean": float(np.linalg.norm(vel, axis=1).mean()),
            "max": float(np.linalg.norm(vel, axis=1).max()),
        },
        "environment": run_environment(sim),
    }
    out = Path(out_dir) if out_dir is not None else None
    try:
        uni = throwing_uniformity(
            landing.position[landing.landed],
            landing.mass[landing.landed],
            travel_axis="x",
            outlet=outlet,
            n_airborne=landing.n_airborne,
            n_moving=landing.n_moving,
            mass_source="body_mass",
        )
        record["uniformity"] = uni.to_dict()
        record["points"] = [float(y) for y in uni.points]
        record["mean_pct"] = float(uni.mean_pct)
        if out is not None:
            landing_map(uni, out / "landing_map.png", title=None)
    except Exception as exc:  # reported with the run, the study flags it
        record["uniformity_error"] = f"{type(exc).__name__}: {exc}"
    record["wall_seconds"] = time.perf_counter() - wall0
    if out is not None:
        save_frames(out / "frames.npz", arrays)
        record["files"] = {"frames": "frames.npz", "landing_map": "landing_map.png"}
        write_json(out / "result.json", record)
    return json_ready(record)
