"""Monte Carlo over plants: sample parameters from a stated uncertainty, run them as one batch."""

from __future__ import annotations

import re
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..contracts import check_rows
from ..errors import ConfigurationError, DivergenceError, InputError
from ..results.batch_result import BatchInterrupted, BatchResult
from ..sim.batch import initial_state, per_plant, simulate_batch
from ..sim.disturbances import MeasurementNoise, _fresh_seed
from ..viz.batch_plots import plot_error_envelope, plot_metric_distributions
from .executors import TasksInterrupted, WorkersLost, chunk_bounds, run_tasks

__all__ = ["MAX_PLANTS", "MonteCarloResult", "monte_carlo"]

MAX_PLANTS = 20_000
"""Most plants one :func:`monte_carlo` call builds: each perturbed Puma model takes about
57 kB and 0.16 ms before the batch starts (20 000 plants: about 1.1 GB)."""

_PLANTS_FIX = (
    f"give a whole number of plants in [1, {MAX_PLANTS}]; for more, run several studies "
    f"with different seeds and pool their metrics"
)


def _integer(name: str, value: Any, lo: int, hi: int | None, fix: str) -> int:
    """Return ``value`` as an int in [lo, hi]; fractions, bools and text raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        whole = isinstance(value, (float, np.floating)) and float(value).is_integer()
        hint = f" (use {int(value)})" if whole else ""
        raise ConfigurationError(f"{name} must be an integer; got {value!r}{hint}: {fix}")
    if value < lo or (hi is not None and value > hi):
        bounds = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ConfigurationError(f"{name} must be {bounds}; got {value!r}: {fix}")
    return int(value)


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """A seeded Monte Carlo study: the sampled parameters and the batch run.

    Attributes:
        table: :class:`~puma_fuzzy.uncertainty.ParameterTable` (one row per plant).
        batch: the :class:`BatchResult`.
        uncertainty: the :class:`~puma_fuzzy.uncertainty.PlantUncertainty` sampled.
        seed: the seed.

    """

    table: Any
    batch: BatchResult
    uncertainty: Any
    seed: int | None

    def __repr__(self) -> str:
        b = self.batch
        rms = b.percentiles((50.0,))["rms_error"][0] if b.n_plants > int(b.diverged.sum()) else None
        median = (
            f", median RMS error {'/'.join(f'{x:.3g}' for x in np.rad2deg(rms))} deg"
            if rms is not None
            else ""
        )
        return (
            f"MonteCarloResult(seed={self.seed}, {b.n_plants} plants, "
            f"{int(b.diverged.sum())} diverged{median}; .summary(), .metrics, .table, .batch)"
        )

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """Per-plant metrics, name -> (B, n)."""
        return self.batch.metrics

    def percentiles(self, q: Sequence[float] = (5.0, 50.0, 95.0)) -> dict[str, np.ndarray]:
        """Percentiles over the non-diverged plants, name -> (len(q), n)."""
        return self.batch.percentiles(q)

    def summary(self, q: Sequence[float] = (5.0, 50.0, 95.0)) -> dict[str, Any]:
        """JSON-ready summary: percentiles per metric and joint, diverged count, seed."""
        pct = self.percentiles(q)
        return {
            "seed": self.seed,
            "n_plants": self.batch.n_plants,
            "n_diverged": int(self.batch.diverged.sum()),
            "percentiles": list(map(float, q)),
            "metrics": {k: v.tolist() for k, v in pct.items()},
        }

    def plot(self, **kwargs: Any) -> Any:
        """Draw the tracking-error envelope over the plants (:meth:`BatchResult.plot`)."""
        return plot_error_envelope(self.batch, **kwargs)

    def plot_error_envelope(self, **kwargs: Any) -> Any:
        """See :func:`plot_error_envelope`."""
        return plot_error_envelope(self.batch, **kwargs)

    def plot_metric_distributions(self, *args: Any, **kwargs: Any) -> Any:
        """See :func:`plot_metric_distributions`."""
        return plot_metric_distributions(self.batch, *args, **kwargs)


def monte_carlo(
    nominal: Any,
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    uncertainty: Any,
    n_plants: int,
    seed: int | None,
    *,
    log_every: int = 10,
    signals: Sequence[str] = ("q",),
    on_divergence: str = "flag",
    executor: Any = None,
    chunk_size: int | None = None,
    **batch_kwargs: Any,
) -> MonteCarloResult:
    """Sample ``n_plants`` plants around ``nominal`` from ``uncertainty`` and simulate them.

    Args:
        nominal: the nominal :class:`~puma_fuzzy.robot.Robot` (plants are ``nominal.perturbed``).
        controller: the controller (its model is shared by all plants unless
            ``controller_model=`` says otherwise).
        trajectory: reference shared by all plants (as in :func:`simulate_batch`).
        t_final: duration (s), a multiple of dt.
        dt: integrator step (s).
        uncertainty: :class:`~puma_fuzzy.uncertainty.PlantUncertainty`.
        n_plants: B.
        seed: seed of ``numpy.random.default_rng``: same seed, same plants, same result.
        log_every: log every k-th step (default 10, enough for the envelope plot).
        signals: logged signals (default q, for the envelope).
        on_divergence: "flag" (default: count and exclude diverged plants) or "raise".
        executor: None (one batch in this process, forked workers for big runs), or
            anything with ``submit(fn, *args)`` returning futures (``ProcessPoolExecutor``,
            a dask ``Client``): the plants are split into chunks of ``chunk_size``, each
            chunk one task that rebuilds its plants and runs them in its own process
            (``workers=1``). The parameter table is drawn here once and plant i keeps its
            noise stream, so the metrics and logs are the same bit for bit whatever the
            executor, chunk size, worker count, completion order or retries.
        chunk_size: plants per task (default: all in one task); also without an executor
            (the chunks then run here one after another).
        batch_kwargs: passed to :func:`simulate_batch` (q0, disturbance, workers, ...);
            per-plant values (q0/v0 of shape (B, n), per-plant gains, one disturbance,
            noise or controller model per plant, a controller with per-row parameters)
            are split with the plants.

    Raises:
        ConfigurationError: a distribution that can give negative masses (raised by
            PlantUncertainty), bad batch settings, ``n_plants`` not an integer in
            [1, :data:`MAX_PLANTS`], ``seed`` not None or an integer >= 0, ``log_every``
            not an integer >= 0, an executor without ``submit``, ``chunk_size`` not an
            integer >= 1, ``workers`` > 1 with chunks.
        BatchInterrupted: Ctrl-C (``on_interrupt="raise"``). With chunks, ``.result`` holds
            the finished chunks' plants in plant order (their indices in
            ``.result.meta["plants"]``) and ``.partial`` the :class:`MonteCarloResult` of
            them; ``on_interrupt="return"`` returns that instead.

    """
    from .uncertainty import PlantUncertainty

    if not isinstance(uncertainty, PlantUncertainty):
        raise ConfigurationError(
            f"uncertainty must be a PlantUncertainty(mass_scale=..., friction_scale=..., ...); "
            f"got {uncertainty!r}"
        )
    n_plants = _integer("n_plants", n_plants, 1, MAX_PLANTS, _PLANTS_FIX)
    if seed is not None:
        seed = _integer("seed", seed, 0, None, "give a whole number >= 0, or None")
    log_every = _integer("log_every", log_every, 0, None, "0 logs metrics only")
    table = uncertainty.sample(
        n_plants, seed, n_bodies=nominal.model.njoints - 1, n_joints=nominal.nv
    )
    meta = dict(batch_kwargs.pop("meta", None) or {}, seed=seed, uncertainty=repr(uncertainty))
    if executor is not None or chunk_size is not None:
        return _chunked(
            nominal,
            controller,
            trajectory,
            t_final,
            dt,
            uncertainty,
            table,
            dict(
                batch_kwargs,
                log_every=log_every,
                signals=signals,
                on_divergence=on_divergence,
                meta=meta,
            ),
            executor,
            chunk_size,
        )
    plants = uncertainty.plants(nominal, table)
    try:
        batch = simulate_batch(
            plants,
            controller,
            trajectory,
            t_final,
            dt,
            log_every=log_every,
            signals=signals,
            on_divergence=on_divergence,
            meta=meta,
            **batch_kwargs,
        )
    except WorkersLost as exc:  # a forked worker died: every plant, the lost ones NaN
        if isinstance(exc.partial, BatchResult):
            exc.partial = MonteCarloResult(
                table=table, batch=exc.partial, uncertainty=uncertainty, seed=seed
            )
        raise
    return MonteCarloResult(table=table, batch=batch, uncertainty=uncertainty, seed=seed)


# ------------------------------------------------------------------ chunks on an executor
_PER_PLANT_GAINS = ("Kp", "Kv", "kp_scale", "kv_scale")
_PLANT_IN_MESSAGE = re.compile(r"^plant (\d+) diverged")


@dataclass(frozen=True)
class _ChunkDivergence:
    """A chunk's DivergenceError, sent back as a value (the exception does not unpickle)."""

    message: str
    time: float
    joint: int
    result: BatchResult


def _table_rows(table: Any, index: Any) -> Any:
    """Rows ``index`` (a slice or an index array) of a ParameterTable."""
    return replace(
        table,
        mass_scale=table.mass_scale[index],
        inertia_scale=table.inertia_scale[index],
        friction_scale=table.friction_scale[index],
        payload_mass=table.payload_mass[index],
    )


def _run_chunk(
    nominal: Any,
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    uncertainty: Any,
    rows: Any,
    lo: int,
    kwargs: dict[str, Any],
) -> BatchResult | _ChunkDivergence:
    """One task: build plants lo, lo+1, ... from their table rows, run them here."""
    plants = uncertainty.plants(nominal, rows)
    try:
        batch = simulate_batch(plants, controller, trajectory, t_final, dt, **kwargs)
    except DivergenceError as exc:
        message = _PLANT_IN_MESSAGE.sub(lambda m: f"plant {lo + int(m[1])} diverged", str(exc))
        return _ChunkDivergence(message, exc.time, exc.joint, exc.result)
    return batch


def _split(value: Any, lo: int, hi: int) -> Any:
    """Rows lo..hi-1 of a per-plant value (array, list or per-row controller)."""
    if hasattr(value, "rows") and not isinstance(value, np.ndarray):
        return value.rows(lo, hi)
    return value[lo:hi]


def _per_plant_settings(
    controller: Any, kwargs: dict[str, Any], B: int, n: int
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Separate the batch settings into (shared, per plant: B rows each), checked here."""
    shared = dict(kwargs)
    rows: dict[str, Any] = {}
    for name in ("q0", "v0"):
        if shared.get(name) is not None:
            rows[name] = initial_state(name, shared.pop(name), B, n)
    for name in _PER_PLANT_GAINS:
        if shared.get(name) is not None:
            rows[name] = per_plant(name, shared.pop(name), B, n, positive=True)
    disturbance = shared.get("disturbance")
    if disturbance is not None and isinstance(disturbance, Sequence):
        if len(disturbance) != B:
            raise InputError(
                f"disturbance has {len(disturbance)} entries but there are B={B} plants; give "
                "one disturbance for all or exactly one per plant"
            )
        rows["disturbance"] = list(shared.pop("disturbance"))
    noise = shared.pop("noise", None)
    sensor: Any = shared.get("sensor")
    if noise is None and getattr(sensor, "noise", None) is not None:
        # the sensor's noise is the run's noise= (simulate_batch does the same): taken out
        # here so that plant i keeps stream i in whichever chunk it runs
        noise = sensor.noise
        shared["sensor"] = replace(sensor, noise=None)
    if noise is not None:
        shared_meta = dict(shared.get("meta") or {}, noise=repr(noise))
        shared["meta"] = shared_meta
        if isinstance(noise, MeasurementNoise):
            if noise.seed is None:  # one seed for the whole study, drawn here
                noise = MeasurementNoise(noise.std_q, noise.std_v, _fresh_seed())
            rows["noise"] = [noise.for_plant(i) for i in range(B)]  # global plant indices
        else:
            rows["noise"] = list(noise)
            if len(rows["noise"]) != B:
                raise InputError(
                    f"noise must be one MeasurementNoise or a sequence of B={B} of them; got "
                    f"{len(rows['noise'])} entries"
                )
    model = shared.get("controller_model", "shared")
    if not isinstance(model, str):
        rows["controller_model"] = list(shared.pop("controller_model"))
        if len(rows["controller_model"]) != B:
            raise InputError(
                f"controller_model has {len(rows['controller_model'])} robots but there are "
                f"B={B} plants; give one per plant, or 'shared'/'plant'"
            )
    check_rows("the controller", controller, B)
    return shared, rows


def _chunked(
    nominal: Any,
    controller: Any,
    trajectory: Any,
    t_final: float,
    dt: float,
    uncertainty: Any,
    table: Any,
    kwargs: dict[str, Any],
    executor: Any,
    chunk_size: int | None,
) -> MonteCarloResult:
    """Run the study as chunks of plants (tasks of :func:`run_tasks`), merged in plant order."""
    B, n = len(table), int(nominal.nv)
    bounds = chunk_bounds(B, chunk_size)
    workers = kwargs.pop("workers", None)
    if workers not in (None, 1):
        raise ConfigurationError(
            f"workers={workers!r} with chunks: each chunk runs in one process (workers=1) and "
            "the executor's workers share the chunks; drop workers= (or pass "
            "executor=None, chunk_size=None to fork workers here)"
        )
    progress = kwargs.pop("progress", None)
    on_interrupt = kwargs.pop("on_interrupt", "raise")
    if on_interrupt not in ("raise", "return"):
        raise ConfigurationError(f"on_interrupt must be 'raise' or 'return'; got {on_interrupt!r}")
    shared, per_row = _per_plant_settings(controller, kwargs, B, n)
    per_row_controller = controller.n_rows is not None
    shared.update(workers=1, progress=False, on_interrupt="raise")
    tasks = []
    for lo, hi in bounds:
        task_kwargs = dict(shared, **{k: _split(v, lo, hi) for k, v in per_row.items()})
        ctrl = controller.rows(lo, hi) if per_row_controller else controller
        rows = _table_rows(table, slice(lo, hi))
        tasks.append((nominal, ctrl, trajectory, t_final, dt, uncertainty, rows, lo, task_kwargs))
    t_start = time.perf_counter()
    run_meta = {
        "executor": "none" if executor is None else type(executor).__name__,
        "chunk_size": chunk_size,
        "n_chunks": len(bounds),
    }
    try:
        outcomes = run_tasks(
            _run_chunk, tasks, executor=executor, progress=progress, desc="Monte Carlo chunks"
        )
    except TasksInterrupted as exc:
        return _interrupted(exc, bounds, table, uncertainty, on_interrupt, run_meta)
    except WorkersLost as exc:  # a dead worker: the finished chunks, as for Ctrl-C
        if any(isinstance(o, BatchResult) for o in exc.done.values()):
            exc.partial = _partial(exc.done, bounds, table, uncertainty, run_meta)
        raise
    for outcome in outcomes:
        if isinstance(outcome, _ChunkDivergence):
            raise DivergenceError(
                outcome.message, time=outcome.time, joint=outcome.joint, result=outcome.result
            )
    batch = BatchResult.concatenate(outcomes)
    meta = dict(batch.meta, **run_meta, wall_time=time.perf_counter() - t_start)
    meta.pop("steps_per_worker", None)
    batch = replace(batch, meta=meta)
    return MonteCarloResult(table=table, batch=batch, uncertainty=uncertainty, seed=table.seed)


def _partial(
    done: dict[int, Any],
    bounds: list[tuple[int, int]],
    table: Any,
    uncertainty: Any,
    run_meta: dict[str, Any],
) -> MonteCarloResult:
    """Return the finished chunks' plants, in plant order (indices in meta["plants"])."""
    finished = sorted(i for i, o in done.items() if isinstance(o, BatchResult))
    plants = np.concatenate([np.arange(*bounds[i]) for i in finished])
    batch = BatchResult.concatenate([done[i] for i in finished])
    meta = dict(batch.meta, **run_meta, plants=plants.tolist(), n_plants=int(plants.size))
    batch = replace(batch, interrupted=True, meta=meta)
    return MonteCarloResult(
        table=_table_rows(table, plants), batch=batch, uncertainty=uncertainty, seed=table.seed
    )


def _interrupted(
    exc: TasksInterrupted,
    bounds: list[tuple[int, int]],
    table: Any,
    uncertainty: Any,
    on_interrupt: str,
    run_meta: dict[str, Any],
) -> MonteCarloResult:
    """Return or raise the finished chunks' plants, in plant order, after Ctrl-C."""
    if any(isinstance(o, BatchResult) for o in exc.done.values()):
        partial = _partial(exc.done, bounds, table, uncertainty, run_meta)
    elif isinstance(exc.__cause__, BatchInterrupted) and (
        bounds[0][1] - bounds[0][0] > 1 or len(table) == 1
    ):  # in this process, inside chunk 0 (run without a companion plant)
        inside = exc.__cause__.result
        plants = np.arange(bounds[0][0], bounds[0][0] + inside.n_plants)
        meta = dict(inside.meta, **run_meta, plants=plants.tolist(), n_plants=int(plants.size))
        partial = MonteCarloResult(
            table=_table_rows(table, plants),
            batch=replace(inside, interrupted=True, meta=meta),
            uncertainty=uncertainty,
            seed=table.seed,
        )
    else:
        raise exc  # nothing finished: nothing to keep
    batch = partial.batch
    plants = np.asarray(batch.meta["plants"])
    if on_interrupt == "return":
        warnings.warn(
            f"Monte Carlo interrupted: returning {plants.size} of {len(table)} plants "
            "(the finished chunks; their indices in .batch.meta['plants'])",
            RuntimeWarning,
            stacklevel=3,
        )
        return partial
    error = BatchInterrupted(batch)
    error.partial = partial  # type: ignore[attr-defined]
    raise error from exc
