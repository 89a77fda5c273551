"""Reading a design table (CSV: one row per run, factor columns and a response column).

Lines starting with ``#`` and blank lines are skipped (they may hold the source of the data); the
first remaining line is the header. Every error names the file, the row (data row, 1-based, and the
file line), the column, the value and what is allowed.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from warpdem.doe.designs import Factor
from warpdem.errors import InputError

__all__ = ["read_design_csv", "factors_from_frame", "BOOKKEEPING_COLUMNS"]

BOOKKEEPING_COLUMNS = ("run", "std", "std_order", "run_order", "order")
"""Column names (case-insensitive) that are not factors unless named explicitly: run numbers."""


def read_design_csv(
    path, response: str, factors: Sequence[str] | None = None
) -> tuple[pd.DataFrame, list[str]]:
    """Read ``path`` and check it: returns (numeric frame of the factor and response columns,
    factor names). ``factors`` default: every column except ``response`` and the run-number
    columns of :data:`BOOKKEEPING_COLUMNS`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from None
    numbered = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise InputError(f"{path}: no header line found (the file is empty or all comments)")
    rows = list(csv.reader([line for _, line in numbered]))
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(
            f"{path}: column name(s) {dup} appear more than once in the header (line {numbered[0][0]})"
        )
    if response not in header:
        raise InputError(f"{path}: response column {response!r} not found; the columns are {header}")
    if factors is None:
        names = [h for h in header if h != response and h.lower() not in BOOKKEEPING_COLUMNS]
    else:
        names = [f.strip() for f in factors]
    missing = [f for f in names if f not in header]
    if missing:
        raise InputError(f"{path}: factor column(s) {missing} not found; the columns are {header}")
    if response in names:
        raise InputError(f"{path}: column {response!r} is both the response and a factor")
    if not names:
        raise InputError(f"{path}: no factor columns (the file has only the response column {response!r})")
    wanted = [*names, response]
    index = {h: header.index(h) for h in wanted}
    data = {h: [] for h in wanted}
    for row_no, ((line_no, _), row) in enumerate(zip(numbered[1:], rows[1:], strict=True), start=1):
        if len(row) != len(header):
            raise InputError(
                f"{path}: row {row_no} (line {line_no}) has {len(row)} cells, the header has {len(header)}"
            )
        for h in wanted:
            cell = row[index[h]].strip()
            try:
                value = float(cell)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                shown = repr(cell) if cell else "an empty cell"
                raise InputError(
                    f"{path}: row {row_no} (line {line_no}), column {h!r}: {shown} is not allowed: "
                    "factor and response cells must be finite numbers"
                )
            data[h].append(value)
    if len(data[response]) < 2:
        raise InputError(f"{path}: {len(data[response])} data row(s); a design needs at least 2 runs")
    return pd.DataFrame(data), names


def _parse_range(text: str) -> tuple[str, float, float]:
    try:
        name, span = text.split("=", 1)
        low, high = (float(v) for v in span.split(":", 1))
    except ValueError:
        raise InputError(f"range {text!r} is not allowed: write NAME=LOW:HIGH, e.g. x1=0.06:0.08") from None
    return name.strip(), low, high


def factors_from_frame(
    frame: pd.DataFrame,
    names: Sequence[str],
    *,
    coded: bool = False,
    ranges: Mapping[str, tuple[float, float]] | Sequence[str] | None = None,
    source: str = "design",
) -> list[Factor]:
    """Factors for the columns ``names``: low/high from ``ranges`` (name → (low, high) or
    ``"NAME=LOW:HIGH"`` strings) where given, else from the column's min/max in actual units, or
    −1/+1 when the columns are already coded (then the actual values equal the coded ones unless a
    range is given)."""
    if ranges is None:
        ranges = {}
    elif not isinstance(ranges, Mapping):
        parsed = [_parse_range(r) for r in ranges]
        ranges = {name: (low, high) for name, low, high in parsed}
    unknown = [n for n in ranges if n not in names]
    if unknown:
        raise InputError(f"{source}: range given for {unknown}, which are not factor columns {list(names)}")
    factors = []
    for name in names:
        if name in ranges:
            low, high = ranges[name]
        elif coded:
            low, high = -1.0, 1.0
        else:
            low, high = float(frame[name].min()), float(frame[name].max())
            if not high > low:
                raise InputError(
                    f"{source}: column {name!r} has the single value {low:g}; a factor needs at least "
                    "two levels (drop it with --factors or give its range)"
                )
        factors.append(Factor(name, float(low), float(high)))
    return factors
