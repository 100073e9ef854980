r"""Joint friction, the toolkit's own term of the equation of motion (Pinocchio has none).

.. math::
    F(\dot q) = F_v \dot q + F_c\,\mathrm{sign}(\dot q)
    \quad\text{or, smooth,}\quad F_v \dot q + F_c \tanh(\dot q / v_s)

Fv in N m s/rad, Fc in N m, v_s in rad/s; Fv, Fc of shape (n,) (one model) or (B, n) (one
row per plant). One definition, used by :class:`~puma_fuzzy.model.robot.Robot` and by the
batch dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .._lean import lean
from ..errors import ConfigurationError

__all__ = [
    "FRICTION_MODELS",
    "JointFriction",
    "sign_friction",
    "sign_friction_into",
    "sign_friction_rows",
]

FRICTION_MODELS = ("sign", "tanh")


@dataclass(frozen=True, eq=False)
class JointFriction:
    """Viscous + dry friction of one model ((n,) coefficients) or of B models ((B, n))."""

    Fv: np.ndarray  # N m s/rad
    Fc: np.ndarray  # N m
    model: str = "sign"
    velocity_scale: float = 0.01  # rad/s, tanh model only

    def __post_init__(self) -> None:
        if self.model not in FRICTION_MODELS:
            raise ConfigurationError(
                f"friction model {self.model!r}; expected one of {FRICTION_MODELS}"
            )

    @classmethod
    def of(cls, robots: list) -> JointFriction:
        """Friction of one Robot ((n,) coefficients) or of several ((B, n), one row each).

        Raises:
            ConfigurationError: the robots use different friction models or tanh scales.

        """
        models = {r.friction_model for r in robots}
        scales = {float(r.friction_velocity_scale) for r in robots}
        if len(models) > 1 or (models == {"tanh"} and len(scales) > 1):
            raise ConfigurationError(
                f"every model of a batch must use the same friction model (and tanh velocity "
                f"scale); got {sorted(models)} with scales {sorted(scales)}"
            )
        if len(robots) == 1:
            Fv = np.array(robots[0].viscous_friction, dtype=np.float64)
            Fc = np.array(robots[0].coulomb_friction, dtype=np.float64)
        else:
            Fv = np.stack([np.asarray(r.viscous_friction, dtype=np.float64) for r in robots])
            Fc = np.stack([np.asarray(r.coulomb_friction, dtype=np.float64) for r in robots])
        return cls(Fv, Fc, models.pop(), scales.pop())

    def __call__(self, v: np.ndarray) -> np.ndarray:
        """F(v) for v of shape (n,) or (B, n), N m."""
        if self.model == "tanh":
            return self.Fv * v + self.Fc * np.tanh(v / self.velocity_scale)
        if v.ndim == 2 and v.dtype == np.float64:
            return sign_friction(self.Fv, self.Fc, v, None, 0.0)
        return self.Fv * v + self.Fc * np.sign(v)

    def added_to(self, tau: np.ndarray, v: np.ndarray, sign: float) -> np.ndarray:
        """Return tau + sign * F(v) for (B, n) float64 arrays, in one compiled call."""
        if self.model == "tanh" or v.ndim != 2:
            return tau + sign * self(v)
        return sign_friction(self.Fv, self.Fc, v, tau, sign)

    def rows(self, lo: int, hi: int) -> JointFriction:
        """Coefficients of rows lo..hi-1 (itself for one shared model)."""
        if self.Fv.ndim == 1:
            return self
        return JointFriction(self.Fv[lo:hi], self.Fc[lo:hi], self.model, self.velocity_scale)


@njit(cache=True)
def sign_friction(fv, fc, v, tau, sign):  # pragma: no cover - compiled
    """Fv v + Fc sign(v) for v (B, n), Fv and Fc (n,) or (B, n), in one compiled call.

    The same IEEE operations as ``Fv * v + Fc * np.sign(v)``: bitwise equal; NaN propagates.
    With ``tau`` (B, n): tau + sign * F(v) instead (sign = +1 or -1).
    """
    out = np.empty_like(v)
    sign_friction_into(fv, fc, v, tau, sign, out)
    return out


@njit(cache=True)
def sign_friction_into(fv, fc, v, tau, sign, out):  # pragma: no cover - compiled
    """:func:`sign_friction` written into ``out`` (B, n) (which may be ``tau`` itself)."""
    sign_friction_rows(fv.reshape(-1, v.shape[1]), fc.reshape(-1, v.shape[1]), v, tau, sign, out)


@lean(error_model="numpy", inline="always")
def sign_friction_rows(Fv, Fc, v, tau, sign, out):  # pragma: no cover - compiled
    """:func:`sign_friction_into` for coefficients already (1 or B, n): no reshape, no counts.

    The simulation kernel's dynamics stage calls it every step.
    """
    shared = Fv.shape[0] == 1
    for b in range(v.shape[0]):
        r = 0 if shared else b
        for j in range(v.shape[1]):
            x = v[b, j]
            s = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (0.0 if x == 0.0 else x))
            f = Fv[r, j] * x + Fc[r, j] * s
            out[b, j] = f if tau is None else (tau[b, j] + f if sign > 0 else tau[b, j] - f)
