"""``warpdem bench``: sphere-steps per second on standard scenes."""

from __future__ import annotations

import argparse
import json

from warpdem.commands.options import DEVICE_HELP, local_device


def register(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="throughput on a settled clump pile and on sphere piles of 1e3..1e5 spheres",
        description="Prints sphere-steps per second, steps per second, contacts per sphere, device and "
        "memory for (1) a settled pile of 500 stalk clumps in the paper's 120 mm cylinder and (2) "
        "close-packed sphere piles. --json prints an object with keys device, machine, spheres, steps, "
        "sphere_steps_per_s (the clump pile) and 'results', the list of every scene's figures.",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object instead of the table: device, machine, spheres, steps, "
        "sphere_steps_per_s (the clump pile), results (every scene), per_sphere_cost_ratio",
    )
    p.add_argument("--device", default="cpu", type=local_device, help=DEVICE_HELP)
    p.add_argument(
        "--sizes", default="1000,10000,100000", help="sphere-pile sizes (comma-separated; '' = none)"
    )
    p.add_argument("--clumps", type=int, default=500, help="clumps in the pile benchmark (0 = skip it)")
    p.add_argument("--settle", type=float, default=1.5, help="simulated settling time of the clump pile [s]")
    p.add_argument("--steps", type=int, default=2000, help="timed steps of the clump pile")
    p.add_argument(
        "--pile-settle",
        type=float,
        default=0.05,
        help="simulated settling time of each sphere pile before timing [s]",
    )
    p.add_argument("--budget", type=float, default=1.0e7, help="timed sphere-steps per sphere pile")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import warpdem.engine  # noqa: F401  (quiet Warp)
    from warpdem.bench import DT, machine, measure, sphere_pile_scene, stalk_pile_scene
    from warpdem.errors import InputError

    try:
        sizes = [int(float(s)) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        raise InputError(f"--sizes {args.sizes!r}: expected comma-separated integers") from None
    results = []
    if args.clumps > 0:
        scene = stalk_pile_scene(args.clumps)
        results.append(
            measure(
                scene,
                f"stalk pile ({args.clumps} clumps)",
                args.steps,
                settle_steps=int(args.settle / DT),
                device=args.device,
            )
        )
    for n in sizes:
        steps = max(50, int(args.budget / n))
        results.append(
            measure(
                sphere_pile_scene(n),
                f"sphere pile {n}",
                steps,
                settle_steps=int(args.pile_settle / DT),
                device=args.device,
            )
        )
    head = results[0]
    out = {
        "device": head.device,
        "machine": machine(),
        "spheres": head.spheres,
        "steps": head.steps,
        "sphere_steps_per_s": head.sphere_steps_per_s,
        "results": [r.to_dict() for r in results],
    }
    piles = [r for r in results if r.scene.startswith("sphere pile")]
    if len(piles) > 1:
        cost = [1.0 / r.sphere_steps_per_s for r in piles]
        out["per_sphere_cost_ratio"] = max(cost) / min(cost)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"device {head.device} | {out['machine'].get('cpu', '')} | {out['machine']['cpu_count']} cores")
    print(
        f"{'scene':<26} {'spheres':>8} {'steps':>7} {'M sph-steps/s':>14} {'steps/s':>9} {'cont/sph':>9} "
        f"{'rebuilds':>8} {'B/sphere':>9} {'peak RSS MB':>11}"
    )
    for r in results:
        print(
            f"{r.scene:<26} {r.spheres:>8} {r.steps:>7} {r.sphere_steps_per_s / 1e6:>14.3f} "
            f"{r.steps_per_s:>9.1f} {r.contacts_per_sphere:>9.2f} {r.rebuilds:>8} "
            f"{r.bytes_per_sphere:>9.0f} {r.peak_rss_bytes / 2**20:>11.0f}"
        )
    if "per_sphere_cost_ratio" in out:
        print(f"per-sphere cost, largest/smallest over the sphere piles: {out['per_sphere_cost_ratio']:.2f}x")
    return 0
