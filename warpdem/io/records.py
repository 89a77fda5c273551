"""Run records: atomic file writes, JSON-ready data and the environment of a run.

* Atomic writes: a temporary file in the target's folder, renamed over the target when it is
  complete, so that a reader (or a killed writer) never sees half a file. The file gets the mode an
  ordinary ``open()`` would give it (0666 less the umask: 0644 with the usual umask 022);
  ``tempfile.mkstemp`` alone would leave it 0600, unreadable to the user's other accounts, a web
  server showing a report, or a cluster's workers. :func:`atomic_file` and
  :func:`write_atomically` for streams and text/bytes; :func:`save_figure` for a matplotlib
  figure (every ``savefig`` of warpdem goes through it); :func:`temporary_beside` and
  :func:`replace_atomically` for writers that need a file name (a USD layer).
* JSON: :func:`json_ready` (numpy scalars and arrays to Python, non-finite floats to None, paths to
  text) and :func:`write_json` (indented, atomic).
* Environment: :func:`versions` (warpdem, Warp, Python, platform) and :func:`run_environment`
  (those plus the device and the time-step facts of a simulation).
"""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import numpy as np

__all__ = [
    "atomic_file",
    "write_atomically",
    "save_figure",
    "default_file_mode",
    "temporary_beside",
    "replace_atomically",
    "json_ready",
    "write_json",
    "versions",
    "run_environment",
]


# -- atomic writes ------------------------------------------------------------------------------- #


def default_file_mode() -> int:
    """The mode ``open()`` gives a new file here: 0o666 less the process's umask."""
    try:
        with open("/proc/self/status") as f:  # Linux: read the umask without changing it
            for line in f:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def temporary_beside(path: str | os.PathLike, suffix: str = ".tmp") -> Path:
    """A fresh name for a temporary file in ``path``'s folder (created), nothing written there yet:
    for writers that create the file themselves; finish with :func:`replace_atomically`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    os.unlink(tmp)
    return Path(tmp)


def replace_atomically(
    tmp: str | os.PathLike, path: str | os.PathLike, write: Callable[[], object] | None = None
) -> Path:
    """Call ``write()`` (which completes the file ``tmp``) if given, then rename ``tmp`` over
    ``path``; on any error ``tmp`` is removed and the error raised. Returns ``path``."""
    tmp, path = Path(tmp), Path(path)
    try:
        if write is not None:
            write()
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    return path


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w", **open_kw) -> Iterator[IO]:
    """``with atomic_file(path) as f: f.write(...)``: ``f`` is a temporary file beside ``path``
    (``mode`` "w" text, UTF-8 unless told, or "wb"), renamed to ``path`` when the block ends without
    an error and removed when it raises. Creates the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if "b" not in mode:
            open_kw.setdefault("encoding", "utf-8")
        with os.fdopen(fd, mode, **open_kw) as f:
            yield f
        os.chmod(tmp, default_file_mode())
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    replace_atomically(tmp, path)


def write_atomically(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically; returns the path."""
    with atomic_file(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)
    return Path(path)


def save_figure(fig, path: str | os.PathLike, **savefig_kw) -> Path:
    """``fig.savefig(path, **savefig_kw)``, atomically: the picture is drawn into a temporary file
    beside ``path`` and renamed over it when complete (a reader never sees half a PNG; an error
    while drawing leaves neither file), with :func:`default_file_mode`. The format is
    ``savefig_kw["format"]``, else ``path``'s suffix (``.png``, ``.pdf``, ``.svg``, ...), else
    matplotlib's ``savefig.format``; unlike ``savefig``, no suffix is added to ``path``. Creates the
    folder; returns ``path``. The figure stays open (the caller closes it)."""
    path = Path(path)
    fmt = savefig_kw.pop("format", None) or path.suffix[1:].lower() or None
    with atomic_file(path, "wb") as f:
        fig.savefig(f, format=fmt, **savefig_kw)
    return path


# -- JSON ---------------------------------------------------------------------------------------- #


def json_ready(obj):
    """JSON-ready copy: numpy scalars and arrays to Python, non-finite floats to None, paths to
    text, tuples to lists, keys to text."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | os.PathLike, data: dict) -> Path:
    """Write :func:`json_ready` of ``data`` as indented JSON, atomically (world-readable, never
    half-written)."""
    path = Path(path)
    with atomic_file(path) as f:
        json.dump(json_ready(data), f, indent=1)
        f.write("\n")
    return path


# -- environment --------------------------------------------------------------------------------- #


def versions() -> dict:
    """``warpdem``, ``warp`` (``"not importable"`` if it is not), ``python`` and ``platform``
    versions (the usd-core version is :func:`warpdem.usd.usd_version`'s: only warpdem.usd imports
    ``pxr``)."""
    import warpdem

    out = {
        "warpdem": warpdem.__version__,
        "warp": "not importable",
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    try:
        import warp as wp

        out["warp"] = wp.config.version
    except Exception:  # noqa: BLE001 - the record says so instead
        pass
    return out


def run_environment(sim) -> dict:
    """Device, versions and time-step facts of a simulation ``sim``, for its run's record."""
    import warp as wp

    m = sim.model
    v = versions()
    return {
        "device": str(m.device),
        "device_name": getattr(wp.get_device(m.device), "name", str(m.device)),
        "warpdem_version": v["warpdem"],
        "warp_version": v["warp"],
        "python": v["python"],
        "platform": v["platform"],
        "dt_s": m.dt,
        "rayleigh_time_s": m.rayleigh_time,
        "hertz_time_s": m.hertz_time,
        "rolling_model": sim.scene.settings.rolling_model,
        "spheres": m.sphere_count,
        "bodies": m.body_count,
    }
