r"""Sliding-mode computed torque with a boundary layer: the textbook robust alternative.

.. math::
    \tau = \hat M(q)\,\bigl(\ddot q_d + \lambda \dot e + k\,\mathrm{sat}(s/\phi)\bigr)
    + \hat C(q, \dot q)\dot q + \hat G(q) [+ \hat F(\dot q)],\qquad
    s = \dot e + \lambda e,\quad e = q_d - q

per joint (Slotine and Li, *Applied Nonlinear Control*, 1991, ch. 7; Spong, Hutchinson and
Vidyasagar, *Robot Modeling and Control*, robust inverse dynamics): :math:`\lambda` (1/s)
the slope of the sliding surface, :math:`k` (rad/s^2) the switching gain, :math:`\phi`
(rad/s) the width of the boundary layer, :math:`\mathrm{sat}(x) = \min(1, \max(-1, x))`.

With an exact model the surface obeys :math:`\dot s = -k\,\mathrm{sat}(s/\phi)`: outside the
layer s falls at the rate k, inside it decays as :math:`e^{-k t/\phi}`, and on the surface
:math:`\dot e = -\lambda e`. Inside the layer the law is the CTC with
:math:`K_v = \lambda + k/\phi`, :math:`K_p = \lambda k/\phi` (so the paper's Kp = 300,
Kv = 35 is :math:`\lambda = 15`, :math:`k/\phi = 20` with a wide layer); outside it the
correction is bounded by k, which is what buys robustness to the model's error.

:class:`SlidingModeController` is an ordinary :class:`~puma_fuzzy.control.base.Controller`
(``torque`` in numpy on the controller's model) whose parameters may be (B, n), one
candidate per row, and whose law runs in the simulation kernel as the compiled stage
:func:`~puma_fuzzy.control.laws.sliding_mode_law` (the same IEEE operations in the same
order as ``torque``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from ..sim.stages import LawStage, no_gains
from .base import Controller
from .controllers import per_row_parameter

__all__ = ["SLIDING_MODE_PAPER_EQUIVALENT", "SlidingModeController", "sliding_mode_ctc"]

#: (lam 1/s, k rad/s^2, phi rad/s): inside its layer (|s| < 10 rad/s) the paper's classical
#: CTC, Kv = lam + k/phi = 35 1/s and Kp = lam k/phi = 300 1/s^2.
SLIDING_MODE_PAPER_EQUIVALENT = (15.0, 200.0, 10.0)


class SlidingModeController(Controller):
    r"""Sliding-mode CTC with a boundary layer (module docstring for the law).

    Args:
        robot: the model the controller believes in.
        lam: sliding-surface slope :math:`\lambda`, 1/s: scalar, (n,) or (B, n) per row.
        k: switching gain, rad/s^2: likewise.
        phi: boundary-layer width, rad/s: likewise.
        friction_compensation: add the model's friction F(v) to the torque.
        torque_limit: None, ``"urdf"`` (robot.tau_max) or N m per joint.
        name: label used in tables and plots.

    Raises:
        InputError: a parameter of the wrong shape, non-finite or not > 0.

    """

    row_parameters = ("lam", "k", "phi")

    def __init__(
        self,
        robot: Any,
        lam: Any = SLIDING_MODE_PAPER_EQUIVALENT[0],
        k: Any = SLIDING_MODE_PAPER_EQUIVALENT[1],
        phi: Any = SLIDING_MODE_PAPER_EQUIVALENT[2],
        friction_compensation: bool = True,
        torque_limit: Any = None,
        name: str = "sliding-mode CTC",
    ):
        super().__init__(robot, torque_limit=torque_limit, name=name)
        n = self.n_joints
        self.lam = per_row_parameter("lam", lam, n)
        self.k = per_row_parameter("k", k, n)
        self.phi = per_row_parameter("phi", phi, n)
        self.friction_compensation = bool(friction_compensation)
        self.validate()

    def validate(self) -> None:
        """Check that lam, k, phi are finite, > 0, (n,) or (B, n) (after :meth:`with_rows`)."""
        n = self.n_joints
        for name in self.row_parameters:
            x = np.asarray(getattr(self, name))
            if x.ndim not in (1, 2) or x.shape[-1] != n:
                raise InputError(
                    f"{name} must be a scalar, ({n},) per joint or (B, {n}) per row; got shape "
                    f"{x.shape}"
                )
            if not (np.isfinite(x).all() and (x > 0).all()):
                raise InputError(f"{name} must be finite and > 0 everywhere; got {x.tolist()!r}")
        self.n_rows  # noqa: B018 - raises on per-row parameters of different lengths

    def acceleration(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> np.ndarray:
        r"""Return the commanded acceleration, rad/s^2 (B, n).

        :math:`\ddot q_d + \lambda \dot e + k\,\mathrm{sat}(s/\phi)`, :math:`s = \dot e +
        \lambda e`.
        """
        e = q_d - q
        ed = v_d - v
        x = np.clip((ed + self.lam * e) / self.phi, -1.0, 1.0)
        return a_d + self.lam * ed + self.k * x

    def torque(self, t, q, v, q_d, v_d, a_d):  # noqa: D102 - documented in the class
        a = self.acceleration(q, v, q_d, v_d, a_d)
        model = self.model if self.model is not None else self.model_for(q.shape[0])
        return model.inverse_dynamics(q, v, a, self.friction_compensation)

    def law_stage(self, n_rows: int) -> LawStage | None:
        """Return the compiled law :func:`~.laws.sliding_mode_law` (None: a subclass's override)."""
        from . import laws

        own = SlidingModeController
        if type(self).torque is not own.torque or type(self).command is not Controller.command:
            return None
        if type(self).acceleration is not own.acceleration:
            return None
        n = self.n_joints
        p = [np.asarray(getattr(self, k), float).reshape(-1, n) for k in self.row_parameters]
        R = max(x.shape[0] for x in p)
        F = np.concatenate([np.broadcast_to(x, (R, n)).ravel() for x in p])
        I = np.array([int(self.friction_compensation), R], dtype=np.int64)  # noqa: E741
        z1, zi = np.zeros(1), np.zeros(1, dtype=np.int64)
        return LawStage(laws.sliding_mode_law, F, I, no_gains, z1, zi, tau_limit=self.tau_limit)

    def describe(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict (for result metadata)."""
        d = super().describe()
        d.update(
            type="sliding_mode",
            lam=np.asarray(self.lam).tolist(),
            k=np.asarray(self.k).tolist(),
            phi=np.asarray(self.phi).tolist(),
            friction_compensation=self.friction_compensation,
        )
        return d


def sliding_mode_ctc(
    robot: Any,
    lam: Any = SLIDING_MODE_PAPER_EQUIVALENT[0],
    k: Any = SLIDING_MODE_PAPER_EQUIVALENT[1],
    phi: Any = SLIDING_MODE_PAPER_EQUIVALENT[2],
    **kwargs: Any,
) -> SlidingModeController:
    """Sliding-mode CTC; the defaults are the paper's classical CTC inside a 10 rad/s layer."""
    return SlidingModeController(robot, lam=lam, k=k, phi=phi, **kwargs)
