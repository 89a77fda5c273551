"""Out-of-range inputs are rejected when the scene is built, naming the field and the allowed range."""

import math
import warnings

import pytest
from helpers import soft_scene, sphere

from warpdem.engine import Simulation, TimeStepWarning
from warpdem.errors import SceneError
from warpdem.materials import rayleigh_time_step
from warpdem.scene import CylinderShell, Material, Motion, SolverSettings


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(restitution=0.0), "restitution"),
        (dict(restitution=1.2), "restitution"),
        (dict(friction=-0.1), "friction"),
        (dict(rolling_friction=-0.01), "rolling_friction"),
        (dict(restitution=math.nan), "restitution"),
    ],
)
def test_bad_interactions_are_rejected(kwargs, field):
    """Restitution outside (0, 1] and negative frictions are refused with the field named."""
    scene = soft_scene()
    args = dict(friction=0.5, rolling_friction=0.0, restitution=0.5) | kwargs
    with pytest.raises(SceneError, match=field) as err:
        scene.set_interaction("p", "w", **args)
    assert "p/w" in str(err.value)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(density=-1.0, poisson=0.3, youngs_modulus=1e7), "density"),
        (dict(density=1000.0, poisson=0.3, youngs_modulus=0.0), "youngs_modulus"),
        (dict(density=1000.0, poisson=0.3, shear_modulus=-5.0), "shear_modulus"),
        (dict(density=1000.0, poisson=0.6, youngs_modulus=1e7), "poisson"),
        (dict(density=1000.0, poisson=0.3), "shear_modulus"),
    ],
)
def test_bad_materials_are_rejected(kwargs, field):
    """Non-positive density or moduli, Poisson ratio outside (-1, 0.5), missing modulus: refused."""
    with pytest.raises(SceneError, match=field):
        Material("x", **kwargs)


def test_bad_geometry_is_rejected():
    """Non-positive radii and wall sizes are refused, naming the wall."""
    from warpdem.clumps import ClumpTemplate

    with pytest.raises(SceneError, match="radii"):
        ClumpTemplate.sphere(-0.001)
    scene = soft_scene()
    with pytest.raises(SceneError, match=r"cylinder.*radius"):
        scene.add_wall(CylinderShell(material="w", radius=0.0))


def test_missing_interaction_is_rejected_at_build():
    """A particle material meeting a wall material without a pair table entry is refused."""
    scene = soft_scene()
    scene.add_material(Material("q", density=1000, poisson=0.3, youngs_modulus=1e7))
    scene.set_interaction("q", "q", friction=0.1, rolling_friction=0, restitution=0.5)
    scene.set_interaction("p", "q", friction=0.1, rolling_friction=0, restitution=0.5)
    scene.add_body(sphere(), (0, 0, 0.1), "q")
    with pytest.raises(SceneError, match="q/w"):
        Simulation(scene)


def test_time_step_defaults_to_a_fifth_of_rayleigh():
    """With dt unset, dt = 0.2 T_R of the smallest sphere (EDEM's default)."""
    scene = soft_scene()
    scene.add_body(sphere(0.003), (0, 0, 0.1), "p")
    scene.add_body(sphere(0.005), (0, 0, 0.2), "p")
    sim = Simulation(scene)
    t_r = rayleigh_time_step(0.003, 2500, 1e7 / 2.6, 0.3)
    assert sim.model.rayleigh_time == pytest.approx(t_r, rel=1e-9)
    assert sim.dt == pytest.approx(0.2 * t_r, rel=1e-9)


def test_time_step_above_rayleigh_is_refused_unless_allowed():
    """dt > T_R is an error naming the field; allow_unsafe_dt turns it into a warning."""
    scene = soft_scene(dt=1e-3)
    scene.add_body(sphere(), (0, 0, 0.1), "p")
    with pytest.raises(SceneError, match="SolverSettings.dt"):
        Simulation(scene)
    scene.settings.allow_unsafe_dt = True
    with pytest.warns(TimeStepWarning, match="Rayleigh"):
        Simulation(scene)


def test_unresolved_contact_warns():
    """A wall moving so fast that fewer than 10 steps resolve an impact triggers a warning."""
    scene = soft_scene()
    scene.add_wall(CylinderShell(material="w", radius=0.05, motion=Motion.constant(velocity=(0, 0, 50.0))))
    scene.add_body(sphere(), (0, 0, 0.1), "p")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        Simulation(scene)
    assert any(issubclass(w.category, TimeStepWarning) and "steps resolve" in str(w.message) for w in rec)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(rolling_model="magic"), "rolling_model"),
        (dict(max_overlap_fraction=2.0), "max_overlap_fraction"),
        (dict(skin=-1.0), "skin"),
        (dict(dt=-1e-5), "dt"),
    ],
)
def test_bad_settings_are_rejected(kwargs, field):
    """Solver settings out of range are refused at build."""
    scene = soft_scene(**kwargs)
    scene.add_body(sphere(), (0, 0, 0.1), "p")
    with pytest.raises(SceneError, match=field):
        Simulation(scene)


def test_solver_settings_construct_without_validation_side_effects():
    """SolverSettings is a plain object until the scene is built."""
    assert SolverSettings(rolling_model="magic").rolling_model == "magic"
