"""The compiled step: divergence, logging, a stopped run, where it applies, overrides, metrics.

What the loop computes is checked against a reference loop in tests/test_loop_oracle.py
(it replaced the engine-to-engine comparisons that were here). What stays: divergence
(raise and flag, one worker and two, across a chunk boundary), the logging variants against
the full log, a stopped run against the full run's beginning, what runs compiled
(``meta["law"]``, ``meta["plant_dynamics"]``) and why not, a user's override running, and
the streaming metrics against numpy on known signals.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy import GainScheduler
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
CHUNK_MAX = 1000  # steps per chunk in this module (conftest): the runs cross chunk boundaries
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


# ---------------------------------------------------------------------------- divergence
UNSTABLE_KP = 1e7  # 1/s^2: omega dt = 3.2 > 2, semi-implicit Euler blows up


def test_a_plant_that_diverges_in_the_second_chunk_is_frozen_from_there(puma, plants, q0):
    """N = 2357 steps: three chunks; hold = 7 does not divide 1000, so control updates and
    noise draws straddle the chunk boundaries; plant 2 diverges inside the second chunk, the
    others run to the end (the loop itself: tests/test_loop_oracle.py)."""
    assert chunk_steps(1) == chunk_steps(B) == 1000 < round(T_LONG / DT)
    push = [pf.StepDisturbance([0.0, 0.0, 0.0]) for _ in range(B)]
    push[2] = pf.StepDisturbance([0.0, 5e3, 0.0], t_start=1.5)  # N m: far beyond the limits
    res = pf.simulate_batch(
        plants, pf.fuzzy_ctc(puma, torque_limit=TIGHT), "paper", T_LONG, DT, q0=q0,
        noise=pf.MeasurementNoise(*NOISE_STD, seed=47), disturbance=push,
        controller_model="plant", divergence_limit=50.0, on_divergence="flag",
        **zoh_kw("zoh", 7), **QUIET,
    )  # fmt: skip
    assert res.n_steps == round(T_LONG / DT)
    assert res.diverged.tolist() == [False, False, True, False, False]
    assert 1.5 < res.divergence_time[2] < 2.0
    after = res.t >= res.divergence_time[2]
    np.testing.assert_array_equal(res.v[after, 2], 0.0)
    assert np.isnan(res.metrics["rms_error"][2]).all()
    assert np.isfinite(res.metrics["rms_error"][[0, 1, 3, 4]]).all()


def test_an_unknown_engine_is_refused(puma):
    with pytest.raises(
        ConfigurationError,
        match=r"engine must be one of \('auto', 'python', 'compiled'\); got 'numba'",
    ):
        pf.simulate(puma, pf.classical_ctc(puma), "paper", 0.01, DT, engine="numba", **QUIET)


def test_divergence_raises_the_same_error_with_one_worker_as_with_two(puma, plants):
    with pytest.raises(DivergenceError, match="simulation diverged at t=") as info:
        pf.simulate(
            plants[1], pf.classical_ctc(puma, Kp=UNSTABLE_KP), "paper", T_FINAL, DT, **QUIET
        )
    err = info.value
    assert 0 < err.result.n_samples < round(T_FINAL / DT)
    assert err.result.t[-1] < err.time  # the result stops before the bad step
    assert np.isfinite(err.result.q).all()
    # a batch: the first plant to go names itself, with two workers as with one
    Kp = np.full(B, 300.0)
    Kp[3] = UNSTABLE_KP
    msgs = set()
    for workers in (1, 2):
        with pytest.raises(DivergenceError, match="plant 3 diverged") as info:
            pf.simulate_batch(
                plants, pf.classical_ctc(puma), "paper", T_FINAL, DT, Kp=Kp, workers=workers,
                **QUIET,
            )  # fmt: skip
        err = info.value
        msgs.add((_rounded(str(err)), err.time, err.joint, err.result.n_steps))
    assert len(msgs) == 1, msgs
    # inside the first chunk: the other worker cannot stop earlier (it looks at chunk ends),
    # so the partial length does not depend on timing
    assert next(iter(msgs))[1] < 0.1


def test_divergence_flag_freezes_the_same_plants_with_one_worker_as_with_two(puma, plants, q0):
    Kp = np.full(B, 300.0)
    Kp[[1, 4]] = [UNSTABLE_KP, 3 * UNSTABLE_KP]
    runs = {
        workers: pf.simulate_batch(
            plants,
            pf.classical_ctc(puma),
            "paper",
            T_FINAL,
            DT,
            q0=q0,
            Kp=Kp,
            on_divergence="flag",
            workers=workers,
            **QUIET,
        )  # fmt: skip
        for workers in (1, 2)
    }
    got, ref = runs[2], runs[1]
    assert ref.diverged.tolist() == [False, True, False, False, True]
    np.testing.assert_array_equal(got.diverged, ref.diverged)
    np.testing.assert_array_equal(got.divergence_time, ref.divergence_time)
    assert_runs_equal(got, ref, tol=TOL)
    for name in METRIC_NAMES:  # NaN for the diverged plants, equal for the others
        assert np.isnan(got.metrics[name][[1, 4]]).all()
        np.testing.assert_allclose(
            got.metrics[name][[0, 2, 3]], ref.metrics[name][[0, 2, 3]], rtol=TOL
        )
    # frozen at the last good position, at rest, from the divergence on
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
def long_kw(q0):
    """The long run of the logging and stop tests: ZOH, noise, three chunks."""
    noise = pf.MeasurementNoise(*NOISE_STD, seed=5)
    return dict(q0=q0, noise=noise, workers=1, transient=0.5, **zoh_kw("zoh", 2), **QUIET)


@pytest.fixture(scope="module")
def full(puma, plants, q0):
    """The long run with every signal logged (the reference of the logging and stop tests)."""
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    return pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, **long_kw(q0))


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
def test_logging_variants(puma, plants, q0, full, log):
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    co = pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, **log, **long_kw(q0))
    every = log.get("log_every", 1)
    dtype = np.dtype(log.get("log_dtype", np.float64))
    signals = log.get("signals", SIGNALS) if every else ()
    assert tuple(co.signals) == tuple(signals)
    # metrics are full rate whatever is logged: those of the full log
    assert_metrics_equal(co, full, tol=TOL)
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
def test_a_stopped_run_keeps_the_steps_it_computed(puma, plants, q0, full, monkeypatch, how):
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    kw = long_kw(q0)  # transient 0.5 s: inside the part
    C = chunk_steps(B)
    _stopping(monkeypatch, 1, how)  # at the end of the first chunk
    with pytest.warns(RuntimeWarning, match=rf"interrupted at t={C * DT:g} s"):
        co = pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, on_interrupt="return", **kw)
    with pytest.raises(BatchInterrupted) as info:
        pf.simulate_batch(plants, ctrl, "paper", T_LONG, DT, **kw)
    assert_runs_equal(info.value.result, co, tol=0.0)
    assert_metrics_equal(info.value.result, co, tol=0.0)
    assert co.interrupted and co.n_steps == C and co.t.size == C + 1  # the chunk boundary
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


STACKED = "method='{}' asks for the stacked Pinocchio models"


def _not_compiled(case, puma):
    """(controller, run options, where it leaves compiled code) of a run with a Python stage.

    Where: ("law", "python callback") for a law the kernel calls in Python, or
    ("plant_dynamics", the reason) for models reached through Pinocchio's bindings.
    """
    ctc = pf.classical_ctc(puma)
    law = ("law", "python callback")
    if case == "user_controller":
        return DampedSliding(puma), {}, law
    if case == "user_scheduler":
        return ComputedTorqueController(puma, scheduler=ConstantGains(300.0, 35.0)), {}, law
    if case in ("serial", "openmp"):
        return ctc, dict(method=case), ("plant_dynamics", STACKED.format(case))
    if case == "tanh":
        tanh = pf.classical_ctc(pf.load_puma(friction_model="tanh"))
        return tanh, {}, ("controller_dynamics", "friction model 'tanh' (compiled step: 'sign')")
    raise AssertionError(case)


@pytest.mark.parametrize(
    "case",
    ["user_controller", "user_scheduler", "serial", "openmp", "tanh"],
)  # fmt: skip
def test_a_run_with_a_python_stage_says_which_and_why(puma, plants, case):
    ctrl, kw, (key, why) = _not_compiled(case, puma)
    res = pf.simulate_batch(plants, ctrl, "paper", 0.05, DT, **kw, **QUIET)
    assert why in res.meta[key], res.meta[key]
    assert res.n_steps == 50 and np.isfinite(res.q).all()


def test_the_deprecated_engine_keyword_warns_and_changes_nothing(puma):
    ctrl = pf.fuzzy_ctc(puma)
    plain = pf.simulate(puma, ctrl, "paper", 0.05, DT, **QUIET)
    for engine in ("python", "compiled"):
        with pytest.warns(DeprecationWarning, match=f"engine='{engine}' is deprecated since 0.2.0"):
            res = pf.simulate(puma, ctrl, "paper", 0.05, DT, engine=engine, **QUIET)
        np.testing.assert_array_equal(res.tau, plain.tau)


class NumpyCTC(ComputedTorqueController):
    """The CTC through its own numpy torque(): the kernel calls it back in Python."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d)


@pytest.mark.parametrize("base", ["fixed", "fuzzy"])
@pytest.mark.parametrize(
    "scales",
    [dict(kp_scale="rows"), dict(kv_scale=1.1), dict(kp_scale=[1.2, 0.9, 1.0], kv_scale="rows")],
    ids=["kp rows", "kv shared", "both"],
)
def test_gain_scales_run_compiled_as_the_numpy_law(puma, plants, base, scales):
    rows = np.linspace(0.8, 1.2, B)[:, None] * np.ones(3)
    kw = {k: rows if isinstance(v, str) else v for k, v in scales.items()}
    sched = pf.paper_scheduler() if base == "fuzzy" else None
    fast = ComputedTorqueController(puma, scheduler=sched) if sched else pf.classical_ctc(puma)
    slow = NumpyCTC(puma, scheduler=sched) if sched else NumpyCTC(puma, Kp=300.0, Kv=35.0)
    noise = pf.MeasurementNoise(std_q=1e-4, seed=3)
    a = pf.simulate_batch(plants, fast, "paper", 0.2, DT, noise=noise, workers=2, **kw, **QUIET)
    b = pf.simulate_batch(plants, slow, "paper", 0.2, DT, noise=noise, workers=2, **kw, **QUIET)
    assert a.meta["law"] == "compiled" and b.meta["law"] == "python callback"
    for name in ("q", "tau", "Kp", "Kv"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * np.abs(y).max(), err_msg=name)
    plain = pf.simulate_batch(plants, fast, "paper", 0.2, DT, noise=noise, workers=2, **QUIET)
    assert np.abs(plain.Kp - a.Kp).max() > 1.0 or np.abs(plain.Kv - a.Kv).max() > 0.1


def test_every_built_in_law_runs_compiled(puma, plants):
    for kind in KINDS:
        for B_ in (1, B):
            res = pf.simulate_batch(
                plants[:B_], make_controller(kind, puma, "tight"), "paper", 0.02, DT, **QUIET
            )
            assert res.meta["law"] == "compiled", (kind, B_)
            assert res.meta["plant_dynamics"] == "generated", (kind, B_)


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
    assert res.meta["law"] == "python callback"
    # every logged torque is the override's law at the logged state (the base evaluated there)
    for k in range(0, res.t.size, 17):
        args = (res.t[k], res.q[k], res.v[k], res.q_d[k], res.v_d[k], res.a_d[k])
        expected = law(free.evaluate(*args)[0])
        np.testing.assert_allclose(
            res.tau[k], expected, rtol=0, atol=1e-12 * (1 + np.abs(expected).max())
        )
    plain = pf.simulate(plants[2], base, "paper", T_FINAL, DT, **QUIET)
    assert plain.meta["law"] == "compiled"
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


def test_only_a_whole_float64_log_of_every_step_is_written_in_place():
    """The kernel writes a log in place only where its rows are the run's own (N + 1, B, n)
    float64 rows in C order; a worker's view of its rows, float32 or a decimated log go
    through the chunk buffer (their numbers: the oracle tests)."""
    from puma_fuzzy.sim.core import _direct_logs

    N, n = 10, 3
    log = np.zeros((N + 1, 4, n))
    every = np.arange(N + 1)
    assert _direct_logs({"q": log}, every, (N + 1, 4, n)) == {"q"}
    assert _direct_logs({"q": log[:, 1:2]}, every, (N + 1, 1, n)) == set()  # a worker's row
    assert _direct_logs({"q": log[:, :2]}, every, (N + 1, 2, n)) == set()
    assert _direct_logs({"q": log}, every, (N + 1, 2, n)) == set()
    assert _direct_logs({"q": log.astype(np.float32)}, every, (N + 1, 4, n)) == set()
    assert _direct_logs({"q": log[::2]}, every[::2], (N + 1, 4, n)) == set()
