"""This machine's measured run times, kept across run caches: what a cost estimate falls back on
for a test that the command's own cache has never finished.

Every run a :class:`~warpdem.run.cache.RunCache` records as done appends one line to the ledger
(JSON lines: kind, wall_s, host, time). The ledger is ``$WARPDEM_COSTS`` when that is set
(``off`` switches it off), else ``warpdem/costs.jsonl`` in the user's cache folder
(``$XDG_CACHE_HOME`` or ``~/.cache``). A run's *kind* is what decides its cost: procedure, scene,
fidelity preset, device, the run's settings (its parameters whose names start with ``_`` or
that are named ``fidelity_overrides``, e.g. a piece count) and the names of the effects it enables;
the physical parameters and the effects' strengths are left out. Lookups keep the lines of this
host only (a home folder shared by a cluster's nodes holds every node's times) and take the median
of the newest :data:`RECENT` of a kind.

The ledger only ever informs an estimate: a ledger that cannot be read or written is ignored, and
it never changes a run's result or its cache key.
"""

from __future__ import annotations

import json
import math
import os
import socket
import statistics
import time
from pathlib import Path

__all__ = ["ENV", "RECENT", "ledger_path", "kind_of", "record", "lookup", "lookup_latest", "source_text"]

ENV = "WARPDEM_COSTS"
RECENT = 20
"""Newest runs of a kind whose median is its expected time (as :data:`warpdem.calib.cost.RECENT`)."""
MAX_BYTES = 2_000_000
"""Past this size the ledger is cut to its newest half on the next write."""


def ledger_path() -> Path | None:
    """The ledger file, or None when ``$WARPDEM_COSTS`` is ``off`` (or empty)."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "warpdem" / "costs.jsonl"


def source_text(runs: int) -> str:
    """How an estimate names a time taken from the ledger (``ledger: ...``, parsed by
    :meth:`warpdem.calib.cost.Estimate.text`)."""
    return f"ledger: this machine's {runs} newest runs of its kind in other caches"


def _settings(params) -> dict:
    return {k: params[k] for k in sorted(params) if k.startswith("_") or k == "fidelity_overrides"}


def kind_of(spec) -> str:
    """What a run's cost depends on: procedure, scene, fidelity, device, its settings and the
    names of the effects it enables (a calibration run's ``effects``)."""
    params = spec.params
    settings = _settings(params)
    effects = params.get("effects") if isinstance(params.get("effects"), list) else []
    names = sorted(e.get("name") for e in effects if isinstance(e, dict) and isinstance(e.get("name"), str))
    if names:
        settings["effects"] = names
    settings = json.dumps(settings, sort_keys=True, separators=(",", ":"), default=str)
    return f"{spec.procedure}|{spec.scene}|{spec.fidelity}|{spec.device}|{settings}"


def record(spec, wall_s, host: str | None = None) -> None:
    """Append one finished run's wall time; any error is swallowed (the ledger is advisory)."""
    path = ledger_path()
    if path is None or wall_s is None or not math.isfinite(float(wall_s)):
        return
    line = json.dumps(
        {
            "kind": kind_of(spec),
            "wall_s": float(wall_s),
            "host": host or socket.gethostname(),
            "t": time.time(),
        },
        separators=(",", ":"),
    )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_file() and path.stat().st_size > MAX_BYTES:
            from warpdem.io.records import atomic_file

            lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
            with atomic_file(path) as fh:
                fh.write("\n".join(lines[len(lines) // 2 :]) + "\n")
        with open(path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
    except OSError:
        return


def _entries(host: str | None):
    """(kind, time, wall_s) of the ledger's readable lines of ``host`` (this one by default); none
    without a readable ledger (torn or foreign lines are skipped)."""
    path = ledger_path()
    if path is None or not path.is_file():
        return
    host = host or socket.gethostname()
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return
    for ln in text.splitlines():
        try:
            e = json.loads(ln)
            k, w = e["kind"], float(e["wall_s"])
        except (ValueError, KeyError, TypeError):
            continue
        if isinstance(k, str) and e.get("host") == host and math.isfinite(w):
            yield k, float(e.get("t") or 0.0), w


def _median_of_newest(entries: list[tuple[float, float]]) -> tuple[float, int]:
    recent = [w for _, w in sorted(entries)[-RECENT:]]
    return statistics.median(recent), len(recent)


def lookup(kinds, host: str | None = None) -> dict[str, tuple[float, int]]:
    """kind -> (median wall_s of its newest :data:`RECENT` runs on this host, how many), for the
    ``kinds`` the ledger has; empty when there is no readable ledger."""
    kinds = set(kinds)
    found: dict[str, list[tuple[float, float]]] = {}
    for k, t, w in _entries(host) if kinds else ():
        if k in kinds:
            found.setdefault(k, []).append((t, w))
    return {k: _median_of_newest(v) for k, v in found.items()}


def lookup_latest(procedure: str, fidelity: str, device: str, host: str | None = None):
    """(median wall_s, runs, kind) of this host's newest runs of ``procedure`` at ``fidelity`` on
    ``device`` whatever their scene and settings: the kind whose newest run is the latest (what a
    study's plan, which knows no run's settings before it makes them, can ask); None without."""
    found: dict[str, list[tuple[float, float]]] = {}
    for k, t, w in _entries(host):
        parts = k.split("|", 4)
        if len(parts) == 5 and parts[0] == procedure and parts[2] == fidelity and parts[3] == device:
            found.setdefault(k, []).append((t, w))
    if not found:
        return None
    kind = max(found, key=lambda k: max(t for t, _ in found[k]))
    return (*_median_of_newest(found[kind]), kind)
