"""Print the tables of docs/study.md from a study.json (every number in them comes from it).

python docs/study_tables.py study/study.json
"""

from __future__ import annotations

import json
import sys


def pct(p: dict) -> str:
    """'+x.x % [lo, hi]' of a paired comparison, in % of its base."""
    m, lo, hi = (100 * p[k] / p["base"] for k in ("mean", "low", "high"))
    return f"{m:+.1f} % [{lo:+.1f}, {hi:+.1f}]"


def main(path: str) -> None:
    """Print the settings, held-out table, sampler agreement, winners and sweep."""
    from puma_fuzzy.studies.study import outcome

    rep = json.loads(open(path).read())
    s = rep["settings"]
    print(f"seconds {rep['seconds']:.0f}; n_trials {s['n_trials']}, front_trials "
          f"{s['front_trials']}, batch {s['batch_size']}, held_out_plants "
          f"{s['held_out_plants']}")  # fmt: skip
    smp = s["samplers"]
    print("\n| arm | set | family | " + " | ".join(f"held out, {x}" for x in smp)
          + " | " + " | ".join(f"vs fixed, {x}" for x in smp) + " | verdict |")  # fmt: skip
    print("|" + " --- |" * (4 + 2 * len(smp)))
    for arm, a in rep["arms"].items():
        for name, e in a["sets"].items():
            n = e["paired_vs_fixed"][next(iter(e["paired_vs_fixed"]))][smp[0]]["cost"]["n"]
            pad = " |" * (2 * len(smp))
            print(f"| {arm} | {name} ({n} runs) | classical CTC (untuned) | "
                  f"{e['classical_held_out']['cost_mean']:.3f} |{pad}")  # fmt: skip
            print(f"| {arm} | {name} | paper's fuzzy CTC (untuned) | "
                  f"{e['paper_fuzzy_held_out']['cost_mean']:.3f} |{pad}")  # fmt: skip
            for fam in e["held_out"][smp[0]]:
                tuned = {r["sampler"]: r["best_value"] for r in e["families"][fam]["runs"]
                         if r["lambda"] == e["middle_lambda"]}  # fmt: skip
                cells = [f"{e['held_out'][x][fam]['cost_mean']:.3f} ({tuned[x]:.3f})" for x in smp]
                vs = e["paired_vs_fixed"].get(fam)
                cmp = [pct(vs[x]["cost"]) for x in smp] if vs else [""] * len(smp)
                word = outcome(vs) if vs else ""
                print(f"| {arm} | {name} | {fam} | " + " | ".join(cells + cmp) + f" | {word} |")
    print("\nHeld-out runs a winner fails (cost > 3 x the fixed gains' on the same run):")
    for arm, a in rep["arms"].items():
        for name, e in a["sets"].items():
            for x in smp:
                ho = e["held_out"][x]
                base = [c for c in ho[next(iter(ho))]["cost"]]
                for fam, ev in ho.items():
                    ratio = sorted(c / b for c, b in zip(ev["cost"], base, strict=True))
                    bad = sum(r > 3 for r in ratio)
                    if bad:
                        print(f"  {arm} {name} {x} {fam}: {bad} of {len(ratio)}")
    print("\nSampler agreement (held-out cost, first sampler's winner minus second's):")
    for arm, a in rep["arms"].items():
        for name, e in a["sets"].items():
            for fam, p in e["paired_samplers"].items():
                print(f"  {arm} {name} {fam}: {pct(p)}")
    print("\nConvergence (best cost after 1/4, 1/2, all candidates, middle lambda):")
    for arm, a in rep["arms"].items():
        for name, e in a["sets"].items():
            for fam, by in e["convergence"].items():
                parts = []
                for x, b in by.items():
                    k = len(b)
                    parts.append(f"{x} {b[k // 4 - 1]:.3f}/{b[k // 2 - 1]:.3f}/{b[-1]:.3f}")
                print(f"  {arm} {name} {fam}: " + "; ".join(parts))
    print("\nWinners at the middle lambda, mismatch_noise:")
    for arm, a in rep["arms"].items():
        e = a["sets"]["mismatch_noise"]
        for fam, d in e["families"].items():
            for r in d["runs"]:
                if r["lambda"] == e["middle_lambda"]:
                    bp = {}
                    for k, x in r["best_params"].items():
                        bp[k] = [float(f"{v:.3g}") for v in x] if len(set(x)) > 1 else x[0]
                    print(f"  {arm} {fam} {r['sampler']}: {bp}")
    print("\nSweep (best schedule vs fixed; sliding mode vs fixed):")
    for arm, a in rep["arms"].items():
        sw = a.get("sweep")
        if not sw:
            continue
        print(f"  {arm}: best schedule {sw['best_schedule']}")
        for factor, pts in sw["factors"].items():
            for p in pts:
                print(f"    {factor}={p['value']:g}: schedule {pct(p['schedule_vs_fixed'])}; "
                      f"sliding mode {pct(p['sliding_mode_vs_fixed'])}; fixed cost "
                      f"{p['fixed_cost']:.3f}")  # fmt: skip
    print("\nVerdict:", rep["verdict"])


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "study/study.json")
