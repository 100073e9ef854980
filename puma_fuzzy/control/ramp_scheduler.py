r"""An analytic gain schedule: the fuzzy scheduler with its fuzzy system replaced by a ramp.

Per joint i (e in rad, e' in rad/s):

.. math::
    K_{p,i} = K_{p,\min,i} + (K_{p,\max,i} - K_{p,\min,i})\,\min(1, G_{1,i} |e_i|),\qquad
    K_{v,i} = K_{v,\min,i} + (K_{v,\max,i} - K_{v,\min,i})\,\min(1, G_{2,i} |\dot e_i|)

This is :func:`~puma_fuzzy.control.scheduler.paper_scheduler` (magnitude mapping) with
u(x) = x instead of the five-rule system: the ablation that tells whether the fuzzy shape
matters, with the same six parameters. Gains come out in 1/s^2 and 1/s; every parameter may
be per row ((B, n): one candidate per batch row).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigurationError
from .base import GainScheduler
from .controllers import per_row_parameter
from .scheduler_kernels import BLOCK_RAMP

__all__ = ["RampScheduler"]

_G1 = 18.0 / np.pi  # 1/rad: 10 deg of error reaches K_max (as the fuzzy scheduler's G1)
_G2 = 3.0 / np.pi  # s/rad: 60 deg/s
_NAMES = ("G1", "G2", "Kp_min", "Kp_max", "Kv_min", "Kv_max")


class RampScheduler(GainScheduler):
    """Gains that grow linearly with |error| until G |error| = 1, then stay at K_max.

    Args:
        n_joints: number of joints n.
        G1, G2: ramp slopes (1/rad, s/rad), > 0: scalar, (n,) or (B, n).
        Kp_min, Kp_max, Kv_min, Kv_max: gain bounds (1/s^2, 1/s), 0 < K_min <= K_max.

    Raises:
        ConfigurationError: K_min > K_max, or per-row parameters with different row counts.
        InputError: non-finite or non-positive values, wrong shapes.

    """

    row_parameters = _NAMES
    G1: np.ndarray
    G2: np.ndarray
    Kp_min: np.ndarray
    Kp_max: np.ndarray
    Kv_min: np.ndarray
    Kv_max: np.ndarray

    def __init__(
        self,
        n_joints: int = 3,
        *,
        G1: Any = _G1,
        G2: Any = _G2,
        Kp_min: Any = 300.0,
        Kp_max: Any = 1200.0,
        Kv_min: Any = 35.0,
        Kv_max: Any = 70.0,
    ):
        if (
            isinstance(n_joints, bool)
            or not isinstance(n_joints, (int, np.integer))
            or n_joints < 1
        ):
            raise ConfigurationError(f"n_joints must be a positive integer; got {n_joints!r}")
        self.n_joints = int(n_joints)
        values = dict(G1=G1, G2=G2, Kp_min=Kp_min, Kp_max=Kp_max, Kv_min=Kv_min, Kv_max=Kv_max)
        for name, value in values.items():
            setattr(self, name, per_row_parameter(name, value, self.n_joints))
        rows = {getattr(self, k).shape[0] for k in _NAMES if getattr(self, k).ndim == 2}
        if len(rows) > 1:
            raise ConfigurationError(
                f"per-row parameters of RampScheduler have different numbers of rows "
                f"{sorted(rows)}; give every per-row parameter one row per plant"
            )
        self.n_rows = rows.pop() if rows else None
        for lo, hi in (("Kp_min", "Kp_max"), ("Kv_min", "Kv_max")):
            if (getattr(self, lo) > getattr(self, hi)).any():
                raise ConfigurationError(
                    f"{lo} must be <= {hi} on every joint and row; got {lo}="
                    f"{getattr(self, lo).tolist()}, {hi}={getattr(self, hi).tolist()}"
                )

    def gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) of the shape of ``e`` (1/s^2, 1/s) for errors e (rad) and e' (rad/s)."""
        rp = np.minimum(1.0, self.G1 * np.abs(e))
        rv = np.minimum(1.0, self.G2 * np.abs(edot))
        Kp = self.Kp_min + (self.Kp_max - self.Kp_min) * rp
        Kv = self.Kv_min + (self.Kv_max - self.Kv_min) * rv
        return Kp, Kv

    def compiled_blocks(self) -> list[Any] | None:
        """Return the ramp as one compiled block (parameters per row, or per joint if shared).

        None when :meth:`gains` or :meth:`command` is overridden.
        """
        if type(self).gains is not RampScheduler.gains or type(self).command is not (
            GainScheduler.command
        ):
            return None
        n = self.n_joints
        shape = (n,) if self.n_rows is None else (self.n_rows, n)
        F = np.concatenate([np.broadcast_to(getattr(self, k), shape).ravel() for k in _NAMES])
        return [(BLOCK_RAMP, self.n_rows, F, np.zeros(0, np.int64))]

    def rows(self, lo: int, hi: int) -> RampScheduler:
        """Return the scheduler of rows lo..hi-1 (itself when no parameter is per row)."""
        if self.n_rows is None:
            return self
        out = object.__new__(RampScheduler)
        out.__dict__.update(self.__dict__)
        for name in _NAMES:
            value = getattr(self, name)
            if value.ndim == 2:
                setattr(out, name, value[lo:hi])
        out.n_rows = hi - lo
        return out

    def __repr__(self) -> str:
        rows = "" if self.n_rows is None else f", {self.n_rows} rows"
        return f"RampScheduler(n_joints={self.n_joints}{rows})"
