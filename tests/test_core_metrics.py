"""The core's streaming metrics against compute_metrics of single runs, and two refusals.

(The parity matrix that was here, a batch against ``simulate`` plant by plant over every
option of the core, is now a comparison with a reference loop: tests/test_loop_oracle.py.)
"""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.errors import InputError
from puma_fuzzy.results.batch_result import METRIC_NAMES
from puma_fuzzy.results.metrics import compute_metrics
from puma_fuzzy.sim.disturbances import MeasurementNoise

B = 3  # plants
DT = 1e-3  # s
T_FINAL = 0.2  # s
NOISE_STD = (2e-4, 2e-3)  # rad, rad/s
QUIET = dict(progress=False)


@pytest.fixture(scope="module")
def plants(puma):
    return [
        puma.perturbed(mass_scale=[1.0, 0.8, 1.3], friction_scale=0.5),
        puma.perturbed(mass_scale=[1.2, 1.25, 0.7], friction_scale=1.5),
        puma.perturbed(mass_scale=[0.9, 1.1, 1.4], payload_mass=1.5),
    ]


@pytest.fixture(scope="module")
def q0():
    return np.deg2rad([[2.0, -3.0, 4.0], [-4.0, 2.0, -1.0], [1.0, 5.0, -3.0]])  # rad


def noises():
    return [MeasurementNoise(*NOISE_STD, seed=100 + i) for i in range(B)]


def test_noise_sequence_must_have_b_entries(puma, plants):
    with pytest.raises(InputError, match=r"sequence of B=3 of them"):
        pf.simulate_batch(
            plants, pf.classical_ctc(puma), "paper", T_FINAL, DT, noise=noises()[:2], **QUIET
        )


# ---------------------------------------------------------------------------- metrics
def test_metrics_of_a_short_batch_equal_compute_metrics(puma, plants, q0):
    """t_final = 0.5 s (shorter than the default 1 s transient): the window adapts (half the
    run), and the streaming metrics equal compute_metrics of each single run."""
    ctrl = pf.fuzzy_ctc(puma)
    band = np.deg2rad([0.5, 1.0, 1.0])  # rad: wide enough for finite settling times
    res = pf.simulate_batch(
        plants, ctrl, "paper", 0.5, DT, q0=q0, band=band, workers=2, log_every=0, **QUIET
    )
    assert res.transient == pytest.approx(0.25)
    finite = 0
    for i, p in enumerate(plants):
        single = pf.simulate(p, ctrl, "paper", 0.5, DT, q0=q0[i], **QUIET)
        ref = compute_metrics(single, band=band)
        assert ref.transient == pytest.approx(0.25)
        got = res.plant_metrics(i)
        for name in METRIC_NAMES:
            a, b = getattr(got, name), getattr(ref, name)
            assert np.isfinite(b).all() or name == "settling_time", name
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=f"plant {i} {name}")
        finite += int(np.isfinite(ref.settling_time).sum())
    assert finite > 0


@pytest.mark.parametrize("k", [0, 1])
def test_compute_metrics_of_fewer_than_two_samples_is_an_input_error(puma, k):
    run = pf.simulate(puma, pf.classical_ctc(puma), "paper", 0.01, DT, **QUIET)
    with pytest.raises(InputError, match=rf"at least 2 samples; this result has {k}"):
        compute_metrics(run.head(k))
    assert isinstance(InputError("x"), ValueError)
