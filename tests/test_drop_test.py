"""The drop test (warpdem.procedures.drop_test): pieces dropped end-on onto a stalk and a steel
plate, measured by the rebound of their centre of mass; checked against the Hertz-Mindlin law with
EDEM's damping integrated independently (scipy, with gravity during the contact), against each
plate's own pair restitution, and bad rigs refused."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from warpdem.errors import InputError
from warpdem.fidelity import get_fidelity
from warpdem.procedures.drop_test import DropRig, run_drop_test
from warpdem.procedures.stalks import STALK_POISSON, STEEL

G = 9.81


def hertz_rebound(e: float, m: float, radius: float, e_star: float, height: float) -> float:
    """e_app of a rigid body of mass m [kg] dropped from ``height`` [m] onto one sphere contact of
    radius ``radius`` [m] against a flat (R* = radius), under gravity, with EDEM's normal law
    F = 4/3 E* sqrt(R*) d^1.5 - 2 sqrt(5/6) beta sqrt(S_n m) v_n (contact.py's docstring)."""
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    v0 = math.sqrt(2 * G * height)

    def rhs(t, y):
        d, v = y  # overlap [m], its rate [m/s] (positive = approaching)
        dd = max(d, 0.0)
        s_n = 2 * e_star * math.sqrt(radius * dd)
        damping = 2 * math.sqrt(5 / 6) * beta * math.sqrt(s_n * m) * v
        f = 4 / 3 * e_star * math.sqrt(radius) * dd**1.5 - damping
        return [v, G - f / m]

    def leave(t, y):
        return y[0] + (1e-12 if t < 1e-6 else 0.0)

    leave.terminal, leave.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], events=leave, rtol=1e-10, atol=1e-14, max_step=1e-5)
    v_out = -sol.y_events[0][0][1]
    return math.sqrt(v_out**2 / (2 * G) / height)


def test_an_end_on_drop_rebounds_as_the_hertz_law_with_gravity_says(tmp_path):
    """tilt 0: each piece lands on its end sphere alone and rebounds straight up, so e_app is the
    1-D Hertz-Mindlin impact of the whole piece's mass (m* = the body's mass, EDEM's clump rule),
    a little below the pair's e because gravity acts during the contact. At 2 % of the Rayleigh
    time the engine agrees to 0.002; at the smoke preset's 25 % (about 20 steps a contact) the
    time stepping costs up to 0.02."""
    rig = DropRig(pieces=10, tilt_deg=(0.0, 0.0))
    params = {"restitution_stalk_stalk": 0.3, "restitution_stalk_steel": 0.7}
    fine = replace(get_fidelity("smoke"), name="smoke_fine_dt", rayleigh_fraction=0.02)
    r = run_drop_test(params, fine, 2, tmp_path / "run", rig=rig)
    coarse = run_drop_test(params, "smoke", 2, rig=rig).record["e_app"]
    rec = r.record
    mass = np.load(tmp_path / "run" / "frames.npz")["body_mass"]
    g_stalk = rec["fidelity"]["shear_modulus"]
    e_stalk = 2 * g_stalk * (1 + STALK_POISSON)
    e_steel = 2 * STEEL["shear_modulus"] * (1 + STEEL["poisson"])
    star = {
        "stalk": 1 / (2 * (1 - STALK_POISSON**2) / e_stalk),
        "steel": 1 / ((1 - STALK_POISSON**2) / e_stalk + (1 - STEEL["poisson"] ** 2) / e_steel),
    }
    for i, (plate, e_app) in enumerate(zip(rec["plate"], rec["e_app"], strict=True)):
        e = params[f"restitution_stalk_{plate}"]
        expect = hertz_rebound(e, float(mass[i]), 0.005, star[plate], rig.height)
        assert expect < e
        assert e_app == pytest.approx(expect, abs=0.002), (i, plate, e_app, expect)
        assert coarse[i] == pytest.approx(expect, abs=0.02), (i, plate, coarse[i], expect)
    assert r.restitution_stalk == pytest.approx(np.mean(rec["e_app"][0::2]))
    saved = json.loads((tmp_path / "run" / "result.json").read_text())
    assert saved["restitution_steel"] == pytest.approx(r.restitution_steel)
    assert (tmp_path / "run" / "drop.png").is_file()


def test_each_plate_measures_its_own_pair_and_a_stiffer_stalk_comes_closer_to_e():
    """The stalk plate reads the stalk-stalk restitution only, the steel plate stalk-steel only;
    at the quick preset's stiffer stalk (shorter contacts) e_app is nearer e than at smoke."""
    rig = DropRig(pieces=8)
    a = run_drop_test({"restitution_stalk_stalk": 0.3, "restitution_stalk_steel": 0.6}, "smoke", 0, rig=rig)
    b = run_drop_test({"restitution_stalk_stalk": 0.6, "restitution_stalk_steel": 0.6}, "smoke", 0, rig=rig)
    assert b.restitution_stalk - a.restitution_stalk > 0.25
    assert b.restitution_steel == pytest.approx(a.restitution_steel, abs=1e-3)
    q = run_drop_test({"restitution_stalk_stalk": 0.3, "restitution_stalk_steel": 0.6}, "quick", 0, rig=rig)
    assert abs(q.restitution_stalk - 0.3) < abs(a.restitution_stalk - 0.3)
    assert a.record["restitution_stalk_sd"] < 0.01  # tilts of 0-5 deg barely scatter


def test_a_moisture_law_reaches_the_drop_test():
    """moisture_restitution (stalk-stalk) lowers the stalk plate's rebound at a wetter condition."""
    rig = DropRig(pieces=4)
    eff = [{"name": "moisture_restitution", "params": {"slope": -0.6}}]
    dry = run_drop_test(None, "smoke", 0, rig=rig, effects=eff, conditions={"moisture": 20.0})
    wet = run_drop_test(None, "smoke", 0, rig=rig, effects=eff, conditions={"moisture": 50.0})
    assert dry.restitution_stalk - wet.restitution_stalk > 0.12
    assert dry.restitution_steel == pytest.approx(wet.restitution_steel, abs=1e-6)


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("pieces", 1, "pieces"),
        ("height", 0.0, "height"),
        ("tilt_deg", (10.0, 5.0), "tilt_deg"),
        ("lane_spacing", 0.01, "lane_spacing"),
    ],
)
def test_bad_rigs_are_refused_naming_the_field(field, value, words):
    with pytest.raises(InputError, match=words):
        run_drop_test(None, "smoke", 0, rig=DropRig(**{field: value}))
