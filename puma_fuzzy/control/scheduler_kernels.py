"""Numba kernels of the fuzzy gain scheduler, built on the engine's compiled primitives.

Per sample (one joint of one row): x = sat(G e), u = FIS(x) (tabulated or general exact
kernel of :mod:`puma_fuzzy.fuzzy.kernels`), K = K_min + (K_max - K_min) r(u), and, fused
for the CTC, a_cmd = a_d + Kv e' + Kp e.
"""

# ruff: noqa: E741
# Kernels that allocate nothing and return no array are compiled without reference counts
# (numba's _nrt=False): called once per joint and step, those counts cost more than the work.

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._lean import lean
from ..errors import ConfigurationError
from ..fuzzy.kernels import T_N, defuzz, fire, scratch, table_value

# ---- gain scheduler ---------------------------------------------------------------
# P layout (floats): G1[n], G2[n], Kp_min[n], Kp_max[n], Kv_min[n], Kv_max[n], then
# 8 trailers: kp_inputs, kv_inputs (0 e, 1 edot, 2 both), kp_map, kv_map (0 magnitude,
# 1 linear), kp_lo, kp_hi, kv_lo, kv_hi (output ranges of the two systems).


@lean(error_model="numpy", inline="always")
def _gain(u, kmin, kmax, mapping, lo, hi):
    if mapping == 0:
        r = abs(u) / hi
    else:
        r = (u - lo) / (hi - lo)
    if r < 0.0:
        r = 0.0
    elif r > 1.0:
        r = 1.0
    return kmin + (kmax - kmin) * r


@njit(cache=True, error_model="numpy", inline="always")
def _scaled_inputs(P, n, j, e, d):
    """Return (sat(G1_j e), sat(G2_j e')) of joint j, the systems' inputs in [-1, 1]."""
    a = P[j] * e
    xe = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
    a = P[n + j] * d
    xd = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
    return xe, xd


@njit(cache=True, error_model="numpy", inline="always")
def _system_output(F, I, inputs, tabulated, xe, xd, x, mu, W, cand, agg):
    """Return (u, status) of one gain's system at (xe, xd); inputs: 0 e, 1 edot, 2 both."""
    if inputs == 0:
        x[0] = xe
    elif inputs == 1:
        x[0] = xd
    else:
        x[0] = xe
        x[1] = xd
    if tabulated:
        return table_value(F, I, x[0])
    fire(F, I, x, mu, W)
    return defuzz(F, I, W, cand, agg)


@njit(cache=True, error_model="numpy")
def _schedule_range(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop):
    return schedule_range_with(
        Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop, scratch(Ip), scratch(Iv)
    )


@njit(cache=True, error_model="numpy", inline="always")
def schedule_range_with(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop, sp, sv):
    """Gains of samples start..stop-1 with the scratch arrays sp, sv of the two systems."""
    xp_, mup, Wp, candp, aggp = sp
    xv_, muv, Wv, candv, aggv = sv
    t = 6 * n
    kp_in = int(P[t])
    kv_in = int(P[t + 1])
    kp_map = int(P[t + 2])
    kv_map = int(P[t + 3])
    tp = _tabulated(kp_in, Ip)
    tv = _tabulated(kv_in, Iv)
    if tp and tv:  # the common case (the paper's scheduler): half the time of the loop below
        return _tabulated_range_call(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop)
    j = start % n - 1  # joint index of sample i (a counter: no division per sample)
    for i in range(start, stop):
        j += 1
        j = 0 if j == n else j
        e = ef[i]
        d = df[i]
        if not (math.isfinite(e) and math.isfinite(d)):
            return 1, i
        xe, xd = _scaled_inputs(P, n, j, e, d)
        u, st = _system_output(Fp, Ip, kp_in, tp, xe, xd, xp_, mup, Wp, candp, aggp)
        if st != 0:
            return st, i
        Kp[i] = _gain(u, P[2 * n + j], P[3 * n + j], kp_map, P[t + 4], P[t + 5])
        u, st = _system_output(Fv, Iv, kv_in, tv, xe, xd, xv_, muv, Wv, candv, aggv)
        if st != 0:
            return st, i
        Kv[i] = _gain(u, P[4 * n + j], P[5 * n + j], kv_map, P[t + 6], P[t + 7])
    return 0, -1


@njit(cache=True, error_model="numpy", inline="always")
def _tabulated(inputs, I):
    """Tell whether a system is a tabulated one-input one (table.py): its input e or e', a table."""
    return inputs != 2 and I[T_N] > 0


def is_tabulated(Fa: np.ndarray, Ia: np.ndarray) -> bool:
    """Tell whether both systems of a scheduler's packed (Fa, Ia) are tabulated one-input ones.

    The test of :func:`schedule_range_with`'s fast path, on :func:`_unpack`'s layout.
    """
    _, Ip, _, Iv, P, n = _unpack.py_func(Fa, Ia)
    t = 6 * int(n)
    return bool(_tabulated.py_func(int(P[t]), Ip) and _tabulated.py_func(int(P[t + 1]), Iv))


@lean(error_model="numpy", inline="always")
def _tabulated_range(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop):
    """:func:`schedule_range_with` when both systems are tabulated one-input systems.

    The same operations, without the general kernel's branches and scratch arrays.
    """
    t = 6 * n
    kp_e = int(P[t]) == 0  # Kp's input: e (else e')
    kv_e = int(P[t + 1]) == 0
    kp_map = int(P[t + 2])
    kv_map = int(P[t + 3])
    j = start % n - 1
    for i in range(start, stop):
        j += 1
        j = 0 if j == n else j
        e = ef[i]
        d = df[i]
        if not (math.isfinite(e) and math.isfinite(d)):
            return 1, i
        xe, xd = _scaled_inputs(P, n, j, e, d)
        u, st = table_value(Fp, Ip, xe if kp_e else xd)
        if st != 0:
            return st, i
        Kp[i] = _gain(u, P[2 * n + j], P[3 * n + j], kp_map, P[t + 4], P[t + 5])
        u, st = table_value(Fv, Iv, xe if kv_e else xd)
        if st != 0:
            return st, i
        Kv[i] = _gain(u, P[4 * n + j], P[5 * n + j], kv_map, P[t + 6], P[t + 7])
    return 0, -1


@lean(error_model="numpy")
def _tabulated_range_call(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop):
    """:func:`_tabulated_range` as a call, for the general kernel and the block scheduler.

    ``command_tabulated`` (the paper's scheduler) inlines the loop itself (20-40 ns a step
    less); inlined into the block scheduler as well, it doubled that stage's compile time.
    """
    return _tabulated_range(Fp, Ip, Fv, Iv, ef, df, P, n, Kp, Kv, start, stop)


@njit(cache=True, error_model="numpy")
def _unpack(Fa, Ia):
    """Split the scheduler's packed arrays: Fa = Fp | Fv | P, Ia = sizes(6) | Ip | Iv."""
    a = Ia[0]
    b = a + Ia[1]
    c = b + Ia[2]
    d = 6 + Ia[3]
    return Fa[:a], Ia[6:d], Fa[a:b], Ia[d : d + Ia[4]], Fa[b:c], Ia[5]


@njit(cache=True, error_model="numpy")
def schedule_serial(Fa, Ia, e, edot, out):
    """Fill out (2, *e.shape) with (Kp, Kv) for contiguous e, edot of shape (n,) or (B, n).

    Returns -1 when all is well, else 4 * (flat index) + status.
    """
    Fp, Ip, Fv, Iv, P, n = _unpack(Fa, Ia)
    N = e.size
    o = out.reshape(2 * N)
    st, i = _schedule_range(Fp, Ip, Fv, Iv, e.reshape(N), edot.reshape(N), P, n, o[:N], o[N:], 0, N)
    return -1 if st == 0 else 4 * i + st


@njit(cache=True, error_model="numpy")
def command_serial(Fa, Ia, q, v, qd, vd, ad, out):
    """Fused CTC command: gains and a_cmd = ad + Kv e' + Kp e in one call.

    q, v, qd, vd, ad: float64 of one shape, (n,) or (B, n), any layout; out: (3, *shape).
    out[1], out[2] = (Kp, Kv) for e = qd - q, e' = vd - v; out[0] = a_cmd (rad/s^2).
    Same floating-point operations, in the same order, as the numpy law
    ``(ad + Kv * ed) + Kp * e``. Returns -1, or 4 * (flat index) + status on a bad input.
    """
    N = q.size
    e = (qd - q).reshape(N)
    ed = (vd - v).reshape(N)
    return command_into(Fa, Ia, e, ed, np.ascontiguousarray(ad).reshape(N), out.reshape(3 * N))


@njit(cache=True, error_model="numpy")
def command_into(Fa, Ia, e, ed, adf, o):
    """:func:`command_serial` on flat errors e = qd - q, ed = vd - v, adf (N,) into o (3 N,)."""
    Fp, Ip, Fv, Iv, P, n = _unpack(Fa, Ia)
    return command_with(Fp, Ip, Fv, Iv, P, n, scratch(Ip), scratch(Iv), e, ed, adf, o)


@njit(cache=True, error_model="numpy")
def command_parts(Fa, Ia):
    """Return the unpacked arrays and the scratch of :func:`command_with` (once per run)."""
    Fp, Ip, Fv, Iv, P, n = _unpack(Fa, Ia)
    return Fp, Ip, Fv, Iv, P, n, scratch(Ip), scratch(Iv)


@njit(cache=True, error_model="numpy", inline="always")
def command_with(Fp, Ip, Fv, Iv, P, n, sp, sv, e, ed, adf, o):
    """:func:`command_into` on unpacked arrays and given scratch (:func:`command_parts`)."""
    N = e.size
    st, i = schedule_range_with(Fp, Ip, Fv, Iv, e, ed, P, n, o[N : 2 * N], o[2 * N :], 0, N, sp, sv)
    return _command_accel(e, ed, adf, o) if st == 0 else 4 * i + st


@njit(cache=True, error_model="numpy", inline="always")
def command_tabulated(Fp, Ip, Fv, Iv, P, n, e, ed, adf, o):
    """:func:`command_with` for two tabulated one-input systems (:func:`is_tabulated`)."""
    N = e.size
    st, i = _tabulated_range(Fp, Ip, Fv, Iv, e, ed, P, n, o[N : 2 * N], o[2 * N :], 0, N)
    return _command_accel(e, ed, adf, o) if st == 0 else 4 * i + st


@njit(cache=True, error_model="numpy", inline="always")
def _command_accel(e, ed, adf, o):
    """o[:N] = a_cmd = a_d + Kv e' + Kp e from the gains o[N:2N], o[2N:]; returns -1."""
    N = e.size
    for j in range(N):
        o[j] = adf[j] + o[2 * N + j] * ed[j] + o[N + j] * e[j]
    return -1


@njit(cache=True, parallel=True, error_model="numpy")
def schedule_parallel(Fa, Ia, e, edot, out, n_chunks):
    """Parallel version of schedule_serial for large batches."""
    Fp, Ip, Fv, Iv, P, n = _unpack(Fa, Ia)
    N = e.size
    o = out.reshape(2 * N)
    ef = e.reshape(N)
    df = edot.reshape(N)
    kpf = o[:N]
    kvf = o[N:]
    status = np.zeros(n_chunks, dtype=np.int64)
    where = np.full(n_chunks, -1, dtype=np.int64)
    for c in prange(n_chunks):
        st, i = _schedule_range(
            Fp, Ip, Fv, Iv, ef, df, P, n, kpf, kvf, c * N // n_chunks, (c + 1) * N // n_chunks
        )
        status[c] = st
        where[c] = i
    for c in range(n_chunks):
        if status[c] != 0:
            return 4 * where[c] + status[c]
    return -1


# ---- compiled schedules in blocks of rows ----------------------------------------------
# A schedule handed to the compiled step as blocks (GainScheduler.compiled_blocks): each
# block's kind names the kernel below, its floats and ints are the scheduler's own layout.
BLOCK_FUSED = 0  # a FuzzyGainScheduler with shared parameters: (Fa, Ia) of command_serial
BLOCK_FUZZY_ROWS = 1  # per-row parameters: Fa (unit P) | G1, G2, Kp_min, Kp_max, Kv_min, Kv_max
BLOCK_RAMP = 2  # RampScheduler: G1, G2, Kp_min, Kp_max, Kv_min, Kv_max, each rows * n or n
_HEAD = 7  # ints per block: kind, row lo, row hi, float lo, float hi, int lo, int hi


def pack_blocks(blocks: list, B: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pack blocks (kind, rows, floats, ints) of B rows into (F, I) for :func:`block_args`.

    Raises:
        ConfigurationError: the blocks do not cover B rows.

    """
    head = [len(blocks), n]
    fl: list[np.ndarray] = []
    il: list[np.ndarray] = []
    f0 = 0
    i0 = 2 + _HEAD * len(blocks)
    row = 0
    for kind, rows, F, I in blocks:
        rows = B if rows is None else int(rows)
        F = np.asarray(F, dtype=np.float64).ravel()
        I = np.asarray(I, dtype=np.int64).ravel()
        head += [int(kind), row, row + rows, f0, f0 + F.size, i0, i0 + I.size]
        fl.append(F)
        il.append(I)
        f0 += F.size
        i0 += I.size
        row += rows
    if row != B:
        raise ConfigurationError(f"the scheduler's blocks cover {row} rows, the run has {B}")
    Fo = np.ascontiguousarray(np.concatenate([np.zeros(0), *fl]))
    Io = np.ascontiguousarray(np.concatenate([np.asarray(head, dtype=np.int64), *il]))
    Fo.setflags(write=False)  # read-only: the types of a scheduler's own packed arrays
    Io.setflags(write=False)
    return Fo, Io


@lean(error_model="numpy", inline="always")
def n_blocks(I):
    """Return the number of blocks of a packed schedule."""
    return I[0]


@njit(cache=True, error_model="numpy", inline="always")
def block_args(F, I, k, e, ed, adf, o):
    """Block k of a packed schedule on flat e, ed, adf (N,), o (3 N,) = a_cmd, Kp, Kv.

    Returns (fuzzy, Fp, Ip, Fv, Iv, P, n, sp, sv, e_k, ed_k, ad_k, o_k): with ``fuzzy`` the
    caller runs the fused fuzzy kernel ``command_with`` on them (one call site for every
    block and for a shared scheduler: the kernel is compiled once), then :func:`block_end`.
    A ramp block is evaluated here (``RampScheduler.gains``) and returns fuzzy = False.
    Per-row fuzzy parameters: e_k, ed_k are the inputs scaled by the row's G1, G2 and the
    kernel runs on unit parameters (``FuzzyGainScheduler._row_gains``).
    """
    N = e.size
    Kp = o[N : 2 * N]
    Kv = o[2 * N :]
    n = I[1]
    h = 2 + _HEAD * k
    kind, s, t = I[h], I[h + 1] * n, I[h + 2] * n
    Fb = F[I[h + 3] : I[h + 4]]
    Ib = I[I[h + 5] : I[h + 6]]
    m = t - s
    w = np.empty(5 * m)  # the block's inputs (per row) and the kernel's output
    ok = w[2 * m :]
    if kind == BLOCK_RAMP:  # parameters per row (rows * n each) or shared (n each)
        L = Fb.size // 6
        for x in range(m):
            y = x if L == m else x % n
            r = Fb[y] * abs(e[s + x])
            r = 1.0 if r > 1.0 else r  # np.minimum(1, r), NaN kept
            lo = Fb[2 * L + y]
            Kp[s + x] = lo + (Fb[3 * L + y] - lo) * r
            r = Fb[L + y] * abs(ed[s + x])
            r = 1.0 if r > 1.0 else r
            lo = Fb[4 * L + y]
            Kv[s + x] = lo + (Fb[5 * L + y] - lo) * r
        z = F[:0]
        zi = I[:0]
        z0 = np.empty(0)  # no scratch (writable, as scratch()'s)
        sp = (z0, z0, z0, z0, z0)
        return False, z, zi, z, zi, z, n, sp, sp, e[s:t], ed[s:t], adf[s:t], ok
    if kind == BLOCK_FUSED:
        Fp, Ip, Fv, Iv, P, nj = _unpack(Fb, Ib)
        return True, Fp, Ip, Fv, Iv, P, n, scratch(Ip), scratch(Iv), e[s:t], ed[s:t], adf[s:t], ok
    # BLOCK_FUZZY_ROWS
    c = Fb.size - 6 * m
    Fp, Ip, Fv, Iv, P, nj = _unpack(Fb[:c], Ib)
    R = Fb[c:]
    es = w[:m]
    ds = w[m : 2 * m]
    for x in range(m):
        es[x] = R[x] * e[s + x]
        ds[x] = R[m + x] * ed[s + x]
    return True, Fp, Ip, Fv, Iv, P, n, scratch(Ip), scratch(Iv), es, ds, adf[s:t], ok


@lean(error_model="numpy", inline="always")
def block_end(F, I, k, ok, o):
    """Write the gains of fuzzy block k from the kernel's output ok (3 m,) into o (3 N,)."""
    N = o.size // 3
    n = I[1]
    h = 2 + _HEAD * k
    kind, s, t = I[h], I[h + 1] * n, I[h + 2] * n
    m = t - s
    if kind == BLOCK_FUSED:
        for x in range(m):
            o[N + s + x] = ok[m + x]
            o[2 * N + s + x] = ok[2 * m + x]
    elif kind == BLOCK_FUZZY_ROWS:  # K = K_min + (K_max - K_min) r
        Fb = F[I[h + 3] : I[h + 4]]
        R = Fb[Fb.size - 6 * m :]
        for x in range(m):
            lo = R[2 * m + x]
            o[N + s + x] = lo + (R[3 * m + x] - lo) * ok[m + x]
            lo = R[4 * m + x]
            o[2 * N + s + x] = lo + (R[5 * m + x] - lo) * ok[2 * m + x]


@lean(error_model="numpy", inline="always")
def blocks_accel(e, ed, adf, o):
    """a_cmd = a_d + Kv e' + Kp e (the CTC command of every block) into o[:N]."""
    N = e.size
    for j in range(N):
        o[j] = adf[j] + o[2 * N + j] * ed[j] + o[N + j] * e[j]
