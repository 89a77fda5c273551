"""The cotton-stalk paper's piece and steel (``docs/paper.md``, section 2.1 and Table 1): the
numbers the procedures' scene factory (:mod:`warpdem.procedures.stalks`), the USD assets
(:mod:`warpdem.usd.assets`) and the fidelity presets (:mod:`warpdem.fidelity`) share, in one place
below all three."""

from __future__ import annotations

from types import MappingProxyType

__all__ = ["STALK_DIAMETER", "STALK_LENGTHS", "STALK_POISSON", "STALK_SHEAR_MODULUS", "STEEL"]

STALK_DIAMETER = 0.010
"""Stalk piece diameter [m] (paper section 2.1; one sphere of the clump)."""
STALK_LENGTHS = (0.030, 0.035, 0.040, 0.045, 0.050)
"""Cut lengths [m], 20 % of the pieces each."""
STALK_POISSON = 0.35
"""Poisson's ratio of the stalk [-] (Table 1)."""
STALK_SHEAR_MODULUS = 0.69e9
"""Shear modulus of the stalk [Pa] (Table 1)."""
STEEL = MappingProxyType({"density": 7850.0, "poisson": 0.30, "shear_modulus": 79.4e9})
"""Q235 steel (Table 1): density [kg/m^3], Poisson [-], shear modulus [Pa]."""
