"""Gain schedulers: analytic values, properties (hypothesis), shapes and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from puma_fuzzy import (
    FuzzyError,
    FuzzyGainScheduler,
    InputError,
    paper_fis,
    paper_scheduler,
    zhao_fis,
    zhao_scheduler,
)
from puma_fuzzy.fuzzy import FuzzySystem, FuzzyVariable, Rule, triangular_partition

DEG = math.pi / 180
PAPER = paper_scheduler()
SIGNED = paper_scheduler(mode="signed")
ZHAO = zhao_scheduler()

errors = arrays(np.float64, 3, elements=st.floats(-1.0, 1.0))  # rad (up to 57 deg)
rates = arrays(np.float64, 3, elements=st.floats(-5.0, 5.0))  # rad/s


def test_analytic_values_of_the_paper_scheduler():
    # x = 0: only Z fires (centroid 0) -> K_min; x = 0.5: only SP fires fully, centroid of
    # the symmetric triangle SP = its peak 0.5 -> K = K_min + (K_max - K_min) 0.5 / (5/6);
    # |x| >= 1: u = 5/6 -> K_max.
    e = np.array([0.0, 5 * DEG, -20 * DEG])
    edot = np.array([0.0, 30 * DEG, -90 * DEG])
    Kp, Kv = PAPER.gains(e, edot)
    np.testing.assert_allclose(Kp, [300, 300 + 900 * 0.6, 1200], rtol=1e-12)
    np.testing.assert_allclose(Kv, [35, 35 + 35 * 0.6, 70], rtol=1e-12)


def test_signed_reading_is_the_literal_rule_base():
    e = np.array([-10 * DEG, 0.0, 10 * DEG])
    Kp, Kv = SIGNED.gains(e, -e * 6)
    np.testing.assert_allclose(Kp, [300, 750, 1200], rtol=1e-12)
    np.testing.assert_allclose(Kv, [70, 52.5, 35], rtol=1e-12)


def test_defaults_match_the_paper_classical_gains_at_the_low_end():
    assert PAPER.G1 == pytest.approx(1 / (10 * DEG)) and PAPER.G2 == pytest.approx(1 / (60 * DEG))
    # damping ratio zeta = Kv / (2 sqrt(Kp)) stays ~1 at both ends
    assert PAPER.Kv_min / (2 * np.sqrt(PAPER.Kp_min)) == pytest.approx(1.0, abs=0.02)
    assert PAPER.Kv_max / (2 * np.sqrt(PAPER.Kp_max)) == pytest.approx(1.0, abs=0.02)


@settings(max_examples=60, deadline=None)
@given(e=errors, edot=rates)
def test_gains_stay_within_bounds(e, edot):
    for s in (PAPER, SIGNED, ZHAO):
        Kp, Kv = s.gains(e, edot)
        assert np.all((Kp >= s.Kp_min - 1e-9) & (Kp <= s.Kp_max + 1e-9))
        assert np.all((Kv >= s.Kv_min - 1e-9) & (Kv <= s.Kv_max + 1e-9))


@settings(max_examples=60, deadline=None)
@given(e=errors, edot=rates)
def test_gains_are_symmetric_in_the_error(e, edot):
    for s in (PAPER, ZHAO):
        Kp, Kv = s.gains(e, edot)
        Kp2, Kv2 = s.gains(-e, -edot)
        np.testing.assert_allclose(Kp2, Kp, atol=1e-9)
        np.testing.assert_allclose(Kv2, Kv, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(e=errors, scale=st.floats(0.0, 1.0))
def test_paper_gains_do_not_decrease_with_the_error_magnitude(e, scale):
    small, _ = PAPER.gains(scale * e, scale * e)
    large, _ = PAPER.gains(e, e)
    assert np.all(small <= large + 1e-9)
    _, kv_small = PAPER.gains(e, scale * e)
    _, kv_large = PAPER.gains(e, e)
    assert np.all(kv_small <= kv_large + 1e-9)


@settings(max_examples=30, deadline=None)
@given(
    E=arrays(np.float64, (7, 3), elements=st.floats(-1, 1)),
    D=arrays(np.float64, (7, 3), elements=st.floats(-5, 5)),
)
def test_batch_equals_a_loop_over_states(E, D):
    for s in (PAPER, ZHAO):
        Kp, Kv = s.gains(E, D)
        assert Kp.shape == Kv.shape == (7, 3)
        for b in range(7):
            kp, kv = s.gains(E[b], D[b])
            np.testing.assert_array_equal(Kp[b], kp)
            np.testing.assert_array_equal(Kv[b], kv)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-1, 1))
def test_memberships_of_a_point_sum_to_one(x):
    mu = paper_fis().memberships([x])
    assert sum(float(v) for v in mu["x"].values()) == pytest.approx(1.0, abs=1e-12)
    mu = zhao_fis("kp").memberships([x, -x])
    for var in ("e", "de"):
        assert sum(float(v) for v in mu[var].values()) == pytest.approx(1.0, abs=1e-12)


def test_zhao_gains_follow_its_fis_and_linear_mapping(rng):
    e = rng.uniform(-0.3, 0.3, 3)
    edot = rng.uniform(-2, 2, 3)
    Kp, Kv = ZHAO.gains(e, edot)
    x = np.stack([np.clip(ZHAO.G1 * e, -1, 1), np.clip(ZHAO.G2 * edot, -1, 1)], axis=-1)
    for gain, K, lo, hi in (("kp", Kp, 300, 1200), ("kd", Kv, 35, 70)):
        u = zhao_fis(gain).evaluate(x)
        np.testing.assert_allclose(K, lo + (hi - lo) * (u - 1 / 3) / (1 / 3), rtol=1e-12)


def test_zhao_tables_give_big_kp_small_kd_at_large_error():
    Kp, Kv = ZHAO.gains(np.full(3, 0.5), np.zeros(3))  # e saturates (row PB)
    np.testing.assert_allclose(Kp, 1200)
    np.testing.assert_allclose(Kv, 35)


def test_per_joint_parameters_and_any_number_of_joints():
    s = paper_scheduler(n_joints=6, G1=np.arange(1, 7) * 2.0, Kp_max=[400, 500, 600, 700, 800, 900])
    Kp, Kv = s.gains(np.full(6, 0.3), np.zeros(6))
    # x = clip(G1 * 0.3) = 0.6, 1.2, 1.8 ... -> only the first joint is unsaturated
    assert Kp[1:].tolist() == [500, 600, 700, 800, 900]
    assert 300 < Kp[0] < 400 and np.all(Kv == 35)
    one = paper_scheduler(n_joints=1)
    Kp, _ = one.gains(np.array([0.0]), np.array([0.0]))
    assert Kp.shape == (1,)


def test_large_batches_use_the_parallel_path_with_identical_results(rng):
    E = rng.normal(scale=0.1, size=(3000, 3))
    D = rng.normal(scale=1.0, size=(3000, 3))
    Kp, Kv = PAPER.gains(E, D)  # 9000 >= threshold: parallel kernel
    parts = [PAPER.gains(E[i : i + 500], D[i : i + 500]) for i in range(0, 3000, 500)]
    np.testing.assert_array_equal(Kp, np.concatenate([p[0] for p in parts]))
    np.testing.assert_array_equal(Kv, np.concatenate([p[1] for p in parts]))


def test_lists_and_non_contiguous_arrays_are_accepted():
    E = np.zeros((3, 4))[:, :3].copy(order="F")
    Kp, _ = PAPER.gains([0.0, 0.1, -0.1], [0, 0, 0])
    Kp2, _ = PAPER.gains(np.array([0.0, 0.1, -0.1])[::1], np.zeros(6)[::2])
    np.testing.assert_array_equal(Kp, Kp2)
    assert PAPER.gains(E, E)[0].shape == (3, 3)


def test_discretised_scheduler_is_close_to_the_exact_one(rng):
    e = rng.uniform(-0.2, 0.2, 3)
    np.testing.assert_allclose(
        paper_scheduler(n_points=2001).gains(e, e)[0], PAPER.gains(e, e)[0], atol=1e-3
    )


# ---- bad input ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "e, edot, match",
    [
        ([0.0, np.nan, 0.0], [0.0, 0.0, 0.0], "e must be finite; got nan at index 1"),
        ([0.0, 0.0, 0.0], [[0, 0, 0], [0, np.inf, 0]], "same shape"),
        (
            [[0, 0, 0], [0, 0, 0]],
            [[0, 0, 0], [0, -np.inf, 0]],
            r"edot must be finite; got -inf at index \(1, 1\)",
        ),
        ([0.0, 0.0], [0.0, 0.0], r"e must have shape \(3,\)"),
        (np.zeros((2, 2, 3)), np.zeros((2, 2, 3)), r"\(B, 3\)"),
        (0.0, 0.0, "e must have shape"),
        ("a", [0, 0, 0], "numeric"),
    ],
)
def test_bad_errors_raise_input_error(e, edot, match):
    with pytest.raises(InputError, match=match):
        PAPER.gains(e, edot)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"Kp_min": 1300}, r"Kp_min > Kp_max at joint 0 \(1300.0 > 1200.0\); swap"),
        ({"Kv_min": [35, 80, 35]}, "Kv_min > Kv_max at joint 1"),
        ({"Kp_min": 0.0}, "Kp_min must be > 0"),
        ({"G1": -1.0}, "G1 must be > 0"),
        ({"G2": [1, 0, 1]}, "G2 must be > 0"),
        ({"G1": [1, 2]}, r"shape \(3,\)"),
        ({"Kv_max": np.nan}, "finite"),
        ({"n_joints": 0}, "n_joints"),
        ({"mode": "inverse"}, "mode must be"),
    ],
)
def test_bad_scheduler_parameters_raise_fuzzy_error(kw, match):
    with pytest.raises(FuzzyError, match=match):
        paper_scheduler(**kw)


def test_systems_that_do_not_fit_the_scheduler_raise():
    fis = paper_fis()
    with pytest.raises(FuzzyError, match="feeds 2 input"):
        FuzzyGainScheduler(fis, fis, kp_inputs="both")
    with pytest.raises(FuzzyError, match="kp_inputs must be"):
        FuzzyGainScheduler(fis, fis, kp_inputs="x")
    narrow = FuzzySystem(
        [FuzzyVariable("x", (0, 1), triangular_partition(["L", "H"], 0, 1))],
        FuzzyVariable("u", (-1, 1), triangular_partition(["L", "H"])),
        [Rule({"x": "L"}, "L"), Rule({"x": "H"}, "H")],
    )
    with pytest.raises(FuzzyError, match=r"must\s+contain \[-1, 1\]"):
        FuzzyGainScheduler(narrow, fis)
    with pytest.raises(FuzzyError, match="mapping must be"):
        FuzzyGainScheduler(fis, fis, mapping="log")
    with pytest.raises(FuzzyError, match="must be a FuzzySystem"):
        FuzzyGainScheduler(fis, "fis")


def test_schedulers_and_systems_are_immutable():
    with pytest.raises(AttributeError, match="immutable"):
        PAPER.G1 = np.ones(3)
    with pytest.raises(AttributeError, match="immutable"):
        paper_fis().rules = ()
    with pytest.raises(ValueError):
        PAPER.Kp_max[0] = 1.0  # read-only array


def test_read_only_and_empty_inputs():
    e = np.full(3, 0.1)
    e.setflags(write=False)
    np.testing.assert_array_equal(PAPER.gains(e, e)[0], PAPER.gains(e.copy(), e.copy())[0])
    Kp, Kv = PAPER.gains(np.zeros((0, 3)), np.zeros((0, 3)))
    assert Kp.shape == Kv.shape == (0, 3)
    assert paper_fis().evaluate(np.broadcast_to(0.5, (4, 1))).shape == (4,)


def test_fused_command_is_bitwise_the_numpy_law(rng):
    """scheduler.command (one kernel) == ad + Kv (vd - v) + Kp (qd - q) from gains()."""
    s = paper_scheduler()
    for shape in ((3,), (1, 3), (7, 3)):
        for _ in range(100):
            q, v, qd, vd, ad = (rng.normal(0.0, 0.2, shape) for _ in range(5))
            a_cmd, Kp1, Kv1 = s.command(q, v, qd, vd, ad)
            Kp, Kv = s.gains(qd - q, vd - v)
            assert np.array_equal(Kp1, Kp) and np.array_equal(Kv1, Kv)
            assert np.array_equal(a_cmd, ad + Kv * (vd - v) + Kp * (qd - q))
    q, v, qd, vd, ad = (rng.normal(0.0, 0.2, 3) for _ in range(5))
    bad = np.array([0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="must be finite; got nan at index 1"):
        s.command(q, v, bad, vd, ad)
    # per-row parameters: the base class's numpy law, row by row equal to each row alone
    G1 = rng.uniform(3.0, 9.0, (4, 3))
    rows = paper_scheduler(G1=G1)
    X = [rng.normal(0.0, 0.2, (4, 3)) for _ in range(5)]
    a_rows = rows.command(*X)[0]
    for b in range(4):
        alone = paper_scheduler(G1=G1[b]).command(*(x[b] for x in X))[0]
        assert np.array_equal(a_rows[b], alone)
