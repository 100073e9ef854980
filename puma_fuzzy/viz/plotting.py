"""Matplotlib figures of simulation results; every function returns the Figure.

- :func:`plot_figure3`: the paper's Figure 3 layout, one column per joint ("segment"):
  top q_d and q, bottom the error e with the settling band, all controllers overlaid
  (degrees by default).
- :func:`plot_gains`: Kp(t), Kv(t) per joint.
- :func:`plot_torques`: tau(t) per joint, with the effort limits when given.
- :func:`plot_settling`: settling time per joint and controller of one comparison scenario.

Figures are made with ``plt.figure()``, so pyplot manages them: they show in a notebook
(inline backend) and with ``plt.show()``. Scripts that make many figures should
``plt.close(fig)`` after saving. Each figure's title names the scenario of its runs
(``result.meta["scenario"]``), and the time window is chosen from the runs
(:func:`auto_window`) unless ``t_max`` is given.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigurationError
from ..results.metrics import DEFAULT_BAND

__all__ = ["auto_window", "plot_figure3", "plot_gains", "plot_settling", "plot_torques"]

_STYLES = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1))]
_BAND_COLOUR = "gold"  # the settling band (controllers take C0, C1, ...: not this one)
_LIMIT_COLOUR = "0.15"  # effort-limit lines: near-black, dashed
_MIN_WINDOW = 2.0  # s: the shortest automatic time window
_AFTER_DISTURBANCE = 2.0  # s shown after a disturbance starts


def _figure(**kwargs: Any) -> Figure:
    """Make a pyplot-managed figure (shown by inline backends and ``plt.show()``)."""
    import matplotlib.pyplot as plt

    return plt.figure(**kwargs)


def _scenario_name(runs: Mapping[str, Any]) -> str | None:
    names = {str(r.meta["scenario"]) for r in runs.values() if r.meta.get("scenario")}
    return next(iter(names)) if len(names) == 1 else None


def _with_scenario(text: str, runs: Mapping[str, Any]) -> str:
    name = _scenario_name(runs)
    return f"Scenario '{name}': {text}" if name else text


def _disturbance_onset(runs: Mapping[str, Any]) -> float | None:
    """Earliest time (s) an external torque acts in any run, None without one."""
    onsets = []
    for r in runs.values():
        on = np.nonzero(np.any(np.asarray(r.tau_ext) != 0.0, axis=1))[0]
        if on.size:
            onsets.append(float(r.t[on[0]]))
    return min(onsets) if onsets else None


def auto_window(results: Any, band: float = DEFAULT_BAND) -> float:
    """Return the end (s) of the time window worth showing for ``results``.

    The window ends at the latest of: 2 s; when an external torque acts (``tau_ext``
    non-zero), its onset + 2 s; otherwise 1.25 x the latest time any joint of any run is
    outside the settling ``band`` (rad) after the start, or the whole run if a run never
    settles. It never passes the shortest run's end.
    """
    runs = _as_mapping(results)
    t_end = min(float(r.t[-1]) for r in runs.values())
    ends = [_MIN_WINDOW]
    onset = _disturbance_onset(runs)
    if onset is not None:
        ends.append(onset + _AFTER_DISTURBANCE)
    else:
        for r in runs.values():
            out = np.nonzero(np.any(np.abs(r.e) > band, axis=1))[0]
            if out.size:
                last = int(out[-1])
                ends.append(t_end if last == r.t.size - 1 else 1.25 * float(r.t[last]))
    return float(min(t_end, max(ends)))


def _resolve_window(runs: Mapping[str, Any], t_max: Any, band: float) -> float | None:
    if isinstance(t_max, str):
        if t_max != "auto":
            raise ConfigurationError(
                f"t_max must be a time (s), None (whole run) or 'auto'; got {t_max!r}"
            )
        return auto_window(runs, band)
    return None if t_max is None else float(t_max)


def _window_note(runs: Mapping[str, Any], t_max: float | None) -> str:
    if t_max is None or t_max >= min(float(r.t[-1]) for r in runs.values()):
        return ""
    return f" (first {t_max:.3g} s)"


def _as_mapping(results: Any) -> dict[str, Any]:
    if isinstance(results, Mapping):
        out = dict(results)
    elif hasattr(results, "q") and hasattr(results, "t"):
        out = {str(results.meta.get("controller", "run")): results}
    elif isinstance(results, Sequence):
        out = {}
        for r in results:
            label = str(r.meta.get("controller", f"run {len(out) + 1}"))
            out[label] = r
    else:
        raise ConfigurationError(
            f"results must be a SimulationResult, a list of them or a dict label -> result; "
            f"got {type(results).__name__}"
        )
    if not out:
        raise ConfigurationError("results is empty; pass at least one SimulationResult")
    return out


def _joints(first: Any, joints: Any) -> list[int]:
    n = first.n_joints
    js = list(range(n)) if joints is None else [int(j) for j in joints]
    bad = [j for j in js if not 0 <= j < n]
    if bad:
        raise ConfigurationError(
            f"joints {bad} out of range: the results have {n} joints (0..{n - 1})"
        )
    return js


def _scale(units: str) -> tuple[float, str]:
    if units == "deg":
        return 180.0 / np.pi, "deg"
    if units == "rad":
        return 1.0, "rad"
    raise ConfigurationError(f"units must be 'deg' or 'rad'; got {units!r}")


def _window(t: np.ndarray, t_max: float | None) -> np.ndarray:
    return np.ones(t.size, bool) if t_max is None else t <= t_max


def plot_figure3(
    results: Any,
    *,
    joints: Any = None,
    units: str = "deg",
    t_max: Any = "auto",
    title: str | None = None,
    band: float = DEFAULT_BAND,
) -> Figure:
    """Paper Figure 3 layout: per joint, q_d vs q (top) and the error q_d - q (bottom).

    The error panels shade the settling band +-``band`` that the settling time refers to.

    Args:
        results: dict label -> SimulationResult (e.g. {"CTC": ..., "FLC": ...}), or a list.
        joints: indices to show (default all).
        units: "deg" or "rad" for the axes.
        t_max: show t <= t_max only (s); "auto" (default) chooses it with
            :func:`auto_window`; None shows the whole run.
        title: figure title (default: the scenario and what is shown).
        band: settling band (rad), 0.1 deg by default.

    """
    runs = _as_mapping(results)
    first = next(iter(runs.values()))
    js = _joints(first, joints)
    k, unit = _scale(units)
    t_max = _resolve_window(runs, t_max, band)
    onset = _disturbance_onset(runs)
    fig = _figure(figsize=(4.2 * len(js), 6.0), layout="constrained")
    axes = fig.subplots(2, len(js), squeeze=False, sharex=True)
    for c, j in enumerate(js):
        ax_q, ax_e = axes[0, c], axes[1, c]
        w = _window(first.t, t_max)
        ax_q.plot(first.t[w], k * first.q_d[w, j], color="k", lw=2.2, alpha=0.35, label="$q_d$")
        for i, (label, r) in enumerate(runs.items()):
            w = _window(r.t, t_max)
            ls = _STYLES[i % len(_STYLES)]
            ax_q.plot(r.t[w], k * r.q[w, j], ls=ls, lw=1.2, label=f"q, {label}")
            ax_e.plot(r.t[w], k * r.e[w, j], ls=ls, lw=1.2, label=label)
        name = first.joint_names[j]
        ax_q.set_title(f"Fig. 3({'abcdefgh'[j]}) segment {j + 1} ({name})")
        ax_q.set_ylabel(f"position ({unit})")
        ax_e.set_ylabel(f"error $q_d - q$ ({unit})")
        ax_e.axhline(0.0, color="0.6", lw=0.6)
        ax_e.axhspan(
            -k * band,
            k * band,
            color=_BAND_COLOUR,
            alpha=0.25,
            lw=0,
            label=f"settling band $\\pm${k * band:.2g} {unit}",
        )
        if onset is not None and (t_max is None or onset <= t_max):
            ax_e.axvline(
                onset, color="0.3", ls=":", lw=1.0, label=f"disturbance from {onset:.3g} s"
            )
        ax_e.set_xlabel("t (s)")
        ax_q.set_xlabel("t (s)")
        ax_q.grid(alpha=0.3)
        ax_e.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    axes[1, 0].legend(fontsize=8, loc="best")
    if title is None:
        title = _with_scenario("desired and actual joint positions, tracking error", runs)
        title += _window_note(runs, t_max)
    if title:
        fig.suptitle(title)
    return fig


def plot_gains(
    results: Any, *, joints: Any = None, t_max: Any = "auto", title: str | None = None
) -> Figure:
    """Kp(t) (top, 1/s^2) and Kv(t) (bottom, 1/s) per joint, all results overlaid.

    ``t_max``: end of the time window (s), "auto" (:func:`auto_window`) or None (whole run).
    """
    runs = _as_mapping(results)
    first = next(iter(runs.values()))
    js = _joints(first, joints)
    t_max = _resolve_window(runs, t_max, DEFAULT_BAND)
    fig = _figure(figsize=(4.2 * len(js), 5.5), layout="constrained")
    axes = fig.subplots(2, len(js), squeeze=False, sharex=True)
    for c, j in enumerate(js):
        for i, (label, r) in enumerate(runs.items()):
            w = _window(r.t, t_max)
            ls = _STYLES[i % len(_STYLES)]
            axes[0, c].plot(r.t[w], r.Kp[w, j], ls=ls, label=label)
            axes[1, c].plot(r.t[w], r.Kv[w, j], ls=ls, label=label)
        axes[0, c].set_title(f"joint {j + 1} ({first.joint_names[j]})")
        axes[0, c].set_ylabel("$K_p$ (1/s$^2$)")
        axes[1, c].set_ylabel("$K_v$ (1/s)")
        axes[0, c].set_xlabel("t (s)")
        axes[1, c].set_xlabel("t (s)")
        axes[0, c].grid(alpha=0.3)
        axes[1, c].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    if title is None:
        title = _with_scenario("scheduled gains", runs) + _window_note(runs, t_max)
    if title:
        fig.suptitle(title)
    return fig


def plot_torques(
    results: Any,
    *,
    joints: Any = None,
    t_max: Any = "auto",
    tau_max: Any = None,
    title: str | None = None,
) -> Figure:
    """tau(t) per joint (N m), all results overlaid; dashed lines at +-tau_max if given.

    ``t_max``: end of the time window (s), "auto" (:func:`auto_window`) or None (whole run).
    The effort-limit lines are near-black (no controller's colour) and in the legend.
    """
    runs = _as_mapping(results)
    first = next(iter(runs.values()))
    js = _joints(first, joints)
    t_max = _resolve_window(runs, t_max, DEFAULT_BAND)
    fig = _figure(figsize=(4.2 * len(js), 3.6), layout="constrained")
    axes = fig.subplots(1, len(js), squeeze=False)[0]
    lim = (
        None if tau_max is None else np.broadcast_to(np.asarray(tau_max, float), (first.n_joints,))
    )
    for c, j in enumerate(js):
        ax = axes[c]
        for i, (label, r) in enumerate(runs.items()):
            w = _window(r.t, t_max)
            ax.plot(r.t[w], r.tau[w, j], ls=_STYLES[i % len(_STYLES)], lw=1.0, label=label)
        if lim is not None and np.isfinite(lim[j]):
            limit = [
                ax.axhline(
                    s * lim[j],
                    color=_LIMIT_COLOUR,
                    ls=(0, (4, 2)),
                    lw=1.0,
                    label=f"effort limit $\\pm${lim[j]:.4g} N m" if s == 1 else None,
                )
                for s in (1, -1)
            ]
            if c > 0:  # the first panel's legend names the controllers and its limit
                ax.legend(handles=limit[:1], fontsize=8)
        ax.set_title(f"joint {j + 1} ({first.joint_names[j]})")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(r"$\tau$ (N m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if title is None:
        title = _with_scenario("joint torques", runs) + _window_note(runs, t_max)
    if title:
        fig.suptitle(title)
    return fig


def plot_settling(comparison: Any, scenario: str) -> Figure:
    """Draw bars of the settling time per joint for every controller of ``scenario``.

    "Never" is drawn hatched at the run length; the legend gives each controller's peak
    torque, the largest peak |tau| over its joints.
    """
    rows = [r for r in comparison.rows if r.scenario == scenario]
    if not rows:
        raise ConfigurationError(f"no rows for scenario {scenario!r} in this comparison")
    n = len(rows[0].metrics.settling_time)
    t_final = comparison.scenarios[scenario].t_final
    fig = _figure(figsize=(7.5, 4.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(rows)
    x = np.arange(n)
    for i, r in enumerate(rows):
        ts = np.asarray(r.metrics.settling_time, float)
        never = ~np.isfinite(ts)
        h = np.where(never, t_final, ts)
        peak = float(np.max(r.metrics.peak_torque))
        bars = ax.bar(
            x + (i - (len(rows) - 1) / 2) * width,
            h,
            width,
            label=f"{r.label} (peak {peak:.0f} N m)",
        )
        for b, nv in zip(bars, never, strict=True):
            if nv:
                b.set_hatch("//")
                b.set_alpha(0.4)
    ax.set_xticks(x, [f"joint {j + 1}" for j in range(n)])
    band = np.rad2deg(rows[0].metrics.band[0])
    ax.set_ylabel(f"settling time to $\\pm${band:.2g} deg (s)")
    ax.set_title(
        f"Scenario '{scenario}': settling time per joint (hatched: never settles "
        f"within {t_final:g} s)"
    )
    ax.legend(
        fontsize=7,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.08),
        ncol=2,
        title="peak = largest |$\\tau$| over the joints and the run",
        title_fontsize=7,
    )
    ax.grid(axis="y", alpha=0.3)
    return fig
