"""Report plots (PNG, matplotlib's Agg backend): line/point plots, several panels sharing an x
axis, and a parity plot of simulated against measured values. Half-normal, Pareto and
response-surface plots are :mod:`warpdem.doe.plots`; pile pictures and landing maps come from
:mod:`warpdem.measure`.

A series is a dict: ``x``, ``y``, optional ``yerr``, ``xerr``, ``label``, ``kind`` ("line",
"points" or "both"), ``style`` (a matplotlib format string such as ``"k--"``), ``marker``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from warpdem.doe.plots import _pyplot, _save  # one Agg set-up and PNG writer for all report plots

__all__ = ["line_plot", "panel_plot", "parity_plot"]


def _draw(ax, series: Sequence[dict]) -> None:
    for s in series:
        x, y = np.asarray(s["x"], dtype=float), np.asarray(s["y"], dtype=float)
        kind = s.get("kind", "line")
        label = s.get("label")
        if kind in ("points", "both"):
            ax.errorbar(
                x,
                y,
                yerr=s.get("yerr"),
                xerr=s.get("xerr"),
                fmt=s.get("marker", "o"),
                capsize=3,
                ms=5,
                label=label,
                color=s.get("color"),
                alpha=s.get("alpha", 1.0),
            )
            label = None
        if kind in ("line", "both"):
            kw = {"color": s["color"]} if s.get("color") else {}
            ax.plot(x, y, s.get("style", "-"), label=label, lw=s.get("lw", 1.5), **kw)


def line_plot(
    path,
    series: Sequence[dict],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    hlines: Sequence[tuple[float, str]] = (),
    figsize=(6.5, 4.2),
) -> Path:
    """One axes: the series, plus horizontal reference lines (value, label)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=figsize)
    _draw(ax, series)
    for value, label in hlines:
        ax.axhline(value, color="grey", ls=":", lw=1)
        ax.annotate(label, (ax.get_xlim()[0], value), textcoords="offset points", xytext=(4, 3), fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if any(s.get("label") for s in series):
        ax.legend(fontsize=8)
    return _save(fig, path)


def panel_plot(path, panels: Sequence[dict], *, xlabel: str, title: str = "") -> Path:
    """Panels side by side sharing the x axis; each panel: ``series``, ``ylabel``, ``title``."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, panel in zip(axes, panels, strict=True):
        _draw(ax, panel["series"])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(panel.get("ylabel", ""))
        if panel.get("title"):
            ax.set_title(panel["title"], fontsize=9)
        ax.grid(alpha=0.3)
        if any(s.get("label") for s in panel["series"]):
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def parity_plot(
    path,
    groups: Sequence[dict],
    *,
    xlabel: str = "measured",
    ylabel: str = "simulated",
    title: str = "",
    band_pct: float | None = 5.0,
) -> Path:
    """Simulated against measured: one marker set per group (``x``, ``y``, ``xerr``, ``yerr``,
    ``label``, ``marker``), the line y = x and a ±``band_pct`` % band."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 5.0))
    values = []
    for g in groups:
        x, y = np.asarray(g["x"], dtype=float), np.asarray(g["y"], dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        values += list(x[ok]) + list(y[ok])
        ax.errorbar(
            x,
            y,
            xerr=g.get("xerr"),
            yerr=g.get("yerr"),
            fmt=g.get("marker", "o"),
            capsize=3,
            label=g.get("label"),
            color=g.get("color"),
        )
    if values:
        lo, hi = min(values), max(values)
        pad = 0.08 * (hi - lo if hi > lo else 1.0)
        lo, hi = lo - pad, hi + pad
        xs = np.array([lo, hi])
        ax.plot(xs, xs, "k-", lw=1, label="y = x")
        if band_pct:
            ax.fill_between(
                xs,
                xs * (1 - band_pct / 100),
                xs * (1 + band_pct / 100),
                color="grey",
                alpha=0.15,
                label=f"±{band_pct:g} %",
            )
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
