"""``warpdem simulate SCENE.usda``: load a USD scene, run it, write frames and a summary.

The Python API is :func:`warpdem.procedures.simulate.simulate` (this command is a thin wrapper;
the name is importable from here too). Outputs in ``--out``: ``frames.npz``, ``frames.usdc``,
``vtk/particles.pvd`` and ``run.json`` (:mod:`warpdem.procedures.simulate` says what they hold).
"""

from __future__ import annotations

import argparse
import json
import sys

from warpdem.commands.options import DEVICE_HELP, local_device

__all__ = ["register"]

FORMATS = ("npz", "usd", "vtk")
"""Frame formats (:data:`warpdem.procedures.simulate.FORMATS`; restated so that ``--help`` imports
no engine)."""


def __getattr__(name: str):
    if name == "simulate":  # the Python API lives in the procedures layer
        from warpdem.procedures.simulate import simulate

        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run a USD scene (assets/*.usda) and write its frames (npz, USD, VTK) and run.json",
        description="Loads SCENE (a USD stage with warpdem's schema: materials, clump templates, walls, "
        "motions, factories, solver settings), runs it to its end time (or through its procedure: fill, "
        "settle until at rest, start the motions that wait for rest, run on; a test rig, such as "
        "assets/cylinder_lift.usda, through its stage list and measurement, as the procedures run it: "
        "run.json's 'procedure' holds the angle), and writes frames.npz, "
        "frames.usdc, vtk/particles.pvd and run.json into --out. --set PRIM.ATTR=VALUE overrides any "
        "attribute before loading (PRIM: a prim name or path; ATTR: the attribute's name or its last "
        "part), e.g. --set Factory.count=50 --set PhysicsScene.endTime=0.2 "
        "--set stalk_steel.staticFriction=0.4 "
        "--set lift.velocity=0,0,0.1 --set fill.cap=1. --json prints run.json.",
    )
    p.add_argument("scene", help="USD stage (.usda/.usdc/.usd)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="PRIM.ATTR=VALUE",
        help="override (repeatable)",
    )
    p.add_argument("--out", default=None, help="output folder (default: runs/<scene name>)")
    p.add_argument(
        "--fidelity",
        choices=("smoke", "quick", "paper"),
        default=None,
        help="a preset of warpdem.fidelity: caps the particles' shear modulus (smoke 3e6 Pa, "
        "quick 1e7 Pa, paper 0.69 GPa) and, at smoke, the pieces: a plain scene's factories at most 200 "
        "each, a rig's fill set to 200 (500 on the plate-drawing rig); prints what it "
        "changes and records it in run.json; --set wins over it (default: the stage as written)",
    )
    p.add_argument("--device", default="cpu", type=local_device, help=DEVICE_HELP)
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the scene's warpdem:seed)")
    p.add_argument("--formats", default=",".join(FORMATS), help="frame formats to write: npz,usd,vtk")
    p.add_argument("--json", action="store_true", help="print run.json instead of a human summary")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from warpdem.procedures.simulate import simulate

    def say(line: str) -> None:
        print(line, file=sys.stderr if args.json else sys.stdout, flush=True)

    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    summary = simulate(
        args.scene,
        args.overrides,
        out=args.out,
        device=args.device,
        seed=args.seed,
        formats=formats,
        progress=say,
        fidelity=args.fidelity,
    )
    if args.json:
        print(json.dumps(summary, indent=1, default=str))
        return 0
    if summary.get("procedure") is not None:  # a test rig: its measurement
        rec = summary["procedure"]
        error = rec.get("measurement_error")
        if error:
            print(f"not measured: {error}")
        elif "angle_deg" in rec:
            print(f"angle of repose {rec['angle_deg']:.2f} deg (result.json)")
        else:  # a free-flight rig (the drop and throw tests)
            from warpdem.procedures.rig_flight_measure import response_line

            print(response_line(rec))
    print(
        f"done: {summary['steps']} steps, {summary['simulated_time']:.4g} s simulated in "
        f"{summary['wall_time_s']['run']:.1f} s "
        f"({summary['sphere_steps_per_s'] / 1e6:.2f} M sphere-steps/s); "
        f"final kinetic energy {summary['final_kinetic_energy']:.3g} J"
    )
    for note in summary["notes"]:
        print(f"note: {note}")
    for k, v in summary["outputs"].items():
        print(f"{k:>4}: {v}")
    return 0
