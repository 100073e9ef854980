"""Peer: the same fuzzy CTC loop on MuJoCo, a plain Python loop over ``mj_step1``/``mj_step2``.

``mujoco`` is installed for the benchmark only (``pip install mujoco``), never a dependency of
the toolkit. The plant is :data:`puma_fuzzy.PUMA_URDF` loaded by MuJoCo's URDF importer with
``<mujoco><compiler inertiafromgeom="false" .../></mujoco>`` added to the URDF text (so the
URDF's inertias are used, not ones made up from the collision geometry). MuJoCo reads the URDF's
``<dynamics damping= friction=>`` as joint damping and friction loss, and its ``<limit>`` as
joint limits: all three are set to zero/off, and constraints (contacts, limits, friction loss)
are disabled. The Table I friction F(v) = Fv v + Fc sign(v) is then applied by the loop itself,
as puma_fuzzy's plant does (Pinocchio has no friction either): the plant gets ``tau - F(v)``
in ``qfrc_applied``. This keeps the two plants the same equation of motion.

One control step, as ``simulate(..., integrator="euler")`` does it:

1. ``mj_step1``: kinematics, mass matrix M(q) and bias C(q, v) v + G(q) at (q_k, v_k);
2. the errors, the fuzzy gains ``paper_scheduler().gains(e, edot)`` (the very scheduler
   puma_fuzzy uses, one compiled call: the gains cost the same in both loops), the commanded
   acceleration a_cmd = a_d + Kv edot + Kp e;
3. the CTC torque tau = M a_cmd (``mj_mulM``) + bias + F(v) (friction compensation);
4. ``qfrc_applied = tau - F(v)``, ``mj_step2``: forward acceleration and MuJoCo's Euler step,
   which is semi-implicit (v += dt a, q += dt v) when there is no damping to treat implicitly;
5. q, v, a, tau, Kp, Kv logged into preallocated arrays.

``--variant inverse`` uses the obvious user loop instead: ``mj_inverse`` at a_cmd for the CTC
torque and ``mj_step`` (two full passes of the pipeline a step). ``--gains fixed`` replaces the
scheduler by Kp = 300, Kv = 35.

Run: ``python benchmarks/_mujoco_peer.py --t-final 10`` (prints one JSON line); with
``--check`` it also runs ``pf.simulate`` on the same reference and reports the largest
joint-angle difference (deg).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

COMPILER = (
    '<mujoco><compiler inertiafromgeom="false" discardvisual="true" '
    'balanceinertia="false" fusestatic="false" angle="radian"/></mujoco>'
)


def load_model(dt: float):
    """MuJoCo model of the Puma URDF: URDF inertias, no damping/friction loss/limits/contacts."""
    import mujoco

    import puma_fuzzy as pf

    text = open(pf.PUMA_URDF, encoding="utf-8").read()
    head = text.index(">", text.index("<robot")) + 1
    m = mujoco.MjModel.from_xml_string(text[:head] + COMPILER + text[head:])
    m.opt.timestep = dt
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    m.opt.gravity[:] = (0.0, 0.0, -9.81)  # m/s^2, as Pinocchio's default
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    m.dof_armature[:] = 0.0
    m.jnt_limited[:] = 0
    D = mujoco.mjtDisableBit
    off = (D.mjDSBL_CONSTRAINT, D.mjDSBL_CONTACT, D.mjDSBL_LIMIT, D.mjDSBL_FRICTIONLOSS)
    for bit in (*off, D.mjDSBL_DAMPER, D.mjDSBL_SPRING):
        m.opt.disableflags |= int(bit)
    return m


def run(t_final: float, dt: float, gains: str = "fuzzy", variant: str = "step12") -> dict:
    """Run the loop; return the timing and the logged joint angles (rad)."""
    import mujoco

    import puma_fuzzy as pf

    m = load_model(dt)
    d = mujoco.MjData(m)
    robot = pf.load_puma()
    Fv = np.array(robot.viscous_friction, dtype=np.float64)  # N m s/rad
    Fc = np.array(robot.coulomb_friction, dtype=np.float64)  # N m
    n = m.nv
    N = int(round(t_final / dt))
    t = np.arange(N + 1) * dt
    Qd, Vd, Ad = pf.PaperTrajectory()(t)  # sampled before the loop, as simulate() does
    sched = pf.paper_scheduler(n) if gains == "fuzzy" else None
    kp_fixed, kv_fixed = np.full(n, 300.0), np.full(n, 35.0)
    LQ, LV, LA, LT, LKP, LKV = (np.empty((N + 1, n)) for _ in range(6))
    Ma = np.empty(n)
    qpos, qvel, qacc = d.qpos, d.qvel, d.qacc
    bias, applied = d.qfrc_bias, d.qfrc_applied
    step1, step2, mulM = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_mulM
    sign = np.sign
    t0, c0 = time.perf_counter(), time.process_time()
    if variant == "step12":
        for k in range(N + 1):
            step1(m, d)  # M(q_k), bias C v + G at (q_k, v_k)
            q = qpos.copy()
            v = qvel.copy()
            e = Qd[k] - q
            ed = Vd[k] - v
            if sched is not None:
                Kp, Kv = sched.gains(e, ed)
            else:
                Kp, Kv = kp_fixed, kv_fixed
            mulM(m, d, Ma, Ad[k] + Kv * ed + Kp * e)
            fr = Fv * v + Fc * sign(v)
            tau = Ma + bias + fr  # CTC torque with friction compensation
            applied[:] = tau - fr  # the plant's own friction
            step2(m, d)  # qacc at (q_k, v_k, tau), then semi-implicit Euler
            LQ[k] = q
            LV[k] = v
            LA[k] = qacc
            LT[k] = tau
            LKP[k] = Kp
            LKV[k] = Kv
    else:  # mj_inverse for the torque, mj_step for the plant
        for k in range(N + 1):
            q = qpos.copy()
            v = qvel.copy()
            e = Qd[k] - q
            ed = Vd[k] - v
            if sched is not None:
                Kp, Kv = sched.gains(e, ed)
            else:
                Kp, Kv = kp_fixed, kv_fixed
            qacc[:] = Ad[k] + Kv * ed + Kp * e
            mujoco.mj_inverse(m, d)
            fr = Fv * v + Fc * sign(v)
            tau = d.qfrc_inverse + fr
            applied[:] = tau - fr
            mujoco.mj_step(m, d)
            LQ[k] = q
            LV[k] = v
            LA[k] = qacc
            LT[k] = tau
            LKP[k] = Kp
            LKV[k] = Kv
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "case": f"mujoco_{gains}_{variant}",
        "steps": N,
        "wall_s": wall,
        "steps_per_s": N / wall,
        "steps_per_cpu_s": N / cpu,
        "mujoco_version": mujoco.__version__,
        "q": LQ,
        "tau": LT,
    }


def _zero_torque(robot):
    """A pf.Controller with tau = 0 (the arm falls under gravity and friction)."""
    import puma_fuzzy as pf

    class ZeroTorque(pf.Controller):
        def torque(self, t, q, v, q_d, v_d, a_d):
            return np.zeros_like(q)

    return ZeroTorque(robot)


def free_fall(t_final: float, dt: float) -> np.ndarray:
    """Joint angles (rad) of the MuJoCo plant under zero torque (gravity and friction only)."""
    import mujoco

    import puma_fuzzy as pf

    m = load_model(dt)
    d = mujoco.MjData(m)
    robot = pf.load_puma()
    Fv = np.array(robot.viscous_friction, dtype=np.float64)
    Fc = np.array(robot.coulomb_friction, dtype=np.float64)
    N = int(round(t_final / dt))
    LQ = np.empty((N + 1, m.nv))
    for k in range(N + 1):
        LQ[k] = d.qpos
        v = d.qvel
        d.qfrc_applied[:] = -(Fv * v + Fc * np.sign(v))
        mujoco.mj_step(m, d)
    return LQ


def check(t_final: float, dt: float) -> dict:
    """Compare with pf.simulate: joint angles (deg) and torques under the fuzzy CTC, and the
    joint angles of the arm falling under zero torque for 1 s.

    Under CTC with an exact model the joint angles hardly depend on the dynamics engine (the
    commanded acceleration is what each plant realises, if its inverse and forward dynamics
    agree with each other), so the torques, which do depend on M, C, G, are compared too, and
    the free fall checks the forward dynamics on its own.
    """
    import puma_fuzzy as pf

    robot = pf.load_puma()
    ref = pf.simulate(robot, pf.fuzzy_ctc(robot), "paper", t_final, dt, progress=False)
    out: dict = {}
    for variant in ("step12", "inverse"):
        got = run(t_final, dt, "fuzzy", variant)
        diff = np.degrees(np.abs(got["q"] - ref.q))
        k = int(diff.max(axis=1).argmax())
        tau_rel = np.abs(got["tau"] - ref.tau).max() / np.abs(ref.tau).max()
        out[variant] = {
            "max_diff_deg": float(diff.max()),
            "at_s": float(ref.t[k]),
            "max_tau_diff_rel": float(tau_rel),
        }
    out["max_tracking_error_deg"] = float(np.degrees(np.abs(ref.q_d - ref.q)).max())
    t_free = min(1.0, t_final)
    falls = pf.simulate(robot, _zero_torque(robot), "paper", t_free, dt, progress=False)
    q_mj = free_fall(t_free, dt)
    out["free"] = {
        "t_final": t_free,
        "max_diff_deg": float(np.degrees(np.abs(q_mj - falls.q)).max()),
        "max_travel_deg": float(np.degrees(np.abs(falls.q - falls.q[0])).max()),
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--gains", choices=("fuzzy", "fixed"), default="fuzzy")
    ap.add_argument("--variant", choices=("step12", "inverse"), default="step12")
    ap.add_argument("--check", action="store_true", help="compare with pf.simulate")
    args = ap.parse_args()
    run(0.2, args.dt, args.gains, args.variant)  # warm up (imports, compiled kernels)
    out = run(args.t_final, args.dt, args.gains, args.variant)
    del out["q"], out["tau"]
    if args.check:
        out["check"] = check(args.t_final, args.dt)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps(out))


if __name__ == "__main__":
    main()
