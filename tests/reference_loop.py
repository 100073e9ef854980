r"""A reference closed loop for the tests: the simulator's documented semantics, written plainly.

This is the oracle of ``tests/test_loop_oracle.py``: a loop over steps written for reading,
not speed, from the docstrings of ``puma_fuzzy/sim/core.py``, ``sim/measurement.py`` and
``sim/disturbances.py``. It shares no code with the simulator: the plants are Pinocchio
models stepped with ``pin.aba`` one row at a time, friction is the documented
:math:`F(\dot q) = F_v \dot q + F_c\,\mathrm{sign}(\dot q)`, the noise is drawn from fresh
generators seeded as documented, and the sensor is written out here.

Plant b under torque tau and disturbance d:

.. math::
    \ddot q_b = \mathrm{ABA}_b(q_b, \dot q_b, \tau_b + d_b(t) - F_b(\dot q_b))

Step k (dt, N steps, t_k = k dt):

1. Control update when k is a multiple of ``hold`` (every step for continuous control):
   draw the noise (dq, dv) of this update, measure (q + dq, v + dv) through the sensor,
   call the law at t_k with the reference at t_k, read its gains; with a delay, apply
   the previous update's (tau, Kp, Kv) and keep this one's. Otherwise hold the last ones.
2. Log row k: q_k, v_k, a_k (the acceleration under the torque applied at q_k), tau, Kp, Kv.
3. Integrate: semi-implicit Euler, or classical RK4 whose stages at t_k + dt/2 and t_k + dt
   use the reference and disturbance there (the half-step grid); with continuous control
   each stage calls the law again on its own state plus the update's noise (an encoder
   quantises the position; nothing else of the sensor runs), otherwise the torque is held.

The law is any object with ``command(t, q, v, q_d, v_d, a_d) -> tau`` and
``logged_gains() -> (Kp, Kv) or None`` on (B, n) arrays: a puma_fuzzy controller bound to
:class:`PinRows` (:func:`bound`), so that the oracle checks the loop, or
:class:`FixedGainCTC`, which also checks the computed-torque law.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

__all__ = ["SIGNALS", "FixedGainCTC", "PinRows", "bound", "noise_of", "reference_run"]

SIGNALS = ("q", "v", "a", "tau", "Kp", "Kv")


class PinRows:
    """B robots, row b its own Pinocchio model and data: the ``Dynamics`` a controller uses.

    ``inverse_dynamics`` is ``pin.rnea`` per row plus F(v); ``gravity`` is RNEA at rest;
    ``forward_dynamics`` is ``pin.aba`` under tau - F(v).
    """

    def __init__(self, robots):
        self.robots = list(robots)
        for r in self.robots:
            if r.friction_model != "sign" or r.nq != r.nv:
                raise ValueError(f"the oracle takes sign friction and nq = nv; got {r!r}")
        self.data = [r.model.createData() for r in self.robots]
        self.n_joints = int(self.robots[0].nv)
        self.n_rows = len(self.robots)

    def friction(self, v):
        """F(v) = Fv v + Fc sign(v) (N m), row by row."""
        return np.array(
            [
                r.viscous_friction * v[b] + r.coulomb_friction * np.sign(v[b])
                for b, r in enumerate(self.robots)
            ]
        )

    def inverse_dynamics(self, q, v, a, friction=True):
        """M(q) a + C(q, v) v + G(q) (+ F(v)), N m."""
        tau = np.array(
            [
                pin.rnea(r.model, d, q[b], v[b], a[b])
                for b, (r, d) in enumerate(zip(self.robots, self.data, strict=True))
            ]
        )
        return tau + self.friction(v) if friction else tau

    def gravity(self, q):
        """G(q), N m."""
        z = np.zeros_like(q)
        return self.inverse_dynamics(q, z, z, friction=False)

    def forward_dynamics(self, q, v, tau):
        """M(q)^-1 (tau - C v - G - F(v)), rad/s^2."""
        f = self.friction(v)
        return np.array(
            [
                pin.aba(r.model, d, q[b], v[b], tau[b] - f[b])
                for b, (r, d) in enumerate(zip(self.robots, self.data, strict=True))
            ]
        )

    def rows(self, lo, hi):
        """Rows lo..hi-1."""
        return PinRows(self.robots[lo:hi])


def bound(controller, robots):
    """The controller bound to :class:`PinRows` of its model of each row (``robots``, B)."""
    return controller.bind(PinRows(robots))


class FixedGainCTC:
    r"""The fixed-gain computed-torque law, written with ``pin.rnea`` (the paper's eq. 2, 4).

    .. math::
        \tau = \hat M(q)(\ddot q_d + K_v (\dot q_d - \dot q) + K_p (q_d - q)) + \hat C \dot q
        + \hat G [+ \hat F(\dot q)], \quad \text{clipped to } [-\tau_{max}, \tau_{max}]

    ``Kp``, ``Kv``: (n,) or (B, n); ``robots``: the controller's model of each row.
    """

    def __init__(self, robots, Kp, Kv, friction_compensation=True, torque_limit=None):
        self.model = PinRows(robots)
        shape = (self.model.n_rows, self.model.n_joints)
        self.Kp = np.broadcast_to(np.asarray(Kp, dtype=float), shape)
        self.Kv = np.broadcast_to(np.asarray(Kv, dtype=float), shape)
        self.friction_compensation = friction_compensation
        self.torque_limit = torque_limit

    def command(self, t, q, v, q_d, v_d, a_d):
        """The torque (B, n), N m."""
        a = a_d + self.Kv * (v_d - v) + self.Kp * (q_d - q)
        tau = self.model.inverse_dynamics(q, v, a, friction=self.friction_compensation)
        if self.torque_limit is not None:
            lim = np.asarray(self.torque_limit, dtype=float)
            tau = np.clip(tau, -lim, lim)
        return tau

    def logged_gains(self):
        """The fixed gains."""
        return self.Kp, self.Kv


def noise_of(noise, plant=None):
    """(generator, std_q, std_v) of a MeasurementNoise's stream, as its docstring defines it.

    ``plant=None``: the seed's own stream, ``default_rng(seed)`` (``simulate``, or one noise
    per plant in a batch); ``plant=i``: plant i of a batch sharing the noise,
    ``default_rng(SeedSequence(seed, spawn_key=(i,)))``.
    """
    seed = noise.seed if plant is None else np.random.SeedSequence(noise.seed, spawn_key=(plant,))
    return np.random.default_rng(seed), noise.std_q, noise.std_v


class _Sensor:
    """Encoder, velocity source, filter and delay of a pf.Sensor (its fields), for B rows."""

    def __init__(self, sensor, v0, period):
        c = sensor.counts_per_rev
        self.r = None if c is None else 2.0 * math.pi / c
        self.difference = sensor.velocity == "difference"
        fc = sensor.velocity_cutoff
        self.alpha = None if fc is None else 1.0 - math.exp(-2.0 * math.pi * fc * period)
        self.delay = sensor.delay
        self.v0 = v0
        self.period = period
        self.first = True
        self.q_prev = self.v_f = self.pending = None

    def quantise(self, q):
        return q if self.r is None else self.r * np.floor(q / self.r)

    def measure(self, q, v):
        """(q_m, v_m) of the noisy state at a control update."""
        qm = self.quantise(q)
        if self.difference:
            vm = self.v0 if self.first else (qm - self.q_prev) / self.period
        else:
            vm = v
        if self.alpha is not None and not self.first:
            vm = self.v_f + self.alpha * (vm - self.v_f)
        self.first = False
        self.q_prev, self.v_f = qm, vm
        return qm, vm

    def apply(self, tau, Kp, Kv):
        """What is applied at this update: this command, or the previous one with a delay."""
        if not self.delay:
            return tau, Kp, Kv
        now = (tau.copy(), np.array(Kp), np.array(Kv))
        out = now if self.pending is None else self.pending
        self.pending = now
        return out


def reference_run(
    plants,
    law,
    trajectory,
    t_final,
    dt,
    *,
    integrator="euler",
    hold=None,
    q0=None,
    v0=None,
    disturbance=None,
    noise=None,
    sensor=None,
):
    """Run the documented loop; return the log {signal: (N + 1, B, n)} and ``"tau_ext"``.

    Args:
        plants: B Robots (sign friction, nq = nv), each its own model.
        law: ``command(t, q, v, q_d, v_d, a_d)`` and ``logged_gains()`` on (B, n) arrays.
        trajectory: ``trajectory(t) -> (q_d, v_d, a_d)`` for t of shape (T,), rad.
        t_final, dt: duration and step, s.
        integrator: ``"euler"`` or ``"rk4"``.
        hold: control period in steps (zero-order hold), or None for continuous control.
        q0, v0: (B, n) initial state (default 0).
        disturbance: None, one ``d(t)`` for every plant, or a list of B.
        noise: None or B tuples (generator, std_q, std_v) (:func:`noise_of`).
        sensor: a ``pf.Sensor`` (its noise given as ``noise``) or None.

    """
    B, n = len(plants), int(plants[0].nv)
    plant = PinRows(plants)
    N = round(t_final / dt)
    rk4 = integrator == "rk4"
    continuous = hold is None
    hold = 1 if continuous else hold
    q = np.zeros((B, n)) if q0 is None else np.array(q0, dtype=float).reshape(B, n)
    v = np.zeros((B, n)) if v0 is None else np.array(v0, dtype=float).reshape(B, n)
    t = np.arange(N + 1) * dt
    # reference and disturbance on the sampling grid: t_k, and for RK4 also t_k + dt/2
    stride = 2 if rk4 else 1
    grid = np.arange(stride * N + 1) * (dt / stride)
    Qd, Vd, Ad = (np.asarray(x, dtype=float) for x in trajectory(grid))
    if disturbance is None:
        D = np.zeros((grid.size, B, n))
    elif isinstance(disturbance, list):
        D = np.stack([np.asarray(d(grid), dtype=float) for d in disturbance], axis=1)
    else:
        D = np.repeat(np.asarray(disturbance(grid), dtype=float)[:, None, :], B, axis=1)
    sens = None if sensor is None else _Sensor(sensor, v.copy(), hold * dt)

    def reference(g):
        return tuple(np.repeat(x[g][None, :], B, axis=0) for x in (Qd, Vd, Ad))

    def draw():
        """(dq, dv) of the next control update: one standard_normal((2, n)) per plant."""
        dq, dv = np.zeros((B, n)), np.zeros((B, n))
        for b, (gen, std_q, std_v) in enumerate(noise):
            z = gen.standard_normal((2, n))
            dq[b], dv[b] = z[0] * std_q, z[1] * std_v
        return dq, dv

    def stage(ts, g, qs, vs, tau, dq, dv):
        """An RK4 stage's acceleration: the held torque, or (continuous) the law at the stage."""
        if continuous:
            qm = qs + dq if sens is None else sens.quantise(qs + dq)
            tau = law.command(ts, qm, vs + dv, *reference(g))
        return plant.forward_dynamics(qs, vs, tau + D[g])

    log = {s: np.empty((N + 1, B, n)) for s in SIGNALS}
    dq = dv = np.zeros((B, n))
    for k in range(N + 1):
        i = stride * k
        if k % hold == 0:
            if noise is not None:
                dq, dv = draw()
            qm, vm = q + dq, v + dv
            if sens is not None:
                qm, vm = sens.measure(qm, vm)
            tau = law.command(t[k], qm, vm, *reference(i))
            gains = law.logged_gains()
            Kp, Kv = (np.full((B, n), np.nan),) * 2 if gains is None else gains
            if sens is not None:
                tau, Kp, Kv = sens.apply(tau, Kp, Kv)
            tau = np.array(tau)
            Kp, Kv = np.broadcast_to(Kp, (B, n)).copy(), np.broadcast_to(Kv, (B, n)).copy()
        a = plant.forward_dynamics(q, v, tau + D[i])
        for name, x in zip(SIGNALS, (q, v, a, tau, Kp, Kv), strict=True):
            log[name][k] = x
        if k == N:
            break
        if rk4:
            h = dt / 2
            v1, a1 = v, a
            v2 = v + h * a1
            a2 = stage(t[k] + h, i + 1, q + h * v1, v2, tau, dq, dv)
            v3 = v + h * a2
            a3 = stage(t[k] + h, i + 1, q + h * v2, v3, tau, dq, dv)
            v4 = v + dt * a3
            a4 = stage(t[k + 1], i + 2, q + dt * v3, v4, tau, dq, dv)
            q = q + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
            v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        else:
            v = v + dt * a
            q = q + dt * v
    log["tau_ext"] = D[::stride]
    log["t"] = t
    return log
