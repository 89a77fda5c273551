"""Progress of a batch of runs: a tqdm bar on a terminal, one plain line per finished run.

The bar counts finished runs (cached ones included, as its starting value, so that tqdm's ETA
is the rate of the runs computed now); its postfix says how many are running, came from the
cache and failed. Off a terminal (CI logs) the bar is off and only the lines are printed. Every
line also goes to the ``warpdem.run`` logger.
"""

from __future__ import annotations

import logging
import sys
from typing import IO

from warpdem.run.cache import RunRecord

__all__ = ["Progress"]

logger = logging.getLogger("warpdem.run")


class Progress:
    """Counts and shows a batch of ``total`` runs of which ``cached`` were already finished.

    ``enabled=False`` prints nothing (lines still go to the logger); ``bar=None`` shows the bar
    only when ``file`` is a terminal.
    """

    def __init__(
        self,
        total: int,
        *,
        cached: int = 0,
        failed: int = 0,
        enabled: bool = True,
        bar: bool | None = None,
        file: IO[str] | None = None,
    ):
        self.total, self.cached, self.failed = total, cached, failed
        self.finished = cached
        self.running = 0
        self.enabled = enabled
        self.file = file if file is not None else sys.stderr
        if bar is None:
            isatty = getattr(self.file, "isatty", None)
            bar = bool(isatty and isatty())
        self.bar = None
        if enabled and bar:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=cached,
                unit="run",
                desc="runs",
                file=self.file,
                smoothing=0,  # ETA from the mean rate of the runs finished so far
                dynamic_ncols=True,
            )
            self._postfix()

    def _postfix(self, refresh: bool = True) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(
                f"running {self.running}, left {self.total - self.finished - self.running}, "
                f"cached {self.cached}, failed {self.failed}",
                refresh=refresh,
            )

    def log(self, line: str) -> None:
        """One line above the bar (or on its own without one)."""
        logger.info(line)
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.write(line, file=self.file)
        else:
            print(line, file=self.file, flush=True)

    def started(self) -> None:
        self.running += 1
        self._postfix()

    def requeued(self) -> None:
        """A started run goes back to the queue (its worker died with others in flight)."""
        self.running -= 1
        self._postfix()

    def done(self, record: RunRecord, *, was_running: bool = True) -> None:
        """A run finished (computed here, or by another process sharing the cache)."""
        if was_running:
            self.running -= 1
        self.finished += 1
        if record.cached:
            self.cached += 1
        if not record.ok:
            self.failed += 1
        self._postfix(refresh=False)
        if self.bar is not None:
            self.bar.update(1)
        wall = f"{record.wall_s:7.1f} s" if record.wall_s is not None else "      - s"
        state = "cached" if record.cached else ("done" if record.ok else "FAILED")
        head = f"[{self.finished}/{self.total}] {state:<6} {wall}"
        line = f"{head}  {record.key[:12]}  {record.spec.describe()}"
        if not record.ok:
            line += f"\n    {record.message}"
            if record.run_dir is not None:
                line += f"\n    (partial files in {record.run_dir})"
        self.log(line)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
