"""The compiled step against the Python loop: the same run, plant by plant, with both engines.

``engine="python"`` runs the core's Python loop (controllers' ``torque``, ``pin.rnea`` /
``pin.aba`` through the bindings or stacked models, numpy friction); ``engine="compiled"``
runs the loop body as one numba kernel per chunk calling Pinocchio's C++ API. The grid
crosses control mode x controller x noise x torque limit x B (one plant through
``simulate``; five distinct plants through ``simulate_batch`` with the shared and the
per-plant controller model) x workers, on short runs (N = 257 steps: one chunk). Longer runs
(N = 2357: chunks of 1000 steps and a partial one) check the chunk boundaries: control
updates and noise draws straddling them, the log's slices, the stop flag.

Tolerances: 1e-12 of each signal's scale (1 + max |x|), for one plant and for batches. The
compiled step's RNEA and ABA are Pinocchio's algorithms generated as straight-line C
(model/native.py), whose operations are reordered: measured here the runs differ by up to a
few 1e-16 of the scale (they were bitwise with Pinocchio's compiled templates).

Also: disturbances shared and per plant, per-row gains, divergence (raise and flag), logging
variants, a stopped run, where the compiled step applies (``meta["engine"]``) and why not,
a user's override running, and the streaming metrics against numpy on known signals.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.contracts import GainScheduler
from puma_fuzzy.control.controllers import ComputedTorqueController, PDGravityController
from puma_fuzzy.errors import ConfigurationError, DivergenceError
from puma_fuzzy.results.batch_result import METRIC_NAMES, SIGNALS, BatchInterrupted
from puma_fuzzy.results.metrics import (
    MetricsAccumulator,
    compute_metrics,
    settling_time,
    total_variation,
)
from puma_fuzzy.results.result import SimulationResult
from puma_fuzzy.sim import batch as batch_module
from puma_fuzzy.sim.core import chunk_steps

pytestmark = pytest.mark.usefixtures("native_lib")

B = 5  # plants of a batch: 2 workers take rows 0..2 (3) and 3..4 (2)
DT = 1e-3  # s
T_FINAL = 0.257  # s: N = 257 steps, one chunk
T_LONG = 2.357  # s: N = 2357 steps, chunks of 1000, 1000 and 357 (chunk_steps(B) for B <= 200)
HOLD = 5  # control period of the ZOH runs, in steps
TIGHT = [30.0, 100.0, 10.0]  # N m: binds for every controller here
NOISE_STD = (2e-4, 2e-3)  # rad, rad/s
TOL = 1e-12  # of each signal's scale, for batches
QUIET = dict(progress=False)

KINDS = ("ctc", "fuzzy", "pdg", "pdg_fc", "ctc_nofc")
LIMITS = {"none": None, "urdf": "urdf", "tight": TIGHT}


def make_controller(kind, robot, limit=None):
    """The built-in controllers the compiled step holds."""
    kw = dict(torque_limit=LIMITS[limit] if isinstance(limit, str) else limit)
    if kind == "ctc":
        return pf.classical_ctc(robot, **kw)
    if kind == "fuzzy":
        return pf.fuzzy_ctc(robot, **kw)
    if kind == "pdg":
        return pf.pd_gravity(robot, **kw)
    if kind == "pdg_fc":
        return pf.pd_gravity(robot, friction_compensation=True, **kw)
    if kind == "ctc_nofc":
        return pf.classical_ctc(robot, friction_compensation=False, **kw)
    raise AssertionError(kind)


@pytest.fixture(scope="module")
def plants(puma):
    """Five plants with their own masses, inertias, friction and payload."""
    rng = np.random.default_rng(2025)
    return [
        puma.perturbed(
            mass_scale=rng.uniform(0.6, 1.4, 3),
            inertia_scale=rng.uniform(0.6, 1.4, 3),
            friction_scale=rng.uniform(0.3, 2.0, 3),
            payload_mass=rng.uniform(0.0, 3.0),
        )
        for _ in range(B)
    ]


@pytest.fixture(scope="module")
def q0():
    return np.random.default_rng(8).uniform(-0.06, 0.06, (B, 3))  # rad


def zoh_kw(control, hold=HOLD):
    return dict(control="zoh", control_dt=hold * DT) if control == "zoh" else {}


def assert_runs_equal(got, ref, tol=TOL, what=""):
    """Two SimulationResults (or BatchResults): t exactly, every logged signal to tol * scale."""
    np.testing.assert_array_equal(got.t, ref.t)
    names = SIGNALS if isinstance(ref, SimulationResult) else tuple(ref.signals)
    for name in names:
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert a.shape == b.shape, (what, name)
        if tol == 0.0:
            np.testing.assert_array_equal(a, b, err_msg=f"{what} {name}")
        else:
            scale = 1.0 + (np.nanmax(np.abs(b)) if np.isfinite(b).any() else 0.0)
            np.testing.assert_allclose(a, b, rtol=0, atol=tol * scale, err_msg=f"{what} {name}")
    np.testing.assert_array_equal(got.tau_ext, ref.tau_ext)


def _rounded(message):
    """A message with every long number cut to 10 significant digits (engines agree to 1e-12)."""
    return re.sub(r"\d+\.\d{6,}", lambda m: f"{float(m.group()):.10g}", message)


def assert_metrics_equal(got, ref, tol=TOL):
    for name in METRIC_NAMES:
        a, b = got.metrics[name], ref.metrics[name]
        if tol == 0.0:
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:
            np.testing.assert_allclose(a, b, rtol=tol, atol=tol, err_msg=name)


def assert_saturation(tau, limit, robot):
    """'tight': the limit binds somewhere and is never exceeded; 'urdf': never exceeded."""
    tau = np.abs(np.asarray(tau))
    if limit == "tight":
        lim = np.asarray(TIGHT)
        assert (tau <= lim).all()
        assert np.isclose(tau, lim, rtol=0, atol=0).any()  # sat: exactly on the limit
    elif limit == "urdf":
        assert (tau <= np.asarray(robot.tau_max)).all()


# ---------------------------------------------------------------------------- one plant
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("limit", list(LIMITS))
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noise"])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("control", ["continuous", "zoh"])
def test_one_plant_matches_the_python_loop(
    puma, plants, q0, control, kind, noisy, limit, integrator
):
    runs = {}
    for engine in ("python", "compiled"):
        runs[engine] = pf.simulate(
            plants[0],
            make_controller(kind, puma, limit),
            "paper",
            T_FINAL,
            DT,
            q0=q0[0],
            noise=pf.MeasurementNoise(*NOISE_STD, seed=41) if noisy else None,
            engine=engine,
            integrator=integrator,
            **zoh_kw(control),
            **QUIET,
        )
    py, co = runs["python"], runs["compiled"]
    assert py.meta["engine"] == "python (engine='python')"
    assert co.meta["engine"] == "compiled" and co.meta["method"] == "native"
    assert co.n_samples == round(T_FINAL / DT) + 1
    assert_runs_equal(co, py, tol=TOL, what=f"{control} {kind} {integrator}")
    a, b = compute_metrics(co), compute_metrics(py)
    for name in METRIC_NAMES:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=TOL, atol=TOL,
                                   err_msg=name)  # fmt: skip
    assert_saturation(co.tau, limit, puma)
    if control == "zoh":  # held: the torque changes only at control updates
        steps = np.flatnonzero(np.abs(np.diff(co.tau, axis=0)).max(axis=1) > 0) + 1
        assert steps.size > 0 and (steps % HOLD == 0).all()


# ---------------------------------------------------------------------------- batches
_PYTHON: dict = {}


def python_batch(puma, plants, q0, control, kind, noisy, limit, controller_model):
    """The Python loop's batch (cached: the reference of workers 1 and 2)."""
    key = (control, kind, noisy, limit, controller_model)
    if key not in _PYTHON:
        _PYTHON[key] = batch(
            puma, plants, q0, control, kind, noisy, limit, controller_model, "python", 1
        )
    return _PYTHON[key]


def batch(puma, plants, q0, control, kind, noisy, limit, controller_model, engine, workers, **kw):
    return pf.simulate_batch(
        plants,
        make_controller(kind, puma, limit),
        "paper",
        T_FINAL,
        DT,
        q0=q0,
        noise=pf.MeasurementNoise(*NOISE_STD, seed=43) if noisy else None,
        controller_model=controller_model,
        engine=engine,
        workers=workers,
        **zoh_kw(control),
        **kw,
        **QUIET,
    )


def check_batch(puma, plants, q0, control, kind, noisy, limit, controller_model, workers):
    ref = python_batch(puma, plants, q0, control, kind, noisy, limit, controller_model)
    got = batch(
        puma, plants, q0, control, kind, noisy, limit, controller_model, "compiled", workers
    )
    assert got.meta["engine"] == "compiled" and got.meta["workers"] == workers
    assert ref.meta["engine"] == "python (engine='python')"
    assert got.n_steps == ref.n_steps == round(T_FINAL / DT) and not got.interrupted
    assert_runs_equal(got, ref, tol=TOL, what=f"{control} {kind} {controller_model}")
    assert_metrics_equal(got, ref, tol=TOL)
    assert_saturation(got.tau, limit, puma)


@pytest.mark.parametrize("limit", list(LIMITS))
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noise"])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("control", ["continuous", "zoh"])
def test_batch_equals_the_python_loop(puma, plants, q0, control, kind, noisy, limit):
    """Five plants, the shared controller model, one worker: the whole grid (fast tier)."""
    check_batch(puma, plants, q0, control, kind, noisy, limit, "shared", 1)


@pytest.mark.parametrize(
    ("control", "kind", "noisy", "limit", "controller_model", "workers"),
    [
        ("continuous", "fuzzy", True, "tight", "plant", 1),
        ("zoh", "ctc", True, "urdf", "plant", 2),
        ("continuous", "pdg_fc", False, "tight", "shared", 2),
        ("zoh", "ctc_nofc", True, "none", "plant", 2),
        ("continuous", "pdg", True, "none", "plant", 1),
        ("zoh", "fuzzy", False, "tight", "shared", 2),
    ],
)
def test_batch_per_plant_models_and_workers(
    puma, plants, q0, control, kind, noisy, limit, controller_model, workers
):
    """A covering subset of the per-plant controller model and two workers (fast tier)."""
    check_batch(puma, plants, q0, control, kind, noisy, limit, controller_model, workers)


@pytest.mark.parametrize(
    ("control", "kind", "noisy", "workers"),
    [
        ("continuous", "fuzzy", True, 1),
        ("continuous", "pdg_fc", False, 2),
        ("zoh", "ctc", True, 2),
        ("zoh", "fuzzy", False, 1),
    ],
)
def test_batch_rk4_equals_the_python_loop(puma, plants, q0, control, kind, noisy, workers):
    """RK4 in the compiled step: the stages evaluate the law (continuous) or hold the torque."""
    runs = {
        engine: pf.simulate_batch(
            plants,
            make_controller(kind, puma, "tight"),
            "paper",
            T_FINAL,
            DT,
            q0=q0,
            noise=pf.MeasurementNoise(*NOISE_STD, seed=47) if noisy else None,
            integrator="rk4",
            controller_model="plant",
            engine=engine,
            workers=workers if engine == "compiled" else 1,
            **zoh_kw(control),
            **QUIET,
        )
        for engine in ("python", "compiled")
    }
    got, ref = runs["compiled"], runs["python"]
    assert got.meta["engine"] == "compiled" and ref.meta["engine"].startswith("python")
    assert_runs_equal(got, ref, tol=TOL, what=f"rk4 {control} {kind}")
    assert_metrics_equal(got, ref, tol=TOL)
    assert_saturation(got.tau, "tight", puma)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("controller_model", ["shared", "plant"])
@pytest.mark.parametrize("limit", list(LIMITS))
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noise"])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("control", ["continuous", "zoh"])
def test_batch_full_grid(puma, plants, q0, control, kind, noisy, limit, controller_model, workers):
    check_batch(puma, plants, q0, control, kind, noisy, limit, controller_model, workers)


@pytest.mark.parametrize("hold", [1, 7])
def test_chunk_boundaries(puma, plants, q0, hold):
    """N = 2357 steps: three chunks; hold = 7 does not divide 1000, so control updates and
    noise draws straddle the chunk boundaries; plant 2 diverges inside the second chunk."""
    assert chunk_steps(1) == chunk_steps(B) == 1000 < round(T_LONG / DT)
    push = [pf.StepDisturbance([0.0, 0.0, 0.0]) for _ in range(B)]
    push[2] = pf.StepDisturbance([0.0, 5e3, 0.0], t_start=1.5)  # N m: far beyond the limits
    for B_ in (1, B):
        runs = [
            pf.simulate_batch(
                plants[:B_],
                pf.fuzzy_ctc(puma, torque_limit=TIGHT),
                "paper",
                T_LONG,
                DT,
                q0=q0[:B_],
                noise=pf.MeasurementNoise(*NOISE_STD, seed=47),
                disturbance=push[:B_],
                controller_model="plant",
                divergence_limit=50.0,  # rad, rad/s
                on_divergence="flag",
                engine=engine,
                **zoh_kw("zoh", hold),
                **QUIET,
            )
            for engine in ("python", "compiled")
        ]
        py, co = runs
        assert co.meta["engine"] == "compiled"
        assert co.n_steps == round(T_LONG / DT)
        assert_runs_equal(co, py, tol=TOL, what=f"B={B_}")
        np.testing.assert_array_equal(co.diverged, py.diverged)
        np.testing.assert_array_equal(co.divergence_time, py.divergence_time)
        assert_metrics_equal(co, py, tol=TOL)
        if B_ == B:
            assert co.diverged.tolist() == [False, False, True, False, False]
            assert 1.5 < co.divergence_time[2] < 2.0


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_other_arms(name, ur5, panda):
    """Six and nine joints (Panda's prismatic fingers): one plant and three perturbed ones."""
    robot = {"ur5": ur5, "panda": panda}[name]
    n = robot.nv
    nb = robot.model.njoints - 1
    qf = np.where(np.isfinite(robot.q_max), 0.5 * (robot.q_min + robot.q_max), 0.3)
    ref = pf.QuinticTrajectory(qf - 0.01, qf + 0.01, 0.1)
    plants = [robot.perturbed(mass_scale=np.linspace(0.8, 1.2, nb) ** k) for k in (1, -1, 2)]
    for ctrl in (pf.classical_ctc(robot), pf.pd_gravity(robot, friction_compensation=True)):
        runs = [
            pf.simulate(plants[0], ctrl, ref, 0.1, DT, q0=qf - 0.015, engine=e, **QUIET)
            for e in ("python", "compiled")
        ]
        assert runs[1].meta["engine"] == "compiled"
        assert_runs_equal(runs[1], runs[0], tol=TOL, what=name)
        many = [
            pf.simulate_batch(
                plants,
                ctrl,
                ref,
                0.1,
                DT,
                q0=qf - 0.015,
                controller_model="plant",
                engine=e,
                **QUIET,
            )
            for e in ("python", "compiled")
        ]
        assert_runs_equal(many[1], many[0], tol=TOL, what=name)
        assert many[1].q.shape == (101, 3, n)


@pytest.mark.parametrize(
    "make",
    [
        lambda: pf.paper_scheduler(mode="signed"),
        lambda: pf.paper_scheduler(tabulate=False),
        lambda: pf.paper_scheduler(n_points=101),
        lambda: pf.paper_scheduler(G1=[50.0, 30.0, 80.0], Kp_max=[900.0, 1500.0, 1100.0]),
        lambda: pf.zhao_scheduler(),
        lambda: pf.zhao_scheduler(and_method="prod"),
    ],
    ids=["signed", "general_kernel", "discretised", "per_joint", "zhao", "zhao_prod"],
)
def test_scheduler_variants(puma, plants, q0, make):
    """Every fuzzy scheduler's fused kernel: one-input tables, the general kernel, two inputs."""
    ctrl = pf.fuzzy_ctc(puma, scheduler=make(), torque_limit=TIGHT)
    kw = dict(noise=pf.MeasurementNoise(*NOISE_STD, seed=3), **QUIET)
    one = [
        pf.simulate(plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], engine=e, **kw)
        for e in ("python", "compiled")
    ]
    assert one[1].meta["engine"] == "compiled"
    assert_runs_equal(one[1], one[0], tol=TOL)
    assert np.ptp(one[1].Kp[1:], axis=0).min() > 1.0  # 1/s^2: the gains are scheduled
    many = [
        pf.simulate_batch(plants, ctrl, "paper", T_FINAL, DT, q0=q0, engine=e, **kw)
        for e in ("python", "compiled")
    ]
    assert_runs_equal(many[1], many[0], tol=TOL)
    assert_metrics_equal(many[1], many[0], tol=TOL)


def test_controller_models_given_one_per_plant(puma, plants, q0):
    """controller_model = a sequence of B Robots (neither the nominal nor the plants)."""
    believed = [p.perturbed(mass_scale=1.1, friction_scale=0.8) for p in plants]
    for kind in ("fuzzy", "pdg_fc"):
        runs = [
            pf.simulate_batch(
                plants,
                make_controller(kind, puma, "tight"),
                "paper",
                T_FINAL,
                DT,
                q0=q0,
                controller_model=believed,
                workers=2,
                engine=e,
                **QUIET,
            )  # fmt: skip
            for e in ("python", "compiled")
        ]
        assert runs[1].meta["engine"] == "compiled"
        assert_runs_equal(runs[1], runs[0], tol=TOL, what=kind)
        shared = pf.simulate_batch(
            plants, make_controller(kind, puma, "tight"), "paper", T_FINAL, DT, q0=q0, **QUIET
        )
        assert np.abs(shared.tau - runs[1].tau).max() > 1e-3  # the models matter


def test_a_limit_on_some_joints_only(puma, plants, q0):
    """torque_limit with inf on one joint: that joint is free, the others clipped."""
    lim = [30.0, np.inf, 10.0]  # N m
    ctrl = pf.classical_ctc(puma, torque_limit=lim)
    runs = [
        pf.simulate_batch(plants, ctrl, "paper", T_FINAL, DT, q0=q0, engine=e, **QUIET)
        for e in ("python", "compiled")
    ]
    assert_runs_equal(runs[1], runs[0], tol=TOL)
    tau = np.abs(runs[1].tau)
    assert tau[..., 1].max() > 100.0 and (tau[..., [0, 2]] <= [30.0, 10.0]).all()
    assert (tau[..., 0] == 30.0).any() and (tau[..., 2] == 10.0).any()


def test_an_ideal_sensor_or_a_noisy_one_is_the_compiled_run_with_noise(puma, plants, q0):
    """Sensor() is no sensor, and Sensor(noise=N) is noise=N: both keep the compiled step."""
    ctrl = pf.fuzzy_ctc(puma)
    noise = pf.MeasurementNoise(*NOISE_STD, seed=13)
    ref = pf.simulate(plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], noise=noise, **QUIET)
    noisy = pf.Sensor(noise=noise)
    got = pf.simulate(plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], sensor=noisy, **QUIET)
    assert got.meta["engine"] == "compiled" and ref.meta["engine"] == "compiled"
    assert_runs_equal(got, ref, tol=TOL)
    clean = pf.simulate(
        plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], sensor=pf.Sensor(), **QUIET
    )
    assert clean.meta["engine"] == "compiled"


def test_an_unknown_engine_is_refused(puma):
    with pytest.raises(
        ConfigurationError,
        match=r"engine must be one of \('auto', 'python', 'compiled'\); got 'numba'",
    ):
        pf.simulate(puma, pf.classical_ctc(puma), "paper", 0.01, DT, engine="numba", **QUIET)


# ---------------------------------------------------------------------------- disturbances
def test_disturbance_shared_and_per_plant(puma, plants, q0):
    shared = pf.SinusoidDisturbance([8.0, 15.0, 4.0], frequency=7.0)  # N m, Hz
    per_plant = [pf.StepDisturbance([5.0 * i, -10.0, 2.0 + i], t_start=0.05 * i) for i in range(B)]
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    free = pf.simulate(plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], **QUIET)
    one = [
        pf.simulate(
            plants[0], ctrl, "paper", T_FINAL, DT, q0=q0[0], disturbance=shared, engine=e, **QUIET
        )
        for e in ("python", "compiled")
    ]
    assert_runs_equal(one[1], one[0], tol=TOL, what="B=1")
    assert np.abs(one[1].q - free.q).max() > 1e-5  # the disturbance acts
    for dist in (shared, per_plant):
        for workers in (1, 2):
            runs = [
                pf.simulate_batch(
                    plants,
                    ctrl,
                    "paper",
                    T_FINAL,
                    DT,
                    q0=q0,
                    disturbance=dist,
                    workers=workers,
                    engine=e,
                    **QUIET,
                )  # fmt: skip
                for e in ("python", "compiled")
            ]
            assert runs[1].meta["engine"] == "compiled"
            assert_runs_equal(runs[1], runs[0], tol=TOL, what=f"workers={workers}")
            assert_metrics_equal(runs[1], runs[0], tol=TOL)
    # per plant: plant i has its own step (plant 0 none on joint 0), logged as given
    got = runs[1]
    assert got.tau_ext.shape == (got.t.size, B, 3)
    np.testing.assert_array_equal(got.tau_ext[-1, :, 0], [5.0 * i for i in range(B)])


# ---------------------------------------------------------------------------- per-row gains
@pytest.mark.parametrize("kind", ["ctc", "pdg"])
def test_per_row_fixed_gains(puma, plants, q0, kind):
    rng = np.random.default_rng(3)
    scale = 1.0 if kind == "ctc" else 5.0  # PD gains in N m/rad
    Kp = rng.uniform(150.0, 600.0, (B, 3)) * scale
    Kv = rng.uniform(20.0, 50.0, (B, 3)) * scale
    ctrl = make_controller(kind, puma, "tight")
    for gains in (dict(Kp=Kp, Kv=Kv), dict(Kp=Kp[:, 0])):  # (B, n) both; (B,) Kp only
        for workers in (1, 2):
            runs = [
                pf.simulate_batch(
                    plants,
                    ctrl,
                    "paper",
                    T_FINAL,
                    DT,
                    q0=q0,
                    workers=workers,
                    engine=e,
                    controller_model="plant",
                    **gains,
                    **QUIET,
                )  # fmt: skip
                for e in ("python", "compiled")
            ]
            assert runs[1].meta["engine"] == "compiled"
            assert_runs_equal(runs[1], runs[0], tol=TOL, what=f"{gains.keys()} w={workers}")
            assert_metrics_equal(runs[1], runs[0], tol=TOL)
            expected = np.broadcast_to(np.asarray(gains["Kp"]).reshape(B, -1), (B, 3))
            np.testing.assert_array_equal(runs[1].Kp[7], expected)  # the rows' own gains
    # and plant i of the batch is a single run with its own gains
    single = pf.simulate(
        plants[3], make_controller(kind, plants[3], "tight").with_rows(Kp=Kp[3:4], Kv=Kv[3:4]),
        "paper", T_FINAL, DT, q0=q0[3], engine="compiled", **QUIET,
    )  # fmt: skip
    batch_run = pf.simulate_batch(
        plants, ctrl, "paper", T_FINAL, DT, q0=q0, Kp=Kp, Kv=Kv, controller_model="plant",
        engine="compiled", **QUIET,
    )  # fmt: skip
    assert_runs_equal(batch_run.plant(3), single, tol=TOL)


# ---------------------------------------------------------------------------- divergence
UNSTABLE_KP = 1e7  # 1/s^2: omega dt = 3.2 > 2, semi-implicit Euler blows up


def test_divergence_raises_the_same_error_with_both_engines(puma, plants):
    errors = {}
    for engine in ("python", "compiled"):
        with pytest.raises(DivergenceError, match="simulation diverged at t=") as info:
            pf.simulate(
                plants[1], pf.classical_ctc(puma, Kp=UNSTABLE_KP), "paper", T_FINAL, DT,
                engine=engine, **QUIET,
            )  # fmt: skip
        errors[engine] = info.value
    py, co = errors["python"], errors["compiled"]
    assert _rounded(str(co)) == _rounded(str(py))  # the values it names, to 10 digits
    assert co.time == py.time and co.joint == py.joint
    assert 0 < co.result.n_samples < round(T_FINAL / DT)
    assert co.result.t[-1] < co.time  # the result stops before the bad step
    assert np.isfinite(co.result.q).all()
    assert_runs_equal(co.result, py.result, tol=TOL)
    # a batch: the first plant to go names itself, with two workers as with one
    Kp = np.full(B, 300.0)
    Kp[3] = UNSTABLE_KP
    msgs = set()
    for engine in ("python", "compiled"):
        for workers in (1, 2):
            with pytest.raises(DivergenceError, match="plant 3 diverged") as info:
                pf.simulate_batch(
                    plants, pf.classical_ctc(puma), "paper", T_FINAL, DT, Kp=Kp,
                    workers=workers, engine=engine, **QUIET,
                )  # fmt: skip
            err = info.value
            msgs.add((_rounded(str(err)), err.time, err.joint, err.result.n_steps))
    assert len(msgs) == 1, msgs
    # inside the first chunk: the other worker cannot stop earlier (it looks at chunk ends),
    # so the partial length does not depend on timing
    assert next(iter(msgs))[1] < 0.1


def test_divergence_flag_freezes_the_same_plants(puma, plants, q0):
    Kp = np.full(B, 300.0)
    Kp[[1, 4]] = [UNSTABLE_KP, 3 * UNSTABLE_KP]
    runs = {}
    for engine in ("python", "compiled"):
        for workers in (1, 2):
            runs[engine, workers] = pf.simulate_batch(
                plants, pf.classical_ctc(puma), "paper", T_FINAL, DT,
                q0=q0, Kp=Kp, on_divergence="flag", workers=workers, engine=engine, **QUIET,
            )  # fmt: skip
    ref = runs["python", 1]
    assert ref.diverged.tolist() == [False, True, False, False, True]
    for key, got in runs.items():
        np.testing.assert_array_equal(got.diverged, ref.diverged, err_msg=str(key))
        np.testing.assert_array_equal(got.divergence_time, ref.divergence_time, err_msg=str(key))
        assert_runs_equal(got, ref, tol=TOL, what=str(key))
        for name in METRIC_NAMES:  # NaN for the diverged plants, equal for the others
            assert np.isnan(got.metrics[name][[1, 4]]).all()
            np.testing.assert_allclose(
                got.metrics[name][[0, 2, 3]], ref.metrics[name][[0, 2, 3]], rtol=TOL
            )
    # frozen at the last good position, at rest, from the divergence on
    got = runs["compiled", 1]
    for b in (1, 4):
        after = got.t >= got.divergence_time[b]
        assert after.sum() > 10
        k = int(np.argmax(after))  # the first frozen row; row k - 1 is the last good state
        assert np.isfinite(got.q[:, b]).all()
        np.testing.assert_array_equal(
            got.q[after, b], np.broadcast_to(got.q[k - 1, b], (after.sum(), 3))
        )
        np.testing.assert_array_equal(got.v[after, b], 0.0)
        assert np.abs(got.v[k - 1, b]).max() > 0  # it was moving when it went


# ---------------------------------------------------------------------------- logging
@pytest.mark.parametrize(
    "log",
    [
        dict(log_every=3),
        dict(log_every=7, signals=("q", "tau")),
        dict(log_every=0),
        dict(log_dtype=np.float32),
        dict(log_every=4, signals=("Kp",), log_dtype=np.float32),
    ],
    ids=["every3", "every7_subset", "metrics_only", "float32", "every4_kp_float32"],
)
def test_logging_variants(puma, plants, q0, log):
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    kw = dict(q0=q0, noise=pf.MeasurementNoise(*NOISE_STD, seed=5), **zoh_kw("zoh", 2), **QUIET)
    full = pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, engine="compiled", **kw)
    runs = [
        pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, engine=e, **log, **kw)
        for e in ("python", "compiled")
    ]
    py, co = runs
    every = log.get("log_every", 1)
    dtype = np.dtype(log.get("log_dtype", np.float64))
    signals = log.get("signals", SIGNALS) if every else ()
    assert tuple(co.signals) == tuple(signals)
    assert_runs_equal(co, py, tol=TOL)
    # metrics are full rate whatever is logged: those of the full log
    assert_metrics_equal(co, full, tol=TOL)
    assert_metrics_equal(py, full, tol=TOL)
    if every:
        np.testing.assert_array_equal(co.t, full.t[::every])
        for s in signals:
            assert co.signals[s].dtype == dtype
            np.testing.assert_array_equal(co.signals[s], full.signals[s][::every].astype(dtype))
    else:
        assert co.t.size == 0 and co.n_steps == round(T_LONG / DT)


# ---------------------------------------------------------------------------- stop
def _stopping(monkeypatch, after, how):
    """Wrap the core's run_loop: after the chunk that ends at step >= ``after``, stop.

    ``how="flag"``: set the shared stop flag (what Ctrl-C in the parent, or a worker, does);
    ``how="ctrl_c"``: raise KeyboardInterrupt inside the chunk's flush (Ctrl-C arriving there).
    """
    real = batch_module.run_loop

    def run_loop(loop, logs, tick, stop, *, catch_interrupt):
        def stopping_tick(k):
            tick(k)
            if k >= after:
                if how == "flag":
                    stop[0] = 1
                else:
                    raise KeyboardInterrupt

        return real(loop, logs, stopping_tick, stop, catch_interrupt=catch_interrupt)

    monkeypatch.setattr(batch_module, "run_loop", run_loop)


@pytest.mark.parametrize("how", ["flag", "ctrl_c"])
def test_a_stopped_run_keeps_the_same_steps_with_both_engines(puma, plants, q0, monkeypatch, how):
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    noise = pf.MeasurementNoise(*NOISE_STD, seed=9)
    kw = dict(q0=q0, noise=noise, workers=1, transient=0.5, **QUIET)  # 0.5 s: inside the part
    full = pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, engine="compiled", **kw)
    C = chunk_steps(B)
    _stopping(monkeypatch, 1, how)  # at the end of the first chunk
    parts = {}
    for engine in ("python", "compiled"):
        with pytest.warns(RuntimeWarning, match=rf"interrupted at t={C * DT:g} s"):
            parts[engine] = pf.simulate_batch(
                plants, ctrl, "paper", T_LONG, DT, engine=engine, on_interrupt="return", **kw
            )
        with pytest.raises(BatchInterrupted) as info:
            pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, engine=engine, **kw)
        assert_runs_equal(info.value.result, parts[engine], tol=TOL)
    py, co = parts["python"], parts["compiled"]
    assert co.interrupted and co.n_steps == C and co.t.size == C + 1  # the chunk boundary
    assert_runs_equal(co, py, tol=TOL)
    assert_metrics_equal(co, py, tol=TOL)
    for s in SIGNALS:  # what was computed is the full run's beginning
        np.testing.assert_array_equal(co.signals[s], full.signals[s][: C + 1])
    # metrics of the steps computed: those of the partial log
    for i in range(B):
        ref = compute_metrics(co.plant(i), transient=0.5)
        for name in METRIC_NAMES:
            np.testing.assert_allclose(
                co.metrics[name][i], getattr(ref, name), rtol=1e-12, err_msg=name
            )


# ---------------------------------------------------------------------------- where it applies
class ConstantGains(GainScheduler):
    """A user's scheduler (no fused kernel): constant Kp, Kv."""

    def __init__(self, kp, kv, n=3):
        self.n_joints = n
        self.kp, self.kv = float(kp), float(kv)

    def gains(self, e, edot):
        return np.full(e.shape, self.kp), np.full(e.shape, self.kv)


class DampedSliding(pf.Controller):
    """A user's own law: PD on the controller's model, plus gravity."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        model = self.model_for(q.shape[0])
        return 400.0 * (q_d - q) + 40.0 * (v_d - v) + model.gravity(q)


NO_LAW = "gives no compiled law (the Python loop runs it)"
CTC_NO_LAW = f"ComputedTorqueController {NO_LAW}"
STACKED = "controller model: method='{}' asks for the stacked Pinocchio models"


def _not_compiled(case, puma):
    """(controller, run options, the reason meta["engine"] gives) of a run left to Python."""
    ctc = pf.classical_ctc(puma)
    if case == "user_controller":
        return DampedSliding(puma), {}, f"DampedSliding {NO_LAW}"
    if case == "user_scheduler":
        user = ComputedTorqueController(puma, scheduler=ConstantGains(300.0, 35.0))
        return user, {}, CTC_NO_LAW
    if case == "kp_scale":
        return ctc, dict(kp_scale=np.linspace(0.8, 1.2, B)), CTC_NO_LAW
    if case == "kv_scale_fuzzy":
        return pf.fuzzy_ctc(puma), dict(kv_scale=1.1), CTC_NO_LAW
    if case in ("serial", "openmp"):
        return ctc, dict(method=case), STACKED.format(case)
    if case == "tanh":
        tanh = pf.classical_ctc(pf.load_puma(friction_model="tanh"))
        return tanh, {}, "controller model: friction model 'tanh' (compiled step: 'sign')"
    raise AssertionError(case)


@pytest.mark.parametrize(
    "case",
    ["user_controller", "user_scheduler", "kp_scale", "kv_scale_fuzzy",
     "serial", "openmp", "tanh"],
)  # fmt: skip
def test_where_the_compiled_step_does_not_apply_the_python_loop_says_why(puma, plants, case):
    ctrl, kw, why = _not_compiled(case, puma)
    res = pf.simulate_batch(plants, ctrl, "paper", 0.05, DT, **kw, **QUIET)
    assert res.meta["engine"].startswith("python (")
    assert why in res.meta["engine"], res.meta["engine"]
    assert res.n_steps == 50 and np.isfinite(res.q).all()
    with pytest.raises(ConfigurationError, match="engine='compiled' does not apply") as info:
        pf.simulate_batch(plants, ctrl, "paper", 0.05, DT, engine="compiled", **kw, **QUIET)
    assert why in str(info.value) and "use engine='auto'" in str(info.value)


def test_the_refusal_reaches_the_caller_from_forked_workers(puma, plants):
    with pytest.raises(ConfigurationError, match=r"does not apply to this run: .*no compiled law"):
        pf.simulate_batch(
            plants, pf.classical_ctc(puma), "paper", 0.05, DT,
            kp_scale=np.linspace(0.8, 1.2, B), workers=2, engine="compiled", **QUIET,
        )  # fmt: skip


def test_auto_is_compiled_for_every_built_in_law(puma, plants):
    for kind in KINDS:
        for B_ in (1, B):
            res = pf.simulate_batch(
                plants[:B_], make_controller(kind, puma, "tight"), "paper", 0.02, DT, **QUIET
            )
            assert res.meta["engine"] == "compiled", (kind, B_)
    single = pf.simulate(puma, pf.fuzzy_ctc(puma), "paper", 0.02, DT, **QUIET)
    assert single.meta["engine"] == "compiled"
    assert (
        pf.simulate(puma, pf.fuzzy_ctc(puma), "paper", 0.02, DT, engine="python", **QUIET).meta[
            "engine"
        ]
        == "python (engine='python')"
    )


def test_a_user_scheduler_in_python_equals_fixed_gains_compiled(puma, plants, q0):
    """Two code paths, one law: a GainScheduler subclass (Python loop) and fixed gains."""
    user = ComputedTorqueController(puma, scheduler=ConstantGains(300.0, 35.0), torque_limit=TIGHT)
    fixed = pf.classical_ctc(puma, Kp=300.0, Kv=35.0, torque_limit=TIGHT)
    a = pf.simulate_batch(plants, user, "paper", T_FINAL, DT, q0=q0, **QUIET)
    b = pf.simulate_batch(plants, fixed, "paper", T_FINAL, DT, q0=q0, **QUIET)
    assert a.meta["engine"].startswith("python") and b.meta["engine"] == "compiled"
    assert_runs_equal(b, a, tol=TOL)


# ---------------------------------------------------------------------------- overrides run
BIAS = np.array([4.0, -6.0, 2.0])  # N m
LIM = np.asarray(TIGHT)  # N m


class BiasedCTC(ComputedTorqueController):
    """A user's CTC whose torque() adds a constant bias: the compiled law would drop it."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d) + BIAS


class HalvedCommandCTC(ComputedTorqueController):
    """A user's CTC whose command() halves the torque after the limit."""

    def command(self, t, q, v, q_d, v_d, a_d):
        return 0.5 * super().command(t, q, v, q_d, v_d, a_d)


class BiasedPD(PDGravityController):
    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d) + BIAS


@pytest.mark.parametrize(
    ("cls", "base_kind", "law"),
    [
        (BiasedCTC, "ctc", lambda tau: np.clip(tau + BIAS, -LIM, LIM)),
        (HalvedCommandCTC, "ctc", lambda tau: 0.5 * np.clip(tau, -LIM, LIM)),
        (BiasedPD, "pdg", lambda tau: np.clip(tau + BIAS, -LIM, LIM)),
    ],
)
def test_a_subclass_that_overrides_the_law_runs_its_override(puma, plants, cls, base_kind, law):
    base = make_controller(base_kind, puma, "tight")
    free = make_controller(base_kind, puma, "none")  # the law before the limit
    if base_kind == "ctc":
        mine = cls(puma, torque_limit=TIGHT)
    else:
        mine = cls(puma, Kp=base.Kp, Kv=base.Kv, torque_limit=TIGHT)
    res = pf.simulate(plants[2], mine, "paper", T_FINAL, DT, **QUIET)
    assert res.meta["engine"] == f"python ({cls.__name__} {NO_LAW})"
    with pytest.raises(ConfigurationError, match=f"{cls.__name__} gives no compiled law"):
        pf.simulate(plants[2], mine, "paper", T_FINAL, DT, engine="compiled", **QUIET)
    # every logged torque is the override's law at the logged state (the base evaluated there)
    for k in range(0, res.t.size, 17):
        args = (res.t[k], res.q[k], res.v[k], res.q_d[k], res.v_d[k], res.a_d[k])
        expected = law(free.evaluate(*args)[0])
        np.testing.assert_allclose(
            res.tau[k], expected, rtol=0, atol=1e-12 * (1 + np.abs(expected).max())
        )
    plain = pf.simulate(plants[2], base, "paper", T_FINAL, DT, **QUIET)
    assert plain.meta["engine"] == "compiled"
    assert np.abs(plain.tau - res.tau).max() > 1.0  # N m: the override changed the run


# ---------------------------------------------------------------------------- metrics
def _synthetic(t):
    """e (T, 1, 2) and tau (T, 1, 2) with closed-form integrals, and a random third pair."""
    e = np.stack([0.2 * np.exp(-t / 0.5), 0.01 * np.sin(2 * np.pi * t)], axis=-1)[:, None, :]
    tau = np.stack([5.0 * np.sin(2 * np.pi * t), np.full(t.size, -2.0)], axis=-1)[:, None, :]
    return e, tau


def _feed(t, e, tau, cuts, band, transient):
    """Feed the chunks [c_i, c_{i+1}] (overlapping by one sample), as the core does."""
    B_, n = e.shape[1:]
    acc = MetricsAccumulator(B_, n, band, transient, float(t[0]))
    bounds = [0, *cuts, t.size - 1]
    for i, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        acc.update(t[lo : hi + 1], e[lo : hi + 1], tau[lo : hi + 1], i == 0)
    return acc.finish()


def _numpy_metrics(t, e, tau, band, transient):
    """The metrics written out with numpy (trapezoid rule), one column per joint."""
    after = t >= transient
    span, span_a = t[-1] - t[0], t[after][-1] - t[after][0]
    return {
        "rms_error": np.sqrt(np.trapezoid(e**2, t, axis=0) / span),
        "max_error": np.abs(e).max(axis=0),
        "rms_error_after": np.sqrt(np.trapezoid(e[after] ** 2, t[after], axis=0) / span_a),
        "max_error_after": np.abs(e[after]).max(axis=0),
        "iae": np.trapezoid(np.abs(e), t, axis=0),
        "itae": np.trapezoid(t[:, None] * np.abs(e), t, axis=0),
        "settling_time": settling_time(t, e, band),
        "peak_torque": np.abs(tau).max(axis=0),
        "rms_torque": np.sqrt(np.trapezoid(tau**2, t, axis=0) / span),
        "torque_variation": total_variation(tau),
    }


@pytest.mark.parametrize(
    "cuts",
    [[], [100], [1, 2, 3, 500, 1999], [700, 1400], list(range(100, 2000, 100))],
    ids=["whole", "one_cut", "tiny_chunks", "cut_at_transient", "chunks_of_100"],
)
def test_streaming_metrics_equal_numpy_and_the_closed_forms(cuts):
    """Chunks (any sizes, a cut on the transient sample) give the metrics of the whole run:
    bitwise (the sums run interval by interval in time order), and numpy's to rounding."""
    rng = np.random.default_rng(0)
    h = 1e-3 * rng.uniform(0.5, 1.5, 2000)  # s: a non-uniform grid
    t = np.concatenate([[0.0], np.cumsum(h)])
    transient = float(t[700])
    e, tau = _synthetic(t)
    extra_e = rng.normal(0, 1e-3, (t.size, 1, 1)) * np.exp(-t)[:, None, None]
    extra_tau = rng.normal(0, 3.0, (t.size, 1, 1))
    e, tau = np.concatenate([e, extra_e], axis=2), np.concatenate([tau, extra_tau], axis=2)
    # a second row (plant) with its own signals: rows must not mix
    e = np.concatenate([e, 1.5 * e[::-1]], axis=1)
    tau = np.concatenate([tau, -0.5 * tau + 1.0], axis=1)
    band = np.array([5e-3, 0.02, 5e-4])  # rad
    got = _feed(t, e, tau, cuts, band, transient)
    whole_fed = _feed(t, e, tau, [], band, transient)
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(got[name], whole_fed[name], err_msg=name)
    for b in range(2):
        ref = _numpy_metrics(t, e[:, b], tau[:, b], band, transient)
        for name in METRIC_NAMES:
            np.testing.assert_allclose(
                got[name][b], ref[name], rtol=1e-12, atol=1e-15, err_msg=f"{name} row {b}"
            )
    # compute_metrics (the whole run as one chunk) on the same signals
    z = np.zeros((t.size, 3))
    res = SimulationResult(
        t=t, q=-e[:, 0], v=z, a=z, q_d=z, v_d=z, a_d=z, e=e[:, 0], tau=tau[:, 0], tau_ext=z,
        Kp=z, Kv=z, meta={"joint_names": ["a", "b", "c"]},
    )  # fmt: skip
    whole = compute_metrics(res, band=band, transient=transient)
    for name in METRIC_NAMES:  # the same kernel: bitwise
        np.testing.assert_array_equal(got[name][0], getattr(whole, name), err_msg=name)
    # closed forms of the first two joints, to the trapezoid rule's accuracy on this grid
    T = t[-1]
    np.testing.assert_allclose(got["iae"][0, 0], 0.2 * 0.5 * (1 - np.exp(-T / 0.5)), rtol=1e-6)
    np.testing.assert_allclose(got["max_error"][0, :2], [0.2, 0.01], rtol=1e-4)
    np.testing.assert_allclose(got["peak_torque"][0, :2], [5.0, 2.0], rtol=1e-4)
    np.testing.assert_allclose(got["rms_torque"][0, 1], 2.0, rtol=1e-12)
    np.testing.assert_allclose(
        got["settling_time"][0, :2], [0.5 * np.log(0.2 / 5e-3), 0.0], atol=2e-3
    )
    np.testing.assert_allclose(got["torque_variation"][0, 1], 0.0, atol=0)


@pytest.mark.parametrize("where", [0, 350, 1000, 2000])
@pytest.mark.parametrize("signal", ["e", "tau"])
def test_nan_propagates_to_the_max_metrics(where, signal):
    """A NaN anywhere (first sample, a chunk, after the transient, last sample) shows."""
    t = np.linspace(0.0, 2.0, 2001)
    e, tau = _synthetic(t)
    (e if signal == "e" else tau)[where, 0, 0] = np.nan
    got = _feed(t, e, tau, [350, 1000, 1500], np.array([1e-3, 0.02]), 1.0)
    if signal == "e":
        assert np.isnan(got["max_error"][0, 0]) and np.isnan(got["iae"][0, 0])
        assert np.isnan(got["max_error_after"][0, 0]) == (where >= 1000)
        assert np.isfinite(got["max_error"][0, 1])
    else:
        assert np.isnan(got["peak_torque"][0, 0]) and np.isnan(got["rms_torque"][0, 0])
        assert np.isfinite(got["max_error"][0, 0]) and np.isfinite(got["peak_torque"][0, 1])
        assert np.isnan(got["torque_variation"][0, 0])
