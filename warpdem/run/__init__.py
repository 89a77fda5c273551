"""Running many simulations: run specs keyed by their content hash, a run cache (SQLite plus one
folder per run) that never recomputes a finished run, and executors (a local process pool by
default, Dask distributed for a cluster, serial for debugging) with a progress bar.

    from warpdem.run import RunSpec, replicate, run_all, summarize

    spec = RunSpec("warpdem.procedures.cylinder_lift:run_for_runner", params={"friction": 0.5})
    records = run_all(replicate(spec, 3), "runs/")   # one process per core; cached on re-run
    print(summarize(records, "angle"))                # mean and sd over the seeds
"""

from warpdem.run.cache import RunCache, RunRecord
from warpdem.run.executors import EXECUTORS, ExecutorUnavailable, RunFailures, run_all, run_one
from warpdem.run.progress import Progress
from warpdem.run.spec import RunSpec, code_version, replicate, result_stats, result_value, summarize

__all__ = [
    "RunSpec",
    "RunCache",
    "RunRecord",
    "RunFailures",
    "ExecutorUnavailable",
    "EXECUTORS",
    "Progress",
    "run_all",
    "run_one",
    "replicate",
    "result_value",
    "result_stats",
    "summarize",
    "code_version",
]
