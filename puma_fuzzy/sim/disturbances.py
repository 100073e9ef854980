"""External disturbance torques and measurement noise.

A disturbance is any object with ``n_joints`` and ``__call__(t) -> tau_ext`` (N m), shape (n,)
for a scalar ``t`` and (T, n) for ``t`` of shape (T,). It adds to the plant's input:
``M(q) q'' + C(q, q') q' + G(q) + F(q') = tau + tau_ext``.

:class:`MeasurementNoise` corrupts what the controller measures (q, q'), from a seed,
so identical inputs give identical results bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from .._validation import finite_array, grid_samples, per_joint, real_number
from ..errors import ConfigurationError, InputError

__all__ = [
    "CallableDisturbance",
    "MeasurementNoise",
    "SinusoidDisturbance",
    "StepDisturbance",
    "sample_disturbance",
]


def _times(t: Any) -> np.ndarray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1:
        raise InputError(f"t must be a scalar or a 1-D array of times (s); got shape {arr.shape}")
    return arr


def _vector(name: str, value: Any) -> np.ndarray:
    arr = np.atleast_1d(finite_array(name, value))
    if arr.ndim != 1:
        raise InputError(f"{name} must be one value per joint (1-D); got shape {arr.shape}")
    return arr.copy()


@dataclass(frozen=True)
class StepDisturbance:
    """Step torque: ``tau_ext(t) = magnitude`` (N m, per joint) for ``t_start <= t < t_end``."""

    magnitude: Any
    t_start: float = 0.0
    t_end: float = float("inf")

    def __post_init__(self) -> None:
        object.__setattr__(self, "magnitude", _vector("magnitude", self.magnitude))
        order = "The torque per joint comes first: StepDisturbance(magnitude, t_start, t_end)"
        for name in ("t_start", "t_end"):
            object.__setattr__(self, name, real_number(name, getattr(self, name), "s", order))
        if not (np.isfinite(self.t_start) and self.t_end > self.t_start):
            raise ConfigurationError(
                f"step disturbance needs a finite t_start < t_end (s); got "
                f"t_start={self.t_start!r}, t_end={self.t_end!r}"
            )

    @property
    def n_joints(self) -> int:
        """Number of joints the torque acts on."""
        return int(self.magnitude.size)

    def __call__(self, t: Any) -> np.ndarray:
        """Return the disturbance torque (N m) at time(s) ``t`` (s)."""
        tt = _times(t)
        on = ((tt >= self.t_start) & (tt < self.t_end))[..., None]
        return np.where(on, self.magnitude, 0.0)


@dataclass(frozen=True)
class SinusoidDisturbance:
    """Sinusoidal torque: ``tau_ext(t) = offset + amplitude sin(2 pi f t + phase)`` (N m).

    ``amplitude``, ``offset`` (N m) and ``phase`` (rad) are per joint (scalars broadcast when
    ``amplitude`` is a vector); ``frequency`` in Hz.
    """

    amplitude: Any
    frequency: float = 1.0
    phase: Any = 0.0
    offset: Any = 0.0

    def __post_init__(self) -> None:
        amp = _vector("amplitude", self.amplitude)
        n = amp.size
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "phase", per_joint("phase", self.phase, n))
        object.__setattr__(self, "offset", per_joint("offset", self.offset, n))
        order = "amplitude (per joint) is the first argument, then frequency (Hz)"
        object.__setattr__(self, "frequency", real_number("frequency", self.frequency, "Hz", order))
        if not (np.isfinite(self.frequency) and self.frequency >= 0):
            raise ConfigurationError(
                f"frequency must be finite and >= 0 (Hz); got {self.frequency!r}"
            )

    @property
    def n_joints(self) -> int:
        """Number of joints the torque acts on."""
        return int(self.amplitude.size)

    def __call__(self, t: Any) -> np.ndarray:
        """Return the disturbance torque (N m) at time(s) ``t`` (s)."""
        tt = _times(t)[..., None]
        return self.offset + self.amplitude * np.sin(2 * np.pi * self.frequency * tt + self.phase)


@dataclass(frozen=True)
class CallableDisturbance:
    """Wrap a user function ``fn(t) -> tau_ext`` (N m, shape (n,)) called once per time."""

    fn: Callable[[float], Any]
    n_joints: int

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise ConfigurationError(f"fn must be callable as fn(t) -> tau_ext; got {self.fn!r}")
        if not isinstance(self.n_joints, int | np.integer) or self.n_joints < 1:
            raise ConfigurationError(f"n_joints must be a positive int; got {self.n_joints!r}")

    def __call__(self, t: Any) -> np.ndarray:
        """Return the disturbance torque (N m) at time(s) ``t`` (s)."""
        tt = _times(t)
        if tt.ndim == 0:
            return np.asarray(self.fn(float(tt)), dtype=np.float64)
        if tt.size == 0:
            return np.zeros((0, self.n_joints))
        return np.array([np.asarray(self.fn(float(ti)), dtype=np.float64) for ti in tt])


def sample_disturbance(disturbance: Any, t: np.ndarray, n: int) -> np.ndarray:
    """Evaluate a disturbance (or ``None``: zero) on the grid ``t`` (T,) -> (T, n) N m.

    Raises:
        InputError: wrong shape, or a NaN/inf torque (the message names the time and joint).

    """
    if disturbance is None:
        return np.zeros((t.size, n))
    if not callable(disturbance):
        raise ConfigurationError(
            f"disturbance must be callable as d(t) -> tau_ext (N m) or None; got {disturbance!r}"
        )
    return grid_samples("disturbance torque", disturbance(t), t, n)


@dataclass(frozen=True)
class MeasurementNoise:
    """Zero-mean Gaussian noise on the measured state: ``q_m = q + n_q``, ``v_m = v + n_v``.

    ``std_q`` (rad) and ``std_v`` (rad/s) are scalars or per joint. One sample is drawn per
    control update. The stream: update c of a plant takes ``g.standard_normal((2, n))``
    (row 0 scaled by std_q, row 1 by std_v) from its generator ``g``, in update order, so the
    numbers do not depend on how the run is chunked. In :func:`~puma_fuzzy.simulate` and for
    ``noise=[...]`` (one per plant) in a batch, ``g = numpy.random.default_rng(seed)``; one
    ``MeasurementNoise`` shared by a batch gives plant i the generator of
    ``SeedSequence(seed, spawn_key=(i,))``: its own stream, independent of B and of the worker
    that runs it (:meth:`for_plant` is that noise for plant i alone).
    """

    std_q: Any = 0.0
    std_v: Any = 0.0
    seed: int | None = 0

    def __post_init__(self) -> None:
        for name in ("std_q", "std_v"):
            arr = finite_array(name, getattr(self, name))
            if (arr < 0).any():
                raise ConfigurationError(
                    f"{name} must be >= 0 (a standard deviation); got {arr.tolist()}"
                )

    def for_plant(self, i: int) -> MeasurementNoise:
        """Return the noise plant ``i`` gets when this noise is shared by a batch."""
        seed = self.seed if self.seed is not None else _fresh_seed()
        return _PlantNoise(self.std_q, self.std_v, seed, int(i))

    def generator(self) -> np.random.Generator:
        """Return the seeded generator of this noise's stream."""
        return np.random.default_rng(self.seed)

    def streams(self, n_plants: int, n_joints: int) -> NoiseStreams:
        """Noise of B plants sharing this noise (plant i: :meth:`for_plant` ``(i)``)."""
        shared = (
            self
            if self.seed is not None
            else MeasurementNoise(self.std_q, self.std_v, _fresh_seed())
        )
        return NoiseStreams([shared.for_plant(i) for i in range(n_plants)], n_joints)

    def sample(self, count: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (noise_q, noise_v) of the first ``count`` updates, each (count, n)."""
        x = NoiseStreams([self], n)
        pairs = [x.next() for _ in range(count)]
        nq = np.array([p[0][0] for p in pairs]).reshape(count, n)
        nv = np.array([p[1][0] for p in pairs]).reshape(count, n)
        return nq, nv


def _fresh_seed() -> int:
    """Draw a seed from the operating system's entropy (for noise built with seed=None)."""
    return int(np.random.default_rng().integers(2**63))


@dataclass(frozen=True)
class _PlantNoise(MeasurementNoise):
    """Plant ``plant`` of a batch sharing one MeasurementNoise (its spawned stream)."""

    plant: int = 0

    def generator(self) -> np.random.Generator:
        """Return the generator of ``SeedSequence(seed, spawn_key=(plant,))``."""
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(self.plant,)))


class NoiseStreams:
    """The noise of B plants (one :class:`MeasurementNoise` each), drawn in blocks.

    :meth:`next` returns the (dq, dv) of the next control update, each (B, n).
    """

    BLOCK = 128  # control updates drawn per generator call

    def __init__(self, noises: Sequence[MeasurementNoise], n_joints: int):
        self.noises = list(noises)
        n = int(n_joints)
        self.n_joints = n
        self.n_rows = len(self.noises)
        self.std = np.stack(
            [
                np.stack(
                    [
                        per_joint("std_q", m.std_q, n, nonnegative=True),
                        per_joint("std_v", m.std_v, n, nonnegative=True),
                    ]
                )
                for m in self.noises
            ]
        )  # (B, 2, n)
        self._gens = [m.generator() for m in self.noises]
        self._raw = np.empty((self.n_rows, 0, 2, n))  # standard normals, (B, m, 2, n)
        self._pos = 0

    def rows(self, lo: int, hi: int) -> NoiseStreams:
        """Streams of plants lo..hi-1 (fresh generators, same numbers)."""
        return NoiseStreams(self.noises[lo:hi], self.n_joints)

    def _refill(self, m: int) -> None:
        """Draw the next m updates of every stream (a generator's numbers do not depend on m)."""
        if self._raw.shape[1] != m:
            self._raw = np.empty((self.n_rows, m, 2, self.n_joints))
        for g, row in zip(self._gens, self._raw, strict=True):
            g.standard_normal(out=row)
        self._pos = 0

    def next(self) -> tuple[np.ndarray, np.ndarray]:
        """(dq, dv) of the next control update, each (B, n) (rad, rad/s)."""
        if self._pos == self._raw.shape[1]:
            self._refill(self.BLOCK)
        x = self._raw[:, self._pos] * self.std  # (B, 2, n)
        self._pos += 1
        return x[:, 0], x[:, 1]

    def take(
        self, m: int, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(dq, dv) of the next m control updates, each (m, B, n) C-contiguous: m :meth:`next`.

        The same numbers as m calls of :meth:`next`, drawn in fewer generator calls. ``out``:
        two arrays of at least m rows to write into (the first m are returned): a driver that
        is done with the last block reuses its memory instead of faulting in new pages.
        """
        B, n = self.n_rows, self.n_joints
        if (
            out is not None
            and out[0] is not out[1]
            and out[0].shape[0] >= m
            and out[0].shape[1:] == (B, n)
        ):
            dq, dv = out[0][:m], out[1][:m]
        else:
            dq = np.empty((m, B, n))
            dv = np.empty((m, B, n))
        o = 0
        while o < m:
            if self._pos == self._raw.shape[1]:  # one call per stream for what is left
                self._refill(max(self.BLOCK, m - o))
            c = min(m - o, self._raw.shape[1] - self._pos)
            _scaled_into(self._raw, self._pos, c, self.std, dq, dv, o)
            self._pos += c
            o += c
        return dq, dv


@njit(cache=True)
def _scaled_into(raw, pos, c, std, dq, dv, o):  # pragma: no cover - compiled
    """dq[o + t, b] = raw[b, pos + t, 0] std[b, 0], dv likewise with 1, for t < c."""
    for b in range(raw.shape[0]):  # raw read in order; the rows written stay in cache
        for t in range(c):
            for j in range(raw.shape[3]):
                dq[o + t, b, j] = raw[b, pos + t, 0, j] * std[b, 0, j]
                dv[o + t, b, j] = raw[b, pos + t, 1, j] * std[b, 1, j]
