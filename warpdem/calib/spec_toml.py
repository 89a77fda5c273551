"""Writing a model specification back as TOML (a calibrated spec, a spec with an added effect):
the subset of TOML the specifications use (scalars, arrays, inline tables, tables, arrays of
tables), without a third-party writer.
"""

from __future__ import annotations

import math

__all__ = ["dump_toml"]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def dump_toml(doc: dict) -> str:
    """TOML text of ``doc``: top-level scalars, tables of scalars / inline tables, one level of
    sub-tables, and arrays of tables."""
    lines: list[str] = []

    def table(prefix: str, body: dict):
        scalars = {k: v for k, v in body.items() if not (isinstance(v, dict) and _has_tables(v))}
        subs = {k: v for k, v in body.items() if k not in scalars}
        lines.append(f"[{prefix}]")
        lines.extend(f"{_key(k)} = {_toml_value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in subs.items():
            table(f"{prefix}.{_key(k)}", v)

    for k, v in doc.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"[[{_key(k)}]]")
                lines.extend(f"{_key(a)} = {_toml_value(b)}" for a, b in item.items())
                lines.append("")
        elif isinstance(v, dict):
            table(_key(k), v)
        else:
            lines.insert(0, f"{_key(k)} = {_toml_value(v)}")
    return "\n".join(lines).rstrip() + "\n"


def _has_tables(d: dict) -> bool:
    """Whether a dict is written as a [table] (it holds dicts of dicts) rather than inline."""
    return any(isinstance(v, dict) for v in d.values()) and any(
        isinstance(v, dict) and any(isinstance(x, (dict, list)) for x in v.values()) or len(d) > 3
        for v in d.values()
    )
