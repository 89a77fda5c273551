"""The hidden-effect story on warpdem's DEM (``docs/calibration.md`` §5), at a budget:

1. **data**: ``warpdem synth truth.toml``: the truth's tests at Table 4's five moistures, 3
   replicates, with measurement noise; the truth (smoke: baseline + air drag, cylinder lifting and
   the throw test; ``smoke_lb``: baseline + liquid bridges whose volume grows with moisture,
   cylinder lifting and plate drawing) stays in its file;
2. **baseline calibration** of the baseline's free stalk-stalk frictions on a 2^k design with a
   linear surrogate (:func:`warpdem.calib.story.design_calibrate`), proposal simulated for real;
3. **compare** at the calibrated baseline (real runs): where it fails;
4. **diagnose**: ranked candidates (projected score test, linearised nested refits, Delta BIC,
   plausibility, collinearity) and the verdict, the sensitivities from the design and one finite
   difference per candidate with common random numbers;
5. **add** the best candidate and **recalibrate** (secant steps, every iterate simulated for real);
6. **compare** again: the error waterfall.

The chain reads truth.toml for the synthesis only, and at the very end for the study's own checks
(was the hidden effect found, is its fitted size near the truth); the workflow never sees it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _spec(ctx, name: str, seeds: int | None = None):
    from warpdem.calib.spec import load_spec

    spec = load_spec(HERE / ctx.settings[name])
    spec.fidelity = ctx.fidelity_name
    spec.cache = str(ctx.cache_dir.resolve())
    spec.device = ctx.device
    spec.executor = ctx.executor if ctx.executor != "dask" else "dask"
    spec.workers = ctx.workers
    if seeds is not None:
        spec.seeds = int(seeds)
    return spec


def _inventory(ctx, step: str, records: dict, seen: set) -> None:
    from warpdem.study.context import InventoryRow

    for key, rec in records.items():
        if key in seen:
            continue
        seen.add(key)
        spec = rec.spec
        req = spec.params
        label = f"{req.get('test')} " + ", ".join(f"{k} {v:g}" for k, v in req.get("conditions", {}).items())
        if req.get("effects"):
            label += " + " + ", ".join(e["name"] for e in req["effects"])
        if rec.cached:
            ctx.cached += 1
        else:
            ctx.computed += 1
        ctx.inventory.append(
            InventoryRow(
                step=step,
                label=label.strip(),
                key=rec.key,
                procedure=str(req.get("test")),
                seed=spec.seed,
                fidelity=spec.fidelity,
                device=rec.device or spec.device,
                status=rec.status,
                cached=bool(rec.cached),
                wall_s=rec.wall_s,
                host=rec.host,
                code_version=spec.code_version,
                params={"parameters": req.get("parameters"), "effects": req.get("effects")},
            )
        )


def _cpu_seconds(records: dict) -> dict:
    """CPU seconds per finished run, by test (the runs' own record)."""
    out: dict[str, list[float]] = {}
    for rec in records.values():
        if rec.status == "done" and rec.result and rec.result.get("cpu_seconds") is not None:
            out.setdefault(rec.spec.params.get("test"), []).append(float(rec.result["cpu_seconds"]))
    return out


def _rmse_text(cmp) -> str:
    """The RMSE per test and response (their own units), plus the overall one for one response."""
    if len(cmp.bias) == 1:
        return f"{cmp.rmse:.3g}"
    return ", ".join(f"{k} {b['rmse']:.3g}" for k, b in cmp.bias.items())


def _cmp_table(cmp):
    t = cmp.table
    rows = [
        [
            r["test"],
            r["moisture"],
            r["measured"],
            r["u_meas"],
            r["simulated"],
            r["u_sim"],
            r["E"],
            r["u_val"],
            "FAILS" if r["fails"] else "",
        ]
        for _, r in t.iterrows()
    ]
    return (
        ["test", "moisture %", "measured", "u_meas", "simulated", "u_sim", "E", "u_val", "|E| > 2 u_val"],
        rows,
    )


def run(ctx) -> None:
    from warpdem.calib import load_measurements, synth
    from warpdem.calib.plots import plot_comparison, plot_diagnosis, plot_waterfall
    from warpdem.calib.spec import Evaluator
    from warpdem.calib.story import run_story
    from warpdem.procedures import get_fidelity
    from warpdem.study import StudyError

    s = ctx.settings
    r = ctx.report
    if ctx.from_paper:
        raise StudyError("the hidden-effect study has no paper numbers: run it without --from-paper")
    if ctx.max_runs is not None:
        ctx.note(
            "--max-runs is not applied by this study (its runs go through warpdem.calib); every run is "
            "cached, so a stopped study resumes anyway"
        )
    truth = _spec(ctx, "truth")
    base = _spec(ctx, "baseline", s.get("seeds"))
    fid = get_fidelity(ctx.fidelity_name)
    ctx.fidelity_lines = fid.describe()
    names = list(s.get("candidates") or []) or None
    r.text(
        "Synthetic measurements are made from a **truth** model that contains an effect the **baseline** "
        "lacks. The workflow (which never reads the truth) calibrates the baseline, compares it with the "
        "data, diagnoses what is missing, adds the best candidate, recalibrates and compares again. Every "
        "simulation is warpdem's DEM at the study's fidelity; the route is the budget one of "
        "`warpdem.calib.story` (a small design with a linear surrogate, one finite difference per candidate "
        "with common random numbers, secant refits), and every *before* and *after* number is measured on "
        "real runs at the parameters the surrogate proposed."
    )
    r.bullets(
        [
            f"fidelity `{ctx.fidelity}` (procedures' preset `{ctx.fidelity_name}`)",
            f"model seeds at the real points: {base.seeds}; seeds of each candidate's finite difference: "
            f"{s.get('candidate_seeds', 1)}",
            "candidates screened: "
            + (", ".join(names) if names else "every registered effect not in the baseline")
            + (
                " (a reduced screen to fit the test budget: `--fidelity smoke_full` screens them all)"
                if names
                else ""
            ),
        ]
    )

    # 1. data
    r.heading("Data: synthetic measurements from the truth")
    meas = ctx.out / "measurements.csv"
    records: dict = {}
    seen: set = set()
    info = synth(truth, meas, cache=ctx.cache_dir, progress=ctx.progress, records=records)
    _inventory(ctx, "synth", records, seen)
    m = load_measurements(meas)
    summary = m.summary()
    cfg = truth.extra["synth"]
    r.text(
        f"`warpdem synth truth.toml`: {info['rows']} measured values, {info['conditions']} conditions "
        f"({', '.join(cfg['tests'])} at moistures {cfg['moisture']} %), {info['replicates']} replicates each "
        f"(each its own simulation seed), measurement noise sd {cfg.get('noise_sd', {})}. The file written "
        f"is `{meas.name}`; it does not name the effect."
    )
    ctx.step("synth", rows=info["rows"], runs=info["runs"])

    # 2-6. the story
    ev = Evaluator(base, summary, progress=ctx.progress)
    log = print if ctx.progress else None
    story = run_story(
        base,
        summary,
        evaluator=ev,
        names=names,
        candidate_seeds=int(s.get("candidate_seeds", 1)),
        rounds=int(s.get("rounds", 2)),
        refit_iterations=int(s.get("refit_iterations", 2)),
        alpha=float(s.get("alpha", 0.01)),
        collinear=float(s.get("collinear", 0.95)),
        log=log,
    )
    _inventory(ctx, "story", ev.records, seen)
    bf, before, d = story.baseline_fit, story.before, story.diagnosis

    r.heading("Baseline calibration on a design")
    r.text(
        f"Free: {', '.join(bf.values)}. A 2^{len(bf.values)} factorial at ± the coefficients' steps plus a "
        "centre point, a linear surrogate per condition, its chi^2 minimised inside the bounds and a trust "
        "box of 2 steps, the proposal simulated for real; another round where the proposal hit the box. "
        "Baseline runs are shared by the five moistures (the baseline has no moisture-dependent term, so "
        "its simulation at 26 % and at 52 % is the same run)."
    )
    r.table(
        (
            ["round", "kind", "values", "chi2 (real)", "chi2 (surrogate)", "RMSE (real)"],
            [
                [
                    h["iteration"],
                    h["kind"],
                    ", ".join(f"{k} {v:.4g}" for k, v in h["values"].items()),
                    h["chi2"],
                    h.get("chi2_surrogate"),
                    h["rmse"],
                ]
                for h in bf.iterations
            ],
        ),
        caption="Design calibration of the baseline",
    )
    r.text(
        f"Surrogate: {story.surrogate['points']} design points, residual sd about the linear model "
        f"{story.surrogate['resid_sd']:.3g} in the responses' units ({story.surrogate['dof']} dof: seed "
        "scatter + curvature)."
    )
    ctx.step("calibrate", values=bf.values, chi2_dof=bf.chi2_dof, rmse=bf.rmse, runs=story.runs["calibrate"])

    r.heading("Compare: the calibrated baseline against the data")
    r.text(
        f"RMSE {_rmse_text(before)}, chi^2/dof {before.chi2:.3g}/{before.dof} = {before.chi2_dof:.3g}; "
        f"{before.failing} of {len(before.table)} conditions fail (|E| > 2 u_val)."
    )
    r.table(_cmp_table(before), caption="Per condition (real runs at the calibrated baseline)")
    for p in plot_comparison(before, ctx.figures_dir, prefix="before"):
        r.figure(
            p,
            {
                "before_parity.png": "Parity (before)",
            }.get(p.name, p.stem.replace("_", " ")),
        )
    ctx.step("compare", rmse=before.rmse, chi2_dof=before.chi2_dof, failing=before.failing)

    r.heading("Diagnose: which effect is missing")
    r.text(
        f"Verdict: **{d.verdict}**"
        + (f" ({', '.join(d.group)})" if d.group else "")
        + ". "
        + " ".join(d.notes)
    )
    cols = [
        "effect",
        "score",
        "p",
        "q",
        "delta_chi2",
        "delta_aic",
        "delta_bic",
        "cv_rmse",
        "fitted",
        "fitted_sd",
        "plausible",
        "admissible",
    ]
    r.table((cols, [[c.get(k) for k in cols] for c in d.candidates]), caption="Candidates, best first")
    if d.separating:
        r.table(
            (
                ["test", "response", "|cos| left", "separates"],
                [[x["test"], x.get("response"), x.get("cos"), x.get("separates")] for x in d.separating],
            ),
            caption="Tests that would separate the indistinguishable pair",
        )
    y = summary["mean"].to_numpy(float)
    for p in plot_diagnosis(d, ev.summary, y, bf.eta, ctx.figures_dir, prefix="diagnose"):
        r.figure(p, p.stem.replace("_", " "))
    ctx.step(
        "diagnose",
        verdict=d.verdict,
        first=d.candidates[0]["effect"] if d.candidates else None,
        runs=story.runs["diagnose"],
    )

    after = story.after
    if story.added:
        f2 = story.fit
        r.heading(f"Add {story.added} and recalibrate")
        r.table(
            (
                ["iteration", "kind", "values", "chi2 (real)", "RMSE (real)"],
                [
                    [
                        h["iteration"],
                        h["kind"],
                        ", ".join(f"{k} {v:.4g}" for k, v in h["values"].items()),
                        h["chi2"],
                        h["rmse"],
                    ]
                    for h in f2.iterations
                ],
            ),
            caption="Secant refit; every iterate is a real simulated point; the best is kept",
        )
        r.heading("Compare again")
        r.text(
            f"RMSE {_rmse_text(after)} (before {_rmse_text(before)}; "
            + ", ".join(
                f"{k} {v['ratio']:.3g}x lower" for k, v in story.rmse_by_response().items() if v["ratio"]
            )
            + "), chi^2/dof "
            f"{after.chi2:.3g}/{after.dof} = {after.chi2_dof:.3g}; {after.failing} of {len(after.table)} "
            "conditions fail."
        )
        r.table(
            (
                ["test/response", "RMSE before", "p (chi2) before", "baseline failed", "RMSE after", "ratio"],
                [
                    [k, v["before"], v["p_before"], "yes" if v["failed_before"] else "no"]
                    + [v["after"], v["ratio"]]
                    for k, v in story.rmse_by_response().items()
                ],
            ),
            caption="Per response: the baseline failed where its chi2 over the response's conditions has "
            "p < 0.01; the story's RMSE ratio is the smallest over those",
        )
        r.table(_cmp_table(after), caption="Per condition (real runs at the recalibrated values)")
        for p in plot_comparison(after, ctx.figures_dir, prefix="after"):
            r.figure(p, p.stem.replace("_", " "))
        ctx.step(
            "recalibrate",
            added=story.added,
            rmse=after.rmse,
            chi2_dof=after.chi2_dof,
            runs=story.runs["recalibrate"],
        )
    else:
        r.note(f"The verdict is {d.verdict}: no effect is added.")

    r.heading("Error waterfall")
    r.table(
        (
            ["step", "effects", "free", "RMSE", "chi2/dof", "max |E|/u_val"],
            [
                [
                    w["step"],
                    ", ".join(w["effects"]),
                    w["n_free"],
                    w["rmse"],
                    w["chi2_dof"],
                    w["max_abs_e_over_uval"],
                ]
                for w in story.waterfall
            ],
        ),
        caption="RMSE after each step (real runs)",
    )
    r.figure(plot_waterfall(story.waterfall, ctx.figure_path("waterfall.png")), "Error waterfall")

    # cost
    all_records = records | ev.records
    cpu = _cpu_seconds(all_records)
    r.heading("What it cost")
    r.table(
        (
            ["step", "runs asked (unique per call)", "seconds"],
            [
                [k, story.runs.get(k), story.seconds.get(k)]
                for k in ("calibrate", "diagnose", "recalibrate", "total")
            ],
        ),
        caption="The story after the synthesis (wall seconds of this invocation; cached runs cost nothing)",
    )
    r.table(
        (
            ["test", "runs", "mean CPU s", "total CPU s"],
            [[t, len(v), sum(v) / len(v), sum(v)] for t, v in sorted(cpu.items())],
        ),
        caption="CPU seconds of the runs (their own record; wall time on a shared machine is longer)",
    )

    # the study's own checks (they read the truth; the workflow did not)
    tr = {e.name: e for e in truth.effects}
    hidden = next(iter(tr), None)
    ratio = story.rmse_ratio() if after is not None else math.nan
    expect = str(s.get("expect", "effect_found"))
    if hidden is None:
        # the null case: the truth is the baseline itself; nothing may be flagged
        ctx.check("null case: verdict nothing_missing", d.verdict == "nothing_missing", d.verdict)
        ctx.check("null case: no effect added", story.added is None, str(story.added))
    elif expect == "indistinguishable":
        # one test type where two effects look alike: the tool must say so, not guess
        ctx.check("verdict indistinguishable", d.verdict == "indistinguishable", d.verdict)
        ctx.check("the hidden effect is in the indistinguishable group", hidden in d.group, str(d.group))
        first = d.separating[0] if d.separating else {}
        ctx.check(
            "a measurement that would separate them is named",
            first.get("cos") is not None and first["cos"] < float(s.get("collinear", 0.95)),
            f"{first.get('test')}/{first.get('response')} |cos| {first.get('cos')}",
        )
        ctx.check("no effect added", story.added is None, str(story.added))
    else:
        ctx.check(
            "the hidden effect is ranked first",
            bool(d.candidates) and d.candidates[0]["effect"] == hidden,
            f"first: {d.candidates[0]['effect'] if d.candidates else None}, truth: {hidden}",
        )
        ctx.check("verdict effect_found", d.verdict == "effect_found", d.verdict)
        ctx.check(
            "RMSE falls at least 3-fold"
            + (" where the baseline failed (per response: different units)" if len(before.bias) > 1 else ""),
            bool(ratio >= 3),
            f"{ratio:.3g}x",
        )
        ctx.check(
            "chi2/dof below 2 after",
            bool(after is not None and after.chi2_dof < 2),
            f"{after.chi2_dof:.3g}" if after is not None else "not recalibrated",
        )
    fitted_vs_truth = None
    if story.added and story.added == hidden:
        phi = story.fit.values.get(f"phi_{hidden}")
        form = tr[hidden].params
        fitted_vs_truth = {"fitted_phi": phi, "truth": {k: str(v.source) for k, v in form.items()}}

    ctx.summary.update(
        {
            "verdict": d.verdict,
            "group": d.group,
            "candidates": [
                {
                    k: c.get(k)
                    for k in (
                        "effect",
                        "score",
                        "p",
                        "q",
                        "delta_chi2",
                        "delta_aic",
                        "delta_bic",
                        "cv_rmse",
                        "fitted",
                        "fitted_sd",
                        "fitted_ci",
                        "parameter_range",
                        "plausible",
                        "admissible",
                        "refit",
                    )
                }
                for c in d.candidates
            ],
            "separating_tests": d.separating,
            "added": story.added,
            "rmse_before": before.rmse,
            "rmse_after": after.rmse if after is not None else None,
            "rmse_ratio": ratio if after is not None else None,
            "rmse_by_response": story.rmse_by_response(),
            "chi2_dof_before": before.chi2_dof,
            "chi2_dof_after": after.chi2_dof if after is not None else None,
            "failing_before": before.failing,
            "failing_after": after.failing if after is not None else None,
            "baseline_values": bf.values,
            "values_after": story.fit.values if story.fit is not None else None,
            "waterfall": story.waterfall,
            "fitted_vs_truth": fitted_vs_truth,
            "story_runs": story.runs,
            "story_seconds": story.seconds,
            "cpu_seconds_per_run": {t: float(np.mean(v)) for t, v in cpu.items()},
        }
    )
