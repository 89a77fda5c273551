"""The run cache: an embedded SQLite database (one row per run key) plus one folder per run.

Layout under the cache root::

    runs.sqlite                 one row per run: status, spec, result, error, times, host, device
    runs/<key[:16]>/            a finished run's files (the procedure's, plus warpdem-run.json)
    runs/<key[:16]>.failed/     what a failed run had written, kept for diagnosis
    runs/.tmp-<key[:16]>-<tok>  a run in progress (its procedure writes here)

The database is the truth: a run is finished exactly when its row says ``done``. Its folder is put
in place (a rename of the staging folder) before that row is committed, in the same write
transaction, so a killed process never leaves a ``done`` run without its files, and a folder whose
row is not ``done`` is a leftover that the next attempt replaces.

Several processes may share one cache (WAL mode, ``BEGIN IMMEDIATE`` for every claim and finish).
A process claims a run by marking it ``running`` with its host, pid and a lease that a heartbeat
renews; a ``running`` row is stale, and may be claimed again, when its lease has expired or when
its owner's pid is gone on this host. SQLite needs a local file system: put the cache on a local
disk, not on NFS.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import sqlite3
import time
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from warpdem.errors import InputError
from warpdem.run.spec import RunSpec

__all__ = ["RunCache", "RunRecord", "Owner", "STATUSES"]

STATUSES = ("pending", "running", "done", "failed")
RECORD_FILE = "warpdem-run.json"
"""Written into every finished run folder: the spec and the result, so a copied folder says what it is."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    key       TEXT PRIMARY KEY,
    status    TEXT NOT NULL CHECK (status IN ('pending', 'running', 'done', 'failed')),
    spec      TEXT NOT NULL,
    result    TEXT,
    error     TEXT,
    traceback TEXT,
    attempts  INTEGER NOT NULL DEFAULT 0,
    created   REAL NOT NULL,
    started   REAL,
    finished  REAL,
    wall_s    REAL,
    host      TEXT,
    pid       INTEGER,
    owner     TEXT,
    lease     REAL,
    device    TEXT
);
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
INSERT OR IGNORE INTO meta (name, value) VALUES ('schema', 'warpdem.run.cache/1');
"""


@dataclass(frozen=True)
class Owner:
    """Who runs a claimed run: this host and process, and a token per :func:`run_all` call."""

    host: str
    pid: int
    token: str

    @classmethod
    def current(cls) -> Owner:
        return cls(socket.gethostname(), os.getpid(), uuid.uuid4().hex)


@dataclass
class RunRecord:
    """A run as the cache knows it."""

    key: str
    """The spec's content hash."""
    spec: RunSpec
    status: str
    """``pending``, ``running``, ``done`` or ``failed``."""
    result: dict | None = None
    """What the procedure returned (``done`` only)."""
    error: str | None = None
    """``"ExceptionType: message"`` of the last failure (``failed`` only)."""
    traceback: str | None = None
    attempts: int = 0
    """How many times the run was started."""
    started: float | None = None
    """Unix time the procedure started [s]."""
    finished: float | None = None
    """Unix time it returned or failed [s]."""
    wall_s: float | None = None
    """Duration of the procedure call [s]."""
    host: str | None = None
    """Machine that ran it."""
    device: str | None = None
    run_dir: Path | None = None
    """The run's folder: its files when ``done``, what it left when ``failed`` (or None)."""
    cached: bool = False
    """True when this :func:`run_all` call took it from the cache instead of computing it."""

    @property
    def ok(self) -> bool:
        return self.status == "done"

    @property
    def message(self) -> str:
        """First line of the error (empty for a finished run)."""
        return (self.error or "").splitlines()[0] if self.error else ""


def _retry_locked(fn, path: Path, timeout_s: float = 60.0):
    """``fn()``, retried while the database is locked: switching a new database to WAL takes an
    exclusive lock and fails at once, without SQLite's busy wait, when several processes open
    the cache at the same moment."""
    deadline = time.monotonic() + timeout_s
    delay = 0.01
    while True:
        try:
            return fn()
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(delay)
            delay = min(delay * 2, 0.5)


def _pid_alive(pid: int) -> bool:
    if os.name == "nt":  # os.kill(pid, 0) would terminate the process there: trust the lease
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


class RunCache:
    """Run cache rooted at a folder (created if needed; ``create=False``: an InputError when the
    folder holds no cache); see the module docstring for the layout.

    ``lease_s`` is how long a claim stays valid without a heartbeat [s]; a process renews its
    claims every ``lease_s / 4``.
    """

    def __init__(self, root: str | Path, *, lease_s: float = 60.0, create: bool = True):
        self.root = Path(root)
        self.lease_s = float(lease_s)
        self.runs_dir = self.root / "runs"
        self.db_path = self.root / "runs.sqlite"
        if not create and not self.db_path.is_file():
            what = "no such folder" if not self.root.exists() else "no runs.sqlite in it"
            raise InputError(
                f"{self.root}: not a run cache ({what}); a run cache is a folder with runs.sqlite and "
                "runs/: a study's is OUT/cache (out/<study>-<fidelity>/cache), compare's, diagnose's "
                "and calibrate's the spec's [model] cache (default: runs/ next to the spec) or --cache"
            )
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self._conn = self.connect()
        _retry_locked(lambda: self._conn.executescript(_SCHEMA), self.db_path)

    def __repr__(self) -> str:
        return f"RunCache({str(self.root)!r})"

    # --- connection -------------------------------------------------------------------------

    def connect(self) -> sqlite3.Connection:
        """A new connection to the database (one per thread: sqlite3 connections are not shared)."""
        try:
            conn = sqlite3.connect(self.db_path, timeout=60.0, isolation_level=None)
            conn.row_factory = sqlite3.Row
            _retry_locked(lambda: conn.execute("PRAGMA journal_mode=WAL"), self.db_path)
            conn.execute("PRAGMA synchronous=NORMAL")
        except sqlite3.DatabaseError as exc:
            raise InputError(f"{self.db_path}: cannot open the run cache database ({exc})") from exc
        return conn

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> RunCache:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction, taking the database's write lock at once."""
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    # --- folders ----------------------------------------------------------------------------

    def run_dir(self, key: str) -> Path:
        """Folder of a finished run."""
        return self.runs_dir / key[:16]

    def failed_dir(self, key: str) -> Path:
        """Folder holding what a failed run left."""
        return self.runs_dir / f"{key[:16]}.failed"

    def stage(self, key: str) -> Path:
        """A fresh, empty folder for one attempt at ``key`` (the procedure's ``out_dir``)."""
        path = self.runs_dir / f".tmp-{key[:16]}-{uuid.uuid4().hex[:8]}"
        path.mkdir()
        return path

    def _clear_leftovers(self, key: str) -> None:
        """Remove folders of earlier unfinished attempts at ``key`` (the caller holds the claim)."""
        for path in self.runs_dir.glob(f".tmp-{key[:16]}-*"):
            shutil.rmtree(path, ignore_errors=True)
        shutil.rmtree(self.run_dir(key), ignore_errors=True)

    # --- reading ----------------------------------------------------------------------------

    def _record(self, row: sqlite3.Row) -> RunRecord:
        key, status = row["key"], row["status"]
        run_dir = None
        if status == "done":
            run_dir = self.run_dir(key)
        elif status == "failed" and self.failed_dir(key).is_dir():
            run_dir = self.failed_dir(key)
        return RunRecord(
            key=key,
            spec=RunSpec.from_dict(json.loads(row["spec"])),
            status=status,
            result=json.loads(row["result"]) if row["result"] is not None else None,
            error=row["error"],
            traceback=row["traceback"],
            attempts=row["attempts"],
            started=row["started"],
            finished=row["finished"],
            wall_s=row["wall_s"],
            host=row["host"],
            device=row["device"],
            run_dir=run_dir,
        )

    def get(self, spec_or_key: RunSpec | str) -> RunRecord | None:
        """The record of a run, or None when the cache has never seen it."""
        key = spec_or_key.key() if isinstance(spec_or_key, RunSpec) else spec_or_key
        row = self._conn.execute("SELECT * FROM runs WHERE key = ?", (key,)).fetchone()
        return self._record(row) if row is not None else None

    def lookup(self, keys: Iterable[str]) -> dict[str, RunRecord]:
        """Records of those ``keys`` the cache knows."""
        out = {}
        for key in keys:
            row = self._conn.execute("SELECT * FROM runs WHERE key = ?", (key,)).fetchone()
            if row is not None:
                out[key] = self._record(row)
        return out

    def records(self, status: str | None = None) -> list[RunRecord]:
        """All records (or those with ``status``), oldest first."""
        if status is None:
            rows = self._conn.execute("SELECT * FROM runs ORDER BY created, key").fetchall()
        else:
            if status not in STATUSES:
                raise InputError(f"status = {status!r} is not allowed: expected one of {STATUSES}")
            rows = self._conn.execute(
                "SELECT * FROM runs WHERE status = ? ORDER BY created, key", (status,)
            ).fetchall()
        return [self._record(r) for r in rows]

    def to_frame(self):
        """The run inventory as a pandas DataFrame: one row per run with its status, procedure,
        scene, fidelity, seed, device, host, times, attempts, error and parameters (``param.*``)."""
        import pandas as pd

        rows = []
        for rec in self.records():
            s = rec.spec
            row = {
                "key": rec.key,
                "status": rec.status,
                "procedure": s.procedure,
                "scene": s.scene,
                "fidelity": s.fidelity,
                "seed": s.seed,
                "device": rec.device or s.device,
                "host": rec.host,
                "started": pd.to_datetime(rec.started, unit="s") if rec.started else pd.NaT,
                "finished": pd.to_datetime(rec.finished, unit="s") if rec.finished else pd.NaT,
                "wall_s": rec.wall_s if rec.wall_s is not None else math.nan,
                "attempts": rec.attempts,
                "error": rec.message,
                "code_version": s.code_version,
            }
            row.update({f"param.{k}": v for k, v in s.params.items()})
            rows.append(row)
        return pd.DataFrame(rows)

    def find(self, prefix: str) -> list[RunRecord]:
        """The records whose key starts with ``prefix`` (hex digits, any case), oldest first: one
        for a unique prefix, none for an unknown one. An InputError when ``prefix`` is not hex."""
        text = str(prefix).strip().lower()
        if not text or any(c not in "0123456789abcdef" for c in text):
            raise InputError(
                f"run key {prefix!r} is not allowed: expected hex digits, a run's key or the start of "
                "one (as warpdem runs list prints it)"
            )
        rows = self._conn.execute(
            "SELECT * FROM runs WHERE substr(key, 1, ?) = ? ORDER BY created, key", (len(text), text)
        ).fetchall()
        return [self._record(r) for r in rows]

    def counts(self) -> dict[str, int]:
        """How many runs the cache holds per status (every status, zeros included)."""
        rows = self._conn.execute("SELECT status, COUNT(*) AS n FROM runs GROUP BY status").fetchall()
        out = dict.fromkeys(STATUSES, 0)
        out.update({r["status"]: r["n"] for r in rows})
        return out

    def clear(self, statuses: Iterable[str] = STATUSES) -> tuple[list[RunRecord], list[RunRecord]]:
        """Remove the runs with one of ``statuses`` (rows and folders) so that they are computed
        again when next asked for. Returns ``(removed, kept)``: ``kept`` are the ``running`` runs a
        live process holds, which are left alone (removing one would lose its result).

        Safe against a killed process and against other processes using the cache: under the
        database's write lock the runs' folders are renamed into a trash folder (one atomic rename
        each) and their rows deleted, in one transaction; the trash is deleted after the commit. A
        process killed on the way leaves either every run as it was or rows gone and a
        ``runs/.trash-*`` folder, which the next clear deletes."""
        wanted = list(dict.fromkeys(statuses))
        for status in wanted:
            if status not in STATUSES:
                raise InputError(f"status = {status!r} is not allowed: expected one of {STATUSES}")
        now = time.time()
        trash = self.runs_dir / f".trash-{uuid.uuid4().hex[:12]}"
        moved: list[tuple[Path, Path]] = []
        removed: list[RunRecord] = []
        kept: list[RunRecord] = []
        with self._write() as conn:
            marks = ",".join("?" * len(wanted))
            rows = conn.execute(
                f"SELECT * FROM runs WHERE status IN ({marks}) ORDER BY created, key", wanted
            ).fetchall()
            try:
                for left in sorted(self.runs_dir.glob(".trash-*")):  # a killed clear's: no clear holds it now
                    trash.mkdir(exist_ok=True)
                    os.replace(left, trash / left.name)
                    moved.append((trash / left.name, left))
                for row in rows:
                    rec = self._record(row)
                    if row["status"] == "running" and not self._stale(row, now):
                        kept.append(rec)
                        continue
                    key = row["key"]
                    folders = [self.run_dir(key), self.failed_dir(key)]
                    folders += sorted(self.runs_dir.glob(f".tmp-{key[:16]}-*"))
                    for folder in folders:
                        if folder.exists():
                            trash.mkdir(exist_ok=True)
                            dest = trash / folder.name
                            os.replace(folder, dest)
                            moved.append((dest, folder))
                    conn.execute("DELETE FROM runs WHERE key = ?", (key,))
                    removed.append(rec)
            except BaseException:
                for dest, folder in reversed(moved):  # the transaction rolls back: so do the folders
                    os.replace(dest, folder)
                raise
        shutil.rmtree(trash, ignore_errors=True)
        return removed, kept

    def forget(self, spec_or_key: RunSpec | str) -> bool:
        """Delete a run's row and folders, so that it is computed again; True if it existed."""
        key = spec_or_key.key() if isinstance(spec_or_key, RunSpec) else spec_or_key
        with self._write() as conn:
            gone = conn.execute("DELETE FROM runs WHERE key = ?", (key,)).rowcount > 0
            self._clear_leftovers(key)
            shutil.rmtree(self.failed_dir(key), ignore_errors=True)
        return gone

    # --- the claim protocol (used by warpdem.run.executors) ---------------------------------

    def add_pending(self, specs: Iterable[RunSpec]) -> None:
        """Register runs a study means to do (rows the cache does not have yet become ``pending``)."""
        now = time.time()
        with self._write() as conn:
            conn.executemany(
                "INSERT OR IGNORE INTO runs (key, status, spec, created, device) "
                "VALUES (?, 'pending', ?, ?, ?)",
                [(s.key(), json.dumps(s.to_dict()), now, s.device) for s in specs],
            )

    def _stale(self, row: sqlite3.Row, now: float) -> bool:
        if row["lease"] is None or row["lease"] < now:
            return True
        return row["host"] == socket.gethostname() and not _pid_alive(row["pid"])

    def claim(
        self, spec: RunSpec, owner: Owner, *, retry_failed: bool = False
    ) -> tuple[str, RunRecord | None]:
        """Try to take ``spec`` for running. Returns ``("claimed", None)``; ``("done", record)`` or
        ``("failed", record)`` when it is finished (failed runs are claimed again only with
        ``retry_failed``); ``("busy", record)`` when a live process is running it."""
        key, now = spec.key(), time.time()
        with self._write() as conn:
            row = conn.execute("SELECT * FROM runs WHERE key = ?", (key,)).fetchone()
            if row is not None:
                status = row["status"]
                if status == "done" or (status == "failed" and not retry_failed):
                    return status, self._record(row)
                if status == "running" and not self._stale(row, now):
                    return "busy", self._record(row)
            conn.execute(
                "INSERT INTO runs (key, status, spec, created, attempts) VALUES (?, 'running', ?, ?, 0) "
                "ON CONFLICT(key) DO UPDATE SET status = 'running'",
                (key, json.dumps(spec.to_dict()), now),
            )
            conn.execute(
                "UPDATE runs SET attempts = attempts + 1, started = ?, host = ?, pid = ?, owner = ?, "
                "lease = ?, device = ? WHERE key = ?",
                (now, owner.host, owner.pid, owner.token, now + self.lease_s, spec.device, key),
            )
            self._clear_leftovers(key)
        return "claimed", None

    def renew(self, owner: Owner, conn: sqlite3.Connection | None = None) -> None:
        """Extend the lease of every run ``owner`` is running (the heartbeat calls this)."""
        (conn or self._conn).execute(
            "UPDATE runs SET lease = ? WHERE owner = ? AND status = 'running'",
            (time.time() + self.lease_s, owner.token),
        )

    def release(self, keys: Iterable[str], owner: Owner, staging: Iterable[Path] = ()) -> None:
        """Give unfinished claims back (``pending``) and remove their staging folders: what an
        interrupted :func:`run_all` does on its way out."""
        keys = list(keys)
        with self._write() as conn:
            conn.executemany(
                "UPDATE runs SET status = 'pending', owner = NULL, lease = NULL "
                "WHERE key = ? AND owner = ? AND status = 'running'",
                [(k, owner.token) for k in keys],
            )
        for path in staging:
            shutil.rmtree(path, ignore_errors=True)

    def finish(self, spec: RunSpec, owner: Owner, staging: Path, outcome: dict[str, Any]) -> RunRecord | None:
        """Record an attempt's ``outcome`` (see ``warpdem.run.executors.execute``).

        Done: the staging folder becomes the run folder, then the row says ``done``, in one write
        transaction. Failed: the staging folder (if the procedure wrote anything) becomes
        ``<key>.failed``, the row keeps the error. Returns the record, or None when the claim was
        lost to another process that is still running the run (this attempt is then discarded).
        """
        key = spec.key()
        if outcome["ok"]:
            record = {"key": key, "spec": spec.to_dict(), "result": json.loads(outcome["result"])}
            (staging / RECORD_FILE).write_text(json.dumps(record, indent=2, sort_keys=True))
        with self._write() as conn:
            row = conn.execute("SELECT * FROM runs WHERE key = ?", (key,)).fetchone()
            if row is None or row["owner"] != owner.token or row["status"] != "running":
                shutil.rmtree(staging, ignore_errors=True)
                if row is not None and row["status"] in ("done", "failed"):
                    return self._record(row)
                return None
            common = (outcome["started"], outcome["finished"], outcome["wall_s"], outcome["host"])
            if outcome["ok"]:
                final = self.run_dir(key)
                shutil.rmtree(final, ignore_errors=True)
                shutil.rmtree(self.failed_dir(key), ignore_errors=True)
                os.replace(staging, final)
                conn.execute(
                    "UPDATE runs SET status = 'done', result = ?, error = NULL, traceback = NULL, "
                    "started = ?, finished = ?, wall_s = ?, host = ?, owner = NULL, lease = NULL "
                    "WHERE key = ?",
                    (outcome["result"], *common, key),
                )
            else:
                failed = self.failed_dir(key)
                shutil.rmtree(failed, ignore_errors=True)
                if staging.is_dir() and any(staging.iterdir()):
                    os.replace(staging, failed)
                else:
                    shutil.rmtree(staging, ignore_errors=True)
                conn.execute(
                    "UPDATE runs SET status = 'failed', result = NULL, error = ?, traceback = ?, "
                    "started = ?, finished = ?, wall_s = ?, host = ?, owner = NULL, lease = NULL "
                    "WHERE key = ?",
                    (outcome["error"], outcome.get("traceback"), *common, key),
                )
            row = conn.execute("SELECT * FROM runs WHERE key = ?", (key,)).fetchone()
        if outcome["ok"]:
            from warpdem.run import costs

            costs.record(spec, outcome["wall_s"], outcome["host"])
        return self._record(row)
