"""Fidelity presets applied to a USD scene (``warpdem simulate --fidelity smoke|quick|paper``).

The presets are those of the test procedures (:mod:`warpdem.fidelity`); on a stage they
change three things, as ``--set`` overrides in the session layer (the file is not touched):

* **shear modulus of the particles' materials** (the materials of the factories and of the
  PointInstancer bodies): lowered to the preset's value where the stage's is higher (smoke 3e6 Pa,
  quick 1e7 Pa; paper 0.69 GPa, the paper's, leaves the assets as they are), but not below the
  stage's ``warpdem:fidelity:minShearModulus`` (on the PhysicsScene; the throwing machine sets
  2e8 Pa: its paddle thrower strikes pieces at up to its ~23 m/s tip speed, and softer pieces overlap
  the paddles, the spout and the ground by more than the engine's limit of 0.25 R, and the run
  stops; the auger alone needed 1e7 Pa). The Rayleigh time step grows as
  1/sqrt(G). A stage that authors ``warpdem:youngsModulus`` gets E = 2 G (1 + nu). Wall
  materials (steel, soil) are not changed.
* **pieces per factory**: where the preset's count differs from the paper's 500 (smoke: 200 per
  cylinder-lifting test), each factory creates at most that many pieces; for a plate-drawing rig
  (every wall that waits for rest is a Cube) the preset's plate count applies (500 at every preset,
  so nothing changes). A factory with a mass target (the throwing machine's 8 kg) gets the count
  instead. quick and paper keep the stage's counts. A timed factory (``warpdem:factory:rate`` > 0)
  whose count is capped gets its rate scaled by the same factor, so the fewer pieces are fed over
  the same time (the throwing machine's 10 s, spread along the whole travel).
* **time step**: the preset's fraction of the Rayleigh time (smoke 25 %, quick and paper 20 %) as
  the PhysicsScene's ``warpdem:rayleighFraction``, unless the stage fixes ``warpdem:timeStep``.

Every change and every kept item is one line of :attr:`FidelityPlan.lines` (``warpdem simulate``
prints them and records them in run.json).

Replicates (the preset's ``replicates``) belong to the procedures; a simulate run is one replicate.
An explicit ``--set`` of the same attribute wins: the preset leaves it alone and says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from warpdem.fidelity import PAPER_CLUMPS, Fidelity, get_fidelity

__all__ = ["FidelityPlan", "plan_fidelity"]


@dataclass
class FidelityPlan:
    """What a preset does to one stage: the overrides and one line per change or keep."""

    fidelity: Fidelity
    overrides: list = field(default_factory=list)
    """``PRIM.ATTR=VALUE`` strings, applied before the user's ``--set``."""
    lines: list = field(default_factory=list)
    """Human-readable lines: the preset, then ``changed:``/``kept:`` per item."""
    changes: list = field(default_factory=list)
    """One dict per change: prim, attribute, old, new, what."""

    def to_dict(self) -> dict:
        return {
            "name": self.fidelity.name,
            "shear_modulus_Pa": self.fidelity.shear_modulus,
            "clump_count": self.fidelity.clump_count,
            "plate_clump_count": self.fidelity.plate_clump_count,
            "replicates_of_the_procedures": self.fidelity.replicates,
            "overrides": list(self.overrides),
            "changes": list(self.changes),
            "describe": list(self.lines),
        }


def _is_plate_rig(desc) -> bool:
    if desc.factories and all(f.fidelity_count == "plateClumpCount" for f in desc.factories):
        return True
    walls = [desc.walls[k] for k, _ in desc.procedure.triggered]
    return bool(walls) and all(w.kind == "box" for w in walls)


def plan_fidelity(desc, fidelity, *, counts: bool = True) -> FidelityPlan:
    """The overrides that apply ``fidelity`` (a preset name or a :class:`Fidelity`) to the stage
    ``desc`` (a :class:`~warpdem.usd.load.StageDescription` read with the user's overrides).
    ``counts=False`` leaves the factories' counts alone: a test rig's fill takes its count from
    :func:`warpdem.fidelity.piece_count` when it runs (:mod:`warpdem.procedures.rig`),
    as the procedures' fills do; the caps of its stages from
    :func:`~warpdem.fidelity.stage_cap`."""
    from warpdem.usd.factory import factory_count

    fid = get_fidelity(fidelity)
    plan = FidelityPlan(fid)
    if not counts:
        pieces = f"a rig's fill {fid.clump_count} pieces (plate-drawing fills {fid.plate_clump_count}) "
        pieces += "where that is not the paper's 500, else the rig's count"
    elif fid.clump_count == PAPER_CLUMPS:
        pieces = "pieces per factory as in the stage"
    else:
        pieces = f"pieces per factory at most {fid.clump_count} (plate-drawing rig: {fid.plate_clump_count})"
    plan.lines.append(
        f"fidelity {fid.name!r} (warpdem.fidelity): particle shear modulus at most "
        f"{fid.shear_modulus:.3g} Pa; {pieces}"
    )
    user = {(o["prim"], o["attribute"]) for o in desc.overrides}
    names = [m.name for m in desc.materials]
    particle = sorted({f.material for f in desc.factories} | set(desc.bodies.get("material", [])))
    for name in particle:
        k = names.index(name)
        mat, path = desc.materials[k], desc.material_paths[k]
        attr = desc.material_modulus_attr.get(name, "warpdem:shearModulus")
        if any((path, a) in user for a in ("warpdem:shearModulus", "warpdem:youngsModulus")):
            plan.lines.append(f"  kept: {path}.{attr} as --set gives it ({mat.shear_modulus:.3g} Pa shear)")
            continue
        g_old, g_new = float(mat.shear_modulus), float(fid.shear_modulus)
        why = ""
        if g_new < desc.fidelity_min_shear_modulus:
            g_new = float(desc.fidelity_min_shear_modulus)
            why = (
                f"; not the preset's {fid.shear_modulus:.3g} Pa: the stage's warpdem:fidelity:minShearModulus"
            )
        if g_old <= g_new * (1 + 1e-12):
            plan.lines.append(f"  kept: {name} shear modulus {g_old:.3g} Pa (not above {g_new:.3g} Pa{why})")
            continue
        value = g_new if attr == "warpdem:shearModulus" else 2.0 * g_new * (1.0 + mat.poisson)
        plan.overrides.append(f"{path}.{attr}={value!r}")
        plan.changes.append(
            {"prim": path, "attribute": attr, "old_shear_modulus": g_old, "new_shear_modulus": g_new}
        )
        plan.lines.append(
            f"  changed: {name} shear modulus {g_new:.3g} Pa instead of {g_old:.3g} Pa "
            f"({g_old / g_new:.3g}x softer: time step {(g_old / g_new) ** 0.5:.3g}x longer{why}) "
            f"[{path}.{attr} = {value:.6g}]"
        )
    _time_step(plan, desc, fid, user)
    _overlap_guard(plan, desc, fid, user)
    if not counts:
        plan.lines.append(
            "  pieces and stage caps: the rig's, or the preset's where it sets them "
            "(warpdem.fidelity.piece_count, stage_cap)"
        )
        return plan
    cap = fid.plate_clump_count if _is_plate_rig(desc) else fid.clump_count
    rig = "the preset's plate-drawing count" if _is_plate_rig(desc) else "the preset's count per test"
    density = {m.name: m.density for m in desc.materials}
    for f in desc.factories:
        n = factory_count(f, desc.templates, density[f.material])
        target = f"{f.count} pieces" if f.count > 0 else f"{f.mass:g} kg ({n} pieces)"
        if any((f.path, a) in user for a in ("warpdem:factory:count", "warpdem:factory:mass")):
            plan.lines.append(f"  kept: {f.path} {target} as --set gives it")
        elif cap == PAPER_CLUMPS or n <= cap:
            plan.lines.append(f"  kept: {f.path} {target}")
        else:
            plan.overrides.append(f"{f.path}.warpdem:factory:count={cap}")
            plan.changes.append(
                {"prim": f.path, "attribute": "warpdem:factory:count", "old_pieces": n, "new_pieces": cap}
            )
            plan.lines.append(f"  changed: {f.path} {cap} pieces ({rig}) instead of {target}")
            if f.rate > 0:
                _scale_rate(plan, f, n, cap, user)
    plan.lines.append(
        f"  kept: geometry, templates, motions, contact model, wall materials and the procedure's "
        f"rest rule; one run (the preset's {fid.replicates} replicate(s) are for the procedures)"
    )
    return plan


def _time_step(plan: FidelityPlan, desc, fid: Fidelity, user: set) -> None:
    """The preset's fraction of the Rayleigh time (where the stage does not fix the time step)."""
    sp, attr = desc.physics_scene_path, "warpdem:rayleighFraction"
    old, new = float(desc.settings.rayleigh_fraction), float(fid.rayleigh_fraction)
    if not sp or desc.settings.dt is not None:
        why = "no PhysicsScene" if not sp else f"the stage fixes warpdem:timeStep = {desc.settings.dt:g} s"
        plan.lines.append(f"  kept: the time step ({why})")
    elif (sp, attr) in user:
        plan.lines.append(f"  kept: {sp}.{attr} = {old:g} as --set gives it")
    elif abs(old - new) <= 1e-12:
        plan.lines.append(f"  kept: time step {old:.0%} of the Rayleigh time")
    else:
        plan.overrides.append(f"{sp}.{attr}={new!r}")
        plan.changes.append({"prim": sp, "attribute": attr, "old": old, "new": new})
        plan.lines.append(
            f"  changed: time step {new:.0%} of the Rayleigh time instead of {old:.0%} (the preset's) "
            f"[{sp}.{attr} = {new:g}]"
        )


def _overlap_guard(plan: FidelityPlan, desc, fid: Fidelity, user: set) -> None:
    """The preset's runaway guard where it differs from the stage's (the named presets keep 0.25,
    the schema's fallback; a study's changed preset may raise it)."""
    sp, attr = desc.physics_scene_path, "warpdem:maxOverlapFraction"
    old, new = float(desc.settings.max_overlap_fraction), float(fid.max_overlap_fraction)
    if not sp or abs(old - new) <= 1e-12:
        return
    if (sp, attr) in user:
        plan.lines.append(f"  kept: {sp}.{attr} = {old:g} as --set gives it")
        return
    plan.overrides.append(f"{sp}.{attr}={new!r}")
    plan.changes.append({"prim": sp, "attribute": attr, "old": old, "new": new})
    plan.lines.append(
        f"  changed: runaway guard at {new:g} x the sphere radius instead of {old:g} [{sp}.{attr}]"
    )


def _scale_rate(plan: FidelityPlan, f, n_old: int, n_new: int, user: set) -> None:
    """A timed factory with fewer pieces feeds as long as before: its rate scales with the count."""
    if (f.path, "warpdem:factory:rate") in user:
        plan.lines.append(f"  kept: {f.path} rate {f.rate:g} kg/s as --set gives it")
        return
    rate = f.rate * n_new / n_old
    plan.overrides.append(f"{f.path}.warpdem:factory:rate={rate!r}")
    plan.changes.append(
        {"prim": f.path, "attribute": "warpdem:factory:rate", "old_rate_kg_s": f.rate, "new_rate_kg_s": rate}
    )
    plan.lines.append(
        f"  changed: {f.path} rate {rate:.4g} kg/s instead of {f.rate:g} kg/s (x {n_new}/{n_old}: the "
        "fewer pieces are fed over the same time, so they still spread along the whole travel)"
    )
