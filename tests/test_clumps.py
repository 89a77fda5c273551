"""Clump templates and their mass properties against closed forms and independent quadrature."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import qmc

from warpdem.clumps import ClumpTemplate, MassProperties, mass_properties
from warpdem.errors import SceneError

R = 0.005  # sphere radius [m], a 10 mm stalk's
RHO = 1200.0  # density [kg/m^3]


def sphere_volume(r: float) -> float:
    return 4.0 / 3.0 * math.pi * r**3


def lens_volume(r: float, d: float) -> float:
    """Intersection of two spheres of radius r at centre distance d (0 <= d <= 2r)."""
    return math.pi * (4.0 * r + d) * (2.0 * r - d) ** 2 / 12.0


def cap_axial_moment(r: float, h: float) -> float:
    """Moment of a spherical cap of height h (unit density) about its symmetry axis."""
    return math.pi * h**3 * (20.0 * r**2 - 15.0 * r * h + 3.0 * h**2) / 30.0


def qmc_mass_properties(template: ClumpTemplate, density: float, m: int = 21):
    """Independent check: scrambled-Sobol quadrature of the union over its bounding box."""
    lo = (template.offsets - template.radii[:, None]).min(axis=0)
    hi = (template.offsets + template.radii[:, None]).max(axis=0)
    x = lo + (hi - lo) * qmc.Sobol(d=3, scramble=True, seed=7).random_base2(m)
    inside = np.zeros(len(x), dtype=bool)
    for c, r in zip(template.offsets, template.radii, strict=True):
        inside |= ((x - c) ** 2).sum(axis=1) <= r * r
    box = float(np.prod(hi - lo))
    pts = x[inside]
    volume = box * inside.mean()
    com = pts.mean(axis=0)
    d = pts - com
    second = d.T @ d / len(x) * box
    tensor = density * (np.eye(3) * np.trace(second) - second)
    return volume, com, np.linalg.eigvalsh(tensor)


def assert_right_handed(axes: np.ndarray) -> None:
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0, abs=1e-12)


def test_single_sphere_exact():
    """One sphere: V = 4/3 pi r^3, I = 2/5 m r^2 about every axis, identity frame."""
    mp = mass_properties(ClumpTemplate.sphere(R), RHO)
    assert mp.method == "exact" and mp.rel_error == 0.0
    assert mp.volume == pytest.approx(sphere_volume(R), rel=1e-14)
    assert mp.mass == pytest.approx(RHO * sphere_volume(R), rel=1e-14)
    np.testing.assert_allclose(mp.principal_inertia, 0.4 * mp.mass * R**2, rtol=1e-14)
    np.testing.assert_array_equal(mp.com, np.zeros(3))
    np.testing.assert_array_equal(mp.principal_axes, np.eye(3))


def test_two_touching_spheres_parallel_axis():
    """Two touching spheres: I_axial = 2 (2/5 m r^2), I_perp = 2 (2/5 m r^2 + m r^2)."""
    mp = mass_properties(ClumpTemplate.row(2, R, 2 * R), RHO)
    m = RHO * sphere_volume(R)
    assert mp.method == "exact"
    assert mp.volume == pytest.approx(2 * sphere_volume(R), rel=1e-14)
    expected = [2 * 0.4 * m * R**2, 2 * (0.4 * m * R**2 + m * R**2), 2 * (0.4 * m * R**2 + m * R**2)]
    np.testing.assert_allclose(mp.principal_inertia, expected, rtol=1e-13)
    np.testing.assert_allclose(np.abs(mp.principal_axes[:, 0]), [1.0, 0.0, 0.0], atol=1e-14)
    assert_right_handed(mp.principal_axes)


@pytest.mark.parametrize("d_over_r", [0.05, 0.5, 1.0, 1.5, 1.95])
def test_two_overlapping_spheres_lens_formulas(d_over_r):
    """Two overlapping spheres: V = 2 V_s - lens, I_axial = 2 (2/5 m_s r^2) - 2 I_cap, to rounding."""
    d = d_over_r * R
    mp = mass_properties(ClumpTemplate.row(2, R, d), RHO)
    assert mp.method == "axial-quadrature"
    assert mp.volume == pytest.approx(2 * sphere_volume(R) - lens_volume(R, d), rel=1e-12)
    i_axial = RHO * (2 * 0.4 * sphere_volume(R) * R**2 - 2 * cap_axial_moment(R, R - 0.5 * d))
    assert mp.principal_inertia[0] == pytest.approx(i_axial, rel=1e-12)
    assert mp.rel_error < 1e-12
    np.testing.assert_allclose(mp.com, 0.0, atol=1e-15)


def test_five_half_overlapping_spheres():
    """Row of 5 at spacing r: V = 5 V_s - 4 lens exactly (next neighbours only touch); inertia ~ QMC."""
    template = ClumpTemplate.row(5, R, R)
    mp = mass_properties(template, RHO)
    assert mp.method == "axial-quadrature"
    assert mp.volume == pytest.approx(5 * sphere_volume(R) - 4 * lens_volume(R, R), rel=1e-12)
    volume, com, moments = qmc_mass_properties(template, RHO)
    assert mp.volume == pytest.approx(volume, rel=1e-3)
    np.testing.assert_allclose(mp.principal_inertia, moments, rtol=1e-3)
    np.testing.assert_allclose(mp.com, com, atol=1e-3 * R)


def test_voxel_agrees_with_axial_within_stated_error():
    """The voxel method on a 40 mm stalk agrees with the exact axial integrals within its rel_error."""
    template = ClumpTemplate.stalk(0.040)
    axial = mass_properties(template, RHO)
    voxel = mass_properties(template, RHO, rel_tol=1e-4, method="voxel")
    assert axial.method == "axial-quadrature" and voxel.method == "voxel"
    assert voxel.rel_error <= 1e-4
    assert abs(voxel.volume / axial.volume - 1) <= voxel.rel_error
    np.testing.assert_array_less(
        np.abs(voxel.principal_inertia / axial.principal_inertia - 1), voxel.rel_error
    )
    np.testing.assert_allclose(voxel.com, axial.com, atol=voxel.rel_error * R)


def test_voxel_agrees_with_exact_for_disjoint_spheres():
    """Voxel quadrature of non-collinear touching spheres matches the parallel-axis sums within rel_error."""
    offsets = [[0, 0, 0], [2 * R, 0, 0], [R, math.sqrt(3) * R, 0], [R, math.sqrt(3) * R, 1.8 * R]]
    radii = [R, R, R, 0.8 * R]
    template = ClumpTemplate("touching", offsets, radii)
    exact = mass_properties(template, RHO)
    voxel = mass_properties(template, RHO, rel_tol=1e-4, method="voxel")
    assert exact.method == "exact"
    assert abs(voxel.volume / exact.volume - 1) <= voxel.rel_error
    np.testing.assert_array_less(
        np.abs(voxel.principal_inertia / exact.principal_inertia - 1), voxel.rel_error
    )


def test_general_overlapping_clump_against_qmc():
    """A bent, overlapping 6-sphere clump (voxel method) matches quasi-Monte Carlo to 1e-3."""
    offsets = [
        [0, 0, 0],
        [R, 0, 0],
        [2 * R, 0, 0],
        [2.5 * R, 0.8 * R, 0],
        [2.8 * R, 1.6 * R, 0.4 * R],
        [0, 0, R],
    ]
    radii = [R, R, 0.9 * R, 0.8 * R, 0.7 * R, 0.6 * R]
    template = ClumpTemplate("bent", offsets, radii)
    mp = mass_properties(template, RHO)
    assert mp.method == "voxel" and mp.rel_error <= 1e-5
    volume, com, moments = qmc_mass_properties(template, RHO)
    assert mp.volume == pytest.approx(volume, rel=1e-3)
    np.testing.assert_allclose(mp.principal_inertia, moments, rtol=1e-3)
    np.testing.assert_allclose(mp.com, com, atol=1e-3 * R)
    assert_right_handed(mp.principal_axes)


def test_rotated_row_has_smallest_moment_along_its_direction():
    """A stalk along any direction has its smallest moment about that direction and its COM mid-way."""
    base = ClumpTemplate.stalk(0.045)
    rot = Rotation.from_euler("zyx", [37.0, -61.0, 12.0], degrees=True).as_matrix()
    shift = np.array([0.1, -0.02, 0.3])
    template = ClumpTemplate("rotated", base.offsets @ rot.T + shift, base.radii)
    mp, ref = mass_properties(template, RHO), mass_properties(base, RHO)
    assert mp.method == "axial-quadrature"
    assert abs(mp.principal_axes[:, 0] @ rot[:, 0]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(mp.principal_inertia, ref.principal_inertia, rtol=1e-12)
    assert mp.principal_inertia[0] < mp.principal_inertia[1]
    np.testing.assert_allclose(mp.com, shift, atol=1e-15)
    assert_right_handed(mp.principal_axes)
    body = mp.body_offsets(template)
    np.testing.assert_allclose(body[:, 1:], 0.0, atol=1e-15)
    np.testing.assert_allclose(body[:, 0], base.offsets[:, 0] * np.sign(body[-1, 0] - body[0, 0]), atol=1e-15)


def test_body_frame_is_central_and_principal():
    """Body offsets have zero mass-weighted mean and the inertia in the body frame is diagonal."""

    def unit(v):
        return np.asarray(v, dtype=float) / np.linalg.norm(v)

    radii = [0.005, 0.003, 0.0035, 0.002]
    c0 = np.array([0.001, 0.002, -0.003])
    c1 = c0 + (radii[0] + radii[1]) * unit([1.0, 0.3, 0.0])  # each sphere touches the one before
    c2 = c0 + (radii[0] + radii[2]) * unit([-0.2, 1.0, 0.4])
    c3 = c1 + (radii[1] + radii[3]) * unit([0.1, -0.2, 1.0])
    offsets = [c0, c1, c2, c3]
    template = ClumpTemplate("lumpy", offsets, radii)
    mp = mass_properties(template, RHO)
    assert mp.method == "exact"
    body = mp.body_offsets(template)
    masses = RHO * 4.0 / 3.0 * math.pi * template.radii**3
    np.testing.assert_allclose(masses @ body, 0.0, atol=1e-16)
    in_body = mp.principal_axes.T @ mp.inertia_tensor @ mp.principal_axes
    np.testing.assert_allclose(
        in_body, np.diag(mp.principal_inertia), atol=1e-14 * mp.principal_inertia.max()
    )
    again = mass_properties(ClumpTemplate("lumpy_body", body, radii), RHO)
    np.testing.assert_allclose(again.com, 0.0, atol=1e-17)
    off_diag = again.inertia_tensor - np.diag(np.diag(again.inertia_tensor))
    assert np.abs(off_diag).max() <= 1e-12 * mp.principal_inertia.max()
    np.testing.assert_allclose(np.diag(again.inertia_tensor), mp.principal_inertia, rtol=1e-12)
    assert_right_handed(mp.principal_axes)


def test_isotropic_clumps_get_a_valid_frame():
    """Equal-moment clumps (sphere, concentric spheres, cube of 8) get an orthonormal right-handed frame."""
    cube = np.array([[x, y, z] for x in (-R, R) for y in (-R, R) for z in (-R, R)])
    templates = [
        ClumpTemplate.sphere(R),
        ClumpTemplate("concentric", np.zeros((2, 3)), [R, 0.5 * R]),
        ClumpTemplate("cube8", cube, np.full(8, R)),
    ]
    for template in templates:
        mp = mass_properties(template, RHO)
        assert_right_handed(mp.principal_axes)
        np.testing.assert_allclose(mp.principal_inertia, mp.principal_inertia.mean(), rtol=1e-12)
    assert mass_properties(templates[1], RHO).volume == pytest.approx(sphere_volume(R), rel=1e-12)


@pytest.mark.parametrize("length", [0.030, 0.035, 0.040, 0.0437, 0.045, 0.050])
def test_stalk_ends_at_half_length(length):
    """stalk(L) spans exactly ±L/2 along x with spacing close to half a diameter."""
    diameter = 0.010
    stalk = ClumpTemplate.stalk(length, diameter)
    x = stalk.offsets[:, 0]
    assert (x - stalk.radii).min() == pytest.approx(-0.5 * length, abs=1e-15)
    assert (x + stalk.radii).max() == pytest.approx(0.5 * length, abs=1e-15)
    np.testing.assert_array_equal(stalk.offsets[:, 1:], 0.0)
    np.testing.assert_allclose(stalk.radii, 0.5 * diameter)
    n = stalk.n_spheres
    assert n == round(2 * (length - diameter) / diameter) + 1
    spacing = np.diff(x)
    np.testing.assert_allclose(spacing, (length - diameter) / (n - 1), rtol=1e-12)
    assert abs(spacing[0] - 0.5 * diameter) <= 0.25 * diameter / (n - 1) + 1e-15


def test_stalk_explicit_spacing_and_single_sphere():
    """An explicit spacing is adjusted to keep the ends at ±L/2; L = diameter gives one sphere."""
    stalk = ClumpTemplate.stalk(0.037, 0.010, spacing=0.004)
    assert stalk.n_spheres == round(0.027 / 0.004) + 1
    np.testing.assert_allclose(np.diff(stalk.offsets[:, 0]), 0.027 / (stalk.n_spheres - 1), rtol=1e-12)
    assert (stalk.offsets[:, 0] + stalk.radii).max() == pytest.approx(0.0185, abs=1e-15)
    one = ClumpTemplate.stalk(0.010, 0.010)
    assert one.n_spheres == 1 and one.radii[0] == 0.005


def test_stalk_volume_is_below_spherocylinder():
    """Half-overlapping spheres fill 90-100 % of the spherocylinder with the same length and diameter."""
    length, diameter = 0.040, 0.010
    mp = mass_properties(ClumpTemplate.stalk(length, diameter), RHO)
    r = 0.5 * diameter
    spherocylinder = math.pi * r**2 * (length - diameter) + sphere_volume(r)
    assert 0.9 * spherocylinder < mp.volume < spherocylinder


def test_templates_are_immutable_values():
    """Templates hold read-only float64 arrays, compare by value and hash consistently."""
    a, b = ClumpTemplate.stalk(0.040), ClumpTemplate.stalk(0.040)
    assert a == b and hash(a) == hash(b) and a != ClumpTemplate.stalk(0.045)
    assert a.offsets.dtype == np.float64 and not a.offsets.flags.writeable and not a.radii.flags.writeable
    assert isinstance(mass_properties(a, RHO), MassProperties)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ClumpTemplate("t", np.zeros((3, 3)), [R, R, -R]), "ClumpTemplate[t].radii[2]"),
        (lambda: ClumpTemplate("t", [[0, 0, 0], [np.nan, 0, 0]], [R, R]), "ClumpTemplate[t].offsets[1]"),
        (lambda: ClumpTemplate("t", [[0, 0, 0], [2.1 * R, 0, 0]], [R, R]), "ClumpTemplate[t].offsets[1]"),
        (lambda: ClumpTemplate("t", np.zeros((2, 2)), [R, R]), "ClumpTemplate[t].offsets"),
        (lambda: ClumpTemplate("t", np.zeros((0, 3)), []), "ClumpTemplate[t].radii"),
        (lambda: ClumpTemplate.stalk(0.009, 0.010, name="s"), "ClumpTemplate[s].length"),
        (lambda: ClumpTemplate.stalk(0.040, 0.010, spacing=0.0, name="s"), "ClumpTemplate[s].spacing"),
        (lambda: mass_properties(ClumpTemplate.sphere(R), 0.0), "density"),
        (lambda: mass_properties(ClumpTemplate.sphere(R), -1.0), "density"),
        (lambda: mass_properties(ClumpTemplate.row(2, R, R), RHO, method="exact"), "method"),
        (lambda: mass_properties(ClumpTemplate.sphere(R), RHO, rel_tol=0.0), "rel_tol"),
    ],
)
def test_rejected_inputs_name_the_field(make, field):
    """Invalid templates, densities and methods raise SceneError naming the field."""
    with pytest.raises(SceneError, match=re.escape(field)):
        make()


def test_disconnected_spheres_report_the_gap():
    """A sphere that does not reach the others is named with its gap to the nearest surface."""
    with pytest.raises(SceneError, match=r"offsets\[2\].*connected.*0\.001 m"):
        ClumpTemplate("t", [[0, 0, 0], [R, 0, 0], [3 * R + 0.001, 0, 0]], [R, R, R])
