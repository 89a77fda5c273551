"""``warpdem measure uniformity RUN``: throwing uniformity of a run (the paper's Eqs. 5-6).

Its defaults are the settings the run records where it records them: ``result.json``'s
``measurement`` (the throwing machine's uniformity measurement, written by
:func:`warpdem.procedures.throwing.run_throwing` from the asset's ``WarpDemMeasurementAPI`` prim: its
points, placement, landed fraction, cells, point length or pieces per point, outlet, travel axis), so
the command measures such a run as the procedure did; each option given replaces its setting.
Without that record: three points of five cells by landed mass, the automatic length, outlet y = 0."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    """Attach ``uniformity`` to the ``measure`` command group."""
    from warpdem.commands.measure import get_measure_subparsers

    p = get_measure_subparsers(subparsers).add_parser(
        "uniformity",
        help="throwing uniformity Y of a run: 3 measuring points x 5 cells (paper Eqs. 5-6)",
        description=(
            "Find where each piece came to rest on the ground (RUN/frames.npz), lay three measuring "
            "points as wide as the spread, equally spaced along the travel (1 m long in the paper; by "
            "default long enough to hold ~40 pieces each, as the throwing procedure does), split each "
            "into 5 cells and report Y = (1 - s/m_bar) * 100 % per point (s: sample SD of the cell "
            "masses). Pieces still off the ground at the end are excluded and counted. A run whose "
            "result.json names another test (a pile, a plate drawing) is refused as not a throwing run "
            "(docs/measure.md). Defaults: the measurement's settings the run's result.json records "
            "(the throwing procedure's, from the machine asset), each option replacing its own."
        ),
    )
    p.add_argument("run", metavar="RUN", help="run folder holding frames.npz (or the .npz file itself)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--picture", metavar="OUT.png", help="write the landing map (mass per ground cell) here")
    p.add_argument(
        "--travel-axis",
        choices=("x", "y"),
        default=None,
        help="ground axis the machine travels along (default: as recorded, else x)",
    )
    p.add_argument(
        "--outlet",
        type=float,
        default=None,
        metavar="M",
        help="lateral coordinate of the outlet/centreline the throw distance is taken from [m] "
        "(default: as recorded, else 0)",
    )
    p.add_argument(
        "--centres",
        type=float,
        nargs="+",
        metavar="M",
        help="measuring-point centres along the travel [m] (default: as recorded, else 1/4, 1/2, 3/4 of "
        "the landed extent)",
    )
    p.add_argument(
        "--cells",
        type=int,
        default=None,
        metavar="N",
        help="cells across the spread in each point (default: as recorded, else the paper's 5)",
    )
    p.add_argument(
        "--point-length",
        type=_length,
        default=None,
        metavar="M",
        help="length of a point along the travel [m], or 'auto' (default: as recorded, else auto): long "
        "enough for ~40 pieces (as recorded), "
        "at least the paper's 1 m (the throwing procedure's rule; with the few pieces of a smoke run a "
        "1 m point holds a handful and Y measures counting noise); 1 = the paper's layout",
    )
    p.add_argument(
        "--spread",
        type=float,
        nargs=2,
        metavar=("LOW", "HIGH"),
        help="lateral bounds of the points [m] (default: the 2.5-97.5 %% mass quantiles of the landings)",
    )
    p.add_argument(
        "--height",
        type=float,
        metavar="M",
        help="a piece is on the ground while its centre is below this [m] (default 2x the largest radius)",
    )
    p.add_argument(
        "--speed",
        type=float,
        metavar="M/S",
        help="a piece on the ground is at rest below this speed [m/s] (default 0.05)",
    )
    p.set_defaults(func=_run)


def _length(text: str):
    if text == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: a length in m > 0, or 'auto'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: a length in m > 0, or 'auto'")
    return value


def recorded_measurement(run) -> dict | None:
    """The uniformity measurement's settings ``run``'s result.json records (``measurement``, with
    instrument "uniformity"), or None."""
    from warpdem.errors import InputError
    from warpdem.measure.runs import read_run_record

    rec = read_run_record(run)
    m = rec.data.get("measurement") if rec is not None else None
    if rec is not None and m is None:
        m = _scene_measurement(rec)
    if not isinstance(m, dict) or m.get("instrument") != "uniformity":
        return None
    keys = (
        "points",
        "placement",
        "landed_fraction",
        "cells",
        "point_length_m",
        "pieces_per_point",
        "outlet_m",
    )
    missing = [k for k in keys if k not in m]
    if missing:
        raise InputError(
            f'{rec.path}: "measurement" lacks {missing}: not a uniformity measurement warpdem wrote'
        )
    return m


def _scene_measurement(rec) -> dict | None:
    """The uniformity measurement of the scene a ``warpdem simulate`` run names (its run.json's
    ``scene`` and ``overrides``: a throwing machine simulated directly has no result.json), or
    None (another scene, or one that is gone)."""
    from pathlib import Path

    scene = rec.data.get("scene")
    if not isinstance(scene, str) or not Path(scene).is_file():
        return None
    from warpdem.usd import load_stage

    sets = [o.get("set") if isinstance(o, dict) else o for o in rec.data.get("overrides") or []]
    try:
        m = load_stage(scene, [o for o in sets if isinstance(o, str)]).measurement
    except Exception:  # noqa: BLE001 - an edited or foreign scene: measure with the defaults
        return None
    return m.to_dict() if m is not None and m.instrument == "uniformity" else None


def _options(args: argparse.Namespace, m: dict | None) -> dict:
    """uniformity_from_run's options: each given option, else the recorded setting (through
    :func:`~warpdem.measure.uniformity.measurement_options`, as the throwing procedure measures),
    else the default."""
    from warpdem.measure.uniformity import measurement_options

    if m is not None:
        options = measurement_options(m)
    else:
        options = {"travel_axis": "x", "outlet": 0.0, "point_length": "auto", "n_cells": 5}
    given = {
        "travel_axis": args.travel_axis,
        "outlet": args.outlet,
        "point_length": args.point_length,
        "n_cells": args.cells,
        "centres": args.centres or None,
        "spread": args.spread or None,
        "speed": args.speed,
    }
    options.update({k: v for k, v in given.items() if v is not None})
    return options


def _run(args: argparse.Namespace) -> int:
    import json

    from warpdem.measure.uniformity import landing_map, uniformity_from_run

    recorded = recorded_measurement(args.run)
    result = uniformity_from_run(args.run, height=args.height, **_options(args, recorded))
    picture = str(landing_map(result, args.picture)) if args.picture else None

    if args.json:
        out = result.to_dict()
        out["run"] = str(args.run)
        out["picture"] = picture
        out["settings"] = "recorded" if recorded is not None else "defaults"
        print(json.dumps(out, indent=2, allow_nan=False))
        return 0

    lateral = "y" if result.travel_axis == "x" else "x"
    lo, hi = result.spread
    print(f"throwing uniformity of {args.run} (travel along {result.travel_axis})")
    print(
        f"  {'point':>5}  {'centre [m]':>10}  {'Y [%]':>7}  {'random floor [%]':>16}  cell mass [kg] / pieces"
    )
    for k, (c, y) in enumerate(zip(result.point_centres, result.points, strict=True)):
        cells = "  ".join(
            f"{mk:.3g}/{nk}" for mk, nk in zip(result.cell_mass[k], result.cell_count[k], strict=True)
        )
        print(f"  {k + 1:>5}  {c:>10.3f}  {y:>7.2f}  {result.random_floor_pct[k]:>16.1f}  {cells}")
    print(f"  mean Y = {result.mean_pct:.2f} %")
    print(
        f"  spread {result.spread_width:.3f} m ({lateral} = {lo:.3f} .. {hi:.3f} m), "
        f"points {result.point_length:g} m long"
    )
    tp = result.throw_percentiles
    print(
        f"  throw distance from {lateral} = {result.outlet:g} m: median {tp['p50']:.3f} m, "
        f"p5 {tp['p5']:.3f} m, p95 {tp['p95']:.3f} m (mass-weighted)"
    )
    print(
        f"  {result.n_landed} of {result.n_total} pieces landed ({result.n_in_points} in the points); "
        f"{result.n_airborne} still off the ground excluded; "
        f"{result.n_moving} still moving, taken where they are"
    )
    print(f"  masses: {result.mass_source}")
    if recorded is not None:
        print(
            f"  settings: the run's measurement {recorded.get('path')} (recorded with the run, or its "
            "scene's), the options given replacing theirs"
        )
    if picture:
        print(f"  landing map: {picture}")
    return 0
