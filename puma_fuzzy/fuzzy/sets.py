"""Membership functions of fuzzy sets.

Piecewise-linear sets (triangular, trapezoidal, with shoulders) are described by a
polyline: vertices ``(x_j, mu_j)`` with ``x`` non-decreasing (two vertices with the same
``x`` describe a vertical edge) and constant extensions ``mu_left`` / ``mu_right``
beyond the first / last vertex. This exact description is what the engine compiles and
integrates (no sampling). Gaussian sets are a bonus: usable everywhere except the exact
centroid, which needs piecewise-linear output sets.

Point value convention: at a vertical edge (a shoulder or ``a == b``) the membership is
the larger of the two one-sided limits, as in scikit-fuzzy's ``trimf``/``trapmf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import FuzzyError


def _real(name: str, value: Any, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise FuzzyError(f"{name} must be a real number; got {value!r}") from exc
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise FuzzyError(f"{name} must be finite; got {value!r}")
    return v


class MembershipFunction:
    """Base class: a membership function mu(x) with values in [0, 1]."""

    piecewise_linear: bool = True

    def polyline(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Return ``(xs, ys, mu_left, mu_right)``: the exact piecewise-linear description."""
        raise NotImplementedError

    def __call__(self, x: Any) -> np.ndarray:
        """Evaluate mu(x) for an array ``x`` of any shape (numpy, vectorised)."""
        xs, ys, left, right = self.polyline()
        return _polyline_eval(xs, ys, left, right, np.asarray(x, dtype=np.float64))

    def restricted(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """Vertices of mu restricted to the universe [lo, hi] (first x = lo, last x = hi).

        The value at ``lo`` is the right limit and at ``hi`` the left limit; vertical
        edges inside (lo, hi) are kept as two vertices with the same x.
        """
        xs, ys, left, right = self.polyline()
        inner = (xs > lo) & (xs < hi)
        x_out = np.concatenate(([lo], xs[inner], [hi]))
        y_out = np.concatenate(
            (
                [_limit(xs, ys, left, right, lo, "right")],
                ys[inner],
                [_limit(xs, ys, left, right, hi, "left")],
            )
        )
        return x_out, y_out


def _limit(xs, ys, left, right, x, side):
    """One-sided limit of the polyline at x ("right": from above, "left": from below)."""
    if side == "right":
        j = int(np.searchsorted(xs, x, side="right"))  # first vertex with xs > x
        if j == 0:
            return left
        if j == len(xs):
            return right
        x0, x1, y0, y1 = xs[j - 1], xs[j], ys[j - 1], ys[j]
    else:
        j = int(np.searchsorted(xs, x, side="left")) - 1  # last vertex with xs < x
        if j < 0:
            return left
        if j == len(xs) - 1:
            return right
        x0, x1, y0, y1 = xs[j], xs[j + 1], ys[j], ys[j + 1]
    return float(y0 + (y1 - y0) * (x - x0) / (x1 - x0))


def _polyline_eval(xs, ys, left, right, x):
    """Vectorised value of a polyline, max of one-sided limits at vertical edges."""
    out = np.where(x < xs[0], left, 0.0)
    out = np.where(x > xs[-1], right, out)
    for j in range(len(xs) - 1):
        x0, x1, y0, y1 = xs[j], xs[j + 1], ys[j], ys[j + 1]
        inside = (x >= x0) & (x <= x1)
        if x1 > x0:
            val = y0 + (y1 - y0) * (x - x0) / (x1 - x0)
        else:
            val = np.full(x.shape, max(y0, y1))
        out = np.where(inside, np.maximum(out, val), out)
    for j in (0, len(xs) - 1):
        out = np.where(x == xs[j], np.maximum(out, ys[j]), out)
    return out


@dataclass(frozen=True)
class Triangular(MembershipFunction):
    """Triangle with feet ``a``, ``c`` and peak ``b`` (a <= b <= c).

    mu(x) = max(min((x - a)/(b - a), (c - x)/(c - b)), 0). ``a == b`` (or ``b == c``) is a
    shoulder: a vertical edge at the peak. Outside [a, c] mu = 0.
    """

    a: float
    b: float
    c: float

    def __post_init__(self):
        a, b, c = (_real(n, getattr(self, n)) for n in ("a", "b", "c"))
        if not (a <= b <= c) or a == c:
            raise FuzzyError(
                f"Triangular needs a <= b <= c with a < c; got a={a}, b={b}, c={c}. "
                "Order the feet and the peak, e.g. Triangular(-1, 0, 1)"
            )
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)

    def polyline(self):
        """Vertices (a, 0), (b, 1), (c, 0); zero outside."""
        return np.array([self.a, self.b, self.c]), np.array([0.0, 1.0, 0.0]), 0.0, 0.0


@dataclass(frozen=True)
class Trapezoidal(MembershipFunction):
    """Trapezoid with feet ``a``, ``d`` and plateau [b, c] (a <= b <= c <= d).

    ``a = b = -inf`` is an open left shoulder (mu = 1 for x <= c), ``c = d = +inf`` an
    open right shoulder; ``a == b`` finite is a vertical edge.
    """

    a: float
    b: float
    c: float
    d: float

    def __post_init__(self):
        vals = [_real(n, getattr(self, n), allow_inf=True) for n in ("a", "b", "c", "d")]
        a, b, c, d = vals
        ok = a <= b <= c <= d and a < d and math.isfinite(b) == math.isfinite(a)
        ok = ok and math.isfinite(c) == math.isfinite(d) and (math.isfinite(b) or math.isfinite(c))
        if not ok:
            raise FuzzyError(
                f"Trapezoidal needs a <= b <= c <= d with a < d (a = b = -inf or c = d = inf "
                f"for open shoulders, not both); got a={a}, b={b}, c={c}, d={d}. "
                "Example: Trapezoidal(-1, -0.5, 0.5, 1)"
            )
        for n, v in zip(("a", "b", "c", "d"), vals, strict=True):
            object.__setattr__(self, n, v)

    def polyline(self):
        """Vertices (a, 0), (b, 1), (c, 1), (d, 0); open shoulders extend with 1."""
        a, b, c, d = self.a, self.b, self.c, self.d
        xs: list[float] = []
        ys: list[float] = []
        left = right = 0.0
        if math.isinf(a):
            left = 1.0
        else:
            xs += [a, b]
            ys += [0.0, 1.0]
        if math.isinf(d):
            right = 1.0
            xs += [c]
            ys += [1.0]
        else:
            xs += [c, d]
            ys += [1.0, 0.0]
        return np.array(xs), np.array(ys), left, right


@dataclass(frozen=True)
class Gaussian(MembershipFunction):
    """Gaussian mu(x) = exp(-(x - mean)^2 / (2 sigma^2)), sigma > 0.

    Not piecewise linear: allowed for inputs and for the discretised output methods,
    not for the exact centroid.
    """

    mean: float
    sigma: float
    piecewise_linear = False

    def __post_init__(self):
        m = _real("mean", self.mean)
        s = _real("sigma", self.sigma)
        if s <= 0:
            raise FuzzyError(f"Gaussian sigma must be > 0; got {s}. Use e.g. Gaussian(0, 0.25)")
        object.__setattr__(self, "mean", m)
        object.__setattr__(self, "sigma", s)

    def __call__(self, x):
        """Evaluate exp(-(x - mean)^2 / (2 sigma^2))."""
        x = np.asarray(x, dtype=np.float64)
        d = (x - self.mean) / self.sigma
        return np.exp(-0.5 * d * d)

    def polyline(self):
        """Raise: a Gaussian is not piecewise linear."""
        raise FuzzyError(
            "a Gaussian set has no piecewise-linear description; the exact centroid needs "
            "piecewise-linear output sets. Use Triangular/Trapezoidal output sets or a "
            "discretised method (n_points=...)"
        )

    def restricted(self, lo, hi):
        """Raise: a Gaussian is not piecewise linear."""
        return self.polyline()


def triangular_partition(
    names: list[str] | tuple[str, ...], lo: float = -1.0, hi: float = 1.0
) -> dict[str, MembershipFunction]:
    """Evenly spaced triangles on [lo, hi], peaks at lo + k (hi - lo)/(m - 1).

    Each foot sits at the neighbouring peak; the two outer sets are shoulders (vertical
    edge at the universe end). Memberships of any point sum to 1 (a fuzzy partition).
    """
    m = len(names)
    if m < 2:
        raise FuzzyError(f"a partition needs at least 2 sets; got names={list(names)}")
    peaks = np.linspace(lo, hi, m)
    out: dict[str, MembershipFunction] = {}
    for k, name in enumerate(names):
        a = peaks[max(k - 1, 0)]
        c = peaks[min(k + 1, m - 1)]
        out[name] = Triangular(float(a), float(peaks[k]), float(c))
    return out
