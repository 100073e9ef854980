"""A worker that dies keeps the finished work: WorkersLost carries it, as Ctrl-C does.

A task kills its own worker process (SIGKILL, chosen by task index) on a forkserver
``ProcessPoolExecutor`` (broken for good afterwards: the lost tasks cannot be resubmitted)
and on a dask ``LocalCluster`` on 127.0.0.1 whose scheduler gives up at the first death
(``allowed-failures: 0``), where the lost task is resubmitted once.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy import Controller
from puma_fuzzy.studies.executors import WorkersLost, run_tasks
from puma_fuzzy.studies.uncertainty import PlantUncertainty, Uniform

pytestmark = pytest.mark.slow


def _square(i: int, kill: int, marker: str | None = None) -> int:
    """i * i; task ``kill`` SIGKILLs its worker (only once if ``marker`` names a new file)."""
    time.sleep(0.3 if i == kill else 0.02)
    if i == kill and (marker is None or not os.path.exists(marker)):
        if marker is not None:
            Path(marker).write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    return i * i


def _pool() -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("forkserver"))


def test_a_killed_process_pool_worker_keeps_the_finished_tasks():
    with _pool() as pool:
        with pytest.raises(WorkersLost, match="3 of 6 tasks lost.*BrokenProcessPool") as err:
            run_tasks(_square, [(i, 3) for i in range(6)], executor=pool, progress=False)
    assert err.value.done == {0: 0, 1: 1, 2: 4}
    assert err.value.lost == [3, 4, 5] and err.value.n_tasks == 6
    assert isinstance(err.value, pf.PumaFuzzyError) and not isinstance(err.value, KeyboardInterrupt)


class _KillingPD(Controller):
    """PD control that SIGKILLs its process at the ``kill_at``-th torque call in that process."""

    calls = 0

    def __init__(self, robot, kill_at: int):
        super().__init__(robot, name="killing PD")
        self.kill_at = kill_at

    def torque(self, t, q, v, q_d, v_d, a_d):
        type(self).calls += 1
        if type(self).calls == self.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        return 100.0 * (q_d - q) + 20.0 * (v_d - v)


def test_monte_carlo_on_a_pool_whose_worker_dies_keeps_the_finished_chunks(puma):
    steps = 51  # t_final / dt + 1 torque calls per chunk (Euler, continuous control)
    ctrl = _KillingPD(puma, kill_at=2 * steps + 10)  # inside the third chunk
    unc = PlantUncertainty(mass_scale=Uniform(0.9, 1.1))
    kw = dict(chunk_size=2, progress=False, transient=0.025)
    with _pool() as pool:
        with pytest.raises(WorkersLost, match="3 of 5 tasks lost") as err:
            pf.monte_carlo(puma, ctrl, "paper", 0.05, 1e-3, unc, 10, 3, executor=pool, **kw)
    partial = err.value.partial
    assert partial.batch.meta["plants"] == [0, 1, 2, 3]
    assert partial.batch.interrupted and partial.batch.n_plants == 4
    whole = pf.monte_carlo(
        puma, _KillingPD(puma, kill_at=-1), "paper", 0.05, 1e-3, unc, 10, 3, **kw
    )
    for name, values in partial.batch.metrics.items():
        np.testing.assert_array_equal(values, whole.batch.metrics[name][:4])


class _BreakingExecutor:
    """Runs tasks here; from the ``breaks_at``-th submission on, futures fail as if killed."""

    def __init__(self, breaks_at: int):
        self.submitted, self.breaks_at = 0, breaks_at

    def submit(self, fn, *args):
        self.submitted += 1
        fut: Future = Future()
        if self.submitted >= self.breaks_at:
            fut.set_exception(BrokenProcessPool("a worker died"))
        else:
            fut.set_result(fn(*args))
        return fut


def test_tune_whose_workers_die_keeps_the_finished_batches(puma):
    pytest.importorskip("optuna")
    from puma_fuzzy.studies.conditions import Conditions
    from puma_fuzzy.studies.families import FixedGains, Param

    family = FixedGains(Kv=Param(5.0, 80.0, log=True), Kp=Param(50.0, 2000.0, log=True))
    conditions = Conditions.make(puma, t_final=0.05, dt=1e-3)
    executor = _BreakingExecutor(breaks_at=3)  # batch 1 (2 chunks) runs, batch 2 breaks
    with pytest.raises(WorkersLost, match="tasks lost") as err:
        pf.tune(
            family,
            puma,
            conditions,
            n_trials=8,
            batch_size=4,
            seed=0,
            executor=executor,
            chunk_size=2,
            progress=False,
        )
    assert err.value.partial is not None and len(err.value.partial.trials) == 4


@pytest.fixture(scope="module")
def strict_dask_client():
    distributed = pytest.importorskip("distributed")
    cloudpickle = pytest.importorskip("cloudpickle")
    import dask

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_dask_resubmits_a_task_lost_with_its_worker(strict_dask_client, tmp_path):
    """Task 2 kills its worker once: it (and any task that shared the worker) runs again."""
    marker = str(tmp_path / "killed-once")
    tasks = [(i, 2, marker) for i in range(4)]
    assert run_tasks(_square, tasks, executor=strict_dask_client, progress=False) == [0, 1, 4, 9]
    assert Path(marker).exists()


def test_dask_reports_a_task_lost_twice_and_keeps_the_others(strict_dask_client):
    """Task 1 kills every worker it runs on; tasks that shared its worker may be lost too."""
    with pytest.raises(WorkersLost, match="of 4 tasks lost.*KilledWorker") as err:
        run_tasks(_square, [(i, 1) for i in range(4)], executor=strict_dask_client, progress=False)
    assert 1 in err.value.lost
    assert set(err.value.done) | set(err.value.lost) == {0, 1, 2, 3}
    assert all(err.value.done[i] == i * i for i in err.value.done)


class _KillInWorker(Controller):
    """PD control that SIGKILLs a forked batch worker holding ``rows`` rows at a given call."""

    def __init__(self, robot, rows: int, at_call: int):
        super().__init__(robot, name="PD killing one worker")
        self.kill_rows, self.at_call, self.calls = rows, at_call, 0
        self.parent = os.getpid()

    def torque(self, t, q, v, q_d, v_d, a_d):
        self.calls += 1
        if os.getpid() != self.parent and q.shape[0] == self.kill_rows:
            if self.calls == self.at_call:
                os.kill(os.getpid(), signal.SIGKILL)
        return 100.0 * (q_d - q) + 20.0 * (v_d - v)


def test_a_killed_forked_batch_worker_keeps_the_other_workers_rows(puma):
    """7 plants on 2 workers (4 + 3 rows): the 3-row worker dies; the 4 rows are kept."""
    plants = [puma.perturbed(mass_scale=s) for s in np.linspace(0.8, 1.2, 7)]
    ctrl = _KillInWorker(puma, rows=3, at_call=2500)
    kw = dict(workers=2, progress=False, transient=0.5)
    with pytest.raises(WorkersLost, match=r"batch worker 1 of 2 died .* plants 4..6 NaN") as err:
        pf.simulate_batch(plants, ctrl, "paper", 5.0, 1e-3, **kw)
    part = err.value.partial
    assert err.value.lost == [1] and part.interrupted
    assert part.meta["lost_plants"] == [4, 5, 6]
    assert 0 < part.n_steps <= 5000  # the other worker may have finished first
    assert np.isnan(part.metrics["iae"][4:]).all() and np.isnan(part.q[:, 4:]).all()
    ctrl = _KillInWorker(puma, rows=0, at_call=-1)
    whole = pf.simulate_batch(plants[:4], ctrl, "paper", 5.0, 1e-3, **dict(kw, workers=1))
    k = part.t.size
    np.testing.assert_array_equal(part.q[:, :4], whole.q[:k])
    for i in range(4):  # the kept rows: metrics of their own logs, as for Ctrl-C
        again = pf.compute_metrics(part.plant(i), band=part.band, transient=part.transient)
        np.testing.assert_allclose(part.metrics["iae"][i], again.iae, rtol=1e-12)


def test_compare_on_an_executor_whose_workers_die_keeps_the_finished_runs():
    import dataclasses

    from puma_fuzzy.sim.scenarios import get_scenario

    sc = dataclasses.replace(get_scenario("paper"), t_final=0.05, transient=0.02)
    executor = _BreakingExecutor(breaks_at=2)  # the first run finishes, the others are lost
    with pytest.raises(WorkersLost, match="2 of 3 tasks lost") as err:
        pf.compare([sc], ["ctc", "fuzzy", "pd_g"], equal_peak=False, executor=executor)
    part = err.value.partial
    assert [r.controller for r in part.rows] == ["ctc"]
    assert part.partial and part.missing == (("paper", "fuzzy"), ("paper", "pd_g"))
    assert err.value.planned == 3
