import importlib

import numpy as np
import pinocchio as pin
import pytest

from puma_fuzzy import Controller
from puma_fuzzy.control.controllers import classical_ctc
from puma_fuzzy.errors import ConfigurationError, DivergenceError, InputError
from puma_fuzzy.sim.disturbances import MeasurementNoise, SinusoidDisturbance, StepDisturbance
from puma_fuzzy.sim.simulate import simulate
from puma_fuzzy.sim.trajectory import CallableTrajectory, PaperTrajectory, QuinticTrajectory

KP, KV = 300.0, 35.0
L1, L2 = -15.0, -20.0  # roots of s^2 + 35 s + 300


def analytic_error(t, e0, ed0):
    """Solution of e'' + Kv e' + Kp e = 0 (distinct real roots -15, -20) from (e0, e'0)."""
    c2 = (ed0 - L1 * e0) / (L2 - L1)
    c1 = e0 - c2
    return c1 * np.exp(L1 * t)[:, None] + c2 * np.exp(L2 * t)[:, None]


def test_exact_model_rk4_continuous_matches_analytic_error(puma):
    res = simulate(
        puma, classical_ctc(puma), PaperTrajectory(), 2.0, 1e-3, integrator="rk4", progress=False
    )
    e0 = np.deg2rad([3.0, 6.0, 9.0])  # q_d(0) - q(0) with q(0) = 0
    ed0 = np.deg2rad([18.0, 8.0, 5.0])  # v_d(0) - 0
    np.testing.assert_allclose(res.e[0], e0, rtol=1e-15)
    err = np.abs(res.e - analytic_error(res.t, e0, ed0)).max()
    assert err < 1e-6


def _final_gap(puma, dt, integrator, control):
    res = simulate(
        puma,
        classical_ctc(puma),
        PaperTrajectory(),
        0.4,
        dt,
        integrator=integrator,
        control=control,
        progress=False,
    )
    ref = analytic_error(res.t, res.e[0], res.edot[0])
    return np.abs(res.e - ref).max()


@pytest.fixture(scope="module")
def smooth_puma():
    from puma_fuzzy import load_puma

    return load_puma(friction_model="tanh", friction_velocity_scale=0.05)


@pytest.mark.parametrize(
    "integrator, control, dts, order",
    [
        ("euler", "zoh", (4e-3, 2e-3, 1e-3), 1.0),
        ("rk4", "zoh", (4e-3, 2e-3, 1e-3), 1.0),  # the hold itself is first order
        ("rk4", "continuous", (2e-2, 1e-2, 5e-3), 4.0),
    ],
)
def test_convergence_to_analytic_at_method_order(
    puma, smooth_puma, integrator, control, dts, order
):
    # Held Coulomb compensation Fc sign(v) against a plant whose sign(v) flips inside an RK4
    # step breaks the smooth error expansion; the order is measured with tanh friction there.
    plant = smooth_puma if (integrator, control) == ("rk4", "zoh") else puma
    gaps = [_final_gap(plant, dt, integrator, control) for dt in dts]
    observed = np.log2(np.array(gaps[:-1]) / np.array(gaps[1:]))
    assert gaps[-1] < gaps[0]
    np.testing.assert_allclose(observed, order, atol=0.3)


def test_log_rows_are_consistent(puma):
    """a[k] is the plant's forward dynamics at (q_k, v_k, tau_k + d_k); Euler update holds."""
    dist = SinusoidDisturbance(amplitude=[1.0, 2.0, 0.5], frequency=2.0)
    res = simulate(
        puma, classical_ctc(puma), PaperTrajectory(), 0.05, 1e-3, disturbance=dist, progress=False
    )
    data = puma.model.createData()
    for k in (0, 17, 50):
        q, v = res.q[k], res.v[k]
        F = np.asarray(puma.viscous_friction) * v + np.asarray(puma.coulomb_friction) * np.sign(v)
        a = pin.aba(puma.model, data, q, v, res.tau[k] + res.tau_ext[k] - F)
        np.testing.assert_allclose(res.a[k], a, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.tau_ext, dist(res.t))
    np.testing.assert_allclose(res.v[1:], res.v[:-1] + 1e-3 * res.a[:-1], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(res.q[1:], res.q[:-1] + 1e-3 * res.v[1:], rtol=1e-13, atol=1e-15)
    assert res.n_samples == 51 and res.t[-1] == pytest.approx(0.05)


def test_step_disturbance_steady_state_error(puma):
    """Constant reference and d: e_ss = -Kp^-1 M(q)^-1 d, from e'' + Kv e' + Kp e = -M^-1 d."""
    qd = np.array([0.2, 0.3, -0.4])
    traj = QuinticTrajectory(q0=qd, qf=qd, duration=1.0)
    d = np.array([5.0, -8.0, 3.0])
    res = simulate(
        puma,
        classical_ctc(puma),
        traj,
        3.0,
        1e-3,
        q0=qd,
        disturbance=StepDisturbance(d, t_start=0.5),
        integrator="rk4",
        progress=False,
    )
    q_end = res.q[-1]
    data = puma.model.createData()
    M = pin.crba(puma.model, data, q_end)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(res.e[-1], -np.linalg.solve(M, d) / KP, rtol=1e-4)
    np.testing.assert_allclose(res.e[res.t < 0.5], 0.0, atol=1e-12)


def test_same_seed_same_bits_and_noise_changes_run(puma):
    kw = dict(noise=MeasurementNoise(std_q=1e-4, std_v=1e-3, seed=7), progress=False)
    a = simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.2, 1e-3, **kw)
    b = simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.2, 1e-3, **kw)
    for name in ("q", "v", "a", "tau", "e"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    c = simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.2, 1e-3, progress=False)
    assert not np.array_equal(a.tau, c.tau)


def test_zoh_holds_torque_between_updates(puma):
    res = simulate(
        puma,
        classical_ctc(puma),
        PaperTrajectory(),
        0.1,
        1e-3,
        control="zoh",
        control_dt=5e-3,
        integrator="rk4",
        progress=False,
    )
    tau = res.tau[:-1].reshape(20, 5, 3)
    assert np.array_equal(tau, np.repeat(tau[:, :1], 5, axis=1))
    assert not np.array_equal(tau[0, 0], tau[1, 0])


def test_divergence_names_time_joint_and_keeps_partial_result(puma):
    wild = classical_ctc(puma, Kp=1e7, Kv=1e4)  # Euler at dt = 10 ms is unstable here
    with pytest.raises(DivergenceError, match=r"diverged at t=[0-9.]+ s: joint \d") as info:
        simulate(puma, wild, PaperTrajectory(), 5.0, 1e-2, progress=False)
    err = info.value
    assert 0 < err.time < 5.0 and 0 <= err.joint < 3
    part = err.result
    assert part.n_samples == round(err.time / 1e-2)
    assert part.t[-1] < err.time and np.isfinite(part.q).all()


def test_bad_arguments(puma):
    ctrl, traj = classical_ctc(puma), PaperTrajectory()
    with pytest.raises(ConfigurationError, match=r"dt must be finite and > 0 \(s\); got 0"):
        simulate(puma, ctrl, traj, 1.0, 0)
    with pytest.raises(ConfigurationError, match=r"t_final must be finite and > 0 \(s\); got -1"):
        simulate(puma, ctrl, traj, -1, 1e-3)
    with pytest.raises(ConfigurationError, match="t_final=1.0005 s must be a whole multiple of dt"):
        simulate(puma, ctrl, traj, 1.0005, 1e-3)
    with pytest.raises(ConfigurationError, match="integrator must be one of"):
        simulate(puma, ctrl, traj, 1.0, 1e-3, integrator="rk45")
    with pytest.raises(ConfigurationError, match="control must be one of"):
        simulate(puma, ctrl, traj, 1.0, 1e-3, control="discrete")
    with pytest.raises(ConfigurationError, match="control_dt applies to control='zoh' only"):
        simulate(puma, ctrl, traj, 1.0, 1e-3, control_dt=1e-2)
    two = CallableTrajectory(lambda t: (np.zeros(2), np.zeros(2), np.zeros(2)), n_joints=2)
    with pytest.raises(ConfigurationError, match="plant has 3, controller 3, trajectory 2"):
        simulate(puma, ctrl, two, 1.0, 1e-3)
    bad = CallableTrajectory(lambda t: (np.full(3, np.inf), np.zeros(3), np.zeros(3)), n_joints=3)
    with pytest.raises(InputError, match=r"q_d is not finite at t=0 s, joint 0"):
        simulate(puma, ctrl, bad, 0.01, 1e-3)
    with pytest.raises(InputError, match="q0 must be finite"):
        simulate(puma, ctrl, traj, 1.0, 1e-3, q0=[0, np.nan, 0])
    with pytest.raises(ConfigurationError, match="disturbance has 2 joints but the plant has 3"):
        simulate(puma, ctrl, traj, 1.0, 1e-3, disturbance=StepDisturbance([1.0, 2.0]))


def test_progress_bar_only_when_long(puma, monkeypatch, capsys):
    sim_mod = importlib.import_module("puma_fuzzy.sim.batch")  # where the threshold lives
    monkeypatch.setattr(sim_mod, "_PROGRESS_SECONDS", 0.0)
    simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.01, 1e-3)
    assert "simulate CTC" in capsys.readouterr().err
    simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.01, 1e-3, progress=False)
    assert capsys.readouterr().err == ""


def test_fuzzy_divergence_is_a_divergence_error_not_a_scheduler_error(puma):
    from puma_fuzzy.control.controllers import fuzzy_ctc
    from puma_fuzzy.control.scheduler import paper_scheduler

    wild = fuzzy_ctc(puma, paper_scheduler(3, Kp_min=1e6, Kp_max=1e7, Kv_min=1e3, Kv_max=1e4))
    with pytest.raises(DivergenceError, match="diverged at t=") as info:
        simulate(puma, wild, PaperTrajectory(), 5.0, 1e-2, progress=False)
    assert np.isfinite(info.value.result.q).all()


def test_other_errors_inside_the_loop_pass_through(puma):
    class Boom(Controller):
        calls = 0

        def torque(self, t, q, v, q_d, v_d, a_d):
            self.calls += 1
            if self.calls > 5:
                raise RuntimeError("controller hardware fault")
            return np.zeros_like(q)

    with pytest.raises(RuntimeError, match="controller hardware fault"):
        simulate(puma, Boom(puma), PaperTrajectory(), 1.0, 1e-3, progress=False)


def test_a_controller_must_subclass_the_base(puma):
    class Duck:
        n_joints = 3

        def torque(self, t, q, v, q_d, v_d, a_d):
            return np.zeros_like(q)

    with pytest.raises(ConfigurationError, match="controller must be a puma_fuzzy.Controller"):
        simulate(puma, Duck(), PaperTrajectory(), 1.0, 1e-3, progress=False)


def test_controller_joint_count_must_match_plant(puma, ur5):
    with pytest.raises(ConfigurationError, match="plant has 3, controller 6, trajectory 3"):
        simulate(puma, classical_ctc(ur5), PaperTrajectory(), 1.0, 1e-3)


def test_disturbance_presets_and_noise():
    from puma_fuzzy.sim.disturbances import CallableDisturbance, sample_disturbance

    step = StepDisturbance([1.0, -2.0], t_start=0.5, t_end=1.0)
    np.testing.assert_array_equal(step(np.array([0.49, 0.5, 0.99, 1.0]))[:, 1], [0, -2, -2, 0])
    sine = SinusoidDisturbance([2.0, 3.0], frequency=0.5, phase=[0.0, np.pi / 2], offset=1.0)
    t = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(
        sine(t), 1.0 + np.array([2.0, 3.0]) * np.sin(np.pi * t[:, None] + [0.0, np.pi / 2])
    )
    fn = CallableDisturbance(lambda t: [t, 2 * t], n_joints=2)
    np.testing.assert_allclose(sample_disturbance(fn, t, 2), np.column_stack([t, 2 * t]))
    np.testing.assert_array_equal(sample_disturbance(None, t, 2), np.zeros((3, 2)))
    bad = CallableDisturbance(lambda t: [np.nan if t > 0.7 else 0.0, 0.0], n_joints=2)
    with pytest.raises(InputError, match=r"disturbance torque is not finite at t=1 s, joint 0"):
        sample_disturbance(bad, t, 2)
    with pytest.raises(InputError, match=r"must have shape \(3, 3\)"):
        sample_disturbance(fn, t, 3)
    with pytest.raises(ConfigurationError, match="finite t_start < t_end"):
        StepDisturbance([1.0], t_start=2.0, t_end=1.0)
    noise = MeasurementNoise(std_q=[0.1, 0.2], std_v=0.0, seed=3)
    nq, nv = noise.sample(20000, 2)
    np.testing.assert_allclose(nq.std(axis=0), [0.1, 0.2], rtol=0.03)
    assert (nv == 0).all()
    assert np.array_equal(nq, noise.sample(20000, 2)[0])
    with pytest.raises(ConfigurationError, match="std_q must be >= 0"):
        MeasurementNoise(std_q=-1.0)


def test_a_run_too_big_for_memory_is_refused_before_allocating(puma):
    """t_final = 1e4 s at dt = 1 us is 1e10 steps: refused at once with the size and fixes."""
    with pytest.raises(ConfigurationError, match=r"needs 2\.48e\+03 GB .*shorten t_final"):
        simulate(puma, classical_ctc(puma), PaperTrajectory(), 1e4, 1e-6)
    with pytest.raises(ConfigurationError, match="max_log_bytes must be a number of bytes > 0"):
        simulate(puma, classical_ctc(puma), PaperTrajectory(), 1.0, 1e-3, max_log_bytes="big")


@pytest.mark.parametrize("limit", ["big", None, float("nan"), -1.0, True])
def test_divergence_limit_must_be_a_positive_number(puma, limit):
    with pytest.raises(ConfigurationError, match="divergence_limit must be a finite number > 0"):
        simulate(puma, classical_ctc(puma), PaperTrajectory(), 0.1, 1e-3, divergence_limit=limit)
