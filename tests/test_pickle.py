"""Standard pickle round trips: the objects a study sends to other processes.

The oracle of every check is the original object: after ``pickle.loads(pickle.dumps(x))``
the copy must compute bit for bit what the original computes.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.controllers import (
    ComputedTorqueController,
    classical_ctc,
    fuzzy_ctc,
    max_gain_ctc,
    pd_gravity,
)
from puma_fuzzy.control.scheduler import paper_scheduler, zhao_scheduler
from puma_fuzzy.fuzzy.presets import paper_fis, zhao_fis
from puma_fuzzy.fuzzy.sets import Gaussian, Trapezoidal, Triangular
from puma_fuzzy.fuzzy.system import FuzzySystem, FuzzyVariable, Rule
from puma_fuzzy.sim.disturbances import MeasurementNoise, SinusoidDisturbance, StepDisturbance
from puma_fuzzy.sim.trajectory import PaperTrajectory, QuinticTrajectory
from puma_fuzzy.studies.uncertainty import LogNormal, PlantUncertainty, TruncatedNormal, Uniform

T_FINAL, DT = 0.3, 1e-3


def _copy(x):
    return pickle.loads(pickle.dumps(x))


def _same_simulation(a, b):
    for name in ("t", "q", "v", "a", "q_d", "e", "tau", "tau_ext"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module")
def plant():
    nominal = pf.load_puma()
    return nominal.perturbed(
        mass_scale=[1.17, 0.83, 1.05],
        inertia_scale=[0.91, 1.2, 1.0],
        friction_scale=[1.3, 0.7, 1.1],
        payload_mass=0.731,
    )


# --------------------------------------------------------------------------- fuzzy objects
def test_fuzzy_variable_and_rule_round_trip():
    var = FuzzyVariable(
        "e",
        (-1.0, 1.0),
        {
            "N": Trapezoidal(-1.0, -1.0, -0.5, 0.0),
            "Z": Triangular(-0.5, 0.0, 0.5),
            "P": Gaussian(1.0, 0.4),
        },
    )
    rule = Rule({"e": "N", "edot": "Z"}, "P", weight=0.4)
    var2, rule2 = _copy(var), _copy(rule)
    assert var2 == var and rule2 == rule
    assert list(var2.sets) == ["N", "Z", "P"]  # set order kept
    assert list(rule2.antecedent) == ["e", "edot"]
    with pytest.raises(TypeError):  # still read-only after the round trip
        var2.sets["X"] = Triangular(0.0, 0.5, 1.0)  # type: ignore[index]
    with pytest.raises(TypeError):
        rule2.antecedent["e"] = "P"  # type: ignore[index]
    x = np.linspace(-1.2, 1.2, 97)
    for name in var.set_names:
        np.testing.assert_array_equal(var2.membership(name, x), var.membership(name, x))


@pytest.mark.parametrize(
    "make",
    [
        lambda: paper_fis(),
        lambda: zhao_fis("kp"),
        lambda: paper_fis(tabulate=False),
    ],
    ids=["paper", "zhao_kp", "paper_general_kernel"],
)
def test_fuzzy_system_outputs_equal_after_round_trip(make):
    fis = make()
    fis2 = _copy(fis)
    assert isinstance(fis2, FuzzySystem)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.2, 1.2, size=(500, fis.n_inputs))
    np.testing.assert_array_equal(fis2.evaluate(x), fis.evaluate(x))
    assert fis2.tabulation == fis.tabulation
    with pytest.raises(AttributeError, match="immutable"):
        fis2.and_method = "prod"


@pytest.mark.parametrize("make", [paper_scheduler, zhao_scheduler], ids=["paper", "zhao"])
def test_schedulers_give_the_same_gains(make):
    sched = make(3)
    sched2 = _copy(sched)
    rng = np.random.default_rng(4)
    e = rng.normal(0.0, 0.05, size=(64, 3))
    edot = rng.normal(0.0, 0.5, size=(64, 3))
    for a, b in zip(sched2.gains(e, edot), sched.gains(e, edot), strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------- the robot
def test_robot_round_trip_keeps_perturbed_parameters(plant):
    r2 = _copy(plant)
    assert r2.model == plant.model  # pinocchio compares every inertia, joint, frame
    for j in range(1, plant.model.njoints):
        np.testing.assert_array_equal(
            r2.model.inertias[j].toDynamicParameters(),
            plant.model.inertias[j].toDynamicParameters(),
        )
    for name in ("viscous_friction", "coulomb_friction", "q_min", "q_max", "v_max", "tau_max"):
        np.testing.assert_array_equal(getattr(r2, name), getattr(plant, name))
        assert not getattr(r2, name).flags.writeable
    assert r2.parameters == plant.parameters and r2.urdf_path == plant.urdf_path
    assert r2._data is not plant._data
    rng = np.random.default_rng(5)
    q, v, tau = rng.normal(size=(3, 8, 3))
    np.testing.assert_array_equal(r2.forward_dynamics(q, v, tau), plant.forward_dynamics(q, v, tau))
    np.testing.assert_array_equal(r2.mass_matrix(q), plant.mass_matrix(q))
    assert r2.total_mass() == plant.total_mass() != pf.load_puma().total_mass()


def test_robot_pickle_leaves_the_workspace_behind(plant):
    assert "_data" not in plant.__getstate__()
    # the Puma's pin.Data alone pickles to about 89 kB, the whole Robot without it to ~34 kB
    assert len(pickle.dumps(plant)) < len(pickle.dumps(plant._data))


# ------------------------------------------------------------------ controllers, simulate
def _controllers(robot):
    n = robot.nv
    return {
        "classical_ctc": classical_ctc(robot, torque_limit="urdf"),
        "fuzzy_ctc": fuzzy_ctc(robot),
        "fuzzy_ctc_zhao": fuzzy_ctc(robot, zhao_scheduler(n)),
        "max_gain_ctc": max_gain_ctc(robot),
        "pd_gravity": pd_gravity(robot),
    }


@pytest.mark.parametrize(
    "name", ["classical_ctc", "fuzzy_ctc", "fuzzy_ctc_zhao", "max_gain_ctc", "pd_gravity"]
)
def test_simulation_bitwise_same_after_round_trip(plant, name):
    nominal = pf.load_puma()
    ctrl = _controllers(nominal)[name]
    traj = QuinticTrajectory([0.0, 10.0, -20.0], [30.0, -15.0, 10.0], 0.25, units="deg")
    dist = SinusoidDisturbance([2.0, 5.0, 1.0], frequency=3.0, phase=[0.0, 1.0, 2.0])
    noise = MeasurementNoise(std_q=1e-4, std_v=1e-3, seed=11)
    args = (plant, ctrl, traj, T_FINAL, DT)
    kw = dict(disturbance=dist, noise=noise, progress=False)
    before = pf.simulate(*args, **kw)
    copies = _copy((args, kw))
    after = pf.simulate(*copies[0], **copies[1])
    _same_simulation(after, before)
    assert after.meta["controller"] == before.meta["controller"]


def test_per_row_gains_controller_round_trip(plant):
    nominal = pf.load_puma()
    B = 4
    rng = np.random.default_rng(6)
    ctrl = ComputedTorqueController(
        nominal, Kp=rng.uniform(200.0, 400.0, (B, 3)), Kv=rng.uniform(25.0, 45.0, (B, 3))
    )
    ctrl2 = _copy(ctrl)
    assert ctrl2.n_rows == B
    plants = [plant] * B
    before = pf.simulate_batch(plants, ctrl, "paper", T_FINAL, DT, progress=False, workers=1)
    after = pf.simulate_batch(_copy(plants), ctrl2, "paper", T_FINAL, DT, progress=False, workers=1)
    for s in before.signals:
        np.testing.assert_array_equal(after.signals[s], before.signals[s])
    for k in before.metrics:
        np.testing.assert_array_equal(after.metrics[k], before.metrics[k])


# ------------------------------------------------ references, disturbances, noise, studies
def test_references_disturbances_noise_round_trip():
    t = np.linspace(0.0, 2.0, 301)
    for traj in (PaperTrajectory(), QuinticTrajectory([0.0, 0.1, 0.2], [0.3, 0.2, 0.1], 1.5)):
        for a, b in zip(_copy(traj)(t), traj(t), strict=True):
            np.testing.assert_array_equal(a, b)
    for dist in (
        StepDisturbance([1.0, -2.0, 3.0], t_start=0.5, t_end=1.2),
        SinusoidDisturbance([1.0, 2.0, 3.0], frequency=2.0, offset=0.5),
    ):
        d2 = _copy(dist)
        np.testing.assert_array_equal(d2(t), dist(t))
    noise = MeasurementNoise(std_q=[1e-3, 2e-3, 3e-3], std_v=1e-2, seed=7)
    n2 = _copy(noise)
    for a, b in zip(n2.sample(50, 3), noise.sample(50, 3), strict=True):
        np.testing.assert_array_equal(a, b)
    p2 = _copy(noise.for_plant(5))
    for a, b in zip(p2.sample(20, 3), noise.for_plant(5).sample(20, 3), strict=True):
        np.testing.assert_array_equal(a, b)


def test_plant_uncertainty_round_trip_draws_the_same_table():
    unc = PlantUncertainty(
        mass_scale=Uniform(0.7, 1.3),
        inertia_scale=(LogNormal(1.0, 0.2), Uniform(0.8, 1.2), Uniform(0.9, 1.1)),
        friction_scale=TruncatedNormal(1.0, 0.3, 0.5, 1.5),
        payload_mass=Uniform(0.0, 2.0),
    )
    u2 = _copy(unc)
    assert u2 == unc
    a = unc.sample(30, 9, n_bodies=3, n_joints=3)
    b = u2.sample(30, 9, n_bodies=3, n_joints=3)
    for k, v in a.as_dict().items():
        np.testing.assert_array_equal(b.as_dict()[k], v)


def test_errors_with_attributes_pickle_whole():
    from puma_fuzzy.errors import DivergenceError, ModelError

    d = pickle.loads(pickle.dumps(DivergenceError("diverged at t=1.5 s", 1.5, 2, result=[1, 2])))
    assert (type(d), str(d), d.time, d.joint, d.result) == (
        DivergenceError,
        "diverged at t=1.5 s",
        1.5,
        2,
        [1, 2],
    )
    m = pickle.loads(pickle.dumps(ModelError("link1 has no mass", "link1")))
    assert (type(m), str(m), m.element) == (ModelError, "link1 has no mass", "link1")
