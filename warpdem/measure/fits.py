"""The robust straight-line fit every angle instrument of :mod:`warpdem.measure` uses.

A flank (silhouette edge, height-map profile, box slope) is one straight line plus outliers: sticks
poking out, a rounded top, a toe. :func:`robust_line` fits ``y = a + b t`` with a soft-L1 loss
(scipy ``least_squares``), started from the ordinary least-squares line, so a few far points pull
the line much less than they would a plain least-squares fit while the bulk behaves like one.
"""

from __future__ import annotations

import numpy as np

from warpdem.errors import InputError

__all__ = ["robust_line", "edge_line", "check_fractions", "MIN_FLANK_POINTS"]

MIN_FLANK_POINTS = 5
"""Fewest points (edge rows, grid cells) a flank fit accepts."""


def check_fractions(lo: float, hi: float) -> None:
    """The fitted part of a flank, as fractions of the pile height, must be an interval in [0, 1]."""
    if not 0 <= lo < hi <= 1:
        raise InputError(
            f"height fractions lo = {lo!r}, hi = {hi!r} are not allowed: expected 0 <= lo < hi <= 1"
        )


def robust_line(t: np.ndarray, y: np.ndarray, f_scale: float) -> tuple[float, float]:
    """Soft-L1 fit of ``y = a + b t``; returns ``(a, b)``.

    ``f_scale`` is the residual size [units of ``y``] where the loss turns from quadratic to linear:
    residuals well below it count as in least squares, those well above it with weight ~ 1/|r|."""
    from scipy.optimize import least_squares

    b0, a0 = np.polyfit(t, y, 1)
    sol = least_squares(lambda p: p[0] + p[1] * t - y, x0=[a0, b0], loss="soft_l1", f_scale=f_scale)
    return float(sol.x[0]), float(sol.x[1])


def edge_line(t: np.ndarray, x: np.ndarray) -> tuple[float, float, float]:
    """Robust fit of a silhouette edge ``x = a + b t`` [px]: returns ``(a, b, rms)``.

    The loss scale is the residuals' robust spread about the least-squares line (1.4826 x their
    median absolute deviation, at least 1 px); ``rms`` is the root-mean-square residual of the
    robust line over every point (outliers included)."""
    b0, a0 = np.polyfit(t, x, 1)
    res0 = x - (a0 + b0 * t)
    scale = max(1.0, 1.4826 * float(np.median(np.abs(res0 - np.median(res0)))))
    a, b = robust_line(t, x, scale)
    rms = float(np.sqrt(np.mean((x - (a + b * t)) ** 2)))
    return a, b, rms
