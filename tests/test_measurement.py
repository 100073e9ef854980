"""The measurement side of the loop (``pf.Sensor``) against hand-computed and independent values.

Encoder: q_m = r floor((q + n_q) / r), r = 2 pi / counts. Difference velocity:
v_m,k = (q_m,k - q_m,k-1) / T_s, v_m,0 = v0. Filter: v_f,k = v_f,k-1 + alpha (v_m,k - v_f,k-1),
alpha = 1 - exp(-2 pi f_c T_s), v_f,0 = v_m,0. Delay: the torque applied at update k is the
(saturated) command of update k - 1, at update 0 its own.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.disturbances import MeasurementNoise
from puma_fuzzy.sim.measurement import Sensor

DT = 1e-3  # s, integrator step
TS = 2e-3  # s, control period (500 Hz)
ZOH = dict(control="zoh", control_dt=TS, progress=False)


class RecordingPD(pf.Controller):
    """PD + gravity that records every call: tau = Kp (q_d - q) + Kv (v_d - v) + G(q)."""

    def __init__(self, robot, Kp=400.0, Kv=40.0, **kwargs):
        super().__init__(robot, **kwargs)
        self.Kp, self.Kv = float(Kp), float(Kv)
        self.calls: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

    def torque(self, t, q, v, q_d, v_d, a_d):
        tau = self.Kp * (q_d - q) + self.Kv * (v_d - v) + self.model_for(q.shape[0]).gravity(q)
        self.calls.append((float(t), q.copy(), v.copy(), tau.copy()))
        return tau


def recorded(ctrl):
    """(t, q, v, tau) of the calls, q/v/tau as (calls, n) for the single plant."""
    t = np.array([c[0] for c in ctrl.calls])
    q, v, tau = (np.array([c[i][0] for c in ctrl.calls]) for i in (1, 2, 3))
    return t, q, v, tau


# ---------------------------------------------------------------------------- the state alone
def test_quantisation_by_hand():
    """8 counts: r = pi/4; floor: edges at k pi/4 report themselves, just below reports k - 1."""
    st = Sensor(counts_per_rev=8).state(np.zeros((1, 6)), TS)
    r = math.pi / 4
    q = np.array([[0.0, 0.5, 1.0, -0.1, -r, 3 * r]])
    expected = np.array([[0.0, 0.0, r, -r, -r, 3 * r]])  # floor(q / r) = 0, 0, 1, -1, -1, 3
    np.testing.assert_allclose(st.quantise(q), expected, rtol=0, atol=1e-15)
    q2 = np.array([[-1e-12, r - 1e-12, 2 * math.pi]])  # just below edges 0 and r; one turn
    st3 = Sensor(counts_per_rev=8).state(np.zeros((1, 3)), TS)
    np.testing.assert_allclose(st3.quantise(q2), [[-r, 0.0, 2 * math.pi]], rtol=0, atol=1e-15)
    # 4096 counts: 0.1 rad is 65.19 counts -> 65; -0.1 rad -> -66
    st = Sensor(counts_per_rev=4096).state(np.zeros((1, 2)), TS)
    r = 2 * math.pi / 4096
    np.testing.assert_allclose(
        st.quantise(np.array([[0.1, -0.1]])), [[65 * r, -66 * r]], atol=1e-15
    )
    assert Sensor(counts_per_rev=4096).resolution == pytest.approx(1.5339807878856412e-3, rel=1e-15)


def test_difference_velocity_and_filter_by_hand():
    """q = 0, 0.01, 0.03, 0.06 rad every 10 ms, v0 = 0.5: v_m = 0.5, 1, 2, 3; alpha = 1/2."""
    Ts = 0.01
    q = [0.0, 0.01, 0.03, 0.06]
    v0 = np.array([[0.5]])
    st = Sensor(velocity="difference").state(v0, Ts)
    vm = [st.measure(np.array([[x]]), np.array([[99.0]]))[1][0, 0] for x in q]
    np.testing.assert_allclose(vm, [0.5, 1.0, 2.0, 3.0], rtol=1e-13)
    fc = math.log(2.0) / (2 * math.pi * Ts)  # alpha = 1 - exp(-ln 2) = 1/2
    st = Sensor(velocity="difference", velocity_cutoff=fc).state(v0, Ts)
    assert st.alpha == pytest.approx(0.5, rel=1e-15)
    vf = [st.measure(np.array([[x]]), np.array([[99.0]]))[1][0, 0] for x in q]
    # 0.5; 0.5 + (1 - 0.5)/2; 0.75 + (2 - 0.75)/2; 1.375 + (3 - 1.375)/2
    np.testing.assert_allclose(vf, [0.5, 0.75, 1.375, 2.1875], rtol=1e-13)
    # the filter on the sensor velocity; q passes through without an encoder
    st = Sensor(velocity_cutoff=fc).state(v0, Ts)
    w = [4.0, 0.0, 2.0, 2.0]  # rad/s, sensor velocity
    out = [st.measure(np.array([[x]]), np.array([[y]])) for x, y in zip(q, w, strict=True)]
    np.testing.assert_allclose([o[1][0, 0] for o in out], [4.0, 2.0, 2.0, 2.0], rtol=1e-15)
    assert [o[0][0, 0] for o in out] == q
    # an encoder before the difference: 100 counts, r = 0.0628..., q = 0.07, 0.13 -> 1, 2 counts
    st = Sensor(counts_per_rev=100, velocity="difference").state(np.zeros((1, 1)), Ts)
    r = 2 * math.pi / 100
    got = [st.measure(np.array([[x]]), np.zeros((1, 1))) for x in (0.07, 0.13, 0.2)]
    np.testing.assert_allclose([g[0][0, 0] for g in got], [r, 2 * r, 3 * r], rtol=1e-15)
    np.testing.assert_allclose([g[1][0, 0] for g in got], [0.0, r / Ts, r / Ts], rtol=1e-12)


def test_rows_give_fresh_states_of_their_rows():
    v0 = np.array([[1.0], [2.0], [3.0]])
    st = Sensor(velocity="difference").state(v0, 0.1)
    st.measure(np.zeros((3, 1)), np.zeros((3, 1)))  # a used state
    sub = st.rows(1, 3)
    assert sub.n_rows == 2
    qm, vm = sub.measure(np.full((2, 1), 5.0), np.zeros((2, 1)))
    np.testing.assert_array_equal(vm, [[2.0], [3.0]])  # first sample: v0 of rows 1, 2


# ---------------------------------------------------------------------------- in closed loop
def test_closed_loop_encoder_difference_filter(puma):
    """What the controller got equals the sensor equations applied to the logged states."""
    counts, fc = 4096, 30.0
    sensor = Sensor(counts_per_rev=counts, velocity="difference", velocity_cutoff=fc)
    ctrl = RecordingPD(puma)
    v0 = np.array([0.2, -0.1, 0.3])
    res = pf.simulate(puma, ctrl, "paper", 0.3, DT, v0=v0, sensor=sensor, **ZOH)
    t, q_got, v_got, _ = recorded(ctrl)
    hold = round(TS / DT)
    np.testing.assert_allclose(t, res.t[::hold], rtol=0, atol=1e-15)
    q_true = res.q[::hold]
    r = 2 * math.pi / counts
    qm = r * np.floor(q_true / r)
    np.testing.assert_array_equal(q_got, qm)
    vm = np.vstack([v0, np.diff(qm, axis=0) / TS])
    alpha = 1 - math.exp(-2 * math.pi * fc * TS)
    vf = np.empty_like(vm)
    vf[0] = vm[0]
    for k in range(1, len(vm)):
        vf[k] = vf[k - 1] + alpha * (vm[k] - vf[k - 1])
    np.testing.assert_allclose(v_got, vf, rtol=1e-12, atol=1e-12)
    assert np.abs(v_got - res.v[::hold]).max() > 1e-3  # the estimate is not the true velocity


def test_closed_loop_noise_before_the_encoder(puma):
    """q_m = r floor((q + n_q) / r), n_q the seed's own stream (as simulate(noise=N))."""
    noise = MeasurementNoise(std_q=2e-3, std_v=0.0, seed=11)
    sensor = Sensor(counts_per_rev=1024, velocity="difference", noise=noise)
    ctrl = RecordingPD(puma)
    res = pf.simulate(puma, ctrl, "paper", 0.1, DT, sensor=sensor, **ZOH)
    _, q_got, _, _ = recorded(ctrl)
    nq, _ = noise.sample(len(q_got), 3)
    r = 2 * math.pi / 1024
    np.testing.assert_array_equal(q_got, r * np.floor((res.q[::2] + nq) / r))


def test_encoder_under_rk4_continuous_quantises_every_stage(puma):
    ctrl = RecordingPD(puma)
    counts = 2048
    res = pf.simulate(
        puma,
        ctrl,
        "paper",
        0.05,
        DT,
        integrator="rk4",
        sensor=Sensor(counts_per_rev=counts),
        progress=False,
    )
    _, q_got, _, _ = recorded(ctrl)
    assert len(q_got) == 4 * (len(res.t) - 1) + 1  # one call per update and per stage
    x = q_got / (2 * math.pi / counts)
    np.testing.assert_allclose(x, np.round(x), rtol=0, atol=1e-9)
    assert np.unique(q_got[:, 1]).size > 3  # the angle moved over several counts


def test_one_period_delay_applies_the_previous_saturated_command(puma):
    limit = np.array([40.0, 120.0, 15.0])  # N m, binds at the start (initial error 3/6/9 deg)
    ctrl = RecordingPD(puma, Kp=2000.0, Kv=60.0, torque_limit=limit)
    res = pf.simulate(puma, ctrl, "paper", 0.2, DT, sensor=Sensor(delay=1), **ZOH)
    _, q_got, v_got, cmd = recorded(ctrl)
    sat = np.clip(cmd, -limit, limit)
    assert (np.abs(cmd) > limit).any()  # saturation acts
    applied = np.vstack([sat[:1], sat[:-1]])  # update 0: its own command, then the previous
    hold = round(TS / DT)
    np.testing.assert_array_equal(res.tau[::hold], applied)
    np.testing.assert_array_equal(res.tau[1::hold], applied[: res.tau[1::hold].shape[0]])  # held
    np.testing.assert_array_equal(q_got, res.q[::hold])  # measured now, applied later
    np.testing.assert_array_equal(v_got, res.v[::hold])
    # without the delay the same controller applies its own command
    ctrl0 = RecordingPD(puma, Kp=2000.0, Kv=60.0, torque_limit=limit)
    res0 = pf.simulate(puma, ctrl0, "paper", 0.2, DT, **ZOH)
    np.testing.assert_array_equal(res0.tau[::hold], np.clip(recorded(ctrl0)[3], -limit, limit))


def test_delay_shifts_the_logged_gains_with_the_torque(puma):
    ctrl = pf.fuzzy_ctc(puma)
    res1 = pf.simulate(puma, ctrl, "paper", 0.1, DT, sensor=Sensor(delay=1), **ZOH)
    res0 = pf.simulate(puma, ctrl, "paper", 0.1, DT, **ZOH)
    np.testing.assert_array_equal(res1.Kp[:2], res0.Kp[:2])  # update 0: its own gains
    np.testing.assert_array_equal(res1.Kp[2:4], res0.Kp[:2])  # update 1: update 0's (same q)
    assert np.abs(res1.Kp - res0.Kp).max() > 1.0


# ---------------------------------------------------------------------------- equivalences
def test_sensor_noise_is_noise(puma, plants3):
    noise = MeasurementNoise(std_q=3e-4, std_v=3e-3, seed=4)
    ctrl = pf.fuzzy_ctc(puma)
    a = pf.simulate(puma, ctrl, "paper", 0.2, DT, noise=noise, progress=False)
    b = pf.simulate(puma, ctrl, "paper", 0.2, DT, sensor=Sensor(noise=noise), progress=False)
    for name in ("q", "v", "tau", "Kp"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    kw = dict(convention="local", progress=False, **{"control": "zoh", "control_dt": TS})
    ba = pf.simulate_batch(plants3, ctrl, "paper", 0.2, DT, noise=noise, **kw)
    bb = pf.simulate_batch(plants3, ctrl, "paper", 0.2, DT, sensor=Sensor(noise=noise), **kw)
    np.testing.assert_array_equal(ba.tau, bb.tau)
    np.testing.assert_array_equal(ba.q, bb.q)


def test_a_sensor_with_zero_noise_is_the_sensor_without_noise(puma):
    """The paired runs of "noise-induced torque": only the noise differs."""
    base = Sensor(counts_per_rev=4096, velocity="difference", velocity_cutoff=100.0, delay=1)
    ctrl = pf.classical_ctc(puma, Kp=900.0, Kv=60.0)
    run = lambda s: pf.simulate(puma, ctrl, "paper", 0.3, DT, sensor=s, **ZOH)  # noqa: E731
    clean = run(base)
    zero = run(replace(base, noise=MeasurementNoise(0.0, 0.0, seed=1)))
    noisy = run(replace(base, noise=MeasurementNoise(5e-4, 0.0, seed=1)))
    np.testing.assert_array_equal(clean.tau, zero.tau)
    np.testing.assert_array_equal(clean.q, zero.q)
    assert np.abs(noisy.tau - clean.tau).max() > 1.0


@pytest.fixture(scope="module")
def plants3(puma):
    return [
        puma.perturbed(mass_scale=[1.0, 0.8, 1.3], friction_scale=0.5),
        puma.perturbed(mass_scale=[1.2, 1.25, 0.7], friction_scale=1.5),
        puma.perturbed(mass_scale=[0.9, 1.1, 1.4], payload_mass=1.5),
    ]


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_batch_plant_equals_simulate_with_the_same_sensor(puma, plants3, integrator, workers):
    noise = MeasurementNoise(std_q=2e-4, std_v=0.0, seed=9)
    sensor = Sensor(
        counts_per_rev=8192, velocity="difference", velocity_cutoff=60.0, noise=noise, delay=1
    )
    q0 = np.deg2rad([[2.0, -3.0, 4.0], [-4.0, 2.0, -1.0], [1.0, 5.0, -3.0]])
    v0 = np.array([[0.1, 0.0, -0.2], [0.0, 0.3, 0.1], [-0.1, -0.2, 0.0]])  # first v_m per row
    ctrl = pf.fuzzy_ctc(puma, torque_limit=[60.0, 150.0, 20.0])
    kw = dict(integrator=integrator, **ZOH)
    res = pf.simulate_batch(
        plants3,
        ctrl,
        "paper",
        0.2,
        DT,
        q0=q0,
        v0=v0,
        sensor=sensor,
        workers=workers,
        convention="local",
        **kw,
    )
    assert res.meta["workers"] == workers
    for i, p in enumerate(plants3):
        single = pf.simulate(
            p,
            ctrl,
            "paper",
            0.2,
            DT,
            q0=q0[i],
            v0=v0[i],
            sensor=replace(sensor, noise=noise.for_plant(i)),
            **kw,
        )
        r = res.plant(i)
        for name in ("q", "v", "tau", "Kp", "Kv"):
            np.testing.assert_array_equal(getattr(r, name), getattr(single, name), err_msg=name)


# ---------------------------------------------------------------------------- physics
def _discrete_spectral_radius(Kp, Kv, T, delay):
    """Exact ZOH discretisation of e'' = -u, u_k = Kp e_j + Kv e'_j, j = k (- 1 with delay)."""
    A = np.array([[1.0, T], [0.0, 1.0]])
    b = np.array([[T * T / 2], [T]])
    K = np.array([[Kp, Kv]])
    if not delay:
        return max(abs(np.linalg.eigvals(A - b @ K)))
    # state (x_k, u_{k-1}): x_{k+1} = A x_k - b u_{k-1}; u_k = K x_k
    M = np.block([[A, -b], [K, np.zeros((1, 1))]])
    return max(abs(np.linalg.eigvals(M)))


def test_delay_destabilises_a_high_gain_ctc_as_the_discrete_loop_predicts(puma):
    """Kp = 40000, Kv = 400 at 500 Hz: the delayed loop's poles move out towards the unit circle.

    Exact model (the error of each joint is the double integrator under the held feedback):
    theory gives spectral radius 0.74 without and 0.97 with the delay, so the delayed run
    rings far longer: more torque variation and a larger IAE on every joint.
    """
    Kp, Kv = 40000.0, 400.0
    rho0 = _discrete_spectral_radius(Kp, Kv, TS, False)
    rho1 = _discrete_spectral_radius(Kp, Kv, TS, True)
    assert rho0 < 0.8 < 0.9 < rho1 < 1.0
    ctrl = pf.classical_ctc(puma, Kp=Kp, Kv=Kv)
    m0 = pf.compute_metrics(pf.simulate(puma, ctrl, "paper", 1.0, DT, **ZOH))
    m1 = pf.compute_metrics(
        pf.simulate(puma, ctrl, "paper", 1.0, DT, sensor=Sensor(delay=1), **ZOH)
    )
    assert (m1.torque_variation > 5 * m0.torque_variation).all()
    assert (m1.iae > 1.3 * m0.iae).all()


def test_coarse_encoder_error_and_torque_chatter(puma):
    """Floor quantiser: the loop drives q_m to q_d, so e = q_d - q lies in (-r, 0]: RMS r/sqrt(3).

    After the transient the RMS error is about r/sqrt(3) for a coarse and a fine encoder (0.4 r
    to 0.8 r accepted), and the coarse encoder's torque chatters: more total variation.
    """
    ctrl = pf.classical_ctc(puma, Kp=2500.0, Kv=100.0)
    ideal = pf.compute_metrics(pf.simulate(puma, ctrl, "paper", 2.0, DT, **ZOH))
    out = {}
    for counts in (1024, 65536):
        res = pf.simulate(puma, ctrl, "paper", 2.0, DT, sensor=Sensor(counts_per_rev=counts), **ZOH)
        m = pf.compute_metrics(res)
        r = 2 * math.pi / counts
        assert ((m.rms_error_after > 0.4 * r) & (m.rms_error_after < 0.8 * r)).all(), counts
        out[counts] = m
    assert (out[1024].torque_variation > 2 * out[65536].torque_variation).all()
    assert (out[65536].torque_variation > ideal.torque_variation).all()
    assert (ideal.rms_error_after < 0.1 * 2 * math.pi / 65536).all()


# ---------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(counts_per_rev=0), "counts_per_rev must be a whole number"),
        (dict(counts_per_rev=-8), "counts_per_rev"),
        (dict(counts_per_rev=1024.0), "counts_per_rev"),
        (dict(counts_per_rev=True), "counts_per_rev"),
        (dict(velocity="diff"), "velocity must be one of"),
        (dict(velocity_cutoff=0.0), "velocity_cutoff must be a finite cutoff"),
        (dict(velocity_cutoff=-5.0), "velocity_cutoff"),
        (dict(velocity_cutoff=float("nan")), "velocity_cutoff"),
        (dict(velocity_cutoff="fast"), "velocity_cutoff"),
        (dict(delay=2), "delay must be 0 or 1"),
        (dict(delay=-1), "delay"),
        (dict(delay=0.5), "delay"),
        (dict(noise=(1e-3, 0.0)), "noise must be a MeasurementNoise"),
        (dict(velocity="difference", noise=MeasurementNoise(1e-4, 1e-3)), "std_v=0.001"),
    ],
)
def test_sensor_refuses_bad_values(kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        Sensor(**kwargs)


def test_front_ends_refuse_bad_combinations(puma, plants3):
    ctrl = pf.classical_ctc(puma)
    n = MeasurementNoise(1e-4, 1e-3, seed=1)
    with pytest.raises(ConfigurationError, match="noise given twice"):
        pf.simulate(puma, ctrl, "paper", 0.01, DT, noise=n, sensor=Sensor(noise=n))
    with pytest.raises(ConfigurationError, match="noise given twice"):
        pf.simulate_batch(plants3, ctrl, "paper", 0.01, DT, noise=n, sensor=Sensor(noise=n))
    for s in (Sensor(velocity="difference"), Sensor(velocity_cutoff=50.0), Sensor(delay=1)):
        with pytest.raises(ConfigurationError, match="use control='zoh'"):
            pf.simulate(puma, ctrl, "paper", 0.01, DT, integrator="rk4", sensor=s)
    with pytest.raises(ConfigurationError, match="sensor must be a puma_fuzzy.Sensor"):
        pf.simulate(puma, ctrl, "paper", 0.01, DT, sensor={"counts_per_rev": 1024})
    with pytest.raises(ConfigurationError, match="no effect with velocity='difference'"):
        pf.simulate_batch(
            plants3, ctrl, "paper", 0.01, DT, noise=n, sensor=Sensor(velocity="difference")
        )


def test_euler_continuous_runs_the_sensor_at_dt(puma):
    """control='continuous' with Euler: T_s = dt (one update per step)."""
    ctrl = RecordingPD(puma)
    res = pf.simulate(
        puma, ctrl, "paper", 0.02, DT, sensor=Sensor(velocity="difference"), progress=False
    )
    _, q_got, v_got, _ = recorded(ctrl)
    np.testing.assert_array_equal(q_got, res.q)
    np.testing.assert_allclose(v_got[1:], np.diff(res.q, axis=0) / DT, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(v_got[0], res.v[0])
    assert res.meta["sensor"]["velocity"] == "difference"
