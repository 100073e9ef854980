r"""The base classes a user subclasses: a controller, and a gain scheduler for the CTC.

- :class:`Controller`: override :meth:`Controller.torque` (numpy, on (B, n) arrays) or
  :meth:`Controller.law_stage` (a compiled law, :mod:`puma_fuzzy.sim.stages`); the
  simulator calls :meth:`Controller.command` (``torque`` plus the optional saturation) or the
  stages. Per-row parameters (``row_parameters``) are sliced with the states.
- :class:`GainScheduler`: ``gains(e, edot) -> (Kp, Kv)``, possibly with per-row parameters;
  :meth:`GainScheduler.gain_stage` hands the simulation kernel its compiled schedule.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ..contracts import ScheduleBlock
from ..errors import ConfigurationError

__all__ = ["Controller", "GainScheduler"]


class GainScheduler:
    """Base class of gain schedulers: diagonal CTC gains from the tracking error.

    Override :meth:`gains`; :meth:`command` (the CTC's commanded acceleration with the gains)
    and :meth:`rows` have defaults. ``n_rows`` is B when the parameters are per row.
    """

    n_joints: int
    n_rows: int | None = None

    def gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) of the shape of ``e`` ((n,) or (B, n), rad and rad/s in; 1/s^2, 1/s out)."""
        raise NotImplementedError(f"{type(self).__name__} must override gains(self, e, edot)")

    def command(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(a_d + Kv (v_d - v) + Kp (q_d - q), Kp, Kv)``: the CTC's command, rad/s^2."""
        e = q_d - q
        ed = v_d - v
        Kp, Kv = self.gains(e, ed)
        return a_d + Kv * ed + Kp * e, Kp, Kv

    def rows(self, lo: int, hi: int) -> GainScheduler:
        """Return the scheduler of rows lo..hi-1 (itself when it has no per-row parameters)."""
        return self

    def compiled(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the packed arrays of the fused fuzzy kernel, when :meth:`command` is that kernel.

        None (the default): the compiled step does not apply and the Python loop runs.
        """
        return None

    def gain_stage(self, n_rows: int) -> tuple[Any, np.ndarray, np.ndarray] | None:
        """Return the schedule as a gain stage of the kernel: (function, floats, ints), or None.

        A :func:`~puma_fuzzy.sim.stages.gain_stage` function and its parameters; ``n_rows``
        is the run's B. The default: the fused fuzzy kernel of :meth:`compiled`, else the
        blocks of :meth:`compiled_blocks`, else None (the controller runs in Python).
        Override it to hand in a schedule of one's own as a compiled function.
        """
        from . import laws
        from .scheduler_kernels import is_tabulated, pack_blocks

        fused = self.compiled()
        if fused is not None:  # two tabulated systems (the paper's) get the lean fast stage
            stage = laws.fuzzy_gains if is_tabulated(*fused) else laws.fuzzy_gains_general
            return (stage, *laws.fuzzy_parameters(*fused))
        blocks = self.compiled_blocks()
        if blocks is None:
            return None
        F, I = pack_blocks(blocks, n_rows, self.n_joints)  # noqa: E741
        return laws.scheduled_gains, F, I

    def compiled_blocks(self) -> list[ScheduleBlock] | None:
        """Return the schedule as blocks of rows for the compiled step, or None (Python loop).

        Each block is (kind, rows, floats, ints), evaluated by
        :func:`~puma_fuzzy.control.scheduler_kernels.block_args` with the same operations
        as :meth:`command`. The default: the fused kernel of :meth:`compiled` as one block of
        every row, or None.
        """
        fused = self.compiled()
        if fused is None:
            return None
        return [(0, self.n_rows, fused[0], fused[1])]  # 0: BLOCK_FUSED of scheduler_kernels


class Controller:
    r"""Base class of the controllers: subclass it and override :meth:`torque`.

    ``torque(t, q, v, q_d, v_d, a_d)`` receives float64 arrays of shape (B, n) (B = 1 in
    :func:`~puma_fuzzy.simulate`) and returns the joint torque (B, n) in N m. The controller's
    model is ``self.robot`` (a :class:`~puma_fuzzy.model.robot.Robot`, possibly different from
    the plant); in a run the simulator binds the model of each row to ``self.model`` (a
    :class:`Dynamics`: the same robot for all rows, or each plant's own), so a law written
    with ``self.model.inverse_dynamics(q, v, a)`` and ``self.model.gravity(q)`` runs unchanged
    for one plant and for ten thousand.

    Args:
        robot: the model the controller believes in.
        torque_limit: None, ``"urdf"`` (``robot.tau_max``) or N m per joint: :meth:`command`
            clips the torque to [-limit, limit].
        name: label used in tables and plots.

    Per-row parameters: list the names of array attributes with a leading axis of B rows in
    ``row_parameters``; :meth:`rows` slices them (and calls ``rows`` on attributes that have
    one, such as a scheduler), so the worker pool can split the rows between processes.
    Optional gain logging: override :meth:`logged_gains`.

    """

    row_parameters: tuple[str, ...] = ()

    def __init__(self, robot: Any, *, torque_limit: Any = None, name: str | None = None):
        self.robot = robot
        self.name = type(self).__name__ if name is None else str(name)
        self.tau_limit = _torque_limit(robot, torque_limit)
        self.model: Any = None  # bound by bind(); see model_for()

    # ---- the law ------------------------------------------------------------------------
    def torque(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
    ) -> np.ndarray:
        """Joint torque (B, n), N m, for states and references of shape (B, n) at time t (s).

        The default runs :meth:`law_stage` once (a compiled law written once serves both);
        override this, or :meth:`law_stage`.
        """
        stage = self.law_stage(q.shape[0])
        if stage is None:
            raise NotImplementedError(
                f"{type(self).__name__} must override torque(self, t, q, v, q_d, v_d, a_d) -> tau "
                "or law_stage(self, n_rows)"
            )
        from ..sim.stages import evaluate

        tau, Kp, Kv = evaluate(stage, self.model_for(q.shape[0]), t, q, v, q_d, v_d, a_d)
        self._stage_gains = (Kp, Kv)
        return tau

    def command(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        q_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
    ) -> np.ndarray:
        """:meth:`torque`, clipped to the torque limit when there is one (what the plant gets)."""
        tau = self.torque(t, q, v, q_d, v_d, a_d)
        if self.tau_limit is not None:
            tau = np.clip(tau, -self.tau_limit, self.tau_limit)
        return tau

    def law(self) -> Any:
        """Return what the simulator calls per control update (:meth:`command` or :meth:`torque`).

        :meth:`torque` itself when there is no limit to clip and ``command`` is the base's.
        """
        if self.tau_limit is None and type(self).command is Controller.command:
            return self.torque
        return self.command

    def evaluate(
        self, t: float, q: Any, v: Any, q_d: Any, v_d: Any, a_d: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate a checked :meth:`command` for one state (n,) or a batch (B, n) -> (tau, Kp, Kv).

        For use outside a simulation (the simulator calls :meth:`command` directly). Gains are
        NaN when the controller does not log them.

        Raises:
            InputError: wrong shapes or non-finite values.

        """
        from .._validation import state_array

        n = self.n_joints
        arrays = [
            state_array(name, x, n)
            for name, x in (("q", q), ("v", v), ("q_d", q_d), ("v_d", v_d), ("a_d", a_d))
        ]
        one = all(a.ndim == 1 for a in arrays)
        rows = np.broadcast_arrays(*[np.atleast_2d(a) for a in arrays])
        X = [np.ascontiguousarray(a, dtype=np.float64) for a in rows]
        tau = np.asarray(self.command(float(t), *X), dtype=np.float64)
        g = self.logged_gains()
        nan = np.full(tau.shape, np.nan)
        Kp, Kv = (
            (nan, nan)
            if g is None
            else (np.broadcast_to(g[0], tau.shape).copy(), np.broadcast_to(g[1], tau.shape).copy())
        )
        if one:
            return tau[0], Kp[0], Kv[0]
        return tau, Kp, Kv

    def logged_gains(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(Kp, Kv) used by the last :meth:`torque` call, (B, n), for the log; None: not logged.

        The default: the gain stage's output when :meth:`torque` ran :meth:`law_stage`.
        """
        return getattr(self, "_stage_gains", None)

    def law_stage(self, n_rows: int) -> Any:
        """Return the law as stages of the simulation kernel (a ``LawStage``), or None.

        None (the default): the kernel calls :meth:`command` and :meth:`logged_gains` in
        Python at each control update (numba's object mode). A compiled law is
        a :func:`~puma_fuzzy.sim.stages.law_stage` function with its parameters and a gain
        stage (:class:`~puma_fuzzy.sim.stages.LawStage`); ``n_rows`` is the run's B. The
        built-in controllers return theirs only when :meth:`torque` and :meth:`command` are
        their own (a subclass that overrides either runs its override).
        """
        return None

    # ---- rows and models ------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        """Number of joints of the controller's model."""
        return int(self.robot.nv)

    @property
    def n_rows(self) -> int | None:
        """B when the controller carries per-row parameters, else None.

        Raises:
            ConfigurationError: per-row parameters with different numbers of rows.

        """
        rows = {}
        for name in self.row_parameters:
            value = getattr(self, name)
            m = getattr(value, "n_rows", None) if hasattr(value, "rows") else None
            if m is None and isinstance(value, np.ndarray) and value.ndim == 2:
                m = value.shape[0]
            if m is not None:
                rows[name] = int(m)
        if len(set(rows.values())) > 1:
            raise ConfigurationError(
                f"per-row parameters of {type(self).__name__} have different numbers of rows: "
                f"{rows}; give every per-row parameter one row per plant"
            )
        return next(iter(rows.values()), None)

    def rows(self, lo: int, hi: int) -> Controller:
        """Return a copy restricted to rows lo..hi-1 of its per-row parameters and bound model."""
        out = copy.copy(self)
        for name in self.row_parameters:
            value = getattr(self, name)
            if hasattr(value, "rows"):
                setattr(out, name, value.rows(lo, hi))
            elif isinstance(value, np.ndarray) and value.ndim == 2:
                setattr(out, name, value[lo:hi])
        if self.model is not None:
            out.model = self.model.rows(lo, hi)
        return out

    def with_rows(self, **params: np.ndarray) -> Controller:
        """Return a copy with per-row values (B, n) for some of its ``row_parameters``.

        Raises:
            ConfigurationError: a name that is not one of this controller's row parameters.

        """
        out = copy.copy(self)
        for name, value in params.items():
            if name not in self.row_parameters:
                raise ConfigurationError(
                    f"{type(self).__name__} has no per-row parameter {name!r}; its row "
                    f"parameters are {list(self.row_parameters)}"
                )
            setattr(out, name, np.asarray(value, dtype=np.float64))
        out.validate()
        return out

    def validate(self) -> None:
        """Check the parameters together (override; called after :meth:`with_rows`)."""

    def bind(self, model: Any) -> Controller:
        """Return a copy whose ``self.model`` is ``model`` (the run's :class:`Dynamics`)."""
        out = copy.copy(self)
        out.model = model
        return out

    def model_for(self, B: int) -> Any:
        """``self.model`` if bound, else (outside a simulation) this robot's dynamics for B rows."""
        if self.model is None:
            from ..model.dynamics import RobotDynamics

            self.model = RobotDynamics.shared(self.robot)
        return self.model

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (stored in result metadata)."""
        return {
            "type": type(self).__name__,
            "name": self.name,
            "torque_limit": None if self.tau_limit is None else self.tau_limit.tolist(),
        }

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, robot={getattr(self.robot, 'name', '?')!r})"
        )


def _torque_limit(robot: Any, torque_limit: Any) -> np.ndarray | None:
    """None, "urdf" or N m per joint -> a read-only (n,) array of limits, or None (no limit)."""
    if torque_limit is None:
        return None
    n = int(robot.nv)
    if isinstance(torque_limit, str):
        if torque_limit != "urdf":
            raise ConfigurationError(
                f"torque_limit must be None, 'urdf' or N m per joint; got {torque_limit!r}"
            )
        lim: np.ndarray = np.array(robot.tau_max, dtype=np.float64)
    else:
        try:
            arr: np.ndarray = np.asarray(torque_limit, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"torque_limit must be None, 'urdf' or N m per joint; got {torque_limit!r}"
            ) from exc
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
