import numpy as np
import pytest

from puma_fuzzy.errors import ConfigurationError, InputError
from puma_fuzzy.sim.trajectory import (
    CallableTrajectory,
    PaperTrajectory,
    QuinticTrajectory,
    as_trajectory,
    sample_trajectory,
)


def _fd_check(traj, t, h=1e-5, tol=1e-6):
    """Analytic derivatives against central finite differences of the trajectory itself."""
    q_p, v_p, _ = traj(t + h)
    q_m, v_m, _ = traj(t - h)
    _, v, a = traj(t)
    np.testing.assert_allclose((q_p - q_m) / (2 * h), v, atol=tol)
    np.testing.assert_allclose((v_p - v_m) / (2 * h), a, atol=tol)


def test_paper_initial_value_in_degrees():
    q, v, a = PaperTrajectory()(0.0)
    np.testing.assert_allclose(np.rad2deg(q), [3.0, 6.0, 9.0], rtol=1e-14)
    # v_d(0) = [6*3, 4*2, 5*1] deg/s from differentiating the paper's formulas by hand
    np.testing.assert_allclose(np.rad2deg(v), [18.0, 8.0, 5.0], rtol=1e-14)
    np.testing.assert_allclose(np.rad2deg(a), [0.0, -4.0, -20.0], atol=1e-12)


def test_paper_formula_at_arbitrary_time():
    t = 1.234
    q, _, _ = PaperTrajectory(units="rad")(t)
    expected = [
        3 + 6 * (np.sin(t) + np.sin(2 * t)),
        2 + 4 * (np.cos(t) + np.sin(2 * t)),
        4 + 5 * (np.sin(t) + np.cos(2 * t)),
    ]
    np.testing.assert_allclose(q, expected, rtol=1e-14)
    qdeg, _, _ = PaperTrajectory(units="deg")(t)
    np.testing.assert_allclose(qdeg, np.deg2rad(expected), rtol=1e-14)


@pytest.mark.parametrize("units", ["deg", "rad"])
def test_paper_samples_equal_numpys_evaluation_of_the_formulas(units):
    """The compiled pass (one sincos per sample, the double angle by identities) against
    numpy's ufuncs on the paper's formulas and their derivatives, on a 10 s grid and random
    times: within 4 ulp of the terms' scale (the identities' rounding)."""
    t = np.concatenate(
        [np.linspace(0.0, 10.0, 10001), np.random.default_rng(5).uniform(-1e4, 1e4, 50_000)]
    )
    k = np.pi / 180.0 if units == "deg" else 1.0
    s1, c1, s2, c2 = np.sin(t), np.cos(t), np.sin(2.0 * t), np.cos(2.0 * t)
    expected = (
        [3.0 + 6.0 * (s1 + s2), 2.0 + 4.0 * (c1 + s2), 4.0 + 5.0 * (s1 + c2)],
        [6.0 * (c1 + 2.0 * c2), 4.0 * (-s1 + 2.0 * c2), 5.0 * (c1 - 2.0 * s2)],
        [6.0 * (-s1 - 4.0 * s2), 4.0 * (-c1 - 4.0 * s2), 5.0 * (-s1 - 4.0 * c2)],
    )
    for got, columns, scale in zip(PaperTrajectory(units=units)(t), expected, (12, 24, 96),
                                   strict=True):  # fmt: skip
        want = k * np.stack(columns, -1)
        np.testing.assert_allclose(got, want, rtol=0, atol=4 * np.finfo(float).eps * scale * k)
        assert not np.array_equal(got, want)  # the identities, not numpy's sin(2 t)


@pytest.mark.parametrize("t", [0.1, 0.7, 2.5, 5.9])
def test_paper_derivatives_match_finite_differences(t):
    _fd_check(PaperTrajectory(units="rad"), t)


def test_vector_time_gives_rows():
    traj = PaperTrajectory()
    ts = np.linspace(0, 3, 7)
    q, v, a = traj(ts)
    assert q.shape == v.shape == a.shape == (7, 3)
    for k, tk in enumerate(ts):
        np.testing.assert_array_equal(q[k], traj(tk)[0])


def test_unknown_units():
    with pytest.raises(ConfigurationError, match="units must be 'deg' or 'rad'; got 'grad'"):
        PaperTrajectory(units="grad")


def test_quintic_boundary_conditions_and_derivatives():
    traj = QuinticTrajectory(q0=[0.0, 1.0], qf=[1.0, -1.0], duration=2.0, t0=0.5)
    q, v, a = traj(np.array([0.0, 0.5, 2.5, 3.0]))
    np.testing.assert_allclose(q[0], [0, 1])
    np.testing.assert_allclose(q[1], [0, 1])
    np.testing.assert_allclose(q[2], [1, -1])
    np.testing.assert_allclose(q[3], [1, -1])
    np.testing.assert_allclose(v, 0, atol=1e-15)
    np.testing.assert_allclose(a, 0, atol=1e-15)
    # midpoint: half way, peak velocity 15/8 * delta / T
    qm, vm, am = traj(1.5)
    np.testing.assert_allclose(qm, [0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(vm, [15 / 16, -15 / 8], rtol=1e-14)
    np.testing.assert_allclose(am, 0, atol=1e-12)
    for t in (0.8, 1.2, 2.1):
        _fd_check(traj, t)


def test_quintic_degrees_and_bad_duration():
    traj = QuinticTrajectory(q0=0.0, qf=90.0, duration=1.0, units="deg")
    np.testing.assert_allclose(traj(1.0)[0], [np.pi / 2])
    with pytest.raises(ConfigurationError, match="duration must be a finite time > 0"):
        QuinticTrajectory(q0=[0.0], qf=[1.0], duration=0.0)
    with pytest.raises(InputError, match="qf must be a scalar or have shape"):
        QuinticTrajectory(q0=[0.0, 0.0], qf=[1.0, 2.0, 3.0], duration=1.0)


def test_callable_trajectory_scalar_and_vector():
    def f(t):
        return np.array([np.sin(t)]), np.array([np.cos(t)]), np.array([-np.sin(t)])

    traj = CallableTrajectory(f, n_joints=1)
    q, v, a = traj(np.array([0.0, 1.0]))
    np.testing.assert_allclose(q[:, 0], np.sin([0.0, 1.0]))
    _fd_check(traj, 0.3)
    assert as_trajectory(f, n_joints=1).n_joints == 1


def test_callable_wrong_shape_names_time():
    traj = CallableTrajectory(lambda t: ([0.0, 0.0], [0.0], [0.0]), n_joints=1)
    with pytest.raises(InputError, match=r"q_d at t=0.5 must have shape \(1,\); got \(2,\)"):
        traj(0.5)


def test_sample_rejects_non_finite_and_names_time_and_joint():
    traj = CallableTrajectory(
        lambda t: ([0.0, np.nan if t > 0.25 else 0.0], [0.0, 0.0], [0.0, 0.0]), n_joints=2
    )
    with pytest.raises(InputError, match=r"q_d is not finite at t=0.3 s, joint 1"):
        sample_trajectory(traj, np.linspace(0, 1, 11))


def test_as_trajectory_errors():
    with pytest.raises(ConfigurationError, match="needs n_joints"):
        as_trajectory(lambda t: None)
    with pytest.raises(ConfigurationError, match="unknown trajectory name 'circle'"):
        as_trajectory("circle")
    with pytest.raises(ConfigurationError, match="must be callable"):
        as_trajectory(42)
    assert isinstance(as_trajectory("paper"), PaperTrajectory)


def test_sinusoid_trajectory_is_the_paper_reference_written_as_sinusoids():
    from puma_fuzzy.sim.trajectory import PaperTrajectory, SinusoidTrajectory

    h = np.pi / 2
    paper_as_sines = SinusoidTrajectory(
        offset=[3.0, 2.0, 4.0], amplitude=[[6.0, 4.0, 5.0], [6.0, 4.0, 5.0]],
        frequency=[1.0, 2.0], phase=[[0.0, h, 0.0], [0.0, 0.0, h]], units="deg",
    )  # fmt: skip
    t = np.linspace(0.0, 7.0, 301)
    for x, y in zip(paper_as_sines(t), PaperTrajectory()(t), strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-14)
    q, v, a = paper_as_sines(1.3)
    assert q.shape == v.shape == a.shape == (3,) and paper_as_sines.n_joints == 3


def test_sinusoid_trajectory_derivatives_are_finite_differences_and_shapes_are_checked():
    from puma_fuzzy.errors import InputError
    from puma_fuzzy.sim.trajectory import SinusoidTrajectory

    ref = SinusoidTrajectory(np.zeros(6), np.linspace(0.1, 0.6, 6), [1.5], phase=np.arange(6.0))
    t, h = np.linspace(0.0, 3.0, 50), 1e-5  # s
    q1, v1, _ = ref(t + h)
    q0, v0, _ = ref(t - h)
    _, v, a = ref(t)
    np.testing.assert_allclose((q1 - q0) / (2 * h), v, atol=1e-8)  # central differences, O(h^2)
    np.testing.assert_allclose((v1 - v0) / (2 * h), a, atol=1e-8)
    with pytest.raises(InputError, match=r"amplitude must be a scalar, \(6,\) or \(1, 6\)"):
        SinusoidTrajectory(np.zeros(6), np.ones(5), [1.0])
