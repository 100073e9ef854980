"""Benchmark of the fuzzy engine and the paper's gain scheduler against its peers.

Run: ``python benchmarks/bench_fuzzy.py`` (about a minute). All peers are measured in
the same run; figures are medians of repeats. Two workloads:

1. One control step of the paper's scheduler: 3 joints x 2 gains = 6 evaluations, i.e.
   ``scheduler.gains(e, edot)`` for one state, against 6 scikit-fuzzy
   ControlSystemSimulation evaluations, 6 simpful Mamdani inferences and a careful
   plain-numpy version (201-point grid, all 6 at once).
2. A batch of 100,000 evaluations of the paper's system with the exact centroid, against
   a straightforward numpy grid implementation (201 points, chunks of 10,000) and
   scikit-fuzzy's array input (measured on 2,000 samples).

Both workloads are also run with ``tabulate=False`` (the general exact kernel instead of
the exact piecewise-rational table of one-input systems, see ``fuzzy/table.py``).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import time
import timeit
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

warnings.filterwarnings("ignore", category=DeprecationWarning)

import puma_fuzzy  # noqa: E402
from puma_fuzzy.fuzzy import PAPER_SETS  # noqa: E402

PEAKS = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
DEG = np.pi / 180


BEST: dict[str, float] = {}


def median_time(fn, number, repeat, label=None):
    """Median over ``repeat`` runs of the time of one call (s); the best run is kept too."""
    runs = np.array(timeit.repeat(fn, number=number, repeat=repeat)) / number
    if label:
        BEST[label] = float(runs.min())
    return float(np.median(runs))


# ---- peers ---------------------------------------------------------------------------
def skfuzzy_paper(n_grid=201):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    uni = np.linspace(-1, 1, n_grid)
    x = ctrl.Antecedent(uni, "x")
    u = ctrl.Consequent(uni, "u")
    for k, s in enumerate(PAPER_SETS):
        abc = [PEAKS[max(k - 1, 0)], PEAKS[k], PEAKS[min(k + 1, 4)]]
        x[s] = fuzz.trimf(uni, abc)
        u[s] = fuzz.trimf(uni, abc)
    return ctrl.ControlSystemSimulation(
        ctrl.ControlSystem([ctrl.Rule(x[s], u[s]) for s in PAPER_SETS]), cache=False
    )


def simpful_paper():
    import simpful as sf

    with contextlib.redirect_stdout(io.StringIO()):
        fs = sf.FuzzySystem(show_banner=False, verbose=False)
    for name in ("x", "u"):
        sets = []
        for k, s in enumerate(PAPER_SETS):
            a, b, c = PEAKS[max(k - 1, 0)], PEAKS[k], PEAKS[min(k + 1, 4)]
            sets.append(sf.TriangleFuzzySet(a, b, c, term=s))
        fs.add_linguistic_variable(name, sf.LinguisticVariable(sets, universe_of_discourse=[-1, 1]))
    fs.add_rules([f"IF (x IS {s}) THEN (u IS {s})" for s in PAPER_SETS])
    return fs


def numpy_grid_factory(n_grid=201):
    """Plain numpy Mamdani of the paper's system on a grid: memberships with np.interp."""
    y = np.linspace(-1, 1, n_grid)
    mu_out = np.maximum(0.0, 1.0 - np.abs(y[None, :] - PEAKS[:, None]) / 0.5)  # (5, G)

    def fis(x):  # x: (N,) in [-1, 1]
        W = np.maximum(0.0, 1.0 - np.abs(x[:, None] - PEAKS[None, :]) / 0.5)  # (N, 5)
        A = np.max(np.minimum(W[:, :, None], mu_out[None]), axis=1)  # (N, G)
        area = A.sum(axis=1) - 0.5 * (A[:, 0] + A[:, -1])
        mom = A @ y - 0.5 * (A[:, 0] * y[0] + A[:, -1] * y[-1])
        return mom / area

    return fis


def numpy_step_factory():
    """A careful plain-numpy scheduler step (6 evaluations at once, 201-point grid)."""
    fis = numpy_grid_factory(201)
    G1 = np.full(3, 1 / (10 * DEG))
    G2 = np.full(3, 1 / (60 * DEG))
    kmin = np.array([300.0, 300, 300, 35, 35, 35])
    kspan = np.array([900.0, 900, 900, 35, 35, 35])

    def gains(e, edot):
        x = np.clip(np.concatenate([G1 * e, G2 * edot]), -1, 1)
        K = kmin + kspan * np.abs(fis(x)) / (5 / 6)
        return K[:3], K[3:]

    return gains


def main():
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    sched = puma_fuzzy.paper_scheduler()
    e = np.array([2.0, -5.0, 9.0]) * DEG
    edot = np.array([10.0, -30.0, 50.0]) * DEG
    sched.gains(e, edot)
    fis = puma_fuzzy.paper_fis()
    fis.evaluate(np.zeros((5000, 1)))
    zhao = puma_fuzzy.zhao_fis("kp")
    zhao.evaluate(np.zeros((5000, 2)))
    print(f"setup + first calls (numba cache load or compile): {time.perf_counter() - t0:.2f} s")
    import numba

    print(
        f"numba {numba.__version__}, threads {numba.get_num_threads()}, cpus {os.cpu_count()}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )

    # ---- 1. one control step ---------------------------------------------------------
    print("\n1. One control step of the paper's scheduler (3 joints x 2 gains = 6 evaluations)")
    t_ours = median_time(lambda: sched.gains(e, edot), 20000, 15, "step")
    np_step = numpy_step_factory()
    t_np = median_time(lambda: np_step(e, edot), 2000, 15)
    sim = skfuzzy_paper()
    xs = np.clip(np.concatenate([sched.G1 * e, sched.G2 * edot]), -1, 1)

    def sk_step():
        for v in xs:
            sim.input["x"] = v
            sim.compute()
            sim.output["u"]

    t_sk = median_time(sk_step, 5, 9)
    sfs = simpful_paper()
    logging.disable(logging.CRITICAL)

    def sf_step():
        for v in xs:
            sfs.set_variable("x", float(v), verbose=False)
            sfs.Mamdani_inference(["u"], verbose=False)

    with contextlib.redirect_stdout(io.StringIO()):
        t_sf = median_time(sf_step, 5, 9)
    sched0 = puma_fuzzy.paper_scheduler(tabulate=False)
    t_gen = median_time(lambda: sched0.gains(e, edot), 20000, 15)
    z = np.zeros_like(e)
    t_one = median_time(lambda: sched.command(z, z, e, edot, z), 20000, 15)
    t_one0 = median_time(lambda: sched0.command(z, z, e, edot, z), 20000, 15)
    rows = [
        ("puma_fuzzy scheduler.gains (exact table)", t_ours),
        ("  same, general kernel (tabulate=False)", t_gen),
        ("  scheduler.command (gains + a_cmd), table", t_one),
        ("  scheduler.command, general kernel", t_one0),
        ("plain numpy, 201-point grid", t_np),
        ("scikit-fuzzy 0.5.0 x 6", t_sk),
        ("simpful x 6", t_sf),
    ]
    for name, t in rows:
        print(f"  {name:42s} {t * 1e6:10.2f} us/step   {t / t_ours:8.1f} x ours")
    print(
        f"  targets: < 5 us: {'met' if t_ours < 5e-6 else 'MISSED'}; >= 1000x skfuzzy: "
        f"{'met' if t_sk / t_ours >= 1000 else 'MISSED'}; >= 300x simpful: "
        f"{'met' if t_sf / t_ours >= 300 else 'MISSED'}"
    )

    # ---- 2. batch ----------------------------------------------------------------------
    N = 100_000
    print(f"\n2. Batch of {N:,} evaluations of the paper's system")
    X = rng.uniform(-1, 1, (N, 1))
    t_b = median_time(lambda: fis.evaluate(X), 3, 11, "batch")
    npfis = numpy_grid_factory(201)
    x1 = X[:, 0]

    def np_batch():
        return np.concatenate([npfis(c) for c in np.array_split(x1, 10)])

    t_nb = median_time(np_batch, 1, 5)
    n_sk = 2000
    sim2 = skfuzzy_paper()

    def sk_batch():
        sim2.input["x"] = x1[:n_sk]
        sim2.compute()
        return sim2.output["u"]

    t_skb = median_time(sk_batch, 1, 3) / n_sk * N
    X2 = rng.uniform(-1, 1, (N, 2))
    t_z = median_time(lambda: zhao.evaluate(X2), 3, 7)
    serial = puma_fuzzy.fuzzy.system
    old = serial.PARALLEL_THRESHOLD
    serial.PARALLEL_THRESHOLD = 10**12
    t_serial = median_time(lambda: fis.evaluate(X), 3, 7, "serial")
    fis0 = puma_fuzzy.paper_fis(tabulate=False)
    t_serial0 = median_time(lambda: fis0.evaluate(X), 3, 7)
    serial.PARALLEL_THRESHOLD = old
    t_b0 = median_time(lambda: fis0.evaluate(X), 3, 7)
    E = rng.normal(0, 5 * DEG, (N // 6, 3))
    D = rng.normal(0, 30 * DEG, (N // 6, 3))
    t_s = median_time(lambda: sched.gains(E, D), 3, 7)
    t_s0 = median_time(lambda: sched0.gains(E, D), 3, 7)
    rows = [
        ("puma_fuzzy exact table (parallel)", t_b),
        ("puma_fuzzy exact table (1 thread)", t_serial),
        ("puma_fuzzy general kernel (parallel)", t_b0),
        ("puma_fuzzy general kernel (1 thread)", t_serial0),
        ("scheduler.gains, 16,666 x 3 joints x 2, table", t_s),
        ("scheduler.gains, same, general kernel", t_s0),
        ("puma_fuzzy Zhao 7x7, 2 inputs (parallel)", t_z),
        ("numpy grid, 201 points", t_nb),
        (f"scikit-fuzzy array input (from {n_sk})", t_skb),
    ]
    for name, t in rows:
        print(
            f"  {name:42s} {N / t / 1e6:9.3f} M eval/s   {t * 1e3:10.1f} ms   {t / t_b:7.1f} x ours"
        )
    print(
        f"  target >= 10 M eval/s (exact, paper system): {'met' if N / t_b >= 10e6 else 'MISSED'}"
    )
    best_step = BEST["step"] * 1e6
    best_par = N / BEST["batch"] / 1e6
    best_ser = N / BEST["serial"] / 1e6
    print(
        f"\nbest runs: step {best_step:.2f} us, batch {best_par:.2f} M eval/s (parallel), "
        f"{best_ser:.2f} M eval/s (1 thread)"
    )
    print(
        f"load average now {os.getloadavg()[0]:.2f} (other processes on the 2 cores slow "
        "every figure)"
    )
    u_np = np_batch()
    print(f"  check: max |exact - numpy 201-grid| = {np.abs(fis.evaluate(X) - u_np).max():.2e}")
    construction()


def construction(sizes=(5, 10, 20, 40, 100)):
    """Time to build one-input systems (the table is bounded by fuzzy/table.py's budgets)."""
    from puma_fuzzy.fuzzy import FuzzySystem, FuzzyVariable, Rule, Trapezoidal
    from puma_fuzzy.fuzzy import triangular_partition as partition

    def irregular(rng, m):
        sets = {"L": Trapezoidal(-2, -2, -0.9, -0.3), "R": Trapezoidal(0.3, 0.9, 2, 2)}
        while len(sets) < m:
            p = np.sort(rng.uniform(-1, 1, 4))
            if np.min(np.diff(p)) > 0.01:
                sets[f"s{len(sets)}"] = Trapezoidal(*p)
        return sets

    print("\n3. Construction of one-input systems (median of 3 builds)")
    for n in sizes:
        names = [f"s{i}" for i in range(n)]
        rng = np.random.default_rng(n)
        cases = {
            "partition": (partition(names), partition(names)),
            "irregular": (irregular(rng, n), irregular(rng, n)),
        }
        for label, (xs, us) in cases.items():
            x, u = FuzzyVariable("x", (-1, 1), xs), FuzzyVariable("u", (-1, 1), us)
            rules = [Rule({"x": s}, u.set_names[i % n]) for i, s in enumerate(x.set_names)]
            t = median_time(lambda x=x, u=u, rules=rules: FuzzySystem([x], u, rules), 1, 3)
            fis = FuzzySystem([x], u, rules)
            print(f"  {n:4d} sets {label:10s} {t * 1e3:8.1f} ms  {fis.tabulation[:70]}")


if __name__ == "__main__":
    main()
