r"""Batch simulation: B plants with their own parameters under one control law, in lock step.

Each plant b obeys (Pinocchio ABA on the plant's own inertial parameters, plus its friction)

.. math::
    \ddot q_b = M_b(q_b)^{-1}\big(\tau_b + \tau_{ext,b}(t) - C_b\dot q_b - G_b(q_b)
    - F_b(\dot q_b)\big)

and the controller is the one :func:`~puma_fuzzy.simulate` runs, evaluated for all plants at
once on the controller's model (shared, or one per plant):

.. math::
    \tau_b = \hat M(q_b)\big(\ddot q_d + K_v\dot e_b + K_p e_b\big) + \hat C\dot q_b + \hat G
    + \hat F(\dot q_b),\qquad (K_p, K_v) = \mathrm{scheduler}(e_b, \dot e_b)

The fuzzy scheduler is called once per control step for the whole (B, n) error array.
Integration is semi-implicit Euler (v += dt a, q += dt v), the same arithmetic in the same order
as ``simulate(..., integrator="euler")``, so plant b of a batch equals the single simulation of
plant b: bit for bit with ``convention="local"``, to rounding (about 1e-15 relative) with the
default, faster WORLD-convention ABA.

Logging: every step, every ``log_every`` steps, or none (``log_every=0``: metrics only). Metrics
(the fields of :class:`~puma_fuzzy.metrics.Metrics`) are always accumulated at the full rate,
in chunks, so they equal ``compute_metrics`` of the fully logged run whatever is logged.
"""

from __future__ import annotations

import math
import mmap
import os
import signal
import time as _time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._validation import finite_array, positive_time, state_array, whole_steps
from ..errors import ConfigurationError, DivergenceError, InputError
from ..model.batch_dynamics import BatchDynamics, default_threads
from ..results.batch_result import METRIC_NAMES, SIGNALS, BatchInterrupted, BatchResult
from ..results.metrics import DEFAULT_BAND, DEFAULT_TRANSIENT
from .disturbances import sample_disturbance
from .trajectory import as_trajectory, sample_trajectory

__all__ = ["simulate_batch"]

_CHUNK = 100  # steps per chunk (metrics reduction, log copy, progress update)
DEFAULT_MAX_LOG_BYTES = 1.0e9  # bytes: log budget before simulate_batch refuses (well inside 2 GB)


# ----------------------------------------------------------------------------- helpers
def _per_plant(name: str, value: Any, B: int, n: int, *, positive: bool = False) -> np.ndarray:
    """Scalar, (n,), (B,) or (B, n) -> (B, n) float64."""
    arr = finite_array(name, value)
    if arr.ndim == 0:
        out = np.full((B, n), float(arr))
    elif arr.shape == (n,):
        out = np.broadcast_to(arr, (B, n)).copy()
    elif arr.shape == (B,):
        out = np.repeat(arr[:, None], n, axis=1)
    elif arr.shape == (B, n):
        out = arr.copy()
    else:
        raise InputError(
            f"{name} must be a scalar, ({n},) per joint, ({B},) per plant or ({B}, {n}); got "
            f"shape {arr.shape} for B={B} plants"
        )
    if positive and not (out > 0).all():
        raise InputError(f"{name} must be > 0 everywhere; got min {out.min()!r}")
    return out


def _state(name: str, value: Any, B: int, n: int) -> np.ndarray:
    if value is None:
        return np.zeros((B, n))
    arr = state_array(name, value, n)
    if arr.ndim == 1:
        return np.broadcast_to(arr, (B, n)).copy()
    if arr.shape[0] != B:
        raise InputError(
            f"{name} has {arr.shape[0]} rows but there are B={B} plants; give one row per plant "
            f"(shape ({B}, {n})) or one state ({n},) for all"
        )
    return arr.copy()


class _Friction:
    """F(v) = Fv v + Fc sign(v) (or Fc tanh(v / v_s)) for (B, n), same arithmetic as Robot."""

    def __init__(self, robots: Sequence[Any], B: int, n: int, what: str):
        models = {r.friction_model for r in robots}
        scales = {float(r.friction_velocity_scale) for r in robots}
        if len(models) > 1 or (models == {"tanh"} and len(scales) > 1):
            raise ConfigurationError(
                f"every {what} must use the same friction model (and tanh velocity scale); got "
                f"{sorted(models)} with scales {sorted(scales)}"
            )
        self.tanh = models == {"tanh"}
        self.scale = scales.pop()
        if len(robots) == 1:
            self.Fv = np.array(robots[0]._fv)
            self.Fc = np.array(robots[0]._fc)
        else:
            self.Fv = np.stack([np.asarray(r._fv, dtype=np.float64) for r in robots])
            self.Fc = np.stack([np.asarray(r._fc, dtype=np.float64) for r in robots])
        self.zero = not (self.Fv.any() or self.Fc.any())

    def __call__(self, v: np.ndarray) -> np.ndarray:
        if self.tanh:
            return self.Fv * v + self.Fc * np.tanh(v / self.scale)
        return self.Fv * v + self.Fc * np.sign(v)


def _controller_kind(controller: Any) -> str:
    from ..control.controllers import ComputedTorqueController, PDGravityController

    if isinstance(controller, ComputedTorqueController):
        return "ctc"
    if isinstance(controller, PDGravityController):
        return "pd"
    raise ConfigurationError(
        f"simulate_batch runs ComputedTorqueController and PDGravityController; got "
        f"{type(controller).__name__}. Run other controllers one plant at a time with simulate()"
    )


class _Law:
    """The controller of controllers.py, vectorised over plants (same arithmetic, same order).

    ``Kp``, ``Kv`` (fixed gains) and ``kp_scale``, ``kv_scale`` are validated (B, n) arrays or
    None (controller gains, no scaling).
    """

    def __init__(
        self,
        controller: Any,
        robots: list[Any],
        B: int,
        n: int,
        *,
        Kp: Any,
        Kv: Any,
        kp_scale: Any,
        kv_scale: Any,
        group_size: int,
        threads: int,
        method: str,
    ):
        self.kind = _controller_kind(controller)
        self.scheduler = getattr(controller, "scheduler", None)
        self.Kp = np.broadcast_to(controller.Kp, (B, n)).copy() if Kp is None else Kp
        self.Kv = np.broadcast_to(controller.Kv, (B, n)).copy() if Kv is None else Kv
        self.kp_scale, self.kv_scale = kp_scale, kv_scale
        if self.scheduler is None:
            if kp_scale is not None:
                self.Kp = kp_scale * self.Kp
            if kv_scale is not None:
                self.Kv = kv_scale * self.Kv
        self.comp = bool(controller.friction_compensation)
        self.lim = controller.tau_limit
        self.dyn = BatchDynamics(
            [r.model for r in robots] if len(robots) > 1 else [robots[0].model] * B,
            group_size=group_size,
            threads=threads,
            method=method,
        )
        self.fric = _Friction(robots, B, n, "controller model")
        self.zeros = np.zeros((B, n))
        self.rows: int | None = None  # set in forked workers, see serial_scheduler()

    def serial_scheduler(self, n: int) -> None:
        """Evaluate the scheduler in blocks below its numba parallel threshold.

        numba's OpenMP layer terminates a forked child that launches a parallel kernel when
        the parent already used one; the kernels are elementwise, so blocks change nothing.
        """
        try:
            from ..fuzzy.system import PARALLEL_THRESHOLD
        except ImportError:  # pragma: no cover - engine without the constant
            PARALLEL_THRESHOLD = 4096
        self.rows = max(1, (int(PARALLEL_THRESHOLD) - 1) // n)

    def __call__(self, q, v, qd, vd, ad):
        if self.kind == "pd":
            tau = (
                self.Kp * (qd - q)
                + self.Kv * (vd - v)
                + self.dyn._run("rnea", q, self.zeros, self.zeros)
            )
            Kp, Kv = self.Kp, self.Kv
        else:
            e = qd - q
            ed = vd - v
            if self.scheduler is None:
                Kp, Kv = self.Kp, self.Kv
            elif self.rows is None or e.shape[0] <= self.rows:
                Kp, Kv = self.scheduler.gains(e, ed)
            else:  # forked worker: row blocks below the numba parallel threshold
                Kp, Kv = np.empty_like(e), np.empty_like(e)
                for r0 in range(0, e.shape[0], self.rows):
                    blk = slice(r0, r0 + self.rows)
                    Kp[blk], Kv[blk] = self.scheduler.gains(e[blk], ed[blk])
            if self.scheduler is not None:
                if self.kp_scale is not None:
                    Kp = self.kp_scale * Kp
                if self.kv_scale is not None:
                    Kv = self.kv_scale * Kv
            tau = self.dyn._run("rnea", q, v, ad + Kv * ed + Kp * e).copy()
        if self.comp:
            tau = tau + self.fric(v)
        if self.lim is not None:
            tau = np.clip(tau, -self.lim, self.lim)
        return tau, Kp, Kv


class _MetricsAccumulator:
    """Full-rate metrics of :func:`~puma_fuzzy.metrics.compute_metrics`, fed chunk by chunk.

    Chunks overlap by one sample (the last of one is the first of the next); integrals use the
    trapezoid rule on the actual grid, so the sum over chunks is the integral over the run.
    """

    def __init__(self, B: int, n: int, band: np.ndarray, transient: float, t0: float):
        z = lambda: np.zeros((B, n))  # noqa: E731
        self.band = band
        self.transient = transient
        self.t0 = t0
        self.t_after0 = None
        self.t_last = t0
        self.e2, self.e2a, self.ae, self.tae, self.tau2 = z(), z(), z(), z(), z()
        self.emax, self.emaxa, self.taumax, self.tv = z(), z(), z(), z()
        self.n_after = 0
        self.found = np.zeros((B, n), bool)
        self.k_t0, self.k_t1, self.m0, self.m1 = z(), z(), z(), z()
        self.last_abs = None

    def update(self, t: np.ndarray, e: np.ndarray, tau: np.ndarray, first: bool) -> None:
        """Add samples t (C,), e and tau (C, B, n); the first sample repeats the last one fed."""
        ae = np.abs(e)
        at = np.abs(tau)
        if t.size >= 2:
            # trapezoid rule as one weighted sum per signal: int f dt = sum_k w_k f_k with
            # w_0 = (t_1 - t_0)/2, w_k = (t_{k+1} - t_{k-1})/2, w_last = (t_last - t_prev)/2
            # (the same integral as np.trapezoid, with fewer passes over the chunk)
            h = np.diff(t)
            w = np.empty_like(t)
            w[0] = h[0] / 2
            w[-1] = h[-1] / 2
            w[1:-1] = (h[:-1] + h[1:]) / 2
            # (no BLAS: its summation order depends on the batch layout, and results must not
            # depend on how plants are split between workers)
            wc = w[:, None, None]
            self.e2 += (wc * (e * e)).sum(axis=0)
            self.ae += (wc * ae).sum(axis=0)
            self.tae += ((w * t)[:, None, None] * ae).sum(axis=0)
            self.tau2 += (wc * (tau * tau)).sum(axis=0)
            self.tv += np.abs(np.diff(tau, axis=0)).sum(axis=0)
            # settling: last sample outside the band, candidates 0..C-2 (C-1 is the next
            # chunk's first sample, or the run's end, handled in finish())
            out = ae[:-1] > self.band
            anyout = out.any(axis=0)
            if anyout.any():
                last = out.shape[0] - 1 - np.argmax(out[::-1], axis=0)
                b_idx, j_idx = np.nonzero(anyout)
                k = last[b_idx, j_idx]
                self.found[b_idx, j_idx] = True
                self.k_t0[b_idx, j_idx] = t[k]
                self.k_t1[b_idx, j_idx] = t[k + 1]
                self.m0[b_idx, j_idx] = ae[k, b_idx, j_idx]
                self.m1[b_idx, j_idx] = ae[k + 1, b_idx, j_idx]
        np.maximum(self.emax, ae.max(axis=0), out=self.emax)
        np.maximum(self.taumax, at.max(axis=0), out=self.taumax)
        after = t >= self.transient
        if after.any():
            i0 = int(np.argmax(after))
            ta = t[i0:]
            if self.t_after0 is None:
                self.t_after0 = float(ta[0])
            if ta.size >= 2:
                self.e2a += np.trapezoid(e[i0:] ** 2, ta, axis=0)
            np.maximum(self.emaxa, ae[i0:].max(axis=0), out=self.emaxa)
            self.n_after += ta.size - (0 if first or i0 > 0 else 1)
        self.t_last = float(t[-1])
        self.last_abs = ae[-1]

    def finish(self) -> dict[str, np.ndarray]:
        span = self.t_last - self.t0
        nan = np.full_like(self.e2, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            settle = np.where(self.found, 0.0, self.t0)
            frac = np.where(self.m0 != self.m1, (self.m0 - self.band) / (self.m0 - self.m1), 1.0)
            settle = np.where(self.found, self.k_t0 + frac * (self.k_t1 - self.k_t0), settle)
            if self.last_abs is not None:
                settle = np.where(self.last_abs > self.band, np.inf, settle)
            has_after = self.n_after >= 2 and self.t_after0 is not None
            span_a = (self.t_last - self.t_after0) if has_after else np.nan
            return {
                "rms_error": np.sqrt(self.e2 / span) if span > 0 else nan,
                "max_error": self.emax.copy(),
                "rms_error_after": np.sqrt(self.e2a / span_a) if has_after else nan,
                "max_error_after": self.emaxa.copy() if has_after else nan,
                "iae": self.ae.copy(),
                "itae": self.tae.copy(),
                "settling_time": settle,
                "peak_torque": self.taumax.copy(),
                "rms_torque": np.sqrt(self.tau2 / span) if span > 0 else nan,
                "torque_variation": self.tv.copy(),
            }


# ----------------------------------------------------------------------------- simulate
def simulate_batch(
    plants: Sequence[Any],
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    *,
    control: str = "continuous",
    control_dt: float | None = None,
    q0: Any = None,
    v0: Any = None,
    disturbance: Any = None,
    controller_model: Any = "shared",
    Kp: Any = None,
    Kv: Any = None,
    kp_scale: Any = None,
    kv_scale: Any = None,
    log_every: int = 1,
    signals: Sequence[str] = SIGNALS,
    log_dtype: Any = np.float64,
    max_log_bytes: float = DEFAULT_MAX_LOG_BYTES,
    band: Any = DEFAULT_BAND,
    transient: float = DEFAULT_TRANSIENT,
    divergence_limit: float = 1e4,
    on_divergence: str = "raise",
    on_interrupt: str = "raise",
    progress: bool | None = None,
    threads: int | None = None,
    method: str = "auto",
    group_size: int = 20,
    convention: str = "world",
    workers: int | None = None,
    meta: dict[str, Any] | None = None,
) -> BatchResult:
    """Simulate B plants, each with its own parameters, under ``controller``; semi-implicit Euler.

    Args:
        plants: B :class:`~puma_fuzzy.robot.Robot` objects of the same arm (e.g. from
            ``nominal.perturbed(...)``); each brings its inertias and friction.
        controller: a ``ComputedTorqueController`` (fixed gains or scheduler) or
            ``PDGravityController`` (see :mod:`~puma_fuzzy.controllers`).
        trajectory: reference ``trajectory(t) -> (q_d, v_d, a_d)`` shared by all plants.
        t_final: duration (s), a multiple of dt.
        dt: integrator step (s).
        control: ``"continuous"`` (every step) or ``"zoh"`` (held for ``control_dt``).
        control_dt: control period (s) for ``"zoh"``, a multiple of dt (default dt).
        q0: initial positions (rad), (n,) for all or (B, n); default 0.
        v0: initial velocities (rad/s), (n,) for all or (B, n); default 0.
        disturbance: one disturbance ``d(t) -> (n,)`` N m for all plants, or a sequence of B.
        controller_model: ``"shared"`` (``controller.robot`` for every plant), ``"plant"``
            (each plant's own model: exact knowledge), or a sequence of B Robots.
        Kp: per-plant fixed Kp, (n,), (B,) or (B, n) (1/s^2; N m/rad for PD).
        Kv: per-plant fixed Kv, same shapes (1/s; N m s/rad for PD).
        kp_scale: per-plant factor on the controller's Kp (scheduled or fixed), > 0.
        kv_scale: per-plant factor on the controller's Kv, > 0.
        log_every: log every k-th step (1: every step; 0: metrics only).
        signals: per-plant signals to log, a subset of :data:`SIGNALS`.
        log_dtype: float64 or float32 for the log (metrics are always float64).
        max_log_bytes: refuse a run whose log would exceed this many bytes.
        band: settling band of the metrics (rad), scalar or per joint.
        transient: start (s) of the "after the transient" window of the metrics.
        divergence_limit: |q| (rad) or |v| (rad/s) beyond this is divergence.
        on_divergence: ``"raise"`` (DivergenceError with the partial result) or ``"flag"``
            (freeze that plant, mark it in ``diverged``; its metrics become NaN).
        on_interrupt: ``"raise"`` (:class:`BatchInterrupted`, a KeyboardInterrupt, carrying
            ``.result``) or ``"return"`` (return the partial result, ``interrupted=True``).
        progress: tqdm bar (None: when the run is expected to take more than 2 s).
        threads: OpenMP threads per worker (default 1: many short OpenMP regions per step
            stall when another process holds a core, so parallelism comes from ``workers``).
        method: see :class:`~puma_fuzzy.batch_dynamics.BatchDynamics` (default "auto").
        group_size: arms per stacked Pinocchio model (default 20: fewer Python calls per
            step; a pin.Data of 20 arms takes about 7 MB).
        convention: ABA convention of the plants, "world" (faster) or "local" (bitwise equal
            to ``simulate``; "world" agrees to rounding, about 1e-15 relative).
        workers: processes sharing the plants (fork; Linux). None: the cores available when
            the run is big enough (B >= 64 and more than about 1 s of work), else 1.
        meta: extra metadata stored in the result.

    Returns:
        :class:`BatchResult`.

    Raises:
        InputError: q0/v0/gains/disturbances whose shapes do not match B plants and n joints.
        ConfigurationError: bad times, modes, signals, memory budget, or mismatched joints.
        ModelError: plants of different structure.
        DivergenceError: a plant diverged (``on_divergence="raise"``); ``.result`` is the
            partial :class:`BatchResult`; the message names the plant.
        BatchInterrupted: Ctrl-C (``on_interrupt="raise"``).

    """
    # ---- validate ------------------------------------------------------------------------
    plants = list(plants)
    B = len(plants)
    if B == 0:
        raise ConfigurationError("plants is empty; give at least one Robot (B >= 1)")
    n = int(plants[0].nv)
    for i, p in enumerate(plants):
        if int(p.nv) != n:
            raise ConfigurationError(f"plant {i} has {p.nv} joints, plant 0 has {n}; use one arm")
    dt = positive_time("dt", dt)
    t_final = positive_time("t_final", t_final)
    N = whole_steps("t_final", t_final, dt, "dt")
    if control == "zoh":
        cdt = dt if control_dt is None else positive_time("control_dt", control_dt)
        hold = whole_steps("control_dt", cdt, dt, "dt")
    elif control == "continuous":
        if control_dt is not None:
            raise ConfigurationError(
                "control_dt applies to control='zoh' only; pass control='zoh' to hold the torque"
            )
        cdt, hold = dt, 1
    else:
        raise ConfigurationError(f"control must be 'continuous' or 'zoh'; got {control!r}")
    if convention not in ("world", "local"):
        raise ConfigurationError(f"convention must be 'world' or 'local'; got {convention!r}")
    if on_divergence not in ("raise", "flag"):
        raise ConfigurationError(f"on_divergence must be 'raise' or 'flag'; got {on_divergence!r}")
    if on_interrupt not in ("raise", "return"):
        raise ConfigurationError(f"on_interrupt must be 'raise' or 'return'; got {on_interrupt!r}")
    if not (math.isfinite(divergence_limit) and divergence_limit > 0):
        raise ConfigurationError(
            f"divergence_limit must be finite and > 0; got {divergence_limit!r}"
        )
    log_every = int(log_every)
    if log_every < 0:
        raise ConfigurationError(f"log_every must be >= 0 (0: metrics only); got {log_every}")
    signals = tuple(signals)
    unknown = [s for s in signals if s not in SIGNALS]
    if unknown:
        raise ConfigurationError(f"unknown signals {unknown}; choose from {SIGNALS}")
    log_dtype = np.dtype(log_dtype)
    if log_dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ConfigurationError(f"log_dtype must be float64 or float32; got {log_dtype}")
    band_arr = _per_plant("band", band, 1, n, positive=True)[0]
    if not (math.isfinite(transient) and 0.0 <= transient < t_final):
        raise ConfigurationError(
            f"transient must lie in [0, {t_final:g}) s, the run's time span; got {transient!r}"
        )
    if len(np.flatnonzero(np.arange(N + 1) * dt >= transient)) < 2:
        raise ConfigurationError(
            f"transient={transient!r} s leaves fewer than 2 samples; choose an earlier time"
        )
    trajectory = as_trajectory(trajectory, n_joints=n)
    if int(trajectory.n_joints) != n or int(getattr(controller, "n_joints", n)) != n:
        raise ConfigurationError(
            f"joint counts differ: plants have {n}, controller "
            f"{getattr(controller, 'n_joints', '?')}, trajectory {trajectory.n_joints}"
        )

    kind = _controller_kind(controller)
    scheduled = getattr(controller, "scheduler", None) is not None
    if scheduled and (Kp is not None or Kv is not None):
        raise ConfigurationError(
            "Kp/Kv per plant apply to fixed-gain controllers; this controller has a scheduler. "
            "Use kp_scale/kv_scale to scale the scheduled gains per plant"
        )
    gains = {
        name: None if val is None else _per_plant(name, val, B, n, positive=True)
        for name, val in (("Kp", Kp), ("Kv", Kv), ("kp_scale", kp_scale), ("kv_scale", kv_scale))
    }

    # controller models
    if isinstance(controller_model, str):
        if controller_model == "shared":
            ctrl_robots: list[Any] = [controller.robot]
        elif controller_model == "plant":
            ctrl_robots = plants
        else:
            raise ConfigurationError(
                f"controller_model must be 'shared', 'plant' or a sequence of B Robots; got "
                f"{controller_model!r}"
            )
    else:
        ctrl_robots = list(controller_model)
        if len(ctrl_robots) != B:
            raise InputError(
                f"controller_model has {len(ctrl_robots)} robots but there are B={B} plants; "
                "give one per plant, or 'shared'/'plant'"
            )
        for i, r in enumerate(ctrl_robots):
            if int(r.nv) != n:
                raise ConfigurationError(f"controller model {i} has {r.nv} joints, plants have {n}")
    q = _state("q0", q0, B, n)
    v = _state("v0", v0, B, n)

    t = np.arange(N + 1) * dt
    Qd, Vd, Ad = sample_trajectory(trajectory, t)
    if disturbance is None or not isinstance(disturbance, Sequence):
        if disturbance is not None and getattr(disturbance, "n_joints", n) != n:
            raise ConfigurationError(
                f"disturbance has {disturbance.n_joints} joints but the plants have {n}"
            )
        D = sample_disturbance(disturbance, t, n)  # (N + 1, n), shared
    else:
        if len(disturbance) != B:
            raise InputError(
                f"disturbance has {len(disturbance)} entries but there are B={B} plants; give "
                "one disturbance for all or exactly one per plant"
            )
        D = np.empty((N + 1, B, n))
        for i, d in enumerate(disturbance):
            D[:, i] = sample_disturbance(d, t, n)

    # ---- workers and log ---------------------------------------------------------------
    cores = default_threads()
    if workers is None:
        workers = cores if (B >= 64 and N * B * 1.5e-6 > 1.0 and hasattr(os, "fork")) else 1
    workers = int(workers)
    if workers < 1:
        raise ConfigurationError(f"workers must be >= 1; got {workers}")
    if workers > 1 and not hasattr(os, "fork"):
        raise ConfigurationError("workers > 1 needs os.fork (Linux/macOS); pass workers=1")
    workers = min(workers, B)
    if threads is None:
        # One OpenMP thread per worker: fine-grained OpenMP collapses (10x slower measured)
        # when another process holds a core, while forked workers degrade gracefully.
        threads = 1
    threads = int(threads)
    if threads < 1:
        raise ConfigurationError(f"threads must be >= 1; got {threads}")

    log_idx = np.arange(0, N + 1, log_every) if log_every else np.zeros(0, int)
    T_log = log_idx.size
    log_sig = signals if log_every else ()
    need = T_log * B * n * log_dtype.itemsize * len(log_sig)
    if need > max_log_bytes:
        raise ConfigurationError(
            f"logging {len(log_sig)} signals of B={B} plants at {T_log} samples needs "
            f"{need / 1e9:.2f} GB (> max_log_bytes={max_log_bytes / 1e9:.2f} GB); use "
            "log_dtype=np.float32, a larger log_every, fewer signals, or log_every=0 (metrics only)"
        )
    shared = workers > 1
    logs = {s: _empty((T_log, B, n), log_dtype, shared) for s in log_sig}
    progress_arr = _empty((workers,), np.int64, shared)
    progress_arr[:] = 0
    stop = _empty((1,), np.int64, shared)
    stop[:] = 0

    spec = dict(
        plants=plants,
        ctrl_robots=ctrl_robots,
        controller=controller,
        gains=gains,
        q=q,
        v=v,
        D=D,
        Qd=Qd,
        Vd=Vd,
        Ad=Ad,
        t=t,
        N=N,
        dt=dt,
        hold=hold,
        lim=float(divergence_limit),
        on_divergence=on_divergence,
        band=band_arr,
        transient=float(transient),
        log_idx=log_idx,
        group_size=int(group_size),
        threads=threads,
        method=method,
        convention=convention,
        joint_names=list(getattr(plants[0], "joint_names", [f"joint{j + 1}" for j in range(n)])),
    )
    run_meta: dict[str, Any] = {
        "controller": getattr(controller, "name", type(controller).__name__),
        "controller_type": kind,
        "controller_settings": controller.describe() if hasattr(controller, "describe") else {},
        "controller_model": controller_model if isinstance(controller_model, str) else "per plant",
        "integrator": "euler",
        "control": control,
        "dt": dt,
        "control_dt": cdt,
        "t_final": t_final,
        "n_plants": B,
        "joint_names": spec["joint_names"],
        "workers": workers,
        "threads": threads,
        "log_every": log_every,
        "log_dtype": str(log_dtype),
    }
    if meta:
        run_meta.update(meta)

    expected = N * B * 1.5e-6 / workers  # s, measured order of the cost per plant-step
    show = (expected > 2.0) if progress is None else bool(progress)
    bar = None
    if show:
        from tqdm.auto import tqdm

        bar = tqdm(total=N, desc=f"simulate_batch B={B}", unit="step", leave=False)

    bounds = np.linspace(0, B, workers + 1).round().astype(int)
    t_start = _time.perf_counter()
    interrupted = False
    try:
        if workers == 1:

            def tick(k: int) -> None:
                if bar is not None:
                    bar.update(k - bar.n)

            outcomes = [_run_slice(spec, 0, B, logs, tick, stop, catch_interrupt=True)]
            interrupted = outcomes[0]["interrupted"]
        else:
            outcomes, interrupted = _run_forked(spec, bounds, logs, progress_arr, stop, bar)
    finally:
        if bar is not None:
            bar.close()
    wall = _time.perf_counter() - t_start

    # ---- merge -------------------------------------------------------------------------
    written = min(o["written"] for o in outcomes)
    metrics = {k: np.concatenate([o["metrics"][k] for o in outcomes]) for k in METRIC_NAMES}
    diverged = np.concatenate([o["diverged"] for o in outcomes])
    t_div = np.concatenate([o["t_div"] for o in outcomes])
    for key in metrics:
        metrics[key][diverged] = np.nan
    m = int(np.searchsorted(log_idx, written)) if T_log else 0
    sel = log_idx[:m]
    run_meta.update(
        method=outcomes[0]["method"],
        controller_method=outcomes[0]["controller_method"],
        group_size=outcomes[0]["group_size"],
        wall_time=wall,
        steps_per_worker=[max(o["written"] - 1, 0) for o in outcomes],
    )
    result = BatchResult(
        t=t[sel],
        q_d=Qd[sel],
        v_d=Vd[sel],
        a_d=Ad[sel],
        signals={s_: a[:m] for s_, a in logs.items()},  # shared maps kept: no copy
        tau_ext=D[sel],
        metrics=metrics,
        band=band_arr,
        transient=float(transient),
        diverged=diverged,
        divergence_time=t_div,
        n_steps=max(written - 1, 0),
        t_end=float(t[written - 1]) if written else 0.0,
        interrupted=bool(interrupted),
        meta=run_meta,
    )
    for o, lo in zip(outcomes, bounds[:-1], strict=True):
        info = o["divergence"]
        if info is not None:
            i = int(lo) + info["plant"]
            raise DivergenceError(
                f"plant {i} diverged at t={info['time']:.6g} s: joint {info['joint']} "
                f"({spec['joint_names'][info['joint']]}) q={info['q']!r} rad, v={info['v']!r} "
                f"rad/s (limit {divergence_limit:g}); reduce dt, lower the gains, check the "
                "plant, or pass on_divergence='flag' to keep the other plants running",
                time=info["time"],
                joint=info["joint"],
                result=result,
            )
    if interrupted:
        if on_interrupt == "return":
            warnings.warn(
                f"simulate_batch interrupted at t={result.t_end:.6g} s; returning the partial "
                "result (interrupted=True)",
                RuntimeWarning,
                stacklevel=2,
            )
            return result
        raise BatchInterrupted(result)
    return result


def _empty(shape: tuple[int, ...], dtype: Any, shared: bool) -> np.ndarray:
    """np.empty, or the same in anonymous shared memory (visible to forked workers)."""
    dtype = np.dtype(dtype)
    if not shared:
        return np.empty(shape, dtype)
    nbytes = max(1, int(np.prod(shape)) * dtype.itemsize)
    buf = mmap.mmap(-1, nbytes)  # MAP_SHARED | MAP_ANONYMOUS
    return np.frombuffer(buf, dtype=dtype, count=int(np.prod(shape))).reshape(shape)


def _run_forked(spec, bounds, logs, progress_arr, stop, bar):
    """Run slices in forked processes writing into shared logs; Ctrl-C stops them cleanly."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    procs, conns = [], []
    try:
        for w in range(len(bounds) - 1):
            parent_conn, child_conn = ctx.Pipe(duplex=False)
            p = ctx.Process(
                target=_worker,
                args=(
                    spec,
                    int(bounds[w]),
                    int(bounds[w + 1]),
                    logs,
                    progress_arr,
                    w,
                    stop,
                    child_conn,
                ),
                daemon=True,
            )
            p.start()
            child_conn.close()
            procs.append(p)
            conns.append(parent_conn)
    except BaseException:  # Ctrl-C while starting: stop the started workers, then re-raise
        stop[0] = 1
        for p in procs:
            p.join(5.0)
            if p.is_alive():
                p.terminate()
        raise
    outcomes: list[Any] = [None] * len(procs)
    interrupted = False
    pending = set(range(len(procs)))
    while pending:
        try:
            for w in list(pending):
                if conns[w].poll(0.05):
                    try:
                        outcomes[w] = conns[w].recv()
                    except EOFError:
                        procs[w].join(1.0)
                        outcomes[w] = (
                            "error",
                            RuntimeError(
                                f"batch worker {w} died (exit code {procs[w].exitcode}) without a "
                                "result; run with workers=1 to see the error"
                            ),
                        )
                    pending.discard(w)
                elif not procs[w].is_alive() and not conns[w].poll(0):
                    outcomes[w] = (
                        "error",
                        RuntimeError(
                            f"batch worker {w} died (exit code {procs[w].exitcode}) "
                            "without a result"
                        ),
                    )
                    pending.discard(w)
            if bar is not None:
                bar.update(max(0, int(progress_arr.min()) - bar.n))
        except KeyboardInterrupt:
            interrupted = True
            stop[0] = 1  # workers stop at their next chunk boundary and report
    for p in procs:
        p.join()
    for o in outcomes:
        if o[0] == "error":
            raise o[1]
    return [o[1] for o in outcomes], interrupted or any(o[1]["interrupted"] for o in outcomes)


def _worker(spec, lo, hi, logs, progress_arr, w, stop, conn):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and sets `stop`

    def tick(k: int) -> None:
        progress_arr[w] = k

    try:
        out = _run_slice(spec, lo, hi, logs, tick, stop, catch_interrupt=False)
        conn.send(("ok", out))
    except BaseException as exc:  # report every failure to the parent
        try:
            conn.send(("error", exc))
        except Exception:
            conn.send(("error", RuntimeError(f"batch worker {w} failed: {exc!r}")))
    finally:
        conn.close()


def _run_slice(spec, lo, hi, logs, tick, stop, *, catch_interrupt):
    """Simulate plants lo..hi-1, writing logs[:, lo:hi]; return metrics and status."""
    plants = spec["plants"][lo:hi]
    b = hi - lo
    n = int(plants[0].nv)
    ctrl = spec["ctrl_robots"]
    ctrl = ctrl if len(ctrl) == 1 else ctrl[lo:hi]
    g = {k: None if val is None else val[lo:hi] for k, val in spec["gains"].items()}
    law = _Law(
        spec["controller"],
        ctrl,
        b,
        n,
        Kp=g["Kp"],
        Kv=g["Kv"],
        kp_scale=g["kp_scale"],
        kv_scale=g["kv_scale"],
        group_size=spec["group_size"],
        threads=spec["threads"],
        method=spec["method"],
    )
    if not catch_interrupt:  # forked worker
        law.serial_scheduler(n)
    dyn = BatchDynamics(
        [p.model for p in plants],
        group_size=spec["group_size"],
        threads=spec["threads"],
        method=spec["method"],
        convention=spec["convention"],
    )
    fric = _Friction(plants, b, n, "plant")
    q = spec["q"][lo:hi].copy()
    v = spec["v"][lo:hi].copy()
    D = spec["D"] if spec["D"].ndim == 2 else spec["D"][:, lo:hi]
    Qd, Vd, Ad, t = spec["Qd"], spec["Vd"], spec["Ad"], spec["t"]
    N, dt, hold, lim = spec["N"], spec["dt"], spec["hold"], spec["lim"]
    log_idx = spec["log_idx"]
    views = {s_: arr[:, lo:hi] for s_, arr in logs.items()}
    C = _CHUNK
    buf = {s_: np.empty((C + 1, b, n)) for s_ in SIGNALS}
    bq, bv, ba, btau, bkp, bkv = (buf[s_] for s_ in SIGNALS)
    acc = _MetricsAccumulator(b, n, spec["band"], spec["transient"], float(t[0]))
    diverged = np.zeros(b, bool)
    t_div = np.full(b, np.inf)
    st = {"written": 0, "flushed": -1, "chunk_start": 0}
    divergence = None
    interrupted = False

    def flush(k_last: int) -> None:
        s0 = st["chunk_start"]
        rows = k_last - s0 + 1
        if k_last <= st["flushed"] or rows < 1:
            return
        first = st["flushed"] < 0
        E = Qd[s0 : k_last + 1, None, :] - bq[:rows]
        acc.update(t[s0 : k_last + 1], E, btau[:rows], first)
        if views:
            lo_ = s0 if first else s0 + 1
            sel = log_idx[(log_idx >= lo_) & (log_idx <= k_last)]
            if sel.size:
                dst = np.searchsorted(log_idx, sel)
                for s_, arr in views.items():
                    arr[dst] = buf[s_][sel - s0]
        st["flushed"] = k_last
        tick(k_last)

    aba = dyn._run
    tau = Kp_ = Kv_ = None
    k = 0
    row = 0
    try:
        while True:
            if k % hold == 0:
                tau, Kp_, Kv_ = law(q, v, Qd[k], Vd[k], Ad[k])
            a = aba("aba", q, v, tau + D[k] - fric(v))
            bq[row] = q
            bv[row] = v
            ba[row] = a
            btau[row] = tau
            bkp[row] = Kp_
            bkv[row] = Kv_
            st["written"] = k + 1
            if row == C or k == N:
                flush(k)
                for arr in buf.values():
                    arr[0] = arr[row]
                st["chunk_start"] = k
                row = 0
                if stop[0] and k < N:
                    interrupted = True
                    break
            if k == N:
                break
            vn = v + dt * a
            qn = q + dt * vn
            if not (np.abs(qn).max() < lim and np.abs(vn).max() < lim):
                bad = ~((np.abs(qn) < lim).all(axis=1) & (np.abs(vn) < lim).all(axis=1))
                new = bad & ~diverged
                if spec["on_divergence"] == "raise" and new.any():
                    i = int(np.flatnonzero(new)[0])
                    x = np.concatenate([qn[i], vn[i]])
                    j = int(np.flatnonzero(~(np.abs(x) < lim))[0]) % n
                    divergence = {
                        "plant": i,
                        "time": (k + 1) * dt,
                        "joint": j,
                        "q": float(qn[i, j]),
                        "v": float(vn[i, j]),
                    }
                    stop[0] = 1  # tell the other workers
                    break
                diverged |= bad
                t_div[new] = (k + 1) * dt
            if diverged.any():  # frozen plants keep their last good position, at rest
                qn[diverged] = q[diverged]
                vn[diverged] = 0.0
            q, v = qn, vn
            k += 1
            row += 1
    except KeyboardInterrupt:
        if not catch_interrupt:
            raise
        interrupted = True
    if st["written"] >= 1:
        flush(st["written"] - 1)
    if st["written"] >= 2:
        metrics = acc.finish()
    else:
        metrics = {key: np.full((b, n), np.nan) for key in METRIC_NAMES}
    return {
        "metrics": metrics,
        "diverged": diverged,
        "t_div": t_div,
        "written": st["written"],
        "interrupted": interrupted,
        "divergence": divergence,
        "method": dyn.method,
        "controller_method": law.dyn.method,
        "group_size": dyn.group_size,
    }
