"""The pile tests' noise and cost by fidelity: seed scatter, instrument scatter, CPU seconds, bias.

For one angle test (cylinder lifting or plate drawing) at Table 2's centre and one fidelity (a
preset of :mod:`warpdem.procedures.fidelity`, optionally with changed fields), runs ``--seeds``
replicates (two processes at a time by default), keeps each run's folder (``result.json``,
``frames.npz``), then re-measures every final pile with several instruments:

cylinder lifting
    ``sil3`` the paper's three side silhouettes (0, 60, 120 deg; what the procedure reports),
    ``sil36`` 36 silhouettes over 180 deg (both flanks of each: 72 slopes round the pile),
    ``hm8`` the height map in 8 azimuthal sectors (the procedure's check), ``hm36`` in 36, and
    ``surface`` one robust fit of the whole upper envelope (all azimuths at once).
plate drawing
    ``sil`` the side silhouette (the procedure's angle), ``hm3`` the height map in 3 strips (the
    procedure's check), ``hm1`` the whole width in one fit.

Printed and written to ``OUT/summary.json``: per instrument the mean and the seed-to-seed sd; the
mean within-pile sd of the views or sectors; the instrument's share of the variance of ``sil3``
(1 - var(sil36) / var(sil3): what averaging round the whole pile removes); CPU seconds per run.

    python studies/benchmarks/pile_fidelity.py --test cylinder --fidelity quick --set clump_count=200 \
        --set rayleigh_fraction=0.3 --seeds 8 --out runs/pile_fidelity/cyl-quick200

A killed campaign resumes: seeds whose ``result.json`` exists are measured, not run again.

    python studies/benchmarks/pile_fidelity.py --table runs/pile_fidelity/*/summary.json \
        [--paper runs/pile_fidelity/cyl-paper/summary.json]

prints the campaigns' summaries as one Markdown table (the one in ``PERF.md``), with the bias of
each instrument against the ``--paper`` campaign of the same test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np


def _parse_set(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        if not _:
            raise SystemExit(f"--set {item!r}: expected FIELD=VALUE (a Fidelity field)")
        try:
            out[key] = int(value)
        except ValueError:
            out[key] = float(value)
    return out


def _run_one(
    test: str, fidelity: str, overrides: dict, params: dict, seed: int, folder: str, device: str = "cpu"
) -> dict:
    from warpdem.fidelity import with_overrides
    from warpdem.procedures import run_cylinder_lift, run_plate_draw

    fid = with_overrides(fidelity, overrides)
    run = run_cylinder_lift if test == "cylinder" else run_plate_draw
    c0 = time.process_time()
    try:
        run(params or None, fid, seed, folder, device)
    except Exception as exc:  # noqa: BLE001 - reported by the caller, the seed left out
        return {"seed": seed, "cpu_s": time.process_time() - c0, "error": f"{type(exc).__name__}: {exc}"}
    return {"seed": seed, "cpu_s": time.process_time() - c0}


def _final_pile(folder: Path):
    from warpdem.io.frames import load_frames

    fr = load_frames(folder / "frames.npz")
    rec = json.loads((folder / "result.json").read_text())
    return fr["sphere_pos"][-1].astype(np.float64), fr["sphere_radius"].astype(np.float64), fr, rec


def measure_cylinder(folder: Path) -> dict:
    from warpdem.measure import measure_angle_from_spheres, measure_angle_heightmap

    p, r, fr, rec = _final_pile(folder)
    sel = rec["measure_selection"]
    sel = {"z_max": sel["z_max"], "r_max": sel["r_max"], "center": tuple(sel["center"])}
    keep = p[:, 2] <= sel["z_max"]
    body = fr["sphere_body"]
    carried = np.zeros(int(body.max()) + 1, dtype=bool)
    carried[body[~keep]] = True
    m = ~carried[body]
    p, r = p[m], r[m]
    out = {"seed": rec["seed"], "cpu_s": rec.get("cpu_seconds"), "pieces": rec["clump_count"]}
    px = rec["fidelity"]["pixel_size"]
    s3 = measure_angle_from_spheres(p, r, views=3, pixel_size=px, **sel)
    s36 = measure_angle_from_spheres(p, r, views=36, pixel_size=px, **sel)
    flanks36 = [f.angle_deg for v in s36.views for f in v.flanks]
    out["sil3"], out["sil3_view_sd"] = s3.angle_deg, s3.sd_deg
    out["sil36"], out["sil36_flank_sd"] = float(np.mean(flanks36)), float(np.std(flanks36, ddof=1))
    for n in (8, 36, 1):
        h = measure_angle_heightmap(p, r, sectors=n, **sel)
        key = "surface" if n == 1 else f"hm{n}"
        out[key] = h.angle_deg
        if n > 1:
            out[f"{key}_sector_sd"] = h.sd_deg
    out["pile_height_m"] = rec.get("pile_height_m")
    return out


def measure_plate(folder: Path) -> dict:
    from warpdem.procedures.plate_draw import PlateRig, measure_box_slope

    p, r, fr, rec = _final_pile(folder)
    rig = PlateRig(**{k: v for k, v in rec["rig"].items() if k in PlateRig.__dataclass_fields__})
    body_p = fr["body_pos"][-1]
    in_box = (body_p[:, 0] > 0) & (body_p[:, 0] < rig.length) & (np.abs(body_p[:, 1]) < rig.width / 2)
    keep = in_box[fr["sphere_body"]] & (p[:, 0] < rig.length)
    p, r = p[keep], r[keep]
    out = {"seed": rec["seed"], "cpu_s": rec.get("cpu_seconds"), "pieces": rec["clump_count"]}
    s3 = measure_box_slope(p, r, rig, pixel_size=rec["fidelity"]["pixel_size"])
    out["sil"], out["hm3"], out["hm3_strip_sd"] = (
        s3["silhouette"].angle_deg if s3["silhouette"] is not None else float("nan"),
        s3["heightmap_angle_deg"],
        s3["heightmap_sd_deg"],
    )
    out["hm1"] = measure_box_slope(p, r, rig, strips=1)["heightmap_angle_deg"]
    return out


def summarise(rows: list[dict], test: str) -> dict:
    keys = ("sil3", "sil36", "hm8", "hm36", "surface") if test == "cylinder" else ("sil", "hm3", "hm1")
    summ = {"runs": len(rows), "seeds": [r["seed"] for r in rows]}
    cpu = [r["cpu_s"] for r in rows if r.get("cpu_s") is not None]
    summ["cpu_s_mean"] = float(np.mean(cpu)) if cpu else None
    for k in keys:
        v = np.array([r[k] for r in rows if r.get(k) is not None])
        summ[k] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else None, "n": len(v)}
    within = [k for k in rows[0] if k.endswith("_sd")]
    for k in within:
        summ[k + "_mean"] = float(np.mean([r[k] for r in rows]))
    if test == "cylinder" and len(rows) > 1:
        v3, v36 = summ["sil3"]["sd"] ** 2, summ["sil36"]["sd"] ** 2
        summ["instrument_share_sil3"] = float(1 - v36 / v3) if v3 > 0 else None
        summ["sil3_minus_surface_sd"] = float(np.std([r["sil3"] - r["surface"] for r in rows], ddof=1))
    return summ


def _fid_of(doc: dict):
    from warpdem.fidelity import with_overrides

    return with_overrides(doc["fidelity"], doc["overrides"])


def table(paths: list[str], paper: str | None = None) -> str:
    """One Markdown row per campaign summary: pieces, G, dt, CPU s a run, seeds, per instrument the
    mean +- seed sd and (with ``paper``) the bias of the mean against the paper campaign's."""
    ref = json.loads(Path(paper).read_text()) if paper else None
    lines = [
        "| test | fidelity (changes) | params | pieces | G [Pa] | dt [us] | CPU s / run | seeds | "
        "instrument: mean ± seed sd [deg] (bias vs paper) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for path in paths:
        doc = json.loads(Path(path).read_text())
        fid, s = _fid_of(doc), doc["summary"]
        keys = [k for k in s if isinstance(s[k], dict) and "mean" in s[k]]
        cells = []
        for k in keys:
            cell = f"{k} {s[k]['mean']:.1f}"
            if s[k]["sd"] is not None:
                cell += f" ± {s[k]['sd']:.2f}"
            same = ref is not None and ref["test"] == doc["test"] and ref.get("params") == doc.get("params")
            if same and k in ref["summary"] and path != paper:
                cell += f" ({s[k]['mean'] - ref['summary'][k]['mean']:+.1f})"
            cells.append(cell)
        pieces = fid.clump_count if doc["test"] == "cylinder" else fid.plate_clump_count
        params = ", ".join(f"{k}={v:g}" for k, v in doc.get("params", {}).items()) or "centre"
        changes = ", ".join(f"{k}={v:g}" for k, v in doc["overrides"].items()) or "-"
        lines.append(
            f"| {doc['test']} | {doc['fidelity']} ({changes}) | {params} | {pieces} | "
            f"{fid.shear_modulus:.3g} | "
            f"{fid.time_step() * 1e6:.1f} | {s['cpu_s_mean']:.0f} | {s['runs']} | " + "; ".join(cells) + " |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "--table":
        ap = argparse.ArgumentParser(prog="pile_fidelity.py --table")
        ap.add_argument("summaries", nargs="+")
        ap.add_argument("--paper", default=None)
        t = ap.parse_args(argv[1:])
        print(table(t.summaries, t.paper))
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--test", choices=("cylinder", "plate"), required=True)
    ap.add_argument("--fidelity", default="quick", help="preset: smoke, quick or paper")
    ap.add_argument("--set", action="append", default=[], help="FIELD=VALUE: a Fidelity field changed")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE: a material parameter")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    overrides = _parse_set(a.set)
    params = _parse_set(a.param)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = [s for s in range(a.seed0, a.seed0 + a.seeds) if not (out / f"seed{s}" / "result.json").exists()]
    t0 = time.time()
    if todo:
        with ProcessPoolExecutor(max_workers=a.workers) as pool:
            futs = [
                pool.submit(_run_one, a.test, a.fidelity, overrides, params, s, str(out / f"seed{s}"))
                for s in todo
            ]
            for k, f in enumerate(as_completed(futs), 1):
                try:
                    res = f.result()
                    if "error" in res:
                        print(f"[{k}/{len(futs)}] seed {res['seed']} failed: {res['error']}", flush=True)
                        continue
                    print(
                        f"[{k}/{len(futs)}] seed {res['seed']}: {res['cpu_s']:.1f} CPU s "
                        f"({time.time() - t0:.0f} s wall so far)",
                        flush=True,
                    )
                except Exception as exc:  # noqa: BLE001 - a failed seed is reported and left out
                    print(f"[{k}/{len(futs)}] failed: {exc}", flush=True)
    measure = measure_cylinder if a.test == "cylinder" else measure_plate
    rows = []
    for s in range(a.seed0, a.seed0 + a.seeds):
        folder = out / f"seed{s}"
        if (folder / "result.json").exists():
            rows.append(measure(folder))
    if not rows:
        print("no finished run to measure", file=sys.stderr)
        return 1
    summ = summarise(rows, a.test)
    doc = {
        "test": a.test,
        "fidelity": a.fidelity,
        "overrides": overrides,
        "params": params,
        "machine": f"{os.cpu_count()} CPUs, {os.uname().nodename}",
        "rows": rows,
        "summary": summ,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    print(json.dumps(summ, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
