"""Broad phase: a Warp hash grid and a persistent sphere-pair list with a Verlet skin.

The list holds every pair (i, j), i < j, of spheres of different bodies whose surfaces are closer
than ``skin`` [m]; it stays valid until some sphere has moved more than skin/2 since the last build
(two spheres closing in by skin/2 each). Pairs of sphere i are contiguous and found through
``sphere_pair_start`` / ``sphere_pair_count``, which is how a rebuild carries the tangential and
rolling springs of surviving pairs over to the new list. The list has a fixed capacity; a full list
sets a device flag that the solver turns into a :class:`~warpdem.errors.SimulationError`.

One counting pass queries the grid and keeps each sphere's first SCRATCH partners; the filling
pass sorts them by j and copies them into the list at the scanned offsets, walking the previous
list's segment of the sphere (sorted by j too) for the springs (a sphere with more partners is
queried again by the same walk, into the list). The dense grid keeps copies of the centres, radii
and bodies in its sorted order, so a counting query reads each row of cells contiguously. Both
passes handle a chunk of spheres per thread on the CPU.

Grid: cell edge = 2 r_max + skin (a query of radius r_i + r_max + skin then visits at most 3^3
cells). On the CPU, a single-world scene sorts the spheres into a dense grid over their current
bounding box at each rebuild (:class:`DenseGrid`: one sorted range per row of cells, no hashing);
elsewhere, or where that box would need more than 8 cells per sphere, a Warp hash grid, whose
number of cells per axis comes from the extent of the spheres at construction (it wraps around
beyond it, so spheres that later leave that box are still found, only with more candidates per
cell); batched worlds partition the hash grid by world. Both grids list the same pairs in the same
order.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})

from warpdem.engine.binding import bind, bind_struct  # noqa: E402
from warpdem.engine.dense_grid import DenseGrid, DenseSorter, dense_box  # noqa: E402
from warpdem.engine.kernel_inputs import PairBuffer, SphereSet  # noqa: E402

NONNEG = wp.constant(0x7FFFFFFF)
"""Mask for an index known to be >= 0 (see warpdem.engine.contact.NONNEG)."""


SCRATCH = 16
"""Candidates per sphere kept by the counting pass (``BroadPhase.scratch``), so that the filling pass
copies them instead of querying the grid again; a sphere with more falls back to a second query."""


@wp.func
def within(d: wp.vec3, reach: float):
    """|d| < reach, compared squared (no square root per candidate)."""
    return wp.dot(d, d) < reach * reach


@wp.func
def candidate(
    j: int,
    i: int,
    bi: int,
    xi: wp.vec3,
    ri: float,
    skin: float,
    sphere_pos: wp.array(dtype=wp.vec3),
    sphere_radius: wp.array(dtype=float),
    sphere_body: wp.array(dtype=wp.int32),
):
    """1 if (i, j) is a listed pair: j > i, another body, surfaces closer than the skin; else 0.
    Branch-free: the outcome is close to random from candidate to candidate, and a mispredicted
    branch costs more than the loads."""
    return (
        wp.where(j > i, 1, 0)
        * wp.where(sphere_body[j] != bi, 1, 0)
        * wp.where(within(sphere_pos[j] - xi, ri + sphere_radius[j] + skin), 1, 0)
    )


@wp.func
def list_sorted(
    src: wp.array(dtype=wp.int32),
    base: int,
    n: int,
    i: int,
    o: int,
    capacity: int,
    old_list: PairBuffer,
    new_list: PairBuffer,
):
    """List sphere i's n partners src[base .. base + n) at slots o, o + 1, ... (those below
    capacity) in canonical order, by increasing j (insertion sort of the plain ints in place), each
    with the springs it had in the previous list: a walk along that list's segment of sphere i
    (old_list.pair_j[os .. os + oc), sorted by j too); 0 for a new pair. The grid's visiting order depends on
    which cell a partner sat in when the list was built; sorted, the force sums do not depend on
    when the list was rebuilt (a world of a batch, rebuilt whenever another world needs it, then
    sums as it does alone)."""
    for a in range(base + 1, base + n):
        ja = src[a]
        b = a - 1
        while b >= base and src[b] > ja:
            src[b + 1] = src[b]
            b -= 1
        src[b + 1] = ja
    os = old_list.sphere_start[i]
    oc = old_list.sphere_count[i]
    old_j = old_list.pair_j
    m = int(0)
    for k in range(n):
        if o + k < capacity:
            j = src[base + k]
            while m < oc and old_j[os + m] < j:
                m += 1
            sh = wp.vec3(0.0)
            th = wp.vec3(0.0)
            if m < oc and old_j[os + m] == j:
                sh = old_list.shear[os + m]
                th = old_list.roll[os + m]
            new_list.pair_i[o + k] = i
            new_list.pair_j[o + k] = j
            new_list.shear[o + k] = sh
            new_list.roll[o + k] = th


def make_broadphase_kernels(mode: str):
    """(count, fill) kernels for ``mode``: "dense" (CPU, one world: :class:`DenseGrid`), "plain"
    (Warp hash grid, one world) or "groups" (hash grid partitioned by world, batched worlds: the
    query is filtered by the sphere's world)."""

    @wp.func
    def query_at(grid: wp.uint64, x: wp.vec3, radius: float, world: int):
        if wp.static(mode == "groups"):
            return wp.hash_grid_query(grid, x, radius, world)
        else:
            return wp.hash_grid_query(grid, x, radius)

    def make_walk(into_list: bool):
        """The one walk over sphere i's candidates (the same for both passes), storing the
        partners j > i within the skin at dst[base + c], c = 0, 1, ...: the counting pass
        (into_list False) keeps the first ``limit`` (= SCRATCH) in the scratch, storing every
        candidate branch-free at the next free place or at the spare place once ``limit`` are kept
        (the outcome is close to random from candidate to candidate, and a mispredicted branch
        costs more than the store); the filling pass of a sphere with more partners than the
        scratch holds (into_list True) stores the kept ones only, the first ``limit`` that fit in
        the list. Returns the number of partners."""

        @wp.func
        def walk(
            i: int,
            grid: wp.uint64,
            dense: DenseGrid,
            spheres: SphereSet,
            dst: wp.array(dtype=wp.int32),
            base: int,
            limit: int,
        ):
            sphere_pos = spheres.sphere_pos
            sphere_radius = spheres.sphere_radius
            sphere_body = spheres.sphere_body
            r_max = spheres.r_max
            skin = spheres.skin
            xi = sphere_pos[i]
            ri = sphere_radius[i]
            bi = sphere_body[i]
            rad = ri + r_max + skin
            c = int(0)
            if wp.static(mode == "dense"):
                x0, x1, y0, y1, z0, z1 = dense_box(dense, xi, rad)
                for cz in range(z0, z1 + 1):
                    for cy in range(y0, y1 + 1):
                        row = (cz * dense.dims[1] + cy) * dense.dims[0]
                        for k0 in range(dense.start[row + x0], dense.start[row + x1 + 1]):
                            k = k0 & NONNEG  # (known >= 0: no negative-index wrap)
                            j = dense.order[k] & NONNEG
                            # candidate() on the sorted copies (same operations, same outcome)
                            pk = dense.pos[k]
                            d = wp.vec3(pk[0], pk[1], pk[2]) - xi
                            keep = (
                                wp.where(j > i, 1, 0)
                                * wp.where(dense.body[k] != bi, 1, 0)
                                * wp.where(within(d, ri + pk[3] + skin), 1, 0)
                            )
                            if wp.static(into_list):
                                if keep == 1 and c < limit:
                                    dst[base + c] = j
                            else:
                                dst[base + wp.min(c, limit)] = j
                            c += keep
            else:
                query = query_at(grid, xi, rad, spheres.sphere_world[i])
                for j in query:
                    keep = candidate(j, i, bi, xi, ri, skin, sphere_pos, sphere_radius, sphere_body)
                    if wp.static(into_list):
                        if keep == 1 and c < limit:
                            dst[base + c] = j
                    else:
                        dst[base + wp.min(c, limit)] = j
                    c += keep
            return c

        return walk

    walk_scratch = make_walk(False)
    walk_list = make_walk(True)

    def count_pairs(
        grid: wp.uint64,
        dense: DenseGrid,
        spheres: SphereSet,
        counts: wp.array(dtype=wp.int32),
        scratch: wp.array(dtype=wp.int32),
        chunk: int,
    ):
        """counts[i] = number of pairs (i, j > i) within the skin; the first SCRATCH of them in
        scratch[i * (SCRATCH + 1) ...] (in query order; the last place of a slot is spare), for
        spheres [t * chunk, (t + 1) * chunk) (chunk = 1 on a GPU)."""
        t = wp.tid()
        for i in range(t * chunk, wp.min(t * chunk + chunk, spheres.sphere_pos.shape[0])):
            counts[i] = walk_scratch(i, grid, dense, spheres, scratch, i * (SCRATCH + 1), SCRATCH)

    def fill_pairs(
        grid: wp.uint64,
        dense: DenseGrid,
        spheres: SphereSet,
        counts: wp.array(dtype=wp.int32),
        scratch: wp.array(dtype=wp.int32),
        offsets: wp.array(dtype=wp.int32),
        capacity: int,
        old_list: PairBuffer,
        new_list: PairBuffer,
        pair_count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
        chunk: int,
    ):
        """Write the pairs of spheres [t * chunk, (t + 1) * chunk) at offsets[i] (the pairs
        count_pairs found) into the ``new_list`` buffer, sorted by j, each with the springs it had in
        the ``old_list`` one."""
        t = wp.tid()
        n_spheres = spheres.sphere_pos.shape[0]
        for i in range(t * chunk, wp.min(t * chunk + chunk, n_spheres)):
            o = offsets[i]
            n_i = counts[i]
            new_list.sphere_start[i] = o
            new_list.sphere_count[i] = n_i
            if i == n_spheres - 1:
                total = o + n_i
                pair_count[0] = wp.min(total, capacity)
                if total > capacity:
                    overflow[0] = total
            if n_i == 0:
                continue
            src = scratch
            base = i * (SCRATCH + 1)
            n = n_i
            if n_i > SCRATCH:
                # more partners than the scratch holds: walk again, into the list itself
                src = new_list.pair_j
                base = o
                n = walk_list(i, grid, dense, spheres, new_list.pair_j, o, capacity - o)
                n = wp.min(n, wp.max(capacity - o, 0))
            list_sorted(src, base, n, i, o, capacity, old_list, new_list)

    return (
        wp.kernel(module="unique", enable_backward=False)(count_pairs),
        wp.kernel(module="unique", enable_backward=False)(fill_pairs),
    )


KERNELS = {m: make_broadphase_kernels(m) for m in ("dense", "plain", "groups")}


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
        self.buffer = bind_struct(PairBuffer, self)
        """These arrays as the kernels' :class:`~warpdem.engine.kernel_inputs.PairBuffer`."""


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
        self.dense_ok = wp.get_device(device).is_cpu and not self.groups
        """Single-world scene on the CPU: each rebuild uses a :class:`DenseGrid` over the spheres'
        bounding box (the hash grid where that box would need more than 8 cells per sphere)."""
        self.mode = "plain"
        """Grid of the last rebuild: "dense", "plain" or "groups"."""
        self.sorter = DenseSorter(n, self.cell, device)
        self.dense = self.sorter.grid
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
        if self.groups:
            self.mode = "groups"
            self.grid.build(sphere_pos, self.cell, groups=sphere_world)
        elif self.dense_ok and self.sorter.build(sphere_pos, sphere_radius, sphere_body):
            self.mode = "dense"
        else:
            self.mode = "plain"
            self.grid.build(sphere_pos, self.cell)
        count_pairs, fill_pairs = KERNELS[self.mode]
        chunk = 64 if wp.get_device(self.device).is_cpu else 1
        threads = (n + chunk - 1) // chunk
        # the inputs both passes share (the SphereSet's fields; r_max and skin are this object's)
        common = dict(
            grid=self.grid.id,
            dense=self.dense,
            sphere_pos=sphere_pos,
            sphere_radius=sphere_radius,
            sphere_body=sphere_body,
            sphere_world=sphere_world,
            chunk=chunk,
        )
        wp.launch(count_pairs, dim=threads, device=self.device, inputs=bind(count_pairs, (self,), **common))
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        old, new = self.lists[self.current], self.lists[1 - self.current]
        wp.launch(
            fill_pairs,
            dim=threads,
            device=self.device,
            inputs=bind(fill_pairs, (self,), old_list=old.buffer, new_list=new.buffer, **common),
        )
        self.current = 1 - self.current
        self.builds += 1
