"""Plain-text tables in Design-Expert's layout (ANOVA, fit statistics, coefficients, effects)."""

from __future__ import annotations

import math

import pandas as pd

from warpdem.doe.rsm import ResponseSurface

__all__ = ["format_anova", "format_fit_statistics", "format_coefficients", "format_effects", "format_p"]


def format_p(p: float) -> str:
    """p value as Design-Expert prints it: ``< 0.0001`` below 1e-4, else four decimals."""
    if p is None or not math.isfinite(p):
        return ""
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


def _num(v, fmt="{:.4g}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return fmt.format(v)


def _table(header: list[str], rows: list[list[str]], left: int = 1) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]

    def line(cells):
        return "  ".join(
            c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def format_anova(surface: ResponseSurface) -> str:
    """ANOVA table with Design-Expert's verdicts (Model significant at p < 0.05, lack of fit
    not significant at p > 0.10)."""
    rows = []
    for r in surface.anova().itertuples(index=False):
        verdict = ""
        if r.source == "Model" and math.isfinite(r.p):
            verdict = "significant" if r.p < 0.05 else "not significant"
        elif r.source == "Lack of Fit" and math.isfinite(r.p):
            verdict = "not significant" if r.p > 0.10 else "significant"
        rows.append(
            [
                r.source,
                f"{r.ss:.2f}",
                str(int(r.df)),
                _num(r.ms, "{:.2f}"),
                _num(r.f, "{:.2f}"),
                format_p(r.p),
                verdict,
            ]
        )
    title = f"ANOVA for {surface.model} model, response {surface.response} (partial sum of squares, Type III)"
    return (
        title
        + "\n"
        + _table(["Source", "Sum of Squares", "df", "Mean Square", "F-value", "p-value", ""], rows)
    )


def format_fit_statistics(surface: ResponseSurface) -> str:
    """Std. Dev., Mean, C.V. %, R², adjusted, predicted R², PRESS, adequate precision."""
    s = surface.fit_statistics()
    pairs = [
        ("Std. Dev.", _num(s["std_dev"]), "R²", _num(s["r2"], "{:.4f}")),
        ("Mean", _num(s["mean"]), "Adjusted R²", _num(s["adj_r2"], "{:.4f}")),
        ("C.V. %", _num(s["cv_pct"], "{:.2f}"), "Predicted R²", _num(s["pred_r2"], "{:.4f}") or "undefined"),
        ("PRESS", _num(s["press"]), "Adeq Precision", _num(s["adeq_precision"], "{:.4f}")),
    ]
    return "Fit statistics\n" + "\n".join(f"{a:<10} {b:>10}    {c:<15} {d:>8}" for a, b, c, d in pairs)


def format_coefficients(surface: ResponseSurface) -> str:
    """Coefficients in coded units (with std error, 95 % CI, VIF) and the equation in actual units."""
    coded = surface.coefficients("coded")
    rows = [
        [
            r.term,
            f"{r.estimate:.6g}",
            f"{r.std_err:.4g}",
            f"{r.ci_low:.4g}",
            f"{r.ci_high:.4g}",
            format_p(r.p),
            _num(r.vif, "{:.4g}"),
        ]
        for r in coded.itertuples(index=False)
    ]
    out = [
        "Coefficients in coded units",
        _table(["Term", "Estimate", "Std. Err", "95% CI low", "95% CI high", "p-value", "VIF"], rows),
    ]
    actual = surface.coefficients("actual")
    out += [
        "",
        "Coefficients in actual units",
        _table(
            ["Term", "Estimate"], [[t, f"{e:.8g}"] for t, e in zip(actual.term, actual.estimate, strict=True)]
        ),
    ]
    out += ["", "Final equation in coded units:", "  " + surface.equation("coded")]
    out += ["Final equation in actual units:", "  " + surface.equation("actual", digits=8)]
    if surface.removed:
        out += [
            "",
            "Removed by backward elimination (term, p when removed): "
            + ", ".join(f"{t} ({format_p(p)})" for t, p in surface.removed),
        ]
    return "\n".join(out)


def format_effects(effects: pd.DataFrame) -> str:
    """The effects table of a two-level design (the paper's Table 6 layout)."""
    rows = [
        [
            str(r.factor),
            f"{r.effect:.4g}",
            f"{r.ss:.4g}",
            f"{r.contribution_pct:.2f}",
            _num(r.t, "{:.3f}"),
            format_p(r.p),
            str(r.rank),
        ]
        for r in effects.itertuples(index=False)
    ]
    df = effects.attrs.get("df_resid", "")
    return f"Effects of the two-level design (residual df {df})\n" + _table(
        ["Factor", "Effect", "Sum of Sq", "Contrib %", "t-value", "p-value", "Rank"], rows
    )
