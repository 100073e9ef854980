"""Benchmark: candidate evaluations per second of the tuner, at optimiser batch sizes (issue 12).

Run: ``python benchmarks/bench_tune.py [--quick] [--profile] [--json FILE]`` (about 5 minutes
on 2 idle cores; ``--quick`` about a minute). What is timed is one call of
:func:`puma_fuzzy.studies.tune.evaluate_candidates`, the work of one optimiser batch: K
candidates x C = 8 conditions (4 plants drawn from a ``PlantUncertainty`` x the two default
starts, +-[3, 6, 9] deg) as the K C rows of one ``simulate_batch``; 2 s runs, dt = 1 ms,
zero-order hold at 1 kHz, ``torque_limit="urdf"``, metrics only. K = 24, 96, 192.

Families (random candidates drawn in each family's space, seeded):

a. ``fixed``: FixedGains, per-joint Kp, Kv (the study's space).
b. ``fuzzy_shared``: FuzzyFamily with the peak fixed at 0.5: one fuzzy system, per-row bounds.
c. ``fuzzy_grid``: FuzzyFamily with peaks on its 0.1 grid in [0.2, 0.8], candidates sorted by
   peak as ``tune`` sorts them: up to 7 blocks of a StackedController.
d. ``ramp``: RampFamily.
e. ``fuzzy_grid`` on the study's ``mismatch_noise`` conditions (encoder, filtered difference
   velocity, position noise, one-period delay; ``study.condition_sets``), K = 192, with a cost
   of ISE only and with a ``noise_torque`` term, which adds the ideal-measurement twin batch.

Reported per case: the median wall time over interleaved rounds, candidate evaluations per
second (K / s), plant-steps per second (K C N / s, N = 2000 steps), the ratio to the target
(1 M plant-steps/s at 192 x 8), the on-CPU rate (the same count over the CPU time of this
process and its forked workers, times the workers: what the run does with its cores to
itself), and the workers and dynamics method ``simulate_batch`` chose (read from the result's
``meta`` by wrapping ``simulate_batch``; the tuner does not return it).

Peer, in the same rounds: the naive way, one ``pf.simulate`` per candidate x condition (a
one-row controller built per candidate, the same plant, start, sensor, noise stream, control
rate and saturation; ``compute_metrics`` on each run) for K = 24: by default the first 3
candidates (24 runs; ``--quick`` 2, ``--naive-candidates 24`` all), timed and extrapolated to
24, labelled so (the naive rate does not depend on K). Its metrics are compared with the
batch rows'.

``--realistic``: only the compiled step's realistic-loop line: 192 rows in one process
(``workers=1``), the study's sensor (``Sensor(2**18 counts, "difference", 200 Hz filter,
delay=1, std_q=2e-5)``) under the ``fuzzy_grid`` family's stacked scheduler, beside the plain
batch of the same size (shared ``fuzzy_ctc``, no sensor), on the same 192 perturbed plants;
both rates (plant-steps/s, median of the rounds) and their ratio (target >= 0.77).

``--rounds R`` sets the interleaved rounds (default 3, quick 1). ``--profile`` prints a
cProfile of one K = 192 ``fuzzy_grid`` evaluation run in this process (``workers=1``, so the
profile sees the work) and a per-call breakdown of one step at 1536 rows. The machine's
1-minute load average is printed with every case: on a 2-core machine other processes take
their share from every case.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import puma_fuzzy as pf  # noqa: E402
import puma_fuzzy.sim.batch as _batch  # noqa: E402
from puma_fuzzy.studies import study as _study  # noqa: E402
from puma_fuzzy.studies.conditions import Conditions  # noqa: E402
from puma_fuzzy.studies.cost import Cost  # noqa: E402
from puma_fuzzy.studies.families import FixedGains, FuzzyFamily, Param, RampFamily  # noqa: E402
from puma_fuzzy.studies.tune import evaluate_candidates  # noqa: E402

TARGET = 1_000_000  # plant-steps/s at 192 candidates x 8 conditions, 2 s runs
KS = (24, 96, 192)
N_PLANTS = 4  # x 2 starts = 8 conditions
OPTIONS = {"torque_limit": "urdf"}
LOOP = {"control": "zoh", "control_dt": 1e-3}

# ---- simulate_batch's meta (the tuner keeps only metrics and divergence flags) -----------------
_ORIGINAL = _batch.simulate_batch
_SEEN: list[dict[str, Any]] = []
_FORCE: dict[str, Any] = {}


def _spy(*args: Any, **kwargs: Any) -> Any:
    res = _ORIGINAL(*args, **{**kwargs, **_FORCE})
    _SEEN.append(
        {
            "rows": int(res.diverged.size),
            "workers": res.meta.get("workers"),
            "method": res.meta.get("method"),
            "group_size": res.meta.get("group_size"),
            "wall_time": res.meta.get("wall_time"),
        }
    )
    return res


_batch.simulate_batch = _spy  # tune._run imports it from the module at call time


def _cpu() -> float:
    """CPU seconds (user + system) of this process and its reaped children (forked workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


# ---- families, candidates, conditions --------------------------------------------------------
def _families() -> dict[str, Any]:
    pj = dict(per_joint=True)
    kp, kv = Param(50.0, 5000.0, log=True, **pj), Param(5.0, 200.0, log=True, **pj)
    return {
        "fixed": FixedGains(Kp=kp, Kv=kv),
        "fuzzy_shared": FuzzyFamily(Kp_min=kp, Kv_min=kv, peak=0.5),
        "fuzzy_grid": FuzzyFamily(Kp_min=kp, Kv_min=kv),
        "ramp": RampFamily(Kp_min=kp, Kv_min=kv),
    }


def _candidates(family: Any, K: int, n: int, seed: int) -> dict[str, np.ndarray]:
    """K random candidates in the family's space, (K, n) each; sorted by group key as tune does."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, p in family.space.items():
        shape = (K, n) if p.per_joint else (K, 1)
        if p.step is not None:
            m = int(math.floor((p.high - p.low) / p.step + 1e-9))
            x = p.low + p.step * rng.integers(0, m + 1, size=shape)
        elif p.log:
            x = np.exp(rng.uniform(math.log(p.low), math.log(p.high), size=shape))
        else:
            x = rng.uniform(p.low, p.high, size=shape)
        out[name] = np.broadcast_to(x, (K, n)).copy()
    key = getattr(family, "group_key", None)
    if key is not None:
        order = np.argsort(key(family.complete(out, K, n)), kind="stable")
        out = {k: v[order] for k, v in out.items()}
    return out


def _conditions(nominal: Any, t_final: float, measured: bool = False) -> Conditions:
    if measured:  # the study's mismatch + noise set (its own PlantUncertainty and sensor)
        s = replace(_study.STANDARD, t_final=t_final, n_plants=N_PLANTS)
        return _study.condition_sets(nominal, s)["mismatch_noise"][0]
    u = pf.PlantUncertainty(
        mass_scale=pf.TruncatedNormal(1.0, 0.1, 0.7, 1.3),
        friction_scale=pf.Uniform(0.7, 1.3),
        payload_mass=pf.Uniform(0.0, 2.0),
    )
    return Conditions.make(
        nominal, uncertainty=u, n_plants=N_PLANTS, seed=0, t_final=t_final, label="bench", **LOOP
    )


# ---- timed cases -----------------------------------------------------------------------------
def _batch_case(family, nominal, params, cond, cost) -> dict[str, Any]:  # noqa: ANN001
    K = next(iter(params.values())).shape[0]
    _SEEN.clear()
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), _cpu()
    out = evaluate_candidates(family, nominal, params, cond, cost, OPTIONS)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    n_steps = int(round(cond.t_final / cond.dt))
    ps = K * cond.n_conditions * n_steps  # plant-steps of the evaluation (twin not counted)
    sim_ps = sum(s["rows"] for s in _SEEN) * n_steps  # plant-steps simulated
    workers = _SEEN[0]["workers"] if _SEEN else 1
    return {
        "K": K,
        "wall_s": wall,
        "cand_per_s": K / wall,
        "plant_steps_per_s": ps / wall,
        "simulated_plant_steps_per_s": sim_ps / wall,
        "plant_steps_per_cpu_s": sim_ps * workers / cpu,
        "batches": len(_SEEN),
        "workers": workers,
        "method": _SEEN[0]["method"] if _SEEN else None,
        "group_size": _SEEN[0]["group_size"] if _SEEN else None,
        "sim_wall_s": sum(s["wall_time"] or 0.0 for s in _SEEN),
        "diverged": int(np.count_nonzero(out["diverged"])),
        "load_before": round(load, 2),
        "_out": out,
    }


def _naive_case(family, nominal, params, cond, k_used: int) -> dict[str, Any]:  # noqa: ANN001
    """One pf.simulate per candidate x condition for the first k_used candidates."""
    n = int(nominal.nv)
    K = next(iter(params.values())).shape[0]
    full = family.complete(params, K, n)
    args = cond.rows(1)  # one candidate's rows: plants, q0, v0, noise streams, loop settings
    plants, q0, v0 = args.pop("plants"), args.pop("q0"), args.pop("v0")
    noise = args.pop("noise", None)
    load = os.getloadavg()[0]
    metrics = {"rms_error": [], "peak_torque": [], "iae": []}
    t0, c0 = time.perf_counter(), _cpu()
    for k in range(k_used):
        ctrl = family.build(nominal, {p: v[k : k + 1] for p, v in full.items()}, **OPTIONS)
        for j, plant in enumerate(plants):
            r = pf.simulate(
                plant, ctrl, cond.trajectory, cond.t_final, cond.dt, q0=q0[j], v0=v0[j],
                noise=None if noise is None else noise[j], progress=False, **args,
            )  # fmt: skip
            m = pf.compute_metrics(r)
            for key in metrics:
                metrics[key].append(np.asarray(getattr(m, key)))
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    scale = K / k_used  # extrapolated to all K candidates when k_used < K
    n_steps = int(round(cond.t_final / cond.dt))
    return {
        "K": K,
        "candidates_run": k_used,
        "extrapolated": k_used < K,
        "wall_s": wall * scale,
        "cand_per_s": k_used / wall,
        "plant_steps_per_s": k_used * cond.n_conditions * n_steps / wall,
        "plant_steps_per_cpu_s": k_used * cond.n_conditions * n_steps / cpu,
        "load_before": round(load, 2),
        "_metrics": {key: np.array(v) for key, v in metrics.items()},
    }


def _agreement(batch_out: dict, naive: dict, k_used: int, C: int, T: float) -> float:
    """Largest relative difference of RMS error and peak torque, naive runs vs the batch rows."""
    pj = batch_out["per_joint"]
    worst = 0.0
    ref = {
        "rms_error": pj["rms_error"][:k_used].reshape(k_used * C, -1),
        "peak_torque": pj["peak_torque"][:k_used].reshape(k_used * C, -1),
    }
    for key, b in ref.items():
        a = naive["_metrics"][key]
        worst = max(worst, float(np.nanmax(np.abs(a - b)) / max(np.nanmax(np.abs(b)), 1e-300)))
    return worst


# ---- profile ---------------------------------------------------------------------------------
def _profile(nominal: Any, t_final: float) -> None:
    import cProfile
    import io
    import pstats

    fam = _families()["fuzzy_grid"]
    n = int(nominal.nv)
    params = _candidates(fam, 192, n, seed=3)
    cond = _conditions(nominal, t_final)
    _FORCE["workers"] = 1
    try:
        t0 = time.perf_counter()
        evaluate_candidates(fam, nominal, params, cond, Cost(), OPTIONS)
        wall = time.perf_counter() - t0
        prof = cProfile.Profile()
        prof.enable()
        evaluate_candidates(fam, nominal, params, cond, Cost(), OPTIONS)
        prof.disable()
    finally:
        _FORCE.clear()
    rows = 192 * cond.n_conditions
    n_steps = int(round(t_final / cond.dt))
    print(
        f"\nprofile: fuzzy_grid K=192 x 8 = {rows} rows, {t_final:g} s, workers=1: "
        f"{wall:.2f} s unprofiled = {rows * n_steps / wall:,.0f} plant-steps/s in one process, "
        f"{wall / n_steps * 1e6:.0f} us per step ({wall / n_steps / rows * 1e9:.0f} ns per row)"
    )
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(18)
    print("\n".join(s.getvalue().splitlines()[:45]))
    _breakdown(nominal, fam, params, cond)


def _breakdown(nominal, fam, params, cond) -> None:  # noqa: ANN001
    """Microseconds per call, at the K C rows of one evaluation, of what a step calls."""
    from puma_fuzzy.model.dynamics import RobotDynamics

    K = next(iter(params.values())).shape[0]
    C = cond.n_conditions
    B = K * C
    n = int(nominal.nv)
    full = fam.complete(params, K, n)
    rows = {k: np.repeat(v, C, axis=0) for k, v in full.items()}
    plants = list(cond.plants) * K
    plant = RobotDynamics.per_row(plants)
    model = RobotDynamics.shared(nominal)
    rng = np.random.default_rng(1)
    q, v, qd, vd, ad, tau = (rng.uniform(-0.3, 0.3, (B, n)) for _ in range(6))
    calls: dict[str, Any] = {}
    for label, f in (("fuzzy_grid", fam), ("fixed", _families()["fixed"])):
        p = rows if f is fam else {
            k: np.repeat(x, C, axis=0)
            for k, x in f.complete(_candidates(f, K, n, 3), K, n).items()
        }  # fmt: skip
        ctrl = f.build(nominal, p, **OPTIONS).bind(model)
        calls[f"{label}: controller.command ({B} rows)"] = lambda c=ctrl: c.command(
            0.0, q, v, qd, vd, ad
        )
    calls[f"controller model: inverse_dynamics, nominal, {B} rows"] = lambda: (
        model.inverse_dynamics(q, v, ad)
    )
    calls[f"plant: forward_dynamics, {B} rows of {C} distinct plants"] = lambda: (
        plant.forward_dynamics(q, v, tau)
    )
    calls[f"one numpy op on ({B}, {n}), q + dt * v"] = lambda: q + 1e-3 * v
    print(f"\nper-call breakdown at {B} rows (best of 5 x 50 calls, us):")
    for name, fn in calls.items():
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - report and go on
            print(f"  {name:<58} n/a ({type(exc).__name__}: {exc})")
            continue
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(50):
                fn()
            best = min(best, (time.perf_counter() - t0) / 50)
        print(f"  {name:<58} {best * 1e6:>9,.0f}")


# ---- driver ----------------------------------------------------------------------------------
def _realistic(rounds: int, t_final: float) -> dict[str, Any]:
    """Time the realistic loop (study sensor + stacked fuzzy family) and the plain fuzzy batch."""
    nominal = pf.load_puma()
    n, B = int(nominal.nv), 192
    rng = np.random.default_rng(7)
    plants = [
        nominal.perturbed(
            mass_scale=rng.uniform(0.8, 1.2, n), friction_scale=rng.uniform(0.7, 1.3, n),
            payload_mass=rng.uniform(0.0, 2.0),
        )
        for _ in range(B)
    ]  # fmt: skip
    q0 = np.deg2rad(rng.uniform(-9.0, 9.0, (B, n)))
    s = _study.STANDARD
    sensor = pf.Sensor(
        counts_per_rev=s.counts_per_rev, velocity="difference", velocity_cutoff=s.velocity_cutoff,
        delay=s.delay, noise=pf.MeasurementNoise(std_q=s.std_q, seed=1),
    )  # fmt: skip
    fam = _families()["fuzzy_grid"]
    stacked = fam.build(nominal, fam.complete(_candidates(fam, B, n, seed=B), B, n), **OPTIONS)
    plain = pf.fuzzy_ctc(nominal, **OPTIONS)
    kw = dict(q0=q0, log_every=0, workers=1, progress=False, **LOOP)
    cases = {
        "plain fuzzy batch (shared fuzzy_ctc, no sensor)": dict(controller=plain),
        "realistic loop (study sensor + fuzzy_grid stacked)": dict(
            controller=stacked, sensor=sensor
        ),
    }
    for c in cases.values():  # warm up (compile) and check that both laws run compiled
        extra = {k: v for k, v in c.items() if k != "controller"}
        res = pf.simulate_batch(plants, c["controller"], "paper", 0.05, 1e-3, **extra, **kw)
        c["law"] = res.meta["law"]
    N = int(round(t_final / 1e-3))
    rates: dict[str, list[float]] = {label: [] for label in cases}
    load = os.getloadavg()[0]
    for r in range(rounds):
        for label, c in cases.items():
            extra = {k: v for k, v in c.items() if k not in ("controller", "law")}
            t0 = time.perf_counter()
            pf.simulate_batch(plants, c["controller"], "paper", t_final, 1e-3, **extra, **kw)
            rate = B * N / (time.perf_counter() - t0)
            rates[label].append(rate)
            print(f"  round {r + 1} {label:<52} {rate:>11,.0f} plant-steps/s", flush=True)
    med = {label: statistics.median(x) for label, x in rates.items()}
    plain_rate, real_rate = med.values()
    print(f"\nrealistic loop vs plain fuzzy batch, {B} rows, workers=1, {t_final:g} s runs, "
          f"load {load:.2f} before, {os.getloadavg()[0]:.2f} after")  # fmt: skip
    for label, c in cases.items():
        print(f"  {label:<52} {med[label]:>11,.0f} plant-steps/s  law: {c['law']}")
    ratio = real_rate / plain_rate
    print(f"  ratio realistic / plain: {ratio:.2f}x (target >= 0.77x)")
    return {"rates": med, "ratio": ratio, "laws": {k: c["law"] for k, c in cases.items()}}


def _med(runs: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in runs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, one round (smoke test)")
    ap.add_argument("--profile", action="store_true", help="cProfile one K=192 evaluation")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument(
        "--naive-candidates", type=int, default=None,
        help="candidates of K=24 run the naive way (default 3, quick 2; the rest extrapolated)",
    )  # fmt: skip
    ap.add_argument("--rounds", type=int, default=None, help="interleaved rounds (default 3)")
    ap.add_argument(
        "--realistic", action="store_true",
        help="only the realistic loop (sensor + stacked fuzzy) against the plain fuzzy batch",
    )  # fmt: skip
    args = ap.parse_args()
    quick = args.quick
    if args.realistic:
        out = _realistic(args.rounds or (1 if quick else 3), 0.5 if quick else 2.0)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=2)
        return 0
    t_final = 0.5 if quick else 2.0
    rounds = args.rounds or (1 if quick else 3)
    naive_k = args.naive_candidates or (2 if quick else 3)
    nominal = pf.load_puma()
    n = int(nominal.nv)
    fams = _families()
    cond = _conditions(nominal, t_final)
    meas = _conditions(nominal, t_final, measured=True)
    C = cond.n_conditions
    print(
        f"bench_tune: Puma 3 joints, K candidates x {C} conditions ({N_PLANTS} plants x 2 "
        f"starts), {t_final:g} s at dt = 1 ms, ZOH 1 kHz, torque_limit='urdf', metrics only; "
        f"{os.cpu_count()} cores, {rounds} interleaved round(s){' (quick)' if quick else ''}"
    )

    # warm up: compile kernels, build the fuzzy tables once
    warm = _conditions(nominal, 0.05)
    warm_m = _conditions(nominal, 0.05, measured=True)
    for fam in fams.values():
        evaluate_candidates(fam, nominal, _candidates(fam, 2, n, 0), warm, Cost(), OPTIONS)
        p = _candidates(fam, 1, n, 0)
        pf.simulate(
            nominal, fam.build(nominal, fam.complete(p, 1, n), **OPTIONS), "paper", 0.05, 1e-3,
            progress=False, **LOOP,
        )  # fmt: skip
    f = fams["fuzzy_grid"]
    cost_twin = Cost({"ise": 1.0, "noise_torque": 0.0})
    evaluate_candidates(f, nominal, _candidates(f, 2, n, 0), warm_m, cost_twin, OPTIONS)

    cases: list[tuple[str, Any]] = []
    params = {(name, K): _candidates(fam, K, n, seed=K) for name, fam in fams.items() for K in KS}
    for name, fam in fams.items():
        for K in KS:
            cases.append(
                (f"{name} K={K}", lambda fam=fam, p=params[name, K]: (
                    _batch_case(fam, nominal, p, cond, Cost())))
            )  # fmt: skip
        cases.append(
            (f"{name} K=24 naive", lambda fam=fam, p=params[name, 24]: (
                _naive_case(fam, nominal, p, cond, naive_k)))
        )  # fmt: skip
    pm = params["fuzzy_grid", 192]
    cases.append(
        ("fuzzy_grid K=192 mismatch+noise, ISE", lambda: _batch_case(f, nominal, pm, meas, Cost()))
    )
    cases.append(
        ("fuzzy_grid K=192 mismatch+noise, +noise_torque (twin)",
         lambda: _batch_case(f, nominal, pm, meas, cost_twin))
    )  # fmt: skip

    runs: dict[str, list[dict]] = {label: [] for label, _ in cases}
    for r in range(rounds):
        t_round = time.perf_counter()
        for label, thunk in cases:
            res = thunk()
            runs[label].append(res)
            print(
                f"  round {r + 1} {label:<54} {res['wall_s']:7.2f} s  "
                f"{res['plant_steps_per_s']:>11,.0f} plant-steps/s  load {res['load_before']:.2f}",
                flush=True,
            )
        print(f"  round {r + 1}: {time.perf_counter() - t_round:.0f} s", flush=True)

    # ---- table ------------------------------------------------------------------------------
    results: dict[str, Any] = {"rounds": rounds, "t_final": t_final, "conditions": C, "cases": {}}
    head = (
        f"\n{'case':<54} {'median s':>9} {'cand/s':>8} {'plant-steps/s':>14} {'/ 1 M':>6} "
        f"{'on-CPU /s':>11} {'loop %':>6} {'workers':>7}  rounds (plant-steps/s)"
    )
    print(head)
    for label, rs in runs.items():
        med = {
            k: _med(rs, k)
            for k in ("wall_s", "cand_per_s", "plant_steps_per_s", "plant_steps_per_cpu_s")
        }
        if "sim_wall_s" in rs[0]:  # share of the wall time spent in the simulation loop
            med["loop_share"] = _med([{"x": x["sim_wall_s"] / x["wall_s"]} for x in rs], "x")
        first = rs[0]
        extra = ""
        if "workers" in first:
            extra = f"{first['workers']:>7}"
        elif first.get("extrapolated"):
            extra = f"{'1':>7}  ({first['candidates_run']} of {first['K']} run, extrapolated)"
        else:
            extra = f"{'1':>7}"
        spread = ", ".join(f"{x['plant_steps_per_s']:,.0f}" for x in rs)
        print(
            f"{label:<54} {med['wall_s']:9.2f} {med['cand_per_s']:8.1f} "
            f"{med['plant_steps_per_s']:14,.0f} {med['plant_steps_per_s'] / TARGET:6.2f} "
            f"{med['plant_steps_per_cpu_s']:11,.0f} "
            f"{100 * med['loop_share'] if 'loop_share' in med else math.nan:6.0f} {extra}  "
            f"[{spread}]"
        )
        results["cases"][label] = {
            **med,
            "K": first["K"],
            "all_plant_steps_per_s": [x["plant_steps_per_s"] for x in rs],
            "loads": [x["load_before"] for x in rs],
            **{k: first[k] for k in ("workers", "method", "group_size", "batches", "diverged",
                                     "candidates_run", "extrapolated") if k in first},
        }  # fmt: skip

    # ---- ratios -----------------------------------------------------------------------------
    print("\nratios (median over rounds of the per-round ratio):")
    ratios: dict[str, float] = {}
    for name in fams:
        bat, nai = runs[f"{name} K=24"], runs[f"{name} K=24 naive"]
        ratio = statistics.median(
            b["cand_per_s"] / a["cand_per_s"] for b, a in zip(bat, nai, strict=True)
        )
        agree = _agreement(bat[0]["_out"], nai[0], naive_k, C, t_final)
        ratios[f"{name}_batch_over_naive_K24"] = ratio
        ratios[f"{name}_naive_max_rel_diff"] = agree
        print(
            f"  {name:<13} K=24: batch / naive simulate loop {ratio:6.1f}x  "
            f"(metrics agree to {agree:.1e} relative)"
        )
    one, twin = (
        runs["fuzzy_grid K=192 mismatch+noise, ISE"],
        runs["fuzzy_grid K=192 mismatch+noise, +noise_torque (twin)"],
    )
    plain = runs["fuzzy_grid K=192"]
    r_twin = statistics.median(b["wall_s"] / a["wall_s"] for a, b in zip(one, twin, strict=True))
    r_meas = statistics.median(b["wall_s"] / a["wall_s"] for a, b in zip(plain, one, strict=True))
    ratios["twin_over_single_time"] = r_twin
    ratios["measured_over_ideal_time"] = r_meas
    print(f"  mismatch+noise with the noise_torque twin / without: time x {r_twin:.2f}")
    print(f"  mismatch+noise (sensor, noise) / ideal measurement, K=192: time x {r_meas:.2f}")
    results["ratios"] = ratios

    print("\ntarget: >= 1,000,000 plant-steps/s at 192 x 8 (wall clock):")
    for name in fams:
        v = results["cases"][f"{name} K=192"]["plant_steps_per_s"]
        c = results["cases"][f"{name} K=192"]["plant_steps_per_cpu_s"]
        word = "met" if v >= TARGET else "below"
        print(f"  {name:<13} {v:>11,.0f} ({v / TARGET:.2f} x target): {word}; on-CPU {c:,.0f}")
    if args.profile:
        _profile(nominal, t_final)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
