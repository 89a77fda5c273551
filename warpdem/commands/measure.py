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
        "per flank between two height fractions, angle = atan(slope); mean and sample sd over views. "
        "A plate-drawing run (its result.json) is measured as that test does: the slope left in the box "
        "(--method box). The measurement refuses (exit 2, the reasons named) a flank that is a wall or "
        "follows the container, an image with no pile silhouette and views that disagree far beyond a "
        "pile's scatter (docs/measure.md).",
    )
    p.add_argument(
        "path",
        nargs="+",
        metavar="PATH",
        help="a run folder holding frames.npz, or one or more photos (png/jpg/tif; one per view)",
    )
    p.add_argument(
        "--method",
        choices=("auto", "silhouette", "box"),
        default="auto",
        help="silhouette: rendered side views about the pile's axis (photos: their silhouettes); box: the "
        "plate-drawing test's slope in the box (needs the run's result.json with its rig); auto "
        "(default): box for a plate-drawing run, silhouette otherwise",
    )
    p.add_argument(
        "--views", type=int, default=None, help="rendered views, azimuths spread over 180 deg (default 3)"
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
        default=None,
        metavar="M",
        help="pixel size of rendered views [m/px] (default 0.0005; with --method box the run's fidelity's)",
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
        default=None,
        help="flanks to fit (default auto: both, less a wall or a flank cut by the border)",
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


_SILHOUETTE_ONLY = ("views", "flanks", "z_max", "r_max", "all_spheres")
"""Options of the rendered silhouettes that the box method (one fixed side view) does not take."""


def _angle(args: argparse.Namespace) -> int:
    from pathlib import Path

    from warpdem.errors import InputError
    from warpdem.measure.runs import read_run_record

    paths = [Path(p) for p in args.path]
    if len(paths) == 1 and paths[0].is_dir():
        record = read_run_record(paths[0])
        method = args.method
        if method == "auto":
            method = "box" if record is not None and record.kind == "plate_draw" else "silhouette"
        if method == "box":
            given = [
                f"--{k.replace('_', '-')}" for k in _SILHOUETTE_ONLY if getattr(args, k) not in (None, False)
            ]
            if given:
                how = "a plate-drawing run is measured" if args.method == "auto" else "--method box measures"
                verb = "does" if len(given) == 1 else "do"
                raise InputError(
                    f"{paths[0]}: {', '.join(given)} {verb} not apply: {how} the way the test does (the "
                    "side view of the slope in the box); give --method silhouette to render views of it "
                    "anyway"
                )
            out = _box(args, paths[0], record)
        else:
            out = _run_silhouette(args, paths[0], record)
    else:
        folders = [str(p) for p in paths if p.is_dir()]
        if folders:
            raise InputError(
                f"{', '.join(folders)}: a run folder must be given alone (expected one run folder "
                "or one or more image files)"
            )
        if args.method == "box":
            raise InputError(
                f"{', '.join(map(str, paths))}: --method box measures a plate-drawing run folder, not photos"
            )
        out = _photos(args, paths)
    return _report(args, *out)


def _checked_frame(args, path):
    import numpy as np

    from warpdem.errors import InputError
    from warpdem.measure import load_frame

    frame = load_frame(path, args.frame)
    if args.max_speed >= 0 and frame.body_speed is not None and frame.body_speed.size:
        moving = float(np.percentile(frame.body_speed, 90))
        if not moving <= args.max_speed:
            raise InputError(
                f"{frame.path}: frame {frame.index} (t = {frame.time:.4g} s) is still moving: 90 % of "
                f"bodies below {moving:.3g} m/s, expected <= {args.max_speed:g} m/s (--max-speed) "
                "for a pile at rest"
            )
    return frame


def _source(path, frame, record, **extra) -> dict:
    import math

    return {
        "kind": "run",
        "path": str(path),
        "frames": str(frame.path),
        "frame": frame.index,
        "frame_count": frame.frame_count,
        "time_s": frame.time if math.isfinite(frame.time) else None,
        "spheres": len(frame.sphere_radius),
        "record": str(record.path) if record is not None else None,
        "procedure": record.kind if record is not None else None,
        **extra,
    }


def _run_silhouette(args, path, record):
    from warpdem.errors import InputError
    from warpdem.measure import ground_connected, measure_angle_from_spheres, measure_angle_heightmap
    from warpdem.measure.checks import check_angle

    frame = _checked_frame(args, path)
    opts = dict(lo=args.lo, hi=args.hi, z_max=args.z_max, r_max=args.r_max)
    sphere_pos, sphere_radius = frame.sphere_pos, frame.sphere_radius
    dropped = 0
    if not args.all_spheres:
        keep = ground_connected(sphere_pos, sphere_radius)
        dropped = int((~keep).sum())
        if keep.any():
            sphere_pos, sphere_radius = sphere_pos[keep], sphere_radius[keep]
    what = f"{frame.path}, frame {frame.index}"
    try:
        result = measure_angle_from_spheres(
            sphere_pos,
            sphere_radius,
            views=3 if args.views is None else args.views,
            pixel_size=5e-4 if args.pixel_size is None else args.pixel_size,
            flanks=args.flanks or "auto",
            **opts,
        )
    except InputError as exc:
        raise InputError(f"{what}: {exc}") from exc
    faces = ()
    if record is not None and record.kind == "plate_draw":
        from warpdem.measure.box import box_faces

        faces = box_faces(_record_rig(record))
    check_angle(result, what, faces=faces, sphere_diameter=2 * float(sphere_radius.max()))
    extra = {}
    try:  # a cross-check only: a slope in a box has no pile axis, so a failure is reported, not fatal
        extra["heightmap"] = measure_angle_heightmap(sphere_pos, sphere_radius, **opts).to_dict()
    except InputError as exc:
        extra["heightmap"] = {"error": str(exc)}
    source = _source(path, frame, record, spheres_not_connected_to_the_ground=dropped)
    return result, source, extra


def _record_rig(record) -> dict:
    from warpdem.errors import InputError

    rig = record.data.get("rig")
    if not isinstance(rig, dict):
        raise InputError(
            f"{record.path}: field 'rig' = {rig!r}: expected the box's dimensions (length, width)"
        )
    return rig


def _box(args, path, record):
    from warpdem.errors import InputError
    from warpdem.measure.box import box_faces, box_spheres, measure_box_slope
    from warpdem.measure.checks import check_angle

    if record is None:
        raise InputError(
            f"{path}: no result.json: --method box needs the plate-drawing run's record (its box, 'rig')"
        )
    rig = _record_rig(record)
    frame = _checked_frame(args, path)
    if frame.body_pos is None or frame.sphere_body is None:
        raise InputError(
            f"{frame.path}: body_pos or sphere_body is missing: the box method selects the "
            "pieces inside the box by their centres"
        )
    keep = box_spheres(frame.sphere_pos, frame.sphere_body, frame.body_pos, rig)
    pixel = args.pixel_size
    if pixel is None:
        pixel = (record.data.get("fidelity") or {}).get("pixel_size", 5e-4)
    what = f"{frame.path}, frame {frame.index}"
    pos, radii = frame.sphere_pos[keep], frame.sphere_radius[keep]
    try:
        slope = measure_box_slope(pos, radii, rig, pixel_size=float(pixel), lo=args.lo, hi=args.hi)
    except InputError as exc:
        raise InputError(f"{what}: {exc}") from exc
    result = slope["silhouette"]
    if result is None:  # `measure angle` reports the side silhouette: without one, no angle
        raise InputError(
            f"{what}: {slope['silhouette_error']} (the height map reads "
            f"{slope['heightmap_angle_deg']:.1f} deg, but the box method's angle is the side silhouette's)"
        )
    check_angle(result, what, faces=box_faces(rig), sphere_diameter=2 * float(radii.max()))
    extra = {
        "method": "box",
        "sd_deg": slope["heightmap_sd_deg"],
        "sd_of": "heightmap strips",
        "heightmap": {
            "angle_deg": slope["heightmap_angle_deg"],
            "sd_deg": slope["heightmap_sd_deg"],
            **slope["heightmap"],
        },
        "window": slope["window"],
    }
    source = _source(path, frame, record, spheres_in_box=int(keep.sum()))
    return result, source, extra


def _photos(args, paths):
    from warpdem.measure import measure_angle_from_image
    from warpdem.measure.checks import check_angle

    result = measure_angle_from_image(
        paths,
        threshold=args.threshold,
        polarity=args.polarity,
        lo=args.lo,
        hi=args.hi,
        flanks=args.flanks or "auto",
    )
    check_angle(result, ", ".join(map(str, paths)))
    return result, {"kind": "image", "paths": [str(p) for p in paths]}, {}


def _report(args, result, source, extra) -> int:
    import json

    from warpdem.measure import write_picture

    picture = str(write_picture(result, args.picture)) if args.picture else None
    out = result.to_dict()
    out.update(extra)
    out["source"] = source
    out["picture"] = picture
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    where = source["path"] if source["kind"] == "run" else ", ".join(source["paths"])
    if out["method"] == "box":
        hm = out["heightmap"]
        print(
            f"angle of repose: {result.angle_deg:.2f} deg  [box: the plate-drawing test's side view of the "
            f"slope in the box, fit {args.lo:g}-{args.hi:g} of its height above the cut at "
            f"{out['window']['silhouette_cut_height_m'] * 1e3:.1f} mm]  {where}"
        )
        print(
            f"height map check: {hm['angle_deg']:.2f} +- {hm['sd_deg']:.2f} deg "
            f"({len(hm['strips'])} strips across the box)"
        )
    else:
        spread = f" +- {result.sd_deg:.2f} (sample sd over {result.sd_of})" if result.sd_of != "none" else ""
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
    hm = extra.get("heightmap")
    if out["method"] != "box" and hm is not None:
        if "error" in hm:
            print(f"height map check: not available ({hm['error']})")
        else:
            print(
                f"height map check: {hm['angle_deg']:.2f} +- {hm['sd_deg']:.2f} deg "
                f"({hm['n_sectors']} sectors, pile height {hm['height'] * 1e3:.1f} mm)"
            )
    if picture:
        print(f"picture: {picture}")
    return 0
