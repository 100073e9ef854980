r"""The one closed-loop simulation core: B plants in lock step (a single run is B = 1).

Plant b (a :class:`~puma_fuzzy.contracts.Dynamics` row: Pinocchio ABA on its own parameters,
plus its friction) under the controller's torque and the disturbance:

.. math::
    \ddot q_b = M_b(q_b)^{-1}\big(\tau_b + \tau_{ext,b}(t) - C_b\dot q_b - G_b - F_b(\dot q_b)\big)

Integrators, step dt, N steps:

- ``"euler"``: semi-implicit (symplectic) Euler, :math:`v_{k+1} = v_k + dt\,a_k`,
  :math:`q_{k+1} = q_k + dt\,v_{k+1}`; order 1.
- ``"rk4"``: classical Runge-Kutta on (q, v); order 4. References and disturbances are
  sampled on the half-step grid.

Control: continuous (the controller runs at every integrator stage) or zero-order hold
(every ``hold`` steps, the torque held in between). Measurement noise is drawn once per
control update and held over the RK4 stages. Torque saturation is the controller's
(:meth:`~puma_fuzzy.control.base.Controller.command`). A sensor
(:class:`~puma_fuzzy.sim.measurement.SensorState`) maps the noisy state at each control
update to the measurement (encoder, velocity estimate, filter) and delays the saturated
torque; the RK4 stages of continuous control quantise their state only.

Row k of the log is self-consistent: tau[k] is the torque applied at (q[k], v[k]) (with a
delay, the previous update's command) and a[k] its acceleration there. Metrics
are accumulated at the full rate, in chunks of :func:`chunk_steps` steps, whatever is logged
(the metrics do not depend on the chunk length).
Divergence (a |q| or |v| at or beyond the limit, or non-finite) either stops the run
(``"raise"``) or freezes that plant at its last good position, at rest (``"flag"``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..contracts import Dynamics
from ..control.base import Controller
from ..results.batch_result import METRIC_NAMES, SIGNALS
from ..results.metrics import MetricsAccumulator
from . import kernel, stages
from .disturbances import NoiseStreams
from .measurement import SensorState

__all__ = ["CHUNK", "CHUNK_MAX", "Loop", "chunk_steps", "run_loop"]

CHUNK = 100  # fewest steps per chunk: metrics reduction, log copy, progress, Ctrl-C checks
CHUNK_MAX = 10_000  # most steps per chunk: a progress tick and a stop check at least this often
CHUNK_ROWS = 200_000  # steps x rows per chunk at most: 6 signal buffers of about 5 MB each


def chunk_steps(B: int) -> int:
    """Return the steps per chunk for B rows: CHUNK_ROWS / B, within CHUNK..CHUNK_MAX.

    A chunk costs a Python flush (metrics, log copy, progress) of about 0.1 ms, so a single
    run takes long chunks (10 000 steps: one flush per 10 s at 1 kHz); big batches take short
    ones, which bound the chunk buffers' memory.
    """
    return max(CHUNK, min(CHUNK_MAX, CHUNK_ROWS // max(B, 1)))


@dataclass(frozen=True, eq=False)
class Loop:
    """Everything one slice of rows needs to run (validated by the front ends).

    Attributes:
        plant: Dynamics of the B plants.
        controller: the controller, bound to the controller's model of each row.
        noise: NoiseStreams of the B plants, or None.
        sensor: SensorState of the B rows, or None (the controller measures q + noise,
            v + noise).
        q0, v0: initial states (B, n), rad and rad/s.
        t: step grid (N + 1,), s.
        Qd, Vd, Ad: reference on the sampling grid (the step grid, or for RK4 the half-step
            grid of 2N + 1 points), (G, n).
        D: disturbance on the sampling grid, (G, n) shared or (G, B, n) per plant, N m.
        N, dt, hold: steps, step (s), control period in steps.
        rk4, continuous: integrator and control mode.
        limit: divergence limit on |q| (rad) and |v| (rad/s).
        on_divergence: "raise" or "flag".
        log_idx: step indices logged (sorted); empty for metrics only.
        signals: logged signal names (subset of SIGNALS).
        band, transient: metric settings (rad per joint, s).
        engine: the deprecated ``engine=`` as given (one loop runs every run).
        chunk: steps per chunk (0: :func:`chunk_steps` of the rows); forked workers share
            one, so their chunk boundaries, and the step where a stop ends them, agree.

    """

    plant: Dynamics
    controller: Controller
    noise: NoiseStreams | None
    q0: np.ndarray
    v0: np.ndarray
    t: np.ndarray
    Qd: np.ndarray
    Vd: np.ndarray
    Ad: np.ndarray
    D: np.ndarray
    N: int
    dt: float
    hold: int
    rk4: bool
    continuous: bool
    limit: float
    on_divergence: str
    log_idx: np.ndarray
    signals: tuple[str, ...]
    band: np.ndarray
    transient: float
    sensor: SensorState | None = None
    engine: str = "auto"
    chunk: int = 0

    @property
    def n_rows(self) -> int:
        """B."""
        return int(self.q0.shape[0])

    def rows(self, lo: int, hi: int) -> Loop:
        """Return the loop of rows lo..hi-1 (plants, controller rows, noise, sensor, states)."""
        return replace(
            self,
            plant=self.plant.rows(lo, hi),
            controller=self.controller.rows(lo, hi),
            noise=None if self.noise is None else self.noise.rows(lo, hi),
            sensor=None if self.sensor is None else self.sensor.rows(lo, hi),
            q0=self.q0[lo:hi],
            v0=self.v0[lo:hi],
            D=self.D if self.D.ndim == 2 else self.D[:, lo:hi],
        )


def run_loop(
    loop: Loop, logs: dict[str, np.ndarray], tick: Any, stop: Any, *, catch_interrupt: bool
) -> dict[str, Any]:
    """Run ``loop``, writing the logged rows into ``logs`` (name -> (T_log, B, n) views).

    ``tick(k)`` is called after each chunk with the last step done; ``stop[0]`` set to 1 by
    another party (Ctrl-C in the parent, a worker that found a divergence) ends the run at the
    next chunk boundary. Returns metrics (B, n) per name, divergence flags and times, the
    number of rows computed, and whether the run was interrupted.
    """
    B = loop.n_rows
    n = int(loop.q0.shape[1])
    sensor = None if loop.sensor is None else loop.sensor.rows(0, B)  # a fresh state
    t, Qd = loop.t, loop.Qd
    lim = loop.limit
    stride = 2 if loop.rk4 else 1
    log_idx = loop.log_idx
    C = _chunk(loop)
    direct = _direct_logs(logs, log_idx, (loop.N + 1, B, n))
    # the chunk's rows: a view of the log where it is written in place, else a buffer
    buf = {s: logs[s][: C + 1] if s in direct else np.empty((C + 1, B, n)) for s in SIGNALS}
    copied = {name: arr for name, arr in logs.items() if name not in direct}  # at each flush
    acc = MetricsAccumulator(B, n, loop.band, loop.transient, float(t[0]))
    diverged = np.zeros(B, bool)
    t_div = np.full(B, np.inf)
    st = {"written": 0, "chunk_start": 0}
    divergence = None
    interrupted = False

    def flush(k_last: int) -> None:
        """Count steps chunk_start..k_last once: log copy and metrics commit as one transaction.

        The metrics of the chunk are computed aside (``acc.prepare``), the log rows copied
        (idempotent: a repeat writes the same values), then ``acc.commit`` applies the chunk
        and its mark in one dict update. An interrupt anywhere before the commit leaves the
        chunk uncounted, and the final flush counts it; after it, the chunk is done.
        """
        s0 = st["chunk_start"]
        rows = k_last - s0 + 1
        if k_last <= acc.mark or rows < 1:
            return
        first = acc.mark < 0
        E = Qd[stride * s0 : stride * k_last + 1 : stride, None, :] - buf["q"][:rows]
        pending = acc.prepare(t[s0 : k_last + 1], E, buf["tau"][:rows], first, mark=k_last)
        if copied:
            _copy_logs(copied, buf, log_idx, s0 if first else s0 + 1, s0, k_last)
        acc.commit(pending)
        tick(k_last)

    def diverge(qn: np.ndarray, vn: np.ndarray, k: int) -> bool:
        """Record the plants that left the limit at step k + 1; True: stop the run (raise)."""
        nonlocal divergence
        bad = ~((np.abs(qn) < lim).all(axis=1) & (np.abs(vn) < lim).all(axis=1))
        new = bad & ~diverged
        if loop.on_divergence == "raise" and new.any():
            b = int(np.flatnonzero(new)[0])
            x = np.concatenate([qn[b], vn[b]])
            j = int(np.flatnonzero(~(np.abs(x) < lim))[0])
            divergence = {
                "plant": b,
                "time": float(t[k + 1]),
                "joint": j % n,
                "which": "position" if j < n else "velocity",
                "q": float(qn[b, j % n]),
                "v": float(vn[b, j % n]),
            }
            stop[0] = 1  # tell the other workers
            return True
        diverged[:] |= bad
        t_div[new] = t[k + 1]
        return False

    law, ctrl_dyn, plant_dyn, slots = _stages(loop)
    try:
        interrupted = _drive(loop, law, ctrl_dyn, plant_dyn, slots, sensor, buf, logs, direct,
                             flush, diverge, diverged, st, stop)  # fmt: skip
    except KeyboardInterrupt:
        if not catch_interrupt:
            raise
        interrupted = True
    finally:
        for s in slots:
            stages.release(s)
    if st["written"] >= 1:
        flush(st["written"] - 1)
    if st["written"] >= 2:
        metrics = acc.finish()
    else:
        metrics = {key: np.full((B, n), np.nan) for key in METRIC_NAMES}
    return {
        "metrics": metrics,
        "diverged": diverged,
        "t_div": t_div,
        "written": st["written"],
        "interrupted": interrupted,
        "divergence": divergence,
        "dynamics": {
            **loop.plant.describe(),
            "engine": "compiled",
            "law": "compiled" if law.law is not stages.python_law else "python callback",
            "plant_dynamics": plant_dyn.reason or "generated",
            "controller_dynamics": (
                "in the Python law"
                if law.law is stages.python_law
                else ctrl_dyn.reason or "generated"
            ),
        },
    }


def _stop_here(stop: Any, k: int) -> bool:
    """Tell whether a run asked to stop ends at chunk boundary k.

    A plain flag array stops at once; a forked worker's flag (``sim/pool.py``) has ``agree(k)``,
    which returns True only at the step all workers agreed on, so every row of a partial
    result ends at the same step.
    """
    agree = getattr(stop, "agree", None)
    return True if agree is None else bool(agree(k))


def _chunk(loop: Loop) -> int:
    """Return the steps per chunk of ``loop``: its own, else :func:`chunk_steps`; at most N."""
    return max(1, min(loop.chunk or chunk_steps(loop.n_rows), loop.N))


def _direct_logs(
    logs: dict[str, np.ndarray], log_idx: np.ndarray, shape: tuple[int, int, int]
) -> frozenset[str]:
    """Return the logged signals the kernel writes in place: every step logged, float64, C order.

    ``shape``: (N + 1, B, n) of the run. Their chunk rows are views of the log (chunk rows
    0..C = steps s0..s0 + C), so the log needs no copy; a strided (a worker's rows),
    decimated or float32 log goes through a chunk buffer.
    """
    if log_idx.size != shape[0]:
        return frozenset()
    return frozenset(
        name
        for name, arr in logs.items()
        if arr.shape == shape
        and arr.dtype == np.float64
        and arr.flags.c_contiguous
        and arr.flags.writeable
    )


def _copy_logs(
    logs: dict[str, np.ndarray], buf: dict[str, np.ndarray], log_idx: np.ndarray, lo: int,
    s0: int, k_last: int,
) -> None:  # fmt: skip
    """Copy the logged steps lo..k_last of the chunk buffer (row 0 = step s0) into the logs.

    ``log_idx`` is an arithmetic progression: the rows to copy are one slice.
    """
    d0 = int(np.searchsorted(log_idx, lo, "left"))
    d1 = int(np.searchsorted(log_idx, k_last, "right"))
    if d1 > d0:
        a0 = int(log_idx[d0]) - s0
        a1 = int(log_idx[d1 - 1]) - s0 + 1
        step = int(log_idx[d0 + 1] - log_idx[d0]) if d1 - d0 > 1 else 1
        for name, arr in logs.items():
            arr[d0:d1] = buf[name][a0:a1:step]


def _stages(
    loop: Loop,
) -> tuple[stages.LawStage, stages.DynamicsStage, stages.DynamicsStage, list[int]]:
    """Build the stages of a run: law, controller's model, plants; and the slots to release.

    The law is the controller's ``law_stage``, or its Python ``command`` as a callback stage.
    """
    ctrl = loop.controller
    law = ctrl.law_stage(loop.n_rows)
    slots: list[int] = []
    if law is None:
        slot = stages.register(ctrl)
        slots.append(slot)
        law = stages.LawStage(stages.python_law, I=np.array([slot]))
        ctrl_dyn = stages.DynamicsStage.unused()
    else:
        ctrl_dyn = stages.DynamicsStage.of(ctrl.model)
    plant_dyn = stages.DynamicsStage.of(loop.plant)
    return law, ctrl_dyn, plant_dyn, slots + ctrl_dyn.slots + plant_dyn.slots


def _drive(
    loop: Loop,
    law: stages.LawStage,
    ctrl_dyn: stages.DynamicsStage,
    plant_dyn: stages.DynamicsStage,
    slots: list[int],
    sensor: Any,
    buf: dict[str, np.ndarray],
    logs: dict[str, np.ndarray],
    direct: frozenset[str],
    flush: Any,
    diverge: Any,
    diverged: np.ndarray,
    st: dict[str, int],
    stop: Any,
) -> bool:
    """Run the whole loop in chunks of the kernel (:func:`~.kernel.advance`); return interrupted.

    The chunk boundaries, the log and metrics flush, the divergence decisions and the stop
    flag are handled here; the steps in between are one kernel call. ``sensor`` (a fresh
    SensorState, or None): its settings go to the kernel, its state (previous position,
    filter, pending torque and gains, the first-update flag) lives in arrays kept here, so
    that it crosses the chunk boundaries.
    """
    B, n = loop.q0.shape
    N, C, hold = loop.N, _chunk(loop), loop.hold
    D = np.require(loop.D if loop.D.ndim == 3 else loop.D[:, None, :], float, ["C", "W"])
    noise = loop.noise
    block = C // hold + 1  # control updates drawn at a time
    cfg = kernel.Settings(N, C, hold, float(loop.dt), float(loop.limit), bool(loop.rk4),
                          bool(loop.continuous), bool(D.any()), noise is not None)  # fmt: skip

    def c(x: Any, dtype: Any = np.float64) -> np.ndarray:
        """Contiguous and writable: one numba signature of the kernel for every run."""
        return np.require(x, dtype=dtype, requirements=["C", "W"])

    grid = kernel.Grid(c(loop.t, dtype=float), c(loop.Qd, dtype=float), c(loop.Vd, dtype=float),
                       c(loop.Ad, dtype=float), D)  # fmt: skip
    lim = np.full(n, np.inf) if law.tau_limit is None else np.asarray(law.tau_limit, float)
    law_fn, gains_fn = law.functions()
    q, v = loop.q0.copy(), loop.v0.copy()
    state = kernel.State(q, v, np.empty((B, n)), np.zeros((B, n)), np.zeros((3, B, n)),
                         np.empty((B, n)), np.empty((B, n)), diverged)  # fmt: skip
    qn, vn = state.qn, state.vn
    scratch = kernel.Scratch.of(state.g)
    p = stages._param
    params = (p(law.F), p(law.I, np.int64), ctrl_dyn.dyn, p(law.gains_F), p(law.gains_I, np.int64))
    calls = kernel.stage_calls(*params, c(lim), scratch)  # params, scratch outlive the run
    log = kernel.Log(*(buf[s] for s in SIGNALS))
    sens = np.zeros((7, B, n))  # q_m previous, filter, pending tau, Kp, Kv, applied Kp, Kv
    if sensor is None:
        sensor_args = kernel.SensorArgs(False, -1.0, False, -1.0, 1.0, False, sens[0], sens)
    else:
        sensor_args = kernel.SensorArgs(
            True,
            -1.0 if sensor.r is None else float(sensor.r),
            bool(sensor.difference),
            -1.0 if sensor.alpha is None else float(sensor.alpha),
            float(sensor.period),
            bool(sensor.delay),
            c(sensor.v0, dtype=np.float64),
            sens,
        )
    Nq, Nv = np.zeros((1, B, n)), np.zeros((1, B, n))
    counters = np.zeros(6, np.int64)  # k, row, noise cursor, Euler first, any frozen, sensor 1st
    counters[5] = 1
    counters[2] = 1 if noise is not None else 0  # noise: start by drawing
    while True:
        code = kernel.advance(counters, cfg, grid, (Nq, Nv), law_fn, gains_fn, calls,
                              plant_dyn.dyn, state, log, sensor_args, scratch)  # fmt: skip
        k, row = int(counters[0]), int(counters[1])
        if code == kernel.CHUNK_END:
            st["written"] = k + 1
            flush(k)
            for name, arr in buf.items():
                if name in direct:  # the next chunk's rows: the log from step k on
                    buf[name] = logs[name][k : k + C + 1]
                else:
                    arr[0] = arr[row]
            log = kernel.Log(*(buf[s] for s in SIGNALS))
            st["chunk_start"] = k
            counters[1] = 0
            if k == N:
                return False
            if stop[0] and _stop_here(stop, k):
                return True
        elif code == kernel.NEED_NOISE:
            st["written"] = k
            assert noise is not None  # the kernel draws only with noise
            m = min(block, (N - k) // hold + 1)  # no more than the run's updates left
            if hasattr(noise, "take"):  # NoiseStreams: the block in a few generator calls
                Nq, Nv = noise.take(m, out=(Nq, Nv))  # the kernel is done with the last block
            else:  # a NoiseSource's streams with next() only
                draws = [noise.next() for _ in range(m)]
                Nq = c(np.stack([d[0] for d in draws]))
                Nv = c(np.stack([d[1] for d in draws]))
            counters[2] = 0
        elif code == kernel.NOT_FINITE_OR_LIMIT:
            st["written"] = k + 1
            if diverge(qn, vn, k):
                return False
            qn[diverged] = q[diverged]  # frozen plants keep their last good position, at rest
            vn[diverged] = 0.0
            q[:] = qn
            v[:] = vn
            counters[0], counters[1], counters[3], counters[4] = k + 1, row + 1, 0, 1
        elif code == kernel.STAGE_RAISED:
            st["written"] = k + int(counters[3])  # an RK4 stage: row k is written
            exc = stages.raised(slots)
            if exc is None:  # pragma: no cover - a stage reports RAISED only after raising
                raise RuntimeError(f"a Python stage failed at step {k} without an exception")
            raise exc
        else:
            from ..errors import InputError

            raise InputError(
                f"the controller's law got a non-finite error at step {k} (t = {loop.t[k]} s); "
                "check the reference and the initial state"
            )
