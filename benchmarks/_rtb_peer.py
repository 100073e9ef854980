"""Peer: the same Puma CTC simulation on the Robotics Toolbox for Python (its own dynamics).

Run by bench_simulation.py with the interpreter of a separate venv holding
``roboticstoolbox-python`` (never a project dependency):

    rtb-venv/bin/python benchmarks/_rtb_peer.py --t-final 10 --dt 0.001 --dof 3

Manual loop, like simulate(..., integrator="euler"): CTC torque from RTB's ``rne`` (its C
extension) at the commanded acceleration, forward dynamics from RTB's ``accel``, semi-implicit
Euler, every step logged into preallocated arrays; ``--repeats`` runs, the fastest counts.
Fixed gains Kp = 300, Kv = 35 (the fuzzy gains cost a few microseconds a step in puma_fuzzy,
nothing next to rne + accel here, so this favours the peer). Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np


def paper_reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's trajectory in degrees, converted to rad (same as PaperTrajectory)."""
    k = np.pi / 180.0
    s1, c1, s2, c2 = np.sin(t), np.cos(t), np.sin(2 * t), np.cos(2 * t)
    q = np.array([3 + 6 * (s1 + s2), 2 + 4 * (c1 + s2), 4 + 5 * (s1 + c2)])
    v = np.array([6 * (c1 + 2 * c2), 4 * (-s1 + 2 * c2), 5 * (c1 - 2 * s2)])
    a = np.array([6 * (-s1 - 4 * s2), 4 * (-c1 - 4 * s2), 5 * (-s1 - 4 * c2)])
    return k * q, k * v, k * a


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--dof", type=int, default=3, choices=(3, 6))
    ap.add_argument("--repeats", type=int, default=1, help="runs; the fastest counts")
    args = ap.parse_args()

    import roboticstoolbox as rtb

    p560 = rtb.models.DH.Puma560()
    robot = (
        p560
        if args.dof == 6
        else rtb.DHRobot(p560.links[:3], name="puma560_3dof", gravity=p560.gravity)
    )
    n = robot.n
    N = int(round(args.t_final / args.dt))
    t = np.arange(N + 1) * args.dt
    ref = [paper_reference(tk) for tk in t]  # sampled before the loop, as simulate() does
    Qd = np.zeros((N + 1, n))
    Vd = np.zeros((N + 1, n))
    Ad = np.zeros((N + 1, n))
    for k, (qd, vd, ad) in enumerate(ref):
        Qd[k, :3], Vd[k, :3], Ad[k, :3] = qd, vd, ad
    Kp, Kv, dt = 300.0, 35.0, args.dt
    LQ, LV, LA, LT = (np.empty((N + 1, n)) for _ in range(4))
    wall = cpu = np.inf
    for _ in range(max(1, args.repeats)):
        q = np.zeros(n)
        v = np.zeros(n)
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(N + 1):
            tau = robot.rne(q, v, Ad[k] + Kv * (Vd[k] - v) + Kp * (Qd[k] - q))
            a = robot.accel(q, v, tau)
            LQ[k], LV[k], LA[k], LT[k] = q, v, a, tau
            v = v + dt * a
            q = q + dt * v
        wall, cpu = min((wall, cpu), (time.perf_counter() - t0, time.process_time() - c0))
    err = np.abs(Qd[-1, :3] - LQ[-1, :3]).max()
    print(
        json.dumps(
            {
                "case": f"rtb_puma560_{n}dof",
                "steps": N,
                "wall_s": wall,
                "steps_per_s": N / wall,
                "steps_per_cpu_s": N / cpu,
                "final_error_rad": float(err),
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                "rtb_version": rtb.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
