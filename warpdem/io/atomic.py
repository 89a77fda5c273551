"""Files written atomically: the names of :mod:`warpdem.io.records`, where they are defined, kept
here for the modules that import them from ``warpdem.io.atomic``."""

from __future__ import annotations

from warpdem.io.records import atomic_file, default_file_mode, write_atomically

__all__ = ["atomic_file", "write_atomically", "default_file_mode"]
