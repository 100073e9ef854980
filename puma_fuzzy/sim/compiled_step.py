r"""The compiled step: the core's loop body as one compiled call per chunk of steps.

The Python loop of :mod:`~puma_fuzzy.sim.core` makes about ten Python-level calls a step
(controller, scheduler kernel, ``pin.rnea``, friction, ``pin.aba``, log copies, the Euler
kernel), about 1 us each. This module runs the same step in one numba kernel, with
Pinocchio's RNEA and ABA called through its C++ API (:mod:`~puma_fuzzy.model.native`):

1. at a control update (every ``hold`` steps), the measurement ``q + dq, v + dv`` (through
   the sensor, if any) and the
   controller's compiled law (:class:`~puma_fuzzy.contracts.CompiledLaw`): the same numba
   kernels the Python controllers call (``command_with`` for the fuzzy gains and
   ``a_cmd``, ``pd_command_into`` for fixed gains), then RNEA on the controller's model and its
   friction, then the torque limit;
2. the plant: :math:`\ddot q = \mathrm{ABA}(q, \dot q, \tau + \tau_{ext} - F(\dot q))`;
3. the log row, then semi-implicit Euler (``euler_step``, the Python loop's kernel) or the
   three further RK4 stages (the Python loop's operations, in its order), and the divergence
   test.

It returns to Python at every chunk boundary (the metrics, the log copy, the progress bar and
Ctrl-C stay in :func:`~puma_fuzzy.sim.core.run_loop`), when the divergence test fails (the
Python loop decides: raise or freeze), and when it has used the noise drawn for it. The
numbers are those of the Python loop to rounding (bitwise for one plant; tested).

A sensor (:class:`~puma_fuzzy.sim.measurement.SensorState`) runs in the kernel at each control
update (noise, encoder, velocity estimate, filter: the Python loop's ``_measure``; then the
one-period delay of the torque and gains), its state in arrays the caller keeps between
chunks. It applies for controllers that give a compiled law and models the native library can
hold; :func:`plan` says why it does not apply otherwise, and the Python loop runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ..contracts import LAW_CTC
from ..control.controllers import pd_command_into
from ..control.scheduler_kernels import (
    block_args,
    block_end,
    blocks_accel,
    command_parts,
    command_with,
    n_blocks,
    pack_blocks,
)
from ..model import native
from ..model.friction import sign_friction_into
from .integrators import euler_step, inside
from .measurement import _measure

__all__ = ["CompiledPlan", "advance", "plan"]

CHUNK_END, NOT_FINITE_OR_LIMIT, NEED_NOISE, LAW_ERROR = 0, 1, 2, 3
ENGINES = ("auto", "python", "compiled")


@dataclass(eq=False)
class CompiledPlan:
    """What the kernel needs besides the loop's own arrays (built in the running process)."""

    kind: int
    scheduled: int  # 0 fixed gains, 1 the fused fuzzy kernel, 2 the scheduler's blocks
    fuzzy: tuple  # command_parts of the scheduler (placeholders of the same types when
    # fixed), then the packed blocks (F, I) of block_args (placeholders unless blocks)
    Kp: np.ndarray  # (R, n) fixed gains
    Kv: np.ndarray
    friction_compensation: bool
    tau_lim: np.ndarray  # (n,), inf for no limit
    ctrl: Any  # NativeRows of the controller's model
    plant: Any  # NativeRows of the plants
    fns: np.ndarray  # (2,) int64: the controller model's rnea, the plants' aba addresses


def plan(loop: Any, engine: str) -> CompiledPlan | str:
    """Return the compiled step for ``loop``, or the reason it does not apply (a string)."""
    if engine == "python":
        return "engine='python'"
    if native.disabled():
        return native.status()
    law = loop.controller.compiled_law()
    if law is None:
        return f"{type(loop.controller).__name__} gives no compiled law (the Python loop runs it)"
    ctrl_rows = loop.controller.model.native_rows()
    if isinstance(ctrl_rows, str):
        return f"controller model: {ctrl_rows}"
    plant_rows = loop.plant.native_rows()
    if isinstance(plant_rows, str):
        return f"plant: {plant_rows}"
    B, n = (int(x) for x in loop.q0.shape)
    lim = np.full(n, np.inf) if law.tau_limit is None else np.asarray(law.tau_limit, float)
    parts = _placeholder_parts() if law.fuzzy is None else command_parts(*law.fuzzy)
    blocks: tuple = _placeholder_blocks()
    if law.fuzzy is None and law.blocks is not None:
        packed = pack_blocks(law.blocks, B, n)
        if isinstance(packed, str):
            return f"{type(loop.controller).__name__}: {packed}"
        blocks = packed
    scheduled = 1 if law.fuzzy is not None else (2 if law.blocks is not None else 0)
    return CompiledPlan(
        kind=law.kind,
        scheduled=scheduled,
        fuzzy=(*parts, *blocks),
        Kp=np.ascontiguousarray(np.asarray(law.Kp, float).reshape(-1, n)),
        Kv=np.ascontiguousarray(np.asarray(law.Kv, float).reshape(-1, n)),
        friction_compensation=law.friction_compensation,
        tau_lim=np.ascontiguousarray(lim),
        ctrl=ctrl_rows,
        plant=plant_rows,
        fns=np.array([ctrl_rows.rnea_fn, plant_rows.aba_fn], dtype=np.int64),
    )


def _placeholder_blocks() -> tuple:
    """Read-only arrays of the types of :func:`pack_blocks` (no blocks)."""
    f, i = np.zeros(1), np.zeros(1, np.int64)
    f.setflags(write=False)
    i.setflags(write=False)
    return f, i


def _placeholder_parts() -> tuple:
    """Arrays of the types of :func:`command_parts` for a law without a scheduler."""
    f, i = np.zeros(1), np.zeros(1, np.int64)
    scratch = (f, f, f, f, f)
    return f, i, f, i, f, 0, scratch, scratch


@njit(cache=True)
def _native_rows(fn, handles, q, v, x, out, aba, world):  # pragma: no cover - compiled
    """Row b of out (B, n) = RNEA(q, v, x) or, with aba, ABA(q, v, x) on model handles[b].

    handles of one entry serve every row; fn is the library function's address.
    """
    B, n = q.shape
    one = handles.shape[0] == 1
    step = n * 8
    for b in range(B):
        h = handles[0] if one else handles[b]
        off = b * step
        qp, vp, xp, op = (
            q.ctypes.data + off, v.ctypes.data + off, x.ctypes.data + off,
            out.ctypes.data + off,
        )  # fmt: skip
        if aba:
            native.call_aba(fn, h, qp, vp, xp, op, world)
        else:
            native.call_rnea(fn, h, qp, vp, xp, op)


@njit(cache=True)
def _rows_into(X, i, out):  # pragma: no cover - compiled
    """Row i of a (G, n) grid into every row of out (B, n)."""
    for b in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[b, j] = X[i, j]


@njit(cache=True)
def _law(kind, scheduled, fz, fl, Kp_fix, Kv_fix, fcomp, tau_lim, fns, c_handles, c_fv, c_fc,
         qm, vm, qd, vd, ad, tau, w):  # fmt: skip
    """Write the controller's torque into tau and its gains into w[1], w[2] ((B, n)); status.

    w: work arrays (7, B, n): a_cmd, Kp, Kv (the fused fuzzy kernel's output, in this
    order), e, e', the torque before the limit, zeros; fl: flat views (e, e', a_d, w[:3]).
    """
    B, n = qm.shape
    rp = Kp_fix.shape[0] == 1
    rv = Kv_fix.shape[0] == 1
    a_cmd, Kp, Kv, e, ed, t, z = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    if kind == LAW_CTC:
        if scheduled:
            for b in range(B):
                for j in range(n):
                    e[b, j] = qd[b, j] - qm[b, j]
                    ed[b, j] = vd[b, j] - vm[b, j]
            sF, sI = fz[8], fz[9]
            blocks = scheduled == 2  # the scheduler's blocks (scheduler_kernels.block_args)
            for blk in range(n_blocks(sI) if blocks else 1):
                if blocks:
                    fuzzy, Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo = block_args(
                        sF, sI, blk, fl[0], fl[1], fl[2], fl[3]
                    )
                else:
                    Fp, Ip, Fv, Iv, P, nj, sp, sv = (
                        fz[0],
                        fz[1],
                        fz[2],
                        fz[3],
                        fz[4],
                        fz[5],
                        fz[6],
                        fz[7],
                    )
                    fuzzy, xe, xd, xa, xo = True, fl[0], fl[1], fl[2], fl[3]
                # one call site of the fused kernel for every block: compiled once
                if fuzzy:
                    if command_with(Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo) >= 0:
                        return LAW_ERROR
                    if blocks:
                        block_end(sF, sI, blk, xo, fl[3])
            if blocks:
                blocks_accel(fl[0], fl[1], fl[2], fl[3])
        else:
            pd_command_into(qm, vm, qd, vd, ad, Kp_fix, Kv_fix, a_cmd)
            for b in range(B):
                for j in range(n):
                    Kp[b, j] = Kp_fix[0 if rp else b, j]
                    Kv[b, j] = Kv_fix[0 if rv else b, j]
        _native_rows(fns[0], c_handles, qm, vm, a_cmd, t, False, 0)
    else:  # LAW_PD_GRAVITY: Kp e + Kv e' + G(q)
        z[:] = 0.0
        _native_rows(fns[0], c_handles, qm, z, z, a_cmd, False, 0)  # G(q)
        for b in range(B):
            for j in range(n):
                kp = Kp_fix[0 if rp else b, j]
                kv = Kv_fix[0 if rv else b, j]
                t[b, j] = kp * (qd[b, j] - qm[b, j]) + kv * (vd[b, j] - vm[b, j]) + a_cmd[b, j]
                Kp[b, j] = kp
                Kv[b, j] = kv
    if fcomp:  # + F(v) of the controller's model
        sign_friction_into(c_fv, c_fc, vm, t, 1.0, t)
    for b in range(B):
        for j in range(n):
            x = t[b, j]
            lim = tau_lim[j]
            tau[b, j] = -lim if x < -lim else (lim if x > lim else x)
    return CHUNK_END


@njit(cache=True)
def _rk4_stages(i, dt, q, v, a, tau, continuous, noisy, Nq, Nv, last, Qd, Vd, Ad, D, disturbed,
                kind, scheduled, fz, fl, Kp_fix, Kv_fix, fcomp, tau_lim, fns, c_handles, c_fv,
                c_fc, p_handles, p_fv, p_fc, world, w, ref, stage, x, r):  # fmt: skip
    """Stages 2-4 of classical RK4 from (q, v, a) of the step, the Python loop's operations.

    Stages 2, 3 at t + dt/2 (grid index i + 1), stage 4 at t + dt (i + 2); the sums
    v + 2 v2 + 2 v3 + v4 and a + 2 a2 + 2 a3 + a4 end in stage[3], stage[4]. With continuous
    control the law runs at every stage (on the noise held since the step), else the step's
    torque is held. r > 0: the sensor's encoder resolution (the stages' measured position is
    quantised). Returns CHUNK_END, or the law's status.
    """
    B, n = q.shape
    qs, vs, as_, sum_v, sum_a, tau_s, qm, vm = (
        stage[0], stage[1], stage[2], stage[3], stage[4], stage[5], stage[6], stage[7],
    )  # fmt: skip
    vs[:] = v
    as_[:] = a
    sum_v[:] = v
    sum_a[:] = a
    h2 = dt / 2
    one = D.shape[1] == 1
    for s in range(3):
        h = dt if s == 2 else h2
        g = i + 2 if s == 2 else i + 1
        wt = 1.0 if s == 2 else 2.0
        for b in range(B):
            for j in range(n):
                qs[b, j] = q[b, j] + h * vs[b, j]
                vs[b, j] = v[b, j] + h * as_[b, j]
        if continuous:
            if noisy:
                for b in range(B):
                    for j in range(n):
                        qm[b, j] = qs[b, j] + Nq[last, b, j]
                        vm[b, j] = vs[b, j] + Nv[last, b, j]
            else:
                qm[:] = qs
                vm[:] = vs
            if r > 0.0:  # a sensor's encoder (SensorState.quantise): nothing sampled here
                for b in range(B):
                    for j in range(n):
                        qm[b, j] = r * np.floor(qm[b, j] / r)
            _rows_into(Qd, g, ref[0])
            _rows_into(Vd, g, ref[1])
            _rows_into(Ad, g, ref[2])
            status = _law(kind, scheduled, fz, fl, Kp_fix, Kv_fix, fcomp, tau_lim, fns,
                          c_handles, c_fv, c_fc, qm, vm, ref[0], ref[1], ref[2], tau_s,
                          w)  # fmt: skip
            if status != CHUNK_END:
                return status
        else:
            tau_s[:] = tau
        if disturbed:
            for b in range(B):
                for j in range(n):
                    x[b, j] = tau_s[b, j] + D[g, 0 if one else b, j]
            sign_friction_into(p_fv, p_fc, vs, x, -1.0, x)
        else:
            sign_friction_into(p_fv, p_fc, vs, tau_s, -1.0, x)
        _native_rows(fns[1], p_handles, qs, vs, x, as_, True, world)
        for b in range(B):
            for j in range(n):
                sum_v[b, j] = sum_v[b, j] + wt * vs[b, j]
                sum_a[b, j] = sum_a[b, j] + wt * as_[b, j]
    return CHUNK_END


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
def advance(st, N, C, hold, dt, lim, Qd, Vd, Ad, D, disturbed, noisy, Nq, Nv,
            kind, scheduled, fz, Kp_fix, Kv_fix, fcomp, tau_lim, fns,
            c_handles, c_fv, c_fc, p_handles, p_fv, p_fc, world, rk4, continuous,
            q, v, a, tau, w, qn, vn, bq, bv, ba, btau, bkp, bkv, frozen,
            sensed, s_r, s_diff, s_alpha, s_Ts, s_delay, s_v0, sens):  # fmt: skip
    """Run steps from st = [k, row, noise cursor, euler first, any frozen, sensor first].

    Returns CHUNK_END (row C or step N written; the Euler step of k is still to do),
    NOT_FINITE_OR_LIMIT (qn, vn of step k failed the test; nothing applied), NEED_NOISE (the
    drawn noise is used up; call again with more) or LAW_ERROR. ``st`` is updated in place.
    w (7, B, n): the law's work arrays, kept between calls (w[1], w[2]: the gains held).

    With ``sensed`` the measurement is a sensor's (:class:`~.measurement.SensorState`, its
    kernel ``_measure``): encoder resolution s_r (> 0, else none), velocity by difference
    (s_diff, first sample s_v0) or the sensor's, filter s_alpha (>= 0, else none), period
    s_Ts, and with s_delay the torque and gains applied are the previous update's (the first
    update's at the first). sens (7, B, n), kept between calls: the previous measured
    position, the filter state, the pending torque, Kp, Kv, the applied Kp, Kv; st[5] is 1
    until the first update.
    """
    k, row, cur, euler_first, any_frozen = st[0], st[1], st[2], st[3], st[4]
    B, n = q.shape
    tc = np.empty((B, n))  # with a delay, the torque computed at this update
    law_tau = tc if s_delay else tau
    r_stage = s_r if sensed else -1.0  # the RK4 stages' encoder
    ref = np.empty((3, B, n))  # q_d, v_d, a_d of the step, one row per plant
    meas = np.empty((2, B, n))  # the measured q, v
    x = np.empty((B, n))
    Kp, Kv = (sens[5], sens[6]) if s_delay else (w[1], w[2])  # the gains logged
    NB = B * n
    fl = (w[3].reshape(NB), w[4].reshape(NB), ref[2].reshape(NB), w[:3].reshape(3 * NB))
    one = D.shape[1] == 1
    stride = 2 if rk4 else 1  # RK4 samples the reference on the half-step grid
    # RK4 stages: their own work arrays (the logged torque and gains are the step's)
    w2 = np.empty((7, B, n))
    ref2 = np.empty((3, B, n))
    fl2 = (w2[3].reshape(NB), w2[4].reshape(NB), ref2[2].reshape(NB), w2[:3].reshape(3 * NB))
    stage = np.empty((8, B, n))  # qs, vs, as, sum_v, sum_a, tau_s, measured qs, vs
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
                            meas[0, b, j] = q[b, j] + Nq[cur, b, j]
                            meas[1, b, j] = v[b, j] + Nv[cur, b, j]
                    cur += 1
                else:
                    meas[0] = q
                    meas[1] = v
                first = st[5] == 1
                if sensed:
                    qm, vm = _measure(meas[0], meas[1], s_r, s_diff, s_alpha, s_Ts, first, s_v0,
                                      sens[0], sens[1])  # fmt: skip
                    meas[0] = qm
                    meas[1] = vm
                st[5] = 0
                _rows_into(Qd, i, ref[0])
                _rows_into(Vd, i, ref[1])
                _rows_into(Ad, i, ref[2])
                status = _law(kind, scheduled, fz, fl, Kp_fix, Kv_fix, fcomp, tau_lim, fns,
                              c_handles, c_fv, c_fc, meas[0], meas[1], ref[0], ref[1], ref[2],
                              law_tau, w)  # fmt: skip
                if status != CHUNK_END:
                    st[0], st[1], st[2], st[3] = k, row, cur, 0
                    return status
                if s_delay:  # SensorState.apply: the previous update's torque and gains
                    if first:
                        sens[2] = tc
                        sens[3] = w[1]
                        sens[4] = w[2]
                    tau[:] = sens[2]
                    sens[5] = sens[3]
                    sens[6] = sens[4]
                    sens[2] = tc
                    sens[3] = w[1]
                    sens[4] = w[2]
            if disturbed:
                for b in range(B):
                    for j in range(n):
                        x[b, j] = tau[b, j] + D[i, 0 if one else b, j]
                sign_friction_into(p_fv, p_fc, v, x, -1.0, x)
            else:
                sign_friction_into(p_fv, p_fc, v, tau, -1.0, x)
            _native_rows(fns[1], p_handles, q, v, x, a, True, world)
            bq[row] = q
            bv[row] = v
            ba[row] = a
            btau[row] = tau
            bkp[row] = Kp
            bkv[row] = Kv
            if row == C or k == N:
                st[0], st[1], st[2], st[3] = k, row, cur, 1
                return CHUNK_END
        euler_first = 0
        if rk4:
            last = cur - 1  # the noise of the last control update, held over the stages
            status = _rk4_stages(
                i, dt, q, v, a, tau, continuous, noisy, Nq, Nv, last, Qd, Vd, Ad, D,
                disturbed, kind, scheduled, fz, fl2, Kp_fix, Kv_fix, fcomp, tau_lim, fns,
                c_handles, c_fv, c_fc, p_handles, p_fv, p_fc, world, w2, ref2, stage, x, r_stage,
            )  # fmt: skip
            if status != CHUNK_END:
                st[0], st[1], st[2], st[3] = k, row, cur, 1
                return status
            ok = _rk4_finish(q, v, dt, lim, stage[3], stage[4], qn, vn)
        else:
            ok = euler_step(q, v, a, dt, lim, qn, vn)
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
