"""Every bad model or argument raises the documented, typed error with a useful message."""

from __future__ import annotations

import numpy as np
import pytest

import puma_fuzzy
from puma_fuzzy import InputError, ModelError, PumaFuzzyError, UnknownParameterError
from puma_fuzzy.model.puma600 import Puma600Parameters, puma600_urdf
from puma_fuzzy.model.urdf_check import check_urdf_text

GOOD = puma600_urdf()
LINK3_INERTIA = GOOD[GOOD.index('<link name="link3">') :].split("<inertia ", 1)[1].split("/>")[0]


def _bad(tmp_path, old: str, new: str, count: int = 1):
    assert old in GOOD, old
    path = tmp_path / "bad.urdf"
    path.write_text(GOOD.replace(old, new, count))
    return path


def test_model_error_is_a_value_error_and_the_package_base():
    assert issubclass(ModelError, ValueError) and issubclass(ModelError, PumaFuzzyError)
    assert issubclass(UnknownParameterError, TypeError)


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        puma_fuzzy.load_robot(missing)
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        puma_fuzzy.load_robot(str(missing))


def test_malformed_xml(tmp_path):
    with pytest.raises(ModelError, match=r"malformed URDF XML .*line"):
        puma_fuzzy.load_robot(_bad(tmp_path, "</robot>", "</robt>"))


def test_not_a_robot():
    with pytest.raises(ModelError, match="needs <robot>"):
        check_urdf_text("<sdf/>")


def test_joint_naming_a_missing_link(tmp_path):
    path = _bad(tmp_path, '<child link="link3"/>', '<child link="link33"/>')
    with pytest.raises(
        ModelError, match="joint 'elbow': child link 'link33' is not defined"
    ) as err:
        puma_fuzzy.load_robot(path)
    assert err.value.element == "elbow"


@pytest.mark.parametrize("mass", ["-1.0", "0", "nan"])
def test_non_positive_mass(tmp_path, mass):
    path = _bad(tmp_path, '<mass value="8.767"/>', f'<mass value="{mass}"/>')
    with pytest.raises(
        ModelError, match=r"link 'link3'.*mass.*(must be > 0|must be finite|is not a number)"
    ):
        puma_fuzzy.load_robot(path)


def test_inertia_not_positive_definite(tmp_path):
    path = _bad(tmp_path, LINK3_INERTIA, 'ixx="0.1" ixy="0.2" ixz="0" iyy="0.1" iyz="0" izz="0.1"')
    with pytest.raises(ModelError, match="link 'link3': .*not positive definite"):
        puma_fuzzy.load_robot(path)


def test_inertia_breaking_the_triangle_inequality(tmp_path):
    # [CA94]'s own link-3 moments (0.066, 0.0125, 0.086): 0.066 + 0.0125 < 0.086.
    path = _bad(
        tmp_path, LINK3_INERTIA, 'ixx="0.066" ixy="0" ixz="0" iyy="0.0125" iyz="0" izz="0.086"'
    )
    with pytest.raises(ModelError, match=r"link 'link3': .*triangle inequality I1 \+ I2 >= I3"):
        puma_fuzzy.load_robot(path)


@pytest.mark.parametrize("attr,unit", [("damping", "N m s/rad"), ("friction", "N m")])
def test_negative_friction(tmp_path, attr, unit):
    old = '<dynamics damping="7.0" friction="10.0"/>'
    new = old.replace(f'{attr}="', f'{attr}="-').replace("--", "-")
    with pytest.raises(
        ModelError, match=f"joint 'shoulder': {attr}=-.* {unit} must be finite and >= 0"
    ):
        puma_fuzzy.load_robot(_bad(tmp_path, old, new))


def test_limit_lower_above_upper(tmp_path):
    path = _bad(
        tmp_path, 'lower="-2.792526803190927" upper="2.792526803190927"', 'lower="1" upper="-1"'
    )
    with pytest.raises(ModelError, match="joint 'waist': limit lower=1.0 > upper=-1.0"):
        puma_fuzzy.load_robot(path)


def test_non_numeric_attribute(tmp_path):
    path = _bad(tmp_path, 'damping="7.0"', 'damping="seven"')
    with pytest.raises(ModelError, match="damping='seven' is not a number"):
        puma_fuzzy.load_robot(path)


def test_unknown_override_names_the_field_and_lists_valid_ones():
    with pytest.raises(UnknownParameterError, match=r"'mass3'.*valid fields: name, m1, m2, m3"):
        puma_fuzzy.load_puma(mass3=10.0)
    with pytest.raises(TypeError):
        puma_fuzzy.load_puma(bogus=1)


@pytest.mark.parametrize(
    "override,match",
    [
        ({"m2": -1.0}, r"m2=-1.0: must be a finite number > 0"),
        ({"d3": 0.0}, r"d3=0.0: must be a finite number > 0"),
        ({"viscous_friction": (1.0, -1.0, 1.0)}, r"viscous_friction=.*>= 0"),
        ({"inertia3": (0.066, 0.0125, 0.086, 0.0, 0.0, 0.0)}, "triangle inequality"),
        ({"q_min": (0.0, 0.0, 1.0), "q_max": (1.0, 1.0, 0.5)}, "must be < q_max"),
        ({"com2": (0.0, 0.0)}, "com2=.*3 finite numbers"),
        ({"tau_max": (1.0, 0.0, 1.0)}, "tau_max=.*> 0"),
    ],
)
def test_impossible_overrides(override, match):
    with pytest.raises(ModelError, match=match):
        puma_fuzzy.load_puma(**override)


def test_parameters_are_frozen():
    with pytest.raises(AttributeError):
        Puma600Parameters().m1 = 1.0  # type: ignore[misc]


def test_unknown_robot_name_lists_valid_names():
    with pytest.raises(ModelError, match="no example-robot-data robot named 'ur55'.*ur5, panda"):
        puma_fuzzy.load_robot("ur55")


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda r: r.mass_matrix([0.0, 0.0]), r"q must have shape \(3,\) .* got shape \(2,\)"),
        (lambda r: r.mass_matrix(np.zeros((2, 4))), r"q must have shape .*\(B, 3\)"),
        (lambda r: r.gravity([[[0.0, 0.0, 0.0]]]), r"q must have shape"),
        (
            lambda r: r.nonlinear_effects([0, 0, 0], [0, np.nan, 0]),
            r"v must be finite; got .*nan.* at index 1",
        ),
        (lambda r: r.inverse_dynamics([0, 0, 0], [0, 0, 0], [np.inf, 0, 0]), r"a must be finite"),
        (lambda r: r.forward_dynamics([0, 0, 0], [0, 0, 0], "x"), r"tau must be a numeric array"),
        (lambda r: r.coriolis_matrix(np.zeros((2, 3)), np.zeros((3, 3))), "batch sizes differ"),
        (lambda r: r.friction([0.0]), r"v must have shape \(3,\)"),
        (lambda r: r.frame_position([0, 0, np.nan]), "q must be finite"),
    ],
)
def test_bad_state_arrays(puma, call, match):
    with pytest.raises(InputError, match=match):
        call(puma)


def test_unknown_frame(puma):
    with pytest.raises(ModelError, match="frame 'tool' is not in model.*end_effector"):
        puma.frame_position([0, 0, 0], frame="tool")


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"mass_scale": 0.0}, "mass_scale must be > 0"),
        ({"mass_scale": [1.0, -1.0, 1.0]}, "mass_scale must be > 0"),
        ({"mass_scale": [1.0, 1.0]}, r"mass_scale must be a scalar or have shape \(3,\)"),
        ({"inertia_scale": -2.0}, "inertia_scale must be > 0"),
        ({"friction_scale": [1.0, np.nan, 1.0]}, "friction_scale must be finite"),
        ({"payload_mass": -0.1}, "payload_mass must be >= 0"),
        ({"payload_mass": 1.0, "payload_com": [0.0, 0.1]}, r"payload_com must have shape \(3,\)"),
    ],
)
def test_bad_perturbations(puma, kwargs, match):
    with pytest.raises(InputError, match=match):
        puma.perturbed(**kwargs)


def test_bad_friction_model():
    with pytest.raises(InputError, match="friction_model='coulomb'; expected one of"):
        puma_fuzzy.load_puma(friction_model="coulomb")
    with pytest.raises(InputError, match="friction_velocity_scale=0.0 rad/s must be"):
        puma_fuzzy.load_puma(friction_velocity_scale=0.0)
