"""Controllers side by side in one batch: block i of rows runs controller i.

For candidates that cannot share one vectorised controller (e.g. fuzzy systems of different
shapes): ``StackedController([c0, c1], sizes=[4, 4])`` runs rows 0..3 with ``c0`` and rows
4..7 with ``c1``, each block with its own model rows, per-row parameters and saturation. One
call per block per control update, so prefer per-row parameters where a family has them.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..contracts import Controller
from ..errors import ConfigurationError

__all__ = ["StackedController"]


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
        if sizes is None:
            sizes = [p.n_rows for p in parts]  # type: ignore[misc]
        sizes = list(sizes)
        if len(sizes) != len(parts):
            raise ConfigurationError(
                f"{len(parts)} parts but {len(sizes)} sizes; give one per part"
            )
        for i, (p, s) in enumerate(zip(parts, sizes, strict=True)):
            if s is None or isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
                raise ConfigurationError(
                    f"part {i} ({p.name}) needs a whole number of rows >= 1; got {s!r} (pass "
                    "sizes=[...] for parts without per-row parameters)"
                )
            if p.n_rows is not None and p.n_rows != s:
                raise ConfigurationError(
                    f"part {i} ({p.name}) carries parameters for {p.n_rows} rows, not {s}"
                )
        super().__init__(parts[0].robot, name=name)
        self.parts = tuple(parts)
        self.sizes = tuple(int(s) for s in sizes)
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
        parts, sizes = [], []
        for p, a, b in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=True):
            s, e = max(lo, a), min(hi, b)
            if s < e:
                parts.append(p.rows(s - a, e - a))
                sizes.append(e - s)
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
