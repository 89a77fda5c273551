"""The run cache from the command line (issue 16, "Stale results from the cache"): ``warpdem runs
list/show/clear``, ``--retry-failed`` on the commands that run simulations, and a user's procedure
module (and the modules of its folder it imports) keying its runs, so that an edited procedure is
computed again. No DEM simulation: the procedures here return numbers or raise."""

from __future__ import annotations

import json
import sys
import uuid
from pathlib import Path

import pytest
from helpers import rig_spec

from warpdem.cli import build_parser, main
from warpdem.procedures import registry as procedure_registry
from warpdem.run import RunCache, RunSpec, run_all, run_one
from warpdem.run.executors import retrying_failed

PROC = '''
from pathlib import Path

from {helper} import offset


def run(params, fidelity, seed, out_dir, device):
    """Logs its call, writes a file, fails for the seeds in params["fail"]."""
    with open(Path(__file__).parent / "calls.log", "a") as f:
        f.write(f"{{seed}}\\n")
    (out_dir / "partial.txt").write_text("half")
    if seed in params.get("fail", []):
        raise ValueError(f"bad seed {{seed}}: friction 9.0 is outside [0, 2]")
    return {{"value": offset() + seed}}
'''

HELPER = "def offset():\n    return {value}\n"


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A user's procedure module ``<name>:run`` in ``tmp_path/code`` (importing a sibling helper
    module), importable; returns (name, folder). Its imports are forgotten at the end."""
    name = f"userproc_{uuid.uuid4().hex[:8]}"
    helper = f"{name}_helper"
    folder = tmp_path / "code"
    folder.mkdir()
    (folder / f"{name}.py").write_text(PROC.format(helper=helper))
    (folder / f"{helper}.py").write_text(HELPER.format(value=100.0))
    monkeypatch.syspath_prepend(str(folder))
    yield name, folder
    _new_process(name, helper)


def _new_process(*modules: str) -> None:
    """Forget the imported user modules, as a new invocation of a command starts without them (a
    serial run imports its procedure once per process)."""
    for m in modules:
        sys.modules.pop(m, None)
    for key in [k for k in procedure_registry._RESOLVED if k.partition(":")[0] in modules]:
        del procedure_registry._RESOLVED[key]


def _calls(folder: Path) -> list[int]:
    log = folder / "calls.log"
    return [int(s) for s in log.read_text().split()] if log.exists() else []


def _specs(name: str, seeds, **params) -> list[RunSpec]:
    return [RunSpec(f"{name}:run", params=params, seed=s, fidelity="smoke") for s in seeds]


def _cache_with_runs(tmp_path, user_module, seeds=(0, 1, 2), fail=(1,)) -> Path:
    name, _ = user_module
    cache = tmp_path / "cache"
    run_all(_specs(name, seeds, fail=list(fail)), cache, executor="serial", progress=False)
    return cache


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out)


# --- warpdem runs list / show / clear ------------------------------------------------------------


def test_list_shows_every_run_with_status_and_short_error(tmp_path, user_module, capsys):
    """list: key, status, procedure, seed, wall time and the first line of a failed run's error."""
    cache = _cache_with_runs(tmp_path, user_module)
    assert main(["runs", "list", str(cache)]) == 0
    out = capsys.readouterr().out
    assert "key" in out and "status" in out and "test/procedure" in out
    assert out.count(" done ") == 2 and "failed" in out
    assert "ValueError: bad seed 1: friction 9.0 is outside [0, 2]" in out
    assert "3 runs in" in out and "2 done, 1 failed" in out

    assert main(["runs", "list", str(cache), "--status", "failed", "--json"]) == 0
    obj = _json(capsys)
    assert obj["counts"]["done"] == 2 and obj["counts"]["failed"] == 1
    (row,) = obj["runs"]
    assert (
        row["status"] == "failed" and row["seed"] == 1 and row["error"].startswith("ValueError: bad seed 1")
    )
    assert row["procedure"] == f"{user_module[0]}:run" and row["wall_s"] >= 0 and row["attempts"] == 1


def test_show_gives_spec_error_traceback_and_files_by_key_prefix(tmp_path, user_module, capsys):
    """show: a unique key prefix finds the run; its spec, error, traceback and files are printed."""
    cache = _cache_with_runs(tmp_path, user_module)
    with RunCache(cache) as c:
        failed = c.records("failed")[0]
        done = c.records("done")[0]
    assert main(["runs", "show", str(cache), failed.key[:10]]) == 0
    out = capsys.readouterr().out
    assert failed.key in out and "failed (attempts 1)" in out
    assert "ValueError: bad seed 1" in out and "Traceback (most recent call last)" in out
    assert 'raise ValueError(f"bad seed' in out and "partial.txt" in out and '"fail": [' in out

    assert main(["runs", "show", str(cache), done.key.upper()[:12], "--json"]) == 0
    obj = _json(capsys)
    assert (
        obj["key"] == done.key
        and obj["status"] == "done"
        and obj["result"]["value"] == 100.0 + done.spec.seed
    )
    assert obj["spec"]["procedure"] == f"{user_module[0]}:run" and obj["traceback"] is None
    assert {f["path"] for f in obj["files"]} == {"partial.txt", "warpdem-run.json"}


def test_clear_failed_removes_only_the_failed_runs_and_they_are_computed_again(tmp_path, user_module, capsys):
    """clear --failed: the failed run's record and folder go, the done runs stay; the next request
    computes the failed one again (and only it)."""
    name, folder = user_module
    cache = _cache_with_runs(tmp_path, user_module)
    with RunCache(cache) as c:
        failed = c.records("failed")[0]
        failed_dir = c.failed_dir(failed.key)
    assert failed_dir.is_dir()
    assert main(["runs", "clear", str(cache), "--failed"]) == 0
    out = capsys.readouterr().out
    assert "removed 1 failed runs" in out and failed.key[:12] in out and "bad seed 1" in out
    assert not failed_dir.exists()
    assert not [p for p in (cache / "runs").iterdir() if p.name.startswith((".trash", ".tmp"))]
    with RunCache(cache) as c:
        assert c.counts() == {"pending": 0, "running": 0, "done": 2, "failed": 0}
    assert main(["runs", "clear", str(cache), "--failed", "--json"]) == 0
    assert _json(capsys)["removed"] == []

    before = _calls(folder)
    records = run_all(_specs(name, (0, 1, 2), fail=[1]), cache, executor="serial", progress=False)
    assert _calls(folder)[len(before) :] == [1]
    assert [r.cached for r in records] == [True, False, True] and records[1].status == "failed"


def test_clear_all_needs_yes(tmp_path, user_module, capsys):
    """clear --all refuses without --yes (exit 2, naming the cache and what it would remove);
    with --yes every record and folder goes."""
    cache = _cache_with_runs(tmp_path, user_module)
    assert main(["runs", "clear", str(cache), "--all"]) == 2
    err = capsys.readouterr().err
    assert "--yes" in err and str(cache) in err and "2 done, 1 failed" in err
    with RunCache(cache) as c:
        assert sum(c.counts().values()) == 3
    assert main(["runs", "clear", str(cache), "--all", "--yes", "--json"]) == 0
    obj = _json(capsys)
    assert len(obj["removed"]) == 3 and obj["kept"] == []
    assert list((cache / "runs").iterdir()) == []
    with RunCache(cache) as c:
        assert c.records() == []
    with pytest.raises(SystemExit) as exc:  # one or the other
        main(["runs", "clear", str(cache), "--failed", "--all"])
    assert exc.value.code == 2 and "not allowed with argument" in capsys.readouterr().err


def test_clear_leaves_a_run_a_live_process_computes(tmp_path, user_module):
    """A ``running`` run whose owner is alive (this process) is not removed by clear --all."""
    from warpdem.run.cache import Owner

    name, _ = user_module
    with RunCache(tmp_path / "cache") as c:
        spec = _specs(name, [5])[0]
        assert c.claim(spec, Owner.current())[0] == "claimed"
        removed, kept = c.clear()
        assert removed == [] and [r.key for r in kept] == [spec.key()]
        assert c.get(spec).status == "running"


def test_errors_name_the_value_and_exit_2(tmp_path, user_module, capsys):
    """No such cache (not created), an unknown key, an ambiguous prefix, a key that is not hex:
    one message naming the value, exit 2; with --json an error object on stdout."""
    missing = tmp_path / "nope"
    assert main(["runs", "list", str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "not a run cache (no such folder)" in err and "Traceback" not in err
    assert not missing.exists()
    (tmp_path / "empty").mkdir()
    assert main(["runs", "show", str(tmp_path / "empty"), "abc", "--json"]) == 2
    e = _json(capsys)["error"]
    assert e["type"] == "InputError" and e["exit_code"] == 2 and e["command"] == "runs show"
    assert "no runs.sqlite" in e["message"] and not (tmp_path / "empty" / "runs").exists()

    name, _ = user_module
    cache = tmp_path / "cache"
    specs = _specs(name, range(17))  # 17 keys: two of them share their first hex digit
    with RunCache(cache) as c:
        c.add_pending(specs)
    assert main(["runs", "show", str(cache), "0123456789abcdef0"]) == 2
    err = capsys.readouterr().err
    assert "'0123456789abcdef0'" in err and "17 runs" in err and "warpdem runs list" in err
    firsts = [s.key()[0] for s in specs]
    shared = next(d for d in firsts if firsts.count(d) > 1)
    assert main(["runs", "show", str(cache), shared, "--json"]) == 2
    e = _json(capsys)["error"]
    assert "ambiguous" in e["message"] and f"{shared!r}" in e["message"] and "more digits" in e["message"]
    assert main(["runs", "show", str(cache), "zz!"]) == 2
    assert "expected hex digits" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["runs", "list", str(cache), "--status", "broken", "--json"])
    assert exc.value.code == 2
    e = _json(capsys)["error"]
    assert e["type"] == "UsageError" and "broken" in e["message"]


def test_a_studys_output_folder_is_accepted(tmp_path, user_module, capsys):
    """``warpdem runs list OUT`` finds a study's cache in OUT/cache."""
    name, _ = user_module
    run_all(_specs(name, [0]), tmp_path / "out" / "cache", executor="serial", progress=False)
    assert main(["runs", "list", str(tmp_path / "out"), "--json"]) == 0
    obj = _json(capsys)
    assert obj["cache"] == str(tmp_path / "out" / "cache") and len(obj["runs"]) == 1


# --- retrying failed runs ------------------------------------------------------------------------


def test_failed_runs_are_retried_on_request_once(tmp_path, user_module):
    """A failed run is served as failed until asked: retry_failed=True, or inside retrying_failed(),
    computes it again once; failing again in the block, it is not computed a third time there."""
    name, folder = user_module
    cache = tmp_path / "cache"
    spec = _specs(name, [1], fail=[1])[0]
    assert run_one(spec, cache, progress=False).status == "failed"
    assert run_one(spec, cache, progress=False).cached and _calls(folder) == [1]
    rec = run_one(spec, cache, progress=False, retry_failed=True)
    assert rec.status == "failed" and not rec.cached and rec.attempts == 2 and _calls(folder) == [1, 1]
    with retrying_failed():
        assert run_one(spec, cache, progress=False).attempts == 3
        assert run_one(spec, cache, progress=False).cached  # its failure in this block is not retried
        assert run_one(spec, cache, progress=False, retry_failed=False).cached
    with retrying_failed(False):
        assert run_one(spec, cache, progress=False).cached
    assert _calls(folder) == [1, 1, 1]


RIG = """
from pathlib import Path


def run(params, fidelity, seed, out_dir, device):
    with open(Path(__file__).parent / "rig-calls.log", "a") as f:
        f.write(f"{{seed}}\\n")
    if (Path(__file__).parent / "broken").exists():
        raise RuntimeError("the load cell is not connected")
    return {{"angle_deg": {angle} + 0.2 * params["static_friction_stalk_stalk"] + 0.01 * seed}}
"""


def _rig_calls(folder: Path) -> int:
    log = folder / "rig-calls.log"
    return len(log.read_text().split()) if log.exists() else 0


def test_compare_retry_failed_computes_the_failed_runs_again(tmp_path, capsys):
    """compare: runs that failed (a rig not connected) are served as failed, without a call, until
    --retry-failed; then they are computed again and the verdict comes."""
    (tmp_path / "rig.py").write_text(RIG.format(angle=40.0))
    (tmp_path / "broken").write_text("")
    spec = rig_spec(tmp_path)
    argv = ["compare", str(spec), str(tmp_path / "meas.csv"), "--json"]
    assert main(argv) == 3
    captured = capsys.readouterr()
    assert json.loads(captured.out)["error"]["runs_failed"] == 4 and _rig_calls(tmp_path) == 4
    assert "--retry-failed computes them again" in captured.err and "warpdem runs show" in captured.err
    (tmp_path / "broken").unlink()  # fixed outside the code: the runs' keys do not change
    assert main(argv) == 3
    assert "the load cell is not connected" in _json(capsys)["error"]["failed"][0]["error"]
    assert _rig_calls(tmp_path) == 4
    assert main([*argv, "--retry-failed"]) == 0
    obj = _json(capsys)
    assert obj["runs"] == 4 and obj["runs_cached"] == 0 and _rig_calls(tmp_path) == 8
    assert main(argv) == 0 and _json(capsys)["runs_cached"] == 4


def test_retry_failed_is_an_option_of_every_command_that_runs_through_the_cache():
    """study, compare, diagnose, calibrate and synth take --retry-failed; the calibration commands
    run inside retrying_failed (study hands it to run_study, tested below)."""
    parser = build_parser()
    for argv in (
        ["compare", "s.toml", "m.csv"],
        ["diagnose", "s.toml", "m.csv"],
        ["calibrate", "s.toml", "m.csv"],
        ["synth", "s.toml", "--out", "m.csv"],
    ):
        args = parser.parse_args([*argv, "--retry-failed"])
        assert args.retry_failed is True and hasattr(args.func, "__wrapped__"), argv
        assert parser.parse_args(argv).retry_failed is False
    assert parser.parse_args(["study", "d", "--retry-failed"]).retry_failed is True


STUDY_TOML = """\
[study]
name = "{name}"
title = "retry"
default_fidelity = "smoke"

[fidelity.smoke]
"""

CHAIN = """
def run(ctx):
    specs = [ctx.spec(ctx.procedure("measure"), {}, seed) for seed in (0, 1)]
    records = ctx.run("measure", specs)
    ctx.summary["failed"] = sum(r.status != "done" for r in records)
"""

STUDY_PROCS = """
from pathlib import Path


def measure(params, fidelity, seed, out_dir, device):
    folder = Path(__file__).parent
    with open(folder / "calls.log", "a") as f:
        f.write(f"{seed}\\n")
    if seed == 1 and (folder / "broken").exists():
        raise RuntimeError("sensor offline")
    return {"value": float(seed)}
"""


def test_study_retry_failed_computes_the_failed_runs_again(tmp_path, capsys):
    """warpdem study: a failed run stays failed on the next invocation (not computed), and
    --retry-failed computes it again."""
    name = f"retrystudy_{uuid.uuid4().hex[:8]}"
    root = tmp_path / name
    root.mkdir()
    (root / "__init__.py").write_text("")
    (root / "study.toml").write_text(STUDY_TOML.format(name=name))
    (root / "chain.py").write_text(CHAIN)
    (root / "procedures.py").write_text(STUDY_PROCS)
    (root / "broken").write_text("")
    argv = ["study", str(root), "--out", str(tmp_path / "out"), "--executor", "serial", "--json"]
    try:
        assert main(argv) == 0
        assert _json(capsys)["runs"]["failed"] == 1 and _calls(root) == [0, 1]
        (root / "broken").unlink()
        assert main(argv) == 0
        assert _json(capsys)["runs"]["failed"] == 1 and _calls(root) == [0, 1]
        assert main([*argv, "--retry-failed"]) == 0
        runs = _json(capsys)["runs"]
        assert runs["failed"] == 0 and runs["cached"] == 1 and _calls(root) == [0, 1, 1]
        assert main(["runs", "list", str(tmp_path / "out"), "--status", "failed", "--json"]) == 0
        assert _json(capsys)["runs"] == []
    finally:
        _new_process(*[m for m in sys.modules if m == name or m.startswith(f"{name}.")])


# --- a user's procedure module keys its runs -----------------------------------------------------


def test_an_edited_user_procedure_module_is_computed_again(tmp_path, user_module):
    """A procedure of the user's own module: an unchanged module serves its runs from the cache, an
    edit of the module or of a module of its folder it imports gives new runs, computed again."""
    name, folder = user_module
    cache = tmp_path / "cache"
    first = run_one(_specs(name, [3])[0], cache, progress=False)
    assert first.result["value"] == 103.0 and _calls(folder) == [3]
    again = run_one(_specs(name, [3])[0], cache, progress=False)
    assert again.cached and again.key == first.key and _calls(folder) == [3]

    (folder / f"{name}_helper.py").write_text(HELPER.format(value=200.0))  # the imported helper
    _new_process(name, f"{name}_helper")
    edited = run_one(_specs(name, [3])[0], cache, progress=False)
    assert edited.key != first.key and not edited.cached and edited.result["value"] == 203.0
    assert _calls(folder) == [3, 3]

    module = folder / f"{name}.py"
    module.write_text(module.read_text().replace("offset() + seed", "offset() + 2 * seed"))
    _new_process(name, f"{name}_helper")
    twice = run_one(_specs(name, [3])[0], cache, progress=False)
    assert twice.key not in (first.key, edited.key) and twice.result["value"] == 206.0
    assert run_one(_specs(name, [3])[0], cache, progress=False).cached and _calls(folder) == [3, 3, 3]


RIG_PACKAGE = """\
from .physics import angle


def run(params, fidelity, seed, out_dir, device):
    return angle(seed)
"""

PHYSICS = """
from pathlib import Path


def angle(seed):
    with open(Path(__file__).parents[1] / "rig-calls.log", "a") as f:
        f.write(f"{{seed}}\\n")
    {body}
"""


def test_compare_recomputes_the_runs_of_an_edited_procedure_of_the_specs_folder(tmp_path, capsys):
    """The issue's case: a spec's test procedure is a package of the spec's folder (rigpkg:run,
    its physics in rigpkg/physics.py); a bug in physics.py fails every run; after the fix, compare
    computes them again (no stale failure), and an unchanged package is served from the cache."""
    pkg = f"rigpkg_{uuid.uuid4().hex[:8]}"
    (tmp_path / pkg).mkdir()
    (tmp_path / pkg / "__init__.py").write_text(RIG_PACKAGE)
    physics = tmp_path / pkg / "physics.py"
    physics.write_text(PHYSICS.format(body='raise ZeroDivisionError("angle of a flat pile")'))
    spec = rig_spec(tmp_path, procedure=f"{pkg}:run")
    argv = ["compare", str(spec), str(tmp_path / "meas.csv"), "--json"]
    try:
        assert main(argv) == 3
        assert "ZeroDivisionError" in _json(capsys)["error"]["failed"][0]["error"]
        assert _rig_calls(tmp_path) == 4
        physics.write_text(PHYSICS.format(body='return {"angle_deg": 40.5 + 0.01 * seed}'))
        _new_process(pkg, f"{pkg}.physics")
        assert main(argv) == 0
        obj = _json(capsys)
        assert obj["runs_cached"] == 0 and _rig_calls(tmp_path) == 8
        assert {round(c["simulated"], 3) for c in obj["conditions"]} == {40.505}
        assert main(argv) == 0 and _json(capsys)["runs_cached"] == 4 and _rig_calls(tmp_path) == 8
    finally:
        _new_process(pkg, f"{pkg}.physics")
