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

from .._validation import finite_array, per_joint
from ..errors import ConfigurationError, InputError

__all__ = [
    "DEFAULT_BAND",
    "DEFAULT_TRANSIENT",
    "Metrics",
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


def compute_metrics(
    result: Any, band: Any = DEFAULT_BAND, transient: float = DEFAULT_TRANSIENT
) -> Metrics:
    """Compute :class:`Metrics` of a :class:`~puma_fuzzy.result.SimulationResult`.

    Args:
        result: the run (needs ``t``, ``e``, ``tau``).
        band: settling band (rad), scalar or per joint.
        transient: start (s) of the "after the transient" window.

    Raises:
        ConfigurationError: ``transient`` outside the run, or a non-positive band.

    """
    t, e, tau = result.t, result.e, result.tau
    n = e.shape[1]
    b = per_joint("band", band, n, positive=True)
    if not (np.isfinite(transient) and t[0] <= transient < t[-1]):
        raise ConfigurationError(
            f"transient must lie in [{t[0]:g}, {t[-1]:g}) s, the run's time span; got {transient!r}"
        )
    after = t >= transient
    if after.sum() < 2:
        raise ConfigurationError(
            f"transient={transient!r} s leaves fewer than 2 samples; choose an earlier time"
        )
    ta, ea = t[after], e[after]
    return Metrics(
        rms_error=rms(t, e),
        max_error=np.abs(e).max(axis=0),
        rms_error_after=rms(ta, ea),
        max_error_after=np.abs(ea).max(axis=0),
        iae=iae(t, e),
        itae=itae(t, e),
        settling_time=settling_time(t, e, b),
        peak_torque=np.abs(tau).max(axis=0),
        rms_torque=rms(t, tau),
        torque_variation=total_variation(tau),
        band=b,
        transient=float(transient),
    )
