"""The whole Box-Behnken design of the paper (Tables 8-9: 17 cylinder-lifting runs) as ONE batched
run: the 17 points are the worlds of one model and advance in one launch sequence
(:mod:`warpdem.procedures.batched`), the way a GPU runs a design.

    python studies/benchmarks/bbd_batched.py [--fidelity smoke|quick|paper] [--device cuda]
                                             [--points N] [--check-separate K] [--out OUT]

Prints, per world, the coded point, the angle of repose and the paper's EDEM angle, then the wall
time of the batch, the sphere-steps per second it reached (spheres x steps of every world, parked
worlds included until their run ended) and, with ``--check-separate K``, the first K points run
again one by one on the same device with their angles side by side (bit-identical on a CPU; within
the seed-to-seed scatter on a GPU, where atomic sums are unordered). ``--points N`` runs the first
N design points only (a CPU check at smoke fidelity: ``--points 3``). Writes ``results.json``
(with the machine) into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TABLE8 = ROOT / "studies" / "cotton_stalk" / "data" / "table08_bbd_levels.csv"
TABLE9 = ROOT / "studies" / "cotton_stalk" / "data" / "table09_bbd.csv"


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def design_points() -> list[dict]:
    """The 17 runs of Table 9 in actual units of Table 8 (x1 rolling, x2 static stalk-stalk, x5
    static stalk-steel), with the paper's EDEM angle."""
    levels = {r["code"]: (float(r["low"]), float(r["centre"]), float(r["high"])) for r in _rows(TABLE8)}
    out = []
    for r in _rows(TABLE9):
        params = {}
        for code in ("x1", "x2", "x5"):
            lo, c, hi = levels[code]
            z = float(r[code])
            params[code] = c + z * (hi - c if z > 0 else c - lo)
        out.append(
            {
                "run": int(r["run"]),
                "coded": [float(r[c]) for c in ("x1", "x2", "x5")],
                "params": params,
                "paper_angle_deg": float(r["angle_deg"]),
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--points", type=int, default=17)
    ap.add_argument("--check-separate", type=int, default=0, metavar="K")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--out", default="out/bbd_batched")
    args = ap.parse_args(argv)

    import warp as wp

    from warpdem.procedures import run_cylinder_lift
    from warpdem.procedures.batched import run_batched

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = design_points()[: max(1, args.points)]
    jobs = [
        {
            "params": p["params"],
            "fidelity": args.fidelity,
            "seed": args.seed + k,
            "out_dir": out / f"world{k:02d}",
            "device": args.device,
        }
        for k, p in enumerate(points)
    ]
    t0 = time.perf_counter()
    results = run_batched(run_cylinder_lift, jobs)
    wall = time.perf_counter() - t0
    failed = [(k, r) for k, r in enumerate(results) if isinstance(r, BaseException)]
    for k, r in failed:
        print(f"world {k}: FAILED {type(r).__name__}: {r}", file=sys.stderr)
    ok = [(k, r) for k, r in enumerate(results) if not isinstance(r, BaseException)]
    sphere_steps = 0.0
    for k, _ in ok:
        rec = json.loads((out / f"world{k:02d}" / "result.json").read_text())
        env = rec["environment"]
        sphere_steps += env["spheres"] * rec["simulated_seconds"] / env["dt_s"]
    print(f"{'run':>4} {'x1':>7} {'x2':>6} {'x5':>6} {'warpdem deg':>12} {'paper deg':>10}")
    for k, r in ok:
        p = points[k]
        print(
            f"{p['run']:>4} {p['params']['x1']:7.3f} {p['params']['x2']:6.3f} {p['params']['x5']:6.3f} "
            f"{r.angle_deg:12.2f} {p['paper_angle_deg']:10.2f}"
        )
    print(
        f"{len(points)} worlds ({args.fidelity}, {args.device}) in one batch: {wall:.1f} s wall, "
        f"{sphere_steps / wall:.3g} sphere-steps/s"
    )
    checks = []
    for k in range(min(args.check_separate, len(points))):
        if isinstance(results[k], BaseException):
            continue
        t1 = time.perf_counter()
        alone = run_cylinder_lift(**{**jobs[k], "out_dir": None})
        checks.append(
            {
                "world": k,
                "batched_deg": results[k].angle_deg,
                "alone_deg": alone.angle_deg,
                "identical": results[k].angle_deg == alone.angle_deg,
                "alone_wall_s": time.perf_counter() - t1,
            }
        )
        print(
            f"world {k}: batched {results[k].angle_deg:.4f} deg, alone {alone.angle_deg:.4f} deg"
            + (" (identical)" if checks[-1]["identical"] else "")
        )
    device = wp.get_device(args.device)
    summary = {
        "fidelity": args.fidelity,
        "device": str(device),
        "device_name": getattr(device, "name", ""),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "worlds": len(points),
        "failed": len(failed),
        "wall_s": wall,
        "sphere_steps_per_s": sphere_steps / wall,
        "angles_deg": {points[k]["run"]: r.angle_deg for k, r in ok},
        "separate_checks": checks,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
