"""Effects of a two-level (screening) design, as Design-Expert and the paper's Table 6 print them.

effect_j = mean(y | x_j = +1) − mean(y | x_j = −1); for an orthogonal ±1 design the linear-model
coefficient is effect/2 and the effect's sum of squares n·effect²/4 (one degree of freedom). The t and
p values are those of the main-effects linear model, whose residual pools the unused (dummy)
columns: residual df = n − 1 − k (4 for 7 factors in 12 runs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from warpdem.errors import InputError

__all__ = ["two_level_effects", "is_two_level"]


def is_two_level(coded) -> bool:
    """True when every column holds exactly the two levels −1 and +1."""
    z = np.atleast_2d(np.asarray(coded, dtype=float))
    return all(set(np.round(z[:, j], 9).tolist()) == {-1.0, 1.0} for j in range(z.shape[1]))


def two_level_effects(coded, y, names: Sequence[str] | None = None) -> pd.DataFrame:
    """Effects table of a two-level design with coded levels ±1.

    Returns one row per factor, sorted by |effect| (largest first), with columns: ``factor``,
    ``effect``, ``coefficient`` (= effect/2 when orthogonal), ``ss``, ``contribution_pct`` (share of
    the corrected total SS), ``t``, ``p``, ``rank``. t and p are NaN when the design is saturated
    (no residual degrees of freedom).
    """
    z = np.atleast_2d(np.asarray(coded, dtype=float))
    y = np.asarray(y, dtype=float).ravel()
    n, k = z.shape
    names = list(names) if names is not None else [f"x{j + 1}" for j in range(k)]
    if len(y) != n:
        raise InputError(f"two_level_effects: {len(y)} responses for {n} runs")
    if len(names) != k:
        raise InputError(f"two_level_effects: {len(names)} names for {k} columns")
    for j, name in enumerate(names):
        levels = sorted(set(np.round(z[:, j], 9).tolist()))
        if levels != [-1.0, 1.0]:
            raise InputError(
                f"two_level_effects: factor {name!r} has levels {levels}; a two-level design needs "
                "exactly -1 and +1 (use a response surface for other designs)"
            )
    effect = np.array([y[z[:, j] > 0].mean() - y[z[:, j] < 0].mean() for j in range(k)])
    x = np.column_stack([np.ones(n), z])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ coef
    df_resid = n - np.linalg.matrix_rank(x)
    ss_total = float(np.sum((y - y.mean()) ** 2))
    ss = n * effect**2 / 4.0
    if df_resid > 0:
        mse = float(resid @ resid) / df_resid
        se = np.sqrt(mse * np.diag(np.linalg.pinv(x.T @ x)))[1:]
        t = coef[1:] / se
        p = 2.0 * stats.t.sf(np.abs(t), df_resid)
    else:
        t = p = np.full(k, np.nan)
    table = pd.DataFrame(
        {
            "factor": names,
            "effect": effect,
            "coefficient": coef[1:],
            "ss": ss,
            "contribution_pct": 100.0 * ss / ss_total if ss_total > 0 else np.nan,
            "t": t,
            "p": p,
        }
    )
    table = table.reindex(np.argsort(-np.abs(effect), kind="stable")).reset_index(drop=True)
    table["rank"] = np.arange(1, k + 1)
    table.attrs["df_resid"] = int(df_resid)
    return table
