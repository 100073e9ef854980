r"""The one loop body: every simulation step, for every law, in one compiled call per chunk.

Per step k (time :math:`t_k`, B plants in lock step):

1. at a control update (every ``hold`` steps): the measurement :math:`q + n_q, v + n_v`
   (through the sensor, if any: encoder, velocity estimate, filter), the controller's
   stages (:mod:`~puma_fuzzy.sim.stages`: gains, then law), the torque limit, and with a
   sensor's delay the previous update's torque and gains;
2. the plant: :math:`\ddot q = \mathrm{ABA}(q, \dot q, \tau + \tau_{ext} - F(\dot q))`
   (:func:`~puma_fuzzy.sim.stages.forward_dynamics`);
3. the log row (q, v, a, tau, Kp, Kv), then semi-implicit Euler or the three further
   classical RK4 stages (with continuous control the law runs at each stage on the noise
   held since the step), the divergence test, and the freezing of diverged plants.

:func:`advance` returns to its driver (:func:`~puma_fuzzy.sim.core.run_loop`) at every chunk
boundary (metrics, log copy, progress and Ctrl-C stay there), when the divergence test
fails (the driver decides: raise or freeze), when it has used the noise drawn for it, and
when a stage fails. The kernel knows no law, scheduler or robot: they come in as stages.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit

from .integrators import euler_step, inside
from .measurement import _measure
from .stages import BAD_INPUT, OK, forward_dynamics

__all__ = ["Grid", "LawArgs", "Log", "SensorArgs", "Settings", "State", "advance"]

CHUNK_END, NOT_FINITE_OR_LIMIT, NEED_NOISE, LAW_ERROR, STAGE_RAISED = 0, 1, 2, 3, 4


class Settings(NamedTuple):
    """N steps, C rows per chunk, control every ``hold`` steps, dt (s), divergence limit."""

    N: int
    C: int
    hold: int
    dt: float
    limit: float
    rk4: bool
    continuous: bool
    disturbed: bool
    noisy: bool


class Grid(NamedTuple):
    """The step grid t (N + 1,) and, on the sampling grid, Qd, Vd, Ad (G, n), D (G, 1|B, n)."""

    t: np.ndarray
    Qd: np.ndarray
    Vd: np.ndarray
    Ad: np.ndarray
    D: np.ndarray


class LawArgs(NamedTuple):
    """The stages' parameters, the controller's model and the torque limit.

    Parameters of :class:`~puma_fuzzy.sim.stages.LawStage`, the model as
    :data:`~puma_fuzzy.sim.stages.DYN`, the limit (n,) N m, inf for none.
    """

    F: np.ndarray
    I: np.ndarray  # noqa: E741
    dyn: tuple
    gains_F: np.ndarray
    gains_I: np.ndarray
    tau_limit: np.ndarray


class State(NamedTuple):
    """The plants' state (B, n), kept between calls; g (3, B, n): a_cmd, Kp, Kv held."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    g: np.ndarray
    qn: np.ndarray
    vn: np.ndarray
    frozen: np.ndarray


class Log(NamedTuple):
    """The chunk's rows (C + 1, B, n) of each signal."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    Kp: np.ndarray
    Kv: np.ndarray


class SensorArgs(NamedTuple):
    """A sensor (:class:`~.measurement.SensorState`) or none (``on`` False).

    Encoder resolution r (> 0, else none), velocity by difference (first sample v0) or the
    sensor's, filter alpha (>= 0, else none), period Ts, one-period delay. state (7, B, n),
    kept between calls: previous measured position, filter, pending torque, Kp, Kv, and the
    applied Kp, Kv.
    """

    on: bool
    r: float
    difference: bool
    alpha: float
    Ts: float
    delay: bool
    v0: np.ndarray
    state: np.ndarray


@njit(cache=True)
def _code(s):  # pragma: no cover - compiled
    """Return the kernel's code for a failed stage's status."""
    return LAW_ERROR if s == BAD_INPUT else STAGE_RAISED


@njit(cache=True)
def _rows_into(X, i, out):  # pragma: no cover - compiled
    """Row i of a (G, n) grid into every row of out (B, n)."""
    for b in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[b, j] = X[i, j]


@njit(cache=True)
def _control(t, qm, vm, ref, law_fn, gains_fn, law, g, work, tau):  # pragma: no cover
    """Gains, law and torque limit at time t for the measurement (qm, vm): tau (B, n).

    ref (3, B, n): q_d, v_d, a_d; g (3, B, n): the gain stage's output; work (3, B, n).
    """
    B, n = qm.shape
    e, ed, raw = work[0], work[1], work[2]
    qd, vd, ad = ref[0], ref[1], ref[2]
    for b in range(B):
        for j in range(n):
            e[b, j] = qd[b, j] - qm[b, j]
            ed[b, j] = vd[b, j] - vm[b, j]
    s = gains_fn(e, ed, ad, law.gains_F, law.gains_I, g)
    if s != OK:
        return s
    s = law_fn(t, qm, vm, qd, vd, ad, g, law.F, law.I, law.dyn, raw)
    if s != OK:
        return s
    lim = law.tau_limit
    for b in range(B):
        for j in range(n):
            x = raw[b, j]
            tau[b, j] = -lim[j] if x < -lim[j] else (lim[j] if x > lim[j] else x)
    return OK


@njit(cache=True)
def _plant(plant, q, v, tau, D, i, disturbed, x, a):  # pragma: no cover - compiled
    """Write a, the plants' acceleration under tau (+ D[i] when disturbed); x: work (B, n)."""
    if disturbed:
        one = D.shape[1] == 1
        for b in range(q.shape[0]):
            for j in range(q.shape[1]):
                x[b, j] = tau[b, j] + D[i, 0 if one else b, j]
        return forward_dynamics(plant, q, v, x, x, a)
    return forward_dynamics(plant, q, v, tau, x, a)


@njit(cache=True)
def _rk4_stages(k, cfg, grid, noise, last, law_fn, gains_fn, law, plant, q, v, a, tau,
                r, g, ref, work, stage, x):  # fmt: skip  # pragma: no cover - compiled
    """Stages 2-4 of classical RK4 from (q, v, a) of step k; the sums end in stage[3], [4].

    Stages 2, 3 at t + dt/2 (grid index i + 1), stage 4 at t + dt (i + 2); the sums
    v + 2 v2 + 2 v3 + v4 and a + 2 a2 + 2 a3 + a4. With continuous control the law runs at
    every stage (on the noise held since the step, and with an encoder of resolution r > 0
    the quantised position), else the step's torque is held. Returns a status.
    """
    B, n = q.shape
    Nq, Nv = noise
    dt = cfg.dt
    i = 2 * k
    qs, vs, as_, sum_v, sum_a, tau_s, qm, vm = (
        stage[0], stage[1], stage[2], stage[3], stage[4], stage[5], stage[6], stage[7],
    )  # fmt: skip
    vs[:] = v
    as_[:] = a
    sum_v[:] = v
    sum_a[:] = a
    h2 = dt / 2
    for s in range(3):
        h = dt if s == 2 else h2
        gi = i + 2 if s == 2 else i + 1
        ts = grid.t[k + 1] if s == 2 else grid.t[k] + h2
        wt = 1.0 if s == 2 else 2.0
        for b in range(B):
            for j in range(n):
                qs[b, j] = q[b, j] + h * vs[b, j]
                vs[b, j] = v[b, j] + h * as_[b, j]
        if cfg.continuous:
            for b in range(B):
                for j in range(n):
                    y = qs[b, j] + Nq[last, b, j] if cfg.noisy else qs[b, j]
                    qm[b, j] = r * np.floor(y / r) if r > 0.0 else y
                    vm[b, j] = vs[b, j] + Nv[last, b, j] if cfg.noisy else vs[b, j]
            _rows_into(grid.Qd, gi, ref[0])
            _rows_into(grid.Vd, gi, ref[1])
            _rows_into(grid.Ad, gi, ref[2])
            st = _control(ts, qm, vm, ref, law_fn, gains_fn, law, g, work, tau_s)
            if st != OK:
                return st
        else:
            tau_s[:] = tau
        st = _plant(plant, qs, vs, tau_s, grid.D, gi, cfg.disturbed, x, as_)
        if st != OK:
            return st
        for b in range(B):
            for j in range(n):
                sum_v[b, j] = sum_v[b, j] + wt * vs[b, j]
                sum_a[b, j] = sum_a[b, j] + wt * as_[b, j]
    return OK


@njit(cache=True)
def _rk4_finish(q, v, dt, lim, sum_v, sum_a, qn, vn):  # pragma: no cover - compiled
    """Write q + dt/6 sum_v into qn, v + dt/6 sum_a into vn; tell whether all are inside lim."""
    h6 = dt / 6
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            qn[b, j] = q[b, j] + h6 * sum_v[b, j]
            vn[b, j] = v[b, j] + h6 * sum_a[b, j]
    return inside(qn, vn, lim)


@njit(cache=True)
def advance(st, cfg, grid, noise, law_fn, gains_fn, law, plant, state, log, sensor):  # noqa: C901
    """Run steps from st = [k, row, noise cursor, euler first, any frozen, sensor first].

    Returns CHUNK_END (row C or step N written; the Euler step of k is still to do),
    NOT_FINITE_OR_LIMIT (qn, vn of step k failed the test; nothing applied), NEED_NOISE (the
    drawn noise (Nq, Nv) is used up; call again with more), LAW_ERROR (a stage's bad input)
    or STAGE_RAISED (a Python stage raised). ``st`` is updated in place. cfg
    :class:`Settings`, grid :class:`Grid`, law_fn / gains_fn the controller's stages with
    law :class:`LawArgs`, plant the plants' :data:`~.stages.DYN`, state :class:`State`, log
    :class:`Log`, sensor :class:`SensorArgs`.
    """  # pragma: no cover - compiled
    k, row, cur, euler_first, any_frozen = st[0], st[1], st[2], st[3], st[4]
    q, v, a, tau, g, qn, vn, frozen = state
    Nq, Nv = noise
    B, n = q.shape
    sens = sensor.state
    tc = np.empty((B, n))  # with a delay, the torque computed at this update
    law_tau = tc if sensor.delay else tau
    r_stage = sensor.r if sensor.on else -1.0  # the RK4 stages' encoder
    ref = np.empty((3, B, n))  # q_d, v_d, a_d of the step, one row per plant
    meas = np.empty((2, B, n))  # the measured q, v
    work = np.empty((3, B, n))  # e, e', the torque before the limit
    x = np.empty((B, n))
    Kp, Kv = (sens[5], sens[6]) if sensor.delay else (g[1], g[2])  # the gains logged
    stride = 2 if cfg.rk4 else 1  # RK4 samples the reference on the half-step grid
    # RK4 stages: their own work arrays (the logged torque and gains are the step's)
    g2 = np.empty((3, B, n))
    ref2 = np.empty((3, B, n))
    work2 = np.empty((3, B, n))
    stage = np.empty((8, B, n))  # qs, vs, as, sum_v, sum_a, tau_s, measured qs, vs
    while True:
        i = stride * k
        if euler_first == 0:
            if k % cfg.hold == 0:
                if cfg.noisy:
                    if cur >= Nq.shape[0]:
                        st[0], st[1], st[2], st[3] = k, row, cur, 0
                        return NEED_NOISE
                    for b in range(B):
                        for j in range(n):
                            meas[0, b, j] = q[b, j] + Nq[cur, b, j]
                            meas[1, b, j] = v[b, j] + Nv[cur, b, j]
                    cur += 1
                else:
                    meas[0] = q
                    meas[1] = v
                first = st[5] == 1
                if sensor.on:
                    qm, vm = _measure(meas[0], meas[1], sensor.r, sensor.difference,
                                      sensor.alpha, sensor.Ts, first, sensor.v0, sens[0],
                                      sens[1])  # fmt: skip
                    meas[0] = qm
                    meas[1] = vm
                st[5] = 0
                _rows_into(grid.Qd, i, ref[0])
                _rows_into(grid.Vd, i, ref[1])
                _rows_into(grid.Ad, i, ref[2])
                s = _control(grid.t[k], meas[0], meas[1], ref, law_fn, gains_fn, law, g,
                             work, law_tau)  # fmt: skip
                if s != OK:
                    st[0], st[1], st[2], st[3] = k, row, cur, 0
                    return _code(s)
                if sensor.delay:  # SensorState.apply: the previous update's torque and gains
                    if first:
                        sens[2] = tc
                        sens[3] = g[1]
                        sens[4] = g[2]
                    tau[:] = sens[2]
                    sens[5] = sens[3]
                    sens[6] = sens[4]
                    sens[2] = tc
                    sens[3] = g[1]
                    sens[4] = g[2]
            s = _plant(plant, q, v, tau, grid.D, i, cfg.disturbed, x, a)
            if s != OK:
                st[0], st[1], st[2], st[3] = k, row, cur, 0
                return _code(s)
            log.q[row] = q
            log.v[row] = v
            log.a[row] = a
            log.tau[row] = tau
            log.Kp[row] = Kp
            log.Kv[row] = Kv
            if row == cfg.C or k == cfg.N:
                st[0], st[1], st[2], st[3] = k, row, cur, 1
                return CHUNK_END
        euler_first = 0
        if cfg.rk4:
            last = cur - 1  # the noise of the last control update, held over the stages
            s = _rk4_stages(k, cfg, grid, noise, last, law_fn, gains_fn, law, plant, q, v, a,
                            tau, r_stage, g2, ref2, work2, stage, x)  # fmt: skip
            if s != OK:
                st[0], st[1], st[2], st[3] = k, row, cur, 1
                return _code(s)
            ok = _rk4_finish(q, v, cfg.dt, cfg.limit, stage[3], stage[4], qn, vn)
        else:
            ok = euler_step(q, v, a, cfg.dt, cfg.limit, qn, vn)
        if not ok:
            st[0], st[1], st[2], st[3] = k, row, cur, 0
            return NOT_FINITE_OR_LIMIT
        if any_frozen:
            for b in range(B):
                if frozen[b]:
                    for j in range(n):
                        qn[b, j] = q[b, j]
                        vn[b, j] = 0.0
        q[:] = qn
        v[:] = vn
        k += 1
        row += 1


def stage_functions(stage: Any) -> tuple[Any, Any]:
    """Return a LawStage's law and gain functions as first-class functions for :func:`advance`."""
    from .stages import GAINS_SIGNATURE, LAW_SIGNATURE, Stage

    return Stage(stage.law, LAW_SIGNATURE), Stage(stage.gains, GAINS_SIGNATURE)
