"""Measurements: the CSV format of ``calibration.md`` §2, loaded and validated.

One row per measured value::

    # units: moisture = % (dry basis); angle_deg = deg
    test,moisture,response,value,replicate
    cylinder_lift,52.13,angle_deg,37.92,1
    plate_draw,28.42,angle_deg,25.45,,            <- or with sd (and n) instead of replicate

Columns: ``test``, ``response``, ``value``, and ``replicate`` (an index) or ``sd`` (the standard
deviation of one measurement, optional ``n``: how many it averages) on each row; every other column
is a condition (moisture, cylinder diameter, measuring point, ...), numeric, empty where it does not
apply. ``note`` / ``source`` columns are free text. Lines starting with ``#`` are comments; a
``# units:`` comment states the units (they may also be in the column names).

The moisture is the condition ``moisture``, in percent on a dry basis (the paper's Eq. 1), which
the catalogue's moisture laws read; a column ``moisture_pct`` or ``moisture_%`` is read as
``moisture`` (:data:`CONDITION_ALIASES`; a file with both is refused). A model specification that
reads a condition the file does not have is refused when the two meet
(:func:`warpdem.calib.spec_check.check_measured_conditions`).

:func:`summarize` gives one row per condition: the mean, the replicate sd, n, and the uncertainty of
the mean u = sd / sqrt(n).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from warpdem.errors import InputError

__all__ = [
    "KNOWN_TESTS",
    "KNOWN_RESPONSES",
    "RESERVED",
    "CONDITION_ALIASES",
    "Measurements",
    "load_measurements",
    "summarize",
]

KNOWN_TESTS = ("cylinder_lift", "plate_draw", "throwing", "throw_test", "drop_test")
"""Tests warpdem knows; a model specification adds its own."""
KNOWN_RESPONSES = (
    "angle_deg",
    "uniformity_pct",
    "throw_distance_m",
    "restitution_stalk",
    "restitution_steel",
)
"""Responses warpdem knows; a model specification adds its own."""
RESERVED = ("test", "response", "value", "replicate", "sd", "n", "note", "source")
"""Columns that are not conditions."""
CONDITION_ALIASES = {"moisture_pct": "moisture", "moisture_%": "moisture"}
"""Column names read as another condition's: lab files often say ``moisture_pct``; the moisture
laws read ``moisture`` (percent, dry basis)."""


@dataclass
class Measurements:
    """A validated measurement table: ``frame`` (one row per value) and its condition columns."""

    path: Path | None
    frame: object
    """pandas DataFrame: test, conditions..., response, value, replicate, sd, n."""
    conditions: list[str]
    """Condition columns, in file order."""
    units: dict[str, str] = field(default_factory=dict)
    comments: list[str] = field(default_factory=list)
    columns: list[str] = field(default_factory=list)
    """The header as the file writes it (before :data:`CONDITION_ALIASES`)."""
    aliases: dict[str, str] = field(default_factory=dict)
    """Columns read under another name: ``{"moisture_pct": "moisture"}``."""

    def summary(self):
        return summarize(self)

    def tests(self) -> list[str]:
        return sorted(set(self.frame["test"]))

    def subset(self, tests=None):
        """A copy holding only the rows of ``tests``."""
        keep = self.frame["test"].isin(list(tests)) if tests is not None else slice(None)
        return Measurements(
            self.path,
            self.frame[keep].reset_index(drop=True),
            self.conditions,
            self.units,
            self.comments,
            self.columns,
            self.aliases,
        )


def load_measurements(path: str | Path, *, tests=None, responses=None) -> Measurements:
    """Read and validate a measurement CSV.

    ``tests``, ``responses``: the allowed names (default: :data:`KNOWN_TESTS` /
    :data:`KNOWN_RESPONSES`, plus those a model specification simulates). Raises
    :class:`~warpdem.errors.InputError` naming the file, the line, the column, the value and what is
    allowed."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such measurement file")
    tests = tuple(tests) if tests is not None else KNOWN_TESTS
    responses = tuple(responses) if responses is not None else KNOWN_RESPONSES
    text = path.read_text().splitlines()
    comments, data, lineno = [], [], []
    for i, line in enumerate(text, start=1):
        if line.lstrip().startswith("#"):
            comments.append(line.lstrip()[1:].strip())
        elif line.strip():
            data.append(line)
            lineno.append(i)
    if not data:
        raise InputError(f"{path}: no header row (expected columns test, response, value, replicate or sd)")
    reader = csv.reader(data)
    header = [h.strip() for h in next(reader)]
    rows = list(reader)
    where = f"{path}"
    for col in ("test", "response", "value"):
        if col not in header:
            raise InputError(f"{where}, line {lineno[0]}: the column {col!r} is missing (header: {header})")
    if "replicate" not in header and "sd" not in header:
        raise InputError(
            f"{where}, line {lineno[0]}: neither a 'replicate' nor an 'sd' column: each row needs a "
            "replicate index or the standard deviation of its value"
        )
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise InputError(f"{where}, line {lineno[0]}: column {dupes[0]!r} appears twice")
    columns, aliases = list(header), {}
    for k, h in enumerate(header):
        if h in CONDITION_ALIASES:
            canonical = CONDITION_ALIASES[h]
            if canonical in header:
                raise InputError(
                    f"{where}, line {lineno[0]}: columns {h!r} and {canonical!r}: {h!r} is read as "
                    f"{canonical!r}, so the file gives it twice; keep one of them"
                )
            header[k] = canonical
            aliases[h] = canonical
    conditions = [h for h in header if h not in RESERVED]
    shown = {canonical: alias for alias, canonical in aliases.items()}  # the file's own names
    records = []
    for r, line in zip(rows, lineno[1:]):
        at = f"{where}, line {line}"
        if len(r) != len(header):
            raise InputError(f"{at}: {len(r)} fields, the header has {len(header)}")
        row = dict(zip(header, (v.strip() for v in r)))
        rec = {}
        if row["test"] not in tests:
            raise InputError(
                f"{at}, column 'test': {row['test']!r} is not a known test; allowed: {list(tests)}"
            )
        if row["response"] not in responses:
            raise InputError(
                f"{at}, column 'response': {row['response']!r} is not a known response; "
                f"allowed: {list(responses)}"
            )
        rec["test"], rec["response"] = row["test"], row["response"]
        rec["value"] = _number(row["value"], at, "value", "a finite number")
        for c in conditions:
            rec[c] = _number(
                row[c], at, shown.get(c, c), "a number (empty where the condition does not apply)", empty=True
            )
        rep = row.get("replicate", "")
        sd = row.get("sd", "")
        if rep == "" and sd == "":
            raise InputError(f"{at}, columns 'replicate'/'sd': both empty; give a replicate index or an sd")
        rec["replicate"] = _number(rep, at, "replicate", "an integer index", empty=True)
        if not math.isnan(rec["replicate"]) and rec["replicate"] != int(rec["replicate"]):
            raise InputError(f"{at}, column 'replicate': {rep!r} is not allowed: expected an integer index")
        rec["sd"] = _number(sd, at, "sd", "a number >= 0", empty=True)
        if rec["sd"] < 0:
            raise InputError(f"{at}, column 'sd': {sd!r} is not allowed: a standard deviation must be >= 0")
        rec["n"] = _number(row.get("n", ""), at, "n", "an integer >= 1", empty=True)
        if not math.isnan(rec["n"]) and (rec["n"] < 1 or rec["n"] != int(rec["n"])):
            raise InputError(f"{at}, column 'n': {row['n']!r} is not allowed: expected an integer >= 1")
        if not math.isnan(rec["replicate"]) and not math.isnan(rec["sd"]):
            raise InputError(f"{at}: both a replicate index and an sd; give one of them")
        records.append(rec)
    if not records:
        raise InputError(f"{where}: no measurement rows")
    _check_blank_conditions(records, conditions, lineno[1:], where, shown)
    frame = pd.DataFrame(records, columns=["test", *conditions, "response", "value", "replicate", "sd", "n"])
    units = _units(comments)
    for alias, canonical in aliases.items():
        if alias in units:
            units.setdefault(canonical, units.pop(alias))
    return Measurements(path, frame, conditions, units, comments, columns, aliases)


def _check_blank_conditions(
    records: list[dict], conditions: list[str], lines: list[int], where: str, shown: dict | None = None
) -> None:
    """A condition left blank on one row of a test and response but given on its other rows is a
    missing value, not "does not apply": InputError naming the line and the column (``shown``: the
    file's name of an aliased column)."""
    for c in conditions:
        col = (shown or {}).get(c, c)
        given: dict[tuple, int] = {}
        for rec, line in zip(records, lines):
            if not math.isnan(rec[c]):
                given.setdefault((rec["test"], rec["response"]), line)
        for rec, line in zip(records, lines):
            key = (rec["test"], rec["response"])
            if math.isnan(rec[c]) and key in given:
                raise InputError(
                    f"{where}, line {line}, column {col!r}: blank, but the other {rec['test']} / "
                    f"{rec['response']} rows give a {c} (line {given[key]}); expected a number"
                )


def _number(text: str, at: str, column: str, allowed: str, empty: bool = False) -> float:
    if text == "":
        if empty:
            return math.nan
        raise InputError(f"{at}, column {column!r}: empty; expected {allowed}")
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{at}, column {column!r}: {text!r} is not allowed: expected {allowed}") from None
    if not math.isfinite(v):
        raise InputError(f"{at}, column {column!r}: {text!r} is not allowed: expected {allowed}")
    return v


def _units(comments: list[str]) -> dict[str, str]:
    out = {}
    for c in comments:
        if c.lower().startswith("units:"):
            for part in c[6:].split(";"):
                if "=" in part:
                    k, v = part.split("=", 1)
                    out[k.strip()] = v.strip()
    return out


def summarize(meas: Measurements, *, pool: bool = True):
    """One row per condition (test, conditions, response): ``n``, ``mean``, ``sd`` (replicate sd, or
    the given sd), ``u`` (uncertainty of the mean: sd / sqrt(n); for replicated conditions, with
    ``pool``, the replicate sd pooled over the conditions of the same test and response).

    Replicate rows are averaged; rows with an sd are means of ``n`` (default 1) measurements. A
    condition with a single replicate and no sd cannot give an uncertainty: InputError."""
    import pandas as pd

    f = meas.frame
    keys = ["test", *meas.conditions, "response"]
    out = []
    for key, g in f.groupby(keys, sort=False, dropna=False):
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        reps = g[~g["replicate"].isna()]
        given = g[g["replicate"].isna()]
        if len(reps) and len(given):
            raise InputError(f"{meas.path}: condition {row} mixes replicate rows and sd rows")
        if len(reps):
            n = len(reps)
            if n < 2:
                raise InputError(
                    f"{meas.path}: condition {row} has a single replicate and no sd: "
                    "its uncertainty is unknown"
                )
            mean = float(reps["value"].mean())
            sd = float(reps["value"].std(ddof=1))
        else:
            if len(given) > 1:
                raise InputError(f"{meas.path}: condition {row} is given {len(given)} times with an sd")
            n = int(given["n"].iloc[0]) if not math.isnan(given["n"].iloc[0]) else 1
            mean = float(given["value"].iloc[0])
            sd = float(given["sd"].iloc[0])
        row.update(n=n, mean=mean, sd=sd, u=sd / math.sqrt(n), _replicated=bool(len(reps)))
        out.append(row)
    frame = pd.DataFrame(out)
    if pool:
        # pure error pooled per test and response: an sd from 3 replicates is itself uncertain by
        # ~50 %, and chi^2 over such sds has a heavy tail
        for _, g in frame[frame["_replicated"]].groupby(["test", "response"]):
            pooled = math.sqrt(float(np.sum((g["n"] - 1) * g["sd"] ** 2) / np.sum(g["n"] - 1)))
            frame.loc[g.index, "u"] = pooled / np.sqrt(g["n"].to_numpy(float))
    frame = frame.drop(columns="_replicated")
    for c in meas.conditions:
        frame[c] = frame[c].astype(float)
    frame = frame.sort_values(["test", *meas.conditions], kind="stable").reset_index(drop=True)
    # where the rows came from, for the messages of what reads them (kept by pandas' row selections)
    frame.attrs["source"] = str(meas.path) if meas.path is not None else "the measurements"
    frame.attrs["columns"] = list(meas.columns) or ["test", *meas.conditions, "response", "value"]
    frame.attrs["aliases"] = dict(meas.aliases)
    return frame


def write_measurements(path: str | Path, rows: list[dict], conditions: list[str], comments=()) -> Path:
    """Write rows (test, conditions..., response, value, replicate or sd) in the §2 format."""
    from warpdem.io.records import atomic_file

    path = Path(path)
    cols = ["test", *conditions, "response", "value", "replicate", "sd"]
    with atomic_file(path, "w", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c, "")) for c in cols])
    return path


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    if isinstance(v, np.integer):
        return int(v)
    return v
