"""Figures of the tuned study: Pareto fronts per family and held-out costs with intervals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_fronts", "plot_held_out", "write_study_figures"]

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
    """Held-out cost difference of each schedule against tuned fixed gains, with intervals."""
    import matplotlib.pyplot as plt

    rows = []
    for set_name, entry in report["sets"].items():
        for fam, by_sampler in entry["paired_vs_fixed"].items():
            for sampler, pairs in by_sampler.items():
                p = pairs["cost"]
                pct = (100 * p[k] / p["base"] for k in ("mean", "low", "high"))
                rows.append((f"{fam}, {sampler}\n{set_name}", *pct))
    fig, ax = plt.subplots(figsize=(7.2, 0.8 + 0.6 * max(len(rows), 1)))
    for i, (_, m, lo, hi) in enumerate(rows):
        ax.errorbar(m, i, xerr=[[m - lo], [hi - m]], fmt="o", color="C0", capsize=4)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=8)
    ax.set_xlabel("held-out cost vs fixed gains of the same sampler (%), 95 % interval")
    ax.set_title("Negative: the schedule is better")
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    return fig


def write_study_figures(report: dict[str, Any], out: Path) -> list[Path]:
    """Write the fronts of every set and the held-out figure as PNG files; return the paths."""
    import matplotlib.pyplot as plt

    paths = []
    for set_name in report["sets"]:
        ys = ["variation_rate"] + (["noise_torque"] if set_name != "nominal" else [])
        for y in ys:
            fig = plot_fronts(report, set_name, y)
            p = Path(out) / f"front_{set_name}_{y}.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(p)
    fig = plot_held_out(report)
    p = Path(out) / "held_out.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
