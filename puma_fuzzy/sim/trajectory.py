"""Reference trajectories with analytic derivatives.

A trajectory is any object with ``n_joints`` and ``__call__(t) -> (q_d, v_d, a_d)``:
``t`` a scalar gives three arrays of shape (n,); ``t`` of shape (T,) gives (T, n).
Values are SI (rad, rad/s, rad/s^2); degrees only where the user asks for them.

- :class:`PaperTrajectory`: the paper's reference (Section IV), units ``"deg"`` (default)
  or ``"rad"``; the paper does not state units, and radians ask a Puma for torques in
  the kN m range.
- :class:`QuinticTrajectory`: rest-to-rest quintic point-to-point move, held at both ends.
- :class:`SinusoidTrajectory`: a sum of sinusoids per joint about an offset (the paper's
  form with other amplitudes, frequencies and phases; any arm).
- :class:`CallableTrajectory`: wraps a user function ``f(t) -> (q_d, v_d, a_d)``.
- :func:`as_trajectory`: accept any of the above (or a bare callable with ``n_joints``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._lean import lean
from .._validation import finite_array, grid_samples, per_joint
from ..errors import ConfigurationError, InputError

__all__ = [
    "CallableTrajectory",
    "PaperTrajectory",
    "QuinticTrajectory",
    "SinusoidTrajectory",
    "Trajectory",
    "as_trajectory",
    "sample_trajectory",
]

_UNITS = {"deg": np.pi / 180.0, "rad": 1.0}


@runtime_checkable
class Trajectory(Protocol):
    """Reference q_d(t) with its first two time derivatives (rad, rad/s, rad/s^2)."""

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        ...

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_d, v_d, a_d) at time(s) ``t`` (s)."""
        ...


def _time(t: Any) -> np.ndarray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1:
        raise InputError(f"t must be a scalar or a 1-D array of times (s); got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"t must be finite (s); got {t!r}")
    return arr


def _units_scale(units: str) -> float:
    if units not in _UNITS:
        raise ConfigurationError(
            f"units must be 'deg' or 'rad'; got {units!r}. The paper does not state its units: "
            "'deg' (the default) gives Puma-sized torques, 'rad' gives kN m."
        )
    return _UNITS[units]


@dataclass(frozen=True)
class PaperTrajectory:
    r"""The paper's reference, in ``units`` (then converted to rad).

    .. math::
        q_{d1} = 3 + 6(\sin t + \sin 2t),\quad
        q_{d2} = 2 + 4(\cos t + \sin 2t),\quad
        q_{d3} = 4 + 5(\sin t + \cos 2t)

    with its analytic velocity and acceleration. q_d(0) = [3, 6, 9] in ``units``.
    """

    units: str = "deg"
    n_joints: int = field(default=3, init=False)

    def __post_init__(self) -> None:
        _units_scale(self.units)

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_d, v_d, a_d) in rad, rad/s, rad/s^2 at time(s) ``t`` (s)."""
        tt = _time(t)
        flat = np.ascontiguousarray(tt.reshape(-1))
        q, v, a = (np.empty((flat.size, 3)) for _ in range(3))
        _paper_samples(flat, _units_scale(self.units), q, v, a)
        if tt.ndim == 0:
            return q[0], v[0], a[0]
        return q, v, a


@lean(error_model="numpy")
def _paper_samples(t, k, q, v, a):  # pragma: no cover - compiled
    r"""Write :class:`PaperTrajectory` at the times ``t`` (T,) into q, v, a (T, 3), times ``k``.

    One pass with one sine and cosine per sample (one ``sincos``); those of 2t by the double
    angle, :math:`\sin 2t = 2 \sin t \cos t`, :math:`\cos 2t = (\cos t - \sin t)(\cos t +
    \sin t)`: within a few ulp of numpy's ``sin(2 t)``, ``cos(2 t)``, and half the time of a
    second ``sincos`` (which was 6 % of a single fixed-gain run).
    """
    for i in range(t.shape[0]):
        x = t[i]
        s1, c1 = math.sin(x), math.cos(x)
        s2, c2 = 2.0 * s1 * c1, (c1 - s1) * (c1 + s1)
        q[i, 0] = k * (3.0 + 6.0 * (s1 + s2))
        q[i, 1] = k * (2.0 + 4.0 * (c1 + s2))
        q[i, 2] = k * (4.0 + 5.0 * (s1 + c2))
        v[i, 0] = k * (6.0 * (c1 + 2.0 * c2))
        v[i, 1] = k * (4.0 * (-s1 + 2.0 * c2))
        v[i, 2] = k * (5.0 * (c1 - 2.0 * s2))
        a[i, 0] = k * (6.0 * (-s1 - 4.0 * s2))
        a[i, 1] = k * (4.0 * (-c1 - 4.0 * s2))
        a[i, 2] = k * (5.0 * (-s1 - 4.0 * c2))


@dataclass(frozen=True)
class SinusoidTrajectory:
    r"""A sum of H sinusoids per joint about an offset, in ``units`` (then rad).

    .. math::
        q_{d,j}(t) = c_j + \sum_h A_{hj} \sin(\omega_h t + \varphi_{hj})

    with its analytic velocity and acceleration. ``offset`` (n,); ``amplitude`` and
    ``phase`` (rad) (H, n) or (n,) for H = 1; ``frequency`` (H,) in rad/s.

    Raises:
        InputError: arrays of inconsistent shapes or non-finite values.

    """

    offset: Any
    amplitude: Any
    frequency: Any
    phase: Any = 0.0
    units: str = "rad"
    n_joints: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        k = _units_scale(self.units)
        c = np.atleast_1d(finite_array("offset", self.offset))
        if c.ndim != 1:
            raise InputError(f"offset must be (n,) joint positions; got shape {c.shape}")
        n = c.size
        w = np.atleast_1d(finite_array("frequency", self.frequency))
        if w.ndim != 1:
            raise InputError(f"frequency must be (H,) in rad/s; got shape {w.shape}")
        H = w.size
        out = {}
        for name in ("amplitude", "phase"):
            x = finite_array(name, getattr(self, name))
            try:
                out[name] = np.broadcast_to(x, (H, n)).astype(np.float64)
            except ValueError:
                raise InputError(
                    f"{name} must be a scalar, ({n},) or ({H}, {n}) for {H} frequencies and "
                    f"{n} joints; got shape {x.shape}"
                ) from None
        object.__setattr__(self, "offset", c * k)
        object.__setattr__(self, "amplitude", out["amplitude"] * k)
        object.__setattr__(self, "frequency", w)
        object.__setattr__(self, "phase", out["phase"])
        object.__setattr__(self, "units", "rad")
        object.__setattr__(self, "n_joints", int(n))

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_d, v_d, a_d) in rad, rad/s, rad/s^2 at time(s) ``t`` (s)."""
        tt = _time(t)
        arg = tt[..., None, None] * self.frequency[:, None] + self.phase  # (..., H, n)
        A, w = self.amplitude, self.frequency[:, None]
        q = self.offset + (A * np.sin(arg)).sum(axis=-2)
        v = (A * w * np.cos(arg)).sum(axis=-2)
        a = -(A * w**2 * np.sin(arg)).sum(axis=-2)
        return q, v, a


@dataclass(frozen=True)
class QuinticTrajectory:
    r"""Rest-to-rest quintic move from ``q0`` to ``qf`` (in ``units``) over ``duration`` (s).

    With :math:`s = (t - t_0)/T` clipped to [0, 1]:
    :math:`q = q_0 + \Delta (10 s^3 - 15 s^4 + 6 s^5)`, zero velocity and acceleration
    at both ends; the reference holds ``q0`` before ``t0`` and ``qf`` after ``t0 + T``.
    """

    q0: Any
    qf: Any
    duration: float
    t0: float = 0.0
    units: str = "rad"
    n_joints: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        k = _units_scale(self.units)
        q0 = np.atleast_1d(finite_array("q0", self.q0))
        if q0.ndim != 1:
            raise InputError(f"q0 must be a 1-D array of joint positions; got shape {q0.shape}")
        qf = per_joint("qf", self.qf, q0.size)
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ConfigurationError(
                f"duration must be a finite time > 0 (s); got {self.duration!r}"
            )
        if not np.isfinite(self.t0):
            raise ConfigurationError(f"t0 must be a finite time (s); got {self.t0!r}")
        object.__setattr__(self, "q0", q0 * k)
        object.__setattr__(self, "qf", qf * k)
        object.__setattr__(self, "units", "rad")
        object.__setattr__(self, "n_joints", int(q0.size))

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_d, v_d, a_d) in rad, rad/s, rad/s^2 at time(s) ``t`` (s)."""
        tt = _time(t)
        T = float(self.duration)
        s = np.clip((tt - self.t0) / T, 0.0, 1.0)[..., None]
        inside = ((tt > self.t0) & (tt < self.t0 + T))[..., None]
        d = self.qf - self.q0
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        q = self.q0 + d * p
        v = np.where(inside, d * dp, 0.0)
        a = np.where(inside, d * ddp, 0.0)
        return q, v, a


@dataclass(frozen=True)
class CallableTrajectory:
    """Wrap ``fn(t) -> (q_d, v_d, a_d)`` (rad, rad/s, rad/s^2) for ``n_joints`` joints.

    ``fn`` is called with a scalar time; if ``vectorized=True`` it is called once with the
    whole time array and must return three (T, n) arrays. Values are checked: wrong shape
    or NaN/inf raise :class:`~puma_fuzzy.errors.InputError` naming the time.
    """

    fn: Callable[[Any], tuple[Any, Any, Any]]
    n_joints: int
    vectorized: bool = False

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise ConfigurationError(
                f"fn must be callable as fn(t) -> (q_d, v_d, a_d); got {self.fn!r}"
            )
        if not isinstance(self.n_joints, int | np.integer) or self.n_joints < 1:
            raise ConfigurationError(f"n_joints must be a positive int; got {self.n_joints!r}")

    def _one(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = self.fn(t)
        try:
            q, v, a = (np.asarray(x, dtype=np.float64) for x in out)
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"trajectory function must return (q_d, v_d, a_d) at t={t!r}; got {out!r}"
            ) from exc
        for name, x in (("q_d", q), ("v_d", v), ("a_d", a)):
            if x.shape != (self.n_joints,):
                raise InputError(
                    f"trajectory {name} at t={t!r} must have shape ({self.n_joints},); "
                    f"got {x.shape}"
                )
        return q, v, a

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_d, v_d, a_d) at time(s) ``t`` (s)."""
        tt = _time(t)
        if tt.ndim == 0:
            return self._one(float(tt))
        if self.vectorized:
            out = self.fn(tt)
            q, v, a = (np.asarray(x, dtype=np.float64) for x in out)
            for name, x in (("q_d", q), ("v_d", v), ("a_d", a)):
                if x.shape != (tt.size, self.n_joints):
                    raise InputError(
                        f"vectorized trajectory {name} must have shape "
                        f"({tt.size}, {self.n_joints}); got {x.shape}"
                    )
            return q, v, a
        rows = [self._one(float(ti)) for ti in tt]
        n = self.n_joints
        if not rows:
            empty = np.zeros((0, n))
            return empty, empty.copy(), empty.copy()
        q, v, a = (np.array([r[i] for r in rows]) for i in range(3))
        return q, v, a


def as_trajectory(obj: Any, n_joints: int | None = None) -> Trajectory:
    """Return ``obj`` as a :class:`Trajectory`.

    Accepts a trajectory object, ``"paper"`` (degrees), or a plain callable (then
    ``n_joints`` is required).
    """
    if isinstance(obj, str):
        if obj == "paper":
            return PaperTrajectory()
        raise ConfigurationError(f"unknown trajectory name {obj!r}; expected 'paper' or an object")
    if hasattr(obj, "n_joints") and callable(obj):
        return obj
    if callable(obj):
        if n_joints is None:
            raise ConfigurationError(
                "a plain trajectory function needs n_joints: wrap it as "
                "CallableTrajectory(fn, n_joints=N)"
            )
        return CallableTrajectory(obj, int(n_joints))
    raise ConfigurationError(
        f"trajectory must be callable as trajectory(t) -> (q_d, v_d, a_d); got {obj!r}"
    )


def sample_trajectory(
    trajectory: Trajectory, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate ``trajectory`` on the time grid ``t`` (T,) and check every value.

    Returns three C-contiguous (T, n) float64 arrays.

    Raises:
        InputError: a value is NaN/inf (the message names the time and joint) or a shape is wrong.

    """
    n = int(trajectory.n_joints)
    q, v, a = trajectory(t)
    out = []
    for name, x in (("q_d", q), ("v_d", v), ("a_d", a)):
        hint = "; a reference must be finite everywhere on [0, t_final]"
        out.append(grid_samples(f"trajectory {name}", x, t, n, hint=hint))
    return out[0], out[1], out[2]
