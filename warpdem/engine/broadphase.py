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
queried again). The dense grid keeps copies of the centres, radii and bodies in its sorted order,
so a counting query reads each row of cells contiguously. Both passes handle a chunk of spheres per
thread on the CPU.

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

NONNEG = wp.constant(0x7FFFFFFF)
"""Mask for an index known to be >= 0 (see warpdem.engine.contact.NONNEG)."""


SCRATCH = 16
"""Candidates per sphere kept by the counting pass (``BroadPhase.scratch``), so that the filling pass
copies them instead of querying the grid again; a sphere with more falls back to a second query."""


@wp.func
def within(d: wp.vec3, reach: float):
    """|d| < reach, compared squared (no square root per candidate)."""
    return wp.dot(d, d) < reach * reach


@wp.struct
class DenseGrid:
    """A dense cell grid over the spheres' bounding box, rebuilt with the list (CPU): spheres sorted
    by cell (``order``), ``start[c] .. start[c + 1]`` the sorted range of cell c. Cells are those
    of the hash grid (floor(x / cell) in world coordinates, here relative to the box's first cell),
    and a query visits them in the same order (x fastest, then y, then z; spheres of one cell by
    index), so both grids give the same list in the same order; a dense query reads one range per
    row of 3 cells and needs no modulo per cell."""

    order: wp.array(dtype=wp.int32)
    start: wp.array(dtype=wp.int32)
    pos: wp.array(dtype=wp.vec4)
    """Centre and radius of the sphere at each sorted place (pos[k] of sphere order[k]): the
    counting pass reads the candidates of a row contiguously."""
    body: wp.array(dtype=wp.int32)
    """Body of the sphere at each sorted place."""
    inv_cell: float
    origin: wp.vec3i
    dims: wp.vec3i


@wp.func
def dense_coord(x: float, inv_cell: float, origin: int, dim: int):
    return wp.clamp(int(wp.floor(x * inv_cell)) - origin, 0, dim - 1)


@wp.kernel
def dense_keys(
    sphere_pos: wp.array(dtype=wp.vec3),
    grid: DenseGrid,
    keys: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.int32),
    cell_count: wp.array(dtype=wp.int32),
):
    """Cell key of each sphere (values = sphere index, for the sort) and the count of each cell."""
    i = wp.tid()
    p = sphere_pos[i]
    cx = dense_coord(p[0], grid.inv_cell, grid.origin[0], grid.dims[0])
    cy = dense_coord(p[1], grid.inv_cell, grid.origin[1], grid.dims[1])
    cz = dense_coord(p[2], grid.inv_cell, grid.origin[2], grid.dims[2])
    c = (cz * grid.dims[1] + cy) * grid.dims[0] + cx
    keys[i] = c
    values[i] = i
    wp.atomic_add(cell_count, c, 1)


@wp.kernel
def dense_gather(
    order: wp.array(dtype=wp.int32),
    sphere_pos: wp.array(dtype=wp.vec3),
    sphere_radius: wp.array(dtype=float),
    sphere_body: wp.array(dtype=wp.int32),
    pos: wp.array(dtype=wp.vec4),
    body: wp.array(dtype=wp.int32),
    chunk: int,
):
    """pos[k] = (centre, radius), body[k] of sphere order[k] (sorted places [t * chunk, (t + 1) * chunk))."""
    t = wp.tid()
    for k in range(t * chunk, wp.min(t * chunk + chunk, order.shape[0])):
        j = order[k]
        p = sphere_pos[j]
        pos[k] = wp.vec4(p[0], p[1], p[2], sphere_radius[j])
        body[k] = sphere_body[j]


@wp.kernel
def sphere_bounds(sphere_pos: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    """out = [min, max] of the sphere centres per axis, by one thread (the CPU path)."""
    lo = sphere_pos[0]
    hi = lo
    for i in range(1, sphere_pos.shape[0]):
        p = sphere_pos[i]
        lo = wp.min(lo, p)
        hi = wp.max(hi, p)
    out[0] = lo
    out[1] = hi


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
def sort_partners(
    o: int,
    end: int,
    pair_j: wp.array(dtype=wp.int32),
    pair_shear: wp.array(dtype=wp.vec3),
    pair_roll: wp.array(dtype=wp.vec3),
):
    """Canonical order of one sphere's pairs: by increasing j (insertion sort of the slots o..end,
    the springs carried along). The grid's visiting order depends on which cell a partner sat in
    when the list was built; sorted, the force sums do not depend on when the list was rebuilt (a
    world of a batch, rebuilt whenever another world needs it, then sums as it does alone)."""
    for a in range(o + 1, end):
        ja = pair_j[a]
        sa = pair_shear[a]
        ta = pair_roll[a]
        b = a - 1
        while b >= o and pair_j[b] > ja:
            pair_j[b + 1] = pair_j[b]
            pair_shear[b + 1] = pair_shear[b]
            pair_roll[b + 1] = pair_roll[b]
            b -= 1
        pair_j[b + 1] = ja
        pair_shear[b + 1] = sa
        pair_roll[b + 1] = ta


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

    @wp.func
    def count_one(
        i: int,
        grid: wp.uint64,
        dense: DenseGrid,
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
        xi = sphere_pos[i]
        ri = sphere_radius[i]
        bi = sphere_body[i]
        rad = ri + r_max + skin
        c = int(0)
        base = i * (SCRATCH + 1)
        # j is stored at the next free place (or in the spare place once SCRATCH are kept) and
        # kept by advancing c
        if wp.static(mode == "dense"):
            x0 = dense_coord(xi[0] - rad, dense.inv_cell, dense.origin[0], dense.dims[0])
            x1 = dense_coord(xi[0] + rad, dense.inv_cell, dense.origin[0], dense.dims[0])
            y0 = dense_coord(xi[1] - rad, dense.inv_cell, dense.origin[1], dense.dims[1])
            y1 = dense_coord(xi[1] + rad, dense.inv_cell, dense.origin[1], dense.dims[1])
            z0 = dense_coord(xi[2] - rad, dense.inv_cell, dense.origin[2], dense.dims[2])
            z1 = dense_coord(xi[2] + rad, dense.inv_cell, dense.origin[2], dense.dims[2])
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
                        scratch[base + wp.min(c, SCRATCH)] = j
                        c += keep
        else:
            query = query_at(grid, xi, rad, sphere_world[i])
            for j in query:
                keep = candidate(j, i, bi, xi, ri, skin, sphere_pos, sphere_radius, sphere_body)
                scratch[base + wp.min(c, SCRATCH)] = j
                c += keep
        counts[i] = c

    def count_pairs(
        grid: wp.uint64,
        dense: DenseGrid,
        sphere_pos: wp.array(dtype=wp.vec3),
        sphere_radius: wp.array(dtype=float),
        sphere_body: wp.array(dtype=wp.int32),
        sphere_world: wp.array(dtype=wp.int32),
        r_max: float,
        skin: float,
        counts: wp.array(dtype=wp.int32),
        scratch: wp.array(dtype=wp.int32),
        chunk: int,
    ):
        """count_one for spheres [t * chunk, (t + 1) * chunk) (chunk = 1 on a GPU)."""
        t = wp.tid()
        for i in range(t * chunk, wp.min(t * chunk + chunk, sphere_pos.shape[0])):
            count_one(
                i, grid, dense, sphere_pos, sphere_radius, sphere_body, sphere_world, r_max, skin, counts, scratch
            )

    @wp.func
    def write_pair(
        slot: int,
        i: int,
        j: int,
        os: int,
        oc: int,
        old_j: wp.array(dtype=wp.int32),
        old_shear: wp.array(dtype=wp.vec3),
        old_roll: wp.array(dtype=wp.vec3),
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        pair_shear: wp.array(dtype=wp.vec3),
        pair_roll: wp.array(dtype=wp.vec3),
    ):
        """List (i, j) at slot with the springs it had in the previous list (0 for a new pair)."""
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

    @wp.func
    def fill_one(
        i: int,
        grid: wp.uint64,
        dense: DenseGrid,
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
            # sort the partners (plain ints, in the scratch) by j, then walk them along the previous
            # list's segment of sphere i, sorted by j too: the same list, springs and order as
            # writing them in query order, matching each in the old segment and sorting the slots
            base = i * (SCRATCH + 1)
            for a in range(base + 1, base + n_i):
                ja = scratch[a]
                b = a - 1
                while b >= base and scratch[b] > ja:
                    scratch[b + 1] = scratch[b]
                    b -= 1
                scratch[b + 1] = ja
            m = int(0)
            for k in range(n_i):
                if o + k < capacity:
                    j = scratch[base + k]
                    while m < oc and old_j[os + m] < j:
                        m += 1
                    sh = wp.vec3(0.0)
                    th = wp.vec3(0.0)
                    if m < oc and old_j[os + m] == j:
                        sh = old_shear[os + m]
                        th = old_roll[os + m]
                    pair_i[o + k] = i
                    pair_j[o + k] = j
                    pair_shear[o + k] = sh
                    pair_roll[o + k] = th
            return
        # more partners than the scratch holds: query again
        xi = sphere_pos[i]
        ri = sphere_radius[i]
        bi = sphere_body[i]
        rad = ri + r_max + skin
        k = int(0)
        if wp.static(mode == "dense"):
            x0 = dense_coord(xi[0] - rad, dense.inv_cell, dense.origin[0], dense.dims[0])
            x1 = dense_coord(xi[0] + rad, dense.inv_cell, dense.origin[0], dense.dims[0])
            y0 = dense_coord(xi[1] - rad, dense.inv_cell, dense.origin[1], dense.dims[1])
            y1 = dense_coord(xi[1] + rad, dense.inv_cell, dense.origin[1], dense.dims[1])
            z0 = dense_coord(xi[2] - rad, dense.inv_cell, dense.origin[2], dense.dims[2])
            z1 = dense_coord(xi[2] + rad, dense.inv_cell, dense.origin[2], dense.dims[2])
            for cz in range(z0, z1 + 1):
                for cy in range(y0, y1 + 1):
                    row = (cz * dense.dims[1] + cy) * dense.dims[0]
                    for q in range(dense.start[row + x0], dense.start[row + x1 + 1]):
                        j = dense.order[q]
                        if candidate(j, i, bi, xi, ri, skin, sphere_pos, sphere_radius, sphere_body) == 1:
                            if o + k < capacity:
                                write_pair(
                                    o + k, i, j, os, oc, old_j, old_shear, old_roll, pair_i, pair_j, pair_shear, pair_roll
                                )
                            k += 1
        else:
            query = query_at(grid, xi, rad, sphere_world[i])
            for j in query:
                if candidate(j, i, bi, xi, ri, skin, sphere_pos, sphere_radius, sphere_body) == 1:
                    if o + k < capacity:
                        write_pair(
                            o + k, i, j, os, oc, old_j, old_shear, old_roll, pair_i, pair_j, pair_shear, pair_roll
                        )
                    k += 1
        sort_partners(o, wp.min(o + n_i, capacity), pair_j, pair_shear, pair_roll)

    def fill_pairs(
        grid: wp.uint64,
        dense: DenseGrid,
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
        old_start: wp.array(dtype=wp.int32),
        old_count: wp.array(dtype=wp.int32),
        old_j: wp.array(dtype=wp.int32),
        old_shear: wp.array(dtype=wp.vec3),
        old_roll: wp.array(dtype=wp.vec3),
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        pair_shear: wp.array(dtype=wp.vec3),
        pair_roll: wp.array(dtype=wp.vec3),
        sphere_pair_start: wp.array(dtype=wp.int32),
        sphere_pair_count: wp.array(dtype=wp.int32),
        pair_count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
        chunk: int,
    ):
        """fill_one for spheres [t * chunk, (t + 1) * chunk) (chunk = 1 on a GPU)."""
        t = wp.tid()
        for i in range(t * chunk, wp.min(t * chunk + chunk, sphere_pos.shape[0])):
            fill_one(
                i, grid, dense, sphere_pos, sphere_radius, sphere_body, sphere_world, r_max, skin, counts,
                scratch, offsets, capacity, old_start, old_count, old_j, old_shear, old_roll, pair_i, pair_j,
                pair_shear, pair_roll, sphere_pair_start, sphere_pair_count, pair_count, overflow,
            )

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
        self.dense = DenseGrid()
        self._keys = wp.zeros(2 * max(n, 1), dtype=wp.int32, device=device)
        self._values = wp.zeros(2 * max(n, 1), dtype=wp.int32, device=device)
        self._bounds = wp.zeros(2, dtype=wp.vec3, device=device)
        self._pos4 = wp.zeros(max(n, 1), dtype=wp.vec4, device=device)
        self._body = wp.zeros(max(n, 1), dtype=wp.int32, device=device)
        self._cell_count = None
        self._cell_start = None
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

    def _build_dense(self, sphere_pos, sphere_radius, sphere_body) -> bool:
        """Sort the spheres into a :class:`DenseGrid` over their bounding box; False (nothing built) where the box would need more than 8
        cells per sphere, or a position is not finite."""
        n = sphere_pos.shape[0]
        if n == 0:
            return False
        wp.launch(sphere_bounds, dim=1, device=self.device, inputs=[sphere_pos, self._bounds])
        lo, hi = self._bounds.numpy()
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            return False
        # the hash grid's cell coordinates: floor(x * inv_cell) in float32 (HashGrid.cell_width_inv)
        inv = np.float32(1.0) / np.float32(self.cell)
        first = np.floor(lo.astype(np.float32) * inv).astype(np.int64)
        last = np.floor(hi.astype(np.float32) * inv).astype(np.int64)
        dims = last - first + 1
        cells = int(np.prod(dims))
        if cells > max(8 * n, 64):
            return False
        if self._cell_count is None or self._cell_count.shape[0] != cells + 1:
            self._cell_count = wp.zeros(cells + 1, dtype=wp.int32, device=self.device)
            self._cell_start = wp.zeros(cells + 1, dtype=wp.int32, device=self.device)
        else:
            self._cell_count.zero_()
        g = self.dense
        g.inv_cell = float(inv)
        g.origin = wp.vec3i(*(int(v) for v in first))
        g.dims = wp.vec3i(*(int(v) for v in dims))
        wp.launch(
            dense_keys,
            dim=n,
            device=self.device,
            inputs=[sphere_pos, g, self._keys, self._values, self._cell_count],
        )
        wp.utils.radix_sort_pairs(self._keys, self._values, n, end_bit=max(1, cells.bit_length()))
        wp.utils.array_scan(self._cell_count, self._cell_start, inclusive=False)
        wp.launch(
            dense_gather,
            dim=(n + 255) // 256,
            device=self.device,
            inputs=[self._values[:n], sphere_pos, sphere_radius, sphere_body, self._pos4, self._body, 256],
        )
        g.order = self._values
        g.start = self._cell_start
        g.pos = self._pos4
        g.body = self._body
        self.mode = "dense"
        return True

    def rebuild(self, sphere_pos, sphere_radius, sphere_body, sphere_world) -> None:
        """Rebuild the list around the current positions, carrying the history of surviving pairs."""
        n = sphere_pos.shape[0]
        if self.groups:
            self.mode = "groups"
            self.grid.build(sphere_pos, self.cell, groups=sphere_world)
        elif not (self.dense_ok and self._build_dense(sphere_pos, sphere_radius, sphere_body)):
            self.mode = "plain"
            self.grid.build(sphere_pos, self.cell)
        count_pairs, fill_pairs = KERNELS[self.mode]
        chunk = 64 if wp.get_device(self.device).is_cpu else 1
        threads = (n + chunk - 1) // chunk
        wp.launch(
            count_pairs,
            dim=threads,
            device=self.device,
            inputs=[
                self.grid.id,
                self.dense,
                sphere_pos,
                sphere_radius,
                sphere_body,
                sphere_world,
                self.r_max,
                self.skin,
                self.counts,
                self.scratch,
                chunk,
            ],
        )
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        old, new = self.lists[self.current], self.lists[1 - self.current]
        wp.launch(
            fill_pairs,
            dim=threads,
            device=self.device,
            inputs=[
                self.grid.id,
                self.dense,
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
                chunk,
            ],
        )
        self.current = 1 - self.current
        self.builds += 1
