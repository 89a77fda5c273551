"""Pluggable physical effects: a registry of named terms the engine composes when enabled.

>>> from warpdem import effects
>>> effects.names()                      # the catalogue and every registered effect
>>> scene.add_effect("liquid_bridge", bridge_volume=2e-10, surface_tension=0.072)
>>> effects.load_file("my_effect.py")    # a user's own Effect objects, registered

A name may be an alias of another (:data:`ALIASES`: ``hertz_area_cohesion`` is ``linear_cohesion``):
:func:`get` and :func:`names` know it, the diagnosis does not test it twice
(:func:`candidate_names`).

The registry is one per process. To register effects for a while only (a study's user effect, a
test module), do it inside :func:`scope`: what was registered there is gone when it ends.

>>> with effects.scope():
...     effects.load_file("my_effect.py")    # registered until the block ends
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path

from warpdem.effects.base import KINDS, Effect, Parameter
from warpdem.effects.catalogue import CATALOGUE
from warpdem.effects.cohesion import ALIASES, CONVENTIONS
from warpdem.errors import InputError, SceneError

__all__ = [
    "Effect",
    "Parameter",
    "KINDS",
    "ALIASES",
    "register",
    "get",
    "names",
    "catalogue",
    "candidate_names",
    "load_file",
    "scope",
]

_REGISTRY: dict[str, Effect] = {e.name: e for e in CATALOGUE + CONVENTIONS}
_REGISTRY.update({alias: _REGISTRY[name] for alias, name in ALIASES.items()})


def register(effect: Effect, replace: bool = False) -> Effect:
    if not isinstance(effect, Effect):
        raise SceneError("effects.register", effect, "must be a warpdem.effects.Effect")
    if effect.name in _REGISTRY and not replace and _REGISTRY[effect.name] is not effect:
        raise SceneError("Effect.name", effect.name, "is already registered (pass replace=True)")
    _REGISTRY[effect.name] = effect
    return effect


def get(name: str | Effect) -> Effect:
    if isinstance(name, Effect):
        return name
    if name not in _REGISTRY:
        raise SceneError("effect", name, f"must be one of {sorted(_REGISTRY)} or registered first")
    return _REGISTRY[name]


def names() -> list[str]:
    """Every name :func:`get` knows (aliases included)."""
    return sorted(_REGISTRY)


def catalogue() -> list[Effect]:
    """Every registered effect once (an alias is not listed again)."""
    return [_REGISTRY[n] for n in names() if n not in ALIASES or _REGISTRY[n].name == n]


def candidate_names(enabled=()) -> list[str]:
    """The effects the diagnosis tests when none are named: every registered effect with
    ``candidate`` set, once under its own name (no alias), less those already ``enabled`` (names or
    aliases of them)."""
    on = {get(n).name if isinstance(n, Effect) or n in _REGISTRY else str(n) for n in enabled}
    own = [n for n in names() if n not in ALIASES or _REGISTRY[n].name == n]
    return [n for n in own if _REGISTRY[n].candidate and _REGISTRY[n].name not in on]


def load_file(path: str | Path) -> list[Effect]:
    """Import a Python file and register every :class:`Effect` defined at its top level."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such effect file")
    mod_name = f"warpdem_user_effect_{abs(hash(str(path.resolve())))}"
    spec = importlib.util.spec_from_file_location(mod_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        raise InputError(f"{path}: the effect file failed to import: {type(exc).__name__}: {exc}") from None
    found = [v for v in vars(module).values() if isinstance(v, Effect)]
    if not found:
        raise InputError(f"{path}: defines no warpdem.effects.Effect at its top level")
    return [register(e, replace=True) for e in found]


@contextlib.contextmanager
def scope() -> Iterator[None]:
    """The registry as it is on entry, again when the ``with`` block ends (also on an error):
    every effect registered inside (:func:`register`, :func:`load_file`,
    :func:`~warpdem.effects.materials.on_material`) is removed and every one replaced is put back;
    registering inside works as anywhere else. Blocks nest. The registry is one per process: not for
    a block that other threads register in at the same time."""
    saved = dict(_REGISTRY)
    try:
        yield
    finally:
        _REGISTRY.clear()
        _REGISTRY.update(saved)
