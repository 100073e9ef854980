"""tune and compare on executors: a process pool and a dask LocalCluster on 127.0.0.1.

The oracle is the same call without an executor: every trial's value and parameters, and
every comparison metric, must be the same bit for bit. The tasks travel by standard pickle
(the process pool) and by dask's serialisation.
"""

from __future__ import annotations

import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.stacked import StackedScheduler
from puma_fuzzy.studies.compare import compare

distributed = pytest.importorskip("distributed")
pytest.importorskip("optuna")
pytestmark = pytest.mark.slow

ROBOT = pf.load_puma()


def _conditions():
    sensor = pf.Sensor(counts_per_rev=2**14, velocity="difference", velocity_cutoff=200.0,
                       noise=pf.MeasurementNoise(std_q=1e-4, seed=3), delay=1)  # fmt: skip
    return pf.Conditions.make(
        ROBOT, uncertainty=pf.PlantUncertainty(mass_scale=pf.Uniform(0.8, 1.2)), n_plants=2,
        seed=4, t_final=0.25, dt=1e-3, control="zoh", control_dt=2e-3, sensor=sensor,
    )  # fmt: skip


def _tune(**kw):
    cost = pf.Cost({"ise": 1.0, "variation_rate": 1e-4, "noise_torque": 1.0})
    return pf.tune(pf.FuzzyFamily(), ROBOT, _conditions(), cost, n_trials=8, batch_size=8,
                   sampler="random", seed=5, controller_options={"torque_limit": "urdf"},
                   **kw)  # fmt: skip


def _same(a, b):
    assert [t["value"] for t in a.trials] == [t["value"] for t in b.trials]
    for ta, tb in zip(a.trials, b.trials, strict=True):
        assert ta["terms"] == tb["terms"]
        for k in ta["params"]:
            np.testing.assert_array_equal(ta["params"][k], tb["params"][k])


@pytest.fixture(scope="module")
def here():
    return _tune()


def test_tune_on_a_process_pool_is_bitwise_the_same(here):
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(2, mp_context=ctx) as ex:
        _same(here, _tune(executor=ex, chunk_size=3))


def test_tune_and_compare_on_a_local_cluster_are_bitwise_the_same(here):
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)  # fmt: skip
    with cluster, distributed.Client(cluster) as client:
        _same(here, _tune(executor=client, chunk_size=5))
        sc = pf.get_scenario("paper")
        from dataclasses import replace

        sc = replace(sc, t_final=0.5, transient=0.25)
        a = compare([sc], ["ctc", "fuzzy"], model=ROBOT, equal_peak=False, quiet=True)
        b = compare([sc], ["ctc", "fuzzy"], model=ROBOT, equal_peak=False, quiet=True,
                    executor=client)  # fmt: skip
    for key, res in a.results.items():
        np.testing.assert_array_equal(res.q, b.results[key].q)
        np.testing.assert_array_equal(res.tau, b.results[key].tau)
    assert [r.metrics.as_dict() == s.metrics.as_dict() for r, s in zip(a.rows, b.rows, strict=True)]


def test_the_tuning_objects_pickle():
    ramp = pf.RampScheduler(3, Kp_min=np.array([[100.0] * 3, [200.0] * 3]))
    objects = [
        pf.FuzzyFamily(), pf.RampFamily(), pf.FixedGains(Kp=300.0), pf.Cost({"ise": 1.0}),
        _conditions(), ramp, StackedScheduler([ramp, pf.paper_scheduler(3)], [2, 1]),
        pf.StackedController([pf.classical_ctc(ROBOT), pf.fuzzy_ctc(ROBOT)], [1, 1]),
    ]  # fmt: skip
    for obj in objects:
        back = pickle.loads(pickle.dumps(obj))
        assert type(back) is type(obj)
        if hasattr(obj, "gains"):
            e = np.deg2rad([[1.0, -2.0, 3.0]] * (obj.n_rows or 1))
            for x, y in zip(obj.gains(e, -e), back.gains(e, -e), strict=True):
                np.testing.assert_array_equal(x, y)
