"""The compiled step with a sensor against the Python loop: the same run with both engines.

The sensor's per-update operations (encoder quantisation, velocity by the sensor or by
backward difference, the exact first-order filter, the one-period delay of the saturated
torque, the noise before them) run in the chunk kernel through the Python loop's own numba
kernel (``measurement._measure``); the sensor state crosses the chunk boundaries in arrays
the Python side keeps. The grid: control mode (continuous / ZOH) x velocity source x filter x
delay x noise, for one plant (``simulate``) and five distinct plants (``simulate_batch``),
on N = 1100 steps (two chunks: the state crosses a boundary). Workers 1 and 2 for one case,
RK4 with an encoder, and a guard that the sensor is not ignored.

Tolerance: 1e-12 of each signal's scale, as in tests/test_compiled_step.py.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.scheduler import G1_DEFAULT
from puma_fuzzy.control.stacked import StackedScheduler
from puma_fuzzy.sim.disturbances import NoiseStreams
from tests.test_compiled_step import (
    DT,
    NOISE_STD,
    QUIET,
    TIGHT,
    TOL,
    B,
    ConstantGains,
    assert_runs_equal,
)

pytestmark = pytest.mark.usefixtures("native_lib")

T_RUN = 1.1  # s: N = 1100 steps, chunks of 1000 and 100 (B <= 200)
HOLD = 4  # control period of the ZOH runs, in steps
COUNTS = 2**12  # encoder counts per revolution: coarse, so the quantisation shows


@pytest.fixture(scope="module")
def plants(puma):
    """Five plants with their own masses, inertias, friction and payload."""
    rng = np.random.default_rng(2026)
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
def start():
    rng = np.random.default_rng(81)
    return rng.uniform(-0.05, 0.05, (B, 3)), rng.uniform(-0.2, 0.2, (B, 3))  # rad, rad/s


def make_sensor(velocity, cutoff, delay, noisy):
    std_v = 0.0 if velocity == "difference" else NOISE_STD[1]
    noise = pf.MeasurementNoise(NOISE_STD[0], std_v, seed=5) if noisy else None
    return pf.Sensor(
        counts_per_rev=COUNTS,
        velocity=velocity,
        velocity_cutoff=80.0 if cutoff else None,  # Hz
        noise=noise,
        delay=int(delay),
    )


def control_kw(control):
    return dict(control="zoh", control_dt=HOLD * DT) if control == "zoh" else {}


def both(run, **kw):
    """(compiled, python) results of run(engine=...)."""
    got = run(engine="compiled", **kw)
    ref = run(engine="python", **kw)
    assert got.meta["engine"] == "compiled", got.meta["engine"]
    assert ref.meta["engine"].startswith("python ("), ref.meta["engine"]
    return got, ref


GRID = list(
    itertools.product(
        ("continuous", "zoh"), ("sensor", "difference"), (False, True), (False, True),
        (False, True),
    )
)  # fmt: skip


@pytest.mark.parametrize(("control", "velocity", "cutoff", "delay", "noisy"), GRID)
def test_one_plant_equals_the_python_loop(puma, plants, start, control, velocity, cutoff,
                                          delay, noisy):  # fmt: skip
    sensor = make_sensor(velocity, cutoff, delay, noisy)
    ctrl = pf.fuzzy_ctc(puma, torque_limit=TIGHT)
    q0, v0 = start

    def run(engine):
        return pf.simulate(
            plants[1], ctrl, "paper", T_RUN, DT, q0=q0[1], v0=v0[1], sensor=sensor,
            engine=engine, **control_kw(control), **QUIET,
        )  # fmt: skip

    got, ref = both(run)
    assert len(got.t) > 1001
    assert_runs_equal(got, ref, tol=TOL, what=str(sensor))


@pytest.mark.parametrize(("control", "velocity", "cutoff", "delay", "noisy"), GRID)
def test_a_batch_of_distinct_plants_equals_the_python_loop(puma, plants, start, control,
                                                           velocity, cutoff, delay,
                                                           noisy):  # fmt: skip
    sensor = make_sensor(velocity, cutoff, delay, noisy)
    ctrl = pf.classical_ctc(puma, torque_limit=TIGHT)
    q0, v0 = start

    def run(engine):
        return pf.simulate_batch(
            plants, ctrl, "paper", T_RUN, DT, q0=q0, v0=v0, sensor=sensor, engine=engine,
            **control_kw(control), **QUIET,
        )  # fmt: skip

    got, ref = both(run)
    assert_runs_equal(got, ref, tol=TOL, what=str(sensor))
    for name, x in ref.metrics.items():
        np.testing.assert_allclose(got.metrics[name], x, rtol=1e-9, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("workers", [1, 2])
def test_workers_split_the_sensor_state_by_rows(puma, plants, start, workers):
    sensor = make_sensor("difference", True, True, True)
    q0, v0 = start

    def run(engine):
        return pf.simulate_batch(
            plants, pf.fuzzy_ctc(puma, torque_limit=TIGHT), "paper", T_RUN, DT, q0=q0, v0=v0,
            sensor=sensor, engine=engine, workers=workers, **control_kw("zoh"), **QUIET,
        )  # fmt: skip

    got, ref = both(run)
    assert_runs_equal(got, ref, tol=TOL)


@pytest.mark.parametrize("control", ["continuous", "zoh"])
def test_rk4_with_an_encoder_equals_the_python_loop(puma, plants, start, control):
    """RK4: continuous control quantises the stages' positions; ZOH may also delay."""
    delay = int(control == "zoh")
    sensor = pf.Sensor(counts_per_rev=COUNTS, noise=pf.MeasurementNoise(*NOISE_STD, seed=3),
                       delay=delay)  # fmt: skip
    q0, v0 = start

    def run(engine):
        return pf.simulate_batch(
            plants[:2], pf.pd_gravity(puma, torque_limit=TIGHT), "paper", T_RUN, DT,
            q0=q0[:2], v0=v0[:2], sensor=sensor, integrator="rk4", engine=engine,
            **control_kw(control), **QUIET,
        )  # fmt: skip

    got, ref = both(run)
    assert_runs_equal(got, ref, tol=TOL)


def test_the_sensor_is_not_ignored(puma, plants, start):
    """Each part of the sensor changes the compiled run by far more than the tolerance."""
    q0, v0 = start
    ctrl = pf.fuzzy_ctc(puma)

    def run(sensor):
        res = pf.simulate_batch(
            plants[:2], ctrl, "paper", 0.3, DT, q0=q0[:2], v0=v0[:2], sensor=sensor,
            engine="compiled", **control_kw("zoh"), **QUIET,
        )  # fmt: skip
        assert res.meta["engine"] == "compiled"
        return res

    plain = run(None)
    scale = 1.0 + np.abs(plain.tau).max()
    for sensor in (
        pf.Sensor(counts_per_rev=COUNTS),
        pf.Sensor(velocity="difference"),
        pf.Sensor(velocity_cutoff=30.0),
        pf.Sensor(delay=1),
    ):
        got = run(sensor)
        assert np.abs(got.tau - plain.tau).max() > 1e3 * TOL * scale, sensor
    delayed = run(pf.Sensor(delay=1))
    # the applied torque is the previous update's: logged gains follow it
    assert np.isfinite(delayed.Kp).all()


# ------------------------------------------------- stacked and per-row schedulers (the tuner)
def family_params(family, rows, seed=2):
    """(rows, 3) parameters of each candidate, drawn from the family's space (peaks in runs)."""
    rng = np.random.default_rng(seed)
    params = {}
    for name, p in family.space.items():
        lo, hi = (np.log(p.low), np.log(p.high)) if p.log else (p.low, p.high)
        x = rng.uniform(lo, hi, (rows, 1))
        x = np.exp(x) if p.log else x
        if p.step:
            x = p.low + np.round((x - p.low) / p.step) * p.step
        params[name] = np.repeat(x, 3, axis=1)
    if "peak" in params:  # three runs of equal peaks: a stacked scheduler of three blocks
        params["peak"][:2], params["peak"][2:4], params["peak"][4:] = 0.3, 0.6, 0.4
    return params


@pytest.mark.parametrize("family", [pf.FuzzyFamily(), pf.RampFamily()], ids=["fuzzy", "ramp"])
@pytest.mark.parametrize("sensed", [False, True], ids=["ideal", "sensor"])
def test_the_tuner_families_run_compiled_as_the_python_loop(puma, plants, start, family,
                                                            sensed):  # fmt: skip
    ctrl = family.build(puma, family_params(family, B), torque_limit=TIGHT)
    sensor = make_sensor("difference", True, True, True) if sensed else None
    q0, v0 = start

    def run(engine, workers=1):
        return pf.simulate_batch(
            plants, ctrl, "paper", T_RUN, DT, q0=q0, v0=v0, sensor=sensor, engine=engine,
            workers=workers, **control_kw("zoh"), **QUIET,
        )  # fmt: skip

    got, ref = both(run)
    assert_runs_equal(got, ref, tol=TOL, what=family.name)
    split = run("compiled", workers=2)  # the blocks cut at the workers' rows
    assert split.meta["engine"] == "compiled"
    assert_runs_equal(split, ref, tol=TOL, what=family.name)


@pytest.mark.parametrize("control", ["continuous", "zoh"])
def test_per_row_and_stacked_schedulers_equal_the_python_loop(puma, plants, start, control):
    """A per-row fuzzy scheduler, a shared one and a shared ramp stacked, without a sensor."""
    G1 = np.full((2, 3), G1_DEFAULT) * np.array([[0.8], [1.3]])  # 1/rad
    per_row = pf.paper_scheduler(G1=G1)
    stacked = StackedScheduler(
        [per_row, pf.paper_scheduler(), pf.RampScheduler(3, Kp_max=900.0)], sizes=[2, 2, 1]
    )
    q0, v0 = start
    for sched, rows in ((per_row, 2), (stacked, B)):
        ctrl = pf.fuzzy_ctc(puma, scheduler=sched)

        def run(engine, ctrl=ctrl, rows=rows):
            return pf.simulate_batch(
                plants[:rows], ctrl, "paper", 0.3, DT, q0=q0[:rows], v0=v0[:rows],
                engine=engine, **control_kw(control), **QUIET,
            )  # fmt: skip

        got, ref = both(run)
        assert_runs_equal(got, ref, tol=TOL, what=repr(sched))


def test_a_stacked_scheduler_with_a_user_part_keeps_the_python_loop(puma, plants):
    """No compiled description from one part: the whole run stays in the Python loop."""
    stacked = StackedScheduler([pf.paper_scheduler(), ConstantGains(300.0, 35.0)], sizes=[3, 2])
    res = pf.simulate_batch(plants, pf.fuzzy_ctc(puma, scheduler=stacked), "paper", 0.02, DT,
                            **QUIET)  # fmt: skip
    assert res.meta["engine"].startswith("python ("), res.meta["engine"]


@pytest.mark.parametrize("sizes", [(5, 300, 1001, 3), (128, 1, 127, 256)])
def test_noise_blocks_are_the_draws_of_next(sizes):
    """NoiseStreams.take(m), the compiled step's blocks, gives m next() draws, in order."""
    noise = pf.MeasurementNoise([2e-5, 1e-4, 3e-5], 1e-3, seed=11)
    a = NoiseStreams([noise.for_plant(i) for i in range(4)], 3)
    b = NoiseStreams([noise.for_plant(i) for i in range(4)], 3)
    for m in sizes:
        dq, dv = a.take(m)
        draws = [b.next() for _ in range(m)]
        assert dq.flags.c_contiguous and dq.shape == (m, 4, 3)
        np.testing.assert_array_equal(dq, np.stack([d[0] for d in draws]))
        np.testing.assert_array_equal(dv, np.stack([d[1] for d in draws]))
