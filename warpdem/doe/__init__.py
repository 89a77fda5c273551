"""Design of experiments and response surfaces: designs, effects, Design-Expert style ANOVA,
inverse solving and the moisture → parameter composition (the paper's calibration chain, §1 of
``docs/calibration.md``)."""

from warpdem.doe.designs import (
    PB12_PAPER_TABLE5,
    Design,
    Factor,
    box_behnken,
    central_composite,
    code_matrix,
    decode_matrix,
    latin_hypercube,
    path_relative_errors,
    plackett_burman,
    steepest_ascent_path,
    stepped_path,
)
from warpdem.doe.effects import is_two_level, two_level_effects
from warpdem.doe.inverse import (
    InverseSolution,
    UnreachableTargetError,
    moisture_to_parameters,
    nearest_reachable,
    reachable_range,
    sample_level_set,
    solve_target,
)
from warpdem.doe.rsm import MODELS, ResponseSurface, fit_response_surface, model_terms, pure_error
from warpdem.doe.table import factors_from_frame, read_design_csv

__all__ = [
    "Factor",
    "Design",
    "PB12_PAPER_TABLE5",
    "plackett_burman",
    "box_behnken",
    "central_composite",
    "latin_hypercube",
    "steepest_ascent_path",
    "stepped_path",
    "path_relative_errors",
    "code_matrix",
    "decode_matrix",
    "two_level_effects",
    "is_two_level",
    "MODELS",
    "ResponseSurface",
    "fit_response_surface",
    "model_terms",
    "pure_error",
    "InverseSolution",
    "UnreachableTargetError",
    "reachable_range",
    "sample_level_set",
    "solve_target",
    "nearest_reachable",
    "moisture_to_parameters",
    "read_design_csv",
    "factors_from_frame",
]
