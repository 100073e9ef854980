r"""Compiled integrator kernels shared by the Python loop and the compiled step.

Semi-implicit (symplectic) Euler, order 1:
:math:`v_{k+1} = v_k + dt\,a_k`, :math:`q_{k+1} = q_k + dt\,v_{k+1}`, with the divergence
test :math:`|q_{k+1}| < \text{lim}` and :math:`|v_{k+1}| < \text{lim}` (NaN fails it).
"""

from __future__ import annotations

from .._lean import lean

__all__ = ["euler_step", "inside"]


@lean(error_model="numpy", inline="always")
def euler_step(q, v, a, dt, lim, qn, vn):  # pragma: no cover - compiled
    """Write v + dt a into vn and q + dt vn into qn ((B, n)); return whether all are inside lim."""
    ok = True
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            x = v[b, j] + dt * a[b, j]
            y = q[b, j] + dt * x
            vn[b, j] = x
            qn[b, j] = y
            if not (abs(x) < lim and abs(y) < lim):
                ok = False
    return ok


@lean(error_model="numpy", inline="always")
def inside(q, v, lim):  # pragma: no cover - compiled
    """Tell whether every |q| and |v| is below lim (NaN is not)."""
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            if not (abs(q[b, j]) < lim and abs(v[b, j]) < lim):
                return False
    return True
