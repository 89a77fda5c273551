"""The shape of a moisture law: linear, hinge and saturating forms of a candidate effect, compared by
refits over simulations and BIC (``docs/forms.md``).

A candidate of :func:`warpdem.calib.diagnose.candidates_for` whose diagnosis form is ``phi * x``,
with x an expression in the condition columns (the cohesions: ``phi * moisture / 100``, x = H, the
dry-basis moisture fraction), gets three forms of its parameter:

``linear``      phi * x                      the candidate's own form
``hinge``       phi * max(x - x0, 0)         zero below a fitted threshold x0 (``H0_<effect>``)
``saturating``  phi * x / (1 + kappa * x)    a fitted saturation rate kappa = 1 / xs (``kappa_<effect>``)

The saturating form is the Langmuir (hyperbolic) one: initial slope phi as in the linear form,
plateau phi / kappa, half of it reached at x = 1 / kappa. It is chosen over phi (1 - exp(-x / xs))
because it nests the linear form *inside* its bounds (kappa = 0 is exactly linear, where the exp
form reaches it only as xs -> infinity, with phi and xs degenerate there), so the linear refit is
its natural start, a finite difference in kappa is well defined at the linear law, and the BIC
comparison is between nested models. Physically it is the saturation of a wet contact: a liquid
bridge's capillary force depends weakly on its volume once it has formed (Willett et al. 2000), and
the wetted fraction of the contacts saturates like a coverage isotherm.

:func:`compare_forms` refits every form over simulations (:func:`warpdem.calib.calibrate.calibrate`,
free = the spec's free coefficients + phi + the form's extra coefficient) and scores them by
BIC = chi^2 + k ln n (k fitted coefficients, extra one counted; n conditions). The supported form
is the one of lowest BIC, unless the linear form's BIC is within :data:`BIC_MARGIN` of it: then the
extra coefficient is not worth it and linear is supported (Kass & Raftery 1995: a BIC difference
below 2 is "not worth more than a bare mention"); none is, when every refit left phi at 0.

Candidates whose parameter does not depend on a condition (``phi``: air drag, the property laws,
whose moisture dependence is inside the effect, switches) have no forms.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

import numpy as np

from warpdem.calib.compare import residual_sigma
from warpdem.calib.diagnose import Candidate
from warpdem.calib.spec import EffectSpec, Evaluator, Expression, Free, ModelSpec, Point
from warpdem.errors import InputError

__all__ = [
    "BIC_MARGIN",
    "FORM_NAMES",
    "Form",
    "law_variable",
    "forms_for",
    "forms_of_effect",
    "compare_forms",
    "supported_form",
    "format_forms",
]

FORM_NAMES = ("linear", "hinge", "saturating")

BIC_MARGIN = 2.0
"""A form with an extra coefficient is supported only if its BIC is lower than the linear form's by
at least this much."""

_CONDITION_COLUMNS_EXCLUDED = ("test", "response", "n", "mean", "sd", "u")


@dataclass(frozen=True)
class Form:
    """One form of a candidate's parameter law."""

    name: str
    """``linear``, ``hinge`` or ``saturating``."""
    law: str
    """The law in phi and x, for people: ``phi * max(H - H0, 0)``."""
    expression: str
    """The parameter's expression in the conditions, the candidate's phi and ``extra``."""
    extra: Free | None
    """The extra fitted coefficient (None for linear)."""

    @property
    def k_extra(self) -> int:
        return 0 if self.extra is None else 1


def _has_name(node, name: str) -> bool:
    return any(isinstance(n, ast.Name) and n.id == name for n in ast.walk(node))


def _phi_factor(node) -> bool:
    """Whether ``node`` is phi times (or over) something without phi: phi * g, g * phi, phi * g / c."""
    if isinstance(node, ast.Name):
        return node.id == "phi"
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _phi_factor(node.operand)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        a, b = _has_name(node.left, "phi"), _has_name(node.right, "phi")
        return (a and not b and _phi_factor(node.left)) or (b and not a and _phi_factor(node.right))
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        return _phi_factor(node.left) and not _has_name(node.right, "phi")
    return False


def _strip_phi(node):
    """The factor of phi in a :func:`_phi_factor` node (phi * g / c -> g / c)."""
    if isinstance(node, ast.Name):
        return ast.Constant(1)
    if isinstance(node, ast.UnaryOp):
        return ast.UnaryOp(node.op, _strip_phi(node.operand))
    if isinstance(node.op, ast.Mult):
        if isinstance(node.left, ast.Name) and node.left.id == "phi":
            return node.right
        if isinstance(node.right, ast.Name) and node.right.id == "phi":
            return node.left
        if _has_name(node.left, "phi"):
            return ast.BinOp(_strip_phi(node.left), ast.Mult(), node.right)
        return ast.BinOp(node.left, ast.Mult(), _strip_phi(node.right))
    return ast.BinOp(_strip_phi(node.left), ast.Div(), node.right)


def law_variable(candidate: Candidate) -> str | None:
    """x of a candidate whose form is phi * x with x an expression in the conditions (the form with
    phi = 1, e.g. ``moisture / 100``); None when the form is not of that shape or reads no
    condition (a constant phi), or the candidate is a switch."""
    if candidate.switch:
        return None
    expr = Expression(candidate.form, f"candidate {candidate.effect}.form")
    others = [n for n in expr.names if n != "phi"]
    if not others:
        return None
    tree = ast.parse(candidate.form, mode="eval").body
    if not _phi_factor(tree):
        return None
    return ast.unparse(_strip_phi(tree))


def _x_values(x: str, summary) -> np.ndarray:
    conds = [c for c in summary.columns if c not in _CONDITION_COLUMNS_EXCLUDED]
    expr = Expression(x, "law variable")
    out = []
    for row in summary[conds].to_numpy():
        env = {c: float(v) for c, v in zip(conds, row) if not math.isnan(float(v))}
        out.append(expr(env))
    return np.asarray(out, float)


def forms_for(candidate: Candidate, summary=None) -> list[Form]:
    """The forms of ``candidate`` (linear, hinge, saturating), or [] when its parameter does not
    depend on a condition (:func:`law_variable`). ``summary``: the measurement summary, whose
    conditions set the extra coefficients' bounds and steps (the hinge's threshold between the
    lowest level less the data's span, not below 0 for data >= 0, and the second highest level; the
    saturation rate between 0 and 20 / x_max); without it, x is taken to range over [0, 1] (a
    moisture fraction)."""
    x = law_variable(candidate)
    if x is None:
        return []
    xs = np.unique(_x_values(x, summary)) if summary is not None else np.array([0.0, 1.0])
    xs = xs[np.isfinite(xs)]
    if xs.size == 0:
        xs = np.array([0.0, 1.0])
    lo_x, hi_x = float(xs.min()), float(xs.max())
    span = hi_x - lo_x if hi_x > lo_x else max(abs(hi_x), 1.0)
    letter = "H" if x.replace(" ", "") == "moisture/100" else "x"
    phi = candidate.phi
    h0 = f"{letter}0_{candidate.effect}"
    kap = f"kappa_{candidate.effect}"
    h0_lo = lo_x - span
    if lo_x >= 0:
        h0_lo = max(h0_lo, 0.0)
    h0_hi = float(xs[-2]) if xs.size >= 2 else hi_x
    x_top = max(abs(hi_x), abs(lo_x), 1e-12)
    xv = f"({x})" if not x.isidentifier() else x
    return [
        Form("linear", f"phi * {letter}", candidate.form.replace("phi", phi), None),
        Form(
            "hinge",
            f"phi * max({letter} - {letter}0, 0)",
            f"{phi} * max({xv} - {h0}, 0)",
            Free(h0, h0_lo, (h0_lo, h0_hi), 0.05 * span),
        ),
        Form(
            "saturating",
            f"phi * {letter} / (1 + kappa * {letter})",
            f"{phi} * {xv} / (1 + {kap} * {xv})",
            Free(kap, 0.0, (0.0, 20.0 / x_top), 0.25 / x_top),
        ),
    ]


def forms_of_effect(name: str) -> list[str]:
    """Names of the forms a registered effect offers as a diagnosis candidate (by its own
    ``Effect.diagnosis``): the three for a law in a condition, none else (a constant, a switch, an
    effect that declares no diagnosis form)."""
    from warpdem import effects as registry
    from warpdem.errors import SceneError

    try:
        eff = registry.get(name)
    except SceneError:  # not registered: no candidate, no forms
        return []
    if eff.diagnosis is None or eff.switch:
        return []
    param, form = eff.diagnosis
    c = Candidate(name, param, form, 1.0, (-math.inf, math.inf), (0.0, 1.0), 1.0)
    return list(FORM_NAMES) if law_variable(c) is not None else []


def _effect(candidate: Candidate, form: Form) -> EffectSpec:
    params = {candidate.parameter: Expression(form.expression, f"candidate {candidate.effect} ({form.name})")}
    params |= {k: Expression(v, f"candidate {candidate.effect}.{k}") for k, v in candidate.fixed.items()}
    return EffectSpec(candidate.effect, params)


def _free_of(candidate: Candidate, form: Form, phi: float, extra: float | None) -> list[Free]:
    out = [candidate.free(phi)]
    if form.extra is not None:
        out.append(Free(form.extra.name, float(extra), form.extra.bounds, form.extra.step))
    return out


def supported_form(rows: list[dict], margin: float = BIC_MARGIN) -> tuple[str, str]:
    """(name, reason) of the form the data support: the lowest BIC, unless the linear form is within
    ``margin`` of it (the extra coefficient not worth it); ``"none"`` when every form's phi is 0
    (the refits all switched the effect off)."""
    if rows and all(float(r["phi"]) == 0.0 for r in rows):
        return "none", (
            "the effect's strength phi is 0 in every form (each refit switched it off), so no shape of "
            "it is supported; the BICs differ by the extra coefficients alone"
        )
    by = {r["form"]: r for r in rows}
    best = min(rows, key=lambda r: r["bic"])
    lin = by.get("linear")
    if lin is None or best["form"] == "linear":
        others = [r for r in rows if r["form"] != "linear"]
        gap = min((r["bic"] - best["bic"] for r in others), default=math.nan)
        return best["form"], f"{best['form']} has the lowest BIC (the next form {gap:+.2f})"
    gain = lin["bic"] - best["bic"]
    if gain < margin:
        return "linear", (
            f"{best['form']}'s BIC is only {gain:.2f} below linear's (< {margin:g}): "
            "the extra coefficient is not worth it"
        )
    reason = f"{best['form']}'s BIC is {gain:.2f} below linear's (>= {margin:g})"
    rival = [r for r in rows if r["form"] not in ("linear", best["form"]) and r["bic"] - best["bic"] < margin]
    if rival:
        reason += (
            f"; {rival[0]['form']} is within {margin:g} of it: the data do not tell the two shapes apart"
        )
    return best["form"], reason


def compare_forms(
    spec: ModelSpec,
    summary,
    *,
    evaluator: Evaluator | None = None,
    candidate: Candidate,
    refit_iterations: int = 6,
    start: dict | None = None,
    jacobian: str = "broyden",
    log=None,
) -> list[dict]:
    """Refit the linear, hinge and saturating forms of ``candidate``'s law over simulations and score
    them (module docstring). ``spec``: the model without the candidate (its free coefficients are
    refitted beside phi); ``start``: values of the spec's free coefficients and phi to start the
    linear refit from (e.g. a diagnosis row's ``refit_values``; default: the spec's values and phi
    from one finite difference, phi alone). The hinge and saturating refits start from the best of a
    few points of their extra coefficient (the hinge at the lower bound, which is the linear law,
    and at up to three thresholds between the data's levels; the saturation rate 0, 1 / x_max,
    4 / x_max), phi scaled so that each matches the linear law's effect at the largest x, theta at
    the linear refit's values (one batch per form).

    Returns one row per form: form, law, expression, values (all fitted), phi, extra (name and
    value, None for linear), sd, chi2, dof, chi2_dof, rmse, k, n, bic, delta_bic (vs linear),
    points, runs, runs_cached, stopped (the saturating row also half_saturation = 1 / kappa, None at
    kappa = 0), and ``supported`` (the supported form's name, the same in
    every row), ``chosen`` (this row is it) and ``reason`` (the rule applied)."""
    from warpdem.calib.calibrate import calibrate

    forms = forms_for(candidate, summary)
    if not forms:
        raise InputError(
            f"compare_forms: candidate {candidate.effect!r} has the form {candidate.form!r}, which does not "
            "depend on a condition (forms are offered for phi * x with x in the condition columns, "
            "e.g. 'phi * moisture / 100')"
        )
    ev = (evaluator or Evaluator(spec, summary)).with_spec(spec)
    y = ev.summary["mean"].to_numpy(float)
    n = len(y)
    names_free = list(spec.free)
    theta = spec.values()
    u_meas = ev.summary["u"].to_numpy(float)
    x_all = _x_values(law_variable(candidate), ev.summary)
    x_top = float(np.max(x_all))

    def chi2_of(mean, sd, nn):
        s = residual_sigma(u_meas, ev.sim_uncertainty(sd, nn))
        return float(np.nansum(((y - mean) / s) ** 2))

    def say(msg):
        if log:
            log(f"forms ({candidate.effect}): {msg}")

    rows = []
    fits = {}
    for form in forms:
        runs0, cached0 = ev.runs, ev.cached
        pts0 = 0
        eff = (_effect(candidate, form),)
        if form.name == "linear":
            if start is not None:
                vals = {k: float(start.get(k, theta[k])) for k in names_free}
                phi0 = float(start.get(candidate.phi, candidate.step))
            else:
                pts = [
                    Point(dict(theta)),
                    Point(dict(theta) | {candidate.phi: candidate.step}, eff, (candidate.free(),)),
                ]
                m, sd, nn = ev.evaluate(pts)
                pts0 = 2
                s = residual_sigma(u_meas, ev.sim_uncertainty(sd[0], nn[0]))
                jk = (m[1] - m[0]) / candidate.step / s
                r = (y - m[0]) / s
                phi0 = float(jk @ r) / max(float(jk @ jk), 1e-300)
                vals = dict(theta)
            phi0 = float(np.clip(phi0, *candidate.bounds))
            s2 = spec.with_effect(eff[0], _free_of(candidate, form, phi0, None)).with_values(vals)
        else:
            base = fits["linear"]
            phi_lin = base.values[candidate.phi]
            vals = {k: base.values[k] for k in names_free}
            if form.name == "hinge":
                lo, hi = form.extra.bounds
                levels = np.unique(x_all)
                mids = (levels[:-1] + levels[1:]) / 2
                mids = mids[(mids > lo) & (mids < hi)]
                pick = (
                    mids[np.unique(np.linspace(0, len(mids) - 1, min(3, len(mids))).round().astype(int))]
                    if len(mids)
                    else []
                )
                extras = [lo] + [float(v) for v in pick]
                phis = [phi_lin * x_top / max(x_top - e, 1e-12) for e in extras]
            else:
                x_big = max(float(np.max(np.abs(x_all))), 1e-12)
                extras = [0.0, 1.0 / x_big, 4.0 / x_big]
                phis = [phi_lin * (1 + e * x_big) for e in extras]
            extras = [float(np.clip(e, *form.extra.bounds)) for e in extras]
            phis = [float(np.clip(p, *candidate.bounds)) for p in phis]
            pts = [
                Point(
                    vals | {candidate.phi: p, form.extra.name: e}, eff, tuple(_free_of(candidate, form, p, e))
                )
                for p, e in zip(phis, extras)
            ]
            m, sd, nn = ev.evaluate(pts)
            pts0 = len(pts)
            c2 = [chi2_of(m[i], sd[i], nn[i]) for i in range(len(pts))]
            b = int(np.argmin(c2))
            say(f"{form.name} starts {[round(e, 4) for e in extras]}: chi2 {[round(c, 2) for c in c2]}")
            s2 = spec.with_effect(eff[0], _free_of(candidate, form, phis[b], extras[b])).with_values(vals)
        free = names_free + [candidate.phi] + ([form.extra.name] if form.extra is not None else [])
        fit = calibrate(
            s2, ev.summary, evaluator=ev, free=free, max_iter=refit_iterations, jacobian=jacobian, log=log
        )
        fits[form.name] = fit
        k = len(free)
        extra = None if form.extra is None else {form.extra.name: fit.values[form.extra.name]}
        row = {
            "form": form.name,
            "law": form.law,
            "expression": form.expression,
            "values": dict(fit.values),
            "phi": fit.values[candidate.phi],
            "extra": extra,
            "sd": dict(fit.sd),
            "chi2": fit.chi2,
            "dof": n - k,
            "chi2_dof": fit.chi2 / (n - k) if n > k else math.nan,
            "rmse": fit.rmse,
            "k": k,
            "n": n,
            "bic": fit.chi2 + k * math.log(n),
            "points": fit.points + pts0,
            "runs": ev.runs - runs0,
            "runs_cached": ev.cached - cached0,
            "stopped": fit.stopped,
        }
        if form.name == "saturating":
            kap = fit.values[form.extra.name]
            row["half_saturation"] = 1.0 / kap if kap > 0 else None  # None: no saturation (linear)
        rows.append(row)
        say(f"{form.name}: chi2 {fit.chi2:.4g}, RMSE {fit.rmse:.4g}, BIC {row['bic']:.4g}, {fit.values}")
    bic_lin = rows[0]["bic"]
    name, reason = supported_form(rows)
    for row in rows:
        row["delta_bic"] = row["bic"] - bic_lin
        row["supported"] = name
        row["chosen"] = row["form"] == name
        row["reason"] = reason
    say(f"supported: {name} ({reason})")
    return rows


def format_forms(rows: list[dict]) -> str:
    """A text table of :func:`compare_forms`' rows and its verdict."""
    head = (
        f"{'form':<11} {'extra':>22} {'phi':>11} {'chi2':>9} {'dof':>4} {'chi2/dof':>8} {'RMSE':>8} "
        f"{'BIC':>9} {'dBIC':>7}"
    )
    lines = [head]
    for r in rows:
        extra = "-" if r["extra"] is None else ", ".join(f"{k} = {v:.4g}" for k, v in r["extra"].items())
        lines.append(
            f"{r['form']:<11} {extra:>22} {r['phi']:>11.4g} {r['chi2']:>9.3f} {r['dof']:>4d} "
            f"{r['chi2_dof']:>8.3f} {r['rmse']:>8.4g} {r['bic']:>9.3f} {r['delta_bic']:>+7.2f}"
            + ("  <- supported" if r["chosen"] else "")
        )
    if rows:
        lines.append(f"supported: {rows[0]['supported']} ({rows[0]['reason']})")
    return "\n".join(lines)
