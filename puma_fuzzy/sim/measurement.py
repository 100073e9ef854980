r"""What the controller measures: encoder, velocity estimate, filter, computation delay.

A :class:`Sensor` turns the plant's state (q, v) at control update k (period
:math:`T_s`, the ``control_dt`` of ``control="zoh"``, or dt for Euler with
``control="continuous"``) into the measurement (q_m, v_m) the controller gets, and
optionally delays the controller's torque by one period:

.. math::
    \tilde q_k = q_k + n_{q,k}, \qquad
    q_{m,k} = r \left\lfloor \tilde q_k / r \right\rfloor, \quad r = 2\pi / \text{counts}

    v_{m,k} = v_k + n_{v,k} \;(\text{"sensor"}) \quad\text{or}\quad
    v_{m,k} = (q_{m,k} - q_{m,k-1}) / T_s \;(\text{"difference"}), \quad v_{m,0} = v_0

    v_{f,k} = v_{f,k-1} + \alpha\,(v_{m,k} - v_{f,k-1}), \quad
    \alpha = 1 - e^{-2\pi f_c T_s}, \quad v_{f,-1} = v_{m,0}

    \tau_{applied,k} = \tau_{cmd,\max(k-1, 0)} \;(\text{delay} = 1)

The noise n_q, n_v is a :class:`~puma_fuzzy.sim.disturbances.MeasurementNoise`, one draw
per update. :class:`SensorState` is the per-row state of one run (previous measured
position, filter state, pending torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from .._lean import lean
from .._validation import positive_number
from ..errors import ConfigurationError
from .disturbances import MeasurementNoise

__all__ = ["VELOCITY_SOURCES", "Sensor", "SensorState"]

VELOCITY_SOURCES = ("sensor", "difference")


#: Finest encoder accepted, counts per revolution (2**40: a step of 5.7e-12 rad).
MAX_COUNTS_PER_REV = 2**40


def _short_int(c: int) -> str:
    """Write an integer out, or as about 1e<digits> when it is long."""
    text = str(c)
    return text if len(text) <= 20 else f"about 1e{len(text) - 1}"


@dataclass(frozen=True)
class Sensor:
    r"""The measurement and computation side of the control loop (defaults: an ideal sensor).

    Two sensors that differ only in their noise run the same loop (same quantisation,
    estimate, filter and delay): the pair whose torque difference is the noise-induced torque.

    Args:
        counts_per_rev: encoder counts per revolution of the joint, or None (no
            quantisation). The controller gets :math:`q_m = r\lfloor (q + n_q)/r \rfloor`,
            :math:`r = 2\pi/\text{counts}` rad: the floor, what an incremental encoder with
            an edge at every multiple of r (q = 0 on one) reports, so
            :math:`q - r < q_m \le q`; a mean offset of -r/2.
        velocity: ``"sensor"``: :math:`v_m = v + n_v` (a tachometer or the drive's estimate);
            ``"difference"``: the backward difference of the measured position over the
            control period, :math:`v_{m,k} = (q_{m,k} - q_{m,k-1})/T_s`; the first sample
            (no previous position) is the true initial velocity :math:`v_0` (as if the
            controller had run before t = 0; 0 for an arm at rest).
        velocity_cutoff: cutoff :math:`f_c` (Hz) of a first-order low-pass on the measured
            velocity, or None. Exact discretisation at :math:`T_s`:
            :math:`v_{f,k} = v_{f,k-1} + \alpha (v_{m,k} - v_{f,k-1})`,
            :math:`\alpha = 1 - e^{-2\pi f_c T_s}`, started at rest on the first sample
            (:math:`v_{f,0} = v_{m,0}`).
        noise: Gaussian :class:`~puma_fuzzy.sim.disturbances.MeasurementNoise`: std_q (rad)
            on the position before quantisation, std_v (rad/s) on the sensor velocity (must
            be 0 with ``"difference"``, whose noise comes from the position's). Its streams
            are those of ``noise=`` (``Sensor(noise=N)`` runs as ``noise=N``).
        delay: computation delay in control periods, 0 or 1. With 1 the torque computed at
            update k (after saturation) is applied from update k + 1 on; during the first
            period the torque computed from the initial measurement is applied (as if the
            controller had run once before t = 0).

    Raises:
        ConfigurationError: a value outside the ranges above.

    """

    counts_per_rev: int | None = None
    velocity: str = "sensor"
    velocity_cutoff: float | None = None
    noise: MeasurementNoise | None = None
    delay: int = 0

    def __post_init__(self) -> None:
        c = self.counts_per_rev
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | np.integer) or c < 1):
            raise ConfigurationError(
                f"counts_per_rev must be a whole number of encoder counts per revolution >= 1, "
                f"or None for no quantisation; got {c!r}"
            )
        if c is not None and c > MAX_COUNTS_PER_REV:
            raise ConfigurationError(
                f"counts_per_rev={_short_int(int(c))} exceeds MAX_COUNTS_PER_REV = 2**40 "
                f"(puma_fuzzy.sim.measurement): a finer step than 2 pi / 2**40 = 5.7e-12 rad is "
                "lost in the rounding of the angles themselves; use counts_per_rev=None for no "
                "quantisation"
            )
        if c is not None:
            object.__setattr__(self, "counts_per_rev", int(c))
        if not isinstance(self.velocity, str) or self.velocity not in VELOCITY_SOURCES:
            raise ConfigurationError(
                f"velocity must be one of {VELOCITY_SOURCES} ('sensor': v plus its noise, "
                f"'difference': backward difference of the measured position); got "
                f"{self.velocity!r}"
            )
        fc = self.velocity_cutoff
        if fc is not None:
            f = positive_number(
                "velocity_cutoff", fc, "a finite cutoff frequency", " in Hz, or None for no filter"
            )
            object.__setattr__(self, "velocity_cutoff", f)
        if self.noise is not None:
            if not isinstance(self.noise, MeasurementNoise):
                raise ConfigurationError(
                    f"noise must be a MeasurementNoise(std_q, std_v, seed) or None; got "
                    f"{self.noise!r}"
                )
            self.check_noise(self.noise)
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or int(d) not in (0, 1):
            raise ConfigurationError(
                f"delay must be 0 or 1 control periods of computation delay; got {d!r}"
            )
        object.__setattr__(self, "delay", int(d))

    @property
    def resolution(self) -> float | None:
        """Encoder resolution r = 2 pi / counts_per_rev (rad), or None."""
        return None if self.counts_per_rev is None else 2.0 * math.pi / self.counts_per_rev

    @property
    def sampled(self) -> bool:
        """Whether the sensor has a state over control periods (difference, filter or delay)."""
        return self.velocity == "difference" or self.velocity_cutoff is not None or self.delay > 0

    @property
    def ideal(self) -> bool:
        """Whether, its noise aside, the controller measures (q, v) themselves."""
        return self.counts_per_rev is None and not self.sampled

    def check_noise(self, noise: MeasurementNoise) -> None:
        """Refuse velocity noise that this sensor would not use ("difference" velocity).

        Raises:
            ConfigurationError: std_v > 0 with ``velocity="difference"``.

        """
        if self.velocity == "difference" and (np.asarray(noise.std_v, dtype=float) > 0).any():
            raise ConfigurationError(
                f"std_v={noise.std_v!r} has no effect with velocity='difference' (the velocity "
                "is the difference of the measured, noisy position); set std_v=0, or use "
                "velocity='sensor'"
            )

    def state(self, v0: np.ndarray, period: float) -> SensorState:
        """Return the per-row state of a run of rows with initial velocities ``v0`` (B, n)."""
        return SensorState(self, v0, period)

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (stored in result metadata)."""
        return {
            "counts_per_rev": self.counts_per_rev,
            "resolution_rad": self.resolution,
            "velocity": self.velocity,
            "velocity_cutoff_hz": self.velocity_cutoff,
            "noise": None if self.noise is None else repr(self.noise),
            "delay": self.delay,
        }


class SensorState:
    """The per-row state of a :class:`Sensor` in one run of B rows, period ``period`` (s).

    :meth:`measure` maps the (noisy) state at a control update to (q_m, v_m);
    :meth:`quantise` alone serves the RK4 stages of continuous control; :meth:`apply`
    returns the torque (and gains) applied at this update. :meth:`rows` gives the fresh
    state of rows lo..hi-1 (the worker pool's slice).
    """

    def __init__(self, sensor: Sensor, v0: np.ndarray, period: float):
        self.sensor = sensor
        self.v0 = np.array(v0, dtype=np.float64, ndmin=2)
        self.period = float(period)
        self.r = sensor.resolution
        self.difference = sensor.velocity == "difference"
        fc = sensor.velocity_cutoff
        self.alpha = None if fc is None else -math.expm1(-2.0 * math.pi * fc * self.period)
        self.delay = sensor.delay
        self._q_prev = np.zeros_like(self.v0)
        self._v_f = np.zeros_like(self.v0)
        self._first = True
        self._pending: tuple[Any, Any, Any] | None = None

    @property
    def n_rows(self) -> int:
        """B."""
        return int(self.v0.shape[0])

    def rows(self, lo: int, hi: int) -> SensorState:
        """Return the fresh state of rows lo..hi-1."""
        return SensorState(self.sensor, self.v0[lo:hi], self.period)

    def quantise(self, q: np.ndarray) -> np.ndarray:
        """Return r floor(q / r) (rad), or q without an encoder."""
        if self.r is None:
            return q
        return self.r * np.floor(q / self.r)

    def measure(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (q_m, v_m) at the next control update from the noisy (q, v), each (B, n)."""
        qm, vm = _measure(
            q,
            v,
            -1.0 if self.r is None else self.r,
            self.difference,
            -1.0 if self.alpha is None else self.alpha,
            self.period,
            self._first,
            self.v0,
            self._q_prev,
            self._v_f,
        )
        self._first = False
        return qm, vm

    def apply(self, tau: np.ndarray, Kp: Any, Kv: Any) -> tuple[np.ndarray, Any, Any]:
        """Return the (tau, Kp, Kv) applied at this update given this update's command."""
        if not self.delay:
            return tau, Kp, Kv
        now = (np.array(tau), np.array(Kp), np.array(Kv))  # copies: controllers reuse buffers
        out = now if self._pending is None else self._pending
        self._pending = now
        return out


@njit(cache=True)
def _measure(q, v, r, difference, alpha, Ts, first, v0, q_prev, v_f):  # pragma: no cover
    """Apply encoder (r > 0), difference velocity and filter (alpha >= 0); update the state.

    Elementwise the same operations as r * floor(q / r), (q_m - q_prev) / Ts and
    v_f + alpha (v_m - v_f).
    """
    qm = np.empty_like(q)
    vm = np.empty_like(q)
    _measure_write(q, v, r, difference, alpha, Ts, first, v0, q_prev, v_f, qm, vm)
    return qm, vm


@lean(error_model="numpy", inline="always")
def _measure_into(q, v, r, difference, alpha, Ts, first, v0, q_prev, v_f):  # pragma: no cover
    """:func:`_measure` written over q, v (the noisy state in, the measurement out)."""
    _measure_write(q, v, r, difference, alpha, Ts, first, v0, q_prev, v_f, q, v)


@lean(error_model="numpy", inline="always")
def _measure_write(
    q, v, r, difference, alpha, Ts, first, v0, q_prev, v_f, qm, vm
):  # pragma: no cover
    """Run the body of :func:`_measure` into qm, vm (which may be q, v: elementwise)."""
    for b in range(q.shape[0]):
        for j in range(q.shape[1]):
            x = q[b, j]
            if r > 0.0:
                x = r * np.floor(x / r)
            if difference:
                y = v0[b, j] if first else (x - q_prev[b, j]) / Ts
            else:
                y = v[b, j]
            if alpha >= 0.0 and not first:
                y = v_f[b, j] + alpha * (y - v_f[b, j])
            qm[b, j] = x
            vm[b, j] = y
            q_prev[b, j] = x
            v_f[b, j] = y
