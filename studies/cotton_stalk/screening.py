"""Steps 1-3 of the chain: moisture -> angle (Table 4, Eq. 2), the Plackett-Burman screening
(Tables 3, 5, 6) and the steepest ascent (Table 7)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from warpdem.doe import plackett_burman, two_level_effects
from warpdem.report import fmt, fmt_printed
from warpdem.report.doe import effects_comparison
from warpdem.study import StudyError

from .checks import Finding, findings_bullets, record_findings, selection_findings, significant_factors
from .common import CODES, PAPER_SIGNIFICANT, RULE_PATH, RULE_SELECT, SEED, picture, require, simulate


def step_moisture(ctx, d) -> np.ndarray:
    r = ctx.report
    r.heading("1. Moisture content -> angle of repose (Table 4, Eq. 2)")
    t4, t4s = d["t4"], d["t4s"].set_index("moisture_pct")
    g = t4.groupby("moisture_pct")["value"]
    means, sds = g.mean(), g.std(ddof=1)
    x, y = means.index.to_numpy(float), means.to_numpy(float)
    coef = np.polyfit(x, y, 2)
    resid = y - np.polyval(coef, x)
    r2 = 1.0 - float(resid @ resid) / float(np.sum((y - y.mean()) ** 2))
    eq2 = np.asarray(d["paper"]["eq2"], dtype=float)
    r.text(
        "Quadratic least squares on the five means (the measured angles are physical tests, so the "
        "paper and warpdem columns are the same data: warpdem's column is the refit)."
    )
    r.table(
        (
            ["term", "Eq. 2 (printed)", "refit (warpdem)"],
            [
                ["x^2", fmt_printed(eq2[0]), fmt(coef[0], 5)],
                ["x", fmt_printed(eq2[1]), fmt(coef[1], 5)],
                ["1", fmt_printed(eq2[2]), fmt(coef[2], 5)],
                ["R^2", fmt_printed(d["paper"]["eq2_r2"]), fmt(r2, 4)],
            ],
        ),
        caption="Moisture -> angle: angle = a x^2 + b x + c (x = moisture %, dry basis)",
    )
    rows = []
    for m in sorted(x, reverse=True):
        rows.append(
            [
                fmt(m, 4),
                fmt_printed(t4s.loc[m, "mean_deg"]),
                fmt(means[m], 4),
                fmt_printed(t4s.loc[m, "sd_deg"]),
                fmt(sds[m], 3),
                fmt(np.polyval(eq2, m), 4),
                fmt(np.polyval(coef, m), 4),
            ]
        )
    r.table(
        (["moisture %", "mean (printed)", "mean", "sd (printed)", "sd (n-1)", "Eq. 2", "refit"], rows),
        caption="Replicate scatter of Table 4 (5 repeats each)",
    )
    xs = np.linspace(x.min() - 1, x.max() + 1, 100)
    from warpdem.report.plots import line_plot

    path = line_plot(
        ctx.figure_path("moisture_angle.png"),
        [
            {
                "x": t4["moisture_pct"],
                "y": t4["value"],
                "kind": "points",
                "marker": ".",
                "label": "repeats",
                "alpha": 0.5,
            },
            {"x": x, "y": y, "yerr": sds.to_numpy(), "kind": "points", "label": "mean +- sd"},
            {"x": xs, "y": np.polyval(coef, xs), "label": "refit"},
            {"x": xs, "y": np.polyval(eq2, xs), "style": "k--", "label": "Eq. 2 (printed)"},
        ],
        xlabel="moisture content [% dry basis]",
        ylabel="angle of repose [deg]",
        title="Table 4 and Eq. 2",
    )
    r.figure(path, "Moisture -> angle: Table 4's repeats, the refit and the printed Eq. 2")
    ctx.summary["eq2"] = {
        "refit": coef.tolist(),
        "printed": eq2.tolist(),
        "r2": r2,
        "r2_printed": d["paper"]["eq2_r2"],
    }
    ctx.step("moisture_angle", r2=r2, coefficients=coef.tolist())
    return coef


def select_factors(effects: pd.DataFrame, alpha: float, k: int) -> list[str]:
    ordered = list(effects["factor"])  # sorted by |effect|
    sig = [f for f, p in zip(effects["factor"], effects["p"], strict=True) if p < alpha]
    chosen = sig[:k] + [f for f in ordered if f not in sig][: max(0, k - len(sig))]
    return sorted(chosen, key=CODES.index)


def _selection_line(side: str, selected: list[str], significant: list[str], alpha: float) -> str:
    """'selected' for what the chain carries on, 'significant' only for p < alpha."""
    weak = [c for c in selected if c not in significant]
    return (
        f"selected ({side}): {', '.join(selected)}; significant at p < {alpha:g}: "
        + (", ".join(significant) if significant else "none")
        + (f" (selected although not significant: {', '.join(weak)})" if weak else "")
    )


def _effects_rows(eff: pd.DataFrame) -> dict:
    return {row.factor: row for row in eff.itertuples(index=False)}


def plan_screening(ctx, d):
    """The runs of the Plackett-Burman step: the design's runs, each replicated."""
    from warpdem.study.plan import PlannedStep

    design = plackett_burman([d["factor"][c] for c in CODES], order="paper")
    reps = int(ctx.settings.get("replicates", 1))
    return PlannedStep("plackett-burman", {ctx.procedure("cylinder_lift"): design.n_runs * reps})


def step_screening(ctx, d) -> dict:
    from warpdem.doe.plots import plot_half_normal, plot_pareto

    r = ctx.report
    r.heading("2. Screening: Plackett-Burman (Tables 3, 5, 6)")
    alpha, k = float(ctx.settings["alpha"]), int(ctx.settings["n_significant"])
    factors = [d["factor"][c] for c in CODES]
    design = plackett_burman(factors, order="paper")
    t5 = d["t5"]
    if not np.array_equal(design.coded, t5[CODES].to_numpy(float)):
        raise StudyError(f"{ctx.data_path('pb')}: the coded rows differ from warpdem.doe's PB12_PAPER_TABLE5")
    paper = two_level_effects(design.coded, t5["angle_deg"], names=CODES)
    sel_paper = select_factors(paper, alpha, k)
    sig_paper = sorted(significant_factors(paper, alpha), key=CODES.index)
    r.text(
        "The 12-run design of Table 5 (its run order; a rearrangement of a 12-run Plackett-Burman, the "
        "4 unused columns estimate the error: residual df 4). Effect = mean(+1) - mean(-1); t and p of "
        "the main-effects model. Selection rule: " + RULE_SELECT.format(alpha=alpha, k=k) + "."
    )
    warp = None
    if not ctx.from_paper:
        points = [dict(zip(CODES, design.actual[i], strict=True)) for i in range(design.n_runs)]
        labels = [f"PB run {i + 1}" for i in range(design.n_runs)]
        res = simulate(ctx, d, "plackett-burman", "cylinder_lift", points, SEED["pb"], labels)
        angles = require("plackett-burman", res, labels)
        warp = {"effects": two_level_effects(design.coded, angles, names=CODES), "angles": angles, "res": res}
        warp["selected"] = select_factors(warp["effects"], alpha, k)
        warp["significant"] = sorted(significant_factors(warp["effects"], alpha), key=CODES.index)
    rows = []
    for i in range(design.n_runs):
        row = [str(i + 1)] + [fmt(v) for v in design.coded[i]] + [fmt(t5["angle_deg"][i], 4)]
        if warp:
            res = warp["res"][i]
            row += [fmt(res["mean"], 4) + (f" +- {res['sd']:.2f}" if res["n"] > 1 else "")]
        rows.append(row)
    r.table(
        (["run", *CODES, "paper (EDEM)", *(["warpdem"] if warp else [])], rows),
        caption="Plackett-Burman runs and their angles of repose [deg]",
    )
    pf = paper_fidelity_effects(d, design)
    effects = (
        [("refit", paper)]
        + ([("warpdem", warp["effects"])] if warp else [])
        + ([("warpdem, paper fidelity", pf)] if pf is not None else [])
    )
    r.table(
        effects_comparison(
            effects,
            printed=d["t6"].set_index("factor"),
            labels=d["name"],
            caption="Effects (Table 6): printed, the refit of Table 5, warpdem's simulations",
        )
    )
    findings = selection_findings(paper, sel_paper, alpha, "plackett-burman (paper, refit)")
    if warp:
        findings += selection_findings(warp["effects"], warp["selected"], alpha, "plackett-burman (warpdem)")
    if warp and pf is not None:
        ranking, finding = ranking_against_paper_fidelity(ctx, d, warp["effects"], pf)
        findings.append(finding)
    r.bullets(
        [_selection_line("paper, refit", sel_paper, sig_paper, alpha)]
        + ([_selection_line("warpdem", warp["selected"], warp["significant"], alpha)] if warp else [])
        + findings_bullets(findings)
    )
    for tag, eff in (("paper", paper), ("warpdem", warp["effects"] if warp else None)):
        if eff is None:
            continue
        hn = plot_half_normal(
            eff, ctx.figure_path(f"half_normal_{tag}.png"), title=f"Half-normal plot ({tag})"
        )
        pa = plot_pareto(eff, ctx.figure_path(f"pareto_{tag}.png"), title=f"Pareto chart of |t| ({tag})")
        r.figure(hn, f"Half-normal plot of the Plackett-Burman effects, {tag}")
        r.figure(pa, f"Pareto chart, {tag} (t limit and Bonferroni limit at alpha = 0.05)")
    if warp:
        lo, hi = int(np.argmin(warp["angles"])), int(np.argmax(warp["angles"]))
        for i in (hi, lo):
            picture(
                ctx,
                warp["res"][i]["records"][0],
                f"pile_pb_run{i + 1}.png",
                f"PB run {i + 1}: warpdem pile with the fitted flank lines ({warp['angles'][i]:.1f} deg; "
                f"EDEM {t5['angle_deg'][i]:.2f} deg)",
            )
    ctx.summary["screening"] = {
        "alpha": alpha,
        "paper_ranking": list(paper["factor"]),
        "paper_selected": sel_paper,
        "paper_significant": sig_paper,
        "paper_p": dict(zip(paper["factor"], paper["p"], strict=True)),
        **(
            {
                "warpdem_ranking": list(warp["effects"]["factor"]),
                "warpdem_selected": warp["selected"],
                "warpdem_significant": warp["significant"],
                "warpdem_effects": dict(
                    zip(warp["effects"]["factor"], warp["effects"]["effect"], strict=True)
                ),
                "warpdem_p": dict(zip(warp["effects"]["factor"], warp["effects"]["p"], strict=True)),
            }
            if warp
            else {}
        ),
    }
    if warp and pf is not None:
        ctx.summary["screening"].update(ranking)
    record_findings(ctx, findings, "screening")
    ctx.step(
        "plackett_burman",
        selected=warp["selected"] if warp else sel_paper,
        significant=warp["significant"] if warp else sig_paper,
    )
    return {"paper": paper, "paper_selected": sel_paper, "warpdem": warp}


def paper_fidelity_effects(d, design) -> pd.DataFrame | None:
    """The main effects of warpdem's own angles at the paper's fidelity on Table 5's 12 runs (the
    recorded ``pb_paper_fidelity`` data file), or None where the study names no such file."""
    tpf = d.get("tpf")
    if tpf is None:
        return None
    tpf = tpf.sort_values("run")
    if list(tpf["run"].astype(int)) != list(range(1, design.n_runs + 1)):
        raise StudyError(
            f"pb_paper_fidelity: expected the runs 1..{design.n_runs} of Table 5, found "
            f"{list(tpf['run'].astype(int))}"
        )
    return two_level_effects(design.coded, tpf["angle_deg"].to_numpy(float), names=CODES)


def ranking_against_paper_fidelity(ctx, d, warp: pd.DataFrame, pf: pd.DataFrame, k: int = 3):
    """Whether this fidelity ranks the Plackett-Burman effects' top ``k`` as warpdem does at the
    paper's fidelity on the same 12 runs (so that a compressed or reordered response is a matter of
    fidelity, or not): ``(numbers for summary.json, the honest check as a Finding)``."""
    top_w, top_pf = list(warp["factor"][:k]), list(pf["factor"][:k])
    src = ctx.data_path("pb_paper_fidelity").name
    eff = lambda e, f: float(e.set_index("factor").loc[f, "effect"])  # noqa: E731
    detail = (
        f"this fidelity: {', '.join(f'{f} {eff(warp, f):+.1f}' for f in top_w)}; paper fidelity "
        f"({src}): {', '.join(f'{f} {eff(pf, f):+.1f}' for f in top_pf)} deg"
    )
    agree = sum(a == b for a, b in zip(top_w, top_pf, strict=True))
    # what the two rankings can resolve: a 12-run effect's standard error is 2 sd / sqrt(12 n) for
    # a pile's seed sd (pile_sd_deg) and n piles per run (the reference file has one seed a run)
    settings = getattr(ctx, "settings", {}) or {}
    sd = settings.get("pile_sd_deg")
    resolution = {}
    if isinstance(sd, (int, float)) and not isinstance(sd, bool) and sd > 0:
        reps = int(settings.get("replicates", 1))
        se_w, se_pf = 2 * sd / math.sqrt(12 * reps), 2 * sd / math.sqrt(12)
        z = {f: (eff(warp, f) - eff(pf, f)) / math.hypot(se_w, se_pf) for f in pf["factor"]}
        mags = list(pf["effect"].abs())
        # ranks of the reference whose effect stands clear of the next one (difference > 2 s.e.)
        resolved = 0
        for a, b in zip(mags, mags[1:]):
            if a - b <= 2 * math.sqrt(2) * se_pf:
                break
            resolved += 1
        worst = max(z, key=lambda f: abs(z[f]))
        resolution = {
            "effect_se_deg": se_w,
            "paper_fidelity_effect_se_deg": se_pf,
            "effect_difference_z": z,
            "paper_fidelity_ranks_resolved": resolved,
        }
        detail += (
            f"; standard errors {se_w:.2g} deg (this fidelity, {reps} pile(s) a run) and {se_pf:.2g} "
            f"deg (paper fidelity, one): the paper-fidelity ranking is resolved to rank {resolved} "
            f"(an effect clear of the next by 2 s.e.), the largest difference of one effect is "
            f"{worst} at {z[worst]:+.1f} s.e."
        )
    finding = Finding(
        f"plackett-burman (warpdem): top {k} effects ranked as at paper fidelity",
        top_w == top_pf,
        detail,
        f"top{k}_places_agreeing",
        float(agree),
        float(k),
        "plackett-burman (warpdem)",
    )
    numbers = {
        "paper_fidelity_ranking": list(pf["factor"]),
        "paper_fidelity_effects": dict(zip(pf["factor"], pf["effect"], strict=True)),
        f"top{k}_as_paper_fidelity": top_w == top_pf,
        f"top{k}_set_as_paper_fidelity": set(top_w) == set(top_pf),
        **resolution,
    }
    return numbers, finding


def _target(d) -> tuple[float, float]:
    m = float(d["paper"]["steepest_target_moisture"])
    t4 = d["t4"]
    return m, float(t4.loc[np.isclose(t4["moisture_pct"], m), "value"].mean())


def plan_steepest(ctx, d):
    """The runs of the steepest ascent: ``steepest_steps`` steps, each replicated (the paper's own
    path, when the screening selects its factors, has Table 7's steps at most)."""
    from warpdem.study.plan import PlannedStep

    n = int(ctx.settings["steepest_steps"])
    reps = int(ctx.settings.get("replicates", 1))
    least = min(n, len(d["t7"])) * reps
    return PlannedStep(
        "steepest ascent",
        {ctx.procedure("cylinder_lift"): n * reps},
        least=least,
        depends=f"the paper's path has {len(d['t7'])} steps (Table 7), when the screening selects "
        + ", ".join(PAPER_SIGNIFICANT),
    )


def step_steepest(ctx, d, screening) -> dict:
    from warpdem.doe import path_relative_errors
    from warpdem.report.plots import line_plot

    r = ctx.report
    r.heading("3. Steepest ascent (Table 7)")
    m, target = _target(d)
    t7 = d["t7"]
    rel_p, best_p = path_relative_errors(t7["angle_deg"], target)
    r.text(
        f"Target: {target:.2f} deg, the physical angle at {m:g} % moisture (Table 4). Path rule: {RULE_PATH}."
    )
    warp = None
    if screening["warpdem"]:
        sel = screening["warpdem"]["selected"]
        n = int(ctx.settings["steepest_steps"])
        if sel == PAPER_SIGNIFICANT:
            path = t7[sel].iloc[:n].reset_index(drop=True)
        else:
            eff = _effects_rows(screening["warpdem"]["effects"])
            cols = {}
            for c in sel:
                f = d["factor"][c]
                sign = 1.0 if eff[c].effect >= 0 else -1.0
                start = f.low if sign > 0 else f.high
                cols[c] = start + sign * (f.high - f.low) / 5.0 * np.arange(n)
            path = pd.DataFrame(cols)
        points = [dict(path.iloc[i]) for i in range(len(path))]
        labels = [f"step {i + 1}" for i in range(len(path))]
        res = simulate(ctx, d, "steepest ascent", "cylinder_lift", points, SEED["steepest"], labels)
        angles = require("steepest ascent", res, labels)
        rel_w, best_w = path_relative_errors(angles, target)
        warp = {"selected": sel, "path": path, "angles": angles, "rel": rel_w, "best": best_w, "res": res}
        warp["pb_effects"] = screening["warpdem"]["effects"]
    rows = []
    for i in range(len(t7)):
        row = [str(i + 1)] + [fmt(t7[c][i], 3) for c in PAPER_SIGNIFICANT]
        row += [fmt_printed(t7["angle_deg"][i]), fmt_printed(t7["rel_error_pct"][i]), fmt(rel_p[i], 4)]
        if warp and i < len(warp["path"]):
            row += [", ".join(f"{c}={warp['path'][c][i]:.4g}" for c in warp["selected"])]
            row += [fmt(warp["angles"][i], 4), fmt(warp["rel"][i], 4)]
        elif warp:
            row += ["", "", ""]
        rows.append(row)
    head = ["step", *PAPER_SIGNIFICANT, "paper angle", "rel. err % (printed)", "rel. err % (refit)"]
    r.table(
        (head + (["warpdem path", "warpdem angle", "warpdem rel. err %"] if warp else []), rows),
        caption="Steepest ascent: angles [deg] and relative error against the target",
    )
    r.bullets(
        [f"paper: step {best_p + 1} is nearest the target ({rel_p[best_p]:.3f} %): centre of Table 8"]
        + (
            [
                f"warpdem: step {warp['best'] + 1} is nearest the target ({warp['rel'][warp['best']]:.3f} %)",
                "warpdem's path steps its selected factors "
                + ", ".join(warp["selected"])
                + "; significant of them: "
                + (
                    ", ".join(c for c in warp["selected"] if c in screening["warpdem"]["significant"])
                    or "none"
                ),
            ]
            if warp
            else []
        )
    )
    series = [
        {
            "x": np.arange(1, len(t7) + 1),
            "y": t7["angle_deg"],
            "kind": "both",
            "style": "--",
            "label": "paper (EDEM)",
        }
    ]
    if warp:
        series.append(
            {
                "x": np.arange(1, len(warp["angles"]) + 1),
                "y": warp["angles"],
                "kind": "both",
                "label": "warpdem",
            }
        )
    path_png = line_plot(
        ctx.figure_path("steepest_ascent.png"),
        series,
        xlabel="step",
        ylabel="angle of repose [deg]",
        title="Steepest ascent",
        hlines=[(target, f"target {target:.2f} deg")],
    )
    r.figure(path_png, "Steepest ascent: angle per step against the target")
    if warp:
        picture(
            ctx,
            warp["res"][warp["best"]]["records"][0],
            "pile_steepest_best.png",
            f"Steepest ascent step {warp['best'] + 1} (warpdem, {warp['angles'][warp['best']]:.1f} deg)",
        )
        ctx.summary["steepest"] = {
            "warpdem_best_step": warp["best"] + 1,
            "warpdem_angles": warp["angles"].tolist(),
        }
    ctx.summary.setdefault("steepest", {})["paper_best_step"] = best_p + 1
    ctx.step("steepest_ascent", best_step=(warp["best"] if warp else best_p) + 1)
    return {"paper_best": best_p, "warpdem": warp}
