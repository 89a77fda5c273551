"""`warpdem measure angle` refuses what is not a pile's free slope (warpdem.measure.checks): white
noise, a wall or the container's face, views that disagree; and accepts real piles.

Data: ``tests/data/smoke_cylinder_pile.npz`` is the last frame of a smoke cylinder-lift run (seed 5,
200 pieces; its record read 41.02 deg, and one of its 36 views has a 73.4 deg flank, the steepest of
8 such piles); ``tests/data/smoke_plate_run`` is a smoke plate-drawing run (seed 0): its last frame
and its ``result.json`` trimmed of timings.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_repose import ANGLES, _photo

from warpdem.cli import main
from warpdem.errors import InputError
from warpdem.measure import angle_refusals, measure_angle_from_image, measure_angle_from_spheres
from warpdem.measure.checks import MAX_VIEW_SD_DEG, MIN_FILL, WALL_DEG

DATA = Path(__file__).resolve().parent / "data"
PLATE_RUN = DATA / "smoke_plate_run"


def _cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _pile_run(tmp_path) -> Path:
    run = tmp_path / "pile"
    run.mkdir()
    shutil.copy(DATA / "smoke_cylinder_pile.npz", run / "frames.npz")
    return run


def _noise(seed: int, shape=(480, 640), kind="uniform") -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.integers(0, 256, shape, dtype=np.uint8)
    return np.clip(rng.normal(128, 40, shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    "seed, shape, kind",
    [
        (1, (480, 640), "uniform"),
        (2, (600, 800), "uniform"),
        (4, (300, 400), "uniform"),
        (0, (480, 640), "gauss"),
    ],
)
def test_white_noise_is_refused(tmp_path, capsys, seed, shape, kind):
    """A noise image gives the instrument a region to fit (an angle, before the checks), but it is no
    pile silhouette: the command exits 2 naming why, and with --json prints the error object."""
    img = _noise(seed, shape, kind)
    try:
        raw = measure_angle_from_image(img)  # the fit alone: some noise images give an 'angle'
    except InputError:  # or none: every flank vertical or cut by the border
        raw = None
    if raw is not None:
        assert any("no pile silhouette" in r for r in angle_refusals(raw))
        assert raw.views[0].fill_fraction < MIN_FILL
    png = tmp_path / "noise.png"
    cv2.imwrite(str(png), img)
    rc, out, err = _cli(["measure", "angle", str(png)], capsys)
    assert rc == 2 and out == "" and str(png) in err and "Traceback" not in err
    assert "no pile silhouette" in err or "no sloping flank" in err
    rc, out, _ = _cli(["measure", "angle", str(png), "--json"], capsys)
    error = json.loads(out)["error"]
    assert rc == 2 and error["exit_code"] == 2 and "angle_deg" not in out


def test_noise_that_the_fit_measures_is_refused_with_its_reasons(tmp_path, capsys):
    """The noise image of seed 1 fits a 62 deg 'flank' without the checks; the checks name both
    reasons (the region is not solid, it touches the top edge) in the JSON error's ``reasons``."""
    img = _noise(1)
    raw = measure_angle_from_image(img)
    assert 30 < raw.angle_deg < 80  # what the bare fit would have reported
    png = tmp_path / "noise.png"
    cv2.imwrite(str(png), img)
    rc, out, _ = _cli(["measure", "angle", str(png), "--json"], capsys)
    error = json.loads(out)["error"]
    assert rc == 2 and error["type"] == "MeasurementRefused"
    assert any("no pile silhouette" in r for r in error["reasons"])
    assert any("top edge" in r for r in error["reasons"])


def test_a_wall_asked_for_by_name_is_refused(tmp_path, capsys):
    """A wedge's vertical side fitted on request (--flanks right) is a wall, not a slope: exit 2."""
    png = tmp_path / "wedge.png"
    cv2.imwrite(str(png), _photo(35, kind="wedge"))
    rc, out, err = _cli(["measure", "angle", str(png), "--flanks", "right"], capsys)
    assert rc == 2 and out == ""
    assert "right flank" in err and f"steeper than {WALL_DEG:g} deg: a wall" in err
    rc, out, _ = _cli(["measure", "angle", str(png)], capsys)  # auto drops the wall and measures
    assert rc == 0 and "right dropped: vertical" in out


def test_plate_run_silhouette_views_of_the_box_are_refused(capsys):
    """Issue 16's case: side views of a plate-drawing run with --flanks left --views 2 fit a side wall
    (89.8 deg) and the bed's face where the plate stood (73.5 deg: below the wall threshold, but it
    follows the box's front): exit 2 with both reasons, none of the numbers as an angle."""
    argv = ["measure", "angle", str(PLATE_RUN), "--method", "silhouette", "--flanks", "left", "--views", "2"]
    rc, out, err = _cli(argv, capsys)
    assert rc == 2 and out == ""
    assert "view 0 deg: the left flank is 89.8 deg" in err and "a wall" in err
    assert "view 90 deg: the left flank (73.5 deg) follows the container's front" in err
    rc, out, _ = _cli(argv + ["--json"], capsys)
    error = json.loads(out)["error"]
    assert rc == 2 and len(error["reasons"]) == 2 and error["command"] == "measure angle"


def test_plate_run_is_measured_the_way_the_procedure_does(capsys):
    """A plate-drawing run (its result.json) is measured by default with the procedure's own
    instrument (measure_box_slope on the pieces in the box): the angle, its sd, the height map's
    strips and the window equal the run's record, float for float."""
    record = json.loads((PLATE_RUN / "result.json").read_text())
    rc, out, _ = _cli(["measure", "angle", str(PLATE_RUN), "--json"], capsys)
    assert rc == 0
    data = json.loads(out)
    assert data["method"] == "box" and data["source"]["procedure"] == "plate_draw"
    # the recorded run was measured on another CPU: numpy's reductions (the strips' mean and sd)
    # may differ there in the last bit, so those compare to 1e-12, the rest float for float
    assert data["angle_deg"] == record["angle_deg"]
    assert data["sd_deg"] == pytest.approx(record["sd_deg"], rel=1e-12) and data["sd_of"] == record["sd_of"]
    assert data["heightmap"]["angle_deg"] == pytest.approx(record["heightmap_angle_deg"], rel=1e-12)
    got, want = data["heightmap"]["strips"], record["heightmap"]["strips"]
    assert len(got) == len(want) and all(g.keys() == w.keys() for g, w in zip(got, want, strict=True))
    assert all(g[k] == pytest.approx(w[k], rel=1e-12) for g, w in zip(got, want, strict=True) for k in w)
    assert data["window"] == record["window"]
    assert data["views"] == record["silhouette"]["views"]
    rc, out, _ = _cli(["measure", "angle", str(PLATE_RUN), "--method", "box"], capsys)
    assert rc == 0 and "box" in out and f"{record['angle_deg']:.2f} deg" in out


def test_box_method_refuses_silhouette_options_and_photos(tmp_path, capsys):
    """--views on a plate-drawing run (measured by the box method) names --method silhouette; the box
    method on photos or on a run without result.json is refused, naming what it needs."""
    rc, _, err = _cli(["measure", "angle", str(PLATE_RUN), "--views", "2"], capsys)
    assert rc == 2 and "--views does not apply" in err and "--method silhouette" in err
    png = tmp_path / "cone.png"
    cv2.imwrite(str(png), _photo(30))
    rc, _, err = _cli(["measure", "angle", str(png), "--method", "box"], capsys)
    assert rc == 2 and "plate-drawing run folder" in err
    rc, _, err = _cli(["measure", "angle", str(_pile_run(tmp_path)), "--method", "box"], capsys)
    assert rc == 2 and "no result.json" in err


def test_views_that_disagree_are_refused(tmp_path, capsys):
    """Two photos of one 'pile' at 20 and 60 deg (sd 28 deg) are not views of one slope: exit 2;
    three at 28, 30 and 32 deg (sd 2 deg) are measured."""
    far = []
    for k, angle in enumerate((20, 60)):
        far.append(tmp_path / f"far{k}.png")
        cv2.imwrite(str(far[-1]), _photo(angle, seed=k))
    rc, out, err = _cli(["measure", "angle", *map(str, far)], capsys)
    assert rc == 2 and out == "" and "the views disagree" in err and f"> {MAX_VIEW_SD_DEG:g} deg" in err
    near = []
    for angle in (28, 30, 32):
        near.append(tmp_path / f"near{angle}.png")
        cv2.imwrite(str(near[-1]), _photo(angle, seed=angle))
    rc, out, _ = _cli(["measure", "angle", *map(str, near), "--json"], capsys)
    assert rc == 0 and abs(json.loads(out)["angle_deg"] - 30) < 0.5


def test_a_real_smoke_pile_is_accepted(tmp_path, capsys):
    """The last frame of a smoke cylinder-lift run is measured (exit 0, the record's 41.02 deg), and
    its 36 views pass the checks too, the 73.4 deg flank of one of them included."""
    run = _pile_run(tmp_path)
    rc, out, _ = _cli(["measure", "angle", str(run), "--json"], capsys)
    assert rc == 0
    data = json.loads(out)
    assert data["angle_deg"] == pytest.approx(41.021, abs=0.01) and data["n_views"] == 3
    rc, out, _ = _cli(["measure", "angle", str(run), "--views", "36", "--json"], capsys)
    assert rc == 0
    flanks = [f["angle_deg"] for v in json.loads(out)["views"] for f in v["flanks"]]
    assert len(flanks) == 72 and 70 < max(flanks) < WALL_DEG


def test_noisy_photos_of_piles_are_accepted():
    """The test suite's rough, noisy photos of cones and wedges (15-60 deg) raise no refusal."""
    for k, angle in enumerate(ANGLES):
        for kind in ("cone", "wedge"):
            res = measure_angle_from_image(_photo(angle, kind=kind, seed=k, dark=k % 2 == 0))
            assert angle_refusals(res) == [], (angle, kind)
            assert res.views[0].fill_fraction > 0.99


def test_a_sphere_cone_is_accepted_at_every_view():
    """A lattice cone of spheres at 40 deg: 12 rendered views, no refusal."""
    from test_repose import _sphere_cone

    pos, rad = _sphere_cone(40, seed=1)
    res = measure_angle_from_spheres(pos, rad, views=12)
    assert angle_refusals(res) == [] and abs(res.angle_deg - 40) < 1.5
