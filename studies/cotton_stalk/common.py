"""What the steps of the cotton-stalk chain share: the data, the factors, the rules the chain
applies where the paper leaves a choice (stated in the report next to their result), and running
the angle tests through the study's run cache."""

from __future__ import annotations

import math

import numpy as np

from warpdem.doe import Factor
from warpdem.study import StudyError

CODES = [f"x{i}" for i in range(7)]
PAPER_SIGNIFICANT = ["x1", "x2", "x5"]
SEED = {"pb": 1000, "steepest": 2000, "bbd": 3000, "inverse": 4000, "verify": 5000, "throw": 6000}

RULE_SELECT = (
    "factors with p < {alpha} ranked by |effect|, the first {k} kept; fewer than {k} significant: "
    "filled up with the next largest |effect| (the paper's x2 > x1 > x5 all have p < 0.05)"
)
RULE_PATH = (
    "the paper's own path (Table 7) when the selected factors are the paper's x1, x2, x5; otherwise "
    "each selected factor steps from the end of its Table 3 range that lowers the angle towards the "
    "other, by a fifth of the range per step; the other factors at their centre"
)
RULE_BBD = (
    "centre = the steepest-ascent step nearest the target, +-1 = m path steps either side (the "
    "paper's Table 8 is this rule with m = 1 applied to its step 3), kept inside the factor's "
    "physical range; m is the smallest of 1..5 whose Box-Behnken design, on the Plackett-Burman "
    "effects (linear), expects a model F of at least F(0.01; 9, 7) against the fidelity's stated "
    "seed sd of one pile (pile_sd_deg) over the square root of the replicates per design point "
    "(m = 1 when none is stated): a box one step wide is noise "
    "when a pile scatters by degrees; the design rows and run order are Table 9's"
)
RULE_INVERSE = (
    "on the reduced model, inside the design box; the chosen solution is the point of the level set "
    "nearest to the design centre (Euclidean distance in coded units), the others are sampled"
)


# --- data and runs -------------------------------------------------------------------------------------


def load_data(ctx) -> dict:
    num = ctx.table
    d = {
        "factors": num("factors", ["low", "centre", "high"]),
        "t4": num("moisture_angle", ["moisture_pct", "replicate", "value"]),
        "t4s": num("moisture_angle_summary", ["moisture_pct", "mean_deg", "sd_deg"]),
        "t5": num("pb", ["run", *CODES, "angle_deg"]),
        "t6": num("pb_effects", ["effect", "mean_square", "rank"]),
        "t7": num("steepest", ["step", *PAPER_SIGNIFICANT, "angle_deg", "rel_error_pct"]),
        "t8": num("bbd_levels", ["low", "centre", "high"]),
        "t9": num("bbd", ["run", *PAPER_SIGNIFICANT, "angle_deg"]),
        "t10": num("bbd_anova", ["ss", "df", "ms", "f"]),
        "t11": num(
            "optimised",
            ["moisture_pct", "physical_angle_deg", *PAPER_SIGNIFICANT, "sim_angle_deg", "rel_error_pct"],
        ),
        "t1213": num(
            "verification",
            ["moisture_pct", "eq2_angle_deg", *PAPER_SIGNIFICANT, "sim_angle_deg", "physical_angle_deg"],
        ),
        "t14": num("throwing", ["point", "sim_uniformity_pct", "field_uniformity_pct", "rel_error_pct"]),
    }
    f = d["factors"].set_index("code")
    if list(f.index) != CODES:
        raise StudyError(f"{ctx.data_path('factors')}: expected the codes {CODES}, found {list(f.index)}")
    d["factor"] = {
        c: Factor(c, float(f.loc[c, "low"]), float(f.loc[c, "high"]), f.loc[c, "unit"]) for c in CODES
    }
    d["name"] = {c: f.loc[c, "name"] for c in CODES}
    d["centre"] = {c: float(f.loc[c, "centre"]) for c in CODES}
    d["paper"] = ctx.study.config.get("paper", {})
    # warpdem's own angles at the paper's fidelity on Table 5's runs (studies/benchmarks/pb_paper.py,
    # recorded): the reference for the ranking of the default fidelity's effects; optional
    if "pb_paper_fidelity" in (ctx.study.config.get("data") or {}):
        d["tpf"] = num("pb_paper_fidelity", ["run", "angle_deg"])
    return d


def run_params(ctx, d, values: dict) -> dict:
    """Run parameters: every factor by name (the centre where not given) and the fidelity changes."""
    out = {d["name"][c]: round(float(values.get(c, d["centre"][c])), 10) for c in CODES}
    overrides = ctx.settings.get("overrides") or {}
    if overrides:
        out["_fidelity"] = dict(overrides)
    return out


def rel_error(sim, ref) -> float:
    return 100.0 * abs(sim - ref) / abs(ref) if ref else math.nan


# --- running the angle tests --------------------------------------------------------------------


def prepare(ctx, d, test: str, points: list[dict], seed: int, labels: list[str]) -> dict:
    """Specs of the angle test ``test`` at each point (factor code -> value) with the fidelity's
    replicates (seed + 100 k + i: every run its own seed, so centre points give pure error)."""
    reps = int(ctx.settings.get("replicates", 1))
    specs, names = [], []
    for i, point in enumerate(points):
        for k in range(reps):
            specs.append(ctx.spec(ctx.procedure(test), run_params(ctx, d, point), seed + 100 * k + i))
            names.append(labels[i] + (f" (rep {k + 1})" if reps > 1 else ""))
    return {"specs": specs, "names": names, "labels": labels, "reps": reps}


def collect(ctx, step: str, batch: dict, records: list) -> list[dict]:
    """Mean and sd of the angle per point from ``records`` (in the order of ``batch["specs"]``)."""
    reps, labels = batch["reps"], batch["labels"]
    out = []
    for i in range(len(labels)):
        recs = records[i * reps : (i + 1) * reps]
        angles = [float(r.result["angle_deg"]) for r in recs if r.ok]
        out.append(
            {
                "mean": float(np.mean(angles)) if angles else math.nan,
                "sd": float(np.std(angles, ddof=1)) if len(angles) > 1 else math.nan,
                "n": len(angles),
                "records": recs,
                "failed": [r for r in recs if not r.ok],
            }
        )
    bad = [(labels[i], r.message) for i, res in enumerate(out) for r in res["failed"]]
    angles = [res["mean"] for res in out if res["n"]]
    ctx.check(
        f"{step}: every pile has a slope (0 < angle < 90 deg)",
        bool(angles) and all(0.0 < a < 90.0 for a in angles) and not bad,
        f"{len(angles)} points, angles {min(angles, default=math.nan):.1f}-"
        f"{max(angles, default=math.nan):.1f} deg" + (f"; failed: {bad[:3]}" if bad else ""),
    )
    check_piles(ctx, step, records, batch["names"])
    return out


def check_piles(ctx, step: str, records: list, names: list[str]) -> dict:
    """The honest pile checks of one step's runs (``checks.pile_agreement``): instruments that
    disagree beyond their scatter, views that scatter implausibly; into the study's checks and
    ``results.piles.<step>`` of ``summary.json``."""
    from .checks import pile_agreement, pile_findings, record_findings, view_sd_limit

    t4 = ctx.table("moisture_angle", ["moisture_pct", "value"])
    agreement = pile_agreement(
        [r.result if r.ok else None for r in records], list(names), view_sd_max=view_sd_limit(t4)
    )
    ctx.summary.setdefault("piles", {})[step] = agreement
    record_findings(ctx, pile_findings(agreement, step))
    return agreement


def simulate(ctx, d, step: str, test: str, points: list[dict], seed: int, labels: list[str]) -> list[dict]:
    """:func:`_prepare`, run, :func:`_collect`."""
    batch = prepare(ctx, d, test, points, seed, labels)
    return collect(ctx, step, batch, ctx.run(step, batch["specs"], batch["names"]))


def require(step: str, results: list[dict], labels: list[str]) -> np.ndarray:
    failed = [(labels[i], r.message) for i, res in enumerate(results) for r in res["failed"] if res["n"] == 0]
    if failed:
        raise StudyError(f"{step}: {len(failed)} design point(s) have no finished run: {failed[:4]}")
    return np.array([res["mean"] for res in results])


def picture(ctx, record, name: str, caption: str) -> None:
    if record is not None and record.ok:
        path = ctx.copy_run_file(record, "angle.png", name)
        if path is not None:
            ctx.report.figure(path, caption)
