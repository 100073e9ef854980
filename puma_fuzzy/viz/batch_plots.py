"""Figures of batch runs: tracking-error envelope and metric distributions over plants."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigurationError, InputError
from ..results.batch_result import METRIC_NAMES, BatchResult

__all__ = ["plot_error_envelope", "plot_metric_distributions"]


def plot_error_envelope(
    result: BatchResult,
    *,
    percentiles: Sequence[float] = (5.0, 50.0, 95.0),
    degrees: bool = True,
    ax: Any = None,
) -> Any:
    """Tracking-error envelope over plants, one panel per joint; returns the Figure.

    Shades [min, max] lightly and [p_lo, p_hi] darker, draws the median; diverged plants are
    left out. Needs ``q`` logged (``log_every >= 1``).
    """
    import matplotlib.pyplot as plt

    if "q" not in result.signals:
        raise ConfigurationError(
            "the error envelope needs q logged; run with log_every >= 1 and 'q' in signals"
        )
    pct = np.sort(np.asarray(percentiles, dtype=float))
    if pct.size != 3 or pct[0] < 0 or pct[-1] > 100:
        raise InputError(
            f"percentiles must be three values (lo, mid, hi) in [0, 100]; got {percentiles!r}"
        )
    keep = ~result.diverged
    e = result.e[:, keep]
    if degrees:
        e = np.rad2deg(e)
    n = result.n_joints
    if ax is None:
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7, 2.2 * n), squeeze=False)
        axes = axes[:, 0]
    else:
        axes = np.atleast_1d(ax)
        fig = axes[0].figure
    lo, mid, hi = np.percentile(e, pct, axis=1)
    names = result.meta.get("joint_names") or [f"joint{j + 1}" for j in range(n)]
    unit = "deg" if degrees else "rad"
    for j in range(n):
        a = axes[j]
        a.fill_between(
            result.t,
            e[:, :, j].min(axis=1),
            e[:, :, j].max(axis=1),
            alpha=0.2,
            color="C0",
            label="min-max",
        )
        a.fill_between(
            result.t, lo[:, j], hi[:, j], alpha=0.45, color="C0", label=f"{pct[0]:g}-{pct[2]:g} %"
        )
        a.plot(result.t, mid[:, j], color="C1", lw=1.2, label=f"{pct[1]:g} %")
        a.set_ylabel(f"e {names[j]} ({unit})")
        a.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"tracking error over {int(keep.sum())} plants")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def plot_metric_distributions(
    result: BatchResult,
    metrics: Sequence[str] = ("rms_error", "max_error_after", "peak_torque"),
    *,
    bins: int = 30,
) -> Any:
    """Histograms over plants of ``metrics`` (rows) per joint (columns); returns the Figure."""
    import matplotlib.pyplot as plt

    unknown = [m for m in metrics if m not in METRIC_NAMES]
    if unknown:
        raise ConfigurationError(f"unknown metrics {unknown}; choose from {METRIC_NAMES}")
    keep = ~result.diverged
    n = result.n_joints
    names = result.meta.get("joint_names") or [f"joint{j + 1}" for j in range(n)]
    fig, axes = plt.subplots(len(metrics), n, figsize=(3.2 * n, 2.4 * len(metrics)), squeeze=False)
    for r, m in enumerate(metrics):
        vals = result.metrics[m][keep]
        for j in range(n):
            x = vals[:, j]
            x = x[np.isfinite(x)]
            a = axes[r, j]
            if x.size:
                a.hist(x, bins=bins, color="C0", alpha=0.8)
                for p, style in zip(np.percentile(x, [5, 50, 95]), (":", "-", ":"), strict=True):
                    a.axvline(p, color="C1", ls=style, lw=1)
            a.set_title(f"{m} {names[j]}", fontsize=9)
            a.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig
