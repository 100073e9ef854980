"""The compiled step with a sensor: what is left besides the loop's numbers.

The sensor's operations in the loop (encoder, velocity by the sensor or by difference, the
filter, the one-period delay, the noise before them, the state across chunk boundaries and
between workers) are checked against a reference loop in tests/test_loop_oracle.py, which
replaced the engine-to-engine comparisons that were here. What stays: where the compiled
step does not apply, and the noise blocks the compiled step draws.
"""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.stacked import StackedScheduler
from puma_fuzzy.sim.disturbances import NoiseStreams
from tests.test_compiled_step import DT, QUIET, B, ConstantGains

pytestmark = pytest.mark.usefixtures("native_lib")


@pytest.fixture(scope="module")
def plants(puma):
    """Five plants with their own masses."""
    return [puma.perturbed(mass_scale=s) for s in np.linspace(0.7, 1.3, B)]


def test_a_stacked_scheduler_with_a_user_part_runs_as_a_python_law(puma, plants):
    """No compiled description from one part: the controller's law runs as a Python callback."""
    stacked = StackedScheduler([pf.paper_scheduler(), ConstantGains(300.0, 35.0)], sizes=[3, 2])
    res = pf.simulate_batch(plants, pf.fuzzy_ctc(puma, scheduler=stacked), "paper", 0.02, DT,
                            **QUIET)  # fmt: skip
    assert res.meta["law"] == "python callback", res.meta["law"]


@pytest.mark.parametrize("sizes", [(5, 300, 1001, 3), (128, 1, 127, 256)])
def test_noise_blocks_are_the_draws_of_next(sizes):
    """NoiseStreams.take(m), the compiled step's blocks, gives m next() draws, in order."""
    noise = pf.MeasurementNoise([2e-5, 1e-4, 3e-5], 1e-3, seed=11)
    a = NoiseStreams([noise.for_plant(i) for i in range(4)], 3)
    b = NoiseStreams([noise.for_plant(i) for i in range(4)], 3)
    last = None  # the previous block, handed back as the driver does (reused when big enough)
    for m in sizes:
        dq, dv = a.take(m, out=last)
        draws = [b.next() for _ in range(m)]
        assert dq.flags.c_contiguous and dq.shape == (m, 4, 3)
        assert not np.shares_memory(dq, dv)
        np.testing.assert_array_equal(dq, np.stack([d[0] for d in draws]))
        np.testing.assert_array_equal(dv, np.stack([d[1] for d in draws]))
        if last is not None and last[0].shape[0] >= m:
            assert np.shares_memory(dq, last[0])  # no new memory for a block that fits
        last = (dq, dv)


def test_a_noise_block_never_lands_in_one_array_twice():
    """The driver's first 'block' is two placeholders; one array passed twice is not reused."""
    a = NoiseStreams([pf.MeasurementNoise(1e-3, 1e-3, seed=2)], 3)
    z = np.zeros((4, 1, 3))
    dq, dv = a.take(2, out=(z, z))
    assert not np.shares_memory(dq, dv) and not np.shares_memory(dq, z)
