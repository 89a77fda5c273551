"""Test procedures of the cotton-stalk paper, run end to end and measured: the cylinder-lifting and
the plate-drawing angle-of-repose tests, with their fidelity presets and the paper's materials.

- :func:`run_cylinder_lift`, :func:`run_plate_draw`: one run (one replicate) each, writing a run
  folder (``frames.npz``, ``angle.png``, ``result.json``); their rigs are the USD assets
  ``assets/cylinder_lift.usda`` and ``plate_draw.usda`` (``scene=`` a user's file), run by the stage
  runner of :mod:`warpdem.procedures.rig` (which also runs a rig as written:
  :func:`~warpdem.procedures.rig.run_scene`, ``warpdem simulate``);
- :func:`~warpdem.procedures.drop_test.run_drop_test`, :func:`~warpdem.procedures.throw_test.run_throw_test`:
  the restitution and flight tests; their rigs are ``assets/drop_test.usda`` and ``throw_test.usda``,
  run by the same stage runner (their one free-flight stage: :mod:`warpdem.procedures.rig_flight`);
- :func:`run_replicates`: the fidelity's replicates of either, with different seeds;
- :data:`PRESETS`, :class:`Fidelity`, :func:`get_fidelity`: ``smoke``, ``quick`` (default), ``paper``;
- :func:`warpdem.procedures.stages.settle`: run until the kinetic energy per clump is below a
  threshold, with a time cap (:mod:`warpdem.procedures.stages`; the run skeleton every procedure
  shares is :mod:`warpdem.procedures.run`);
- :func:`stalk_scene`, :func:`resolve_parameters`, :data:`PAPER_FACTORS`: materials and parameters.
"""

import importlib

_WHERE = {
    "CylinderRig": "warpdem.procedures.cylinder_lift",
    "LiftResult": "warpdem.procedures.cylinder_lift",
    "run_cylinder_lift": "warpdem.procedures.cylinder_lift",
    "PlateRig": "warpdem.procedures.plate_draw",
    "PlateDrawResult": "warpdem.procedures.plate_draw",
    "run_plate_draw": "warpdem.procedures.plate_draw",
    "PRESETS": "warpdem.fidelity",
    "Fidelity": "warpdem.fidelity",
    "ReplicateSummary": "warpdem.procedures.fidelity",
    "get_fidelity": "warpdem.fidelity",
    "run_replicates": "warpdem.procedures.fidelity",
    "SettleResult": "warpdem.procedures.stages",
    "SettleWarning": "warpdem.procedures.stages",
    "rest_energy_scale": "warpdem.procedures.stages",
    "PAPER_FACTORS": "warpdem.procedures.stalks",
    "centre_parameters": "warpdem.procedures.stalks",
    "coded_parameters": "warpdem.procedures.stalks",
    "resolve_parameters": "warpdem.procedures.stalks",
    "stalk_scene": "warpdem.procedures.stalks",
    "stalk_templates": "warpdem.procedures.stalks",
}
"""Each name of the package -> its module, imported on first use (PEP 562): importing one
module of the package (the registry a run worker resolves procedures with) does not import them all."""


__all__ = list(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'warpdem.procedures' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
