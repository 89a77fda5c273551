"""Per-part timing of warpdem's CPU step: where a step's time goes.

    python studies/benchmarks/profile_step.py [--cases peer,1000,10000,100000] [--steps N] [--json OUT]

Cases: ``peer`` is the 3000-sphere LIGGGHTS peer case (``benchmark.py``: fill 1.0 s in the 0.70 m
tube, swap to the 240 mm tube, 0.2 s), then profiled while the tube lifts at 50 mm/s; a number N is
the close-packed N-sphere pile of ``warpdem.bench`` after 0.05 s of settling (as in the benchmark).

Each case is timed twice, one after the other (the run simply continues):

1. **loop**: ``Solver.step(n)`` as the engine runs it (a captured step graph replayed, see
   ``Solver.step``) -> sphere-steps/s (wall time), and the process CPU time of the same steps (less
   sensitive to other processes on a shared machine);
2. **parts**: the same step sequence launch by launch (the plain loop, without the graph) with a
   CPU-time timer (``process_time``) around each part
   (rebuild of the contact list, zeroing of the accumulators, each recorded launch), so the parts add
   up to a little more than the loop's CPU time (a timer costs ~0.3 us); CPU time rather than wall
   time, so that other processes on a shared machine inflate the parts less. Rebuilds are amortised
   over the steps (µs per step) and also reported as a count and a cost per rebuild.

CPU launches are synchronous, so a timer around a launch measures the kernel itself plus the launch
overhead (~1.5 us for a recorded launch). The machine may be shared: repeat, take medians.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def settled(case: str):
    """A Simulation in the profiled state for ``case`` ('peer' or a sphere count)."""
    import warpdem.engine  # noqa: F401  (quiet Warp)
    from warpdem.engine import Simulation

    if case == "peer":
        from benchmark import peer_scene

        from warpdem.scene import CylinderShell, Motion

        sim = Simulation(peer_scene(3000), device="cpu")
        sim.step(int(round(1.0 / sim.dt)))
        tube = dict(material="steel", radius=0.060, height=0.24, thickness=0.003, name="tube")
        sim.update_wall(1, CylinderShell(**tube))
        sim.step(int(round(0.2 / sim.dt)))
        sim.update_wall(
            1, CylinderShell(**tube, motion=Motion.constant(velocity=(0, 0, 0.05), start=sim.time))
        )
        return sim
    from warpdem.bench import sphere_pile_scene

    sim = Simulation(sphere_pile_scene(int(case)), device="cpu")
    sim.step(int(0.05 / 3.6e-5))
    return sim


def timed_steps(solver, n: int) -> dict:
    """``n`` steps of ``solver`` with a timer around each part; CPU seconds per part (summed)."""
    pc = time.process_time
    t = {}
    rebuilds = 0
    rebuild_flag = solver.rebuild_flag.numpy()
    error = solver.error.numpy()

    def add(name, dt):
        t[name] = t.get(name, 0.0) + dt

    for _ in range(n):
        t0 = pc()
        if rebuild_flag[0]:
            solver._rebuild()
            rebuilds += 1
        t1 = pc()
        add("rebuild", t1 - t0)
        rec = solver._launches[solver.broadphase.current]
        if "zero" not in rec:  # engines before the fused zeroing launch
            s = solver.state
            for a in (s.body_force, s.body_torque, s.body_roll, s.wall_force, s.wall_torque):
                a.zero_()
        t2 = pc()
        add("zero", t2 - t1)
        for name, cmd in rec.items():
            if name == "kinematics" or name.startswith("_"):
                continue
            ta = pc()
            if name == "pairs":
                if not solver._pair_dim:
                    continue
                cmd.set_dim(getattr(solver, "_pair_threads", solver._pair_dim))
            cmd.launch()
            add(name, pc() - ta)
        solver.steps += 1
        if error[0]:
            solver._check()
        if "kinematics" in rec:
            ta = pc()
            rec["kinematics"].launch()
            add("kinematics", pc() - ta)
    t["_rebuilds"] = rebuilds
    return t


def profile(case: str, steps: int | None = None) -> dict:
    sim = settled(case)
    ns = sim.model.sphere_count
    n = steps or max(200, int(3e6 / ns))
    solver = sim.solver
    # warm up (first launches load modules)
    solver.step(20)
    b0 = solver.broadphase.builds
    t0, c0 = time.perf_counter(), time.process_time()
    solver.step(n)
    loop, loop_cpu = time.perf_counter() - t0, time.process_time() - c0
    loop_rebuilds = solver.broadphase.builds - b0
    parts = timed_steps(solver, n)
    d = solver.diagnostics()
    rebuilds = parts.pop("_rebuilds")
    us = {k: 1e6 * v / n for k, v in parts.items()}
    return {
        "case": "peer (3000, lifting)" if case == "peer" else f"pile {ns}",
        "spheres": ns,
        "steps": n,
        "pairs": d.pairs,
        "contacts_per_sphere": 2.0 * d.contacts / ns,
        "loop_us_per_step": 1e6 * loop / n,
        "loop_cpu_us_per_step": 1e6 * loop_cpu / n,
        "sphere_steps_per_s": ns * n / loop,
        "loop_rebuilds": loop_rebuilds,
        "parts_us_per_step": us,
        "parts_sum_us": sum(us.values()),
        "parts_rebuilds": rebuilds,
        "us_per_rebuild": 1e6 * parts["rebuild"] / max(rebuilds, 1),
    }


def table(results: list[dict]) -> str:
    names = []
    for r in results:
        for k in r["parts_us_per_step"]:
            if k not in names:
                names.append(k)
    head = "| part (µs/step) | " + " | ".join(r["case"] for r in results) + " |"
    lines = [head, "|---" * (len(results) + 1) + "|"]
    for k in names:
        lines.append(
            f"| {k} | " + " | ".join(f"{r['parts_us_per_step'].get(k, 0.0):.1f}" for r in results) + " |"
        )
    lines.append("| sum of parts | " + " | ".join(f"{r['parts_sum_us']:.1f}" for r in results) + " |")
    lines.append("| loop (µs/step) | " + " | ".join(f"{r['loop_us_per_step']:.1f}" for r in results) + " |")
    lines.append(
        "| loop CPU time (µs/step) | "
        + " | ".join(f"{r['loop_cpu_us_per_step']:.1f}" for r in results)
        + " |"
    )
    lines.append(
        "| M sphere-steps/s (loop) | "
        + " | ".join(f"{r['sphere_steps_per_s'] / 1e6:.2f}" for r in results)
        + " |"
    )
    lines.append("| listed pairs | " + " | ".join(str(r["pairs"]) for r in results) + " |")
    lines.append(
        "| contacts/sphere | " + " | ".join(f"{r['contacts_per_sphere']:.2f}" for r in results) + " |"
    )
    lines.append(
        "| rebuilds (parts run) / µs each | "
        + " | ".join(f"{r['parts_rebuilds']} / {r['us_per_rebuild']:.0f}" for r in results)
        + " |"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="peer,1000,10000,100000")
    ap.add_argument("--steps", type=int, default=None, help="profiled steps (default ~3e6 sphere-steps)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    results = [profile(c.strip(), a.steps) for c in a.cases.split(",") if c.strip()]
    print(table(results))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
