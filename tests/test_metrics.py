import numpy as np
import pytest

from puma_fuzzy.errors import ConfigurationError, InputError
from puma_fuzzy.results.metrics import (
    compute_metrics,
    iae,
    itae,
    rms,
    settling_time,
    total_variation,
)
from puma_fuzzy.results.result import SimulationResult

T = np.linspace(0.0, 10.0, 100_001)  # dt = 1e-4 s


def test_decaying_exponential_known_answers():
    tau_c = 0.5
    e = 0.2 * np.exp(-T / tau_c)
    # closed forms: int_0^T e = e0 tau (1 - exp(-T/tau));
    # int_0^T t e = e0 tau^2 (1 - (1 + T/tau) exp(-T/tau))
    x = T[-1] / tau_c
    np.testing.assert_allclose(iae(T, e), 0.2 * tau_c * (1 - np.exp(-x)), rtol=1e-7)
    np.testing.assert_allclose(itae(T, e), 0.2 * tau_c**2 * (1 - (1 + x) * np.exp(-x)), rtol=1e-7)
    ms = 0.04 * tau_c / 2 * (1 - np.exp(-2 * x)) / T[-1]
    np.testing.assert_allclose(rms(T, e), np.sqrt(ms), rtol=1e-7)
    band = 1e-3
    np.testing.assert_allclose(settling_time(T, e, band), tau_c * np.log(0.2 / band), atol=1e-7)
    np.testing.assert_allclose(settling_time(T, -e, band), tau_c * np.log(0.2 / band), atol=1e-7)


def test_sine_known_answers():
    w = 2 * np.pi * 0.5  # whole periods over 10 s
    x = np.column_stack([3.0 * np.sin(w * T), np.cos(w * T)])
    np.testing.assert_allclose(rms(T, x), [3 / np.sqrt(2), 1 / np.sqrt(2)], rtol=1e-7)
    # |sin| integrates to 2/w per half period; 10 half periods
    np.testing.assert_allclose(iae(T, x)[0], 3 * 10 * 2 / w, rtol=1e-7)
    # total variation: 4 * amplitude per period, 5 periods
    np.testing.assert_allclose(total_variation(x), [4 * 3 * 5, 4 * 5], rtol=1e-7)
    # a cosine of amplitude 3 ends outside a band of 1: never settles
    assert settling_time(T, 3 * x[:, 1], 1.0) == np.inf
    # the sine ends at 0 inside the band: it settles at its last exit, t = 10 - asin(1/3)/w
    np.testing.assert_allclose(settling_time(T, x[:, 0], 1.0), 10 - np.arcsin(1 / 3) / w, atol=1e-6)
    assert settling_time(T, x[:, 1], 2.0) == 0.0


def test_settling_ignores_early_excursions_inside_band():
    e = np.where(T < 1.0, 1.0, np.where(T < 2.0, 0.0, np.where(T < 3.0, 0.5, 0.0)))
    assert settling_time(T, e, 0.4) == pytest.approx(3.0, abs=1e-4)


def _fake_result(e, tau):
    n = e.shape[1]
    z = np.zeros_like(e)
    k = np.ones_like(e)
    return SimulationResult(
        t=T,
        q=-e,
        v=z,
        a=z,
        q_d=z,
        v_d=z,
        a_d=z,
        e=e,
        tau=tau,
        tau_ext=z,
        Kp=300 * k,
        Kv=35 * k,
        meta={"joint_names": [f"j{i}" for i in range(n)]},
    )


def test_compute_metrics_on_known_signals():
    e = np.column_stack([0.1 * np.exp(-T), 0.01 * np.sin(2 * np.pi * T)])
    tau = np.column_stack([5 * np.sin(2 * np.pi * T), np.full(T.size, -2.0)])
    m = compute_metrics(_fake_result(e, tau), band=[1e-3, 0.02], transient=2.0)
    np.testing.assert_allclose(m.max_error, [0.1, 0.01], rtol=1e-6)
    np.testing.assert_allclose(m.max_error_after, [0.1 * np.exp(-2.0), 0.01], rtol=1e-6)
    np.testing.assert_allclose(m.settling_time, [np.log(100), 0.0], atol=1e-6)
    np.testing.assert_allclose(m.peak_torque, [5.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(m.rms_torque, [5 / np.sqrt(2), 2.0], rtol=1e-6)
    np.testing.assert_allclose(m.torque_variation, [5 * 4 * 10, 0.0], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(m.rms_error_after[1], 0.01 / np.sqrt(2), rtol=1e-6)
    d = m.as_dict()
    assert d["settling_time"][1] == 0.0 and d["transient"] == 2.0


def test_metric_errors():
    e = np.zeros((T.size, 1))
    with pytest.raises(ConfigurationError, match=r"transient must lie in \[0, 10\) s"):
        compute_metrics(_fake_result(e, e), transient=12.0)
    with pytest.raises(InputError, match="band must be > 0"):
        settling_time(T, e, 0.0)
    with pytest.raises(InputError, match="strictly increasing"):
        rms(T[::-1], e)
    with pytest.raises(InputError, match="x must be finite"):
        iae(T, np.full(T.size, np.nan))
