"""The paper's calibration chain (``docs/calibration.md`` section 1), each step on the
paper's own numbers and on warpdem's simulations, written into the study report as it goes.

1. moisture -> angle: quadratic least squares on Table 4 (Eq. 2);
2. screening: the Plackett-Burman design of Table 5 (7 factors, Table 3 levels), effects, ranking;
3. steepest ascent on the selected factors (the paper's: its significant ones) towards 29.26 deg (Table 7);
4. Box-Behnken on 3 factors with centre points (Tables 8-10), ANOVA, reduced model;
5. inverse: the parameter sets whose predicted angle is each moisture's physical angle (Table 11);
6. moisture -> parameters: 1 composed with 5 (Eq. 4);
7. verification: cylinder lifting and plate drawing at 28.42, 35.67, 44.93 % (Tables 12-13);
8. throwing at 30 % (Table 14): the DEM of the machine (:mod:`warpdem.procedures.throwing` on
   ``assets/throwing_machine.usda``) at the quick and paper fidelities, the study's simplified
   ejection model (``procedures.throwing``, labelled in the report) at smoke (``throw_model``).

The rules the chain applies where the paper leaves a choice are stated in the report next to
their result (RULE_* below).
"""

from __future__ import annotations

from .checks import plan_checks, run_checks, step_throwing, step_verification
from .common import load_data
from .screening import plan_screening, plan_steepest, step_moisture, step_screening, step_steepest
from .surface import plan_bbd, plan_inverse, step_bbd, step_inverse, step_moisture_parameters


def _introduction(ctx, d) -> None:
    from .procedures import THROW_DEFAULTS, study_fidelity

    s = ctx.settings
    r = ctx.report
    r.text(
        "The paper calibrates EDEM parameters of chopped cotton stalk against the angle of repose at "
        "five moistures (cylinder lifting), screens seven parameters with a Plackett-Burman design, "
        "walks the significant ones by steepest ascent, fits a Box-Behnken response surface, inverts it "
        "for each moisture and checks the result by cylinder lifting, plate drawing and a throwing "
        "machine. This report runs each step twice: on **the paper's own numbers** (so its statistics "
        "can be checked against the printed tables) and on **warpdem's simulations** (so that the whole "
        "chain is warpdem's own). Paper and warpdem are side by side in every table."
    )
    lines = []
    if not ctx.from_paper:
        fid = study_fidelity(ctx.fidelity_name, s.get("overrides"))
        from warpdem.fidelity import PAPER_REPLICATES

        # the preset's replicates are not the chain's: the study's own `replicates` setting counts
        lines = [ln for ln in fid.describe() if "replicate(s) instead" not in ln]
        if s.get("overrides"):
            lines.append(f"  study changes to the '{ctx.fidelity_name}' preset: {s['overrides']}")
        reps = int(s.get("replicates", 1))
        lines.append(
            f"  {'changed' if reps != PAPER_REPLICATES else 'kept'}: {reps} replicate(s) per design "
            f"point (the paper: {PAPER_REPLICATES}; seeds differ run by run, a point is their mean)"
        )
        lines.append(
            f"  designs: PB 12 runs; steepest ascent {s['steepest_steps']} steps; Box-Behnken "
            f"{12 + int(s['bbd_centre_points'])} runs ({s['bbd_centre_points']} centre points); "
            "verification at "
            f"{s['verification_moistures']} %"
        )
        throw = {**THROW_DEFAULTS, **(s.get("throw") or {})}
        lines.append(
            f"  throwing model: feed {throw['feed_mass']:g} kg over {throw['work_time']:g} s, stalk G "
            f"{throw['shear_modulus']:.3g} Pa, soil G {throw['soil']['shear_modulus']:.3g} Pa, dt "
            f"{throw['rayleigh_fraction']:.0%} of the Rayleigh time, time cap {throw['time_cap']:g} s"
        )
    ctx.fidelity_lines = lines
    if ctx.from_paper:
        r.note("`--from-paper`: the statistics on the paper's numbers only; no simulation ran.")
    elif ctx.fidelity != "paper":
        r.note(
            f"Fidelity '{ctx.fidelity}': "
            + "; ".join(ln.strip() for ln in lines if ln.strip().startswith(("changed", "study", "designs")))
            + ". Everything else is the paper's (see the run inventory)."
        )


def plan(ctx) -> list:
    """The runs each step will request (:class:`warpdem.study.PlannedStep`, in the order of
    :func:`run`), from the settings and the data alone: the study's total and time left."""
    d = load_data(ctx)
    return [
        plan_screening(ctx, d),
        plan_steepest(ctx, d),
        plan_bbd(ctx, d),
        *plan_inverse(ctx, d),
        plan_checks(ctx, d),
    ]


def run(ctx) -> None:
    """The whole chain; every step writes its section of the report as it finishes."""
    d = load_data(ctx)
    _introduction(ctx, d)
    coef = step_moisture(ctx, d)
    screening = step_screening(ctx, d)
    steepest = step_steepest(ctx, d, screening)
    bbd = step_bbd(ctx, d, steepest)
    step_inverse(ctx, d, bbd)
    composed = step_moisture_parameters(ctx, d, coef, bbd)
    checks = run_checks(ctx, d, composed)
    step_verification(ctx, d, checks["sims"])
    step_throwing(ctx, d, checks)
