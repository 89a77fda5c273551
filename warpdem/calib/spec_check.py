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
the procedures of :mod:`warpdem.procedures`; unchecked otherwise.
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
]

ENTRY_POINT_GROUP = "warpdem.procedures"
"""Entry-point group of installed procedures (a package's ``[project.entry-points."warpdem.procedures"]``)."""

_TRUSTED: set[str] = set()
_NAME = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


def trust_procedures(module: str) -> None:
    """Trust the procedures of ``module`` (and of its submodules) in specifications loaded later
    in this process (tests, scripts that bring their own procedures)."""
    _TRUSTED.add(str(module))


def check_fidelity(name, where: str) -> str:
    """``name`` if it is a fidelity preset of :mod:`warpdem.procedures`; else InputError."""
    from warpdem.procedures.fidelity import PRESETS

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
    try:
        fn = (
            import_procedure_file(name, file)
            if file is not None
            else getattr(importlib.import_module(module), func, None)
        )
    except Exception as exc:  # noqa: BLE001 - the user's module fails on import: say so, at load
        raise InputError(
            f"{where} = {name!r}: the module cannot be imported ({type(exc).__name__}: {exc})"
        ) from None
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


def check_spec(spec, *, effects: bool = True) -> None:
    """Check what ``spec`` (a :class:`~warpdem.calib.spec.ModelSpec`) names: fidelity, procedures,
    parameter names, and (``effects``: the effect files registered) effect names and constant
    parameter values. InputError at the first problem."""
    name = spec._name()
    folder = spec.path.parent if spec.path is not None else None
    check_fidelity(spec.fidelity, f"{name}: [model].fidelity")
    for t in spec.tests.values():
        fn = check_procedure(t.procedure, f"{name}: [tests.{t.name}].procedure", folder)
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
        _check_effects(spec, name)


def _check_effects(spec, name: str) -> None:
    from warpdem import effects as registry
    from warpdem.errors import SceneError

    for e in spec.effects:
        if e.name not in registry.names():
            raise InputError(
                f"{name}: [[effects]].name = {e.name!r} is not allowed: unknown effect; registered: "
                f"{registry.names()}" + did_you_mean(e.name, registry.names())
            )
        eff = registry.get(e.name)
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
