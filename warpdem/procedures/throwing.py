"""The paper's throwing test (section 3.7) on the simplified machine ``throwing_machine.usda`` (a
packaged asset, :mod:`warpdem.assets`): feed the stalks at the paper's rate while the machine
travels, let them land, and measure the throwing uniformity Y (Eqs. 5-6,
:mod:`warpdem.measure.uniformity`) at three measuring points.

One run is :func:`warpdem.procedures.simulate.simulate` of the asset, what ``warpdem simulate``
does (fidelity preset, parameter overrides as ``--set`` on the stalk material and its pair prims),
then the landings read from its frames. The run folder
holds ``frames.npz``, ``run.json`` (the simulation), ``landing.png`` (the landing map) and
``result.json`` (the uniformity, the release schedule, the counts, the cost).

Measuring points: three, at 1/4, 1/2 and 3/4 of the landed extent along the travel (the central
95 % of the landed mass), as wide as the spread and split into 5 cells. The paper's points are
1 m long; with the few pieces of a smoke or quick run (200-500 instead of ~2500) a 1 m point holds
a handful of pieces, and Y measures counting noise (``random_floor_pct``). ``point_length="auto"``
(the default) therefore lengthens the points until each is expected to hold
:data:`PIECES_PER_POINT` pieces (at most the spacing of the points, at least 1 m): the same Y on a
longer strip, recorded in result.json. Give ``point_length=1.0`` for the paper's layout.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from warpdem.assets import asset_path
from warpdem.errors import InputError
from warpdem.measure.uniformity import PIECES_PER_POINT, auto_point_length

__all__ = ["run_throwing", "THROWING_ASSET", "PIECES_PER_POINT", "material_overrides"]

THROWING_ASSET = asset_path("throwing_machine.usda")
"""The machine, as installed with the package (regenerate with ``python -m warpdem.usd.assets
throwing-machine``)."""


_MAT = "/World/Materials"
_ATTR = {
    "density": (f"{_MAT}/CottonStalk", "physics:density"),
    "rolling_friction_stalk_stalk": (f"{_MAT}/Pairs/stalk_stalk", "warpdem:pair:rollingFriction"),
    "static_friction_stalk_stalk": (f"{_MAT}/Pairs/stalk_stalk", "warpdem:pair:staticFriction"),
    "restitution_stalk_stalk": (f"{_MAT}/Pairs/stalk_stalk", "warpdem:pair:restitution"),
    "rolling_friction_stalk_steel": (f"{_MAT}/Pairs/stalk_steel", "warpdem:pair:rollingFriction"),
    "static_friction_stalk_steel": (f"{_MAT}/Pairs/stalk_steel", "warpdem:pair:staticFriction"),
    "restitution_stalk_steel": (f"{_MAT}/Pairs/stalk_steel", "warpdem:pair:restitution"),
}


def material_overrides(params: dict | None) -> list[str]:
    """``--set`` overrides of the stalk's material and pair prims for the paper's factors
    (:func:`warpdem.procedures.stalks.resolve_parameters`: names or x0..x6 codes, Table 2's centre
    for the rest, checked and refused naming the field)."""
    from warpdem.procedures.stalks import resolve_parameters

    values = resolve_parameters(params)
    return [f"{prim}.{attr}={values[name]!r}" for name, (prim, attr) in _ATTR.items()]


def run_throwing(
    params: dict | None = None,
    fidelity: str = "smoke",
    seed: int = 0,
    out_dir: str | Path | None = None,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
    *,
    overrides=(),
    point_length: float | str = "auto",
    asset: str | Path | None = None,
) -> dict:
    """Run the throwing test once and measure its landing; returns result.json's content.

    ``params``: the paper's factors (see :func:`material_overrides`); ``fidelity``: a preset
    (``smoke``, ``quick``, ``paper``); ``seed``: the run seed (the factory's placement);
    ``out_dir``: the run folder (required: the frames are read back from it); ``overrides``: more
    ``PRIM.ATTR=VALUE`` strings (after the parameters, so they win); ``point_length``: [m] or
    ``"auto"`` (module doc); ``asset``: another machine stage. Raises InputError when no piece has
    landed or a measuring point holds none."""
    from warpdem.measure.uniformity import landing_map, landings_from_run, throwing_uniformity
    from warpdem.procedures.settle import write_json
    from warpdem.procedures.simulate import simulate
    from warpdem.usd import load_scene, load_stage
    from warpdem.usd.fidelity import plan_fidelity

    if out_dir is None:
        raise InputError("run_throwing: out_dir is required (the landing is read from the run's frames)")
    path = Path(asset) if asset is not None else THROWING_ASSET
    if not path.is_file():
        raise InputError(f"{path}: no such stage (python -m warpdem.usd.assets throwing-machine {path})")
    out = Path(out_dir)
    sets = material_overrides(params) + list(overrides)
    t0 = time.perf_counter()
    summary = simulate(
        path, sets, out=out, device=device, seed=seed, formats=("npz",), progress=progress, fidelity=fidelity
    )
    wall = time.perf_counter() - t0
    # the release schedule (the same placement as the run: same stage, overrides and seed)
    plan = plan_fidelity(load_stage(path, sets), fidelity)
    loaded = load_scene(path, plan.overrides + sets, seed=seed)
    desc = loaded.description
    flight = next((m for m in desc.mesh_walls if m.name == "Flight"), None)
    outlet = float(flight.points[:, 1].max() + flight.position[1]) if flight is not None else 0.0

    land = landings_from_run(out)
    ok = land.landed
    if not ok.any():
        raise InputError(f"{out}: none of the {ok.size} pieces landed by the end of the run")
    xy, m = land.position[ok], land.mass[ok]
    lo, hi = np.quantile(xy[:, 0], [0.025, 0.975])
    centres = lo + (hi - lo) * np.arange(1, 4) / 4
    if point_length == "auto":
        length = auto_point_length(xy[:, 0])
    else:
        length = float(point_length)
    res = throwing_uniformity(
        xy,
        m,
        centres=centres,
        point_length=length,
        outlet=outlet,
        n_airborne=land.n_airborne,
        n_moving=land.n_moving,
        mass_source=land.mass_source,
    )
    picture = landing_map(res, out / "landing.png")
    record = {
        "test": "throwing",
        "fidelity": fidelity,
        "seed": seed,
        "params": params or {},
        "overrides": sets,
        "uniformity_pct": [float(y) for y in res.points],
        "mean_uniformity_pct": float(res.mean_pct),
        "point_length_m": length,
        "point_length_rule": "auto" if point_length == "auto" else "given",
        "uniformity": res.to_dict(),
        "release": [r.to_dict() for r in loaded.releases],
        "bodies": summary["bodies"],
        "landed": int(ok.sum()),
        "simulated_time_s": summary["simulated_time"],
        "steps": summary["steps"],
        "dt": summary["dt"],
        "wall_time_s": wall,
        "picture": str(picture),
        "run": str(out / "run.json"),
    }
    write_json(out / "result.json", record)
    return record
