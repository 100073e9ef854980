r"""The built-in control laws and gain schedules as stages of the simulation kernel.

Each is one compiled function of the stage interface (:mod:`~puma_fuzzy.sim.stages`), of the
narrow call (``gains(ctx)``, ``law(t, ctx)``: the arrays come from ``gain_args`` /
``law_args``), compiled (or loaded from numba's cache) at its first use; the controllers
hand them in with their parameters (:meth:`~puma_fuzzy.control.base.Controller.law_stage`),
and the kernel calls them at every control update.

Gain stages write :math:`g = (\ddot q_d + K_v \dot e + K_p e,\ K_p,\ K_v)`, flat (3 B n,):

- :func:`fixed_gains`: F = Kp | Kv, (R, n) each flat, I = [R, n] (R = 1 or B rows);
- :func:`fuzzy_gains`: the fused kernel of a shared fuzzy scheduler whose two systems are
  tabulated one-input ones (the paper's), (F, I) of :func:`fuzzy_parameters` (its packed
  arrays and room for the kernel's scratch); :func:`fuzzy_gains_general` the same for any
  two Mamdani systems (the exact general path as well);
- :func:`scheduled_gains`: a schedule in blocks of rows (fuzzy per row, ramp, stacked),
  (F, I) of :func:`~puma_fuzzy.control.scheduler_kernels.pack_blocks`.

Law stages write the torque, N m, before the limit:

- :func:`ctc_law`: :math:`\tau = \hat M(q) g_0 + \hat C \dot q + \hat G [+ \hat F(\dot q)]`,
  one RNEA; I = [friction compensation, rows of gain scales (0: none)], F = the scales;
- :func:`pd_gravity_law`: :math:`\tau = K_p e + K_v \dot e + \hat G(q) [+ \hat F(\dot q)]`;
  I = [friction compensation];
- :func:`sliding_mode_law`: :math:`\tau = \hat M(q)(\ddot q_d + \lambda \dot e + k\,
  \mathrm{sat}(s/\phi)) + \hat C \dot q + \hat G [+ \hat F]`, :math:`s = \dot e + \lambda e`;
  F = lam | k | phi, I = [friction compensation, rows].
"""

# ruff: noqa: E741

from __future__ import annotations

import numpy as np

from .._lean import lean
from ..fuzzy.kernels import scratch_in, scratch_size
from ..sim.stages import (
    BAD_INPUT,
    GAINS_CALL,
    LAW_CALL,
    OK,
    _lazy_stage,
    _lean,
    add_friction,
    gain_args,
    inverse_dynamics,
    law_args,
)
from .scheduler_kernels import (
    block_args,
    block_end,
    blocks_accel,
    command_tabulated,
    command_with,
    n_blocks,
)

__all__ = [
    "ctc_law",
    "fixed_gains",
    "fuzzy_gains",
    "fuzzy_gains_general",
    "pd_gravity_law",
    "scheduled_gains",
    "sliding_mode_law",
]


@_lean(GAINS_CALL)
def fixed_gains(ctx):  # pragma: no cover - compiled
    """Kp, Kv of F (R rows each) and a_cmd = a_d + Kv e' + Kp e."""
    e, ed, ad, F, I, g = gain_args(ctx)
    N = e.size
    R, n = I[0], I[1]
    off = R * n
    for b in range(N // n):
        r = b * n if R > 1 else 0
        for j in range(n):
            i = b * n + j
            kp = F[r + j]
            kv = F[off + r + j]
            g[N + i] = kp
            g[2 * N + i] = kv
            g[i] = ad[i] + kv * ed[i] + kp * e[i]
    return OK


def fuzzy_parameters(Fa: np.ndarray, Ia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, I) of :func:`fuzzy_gains` for a scheduler's packed (Fa, Ia): F = Fa | scratch."""
    Ip, Iv = (np.asarray(x) for x in _systems(Ia))
    room = scratch_size(Ip) + scratch_size(Iv)
    return np.concatenate([np.asarray(Fa, float), np.zeros(room)]), np.asarray(Ia, np.int64)


def _systems(Ia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the two systems' int arrays of packed Ia = sizes(6) | Ip | Iv."""
    d = 6 + int(Ia[3])
    return Ia[6:d], Ia[d : d + int(Ia[4])]


@lean(error_model="numpy", inline="always")
def _fuzzy_parts(F, I):  # pragma: no cover - compiled
    """``scheduler_kernels._unpack`` and the scratch of both systems, views of F (lean).

    Not ``_unpack`` itself: numba compiles an unflagged callee with its caller's flags and
    caches that version under the callee's name, so a lean caller would hand reference-counted
    callers of ``_unpack`` a copy that does not count its views.
    """
    a = I[0]
    b = a + I[1]
    c = b + I[2]
    d = 6 + I[3]
    Ip, Iv = I[6:d], I[d : d + I[4]]
    m = scratch_size(Ip)
    return F[:a], Ip, F[a:b], Iv, F[b:c], I[5], scratch_in(F[c:], Ip), scratch_in(F[c + m :], Iv)


@_lean(GAINS_CALL)
def fuzzy_gains(ctx):  # pragma: no cover - compiled
    """Run a shared fuzzy scheduler of two tabulated one-input systems (the paper's).

    ``command_tabulated``; F = Fa | scratch.
    """
    e, ed, ad, F, I, g = gain_args(ctx)
    Fp, Ip, Fv, Iv, P, n, _, _ = _fuzzy_parts(F, I)
    return OK if command_tabulated(Fp, Ip, Fv, Iv, P, n, e, ed, ad, g) < 0 else BAD_INPUT


@_lean(GAINS_CALL)
def fuzzy_gains_general(ctx):  # pragma: no cover - compiled
    """Run a shared fuzzy scheduler of any two Mamdani systems.

    ``command_with``: the tabulated or the exact general path; F = Fa | scratch.
    """
    e, ed, ad, F, I, g = gain_args(ctx)
    Fp, Ip, Fv, Iv, P, n, sp, sv = _fuzzy_parts(F, I)
    return OK if command_with(Fp, Ip, Fv, Iv, P, n, sp, sv, e, ed, ad, g) < 0 else BAD_INPUT


@_lazy_stage(GAINS_CALL)
def scheduled_gains(ctx):  # pragma: no cover - compiled
    """Evaluate a schedule in blocks of rows (``block_args``; fuzzy ones: the fused kernel)."""
    e, ed, ad, F, I, g = gain_args(ctx)
    for blk in range(n_blocks(I)):
        fuzzy, Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo = block_args(F, I, blk, e, ed, ad, g)
        if fuzzy:
            if command_with(Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo) >= 0:
                return BAD_INPUT
            block_end(F, I, blk, xo, g)
    blocks_accel(e, ed, ad, g)
    return OK


@_lean(LAW_CALL)
def ctc_law(t, ctx):  # pragma: no cover - compiled
    """Compute the CTC torque: RNEA(q, v, a_cmd) on the controller's model [+ F(v)].

    I = [friction compensation, R]: with R > 0 rows of gain scales F = s_p | s_v ((R, n)
    each), the gains become s_p Kp, s_v Kv and a_cmd = a_d + Kv e' + Kp e is formed again.
    """
    q, v, qd, vd, ad, g, F, I, dyn, tau = law_args(ctx)
    R = I[1]
    if R > 0:
        B, n = q.shape
        off = R * n
        for b in range(B):
            r = b * n if R > 1 else 0
            for j in range(n):
                kp = F[r + j] * g[1, b, j]
                kv = F[off + r + j] * g[2, b, j]
                g[1, b, j] = kp
                g[2, b, j] = kv
                g[0, b, j] = ad[b, j] + kv * (vd[b, j] - v[b, j]) + kp * (qd[b, j] - q[b, j])
    s = inverse_dynamics(dyn, q, v, g[0], tau)
    if s == OK and I[0]:
        s = add_friction(dyn, v, tau)
    return s


@_lean(LAW_CALL)
def pd_gravity_law(t, ctx):  # pragma: no cover - compiled
    """PD plus gravity: Kp e + Kv e' + G(q) [+ F(v)] (g[0], the unused a_cmd, as zeros)."""
    q, v, qd, vd, ad, g, F, I, dyn, tau = law_args(ctx)
    z = g[0]
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            z[b, j] = 0.0
    s = inverse_dynamics(dyn, q, z, z, tau)  # G(q)
    if s != OK:
        return s
    B, n = q.shape
    for b in range(B):
        for j in range(n):
            tau[b, j] = (
                g[1, b, j] * (qd[b, j] - q[b, j]) + g[2, b, j] * (vd[b, j] - v[b, j]) + tau[b, j]
            )
    if I[0]:
        s = add_friction(dyn, v, tau)
    return s


@_lean(LAW_CALL)
def sliding_mode_law(t, ctx):  # pragma: no cover - compiled
    """Compute RNEA(q, v, a_d + lam e' + k sat(s / phi)) [+ F(v)], s = e' + lam e.

    F = lam | k | phi, (R, n) each flat; I = [friction compensation, R] (R = 1 or B rows).
    The acceleration is written in g[0] (its gain stage, ``no_gains``, leaves it free).
    """
    q, v, qd, vd, ad, g, F, I, dyn, tau = law_args(ctx)
    B, n = q.shape
    R = I[1]
    off = R * n
    a = g[0]
    for b in range(B):
        r = 0 if R == 1 else b
        for j in range(n):
            lam = F[r * n + j]
            k = F[off + r * n + j]
            phi = F[2 * off + r * n + j]
            e = qd[b, j] - q[b, j]
            ed = vd[b, j] - v[b, j]
            x = (ed + lam * e) / phi  # NaN stays NaN, as in numpy's clip
            x = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
            a[b, j] = ad[b, j] + lam * ed + k * x
    s = inverse_dynamics(dyn, q, v, a, tau)
    if s == OK and I[0]:
        s = add_friction(dyn, v, tau)
    return s
