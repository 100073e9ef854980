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

from typing import NamedTuple

import numpy as np

from .._lean import lean
from .integrators import euler_step, inside
from .measurement import _measure_into
from .stages import BAD_INPUT, OK, context_pointer, forward_dynamics

__all__ = [
    "Grid",
    "LawArgs",
    "Log",
    "Scratch",
    "SensorArgs",
    "Settings",
    "State",
    "Work",
    "advance",
    "stage_calls",
    "work",
]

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
    """The controller's stage calls and its torque limit.

    ctx (2, :data:`~.stages.LAW_CONTEXT_SIZE`), gctx (2, :data:`~.stages.GAINS_CONTEXT_SIZE`):
    the law's and the gain stage's call rows (:func:`~.stages.law_context`,
    :func:`~.stages.gains_context`) on the step's :class:`Work` (row 0) and on the RK4
    stages' (row 1); tau_limit (n,), inf for none. Built by :func:`stage_calls`.
    """

    ctx: np.ndarray
    gctx: np.ndarray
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


@lean(error_model="numpy", inline="always")
def _code(s):  # pragma: no cover - compiled
    """Return the kernel's code for a failed stage's status."""
    return LAW_ERROR if s == BAD_INPUT else STAGE_RAISED


@lean(error_model="numpy", inline="always")
def _row_into(X, i, out):  # pragma: no cover - compiled
    """Row i of a (G, n) grid into every row of out (B, n)."""
    for b in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[b, j] = X[i, j]


@lean(error_model="numpy", inline="always")
def _put(dst, row, src):  # pragma: no cover - compiled
    """dst[row] = src for dst (R, B, n), src (B, n), without a view."""
    for b in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[row, b, j] = src[b, j]


@lean(error_model="numpy", inline="always")
def _copy(dst, src):  # pragma: no cover - compiled
    """dst[:] = src, (B, n), without a view."""
    for b in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[b, j] = src[b, j]


class Work(NamedTuple):
    """One control evaluation's arrays (B, n) and their flat views (B n,).

    The reference, the measurement, the errors and the torque before the limit; g (3, B, n)
    the gains (a_cmd, Kp, Kv) and gf its flat view.
    """

    qd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    qm: np.ndarray
    vm: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    raw: np.ndarray
    ef: np.ndarray
    edf: np.ndarray
    adf: np.ndarray
    g: np.ndarray
    gf: np.ndarray


def work(g: np.ndarray) -> Work:
    """Allocate the arrays of one control evaluation, its gains held in g (3, B, n)."""
    B, n = g.shape[1], g.shape[2]
    N = B * n
    qd, vd, ad, qm, vm, e, ed, raw = (np.empty((B, n)) for _ in range(8))
    return Work(qd, vd, ad, qm, vm, e, ed, raw, e.reshape(N), ed.reshape(N), ad.reshape(N), g,
                g.reshape(3 * N))  # fmt: skip


class Scratch(NamedTuple):
    """The kernel's work arrays, allocated once per run.

    tc: the torque computed at an update with a delay (B, n); x: the plant's input (B, n);
    stage: the RK4 stages (6, B, n): qs, vs, as, sum_v, sum_a, tau_s; w, w2: the control
    evaluation of the steps and of the RK4 stages.
    """

    tc: np.ndarray
    x: np.ndarray
    stage: np.ndarray
    w: Work
    w2: Work

    @classmethod
    def of(cls, g: np.ndarray) -> Scratch:
        """Allocate the scratch of a run whose gains are held in g (3, B, n)."""
        B, n = g.shape[1], g.shape[2]
        return cls(np.empty((B, n)), np.empty((B, n)), np.empty((6, B, n)), work(g),
                   work(np.empty((3, B, n))))  # fmt: skip


def stage_calls(F: np.ndarray, I: np.ndarray, dyn: tuple, gains_F: np.ndarray,  # noqa: E741
                gains_I: np.ndarray, tau_limit: np.ndarray,
                scratch: Scratch) -> LawArgs:  # fmt: skip
    """Return the stage calls of a run on its scratch; the arrays must outlive the run."""
    from .stages import gains_context, law_context

    ctx, gctx = [], []
    for w in (scratch.w, scratch.w2):
        ctx.append(law_context(w.qm, w.vm, w.qd, w.vd, w.ad, w.g, F, I, dyn, w.raw))
        gctx.append(gains_context(w.ef, w.edf, w.adf, gains_F, gains_I, w.gf))
    return LawArgs(np.stack(ctx), np.stack(gctx), tau_limit)


@lean(error_model="numpy", inline="always")
def _control(t, w, law_fn, gains_fn, ctx, gctx, lim, tau):  # pragma: no cover
    """Gains, law and torque limit at time t for the measurement (w.qm, w.vm): tau (B, n).

    ctx, gctx: the call rows of the stages on w (the law writes w.raw).
    """
    qm, vm, qd, vd, e, ed, raw = w.qm, w.vm, w.qd, w.vd, w.e, w.ed, w.raw
    B, n = qm.shape
    for b in range(B):
        for j in range(n):
            e[b, j] = qd[b, j] - qm[b, j]
            ed[b, j] = vd[b, j] - vm[b, j]
    s = gains_fn(context_pointer(gctx.ctypes.data))
    if s != OK:
        return s
    s = law_fn(t, context_pointer(ctx.ctypes.data))
    if s != OK:
        return s
    for b in range(B):
        for j in range(n):
            x = raw[b, j]
            tau[b, j] = -lim[j] if x < -lim[j] else (lim[j] if x > lim[j] else x)
    return OK


@lean(error_model="numpy", inline="always")
def _plant(plant, q, v, tau, D, i, disturbed, x, a):  # pragma: no cover - compiled
    """Write the plants' acceleration under tau (+ D[i] when disturbed) into a; x: work."""
    if disturbed:
        one = D.shape[1] == 1
        for b in range(q.shape[0]):
            for j in range(q.shape[1]):
                x[b, j] = tau[b, j] + D[i, 0 if one else b, j]
        return forward_dynamics(plant, q, v, x, x, a)
    return forward_dynamics(plant, q, v, tau, x, a)


@lean(error_model="numpy")
def _rk4_stages(k, cfg, grid, noise, last, law_fn, gains_fn, law, plant, q, v, a, tau,
                r, w, stage, x):  # fmt: skip  # pragma: no cover - compiled
    """Stages 2-4 of classical RK4 from (q, v, a) of step k; the sums end in stage[3], [4].

    Stages 2, 3 at t + dt/2 (grid index i + 1), stage 4 at t + dt (i + 2); the sums
    v + 2 v2 + 2 v3 + v4 and a + 2 a2 + 2 a3 + a4. With continuous control the law runs at
    every stage (on the noise held since the step, and with an encoder of resolution r > 0
    the quantised position), else the step's torque is held. w: the stages' own
    :class:`Work` (the logged gains are the step's). Returns a status.
    """
    B, n = q.shape
    Nq, Nv = noise
    ctx, gctx, lim = law.ctx[1], law.gctx[1], law.tau_limit
    dt = cfg.dt
    i = 2 * k
    qs, vs, as_, sum_v, sum_a, tau_s = stage[0], stage[1], stage[2], stage[3], stage[4], stage[5]
    qm, vm = w.qm, w.vm
    _copy(vs, v)
    _copy(as_, a)
    _copy(sum_v, v)
    _copy(sum_a, a)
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
            _row_into(grid.Qd, gi, w.qd)
            _row_into(grid.Vd, gi, w.vd)
            _row_into(grid.Ad, gi, w.ad)
            st = _control(ts, w, law_fn, gains_fn, ctx, gctx, lim, tau_s)
            if st != OK:
                return st
        else:
            _copy(tau_s, tau)
        st = _plant(plant, qs, vs, tau_s, grid.D, gi, cfg.disturbed, x, as_)
        if st != OK:
            return st
        for b in range(B):
            for j in range(n):
                sum_v[b, j] = sum_v[b, j] + wt * vs[b, j]
                sum_a[b, j] = sum_a[b, j] + wt * as_[b, j]
    return OK


@lean(error_model="numpy", inline="always")
def _rk4_finish(q, v, dt, lim, sum_v, sum_a, qn, vn):  # pragma: no cover - compiled
    """Write q + dt/6 sum_v into qn, v + dt/6 sum_a into vn; tell whether all are inside lim."""
    h6 = dt / 6
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            qn[b, j] = q[b, j] + h6 * sum_v[b, j]
            vn[b, j] = v[b, j] + h6 * sum_a[b, j]
    return inside(qn, vn, lim)


@lean(error_model="numpy")
def advance(st, cfg, grid, noise, law_fn, gains_fn, law, plant, state, log, sensor, scratch):  # noqa: C901
    """Run steps from st = [k, row, noise cursor, euler first, any frozen, sensor first].

    Returns CHUNK_END (row C or step N written; the Euler step of k is still to do),
    NOT_FINITE_OR_LIMIT (qn, vn of step k failed the test; nothing applied), NEED_NOISE (the
    drawn noise (Nq, Nv) is used up; call again with more), LAW_ERROR (a stage's bad input)
    or STAGE_RAISED (a Python stage raised). ``st`` is updated in place. cfg
    :class:`Settings`, grid :class:`Grid`, law_fn / gains_fn the controller's stages with
    law :class:`LawArgs`, plant the plants' :data:`~.stages.DYN`, state :class:`State`, log
    :class:`Log`, sensor :class:`SensorArgs`, scratch :class:`Scratch`. No reference counts
    (numba's ``_nrt=False``): the kernel allocates nothing, its callees neither, except the
    stages that need to (compiled on their own).
    """  # pragma: no cover - compiled
    k, row, cur, euler_first, any_frozen = st[0], st[1], st[2], st[3], st[4]
    q, v, a, tau, g, qn, vn, frozen = state
    ctx, gctx, lim = law.ctx[0], law.gctx[0], law.tau_limit
    t, Qd, Vd, Ad, D = grid
    Nq, Nv = noise
    B, n = q.shape
    N, C, hold, rk4, disturbed, noisy = cfg.N, cfg.C, cfg.hold, cfg.rk4, cfg.disturbed, cfg.noisy
    sens = sensor.state
    s_prev, s_filter, s_tau, s_kp, s_kv, s_kp_on, s_kv_on = (
        sens[0], sens[1], sens[2], sens[3], sens[4], sens[5], sens[6],
    )  # fmt: skip
    delay = sensor.delay
    tc, x, stage, w, w2 = scratch
    law_tau = tc if delay else tau
    r_stage = sensor.r if sensor.on else -1.0  # the RK4 stages' encoder
    qm, vm = w.qm, w.vm
    g1, g2 = g[1], g[2]
    Kp, Kv = (s_kp_on, s_kv_on) if delay else (g1, g2)  # the gains logged
    stride = 2 if rk4 else 1  # RK4 samples the reference on the half-step grid
    while True:
        i = stride * k
        if euler_first == 0:
            if k % hold == 0:
                if noisy:
                    if cur >= Nq.shape[0]:
                        st[0], st[1], st[2], st[3] = k, row, cur, 0
                        return NEED_NOISE
                    for b in range(B):
                        for j in range(n):
                            qm[b, j] = q[b, j] + Nq[cur, b, j]
                            vm[b, j] = v[b, j] + Nv[cur, b, j]
                    cur += 1
                else:
                    _copy(qm, q)
                    _copy(vm, v)
                first = st[5] == 1
                if sensor.on:
                    _measure_into(qm, vm, sensor.r, sensor.difference, sensor.alpha, sensor.Ts,
                                  first, sensor.v0, s_prev, s_filter)  # fmt: skip
                st[5] = 0
                _row_into(Qd, i, w.qd)
                _row_into(Vd, i, w.vd)
                _row_into(Ad, i, w.ad)
                s = _control(t[k], w, law_fn, gains_fn, ctx, gctx, lim, law_tau)
                if s != OK:
                    st[0], st[1], st[2], st[3] = k, row, cur, 0
                    return _code(s)
                if delay:  # SensorState.apply: the previous update's torque and gains
                    if first:
                        _copy(s_tau, tc)
                        _copy(s_kp, g1)
                        _copy(s_kv, g2)
                    _copy(tau, s_tau)
                    _copy(s_kp_on, s_kp)
                    _copy(s_kv_on, s_kv)
                    _copy(s_tau, tc)
                    _copy(s_kp, g1)
                    _copy(s_kv, g2)
            s = _plant(plant, q, v, tau, D, i, disturbed, x, a)
            if s != OK:
                st[0], st[1], st[2], st[3] = k, row, cur, 0
                return _code(s)
            _put(log.q, row, q)
            _put(log.v, row, v)
            _put(log.a, row, a)
            _put(log.tau, row, tau)
            _put(log.Kp, row, Kp)
            _put(log.Kv, row, Kv)
            if row == C or k == N:
                st[0], st[1], st[2], st[3] = k, row, cur, 1
                return CHUNK_END
        euler_first = 0
        if rk4:
            last = cur - 1  # the noise of the last control update, held over the stages
            s = _rk4_stages(k, cfg, grid, noise, last, law_fn, gains_fn, law, plant, q, v, a,
                            tau, r_stage, w2, stage, x)  # fmt: skip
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
        _copy(q, qn)
        _copy(v, vn)
        k += 1
        row += 1
