"""Benchmark: single and batch Puma simulations, against MuJoCo and the Robotics Toolbox.

Run: ``python benchmarks/bench_simulation.py [--rtb-python PATH] [--quick] [--json FILE]``
(about 5-6 minutes on 2 cores; ``--quick`` a few minutes). Peers, measured in the same run and
interleaved with our cases in rounds:

- MuJoCo (``pip install mujoco`` into this venv, for the benchmark only): the same fuzzy CTC
  loop in plain Python over ``mj_step1``/``mj_step2`` on the same URDF (``_mujoco_peer.py``);
  also checked to give the same joint angles as ``simulate``.
- The Robotics Toolbox for Python in its own interpreter, given by ``--rtb-python`` or the
  ``RTB_PYTHON`` environment variable (a venv with ``pip install roboticstoolbox-python``);
  its Puma560, fixed gains (``_rtb_peer.py``).

A missing peer prints "peer not available". Every case runs in a fresh subprocess so that its
peak memory (``ru_maxrss``) is its own. The machine's 1-minute load average is printed with
every case: the figures assume idle cores (other processes on a 2-core machine take their
share from every case), so figures are medians over interleaved rounds and ratios are medians
of per-round ratios. Beside each wall-clock rate, the "on-CPU" rate divides the same count
by the CPU time of the run (per worker): what the run would do with its cores to itself.

Cases (issues 9, 18, 19). Every run goes through the one loop, the compiled kernel; each case
records ``result.meta["law"]`` ("compiled" or "python callback") and
``meta["plant_dynamics"]`` ("generated" or why not):

1. single: fuzzy CTC on the Puma, 10 s, semi-implicit Euler at 1 kHz, every step logged
   (``simulate``); in the same rounds: the same with RK4 (RK4 time / Euler time), fixed
   gains, a user's numba law (:class:`CompiledSlidingModeCTC`, the compiled sliding-mode CTC
   of docs/controllers.md; its time / the built-in fuzzy CTC's), a user's numpy ``torque()``
   (:class:`SlidingModeCTC`, run by the kernel as a Python callback; steps/s), the generated
   RNEA + ABA alone from a numba loop (``dynamics``: the kernel's own work per step is the
   fuzzy run's time per step minus this), the MuJoCo and RTB loops and a C loop of the
   fixed-gain step (``_c_step_peer.c``). Then the MuJoCo agreement check and ``breakdown``
   (what the numpy pieces of a Python ``torque()`` cost per call).
2. batch: 1000 plants with distinct parameters (``PlantUncertainty``), fuzzy CTC, metrics
   only (``log_every=0``), workers auto (2 here): 10 s with Euler, and the user's numba law
   10 s; fixed gains, measurement noise and the user's numpy ``torque()`` 5 s; RK4 2 s;
   ``mujoco.rollout`` of 1000 models; the dynamics alone at 1000 rows (the kernel's own work
   per plant-step on CPU time, per worker). Plant-steps/s; wall time includes building the
   models and forking. Then q logged every step in float64 (compared with single
   simulations of 4 plants) and every signal in float32 (peak memory).
3. small batches as an optimiser runs them: 24, 96, 192 plants, one process (``workers=1``),
   fuzzy CTC, 2 s, metrics only; at 192 rows fixed gains and the C loop, the dynamics alone
   (the kernel's own work per plant-step), and the study's realistic loop (``pf.Sensor``:
   2**18-count encoder, velocity by filtered differences, one-period delay, noise; the
   tuner's fuzzy family as a ``StackedScheduler`` of per-row blocks) beside the plain fuzzy
   batch under the same options (ZOH 1 kHz, ``torque_limit="urdf"``).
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

import numpy as np
from numba import njit

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

import puma_fuzzy as pf  # noqa: E402
from puma_fuzzy.model import native  # noqa: E402
from puma_fuzzy.sim import stages  # noqa: E402

TARGET_SINGLE = 700_000  # steps/s (issue 19)
TARGET_RATIO_FIXED = 1.3  # fuzzy time within 1.3x of fixed-gain time
TARGET_VS_MUJOCO = 15.0  # x the MuJoCo Python loop (issue 19)
TARGET_VS_RTB = 10.0
TARGET_BATCH = 2_500_000  # plant-steps/s, 1000 plants, 2 cores (issue 19)
TARGET_VS_ROLLOUT = 2.5  # x mujoco.rollout of the same 1000 models, 2 threads (issue 19)
TARGET_SMALL = 1_500_000  # plant-steps/s, 192 rows, one process (issue 19)
TARGET_VS_C = 1.3  # our time within 1.3x of a C loop of the same step (issue 19)
TARGET_USER_LAW = 1.2  # a user's numba law: time within 1.2x of the built-in fuzzy CTC (issue 18)
TARGET_RK4 = 4.5  # RK4 time at most 4.5x Euler's (issue 18)
TARGET_REALISTIC = 0.77  # x the plain fuzzy batch, 192 rows, one process (issue 18)
TARGET_KERNEL_SINGLE = 1.0  # us per step besides RNEA + ABA, B = 1 (issue 18)
TARGET_KERNEL_BATCH = 0.3  # us per plant-step besides RNEA + ABA, batches (issue 18)
TARGET_EQUAL = 1e-12  # rad, batch vs single
TARGET_MUJOCO_DEG = 1e-3  # deg, MuJoCo vs simulate


class SlidingModeCTC(pf.Controller):
    r"""A user's own controller in plain numpy: computed torque with a sliding surface.

    .. math::
        s = \dot e + \lambda e,\qquad
        \tau = \hat M(q)\big(\ddot q_d + \lambda\dot e + k\,\mathrm{sat}(s/\phi)\big)
        + \hat C\dot q + \hat G + \hat F(\dot q)

    Only ``torque()`` is written, so the kernel calls it back in Python every control update
    (``result.meta["law"] == "python callback"``). ``self.model`` is the controller's model
    of each row, bound by the simulator.
    """

    def __init__(self, robot, lam=20.0, k=50.0, phi=0.1):
        super().__init__(robot, name="sliding-mode CTC")
        self.lam = lam  # 1/s
        self.k = k  # rad/s^2
        self.phi = phi  # rad/s, boundary layer

    def torque(self, t, q, v, q_d, v_d, a_d):  # noqa: D102 - documented in the class
        e = q_d - q
        ed = v_d - v
        s = ed + self.lam * e
        a = a_d + self.lam * ed + self.k * np.clip(s / self.phi, -1.0, 1.0)
        return self.model.inverse_dynamics(q, v, a)


@pf.law_stage
def sliding_mode_law(t, q, v, qd, vd, ad, g, F, I, dyn, tau):  # noqa: E741 - stage signature
    """a = a_d + lam e' + k tanh(s / phi), s = e' + lam e; tau = M a + C v + G + F(v).

    The compiled sliding-mode CTC of docs/controllers.md ("A law at compiled speed"), defined
    in this file so that numba caches it on disk.
    """
    B, n = q.shape
    lam, phi, rows = F[0], F[1], I[0]  # F = lam, phi, k (rows x n); rows = 1 or B
    a = np.empty_like(q)
    for b in range(B):
        r = 0 if rows == 1 else b
        for j in range(n):
            e, ed = qd[b, j] - q[b, j], vd[b, j] - v[b, j]
            a[b, j] = ad[b, j] + lam * ed + F[2 + r * n + j] * np.tanh((ed + lam * e) / phi)
    status = stages.inverse_dynamics(dyn, q, v, a, tau)
    return status if status != stages.OK else stages.add_friction(dyn, v, tau)


class CompiledSlidingModeCTC(pf.Controller):
    """A user's law at compiled speed: :func:`sliding_mode_law` as the kernel's law stage."""

    row_parameters = ("k",)

    def __init__(self, robot, lam=20.0, k=60.0, phi=0.05, **kwargs):
        super().__init__(robot, name="sliding-mode CTC (numba law)", **kwargs)
        self.lam, self.phi = float(lam), float(phi)  # 1/s, rad/s
        self.k = np.asarray(k, dtype=float) * np.ones(self.n_joints)  # rad/s^2

    def law_stage(self, n_rows):  # noqa: D102 - documented in the class
        k = self.k.reshape(-1, self.n_joints)
        F = np.concatenate([[self.lam, self.phi], k.ravel()])
        return pf.LawStage(sliding_mode_law, F=F, I=np.array([k.shape[0]]))


def _peak_mb() -> float:
    """Peak resident memory (MB) of this process plus the largest of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return (own + kids) / 1024.0


def _cpu() -> float:
    """CPU seconds (user + system) of this process and its reaped children (forked workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _plants(B: int, seed: int = 6):
    nominal = pf.load_puma()
    u = pf.PlantUncertainty(
        mass_scale=(pf.Uniform(0.7, 1.3),) * 3,
        inertia_scale=(pf.Uniform(0.7, 1.3),) * 3,
        friction_scale=pf.TruncatedNormal(1.0, 0.3, 0.4, 1.6),
        payload_mass=pf.Uniform(0.0, 3.0),
    )
    table = u.sample(B, seed, n_bodies=3, n_joints=3)
    return nominal, u.plants(nominal, table)


def _controller(robot, gains: str):
    if gains == "fuzzy":
        return pf.fuzzy_ctc(robot)
    if gains == "fixed":
        return pf.classical_ctc(robot)
    if gains == "user":
        return SlidingModeCTC(robot)
    if gains == "user_numba":
        return CompiledSlidingModeCTC(robot)
    raise ValueError(f"gains must be fuzzy, fixed, user or user_numba; got {gains!r}")


# ---------------------------------------------------------------------------- cases (in a child)
def case_single(kind: str, integrator: str, t_final: float, repeats: int) -> dict:
    """One ``simulate`` of the Puma, every step logged; the best of ``repeats`` runs.

    Before them: a short run (numba's cache loads), then two runs of full length, the first of
    which is reported as ``first_run_s`` (its arrays are new memory to the process: the
    allocator maps and faults in pages that later runs reuse). ``kernel_s``: the time inside
    the kernel (:func:`~puma_fuzzy.sim.kernel.advance`) of the best run, the step alone.
    """
    from puma_fuzzy.sim import core

    robot = pf.load_puma()
    ctrl = _controller(robot, kind)
    opts = dict(integrator=integrator, progress=False)
    pf.simulate(robot, ctrl, "paper", 0.2, 1e-3, **opts)  # load the compiled code
    t0 = time.perf_counter()
    pf.simulate(robot, ctrl, "paper", t_final, 1e-3, **opts)
    first = time.perf_counter() - t0
    pf.simulate(robot, ctrl, "paper", t_final, 1e-3, **opts)
    advance = core.kernel.advance
    inside = [0.0]

    def timed(*args):
        t = time.perf_counter()
        try:
            return advance(*args)
        finally:
            inside[0] += time.perf_counter() - t

    times = []
    core.kernel.advance = timed
    try:
        for _ in range(repeats):
            inside[0] = 0.0
            t0, c0 = time.perf_counter(), _cpu()
            r = pf.simulate(robot, ctrl, "paper", t_final, 1e-3, **opts)
            times.append((time.perf_counter() - t0, _cpu() - c0, inside[0]))
    finally:
        core.kernel.advance = advance
    steps = r.n_samples - 1
    wall, cpu, kernel_s = min(times)
    return {
        "case": f"single_{kind}_{integrator}",
        "law": r.meta.get("law"),
        "plant_dynamics": r.meta.get("plant_dynamics"),
        "steps": steps,
        "wall_s": wall,
        "kernel_s": kernel_s,
        "first_run_s": first,
        "steps_per_s": steps / wall,
        "steps_per_cpu_s": steps / cpu,
        "peak_rss_mb": _peak_mb(),
    }


def _mujoco_module():
    sys.path.insert(0, HERE)
    import _mujoco_peer

    return _mujoco_peer


def case_mujoco(gains: str, variant: str, t_final: float, repeats: int = 1) -> dict:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return {
            "case": f"mujoco_{gains}_{variant}",
            "error": "peer not available (pip install mujoco, into this venv)",
        }
    peer = _mujoco_module()
    peer.run(0.2, 1e-3, gains, variant)  # warm up
    out = min(
        (peer.run(t_final, 1e-3, gains, variant) for _ in range(repeats)),
        key=lambda r: r["wall_s"],
    )
    del out["q"], out["tau"]
    out["peak_rss_mb"] = _peak_mb()
    return out


def case_mujoco_check(t_final: float) -> dict:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return {"case": "mujoco_check", "error": "peer not available (pip install mujoco)"}
    return {"case": "mujoco_check", **_mujoco_module().check(t_final, 1e-3)}


def case_profile(t_final: float) -> dict:
    import cProfile
    import io
    import pstats

    robot = pf.load_puma()
    ctrl = pf.fuzzy_ctc(robot)
    pf.simulate(robot, ctrl, "paper", 0.2, 1e-3, progress=False)
    prof = cProfile.Profile()
    prof.enable()
    pf.simulate(robot, ctrl, "paper", t_final, 1e-3, progress=False)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(14)
    return {"case": "single_fuzzy_profile", "profile": out.getvalue()}


def case_breakdown(t_final: float, reps: int = 20000) -> dict:
    """Microseconds per call of the numpy pieces a Python ``torque()`` calls (B = 1 arrays).

    What a controller that only writes ``torque()`` pays per control update in its callback
    (the controller's model, the scheduler, one numpy operation), beside the whole step of the
    single fuzzy run and the generated RNEA + ABA from compiled code (:func:`case_dynamics`).
    """
    import pinocchio as pin

    from puma_fuzzy.model.dynamics import RobotDynamics

    robot = pf.load_puma()
    m, d = robot.model, robot.model.createData()
    model = RobotDynamics.shared(robot)
    fuzzy = pf.fuzzy_ctc(robot).bind(model)
    fixed = pf.classical_ctc(robot).bind(model)
    sched = pf.paper_scheduler()
    rng = np.random.default_rng(1)
    q, v, qd, vd, ad, tau = (rng.uniform(-0.5, 0.5, (1, 3)) for _ in range(6))
    e, ed = qd - q, vd - v
    calls = {
        "pin.rnea, bare": lambda: pin.rnea(m, d, q[0], v[0], ad[0]),
        "pin.aba, bare": lambda: pin.aba(m, d, q[0], v[0], tau[0]),
        "scheduler.gains(e, edot)": lambda: sched.gains(e, ed),
        "fuzzy CTC: controller.command": lambda: fuzzy.command(0.0, q, v, qd, vd, ad),
        "fixed CTC: controller.command": lambda: fixed.command(0.0, q, v, qd, vd, ad),
        "model.inverse_dynamics (RNEA + friction)": lambda: model.inverse_dynamics(q, v, ad),
        "plant: forward_dynamics (aba + friction)": lambda: model.forward_dynamics(q, v, tau),
        "friction F(v)": lambda: model.friction(v),
        "one numpy op on (1, 3), q + dt * v": lambda: q + 1e-3 * v,
    }
    out: dict = {"case": "breakdown", "us": {}}
    for name, fn in calls.items():
        fn()
        best = min(timeit_once(fn, reps) for _ in range(5))
        out["us"][name] = best * 1e6
    dyn = case_dynamics(1)
    if "us_per_plant_step" in dyn:
        out["us"]["generated rnea + aba from compiled code"] = dyn["us_per_plant_step"]
    ctrl = pf.fuzzy_ctc(robot)
    pf.simulate(robot, ctrl, "paper", 0.2, 1e-3, progress=False)
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        r = pf.simulate(robot, ctrl, "paper", t_final, 1e-3, progress=False)
        walls.append(time.perf_counter() - t0)
    out["us"]["whole step of simulate, fuzzy CTC"] = min(walls) / (r.n_samples - 1) * 1e6
    return out


@njit(cache=True)
def _dynamics_loop(N, fns, hc, hp, world, q, v, a, tau, ddq):  # pragma: no cover - compiled
    """N steps of the dynamics of a step: RNEA on the controller's model, ABA on each plant."""
    B, n = q.shape
    shared = hp.shape[0] == 1
    off = n * 8
    for _ in range(N):
        for b in range(B):
            o = b * off
            native.call_rnea(fns[0], hc[0], q.ctypes.data + o, v.ctypes.data + o,
                             a.ctypes.data + o, tau.ctypes.data + o)  # fmt: skip
            native.call_aba(fns[1], hp[0] if shared else hp[b], q.ctypes.data + o,
                            v.ctypes.data + o, tau.ctypes.data + o, ddq.ctypes.data + o,
                            world)  # fmt: skip


def case_dynamics(B: int, reps: int = 5) -> dict:
    """Microseconds per plant-step of the generated RNEA + ABA alone, from compiled code.

    What one step of ``simulate_batch`` (fuzzy CTC, the plants of :func:`_plants`) spends in
    the dynamics: the controller's RNEA on the nominal model and each plant's ABA, called
    through ``puma_fuzzy.model.native`` from a numba loop over B rows, as the kernel calls
    them. The kernel's own work per plant-step is a run's time per plant-step minus this.
    """
    from puma_fuzzy.model.dynamics import RobotDynamics

    nominal, plants = _plants(B) if B > 1 else (pf.load_puma(), [pf.load_puma()])
    ctrl_rows = RobotDynamics.shared(nominal).native_rows()
    plant_rows = RobotDynamics.per_row(plants).native_rows()
    if isinstance(ctrl_rows, str) or isinstance(plant_rows, str):
        return {"case": f"dynamics_B{B}", "error": f"no generated dynamics: {native.status()}"}
    fns = np.array([ctrl_rows.rnea_fn, plant_rows.aba_fn], dtype=np.int64)
    rng = np.random.default_rng(2)
    q, v, a = (rng.uniform(-0.5, 0.5, (B, 3)) for _ in range(3))
    tau, ddq = np.empty((B, 3)), np.empty((B, 3))
    args = (fns, ctrl_rows.handles, plant_rows.handles, plant_rows.world, q, v, a, tau, ddq)
    _dynamics_loop(2, *args)
    N = max(200, 200_000 // B)
    best = 1e9
    for _ in range(reps):
        t0 = time.perf_counter()
        _dynamics_loop(N, *args)
        best = min(best, (time.perf_counter() - t0) / (N * B))
    out = {"case": f"dynamics_B{B}", "plants": B, "us_per_plant_step": best * 1e6}
    out["steps_per_s" if B == 1 else "plant_steps_per_s"] = 1.0 / best
    out["wall_s"] = best * N * B
    return out


def _c_loop_input(B: int, t_final: float, tmp: str) -> tuple[str, str, int, list, object]:
    """Write the C loop's input file (see ``_c_step_peer.c``); return it with the library."""
    nominal, plants = _plants(B) if B > 1 else (pf.load_puma(), [pf.load_puma()])
    dyn = native.dynamics_for(nominal.model)
    N = round(t_final / 1e-3)
    t = np.arange(N + 1) * 1e-3
    qd, vd, ad = pf.PaperTrajectory()(t)
    ctrl = pf.classical_ctc(nominal)
    n = 3
    parts = [np.array([n, dyn.n_params], float), native.parameters(nominal.model),
             nominal.viscous_friction, nominal.coulomb_friction]  # fmt: skip
    for p in plants:
        parts += [native.parameters(p.model), p.viscous_friction, p.coulomb_friction]
    parts += [np.full(n, ctrl.Kp[0] if np.ndim(ctrl.Kp) else ctrl.Kp), np.full(n, 35.0)]
    parts += [np.array([1e-3]), qd.ravel(), vd.ravel(), ad.ravel(), np.zeros(B * n)]
    inp = os.path.join(tmp, "in.bin")
    np.concatenate([np.ravel(x) for x in parts]).astype(np.float64).tofile(inp)
    return inp, str(dyn.path), N, plants, ctrl


def case_c_loop(B: int, t_final: float, log: bool) -> dict:
    """The fixed-gain CTC step in plain C with the same generated functions (``_c_step_peer.c``).

    Same plants, reference, gains, friction and integrator as ``case_batch(gains="fixed")``
    (B > 1, metrics only) or ``case_single("fixed")`` (B = 1, every step logged); the final
    joint angles are checked against ``simulate_batch``'s.
    """
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        inp, lib, N, plants, ctrl = _c_loop_input(B, t_final, tmp)
        exe = os.path.join(tmp, "c_step")
        subprocess.run(["cc", "-O3", "-o", exe, os.path.join(HERE, "_c_step_peer.c"), "-ldl",
                        "-lm"], check=True)  # fmt: skip
        best = 1e9
        for _ in range(3):
            out = subprocess.run([exe, lib, inp, str(B), str(N), str(int(log))],
                                 capture_output=True, text=True, check=True)  # fmt: skip
            secs, checksum = (float(x) for x in out.stdout.split())
            best = min(best, secs)
    kw = dict(log_every=1) if log else dict(log_every=1, signals=("q",))
    ours = pf.simulate_batch(plants, ctrl, "paper", t_final, 1e-3, progress=False, workers=1, **kw)
    rate = B * N / best
    return {
        "case": f"c_loop_B{B}" + ("_logged" if log else ""),
        "plants": B,
        "steps_per_s" if B == 1 else "plant_steps_per_s": rate,
        "wall_s": best,
        "checksum_rel_diff": abs(checksum - float(ours.q[-1].sum())) / abs(checksum),
    }


def case_pairs(t_final: float, repeats: int) -> dict:
    """Ours and the peers in ONE process, interleaved: the fuzzy run against the MuJoCo loop,
    the fixed-gain step against the C loop (its program built as a library and called here).

    On this machine a whole process runs up to about 1.6x slower or faster than the next one
    (the same code, idle machine: its memory and placement), so a ratio of two processes
    carries that factor; within one process it cancels. Medians of ``repeats`` interleaved
    runs; the step of ours is the time inside the kernel (``case_single``'s ``kernel_s``).
    """
    import ctypes
    import tempfile

    out: dict = {"case": "pairs"}
    fuzzy, fixed, mj, c_s = [], [], [], []
    try:
        import mujoco  # noqa: F401

        peer = _mujoco_module()
        peer.run(0.2, 1e-3, "fuzzy", "step12")
        have_mujoco = True
    except ImportError:
        have_mujoco = False
    with tempfile.TemporaryDirectory() as tmp:
        inp, lib_path, N, _, _ = _c_loop_input(1, t_final, tmp)
        so = os.path.join(tmp, "c_step.so")
        src = os.path.join(HERE, "_c_step_peer.c")
        cmd = ["cc", "-O3", "-shared", "-fPIC", "-Dmain=pf_c_step_main", "-o", so, src, "-ldl"]
        subprocess.run([*cmd, "-lm"], check=True)
        clib = ctypes.CDLL(so)
        libc = ctypes.CDLL(None)

        def c_loop(log: str = "1") -> float:
            """Run the C program once here; its printed seconds (stdout caught in a file).

            log "1": the plain step (four signals logged); "2": the kernel's step (the torque
            limit, Kp and Kv logged, the divergence test).
            """
            args = ("c_step", lib_path, inp, "1", str(N), log)
            argv = (ctypes.c_char_p * 6)(*(x.encode() for x in args))
            path = os.path.join(tmp, "out.txt")
            sys.stdout.flush()
            saved = os.dup(1)
            with open(path, "w") as fh:
                os.dup2(fh.fileno(), 1)
                try:
                    clib.pf_c_step_main(6, argv)
                    libc.fflush(None)
                finally:
                    os.dup2(saved, 1)
                    os.close(saved)
            with open(path) as fh:
                return float(fh.read().split()[0])

        c_loop()
        c_full: list[float] = []
        for _ in range(repeats):
            fuzzy.append(case_single("fuzzy", "euler", t_final, 1))
            fixed.append(case_single("fixed", "euler", t_final, 1))
            if have_mujoco:
                mj.append(peer.run(t_final, 1e-3, "fuzzy", "step12")["steps_per_s"])
            c_s.append(c_loop())
            c_full.append(c_loop("2"))
    med = statistics.median
    out["fuzzy_steps_per_s"] = med(r["steps_per_s"] for r in fuzzy)
    out["fixed_kernel_over_c"] = med(r["kernel_s"] / c for r, c in zip(fixed, c_s, strict=True))
    out["fixed_kernel_over_c_same_step"] = med(
        r["kernel_s"] / c for r, c in zip(fixed, c_full, strict=True)
    )
    out["c_same_step_over_c"] = med(f / c for f, c in zip(c_full, c_s, strict=True))
    out["fixed_time_over_c"] = med(r["wall_s"] / c for r, c in zip(fixed, c_s, strict=True))
    out["c_steps_per_s"] = med(N / c for c in c_s)
    if mj:
        out["mujoco_steps_per_s"] = med(mj)
        out["fuzzy_vs_mujoco"] = med(r["steps_per_s"] / m for r, m in zip(fuzzy, mj, strict=True))
    return out


def case_rollout(B: int, t_final: float, threads: int = 2) -> dict:
    """``mujoco.rollout`` (C, open loop, Euler) of B distinct Puma models, ``threads`` threads.

    Each model scales the URDF's link masses and inertias by its own factors (0.6..1.4); zero
    applied torque (the arm falls under gravity), no contacts or constraints.
    """
    import copy

    import mujoco
    from mujoco import rollout

    sys.path.insert(0, HERE)
    from _mujoco_peer import load_model

    base = load_model(1e-3)
    rng = np.random.default_rng(3)
    models = []
    for _ in range(B):
        m = copy.copy(base)
        s = rng.uniform(0.6, 1.4, m.nbody)
        m.body_mass[:] = base.body_mass * s
        m.body_inertia[:] = base.body_inertia * s[:, None]
        models.append(m)
    datas = [mujoco.MjData(base) for _ in range(threads)]
    nstep = round(t_final / 1e-3)
    state0 = np.zeros((B, mujoco.mj_stateSize(base, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    rollout.rollout(models, datas, state0, nstep=10, persistent_pool=True)  # warm
    best = 1e9
    for _ in range(3):
        t0 = time.perf_counter()
        state, _ = rollout.rollout(models, datas, state0, nstep=nstep, persistent_pool=True)
        best = min(best, time.perf_counter() - t0)
    assert np.isfinite(state).all()
    return {
        "case": f"mujoco_rollout_B{B}_t{threads}",
        "plants": B,
        "plant_steps_per_s": B * nstep / best,
        "wall_s": best,
    }


def case_build(tmp_cache: str) -> dict:
    """Seconds to build the generator and the Puma's library in an empty cache; load time."""
    os.environ["PUMA_FUZZY_CACHE_DIR"] = tmp_cache
    robot = pf.load_puma()
    t0 = time.perf_counter()
    native.build_generator()
    t1 = time.perf_counter()
    native.dynamics_for(robot.model)
    t2 = time.perf_counter()
    native._reset()
    t3 = time.perf_counter()
    native.dynamics_for(robot.model)  # a later process: check and load only
    t4 = time.perf_counter()
    return {
        "case": "build",
        "generator_s": t1 - t0,
        "puma_library_s": t2 - t1,
        "load_ms": (t4 - t3) * 1e3,
    }


def timeit_once(fn, reps: int) -> float:
    """Seconds per call of fn over reps calls."""
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def case_batch(
    B: int,
    t_final: float,
    log: str = "metrics",
    check: int = 0,
    gains: str = "fuzzy",
    integrator: str = "euler",
    noise: bool = False,
    workers: int | None = None,
) -> dict:
    nominal, plants = _plants(B)
    ctrl = _controller(nominal, gains)
    kw = {
        "metrics": dict(log_every=0),
        "float32": dict(log_every=1, log_dtype=np.float32),
        "q64": dict(log_every=1, signals=("q",)),
    }[log]
    if noise:
        kw["noise"] = pf.MeasurementNoise(std_q=1e-4, std_v=1e-3, seed=9)  # rad, rad/s
    opts = dict(integrator=integrator, progress=False, workers=workers)
    pf.simulate_batch(plants[:8], ctrl, "paper", 1.1, 1e-3, **{**opts, "workers": 1})  # warm up
    if workers == 1:  # one process: its memory too, as in case_single (forked workers are new)
        pf.simulate_batch(plants, ctrl, "paper", t_final, 1e-3, **opts, **kw)
    t0, c0 = time.perf_counter(), _cpu()
    res = pf.simulate_batch(plants, ctrl, "paper", t_final, 1e-3, **opts, **kw)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    steps = res.n_steps
    name = f"batch{B}_{gains}" + ("" if integrator == "euler" else f"_{integrator}")
    name += ("_noise" if noise else "") + f"_{log}" + ("" if workers is None else f"_w{workers}")
    out = {
        "case": name,
        "plants": B,
        "steps": steps,
        "wall_s": wall,
        "plant_steps_per_s": B * steps / wall,
        # on-CPU rate: over the CPU time of this process and its workers, per worker
        "plant_steps_per_cpu_s": B * steps * res.meta["workers"] / cpu,
        "log_mb": res.memory_bytes() / 1e6,
        "workers": res.meta["workers"],
        "method": res.meta["method"],
        "law": res.meta.get("law"),
        "plant_dynamics": res.meta.get("plant_dynamics"),
        "diverged": int(np.count_nonzero(res.diverged)),
        "median_rms_error_deg": float(np.degrees(np.median(res.metrics["rms_error"]))),
    }
    if check:
        worst = 0.0
        idx = np.linspace(0, B - 1, check).round().astype(int)
        for i in idx:
            single = pf.simulate(plants[i], ctrl, "paper", t_final, 1e-3, progress=False)
            if "q" in res.signals and res.q.dtype == np.float64:
                worst = max(worst, float(np.abs(res.q[:, i] - single.q).max()))
            else:  # compare the full-rate metrics (float64) with the single run's
                m = pf.compute_metrics(single)
                for key in ("rms_error", "max_error", "iae", "peak_torque"):
                    ref = getattr(m, key)
                    dev = np.abs(res.metrics[key][i] - ref).max() / max(np.abs(ref).max(), 1e-300)
                    worst = max(worst, float(dev))
        out["checked_plants"] = int(idx.size)
        out["max_deviation_vs_single"] = worst
    out["peak_rss_mb"] = _peak_mb()
    return out


def case_realistic(B: int, t_final: float, loop: str) -> dict:
    """The study's realistic loop, or the plain fuzzy batch under the same options, B rows.

    ``loop="realistic"``: the study's sensor (``pf.Sensor``: encoder of 2**18 counts per
    revolution, velocity by filtered differences at 200 Hz, one-period delay, std_q = 2e-5 rad
    of noise; ``studies.study.STANDARD``) and B candidates of the tuner's fuzzy family with the
    peak on its 0.1 grid, sorted as ``tune`` sorts them: a ``StackedScheduler`` of per-row fuzzy
    blocks (``FuzzyFamily.build``). ``loop="plain"``: one shared ``fuzzy_ctc``, no sensor.
    Both: the plants of :func:`_plants`, ZOH at 1 kHz, ``torque_limit="urdf"``, random starts
    within 9 deg, metrics only, one process (``workers=1``), as the tuner runs them.
    """

    from puma_fuzzy.studies import study
    from puma_fuzzy.studies.families import FuzzyFamily, Param

    nominal, plants = _plants(B)
    n = int(nominal.nv)
    rng = np.random.default_rng(7)
    q0 = np.deg2rad(rng.uniform(-9.0, 9.0, (B, n)))
    opts = dict(torque_limit="urdf")
    kw = dict(q0=q0, log_every=0, workers=1, progress=False, control="zoh", control_dt=1e-3)
    if loop == "plain":
        ctrl = pf.fuzzy_ctc(nominal, **opts)
    elif loop == "realistic":
        s = study.STANDARD
        kw["sensor"] = pf.Sensor(
            counts_per_rev=s.counts_per_rev, velocity="difference",
            velocity_cutoff=s.velocity_cutoff, delay=s.delay,
            noise=pf.MeasurementNoise(std_q=s.std_q, seed=1),
        )  # fmt: skip
        kp = Param(50.0, 5000.0, log=True, per_joint=True)
        fam = FuzzyFamily(Kp_min=kp, Kv_min=Param(5.0, 200.0, log=True, per_joint=True))
        sys.path.insert(0, HERE)
        from bench_tune import _candidates  # B random candidates, as the tuner's batches

        params = _candidates(fam, B, n, seed=7)
        ctrl = fam.build(nominal, fam.complete(params, B, n), **opts)
    else:
        raise ValueError(f"loop must be plain or realistic; got {loop!r}")
    pf.simulate_batch(plants, ctrl, "paper", 0.05, 1e-3, **kw)  # load the compiled code
    pf.simulate_batch(plants, ctrl, "paper", t_final, 1e-3, **kw)  # and its memory (case_single)
    t0, c0 = time.perf_counter(), _cpu()
    res = pf.simulate_batch(plants, ctrl, "paper", t_final, 1e-3, **kw)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    return {
        "case": f"batch{B}_{loop}_w1",
        "plants": B,
        "steps": res.n_steps,
        "wall_s": wall,
        "plant_steps_per_s": B * res.n_steps / wall,
        "plant_steps_per_cpu_s": B * res.n_steps / cpu,
        "law": res.meta.get("law"),
        "plant_dynamics": res.meta.get("plant_dynamics"),
        "controller": type(ctrl).__name__,
        "scheduler": type(getattr(ctrl, "scheduler", None)).__name__,
        "diverged": int(np.count_nonzero(res.diverged)),
        "peak_rss_mb": _peak_mb(),
    }


def case_realistic_pair(B: int, t_final: float, repeats: int) -> dict:
    """:func:`case_realistic`'s two loops in ONE process, interleaved (see :func:`case_pairs`):
    the median over ``repeats`` of realistic / plain plant-steps/s."""
    ratios = []
    for _ in range(repeats):
        plain = case_realistic(B, t_final, "plain")["plant_steps_per_s"]
        real = case_realistic(B, t_final, "realistic")["plant_steps_per_s"]
        ratios.append(real / plain)
    return {"case": f"realistic_pair_B{B}", "realistic_vs_plain": statistics.median(ratios),
            "all_ratios": ratios}  # fmt: skip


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


CASES = {
    "single": case_single,
    "mujoco": case_mujoco,
    "mujoco_check": case_mujoco_check,
    "profile": case_profile,
    "breakdown": case_breakdown,
    "batch": case_batch,
    "realistic": case_realistic,
    "realistic_pair": case_realistic_pair,
    "dynamics": case_dynamics,
    "engine": case_engine,
    "c_loop": case_c_loop,
    "pairs": case_pairs,
    "rollout": case_rollout,
    "build": case_build,
}


# ---------------------------------------------------------------------------- driver
def _child(name: str, **kwargs) -> dict:
    cmd = [sys.executable, __file__, "--case", name, "--kwargs", json.dumps(kwargs)]
    load = os.getloadavg()[0]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or ["?"]
        return {"case": kwargs.get("label", name), "error": tail[0]}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load_before"] = round(load, 2)
    return out


def _peer(rtb_python: str | None, t_final: float, dof: int, repeats: int = 1) -> dict:
    case = f"rtb_puma560_{dof}dof"
    if not rtb_python:
        return {
            "case": case,
            "error": "peer not available (pass --rtb-python "
            "PATH or set RTB_PYTHON to a venv with roboticstoolbox-python)",
        }
    cmd = [rtb_python, os.path.join(HERE, "_rtb_peer.py"), "--t-final", str(t_final)]
    cmd += ["--dof", str(dof), "--repeats", str(repeats)]
    load = os.getloadavg()[0]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        return {"case": case, "error": f"peer not available: {exc}"}
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or ["?"]
        return {"case": case, "error": f"peer not available: {tail[0]}"}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load_before"] = round(load, 2)
    return out


def _line(r: dict) -> str:
    if "error" in r:
        return f"  {r['case']:<34} {r['error']}"
    parts = [f"  {r['case']:<34}"]
    for key, fmt in (
        ("steps_per_s", "{:>10,.0f} steps/s"),
        ("plant_steps_per_s", "{:>12,.0f} plant-steps/s"),
        ("steps_per_cpu_s", "on-CPU {:,.0f}/s"),
        ("plant_steps_per_cpu_s", "on-CPU {:,.0f}/s"),
        ("wall_s", "wall {:.2f} s"),
        ("peak_rss_mb", "peak {:.0f} MB"),
        ("log_mb", "log {:.0f} MB"),
        ("max_deviation_vs_single", "dev {:.1e}"),
        ("load_before", "load {:.2f}"),
        ("workers", "workers {}"),
        ("law", "law: {}"),
    ):
        if key in r:
            parts.append(fmt.format(r[key]))
    if r.get("plant_dynamics") not in (None, "generated"):
        parts.append(f"plant dynamics: {r['plant_dynamics']}")
    return "  ".join(parts)


def _rounds(specs: list, rounds: int, key: str) -> dict[str, list[dict]]:
    """Run the cases of ``specs`` (label, thunk) interleaved ``rounds`` times; print each round."""
    runs: dict[str, list[dict]] = {label: [] for label, _ in specs}
    for r in range(rounds):
        for label, thunk in specs:
            res = thunk()
            res["label"] = label
            runs[label].append(res)
        print(
            f"  round {r + 1}: "
            + ", ".join(
                f"{label} "
                + (f"{x[-1][key]:,.0f}" if key in x[-1] else "n/a")
                + f" (load {x[-1].get('load_before', float('nan')):.2f})"
                for label, x in runs.items()
            ),
            flush=True,
        )
    return runs


def _median(runs: list[dict], key: str) -> dict:
    """The first run with ``key`` replaced by the median over the runs (and their spread)."""
    ok = [x for x in runs if key in x]
    if not ok:
        return dict(runs[-1])
    out = dict(ok[0])
    out[key] = statistics.median(x[key] for x in ok)
    out["wall_s"] = statistics.median(x["wall_s"] for x in ok)
    out["all_" + key] = [x[key] for x in ok]
    for extra in ("steps_per_cpu_s", "plant_steps_per_cpu_s"):
        if all(extra in x for x in ok):
            out[extra] = statistics.median(x[extra] for x in ok)
    out["load_before"] = statistics.median(x["load_before"] for x in ok)
    out["rounds"] = len(ok)
    return out


def _ratio(runs: dict, num: str, den: str, key: str, invert: bool = False) -> float | None:
    """Median over rounds of runs[num][i][key] / runs[den][i][key] (den/num with invert)."""
    vals = []
    for a, b in zip(runs.get(num, []), runs.get(den, []), strict=False):
        if key in a and key in b:
            vals.append(b[key] / a[key] if invert else a[key] / b[key])
    return statistics.median(vals) if vals else None


def _field_ratio(runs: dict, num: str, num_key: str, den: str, den_key: str) -> float | None:
    """Median over rounds of runs[num][i][num_key] / runs[den][i][den_key]."""
    vals = [
        a[num_key] / b[den_key]
        for a, b in zip(runs.get(num, []), runs.get(den, []), strict=False)
        if num_key in a and den_key in b
    ]
    return statistics.median(vals) if vals else None


def _kernel_us(runs: dict, case: str, dyn: str, cpu: bool = False) -> float | None:
    """Median over rounds of the kernel's own us per plant-step: the run's minus the dynamics'.

    The run's time per plant-step is its wall time over its plant-steps (B = 1 or one process),
    or with ``cpu`` its CPU time over them (forked workers: per worker); ``dyn`` is the same
    round's :func:`case_dynamics` (the generated RNEA + ABA alone).
    """
    vals = []
    for a, d in zip(runs.get(case, []), runs.get(dyn, []), strict=False):
        if "us_per_plant_step" not in d:
            continue
        if cpu and "plant_steps_per_cpu_s" in a:
            run_us = 1e6 * a.get("workers", 1) / a["plant_steps_per_cpu_s"]
        elif not cpu and ("steps_per_s" in a or "plant_steps_per_s" in a):
            run_us = 1e6 / a.get("steps_per_s", a.get("plant_steps_per_s"))
        else:
            continue
        vals.append(run_us - d["us_per_plant_step"])
    return statistics.median(vals) if vals else None


def _print_median(med: dict, key: str) -> None:
    spread = med.get("all_" + key, [])
    extra = f"  (median of {', '.join(f'{x:,.0f}' for x in spread)})" if len(spread) > 1 else ""
    print(_line(med) + extra, flush=True)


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

    quick = args.quick
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:  # the first-use cost, in an empty cache
        build = _child("build", tmp_cache=tmp)
    try:
        native.build()
        print(native.status())
    except native.NativeBuildError as exc:
        print(f"generated dynamics not built ({exc}); every case runs the Python loop")
    t_single = 2.0 if quick else 10.0
    B = 200 if quick else 1000
    t_batch = 2.0 if quick else 10.0  # the headline batch (Euler, fuzzy)
    t_var = 1.0 if quick else 5.0  # fixed gains, noise, user controller
    t_rk4 = 1.0 if quick else 2.0
    t_small = 1.0 if quick else 2.0
    rounds = 1 if quick else 5
    batch_rounds = 1 if quick else 3
    small_rounds = 1 if quick else 3
    print(
        f"bench_simulation: Puma 3 joints, dt = 1 ms, {os.cpu_count()} cores, numpy "
        f"{np.__version__}{' (quick)' if quick else ''}"
    )
    results: list[dict] = []
    ratios: dict[str, float | None] = {}
    ts = t_single
    rep = 1 if quick else 3  # runs in each child of a round; the fastest counts

    # ---- 1. single run and its peers ----------------------------------------------------
    print(
        f"single simulation ({ts:g} s, every step logged): the built-in fuzzy CTC (Euler and "
        f"RK4), fixed gains, a user's numba law and a user's numpy torque(); the generated "
        f"dynamics alone; the peers (MuJoCo Python loop, same URDF, same fuzzy scheduler; RTB "
        f"manual loop, its own Puma560, fixed gains; a C loop of the fixed-gain step), "
        f"{rounds} interleaved rounds, each the best of {rep} runs, steps/s:"
    )

    def single_case(kind: str, integrator: str = "euler"):
        return lambda: _child("single", kind=kind, integrator=integrator, t_final=ts, repeats=rep)

    specs = [
        ("fuzzy", single_case("fuzzy")),
        ("fixed", single_case("fixed")),
        ("fuzzy_rk4", single_case("fuzzy", "rk4")),
        ("user_numba", single_case("user_numba")),
        ("user_python", single_case("user")),
        ("dynamics", lambda: _child("dynamics", B=1)),
        (
            "mujoco",
            lambda: _child("mujoco", gains="fuzzy", variant="step12", t_final=ts, repeats=rep),
        ),
        (
            "mujoco_inv",
            lambda: _child("mujoco", gains="fuzzy", variant="inverse", t_final=ts, repeats=rep),
        ),
        ("rtb", lambda: _peer(args.rtb_python, ts, 3, rep)),
        ("c_loop", lambda: _child("c_loop", B=1, t_final=ts, log=True)),
    ]
    runs = _rounds(specs, rounds, "steps_per_s")
    single = {label: _median(x, "steps_per_s") for label, x in runs.items()}
    for med in single.values():
        results.append(med)
        _print_median(med, "steps_per_s")
    ratios["fuzzy_over_fixed_time"] = _ratio(runs, "fuzzy", "fixed", "steps_per_s", invert=True)
    ratios["rk4_over_euler_time"] = _ratio(runs, "fuzzy_rk4", "fuzzy", "steps_per_s", invert=True)
    ratios["user_numba_over_fuzzy_time"] = _ratio(
        runs, "user_numba", "fuzzy", "steps_per_s", invert=True
    )
    ratios["user_python_over_fuzzy_time"] = _ratio(
        runs, "user_python", "fuzzy", "steps_per_s", invert=True
    )
    ratios["kernel_us_per_step_single"] = _kernel_us(runs, "fuzzy", "dynamics")
    ratios["fuzzy_vs_mujoco"] = _ratio(runs, "fuzzy", "mujoco", "steps_per_s")
    ratios["fuzzy_vs_mujoco_inverse"] = _ratio(runs, "fuzzy", "mujoco_inv", "steps_per_s")
    ratios["fuzzy_vs_rtb"] = _ratio(runs, "fuzzy", "rtb", "steps_per_s")
    ratios["single_fixed_time_over_c"] = _ratio(runs, "fixed", "c_loop", "steps_per_s", invert=True)
    ratios["single_fixed_step_over_c"] = _field_ratio(runs, "fixed", "kernel_s", "c_loop", "wall_s")
    # the same two ratios with ours and the peer in one process (case_pairs), rounds of 3
    pair_runs = [_child("pairs", t_final=ts, repeats=3) for _ in range(rounds)]
    pairs = [x for x in pair_runs if "fixed_kernel_over_c" in x]
    print("  same process, interleaved (case_pairs), per round: " + "; ".join(
        f"fuzzy {x['fuzzy_steps_per_s']:,.0f} steps/s, x MuJoCo {x.get('fuzzy_vs_mujoco', 0):.1f}, "
        f"fixed step / C {x['fixed_kernel_over_c']:.2f}, / C same step "
        f"{x['fixed_kernel_over_c_same_step']:.2f}" for x in pairs))  # fmt: skip
    for key in ("fuzzy_vs_mujoco", "fixed_kernel_over_c", "fixed_time_over_c",
                "fixed_kernel_over_c_same_step", "c_same_step_over_c"):  # fmt: skip
        vals = [x[key] for x in pairs if key in x]
        ratios["pairs_" + key] = statistics.median(vals) if vals else None
    results += pair_runs
    firsts = [x["first_run_s"] for x in runs["fuzzy"] if "first_run_s" in x]
    ratios["single_first_run_ms"] = 1e3 * statistics.median(firsts) if firsts else None
    # the same on CPU time (less sensitive to other processes taking the cores)
    ratios["cpu_fuzzy_over_fixed_time"] = _ratio(
        runs, "fuzzy", "fixed", "steps_per_cpu_s", invert=True
    )
    ratios["cpu_fuzzy_vs_mujoco"] = _ratio(runs, "fuzzy", "mujoco", "steps_per_cpu_s")
    ratios["cpu_fuzzy_vs_rtb"] = _ratio(runs, "fuzzy", "rtb", "steps_per_cpu_s")
    results.append(_peer(args.rtb_python, ts, 6))
    print(_line(results[-1]), flush=True)
    chk = _child("mujoco_check", t_final=ts)
    results.append(chk)
    if "error" in chk:
        print(_line(chk))
    else:
        print(
            f"  MuJoCo vs simulate, fuzzy CTC {ts:g} s: max |q diff| "
            f"{chk['step12']['max_diff_deg']:.1e} deg (mj_step1/2 loop), "
            f"{chk['inverse']['max_diff_deg']:.1e} deg (mj_inverse + mj_step), "
            f"max |tau diff| {chk['step12']['max_tau_diff_rel']:.1e} of max |tau|"
        )
        fr = chk["free"]
        print(
            f"  MuJoCo vs simulate, zero torque (falling under gravity and friction) "
            f"{fr['t_final']:g} s: max |q diff| {fr['max_diff_deg']:.1e} deg over a travel of "
            f"{fr['max_travel_deg']:.0f} deg"
        )

    bd = _child("breakdown", t_final=ts)
    results.append(bd)
    if "error" in bd:
        print(_line(bd))
    else:
        print("  where the time of one single-run step goes (us per call, B = 1, best of 5):")
        for name, us in bd["us"].items():
            print(f"    {name:<48} {us:6.2f} us")

    # ---- 2. 1000 distinct plants ----------------------------------------------------------
    print(
        f"batch ({B} plants, distinct parameters, metrics only, workers auto; fuzzy Euler and "
        f"the user's numba law {t_batch:g} s, fixed/noise/user numpy {t_var:g} s, RK4 "
        f"{t_rk4:g} s; the generated dynamics alone), {batch_rounds} interleaved rounds, "
        "plant-steps/s:"
    )
    bspecs = [
        ("fuzzy", lambda: _child("batch", B=B, t_final=t_batch)),
        ("fixed", lambda: _child("batch", B=B, t_final=t_var, gains="fixed")),
        ("fuzzy_rk4", lambda: _child("batch", B=B, t_final=t_rk4, integrator="rk4")),
        ("fuzzy_noise", lambda: _child("batch", B=B, t_final=t_var, noise=True)),
        ("user_numba", lambda: _child("batch", B=B, t_final=t_batch, gains="user_numba")),
        ("user_python", lambda: _child("batch", B=B, t_final=t_var, gains="user")),
        ("dynamics", lambda: _child("dynamics", B=B)),
        ("rollout", lambda: _child("rollout", B=B, t_final=t_rk4)),
    ]
    bruns = _rounds(bspecs, batch_rounds, "plant_steps_per_s")
    batch = {label: _median(x, "plant_steps_per_s") for label, x in bruns.items()}
    for med in batch.values():
        results.append(med)
        _print_median(med, "plant_steps_per_s")
    ratios["batch_fuzzy_over_fixed_time"] = _ratio(
        bruns, "fuzzy", "fixed", "plant_steps_per_s", invert=True
    )
    ratios["batch_fuzzy_vs_rollout"] = _ratio(bruns, "fuzzy", "rollout", "plant_steps_per_s")
    ratios["batch_user_numba_over_fuzzy_time"] = _ratio(
        bruns, "user_numba", "fuzzy", "plant_steps_per_s", invert=True
    )
    ratios["batch_user_python_over_fuzzy_time"] = _ratio(
        bruns, "user_python", "fuzzy", "plant_steps_per_s", invert=True
    )
    ratios["batch_rk4_over_euler_time"] = _ratio(
        bruns, "fuzzy_rk4", "fuzzy", "plant_steps_per_s", invert=True
    )
    ratios["kernel_us_per_plant_step_batch_cpu"] = _kernel_us(bruns, "fuzzy", "dynamics", cpu=True)
    logged = {}
    for log, check in (("q64", 4), ("float32", 0)):
        logged[log] = _child("batch", B=B, t_final=t_batch, log=log, check=check)
        results.append(logged[log])
        print(_line(logged[log]), flush=True)

    # ---- 3. small batches, one process ---------------------------------------------------
    print(
        f"small batches (fuzzy CTC, {t_small:g} s, metrics only, workers=1); at 192 rows also "
        "fixed gains, the C loop, the generated dynamics alone, and the study's realistic loop "
        "(sensor + stacked fuzzy family) beside the plain fuzzy batch under the same options "
        f"(ZOH 1 kHz, torque_limit='urdf'), {small_rounds} interleaved rounds, plant-steps/s:"
    )
    sspecs = [
        (f"B={b}", lambda b=b: _child("batch", B=b, t_final=t_small, workers=1))
        for b in (24, 96, 192)
    ]
    sspecs += [
        ("B=192 fixed", lambda: _child("batch", B=192, t_final=t_small, workers=1, gains="fixed")),
        ("C loop B=192", lambda: _child("c_loop", B=192, t_final=t_small, log=False)),
        ("dynamics B=192", lambda: _child("dynamics", B=192)),
        ("B=192 study plain", lambda: _child("realistic", B=192, t_final=t_small, loop="plain")),
        (
            "B=192 realistic",
            lambda: _child("realistic", B=192, t_final=t_small, loop="realistic"),
        ),
    ]
    sruns = _rounds(sspecs, small_rounds, "plant_steps_per_s")
    small = {label: _median(x, "plant_steps_per_s") for label, x in sruns.items()}
    ratios["small_fixed_time_over_c"] = _ratio(
        sruns, "B=192 fixed", "C loop B=192", "plant_steps_per_s", invert=True
    )
    ratios["realistic_vs_plain"] = _ratio(
        sruns, "B=192 realistic", "B=192 study plain", "plant_steps_per_s"
    )
    ratios["realistic_vs_plain_default"] = _ratio(
        sruns, "B=192 realistic", "B=192", "plant_steps_per_s"
    )
    ratios["kernel_us_per_plant_step_192"] = _kernel_us(sruns, "B=192", "dynamics B=192")
    for med in small.values():
        results.append(med)
        _print_median(med, "plant_steps_per_s")
    rpairs = [_child("realistic_pair", B=192, t_final=t_small, repeats=3)
              for _ in range(small_rounds)]  # fmt: skip
    rvals = [x["realistic_vs_plain"] for x in rpairs if "realistic_vs_plain" in x]
    ratios["realistic_vs_plain_one_process"] = statistics.median(rvals) if rvals else None
    print("  realistic / plain in one process, interleaved (per round): "
          + ", ".join(f"{x:.2f}" for x in rvals))  # fmt: skip
    results += rpairs

    # ---- 4. engine -------------------------------------------------------------------------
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
        prof = _child("profile", t_final=ts)
        print(prof.get("profile", prof))
    results.append({"case": "ratios", **ratios})

    # ---- verdicts -------------------------------------------------------------------------
    print(
        f"targets (issues 9, 18, 19; load average now {os.getloadavg()[0]:.2f}; small batches "
        "run workers=1):"
    )

    def verdict(label: str, value, target: float | None, fmt: str, higher: bool = True) -> None:
        if value is None:
            print(f"  {label:<52} {'n/a':>12}")
            return
        if target is None:
            print(f"  {label:<52} {fmt.format(value):>12}  reported")
            return
        ok = value >= target if higher else value <= target
        word = "PASS" if ok else ("below target" if higher else "above target")
        sign = ">=" if higher else "<="
        print(f"  {label:<52} {fmt.format(value):>12}  target {sign} {fmt.format(target)}  {word}")

    sps, psps, n0, u2 = "steps_per_s", "plant_steps_per_s", "{:,.0f}", "{:.2f}"

    def us_of(med: dict) -> float | None:
        rate = med.get(sps, med.get(psps))
        return 1e6 / rate if rate else None

    verdict("single fuzzy CTC, Euler, steps/s", single["fuzzy"].get(sps), TARGET_SINGLE, n0)
    verdict("  single fixed gains, steps/s", single["fixed"].get(sps), None, n0)
    verdict("  C loop of the fixed-gain step, steps/s", single["c_loop"].get(sps), None, n0)
    verdict(
        "  fixed-gain step (kernel time) / C loop, one process",
        ratios["pairs_fixed_kernel_over_c"],
        TARGET_VS_C,
        "{:.2f}",
        higher=False,
    )
    verdict(
        "  fixed-gain step / C loop doing the kernel's step",
        ratios["pairs_fixed_kernel_over_c_same_step"],
        TARGET_VS_C,
        "{:.2f}",
        higher=False,
    )
    verdict(
        "  C loop of the kernel's step / plain C loop",
        ratios["pairs_c_same_step_over_c"],
        None,
        "{:.2f}",
    )
    verdict(
        "  same, ours and the C loop in two processes",
        ratios["single_fixed_step_over_c"],
        None,
        "{:.2f}",
    )
    verdict(
        "  fixed-gain simulate() (all of it) / C loop, one process",
        ratios["pairs_fixed_time_over_c"],
        None,
        "{:.2f}",
    )
    verdict(
        "  same, two processes",
        ratios["single_fixed_time_over_c"],
        None,
        "{:.2f}",
    )
    verdict(
        "  first full-length fuzzy run of a process, ms",
        ratios["single_first_run_ms"],
        None,
        "{:.1f}",
    )
    verdict("  generated RNEA + ABA alone, us per step", us_of(single["dynamics"]), None, u2)
    verdict(
        "  kernel's own work, us per step (B = 1)",
        ratios["kernel_us_per_step_single"],
        TARGET_KERNEL_SINGLE,
        u2,
        higher=False,
    )
    verdict(
        "  fuzzy time / fixed-gain time",
        ratios["fuzzy_over_fixed_time"],
        TARGET_RATIO_FIXED,
        "{:.2f}",
        higher=False,
    )
    verdict("  same on CPU time", ratios["cpu_fuzzy_over_fixed_time"], None, "{:.2f}")
    verdict("  MuJoCo step1/step2 loop, steps/s", single["mujoco"].get(sps), None, n0)
    verdict(
        "  fuzzy / MuJoCo step1/step2 loop, one process (x)", ratios["pairs_fuzzy_vs_mujoco"],
        TARGET_VS_MUJOCO, "{:.2f}",
    )  # fmt: skip
    verdict("  same, two processes (x)", ratios["fuzzy_vs_mujoco"], None, "{:.2f}")
    verdict("  same on CPU time (x)", ratios["cpu_fuzzy_vs_mujoco"], None, "{:.2f}")
    verdict("  MuJoCo mj_inverse + mj_step loop, steps/s", single["mujoco_inv"].get(sps), None, n0)
    verdict(
        "  fuzzy / MuJoCo mj_inverse loop (x)", ratios["fuzzy_vs_mujoco_inverse"], None, "{:.2f}"
    )
    verdict("  RTB loop, steps/s", single["rtb"].get(sps), None, n0)
    verdict("  fuzzy / RTB loop (x)", ratios["fuzzy_vs_rtb"], TARGET_VS_RTB, "{:.1f}")
    verdict("  same on CPU time (x)", ratios["cpu_fuzzy_vs_rtb"], None, "{:.1f}")
    verdict("  single fuzzy RK4, steps/s", single["fuzzy_rk4"].get(sps), None, n0)
    verdict(
        "  RK4 time / Euler time", ratios["rk4_over_euler_time"], TARGET_RK4, "{:.2f}",
        higher=False,
    )  # fmt: skip
    verdict("  user's numba law, steps/s", single["user_numba"].get(sps), None, n0)
    verdict(
        "  numba law time / built-in fuzzy CTC time",
        ratios["user_numba_over_fuzzy_time"],
        TARGET_USER_LAW,
        "{:.2f}",
        higher=False,
    )
    verdict("  user's numpy torque() (callback), steps/s", single["user_python"].get(sps), None, n0)
    verdict("  numpy torque() time / fuzzy CTC time", ratios["user_python_over_fuzzy_time"],
            None, "{:.2f}")  # fmt: skip
    verdict(
        "MuJoCo vs simulate, max |q diff| (deg)",
        chk.get("step12", {}).get("max_diff_deg"),
        TARGET_MUJOCO_DEG,
        "{:.1e}",
        higher=False,
    )
    verdict(
        "  same, zero torque (free fall) (deg)",
        chk.get("free", {}).get("max_diff_deg"),
        TARGET_MUJOCO_DEG,
        "{:.1e}",
        higher=False,
    )
    verdict(
        f"batch {B} plants, fuzzy Euler, plant-steps/s", batch["fuzzy"].get(psps), TARGET_BATCH, n0
    )
    verdict("  mujoco.rollout, 2 threads, open loop", batch["rollout"].get(psps), None, n0)
    verdict(
        "  fuzzy / mujoco.rollout (x)", ratios["batch_fuzzy_vs_rollout"], TARGET_VS_ROLLOUT,
        "{:.2f}",
    )  # fmt: skip
    verdict("  fixed gains", batch["fixed"].get(psps), None, n0)
    verdict("  fuzzy RK4", batch["fuzzy_rk4"].get(psps), None, n0)
    verdict("  RK4 time / Euler time", ratios["batch_rk4_over_euler_time"], None, "{:.2f}")
    verdict("  fuzzy with measurement noise", batch["fuzzy_noise"].get(psps), None, n0)
    verdict("  user's numba law (sliding-mode CTC)", batch["user_numba"].get(psps), None, n0)
    verdict(
        "  numba law time / built-in fuzzy CTC time",
        ratios["batch_user_numba_over_fuzzy_time"],
        TARGET_USER_LAW,
        "{:.2f}",
        higher=False,
    )
    verdict("  user's numpy torque() (callback)", batch["user_python"].get(psps), None, n0)
    verdict("  numpy torque() time / fuzzy CTC time", ratios["batch_user_python_over_fuzzy_time"],
            None, "{:.2f}")  # fmt: skip
    verdict("  generated RNEA + ABA alone, us per plant-step", us_of(batch["dynamics"]), None, u2)
    verdict(
        "  kernel's own work, us per plant-step (CPU)",
        ratios["kernel_us_per_plant_step_batch_cpu"],
        TARGET_KERNEL_BATCH,
        u2,
        higher=False,
    )
    verdict(
        "  batch vs single: max |q - q_single| (rad)",
        logged["q64"].get("max_deviation_vs_single"),
        TARGET_EQUAL,
        "{:.1e}",
        higher=False,
    )
    verdict(
        "  every signal logged, float32: peak MB", logged["float32"].get("peak_rss_mb"), None, n0
    )
    for label, med in small.items():
        if label.startswith("dynamics"):
            continue
        target = TARGET_SMALL if label == "B=192" else None
        verdict(f"small batch {label}, plant-steps/s", med.get(psps), target, n0)
    verdict("  B=192 generated RNEA + ABA alone, us/plant-step", us_of(small["dynamics B=192"]),
            None, u2)  # fmt: skip
    verdict(
        "  B=192 kernel's own work, us per plant-step",
        ratios["kernel_us_per_plant_step_192"],
        TARGET_KERNEL_BATCH,
        u2,
        higher=False,
    )
    verdict(
        "  realistic loop / plain fuzzy, same options, one process",
        ratios["realistic_vs_plain_one_process"],
        TARGET_REALISTIC,
        "{:.2f}",
    )
    verdict("  same, two processes", ratios["realistic_vs_plain"], None, "{:.2f}")
    verdict("  realistic loop / plain fuzzy B=192 (x)", ratios["realistic_vs_plain_default"], None,
            "{:.2f}")  # fmt: skip
    verdict(
        "  B=192 fixed-gain time / C loop time",
        ratios["small_fixed_time_over_c"],
        TARGET_VS_C,
        "{:.2f}",
        higher=False,
    )
    results.append(build)
    if "error" in build:
        print(_line(build))
    else:
        verdict("first use: build the generator (s)", build["generator_s"], None, "{:.1f}")
        verdict("  then the Puma's library (s)", build["puma_library_s"], None, "{:.2f}")
        verdict("  a later process: check + load (ms)", build["load_ms"], None, "{:.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
