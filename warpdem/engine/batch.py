"""Batched worlds: many independent runs packed into one model, so that a whole design (the 17
Box-Behnken points, or replicates) advances in one launch sequence — the way to fill a GPU.

Each world keeps its own materials, interactions, bodies and walls, at their own coordinates (the
worlds overlap in space, so float32 keeps the precision it has in a single run): its materials are
renamed ``w<k>:<name>`` and put in their own group, materials of different groups never interact
(an infinite plane of one world does not touch another's particles), the hash grid is partitioned
by world (Warp's grouped HashGrid) so that a sphere only meets spheres of its own world, and each
world's bodies keep the memory order they have alone. Same time step, gravity, rolling model and
effects for every world (one set of kernels).
"""

from __future__ import annotations

import copy

import numpy as np

from warpdem.errors import SceneError
from warpdem.scene import Scene

__all__ = ["combine_scenes", "BatchedSimulation"]


def combine_scenes(scenes: list[Scene], spacing: float | None = None) -> tuple[Scene, list[range], float]:
    """One Scene holding every world; returns (scene, body ranges per world, spacing [m]). With
    ``spacing`` the worlds are also moved apart along x (for viewing; not needed for correctness)."""
    if not scenes:
        raise SceneError("combine_scenes.scenes", [], "needs at least one scene")
    first = scenes[0]
    for k, s in enumerate(scenes[1:], start=1):
        for attr in ("dt", "rolling_model", "clip_attractive", "skin", "rayleigh_fraction"):
            if getattr(s.settings, attr) != getattr(first.settings, attr):
                raise SceneError(
                    f"world[{k}].settings.{attr}",
                    getattr(s.settings, attr),
                    f"must equal world 0's {getattr(first.settings, attr)!r} (one time step, one kernel set)",
                )
        if tuple(s.gravity) != tuple(first.gravity):
            raise SceneError(f"world[{k}].gravity", s.gravity, f"must equal world 0's {first.gravity}")
        if [(e.name, p) for e, p in s.effects] != [(e.name, p) for e, p in first.effects]:
            raise SceneError(
                f"world[{k}].effects", [e.name for e, _ in s.effects], "must equal world 0's effects"
            )
    spacing = 0.0 if spacing is None else float(spacing)
    out = Scene(gravity=first.gravity, settings=copy.deepcopy(first.settings), seed=first.seed)
    out.effects = list(first.effects)
    ranges = []
    for k, s in enumerate(scenes):
        name = {m.name: f"w{k}:{m.name}" for m in s.materials}
        for m in s.materials:
            out.add_material(m.renamed(name[m.name]))
            out.material_groups[name[m.name]] = k
        for (a, b), inter in s.interactions.items():
            out.set_interaction(
                name[a],
                name[b],
                inter.friction,
                inter.rolling_friction,
                inter.restitution,
                inter.rolling_damping,
            )
        t0 = len(out.templates)
        out.templates.extend(s.templates)
        offset = np.array([k * spacing, 0.0, 0.0])
        start = out.body_count
        for t, p, q, v, w, m in zip(
            s.body_template,
            s.body_position,
            s.body_orientation,
            s.body_velocity,
            s.body_angular_velocity,
            s.body_material,
        ):
            out.add_body(
                t0 + int(t),
                p + offset,
                name[s.materials[int(m)].name],
                orientation=q,
                velocity=v,
                angular_velocity=w,
            )
        ranges.append(range(start, out.body_count))
        for wall in s.walls:
            w2 = copy.deepcopy(wall)
            w2.position = tuple(np.asarray(wall.position) + offset)
            w2.material = name[wall.material]
            w2.name = f"w{k}:{wall.name or wall.kind}"
            out.add_wall(w2)
    return out, ranges, spacing


class BatchedSimulation:
    """Several scenes advanced together as one model (see the module docstring)."""

    def __init__(self, scenes: list[Scene], device: str | None = None, spacing: float | None = None):
        from warpdem.engine.solver import Simulation

        self.scene, self.world_bodies, self.spacing = combine_scenes(scenes, spacing)
        self.sim = Simulation(self.scene, device=device)
        self.worlds = len(scenes)

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def time(self) -> float:
        return self.sim.time

    def step(self, n: int = 1) -> None:
        self.sim.step(n)

    def run(self, duration: float, **kw) -> None:
        self.sim.run(duration, **kw)

    def _offset(self, k: int) -> np.ndarray:
        return np.array([k * self.spacing, 0.0, 0.0])

    def body_positions(self, world: int) -> np.ndarray:
        """Centres of mass of world ``world``'s bodies [m], in its own frame."""
        return self.sim.body_positions()[self.world_bodies[world]] - self._offset(world)

    def body_velocities(self, world: int) -> np.ndarray:
        return self.sim.body_velocities()[self.world_bodies[world]]

    def body_orientations(self, world: int) -> np.ndarray:
        return self.sim.body_orientations()[self.world_bodies[world]]

    def sphere_positions(self, world: int) -> np.ndarray:
        mask = np.isin(self.sim.sphere_bodies(), np.asarray(self.world_bodies[world]))
        return self.sim.sphere_positions()[mask] - self._offset(world)

    def kinetic_energy(self, world: int) -> float:
        m = self.sim.body_masses()[self.world_bodies[world]]
        v = self.body_velocities(world)
        return float(0.5 * np.sum(m * np.sum(v * v, axis=1)))

    def spheres_per_world(self) -> list[int]:
        sb = self.sim.sphere_bodies()
        return [int(np.isin(sb, np.asarray(r)).sum()) for r in self.world_bodies]
