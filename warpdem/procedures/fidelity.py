"""The replicates of a test procedure at a fidelity preset (:func:`run_replicates`); the presets
themselves are :mod:`warpdem.fidelity`'s."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from warpdem.errors import SceneError
from warpdem.fidelity import Fidelity, get_fidelity
from warpdem.io.records import write_json

__all__ = ["ReplicateSummary", "run_replicates"]


@dataclass
class ReplicateSummary:
    """The replicates of one test: their angles, mean and sample spread."""

    angle_deg: float
    """Mean silhouette angle over the replicates [deg]."""
    sd_deg: float
    """Sample standard deviation over the replicates [deg] (0 for one replicate)."""
    angles_deg: list[float]
    """Silhouette angle of each replicate [deg]."""
    seeds: list[int]
    """Seed of each replicate."""
    results: list = field(default_factory=list, repr=False)
    """The procedure's result object of each replicate."""

    def to_dict(self) -> dict:
        return {
            "angle_deg": self.angle_deg,
            "sd_deg": self.sd_deg,
            "sd_of": "replicates" if len(self.angles_deg) > 1 else "none",
            "angles_deg": self.angles_deg,
            "seeds": self.seeds,
            "replicates": [r.to_dict() for r in self.results],
        }


def run_replicates(
    procedure: Callable,
    *,
    fidelity: str | Fidelity = "quick",
    seed: int = 0,
    out_dir: str | Path | None = None,
    replicates: int | None = None,
    **kwargs,
) -> ReplicateSummary:
    """Run ``procedure`` (e.g. :func:`~warpdem.procedures.run_cylinder_lift`) once per replicate of
    the fidelity (or ``replicates`` times), seeds ``seed, seed + 1, ...``, each in ``out_dir/repK``;
    writes ``out_dir/summary.json``. A sequential loop: the study layer runs replicates in parallel."""
    fid = get_fidelity(fidelity)
    n = fid.replicates if replicates is None else int(replicates)
    if n < 1:
        raise SceneError("replicates", replicates, "must be >= 1")
    results = []
    for k in range(n):
        rep_dir = None if out_dir is None else Path(out_dir) / f"rep{k}"
        results.append(procedure(fidelity=fid, seed=seed + k, out_dir=rep_dir, **kwargs))
    angles = [float(r.angle_deg) for r in results]
    summary = ReplicateSummary(
        angle_deg=float(np.mean(angles)),
        sd_deg=float(np.std(angles, ddof=1)) if n > 1 else 0.0,
        angles_deg=angles,
        seeds=[seed + k for k in range(n)],
        results=results,
    )
    if out_dir is not None:
        write_json(Path(out_dir) / "summary.json", summary.to_dict())
    return summary
