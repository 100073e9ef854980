"""Typed errors, naming the argument, the value and the fix, for the inputs of issue 20."""

from __future__ import annotations

import re

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.studies.conditions import Conditions
from puma_fuzzy.studies.families import FixedGains, Param

optuna = pytest.importorskip("optuna")

FAM = FixedGains(Kv=Param(5.0, 80.0, log=True), Kp=Param(50.0, 2000.0, log=True))
HOLD = pf.CallableTrajectory(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)), n_joints=3)


@pytest.fixture(scope="module")
def cond(puma):
    return Conditions.make(puma, t_final=0.02)


def _tune(puma, cond, **kw):
    return pf.tune(FAM, puma, cond, **{"n_trials": 2, "batch_size": 2, **kw})


@pytest.mark.parametrize("seed", [-1, 2**32, "x", 1.5, True])
def test_tune_refuses_a_seed_that_is_not_a_32_bit_whole_number(puma, cond, seed):
    with pytest.raises(ConfigurationError, match=rf"seed={seed!r} must be a whole number in \[0"):
        _tune(puma, cond, seed=seed)


@pytest.mark.parametrize(
    ("initial", "match"),
    [
        ([{"Kp": np.nan, "Kv": 10.0}], r"initial\[0\]\['Kp'\] = nan must be finite"),
        ([{"Kp": 100.0, "Kv": 1e6}], r"initial\[0\]\['Kv'\] = 1000000.0 lies outside .*\[5, 80\]"),
        ([{"Kp": 100.0}], r"initial\[0\] lacks 'Kv'"),
        ([{"Kp": 100.0, "Kv": 10.0, "Kq": 1.0}], r"initial\[0\] names \['Kq'\]"),
        ([{"Kp": "abc", "Kv": 10.0}], r"initial\[0\]\['Kp'\] = 'abc' must be a number"),
        ([{"Kp": [100.0, 200.0, 300.0], "Kv": 10.0}], r"Kp is one shared value"),
        ({"Kp": 100.0, "Kv": 10.0}, r"initial must be a list of candidates"),
    ],
)
def test_tune_refuses_a_bad_initial_candidate(puma, cond, initial, match):
    with pytest.raises(ConfigurationError, match=match):
        _tune(puma, cond, initial=initial)


def test_an_initial_candidate_inside_its_bounds_is_tried_first(puma, cond):
    res = _tune(puma, cond, initial=[{"Kp": 300.0, "Kv": 35.0}])
    assert res.trials[0]["params"]["Kp"].tolist() == [300.0] * 3  # broadcast per joint


def test_tune_bounds_its_budget_up_front(puma, cond):
    from puma_fuzzy.studies.tune import MAX_TRIALS

    with pytest.raises(
        ConfigurationError, match=rf"n_trials={10**9} exceeds MAX_TRIALS={MAX_TRIALS}"
    ):
        _tune(puma, cond, n_trials=10**9)


@pytest.mark.parametrize("low", ["abc", None, True, [1.0]])
def test_param_refuses_bounds_that_are_not_numbers(low):
    want = rf"Param low={re.escape(repr(low))} must be a number"
    with pytest.raises(ConfigurationError, match=want):
        Param(low, 2.0)


def test_sensor_refuses_an_encoder_finer_than_doubles_resolve():
    with pytest.raises(ConfigurationError, match=r"counts_per_rev=about 1e400 exceeds MAX_COUNTS"):
        pf.Sensor(counts_per_rev=10**400)
    assert pf.Sensor(counts_per_rev=2**40).resolution > 0


def test_conditions_with_nothing_to_do_are_refused(puma):
    with pytest.raises(
        ConfigurationError, match="errors are all zero and the reference holds still"
    ):
        Conditions.make(puma, errors=np.zeros((2, 3)), trajectory=HOLD, t_final=0.05)
    Conditions.make(puma, errors=np.zeros((1, 3)), t_final=0.05)  # a moving reference: fine


@pytest.mark.parametrize(("name", "value"), [("q0", [2e4, 0.0, 0.0]), ("v0", [0.0, -1e4, 0.0])])
def test_an_initial_state_beyond_the_divergence_limit_is_refused(puma, name, value):
    with pytest.raises(
        ConfigurationError, match=rf"{name}\[\d\] = .* is at or beyond divergence_limit=10000"
    ):
        pf.simulate(puma, pf.classical_ctc(puma), "paper", 0.01, 1e-3, **{name: value})
    with pytest.raises(
        ConfigurationError, match=r"q0\[1, 2\] = 50.0 is at or beyond divergence_limit=10"
    ):
        pf.simulate_batch([puma, puma], pf.classical_ctc(puma), "paper", 0.01, 1e-3,
                          q0=[[0, 0, 0], [0, 0, 50.0]], divergence_limit=10)  # fmt: skip


def test_a_run_larger_than_the_available_memory_is_refused_up_front(puma, monkeypatch):
    from puma_fuzzy.sim import batch

    assert batch.work_bytes(20_000, 3) / 20_000 == pytest.approx(63_000, rel=0.05)  # measured 61
    monkeypatch.setattr(batch, "available_memory", lambda: 50_000_000)  # 50 MB
    plants = [puma] * 1000
    want = (
        r"needs about 0\.0\d+ GB .* kB per plant of models, workspaces and chunk buffers\), "
        r"more than the 0\.05 GB of memory available; run fewer plants"
    )
    with pytest.raises(ConfigurationError, match=want):
        pf.simulate_batch(plants, pf.classical_ctc(puma), "paper", 0.01, 1e-3, log_every=0)
    monkeypatch.setattr(batch, "available_memory", lambda: None)  # unknown: not checked
    pf.simulate_batch(plants[:2], pf.classical_ctc(puma), "paper", 0.01, 1e-3, log_every=0)
    # a run under SMALL_RUN_BYTES is not checked (no /proc/meminfo read on every single run)
    monkeypatch.setattr(batch, "available_memory", lambda: 1)
    assert batch.work_bytes(2, 3) < batch.SMALL_RUN_BYTES < batch.work_bytes(1000, 3)
    pf.simulate_batch(plants[:2], pf.classical_ctc(puma), "paper", 0.01, 1e-3, log_every=0)
    with pytest.raises(ConfigurationError, match="of memory available"):
        pf.simulate_batch(plants, pf.classical_ctc(puma), "paper", 0.01, 1e-3, log_every=0)
