"""warpdem beside EDEM on the paper's 12 Plackett-Burman runs (Table 5, the parameters of Table 3).

Each of the 12 rows is run once per seed as a cylinder-lifting test at ``--fidelity`` (``paper`` by
default: 500 pieces, G = 0.69 GPa; any preset with ``--set FIELD=VALUE`` changes), the same seeds
for every row (common random numbers: the rows differ by their parameters only). Prints and writes
``OUT/summary.json``: per run warpdem's angle (the procedure's three silhouettes and the whole-pile
instruments of ``pile_fidelity.py``) beside EDEM's, the difference, the RMSE, and the main effects
of both with their ranking.

    python studies/benchmarks/pb_paper.py --out runs/pb_paper                 # paper fidelity
    python studies/benchmarks/pb_paper.py --fidelity quick --set clump_count=200 --out runs/pb_q200

A killed campaign resumes from its finished runs (``OUT/runNN-seedS/result.json``). On a GPU,
``--device cuda --batched`` runs every missing run as a world of one batched model
(:mod:`warpdem.procedures.batched`); ``gpu_session.sh`` does that at paper fidelity.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
DATA = HERE.parent / "cotton_stalk" / "data"
sys.path.insert(0, str(HERE))

from pile_fidelity import _parse_set, _run_one, measure_cylinder  # noqa: E402

CODES = [f"x{i}" for i in range(7)]


def _table(name: str) -> pd.DataFrame:
    return pd.read_csv(DATA / name, comment="#")


def rows_of_table5() -> tuple[pd.DataFrame, list[dict]]:
    f = _table("table03_factors.csv").set_index("code")
    t5 = _table("table05_pb.csv")
    params = []
    for _, row in t5.iterrows():
        p = {}
        for c in CODES:
            lo, hi = float(f.loc[c, "low"]), float(f.loc[c, "high"])
            p[f.loc[c, "name"]] = lo if row[c] < 0 else hi
        params.append(p)
    return t5, params


def main(argv=None) -> int:
    from warpdem.doe import two_level_effects

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fidelity", default="paper")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE: a Fidelity field changed")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--max-runs", type=int, default=None, help="compute at most N runs, then stop")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--batched", action="store_true", help="run the missing runs as one batched model")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    overrides = _parse_set(a.set)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t5, params = rows_of_table5()
    seeds = list(range(a.seed0, a.seed0 + a.seeds))
    jobs = [(i, s) for s in seeds for i in range(len(params))]
    todo = [(i, s) for i, s in jobs if not (out / f"run{i + 1:02d}-seed{s}" / "result.json").exists()]
    if a.max_runs is not None:
        todo = todo[: a.max_runs]
    t0 = time.time()
    if todo and a.batched:
        from warpdem.fidelity import with_overrides
        from warpdem.procedures import run_cylinder_lift
        from warpdem.procedures.batched import run_batched

        fid = with_overrides(a.fidelity, overrides)
        jobs = [
            {
                "params": params[i],
                "fidelity": fid,
                "seed": s,
                "device": a.device,
                "out_dir": out / f"run{i + 1:02d}-seed{s}",
            }
            for i, s in todo
        ]
        for (i, s), r in zip(todo, run_batched(run_cylinder_lift, jobs)):
            state = f"FAILED {r}" if isinstance(r, BaseException) else f"{r.angle_deg:.2f} deg"
            print(f"run {i + 1} seed {s}: {state}", flush=True)
        print(f"{len(jobs)} worlds in one batch on {a.device}: {time.time() - t0:.0f} s wall", flush=True)
    elif todo:
        with ProcessPoolExecutor(max_workers=a.workers) as pool:
            futs = {
                pool.submit(
                    _run_one,
                    "cylinder",
                    a.fidelity,
                    overrides,
                    params[i],
                    s,
                    str(out / f"run{i + 1:02d}-seed{s}"),
                    a.device,
                ): (i, s)
                for i, s in todo
            }
            for k, f in enumerate(as_completed(futs), 1):
                i, s = futs[f]
                try:
                    res = f.result()
                    left = (time.time() - t0) / k * (len(futs) - k)
                    print(
                        f"[{k}/{len(futs)}] run {i + 1} seed {s}: {res['cpu_s']:.0f} CPU s; "
                        f"about {left / 60:.0f} min left",
                        flush=True,
                    )
                except Exception as exc:  # noqa: BLE001 - reported, left out
                    print(f"[{k}/{len(futs)}] run {i + 1} seed {s} failed: {exc}", flush=True)
    rows = []
    for i in range(len(params)):
        per_seed = [
            measure_cylinder(out / f"run{i + 1:02d}-seed{s}")
            for s in seeds
            if (out / f"run{i + 1:02d}-seed{s}" / "result.json").exists()
        ]
        if not per_seed:
            continue
        row = {"run": i + 1, "edem_deg": float(t5.loc[i, "angle_deg"]), "seeds": len(per_seed)}
        for key in ("sil3", "sil36", "surface", "cpu_s"):
            row[key] = float(np.mean([m[key] for m in per_seed]))
        row["diff_sil3"] = row["sil3"] - row["edem_deg"]
        rows.append(row)
    doc = {"fidelity": a.fidelity, "overrides": overrides, "seeds": seeds, "rows": rows}
    print(f"fidelity {a.fidelity} {overrides or ''}, seeds {seeds}: {len(rows)} of 12 runs done")
    print(" run   EDEM   sil3  sil36  surface   diff  CPU s")
    for r in rows:
        print(
            f"{r['run']:4d} {r['edem_deg']:6.2f} {r['sil3']:6.2f} {r['sil36']:6.2f} {r['surface']:8.2f} "
            f"{r['diff_sil3']:+6.2f} {r['cpu_s']:6.0f}"
        )
    if len(rows) == 12:
        diff = np.array([r["diff_sil3"] for r in rows])
        doc["rmse_sil3_deg"] = float(np.sqrt(np.mean(diff**2)))
        doc["mean_diff_sil3_deg"] = float(diff.mean())
        z = t5[CODES].to_numpy(float)
        eff = {}
        for key in ("edem_deg", "sil3", "sil36", "surface"):
            e = two_level_effects(z, [r[key] for r in rows], CODES)
            eff[key] = [{"factor": f, "effect": float(v)} for f, v in zip(e["factor"], e["effect"])]
        doc["effects"] = eff
        print(
            f"RMSE (sil3 - EDEM) {doc['rmse_sil3_deg']:.2f} deg, "
            f"mean difference {doc['mean_diff_sil3_deg']:+.2f}"
        )
        for key, e in eff.items():
            print(f"effects by |size| ({key}): " + ", ".join(f"{x['factor']} {x['effect']:+.2f}" for x in e))
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
