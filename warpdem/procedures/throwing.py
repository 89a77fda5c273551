"""The paper's throwing test (section 3.7) on the simplified machine ``throwing_machine.usda`` (a
packaged asset, :mod:`warpdem.assets`): feed the stalks at the paper's rate while the machine
travels, let them land, and measure the throwing uniformity Y (Eqs. 5-6,
:mod:`warpdem.measure.uniformity`) at three measuring points.

One run is :func:`warpdem.procedures.simulate.simulate` of the asset, what ``warpdem simulate``
does (fidelity preset, parameter overrides as ``--set`` on the stalk material and its pair prims),
then the landings read from its frames. The run folder
holds ``frames.npz``, ``run.json`` (the simulation), ``landing.png`` (the landing map) and
``result.json`` (the uniformity, the release schedule, the counts, the cost).

The measurement is the asset's (``/World/MeasuringStrips``: ``WarpDemMeasurementAPI``, instrument
``uniformity``, read into :class:`warpdem.usd.uniformity_rig.UniformityMeasurement`; its settings are
recorded in result.json under ``measurement``). The packaged machine's: three measuring points, at
1/4, 1/2 and 3/4 of the landed extent along the travel (the central 95 % of the landed pieces), as
wide as the spread and split into 5 cells, the throw distance from the auger flight's far end. The
paper's points are 1 m long; with the few pieces of a smoke or quick run (200-500 instead of ~2500)
a 1 m point holds a handful of pieces, and Y measures counting noise (``random_floor_pct``). Its
``pointLength = 0`` (automatic) therefore lengthens the points until each is expected to hold
``piecesPerPoint`` (:data:`PIECES_PER_POINT`) pieces (at most the spacing of the points, at least
1 m): the same Y on a longer strip, recorded in result.json. Set ``pointLength = 1`` in the asset
(``--set MeasuringStrips.pointLength=1``) or give ``point_length=1.0`` for the paper's layout.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from warpdem.assets import asset_path
from warpdem.errors import InputError
from warpdem.measure.uniformity import PIECES_PER_POINT

__all__ = [
    "run_throwing",
    "applied_measurement",
    "measure_throwing",
    "THROWING_ASSET",
    "PIECES_PER_POINT",
    "material_overrides",
]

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


def measure_throwing(out, meas, point_length: float | str | None = None):
    """The asset's uniformity measurement ``meas`` (a
    :class:`~warpdem.usd.uniformity_rig.UniformityMeasurement`) of the run folder ``out``: returns
    ``(result, rule)``, ``rule`` "auto" or "given" (the point length, ``result.point_length``, set
    automatically or given). ``point_length``: None (the measurement's), ``"auto"`` or [m]. It is
    :func:`~warpdem.measure.uniformity.uniformity_from_run` with the measurement's settings
    (:func:`~warpdem.measure.uniformity.measurement_options`), what ``warpdem measure uniformity``
    does with the settings a run records. Raises InputError when no piece has landed or a measuring
    point holds none."""
    from warpdem.measure.uniformity import measurement_options, uniformity_from_run

    options = measurement_options(meas.to_dict())
    if point_length is not None:
        options["point_length"] = "auto" if point_length == "auto" else float(point_length)
    rule = "auto" if options["point_length"] == "auto" else "given"
    return uniformity_from_run(out, **options), rule


def applied_measurement(meas, length: float, rule: str) -> dict:
    """The measurement's settings as the run applied them (what result.json records, and what
    ``warpdem measure uniformity`` reads back to measure the run again the same way): the asset's,
    with a point length given to :func:`run_throwing` (``rule`` "given", [m]) or ``"auto"`` (``rule``
    "auto") in place of its own."""
    out = meas.to_dict()
    out["point_length_m"] = float(length) if rule == "given" else "auto"
    return out


def _measurement(path: Path, desc):
    m = desc.measurement
    if m is None or m.instrument != "uniformity":
        what = "none" if m is None else f"{m.instrument} at {m.path}"
        raise InputError(
            f"{path}: a throwing machine needs a uniformity measurement (a prim with WarpDemMeasurementAPI "
            f'and warpdem:measure:instrument = "uniformity", docs/rigs.md); found {what}'
        )
    return m


def run_throwing(
    params: dict | None = None,
    fidelity: str = "smoke",
    seed: int = 0,
    out_dir: str | Path | None = None,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
    *,
    overrides=(),
    point_length: float | str | None = None,
    asset: str | Path | None = None,
) -> dict:
    """Run the throwing test once and measure its landing; returns result.json's content.

    ``params``: the paper's factors (see :func:`material_overrides`); ``fidelity``: a preset
    (``smoke``, ``quick``, ``paper``); ``seed``: the run seed (the factory's placement);
    ``out_dir``: the run folder (required: the frames are read back from it); ``overrides``: more
    ``PRIM.ATTR=VALUE`` strings (after the parameters, so they win; the measurement's too, e.g.
    ``MeasuringStrips.cells=4``); ``point_length``: None (the asset's measurement says), [m] or
    ``"auto"`` (module doc); ``asset``: another machine stage (with a uniformity measurement).
    Raises InputError when no piece has landed or a measuring point holds none."""
    from warpdem.io.records import write_json
    from warpdem.measure.uniformity import landing_map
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
    _measurement(path, load_stage(path, sets))  # refused before the run
    t0 = time.perf_counter()
    summary = simulate(
        path, sets, out=out, device=device, seed=seed, formats=("npz",), progress=progress, fidelity=fidelity
    )
    wall = time.perf_counter() - t0
    # the release schedule (the same placement as the run: same stage, overrides and seed)
    plan = plan_fidelity(load_stage(path, sets), fidelity)
    loaded = load_scene(path, plan.overrides + sets, seed=seed)
    meas = _measurement(path, loaded.description)
    res, rule = measure_throwing(out, meas, point_length)
    length = res.point_length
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
        "point_length_rule": rule,
        "measurement": applied_measurement(meas, length, rule),
        "uniformity": res.to_dict(),
        "release": [r.to_dict() for r in loaded.releases],
        "bodies": summary["bodies"],
        "landed": res.n_landed,
        "simulated_time_s": summary["simulated_time"],
        "steps": summary["steps"],
        "dt": summary["dt"],
        "wall_time_s": wall,
        "picture": str(picture),
        "run": str(out / "run.json"),
    }
    write_json(out / "result.json", record)
    return record
