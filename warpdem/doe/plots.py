"""Design-Expert style plots written as PNG files: half-normal plot and Pareto chart of effects,
response surface / contour plot of two factors with the others held fixed.

matplotlib (Agg backend) is imported inside each function so that importing warpdem.doe stays light.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from warpdem.doe.rsm import ResponseSurface
from warpdem.errors import InputError

__all__ = ["plot_half_normal", "plot_pareto", "plot_response_surface"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from warpdem.io.records import save_figure

    save_figure(fig, path, dpi=120, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def plot_half_normal(effects: pd.DataFrame, path, *, title: str = "Half-normal plot of effects") -> Path:
    """|effect| against half-normal quantiles Φ⁻¹(0.5 + 0.5·(i − 0.5)/m); the large effects leave the
    line through the small ones. ``effects``: :func:`~warpdem.doe.effects.two_level_effects` output."""
    plt = _pyplot()
    e = effects[["factor", "effect"]].copy()
    e["abs"] = e["effect"].abs()
    e = e.sort_values("abs").reset_index(drop=True)
    m = len(e)
    q = stats.norm.ppf(0.5 + 0.5 * (np.arange(1, m + 1) - 0.5) / m)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    colours = ["tab:orange" if v > 0 else "tab:blue" for v in e["effect"]]
    ax.scatter(e["abs"], q, c=colours, zorder=3)
    for xv, yv, name in zip(e["abs"], q, e["factor"], strict=True):
        ax.annotate(str(name), (xv, yv), textcoords="offset points", xytext=(4, 2), fontsize=8)
    half = max(1, m // 2)  # line through the origin fitted to the smaller half of the effects
    slope = (
        float(np.sum(q[:half] * e["abs"][:half]) / np.sum(e["abs"][:half] ** 2))
        if e["abs"][:half].any()
        else 0
    )
    if slope > 0:
        xs = np.array([0.0, e["abs"].max()])
        ax.plot(xs, slope * xs, color="grey", lw=1)
    ax.set_xlabel("|effect|")
    ax.set_ylabel("half-normal quantile")
    ax.set_title(title + " (orange: positive, blue: negative)", fontsize=9)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_pareto(effects: pd.DataFrame, path, *, alpha: float = 0.05, title: str = "Pareto chart") -> Path:
    """Bars of |t| (of |effect| when the design has no error df) with the t-value limit and the
    Bonferroni limit at level ``alpha`` (Stat-Ease's Pareto chart)."""
    plt = _pyplot()
    df_resid = int(effects.attrs.get("df_resid", 0))
    use_t = df_resid > 0 and effects["t"].notna().all()
    value = effects["t"].abs() if use_t else effects["effect"].abs()
    order = np.argsort(-value.to_numpy())
    fig, ax = plt.subplots(figsize=(6, 4))
    colours = ["tab:orange" if v > 0 else "tab:blue" for v in effects["effect"].to_numpy()[order]]
    ax.bar(effects["factor"].to_numpy()[order].astype(str), value.to_numpy()[order], color=colours)
    if use_t:
        m = len(effects)
        t_lim = stats.t.ppf(1 - alpha / 2, df_resid)
        b_lim = stats.t.ppf(1 - alpha / (2 * m), df_resid)
        ax.axhline(t_lim, color="k", lw=1, ls="--", label=f"t limit {t_lim:.3g}")
        ax.axhline(b_lim, color="r", lw=1, ls=":", label=f"Bonferroni limit {b_lim:.3g}")
        ax.legend(fontsize=8)
    ax.set_ylabel("|t|" if use_t else "|effect|")
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_response_surface(
    surface: ResponseSurface,
    path,
    *,
    x: str | None = None,
    y: str | None = None,
    hold: Mapping[str, float] | None = None,
    kind: str = "contour",
    n: int = 41,
) -> Path:
    """Predicted response over two factors (``x``, ``y``; default the first two) in actual units,
    the other factors held at ``hold`` (actual values) or at their centre. ``kind``: "contour" or
    "surface" (3-D)."""
    plt = _pyplot()
    names = surface.names
    if len(names) < 2:
        raise InputError("plot_response_surface needs a surface of at least two factors")
    x = x or names[0]
    y = y or (names[1] if names[1] != x else names[0])
    for name in (x, y, *(hold or {})):
        if name not in names:
            raise InputError(f"plot_response_surface: factor {name!r} is not one of {names}")
    if x == y:
        raise InputError(f"plot_response_surface: x and y are both {x!r}")
    if kind not in ("contour", "surface"):
        raise InputError(f"plot_response_surface: kind = {kind!r} is not allowed: 'contour' or 'surface'")
    ix, iy = names.index(x), names.index(y)
    fx, fy = surface.factors[ix], surface.factors[iy]
    g = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(g, g)
    z = np.zeros((gx.size, len(names)))
    for name, value in (hold or {}).items():
        z[:, names.index(name)] = surface.factors[names.index(name)].code(value)
    z[:, ix], z[:, iy] = gx.ravel(), gy.ravel()
    pred = surface.predict(z).reshape(gx.shape)
    ax_x, ax_y = fx.decode(gx), fy.decode(gy)
    held = [f"{f.name} = {f.decode(z[0, j]):.4g}" for j, f in enumerate(surface.factors) if j not in (ix, iy)]
    if kind == "contour":
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        cs = ax.contourf(ax_x, ax_y, pred, levels=15, cmap="viridis")
        ax.contour(ax_x, ax_y, pred, levels=15, colors="k", linewidths=0.4)
        fig.colorbar(cs, ax=ax, label=surface.response)
    else:
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
        ax.plot_surface(ax_x, ax_y, pred, cmap="viridis")
        ax.set_zlabel(surface.response)
    ax.set_xlabel(f"{fx.name} [{fx.units}]" if fx.units else fx.name)
    ax.set_ylabel(f"{fy.name} [{fy.units}]" if fy.units else fy.name)
    ax.set_title(", ".join(held) if held else surface.response, fontsize=9)
    return _save(fig, path)
