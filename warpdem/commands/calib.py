"""``warpdem compare``, ``diagnose``, ``calibrate`` and ``synth``: compare a model specification
with measurements, find the missing effect, fit the free coefficients (and add an effect), and make
synthetic measurements from a truth model (``docs/calibration.md`` §§2-5)."""

from __future__ import annotations

import argparse
import json
import sys

from warpdem.commands.options import DEVICE_HELP, add_retry_failed, device_name, retrying

COMPARE_EPILOG = (
    """\
Simulates every measured condition (cached in the spec's run cache; a killed command resumes) with
the spec's seeds, and prints per condition: measured ± u_meas, simulated ± u_sim, E, u_val and
FAILS where |E| > 2 u_val; per-test bias; RMSE and chi2/dof.
--json keys: conditions [{test, <conditions>, response, measured, u_meas, simulated, u_sim, E,
u_val, E_over_uval, fails}], rmse, chi2, dof, chi2_dof, failing, without_run, bias {test/response:
{n, mean_E, u_mean_E, rmse, failing}}, runs, runs_cached, plots.
"""
    + "\n"
)

DIAGNOSE_EPILOG = (
    """\
For every registered effect not already enabled (or --candidates): the sensitivity of every
response, projected on what the free coefficients cannot absorb, the score (LM) statistic, refits
of the best ones over simulations (Delta chi2, AIC, BIC, cross-validated RMSE, fitted phi and its
plausibility), collinearity, and the verdict.
--json keys: verdict (effect_found | nothing_missing | indistinguishable | unexplained), group,
candidates [{effect, parameter, form, score, p, q, delta_chi2, delta_aic, delta_bic, cv_rmse,
fitted, fitted_sd, fitted_ci, parameter_range, plausible_range, plausible, admissible, refit,
emulator_error, u_emul, screen, screen_seeds, screen_runs; a candidate refitted over simulations
also p_refit, q_refit, fitted_z, delta_chi2_reference, delta_chi2_from_start, rmse_refit,
refit_values}] ranked best first, separating_tests
[{test, response, cos}], baseline {chi2, dof, chi2_dof, p_fit, rmse, conditions_failing}, cosines,
runs, runs_cached, screen, seeds_added [{round, effects, action, seeds, new_runs, p_order_flip,
p_verdict_flip}], left_out [{effect, stage, reason}], cost {runs, cached, new, seconds, minutes,
workers, per_test, text, refits}, forms (the winner's moisture-law forms, or null), null_refit
(the simulated refits' reference: the baseline refitted the same way {chi2, reference, rmse, values,
iterations, chi2_start}, or null), notes, plots.
--screen shared (default): a candidate whose parameter ignores the conditions is simulated at one
condition per test (and setup) and emulated at the others, the emulator's error entering sigma;
where a decision is close, seeds are added (--max-extra-seeds). The cost estimate is printed on
stderr before the first run; --budget MINUTES screens the cheapest candidates first and names the
ones it left out (docs/diagnosis.md).
"""
    + "\n"
)

CALIBRATE_EPILOG = (
    """\
Fits the spec's free coefficients (--free to choose) by Levenberg-Marquardt over simulations
(finite differences with common random numbers; each iteration one batch of 1 + p points). --add
EFFECT first enables a candidate effect with its scalar phi free (the diagnosis' parametrisation).
Writes the calibrated spec (--out, default SPEC.calibrated.toml) with its error waterfall: one row
per calibration step, appended. Prints the expected runs and time on stderr before the first run;
--budget MINUTES starts no iteration that would not end within them.
--json keys: values, sd, chi2, dof, chi2_dof, rmse, rmse_start, iterations, runs, runs_cached,
out, waterfall [{step, effects, n_free, rmse, chi2_dof, max_abs_e_over_uval}], plots.
"""
    + "\n"
)


BUDGET_HELP = (
    "wall-clock minutes: the candidates are screened cheapest first (condition-free ones first) while "
    "the estimate fits, then refits and extra seeds while time is left; the output names what it left out"
)

RUNS_FAILED_EPILOG = """\
A run that fails gives no verdict: the command stops, lists the failed runs with their errors and
exits 3. With --json it prints instead {"error": {"type": "RunsFailedError", "message", "exit_code": 3,
"command", "runs", "runs_failed", "failed": [{test, conditions, seed, key, error}]}} on stdout. A bad
specification or measurement file is refused before any run (exit 2; with --json {"error": {...}}).
"""
COMPARE_EPILOG += RUNS_FAILED_EPILOG
DIAGNOSE_EPILOG += RUNS_FAILED_EPILOG
CALIBRATE_EPILOG += RUNS_FAILED_EPILOG


def _common(p: argparse.ArgumentParser, meas: bool = True) -> None:
    p.add_argument("spec", metavar="SPEC.toml", help="model specification")
    if meas:
        p.add_argument("meas", metavar="MEAS.csv", help="measurements (docs/calibration.md §2 format)")
    p.add_argument("--fidelity", help="override the spec's fidelity preset")
    p.add_argument("--seeds", type=int, help="override the spec's seeds per condition")
    p.add_argument("--cache", help="run cache folder (default: the spec's, or runs/ next to it)")
    p.add_argument("--executor", choices=["local", "serial", "dask", "batched"], help="how runs are executed")
    p.add_argument("--workers", type=int, help="worker processes (default one per core)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler address, e.g. tcp://host:8786: the runs go to that cluster (implies "
        "--executor dask; needs the dask extra)",
    )
    p.add_argument("--device", type=device_name, help=DEVICE_HELP + " (default: the spec's)")
    p.add_argument("--json", action="store_true", help="print a JSON object (keys below)")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_retry_failed(p)


def register(subparsers) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = subparsers.add_parser(
        "compare", help="compare a model with measurements", epilog=COMPARE_EPILOG, formatter_class=fmt
    )
    _common(p)
    p.set_defaults(func=retrying(_compare))

    p = subparsers.add_parser(
        "diagnose", help="which physical effect is missing", epilog=DIAGNOSE_EPILOG, formatter_class=fmt
    )
    _common(p)
    p.add_argument("--candidates", metavar="A,B", help="effects to test (default: every registered one)")
    p.add_argument("--alpha", type=float, default=0.01, help="significance level (Bonferroni) (0.01)")
    p.add_argument(
        "--collinear", type=float, default=0.95, help="|cos| above which two are indistinguishable"
    )
    p.add_argument("--verify", type=int, default=3, help="candidates refitted over simulations (3)")
    p.add_argument("--refit-iterations", type=int, default=4, help="iterations of each refit (4)")
    p.add_argument(
        "--no-separate", action="store_true", help="do not simulate other tests to separate a pair"
    )
    p.add_argument(
        "--screen",
        choices=["shared", "full"],
        default="shared",
        help="shared (default): a condition-free candidate at one condition per test, emulated elsewhere; "
        "full: every candidate at every condition",
    )
    p.add_argument(
        "--max-extra-seeds", type=int, default=3, help="rounds of seeds added where a decision is close (3)"
    )
    p.add_argument("--budget", type=float, metavar="MINUTES", help=BUDGET_HELP)
    p.set_defaults(func=retrying(_diagnose))

    p = subparsers.add_parser(
        "calibrate",
        help="fit the free coefficients; add an effect",
        epilog=CALIBRATE_EPILOG,
        formatter_class=fmt,
    )
    _common(p)
    p.add_argument(
        "--add", metavar="EFFECT", action="append", default=[], help="enable a candidate effect first"
    )
    p.add_argument("--free", metavar="A,B", help="coefficients to fit (default: all)")
    p.add_argument("--max-iter", type=int, default=6, help="Levenberg-Marquardt iterations (6)")
    p.add_argument("--out", metavar="CAL.toml", help="calibrated spec (default SPEC.calibrated.toml)")
    p.add_argument(
        "--budget",
        type=float,
        metavar="MINUTES",
        help="wall-clock minutes: no iteration is started that would not end within them",
    )
    p.set_defaults(func=retrying(_calibrate))

    p = subparsers.add_parser("synth", help="synthetic measurements from a truth model")
    _common(p, meas=False)
    p.add_argument("--out", required=True, metavar="MEAS.csv", help="measurement file to write")
    p.set_defaults(func=retrying(_synth))


def _load(args, meas: bool = True):
    from warpdem.calib.measurements import KNOWN_RESPONSES, KNOWN_TESTS, load_measurements
    from warpdem.calib.spec import load_spec

    spec = load_spec(args.spec)
    if args.fidelity is not None:
        from warpdem.calib.spec_check import check_fidelity

        check_fidelity(args.fidelity, "--fidelity")
    if getattr(args, "scheduler", None) and getattr(args, "executor", None) not in (None, "dask"):
        from warpdem.errors import InputError

        raise InputError(f"--scheduler is only used by --executor dask (got --executor {args.executor})")
    for k in ("fidelity", "seeds", "cache", "executor", "workers", "device", "scheduler"):
        v = getattr(args, k, None)
        if v is not None:
            setattr(spec, k, v)
    if spec.scheduler:
        spec.executor = "dask"  # a scheduler address (command line or [model]) means its cluster
    if not meas:
        return spec, None
    responses = set(KNOWN_RESPONSES) | {r for t in spec.tests.values() for r in t.responses}
    m = load_measurements(
        args.meas, tests=sorted(set(KNOWN_TESTS) | set(spec.tests)), responses=sorted(responses)
    )
    summary = m.summary()
    skipped = sorted(set(summary["test"]) - set(spec.tests))
    if skipped:
        print(
            f"note: {args.meas}: the tests {skipped} are not simulated by {args.spec} (no [tests.NAME]); "
            "their rows are left out",
            file=sys.stderr,
        )
        summary = summary[summary["test"].isin(list(spec.tests))].reset_index(drop=True)
    if summary.empty:
        from warpdem.errors import InputError

        raise InputError(f"{args.meas}: no measured condition of a test that {args.spec} simulates")
    return spec, summary


def _log(args):
    if args.quiet or args.json:
        return None
    return lambda line: print(line, file=sys.stderr)


def _evaluator(spec, summary, args):
    from warpdem.calib.spec import Evaluator

    return Evaluator(spec, summary, progress=not (args.quiet or args.json), strict=True)


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=1, default=_jsonable, allow_nan=False))


def _jsonable(o):
    import numpy as np

    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(obj):
    """NaN/inf -> None for strict JSON."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _compare(args) -> int:
    from warpdem.calib.compare import compare

    spec, summary = _load(args)
    cmp = compare(spec, summary, evaluator=_evaluator(spec, summary, args))
    plots = []
    if args.plots:
        from warpdem.calib.plots import plot_comparison

        plots = [str(p) for p in plot_comparison(cmp, args.plots)]
    if args.json:
        _print_json(_clean(cmp.to_dict() | {"plots": plots}))
    else:
        print(cmp.format_text())
        for p in plots:
            print(f"plot: {p}")
    return 0


def _diagnose(args) -> int:
    from warpdem.calib.diagnose import diagnose

    spec, summary = _load(args)
    names = [n.strip() for n in args.candidates.split(",")] if args.candidates else None
    if names:
        from warpdem import effects

        for n in names:
            effects.get(n)
    ev = _evaluator(spec, summary, args)
    d = diagnose(
        spec,
        summary,
        evaluator=ev,
        names=names,
        alpha=args.alpha,
        collinear=args.collinear,
        verify=args.verify,
        refit_iterations=args.refit_iterations,
        separate=not args.no_separate,
        log=_log(args),
        screen=args.screen,
        budget_s=_budget_s(args.budget),
        max_extra_seeds=_nonnegative(args.max_extra_seeds, "--max-extra-seeds"),
        on_estimate=None if args.quiet else _announce,
    )
    plots = []
    if args.plots:
        from warpdem.calib.compare import compare
        from warpdem.calib.plots import plot_diagnosis

        cmp = compare(spec, summary, evaluator=ev)
        plots = [
            str(p)
            for p in plot_diagnosis(
                d, ev.summary, cmp.table["measured"].to_numpy(), cmp.table["simulated"].to_numpy(), args.plots
            )
        ]
    if args.json:
        _print_json(_clean(d.to_dict() | {"plots": plots}))
    else:
        from warpdem.calib.diagnose_text import format_diagnosis

        print(format_diagnosis(d))
        for p in plots:
            print(f"plot: {p}")
    return 0


def _budget_s(minutes):
    import math

    if minutes is None:
        return None
    if not (math.isfinite(minutes) and minutes > 0):
        from warpdem.errors import InputError

        raise InputError(f"--budget {minutes:g} is not allowed: expected minutes > 0")
    return 60.0 * minutes


def _nonnegative(n: int, flag: str) -> int:
    if n < 0:
        from warpdem.errors import InputError

        raise InputError(f"{flag} {n} is not allowed: expected an integer >= 0")
    return n


def _announce(cost: dict, left_out: list) -> None:
    """The diagnosis' cost estimate, before its first run (stderr: stdout may be JSON)."""
    line = f"diagnose: the screen needs {cost['text']}"
    ref = cost.get("refits")
    if ref:
        line += (
            f"; the simulated refits of the baseline and of the best {ref['candidates']} about "
            f"{ref['seconds'] / 60:.1f} min more at most ({ref['points_each']} points each)"
        )
    print(line, file=sys.stderr)
    if "budget_s" in cost:
        print(f"diagnose: budget {cost['budget_s'] / 60:g} min", file=sys.stderr)
    if left_out:
        print(
            "diagnose: left out by the budget: "
            + ", ".join(f"{x['effect']} ({x['reason']})" for x in left_out),
            file=sys.stderr,
        )


def _calibrate(args) -> int:
    from pathlib import Path

    from warpdem.calib.calibrate import calibrate, waterfall_step
    from warpdem.calib.diagnose import candidates_for

    spec, summary = _load(args)
    ev = _evaluator(spec, summary, args)
    start_effects, start_free = [e.name for e in spec.effects], len(spec.free)
    labels = []
    for name in args.add:
        from warpdem import effects

        effects.get(name)
        cands = candidates_for(spec, ev.summary, [name])
        if not cands:
            from warpdem.errors import InputError

            raise InputError(f"--add {name}: the effect has no parameter the diagnosis can scale")
        c = cands[0]
        spec = spec.with_effect(c.effect_spec(), [c.free(0.0)])
        labels.append(f"+ {name}")
    free = [n.strip() for n in args.free.split(",")] if args.free else None
    budget_s = _budget_s(args.budget)
    est = calibrate_estimate(spec, ev, free, args.max_iter)
    if not args.quiet:
        print(f"calibrate: {est['text']}", file=sys.stderr)
    options = {}
    if budget_s is not None:
        import inspect

        if "budget_s" in inspect.signature(calibrate).parameters:
            options["budget_s"] = budget_s
        else:  # a calibrate without a budget: as many iterations as the estimate lets in
            per_it = est["seconds_per_iteration"]
            fits = int(max(budget_s - est["seconds_first"], 0) // per_it) if per_it > 0 else args.max_iter
            if fits < args.max_iter:
                print(f"calibrate: --budget: {fits} of {args.max_iter} iterations fit", file=sys.stderr)
                args.max_iter = fits
    fit = calibrate(spec, summary, evaluator=ev, free=free, max_iter=args.max_iter, log=_log(args), **options)
    step = waterfall_step(
        fit, " ".join(labels) if labels else ("baseline" if not spec.waterfall else "recalibrated")
    )
    out_spec = fit.spec
    start = []
    if labels and not spec.waterfall:
        # the spec had no waterfall yet: its first row is the model as given, before the effect
        n_cond = len(ev.summary)
        dof0 = n_cond - start_free
        start = [
            {
                "step": "as given",
                "effects": start_effects,
                "n_free": start_free,
                "rmse": fit.rmse_start,
                "chi2_dof": fit.chi2_start / dof0 if dof0 > 0 else float("nan"),
            }
        ]
    out_spec.waterfall = list(spec.waterfall) + start + [step]
    out = Path(args.out) if args.out else Path(args.spec).with_suffix(".calibrated.toml")
    if out_spec.path is not None and out.resolve().parent != out_spec.path.resolve().parent:
        out_spec.effect_files = [str(f.resolve()) for f in out_spec.resolved_effect_files()]
        if out_spec.cache is None:
            out_spec.cache = str(out_spec.cache_root().resolve())
    out_spec.write(out)
    plots = []
    if args.plots:
        from warpdem.calib.plots import plot_waterfall

        plots = [str(plot_waterfall(out_spec.waterfall, Path(args.plots) / "waterfall.png"))]
    if args.json:
        _print_json(
            _clean(fit.to_dict() | {"out": str(out), "waterfall": out_spec.waterfall, "plots": plots})
        )
    else:
        lines = [f"calibrated {', '.join(f'{k} = {v:.6g} ± {fit.sd[k]:.2g}' for k, v in fit.values.items())}"]
        lines.append(
            f"RMSE {fit.rmse_start:.3f} -> {fit.rmse:.3f}; chi2/dof {fit.chi2_dof:.2f}; runs {fit.runs} "
            f"({fit.runs_cached} cached); written to {out}"
        )
        lines.append(f"  {fit.dof_text()}")
        lines.append("error waterfall:")
        for s in out_spec.waterfall:
            lines.append(
                f"  {s['step']:<28} RMSE {s['rmse']:.3f}  chi2/dof {s['chi2_dof']:.2f}  "
                f"effects {s['effects']}"
            )
        print("\n".join(lines))
        for p in plots:
            print(f"plot: {p}")
    return 0


def calibrate_estimate(spec, ev, free, max_iter: int) -> dict:
    """What ``warpdem calibrate`` will cost: the first finite-difference batch exactly (its runs
    looked up in the cache), the iterations after it as new runs of points like the first. ``ev``:
    an evaluator of the session, of ``spec`` or not (``--add`` adds effects to the spec it was made
    for): the estimate is of ``spec``'s runs."""
    import importlib

    from warpdem.calib.cost import estimate, point_seconds, run_keys

    cal = importlib.import_module("warpdem.calib.calibrate")  # the module (the package exports the function)
    from warpdem.calib.spec import Point

    ev = ev.with_spec(spec)
    names = cal._free_names(spec, free)  # an unknown name is an InputError before any estimate
    theta = spec.values()
    h = cal._steps(spec, names, theta)
    first = [Point(dict(theta))] + [Point(dict(theta) | {k: theta[k] + h[k]}) for k in names]
    est = estimate(ev, [(first, None)])
    if hasattr(cal, "planned_points"):
        at_most = cal.planned_points(spec, ev.summary, free, max_iter)
        usual = cal.expected_points(spec, free, max_iter) if hasattr(cal, "expected_points") else at_most
    else:  # calibrate evaluates a batch of 1 + p points per trial: one accepted trial per iteration
        at_most = usual = (1 + len(names)) * (1 + max_iter)
    per_point = point_seconds(ev, Point(dict(theta)))
    runs_point = len(run_keys(ev, [Point(dict(theta))]))
    later = max(usual - len(first), 0)
    seconds = est.seconds + later * per_point
    runs = est.runs + later * runs_point
    text = (
        f"{runs} runs ({est.cached} cached), about {seconds / 60:.1f} min on this machine"
        f" (at most {est.runs + max(at_most - len(first), 0) * runs_point} runs, "
        f"{(est.seconds + max(at_most - len(first), 0) * per_point) / 60:.1f} min)"
    )
    first_text = est.text()
    if " (no cached run" in first_text:  # the default time assumed: say so
        text += first_text[first_text.index(" (no cached run") :]
    return {
        "runs": runs,
        "cached": est.cached,
        "seconds": seconds,
        "seconds_first": est.seconds,
        "seconds_per_iteration": per_point * later / max(max_iter, 1),
        "points_expected": usual,
        "points_at_most": at_most,
        "text": text,
    }


def _synth(args) -> int:
    from warpdem.calib.synth import synth

    spec, _ = _load(args, meas=False)
    info = synth(spec, args.out, progress=not (args.quiet or args.json), strict=True)
    if args.json:
        _print_json(info)
    else:
        print(
            f"wrote {info['rows']} measured values ({info['conditions']} conditions x "
            f"{info['replicates']} replicates) to {info['file']}"
        )
    return 0
