"""Issue 10: building a one-input FuzzySystem has a bounded cost (no timing asserts).

The table of ``fuzzy/table.py`` is built only when its counted cost (candidate points,
pieces, kernel work of the fit) is within the budget; beyond it the system keeps the
general exact kernel and says so in ``tabulation``. Either way the values are the exact
centroid: compared here with the general kernel (``tabulate=False``), the oracle of
``test_fuzzy_table.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from puma_fuzzy.fuzzy import FuzzySystem, FuzzyVariable, Rule, Trapezoidal, triangular_partition
from puma_fuzzy.fuzzy import kernels as K
from puma_fuzzy.fuzzy import table as T


def _irregular_sets(rng, m):
    """m overlapping trapezoids with random vertices plus two end shoulders (covering)."""
    sets = {"L": Trapezoidal(-2.0, -2.0, -0.9, -0.3), "R": Trapezoidal(0.3, 0.9, 2.0, 2.0)}
    while len(sets) < m:
        p = np.sort(rng.uniform(-1.0, 1.0, 4))
        if np.min(np.diff(p)) > 0.01:
            sets[f"s{len(sets)}"] = Trapezoidal(*p)
    return sets


def _systems(n, seed=0, **options):
    rng = np.random.default_rng(seed)
    x = FuzzyVariable("x", (-1.0, 1.0), _irregular_sets(rng, n))
    u = FuzzyVariable("u", (-1.0, 1.0), _irregular_sets(rng, n))
    names = u.set_names
    rules = [Rule({"x": s}, names[(7 * i) % n]) for i, s in enumerate(x.set_names)]
    return (
        FuzzySystem([x], u, rules, **options),
        FuzzySystem([x], u, rules, tabulate=False, **options),
    )


def _pieces(fis):
    return len(fis.table_breakpoints) - 1


def _assert_budget_kept(fis):
    """A table, if built, is within MAX_PIECES and MAX_WORK."""
    if fis.tabulated:
        per_piece = (len(T._SAMPLES) + 2) * int(fis._I_general[K.N_IV])
        assert _pieces(fis) <= T.MAX_PIECES
        assert _pieces(fis) * per_piece <= T.MAX_WORK
        assert fis.tabulation == f"table of {_pieces(fis)} pieces"
    else:
        assert fis.tabulation.startswith("general exact kernel: ")


@pytest.mark.parametrize("n", [20, 30, 40, 100])
def test_many_irregular_sets_fall_back_to_the_general_kernel_with_the_reason(n):
    tab, gen = _systems(n)
    count = T.candidate_count(gen, gen._F, gen._I)
    if count > T.MAX_CANDIDATES:  # counted, never solved for
        assert not tab.tabulated
        assert f"{count} candidate breakpoints exceed MAX_CANDIDATES" in tab.tabulation
    _assert_budget_kept(tab)
    x = np.random.default_rng(n).uniform(-1.0, 1.0, 500)
    np.testing.assert_allclose(
        tab.evaluate(x[:, None]), gen.evaluate(x[:, None]), rtol=0, atol=1e-12
    )


def test_hundred_irregular_sets_exceed_the_candidate_budget():
    tab, gen = _systems(100)
    assert T.candidate_count(gen, gen._F, gen._I) > T.MAX_CANDIDATES
    assert not tab.tabulated and tab.table_breakpoints is None
    x = np.linspace(-1.0, 1.0, 501)
    np.testing.assert_array_equal(
        tab.evaluate(x[:, None]), gen.evaluate(x[:, None])
    )  # the same kernel


def test_hundred_set_partition_is_tabulated_with_its_known_pieces():
    """n triangles in a partition, rules S -> S: pieces at the vertices and the midpoints."""
    names = [f"s{i}" for i in range(100)]
    e = FuzzyVariable("e", (-1.0, 1.0), triangular_partition(names))
    u = FuzzyVariable("u", (-1.0, 1.0), triangular_partition(names))
    rules = [Rule({"e": s}, s) for s in names]
    tab = FuzzySystem([e], u, rules)
    gen = FuzzySystem([e], u, rules, tabulate=False)
    assert tab.tabulated
    _assert_budget_kept(tab)
    np.testing.assert_allclose(tab.table_breakpoints, np.linspace(-1, 1, 199), atol=1e-14)
    x = np.random.default_rng(1).uniform(-1.0, 1.0, 20_000)
    np.testing.assert_allclose(
        tab.evaluate(x[:, None]), gen.evaluate(x[:, None]), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("seed", range(4))
def test_candidate_count_bounds_the_critical_points(seed):
    _, gen = _systems(8, seed=seed)
    bounds = T._input_lines(gen._F, gen._I)[0]
    pts = T.critical_points(gen, gen._F, gen._I)
    assert len(pts) - len(bounds) <= T.candidate_count(gen, gen._F, gen._I)


@pytest.mark.parametrize(
    "budget,value,reason",
    [
        ("MAX_CANDIDATES", 10, "candidate breakpoints exceed MAX_CANDIDATES = 10"),
        ("MAX_PIECES", 5, "exceed MAX_PIECES = 5 or MAX_WORK"),
        ("MAX_WORK", 100, "or MAX_WORK = 100"),
    ],
)
def test_each_budget_is_enforced_and_named(monkeypatch, budget, value, reason):
    monkeypatch.setattr(T, budget, value)
    tab, gen = _systems(6, seed=3)
    assert not tab.tabulated
    assert reason in tab.tabulation
    x = np.linspace(-1.0, 1.0, 101)
    np.testing.assert_array_equal(tab.evaluate(x[:, None]), gen.evaluate(x[:, None]))


def test_small_systems_are_still_tabulated():
    tab, gen = _systems(6, seed=3)
    assert tab.tabulated
    _assert_budget_kept(tab)
    assert gen.tabulation == "general exact kernel: tabulate=False"
    x = np.random.default_rng(2).uniform(-1.0, 1.0, 5000)
    np.testing.assert_allclose(
        tab.evaluate(x[:, None]), gen.evaluate(x[:, None]), rtol=0, atol=1e-12
    )
