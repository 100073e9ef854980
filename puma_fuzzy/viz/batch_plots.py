"""Figures of batch runs: tracking-error envelope and metric distributions over plants."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigurationError, InputError
from ..results.batch_result import METRIC_NAMES, BatchResult

__all__ = ["METRIC_LABELS", "plot_error_envelope", "plot_metric_distributions"]

METRIC_LABELS: dict[str, tuple[str, str]] = {
    "rms_error": ("RMS tracking error", "rad"),
    "max_error": ("largest tracking error", "rad"),
    "rms_error_after": ("RMS error after the transient", "rad"),
    "max_error_after": ("largest error after the transient", "rad"),
    "iae": ("integral of |e| (IAE)", "rad s"),
    "itae": ("time-weighted integral of |e| (ITAE)", "rad s^2"),
    "settling_time": ("settling time", "s"),
    "peak_torque": ("peak |torque|", "N m"),
    "rms_torque": ("RMS torque", "N m"),
    "torque_variation": ("torque total variation", "N m"),
}
"""Metric name -> (plain-words name, SI unit) for titles and axis labels."""


def _metric_label(name: str, degrees: bool) -> tuple[str, float, str]:
    """(plain name, scale factor, unit) of a metric, angles in degrees when asked."""
    text, unit = METRIC_LABELS.get(name, (name, ""))
    if degrees and unit.startswith("rad"):
        return text, float(np.rad2deg(1.0)), "deg" + unit[3:]
    return text, 1.0, unit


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
        a.set_ylabel(f"error $q_d - q$, {names[j]} ({unit})")
        a.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, title="over the plants", title_fontsize=8)
    ctrl = result.meta.get("controller")
    who = f" of {ctrl}" if isinstance(ctrl, str) and ctrl else ""
    axes[0].set_title(f"Tracking error{who} over {int(keep.sum())} plants (envelope per joint)")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def plot_metric_distributions(
    result: BatchResult,
    metrics: Sequence[str] = ("rms_error", "max_error_after", "peak_torque"),
    *,
    bins: int = 30,
    degrees: bool = True,
) -> Any:
    """Histograms over plants of ``metrics`` (rows) per joint (columns); returns the Figure.

    Vertical lines mark the 5th, 50th and 95th percentiles (in the legend). Angles are in
    degrees when ``degrees`` (rad otherwise); every x axis carries its unit.
    """
    import matplotlib.pyplot as plt

    unknown = [m for m in metrics if m not in METRIC_NAMES]
    if unknown:
        raise ConfigurationError(f"unknown metrics {unknown}; choose from {METRIC_NAMES}")
    keep = ~result.diverged
    n = result.n_joints
    names = result.meta.get("joint_names") or [f"joint{j + 1}" for j in range(n)]
    fig, axes = plt.subplots(len(metrics), n, figsize=(3.2 * n, 2.4 * len(metrics)), squeeze=False)
    for r, m in enumerate(metrics):
        text, k, unit = _metric_label(m, degrees)
        vals = k * result.metrics[m][keep]
        for j in range(n):
            x = vals[:, j]
            x = x[np.isfinite(x)]
            a = axes[r, j]
            if x.size:
                a.hist(x, bins=bins, color="C0", alpha=0.8, label="plants")
                lines = zip(
                    np.percentile(x, [5, 50, 95]),
                    (":", "-", "--"),
                    ("5 %", "median", "95 %"),
                    strict=True,
                )
                for p, style, name in lines:
                    a.axvline(p, color="C1", ls=style, lw=1.2, label=name)
            else:
                a.text(
                    0.5,
                    0.5,
                    "no finite values",
                    ha="center",
                    va="center",
                    transform=a.transAxes,
                    fontsize=8,
                )
            a.set_title(f"{text}, {names[j]}", fontsize=9)
            a.set_xlabel(f"{text} ({unit})" if unit else text, fontsize=8)
            a.set_ylabel("plants", fontsize=8)
            a.grid(True, alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        axes[0, -1].legend(handles, labels, fontsize=7, loc="upper right")
    fig.suptitle(f"Metrics over {int(keep.sum())} plants (percentile lines: 5 %, median, 95 %)")
    fig.tight_layout()
    return fig
