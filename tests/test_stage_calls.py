"""The narrow stage call: the kernel hands a stage one row of addresses and sizes.

``law_context`` / ``gains_context`` write the row; ``law_args`` / ``gain_args`` (compiled)
rebuild the arrays from it. Checked against the arrays themselves: every view has the shape
and the values of the array it names, and a write through it lands in that array.
"""

from __future__ import annotations

# ruff: noqa: E741
import numpy as np
from numba import njit

from puma_fuzzy.sim import stages


@njit
def _law_views(row):
    q, v, qd, vd, ad, g, F, I, dyn, tau = stages.law_args(stages.context_pointer(row.ctypes.data))
    ints, handles, Fv, Fc = dyn
    tau[:] = q + 2.0 * v  # written through the view
    return (q.copy(), v.copy(), qd.copy(), vd.copy(), ad.copy(), g.copy(), F.copy(), I.copy(),
            ints.copy(), handles.copy(), Fv.copy(), Fc.copy())  # fmt: skip


@njit
def _gain_views(row):
    e, ed, ad, F, I, g = stages.gain_args(stages.context_pointer(row.ctypes.data))
    g[e.size :] = 1.0  # written through the view (Kp, Kv)
    g[: e.size] = e - ed
    return e.copy(), ed.copy(), ad.copy(), F.copy(), I.copy()


def test_a_law_call_row_views_exactly_the_arrays_it_names(rng):
    B, n = 3, 4
    arrays = [rng.standard_normal((B, n)) for _ in range(5)]
    g = rng.standard_normal((3, B, n))
    F, I = rng.standard_normal(7), np.arange(5, dtype=np.int64) * 3
    dyn = (np.arange(5, dtype=np.int64), np.array([11, 12, 13], np.int64),
           rng.standard_normal((2, n)), rng.standard_normal((2, n)))  # fmt: skip
    tau = np.zeros((B, n))
    row = stages.law_context(*arrays, g, F, I, dyn, tau)
    assert row.shape == (stages.LAW_CONTEXT_SIZE,)
    got = _law_views(row)
    for want, view in zip([*arrays, g, F, I, *dyn], got, strict=True):
        np.testing.assert_array_equal(view, want)
    np.testing.assert_array_equal(tau, arrays[0] + 2.0 * arrays[1])


def test_a_gain_call_row_views_the_flat_arrays(rng):
    N = 6
    e, ed, ad = (rng.standard_normal(N) for _ in range(3))
    F, I = rng.standard_normal(4), np.array([2, 3], np.int64)
    g = np.zeros(3 * N)
    row = stages.gains_context(e, ed, ad, F, I, g)
    assert row.shape == (stages.GAINS_CONTEXT_SIZE,)
    for want, view in zip((e, ed, ad, F, I), _gain_views(row), strict=True):
        np.testing.assert_array_equal(view, want)
    np.testing.assert_array_equal(g, np.concatenate([e - ed, np.ones(2 * N)]))
