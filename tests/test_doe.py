"""warpdem.doe against the cotton-stalk paper's own tables (docs/paper.md) and independent recomputation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from warpdem.doe import (
    PB12_PAPER_TABLE5,
    Factor,
    UnreachableTargetError,
    box_behnken,
    central_composite,
    fit_response_surface,
    latin_hypercube,
    moisture_to_parameters,
    nearest_reachable,
    path_relative_errors,
    plackett_burman,
    reachable_range,
    solve_target,
    steepest_ascent_path,
    stepped_path,
    two_level_effects,
)
from warpdem.errors import InputError

# Table 3: Plackett–Burman factors; Table 5: the angles of its 12 runs (design = PB12_PAPER_TABLE5).
PB_FACTORS = [
    Factor("x0", 1.06, 1.28, "g/cm3"),
    Factor("x1", 0.05, 0.10),
    Factor("x2", 0.30, 0.60),
    Factor("x3", 0.30, 0.70),
    Factor("x4", 0.05, 0.10),
    Factor("x5", 0.30, 0.60),
    Factor("x6", 0.30, 0.70),
]
PB_ANGLES = [29.03, 30.13, 29.44, 25.72, 49.44, 37.51, 43.32, 26.48, 26.63, 44.43, 44.54, 43.65]
# Table 6
PAPER_EFFECTS = {"x0": -1.5, "x1": 3.95, "x2": 15.91, "x3": -1.42, "x4": 0.11, "x5": 2.43, "x6": 1.12}
PAPER_P = {"x0": 0.1471, "x1": 0.0091, "x3": 0.1646, "x4": 0.9046, "x5": 0.0436, "x6": 0.2501}

# Tables 8 and 9: Box–Behnken in coded units, and the angles.
BB_FACTORS = [Factor("x1", 0.06, 0.08), Factor("x2", 0.35, 0.45), Factor("x5", 0.35, 0.45)]
BB_TABLE9 = np.array(
    [
        [-1, 1, 0, 52.66], [0, 0, 0, 36.55], [0, 0, 0, 32.21], [0, 0, 0, 38.19], [-1, 0, 1, 49.36],
        [0, 0, 0, 42.48], [0, 0, 0, 35.97], [-1, 0, -1, 20.99], [-1, -1, 0, 33.51], [1, 0, 1, 53.18],
        [0, 1, -1, 35.63], [1, -1, 0, 44.94], [1, 0, -1, 33.25], [0, -1, 1, 46.84], [1, 1, 0, 57.92],
        [0, -1, -1, 23.51], [0, 1, 1, 56.46],
    ]
)  # fmt: skip
EQ2 = [0.01222, -0.3652, 24.765]  # angle(moisture %), Eq. 2


@pytest.fixture(scope="module")
def bbd():
    return fit_response_surface(BB_TABLE9[:, :3], BB_TABLE9[:, 3], BB_FACTORS, response="angle")


# ---- designs ------------------------------------------------------------------------------------


def test_factor_coding_round_trip():
    """Coded −1/0/+1 are the low/centre/high actual values, and decode(code(x)) = x."""
    f = Factor("mu", 0.3, 0.6)
    assert f.decode([-1, 0, 1]).tolist() == pytest.approx([0.3, 0.45, 0.6])
    x = np.array([0.31, 0.5, 0.77])
    assert f.decode(f.code(x)) == pytest.approx(x)
    with pytest.raises(InputError, match="high > low"):
        Factor("bad", 1.0, 1.0)


def test_plackett_burman_is_orthogonal_12_runs():
    """PB for up to 11 factors has 12 balanced, mutually orthogonal ±1 columns; actual units decode."""
    d = plackett_burman(PB_FACTORS)
    assert d.coded.shape == (12, 7)
    assert d.coded.T @ d.coded == pytest.approx(12 * np.eye(7))
    assert d.coded.sum(axis=0) == pytest.approx(np.zeros(7))
    frame = d.to_frame()
    assert set(frame["x2"].round(9)) == {0.30, 0.60}
    paper = plackett_burman(PB_FACTORS, order="paper")
    assert np.array_equal(paper.coded, PB12_PAPER_TABLE5)
    assert paper.coded.T @ paper.coded == pytest.approx(12 * np.eye(7))


def test_box_behnken_central_composite_latin_hypercube_shapes():
    """BBD(3, 5 centre points) has 17 runs; rotatable CCD has α = 1.682; LHS is seeded and stratified."""
    bb = box_behnken(BB_FACTORS)
    assert bb.n_runs == 17 and (np.abs(bb.coded).sum(axis=1) == 0).sum() == 5
    cc = central_composite(BB_FACTORS, centre_points=(0, 6), alpha="rotatable")
    assert cc.n_runs == 20 and np.abs(cc.coded).max() == pytest.approx(8**0.25, rel=1e-6)
    a = latin_hypercube(BB_FACTORS, 10, seed=3)
    b = latin_hypercube(BB_FACTORS, 10, seed=3)
    assert np.array_equal(a.coded, b.coded) and np.abs(a.coded).max() <= 1
    for j in range(3):  # one point per tenth of each axis
        assert sorted(np.floor((a.coded[:, j] + 1) / 0.2).astype(int)) == list(range(10))
    r = bb.randomized(seed=1)
    assert sorted(r.run_order) == list(range(1, 18))
    frame = r.to_frame(coded=True)
    assert frame["run"].tolist() == list(range(1, 18))
    assert frame[["x1", "x2", "x5"]].to_numpy() == pytest.approx(bb.coded[frame["std"].to_numpy() - 1])


def test_paper_steepest_ascent_table7():
    """The stepped path of Table 7 is rebuilt, and its step 3 (nearest 29.26°) is the BBD centre."""
    factors = [PB_FACTORS[1], PB_FACTORS[2], PB_FACTORS[5]]
    path = stepped_path(factors, [0.05, 0.30, 0.30], [0.01, 0.05, 0.05], n_steps=5)
    assert path["x1"].to_numpy() == pytest.approx([0.05, 0.06, 0.07, 0.08, 0.09])
    assert path["x5"].to_numpy() == pytest.approx([0.30, 0.35, 0.40, 0.45, 0.50])
    rel, best = path_relative_errors([26.83, 27.53, 30.03, 33.51, 37.56], 29.26)
    # the paper prints 28.336 for step 5: (37.56 - 29.26) / 29.26 = 28.366 %, two digits swapped
    assert rel == pytest.approx([8.305, 5.913, 2.632, 14.525, 28.366], abs=6e-4)
    assert best == 2
    assert path.loc[best, ["x1", "x2", "x5"]].to_numpy() == pytest.approx([f.centre for f in BB_FACTORS])


def test_steepest_ascent_steps_proportional_to_coefficients():
    """Steepest-ascent steps in coded units are proportional to the coefficients; the base factor
    moves its stated actual step."""
    factors = [PB_FACTORS[1], PB_FACTORS[2], PB_FACTORS[5]]
    b = [1.975, 7.955, 1.2167]
    path = steepest_ascent_path(factors, b, base_step=0.05, n_steps=4, start="low")
    dz = np.diff(path[["x1_coded", "x2_coded", "x5_coded"]].to_numpy(), axis=0)
    assert dz / dz[:, [1]] == pytest.approx(np.tile(np.array(b) / b[1], (3, 1)))
    assert np.diff(path["x2"]) == pytest.approx([0.05] * 3)
    down = steepest_ascent_path(factors, b, base_step=0.05, n_steps=2, direction=-1)
    assert (np.diff(down["x1"]) < 0).all()


# ---- effects ------------------------------------------------------------------------------------


def test_paper_plackett_burman_effects_table6():
    """Table 5's angles give Table 6's effects (2 decimals), p values (4 decimals) and x2 > x1 > x5."""
    eff = two_level_effects(PB12_PAPER_TABLE5, PB_ANGLES, [f.name for f in PB_FACTORS]).set_index("factor")
    for name, e in PAPER_EFFECTS.items():
        assert eff.loc[name, "effect"] == pytest.approx(e, abs=0.006)
    for name, p in PAPER_P.items():
        assert eff.loc[name, "p"] == pytest.approx(p, abs=5e-5)
    assert eff.loc["x2", "p"] < 1e-4
    significant = eff[eff["p"] < 0.05].sort_values("rank").index.tolist()
    assert significant == ["x2", "x1", "x5"]
    assert eff["ss"].to_numpy() == pytest.approx(12 * eff["effect"].to_numpy() ** 2 / 4)
    assert eff.attrs["df_resid"] == 4


# ---- response surfaces --------------------------------------------------------------------------


def test_paper_box_behnken_anova_table10(bbd):
    """The full quadratic on Table 9 gives Table 10's SS (2 decimals) and R² = 0.963 (printed: 0.9900)."""
    a = bbd.anova().set_index("source")
    printed = {
        "Model": 1840.91, "Residual": 71.30, "Lack of Fit": 15.68, "Pure Error": 55.62, "Cor Total": 1912.22,
        "x1": 134.23, "x2": 362.75, "x5": 1068.61, "x1^2": 80.82, "x2^2": 141.46,
    }  # fmt: skip
    for source, ss in printed.items():
        assert a.loc[source, "ss"] == pytest.approx(ss, abs=0.006), source
    assert a.loc[["Model", "Residual", "Lack of Fit", "Pure Error", "Cor Total"], "df"].tolist() == [
        9,
        7,
        3,
        4,
        16,
    ]
    s = bbd.fit_statistics()
    assert s["r2"] == pytest.approx(0.963, abs=5e-4)  # the paper prints 0.9900 (inconsistent with its SS)
    assert s["adj_r2"] == pytest.approx(1 - (71.305 / 7) / (1912.2184 / 16), abs=1e-4)
    assert s["cv_pct"] == pytest.approx(100 * s["std_dev"] / BB_TABLE9[:, 3].mean())


def test_paper_eq3_is_the_full_quadratic_in_actual_units(bbd):
    """Eq. 3's six printed coefficients are those of the full quadratic in actual units; the
    extraction lost its x1x2, x1x5, x2x5 and x5² terms (hence 426.7° at the centre)."""
    coef = bbd.coefficients("actual").set_index("term")["estimate"]
    eq3 = {
        "Intercept": 58.1375,
        "x1": -2802.125,
        "x2": -1404.175,
        "x5": 1351.75,
        "x1^2": 43812.5,
        "x2^2": 2318.5,
    }
    for term, value in eq3.items():
        assert coef[term] == pytest.approx(value, rel=1e-9, abs=1e-9)
    rng = np.random.default_rng(0)
    z = rng.uniform(-1, 1, (20, 3))
    x = np.column_stack([f.decode(z[:, j]) for j, f in enumerate(BB_FACTORS)])
    powers = {
        "Intercept": (0, 0, 0), "x1": (1, 0, 0), "x2": (0, 1, 0), "x5": (0, 0, 1), "x1*x2": (1, 1, 0),
        "x1*x5": (1, 0, 1), "x2*x5": (0, 1, 1), "x1^2": (2, 0, 0), "x2^2": (0, 2, 0), "x5^2": (0, 0, 2),
    }  # fmt: skip
    actual = sum(coef[t] * np.prod(x ** np.array(p), axis=1) for t, p in powers.items())
    assert actual == pytest.approx(bbd.predict(z), rel=1e-9)


def test_anova_agrees_with_statsmodels_formula_and_lack_of_fit_test(bbd):
    """Term SS equal statsmodels' Type III ANOVA; LOF F equals the nested test against cell means."""
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    df = pd.DataFrame(BB_TABLE9, columns=["a", "b", "d", "y"])
    full = smf.ols("y ~ (a + b + d)**2 + I(a**2) + I(b**2) + I(d**2)", df).fit()
    t3 = anova_lm(full, typ=3)
    ours = bbd.anova().set_index("source")["ss"]
    assert ours["x1*x5"] == pytest.approx(t3.loc["a:d", "sum_sq"], rel=1e-9)
    assert ours["x5^2"] == pytest.approx(t3.loc["I(d ** 2)", "sum_sq"], rel=1e-9)
    df["cell"] = [f"{a}{b}{d}" for a, b, d in BB_TABLE9[:, :3]]
    cells = smf.ols("y ~ C(cell)", df).fit()
    nested = anova_lm(full, cells)
    lof = bbd.anova().set_index("source").loc["Lack of Fit"]
    assert lof["f"] == pytest.approx(nested["F"].iloc[1], rel=1e-9)
    assert lof["p"] == pytest.approx(nested["Pr(>F)"].iloc[1], rel=1e-9)
    centre = BB_TABLE9[(BB_TABLE9[:, :3] == 0).all(axis=1), 3]
    assert bbd.anova().set_index("source").loc["Pure Error", "ss"] == pytest.approx(4 * centre.var(ddof=1))


def test_predicted_r2_equals_brute_force_leave_one_out(bbd):
    """PRESS from leverages equals refitting 17 times with one run left out."""
    press = 0.0
    for i in range(len(BB_TABLE9)):
        keep = np.arange(len(BB_TABLE9)) != i
        s = fit_response_surface(BB_TABLE9[keep, :3], BB_TABLE9[keep, 3], BB_FACTORS)
        press += float(BB_TABLE9[i, 3] - s.predict(BB_TABLE9[i, :3])[0]) ** 2
    stats = bbd.fit_statistics()
    assert stats["press"] == pytest.approx(press, rel=1e-9)
    assert stats["pred_r2"] == pytest.approx(1 - press / 1912.2183529, rel=1e-6)


def test_adequate_precision_definition(bbd):
    """Adeq Precision = (max Ŷ − min Ŷ) / sqrt(mean of V(Ŷ_i)), the mean prediction variance over the runs."""
    x = np.column_stack([np.prod(BB_TABLE9[:, :3] ** np.array(t), axis=1) for t in bbd.terms])
    v = np.diag(x @ np.linalg.inv(x.T @ x) @ x.T) * bbd.result.mse_resid
    yhat = bbd.predict(BB_TABLE9[:, :3])
    assert bbd.fit_statistics()["adeq_precision"] == pytest.approx(
        (yhat.max() - yhat.min()) / np.sqrt(v.mean())
    )


def test_reduced_model_keeps_hierarchy_and_matches_eq3_terms():
    """Backward elimination (alpha 0.10) on Table 9 keeps x1, x2, x5, x1², x2² — Eq. 3's terms — and
    never drops a main effect while its square or interaction stays."""
    s = fit_response_surface(BB_TABLE9[:, :3], BB_TABLE9[:, 3], BB_FACTORS, model="reduced")
    assert s.term_names == ["Intercept", "x1", "x2", "x5", "x1^2", "x2^2"]
    assert [t for t, _ in s.removed] == ["x2*x5", "x1*x2", "x1*x5", "x5^2"]
    assert all(p > 0.10 for _, p in s.removed)
    # a weak main effect with a strong square survives (hierarchy)
    z = BB_TABLE9[:, :3]
    y = 10 * z[:, 0] ** 2 + 3 * z[:, 1] + np.random.default_rng(1).normal(0, 0.01, len(z))
    h = fit_response_surface(z, y, BB_FACTORS, model="reduced")
    assert "x1^2" in h.term_names and "x1" in h.term_names


def test_quadratic_on_two_level_design_is_refused():
    """A quadratic cannot be fitted to a two-level design: the error names the factor and its levels."""
    with pytest.raises(InputError, match="factor 'x0' takes only 2 levels"):
        fit_response_surface(PB12_PAPER_TABLE5, PB_ANGLES, PB_FACTORS, model="quadratic")
    s = fit_response_surface(PB12_PAPER_TABLE5, PB_ANGLES, PB_FACTORS, model="reduced")
    assert "reduced from linear" in s.notes[0] and "x2" in s.term_names


# ---- inverse ------------------------------------------------------------------------------------


def test_inverse_solutions_hit_target_inside_box(bbd):
    """Every returned solution predicts the target within 1e-6 and lies in the coded box; the chosen
    one is the nearest to the centre among them."""
    sol = solve_target(bbd, 29.26, n_samples=300, seed=2)
    assert abs(sol.chosen_prediction - 29.26) < 1e-6
    assert abs(bbd.predict(sol.chosen_coded)[0] - 29.26) < 1e-6
    assert len(sol.samples_coded) >= 100
    assert np.abs(bbd.predict(sol.samples_coded) - 29.26).max() < 1e-6
    assert np.abs(sol.samples_coded).max() <= 1 and np.abs(sol.chosen_coded).max() <= 1
    assert np.linalg.norm(sol.chosen_coded) <= np.linalg.norm(sol.samples_coded, axis=1).min() + 1e-9
    assert "nearest to the design centre" in sol.rule
    chosen = sol.chosen()
    assert all(f.low <= chosen[f.name] <= f.high for f in BB_FACTORS)


def test_inverse_nearest_point_on_a_plane_is_the_projection():
    """For a linear surface the chosen solution is the orthogonal projection of the centre onto the plane."""
    z = box_behnken(BB_FACTORS, centre_points=3).coded
    b = np.array([2.0, -1.0, 0.5])
    s = fit_response_surface(z, 10 + z @ b, BB_FACTORS, model="linear")
    sol = solve_target(s, 11.0)
    assert sol.chosen_coded == pytest.approx(b * 1.0 / (b @ b), abs=1e-6)


def test_nearest_reachable_is_the_box_extreme_nearest_the_centre(bbd):
    """An unreachable target gets the box's extreme on its side (checked on a dense grid); a flat
    direction is settled towards the design centre; a reachable one is solve_target's solution."""
    lo, hi = reachable_range(bbd)
    g = np.linspace(-1, 1, 41)
    grid = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T
    pred = bbd.predict(grid)
    up = nearest_reachable(bbd, 80.0)
    assert up.chosen_prediction == pytest.approx(hi, abs=1e-6) and up.chosen_prediction >= pred.max() - 1e-9
    down = nearest_reachable(bbd, 0.0)
    assert down.chosen_prediction == pytest.approx(lo, abs=1e-6) and "minimum" in down.rule
    assert np.abs(up.chosen_coded).max() <= 1 and len(up.samples_coded) == 0
    assert nearest_reachable(bbd, 40.0).chosen_prediction == pytest.approx(40.0, abs=1e-6)
    # linear surface in x0 only: every point with x0 = 1 reaches the maximum; the nearest to the
    # centre has the other two coordinates at 0
    z = box_behnken(BB_FACTORS, centre_points=3).coded
    s = fit_response_surface(z, 10 + 2 * z[:, 0], BB_FACTORS, model="linear")
    flat = nearest_reachable(s, 20.0)
    assert flat.chosen_coded == pytest.approx([1.0, 0.0, 0.0], abs=1e-4)


def test_unreachable_target_names_the_range(bbd):
    """A target outside the box's reachable range raises, naming min and max (checked on a dense grid)."""
    lo, hi = reachable_range(bbd)
    g = np.linspace(-1, 1, 41)
    grid = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T
    pred = bbd.predict(grid)
    assert lo <= pred.min() + 1e-9 and hi >= pred.max() - 1e-9
    assert lo == pytest.approx(pred.min(), abs=0.05) and hi == pytest.approx(pred.max(), abs=0.05)
    with pytest.raises(UnreachableTargetError, match=r"reachable range .*\[17\.9\d*, 63\.1\d*\]"):
        solve_target(bbd, 80.0)
    with pytest.raises(InputError):
        solve_target(bbd, 10.0)


def test_moisture_to_parameters_composes_eq2_and_surface(bbd):
    """For each moisture the parameters predict Eq. 2's angle and lie in the design box."""
    m = [26.47, 32.01, 39.61, 46.79, 52.13]
    table = moisture_to_parameters(EQ2, bbd, m)
    assert table["moisture"].tolist() == m
    assert table["target"].to_numpy() == pytest.approx(np.polyval(EQ2, m))
    assert np.abs(table["predicted"] - table["target"]).max() < 1e-6
    for f in BB_FACTORS:
        assert table[f.name].between(f.low, f.high).all()
    with pytest.raises(UnreachableTargetError, match="moisture 90"):
        moisture_to_parameters(EQ2, bbd, [90.0])


def test_paper_table11_parameters_lie_near_our_level_sets(bbd):
    """The paper's Table 11 parameter sets (3 decimals) are predicted by the refit surface within 1.1°
    of their targets (within 0.4° for four of five): same surface family, different chosen points."""
    t11 = np.array(
        [[0.068, 0.385, 0.360, 23.58], [0.061, 0.397, 0.364, 25.81], [0.074, 0.413, 0.353, 29.26],
         [0.063, 0.384, 0.399, 34.55], [0.074, 0.355, 0.406, 38.92]]
    )  # fmt: skip
    err = np.abs(bbd.predict_actual(t11[:, :3]) - t11[:, 3])
    assert err.max() < 1.1 and np.sort(err)[3] < 0.4


def test_response_surface_plots_write_png(bbd, tmp_path):
    """Contour and 3-D surface plots are written as PNG; an unknown factor name is an InputError."""
    from warpdem.doe.plots import plot_response_surface

    a = plot_response_surface(bbd, tmp_path / "c.png", x="x2", y="x5", hold={"x1": 0.065})
    b = plot_response_surface(bbd, tmp_path / "s.png", kind="surface")
    assert a.stat().st_size > 1000 and b.stat().st_size > 1000
    with pytest.raises(InputError, match="'x9' is not one of"):
        plot_response_surface(bbd, tmp_path / "x.png", x="x9")
