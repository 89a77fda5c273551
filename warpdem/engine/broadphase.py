"""Broad phase: a Warp hash grid and a persistent sphere-pair list with a Verlet skin.

The list holds every pair (i, j), i < j, of spheres of different bodies whose surfaces are closer
than ``skin`` [m]; it stays valid until some sphere has moved more than skin/2 since the last build
(two spheres closing in by skin/2 each). Pairs of sphere i are contiguous and found through
``sphere_pair_start`` / ``sphere_pair_count``, which is how a rebuild carries the tangential and
rolling springs of surviving pairs over to the new list. The list has a fixed capacity; a full list
sets a device flag that the solver turns into a :class:`~warpdem.errors.SimulationError`.

One counting pass queries the grid and keeps each sphere's first SCRATCH partners; the filling
pass copies them into the list at the scanned offsets (a sphere with more partners is queried
again). A single-world scene uses the plain grid; batched worlds partition it by world.

Grid: cell edge = 2 r_max + skin (a query of radius r_i + r_max + skin then visits at most 3^3
cells); the number of cells per axis comes from the extent of the spheres at build time (the grid
wraps around beyond it, so spheres that later leave that box are still found, only with more
candidates per cell).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})


SCRATCH = 16
"""Candidates per sphere kept by the counting pass (``BroadPhase.scratch``), so that the filling pass
copies them instead of querying the grid again; a sphere with more falls back to a second query."""


@wp.func
def within(d: wp.vec3, reach: float):
    """|d| < reach, compared squared (no square root per candidate)."""
    return wp.dot(d, d) < reach * reach


def make_broadphase_kernels(groups: bool):
    """(count, fill) kernels; ``groups``: the grid is partitioned by world (batched worlds) and the
    query is filtered by the sphere's world, else one world and the plain (cheaper) query."""

    @wp.func
    def query_at(grid: wp.uint64, x: wp.vec3, radius: float, world: int):
        if wp.static(groups):
            return wp.hash_grid_query(grid, x, radius, world)
        else:
            return wp.hash_grid_query(grid, x, radius)

    def count_pairs(
        grid: wp.uint64,
        sphere_pos: wp.array(dtype=wp.vec3),
        sphere_radius: wp.array(dtype=float),
        sphere_body: wp.array(dtype=wp.int32),
        sphere_world: wp.array(dtype=wp.int32),
        r_max: float,
        skin: float,
        counts: wp.array(dtype=wp.int32),
        scratch: wp.array(dtype=wp.int32),
    ):
        """counts[i] = number of pairs (i, j > i) within the skin; the first SCRATCH of them in
        scratch[i * (SCRATCH + 1) ...] (in query order; the last place of a slot is spare)."""
        i = wp.tid()
        xi = sphere_pos[i]
        ri = sphere_radius[i]
        bi = sphere_body[i]
        c = int(0)
        base = i * (SCRATCH + 1)
        query = query_at(grid, xi, ri + r_max + skin, sphere_world[i])
        for j in query:
            # branch-free test (the outcome is close to random from candidate to candidate, and a
            # mispredicted branch costs more than the loads): j is stored at the next free place
            # (or in the slot's spare last place once SCRATCH are kept) and kept by advancing c
            keep = (
                wp.where(j > i, 1, 0)
                * wp.where(sphere_body[j] != bi, 1, 0)
                * wp.where(within(sphere_pos[j] - xi, ri + sphere_radius[j] + skin), 1, 0)
            )
            scratch[base + wp.min(c, SCRATCH)] = j
            c += keep
        counts[i] = c

    def fill_pairs(
        grid: wp.uint64,
        sphere_pos: wp.array(dtype=wp.vec3),
        sphere_radius: wp.array(dtype=float),
        sphere_body: wp.array(dtype=wp.int32),
        sphere_world: wp.array(dtype=wp.int32),
        r_max: float,
        skin: float,
        counts: wp.array(dtype=wp.int32),
        scratch: wp.array(dtype=wp.int32),
        offsets: wp.array(dtype=wp.int32),
        capacity: int,
        # previous list (history source):
        old_start: wp.array(dtype=wp.int32),
        old_count: wp.array(dtype=wp.int32),
        old_j: wp.array(dtype=wp.int32),
        old_shear: wp.array(dtype=wp.vec3),
        old_roll: wp.array(dtype=wp.vec3),
        # new list:
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        pair_shear: wp.array(dtype=wp.vec3),
        pair_roll: wp.array(dtype=wp.vec3),
        sphere_pair_start: wp.array(dtype=wp.int32),
        sphere_pair_count: wp.array(dtype=wp.int32),
        pair_count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
    ):
        """Write sphere i's pairs at offsets[i] (the same pairs, in the same order, as count_pairs
        found), each with the springs it had in the previous list (0 for a new pair)."""
        i = wp.tid()
        o = offsets[i]
        n_i = counts[i]
        sphere_pair_start[i] = o
        sphere_pair_count[i] = n_i
        if i == sphere_pos.shape[0] - 1:
            total = o + n_i
            pair_count[0] = wp.min(total, capacity)
            if total > capacity:
                overflow[0] = total
        if n_i == 0:
            return
        os = old_start[i]
        oc = old_count[i]
        if n_i <= SCRATCH:
            for k in range(n_i):
                slot = o + k
                if slot < capacity:
                    j = scratch[i * (SCRATCH + 1) + k]
                    pair_i[slot] = i
                    pair_j[slot] = j
                    s = wp.vec3(0.0)
                    th = wp.vec3(0.0)
                    for m in range(oc):
                        if old_j[os + m] == j:
                            s = old_shear[os + m]
                            th = old_roll[os + m]
                    pair_shear[slot] = s
                    pair_roll[slot] = th
            return
        # more candidates than the scratch holds: query again
        xi = sphere_pos[i]
        ri = sphere_radius[i]
        bi = sphere_body[i]
        k = int(0)
        query = query_at(grid, xi, ri + r_max + skin, sphere_world[i])
        for j in query:
            if j > i and sphere_body[j] != bi:
                if within(sphere_pos[j] - xi, ri + sphere_radius[j] + skin):
                    slot = o + k
                    k += 1
                    if slot < capacity:
                        pair_i[slot] = i
                        pair_j[slot] = j
                        s = wp.vec3(0.0)
                        th = wp.vec3(0.0)
                        for m in range(oc):
                            if old_j[os + m] == j:
                                s = old_shear[os + m]
                                th = old_roll[os + m]
                        pair_shear[slot] = s
                        pair_roll[slot] = th

    return wp.kernel(module="unique", enable_backward=False)(count_pairs), wp.kernel(module="unique", enable_backward=False)(fill_pairs)


KERNELS = {g: make_broadphase_kernels(g) for g in (False, True)}


class PairList:
    """One buffer of the double-buffered pair list (arrays of length ``capacity``)."""

    def __init__(self, capacity: int, sphere_count: int, device):
        self.pair_i = wp.zeros(capacity, dtype=wp.int32, device=device)
        """First sphere of each pair, shape [capacity]."""
        self.pair_j = wp.zeros(capacity, dtype=wp.int32, device=device)
        """Second sphere (j > i), shape [capacity]."""
        self.shear = wp.zeros(capacity, dtype=wp.vec3, device=device)
        """Tangential spring delta_t [m] of each pair, shape [capacity]."""
        self.roll = wp.zeros(capacity, dtype=wp.vec3, device=device)
        """Rolling spring angle theta_r [rad] (EPSD), shape [capacity]."""
        self.sphere_start = wp.zeros(sphere_count, dtype=wp.int32, device=device)
        """Index of sphere i's first pair, shape [sphere_count]."""
        self.sphere_count = wp.zeros(sphere_count, dtype=wp.int32, device=device)
        """Number of pairs of sphere i (as first sphere), shape [sphere_count]."""


class BroadPhase:
    """Hash grid + double-buffered persistent pair list."""

    def __init__(
        self,
        sphere_pos_host: np.ndarray,
        radius_host: np.ndarray,
        skin: float,
        capacity: int,
        device,
        groups: bool = True,
    ):
        self.device = device
        self.skin = float(skin)
        self.r_max = float(np.max(radius_host))
        self.cell = 2.0 * self.r_max + self.skin
        self.capacity = int(capacity)
        n = len(radius_host)
        lo, hi = sphere_pos_host.min(axis=0), sphere_pos_host.max(axis=0)
        dims = np.clip(np.ceil((hi - lo) / self.cell).astype(int) + 2, 1, 512)
        # keep the table at most ~8 cells per sphere (and >= 1): memory stays O(N)
        while int(np.prod(dims)) > max(8 * n, 64) and dims.max() > 1:
            dims[np.argmax(dims)] = max(1, math.ceil(dims.max() / 2))
        self.dims = tuple(int(d) for d in dims)
        self.grid = wp.HashGrid(*self.dims, device=device)
        self.grid.reserve(n, with_groups=groups)
        self.groups = bool(groups)
        """The grid is partitioned by world (batched worlds); else one world, plain queries."""
        self.counts = wp.zeros(n, dtype=wp.int32, device=device)
        self.scratch = wp.zeros(max(n * (SCRATCH + 1), 1), dtype=wp.int32, device=device)
        """The first SCRATCH pair partners of each sphere found by the counting pass (+ 1 spare place per
        sphere), shape [n * (SCRATCH + 1)]."""
        self.offsets = wp.zeros(n, dtype=wp.int32, device=device)
        self.lists = [PairList(self.capacity, n, device), PairList(self.capacity, n, device)]
        self.current = 0
        self.pair_count = wp.zeros(1, dtype=wp.int32, device=device)
        """Number of pairs in the current list, shape [1]."""
        self.overflow = wp.zeros(1, dtype=wp.int32, device=device)
        """0, or the number of pairs that did not fit, shape [1]."""
        self.builds = 0

    @property
    def pairs(self) -> PairList:
        return self.lists[self.current]

    def rebuild(self, sphere_pos, sphere_radius, sphere_body, sphere_world) -> None:
        """Rebuild the list around the current positions, carrying the history of surviving pairs."""
        n = sphere_pos.shape[0]
        count_pairs, fill_pairs = KERNELS[self.groups]
        if self.groups:
            self.grid.build(sphere_pos, self.cell, groups=sphere_world)
        else:
            self.grid.build(sphere_pos, self.cell)
        wp.launch(
            count_pairs,
            dim=n,
            device=self.device,
            inputs=[
                self.grid.id,
                sphere_pos,
                sphere_radius,
                sphere_body,
                sphere_world,
                self.r_max,
                self.skin,
                self.counts,
                self.scratch,
            ],
        )
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        old, new = self.lists[self.current], self.lists[1 - self.current]
        wp.launch(
            fill_pairs,
            dim=n,
            device=self.device,
            inputs=[
                self.grid.id,
                sphere_pos,
                sphere_radius,
                sphere_body,
                sphere_world,
                self.r_max,
                self.skin,
                self.counts,
                self.scratch,
                self.offsets,
                self.capacity,
                old.sphere_start,
                old.sphere_count,
                old.pair_j,
                old.shear,
                old.roll,
                new.pair_i,
                new.pair_j,
                new.shear,
                new.roll,
                new.sphere_start,
                new.sphere_count,
                self.pair_count,
                self.overflow,
            ],
        )
        self.current = 1 - self.current
        self.builds += 1
