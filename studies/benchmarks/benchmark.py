"""Benchmark study: warpdem against LIGGGHTS 3.8.0 on the same machine, in one run.

    python studies/benchmarks/benchmark.py [--out OUT] [--smoke] [--no-liggghts] [--device cpu]

1. **The peer case** (``docs/liggghts_peer.md``): 3000 spheres of 10 mm poured into a 120 mm
   tube (Hertz with tangential history, constant-torque rolling friction, dt = 3.6e-5 s), then the
   first 0.5 s of lifting at 50 mm/s from the filled state. LIGGGHTS runs its ``timing`` variant on 1
   and 2 ranks; warpdem runs the same stages with the same materials, on one process and as two
   processes at once (two runs, runs per hour). Physics on both sides: Hertz-Mindlin, e = 0.5,
   mu_s = 0.4, mu_r = 0.07 / 0.075, G = 1e7 Pa, nu = 0.35, steel E = 2e11 Pa; the one difference is
   the rolling law: LIGGGHTS ``cdt`` (relative omega, R*) and warpdem EDEM "standard" (own omega,
   lever arm), both constant-torque models of the same cost.
2. **Scaling**: close-packed sphere piles of 1e3..1e5 spheres (1e7 on a GPU), same height, timed
   after settling (``warpdem.bench``).
3. A table (``RESULTS.md``), the figures (``results.json``) and a plot of sphere-steps per second
   against N per device with the peer's points (``throughput.png``), with the machine recorded.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PEER = Path(__file__).resolve().parents[2] / ".." / "shared" / "peers" / "liggghts"
LIFT_TIME = 0.5


def peer_scene(n: int = 3000, seed: int = 32452867):
    """warpdem's version of the LIGGGHTS case (fill stage), returning the scene."""
    from warpdem.bench import DT, peer_materials
    from warpdem.clumps import ClumpTemplate
    from warpdem.packing import clumps_in_cylinder
    from warpdem.scene import CylinderShell, Plane, Scene, SolverSettings

    scene = Scene(settings=SolverSettings(dt=DT, skin=0.003), seed=seed)
    peer_materials(scene)
    tpl = ClumpTemplate.sphere(0.005)
    _, pos, _ = clumps_in_cylinder([tpl], n, 0.054, 0.006 - 0.005, 0.690 + 0.005, seed=seed % 2**31)
    scene.add_template(tpl)
    scene.add_bodies(np.zeros(n, int), pos, "stalk", velocities=np.tile([0.0, 0.0, -0.5], (n, 1)))
    scene.add_wall(Plane(material="steel", name="platform"))
    scene.add_wall(CylinderShell(material="steel", radius=0.060, height=0.70, thickness=0.003, name="tube"))
    return scene


def run_peer_case(n: int, fill: float, swap: float, lift: float, device: str = "cpu") -> dict:
    """Fill, swap to the 240 mm tube, then time ``lift`` seconds of lifting."""
    import warpdem.engine  # noqa: F401  (quiet Warp)
    from warpdem.engine import Simulation
    from warpdem.scene import CylinderShell, Motion

    t0 = time.perf_counter()
    sim = Simulation(peer_scene(n), device=device)
    sim.step(int(round(fill / sim.dt)))
    sim.update_wall(
        1, CylinderShell(material="steel", radius=0.060, height=0.24, thickness=0.003, name="tube")
    )
    sim.step(int(round(swap / sim.dt)))
    t_fill = time.perf_counter() - t0
    sim.update_wall(
        1,
        CylinderShell(
            material="steel",
            radius=0.060,
            height=0.24,
            thickness=0.003,
            name="tube",
            motion=Motion.constant(velocity=(0, 0, 0.05), start=sim.time),
        ),
    )
    steps = int(round(lift / sim.dt))
    t1 = time.perf_counter()
    sim.step(steps)
    t_lift = time.perf_counter() - t1
    d = sim.solver.diagnostics()
    return {
        "spheres": n,
        "fill_s": t_fill,
        "lift_steps": steps,
        "lift_s": t_lift,
        "pstep_per_s": n * steps / t_lift,
        "contacts_per_sphere": 2 * d.contacts / n,
        "rebuilds": d.rebuilds,
        "kinetic_energy": d.kinetic_energy,
    }


def _worker(args):
    return run_peer_case(*args)


def run_liggghts(workdir: Path, smoke: bool) -> dict:
    """LIGGGHTS full sequence on 1 rank (for the restart), then the timing variant on 1 and 2 ranks."""
    if shutil.which("liggghts") is None:
        return {"skipped": "liggghts not installed (apt-get install liggghts)"}
    if workdir.exists():
        shutil.rmtree(workdir)
    shutil.copytree(PEER, workdir, ignore=shutil.ignore_patterns("post_*", "timing_*"))
    env = dict(os.environ)
    out = {}
    if smoke:
        env["LIGGGHTS_VARS"] = "-var tlift 0.05 -var tfinal 0.05"
    t = time.perf_counter()
    subprocess.run(["./run.sh", "full", "1"], cwd=workdir, env=env, check=True, capture_output=True)
    out["full_1rank_wall_s"] = time.perf_counter() - t
    full = json.loads((workdir / "post_np1" / "timing.json").read_text())["total"]
    out["full_1rank_pstep_per_s"] = full["pstep_per_s_loop"]
    env.pop("LIGGGHTS_VARS", None)
    env["LIGGGHTS_VARS"] = f"-var ttime {0.05 if smoke else LIFT_TIME}"
    p = subprocess.run(
        ["./run.sh", "timing", "1 2", "1"], cwd=workdir, env=env, check=True, capture_output=True, text=True
    )
    for np_ in (1, 2):
        m = re.search(
            rf"SUMMARY timing {np_} rank\(s\): particle-steps/s \(loop\) median ([0-9.]+) M", p.stdout
        )
        if m:
            out[f"timing_{np_}rank_pstep_per_s"] = float(m.group(1)) * 1e6
        tj = workdir / f"timing_np{np_}" / "timing.1.json"
        if tj.exists():
            tot = json.loads(tj.read_text())["total"]
            out[f"timing_{np_}rank_wall_s"] = tot.get("wall_s")
            out[f"timing_{np_}rank_loop_s"] = tot["loop_s"]
    return out


def machine() -> dict:
    from warpdem.bench import machine as m

    info = m()
    try:
        out = subprocess.run(["liggghts", "-h"], capture_output=True, text=True, timeout=10, input="")
        info["liggghts"] = (out.stdout.splitlines() or ["?"])[0][:80] if out.stdout else "installed"
    except Exception:
        info["liggghts"] = "not installed"
    return info


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    sc = results["scaling"]
    ax.loglog(
        [r["spheres"] for r in sc],
        [r["sphere_steps_per_s"] for r in sc],
        "o-",
        label=f"warpdem sphere piles ({sc[0]['device']})",
    )
    w = results["warpdem_peer_case"]
    ax.loglog([w["one"]["spheres"]], [w["one"]["pstep_per_s"]], "s", label="warpdem, peer case, 1 process")
    lig = results.get("liggghts", {})
    if "timing_1rank_pstep_per_s" in lig:
        ax.loglog([3000], [lig["timing_1rank_pstep_per_s"]], "^", label="LIGGGHTS 3.8.0, 1 rank")
    if "timing_2rank_pstep_per_s" in lig:
        ax.loglog([3000], [lig["timing_2rank_pstep_per_s"]], "v", label="LIGGGHTS 3.8.0, 2 ranks")
    ax.set_xlabel("spheres N")
    ax.set_ylabel("sphere-steps per second")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Throughput on " + results["machine"].get("cpu", "this machine"), fontsize=9)
    fig.tight_layout()
    from warpdem.io.records import save_figure

    save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/benchmarks")
    ap.add_argument(
        "--smoke", action="store_true", help="tiny version for CI: seconds, numbers not meaningful"
    )
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    n = 300 if a.smoke else 3000
    fill, swap, lift = (0.05, 0.01, 0.02) if a.smoke else (1.0, 0.2, LIFT_TIME)
    results = {"machine": machine(), "smoke": a.smoke, "physics": __doc__.split("2. **Scaling**")[0].strip()}

    one = run_peer_case(n, fill, swap, lift, a.device)
    ctx = mp.get_context("spawn")
    t = time.perf_counter()
    with ctx.Pool(2) as pool:
        two = pool.map(_worker, [(n, fill, swap, lift, a.device)] * 2)
    two_wall = time.perf_counter() - t
    per_run = fill + swap + lift
    results["warpdem_peer_case"] = {
        "one": one,
        "two_processes": two,
        "two_wall_s": two_wall,
        "two_pstep_per_s_total": sum(r["pstep_per_s"] for r in two),
        "runs_per_hour_one": 3600 / (one["fill_s"] + one["lift_s"]),
        "runs_per_hour_two": 2 * 3600 / two_wall,
        "simulated_s_per_run": per_run,
    }
    if not a.no_liggghts:
        results["liggghts"] = run_liggghts(Path(tempfile.gettempdir()) / "warpdem-liggghts-peer", a.smoke)
    from warpdem.bench import measure, sphere_pile_scene

    sizes = (
        [300, 1000] if a.smoke else [1000, 10000, 100000] + ([1000000, 10000000] if a.device != "cpu" else [])
    )
    results["scaling"] = [
        measure(
            sphere_pile_scene(s),
            f"sphere pile {s}",
            max(20, int((1e6 if a.smoke else 1e7) / s)),
            settle_steps=int(0.05 / 3.6e-5),
            device=a.device,
        ).to_dict()
        for s in sizes
    ]
    cost = [1 / r["sphere_steps_per_s"] for r in results["scaling"]]
    results["per_sphere_cost_ratio"] = max(cost) / min(cost)
    lig = results.get("liggghts", {})
    ratios = {}
    if "timing_1rank_pstep_per_s" in lig:
        ratios["one_core_vs_liggghts_1rank"] = one["pstep_per_s"] / lig["timing_1rank_pstep_per_s"]
    if "timing_2rank_pstep_per_s" in lig:
        ratios["two_processes_vs_liggghts_2ranks"] = (
            results["warpdem_peer_case"]["two_pstep_per_s_total"] / lig["timing_2rank_pstep_per_s"]
        )
    results["ratios"] = ratios
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    plot(results, out / "throughput.png")
    lines = [
        f"# Benchmark results ({'smoke' if a.smoke else 'full'})",
        "",
        f"Machine: {results['machine']}",
        "",
        "| case | spheres | M particle-steps/s | notes |",
        "|---|---|---|---|",
        f"| warpdem peer case, 1 process | {n} | {one['pstep_per_s'] / 1e6:.3f} | lift {lift} s, "
        f"{one['contacts_per_sphere']:.2f} contacts/sphere |",
        f"| warpdem peer case, 2 processes (total) | {n} | "
        f"{results['warpdem_peer_case']['two_pstep_per_s_total'] / 1e6:.3f} | "
        f"{results['warpdem_peer_case']['runs_per_hour_two']:.1f} runs/h |",
    ]
    for k in (1, 2):
        if f"timing_{k}rank_pstep_per_s" in lig:
            lines.append(
                f"| LIGGGHTS 3.8.0, {k} rank(s), timing variant | 3000 | "
                f"{lig[f'timing_{k}rank_pstep_per_s'] / 1e6:.3f} | 0.5 s of lifting |"
            )
    for r in results["scaling"]:
        lines.append(
            f"| warpdem {r['scene']} | {r['spheres']} | {r['sphere_steps_per_s'] / 1e6:.3f} | "
            f"{r['contacts_per_sphere']:.2f} contacts/sphere, {r['bytes_per_sphere']:.0f} B/sphere |"
        )
    lines += [
        "",
        f"Per-sphere cost ratio over the sphere piles: {results['per_sphere_cost_ratio']:.2f}",
        f"Ratios: {json.dumps(ratios)}",
    ]
    (out / "RESULTS.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
