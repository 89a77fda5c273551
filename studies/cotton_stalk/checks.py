"""Steps 7-8 of the chain: verification by cylinder lifting and plate drawing at new moistures
(Tables 12-13) and the throwing uniformity at 30 % (Table 14), run as one batch."""

from __future__ import annotations

import math

from warpdem.report import fmt

from .common import PAPER_SIGNIFICANT, SEED, collect, picture, prepare, rel_error, run_params


def _throw_point(ctx, d, composed) -> tuple[dict, str]:
    m = float(d["paper"]["throwing_moisture"])
    comp = composed["warpdem"]
    if bool(comp.loc[m, "ok"]):
        return {c: float(comp.loc[m, c]) for c in composed["names"]}, "warpdem's moisture -> parameter model"
    ctx.note(
        "throwing: warpdem's 30 % target is unreachable on its surface; the paper's x1, x2, x5 were used"
    )
    point = {c: float(v) for c, v in d["paper"]["throwing_parameters"].items()}
    return point, "the paper's values: warpdem's target at 30 % is outside its surface's reach"


def _heightmap(sim: dict) -> float:
    """Mean height-map angle over a point's finished replicates (NaN where it could not be fitted)."""
    vals = [r.result.get("heightmap_angle_deg") for r in sim["records"] if r.ok]
    vals = [float(v) for v in vals if v is not None]
    return sum(vals) / len(vals) if vals else float("nan")


def run_checks(ctx, d, composed) -> dict:
    """Steps 7 and 8 in one batch of runs (the throw first: it is the longest), so that the
    workers stay busy: the verification runs at the new moistures and the throw at 30 %."""
    if composed["warpdem"] is None:
        return {"sims": {}, "throw": None}
    t1213 = d["t1213"]
    comp = composed["warpdem"]
    moistures = [float(m) for m in ctx.settings["verification_moistures"]]
    usable = []
    for m in moistures:
        if bool(comp.loc[m, "ok"]):
            usable.append(m)
        elif all(math.isfinite(float(comp.loc[m, f"{c}_nearest"])) for c in composed["names"]):
            usable.append(m)
            ctx.note(
                f"verification at {m:g} %: warpdem's target angle {comp.loc[m, 'target']:.2f} deg is outside "
                f"its surface's reach in the design box; simulated at the box's nearest point (the surface "
                f"predicts {comp.loc[m, 'predicted']:.2f} deg there), marked 'nearest' in the tables"
            )
        else:
            ctx.note(
                f"verification at {m:g} %: warpdem's target angle is outside its surface's reach; "
                "not simulated"
            )

    def point_at(m):
        suffix = "" if bool(comp.loc[m, "ok"]) else "_nearest"
        return {c: float(comp.loc[m, c + suffix]) for c in composed["names"]}

    batches = {}
    for test in ("cylinder_lift", "plate_draw"):
        points = [point_at(m) for m in usable]
        batches[(test, "warpdem")] = (
            usable,
            prepare(ctx, d, test, points, SEED["verify"], [f"{test} {m:g} %" for m in usable]),
        )
        if ctx.settings.get("verify_paper_parameters"):
            v = t1213[t1213["test"] == test].set_index("moisture_pct")
            pm = [m for m in moistures if m in v.index]
            points = [{c: float(v.loc[m, c]) for c in PAPER_SIGNIFICANT} for m in pm]
            labels = [f"{test} {m:g} % (paper parameters)" for m in pm]
            batches[(test, "paper params")] = (
                pm,
                prepare(ctx, d, test, points, SEED["verify"] + 50, labels),
            )
    point, source = _throw_point(ctx, d, composed)
    params = run_params(ctx, d, point)
    params.pop("_fidelity", None)
    params["_throw"] = dict(ctx.settings.get("throw") or {})
    throw_spec = ctx.spec(ctx.procedure("throwing"), params, SEED["throw"])
    specs, names = [throw_spec], ["throw 30 %"]
    for _ms, b in batches.values():
        specs += b["specs"]
        names += b["names"]
    records = ctx.run("verification and throwing", specs, names)
    sims, at = {}, 1
    for key, (ms, b) in batches.items():
        n = len(b["specs"])
        sims[key] = dict(
            zip(ms, collect(ctx, f"verification {key[0]} ({key[1]})", b, records[at : at + n]), strict=True)
        )
        at += n
    for key, by_m in sims.items():
        for m, s in by_m.items():
            if s is not None and key[1] == "warpdem":
                s["nearest"] = not bool(comp.loc[m, "ok"])
    return {
        "sims": sims,
        "throw": records[0],
        "throw_point": point,
        "throw_source": source,
        "throw_params": params,
    }


def step_verification(ctx, d, sims: dict) -> None:
    from warpdem.report.plots import parity_plot

    r = ctx.report
    r.heading("7. Verification: cylinder lifting and plate drawing (Tables 12-13)")
    t1213 = d["t1213"]
    groups = []
    summary = {}
    for test, title in (
        ("plate_draw", "Table 12, plate drawing"),
        ("cylinder_lift", "Table 13, cylinder lifting"),
    ):
        v = t1213[t1213["test"] == test].set_index("moisture_pct")
        rows = []
        for m in v.index:
            phys = float(v.loc[m, "physical_angle_deg"])
            row = [
                fmt(m, 4),
                fmt(phys, 4),
                fmt(v.loc[m, "sim_angle_deg"], 4),
                fmt(v.loc[m, "rel_error_pct"], 3),
                fmt(rel_error(v.loc[m, "sim_angle_deg"], phys), 3),
            ]
            for key in ((test, "warpdem"), (test, "paper params")):
                if key in sims:
                    s = sims[key].get(m)
                    row += (
                        [
                            fmt(s["mean"], 4)
                            + (f" +- {s['sd']:.2f}" if s["n"] > 1 else "")
                            + (" (nearest)" if s.get("nearest") else ""),
                            fmt(rel_error(s["mean"], phys), 3),
                            fmt(_heightmap(s), 4),
                        ]
                        if s
                        else ["not run", "", ""]
                    )
            rows.append(row)
        head = ["moisture %", "physical", "paper sim", "rel. err % (printed)", "rel. err % (vs physical)"]
        if (test, "warpdem") in sims:
            head += ["warpdem sim", "warpdem rel. err %", "warpdem height map"]
        if (test, "paper params") in sims:
            head += ["warpdem, paper params", "rel. err %", "height map"]
        r.table(
            (head, rows),
            caption=f"{title}: angles [deg]",
            notes=[
                "warpdem sim: the silhouette angle, measured as the paper did; height map: the "
                "independent 3-D check of warpdem.measure (mean over sectors or strips) - a large gap "
                "flags an unreliable pile.",
                "(nearest): the moisture's target angle is outside what warpdem's response surface "
                "reaches in its design box; the run uses the box's nearest point, so its error shows "
                "how far the calibrated box falls short.",
            ],
        )
        groups.append(
            {
                "x": v["physical_angle_deg"],
                "y": v["sim_angle_deg"],
                "label": f"paper EDEM, {test}",
                "marker": "s" if test == "plate_draw" else "o",
                "color": "grey",
            }
        )
        for key, colour in (
            ((test, "warpdem"), "tab:blue" if test == "cylinder_lift" else "tab:orange"),
            ((test, "paper params"), "tab:green" if test == "cylinder_lift" else "tab:red"),
        ):
            if key in sims and sims[key]:
                ms = list(sims[key])
                groups.append(
                    {
                        "x": [v.loc[m, "physical_angle_deg"] for m in ms],
                        "y": [sims[key][m]["mean"] for m in ms],
                        "yerr": [sims[key][m]["sd"] if sims[key][m]["n"] > 1 else 0.0 for m in ms],
                        "label": f"warpdem{'' if key[1] == 'warpdem' else ' (paper params)'}, {test}",
                        "marker": "s" if test == "plate_draw" else "o",
                        "color": colour,
                    }
                )
                summary[f"{test}_{key[1].replace(' ', '_')}"] = {
                    f"{m:g}": {
                        "sim": sims[key][m]["mean"],
                        "physical": float(v.loc[m, "physical_angle_deg"]),
                        "rel_error_pct": rel_error(
                            sims[key][m]["mean"], float(v.loc[m, "physical_angle_deg"])
                        ),
                    }
                    for m in ms
                }
    path = parity_plot(
        ctx.figure_path("verification_parity.png"),
        groups,
        xlabel="physical angle [deg]",
        ylabel="simulated angle [deg]",
        title="Verification: simulated vs physical",
    )
    r.figure(path, "Verification parity plot (band: +-5 %)")
    for (test, side), by_m in sims.items():
        if side != "warpdem":
            continue
        for m, s in by_m.items():
            picture(
                ctx,
                s["records"][0],
                f"pile_{test}_{m:g}.png".replace(".", "_", 1),
                f"{test.replace('_', ' ')} at {m:g} % (warpdem, {s['mean']:.1f} deg)",
            )
    ctx.note(
        "The plate-drawing rig's dimensions are not in the paper: warpdem uses rigs.md 6.1 "
        "(250 x 150 x 250 mm box)."
    )
    ctx.summary["verification"] = summary
    ctx.step("verification", **{k: {m: v["rel_error_pct"] for m, v in s.items()} for k, s in summary.items()})


def step_throwing(ctx, d, checks: dict) -> None:
    from .procedures import THROW_DEFAULTS

    r = ctx.report
    r.heading("8. Throwing uniformity at 30 % moisture (Table 14)")
    t14 = d["t14"]
    r.note(
        "warpdem's throwing run is a **simplified ejection model**, not a DEM of the auger: the engine "
        "does not run the triangle-mesh auger and trough of assets/throwing_machine.usda yet. Pieces are "
        "released sideways from the auger's outlet at speeds between the shaft's and the flight tip's "
        "(3.1-13.1 m/s at 1000 r/min), within +-15 deg of the side and -10..+20 deg of the horizontal, "
        "while the outlet moves at 8 km/h for 10 s; they fly with the engine's air drag onto a soil plane "
        "and settle there (DEM). The release distribution is an assumption and sets the spread; the "
        "calibrated parameters barely act (no steel is simulated, pieces rarely meet). Its uniformity is "
        "therefore not a test of the calibration."
    )
    ctx.note(
        "Throwing: simplified ejection model (procedures.throwing); the auger DEM awaits triangle-mesh walls."
    )
    warp, rec = None, checks.get("throw")
    if rec is not None:
        cfg = {**THROW_DEFAULTS, **checks["throw_params"]["_throw"]}
        if not rec.ok:
            ctx.check("throwing: the run finished", False, rec.message)
        elif "points" not in rec.result:
            ctx.check("throwing: uniformity measured", False, rec.result.get("uniformity_error", ""))
        else:
            warp = rec.result
            point = checks["throw_point"]
            r.text(
                "Parameters: "
                + ", ".join(f"{c} = {v:.4f}" for c, v in point.items())
                + f" ({checks['throw_source']}); others at centre."
            )
    rows = []
    for i, row in t14.iterrows():
        cells = [
            str(int(row["point"])),
            fmt(row["sim_uniformity_pct"], 4),
            fmt(row["field_uniformity_pct"], 4),
            fmt(row["rel_error_pct"], 3),
            fmt(rel_error(row["sim_uniformity_pct"], row["field_uniformity_pct"]), 3),
        ]
        if warp:
            u = warp["uniformity"]
            y = warp["points"][i]
            cells += [
                fmt(y, 4),
                fmt(rel_error(y, row["field_uniformity_pct"]), 3),
                str(int(sum(u["cell_count"][i]))),
                " / ".join(str(c) for c in u["cell_count"][i]),
                fmt(u["random_floor_pct"][i], 3),
            ]
        rows.append(cells)
    head = ["point", "paper sim (EDEM)", "field", "rel. err % (printed)", "rel. err % (vs field)"]
    if warp:
        head += ["warpdem model", "rel. err % (vs field)", "pieces", "pieces per cell", "random-drop Y"]
    r.table(
        (head, rows),
        caption="Throwing uniformity Y = (1 - s/mean) x 100 % [%]",
        notes=[
            "random-drop Y: what pieces dropped independently at random would give with this many pieces "
            "per cell (counting noise); rigs.md 4 estimates about 78 % for 8 kg."
        ],
    )
    if warp:
        u = warp["uniformity"]
        tp = u["throw_distance_m"]["percentiles"]
        r.bullets(
            [
                f"pieces: {warp['pieces']} ({warp['feed_mass_kg']:.2f} kg), landed {warp['n_landed']}, "
                f"still in the air {warp['n_airborne']}, still moving at the end {warp['n_moving']} "
                f"(measured where they were); simulated {warp['simulated_seconds']:.2f} s",
                f"spread width {u['spread_width_m']:.2f} m; measuring points at x = "
                + ", ".join(f"{c:.2f}" for c in u["point_centres_m"])
                + " m (1 m long)",
                f"throw distance from the outlet: median {tp['p50']:.2f} m, "
                f"5-95 % {tp['p5']:.2f}-{tp['p95']:.2f} m",
                f"mean Y: warpdem {warp['mean_pct']:.1f} %, paper sim "
                f"{t14['sim_uniformity_pct'].mean():.1f} %, field {t14['field_uniformity_pct'].mean():.1f} %",
            ]
        )
        path = ctx.copy_run_file(rec, "landing_map.png", "landing_map.png")
        if path is not None:
            r.figure(
                path, "Landing map of the simplified ejection model (mass per cell, measuring points in red)"
            )
        ok = all(0.0 < y <= 100.0 for y in warp["points"])
        ctx.check(
            "throwing: uniformity between 0 and 100 %",
            ok,
            ", ".join(f"{y:.1f} %" for y in warp["points"])
            + ("" if ok else " (below 0: cells vary more than their mean)"),
        )
        ctx.check(
            "throwing: every piece accounted for (landed + airborne = thrown)",
            warp["n_landed"] + warp["n_airborne"] == warp["pieces"],
            f"{warp['n_landed']} + {warp['n_airborne']} of {warp['pieces']}",
        )
        ctx.summary["throwing"] = {
            "warpdem_points": warp["points"],
            "warpdem_mean_pct": warp["mean_pct"],
            "field_points": t14["field_uniformity_pct"].tolist(),
            "paper_sim_points": t14["sim_uniformity_pct"].tolist(),
            "model": "simplified ejection",
            "feed_mass_kg": cfg["feed_mass"],
        }
    ctx.step("throwing", mean_pct=warp["mean_pct"] if warp else None)
