"""A verification result row and the small helpers shared by the benchmark modules."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

__all__ = ["Check", "check"]


@dataclass
class Check:
    test: str
    """Benchmark name, e.g. "chung-ooi-1 glass"."""
    quantity: str
    """What is compared, with its unit."""
    value: float
    """warpdem's value."""
    reference: float
    """Theory (or the rigid-body limit, or the digitised reference curve)."""
    rel_error: float
    """|value - reference| / |reference| (or / the stated scale)."""
    tolerance: float
    """Largest rel_error that passes."""
    passed: bool
    source: str = ""
    """Where the reference comes from."""

    def to_dict(self) -> dict:
        return asdict(self)


def check(
    test: str,
    quantity: str,
    value: float,
    reference: float,
    tolerance: float,
    source: str = "",
    scale: float | None = None,
) -> Check:
    """A row; the error is relative to ``scale`` when given (for references near zero)."""
    denom = abs(scale) if scale is not None else abs(reference)
    err = abs(value - reference) / denom if denom > 0 else abs(value - reference)
    ok = bool(math.isfinite(err) and err <= tolerance)
    return Check(test, quantity, float(value), float(reference), float(err), float(tolerance), ok, source)
