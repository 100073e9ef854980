r"""One closed-loop run: :func:`simulate` is B = 1 of the simulation core.

Plant (a :class:`~puma_fuzzy.model.robot.Robot`, Pinocchio ABA plus the plant's own friction):

.. math::
    \ddot q = M(q)^{-1}\big(\tau + \tau_{ext}(t) - C(q,\dot q)\dot q - G(q) - F(\dot q)\big)

Integrators (``"euler"``: semi-implicit, order 1; ``"rk4"``: order 4), control modes
(``"continuous"``; ``"zoh"``: zero-order hold every ``control_dt``), measurement noise and
divergence handling are those of :mod:`~puma_fuzzy.sim.core`, shared with
:func:`~puma_fuzzy.simulate_batch`: there is one loop.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any

from .._compat import REMOVED_IN
from ..errors import ConfigurationError, DivergenceError
from ..results.batch_result import BatchInterrupted, SimulationInterrupted
from ..results.result import SimulationResult
from .batch import CONTROL_MODES, DEFAULT_MAX_LOG_BYTES, INTEGRATORS, simulate_batch
from .disturbances import MeasurementNoise
from .measurement import Sensor

__all__ = ["CONTROL_MODES", "INTEGRATORS", "simulate"]


def simulate(
    plant: Any,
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
    divergence_limit: float = 1e4,
    progress: bool | None = None,
    on_interrupt: str = "raise",
    max_log_bytes: float = DEFAULT_MAX_LOG_BYTES,
    engine: str = "auto",
    meta: dict[str, Any] | None = None,
    quiet: bool | None = None,
) -> SimulationResult:
    """Simulate ``plant`` under ``controller`` tracking ``trajectory`` from t = 0 to ``t_final``.

    Args:
        plant: the simulated :class:`~puma_fuzzy.model.robot.Robot` (its friction included).
        controller: a :class:`~puma_fuzzy.control.base.Controller` built on its own model, with
            as many joints as the plant.
        trajectory: reference ``trajectory(t) -> (q_d, v_d, a_d)`` (rad); ``"paper"`` for
            the paper's (degrees).
        t_final: duration (s), a multiple of ``dt``.
        dt: integrator step (s).
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        control: ``"continuous"`` or ``"zoh"`` (zero-order hold every ``control_dt``).
        control_dt: control period (s) for ``"zoh"``, a multiple of dt (default dt).
        q0: initial joint positions (rad); default 0.
        v0: initial joint velocities (rad/s); default 0 (at rest).
        disturbance: external torque ``d(t) -> (n,)`` N m (see :mod:`~puma_fuzzy.sim.disturbances`).
        noise: :class:`~puma_fuzzy.sim.disturbances.MeasurementNoise` on the measured q, v
            (its own seeded stream).
        sensor: :class:`~puma_fuzzy.sim.measurement.Sensor`: encoder counts, velocity by
            difference or sensor, velocity filter, one-period delay; its noise acts as
            ``noise=`` (the seed's own stream; give the noise in one place).
        divergence_limit: a |q| (rad) or |v| (rad/s) beyond this counts as divergence.
        progress: tqdm bar (None: shown when the run is expected to take more than 2 s).
        on_interrupt: Ctrl-C: ``"raise"`` :class:`SimulationInterrupted` carrying ``.result``,
            or ``"return"`` the partial result (with a warning).
        max_log_bytes: refuse a run whose log would exceed this many bytes.
        engine: deprecated since 0.2.0, removed in 0.3.0 (one loop runs every simulation;
            see :func:`~puma_fuzzy.simulate_batch`).
        meta: extra metadata stored in the result (e.g. the scenario name).
        quiet: deprecated since 0.2.0, removed in 0.3.0; use ``progress=False``.

    Returns:
        :class:`~puma_fuzzy.results.result.SimulationResult` with N + 1 samples.

    Raises:
        ConfigurationError: bad dt, t_final, integrator, control mode, sensor, a log larger
            than ``max_log_bytes``, or joint counts that differ between plant, controller and
            trajectory.
        InputError: a non-finite initial state, reference or disturbance value.
        DivergenceError: the state became non-finite or exceeded ``divergence_limit``;
            carries ``.time``, ``.joint`` and ``.result`` (the run up to the last good step).
        SimulationInterrupted: Ctrl-C (``on_interrupt="raise"``); ``.result`` holds the steps
            computed before it.

    """
    if quiet is not None:
        warnings.warn(
            f"simulate(quiet=...) is deprecated since 0.2.0 and removed in {REMOVED_IN}; use "
            "progress=False (the name simulate_batch uses)",
            DeprecationWarning,
            stacklevel=2,
        )
        if progress is None and quiet:
            progress = False
    if hasattr(plant, "__len__") and not hasattr(plant, "nv"):
        raise ConfigurationError("simulate runs one plant; use simulate_batch for a sequence")
    if noise is not None and not isinstance(noise, MeasurementNoise):
        raise ConfigurationError(f"noise must be a MeasurementNoise or None; got {noise!r}")
    if isinstance(sensor, Sensor) and sensor.noise is not None:
        if noise is not None:
            raise ConfigurationError(
                "measurement noise given twice, as noise= and as sensor.noise; give it in one "
                "place (Sensor(noise=...) alone is the same as noise=...)"
            )
        noise, sensor = sensor.noise, replace(sensor, noise=None)  # the seed's own stream
    for name, x in (("q0", q0), ("v0", v0)):
        if x is not None and getattr(x, "ndim", 1) != 1:
            raise ConfigurationError(
                f"{name} must be one state of shape (n,); use simulate_batch for batches"
            )
    try:
        batch = simulate_batch(
            [plant],
            controller,
            trajectory,
            t_final,
            dt,
            integrator=integrator,
            control=control,
            control_dt=control_dt,
            q0=q0,
            v0=v0,
            disturbance=disturbance,
            noise=None if noise is None else [noise],
            sensor=sensor,
            divergence_limit=divergence_limit,
            on_divergence="raise",
            on_interrupt=on_interrupt,
            progress=progress,
            max_log_bytes=max_log_bytes,
            convention="local",
            workers=1,
            engine=engine,
            meta=meta,
        )
    except DivergenceError as exc:
        partial = exc.result.plant(0) if exc.result is not None else None
        raise DivergenceError(str(exc), time=exc.time, joint=exc.joint, result=partial) from None
    except BatchInterrupted as exc:
        raise SimulationInterrupted(exc.result.plant(0)) from None
    return _single(batch.plant(0))


def _single(result: SimulationResult) -> SimulationResult:
    """Drop the batch-only metadata of a B = 1 run."""
    meta = dict(result.meta)
    for key in ("plant_index", "n_plants", "workers", "threads", "log_every", "log_dtype"):
        meta.pop(key, None)
    return replace(result, meta=meta)
