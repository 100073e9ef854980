r"""Cost of a controller on a set of conditions: named terms, weights, constraints.

Terms, per joint i and condition j (T = run duration, s):

==================  =======================================================  ===========
``ise``             :math:`\int_0^T e_i^2 dt`                                 rad^2 s
``iae``             :math:`\int_0^T |e_i| dt`                                 rad s
``rms_error``       :math:`\sqrt{\mathrm{ISE}/T}`                             rad
``rms_torque``      :math:`\sqrt{\frac1T\int \tau_i^2 dt}`                    N m
``variation_rate``  torque total variation per second, :math:`\sum|\Delta\tau_i|/T`  N m/s
``noise_torque``    torque the measurement adds,                              N m
                    :math:`\sqrt{\max(0,\ \mathrm{rms}(\tau_i)^2 - \mathrm{rms}(\tau^{ideal}_i)^2)}`
                    (:math:`\tau^{ideal}`: the same run with an ideal measurement)
``settling_time``   time to stay inside the band (T if it never does)         s
``peak_torque``     :math:`\max|\tau_i|`                                      N m
==================  =======================================================  ===========

A term's value is :math:`\sum_i w_i x_{ij}` (joint weights w, default 1), averaged over the
conditions; the cost is :math:`\sum_t W_t\,\overline{x_t} / s_t` with term weights W and
scales s (default 1; e.g. the classical CTC's values, making the cost relative).

Constraints, checked on every condition: peak torque per joint <= ``peak_torque`` (N m),
variation rate per joint <= ``variation_budget`` (N m/s), and no divergence. The violation
is the largest relative excess, :math:`\max(x / \text{limit} - 1)`; a candidate is feasible
when it is <= 0. An infeasible candidate's value is :data:`PENALTY` x (1 + violation), so it
ranks behind every feasible one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigurationError

__all__ = ["PENALTY", "TERMS", "Cost", "term_values"]

TERMS = (
    "ise",
    "iae",
    "rms_error",
    "rms_torque",
    "variation_rate",
    "noise_torque",
    "settling_time",
    "peak_torque",
)
PENALTY = 1e9  # value of an infeasible candidate, times (1 + violation)


def _per_joint(name: str, value: Any, n: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or np.isnan(arr).any() or not (arr > 0).all():
        raise ConfigurationError(
            f"{name} must be > 0, a scalar or one value per joint ({n},); got {value!r}"
        )
    return arr


@dataclass(frozen=True)
class Cost:
    """Weighted terms and constraints (see the module docstring for the definitions).

    Attributes:
        terms: term name -> weight W_t (>= 0).
        scales: term name -> scale s_t (> 0); missing terms have scale 1.
        joint_weights: w_i per joint (None: all 1).
        peak_torque: N m per joint (scalar or (n,)), or None for no limit.
        variation_budget: N m/s per joint, or None.

    """

    terms: Mapping[str, float] = field(default_factory=lambda: {"ise": 1.0})
    scales: Mapping[str, float] = field(default_factory=dict)
    joint_weights: Any = None
    peak_torque: Any = None
    variation_budget: Any = None

    def __post_init__(self) -> None:
        for what, names in (("terms", self.terms), ("scales", self.scales)):
            unknown = set(names) - set(TERMS)
            if unknown:
                raise ConfigurationError(
                    f"unknown cost {what} {sorted(unknown)}; the terms are {list(TERMS)}"
                )
        if not self.terms:
            raise ConfigurationError("a Cost needs at least one term, e.g. {'ise': 1.0}")
        for k, w in self.terms.items():
            if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
                raise ConfigurationError(f"weight of {k!r} must be a finite number >= 0; got {w!r}")
        for k, s in self.scales.items():
            if not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
                raise ConfigurationError(f"scale of {k!r} must be a finite number > 0; got {s!r}")

    @property
    def needs_ideal_run(self) -> bool:
        """Whether the cost uses ``noise_torque`` (a second run with an ideal measurement)."""
        return "noise_torque" in self.terms

    def check(self, n: int) -> None:
        """Check the per-joint settings for n joints."""
        _per_joint("joint_weights", self.joint_weights, n)
        _per_joint("peak_torque", self.peak_torque, n)
        _per_joint("variation_budget", self.variation_budget, n)

    def evaluate(self, per_joint: Mapping[str, np.ndarray], diverged: np.ndarray) -> dict[str, Any]:
        """Cost of K candidates from per-joint terms (K, C, n) and divergence flags (K, C).

        Returns ``value`` (K,), ``terms`` name -> (K,) condition means, ``violation`` (K,),
        ``feasible`` (K,).
        """
        K, C, n = next(iter(per_joint.values())).shape
        w = _per_joint("joint_weights", self.joint_weights, n)
        w = np.ones(n) if w is None else w
        means = {k: (x * w).sum(axis=2).mean(axis=1) for k, x in per_joint.items()}
        value = np.zeros(K)
        for k, W in self.terms.items():
            value = value + W * means[k] / float(self.scales.get(k, 1.0))
        violation = np.full(K, -np.inf)
        for key, limit in (
            ("peak_torque", self.peak_torque),
            ("variation_rate", self.variation_budget),
        ):
            lim = _per_joint(key, limit, n)
            if lim is not None:
                excess = (per_joint[key] / lim - 1.0).max(axis=(1, 2))
                violation = np.maximum(violation, excess)
        bad = diverged.any(axis=1) | ~np.isfinite(value)
        violation = np.where(bad, np.inf, violation)
        feasible = violation <= 0
        shown = np.where(np.isfinite(violation), violation, 1e3)
        value = np.where(feasible, value, PENALTY * (1.0 + np.maximum(shown, 0.0)))
        return {"value": value, "terms": means, "violation": violation, "feasible": feasible}


def term_values(
    metrics: Mapping[str, np.ndarray], duration: float, ideal: Mapping[str, np.ndarray] | None
) -> dict[str, np.ndarray]:
    """Per-joint terms from batch metrics (B, n); ``ideal``: those of the ideal-measurement twin."""
    T = float(duration)
    out = {
        "ise": metrics["rms_error"] ** 2 * T,
        "iae": metrics["iae"],
        "rms_error": metrics["rms_error"],
        "rms_torque": metrics["rms_torque"],
        "variation_rate": metrics["torque_variation"] / T,
        "settling_time": np.minimum(metrics["settling_time"], T),
        "peak_torque": metrics["peak_torque"],
    }
    if ideal is None:
        out["noise_torque"] = np.zeros_like(out["rms_torque"])
    else:
        out["noise_torque"] = np.sqrt(
            np.maximum(metrics["rms_torque"] ** 2 - ideal["rms_torque"] ** 2, 0.0)
        )
    return out
