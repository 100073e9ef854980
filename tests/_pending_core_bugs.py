"""Repros of core problems found while writing tests/test_core_*.py (not collected: leading _).

Run one with ``python -m pytest tests/_pending_core_bugs.py``; each test asserts the behaviour
the docstring of simulate_batch promises and fails today.
"""

from __future__ import annotations

import numpy as np

import puma_fuzzy as pf


def test_per_plant_vector_when_b_equals_n(puma):
    """simulate_batch documents Kp/Kv/kp_scale/kv_scale as "(n,), (B,) or (B, n)". With
    B == n (3 plants of the 3-joint Puma) a (B,) vector is silently read as per JOINT
    (batch.per_plant tests shape (n,) before (B,)): plant 0 gets scales 0.8/1.0/1.3 on its
    joints instead of 0.8 everywhere. Expected: either per plant, or an InputError asking
    for (B, n) when the shape is ambiguous (B == n)."""
    scale = np.array([0.8, 1.0, 1.3])
    res = pf.simulate_batch(
        [puma] * 3, pf.classical_ctc(puma), "paper", 0.01, 1e-3, kp_scale=scale, progress=False
    )
    # per plant: every joint of plant b has Kp = 300 * scale[b]; today row 0 is [240, 300, 390]
    np.testing.assert_allclose(res.Kp[0], 300.0 * np.repeat(scale[:, None], 3, axis=1))
