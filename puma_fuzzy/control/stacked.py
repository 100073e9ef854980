"""Controllers or gain schedulers side by side in one batch: block i of rows runs part i.

For candidates that cannot share one vectorised object (e.g. fuzzy systems of different
shapes):

- ``StackedScheduler([s0, s1], sizes=[4, 4])``: rows 0..3 take their gains from ``s0``,
  rows 4..7 from ``s1``; the CTC around it still makes one inverse-dynamics call per update
  (the cheap way when only the schedule differs).
- ``StackedController([c0, c1], sizes=[4, 4])``: any controllers, each block with its own
  model rows, per-row parameters and saturation; one call per block per control update.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from .base import Controller, GainScheduler

__all__ = ["StackedController", "StackedScheduler"]


def _blocks(parts: Sequence[Any], given: Sequence[int] | None, what: str) -> tuple[int, ...]:
    """Check the block sizes (default each part's ``n_rows``); return them."""
    sizes: list[Any] = [getattr(p, "n_rows", None) for p in parts] if given is None else list(given)
    if len(sizes) != len(parts):
        raise ConfigurationError(f"{len(parts)} {what}s but {len(sizes)} sizes; give one per part")
    for i, (p, s) in enumerate(zip(parts, sizes, strict=True)):
        if s is None or isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ConfigurationError(
                f"{what} {i} needs a whole number of rows >= 1; got {s!r} (pass sizes=[...] "
                f"for parts without per-row parameters)"
            )
        m = getattr(p, "n_rows", None)
        if m is not None and m != s:
            raise ConfigurationError(f"{what} {i} carries parameters for {m} rows, not {s}")
    return tuple(int(s) for s in sizes)


def _cut(parts: Sequence[Any], offsets: Sequence[int], lo: int, hi: int) -> tuple[list, list]:
    """Parts and sizes of rows lo..hi-1, each part cut to its share."""
    out, sizes = [], []
    for p, a, b in zip(parts, offsets[:-1], offsets[1:], strict=True):
        s, e = max(lo, a), min(hi, b)
        if s < e:
            out.append(p.rows(s - a, e - a))
            sizes.append(e - s)
    return out, sizes


class StackedScheduler(GainScheduler):
    """Rows [o_i, o_i + B_i) take their gains from ``parts[i]`` (o_i: the sizes before i).

    Args:
        parts: gain schedulers of the same number of joints.
        sizes: rows per part; default each part's ``n_rows``.

    Raises:
        ConfigurationError: no parts, different joint counts, a missing or wrong size.

    """

    def __init__(self, parts: Sequence[GainScheduler], sizes: Sequence[int] | None = None):
        parts = list(parts)
        if not parts or not all(isinstance(p, GainScheduler) for p in parts):
            raise ConfigurationError(
                f"parts must be a non-empty sequence of GainScheduler; got {parts!r}"
            )
        n = {int(p.n_joints) for p in parts}
        if len(n) != 1:
            raise ConfigurationError(f"schedulers for different numbers of joints {sorted(n)}")
        self.n_joints = n.pop()
        self.parts = tuple(parts)
        self.sizes = _blocks(parts, sizes, "scheduler")
        self.offsets = tuple(int(x) for x in np.cumsum((0, *self.sizes)))
        self.n_rows = self.offsets[-1]

    def _check(self, e: np.ndarray) -> None:
        if e.ndim != 2 or e.shape[0] != self.n_rows:
            raise ConfigurationError(
                f"this stacked scheduler has {self.n_rows} rows; got errors of shape {e.shape}"
            )

    def gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) block by block, (B, n)."""
        self._check(e)
        Kp = np.empty(e.shape)
        Kv = np.empty(e.shape)
        for p, lo, hi in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=True):
            Kp[lo:hi], Kv[lo:hi] = p.gains(e[lo:hi], edot[lo:hi])
        return Kp, Kv

    def command(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each block's :meth:`~puma_fuzzy.control.base.GainScheduler.command`, (B, n) each."""
        self._check(q)
        a = np.empty(q.shape)
        Kp = np.empty(q.shape)
        Kv = np.empty(q.shape)
        for p, lo, hi in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=True):
            a[lo:hi], Kp[lo:hi], Kv[lo:hi] = p.command(
                q[lo:hi], v[lo:hi], q_d[lo:hi], v_d[lo:hi], a_d[lo:hi]
            )
        return a, Kp, Kv

    def compiled_blocks(self) -> list[Any] | None:
        """Return the parts' compiled blocks one after the other.

        None when a part has none, or when :meth:`command` or :meth:`gains` is overridden.
        """
        own = StackedScheduler
        if type(self).command is not own.command or type(self).gains is not own.gains:
            return None
        out: list[Any] = []
        for p, size in zip(self.parts, self.sizes, strict=True):
            blocks = p.compiled_blocks()
            if blocks is None:
                return None
            if len(blocks) == 1:  # a part of shared parameters serves its block's rows
                kind, _, floats, ints = blocks[0]
                blocks = [(kind, size, floats, ints)]
            out.extend(blocks)
        return out

    def rows(self, lo: int, hi: int) -> StackedScheduler:
        """Return the stacked scheduler of rows lo..hi-1 (parts cut at the block edges)."""
        parts, sizes = _cut(self.parts, self.offsets, lo, hi)
        return StackedScheduler(parts, sizes)

    def __repr__(self) -> str:
        return f"StackedScheduler({len(self.parts)} parts, sizes={list(self.sizes)})"


class StackedController(Controller):
    """Rows [o_i, o_i + B_i) are controlled by ``parts[i]`` (o_i the sum of the sizes before i).

    Args:
        parts: controllers of the same arm (same number of joints).
        sizes: rows per part; default each part's ``n_rows`` (required for parts without
            per-row parameters).
        name: label used in tables and plots.

    Raises:
        ConfigurationError: no parts, parts of different joint counts, a size that is missing,
            not a positive integer, or different from the part's own per-row count.

    """

    def __init__(
        self,
        parts: Sequence[Controller],
        sizes: Sequence[int] | None = None,
        *,
        name: str = "stacked",
    ):
        parts = list(parts)
        if not parts or not all(isinstance(p, Controller) for p in parts):
            raise ConfigurationError(
                f"parts must be a non-empty sequence of puma_fuzzy.Controller; got {parts!r}"
            )
        n = {p.n_joints for p in parts}
        if len(n) != 1:
            raise ConfigurationError(f"parts control different numbers of joints {sorted(n)}")
        sizes = _blocks(parts, sizes, "controller")
        super().__init__(parts[0].robot, name=name)
        self.parts = tuple(parts)
        self.sizes = sizes
        self.offsets = tuple(int(x) for x in np.cumsum((0, *self.sizes)))

    @property
    def n_rows(self) -> int:
        """B: the sum of the block sizes."""
        return self.offsets[-1]

    def bind(self, model: Any) -> StackedController:
        """Bind ``model`` and give each part its own rows of it."""
        out = copy.copy(self)
        out.model = model
        out.parts = tuple(
            p.bind(model.rows(lo, hi))
            for p, lo, hi in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=True)
        )
        return out

    def torque(self, t, q, v, q_d, v_d, a_d):  # noqa: D102 - documented in the class
        if q.shape[0] != self.n_rows:
            raise ConfigurationError(
                f"this stacked controller has {self.n_rows} rows; got states of shape {q.shape}"
            )
        out = np.empty_like(q)
        for p, lo, hi in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=True):
            out[lo:hi] = p.command(t, q[lo:hi], v[lo:hi], q_d[lo:hi], v_d[lo:hi], a_d[lo:hi])
        return out

    def logged_gains(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the parts' gains row by row (NaN for parts that log none); None if none logs."""
        gains = [p.logged_gains() for p in self.parts]
        if all(g is None for g in gains):
            return None
        n = self.n_joints
        Kp = np.full((self.n_rows, n), np.nan)
        Kv = np.full((self.n_rows, n), np.nan)
        for g, lo, hi in zip(gains, self.offsets[:-1], self.offsets[1:], strict=True):
            if g is not None:
                Kp[lo:hi] = g[0]
                Kv[lo:hi] = g[1]
        return Kp, Kv

    def rows(self, lo: int, hi: int) -> StackedController:
        """Return the stacked controller of rows lo..hi-1 (parts cut at the block edges)."""
        parts, sizes = _cut(self.parts, self.offsets, lo, hi)
        out = copy.copy(self)
        out.parts = tuple(parts)
        out.sizes = tuple(sizes)
        out.offsets = tuple(int(x) for x in np.cumsum((0, *sizes)))
        if self.model is not None:
            out.model = self.model.rows(lo, hi)
        return out

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (the parts' descriptions and sizes)."""
        return {
            **super().describe(),
            "parts": [p.describe() for p in self.parts],
            "sizes": list(self.sizes),
        }
