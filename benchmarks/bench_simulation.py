"""Benchmark: single and batch Puma simulations, against the Robotics Toolbox for Python.

Run: ``python benchmarks/bench_simulation.py [--rtb-python PATH] [--quick] [--json FILE]``
(about 2 minutes; ``--quick`` about 20 s). The peer runs in its own interpreter, given by
``--rtb-python`` or the ``RTB_PYTHON`` environment variable (a venv with
``pip install roboticstoolbox-python``); without one it prints "peer not available".

Every case runs in a fresh subprocess so that its peak memory (``ru_maxrss``) is its own.
The machine's 1-minute load average is printed with every case: the figures assume idle cores
(other processes on a 2-core machine take their share from every case).

Cases (issue 6):

1. single: fuzzy CTC on the Puma, 10 s, semi-implicit Euler at 1 kHz, controller at 1 kHz,
   every step logged (``simulate``); the same with fixed gains; the fuzzy RK4 figure.
2. peer: RTB Puma560 (3 joints, and all 6), manual loop with its C ``rne`` and ``accel``.
3. batch: 1000 plants with distinct parameters under fuzzy CTC, 10 s at 1 kHz
   (``simulate_batch``): metrics only; q logged every step in float64 and compared with
   single simulations of 4 of the plants; every signal logged every step in float32.
   Plant-steps/s (wall time includes building the models and forking), peak memory
   (this process plus its largest worker).
   The same with fixed gains (metrics only) separates the engine from the fuzzy kernel.
4. engine: forward dynamics of 1000 distinct plants per step (BatchDynamics methods, and the
   naive per-sample ModelPool that is fast but wrong).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

TARGET_SINGLE = 50_000  # steps/s
TARGET_RATIO_FIXED = 1.5  # fuzzy within 1.5x of fixed gains
TARGET_VS_RTB = 6.0
TARGET_BATCH = 1_000_000  # plant-steps/s
TARGET_EQUAL = 1e-12


def _peak_mb() -> float:
    """Peak resident memory (MB) of this process plus the largest of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return (own + kids) / 1024.0


def _plants(B: int, seed: int = 6):
    import numpy as np

    import puma_fuzzy as pf
    from puma_fuzzy.studies.uncertainty import PlantUncertainty, TruncatedNormal, Uniform

    nominal = pf.load_puma()
    u = PlantUncertainty(
        mass_scale=(Uniform(0.7, 1.3),) * 3,
        inertia_scale=(Uniform(0.7, 1.3),) * 3,
        friction_scale=TruncatedNormal(1.0, 0.3, 0.4, 1.6),
        payload_mass=Uniform(0.0, 3.0),
    )
    table = u.sample(B, seed, n_bodies=3, n_joints=3)
    _ = np
    return nominal, u.plants(nominal, table)


# ---------------------------------------------------------------------------- cases (in a child)
def case_single(kind: str, integrator: str, t_final: float, repeats: int) -> dict:
    import puma_fuzzy as pf
    from puma_fuzzy.control.controllers import classical_ctc, fuzzy_ctc
    from puma_fuzzy.sim.simulate import simulate

    robot = pf.load_puma()
    ctrl = fuzzy_ctc(robot) if kind == "fuzzy" else classical_ctc(robot)
    simulate(robot, ctrl, "paper", 0.2, 1e-3, integrator=integrator, progress=False)  # warm up
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(robot, ctrl, "paper", t_final, 1e-3, integrator=integrator, progress=False)
        walls.append(time.perf_counter() - t0)
    steps = r.n_samples - 1
    wall = min(walls)
    return {
        "case": f"single_{kind}_{integrator}",
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "peak_rss_mb": _peak_mb(),
    }


def case_profile(t_final: float) -> dict:
    import cProfile
    import io
    import pstats

    import puma_fuzzy as pf
    from puma_fuzzy.control.controllers import fuzzy_ctc
    from puma_fuzzy.sim.simulate import simulate

    robot = pf.load_puma()
    ctrl = fuzzy_ctc(robot)
    simulate(robot, ctrl, "paper", 0.2, 1e-3, progress=False)
    prof = cProfile.Profile()
    prof.enable()
    simulate(robot, ctrl, "paper", t_final, 1e-3, progress=False)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
    return {"case": "single_fuzzy_profile", "profile": out.getvalue()}


def case_batch(B: int, t_final: float, log: str, check: int, gains: str = "fuzzy") -> dict:
    import numpy as np

    from puma_fuzzy.control.controllers import classical_ctc, fuzzy_ctc
    from puma_fuzzy.sim.batch import simulate_batch
    from puma_fuzzy.sim.simulate import simulate

    nominal, plants = _plants(B)
    ctrl = fuzzy_ctc(nominal) if gains == "fuzzy" else classical_ctc(nominal)
    kw = {
        "metrics": dict(log_every=0),
        "float32": dict(log_every=1, log_dtype=np.float32),
        "q64": dict(log_every=1, signals=("q",)),
    }[log]
    simulate_batch(plants[:8], ctrl, "paper", 1.1, 1e-3, progress=False, workers=1)  # warm up
    t0 = time.perf_counter()
    res = simulate_batch(plants, ctrl, "paper", t_final, 1e-3, progress=False, **kw)
    wall = time.perf_counter() - t0
    steps = res.n_steps
    out = {
        "case": f"batch_{gains}_{log}",
        "plants": B,
        "steps": steps,
        "wall_s": wall,
        "plant_steps_per_s": B * steps / wall,
        "log_mb": res.memory_bytes() / 1e6,
        "workers": res.meta["workers"],
        "method": res.meta["method"],
        "controller_method": res.meta["controller_method"],
    }
    if check:
        worst = 0.0
        idx = np.linspace(0, B - 1, check).round().astype(int)
        for i in idx:
            single = simulate(plants[i], ctrl, "paper", t_final, 1e-3, progress=False)
            if "q" in res.signals and res.q.dtype == np.float64:
                worst = max(worst, float(np.abs(res.q[:, i] - single.q).max()))
            else:  # compare the full-rate metrics (float64) with the single run's
                from puma_fuzzy.results.metrics import compute_metrics

                m = compute_metrics(single)
                for name in ("rms_error", "max_error", "iae", "peak_torque"):
                    ref = getattr(m, name)
                    worst = max(
                        worst,
                        float(
                            np.abs(res.metrics[name][i] - ref).max()
                            / max(np.abs(ref).max(), 1e-300)
                        ),
                    )
        out["checked_plants"] = int(idx.size)
        out["max_deviation_vs_single"] = worst
    out["peak_rss_mb"] = _peak_mb()
    return out


def case_engine(B: int) -> dict:
    import numpy as np
    import pinocchio as pin

    from puma_fuzzy.model.batch_dynamics import BatchDynamics

    _, plants = _plants(B)
    models = [p.model for p in plants]
    rng = np.random.default_rng(0)
    q, v, tau = (rng.uniform(-1, 1, (B, 3)) for _ in range(3))
    ref = np.array([pin.aba(m, m.createData(), q[i], v[i], tau[i]) for i, m in enumerate(models)])

    def timed(fn, reps=200):
        fn()
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(reps):
                fn()
            best = min(best, (time.perf_counter() - t0) / reps)
        return best

    out: dict = {"case": "engine_aba", "plants": B}
    datas = [m.createData() for m in models]

    def loop_single():
        for i in range(B):
            pin.aba(models[i], datas[i], q[i], v[i], tau[i])

    out["per_plant_loop_us"] = timed(loop_single, 20) * 1e6
    for method, threads in (("serial", 1), ("openmp", 2)):
        bd = BatchDynamics(models, method=method, threads=threads)
        err = float(np.abs(bd.aba(q, v, tau) - ref).max() / np.abs(ref).max())
        out[f"{method}_us"] = timed(lambda bd=bd: bd.run_unchecked("aba", q, v, tau)) * 1e6
        out[f"{method}_relerr"] = err
    pool = pin.ModelPool(models[0], B)
    entries = pool.getModels()
    for i, m in enumerate(models):
        entries[i] = m
    a = np.zeros((3, B), order="F")
    out["naive_pool_us"] = timed(lambda: pin.abaInParallel(2, pool, q.T, v.T, tau.T, a)) * 1e6
    out["naive_pool_relerr"] = float(np.abs(a.T - ref).max() / np.abs(ref).max())
    out["peak_rss_mb"] = _peak_mb()
    return out


CASES = {"single": case_single, "profile": case_profile, "batch": case_batch, "engine": case_engine}


# ---------------------------------------------------------------------------- driver
def _child(name: str, **kwargs) -> dict:
    cmd = [sys.executable, __file__, "--case", name, "--kwargs", json.dumps(kwargs)]
    load = os.getloadavg()[0]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        return {"case": name, "error": proc.stderr.strip().splitlines()[-1:] or ["?"]}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load_before"] = round(load, 2)
    return out


def _peer(rtb_python: str | None, t_final: float, dof: int) -> dict:
    if not rtb_python:
        return {
            "case": f"rtb_puma560_{dof}dof",
            "error": "peer not available (pass --rtb-python "
            "PATH or set RTB_PYTHON to a venv with roboticstoolbox-python)",
        }
    cmd = [
        rtb_python,
        os.path.join(HERE, "_rtb_peer.py"),
        "--t-final",
        str(t_final),
        "--dof",
        str(dof),
    ]
    load = os.getloadavg()[0]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        return {"case": f"rtb_puma560_{dof}dof", "error": f"peer not available: {exc}"}
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or ["?"]
        return {"case": f"rtb_puma560_{dof}dof", "error": f"peer not available: {tail[0]}"}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load_before"] = round(load, 2)
    return out


def _line(r: dict) -> str:
    if "error" in r:
        return f"  {r['case']:<26} {r['error']}"
    parts = [f"  {r['case']:<26}"]
    for key, fmt in (
        ("steps_per_s", "{:>10,.0f} steps/s"),
        ("plant_steps_per_s", "{:>12,.0f} plant-steps/s"),
        ("wall_s", "wall {:.2f} s"),
        ("peak_rss_mb", "peak {:.0f} MB"),
        ("log_mb", "log {:.0f} MB"),
        ("max_deviation_vs_single", "dev {:.1e}"),
        ("load_before", "load {:.2f}"),
    ):
        if key in r:
            parts.append(fmt.format(r[key]))
    return "  ".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--rtb-python",
        default=os.environ.get("RTB_PYTHON"),
        help="interpreter of a venv with roboticstoolbox-python (or $RTB_PYTHON)",
    )
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--profile", action="store_true", help="print a profile of the single run")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--kwargs", default="{}", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:  # child mode
        print(json.dumps(CASES[args.case](**json.loads(args.kwargs))))
        return 0

    t_single = 2.0 if args.quick else 10.0
    B = 200 if args.quick else 1000
    t_batch = 2.0 if args.quick else 10.0
    reps = 1 if args.quick else 3
    print(
        f"bench_simulation: Puma 3 joints, dt = 1 ms, {os.cpu_count()} cores"
        f"{' (quick)' if args.quick else ''}"
    )
    results = []
    # The cores are shared and their speed drifts by tens of percent within minutes, so the
    # single runs and the peer are interleaved in rounds; medians and per-round ratios count.
    rounds = 1 if args.quick else 5
    print(
        f"single simulation (simulate, every step logged) and the peer (Robotics Toolbox for "
        f"Python, manual loop, own rne/accel), {rounds} interleaved rounds:"
    )
    per_round: dict[str, list[dict]] = {}
    for r in range(rounds):
        for kind in ("fuzzy", "fixed"):
            res = _child("single", kind=kind, integrator="euler", t_final=t_single, repeats=1)
            per_round.setdefault(res["case"], []).append(res)
        res = _peer(args.rtb_python, t_single, 3)
        per_round.setdefault(res["case"], []).append(res)
        print(
            f"  round {r + 1}: "
            + ", ".join(
                f"{case} {runs[-1].get('steps_per_s', float('nan')):,.0f}"
                for case, runs in per_round.items()
            ),
            flush=True,
        )
    ratios: dict[str, list[float]] = {"fuzzy_vs_rtb": [], "fuzzy_over_fixed_time": []}
    for i in range(rounds):
        fz_i = per_round["single_fuzzy_euler"][i].get("steps_per_s")
        fx_i = per_round["single_fixed_euler"][i].get("steps_per_s")
        rt_i = per_round.get("rtb_puma560_3dof", [{}])[i].get("steps_per_s")
        if fz_i and rt_i:
            ratios["fuzzy_vs_rtb"].append(fz_i / rt_i)
        if fz_i and fx_i:
            ratios["fuzzy_over_fixed_time"].append(fx_i / fz_i)
    for runs in per_round.values():
        ok = [x for x in runs if "steps_per_s" in x]
        if not ok:
            results.append(runs[-1])
        else:
            med = dict(ok[0])
            med["steps_per_s"] = statistics.median(x["steps_per_s"] for x in ok)
            med["wall_s"] = statistics.median(x["wall_s"] for x in ok)
            med["rounds"] = len(ok)
            results.append(med)
        print(_line(results[-1]) + ("  (median)" if len(runs) > 1 else ""), flush=True)
    results.append({"case": "ratios", **{k: statistics.median(v) for k, v in ratios.items() if v}})
    results.append(_child("single", kind="fuzzy", integrator="rk4", t_final=t_single, repeats=reps))
    print(_line(results[-1]), flush=True)
    results.append(_peer(args.rtb_python, t_single, 6))
    print(_line(results[-1]), flush=True)
    batch_rounds = 1 if args.quick else 3
    print(
        f"batch ({B} plants, distinct parameters, fuzzy CTC, {t_batch:g} s; metrics-only cases: "
        f"median of {batch_rounds} interleaved rounds):"
    )
    runs: dict[str, list[dict]] = {}
    for _ in range(batch_rounds):
        for gains in ("fuzzy", "fixed"):
            res = _child("batch", B=B, t_final=t_batch, log="metrics", check=0, gains=gains)
            runs.setdefault(res["case"], []).append(res)
    for case_runs in runs.values():
        ok = [x for x in case_runs if "plant_steps_per_s" in x]
        med = dict(ok[0]) if ok else case_runs[-1]
        if ok:
            med["plant_steps_per_s"] = statistics.median(x["plant_steps_per_s"] for x in ok)
            med["wall_s"] = statistics.median(x["wall_s"] for x in ok)
            med["all_plant_steps_per_s"] = [x["plant_steps_per_s"] for x in ok]
        results.append(med)
        spread = ", ".join(f"{x:,.0f}" for x in med.get("all_plant_steps_per_s", []))
        print(_line(med) + (f"  (median of {spread})" if len(ok) > 1 else ""), flush=True)
    for log, check in (("q64", 4), ("float32", 0)):
        results.append(_child("batch", B=B, t_final=t_batch, log=log, check=check, gains="fuzzy"))
        print(_line(results[-1]), flush=True)
    print(f"engine (forward dynamics of {B} distinct plants, one step):")
    eng = _child("engine", B=B)
    results.append(eng)
    if "error" in eng:
        print(_line(eng))
    else:
        print(f"  one pin.aba call per plant   {eng['per_plant_loop_us']:8.0f} us")
        print(
            f"  stacked, serial loop         {eng['serial_us']:8.0f} us  rel. err "
            f"{eng['serial_relerr']:.1e}"
        )
        print(
            f"  stacked, OpenMP 1 col/thread {eng['openmp_us']:8.0f} us  rel. err "
            f"{eng['openmp_relerr']:.1e}"
        )
        print(
            f"  naive per-sample ModelPool   {eng['naive_pool_us']:8.0f} us  rel. err "
            f"{eng['naive_pool_relerr']:.1e}  (WRONG: model picked by thread)"
        )
    if args.profile:
        prof = _child("profile", t_final=t_single)
        print(prof.get("profile", prof))

    # ---- verdicts -------------------------------------------------------------------
    by = {r["case"]: r for r in results}
    print("targets (issue 6):")

    def verdict(label: str, value: float | None, target: float, fmt: str, higher=True) -> None:
        if value is None:
            print(f"  {label:<44} n/a")
            return
        ok = value >= target if higher else value <= target
        print(
            f"  {label:<44} {fmt.format(value):>12}  target {'>=' if higher else '<='} "
            f"{fmt.format(target)}  {'PASS' if ok else 'MISS'}"
        )

    fz = by.get("single_fuzzy_euler", {}).get("steps_per_s")
    ratio = by.get("ratios", {})
    verdict("single fuzzy CTC, Euler (median steps/s)", fz, TARGET_SINGLE, "{:,.0f}")
    verdict(
        "fuzzy time / fixed-gain time (median/round)",
        ratio.get("fuzzy_over_fixed_time"),
        TARGET_RATIO_FIXED,
        "{:.2f}",
        higher=False,
    )
    verdict(
        "fuzzy vs RTB 3-dof (x, median of rounds)",
        ratio.get("fuzzy_vs_rtb"),
        TARGET_VS_RTB,
        "{:.1f}",
    )
    bm = by.get("batch_fuzzy_metrics", {})
    verdict(
        "batch plant-steps/s (metrics only)", bm.get("plant_steps_per_s"), TARGET_BATCH, "{:,.0f}"
    )
    verdict(
        "  same with fixed gains (engine alone)",
        by.get("batch_fixed_metrics", {}).get("plant_steps_per_s"),
        TARGET_BATCH,
        "{:,.0f}",
    )
    bq = by.get("batch_fuzzy_q64", {})
    verdict(
        "batch vs single: max |q - q_single| (rad)",
        bq.get("max_deviation_vs_single"),
        TARGET_EQUAL,
        "{:.1e}",
        higher=False,
    )
    b32 = by.get("batch_fuzzy_float32", {})
    verdict(
        "batch every step float32: peak RSS (MB)",
        b32.get("peak_rss_mb"),
        2000,
        "{:,.0f}",
        higher=False,
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
