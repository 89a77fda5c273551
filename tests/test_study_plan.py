"""A study's plan (warpdem.study.plan): the cotton-stalk study declares, before any run, the runs
each step will request, and at its default fidelity that count is what it requests. The study
runs here against a stand-in for :func:`warpdem.run.run_all` that returns made-up pile angles
(a smooth response of the factors plus seed noise) at once: the whole chain runs, its statistics
on numbers that mean nothing, and no simulation."""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from warpdem.errors import InputError
from warpdem.run.progress import makespan
from warpdem.study import PlannedStep, StudyPlan, load_study, run_study

STUDY = Path(__file__).resolve().parents[1] / "studies" / "cotton_stalk"

# the stand-in's response: the angle rises with the stalk frictions (as the paper's does)
_SLOPES = {
    "rolling_friction_stalk_stalk": 120.0,
    "static_friction_stalk_stalk": 30.0,
    "static_friction_stalk_steel": 15.0,
    "rolling_friction_stalk_steel": 20.0,
}


def _fake_result(spec) -> dict:
    rng = np.random.default_rng(spec.seed)
    proc = spec.procedure.rpartition(":")[2]
    if proc in ("throwing", "throwing_machine"):
        return {"uniformity_error": "stand-in run: no throw simulated"}
    p = spec.params
    angle = 10.0 + sum(k * float(p.get(name, 0.0)) for name, k in _SLOPES.items())
    angle += float(rng.normal(0.0, 0.5))
    views = [angle + float(v) for v in rng.normal(0.0, 0.8, 3)]
    return {
        "angle_deg": float(np.mean(views)),
        "view_angles_deg": views,
        "heightmap_angle_deg": angle + float(rng.normal(0.0, 0.5)),
    }


def _fake_execute(procedure, params, fidelity, seed, out_dir, device):
    """Stands in for warpdem.run.worker.execute in the serial backend: the outcome of a run that
    took 40 s, at once."""
    from warpdem.run import RunSpec

    spec = RunSpec(procedure, params=params, seed=seed, fidelity=fidelity, device=device, code_version="-")
    now = time.time()
    return {
        "ok": True,
        "result": json.dumps(_fake_result(spec)),
        "started": now - 40.0,
        "finished": now,
        "wall_s": 40.0,
        "host": "stand-in",
        "warnings": [],
    }


def _run(out: Path) -> tuple[dict, str]:
    """The study at its default fidelity on the serial executor with the stand-in: (summary, what
    it printed on stderr)."""
    import sys

    import warpdem.run.backends as backends

    err = io.StringIO()
    mp = pytest.MonkeyPatch()
    mp.setattr(backends, "execute", _fake_execute)
    mp.setattr(sys, "stderr", err)
    try:
        summary = run_study(STUDY, out=out, executor="serial", progress=True)
    finally:
        mp.undo()
    return summary, err.getvalue()


@pytest.fixture(scope="module")
def faked(tmp_path_factory):
    """The cotton-stalk study at its default fidelity against the stand-in (run once)."""
    out = tmp_path_factory.mktemp("plan")
    summary, lines = _run(out)
    return {"summary": summary, "lines": lines, "out": out}


def _study_parts(text: str) -> list[str]:
    return [ln.split("study: ", 1)[1] for ln in text.splitlines() if "study: " in ln]


def test_plan_count_equals_the_runs_the_study_requests_at_its_default_fidelity(faked):
    s = faked["summary"]
    assert s["status"] == "complete", s["message"]
    assert s["fidelity"] == load_study(STUDY).default_fidelity == "quick"
    plan = s["plan"]
    assert plan["planned"] == plan["least"] == 81
    assert plan["total"] == plan["requested"] == s["runs"]["total"] == s["runs"]["computed"] == 81
    by_step = {p["step"]: p for p in plan["steps"]}
    assert {k: v["planned"] for k, v in by_step.items()} == {
        "plackett-burman": 24,
        "steepest ascent": 10,
        "box-behnken": 34,
        "verification and throwing": 13,
    }
    assert all(p["requested"] == p["planned"] == len(p["keys"]) for p in plan["steps"])
    assert by_step["verification and throwing"]["procedures"] == {
        "throwing_machine": 1,  # quick takes Table 14 from the DEM of the machine
        "cylinder_lift": 6,
        "plate_draw": 6,
    }
    on_disk = json.loads((faked["out"] / "summary.json").read_text())
    assert on_disk["plan"]["planned"] == 81


def test_plan_is_printed_before_the_first_run_with_its_time(faked):
    head = faked["lines"].splitlines()[0]
    assert head.startswith("== study cotton_stalk (quick): 81 runs planned: plackett-burman 24, ")
    # a fresh cache: no run of the three procedures timed yet, so the default is said
    assert "| 81 runs (0 cached), about " in head and "60 s a run assumed" in head
    est = faked["summary"]["plan"]["estimate"]
    assert est["runs"] == 81 and est["cached"] == 0 and est["assumed"] == 81


def test_progress_lines_give_runs_of_the_total_and_the_time_left(faked):
    lines = faked["lines"].splitlines()
    parts = _study_parts(faked["lines"])
    header = next(ln for ln in lines if ln.startswith("== plackett-burman"))
    # the first batch's header: nothing done, 81 planned (2 replicates a point), every run at the assumed 60 s
    assert "study: 0 of 81 runs, about " in header and "; 81 runs not timed yet taken at 60 s each)" in header
    assert parts[-1].startswith("81 of 81 runs (0 from the cache, ") and "left" not in parts[-1]
    # the first run timed (40 s) times every cylinder lift left, in this batch and the later
    # steps: 23 + 10 + 34 + 6 at 40 s, the throw and 6 plate drawings at 60 s, one at a time
    first = next(p for p in parts if p.startswith("1 of 81 runs"))
    assert first.startswith("1 of 81 runs, about 55m40s left (0 from the cache")
    assert "; 7 runs not timed yet taken at 60 s each)" in first
    # once the Plackett-Burman runs are timed (40 s each, one at a time on the serial executor):
    # at the steepest ascent's first run, 56 runs are left: 9 + 34 + 6 cylinder lifts at 40 s,
    # the throw and 6 plate drawings not timed yet at 60 s: 49 x 40 + 7 x 60 = 2380 s
    mid = next(p for p in parts if p.startswith("25 of 81 runs"))
    assert mid.startswith("25 of 81 runs, about 39m40s left (0 from the cache")
    assert "7 runs not timed yet taken at 60 s each" in mid
    counts = [int(p.split(" of ")[0]) for p in parts]
    assert counts == sorted(counts) and counts[-1] == 81


def test_a_repeated_study_plans_its_cached_runs_as_cached(faked, monkeypatch):
    """Invoked again, the study's plan finds the runs its previous invocation requested (listed in
    its summary.json) finished in the cache by the same code: its time is nothing."""
    import sys

    from warpdem.study import StudyContext

    study = load_study(STUDY)
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    ctx = StudyContext(study, fidelity="quick", out=faked["out"], executor="serial")
    try:
        ctx.plan_from(study.chain())
    finally:
        ctx.close()
    assert ctx.plan_estimate["cached"] == 81 and ctx.plan_estimate["seconds"] == 0.0
    assert "| 81 runs (81 cached), about 0 s on this machine" in err.getvalue()


def test_time_left_comes_from_the_measured_costs():
    """Later steps: per procedure, the median of the cache's newest finished runs (the cost
    estimator's rule), queued on the workers; the runs the previous invocation made and the
    cache holds are not counted."""
    assert makespan([10.0] * 4, 2) == 20.0
    # the throw on one worker, five plate runs on the other, the sixth after the throw: 151 + 37
    assert makespan([151.0] + [37.0] * 6, 2) == pytest.approx(188.0)
    assert makespan([], 3) == 0.0
    plan = StudyPlan(
        [PlannedStep("a", {"m:f": 4}), PlannedStep("b", {"m:f": 2, "m:g": 2}, least=2, depends="x")],
        previous={"b": ["k1", "k2"]},
    )
    assert (plan.total, plan.least) == (8, 6)
    assert plan.text() == "6-8 runs planned: a 4, b 2-4: x"

    class _Rec:
        def __init__(self, proc, version):
            self.spec = type("S", (), {"procedure": proc, "code_version": version})()

    done = {"k1": _Rec("m:g", "v1"), "k2": _Rec("m:g", "old")}  # k2 by other code: not reused
    def estimate(**kw):
        return plan.estimate(
            plan.steps,
            done=done,
            timing={"m:f": (10.0, 5)},
            kind=lambda p: p,
            current_code=lambda p: "v1",
            workers=lambda n: min(2, n),
            **kw,
        )

    est, assumed = estimate()
    # a: 4 x 10 s on 2 workers = 20 s; b: its two f runs at 10 s side by side, then the new g
    # run (no finished one: the 60 s default) after one of them = 70 s
    assert est.runs == 8 and est.cached == 1 and assumed == 1
    assert est.seconds == pytest.approx(20.0 + 70.0)
    assert est.per_test["g"] == {"runs": 2, "new": 1, "seconds_per_run": 60.0, "source": "default"}
    # with this machine's ledger knowing g (30 s), the new g run takes that, not the default
    est2, assumed2 = estimate(ledger={"m:g": (30.0, 4)})
    assert assumed2 == 0 and est2.seconds == pytest.approx(20.0 + 40.0)
    assert est2.per_test["g"]["source"] == "ledger: this machine's 4 newest runs of its kind in other caches"
    plan.start("a", ["x"] * 4)
    assert plan.count() == (8, 6)
    plan.start("b", ["y"] * 3)  # b requested 3 of its 2-4
    assert plan.count() == (7, 7) and plan.later() == []


def test_a_bad_plan_is_refused():
    with pytest.raises(InputError, match="twice"):
        StudyPlan([PlannedStep("a", {"m:f": 1}), PlannedStep("a", {"m:f": 1})])
    with pytest.raises(InputError, match="integer >= 0"):
        PlannedStep("a", {"m:f": -1})


def test_plan_counts_every_fidelity_from_its_settings():
    """smoke: 12 + 3 + 14 + 3; paper: 5 replicates, the inverse check (0 to 25 runs, as the
    surface reaches the targets) and the paper's parameters verified too."""
    from warpdem.study import StudyContext

    study = load_study(STUDY)
    chain = study.chain()
    got = {}
    for fid in ("smoke", "paper"):
        ctx = StudyContext(study, fidelity=fid, out=Path("unused"), progress=False)
        steps = chain.plan(ctx)
        got[fid] = {s.name: (s.fewest, s.total) for s in steps}
    assert got["smoke"] == {
        "plackett-burman": (12, 12),
        "steepest ascent": (3, 3),
        "box-behnken": (14, 14),
        "verification and throwing": (3, 3),
    }
    assert got["paper"]["inverse check"] == (0, 25)
    assert got["paper"]["verification and throwing"] == (61, 61)  # 1 + 2 tests x 2 x 3 moistures x 5
    assert sum(t for _, t in got["paper"].values()) == 256
    assert math.isfinite(sum(f for f, _ in got["paper"].values()))


def test_the_ledger_gives_a_study_the_newest_kind_of_a_procedure(tmp_path, monkeypatch):
    """A study's plan knows a procedure, fidelity and device but not the runs' settings: the
    ledger answers with the kind whose newest run is the latest (this host's lines only)."""
    import socket

    from warpdem.run import costs

    ledger = tmp_path / "costs.jsonl"
    monkeypatch.setenv(costs.ENV, str(ledger))
    host = socket.gethostname()
    k100 = 'p:f||smoke|cpu|{"_fidelity":{"clump_count":100}}'
    k500 = 'p:f||smoke|cpu|{"_fidelity":{"clump_count":500}}'
    lines = [
        {"kind": k100, "wall_s": 4.0, "host": host, "t": 1.0},
        {"kind": k500, "wall_s": 13.0, "host": host, "t": 2.0},
        {"kind": k500, "wall_s": 11.0, "host": host, "t": 3.0},
        {"kind": k100, "wall_s": 99.0, "host": "other", "t": 9.0},
        {"kind": 'p:f||quick|cpu|{}', "wall_s": 99.0, "host": host, "t": 9.0},
    ]
    ledger.write_text("".join(json.dumps(e) + "\n" for e in lines) + "torn{\n")
    sec, n, kind = costs.lookup_latest("p:f", "smoke", "cpu")
    assert (sec, n) == (12.0, 2) and '"clump_count":500' in kind
    assert costs.lookup_latest("p:f", "paper", "cpu") is None


def test_a_full_ledger_is_cut_to_its_newest_half(tmp_path, monkeypatch):
    """Past MAX_BYTES the next record rewrites the ledger (atomically) with its newer half, then
    appends: every line left is whole JSON and the newest ones are kept."""
    import json

    from warpdem.run import RunSpec, costs

    ledger = tmp_path / "costs.jsonl"
    monkeypatch.setenv(costs.ENV, str(ledger))
    monkeypatch.setattr(costs, "MAX_BYTES", 2000)
    spec = RunSpec("p:f", params={}, fidelity="smoke")
    for k in range(60):
        costs.record(spec, float(k), host="h")
    lines = ledger.read_text().splitlines()
    walls = [json.loads(line)["wall_s"] for line in lines]
    assert ledger.stat().st_size < 2 * 2000 and walls[-1] == 59.0
    assert walls == sorted(walls) and walls[0] > 0.0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left
