"""The study's honest checks, and steps 7-8 of the chain.

The checks (pure functions of the data, each a :class:`Finding` that says pass or flagged, the
figure, its threshold and why): a response surface that does not beat a constant
(:func:`surface_findings`); piles whose instruments or views disagree beyond their scatter, one
pile at a time or by an offset common to a step's piles (:func:`pile_agreement`,
:func:`pile_findings`); a factor carried from the screening although not significant
(:func:`selection_findings`). :func:`record_findings` hands them to the study's checks (report,
console, ``summary.json``).

Steps 7-8: verification by cylinder lifting and plate drawing at new moistures (Tables 12-13) and
the throwing uniformity at 30 % (Table 14), run as one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.report import fmt
from warpdem.study import StudyContext, StudyError

from .common import PAPER_SIGNIFICANT, SEED, collect, picture, prepare, rel_error, run_params

# --- the honest checks ---------------------------------------------------------------------------

MODEL_P_MAX = 0.05
"""A response surface whose model F test has p above this does not beat a constant (Design-Expert's
"model significant" at 0.05)."""
ADEQ_PRECISION_MIN = 4.0
"""Adequate precision (signal to noise of the predicted range) below this: the surface cannot be
used to navigate the design space (Design-Expert's rule)."""
ADJ_R2_MIN = 0.0
"""Adjusted R^2 below this: a constant predicts the runs better than the model for its terms."""
K_SE = 3.0
"""Two instruments of one pile disagree when |difference| > K_SE combined standard errors. The
standard error of each is its per-view (per-sector, per-strip) sd pooled over the step's piles,
over sqrt(its count): a 3-view sd alone has 2 degrees of freedom and would make a 3-s.e. rule flag
about 5 % of sound piles; pooled, the rule's false-flag rate is about 0.3 % a pile."""
SE_FLOOR_DEG = 0.25
"""Lower bound of the combined standard error [deg]: instruments that agree to a quarter of a
degree are not told apart (the fitted edges' resolution), however small their scatter."""
BIAS_MIN_PILES = 5
"""A common offset between two instruments is judged over at least this many piles (t with 4
degrees of freedom or more: beyond 3 it is a 4 % false flag at worst, under 1 % from 12 piles)."""
VIEW_SD_FACTOR = 3.0
"""A pile's silhouette views scatter implausibly when their sd exceeds this many times the largest
sd between the physical test's repeated piles (Table 4): one pile seen from several azimuths should
not spread more than whole repeated piles do, several times over."""
_NOT_INSTRUMENTS = ("target", "physical", "eq2", "predicted")


@dataclass(frozen=True)
class Finding:
    """One honest check: pass or flagged, with the figure, its threshold and the reason."""

    name: str
    """What is checked, with its threshold, e.g. "box-behnken (warpdem): model p <= 0.05"."""
    ok: bool
    """True: pass; False: flagged."""
    reason: str
    """The figure against its threshold and what it means, in words."""
    figure: str = ""
    """The figure's name (``model_p``, ``adeq_precision``, ``adj_r2``, ``instrument_z``, ...)."""
    value: float | None = None
    """The figure's value (the worst run's for a pile check)."""
    threshold: float | None = None
    """The threshold it is held against."""
    step: str = ""
    """The chain's step the data come from."""

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "status": "pass" if self.ok else "flagged",
            "ok": self.ok,
            "reason": self.reason,
            "figure": self.figure,
            "value": _finite(self.value),
            "threshold": self.threshold,
            "step": self.step,
        }


_finite = StudyContext.finite
"""A finite float, or None (the study context's own conversion)."""


def surface_statistics(surface) -> dict:
    """Model p (F test of the model against the residual), adequate precision, R^2, adj. R^2 and
    pred. R^2 of a fitted :class:`~warpdem.doe.ResponseSurface`."""
    an = surface.anova().set_index("source")
    st = surface.fit_statistics()
    model_p = float(an.loc["Model", "p"]) if "Model" in an.index else math.nan
    return {
        "model_p": model_p,
        "adeq_precision": float(st["adeq_precision"]),
        "r2": float(st["r2"]),
        "adj_r2": float(st["adj_r2"]),
        "pred_r2": float(st["pred_r2"]),
    }


def surface_findings(surface, tag: str) -> list[Finding]:
    """Does the surface beat a constant? Three separate conditions on ``surface`` (the full
    quadratic: its statistics are not biased by a term selection): model p > MODEL_P_MAX,
    adequate precision < ADEQ_PRECISION_MIN, adj. R^2 < ADJ_R2_MIN each flag."""
    f = surface_statistics(surface)
    p, ap, adj = f["model_p"], f["adeq_precision"], f["adj_r2"]
    ok_p = math.isfinite(p) and p <= MODEL_P_MAX
    ok_ap = math.isfinite(ap) and ap >= ADEQ_PRECISION_MIN
    ok_adj = math.isfinite(adj) and adj >= ADJ_R2_MIN
    return [
        Finding(
            f"{tag}: model p <= {MODEL_P_MAX:g}",
            ok_p,
            f"model p = {p:.3g} "
            + ("<=" if ok_p else ">")
            + f" {MODEL_P_MAX:g}: "
            + (
                "the model's F test rejects a constant"
                if ok_p
                else "the surface does not beat a constant (its F test against the residual)"
            ),
            "model_p",
            p,
            MODEL_P_MAX,
            tag,
        ),
        Finding(
            f"{tag}: adequate precision >= {ADEQ_PRECISION_MIN:g}",
            ok_ap,
            f"adequate precision = {ap:.3g} "
            + (">=" if ok_ap else "<")
            + f" {ADEQ_PRECISION_MIN:g}: "
            + (
                "the predicted range stands out of the noise"
                if ok_ap
                else "the predicted range is within the noise of its prediction"
            ),
            "adeq_precision",
            ap,
            ADEQ_PRECISION_MIN,
            tag,
        ),
        Finding(
            f"{tag}: adj. R^2 >= {ADJ_R2_MIN:g}",
            ok_adj,
            f"adj. R^2 = {adj:.3g} "
            + (">=" if ok_adj else "<")
            + f" {ADJ_R2_MIN:g}: "
            + (
                "the model explains more than its terms cost"
                if ok_adj
                else "a constant predicts the runs better than the model for its terms"
            ),
            "adj_r2",
            adj,
            ADJ_R2_MIN,
            tag,
        ),
    ]


def significant_factors(effects, alpha: float) -> list[str]:
    """The factors of a screening's effects table with p < alpha (NaN p: not significant)."""
    return [str(f) for f, p in zip(effects["factor"], effects["p"], strict=True) if float(p) < alpha]


def selection_findings(effects, selected: list[str], alpha: float, tag: str) -> list[Finding]:
    """A factor carried on (``selected``) although its screening p is not below ``alpha``: flagged.
    "Selected" is what the chain carries; "significant" only p < alpha."""
    rows = {str(r.factor): r for r in effects.itertuples(index=False)}
    weak = [c for c in selected if not float(rows[c].p) < alpha]
    desc = ", ".join(f"{c} (rank {int(rows[c].rank)}, p = {float(rows[c].p):.3g})" for c in selected)
    if weak:
        reason = (
            f"selected {desc}; "
            + ", ".join(weak)
            + f" {'is' if len(weak) == 1 else 'are'} not significant at alpha = {alpha:g} but "
            "carried into the steepest ascent and the Box-Behnken design (selected to fill the "
            "design by |effect|)"
        )
    else:
        reason = f"selected {desc}: every one significant at p < {alpha:g}"
    worst = max((float(rows[c].p) for c in selected), default=math.nan)
    return [
        Finding(
            f"{tag}: every selected factor significant (p < {alpha:g})",
            not weak,
            reason,
            "max_selected_p",
            worst,
            alpha,
            tag,
        )
    ]


def view_sd_limit(t4) -> float:
    """VIEW_SD_FACTOR times the largest sd between Table 4's repeated physical piles [deg]."""
    sd = t4.groupby("moisture_pct")["value"].std(ddof=1)
    return VIEW_SD_FACTOR * float(sd.max())


def _count(obj, n=None) -> int:
    """How many readings an instrument's angle is the mean of (1 where it cannot be told)."""
    if isinstance(n, (int, float)) and math.isfinite(n) and n >= 1:
        return int(n)
    if isinstance(obj, dict):
        for key in ("n_sectors", "n_strips", "n_views", "n"):
            if isinstance(obj.get(key), (int, float)) and obj[key] >= 1:
                return int(obj[key])
        for key in ("sectors", "strips", "views", "fits"):
            if isinstance(obj.get(key), (list, tuple)) and obj[key]:
                return len(obj[key])
    if isinstance(obj, (list, tuple)) and obj:
        return len(obj)
    return 1


def _silhouette_spread(result: dict) -> tuple[float | None, int]:
    """sd and count of the silhouette's views (of the flanks of a single view)."""
    views = [_finite(v) for v in result.get("view_angles_deg") or []]
    views = [v for v in views if v is not None]
    if len(views) >= 2:
        return float(np.std(views, ddof=1)), len(views)
    sil = result.get("silhouette") if isinstance(result.get("silhouette"), dict) else {}
    src = sil if sil.get("sd_of") else result
    sd, sd_of = _finite(src.get("sd_deg")), src.get("sd_of")
    if sd is None or sd_of not in ("views", "flanks"):
        return None, 1
    if sd_of == "views":
        return sd, max(2, _count(sil, sil.get("n_views")))
    first = (sil.get("views") or [{}])[0]
    return sd, max(2, len(first.get("flanks") or [None, None]))


def pile_readings(result: dict) -> dict[str, tuple[float, float | None, int]]:
    """The instruments of one pile's record (a procedure's result): name -> (angle [deg], sd of
    its readings [deg] or None, number of readings). The silhouette is ``angle_deg`` (its views,
    ``view_angles_deg``, or ``silhouette.sd_deg``); every other ``<name>_angle_deg`` with its
    ``<name>_sd_deg`` and the count of its ``<name>`` entry (sectors, strips) is one more
    (``heightmap``, and any an instrument adds, e.g. ``surface``)."""
    out: dict[str, tuple[float, float | None, int]] = {}
    a = _finite(result.get("angle_deg"))
    if a is not None:
        out["silhouette"] = (a, *_silhouette_spread(result))
    for key, v in result.items():
        if not key.endswith("_angle_deg") or key == "angle_deg" or _finite(v) is None:
            continue
        name = key[: -len("_angle_deg")]
        if name.startswith(_NOT_INSTRUMENTS):
            continue
        n = _count(result.get(name), result.get(f"{name}_n"))
        sd = _finite(result.get(f"{name}_sd_deg"))
        if sd is None and isinstance(result.get(name), dict):
            sd = _finite(result[name].get("sd_deg"))
        out[name] = (float(v), sd if n >= 2 else None, n)
    return out


def _pooled_sd(readings: list[dict]) -> dict[str, float]:
    """Per instrument, its readings' sd pooled over the piles (weights: degrees of freedom)."""
    ss: dict[str, float] = {}
    df: dict[str, int] = {}
    for rd in readings:
        for name, (_a, sd, n) in rd.items():
            if sd is not None and n >= 2:
                ss[name] = ss.get(name, 0.0) + (n - 1) * sd * sd
                df[name] = df.get(name, 0) + n - 1
    return {k: math.sqrt(ss[k] / df[k]) for k in ss if df[k] > 0}


def pile_agreement(results: list[dict], labels: list[str], *, view_sd_max: float, k: float = K_SE) -> dict:
    """Do one step's piles agree with themselves? ``results``: the records' result dicts (None
    for a failed run), ``labels`` their names.

    Instruments: for every pair of a pile's instruments (:func:`pile_readings`), z = |a - b| /
    sqrt(s_a^2/n_a + s_b^2/n_b) (at least SE_FLOOR_DEG), s the instrument's sd pooled over the
    step's piles (an instrument with no scatter of its own, such as a single side view, borrows
    its partner's); a pile disagrees when z > ``k``. Views: a pile whose silhouette views' sd
    exceeds ``view_sd_max``. Offset: per pair, the mean difference over the piles and its t.
    Returns the counts, the disagreeing runs and the worst of each."""
    readings, names = [], []
    for res, label in zip(results, labels, strict=True):
        if isinstance(res, dict):
            readings.append(pile_readings(res))
            names.append(label)
    pooled = _pooled_sd(readings)
    pairs, views, every = [], [], []
    for rd, label in zip(readings, names, strict=True):
        inst = sorted(rd, key=lambda n: (n != "silhouette", n))
        best = None
        for i, a in enumerate(inst):
            for b in inst[i + 1 :]:
                sa, sb = pooled.get(a, pooled.get(b)), pooled.get(b, pooled.get(a))
                if sa is None or sb is None:
                    continue
                (va, _, na), (vb, _, nb) = rd[a], rd[b]
                se = max(math.sqrt(sa * sa / na + sb * sb / nb), SE_FLOOR_DEG)
                row = {
                    "run": label,
                    "pair": f"{a} - {b}",
                    "a_deg": va,
                    "b_deg": vb,
                    "difference_deg": va - vb,
                    "se_deg": se,
                    "z": abs(va - vb) / se,
                }
                every.append(row)
                if best is None or row["z"] > best["z"]:
                    best = row
        if best is not None:
            pairs.append(best)
        sil = rd.get("silhouette")
        if sil is not None and sil[1] is not None and sil[2] >= 2:
            views.append({"run": label, "sd_deg": sil[1], "n": sil[2], "angle_deg": sil[0]})
    bad = [p for p in pairs if p["z"] > k]
    wide = [v for v in views if v["sd_deg"] > view_sd_max]
    return {
        "runs": len(readings),
        "k": k,
        "pooled_sd_deg": pooled,
        "bias": _bias(every),
        "checked": len(pairs),
        "disagree": [p["run"] for p in bad],
        "worst": max(pairs, key=lambda p: p["z"]) if pairs else None,
        "view_sd_max_deg": view_sd_max,
        "views_checked": len(views),
        "views_too_wide": [v["run"] for v in wide],
        "worst_views": max(views, key=lambda v: v["sd_deg"]) if views else None,
    }


def _bias(rows: list[dict]) -> dict:
    """Per pair of instruments, the mean difference over the step's piles [deg] and its t
    (mean / (sd / sqrt(n))): an offset common to every pile, which no single pile shows."""
    out = {}
    for pair in dict.fromkeys(r["pair"] for r in rows):
        d = np.array([r["difference_deg"] for r in rows if r["pair"] == pair])
        sd = float(np.std(d, ddof=1)) if len(d) > 1 else math.nan
        t = float(d.mean() / (sd / math.sqrt(len(d)))) if len(d) > 1 and sd > 0 else math.nan
        out[pair] = {"n": len(d), "mean_difference_deg": float(d.mean()), "t": t}
    return out


def pile_findings(agreement: dict, step: str) -> list[Finding]:
    """The pile checks of a step from :func:`pile_agreement`: each pile's instruments agree; no
    offset common to the step's piles (with BIAS_MIN_PILES piles or more); the views' sd (where a
    pile was seen from several views)."""
    g, k = agreement, agreement["k"]
    w = g["worst"]
    name = f"{step}: each pile's instruments agree within {k:g} s.e."
    if w is None:
        out = [
            Finding(
                name,
                False,
                f"none of {g['runs']} runs has two instruments with a scatter to compare "
                "(no height map?): the piles cannot be checked",
                "instrument_z",
                None,
                k,
                step,
            )
        ]
    else:
        n_bad = len(g["disagree"])
        worst = (
            f"worst {w['run']}: {w['pair']} {w['a_deg']:.1f} vs {w['b_deg']:.1f} deg, "
            f"|difference| {abs(w['difference_deg']):.1f} deg = {w['z']:.1f} x s.e. {w['se_deg']:.2f} deg"
        )
        out = [
            Finding(
                name,
                n_bad == 0,
                f"{n_bad} of {g['checked']} runs disagree beyond {k:g} combined s.e."
                + (f" ({', '.join(g['disagree'][:4])}{', ...' if n_bad > 4 else ''})" if n_bad else "")
                + f"; {worst}"
                + (f"; {g['runs'] - g['checked']} runs not checkable" if g["runs"] > g["checked"] else ""),
                "instrument_z",
                w["z"],
                k,
                step,
            )
        ]
    biased = {p: b for p, b in g["bias"].items() if b["n"] >= BIAS_MIN_PILES and math.isfinite(b["t"])}
    if biased:
        pair, b = max(biased.items(), key=lambda kv: abs(kv[1]["t"]))
        off = abs(b["t"]) > k
        out.append(
            Finding(
                f"{step}: no common offset between instruments beyond {k:g} s.e.",
                not off,
                f"{pair} over {b['n']} piles: mean {b['mean_difference_deg']:+.2f} deg, t = {b['t']:.1f} "
                + (">" if off else "<=")
                + f" {k:g}"
                + (
                    ": the two instruments read different angles on the same piles (the study reads the "
                    "cylinder test by its silhouette, the plate test by its height map)"
                    if off
                    else ""
                ),
                "offset_t",
                b["t"],
                k,
                step,
            )
        )
    v = g["worst_views"]
    if v is not None:
        n_wide, lim = len(g["views_too_wide"]), g["view_sd_max_deg"]
        out.append(
            Finding(
                f"{step}: the views' sd <= {lim:.2f} deg",
                n_wide == 0,
                f"{n_wide} of {g['views_checked']} piles' silhouette views scatter by more than {lim:.2f} "
                f"deg ({VIEW_SD_FACTOR:g} x the largest sd between Table 4's physical repeats)"
                + (
                    f" ({', '.join(g['views_too_wide'][:4])}{', ...' if n_wide > 4 else ''})"
                    if n_wide
                    else ""
                )
                + f"; worst {v['run']}: sd {v['sd_deg']:.2f} deg over {v['n']} views (mean "
                f"{v['angle_deg']:.1f} deg)",
                "views_sd_deg",
                v["sd_deg"],
                lim,
                step,
            )
        )
    return out


def record_findings(ctx, findings: list[Finding], section: str | None = None) -> list[dict]:
    """Hand ``findings`` to the study's checks (report and console) and to ``summary.json``:
    ``results.checks`` (all of them) and ``results.<section>.checks``."""
    rows = [f.to_dict() for f in findings]
    for f in findings:
        ctx.check(f.name, f.ok, f.reason)
    ctx.summary.setdefault("checks", []).extend(rows)
    if section is not None:
        ctx.summary.setdefault(section, {}).setdefault("checks", []).extend(rows)
    return rows


def findings_bullets(findings: list[Finding]) -> list[str]:
    """Report bullets: "pass" / "**FLAGGED**", the check and its reason."""
    return [f"{'pass' if f.ok else '**FLAGGED**'}: {f.name} ({f.reason})" for f in findings]


# --- steps 7 and 8 ---------------------------------------------------------------------------------


THROW_MODELS = {"machine": "throwing_machine", "ejection": "throwing"}
"""The study's ``throw_model`` setting -> its procedure: the DEM of the whole machine, or the
simplified ejection model."""


def _throw_model(ctx) -> str:
    model = ctx.settings.get("throw_model", "ejection")
    if model not in THROW_MODELS:
        raise StudyError(
            f"study.toml: throw_model = {model!r} is not allowed: expected one of {sorted(THROW_MODELS)} "
            "(machine: the DEM of assets/throwing_machine.usda; ejection: the simplified ejection model)"
        )
    return model


def _throw_procedure(ctx) -> str:
    return THROW_MODELS[_throw_model(ctx)]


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


def plan_checks(ctx, d):
    """The runs of steps 7 and 8 (one batch, as :func:`run_checks` requests them): the throw, then
    cylinder lifting and plate drawing at every verification moisture (at the box's nearest point
    where warpdem's target is out of its surface's reach), each replicated, and with
    ``verify_paper_parameters`` the same at the moistures of Tables 12-13 with the paper's
    parameters."""
    from warpdem.study.plan import PlannedStep

    reps = int(ctx.settings.get("replicates", 1))
    moistures = [float(m) for m in ctx.settings["verification_moistures"]]
    runs = {ctx.procedure(_throw_procedure(ctx)): 1}
    t1213 = d["t1213"]
    for test in ("cylinder_lift", "plate_draw"):
        n = len(moistures)
        if ctx.settings.get("verify_paper_parameters"):
            v = t1213[t1213["test"] == test].set_index("moisture_pct")
            n += len([m for m in moistures if m in v.index])
        runs[ctx.procedure(test)] = n * reps
    return PlannedStep("verification and throwing", runs)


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
    throw_spec = ctx.spec(ctx.procedure(_throw_procedure(ctx)), params, SEED["throw"])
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
        "The plate-drawing rig's dimensions are not in the paper: warpdem uses docs/rigs.md §2 "
        "(250 x 150 x 250 mm box)."
    )
    ctx.summary["verification"] = summary
    ctx.step("verification", **{k: {m: v["rel_error_pct"] for m, v in s.items()} for k, s in summary.items()})


def _bunching(warp: dict) -> str:
    """What the points' Y says against random drops of as many pieces (counting noise alone)."""
    floor = warp["uniformity"]["random_floor_pct"]
    below = [i + 1 for i, (y, f) in enumerate(zip(warp["points"], floor, strict=True)) if y < f]
    if not below:
        return "every point is at least as even as random drops of its pieces (counting noise bounds Y)"
    return (
        f"points {', '.join(map(str, below))} are less even than random drops of as many pieces "
        f"({', '.join(f'{f:.0f} %' for f in floor)}): the pieces bunch across the spread, so Y "
        "measures where the machine throws (and the few pieces that set the spread's edges), not "
        "counting noise"
    )


def step_throwing(ctx, d, checks: dict) -> None:
    from .procedures import THROW_DEFAULTS

    r = ctx.report
    r.heading("8. Throwing uniformity at 30 % moisture (Table 14)")
    t14 = d["t14"]
    machine = _throw_model(ctx) == "machine"
    if machine:
        r.note(
            "This study's throwing run is the **DEM of the whole machine** (warpdem.procedures.throwing "
            "on assets/throwing_machine.usda): the stalks are fed at the paper's rate into the "
            "triangle-mesh auger while the machine travels at 8 km/h, conveyed, struck by the paddles, "
            "thrown, and measured where they land. The machine's dimensions are assumed (docs/rigs.md "
            "§3: the paper gives none), the stalks are at least 2e8 Pa stiff (the paddles strike at "
            "up to 23 m/s) and the feed is the fidelity preset's piece count: the uniformity is a "
            "test of the calibrated parameters only as far as the assumed machine is the paper's."
        )
        ctx.note(
            "Throwing: the DEM of the machine (warpdem.procedures.throwing, assets/throwing_machine.usda)."
        )
    else:
        r.note(
            "This study's throwing run is a **simplified ejection model**, not a DEM of the auger (the DEM "
            "of the whole machine, assets/throwing_machine.usda with its triangle-mesh auger, housing and "
            "paddles, is warpdem.procedures.throwing, chosen with throw_model = \"machine\"). Pieces are "
            "released sideways from the auger's outlet at speeds between the shaft's and the flight tip's "
            "(3.1-13.1 m/s at 1000 r/min), within +-15 deg of the side and -10..+20 deg of the horizontal, "
            "while the outlet moves at 8 km/h for 10 s; they fly with the engine's air drag onto a soil "
            "plane and settle there (DEM). The release distribution is an assumption and sets the spread; "
            "the calibrated parameters barely act (no steel is simulated, pieces rarely meet). Its "
            "uniformity is therefore not a test of the calibration."
        )
        ctx.note(
            "Throwing: simplified ejection model (the study's procedures.throwing), not the machine's DEM "
            "(warpdem.procedures.throwing)."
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
            "per cell (counting noise); docs/rigs.md §4 estimates about 78 % for 8 kg."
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
                + f" m ({u.get('point_length_m', 1.0):.3g} m long)",
                f"throw distance from the outlet: median {tp['p50']:.2f} m, "
                f"5-95 % {tp['p5']:.2f}-{tp['p95']:.2f} m",
                f"mean Y: warpdem {warp['mean_pct']:.1f} %, paper sim "
                f"{t14['sim_uniformity_pct'].mean():.1f} %, field {t14['field_uniformity_pct'].mean():.1f} %",
                _bunching(warp),
            ]
        )
        picture = (warp.get("files") or {}).get("landing_map", "landing_map.png")
        path = ctx.copy_run_file(rec, picture, "landing_map.png")
        if path is not None:
            what = "the machine's DEM" if machine else "the simplified ejection model"
            r.figure(path, f"Landing map of {what} (mass per cell, measuring points in red)")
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
            "model": "DEM of the machine" if machine else "simplified ejection",
            "feed_mass_kg": warp["feed_mass_kg"] if machine else cfg["feed_mass"],
            "pieces": warp["pieces"],
            "simulated_seconds": warp["simulated_seconds"],
        }
    ctx.step("throwing", mean_pct=warp["mean_pct"] if warp else None)
