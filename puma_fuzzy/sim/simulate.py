r"""Closed-loop simulation with fixed-step integrators.

Plant (a :class:`~puma_fuzzy.robot.Robot`, Pinocchio ABA plus the plant's own friction):

.. math::
    \ddot q = M(q)^{-1}\big(\tau + \tau_{ext}(t) - C(q,\dot q)\dot q - G(q) - F(\dot q)\big)

Integrators (step dt, N = t_final / dt steps, every step logged):

- ``"euler"``: semi-implicit (symplectic) Euler, :math:`v_{k+1} = v_k + dt\,a_k`,
  :math:`q_{k+1} = q_k + dt\,v_{k+1}`; order 1.
- ``"rk4"``: classical Runge-Kutta on (q, v); order 4.

Control: ``"continuous"`` evaluates the controller at every integrator stage (a
continuous-time controller; with Euler that is once a step); ``"zoh"`` evaluates it every
``control_dt`` (a multiple of dt) and holds the torque in between, like a real controller.
Measurement noise, when given, is drawn once per control update (held over RK4 stages).

The reference, the disturbance and the noise are sampled on the grid before the loop
(checked once), so the inner loop only calls Pinocchio and does a few vector operations.
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np

from .._validation import positive_time, state_array, whole_steps
from ..errors import ConfigurationError, DivergenceError
from ..results.result import SimulationResult
from .disturbances import sample_disturbance
from .trajectory import as_trajectory, sample_trajectory

__all__ = ["INTEGRATORS", "CONTROL_MODES", "simulate"]

INTEGRATORS = ("euler", "rk4")
CONTROL_MODES = ("continuous", "zoh")
_PROGRESS_SECONDS = 2.0  # show a progress bar when a run is expected to take longer
_COST_PER_CALL = 12e-6  # s, rough cost of one controller + plant evaluation (for the estimate)
_CHUNK = 250  # steps between divergence checks and progress updates


def simulate(
    plant: Any,
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    *,
    integrator: str = "euler",
    control: str = "continuous",
    control_dt: float | None = None,
    q0: Any = None,
    v0: Any = None,
    disturbance: Any = None,
    noise: Any = None,
    divergence_limit: float = 1e4,
    quiet: bool = False,
    meta: dict[str, Any] | None = None,
) -> SimulationResult:
    """Simulate ``plant`` under ``controller`` tracking ``trajectory`` from t = 0 to ``t_final``.

    Args:
        plant: the simulated robot (its friction included).
        controller: object with ``stepper()`` (see :mod:`~puma_fuzzy.controllers`) built on
            its own model, with as many joints as the plant.
        trajectory: reference ``trajectory(t) -> (q_d, v_d, a_d)`` (rad); ``"paper"`` for
            the paper's (degrees).
        t_final: duration (s), a multiple of ``dt``.
        dt: integrator step (s).
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        control: ``"continuous"`` or ``"zoh"`` (zero-order hold every ``control_dt``).
        control_dt: control period (s) for ``"zoh"``, a multiple of dt (default dt).
        q0: initial joint positions (rad); default 0.
        v0: initial joint velocities (rad/s); default 0 (at rest).
        disturbance: external torque ``d(t) -> (n,)`` N m (see :mod:`~puma_fuzzy.disturbances`).
        noise: :class:`~puma_fuzzy.disturbances.MeasurementNoise` on the measured q, v.
        divergence_limit: a |q| (rad) or |v| (rad/s) beyond this counts as divergence.
        quiet: no progress bar (one is shown when the run is expected to take > 2 s).
        meta: extra metadata stored in the result (e.g. the scenario name).

    Returns:
        :class:`~puma_fuzzy.result.SimulationResult` with N + 1 samples.

    Raises:
        ConfigurationError: bad dt, t_final, integrator, control mode, or joint counts that
            do not match between plant, controller and trajectory.
        InputError: a non-finite initial state, reference or disturbance value.
        DivergenceError: the state became non-finite or exceeded ``divergence_limit``;
            carries ``.time``, ``.joint`` and ``.result`` (the run up to the last good step).

    """
    # ---- validate once -------------------------------------------------------------
    dt = positive_time("dt", dt)
    t_final = positive_time("t_final", t_final)
    if integrator not in INTEGRATORS:
        raise ConfigurationError(f"integrator must be one of {INTEGRATORS}; got {integrator!r}")
    if control not in CONTROL_MODES:
        raise ConfigurationError(f"control must be one of {CONTROL_MODES}; got {control!r}")
    if not (math.isfinite(divergence_limit) and divergence_limit > 0):
        raise ConfigurationError(
            f"divergence_limit must be finite and > 0; got {divergence_limit!r}"
        )
    N = whole_steps("t_final", t_final, dt, "dt")
    if control == "zoh":
        cdt = dt if control_dt is None else positive_time("control_dt", control_dt)
        hold = whole_steps("control_dt", cdt, dt, "dt")
    else:
        if control_dt is not None:
            raise ConfigurationError(
                "control_dt applies to control='zoh' only; pass control='zoh' to hold the torque"
            )
        cdt, hold = dt, 1
    n = int(plant.nv)
    ctrl_robot = getattr(controller, "robot", None)
    n_ctrl = int(getattr(controller, "n_joints", ctrl_robot.nv if ctrl_robot is not None else n))
    trajectory = as_trajectory(trajectory, n_joints=n)
    n_traj = int(trajectory.n_joints)
    if not (n == n_ctrl == n_traj):
        raise ConfigurationError(
            f"joint counts differ: plant has {n}, controller {n_ctrl}, trajectory {n_traj}; "
            "they must all be equal"
        )
    if disturbance is not None and getattr(disturbance, "n_joints", n) != n:
        raise ConfigurationError(
            f"disturbance has {disturbance.n_joints} joints but the plant has {n}"
        )
    q = np.zeros(n) if q0 is None else state_array("q0", q0, n).copy()
    v = np.zeros(n) if v0 is None else state_array("v0", v0, n).copy()
    if q.ndim != 1 or v.ndim != 1:
        raise ConfigurationError(
            "q0 and v0 must be one state of shape (n,); use batch.py for batches"
        )

    rk4 = integrator == "rk4"
    t = np.arange(N + 1) * dt
    # reference and disturbance on the step grid (euler) or the half-step grid (rk4)
    t_grid = np.arange(2 * N + 1) * (dt / 2) if rk4 else t
    Qd, Vd, Ad = sample_trajectory(trajectory, t_grid)
    D = sample_disturbance(disturbance, t_grid, n)
    n_updates = N // hold + 1
    if noise is not None:
        NQ, NV = noise.sample(n_updates, n)
    else:
        NQ = NV = None

    law = controller.stepper()
    aba = plant._aba
    fric = plant._friction
    lim = float(divergence_limit)

    # ---- preallocated log ------------------------------------------------------------
    LQ = np.empty((N + 1, n))
    LV = np.empty((N + 1, n))
    LA = np.empty((N + 1, n))
    LT = np.empty((N + 1, n))
    LKp = np.empty((N + 1, n))
    LKv = np.empty((N + 1, n))

    step = 2 if rk4 else 1  # grid index stride per step

    def partial(k_good: int) -> SimulationResult:
        return _build(
            t[:k_good],
            LQ[:k_good],
            LV[:k_good],
            LA[:k_good],
            Qd[: step * k_good : step],
            Vd[: step * k_good : step],
            Ad[: step * k_good : step],
            LT[:k_good],
            D[: step * k_good : step],
            LKp[:k_good],
            LKv[:k_good],
            run_meta,
        )

    run_meta: dict[str, Any] = {
        "controller": getattr(controller, "name", type(controller).__name__),
        "controller_settings": controller.describe() if hasattr(controller, "describe") else {},
        "plant": getattr(plant, "name", type(plant).__name__),
        "integrator": integrator,
        "control": control,
        "dt": dt,
        "control_dt": cdt,
        "t_final": t_final,
        "joint_names": list(getattr(plant, "joint_names", [f"joint{j + 1}" for j in range(n)])),
    }
    if meta:
        run_meta.update(meta)

    expected = N * (4 if rk4 and control == "continuous" else 1) * _COST_PER_CALL
    bar = None
    if not quiet and expected > _PROGRESS_SECONDS:
        from tqdm.auto import tqdm

        bar = tqdm(total=N, desc=f"simulate {run_meta['controller']}", unit="step", leave=False)

    def check(k0: int, k1: int) -> None:
        """Raise DivergenceError at the first logged row in [k0, k1) with a bad state."""
        bq, bv = np.abs(LQ[k0:k1]), np.abs(LV[k0:k1])
        if (bq < lim).all() and (bv < lim).all():
            return
        bad = ~((bq < lim) & (bv < lim))
        r, j = (int(x) for x in np.argwhere(bad)[0])
        kb = k0 + r
        which, x = ("position", LQ[kb, j]) if not bq[r, j] < lim else ("velocity", LV[kb, j])
        raise DivergenceError(
            f"simulation diverged at t={t[kb]:.6g} s: joint {j} ({run_meta['joint_names'][j]}) "
            f"{which} is {float(x)!r} (limit {lim:g}); reduce dt, lower the gains, or check "
            "the plant and controller models",
            time=float(t[kb]),
            joint=j,
            result=partial(kb),
        )

    loop = _rk4 if rk4 else _euler
    t0 = _time.perf_counter()
    try:
        with np.errstate(all="ignore"):  # a diverging run overflows; it is reported below
            loop(
                N,
                dt,
                hold,
                control == "continuous",
                q,
                v,
                Qd,
                Vd,
                Ad,
                D,
                NQ,
                NV,
                law,
                aba,
                fric,
                LQ,
                LV,
                LA,
                LT,
                LKp,
                LKv,
                bar,
                check,
            )
    except _StepFailure as failure:
        # an exception inside step k (e.g. a scheduler refusing NaN): divergence if the
        # state got bad on the way, else the original error
        check(0, failure.k + 1)
        raise (failure.__cause__ or failure) from None
    finally:
        if bar is not None:
            bar.close()
    run_meta["wall_time"] = _time.perf_counter() - t0
    return _build(
        t, LQ, LV, LA, Qd[::step], Vd[::step], Ad[::step], LT, D[::step], LKp, LKv, run_meta
    )


class _StepFailure(Exception):
    """Internal: an exception raised while computing step ``k``."""

    def __init__(self, k: int):
        super().__init__(k)
        self.k = k


def _build(t, Q, V, A, Qd, Vd, Ad, T, D, Kp, Kv, meta) -> SimulationResult:
    return SimulationResult(
        t=t,
        q=Q,
        v=V,
        a=A,
        q_d=Qd,
        v_d=Vd,
        a_d=Ad,
        e=Qd - Q,
        tau=T,
        tau_ext=D,
        Kp=Kp,
        Kv=Kv,
        meta=meta,
    )


def _euler(
    N,
    dt,
    hold,
    continuous,
    q,
    v,
    Qd,
    Vd,
    Ad,
    D,
    NQ,
    NV,
    law,
    aba,
    fric,
    LQ,
    LV,
    LA,
    LT,
    LKp,
    LKv,
    bar,
    check,
):
    """Semi-implicit Euler; the controller runs every ``hold`` steps (1 = every step).

    Row k is logged at the top of step k (the state first, so a failure inside the step
    still leaves it for the divergence check); rows are checked every ``_CHUNK`` steps.
    """
    noisy = NQ is not None
    tau = Kp = Kv = None
    c = 0
    k = 0
    try:
        for start in range(0, N + 1, _CHUNK):
            stop = min(start + _CHUNK, N + 1)
            for k in range(start, stop):
                LQ[k] = q
                LV[k] = v
                if k % hold == 0:
                    if noisy:
                        tau, Kp, Kv = law(q + NQ[c], v + NV[c], Qd[k], Vd[k], Ad[k])
                    else:
                        tau, Kp, Kv = law(q, v, Qd[k], Vd[k], Ad[k])
                    c += 1
                a = aba(q, v, tau + D[k] - fric(v))
                LA[k] = a
                LT[k] = tau
                LKp[k] = Kp
                LKv[k] = Kv
                v = v + dt * a
                q = q + dt * v
            check(start, stop)
            if bar is not None:
                bar.update(stop - start - (1 if stop == N + 1 else 0))
    except DivergenceError:
        raise
    except Exception as exc:
        raise _StepFailure(k) from exc


def _rk4(
    N,
    dt,
    hold,
    continuous,
    q,
    v,
    Qd,
    Vd,
    Ad,
    D,
    NQ,
    NV,
    law,
    aba,
    fric,
    LQ,
    LV,
    LA,
    LT,
    LKp,
    LKv,
    bar,
    check,
):
    """Classical RK4 on (q, v); grid arrays are on the half-step grid (index 2k = t_k)."""
    noisy = NQ is not None
    h2 = dt / 2
    h6 = dt / 6
    nq = nv = None
    tau = Kp = Kv = None
    c = 0
    k = 0
    try:
        for start in range(0, N + 1, _CHUNK):
            stop = min(start + _CHUNK, N + 1)
            for k in range(start, stop):
                LQ[k] = q
                LV[k] = v
                i = 2 * k
                if k % hold == 0:
                    if noisy:
                        nq, nv = NQ[c], NV[c]
                        tau, Kp, Kv = law(q + nq, v + nv, Qd[i], Vd[i], Ad[i])
                    else:
                        tau, Kp, Kv = law(q, v, Qd[i], Vd[i], Ad[i])
                    c += 1
                a1 = aba(q, v, tau + D[i] - fric(v))
                LA[k] = a1
                LT[k] = tau
                LKp[k] = Kp
                LKv[k] = Kv
                if k == N:
                    break
                # stages 2 and 3 at t + dt/2, stage 4 at t + dt
                q2 = q + h2 * v
                v2 = v + h2 * a1
                tau2 = tau
                if continuous:
                    if noisy:
                        tau2 = law(q2 + nq, v2 + nv, Qd[i + 1], Vd[i + 1], Ad[i + 1])[0]
                    else:
                        tau2 = law(q2, v2, Qd[i + 1], Vd[i + 1], Ad[i + 1])[0]
                a2 = aba(q2, v2, tau2 + D[i + 1] - fric(v2))
                q3 = q + h2 * v2
                v3 = v + h2 * a2
                tau3 = tau
                if continuous:
                    if noisy:
                        tau3 = law(q3 + nq, v3 + nv, Qd[i + 1], Vd[i + 1], Ad[i + 1])[0]
                    else:
                        tau3 = law(q3, v3, Qd[i + 1], Vd[i + 1], Ad[i + 1])[0]
                a3 = aba(q3, v3, tau3 + D[i + 1] - fric(v3))
                q4 = q + dt * v3
                v4 = v + dt * a3
                tau4 = tau
                if continuous:
                    if noisy:
                        tau4 = law(q4 + nq, v4 + nv, Qd[i + 2], Vd[i + 2], Ad[i + 2])[0]
                    else:
                        tau4 = law(q4, v4, Qd[i + 2], Vd[i + 2], Ad[i + 2])[0]
                a4 = aba(q4, v4, tau4 + D[i + 2] - fric(v4))
                q = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            check(start, stop)
            if bar is not None:
                bar.update(stop - start - (1 if stop == N + 1 else 0))
    except DivergenceError:
        raise
    except Exception as exc:
        raise _StepFailure(k) from exc
