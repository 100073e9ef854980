import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.disturbances import StepDisturbance
from puma_fuzzy.sim.scenarios import SCENARIOS, Scenario, get_scenario, scenario_names
from puma_fuzzy.sim.trajectory import PaperTrajectory
from puma_fuzzy.studies.compare import make_controller


def _links_mass(robot):
    return pin.computeTotalMass(robot.model)


def test_named_scenarios_exist_and_are_frozen():
    assert set(scenario_names()) == {
        "exact",
        "friction",
        "mass",
        "disturbance",
        "paper",
        "saturated",
    }
    sc = get_scenario("paper")
    assert isinstance(sc.trajectory, PaperTrajectory) and sc.trajectory.units == "deg"
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.dt = 1.0
    copy = dataclasses.replace(sc, integrator="rk4", t_final=2.0)
    assert copy.integrator == "rk4" and sc.integrator == "euler"
    assert get_scenario(copy) is copy


def test_unknown_scenario_names_the_choices():
    with pytest.raises(
        ConfigurationError, match=r"unknown scenario 'papr'; expected one of \['exact'"
    ):
        get_scenario("papr")


def test_plants_differ_from_model_as_documented(puma):
    assert SCENARIOS["exact"].plant(puma) is puma
    assert SCENARIOS["paper"].plant(puma) is puma
    mass_plant = SCENARIOS["mass"].plant(puma)
    np.testing.assert_allclose(_links_mass(mass_plant), 1.2 * _links_mass(puma) + 2.0, rtol=1e-12)
    np.testing.assert_array_equal(mass_plant.viscous_friction, puma.viscous_friction)
    ctrl = make_controller("ctc", puma, SCENARIOS["friction"])
    assert ctrl.friction_compensation is False
    assert make_controller("ctc", puma, SCENARIOS["exact"]).friction_compensation is True
    sat = make_controller("fuzzy", puma, SCENARIOS["saturated"])
    np.testing.assert_array_equal(sat.tau_limit, puma.tau_max)
    d = SCENARIOS["disturbance"].disturbance
    assert isinstance(d, StepDisturbance)
    np.testing.assert_array_equal(d(np.array([2.9, 3.0]))[:, 1], [0.0, 15.0])


def test_friction_scenario_shows_the_uncompensated_friction(puma):
    """Without compensation, the error stays well outside the band; with it, it settles."""
    short = {"t_final": 2.0, "transient": 1.0}
    fr = dataclasses.replace(SCENARIOS["friction"], **short)
    ex = dataclasses.replace(SCENARIOS["exact"], **short)
    r_fr = fr.run(make_controller("ctc", puma, fr), fr.plant(puma))
    r_ex = ex.run(make_controller("ctc", puma, ex), ex.plant(puma))
    assert np.abs(r_fr.e[r_fr.t > 1.0]).max() > 10 * np.abs(r_ex.e[r_ex.t > 1.0]).max()
    assert r_fr.meta["scenario"] == "friction"


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"dt": 0.0}, "dt must be > 0 s"),
        ({"integrator": "leapfrog"}, "integrator must be one of"),
        ({"control": "pid"}, "control must be one of"),
        ({"plant_mass_scale": -1.0}, "plant_mass_scale must be > 0"),
        ({"plant_payload_mass": -2.0}, "plant_payload_mass must be >= 0 kg"),
        ({"transient": 20.0}, r"transient must lie in \[0, t_final=10.0\) s"),
    ],
)
def test_bad_scenario_fields(changes, match):
    with pytest.raises(ConfigurationError, match=match):
        Scenario("bad", "bad", **changes)
