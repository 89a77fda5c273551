"""Composition of the enabled effects' Warp terms into the engine's kernels.

Each contact term ``f(delta, r_eff, e_eff, v_n, p)`` and body term ``f(v, m, r_eq, p)`` reads its
own parameter vector ``params[k]``; the composed function sums them. Kernels with effects are
compiled once per combination (Warp caches them by content across runs).
"""

from __future__ import annotations

import warp as wp

from warpdem.engine.contact import make_pair_kernel, no_extra_normal, pair_forces
from warpdem.engine.integrate import integrate_bodies, make_integrate_kernel, no_extra_body
from warpdem.engine.walls import make_wall_kernel, wall_forces

__all__ = ["effect_kernels"]


def _compose_contact(funcs_with_index):
    total = no_extra_normal
    for k, f in funcs_with_index:

        def make(prev, f, k):
            @wp.func
            def acc(delta: float, r_eff: float, e_eff: float, v_n: float, prm: wp.array(dtype=wp.vec4)):
                return prev(delta, r_eff, e_eff, v_n, prm) + f(delta, r_eff, e_eff, v_n, prm[k])

            return acc

        total = make(total, f, k)
    return total


def _compose_body(funcs_with_index):
    total = no_extra_body
    for k, f in funcs_with_index:

        def make(prev, f, k):
            @wp.func
            def acc(v: wp.vec3, m: float, r_eq: float, prm: wp.array(dtype=wp.vec4)):
                return prev(v, m, r_eq, prm) + f(v, m, r_eq, prm[k])

            return acc

        total = make(total, f, k)
    return total


def effect_kernels(effects: list) -> tuple:
    """(pair kernel, wall kernel, integrate kernel) for ``effects`` = [(Effect, params dict, index)]."""
    contact = [(k, e.func) for e, _, k in effects if e.kind == "contact"]
    body = [(k, e.func) for e, _, k in effects if e.kind == "body"]
    if contact:
        extra = _compose_contact(contact)
        pair, wall = make_pair_kernel(extra, unique=True), make_wall_kernel(extra, unique=True)
    else:
        pair, wall = pair_forces, wall_forces
    integ = make_integrate_kernel(_compose_body(body), unique=True) if body else integrate_bodies
    return pair, wall, integ
