"""The cotton-stalk paper's materials, pair parameters and clump templates, as a scene factory.

Source: ``docs/paper.md`` (Table 1 materials, Table 2 factor ranges, Table 3
coding). Every test procedure builds its particles here, so a parameter set means the same thing in
the cylinder-lifting and the plate-drawing test.

* **stalk**: density 1170 kg/m^3 (Table 2 centre; the factor ``density``), Poisson 0.35, shear modulus
  0.69 GPa (Table 1; a fidelity preset may lower it, which sets the time step, and says so).
* **steel** (Q235): 7850 kg/m^3, Poisson 0.30, shear modulus 79.4 GPa (Table 1).
* **pieces**: 10 mm spheres in a row (:meth:`warpdem.clumps.ClumpTemplate.stalk`, half-overlapping),
  cut lengths 30, 35, 40, 45, 50 mm, 20 % each.
* **pairs**: the seven factors of Table 2 (x0..x6), centre values by default. Names are the paper's
  factor names in snake case; the codes ``x0`` .. ``x6`` are accepted as aliases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from warpdem.clumps import ClumpTemplate
from warpdem.errors import SceneError
from warpdem.scene import Material, Scene, SolverSettings
from warpdem.stalk_constants import STALK_DIAMETER, STALK_LENGTHS, STALK_POISSON, STALK_SHEAR_MODULUS, STEEL

__all__ = [
    "PaperFactor",
    "PAPER_FACTORS",
    "FACTOR_ALIASES",
    "STALK_DIAMETER",
    "STALK_LENGTHS",
    "STALK_POISSON",
    "STALK_SHEAR_MODULUS",
    "STEEL",
    "centre_parameters",
    "coded_parameters",
    "resolve_parameters",
    "stalk_templates",
    "add_stalk_materials",
    "stalk_scene",
]


@dataclass(frozen=True)
class PaperFactor:
    """One factor of the paper's Table 2: its code, levels and physically allowed range."""

    name: str
    """Parameter name used by the procedures (the paper's factor name, snake case)."""
    code: str
    """The paper's code (x0 .. x6)."""
    low: float
    """Level -1 (Table 2) [unit]."""
    centre: float
    """Level 0 [unit]."""
    high: float
    """Level +1 [unit]."""
    unit: str
    """SI unit ("" for dimensionless)."""
    minimum: float
    """Smallest value accepted [unit]."""
    maximum: float
    """Largest value accepted [unit]."""
    min_inclusive: bool = True
    """Whether ``minimum`` itself is accepted."""

    def allowed(self) -> str:
        lo = "[" if self.min_inclusive else "("
        unit = f" {self.unit}" if self.unit else ""
        return (
            f"a number in {lo}{self.minimum:g}, {self.maximum:g}]{unit} "
            f"(paper's range {self.low:g}..{self.high:g}, centre {self.centre:g})"
        )


PAPER_FACTORS: dict[str, PaperFactor] = {
    f.name: f
    for f in (
        # Density is SI here; the paper's g/cm^3 times 1000. Range limits catch a value in g/cm^3.
        PaperFactor("density", "x0", 1060.0, 1170.0, 1280.0, "kg/m^3", 100.0, 20000.0),
        PaperFactor("rolling_friction_stalk_stalk", "x1", 0.05, 0.075, 0.10, "", 0.0, 1.0),
        PaperFactor("static_friction_stalk_stalk", "x2", 0.30, 0.45, 0.60, "", 0.0, 2.0),
        PaperFactor("restitution_stalk_stalk", "x3", 0.30, 0.50, 0.70, "", 0.0, 1.0, False),
        PaperFactor("rolling_friction_stalk_steel", "x4", 0.05, 0.075, 0.10, "", 0.0, 1.0),
        PaperFactor("static_friction_stalk_steel", "x5", 0.30, 0.45, 0.60, "", 0.0, 2.0),
        PaperFactor("restitution_stalk_steel", "x6", 0.30, 0.50, 0.70, "", 0.0, 1.0, False),
    )
}
"""The paper's seven factors (Table 2), in the order x0 .. x6."""

FACTOR_ALIASES = MappingProxyType({f.code: f.name for f in PAPER_FACTORS.values()})
"""The paper's codes (x0 .. x6) -> parameter names."""


def centre_parameters() -> dict[str, float]:
    """The centre of Table 2: every factor at level 0."""
    return {name: f.centre for name, f in PAPER_FACTORS.items()}


def coded_parameters(levels) -> dict[str, float]:
    """Actual values of a row of coded levels (x0 .. x6, each -1 .. +1 or beyond), e.g. a row of
    the paper's Plackett–Burman Table 5: ``coded_parameters(PB12_PAPER_TABLE5[4])`` is run 5."""
    levels = list(levels)
    if len(levels) != len(PAPER_FACTORS):
        raise SceneError("coded levels", levels, f"must hold {len(PAPER_FACTORS)} values (x0 .. x6)")
    out = {}
    for lev, f in zip(levels, PAPER_FACTORS.values()):
        lev = float(lev)
        exact = {-1.0: f.low, 0.0: f.centre, 1.0: f.high}  # the table's own values, no rounding
        out[f.name] = exact.get(lev, f.centre + lev * 0.5 * (f.high - f.low))
    return resolve_parameters(out)


def resolve_parameters(params: dict | None) -> dict[str, float]:
    """The full parameter set: Table 2's centre, overridden by ``params`` (names or x0..x6 codes).

    Raises :class:`SceneError` naming the field for an unknown name, a name given twice (as name and
    code), a non-number or a value outside the factor's physical range.
    """
    out = centre_parameters()
    if params is None:
        return out
    if not isinstance(params, dict):
        raise SceneError("params", params, "must be a dict of parameter name -> value")
    seen: dict[str, str] = {}
    for key, value in params.items():
        name = FACTOR_ALIASES.get(key, key)
        if name not in PAPER_FACTORS:
            raise SceneError(
                f"params.{key}",
                value,
                f"is not a parameter: expected one of {list(PAPER_FACTORS)} (or {list(FACTOR_ALIASES)})",
            )
        if name in seen:
            raise SceneError(f"params.{key}", value, f"is given twice (also as {seen[name]!r})")
        seen[name] = key
        f = PAPER_FACTORS[name]
        field = f"params.{key}"
        if isinstance(value, bool):
            raise SceneError(field, value, f.allowed())
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise SceneError(field, value, f.allowed()) from None
        below = v < f.minimum if f.min_inclusive else v <= f.minimum
        if not math.isfinite(v) or below or v > f.maximum:
            hint = "density is in kg/m^3: the paper's 1.17 g/cm^3 is 1170" if name == "density" else ""
            raise SceneError(field, value, f.allowed(), hint)
        out[name] = v
    return out


def stalk_templates(diameter: float = STALK_DIAMETER, spacing: float | None = None) -> list[ClumpTemplate]:
    """One clump template per cut length (30..50 mm), spheres of ``diameter`` [m] in a row."""
    return [ClumpTemplate.stalk(length, diameter, spacing) for length in STALK_LENGTHS]


def add_stalk_materials(scene: Scene, params: dict, shear_modulus: float = STALK_SHEAR_MODULUS) -> None:
    """Materials "stalk" and "steel" and their three pairs (steel never meets steel).

    ``params`` is a full set from :func:`resolve_parameters`; ``shear_modulus`` [Pa] of the stalk."""
    scene.add_material(
        Material("stalk", params["density"], STALK_POISSON, shear_modulus=float(shear_modulus))
    )
    scene.add_material(Material("steel", **STEEL))
    scene.set_interaction(
        "stalk",
        "stalk",
        friction=params["static_friction_stalk_stalk"],
        rolling_friction=params["rolling_friction_stalk_stalk"],
        restitution=params["restitution_stalk_stalk"],
    )
    scene.set_interaction(
        "stalk",
        "steel",
        friction=params["static_friction_stalk_steel"],
        rolling_friction=params["rolling_friction_stalk_steel"],
        restitution=params["restitution_stalk_steel"],
    )


def stalk_scene(
    params: dict | None = None,
    *,
    shear_modulus: float = STALK_SHEAR_MODULUS,
    seed: int = 0,
    rolling_model: str = "standard",
    rayleigh_fraction: float = 0.2,
    max_overlap_fraction: float = 0.25,
) -> tuple[Scene, list[int]]:
    """A scene with the stalk and steel materials, their pairs and the five stalk templates; no
    bodies or walls yet. Returns ``(scene, template indices)``. Time step: ``rayleigh_fraction`` of
    the Rayleigh time of the stalk spheres (EDEM's 20 % by default); ``max_overlap_fraction``: the
    runaway guard of :class:`~warpdem.scene.SolverSettings`."""
    full = resolve_parameters(params)
    settings = SolverSettings(
        rolling_model=rolling_model,
        rayleigh_fraction=rayleigh_fraction,
        max_overlap_fraction=max_overlap_fraction,
    )
    scene = Scene(settings=settings, seed=seed)
    add_stalk_materials(scene, full, shear_modulus)
    return scene, [scene.add_template(t) for t in stalk_templates()]
