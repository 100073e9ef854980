"""The engine against scikit-fuzzy 0.5.0.

1. Discretised methods vs ``skfuzzy.defuzz`` on the very same sampled aggregate (1e-9).
2. Whole systems vs ``skfuzzy.control.ControlSystemSimulation`` with the same sets
   (1e-4: scikit-fuzzy samples the sets on its universe and inserts extra breakpoints).
scikit-fuzzy costs ~2 ms per evaluation, so the evaluation counts stay near 200.
"""

from __future__ import annotations

import numpy as np
import pytest
import skfuzzy as fuzz
from skfuzzy import control as ctrl

from puma_fuzzy.fuzzy import (
    PAPER_SETS,
    ZHAO_SETS,
    FuzzySystem,
    FuzzyVariable,
    Rule,
    paper_fis,
    triangular_partition,
    zhao_fis,
)
from puma_fuzzy.fuzzy.presets import ZHAO_KD_TABLE, ZHAO_KP_TABLE

# scikit-fuzzy 0.5.0 calls np.maximum(a, b, out) positionally (deprecated in numpy 2.4)
pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)


def _monotone_two_input(n_points, method):
    """Two inputs x 5 sets, output 9 sets, cell (i, j) -> set i + j: fired sets adjacent,
    so the aggregate has no inner gap (scikit-fuzzy's bisector mishandles gaps)."""
    names5 = [f"a{i}" for i in range(5)]
    names9 = [f"o{i}" for i in range(9)]
    x = FuzzyVariable("x", (-1, 1), triangular_partition(names5))
    y = FuzzyVariable("y", (-1, 1), triangular_partition(names5))
    u = FuzzyVariable("u", (-1, 1), triangular_partition(names9))
    rules = [
        Rule({"x": names5[i], "y": names5[j]}, names9[i + j]) for i in range(5) for j in range(5)
    ]
    return FuzzySystem([x, y], u, rules, defuzzification=method, n_points=n_points)


@pytest.mark.parametrize("method", ["centroid", "bisector", "mom", "som", "lom"])
@pytest.mark.parametrize("n_points", [101, 1000])
def test_discretised_methods_equal_skfuzzy_defuzz(rng, method, n_points):
    systems = [
        (paper_fis(defuzzification=method, n_points=n_points), 1),
        (_monotone_two_input(n_points, method), 2),
    ]
    for fis, n_in in systems:
        X = rng.uniform(-1, 1, (40, n_in))
        ours = fis.evaluate(X)
        for i in range(len(X)):
            y, A = fis.aggregate(X[i])
            assert ours[i] == pytest.approx(fuzz.defuzz(y, A, method), abs=1e-9)


def _sk_variable(cls, var, universe):
    sk = cls(universe, var.name)
    for name, mf in var.sets.items():
        sk[name] = fuzz.trimf(universe, [mf.a, mf.b, mf.c])
    return sk


def test_paper_system_matches_skfuzzy_control_simulation(rng):
    fis = paper_fis()
    grid = paper_fis(n_points=201)
    uni = np.linspace(-1, 1, 201)
    x = _sk_variable(ctrl.Antecedent, fis.inputs[0], uni)
    u = _sk_variable(ctrl.Consequent, fis.output, uni)
    system = ctrl.ControlSystem([ctrl.Rule(x[s], u[s]) for s in PAPER_SETS])
    sim = ctrl.ControlSystemSimulation(system)
    xs = rng.uniform(-1, 1, 200)
    sim.input["x"] = xs
    sim.compute()
    ref = sim.output["u"]
    np.testing.assert_allclose(fis.evaluate(xs[:, None]), ref, atol=1e-4)
    np.testing.assert_allclose(grid.evaluate(xs[:, None]), ref, atol=1e-4)


@pytest.mark.parametrize("gain, table", [("kp", ZHAO_KP_TABLE), ("kd", ZHAO_KD_TABLE)])
def test_zhao_system_matches_skfuzzy_control_simulation(rng, gain, table):
    fis = zhao_fis(gain)
    uni_in = np.linspace(-1, 1, 211)  # holds the peaks k/3
    uni_out = np.linspace(0, 1, 201)
    e = _sk_variable(ctrl.Antecedent, fis.inputs[0], uni_in)
    de = _sk_variable(ctrl.Antecedent, fis.inputs[1], uni_in)
    k = _sk_variable(ctrl.Consequent, fis.output, uni_out)
    rules = [
        ctrl.Rule(e[ZHAO_SETS[i]] & de[ZHAO_SETS[j]], k[table[i][j]])
        for i in range(7)
        for j in range(7)
    ]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    X = rng.uniform(-1, 1, (100, 2))
    sim.input["e"] = X[:, 0]
    sim.input["de"] = X[:, 1]
    sim.compute()
    np.testing.assert_allclose(fis.evaluate(X), sim.output[fis.output.name], atol=1e-4)


def test_bisector_splits_the_area_in_half_even_across_a_gap():
    # scikit-fuzzy's bisector forgets the area before a zero-area segment when the half
    # point falls just after it (defuzz(linspace(0, 5, 6), [0, 1, 0, 0, 2, 0], "bisector")
    # = 4.22 instead of 3.71), so gapped aggregates are checked by the defining property:
    # equal areas on both sides.
    names = ["N", "Z", "P"]
    x = FuzzyVariable("x", (-1, 1), triangular_partition(names))
    u = FuzzyVariable("u", (-1, 1), triangular_partition(names))
    rules = [Rule({"x": "N"}, "N"), Rule({"x": "Z"}, "P"), Rule({"x": "P"}, "P")]
    fis = FuzzySystem([x], u, rules, defuzzification="bisector", n_points=401)
    xi = np.array([-0.3])  # fires N (0.3) and P (0.7): zero gap around u = 0
    b = fis.evaluate(xi)
    y, A = fis.aggregate(xi)
    assert np.any(A[(y > -0.1) & (y < 0.1)] == 0)
    yb = np.sort(np.append(y, b))
    Ab = np.interp(yb, y, A)
    left = np.trapezoid(Ab[yb <= b], yb[yb <= b])
    right = np.trapezoid(Ab[yb >= b], yb[yb >= b])
    assert left == pytest.approx(right, abs=1e-12)
