"""One simulation core: a batch equals, plant by plant, ``simulate`` of that plant.

The parity matrix crosses every option of the core (integrator x control x controller x
noise x saturation x workers) on B = 3 perturbed plants: with 2 workers the rows split
2 + 1, so the second worker's plants, controller rows and noise streams are sliced with an
offset. The reference is ``simulate`` of each plant alone (B = 1 of the same loop, in this
process); agreement is asked to 1e-12 of each signal's scale. A user's own controller,
written here as a ``pf.Controller`` subclass with a per-row parameter, is one of the four
controllers.
"""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.errors import InputError
from puma_fuzzy.results.batch_result import METRIC_NAMES
from puma_fuzzy.results.metrics import compute_metrics
from puma_fuzzy.sim.disturbances import MeasurementNoise

B = 3  # plants: 2 workers take rows 0..1 and 2
DT = 1e-3  # s
T_FINAL = 0.2  # s
TOL = 1e-12  # relative to each signal's scale
TORQUE_LIMIT = [30.0, 100.0, 10.0]  # N m: binds for every controller below (|tau| reaches it)
NOISE_STD = (2e-4, 2e-3)  # rad, rad/s
QUIET = dict(progress=False)


class SlidingModeCTC(pf.Controller):
    r"""A user's computed-torque sliding-mode law (what a user writes in a notebook).

    .. math::
        s = \dot e + \lambda e,\quad
        \tau = \hat M(q)\,(\ddot q_d + \lambda \dot e + k \tanh(s/\phi)) + \hat C\dot q
        + \hat G + \hat F

    ``lam`` (1/s) may be (n,) or (B, n): one row per plant.
    """

    row_parameters = ("lam",)

    def __init__(self, robot, lam=20.0, k=150.0, phi=0.2, **kwargs):
        super().__init__(robot, **kwargs)
        lam = np.asarray(lam, dtype=np.float64)
        self.lam = np.broadcast_to(lam, lam.shape if lam.ndim == 2 else (robot.nv,)).copy()
        self.k, self.phi = float(k), float(phi)
        self._gains = None

    def torque(self, t, q, v, q_d, v_d, a_d):
        e, ed = q_d - q, v_d - v
        s = ed + self.lam * e
        a_ref = a_d + self.lam * ed + self.k * np.tanh(s / self.phi)
        self._gains = (self.lam * self.lam, 2.0 * self.lam)  # the linear part, for the log
        return self.model_for(q.shape[0]).inverse_dynamics(q, v, a_ref, friction=True)

    def logged_gains(self):
        return self._gains


USER_LAM = np.array([[15.0, 20.0, 25.0], [30.0, 12.0, 18.0], [22.0, 28.0, 10.0]])  # 1/s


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


def make_controller(kind, puma, saturate, row=None):
    """The controller of the batch (row None) or of plant ``row`` alone."""
    kw = dict(torque_limit=TORQUE_LIMIT if saturate else None)
    if kind == "ctc":
        return pf.classical_ctc(puma, **kw)
    if kind == "fuzzy":
        return pf.fuzzy_ctc(puma, **kw)
    if kind == "pdg":
        return pf.pd_gravity(puma, **kw)
    return SlidingModeCTC(puma, lam=USER_LAM if row is None else USER_LAM[row], **kw)


def noises():
    return [MeasurementNoise(*NOISE_STD, seed=100 + i) for i in range(B)]


def assert_plant_equals(res, i, single, tol=TOL):
    """Plant i of a batch equals a single run: t exactly, every signal to tol * its scale."""
    r = res.plant(i)
    np.testing.assert_array_equal(r.t, single.t)
    for name in ("q", "v", "a", "tau", "Kp", "Kv", "tau_ext"):
        ref = getattr(single, name)
        scale = 1.0 + np.nanmax(np.abs(ref))
        np.testing.assert_allclose(
            getattr(r, name), ref, rtol=0, atol=tol * scale, err_msg=f"plant {i} {name}"
        )


_SINGLES: dict = {}


def singles(puma, plants, q0, integrator, control, kind, noisy, saturate):
    """simulate() of each plant alone (cached: shared by the workers=1 and 2 cases)."""
    key = (integrator, control, kind, noisy, saturate)
    if key not in _SINGLES:
        zoh = dict(control="zoh", control_dt=2 * DT) if control == "zoh" else {}
        ns = noises()
        _SINGLES[key] = [
            pf.simulate(
                p,
                make_controller(kind, puma, saturate, row=i),
                "paper",
                T_FINAL,
                DT,
                integrator=integrator,
                q0=q0[i],
                noise=ns[i] if noisy else None,
                **zoh,
                **QUIET,
            )
            for i, p in enumerate(plants)
        ]
    return _SINGLES[key]


# ---------------------------------------------------------------------------- the matrix
@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("saturate", [False, True], ids=["nosat", "sat"])
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noise"])
@pytest.mark.parametrize("kind", ["ctc", "fuzzy", "pdg", "user"])
@pytest.mark.parametrize("control", ["continuous", "zoh"])
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_batch_equals_simulate_plant_by_plant(
    puma, plants, q0, integrator, control, kind, noisy, saturate, workers
):
    zoh = dict(control="zoh", control_dt=2 * DT) if control == "zoh" else {}
    res = pf.simulate_batch(
        plants,
        make_controller(kind, puma, saturate),
        "paper",
        T_FINAL,
        DT,
        integrator=integrator,
        q0=q0,
        noise=noises() if noisy else None,
        workers=workers,
        convention="local",
        **zoh,
        **QUIET,
    )
    assert res.meta["workers"] == workers and res.n_plants == B
    assert res.n_steps == round(T_FINAL / DT) and not res.interrupted
    ref = singles(puma, plants, q0, integrator, control, kind, noisy, saturate)
    for i in range(B):
        assert_plant_equals(res, i, ref[i])
    if saturate:  # the limit binds: some torque sits on it
        tau = np.abs(res.tau)
        assert np.isclose(tau, TORQUE_LIMIT, rtol=0, atol=1e-12).any()
        assert (tau <= np.asarray(TORQUE_LIMIT) + 1e-12).all()


def test_the_factors_of_the_matrix_change_the_run(puma, plants, q0):
    """Guard: each factor of the matrix changes the numbers by far more than the tolerance."""

    def run(**kw):
        base = dict(integrator="euler", control="continuous", kind="ctc", noisy=False)
        base.update(kw)
        base.setdefault("saturate", False)
        return singles(puma, plants, q0, **base)[0].tau

    ref = run()
    scale = np.abs(ref).max()
    others = [
        run(integrator="rk4"),
        run(control="zoh"),
        run(kind="fuzzy"),
        run(kind="pdg"),
        run(kind="user"),
        run(noisy=True),
        run(saturate=True),
    ]
    for other in others:
        assert np.abs(other - ref).max() > 1e-6 * scale
    # plants differ, and the user's per-row lam differs between rows
    taus = [s.tau for s in singles(puma, plants, q0, "euler", "continuous", "user", False, False)]
    assert min(np.abs(taus[0] - t).max() for t in taus[1:]) > 1e-3


def test_world_convention_agrees_to_rounding(puma, plants, q0):
    """The faster default ABA convention (world) of the batch: still 1e-12 of simulate."""
    ctrl = make_controller("fuzzy", puma, True)
    res = pf.simulate_batch(
        plants, ctrl, "paper", T_FINAL, DT, integrator="rk4", q0=q0, noise=noises(), **QUIET
    )
    assert res.meta["workers"] == 1
    ref = singles(puma, plants, q0, "rk4", "continuous", "fuzzy", True, True)
    for i in range(B):
        assert_plant_equals(res, i, ref[i])


# ---------------------------------------------------------------------------- shared noise
def test_one_shared_noise_gives_each_plant_its_own_stream(puma, plants, q0):
    """noise=MeasurementNoise(seed): plant i gets noise.for_plant(i), whatever B and workers."""
    noise = MeasurementNoise(*NOISE_STD, seed=7)
    five = plants + plants[:2]
    q0_five = np.concatenate([q0, q0[:2] + 0.01])
    ctrl = pf.fuzzy_ctc(puma)
    kw = dict(q0=q0_five, noise=noise, convention="local", integrator="rk4", **QUIET)
    res5 = pf.simulate_batch(five, ctrl, "paper", T_FINAL, DT, workers=1, **kw)
    res5w = pf.simulate_batch(five, ctrl, "paper", T_FINAL, DT, workers=2, **kw)
    kw["q0"] = q0_five[:2]
    res2 = pf.simulate_batch(five[:2], ctrl, "paper", T_FINAL, DT, workers=1, **kw)
    res2w = pf.simulate_batch(five[:2], ctrl, "paper", T_FINAL, DT, workers=2, **kw)
    assert res5w.meta["workers"] == 2 and res2w.meta["workers"] == 2
    for i in range(5):
        single = pf.simulate(
            five[i],
            ctrl,
            "paper",
            T_FINAL,
            DT,
            integrator="rk4",
            q0=q0_five[i],
            noise=noise.for_plant(i),
            **QUIET,
        )
        assert_plant_equals(res5, i, single)
        assert_plant_equals(res5w, i, single)
        if i < 2:
            assert_plant_equals(res2, i, single)
            assert_plant_equals(res2w, i, single)
    # plant 0's stream is a spawned one, not the seed's own stream (simulate(noise=noise))
    own = pf.simulate(
        five[0], ctrl, "paper", T_FINAL, DT, integrator="rk4", q0=q0_five[0], noise=noise, **QUIET
    )
    assert np.abs(own.tau - res5.plant(0).tau).max() > 1e-3
    nq0, _ = noise.for_plant(0).sample(4, 3)
    nq1, _ = noise.for_plant(1).sample(4, 3)
    assert np.abs(nq0 - nq1).min() > 0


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
