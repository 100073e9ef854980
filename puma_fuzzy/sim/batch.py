"""Batch front end of the simulation core: B plants with their own parameters, one controller.

:func:`simulate_batch` validates the settings, samples the reference, disturbances and noise,
binds the controller to the controller's model of each row, and runs
:func:`~puma_fuzzy.sim.core.run_loop` in this process or split between forked workers
(:mod:`~puma_fuzzy.sim.pool`). Plant b of a batch equals :func:`~puma_fuzzy.simulate` of
plant b (bit for bit with ``convention="local"``, to rounding with the faster default).
"""

from __future__ import annotations

import math
import time as _time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .._validation import (
    finite_array,
    positive_number,
    positive_time,
    state_array,
    whole_number,
    whole_steps,
)
from ..contracts import Controller, check_rows
from ..errors import ConfigurationError, DivergenceError, InputError, WorkersLost
from ..model.batch_dynamics import default_threads
from ..model.dynamics import RobotDynamics
from ..results.batch_result import METRIC_NAMES, SIGNALS, BatchInterrupted, BatchResult
from ..results.metrics import DEFAULT_BAND, check_metric_settings, default_transient
from .core import Loop, chunk_steps, run_loop
from .disturbances import MeasurementNoise, NoiseStreams, sample_disturbance
from .measurement import Sensor
from .pool import can_fork, run_forked, shared_empty
from .trajectory import as_trajectory, sample_trajectory

ENGINES = ("auto", "python", "compiled")  # deprecated: one loop runs every simulation

__all__ = ["CONTROL_MODES", "DEFAULT_MAX_LOG_BYTES", "INTEGRATORS", "simulate_batch"]

INTEGRATORS = ("euler", "rk4")
CONTROL_MODES = ("continuous", "zoh")
DEFAULT_MAX_LOG_BYTES = 1.0e9  # bytes: log budget before a run is refused (well inside 2 GB)
# s per plant-step in one process, measured for batches of 64-1536 rows (fuzzy CTC, ZOH,
# saturation): 2.6-3.8 us; two workers pay off from about 0.6 s of such work
_COST_PER_PLANT_STEP = 3e-6
_COST_PER_STEP = 12e-6  # s, the same for one plant (Python call overhead dominates)
_PROGRESS_SECONDS = 2.0  # show a progress bar when a run is expected to take longer
#: Bytes per plant and joint a run holds besides its log and chunk buffers: the plant's
#: Robot (its pin.Model; the pin.Data is made only when used), its share of the stacked
#: Pinocchio models and workspaces (groups of 20 arms), the controller's and the metrics'
#: per-row arrays. Measured: 63 kB per Puma plant between 1,000 and 3,000 plants (fuzzy CTC,
#: peak RSS), of which 14.5 kB are chunk buffers (counted exactly): 16 kB per joint.
WORK_BYTES_PER_PLANT_JOINT = 16_000


def per_plant(name: str, value: Any, B: int, n: int, *, positive: bool = False) -> np.ndarray:
    """Scalar, (n,), (B,) or (B, n) -> (B, n) float64."""
    arr = finite_array(name, value)
    if arr.ndim == 1 and B == n and B > 1:
        raise InputError(
            f"{name} has shape ({n},), which reads both as one value per joint and one per plant "
            f"(B = n = {n}); pass shape ({B}, {n}): np.tile(x, ({B}, 1)) per joint, or "
            "np.repeat(x[:, None], n, axis=1) per plant"
        )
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


def initial_state(name: str, value: Any, B: int, n: int) -> np.ndarray:
    """None (zeros), (n,) for every plant or (B, n) -> (B, n) float64."""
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


def _lost_rows(
    outcomes: list[Any], bounds: np.ndarray, logs: dict[str, np.ndarray], n: int
) -> list[dict[str, Any]]:
    """Outcomes with the rows of the dead workers as NaN (their logs too), nothing diverged."""
    alive = [o for o in outcomes if o is not None]
    steps = min(o["written"] for o in alive)
    out = []
    for w, o in enumerate(outcomes):
        if o is not None:
            out.append(o)
            continue
        rows = int(bounds[w + 1] - bounds[w])
        for arr in logs.values():
            arr[:, int(bounds[w]) : int(bounds[w + 1])] = np.nan
        out.append(
            {
                "metrics": {k: np.full((rows, n), np.nan) for k in METRIC_NAMES},
                "diverged": np.zeros(rows, bool),
                "t_div": np.full(rows, np.inf),
                "written": steps,
                "interrupted": True,
                "divergence": None,
                "dynamics": alive[0]["dynamics"],
            }
        )
    return out


def work_bytes(B: int, n: int) -> int:
    """Bytes a run of B plants of n joints holds besides its log and reference samples.

    :data:`WORK_BYTES_PER_PLANT_JOINT` per plant and joint, plus the six chunk buffers
    (``chunk_steps(B) + 1`` steps) and the metrics accumulator with its pending copy.
    """
    from .core import chunk_steps

    buffers = 6 * (chunk_steps(B) + 1) * n * 8
    metrics = 2 * 14 * n * 8
    return int(B * (n * WORK_BYTES_PER_PLANT_JOINT + buffers + metrics))


def available_memory() -> int | None:
    """Bytes of memory the kernel says are available (Linux MemAvailable), else None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _check_memory(
    N: int,
    B: int,
    n: int,
    integrator: str,
    log_every: int,
    signals: tuple[str, ...],
    log_dtype: np.dtype,
    disturbance: Any,
    budget: float,
) -> None:
    """Refuse, before anything is allocated, a run whose arrays would exceed ``budget`` bytes.

    Counted: the log (logged signals x samples x B x n), and the samples of the reference
    and of the disturbances on the step (or RK4 half-step) grid, against ``budget``; with
    every per-plant array (:func:`work_bytes`), against the memory available.
    """
    try:
        budget = float(budget)
    except (TypeError, ValueError):
        budget = math.nan
    if not budget > 0:
        raise ConfigurationError(f"max_log_bytes must be a number of bytes > 0; got {budget!r}")
    T_log = (N // log_every + 1) if log_every else 0
    log = T_log * B * n * log_dtype.itemsize * (len(signals) if log_every else 0)
    G = 2 * N + 1 if integrator == "rk4" else N + 1
    per_plant = disturbance is not None and isinstance(disturbance, Sequence)
    grid = G * 8 * (1 + n * (3 + (B if per_plant else 1)))
    if log + grid <= budget:
        work = work_bytes(B, n)
        free = available_memory()
        if free is not None and log + grid + work > free:
            raise ConfigurationError(
                f"this run of {N:,} steps x B={B} plants x n={n} joints needs about "
                f"{(log + grid + work) / 1e9:.3g} GB ({log / 1e9:.3g} GB of log, "
                f"{grid / 1e9:.3g} GB of samples, {work / B / 1e3:.0f} kB per plant of models, "
                f"workspaces and chunk buffers), more than the {free / 1e9:.3g} GB of memory "
                "available; run fewer plants at a time (monte_carlo(..., executor=..., "
                "chunk_size=...) runs chunks one after another), or log less"
            )
    if log + grid > budget:
        raise ConfigurationError(
            f"this run of {N:,} steps x B={B} plants x n={n} joints needs "
            f"{(log + grid) / 1e9:.3g} GB ({log / 1e9:.3g} GB of log, {grid / 1e9:.3g} GB of "
            f"reference and disturbance samples), more than max_log_bytes={budget / 1e9:.3g} GB; "
            "shorten t_final, use a larger dt, log less (log_every, signals, "
            "log_dtype=np.float32, log_every=0 for metrics only), or raise max_log_bytes"
        )


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ConfigurationError(f"{name} must be one of {allowed}; got {value!r}")
    return value


def _limit(value: Any) -> float:
    return positive_number("divergence_limit", value, "a finite number", " (rad and rad/s)")


def _sensor_and_noise(
    sensor: Any, noise: Any, integrator: str, control: str
) -> tuple[Sensor | None, Any]:
    """Check the sensor against the loop; return (the sensor without its noise or None, noise).

    The sensor's noise becomes ``noise`` (one place for it); an ideal sensor becomes None,
    so that its run is the one without a sensor.
    """
    if sensor is None:
        return None, noise
    if not isinstance(sensor, Sensor):
        raise ConfigurationError(
            f"sensor must be a puma_fuzzy.Sensor(counts_per_rev=, velocity=, velocity_cutoff=, "
            f"noise=, delay=) or None; got {sensor!r}"
        )
    if sensor.noise is not None:
        if noise is not None:
            raise ConfigurationError(
                "measurement noise given twice, as noise= and as sensor.noise; give it in one "
                "place (Sensor(noise=...) alone is the same as noise=...)"
            )
        noise = sensor.noise
    if sensor.sampled and integrator == "rk4" and control == "continuous":
        raise ConfigurationError(
            f"{sensor!r} samples at a control period (difference velocity, filter or delay), "
            "but RK4 with control='continuous' has none; use control='zoh' with control_dt "
            "(e.g. 1e-3 for 1 kHz), or integrator='euler' (period dt)"
        )
    ideal = sensor.counts_per_rev is None and not sensor.sampled
    return (None if ideal else replace(sensor, noise=None)), noise


def simulate_batch(
    plants: Sequence[Any],
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    *,
    integrator: str = "euler",
    control: str = "continuous",
    control_dt: float | None = None,
    q0: Any = None,
    v0: Any = None,
    disturbance: Any = None,
    noise: Any = None,
    sensor: Sensor | None = None,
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
    transient: float | None = None,
    divergence_limit: float = 1e4,
    on_divergence: str = "raise",
    on_interrupt: str = "raise",
    progress: bool | None = None,
    threads: int | None = None,
    method: str = "auto",
    group_size: int = 20,
    convention: str = "world",
    workers: int | None = None,
    engine: str = "auto",
    meta: dict[str, Any] | None = None,
) -> BatchResult:
    """Simulate B plants, each with its own parameters, under ``controller``, in lock step.

    The one simulation core (:mod:`~puma_fuzzy.sim.core`); :func:`~puma_fuzzy.simulate` is
    B = 1 of it.

    Args:
        plants: B :class:`~puma_fuzzy.model.robot.Robot` objects of the same arm (e.g. from
            ``nominal.perturbed(...)``); each brings its inertias and friction.
        controller: any :class:`~puma_fuzzy.contracts.Controller` (CTC with fixed gains or a
            scheduler, PD + gravity, or a user's own subclass), possibly with per-row
            parameters (one row per plant).
        trajectory: reference ``trajectory(t) -> (q_d, v_d, a_d)`` shared by all plants.
        t_final: duration (s), a multiple of dt.
        dt: integrator step (s).
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        control: ``"continuous"`` (every step) or ``"zoh"`` (held for ``control_dt``).
        control_dt: control period (s) for ``"zoh"``, a multiple of dt (default dt).
        q0: initial positions (rad), (n,) for all or (B, n); default 0.
        v0: initial velocities (rad/s), (n,) for all or (B, n); default 0.
        disturbance: one disturbance ``d(t) -> (n,)`` N m for all plants, or a sequence of B.
        noise: one :class:`~puma_fuzzy.sim.disturbances.MeasurementNoise` (plant i gets its
            own stream, ``noise.for_plant(i)``) or a sequence of B (plant i uses
            ``noise[i]``'s own stream, as :func:`~puma_fuzzy.simulate` would).
        sensor: :class:`~puma_fuzzy.sim.measurement.Sensor` shared by the plants (encoder
            counts, velocity by difference or sensor, filter, one-period delay); its noise
            acts as ``noise=`` (give the noise in one place). Difference velocity, filter
            and delay run at the control period (``control_dt``, or dt for Euler with
            continuous control).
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
        transient: start (s) of the "after the transient" window of the metrics; default
            1 s, or half the run when it is shorter.
        divergence_limit: |q| (rad) or |v| (rad/s) beyond this is divergence.
        on_divergence: ``"raise"`` (DivergenceError with the partial result) or ``"flag"``
            (freeze that plant, mark it in ``diverged``; its metrics become NaN).
        on_interrupt: ``"raise"`` (:class:`BatchInterrupted`, a KeyboardInterrupt, carrying
            ``.result``) or ``"return"`` (return the partial result, ``interrupted=True``).
        progress: tqdm bar (None: when the run is expected to take more than 2 s).
        threads: OpenMP threads per worker (default 1: many short OpenMP regions per step
            stall when another process holds a core, so parallelism comes from ``workers``).
        method: see :class:`~puma_fuzzy.model.batch_dynamics.BatchDynamics` (default "auto").
        group_size: arms per stacked Pinocchio model (default 20: fewer Python calls per
            step; a pin.Data of 20 arms takes about 7 MB).
        convention: ABA convention of the plants, "world" (faster) or "local" (bitwise equal
            to ``simulate``; "world" agrees to rounding, about 1e-15 relative).
        workers: processes sharing the plants (fork; Linux). None: the cores available when
            the run is big enough (B >= 64 and more than about 1 s of work), else 1.
        engine: ``"auto"`` (the compiled step, :mod:`~puma_fuzzy.sim.compiled_step`, where it
            applies: Euler or RK4, any sensor, a built-in controller, the native
            library built; else the Python loop), ``"python"`` (always the Python loop) or
            ``"compiled"`` (refused with the reason where it does not apply). Same numbers
            to rounding; ``result.meta["engine"]`` says which ran.
        meta: extra metadata stored in the result.

    Returns:
        :class:`BatchResult`.

    Raises:
        InputError: q0/v0/gains/disturbances whose shapes do not match B plants and n joints.
        ConfigurationError: bad times, modes, signals, memory budget, mismatched joints, a
            sensor with a state under RK4 continuous control, or noise given twice.
        ModelError: plants of different structure.
        DivergenceError: a plant diverged (``on_divergence="raise"``); ``.result`` is the
            partial :class:`BatchResult`; the message names the plant.
        BatchInterrupted: Ctrl-C (``on_interrupt="raise"``).
        WorkersLost: a forked worker died (SIGKILL, out of memory); the others stop at an
            agreed step and ``.partial`` is the BatchResult up to it, the lost plants NaN
            (``meta["lost_plants"]``).

    """
    # ---- plants, times, modes --------------------------------------------------------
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
    integrator = _choice("integrator", integrator, INTEGRATORS)
    control = _choice("control", control, CONTROL_MODES)
    if control == "zoh":
        cdt = dt if control_dt is None else positive_time("control_dt", control_dt)
        hold = whole_steps("control_dt", cdt, dt, "dt")
    else:
        if control_dt is not None:
            raise ConfigurationError(
                "control_dt applies to control='zoh' only; pass control='zoh' to hold the torque"
            )
        cdt, hold = dt, 1
    sensor, noise = _sensor_and_noise(sensor, noise, integrator, control)
    convention = _choice("convention", convention, ("world", "local"))
    on_divergence = _choice("on_divergence", on_divergence, ("raise", "flag"))
    on_interrupt = _choice("on_interrupt", on_interrupt, ("raise", "return"))
    engine = _choice("engine", engine, ENGINES)
    lim = _limit(divergence_limit)
    log_every = whole_number("log_every", log_every, 0)
    signals = tuple(signals)
    unknown = [s for s in signals if s not in SIGNALS]
    if unknown:
        raise ConfigurationError(f"unknown signals {unknown}; choose from {SIGNALS}")
    log_dtype = np.dtype(log_dtype)
    if log_dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ConfigurationError(f"log_dtype must be float64 or float32; got {log_dtype}")
    _check_memory(N, B, n, integrator, log_every, signals, log_dtype, disturbance, max_log_bytes)
    t = np.arange(N + 1) * dt
    if transient is None:
        transient = default_transient(t)
    band_arr = check_metric_settings(band, transient, t, n)

    # ---- controller, its model, per-row parameters -----------------------------------
    if not isinstance(controller, Controller):
        raise ConfigurationError(
            f"controller must be a puma_fuzzy.Controller (subclass it and override "
            f"torque(self, t, q, v, q_d, v_d, a_d)); got {type(controller).__name__}"
        )
    trajectory = as_trajectory(trajectory, n_joints=n)
    n_ctrl, n_traj = int(controller.n_joints), int(trajectory.n_joints)
    if not (n == n_ctrl == n_traj):
        raise ConfigurationError(
            f"joint counts differ: plant has {n}, controller {n_ctrl}, trajectory {n_traj}; "
            "they must all be equal"
        )
    row_params = {
        name: per_plant(name, val, B, n, positive=True)
        for name, val in (("Kp", Kp), ("Kv", Kv), ("kp_scale", kp_scale), ("kv_scale", kv_scale))
        if val is not None
    }
    if row_params:
        controller = controller.with_rows(**row_params)
    check_rows("the controller", controller, B)
    options = dict(group_size=int(group_size), method=method)
    threads = 1 if threads is None else whole_number("threads", threads, 1)
    if isinstance(controller_model, str):
        if controller_model == "shared":
            ctrl_model = RobotDynamics.shared(controller.robot, threads=threads, **options)
        elif controller_model == "plant":
            ctrl_model = RobotDynamics.per_row(plants, threads=threads, **options)
        else:
            raise ConfigurationError(
                f"controller_model must be 'shared', 'plant' or a sequence of B Robots; got "
                f"{controller_model!r}"
            )
    else:
        robots = list(controller_model)
        if len(robots) != B:
            raise InputError(
                f"controller_model has {len(robots)} robots but there are B={B} plants; "
                "give one per plant, or 'shared'/'plant'"
            )
        for i, r in enumerate(robots):
            if int(r.nv) != n:
                raise ConfigurationError(f"controller model {i} has {r.nv} joints, plants have {n}")
        ctrl_model = RobotDynamics.per_row(robots, threads=threads, **options)
    bound = controller.bind(ctrl_model)
    plant_dyn = RobotDynamics.per_row(plants, threads=threads, convention=convention, **options)

    # ---- states, reference, disturbances, noise -------------------------------------
    q = initial_state("q0", q0, B, n)
    v = initial_state("v0", v0, B, n)
    for name, state in (("q0", q), ("v0", v)):
        beyond = ~(np.abs(state) < lim)
        if beyond.any():
            b, j = (int(i) for i in np.argwhere(beyond)[0])
            where = f"{name}[{b}, {j}]" if B > 1 else f"{name}[{j}]"
            raise ConfigurationError(
                f"{where} = {float(state[b, j])!r} is at or beyond divergence_limit={lim:g} "
                f"({'rad' if name == 'q0' else 'rad/s'}): the run would start diverged; "
                "give an initial state inside the limit, or raise divergence_limit"
            )
    rk4 = integrator == "rk4"
    t_grid = np.arange(2 * N + 1) * (dt / 2) if rk4 else t
    Qd, Vd, Ad = sample_trajectory(trajectory, t_grid)
    if disturbance is None or not isinstance(disturbance, Sequence):
        if disturbance is not None and getattr(disturbance, "n_joints", n) != n:
            raise ConfigurationError(
                f"disturbance has {disturbance.n_joints} joints but the plant has {n}"
            )
        D = sample_disturbance(disturbance, t_grid, n)  # (G, n), shared
    else:
        if len(disturbance) != B:
            raise InputError(
                f"disturbance has {len(disturbance)} entries but there are B={B} plants; give "
                "one disturbance for all or exactly one per plant"
            )
        D = np.empty((t_grid.size, B, n))
        for i, d in enumerate(disturbance):
            D[:, i] = sample_disturbance(d, t_grid, n)
    noise_streams = None
    if noise is not None:
        if isinstance(noise, MeasurementNoise):
            noise_streams = noise.streams(B, n)
        else:
            noises = list(noise)
            if len(noises) != B or not all(isinstance(x, MeasurementNoise) for x in noises):
                raise InputError(
                    f"noise must be one MeasurementNoise or a sequence of B={B} of them; got "
                    f"{noise!r}"
                )
            noise_streams = NoiseStreams(noises, n)
        if sensor is not None:
            for x in noise_streams.noises:
                sensor.check_noise(x)

    # ---- workers and log ---------------------------------------------------------------
    work = N * B * (4 if rk4 and control == "continuous" else 1)
    if workers is None:
        workers = default_threads() if (B >= 64 and work * _COST_PER_PLANT_STEP > 1.0) else 1
    workers = whole_number("workers", workers, 1)
    if workers > 1 and not can_fork():
        if not hasattr(__import__("os"), "fork"):
            raise ConfigurationError("workers > 1 needs os.fork (Linux/macOS); pass workers=1")
        workers = 1  # a daemonic process (pool or dask worker) may not fork: run here
    workers = min(workers, B)
    log_idx = np.arange(0, N + 1, log_every) if log_every else np.zeros(0, int)
    T_log = log_idx.size
    log_sig = signals if log_every else ()
    shared = workers > 1
    logs = {s: shared_empty((T_log, B, n), log_dtype, shared) for s in log_sig}
    progress_arr = shared_empty((workers,), np.int64, shared)
    progress_arr[:] = 0
    # [flag, agreed stop step, the step each worker reached] (sim/pool.py)
    stop = shared_empty((2 + workers if shared else 1,), np.int64, shared)
    stop[:] = -1
    stop[0] = 0
    bounds = np.linspace(0, B, workers + 1).round().astype(int)
    loop = Loop(
        plant=plant_dyn,
        controller=bound,
        noise=noise_streams,
        q0=q,
        v0=v,
        t=t,
        Qd=Qd,
        Vd=Vd,
        Ad=Ad,
        D=D,
        N=N,
        dt=dt,
        hold=hold,
        rk4=rk4,
        continuous=control == "continuous",
        limit=lim,
        on_divergence=on_divergence,
        log_idx=log_idx,
        signals=tuple(log_sig),
        band=band_arr,
        transient=float(transient),
        sensor=None if sensor is None else sensor.state(v, hold * dt),
        engine=engine,
        chunk=chunk_steps(int(np.diff(bounds).max())),  # one chunk length for every worker
    )
    joint_names = list(getattr(plants[0], "joint_names", [f"joint{j + 1}" for j in range(n)]))
    run_meta: dict[str, Any] = {
        "controller": str(getattr(controller, "name", type(controller).__name__)),
        "controller_type": type(controller).__name__,
        "controller_settings": controller.describe(),
        "controller_model": controller_model if isinstance(controller_model, str) else "per plant",
        "plant": str(getattr(plants[0], "name", "robot")),
        "integrator": integrator,
        "control": control,
        "dt": dt,
        "control_dt": cdt,
        "t_final": t_final,
        "n_plants": B,
        "joint_names": joint_names,
        "workers": workers,
        "threads": threads,
        "log_every": log_every,
        "log_dtype": str(log_dtype),
        "noise": None if noise is None else repr(noise),
        "sensor": None if sensor is None else sensor.describe(),
    }
    if meta:
        run_meta.update(meta)

    cost = _COST_PER_STEP * N if B == 1 else work * _COST_PER_PLANT_STEP / workers
    show = (cost > _PROGRESS_SECONDS) if progress is None else bool(progress)
    bar = None
    if show:
        from tqdm.auto import tqdm

        label = run_meta["controller"] if B == 1 else f"B={B}"
        bar = tqdm(total=N, desc=f"simulate {label}", unit="step", leave=False)

    t_start = _time.perf_counter()
    try:
        if workers == 1:

            def tick(k: int) -> None:
                if bar is not None:
                    bar.update(k - bar.n)

            here = run_loop(loop, logs, tick, stop, catch_interrupt=True)
            raw: list[dict[str, Any] | None] = [here]
            interrupted = bool(here["interrupted"])
        else:
            raw, interrupted = run_forked(loop, bounds, logs, progress_arr, stop, bar)
    finally:
        if bar is not None:
            bar.close()
    wall = _time.perf_counter() - t_start

    # ---- merge -------------------------------------------------------------------------
    lost = [w for w, o in enumerate(raw) if o is None]  # forked workers that died
    outcomes = _lost_rows(raw, bounds, logs, n) if lost else [o for o in raw if o is not None]
    interrupted = interrupted or bool(lost)
    written = min(o["written"] for o in outcomes)
    metrics = {k: np.concatenate([o["metrics"][k] for o in outcomes]) for k in METRIC_NAMES}
    diverged = np.concatenate([o["diverged"] for o in outcomes])
    t_div = np.concatenate([o["t_div"] for o in outcomes])
    for key in metrics:
        metrics[key][diverged] = np.nan
    m = int(np.searchsorted(log_idx, written)) if T_log else 0
    sel = log_idx[:m]
    stride = 2 if rk4 else 1
    run_meta.update(outcomes[0]["dynamics"], wall_time=wall)  # as the workers ran it
    run_meta["steps_per_worker"] = [max(o["written"] - 1, 0) for o in outcomes]
    result = BatchResult(
        t=t[sel],
        q_d=Qd[stride * sel],
        v_d=Vd[stride * sel],
        a_d=Ad[stride * sel],
        signals={s_: a[:m] for s_, a in logs.items()},  # shared maps kept: no copy
        tau_ext=D[stride * sel],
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
            where = f"plant {i} diverged" if B > 1 else "simulation diverged"
            j = info["joint"]
            value = info["q"] if info["which"] == "position" else info["v"]
            raise DivergenceError(
                f"{where} at t={info['time']:.6g} s: joint {j} ({joint_names[j]}) "
                f"{info['which']} is {value!r} (limit {lim:g}); reduce dt, lower the gains, "
                "check the plant and controller models"
                + (
                    ", or pass on_divergence='flag' to keep the other plants running"
                    if B > 1
                    else ""
                ),
                time=info["time"],
                joint=j,
                result=result,
            )
    if lost:
        plants_lost = [i for w in lost for i in range(int(bounds[w]), int(bounds[w + 1]))]
        result.meta["lost_plants"] = plants_lost
        error = WorkersLost(
            {w: None for w in range(workers) if w not in lost},
            workers,
            lost,
            message=(
                f"batch worker{'s' if len(lost) > 1 else ''} {', '.join(map(str, lost))} of "
                f"{workers} died (killed, or out of memory) at about t={result.t_end:.6g} s; "
                f"the other workers stopped there: .partial holds the run up to that time, "
                f"plants {plants_lost[0]}..{plants_lost[-1]} NaN (meta['lost_plants']); run "
                "with fewer workers= or fewer plants per run if memory is short"
            ),
        )
        error.partial = result
        raise error
    if interrupted:
        if on_interrupt == "return":
            warnings.warn(
                f"simulation interrupted at t={result.t_end:.6g} s; returning the partial "
                "result (interrupted=True)",
                RuntimeWarning,
                stacklevel=2,
            )
            return result
        raise BatchInterrupted(result)
    return result
