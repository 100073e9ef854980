r"""Joint-space controllers, each evaluated on its OWN robot model (may differ from the plant).

Computed torque control (CTC), the paper's eq. (2) and (4):

.. math::
    \Gamma = \hat M(q)\,\Gamma_0 + \hat C(q, \dot q)\dot q + \hat G(q) + \hat F(\dot q),\qquad
    \Gamma_0 = \ddot q_d + K_v \dot e + K_p e,\quad e = q_d - q

computed in one Pinocchio call, ``rnea(q, v, Gamma0)``, plus the model's friction
:math:`\hat F(v) = F_v v + F_c\,\mathrm{sign}(v)` when friction compensation is on. With an
exact model the error obeys :math:`\ddot e + K_v \dot e + K_p e = 0`. Gains are diagonal,
Kp in 1/s^2, Kv in 1/s; fixed (:func:`classical_ctc`, paper Kp = 300, Kv = 35) or scheduled
at every control step by a fuzzy scheduler (:func:`fuzzy_ctc`).

PD plus gravity: :math:`\Gamma = K_p e + K_v \dot e + \hat G(q) [+ \hat F(\dot q)]`, gains in
N m/rad and N m s/rad.

Optional saturation clips each torque to ``[-tau_limit, tau_limit]`` (``"urdf"``: the
robot's effort limits).

Both are :class:`~puma_fuzzy.control.base.Controller` subclasses: ``torque(t, q, v, q_d, v_d,
a_d) -> tau`` on (B, n) arrays, evaluated on ``self.model`` (the controller's model of each
row, bound by the simulator), the same code for one plant and for a batch. Gains may be per
row ((B, n): one candidate per batch row).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from .._validation import finite_array, per_joint
from ..errors import ConfigurationError, InputError
from ..sim.stages import LawStage
from .base import Controller, GainScheduler

__all__ = [
    "ComputedTorqueController",
    "PDGravityController",
    "PAPER_KP",
    "PAPER_KV",
    "classical_ctc",
    "fuzzy_ctc",
    "max_gain_ctc",
    "pd_gravity",
    "per_row_parameter",
    "scheduler_gain_bounds",
]

PAPER_KP = 300.0  # 1/s^2, the paper's classical Kp = diag(300, 300, 300)
PAPER_KV = 35.0  # 1/s, the paper's classical Kv = diag(35, 35, 35)


def per_row_parameter(name: str, value: Any, n: int, *, positive: bool = True) -> np.ndarray:
    """Check a gain: scalar, (n,) per joint or (B, n) per row -> read-only (n,) or (B, n)."""
    arr = finite_array(name, value)
    if arr.ndim == 2:
        if arr.shape[1] != n or arr.shape[0] < 1:
            raise InputError(
                f"{name} must be a scalar, ({n},) per joint or (B, {n}) per row; got shape "
                f"{arr.shape}"
            )
        out = arr.copy()
        if positive and not (out > 0).all():
            raise InputError(f"{name} must be > 0 everywhere; got min {out.min()!r}")
    else:
        out = per_joint(name, value, n, positive=positive)
    out.flags.writeable = False
    return out


@njit(cache=True)
def _pd_command(q, v, qd, vd, ad, Kp, Kv):  # pragma: no cover - compiled
    """a_d + Kv (v_d - v) + Kp (q_d - q) for (B, n) states and (1 or B, n) gains, one call.

    The same IEEE operations, in the same order, as the numpy expression.
    """
    out = np.empty_like(q)
    pd_command_into(q, v, qd, vd, ad, Kp, Kv, out)
    return out


@njit(cache=True)
def pd_command_into(q, v, qd, vd, ad, Kp, Kv, out):  # pragma: no cover - compiled
    """:func:`_pd_command` written into ``out`` (B, n)."""
    one_p = Kp.shape[0] == 1
    one_v = Kv.shape[0] == 1
    for b in range(q.shape[0]):
        rp = 0 if one_p else b
        rv = 0 if one_v else b
        for j in range(q.shape[1]):
            out[b, j] = (
                ad[b, j] + Kv[rv, j] * (vd[b, j] - v[b, j]) + Kp[rp, j] * (qd[b, j] - q[b, j])
            )


def fixed_gain_stage(Kp: np.ndarray, Kv: np.ndarray, n: int) -> tuple[Any, np.ndarray, np.ndarray]:
    """Return the gain stage :func:`~.laws.fixed_gains` of gains (n,) or (B, n)."""
    from . import laws

    kp, kv = np.asarray(Kp, float).reshape(-1, n), np.asarray(Kv, float).reshape(-1, n)
    R = max(kp.shape[0], kv.shape[0])
    F = np.concatenate([np.broadcast_to(kp, (R, n)).ravel(), np.broadcast_to(kv, (R, n)).ravel()])
    return laws.fixed_gains, F, np.array([R, n], dtype=np.int64)


def scheduler_gain_bounds(scheduler: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest (Kp, Kv) the scheduler outputs, per joint (1/s^2, 1/s).

    Evaluated on a grid of errors (rad, rad/s) wide enough to saturate any normalisation.
    """
    g = np.concatenate([-np.logspace(-6, 3, 60)[::-1], [0.0], np.logspace(-6, 3, 60)])
    E, Ed = np.meshgrid(g, g)
    e = np.repeat(E.reshape(-1, 1), n, axis=1)
    ed = np.repeat(Ed.reshape(-1, 1), n, axis=1)
    Kp, Kv = scheduler.gains(e, ed)
    return np.asarray(Kp).max(axis=0), np.asarray(Kv).max(axis=0)


class ComputedTorqueController(Controller):
    r"""CTC on the controller's model, fixed gains or a gain ``scheduler``.

    .. math::
        \tau = \hat M(q)\,(\ddot q_d + K_v \dot e + K_p e) + \hat C\dot q + \hat G
        [+ \hat F(\dot q)]

    Args:
        robot: the model the controller believes in.
        Kp, Kv: fixed diagonal gains (1/s^2, 1/s): scalar, (n,) or (B, n) per row; ignored
            with a scheduler.
        scheduler: a :class:`~puma_fuzzy.control.base.GainScheduler`, evaluated at every
            control step.
        friction_compensation: add the model's friction F(v) to the torque.
        torque_limit: None, ``"urdf"`` (robot.tau_max) or N m per joint.
        name: label used in tables and plots.
        kp_scale, kv_scale: optional factors on the gains (scheduled or fixed), (n,) or (B, n).

    """

    row_parameters = ("Kp", "Kv", "scheduler", "kp_scale", "kv_scale")

    def __init__(
        self,
        robot: Any,
        Kp: Any = PAPER_KP,
        Kv: Any = PAPER_KV,
        scheduler: Any = None,
        friction_compensation: bool = True,
        torque_limit: Any = None,
        name: str = "CTC",
        *,
        kp_scale: Any = None,
        kv_scale: Any = None,
    ):
        super().__init__(robot, torque_limit=torque_limit, name=name)
        n = self.n_joints
        self.Kp = per_row_parameter("Kp", Kp, n)
        self.Kv = per_row_parameter("Kv", Kv, n)
        self.scheduler = scheduler
        self.friction_compensation = bool(friction_compensation)
        self.kp_scale = None if kp_scale is None else per_row_parameter("kp_scale", kp_scale, n)
        self.kv_scale = None if kv_scale is None else per_row_parameter("kv_scale", kv_scale, n)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        if scheduler is not None:
            if not isinstance(scheduler, GainScheduler):
                raise ConfigurationError(
                    f"scheduler must be a puma_fuzzy.control.base.GainScheduler (subclass it and "
                    f"override gains(e, edot) -> (Kp, Kv)); got {scheduler!r}"
                )
            m = getattr(scheduler, "n_joints", n)
            if int(m) != n:
                raise ConfigurationError(
                    f"scheduler has {m} joints but the controller's robot has {n}; build the "
                    f"scheduler with n_joints={n}"
                )
        self.validate()

    def validate(self) -> None:
        """Per-row Kp/Kv need fixed gains (a scheduler's gains are scaled by kp/kv_scale)."""
        if self.scheduler is not None and (self.Kp.ndim == 2 or self.Kv.ndim == 2):
            raise ConfigurationError(
                "Kp/Kv per row apply to fixed-gain controllers; this controller has a "
                "scheduler. Use kp_scale/kv_scale to scale the scheduled gains per row"
            )

    def gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) for errors (B, n): the scheduler's (or the fixed gains), times the scales."""
        if self.scheduler is None:
            Kp, Kv = self.Kp, self.Kv
        else:
            Kp, Kv = self.scheduler.gains(e, edot)
        if self.kp_scale is not None:
            Kp = self.kp_scale * Kp
        if self.kv_scale is not None:
            Kv = self.kv_scale * Kv
        return Kp, Kv

    def torque(self, t, q, v, q_d, v_d, a_d):  # noqa: D102 - documented in the class
        n = q.shape[-1]
        if self.kp_scale is None and self.kv_scale is None:
            if self.scheduler is not None:
                a_cmd, Kp, Kv = self.scheduler.command(q, v, q_d, v_d, a_d)  # one fused call
            else:
                Kp, Kv = self.Kp, self.Kv
                a_cmd = _pd_command(q, v, q_d, v_d, a_d, Kp.reshape(-1, n), Kv.reshape(-1, n))
        else:
            e = q_d - q
            ed = v_d - v
            Kp, Kv = self.gains(e, ed)
            a_cmd = a_d + Kv * ed + Kp * e
        self._last = (Kp, Kv)
        model = self.model if self.model is not None else self.model_for(q.shape[0])
        return model.inverse_dynamics(q, v, a_cmd, self.friction_compensation)

    def logged_gains(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(Kp, Kv) of the last torque call."""
        return self._last

    def law_stage(self, n_rows: int) -> LawStage | None:
        """Return the CTC law (:func:`~.laws.ctc_law`) with fixed or scheduled gains.

        Gain scales go to the law (it rescales the gain stage's output). None (its
        ``torque`` runs in Python) with a scheduler without a gain stage
        (:meth:`~puma_fuzzy.control.base.GainScheduler.gain_stage`), or an overridden
        ``torque`` or ``command``.
        """
        from . import laws

        own = ComputedTorqueController
        if type(self).torque is not own.torque or type(self).command is not Controller.command:
            return None
        if self.scheduler is None:
            gains = fixed_gain_stage(self.Kp, self.Kv, self.n_joints)
        else:
            gains = self.scheduler.gain_stage(n_rows)
            if gains is None:
                return None
        scales, rows = np.zeros(1), 0
        if self.kp_scale is not None or self.kv_scale is not None:
            _, scales, layout = fixed_gain_stage(
                np.ones(self.n_joints) if self.kp_scale is None else self.kp_scale,
                np.ones(self.n_joints) if self.kv_scale is None else self.kv_scale,
                self.n_joints,
            )  # the scales in fixed_gains' layout: s_p | s_v, (R, n) each
            rows = int(layout[0])
        ints = np.array([int(self.friction_compensation), rows])
        return LawStage(laws.ctc_law, scales, ints, *gains, tau_limit=self.tau_limit)

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (for result metadata)."""
        d = super().describe()
        d.update(type="ctc", friction_compensation=self.friction_compensation)
        if self.scheduler is None:
            d.update(Kp=self.Kp.tolist(), Kv=self.Kv.tolist())
        else:
            d["scheduler"] = type(self.scheduler).__name__
        return d


class PDGravityController(Controller):
    r"""PD plus gravity compensation: :math:`\tau = K_p e + K_v \dot e + \hat G(q) [+ \hat F]`.

    Kp (N m/rad) and Kv (N m s/rad): scalar, (n,) or (B, n) per row.
    """

    row_parameters = ("Kp", "Kv")

    def __init__(
        self,
        robot: Any,
        Kp: Any,
        Kv: Any,
        friction_compensation: bool = False,
        torque_limit: Any = None,
        name: str = "PD+G",
    ):
        super().__init__(robot, torque_limit=torque_limit, name=name)
        self.Kp = per_row_parameter("Kp", Kp, self.n_joints)
        self.Kv = per_row_parameter("Kv", Kv, self.n_joints)
        self.friction_compensation = bool(friction_compensation)

    def torque(self, t, q, v, q_d, v_d, a_d):  # noqa: D102 - documented in the class
        model = self.model_for(q.shape[0])
        tau = self.Kp * (q_d - q) + self.Kv * (v_d - v) + model.gravity(q)
        if self.friction_compensation:
            tau = tau + model.friction(v)
        return tau

    def logged_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the fixed (Kp, Kv)."""
        return self.Kp, self.Kv

    def law_stage(self, n_rows: int) -> LawStage | None:
        """Return :func:`~.laws.pd_gravity_law` (None when a subclass overrides a method)."""
        from . import laws

        own = PDGravityController
        if type(self).torque is not own.torque or type(self).command is not Controller.command:
            return None
        gains = fixed_gain_stage(self.Kp, self.Kv, self.n_joints)
        fc = np.array([int(self.friction_compensation)])
        return LawStage(laws.pd_gravity_law, np.zeros(1), fc, *gains, tau_limit=self.tau_limit)

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict."""
        d = super().describe()
        d.update(
            type="pd_gravity",
            Kp=self.Kp.tolist(),
            Kv=self.Kv.tolist(),
            friction_compensation=self.friction_compensation,
        )
        return d


def classical_ctc(
    robot: Any, Kp: Any = PAPER_KP, Kv: Any = PAPER_KV, *, name: str = "CTC", **kwargs: Any
) -> ComputedTorqueController:
    """Classical CTC with fixed gains (paper: Kp = 300 1/s^2, Kv = 35 1/s)."""
    return ComputedTorqueController(robot, Kp=Kp, Kv=Kv, name=name, **kwargs)


def _default_scheduler(n: int) -> Any:
    from .scheduler import paper_scheduler

    return paper_scheduler(n_joints=n)


def fuzzy_ctc(
    robot: Any, scheduler: Any = None, *, name: str = "Fuzzy CTC", **kwargs: Any
) -> ComputedTorqueController:
    """CTC whose Kp, Kv come from a fuzzy scheduler (default: ``paper_scheduler``)."""
    if scheduler is None:
        scheduler = _default_scheduler(robot.nv)
    return ComputedTorqueController(robot, scheduler=scheduler, name=name, **kwargs)


def max_gain_ctc(
    robot: Any, scheduler: Any = None, *, name: str = "CTC at fuzzy max gains", **kwargs: Any
) -> ComputedTorqueController:
    """Fixed-gain CTC at the scheduler's maximum gains: the baseline a fair comparison needs."""
    if scheduler is None:
        scheduler = _default_scheduler(robot.nv)
    kp, kv = scheduler_gain_bounds(scheduler, robot.nv)
    return ComputedTorqueController(robot, Kp=kp, Kv=kv, name=name, **kwargs)


def pd_gravity(
    robot: Any,
    Kp: Any = None,
    Kv: Any = None,
    *,
    name: str = "PD+G",
    **kwargs: Any,
) -> PDGravityController:
    """PD + gravity; default gains = paper CTC gains times diag M(0) (N m/rad, N m s/rad).

    That choice gives, at q = 0, the same per-joint stiffness and damping as the classical CTC,
    so the two differ only in the feed-forward and decoupling terms.
    """
    n = robot.nv
    if Kp is None or Kv is None:
        m_diag = np.diag(np.asarray(robot.mass_matrix(np.zeros(n))))
        Kp = PAPER_KP * m_diag if Kp is None else Kp
        Kv = PAPER_KV * m_diag if Kv is None else Kv
    return PDGravityController(robot, Kp=Kp, Kv=Kv, name=name, **kwargs)
