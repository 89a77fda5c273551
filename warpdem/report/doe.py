"""Report tables of :mod:`warpdem.doe` results, with an optional column of printed (published)
values beside each computed one: effects of a two-level design, Design-Expert's ANOVA, fit
statistics, coefficients of a response surface, and its contour plots."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import pandas as pd

from warpdem.doe.text import format_p
from warpdem.report.document import Report, Table, fmt, fmt_printed

__all__ = [
    "FIT_STATISTICS",
    "anova_table",
    "anova_comparison",
    "fit_statistics_table",
    "coefficients_table",
    "surface_figures",
    "effects_comparison",
]

FIT_STATISTICS = (
    ("r2", "R^2"),
    ("adj_r2", "adjusted R^2"),
    ("pred_r2", "predicted R^2"),
    ("std_dev", "Std. Dev."),
    ("mean", "mean"),
    ("cv_pct", "C.V. %"),
    ("adeq_precision", "adequate precision"),
)
"""Keys of :meth:`ResponseSurface.fit_statistics` shown, with their labels."""


def anova_table(surface, *, caption: str = "") -> Table:
    """Design-Expert's ANOVA of ``surface`` (source, SS, df, MS, F, p)."""
    rows = [
        [r.source, fmt(r.ss, 5), str(int(r.df)), fmt(r.ms, 4), fmt(r.f, 4), format_p(r.p)]
        for r in surface.anova().itertuples(index=False)
    ]
    return Table(["source", "SS", "df", "MS", "F", "p"], rows, caption)


def anova_comparison(surface, printed: Mapping[str, Mapping], *, caption: str = "") -> Table:
    """The ANOVA of ``surface`` beside printed rows (source -> {ss, f, p_printed}); every term of
    the model appears, printed or not."""
    refit = {r.source: r for r in surface.anova().itertuples(index=False)}
    sources = list(refit) + [s for s in printed if s not in refit]
    rows = []
    for src in sources:
        p, f = printed.get(src), refit.get(src)
        rows.append(
            [
                src,
                fmt_printed(p["ss"]) if p is not None else "",
                fmt(f.ss, 6) if f is not None else "",
                fmt(f.df) if f is not None else "",
                fmt_printed(p["f"]) if p is not None else "",
                fmt(f.f, 4) if f is not None else "",
                str(p.get("p_printed", "")) if p is not None else "",
                format_p(f.p) if f is not None else "",
            ]
        )
    header = [
        "source",
        "SS (printed)",
        "SS (refit)",
        "df",
        "F (printed)",
        "F (refit)",
        "p (printed)",
        "p (refit)",
    ]
    return Table(header, rows, caption)


def fit_statistics_table(
    surfaces: Sequence[tuple[str, object]], *, printed: Mapping | None = None, caption: str = ""
) -> Table:
    """Fit statistics of each (name, surface), with a "printed" column first when given."""
    stats = [(name, s.fit_statistics()) for name, s in surfaces]
    header = ["statistic"] + (["printed"] if printed is not None else []) + [n for n, _ in stats]
    rows = []
    for key, label in FIT_STATISTICS:
        row = [label]
        if printed is not None:
            row.append(fmt_printed(printed[key]) if printed.get(key) is not None else "")
        rows.append(row + [fmt(st[key], 4) for _, st in stats])
    return Table(header, rows, caption)


def coefficients_table(surface, *, caption: str = "") -> Table:
    """Coefficients in coded units (estimate, std err, p) and in actual units, with the removed
    terms and both equations as notes."""
    coded = surface.coefficients("coded")
    actual = surface.coefficients("actual").set_index("term").reindex(coded["term"])["estimate"]
    rows = [
        [t, fmt(e, 5), fmt(se, 3), format_p(p), fmt(a, 6)]
        for t, e, se, p, a in zip(
            coded["term"], coded["estimate"], coded["std_err"], coded["p"], actual, strict=True
        )
    ]
    notes = [
        "removed: " + (", ".join(f"{t} (p {p:.3g})" for t, p in surface.removed) or "none"),
        "coded: " + surface.equation("coded", digits=5),
        "actual: " + surface.equation("actual", digits=6),
    ]
    return Table(["term", "coded estimate", "std err", "p", "actual-units estimate"], rows, caption, notes)


def surface_figures(report: Report, surface, path_for: Callable[[str], Path], tag: str) -> list[Path]:
    """Contour plots of ``surface`` for every pair of its factors (the others at their centre),
    added to ``report``; ``path_for(filename)`` gives where each PNG goes."""
    from warpdem.doe.plots import plot_response_surface

    names = surface.names
    paths = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            path = plot_response_surface(
                surface, path_for(f"surface_{tag}_{names[i]}_{names[j]}.png"), x=names[i], y=names[j]
            )
            report.figure(
                path, f"Response surface ({tag}): {names[i]} and {names[j]}, the others at their centre"
            )
            paths.append(path)
    return paths


def effects_comparison(
    effects: Sequence[tuple[str, pd.DataFrame]],
    *,
    printed: pd.DataFrame | None = None,
    labels: Mapping[str, str] | None = None,
    caption: str = "",
) -> Table:
    """Effects of two-level designs side by side: per factor, the printed effect, p and rank
    (``printed`` indexed by factor with ``effect``, ``p_printed``, ``rank``) and, for each
    (name, :func:`~warpdem.doe.two_level_effects` table), its effect, p and rank."""
    factors = list(effects[0][1]["factor"])
    factors = sorted(factors, key=lambda f: list(printed.index).index(f) if printed is not None else 0)
    by = [(name, {r.factor: r for r in e.itertuples(index=False)}) for name, e in effects]
    header = ["factor"]
    if printed is not None:
        header += ["effect (printed)", "p (printed)", "rank (printed)"]
    for name, _ in by:
        header += [f"effect ({name})", f"p ({name})", f"rank ({name})"]
    rows = []
    for f in factors:
        row = [f"{f} {labels[f]}" if labels and f in labels else str(f)]
        if printed is not None:
            row += [
                fmt_printed(printed.loc[f, "effect"]),
                str(printed.loc[f, "p_printed"]),
                fmt_printed(printed.loc[f, "rank"]),
            ]
        for _, rows_by in by:
            e = rows_by[f]
            row += [fmt(e.effect, 4), format_p(e.p), str(e.rank)]
        rows.append(row)
    return Table(header, rows, caption)
