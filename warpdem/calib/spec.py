"""The model specification: a TOML file that maps every measured condition (test, moisture, ...) to
a simulation: the procedure of the test, the baseline parameters (numbers or expressions in the
conditions and in free coefficients), and the enabled effects with their parameters.

.. code-block:: toml

    [model]
    fidelity = "smoke"          # preset of warpdem.procedures
    seeds = 2                   # simulations per condition (their scatter is u_sim)
    effect_files = ["my_effect.py"]   # a user's own effects, registered on load

    sim_sd = { angle_deg = 4.0 }    # prior seed scatter of a response, every test's (optional)

    [tests.cylinder_lift]
    procedure = "warpdem.procedures.cylinder_lift:run_for_runner"
    responses = { angle_deg = "angle_deg" }   # measured response -> result field
    sim_sd = { angle_deg = 3.1 }    # this test's prior seed scatter (before [model].sim_sd)

    [parameters]                # the procedures' parameters (warpdem.procedures.PAPER_FACTORS)
    static_friction_stalk_stalk = "mu0 + mu1 * (moisture - 40) / 10"
    rolling_friction_stalk_stalk = 0.075
    rolling_friction_stalk_steel = "interp(moisture, [26.47, 52.13], [0.068, 0.074])"

    [free]                      # the coefficients a calibration fits
    mu0 = { value = 0.40, bounds = [0.2, 0.8], step = 0.05 }

    [[effects]]                 # enabled effects: parameters as numbers or expressions
    name = "liquid_bridge"
    bridge_volume = "vb * moisture / 100"

    [[effects]]                 # a property law acts on one material: "stalk" unless it names one
    name = "moisture_density"
    swelling = 0.3
    material = "stalk"

A ``[tests.NAME]`` table of a test warpdem knows (:data:`warpdem.procedures.registry.TESTS`:
``cylinder_lift``, ``plate_draw``, ``throw_test``, ``drop_test``) may leave out ``procedure`` and
``responses``: they default to the test's; a specification without ``[tests]`` simulates them all.

Expressions may use the condition columns (``moisture``, ...), the free coefficients, numbers,
``+ - * / **``, ``min max abs sqrt exp log tanh`` and ``interp(x, [xs], [ys])``; nothing else.
Every condition the specification reads (those names, and ``moisture`` for a moisture law) must be
a column of the measurements it is evaluated with, or it is refused then
(:func:`~warpdem.calib.spec_check.check_measured_conditions`). In ``[[effects]]`` the key
``material`` is a material's name, not an expression.

Reading and checking a file: :mod:`warpdem.calib.spec_read` (:func:`load_spec`). Every simulation
goes through :mod:`warpdem.run` (cache, resume): the run's procedure is
:func:`warpdem.calib.runner.run_condition`, an adapter that calls the test's procedure with the
parameters, the enabled effects and the test conditions (the procedures' ``effects=`` and ``conditions=``).

A run's request holds only what its simulation uses: the conditions are left out of it when no
enabled effect is a property law (contact and body terms get their parameters already resolved
for the condition), so two conditions that simulate the same thing (the baseline, without
moisture-dependent effects, at two moistures) share one cached run.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from warpdem.calib.expressions import Expression
from warpdem.calib.spec_check import import_procedure_file, procedure_file
from warpdem.calib.spec_toml import dump_toml
from warpdem.errors import InputError

__all__ = [
    "Expression",
    "Free",
    "EffectSpec",
    "TestSpec",
    "ModelSpec",
    "load_spec",  # noqa: F822 (from warpdem.calib.spec_read, through __getattr__ below)
    "run_condition",  # noqa: F822 (from warpdem.calib.runner)
    "Evaluator",  # noqa: F822 (from warpdem.calib.evaluator)
    "Point",  # noqa: F822
    "pooled_sim_uncertainty",  # noqa: F822
]


@dataclass(frozen=True)
class Free:
    """A free coefficient: its current value, bounds and finite-difference step."""

    name: str
    value: float
    bounds: tuple[float, float] = (-math.inf, math.inf)
    step: float | None = None
    """Finite-difference step; None: 5 % of the bounds' width (or of |value|, or 1e-3)."""
    unit: str = ""

    def fd_step(self) -> float:
        if self.step:
            return float(self.step)
        lo, hi = self.bounds
        if math.isfinite(lo) and math.isfinite(hi):
            return 0.05 * (hi - lo)
        return 0.05 * abs(self.value) or 1e-3


@dataclass(frozen=True)
class EffectSpec:
    """An enabled effect: its registered name and its parameters (expressions)."""

    name: str
    params: dict[str, Expression] = field(default_factory=dict)
    material: str | None = None
    """The material a property law acts on (its ``material`` key); None: the law's default,
    ``warpdem.effects.materials.DEFAULT_MATERIAL`` ("stalk")."""

    def resolve(self, env: dict[str, float]) -> dict[str, float]:
        return {k: e(env) for k, e in self.params.items()}


@dataclass(frozen=True)
class TestSpec:
    """How one test is simulated: its procedure and its responses (measured name -> result field),
    and parameters that hold for this test only."""

    name: str
    procedure: str
    responses: dict[str, str]
    parameters: dict[str, Expression] = field(default_factory=dict)


@dataclass
class ModelSpec:
    """A parsed model specification (see the module docstring)."""

    path: Path | None
    tests: dict[str, TestSpec]
    parameters: dict[str, Expression]
    free: dict[str, Free]
    effects: list[EffectSpec]
    fidelity: str = "smoke"
    fidelity_overrides: dict[str, float] = field(default_factory=dict)
    """Changes to the fidelity preset (:class:`warpdem.procedures.Fidelity` fields, e.g. the
    cotton-stalk study's quick: ``{ clump_count = 200, rayleigh_fraction = 0.3 }``); part of every
    run's request, so of its cache key."""
    seeds: int = 2
    base_seed: int = 0
    device: str = "cpu"
    executor: str | None = None
    workers: int | None = None
    cache: str | None = None
    scheduler: str | None = None
    """Address of a Dask scheduler (``tcp://host:8786``): the runs go to that cluster (executor
    ``dask``); the commands' ``--scheduler``."""
    effect_files: list[str] = field(default_factory=list)
    sim_sd: dict[str, float] = field(default_factory=dict)
    """Prior simulation scatter: the sd of one run between seeds, measured beforehand, keyed
    ``"test.response"`` (a test's own, from ``[tests.NAME].sim_sd``) or ``"response"`` (every
    test's, from ``[model].sim_sd``); the first wins (:meth:`sim_sd_of`). Used alone when no
    condition has two seeds; with ``sim_sd_dof`` > 0 it also enters every pooled estimate as a
    prior worth that many degrees of freedom."""
    sim_sd_dof: int = 0
    """Weight of the ``sim_sd`` prior in degrees of freedom (0: only when nothing else is known)."""
    candidates: dict[str, dict] = field(default_factory=dict)
    """``[candidates.NAME]`` tables: how diagnosis parametrises a candidate (see diagnose)."""
    waterfall: list[dict] = field(default_factory=list)
    """Error after each calibration step (written by ``warpdem calibrate``)."""
    extra: dict = field(default_factory=dict)
    """Other top-level tables (``[synth]``, ``[diagnose]``), kept as read."""

    # -- conveniences ----------------------------------------------------------------------------
    def sim_sd_of(self, test: str, response: str) -> float | None:
        """The prior seed scatter of ``response`` in ``test``: the test's own, else the response's."""
        return sim_sd_lookup(self.sim_sd, test, response)

    def values(self) -> dict[str, float]:
        return {k: f.value for k, f in self.free.items()}

    def with_values(self, values: dict[str, float]) -> ModelSpec:
        out = copy.copy(self)
        out.free = {k: replace(f, value=float(values.get(k, f.value))) for k, f in self.free.items()}
        return out

    def with_effect(self, effect: EffectSpec, free: list[Free] = ()) -> ModelSpec:
        """A copy with ``effect`` enabled (replacing one of the same name) and ``free`` added."""
        out = copy.copy(self)
        out.effects = [e for e in self.effects if e.name != effect.name] + [effect]
        out.free = dict(self.free) | {f.name: f for f in free}
        return out

    def cache_root(self) -> Path:
        if self.cache:
            p = Path(self.cache)
            return p if p.is_absolute() or self.path is None else self.path.parent / p
        return (self.path.parent if self.path else Path.cwd()) / "runs"

    def load_effect_files(self) -> list[str]:
        from warpdem import effects

        names = []
        for f in self.resolved_effect_files():
            names += [e.name for e in effects.load_file(f)]
        return names

    def resolved_effect_files(self) -> list[Path]:
        base = self.path.parent if self.path else Path.cwd()
        return [Path(f) if Path(f).is_absolute() else base / f for f in self.effect_files]

    def request(
        self, test: str, conditions: dict[str, float], values: dict[str, float] | None = None
    ) -> dict:
        """The simulation of one condition: ``{test, procedure, conditions, parameters, effects}``."""
        if test not in self.tests:
            raise InputError(
                f"{self._name()}: the measurements have test {test!r}, which the specification does not "
                f"simulate (it has [tests.{'], [tests.'.join(self.tests)}])"
            )
        t = self.tests[test]
        env = {k: float(v) for k, v in conditions.items()} | self.values() | dict(values or {})
        params = {k: e(env) for k, e in (self.parameters | t.parameters).items()}
        effects = [
            {"name": e.name, "params": e.resolve(env)} | ({"material": e.material} if e.material else {})
            for e in self.effects
        ]
        conds = {k: float(v) for k, v in conditions.items() if not _isnan(v)}
        own = procedure_file(t.procedure, self.path.parent if self.path else None)
        reads = _reads_conditions(self.effects, _procedure_function(t.procedure, own))
        out = {
            "test": test,
            "procedure": t.procedure,
            # only what the simulation reads: property laws read the conditions, nothing else does
            "conditions": conds if reads else {},
            "parameters": params,
            "effects": effects,
        }
        if self.fidelity_overrides:
            out["fidelity_overrides"] = dict(self.fidelity_overrides)
        if own is not None:  # a module of the spec's folder: its code is part of the run's key
            out["procedure_file"] = [str(own.resolve()), _file_digest(own)]
        out.update(getattr(t, "request_items", dict)())  # a scene test's scene (warpdem.calib.scene_test)
        return out

    def _name(self) -> str:
        return str(self.path) if self.path else "model specification"

    # -- writing ---------------------------------------------------------------------------------
    def to_toml(self) -> str:
        model = {
            "fidelity": self.fidelity,
            **({"fidelity_overrides": dict(self.fidelity_overrides)} if self.fidelity_overrides else {}),
            "seeds": self.seeds,
            "base_seed": self.base_seed,
            "device": self.device,
        }
        for k in ("executor", "workers", "cache", "scheduler"):
            if getattr(self, k) is not None:
                model[k] = getattr(self, k)
        if self.effect_files:
            model["effect_files"] = list(self.effect_files)
        shared = {k: v for k, v in self.sim_sd.items() if "." not in k}
        if shared:
            model["sim_sd"] = shared
        if self.sim_sd_dof:
            model["sim_sd_dof"] = int(self.sim_sd_dof)
        doc: dict[str, Any] = {"model": model, "tests": {}}
        for t in self.tests.values():
            entry = {"procedure": t.procedure, "responses": dict(t.responses)}
            entry = t.toml_entry() if hasattr(t, "toml_entry") else entry  # a scene test (calib.scene_test)
            own = {r: self.sim_sd[f"{t.name}.{r}"] for r in t.responses if f"{t.name}.{r}" in self.sim_sd}
            if own:
                entry["sim_sd"] = own
            if t.parameters:
                entry["parameters"] = {k: e.to_toml() for k, e in t.parameters.items()}
            doc["tests"][t.name] = entry
        doc["parameters"] = {k: e.to_toml() for k, e in self.parameters.items()}
        free = {}
        for f in self.free.values():
            item = {"value": f.value}
            if math.isfinite(f.bounds[0]) or math.isfinite(f.bounds[1]):
                item["bounds"] = list(f.bounds)
            if f.step:
                item["step"] = f.step
            if f.unit:
                item["unit"] = f.unit
            free[f.name] = item
        doc["free"] = free
        if self.candidates:
            doc["candidates"] = self.candidates
        doc |= self.extra
        if self.effects:
            doc["effects"] = [
                {"name": e.name}
                | {k: x.to_toml() for k, x in e.params.items()}
                | ({"material": e.material} if e.material else {})
                for e in self.effects
            ]
        if self.waterfall:
            doc["waterfall"] = self.waterfall
        return dump_toml(doc)

    def write(self, path: str | Path) -> Path:
        from warpdem.io.records import write_atomically

        return write_atomically(path, self.to_toml())


def _worker_died(record) -> bool:
    return str(record.error or "").startswith("WorkerDied")


def _procedure_function(name: str, file: Path | None):
    """The function a test's procedure names (from ``file``, a module of the specification's
    folder, when given), or None when it cannot be resolved here (then it reads the conditions)."""
    from warpdem.procedures.registry import resolve_procedure

    try:
        return import_procedure_file(name, file) if file is not None else resolve_procedure(name)
    except Exception:  # noqa: BLE001 - not resolvable here: the safe answer, it reads them
        return None


def _reads_conditions(effects, fn) -> bool:
    """Whether a simulation of the procedure function ``fn`` with ``effects`` reads the test
    conditions: always, unless the function reads them only through its effects
    (:func:`warpdem.procedures.registry.conditions_via_effects`: the procedures of
    :func:`~warpdem.procedures.run.procedure_runner`, the tests of ``TESTS`` among them, the scene
    tests, and those declared so); then only when a property law is enabled (it applies itself for
    the condition, e.g. the moisture; contact and body terms get numbers already resolved for it).
    An effect not registered counts as reading."""
    from warpdem import effects as registry
    from warpdem.procedures.registry import conditions_via_effects

    if not conditions_via_effects(fn):
        return True
    for e in effects:
        try:
            if registry.get(e.name).kind == "property":
                return True
        except Exception:  # noqa: BLE001 - unknown here: keep the conditions (safe)
            return True
    return False


def _isnan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def sim_sd_lookup(sim_sd: dict, test: str, response: str) -> float | None:
    """``sim_sd["test.response"]``, else ``sim_sd["response"]``, else None (see ModelSpec.sim_sd)."""
    v = sim_sd.get(f"{test}.{response}")
    return sim_sd.get(response) if v is None else v


def _file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


_ELSEWHERE = {
    "Point": "warpdem.calib.evaluator",
    "Evaluator": "warpdem.calib.evaluator",
    "pooled_sim_uncertainty": "warpdem.calib.evaluator",
    "load_spec": "warpdem.calib.spec_read",
    "spec_from_dict": "warpdem.calib.spec_read",
    "run_condition": "warpdem.calib.runner",
}
"""Names of the specification's API that live in the modules built on this one (which import it):
the evaluator, the TOML reader, the runs' adapter."""


def __getattr__(name: str):
    """The names of :data:`_ELSEWHERE`, imported on first use, so ``from warpdem.calib.spec import
    Evaluator, load_spec, run_condition`` keeps working."""
    if name in _ELSEWHERE:
        return getattr(importlib.import_module(_ELSEWHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
