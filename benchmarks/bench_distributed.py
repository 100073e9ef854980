"""Benchmark of monte_carlo on dask.distributed (a LocalCluster on 127.0.0.1).

Run: ``python benchmarks/bench_distributed.py [--quick]`` (about 5 minutes on 2 idle cores;
``--quick`` runs 500 plants x 2 s instead of 2,000 x 5 s). Measured, one after the other:

1. Fixed work: N plants x T s (fuzzy CTC, Euler 1 kHz, metrics only) without an executor
   (``workers=1``, and the default: forked workers on all cores), then on a LocalCluster of
   1 and of 2 workers (chunks of ``--chunk`` plants). Every executor run is checked bit for
   bit against the run without one.
2. Per-task overhead of dask: the median wall time per trivial task of a 200-task
   ``run_tasks`` on 2 workers, and the median round trip of one task (submit -> result).
3. Break-even chunk size: 256 plants x 2 s on 2 workers with chunks of 2 to 128 plants,
   against the same run in this process with ``workers=1``. A chunk pays the per-step
   overhead of the loop whatever its size, so small chunks lose more than the task costs.
4. Cold worker: a fresh interpreter running one tiny study with an empty
   ``NUMBA_CACHE_DIR`` (every kernel compiled), then again with that cache filled.
"""

from __future__ import annotations

import argparse
import operator
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
warnings.filterwarnings("ignore", category=DeprecationWarning)

import puma_fuzzy as pf  # noqa: E402
from puma_fuzzy.control.controllers import fuzzy_ctc  # noqa: E402
from puma_fuzzy.studies.executors import run_tasks  # noqa: E402
from puma_fuzzy.studies.monte_carlo import monte_carlo  # noqa: E402
from puma_fuzzy.studies.uncertainty import (  # noqa: E402
    PlantUncertainty,
    TruncatedNormal,
    Uniform,
)

UNC = PlantUncertainty(
    mass_scale=Uniform(0.7, 1.3),
    friction_scale=TruncatedNormal(1.0, 0.3, 0.4, 1.6),
    payload_mass=Uniform(0.0, 3.0),
)
DT = 1e-3

COLD_SCRIPT = """
import time
t0 = time.perf_counter()
import puma_fuzzy as pf
from puma_fuzzy.control.controllers import fuzzy_ctc
from puma_fuzzy.studies.monte_carlo import monte_carlo
from puma_fuzzy.studies.uncertainty import PlantUncertainty, Uniform
t1 = time.perf_counter()
p = pf.load_puma()
monte_carlo(p, fuzzy_ctc(p), "paper", 0.05, 1e-3, PlantUncertainty(mass_scale=Uniform(0.8, 1.2)),
            4, 0, log_every=0, progress=False, workers=1, transient=0.02)
t2 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f}")
"""


def study(nominal, n, t_final, **kw):
    return monte_carlo(
        nominal,
        fuzzy_ctc(nominal),
        "paper",
        t_final,
        DT,
        UNC,
        n,
        1,
        log_every=0,
        progress=False,
        **kw,
    )


def load():
    return f"(1-min load {os.getloadavg()[0]:.1f})"


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def same(a, b):
    return all(np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True) for k in a.metrics)


def cluster(n_workers):
    from distributed import Client, LocalCluster

    c = LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    )
    return c, Client(c)


def warm(client, nominal):
    """One tiny chunk per worker: imports and numba kernels loaded before timing."""
    study(
        nominal,
        2 * len(client.scheduler_info()["workers"]),
        0.05,
        executor=client,
        chunk_size=2,
        transient=0.02,
    )


def cpu_here():
    """CPU seconds of this process and its waited-for children (forked batch workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def cpu_workers(client):
    """CPU seconds used so far by every worker process of ``client``'s cluster."""
    return sum(client.run(time.process_time).values())


def fixed_work(nominal, n, t_final, chunk):
    """Wall time and on-CPU rate (same count / CPU seconds of the processes that ran it)."""
    steps = n * round(t_final / DT)
    print(f"\n1. fixed work: {n} plants x {t_final} s = {steps:.3g} plant-steps, chunks of {chunk}")
    print(f"   {load()}")

    def line(label, wall, cpu, ref_wall, ok):
        ratio = "" if ref_wall is None else f"  x{ref_wall / wall:.2f} vs workers=1"
        check = "" if ok is None else f"  bitwise {ok}"
        print(
            f"   {label:30s}: {wall:7.2f} s  {steps / wall:11,.0f} plant-steps/s wall,"
            f" {steps / cpu:11,.0f} on-CPU{ratio}{check}"
        )

    c0 = cpu_here()
    t1, ref = timed(lambda: study(nominal, n, t_final, workers=1))
    line("no executor, workers=1", t1, cpu_here() - c0, None, None)
    c0 = cpu_here()
    tf, out = timed(lambda: study(nominal, n, t_final))
    line(
        f"no executor, default ({out.batch.meta['workers']} forked)",
        tf,
        cpu_here() - c0,
        t1,
        same(ref, out),
    )
    for w in (1, 2):
        c, client = cluster(w)
        try:
            warm(client, nominal)
            c0 = cpu_workers(client)
            td, out = timed(
                lambda client=client: study(nominal, n, t_final, executor=client, chunk_size=chunk)
            )
            cpu = cpu_workers(client) - c0
        finally:
            client.close()
            c.close()
        line(f"LocalCluster, {w} worker(s)", td, cpu, t1, same(ref, out))


def overhead(client):
    per_task = []
    for _ in range(5):
        t, _ = timed(
            lambda: run_tasks(
                operator.add, [(i, 1) for i in range(200)], executor=client, progress=False
            )
        )
        per_task.append(t / 200)
    trips = []
    for i in range(50):
        t, _ = timed(lambda i=i: client.submit(operator.add, i, 0.5, pure=False).result())
        trips.append(t)
    print(f"\n2. dask per-task overhead (2 workers, trivial tasks) {load()}")
    print(
        f"   200 tasks at once: median {1e3 * np.median(per_task):.2f} ms per task "
        f"(range {1e3 * min(per_task):.2f}-{1e3 * max(per_task):.2f})"
    )
    print(
        f"   one task, submit -> result: median {1e3 * np.median(trips):.2f} ms "
        f"(p90 {1e3 * np.percentile(trips, 90):.2f})"
    )


def break_even(client, nominal):
    n, t_final = 256, 2.0
    t1, ref = timed(lambda: study(nominal, n, t_final, workers=1))
    print(
        f"\n3. break-even: {n} plants x {t_final} s; in this process (workers=1) {t1:.2f} s,"
        f" {1e3 * t1 / n:.1f} ms of work per plant"
    )
    for cs in (2, 8, 16, 32, 64, 128):
        td, out = timed(lambda cs=cs: study(nominal, n, t_final, executor=client, chunk_size=cs))
        print(
            f"   chunk {cs:3d} ({t1 * cs / n:6.3f} s of work): {td:6.2f} s  x{t1 / td:.2f}"
            f"  bitwise {same(ref, out)}"
        )


def cold_worker():
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            out = subprocess.run(
                [sys.executable, "-c", COLD_SCRIPT],
                env=env,
                check=True,
                capture_output=True,
                text=True,
            ).stdout.split()
            runs.append([float(x) for x in out])
    print(f"\n4. cold worker (fresh interpreter, one tiny study) {load()}")
    print(f"   empty NUMBA_CACHE_DIR : import {runs[0][0]:.2f} s, first study {runs[0][1]:.2f} s")
    print(f"   filled cache          : import {runs[1][0]:.2f} s, first study {runs[1][1]:.2f} s")
    print(f"   compiling costs a cold worker about {runs[0][1] - runs[1][1]:.1f} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plants", type=int)
    ap.add_argument("--t-final", type=float)
    ap.add_argument("--chunk", type=int, default=250)
    args = ap.parse_args()
    n = args.plants or (500 if args.quick else 2000)
    t_final = args.t_final or (2.0 if args.quick else 5.0)
    nominal = pf.load_puma()
    print(f"cores: {os.cpu_count()}, python {sys.version.split()[0]}")
    fixed_work(nominal, n, t_final, args.chunk)
    c, client = cluster(2)
    try:
        warm(client, nominal)
        overhead(client)
        break_even(client, nominal)
    finally:
        client.close()
        c.close()
    cold_worker()


if __name__ == "__main__":
    main()
