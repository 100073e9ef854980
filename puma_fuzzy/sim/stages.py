r"""The stage interface of the one simulation kernel: gain schedule, control law, dynamics.

The kernel (:mod:`~puma_fuzzy.sim.compiled_step`) knows no law, scheduler or robot. At each
control update it calls two compiled stages that the controller hands in
(:meth:`~puma_fuzzy.contracts.Controller.law_stage`), then the plant's forward dynamics:

1. the **gain stage** ``gains(e, e', a_d, F, I, g) -> status`` writes
   :math:`g_0 = \ddot q_d + K_v \dot e + K_p e` (rad/s^2), :math:`g_1 = K_p`,
   :math:`g_2 = K_v`, all (B, n), from :math:`e = q_d - q_m`, :math:`\dot e = \dot q_d - \dot
   q_m`; F (float64) and I (int64) are its parameters, flat;
2. the **law stage** ``law(t, q_m, v_m, q_d, v_d, a_d, g, F, I, dyn, tau) -> status`` writes
   the torque (B, n), N m, before the controller's limit; ``dyn`` is the controller's own
   model as a :data:`DYN` tuple, reached through :func:`inverse_dynamics` and
   :func:`add_friction`;
3. the plant: :func:`forward_dynamics` on the plants' :data:`DYN`.

Stages are numba functions compiled with :data:`GAINS_SIGNATURE` / :data:`LAW_SIGNATURE`
(the decorators :func:`gain_stage` and :func:`law_stage`) and reach the kernel as numba
first-class functions (:class:`Stage`), so the kernel is compiled once, and cached, for every
law. A status is :data:`OK` (0), :data:`BAD_INPUT` (a non-finite error, say) or
:data:`RAISED` (a Python stage raised; :func:`raised` returns the exception).

Python stages: a controller without a compiled law runs as :func:`python_law`, which calls
its ``command`` (and ``logged_gains``) through numba's object mode; a model the generated
dynamics cannot hold runs through Pinocchio's Python bindings the same way. Both are entries of
a registry of callbacks (:func:`register`), released after the run.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit, objmode, types
from numba.core.types.function_type import WrapperAddressProtocol
from numba.experimental.function_type import _get_wrapper_address

from ..model import native
from ..model.friction import sign_friction_into

__all__ = [
    "BAD_INPUT",
    "DYN",
    "GAINS_SIGNATURE",
    "LAW_SIGNATURE",
    "OK",
    "RAISED",
    "DynamicsStage",
    "LawStage",
    "Stage",
    "add_friction",
    "forward_dynamics",
    "gain_stage",
    "inverse_dynamics",
    "law_stage",
    "no_gains",
    "python_law",
]

OK, BAD_INPUT, RAISED = 0, 1, 2

_B2 = types.float64[:, ::1]  # (B, n)
_B3 = types.float64[:, :, ::1]  # (3, B, n)
_F1 = types.float64[::1]
_I1 = types.int64[::1]
#: A model as the kernel sees it: (ints, handles, Fv, Fc). ints = [rnea address, aba
#: address, world, callback slot (-1: the generated dynamics)]; handles (R,) the rows'
#: parameter rows; Fv, Fc (R, n) the sign-friction coefficients.
DYN = types.Tuple((_I1, _I1, _B2, _B2))
#: gains(e, e', a_d, F, I, g (3, B, n)) -> status
GAINS_SIGNATURE = types.int64(_B2, _B2, _B2, _F1, _I1, _B3)
#: law(t, q_m, v_m, q_d, v_d, a_d, g (3, B, n), F, I, dyn, tau) -> status
LAW_SIGNATURE = types.int64(types.float64, _B2, _B2, _B2, _B2, _B2, _B3, _F1, _I1, DYN, _B2)


def gain_stage(fn: Any) -> Any:
    """Compile ``fn`` as a gain stage (:data:`GAINS_SIGNATURE`), cached on disk."""
    return njit(GAINS_SIGNATURE, cache=True, error_model="numpy")(fn)


def law_stage(fn: Any) -> Any:
    """Compile ``fn`` as a law stage (:data:`LAW_SIGNATURE`), cached on disk.

    Inside, reach the controller's model with :func:`inverse_dynamics` and
    :func:`add_friction` on ``dyn``; return :data:`OK` or :data:`BAD_INPUT`.
    """
    return njit(LAW_SIGNATURE, cache=True, error_model="numpy")(fn)


class Stage(WrapperAddressProtocol):  # type: ignore[misc]
    """A compiled stage as a numba first-class function of its signature."""

    def __init__(self, fn: Any, signature: Any):
        self.fn = fn
        self._signature = signature

    def __wrapper_address__(self) -> int:
        return int(_get_wrapper_address(self.fn, self._signature))

    def signature(self) -> Any:
        """Return the stage's numba signature."""
        return self._signature


@dataclass(frozen=True, eq=False)
class LawStage:
    """A controller's law for the kernel: its two stages and their parameters.

    Attributes:
        law: a :func:`law_stage` function; F, I: its parameters (float64, int64, flat).
        gains: a :func:`gain_stage` function; gains_F, gains_I: its parameters.
        tau_limit: (n,) N m, or None: the kernel clips the law's torque to it.

    """

    law: Any
    F: np.ndarray
    I: np.ndarray  # noqa: E741
    gains: Any
    gains_F: np.ndarray
    gains_I: np.ndarray
    tau_limit: np.ndarray | None = None


def flat(x: Any, dtype: Any = np.float64) -> np.ndarray:
    """Return x as a contiguous, writable, flat array of dtype (a stage parameter)."""
    return np.array(np.asarray(x, dtype=dtype).ravel(), dtype=dtype, copy=True)


# ---- the callback registry ----------------------------------------------------------------
_SLOTS: dict[int, Any] = {}
_RAISED: dict[int, BaseException] = {}
_NEXT = itertools.count()


def register(obj: Any) -> int:
    """Keep ``obj`` for the Python stages; return its slot."""
    slot = next(_NEXT)
    _SLOTS[slot] = obj
    return slot


def release(slot: int) -> None:
    """Forget the slot's object and any exception it raised."""
    _SLOTS.pop(slot, None)
    _RAISED.pop(slot, None)


def raised(slots: list[int]) -> BaseException | None:
    """Return (and forget) the first exception a Python stage of these slots raised."""
    for s in slots:
        exc = _RAISED.pop(s, None)
        if exc is not None:
            return exc
    return None


def _guarded(slot: int, job: Any) -> int:
    try:
        job(_SLOTS[slot])
        return OK
    except BaseException as exc:  # kept, re-raised by the loop's driver (Ctrl-C included)
        _RAISED[slot] = exc
        return RAISED


def _py_inverse(slot: int, q: np.ndarray, v: np.ndarray, a: np.ndarray, out: np.ndarray) -> int:
    def job(model: Any) -> None:
        out[:] = model.inverse_dynamics(q.copy(), v.copy(), a.copy(), False)

    return _guarded(slot, job)


def _py_forward(slot: int, q: np.ndarray, v: np.ndarray, tau: np.ndarray, out: np.ndarray) -> int:
    def job(model: Any) -> None:
        out[:] = model.forward_dynamics(q.copy(), v.copy(), tau.copy())

    return _guarded(slot, job)


def _py_friction(slot: int, v: np.ndarray, tau: np.ndarray) -> int:
    def job(model: Any) -> None:
        tau[:] = tau + model.friction(v.copy())

    return _guarded(slot, job)


def _py_law(
    slot: int, t: float, q: Any, v: Any, qd: Any, vd: Any, ad: Any, g: Any, tau: Any
) -> int:
    """Run the controller's ``command`` on copies of the kernel's arrays; log its gains."""

    def job(ctrl: Any) -> None:
        command = ctrl.law()
        tau[:] = command(t, q.copy(), v.copy(), qd.copy(), vd.copy(), ad.copy())
        gains = ctrl.logged_gains()
        if gains is None:
            g[1:] = np.nan
        else:
            g[1] = gains[0]
            g[2] = gains[1]

    return _guarded(slot, job)


# ---- the dynamics stage -------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def inverse_dynamics(dyn, q, v, a, out):  # pragma: no cover - compiled
    """Out (B, n) = M(q) a + C(q, v) v + G(q), N m, on the model ``dyn``; returns a status."""
    ints, handles, _, _ = dyn
    if ints[3] >= 0:
        with objmode(s="int64"):
            s = _py_inverse(ints[3], q, v, a, out)
        return s
    B, n = q.shape
    one = handles.shape[0] == 1
    step = n * 8
    for b in range(B):
        off = b * step
        h = handles[0] if one else handles[b]
        native.call_rnea(
            ints[0], h, q.ctypes.data + off, v.ctypes.data + off, a.ctypes.data + off,
            out.ctypes.data + off,
        )  # fmt: skip
    return OK


@njit(cache=True, error_model="numpy")
def forward_dynamics(dyn, q, v, tau, x, out):  # pragma: no cover - compiled
    """Out (B, n) = ABA(q, v, tau - F(v)), rad/s^2, on the plants ``dyn``; x: work (B, n)."""
    ints, handles, Fv, Fc = dyn
    if ints[3] >= 0:
        with objmode(s="int64"):
            s = _py_forward(ints[3], q, v, tau, out)
        return s
    sign_friction_into(Fv, Fc, v, tau, -1.0, x)
    B, n = q.shape
    one = handles.shape[0] == 1
    step = n * 8
    for b in range(B):
        off = b * step
        native.call_aba(ints[1], handles[0] if one else handles[b], q.ctypes.data + off,
                        v.ctypes.data + off, x.ctypes.data + off, out.ctypes.data + off,
                        ints[2])  # fmt: skip
    return OK


@njit(cache=True, error_model="numpy")
def add_friction(dyn, v, tau):  # pragma: no cover - compiled
    """Tau (B, n) += F(v) of the model ``dyn`` (its friction, N m); returns a status."""
    ints, _, Fv, Fc = dyn
    if ints[3] >= 0:
        with objmode(s="int64"):
            s = _py_friction(ints[3], v, tau)
        return s
    sign_friction_into(Fv, Fc, v, tau, 1.0, tau)
    return OK


@dataclass(eq=False)
class DynamicsStage:
    """A model as the kernel reaches it (:data:`DYN`): generated dynamics, or a callback.

    ``reason`` says why the model runs through the Python bindings (None: generated).
    """

    dyn: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    reason: str | None
    slots: list[int] = field(default_factory=list)

    @classmethod
    def of(cls, model: Any) -> DynamicsStage:
        """Return the stage of a :class:`~puma_fuzzy.contracts.Dynamics` (a callback if need be)."""
        rows = model.native_rows()
        if not isinstance(rows, str):
            ints = np.array([rows.rnea_fn, rows.aba_fn, rows.world, -1], dtype=np.int64)
            return cls((ints, rows.handles, rows.Fv, rows.Fc), None)
        slot = register(model)
        z = np.zeros((1, 1))
        ints = np.array([0, 0, 0, slot], dtype=np.int64)
        return cls((ints, np.zeros(1, np.int64), z, z), rows, [slot])

    @classmethod
    def unused(cls) -> DynamicsStage:
        """Return a placeholder of the stage's types, for a law that reaches no model."""
        z = np.zeros((1, 1))
        return cls((np.array([0, 0, 0, -1], dtype=np.int64), np.zeros(1, np.int64), z, z), None)

    def release(self) -> None:
        """Forget the callback, if any."""
        for s in self.slots:
            release(s)


# ---- the two stages every run can use -----------------------------------------------------
@gain_stage
def no_gains(e, ed, ad, F, I, g):  # pragma: no cover - compiled  # noqa: E741
    """No gains: Kp, Kv logged as NaN (a Python law writes its own after this stage)."""
    for b in range(e.shape[0]):
        for j in range(e.shape[1]):
            g[1, b, j] = np.nan
            g[2, b, j] = np.nan
    return OK


@law_stage
def python_law(t, q, v, qd, vd, ad, g, F, I, dyn, tau):  # pragma: no cover - compiled  # noqa: E741
    """Run the controller of slot I[0]: its ``command`` and ``logged_gains`` in Python."""
    with objmode(s="int64"):
        s = _py_law(I[0], t, q, v, qd, vd, ad, g, tau)
    return s
