"""What kind of run a run folder holds, read from its record, so an instrument can measure it the
way its test does or refuse a run it does not apply to.

A procedure's run folder holds ``result.json`` with ``"procedure"`` (``cylinder_lift``,
``plate_draw``, ``drop_test``, ``throw_test``) or, for the throwing test, ``"test": "throwing"``;
a ``warpdem simulate`` folder holds ``run.json`` (the scene, no test). Reading only: nothing here
writes, and nothing touches the engine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from warpdem.errors import InputError

__all__ = ["RunRecord", "read_run_record", "THROWING_TESTS"]

THROWING_TESTS = ("throwing",)
"""Record kinds whose landings are a throwing machine's spread (the throwing uniformity's input)."""


@dataclass(frozen=True)
class RunRecord:
    """The record of a run folder."""

    kind: str | None
    """The procedure or test that made the run (``"plate_draw"``, ``"throwing"``, ...); None for a
    plain simulation or a record that names none."""
    path: Path
    """The record file (``result.json`` or ``run.json``)."""
    data: dict
    """Its content."""

    @property
    def where(self) -> str:
        """Where the kind was read, for messages: ``result.json: "procedure": "plate_draw"``."""
        key = "procedure" if "procedure" in self.data else "test"
        return f'{self.path.name}: "{key}": "{self.kind}"' if self.kind else self.path.name


def read_run_record(run) -> RunRecord | None:
    """The record of the run folder ``run`` (or of the folder holding a ``frames.npz`` given), or
    None when it has neither ``result.json`` nor ``run.json``; an unreadable record is an
    :class:`InputError` naming the file."""
    folder = Path(run)
    if folder.suffix == ".npz":
        folder = folder.parent
    for name in ("result.json", "run.json"):
        path = folder / name
        if not path.is_file():
            continue
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: not a readable run record ({exc}); expected warpdem's JSON") from None
        if not isinstance(data, dict):
            raise InputError(f"{path}: holds a {type(data).__name__}, expected a JSON object (a run record)")
        kind = data.get("procedure", data.get("test"))
        return RunRecord(kind=str(kind) if kind is not None else None, path=path, data=data)
    return None
