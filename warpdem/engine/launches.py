"""The solver's recorded launches: the inputs of every step kernel bound by parameter name.

A kernel parameter takes the value given for it by name, else the attribute (not a method) of the
same name of the one source (Model, State, Solver) that has it; a parameter that no source or
several sources name is an error at record time, naming the kernel and the parameter, so a kernel
signature and its call cannot drift apart silently. Arguments are packed once per record: replaying a recorded
launch is several times cheaper on the CPU than ``wp.launch``.
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.integrate import advance_clock, zero_accumulators
from warpdem.engine.wall_geometry import wall_kinematics

__all__ = ["bind", "record_step", "ZERO_LAUNCH_MAX"]

ZERO_LAUNCH_MAX = 8192
"""Up to this many bodies the per-step sums are zeroed by one launch (cheaper than five memsets
through Python); above it by memsets (faster than the kernel's stores for large arrays)."""

_MISSING = object()


def bind(kernel, sources: tuple, **given) -> list:
    """The inputs of ``kernel`` in its parameter order (see the module docstring)."""
    params = [a.label for a in kernel.adj.args]
    unknown = set(given) - set(params)
    if unknown:
        raise TypeError(f"kernel {kernel.key}: no parameter {sorted(unknown)}")
    inputs = []
    for name in params:
        if name in given:
            inputs.append(given[name])
            continue
        # (a source's methods are not values: Solver.step is not the State's step counter)
        found = [
            v for v in (getattr(s, name, _MISSING) for s in sources) if v is not _MISSING and not callable(v)
        ]
        if len(found) != 1:
            where = "no source" if not found else f"{len(found)} sources"
            raise TypeError(
                f"kernel {kernel.key}: parameter {name!r} is named by {where} "
                f"({', '.join(type(s).__name__ for s in sources)}); give it by name"
            )
        inputs.append(found[0])
    return inputs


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
    settings = dict(clip=m.clip_attractive, reach=m.contact_reach)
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
