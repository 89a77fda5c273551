"""Throwing uniformity (warpdem.measure.uniformity and ``warpdem measure uniformity``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from warpdem.errors import InputError
from warpdem.measure.uniformity import (
    find_landings,
    landing_map,
    landings_from_run,
    throwing_uniformity,
    uniformity_from_run,
    uniformity_index,
)

G = 9.81
RADIUS = 0.005


def _write_run(folder, *, n_landing=3000, n_in_machine=7, with_mass=True, seed=1):
    """A synthetic throwing run: pieces released from 0.6 m, thrown sideways, falling and then lying
    still on the ground; ``n_in_machine`` pieces stay at 0.6 m to the end. Two spheres per piece."""
    rng = np.random.default_rng(seed)
    n = n_landing + n_in_machine
    time = np.arange(0.0, 3.0 + 1e-9, 0.1)
    land = np.column_stack([rng.uniform(0.0, 20.0, n), rng.uniform(0.5, 3.5, n)])
    t_release = rng.uniform(0.0, 2.0, n)
    t_land = t_release + math.sqrt(2 * (0.6 - RADIUS) / G)
    v_throw = np.array([0.0, 3.0])
    pos = np.empty((time.size, n, 3))
    vel = np.zeros((time.size, n, 3))
    for f, t in enumerate(time):
        flying = np.clip(t - t_release, 0.0, None)
        before = np.clip(t_land - t, 0.0, None)
        pos[f, :, :2] = land - v_throw * before[:, None]
        pos[f, :, 2] = np.maximum(RADIUS, 0.6 - 0.5 * G * flying**2)
        air = t < t_land
        vel[f, air, :2] = v_throw
        vel[f, air, 2] = -G * flying[air]
    # The last pieces never leave the machine.
    pos[:, n_landing:, 2] = 0.6
    vel[:, n_landing:] = [2.2, 0.0, 0.0]
    offsets = np.array([[-0.01, 0.0, 0.0], [0.01, 0.0, 0.0]])
    sphere_pos = (pos[:, :, None, :] + offsets).reshape(time.size, 2 * n, 3)
    quat = np.zeros((time.size, n, 4))
    quat[..., 3] = 1.0
    fields = {
        "time": time,
        "sphere_pos": sphere_pos,
        "sphere_radius": np.full(2 * n, RADIUS),
        "sphere_body": np.repeat(np.arange(n), 2),
        "body_pos": pos,
        "body_quat": quat,
        "body_vel": vel,
    }
    if with_mass:
        fields["body_mass"] = rng.uniform(0.0025, 0.0045, n)
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "frames.npz", **fields)
    return folder


def _lattice(spacing=0.01, travel=(0.0, 20.0), lateral=(0.0, 4.0)):
    ta = np.arange(travel[0] + spacing / 2, travel[1], spacing)
    la = np.arange(lateral[0] + spacing / 2, lateral[1], spacing)
    tt, ll = np.meshgrid(ta, la, indexing="ij")
    return np.column_stack([tt.ravel(), ll.ravel()])


def test_hand_computed_five_cells():
    """Eqs. 5-6 with the mean and the sample SD: cells 1.0, 1.2, 0.8, 1.1, 0.9 kg give Y = 84.1886 %."""
    # mean 1.0, squared deviations 0 + 0.04 + 0.04 + 0.01 + 0.01 = 0.10, s^2 = 0.10 / 4 = 0.025
    assert uniformity_index([1.0, 1.2, 0.8, 1.1, 0.9]) == pytest.approx(
        100 * (1 - math.sqrt(0.025)), abs=1e-12
    )
    assert uniformity_index([1.0, 1.2, 0.8, 1.1, 0.9]) == pytest.approx(84.18861169915811, abs=1e-10)


def test_hand_computed_cells_through_positions():
    """Pieces placed in known cells give each point the Y of its hand-computed cell masses."""
    cells = [[1.0, 1.2, 0.8, 1.1, 0.9], [2.0, 2.0, 2.0, 2.0, 2.0], [0.5, 1.5, 1.0, 1.0, 1.0]]
    centres, xy, m = [3.0, 6.0, 9.0], [], []
    for c, row in zip(centres, cells, strict=True):
        for j, mass in enumerate(row):
            # Two pieces per cell, halves of the cell's mass; the lateral cells are 0.4 m wide on [1, 3].
            for dx in (-0.2, 0.2):
                xy.append([c + dx, 1.0 + 0.4 * j + 0.2])
                m.append(mass / 2)
    r = throwing_uniformity(np.array(xy), np.array(m), centres=centres, spread=(1.0, 3.0))
    expect = [100 * (1 - np.std(row, ddof=1) / np.mean(row)) for row in cells]
    assert r.points == pytest.approx(expect, abs=1e-10)
    assert r.points[1] == pytest.approx(100.0)
    np.testing.assert_allclose(r.cell_mass, cells)
    assert r.mean_pct == pytest.approx(np.mean(expect))
    assert r.cell_count.tolist() == [[2] * 5] * 3


def test_all_mass_in_one_cell_is_negative():
    """All the mass in one of five cells gives Y = (1 - sqrt 5) * 100 = -123.6 %: Y has no lower bound."""
    y = uniformity_index([2.0, 0.0, 0.0, 0.0, 0.0])
    assert y == pytest.approx((1 - math.sqrt(5)) * 100, abs=1e-12)
    assert y < 0


def test_uniform_lattice_is_100():
    """Equal pieces on a regular lattice fill every cell equally: Y = 100 % at every point."""
    xy = _lattice()
    r = throwing_uniformity(xy, np.full(len(xy), 0.003), spread=(0.0, 4.0), centres=[5.0, 10.0, 15.0])
    assert r.points == pytest.approx([100.0] * 3, abs=1e-9)
    assert r.mean_pct == pytest.approx(100.0, abs=1e-9)


def test_uniform_random_spread_near_100_within_sampling():
    """Pieces scattered uniformly at random give Y close to 100 %, as close as the counting noise allows."""
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(0, 20, 200_000), rng.uniform(0, 4, 200_000)])
    r = throwing_uniformity(xy, rng.uniform(0.0025, 0.0045, len(xy)))
    assert all(y > 94.0 for y in r.points)
    # About 1900 pieces per cell: the counting-noise floor is about 97.6 %, and Y scatters around it.
    assert all(abs(y - f) < 3.0 for y, f in zip(r.points, r.random_floor_pct, strict=True))
    assert r.spread_width == pytest.approx(0.95 * 4.0, rel=0.01)


def test_default_points_at_quarters_of_landed_extent():
    """By default the three points sit at 1/4, 1/2, 3/4 of the landed extent (2.5-97.5 % mass quantiles)."""
    xy = _lattice()
    r = throwing_uniformity(xy, np.ones(len(xy)))
    lo, hi = 0.025 * 20, 0.975 * 20
    assert r.point_centres == pytest.approx([lo + (hi - lo) * k / 4 for k in (1, 2, 3)], abs=0.01)
    assert r.spread == pytest.approx((0.1, 3.9), abs=0.01)


def test_travel_axis_y_is_the_transpose():
    """Swapping x and y and saying --travel-axis y gives the same uniformity."""
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(0, 20, 5000), rng.uniform(0, 4, 5000)])
    m = rng.uniform(0.002, 0.004, 5000)
    rx = throwing_uniformity(xy, m, outlet=-0.5)
    ry = throwing_uniformity(xy[:, ::-1], m, travel_axis="y", outlet=-0.5)
    assert ry.points == pytest.approx(rx.points)
    assert ry.throw_percentiles == pytest.approx(rx.throw_percentiles)


def test_throw_distance_distribution():
    """The throw distance is |lateral - outlet|; its percentiles and histogram cover every landed piece."""
    lateral = np.linspace(1.0, 3.0, 2001)
    xy = np.column_stack([np.linspace(0, 20, lateral.size), lateral])
    r = throwing_uniformity(xy, np.ones(lateral.size), outlet=0.5, hist_bins=10)
    assert r.throw_percentiles["p50"] == pytest.approx(1.5, abs=1e-3)
    assert r.throw_percentiles["p5"] == pytest.approx(0.6, abs=2e-3)
    assert r.throw_hist_count.sum() == lateral.size
    assert r.throw_hist_mass.sum() == pytest.approx(lateral.size)
    assert r.throw_hist_edges[-1] == pytest.approx(2.5)


def test_landing_is_the_last_arrival_at_rest():
    """A piece that bounces lands where it finally stays at rest; one still sliding is taken where it is."""
    z = np.array(
        [
            [0.5, 0.5, 0.5],
            [0.004, 0.004, 0.3],
            [0.1, 0.004, 0.3],
            [0.004, 0.004, 0.006],
            [0.004, 0.004, 0.004],
        ]
    )
    speed = np.array([[1, 1, 1], [0.01, 0.01, 1], [0.5, 0.01, 1], [0.01, 0.01, 0.01], [0.01, 0.01, 0.8]])
    pos = np.zeros((5, 3, 3))
    pos[:, :, 0] = np.arange(5)[:, None]  # x = frame index, to read back the landing frame
    pos[:, :, 2] = z
    vel = np.zeros((5, 3, 3))
    vel[:, :, 2] = speed
    landing = find_landings(pos, vel, height=0.01)
    assert landing.frame.tolist() == [3, 1, 4]
    assert landing.position[:, 0].tolist() == [3.0, 1.0, 4.0]
    assert landing.moving.tolist() == [False, False, True]
    assert landing.n_airborne == 0 and landing.n_moving == 1


def test_cli_json_on_run_folder(tmp_path, capsys):
    """``warpdem measure uniformity RUN --json`` prints points and mean_pct for a run of falling pieces."""
    from warpdem.cli import main

    run = _write_run(tmp_path / "run", n_in_machine=7)
    picture = tmp_path / "map.png"
    assert main(["measure", "uniformity", str(run), "--json", "--picture", str(picture)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["points"]) == 3
    assert all(0.0 < y < 100.0 for y in out["points"])
    assert out["mean_pct"] == pytest.approx(np.mean(out["points"]))
    assert out["n_airborne"] == 7 and out["n_landed"] == 3000 and out["n_total"] == 3007
    assert out["mass_source"] == "body_mass"
    assert out["spread_width_m"] == pytest.approx(0.95 * 3.0, rel=0.05)
    assert picture.stat().st_size > 0 and out["picture"] == str(picture)


def test_cli_point_length_auto_by_default_and_as_given(tmp_path, capsys):
    """By default the points are long enough to hold ~40 pieces each (the throwing procedure's rule,
    at least 1 m); ``--point-length 1`` gives the paper's 1 m points; a bad length is refused."""
    from warpdem.cli import main
    from warpdem.measure.uniformity import auto_point_length

    run = _write_run(tmp_path / "run", n_landing=300, n_in_machine=0)
    assert main(["measure", "uniformity", str(run), "--json"]) == 0
    auto = json.loads(capsys.readouterr().out)
    along = landings_from_run(run).position[:, 0]
    assert auto["point_length_m"] == pytest.approx(auto_point_length(along))
    assert auto["point_length_m"] > 1.0
    assert main(["measure", "uniformity", str(run), "--json", "--point-length", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["point_length_m"] == 1.0
    with pytest.raises(SystemExit):
        main(["measure", "uniformity", str(run), "--point-length", "-2"])
    assert "not allowed" in capsys.readouterr().err


def test_cli_text_output(tmp_path, capsys):
    """Without --json the command prints a readable table with the mean Y and the excluded count."""
    from warpdem.cli import main

    run = _write_run(tmp_path / "run", n_landing=800, n_in_machine=2)
    assert main(["measure", "uniformity", str(run)]) == 0
    text = capsys.readouterr().out
    assert "mean Y =" in text and "2 still off the ground excluded" in text


def test_airborne_pieces_excluded_and_counted(tmp_path):
    """Pieces still in the machine at the end are left out of the cells and counted as excluded."""
    run = _write_run(tmp_path / "run", n_landing=1500, n_in_machine=25)
    landing = landings_from_run(run)
    assert landing.n_airborne == 25
    assert not landing.landed[1500:].any() and landing.landed[:1500].all()
    assert np.isnan(landing.position[1500:]).all()
    r = uniformity_from_run(run)
    assert (r.n_airborne, r.n_landed, r.n_total) == (25, 1500, 1525)
    assert r.mass_landed == pytest.approx(landing.mass[:1500].sum())


def test_mass_from_sphere_volumes_when_no_body_mass(tmp_path):
    """A run without body_mass weighs each piece by its sphere volumes (Y is independent of the density)."""
    run = _write_run(tmp_path / "run", n_landing=600, n_in_machine=0, with_mass=False)
    landing = landings_from_run(run, density=1000.0)
    assert landing.mass == pytest.approx(np.full(600, 2 * 4 / 3 * np.pi * RADIUS**3 * 1000.0))
    assert "sphere volume" in landing.mass_source
    assert uniformity_from_run(run, density=1000.0).points == pytest.approx(uniformity_from_run(run).points)


def test_bad_input_missing_frames(tmp_path, capsys):
    """A run folder without frames.npz is an InputError naming the file; the CLI prints it and returns 2."""
    from warpdem.cli import main

    with pytest.raises(InputError, match="frames.npz"):
        uniformity_from_run(tmp_path)
    assert main(["measure", "uniformity", str(tmp_path), "--json"]) == 2
    # with --json the error is one JSON object on stdout (warpdem --help)
    err = json.loads(capsys.readouterr().out)["error"]
    assert err["type"] == "InputError" and err["exit_code"] == 2 and "frames.npz" in err["message"]


def test_bad_input_truncated_or_incomplete_frames(tmp_path):
    """A truncated frames file, one missing the frames contract's keys or one missing body_vel is an
    InputError naming the file and what is missing, not a traceback (read through warpdem.io.frames)."""
    (tmp_path / "frames.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InputError, match="frames.npz: not a readable frames file"):
        uniformity_from_run(tmp_path)
    np.savez(tmp_path / "frames.npz", body_pos=np.zeros((2, 1, 3)), sphere_radius=np.ones(1))
    with pytest.raises(InputError, match=r"missing arrays \['time', 'sphere_pos'\]"):
        uniformity_from_run(tmp_path)
    np.savez(
        tmp_path / "frames.npz",
        time=np.zeros(2),
        sphere_pos=np.zeros((2, 1, 3)),
        body_pos=np.zeros((2, 1, 3)),
        sphere_radius=np.ones(1),
    )
    with pytest.raises(InputError, match="field 'body_vel' is missing"):
        uniformity_from_run(tmp_path)


def test_bad_input_nan_positions(tmp_path):
    """NaN landing or frame positions are an InputError naming the field."""
    xy = _lattice(0.1)
    xy[5, 1] = np.nan
    with pytest.raises(InputError, match="landing_xy"):
        throwing_uniformity(xy, np.ones(len(xy)))
    run = _write_run(tmp_path / "run", n_landing=100, n_in_machine=0)
    data = dict(np.load(run / "frames.npz"))
    data["body_pos"][3, 7, 2] = np.nan
    np.savez(run / "frames.npz", **data)
    with pytest.raises(InputError, match="body_pos"):
        uniformity_from_run(run)


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_bad_input_nonpositive_mass(bad):
    """A piece mass <= 0 is an InputError naming the mass and what is allowed."""
    xy = _lattice(0.1)
    m = np.ones(len(xy))
    m[4] = bad
    with pytest.raises(InputError, match=r"mass\[4\].*> 0 kg"):
        throwing_uniformity(xy, m)


def test_bad_input_nothing_landed_or_empty_point(tmp_path):
    """No piece on the ground, or a measuring point without pieces, is an InputError, not a made-up Y."""
    run = _write_run(tmp_path / "run", n_landing=0, n_in_machine=5)
    with pytest.raises(InputError, match="none of the 5 pieces"):
        uniformity_from_run(run)
    xy = _lattice(0.1)
    with pytest.raises(InputError, match="measuring point 3"):
        throwing_uniformity(xy, np.ones(len(xy)), centres=[5.0, 10.0, 40.0])
    with pytest.raises(InputError, match="overlap"):
        throwing_uniformity(xy, np.ones(len(xy)), centres=[5.0, 5.5, 6.0])


def test_picture_writes_png(tmp_path):
    """The landing map is written as a non-empty PNG."""
    rng = np.random.default_rng(2)
    xy = np.column_stack([rng.uniform(0, 20, 3000), rng.normal(2.0, 0.6, 3000)])
    r = throwing_uniformity(xy, rng.uniform(0.0025, 0.0045, 3000), outlet=0.0)
    path = landing_map(r, tmp_path / "sub" / "map.png")
    data = path.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_run_that_is_not_a_throwing_run_says_so(tmp_path, capsys):
    """A plate-drawing run (its result.json names the procedure) is not a throwing run: the command
    says exactly that, naming the record, instead of reporting overlapping measuring points; with
    --json as the error object. A run without a record whose landings are one small pile (the last
    frame of a smoke cylinder lift) is refused asking whether it is a throwing run."""
    import shutil
    from pathlib import Path

    from warpdem.cli import main

    data = Path(__file__).resolve().parent / "data"
    plate = data / "smoke_plate_run"
    with pytest.raises(InputError, match=r"not a throwing run: it is a plate_draw run \(result.json"):
        uniformity_from_run(plate)
    assert main(["measure", "uniformity", str(plate)]) == 2
    err = capsys.readouterr().err
    assert "not a throwing run" in err and "overlap" not in err
    assert main(["measure", "uniformity", str(plate), "--json"]) == 2
    assert "not a throwing run" in json.loads(capsys.readouterr().out)["error"]["message"]
    pile = tmp_path / "pile"
    pile.mkdir()
    shutil.copy(data / "smoke_cylinder_pile.npz", pile / "frames.npz")
    with pytest.raises(InputError, match=r"the landings span only 0\.\d+ m along x.*is this a throwing run"):
        uniformity_from_run(pile)
