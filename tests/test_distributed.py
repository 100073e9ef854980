"""monte_carlo on executors: dask.distributed (a LocalCluster on 127.0.0.1) and a process pool.

The oracle is the same study run as one batch in this process, without an executor: every
metric and every logged sample must be the same bit for bit, whatever the executor, the
chunk size, the completion order, or a worker killed in the middle of the run.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.controllers import ComputedTorqueController, fuzzy_ctc
from puma_fuzzy.results.batch_result import BatchInterrupted
from puma_fuzzy.sim.disturbances import MeasurementNoise
from puma_fuzzy.studies.monte_carlo import monte_carlo
from puma_fuzzy.studies.uncertainty import LogNormal, PlantUncertainty, TruncatedNormal, Uniform

distributed = pytest.importorskip("distributed")
cloudpickle = pytest.importorskip("cloudpickle")

pytestmark = pytest.mark.slow

T_FINAL, DT, TRANSIENT = 0.5, 1e-3, 0.25
N_PLANTS = 23
UNC = PlantUncertainty(
    mass_scale=Uniform(0.7, 1.3),
    inertia_scale=(LogNormal(1.0, 0.2), Uniform(0.8, 1.2), Uniform(0.9, 1.1)),
    friction_scale=TruncatedNormal(1.0, 0.3, 0.5, 1.5),
    payload_mass=Uniform(0.0, 2.0),
)


@pytest.fixture(scope="module")
def client():
    # the helpers below run on the workers (client.run): send them by value
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def nominal():
    return pf.load_puma()


class _SlowCTC(ComputedTorqueController):
    """The fuzzy CTC with a torque() that first sleeps 0.5 ms (a Python law): a chunk of the
    killed-worker test lasts about a second, long enough to be killed in the middle of it."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        time.sleep(5e-4)
        return super().torque(t, q, v, q_d, v_d, a_d)


def _study(nominal, n=N_PLANTS, t_final=T_FINAL, controller=None, **kw):
    rng = np.random.default_rng(21)
    return monte_carlo(
        nominal,
        fuzzy_ctc(nominal) if controller is None else controller,
        "paper",
        t_final,
        DT,
        UNC,
        n,
        7,
        transient=TRANSIENT,
        progress=False,
        log_every=5,
        signals=("q", "v", "tau"),
        noise=MeasurementNoise(std_q=1e-4, std_v=1e-3, seed=3),
        q0=rng.normal(0.0, 0.01, (n, 3)),  # per-plant settings are split with the plants
        kp_scale=rng.uniform(0.8, 1.2, n),
        **kw,
    )


def _assert_same(a, b, rows=None):
    rows = slice(None) if rows is None else rows
    for k, v in a.metrics.items():
        np.testing.assert_array_equal(b.metrics[k], v[rows], err_msg=k)
    assert set(a.batch.signals) == set(b.batch.signals)
    for k, v in a.batch.signals.items():
        np.testing.assert_array_equal(b.batch.signals[k], v[:, rows], err_msg=k)
    np.testing.assert_array_equal(b.batch.diverged, a.batch.diverged[rows])
    np.testing.assert_array_equal(b.batch.t, a.batch.t)
    for k, v in a.table.as_dict().items():
        np.testing.assert_array_equal(b.table.as_dict()[k], v[rows], err_msg=k)


@pytest.fixture(scope="module")
def reference(nominal):
    return _study(nominal, workers=1)


@pytest.mark.parametrize("chunk_size", [7, 20])
def test_dask_chunks_bitwise_equal_to_one_batch(client, nominal, reference, chunk_size):
    mc = _study(nominal, executor=client, chunk_size=chunk_size)
    _assert_same(reference, mc)
    assert mc.batch.meta["n_chunks"] == -(-N_PLANTS // chunk_size)
    assert mc.batch.meta["executor"] == "Client"


def test_dask_client_executor_and_lone_plant_chunks(client, nominal, reference):
    # chunk_size=11 leaves a chunk of one plant (the 23rd), which runs with a neighbour
    mc = _study(nominal, executor=client.get_executor(), chunk_size=11)
    _assert_same(reference, mc)


def test_process_pool_bitwise_equal(nominal, reference):
    # forkserver: this process holds dask's threads, and fork would copy their locks
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        mc = _study(nominal, executor=pool, chunk_size=6)
    _assert_same(reference, mc)


def _worker_pids(client):
    return client.run(os.getpid)


def _live_worker_pids(client, n, timeout=60.0):
    """The pids of n workers that answer (a killed one may still be listed for a while)."""
    deadline = time.monotonic() + timeout
    while True:
        pids = client.run(os.getpid, on_error="ignore")
        if len(pids) >= n or time.monotonic() > deadline:
            return pids
        time.sleep(0.2)


def test_killed_worker_run_completes_bitwise(client, nominal):
    """SIGKILL one worker while it runs a chunk: dask reruns it elsewhere, same numbers.

    The chunks run a slow Python law (about a second each): with the compiled law a chunk took
    milliseconds, and the run could end before the killer saw a busy worker.
    """
    n, t_final = 16, 1.5
    slow = _SlowCTC(nominal, scheduler=pf.paper_scheduler())
    ref = _study(nominal, n=n, t_final=t_final, controller=slow, workers=1)
    client.wait_for_workers(2)
    before = _worker_pids(client)
    killed = {}

    def kill_a_busy_worker():
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not killed:
            busy = [a for a, keys in client.processing().items() if keys]
            if busy and sum(len(k) for k in client.processing().values()) >= 2:
                time.sleep(0.3)  # let it get into the chunk
                killed["address"] = busy[0]
                killed["pid"] = before[busy[0]]
                os.kill(before[busy[0]], signal.SIGKILL)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    mc = _study(nominal, n=n, t_final=t_final, controller=slow, executor=client, chunk_size=2)
    killer.join(5.0)
    assert killed, "no worker was busy: the run finished before the kill"
    _assert_same(ref, mc)
    client.wait_for_workers(2, timeout=60)
    assert killed["pid"] not in _live_worker_pids(client, 2).values()  # it really died


def _install_fork_counter():
    sys._puma_fuzzy_forks = []  # type: ignore[attr-defined]
    os.register_at_fork(before=lambda: sys._puma_fuzzy_forks.append(os.getpid()))  # type: ignore[attr-defined]
    return os.getpid()


def _forks():
    return len(getattr(sys, "_puma_fuzzy_forks", []))


def _daemonic():
    return multiprocessing.current_process().daemon


def test_big_chunk_inside_a_worker_does_not_fork(client, nominal):
    # a chunk of 64 plants or more may fork batch workers in a normal process (workers=None,
    # when the cost model expects more than 1 s of work); a task runs it in its own process
    client.wait_for_workers(2, timeout=60)
    client.run(_install_fork_counter)
    n, t_final = 64, 0.3
    mc = _study(nominal, n=n, t_final=t_final, executor=client, chunk_size=64)
    ref = _study(nominal, n=n, t_final=t_final, workers=1)
    _assert_same(ref, mc)
    assert mc.batch.meta["workers"] == 1
    assert all(v == 0 for v in client.run(_forks).values())
    assert mc.batch.meta["n_plants"] == 64


def test_ctrl_c_keeps_finished_chunks_in_plant_order(client, nominal, reference, monkeypatch):
    real = distributed.as_completed

    def interrupted_after_one(futures, *args, **kwargs):
        it = iter(real(futures, *args, **kwargs))
        yield next(it)
        raise KeyboardInterrupt

    monkeypatch.setattr(distributed, "as_completed", interrupted_after_one)
    with pytest.raises(BatchInterrupted) as info:
        _study(nominal, executor=client, chunk_size=5)
    partial = info.value.partial
    plants = partial.batch.meta["plants"]
    assert len(plants) == 5 and plants == list(range(plants[0], plants[0] + 5))
    assert plants[0] % 5 == 0
    assert partial.batch.interrupted and info.value.result is partial.batch
    _assert_same(reference, partial, rows=np.asarray(plants))
    with pytest.warns(RuntimeWarning, match="returning 5 of 23 plants"):
        returned = _study(nominal, executor=client, chunk_size=5, on_interrupt="return")
    _assert_same(reference, returned, rows=np.asarray(returned.batch.meta["plants"]))


def test_workers_setting_refused_with_chunks(client, nominal):
    with pytest.raises(pf.errors.ConfigurationError, match=r"workers=2 with chunks"):
        _study(nominal, executor=client, chunk_size=5, workers=2)
