r"""The core against closed-form solutions, for B = 1 (``simulate``) and B = 3 (a batch).

With the controller's model equal to the plant (inertias and friction: ``controller_model=
"plant"`` in a batch, the plant itself as the controller's robot for ``simulate``), CTC
makes the acceleration exactly the commanded one, so for a constant reference the error
obeys, joint by joint,

.. math::
    \ddot e + K_v \dot e + K_p e = 0,\qquad e(0) = e_0,\ \dot e(0) = 0

whose solution is written below for the three cases (distinct real roots, a double root,
complex roots) and checked against the matrix exponential. The integrators are then
measured against it: semi-implicit Euler is first order, RK4 (continuous control) fourth
order, for one plant and for a batch whose rows have their own plants and gains.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

import puma_fuzzy as pf

QD = np.array([0.3, -0.4, 0.5])  # rad: the constant reference
E0 = np.deg2rad([[4.0, -6.0, 8.0], [-5.0, 3.0, 6.0], [7.0, 5.0, -4.0]])  # rad, per row
# (Kp 1/s^2, Kv 1/s): overdamped (roots -15, -20), critically damped (-20, -20), and
# underdamped (zeta = 0.4, omega_n = 30 rad/s)
GAINS = np.array([[300.0, 35.0], [400.0, 40.0], [900.0, 24.0]])
T_FINAL = 0.4  # s
QUIET = dict(progress=False)


def constant_reference(t):
    z = np.zeros((np.size(t), 3))
    return z + QD, z, z.copy()


REFERENCE = pf.CallableTrajectory(constant_reference, 3, vectorized=True)


def closed_form(t, e0, kp, kv):
    """Solution of e'' + kv e' + kp e = 0 from (e0, 0), (T,) times -> (T, n)."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    e0 = np.asarray(e0, dtype=np.float64)
    disc = kv * kv - 4.0 * kp
    if disc > 0:
        r1, r2 = (-kv + np.sqrt(disc)) / 2, (-kv - np.sqrt(disc)) / 2
        c2 = -r1 * e0 / (r2 - r1)
        return (e0 - c2) * np.exp(r1 * t) + c2 * np.exp(r2 * t)
    if disc == 0:
        r = -kv / 2
        return e0 * (1.0 - r * t) * np.exp(r * t)
    alpha, w = -kv / 2, np.sqrt(-disc) / 2
    return e0 * np.exp(alpha * t) * (np.cos(w * t) - alpha / w * np.sin(w * t))


@pytest.fixture(scope="module")
def plants(puma):
    """Three plants with their own inertias and friction (the controller knows each)."""
    return [
        puma.perturbed(mass_scale=0.8, friction_scale=0.5),
        puma.perturbed(mass_scale=[1.1, 0.9, 1.2], friction_scale=1.0),
        puma.perturbed(mass_scale=1.3, friction_scale=2.0, payload_mass=1.0),
    ]


def single_error(plant, row, dt, integrator):
    """max |e - closed form| / max |e0| of simulate() of one plant with row's gains."""
    kp, kv = GAINS[row]
    ctrl = pf.classical_ctc(plant, Kp=kp, Kv=kv)  # the plant is the controller's model
    res = pf.simulate(
        plant, ctrl, REFERENCE, T_FINAL, dt, integrator=integrator, q0=QD - E0[row], **QUIET
    )
    np.testing.assert_allclose(res.e[0], E0[row], rtol=1e-14)
    ref = closed_form(res.t, E0[row], kp, kv)
    return np.abs(res.e - ref).max() / np.abs(E0[row]).max()


def batch_errors(plants, dt, integrator, workers=1):
    """The same for a batch of 3 plants, row b with gains GAINS[b] (given as (B, n))."""
    res = pf.simulate_batch(
        plants,
        pf.classical_ctc(plants[0]),
        REFERENCE,
        T_FINAL,
        dt,
        integrator=integrator,
        controller_model="plant",
        Kp=np.repeat(GAINS[:, :1], 3, axis=1),
        Kv=np.repeat(GAINS[:, 1:], 3, axis=1),
        q0=QD - E0,
        workers=workers,
        **QUIET,
    )
    out = []
    for b in range(len(plants)):
        r = res.plant(b)
        np.testing.assert_array_equal(r.Kp[0], np.full(3, GAINS[b, 0]))
        ref = closed_form(r.t, E0[b], *GAINS[b])
        out.append(np.abs(r.e - ref).max() / np.abs(E0[b]).max())
    return np.array(out)


def tolerance(row, dt, integrator):
    """Relative error bound tied to the step: (omega_n dt)^p, p the order of the method."""
    omega_dt = np.sqrt(GAINS[row, 0]) * dt
    return omega_dt if integrator == "euler" else omega_dt**4


# ---------------------------------------------------------------------------- closed form
@pytest.mark.parametrize("row", [0, 1, 2])
def test_closed_form_is_the_matrix_exponential(row):
    kp, kv = GAINS[row]
    assert (kv * kv - 4 * kp > 0, kv * kv - 4 * kp == 0, kv * kv - 4 * kp < 0)[row]
    t = np.linspace(0.0, T_FINAL, 41)
    A = np.array([[0.0, 1.0], [-kp, -kv]])
    ref = np.array([[(expm(A * ti) @ [e, 0.0])[0] for e in E0[row]] for ti in t])
    np.testing.assert_allclose(closed_form(t, E0[row], kp, kv), ref, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- analytic error
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("row", [0, 1, 2])
def test_one_plant_follows_the_closed_form(plants, row, integrator):
    dt = 1e-3
    err = single_error(plants[row], row, dt, integrator)
    assert err < tolerance(row, dt, integrator)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_batch_rows_follow_their_own_closed_form(plants, integrator, workers):
    dt = 1e-3
    errs = batch_errors(plants, dt, integrator, workers)
    for b, err in enumerate(errs):
        assert err < tolerance(b, dt, integrator), f"row {b}: {err}"
    # a row run with another row's gains would fail: the closed forms differ by more
    t = np.arange(0, 401) * dt
    for b in range(3):
        own = closed_form(t, E0[b], *GAINS[b])
        for g in range(3):
            if g != b:
                gap = np.abs(closed_form(t, E0[b], *GAINS[g]) - own).max() / np.abs(E0[b]).max()
                assert gap > 2 * max(tolerance(b, dt, "euler"), tolerance(g, dt, "euler"))


# ---------------------------------------------------------------------------- order
ORDERS = {"euler": (1, (4e-3, 2e-3, 1e-3)), "rk4": (4, (1e-2, 5e-3, 2.5e-3))}


def _assert_order(errors, p, what):
    """Each halving of dt divides the error by 2^p, within a factor 1.5."""
    errors = np.asarray(errors)
    ratios = errors[:-1] / errors[1:]
    lo, hi = 2.0**p / 1.5, 2.0**p * 1.5
    assert ((ratios > lo) & (ratios < hi)).all(), f"{what}: ratios {ratios}, want [{lo}, {hi}]"


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_convergence_order_one_plant(plants, integrator):
    p, dts = ORDERS[integrator]
    for row in (0, 2):
        errors = [single_error(plants[row], row, dt, integrator) for dt in dts]
        _assert_order(errors, p, f"B=1 {integrator} row {row}")


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_convergence_order_batch(plants, integrator):
    p, dts = ORDERS[integrator]
    errors = np.array([batch_errors(plants, dt, integrator) for dt in dts])  # (dts, B)
    for b in range(len(plants)):
        _assert_order(errors[:, b], p, f"B=3 {integrator} row {b}")
