"""``warpdem doe analyze`` and ``warpdem doe solve``: response-surface analysis of a design table and
inverse solving for a target response."""

from __future__ import annotations

import argparse

ANALYZE_EPILOG = """\
The CSV has one row per run; lines starting with '#' are skipped. Factor columns are in actual
units (low/high taken from each column's min/max, or from --range) unless --coded is given.
--model auto (default): quadratic when every factor has 3 or more levels, else linear.
For a two-level design the effects table (effect = mean(+1) - mean(-1), t and p from the
main-effects model) is printed too.

--json prints one object with the keys:
  file, response, model, coded_input
  factors                 [{name, low, high, units}]  (low/high = actual values at coded -1/+1)
  terms                   model terms, e.g. "x1", "x1*x2", "x1^2"
  removed_terms           [{term, p}]  dropped by backward elimination (model reduced)
  anova                   [{source, ss, df, ms, f, p}]  sources: Model, each term, Residual,
                          Lack of Fit, Pure Error (when runs are replicated), Cor Total
  fit_statistics          {std_dev, mean, cv_pct, r2, adj_r2, pred_r2, press, adeq_precision,
                           n_runs, n_terms, df_resid}
  coefficients_coded      [{term, estimate, std_err, ci_low, ci_high, t, p, vif}]
  coefficients_actual     [{term, estimate}]
  equation_coded, equation_actual, notes
  plots                   paths of the PNG files written with --plots ([] without)
  effects                 [{factor, effect, coefficient, ss, contribution_pct, t, p, rank}]
                          for two-level designs, else null
Undefined numbers (e.g. F of the residual) are null.
"""

SOLVE_EPILOG = """\
Fits the response surface as 'analyze' does, then finds the factor settings inside the design box
(coded [-1, 1] for every factor) whose predicted response equals --target. There is a whole set of
them; the chosen one is the solution nearest to the design centre in coded units (or to
--reference), and --show samples of the set are printed besides.

--json prints one object with the keys:
  file, response, model, target, rule
  chosen        {<factor>: actual value, <factor>_coded: coded value, predicted}
  reachable     {min, max}  range of the prediction inside the box
  n_samples     number of level-set points found
  samples       [{<factor>: actual value, <factor>_coded: coded value}]  (first --show of them)
  factors, fit_statistics, equation_coded  (as in 'analyze')
A target outside the reachable range is an error naming that range.
"""


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.csv", help="design table: one row per run")
    p.add_argument("--response", required=True, metavar="COL", help="response column")
    p.add_argument(
        "--factors",
        metavar="A,B,C",
        help="factor columns (default: all but the response and run-number columns run, std, order)",
    )
    p.add_argument(
        "--model",
        default="auto",
        choices=["auto", "linear", "2fi", "quadratic", "reduced"],
        help="response-surface model (default auto)",
    )
    p.add_argument("--coded", action="store_true", help="factor columns are already in coded units (-1..+1)")
    p.add_argument(
        "--range",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH",
        help="actual values of a factor's -1/+1 levels (repeatable; default: column min/max)",
    )
    p.add_argument(
        "--alpha-out", type=float, default=0.10, help="p above which --model reduced drops a term (0.10)"
    )
    p.add_argument("--json", action="store_true", help="print a JSON object (keys below)")


def register(subparsers) -> None:
    doe = subparsers.add_parser(
        "doe", help="design of experiments: analyse a design table, solve for a target response"
    )
    sub = doe.add_subparsers(dest="doe_command", metavar="ACTION")
    doe.set_defaults(func=lambda args: (doe.print_help(), 2)[1])

    fmt = argparse.RawDescriptionHelpFormatter
    analyze = sub.add_parser(
        "analyze",
        help="ANOVA, fit statistics and coefficients of a response surface",
        epilog=ANALYZE_EPILOG,
        formatter_class=fmt,
    )
    _common(analyze)
    analyze.add_argument(
        "--plots",
        metavar="DIR",
        help="write PNG plots here: half-normal and Pareto of effects (two-level designs), else contour "
        "plots of the response surface for pairs of the 4 strongest factors",
    )
    analyze.set_defaults(func=_analyze)

    solve = sub.add_parser(
        "solve",
        help="factor settings whose predicted response equals a target",
        epilog=SOLVE_EPILOG,
        formatter_class=fmt,
    )
    _common(solve)
    solve.add_argument("--target", required=True, type=float, help="response value to reach")
    solve.add_argument("--samples", type=int, default=200, help="level-set points to sample (200)")
    solve.add_argument("--show", type=int, default=5, help="level-set points to print (5)")
    solve.add_argument("--seed", type=int, default=0, help="seed of the level-set sampling (0)")
    solve.add_argument(
        "--reference",
        metavar="A=V,B=W",
        help="choose the solution nearest to this point (actual units; unnamed factors at centre)",
    )
    solve.set_defaults(func=_solve)


def _load(args):
    from warpdem.doe.designs import code_matrix
    from warpdem.doe.effects import is_two_level, two_level_effects
    from warpdem.doe.rsm import fit_response_surface
    from warpdem.doe.table import factors_from_frame, read_design_csv
    from warpdem.errors import InputError

    names = [n for n in args.factors.split(",") if n.strip()] if args.factors else None
    frame, names = read_design_csv(args.file, args.response, names)
    factors = factors_from_frame(frame, names, coded=args.coded, ranges=args.range, source=args.file)
    x = frame[names].to_numpy()
    z = x if args.coded else code_matrix(factors, x)
    y = frame[args.response].to_numpy()
    model = args.model
    if model == "auto":
        model = "linear" if any(len(set(frame[n].round(9))) < 3 for n in names) else "quadratic"
    if not 0 < args.alpha_out < 1:
        raise InputError(f"--alpha-out = {args.alpha_out} is not allowed: between 0 and 1")
    try:
        surface = fit_response_surface(
            z, y, factors, model=model, alpha_out=args.alpha_out, response=args.response
        )
    except InputError as exc:
        raise InputError(f"{args.file}: {exc}") from None
    effects = two_level_effects(z, y, names) if is_two_level(z) else None
    return surface, effects


def _analyze(args) -> int:
    import json

    from warpdem.doe.rsm import frame_records
    from warpdem.doe.text import format_anova, format_coefficients, format_effects, format_fit_statistics

    surface, effects = _load(args)
    plots = _write_plots(args.plots, surface, effects) if args.plots else []
    if args.json:
        obj = {"file": str(args.file), "coded_input": bool(args.coded), **surface.to_dict()}
        obj["effects"] = frame_records(effects) if effects is not None else None
        obj["plots"] = [str(p) for p in plots]
        print(json.dumps(obj, indent=2, allow_nan=False))
        return 0
    blocks = [f"{args.file}: {len(surface.y)} runs, factors {', '.join(surface.names)}"]
    if plots:
        blocks.append("\n".join(f"wrote {p}" for p in plots))
    if effects is not None:
        blocks.append(format_effects(effects))
    blocks += [format_anova(surface), format_fit_statistics(surface), format_coefficients(surface)]
    blocks += [f"note: {n}" for n in surface.notes]
    print("\n\n".join(blocks))
    return 0


def _write_plots(folder, surface, effects) -> list:
    import itertools
    from pathlib import Path

    from warpdem.doe.plots import plot_half_normal, plot_pareto, plot_response_surface

    folder = Path(folder)
    written = []
    if effects is not None:
        written.append(plot_half_normal(effects, folder / "half_normal.png"))
        written.append(plot_pareto(effects, folder / "pareto.png"))
    if effects is None and len(surface.names) >= 2:
        # contour plots for the pairs of the (at most 4) factors with the largest linear coefficients
        linear = {
            n: abs(b)
            for n, t, b in zip(surface.term_names, surface.terms, surface.params, strict=True)
            if sum(t) == 1
        }
        top = sorted(linear, key=linear.get, reverse=True)[:4]
        for a, b in itertools.combinations([n for n in surface.names if n in top], 2):
            written.append(plot_response_surface(surface, folder / f"surface_{a}_{b}.png", x=a, y=b))
    return written


def _solve(args) -> int:
    import json

    import numpy as np

    from warpdem.doe.inverse import solve_target
    from warpdem.errors import InputError

    surface, _ = _load(args)
    reference = None
    if args.reference:
        reference = np.zeros(len(surface.factors))
        for item in args.reference.split(","):
            name, _, value = item.partition("=")
            name = name.strip()
            if name not in surface.names:
                raise InputError(f"--reference: {name!r} is not one of the factors {surface.names}")
            try:
                reference[surface.names.index(name)] = surface.factors[surface.names.index(name)].code(
                    float(value)
                )
            except ValueError:
                raise InputError(f"--reference: {item!r} is not allowed: write NAME=VALUE") from None
    if args.samples < 0 or args.show < 0:
        raise InputError("--samples and --show must be >= 0")
    try:
        sol = solve_target(surface, args.target, reference=reference, n_samples=args.samples, seed=args.seed)
    except InputError as exc:
        raise InputError(f"{args.file}, response {surface.response!r}: {exc}") from None
    if args.json:
        stats = surface.to_dict()
        obj = {
            "file": str(args.file),
            "response": surface.response,
            "model": surface.model,
            **sol.to_dict(max_samples=args.show),
            "factors": stats["factors"],
            "fit_statistics": stats["fit_statistics"],
            "equation_coded": stats["equation_coded"],
        }
        print(json.dumps(obj, indent=2, allow_nan=False))
        return 0
    chosen = sol.chosen()
    lines = [
        f"{args.file}: {surface.model} model of {surface.response} (R² {surface.fit_statistics()['r2']:.4f})",
        f"target {surface.response} = {sol.target:g}; reachable inside the design box: "
        f"[{sol.reachable[0]:.4g}, {sol.reachable[1]:.4g}]",
        f"chosen solution ({sol.rule}):",
    ]
    for f in surface.factors:
        lines.append(f"  {f.name} = {chosen[f.name]:.6g}   (coded {chosen[f.name + '_coded']:+.4f})")
    lines.append(f"  predicted {surface.response} = {chosen['predicted']:.6g}")
    lines.append(
        f"the solution is not unique: {len(sol.samples_coded)} points of the level set found; "
        f"{min(args.show, len(sol.samples_coded))} of them:"
    )
    table = sol.samples().iloc[: args.show]
    if len(table):
        lines.append(
            "  "
            + table[surface.names]
            .to_string(index=False, float_format=lambda v: f"{v:.6g}")
            .replace("\n", "\n  ")
        )
    print("\n".join(lines))
    return 0
