"""The effect interface: a named physical term with parameters (units, a default that switches it
off, a plausible range for diagnosis and a physical range for validation) and either

* a **contact** term: a Warp function ``f(delta, r_eff, e_eff, v_n, p) -> F_n [N]`` (positive =
  repulsive) added to every sphere-sphere and sphere-wall contact along the normal, evaluated for
  overlaps delta > -reach, so that cohesive terms act across a gap; ``p`` is the effect's parameter
  vector (a ``wp.vec4``, in the order of :attr:`Effect.parameters`);
* a **body** term: a Warp function ``f(v, m, r_eq, p) -> F [N]`` added to every body (v its
  velocity [m/s], m its mass [kg], r_eq its volume-equivalent radius [m]);
* a **property** law: a Python function ``apply(scene, params, conditions) -> None`` that changes
  materials or pair parameters for a test condition (e.g. density rising with moisture) before the
  scene is built.

The engine composes the contact and body terms of the enabled effects into its kernels; a user's
effect is an :class:`Effect` in a Python file registered with :func:`warpdem.effects.register`
(or named in a model specification), with no edit of warpdem.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from warpdem.errors import SceneError

__all__ = ["Parameter", "Effect", "KINDS"]

KINDS = ("contact", "body", "property")


@dataclass(frozen=True)
class Parameter:
    name: str
    unit: str
    default: float
    """The value that switches the effect off."""
    plausible: tuple[float, float]
    """Range a fitted value should lie in to be believable (diagnosis)."""
    limits: tuple[float, float] = (-math.inf, math.inf)
    """Physically allowed values (validation)."""
    description: str = ""

    def check(self, effect: str, value: float) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise SceneError(f"effect[{effect}].{self.name}", value, "must be a number") from None
        lo, hi = self.limits
        if not math.isfinite(v) or not lo <= v <= hi:
            raise SceneError(
                f"effect[{effect}].{self.name}", value, f"must lie in [{lo:g}, {hi:g}] {self.unit}"
            )
        return v


@dataclass(frozen=True)
class Effect:
    name: str
    kind: str
    parameters: tuple[Parameter, ...]
    description: str
    source: str = ""
    func: object = None
    """Warp function of a contact or body term."""
    reach: Callable[[dict], float] | None = None
    """Contact terms: the largest gap [m] at which the term is non-zero, from the parameters."""
    apply: Callable | None = None
    """Property laws: apply(scene, params, conditions)."""
    tags: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise SceneError(f"Effect[{self.name}].kind", self.kind, f"must be one of {KINDS}")
        if self.kind in ("contact", "body") and self.func is None:
            raise SceneError(
                f"Effect[{self.name}].func", None, "a contact or body effect needs a Warp function"
            )
        if self.kind == "property" and self.apply is None:
            raise SceneError(f"Effect[{self.name}].apply", None, "a property effect needs an apply function")
        if len(self.parameters) > 4 and self.kind != "property":
            raise SceneError(
                f"Effect[{self.name}].parameters", len(self.parameters), "at most 4 for Warp terms"
            )

    def defaults(self) -> dict[str, float]:
        return {p.name: p.default for p in self.parameters}

    def resolve(self, params: dict | None) -> dict[str, float]:
        """Validated parameter values (defaults filled in); unknown names are refused."""
        params = dict(params or {})
        known = {p.name for p in self.parameters}
        unknown = sorted(set(params) - known)
        if unknown:
            raise SceneError(f"effect[{self.name}]", unknown, f"unknown parameter(s); known: {sorted(known)}")
        return {p.name: p.check(self.name, params.get(p.name, p.default)) for p in self.parameters}

    def vector(self, params: dict) -> tuple[float, float, float, float]:
        vals = [params[p.name] for p in self.parameters][:4]
        return tuple(vals + [0.0] * (4 - len(vals)))
