"""Compare a model with measurements (``calibration.md`` §3.1; ASME V&V 20, ``calibration-anchors.md``
§3.2): per condition the measured mean ± u_meas, the simulated mean ± u_sim over the spec's seeds,
the comparison error E = S - D, the validation uncertainty u_val = sqrt(u_sim^2 + u_meas^2) and
"fails here" when |E| > 2 u_val; per test the bias; overall RMSE and chi^2/dof.

Degrees of freedom, one definition for ``compare`` and ``calibrate`` (:func:`degrees_of_freedom`):
dof = N residuals − K fitted coefficients, N the conditions with a simulated mean (a finished run),
K the free coefficients the values were fitted over: for ``calibrate`` those it fits (``--free``,
default all), for ``compare`` those the specification's last calibration fitted (its waterfall's
last row), or every ``[free]`` coefficient of a specification no calibration wrote
(:func:`fitted_coefficients`). Both print it with the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from warpdem.calib.spec import Evaluator, ModelSpec, Point

__all__ = [
    "Comparison",
    "compare",
    "comparison_from_arrays",
    "DegreesOfFreedom",
    "degrees_of_freedom",
    "fitted_coefficients",
    "validation_uncertainty",
    "residual_sigma",
]


@dataclass(frozen=True)
class DegreesOfFreedom:
    """dof = N residuals − K fitted coefficients (see the module docstring)."""

    residuals: int
    """N: the conditions with a residual (a simulated mean)."""
    n_fitted: int
    """K: the coefficients fitted."""
    fitted: tuple[str, ...] | None = None
    """Their names, where known (None: only their number, from an older calibrated file)."""

    @property
    def value(self) -> int:
        return self.residuals - self.n_fitted

    def text(self) -> str:
        names = f" ({', '.join(self.fitted)})" if self.fitted else ""
        return f"dof = {self.residuals} residuals − {self.n_fitted} fitted coefficients{names} = {self.value}"

    def to_dict(self) -> dict:
        return {
            "dof": self.value,
            "residuals": self.residuals,
            "n_fitted": self.n_fitted,
            "fitted": list(self.fitted) if self.fitted is not None else None,
            "definition": self.text(),
        }


def degrees_of_freedom(residuals, fitted) -> DegreesOfFreedom:
    """The degrees of freedom of a fit: ``residuals`` the residuals (an array: the NaN ones, conditions
    without a finished run, do not count) or their number; ``fitted`` the fitted coefficients'
    names (or their number)."""
    if isinstance(residuals, (int, np.integer)):
        n = int(residuals)
    else:
        n = int(np.sum(np.isfinite(np.asarray(residuals, float))))
    if isinstance(fitted, (int, np.integer)):
        return DegreesOfFreedom(n, int(fitted))
    names = tuple(str(k) for k in fitted)
    return DegreesOfFreedom(n, len(names), names)


def validation_uncertainty(u_meas, u_sim):
    """u_val = sqrt(u_meas^2 + u_sim^2) [response units], elementwise: the uncertainty of the
    comparison error E = S - D (ASME V&V 20), the sigma of every chi^2 of the calibration."""
    return np.sqrt(np.asarray(u_meas, float) ** 2 + np.asarray(u_sim, float) ** 2)


def residual_sigma(u_meas, u_sim):
    """:func:`validation_uncertainty` as the weights of a chi^2: a zero (a condition without any
    uncertainty) taken as 1, so that it cannot divide by zero."""
    s = validation_uncertainty(u_meas, u_sim)
    return np.where(s > 0, s, 1.0)


def fitted_coefficients(spec: ModelSpec):
    """The free coefficients ``spec``'s values were fitted over: the ``fitted`` names of its
    waterfall's last row (written by ``warpdem calibrate``; an older file's row gives only their
    number, ``n_free``), else every ``[free]`` coefficient. Names or a number, for
    :func:`degrees_of_freedom`."""
    last = spec.waterfall[-1] if spec.waterfall else None
    if isinstance(last, dict):
        names = last.get("fitted")
        if isinstance(names, list) and all(isinstance(k, str) for k in names):
            return tuple(k for k in names if k in spec.free)
        n = last.get("n_free")
        if isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= len(spec.free):
            return n
    return tuple(spec.free)


@dataclass
class Comparison:
    table: object
    """pandas DataFrame, one row per condition: test, conditions, response, measured, u_meas,
    simulated, u_sim, n_sim, E, u_val, E_over_uval, fails."""
    conditions: list[str]
    rmse: float
    chi2: float
    dof: int
    bias: dict = field(default_factory=dict)
    """Per test and response: mean E, its uncertainty, RMSE, failures."""
    runs: int = 0
    runs_cached: int = 0
    n_free: int = 0
    """K, the fitted coefficients that ``dof`` subtracts."""
    dof_of: DegreesOfFreedom | None = None
    """How ``dof`` was counted (:func:`degrees_of_freedom`)."""

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def failing(self) -> int:
        return int(self.table["fails"].sum())

    @property
    def without_run(self) -> int:
        """Conditions whose runs all failed: with any, the comparison gives no verdict."""
        return int(self.table["simulated"].isna().sum())

    def to_dict(self) -> dict:
        rows = self.table.replace({np.nan: None}).to_dict(orient="records")
        return {
            "conditions": rows,
            "condition_columns": self.conditions,
            "rmse": self.rmse,
            "chi2": self.chi2,
            "dof": self.dof,
            "dof_definition": self.dof_text(),
            "n_residuals": self.dof + self.n_free,
            "n_fitted": self.n_free,
            "chi2_dof": self.chi2_dof,
            "failing": self.failing,
            "without_run": self.without_run,
            "bias": self.bias,
            "runs": self.runs,
            "runs_cached": self.runs_cached,
        }

    def dof_text(self) -> str:
        of = self.dof_of or DegreesOfFreedom(self.dof + self.n_free, self.n_free)
        return of.text()

    def format_text(self) -> str:
        t = self.table
        conds = self.conditions
        head = f"{'test':<14}" + "".join(f"{c[:10]:>11}" for c in conds)
        head += f"  {'response':<14}{'measured':>16}{'simulated':>16}{'E':>8}{'u_val':>7}  fails"
        lines = [head, "-" * len(head)]
        for _, r in t.iterrows():
            cells = "".join(f"{'':>11}" if _nan(r[c]) else f"{r[c]:>11.4g}" for c in conds)
            meas = f"{r['measured']:.2f} ± {r['u_meas']:.2f}"
            sim = f"{r['simulated']:.2f} ± {r['u_sim']:.2f}" if not _nan(r["simulated"]) else "failed"
            lines.append(
                f"{r['test']:<14}{cells}  {r['response']:<14}{meas:>16}{sim:>16}"
                f"{r['E']:>8.2f}{r['u_val']:>7.2f}"
                f"  {'FAILS' if r['fails'] else ''}"
            )
        lines.append("")
        for key, b in self.bias.items():
            lines.append(
                f"bias {key}: mean E {b['mean_E']:+.2f} ± {b['u_mean_E']:.2f}, RMSE {b['rmse']:.2f}, "
                f"{b['failing']}/{b['n']} conditions fail"
            )
        lines.append(
            f"overall: RMSE {self.rmse:.3f}, chi2/dof {self.chi2:.2f}/{self.dof} = {self.chi2_dof:.2f}, "
            f"{self.failing}/{len(t)} conditions fail (|E| > 2 u_val)"
        )
        lines.append(f"  {self.dof_text()}")
        where = t[t["fails"]]
        no_run = t[t["simulated"].isna()]
        if len(no_run):
            lines.append(
                f"no verdict: {len(no_run)} of {len(t)} condition(s) without a finished run (their runs "
                "failed; see the run cache): "
                + "; ".join(
                    f"{r['test']} " + ", ".join(f"{c} {r[c]:g}" for c in conds if not _nan(r[c]))
                    for _, r in no_run.iterrows()
                )
            )
        elif len(where):
            lines.append(
                "the model fails at: "
                + "; ".join(
                    f"{r['test']} " + ", ".join(f"{c} {r[c]:g}" for c in conds if not _nan(r[c]))
                    for _, r in where.iterrows()
                )
            )
        else:
            lines.append("the model agrees with every measurement within 2 u_val")
        lines.append(f"runs: {self.runs} ({self.runs_cached} from the cache)")
        return "\n".join(lines)


def _nan(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def comparison_from_arrays(summary, sim, u_sim, n_sim, conditions, n_free=0, fitted=None) -> Comparison:
    """The :class:`Comparison` of measured ``summary`` rows with simulated means ``sim`` [C];
    ``fitted``: the fitted coefficients' names, or ``n_free`` their number (for the dof)."""
    t = summary.copy().reset_index(drop=True)
    t = t.rename(columns={"mean": "measured", "u": "u_meas", "sd": "sd_meas", "n": "n_meas"})
    t["simulated"] = sim
    t["u_sim"] = u_sim
    t["n_sim"] = n_sim
    t["E"] = t["simulated"] - t["measured"]
    t["u_val"] = validation_uncertainty(t["u_meas"], t["u_sim"])
    t["E_over_uval"] = t["E"] / t["u_val"].where(t["u_val"] > 0, np.nan)
    t["fails"] = t["E"].abs() > 2 * t["u_val"]  # False where no run finished (simulated is NaN)
    ok = t["simulated"].notna()
    e = t.loc[ok, "E"].to_numpy()
    w = t.loc[ok, "u_val"].to_numpy()
    w = np.where(w > 0, w, 1.0)
    chi2 = float(np.sum((e / w) ** 2))
    bias = {}
    for (test, resp), g in t[ok].groupby(["test", "response"], sort=True):
        ge = g["E"].to_numpy()
        gu = g["u_val"].to_numpy()
        g_chi2 = float(np.sum((ge / np.where(gu > 0, gu, 1.0)) ** 2))
        bias[f"{test}/{resp}"] = {
            "n": int(len(g)),
            "mean_E": float(ge.mean()),
            "u_mean_E": float(math.sqrt(np.sum(gu**2)) / len(g)),
            "rmse": float(np.sqrt(np.mean(ge**2))),
            "failing": int(g["fails"].sum()),
            # the response's own goodness of fit: chi2 over its conditions and its p-value
            # (free coefficients not subtracted: a conservative test of "the model fails here")
            "chi2": g_chi2,
            "p_fit": float(stats.chi2.sf(g_chi2, len(g))),
        }
    dof = degrees_of_freedom(t["E"].to_numpy(float), n_free if fitted is None else fitted)
    return Comparison(
        table=t,
        conditions=list(conditions),
        rmse=float(np.sqrt(np.mean(e**2))) if len(e) else math.nan,
        chi2=chi2,
        dof=dof.value,
        bias=bias,
        n_free=dof.n_fitted,
        dof_of=dof,
    )


def compare(
    spec: ModelSpec, summary, *, evaluator: Evaluator | None = None, cache=None, progress=False
) -> Comparison:
    """Simulate ``spec`` at every condition of the measurement ``summary`` (cached) and compare.
    chi^2/dof subtracts the coefficients the spec's values were fitted over
    (:func:`fitted_coefficients`)."""
    ev = (evaluator or Evaluator(spec, summary, cache=cache, progress=progress)).with_spec(spec)
    r0, c0 = ev.runs, ev.cached
    mean, sd, n = ev.evaluate([Point(spec.values())])
    u_sim = ev.sim_uncertainty(sd[0], n[0])
    out = comparison_from_arrays(
        ev.summary, mean[0], u_sim, n[0], ev.condition_columns, fitted=fitted_coefficients(spec)
    )
    out.runs, out.runs_cached = ev.runs - r0, ev.cached - c0
    return out
