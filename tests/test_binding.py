"""Kernel inputs bound by parameter name (the solver's and the broad phase's launches) refuse what
they cannot bind."""

from types import SimpleNamespace

import pytest

from warpdem.engine.binding import bind
from warpdem.engine.contact import pair_forces
from warpdem.engine.integrate import advance_clock


def test_bind_orders_inputs_by_the_kernels_parameters():
    """Values come from the one source that names each parameter, given ones override, in the
    kernel's parameter order."""
    step = object()
    assert bind(advance_clock, (SimpleNamespace(), SimpleNamespace(step=step))) == [step]
    other = object()
    assert bind(advance_clock, (SimpleNamespace(step=step),), step=other) == [other]


def test_bind_names_a_missing_an_ambiguous_or_an_unknown_parameter():
    """A parameter no source has, one two sources have, or a given name the kernel lacks: an error
    naming the kernel and the parameter."""
    with pytest.raises(TypeError, match=r"pair_forces.*'particles.sphere_radius' is named by no source"):
        bind(pair_forces, (SimpleNamespace(),))
    with pytest.raises(TypeError, match=r"advance_clock.*'step' is named by 2 sources"):
        bind(advance_clock, (SimpleNamespace(step=1), SimpleNamespace(step=2)))
    with pytest.raises(TypeError, match=r"advance_clock.*no parameter or field \['stp'\]"):
        bind(advance_clock, (SimpleNamespace(step=1),), stp=3)


def test_a_sources_methods_are_not_values():
    """Solver.step (a method) does not stand in for the State's step counter."""

    class Solver:
        def step(self):
            pass

    counter = object()
    assert bind(advance_clock, (Solver(), SimpleNamespace(step=counter))) == [counter]


def test_a_struct_parameter_is_filled_field_by_field():
    """A wp.struct parameter (engine.kernel_inputs) gets each field from the one source that names
    it, or the value given for the field; the struct's other parameters stay bound by name."""
    import warp as wp

    from warpdem.engine.integrate import zero_accumulators

    arrays = {
        n: wp.zeros(2, dtype=wp.vec3) for n in ("body_force", "body_torque", "wall_force", "wall_torque")
    }
    roll = wp.zeros(2, dtype=float)
    given_roll = wp.zeros(2, dtype=float)
    sums, chunk = bind(zero_accumulators, (SimpleNamespace(body_roll=roll, **arrays),), chunk=4)
    assert chunk == 4
    assert sums.body_force is arrays["body_force"] and sums.body_roll is roll
    sums, _ = bind(
        zero_accumulators, (SimpleNamespace(body_roll=roll, **arrays),), chunk=4, body_roll=given_roll
    )
    assert sums.body_roll is given_roll
    with pytest.raises(TypeError, match=r"zero_accumulators.*'sums_out.wall_torque' is named by no source"):
        arrays.pop("wall_torque")
        bind(zero_accumulators, (SimpleNamespace(body_roll=roll, **arrays),), chunk=1)


def test_bind_struct_fills_a_struct_from_its_sources():
    """bind_struct: the broad phase's PairBuffer of a PairList, field by field; a field no source
    has, or a given name the struct lacks, is an error naming the struct and the field."""
    from warpdem.engine.binding import bind_struct
    from warpdem.engine.broadphase import PairList
    from warpdem.engine.kernel_inputs import PairBuffer

    pl = PairList(4, 3, "cpu")
    buf = bind_struct(PairBuffer, pl)
    assert buf.pair_j is pl.pair_j and buf.sphere_count is pl.sphere_count and pl.buffer.shear is pl.shear
    with pytest.raises(
        TypeError, match=r"struct PairBuffer: parameter 'PairBuffer.roll' is named by no source"
    ):
        bind_struct(
            PairBuffer, SimpleNamespace(**{k: getattr(pl, k) for k in PairBuffer.vars if k != "roll"})
        )
    with pytest.raises(TypeError, match=r"struct PairBuffer: no field \['rolls'\]"):
        bind_struct(PairBuffer, pl, rolls=pl.roll)
