"""Per-row parameters: each batch row gets what that row's parameters give alone.

All rows run the SAME plant from the SAME start, so rows differ only by their parameters: a
worker that sliced the rows without their offset (row 2 running with row 0's parameters)
gives row 2 the numbers of row 0 and fails here. With 2 workers and B = 3 the rows split
0..1 and 2.
"""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.errors import ConfigurationError, InputError

B = 3
DT = 1e-3  # s
T_FINAL = 0.25  # s
TOL = 1e-12  # relative to each signal's scale
Q0 = np.deg2rad([6.0, -8.0, 10.0])  # rad: errors large enough for the scheduler to act
G1 = np.array([[3.0, 4.0, 5.0], [6.0, 8.0, 10.0], [12.0, 9.0, 4.0]])  # 1/rad
KP_MAX = np.array([[600.0, 900.0, 1200.0], [1500.0, 700.0, 400.0], [1000.0, 1000.0, 800.0]])
QUIET = dict(progress=False)


class PIDLikeCTC(pf.Controller):
    r"""A user's CTC with a per-row stiffness and a velocity-dependent damping.

    :math:`\tau = \hat M(q)(\ddot q_d + k_v \dot e + k_p e + k_s \tanh(e/0.01)) + \hat h`,
    ``kp`` (B, n) per row.
    """

    row_parameters = ("kp",)

    def __init__(self, robot, kp, kv=30.0, ks=5.0, **kwargs):
        super().__init__(robot, **kwargs)
        self.kp = np.asarray(kp, dtype=np.float64)
        self.kv, self.ks = float(kv), float(ks)

    def torque(self, t, q, v, q_d, v_d, a_d):
        e, ed = q_d - q, v_d - v
        a = a_d + self.kv * ed + self.kp * e + self.ks * np.tanh(e / 0.01)
        return self.model_for(q.shape[0]).inverse_dynamics(q, v, a, friction=True)

    def logged_gains(self):
        return self.kp, np.full_like(self.kp, self.kv)


def assert_row_equals(res, i, single, tol=TOL):
    r = res.plant(i)
    for name in ("q", "v", "a", "tau", "Kp", "Kv"):
        ref = getattr(single, name)
        scale = 1.0 + np.abs(ref).max()
        np.testing.assert_allclose(
            getattr(r, name), ref, rtol=0, atol=tol * scale, err_msg=f"row {i} {name}"
        )


@pytest.fixture(scope="module")
def row_singles(puma):
    """simulate() of each row's parameters alone (a scheduler with (n,) parameters)."""
    out = []
    for i in range(B):
        sched = pf.paper_scheduler(G1=G1[i], Kp_max=KP_MAX[i])
        assert sched.n_rows is None
        out.append(pf.simulate(puma, pf.fuzzy_ctc(puma, sched), "paper", T_FINAL, DT, q0=Q0))
    # guard: the rows' gains really differ (by far more than the tolerance)
    for i in range(1, B):
        assert np.abs(out[i].Kp - out[0].Kp).max() > 10.0  # 1/s^2
    return out


def test_per_row_scheduler_gains_equal_the_rows_alone(rng):
    sched = pf.paper_scheduler(G1=G1, Kp_max=KP_MAX)
    assert sched.n_rows == B
    e = rng.uniform(-0.3, 0.3, (B, 3))
    ed = rng.uniform(-2.0, 2.0, (B, 3))
    Kp, Kv = sched.gains(e, ed)
    for i in range(B):
        kp, kv = pf.paper_scheduler(G1=G1[i], Kp_max=KP_MAX[i]).gains(e[i], ed[i])
        np.testing.assert_allclose(Kp[i], kp, rtol=1e-14)
        np.testing.assert_allclose(Kv[i], kv, rtol=1e-14)
    part = sched.rows(1, 3)
    assert part.n_rows == 2
    Kp2, Kv2 = part.gains(e[1:], ed[1:])
    np.testing.assert_array_equal(Kp2, Kp[1:])
    np.testing.assert_array_equal(Kv2, Kv[1:])
    with pytest.raises(InputError, match=r"parameters for B=3 rows; e must have shape \(3, 3\)"):
        sched.gains(e[:2], ed[:2])


@pytest.mark.parametrize("workers", [1, 2])
def test_per_row_scheduler_in_a_batch(puma, row_singles, workers):
    ctrl = pf.fuzzy_ctc(puma, pf.paper_scheduler(G1=G1, Kp_max=KP_MAX))
    assert ctrl.n_rows == B
    res = pf.simulate_batch(
        [puma] * B,
        ctrl,
        "paper",
        T_FINAL,
        DT,
        q0=Q0,
        workers=workers,
        convention="local",
        **QUIET,
    )
    assert res.meta["workers"] == workers
    for i in range(B):
        assert_row_equals(res, i, row_singles[i])


@pytest.mark.parametrize("workers", [1, 2])
def test_per_row_scheduler_with_per_row_scales_and_rk4(puma, workers):
    """Per-row scheduler parameters and per-row kp_scale together, RK4, zero-order hold."""
    # (B, n): a (B,) vector would read as per joint here, since B = n = 3
    kp_scale = np.repeat(np.array([0.8, 1.0, 1.3])[:, None], 3, axis=1)
    ctrl = pf.fuzzy_ctc(puma, pf.paper_scheduler(G1=G1, Kp_max=KP_MAX))
    kw = dict(integrator="rk4", control="zoh", control_dt=3 * DT, q0=Q0, **QUIET)
    res = pf.simulate_batch(
        [puma] * B, ctrl, "paper", T_FINAL, DT, kp_scale=kp_scale, workers=workers, **kw
    )
    for i in range(B):
        own = pf.fuzzy_ctc(
            puma, pf.paper_scheduler(G1=G1[i], Kp_max=KP_MAX[i]), kp_scale=kp_scale[i]
        )
        assert_row_equals(res, i, pf.simulate(puma, own, "paper", T_FINAL, DT, **kw))


@pytest.mark.parametrize("workers", [1, 2])
def test_user_controller_per_row_parameter_is_sliced_with_its_rows(puma, workers):
    kp = np.array([[100.0, 200.0, 300.0], [400.0, 150.0, 250.0], [900.0, 600.0, 50.0]])
    ctrl = PIDLikeCTC(puma, kp)
    assert ctrl.n_rows == B
    part = ctrl.rows(2, 3)
    np.testing.assert_array_equal(part.kp, kp[2:3])
    np.testing.assert_array_equal(ctrl.kp, kp)  # rows() copies, the original keeps B rows
    res = pf.simulate_batch([puma] * B, ctrl, "paper", T_FINAL, DT, q0=Q0, workers=workers, **QUIET)
    for i in range(B):
        single = pf.simulate(puma, PIDLikeCTC(puma, kp[i]), "paper", T_FINAL, DT, q0=Q0, **QUIET)
        assert_row_equals(res, i, single)
        np.testing.assert_array_equal(res.plant(i).Kp, np.broadcast_to(kp[i], single.Kp.shape))
    taus = [res.plant(i).tau for i in range(B)]
    assert min(np.abs(taus[0] - t).max() for t in taus[1:]) > 1.0  # N m: rows differ


def test_rows_of_another_b_are_refused(puma):
    ctrl = pf.fuzzy_ctc(puma, pf.paper_scheduler(G1=G1, Kp_max=KP_MAX))
    with pytest.raises(ConfigurationError, match=r"parameters for 3 rows but the run has B=4"):
        pf.simulate_batch([puma] * 4, ctrl, "paper", T_FINAL, DT, **QUIET)
    with pytest.raises(ConfigurationError, match=r"parameters for 3 rows but the run has B=1"):
        pf.simulate(puma, PIDLikeCTC(puma, np.ones((B, 3))), "paper", T_FINAL, DT, **QUIET)
