r"""Per-joint performance metrics of a simulation result.

Integrals use the trapezoid rule on the logged grid (exact for piecewise-linear signals,
O(dt^2) otherwise). With e the position error (rad) and tau the torque (N m):

- RMS: :math:`\sqrt{\frac{1}{t_1 - t_0}\int_{t_0}^{t_1} e^2 dt}`; max: :math:`\max |e|`;
  both over the whole run and after the transient (``t >= transient``).
- IAE :math:`\int |e| dt` (rad s); ITAE :math:`\int t |e| dt` (rad s^2).
- Settling time: the first time after which :math:`|e| \le` band for the rest of the run
  (linear interpolation at the last crossing; 0 if always inside, inf if it ends outside).
- Peak torque :math:`\max |\tau|`, RMS torque, total variation :math:`\sum_k |\tau_{k+1}-\tau_k|`
  (N m; the smoothness the paper claims the fuzzy gains improve).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

from .._validation import finite_array, per_joint
from ..errors import ConfigurationError, InputError

__all__ = [
    "DEFAULT_BAND",
    "DEFAULT_TRANSIENT",
    "Metrics",
    "MetricsAccumulator",
    "check_metric_settings",
    "default_transient",
    "compute_metrics",
    "iae",
    "itae",
    "rms",
    "settling_time",
    "total_variation",
]

DEFAULT_BAND = float(np.deg2rad(0.1))  # rad: the settling band, 0.1 deg
DEFAULT_TRANSIENT = 1.0  # s: "after the transient" means t >= 1 s


def _signal(t: Any, x: Any) -> tuple[np.ndarray, np.ndarray]:
    tt = finite_array("t", t)
    xx = finite_array("x", x)
    if tt.ndim != 1 or tt.size < 2:
        raise InputError(f"t must be 1-D with at least 2 samples; got shape {tt.shape}")
    if xx.ndim == 1:
        xx = xx[:, None]
    if xx.ndim != 2 or xx.shape[0] != tt.size:
        raise InputError(f"signal must have shape ({tt.size},) or ({tt.size}, n); got {xx.shape}")
    if not (np.diff(tt) > 0).all():
        raise InputError("t must be strictly increasing")
    return tt, xx


def _squeeze(out: np.ndarray, x: Any) -> np.ndarray:
    return out[0] if np.ndim(x) == 1 else out


def rms(t: Any, x: Any) -> np.ndarray:
    """Time-RMS of each column of ``x`` over ``t`` (trapezoid rule)."""
    tt, xx = _signal(t, x)
    return _squeeze(np.sqrt(np.trapezoid(xx**2, tt, axis=0) / (tt[-1] - tt[0])), x)


def iae(t: Any, e: Any) -> np.ndarray:
    """Integral of absolute error, per column (units of e times s)."""
    tt, ee = _signal(t, e)
    return _squeeze(np.trapezoid(np.abs(ee), tt, axis=0), e)


def itae(t: Any, e: Any) -> np.ndarray:
    """Integral of time-weighted absolute error, per column (units of e times s^2)."""
    tt, ee = _signal(t, e)
    return _squeeze(np.trapezoid(tt[:, None] * np.abs(ee), tt, axis=0), e)


def total_variation(x: Any) -> np.ndarray:
    """Total variation sum_k |x[k+1] - x[k]| of each column."""
    xx = finite_array("x", x)
    return np.abs(np.diff(xx, axis=0)).sum(axis=0)


def settling_time(t: Any, e: Any, band: Any) -> np.ndarray:
    """First time after which ``|e| <= band`` until the end, per column (s).

    Linear interpolation between the last sample outside the band and the next one;
    0 if the signal is inside from the start, ``inf`` if the last sample is outside.
    """
    tt, ee = _signal(t, e)
    n = ee.shape[1]
    b = per_joint("band", band, n, positive=True)
    mag = np.abs(ee)
    out = np.empty(n)
    for j in range(n):
        outside = np.flatnonzero(mag[:, j] > b[j])
        if outside.size == 0:
            out[j] = tt[0]
        elif outside[-1] == tt.size - 1:
            out[j] = np.inf
        else:
            k = outside[-1]
            m0, m1 = mag[k, j], mag[k + 1, j]
            frac = (m0 - b[j]) / (m0 - m1) if m0 != m1 else 1.0
            out[j] = tt[k] + frac * (tt[k + 1] - tt[k])
    return _squeeze(out, e)


@dataclass(frozen=True)
class Metrics:
    """Per-joint metrics (each field an array of shape (n,)) and the settings used."""

    rms_error: np.ndarray  # rad
    max_error: np.ndarray  # rad
    rms_error_after: np.ndarray  # rad, t >= transient
    max_error_after: np.ndarray  # rad, t >= transient
    iae: np.ndarray  # rad s
    itae: np.ndarray  # rad s^2
    settling_time: np.ndarray  # s, to |e| <= band
    peak_torque: np.ndarray  # N m
    rms_torque: np.ndarray  # N m
    torque_variation: np.ndarray  # N m
    band: np.ndarray  # rad
    transient: float  # s

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of lists (JSON-ready; inf stays float('inf'))."""
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()
        }


def default_transient(t: np.ndarray) -> float:
    """Start of the "after the transient" window on the grid ``t`` (s).

    1 s after the start, or half the run when it is shorter; moved back to the last sample
    but one when fewer than 2 samples would follow (short runs get a window too).
    """
    t0 = float(t[0])
    target = t0 + min(DEFAULT_TRANSIENT, 0.5 * (float(t[-1]) - t0))
    if int((t >= target).sum()) >= 2:
        return target
    return float(t[max(0, t.size - 2)])


def check_metric_settings(band: Any, transient: float, t: np.ndarray, n: int) -> np.ndarray:
    """Validate the settling band (rad, > 0) and the transient start (s) for the grid ``t``."""
    b = per_joint("band", band, n, positive=True)
    try:
        ok = bool(np.isfinite(transient) and t[0] <= transient < t[-1])
    except TypeError:
        ok = False
    if not ok:
        raise ConfigurationError(
            f"transient must lie in [{t[0]:g}, {t[-1]:g}) s, the run's time span; got {transient!r}"
        )
    if int((t >= transient).sum()) < 2:
        raise ConfigurationError(
            f"transient={transient!r} s leaves fewer than 2 samples; choose an earlier time"
        )
    return b


def compute_metrics(
    result: Any, band: Any = DEFAULT_BAND, transient: float | None = None
) -> Metrics:
    """Compute :class:`Metrics` of a :class:`~puma_fuzzy.results.result.SimulationResult`.

    The same implementation as the streaming metrics of a batch run
    (:class:`MetricsAccumulator`, fed here with the whole run as one chunk).

    Args:
        result: the run (needs ``t``, ``e``, ``tau``).
        band: settling band (rad), scalar or per joint.
        transient: start (s) of the "after the transient" window; default 1 s, or half the
            run when it is shorter (:func:`default_transient`).

    Raises:
        InputError: a result with fewer than 2 samples.
        ConfigurationError: ``transient`` outside the run, or a non-positive band.

    """
    t, e, tau = result.t, result.e, result.tau
    if t.size < 2:
        raise InputError(
            f"metrics need a run of at least 2 samples; this result has {t.size} (a run "
            "interrupted or diverged at its start?)"
        )
    n = e.shape[1]
    if transient is None:
        transient = default_transient(t)
    b = check_metric_settings(band, transient, t, n)
    acc = MetricsAccumulator(1, n, b, float(transient), float(t[0]))
    acc.update(t, e[:, None, :], tau[:, None, :], True)
    out = acc.finish()
    return Metrics(**{k: v[0] for k, v in out.items()}, band=b, transient=float(transient))


class MetricsAccumulator:
    """Full-rate metrics of :func:`~puma_fuzzy.metrics.compute_metrics`, fed chunk by chunk.

    Chunks overlap by one sample (the last of one is the first of the next); integrals use the
    trapezoid rule on the actual grid, summed interval by interval in time order, so the result
    is the same (bit for bit) whatever the chunks.
    """

    def __init__(self, B: int, n: int, band: np.ndarray, transient: float, t0: float):
        z = lambda: np.zeros((B, n))  # noqa: E731
        self.band = band
        self.transient = transient
        self.t0 = t0
        self.t_after0: float | None = None
        self.t_last = t0
        self.e2, self.e2a, self.ae, self.tae, self.tau2 = z(), z(), z(), z(), z()
        self.emax, self.emaxa, self.taumax, self.tv = z(), z(), z(), z()
        self.n_after = 0
        self.found = np.zeros((B, n), bool)
        self.k_t0, self.k_t1, self.m0, self.m1 = z(), z(), z(), z()
        self.last_abs: np.ndarray | None = None
        self.mark = -1  # the caller's mark of the last chunk committed (run_loop: its step)

    def update(self, t: np.ndarray, e: np.ndarray, tau: np.ndarray, first: bool) -> None:
        """Add samples t (C,), e and tau (C, B, n); the first sample repeats the last one fed.

        One compiled call (:func:`_accumulate`); the sums do not depend on the chunking.
        ``update`` is :meth:`prepare` then :meth:`commit`.
        """
        self.commit(self.prepare(t, e, tau, first))

    def prepare(
        self, t: np.ndarray, e: np.ndarray, tau: np.ndarray, first: bool, mark: int | None = None
    ) -> dict[str, Any]:
        """Return the state after adding a chunk, without changing this accumulator.

        Interrupting it (Ctrl-C) leaves the accumulator as it was; :meth:`commit` then applies
        the whole chunk at once. ``mark`` (e.g. the last step of the chunk) is committed with
        it as :attr:`mark`, so a caller can tell whether the chunk was counted.
        """
        t = np.ascontiguousarray(t, dtype=np.float64)
        e = np.ascontiguousarray(e, dtype=np.float64)
        tau = np.ascontiguousarray(tau, dtype=np.float64)
        new = {name: getattr(self, name).copy() for name in _SUMS}
        i0 = _accumulate(t, e, tau, self.band, self.transient, *(new[name] for name in _SUMS))
        t_after0, n_after = self.t_after0, self.n_after
        if i0 >= 0:
            if t_after0 is None:
                t_after0 = float(t[i0])
            n_after += t.size - i0 - (0 if first or i0 > 0 else 1)
        new.update(
            t_after0=t_after0,
            n_after=n_after,
            t_last=float(t[-1]),
            last_abs=np.abs(e[-1]),
            mark=self.mark if mark is None else int(mark),
        )
        return new

    def commit(self, new: dict[str, Any]) -> None:
        """Apply a :meth:`prepare` d chunk: one dict update, which Ctrl-C cannot split."""
        self.__dict__.update(new)

    def finish(self) -> dict[str, np.ndarray]:
        """Return the metrics of everything fed, name -> (B, n)."""
        span = self.t_last - self.t0
        nan = np.full_like(self.e2, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            settle = np.where(self.found, 0.0, self.t0)
            frac = np.where(self.m0 != self.m1, (self.m0 - self.band) / (self.m0 - self.m1), 1.0)
            settle = np.where(self.found, self.k_t0 + frac * (self.k_t1 - self.k_t0), settle)
            if self.last_abs is not None:
                settle = np.where(self.last_abs > self.band, np.inf, settle)
            t_a = self.t_after0
            has_after = self.n_after >= 2 and t_a is not None
            span_a = (self.t_last - t_a) if t_a is not None else np.nan
            return {
                "rms_error": np.sqrt(self.e2 / span) if span > 0 else nan,
                "max_error": self.emax.copy(),
                "rms_error_after": np.sqrt(self.e2a / span_a) if has_after else nan,
                "max_error_after": self.emaxa.copy() if has_after else nan,
                "iae": self.ae.copy(),
                "itae": self.tae.copy(),
                "settling_time": settle,
                "peak_torque": self.taumax.copy(),
                "rms_torque": np.sqrt(self.tau2 / span) if span > 0 else nan,
                "torque_variation": self.tv.copy(),
            }


# the running sums and maxima, in the order _accumulate takes them after (t, e, tau, band, T)
_SUMS = (
    "e2", "ae", "tae", "tau2", "tv", "e2a", "emax", "emaxa", "taumax", "found", "k_t0", "k_t1",
    "m0", "m1",
)  # fmt: skip


@njit(cache=True, inline="always")
def _max_nan(a, b):  # pragma: no cover - compiled
    """np.maximum(a, b): NaN when either is NaN."""
    if a != a or b != b:
        return np.nan
    return a if a > b else b


@njit(cache=True)
def _accumulate(t, e, tau, band, transient, e2, ae, tae, tau2, tv, e2a, emax, emaxa, taumax,
                found, k_t0, k_t1, m0, m1):  # fmt: skip  # pragma: no cover - compiled
    """Add a chunk t (C,), e, tau (C, B, n) to the sums; return the first index after transient.

    (-1: none.) Every integral is a running sum over the intervals of the run, in time order,
    each interval adding its trapezoid h (f_k + f_{k+1}) / 2 (h = t_{k+1} - t_k):
    e2 += h (e_k^2 + e_{k+1}^2) / 2, ae with |e|, tae with t |e|, tau2 with tau^2, e2a with e^2
    over the intervals that start after the transient, tv += |tau_{k+1} - tau_k|. So the sums
    do not depend on where the chunks begin and end. Also the maxima of |e|, |e| after the
    transient and |tau| (NaN propagates) and the last sample 0..C-2 outside the band.
    """
    C, B, n = e.shape
    i0 = -1
    for k in range(C):
        if t[k] >= transient:
            i0 = k
            break
    for b in range(B):
        for j in range(n):
            s_e2, s_ae, s_tae = e2[b, j], ae[b, j], tae[b, j]
            s_tau2, s_tv, s_e2a = tau2[b, j], tv[b, j], e2a[b, j]
            for k in range(C - 1):
                h = t[k + 1] - t[k]
                x, z = e[k, b, j], e[k + 1, b, j]
                y, w = tau[k, b, j], tau[k + 1, b, j]
                s_e2 += (h * (x * x + z * z)) / 2.0
                s_ae += (h * (abs(x) + abs(z))) / 2.0
                s_tae += (h * (t[k] * abs(x) + t[k + 1] * abs(z))) / 2.0
                s_tau2 += (h * (y * y + w * w)) / 2.0
                s_tv += abs(w - y)
                if i0 >= 0 and k >= i0:
                    s_e2a += (h * (x * x + z * z)) / 2.0
            e2[b, j], ae[b, j], tae[b, j] = s_e2, s_ae, s_tae
            tau2[b, j], tv[b, j], e2a[b, j] = s_tau2, s_tv, s_e2a
            for k in range(C - 2, -1, -1):
                if abs(e[k, b, j]) > band[j]:
                    found[b, j] = True
                    k_t0[b, j] = t[k]
                    k_t1[b, j] = t[k + 1]
                    m0[b, j] = abs(e[k, b, j])
                    m1[b, j] = abs(e[k + 1, b, j])
                    break
            me = abs(e[0, b, j])
            mt = abs(tau[0, b, j])
            for k in range(1, C):
                x = abs(e[k, b, j])
                if x > me or x != x:
                    me = x if me == me else me
                y = abs(tau[k, b, j])
                if y > mt or y != y:
                    mt = y if mt == mt else mt
            emax[b, j] = _max_nan(emax[b, j], me)
            taumax[b, j] = _max_nan(taumax[b, j], mt)
            if i0 >= 0:
                ma = abs(e[i0, b, j])
                for k in range(i0 + 1, C):
                    x = abs(e[k, b, j])
                    if x > ma or x != x:
                        ma = x if ma == ma else ma
                emaxa[b, j] = _max_nan(emaxa[b, j], ma)
    return i0
