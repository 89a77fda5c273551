"""The LIGGGHTS peer case rebuilt in warpdem: the same pile, measured by the same warpdem code.

    python studies/benchmarks/liggghts_angle.py [--out OUT] [--rolling cdt] [--also-standard]
        [--liggghts-post DIR | --no-liggghts] [--device cpu] [--smoke]

The peer (``docs/liggghts_peer.md``) pours 3000 spheres of
10 mm (1170 kg/m^3, E = 2.7e7 Pa, nu = 0.35) into a 0.70 m steel fill tube of inner radius 60 mm,
settles them for 1.0 s, swaps the tube for the 240 mm cylinder (same wall), settles 0.2 s, lifts the
cylinder at 50 mm/s for 5 s (0.25 m) and lets the pile settle for 1 s: 7.2 s, dt = 3.6e-5 s,
200,001 steps. Contact law on both sides: Hertz normal with restitution damping, Mindlin tangential
history spring with Coulomb cap, mu_s = 0.40 (both pairs), e = 0.5, and the rolling friction
LIGGGHTS calls ``cdt``: a constant torque mu_r F_n,el R* opposing the *relative* angular velocity
(its normal part removed), lever R* = R/2 for sphere pairs and R for the walls, mu_r = 0.07
(sphere-sphere) and 0.075 (sphere-steel). warpdem runs it with ``SolverSettings(rolling_model="cdt")``
(``warpdem.engine.contact``); ``--also-standard`` reruns it with EDEM's "standard" law (the torque
opposes each body's own spin, lever = distance to the contact point, R), to show what the rolling
variant does to the angle.

Differences that remain: the LIGGGHTS tube is a faceted mesh (96 facets, 32 um sag), warpdem's an
analytic shell; the LIGGGHTS domain deletes spheres that roll past |x| or |y| = 0.3 m (about one),
warpdem's platform is infinite and the measurement leaves out spheres beyond 0.3 m of the axis; the
insertion is random on both sides (same region, same count, same -0.5 m/s start), not the same
positions. DEM piles are chaotic, so only statistics (the angle) can agree, not particle paths.

Measurement (``warpdem.measure.repose``) of both final states, identical settings: spheres whose
centre is above z = 0.245 m (stuck in or on the lifted cylinder, the peer's ``--zmax 0.245``) or
farther than 0.3 m from the cylinder's axis (off the 0.6 m platform) are left out; the centre is
the axis (0, 0); silhouettes from 4 azimuths (0, 45, 90, 135 deg, both flanks each), 0.5 mm pixels,
line fits between 0.2 and 0.8 of the pile height (``measure_angle_from_spheres``); and the 3-D check,
the height map's radial slope in 8 sectors on a 1 mm grid (``measure_angle_heightmap``).

Outputs in OUT (default ``out/liggghts_angle``): ``results.json``, ``RESULTS.md``, the silhouette
pictures ``angle_<run>.png`` and warpdem's final sphere positions ``final_<run>.npz``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PEER = Path(__file__).resolve().parents[2] / ".." / "shared" / "peers" / "liggghts"
DT = 3.6e-5
"""Time step [s] of the peer (0.198 of the Rayleigh time)."""
STAGES = {"fill": 1.0, "swap": 0.2, "lift": 5.0, "final": 1.0}
"""Simulated time of each stage [s] (the peer's tfill, tswap, tlift, tfinal)."""
SMOKE_STAGES = {"fill": 0.3, "swap": 0.05, "lift": 1.0, "final": 0.2}
LIFT_SPEED = 0.05
"""Lifting speed [m/s]."""
Z_MAX = 0.245
"""Spheres with their centre above this height [m] are not part of the pile (the peer's --zmax)."""
R_MAX = 0.30
"""Spheres farther than this from the axis [m] are off the platform (the peer's domain edge)."""
MEASURE = {"views": 4, "pixel_size": 5e-4, "lo": 0.2, "hi": 0.8, "sectors": 8, "cell": 1e-3}


def steps(t: float) -> int:
    """Steps of a stage of ``t`` seconds, as the peer counts them: floor(t / dt + 0.5)."""
    return int(np.floor(t / DT + 0.5))


def peer_scene(n: int = 3000, seed: int = 32452867, rolling_model: str = "cdt"):
    """warpdem's version of the peer case at the start of the fill (the ideas of
    ``benchmark.peer_scene``, with the rolling model chosen): ``n`` spheres of 10 mm placed at random
    without overlap, whole spheres inside r < 54 mm, centres in 6 mm < z < 690 mm (the peer's
    ``insert/pack`` region; 3000 whole spheres do not fit in the z range by random sequential
    addition), falling at 0.5 m/s, in the 0.70 m fill tube on the platform."""
    from warpdem.bench import peer_materials
    from warpdem.clumps import ClumpTemplate
    from warpdem.packing import clumps_in_cylinder
    from warpdem.scene import CylinderShell, Plane, Scene, SolverSettings

    scene = Scene(settings=SolverSettings(dt=DT, skin=0.003, rolling_model=rolling_model), seed=seed)
    peer_materials(scene)
    tpl = ClumpTemplate.sphere(0.005)
    _, pos, _ = clumps_in_cylinder([tpl], n, 0.054, 0.006 - 0.005, 0.690 + 0.005, seed=seed % 2**31)
    scene.add_template(tpl)
    scene.add_bodies(np.zeros(n, int), pos, "stalk", velocities=np.tile([0.0, 0.0, -0.5], (n, 1)))
    scene.add_wall(Plane(material="steel", name="platform"))
    scene.add_wall(CylinderShell(material="steel", radius=0.060, height=0.70, thickness=0.003, name="tube"))
    return scene


def run_warpdem(
    n: int = 3000, rolling_model: str = "cdt", device: str = "cpu", stages=None, progress=print
) -> dict:
    """The peer's sequence in warpdem: fill, swap to 240 mm, lift at 50 mm/s, final settle.
    Returns timings, diagnostics and the final sphere positions and radii."""
    import warpdem.engine  # noqa: F401  (quiet Warp)
    from warpdem.engine import Simulation
    from warpdem.scene import CylinderShell, Motion

    stages = dict(STAGES if stages is None else stages)
    t0 = time.perf_counter()
    sim = Simulation(peer_scene(n, rolling_model=rolling_model), device=device)
    wall = {"build": time.perf_counter() - t0}
    n_steps = {}

    def tube(height, motion=None):
        kw = {"motion": motion} if motion is not None else {}
        return CylinderShell(
            material="steel", radius=0.060, height=height, thickness=0.003, name="tube", **kw
        )

    for stage, dur in stages.items():
        if stage == "swap":
            pos = sim.sphere_positions()
            above = int(np.count_nonzero(pos[:, 2] > 0.24))
            sim.update_wall(1, tube(0.24))
        elif stage == "lift":
            t_lift = sim.time
            sim.update_wall(
                1, tube(0.24, Motion.constant(velocity=(0, 0, LIFT_SPEED), start=t_lift, stop=t_lift + dur))
            )
        k = steps(dur)
        t = time.perf_counter()
        sim.step(k)
        wall[stage] = time.perf_counter() - t
        n_steps[stage] = k
        d = sim.solver.diagnostics()
        progress(
            f"  warpdem ({rolling_model}) {stage}: {k} steps in {wall[stage]:.1f} s "
            f"({n * k / wall[stage] / 1e6:.2f} M sphere-steps/s), t = {sim.time:.4f} s, "
            f"KE = {d.kinetic_energy:.3g} J"
        )
    wall["total"] = time.perf_counter() - t0
    d = sim.solver.diagnostics()
    total_steps = sum(n_steps.values())
    return {
        "rolling_model": rolling_model,
        "device": str(sim.model.device),
        "spheres": n,
        "steps": n_steps,
        "total_steps": total_steps,
        "simulated_time_s": sim.time,
        "wall_s": wall,
        "sphere_steps_per_s": n * total_steps / sum(wall[s] for s in stages),
        "above_rim_at_swap": above if "swap" in stages else None,
        "final_kinetic_energy_J": d.kinetic_energy,
        "final_contacts": d.contacts,
        "tube_bottom_z_m": LIFT_SPEED * stages.get("lift", 0.0),
        "positions": sim.sphere_positions(),
        "radii": sim.sphere_radii(),
    }


def read_dump(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and radii (N,) of a LIGGGHTS ``dump custom`` file whose columns are
    ``id type x y z vx vy vz radius`` (the peer's format; ``ITEM:`` header lines skipped)."""
    lines = Path(path).read_text().splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS")) + 1
        cols = lines[start - 1].split()[2:]
    except StopIteration:
        start, cols = 0, ["id", "type", "x", "y", "z", "vx", "vy", "vz", "radius"]
    rows = [ln.split() for ln in lines[start:] if ln.strip() and not ln.startswith("ITEM")]
    a = np.array(rows, dtype=np.float64)
    if a.ndim != 2 or len(a) == 0:
        raise ValueError(f"{path}: no particle rows")
    ix = [cols.index(c) for c in ("x", "y", "z")]
    return a[:, ix], a[:, cols.index("radius")]


def measure(positions, radii, name: str, out: Path | None = None) -> dict:
    """Angle of repose of a final state by warpdem's instrument (silhouettes and height map)."""
    from warpdem.errors import InputError
    from warpdem.measure.repose import measure_angle_from_spheres, measure_angle_heightmap, write_picture

    pos, rad = np.asarray(positions, float), np.asarray(radii, float)
    keep_r = np.hypot(pos[:, 0], pos[:, 1]) <= R_MAX
    keep_z = pos[:, 2] <= Z_MAX
    common = {"z_max": Z_MAX, "r_max": R_MAX, "center": (0.0, 0.0)}
    try:
        sil = measure_angle_from_spheres(
            pos,
            rad,
            views=MEASURE["views"],
            pixel_size=MEASURE["pixel_size"],
            lo=MEASURE["lo"],
            hi=MEASURE["hi"],
            **common,
        )
        hm = measure_angle_heightmap(
            pos,
            rad,
            sectors=MEASURE["sectors"],
            cell=MEASURE["cell"],
            lo=MEASURE["lo"],
            hi=MEASURE["hi"],
            **common,
        )
    except InputError as exc:  # no pile to measure (e.g. a smoke run stopped early): say so
        return {"spheres": len(pos), "error": str(exc)}
    res = {
        "spheres": len(pos),
        "left_out_above_zmax": int(np.count_nonzero(~keep_z)),
        "left_out_beyond_rmax": int(np.count_nonzero(keep_z & ~keep_r)),
        "on_pile": int(np.count_nonzero(keep_z & keep_r)),
        "silhouette_deg": sil.angle_deg,
        "silhouette_sd_deg": sil.sd_deg,
        "silhouette_views_deg": [v.angle_deg for v in sil.views],
        "heightmap_deg": hm.angle_deg,
        "heightmap_sd_deg": hm.sd_deg,
        "pile_height_m": hm.height,
        "r95_m": float(np.quantile(np.hypot(pos[keep_z & keep_r, 0], pos[keep_z & keep_r, 1]), 0.95)),
    }
    if out is not None:
        res["picture"] = str(write_picture(sil, out / f"angle_{name}.png"))
    return res


def run_liggghts(workdir: Path, smoke: bool = False, progress=print) -> Path:
    """``./run.sh full 1`` of the peer in a writable copy ``workdir``; returns its post_np1 folder."""
    if workdir.exists():
        shutil.rmtree(workdir)
    shutil.copytree(PEER, workdir, ignore=shutil.ignore_patterns("post_*", "timing_*"))
    env = dict(os.environ)
    if smoke:
        s = SMOKE_STAGES
        env["LIGGGHTS_VARS"] = (
            f"-var tfill {s['fill']} -var tswap {s['swap']} -var tlift {s['lift']} -var tfinal {s['final']}"
        )
    progress(f"  LIGGGHTS: ./run.sh full 1 in {workdir} ...")
    t = time.perf_counter()
    p = subprocess.run(["./run.sh", "full", "1"], cwd=workdir, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"LIGGGHTS run failed ({p.returncode}): {p.stderr[-2000:]}")
    progress(f"  LIGGGHTS done in {time.perf_counter() - t:.1f} s")
    return workdir / "post_np1"


def liggghts_info(post: Path) -> dict:
    info = {"post": str(post)}
    if (post / "wall_s.txt").is_file():
        info["wall_s"] = float((post / "wall_s.txt").read_text().strip())
    if (post / "timing.json").is_file():
        tot = json.loads((post / "timing.json").read_text()).get("total", {})
        info["loop_s"] = tot.get("loop_s")
        info["pstep_per_s_loop"] = tot.get("pstep_per_s_loop")
    if (post / "aor.json").is_file():
        info["own_measure_aor_py"] = json.loads((post / "aor.json").read_text())
    return info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/liggghts_angle")
    ap.add_argument("--rolling", default="cdt", help="warpdem rolling model to match (default: cdt)")
    ap.add_argument("--also-standard", action="store_true", help='rerun warpdem with "standard" rolling')
    ap.add_argument("--liggghts-post", default=None, help="an existing peer output folder (post_np1)")
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--smoke", action="store_true", help="300 spheres, short stages (numbers meaningless)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    n = 300 if a.smoke else 3000
    stages = SMOKE_STAGES if a.smoke else STAGES

    def say(s):
        print(s, flush=True)

    results: dict = {"smoke": a.smoke, "stages_s": stages, "dt": DT, "measure": MEASURE, "z_max": Z_MAX}
    results["r_max"] = R_MAX
    # LIGGGHTS first, then warpdem: one after the other (2 cores)
    post = None
    if a.liggghts_post:
        post = Path(a.liggghts_post)
    elif not a.no_liggghts:
        if shutil.which("liggghts") is None:
            say("LIGGGHTS not installed: warpdem only")
        else:
            post = run_liggghts(Path(tempfile.mkdtemp(prefix="liggghts-angle-")), a.smoke, say)
    if post is not None:
        pos, rad = read_dump(post / "final_positions.txt")
        results["liggghts"] = liggghts_info(post) | measure(pos, rad, "liggghts", out)
    models = [a.rolling] + (["standard"] if a.also_standard and a.rolling != "standard" else [])
    for model in models:
        say(f"warpdem, rolling model {model!r}: {n} spheres, {sum(stages.values()):g} s")
        r = run_warpdem(n, model, a.device, stages, say)
        pos, rad = r.pop("positions"), r.pop("radii")
        np.savez_compressed(out / f"final_warpdem_{model}.npz", positions=pos, radii=rad)
        results[f"warpdem_{model}"] = r | measure(pos, rad, f"warpdem_{model}", out)
    lig = results.get("liggghts")
    lines = [
        f"# LIGGGHTS peer case in warpdem: angle of repose ({'smoke' if a.smoke else 'full'})",
        "",
        f"{n} spheres of 10 mm; stages {stages} s; dt {DT} s. Both final states measured by "
        f"warpdem.measure.repose: z <= {Z_MAX} m, r <= {R_MAX} m of the axis, {MEASURE}.",
        "",
        "| run | rolling | on pile | silhouette [deg] | height map [deg] | pile H [mm] | wall [s] |",
        "|---|---|---|---|---|---|---|",
    ]

    def ok(r):
        return r is not None and "error" not in r

    for key, r in [("liggghts", lig)] + [(f"warpdem_{m}", results[f"warpdem_{m}"]) for m in models]:
        if r is not None and not ok(r):
            lines.append(f"| {key} | - | - | not measured: {r['error']} | | | |")
    if ok(lig):
        lines.append(
            f"| LIGGGHTS 3.8.0, 1 rank | cdt | {lig['on_pile']} | {lig['silhouette_deg']:.2f} +- "
            f"{lig['silhouette_sd_deg']:.2f} | {lig['heightmap_deg']:.2f} +- {lig['heightmap_sd_deg']:.2f} | "
            f"{1e3 * lig['pile_height_m']:.1f} | {lig.get('wall_s', float('nan')):.0f} |"
        )
    for model in models:
        w = results[f"warpdem_{model}"]
        if not ok(w):
            continue
        lines.append(
            f"| warpdem ({w['device']}) | {model} | {w['on_pile']} | {w['silhouette_deg']:.2f} +- "
            f"{w['silhouette_sd_deg']:.2f} | {w['heightmap_deg']:.2f} +- {w['heightmap_sd_deg']:.2f} | "
            f"{1e3 * w['pile_height_m']:.1f} | {w['wall_s']['total']:.0f} |"
        )
        if ok(lig):
            d_sil = w["silhouette_deg"] - lig["silhouette_deg"]
            d_hm = w["heightmap_deg"] - lig["heightmap_deg"]
            results[f"difference_{model}_minus_liggghts"] = {"silhouette_deg": d_sil, "heightmap_deg": d_hm}
    if ok(lig):
        lines.append("")
        for model in [m for m in models if f"difference_{m}_minus_liggghts" in results]:
            d = results[f"difference_{model}_minus_liggghts"]
            lines.append(
                f"warpdem ({model}) - LIGGGHTS: silhouette {d['silhouette_deg']:+.2f} deg, "
                f"height map {d['heightmap_deg']:+.2f} deg (target: within 2 deg)"
            )
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "RESULTS.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
