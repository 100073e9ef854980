"""Fuzzy gain schedulers for computed torque control: Kp, Kv from the tracking error.

Per joint i (SI units: e in rad, e' in rad/s):

    x_p = sat(G1_i e_i),  x_v = sat(G2_i e'_i),  sat clips to [-1, 1]
    u_p = FIS_p(x_p (, x_v)),  u_v = FIS_v(x_v (, x_p))
    magnitude mapping (default, the paper):  K = K_min + (K_max - K_min) |u| / u_max
    linear mapping:                          K = K_min + (K_max - K_min) (u - u_lo) / (u_hi - u_lo)

[u_lo, u_hi] is the output range of the system (for the paper's system u_max = 5/6;
the linear mapping of that system is the literal signed reading K = K_nom + dK u with
K_nom the mid-range and dK = (K_max - K_min) / (2 u_max)). Results are clipped to
[K_min, K_max]. Gains come out in 1/s^2 (Kp) and 1/s (Kv).

Defaults (see docs/fuzzy.md): Kp in [300, 1200] 1/s^2 and Kv in [35, 70] 1/s, so the low
end is the paper's classical CTC (Kp = 300, Kv = 35, zeta = Kv / (2 sqrt(Kp)) = 1.01) and
the top end keeps zeta ~ 1 (2 sqrt(1200) = 69.3); G1 = 1 / (10 deg) so that a 10 degree
error saturates x_p, G2 = 1 / (60 deg/s).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .._validation import per_joint
from ..errors import FuzzyError, InputError
from ..fuzzy.presets import paper_fis, zhao_fis
from ..fuzzy.system import PARALLEL_THRESHOLD, FuzzySystem, _n_chunks
from . import scheduler_kernels as K
from .base import GainScheduler

DEG = math.pi / 180.0  # rad per degree

#: default scale factors: 10 deg of position error and 60 deg/s of velocity error saturate
G1_DEFAULT = 1.0 / (10.0 * DEG)  # 1/rad
G2_DEFAULT = 1.0 / (60.0 * DEG)  # s/rad
KP_BOUNDS_DEFAULT = (300.0, 1200.0)  # 1/s^2
KV_BOUNDS_DEFAULT = (35.0, 70.0)  # 1/s

_F64 = np.dtype(np.float64)
_PARALLEL = [True]  # False in forked batch workers: see serial_kernels_only()


def serial_kernels_only() -> None:
    """Use the serial scheduler kernels from now on in this process.

    For forked batch workers: numba's OpenMP layer terminates a forked child that launches a
    parallel kernel when the parent already used one. The kernels are elementwise, so the
    numbers do not change.
    """
    _PARALLEL[0] = False


def _same_shape_f64(arrays: tuple[Any, ...]) -> tuple[np.ndarray, ...]:
    """Float64 C-contiguous copies broadcast to one shape (the slow path of ``command``)."""
    out = [np.ascontiguousarray(x, dtype=np.float64) for x in arrays]
    shape = np.broadcast_shapes(*(x.shape for x in out))
    return tuple(np.ascontiguousarray(np.broadcast_to(x, shape)) for x in out)


def _parameter(name: str, value: Any, n: int) -> np.ndarray:
    """Scalar or (n,) -> (n,); (B, n) kept (per-row parameters); FuzzyError otherwise."""
    try:
        arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    except (TypeError, ValueError):
        arr = None
    if arr is not None and arr.ndim == 2 and arr.shape[1] == n and arr.shape[0] >= 1:
        if not np.isfinite(arr).all():
            raise FuzzyError(f"{name} must be finite; got {arr.tolist()}")
        return arr.copy()
    try:
        return per_joint(name, value, n)
    except InputError as exc:
        raise FuzzyError(f"{exc}; per-row parameters have shape (B, {n})") from exc


_INPUTS = {"e": 0, "edot": 1, "both": 2}
_MAPS = {"magnitude": 0, "linear": 1}


class FuzzyGainScheduler(GainScheduler):
    """Maps tracking errors to CTC gains through two fuzzy systems (one per gain).

    Args:
        kp_system, kv_system: single- or two-input :class:`FuzzySystem` on [-1, 1] inputs.
        kp_inputs, kv_inputs: what feeds each system: ``"e"`` (x_p), ``"edot"`` (x_v) or
            ``"both"`` ((x_p, x_v), for two-input systems).
        mapping: ``"magnitude"`` (|u| / u_max) or ``"linear"`` ((u - u_lo)/(u_hi - u_lo)),
            one value or a pair (Kp mapping, Kv mapping).
        n_joints: number of joints n.
        G1, G2: scale factors (1/rad, s/rad), scalar or (n,), > 0.
        Kp_min, Kp_max, Kv_min, Kv_max: gain bounds (1/s^2, 1/s), scalar or (n,),
            0 < K_min <= K_max.
        tabulate: use the systems' exact piecewise-rational tables where they have one
            (one-input systems, see :attr:`FuzzySystem.tabulated`); False runs the
            general kernel (for comparisons).

    Raises:
        FuzzyError: non-positive scale factors or gains, K_min > K_max, a system whose
            inputs do not fit ``*_inputs``, a degenerate output range.

    """

    def __init__(
        self,
        kp_system: FuzzySystem,
        kv_system: FuzzySystem,
        *,
        kp_inputs: str = "e",
        kv_inputs: str = "edot",
        mapping: str | tuple[str, str] = "magnitude",
        n_joints: int = 3,
        G1: Any = G1_DEFAULT,
        G2: Any = G2_DEFAULT,
        Kp_min: Any = KP_BOUNDS_DEFAULT[0],
        Kp_max: Any = KP_BOUNDS_DEFAULT[1],
        Kv_min: Any = KV_BOUNDS_DEFAULT[0],
        Kv_max: Any = KV_BOUNDS_DEFAULT[1],
        tabulate: bool = True,
    ):
        if (
            isinstance(n_joints, bool)
            or not isinstance(n_joints, (int, np.integer))
            or (n_joints < 1)
        ):
            raise FuzzyError(f"n_joints must be a positive integer; got {n_joints!r}")
        n = int(n_joints)
        self.n_joints = n
        maps = (mapping, mapping) if isinstance(mapping, str) else tuple(mapping)
        if len(maps) != 2 or any(m not in _MAPS for m in maps):
            raise FuzzyError(
                f"mapping must be 'magnitude' or 'linear' (or a pair of them); got {mapping!r}"
            )
        self.mapping = maps
        arrays = {}
        for name, value in (
            ("G1", G1),
            ("G2", G2),
            ("Kp_min", Kp_min),
            ("Kp_max", Kp_max),
            ("Kv_min", Kv_min),
            ("Kv_max", Kv_max),
        ):
            arr = _parameter(name, value, n)
            if not (arr > 0).all():
                fix = "scale factors map errors onto [-1, 1]" if name[0] == "G" else "gains"
                raise FuzzyError(f"{name} must be > 0 for every joint ({fix}); got {arr.tolist()}")
            arr.setflags(write=False)
            arrays[name] = arr
        for g in ("Kp", "Kv"):
            lo, hi = arrays[f"{g}_min"], arrays[f"{g}_max"]
            if (lo > hi).any():
                j = int(np.argmax(lo > hi))
                raise FuzzyError(
                    f"{g}_min > {g}_max at joint {j} ({lo[j]} > {hi[j]}); swap the bounds"
                )
        rows = {a.shape[0] for a in arrays.values() if a.ndim == 2}
        if len(rows) > 1:
            raise FuzzyError(
                f"per-row parameters must all have the same number of rows B; got {sorted(rows)}"
            )
        #: B when the parameters are per row ((B, n): one candidate per batch row), else None
        self.n_rows = rows.pop() if rows else None
        self._init_args = (kp_system, kv_system, kp_inputs, kv_inputs, mapping, tabulate)
        self.G1, self.G2 = arrays["G1"], arrays["G2"]
        self.Kp_min, self.Kp_max = arrays["Kp_min"], arrays["Kp_max"]
        self.Kv_min, self.Kv_max = arrays["Kv_min"], arrays["Kv_max"]
        ranges: list[tuple[float, float]] = []
        for label, system, inputs, mp in (
            ("kp", kp_system, kp_inputs, maps[0]),
            ("kv", kv_system, kv_inputs, maps[1]),
        ):
            if not isinstance(system, FuzzySystem):
                raise FuzzyError(f"{label}_system must be a FuzzySystem; got {system!r}")
            if inputs not in _INPUTS:
                raise FuzzyError(f"{label}_inputs must be 'e', 'edot' or 'both'; got {inputs!r}")
            need = 2 if inputs == "both" else 1
            if system.n_inputs != need:
                raise FuzzyError(
                    f"{label}_inputs={inputs!r} feeds {need} input(s) but {label}_system has "
                    f"{system.n_inputs}; pass a {need}-input system or change {label}_inputs"
                )
            for v in system.inputs:
                if v.universe[0] > -1.0 or v.universe[1] < 1.0:
                    raise FuzzyError(
                        f"input {v.name!r} of {label}_system has universe {v.universe}; the "
                        "scheduler feeds normalised inputs in [-1, 1], so the universe must "
                        "contain [-1, 1]"
                    )
            u_lo, u_hi = system.output_range()
            if mp == "magnitude":
                top = max(abs(u_lo), abs(u_hi))
                if top <= 0:
                    raise FuzzyError(f"{label}_system output is identically 0; cannot scale |u|")
                ranges.append((0.0, top))
            else:
                if u_hi <= u_lo:
                    raise FuzzyError(f"{label}_system output is constant ({u_lo}); cannot map it")
                ranges.append((u_lo, u_hi))
        self.kp_system, self.kv_system = kp_system, kv_system
        self.kp_inputs, self.kv_inputs = kp_inputs, kv_inputs
        self.output_ranges = tuple(ranges)
        trailer = [
            _INPUTS[kp_inputs],
            _INPUTS[kv_inputs],
            _MAPS[maps[0]],
            _MAPS[maps[1]],
            *ranges[0],
            *ranges[1],
        ]
        if self.n_rows is None:
            blocks = [self.G1, self.G2, self.Kp_min, self.Kp_max, self.Kv_min, self.Kv_max]
        else:  # per-row: the kernel returns r in [0, 1]; gains() scales inputs and outputs
            one, zero = np.ones(n), np.zeros(n)
            blocks = [one, one, zero, one, zero, one]
        P = np.concatenate([*blocks, np.asarray(trailer, dtype=np.float64)])
        self.tabulate = bool(tabulate)
        Fp, Ip = kp_system.kernel_arrays(tabulated=self.tabulate)
        Fv, Iv = kv_system.kernel_arrays(tabulated=self.tabulate)
        Fa = np.concatenate([Fp, Fv, P])
        Ia = np.concatenate([np.array([Fp.size, Fv.size, P.size, Ip.size, Iv.size, n]), Ip, Iv])
        Fa.setflags(write=False)
        Ia.setflags(write=False)
        self._Fa, self._Ia = Fa, Ia
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(
                f"FuzzyGainScheduler is immutable (its packed arrays would go stale); build a "
                f"new one instead of setting {name!r}"
            )
        object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return (
            f"FuzzyGainScheduler(n_joints={self.n_joints}, kp_inputs={self.kp_inputs!r}, "
            f"kv_inputs={self.kv_inputs!r}, mapping={self.mapping}, "
            f"Kp in [{self.Kp_min.min():g}, {self.Kp_max.max():g}] 1/s^2, "
            f"Kv in [{self.Kv_min.min():g}, {self.Kv_max.max():g}] 1/s)"
        )

    def gains(self, e: Any, edot: Any) -> tuple[np.ndarray, np.ndarray]:
        """(Kp, Kv) for errors e (rad) and e' (rad/s) of shape (n,) or (B, n).

        Returns two arrays of the shape of ``e`` (1/s^2 and 1/s).

        Raises:
            InputError: wrong shapes, or NaN/inf in e or edot.

        """
        n = self.n_joints
        # fast path: writable float64 C-contiguous arrays go straight to the kernel (other
        # inputs are copied, so that the kernel is compiled for one array type only)
        if (
            type(e) is not np.ndarray
            or type(edot) is not np.ndarray
            or e.dtype is not _F64
            or edot.dtype is not _F64
        ):
            e, edot = self._coerce(e, edot)
        else:
            fe, fd = e.flags, edot.flags
            if not (fe.c_contiguous and fd.c_contiguous and fe.writeable and fd.writeable):
                e, edot = self._coerce(e, edot)
        shape = e.shape
        if shape != edot.shape or len(shape) not in (1, 2) or shape[-1] != n:
            self._shape_error(e, edot)
        if self.n_rows is not None:
            return self._row_gains(e, edot)
        out = np.empty((2, *shape))
        if e.size >= PARALLEL_THRESHOLD and _PARALLEL[0]:
            code = K.schedule_parallel(self._Fa, self._Ia, e, edot, out, _n_chunks())
        else:
            code = K.schedule_serial(self._Fa, self._Ia, e, edot, out)
        if code >= 0:
            self._raise(code % 4, e, edot, code // 4)
        return out[0], out[1]

    __call__ = gains

    def _row_gains(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-row parameters: K = K_min + (K_max - K_min) r(sat(G1 e)), r from the kernel.

        The kernel runs with G = 1, K_min = 0, K_max = 1 on the scaled inputs, so every row gets
        bitwise the gains a scheduler with that row's parameters alone computes.
        """
        if e.ndim != 2 or e.shape[0] != self.n_rows:
            raise InputError(
                f"this scheduler has parameters for B={self.n_rows} rows; e must have shape "
                f"({self.n_rows}, {self.n_joints}); got {e.shape}"
            )
        es = np.ascontiguousarray(self.G1 * e)
        ds = np.ascontiguousarray(self.G2 * edot)
        r = np.empty((2, *e.shape))
        if e.size >= PARALLEL_THRESHOLD and _PARALLEL[0]:
            code = K.schedule_parallel(self._Fa, self._Ia, es, ds, r, _n_chunks())
        else:
            code = K.schedule_serial(self._Fa, self._Ia, es, ds, r)
        if code >= 0:
            self._raise(code % 4, e, edot, code // 4)
        Kp = self.Kp_min + (self.Kp_max - self.Kp_min) * r[0]
        Kv = self.Kv_min + (self.Kv_max - self.Kv_min) * r[1]
        return Kp, Kv

    def rows(self, lo: int, hi: int) -> FuzzyGainScheduler:
        """Return the scheduler of rows lo..hi-1 (itself when the parameters are shared)."""
        if self.n_rows is None:
            return self
        kp_system, kv_system, kp_inputs, kv_inputs, mapping, tabulate = self._init_args

        def cut(x: np.ndarray) -> np.ndarray:
            return x[lo:hi] if x.ndim == 2 else x

        return FuzzyGainScheduler(
            kp_system,
            kv_system,
            kp_inputs=kp_inputs,
            kv_inputs=kv_inputs,
            mapping=mapping,
            n_joints=self.n_joints,
            G1=cut(self.G1),
            G2=cut(self.G2),
            Kp_min=cut(self.Kp_min),
            Kp_max=cut(self.Kp_max),
            Kv_min=cut(self.Kv_min),
            Kv_max=cut(self.Kv_max),
            tabulate=tabulate,
        )

    def compiled(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(Fa, Ia) of ``command_serial`` when the parameters are shared (None per row)."""
        if self.n_rows is not None or type(self).command is not FuzzyGainScheduler.command:
            return None
        return self._Fa, self._Ia

    def compiled_blocks(self) -> list[Any] | None:
        """Return the fused kernel, or per row the kernel and the (B, n) parameters, as a block.

        Per row: the kernel on unit parameters with this scheduler's parameters around it
        (``_row_gains``). None when :meth:`command` or :meth:`gains` is overridden.
        """
        own = FuzzyGainScheduler
        if type(self).command is not own.command or type(self).gains is not own.gains:
            return None
        if self.n_rows is None:
            return super().compiled_blocks()
        B, n = self.n_rows, self.n_joints
        params = [
            np.broadcast_to(x, (B, n)).ravel()
            for x in (self.G1, self.G2, self.Kp_min, self.Kp_max, self.Kv_min, self.Kv_max)
        ]
        return [(K.BLOCK_FUZZY_ROWS, B, np.concatenate([self._Fa, *params]), self._Ia)]

    def command(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CTC command ``a_cmd = a_d + Kv (v_d - v) + Kp (q_d - q)`` with its gains, fused.

        One kernel call for errors, gains and a_cmd (rad/s^2), bitwise what the numpy law
        computes from :meth:`gains`; float64 arrays of one shape (n,) or (B, n).

        Raises:
            InputError: NaN/inf in the errors.

        """
        if self.n_rows is not None:
            return super().command(q, v, q_d, v_d, a_d)
        try:  # the simulator passes float64 arrays of one shape: one chained check
            same = (
                q.shape == v.shape == q_d.shape == v_d.shape == a_d.shape
                and q.dtype == v.dtype == q_d.dtype == v_d.dtype == a_d.dtype == _F64
            )
        except AttributeError:
            same = False
        arrays: tuple[np.ndarray, ...] = (
            (q, v, q_d, v_d, a_d) if same else _same_shape_f64((q, v, q_d, v_d, a_d))
        )
        shape = tuple(arrays[0].shape)
        out = np.empty((3, *shape))
        q_, v_, qd_, vd_, ad_ = arrays
        code = K.command_serial(self._Fa, self._Ia, q_, v_, qd_, vd_, ad_, out)
        if code >= 0:
            self._raise(code % 4, qd_ - q_, vd_ - v_, code // 4)
        return out[0], out[1], out[2]

    def _coerce(self, e, edot):
        out = []
        for name, x in (("e", e), ("edot", edot)):
            try:
                out.append(np.array(x, dtype=np.float64, order="C", copy=True))
            except (TypeError, ValueError) as exc:
                raise InputError(
                    f"{name} must be numeric of shape ({self.n_joints},) or (B, {self.n_joints});"
                    f" got {x!r}"
                ) from exc
        return out[0], out[1]

    def _shape_error(self, e, edot):
        n = self.n_joints
        for name, x in (("e", e), ("edot", edot)):
            if x.ndim not in (1, 2) or x.shape[-1] != n:
                raise InputError(
                    f"{name} must have shape ({n},) for one state or (B, {n}) for a batch; "
                    f"got shape {x.shape}"
                )
        raise InputError(f"e and edot must have the same shape; got {e.shape} and {edot.shape}")

    def _raise(self, status, e, edot, flat):
        idx = np.unravel_index(flat, e.shape)
        idx = int(idx[0]) if len(idx) == 1 else tuple(int(i) for i in idx)
        if status == 1:
            ev, dv = float(e.reshape(-1)[flat]), float(edot.reshape(-1)[flat])
            name = "e" if not math.isfinite(ev) else "edot"
            val = ev if name == "e" else dv
            raise InputError(
                f"{name} must be finite; got {val} at index {idx}. Check the state or the "
                "reference that produced it"
            )
        raise FuzzyError(  # pragma: no cover - presets cover their universes
            f"empty aggregate at index {idx}: the rule base does not cover this input"
        )


def _check_mode(mode: str) -> str:
    if mode not in ("magnitude", "signed"):
        raise FuzzyError(
            f"mode must be 'magnitude' (the paper's intent: high gain for large |error|) or "
            f"'signed' (literal K = K_nom + dK u); got {mode!r}"
        )
    return "magnitude" if mode == "magnitude" else "linear"


@functools.lru_cache(maxsize=32)
def _paper_system(peak: float, n_points: int | None) -> Any:
    """Return the paper's system for one SN/SP peak, built once (10 ms; schedulers only read it)."""
    return paper_fis(peak, n_points=n_points)


def paper_scheduler(
    n_joints: int = 3,
    *,
    G1: Any = G1_DEFAULT,
    G2: Any = G2_DEFAULT,
    Kp_min: Any = KP_BOUNDS_DEFAULT[0],
    Kp_max: Any = KP_BOUNDS_DEFAULT[1],
    Kv_min: Any = KV_BOUNDS_DEFAULT[0],
    Kv_max: Any = KV_BOUNDS_DEFAULT[1],
    mode: str = "magnitude",
    n_points: int | None = None,
    tabulate: bool = True,
    peak: float = 0.5,
) -> FuzzyGainScheduler:
    """Build the paper's scheduler: Kp from x_p = sat(G1 e), Kv from x_v = sat(G2 e').

    Both through :func:`~puma_fuzzy.fuzzy.paper_fis` (five rules, max-min, centroid, u in
    [-5/6, 5/6]). ``mode="magnitude"`` (default): K = K_min + (K_max - K_min) |u| / (5/6),
    high gain for a large error of either sign. ``mode="signed"``: the literal reading
    K = K_nom + dK u with K_nom = (K_min + K_max)/2, dK = (K_max - K_min) / (2 * 5/6)
    (a negative error lowers the gain). ``n_points`` selects a discretised centroid;
    ``tabulate=False`` runs the general exact kernel instead of the exact table.
    ``peak`` places the SN/SP peaks of :func:`~puma_fuzzy.fuzzy.paper_fis` (0.5: Fig. 2);
    u_max = (2 + peak)/3 follows from the system's output range.
    """
    plain = isinstance(peak, (int, float)) and not isinstance(peak, bool)
    fis = _paper_system(float(peak), n_points) if plain else paper_fis(peak, n_points=n_points)
    return FuzzyGainScheduler(
        fis,
        fis,
        kp_inputs="e",
        kv_inputs="edot",
        mapping=_check_mode(mode),
        n_joints=n_joints,
        G1=G1,
        G2=G2,
        Kp_min=Kp_min,
        Kp_max=Kp_max,
        Kv_min=Kv_min,
        Kv_max=Kv_max,
        tabulate=tabulate,
    )


def zhao_scheduler(
    n_joints: int = 3,
    *,
    G1: Any = G1_DEFAULT,
    G2: Any = G2_DEFAULT,
    Kp_min: Any = KP_BOUNDS_DEFAULT[0],
    Kp_max: Any = KP_BOUNDS_DEFAULT[1],
    Kv_min: Any = KV_BOUNDS_DEFAULT[0],
    Kv_max: Any = KV_BOUNDS_DEFAULT[1],
    n_points: int | None = None,
    and_method: str = "min",
) -> FuzzyGainScheduler:
    """Two-input scheduler after Zhao, Tomizuka & Isaka (IEEE T-SMC 23(5), 1993).

    Inputs (x_p, x_v) with seven sets each; Tables I and II of the paper give Big/Small
    factors K'p, K'd in [0, 1] (:func:`~puma_fuzzy.fuzzy.zhao_fis`), mapped linearly from
    their output range [1/3, 2/3] onto [K_min, K_max]: K = K_min + (K_max - K_min) K'.
    Zhao's third table (alpha, for the integral gain) is not used: CTC has no I term.
    ``and_method``: ``"min"`` (default) or ``"prod"`` for the AND of e and de
    (:func:`~puma_fuzzy.fuzzy.zhao_fis`).
    """
    kp = zhao_fis("kp", n_points=n_points, and_method=and_method)
    kd = zhao_fis("kd", n_points=n_points, and_method=and_method)
    return FuzzyGainScheduler(
        kp,
        kd,
        kp_inputs="both",
        kv_inputs="both",
        mapping="linear",
        n_joints=n_joints,
        G1=G1,
        G2=G2,
        Kp_min=Kp_min,
        Kp_max=Kp_max,
        Kv_min=Kv_min,
        Kv_max=Kv_max,
    )
