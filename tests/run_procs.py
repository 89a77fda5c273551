"""Small procedures for tests/test_run.py: they log their calls to a file, sleep, write files and
fail, crash or get interrupted on purpose. Signature: f(params, fidelity, seed, out_dir, device)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from warpdem.errors import SimulationError


def _log_call(params: dict, seed: int) -> None:
    if params.get("log"):
        with open(params["log"], "a") as f:  # one short append per call: safe across processes
            f.write(f"{seed}\n")


def calls(log: Path) -> list[int]:
    """Seeds of the calls logged so far."""
    log = Path(log)
    return [int(s) for s in log.read_text().split()] if log.exists() else []


def compute(params, fidelity, seed, out_dir, device):
    """A deterministic function of the seed and the parameters, with a file."""
    _log_call(params, seed)
    time.sleep(params.get("sleep", 0.0))
    value = float(np.random.default_rng(seed).normal()) * params.get("scale", 1.0) + params.get("offset", 0.0)
    (out_dir / "value.txt").write_text(repr(value))
    (out_dir / "sub").mkdir()
    (out_dir / "sub" / "array.npy").write_bytes(np.arange(3).tobytes())
    return {
        "value": value,
        "seed": seed,
        "fidelity": fidelity,
        "device": device,
        "nested": {"twice": 2 * value},
    }


def flaky(params, fidelity, seed, out_dir, device):
    """Writes a partial file, then blows up like a simulation for the seeds in ``fail_seeds``."""
    _log_call(params, seed)
    (out_dir / "partial.txt").write_text("half")
    if seed in params.get("fail_seeds", []):
        raise SimulationError("NaN in body velocity", step=12, time=0.0012, body=3)
    return {"value": float(seed)}


def interrupt(params, fidelity, seed, out_dir, device):
    """Raises KeyboardInterrupt (as Ctrl-C would) at seed ``stop_at`` while ``stop_flag`` exists."""
    _log_call(params, seed)
    (out_dir / "started.txt").write_text("yes")
    if seed == params["stop_at"] and Path(params["stop_flag"]).exists():
        raise KeyboardInterrupt
    return {"value": float(seed)}


def crash(params, fidelity, seed, out_dir, device):
    """Kills its own process (as a segfault would) for the seeds in ``crash_seeds``."""
    _log_call(params, seed)
    time.sleep(params.get("sleep", 0.0))
    if seed in params.get("crash_seeds", []):
        os._exit(3)
    return {"value": float(seed)}


def not_a_dict(params, fidelity, seed, out_dir, device):
    """Returns something the runner cannot store."""
    return [1, 2, 3]


def warn(params, fidelity, seed, out_dir, device):
    """Warns (as a time-step check does) and returns a value."""
    import warnings

    warnings.warn(f"time step warning of seed {seed}", UserWarning, stacklevel=1)
    return {"value": float(seed)}
