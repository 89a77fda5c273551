"""The diagnosis' nested refits over simulations: the best candidates refitted with the free
coefficients by :func:`warpdem.calib.calibrate.calibrate` (the real nested models, where the
screen's are linearised), within what is left of a budget; and the hook for the comparison of the
winning effect's moisture-law forms."""

from __future__ import annotations

import math

import numpy as np

from warpdem.calib.spec import Point

__all__ = ["refit_top", "refit_null", "refit_points", "null_points", "compare_winning_forms"]


def refit_points(n_free: int, refit_iterations: int) -> int:
    """Points a refit evaluates, about: two starts, then 1 + (p + 1) per Jacobian (the first and
    one accepted trial per iteration; a rejected trial costs as much again)."""
    return 2 + (n_free + 2) * (refit_iterations + 1)


def _clip(spec, k: str, v: float) -> float:
    lo, hi = spec.free[k].bounds
    return float(min(max(v, lo), hi))


def null_points(n_free: int, refit_iterations: int) -> int:
    """Points the baseline's own refit evaluates, about: no starts, 1 + p per Jacobian (p = the
    free coefficients, one fewer than a candidate's refit)."""
    return (n_free + 1) * (refit_iterations + 1)


def refit_null(ev, spec, refit_iterations, chi2_linear, left_out, seconds_left, then_s: float = 0.0) -> dict:
    """The reference of the simulated refits: the baseline alone (its free coefficients, no
    candidate) refitted over simulations with the same iterations, so that a candidate's Delta chi2
    is that of the effect and not of the baseline moving to the minimum of these measurements
    (a calibration made on other data, e.g. a response surface, is rarely there). Without the time
    for it and for ``then_s`` more (the first candidate's refit, which it is the reference of:
    ``seconds_left()``), the linearised refit of the baseline (``chi2_linear``), said.
    Returns {chi2, reference, rmse, values, iterations} (the caller adds ``chi2_start``)."""
    from warpdem.calib.calibrate import calibrate
    from warpdem.calib.cost import point_seconds

    names_free = list(spec.free)
    if not names_free:
        return {"chi2": chi2_linear, "reference": "no free coefficients: the baseline as it is"}
    left = seconds_left()
    if left is not None:
        need = null_points(len(names_free), refit_iterations) * point_seconds(
            ev, Point(dict(spec.values()), (), ())
        )
        if need + then_s > left:
            left_out.append(
                {
                    "effect": "(the baseline)",
                    "stage": "null refit",
                    "reason": f"budget: its refit needs about {need / 60:.1f} min and the first candidate's "
                    f"{then_s / 60:.1f}, {max(left, 0) / 60:.1f} left; the simulated refits are compared "
                    "with the linearised refit of the baseline",
                    "seconds": need,
                }
            )
            return {"chi2": chi2_linear, "reference": "the baseline refitted, linearised (budget)"}
    fit = calibrate(spec, ev.summary, evaluator=ev, free=names_free, max_iter=refit_iterations)
    return {
        "chi2": fit.chi2,
        "reference": f"the baseline refitted over simulations ({len(fit.iterations) - 1} iteration(s))",
        "rmse": fit.rmse,
        "values": dict(fit.values),
        "iterations": len(fit.iterations) - 1,
    }


def refit_top(
    ev, spec, scr, rows, r, sigma, chi2_now, verify, refit_iterations, left_out, seconds_left,
    chi2_linear=None,
):  # fmt: skip
    """Refit the ``verify`` best admissible candidates of ``rows`` over simulations and update
    their rows (chi2, Delta chi2 / AIC / BIC against the baseline refitted the same way
    (:func:`refit_null`), the likelihood-ratio p and q of that Delta chi2, fitted phi and its
    interval with its Wald z, plausibility, ``refit``); a refit whose estimated time exceeds
    ``seconds_left()`` (None: no budget) is skipped and recorded in ``left_out``. ``r``, ``sigma``:
    the whitened residual and sigma of the screen; ``chi2_now``: the baseline's chi2 as it is,
    ``chi2_linear``: its linearised refit (default ``chi2_now``). Returns the reference
    (:func:`refit_null`), or None when nothing was refitted."""
    from scipy import stats

    from warpdem.calib.calibrate import calibrate
    from warpdem.calib.cost import point_seconds

    cands, names_free, theta = scr.cands, list(spec.free), spec.values()
    y = ev.summary["mean"].to_numpy(float)
    nC = len(y)
    n_pts = refit_points(len(names_free), refit_iterations)
    todo = [row for row in rows if row["admissible"]][:verify]
    if not todo:
        return None
    first = n_pts * point_seconds(ev, scr._cand_point(todo[0]["_index"]))
    null = refit_null(
        ev, spec, refit_iterations, chi2_now if chi2_linear is None else chi2_linear, left_out, seconds_left,
        then_s=first,
    )  # fmt: skip
    null["chi2_start"] = chi2_now
    K = len(cands)
    for row in todo:
        c = cands[row["_index"]]
        left = seconds_left()
        if left is not None:
            need = n_pts * point_seconds(ev, scr._cand_point(row["_index"]))
            if need > left:
                left_out.append(
                    {
                        "effect": c.effect,
                        "stage": "refit",
                        "reason": f"budget: its refit needs about {need / 60:.1f} min, "
                        f"{max(left, 0) / 60:.1f} left",
                        "seconds": need,
                    }
                )
                row["refit"] = "linearised (the budget left out its simulated refit)"
                continue
        phi = 1.0 if c.switch else float(min(max(row["fitted"], c.bounds[0]), c.bounds[1]))
        # two starts, one batch: the linearised joint step, and phi alone (theta kept; the
        # linearisation of theta is poor where the baseline had to stretch a coefficient)
        vals = {k: _clip(spec, k, theta[k] + row["d_theta"][k]) for k in names_free}
        jk = scr.dEtak[:, row["_index"]] / sigma
        phi_alone = (
            1.0 if c.switch else float(np.clip(float(jk @ r) / max(float(jk @ jk), 1e-300), *c.bounds))
        )
        starts = [(vals, phi), (dict(theta), phi_alone)]
        eff = (c.effect_spec(),)
        m_starts, _, _ = ev.evaluate([Point(v | {c.phi: f}, eff, (c.free(),)) for v, f in starts])
        best = int(np.argmin([np.nansum(((y - m) / sigma) ** 2) for m in m_starts]))
        vals, phi = starts[best]
        s2 = spec.with_effect(c.effect_spec(), [c.free(phi)]).with_values(vals)
        free = names_free if c.switch else names_free + [c.phi]
        fit = calibrate(s2, ev.summary, evaluator=ev, free=free, max_iter=refit_iterations)
        d = fit.chi2 - null["chi2"]
        k = 0 if c.switch else 1
        # the nested models' likelihood ratio, one coefficient more (a switch has none: BIC only)
        p_lr = float(stats.chi2.sf(max(-d, 0.0), k)) if k else math.nan
        row.update(
            chi2=fit.chi2,
            delta_chi2=d,
            delta_chi2_reference=null["reference"],
            delta_chi2_from_start=fit.chi2 - chi2_now,
            delta_aic=d + 2 * k,
            delta_bic=d + k * math.log(nC),
            p_refit=p_lr,
            q_refit=float(min(1.0, p_lr * K)) if k else math.nan,
            rmse_refit=fit.rmse,
            refit=f"simulated ({len(fit.iterations) - 1} iteration(s))",
            refit_values=fit.values,
        )
        if not c.switch:
            phi = fit.values[c.phi]
            sd_phi = fit.sd.get(c.phi, math.nan)
            lo, hi = c.parameter_range(phi)
            row.update(
                fitted=phi,
                fitted_sd=sd_phi,
                fitted_z=phi / sd_phi if sd_phi > 0 else math.nan,
                fitted_ci=[phi - 1.96 * sd_phi, phi + 1.96 * sd_phi],
                parameter_range=[lo, hi],
                plausible=bool(c.plausible[0] - 1e-12 <= lo and hi <= c.plausible[1] + 1e-12),
            )
    rows.sort(key=lambda row: (not row["admissible"], -row["score"]))
    return null


def compare_winning_forms(
    spec,
    ev,
    verdict,
    group,
    rows,
    cands,
    *,
    refit_iterations: int = 4,
    seconds_left=None,
    notes=None,
    log=None,
):
    """The moisture-law forms (linear / hinge / saturating, by BIC) of the winning effect, by
    :func:`warpdem.calib.forms.compare_forms`, when the verdict is effect_found and its form is a
    law in a condition (``phi * x``); None otherwise (the reason in ``notes``). Three refits over
    simulations: skipped, and said, when ``seconds_left()`` cannot hold them."""
    if verdict != "effect_found" or not group:
        return None
    from warpdem.calib.cost import point_seconds
    from warpdem.calib.forms import compare_forms, forms_for

    c = next(c for c in cands if c.effect == group[0])
    if not forms_for(c, ev.summary):
        if notes is not None:
            notes.append(f"forms: {c.effect}'s parameter ({c.form}) is not a law in a condition: no forms")
        return None
    left = seconds_left() if seconds_left is not None else None
    if left is not None:
        pt = Point(dict(spec.values()) | {c.phi: c.step}, (c.effect_spec(),), (c.free(),))
        need = 3 * refit_points(len(spec.free) + 1, refit_iterations) * point_seconds(ev, pt)
        if need > left:
            if notes is not None:
                notes.append(
                    f"forms: the budget left out the form comparison of {c.effect} "
                    f"(about {need / 60:.1f} min)"
                )
            return None
    row = next(r for r in rows if r["effect"] == c.effect)
    start = row.get("refit_values")
    out = compare_forms(
        spec, ev.summary, evaluator=ev, candidate=c, refit_iterations=refit_iterations, start=start, log=log
    )
    return out
