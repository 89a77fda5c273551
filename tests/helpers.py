"""Small scene builders shared by the engine tests."""

from __future__ import annotations

from warpdem.clumps import ClumpTemplate
from warpdem.scene import Material, Plane, Scene, SolverSettings

SOFT = dict(density=2500.0, poisson=0.3, youngs_modulus=1.0e7)


def soft_scene(
    gravity=(0, 0, -9.81), friction=0.5, rolling=0.0, restitution=0.5, plane=True, **settings
) -> Scene:
    """One soft particle material "p" and a steel-like wall material "w" with their pairs set."""
    scene = Scene(gravity=gravity, settings=SolverSettings(**settings))
    scene.add_material(Material("p", **SOFT))
    scene.add_material(Material("w", density=7800, poisson=0.3, youngs_modulus=2e11))
    scene.set_interaction("p", "p", friction=friction, rolling_friction=rolling, restitution=restitution)
    scene.set_interaction("p", "w", friction=friction, rolling_friction=rolling, restitution=restitution)
    if plane:
        scene.add_wall(Plane(material="w", name="floor"))
    return scene


def sphere(r=0.005) -> ClumpTemplate:
    return ClumpTemplate.sphere(r)
