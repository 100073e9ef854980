"""Numba kernels of the Mamdani engine.

The public primitives (``fire``, ``defuzz``, ``table_value``, ``scratch``, the header slots)
are what other compiled code builds on (the gain scheduler's kernels in
:mod:`puma_fuzzy.control.scheduler_kernels`); the rest is internal to the engine.

A :class:`~puma_fuzzy.fuzzy.system.FuzzySystem` is compiled into two flat arrays: ``F``
(float64 data) and ``I`` (int64 header, sizes, offsets and index tables). Slot names
below index the header of ``I``; slots named ``F_*`` hold offsets into ``F``, ``O_*``
offsets into ``I``. Two arrays keep the numba dispatch cost of a call small (~0.2 us).

Status codes returned by the kernels: 0 ok, 1 non-finite input, 2 input outside its
universe (when clipping is off), 3 empty aggregate (no rule fired).

Kernels that allocate nothing and return no array are compiled without reference counts
(numba's ``_nrt=False``): the simulation calls them per joint and step, where the counts
of their array arguments cost more than their arithmetic.
"""

# F and I are the compiled float and int arrays throughout (named in the docstring).
# ruff: noqa: E741

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._lean import lean

# ---- header slots of I -------------------------------------------------------------
N_IN = 0  # number of input variables
N_SETS = 1  # total number of input sets (all variables)
N_RULES = 2
N_OUT = 3  # number of output sets K
AND_OP = 4  # 0 min, 1 product
METHOD = 5  # see METHODS
N_IV = 6  # number of elementary intervals of the output universe (exact centroid)
N_GRID = 7  # number of grid points (discretised methods)
CLIP = 8  # 1: clip inputs to their universe, 0: report status 2
HAS_EMPTY = 9  # 1: an empty aggregate returns F[F_EMPTY] instead of status 3
MAX_CAND = 10  # size of the candidate buffer of one interval
O_IN_SETOFF = 11  # first global set index of each input variable (n_in)
O_IN_NSETS = 12  # number of sets of each input variable (n_in)
O_KIND = 13  # 0 piecewise linear, 1 Gaussian (n_sets)
O_BPOFF = 14  # offset of each set's vertices in F[F_BPX:], F[F_BPY:] (n_sets)
O_BPN = 15  # number of vertices of each set (n_sets)
O_ANTE = 16  # rules x inputs: global set index or -1 (don't care)
O_CONS = 17  # consequent output-set index of each rule
O_ACTOFF = 18  # (n_iv + 1) offsets into O_ACT
O_ACT = 19  # output sets not identically zero on each elementary interval
F_IN_LO = 20
F_IN_HI = 21
F_BPX = 22
F_BPY = 23
F_RW = 24  # rule weights
F_IVX = 25  # n_iv + 1 interval boundaries
F_YA = 26  # n_iv x K: value of each output set at the left end (right limit)
F_YB = 27  # n_iv x K: value at the right end (left limit)
F_GRID = 28  # grid points
F_GMU = 29  # K x n_grid output memberships on the grid
F_EMPTY = 30  # value returned for an empty aggregate when HAS_EMPTY
O_IN_NIV = 31  # number of elementary intervals of each input universe (n_in)
O_IN_BND = 32  # offset in F of each input's interval boundaries (n_in)
O_IN_TAB = 33  # offset in F of each input's tables: ya, slope (niv x ns), point (niv+1 x ns)
F_YD = 34  # n_iv x K: slope of each output set per unit fraction of the interval
F_YINV = 35  # n_iv x K: 1 / slope (0 where the slope is 0)
O_IV0 = 36  # first elementary interval where each output set is not zero (K)
O_IV1 = 37  # one past the last such interval (K)
F_XS = 38  # n_iv: crossing of the two active lines as a fraction of the interval (0: none)
N_GAUSS = 39  # number of Gaussian input sets (0: skip their evaluation)
T_N = 40  # pieces of the tabulated u(x) of a one-input system (0: no table, see table.py)
F_TAB = 41  # offset in F of the table: x (n+1), 2 x area (n+1) and 2 x moment (n+1) at
#             those points, then per piece x_mid, 2/width, Aq[4], Sq[4] (u = Sq(t)/Aq(t))
T_STEP = 42  # largest power of two <= T_N - 1 (binary search; 0 for one piece)
HEADER = 43

METHODS = {"centroid": 0, "centroid_grid": 1, "bisector": 2, "mom": 3, "som": 4, "lom": 5}


@lean(error_model="numpy")
def _set_value(F, I, s, x):
    """mu_s(x) of global input set s (max of one-sided limits at vertical edges)."""
    off = I[I[O_BPOFF] + s]
    bx = I[F_BPX] + off
    if I[I[O_KIND] + s] == 1:
        d = (x - F[bx]) / F[bx + 1]
        return math.exp(-0.5 * d * d)
    by = I[F_BPY] + off
    n = I[I[O_BPN] + s]
    best = 0.0
    for j in range(n - 1):
        x0 = F[bx + j]
        x1 = F[bx + j + 1]
        if x >= x0 and x <= x1:
            y0 = F[by + j]
            y1 = F[by + j + 1]
            if x1 > x0:
                v = y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            else:
                v = max(y0, y1)
            if v > best:
                best = v
    return best


@lean(error_model="numpy")
def _prepare(F, I, X, i, x):
    """Copy row i of X into x, checking finiteness and clipping to the universes."""
    n_in = I[N_IN]
    for v in range(n_in):
        val = X[i, v]
        if not math.isfinite(val):
            return 1
        lo = F[I[F_IN_LO] + v]
        hi = F[I[F_IN_HI] + v]
        if val < lo or val > hi:
            if I[CLIP] == 0:
                return 2
            val = lo if val < lo else hi
        x[v] = val
    return 0


@lean(error_model="numpy")
def _fuzzify(F, I, v, x, mu):
    """Memberships of all sets of input v at x (inside the universe) into mu.

    The universe of v is split at every vertex of its piecewise-linear sets; on the
    interval [a, b) holding x each set is mu = y_a + slope (x - a). At a boundary the
    stored point value (max of the one-sided limits) is used. Gaussians are evaluated.
    """
    s0 = I[I[O_IN_SETOFF] + v]
    ns = I[I[O_IN_NSETS] + v]
    niv = I[I[O_IN_NIV] + v]
    bnd = I[I[O_IN_BND] + v]
    tab = I[I[O_IN_TAB] + v]
    iv = 0
    for j in range(1, niv):  # branch-free count of the boundaries <= x
        iv += x >= F[bnd + j]
    a = F[bnd + iv]
    if x == a or x == F[bnd + niv]:
        row = tab + 2 * niv * ns + (iv if x == a else niv) * ns
        for j in range(ns):
            mu[s0 + j] = F[row + j]
    else:
        ya = tab + iv * ns
        sl = tab + niv * ns + iv * ns
        dx = x - a
        for j in range(ns):
            mu[s0 + j] = F[ya + j] + F[sl + j] * dx
    if I[N_GAUSS] > 0:
        kind = I[O_KIND]
        for j in range(ns):
            if I[kind + s0 + j] == 1:
                mu[s0 + j] = _set_value(F, I, s0 + j, x)


@lean(error_model="numpy")
def fire(F, I, x, mu, W):
    """Fuzzify x into mu (all input sets) and fire the rules: W_k = max over rules -> k."""
    n_in = I[N_IN]
    for v in range(n_in):
        _fuzzify(F, I, v, x[v], mu)
    K = I[N_OUT]
    for k in range(K):
        W[k] = 0.0
    ante = I[O_ANTE]
    prod = I[AND_OP] == 1
    rw = I[F_RW]
    cons = I[O_CONS]
    for r in range(I[N_RULES]):
        st = 1.0
        for v in range(n_in):
            s = I[ante + r * n_in + v]
            if s >= 0:
                m = mu[s]
                if prod:
                    st *= m
                else:
                    st = m if m < st else st
        st *= F[rw + r]
        k = I[cons + r]
        wk = W[k]
        W[k] = st if st > wk else wk  # a select, not a branch (inputs are random)


@njit(cache=True, error_model="numpy", inline="always")
def _piece(t0, t1, f0, f1):
    """2 x area and 6 x first moment of the line through (t0, f0), (t1, f1).

    (The factors avoid two divisions per piece; the caller divides once at the end.)
    """
    w = t1 - t0
    return w * (f0 + f1), w * (f0 * (2.0 * t0 + t1) + f1 * (t0 + 2.0 * t1))


@njit(cache=True, error_model="numpy", inline="always")
def _cx(a, b):
    """Compare-exchange (a select each, no branch)."""
    return (a if a < b else b), (b if a < b else a)


@njit(cache=True, error_model="numpy", inline="always")
def _walk_small(F, I, W, iv, p0, p1, base, ya, yd, yi, act, xs, ivx):
    """2 x area and 6 x moment of A on an interval with one or two active sets.

    Branch-free: every candidate kink is clamped to [0, 1] (a misplaced one only adds a
    zero-width piece), a set with W = 0 contributes min(0, l) = 0, the static crossing
    of the two lines comes from the compiled tables, and the five candidates are sorted
    by a 9-comparator network. Inputs are random, so branches would be mispredicted.
    """
    a = F[ivx + iv]
    h = F[ivx + iv + 1] - a
    k1 = I[act + p0]
    w1 = W[k1]
    a1 = F[ya + base + k1]
    d1 = F[yd + base + k1]
    i1 = F[yi + base + k1]
    if p1 - p0 == 1:
        s = (w1 - a1) * i1
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        f0 = a1 if a1 < w1 else w1
        v = a1 + d1 * s
        fs = v if v < w1 else w1
        v = a1 + d1
        f1 = v if v < w1 else w1
        t = a + s * h
        ar0, mo0 = _piece(a, t, f0, fs)
        ar1, mo1 = _piece(t, a + h, fs, f1)
        return ar0 + ar1, mo0 + mo1
    k2 = I[act + p0 + 1]
    w2 = W[k2]
    a2 = F[ya + base + k2]
    d2 = F[yd + base + k2]
    i2 = F[yi + base + k2]
    c0 = (w1 - a1) * i1
    c1 = (w2 - a1) * i1
    c2 = (w1 - a2) * i2
    c3 = (w2 - a2) * i2
    c4 = F[xs + iv]
    c0 = 0.0 if c0 < 0.0 else (1.0 if c0 > 1.0 else c0)
    c1 = 0.0 if c1 < 0.0 else (1.0 if c1 > 1.0 else c1)
    c2 = 0.0 if c2 < 0.0 else (1.0 if c2 > 1.0 else c2)
    c3 = 0.0 if c3 < 0.0 else (1.0 if c3 > 1.0 else c3)
    c0, c1 = _cx(c0, c1)
    c3, c4 = _cx(c3, c4)
    c2, c4 = _cx(c2, c4)
    c2, c3 = _cx(c2, c3)
    c1, c4 = _cx(c1, c4)
    c0, c3 = _cx(c0, c3)
    c0, c2 = _cx(c0, c2)
    c1, c3 = _cx(c1, c3)
    c1, c2 = _cx(c1, c2)
    area = 0.0
    moment = 0.0
    s0 = 0.0
    v = a1 if a1 < w1 else w1
    u = a2 if a2 < w2 else w2
    f0 = v if v > u else u
    for j in range(6):
        if j == 0:
            s1 = c0
        elif j == 1:
            s1 = c1
        elif j == 2:
            s1 = c2
        elif j == 3:
            s1 = c3
        elif j == 4:
            s1 = c4
        else:
            s1 = 1.0
        v = a1 + d1 * s1
        v = v if v < w1 else w1
        u = a2 + d2 * s1
        u = u if u < w2 else w2
        f1 = v if v > u else u
        ar, mo = _piece(a + s0 * h, a + s1 * h, f0, f1)
        area += ar
        moment += mo
        s0 = s1
        f0 = f1
    return area, moment


@lean(error_model="numpy")
def _walk(F, I, W, cand, emit, vx, vy):
    """Exact area and first moment of A(y) = max_k min(W_k, mu_k(y)).

    On each elementary interval [a, b] (between consecutive vertices of the output sets)
    every mu_k is one line l_k, so A is linear between the points where some l_k meets
    some level W_j or two lines cross; those points are found, sorted, and each linear
    piece is integrated analytically:
    int f = h (f0 + f1) / 2, int y f = h (f0 (2 t0 + t1) + f1 (t0 + 2 t1)) / 6.
    Returns (2 x area, 6 x moment, n vertices): centroid = moment6 / (3 area2).
    With ``emit`` the vertices of A are written to vx, vy (their count is returned).
    ``cand`` is scratch of size I[MAX_CAND] + 4 K.
    """
    K = I[N_OUT]
    ivx = I[F_IVX]
    ya = I[F_YA]
    yd = I[F_YD]
    actoff = I[O_ACTOFF]
    act = I[O_ACT]
    mc = I[MAX_CAND]
    la_ = mc  # compact lists of the live sets of one interval: value at a, slope, level
    d_ = mc + K
    w_ = mc + 2 * K
    i_ = mc + 3 * K
    yi = I[F_YINV]
    area = 0.0
    moment = 0.0
    nv = 0
    # only the intervals spanned by the supports of the fired sets can hold area
    lo_iv = I[N_IV]
    hi_iv = 0
    if emit:
        lo_iv = 0
        hi_iv = I[N_IV]
    else:
        for k in range(K):
            if W[k] > 0.0:
                v0 = I[I[O_IV0] + k]
                v1 = I[I[O_IV1] + k]
                if v0 < lo_iv:
                    lo_iv = v0
                if v1 > hi_iv:
                    hi_iv = v1
    xs = I[F_XS]
    for iv in range(lo_iv, hi_iv):
        p0 = I[actoff + iv]
        p1 = I[actoff + iv + 1]
        base = iv * K
        if not emit and p1 - p0 <= 2:
            ar, mo = _walk_small(F, I, W, iv, p0, p1, base, ya, yd, yi, act, xs, ivx)
            area += ar
            moment += mo
            continue
        m = 0
        for p in range(p0, p1):
            k = I[act + p]
            w = W[k]
            if w > 0.0:
                # drop k if another live set is >= it on the whole interval with a level
                # >= W_k (ties: keep the lower index): min(W_k, l_k) is then never on top
                la = F[ya + base + k]
                lb = la + F[yd + base + k]
                dominated = False
                for q in range(p0, p1):
                    j = I[act + q]
                    wj = W[j]
                    if j == k or wj < w or (wj == w and j > k):
                        continue
                    ja = F[ya + base + j]
                    if ja >= la and ja + F[yd + base + j] >= lb:
                        dominated = True
                        break
                if dominated:
                    continue
                cand[la_ + m] = la
                cand[d_ + m] = lb - la
                cand[w_ + m] = w
                cand[i_ + m] = F[yi + base + k]
                m += 1
        a = F[ivx + iv]
        b = F[ivx + iv + 1]
        if m == 0:
            if emit:
                vx[nv] = a
                vy[nv] = 0.0
                vx[nv + 1] = b
                vy[nv + 1] = 0.0
                nv += 2
            continue
        h = b - a
        if m == 1 and not emit:
            # A = min(w, la + d s): at most one kink
            la = cand[la_]
            d = cand[d_]
            w = cand[w_]
            fa = la if la < w else w
            lb = la + d
            fb = lb if lb < w else w
            if d != 0.0:
                s = (w - la) * cand[i_]
                if s > 0.0 and s < 1.0:
                    tm = a + s * h
                    ar, mo = _piece(a, tm, fa, w)
                    area += ar
                    moment += mo
                    ar, mo = _piece(tm, b, w, fb)
                    area += ar
                    moment += mo
                    continue
            ar, mo = _piece(a, b, fa, fb)
            area += ar
            moment += mo
            continue
        # candidate kinks, as fractions s in (0, 1) of the interval
        nc = 0
        for q in range(m):
            if cand[d_ + q] == 0.0:
                continue
            inv = cand[i_ + q]
            la = cand[la_ + q]
            for r in range(m):
                s = (cand[w_ + r] - la) * inv
                if s > 0.0 and s < 1.0:
                    cand[nc] = s
                    nc += 1
            # where two live lines cross, the top one may change
            for r in range(q + 1, m):
                dd = cand[d_ + q] - cand[d_ + r]
                if dd != 0.0:
                    s = (cand[la_ + r] - la) / dd
                    if s > 0.0 and s < 1.0:
                        cand[nc] = s
                        nc += 1
        # insertion sort, then append the right end
        for c in range(1, nc):
            key = cand[c]
            j = c - 1
            while j >= 0 and cand[j] > key:
                cand[j + 1] = cand[j]
                j -= 1
            cand[j + 1] = key
        cand[nc] = 1.0
        f0 = 0.0
        for q in range(m):
            la = cand[la_ + q]
            w = cand[w_ + q]
            v = la if la < w else w
            if v > f0:
                f0 = v
        t0 = a
        if emit:
            vx[nv] = t0
            vy[nv] = f0
            nv += 1
        for c in range(nc + 1):
            s1 = cand[c]
            f1 = 0.0
            for q in range(m):
                v = cand[la_ + q] + cand[d_ + q] * s1
                w = cand[w_ + q]
                v = v if v < w else w
                if v > f1:
                    f1 = v
            t1 = a + s1 * h if c < nc else b
            if f0 != 0.0 or f1 != 0.0:
                ar, mo = _piece(t0, t1, f0, f1)
                area += ar
                moment += mo
            if emit:
                vx[nv] = t1
                vy[nv] = f1
                nv += 1
            t0 = t1
            f0 = f1
    return area, moment, nv


@lean(error_model="numpy")
def _grid_aggregate(F, I, W, agg):
    """agg[g] = max_k min(W_k, mu_k(y_g)) on the grid."""
    G = I[N_GRID]
    gmu = I[F_GMU]
    for g in range(G):
        agg[g] = 0.0
    for k in range(I[N_OUT]):
        w = W[k]
        if w <= 0.0:
            continue
        base = gmu + k * G
        for g in range(G):
            m = F[base + g]
            v = m if m < w else w
            if v > agg[g]:
                agg[g] = v


@lean(error_model="numpy")
def _defuzz_grid(F, I, W, agg):
    """Discretised defuzzification of the sampled aggregate (scikit-fuzzy's reading).

    Centroid and bisector treat the samples as a polyline (as ``skfuzzy.defuzz``);
    mom/som/lom use the samples equal to the maximum. Returns (value, status).
    """
    _grid_aggregate(F, I, W, agg)
    G = I[N_GRID]
    y = I[F_GRID]
    method = I[METHOD]
    if method == 1 or method == 2:
        area = 0.0
        moment = 0.0
        for g in range(G - 1):
            f0 = agg[g]
            f1 = agg[g + 1]
            if f0 == 0.0 and f1 == 0.0:
                continue
            t0 = F[y + g]
            t1 = F[y + g + 1]
            wdt = t1 - t0
            area += 0.5 * wdt * (f0 + f1)
            moment += wdt * (f0 * (2.0 * t0 + t1) + f1 * (t0 + 2.0 * t1)) / 6.0
        if area <= 0.0:
            return math.nan, 3
        if method == 1:
            return moment / area, 0
        half = 0.5 * area
        acc = 0.0
        for g in range(G - 1):
            f0 = agg[g]
            f1 = agg[g + 1]
            if f0 == 0.0 and f1 == 0.0:
                continue
            t0 = F[y + g]
            t1 = F[y + g + 1]
            seg = 0.5 * (t1 - t0) * (f0 + f1)
            if acc + seg >= half:
                sub = half - acc
                if f0 == f1:
                    return t0 + sub / f0, 0
                m = (f1 - f0) / (t1 - t0)
                disc = f0 * f0 + 2.0 * m * sub
                if disc < 0.0:
                    disc = 0.0
                return t0 + 2.0 * sub / (f0 + math.sqrt(disc)), 0
            acc += seg
        return F[y + G - 1], 0
    top = 0.0
    for g in range(G):
        if agg[g] > top:
            top = agg[g]
    if top <= 0.0:
        return math.nan, 3
    total = 0.0
    count = 0
    first = 0.0
    last = 0.0
    for g in range(G):
        if agg[g] == top:
            if count == 0:
                first = F[y + g]
            last = F[y + g]
            total += F[y + g]
            count += 1
    if method == 3:
        return total / count, 0
    if method == 4:
        return first, 0
    return last, 0


@lean(error_model="numpy")
def defuzz(F, I, W, cand, agg):
    """Crisp output from the output strengths W; returns (value, status)."""
    if I[METHOD] == 0:
        area2, moment6, _ = _walk(F, I, W, cand, False, cand, cand)
        if area2 > 0.0:
            return moment6 / (3.0 * area2), 0
        val, st = math.nan, 3
    else:
        val, st = _defuzz_grid(F, I, W, agg)
    if st == 3 and I[HAS_EMPTY] == 1:
        return F[I[F_EMPTY]], 0
    return val, st


@lean(error_model="numpy", inline="always")
def table_value(F, I, x):
    """u(x) of a tabulated one-input system (x inside the universe); (value, status).

    Piece i = [x_i, x_(i+1)) is found by a branch-free binary search; at a piece boundary
    the stored exact point values are used, inside u = Sq(t) / Aq(t) (Horner, t in
    [-1, 1]). Aq <= 0 is an empty aggregate, handled as in ``_defuzz``.
    """
    n = I[T_N]
    tb = I[F_TAB]
    i = 0
    step = I[T_STEP]
    while step > 0:
        j = i + step
        ok = (j < n) & (F[tb + j] <= x)
        i = j if ok else i
        step >>= 1
    if x == F[tb + i] or x >= F[tb + n]:
        p = i if x == F[tb + i] else n
        a = F[tb + n + 1 + p]
        s = F[tb + 2 * n + 2 + p]
    else:
        c = tb + 3 * n + 3 + 10 * i
        t = (x - F[c]) * F[c + 1]
        a = F[c + 2] + t * (F[c + 3] + t * (F[c + 4] + t * F[c + 5]))
        s = F[c + 6] + t * (F[c + 7] + t * (F[c + 8] + t * F[c + 9]))
    if a > 0.0:
        return s / a, 0
    if I[HAS_EMPTY] == 1:
        return F[I[F_EMPTY]], 0
    return math.nan, 3


@njit(cache=True, error_model="numpy")
def walk_many(F, I, W, out):
    """out[i] = (2 x area, 6 x moment) of the exact aggregate for strengths W[i] (build)."""
    cand = np.empty(I[MAX_CAND] + 4 * I[N_OUT])
    for i in range(W.shape[0]):
        a, m, _ = _walk(F, I, W[i], cand, False, cand, cand)
        out[i, 0] = a
        out[i, 1] = m


@lean(error_model="numpy", inline="always")
def scratch_size(I):
    """Floats of :func:`scratch` for the system I."""
    return I[N_IN] + max(I[N_SETS], 1) + I[N_OUT] + I[MAX_CAND] + 4 * I[N_OUT] + max(I[N_GRID], 1)


@lean(error_model="numpy", inline="always")
def scratch_in(buf, I):
    """:func:`scratch` as views of buf (>= scratch_size(I) floats), without reference counts.

    For callers compiled without them too (numba's ``_nrt=False``); numba refuses to return
    these views to a reference-counted caller.
    """
    n1 = I[N_IN]
    n2 = n1 + max(I[N_SETS], 1)
    n3 = n2 + I[N_OUT]
    n4 = n3 + I[MAX_CAND] + 4 * I[N_OUT]
    n5 = n4 + max(I[N_GRID], 1)
    return buf[:n1], buf[n1:n2], buf[n2:n3], buf[n3:n4], buf[n4:n5]


@njit(cache=True, error_model="numpy")
def scratch(I):
    """Work arrays x, mu, W, cand, agg (views of one allocation)."""
    n1 = I[N_IN]
    n2 = n1 + max(I[N_SETS], 1)
    n3 = n2 + I[N_OUT]
    n4 = n3 + I[MAX_CAND] + 4 * I[N_OUT]
    n5 = n4 + max(I[N_GRID], 1)
    buf = np.empty(n5)
    return buf[:n1], buf[n1:n2], buf[n2:n3], buf[n3:n4], buf[n4:n5]


@njit(cache=True, error_model="numpy")
def _evaluate_range(F, I, X, out, start, stop):
    x, mu, W, cand, agg = scratch(I)
    for i in range(start, stop):
        st = _prepare(F, I, X, i, x)
        if st != 0:
            return st, i
        if I[T_N] > 0:
            val, st = table_value(F, I, x[0])
        else:
            fire(F, I, x, mu, W)
            val, st = defuzz(F, I, W, cand, agg)
        if st != 0:
            return st, i
        out[i] = val
    return 0, -1


@njit(cache=True, error_model="numpy")
def evaluate_serial(F, I, X, out):
    """out[i] = FIS(X[i]) for X of shape (N, n_in); returns (status, first bad row)."""
    return _evaluate_range(F, I, X, out, 0, X.shape[0])


@njit(cache=True, parallel=True, error_model="numpy")
def evaluate_parallel(F, I, X, out, n_chunks):
    """Run evaluate_serial on n_chunks slices of the samples over the numba threads."""
    N = X.shape[0]
    status = np.zeros(n_chunks, dtype=np.int64)
    where = np.full(n_chunks, -1, dtype=np.int64)
    for c in prange(n_chunks):
        st, i = _evaluate_range(F, I, X, out, c * N // n_chunks, (c + 1) * N // n_chunks)
        status[c] = st
        where[c] = i
    for c in range(n_chunks):
        if status[c] != 0:
            return status[c], where[c]
    return 0, -1


@njit(cache=True, error_model="numpy")
def inspect(F, I, X, mu_out, w_rules, W_out):
    """Memberships (N, n_sets), rule strengths (N, n_rules), output strengths (N, K)."""
    x, mu, W, cand, agg = scratch(I)
    n_in = I[N_IN]
    ante = I[O_ANTE]
    prod = I[AND_OP] == 1
    for i in range(X.shape[0]):
        st = _prepare(F, I, X, i, x)
        if st != 0:
            return st, i
        fire(F, I, x, mu, W)
        for s in range(I[N_SETS]):
            mu_out[i, s] = mu[s]
        for k in range(I[N_OUT]):
            W_out[i, k] = W[k]
        for r in range(I[N_RULES]):
            st_r = 1.0
            for v in range(n_in):
                s = I[ante + r * n_in + v]
                if s >= 0:
                    m = mu[s]
                    if prod:
                        st_r *= m
                    elif m < st_r:
                        st_r = m
            w_rules[i, r] = st_r * F[I[F_RW] + r]
    return 0, -1


@njit(cache=True, error_model="numpy")
def aggregate_vertices(F, I, W, vx, vy):
    """Vertices of the exact piecewise-linear aggregate for strengths W; returns count."""
    cand = np.empty(I[MAX_CAND] + 4 * I[N_OUT])
    _, _, nv = _walk(F, I, W, cand, True, vx, vy)
    return nv


@lean(error_model="numpy")
def aggregate_grid(F, I, W, agg):
    """Aggregate sampled on the compiled grid (the samples the grid methods use)."""
    _grid_aggregate(F, I, W, agg)
