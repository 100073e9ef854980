"""Exact tabulation of one-input Mamdani systems: u(x) = S(x) / A(x), piecewise polynomial.

For one input x, piecewise-linear sets, min implication, max aggregation and the exact
centroid, the area A(x) = int A(y; x) dy and the moment S(x) = int y A(y; x) dy are
polynomials in x of degree <= 2 and <= 3 on every x-interval where

- every rule strength w_r(x) = weight_r mu_r(x) is linear (between input-set vertices),
- no two strengths cross (w_r = w_q), so every level W_k(x) = max_r w_r(x) is linear,
- no strength crosses a level that changes the shape of the aggregate: the value of any
  output set at any output vertex (both one-sided limits), the value where two output
  sets cross inside an elementary output interval, 0 and 1.

There the y-breakpoints of the aggregate (fixed vertices and crossings mu_k(y) = W_j(x))
move linearly in x and keep their order, so each linear piece of A(y; x) integrates to a
polynomial in x (width x value: degree 2; width x value x position: degree 3).

:func:`build_table` finds those x-critical points, then on every piece fits cubics (least
squares at 8 Chebyshev nodes) to samples of the exact kernel ``_walk`` and checks them at
7 more points; a piece that does not reproduce the kernel to ``TOL`` is bisected (depth
<= ``MAX_DEPTH``), and if that fails too the system keeps the general kernel. Where the
aggregate vanishes at a piece end (no rule fires there), the factor (1 + t) or (1 - t)
is divided out of A and S so that u = S/A keeps full precision next to the empty point.
At piece boundaries the exact point values of the kernel are stored (vertical edges of
input sets make u jump there).

Cost bound: the number of candidate points grows with (live rules per input interval) x
(levels), and the levels with the output sets' vertices and crossings, so a system of many
irregular sets can have 10^5 pieces (minutes of fitting). :func:`build` therefore counts the
candidates first (:func:`candidate_count`, cheap) and the pieces next, and estimates the
kernel work of the fit (pieces x samples x output intervals); beyond :data:`MAX_CANDIDATES`,
:data:`MAX_PIECES` or :data:`MAX_WORK` it gives up before spending the time and the system
keeps the general exact kernel (same values; ``FuzzySystem.tabulated`` is False and
``FuzzySystem.tabulation`` says why). Construction stays below about 0.5 s either way.
"""

# F and I are a system's compiled float and int arrays (see kernels.py).
# ruff: noqa: E741

from __future__ import annotations

import math

import numpy as np

from . import kernels as K

#: accepted deviation of the fitted u from the exact kernel, relative to the output span
TOL = 1e-13
#: bisection depth cap for pieces that fail the check (width >= span / 2^MAX_DEPTH)
MAX_DEPTH = 40
#: more candidate x-points than this (counted before they are solved for): general kernel
MAX_CANDIDATES = 2_000_000
#: more pieces than this: give up and keep the general kernel
MAX_PIECES = 20000
#: more kernel work than this (sampled points x output intervals, about 0.1 us each on the
#: test machine, bisection rounds included): give up and keep the general kernel
MAX_WORK = 4_000_000

_NODES = np.cos(np.pi * (np.arange(8) + 0.5) / 8)  # Chebyshev nodes in (-1, 1)
_CHECK = np.array([-1 + 1e-7, -0.8, -0.45, 0.1, 0.37, 0.7, 1 - 1e-7])
_SAMPLES = np.concatenate([_NODES, _CHECK])


def eligible(system) -> bool:
    """Tell whether the tabulated path is exact for ``system``.

    One input, exact centroid, piecewise-linear input and output sets.
    """
    return (
        system.n_inputs == 1
        and system.n_points is None
        and system.defuzzification == "centroid"
        and all(mf.piecewise_linear for mf in system.inputs[0].sets.values())
        and all(mf.piecewise_linear for mf in system.output.sets.values())
    )


def _input_lines(F, I):
    """Input-0 elementary intervals and per-set lines: bounds (n+1,), y_a, slope (n, ns)."""
    niv = int(I[I[K.O_IN_NIV]])
    ns = int(I[I[K.O_IN_NSETS]])
    bnd = int(I[I[K.O_IN_BND]])
    tab = int(I[I[K.O_IN_TAB]])
    bounds = np.array(F[bnd : bnd + niv + 1])
    ya = np.array(F[tab : tab + niv * ns]).reshape(niv, ns)
    sl = np.array(F[tab + niv * ns : tab + 2 * niv * ns]).reshape(niv, ns)
    return bounds, ya, sl


def _levels(F, I):
    """Strength values at which the shape of the aggregate can change (see module doc)."""
    n_iv = int(I[K.N_IV])
    Kn = int(I[K.N_OUT])
    ya = np.array(F[I[K.F_YA] : I[K.F_YA] + n_iv * Kn]).reshape(n_iv, Kn)
    yb = np.array(F[I[K.F_YB] : I[K.F_YB] + n_iv * Kn]).reshape(n_iv, Kn)
    vals = [ya.ravel(), yb.ravel(), np.array([0.0, 1.0])]
    k1, k2 = np.triu_indices(Kn, 1)
    da = ya[:, k1] - ya[:, k2]  # (n_iv, pairs): where two output sets cross on an interval
    db = yb[:, k1] - yb[:, k2]
    cross = da * db < 0
    s = da[cross] / (da[cross] - db[cross])
    y0 = ya[:, k1][cross]
    vals.append(y0 + (yb[:, k1][cross] - y0) * s)
    lv = np.unique(np.concatenate(vals))
    return lv[(lv >= 0.0) & (lv <= 1.0)]


def _rule_lines(system, ya, sl):
    """Per rule: input-set column, consequent, weight (one-input system)."""
    names = system.inputs[0].set_names
    out_names = system.output.set_names
    cols = np.array([names.index(r.antecedent[system.inputs[0].name]) for r in system.rules])
    cons = np.array([out_names.index(r.consequent) for r in system.rules])
    wts = np.array([r.weight for r in system.rules])
    return cols, cons, wts


def _live_lines(i, bounds, ya, sl, cols, wts):
    """Strength lines w_r = c + d (x - a) on input interval i of the rules not zero there.

    A rule identically zero on the interval adds no event: where another strength meets
    it, that strength crosses the level 0, which is a candidate already.
    """
    a, b = bounds[i], bounds[i + 1]
    c = wts * np.minimum(ya[i, cols], 1.0)  # w_r(a+)
    d = wts * sl[i, cols]  # dw_r/dx
    live = (c > 0) | (c + d * (b - a) > 0)
    return c[live], d[live]


def candidate_count(system, F, I) -> int:
    """Count the candidate x-points :func:`critical_points` would solve for (no solving).

    Per input interval: (live rules with a slope) x (levels) + (live rules)^2 / 2.
    """
    bounds, ya, sl = _input_lines(F, I)
    cols, _, wts = _rule_lines(system, ya, sl)
    n_levels = len(_levels(F, I))
    total = len(bounds)
    for i in range(len(bounds) - 1):
        c, d = _live_lines(i, bounds, ya, sl, cols, wts)
        total += int(np.count_nonzero(d)) * n_levels + len(c) * (len(c) - 1) // 2
    return total


def critical_points(system, F, I) -> np.ndarray:
    """Sorted x-critical points of ``system`` (universe ends and input vertices included)."""
    bounds, ya, sl = _input_lines(F, I)
    cols, _, wts = _rule_lines(system, ya, sl)
    levels = _levels(F, I)
    lo, hi = bounds[0], bounds[-1]
    pts = [bounds]
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        c, d = _live_lines(i, bounds, ya, sl, cols, wts)
        cand = []
        # w_r = level
        nz = d != 0
        cand.append((a + (levels[None, :] - c[nz, None]) / d[nz, None]).ravel())
        # w_r = w_q (each pair once)
        r1, r2 = np.triu_indices(len(c), 1)
        dd = d[r1] - d[r2]
        ok = dd != 0
        cand.append(a + (c[r2][ok] - c[r1][ok]) / dd[ok])
        x = np.concatenate(cand)
        pts.append(x[(x > a) & (x < b)])
    x = np.unique(np.concatenate(pts))
    # merge rounding duplicates (the same event computed two ways): points closer than tol
    # form a group, represented by its first input vertex if it has one, else its first point
    tol = 1e-12 * (hi - lo)
    start = np.concatenate([[True], np.diff(x) > tol])
    gid = np.cumsum(start) - 1
    keep = x[start].copy()
    vx = np.flatnonzero(np.isin(x, bounds))
    groups, first = np.unique(gid[vx], return_index=True)
    keep[groups] = x[vx[first]]
    keep[0], keep[-1] = lo, hi
    return keep


def _strengths_at(system, F, I, x, side):
    """Output strengths W (N, K) at x from the input lines; side +1 right, -1 left limit."""
    bounds, ya, sl = _input_lines(F, I)
    cols, cons, wts = _rule_lines(system, ya, sl)
    Kn = int(I[K.N_OUT])
    if side > 0:
        iv = np.clip(np.searchsorted(bounds, x, side="right") - 1, 0, len(bounds) - 2)
    else:
        iv = np.clip(np.searchsorted(bounds, x, side="left") - 1, 0, len(bounds) - 2)
    mu = ya[iv][:, cols] + sl[iv][:, cols] * (x - bounds[iv])[:, None]
    w = wts * np.minimum(mu, 1.0)
    W = np.zeros((len(x), Kn))
    for r in range(len(cons)):
        W[:, cons[r]] = np.maximum(W[:, cons[r]], w[:, r])
    W[W < 1e-14] = 0.0  # rounding of y_a + slope (x - a) at a set's foot (~1e-16)
    return W


def _oracle(F, I, W):
    out = np.empty((W.shape[0], 2))
    K.walk_many(F, I, np.ascontiguousarray(W), out)
    return out[:, 0], out[:, 1] / 3.0  # 2 x area, 2 x moment: u = second / first


def _point_values(F, I, x):
    """Exact (2 x area, 2 x moment) at the points x (point values, as evaluate sees x)."""
    X = np.ascontiguousarray(x.reshape(-1, 1))
    N = X.shape[0]
    mu = np.empty((N, int(I[K.N_SETS])))
    wr = np.empty((N, int(I[K.N_RULES])))
    W = np.empty((N, int(I[K.N_OUT])))
    st, _ = K.inspect(F, I, X, mu, wr, W)
    if st != 0:  # pragma: no cover - points are inside the universe
        raise RuntimeError(f"inspect failed with status {st}")
    return _oracle(F, I, W)


def _fit_pieces(system, F, I, xa, xb, span):
    """Fit every piece [xa_i, xb_i]; return coefficients (n, 10) and a pass mask (n,)."""
    n = len(xa)
    xm = 0.5 * (xa + xb)
    hh = 0.5 * (xb - xa)
    xs = xm[:, None] + hh[:, None] * _SAMPLES[None, :]
    xs = np.clip(xs, xa[:, None], xb[:, None])
    A, S = _point_values(F, I, xs.ravel())
    A = A.reshape(n, -1)
    S = S.reshape(n, -1)
    Al, _ = _oracle(F, I, _strengths_at(system, F, I, xa, +1))
    Ar, _ = _oracle(F, I, _strengths_at(system, F, I, xb, -1))
    ih = np.where(hh > 0, 1.0 / np.where(hh > 0, hh, 1.0), 0.0)
    t = (xs - xm[:, None]) * ih[:, None]  # as the kernel computes it
    fac = (1.0 + t) ** (Al[:, None] == 0) * (1.0 - t) ** (Ar[:, None] == 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        Aq = np.where(fac > 0, A / fac, 0.0)
        Sq = np.where(fac > 0, S / fac, 0.0)
    nn = len(_NODES)
    Vt = t[:, :, None] ** np.arange(4)[None, None, :]  # (n, samples, 4)
    Vn = Vt[:, :nn]
    G = np.einsum("nsi,nsj->nij", Vn, Vn)
    ca = np.linalg.solve(G, np.einsum("nsi,ns->ni", Vn, Aq[:, :nn])[..., None])[..., 0]
    cs = np.linalg.solve(G, np.einsum("nsi,ns->ni", Vn, Sq[:, :nn])[..., None])[..., 0]
    empty = (A == 0.0).all(axis=1)
    ca[empty] = 0.0
    cs[empty] = 0.0
    Afit = np.einsum("nsi,ni->ns", Vt, ca)
    Sfit = np.einsum("nsi,ni->ns", Vt, cs)
    with np.errstate(divide="ignore", invalid="ignore"):
        u_fit = np.where(Afit > 0, Sfit / Afit, np.nan)
        u_ref = np.where(A > 0, S / A, np.nan)
    same_empty = (Afit > 0) == (A > 0)
    # weighted by A / max A: next to an empty point the kernel's own u loses precision
    # (its absolute error ~1e-17 in A), while the fit of Aq, Sq keeps it (factor division)
    scale = np.maximum(np.abs(A).max(axis=1, keepdims=True), 1e-300)
    du = np.where(A > 0, np.abs(u_fit - u_ref) * A / scale, 0.0)
    dA = np.abs(Afit * fac - A) / scale
    ok = same_empty.all(axis=1) & (du <= TOL * span).all(axis=1) & (dA <= 1e-11).all(axis=1)
    ok |= empty
    coef = np.column_stack([xm, ih, ca, cs])
    return coef, ok


def build_table(system, F, I) -> np.ndarray | None:
    """Table of the exact u(x) of a one-input system, laid out as ``kernels`` reads it.

    Returns None when it cannot be built within the budget (then the general kernel stays in
    use); :func:`build` also says why.
    """
    return build(system, F, I)[0]


def build(system, F, I) -> tuple[np.ndarray | None, str]:
    """Return (table or None, a sentence saying what was done and why)."""
    lo, hi = system.output.universe
    span = hi - lo
    x_lo, x_hi = system.inputs[0].universe
    fallback = "general exact kernel: "
    n_cand = candidate_count(system, F, I)
    if n_cand > MAX_CANDIDATES:
        return None, (
            f"{fallback}{n_cand} candidate breakpoints exceed MAX_CANDIDATES = "
            f"{MAX_CANDIDATES} (puma_fuzzy.fuzzy.table); too many irregular sets to tabulate"
        )
    pts = critical_points(system, F, I)
    n_iv = max(int(I[K.N_IV]), 1)
    per_piece = (len(_SAMPLES) + 2) * n_iv
    if len(pts) - 1 > MAX_PIECES or (len(pts) - 1) * per_piece > MAX_WORK:
        return None, (
            f"{fallback}{len(pts) - 1} pieces (fit work {(len(pts) - 1) * per_piece:.3g}) "
            f"exceed MAX_PIECES = {MAX_PIECES} or MAX_WORK = {MAX_WORK:g} "
            "(puma_fuzzy.fuzzy.table)"
        )
    pending = [(pts[i], pts[i + 1], 0) for i in range(len(pts) - 1)]
    done: list[tuple[float, float, np.ndarray]] = []
    work = 0
    while pending:
        xa = np.array([p[0] for p in pending])
        xb = np.array([p[1] for p in pending])
        work += len(pending) * per_piece
        coef, ok = _fit_pieces(system, F, I, xa, xb, span)
        nxt = []
        for (a, b, depth), c, good in zip(pending, coef, ok, strict=True):
            if good:
                done.append((a, b, c))
                continue
            m = 0.5 * (a + b)
            if depth >= MAX_DEPTH or not (a < m < b):
                return None, f"{fallback}a piece near x = {a:.6g} does not fit to TOL = {TOL:g}"
            nxt += [(a, m, depth + 1), (m, b, depth + 1)]
        if len(done) + len(nxt) > MAX_PIECES or work + len(nxt) * per_piece > MAX_WORK:
            return None, (
                f"{fallback}bisecting pieces that do not fit would exceed MAX_PIECES = "
                f"{MAX_PIECES} or MAX_WORK = {MAX_WORK:g} (puma_fuzzy.fuzzy.table)"
            )
        pending = nxt
    done.sort(key=lambda p: p[0])
    xs = np.array([p[0] for p in done] + [done[-1][1]])
    if xs[0] != x_lo or xs[-1] != x_hi:  # pragma: no cover - construction invariant
        raise RuntimeError("tabulation does not span the input universe")
    Apt, Spt = _point_values(F, I, xs)
    coef = np.stack([p[2] for p in done])
    return np.concatenate([xs, Apt, Spt, coef.ravel()]), f"table of {len(done)} pieces"


def attach(F, I, table):
    """Return (F, I) with ``table`` appended and the header slots set."""
    n = (len(table) - 3) // 13
    F2 = np.concatenate([F, table])
    I2 = np.array(I)
    I2[K.T_N] = n
    I2[K.F_TAB] = F.size
    I2[K.T_STEP] = 0 if n < 2 else 1 << int(math.floor(math.log2(n - 1)))
    F2.setflags(write=False)
    I2.setflags(write=False)
    return F2, I2


def breakpoints(F, I) -> np.ndarray | None:
    """Piece boundaries of an attached table (None without a table)."""
    n = int(I[K.T_N])
    if n == 0:
        return None
    tb = int(I[K.F_TAB])
    out = np.array(F[tb : tb + n + 1])
    out.setflags(write=False)
    return out
