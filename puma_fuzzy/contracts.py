r"""The contracts between the pieces of a closed loop, in one place.

Every piece works on B rows at once (B plants, or B candidates of a study); a single run is
B = 1. Arrays are float64 of shape (B, n), SI units (rad, rad/s, rad/s^2, N m, s).

- :class:`Dynamics`: joint-space dynamics of B models (each row its own parameters, or one
  model shared by all rows): forward and inverse dynamics with friction, gravity, friction.
  The plant of a simulation is a ``Dynamics``; so is the model a controller believes in.
- ``Controller`` and ``GainScheduler``, the base classes a user subclasses, live with the
  controllers (:mod:`puma_fuzzy.control.base`; ``pf.Controller``, ``pf.GainScheduler``).
- :class:`Reference`, :class:`Disturbance`: functions of time on the simulation grid.
- :class:`NoiseSource`: measurement noise, one reproducible stream per plant.

Per-row parameters: an object whose parameters have a leading axis of B rows (one candidate
per row) reports ``n_rows = B`` (``None`` when it applies to any number of rows) and returns
the sub-object of rows ``lo:hi`` from ``rows(lo, hi)``; the worker pool slices controllers,
schedulers, plants and noise streams with it, together with the states.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import ConfigurationError

__all__ = [
    "ScheduleBlock",
    "Disturbance",
    "Dynamics",
    "NoiseSource",
    "Reference",
    "check_rows",
]


@runtime_checkable
class Dynamics(Protocol):
    r"""Dynamics of B models: :math:`\tau = M(q)\ddot q + C(q,\dot q)\dot q + G(q) + F(\dot q)`."""

    n_rows: int | None  # B, or None when one shared model serves any number of rows
    n_joints: int

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Accelerations (B, n), rad/s^2, friction of each model included."""
        ...

    def inverse_dynamics(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, friction: bool = True
    ) -> np.ndarray:
        """Torques (B, n), N m: M a + C v + G (+ F(v))."""
        ...

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q), (B, n), N m."""
        ...

    def friction(self, v: np.ndarray) -> np.ndarray:
        """F(v), (B, n), N m."""
        ...

    def rows(self, lo: int, hi: int) -> Dynamics:
        """Return the models of rows lo..hi-1."""
        ...

    def describe(self) -> dict[str, Any]:
        """Return how the models are evaluated (JSON-ready, for the result's metadata)."""
        ...

    def native_rows(self) -> Any:
        """Return the models' generated dynamics (``NativeRows``).

        Raises:
            NativeUnavailable: they cannot be had (the reason is the message).

        """
        ...


#: A block of a compiled gain schedule (:meth:`GainScheduler.compiled_blocks`): (kind, rows,
#: floats, ints). ``kind`` names the kernel of :func:`~puma_fuzzy.control.scheduler_kernels.
#: block_args` that evaluates it (the schedulers own the kinds and their layouts);
#: ``rows`` is the block's row count, or None for every row of the run.
ScheduleBlock = tuple[int, "int | None", np.ndarray, np.ndarray]


@runtime_checkable
class Reference(Protocol):
    """Desired motion ``r(t) -> (q_d, v_d, a_d)``; t of shape (T,) gives three (T, n) arrays."""

    n_joints: int

    def __call__(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the reference at ``t`` (s): rad, rad/s, rad/s^2."""
        ...


@runtime_checkable
class Disturbance(Protocol):
    """External joint torque ``d(t)`` (N m), added to the commanded torque at the plant."""

    def __call__(self, t: Any) -> Any:
        """Torque at ``t`` (s), (n,) or (T, n) for t of shape (T,)."""
        ...


@runtime_checkable
class NoiseSource(Protocol):
    """Measurement noise on q and v, one reproducible stream per plant (see MeasurementNoise)."""

    def streams(self, n_plants: int, n_joints: int) -> Any:
        """Return the noise of plants 0..B-1 (an object whose ``next()`` gives (dq, dv))."""
        ...


def check_rows(what: str, obj: Any, B: int) -> None:
    """Raise ConfigurationError when ``obj`` carries per-row parameters for other than B rows."""
    m = getattr(obj, "n_rows", None)
    if m is not None and int(m) != B:
        raise ConfigurationError(
            f"{what} carries parameters for {m} rows but the run has B={B}; give one parameter "
            f"row per plant ({B}) or parameters shared by all rows"
        )


def __getattr__(name: str) -> Any:
    """``contracts.Controller`` and ``contracts.GainScheduler``: moved to control.base (0.2.0)."""
    if name in ("Controller", "GainScheduler"):
        import warnings

        from .control import base

        warnings.warn(
            f"puma_fuzzy.contracts.{name} moved to puma_fuzzy.control.base in 0.2.0 (also "
            f"pf.{name}); the old path is removed in 0.3.0",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(base, name)
    raise AttributeError(f"module 'puma_fuzzy.contracts' has no attribute {name!r}")
