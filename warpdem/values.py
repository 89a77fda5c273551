"""Checked values of scene fields: finite numbers, positive quantities, 3-vectors, unit vectors
and quaternions. Each raises :class:`~warpdem.errors.SceneError` naming the field, the value and
what is allowed."""

from __future__ import annotations

import math

import numpy as np

from warpdem.errors import SceneError

__all__ = ["finite", "positive", "vec3", "unit_vector", "quaternion", "require_positive"]


def finite(name: str, value, allowed: str = "a finite number") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, allowed) from None
    if not math.isfinite(v):
        raise SceneError(name, value, allowed)
    return v


def positive(name: str, value, unit: str, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, f"must be a number > 0 {unit}") from None
    if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
        allowed = f"must be > 0 {unit}" + (" (inf means rigid)" if allow_inf else " and finite")
        raise SceneError(name, value, allowed)
    return v


def vec3(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise SceneError(name, value, "must be 3 finite numbers")
    return a


def unit_vector(name: str, value) -> np.ndarray:
    a = vec3(name, value)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise SceneError(name, value, "must be a non-zero vector")
    return a / n


def quaternion(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise SceneError(name, value, "must be a non-zero quaternion (x, y, z, w)")
    return a / np.linalg.norm(a)


def require_positive(owner, names, allowed: str = "must be a finite number > 0 (SI units)") -> None:
    """Raise :class:`SceneError` naming ``Owner.field`` for the first of ``names`` that is not a
    finite number > 0 (booleans are refused)."""
    for k in names:
        v = getattr(owner, k)
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise SceneError(f"{type(owner).__name__}.{k}", v, allowed)
