"""The names the procedures' shared stages and skeleton had here, kept for the code that imports
them from ``warpdem.procedures.settle``: settling and moving stages are in
:mod:`warpdem.procedures.stages`, the run skeleton in :mod:`warpdem.procedures.run`, packing in
:mod:`warpdem.packing`, records in :mod:`warpdem.io.records`."""

from __future__ import annotations

from warpdem.io.records import json_ready, write_json
from warpdem.io.records import run_environment as environment
from warpdem.packing import pack_box, pack_column
from warpdem.procedures.run import (
    RUNNER_KEYS,
    ProcedureResult,
    ProcedureRun,
    StageRecord,
    normalize_effects,
    procedure_runner,
    require_positive,
    split_runner_params,
)
from warpdem.procedures.stages import (
    SettleResult,
    SettleWarning,
    bed_height,
    move_wall_until,
    rest_energy_scale,
    settle,
)

__all__ = [
    "require_positive",
    "SettleWarning",
    "SettleResult",
    "StageRecord",
    "ProcedureResult",
    "ProcedureRun",
    "bed_height",
    "rest_energy_scale",
    "settle",
    "pack_column",
    "pack_box",
    "write_json",
    "json_ready",
    "environment",
    "normalize_effects",
    "split_runner_params",
    "procedure_runner",
    "move_wall_until",
    "RUNNER_KEYS",
]
