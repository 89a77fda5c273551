"""calibrate's Broyden Jacobian (warpdem.calib.calibrate): the same optimum as finite differences at
every trial for far fewer simulated points, a stale secant Jacobian refreshed by finite differences,
the cost bound of planned_points, and the budget."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from test_calib import LB_HIDDEN, _specs

from warpdem.calib import calibrate, load_measurements, load_spec, synth
from warpdem.calib.calibrate import expected_points, planned_points
from warpdem.calib.diagnose import candidates_for
from warpdem.calib.spec import Evaluator, Free, ModelSpec
from warpdem.errors import InputError


class _Counting(Evaluator):
    """The real evaluator, counting the distinct points it is asked for."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.asked = set()

    def evaluate(self, points, rows=None):
        self.asked |= {tuple(sorted(p.values.items())) for p in points}
        return super().evaluate(points, rows)


def test_broyden_reaches_the_finite_difference_optimum_with_far_fewer_points(tmp_path):
    """Stand-in, hidden liquid bridge, baseline + liquid_bridge refitted from phi = 0 (3 free
    coefficients): the Broyden fit lands on the optimum of the finite-difference-per-trial fit (the
    method calibrate used before) and costs under half its simulated points; the Fit counts them."""
    truth, base = _specs(tmp_path, LB_HIDDEN, ["cylinder_lift", "plate_draw"])
    synth(load_spec(truth), tmp_path / "meas.csv")
    summary = load_measurements(tmp_path / "meas.csv").summary()
    spec = load_spec(base)
    c = candidates_for(spec, summary, ["liquid_bridge"])[0]
    start = spec.with_effect(c.effect_spec(), [c.free(0.0)])
    fits = {}
    for method in ("full", "broyden"):
        ev = _Counting(start, summary, cache=tmp_path / f"runs_{method}")
        fit = calibrate(start, summary, evaluator=ev, max_iter=10, jacobian=method)
        assert fit.points == len(ev.asked), method
        assert fit.points <= planned_points(start, summary, None, 10, jacobian=method)
        assert fit.stopped == "converged", (method, fit.stopped)
        fits[method] = fit
    full, broy = fits["full"], fits["broyden"]
    assert broy.chi2 == pytest.approx(full.chi2, rel=0.01)
    assert broy.values["phi_liquid_bridge"] == pytest.approx(full.values["phi_liquid_bridge"], rel=0.01)
    assert broy.values["mus"] == pytest.approx(full.values["mus"], abs=0.005)
    assert broy.values["mur"] == pytest.approx(full.values["mur"], abs=0.003)
    assert broy.sd["phi_liquid_bridge"] == pytest.approx(full.sd["phi_liquid_bridge"], rel=0.05)
    assert broy.points <= 0.5 * full.points, (broy.points, full.points)
    assert full.jacobians_broyden == 0 and full.jacobians_full == len(full.iterations) - 1
    assert broy.jacobians_broyden >= 2 and broy.jacobians_full >= 1
    # convergence is declared on a finite-difference Jacobian, so sd comes from one
    assert broy.jacobian_at_fit == "full"
    assert {"points", "jacobians_full", "jacobians_broyden", "stopped"} <= set(broy.to_dict())


# --- an analytic evaluator: exact control of the Jacobian's staleness ---------------------------


class _Analytic:
    """The Evaluator interface calibrate uses, over an analytic model without scatter."""

    def __init__(self, model, y, u=0.01):
        self.model = model
        self.summary = pd.DataFrame({"test": "t", "response": "r", "mean": np.asarray(y, float), "u": u})
        self.runs = self.cached = 0
        self.asked = []

    def evaluate(self, points, rows=None):
        self.asked += [tuple(sorted(p.values.items())) for p in points]
        m = np.array([self.model(p.values) for p in points])
        return m, np.full(m.shape, np.nan), np.ones(m.shape, int)

    def sim_uncertainty(self, sd, n, rows=None):
        return np.zeros(len(sd))

    def with_spec(self, spec):
        return self  # the model does not depend on the spec


_X = np.linspace(0, 1, 8)


def _curved(v):
    """A model whose Jacobian turns along the way (exponential in b, oscillating in a)."""
    return v["a"] * np.exp(3 * v["b"] * _X) + np.sin(4 * v["a"]) * _X


def _curved_spec(a0=0.8, b0=0.2):
    free = {"a": Free("a", a0, (0.0, 3.0), 0.1), "b": Free("b", b0, (-2.0, 2.0), 0.1)}
    return ModelSpec(None, {}, {}, free, [])


def test_a_broyden_jacobian_that_stops_improving_is_refreshed_by_finite_differences():
    """On a model whose Jacobian turns, the secant updates go stale: after two failed trials the
    finite-difference batch is evaluated again and the step from it is accepted; the fit reaches
    the optimum, and convergence is declared on a finite-difference Jacobian."""
    ev = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
    spec = _curved_spec()
    fit = calibrate(spec, ev.summary, evaluator=ev, max_iter=20)
    assert fit.values["a"] == pytest.approx(1.3, abs=1e-6) and fit.values["b"] == pytest.approx(0.7, abs=1e-6)
    hist = fit.iterations
    refreshed = [i for i, h in enumerate(hist) if h.get("refreshed") == "failed steps"]
    assert refreshed, [h.get("refreshed") for h in hist]
    for i in refreshed:
        h = hist[i]
        # two failed trials on the stale secants, then the refreshed Jacobian's step is taken
        assert h["trials"] >= 3 and h["jacobian"] == "full"
        assert h["chi2"] < hist[i - 1]["chi2"]
        assert hist[i - 1]["jacobian"] == "broyden" or hist[i - 1].get("refreshed") is None
    assert fit.jacobians_full == 1 + len([h for h in hist if h.get("refreshed")])
    assert fit.stopped == "converged" and fit.jacobian_at_fit == "full"
    assert fit.points == len(set(ev.asked)) <= planned_points(spec, None, None, 20)
    # the same without the refresh rule's help: every trial with its own finite differences
    ev2 = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
    full = calibrate(spec, ev2.summary, evaluator=ev2, max_iter=20, jacobian="full")
    assert full.values["a"] == pytest.approx(1.3, abs=1e-6)
    assert fit.points < full.points


def test_planned_points_bounds_the_cost_and_refresh_every_is_kept():
    """planned_points is an upper bound from any start; refresh_every N re-evaluates the batch after
    N Broyden updates; expected_points is the usual cost (every first trial accepted)."""
    spec = _curved_spec()
    p = 2
    assert planned_points(spec, None, None, 6) == 1 + p + 6 * 6 + 5 * p
    assert planned_points(spec, None, None, 6, jacobian="full") == 1 + p + 6 * 6 * (1 + p)
    assert expected_points(spec, None, 6) == 1 + p + 6 + p
    for a0, b0 in [(0.8, 0.2), (2.5, -1.0), (0.2, 1.5)]:
        for max_iter in (1, 3, 8):
            ev = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
            s = _curved_spec(a0, b0)
            fit = calibrate(s, ev.summary, evaluator=ev, max_iter=max_iter, refresh_every=2)
            assert fit.points == len(set(ev.asked)) <= planned_points(s, None, None, max_iter)
            # N = 2: a finite-difference batch every second accepted step (F b F b ...)
            kinds = "".join("F" if h["jacobian"] == "full" else "b" for h in fit.iterations[1:])
            assert "bb" not in kinds, kinds
    # without the rule, the same fit takes several secant steps in a row
    ev = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
    fit = calibrate(_curved_spec(), ev.summary, evaluator=ev, max_iter=8)
    assert "bbb" in "".join("F" if h["jacobian"] == "full" else "b" for h in fit.iterations[1:])


def test_budget_stops_after_the_last_iteration_that_fits_and_says_so():
    ev = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
    fit = calibrate(_curved_spec(), ev.summary, evaluator=ev, budget_s=0.0)
    assert fit.stopped.startswith("budget") and "0 of 6 iterations" in fit.stopped
    assert len(fit.iterations) == 1 and fit.points == 3
    roomy = calibrate(_curved_spec(), ev.summary, evaluator=ev, budget_s=3600.0, max_iter=20)
    free = calibrate(_curved_spec(), ev.summary, evaluator=ev, max_iter=20)
    assert roomy.values == free.values and roomy.stopped == "converged"


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"jacobian": "secant"}, "jacobian = 'secant'"),
        ({"refresh_every": 0}, "refresh_every = 0"),
        ({"budget_s": -1.0}, "budget_s = -1.0"),
    ],
)
def test_bad_calibrate_options_are_refused(kwargs, expected):
    ev = _Analytic(_curved, _curved({"a": 1.3, "b": 0.7}))
    with pytest.raises(InputError, match="calibrate") as exc:
        calibrate(_curved_spec(), ev.summary, evaluator=ev, **kwargs)
    assert expected in str(exc.value)
