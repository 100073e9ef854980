"""Mamdani engine: exact centroid vs a brute-force integral, shapes, introspection, errors.

References are computed independently: memberships with scikit-fuzzy's trimf/trapmf,
firing strengths with numpy min/max, the centroid with a 10^6-interval trapezoid rule.
"""

from __future__ import annotations

import numpy as np
import pytest
import skfuzzy as fuzz

from puma_fuzzy import FuzzyError, InputError
from puma_fuzzy.fuzzy import (
    FuzzySystem,
    FuzzyVariable,
    Gaussian,
    Rule,
    Trapezoidal,
    Triangular,
    paper_fis,
    rules_from_table,
    triangular_partition,
)

BRUTE_N = 1_000_000  # intervals of the brute-force trapezoid rule


# ---- random systems, described by parameters both sides build from --------------------
def _random_output_sets(rng, k):
    """k continuous sets inside [-1, 1] (slopes <= 10) plus two shoulders at the ends."""
    specs = [
        ("tri", [-1.0, -1.0, float(rng.uniform(-0.8, -0.2))]),
        ("tri", [float(rng.uniform(0.2, 0.8)), 1.0, 1.0]),
    ]
    while len(specs) < k:
        p = np.sort(rng.uniform(-1, 1, 4))
        if np.min(np.diff(p)) < 0.1:
            continue
        if rng.random() < 0.5:
            specs.append(("tri", [p[0], p[1], p[3]]))
        else:
            specs.append(("trap", list(p)))
    return specs


def _random_partition(rng, m):
    while True:
        inner = np.sort(rng.uniform(-0.9, 0.9, m - 2))
        peaks = np.concatenate([[-1.0], inner, [1.0]])
        if np.min(np.diff(peaks)) > 0.1:
            break
    return [("tri", [peaks[max(i - 1, 0)], peaks[i], peaks[min(i + 1, m - 1)]]) for i in range(m)]


def _mf(spec):
    kind, p = spec
    return Triangular(*p) if kind == "tri" else Trapezoidal(*p)


def _sk(spec, x):
    kind, p = spec
    x = np.atleast_1d(np.asarray(x, dtype=float))
    return fuzz.trimf(x, p) if kind == "tri" else fuzz.trapmf(x, p)


def _build(in_specs, out_specs, rules, **options):
    inputs = [
        FuzzyVariable(f"x{v}", (-1.0, 1.0), {f"s{j}": _mf(sp) for j, sp in enumerate(specs)})
        for v, specs in enumerate(in_specs)
    ]
    out = FuzzyVariable("u", (-1.0, 1.0), {f"o{k}": _mf(sp) for k, sp in enumerate(out_specs)})
    rule_objs = [Rule({f"x{v}": f"s{j}" for v, j in enumerate(ante)}, f"o{c}") for ante, c in rules]
    return FuzzySystem(inputs, out, rule_objs, **options)


def _reference_strengths(in_specs, out_specs, rules, x, and_method="min"):
    W = np.zeros(len(out_specs))
    for ante, c in rules:
        mus = [_sk(in_specs[v][j], x[v])[0] for v, j in enumerate(ante)]
        w = np.prod(mus) if and_method == "prod" else min(mus)
        W[c] = max(W[c], w)
    return W


def _brute_centroid(out_specs, W):
    y = np.linspace(-1.0, 1.0, BRUTE_N + 1)
    A = np.zeros_like(y)
    for spec, w in zip(out_specs, W, strict=True):
        if w > 0:
            np.maximum(A, np.minimum(w, _sk(spec, y)), out=A)
    h = y[1] - y[0]
    area = h * (A.sum() - 0.5 * (A[0] + A[-1]))
    yA = y * A
    moment = h * (yA.sum() - 0.5 * (yA[0] + yA[-1]))
    return moment / area


def _random_case(rng, n_in, m_in=5, k_out=5):
    in_specs = [_random_partition(rng, m_in) for _ in range(n_in)]
    out_specs = _random_output_sets(rng, k_out)
    grids = np.meshgrid(*[range(m_in)] * n_in, indexing="ij")
    rules = [
        (tuple(int(g.flat[i]) for g in grids), int(rng.integers(k_out)))
        for i in range(grids[0].size)
    ]
    return in_specs, out_specs, rules


# ---- exactness --------------------------------------------------------------------
@pytest.mark.parametrize("n_in", [1, 2])
@pytest.mark.parametrize("and_method", ["min", "prod"])
def test_exact_centroid_equals_brute_force_integral(rng, n_in, and_method):
    # tolerance: the trapezoid rule errs by <= h^2/8 * (slope jump) per kink, h = 2e-6,
    # slopes <= 10: < 1e-10 on the moment; 1e-9 on the centroid is a safe bound.
    for _ in range(6):
        in_specs, out_specs, rules = _random_case(rng, n_in)
        fis = _build(in_specs, out_specs, rules, and_method=and_method)
        x = rng.uniform(-1, 1, n_in)
        W = _reference_strengths(in_specs, out_specs, rules, x, and_method)
        assert fis.evaluate(x) == pytest.approx(_brute_centroid(out_specs, W), abs=1e-9)


def test_paper_fis_reaches_five_sixths_at_the_ends():
    fis = paper_fis()
    np.testing.assert_allclose(
        fis.evaluate(np.array([[1.0], [-1.0], [0.0]])), [5 / 6, -5 / 6, 0], atol=1e-15
    )


def test_discretised_centroid_converges_to_exact(rng):
    in_specs, out_specs, rules = _random_case(rng, 2)
    exact = _build(in_specs, out_specs, rules)
    x = rng.uniform(-1, 1, (50, 2))
    ref = exact.evaluate(x)
    errors = [
        np.abs(_build(in_specs, out_specs, rules, n_points=n).evaluate(x) - ref).max()
        for n in (51, 501, 5001)
    ]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-5


def test_aggregate_vertices_are_exact_and_integrate_to_the_centroid(rng):
    in_specs, out_specs, rules = _random_case(rng, 2)
    fis = _build(in_specs, out_specs, rules)
    for _ in range(5):
        x = rng.uniform(-1, 1, 2)
        W = _reference_strengths(in_specs, out_specs, rules, x)
        y, A = fis.aggregate(x)
        ref = np.max(
            [np.minimum(w, _sk(sp, y)) for sp, w in zip(out_specs, W, strict=True)], axis=0
        )
        np.testing.assert_allclose(A, ref, atol=1e-12)
        # A is linear between vertices, so the midpoints must agree too
        mid = 0.5 * (y[1:] + y[:-1])
        ref_mid = np.max(
            [np.minimum(w, _sk(sp, mid)) for sp, w in zip(out_specs, W, strict=True)], axis=0
        )
        np.testing.assert_allclose(0.5 * (A[1:] + A[:-1]), ref_mid, atol=1e-12)
        area = np.trapezoid(A, y)
        y0, y1, a0, a1 = y[:-1], y[1:], A[:-1], A[1:]
        moment = np.sum((y1 - y0) * (a0 * (2 * y0 + y1) + a1 * (y0 + 2 * y1))) / 6
        assert fis.evaluate(x) == pytest.approx(moment / area, abs=1e-12)


# ---- introspection ------------------------------------------------------------------
def test_memberships_strengths_and_levels_match_independent_values(rng):
    in_specs, out_specs, rules = _random_case(rng, 2, m_in=4, k_out=4)
    fis = _build(in_specs, out_specs, rules)
    x = rng.uniform(-1, 1, (7, 2))
    mu = fis.memberships(x)
    for v in range(2):
        for j, spec in enumerate(in_specs[v]):
            np.testing.assert_allclose(mu[f"x{v}"][f"s{j}"], _sk(spec, x[:, v]), atol=1e-12)
    wr = fis.firing_strengths(x)
    assert wr.shape == (7, len(rules))
    for r, (ante, _) in enumerate(rules):
        ref = np.minimum(_sk(in_specs[0][ante[0]], x[:, 0]), _sk(in_specs[1][ante[1]], x[:, 1]))
        np.testing.assert_allclose(wr[:, r], ref, atol=1e-12)
    levels = fis.output_strengths(x)
    for i in range(7):
        W = _reference_strengths(in_specs, out_specs, rules, x[i])
        np.testing.assert_allclose([levels[f"o{k}"][i] for k in range(4)], W, atol=1e-12)


def test_aggregate_on_given_points_and_on_the_grid():
    fis = paper_fis(n_points=101)
    y, A = fis.aggregate([0.3])
    np.testing.assert_array_equal(y, np.linspace(-1, 1, 101))
    y2, A2 = fis.aggregate([0.3], y=y)
    np.testing.assert_allclose(A2, A, atol=1e-12)
    with pytest.raises(InputError, match="one input"):
        fis.aggregate([[0.3], [0.4]])


# ---- vectorisation ------------------------------------------------------------------
def test_any_leading_shape_equals_an_element_loop(rng):
    in_specs, out_specs, rules = _random_case(rng, 2)
    fis = _build(in_specs, out_specs, rules)
    x = rng.uniform(-1, 1, (3, 4, 2))
    out = fis.evaluate(x)
    assert out.shape == (3, 4)
    loop = np.array([[fis.evaluate(x[i, j]) for j in range(4)] for i in range(3)])
    np.testing.assert_array_equal(out, loop)
    assert np.asarray(fis.evaluate(x[0, 0])).shape == ()


def test_large_batches_run_in_parallel_with_identical_results(rng):
    fis = paper_fis()
    x = rng.uniform(-1.2, 1.2, (20_000, 1))
    big = fis.evaluate(x)
    small = np.concatenate([fis.evaluate(c) for c in np.array_split(x, 10)])  # serial path
    np.testing.assert_array_equal(big, small)


def test_scalar_input_for_single_input_system():
    assert isinstance(paper_fis().evaluate(0.25), float)


def test_inputs_are_clipped_to_the_universe_by_default():
    fis = paper_fis()
    assert fis.evaluate([3.0]) == fis.evaluate([1.0])
    strict = paper_fis(clip_inputs=False)
    with pytest.raises(InputError, match="outside its universe"):
        strict.evaluate([[0.0], [1.5]])


# ---- other methods --------------------------------------------------------------------
def test_gaussian_inputs_and_discretised_gaussian_outputs():
    x = FuzzyVariable("x", (-1, 1), {"lo": Gaussian(-1, 0.5), "hi": Gaussian(1, 0.5)})
    y = FuzzyVariable("y", (0, 1), {"lo": Gaussian(0, 0.2), "hi": Gaussian(1, 0.2)})
    rules = [Rule({"x": "lo"}, "lo"), Rule({"x": "hi"}, "hi")]
    with pytest.raises(FuzzyError, match="exact centroid needs piecewise-linear"):
        FuzzySystem([x], y, rules)
    fis = FuzzySystem([x], y, rules, n_points=2001)
    grid = np.linspace(0, 1, 2001)
    xi = 0.2
    mu_lo, mu_hi = fuzz.gaussmf(np.array([xi]), -1, 0.5)[0], fuzz.gaussmf(np.array([xi]), 1, 0.5)[0]
    A = np.maximum(
        np.minimum(mu_lo, fuzz.gaussmf(grid, 0, 0.2)), np.minimum(mu_hi, fuzz.gaussmf(grid, 1, 0.2))
    )
    assert fis.evaluate([xi]) == pytest.approx(fuzz.defuzz(grid, A, "centroid"), abs=1e-9)


def test_rule_weight_scales_the_firing_strength():
    v = FuzzyVariable("x", (-1, 1), triangular_partition(["L", "R"]))
    u = FuzzyVariable("u", (-1, 1), triangular_partition(["L", "R"]))
    fis = FuzzySystem([v], u, [Rule({"x": "L"}, "L", 0.5), Rule({"x": "R"}, "R")])
    np.testing.assert_allclose(fis.firing_strengths([[0.0]]), [[0.25, 0.5]])


def test_two_input_table_builds_one_rule_per_cell():
    e = FuzzyVariable("e", (-1, 1), triangular_partition(["N", "Z", "P"]))
    d = FuzzyVariable("d", (-1, 1), triangular_partition(["N", "P"]))
    rules = rules_from_table(e, d, [["N", "N"], ["N", ""], ["P", "P"]])
    assert len(rules) == 5 and str(rules[0]) == "if e is N and d is N then N"


# ---- bad input ------------------------------------------------------------------------
def _var(**kw):
    sets = kw.pop("sets", triangular_partition(["N", "P"]))
    return FuzzyVariable("x", kw.pop("universe", (-1, 1)), sets)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: _var(universe=(1, 1)), "min < max"),
        (lambda: _var(universe=(1, -1)), "min < max"),
        (lambda: _var(universe=(0, np.inf)), "finite"),
        (lambda: _var(universe=5), "pair"),
        (lambda: _var(sets={}), "no fuzzy sets"),
        (lambda: _var(sets={"far": Triangular(2, 3, 4)}), "zero over the whole universe"),
        (lambda: _var(sets={"a": 1.0}), "MembershipFunction"),
        (lambda: Rule({}, "N"), "empty antecedent"),
        (lambda: Rule({"x": "N"}, "N", weight=0), "weight"),
    ],
)
def test_bad_definitions_raise(make, match):
    with pytest.raises(FuzzyError, match=match):
        make()


def test_uncovered_input_universe_raises_at_construction():
    gap = {"N": Triangular(-1, -1, -0.2), "P": Triangular(0.2, 1, 1)}
    x = FuzzyVariable("x", (-1, 1), gap)
    u = _var()
    with pytest.raises(FuzzyError, match=r"uncovered \(all memberships 0 at x = -0.2"):
        FuzzySystem([x], u, [Rule({"x": "N"}, "N"), Rule({"x": "P"}, "P")])
    touching = {"N": Triangular(-1, -1, 0), "P": Triangular(0, 1, 1)}  # both 0 at x = 0
    with pytest.raises(FuzzyError, match="at x = 0"):
        FuzzySystem([FuzzyVariable("x", (-1, 1), touching)], u, [Rule({"x": "N"}, "N")])


def test_empty_aggregate_raises_or_returns_the_chosen_value():
    x = FuzzyVariable("x", (-1, 1), triangular_partition(["N", "Z", "P"]))
    u = FuzzyVariable("u", (-1, 1), triangular_partition(["N", "Z", "P"]))
    rules = [Rule({"x": "N"}, "N"), Rule({"x": "Z"}, "Z")]  # nothing fires at x = 1
    fis = FuzzySystem([x], u, rules)
    with pytest.raises(FuzzyError, match=r"empty aggregate at sample 1 \(x = \[1.0\]\)"):
        fis.evaluate([[0.0], [1.0]])
    for kw in ({}, {"n_points": 101}, {"defuzzification": "mom"}):
        with pytest.raises(FuzzyError, match="empty aggregate"):
            FuzzySystem([x], u, rules, **kw).evaluate([1.0])
        assert FuzzySystem([x], u, rules, empty_value=0.5, **kw).evaluate(1.0) == 0.5


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"and_method": "max"}, "and_method"),
        ({"defuzzification": "middle"}, "defuzzification"),
        ({"n_points": 1}, "n_points"),
        ({"n_points": 10.5}, "n_points"),
        ({"empty_value": np.nan}, "empty_value"),
    ],
)
def test_bad_options_raise(kw, match):
    x, u = _var(), _var()
    with pytest.raises(FuzzyError, match=match):
        FuzzySystem([x], u, [Rule({"x": "N"}, "N")], **kw)


@pytest.mark.parametrize(
    "rule, match",
    [
        (Rule({"y": "N"}, "N"), "names input 'y'"),
        (Rule({"x": "Q"}, "N"), "names set 'Q'"),
        (Rule({"x": "N"}, "Q"), "concludes 'Q'"),
    ],
)
def test_rules_with_unknown_names_raise(rule, match):
    with pytest.raises(FuzzyError, match=match):
        FuzzySystem([_var()], _var(), [rule])


def test_structural_errors_raise():
    x = _var()
    with pytest.raises(FuzzyError, match="at least one input"):
        FuzzySystem([], x, [Rule({"x": "N"}, "N")])
    with pytest.raises(FuzzyError, match="at least one rule"):
        FuzzySystem([x], x, [])
    with pytest.raises(FuzzyError, match="distinct"):
        FuzzySystem([x, x], x, [Rule({"x": "N"}, "N")])
    with pytest.raises(FuzzyError, match="rule 0 must be a Rule"):
        FuzzySystem([x], x, [("x", "N")])
    with pytest.raises(FuzzyError, match="must be FuzzyVariable"):
        FuzzySystem(["x"], x, [Rule({"x": "N"}, "N")])
    with pytest.raises(FuzzyError, match="rule table must be 2 x 2"):
        rules_from_table(x, x, [["N", "P"]])


@pytest.mark.parametrize(
    "x, match",
    [
        ([[np.nan]], r"finite; got \[nan\] at sample 0"),
        ([[0.0], [np.inf]], "at sample 1"),
        (np.zeros((3, 2)), r"shape \(\.\.\., 1\)"),
        ("abc", "numeric"),
    ],
)
def test_bad_inputs_raise_input_error(x, match):
    with pytest.raises(InputError, match=match):
        paper_fis().evaluate(x)


def test_input_error_is_a_value_error():
    with pytest.raises(ValueError):
        paper_fis().evaluate([[np.nan]])


def test_exact_centroid_with_an_interior_vertical_edge_matches_hand_calculation():
    # output set R = Triangular(0, 0, 1): a vertical edge at y = 0 inside the universe.
    # Clipped at 1: right triangle on [0, 1], centroid 1/3. Clipped at 0.5: rectangle
    # [0, 0.5] x 0.5 (area 1/4, centroid 1/4) + triangle [0.5, 1] (area 1/8, centroid 2/3):
    # (1/16 + 1/12) / (3/8) = 7/18.
    x = FuzzyVariable("x", (0, 1), {"lo": Triangular(0, 0, 1), "hi": Triangular(0, 1, 1)})
    u = FuzzyVariable("u", (-1, 1), {"L": Triangular(-1, -1, -0.5), "R": Triangular(0, 0, 1)})
    fis = FuzzySystem([x], u, [Rule({"x": "hi"}, "R"), Rule({"x": "lo"}, "L")], empty_value=0)
    assert fis.evaluate(1.0) == pytest.approx(1 / 3, abs=1e-15)
    assert fis.evaluate(0.5) != pytest.approx(7 / 18)  # L fires too at x = 0.5
    only_r = FuzzySystem([x], u, [Rule({"x": "hi"}, "R")], empty_value=0)
    assert only_r.evaluate(0.5) == pytest.approx(7 / 18, abs=1e-15)
    y, A = only_r.aggregate([1.0])
    jump = np.flatnonzero(np.diff(y) == 0)
    assert y[jump[0]] == 0 and {A[jump[0]], A[jump[0] + 1]} == {0.0, 1.0}
