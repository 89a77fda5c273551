"""Pictures of the comparison, the diagnosis and the error waterfall (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from warpdem.io.records import save_figure

__all__ = ["plot_comparison", "plot_diagnosis", "plot_waterfall"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_comparison(cmp, out_dir: str | Path, prefix: str = "compare") -> list[Path]:
    """Parity plot with both error bars (2 u), residual E against each condition with the ±2 u_val
    band, and the per-test bias. Returns the PNG paths."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = cmp.table
    paths = []
    groups = list(t.groupby(["test", "response"], sort=True))
    fig, ax = plt.subplots(figsize=(5, 5))
    for (test, resp), g in groups:
        ax.errorbar(
            g["measured"],
            g["simulated"],
            xerr=2 * g["u_meas"],
            yerr=2 * g["u_sim"],
            fmt="o",
            label=f"{test} ({resp})",
        )
    lo = float(np.nanmin(t[["measured", "simulated"]].to_numpy()))
    hi = float(np.nanmax(t[["measured", "simulated"]].to_numpy()))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set_xlabel("measured (±2 u_meas)")
    ax.set_ylabel("simulated (±2 u_sim)")
    ax.set_title(f"RMSE {cmp.rmse:.2f}, chi2/dof {cmp.chi2_dof:.2f}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / f"{prefix}_parity.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    for c in cmp.conditions:
        if t[c].notna().sum() < 2:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for (test, resp), g in groups:
            g = g.sort_values(c)
            line = ax.errorbar(g[c], g["E"], yerr=g["u_val"], fmt="o-", label=f"{test} ({resp})")
            ax.fill_between(g[c], -2 * g["u_val"], 2 * g["u_val"], color=line[0].get_color(), alpha=0.12)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(c)
        ax.set_ylabel("E = simulated - measured (band ±2 u_val)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(out_dir / f"{prefix}_residual_vs_{c}.png")
        save_figure(fig, paths[-1], dpi=110)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    keys = list(cmp.bias)
    ax.bar(
        range(len(keys)),
        [cmp.bias[k]["mean_E"] for k in keys],
        yerr=[2 * cmp.bias[k]["u_mean_E"] for k in keys],
    )
    ax.set_xticks(range(len(keys)), keys, rotation=20, fontsize=8)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_ylabel("mean E per test (±2 u)")
    fig.tight_layout()
    paths.append(out_dir / f"{prefix}_bias.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    return paths


def plot_diagnosis(
    diag, summary, y, eta, out_dir: str | Path, prefix: str = "diagnose", top: int = 3
) -> list[Path]:
    """The ranked candidates (score, Delta BIC) and the residual pattern the best ones would explain."""
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = diag.candidates
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.45 * len(rows) + 1.5), sharey=True)
    names = [r["effect"] for r in rows][::-1]
    axes[0].barh(
        names, [r["score"] for r in rows][::-1], color=["C2" if r["admissible"] else "C7" for r in rows][::-1]
    )
    axes[0].set_xlabel("score (LM, projected)")
    axes[1].barh(names, [r["delta_bic"] for r in rows][::-1])
    axes[1].set_xlabel("Delta BIC (< 0: better)")
    fig.suptitle(f"verdict: {diag.verdict}")
    fig.tight_layout()
    paths.append(out_dir / f"{prefix}_ranking.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    # one panel per test and response: their units differ (degrees, metres, a restitution)
    keys = list(zip(summary["test"].astype(str), summary["response"].astype(str)))
    groups = list(dict.fromkeys(keys))
    fig, axes = plt.subplots(1, len(groups), figsize=(3.6 * len(groups) + 1, 4), squeeze=False)
    moist = summary["moisture"].to_numpy(float) if "moisture" in summary else None
    for ax, g in zip(axes[0], groups):
        sel = np.array([k == g for k in keys])
        x = moist[sel] if moist is not None else np.arange(int(sel.sum()))
        order = np.argsort(x, kind="stable")
        ax.plot(x[order], (y - eta)[sel][order], "ko", label="residual (measured - simulated)")
        for i, r in enumerate(rows[:top]):
            pat = diag.residual_patterns.get(r["effect"])
            if pat is not None:
                ax.plot(
                    x[order],
                    np.asarray(pat)[sel][order],
                    "-",
                    color=f"C{i}",
                    label=f"{r['effect']} (linearised, free coefficients refitted)",
                )
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(f"{g[0]} / {g[1]}", fontsize=9)
        ax.set_xlabel("moisture [%]" if moist is not None else "condition")
    axes[0][0].set_ylabel("residual, in the response's unit")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    paths.append(out_dir / f"{prefix}_patterns.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    return paths


def plot_waterfall(steps: list[dict], path: str | Path) -> Path:
    """RMSE (bars) and chi2/dof (dots) after each calibration step."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(1.6 * len(steps) + 2, 3.5))
    ax.bar(range(len(steps)), [s["rmse"] for s in steps], color="C0")
    ax.set_xticks(range(len(steps)), [s["step"] for s in steps], rotation=15, fontsize=8)
    ax.set_ylabel("RMSE")
    ax2 = ax.twinx()
    ax2.plot(range(len(steps)), [s["chi2_dof"] for s in steps], "ro-")
    ax2.axhline(2, color="r", lw=0.6, ls="--")
    ax2.set_ylabel("chi2/dof", color="r")
    ax2.set_yscale("log")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path
