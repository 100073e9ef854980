"""Monte Carlo over plants: sample parameters from a stated uncertainty, run them as one batch."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from ..results.batch_result import BatchResult
from ..sim.batch import simulate_batch
from ..viz.batch_plots import plot_error_envelope, plot_metric_distributions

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
        batch_kwargs: passed to :func:`simulate_batch` (q0, disturbance, workers, ...).

    Raises:
        ConfigurationError: a distribution that can give negative masses (raised by
            PlantUncertainty), bad batch settings, ``n_plants`` not an integer in
            [1, :data:`MAX_PLANTS`], ``seed`` not None or an integer >= 0, ``log_every``
            not an integer >= 0.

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
    plants = uncertainty.plants(nominal, table)
    meta = dict(batch_kwargs.pop("meta", None) or {}, seed=seed, uncertainty=repr(uncertainty))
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
    return MonteCarloResult(table=table, batch=batch, uncertainty=uncertainty, seed=seed)
