"""Steps 4-6 of the chain: the Box-Behnken design and its response surface (Tables 8-10), the
inverse solutions per moisture (Table 11) and the moisture -> parameter model (Eq. 4)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from warpdem.doe import Factor, fit_response_surface, nearest_reachable, solve_target
from warpdem.errors import InputError
from warpdem.report import Table, fmt
from warpdem.report.doe import (
    anova_comparison,
    anova_table,
    coefficients_table,
    fit_statistics_table,
    surface_figures,
)
from warpdem.study import StudyError

from .checks import findings_bullets, record_findings, surface_findings, surface_statistics
from .common import (
    CODES,
    PAPER_SIGNIFICANT,
    RULE_BBD,
    RULE_INVERSE,
    SEED,
    picture,
    rel_error,
    require,
    simulate,
)


def _bbd_rows(t9: pd.DataFrame, centre_points: int) -> pd.DataFrame:
    """Table 9's rows in its run order, keeping its first ``centre_points`` centre runs."""
    centre = (t9[PAPER_SIGNIFICANT] == 0).all(axis=1)
    keep = ~centre | (centre.cumsum() <= centre_points)
    return t9[keep].reset_index(drop=True)


def _surface_section(ctx, tag: str, quad, reduced, *, anova: bool = True) -> None:
    r = ctx.report
    if anova:
        r.table(anova_table(quad, caption=f"ANOVA of the full quadratic, {tag} (partial SS)"))
    alpha_out = ctx.settings["reduced_alpha_out"]
    r.table(
        coefficients_table(reduced, caption=f"Reduced model, {tag} (backward elimination at p > {alpha_out})")
    )
    surface_figures(r, reduced, ctx.figure_path, f"{tag}_reduced")


def plan_bbd(ctx, d):
    """The runs of the Box-Behnken step: Table 9's rows with ``bbd_centre_points`` centre runs,
    each replicated."""
    from warpdem.study.plan import PlannedStep

    rows = len(_bbd_rows(d["t9"], int(ctx.settings["bbd_centre_points"])))
    reps = int(ctx.settings.get("replicates", 1))
    return PlannedStep("box-behnken", {ctx.procedure("cylinder_lift"): rows * reps})


def plan_inverse(ctx, d) -> list:
    """The runs of the inverse check (``inverse_check``): Table 11's moistures whose target the
    warpdem surface reaches, each replicated; none without the check."""
    from warpdem.study.plan import PlannedStep

    if not ctx.settings.get("inverse_check"):
        return []
    reps = int(ctx.settings.get("replicates", 1))
    return [
        PlannedStep(
            "inverse check",
            {ctx.procedure("cylinder_lift"): len(d["t11"]) * reps},
            least=0,
            depends="the moistures whose target angle warpdem's surface reaches",
        )
    ]


def step_bbd(ctx, d, steepest) -> dict:
    r = ctx.report
    r.heading("4. Box-Behnken design and response surface (Tables 8-10)")
    t8 = d["t8"].set_index("code")
    pf = [Factor(c, float(t8.loc[c, "low"]), float(t8.loc[c, "high"])) for c in PAPER_SIGNIFICANT]
    t9 = d["t9"]
    alpha_out = float(ctx.settings["reduced_alpha_out"])
    z = t9[PAPER_SIGNIFICANT].to_numpy(float)
    quad_p = fit_response_surface(z, t9["angle_deg"], pf, model="quadratic", response="angle")
    red_p = fit_response_surface(
        z, t9["angle_deg"], pf, model="reduced", alpha_out=alpha_out, response="angle"
    )
    r.text(f"Levels rule for warpdem's design: {RULE_BBD}.")
    printed = {row.source: row._asdict() for row in d["t10"].itertuples(index=False)}
    r.table(
        anova_comparison(
            quad_p,
            printed,
            caption="ANOVA of Table 9, full quadratic: Table 10 as printed against warpdem.doe's refit",
        )
    )
    eq3 = d["paper"]["eq3_actual"]
    centre = {c: float(t8.loc[c, "centre"]) for c in PAPER_SIGNIFICANT}
    eq3_centre = eq3["Intercept"] + sum(
        v * (centre[t[:2]] ** (2 if t.endswith("^2") else 1)) for t, v in eq3.items() if t != "Intercept"
    )
    r.table(
        fit_statistics_table(
            [("paper refit", quad_p)],
            printed=d["paper"]["bbd_fit"],
            caption="Fit statistics of the full quadratic",
        )
    )
    r.note(
        f"The paper prints R^2 = 0.9900, but Table 10's own sums of squares give 1 - 71.30/1912.22 = "
        f"{1 - 71.30 / 1912.22:.4f}, which is what the refit of Table 9 gives "
        f"({quad_p.fit_statistics()['r2']:.4f}). "
        f"Eq. 3 as printed (actual units) gives {eq3_centre:.1f} deg at the design centre, where Table 9's "
        f"centre runs average {t9.loc[(z == 0).all(axis=1), 'angle_deg'].mean():.2f} deg and the refit "
        "reduced model "
        f"{float(red_p.predict(np.zeros((1, 3)))[0]):.2f} deg: Eq. 3 is garbled, the chain uses the refit."
    )
    ctx.note(
        "Eq. 3 as printed is not consistent with Table 9; the paper's side of steps 5-6 uses the refit "
        "of Table 9."
    )
    found_p = surface_findings(quad_p, "box-behnken (paper, Table 9)")
    r.text("Does the refit of Table 9 beat a constant (the full quadratic's statistics)?")
    r.bullets(findings_bullets(found_p))
    _surface_section(ctx, "paper", quad_p, red_p, anova=False)  # its ANOVA is the comparison above
    out = {"paper": {"factors": pf, "quad": quad_p, "reduced": red_p}, "warpdem": None}
    fig_p = surface_statistics(quad_p)
    ctx.summary["bbd"] = {
        "paper_refit_r2": quad_p.fit_statistics()["r2"],
        "paper_r2_printed": d["paper"]["bbd_fit"]["r2"],
        "paper_model_p": fig_p["model_p"],
        "paper_adeq_precision": fig_p["adeq_precision"],
        "paper_adj_r2": fig_p["adj_r2"],
        "paper_centre_sd": _centre_sd(z, t9["angle_deg"]),
    }
    record_findings(ctx, found_p, "bbd")
    warp = steepest["warpdem"]
    if warp is None:
        ctx.step("box_behnken", r2=quad_p.fit_statistics()["r2"])
        return out
    from warpdem.procedures import PAPER_FACTORS

    sel, path, best = warp["selected"], warp["path"], warp["best"]
    m_steps, power = _steps_for_power(ctx, d, warp)
    ctx.summary.setdefault("bbd", {})["warpdem_level_steps"] = m_steps
    ctx.summary["bbd"]["warpdem_level_power"] = power
    wf = []
    for c in sel:
        f = d["factor"][c]
        phys = PAPER_FACTORS[d["name"][c]]
        mid = float(path[c][best])
        step = float(path[c][1] - path[c][0]) if len(path) > 1 else (f.high - f.low) / 5.0
        half = m_steps * (abs(step) if step else (f.high - f.low) / 5.0)
        half = min(
            half,
            mid - phys.minimum if phys.min_inclusive else 0.999 * (mid - phys.minimum),
            phys.maximum - mid,
        )
        if not half > 0:
            raise StudyError(
                f"box-behnken: factor {c} centred at {mid:g} has no room inside its physical range"
            )
        wf.append(Factor(c, mid - half, mid + half))
    rows9 = _bbd_rows(t9, int(ctx.settings["bbd_centre_points"]))
    zc = rows9[PAPER_SIGNIFICANT].to_numpy(float)
    actual = np.column_stack([f.decode(zc[:, j]) for j, f in enumerate(wf)])
    points = [dict(zip(sel, actual[i], strict=True)) for i in range(len(rows9))]
    labels = [f"BBD run {int(rw)}" for rw in rows9["run"]]
    res = simulate(ctx, d, "box-behnken", "cylinder_lift", points, SEED["bbd"], labels)
    angles = require("box-behnken", res, labels)
    quad_w = fit_response_surface(zc, angles, wf, model="quadratic", response="angle")
    red_w = fit_response_surface(zc, angles, wf, model="reduced", alpha_out=alpha_out, response="angle")
    r.table(
        Table(
            ["factor", "-1", "0", "+1", "paper (Table 8)"],
            [
                [
                    f.name,
                    fmt(f.low, 4),
                    fmt(f.centre, 4),
                    fmt(f.high, 4),
                    (
                        " / ".join(f"{t8.loc[f.name, k]:g}" for k in ("low", "centre", "high"))
                        if f.name in t8.index
                        else "not in the paper's design"
                    ),
                ]
                for f in wf
            ],
            caption="warpdem's Box-Behnken levels",
        )
    )
    if "expected_model_f" in power:
        r.text(
            f"Box half-width: {m_steps} path step(s). With the Plackett-Burman effects as a linear "
            f"response and a pile's seed sd of {power['pile_sd_deg']:.2g} deg (the fidelity's "
            f"pile_sd_deg; {power['replicates']} pile(s) per design point, so "
            f"{power['point_sd_deg']:.2g} deg per point), this box expects a model F of "
            f"{power['expected_model_f']:.3g} against "
            f"F(0.01; 9, 7) = {power['f_crit']:.3g}"
            + ("" if power["reached"] else " (not reached even at 5 steps: expect a surface in the noise)")
            + "."
        )
    rows = []
    for i, rw in rows9.iterrows():
        rows.append(
            [str(int(rw["run"]))]
            + [fmt(v) for v in zc[i]]
            + [
                fmt(rw["angle_deg"], 4),
                fmt(res[i]["mean"], 4) + (f" +- {res[i]['sd']:.2f}" if res[i]["n"] > 1 else ""),
            ]
        )
    r.table(
        (["run", *[f"{c} (coded)" for c in sel], "paper (EDEM)", "warpdem"], rows),
        caption="Box-Behnken runs [deg] (Table 9's coded rows; warpdem's factors and levels above)",
    )
    r.table(
        fit_statistics_table(
            [("paper refit", quad_p), ("warpdem", quad_w)],
            printed=d["paper"]["bbd_fit"],
            caption="Fit statistics of the full quadratic: paper (printed, refit) and warpdem",
        )
    )
    found_w = surface_findings(quad_w, "box-behnken (warpdem)")
    centre_angles = [
        float(rec.result["angle_deg"])
        for i in range(len(rows9))
        if (zc[i] == 0).all()
        for rec in res[i]["records"]
        if rec.ok
    ]
    # the design's rows are the points' means (replicates averaged): the centre *points'* sd is the
    # pure error the surface is fitted against; one pile's sd at the centre is reported beside it
    centre_means = [res[i]["mean"] for i in range(len(rows9)) if (zc[i] == 0).all() and res[i]["n"]]
    centre_sd = _centre_sd(np.zeros((len(centre_means), 3)), centre_means)
    centre_pile_sd = _centre_sd(np.zeros((len(centre_angles), 3)), centre_angles)
    reps = int(ctx.settings.get("replicates", 1))
    r.text(
        "Does warpdem's surface beat a constant? The full quadratic's statistics, before any term is "
        "dropped (the reduced model below is chosen by its p values and so looks better than it is):"
    )
    r.bullets(
        [
            *findings_bullets(found_w),
            f"sd of the {len(centre_means)} centre points: {centre_sd:.2f} deg (paper, Table 9: "
            f"{ctx.summary['bbd']['paper_centre_sd']:.2f} deg, one EDEM run a point)"
            + (
                f"; each point is the mean of {reps} piles, and one pile's sd over the "
                f"{len(centre_angles)} centre piles is {centre_pile_sd:.2f} deg"
                if reps > 1
                else ""
            ),
        ]
    )
    _surface_section(ctx, "warpdem", quad_w, red_w)
    centre_runs = [res[i]["records"][0] for i in range(len(rows9)) if (zc[i] == 0).all()]
    if centre_runs:
        picture(ctx, centre_runs[0], "pile_bbd_centre.png", "Box-Behnken centre point (warpdem)")
    out["warpdem"] = {"factors": wf, "quad": quad_w, "reduced": red_w}
    fig_w = surface_statistics(quad_w)
    ctx.summary["bbd"].update(
        {
            "warpdem_factors": {f.name: [f.low, f.high] for f in wf},
            "warpdem_selected": list(sel),
            "warpdem_r2": quad_w.fit_statistics()["r2"],
            "warpdem_adj_r2": fig_w["adj_r2"],
            "warpdem_pred_r2": fig_w["pred_r2"],
            "warpdem_model_p": fig_w["model_p"],
            "warpdem_adeq_precision": fig_w["adeq_precision"],
            "warpdem_centre_sd": centre_sd,
            "warpdem_centre_n": len(centre_means),
            "warpdem_centre_pile_sd": centre_pile_sd,
            "warpdem_centre_piles": len(centre_angles),
            "warpdem_replicates": reps,
            "warpdem_reduced_terms": red_w.term_names,
            "warpdem_equation_actual": red_w.equation("actual", digits=6),
        }
    )
    record_findings(ctx, found_w, "bbd")
    # the other checks on what went into this surface: the factors carried from the screening
    # and the Box-Behnken piles themselves (recorded where they were made; listed here too)
    ctx.summary["bbd"]["checks"] += [
        c for c in ctx.summary.get("checks", []) if c["step"] in ("plackett-burman (warpdem)", "box-behnken")
    ]
    ctx.step(
        "box_behnken",
        r2=quad_w.fit_statistics()["r2"],
        model_p=fig_w["model_p"],
        adeq_precision=fig_w["adeq_precision"],
        centre_sd=centre_sd,
        terms=red_w.term_names,
    )
    return out


def _steps_for_power(ctx, d, warp) -> tuple[int, dict]:
    """The half-width of warpdem's Box-Behnken box in path steps (RULE_BBD): the smallest m in
    1..5 for which the expected model mean square of the full quadratic on Table 9's 17 rows, with
    the Plackett-Burman effects of the selected factors as a linear response (coded coefficient
    b_j = effect_j / (Table 3 range_j) x m x step_j), reaches F(0.01; 9, 7) times the pile's seed
    variance divided by the replicates per design point (each row of the design is the mean of
    ``replicates`` piles). Returns (m, the figures behind it for the report and summary.json)."""
    from scipy.stats import f as f_dist

    sd = ctx.settings.get("pile_sd_deg")
    if sd is None or "pb_effects" not in warp:
        return 1, {"rule": "one path step (no pile_sd_deg stated)"}
    if isinstance(sd, bool) or not isinstance(sd, (int, float)) or not math.isfinite(sd) or sd <= 0:
        raise StudyError(
            f"study.toml: pile_sd_deg = {sd!r} is not allowed: expected one pile's seed sd in deg, "
            "a number > 0"
        )
    reps = int(ctx.settings.get("replicates", 1))
    point_sd = float(sd) / math.sqrt(reps)
    eff = warp["pb_effects"].set_index("factor")["effect"]
    path = warp["path"]
    slope_steps = []
    for c in warp["selected"]:
        f = d["factor"][c]
        step = float(path[c][1] - path[c][0]) if len(path) > 1 else (f.high - f.low) / 5.0
        slope_steps.append(float(eff[c]) / (f.high - f.low) * abs(step))
    f_crit = float(f_dist.ppf(0.99, 9, 7))
    # a Box-Behnken design's linear terms: 8 non-zero rows each, so SS_j = 8 b_j^2
    ss_one = 8.0 * float(np.sum(np.square(slope_steps)))
    m = 5
    for k in range(1, 6):
        if ss_one * k * k / 9.0 >= f_crit * point_sd**2:
            m = k
            break
    expected_f = ss_one * m * m / 9.0 / point_sd**2
    return m, {
        "pile_sd_deg": float(sd),
        "replicates": reps,
        "point_sd_deg": point_sd,
        "f_crit": f_crit,
        "expected_model_f": expected_f,
        "coded_effect_per_step_deg": dict(zip(warp["selected"], slope_steps, strict=True)),
        "reached": expected_f >= f_crit,
    }


def _centre_sd(coded, y) -> float:
    """Sample sd of the responses at the design's centre (coded 0), NaN with fewer than two."""
    z = np.atleast_2d(np.asarray(coded, dtype=float))
    yc = np.asarray(y, dtype=float)[(np.abs(z) < 1e-9).all(axis=1)]
    return float(np.std(yc, ddof=1)) if len(yc) > 1 else math.nan


def _solve(surface, target: float, n_samples: int = 200) -> dict:
    """Chosen solution, level-set ranges, or the unreachable range."""
    try:
        sol = solve_target(surface, target, n_samples=n_samples, seed=0)
    except InputError as exc:
        lo, hi = getattr(exc, "low", math.nan), getattr(exc, "high", math.nan)
        out = {"ok": False, "why": f"unreachable (surface spans {lo:.2f}-{hi:.2f} deg in the box)"}
        # the best the box can do (its extreme on the target's side, nearest the centre): what the
        # verification simulates, flagged, so that every moisture gets a measured error
        near = nearest_reachable(surface, target, seed=0)
        out["nearest"] = {f.name: float(near.chosen()[f.name]) for f in near.factors}
        out["nearest_predicted"] = near.chosen_prediction
        return out
    samples = sol.samples()
    out = {"ok": True, "n_samples": len(samples), "predicted": sol.chosen_prediction}
    for f in sol.factors:
        out[f.name] = float(sol.chosen()[f.name])
        if len(samples):
            out[f"{f.name}_range"] = (float(samples[f.name].min()), float(samples[f.name].max()))
    return out


def step_inverse(ctx, d, bbd) -> dict:
    r = ctx.report
    r.heading("5. Inverse: parameters for each moisture (Table 11)")
    r.text(
        "The targets are Table 4's physical angles. The solutions form a level set (a surface in the "
        f"3-factor box): rule {RULE_INVERSE}. The ranges give the spread of each factor over the level set."
    )
    t11 = d["t11"].set_index("moisture_pct")
    red_p = bbd["paper"]["reduced"]
    warp_s = bbd["warpdem"]["reduced"] if bbd["warpdem"] else None
    rows, found = [], {"paper": {}, "warpdem": {}}
    for m in sorted(t11.index):
        target = float(d["t4"].loc[np.isclose(d["t4"]["moisture_pct"], m), "value"].mean())
        printed = t11.loc[m]
        pred_printed = float(red_p.predict_actual(np.array([[printed[c] for c in PAPER_SIGNIFICANT]]))[0])
        sp = _solve(red_p, target)
        found["paper"][m] = sp
        row = [
            fmt(m, 4),
            fmt(target, 4),
            ", ".join(f"{printed[c]:.3f}" for c in PAPER_SIGNIFICANT),
            fmt(pred_printed, 4),
        ]
        row.append(", ".join(f"{sp[c]:.4f}" for c in PAPER_SIGNIFICANT) if sp["ok"] else sp["why"])
        if warp_s is not None:
            sw = _solve(warp_s, target)
            found["warpdem"][m] = sw
            names = warp_s.names
            row.append(
                ", ".join(f"{c}={sw[c]:.4f}" for c in names)
                if sw["ok"]
                else sw["why"]
                + "; nearest: "
                + ", ".join(f"{c}={sw['nearest'][c]:.4f}" for c in names)
                + f" ({sw['nearest_predicted']:.2f} deg)"
            )
            row.append(
                "; ".join(
                    f"{c} {sw[c + '_range'][0]:.3g}-{sw[c + '_range'][1]:.3g}"
                    for c in names
                    if c + "_range" in sw
                )
                if sw["ok"]
                else ""
            )
        rows.append(row)
    head = [
        "moisture %",
        "target deg",
        "Table 11 x1, x2, x5",
        "refit surface at Table 11's",
        "paper refit: x1, x2, x5",
    ]
    r.table(
        (head + (["warpdem: chosen", "warpdem: level-set ranges"] if warp_s is not None else []), rows),
        caption="Inverse solutions (chosen: nearest the design centre)",
        notes=[
            "Table 11's parameters predict, on the refit of Table 9, the angles in the 4th column: "
            "the printed optimiser output does not sit on the refit surface's level set (Eq. 3 is "
            "garbled, and the optimiser is Design-Expert's, whose rule the paper does not state)."
        ],
    )
    if warp_s is not None and ctx.settings.get("inverse_check"):
        ms = [m for m in sorted(t11.index) if found["warpdem"][m]["ok"]]
        points = [{c: found["warpdem"][m][c] for c in warp_s.names} for m in ms]
        labels = [f"inverse {m:g} %" for m in ms]
        res = simulate(ctx, d, "inverse check", "cylinder_lift", points, SEED["inverse"], labels)
        rows = []
        for m, rs in zip(ms, res, strict=True):
            target = float(t11.loc[m, "physical_angle_deg"])
            rows.append(
                [
                    fmt(m, 4),
                    fmt(target, 4),
                    fmt(t11.loc[m, "sim_angle_deg"], 4),
                    fmt(t11.loc[m, "rel_error_pct"], 3),
                    fmt(rs["mean"], 4),
                    fmt(rel_error(rs["mean"], target), 3),
                ]
            )
        r.table(
            (
                [
                    "moisture %",
                    "physical",
                    "paper sim",
                    "paper rel. err %",
                    "warpdem sim",
                    "warpdem rel. err %",
                ],
                rows,
            ),
            caption="The solved parameters simulated again (Table 11's check)",
        )
    ctx.summary["inverse"] = {
        side: {
            f"{m:g}": {k: v for k, v in s.items() if not k.endswith("_range")} for m, s in found[side].items()
        }
        for side in found
        if found[side]
    }
    ctx.step(
        "inverse", solved=sum(s["ok"] for s in found["warpdem"].values()) if warp_s is not None else None
    )
    return found


def _compose(coef, surface, moistures) -> pd.DataFrame:
    rows = []
    for m in moistures:
        target = float(np.polyval(coef, m))
        s = _solve(surface, target, n_samples=32)
        rows.append(
            {
                "moisture": float(m),
                "target": target,
                "ok": s["ok"],
                **{c: s.get(c, math.nan) for c in surface.names},
                "predicted": s.get("predicted", s.get("nearest_predicted", math.nan)),
                **{f"{c}_nearest": (s.get("nearest") or {}).get(c, math.nan) for c in surface.names},
            }
        )
    return pd.DataFrame(rows)


def step_moisture_parameters(ctx, d, coef, bbd) -> dict:
    from warpdem.report.plots import panel_plot

    r = ctx.report
    r.heading("6. Moisture -> parameters (Eq. 4)")
    r.text(
        "Eq. 4 sets the moisture -> angle fit equal to the response surface; for each moisture the "
        f"parameters are the inverse solution ({RULE_INVERSE}). Paper side: the printed Eq. 2 with the "
        "refit of Table 9; warpdem side: warpdem's refit of Table 4 with warpdem's own surface."
    )
    a, b, n = ctx.settings["curve_moistures"]
    grid = np.linspace(float(a), float(b), int(n))
    eq2 = np.asarray(d["paper"]["eq2"], dtype=float)
    paper_curve = _compose(eq2, bbd["paper"]["reduced"], grid)
    warp_s = bbd["warpdem"]["reduced"] if bbd["warpdem"] else None
    warp_curve = _compose(coef, warp_s, grid) if warp_s is not None else None
    t1213, t11 = d["t1213"], d["t11"]
    factors = list(dict.fromkeys(PAPER_SIGNIFICANT + (warp_s.names if warp_s is not None else [])))
    panels = []
    for c in factors:
        series = []
        if c in paper_curve:
            series.append({"x": grid, "y": paper_curve[c], "style": "k--", "label": "paper (Eq. 2 + refit)"})
            series.append(
                {"x": t11["moisture_pct"], "y": t11[c], "kind": "points", "marker": "s", "label": "Table 11"}
            )
            v = t1213[t1213["test"] == "cylinder_lift"]
            series.append(
                {"x": v["moisture_pct"], "y": v[c], "kind": "points", "marker": "^", "label": "Tables 12-13"}
            )
        if warp_curve is not None and c in warp_curve:
            series.append({"x": grid, "y": warp_curve[c], "label": "warpdem"})
        panels.append({"series": series, "ylabel": f"{c} {d['name'][c]}", "title": c})
    path = panel_plot(
        ctx.figure_path("moisture_parameters.png"),
        panels,
        xlabel="moisture content [%]",
        title="Moisture -> parameters (nearest-centre solutions; gaps: target unreachable in the box)",
    )
    r.figure(path, "Moisture -> parameter curves, paper and warpdem")
    wanted = [*ctx.settings["verification_moistures"], float(d["paper"]["throwing_moisture"])]
    all_v = sorted(set(float(m) for m in [*t1213["moisture_pct"], *wanted]))
    comp_p = _compose(eq2, bbd["paper"]["reduced"], all_v).set_index("moisture")
    comp_w = _compose(coef, warp_s, all_v).set_index("moisture") if warp_s is not None else None
    printed = t1213[t1213["test"] == "cylinder_lift"].set_index("moisture_pct")
    rows = []
    for m in all_v:
        row = [
            fmt(m, 4),
            fmt(printed.loc[m, "eq2_angle_deg"], 4) if m in printed.index else "",
            fmt(np.polyval(eq2, m), 4),
            fmt(np.polyval(coef, m), 4),
        ]
        row.append(
            ", ".join(f"{printed.loc[m, c]:.3f}" for c in PAPER_SIGNIFICANT)
            if m in printed.index
            else (
                ", ".join(f"{v:.3f}" for v in d["paper"]["throwing_parameters"].values())
                if math.isclose(m, float(d["paper"]["throwing_moisture"]))
                else ""
            )
        )
        cp = comp_p.loc[m]
        row.append(", ".join(f"{cp[c]:.4f}" for c in PAPER_SIGNIFICANT) if cp["ok"] else "unreachable")
        if comp_w is not None:
            cw = comp_w.loc[m]
            row.append(
                ", ".join(f"{c}={cw[c]:.4f}" for c in warp_s.names)
                if cw["ok"]
                else "unreachable; nearest: "
                + ", ".join(f"{c}={cw[c + '_nearest']:.4f}" for c in warp_s.names)
                + f" (predicts {cw['predicted']:.2f} deg)"
            )
        rows.append(row)
    head = [
        "moisture %",
        "Eq. 2 angle (printed)",
        "Eq. 2",
        "warpdem fit",
        "paper params (printed)",
        "paper refit composed",
    ]
    r.table(
        (head + (["warpdem composed"] if comp_w is not None else []), rows),
        caption="Parameters at the verification and throwing moistures",
    )
    if warp_curve is not None:
        path = write_calibrated_model(ctx, d, warp_curve, warp_s.names)
        r.text(
            f"warpdem's calibrated moisture -> parameter model is written as a model specification, "
            f"`{path.name}` (the composed parameters above on the {len(grid)}-point moisture grid, "
            "linear between them; the box's nearest point where the target is out of reach). "
            "Compare it with the paper's measurements and ask what it misses: "
            f"`warpdem compare {path} {ctx.study.root / 'measurements.csv'}` "
            "and `warpdem diagnose` with the same arguments."
        )
    ctx.step("moisture_parameters")
    return {"paper": comp_p, "warpdem": comp_w, "names": warp_s.names if warp_s is not None else None}


def write_calibrated_model(ctx, d, curve: pd.DataFrame, names: list[str]):
    """warpdem's calibrated model as a :mod:`warpdem.calib` specification (``calibrated_model.toml``
    in the output folder): every factor of the reduced surface as ``interp(moisture, grid, values)``
    (the solved value, or the box's nearest point where the target is unreachable), the others at
    Table 2's centre, the procedures at the study's fidelity (preset and overrides), the cylinder
    test by its silhouettes and the plate test by its height map, as the verification step."""
    from warpdem.calib.spec import dump_toml

    grid = [round(float(m), 6) for m in curve["moisture"]]
    params = {}
    for c in CODES:
        name = d["name"][c]
        if c in names:
            vals = [float(row[c] if bool(row["ok"]) else row[c + "_nearest"]) for _, row in curve.iterrows()]
            params[name] = f"interp(moisture, {grid}, {[round(v, 6) for v in vals]})"
        else:
            params[name] = float(d["centre"][c])
    model = {"fidelity": ctx.fidelity_name, "seeds": 2, "cache": "runs"}
    if ctx.settings.get("overrides"):
        model["fidelity_overrides"] = dict(ctx.settings["overrides"])
    doc = {
        "model": model,
        "tests": {
            "cylinder_lift": {},
            "plate_draw": {"responses": {"angle_deg": "heightmap_angle_deg"}},
        },
        "parameters": params,
    }
    unreachable = [f"{m:g}" for m, ok in zip(grid, curve["ok"], strict=True) if not bool(ok)]
    head = (
        f"# warpdem's calibrated moisture -> parameter model, written by `warpdem study {ctx.study.name}` "
        f"at fidelity {ctx.fidelity!r}.\n"
        f"# Factors from the reduced Box-Behnken surface: {', '.join(names)}; "
        "the others at Table 2's centre.\n"
        + (
            "# Target angle out of the surface's reach (the box's nearest point used) at "
            f"{', '.join(unreachable)} %.\n"
            if unreachable
            else ""
        )
        + "#     warpdem compare calibrated_model.toml <measurements.csv>\n\n"
    )
    path = ctx.out / "calibrated_model.toml"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(head + dump_toml(doc))
    tmp.replace(path)
    return path
