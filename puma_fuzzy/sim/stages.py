r"""The stage interface of the one simulation kernel: gain schedule, control law, dynamics.

The kernel (:mod:`~puma_fuzzy.sim.compiled_step`) knows no law, scheduler or robot. At each
control update it calls two compiled stages that the controller hands in
(:meth:`~puma_fuzzy.control.base.Controller.law_stage`), then the plant's forward dynamics:

1. the **gain stage** ``gains(e, e', a_d, F, I, g) -> status`` writes
   :math:`g_0 = \ddot q_d + K_v \dot e + K_p e` (rad/s^2), :math:`g_1 = K_p`,
   :math:`g_2 = K_v` from :math:`e = q_d - q_m`, :math:`\dot e = \dot q_d - \dot q_m`, all
   flat in row-major order (element b n + j is joint j of row b; g is (3 B n,)); F (float64)
   and I (int64) are its parameters, flat;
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

The call itself is narrow: the kernel calls ``law(t, ctx)`` and ``gains(ctx)``
(:data:`LAW_CALL`, :data:`GAINS_CALL`), ctx the address of a row of int64 that holds the
arrays' addresses and sizes (:func:`law_context`, :func:`gains_context`). A call with the
arrays themselves would push every array's struct fields on the stack, twice (the C wrapper,
then the native call): about 110 words for a law, which fills the store buffer and cost 12 %
of a single run. The built-in stages take ctx and unpack it (:func:`law_args`,
:func:`gain_args`); a user's stage of the wide signature is inlined into a narrow adapter
(:func:`_adapter`), compiled in each process.

Python stages: a controller without a compiled law runs as :func:`python_law`, which calls
its ``command`` (and ``logged_gains``) through numba's object mode; a model the generated
dynamics cannot hold runs through Pinocchio's Python bindings the same way. Both are entries of
a registry of callbacks (:func:`register`), released after the run.
"""

from __future__ import annotations

import ctypes
import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, objmode, types
from numba.core import cgutils
from numba.core.types.function_type import WrapperAddressProtocol
from numba.experimental.function_type import _get_wrapper_address
from numba.extending import intrinsic, typeof_impl
from numba.np.arrayobj import make_array, populate_array

from .._lean import lean
from ..errors import NativeUnavailable
from ..model import native
from ..model.friction import sign_friction_rows

__all__ = [
    "BAD_INPUT",
    "DYN",
    "GAINS_CALL",
    "GAINS_SIGNATURE",
    "LAW_CALL",
    "LAW_SIGNATURE",
    "OK",
    "RAISED",
    "DynamicsStage",
    "LawStage",
    "Stage",
    "add_friction",
    "evaluate",
    "forward_dynamics",
    "gain_args",
    "gain_stage",
    "gains_context",
    "inverse_dynamics",
    "law_args",
    "law_context",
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
#: address, world, callback slot (-1: the generated dynamics), friction callback address];
#: handles (R,) the rows' parameter rows; Fv, Fc (R, n) the sign-friction coefficients.
DYN = types.Tuple((_I1, _I1, _B2, _B2))
#: gains(e, e', a_d (B n,), F, I, g (3 B n,)) -> status
GAINS_SIGNATURE = types.int64(_F1, _F1, _F1, _F1, _I1, _F1)
#: law(t, q_m, v_m, q_d, v_d, a_d, g (3, B, n), F, I, dyn, tau) -> status
LAW_SIGNATURE = types.int64(types.float64, _B2, _B2, _B2, _B2, _B2, _B3, _F1, _I1, DYN, _B2)
_CTX = types.CPointer(types.int64)
#: the kernel's call of a gain stage: gains(ctx) -> status, ctx of :func:`gains_context`
GAINS_CALL = types.int64(_CTX)
#: the kernel's call of a law stage: law(t, ctx) -> status, ctx of :func:`law_context`
LAW_CALL = types.int64(types.float64, _CTX)


# ---- the narrow call: a row of addresses and sizes ------------------------------------------
def _view_of(dtype: Any) -> Any:
    @intrinsic
    def view(typingctx, addr, shape):  # type: ignore[no-untyped-def]
        """Return the C-contiguous array of ``shape`` at address ``addr`` (no owner, no count)."""
        ndim = len(shape)
        arrty = types.Array(dtype, ndim, "C")

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            ary = make_array(arrty)(context, builder)
            data = builder.inttoptr(args[0], context.get_data_type(dtype).as_pointer())
            dims = cgutils.unpack_tuple(builder, args[1], ndim)
            size = context.get_abi_sizeof(context.get_data_type(dtype))
            strides, acc = [], context.get_constant(types.intp, size)
            for d in reversed(dims):
                strides.insert(0, acc)
                acc = builder.mul(acc, d)
            item = context.get_constant(types.intp, size)
            populate_array(ary, data=data, shape=dims, strides=strides, itemsize=item, meminfo=None)
            return ary._getvalue()

        return arrty(addr, shape), codegen

    return view


_f8 = _view_of(types.float64)
_i8 = _view_of(types.int64)


@intrinsic
def context_pointer(typingctx, addr):  # type: ignore[no-untyped-def]
    """Return the int64 address ``addr`` as the pointer a stage call takes."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(_CTX))

    return _CTX(types.int64), codegen


#: law_context: sizes B, n, len F, len I, len handles, rows and columns of Fv (Fc), then the
#: addresses of q_m, v_m, q_d, v_d, a_d, g, F, I, ints, handles, Fv, Fc, tau
LAW_CONTEXT_SIZE = 20
#: gains_context: sizes B n, len F, len I, then the addresses of e, e', a_d, F, I, g
GAINS_CONTEXT_SIZE = 9


def law_context(qm: np.ndarray, vm: np.ndarray, qd: np.ndarray, vd: np.ndarray,
                ad: np.ndarray, g: np.ndarray, F: np.ndarray, I: np.ndarray,  # noqa: E741
                dyn: tuple, tau: np.ndarray) -> np.ndarray:  # fmt: skip
    """Return the row (int64) of a law call's arrays (C-contiguous; keep them alive while used)."""
    ints, handles, Fv, Fc = dyn
    arrays = (qm, vm, qd, vd, ad, g, F, I, ints, handles, Fv, Fc, tau)
    _check_contiguous(arrays)
    row = np.empty(LAW_CONTEXT_SIZE, np.int64)
    _fill_law_row(row, *arrays)
    return row


@lean
def _fill_law_row(row, qm, vm, qd, vd, ad, g, F, I, ints, handles, Fv, Fc, tau):  # noqa: E741
    """Write law_context's row (compiled: numpy's ``.ctypes`` costs about 1.5 us an array)."""
    row[0], row[1] = qm.shape
    row[2], row[3], row[4], row[5], row[6] = F.size, I.size, handles.size, Fv.shape[0], Fv.shape[1]
    row[7], row[8], row[9], row[10] = qm.ctypes.data, vm.ctypes.data, qd.ctypes.data, vd.ctypes.data
    row[11], row[12], row[13], row[14] = ad.ctypes.data, g.ctypes.data, F.ctypes.data, I.ctypes.data
    row[15], row[16] = ints.ctypes.data, handles.ctypes.data
    row[17], row[18], row[19] = Fv.ctypes.data, Fc.ctypes.data, tau.ctypes.data


def gains_context(e: np.ndarray, ed: np.ndarray, ad: np.ndarray, F: np.ndarray,
                  I: np.ndarray, g: np.ndarray) -> np.ndarray:  # noqa: E741  # fmt: skip
    """Return the row (int64) of a gain call's arrays, flat (B n,), g (3 B n,)."""
    arrays = (e, ed, ad, F, I, g)
    _check_contiguous(arrays)
    row = np.empty(GAINS_CONTEXT_SIZE, np.int64)
    _fill_gains_row(row, *arrays)
    return row


@lean
def _fill_gains_row(row, e, ed, ad, F, I, g):  # noqa: E741
    """Write gains_context's row (compiled, as :func:`_fill_law_row`)."""
    row[0], row[1], row[2] = e.size, F.size, I.size
    row[3], row[4], row[5] = e.ctypes.data, ed.ctypes.data, ad.ctypes.data
    row[6], row[7], row[8] = F.ctypes.data, I.ctypes.data, g.ctypes.data


def _check_contiguous(arrays: tuple) -> None:
    for a in arrays:
        if not a.flags.c_contiguous:  # pragma: no cover - the callers make them so
            raise ValueError("a stage's arrays must be C-contiguous")


@lean(error_model="numpy", inline="always")
def law_args(ctx):  # pragma: no cover - compiled
    """Unpack a law call's ctx: (q_m, v_m, q_d, v_d, a_d, g, F, I, dyn, tau)."""
    B, n, nF, nI, nH, R, m = ctx[0], ctx[1], ctx[2], ctx[3], ctx[4], ctx[5], ctx[6]
    dyn = (_i8(ctx[15], (5,)), _i8(ctx[16], (nH,)), _f8(ctx[17], (R, m)), _f8(ctx[18], (R, m)))
    return (_f8(ctx[7], (B, n)), _f8(ctx[8], (B, n)), _f8(ctx[9], (B, n)), _f8(ctx[10], (B, n)),
            _f8(ctx[11], (B, n)), _f8(ctx[12], (3, B, n)), _f8(ctx[13], (nF,)),
            _i8(ctx[14], (nI,)), dyn, _f8(ctx[19], (B, n)))  # fmt: skip


@lean(error_model="numpy", inline="always")
def gain_args(ctx):  # pragma: no cover - compiled
    """Unpack a gain call's ctx: (e, e', a_d, F, I, g), flat."""
    N, nF, nI = ctx[0], ctx[1], ctx[2]
    return (_f8(ctx[3], (N,)), _f8(ctx[4], (N,)), _f8(ctx[5], (N,)), _f8(ctx[6], (nF,)),
            _i8(ctx[7], (nI,)), _f8(ctx[8], (3 * N,)))  # fmt: skip


def _compile(fn: Any, signature: Any, *, lazy: bool = False, **options: Any) -> Any:
    """Compile fn with njit(signature), cached on disk where numba can locate its source.

    A file or a notebook cell; code run by ``exec`` compiles in every process. ``lazy``: at
    its first :class:`Stage` (for the built-in stages: a run compiles only those it uses).
    """
    sig = None if lazy else signature
    try:
        return njit(sig, cache=True, error_model="numpy", **options)(fn)  # type: ignore[call-overload]
    except RuntimeError as exc:
        if "cannot cache" not in str(exc):
            raise
        return njit(sig, error_model="numpy", **options)(fn)  # type: ignore[call-overload]


def _narrow(disp: Any, call: Any) -> Any:
    """Mark a built-in stage as taking the kernel's call (:data:`LAW_CALL`, :data:`GAINS_CALL`)."""
    disp.stage_call = call
    return disp


def _lean(call: Any) -> Any:
    """Compile a built-in stage that allocates nothing, without reference counts, at first use."""
    return lambda fn: _narrow(_compile(fn, call, lazy=True, _nrt=False), call)


def _lazy_stage(call: Any) -> Any:
    """Compile a built-in stage (reference counted) at its first use."""
    return lambda fn: _narrow(_compile(fn, call, lazy=True), call)


def gain_stage(fn: Any) -> Any:
    """Compile ``fn(e, e', a_d, F, I, g) -> status`` as a gain stage (:data:`GAINS_SIGNATURE`).

    Inlined into the narrow adapter the kernel calls (:func:`_adapter`).
    """
    return _compile(fn, GAINS_SIGNATURE, inline="always")


def law_stage(fn: Any) -> Any:
    """Compile ``fn(t, q, v, q_d, v_d, a_d, g, F, I, dyn, tau) -> status`` as a law stage.

    :data:`LAW_SIGNATURE`: (B, n) float64 arrays, g the gain stage's (a_cmd, Kp, Kv), F and I
    the law's parameters; write the torque (N m) into tau. Reach the controller's model with
    :func:`inverse_dynamics` and :func:`add_friction` on ``dyn``; return :data:`OK` or
    :data:`BAD_INPUT`. Cached on disk where numba can locate the source; inlined into the
    narrow adapter the kernel calls (:func:`_adapter`, compiled in each process).
    """
    return _compile(fn, LAW_SIGNATURE, inline="always")


class Stage(WrapperAddressProtocol):  # type: ignore[misc]
    """A compiled stage as a numba first-class function of its signature.

    Its numba type is made once per signature (:func:`_typeof_stage`): numba types the kernel's
    arguments at every call, and building a function type costs about 0.15 ms.
    """

    def __init__(self, fn: Any, signature: Any):
        self.fn = fn
        self._signature = signature
        self._address = int(_get_wrapper_address(fn, signature))  # numba asks at every call
        self.numba_type = _function_type(signature)

    def __wrapper_address__(self) -> int:
        """Return the address of the compiled function's C wrapper."""
        return self._address

    def signature(self) -> Any:
        """Return the stage's numba signature."""
        return self._signature


_STAGE_TYPES: dict[int, tuple[Any, Any]] = {}  # id(signature) -> (signature, FunctionType)


def _function_type(signature: Any) -> Any:
    """Return the FunctionType of a signature, made once.

    Keyed by identity: hashing a numba signature costs more than a kernel step.
    """
    entry = _STAGE_TYPES.get(id(signature))
    if entry is None or entry[0] is not signature:
        entry = _STAGE_TYPES[id(signature)] = (signature, types.FunctionType(signature))
    return entry[1]


@typeof_impl.register(Stage)
def _typeof_stage(val: Stage, c: Any) -> Any:
    """Return the numba type of a stage, made once per signature."""
    return val.numba_type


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
        out[:] = model.inverse_dynamics(q, v, a, False)

    return _guarded(slot, job)


def _py_forward(slot: int, q: np.ndarray, v: np.ndarray, tau: np.ndarray, out: np.ndarray) -> int:
    def job(model: Any) -> None:
        out[:] = model.forward_dynamics(q, v, tau)

    return _guarded(slot, job)


def _py_friction(slot: int, v: np.ndarray, tau: np.ndarray) -> int:
    def job(model: Any) -> None:
        tau[:] = tau + model.friction(v)

    return _guarded(slot, job)


def _py_law(slot: int, t: float, X: np.ndarray, out: np.ndarray) -> int:
    """Run the controller's ``command``; write its torque and logged gains.

    X = (q, v, q_d, v_d, a_d), (5, B, n), a fresh copy; out = (tau, Kp, Kv), (3, B, n).
    """

    def job(ctrl: Any) -> None:
        out[0] = ctrl.law()(t, X[0], X[1], X[2], X[3], X[4])
        gains = ctrl.logged_gains()
        if gains is None:
            out[1:] = np.nan
        else:
            out[1] = gains[0]
            out[2] = gains[1]

    return _guarded(slot, job)


# ---- the dynamics stage ----------------------------------------------------------------
# The generated path allocates nothing and runs without reference counts (numba's
# _nrt=False). A model without generated dynamics: Pinocchio's Python bindings behind C
# function pointers (ctypes callbacks), called like the generated functions.
_I64, _PTR = ctypes.c_int64, ctypes.c_void_p
_CALLBACK = ctypes.CFUNCTYPE(_I64, _I64, _I64, _I64, _PTR, _PTR, _PTR, _PTR)


def _rows(addr: int, B: int, n: int) -> np.ndarray:
    """Return the (B, n) float64 array at address addr (a view of the kernel's memory)."""
    buf = (ctypes.c_double * (B * n)).from_address(addr)
    return np.ctypeslib.as_array(buf).reshape(B, n)


def _inverse_cb(slot: int, B: int, n: int, q: int, v: int, a: int, out: int) -> int:
    return _py_inverse(slot, _rows(q, B, n), _rows(v, B, n), _rows(a, B, n), _rows(out, B, n))


def _forward_cb(slot: int, B: int, n: int, q: int, v: int, tau: int, out: int) -> int:
    return _py_forward(slot, _rows(q, B, n), _rows(v, B, n), _rows(tau, B, n), _rows(out, B, n))


def _friction_cb(slot: int, B: int, n: int, v: int, tau: int, _a: int, _b: int) -> int:
    return _py_friction(slot, _rows(v, B, n), _rows(tau, B, n))


_CALLBACKS = tuple(_CALLBACK(f) for f in (_inverse_cb, _forward_cb, _friction_cb))
_CALLBACK_ADDRESSES = tuple(int(ctypes.cast(c, ctypes.c_void_p).value or 0) for c in _CALLBACKS)


@intrinsic
def _call(typingctx, fn, slot, B, n, p1, p2, p3, p4):  # type: ignore[no-untyped-def]
    """fn(slot, B, n, p1, p2, p3, p4) -> int64 through the address fn (all int64)."""
    sig = types.int64(fn, slot, B, n, p1, p2, p3, p4)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(i64, [i64] * 7)
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, list(args[1:]))

    return sig, codegen


@lean(error_model="numpy", inline="always")
def inverse_dynamics(dyn, q, v, a, out):  # pragma: no cover - compiled
    """Out (B, n) = M(q) a + C(q, v) v + G(q), N m, on the model ``dyn``; returns a status."""
    ints, handles, _, _ = dyn
    B, n = q.shape
    if ints[3] >= 0:
        return _call(ints[0], ints[3], B, n, q.ctypes.data, v.ctypes.data, a.ctypes.data,
                     out.ctypes.data)  # fmt: skip
    one = handles.shape[0] == 1
    step = n * 8
    for b in range(B):
        off = b * step
        h = handles[0] if one else handles[b]
        native.call_rnea(ints[0], h, q.ctypes.data + off, v.ctypes.data + off,
                         a.ctypes.data + off, out.ctypes.data + off)  # fmt: skip
    return OK


@lean(error_model="numpy", inline="always")
def forward_dynamics(dyn, q, v, tau, x, out):  # pragma: no cover - compiled
    """Out (B, n) = ABA(q, v, tau - F(v)), rad/s^2, on the plants ``dyn``; x: work (B, n)."""
    ints, handles, Fv, Fc = dyn
    B, n = q.shape
    if ints[3] >= 0:
        return _call(ints[1], ints[3], B, n, q.ctypes.data, v.ctypes.data, tau.ctypes.data,
                     out.ctypes.data)  # fmt: skip
    sign_friction_rows(Fv, Fc, v, tau, -1.0, x)
    one = handles.shape[0] == 1
    step = n * 8
    for b in range(B):
        off = b * step
        native.call_aba(ints[1], handles[0] if one else handles[b], q.ctypes.data + off,
                        v.ctypes.data + off, x.ctypes.data + off, out.ctypes.data + off,
                        ints[2])  # fmt: skip
    return OK


@lean(error_model="numpy", inline="always")
def add_friction(dyn, v, tau):  # pragma: no cover - compiled
    """Tau (B, n) += F(v) of the model ``dyn`` (its friction, N m); returns a status."""
    ints, _, Fv, Fc = dyn
    if ints[3] >= 0:
        B, n = v.shape
        return _call(ints[4], ints[3], B, n, v.ctypes.data, tau.ctypes.data, 0, 0)
    sign_friction_rows(Fv, Fc, v, tau, 1.0, tau)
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
        try:
            rows = model.native_rows()
        except NativeUnavailable as exc:
            rows = str(exc)
        if not isinstance(rows, str):
            ints = np.array([rows.rnea_fn, rows.aba_fn, rows.world, -1, 0], dtype=np.int64)
            return cls((ints, rows.handles, rows.Fv, rows.Fc), None)
        slot = register(model)
        z = np.zeros((1, 1))
        inverse, forward, friction = _CALLBACK_ADDRESSES
        ints = np.array([inverse, forward, 0, slot, friction], dtype=np.int64)
        return cls((ints, np.zeros(1, np.int64), z, z), rows, [slot])

    @classmethod
    def unused(cls) -> DynamicsStage:
        """Return a placeholder of the stage's types, for a law that reaches no model."""
        z = np.zeros((1, 1))
        return cls((np.array([0, 0, 0, -1, 0], dtype=np.int64), np.zeros(1, np.int64), z, z), None)

    def release(self) -> None:
        """Forget the callback, if any."""
        for s in self.slots:
            release(s)


# ---- the two stages every run can use -----------------------------------------------------
@_lean(GAINS_CALL)
def no_gains(ctx):  # pragma: no cover - compiled
    """No gains: Kp, Kv logged as NaN (a Python law writes its own after this stage)."""
    e, _, _, _, _, g = gain_args(ctx)
    N = e.size
    for i in range(N, 3 * N):
        g[i] = np.nan
    return OK


@_lazy_stage(LAW_CALL)
def python_law(t, ctx):  # pragma: no cover - compiled
    """Run the controller of slot I[0]: its ``command`` and ``logged_gains`` in Python.

    Object mode gets two fresh arrays (each boxed array costs about half a microsecond, and a
    view made without reference counts would box as its parent).
    """
    q, v, qd, vd, ad, g, _, I, _, tau = law_args(ctx)  # noqa: E741
    B, n = q.shape
    X = np.empty((5, B, n))
    out = np.empty((3, B, n))
    for b in range(B):
        for j in range(n):
            X[0, b, j] = q[b, j]
            X[1, b, j] = v[b, j]
            X[2, b, j] = qd[b, j]
            X[3, b, j] = vd[b, j]
            X[4, b, j] = ad[b, j]
    with objmode(s="int64"):
        s = _py_law(I[0], t, X, out)
    for b in range(B):
        for j in range(n):
            tau[b, j] = out[0, b, j]
            g[1, b, j] = out[1, b, j]
            g[2, b, j] = out[2, b, j]
    return s


@dataclass(frozen=True, eq=False)
class LawStage:
    """A controller's law for the kernel: its two stages and their parameters.

    Attributes:
        law: a :func:`law_stage` function; F, I: its parameters (float64, int64, flat).
        gains: a :func:`gain_stage` function (None: :func:`no_gains`); gains_F, gains_I: its
            parameters.
        tau_limit: (n,) N m, or None: the kernel clips the law's torque to it.

    """

    law: Any
    F: np.ndarray = field(default_factory=lambda: np.zeros(1))
    I: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))  # noqa: E741
    gains: Any = None  # None: no_gains
    gains_F: np.ndarray = field(default_factory=lambda: np.zeros(1))
    gains_I: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    tau_limit: np.ndarray | None = None

    def functions(self) -> tuple[Stage, Stage]:
        """Return the law and gain functions as first-class functions of the narrow calls."""
        gains = no_gains if self.gains is None else self.gains
        return _stage(self.law, LAW_CALL), _stage(gains, GAINS_CALL)


_STAGES: dict[tuple[int, int], tuple[Any, Stage]] = {}


def _stage(fn: Any, call: Any) -> Stage:
    """Return the Stage of a compiled function, made once per function (by identity).

    A function of the narrow call (the built-in stages) is used as it is; one of the wide
    signature (:func:`law_stage`, :func:`gain_stage`) through its :func:`_adapter`.
    """
    key = (id(fn), id(call))
    entry = _STAGES.get(key)
    if entry is None or entry[0] is not fn:
        narrow = getattr(fn, "stage_call", None) is call
        entry = _STAGES[key] = (fn, Stage(fn if narrow else _adapter(fn, call), call))
    return entry[1]


def _adapter(fn: Any, call: Any) -> Any:
    """Compile the narrow call of a wide stage: unpack ctx, then ``fn`` (inlined).

    A closure, so numba compiles it in each process (its cache key would hold the closure's
    dispatcher, which pickles with a random id).
    """
    if call is LAW_CALL:

        def law(t, ctx):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
            q, v, qd, vd, ad, g, F, I, dyn, tau = law_args(ctx)  # noqa: E741
            return fn(t, q, v, qd, vd, ad, g, F, I, dyn, tau)

        return njit(LAW_CALL, error_model="numpy")(law)

    def gains(ctx):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
        e, ed, ad, F, I, g = gain_args(ctx)  # noqa: E741
        return fn(e, ed, ad, F, I, g)

    return njit(GAINS_CALL, error_model="numpy")(gains)


@njit(cache=True)
def _evaluate(law_fn, gains_fn, t, law_ctx, gains_ctx):  # pragma: no cover - compiled
    """Run the gain stage, then the law, once (outside the kernel)."""
    s = gains_fn(context_pointer(gains_ctx.ctypes.data))
    if s != OK:
        return s
    return law_fn(t, context_pointer(law_ctx.ctypes.data))


def evaluate(
    stage: LawStage, model: Any, t: float, q: Any, v: Any, qd: Any, vd: Any, ad: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run a law stage once on (B, n) arrays with the controller's ``model``: (tau, Kp, Kv).

    tau before the limit, N m. Raises what a Python stage raised, or InputError on a stage's
    bad-input status (a non-finite error, say).
    """
    from ..errors import InputError

    c = np.ascontiguousarray
    # copies: the stages reach their arrays by address, so a stage never writes the caller's
    q, v, qd, vd, ad = (np.array(x, dtype=np.float64, order="C") for x in (q, v, qd, vd, ad))
    g = np.zeros((3, *q.shape))
    tau = np.empty_like(q)
    e, ed = c((qd - q).ravel()), c((vd - v).ravel())
    dyn = DynamicsStage.of(model)
    law_fn, gains_fn = stage.functions()
    F, I = _param(stage.F), _param(stage.I, np.int64)  # noqa: E741
    GF, GI = _param(stage.gains_F), _param(stage.gains_I, np.int64)
    law_ctx = law_context(q, v, qd, vd, ad, g, F, I, dyn.dyn, tau)
    gains_ctx = gains_context(e, ed, ad.reshape(-1), GF, GI, g.reshape(-1))
    try:
        s = _evaluate(law_fn, gains_fn, float(t), law_ctx, gains_ctx)
        exc = raised(dyn.slots)
    finally:
        dyn.release()
    if exc is not None:
        raise exc
    if s != OK:
        raise InputError(
            f"the law stage {stage.law} reported a bad input (status {s}) at t = {t} s"
        )
    return tau, g[1], g[2]


def _param(x: Any, dtype: Any = np.float64) -> np.ndarray:
    """Return a stage parameter as the kernel takes it: flat, contiguous, writable."""
    out = np.array(np.asarray(x, dtype=dtype).ravel(), dtype=dtype)
    return out if out.size else np.zeros(1, dtype)
