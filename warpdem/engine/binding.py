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

__all__ = ["bind", "bind_struct"]

_MISSING = object()


def bind(kernel, sources: tuple, **given) -> list:
    """The inputs of ``kernel`` in its parameter order (see the module docstring)."""
    args = kernel.adj.args
    params = [a.label for a in args]
    fields = {f for a in args if type_is_struct(a.type) for f in a.type.vars}
    unknown = set(given) - set(params) - fields
    owner = f"kernel {kernel.key}"
    if unknown:
        raise TypeError(f"{owner}: no parameter or field {sorted(unknown)}")
    inputs = []
    for a in args:
        name = a.label
        if name in given:
            inputs.append(given[name])
        elif type_is_struct(a.type):
            inputs.append(_fill(a.type, owner, name, sources, given))
        else:
            inputs.append(_lookup(owner, name, name, sources))
    return inputs


def bind_struct(struct, *sources, **given):
    """An instance of the ``wp.struct`` ``struct``, each field the value given for it or that of
    the one source that has an attribute of its name (errors as :func:`bind`'s)."""
    unknown = set(given) - set(struct.vars)
    if unknown:
        raise TypeError(f"struct {struct.key}: no field {sorted(unknown)}")
    return _fill(struct, f"struct {struct.key}", struct.key, sources, given)


def _fill(struct, owner: str, prefix: str, sources: tuple, given: dict):
    value = struct()
    for f in struct.vars:
        setattr(value, f, given[f] if f in given else _lookup(owner, f"{prefix}.{f}", f, sources))
    return value


def _lookup(owner: str, label: str, name: str, sources: tuple):
    """The value of ``name`` in the one source that has it (``label`` names it in the error)."""
    # (a source's methods are not values: Solver.step is not the State's step counter)
    found = [
        v for v in (getattr(s, name, _MISSING) for s in sources) if v is not _MISSING and not callable(v)
    ]
    if len(found) != 1:
        where = "no source" if not found else f"{len(found)} sources"
        raise TypeError(
            f"{owner}: parameter {label!r} is named by {where} "
            f"({', '.join(type(s).__name__ for s in sources)}); give it by name"
        )
    return found[0]
