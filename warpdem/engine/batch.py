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
from types import SimpleNamespace

import numpy as np

from warpdem.errors import SceneError
from warpdem.scene import Scene

__all__ = ["combine_scenes", "BatchedSimulation", "WorldSim"]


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
    from warpdem.engine.builder import scene_time_step

    dts = [scene_time_step(s) for s in scenes]
    for k, dt in enumerate(dts[1:], start=1):
        if dt != dts[0]:
            raise SceneError(
                f"world[{k}] time step",
                dt,
                f"must equal world 0's {dts[0]!r} s (one kernel sequence; group worlds by time step, "
                "warpdem.procedures.batched.group_by_time_step)",
            )
    spacing = 0.0 if spacing is None else float(spacing)
    out = Scene(gravity=first.gravity, settings=copy.deepcopy(first.settings), seed=first.seed)
    out.effects = list(first.effects)
    if out.settings.dt is None:  # the worlds' own time step, whatever the union of materials gives
        out.settings.dt = dts[0]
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
        self.scenes = list(scenes)
        """The worlds' own scenes (their walls follow :meth:`WorldSim.update_wall`)."""
        starts = np.cumsum([0] + [len(s.walls) for s in scenes])
        self.wall_ranges = [range(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:])]
        """Indices of each world's walls in the batch."""
        m = self.sim.model
        body_world = np.empty(m.body_count, dtype=np.int64)
        for k, r in enumerate(self.world_bodies):
            body_world[r.start : r.stop] = k
        internal_world = body_world[np.asarray(m.body_user)]
        sphere_world = m.sphere_world.numpy()
        self.internal_bodies, self.internal_spheres = [], []
        for k in range(self.worlds):
            for name, where, out in (
                ("bodies", internal_world, self.internal_bodies),
                ("spheres", sphere_world, self.internal_spheres),
            ):
                idx = np.nonzero(where == k)[0]
                lo, hi = (int(idx[0]), int(idx[-1]) + 1) if len(idx) else (0, 0)
                if hi - lo != len(idx):  # the builder keeps each world's block contiguous
                    raise RuntimeError(f"batched world {k}: its {name} are not one block in the model")
                out.append((lo, hi))
        self._world_ke = None
        self._host: dict[str, tuple[int, np.ndarray]] = {}

    def world_diagnostics(self, k: int):
        """Diagnostics of world ``k``: its kinetic energy summed by the engine's kernel over its own
        block of bodies, in the order a separate run sums it (so rest criteria decide alike);
        ``contacts``/``pairs``/``rebuilds`` are the whole batch's."""
        import warp as wp

        from warpdem.engine.integrate import kinetic_energy
        from warpdem.engine.solver import Diagnostics

        m, s, solver = self.sim.model, self.sim.state, self.sim.solver
        b0, b1 = self.internal_bodies[k]
        if self._world_ke is None:
            self._world_ke = wp.zeros(2, dtype=wp.float64, device=m.device)
        self._world_ke.zero_()
        if b1 > b0:
            wp.launch(
                kinetic_energy,
                dim=b1 - b0,
                device=m.device,
                inputs=[
                    m.body_release[b0:b1],
                    s.step,
                    m.body_mass[b0:b1],
                    m.body_inertia[b0:b1],
                    s.body_quat[b0:b1],
                    s.body_vel[b0:b1],
                    s.body_omega[b0:b1],
                    self._world_ke,
                ],
            )
        e = self._world_ke.numpy()
        bp = solver.broadphase
        return Diagnostics(
            solver.steps,
            solver.time,
            float(e[0] + e[1]),
            float(e[1]),
            -1,
            int(bp.pair_count.numpy()[0]),
            bp.builds,
        )

    def park_world(self, k: int) -> None:
        """Freeze world ``k`` where it is: its bodies are parked (no motion, no contacts, as before a
        release time) for the rest of the batch, so its state stays the one it had when its own
        procedure ended while the other worlds go on."""
        b0, b1 = self.internal_bodies[k]
        if b1 > b0:
            self.sim.model.body_release[b0:b1].fill_(np.iinfo(np.int64).max)

    def world(self, k: int, stepper=None) -> WorldSim:
        """World ``k`` as a Simulation-like view (see :class:`WorldSim`)."""
        if not 0 <= int(k) < self.worlds:
            raise SceneError("BatchedSimulation.world", k, f"must lie in [0, {self.worlds})")
        return WorldSim(self, int(k), stepper)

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

    def host(self, view: str) -> np.ndarray:
        """``self.sim.<view>()`` (a host view of the whole batch: ``body_positions``,
        ``sphere_positions``, ...) read once per step count and shared by every world that asks
        (on a GPU one device read per check instead of one per world). Treat it as read-only."""
        steps = self.sim.solver.steps
        hit = self._host.get(view)
        if hit is None or hit[0] != steps:
            hit = (steps, getattr(self.sim, view)())
            self._host[view] = hit
        return hit[1]

    def body_positions(self, world: int) -> np.ndarray:
        """Centres of mass of world ``world``'s bodies [m], in its own frame."""
        return self.host("body_positions")[self.world_bodies[world]] - self._offset(world)

    def body_velocities(self, world: int) -> np.ndarray:
        return self.host("body_velocities")[self.world_bodies[world]]

    def body_orientations(self, world: int) -> np.ndarray:
        return self.host("body_orientations")[self.world_bodies[world]]

    def sphere_positions(self, world: int) -> np.ndarray:
        mask = np.isin(self.host("sphere_bodies"), np.asarray(self.world_bodies[world]))
        return self.host("sphere_positions")[mask] - self._offset(world)

    def kinetic_energy(self, world: int) -> float:
        m = self.host("body_masses")[self.world_bodies[world]]
        v = self.body_velocities(world)
        return float(0.5 * np.sum(m * np.sum(v * v, axis=1)))

    def spheres_per_world(self) -> list[int]:
        sb = self.host("sphere_bodies")
        return [int(np.isin(sb, np.asarray(r)).sum()) for r in self.world_bodies]


class _ArrayView:
    """A host array standing in for a Warp array where callers only call ``.numpy()``."""

    def __init__(self, values: np.ndarray):
        self._values = values

    def numpy(self) -> np.ndarray:
        return self._values.copy()


class _WorldModel:
    """What the procedures read of a world's model: its counts, time-step facts and, in the order
    the world's bodies have alone (its own Morton order), masses and sphere radii."""

    def __init__(self, batch: BatchedSimulation, k: int):
        m = batch.sim.model
        b0, b1 = batch.internal_bodies[k]
        s0, s1 = batch.internal_spheres[k]
        self.device = m.device
        self.dt, self.rayleigh_time, self.hertz_time = m.dt, m.rayleigh_time, m.hertz_time
        self.body_count = b1 - b0
        self.sphere_count = s1 - s0
        self.wall_count = len(batch.wall_ranges[k])
        self.body_mass = _ArrayView(m.body_mass.numpy()[b0:b1])
        self.sphere_radius = _ArrayView(m.sphere_radius.numpy()[s0:s1])
        self.wall_names = [w.name or f"{w.kind}{i}" for i, w in enumerate(batch.scenes[k].walls)]
        self.batch_worlds, self.batch_world = batch.worlds, k


class WorldSim:
    """One world of a :class:`BatchedSimulation` seen as a :class:`~warpdem.engine.Simulation`:
    the host views, :meth:`update_wall`, :meth:`run` with diagnostics and callbacks, the scene and
    a model summary, all in the world's own numbering. Stepping goes through ``stepper(k, n)``, which
    advances the whole batch (the lock-step coordinator of :mod:`warpdem.procedures.batched`, or,
    for a single caller, ``batch.step``). Diagnostics count this world's kinetic energy only (the
    engine's kernel over the world's block of bodies, so the sum is the one a separate run makes);
    ``contacts`` and ``pairs`` are those of the whole batch."""

    def __init__(self, batch: BatchedSimulation, k: int, stepper=None):
        self.batch, self.k = batch, k
        self.scene = batch.scenes[k]
        self.model = _WorldModel(batch, k)
        self._stepper = stepper or (lambda _k, n: batch.step(n))
        self.history = []
        self.solver = SimpleNamespace(diagnostics=self.diagnostics, step=self.step)
        users = batch.world_bodies[k]
        sb = batch.host("sphere_bodies")
        self._spheres = np.nonzero((sb >= users.start) & (sb < users.stop))[0]

    # -- time ------------------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return self.batch.dt

    @property
    def time(self) -> float:
        return self.batch.time

    def step(self, n: int = 1) -> None:
        if int(n) > 0:
            self._stepper(self.k, int(n))

    def diagnostics(self):
        return self.batch.world_diagnostics(self.k)

    def run(self, duration: float | None = None, callback=None, interval: int | None = None) -> None:
        """As :meth:`warpdem.engine.Simulation.run` (the same loop), for this world."""
        from warpdem.engine.solver import Simulation

        Simulation.run(self, duration, callback, interval)

    # -- walls -----------------------------------------------------------------------------------
    def update_wall(self, index: int, wall) -> None:
        """As :meth:`warpdem.engine.Simulation.update_wall`, ``index`` counted in this world."""
        walls = self.batch.wall_ranges[self.k]
        if not 0 <= int(index) < len(walls):
            raise SceneError(f"world[{self.k}].wall index", index, f"must lie in [0, {len(walls)})")
        w2 = copy.deepcopy(wall)
        w2.position = tuple(np.asarray(wall.position) + self.batch._offset(self.k))
        w2.material = f"w{self.k}:{wall.material}"
        w2.name = f"w{self.k}:{wall.name or wall.kind}"
        self.batch.sim.update_wall(walls[int(index)], w2)
        self.scene.walls[int(index)] = wall

    # -- host views (the world's own numbering) --------------------------------------------------
    def body_positions(self) -> np.ndarray:
        return self.batch.body_positions(self.k)

    def body_velocities(self) -> np.ndarray:
        return self.batch.body_velocities(self.k)

    def body_orientations(self) -> np.ndarray:
        return self.batch.body_orientations(self.k)

    def body_angular_velocities(self) -> np.ndarray:
        return self.batch.host("body_angular_velocities")[self.batch.world_bodies[self.k]]

    def body_masses(self) -> np.ndarray:
        return self.batch.host("body_masses")[self.batch.world_bodies[self.k]]

    def sphere_positions(self) -> np.ndarray:
        return self.batch.host("sphere_positions")[self._spheres] - self.batch._offset(self.k)

    def sphere_radii(self) -> np.ndarray:
        return self.batch.host("sphere_radii")[self._spheres]

    def sphere_bodies(self) -> np.ndarray:
        return self.batch.host("sphere_bodies")[self._spheres] - self.batch.world_bodies[self.k].start

    def wall_forces(self) -> np.ndarray:
        return self.batch.sim.wall_forces()[self.batch.wall_ranges[self.k]]

    def wall_torques(self) -> np.ndarray:
        return self.batch.sim.wall_torques()[self.batch.wall_ranges[self.k]]

    # -- frames (warpdem.io.frames.FrameRecorder) ------------------------------------------------
    def frame_static(self) -> dict:
        return {
            "sphere_radius": self.batch.host("sphere_radii")[self._spheres].astype(np.float32),
            "sphere_body": self.sphere_bodies().astype(np.int32),
            "body_mass": self.body_masses().astype(np.float32),
            "body_template": np.asarray(self.scene.body_template).astype(np.int64),
            "wall_names": np.array(self.model.wall_names, dtype=str),
        }

    def frame_state(self) -> dict:
        sim, walls, off = self.batch.sim, self.batch.wall_ranges[self.k], self.batch._offset(self.k)
        st = sim.state
        return {
            "sphere_pos": (self.batch.host("sphere_positions")[self._spheres] - off).astype(np.float32),
            "body_pos": self.body_positions().astype(np.float32),
            "body_quat": self.body_orientations().astype(np.float32),
            "body_vel": self.body_velocities().astype(np.float32),
            "body_omega": self.body_angular_velocities().astype(np.float32),
            "wall_pos": (st.wall_pos.numpy()[walls] - off).astype(np.float32),
            "wall_quat": st.wall_quat.numpy()[walls].copy(),
            "wall_force": st.wall_force.numpy()[walls].copy(),
        }
