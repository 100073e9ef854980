"""monte_carlo(chunk_size=) in this process: the same numbers as one batch, bit for bit.

The executors themselves (dask, a process pool) are in tests/test_distributed.py; here the
chunks run one after another, which is enough to check the split of every per-plant setting.
"""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.controllers import ComputedTorqueController, fuzzy_ctc
from puma_fuzzy.errors import ConfigurationError, DivergenceError, InputError
from puma_fuzzy.results.batch_result import BatchInterrupted
from puma_fuzzy.sim.disturbances import MeasurementNoise, StepDisturbance
from puma_fuzzy.studies import monte_carlo as mc_module
from puma_fuzzy.studies.monte_carlo import monte_carlo
from puma_fuzzy.studies.uncertainty import PlantUncertainty, TruncatedNormal, Uniform

T_FINAL, DT, TRANSIENT = 0.25, 1e-3, 0.2
N = 9
UNC = PlantUncertainty(
    mass_scale=Uniform(0.7, 1.3),
    friction_scale=TruncatedNormal(1.0, 0.3, 0.5, 1.5),
    payload_mass=Uniform(0.0, 2.0),
)


@pytest.fixture(scope="module")
def nominal():
    return pf.load_puma()


def _run(nominal, controller=None, **kw):
    return monte_carlo(
        nominal,
        fuzzy_ctc(nominal) if controller is None else controller,
        "paper",
        T_FINAL,
        DT,
        UNC,
        N,
        4,
        transient=TRANSIENT,
        progress=False,
        log_every=3,
        signals=("q", "tau"),
        **kw,
    )


def _assert_same(a, b, rows=slice(None)):
    for k, v in a.metrics.items():
        np.testing.assert_array_equal(b.metrics[k], v[rows], err_msg=k)
    for k, v in a.batch.signals.items():
        np.testing.assert_array_equal(b.batch.signals[k], v[:, rows], err_msg=k)
    tau_ext = a.batch.tau_ext[:, rows] if a.batch.tau_ext.ndim == 3 else a.batch.tau_ext
    np.testing.assert_array_equal(b.batch.tau_ext, tau_ext)


def _per_plant_settings(n):
    rng = np.random.default_rng(8)
    return dict(
        q0=rng.normal(0.0, 0.02, (n, 3)),
        v0=rng.normal(0.0, 0.05, (n, 3)),
        kv_scale=rng.uniform(0.8, 1.2, n),
        noise=MeasurementNoise(std_q=2e-4, std_v=2e-3, seed=5),
        disturbance=[StepDisturbance([float(i), 0.0, -1.0], t_start=0.1) for i in range(n)],
    )


@pytest.mark.parametrize("chunk_size", [pytest.param(1, marks=pytest.mark.slow), 4, 50])
def test_chunks_bitwise_equal_to_one_batch(nominal, chunk_size):
    settings = _per_plant_settings(N)
    ref = _run(nominal, workers=1, **settings)
    out = _run(nominal, chunk_size=chunk_size, **settings)
    _assert_same(ref, out)
    assert out.batch.meta["n_chunks"] == -(-N // chunk_size)
    assert out.batch.n_plants == N and out.batch.meta["n_plants"] == N
    for k, v in ref.table.as_dict().items():
        np.testing.assert_array_equal(out.table.as_dict()[k], v)


def test_per_row_controller_and_sensor_noise_split(nominal):
    rng = np.random.default_rng(9)
    ctrl = ComputedTorqueController(
        nominal, Kp=rng.uniform(200.0, 400.0, (N, 3)), Kv=rng.uniform(25.0, 45.0, (N, 3))
    )
    sensor = pf.Sensor(counts_per_rev=2**14, noise=MeasurementNoise(std_q=1e-4, seed=2))
    ref = _run(nominal, ctrl, workers=1, sensor=sensor)
    out = _run(nominal, ctrl, chunk_size=4, sensor=sensor)
    _assert_same(ref, out)


def test_errors_name_the_fix(nominal):
    with pytest.raises(ConfigurationError, match=r"workers=2 with chunks.*drop workers="):
        _run(nominal, chunk_size=3, workers=2)
    with pytest.raises(ConfigurationError, match=r"chunk_size must be >= 1; got 0"):
        _run(nominal, chunk_size=0)
    with pytest.raises(ConfigurationError, match=r"submit\(fn, \*args\).*builtins.str"):
        _run(nominal, executor="dask")
    with pytest.raises(InputError, match=r"disturbance has 2 entries but there are B=9"):
        _run(nominal, chunk_size=3, disturbance=[None, None])
    with pytest.raises(InputError, match=r"q0 has 2 rows but there are B=9"):
        _run(nominal, chunk_size=3, q0=np.zeros((2, 3)))


def test_divergence_names_the_global_plant(nominal):
    # plant 6 alone starts just inside the divergence limit, moving out: it leaves it at
    # its first step (a start beyond the limit is refused up front)
    q0, v0 = np.zeros((N, 3)), np.zeros((N, 3))
    q0[6] = v0[6] = 39.99
    kw = dict(q0=q0, v0=v0, on_divergence="raise", divergence_limit=40.0)
    with pytest.raises(DivergenceError, match=r"^plant 6 diverged"):
        _run(nominal, workers=1, **kw)
    with pytest.raises(DivergenceError, match=r"^plant 6 diverged") as info:
        _run(nominal, chunk_size=4, **kw)
    assert info.value.result.n_plants == 4  # the partial result of its chunk (plants 4-7)


def test_ctrl_c_between_chunks_keeps_the_finished_ones(nominal, monkeypatch):
    ref = _run(nominal, workers=1)
    real = mc_module._run_chunk
    calls = []

    def interrupted_in_third_chunk(*args):
        calls.append(args[7])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(mc_module, "_run_chunk", interrupted_in_third_chunk)
    with pytest.raises(BatchInterrupted) as info:
        _run(nominal, chunk_size=3)
    partial = info.value.partial
    assert partial.batch.meta["plants"] == list(range(6))
    assert partial.batch.interrupted and len(partial.table) == 6
    _assert_same(ref, partial, rows=slice(0, 6))
    calls.clear()
    with pytest.warns(RuntimeWarning, match="returning 6 of 9 plants"):
        returned = _run(nominal, chunk_size=3, on_interrupt="return")
    _assert_same(ref, returned, rows=slice(0, 6))
