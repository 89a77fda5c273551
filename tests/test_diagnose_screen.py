"""The diagnosis screen (warpdem.calib.screen, cost): a condition-free candidate simulated at one
condition, its emulated sensitivity's error in the verdict's sigma, seeds where a decision is close,
the cost estimate and --budget; on the analytic stand-in of test_calib (fast, deterministic)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from test_calib import _specs

from warpdem.calib import calibrate, diagnose, load_measurements, load_spec, synth
from warpdem.calib.diagnose import candidates_for, decide
from warpdem.calib.spec import Evaluator

DRAG = '\n[[effects]]\nname = "air_drag"\ndrag_coefficient = {cd}\n'


def _fitted(tmp, hidden, tests):
    truth, base = _specs(tmp, hidden, tests)
    synth(load_spec(truth), tmp / "meas.csv")
    summary = load_measurements(tmp / "meas.csv").summary()
    return calibrate(load_spec(base), summary, cache=tmp / "cal").spec, summary, base


def _new_runs(ev) -> int:
    return sum(not r.cached for r in ev.records.values())


def test_a_condition_free_candidate_costs_one_run(tmp_path):
    """epsd_rolling (on or off, the same at every moisture) on one test at five moistures, two
    seeds: the shared screen simulates it once (the middle moisture, the baseline's first seed);
    the full screen ten times. A moisture law: the shared screen at three moistures (the driest,
    the middle, the wettest) x two seeds, the full one at five."""
    spec, summary, _ = _fitted(tmp_path, "", ["cylinder_lift"])
    cands = candidates_for(spec, summary, ["epsd_rolling", "moisture_restitution"])
    counts = {}
    for mode in ("shared", "full"):
        cache = tmp_path / mode
        diagnose(spec, summary, evaluator=Evaluator(spec, summary, cache=cache), candidates=[], verify=0)
        ev = Evaluator(spec, summary, cache=cache)  # the baseline's runs are cached: count the candidates'
        d = diagnose(spec, summary, evaluator=ev, candidates=cands, verify=0, max_extra_seeds=0, screen=mode)
        counts[mode] = _new_runs(ev)
        rows = {r["effect"]: r for r in d.candidates}
        law = rows["moisture_restitution"]
        assert law["screen"] == (
            "every condition"
            if mode == "full"
            else "three moistures per test and setup, emulated between them"
        )
        assert law["screen_runs"] == (10 if mode == "full" else 6)
        if mode == "shared":
            assert rows["epsd_rolling"]["screen_runs"] == 1
            assert rows["epsd_rolling"]["screen"].startswith("one condition")
            assert rows["epsd_rolling"]["emulator_error"] > 0  # one seed: sqrt(2) sd_run / step
    assert counts == {"shared": 1 + 6, "full": 10 + 10}


def test_a_moisture_law_is_simulated_at_three_moistures_and_emulated_between(tmp_path):
    """A hidden liquid bridge (volume proportional to moisture) on two tests at five moistures: the
    shared screen simulates each moisture-reading candidate at the driest, middle and wettest
    moisture (12 runs, not 20), its column elsewhere interpolated; the interpolation's actual error
    is within 1.5 times its stated one (the stand-in's scatter is common to paired runs, so its
    measured noise is 0 and the stated error is the model's misfit), the stated error is 0 at the
    simulated moistures and not 0 where the law bends (the cohesions saturate); both screens say
    effect_found, liquid_bridge, and the shared one runs 136 runs against 220."""
    from test_calib import LB_HIDDEN

    from warpdem.calib.calibrate import _steps
    from warpdem.calib.screen import Screen

    spec, summary, _ = _fitted(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    out = {}
    for mode in ("full", "shared"):
        ev = Evaluator(spec, summary, cache=tmp_path / mode)
        d = diagnose(spec, summary, evaluator=ev, screen=mode, verify=0, forms=False)
        out[mode] = (d, _new_runs(ev))
    full, shared = out["full"][0], out["shared"][0]
    assert full.verdict == shared.verdict == "effect_found"
    assert full.group == shared.group == ["liquid_bridge"]
    assert (out["full"][1], out["shared"][1]) == (220, 136)
    rows = {r["effect"]: r for r in shared.candidates}
    assert rows["liquid_bridge"]["screen_runs"] == 12 and rows["moisture_density"]["screen_runs"] == 12
    # the emulated columns against the simulated ones (all from the caches: no new run)
    theta, h = spec.values(), _steps(spec, list(spec.free), spec.values())
    names = ["liquid_bridge", "jkr_cohesion", "linear_cohesion", "moisture_restitution"]
    cands = candidates_for(spec, summary, names)
    scr = {
        m: Screen(Evaluator(spec, summary, cache=tmp_path / m), spec, cands, theta, h, m).run() for m in out
    }
    sh, fu = scr["shared"], scr["full"]
    nodes = np.zeros(len(sh.eta0), bool)
    nodes[sh.law_rows] = True
    assert nodes.sum() == 6 and all(sh.law)  # 3 moistures x 2 tests (x 2 seeds: 12 runs)
    assert sh.dEtak[nodes] == pytest.approx(fu.dEtak[nodes], rel=1e-12, abs=1e-12)
    scale = np.max(np.abs(fu.dEtak), axis=0)
    assert np.all(sh.err[nodes] <= 1e-9 * scale)  # the paired runs' noise: 0 up to rounding
    miss = np.abs(sh.dEtak - fu.dEtak)[~nodes]
    # the stated error is the size of the actual one (measured: 0.8 to 1.24 times it)
    assert np.all(miss <= 1.5 * sh.err[~nodes] + 1e-9 * scale)
    k = names.index("liquid_bridge")
    assert np.max(sh.err[~nodes, k]) > 0
    assert np.max(miss[:, k]) > 0  # the law bends: the interpolation is not exact


def _fake_screen(err: float):
    """A screen of one candidate whose column the free coefficient cannot absorb, residual 0.5 x
    the column over sigma 0.3: significant without the emulator's error."""
    C = 10
    col = np.linspace(-1.0, 1.0, C)
    from warpdem.calib.diagnose import Candidate

    c = Candidate("air_drag", "drag_coefficient", "phi", 1.0, (0.0, 100.0), (0.3, 2.0), 1.0)
    return (
        SimpleNamespace(
            cands=[c],
            eta0=np.zeros(C),
            u_sim=np.zeros(C),
            dEta0=np.ones((C, 1)),
            dEtak=col[:, None].copy(),
            err=np.full((C, 1), err),
            noise=np.full((C, 1), err),
            emulated=[err > 0],
            info=[{"screen": "one condition per test and setup, emulated elsewhere", "seeds": 1, "runs": 1}],
        ),
        0.5 * col,
        np.full(C, 0.3),
    )


def test_the_emulator_error_enters_the_verdict():
    """The same residual and sensitivities: with the emulated column exact (e = 0) the candidate
    is significant and the verdict is effect_found; with an emulator error of 1 per unit phi the
    candidate's sigma is sqrt(u_meas^2 + (phi e)^2) and it is not."""
    from warpdem.calib.screen_rank import close_call, rank_screen

    verdicts = {}
    for err in (0.0, 1.0):
        scr, y, u_meas = _fake_screen(err)
        ranked = rank_screen(scr, y, u_meas, ["mu"])
        rows, cos, sigma0, sigmas = ranked.rows, ranked.cos, ranked.sigma0, ranked.sigmas
        assert ranked.added == []
        row = rows[0]
        chi2_ref = float(np.sum((y / sigma0) ** 2))
        verdicts[err] = decide(rows, chi2_ref, len(y) - 1, alpha=0.01, cos=cos)[0]
        u = np.asarray(row["u_emul"])
        assert u == pytest.approx(abs(row["fitted"]) * err * np.ones(len(y)), rel=1e-6)
        assert sigmas[:, 0] == pytest.approx(np.sqrt(0.3**2 + u**2))
        assert row["emulator_error"] == pytest.approx(float(u.max()))
        if err:
            assert row["q"] > 0.01
            # the decision may still change: more seeds would settle it
            assert close_call(scr, rows, sigmas, y, 0.01)["close"]
        else:
            assert row["q"] < 0.01 and row["emulator_error"] == 0.0
    assert verdicts[0.0] == "effect_found" and verdicts[1.0] != "effect_found"


def test_seeds_are_added_where_the_decision_is_close_and_the_screens_agree(tmp_path):
    """A weak air drag in the throw (C_d 0.15): with one seed the shared screen's emulated drag
    column is too uncertain to decide (the best one's significance flips in a third of the draws),
    so a seed is added to air_drag and the runner-up's (moisture_restitution's) column is
    simulated at every condition; then both screens say effect_found, air_drag, and the shared one
    ran fewer runs (292 against 440)."""
    spec, summary, _ = _fitted(tmp_path, DRAG.format(cd=0.15), ["cylinder_lift", "throwing"])
    out = {}
    for mode in ("full", "shared"):
        ev = Evaluator(spec, summary, cache=tmp_path / mode)
        d = diagnose(spec, summary, evaluator=ev, screen=mode, verify=0)
        out[mode] = (d, _new_runs(ev))
    full, shared = out["full"][0], out["shared"][0]
    assert full.verdict == shared.verdict == "effect_found"
    assert full.group == shared.group == ["air_drag"]
    assert [a["effects"] for a in shared.seeds_added] == [["air_drag"], ["moisture_restitution"]]
    assert shared.seeds_added[0]["action"] == "seed" and shared.seeds_added[0]["new_runs"] == 4
    # the runner-up reads the moisture (three moistures simulated, its seeds the spec's): its
    # column is completed at the other two moistures x 2 tests x 2 seeds
    assert shared.seeds_added[1]["action"] == "full column" and shared.seeds_added[1]["new_runs"] == 16
    assert shared.seeds_added[0]["p_verdict_flip"] > 0.05
    assert full.seeds_added == []
    assert (out["shared"][1], out["full"][1]) == (292, 440)


def test_budget_leaves_candidates_out_and_says_so(tmp_path, monkeypatch, capsys):
    """With 10 s a run (the cache's measured time, patched) and the serial executor: the baseline
    and its two free coefficients at five moistures x two seeds need 300 s; a budget of 9 min
    screens the two condition-free candidates (one run each) and three of the moisture-reading
    ones (three moistures x two seeds each; equal costs by name), and leaves out the other three,
    saying so in the result, the JSON and the text."""
    import json

    from warpdem.calib import cost
    from warpdem.cli import main

    spec, summary, base = _fitted(tmp_path, "", ["cylinder_lift"])
    monkeypatch.setattr(cost, "run_seconds", lambda root, fidelity: {"cylinder_lift": (10.0, 5)})
    ev = Evaluator(spec, summary, cache=tmp_path / "b")
    names = ["jkr_cohesion", "linear_cohesion", "liquid_bridge", "air_drag", "moisture_density"]
    names += ["moisture_restitution", "moisture_wall_friction", "epsd_rolling"]
    d = diagnose(spec, summary, evaluator=ev, names=names, budget_s=540, verify=0)
    kept = {r["effect"] for r in d.candidates}
    assert kept == {"air_drag", "epsd_rolling", "jkr_cohesion", "linear_cohesion", "liquid_bridge"}
    left = {x["effect"] for x in d.left_out}
    assert left == {"moisture_density", "moisture_restitution", "moisture_wall_friction"}
    assert all(x["stage"] == "screen" and x["reason"].startswith("budget") for x in d.left_out)
    assert d.cost["seconds"] == pytest.approx(500.0) and d.to_dict()["left_out"] == d.left_out
    # a budget the baseline alone exceeds is refused, naming what it needs
    from warpdem.errors import InputError

    with pytest.raises(InputError, match="--budget 4: the baseline"):
        fresh = Evaluator(spec, summary, cache=tmp_path / "fresh")
        diagnose(spec, summary, evaluator=fresh, names=names, budget_s=240, verify=0)
    # the command: the estimate before the first run, and what it left out
    spec.write(tmp_path / "cal.toml")
    capsys.readouterr()
    args = ["diagnose", str(tmp_path / "cal.toml"), str(tmp_path / "meas.csv"), "--verify", "0"]
    args += ["--candidates", ",".join(names), "--budget", "9"]
    assert main(args + ["--json", "--cache", str(tmp_path / "cli")]) == 0
    io = capsys.readouterr()
    out = json.loads(io.out)
    assert {x["effect"] for x in out["left_out"]} == left
    assert "diagnose: the screen needs 50 runs (0 cached), about 8.3 min on this machine" in io.err
    assert "left out by the budget: moisture_density" in io.err
    assert main(args + ["--cache", str(tmp_path / "cli2")]) == 0  # a new cache: the same choice
    text = capsys.readouterr().out
    assert "left out by the budget: moisture_density (screen: budget" in text


def test_cost_estimate_counts_cached_runs_and_uses_their_time(tmp_path):
    """The estimate of a screen: its distinct runs, the finished ones in the cache, and the others
    at the median time of the newest 20 finished runs of that test (the default, said so, when none
    is cached)."""
    from warpdem.calib.calibrate import _steps
    from warpdem.calib.cost import DEFAULT_RUN_S, estimate
    from warpdem.calib.screen import Screen

    spec, summary, _ = _fitted(tmp_path, "", ["cylinder_lift"])
    spec.executor = "serial"
    ev = Evaluator(spec, summary, cache=tmp_path / "e")
    cands = candidates_for(spec, summary, ["epsd_rolling"])
    scr = Screen(ev, spec, cands, spec.values(), _steps(spec, list(spec.free), spec.values()))
    before = estimate(ev, scr.batches())
    assert (before.runs, before.cached) == (31, 0)  # 3 points x 5 moistures x 2 seeds + 1
    assert before.seconds == pytest.approx(31 * DEFAULT_RUN_S)
    assert f"{DEFAULT_RUN_S:g} s a run assumed" in before.text()
    scr.run()
    after = estimate(ev, scr.batches())
    assert (after.runs, after.cached, after.seconds) == (31, 31, 0.0)
    newest = [r.wall_s for r in sorted(ev.records.values(), key=lambda r: r.finished)][-20:]
    assert after.per_test["cylinder_lift"]["seconds_per_run"] == pytest.approx(float(np.median(newest)))
    assert after.per_test["cylinder_lift"]["source"] == "measured (20 cached runs)"
    assert math.isfinite(after.per_test["cylinder_lift"]["seconds_per_run"])


def test_a_new_cache_is_estimated_from_this_machines_ledger(tmp_path, monkeypatch):
    """A cache that has never finished a test borrows the time of this machine's runs of the same
    kind in other caches (warpdem.run.costs): the median of the newest 20, said so in the text; a
    run of another host, a torn line or other settings (a piece count) are not counted."""
    import json
    import socket

    from warpdem.calib.calibrate import _steps
    from warpdem.calib.cost import estimate, run_keys
    from warpdem.calib.screen import Screen
    from warpdem.run import costs

    spec, summary, _ = _fitted(tmp_path, "", ["cylinder_lift"])
    ledger = tmp_path / "costs.jsonl"
    monkeypatch.setenv(costs.ENV, str(ledger))
    spec.executor = "serial"
    ev = Evaluator(spec, summary, cache=tmp_path / "first")
    cands = candidates_for(spec, summary, ["epsd_rolling"])
    scr = Screen(ev, spec, cands, spec.values(), _steps(spec, list(spec.free), spec.values()))
    scr.run()  # 31 runs into the first cache, each recorded in the ledger
    lines = ledger.read_text().splitlines()
    assert len(lines) == 31
    walls = [json.loads(ln)["wall_s"] for ln in lines]
    one = json.loads(lines[0])
    assert one["host"] == socket.gethostname() and "|cylinder_lift|" in one["kind"]
    with ledger.open("a") as fh:  # noise the lookup must ignore
        fh.write('{"kind": "torn\n')
        fh.write(json.dumps({**one, "host": "another-node", "wall_s": 1e6}) + "\n")
        fh.write(json.dumps({**one, "kind": one["kind"] + "x", "wall_s": 1e6}) + "\n")
    ev2 = Evaluator(spec, summary, cache=tmp_path / "second")
    scr2 = Screen(ev2, spec, cands, spec.values(), _steps(spec, list(spec.free), spec.values()))
    est = estimate(ev2, scr2.batches())
    d = est.per_test["cylinder_lift"]
    assert (est.runs, est.cached) == (31, 0)
    # each new run at the median of the newest 20 ledger runs of its own kind (with or without
    # the candidate's effect), from the file's lines in the order they were written
    by_kind: dict = {}
    for ln, w in zip(lines, walls, strict=True):
        by_kind.setdefault(json.loads(ln)["kind"], []).append(w)
    specs = {}
    for pts, rows in scr2.batches():
        specs |= run_keys(ev2, pts, rows)
    want = sum(float(np.median(by_kind[costs.kind_of(sp)][-20:])) for sp in specs.values())
    assert len(by_kind) == 2 and est.seconds == pytest.approx(want)
    assert d["seconds_per_run"] == pytest.approx(want / 31)
    assert d["source"].startswith("ledger: this machine's ") and d["source"].endswith(
        " newest runs of its kind in other caches"
    )
    assert "s a run, this machine's 20 newest runs" in est.text() and "assumed" not in est.text()
    monkeypatch.setenv(costs.ENV, "off")  # switched off: the default again
    assert estimate(ev2, scr2.batches()).per_test["cylinder_lift"]["source"] == "default"


def test_runs_with_an_effect_are_timed_by_that_effects_own_runs(tmp_path):
    """A cohesive pile takes longer to come to rest than a plain one: the estimate times the new
    runs of a candidate by the cache's runs with that candidate's effect, the others by the
    test's median."""
    import sqlite3

    from warpdem.calib.calibrate import _steps
    from warpdem.calib.cost import effects_of, estimate, run_seconds
    from warpdem.calib.screen import Screen

    spec, summary, _ = _fitted(tmp_path, "", ["cylinder_lift"])
    spec.executor = "serial"
    ev = Evaluator(spec, summary, cache=tmp_path / "first")
    cands = candidates_for(spec, summary, ["epsd_rolling"])
    scr = Screen(ev, spec, cands, spec.values(), _steps(spec, list(spec.free), spec.values()))
    scr.run()
    slow = {k for k, r in ev.records.items() if effects_of(r.spec) == ("epsd_rolling",)}
    assert 0 < len(slow) < len(ev.records)
    with sqlite3.connect(tmp_path / "first" / "runs.sqlite") as db:
        db.execute("UPDATE runs SET wall_s = 1.0")
        db.executemany("UPDATE runs SET wall_s = 50.0 WHERE key = ?", [(k,) for k in slow])
    timing = run_seconds(tmp_path / "first", spec.fidelity)
    assert timing[("cylinder_lift", ("epsd_rolling",))] == (50.0, len(slow))
    ev2 = Evaluator(spec, summary, cache=tmp_path / "second")
    scr2 = Screen(ev2, spec, cands, spec.values(), _steps(spec, list(spec.free), spec.values()))
    est = estimate(ev2, scr2.batches(), timing=timing)
    n = est.runs
    assert est.seconds == pytest.approx(len(slow) * 50.0 + (n - len(slow)) * 1.0)
    assert f"{len(slow)} new runs timed by their effects' own runs" in est.per_test["cylinder_lift"]["source"]


def test_the_ledger_kind_holds_the_settings_not_the_physics():
    from warpdem.run import RunSpec, costs

    proc = "warpdem.procedures.cylinder_lift:run_for_runner"
    a = RunSpec(
        proc, params={"static_friction_stalk_stalk": 0.3, "_fidelity": {"clump_count": 500}}, fidelity="smoke"
    )
    b = RunSpec(
        proc, params={"static_friction_stalk_stalk": 0.6, "_fidelity": {"clump_count": 500}}, fidelity="smoke"
    )
    c = RunSpec(
        proc, params={"static_friction_stalk_stalk": 0.3, "_fidelity": {"clump_count": 100}}, fidelity="smoke"
    )
    assert costs.kind_of(a) == costs.kind_of(b) != costs.kind_of(c)
    assert costs.kind_of(a) != costs.kind_of(RunSpec(proc, params=dict(a.params), fidelity="quick"))


def test_calibrate_says_its_cost_before_it_runs(tmp_path, capsys):
    """`warpdem calibrate` prints the runs and the time it expects on stderr before its first run:
    the first finite-difference batch (1 + p = 3 points x 5 moistures x 2 seeds, none cached in a
    new cache) and the later iterations from calibrate's own expected and planned point counts."""
    import re

    from warpdem.cli import main

    _, summary, base = _fitted(tmp_path, "", ["cylinder_lift"])
    capsys.readouterr()
    args = ["calibrate", str(base), str(tmp_path / "meas.csv"), "--out", str(tmp_path / "c.toml")]
    assert main(args + ["--max-iter", "2", "--cache", str(tmp_path / "new"), "--quiet"]) == 0
    assert "calibrate:" not in capsys.readouterr().err  # --quiet: nothing
    assert main(args + ["--max-iter", "2", "--cache", str(tmp_path / "c2")]) == 0
    err = capsys.readouterr().err
    m = re.search(
        r"calibrate: (\d+) runs \((\d+) cached\), about [\d.]+ min on this machine \(at most (\d+) runs", err
    )
    assert m, err
    runs, cached, at_most = map(int, m.groups())
    assert cached == 0 and 30 <= runs <= at_most
    assert "min) (no cached run of cylinder_lift at this fidelity: 60 s a run assumed)" in err


def test_the_story_route_uses_the_shared_screen(tmp_path):
    """The hidden-effect story's diagnosis (design surrogate for J0, one seed per candidate): with
    the shared screen a condition-free candidate costs one run per test and a moisture-reading
    one three moistures per test; its diagnosis step runs 50 runs against the full screen's 90,
    and both find the hidden liquid bridge and bring the error down as far."""
    from test_calib import LB_HIDDEN

    from warpdem.calib.story import run_story

    truth, base = _specs(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    out = {}
    for mode in ("full", "shared"):
        ev = Evaluator(load_spec(base), summary, cache=tmp_path / mode)
        out[mode] = run_story(load_spec(base), summary, evaluator=ev, screen=mode)
    full, shared = out["full"], out["shared"]
    assert full.diagnosis.verdict == shared.diagnosis.verdict == "effect_found"
    assert full.added == shared.added == "liquid_bridge"
    assert (full.runs["diagnose"], shared.runs["diagnose"]) == (90, 50)
    assert shared.rmse_ratio() == pytest.approx(full.rmse_ratio(), rel=0.05)
    rows = {r["effect"]: r for r in shared.diagnosis.candidates}
    assert rows["air_drag"]["screen_runs"] == 2 and rows["air_drag"]["screen_seeds"] == 1
    assert rows["liquid_bridge"]["screen_runs"] == 6 and rows["liquid_bridge"]["screen"].startswith("three")
    assert {r["screen"] for r in full.diagnosis.candidates} == {"every condition"}
    assert shared.diagnosis.screen == "shared" and "emulator_error" in rows["liquid_bridge"]
