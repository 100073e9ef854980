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

Every controller has ``torque(t, q, v, q_d, v_d, a_d) -> (tau, Kp, Kv)`` for one state (n,)
or a batch (B, n) (numpy broadcasting over the leading axis), and an unchecked one-state
fast path ``stepper()`` for the simulator's inner loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import per_joint, state_array
from ..errors import ConfigurationError

__all__ = [
    "ComputedTorqueController",
    "PDGravityController",
    "PAPER_KP",
    "PAPER_KV",
    "classical_ctc",
    "fuzzy_ctc",
    "max_gain_ctc",
    "pd_gravity",
    "scheduler_gain_bounds",
]

PAPER_KP = 300.0  # 1/s^2, the paper's classical Kp = diag(300, 300, 300)
PAPER_KV = 35.0  # 1/s, the paper's classical Kv = diag(35, 35, 35)

Stepper = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    tuple[np.ndarray, np.ndarray, np.ndarray],
]


def _torque_limit(robot: Any, torque_limit: Any) -> np.ndarray | None:
    n = robot.nv
    if torque_limit is None:
        return None
    if isinstance(torque_limit, str):
        if torque_limit != "urdf":
            raise ConfigurationError(
                f"torque_limit must be None, 'urdf' or N m per joint; got {torque_limit!r}"
            )
        lim = np.asarray(robot.tau_max, dtype=np.float64).copy()
    else:
        arr = np.asarray(torque_limit, dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ConfigurationError(
                f"torque_limit must be a scalar or one value per joint ({n},) in N m; got shape "
                f"{arr.shape}"
            )
        lim = arr.copy()
    if np.isnan(lim).any() or not (lim > 0).all():
        raise ConfigurationError(
            f"torque limits must be > 0 N m (inf for none); got {lim.tolist()}"
        )
    if np.isinf(lim).all():
        return None
    lim.flags.writeable = False
    return lim


def _check_scheduler(scheduler: Any, n: int) -> None:
    if not hasattr(scheduler, "gains") or not callable(scheduler.gains):
        raise ConfigurationError(
            f"scheduler must have .gains(e, edot) -> (Kp, Kv); got {scheduler!r}"
        )
    m = getattr(scheduler, "n_joints", None)
    if m is not None and int(m) != n:
        raise ConfigurationError(
            f"scheduler has {m} joints but the controller's robot has {n}; build the scheduler "
            f"with n_joints={n}"
        )


def _freeze_gains_and_limit(controller: Any) -> None:
    """Check Kp, Kv (> 0, scalar or per joint), store them read-only, resolve the torque limit.

    For the frozen controller dataclasses, from their ``__post_init__``.
    """
    n = controller.robot.nv
    for name in ("Kp", "Kv"):
        k = per_joint(name, getattr(controller, name), n, positive=True)
        k.flags.writeable = False
        object.__setattr__(controller, name, k)
    limit = _torque_limit(controller.robot, controller.torque_limit)
    object.__setattr__(controller, "tau_limit", limit)


def scheduler_gain_bounds(scheduler: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest (Kp, Kv) the scheduler can output, per joint (1/s^2, 1/s).

    Uses the scheduler's declared bounds (``kp_max``/``kv_max`` or ``kp_range``/``kv_range``)
    when present; otherwise the maximum of ``gains`` over a grid of errors.
    """
    for hi_p, hi_v in (("kp_max", "kv_max"), ("Kp_max", "Kv_max")):
        if hasattr(scheduler, hi_p) and hasattr(scheduler, hi_v):
            return (
                per_joint("Kp max", getattr(scheduler, hi_p), n),
                per_joint("Kv max", getattr(scheduler, hi_v), n),
            )
    for rp, rv in (("kp_range", "kv_range"), ("kp_bounds", "kv_bounds")):
        if hasattr(scheduler, rp) and hasattr(scheduler, rv):
            kp = np.asarray(getattr(scheduler, rp), dtype=float)
            kv = np.asarray(getattr(scheduler, rv), dtype=float)
            return per_joint("Kp max", kp.max(axis=-1), n), per_joint("Kv max", kv.max(axis=-1), n)
    # Fall back: probe over a grid of errors (rad, rad/s) wide enough to saturate any normalisation.
    g = np.concatenate([-np.logspace(-6, 3, 60)[::-1], [0.0], np.logspace(-6, 3, 60)])
    E, Ed = np.meshgrid(g, g)
    e = np.repeat(E.reshape(-1, 1), n, axis=1)
    ed = np.repeat(Ed.reshape(-1, 1), n, axis=1)
    Kp, Kv = scheduler.gains(e, ed)
    return np.asarray(Kp).max(axis=0), np.asarray(Kv).max(axis=0)


@dataclass(frozen=True, eq=False)
class ComputedTorqueController:
    """CTC on ``robot`` (the controller's model), fixed gains or a gain ``scheduler``.

    Args:
        robot: the model the controller believes in.
        Kp, Kv: fixed diagonal gains (1/s^2, 1/s), scalar or per joint; ignored with a scheduler.
        scheduler: object with ``gains(e, edot) -> (Kp, Kv)``, evaluated at every control step.
        friction_compensation: add the model's friction F(v) to the torque.
        torque_limit: None, ``"urdf"`` (robot.tau_max) or N m per joint.
        name: label used in tables and plots.

    """

    robot: Any
    Kp: Any = PAPER_KP
    Kv: Any = PAPER_KV
    scheduler: Any = None
    friction_compensation: bool = True
    torque_limit: Any = None
    name: str = "CTC"
    tau_limit: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.scheduler is not None:
            _check_scheduler(self.scheduler, self.robot.nv)
        _freeze_gains_and_limit(self)

    @property
    def n_joints(self) -> int:
        """Number of joints of the controller's model."""
        return int(self.robot.nv)

    def gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) for errors of shape (n,) or (B, n)."""
        if self.scheduler is None:
            shape = np.shape(e)
            return np.broadcast_to(self.Kp, shape).copy(), np.broadcast_to(self.Kv, shape).copy()
        Kp, Kv = self.scheduler.gains(e, edot)
        return np.asarray(Kp, dtype=np.float64), np.asarray(Kv, dtype=np.float64)

    def torque(
        self, t: float, q: Any, v: Any, q_d: Any, v_d: Any, a_d: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the law (validated) for one state (n,) or a batch (B, n) -> (tau, Kp, Kv).

        ``t`` (s) is accepted for a uniform interface; the law does not depend on it.
        """
        n = self.n_joints
        q, v, q_d, v_d, a_d = (
            state_array(name, x, n)
            for name, x in (("q", q), ("v", v), ("q_d", q_d), ("v_d", v_d), ("a_d", a_d))
        )
        if q.ndim == 1 and v.ndim == 1 and q_d.ndim == 1 and v_d.ndim == 1 and a_d.ndim == 1:
            return self.stepper()(q, v, q_d, v_d, a_d)
        q, v, q_d, v_d, a_d = np.broadcast_arrays(q, v, q_d, v_d, a_d)
        e, ed = q_d - q, v_d - v
        Kp, Kv = self.gains(e, ed)
        a_cmd = a_d + Kv * ed + Kp * e
        tau = np.asarray(
            self.robot.inverse_dynamics(q, v, a_cmd, friction=self.friction_compensation)
        )
        if self.tau_limit is not None:
            tau = np.clip(tau, -self.tau_limit, self.tau_limit)
        return tau, Kp, Kv

    def stepper(self) -> Stepper:
        """Unchecked one-state law ``f(q, v, q_d, v_d, a_d) -> (tau, Kp, Kv)`` for inner loops."""
        rnea = self.robot._rnea
        fric = self.robot._friction
        lim = self.tau_limit
        clip = np.clip
        comp = bool(self.friction_compensation)
        if self.scheduler is None:
            Kp, Kv = self.Kp.copy(), self.Kv.copy()

            def law(q, v, qd, vd, ad):
                tau = rnea(q, v, ad + Kv * (vd - v) + Kp * (qd - q))
                if comp:
                    tau = tau + fric(v)
                if lim is not None:
                    tau = clip(tau, -lim, lim)
                return tau, Kp, Kv

            return law
        command = getattr(self.scheduler, "_command1", None)
        if command is not None:  # one fused kernel: errors, gains and the command a_cmd

            def fused_law(q, v, qd, vd, ad):
                a_cmd, Kp, Kv = command(q, v, qd, vd, ad)
                tau = rnea(q, v, a_cmd)
                if comp:
                    tau = tau + fric(v)
                if lim is not None:
                    tau = clip(tau, -lim, lim)
                return tau, Kp, Kv

            return fused_law
        sched = getattr(self.scheduler, "_gains1", None) or self.scheduler.gains

        def fuzzy_law(q, v, qd, vd, ad):
            e = qd - q
            ed = vd - v
            Kp, Kv = sched(e, ed)
            tau = rnea(q, v, ad + Kv * ed + Kp * e)
            if comp:
                tau = tau + fric(v)
            if lim is not None:
                tau = clip(tau, -lim, lim)
            return tau, Kp, Kv

        return fuzzy_law

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (for result metadata)."""
        d: dict[str, Any] = {
            "type": "ctc",
            "name": self.name,
            "friction_compensation": bool(self.friction_compensation),
            "torque_limit": None if self.tau_limit is None else self.tau_limit.tolist(),
        }
        if self.scheduler is None:
            d.update(Kp=self.Kp.tolist(), Kv=self.Kv.tolist())
        else:
            d["scheduler"] = type(self.scheduler).__name__
        return d


@dataclass(frozen=True, eq=False)
class PDGravityController:
    """PD plus gravity compensation on ``robot``: tau = Kp e + Kv e' + G(q) [+ F(v)].

    Kp (N m/rad) and Kv (N m s/rad) are scalars or per joint.
    """

    robot: Any
    Kp: Any
    Kv: Any
    friction_compensation: bool = False
    torque_limit: Any = None
    name: str = "PD+G"
    tau_limit: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _freeze_gains_and_limit(self)

    @property
    def n_joints(self) -> int:
        """Number of joints of the controller's model."""
        return int(self.robot.nv)

    def torque(
        self, t: float, q: Any, v: Any, q_d: Any, v_d: Any, a_d: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the law (validated) for one state or a batch -> (tau, Kp, Kv); a_d unused."""
        n = self.n_joints
        q, v, q_d, v_d, a_d = (
            state_array(name, x, n)
            for name, x in (("q", q), ("v", v), ("q_d", q_d), ("v_d", v_d), ("a_d", a_d))
        )
        q, v, q_d, v_d = np.broadcast_arrays(q, v, q_d, v_d)
        tau = self.Kp * (q_d - q) + self.Kv * (v_d - v) + np.asarray(self.robot.gravity(q))
        if self.friction_compensation:
            tau = tau + np.asarray(self.robot.friction(v))
        if self.tau_limit is not None:
            tau = np.clip(tau, -self.tau_limit, self.tau_limit)
        shape = tau.shape
        return tau, np.broadcast_to(self.Kp, shape).copy(), np.broadcast_to(self.Kv, shape).copy()

    def stepper(self) -> Stepper:
        """Unchecked one-state law for inner loops."""
        rnea = self.robot._rnea
        fric = self.robot._friction
        zero = np.zeros(self.n_joints)
        Kp, Kv = self.Kp.copy(), self.Kv.copy()
        lim = self.tau_limit
        comp = bool(self.friction_compensation)

        def law(q, v, qd, vd, ad):
            tau = Kp * (qd - q) + Kv * (vd - v) + rnea(q, zero, zero)
            if comp:
                tau = tau + fric(v)
            if lim is not None:
                tau = np.clip(tau, -lim, lim)
            return tau, Kp, Kv

        return law

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict."""
        return {
            "type": "pd_gravity",
            "name": self.name,
            "Kp": self.Kp.tolist(),
            "Kv": self.Kv.tolist(),
            "friction_compensation": bool(self.friction_compensation),
            "torque_limit": None if self.tau_limit is None else self.tau_limit.tolist(),
        }


def classical_ctc(
    robot: Any, Kp: Any = PAPER_KP, Kv: Any = PAPER_KV, *, name: str = "CTC", **kwargs: Any
) -> ComputedTorqueController:
    """Classical CTC with fixed gains (paper: Kp = 300 1/s^2, Kv = 35 1/s)."""
    return ComputedTorqueController(robot, Kp=Kp, Kv=Kv, name=name, **kwargs)


def _default_scheduler(n: int) -> Any:
    from .scheduler import paper_scheduler

    try:
        return paper_scheduler(n_joints=n)
    except TypeError:
        return paper_scheduler()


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
