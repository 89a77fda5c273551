"""The solver's recorded launches: the inputs of every step kernel bound by parameter name
(:func:`warpdem.engine.binding.bind`; Model, State and Solver are the sources). Arguments are
packed once per record: replaying a recorded launch is several times cheaper on the CPU than
``wp.launch``.
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.binding import bind
from warpdem.engine.integrate import advance_clock, zero_accumulators
from warpdem.engine.wall_geometry import wall_kinematics

__all__ = ["record_step", "ZERO_LAUNCH_MAX"]

ZERO_LAUNCH_MAX = 8192
"""Up to this many bodies the per-step sums are zeroed by one launch (cheaper than five memsets
through Python); above it by memsets (faster than the kernel's stores for large arrays)."""


def _record(kernel, dim: int, device, sources: tuple, **given):
    return wp.launch(kernel, dim=dim, device=device, record_cmd=True, inputs=bind(kernel, sources, **given))


def record_step(solver, which: int) -> dict:
    """Launch objects of one step of ``solver`` for pair-list buffer ``which``: "zero" (small
    scenes), "pairs", "walls" and "kinematics" (scenes with walls), "integrate", "clock"."""
    m, s, d = solver.model, solver.state, solver.model.device
    bp = solver.broadphase
    pl = bp.lists[which]
    src = (m, s, solver)
    pair_kernel, wall_kernel, integrate_kernel = m.kernels
    rec = {}
    if m.body_count <= ZERO_LAUNCH_MAX:
        rec["zero"] = _record(
            zero_accumulators, max(solver._threads(max(m.body_count, m.wall_count)), 1), d, src
        )
    # the model's settings under the kernels' names
    settings = dict(clip=m.clip_attractive, reach=m.contact_reach, rebuild=solver.rebuild_flag)
    rec["pairs"] = _record(
        pair_kernel,
        max(solver._threads(bp.capacity), 1),
        d,
        src,
        pair_count=bp.pair_count,
        pair_i=pl.pair_i,
        pair_j=pl.pair_j,
        pair_shear=pl.shear,
        pair_roll=pl.roll,
        **settings,
    )
    if m.wall_count:
        rec["walls"] = _record(
            wall_kernel, solver._threads(m.sphere_count), d, src, slots_total=m.wall_slots, **settings
        )
        rec["kinematics"] = _record(wall_kinematics, m.wall_count, d, src, dt=wp.float64(m.dt))
    rec["integrate"] = _record(
        integrate_kernel,
        max(solver._threads(m.body_count), 1),
        d,
        src,
        gravity=wp.vec3(*m.gravity),
        half_skin_sq=0.25 * m.skin * m.skin,
        sphere_orientation=int(solver.sphere_orientation),
        rebuild=solver.rebuild_flag,
    )
    rec["clock"] = _record(advance_clock, 1, d, src)
    return rec
