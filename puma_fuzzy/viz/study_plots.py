"""Figures of tuning: one run's trials and front, one evaluation, the study's fronts and costs.

- :func:`plot_tuning_front`: every trial of a :class:`~puma_fuzzy.studies.tune.TuningResult`
  in two cost terms, its non-dominated front and the winner (``TuningResult.plot_front``);
- :func:`plot_evaluation`: cost and terms per condition of an
  :class:`~puma_fuzzy.studies.tune.Evaluation` (``Evaluation.plot``);
- :func:`plot_fronts`, :func:`plot_held_out`: the tuned study's report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "TERM_LABELS",
    "plot_evaluation",
    "plot_fronts",
    "plot_held_out",
    "plot_tuning_front",
    "write_study_figures",
]

TERM_LABELS: dict[str, tuple[str, str]] = {
    "ise": ("integral of squared error (ISE)", "rad^2 s"),
    "iae": ("integral of |error| (IAE)", "rad s"),
    "rms_error": ("RMS tracking error", "rad"),
    "rms_torque": ("RMS torque", "N m"),
    "variation_rate": ("torque variation rate", "N m/s"),
    "noise_torque": ("torque added by the measurement", "N m"),
    "settling_time": ("settling time", "s"),
    "peak_torque": ("peak |torque|", "N m"),
}
"""Cost term -> (plain-words name, SI unit) for axis labels (:mod:`~puma_fuzzy.studies.cost`)."""


def _term_label(term: str, summed: bool = True) -> str:
    name, unit = TERM_LABELS.get(term, (term, ""))
    where = ", summed over the joints" if summed else ""
    return f"{name}{where} ({unit})" if unit else f"{name}{where}"


def plot_tuning_front(result: Any, x: str = "ise", y: str = "variation_rate") -> Any:
    """Every trial of a tuning run in (``x``, ``y``), the non-dominated front and the winner.

    Feasible trials are dots, infeasible ones crosses; the front
    (:meth:`~puma_fuzzy.studies.tune.TuningResult.front`, both terms minimised) is a step
    line; the best candidate (lowest cost) is a star. Axes are logarithmic when every value
    shown is positive. Returns the Figure.
    """
    import matplotlib.pyplot as plt

    front = result.front(x, y)  # checks the term names
    fig, ax = plt.subplots(figsize=(6.4, 4.6), layout="constrained")
    ok = np.array([[t["terms"][x], t["terms"][y]] for t in result.trials if t["feasible"]])
    bad = np.array([[t["terms"][x], t["terms"][y]] for t in result.trials if not t["feasible"]])
    bad = bad[np.isfinite(bad).all(axis=1)] if bad.size else bad
    if ok.size:
        ax.plot(ok[:, 0], ok[:, 1], "o", color="0.55", ms=4, alpha=0.7,
                label=f"feasible trials ({len(ok)})")  # fmt: skip
    if bad.size:
        ax.plot(bad[:, 0], bad[:, 1], "x", color="C3", ms=5, alpha=0.7,
                label=f"infeasible trials ({len(bad)})")  # fmt: skip
    if front:
        pts = np.array([[t["terms"][x], t["terms"][y]] for t in front])
        ax.step(pts[:, 0], pts[:, 1], where="post", color="C0", lw=1.5,
                label=f"non-dominated front ({len(front)})")  # fmt: skip
        ax.plot(pts[:, 0], pts[:, 1], "o", color="C0", ms=5)
    feasible = [t for t in result.trials if t["feasible"]]
    if feasible:
        best = min(feasible, key=lambda t: t["value"])
        ax.plot(best["terms"][x], best["terms"][y], "*", color="C1", ms=14, mec="k",
                label=f"best: cost {best['value']:.4g}")  # fmt: skip
    shown = np.vstack([a for a in (ok, bad) if a.size]) if (ok.size or bad.size) else ok
    if shown.size and (shown > 0).all():
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel(_term_label(x))
    ax.set_ylabel(_term_label(y))
    sampler = result.settings.get("sampler")
    how = f", {sampler}" if sampler else ""
    ax.set_title(f"Tuning '{result.family}': {len(result.trials)} trials{how}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_evaluation(evaluation: Any, terms: Any = None) -> Any:
    """Cost and terms of one controller per condition (bars), the mean as a dashed line.

    ``terms``: the terms to show (default: every term that is not zero on all conditions).
    Diverged conditions are hatched red. Returns the Figure.
    """
    import matplotlib.pyplot as plt

    from ..errors import ConfigurationError

    if terms is None:
        names = [k for k, v in evaluation.terms.items() if np.any(np.asarray(v) != 0)]
    else:
        names = [str(k) for k in terms]
        unknown = [k for k in names if k not in evaluation.terms]
        if unknown:
            raise ConfigurationError(
                f"unknown terms {unknown}; this evaluation has {sorted(evaluation.terms)}"
            )
    panels = [("cost", np.asarray(evaluation.cost), "cost of the condition alone")]
    panels += [(k, np.asarray(evaluation.terms[k]), _term_label(k)) for k in names]
    n_cols = min(3, len(panels))
    n_rows = -(-len(panels) // n_cols)
    fig = plt.figure(figsize=(4.2 * n_cols, 3.0 * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, n_cols, squeeze=False).ravel()
    diverged = np.asarray(evaluation.diverged, dtype=bool)
    x = np.arange(diverged.size)
    for ax, (key, values, label) in zip(axes, panels, strict=False):
        bars = ax.bar(x, np.where(np.isfinite(values), values, 0.0), color="C0")
        for b, d in zip(bars, diverged, strict=True):
            if d:
                b.set_hatch("//")
                b.set_color("C3")
        mean = float(np.mean(values[np.isfinite(values)])) if np.isfinite(values).any() else 0
        ax.axhline(mean, color="k", ls="--", lw=1.0, label=f"mean {mean:.4g}")
        ax.set_title(key if key != "cost" else "cost per condition", fontsize=10)
        ax.set_ylabel(label, fontsize=8)
        ax.set_xlabel("condition", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    state = "feasible" if evaluation.feasible else "infeasible"
    n_div = int(diverged.sum())
    fig.suptitle(
        f"Evaluation on '{evaluation.label}': {diverged.size} conditions, mean cost "
        f"{float(np.mean(evaluation.cost)):.4g}, {state}"
        + (f", {n_div} diverged (hatched)" if n_div else "")
    )
    return fig


_LABELS = {
    "ise": ("ISE, relative to the classical CTC", None),
    "variation_rate": ("torque variation rate (N m/s), all joints", None),
    "noise_torque": ("measurement-induced RMS torque (N m), all joints", None),
}


def plot_fronts(report: dict[str, Any], set_name: str, y: str = "variation_rate") -> Any:
    """Non-dominated (ISE, ``y``) trials of every family on one condition set; the Figure.

    ISE is shown relative to the classical CTC's on the same conditions (1 = as good as it).
    """
    import matplotlib.pyplot as plt

    entry = report["sets"][set_name]
    scale = entry["scales"]["ise"]
    key = "front_variation" if y == "variation_rate" else "front_noise"
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for i, (fam, data) in enumerate(entry["families"].items()):
        pts = np.array([[p["ise"] / scale, p[y]] for p in data[key] if p[y] > 0])
        if pts.size:
            ax.step(pts[:, 0], pts[:, 1], where="post", color=f"C{i}", alpha=0.6)
            ax.plot(pts[:, 0], pts[:, 1], "o", color=f"C{i}", label=fam, ms=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(_LABELS["ise"][0])
    ax.set_ylabel(_LABELS[y][0])
    ax.set_title(f"Pareto fronts, {set_name.replace('_', ' + ')}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_held_out(report: dict[str, Any]) -> Any:
    """Held-out cost difference of each family against tuned fixed gains, with intervals."""
    import matplotlib.pyplot as plt

    rows = []
    for set_name, entry in report["sets"].items():
        for fam, by_sampler in entry["paired_vs_fixed"].items():
            for sampler, pairs in by_sampler.items():
                p = pairs["cost"]
                pct = (100 * p[k] / p["base"] for k in ("mean", "low", "high"))
                rows.append((f"{fam}, {sampler}\n{set_name}", *pct))
    fig, ax = plt.subplots(figsize=(7.2, 0.8 + 0.6 * max(len(rows), 1)))
    clip = 100.0  # %: a winner that fails on some held-out runs is drawn at the edge
    for i, (_, m, lo, hi) in enumerate(rows):
        if abs(m) > clip:
            ax.plot(np.sign(m) * clip, i, ">" if m > 0 else "<", color="C3")
            ax.annotate(f"{m:+.0f} %", (np.sign(m) * clip, i), textcoords="offset points",
                        xytext=(-40 if m > 0 else 8, 6), fontsize=7, color="C3")  # fmt: skip
            continue
        lo, hi = max(lo, -clip), min(hi, clip)
        ax.errorbar(m, i, xerr=[[m - lo], [hi - m]], fmt="o", color="C0", capsize=4)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=8)
    ax.set_xlabel("held-out cost vs fixed gains of the same sampler (%), 95 % interval")
    ax.set_title("Negative: the family is better than tuned fixed gains")
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    return fig


def plot_convergence(report: dict[str, Any]) -> Any:
    """Best cost against the number of candidates, per arm, set, family and sampler.

    One panel per (arm, condition set); the cost is the middle lambda's, relative to the
    classical CTC's ISE (the first candidate of every family). Returns the Figure.
    """
    import matplotlib.pyplot as plt

    panels = [(arm, name, entry) for arm, a in report["arms"].items()
              for name, entry in a["sets"].items()]  # fmt: skip
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(4.2 * max(len(panels), 1), 3.8),
                             squeeze=False)  # fmt: skip
    batch = int(report["settings"]["batch_size"])
    styles = ["-", "--", ":", "-."]
    for ax, (arm, name, entry) in zip(axes[0], panels, strict=False):
        for i, (fam, by_sampler) in enumerate(entry["convergence"].items()):
            for j, (sampler, best) in enumerate(by_sampler.items()):
                x = batch * (1 + np.arange(len(best)))
                ax.plot(x, best, styles[j % 4], color=f"C{i}", label=f"{fam}, {sampler}")
        from matplotlib.ticker import NullFormatter, ScalarFormatter

        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("candidates")
        ax.set_title(f"{arm}, {name.replace('_', ' + ')}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("best tuning cost (middle lambda)")
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    return fig


_SWEEP_UNITS = {"std_q": 1e6}  # rad -> urad on the axis
_SWEEP_LABELS = {
    "counts_per_rev": "encoder counts per revolution",
    "std_q": "position noise std (urad)",
    "velocity_cutoff": "velocity filter cut-off (Hz)",
    "mismatch": "mismatch size (x the study's spread)",
}


def plot_sweep(report: dict[str, Any]) -> Any:
    """Held-out cost of the best schedule (and sliding mode) vs tuned fixed gains, per factor.

    One panel per factor of the sweep, one line per arm; 95 % paired intervals. Returns the
    Figure (None when no arm has a sweep).
    """
    import matplotlib.pyplot as plt

    arms = {a: r["sweep"] for a, r in report["arms"].items() if "sweep" in r}
    if not arms:
        return None
    factors = list(next(iter(arms.values()))["factors"])
    fig, axes = plt.subplots(1, len(factors), figsize=(4.0 * len(factors), 3.8), squeeze=False)
    for ax, factor in zip(axes[0], factors, strict=True):
        for i, (arm, sw) in enumerate(arms.items()):
            pts = sw["factors"][factor]
            x = np.array([p["value"] for p in pts]) * _SWEEP_UNITS.get(factor, 1.0)
            for key, style, what in (("schedule_vs_fixed", "o-", "best schedule"),
                                     ("sliding_mode_vs_fixed", "s--", "sliding mode")):  # fmt: skip
                m, lo, hi = (np.array([100 * p[key][k] / p[key]["base"] for p in pts])
                             for k in ("mean", "low", "high"))  # fmt: skip
                c = f"C{2 * i + int(key.startswith('sliding'))}"
                ax.errorbar(x, m, yerr=[m - lo, hi - m], fmt=style, color=c, capsize=3, ms=4,
                            label=f"{arm}: {what}")  # fmt: skip
        if factor == "counts_per_rev":
            ax.set_xscale("log", base=2)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(_SWEEP_LABELS.get(factor, factor))
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("held-out cost vs tuned fixed gains (%)")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("Where scheduling pays: negative is better than tuned fixed gains", fontsize=10)
    fig.tight_layout()
    return fig


def write_study_figures(report: dict[str, Any], out: Path) -> list[Path]:
    """Write every arm's fronts and held-out figure, the convergence and the sweep as PNGs.

    Returns the paths written.
    """
    import matplotlib.pyplot as plt

    paths = []

    def save(fig: Any, name: str) -> None:
        if fig is None:
            return
        p = Path(out) / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    for arm, arm_report in report["arms"].items():
        for set_name in arm_report["sets"]:
            ys = ["variation_rate"] + (["noise_torque"] if set_name != "nominal" else [])
            for y in ys:
                save(plot_fronts(arm_report, set_name, y), f"{arm}_front_{set_name}_{y}.png")
        save(plot_held_out(arm_report), f"{arm}_held_out.png")
    save(plot_convergence(report), "convergence.png")
    save(plot_sweep(report), "sweep.png")
    return paths
