"""``warpdem verify``: the analytic contact benchmarks, warpdem value against theory."""

from __future__ import annotations

import argparse
import json

from warpdem.commands.options import DEVICE_HELP, local_device


def register(sub) -> None:
    p = sub.add_parser(
        "verify",
        help="run the Chung-Ooi contact benchmarks (tests 1-8) and the MFiX bounce/slide checks",
        description="Runs Chung & Ooi (2011) tests 1-8 and MFiX DEM02/DEM04 through the engine and prints "
        "test, quantity, warpdem value, reference value, relative error and pass/fail. Exit status 1 if any "
        "check fails. --json prints a list of objects with keys test, quantity, value, reference, rel_error, "
        "passed (plus tolerance, source).",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--tests", default="", help="comma-separated Chung-Ooi test numbers (default: all 1-8)")
    p.add_argument("--no-classic", action="store_true", help="skip the MFiX bounce and slide-to-roll checks")
    p.add_argument("--device", default="cpu", type=local_device, help=DEVICE_HELP)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import warpdem.engine as engine
    from warpdem.errors import InputError
    from warpdem.verify import run_all

    engine.set_default_device(args.device)
    try:
        tests = [int(t) for t in args.tests.split(",") if t.strip()] or None
    except ValueError:
        raise InputError(f"--tests {args.tests!r}: expected comma-separated numbers 1-8") from None
    if tests and any(t not in range(1, 9) for t in tests):
        raise InputError(f"--tests {args.tests!r}: Chung-Ooi tests are numbered 1-8")
    rows = run_all(tests, classic=not args.no_classic)
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=1))
    else:
        w = max(len(r.test) for r in rows)
        q = max(len(r.quantity) for r in rows)
        print(
            f"{'test':<{w}}  {'quantity':<{q}}  {'warpdem':>12}  {'reference':>12}  "
            f"{'rel.err':>9}  {'tol':>6}  result"
        )
        for r in rows:
            print(
                f"{r.test:<{w}}  {r.quantity:<{q}}  {r.value:>12.6g}  {r.reference:>12.6g}  "
                f"{r.rel_error:>9.2e}  {r.tolerance:>6.3g}  {'pass' if r.passed else 'FAIL'}"
            )
        n_fail = sum(not r.passed for r in rows)
        print(f"\n{len(rows) - n_fail}/{len(rows)} checks passed on device {engine.default_device()}")
    return 0 if all(r.passed for r in rows) else 1
