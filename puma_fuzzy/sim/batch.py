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
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .._validation import (
    finite_array,
    positive_number,
    positive_time,
    state_array,
    whole_number,
    whole_steps,
)
from ..contracts import Disturbance, Dynamics, check_rows
from ..control.base import Controller
from ..errors import ConfigurationError, DivergenceError, InputError, WorkersLost
from ..model.batch_dynamics import default_threads
from ..model.dynamics import RobotDynamics
from ..results.batch_result import METRIC_NAMES, SIGNALS, BatchInterrupted, BatchResult
from ..results.metrics import DEFAULT_BAND, check_metric_settings, default_transient
from .core import Loop, chunk_steps, run_loop
from .disturbances import MeasurementNoise, NoiseStreams, sample_disturbance
from .measurement import Sensor
from .pool import can_fork, run_forked, shared_empty
from .trajectory import Trajectory, as_trajectory, sample_trajectory

ENGINES = ("auto", "python", "compiled")  # deprecated: one loop (sim/kernel.py) runs every run

if TYPE_CHECKING:
    from ..model.robot import Robot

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

#: The measurement noise a run is given: one for all plants, one per plant, or none.
NoiseSpec = MeasurementNoise | Sequence[MeasurementNoise] | None
#: The disturbance a run is given: one for all plants, one per plant, or none.
DisturbanceSpec = Disturbance | Sequence[Disturbance] | None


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


#: A run that needs at most this many bytes is not checked against the memory available (it
#: would cost a read of /proc/meminfo, about 0.1 ms, on every single run).
SMALL_RUN_BYTES = 16 * 2**20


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
    disturbance: DisturbanceSpec,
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
        small = log + grid + work <= SMALL_RUN_BYTES  # no need to read /proc/meminfo
        free = None if small else available_memory()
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


def _engine(engine: str) -> str:
    """Check the deprecated ``engine=``; warn for a value other than "auto"."""
    engine = _choice("engine", engine, ENGINES)
    if engine != "auto":
        warnings.warn(
            f"engine={engine!r} is deprecated since 0.2.0 and removed in 0.3.0: one compiled "
            "loop runs every simulation (a Python torque() runs inside it as a callback); "
            "drop the argument",
            DeprecationWarning,
            stacklevel=4,
        )
    return engine


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ConfigurationError(f"{name} must be one of {allowed}; got {value!r}")
    return value


def _limit(value: Any) -> float:
    return positive_number("divergence_limit", value, "a finite number", " (rad and rad/s)")


def _sensor_and_noise(
    sensor: Any, noise: NoiseSpec, integrator: str, control: str
) -> tuple[Sensor | None, NoiseSpec]:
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
        controller: any :class:`~puma_fuzzy.control.base.Controller` (CTC with fixed gains or a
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
        engine: deprecated since 0.2.0 (removed in 0.3.0): one loop, the compiled kernel
            (:mod:`~puma_fuzzy.sim.kernel`), runs every simulation; a value other than
            ``"auto"`` warns and changes nothing. ``result.meta["law"]`` says whether the
            controller's law ran compiled or as a Python callback, ``meta["plant_dynamics"]``
            whether the plants' dynamics are generated (else why not).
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
    plants, n = _plants(plants)
    settings = _settings(
        len(plants),
        n,
        t_final,
        dt,
        integrator=integrator,
        control=control,
        control_dt=control_dt,
        sensor=sensor,
        noise=noise,
        convention=convention,
        on_divergence=on_divergence,
        on_interrupt=on_interrupt,
        engine=engine,
        divergence_limit=divergence_limit,
        log_every=log_every,
        signals=signals,
        log_dtype=log_dtype,
        max_log_bytes=max_log_bytes,
        disturbance=disturbance,
        band=band,
        transient=transient,
    )
    controller, reference = _checked_controller(controller, trajectory, n)
    rows = _bound_rows(
        controller,
        plants,
        settings,
        gains={"Kp": Kp, "Kv": Kv, "kp_scale": kp_scale, "kv_scale": kv_scale},
        controller_model=controller_model,
        threads=threads,
        method=method,
        group_size=group_size,
    )
    q, v = _initial_states(q0, v0, settings)
    inputs = _sampled_inputs(reference, disturbance, settings)
    noise_streams = _noise_streams(settings)
    buffers = _buffers(settings, _workers(workers, settings))
    loop = _loop(settings, rows, inputs, buffers, q, v, noise_streams)
    joint_names = list(getattr(plants[0], "joint_names", [f"joint{j + 1}" for j in range(n)]))
    run_meta = _run_meta(settings, rows, plants[0], controller_model, buffers.workers, joint_names)
    if meta:
        run_meta.update(meta)
    bar = _progress_bar(progress, settings, buffers.workers, run_meta["controller"])
    merged = _merge(_run(loop, buffers, bar), buffers, n)
    result = _result(settings, inputs, buffers, merged, run_meta)
    _raise_divergence(merged, buffers, settings, joint_names, result)
    _raise_lost(merged, buffers, result)
    if merged.interrupted and settings.on_interrupt == "raise":
        raise BatchInterrupted(result)
    if merged.interrupted:
        warnings.warn(
            f"simulation interrupted at t={result.t_end:.6g} s; returning the partial "
            "result (interrupted=True)",
            RuntimeWarning,
            stacklevel=2,
        )
    return result


# ---- the pieces of simulate_batch, in the order it calls them -----------------------------


@dataclass(frozen=True, eq=False)
class RunSettings:
    """The validated times, modes, sensor, logging and metric settings of a batch run.

    Attributes:
        B, n: plants and joints.
        dt, t_final, N: step (s), duration (s), steps.
        integrator, control: ``"euler"``/``"rk4"``, ``"continuous"``/``"zoh"``.
        control_dt, hold: control period (s) and in steps (dt and 1 for continuous control).
        sensor: the sensor without its noise, or None (ideal: the run without a sensor).
        noise: the measurement noise as given (one, a sequence of B, or None), sensor's
            included; :func:`_noise_streams` checks it.
        convention, on_divergence, on_interrupt, engine: the checked choices.
        limit: divergence limit on |q| (rad) and |v| (rad/s).
        log_every, signals, log_dtype: logging (0: metrics only; the names; float64/32).
        t: step grid (N + 1,), s.
        transient, band: metric settings (s; rad per joint).

    """

    B: int
    n: int
    dt: float
    t_final: float
    N: int
    integrator: str
    control: str
    control_dt: float
    hold: int
    sensor: Sensor | None
    noise: NoiseSpec
    convention: str
    on_divergence: str
    on_interrupt: str
    engine: str
    limit: float
    log_every: int
    signals: tuple[str, ...]
    log_dtype: np.dtype
    t: np.ndarray
    transient: float
    band: np.ndarray

    @property
    def rk4(self) -> bool:
        """RK4 (samples on the half-step grid) rather than Euler."""
        return self.integrator == "rk4"

    @property
    def stride(self) -> int:
        """Samples of the reference grid per step (2 for RK4's half steps)."""
        return 2 if self.rk4 else 1

    @property
    def plant_steps(self) -> int:
        """Plant-steps of work (RK4 with continuous control: four evaluations a step)."""
        return self.N * self.B * (4 if self.rk4 and self.control == "continuous" else 1)


def _plants(plants: Sequence[Any]) -> tuple[list[Robot], int]:
    """Return the plants as a list and their joint count; refuse none, or unequal joints."""
    robots: list[Robot] = list(plants)
    if not robots:
        raise ConfigurationError("plants is empty; give at least one Robot (B >= 1)")
    n = int(robots[0].nv)
    for i, p in enumerate(robots):
        if int(p.nv) != n:
            raise ConfigurationError(f"plant {i} has {p.nv} joints, plant 0 has {n}; use one arm")
    return robots, n


def _control_period(control: str, control_dt: float | None, dt: float) -> tuple[float, int]:
    """Return the control period (s) and its steps: ``control_dt`` held (ZOH), else dt."""
    if control == "zoh":
        cdt = dt if control_dt is None else positive_time("control_dt", control_dt)
        return cdt, whole_steps("control_dt", cdt, dt, "dt")
    if control_dt is not None:
        raise ConfigurationError(
            "control_dt applies to control='zoh' only; pass control='zoh' to hold the torque"
        )
    return dt, 1


def _log_choice(
    log_every: Any, signals: Sequence[str], log_dtype: Any
) -> tuple[int, tuple[str, ...], np.dtype]:
    """Return the checked (log_every, signals, log_dtype)."""
    every = whole_number("log_every", log_every, 0)
    names = tuple(signals)
    unknown = [s for s in names if s not in SIGNALS]
    if unknown:
        raise ConfigurationError(f"unknown signals {unknown}; choose from {SIGNALS}")
    dtype = np.dtype(log_dtype)
    if dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ConfigurationError(f"log_dtype must be float64 or float32; got {dtype}")
    return every, names, dtype


def _settings(
    B: int,
    n: int,
    t_final: float,
    dt: float,
    *,
    integrator: str,
    control: str,
    control_dt: float | None,
    sensor: Sensor | None,
    noise: NoiseSpec,
    convention: str,
    on_divergence: str,
    on_interrupt: str,
    engine: str,
    divergence_limit: float,
    log_every: int,
    signals: Sequence[str],
    log_dtype: Any,
    max_log_bytes: float,
    disturbance: DisturbanceSpec,
    band: Any,
    transient: float | None,
) -> RunSettings:
    """Check the times, modes, sensor and logging, and the memory they need (in this order)."""
    dt = positive_time("dt", dt)
    t_final = positive_time("t_final", t_final)
    N = whole_steps("t_final", t_final, dt, "dt")
    integrator = _choice("integrator", integrator, INTEGRATORS)
    control = _choice("control", control, CONTROL_MODES)
    cdt, hold = _control_period(control, control_dt, dt)
    sensor, noise = _sensor_and_noise(sensor, noise, integrator, control)
    convention = _choice("convention", convention, ("world", "local"))
    on_divergence = _choice("on_divergence", on_divergence, ("raise", "flag"))
    on_interrupt = _choice("on_interrupt", on_interrupt, ("raise", "return"))
    engine = _engine(engine)
    limit = _limit(divergence_limit)
    every, names, dtype = _log_choice(log_every, signals, log_dtype)
    _check_memory(N, B, n, integrator, every, names, dtype, disturbance, max_log_bytes)
    t = np.arange(N + 1) * dt
    if transient is None:
        transient = default_transient(t)
    band_arr = check_metric_settings(band, transient, t, n)
    return RunSettings(
        B=B,
        n=n,
        dt=dt,
        t_final=t_final,
        N=N,
        integrator=integrator,
        control=control,
        control_dt=cdt,
        hold=hold,
        sensor=sensor,
        noise=noise,
        convention=convention,
        on_divergence=on_divergence,
        on_interrupt=on_interrupt,
        engine=engine,
        limit=limit,
        log_every=every,
        signals=names,
        log_dtype=dtype,
        t=t,
        transient=float(transient),
        band=band_arr,
    )


def _checked_controller(controller: Any, trajectory: Any, n: int) -> tuple[Controller, Trajectory]:
    """Return the controller and the reference as a Trajectory; refuse other joint counts."""
    if not isinstance(controller, Controller):
        raise ConfigurationError(
            f"controller must be a puma_fuzzy.Controller (subclass it and override "
            f"torque(self, t, q, v, q_d, v_d, a_d)); got {type(controller).__name__}"
        )
    reference = as_trajectory(trajectory, n_joints=n)
    n_ctrl, n_traj = int(controller.n_joints), int(reference.n_joints)
    if not (n == n_ctrl == n_traj):
        raise ConfigurationError(
            f"joint counts differ: plant has {n}, controller {n_ctrl}, trajectory {n_traj}; "
            "they must all be equal"
        )
    return controller, reference


@dataclass(frozen=True, eq=False)
class BoundRows:
    """The controller of the B rows and the plants it drives.

    Attributes:
        controller: the controller with its per-row parameters (named in the metadata).
        bound: the same, bound to the controller's model of each row (it runs).
        plant: the dynamics of the B plants.
        threads: OpenMP threads per worker.

    """

    controller: Controller
    bound: Controller
    plant: Dynamics
    threads: int


def _bound_rows(
    controller: Controller,
    plants: list[Robot],
    settings: RunSettings,
    *,
    gains: dict[str, Any],
    controller_model: str | Sequence[Robot],
    threads: int | None,
    method: str,
    group_size: int,
) -> BoundRows:
    """Give the controller its per-row gains, bind it to its model of each row, build the plants.

    ``gains``: Kp, Kv, kp_scale, kv_scale as given (None: the controller's own).
    """
    B, n = settings.B, settings.n
    row_params = {
        name: per_plant(name, val, B, n, positive=True)
        for name, val in gains.items()
        if val is not None
    }
    if row_params:
        controller = controller.with_rows(**row_params)
    check_rows("the controller", controller, B)
    options: dict[str, Any] = {"group_size": int(group_size), "method": method}
    threads = 1 if threads is None else whole_number("threads", threads, 1)
    model = _controller_model(controller_model, controller, plants, n, threads, options)
    plant = RobotDynamics.per_row(
        plants, threads=threads, convention=settings.convention, **options
    )
    return BoundRows(controller, controller.bind(model), plant, threads)


def _controller_model(
    controller_model: str | Sequence[Robot],
    controller: Controller,
    plants: list[Robot],
    n: int,
    threads: int,
    options: dict[str, Any],
) -> Dynamics:
    """Return the controller's model of each row: its own robot, each plant's, or the given."""
    if isinstance(controller_model, str):
        if controller_model == "shared":
            return RobotDynamics.shared(controller.robot, threads=threads, **options)
        if controller_model == "plant":
            return RobotDynamics.per_row(plants, threads=threads, **options)
        raise ConfigurationError(
            f"controller_model must be 'shared', 'plant' or a sequence of B Robots; got "
            f"{controller_model!r}"
        )
    robots = list(controller_model)
    if len(robots) != len(plants):
        raise InputError(
            f"controller_model has {len(robots)} robots but there are B={len(plants)} plants; "
            "give one per plant, or 'shared'/'plant'"
        )
    for i, r in enumerate(robots):
        if int(r.nv) != n:
            raise ConfigurationError(f"controller model {i} has {r.nv} joints, plants have {n}")
    return RobotDynamics.per_row(robots, threads=threads, **options)


def _initial_states(q0: Any, v0: Any, settings: RunSettings) -> tuple[np.ndarray, np.ndarray]:
    """Return q0, v0 as (B, n); refuse a state at or beyond the divergence limit."""
    B, n, lim = settings.B, settings.n, settings.limit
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
    return q, v


@dataclass(frozen=True, eq=False)
class SampledInputs:
    """The reference and the disturbances on the sampling grid (steps, or RK4 half steps).

    Attributes:
        Qd, Vd, Ad: reference (G, n): rad, rad/s, rad/s^2.
        D: disturbance torque, (G, n) shared or (G, B, n) per plant, N m.

    """

    Qd: np.ndarray
    Vd: np.ndarray
    Ad: np.ndarray
    D: np.ndarray


def _sampled_inputs(
    reference: Trajectory, disturbance: DisturbanceSpec, settings: RunSettings
) -> SampledInputs:
    """Sample the reference and the disturbances on the step (or RK4 half-step) grid."""
    N, dt = settings.N, settings.dt
    t_grid = np.arange(2 * N + 1) * (dt / 2) if settings.rk4 else settings.t
    Qd, Vd, Ad = sample_trajectory(reference, t_grid)
    return SampledInputs(Qd, Vd, Ad, _sampled_disturbance(disturbance, t_grid, settings))


def _sampled_disturbance(
    disturbance: DisturbanceSpec, t_grid: np.ndarray, settings: RunSettings
) -> np.ndarray:
    """Return one disturbance for all plants as (G, n), or one per plant as (G, B, n), N m."""
    B, n = settings.B, settings.n
    if disturbance is None or not isinstance(disturbance, Sequence):
        n_dist = n if disturbance is None else getattr(disturbance, "n_joints", n)
        if n_dist != n:
            raise ConfigurationError(f"disturbance has {n_dist} joints but the plant has {n}")
        return sample_disturbance(disturbance, t_grid, n)
    if len(disturbance) != B:
        raise InputError(
            f"disturbance has {len(disturbance)} entries but there are B={B} plants; give "
            "one disturbance for all or exactly one per plant"
        )
    D = np.empty((t_grid.size, B, n))
    for i, d in enumerate(disturbance):
        D[:, i] = sample_disturbance(d, t_grid, n)
    return D


def _noise_streams(settings: RunSettings) -> NoiseStreams | None:
    """Return the noise streams of the B plants (checked against the sensor), or None."""
    noise, B, n = settings.noise, settings.B, settings.n
    if noise is None:
        return None
    if isinstance(noise, MeasurementNoise):
        streams = noise.streams(B, n)
    else:
        noises = list(noise)
        if len(noises) != B or not all(isinstance(x, MeasurementNoise) for x in noises):
            raise InputError(
                f"noise must be one MeasurementNoise or a sequence of B={B} of them; got {noise!r}"
            )
        streams = NoiseStreams(noises, n)
    if settings.sensor is not None:
        for x in streams.noises:
            settings.sensor.check_noise(x)
    return streams


def _workers(workers: int | None, settings: RunSettings) -> int:
    """Return the worker processes: the cores for a big run (None), at most B, 1 without fork."""
    B = settings.B
    if workers is None:
        big = B >= 64 and settings.plant_steps * _COST_PER_PLANT_STEP > 1.0
        workers = default_threads() if big else 1
    workers = whole_number("workers", workers, 1)
    if workers > 1 and not can_fork():
        if not hasattr(__import__("os"), "fork"):
            raise ConfigurationError("workers > 1 needs os.fork (Linux/macOS); pass workers=1")
        workers = 1  # a daemonic process (pool or dask worker) may not fork: run here
    return min(workers, B)


@dataclass(frozen=True, eq=False)
class RunBuffers:
    """Where a run writes, in shared memory when workers fork.

    Attributes:
        log_idx: the logged step indices (empty: metrics only).
        logs: signal name -> (T_log, B, n) log.
        progress: the step each worker reached, (workers,).
        stop: [flag, agreed stop step, the step each worker reached] (:mod:`.pool`); [flag]
            for one process.
        bounds: the row slices of the workers, ``bounds[w]:bounds[w + 1]``.

    """

    log_idx: np.ndarray
    logs: dict[str, np.ndarray]
    progress: np.ndarray
    stop: np.ndarray
    bounds: np.ndarray

    @property
    def workers(self) -> int:
        """Worker processes (1: this process)."""
        return len(self.bounds) - 1


def _buffers(settings: RunSettings, workers: int) -> RunBuffers:
    """Allocate the log, the progress counters and the stop flags of ``workers`` processes."""
    N, B, n, every = settings.N, settings.B, settings.n, settings.log_every
    log_idx = np.arange(0, N + 1, every) if every else np.zeros(0, int)
    shared = workers > 1
    names = settings.signals if every else ()
    logs = {s: shared_empty((log_idx.size, B, n), settings.log_dtype, shared) for s in names}
    progress = shared_empty((workers,), np.int64, shared)
    progress[:] = 0
    stop = shared_empty((2 + workers if shared else 1,), np.int64, shared)
    stop[:] = -1
    stop[0] = 0
    bounds = np.linspace(0, B, workers + 1).round().astype(int)
    return RunBuffers(log_idx, logs, progress, stop, bounds)


def _loop(
    settings: RunSettings,
    rows: BoundRows,
    inputs: SampledInputs,
    buffers: RunBuffers,
    q: np.ndarray,
    v: np.ndarray,
    noise: NoiseStreams | None,
) -> Loop:
    """Return the :class:`~.core.Loop` of all B rows."""
    s = settings
    return Loop(
        plant=rows.plant,
        controller=rows.bound,
        noise=noise,
        q0=q,
        v0=v,
        t=s.t,
        Qd=inputs.Qd,
        Vd=inputs.Vd,
        Ad=inputs.Ad,
        D=inputs.D,
        N=s.N,
        dt=s.dt,
        hold=s.hold,
        rk4=s.rk4,
        continuous=s.control == "continuous",
        limit=s.limit,
        on_divergence=s.on_divergence,
        log_idx=buffers.log_idx,
        signals=s.signals if s.log_every else (),
        band=s.band,
        transient=s.transient,
        sensor=None if s.sensor is None else s.sensor.state(v, s.hold * s.dt),
        engine=s.engine,
        chunk=chunk_steps(int(np.diff(buffers.bounds).max())),  # one chunk length for all
    )


def _run_meta(
    settings: RunSettings,
    rows: BoundRows,
    plant: Robot,
    controller_model: str | Sequence[Robot],
    workers: int,
    joint_names: list[str],
) -> dict[str, Any]:
    """Return the metadata of the run (before it runs)."""
    s, controller = settings, rows.controller
    return {
        "controller": str(getattr(controller, "name", type(controller).__name__)),
        "controller_type": type(controller).__name__,
        "controller_settings": controller.describe(),
        "controller_model": controller_model if isinstance(controller_model, str) else "per plant",
        "plant": str(getattr(plant, "name", "robot")),
        "integrator": s.integrator,
        "control": s.control,
        "dt": s.dt,
        "control_dt": s.control_dt,
        "t_final": s.t_final,
        "n_plants": s.B,
        "joint_names": joint_names,
        "workers": workers,
        "threads": rows.threads,
        "log_every": s.log_every,
        "log_dtype": str(s.log_dtype),
        "noise": None if s.noise is None else repr(s.noise),
        "sensor": None if s.sensor is None else s.sensor.describe(),
    }


class ProgressBar(Protocol):
    """The part of a tqdm bar a run uses."""

    n: int

    def update(self, n: int) -> Any:
        """Advance by ``n`` steps."""
        ...

    def close(self) -> None:
        """Remove the bar."""
        ...


def _progress_bar(
    progress: bool | None, settings: RunSettings, workers: int, name: str
) -> ProgressBar | None:
    """Return a tqdm bar when asked, or (None) when the run should take more than 2 s."""
    N, B = settings.N, settings.B
    cost = _COST_PER_STEP * N if B == 1 else settings.plant_steps * _COST_PER_PLANT_STEP / workers
    show = (cost > _PROGRESS_SECONDS) if progress is None else bool(progress)
    if not show:
        return None
    from tqdm.auto import tqdm

    label = name if B == 1 else f"B={B}"
    bar: ProgressBar = tqdm(total=N, desc=f"simulate {label}", unit="step", leave=False)
    return bar


@dataclass(frozen=True, eq=False)
class Divergence:
    """The first divergence a worker found: plant (within its rows), time (s), joint, value."""

    plant: int
    time: float
    joint: int
    which: str  # "position" or "velocity"
    value: float  # rad or rad/s

    @classmethod
    def of(cls, info: dict[str, Any] | None) -> Divergence | None:
        """Read the divergence record of :func:`~.core.run_loop` (None: none)."""
        if info is None:
            return None
        which = info["which"]
        value = info["q"] if which == "position" else info["v"]
        return cls(info["plant"], info["time"], info["joint"], which, value)


@dataclass(frozen=True, eq=False)
class RowsOutcome:
    """What the run of a slice of rows reports (:func:`~.core.run_loop`).

    Attributes:
        metrics: metric name -> (rows, n).
        diverged, t_div: per row: diverged, and when (s; inf: never).
        written: steps written (log rows of the step grid, the initial state included).
        interrupted: the slice stopped early.
        divergence: the divergence that ends the run (``on_divergence="raise"``), or None.
        dynamics: how the slice ran (the plants' description, the engine).

    """

    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    t_div: np.ndarray
    written: int
    interrupted: bool
    divergence: Divergence | None
    dynamics: dict[str, Any]

    @classmethod
    def of(cls, raw: dict[str, Any]) -> RowsOutcome:
        """Read the outcome dict of :func:`~.core.run_loop`."""
        return cls(
            metrics=raw["metrics"],
            diverged=raw["diverged"],
            t_div=raw["t_div"],
            written=int(raw["written"]),
            interrupted=bool(raw["interrupted"]),
            divergence=Divergence.of(raw["divergence"]),
            dynamics=raw["dynamics"],
        )


@dataclass(frozen=True, eq=False)
class RunOutcome:
    """The outcomes of the workers in row order (None: the worker died), and the wall time."""

    outcomes: list[RowsOutcome | None]
    interrupted: bool
    wall_time: float  # s


def _run(loop: Loop, buffers: RunBuffers, bar: ProgressBar | None) -> RunOutcome:
    """Run the loop in this process (one worker) or split between forked workers."""
    t_start = _time.perf_counter()
    try:
        if buffers.workers == 1:

            def tick(k: int) -> None:
                if bar is not None:
                    bar.update(k - bar.n)

            here = run_loop(loop, buffers.logs, tick, buffers.stop, catch_interrupt=True)
            raw: list[dict[str, Any] | None] = [here]
            interrupted = bool(here["interrupted"])
        else:
            raw, interrupted = run_forked(
                loop, buffers.bounds, buffers.logs, buffers.progress, buffers.stop, bar
            )
    finally:
        if bar is not None:
            bar.close()
    wall = _time.perf_counter() - t_start
    outcomes = [None if o is None else RowsOutcome.of(o) for o in raw]
    return RunOutcome(outcomes, interrupted, wall)


@dataclass(frozen=True, eq=False)
class MergedRun:
    """The workers' outcomes merged in row order (dead workers' rows NaN).

    Attributes:
        outcomes: one per worker (a dead worker's stands in, NaN).
        lost: the workers that died.
        interrupted: the run stopped early (Ctrl-C, a stop, a dead worker).
        written: steps every worker wrote.
        metrics: metric name -> (B, n), NaN for the diverged plants.
        diverged, t_div: (B,) flags and times (s; inf: never).
        wall_time: s.

    """

    outcomes: list[RowsOutcome]
    lost: list[int]
    interrupted: bool
    written: int
    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    t_div: np.ndarray
    wall_time: float


def _merge(run: RunOutcome, buffers: RunBuffers, n: int) -> MergedRun:
    """Merge the workers' outcomes in row order; the rows of dead workers become NaN."""
    lost = [w for w, o in enumerate(run.outcomes) if o is None]  # forked workers that died
    if lost:
        outcomes = _lost_rows(run.outcomes, buffers.bounds, buffers.logs, n)
    else:
        outcomes = [o for o in run.outcomes if o is not None]
    metrics = {k: np.concatenate([o.metrics[k] for o in outcomes]) for k in METRIC_NAMES}
    diverged = np.concatenate([o.diverged for o in outcomes])
    for key in metrics:
        metrics[key][diverged] = np.nan
    return MergedRun(
        outcomes=outcomes,
        lost=lost,
        interrupted=run.interrupted or bool(lost),
        written=min(o.written for o in outcomes),
        metrics=metrics,
        diverged=diverged,
        t_div=np.concatenate([o.t_div for o in outcomes]),
        wall_time=run.wall_time,
    )


def _lost_rows(
    outcomes: list[RowsOutcome | None], bounds: np.ndarray, logs: dict[str, np.ndarray], n: int
) -> list[RowsOutcome]:
    """Outcomes with the rows of the dead workers as NaN (their logs too), nothing diverged."""
    alive = [o for o in outcomes if o is not None]
    steps = min(o.written for o in alive)
    out = []
    for w, o in enumerate(outcomes):
        if o is not None:
            out.append(o)
            continue
        rows = int(bounds[w + 1] - bounds[w])
        for arr in logs.values():
            arr[:, int(bounds[w]) : int(bounds[w + 1])] = np.nan
        out.append(
            RowsOutcome(
                metrics={k: np.full((rows, n), np.nan) for k in METRIC_NAMES},
                diverged=np.zeros(rows, bool),
                t_div=np.full(rows, np.inf),
                written=steps,
                interrupted=True,
                divergence=None,
                dynamics=alive[0].dynamics,
            )
        )
    return out


def _result(
    settings: RunSettings,
    inputs: SampledInputs,
    buffers: RunBuffers,
    merged: MergedRun,
    run_meta: dict[str, Any],
) -> BatchResult:
    """Assemble the :class:`BatchResult` of the steps every worker wrote."""
    t, log_idx, written = settings.t, buffers.log_idx, merged.written
    m = int(np.searchsorted(log_idx, written)) if log_idx.size else 0
    # log_idx = 0, every, 2 every, ... (_buffers): the m logged steps are one slice of the step
    # grid, their reference rows one slice of the sampling grid (views, not copies)
    every, stride = settings.log_every or 1, settings.stride
    last = every * (m - 1)  # the last logged step
    sel = slice(0, last + 1, every) if m else slice(0, 0)
    k = slice(0, stride * last + 1, stride * every) if m else slice(0, 0)
    meta = dict(run_meta)
    meta.update(merged.outcomes[0].dynamics, wall_time=merged.wall_time)  # as the workers ran
    meta["steps_per_worker"] = [max(o.written - 1, 0) for o in merged.outcomes]
    return BatchResult(
        t=t[sel],
        q_d=inputs.Qd[k],
        v_d=inputs.Vd[k],
        a_d=inputs.Ad[k],
        signals={s_: a[:m] for s_, a in buffers.logs.items()},  # shared maps kept: no copy
        tau_ext=inputs.D[k],
        metrics=merged.metrics,
        band=settings.band,
        transient=settings.transient,
        diverged=merged.diverged,
        divergence_time=merged.t_div,
        n_steps=max(written - 1, 0),
        t_end=float(t[written - 1]) if written else 0.0,
        interrupted=bool(merged.interrupted),
        meta=meta,
    )


def _raise_divergence(
    merged: MergedRun,
    buffers: RunBuffers,
    settings: RunSettings,
    joint_names: list[str],
    result: BatchResult,
) -> None:
    """Raise DivergenceError, carrying ``result``, when a worker stopped on a divergence."""
    B = settings.B
    for o, lo in zip(merged.outcomes, buffers.bounds[:-1], strict=True):
        info = o.divergence
        if info is None:
            continue
        i = int(lo) + info.plant
        where = f"plant {i} diverged" if B > 1 else "simulation diverged"
        j = info.joint
        raise DivergenceError(
            f"{where} at t={info.time:.6g} s: joint {j} ({joint_names[j]}) "
            f"{info.which} is {info.value!r} (limit {settings.limit:g}); reduce dt, lower the "
            "gains, check the plant and controller models"
            + (", or pass on_divergence='flag' to keep the other plants running" if B > 1 else ""),
            time=info.time,
            joint=j,
            result=result,
        )


def _raise_lost(merged: MergedRun, buffers: RunBuffers, result: BatchResult) -> None:
    """Raise WorkersLost, ``.partial`` the result (lost plants NaN), when a worker died."""
    lost, workers, bounds = merged.lost, buffers.workers, buffers.bounds
    if not lost:
        return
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
