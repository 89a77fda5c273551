"""The broad phase's dense cell grid (CPU, one world): the spheres sorted by cell over their current
bounding box, rebuilt with the pair list (see :mod:`warpdem.engine.broadphase`)."""

from __future__ import annotations

import numpy as np
import warp as wp

# forward only: no adjoint code is generated (the engine is not differentiated; smaller modules)
wp.set_module_options({"enable_backward": False})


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


@wp.func
def dense_box(dense: DenseGrid, xi: wp.vec3, rad: float):
    """The cells (x0, x1, y0, y1, z0, z1, inclusive, clamped to the grid) that a query of radius
    rad around xi visits."""
    x0 = dense_coord(xi[0] - rad, dense.inv_cell, dense.origin[0], dense.dims[0])
    x1 = dense_coord(xi[0] + rad, dense.inv_cell, dense.origin[0], dense.dims[0])
    y0 = dense_coord(xi[1] - rad, dense.inv_cell, dense.origin[1], dense.dims[1])
    y1 = dense_coord(xi[1] + rad, dense.inv_cell, dense.origin[1], dense.dims[1])
    z0 = dense_coord(xi[2] - rad, dense.inv_cell, dense.origin[2], dense.dims[2])
    z1 = dense_coord(xi[2] + rad, dense.inv_cell, dense.origin[2], dense.dims[2])
    return x0, x1, y0, y1, z0, z1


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


class DenseSorter:
    """Builds a :class:`DenseGrid` of ``n`` spheres with cells of edge ``cell`` [m] (the hash
    grid's), keeping its buffers from build to build."""

    def __init__(self, n: int, cell: float, device):
        self.device = device
        self.cell = float(cell)
        self.grid = DenseGrid()
        self._keys = wp.zeros(2 * max(n, 1), dtype=wp.int32, device=device)
        self._values = wp.zeros(2 * max(n, 1), dtype=wp.int32, device=device)
        self._bounds = wp.zeros(2, dtype=wp.vec3, device=device)
        self._pos4 = wp.zeros(max(n, 1), dtype=wp.vec4, device=device)
        self._body = wp.zeros(max(n, 1), dtype=wp.int32, device=device)
        self._cell_count = None
        self._cell_start = None

    def build(self, sphere_pos, sphere_radius, sphere_body) -> bool:
        """Sort the spheres into :attr:`grid` over their bounding box; False (nothing built) where
        the box would need more than 8 cells per sphere, or a position is not finite."""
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
        g = self.grid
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
        return True
