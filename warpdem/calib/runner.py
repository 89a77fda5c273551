"""The procedure of every calibration run (:func:`run_condition`): the adapter between a model
specification's request for one measured condition (:meth:`warpdem.calib.spec.ModelSpec.request`)
and the test's procedure, which it calls with the parameters, the enabled effects and the
conditions.

A run's code version hashes this module and the calibration modules it imports
(:func:`warpdem.run.code_version.closure_files`), so an edit of the adapter gives new runs by
itself: no version number to bump."""

from __future__ import annotations

import contextlib

from warpdem.calib.spec_check import import_procedure_file

__all__ = ["run_condition"]


def run_condition(params: dict, fidelity: str, seed: int, out_dir, device: str) -> dict:
    """The :class:`warpdem.run.RunSpec` procedure of one measured condition.

    ``params``: :meth:`ModelSpec.request`'s dict plus ``effect_files`` ([path, digest] pairs).
    Calls the test's procedure (a ``run_for_runner`` of :mod:`warpdem.procedures`, found by
    :func:`warpdem.procedures.registry.resolve_procedure`, or a module of the specification's
    folder from its file) with the parameters and the keys ``effects`` and ``conditions``, which
    the procedure enables on its scene and records. A procedure declared to take the whole request
    (:func:`warpdem.procedures.registry.declare_whole_request`: a scene test, a study's own
    procedure that handles effects itself) gets the request instead."""
    from warpdem import effects as registry
    from warpdem.procedures.registry import resolve_procedure, takes_whole_request

    for path, _digest in params.get("effect_files", []):
        registry.load_file(path)
    if params.get("procedure_file"):  # a module of the spec's folder, loaded from its file
        proc = import_procedure_file(params["procedure"], params["procedure_file"][0])
    else:
        proc = resolve_procedure(params["procedure"])
    if params.get("fidelity_overrides"):
        from warpdem.fidelity import with_overrides

        fidelity = with_overrides(fidelity, params["fidelity_overrides"])
    if takes_whole_request(proc):
        return proc(params, fidelity, seed, out_dir, device)
    conditions = params.get("conditions", {})
    effects = params.get("effects", [])
    runner_params = dict(params.get("parameters", {}))
    if conditions:
        runner_params["conditions"] = dict(conditions)
    with contextlib.ExitStack() as held:
        if effects:
            runner_params["effects"] = [
                {"name": _law_name(e, held), "params": dict(e["params"])} for e in effects
            ]
        result = proc(runner_params, fidelity, seed, out_dir, device)
    result = dict(result)
    result["calib_effects"] = params.get("effects", [])
    result["calib_conditions"] = conditions
    return result


def _law_name(effect: dict, held: contextlib.ExitStack) -> str:
    """The registered name a run enables for ``effect`` (a request's entry): a property law that
    names its material is its copy acting on that material, registered while ``held`` is
    (:func:`warpdem.effects.materials.registered_on`)."""
    if not effect.get("material"):
        return effect["name"]
    from warpdem.effects.materials import registered_on

    return held.enter_context(registered_on(effect["name"], effect["material"]))
