import numpy as np
import pinocchio as pin
import pytest

from puma_fuzzy import GainScheduler
from puma_fuzzy.control.controllers import (
    PAPER_KP,
    PAPER_KV,
    ComputedTorqueController,
    classical_ctc,
    pd_gravity,
    scheduler_gain_bounds,
)
from puma_fuzzy.errors import ConfigurationError, InputError


def _pin_terms(robot, q, v):
    """M and h = C v + G straight from Pinocchio (CRBA + nonLinearEffects), independent of RNEA."""
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(robot.model, data, q, v)
    return M, h


def _coulomb(robot, v):
    return np.asarray(robot.viscous_friction) * v + np.asarray(robot.coulomb_friction) * np.sign(v)


class ConstScheduler(GainScheduler):
    def __init__(self, kp, kv, n=3):
        self.kp, self.kv, self.n_joints = np.asarray(kp, float), np.asarray(kv, float), n

    def gains(self, e, edot):
        e = np.asarray(e)
        return np.broadcast_to(self.kp, e.shape).copy(), np.broadcast_to(self.kv, e.shape).copy()


class ErrorScheduler(GainScheduler):
    """Kp grows with |e| (a stand-in with a known law): Kp = 300 + 1000 |e|, Kv = 35 + 10 |edot|."""

    n_joints = 3

    def gains(self, e, edot):
        return 300 + 1000 * np.abs(e), 35 + 10 * np.abs(edot)


def test_ctc_matches_M_gamma0_plus_h_plus_F(puma, rng):
    ctrl = classical_ctc(puma)
    q, v, qd, vd, ad = rng.uniform(-1, 1, (5, 3))
    tau, Kp, Kv = ctrl.evaluate(0.0, q, v, qd, vd, ad)
    M, h = _pin_terms(puma, q, v)
    gamma0 = ad + PAPER_KV * (vd - v) + PAPER_KP * (qd - q)
    np.testing.assert_allclose(tau, M @ gamma0 + h + _coulomb(puma, v), rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(Kp, [300.0] * 3)
    np.testing.assert_array_equal(Kv, [35.0] * 3)
    no_f = classical_ctc(puma, friction_compensation=False).evaluate(0.0, q, v, qd, vd, ad)[0]
    np.testing.assert_allclose(no_f, M @ gamma0 + h, rtol=1e-10, atol=1e-9)


def test_batch_equals_one_state_each(puma, rng):
    for ctrl in (
        classical_ctc(puma, Kp=[100, 200, 300], Kv=[20, 30, 40]),
        ComputedTorqueController(puma, scheduler=ErrorScheduler()),
        pd_gravity(puma),
    ):
        X = rng.uniform(-1, 1, (5, 4, 3))
        tau, Kp, Kv = ctrl.evaluate(0.0, *X)
        assert tau.shape == Kp.shape == Kv.shape == (4, 3)
        for b in range(4):
            t1, kp1, kv1 = ctrl.evaluate(0.0, *X[:, b])
            np.testing.assert_allclose(tau[b], t1, rtol=1e-12, atol=1e-10)
            np.testing.assert_allclose(Kp[b], kp1)
            np.testing.assert_allclose(Kv[b], kv1)


def test_scheduler_gains_used_in_law(puma, rng):
    q, v, qd, vd, ad = rng.uniform(-0.5, 0.5, (5, 3))
    fuzzy = ComputedTorqueController(puma, scheduler=ErrorScheduler())
    tau, Kp, Kv = fuzzy.evaluate(0.0, q, v, qd, vd, ad)
    e, ed = qd - q, vd - v
    np.testing.assert_allclose(Kp, 300 + 1000 * np.abs(e))
    np.testing.assert_allclose(Kv, 35 + 10 * np.abs(ed))
    fixed = classical_ctc(puma, Kp=Kp, Kv=Kv).evaluate(0.0, q, v, qd, vd, ad)[0]
    np.testing.assert_allclose(tau, fixed, rtol=1e-12)
    kp, kv = scheduler_gain_bounds(ConstScheduler([1, 2, 3], [4, 5, 6]), 3)
    np.testing.assert_array_equal(kp, [1, 2, 3])
    np.testing.assert_array_equal(kv, [4, 5, 6])


def test_torque_saturation_at_urdf_limits(puma):
    ctrl = classical_ctc(puma, torque_limit="urdf")
    q = np.zeros(3)
    big = np.full(3, 10.0)  # rad of error: asks for far more than the motors give
    tau, _, _ = ctrl.evaluate(0.0, q, q, big, q, q)
    np.testing.assert_allclose(np.abs(tau), puma.tau_max)
    tau, _, _ = classical_ctc(puma, torque_limit=5.0).evaluate(0.0, q, q, -big, q, q)
    np.testing.assert_allclose(tau, -5.0)


def test_pd_gravity_law(puma, rng):
    q, v, qd, vd = rng.uniform(-1, 1, (4, 3))
    ctrl = pd_gravity(puma, Kp=[50, 60, 70], Kv=[5, 6, 7])
    tau, _, _ = ctrl.evaluate(0.0, q, v, qd, vd, np.zeros(3))
    G = pin.computeGeneralizedGravity(puma.model, puma.model.createData(), q)
    np.testing.assert_allclose(tau, [50, 60, 70] * (qd - q) + [5, 6, 7] * (vd - v) + G, rtol=1e-10)
    # default gains: the CTC's 300 and 35 scaled by diag M(0)
    M0, _ = _pin_terms(puma, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(pd_gravity(puma).Kp, 300 * np.diag(M0), rtol=1e-12)
    step = ctrl.torque(0.0, q[None], v[None], qd[None], vd[None], np.zeros((1, 3)))[0]
    np.testing.assert_allclose(step, tau, rtol=1e-12)


def test_controller_errors(puma):
    with pytest.raises(
        InputError, match=r"Kp must be > 0 for every joint; got \[-1.0, -1.0, -1.0\]"
    ):
        classical_ctc(puma, Kp=-1.0)
    with pytest.raises(InputError, match=r"Kv must be a scalar or have shape \(3,\)"):
        classical_ctc(puma, Kv=[1, 2])
    with pytest.raises(ConfigurationError, match="torque_limit must be None, 'urdf' or N m"):
        classical_ctc(puma, torque_limit="motor")
    with pytest.raises(ConfigurationError, match=r"torque limits must be > 0 N m"):
        classical_ctc(puma, torque_limit=[1.0, 0.0, 1.0])
    with pytest.raises(
        ConfigurationError, match="scheduler has 2 joints but the controller's robot has 3"
    ):
        ComputedTorqueController(puma, scheduler=ConstScheduler(1, 1, n=2))
    with pytest.raises(
        ConfigurationError, match=r"scheduler must be a puma_fuzzy.control.base.GainScheduler"
    ):
        ComputedTorqueController(puma, scheduler=object())
    with pytest.raises(InputError, match=r"q must have shape \(3,\) for one state or \(B, 3\)"):
        classical_ctc(puma).evaluate(
            0.0, np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        )
    with pytest.raises(InputError, match="v must be finite"):
        classical_ctc(puma).evaluate(
            0.0, np.zeros(3), [0, np.nan, 0], np.zeros(3), np.zeros(3), np.zeros(3)
        )


def test_per_row_parameters_must_agree_on_their_row_count(puma):
    import puma_fuzzy as pf

    ctrl = classical_ctc(puma, Kp=np.full((5, 3), 300.0), Kv=np.full((7, 3), 35.0))
    with pytest.raises(
        ConfigurationError, match=r"different numbers of rows: \{'Kp': 5, 'Kv': 7\}"
    ):
        pf.simulate_batch([puma] * 5, ctrl, "paper", 0.01, 1e-3, progress=False)
    ok = classical_ctc(puma, Kp=np.full((5, 3), 300.0), Kv=np.full((5, 3), 35.0))
    assert ok.n_rows == 5
    with pytest.raises(
        ConfigurationError, match="carries parameters for 5 rows but the run has B=4"
    ):
        pf.simulate_batch([puma] * 4, ok, "paper", 0.01, 1e-3, progress=False)
