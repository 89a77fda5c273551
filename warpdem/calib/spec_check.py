"""What a model specification names, checked when it is loaded: the fidelity preset, each test's
procedure (imported only from a trusted place), the parameters against the procedures' factors,
and the enabled effects with their parameters. A misspelt name is refused before any run, with the
file, the field, the value and the known names, so that no command gives a verdict on runs that
could only fail.

Trusted procedures (``"package.module:function"``):

- a function of :mod:`warpdem.procedures` (``warpdem.procedures.cylinder_lift:run_for_runner``);
- a function of a module in the specification's own folder (``my_rig:run`` for ``my_rig.py``
  beside the spec); its file is part of every run's request (path and digest), so an edit of it
  gives new runs;
- an installed entry point of the group ``warpdem.procedures`` (its value ``package.module:function``);
- a module a Python caller trusted with :func:`trust_procedures` (a script is trusted code; a
  specification file may come from anyone).

Anything else (``os:system``) is refused. A procedure's factors: its ``factors`` attribute (the
parameter names it accepts) when it has one; the paper's factors (and their codes x0 .. x6) for
the procedures of :mod:`warpdem.procedures`; unchecked otherwise. Its materials (which a property
law's ``material`` must name): its ``materials`` attribute, "stalk" and "steel" for
:mod:`warpdem.procedures`; checked when the scene is built otherwise.

With the measurements (:func:`check_measured_conditions`, when an evaluator is made): every
condition the specification reads (a name in an expression that is not a free coefficient, the
condition ``moisture`` of a property law tagged "moisture", :func:`conditions_read`) must be a
column of the measurements, given on the rows of every test that reads it, or the specification
is refused naming the condition, what reads it, the measurement file and its columns.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import re
import sys
from pathlib import Path

from warpdem.errors import InputError, did_you_mean

__all__ = [
    "ENTRY_POINT_GROUP",
    "trust_procedures",
    "check_fidelity",
    "check_procedure",
    "procedure_file",
    "import_procedure_file",
    "check_spec",
    "procedure_materials",
    "conditions_read",
    "check_measured_conditions",
    "PROCEDURES_MATERIALS",
]

ENTRY_POINT_GROUP = "warpdem.procedures"
"""Entry-point group of installed procedures (a package's ``[project.entry-points."warpdem.procedures"]``)."""

PROCEDURES_MATERIALS = ("stalk", "steel")
"""The materials of every scene of :mod:`warpdem.procedures` (``stalks.add_stalk_materials``)."""

_TRUSTED: set[str] = set()
_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


def trust_procedures(module: str) -> None:
    """Trust the procedures of ``module`` (and of its submodules) in specifications loaded later
    in this process (tests, scripts that bring their own procedures)."""
    _TRUSTED.add(str(module))


def check_fidelity(name, where: str) -> str:
    """``name`` if it is a fidelity preset of :mod:`warpdem.procedures`; else InputError."""
    from warpdem.fidelity import PRESETS

    if not isinstance(name, str) or name not in PRESETS:
        raise InputError(
            f"{where} = {name!r} is not allowed: unknown fidelity preset; known: {sorted(PRESETS)}"
            + did_you_mean(name, PRESETS)
        )
    return name


def _under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def procedure_file(name: str, folder: Path | None) -> Path | None:
    """The file in ``folder`` that holds the procedure's top-level module, or None."""
    if folder is None:
        return None
    top = name.partition(":")[0].split(".")[0]
    for p in (folder / f"{top}.py", folder / top / "__init__.py"):
        if p.is_file():
            return p
    return None


def _entry_point(name: str) -> bool:
    try:
        eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception:  # noqa: BLE001 - a broken installed distribution: no entry points
        return False
    return any(ep.value.replace(" ", "") == name for ep in eps)


def import_procedure_file(name: str, file: str | Path):
    """The procedure ``name`` of a specification's own folder, from ``file``. A single-file module is
    loaded under a name made of its path and content, so that two specs' ``rig.py`` or an edited one
    are never confused in one process; a package is imported by name with its folder on ``sys.path``."""
    module_name, _, func = name.partition(":")
    file = Path(file).resolve()
    if "." in module_name or file.name == "__init__.py":
        folder = str(file.parents[1] if file.name == "__init__.py" else file.parent)
        if module_name.split(".")[0] not in sys.modules and folder not in sys.path:
            sys.path.insert(0, folder)
        return getattr(importlib.import_module(module_name), func, None)
    tag = hashlib.sha256(str(file).encode() + file.read_bytes()).hexdigest()[:16]
    key = f"warpdem_spec_procedure_{module_name}_{tag}"
    module = sys.modules.get(key)
    if module is None:
        loader = importlib.util.spec_from_file_location(key, file)
        module = importlib.util.module_from_spec(loader)
        sys.modules[key] = module
        try:
            loader.loader.exec_module(module)
        except BaseException:
            del sys.modules[key]
            raise
    return getattr(module, func, None)


def check_procedure(name, where: str, folder: Path | None):
    """The callable a specification's procedure names, when it comes from a trusted place (see the
    module docstring); InputError naming ``where``, the value and the allowed places otherwise."""
    if not isinstance(name, str) or not _NAME.match(name.replace(" ", "")):
        raise InputError(f'{where} = {name!r} is not allowed: expected "package.module:function"')
    module, _, func = name.partition(":")
    file = procedure_file(name, folder)
    if not (
        _under(module, "warpdem.procedures")
        or file is not None
        or _entry_point(name)
        or any(_under(module, t) for t in _TRUSTED)
    ):
        raise InputError(
            f"{where} = {name!r} is not allowed: a procedure comes from warpdem.procedures, a module in "
            f"the specification's folder ({folder}), or an installed entry point of the group "
            f"{ENTRY_POINT_GROUP!r}"
        )
    from warpdem.procedures.registry import resolve_procedure

    try:
        if file is not None:
            fn = import_procedure_file(name, file)
        else:
            importlib.import_module(module)  # (its own errors, an InputError among them, said below)
            fn = None
    except Exception as exc:  # noqa: BLE001 - the user's module fails on import: say so, at load
        raise InputError(
            f"{where} = {name!r}: the module cannot be imported ({type(exc).__name__}: {exc})"
        ) from None
    if file is None:
        fn = resolve_procedure(name, where)  # the module is imported: only "no such function" is left
    if not callable(fn):
        raise InputError(f"{where} = {name!r} is not allowed: module {module!r} has no function {func!r}")
    return fn


def procedure_factors(name: str, fn) -> set[str] | None:
    """The parameter names a procedure accepts, or None when it does not say."""
    declared = getattr(fn, "factors", None)
    if declared is not None:
        return {str(k) for k in declared}
    if _under(name.partition(":")[0], "warpdem.procedures"):
        from warpdem.procedures.stalks import FACTOR_ALIASES, PAPER_FACTORS

        return set(PAPER_FACTORS) | set(FACTOR_ALIASES)
    return None


def procedure_materials(name: str, fn) -> tuple[str, ...] | None:
    """The materials of a procedure's scene, or None when it does not say."""
    declared = getattr(fn, "materials", None)
    if declared is not None:
        return tuple(str(m) for m in declared)
    if _under(name.partition(":")[0], "warpdem.procedures"):
        return PROCEDURES_MATERIALS
    return None


def check_spec(spec, *, effects: bool = True) -> None:
    """Check what ``spec`` (a :class:`~warpdem.calib.spec.ModelSpec`) names: fidelity, procedures,
    parameter names, and (``effects``: the effect files registered) effect names and constant
    parameter values. InputError at the first problem."""
    name = spec._name()
    folder = spec.path.parent if spec.path is not None else None
    check_fidelity(spec.fidelity, f"{name}: [model].fidelity")
    materials = {}
    for t in spec.tests.values():
        fn = check_procedure(t.procedure, f"{name}: [tests.{t.name}].procedure", folder)
        materials[t.name] = procedure_materials(t.procedure, fn)
        known = procedure_factors(t.procedure, fn)
        if known is None:
            continue
        for table, params in (
            ("[parameters]", spec.parameters),
            (f"[tests.{t.name}.parameters]", t.parameters),
        ):
            for k in params:
                if k not in known:
                    raise InputError(
                        f"{name}: {table}.{k} = {params[k].source!r} is not allowed: {k!r} is not a "
                        f"parameter of test {t.name}'s procedure {t.procedure}; known: {sorted(known)}"
                        + did_you_mean(k, known)
                    )
    if effects:
        _check_effects(spec, name, materials)


def _check_effects(spec, name: str, materials: dict | None = None) -> None:
    from warpdem import effects as registry
    from warpdem.effects.materials import DEFAULT_MATERIAL, MATERIAL_KEY
    from warpdem.errors import SceneError

    for e in spec.effects:
        if e.name not in registry.names():
            raise InputError(
                f"{name}: [[effects]].name = {e.name!r} is not allowed: unknown effect; registered: "
                f"{registry.names()}" + did_you_mean(e.name, registry.names())
            )
        eff = registry.get(e.name)
        material = getattr(e, "material", None)
        if material is not None and eff.kind != "property":
            raise InputError(
                f"{name}: [[effects]] {e.name}.{MATERIAL_KEY} = {material!r} is not allowed: only a "
                f"property law acts on one material; {e.name} is a {eff.kind} term (it acts on "
                "every contact)"
            )
        # the material a law acts on, checked where the tests' procedures say their materials: the
        # one it names, or the default for the moisture laws (the laws that read it)
        acts_on = material
        if acts_on is None and eff.kind == "property" and "moisture" in eff.tags:
            acts_on = DEFAULT_MATERIAL
        for test, mats in (materials or {}).items() if acts_on is not None else ():
            if mats is not None and acts_on not in mats:
                what = (
                    f"[[effects]] {e.name}.{MATERIAL_KEY} = {material!r} is not allowed"
                    if material is not None
                    else f"[[effects]] {e.name} names no material, so it acts on {acts_on!r}; not allowed"
                )
                raise InputError(
                    f"{name}: {what}: the scene of test {test} has no such material; its materials: "
                    f'{list(mats)} (name one with {MATERIAL_KEY} = "..." in the law\'s table)'
                    + did_you_mean(acts_on, mats)
                )
        allowed = {p.name: p for p in eff.parameters}
        for k, expr in e.params.items():
            if k not in allowed:
                raise InputError(
                    f"{name}: [[effects]] {e.name}.{k} = {expr.source!r} is not allowed: unknown "
                    f"parameter; known: {sorted(allowed)}" + did_you_mean(k, allowed)
                )
            if not isinstance(expr.source, str):
                try:
                    allowed[k].check(e.name, expr.source)
                except SceneError as exc:
                    raise InputError(
                        f"{name}: [[effects]] {e.name}.{k} = {expr.source!r} is not allowed: {exc.allowed}"
                    ) from None


def conditions_read(spec, coefficients=()) -> list[tuple[str, str, tuple[str, ...] | None]]:
    """What ``spec`` reads of the measured conditions: ``(condition, reader, tests)`` per use, the
    reader as the specification names it (``[[effects]] moisture_density``, ``[parameters].x``)
    and the tests it is read for (None: every test). A name in an expression that is not a free
    coefficient is a condition; a property law tagged "moisture" reads the condition ``moisture``
    (the catalogue's moisture laws: ``warpdem.effects.catalogue._moisture``). ``coefficients``:
    more names that are coefficients, not conditions (a point's values)."""
    from warpdem import effects as registry

    free = set(spec.free) | set(coefficients)
    out = []

    def names(table, params, tests):
        for k, expr in params.items():
            for n in getattr(expr, "names", ()):
                if n not in free:
                    out.append((n, f"{table}.{k} = {expr.source!r}", tests))

    names("[parameters]", spec.parameters, None)
    for t in spec.tests.values():
        names(f"[tests.{t.name}.parameters]", t.parameters, (t.name,))
    for e in spec.effects:
        names(f"[[effects]] {e.name}", e.params, None)
        try:
            eff = registry.get(e.name)
        except Exception:  # noqa: BLE001 - not registered here: its parameters are all we know
            continue
        if eff.kind == "property" and "moisture" in eff.tags:
            out.append(("moisture", f"[[effects]] {e.name} (a moisture law)", None))
    return out


def check_measured_conditions(spec, summary, source: str | None = None, coefficients=()) -> None:
    """Refuse ``spec`` with measurements (their :func:`~warpdem.calib.measurements.summarize`
    summary) that lack a condition it reads (:func:`conditions_read`): a column the file does not
    have, or one left blank on every row of a test that reads it (a property law would see no
    moisture, not the measured one). InputError naming the condition, its reader, the
    measurement file and its columns. ``coefficients``: as for :func:`conditions_read`."""
    import math

    attrs = getattr(summary, "attrs", {}) or {}
    source = source or attrs.get("source") or "the measurements"
    columns = list(attrs.get("columns") or [c for c in summary.columns if c not in _SUMMARY_COLUMNS])
    have = {c for c in summary.columns if c not in _SUMMARY_COLUMNS}
    tests = sorted(set(summary["test"])) if "test" in summary.columns else []
    for cond, reader, only in conditions_read(spec, coefficients):
        if cond not in have:
            hint = ""
            near = [c for c in columns if cond.lower()[:5] in c.lower()]
            if near:
                hint = f"; rename {near[0]!r} to {cond!r} if it is that condition"
            if cond == "moisture":
                hint += (
                    " (moisture in percent, dry basis; 'moisture_pct' and 'moisture_%' are read "
                    "as 'moisture')"
                )
            raise InputError(
                f"{spec._name()}: {reader} reads the condition {cond!r}, which the measurements "
                f"{source} do not have; their columns: {columns}{hint}"
            )
        for test in tests if only is None else [t for t in only if t in tests]:
            values = summary.loc[summary["test"] == test, cond]
            if len(values) and all(math.isnan(float(v)) for v in values):
                raise InputError(
                    f"{spec._name()}: {reader} reads the condition {cond!r}, which the measurements "
                    f"{source} leave blank on every row of test {test}; their columns: {columns} "
                    f"(give {cond} on the {test} rows, or leave that test out of the measurements)"
                )


_SUMMARY_COLUMNS = ("test", "response", "n", "mean", "sd", "u")
