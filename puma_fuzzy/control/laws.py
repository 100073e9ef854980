r"""The built-in control laws and gain schedules as stages of the simulation kernel.

Each is one compiled function of the stage interface (:mod:`~puma_fuzzy.sim.stages`); the
controllers hand them in with their parameters (:meth:`~puma_fuzzy.contracts.Controller.
law_stage`), and the kernel calls them at every control update.

Gain stages write :math:`g = (\ddot q_d + K_v \dot e + K_p e,\ K_p,\ K_v)`:

- :func:`fixed_gains`: F = Kp | Kv, (R, n) each flat, I = [R] (R = 1 or B rows);
- :func:`fuzzy_gains`: the fused kernel of a shared fuzzy scheduler, (F, I) its packed
  arrays (:meth:`~puma_fuzzy.control.scheduler.FuzzyGainScheduler.compiled`);
- :func:`scheduled_gains`: a schedule in blocks of rows (fuzzy per row, ramp, stacked),
  (F, I) of :func:`~puma_fuzzy.control.scheduler_kernels.pack_blocks`.

Law stages write the torque, N m, before the limit:

- :func:`ctc_law`: :math:`\tau = \hat M(q) g_0 + \hat C \dot q + \hat G [+ \hat F(\dot q)]`,
  one RNEA; I = [friction compensation];
- :func:`pd_gravity_law`: :math:`\tau = K_p e + K_v \dot e + \hat G(q) [+ \hat F(\dot q)]`;
  I = [friction compensation];
- :func:`sliding_mode_law`: :math:`\tau = \hat M(q)(\ddot q_d + \lambda \dot e + k\,
  \mathrm{sat}(s/\phi)) + \hat C \dot q + \hat G [+ \hat F]`, :math:`s = \dot e + \lambda e`;
  F = lam | k | phi, I = [friction compensation, rows].
"""

# ruff: noqa: E741

from __future__ import annotations

import numpy as np

from ..sim.stages import BAD_INPUT, OK, add_friction, gain_stage, inverse_dynamics, law_stage
from .scheduler_kernels import (
    block_args,
    block_end,
    blocks_accel,
    command_into,
    command_with,
    n_blocks,
)

__all__ = [
    "ctc_law",
    "fixed_gains",
    "fuzzy_gains",
    "pd_gravity_law",
    "scheduled_gains",
    "sliding_mode_law",
]


@gain_stage
def fixed_gains(e, ed, ad, F, I, g):  # pragma: no cover - compiled
    """Kp, Kv of F (R rows each) and a_cmd = a_d + Kv e' + Kp e."""
    B, n = e.shape
    R = I[0]
    off = R * n
    for b in range(B):
        r = 0 if R == 1 else b
        for j in range(n):
            kp = F[r * n + j]
            kv = F[off + r * n + j]
            g[1, b, j] = kp
            g[2, b, j] = kv
            g[0, b, j] = ad[b, j] + kv * ed[b, j] + kp * e[b, j]
    return OK


@gain_stage
def fuzzy_gains(e, ed, ad, F, I, g):  # pragma: no cover - compiled
    """Run the shared fuzzy scheduler's fused kernel (``command_into``)."""
    N = e.size
    if command_into(F, I, e.reshape(N), ed.reshape(N), ad.reshape(N), g.reshape(3 * N)) >= 0:
        return BAD_INPUT
    return OK


@gain_stage
def scheduled_gains(e, ed, ad, F, I, g):  # pragma: no cover - compiled
    """Run a schedule in blocks of rows (``block_args``; fuzzy blocks: the fused kernel)."""
    N = e.size
    ef, df, af, o = e.reshape(N), ed.reshape(N), ad.reshape(N), g.reshape(3 * N)
    for blk in range(n_blocks(I)):
        fuzzy, Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo = block_args(F, I, blk, ef, df, af, o)
        if fuzzy:
            if command_with(Fp, Ip, Fv, Iv, P, nj, sp, sv, xe, xd, xa, xo) >= 0:
                return BAD_INPUT
            block_end(F, I, blk, xo, o)
    blocks_accel(ef, df, af, o)
    return OK


@law_stage
def ctc_law(t, q, v, qd, vd, ad, g, F, I, dyn, tau):  # pragma: no cover - compiled
    """Compute the torque RNEA(q, v, a_cmd) on the controller's model [+ F(v)]."""
    s = inverse_dynamics(dyn, q, v, g[0], tau)
    if s == OK and I[0]:
        s = add_friction(dyn, v, tau)
    return s


@law_stage
def pd_gravity_law(t, q, v, qd, vd, ad, g, F, I, dyn, tau):  # pragma: no cover - compiled
    """PD plus gravity: Kp e + Kv e' + G(q) [+ F(v)]."""
    z = np.zeros_like(q)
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


@law_stage
def sliding_mode_law(t, q, v, qd, vd, ad, g, F, I, dyn, tau):  # pragma: no cover - compiled
    """Sliding-mode CTC: RNEA(q, v, a_d + lam e' + k sat(s / phi)) [+ F(v)], s = e' + lam e.

    F = lam | k | phi, (R, n) each flat; I = [friction compensation, R] (R = 1 or B rows).
    """
    B, n = q.shape
    R = I[1]
    off = R * n
    a = np.empty_like(q)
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
