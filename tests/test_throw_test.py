"""The throw test (warpdem.procedures.throw_test): pieces launched like a thrower's, measured where
they first touch the ground; checked against the ballistic range in vacuum and against the drag
law's equation of motion integrated independently (scipy), and bad rigs refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from warpdem.errors import InputError
from warpdem.procedures.throw_test import ThrowRig, run_throw_test, vacuum_range

RIG = ThrowRig(pieces=6)


def test_in_vacuum_every_piece_lands_at_its_ballistic_range(tmp_path):
    r = run_throw_test(None, "smoke", 3, tmp_path / "run", rig=RIG)
    rec = r.record
    assert r.landed == 6 and rec["landed"] == 6
    x = np.array(rec["touchdown_x_m"])
    vac = np.array(rec["vacuum_distance_m"])
    # touchdown is detected every 0.2 ms (< 2 mm at 10 m/s) after the lowest sphere reaches z = 0
    assert np.all(np.abs(x - vac) < 4e-3), np.abs(x - vac).max()
    assert rec["max_vacuum_deviation"] < 1e-3
    assert r.throw_distance_m == pytest.approx(x.mean())
    assert not [w for w in rec["warnings"] if "ballistic" in w]
    saved = json.loads((tmp_path / "run" / "result.json").read_text())
    assert saved["throw_distance_m"] == pytest.approx(r.throw_distance_m)
    assert (tmp_path / "run" / "throw.png").is_file() and (tmp_path / "run" / "frames.npz").is_file()


def test_with_air_drag_the_touchdown_matches_the_drag_equation(tmp_path):
    """m dv/dt = m g - 1/2 rho C_d pi r_eq^2 |v| v, r_eq the volume-equivalent radius (the
    catalogue's air_drag), integrated by scipy from each piece's launch to the height at which its
    lowest point touches (the pieces do not rotate: no torque acts in flight)."""
    cd, rho_air = 1.1, 1.2
    r = run_throw_test(
        None,
        "smoke",
        3,
        tmp_path / "run",
        rig=RIG,
        effects=[{"name": "air_drag", "params": {"drag_coefficient": cd, "air_density": rho_air}}],
    )
    rec = r.record
    mass = np.load(tmp_path / "run" / "frames.npz")["body_mass"]
    density = rec["parameters"]["density"]
    x = np.array(rec["touchdown_x_m"])
    vac = np.array(rec["vacuum_distance_m"])
    assert np.all(x < vac - 0.05)  # drag shortens every throw
    speed = np.array(rec["launch"]["speed_m_s"])
    elev = np.radians(rec["launch"]["elevation_deg"])
    for i in range(len(x)):
        r_eq = (3 * mass[i] / density / (4 * math.pi)) ** (1 / 3)
        k = 0.5 * rho_air * cd * math.pi * r_eq**2 / mass[i]
        drop = rec["launch"]["drop_m"][i]  # the fall of the piece's lowest point to the ground
        assert vac[i] == pytest.approx(float(vacuum_range(speed[i], elev[i], drop)))

        def rhs(_t, y, k=k):
            v = y[2:]
            return [v[0], v[1], -k * np.hypot(*v) * v[0], -9.81 - k * np.hypot(*v) * v[1]]

        def ground(_t, y, drop=drop):
            return y[1] + drop

        ground.terminal, ground.direction = True, -1
        sol = solve_ivp(
            rhs,
            (0, 5),
            [0, 0, speed[i] * math.cos(elev[i]), speed[i] * math.sin(elev[i])],
            events=ground,
            rtol=1e-10,
            atol=1e-12,
        )
        x_ode = sol.y_events[0][0][0]
        assert x[i] == pytest.approx(x_ode, abs=5e-3), (i, x[i], x_ode)


@pytest.mark.parametrize(
    "rig, field",
    [
        (ThrowRig(pieces=0), "pieces"),
        (ThrowRig(height=-1.0), "height"),
        (ThrowRig(speed=(10.0, 8.0)), "speed"),
        (ThrowRig(elevation_deg=(0.0, 95.0)), "elevation_deg"),
        (ThrowRig(lane_spacing=0.01), "lane_spacing"),
    ],
)
def test_bad_rigs_are_refused_naming_the_field(rig, field):
    with pytest.raises(InputError, match=f"ThrowRig.{field}"):
        run_throw_test(None, "smoke", 0, None, rig=rig)


def test_a_piece_that_never_lands_in_the_time_cap_is_reported(tmp_path):
    rig = ThrowRig(pieces=2, height=3.0, time_cap=0.05)
    with pytest.raises(InputError, match="no piece touched the ground"):
        run_throw_test(None, "smoke", 0, tmp_path / "run", rig=rig)
    assert "error" in json.loads((tmp_path / "run" / "result.json").read_text())
