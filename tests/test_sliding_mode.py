"""Sliding-mode CTC: the numpy law against Pinocchio, the compiled stage against the numpy law,
the closed loop against the surface's analytic motion, and its parameter checks.

Independent references: ``pin.rnea`` on the robot's Pinocchio model plus the friction written
out here (the law's torque); the same controller with its ``torque`` overridden by
``super().torque`` (runs as a Python callback, so the numpy code drives the plant) for the
compiled stage; and, with an exact model and continuous control, the closed form of
:math:`\\dot s = -k\\,\\mathrm{sat}(s/\\phi)` (a linear approach at rate k, then
:math:`\\phi e^{-k (t - t_1)/\\phi}` inside the layer) for the loop.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.sliding_mode import (
    SLIDING_MODE_PAPER_EQUIVALENT,
    SlidingModeController,
    sliding_mode_ctc,
)
from puma_fuzzy.errors import ConfigurationError, InputError
from puma_fuzzy.sim.trajectory import sample_trajectory

pytestmark = pytest.mark.usefixtures("native_lib")

LAM = np.array([10.0, 15.0, 20.0])  # 1/s
K = np.array([50.0, 80.0, 30.0])  # rad/s^2
PHI = np.array([0.5, 1.0, 0.2])  # rad/s
QUIET = dict(progress=False)


def _reference_torque(robot, lam, k, phi, q, v, qd, vd, ad, friction=True):
    """The law written out per row with pin.rnea and the robot's friction coefficients."""
    out = np.empty_like(q)
    for b in range(q.shape[0]):
        L, Kk, P = (np.broadcast_to(x, q.shape)[b] for x in (lam, k, phi))
        e, ed = qd[b] - q[b], vd[b] - v[b]
        s = ed + L * e
        sat = np.minimum(1.0, np.maximum(-1.0, s / P))
        a = ad[b] + L * ed + Kk * sat
        tau = pin.rnea(robot.model, robot.model.createData(), q[b], v[b], a)
        if friction:
            tau = tau + robot.viscous_friction * v[b] + robot.coulomb_friction * np.sign(v[b])
        out[b] = tau
    return out


def test_torque_equals_rnea_of_the_sliding_mode_acceleration(puma, rng):
    B = 40
    q, v, qd, vd, ad = (rng.normal(0, s, (B, 3)) for s in (1.0, 2.0, 1.0, 2.0, 5.0))
    lam = rng.uniform(1, 30, (B, 3))
    k = rng.uniform(1, 300, (B, 3))
    phi = rng.uniform(0.05, 5, (B, 3))
    for fc in (True, False):
        c = SlidingModeController(puma, lam=lam, k=k, phi=phi, friction_compensation=fc)
        tau, Kp, Kv = c.evaluate(0.0, q, v, qd, vd, ad)
        ref = _reference_torque(puma, lam, k, phi, q, v, qd, vd, ad, friction=fc)
        np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-10)
        assert np.isnan(Kp).all() and np.isnan(Kv).all()  # no gains to log
    # both sides of the layer are visited (the saturation is exercised)
    s = np.abs((vd - v) + lam * (qd - q)) / phi
    assert (s > 1).any() and (s < 1).any()


def test_inside_a_wide_layer_it_is_the_classical_ctc(puma, rng):
    """lam = 15, k/phi = 20: Kv = 35, Kp = 300 while |s| < phi = 10 rad/s."""
    q = rng.normal(0, 0.5, (20, 3))
    qd = q + rng.normal(0, 0.05, (20, 3))
    v, vd, ad = (rng.normal(0, 0.5, (20, 3)) for _ in range(3))
    smc = sliding_mode_ctc(puma)
    ctc = pf.classical_ctc(puma, Kp=300.0, Kv=35.0)
    assert SLIDING_MODE_PAPER_EQUIVALENT == (15.0, 200.0, 10.0)
    np.testing.assert_allclose(
        smc.evaluate(0.0, q, v, qd, vd, ad)[0], ctc.evaluate(0.0, q, v, qd, vd, ad)[0],
        rtol=1e-11, atol=1e-9,
    )  # fmt: skip


class NumpySMC(SlidingModeController):
    """The same law through its numpy ``torque`` (a Python callback in the kernel)."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d)


@pytest.mark.parametrize("per_row", [False, True])
def test_compiled_stage_equals_the_numpy_law_in_closed_loop(puma, per_row):
    rng = np.random.default_rng(4)
    plants = [
        puma.perturbed(
            mass_scale=rng.uniform(0.7, 1.3, 3),
            friction_scale=rng.uniform(0.5, 1.5, 3),
            payload_mass=rng.uniform(0.0, 2.0),
        )  # fmt: skip
        for _ in range(3)
    ]
    if per_row:
        params = dict(lam=np.stack([LAM, 2 * LAM, LAM]), k=np.stack([K, K, 3 * K]),
                      phi=np.stack([PHI, PHI, 2 * PHI]))  # fmt: skip
    else:
        params = dict(lam=LAM, k=K, phi=PHI)
    opts = dict(torque_limit="urdf")
    q0 = np.deg2rad([[5.0, -4.0, 3.0], [-6.0, 2.0, 8.0], [1.0, 7.0, -5.0]])
    run = dict(q0=q0, control="zoh", control_dt=2e-3, **QUIET)
    a = pf.simulate_batch(plants, SlidingModeController(puma, **params, **opts), "paper", 0.6,
                          1e-3, **run)  # fmt: skip
    b = pf.simulate_batch(plants, NumpySMC(puma, **params, **opts), "paper", 0.6, 1e-3, **run)
    assert a.meta["law"] == "compiled" and b.meta["law"] == "python callback"
    for name in ("q", "v", "tau"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * (1 + np.abs(y).max()), err_msg=name)
    assert np.isnan(a.Kp).all()
    # the torque saturated somewhere and the layer was left: a non-trivial run
    assert np.abs(np.abs(a.tau) - puma.tau_max).min() < 1e-9 or np.abs(a.tau).max() > 1.0


def _surface_closed_form(t, s0, k, phi):
    """s(t) of ds/dt = -k sat(s/phi) from s0 (per joint)."""
    s = np.empty((t.size, s0.size))
    for j in range(s0.size):
        t1 = max(0.0, (abs(s0[j]) - phi[j]) / k[j])
        sign = np.sign(s0[j])
        outside = t < t1
        s[outside, j] = s0[j] - sign * k[j] * t[outside]
        s0_in = s0[j] if t1 == 0 else sign * phi[j]
        s[~outside, j] = s0_in * np.exp(-k[j] / phi[j] * (t[~outside] - t1))
    return s


def test_exact_model_surface_follows_its_closed_form(puma):
    """Exact model, continuous RK4: s = e' + lam e approaches the layer at rate k, then decays."""
    lam = np.array([8.0, 12.0, 10.0])  # 1/s
    k = np.array([20.0, 30.0, 25.0])  # rad/s^2
    phi = np.array([0.3, 0.2, 0.4])  # rad/s
    e0 = np.deg2rad([6.0, -5.0, 4.0])  # rad: q0 = q_d(0) - e0, v0 = v_d(0), so s0 = lam e0
    traj = pf.PaperTrajectory()
    qd0, vd0, _ = (x[0] for x in sample_trajectory(traj, np.array([0.0])))
    ctrl = SlidingModeController(puma, lam=lam, k=k, phi=phi)
    res = pf.simulate(puma, ctrl, traj, 0.4, 2.5e-4, integrator="rk4", q0=qd0 - e0, v0=vd0,
                      **QUIET)  # fmt: skip
    s = (res.v_d - res.v) + lam * (res.q_d - res.q)
    ref = _surface_closed_form(res.t, lam * e0, k, phi)
    assert (np.abs(lam * e0) > phi).all()  # every joint starts outside its layer
    # rad/s: RK4 at 0.25 ms is exact to ~1e-12 on either side of the layer's edge; the step
    # that crosses it (sat has a kink there) leaves an error of ~k dt^2 (measured 2e-6)
    np.testing.assert_allclose(s, ref, rtol=0, atol=1e-5)
    assert np.abs(s[-1]).max() < 1e-3 and np.abs(ref[-1]).max() > 1e-12  # reached and decayed


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(lam=-1.0), r"lam must be > 0 for every joint; got \[-1.0, -1.0, -1.0\]"),
        (dict(k=[1.0, 2.0]), r"k must be a scalar or have shape \(3,\).*got shape \(2,\)"),
        (dict(phi=np.ones((2, 4))), r"phi must be a scalar, \(3,\) per joint or \(B, 3\) per row"),
        (dict(phi=np.nan), "phi"),
        (dict(k=np.array([[1.0, 2.0, 0.0]])), r"k must be > 0 everywhere; got min .*0\.0"),
    ],
)
def test_bad_parameters_name_the_value(puma, kwargs, match):
    with pytest.raises(InputError, match=match):
        SlidingModeController(puma, **kwargs)


def test_rows_and_with_rows(puma):
    c = SlidingModeController(puma, lam=np.stack([LAM, 2 * LAM]), k=K, phi=PHI)
    assert c.n_rows == 2
    np.testing.assert_array_equal(c.rows(1, 2).lam, [2 * LAM])
    d = c.with_rows(k=np.stack([K, 2 * K]))
    stage = d.law_stage(2)
    assert stage.I.tolist() == [1, 2]
    np.testing.assert_array_equal(stage.F[6:12], np.concatenate([K, 2 * K]))
    with pytest.raises(InputError, match=r"k must be finite and > 0 everywhere"):
        c.with_rows(k=np.stack([K, -K]))
    with pytest.raises(ConfigurationError, match="different numbers of rows"):
        c.with_rows(k=np.stack([K, K, K]))
    with pytest.raises(ConfigurationError, match="no per-row parameter 'Kp'"):
        c.with_rows(Kp=np.ones((2, 3)))
    assert NumpySMC(puma).law_stage(1) is None
    assert c.describe()["type"] == "sliding_mode"


# ---------------------------------------------------------------------------- the family
def test_family_rows_are_each_candidate_alone_and_hold_the_classical_ctc(puma, rng):
    fam = pf.SlidingModeFamily()
    assert set(fam.space) == {"lam", "k", "phi"} and all(p.per_joint for p in fam.space.values())
    B = 5
    params = {
        name: np.exp(rng.uniform(np.log(p.low), np.log(p.high), (B, 3)))
        for name, p in fam.space.items()
    }
    ctrl = fam.build(puma, params, torque_limit="urdf")
    assert ctrl.n_rows == B and ctrl.name == "sliding mode"
    q, v, qd, vd, ad = (rng.normal(0, 0.3, (B, 3)) for _ in range(5))
    tau = ctrl.evaluate(0.0, q, v, qd, vd, ad)[0]
    for b in range(B):
        one = {k: x[b] for k, x in params.items()}
        ref = _reference_torque(puma, *(one[k] for k in ("lam", "k", "phi")),
                                q[b : b + 1], v[b : b + 1], qd[b : b + 1], vd[b : b + 1],
                                ad[b : b + 1])[0]  # fmt: skip
        np.testing.assert_allclose(tau[b], np.clip(ref, -puma.tau_max, puma.tau_max), rtol=1e-12,
                                   atol=1e-10)  # fmt: skip
    # the first candidate of the study: the classical CTC inside its layer, cost for cost
    cond = pf.Conditions.make(puma, t_final=0.3, dt=1e-3)
    cost = pf.Cost({"ise": 1.0})
    lam, k, phi = SLIDING_MODE_PAPER_EQUIVALENT
    a = pf.evaluate(fam, puma, {"lam": lam, "k": k, "phi": phi}, cond, cost)
    b = pf.evaluate(pf.FixedGains(), puma, {"Kp": 300.0, "Kv": 35.0}, cond, cost)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-9)
    with pytest.raises(ConfigurationError, match="phi must be a Param"):
        pf.SlidingModeFamily(phi="wide")
