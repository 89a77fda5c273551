"""The tests warpdem simulates out of the box, and how a procedure is found by its name.

- :data:`TESTS`: test name -> :class:`Test` (its procedure, its responses, one line on what it
  is): the defaults of a model specification's ``[tests.NAME]``
  table (:mod:`warpdem.calib.spec_read`; a specification without ``[tests]`` simulates them all);
- :func:`resolve_procedure`: the function a ``"package.module:function"`` string names, imported
  once per process: what every run calls (:mod:`warpdem.run.worker`) and what a calibration
  resolves (the specification's checks, :func:`warpdem.calib.runner.run_condition`);
- what a procedure function declares of itself, keyed by the function object (so two
  specifications' ``rig.py`` with the same ``rig:run``, or a module edited and loaded again, are
  never confused in one process):

  * :func:`declare_conditions_via_effects`: it reads the test conditions only through the property
    laws of its effects. Then :mod:`warpdem.calib` leaves the conditions out of a run's request when
    no property law is enabled, so two conditions that simulate the same thing share a run. Every
    procedure made by :func:`warpdem.procedures.run.procedure_runner` declares it (the four tests
    of :data:`TESTS` among them), as do the USD scene tests; any other procedure does not (the safe
    default: the conditions stay in every run's key).
  * :func:`declare_whole_request`: it takes a calibration run's whole request
    (:func:`warpdem.calib.runner.run_condition`).

This module is part of the procedures, below the run store and the calibration (it imports
neither): :mod:`warpdem.run` imports it when a run resolves its procedure, and :mod:`warpdem.calib`
reads it.
"""

from __future__ import annotations

import importlib
import re
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

from warpdem.errors import InputError

__all__ = [
    "Test",
    "TESTS",
    "resolve_procedure",
    "conditions_via_effects",
    "declare_conditions_via_effects",
    "declare_whole_request",
    "takes_whole_request",
]

_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")
_EXAMPLE = "warpdem.procedures.cylinder_lift:run_for_runner"


@dataclass(frozen=True)
class Test:
    """A test warpdem can simulate: what a specification's ``[tests.NAME]`` table defaults to."""

    name: str
    """The test's name (a specification's ``[tests.NAME]``, a measurement's ``test`` column)."""
    procedure: str
    """Its procedure, ``"package.module:function"`` (a :class:`warpdem.run.RunSpec` procedure)."""
    responses: dict[str, str] = field(default_factory=dict)
    """Measured response -> the field of the procedure's result that simulates it."""
    description: str = ""
    """What the test is, in one line."""

    def resolve(self) -> Callable:
        """The procedure's function (:func:`resolve_procedure`)."""
        return resolve_procedure(self.procedure, f"TESTS[{self.name!r}].procedure")


TESTS: dict[str, Test] = {
    t.name: t
    for t in (
        Test(
            "cylinder_lift",
            "warpdem.procedures.cylinder_lift:run_for_runner",
            {"angle_deg": "angle_deg"},
            description="the paper's cylinder-lifting test: angle of repose of the pile a lifted tube leaves",
        ),
        Test(
            "plate_draw",
            "warpdem.procedures.plate_draw:run_for_runner",
            {"angle_deg": "angle_deg"},
            description="the plate-drawing test: angle of the slope left in a box whose front plate is drawn",
        ),
        Test(
            "throw_test",
            "warpdem.procedures.throw_test:run_for_runner",
            {"throw_distance_m": "throw_distance_m"},
            description="the throw test: mean touchdown distance of pieces launched like a thrower's",
        ),
        Test(
            "drop_test",
            "warpdem.procedures.drop_test:run_for_runner",
            {"restitution_stalk": "restitution_stalk", "restitution_steel": "restitution_steel"},
            description="the drop test: apparent restitution of pieces dropped on a stalk and a steel plate",
        ),
    )
}
"""The tests warpdem simulates out of the box, by name."""

_RESOLVED: dict[str, Callable] = {}
_VIA_EFFECTS: weakref.WeakSet = weakref.WeakSet()
_WHOLE_REQUEST: weakref.WeakSet = weakref.WeakSet()


def resolve_procedure(name, where: str = "procedure") -> Callable:
    """The function the procedure string ``name`` (``"package.module:function"``) names, its module
    imported once per process. ``where`` names the field in the errors: InputError when ``name`` is
    not such a string or its module has no such function; the module's own error (a missing module,
    one that fails on import) as it is raised, so its cause shows. What a procedure may be (where
    it may come from) is its caller's to check: :func:`warpdem.calib.spec_check.check_procedure`."""
    fn = _RESOLVED.get(name) if isinstance(name, str) else None
    if fn is not None:
        return fn
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(
            f'{where} = {name!r} is not allowed: expected "package.module:function", e.g. "{_EXAMPLE}"'
        )
    module_name, _, func_name = name.partition(":")
    fn = getattr(importlib.import_module(module_name), func_name, None)
    if not callable(fn):
        raise InputError(
            f"{where} = {name!r} is not allowed: module {module_name!r} has no function {func_name!r}"
        )
    _RESOLVED[name] = fn
    return fn


def declare_conditions_via_effects(fn: Callable) -> Callable:
    """Declare that the procedure function ``fn`` reads the test conditions only through the
    property laws of its effects (it never reads ``params["conditions"]`` itself); returns ``fn``,
    so it also decorates. Its module declares it when it defines it."""
    _VIA_EFFECTS.add(_procedure_function(fn, "declare_conditions_via_effects"))
    return fn


def declare_whole_request(fn: Callable) -> Callable:
    """Declare that the procedure function ``fn`` takes a calibration run's whole request
    (parameters, effects, conditions: :func:`warpdem.calib.runner.run_condition` calls it with it)
    instead of the parameters with the effects and conditions folded in: a procedure that enables
    the effects and reads the conditions itself (a USD scene test, a study's stand-in). Returns
    ``fn``, so it also decorates."""
    _WHOLE_REQUEST.add(_procedure_function(fn, "declare_whole_request"))
    return fn


def conditions_via_effects(fn: Callable | None) -> bool:
    """Whether the procedure function ``fn`` is declared to read the test conditions only through
    its effects (:func:`declare_conditions_via_effects`); False for None (not resolvable: safe)."""
    return fn is not None and fn in _VIA_EFFECTS


def takes_whole_request(fn: Callable | None) -> bool:
    """Whether the procedure function ``fn`` is declared to take the whole request
    (:func:`declare_whole_request`)."""
    return fn is not None and fn in _WHOLE_REQUEST


def _procedure_function(fn, where: str) -> Callable:
    if not callable(fn) or isinstance(fn, (str, bytes)):
        raise InputError(
            f"{where}({fn!r}) is not allowed: it takes the procedure's function (e.g. as a decorator, "
            f"@{where}), not its name"
        )
    return fn
