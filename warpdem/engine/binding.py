"""Kernel inputs bound by parameter name instead of by position.

A kernel parameter takes the value given for it by name, else the attribute (not a method) of the
same name of the one source (e.g. Model, State, Solver) that has it; a parameter that no source or
several sources name is an error, naming the kernel and the parameter, so a kernel signature and
its call cannot drift apart silently. A parameter that is a ``wp.struct``
(:mod:`warpdem.engine.kernel_inputs`) is filled field by field the same way, a field given by name
or taken from the one source that has it.
"""

from __future__ import annotations

from warp.types import type_is_struct

__all__ = ["bind"]

_MISSING = object()


def bind(kernel, sources: tuple, **given) -> list:
    """The inputs of ``kernel`` in its parameter order (see the module docstring)."""
    args = kernel.adj.args
    params = [a.label for a in args]
    fields = {f for a in args if type_is_struct(a.type) for f in a.type.vars}
    unknown = set(given) - set(params) - fields
    if unknown:
        raise TypeError(f"kernel {kernel.key}: no parameter or field {sorted(unknown)}")
    inputs = []
    for a in args:
        name = a.label
        if name in given:
            inputs.append(given[name])
        elif type_is_struct(a.type):
            value = a.type()
            for f in a.type.vars:
                setattr(value, f, given[f] if f in given else _lookup(kernel, f"{name}.{f}", f, sources))
            inputs.append(value)
        else:
            inputs.append(_lookup(kernel, name, name, sources))
    return inputs


def _lookup(kernel, label: str, name: str, sources: tuple):
    """The value of ``name`` in the one source that has it (``label`` names it in the error)."""
    # (a source's methods are not values: Solver.step is not the State's step counter)
    found = [
        v for v in (getattr(s, name, _MISSING) for s in sources) if v is not _MISSING and not callable(v)
    ]
    if len(found) != 1:
        where = "no source" if not found else f"{len(found)} sources"
        raise TypeError(
            f"kernel {kernel.key}: parameter {label!r} is named by {where} "
            f"({', '.join(type(s).__name__ for s in sources)}); give it by name"
        )
    return found[0]
