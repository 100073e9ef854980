"""paper_fis(peak=...) and the Zhao systems' AND operator, against scikit-fuzzy 0.5.0.

Oracle: ``skfuzzy.control.ControlSystemSimulation`` on the same triangles (universes that
hold every vertex; 1e-4 as in tests/test_fuzzy_vs_skfuzzy.py), and closed forms.
"""

from __future__ import annotations

import numpy as np
import pytest
import skfuzzy as fuzz
from skfuzzy import control as ctrl

from puma_fuzzy.control.scheduler import paper_scheduler, zhao_scheduler
from puma_fuzzy.errors import FuzzyError
from puma_fuzzy.fuzzy import PAPER_SETS, ZHAO_SETS, paper_fis, zhao_fis
from puma_fuzzy.fuzzy.presets import ZHAO_KD_TABLE, ZHAO_KP_TABLE

pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)

PEAKS = (0.2, 0.5, 0.8)


def _skfuzzy_paper(peak, xs):
    """u(x) of scikit-fuzzy's Mamdani system on the sets written out by hand."""
    uni = np.linspace(-1, 1, 201)  # step 0.01: holds +-peak for every peak in PEAKS
    p = peak
    abc = {
        "N": [-1, -1, -p],
        "SN": [-1, -p, 0],
        "Z": [-p, 0, p],
        "SP": [0, p, 1],
        "P": [p, 1, 1],
    }
    x = ctrl.Antecedent(uni, "x")
    u = ctrl.Consequent(uni, "u")
    for name, v in abc.items():
        x[name] = fuzz.trimf(uni, v)
        u[name] = fuzz.trimf(uni, v)
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem([ctrl.Rule(x[s], u[s]) for s in abc]))
    sim.input["x"] = xs
    sim.compute()
    return sim.output["u"]


@pytest.mark.parametrize("peak", PEAKS)
def test_paper_fis_peak_matches_skfuzzy_and_its_closed_forms(rng, peak):
    xs = np.concatenate([rng.uniform(-1, 1, 120), [-1.0, -peak, 0.0, peak, 1.0]])
    fis = paper_fis(peak)
    ours = fis.evaluate(xs[:, None])
    np.testing.assert_allclose(ours, _skfuzzy_paper(peak, xs), atol=1e-4)
    # closed forms: u(0) = 0, u(+-1) = +-(2 + peak)/3 (centroid of the clipped shoulder), odd
    np.testing.assert_allclose(ours[-5:][[2, 4]], [0.0, (2 + peak) / 3], atol=1e-12)
    np.testing.assert_allclose(fis.evaluate(-xs[:, None]), -ours, atol=1e-12)
    assert np.isclose(fis.output_range()[1], (2 + peak) / 3, atol=1e-12)
    # the sets are a partition of unity with feet at the neighbouring peaks
    mu = np.array([fis.inputs[0].sets[s](xs) for s in PAPER_SETS])
    np.testing.assert_allclose(mu.sum(axis=0), 1.0, atol=1e-12)


@pytest.mark.parametrize("peak", PEAKS)
def test_tabulated_path_holds_for_other_peaks(rng, peak):
    tab = paper_fis(peak)
    gen = paper_fis(peak, tabulate=False)
    assert tab.tabulated and not gen.tabulated
    xs = np.concatenate([rng.uniform(-1, 1, 2000), np.linspace(-1, 1, 401)])
    np.testing.assert_allclose(tab.evaluate(xs[:, None]), gen.evaluate(xs[:, None]), atol=1e-12)


def test_default_peak_is_the_even_partition_of_the_paper():
    from puma_fuzzy.fuzzy import FuzzySystem, FuzzyVariable, Rule, triangular_partition

    x = FuzzyVariable("x", (-1.0, 1.0), triangular_partition(PAPER_SETS))
    u = FuzzyVariable("u", (-1.0, 1.0), triangular_partition(PAPER_SETS))
    even = FuzzySystem([x], u, [Rule({"x": s}, s) for s in PAPER_SETS])
    xs = np.linspace(-1, 1, 1001)[:, None]
    np.testing.assert_allclose(paper_fis().evaluate(xs), even.evaluate(xs), atol=1e-14)


@pytest.mark.parametrize("peak", [0, 1, -0.2, 1.5, float("nan"), True, "0.5", None])
def test_paper_fis_refuses_a_peak_outside_the_open_unit_interval(peak):
    with pytest.raises(FuzzyError, match=r"0 < peak < 1; got"):
        paper_fis(peak)
    with pytest.raises(FuzzyError, match=r"0 < peak < 1; got"):
        paper_scheduler(3, peak=peak)


def test_paper_scheduler_passes_the_peak_through(rng):
    peak, G1 = 0.3, 1 / np.deg2rad(10.0)
    sched = paper_scheduler(3, peak=peak, Kp_min=300.0, Kp_max=1200.0)
    e = rng.uniform(-np.deg2rad(10), np.deg2rad(10), (40, 3))
    Kp, _ = sched.gains(e, np.zeros_like(e))
    u = _skfuzzy_paper(peak, (G1 * e).ravel()).reshape(e.shape)
    np.testing.assert_allclose(Kp, 300.0 + 900.0 * np.abs(u) / ((2 + peak) / 3), atol=0.2)


@pytest.mark.parametrize("gain, table", [("kp", ZHAO_KP_TABLE), ("kd", ZHAO_KD_TABLE)])
def test_zhao_with_product_and_matches_skfuzzy(rng, gain, table):
    fis = zhao_fis(gain, and_method="prod")
    assert fis.and_method == "prod"
    uni_in, uni_out = np.linspace(-1, 1, 211), np.linspace(0, 1, 201)

    def var(cls, v, uni):
        sk = cls(uni, v.name)
        for name, mf in v.sets.items():
            sk[name] = fuzz.trimf(uni, [mf.a, mf.b, mf.c])
        return sk

    e = var(ctrl.Antecedent, fis.inputs[0], uni_in)
    de = var(ctrl.Antecedent, fis.inputs[1], uni_in)
    k = var(ctrl.Consequent, fis.output, uni_out)
    rules = [
        ctrl.Rule(e[ZHAO_SETS[i]] & de[ZHAO_SETS[j]], k[table[i][j]], and_func=np.multiply)
        for i in range(7)
        for j in range(7)
    ]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    X = rng.uniform(-1, 1, (100, 2))
    sim.input["e"], sim.input["de"] = X[:, 0], X[:, 1]
    sim.compute()
    ours = fis.evaluate(X)
    np.testing.assert_allclose(ours, sim.output[fis.output.name], atol=1e-4)
    # product and min really differ off the grid of set peaks
    assert np.abs(ours - zhao_fis(gain).evaluate(X)).max() > 1e-3


def test_zhao_scheduler_and_method_reaches_both_systems(rng):
    prod, mn = zhao_scheduler(3, and_method="prod"), zhao_scheduler(3)
    x = rng.uniform(-1, 1, (50, 2))
    e = np.repeat(x[:, :1], 3, axis=1) / prod.G1
    ed = np.repeat(x[:, 1:], 3, axis=1) / prod.G2
    Kp, Kv = prod.gains(e, ed)
    kp_u = zhao_fis("kp", and_method="prod").evaluate(x)
    kd_u = zhao_fis("kd", and_method="prod").evaluate(x)
    np.testing.assert_allclose(Kp[:, 0], 300 + 900 * (kp_u - 1 / 3) / (1 / 3), rtol=1e-9)
    np.testing.assert_allclose(Kv[:, 0], 35 + 35 * (kd_u - 1 / 3) / (1 / 3), rtol=1e-9)
    assert np.abs(Kp - mn.gains(e, ed)[0]).max() > 1.0
    with pytest.raises(FuzzyError, match="and_method must be 'min' or 'prod'"):
        zhao_scheduler(3, and_method="max")
