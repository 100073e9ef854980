"""The notebook gain explorer: time from a slider change to the new figure and metrics.

    python benchmarks/bench_explorer.py [--changes N] [--json FILE]

A change re-runs the classical CTC and the fuzzy CTC (2 s at 1 ms, the compiled step),
computes their metrics, updates the lines of the 12 panels and encodes the PNG the widget
shows. Most changes redraw only the lines over a saved background; a change that moves the
range of a position or error panel redraws that panel alone in its cell of the figure, or
pastes it from an earlier rendering of the same range; a new time window (the disturbance
scenario) redraws the whole figure. Two sequences, seeded:

- drag: one slider at a time in small steps (what a person does), every slider in turn;
- jump: every change a random slider to a random value in its range;
- swing: every change a random gain or plant slider to near one end of its range, the
  other end next time (most of these change the error panels' ranges: the rescale path).

Prints the machine's load (os.getloadavg(), before and after: the 2 cores are shared), then
per sequence and over both the median and the 90th percentile of the redraw time of the
changes that redrew only lines and of those that rescaled panels (how many of those drew a
panel, how many pasted all), and the split into runs / metrics / figure. The issue's target:
within 100 ms on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import numpy as np

import puma_fuzzy as pf
from puma_fuzzy.viz.explorer import PARAMETERS


def _values(name: str, rng: np.random.Generator, k: int) -> list[float]:
    p = PARAMETERS[name]
    if p.log:
        lo, hi = math.log10(p.low), math.log10(p.high)
        centre = math.log10(p.default) if p.default > 0 else 0.5 * (lo + hi)
        steps = centre + 0.03 * (hi - lo) * np.arange(1, k + 1)
        return [float(10 ** min(hi, x)) for x in steps]
    start = p.default
    return [float(min(p.high, start + (i + 1) * (p.high - p.low) / 40)) for i in range(k)]


def _stats(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0, "median_ms": math.nan, "p90_ms": math.nan}
    return {
        "n": len(xs),
        "median_ms": 1e3 * statistics.median(xs),
        "p90_ms": 1e3 * float(np.percentile(xs, 90)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=40, help="changes per sequence")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    ex = pf.viz.explore()
    print(f"explorer built in {time.perf_counter() - t0:.2f} s (numba compiles once per machine)")
    for v in (0.2, 0.1):  # warm up every path (compile, first full draw)
        ex.set(G1=v)
    rng = np.random.default_rng(0)
    names = [n for n in PARAMETERS if n not in ("mass_scale", "payload")] + ["mass_scale"]
    records: dict[str, list[tuple[float, dict]]] = {"drag": [], "jump": [], "swing": []}
    per = max(1, args.changes // len(names))
    for name in names:  # drag
        for v in _values(name, rng, per):
            ex.sliders[name].value = v
            records["drag"].append((ex.last_redraw, dict(ex.timings)))
        ex.reset()
        ex.set(mass_scale=1.0, payload=0.0)
    for _ in range(args.changes):  # jump
        name = str(rng.choice(list(PARAMETERS)))
        p = PARAMETERS[name]
        if p.log:
            v = float(10 ** rng.uniform(math.log10(p.low), math.log10(p.high)))
        else:
            v = float(rng.uniform(p.low, p.high))
        ex.sliders[name].value = v
        records["jump"].append((ex.last_redraw, dict(ex.timings)))
    ex.reset()
    ex.set(mass_scale=1.0, payload=0.0)
    swing = ["Kp", "Kv", "Kp_max", "Kv_max", "G1", "mass_scale", "payload"]
    for i in range(args.changes):  # swing
        name = str(rng.choice(swing))
        p = PARAMETERS[name]
        u = rng.uniform(0.0, 0.15) if i % 2 else rng.uniform(0.85, 1.0)
        if p.log:
            v = float(10 ** (math.log10(p.low) + u * (math.log10(p.high) - math.log10(p.low))))
        else:
            v = float(p.low + u * (p.high - p.low))
        ex.sliders[name].value = v
        records["swing"].append((ex.last_redraw, dict(ex.timings)))
    records["all"] = records["drag"] + records["jump"] + records["swing"]
    load_after = os.getloadavg()
    print(
        f"load average (1, 5, 15 min): before {', '.join(f'{x:.2f}' for x in load_before)}; "
        f"after {', '.join(f'{x:.2f}' for x in load_after)} ({os.cpu_count()} cores)"
    )
    out: dict = {"loadavg_before": load_before, "loadavg_after": load_after}
    for seq, rec in records.items():
        kinds = {
            "lines_only": [t for t, tm in rec if not tm["full_draw"] and not tm["axes_redrawn"]],
            "rescaled": [t for t, tm in rec if not tm["full_draw"] and tm["axes_redrawn"]],
            "rescaled_drawn": [
                t for t, tm in rec if not tm["full_draw"] and tm["panels_drawn"]
            ],
            "rescaled_pasted": [
                t for t, tm in rec
                if not tm["full_draw"] and tm["axes_redrawn"] and not tm["panels_drawn"]
            ],
            "full": [t for t, tm in rec if tm["full_draw"]],
        }  # fmt: skip
        split = {
            k: 1e3 * statistics.median(tm[k] for _, tm in rec)
            for k in ("runs", "metrics", "figure")
        }
        s = {"all": _stats([t for t, _ in rec])} | {k: _stats(v) for k, v in kinds.items()}
        out[seq] = s | {"median_split_ms": split}

        def show(k: str, s: dict = s) -> str:
            return f"{s[k]['n']}: median {s[k]['median_ms']:.0f} ms, p90 {s[k]['p90_ms']:.0f} ms"

        print(
            f"{seq:>5}: all {show('all')} | lines only {show('lines_only')} | rescaled "
            f"{show('rescaled')} (a panel drawn {s['rescaled_drawn']['n']}, all pasted "
            f"{s['rescaled_pasted']['n']}) | whole figure {s['full']['n']} | split (median): "
            f"runs {split['runs']:.0f}, metrics {split['metrics']:.0f}, figure "
            f"{split['figure']:.0f} ms"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
