"""Kernel inputs bound by parameter name instead of by position.

A kernel parameter takes the value given for it by name, else the attribute (not a method) of the
same name of the one source (e.g. Model, State, Solver) that has it; a parameter that no source or
several sources name is an error, naming the kernel and the parameter, so a kernel signature and
its call cannot drift apart silently.
"""

from __future__ import annotations

__all__ = ["bind"]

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
