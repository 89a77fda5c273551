"""Angle of repose instrument (warpdem.measure.repose, .images) and `warpdem measure angle`."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from warpdem.cli import main
from warpdem.errors import InputError
from warpdem.measure import (
    load_frame,
    measure_angle_from_image,
    measure_angle_from_spheres,
    measure_angle_heightmap,
    measure_angle_surface,
    render_silhouette,
    write_picture,
)

ANGLES = list(range(15, 61, 5))
SS = 4  # supersampling of the synthetic drawings (anti-aliased edges after INTER_AREA)


def _photo(
    angle_deg: float, *, kind: str = "cone", seed: int = 0, dark: bool = True, half_base: float = 480.0
):
    """A noisy grey 'photo' of a cone (both flanks) or a wedge (one flank and a vertical wall).

    The flank between 0.2 H and 0.8 H is straight at ``angle_deg``; the top is rounded and the toe has a
    low skirt (both outside the fit window); the edge carries random bumps and dents of 2-5 px, then
    the picture is blurred, gets grey noise and 2 % salt-and-pepper pixels.
    """
    rng = np.random.default_rng(seed)
    slope = math.tan(math.radians(angle_deg))
    height = half_base * slope
    rows, cols = int(height + 80), int(2 * half_base + 240)
    cx, base = cols / 2 + rng.uniform(-20, 20), rows - 25.0
    big = np.zeros((rows * SS, cols * SS), np.uint8)

    def fill(points, value):
        pts = np.round(np.array(points) * SS * 16).astype(np.int32)
        cv2.fillPoly(big, [pts], value, lineType=cv2.LINE_8, shift=4)

    if kind == "cone":
        fill([(cx - half_base, base), (cx, base - height), (cx + half_base, base)], 255)
        flank_x = [(-1, lambda u: cx - half_base * (1 - u)), (1, lambda u: cx + half_base * (1 - u))]
        skirt = [(cx - 1.06 * half_base, base), (cx + 1.06 * half_base, base)]
    else:
        wall = cx + 0.25 * half_base
        fill([(wall - half_base, base), (wall, base - height), (wall, base)], 255)
        flank_x = [(-1, lambda u: wall - half_base * (1 - u))]
        skirt = [(wall - 1.06 * half_base, base), (wall, base)]
    # rounded top: cut above 0.9 H, put a cap on; a skirt 0.05 H high at the toe
    tip_x = cx if kind == "cone" else wall
    fill([(0, 0), (cols, 0), (cols, base - 0.9 * height), (0, base - 0.9 * height)], 0)
    cap_r = 0.1 * height / slope
    cv2.ellipse(
        big,
        (int(tip_x * SS), int((base - 0.9 * height) * SS)),
        (int(cap_r * SS), int(0.05 * height * SS)),
        0,
        180,
        360 if kind == "cone" else 270,
        255,
        -1,
    )
    fill([skirt[0], (skirt[0][0], base - 0.02 * height), (skirt[1][0], base - 0.02 * height), skirt[1]], 255)
    for _, x_of in flank_x:
        for _ in range(40):
            u = rng.uniform(0.05, 0.85)
            centre = (int(x_of(u) * SS), int((base - height * u) * SS))
            cv2.circle(big, centre, int(rng.uniform(2, 5) * SS), 255 if rng.random() < 0.5 else 0, -1)
    img = cv2.resize(big, (cols, rows), interpolation=cv2.INTER_AREA).astype(np.float64)
    if dark:
        img = 255 - img
    img = cv2.GaussianBlur(40 + img * (170 / 255), (0, 0), 1.5) + rng.normal(0, 8, img.shape)
    img = np.clip(img, 0, 255).astype(np.uint8)
    salt = rng.random(img.shape) < 0.02
    img[salt] = rng.choice(np.array([0, 255], np.uint8), size=int(salt.sum()))
    return img


def _sphere_cone(angle_deg: float, *, radius: float = 0.005, base_r: float = 0.15, seed: int = 0):
    """Spheres of one radius on a jittered close-packed lattice, centres filling z < tan(angle) (R - r)."""
    rng = np.random.default_rng(seed)
    d = 2 * radius
    g = np.arange(-base_r - d, base_r + 2 * d, d)
    layers = []
    for k, z in enumerate(
        np.arange(radius, base_r * math.tan(math.radians(angle_deg)) + d, d * math.sqrt(2 / 3))
    ):
        x, y = np.meshgrid(g, g * math.sqrt(3) / 2)
        x = x + (np.arange(x.shape[0])[:, None] % 2) * radius + (k % 3) * radius
        y = y + (k % 3) * radius / math.sqrt(3)
        layers.append(np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1))
    pos = np.concatenate(layers) + rng.uniform(-0.3 * radius, 0.3 * radius, (sum(map(len, layers)), 3))
    rho = np.hypot(pos[:, 0], pos[:, 1])
    pos = pos[(pos[:, 2] >= 0.7 * radius) & (pos[:, 2] < math.tan(math.radians(angle_deg)) * (base_r - rho))]
    return pos, np.full(len(pos), radius)


def _write_run(folder, pos, radii, *, last_speed=0.0):
    """A run folder whose frames.npz holds a falling cloud as frame 0 and the pile as frame 1."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    first = pos + rng.normal(0, 0.01, pos.shape) + [0, 0, 0.3]
    frames = np.stack([first, pos]).astype(np.float32)
    vel = np.zeros_like(frames)
    vel[1, :, 0] = last_speed
    s = len(radii)
    np.savez(
        folder / "frames.npz",
        time=np.array([0.0, 2.5]),
        sphere_pos=frames,
        sphere_radius=radii,
        sphere_body=np.arange(s),
        body_pos=frames,
        body_quat=np.tile([0, 0, 0, 1.0], (2, s, 1)),
        body_vel=vel,
    )
    return folder


def _run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("kind", ["cone", "wedge"])
def test_synthetic_photos_within_half_degree(kind):
    """Noisy, rough-edged photos of cones and wedges drawn at 15-60 deg measure within 0.5 deg."""
    errors = []
    for k, angle in enumerate(ANGLES):
        res = measure_angle_from_image(_photo(angle, kind=kind, seed=k, dark=k % 2 == 0))
        errors.append(res.angle_deg - angle)
        assert len(res.views[0].flanks) == (2 if kind == "cone" else 1)
    assert max(map(abs, errors)) < 0.5, errors


def test_wedge_wall_is_dropped_and_reported():
    """A wedge's vertical wall is not taken for a slope: it is dropped with the reason stated."""
    res = measure_angle_from_image(_photo(35, kind="wedge"))
    view = res.views[0]
    assert [f.side for f in view.flanks] == ["left"]
    assert "right" in view.dropped and "vertical" in view.dropped["right"]
    assert res.sd_of == "none" and res.sd_deg == 0.0


def test_cli_30_degree_wedge_png(tmp_path, capsys):
    """`warpdem measure angle WEDGE.png --json` prints 30 +- 0.5 deg with the per-view list and source."""
    png = tmp_path / "wedge30.png"
    cv2.imwrite(str(png), _photo(30, kind="wedge", seed=3))
    rc, out, _ = _run_cli(["measure", "angle", str(png), "--json"], capsys)
    assert rc == 0
    data = json.loads(out)
    assert abs(data["angle_deg"] - 30) < 0.5
    assert {"sd_deg", "views", "source"} <= data.keys() and len(data["views"]) == 1
    assert data["source"]["paths"] == [str(png)]


def test_several_photos_are_several_views(tmp_path):
    """Three photos give three views, their mean and their sample standard deviation."""
    imgs = [_photo(a, seed=a) for a in (28, 30, 32)]
    res = measure_angle_from_image(imgs)
    per_view = [v.angle_deg for v in res.views]
    assert res.sd_of == "views" and len(per_view) == 3
    assert res.angle_deg == pytest.approx(np.mean(per_view)) and res.sd_deg == pytest.approx(
        np.std(per_view, ddof=1)
    )
    assert abs(res.angle_deg - 30) < 0.5 and abs(res.sd_deg - 2) < 0.5


def test_silhouette_discs_at_true_size():
    """A rendered sphere is a disc of its true area and height at the stated pixel size."""
    px = 2e-4
    sil = render_silhouette(np.array([[0.01, -0.02, 0.03]]), np.array([0.005]), pixel_size=px, azimuth_deg=30)
    area = (sil.image > 0).sum() * px * px
    assert area == pytest.approx(math.pi * 0.005**2, rel=0.01)
    rows = np.flatnonzero((sil.image > 0).any(axis=1))
    top = sil.base_z + (sil.image.shape[0] - rows[0]) * px
    assert top == pytest.approx(0.035, abs=px)
    assert sil.image.dtype == np.uint8 and set(np.unique(sil.image)) == {0, 255}


@pytest.mark.parametrize("angle", [25, 40])
def test_sphere_pile_silhouette_and_heightmap_agree(angle):
    """A cone of 5 mm spheres: silhouettes and the 3-D height map agree within 2 deg, near the built angle."""
    pos, rad = _sphere_cone(angle, seed=angle)
    sil = measure_angle_from_spheres(pos, rad, views=3)
    hmap = measure_angle_heightmap(pos, rad)
    assert [v.azimuth_deg for v in sil.views] == [0.0, 60.0, 120.0]
    assert abs(sil.angle_deg - hmap.angle_deg) < 2.0
    assert abs(sil.angle_deg - angle) < 1.5 and abs(hmap.angle_deg - angle) < 1.5
    assert hmap.height == pytest.approx(math.tan(math.radians(angle)) * 0.15, rel=0.1)
    surf = measure_angle_surface(pos, rad)
    assert surf.method == "surface" and len(surf.sectors) == 1 and surf.sd_deg == 0.0
    assert abs(surf.angle_deg - angle) < 1.5


def test_run_folder_through_cli(tmp_path, capsys):
    """A run folder's last frame is measured (stuck spheres left out by --z-max); --frame picks another."""
    pos, rad = _sphere_cone(35, seed=2)
    stuck = np.array([[0.0, 0.0, 0.20], [0.03, 0.0, 0.22], [0.0, 0.04, 0.21]])
    run = _write_run(tmp_path / "run", np.vstack([pos, stuck]), np.full(len(pos) + 3, 0.005))
    rc, out, _ = _run_cli(["measure", "angle", str(run), "--json", "--z-max", "0.15"], capsys)
    assert rc == 0
    data = json.loads(out)
    assert abs(data["angle_deg"] - 35) < 1.5 and len(data["views"]) == 3
    assert abs(data["heightmap"]["angle_deg"] - data["angle_deg"]) < 2.0
    assert data["source"]["frame"] == 1 and data["source"]["time_s"] == 2.5
    assert load_frame(run, 0).index == 0
    rc, out, _ = _run_cli(["measure", "angle", str(run), "--z-max", "0.15", "--views", "2"], capsys)
    assert rc == 0 and "angle of repose" in out and "height map" in out


def test_picture_is_written(tmp_path, capsys):
    """--picture writes a non-empty PNG holding every view, for runs and for photos."""
    pos, rad = _sphere_cone(30, seed=4)
    run = _write_run(tmp_path / "run", pos, rad)
    pic = tmp_path / "aor.png"
    rc, out, _ = _run_cli(["measure", "angle", str(run), "--picture", str(pic)], capsys)
    assert rc == 0 and str(pic) in out
    img = cv2.imread(str(pic))
    assert img is not None and img.ndim == 3 and img.shape[1] > 3 * img.shape[0] // 2
    photo_pic = write_picture(measure_angle_from_image(_photo(45)), tmp_path / "photo.png")
    assert photo_pic.stat().st_size > 1000


def test_bad_inputs_raise_input_error(tmp_path):
    """Missing file, blank image, folder without frames.npz, truncated frames: InputError naming the path."""
    missing = tmp_path / "nothing.png"
    with pytest.raises(InputError, match=str(missing)):
        measure_angle_from_image(missing)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 300), 200, np.uint8))
    with pytest.raises(InputError, match="no pile"):
        measure_angle_from_image(blank)
    empty_run = tmp_path / "run_without_frames"
    empty_run.mkdir()
    with pytest.raises(InputError, match=str(empty_run)):
        load_frame(empty_run)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "frames.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InputError, match="frames.npz"):
        load_frame(broken)
    with pytest.raises(InputError, match="frame 7"):
        load_frame(_write_run(tmp_path / "ok", *_sphere_cone(30)), 7)


@pytest.mark.parametrize("case", ["missing", "blank", "no_frames", "moving", "not_landed"])
def test_cli_bad_input_exit_code_2(tmp_path, capsys, case):
    """Bad input (no file, no pile, no frames, pile moving or not yet formed): exit 2, the path named."""
    path = tmp_path / {"missing": "none.png", "blank": "blank.png"}.get(case, "run")
    argv = ["measure", "angle", str(path)]
    if case == "blank":
        cv2.imwrite(str(path), np.zeros((100, 100), np.uint8))
    elif case == "no_frames":
        path.mkdir()
    elif case in ("moving", "not_landed"):
        _write_run(path, *_sphere_cone(30), last_speed=0.3 if case == "moving" else 0.0)
        argv += ["--frame", "0"] if case == "not_landed" else []
    rc, out, err = _run_cli(argv, capsys)
    assert rc == 2 and str(path) in err and "Traceback" not in err + out and out == ""
    assert {"moving": "still moving", "not_landed": "above the platform"}.get(case, "") in err


def test_ground_connected_keeps_the_pile_and_drops_pieces_held_up_high():
    """The contact graph's ground-touching components: a cone of spheres and a piece lying beside it
    stay; a clump resting on a (removed) cylinder's rim 0.3 m up and a lone flying sphere drop out."""
    from warpdem.measure import ground_connected

    r = 0.005
    pile = []
    for k, m in enumerate((7, 5, 3, 1)):  # a stepped pyramid: each sphere sits on the one below it
        c = (np.arange(m) - (m - 1) / 2) * 2 * r
        pile += [[x, y, r + k * 1.98 * r] for x in c for y in c]
    pile = np.array(pile)
    beside = np.array([[0.2, 0.0, r], [0.2 + 1.0 * r, 0.0, r]])  # a 2-sphere clump on the ground
    held = np.array([[0.05, 0.0, 0.3], [0.05 + r, 0.0, 0.3]])  # a clump up on a rim
    flying = np.array([[-0.1, 0.1, 0.15]])
    pos = np.vstack([pile, beside, held, flying])
    keep = ground_connected(pos, np.full(len(pos), r))
    n = len(pile) + len(beside)
    assert keep[:n].all() and not keep[n:].any()


def _box_slope(angle_deg: float, *, radius=0.005, length=0.25, width=0.15, top=0.12, cut=0.03, seed=0):
    """Spheres on a jittered lattice filling a box (0 < x < length, |y| < width / 2) below the surface
    h(x) = min(top, cut + tan(angle) (length - x)): a bed left by a drawn plate, its slope meeting
    the front at the cut height."""
    rng = np.random.default_rng(seed)
    d = 2 * radius
    g = (
        np.mgrid[
            radius : length - radius + 1e-9 : d,
            -width / 2 + radius : width / 2 - radius + 1e-9 : d,
            radius : top + d : d,
        ]
        .reshape(3, -1)
        .T
    )
    g = g + rng.uniform(-0.2 * radius, 0.2 * radius, g.shape)
    h = np.minimum(top, cut + math.tan(math.radians(angle_deg)) * (length - g[:, 0]))
    return g[g[:, 2] < h], radius


@pytest.mark.parametrize("angle", [30, 45])
def test_box_slope_of_a_built_slope(angle):
    """measure_box_slope on a bed with a built slope reads the built angle within 2 deg, on the side
    view and on the height map's strips, and its window starts above the cut height."""
    from warpdem.measure import measure_box_slope

    pos, r = _box_slope(angle, seed=angle)
    rig = {"length": 0.25, "width": 0.15}
    slope = measure_box_slope(pos, np.full(len(pos), r), rig)
    assert abs(slope["silhouette"].angle_deg - angle) < 2.0
    assert abs(slope["heightmap_angle_deg"] - angle) < 2.0 and len(slope["heightmap"]["strips"]) == 3
    assert 0.025 < slope["window"]["silhouette_cut_height_m"] < 0.045


def test_box_slope_without_a_side_slope_keeps_the_height_map():
    """A bed whose one side stands full height to the front (the side view's projection has no
    slope above its cut) but whose other strips slope: the side silhouette is None with its reason,
    the height map's strips that slope are measured; with no slope at all, InputError names both."""
    from warpdem.errors import InputError
    from warpdem.measure import measure_box_slope

    pos, r = _box_slope(35, seed=3)
    flat, _ = _box_slope(89.9, seed=4)  # stands to the front at full height
    pos = np.vstack([pos[pos[:, 1] < 0.0], flat[flat[:, 1] >= 0.0]])
    rig = {"length": 0.25, "width": 0.15}
    slope = measure_box_slope(pos, np.full(len(pos), r), rig)
    assert slope["silhouette"] is None and "side view" in slope["silhouette_error"]
    strips = slope["heightmap"]["strips"]
    sloped = [s for s in strips if s["y_to_m"] < 0.0]  # the strip wholly on the sloping side
    assert len(strips) < 3 and len(sloped) == 1 and abs(sloped[0]["angle_deg"] - 35) < 3.0
    with pytest.raises(InputError, match="no strip has a slope to fit.*side view"):
        measure_box_slope(flat, np.full(len(flat), r), rig)


def test_box_spheres_leave_out_pieces_above_the_box():
    """A piece carried up by the drawn plate (above the box's height) is not in the box."""
    from warpdem.measure.box import box_spheres

    body = np.array([[0.1, 0.0, 0.05], [0.24, 0.0, 0.31], [0.1, 0.0, 0.05]])
    sph = np.repeat(body, 2, axis=0)
    owner = np.repeat(np.arange(3), 2)
    rig = {"length": 0.25, "width": 0.15}
    assert box_spheres(sph, owner, body, rig).tolist() == [True] * 6
    assert box_spheres(sph, owner, body, {**rig, "height": 0.25}).tolist() == (
        [True, True, False, False, True, True]
    )
