"""The step loop: move walls -> (rebuild the contact list if needed) -> sphere-pair forces ->
sphere-wall forces -> integrate bodies and place spheres -> advance the clock.

Guards (NaN, runaway overlap, contact-list overflow) are device-side flags; the host reads them
with the rebuild flag after each step (on the CPU that read is a plain memory load) and raises a
:class:`~warpdem.errors.SimulationError` naming the step, the time and the body. Kinetic energy
and contact count are computed on the device and read only every ``diagnostics_interval`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.engine.binding import bind
from warpdem.engine.broadphase import BroadPhase
from warpdem.engine.builder import build
from warpdem.engine.contact import ERR_NAN, ERR_OVERLAP
from warpdem.engine.integrate import count_pair_contacts, graph_gate, kinetic_energy, place_spheres
from warpdem.engine.launches import record_step
from warpdem.engine.model import Model, State
from warpdem.engine.wall_geometry import count_wall_contacts
from warpdem.errors import SimulationError
from warpdem.scene import Scene

__all__ = ["Solver", "Simulation", "Diagnostics", "default_device", "set_default_device"]

_DEFAULT_DEVICE = "cpu"

GRAPH_MIN_STEPS = 4
"""``Solver.step(n)`` replays a captured step loop (see :meth:`Solver.step`) from this many steps on."""

CPU_CHUNK = 256
"""Pairs, spheres or bodies per kernel thread on the CPU (1 on a GPU): the CPU runs a launch's
threads one after the other, and a loop inside a thread is cheaper than a thread per item."""


def set_default_device(device: str) -> None:
    """Device used by :class:`Simulation` when none is given ("cpu" unless set; e.g. "cuda:0")."""
    global _DEFAULT_DEVICE
    _DEFAULT_DEVICE = str(wp.get_device(device))


def default_device() -> str:
    return _DEFAULT_DEVICE


@dataclass
class Diagnostics:
    step: int
    """Steps done."""
    time: float
    """Simulated time [s]."""
    kinetic_energy: float
    """Translational + rotational kinetic energy [J]."""
    rotational_energy: float
    """Rotational part [J]."""
    contacts: int
    """Sphere-sphere plus sphere-wall contacts with overlap > 0."""
    pairs: int
    """Entries of the contact list (overlapping or within the skin)."""
    rebuilds: int
    """Contact-list builds so far."""


class Solver:
    """Advances a (Model, State) pair; owns the contact list (:class:`BroadPhase`) and its
    history. ``state`` is updated in place."""

    def __init__(self, model: Model, state: State, sphere_orientation: bool = False):
        self.model, self.state = model, state
        self.sphere_orientation = bool(sphere_orientation)
        """Integrate the orientation of bodies that are a single sphere at their centre (no
        physics depends on it: off, it keeps its initial value, as in LIGGGHTS' nve/sphere; on,
        for output that shows spheres spinning). Clumps always rotate."""
        m, d = model, model.device
        self.sphere_ref = wp.zeros(m.sphere_count, dtype=wp.vec3, device=d)
        wall_n = max(m.sphere_count * m.wall_slots, 1)
        self.wall_shear = wp.zeros(wall_n, dtype=wp.vec3, device=d)
        """Tangential spring of each sphere-wall contact slot [m], shape [S * wall_slots]."""
        self.wall_roll = wp.zeros(wall_n, dtype=wp.vec3, device=d)
        """EPSD rolling spring of each sphere-wall contact slot [rad], shape [S * wall_slots]."""
        self.wall_slot_normal = wp.zeros(wall_n, dtype=wp.vec3, device=d)
        """Local normal of the contact a mesh slot holds (0 = free), shape [S * wall_slots]."""
        self.wall_rt = wp.zeros(max(m.wall_count, 1), dtype=wp.mat33, device=d)
        """Transposed rotation matrix of each wall (world -> wall frame), set with its pose."""
        self.rebuild_flag = wp.ones(1, dtype=wp.int32, device=d)
        self.error = wp.zeros(2, dtype=wp.int32, device=d)
        self.error_step = wp.zeros(1, dtype=wp.int64, device=d)
        self._diag = wp.zeros(2, dtype=wp.float64, device=d)
        self._ncontact = wp.zeros(1, dtype=wp.int32, device=d)
        self.steps = 0
        self._pair_dim = 0
        self.chunk = CPU_CHUNK if wp.get_device(model.device).is_cpu else 1
        wp.launch(
            place_spheres,
            dim=m.sphere_count,
            device=d,
            inputs=[state.body_pos, state.body_quat, model.sphere_body, model.sphere_local, state.sphere_pos],
        )
        # the list keeps pairs within skin + reach (cohesive effects act across a gap); it is
        # rebuilt when a sphere moved skin/2
        worlds = model.sphere_world.numpy()
        self.broadphase = BroadPhase(
            state.sphere_pos.numpy(),
            model.sphere_radius.numpy(),
            model.skin + model.contact_reach,
            model.contact_capacity,
            d,
            groups=bool(len(worlds) and worlds.min() != worlds.max()),
        )
        self._launches = [self._record(0), self._record(1)]
        self._graphs: dict = {}
        """Captured step loops, one per pair-list buffer (cleared when the launches are recorded
        again, :meth:`invalidate_graphs`)."""
        self.use_graphs = _graphs_supported(d)
        """Step through captured graphs (see :meth:`step`); False falls back to one launch per
        kernel and step (also set when a capture fails)."""
        self._remaining = wp.zeros(1, dtype=wp.int32, device=d)
        self._go = wp.zeros(1, dtype=wp.int32, device=d)
        self._move_walls()

    def invalidate_graphs(self) -> None:
        """Forget the captured step loops (after the launches were recorded again)."""
        self._graphs = {}

    @property
    def time(self) -> float:
        return self.steps * self.model.dt

    # -- pieces of a step ---------------------------------------------------------------------
    def _move_walls(self):
        """Place the walls at the current time (the step's recorded kinematics launch)."""
        rec = self._launches[self.broadphase.current]
        if "kinematics" in rec:
            rec["kinematics"].launch()

    def _rebuild(self):
        m, s, bp = self.model, self.state, self.broadphase
        bp.rebuild(s.sphere_pos, m.sphere_radius, m.sphere_body, m.sphere_world)
        wp.copy(self.sphere_ref, s.sphere_pos)
        self.rebuild_flag.zero_()
        over = int(bp.overflow.numpy()[0])
        if over:
            raise SimulationError(
                "contact list overflow",
                self.steps,
                self.time,
                detail=f"{over} sphere pairs within the skin but capacity is {bp.capacity}; "
                "raise SolverSettings.contact_capacity",
            )
        # exact launch size on the CPU (the read is free there); the capacity elsewhere
        self._pair_dim = int(bp.pair_count.numpy()[0]) if wp.get_device(m.device).is_cpu else bp.capacity
        self._pair_threads = self._threads(self._pair_dim)

    def _threads(self, n: int) -> int:
        """Threads of a launch over ``n`` items, ``self.chunk`` items per thread."""
        return -(-int(n) // self.chunk)

    def _check(self):
        err = self.error.numpy()
        if err[0]:
            code, body = int(err[0]), int(err[1])
            if 0 <= body < self.model.body_count:
                body = int(self.model.body_user[body])  # the scene's numbering
            step = int(self.error_step.numpy()[0])
            t = step * self.model.dt
            if code == ERR_NAN:
                raise SimulationError(
                    "non-finite position or velocity",
                    step,
                    t,
                    body,
                    "the time step is too large for these stiffnesses or a contact exploded",
                )
            if code == ERR_OVERLAP:
                raise SimulationError(
                    "runaway overlap",
                    step,
                    t,
                    body,
                    f"a contact overlap exceeded {self.model.max_overlap_fraction:g} x the "
                    "sphere radius (time step too large, or particles created overlapping)",
                )
            raise SimulationError(f"engine error {code}", step, t, body)

    def _record(self, which: int) -> dict:
        """Launch objects of one step for pair-list buffer ``which`` (:func:`launches.record_step`)."""
        return record_step(self, which)

    def _graph_body(self, rec: dict) -> None:
        """One step of the captured loop: the step's launches, then the loop condition."""
        s = self.state
        if "zero" in rec:
            rec["zero"].launch()
        else:
            for a in (s.body_force, s.body_torque, s.body_roll, s.wall_force, s.wall_torque):
                a.zero_()
        rec["pairs"].launch()
        if "walls" in rec:
            rec["walls"].launch()
        rec["integrate"].launch()
        rec["clock"].launch()
        if "kinematics" in rec:
            rec["kinematics"].launch()
        wp.launch(
            graph_gate,
            dim=1,
            device=self.model.device,
            inputs=[self._remaining, self.rebuild_flag, self.error, self._go, 1],
        )

    def _graph(self, which: int):
        """The captured step loop of pair-list buffer ``which``: while go: one step (go is
        recomputed after each step: steps remain, no rebuild needed, no error)."""
        g = self._graphs.get(which)
        if g is None:
            d = self.model.device
            rec = self._launches[which]
            # the whole list's threads (those past the pair count do nothing): the capture fixes
            # the launch size, the plain loop resets it every step
            rec["pairs"].set_dim(max(self._threads(self.broadphase.capacity), 1))
            wp.load_module(graph_gate.module, device=d)
            with wp.ScopedCapture(device=d) as cap:
                wp.launch(
                    graph_gate,
                    dim=1,
                    device=d,
                    inputs=[self._remaining, self.rebuild_flag, self.error, self._go, 0],
                )
                wp.capture_while(self._go, self._graph_body, rec=rec)
            g = self._graphs[which] = cap.graph
        return g

    def _step_graphs(self, n: int) -> None:
        """``n`` steps through the captured loop: the host rebuilds the contact list between
        replays, each replay runs until the list must be rebuilt, an error is flagged or the steps
        are done (one host read per replay instead of one per step)."""
        step = self.state.step
        done = 0
        s0 = int(step.numpy()[0])  # the device's step count; read once per replay after this
        while done < n:
            if int(self.rebuild_flag.numpy()[0]):
                self._rebuild()
            k = min(n - done, 1 << 30)
            self._remaining.fill_(k)
            wp.capture_launch(self._graph(self.broadphase.current))
            s1 = int(step.numpy()[0])
            k, s0 = s1 - s0, s1
            done += k
            self.steps += k
            self._graph_done = done
            if int(self.error.numpy()[0]):
                self._check()
            if k == 0:  # (cannot happen: the list was just rebuilt, no error) never spin
                self._step_plain(n - done)
                return

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps.

        From ``GRAPH_MIN_STEPS`` steps on, the step sequence (zeroing, pair and wall forces,
        integration, clock, wall motion) is captured once per pair-list buffer as a graph with
        a device-side loop (``wp.capture_while``: steps remain, the list is valid, no error) and
        replayed; the host rebuilds the list between replays (CPU: Warp replays the captured
        launches in C++, no Python per launch; CUDA: a CUDA graph with a conditional node, CUDA
        12.4+, no host read per step). The same kernels in the same order: the results are those
        of the plain loop (checked bit for bit on the CPU). If a capture fails, the solver falls
        back to the plain loop (``use_graphs = False``)."""
        n = int(n)
        if self.use_graphs and n >= GRAPH_MIN_STEPS:
            self._graph_done = 0
            try:
                self._step_graphs(n)
                return
            except SimulationError:
                raise
            except Exception as exc:  # no graph support here: the plain loop from now on
                import warnings

                warnings.warn(
                    f"warpdem: step graphs disabled ({exc}); stepping launch by launch",
                    RuntimeWarning,
                    stacklevel=2,
                )
                self.use_graphs = False
                self._graphs = {}
                return self._step_plain(n - self._graph_done)
        self._step_plain(n)

    def _step_plain(self, n: int) -> None:
        """``n`` steps, one recorded launch per kernel and step, the rebuild check on the host."""
        s = self.state
        accumulators = (s.body_force, s.body_torque, s.body_roll, s.wall_force, s.wall_torque)
        rebuild_flag = self.rebuild_flag.numpy()  # on the CPU a view of the flag itself
        error = self.error.numpy()
        on_cpu = wp.get_device(self.model.device).is_cpu
        for _ in range(int(n)):
            if not on_cpu:
                rebuild_flag = self.rebuild_flag.numpy()
            if rebuild_flag[0]:
                self._rebuild()
            rec = self._launches[self.broadphase.current]
            if "zero" in rec:
                rec["zero"].launch()
            else:
                for a in accumulators:
                    a.zero_()
            if self._pair_dim:
                rec["pairs"].set_dim(self._pair_threads)
                rec["pairs"].launch()
            if "walls" in rec:
                rec["walls"].launch()
            rec["integrate"].launch()
            rec["clock"].launch()
            self.steps += 1
            if not on_cpu:
                error = self.error.numpy()
            if error[0]:
                self._check()
            if "kinematics" in rec:
                rec["kinematics"].launch()

    def diagnostics(self) -> Diagnostics:
        """Kinetic energy and contact count now (one device read)."""
        m, s, d = self.model, self.state, self.model.device
        self._diag.zero_()
        self._ncontact.zero_()
        src = (m, s, self)
        wp.launch(
            kinetic_energy, dim=m.body_count, device=d, inputs=bind(kinetic_energy, src, out=self._diag)
        )
        bp = self.broadphase
        if self._pair_dim:
            pl = bp.pairs
            wp.launch(
                count_pair_contacts,
                dim=self._pair_dim,
                device=d,
                inputs=bind(
                    count_pair_contacts,
                    src,
                    pair_count=bp.pair_count,
                    pair_i=pl.pair_i,
                    pair_j=pl.pair_j,
                    out=self._ncontact,
                ),
            )
        if m.wall_count:
            wp.launch(
                count_wall_contacts,
                dim=m.sphere_count,
                device=d,
                inputs=bind(count_wall_contacts, src, out=self._ncontact),
            )
        e = self._diag.numpy()
        return Diagnostics(
            self.steps,
            self.time,
            float(e[0] + e[1]),
            float(e[1]),
            int(self._ncontact.numpy()[0]),
            int(bp.pair_count.numpy()[0]),
            bp.builds,
        )


def _graphs_supported(device) -> bool:
    """Captured step loops: on the CPU (Warp's APIC capture) and on CUDA with conditional graph
    nodes (CUDA 12.4+); not where this Warp lacks capture_while."""
    if not hasattr(wp, "capture_while"):
        return False
    dev = wp.get_device(device)
    if dev.is_cpu:
        return True
    try:
        return bool(wp.is_conditional_graph_supported())
    except Exception:
        return False


class Simulation:
    """A scene built on a device, with its solver: the convenient front door.

    >>> sim = Simulation(scene, device="cpu")
    >>> sim.run(0.5)                      # simulate 0.5 s
    >>> sim.body_positions()              # numpy (B, 3), centres of mass [m]

    ``sphere_orientation``: also integrate the orientation of bodies that are a single sphere at
    their centre (see :class:`Solver`; off by default, clumps always rotate).
    """

    def __init__(self, scene: Scene, device: str | None = None, sphere_orientation: bool = False):
        device = device or _DEFAULT_DEVICE
        self.scene = scene
        self.model, self.state = build(scene, device)
        self.solver = Solver(self.model, self.state, sphere_orientation)
        self.history: list[Diagnostics] = []

    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def time(self) -> float:
        return self.solver.time

    def step(self, n: int = 1) -> None:
        self.solver.step(n)

    def run(self, duration: float | None = None, callback=None, interval: int | None = None) -> None:
        """Simulate ``duration`` seconds (default: the scene's end time). Every ``interval`` steps
        (default: the diagnostics interval) the diagnostics are read, appended to ``history`` and
        passed to ``callback(sim, diag)``; a callback returning True stops the run."""
        duration = self.scene.settings.end_time if duration is None else float(duration)
        n_total = int(round(duration / self.dt))
        interval = int(interval or self.scene.settings.diagnostics_interval)
        done = 0
        while done < n_total:
            k = min(interval, n_total - done)
            self.solver.step(k)
            done += k
            diag = self.solver.diagnostics()
            self.history.append(diag)
            if callback is not None and callback(self, diag):
                break

    def update_wall(self, index: int, wall) -> None:
        """Replace wall ``index`` by ``wall`` (same kind) from now on: new shape or new motion, e.g.
        start lifting the cylinder once the fill has settled. Motion times are absolute simulated
        times. The sphere-wall contact history of that wall is kept."""
        from warpdem.engine.builder import upload_walls
        from warpdem.errors import SceneError

        old = self.scene.walls[index]
        if wall.kind != old.kind:
            raise SceneError(
                f"wall[{index}].kind", wall.kind, f"must stay {old.kind!r} (add a new wall instead)"
            )
        wall.validate(f"wall[{index}:{wall.name or wall.kind}]")
        self.scene.material_index(wall.material)
        self.scene.walls[index] = wall
        upload_walls(self.model, self.scene)
        self.solver._launches = [self.solver._record(0), self.solver._record(1)]
        self.solver.invalidate_graphs()
        self.solver._move_walls()

    # -- host views ------------------------------------------------------------------------------
    def body_positions(self) -> np.ndarray:
        """Centres of mass [m], shape (B, 3), in the scene's body order."""
        return self._bodies(self.state.body_pos)

    def body_velocities(self) -> np.ndarray:
        return self._bodies(self.state.body_vel)

    def body_angular_velocities(self) -> np.ndarray:
        return self._bodies(self.state.body_omega)

    def body_orientations(self) -> np.ndarray:
        """Principal-frame orientations (x, y, z, w), shape (B, 4)."""
        return self._bodies(self.state.body_quat)

    def body_forces(self) -> np.ndarray:
        """Contact force on each body in the last step [N] (gravity excluded), shape (B, 3)."""
        return self._bodies(self.state.body_force)

    def body_masses(self) -> np.ndarray:
        return self._bodies(self.model.body_mass)

    def set_body_velocities(self, velocities) -> None:
        """Overwrite the centre-of-mass velocities [m/s] (scene order), shape (B, 3)."""
        v = np.asarray(velocities, dtype=np.float32).reshape(-1, 3)
        self.state.body_vel.assign(v[self.model.body_user])

    def sphere_positions(self) -> np.ndarray:
        """Sphere centres [m], shape (S, 3), body by body in the scene's order."""
        return self.state.sphere_pos.numpy()[self.model.sphere_user_order].astype(np.float64)

    def sphere_bodies(self) -> np.ndarray:
        """Scene body index of each sphere of :meth:`sphere_positions`."""
        return self.model.body_user[self.model.sphere_body.numpy()[self.model.sphere_user_order]]

    def sphere_radii(self) -> np.ndarray:
        return self.model.sphere_radius.numpy()[self.model.sphere_user_order].astype(np.float64)

    def wall_forces(self) -> np.ndarray:
        """Force of the particles on each wall in the last step [N], shape (W, 3)."""
        return self.state.wall_force.numpy()[: self.model.wall_count].astype(np.float64)

    def wall_torques(self) -> np.ndarray:
        """Torque of the particles about each wall's origin in the last step [N m], shape (W, 3)."""
        return self.state.wall_torque.numpy()[: self.model.wall_count].astype(np.float64)

    def _bodies(self, arr) -> np.ndarray:
        return self.model.to_user(arr.numpy()).astype(np.float64)
