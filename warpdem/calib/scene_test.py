"""A calibration test that is a USD rig: a user's own rig without Python.

.. code-block:: toml

    [tests.my_lift]
    scene = "my_rig.usda"                       # beside the specification (or an absolute path)
    responses = { angle_deg = "angle_deg" }     # measured response -> the rig's result field

    [tests.my_lift.parameters]                  # the rig's settings by the paths --set takes
    "beads_beads.staticFriction" = "mu"
    "Beads.density" = 2500

The rig is a USD stage with a stage list and a measurement (``WarpDemStageAPI``,
``WarpDemMeasurementAPI``: :mod:`warpdem.usd.rig`; ``assets/cylinder_lift.usda`` is one, and a
copy of it edited is the quickest start). Each measured condition runs it as written
(:func:`warpdem.procedures.rig.run_scene`: its own materials, templates, walls, stages) with the
spec's parameters as ``--set`` overrides: a ``PRIM.ATTR`` name as ``warpdem simulate --set`` takes it,
or one of the paper's factors (``static_friction_stalk_stalk``, x0..x6 ...), which act on the rig's
one particle material and its pairs with itself and with the walls' materials
(:func:`warpdem.procedures.rig_load.setting_overrides`), so the spec's global ``[parameters]`` of the
paper's factors mean the same on a user's rig as on the packaged tests. The fidelity preset (and
``fidelity_overrides``) applies as to every rig: its modulus and time step, its piece count where it
is not the paper's 500, its caps (:mod:`warpdem.fidelity`).

The scene's content (with the layers it references) is part of every run's request (``scene``:
``[path, digest]``, :func:`warpdem.procedures.rig.scene_param`), so an edited rig gives new runs;
this module's code is part of their code version (the request names it as the procedure). Responses
are fields of the rig's result: ``angle_deg``, ``sd_deg``, ``heightmap_angle_deg``,
``heightmap_sd_deg``, ``methods_difference_deg``, and for a pile ``surface_angle_deg`` and
``pile_height_m``. Values of float attributes (the pairs' friction, restitution) are float32 in USD:
a parameter reaches the run rounded to 7 digits.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from warpdem.calib.spec import TestSpec
from warpdem.calib.spec_check import trust_procedures
from warpdem.errors import InputError
from warpdem.procedures.registry import declare_conditions_via_effects, declare_whole_request

__all__ = ["PROCEDURE", "SceneTestSpec", "scene_test_spec", "run_scene_test"]

PROCEDURE = "warpdem.calib.scene_test:run_scene_test"
"""The procedure a scene test's runs name (``warpdem.calib.runner.run_condition`` calls it)."""
_KEYS = ("scene", "responses", "parameters", "sim_sd")

trust_procedures(__name__)  # a spec may name this module's procedure (it runs USD, not Python)


@dataclass(frozen=True)
class SceneTestSpec(TestSpec):
    """A test whose simulation is a USD rig (:class:`~warpdem.calib.spec.TestSpec` with its scene)."""

    scene: str = ""
    """The scene as the specification gives it."""
    scene_file: str = ""
    """Its absolute path."""
    digest: str = ""
    """:func:`warpdem.usd.rig.scene_digest` of the file and its layers when the spec was loaded."""

    def request_items(self) -> dict:
        """What a run's request adds for the scene (part of its key): ``scene = [path, digest]``."""
        return {"scene": [self.scene_file, self.digest]}

    def toml_entry(self) -> dict:
        """The test's table when the specification is written back (``scene`` and ``responses``)."""
        return {"scene": self.scene, "responses": dict(self.responses)}


def scene_test_spec(name: str, table: dict, spec_path: Path | None, doc: dict | None = None) -> SceneTestSpec:
    """The :class:`SceneTestSpec` of ``[tests.<name>]`` (``table``, which has ``scene``), checked:
    the scene is a rig, the responses are its measurement's fields, the parameter names (the
    test's and the global ``[parameters]`` of ``doc``) are settings of the rig. InputError naming
    the file, the key, the value and what is allowed."""
    from warpdem.calib.expressions import Expression
    from warpdem.procedures.rig import load_description
    from warpdem.procedures.rig_load import check_settings

    where = str(spec_path) if spec_path else "model specification"

    def bad(key, value, allowed):
        return InputError(f"{where}: [tests.{name}].{key} = {value!r} is not allowed: {allowed}")

    extra = sorted(set(table) - set(_KEYS))
    if extra:
        both = "procedure" in extra
        hint = "; a scene test runs its scene: give procedure or scene, not both" if both else ""
        raise bad(extra[0], table[extra[0]], f"unknown key for a scene test; known: {list(_KEYS)}{hint}")
    scene = table["scene"]
    if not isinstance(scene, str) or not scene:
        raise bad("scene", scene, "expected the path of a USD rig (relative to the specification's folder)")
    file = Path(scene)
    if not file.is_absolute() and spec_path is not None:
        file = Path(spec_path).parent / file
    if not file.is_file():
        raise bad("scene", scene, f"no such file ({file})")
    try:
        desc, digest = load_description(file)
    except InputError as exc:
        raise bad("scene", scene, f"not a test rig that warpdem can run: {exc}") from None
    if desc.measurement is None:
        raise bad("scene", scene, "the rig has no measurement (WarpDemMeasurementAPI): it has no response")
    fields = desc.measurement.responses()  # the result fields its instrument gives
    resp = table.get("responses")
    if not isinstance(resp, dict) or not resp or not all(isinstance(v, str) for v in resp.values()):
        raise bad("responses", resp, 'expected a table like { angle_deg = "angle_deg" }')
    for k, v in resp.items():
        if v not in fields:
            what = f"not a field of the rig's {desc.measurement.instrument} result {list(fields)}"
            raise bad(f"responses.{k}", v, what)
    params = table.get("parameters", {})
    if not isinstance(params, dict):
        raise bad("parameters", params, "expected a table of the rig's settings (PRIM.ATTR = expression)")
    names = list(params) + list((doc or {}).get("parameters", {}) or {})
    try:
        check_settings(file, names)
    except InputError as exc:
        raise bad("parameters", names, f"each must be a setting of the rig: {exc}") from None
    return SceneTestSpec(
        name,
        PROCEDURE,
        dict(resp),
        {k: Expression(v, f"{where}: [tests.{name}.parameters].{k}") for k, v in params.items()},
        scene=scene,
        scene_file=str(file.resolve()),
        digest=digest,
    )


def _effects(request: dict, held: contextlib.ExitStack) -> list[dict]:
    """The request's effects as the procedures take them (a property law that names its material:
    the calibration adapter's copy acting on it)."""
    try:
        from warpdem.calib.runner import _law_name
    except ImportError:  # pragma: no cover - the adapter without material-named laws

        def _law_name(effect, _held):
            return effect["name"]

    return [{"name": _law_name(e, held), "params": dict(e["params"])} for e in request.get("effects", [])]


def run_scene_test(params: dict, fidelity, seed: int, out_dir, device: str) -> dict:
    """One measured condition of a scene test (``warpdem.calib.runner.run_condition`` gives it the
    whole request, :func:`~warpdem.procedures.registry.declare_whole_request`): the rig of
    ``params["scene"]`` (``[path, digest]``; refused if the file changed since) run as written
    with the request's parameters as overrides, its effects and conditions, at ``fidelity`` and
    ``seed``; the JSON-ready result record."""
    from warpdem.io.records import json_ready
    from warpdem.procedures.rig import checked_scene, load_description, run_scene
    from warpdem.procedures.rig_load import setting_overrides

    path = checked_scene(params["scene"])
    desc, _ = load_description(path)
    overrides = setting_overrides(desc, dict(params.get("parameters", {})))
    conditions = dict(params.get("conditions", {}))
    with contextlib.ExitStack() as held:
        result = run_scene(
            path,
            overrides,
            fidelity=fidelity,
            seed=seed,
            out_dir=out_dir,
            device=device,
            effects=_effects(params, held) or None,
            conditions=conditions or None,
        )
    record = json_ready(result.to_dict())
    record["calib_effects"] = params.get("effects", [])
    record["calib_conditions"] = conditions
    record["calib_overrides"] = overrides
    return record


declare_whole_request(run_scene_test)  # run_condition gives it the whole request (the scene is in it)
declare_conditions_via_effects(run_scene_test)
# the conditions reach a run only through the property laws of its effects (a baseline's conditions
# share their runs: warpdem.procedures.registry.conditions_via_effects)
