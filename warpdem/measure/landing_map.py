"""The landing map of a throwing run: landed mass per ground cell as a heat map, travel left to
right, with the measuring points, their cells and each point's uniformity Y drawn on it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warpdem.errors import InputError

if TYPE_CHECKING:
    from warpdem.measure.uniformity import UniformityResult

__all__ = ["landing_map"]


def landing_map(
    result: UniformityResult, path, *, bin_size: float | None = None, title: str | None = None
) -> Path:
    """Write a landing map to ``path`` (PNG): landed mass per ground cell as a heat map, travel
    left to right, with the measuring points, their cells and each point's Y drawn on it.

    ``bin_size``: side of the square map cells [m]; by default half a measuring cell's width (so the
    map resolves what the cells average), coarsened if the map would exceed 400 cells a side.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    if result.positions is None or result.masses is None:
        raise InputError("result holds no landing positions: compute it with throwing_uniformity()")
    n_cells = result.cell_mass.shape[1]
    cell_w = result.spread_width / n_cells
    if bin_size is None:
        bin_size = 0.5 * cell_w
    if not (np.isfinite(bin_size) and bin_size > 0):
        raise InputError(f"bin_size = {bin_size!r} is not allowed: a map cell size > 0 m")
    t, lat = result.positions[:, 0], result.positions[:, 1]
    half = 0.5 * result.point_length
    t_lo = min(t.min(), result.point_centres[0] - half)
    t_hi = max(t.max(), result.point_centres[-1] + half)
    l_lo = min(lat.min(), result.spread[0], result.outlet)
    l_hi = max(lat.max(), result.spread[1], result.outlet)
    bin_size = max(bin_size, (t_hi - t_lo) / 400, (l_hi - l_lo) / 400)
    t_edges = np.arange(t_lo - bin_size, t_hi + 2 * bin_size, bin_size)
    l_edges = np.arange(l_lo - bin_size, l_hi + 2 * bin_size, bin_size)
    hist, _, _ = np.histogram2d(t, lat, bins=[t_edges, l_edges], weights=result.masses)

    span_t, span_l = t_edges[-1] - t_edges[0], l_edges[-1] - l_edges[0]
    fig_w = 11.0
    fig_h = float(np.clip(fig_w * span_l / span_t + 1.6, 3.0, 9.0))
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=110)
    try:
        mesh = ax.pcolormesh(
            t_edges, l_edges, np.ma.masked_equal(hist.T, 0.0), cmap="viridis", shading="flat"
        )
        cax = make_axes_locatable(ax).append_axes("right", size="2%", pad=0.1)  # as tall as the map
        cbar = fig.colorbar(mesh, cax=cax)
        cbar.set_label(f"landed mass per {bin_size:.3g} x {bin_size:.3g} m cell [kg]")
        lateral_axis = "y" if result.travel_axis == "x" else "x"
        for k, (c, y) in enumerate(zip(result.point_centres, result.points, strict=True)):
            x0 = c - half
            ax.add_patch(
                Rectangle(
                    (x0, result.spread[0]),
                    result.point_length,
                    result.spread_width,
                    fill=False,
                    ec="red",
                    lw=1.6,
                )
            )
            for j in range(1, n_cells):
                yy = result.spread[0] + j * cell_w
                ax.plot([x0, x0 + result.point_length], [yy, yy], color="red", lw=0.8)
            ax.text(
                c,
                result.spread[1] + 0.02 * span_l,
                f"P{k + 1}: Y = {y:.1f} %",
                ha="center",
                va="bottom",
                color="red",
                fontsize=9,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5},
            )
        ax.axhline(result.outlet, color="0.4", ls="--", lw=0.8)
        ax.text(t_edges[0], result.outlet, " outlet", color="0.3", fontsize=8, va="bottom")
        ax.set_xlim(t_edges[0], t_edges[-1])
        ax.set_ylim(l_edges[0], l_edges[-1] + 0.08 * span_l)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{result.travel_axis} (travel) [m]")
        ax.set_ylabel(f"{lateral_axis} (lateral) [m]")
        ax.set_title(
            title
            or f"Landing map: mean Y = {result.mean_pct:.1f} %, spread {result.spread_width:.2f} m, "
            f"{result.n_landed} landed, {result.n_airborne} excluded (not landed)",
            fontsize=10,
        )
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        from warpdem.io.records import save_figure

        save_figure(fig, out, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
