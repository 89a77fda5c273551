"""Outputs are world-readable and written atomically (issue 16): every file warpdem writes goes
through :mod:`warpdem.io.records` (a temporary file in the target's folder, renamed over the target
when complete), with the mode ``open()`` would give it (0666 less the umask, 0644 under the usual
022), not the 0600 of ``tempfile.mkstemp``.

Each kind through its real writer: a simulation's run.json, frames.npz, .vtp/.pvd and frames.usdc
(``simulate``), a study's report.md/report.html, figures and summary.json (``run_study
--from-paper``), figures of warpdem.doe.plots / warpdem.calib.plots, a procedure's result.json and
a fidelity's summary.json (``write_json``). Then an error while writing: neither a half-written
target nor a temporary file is left, and a file written before is kept as it was.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"

TINY_LIFT = [  # cylinder_lift.usda cut to 5 pieces and 0.04 s: a few seconds on a CPU
    "Factory.count=5",
    "CottonStalk.shearModulus=1e7",
    "Factory.height=0.15",
    "Factory.translate=0,0,0.1",
    "PhysicsScene.settleMinTime=0.005",
    "PhysicsScene.settleMaxTime=0.02",
    "PhysicsScene.afterRestTime=0.02",
    "PhysicsScene.outputInterval=0.005",
]


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def _leftovers(root: Path) -> list[Path]:
    """Temporary files of an atomic write (``.<name>.<random>.tmp``) or any other hidden file."""
    return [p for p in root.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


def _assert_world_readable(root: Path, expected: set[str]) -> None:
    files = _files(root)
    names = {p.relative_to(root).as_posix() for p in files}
    missing = {e for e in expected if not any(re.fullmatch(e, n) for n in names)}
    assert not missing, f"not written: {missing} (written: {sorted(names)})"
    wrong = {p.relative_to(root).as_posix(): oct(_mode(p)) for p in files if _mode(p) != 0o644}
    assert not wrong, f"not 0644: {wrong}"
    assert not _leftovers(root), _leftovers(root)


# -- every kind, through its real writer -----------------------------------------------------------


def test_a_simulation_writes_run_json_frames_vtk_and_usd_0644(tmp_path, umask022):
    from warpdem.procedures.simulate import simulate

    simulate(ASSETS / "cylinder_lift.usda", TINY_LIFT, out=tmp_path / "run", device="cpu")
    _assert_world_readable(
        tmp_path / "run",
        {"run.json", "frames.npz", "frames.usdc", r"vtk/particles\.pvd", r"vtk/particles_\d{6}\.vtp"},
    )
    assert json.loads((tmp_path / "run" / "run.json").read_text())["steps"] > 0


def test_a_study_writes_its_report_figures_and_summary_0644(tmp_path, umask022, monkeypatch):
    from warpdem.study import run_study

    monkeypatch.chdir(tmp_path)
    run_study(REPO / "studies" / "cotton_stalk", from_paper=True, out=Path("job"), progress=False)
    _assert_world_readable(
        tmp_path / "job", {"summary.json", "report.md", "report.html", r"figures/[^/]+\.png"}
    )


def test_plots_and_json_records_are_written_0644(tmp_path, umask022):
    from warpdem.calib.plots import plot_waterfall
    from warpdem.doe.effects import two_level_effects
    from warpdem.doe.plots import plot_half_normal, plot_pareto
    from warpdem.io.records import write_json
    from warpdem.report import Report

    coded = np.array([[s1, s2, s3] for s1 in (-1, 1) for s2 in (-1, 1) for s3 in (-1, 1)], float)
    y = 3 * coded[:, 0] - coded[:, 1] + 0.2 * coded[:, 2] + np.linspace(0, 0.1, 8)
    eff = two_level_effects(coded, y, ["A", "B", "C"])
    figs = [
        plot_half_normal(eff, tmp_path / "f" / "half_normal.png"),
        plot_pareto(eff, tmp_path / "f" / "pareto.png"),
        plot_waterfall(
            [{"step": "a", "rmse": 2.0, "chi2_dof": 5.0}, {"step": "b", "rmse": 1.0, "chi2_dof": 1.2}],
            tmp_path / "f" / "waterfall.png",
        ),
    ]
    write_json(tmp_path / "result.json", {"x": np.float64(1.5), "bad": float("nan")})
    r = Report("T")
    for f in figs:
        r.figure(f, f.stem)
    r.write(tmp_path)
    _assert_world_readable(
        tmp_path,
        {"result.json", "report.md", "report.html", "f/half_normal.png", "f/pareto.png", "f/waterfall.png"},
    )
    from PIL import Image

    for f in figs:
        with Image.open(f) as im:
            assert im.format == "PNG" and min(im.size) > 0


def test_the_mode_follows_the_umask_as_open_would(tmp_path):
    """Not a fixed 0644: a user who asked for private files (umask 077) gets 0600, one who shares a
    group (027) 0640, as with any program's files."""
    from warpdem.io.records import write_atomically

    for mask, mode in ((0o077, 0o600), (0o027, 0o640), (0o002, 0o664)):
        old = os.umask(mask)
        try:
            p = write_atomically(tmp_path / f"m{mask:o}.txt", "x")
        finally:
            os.umask(old)
        assert _mode(p) == mode, (oct(mask), oct(_mode(p)))


def test_save_figure_keeps_the_format_of_the_suffix_and_adds_none(tmp_path, umask022):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpdem.io.records import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    try:
        for name in ("a.png", "a.pdf", "a.svg", "sub/dir/b.PNG"):
            save_figure(fig, tmp_path / name, dpi=50)
        save_figure(fig, tmp_path / "noext", format="png")
    finally:
        plt.close(fig)
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "a.pdf").read_bytes()[:4] == b"%PDF"
    assert b"<svg" in (tmp_path / "a.svg").read_bytes()[:400]
    assert (tmp_path / "sub" / "dir" / "b.PNG").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "noext").read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "noext.png").exists()
    _assert_world_readable(tmp_path, {"a.png", "a.pdf", "a.svg", "sub/dir/b.PNG", "noext"})


def test_no_savefig_bypasses_the_atomic_helper():
    """Every figure of warpdem and its studies is saved through warpdem.io.records.save_figure."""
    calls = []
    for root in (REPO / "warpdem", REPO / "studies"):
        for path in root.rglob("*.py"):
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                code = line.split("#", 1)[0]
                if re.search(r"\.savefig\(", code) and path.name != "records.py":
                    calls.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert not calls, "savefig outside warpdem.io.records.save_figure:\n" + "\n".join(calls)


# -- an error while writing leaves no half-written file ---------------------------------------------


class _Unconvertible:
    def __array__(self, *a, **k):
        raise RuntimeError("killed while writing")


def _bad_figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot(np.arange(1000.0))
    ax.set_title(r"$\frac{1}$")  # mathtext that fails only when the figure is drawn
    return plt, fig


def _writers(tmp_path):
    """(name, target, call that fails part-way through writing the target)."""
    from warpdem.io.frames import save_frames
    from warpdem.io.records import atomic_file, save_figure, write_json
    from warpdem.io.vtk import write_vtp

    def text():
        with atomic_file(tmp_path / "report.html") as f:
            f.write("<html>" * 10000)
            raise RuntimeError("killed while writing")

    def frames():  # the first array is already in the zip when the second one fails
        save_frames(tmp_path / "frames.npz", {"time": np.zeros(100_000), "sphere_pos": _Unconvertible()})

    def record():  # json.dump streams: the first keys are written before the bad value
        write_json(tmp_path / "run.json", {"steps": list(range(10000)), "z": object()})

    def vtp():
        write_vtp(tmp_path / "p.vtp", np.zeros((10, 3)), {"radius": _Unconvertible()})

    def figure():
        plt, fig = _bad_figure()
        try:
            save_figure(fig, tmp_path / "figure.png", dpi=50)
        finally:
            plt.close(fig)

    return [
        ("report", tmp_path / "report.html", text, RuntimeError),
        ("frames", tmp_path / "frames.npz", frames, RuntimeError),
        ("run.json", tmp_path / "run.json", record, TypeError),
        ("vtp", tmp_path / "p.vtp", vtp, RuntimeError),
        ("figure", tmp_path / "figure.png", figure, ValueError),
    ]


@pytest.mark.parametrize("kind", ["report", "frames", "run.json", "vtp", "figure"])
def test_an_error_while_writing_leaves_no_file(tmp_path, kind):
    name, target, write, error = next(w for w in _writers(tmp_path) if w[0] == kind)
    with pytest.raises(error):
        write()
    assert list(tmp_path.iterdir()) == [], list(tmp_path.iterdir())


@pytest.mark.parametrize("kind", ["report", "frames", "run.json", "vtp", "figure"])
def test_an_error_while_rewriting_keeps_the_file_as_it_was(tmp_path, kind):
    name, target, write, error = next(w for w in _writers(tmp_path) if w[0] == kind)
    target.write_bytes(b"the previous run's file")
    with pytest.raises(error):
        write()
    assert target.read_bytes() == b"the previous run's file"
    assert sorted(tmp_path.iterdir()) == [target]


def test_a_failed_rename_leaves_no_temporary_file(tmp_path, monkeypatch):
    """Killed between the complete temporary file and the rename (here: the rename fails)."""
    from warpdem.io import records

    def no_rename(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(records.os, "replace", no_rename)
    with pytest.raises(OSError, match="disk gone"):
        records.write_json(tmp_path / "summary.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_a_reader_never_sees_a_partial_file(tmp_path):
    """While the writer is inside its block, the target does not exist yet (or still holds the
    old content): the new content appears at once, complete."""
    from warpdem.io.records import atomic_file

    target = tmp_path / "summary.json"
    target.write_text('{"old": true}')
    with atomic_file(target) as f:
        f.write('{"new": ')
        f.flush()
        assert json.loads(target.read_text()) == {"old": True}
        f.write("true}")
    assert json.loads(target.read_text()) == {"new": True}
    assert sorted(tmp_path.iterdir()) == [target]


def test_frames_written_atomically_read_back(tmp_path, umask022):
    """The npz through a file object (not a name) is a normal frames file."""
    from warpdem.io.frames import load_frames, save_frames

    arrays = {"time": np.arange(3.0), "sphere_pos": np.ones((3, 2, 3)), "sphere_radius": np.ones(2)}
    save_frames(tmp_path / "frames.npz", arrays)
    back = load_frames(tmp_path)
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], v)
    assert _mode(tmp_path / "frames.npz") == 0o644
