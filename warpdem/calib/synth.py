"""Synthetic measurements from a truth model (``calibration.md`` §5): baseline + hidden effect(s) +
noise, over the tests and conditions the truth file names; the truth stays in its own file (the
CSV says only that it is synthetic).

The truth is a model specification with a ``[synth]`` table::

    [synth]
    tests = ["cylinder_lift", "plate_draw"]
    moisture = [26.47, 32.01, 39.61, 46.79, 52.13]   # any condition column: a list of levels
    replicates = 3              # measured values per condition, each from its own simulation seed
    noise_sd = { angle_deg = 0.8 }   # measurement noise added to each value
    seed = 7                    # of the noise

    [synth.conditions.throwing]  # extra condition levels of one test only
    point = [1, 2, 3]

Each replicate is one simulation (seed ``base_seed + k``, so the truth's seeds should differ from
the model's) plus Gaussian noise; the values are written in the §2 format with a replicate index.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd

from warpdem.calib.measurements import write_measurements
from warpdem.calib.spec import Evaluator, ModelSpec, Point
from warpdem.errors import InputError

__all__ = ["synth"]


def synth(
    truth: ModelSpec,
    out: str | Path,
    *,
    cache=None,
    progress: bool = False,
    records: dict | None = None,
    strict: bool = False,
) -> dict:
    """Write synthetic measurements of ``truth`` to ``out``; returns a short summary (no truth).
    ``records``: a dict that receives the runs (key -> record), e.g. for a study's inventory.
    ``strict``: a failed run raises :class:`~warpdem.errors.RunsFailedError` instead of leaving its
    row out."""
    cfg = truth.extra.get("synth")
    name = truth._name()
    if not isinstance(cfg, dict):
        raise InputError(f"{name}: no [synth] table (tests, condition levels, replicates, noise_sd)")
    tests = cfg.get("tests", list(truth.tests))
    if not isinstance(tests, list) or not tests:
        raise InputError(f"{name}: [synth].tests = {tests!r} is not allowed: expected a list of test names")
    for t in tests:
        if t not in truth.tests:
            raise InputError(f"{name}: [synth].tests has {t!r}, not one of [tests.*]: {sorted(truth.tests)}")
    reps = cfg.get("replicates", 3)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 2:
        raise InputError(f"{name}: [synth].replicates = {reps!r} is not allowed: expected an integer >= 2")
    noise = cfg.get("noise_sd", {})
    if not isinstance(noise, dict) or any(not isinstance(v, (int, float)) or v < 0 for v in noise.values()):
        raise InputError(
            f"{name}: [synth].noise_sd = {noise!r} is not allowed: expected {{ response = sd >= 0 }}"
        )
    levels = {
        k: v
        for k, v in cfg.items()
        if k not in ("tests", "replicates", "noise_sd", "seed", "conditions") and isinstance(v, list)
    }
    if not levels:
        raise InputError(f"{name}: [synth] names no condition levels (e.g. moisture = [26.5, 32.0, ...])")
    for k, v in levels.items():
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise InputError(f"{name}: [synth].{k} = {v!r} is not allowed: expected a list of numbers")
    per_test = cfg.get("conditions", {})
    if not isinstance(per_test, dict) or any(
        t not in tests or not isinstance(v, dict) for t, v in per_test.items()
    ):
        raise InputError(
            f"{name}: [synth.conditions] = {per_test!r} is not allowed: expected "
            f"[synth.conditions.TEST] tables of extra condition levels for tests in {tests}"
        )
    conds = list(levels) + [k for v in per_test.values() for k in v if k not in levels]
    rows = []
    for test in tests:
        lv = levels | per_test.get(test, {})
        for combo in itertools.product(*lv.values()):
            for resp in truth.tests[test].responses:
                cond = {c: math.nan for c in conds} | dict(zip(lv, map(float, combo)))
                rows.append({"test": test} | cond | {"response": resp})
    summary = pd.DataFrame(rows).assign(n=1, mean=np.nan, sd=np.nan, u=np.nan)
    ev = Evaluator(_with_seeds(truth, reps), summary, cache=cache, progress=progress, strict=strict)
    values = ev.values([Point(truth.values())])[0]  # [C, replicates]: one simulation each
    if records is not None:
        records.update(ev.records)
    rng = np.random.default_rng(int(cfg.get("seed", 0)))
    out_rows = []
    for j, row in summary.iterrows():
        sd = float(noise.get(row["response"], 0.0))
        for k in range(reps):
            v = values[j, k]
            if math.isnan(v):
                continue
            out_rows.append(
                {c: row[c] for c in ("test", *conds, "response")}
                | {"value": v + rng.normal(0.0, sd), "replicate": k + 1}
            )
    comments = [
        "synthetic measurements made by `warpdem synth` from a truth model kept in a separate file",
        f"{len(tests)} test(s) x {len(summary) // len(tests)} condition(s) x {reps} replicates; "
        f"fidelity {truth.fidelity}",
        "units: "
        + "; ".join(f"{c} = {'%' if c == 'moisture' else '?'}" for c in conds)
        + "; angle_deg = deg",
    ]
    write_measurements(out, out_rows, conds, comments)
    return {
        "file": str(out),
        "rows": len(out_rows),
        "conditions": len(summary),
        "replicates": reps,
        "runs": ev.runs,
    }


def _with_seeds(spec: ModelSpec, seeds: int, base: int | None = None) -> ModelSpec:
    import copy

    out = copy.copy(spec)
    out.seeds = seeds
    if base is not None:
        out.base_seed = base
    return out
