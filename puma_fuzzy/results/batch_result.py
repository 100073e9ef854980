"""Result of a batch run: B plants, logged signals, full-rate metrics, divergence flags."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validation import finite_array
from ..errors import ConfigurationError, InputError
from .metrics import Metrics
from .result import SimulationResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["BatchInterrupted", "BatchResult", "METRIC_NAMES", "SIGNALS", "SimulationInterrupted"]

SIGNALS = ("q", "v", "a", "tau", "Kp", "Kv")  # per-plant signals that can be logged
METRIC_NAMES = (
    "rms_error",
    "max_error",
    "rms_error_after",
    "max_error_after",
    "iae",
    "itae",
    "settling_time",
    "peak_torque",
    "rms_torque",
    "torque_variation",
)


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during a simulation; ``.result`` holds every step computed before it."""

    def __init__(self, result: Any):
        t_end = float(result.t[-1]) if len(result.t) else 0.0
        super().__init__(
            f"simulation interrupted at t={t_end:.6g} s; the partial result is in .result"
        )
        self.result = result


class BatchInterrupted(SimulationInterrupted):
    """Ctrl-C during :func:`~puma_fuzzy.simulate_batch`; ``.result`` is the partial BatchResult."""

    def __init__(self, result: BatchResult):
        KeyboardInterrupt.__init__(
            self,
            f"batch simulation interrupted at t={result.t_end:.6g} s after "
            f"{result.n_steps} steps; the partial result is in .result",
        )
        self.result = result


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Logged batch run. Per-plant arrays are (T, B, n); reference arrays (T, n).

    Attributes:
        t: logged times (s), (T,).
        q_d, v_d, a_d: reference on ``t`` (rad, rad/s, rad/s^2).
        signals: logged per-plant arrays by name (subset of :data:`SIGNALS`), (T, B, n), in
            ``log_dtype``; empty for a metrics-only run.
        tau_ext: disturbance on ``t`` (N m): (T, n) shared or (T, B, n) per plant.
        metrics: each :data:`METRIC_NAMES` entry as a (B, n) float64 array, full rate.
        band, transient: settings of the metrics (rad, s).
        diverged: (B,) True where the plant diverged (``on_divergence="flag"``).
        divergence_time: (B,) s, inf where the plant did not diverge.
        n_steps: integrator steps completed (N for a complete run).
        t_end: time of the last computed sample (s).
        interrupted: True when Ctrl-C stopped the run early.
        meta: settings (dt, control, controller, method, threads, wall_time, ...).

    """

    t: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    signals: dict[str, np.ndarray]
    tau_ext: np.ndarray
    metrics: dict[str, np.ndarray]
    band: np.ndarray
    transient: float
    diverged: np.ndarray
    divergence_time: np.ndarray
    n_steps: int
    t_end: float
    interrupted: bool = False
    meta: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        ctrl = self.meta.get("controller")
        who = f"controller={ctrl!r}, " if ctrl else ""
        logged = ", ".join(self.signals) or "none"
        status = ", interrupted" if self.interrupted else ""
        return (
            f"BatchResult({who}{self.n_plants} plants x {self.n_joints} joints, "
            f"t_end = {self.t_end:.4g} s, {int(self.diverged.sum())} diverged, "
            f"signals logged: {logged}{status})"
        )

    @property
    def n_plants(self) -> int:
        """Number of plants B."""
        return int(self.diverged.size)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.q_d.shape[1])

    def __getattr__(self, name: str) -> np.ndarray:
        signals = self.__dict__.get("signals", {})
        if name in SIGNALS:
            if name in signals:
                return signals[name]
            raise AttributeError(
                f"signal {name!r} was not logged; pass signals=(..., {name!r}) and log_every >= 1 "
                "to simulate_batch"
            )
        raise AttributeError(name)

    @property
    def e(self) -> np.ndarray:
        """Position error e = q_d - q (rad), (T, B, n) (needs q logged)."""
        return self.q_d[:, None, :] - self.q

    def plant(self, i: int) -> SimulationResult:
        """Plant ``i`` as a :class:`~puma_fuzzy.result.SimulationResult` (all signals logged).

        Raises:
            InputError: ``i`` out of range.
            ConfigurationError: a signal the result needs was not logged.

        """
        if not (-self.n_plants <= int(i) < self.n_plants):
            raise InputError(f"plant index {i!r} out of range for B={self.n_plants} plants")
        missing = [s for s in SIGNALS if s not in self.signals]
        if missing:
            raise ConfigurationError(
                f"plant(i) needs every signal logged; missing {missing}. Run simulate_batch with "
                f"log_every >= 1 and signals={SIGNALS}"
            )
        s = {k: np.asarray(v[:, i], dtype=np.float64) for k, v in self.signals.items()}
        d = self.tau_ext if self.tau_ext.ndim == 2 else self.tau_ext[:, i]
        meta = dict(self.meta)
        meta["plant_index"] = int(i)
        return SimulationResult(
            t=self.t,
            q=s["q"],
            v=s["v"],
            a=s["a"],
            q_d=self.q_d,
            v_d=self.v_d,
            a_d=self.a_d,
            e=self.q_d - s["q"],
            tau=s["tau"],
            tau_ext=d,
            Kp=s["Kp"],
            Kv=s["Kv"],
            meta=meta,
        )

    def plant_metrics(self, i: int) -> Metrics:
        """Metrics of plant ``i`` as a :class:`~puma_fuzzy.metrics.Metrics`."""
        return Metrics(
            **{k: self.metrics[k][i].copy() for k in METRIC_NAMES},
            band=self.band.copy(),
            transient=self.transient,
        )

    def percentiles(
        self, q: Sequence[float] = (5.0, 50.0, 95.0), *, include_diverged: bool = False
    ) -> dict[str, np.ndarray]:
        """Percentiles over plants of every metric: name -> (len(q), n).

        Diverged plants are left out unless ``include_diverged``.

        Raises:
            InputError: a percentile outside [0, 100].
            ConfigurationError: no plant left to summarise.

        """
        qq = np.atleast_1d(finite_array("q", q))
        if ((qq < 0) | (qq > 100)).any():
            raise InputError(f"percentiles must lie in [0, 100]; got {qq.tolist()}")
        keep = np.ones(self.n_plants, bool) if include_diverged else ~self.diverged
        if not keep.any():
            raise ConfigurationError(
                "every plant diverged: no metric to summarise (pass include_diverged=True to "
                "see them)"
            )
        out = {}
        for k in METRIC_NAMES:
            x = self.metrics[k][keep]
            with np.errstate(invalid="ignore"):
                p = np.percentile(x, qq, axis=0)
            if np.isnan(p).any():  # inf - inf in the interpolation (settling_time = inf)
                p = np.where(np.isnan(p), np.percentile(x, qq, axis=0, method="inverted_cdf"), p)
            out[k] = p
        return out

    @classmethod
    def concatenate(cls, results: Sequence[BatchResult]) -> BatchResult:
        """Merge batches of the same run settings into one, plants in the order given.

        Raises:
            ConfigurationError: no results, or results on different time grids, references,
                logged signals, metric settings or numbers of steps.

        """
        parts = list(results)
        if not parts:
            raise ConfigurationError("concatenate needs at least one BatchResult; got none")
        first = parts[0]
        for i, r in enumerate(parts[1:], start=1):
            same = (
                np.array_equal(r.t, first.t)
                and np.array_equal(r.q_d, first.q_d)
                and set(r.signals) == set(first.signals)
                and np.array_equal(r.band, first.band)
                and r.transient == first.transient
                and r.n_steps == first.n_steps
            )
            if not same:
                raise ConfigurationError(
                    f"result {i} was not run with the settings of result 0 (time grid, "
                    "reference, logged signals, band, transient and steps must match); "
                    "concatenate only chunks of one run"
                )
        B = [r.n_plants for r in parts]
        if any(r.tau_ext.ndim == 3 for r in parts):
            tau_ext = np.concatenate(
                [
                    r.tau_ext
                    if r.tau_ext.ndim == 3
                    else np.broadcast_to(r.tau_ext[:, None, :], (r.t.size, b, r.n_joints))
                    for r, b in zip(parts, B, strict=True)
                ],
                axis=1,
            )
        else:
            tau_ext = first.tau_ext
        meta = dict(first.meta, n_plants=int(sum(B)))
        return cls(
            t=first.t,
            q_d=first.q_d,
            v_d=first.v_d,
            a_d=first.a_d,
            signals={
                k: np.concatenate([r.signals[k] for r in parts], axis=1) for k in first.signals
            },
            tau_ext=tau_ext,
            metrics={k: np.concatenate([r.metrics[k] for r in parts]) for k in METRIC_NAMES},
            band=first.band,
            transient=first.transient,
            diverged=np.concatenate([r.diverged for r in parts]),
            divergence_time=np.concatenate([r.divergence_time for r in parts]),
            n_steps=first.n_steps,
            t_end=first.t_end,
            interrupted=any(r.interrupted for r in parts),
            meta=meta,
        )

    # ---- figures (matplotlib imported here, on demand: the result stays a value) ----
    def plot(self, **options: Any) -> Figure:
        """Tracking-error envelope over the plants, one panel per joint; returns the Figure.

        Min-max and 5-95 % bands and the median of q_d - q (degrees by default); needs ``q``
        logged. ``options``: those of :func:`~puma_fuzzy.viz.batch_plots.plot_error_envelope`
        (``percentiles``, ``degrees``, ``ax``).
        """
        from ..viz.batch_plots import plot_error_envelope

        return plot_error_envelope(self, **options)

    def plot_metric_distributions(self, *args: Any, **options: Any) -> Figure:
        """Histograms of metrics over the plants; see
        :func:`~puma_fuzzy.viz.batch_plots.plot_metric_distributions`.
        """  # noqa: D205
        from ..viz.batch_plots import plot_metric_distributions

        return plot_metric_distributions(self, *args, **options)

    def memory_bytes(self) -> int:
        """Bytes held by the logged arrays."""
        arrays = [self.t, self.q_d, self.v_d, self.a_d, self.tau_ext, *self.signals.values()]
        return int(sum(a.nbytes for a in arrays))
