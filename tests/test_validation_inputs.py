"""Joint values must be real numbers: complex or text input is refused, never coerced."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from puma_fuzzy._validation import finite_array, grid_samples, per_joint, positive_time, state_array
from puma_fuzzy.errors import ConfigurationError, InputError


@pytest.mark.parametrize(
    "check",
    [
        lambda x: state_array("q0", x, 3),
        lambda x: finite_array("q0", x),
        lambda x: per_joint("q0", x, 3),
        lambda x: grid_samples("q0", np.tile(x, (2, 1)), np.array([0.0, 0.1]), 3),
    ],
    ids=["state_array", "finite_array", "per_joint", "grid_samples"],
)
@pytest.mark.parametrize(
    "value",
    [np.array([0.1, 0.2 + 1e-3j, 0.3]), [0.1, 0.2, 1j], np.array([1 + 0j, 0j, 0j])],
    ids=["complex-array", "complex-list", "zero-imaginary"],
)
def test_complex_joint_values_are_refused_without_a_warning(check, value):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning would fail here
        with pytest.raises(
            InputError, match=r"(?s)q0 must be real .* got complex values.*np\.real"
        ):
            check(value)


def test_text_is_refused_and_real_input_still_passes(puma):
    with pytest.raises(InputError, match=r"q0 must be a numeric array .*'1\.5'"):
        state_array("q0", ["1.5", "0", "0"], 3)
    with pytest.raises(InputError, match="v must be real"):
        puma.forward_dynamics([0, 0, 0], [0, 1j, 0], [0, 0, 0])
    np.testing.assert_array_equal(state_array("q0", [1, 2, 3], 3), [1.0, 2.0, 3.0])
    assert state_array("q0", np.array([True, False, True]), 3).dtype == np.float64
    with pytest.raises(ConfigurationError, match="dt must be a real time in s; got complex"):
        positive_time("dt", 1e-3 + 0j)
    with pytest.raises(ConfigurationError, match="dt must be a real time in s; got complex"):
        positive_time("dt", np.complex128(1e-3))


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(magnitude=1.0, t_start=[2.0, -3.0, 1.0]),  # the torque given second, by position
        dict(magnitude=1.0, t_end=np.array([1.0, 2.0])),
        dict(magnitude=1.0, t_start="0.5"),
        dict(magnitude=1.0, t_start=True),
    ],
)
def test_step_disturbance_times_must_be_numbers(kwargs):
    from puma_fuzzy.errors import ConfigurationError
    from puma_fuzzy.sim.disturbances import StepDisturbance

    name = "t_start" if "t_start" in kwargs else "t_end"
    with pytest.raises(ConfigurationError, match=rf"{name} must be one real number \(s\)") as info:
        StepDisturbance(**kwargs)
    assert "StepDisturbance(magnitude, t_start, t_end)" in str(info.value)


@pytest.mark.parametrize("frequency", [[1.0, 2.0], np.array([1.0]), "2", True, 1j])
def test_sinusoid_frequency_must_be_one_number(frequency):
    from puma_fuzzy.sim.disturbances import SinusoidDisturbance

    with pytest.raises(ConfigurationError, match=r"frequency must be one real number \(Hz\)"):
        SinusoidDisturbance([1.0, 1.0, 1.0], frequency)
