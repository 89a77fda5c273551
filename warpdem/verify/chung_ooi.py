"""Chung & Ooi (2011), "Benchmark tests for verifying discrete element modelling codes at particle
impact level", Granular Matter 13:643–656 — tests 1 to 8 run through warpdem's own engine.

Parameters: ``docs/physics.md`` §7; tolerances: ``docs/physics.md``.
References are computed, not typed in: Hertz theory for tests 1–2 (peak force, maximum overlap and
contact time of an elastic impact), the input restitution for test 3, and the rigid-body limits of
oblique impacts in the gross-sliding regime (where they hold exactly: the tangential impulse is
mu times the normal impulse) for tests 4–8. The digitised curves of the paper
(``warpdem/verify/data/``) are compared too where they are curves of the same quantity.
Test 5 uses R = 10 mm (the normalised results of a Hertz impact do not depend on R).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.special import beta as beta_fn

from warpdem.clumps import ClumpTemplate
from warpdem.engine import Simulation
from warpdem.errors import InputError
from warpdem.materials import effective_youngs_modulus
from warpdem.scene import Material, Plane, Scene, SolverSettings
from warpdem.verify.checks import Check, check
from warpdem.verify.impacts import RIGID, Case, plane_sweep

__all__ = ["run", "hertz_impact", "MATERIALS"]

MATERIALS = {
    "glass": Material("glass", density=2800, youngs_modulus=4.8e10, poisson=0.20),
    "limestone": Material("limestone", density=2500, youngs_modulus=2.0e10, poisson=0.25),
    "al_alloy": Material("al_alloy", density=2699, youngs_modulus=7.0e10, poisson=0.30),
    "mg_alloy": Material("mg_alloy", density=1800, youngs_modulus=4.0e10, poisson=0.35),
    "al2o3": Material("al2o3", density=4000, youngs_modulus=3.8e11, poisson=0.23),
    "cast_iron": Material("cast_iron", density=7000, youngs_modulus=1.0e11, poisson=0.25),
    "al_alloy_t4": Material("al_alloy_t4", density=2700, youngs_modulus=7.0e10, poisson=0.33),
    "steel": Material("steel", density=7850, youngs_modulus=2.08e11, poisson=0.30),
    "polyethylene": Material("polyethylene", density=1400, youngs_modulus=1.0e9, poisson=0.40),
    "nylon": Material("nylon", density=1000, youngs_modulus=2.5e9, poisson=0.40),
    "copper": Material("copper", density=8900, youngs_modulus=1.2e11, poisson=0.35),
}

REF_DIR = Path(__file__).resolve().parent / "data"
SRC = "Chung & Ooi 2011"
HERTZ_TIME_FACTOR = 2.0 * 0.4 * beta_fn(0.4, 0.5)
"""t_c = factor * delta_max / v for an elastic Hertz impact: 2 * int_0^1 (1 - x^2.5)^-1/2 dx = 2.9432."""


def hertz_impact(e_eff: float, r_eff: float, m_eff: float, v: float) -> tuple[float, float, float]:
    """Elastic Hertz impact at relative speed v: (peak force [N], max overlap [m], duration [s])."""
    d = (15.0 * m_eff * v * v / (16.0 * e_eff * math.sqrt(r_eff))) ** 0.4
    return 4.0 / 3.0 * e_eff * math.sqrt(r_eff) * d**1.5, d, HERTZ_TIME_FACTOR * d / v


def _read_curve(name: str, series: str | None = None) -> np.ndarray | None:
    """Two columns of a digitised curve file; ``series`` picks the block after a '#<series>' label."""
    path = (REF_DIR / name).resolve()
    if not path.exists():
        raise InputError(f"{path}: the packaged Chung-Ooi reference curve is missing (reinstall warpdem)")
    rows, current = [], None
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("#"):
            current = line[1:].strip()
            continue
        if not line or (series is not None and current != series):
            continue
        rows.append([float(x) for x in line.replace(",", " ").split()[:2]])
    return np.array(rows) if rows else None


def _record_impact(sim: Simulation, n_steps: int, overlap_fn, force_fn):
    """Step one at a time; returns arrays of overlap [m] and force [N] per step."""
    ov, fo = np.zeros(n_steps), np.zeros(n_steps)
    for k in range(n_steps):
        sim.step(1)
        ov[k] = overlap_fn(sim)
        fo[k] = force_fn(sim)
    return ov, fo


def _curve_error(ov_um, f_kn, ref) -> float:
    """Mean relative error of our loading branch F(delta) at the reference overlaps (F > 10 % max)."""
    k = int(np.argmax(ov_um))
    x, y = ov_um[: k + 1], f_kn[: k + 1]
    m = ref[:, 1] > 0.1 * ref[:, 1].max()
    m &= ref[:, 0] <= x.max()
    sim = np.interp(ref[m, 0], x, y)
    return float(np.mean(np.abs(sim - ref[m, 1]) / ref[m, 1]))


def test1(material: str = "glass", steps_per_contact: int = 2000) -> list[Check]:
    """Two identical spheres, R = 10 mm, head-on at +-10 m/s, elastic."""
    mat = MATERIALS[material]
    r, v = 0.010, 10.0
    m = mat.density * 4 / 3 * math.pi * r**3
    e_eff = effective_youngs_modulus(mat.youngs_modulus, mat.poisson, mat.youngs_modulus, mat.poisson)
    f_ref, d_ref, t_ref = hertz_impact(e_eff, r / 2, m / 2, 2 * v)
    dt = t_ref / steps_per_contact
    gap = 1e-4 * r
    scene = Scene(gravity=(0, 0, 0), settings=SolverSettings(dt=dt, skin=0.05 * r))
    scene.add_material(mat)
    scene.set_interaction(mat.name, mat.name, friction=0.35, rolling_friction=0.0, restitution=1.0)
    tpl = scene.add_template(ClumpTemplate.sphere(r))
    scene.add_body(tpl, (-(r + gap / 2), 0, 0), mat.name, velocity=(v, 0, 0))
    scene.add_body(tpl, (r + gap / 2, 0, 0), mat.name, velocity=(-v, 0, 0))
    sim = Simulation(scene)
    n = int(math.ceil((gap / (2 * v) + 1.3 * t_ref) / dt))
    ov, fo = _record_impact(
        sim,
        n,
        lambda s: 2 * r - (s.body_positions()[1, 0] - s.body_positions()[0, 0]),
        lambda s: abs(s.body_forces()[0, 0]),
    )
    t_c = np.count_nonzero(ov > 0) * dt
    name = f"chung-ooi-1 {material}"
    rows = [
        check(name, "peak normal force [N]", fo.max(), f_ref, 0.01, "Hertz theory"),
        check(name, "maximum overlap [m]", ov.max(), d_ref, 0.01, "Hertz theory"),
        check(name, "contact duration [s]", t_c, t_ref, 0.01, "Hertz theory"),
        check(name, "rebound speed / impact speed", abs(sim.body_velocities()[0, 0]) / v, 1.0, 0.01, "e = 1"),
    ]
    ref = _read_curve("t1_force_vs_overlap.dat") if material == "glass" else None
    if ref is not None:
        err = _curve_error(ov * 1e6, fo / 1e3, ref)
        rows.append(
            check(
                name,
                "F(delta) mean error vs digitised curve",
                err,
                0.0,
                0.05,
                SRC + " Fig. (Kratos data)",
                scale=1.0,
            )
        )
    return rows


def test2(material: str = "al_alloy", steps_per_contact: int = 2000) -> list[Check]:
    """A sphere, R = 0.1 m, onto a rigid plane at 0.2 m/s, elastic; force read on the wall."""
    mat = MATERIALS[material]
    r, v = 0.10, 0.2
    m = mat.density * 4 / 3 * math.pi * r**3
    e_eff = effective_youngs_modulus(mat.youngs_modulus, mat.poisson, math.inf, 0.3)
    f_ref, d_ref, t_ref = hertz_impact(e_eff, r, m, v)
    dt = t_ref / steps_per_contact
    gap = 1e-4 * r
    scene = Scene(gravity=(0, 0, 0), settings=SolverSettings(dt=dt, skin=0.05 * r))
    scene.add_material(mat)
    scene.add_material(RIGID)
    scene.set_interaction(mat.name, mat.name, friction=0.0, rolling_friction=0.0, restitution=1.0)
    scene.set_interaction(mat.name, "rigid", friction=0.0, rolling_friction=0.0, restitution=1.0)
    tpl = scene.add_template(ClumpTemplate.sphere(r))
    scene.add_body(tpl, (0, 0, gap), mat.name, velocity=(0, 0, -v))
    scene.add_wall(Plane(material="rigid", position=(0, 0, -r)))
    sim = Simulation(scene)
    n = int(math.ceil((gap / v + 1.3 * t_ref) / dt))
    ov, fo = _record_impact(sim, n, lambda s: -s.body_positions()[0, 2], lambda s: abs(s.wall_forces()[0, 2]))
    t_c = np.count_nonzero(ov > 0) * dt
    name = f"chung-ooi-2 {material}"
    rows = [
        check(name, "peak normal force [N]", fo.max(), f_ref, 0.01, "Hertz theory"),
        check(name, "maximum overlap [m]", ov.max(), d_ref, 0.01, "Hertz theory"),
        check(name, "contact duration [s]", t_c, t_ref, 0.01, "Hertz theory"),
    ]
    ref = _read_curve("t2_force_vs_overlap.dat") if material == "al_alloy" else None
    if ref is not None:
        err = _curve_error(ov * 1e6, fo / 1e3, ref)
        rows.append(
            check(
                name,
                "F(delta) mean error vs digitised curve",
                err,
                0.0,
                0.05,
                SRC + " Fig. (Kratos data)",
                scale=1.0,
            )
        )
    return rows


def test3(
    material: str = "al2o3", restitutions=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.98)
) -> list[Check]:
    """Normal impacts at 3.9 m/s, R = 2.5 mm, on a rigid plane: rebound e equals the input e."""
    mat = MATERIALS[material]
    cases = [Case(mat, 0.0025, (0, 0, -3.9), restitution=e) for e in restitutions]
    _, vel, _ = plane_sweep(cases)
    name = f"chung-ooi-3 {material}"
    return [
        check(name, f"restitution at input e = {e:g}", vel[k, 2] / 3.9, e, 0.01, "input e (no clipping)")
        for k, e in enumerate(restitutions)
    ]


def test4(
    material: str = "al2o3",
    angles=(5, 10, 15, 20, 25, 30, 35, 40, 50, 60, 70, 80, 85),
    sliding_tolerance: float = 0.01,
) -> list[Check]:
    """Oblique impacts at |v| = 3.9 m/s, R = 2.5 mm, mu = 0.092, e = 0.98, no initial spin.
    Above tan(theta) = 3.5 mu (1 + e) (theta > 32.5 deg) the sphere slides throughout the contact and
    the rigid-body limits are exact: e_t = 1 - mu (1+e) / tan(theta), |omega'| = 5 mu (1+e) v_n / (2R)."""
    mat = MATERIALS[material]
    r, v, mu, e = 0.0025, 3.9, 0.092, 0.98
    th = np.radians(np.asarray(angles, dtype=float))
    cases = [Case(mat, r, (v * math.sin(a), 0, -v * math.cos(a)), friction=mu, restitution=e) for a in th]
    _, vel, om = plane_sweep(cases)
    e_t = vel[:, 0] / (v * np.sin(th))
    spin = np.abs(om[:, 1])
    name = f"chung-ooi-4 {material}"
    rows = []
    crit = math.degrees(math.atan(3.5 * mu * (1 + e)))
    for k, a in enumerate(angles):
        if a < crit + 7:  # the Mindlin compliance matters near and below the transition
            continue
        ref_et = 1 - mu * (1 + e) / math.tan(th[k])
        ref_w = 5 * mu * (1 + e) * v * math.cos(th[k]) / (2 * r)
        rows.append(
            check(
                name,
                f"tangential restitution at {a} deg",
                e_t[k],
                ref_et,
                sliding_tolerance,
                "rigid-body sliding limit",
            )
        )
        rows.append(
            check(
                name,
                f"rebound spin [rad/s] at {a} deg",
                spin[k],
                ref_w,
                sliding_tolerance,
                "rigid-body sliding limit",
            )
        )
    for fname, ours, label in (
        ("t4_tangential_cor_vs_angle.dat", e_t, "tangential restitution"),
        ("t4_rebound_spin_vs_angle.dat", spin, "rebound spin"),
    ):
        ref = _read_curve(fname)
        if ref is None or material != "al2o3":
            continue
        sim_at = np.interp(ref[:, 0], np.asarray(angles, float), ours)
        ref_y = np.abs(ref[:, 1])
        err = float(np.mean(np.abs(sim_at - ref_y)) / np.mean(ref_y))
        rows.append(
            check(
                name,
                f"{label} curve, mean error vs digitised curve 5-85 deg",
                err,
                0.0,
                0.10,
                SRC + " Fig. (Kratos data)",
                scale=1.0,
            )
        )
    return rows


def test5(material: str = "steel", psis=(8.0, 10.0, 15.0, 20.0)) -> list[Check]:
    """Constant normal velocity 5 m/s, tangential velocity V_st = psi mu V_cn, mu = 0.3, e = 1, on a
    rigid plane. Gross sliding for psi > 3.5 (1+e) = 7: recoil V'_st/(mu V_cn) = psi - 7 and
    r omega'/(mu V_cn) = -2.5 (1+e) = -5."""
    mat = MATERIALS[material]
    r, vn, mu = 0.010, 5.0, 0.3
    cases = [Case(mat, r, (p * mu * vn, 0, -vn), friction=mu, restitution=1.0) for p in psis]
    _, vel, om = plane_sweep(cases)
    # velocity of the contact point (at -r z from the centre)
    v_cp = vel[:, 0] + np.cross(om, np.array([0, 0, -r]))[:, 0]
    name = f"chung-ooi-5 {material}"
    rows = []
    # the lever arm is R - delta/2 (delta_max/R = 0.6 % for steel, 2.7 % for polyethylene at 5 m/s),
    # so the spin falls short of the rigid limit by about delta/2R: 2 % tolerance here
    for k, p in enumerate(psis):
        rows.append(
            check(
                name,
                f"recoil V'_st/(mu V_cn) at psi = {p:g} (error / psi)",
                v_cp[k] / (mu * vn),
                p - 7.0,
                0.02,
                "rigid-body sliding limit",
                scale=p,
            )
        )
        rows.append(
            check(
                name,
                f"spin r w'/(mu V_cn) at psi = {p:g}",
                -abs(om[k, 1]) * r / (mu * vn),
                -5.0,
                0.02,
                "rigid-body sliding limit",
            )
        )
    return rows


def _beta_rows(name: str, psis, v_cs: np.ndarray, v_cs_after: np.ndarray) -> list[Check]:
    return [
        check(
            name,
            f"beta = -V'_cs/V_cs at psi = {p:g}",
            -v_cs_after[k] / v_cs[k],
            p - 1.0,
            0.01,
            "rigid-body sliding limit (beta = psi - 1)",
        )
        for k, p in enumerate(psis)
    ]


def test6(material: str = "al_alloy_t4", psis=(0.2, 0.4, 0.6)) -> list[Check]:
    """Normal velocity 0.2 m/s, no tangential velocity, spin so that the contact point slides at
    V_cs; mu = 0.4, e = 0.5, R = 0.1 m, rigid plane. psi = 3.5 mu (1+e) V_cn / V_cs < 1: sliding
    throughout and beta = -V'_cs/V_cs = psi - 1."""
    mat = MATERIALS[material]
    r, vn, mu, e = 0.10, 0.2, 0.4, 0.5
    v_cs = np.array([3.5 * mu * (1 + e) * vn / p for p in psis])
    # omega = -V_cs / r about y makes the contact point (-r z) move at +V_cs in x
    cases = [Case(mat, r, (0, 0, -vn), (0, -vc / r, 0), friction=mu, restitution=e) for vc in v_cs]
    _, vel, om = plane_sweep(cases)
    after = vel[:, 0] + np.cross(om, np.array([0, 0, -r]))[:, 0]
    rows = _beta_rows(f"chung-ooi-6 {material}", psis, v_cs, after)
    ref = (
        _read_curve("t8_vs_t6_t7.dat", "Sphere vs rigid surface (Test 6)")
        if material == "al_alloy_t4"
        else None
    )
    if ref is not None:
        # the whole curve, rolling regime included, where Mindlin's tangential compliance makes beta > 0
        v_ref = 3.5 * mu * (1 + e) * vn / ref[:, 0]
        cases = [Case(mat, r, (0, 0, -vn), (0, -vc / r, 0), friction=mu, restitution=e) for vc in v_ref]
        _, vel, om = plane_sweep(cases)
        beta = -(vel[:, 0] + np.cross(om, np.array([0, 0, -r]))[:, 0]) / v_ref
        err = float(np.mean(np.abs(beta - ref[:, 1])))
        rows.append(
            check(
                f"chung-ooi-6 {material}",
                "beta(psi) curve, mean |error| vs digitised curve 0.19-24",
                err,
                0.0,
                0.03,
                SRC + " Fig. (Kratos data)",
                scale=1.0,
            )
        )
    return rows


def test7(material: str = "al_alloy_t4", psis=(0.2, 0.4)) -> list[Check]:
    """Two identical spheres, R = 0.1 m, head-on at +-0.2 m/s, each spinning at omega_0 about the
    same axis so that their surfaces slide past each other at 2 omega_0 R; mu = 0.4, e = 0.5. Each
    sphere's psi = 3.5 mu (1+e) v_n / (omega_0 R) < 1: sliding throughout, and each leaves with
    |v_t'| = mu (1+e) v_n and omega' = omega_0 - 5 mu (1+e) v_n / (2R)."""
    mat = MATERIALS[material]
    r, vn, mu, e = 0.10, 0.2, 0.4, 0.5
    name = f"chung-ooi-7 {material}"
    rows = []
    for p in psis:
        w0 = 3.5 * mu * (1 + e) * vn / (p * r)
        m = mat.density * 4 / 3 * math.pi * r**3
        e_eff = effective_youngs_modulus(mat.youngs_modulus, mat.poisson, mat.youngs_modulus, mat.poisson)
        _, _, t_ref = hertz_impact(e_eff, r / 2, m / 2, 2 * vn)
        dt = t_ref / 1500
        gap = 1e-4 * r
        scene = Scene(gravity=(0, 0, 0), settings=SolverSettings(dt=dt, skin=0.05 * r))
        scene.add_material(mat)
        scene.set_interaction(mat.name, mat.name, friction=mu, rolling_friction=0.0, restitution=e)
        tpl = scene.add_template(ClumpTemplate.sphere(r))
        scene.add_body(
            tpl, (-(r + gap / 2), 0, 0), mat.name, velocity=(vn, 0, 0), angular_velocity=(0, 0, w0)
        )
        scene.add_body(tpl, (r + gap / 2, 0, 0), mat.name, velocity=(-vn, 0, 0), angular_velocity=(0, 0, w0))
        sim = Simulation(scene)
        sim.step(int(math.ceil((gap / (2 * vn) + 1.5 * t_ref) / dt)))
        v1 = sim.body_velocities()[0]
        w1 = sim.body_angular_velocities()[0]
        rows.append(
            check(
                name,
                f"|v_t'| [m/s] at psi = {p:g}",
                abs(v1[1]),
                mu * (1 + e) * vn,
                0.01,
                "rigid-body sliding limit",
            )
        )
        rows.append(
            check(
                name,
                f"omega' [rad/s] at psi = {p:g}",
                w1[2],
                w0 - 5 * mu * (1 + e) * vn / (2 * r),
                0.01,
                "rigid-body sliding limit",
            )
        )
    return rows


def test8(material: str = "al_alloy_t4", psis=(0.2, 0.4, 0.6)) -> list[Check]:
    """A sphere (R = 0.1 m, 0.2 m/s normal, spin so its contact point slides at V_cs) onto a much
    larger, 1000x denser sphere (R = 0.5 m) at rest; mu = 0.4, e = 0.5. The large sphere is
    effectively rigid, so beta = psi - 1 in the sliding regime as in test 6."""
    mat = MATERIALS[material]
    heavy = Material(
        mat.name + "_heavy",
        density=mat.density * 1000,
        poisson=mat.poisson,
        youngs_modulus=mat.youngs_modulus,
    )
    r1, r2, vn, mu, e = 0.10, 0.50, 0.2, 0.4, 0.5
    v_cs = np.array([3.5 * mu * (1 + e) * vn / p for p in psis])
    m1 = mat.density * 4 / 3 * math.pi * r1**3
    e_eff = effective_youngs_modulus(mat.youngs_modulus, mat.poisson, mat.youngs_modulus, mat.poisson)
    _, _, t_ref = hertz_impact(e_eff, r1 * r2 / (r1 + r2), m1, vn)
    dt = t_ref / 1500
    gap = 1e-4 * r1
    scene = Scene(gravity=(0, 0, 0), settings=SolverSettings(dt=dt, skin=0.05 * r1))
    scene.add_material(mat)
    scene.add_material(heavy)
    for a, b in ((mat.name, mat.name), (mat.name, heavy.name), (heavy.name, heavy.name)):
        scene.set_interaction(a, b, friction=mu, rolling_friction=0.0, restitution=e)
    t1 = scene.add_template(ClumpTemplate.sphere(r1))
    t2 = scene.add_template(ClumpTemplate.sphere(r2))
    spacing = 3 * (r1 + r2)
    for k, vc in enumerate(v_cs):
        y = k * spacing
        scene.add_body(t2, (0, y, -r2), heavy.name)
        scene.add_body(
            t1, (0, y, r1 + gap), mat.name, velocity=(0, 0, -vn), angular_velocity=(0, -vc / r1, 0)
        )
    sim = Simulation(scene)
    sim.step(int(math.ceil((gap / vn + 1.5 * t_ref) / dt)))
    vel, om = sim.body_velocities()[1::2], sim.body_angular_velocities()[1::2]
    after = vel[:, 0] + np.cross(om, np.array([0, 0, -r1]))[:, 0]
    return _beta_rows(f"chung-ooi-8 {material}", psis, v_cs, after)


TESTS = {
    1: [("glass",), ("limestone",)],
    2: [("al_alloy",), ("mg_alloy",)],
    3: [("al2o3",), ("cast_iron",)],
    4: [("al2o3",), ("al_alloy_t4",)],
    5: [("steel",), ("polyethylene",)],
    6: [("al_alloy_t4",), ("nylon",)],
    7: [("al_alloy_t4",), ("copper",)],
    8: [("al_alloy_t4",), ("nylon",)],
}


def run(tests=None) -> list[Check]:
    """All Chung–Ooi tests (or the numbers in ``tests``), every material of each."""
    funcs = {1: test1, 2: test2, 3: test3, 4: test4, 5: test5, 6: test6, 7: test7, 8: test8}
    rows: list[Check] = []
    for t in tests or sorted(funcs):
        for args in TESTS[t]:
            rows.extend(funcs[t](*args))
    return rows
