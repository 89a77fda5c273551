"""Effects: each built-in term checked on its own physics through the engine, plus a user's effect."""

import math
import textwrap

import numpy as np
import pytest
from helpers import soft_scene, sphere

from warpdem import effects
from warpdem.effects.catalogue import jkr_force, willett_force, willett_rupture
from warpdem.engine import Simulation
from warpdem.errors import SceneError

R = 0.005
E_EFF = 1.0 / (2 * (1 - 0.09) / 1e7)  # soft p/p pair of tests/helpers.py


def _pair_forces(scene_kw, effect, params, overlaps):
    """Normal force [N] (positive = repulsive) between sphere pairs at rest at the given overlaps."""
    scene = soft_scene(gravity=(0, 0, 0), plane=False, rolling_model="none", dt=1e-7, **scene_kw)
    scene.add_effect(effect, **params)
    for k, d in enumerate(overlaps):
        y = 0.05 * k
        scene.add_body(sphere(R), (0, y, 0), "p")
        scene.add_body(sphere(R), (2 * R - d, y, 0), "p")
    sim = Simulation(scene)
    sim.step(1)
    f = sim.body_forces()
    return -f[0::2, 0]  # force on the left sphere along -x = repulsion


def test_jkr_pull_off_force_is_three_halves_pi_gamma_r():
    """JKR: the most attractive force over a separation sweep is -1.5 pi gamma R* (pull-off)."""
    gamma = 0.5
    r_eff = R / 2
    d_scale = (gamma**2 * r_eff / E_EFF**2) ** (1 / 3)
    overlaps = np.linspace(-1.5 * d_scale, 3 * d_scale, 60)
    f = _pair_forces({}, "jkr_cohesion", {"surface_energy": gamma}, overlaps)
    assert f.min() == pytest.approx(-1.5 * math.pi * gamma * r_eff, rel=0.01)
    host = np.array([jkr_force(d, r_eff, E_EFF, gamma) for d in overlaps])
    assert np.allclose(f, host, rtol=2e-3, atol=1e-3 * abs(host).max())


def test_liquid_bridge_follows_willett_and_breaks_at_rupture():
    """Liquid bridge: force against Willett's formula across the gap, zero beyond rupture."""
    vol, gam, th = 2e-10, 0.072, 0.3
    s_c = willett_rupture(vol, th)
    gaps = np.array([0.0, 0.1, 0.3, 0.6, 0.9, 1.2]) * s_c  # the last is beyond rupture
    f = _pair_forces(
        {"skin": 1e-4},
        "liquid_bridge",
        {"bridge_volume": vol, "surface_tension": gam, "contact_angle": th},
        -gaps + 1e-12,
    )
    ref = np.array([willett_force(g, R / 2, vol, gam, th) for g in gaps])
    assert f[-1] == 0.0 and ref[-1] == 0.0
    assert np.allclose(f[:-1], ref[:-1], rtol=1e-3)
    assert s_c > 5e-4  # far beyond the 0.1 mm skin: the contact list reaches across the gap


@pytest.mark.filterwarnings("ignore::warpdem.engine.builder.TimeStepWarning")  # no contact: dt is free
def test_air_drag_gives_the_terminal_velocity():
    """A sphere falling in still air reaches v_t = sqrt(2 m g / (rho C_d A)).

    No contact happens (no wall, one body), so the Rayleigh limit does not apply and dt = 1 ms is
    safe: the explicit drag's discrete equilibrium is v_t itself, whatever dt."""
    scene = soft_scene(plane=False, dt=1e-3, allow_unsafe_dt=True)
    cd, rho_air = 0.5, 1.2
    scene.add_effect("air_drag", drag_coefficient=cd, air_density=rho_air)
    scene.add_body(sphere(R), (0, 0, 100.0), "p")
    sim = Simulation(scene)
    m = float(sim.body_masses()[0])
    v_t = math.sqrt(2 * m * 9.81 / (rho_air * cd * math.pi * R**2))
    sim.step(int(8.0 * v_t / 9.81 / sim.dt))  # eight time constants: tanh(8) = 1 - 2e-7
    # (float32 velocities hold the equilibrium to about ulp / (2 k v dt), here 5e-4 relative)
    assert -sim.body_velocities()[0, 2] == pytest.approx(v_t, rel=2e-3)


def test_moisture_density_law_changes_the_material():
    """rho = rho_dry (1 + s H): at 40 % moisture and s = 1 the stalk is 1.4x denser."""
    scene = soft_scene()
    rho0 = scene.materials[0].density
    # the scene has no "stalk": the law acts on the material it names (warpdem.effects.materials)
    scene.add_effect("moisture_density", conditions={"moisture": 40.0, "material": "p"}, swelling=1.0)
    assert scene.materials[0].density == pytest.approx(1.4 * rho0)


def test_effect_parameters_are_validated():
    """Unknown parameter names and values outside the physical range are refused."""
    scene = soft_scene()
    with pytest.raises(SceneError, match="unknown"):
        scene.add_effect("air_drag", drag=1.0)
    with pytest.raises(SceneError, match="surface_energy"):
        scene.add_effect("jkr_cohesion", surface_energy=-1.0)
    with pytest.raises(SceneError, match="must be one of"):
        scene.add_effect("no_such_effect")


def test_a_users_effect_file_is_registered_and_composed(tmp_path):
    """A short Python file defining an Effect (not in the catalogue) is registered and acts."""
    path = tmp_path / "wind.py"
    path.write_text(
        textwrap.dedent('''
        import warp as wp
        from warpdem.effects import Effect, Parameter

        @wp.func
        def wind(v: wp.vec3, m: float, r_eq: float, p: wp.vec4):
            """A steady side force F = m a_wind along x."""
            return wp.vec3(m * p[0], 0.0, 0.0)

        WIND = Effect(name="test_wind", kind="body", description="side wind", func=wind,
                      parameters=(Parameter("accel", "m/s^2", 0.0, (0.0, 5.0)),))
    ''')
    )
    (eff,) = effects.load_file(path)
    assert "test_wind" in effects.names()
    scene = soft_scene(plane=False)
    scene.add_effect(eff, accel=2.0)
    scene.add_body(sphere(R), (0, 0, 0), "p")
    sim = Simulation(scene)
    n = 1000
    sim.step(n)
    assert sim.body_velocities()[0, 0] == pytest.approx(2.0 * n * sim.dt, rel=1e-5)


def test_effects_registered_in_a_scope_are_gone_after_it():
    """effects.scope(): an effect registered inside the block (new, or replacing one) is undone when
    it ends, also on an error; blocks nest; registering inside works as outside."""
    import dataclasses

    drag = effects.get("air_drag")
    before = effects.names()
    with effects.scope():
        effects.register(dataclasses.replace(drag, name="test_scoped_drag"))
        with pytest.raises(SceneError, match="already registered"):
            effects.register(dataclasses.replace(drag, description="replaced"))
        effects.register(dataclasses.replace(drag, description="replaced"), replace=True)
        with pytest.raises(RuntimeError), effects.scope():
            effects.register(dataclasses.replace(drag, name="test_inner_drag"))
            raise RuntimeError("left the inner block")
        assert "test_inner_drag" not in effects.names() and "test_scoped_drag" in effects.names()
        assert effects.get("air_drag").description == "replaced"
    assert effects.names() == before and effects.get("air_drag") is drag


def test_a_moisture_law_saturates_at_the_physical_bounds_and_says_so():
    """A restitution law pushed below 0 or above 1 holds at 0.001 or 1, a friction law at 0; the
    catalogue's descriptions state it (the bound is part of the law, not a silent clamp)."""
    from warpdem.effects.catalogue import RESTITUTION_FLOOR
    from warpdem.scene import Material, Scene

    def restitution(slope, moisture):
        scene = Scene()
        scene.add_material(Material("stalk", 1170.0, 0.35, shear_modulus=1e7))
        scene.add_material(Material("steel", 7850.0, 0.3, shear_modulus=7.9e10))
        scene.set_interaction("stalk", "stalk", friction=0.4, rolling_friction=0.05, restitution=0.5)
        scene.set_interaction("stalk", "steel", friction=0.4, rolling_friction=0.05, restitution=0.5)
        scene.add_effect("moisture_restitution", {"moisture": moisture}, slope=slope)
        scene.add_effect("moisture_wall_friction", {"moisture": moisture}, slope=-5.0)
        return scene.interactions[("stalk", "stalk")].restitution, scene.interactions[("stalk", "steel")]

    e, wall = restitution(-0.6, 50.0)
    assert e == pytest.approx(0.5 - 0.6 * 0.5) and wall.friction == 0.0 and wall.restitution == 0.5
    assert restitution(-5.0, 50.0)[0] == RESTITUTION_FLOOR
    assert restitution(5.0, 50.0)[0] == 1.0
    assert "[0.001, 1]" in effects.get("moisture_restitution").description
    assert "at least 0" in effects.get("moisture_wall_friction").description
