"""Batch simulation: plant by plant equal to single simulations, with DISTINCT parameters.

The reference everywhere is ``simulate()`` (one plant, one Pinocchio model, one Python loop),
an independent code path; the batch path stacks arms and runs them in lock step. Plants
differ in masses, inertias, friction, payload, initial state and disturbance, so a batch that
used one plant's parameters for another (the ModelPool thread-to-model pitfall) fails.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pinocchio as pin
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.controllers import classical_ctc, fuzzy_ctc, pd_gravity
from puma_fuzzy.errors import ConfigurationError, DivergenceError, InputError, ModelError
from puma_fuzzy.model.batch_dynamics import BatchDynamics, stack_models
from puma_fuzzy.results.batch_result import BatchInterrupted, BatchResult
from puma_fuzzy.results.metrics import compute_metrics
from puma_fuzzy.sim.batch import simulate_batch
from puma_fuzzy.sim.disturbances import SinusoidDisturbance, StepDisturbance
from puma_fuzzy.sim.simulate import simulate
from puma_fuzzy.sim.trajectory import PaperTrajectory

T_FINAL = 0.6  # s: short runs keep the file fast; the transient below fits inside
DT = 1e-3
TRANSIENT = 0.3
TOL = 1e-12  # the bar: batch equals single simulations to 1e-12


@pytest.fixture(scope="module")
def plants(puma):
    rng = np.random.default_rng(2024)
    out = []
    for _ in range(7):  # odd count: padding of the last stacked group is exercised
        out.append(
            puma.perturbed(
                mass_scale=rng.uniform(0.6, 1.4, 3),
                inertia_scale=rng.uniform(0.6, 1.4, 3),
                friction_scale=rng.uniform(0.3, 2.0, 3),
                payload_mass=rng.uniform(0.0, 3.0),
            )
        )
    return out


@pytest.fixture(scope="module")
def initial(plants):
    rng = np.random.default_rng(7)
    B = len(plants)
    return rng.uniform(-0.05, 0.05, (B, 3)), rng.uniform(-0.1, 0.1, (B, 3))


def _assert_same(batch_result, i, single, tol=TOL):
    r = batch_result.plant(i)
    np.testing.assert_allclose(r.t, single.t, rtol=0, atol=0)
    for name in ("q", "v"):
        np.testing.assert_allclose(
            getattr(r, name), getattr(single, name), rtol=0, atol=tol, err_msg=f"plant {i} {name}"
        )
    scale = 1.0 + np.abs(single.tau).max()
    np.testing.assert_allclose(
        r.tau, single.tau, rtol=0, atol=tol * scale, err_msg=f"plant {i} tau"
    )
    for name in ("a", "Kp", "Kv", "tau_ext"):
        ref = getattr(single, name)
        np.testing.assert_allclose(
            getattr(r, name),
            ref,
            rtol=0,
            atol=tol * (1.0 + np.abs(ref).max()),
            err_msg=f"plant {i} {name}",
        )


# ---------------------------------------------------------------------------- dynamics engine
def test_parameters_really_differ(plants):
    """Guard for the tests below: the plants' dynamics differ by far more than the tolerance."""
    q = np.full(3, 0.3)
    M = [p.mass_matrix(q) for p in plants]
    assert min(np.abs(M[0] - m).max() for m in M[1:]) > 1e-2


def test_naive_pool_is_wrong_and_batch_dynamics_is_right(plants, rng):
    """The platform pitfall: a ModelPool of per-sample models picks the model by thread."""
    B = len(plants)
    q = rng.uniform(-1, 1, (B, 3))
    v = rng.uniform(-1, 1, (B, 3))
    tau = rng.uniform(-50, 50, (B, 3))
    ref = np.array(
        [pin.aba(p.model, p.model.createData(), q[i], v[i], tau[i]) for i, p in enumerate(plants)]
    )
    pool = pin.ModelPool(plants[0].model, B)
    entries = pool.getModels()
    for i, p in enumerate(plants):
        entries[i] = p.model
    naive = np.zeros((3, B), order="F")
    pin.abaInParallel(2, pool, q.T, v.T, tau.T, naive)
    assert np.abs(naive.T - ref).max() > 1e-3  # silently wrong for some samples
    for method in ("openmp", "serial"):
        bd = BatchDynamics([p.model for p in plants], method=method, threads=2, group_size=2)
        assert bd.method == method
        got = bd.aba(q, v, tau)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12, err_msg=method)
    serial = BatchDynamics([p.model for p in plants], method="serial", convention="local")
    assert np.array_equal(serial.aba(q, v, tau), ref)  # bitwise: same LOCAL-convention ABA


def test_batch_rnea_matches_robot_inverse_dynamics(plants, rng):
    B = len(plants)
    q, v, a = (rng.uniform(-1, 1, (B, 3)) for _ in range(3))
    ref = np.array(
        [p.inverse_dynamics(q[i], v[i], a[i], friction=False) for i, p in enumerate(plants)]
    )
    for method in ("openmp", "serial"):
        bd = BatchDynamics([p.model for p in plants], method=method, threads=2, group_size=3)
        np.testing.assert_array_equal(bd.rnea(q, v, a), ref)


def test_shared_method_with_one_model(puma, rng):
    q, v, a = (rng.uniform(-1, 1, (50, 3)) for _ in range(3))
    bd = BatchDynamics([puma.model] * 50)
    assert bd.method == "shared"
    ref = np.array([puma.inverse_dynamics(q[i], v[i], a[i], friction=False) for i in range(50)])
    np.testing.assert_array_equal(bd.rnea(q, v, a), ref)


def test_stack_models_is_bitwise_the_arm(plants, rng):
    S = stack_models([p.model for p in plants])
    assert S.nq == 3 * len(plants)
    q, v, tau = (rng.uniform(-1, 1, S.nq) for _ in range(3))
    got = pin.aba(S, S.createData(), q, v, tau)
    for i, p in enumerate(plants):
        s = slice(3 * i, 3 * i + 3)
        assert np.array_equal(got[s], pin.aba(p.model, p.model.createData(), q[s], v[s], tau[s]))


def test_stack_models_rejects_different_arms(puma, ur5):
    with pytest.raises(ModelError, match="different structure"):
        stack_models([puma.model, ur5.model])
    with pytest.raises(ModelError, match="different structure"):
        BatchDynamics([puma.model, ur5.model])


def test_batch_dynamics_bad_shapes(plants):
    bd = BatchDynamics([p.model for p in plants], method="serial")
    with pytest.raises(ConfigurationError, match=r"shape \(7, 3\)"):
        bd.aba(np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ConfigurationError, match="method must be one of"):
        BatchDynamics([plants[0].model], method="gpu")
    with pytest.raises(ConfigurationError, match="same parameters"):
        BatchDynamics([p.model for p in plants], method="shared")


# ---------------------------------------------------------------------------- batch == single
@pytest.mark.parametrize(("workers", "convention"), [(1, "world"), (2, "world"), (1, "local")])
def test_fuzzy_ctc_batch_equals_single_simulations(puma, plants, initial, workers, convention):
    ctrl = fuzzy_ctc(puma)
    q0, v0 = initial
    B = len(plants)
    dist = [
        StepDisturbance(magnitude=[i, -0.5 * i, 0.2 * i], t_start=0.1 * (i % 3)) for i in range(B)
    ]
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        q0=q0,
        v0=v0,
        disturbance=dist,
        workers=workers,
        transient=TRANSIENT,
        progress=False,
        convention=convention,
    )
    assert res.meta["workers"] == workers
    assert res.n_steps == round(T_FINAL / DT) and not res.interrupted
    for i, p in enumerate(plants):
        single = simulate(
            p,
            ctrl,
            PaperTrajectory(),
            T_FINAL,
            DT,
            q0=q0[i],
            v0=v0[i],
            disturbance=dist[i],
            progress=False,
        )
        _assert_same(res, i, single, tol=0.0 if convention == "local" else TOL)


def test_openmp_path_equals_single_simulations(puma, plants, initial):
    """Pinocchio's parallel ABA (WORLD convention) rounds differently; still within 1e-12."""
    ctrl = fuzzy_ctc(puma)
    q0, v0 = initial
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        q0=q0,
        v0=v0,
        workers=1,
        threads=2,
        method="openmp",
        group_size=2,
        transient=TRANSIENT,
        progress=False,
    )
    assert res.meta["method"] == "openmp"
    for i in (0, 3, 6):
        single = simulate(
            plants[i], ctrl, PaperTrajectory(), T_FINAL, DT, q0=q0[i], v0=v0[i], progress=False
        )
        _assert_same(res, i, single)


def test_controller_model_per_plant_and_fixed_gains_per_plant(puma, plants):
    B = len(plants)
    Kp = np.linspace(200.0, 600.0, B)
    Kv = 2.0 * np.sqrt(Kp)
    ctrl = classical_ctc(puma)
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        controller_model="plant",
        Kp=Kp,
        Kv=Kv,
        workers=1,
        transient=TRANSIENT,
        progress=False,
    )
    for i in (0, 4, 6):
        own = classical_ctc(plants[i], Kp=Kp[i], Kv=Kv[i])
        single = simulate(plants[i], own, PaperTrajectory(), T_FINAL, DT, progress=False)
        _assert_same(res, i, single)
        # exact model and no disturbance: e'' + Kv e' + Kp e = 0 up to Euler's O(dt)
        assert np.abs(res.plant(i).e[-1]).max() < 1e-2


class _ScaledScheduler(pf.GainScheduler):
    """Reference for kp_scale/kv_scale: the same scheduler with scaled outputs."""

    def __init__(self, base, kp, kv):
        self.base, self.kp, self.kv, self.n_joints = base, kp, kv, base.n_joints

    def gains(self, e, edot):
        Kp, Kv = self.base.gains(e, edot)
        return self.kp * Kp, self.kv * Kv


def test_scheduler_scale_factors_per_plant(puma, plants):
    B = len(plants)
    ctrl = fuzzy_ctc(puma)
    kp_scale = np.linspace(0.5, 1.5, B)
    kv_scale = np.linspace(1.2, 0.8, B)
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        kp_scale=kp_scale,
        kv_scale=kv_scale,
        workers=1,
        transient=TRANSIENT,
        progress=False,
    )
    for i in (1, 5):
        ref_ctrl = pf.control.controllers.ComputedTorqueController(
            puma, scheduler=_ScaledScheduler(ctrl.scheduler, kp_scale[i], kv_scale[i])
        )
        single = simulate(plants[i], ref_ctrl, PaperTrajectory(), T_FINAL, DT, progress=False)
        _assert_same(res, i, single)


def test_pd_gravity_and_zoh_control(puma, plants):
    ctrl = pd_gravity(puma, torque_limit="urdf")
    dist = SinusoidDisturbance(amplitude=[5.0, 3.0, 1.0], frequency=2.0)
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        control="zoh",
        control_dt=5 * DT,
        disturbance=dist,
        workers=1,
        transient=TRANSIENT,
        progress=False,
    )
    for i in (2, 6):
        single = simulate(
            plants[i],
            ctrl,
            PaperTrajectory(),
            T_FINAL,
            DT,
            control="zoh",
            control_dt=5 * DT,
            disturbance=dist,
            progress=False,
        )
        _assert_same(res, i, single)


# ---------------------------------------------------------------------------- metrics and logs
def test_metrics_equal_compute_metrics_of_single_runs(puma, plants):
    ctrl = fuzzy_ctc(puma)
    band = np.deg2rad([1.0, 2.0, 3.0])  # wide enough that settling times are finite
    res = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        log_every=0,
        band=band,
        transient=TRANSIENT,
        workers=1,
        progress=False,
    )
    assert res.signals == {} and res.t.size == 0
    finite = 0
    for i, p in enumerate(plants):
        single = simulate(p, ctrl, PaperTrajectory(), T_FINAL, DT, progress=False)
        ref = compute_metrics(single, band=band, transient=TRANSIENT)
        got = res.plant_metrics(i)
        for name in pf.results.batch_result.METRIC_NAMES:
            np.testing.assert_allclose(
                getattr(got, name), getattr(ref, name), rtol=1e-11, atol=1e-14, err_msg=name
            )
        finite += int(np.isfinite(ref.settling_time).sum())
    assert finite > 0  # the settling-time interpolation was exercised


def test_decimated_and_float32_logs(puma, plants):
    ctrl = fuzzy_ctc(puma)
    full = simulate_batch(
        plants, ctrl, PaperTrajectory(), T_FINAL, DT, workers=1, transient=TRANSIENT, progress=False
    )
    dec = simulate_batch(
        plants,
        ctrl,
        PaperTrajectory(),
        T_FINAL,
        DT,
        log_every=7,
        signals=("q", "tau"),
        log_dtype=np.float32,
        workers=2,
        transient=TRANSIENT,
        progress=False,
    )
    np.testing.assert_array_equal(dec.t, full.t[::7])
    assert dec.q.dtype == np.float32 and set(dec.signals) == {"q", "tau"}
    np.testing.assert_allclose(dec.q, full.q[::7], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(dec.tau, full.tau[::7], rtol=1e-6, atol=1e-4)
    for name in pf.results.batch_result.METRIC_NAMES:  # metrics are full rate whatever is logged
        np.testing.assert_allclose(dec.metrics[name], full.metrics[name], rtol=1e-13)
    with pytest.raises(AttributeError, match="was not logged"):
        dec.Kp  # noqa: B018
    with pytest.raises(ConfigurationError, match="needs every signal logged"):
        dec.plant(0)
    assert dec.memory_bytes() < full.memory_bytes()


def test_log_budget_refused_before_running(puma, plants):
    with pytest.raises(ConfigurationError, match="max_log_bytes"):
        simulate_batch(
            plants,
            classical_ctc(puma),
            PaperTrajectory(),
            T_FINAL,
            DT,
            max_log_bytes=1e5,
            transient=TRANSIENT,
        )


def test_memory_for_1000_plants_10_s_is_inside_2_gb():
    """The issue's memory case, computed from the layout (T, B, n) without running it."""
    T, B, n = 10_001, 1000, 3
    float32_all = T * B * n * 4 * len(pf.results.batch_result.SIGNALS)
    assert float32_all < pf.sim.batch.DEFAULT_MAX_LOG_BYTES < 2e9


# ---------------------------------------------------------------------------- bad input
def test_shapes_that_do_not_match_b(puma, plants):
    ctrl = classical_ctc(puma)
    kw = dict(transient=TRANSIENT, progress=False)
    with pytest.raises(InputError, match=r"q0 has 3 rows but there are B=7 plants"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, q0=np.zeros((3, 3)), **kw)
    with pytest.raises(InputError, match=r"v0 must have shape \(3,\)"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, v0=np.zeros((7, 2)), **kw)
    with pytest.raises(InputError, match=r"Kp must be a scalar, \(3,\) per joint, \(7,\) per"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, Kp=np.ones(5), **kw)
    with pytest.raises(InputError, match="disturbance has 2 entries but there are B=7"):
        simulate_batch(
            plants, ctrl, "paper", T_FINAL, DT, disturbance=[StepDisturbance([1, 1, 1])] * 2, **kw
        )
    with pytest.raises(InputError, match="controller_model has 1 robots but there are B=7"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, controller_model=[puma], **kw)
    with pytest.raises(InputError, match="kp_scale must be > 0"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, kp_scale=-1.0, **kw)


def test_bad_settings(puma, plants, ur5):
    ctrl = fuzzy_ctc(puma)
    kw = dict(transient=TRANSIENT, progress=False)
    with pytest.raises(ConfigurationError, match="plants is empty"):
        simulate_batch([], ctrl, "paper", T_FINAL, DT, **kw)
    with pytest.raises(ConfigurationError, match="plant 1 has 6 joints"):
        simulate_batch([puma, ur5], ctrl, "paper", T_FINAL, DT, **kw)
    with pytest.raises(ConfigurationError, match="Use kp_scale/kv_scale"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, Kp=100.0, **kw)
    with pytest.raises(ConfigurationError, match="whole multiple"):
        simulate_batch(plants, ctrl, "paper", 0.6005, 1e-3, **kw)
    with pytest.raises(ConfigurationError, match="unknown signals"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, signals=("q", "jerk"), **kw)
    with pytest.raises(ConfigurationError, match="controller_model must be"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, controller_model="nominal", **kw)
    with pytest.raises(ConfigurationError, match="transient must lie in"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, transient=5.0)
    with pytest.raises(ConfigurationError, match="on_interrupt must be"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, on_interrupt="ignore", **kw)
    with pytest.raises(ConfigurationError, match="log_dtype must be"):
        simulate_batch(plants, ctrl, "paper", T_FINAL, DT, log_dtype=np.float16, **kw)


# ---------------------------------------------------------------------------- divergence
def _unstable_gains(B, bad):
    Kp = np.full(B, 300.0)
    Kp[bad] = 1e7  # omega dt = 3.2 > 2: semi-implicit Euler is unstable for this plant
    return Kp


def test_divergence_raises_with_partial_result(puma, plants):
    B = len(plants)
    with pytest.raises(DivergenceError, match="plant 4 diverged") as info:
        simulate_batch(
            plants,
            classical_ctc(puma),
            "paper",
            T_FINAL,
            DT,
            Kp=_unstable_gains(B, 4),
            workers=2,
            transient=TRANSIENT,
            progress=False,
        )
    partial = info.value.result
    assert 0 < partial.n_steps < round(T_FINAL / DT)
    assert np.isfinite(partial.q).all()
    assert info.value.time > 0 and info.value.joint in (0, 1, 2)


def test_divergence_flag_keeps_the_others(puma, plants):
    B = len(plants)
    ctrl = classical_ctc(puma)
    Kp = _unstable_gains(B, 2)
    res = simulate_batch(
        plants,
        ctrl,
        "paper",
        T_FINAL,
        DT,
        Kp=Kp,
        on_divergence="flag",
        workers=1,
        transient=TRANSIENT,
        progress=False,
    )
    assert res.diverged.tolist() == [i == 2 for i in range(B)]
    assert np.isfinite(res.divergence_time[2]) and np.isinf(res.divergence_time[0])
    assert np.isnan(res.metrics["rms_error"][2]).all()
    single = simulate(
        plants[5], classical_ctc(puma, Kp=300.0), "paper", T_FINAL, DT, progress=False
    )
    _assert_same(res, 5, single)  # a neighbour is untouched by the frozen plant
    p = res.percentiles((50.0,))
    assert np.isfinite(p["rms_error"]).all()


# ---------------------------------------------------------------------------- interrupt
class _InterruptingScheduler(_ScaledScheduler):
    def __init__(self, base, after):
        super().__init__(base, 1.0, 1.0)
        self.calls, self.after = 0, after

    def gains(self, e, edot):
        self.calls += 1
        if self.calls == self.after:
            raise KeyboardInterrupt
        return self.base.gains(e, edot)


@pytest.mark.parametrize("mode", ["raise", "return"])
def test_interrupt_keeps_what_was_computed(puma, plants, mode):
    base = fuzzy_ctc(puma)
    full = simulate_batch(
        plants, base, "paper", T_FINAL, DT, workers=1, transient=TRANSIENT, progress=False
    )
    ctrl = pf.control.controllers.ComputedTorqueController(
        puma, scheduler=_InterruptingScheduler(base.scheduler, after=251)
    )
    kw = dict(workers=1, transient=TRANSIENT, progress=False, on_interrupt=mode)
    if mode == "raise":
        with pytest.raises(BatchInterrupted, match="interrupted at t=0.249") as info:
            simulate_batch(plants, ctrl, "paper", T_FINAL, DT, **kw)
        part = info.value.result
        assert isinstance(info.value, KeyboardInterrupt)
    else:
        with pytest.warns(RuntimeWarning, match="interrupted"):
            part = simulate_batch(plants, ctrl, "paper", T_FINAL, DT, **kw)
    assert part.interrupted and part.n_steps == 249 and part.t.size == 250
    # the interrupting scheduler runs in the Python loop, the full run compiled: rounding apart
    np.testing.assert_allclose(part.q, full.q[:250], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        part.tau, full.tau[:250], rtol=0, atol=1e-12 * np.abs(full.tau).max()
    )
    assert np.isfinite(part.metrics["iae"]).all()


class SlowCTC(pf.control.controllers.ComputedTorqueController):
    """The classical CTC made 0.2 ms slower a step: a run whose length no machine shortens."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        time.sleep(2e-4)
        return super().torque(t, q, v, q_d, v_d, a_d)


def test_ctrl_c_stops_forked_workers(puma, plants):
    """SIGINT to the parent: workers stop at a chunk boundary, the result keeps their work."""
    ctrl = SlowCTC(puma)  # 60 s of 1 ms steps: at least 12 s of work per worker
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.warns(RuntimeWarning, match="interrupted"):
            res = simulate_batch(
                plants * 6,
                ctrl,
                "paper",
                60.0,
                DT,
                workers=2,
                log_every=10,
                signals=("q",),
                on_interrupt="return",
                progress=False,
            )
    except KeyboardInterrupt:  # pragma: no cover - the signal arrived outside the run
        pytest.skip("SIGINT arrived outside simulate_batch")
    finally:
        timer.cancel()
    assert res.interrupted
    assert 0 < res.n_steps < 60_000
    assert np.isfinite(res.q).all()
    assert res.t.size == res.q.shape[0]


def test_forked_workers_survive_numba_parallel_in_the_parent(puma, plants, monkeypatch):
    """numba's OpenMP layer kills a forked child that launches a parallel kernel after the
    parent did; workers therefore call the scheduler in blocks below the threshold."""
    import puma_fuzzy.control.scheduler as sched_mod
    import puma_fuzzy.fuzzy.system as fsys

    monkeypatch.setattr(sched_mod, "PARALLEL_THRESHOLD", 30)
    monkeypatch.setattr(fsys, "PARALLEL_THRESHOLD", 30)
    ctrl = fuzzy_ctc(puma)
    ctrl.scheduler.gains(np.zeros((50, 3)), np.zeros((50, 3)))  # parallel kernel in the parent
    many = plants * 6  # 21 rows x 3 joints per worker > 30: parallel unless blocked
    two = simulate_batch(
        many, ctrl, "paper", 0.35, DT, workers=2, log_every=0, transient=0.2, progress=False
    )
    one = simulate_batch(
        many, ctrl, "paper", 0.35, DT, workers=1, log_every=0, transient=0.2, progress=False
    )
    for name in pf.results.batch_result.METRIC_NAMES:
        np.testing.assert_array_equal(two.metrics[name], one.metrics[name])


def test_default_budget_refuses_a_float64_log_of_1000_plants_for_10_s(puma):
    """B = 1000 plants, 10 s at 1 kHz, every signal in float64 is 1.44 GB: refused up front
    (before any model is built) with the fixes named; float32 (0.72 GB) is accepted."""
    plants = [puma] * 1000
    with pytest.raises(ConfigurationError, match=r"needs 1\.44 GB.*log_dtype=np\.float32"):
        simulate_batch(plants, classical_ctc(puma), "paper", 10.0, DT, progress=False)


def test_concatenate_merges_chunks_in_plant_order(puma, plants):
    ctrl = fuzzy_ctc(puma)
    kw = dict(workers=1, progress=False, log_every=5)
    whole = simulate_batch(plants, ctrl, PaperTrajectory(), T_FINAL, DT, **kw)
    parts = [
        simulate_batch(plants[lo:hi], ctrl, PaperTrajectory(), T_FINAL, DT, **kw)
        for lo, hi in ((0, 2), (2, 3), (3, len(plants)))
    ]
    merged = BatchResult.concatenate(parts)
    assert merged.n_plants == whole.n_plants
    for k in whole.signals:
        np.testing.assert_allclose(merged.signals[k], whole.signals[k], rtol=1e-12, atol=1e-12)
    for k in whole.metrics:
        np.testing.assert_allclose(merged.metrics[k], whole.metrics[k], rtol=1e-12, atol=1e-15)
    other = simulate_batch(
        plants[:2], ctrl, PaperTrajectory(), T_FINAL, DT, **dict(kw, log_every=1)
    )
    with pytest.raises(ConfigurationError, match="was not run with the settings of result 0"):
        BatchResult.concatenate([parts[0], other])
    with pytest.raises(ConfigurationError, match="at least one BatchResult"):
        BatchResult.concatenate([])


def test_a_vector_that_reads_both_per_joint_and_per_plant_is_refused(puma):
    """B == n: a (B,) vector is ambiguous (per joint or per plant); (B, n) is asked for."""
    scale = np.array([0.8, 1.0, 1.3])
    kw = dict(progress=False, workers=1)
    with pytest.raises(InputError, match=r"kp_scale has shape \(3,\), which reads both"):
        simulate_batch([puma] * 3, classical_ctc(puma), "paper", 0.01, 1e-3, kp_scale=scale, **kw)
    per_plant = np.repeat(scale[:, None], 3, axis=1)
    res = simulate_batch(
        [puma] * 3, classical_ctc(puma), "paper", 0.01, 1e-3, kp_scale=per_plant, **kw
    )
    np.testing.assert_allclose(res.Kp[0], 300.0 * per_plant)
    # B != n: the shapes are not ambiguous and a (B,) vector is per plant
    res4 = simulate_batch(
        [puma] * 4, classical_ctc(puma), "paper", 0.01, 1e-3, kp_scale=[1, 2, 3, 4], **kw
    )
    np.testing.assert_allclose(res4.Kp[0][:, 0], [300, 600, 900, 1200])


def test_metadata_says_how_the_workers_ran_the_dynamics(puma, plants):
    kw = dict(progress=False, log_every=0)
    one = simulate_batch(plants, classical_ctc(puma), "paper", 0.05, 1e-3, workers=1, **kw)
    two = simulate_batch(plants, classical_ctc(puma), "paper", 0.05, 1e-3, workers=2, **kw)
    assert one.meta["method"] == two.meta["method"] != "single"
    assert two.meta["workers"] == 2


def test_repeated_plants_share_their_stacked_models_bitwise():
    import pickle

    from puma_fuzzy.model.batch_dynamics import BatchDynamics

    nominal = pf.load_puma()
    u = pf.PlantUncertainty(mass_scale=pf.Uniform(0.8, 1.2))
    base = u.plants(nominal, u.sample(8, 0, n_bodies=nominal.model.njoints - 1, n_joints=3))
    repeated = [p.model for p in base * 12]  # a tuner's K = 12 candidates x 8 conditions
    copies = [pickle.loads(pickle.dumps(m)) for m in repeated]  # same numbers, new objects
    rng = np.random.default_rng(3)
    q, v, tau = (rng.normal(size=(96, 3)) for _ in range(3))
    for method in ("serial", "openmp"):
        shared = BatchDynamics(repeated, method=method, threads=2)
        alone = BatchDynamics(copies, method=method, threads=2)
        assert len({id(g) for g in shared._groups}) < len({id(g) for g in alone._groups})
        np.testing.assert_array_equal(shared.aba(q, v, tau), alone.aba(q, v, tau))
        np.testing.assert_array_equal(shared.rnea(q, v, tau), alone.rnea(q, v, tau))
