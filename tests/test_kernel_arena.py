"""The kernel's arena: its views start on cache lines, do not overlap, and it refuses overflow."""

from __future__ import annotations

import numpy as np
import pytest

from puma_fuzzy.sim.kernel import Arena


def test_views_are_zeroed_contiguous_line_aligned_and_disjoint():
    arena = Arena(200)
    shapes = [(1, 3), (3, 1, 3), (2, 5), (6, 1, 3)]
    views = [arena.take(s) for s in shapes]
    for v, s in zip(views, shapes, strict=True):
        assert v.shape == s and v.flags.c_contiguous and v.dtype == np.float64
        assert v.ctypes.data % 64 == 0
        assert not v.any()
    spans = sorted((v.ctypes.data, v.ctypes.data + v.nbytes) for v in views)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:], strict=False))
    for i, v in enumerate(views):  # writing one leaves the others as they were
        v[...] = i + 1
    assert all((v == i + 1).all() for i, v in enumerate(views))


def test_a_full_arena_raises():
    arena = Arena(16)
    arena.take((2, 4))
    with pytest.raises(MemoryError, match="arena"):
        arena.take((4, 5))
