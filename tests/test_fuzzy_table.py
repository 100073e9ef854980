"""Exact table of one-input systems: equal to the general exact kernel and to brute force.

The oracle is the general exact-centroid kernel (``tabulate=False``), itself tested
against a 10^6-interval trapezoid rule in test_fuzzy_system.py; one brute-force check
here as well. Random systems: non-partition input sets (triangles, trapezoids, vertical
edges inside the universe, overlaps of three or more sets), random output sets, several
input sets per output set, rule weights, input sets without rules (empty aggregates).
"""

from __future__ import annotations

import numpy as np
import pytest
import skfuzzy as fuzz

from puma_fuzzy import FuzzyError, InputError, paper_scheduler, zhao_scheduler
from puma_fuzzy.fuzzy import (
    FuzzySystem,
    FuzzyVariable,
    Gaussian,
    Rule,
    Trapezoidal,
    Triangular,
    paper_fis,
    triangular_partition,
    zhao_fis,
)
from puma_fuzzy.fuzzy import table as T

ATOL = 1e-12  # on u, output universes of width <= 2


def _random_sets(rng, m, lo=-1.0, hi=1.0, vertical=True):
    """m random triangles/trapezoids in [lo, hi] plus end shoulders (the universe is covered)."""
    span = hi - lo
    sets = {
        "L": Trapezoidal(
            lo - 1, lo - 1, lo + 0.2 * span * rng.random(), lo + span * rng.uniform(0.5, 0.8)
        ),
        "R": Triangular(hi - span * rng.uniform(0.5, 0.8), hi, hi),
    }
    while len(sets) < m:
        p = np.sort(rng.uniform(lo, hi, 4))
        if np.min(np.diff(p)) < 0.02 * span:
            continue
        kind = rng.integers(4 if vertical else 2)
        name = f"s{len(sets)}"
        if kind == 0:
            sets[name] = Triangular(p[0], p[1], p[3])
        elif kind == 1:
            sets[name] = Trapezoidal(*p)
        elif kind == 2:  # vertical left edge inside the universe
            sets[name] = Trapezoidal(p[0], p[0], p[2], p[3])
        else:  # vertical right edge
            sets[name] = Triangular(p[0], p[2], p[2])
    return sets


def _random_system(rng, m_in=6, k_out=5, drop=0.0, weights=False, universe=(-1.0, 1.0), **options):
    inp = FuzzyVariable("x", universe, _random_sets(rng, m_in, *universe))
    out = FuzzyVariable("u", (-1.0, 1.0), _random_sets(rng, k_out, vertical=False))
    rules = []
    for s in inp.set_names:
        if rng.random() < drop:
            continue
        for _ in range(int(rng.integers(1, 3))):  # one or two consequents per input set
            w = float(rng.uniform(0.3, 1.0)) if weights else 1.0
            rules.append(Rule({"x": s}, str(rng.choice(out.set_names)), w))
    if not rules:
        rules.append(Rule({"x": inp.set_names[0]}, out.set_names[0]))
    return (
        FuzzySystem([inp], out, rules, **options),
        FuzzySystem([inp], out, rules, tabulate=False, **options),
    )


def _probe_points(fis):
    """Every piece boundary and input vertex, and their floating-point neighbours."""
    lo, hi = fis.inputs[0].universe
    pts = [fis.table_breakpoints]
    for mf in fis.inputs[0].sets.values():
        pts.append(mf.restricted(lo, hi)[0])
    p = np.concatenate(pts)
    p = np.concatenate([p, np.nextafter(p, -np.inf), np.nextafter(p, np.inf), p - 1e-9, p + 1e-9])
    return np.unique(np.clip(p, lo, hi))


def _assert_same(tab, gen, x):
    np.testing.assert_allclose(
        tab.evaluate(x[:, None]), gen.evaluate(x[:, None]), rtol=0, atol=ATOL
    )


# ---- equality with the general kernel -----------------------------------------------
def test_paper_fis_table_equals_the_general_kernel(rng):
    tab, gen = paper_fis(), paper_fis(tabulate=False)
    assert tab.tabulated and not gen.tabulated
    x = rng.uniform(-1.3, 1.3, 100_000)  # includes clipped inputs
    _assert_same(tab, gen, x)
    _assert_same(tab, gen, _probe_points(tab))
    # u(x) is odd and u(+-1) = +-5/6 (the paper's system, analytic)
    np.testing.assert_allclose(
        tab.evaluate(np.array([[-1.0], [0.0], [1.0]])), [-5 / 6, 0, 5 / 6], atol=1e-15
    )
    np.testing.assert_allclose(
        tab.evaluate(-x[:1000, None]), -tab.evaluate(x[:1000, None]), atol=1e-15
    )


@pytest.mark.parametrize("seed", range(8))
def test_random_one_input_systems_equal_the_general_kernel(seed):
    rng = np.random.default_rng(1000 + seed)
    tab, gen = _random_system(
        rng,
        m_in=int(rng.integers(3, 9)),
        k_out=int(rng.integers(2, 7)),
        weights=seed % 2 == 1,
        and_method="prod" if seed % 3 == 0 else "min",
    )
    assert tab.tabulated
    x = rng.uniform(-1.1, 1.1, 100_000)
    _assert_same(tab, gen, x)
    _assert_same(tab, gen, _probe_points(tab))


def test_other_universe_and_clipping_off(rng):
    tab, gen = _random_system(rng, universe=(0.0, 5.0), clip_inputs=False)
    x = rng.uniform(0.0, 5.0, 20_000)
    _assert_same(tab, gen, x)
    _assert_same(tab, gen, _probe_points(tab))
    with pytest.raises(InputError, match="outside its universe"):
        tab.evaluate(np.array([[5.5]]))
    with pytest.raises(InputError, match="must be finite"):
        tab.evaluate(np.array([[np.nan]]))


def test_empty_aggregates_match_the_general_kernel(rng):
    """Input sets without rules: the same points are empty (raise or empty_value)."""
    for seed in range(6):
        r = np.random.default_rng(seed)
        tab, gen = _random_system(r, m_in=7, drop=0.4, empty_value=-7.0)
        x = np.concatenate([r.uniform(-1, 1, 50_000), _probe_points(tab)])
        ut, ug = tab.evaluate(x[:, None]), gen.evaluate(x[:, None])
        np.testing.assert_array_equal(ut == -7.0, ug == -7.0)
        # within ~1e-6 of an empty point the general kernel's u errs by ~1e-17 / max W
        # (absolute rounding of its line values against an aggregate of height W)
        wmax = np.max(list(gen.output_strengths(x[:, None]).values()), axis=0)
        big = (wmax >= 1e-4) | (wmax == 0)
        np.testing.assert_allclose(ut[big], ug[big], rtol=0, atol=ATOL)
        np.testing.assert_allclose(ut[~big], ug[~big], rtol=0, atol=1e-9)
    # without empty_value both raise at the same (first) sample
    inp = FuzzyVariable("x", (-1, 1), triangular_partition(["N", "Z", "P"]))
    out = FuzzyVariable("u", (-1, 1), triangular_partition(["N", "Z", "P"]))
    rules = [Rule({"x": "N"}, "N"), Rule({"x": "P"}, "P")]
    tab = FuzzySystem([inp], out, rules)
    gen = FuzzySystem([inp], out, rules, tabulate=False)
    assert tab.tabulated
    for fis in (tab, gen):
        with pytest.raises(FuzzyError, match=r"empty aggregate at sample 1 \(x = \[0.0\]\)"):
            fis.evaluate(np.array([[0.3], [0.0]]))
    _assert_same(tab, gen, rng.uniform(-1, 1, 1000))
    # right next to the empty point x = 0, by hand: for x in (0, 1) only P = Triangular(0,
    # 1, 1) fires, at w = mu_P(x) = x, and A(y) = min(w, y) on [0, 1] (ramp, then plateau)
    for x in (1e-3, 1e-6, 1e-9, 1e-12):
        w = x
        area = w * w / 2 + w * (1 - w)
        moment = w**3 / 3 + w * (1 - w * w) / 2
        assert tab.evaluate(x) == pytest.approx(moment / area, abs=1e-14)
        assert tab.evaluate(-x) == pytest.approx(-moment / area, abs=1e-14)


def test_table_equals_brute_force_integral(rng):
    """Independent of our kernels: the centroid by a 10^6-interval trapezoid rule."""
    tab, _ = _random_system(rng, m_in=5, k_out=4, weights=True)
    y = np.linspace(-1.0, 1.0, 1_000_001)
    mus = [mf(y) for mf in tab.output.sets.values()]
    names = tab.output.set_names
    for x in rng.uniform(-1, 1, 5):
        W = np.zeros(len(names))
        for r in tab.rules:
            mu = tab.inputs[0].sets[r.antecedent["x"]](np.array([x]))[0]
            k = names.index(r.consequent)
            W[k] = max(W[k], r.weight * mu)
        A = np.zeros_like(y)
        for w, m in zip(W, mus, strict=True):
            np.maximum(A, np.minimum(w, m), out=A)
        ref = np.trapezoid(y * A, y) / np.trapezoid(A, y)
        assert tab.evaluate(x) == pytest.approx(ref, abs=1e-9)


def test_agrees_with_skfuzzy_defuzz_on_a_fine_sampling(rng):
    """The table's u(x) against skfuzzy.defuzz of the aggregate sampled at 200,001 points."""
    tab = paper_fis()
    y = np.linspace(-1, 1, 200_001)
    peaks = [-1, -0.5, 0, 0.5, 1]
    mfs = [fuzz.trimf(y, [peaks[max(k - 1, 0)], peaks[k], peaks[min(k + 1, 4)]]) for k in range(5)]
    for x in rng.uniform(-1, 1, 4):
        W = [
            fuzz.trimf(np.array([x]), [peaks[max(k - 1, 0)], peaks[k], peaks[min(k + 1, 4)]])[0]
            for k in range(5)
        ]
        A = np.max([np.minimum(w, m) for w, m in zip(W, mfs, strict=True)], axis=0)
        assert tab.evaluate(x) == pytest.approx(fuzz.defuzz(y, A, "centroid"), abs=1e-9)


# ---- when the table is (not) used -----------------------------------------------------
def test_only_exact_one_input_piecewise_linear_systems_are_tabulated():
    assert paper_fis().tabulated
    assert paper_fis().table_breakpoints is not None
    assert not paper_fis(n_points=201).tabulated
    assert paper_fis(n_points=201).table_breakpoints is None
    assert not zhao_fis("kp").tabulated
    x = FuzzyVariable("x", (-1, 1), {"a": Gaussian(-1, 0.5), "b": Gaussian(1, 0.5)})
    u = FuzzyVariable("u", (-1, 1), {"n": Triangular(-1, -1, 1), "p": Triangular(-1, 1, 1)})
    fis = FuzzySystem([x], u, [Rule({"x": "a"}, "n"), Rule({"x": "b"}, "p")])
    assert not fis.tabulated


def test_critical_points_of_the_paper_system():
    """Input vertices, plus x = +-0.25, +-0.75 where adjacent strengths meet at 1/2."""
    fis = paper_fis()
    np.testing.assert_allclose(fis.table_breakpoints, np.linspace(-1, 1, 9), atol=1e-15)


def test_fit_failure_keeps_the_general_kernel(monkeypatch, rng):
    """A tolerance no fit can meet: build_table gives up and the system stays general."""
    monkeypatch.setattr(T, "TOL", -1.0)
    monkeypatch.setattr(T, "MAX_DEPTH", 2)
    fis = paper_fis()
    assert not fis.tabulated
    x = rng.uniform(-1, 1, 1000)
    _assert_same(fis, paper_fis(tabulate=False), x)


# ---- scheduler ------------------------------------------------------------------------
def test_scheduler_table_equals_general_kernel(rng):
    tab, gen = paper_scheduler(), paper_scheduler(tabulate=False)
    E = rng.normal(0, 0.2, (20_000, 3))
    D = rng.normal(0, 1.5, (20_000, 3))
    for a, b in zip(tab.gains(E, D), gen.gains(E, D), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    signed = paper_scheduler(mode="signed"), paper_scheduler(mode="signed", tabulate=False)
    for a, b in zip(
        signed[0].gains(E[:500], D[:500]), signed[1].gains(E[:500], D[:500]), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    # Zhao (two inputs) has no table: both flags give the same kernel and values
    z1, z0 = zhao_scheduler(), zhao_scheduler()
    np.testing.assert_array_equal(z1.gains(E[:100], D[:100])[0], z0.gains(E[:100], D[:100])[0])


def test_one_state_gains_equal_batch_rows_and_raise_on_nan(rng):
    s = paper_scheduler(n_joints=4, G1=[1, 2, 3, 4])
    E, D = rng.normal(0, 0.3, (50, 4)), rng.normal(0, 2, (50, 4))
    Kp, Kv = s.gains(E, D)
    for i in range(50):
        a, b = s.gains(E[i], D[i])
        np.testing.assert_array_equal(a, Kp[i])
        np.testing.assert_array_equal(b, Kv[i])
    with pytest.raises(InputError, match=r"edot must be finite; got nan at index 2"):
        s.gains(np.zeros(4), np.array([0.0, 0.0, np.nan, 0.0]))
