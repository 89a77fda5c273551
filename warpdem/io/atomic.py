"""Files written atomically: a temporary file in the target's folder, renamed over the target when
it is complete, so that a reader (or a killed writer) never sees half a file. The file gets the
mode an ordinary ``open()`` would give it (0666 less the umask: 0644 with the usual umask 022);
``tempfile.mkstemp`` alone would leave it 0600, unreadable to the user's other accounts, a web
server showing a report, or a cluster's workers."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

__all__ = ["atomic_file", "write_atomically", "default_file_mode"]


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
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_atomically(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically; returns the path."""
    with atomic_file(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)
    return Path(path)
