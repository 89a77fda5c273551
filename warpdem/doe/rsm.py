"""Polynomial response surfaces on coded factors, with Design-Expert's ANOVA and fit statistics.

A model is a list of terms, each a tuple of powers of the coded factors: ``(0, 0, 0)`` the
intercept, ``(1, 0, 0)`` A, ``(1, 1, 0)`` AB, ``(2, 0, 0)`` A². Fitted by ordinary least squares
(statsmodels) in coded units; the ANOVA uses partial (Type III) sums of squares, Design-Expert's
default, which for one-degree-of-freedom terms is t²·MS_residual. Definitions (Stat-Ease help,
"ANOVA" and "Fit statistics"): Std.Dev = √MS_residual; C.V. % = 100·Std.Dev/mean; predicted
R² = 1 − PRESS/SS_total with PRESS = Σ(e_i/(1−h_ii))²; adequate precision =
(max Ŷ − min Ŷ)/√(p·σ̂²/n), p the number of model terms and n the number of runs.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

from warpdem.doe.designs import Factor, code_matrix
from warpdem.errors import InputError

__all__ = [
    "MODELS",
    "ResponseSurface",
    "fit_response_surface",
    "model_terms",
    "term_name",
    "pure_error",
    "frame_records",
]

MODELS = ("linear", "2fi", "quadratic", "reduced")
"""Model names: main effects; + two-factor interactions; + squares; backward-eliminated quadratic."""

Term = tuple[int, ...]


def model_terms(k: int, model: str) -> list[Term]:
    """Terms (power tuples) of a full ``linear``, ``2fi`` or ``quadratic`` model in k factors."""
    if model not in ("linear", "2fi", "quadratic"):
        raise InputError(f"model = {model!r} is not allowed here: 'linear', '2fi' or 'quadratic'")
    unit = np.eye(k, dtype=int)
    terms: list[Term] = [tuple([0] * k)] + [tuple(unit[i]) for i in range(k)]
    if model in ("2fi", "quadratic"):
        terms += [tuple(unit[i] + unit[j]) for i, j in itertools.combinations(range(k), 2)]
    if model == "quadratic":
        terms += [tuple(2 * unit[i]) for i in range(k)]
    return terms


def term_name(term: Term, names: Sequence[str]) -> str:
    """``(1, 1, 0)`` → ``"x1*x2"``, ``(2, 0, 0)`` → ``"x1^2"``, intercept → ``"Intercept"``."""
    parts = [n if p == 1 else f"{n}^{p}" for n, p in zip(names, term, strict=True) if p > 0]
    return "*".join(parts) if parts else "Intercept"


def _design_matrix(z: np.ndarray, terms: Sequence[Term]) -> np.ndarray:
    z = np.atleast_2d(z)
    powers = np.asarray(terms, dtype=int)
    return np.prod(z[:, None, :] ** powers[None, :, :], axis=2)


def pure_error(coded, y) -> tuple[float, int]:
    """Pure-error SS and df from replicated design points (e.g. the centre points of a BBD)."""
    z = np.round(np.atleast_2d(np.asarray(coded, dtype=float)), 9)
    y = np.asarray(y, dtype=float)
    _, groups = np.unique(z, axis=0, return_inverse=True)
    groups = groups.ravel()
    ss, df = 0.0, 0
    for g in np.unique(groups):
        yg = y[groups == g]
        ss += float(np.sum((yg - yg.mean()) ** 2))
        df += len(yg) - 1
    return ss, df


def _contains(big: Term, small: Term) -> bool:
    return big != small and all(b >= s for b, s in zip(big, small, strict=True))


def _json_number(v):
    v = float(v)
    return v if math.isfinite(v) else None


def frame_records(frame: pd.DataFrame) -> list[dict]:
    """DataFrame → list of row dicts with plain floats, NaN/inf as None (JSON-ready)."""
    return [
        {
            k: (_json_number(v) if isinstance(v, (int, float, np.floating, np.integer)) else v)
            for k, v in row.items()
        }
        for row in frame.to_dict(orient="records")
    ]


@dataclass
class ResponseSurface:
    """A fitted polynomial response surface in coded units."""

    factors: tuple[Factor, ...]
    """The factors, in the order of the columns of ``coded_x``."""
    terms: tuple[Term, ...]
    """Model terms as power tuples, the intercept first."""
    model: str
    """The model name asked for (``linear``, ``2fi``, ``quadratic``, ``reduced``)."""
    coded_x: np.ndarray
    """Coded factor levels of the runs, shape [n_runs, n_factors]."""
    y: np.ndarray
    """Observed responses, shape [n_runs]."""
    result: object
    """The statsmodels ``RegressionResults`` of the fit."""
    response: str = "y"
    """Response name (for tables and plots)."""
    removed: list[tuple[str, float]] = field(default_factory=list)
    """Terms dropped by backward elimination, in order, with their p value when dropped."""
    notes: list[str] = field(default_factory=list)
    """Plain-language remarks on the fit (fallbacks, non-estimable statistics)."""

    # ---- evaluation -------------------------------------------------------------------------

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def term_names(self) -> list[str]:
        return [term_name(t, self.names) for t in self.terms]

    @property
    def params(self) -> np.ndarray:
        """Coefficients in coded units, one per term."""
        return np.asarray(self.result.params, dtype=float)

    def predict(self, coded) -> np.ndarray:
        """Predicted response at coded points [m, k] (or one point [k])."""
        return _design_matrix(np.asarray(coded, dtype=float), self.terms) @ self.params

    def predict_actual(self, actual) -> np.ndarray:
        """Predicted response at points given in actual units."""
        return self.predict(code_matrix(self.factors, actual))

    def gradient(self, coded) -> np.ndarray:
        """d(prediction)/d(coded x), shape [m, k]."""
        z = np.atleast_2d(np.asarray(coded, dtype=float))
        powers = np.asarray(self.terms, dtype=int)
        grad = np.zeros_like(z)
        for i in range(z.shape[1]):
            p = powers.copy()
            factor = p[:, i].astype(float)
            p[:, i] = np.maximum(p[:, i] - 1, 0)
            grad[:, i] = (np.prod(z[:, None, :] ** p[None, :, :], axis=2) * factor[None, :]) @ self.params
        return grad

    # ---- statistics -------------------------------------------------------------------------

    def anova(self) -> pd.DataFrame:
        """Design-Expert's ANOVA: Model, each term, Residual, Lack of Fit, Pure Error, Cor Total.

        Columns ``source``, ``ss``, ``df``, ``ms``, ``f``, ``p`` (F and p only where defined).
        """
        r = self.result
        n, p = len(self.y), len(self.terms)
        ss_total = float(np.sum((self.y - self.y.mean()) ** 2))
        sse, df_e = float(r.ssr), int(round(r.df_resid))
        mse = sse / df_e
        rows = []
        ss_model, df_model = ss_total - sse, p - 1
        rows.append(self._row("Model", ss_model, df_model, mse, df_e))
        tvalues = np.asarray(r.tvalues, dtype=float)
        for name, t in zip(self.term_names[1:], tvalues[1:], strict=True):
            rows.append(self._row(name, t * t * mse, 1, mse, df_e))
        rows.append({"source": "Residual", "ss": sse, "df": df_e, "ms": mse, "f": np.nan, "p": np.nan})
        ss_pe, df_pe = pure_error(self.coded_x, self.y)
        if df_pe > 0:
            df_lof = df_e - df_pe
            ss_lof = sse - ss_pe
            ms_pe = ss_pe / df_pe
            if df_lof > 0:
                f_lof = (ss_lof / df_lof) / ms_pe if ms_pe > 0 else np.inf
                rows.append(
                    {
                        "source": "Lack of Fit",
                        "ss": ss_lof,
                        "df": df_lof,
                        "ms": ss_lof / df_lof,
                        "f": f_lof,
                        "p": float(stats.f.sf(f_lof, df_lof, df_pe)),
                    }
                )
            rows.append(
                {"source": "Pure Error", "ss": ss_pe, "df": df_pe, "ms": ms_pe, "f": np.nan, "p": np.nan}
            )
        rows.append(
            {"source": "Cor Total", "ss": ss_total, "df": n - 1, "ms": np.nan, "f": np.nan, "p": np.nan}
        )
        return pd.DataFrame(rows, columns=["source", "ss", "df", "ms", "f", "p"])

    @staticmethod
    def _row(source, ss, df, mse, df_e) -> dict:
        ms = ss / df if df > 0 else np.nan
        f = ms / mse if mse > 0 else np.inf
        return {"source": source, "ss": ss, "df": df, "ms": ms, "f": f, "p": float(stats.f.sf(f, df, df_e))}

    def fit_statistics(self) -> dict:
        """Std.Dev, Mean, C.V. %, R², adjusted R², predicted R², PRESS, adequate precision, n, p."""
        r = self.result
        n, p = len(self.y), len(self.terms)
        mse = float(r.mse_resid)
        sd = math.sqrt(mse)
        mean = float(self.y.mean())
        ss_total = float(np.sum((self.y - mean) ** 2))
        h = np.asarray(r.get_influence().hat_matrix_diag, dtype=float)
        resid = np.asarray(r.resid, dtype=float)
        if np.any(h > 1 - 1e-10):
            press = math.inf  # a run with leverage 1 cannot be predicted from the others
        else:
            press = float(np.sum((resid / (1.0 - h)) ** 2))
        fitted = np.asarray(r.fittedvalues, dtype=float)
        adeq = float(fitted.max() - fitted.min()) / math.sqrt(p * mse / n) if mse > 0 else math.inf
        return {
            "std_dev": sd,
            "mean": mean,
            "cv_pct": 100.0 * sd / mean if mean != 0 else math.nan,
            "r2": 1.0 - float(r.ssr) / ss_total,
            "adj_r2": 1.0 - mse / (ss_total / (n - 1)),
            "pred_r2": 1.0 - press / ss_total if math.isfinite(press) else math.nan,
            "press": press,
            "adeq_precision": adeq,
            "n_runs": n,
            "n_terms": p,
            "df_resid": int(round(r.df_resid)),
        }

    def coefficients(self, units: str = "coded") -> pd.DataFrame:
        """Coefficient table. ``coded``: ``term``, ``estimate``, ``std_err``, ``ci_low``, ``ci_high``
        (95 %), ``t``, ``p``, ``vif``. ``actual``: ``term``, ``estimate`` of the same polynomial in
        actual units (the coded polynomial with z_i = (x_i − centre_i)/half_range_i expanded)."""
        if units == "coded":
            r = self.result
            ci = np.asarray(r.conf_int(0.05), dtype=float)
            x = _design_matrix(self.coded_x, self.terms)
            return pd.DataFrame(
                {
                    "term": self.term_names,
                    "estimate": self.params,
                    "std_err": np.asarray(r.bse, dtype=float),
                    "ci_low": ci[:, 0],
                    "ci_high": ci[:, 1],
                    "t": np.asarray(r.tvalues, dtype=float),
                    "p": np.asarray(r.pvalues, dtype=float),
                    "vif": [np.nan] + [_vif(x, j) for j in range(1, x.shape[1])],
                }
            )
        if units == "actual":
            coef = self._actual_polynomial()
            return pd.DataFrame(
                {"term": [term_name(t, self.names) for t in coef], "estimate": list(coef.values())}
            )
        raise InputError(f"coefficients: units = {units!r} is not allowed: 'coded' or 'actual'")

    def _actual_polynomial(self) -> dict[Term, float]:
        centre = np.array([f.centre for f in self.factors])
        half = np.array([f.half_range for f in self.factors])
        out: dict[Term, float] = {}
        for term, b in zip(self.terms, self.params, strict=True):
            # prod_i ((x_i - c_i)/h_i)^e_i expanded binomially into monomials of x
            per_factor = []
            for i, e in enumerate(term):
                per_factor.append(
                    [(k, math.comb(e, k) * (-centre[i]) ** (e - k) / half[i] ** e) for k in range(e + 1)]
                )
            for combo in itertools.product(*per_factor):
                powers = tuple(k for k, _ in combo)
                out[powers] = out.get(powers, 0.0) + b * math.prod(c for _, c in combo)
        order = {t: i for i, t in enumerate(self.terms)}
        return dict(sorted(out.items(), key=lambda kv: (order.get(kv[0], len(order)), sum(kv[0]), kv[0])))

    def equation(self, units: str = "coded", digits: int = 6) -> str:
        """The fitted polynomial as text, e.g. ``y = 37.08 + 4.09625*x1 + ...``."""
        table = self.coefficients(units)
        parts = []
        for term, est in zip(table["term"], table["estimate"], strict=True):
            val = f"{abs(est):.{digits}g}"
            body = val if term == "Intercept" else f"{val}*{term}"
            parts.append(("- " if est < 0 else "+ ") + body)
        text = " ".join(parts)
        text = text[2:] if text.startswith("+ ") else "-" + text[2:]
        return f"{self.response} = {text}"

    def to_dict(self) -> dict:
        """Machine-readable summary (NaN/inf → None): keys ``response``, ``model``, ``factors``,
        ``terms``, ``removed_terms``, ``anova``, ``fit_statistics``, ``coefficients_coded``,
        ``coefficients_actual``, ``equation_coded``, ``equation_actual``, ``notes``."""
        records = frame_records
        anova = records(self.anova())
        for row in anova:
            row["df"] = int(row["df"])
        stats_ = {
            k: (_json_number(v) if isinstance(v, float) else v) for k, v in self.fit_statistics().items()
        }
        return {
            "response": self.response,
            "model": self.model,
            "factors": [
                {"name": f.name, "low": f.low, "high": f.high, "units": f.units} for f in self.factors
            ],
            "terms": self.term_names,
            "removed_terms": [{"term": t, "p": _json_number(p)} for t, p in self.removed],
            "anova": anova,
            "fit_statistics": stats_,
            "coefficients_coded": records(self.coefficients("coded")),
            "coefficients_actual": records(self.coefficients("actual")),
            "equation_coded": self.equation("coded"),
            "equation_actual": self.equation("actual"),
            "notes": list(self.notes),
        }


def _vif(x: np.ndarray, j: int) -> float:
    others = np.delete(x, j, axis=1)
    coef, *_ = np.linalg.lstsq(others, x[:, j], rcond=None)
    resid = x[:, j] - others @ coef
    ss = float(np.sum((x[:, j] - x[:, j].mean()) ** 2))
    r2 = 1.0 - float(resid @ resid) / ss if ss > 0 else 1.0
    return 1.0 / (1.0 - r2) if r2 < 1 else math.inf


def _check_estimable(z: np.ndarray, terms: Sequence[Term], names: Sequence[str], model: str) -> str | None:
    """None when the model can be fitted with residual df ≥ 1, else the reason."""
    n, p = len(z), len(terms)
    if any(max(t) >= 2 for t in terms):
        for j, name in enumerate(names):
            levels = np.unique(np.round(z[:, j], 9))
            if len(levels) < 3:
                return (
                    f"model {model!r} needs at least 3 levels of every factor for its square terms; "
                    f"factor {name!r} takes only {len(levels)} levels ({', '.join(f'{v:g}' for v in levels)})"
                )
    x = _design_matrix(z, terms)
    rank = np.linalg.matrix_rank(x)
    if rank < p:
        return (
            f"model {model!r} has {p} terms but the design can estimate only {rank} of them (aliased terms)"
        )
    if n <= p:
        return f"model {model!r} has {p} terms and the design {n} runs: no residual degrees of freedom left"
    return None


def _ols(z, y, terms):
    import statsmodels.api as sm

    return sm.OLS(y, _design_matrix(z, terms)).fit()


def fit_response_surface(
    x,
    y,
    factors: Sequence[Factor],
    *,
    model: str = "quadratic",
    coded: bool = True,
    alpha_out: float = 0.10,
    response: str = "y",
) -> ResponseSurface:
    """Fit a ``linear``, ``2fi``, ``quadratic`` or ``reduced`` response surface.

    ``x``: factor levels [n_runs, n_factors], coded (default) or in actual units (``coded=False``,
    coded with ``factors``). ``reduced``: backward elimination from the full quadratic (from the
    linear model when the quadratic cannot be estimated), dropping at each step the removable term
    with the largest p while p > ``alpha_out`` (Design-Expert's default 0.10); a term is removable
    only while no higher-order term containing it remains (model hierarchy).
    """
    factors = tuple(factors)
    names = [f.name for f in factors]
    z = np.atleast_2d(np.asarray(x, dtype=float))
    y = np.asarray(y, dtype=float).ravel()
    if z.shape[1] != len(factors):
        raise InputError(f"fit_response_surface: {z.shape[1]} factor columns for {len(factors)} factors")
    if len(y) != len(z):
        raise InputError(f"fit_response_surface: {len(y)} responses for {len(z)} runs")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(y))):
        raise InputError("fit_response_surface: factor levels and responses must be finite numbers")
    if not coded:
        z = code_matrix(factors, z)
    if model not in MODELS:
        raise InputError(f"model = {model!r} is not allowed: one of {', '.join(MODELS)}")
    notes: list[str] = []
    if model == "reduced":
        start = "quadratic"
        if _check_estimable(z, model_terms(len(factors), "quadratic"), names, "quadratic") is not None:
            start = "linear"
            notes.append(
                "reduced model: the quadratic cannot be estimated from this design; reduced from linear"
            )
        terms = model_terms(len(factors), start)
    else:
        terms = model_terms(len(factors), model)
    why = _check_estimable(z, terms, names, model)
    if why is not None:
        raise InputError(why)
    result = _ols(z, y, terms)
    removed: list[tuple[str, float]] = []
    if model == "reduced":
        while len(terms) > 1:
            pvals = np.asarray(result.pvalues, dtype=float)
            removable = [i for i in range(1, len(terms)) if not any(_contains(t, terms[i]) for t in terms)]
            worst = max(removable, key=lambda i: pvals[i])
            if not pvals[worst] > alpha_out:
                break
            removed.append((term_name(terms[worst], names), float(pvals[worst])))
            terms = terms[:worst] + terms[worst + 1 :]
            result = _ols(z, y, terms)
    if np.any(np.asarray(result.get_influence().hat_matrix_diag) > 1 - 1e-10):
        notes.append("PRESS undefined: a run has leverage 1 (predicted R² reported as null)")
    return ResponseSurface(
        factors=factors,
        terms=tuple(terms),
        model=model,
        coded_x=z,
        y=y,
        result=result,
        response=response,
        removed=removed,
        notes=notes,
    )
