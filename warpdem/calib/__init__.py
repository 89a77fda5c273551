"""Compare a model with measurements, find the missing physical effect, add it and recalibrate
(``calibration.md`` §§2-5).

>>> from warpdem.calib import load_spec, load_measurements, compare, diagnose, calibrate
>>> spec, meas = load_spec("model.toml"), load_measurements("meas.csv").summary()
>>> print(compare(spec, meas).format_text())
>>> fit = calibrate(spec, meas); d = diagnose(fit.spec, meas); d.verdict, d.candidates[0]["effect"]
"""

from warpdem.calib.calibrate import Fit, calibrate, waterfall_step
from warpdem.calib.compare import Comparison, compare
from warpdem.calib.diagnose import CANDIDATE_FORMS, Candidate, Diagnosis, candidates_for, diagnose
from warpdem.calib.measurements import Measurements, load_measurements, summarize, write_measurements
from warpdem.calib.spec import EffectSpec, Evaluator, Free, ModelSpec, Point, load_spec, run_condition
from warpdem.calib.story import Story, design_calibrate, design_diagnose, run_story, secant_refit
from warpdem.calib.synth import synth

__all__ = [
    "Measurements",
    "load_measurements",
    "summarize",
    "write_measurements",
    "ModelSpec",
    "EffectSpec",
    "Free",
    "Point",
    "Evaluator",
    "load_spec",
    "run_condition",
    "Comparison",
    "compare",
    "Fit",
    "calibrate",
    "waterfall_step",
    "Candidate",
    "CANDIDATE_FORMS",
    "Diagnosis",
    "candidates_for",
    "diagnose",
    "synth",
    "Story",
    "run_story",
    "design_calibrate",
    "design_diagnose",
    "secant_refit",
]
