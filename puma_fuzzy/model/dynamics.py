r"""Joint-space dynamics of B models for the simulation core (the :class:`Dynamics` contract).

.. math::
    \ddot q = M(q)^{-1}\big(\tau - C(q,\dot q)\dot q - G(q) - F(\dot q)\big),\qquad
    \tau = M(q)\ddot q + C(q,\dot q)\dot q + G(q) + F(\dot q)

M, C, G from Pinocchio (ABA and RNEA), F the toolkit's friction
(:mod:`~puma_fuzzy.model.friction`). Rows are plants: either one model shared by any number
of rows (:meth:`RobotDynamics.shared`) or one model per row (:meth:`RobotDynamics.per_row`,
stacked Pinocchio models, :class:`~puma_fuzzy.model.batch_dynamics.BatchDynamics`). One row
calls Pinocchio directly (the fast path of a single run); inputs are unchecked float64
(B, n) arrays: the simulator validated them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError, NativeUnavailable
from .batch_dynamics import BatchDynamics
from .friction import JointFriction, sign_friction

__all__ = ["RobotDynamics"]


class RobotDynamics:
    """Dynamics of B rows built from :class:`~puma_fuzzy.model.robot.Robot` objects.

    Use :meth:`shared` (one robot, any number of rows) or :meth:`per_row` (one robot per row).
    ``options`` go to :class:`~puma_fuzzy.model.batch_dynamics.BatchDynamics` (method,
    group_size, threads, convention).
    """

    def __init__(self, robots: Sequence[Any], *, shared: bool, **options: Any):
        robots = list(robots)
        if not robots:
            raise ConfigurationError("dynamics need at least one robot (B >= 1); got none")
        n = int(robots[0].nv)
        for i, r in enumerate(robots):
            if int(r.nv) != n:
                raise ConfigurationError(
                    f"model {i} has {r.nv} joints, model 0 has {n}; use one arm"
                )
        self.robots = robots
        self.n_joints = n
        self.n_rows: int | None = None if shared else len(robots)
        self.options = {"threads": 1, **options}  # BatchDynamics options, kept for rows()
        self.friction = JointFriction.of(robots[:1] if shared else robots)
        self._sign = self.friction.model == "sign"  # one compiled call per friction term
        self._model = robots[0].model
        self._data = self._model.createData()
        # one row calls Pinocchio directly, in the ABA convention of the stacked rows, so a
        # row's numbers do not depend on how many rows run with it
        world = self.options.get("convention", "world") == "world"
        self._conv = pin.Convention.WORLD if world else pin.Convention.LOCAL
        self._batch: dict[int, BatchDynamics] = {}
        self._native: Any = None  # native_rows(), built on first use in each process
        self.name = str(getattr(robots[0], "name", "robot"))

    @classmethod
    def shared(cls, robot: Any, **options: Any) -> RobotDynamics:
        """One model for every row (the controller's nominal model, or identical plants)."""
        return cls([robot], shared=True, **options)

    @classmethod
    def per_row(cls, robots: Sequence[Any], **options: Any) -> RobotDynamics:
        """Row i uses ``robots[i]`` (its own inertias and friction)."""
        return cls(robots, shared=False, **options)

    # ---- rows ---------------------------------------------------------------------------
    def rows(self, lo: int, hi: int) -> RobotDynamics:
        """Rows lo..hi-1 (itself when shared)."""
        if self.n_rows is None:
            return self
        return RobotDynamics(self.robots[lo:hi], shared=False, **self.options)

    def _stacked(self, B: int) -> BatchDynamics:
        if self.n_rows is not None and B != self.n_rows:
            raise ConfigurationError(f"these dynamics have {self.n_rows} rows; got {B}")
        bd = self._batch.get(B)
        if bd is None:
            models = [r.model for r in self.robots] if self.n_rows else [self._model] * B
            bd = BatchDynamics(models, **self.options)
            self._batch[B] = bd
        return bd

    def describe(self) -> dict[str, Any]:
        """Describe the method and layout of the batch evaluation (for result metadata)."""
        if not self._batch:
            compiled = self._native is not None and not isinstance(self._native, str)
            return {"method": "native" if compiled else "single", "group_size": 1}
        bd = next(iter(self._batch.values()))
        return {"method": bd.method, "group_size": bd.group_size}

    # ---- the contract -----------------------------------------------------------------
    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Accelerations (B, n), rad/s^2, under torques tau (B, n), N m, friction included."""
        f = self.friction
        if self._sign:
            tau = sign_friction(f.Fv, f.Fc, v, tau, -1.0)
        else:
            tau = f.added_to(tau, v, -1.0)
        if q.shape[0] == 1:  # one row: Pinocchio directly (the single-run fast path)
            return pin.aba(self._model, self._data, q[0], v[0], tau[0], self._conv)[None, :]
        return self._stacked(q.shape[0]).run_unchecked("aba", q, v, tau).copy()

    def inverse_dynamics(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, friction: bool = True
    ) -> np.ndarray:
        """Torques (B, n), N m: M(q) a + C(q, v) v + G(q) (+ F(v))."""
        if q.shape[0] == 1:
            tau = pin.rnea(self._model, self._data, q[0], v[0], a[0])[None, :]
        else:
            tau = self._stacked(q.shape[0]).run_unchecked("rnea", q, v, a).copy()
        if not friction:
            return tau
        f = self.friction
        if self._sign:
            return sign_friction(f.Fv, f.Fc, v, tau, 1.0)
        return f.added_to(tau, v, 1.0)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q), (B, n), N m."""
        z = np.zeros_like(q)
        return self.inverse_dynamics(q, z, z, friction=False)

    def native_rows(self) -> Any:
        """Return these models' generated dynamics (a :class:`~.native.NativeRows`).

        Built once per process (the structure's library is generated at its first use on
        the machine). A build that fails warns once (:func:`~puma_fuzzy.model.native.fallback`).

        Raises:
            NativeUnavailable: they cannot be had; the message says why (the simulator then
                reaches these models through Pinocchio's bindings).

        """
        if self._native is None:
            from . import native

            method = self.options.get("method", "auto")
            if method != "auto":
                self._native = f"method={method!r} asks for the stacked Pinocchio models"
            elif native.disabled():
                self._native = native.status()
            elif self.friction.model != "sign":
                self._native = f"friction model {self.friction.model!r} (compiled step: 'sign')"
            else:
                reasons = [native.unsupported_reason(r.model) for r in self.robots]
                reason = next((x for x in reasons if x is not None), None)
                if reason is not None:
                    self._native = reason
                else:
                    try:
                        self._native = native.NativeRows.of(
                            [r.model for r in self.robots],
                            self.friction.Fv,
                            self.friction.Fc,
                            self._conv == pin.Convention.WORLD,
                            name=self.name,
                        )
                    except native.NativeBuildError as exc:
                        if isinstance(exc, native.cache.BuildInterrupted):
                            raise
                        self._native = native.fallback(str(exc))
                    except ConfigurationError as exc:
                        self._native = str(exc)
        if isinstance(self._native, str):
            raise NativeUnavailable(self._native)
        return self._native

    def __repr__(self) -> str:
        rows = "shared" if self.n_rows is None else f"{self.n_rows} rows"
        return f"RobotDynamics({self.name!r}, n={self.n_joints}, {rows})"

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_batch"] = {}
        state["_native"] = None
        state.pop("_data")
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._data = self._model.createData()
