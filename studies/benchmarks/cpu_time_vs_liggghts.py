"""The peer case in process CPU time, LIGGGHTS and warpdem interleaved (less sensitive to a shared
machine's load than the wall times of ``benchmark.py``).

    python studies/benchmarks/cpu_time_vs_liggghts.py [--reps 2] [--workdir DIR]

LIGGGHTS: ``in.timing`` from ``post_np1/filled.restart`` in DIR (the copy of the peer folder that
``benchmark.py`` leaves in the temp directory, ``warpdem-liggghts-peer``), 0.5 s of lifting on one
rank, user + sys CPU time of the whole process (including ~0.5 s of restart and mesh set-up).
warpdem: the benchmark's fill and swap, then the same 0.5 s of lifting in a child process, the
``process_time`` of the lift. Prints one line per pair: CPU seconds, M particle-steps per
CPU-second, the ratio and the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")

WARPDEM = r"""
import json, sys, time
sys.path.insert(0, %r)
import warpdem.engine
from benchmark import peer_scene
from warpdem.engine import Simulation
from warpdem.scene import CylinderShell, Motion
sim = Simulation(peer_scene(3000), device="cpu")
sim.step(int(round(1.0 / sim.dt)))
tube = dict(material="steel", radius=0.060, height=0.24, thickness=0.003, name="tube")
sim.update_wall(1, CylinderShell(**tube))
sim.step(int(round(0.2 / sim.dt)))
lift = Motion.constant(velocity=(0, 0, 0.05), start=sim.time)
sim.update_wall(1, CylinderShell(**tube, motion=lift))
n = int(round(0.5 / sim.dt))
c0, t0 = time.process_time(), time.perf_counter()
sim.step(n)
cpu, wall = time.process_time() - c0, time.perf_counter() - t0
print("RESULT", json.dumps(dict(cpu_s=cpu, wall_s=wall, steps=n, atoms=3000)))
"""


def liggghts(workdir: Path) -> dict:
    log = workdir / "cpu_time.log"
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    cmd = ["liggghts", "-in", "in.timing", "-var", "rfile", "post_np1/filled.restart", "-var", "ttime", "0.5"]
    subprocess.run([*cmd, "-log", str(log)], cwd=workdir, capture_output=True, check=True)
    r1, wall = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter() - t0
    loop, _, steps, atoms = LOOP.findall(log.read_text())[-1]
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return dict(cpu_s=cpu, wall_s=wall, loop_wall_s=float(loop), steps=int(steps), atoms=int(atoms))


def warpdem() -> dict:
    out = subprocess.run(
        [sys.executable, "-c", WARPDEM % str(HERE)], capture_output=True, text=True, check=True
    ).stdout
    return json.loads([ln for ln in out.splitlines() if ln.startswith("RESULT")][0][6:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--workdir", default=str(Path(tempfile.gettempdir()) / "warpdem-liggghts-peer"))
    a = ap.parse_args(argv)
    wd = Path(a.workdir)
    if not (wd / "post_np1" / "filled.restart").exists():
        raise SystemExit(f"no {wd}/post_np1/filled.restart: run benchmark.py first")
    for r in range(a.reps):
        lg, wd_ = liggghts(wd), warpdem()
        lp = lg["atoms"] * lg["steps"] / lg["cpu_s"]
        wp_ = wd_["atoms"] * wd_["steps"] / wd_["cpu_s"]
        print(
            f"pair {r + 1}: LIGGGHTS {lg['cpu_s']:.2f} CPU s (loop {lg['loop_wall_s']:.1f} s wall) "
            f"{lp / 1e6:.3f} M/CPU-s | warpdem {wd_['cpu_s']:.2f} CPU s ({wd_['wall_s']:.1f} s wall) "
            f"{wp_ / 1e6:.3f} M/CPU-s | ratio {wp_ / lp:.2f} | load {os.getloadavg()[0]:.2f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
