r"""Controller families for tuning: a parameter space and a builder for B candidates at once.

A family names its parameters (:class:`Param`: bounds, log scale, a step, one value for all
joints or one per joint) and builds ONE controller whose per-row parameters hold B
candidates (row b = candidate b), so a whole optimiser batch runs as rows of one
:func:`~puma_fuzzy.simulate_batch`. Parameters reach :meth:`Family.build` as (B, n) arrays
(a shared parameter repeated over the joints), in SI units.

Families here:

- :class:`FixedGains`: CTC with fixed diagonal gains Kp (1/s^2), Kv (1/s).
- :class:`FuzzyFamily`: CTC with the paper's fuzzy scheduler; K_min may fall below the
  classical gains, K_max = ratio x K_min, G1, G2 and the SN/SP peak of the five sets.
- :class:`RampFamily`: CTC with the analytic ramp schedule
  (:class:`~puma_fuzzy.control.ramp_scheduler.RampScheduler`), the same six gain parameters.
- :class:`SlidingModeFamily`: sliding-mode CTC with a boundary layer
  (:class:`~puma_fuzzy.control.sliding_mode.SlidingModeController`): the surface slope lam
  (1/s), the switching gain k (rad/s^2) and the layer width phi (rad/s), per joint.

A user's family: subclass :class:`Family`, set ``name`` and ``space``, override ``build``
(docs/study.md has an example).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.controllers import ComputedTorqueController
from ..control.ramp_scheduler import RampScheduler
from ..control.scheduler import FuzzyGainScheduler
from ..control.sliding_mode import SlidingModeController
from ..control.stacked import StackedScheduler
from ..errors import ConfigurationError

__all__ = ["Family", "FixedGains", "FuzzyFamily", "Param", "RampFamily", "SlidingModeFamily"]


@dataclass(frozen=True)
class Param:
    """A tuned parameter: uniform (or log-uniform) on [low, high], optionally on a grid.

    Attributes:
        low, high: bounds, in the parameter's SI unit (low < high; low > 0 for ``log``).
        log: sample on a log scale.
        step: grid spacing (linear scale only), or None for continuous.
        per_joint: one value per joint (names ``name[0]``, ``name[1]``, ...) or one shared.

    """

    low: float
    high: float
    log: bool = False
    step: float | None = None
    per_joint: bool = False

    def __post_init__(self) -> None:
        for label in ("low", "high"):
            x = getattr(self, label)
            if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
                raise ConfigurationError(
                    f"Param {label}={x!r} must be a number (the bound, in the parameter's SI "
                    "unit); e.g. Param(50.0, 2000.0, log=True)"
                )
        lo, hi = float(self.low), float(self.high)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigurationError(
                f"Param needs finite low < high; got low={self.low!r}, high={self.high!r}"
            )
        if self.log and lo <= 0:
            raise ConfigurationError(f"a log-scale Param needs low > 0; got low={self.low!r}")
        if self.step is not None and (self.log or not float(self.step) > 0):
            raise ConfigurationError(
                f"step must be > 0 and only on a linear scale; got step={self.step!r}, "
                f"log={self.log}"
            )


def _space(values: Mapping[str, Any]) -> tuple[dict[str, Param], dict[str, np.ndarray]]:
    """Split family arguments into tuned Params and fixed values (scalars or per joint)."""
    space, fixed = {}, {}
    for name, value in values.items():
        if isinstance(value, Param):
            space[name] = value
            continue
        try:
            arr = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.ndim > 1 or not np.isfinite(arr).all():
            raise ConfigurationError(
                f"{name} must be a Param(low, high, ...) to tune, or a finite number or one "
                f"number per joint to fix; got {value!r}"
            )
        arr.flags.writeable = False
        fixed[name] = arr
    return space, fixed


class Family:
    """Base class of controller families.

    Attributes:
        name: label of the family (in results and figures).
        space: name -> :class:`Param` of the tuned parameters.
        fixed: name -> value of parameters held fixed (given to :meth:`build` like the
            others).

    """

    name: str = "family"
    space: dict[str, Param]
    fixed: dict[str, np.ndarray]

    def __init__(self, name: str | None = None, **parameters: Any):
        self.space, self.fixed = _space(parameters)
        if name is not None:
            self.name = str(name)

    def build(self, robot: Any, params: dict[str, np.ndarray], **options: Any) -> Any:
        """Return one controller with B rows (row b = candidate b) from (B, n) parameters.

        ``options`` are the controller settings common to all candidates (e.g.
        ``torque_limit``).
        """
        raise NotImplementedError(f"{type(self).__name__} must override build(robot, params)")

    def group_key(self, params: dict[str, np.ndarray]) -> np.ndarray | None:
        """Sort key of the candidates (B,) that :func:`tune` groups into blocks, or None.

        Override when candidates with equal keys share something costly to build (the fuzzy
        family: one fuzzy system per distinct peak); None keeps the optimiser's order.
        """
        return None

    def complete(self, params: Mapping[str, np.ndarray], B: int, n: int) -> dict[str, np.ndarray]:
        """Add the fixed parameters (as (B, n) arrays) to the tuned ones."""
        out = {k: np.asarray(v, dtype=np.float64) for k, v in params.items()}
        for k, v in self.fixed.items():
            if v.ndim == 1 and v.shape != (n,):
                raise ConfigurationError(
                    f"{k} is fixed at {v.tolist()}, {v.size} values for a {n}-joint arm; "
                    f"give one number or {n}"
                )
            out[k] = np.broadcast_to(v, (B, n)).copy()
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, tuned={list(self.space)})"


class FixedGains(Family):
    r"""CTC with fixed gains: :math:`\Gamma_0 = \ddot q_d + K_v \dot e + K_p e`.

    Args:
        Kp: 1/s^2, a :class:`Param` to tune or a fixed number.
        Kv: 1/s, likewise.
        name: label.

    """

    name = "fixed gains"

    def __init__(
        self,
        Kp: Any = Param(50.0, 5000.0, log=True, per_joint=True),
        Kv: Any = Param(5.0, 200.0, log=True, per_joint=True),
        *,
        name: str | None = None,
    ):
        super().__init__(name, Kp=Kp, Kv=Kv)

    def build(self, robot: Any, params: dict[str, np.ndarray], **options: Any) -> Any:
        """CTC whose (B, n) gains are the candidates'."""
        return ComputedTorqueController(
            robot, Kp=params["Kp"], Kv=params["Kv"], name=self.name, **options
        )


class _ScheduledFamily(Family):
    """Shared parametrisation of the scheduled families: K_max = ratio x K_min."""

    def gain_bounds(self, params: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            "G1": params["G1"],
            "G2": params["G2"],
            "Kp_min": params["Kp_min"],
            "Kp_max": params["Kp_min"] * params["Kp_ratio"],
            "Kv_min": params["Kv_min"],
            "Kv_max": params["Kv_min"] * params["Kv_ratio"],
        }


_SCHEDULE_DEFAULTS: dict[str, Any] = {
    "Kp_min": Param(50.0, 2000.0, log=True),
    "Kp_ratio": Param(1.0, 6.0),
    "Kv_min": Param(5.0, 120.0, log=True),
    "Kv_ratio": Param(1.0, 4.0),
    "G1": Param(1.0, 200.0, log=True),  # 1/rad: 1/G1 from 0.3 to 57 deg
    "G2": Param(0.1, 20.0, log=True),  # s/rad
}


class FuzzyFamily(_ScheduledFamily):
    """CTC with the paper's fuzzy scheduler (magnitude mapping), shape included.

    Parameters (each a :class:`Param` or a number): ``Kp_min`` (1/s^2), ``Kp_ratio``
    (K_max / K_min >= 1), ``Kv_min`` (1/s), ``Kv_ratio``, ``G1`` (1/rad), ``G2`` (s/rad) and
    ``peak``, the position of the SN/SP peaks of :func:`~puma_fuzzy.fuzzy.paper_fis` in
    (0, 1) (0.5 in the paper). Candidates with different peaks need different fuzzy systems:
    their gains come from the blocks of a :class:`~puma_fuzzy.control.stacked.StackedScheduler`
    (one block per run of equal peaks; one inverse-dynamics call for all), so give ``peak`` a
    ``step`` (default 0.1) to keep the blocks few.
    """

    name = "fuzzy"

    def __init__(self, *, name: str | None = None, **parameters: Any):
        values = {**_SCHEDULE_DEFAULTS, "peak": Param(0.2, 0.8, step=0.1), **parameters}
        unknown = set(values) - set(_SCHEDULE_DEFAULTS) - {"peak"}
        if unknown:
            raise ConfigurationError(
                f"FuzzyFamily has no parameter {sorted(unknown)}; its parameters are "
                f"{[*_SCHEDULE_DEFAULTS, 'peak']}"
            )
        peak = values["peak"]
        if (isinstance(peak, Param) and peak.per_joint) or np.ndim(peak) > 0:
            raise ConfigurationError(
                "the fuzzy family's peak is one value for all joints (one fuzzy system feeds "
                "every joint); give peak=Param(low, high, step=...) without per_joint, or a number"
            )
        super().__init__(name, **values)

    def build(self, robot: Any, params: dict[str, np.ndarray], **options: Any) -> Any:
        """One CTC whose gains come, per run of rows with the same peak, from its fuzzy system."""
        from ..fuzzy.presets import paper_fis

        n = int(robot.nv)
        peaks = params["peak"][:, 0]
        bounds = self.gain_bounds(params)
        edges = [0, *(np.flatnonzero(np.diff(peaks) != 0) + 1).tolist(), peaks.size]
        parts = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            fis = paper_fis(peak=float(peaks[lo]))
            rows: dict[str, Any] = {k: v[lo:hi] for k, v in bounds.items()}
            parts.append(FuzzyGainScheduler(fis, fis, n_joints=n, **rows))
        sched = parts[0] if len(parts) == 1 else StackedScheduler(parts, np.diff(edges).tolist())
        return ComputedTorqueController(robot, scheduler=sched, name=self.name, **options)

    def group_key(self, params: dict[str, np.ndarray]) -> np.ndarray:
        """Candidates with equal keys share one fuzzy system (the tuner sorts them by it)."""
        return params["peak"][:, 0]


class RampFamily(_ScheduledFamily):
    """CTC with the analytic ramp schedule (:class:`~puma_fuzzy.control.RampScheduler`).

    Parameters as :class:`FuzzyFamily` without ``peak``.
    """

    name = "ramp"

    def __init__(self, *, name: str | None = None, **parameters: Any):
        values = {**_SCHEDULE_DEFAULTS, **parameters}
        unknown = set(values) - set(_SCHEDULE_DEFAULTS)
        if unknown:
            raise ConfigurationError(
                f"RampFamily has no parameter {sorted(unknown)}; its parameters are "
                f"{list(_SCHEDULE_DEFAULTS)}"
            )
        super().__init__(name, **values)

    def build(self, robot: Any, params: dict[str, np.ndarray], **options: Any) -> Any:
        """CTC with a per-row ramp scheduler."""
        sched = RampScheduler(int(robot.nv), **self.gain_bounds(params))
        return ComputedTorqueController(robot, scheduler=sched, name=self.name, **options)


class SlidingModeFamily(Family):
    r"""Sliding-mode CTC with a boundary layer: the textbook robust answer to model error.

    .. math::
        \Gamma_0 = \ddot q_d + \lambda \dot e + k\,\mathrm{sat}(s/\phi),\quad
        s = \dot e + \lambda e

    Inside a wide layer the law is a fixed-gain CTC (Kv = lam + k/phi, Kp = lam k/phi), so
    the family holds the classical CTC: lam = 15, k = 200, phi = 10 is Kp = 300, Kv = 35.

    Args:
        lam: surface slope, 1/s: a :class:`Param` to tune or a fixed number (per joint).
        k: switching gain, rad/s^2, likewise.
        phi: boundary-layer width, rad/s, likewise.
        name: label.

    """

    name = "sliding mode"

    def __init__(
        self,
        lam: Any = Param(1.0, 100.0, log=True, per_joint=True),
        k: Any = Param(1.0, 5000.0, log=True, per_joint=True),
        phi: Any = Param(0.01, 50.0, log=True, per_joint=True),
        *,
        name: str | None = None,
    ):
        super().__init__(name, lam=lam, k=k, phi=phi)

    def build(self, robot: Any, params: dict[str, np.ndarray], **options: Any) -> Any:
        """Sliding-mode CTC whose (B, n) lam, k, phi are the candidates'."""
        return SlidingModeController(
            robot, lam=params["lam"], k=params["k"], phi=params["phi"], name=self.name, **options
        )
