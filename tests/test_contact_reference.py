"""Per-contact reference tests: each contact ``wp.func`` of the engine, called through a small test
kernel on random inputs, against a NumPy (float64) transcription of its equation as
``warpdem/engine/contact.py``'s docstring and ``docs/physics.md`` state it: Hertz–Mindlin
with EDEM damping and the Coulomb cap, the rolling models (standard, EPSD, cdt) and the distance
to a triangle of mesh walls. Each test also checks that the random inputs reach every branch of the
equation (sticking and sliding, below and at the rolling cap, face and edge regions), so it cannot
pass on one branch alone.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpdem.engine.contact import (
    ROLL_CDT,
    ROLL_EPSD,
    ROLL_STANDARD,
    cdt_torque,
    contact_response,
    epsd_torque,
    hertz_mindlin,
)
from warpdem.engine.wall_geometry import closest_on_triangle

N = 4000
SQRT_5_6 = np.sqrt(5.0 / 6.0)


@wp.kernel
def _hm_kernel(
    n: wp.array(dtype=wp.vec3),
    delta: wp.array(dtype=float),
    v_rel: wp.array(dtype=wp.vec3),
    shear: wp.array(dtype=wp.vec3),
    prm: wp.array(dtype=float, ndim=2),
    clip: int,
    f_out: wp.array(dtype=wp.vec3),
    s_out: wp.array(dtype=wp.vec3),
    fn_out: wp.array(dtype=float),
):
    i = wp.tid()
    f, s, fn = hertz_mindlin(
        n[i],
        delta[i],
        v_rel[i],
        shear[i],
        prm[i, 0],
        prm[i, 1],
        prm[i, 2],
        prm[i, 3],
        prm[i, 4],
        prm[i, 5],
        prm[i, 6],
        clip,
    )
    f_out[i] = f
    s_out[i] = s
    fn_out[i] = fn


@wp.kernel
def _epsd_kernel(
    n: wp.array(dtype=wp.vec3),
    w_rel: wp.array(dtype=wp.vec3),
    roll: wp.array(dtype=wp.vec3),
    prm: wp.array(dtype=float, ndim=2),
    m_out: wp.array(dtype=wp.vec3),
    th_out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    m, th = epsd_torque(
        n[i],
        prm[i, 0],
        prm[i, 1],
        w_rel[i],
        roll[i],
        prm[i, 2],
        prm[i, 3],
        prm[i, 4],
        prm[i, 5],
        prm[i, 6],
        prm[i, 7],
    )
    m_out[i] = m
    th_out[i] = th


@wp.kernel
def _cdt_kernel(
    n: wp.array(dtype=wp.vec3),
    w_rel: wp.array(dtype=wp.vec3),
    prm: wp.array(dtype=float, ndim=2),
    m_out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    m_out[i] = cdt_torque(n[i], prm[i, 0], w_rel[i], prm[i, 1], prm[i, 2])


@wp.kernel
def _response_kernel(
    n: wp.array(dtype=wp.vec3),
    v_rel: wp.array(dtype=wp.vec3),
    w_rel: wp.array(dtype=wp.vec3),
    shear: wp.array(dtype=wp.vec3),
    roll: wp.array(dtype=wp.vec3),
    prm: wp.array(dtype=float, ndim=2),
    rolling_model: int,
    f_out: wp.array(dtype=wp.vec3),
    m_out: wp.array(dtype=wp.vec3),
    s_out: wp.array(dtype=wp.vec3),
    th_out: wp.array(dtype=wp.vec3),
    fr_out: wp.array(dtype=float),
):
    i = wp.tid()
    f, m, s, th, fr = contact_response(
        n[i],
        prm[i, 0],
        v_rel[i],
        w_rel[i],
        shear[i],
        roll[i],
        prm[i, 1],
        prm[i, 2],
        prm[i, 3],
        prm[i, 4],
        prm[i, 5],
        prm[i, 6],
        prm[i, 7],
        prm[i, 8],
        prm[i, 9],
        rolling_model,
        0,
        prm[i, 10],
    )
    f_out[i] = f
    m_out[i] = m
    s_out[i] = s
    th_out[i] = th
    fr_out[i] = fr


@wp.kernel
def _triangle_kernel(
    p: wp.array(dtype=wp.vec3),
    a: wp.array(dtype=wp.vec3),
    b: wp.array(dtype=wp.vec3),
    c: wp.array(dtype=wp.vec3),
    q_out: wp.array(dtype=wp.vec3),
    region_out: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    q, region = closest_on_triangle(p[i], a[i], b[i], c[i])
    q_out[i] = q
    region_out[i] = region


# -- helpers ------------------------------------------------------------------------------------
def _arr(x, dtype=wp.vec3):
    return wp.array(np.asarray(x, np.float32), dtype=dtype, device="cpu")


def _out(dtype=wp.vec3):
    return wp.zeros(N, dtype=dtype, device="cpu")


def _unit(rng, n=N):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _dot(a, b):
    return np.sum(a * b, axis=1, keepdims=True)


def _tangent(v, n):
    return v - _dot(v, n) * n


def _carry(h, n):
    """A history vector carried into the plane normal to n, its length kept (LIGGGHTS' rule)."""
    length = np.linalg.norm(h, axis=1, keepdims=True)
    p = _tangent(h, n)
    lp = np.linalg.norm(p, axis=1, keepdims=True)
    return np.where(lp > 0, p * length / np.where(lp > 0, lp, 1.0), p)


def _close(got, ref, rel=2e-4):
    """Float32 kernel against float64 reference: per row, within rel of the row's magnitude."""
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    scale = np.max(np.abs(ref), axis=-1, keepdims=True) if ref.ndim > 1 else np.abs(ref)
    err = np.abs(got - ref)
    bad = err > rel * scale + 1e-30
    assert not bad.any(), (
        f"{bad.any(axis=-1).sum() if ref.ndim > 1 else bad.sum()} rows differ; worst "
        + str(np.max(err / (scale + 1e-30)))
    )


def _hm_inputs(rng):
    """Random sphere contacts: radii 1-10 mm, overlaps up to 5 % of R*, E* 1e6-1e9 Pa, G* ~ E*/2.5,
    e in 0.05..0.95 (beta < 0), mu 0.05-1, springs from 0 to beyond the Coulomb limit."""
    n = _unit(rng)
    r_eff = rng.uniform(0.0005, 0.005, N)
    delta = r_eff * rng.uniform(1e-4, 0.05, N)
    e_eff = 10 ** rng.uniform(6, 9, N)
    g_eff = e_eff / rng.uniform(2.2, 3.0, N)
    m_eff = 1000.0 * r_eff**3 * rng.uniform(1, 8, N)
    e = rng.uniform(0.05, 0.95, N)
    beta = np.log(e) / np.sqrt(np.log(e) ** 2 + np.pi**2)
    mu = rng.uniform(0.05, 1.0, N)
    dt = rng.uniform(1e-7, 1e-5, N)
    v_rel = rng.normal(size=(N, 3)) * rng.uniform(0.001, 2.0, (N, 1))
    # the tangential spring (any direction: it is carried into the tangent plane) from 0 to about
    # 3x the length at which the spring alone reaches the Coulomb limit
    f_el = 4.0 / 3.0 * e_eff * np.sqrt(r_eff) * delta**1.5
    s_t = 8.0 * g_eff * np.sqrt(r_eff * delta)
    shear = _unit(rng) * (mu * f_el / s_t * rng.uniform(0, 3, N))[:, None]
    shear[: N // 10] = 0.0  # a new contact
    prm = np.stack([r_eff, m_eff, e_eff, g_eff, beta, mu, dt], axis=1)
    return n, delta, v_rel, shear, prm


def hertz_mindlin_ref(n, delta, v_rel, shear, prm, clip=False):
    """The module docstring's Hertz–Mindlin, in float64: (force on i, new spring, F_n,el, sliding)."""
    r_eff, m_eff, e_eff, g_eff, beta, mu, dt = (prm[:, k : k + 1] for k in range(7))
    d = delta[:, None]
    s_n = 2.0 * e_eff * np.sqrt(r_eff * d)
    s_t = 8.0 * g_eff * np.sqrt(r_eff * d)
    v_n = _dot(v_rel, n)
    v_t = v_rel - v_n * n
    f_el = 4.0 / 3.0 * e_eff * np.sqrt(r_eff) * d**1.5
    f_n = f_el - 2.0 * SQRT_5_6 * beta * np.sqrt(s_n * m_eff) * v_n
    if clip:
        f_n = np.maximum(f_n, 0.0)
    s = _carry(shear, n) + v_t * dt
    f_t = -s_t * s + 2.0 * SQRT_5_6 * beta * np.sqrt(s_t * m_eff) * v_t
    f_t_len = np.linalg.norm(f_t, axis=1, keepdims=True)
    lim = mu * f_el
    slide = f_t_len > lim
    f_t = np.where(slide, f_t * lim / np.where(f_t_len > 0, f_t_len, 1.0), f_t)
    s = np.where(slide, -f_t / s_t, s)
    return -f_n * n + f_t, s, f_el[:, 0], slide[:, 0], f_t_len[:, 0] / lim[:, 0]


def _run_hm(n, delta, v_rel, shear, prm, clip):
    f, s, fn = _out(), _out(), _out(float)
    wp.launch(
        _hm_kernel,
        dim=N,
        inputs=[_arr(n), _arr(delta, float), _arr(v_rel), _arr(shear), _arr(prm, float), int(clip)],
        outputs=[f, s, fn],
        device="cpu",
    )
    return f.numpy(), s.numpy(), fn.numpy()


# -- tests ----------------------------------------------------------------------------------------
def test_hertz_mindlin_matches_its_equations():
    """Normal force (elastic + EDEM damping), tangential spring carried into the tangent plane,
    tangential damping and the Coulomb cap mu F_n,el with the spring reset while sliding."""
    rng = np.random.default_rng(17)
    n, delta, v_rel, shear, prm = _hm_inputs(rng)
    f, s, fn = _run_hm(n, delta, v_rel, shear, prm, clip=False)
    f_ref, s_ref, fn_ref, slide, ratio = hertz_mindlin_ref(n, delta, v_rel, shear, prm)
    assert 0.1 * N < slide.sum() < 0.9 * N  # both sticking and sliding contacts
    sure = np.abs(ratio - 1.0) > 1e-3  # float32 may decide the other way right at the limit
    assert sure.sum() > 0.99 * N
    _close(fn, fn_ref)
    _close(f[sure], f_ref[sure])
    _close(s[sure], s_ref[sure])
    # the Coulomb cap holds exactly where it slides: |F_t| = mu F_n,el
    f_t = _tangent(f.astype(np.float64), n)
    np.testing.assert_allclose(
        np.linalg.norm(f_t, axis=1)[slide & sure], (prm[:, 5] * fn_ref)[slide & sure], rtol=2e-4
    )


def test_hertz_mindlin_clips_only_when_asked():
    """With clip, a normal force that the damping would make attractive is 0; without, it is not."""
    rng = np.random.default_rng(18)
    n, delta, v_rel, shear, prm = _hm_inputs(rng)
    v_rel = v_rel - 5.0 * n  # separating fast: the damping outweighs the elastic force
    for clip in (False, True):
        f, _, _ = _run_hm(n, delta, v_rel, shear, prm, clip)
        f_ref, _, _, _, ratio = hertz_mindlin_ref(n, delta, v_rel, shear, prm, clip)
        sure = np.abs(ratio - 1.0) > 1e-3
        _close(f[sure], f_ref[sure])
        # the force on i towards j beyond the rounding of the tangential part along n
        f64 = f.astype(np.float64)
        attractive = _dot(f64, n)[:, 0] > 1e-3 * np.linalg.norm(f64, axis=1)
        assert attractive.any() != clip


def _epsd_inputs(rng):
    n = _unit(rng)
    r_eff = rng.uniform(0.0005, 0.005, N)
    delta = r_eff * rng.uniform(1e-4, 0.05, N)
    e_eff = 10 ** rng.uniform(6, 9, N)
    f_n = 4.0 / 3.0 * e_eff * np.sqrt(r_eff) * delta**1.5
    mu_r = rng.uniform(0.01, 0.3, N)
    eta_r = rng.uniform(0.0, 1.0, N)
    inertia_r = 1.4 * 1000.0 * r_eff**3 * rng.uniform(1, 8, N) * r_eff**2
    dt = rng.uniform(1e-7, 1e-5, N)
    w_rel = rng.normal(size=(N, 3)) * rng.uniform(0.1, 200.0, (N, 1))
    k_r = 2.25 * (f_n / delta) * mu_r**2 * r_eff**2
    roll = _unit(rng) * (mu_r * f_n * r_eff / k_r * rng.uniform(0, 2.5, N))[:, None]
    prm = np.stack([delta, f_n, r_eff, e_eff, mu_r, eta_r, inertia_r, dt], axis=1)
    return n, w_rel, roll, prm


def epsd_ref(n, w_rel, roll, prm):
    """EPSD (Ai et al. 2011) as the module docstring states it: (torque on i, new angle, at cap)."""
    delta, f_n, r_eff, e_eff, mu_r, eta_r, inertia_r, dt = (prm[:, k : k + 1] for k in range(8))
    w_t = _tangent(w_rel, n)
    th = _carry(roll, n) + w_t * dt
    k_n = f_n / delta  # secant normal stiffness F_n,el / delta
    k_r = 2.25 * k_n * mu_r**2 * r_eff**2
    m = -k_r * th
    k_r = np.where(k_r > 0, k_r, np.inf)  # (mu_r = 0 rows: no spring; their angle is not compared)
    m_lim = mu_r * f_n * r_eff
    m_len = np.linalg.norm(m, axis=1, keepdims=True)
    cap = m_len > m_lim
    m_capped = m * m_lim / np.where(m_len > 0, m_len, 1.0)
    m = np.where(cap, m_capped, m - eta_r * 2.0 * np.sqrt(inertia_r * k_r) * w_t)
    th = np.where(cap, -m_capped / k_r, th)
    return m, th, cap[:, 0], (m_len / np.where(m_lim > 0, m_lim, np.inf))[:, 0]


def test_epsd_torque_matches_its_equations():
    """Rolling spring k_r = 2.25 k_n mu_r^2 R*^2 on the carried relative rotation, capped at
    mu_r F_n,el R* (angle reset to the cap), viscous part eta_r 2 sqrt(I_r k_r) below the cap."""
    rng = np.random.default_rng(19)
    n, w_rel, roll, prm = _epsd_inputs(rng)
    m, th = _out(), _out()
    wp.launch(
        _epsd_kernel,
        dim=N,
        inputs=[_arr(n), _arr(w_rel), _arr(roll), _arr(prm, float)],
        outputs=[m, th],
        device="cpu",
    )
    m_ref, th_ref, cap, ratio = epsd_ref(n, w_rel, roll, prm)
    assert 0.2 * N < cap.sum() < 0.8 * N  # both below and at the cap
    sure = np.abs(ratio - 1.0) > 1e-3
    _close(m.numpy()[sure], m_ref[sure])
    _close(th.numpy()[sure], th_ref[sure])


def cdt_ref(n, w_rel, f_n, r_eff, mu_r):
    """LIGGGHTS cdt: -mu_r F_n,el R* w_r / |w_r|, w_r = w_rel without its normal part."""
    w_r = _tangent(w_rel, n)
    wl = np.linalg.norm(w_r, axis=1, keepdims=True)
    return np.where(wl > 0, -(mu_r * f_n * r_eff)[:, None] * w_r / np.where(wl > 0, wl, 1.0), 0.0)


def test_cdt_torque_matches_its_equation():
    """Constant torque mu_r F_n,el R* against the relative rotation's tangential part; 0 for no
    relative rotation. (A relative rotation along n alone is not tested: w_r is then float32
    rounding noise, which the kernel normalises into a full torque of arbitrary direction.)"""
    rng = np.random.default_rng(20)
    n = _unit(rng)
    w_rel = rng.normal(size=(N, 3)) * rng.uniform(0.1, 100.0, (N, 1))
    w_rel[:10] = 0.0
    f_n = 10 ** rng.uniform(-3, 2, N)
    r_eff = rng.uniform(0.0005, 0.005, N)
    mu_r = rng.uniform(0.01, 0.3, N)
    m = _out()
    wp.launch(
        _cdt_kernel,
        dim=N,
        inputs=[_arr(n), _arr(w_rel), _arr(np.stack([f_n, r_eff, mu_r], axis=1), float)],
        outputs=[m],
        device="cpu",
    )
    got = m.numpy()
    _close(got[10:], cdt_ref(n, w_rel, f_n, r_eff, mu_r)[10:])
    assert not got[:10].any()
    np.testing.assert_allclose(np.linalg.norm(got[10:], axis=1), (mu_r * f_n * r_eff)[10:], rtol=1e-5)


def test_contact_response_dispatches_the_rolling_models():
    """The one pair/wall response: its force and spring are Hertz–Mindlin's for every rolling model;
    standard gives the torque per unit arm mu_r F_n,el (applied along -omega_i by the integrator) and
    no torque, cdt and EPSD their torques and (EPSD only) the new rolling angle."""
    rng = np.random.default_rng(21)
    n, delta, v_rel, shear, hm = _hm_inputs(rng)
    r_eff, m_eff, e_eff, g_eff, beta, mu, dt = hm.T
    _, w_rel, roll, ep = _epsd_inputs(rng)
    mu_r, eta_r, inertia_r = ep[:, 4], ep[:, 5], ep[:, 6]
    mu_r[:100] = 0.0  # no rolling resistance on these pairs
    prm = np.stack([delta, r_eff, m_eff, e_eff, g_eff, beta, mu, mu_r, eta_r, inertia_r, dt], axis=1)
    f_ref, s_ref, fn_ref, _, ratio = hertz_mindlin_ref(n, delta, v_rel, shear, hm)
    sure = np.abs(ratio - 1.0) > 1e-3
    ep_ref = np.stack([delta, fn_ref, r_eff, e_eff, mu_r, eta_r, inertia_r, dt], axis=1)
    m_epsd, th_epsd, _, ratio_r = epsd_ref(n, w_rel, roll, ep_ref)
    for model in (ROLL_STANDARD, ROLL_CDT, ROLL_EPSD):
        outs = [_out(), _out(), _out(), _out(), _out(float)]
        wp.launch(
            _response_kernel,
            dim=N,
            inputs=[_arr(n), _arr(v_rel), _arr(w_rel), _arr(shear), _arr(roll), _arr(prm, float), int(model)],
            outputs=outs,
            device="cpu",
        )
        f, m, s, th, fr = (o.numpy() for o in outs)
        _close(f[sure], f_ref[sure])
        _close(s[sure], s_ref[sure])
        if model == ROLL_STANDARD:
            _close(fr, mu_r * fn_ref)
            assert not m.any() and np.array_equal(th, roll.astype(np.float32))
        elif model == ROLL_CDT:
            _close(m[100:], cdt_ref(n, w_rel, fn_ref, r_eff, mu_r)[100:])
            assert not fr.any() and np.array_equal(th, roll.astype(np.float32))
        else:
            ok = (np.abs(ratio_r - 1.0) > 1e-3)[100:]
            _close(m[100:][ok], m_epsd[100:][ok])
            _close(th[100:][ok], th_epsd[100:][ok])
            assert not fr.any()
        assert not m[:100].any() and not fr[:100].any()  # mu_r = 0: no rolling resistance


def closest_on_triangle_ref(p, a, b, c):
    """Closest point of triangle abc to p, by another route than Ericson's regions: the projection
    on the plane if its barycentric coordinates are all >= 0 (face, 0), else the nearest of the
    three edges' closest points (edge or vertex, 1). Also returns the smallest barycentric
    coordinate (near 0: the two regions meet)."""
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    q = p - _dot(p - a, nrm) * nrm
    # barycentric coordinates of q
    v0, v1, v2 = b - a, c - a, q - a
    d00, d01, d11 = _dot(v0, v0), _dot(v0, v1), _dot(v1, v1)
    d20, d21 = _dot(v2, v0), _dot(v2, v1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    u = 1.0 - v - w
    bary_min = np.minimum(np.minimum(u, v), w)[:, 0]
    inside = bary_min >= 0.0

    def seg(p, s0, s1):
        d = s1 - s0
        t = np.clip(_dot(p - s0, d) / _dot(d, d), 0.0, 1.0)
        return s0 + t * d

    cands = np.stack([seg(p, a, b), seg(p, b, c), seg(p, c, a)])
    dist = np.linalg.norm(cands - p[None], axis=2)
    edge = cands[np.argmin(dist, axis=0), np.arange(len(p))]
    return np.where(inside[:, None], q, edge), np.where(inside, 0, 1), bary_min


def test_closest_on_triangle_matches_a_projection_and_edges():
    """The closest point and its region (face interior or edge/vertex) of random triangles, points
    above the face and all around it, against a projection + barycentric test + nearest edge."""
    rng = np.random.default_rng(22)
    a, b, c = (rng.uniform(-1, 1, (N, 3)) for _ in range(3))
    # half the points are above or below the face (inside its prism), half anywhere around it
    bary = rng.dirichlet(np.ones(3), N)
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    above = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c + nrm * rng.uniform(-0.5, 0.5, (N, 1))
    around = rng.uniform(-2, 2, (N, 3))
    p = np.where((np.arange(N) % 2 == 0)[:, None], above, around)
    # well-shaped triangles only (a sliver's barycentric test is ill-conditioned in float32)
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.max(
        [np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)], 0
    )
    good = area2 > 0.05 * longest**2
    q, region = _out(), _out(wp.int32)
    wp.launch(
        _triangle_kernel,
        dim=N,
        inputs=[_arr(p), _arr(a), _arr(b), _arr(c)],
        outputs=[q, region],
        device="cpu",
    )
    q_ref, region_ref, bary_min = closest_on_triangle_ref(p, a, b, c)
    sure = good & (np.abs(bary_min) > 1e-4)  # not on the border between the regions
    assert sure.sum() > 0.8 * N
    assert 0.3 * sure.sum() < (region_ref[sure] == 0).sum() < 0.7 * sure.sum()  # both regions
    np.testing.assert_array_equal(region.numpy()[sure], region_ref[sure])
    np.testing.assert_allclose(q.numpy()[good], q_ref[good], atol=2e-5)
    # the closest point is no farther than any vertex (a property, independent of both routes)
    d = np.linalg.norm(q.numpy() - p, axis=1)
    for v in (a, b, c):
        assert np.all(d <= np.linalg.norm(v - p, axis=1) + 1e-5)
