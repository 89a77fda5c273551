"""``warpdem measure``: measurements on a run's frames or on photos; ``measure angle`` lives here.

Other modules attach their own ``measure`` subcommands through :func:`get_measure_subparsers`, which
creates the ``measure`` group the first time and returns the same one afterwards.
"""

from __future__ import annotations

import argparse

_MEASURE_SUB = "_warpdem_measure_subparsers"
"""Attribute of the ``measure`` parser that holds its sub-subparsers action."""


def get_measure_subparsers(subparsers: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """The sub-subparsers of the ``measure`` command, created on first use (any module may call it)."""
    parser = subparsers.choices.get("measure")
    if parser is None:
        parser = subparsers.add_parser(
            "measure",
            help="measure a run's frames or photos (angle of repose, ...)",
            description="Measurements on a run's frames or on photos of a real test; they never run the "
            "engine.",
        )
        parser.set_defaults(func=lambda args: _print_help(parser))
        setattr(parser, _MEASURE_SUB, parser.add_subparsers(dest="measure_command", metavar="WHAT"))
    return getattr(parser, _MEASURE_SUB)


def _print_help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``warpdem measure angle``."""
    p = get_measure_subparsers(subparsers).add_parser(
        "angle",
        help="angle of repose from a run folder (frames.npz) or from photos",
        description="Angle of repose measured as the paper did: side silhouettes (rendered from the "
        "spheres of a run, or photos binarised with Otsu's threshold), the outer contour, a robust line "
        "per flank between two height fractions, angle = atan(slope); mean and sample sd over views.",
    )
    p.add_argument(
        "path",
        nargs="+",
        metavar="PATH",
        help="a run folder holding frames.npz, or one or more photos (png/jpg/tif; one per view)",
    )
    p.add_argument(
        "--views", type=int, default=3, help="rendered views, azimuths spread over 180 deg (default 3)"
    )
    p.add_argument("--frame", type=int, default=-1, help="frame index of a run (default -1: the last)")
    p.add_argument(
        "--all-spheres",
        action="store_true",
        help="measure every sphere of a run; by default only those connected to the ground (pieces "
        "carried up by a lifted cylinder or left on its rim are not part of the pile)",
    )
    p.add_argument(
        "--pixel-size",
        type=float,
        default=5e-4,
        metavar="M",
        help="pixel size of rendered views [m/px] (default 0.0005)",
    )
    p.add_argument(
        "--lo", type=float, default=0.2, help="lower height fraction of the fitted flank (default 0.2)"
    )
    p.add_argument(
        "--hi", type=float, default=0.8, help="upper height fraction of the fitted flank (default 0.8)"
    )
    p.add_argument(
        "--z-max",
        type=float,
        default=None,
        metavar="M",
        help="ignore spheres whose centre is above this height [m] (stuck in a lifted cylinder)",
    )
    p.add_argument(
        "--r-max",
        type=float,
        default=None,
        metavar="M",
        help="ignore spheres farther than this from the pile's centroid, horizontally [m]",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="grey level 0-255 that splits pile from background in photos (default: Otsu)",
    )
    p.add_argument(
        "--polarity",
        choices=("auto", "dark", "light"),
        default="auto",
        help="pile darker or lighter than the background in photos (default: auto)",
    )
    p.add_argument(
        "--flanks",
        choices=("auto", "both", "left", "right"),
        default="auto",
        help="flanks to fit (auto: both, less a wall or a flank cut by the border)",
    )
    p.add_argument(
        "--max-speed",
        type=float,
        default=0.05,
        metavar="M/S",
        help="refuse a run frame whose 90th-percentile body speed exceeds this [m/s] (the pile is still "
        "moving; default 0.05, negative: no check)",
    )
    p.add_argument(
        "--picture",
        metavar="OUT.png",
        default=None,
        help="write the silhouettes with the fitted lines and the angles",
    )
    p.add_argument("--json", action="store_true", help="print a JSON object instead of a summary")
    p.set_defaults(func=_angle)


def _angle(args: argparse.Namespace) -> int:
    import json
    import math
    from pathlib import Path

    import numpy as np

    from warpdem.errors import InputError
    from warpdem.measure import (
        ground_connected,
        load_frame,
        measure_angle_from_image,
        measure_angle_from_spheres,
        measure_angle_heightmap,
        write_picture,
    )

    paths = [Path(p) for p in args.path]
    heightmap, heightmap_error = None, None
    if len(paths) == 1 and paths[0].is_dir():
        frame = load_frame(paths[0], args.frame)
        if args.max_speed >= 0 and frame.body_speed is not None and frame.body_speed.size:
            moving = float(np.percentile(frame.body_speed, 90))
            if not moving <= args.max_speed:
                raise InputError(
                    f"{frame.path}: frame {frame.index} (t = {frame.time:.4g} s) is still moving: 90 % of "
                    f"bodies below {moving:.3g} m/s, expected <= {args.max_speed:g} m/s (--max-speed) "
                    "for a pile at rest"
                )
        opts = dict(lo=args.lo, hi=args.hi, z_max=args.z_max, r_max=args.r_max)
        sphere_pos, sphere_radius = frame.sphere_pos, frame.sphere_radius
        dropped = 0
        if not args.all_spheres:
            keep = ground_connected(sphere_pos, sphere_radius)
            dropped = int((~keep).sum())
            if keep.any():
                sphere_pos, sphere_radius = sphere_pos[keep], sphere_radius[keep]
        try:
            result = measure_angle_from_spheres(
                sphere_pos,
                sphere_radius,
                views=args.views,
                pixel_size=args.pixel_size,
                flanks=args.flanks,
                **opts,
            )
        except InputError as exc:
            raise InputError(f"{frame.path}, frame {frame.index}: {exc}") from exc
        try:  # a cross-check only: a slope in a box has no pile axis, so a failure is reported, not fatal
            heightmap = measure_angle_heightmap(sphere_pos, sphere_radius, **opts)
        except InputError as exc:
            heightmap_error = str(exc)
        source = {
            "kind": "run",
            "path": str(paths[0]),
            "frames": str(frame.path),
            "frame": frame.index,
            "frame_count": frame.frame_count,
            "time_s": frame.time if math.isfinite(frame.time) else None,
            "spheres": len(frame.sphere_radius),
            "spheres_not_connected_to_the_ground": dropped,
        }
    else:
        folders = [str(p) for p in paths if p.is_dir()]
        if folders:
            raise InputError(
                f"{', '.join(folders)}: a run folder must be given alone (expected one run folder "
                "or one or more image files)"
            )
        result = measure_angle_from_image(
            paths,
            threshold=args.threshold,
            polarity=args.polarity,
            lo=args.lo,
            hi=args.hi,
            flanks=args.flanks,
        )
        source = {"kind": "image", "paths": [str(p) for p in paths]}
    picture = str(write_picture(result, args.picture)) if args.picture else None

    if args.json:
        out = result.to_dict()
        out["source"] = source
        if heightmap is not None:
            out["heightmap"] = heightmap.to_dict()
        elif heightmap_error:
            out["heightmap"] = {"error": heightmap_error}
        out["picture"] = picture
        print(json.dumps(out, indent=1))
        return 0
    spread = f" +- {result.sd_deg:.2f} (sample sd over {result.sd_of})" if result.sd_of != "none" else ""
    where = source["path"] if source["kind"] == "run" else ", ".join(source["paths"])
    print(
        f"angle of repose: {result.angle_deg:.2f}{spread} deg  "
        f"[{result.method}, {len(result.views)} view(s), "
        f"fit {args.lo:g}-{args.hi:g} of the pile height]  {where}"
    )
    for k, v in enumerate(result.views):
        label = (
            f"azimuth {v.azimuth_deg:5.1f} deg" if v.azimuth_deg is not None else (v.source or f"image {k}")
        )
        flanks = ", ".join(f"{f.side} {f.angle_deg:.2f}" for f in v.flanks)
        dropped = "".join(f"; {side} dropped: {why}" for side, why in v.dropped.items())
        n = sum(f.n_points for f in v.flanks)
        print(f"  {label}: {v.angle_deg:.2f} deg ({flanks}; {n} points{dropped})")
    if heightmap is not None:
        print(
            f"height map check: {heightmap.angle_deg:.2f} +- {heightmap.sd_deg:.2f} deg "
            f"({len(heightmap.sectors)} sectors, pile height {heightmap.height * 1e3:.1f} mm)"
        )
    elif heightmap_error:
        print(f"height map check: not available ({heightmap_error})")
    if picture:
        print(f"picture: {picture}")
    return 0
