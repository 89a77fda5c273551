"""Reading a model specification (:mod:`warpdem.calib.spec`) from its TOML file or a parsed
document: every key checked, every refusal naming the file, the key, the value and what is allowed
(:func:`load_spec`, :func:`spec_from_dict`), then the whole specification validated against the
procedures, fidelities and effects (:func:`warpdem.calib.spec_check.check_spec`)."""

from __future__ import annotations

import math
from pathlib import Path

import tomllib

from warpdem.calib.expressions import Expression
from warpdem.calib.spec import EffectSpec, Free, ModelSpec, TestSpec
from warpdem.calib.spec_check import check_spec
from warpdem.errors import InputError, did_you_mean

__all__ = ["load_spec", "spec_from_dict"]

_MODEL_KEYS = {
    "fidelity",
    "fidelity_overrides",
    "seeds",
    "base_seed",
    "device",
    "executor",
    "workers",
    "cache",
    "scheduler",
    "effect_files",
    "sim_sd",
    "sim_sd_dof",
}


def load_spec(path: str | Path, *, register_effects: bool = True) -> ModelSpec:
    """Read and validate a model specification; InputError names the file, the key and the value."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such model specification")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    return spec_from_dict(doc, path, register_effects=register_effects)


def spec_from_dict(doc: dict, path: Path | None = None, *, register_effects: bool = True) -> ModelSpec:
    name = str(path) if path else "model specification"

    def bad(key, value, allowed):
        return InputError(f"{name}: {key} = {value!r} is not allowed: {allowed}")

    known = {"model", "tests", "parameters", "free", "effects", "candidates", "waterfall"}
    model = doc.get("model", {})
    if not isinstance(model, dict):
        raise bad("[model]", model, "expected a table")
    unknown = sorted(set(model) - _MODEL_KEYS)
    if unknown:
        raise bad(f"[model].{unknown[0]}", model[unknown[0]], f"unknown key; known: {sorted(_MODEL_KEYS)}")
    seeds = model.get("seeds", 2)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise bad("[model].seeds", seeds, "expected an integer >= 1")
    sim_sd = model.get("sim_sd", {})
    if not isinstance(sim_sd, dict):
        raise bad("[model].sim_sd", sim_sd, "expected a table: response = sd of one run between seeds")
    sim_sd_dof = model.get("sim_sd_dof", 0)
    if isinstance(sim_sd_dof, bool) or not isinstance(sim_sd_dof, int) or sim_sd_dof < 0:
        raise bad("[model].sim_sd_dof", sim_sd_dof, "expected an integer >= 0 (degrees of freedom)")
    fidelity = model.get("fidelity", "smoke")
    if not isinstance(fidelity, str):
        raise bad("[model].fidelity", fidelity, "expected a preset name: smoke, quick or paper")
    fid_over = model.get("fidelity_overrides", {})
    if not isinstance(fid_over, dict):
        raise bad("[model].fidelity_overrides", fid_over, "expected a table of Fidelity fields")
    if fid_over:
        import dataclasses

        from warpdem.fidelity import Fidelity

        fields = {f.name for f in dataclasses.fields(Fidelity)} - {"name"}
        for k, v in fid_over.items():
            if k not in fields:
                raise bad(f"[model].fidelity_overrides.{k}", v, f"unknown field; known: {sorted(fields)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise bad(f"[model].fidelity_overrides.{k}", v, "expected a positive number")

    from warpdem.procedures.registry import TESTS

    tests_doc = doc.get("tests", {name: {} for name in TESTS})
    if not isinstance(tests_doc, dict) or not tests_doc:
        raise bad("[tests]", tests_doc, "expected at least one [tests.NAME] table")
    tests = {}
    for tname, t in tests_doc.items():
        if not isinstance(t, dict):
            raise bad(f"[tests.{tname}]", t, "expected a table")
        if "scene" in t:  # a test that is a USD rig (warpdem.calib.scene_test)
            from warpdem.calib.scene_test import scene_test_spec

            tests[tname] = scene_test_spec(tname, t, path, doc)
            continue
        builtin = TESTS.get(tname)
        proc = t.get("procedure", builtin.procedure if builtin else None)
        if not isinstance(proc, str) or ":" not in proc:
            raise bad(
                f"[tests.{tname}].procedure",
                proc,
                'expected "package.module:function" (needed for a test warpdem does not know)',
            )
        resp = t.get("responses", dict(builtin.responses) if builtin else {})
        if not isinstance(resp, dict) or not resp or not all(isinstance(v, str) for v in resp.values()):
            raise bad(f"[tests.{tname}].responses", resp, 'expected a table like { angle_deg = "angle_deg" }')
        tparams = t.get("parameters", {})
        if not isinstance(tparams, dict):
            raise bad(f"[tests.{tname}].parameters", tparams, "expected a table")
        extra_keys = sorted(set(t) - {"procedure", "responses", "parameters", "sim_sd"})
        if extra_keys:
            raise bad(
                f"[tests.{tname}].{extra_keys[0]}",
                t[extra_keys[0]],
                "unknown key; known: procedure, responses, parameters, sim_sd",
            )
        tests[tname] = TestSpec(
            tname,
            proc,
            dict(resp),
            {k: Expression(v, f"{name}: [tests.{tname}.parameters].{k}") for k, v in tparams.items()},
        )

    sim_sd = _sim_sd(sim_sd, tests_doc, tests, bad)

    params_doc = doc.get("parameters", {})
    if not isinstance(params_doc, dict):
        raise bad("[parameters]", params_doc, "expected a table")
    parameters = {k: Expression(v, f"{name}: [parameters].{k}") for k, v in params_doc.items()}

    free = {}
    for k, f in doc.get("free", {}).items():
        if isinstance(f, (int, float)) and not isinstance(f, bool):
            f = {"value": f}
        if not isinstance(f, dict) or "value" not in f:
            raise bad(f"[free].{k}", f, "expected a number or { value = ..., bounds = [lo, hi], step = ... }")
        try:
            value = float(f["value"])
            lo, hi = (float(b) for b in f.get("bounds", (-math.inf, math.inf)))
            step = float(f["step"]) if "step" in f else None
        except (TypeError, ValueError):
            raise bad(
                f"[free].{k}", f, "value, bounds and step must be numbers (bounds two of them)"
            ) from None
        if lo > hi:
            raise bad(
                f"[free].{k}.bounds", [lo, hi], f"reversed: expected [low, high], here [{hi:g}, {lo:g}]"
            )
        if not lo <= value <= hi:
            raise bad(f"[free].{k}.value", value, f"must lie inside bounds [{lo:g}, {hi:g}]")
        if step is not None and step <= 0:
            raise bad(f"[free].{k}.step", step, "must be > 0")
        free[k] = Free(k, value, (lo, hi), step, str(f.get("unit", "")))

    effects = []
    effects_doc = doc.get("effects", [])
    if not isinstance(effects_doc, list):
        raise bad("[[effects]]", effects_doc, "expected an array of tables [[effects]]")
    for i, e in enumerate(effects_doc):
        if not isinstance(e, dict) or not isinstance(e.get("name"), str):
            raise bad(f"[[effects]][{i}].name", e, 'each [[effects]] table needs name = "..."')
        material = e.get("material")
        if material is not None and (not isinstance(material, str) or not material.strip()):
            raise bad(
                f"[[effects]] {e['name']}.material",
                material,
                'expected the name of a material of the tests\' scenes (a string), e.g. "stalk"',
            )
        effects.append(
            EffectSpec(
                e["name"],
                {
                    k: Expression(v, f"{name}: [[effects]] {e['name']}.{k}")
                    for k, v in e.items()
                    if k not in ("name", "material")
                },
                material,
            )
        )

    spec = ModelSpec(
        path=path,
        tests=tests,
        parameters=parameters,
        free=free,
        effects=effects,
        fidelity=fidelity,
        fidelity_overrides=dict(fid_over),
        seeds=seeds,
        base_seed=int(model.get("base_seed", 0)),
        device=str(model.get("device", "cpu")),
        executor=model.get("executor"),
        workers=model.get("workers"),
        cache=model.get("cache"),
        scheduler=model.get("scheduler"),
        effect_files=list(model.get("effect_files", [])),
        sim_sd=sim_sd,
        sim_sd_dof=int(sim_sd_dof),
        candidates=dict(doc.get("candidates", {})),
        waterfall=list(doc.get("waterfall", [])),
        extra={k: v for k, v in doc.items() if k not in known},
    )
    if register_effects:
        spec.load_effect_files()
    check_spec(spec, effects=register_effects)
    return spec


def _sim_sd(shared: dict, tests_doc: dict, tests: dict, bad) -> dict[str, float]:
    """The ``sim_sd`` prior of ``[model].sim_sd`` (response = sd, every test's) and of each
    ``[tests.NAME].sim_sd`` (response = sd, that test's), as ModelSpec.sim_sd keys it; a key that
    names no response of the tests (or of its test) is refused with the known ones."""
    every = sorted({r for t in tests.values() for r in t.responses})

    def number(where: str, v) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise bad(where, v, "expected a finite number > 0 (in the response's unit)")
        return float(v)

    out = {}
    for k, v in shared.items():
        if isinstance(v, dict) or "." in k:
            first = next(iter(v), "RESPONSE") if isinstance(v, dict) else k.partition(".")[2]
            test = k.partition(".")[0]
            raise bad(
                f"[model].sim_sd.{k}",
                v,
                "[model].sim_sd is keyed by response (every test's); a test's own goes in its table: "
                f"[tests.{test}] sim_sd = {{ {first} = ... }}",
            )
        if k not in every:
            raise bad(
                f"[model].sim_sd.{k}",
                v,
                f"{k!r} is not a response of the tests; known: {every}" + did_you_mean(k, every),
            )
        out[k] = number(f"[model].sim_sd.{k}", v)
    for tname, t in tests.items():
        own = tests_doc.get(tname, {}).get("sim_sd", {}) if isinstance(tests_doc.get(tname), dict) else {}
        if not isinstance(own, dict):
            raise bad(
                f"[tests.{tname}].sim_sd", own, "expected a table: response = sd of one run between seeds"
            )
        for k, v in own.items():
            if k not in t.responses:
                raise bad(
                    f"[tests.{tname}].sim_sd.{k}",
                    v,
                    f"{k!r} is not a response of test {tname}; its responses: {sorted(t.responses)}"
                    + did_you_mean(k, t.responses),
                )
            out[f"{tname}.{k}"] = number(f"[tests.{tname}].sim_sd.{k}", v)
    return out
