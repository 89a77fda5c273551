"""warpdem.run.progress: a study step's lines name the step, the runs done and left of the batch and
of the study, and the time left from measured run times; a heartbeat names the longest run."""

from __future__ import annotations

import io
import time

from warpdem.run import Progress, RunRecord, RunSpec
from warpdem.run.progress import duration, kind_of, stage


def _specs(n: int) -> list[RunSpec]:
    return [
        RunSpec("run_procs:compute", scene="dummy", params={}, seed=s, fidelity="smoke", code_version="t1")
        for s in range(n)
    ]


def _done(spec: RunSpec, wall: float) -> RunRecord:
    return RunRecord(spec.key(), spec, "done", result={}, wall_s=wall, started=time.time())


def test_duration_text():
    assert [duration(x) for x in (4.25, 42.0, 190.0, 3900.0, None)] == [
        "4.2 s",
        "42 s",
        "3m10s",
        "1h05m",
        "-",
    ]


def test_stage_lines_name_the_step_totals_and_time_left_from_the_cache_history():
    specs = _specs(4)
    out = io.StringIO()
    kinds = {s.key(): kind_of(s) for s in specs}
    with stage(
        "box-behnken",
        runs_before=10,
        cached_before=3,
        kinds=kinds,
        labels={s.key(): f"BBD {i + 1}" for i, s in enumerate(specs)},
        history={kind_of(specs[0]): [100.0, 140.0]},  # earlier runs of the same kind: 120 s each
    ):
        bar = Progress(4, bar=False, file=out, heartbeat_s=0)
    head = out.getvalue()
    assert "== box-behnken: 4 runs, 0 from the cache, 4 to run" in head
    assert "4 x compute (smoke) ~2m00s each (2 earlier runs)" in head
    assert "study: 10 runs so far (3 from the cache)" in head
    bar.started(specs[0])
    bar.started(specs[1])
    assert bar.eta() is not None and 230 < bar.eta() <= 240  # 4 x 120 s on 2 at once
    bar.done(_done(specs[0], 60.0))
    bar.close()
    line = out.getvalue().splitlines()[-2:]
    assert line[0].startswith("[1/4] done") and "BBD 1:" in line[0]
    # three left at the mean of (100, 140, 60) = 100 s each, one of them running, on two workers:
    # one worker runs the running one, the other two queued ones one after the other: 200 s
    assert "box-behnken: 1 done, 3 left, about 3m20s left" in line[1]
    assert "study: 11 runs so far (3 from the cache)" in line[1]


def test_no_history_says_when_the_time_left_is_known():
    specs = _specs(2)
    out = io.StringIO()
    with stage("plackett-burman", kinds={s.key(): kind_of(s) for s in specs}):
        bar = Progress(2, bar=False, file=out, heartbeat_s=0)
    bar.started(specs[0])
    assert bar.eta() is None
    assert "time left unknown: no compute (smoke) run timed yet" in bar.heartbeat_line()
    bar.close()


def test_heartbeat_names_the_longest_running_run():
    specs = _specs(3)
    out = io.StringIO()
    with stage("verification and throwing", labels={specs[1].key(): "throwing 8 %"}):
        bar = Progress(3, bar=False, file=out, heartbeat_s=0.1)
    bar.started(specs[1])
    time.sleep(0.05)
    bar.started(specs[2])
    time.sleep(0.4)
    bar.close()
    beats = [ln for ln in out.getvalue().splitlines() if "running, longest" in ln]
    assert beats, out.getvalue()
    assert beats[0].startswith("verification and throwing: 2 running, longest ")
    assert ": throwing 8 %" in beats[0] and "0 done, 3 left" in beats[0]


def test_quiet_progress_prints_nothing_not_even_a_heartbeat():
    specs = _specs(1)
    out = io.StringIO()
    with stage("plackett-burman", kinds={specs[0].key(): kind_of(specs[0])}):
        bar = Progress(1, bar=False, file=out, enabled=False, heartbeat_s=0.05)
    bar.started(specs[0])
    time.sleep(0.2)
    bar.done(_done(specs[0], 1.0))
    bar.close()
    assert out.getvalue() == ""


def test_time_left_queues_the_waiting_runs_behind_the_running_ones():
    """Three 33 s runs on two workers, two of them 30 s in: the third starts in 3 s, ends at 36 s
    (not the 19.5 s of the remaining work divided by two)."""
    specs = _specs(3)
    with stage(
        "steepest ascent", kinds={s.key(): kind_of(s) for s in specs}, history={kind_of(specs[0]): [33.0]}
    ):
        bar = Progress(3, bar=False, file=io.StringIO(), heartbeat_s=0)
    bar.started(specs[0])
    bar.started(specs[1])
    for entry in bar._flight:  # as if both had started 30 s ago
        entry[0] -= 30.0
    assert abs(bar.eta() - 36.0) < 0.5
    bar.close()


def test_heartbeat_names_the_first_unfinished_run_when_not_told_which():
    """Without the spec, the longest-running run is the batch's first unfinished one (the queue
    runs in order): the heartbeat names its label."""
    specs = _specs(3)
    out = io.StringIO()
    labels = {s.key(): f"throwing {i}" for i, s in enumerate(specs)}
    with stage("verification and throwing", kinds={s.key(): kind_of(s) for s in specs}, labels=labels):
        bar = Progress(3, bar=False, file=out, heartbeat_s=0)
    bar.started()
    bar.started()
    bar.done(_done(specs[0], 1.0))
    assert ": throwing 1 |" in bar.heartbeat_line()
    bar.close()


def test_runs_not_timed_yet_are_named_and_overdue_runs_said():
    """A mixed batch: the time left covers the timed procedure and names the ones not timed yet;
    a run past its estimate is said to be, instead of a time left of zero."""
    cyl, throw = (
        _specs(1)[0],
        RunSpec("run_procs:flaky", scene="dummy", seed=0, fidelity="smoke", code_version="t1"),
    )
    with stage(
        "verification and throwing",
        kinds={cyl.key(): kind_of(cyl), throw.key(): kind_of(throw)},
        history={kind_of(cyl): [40.0]},
    ):
        bar = Progress(2, bar=False, file=io.StringIO(), heartbeat_s=0)
    bar.started(cyl)
    text = bar._estimate_text()
    assert text.startswith("about 40 s left + 1 x flaky (smoke) not timed yet"), text
    bar._flight[0][0] -= 50.0  # the cylinder run has run 50 s, past its 40 s estimate
    assert "(1 running past its estimate)" in bar._estimate_text()
    bar.close()
