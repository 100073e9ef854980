"""Issue 10, model side: no URDF loads a silently wrong model, no validated dynamics return NaN.

Classes: malformed numbers (Pinocchio's parser drops an ``<inertial>`` it cannot read),
invalid trees, extreme finite inputs, oversized files. The property-based tests mutate the
numbers of the committed Puma URDF and require either a typed error or a model equal to the
one Pinocchio builds from a canonical rewrite of the same numbers (plain ``repr`` floats, a
form urdfdom reads unambiguously), with the total mass equal to the sum of the file's masses.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import puma_fuzzy
from puma_fuzzy import InputError, ModelError
from puma_fuzzy.model import robot as robot_module
from puma_fuzzy.model import urdf_check
from puma_fuzzy.model.robot import STATE_LIMIT, Robot

GOOD = puma_fuzzy.PUMA_URDF.read_text()
LINK2_COM = '<origin xyz="0.068 0.006 0.07850000000000001" rpy="0 0 0"/>'
TOTAL_MASS = 10.521 + 10.236 + 8.767  # kg, Table I of the paper


def _write(tmp_path, text: str):
    path = tmp_path / "mutated.urdf"
    path.write_text(text)
    return path


def _bad(tmp_path, old: str, new: str):
    assert old in GOOD, old
    return _write(tmp_path, GOOD.replace(old, new, 1))


# ---- malformed numbers: every attribute the dynamics read ----------------------------------
MALFORMED = [
    # (old, new, regex of the message): link or joint, attribute and value are named
    (LINK2_COM, '<origin xyz="0.068 0.006" rpy="0 0 0"/>', r"link 'link2'.*xyz='0.068 0.006'.*3"),
    (LINK2_COM, '<origin xyz="0.068 0.006 nan" rpy="0 0 0"/>', r"link 'link2'.*xyz=.*nan"),
    (LINK2_COM, '<origin xyz="0.068 0.006 0.07" rpy="0 0"/>', r"link 'link2'.*rpy='0 0'"),
    (LINK2_COM, '<origin xyz="0.068 0.006 1e400" rpy="0 0 0"/>', r"link 'link2'.*1e400.*overflow"),
    (LINK2_COM, '<origin xyz="0.068&#9;0.006 0.07" rpy="0 0 0"/>', r"link 'link2'.*tab"),
    ('<mass value="10.236"/>', '<mass value="heavy"/>', r"link 'link2'.*value='heavy'"),
    ('<mass value="10.236"/>', '<mass value="10.236 "/>', r"link 'link2'.*trailing space"),
    ('<mass value="10.236"/>', '<mass value="1_0.236"/>', r"link 'link2'.*'1_0.236'"),
    ('<mass value="10.236"/>', '<mass value="inf"/>', r"link 'link2'.*value='inf'"),
    (
        '<mass value="10.236"/>',
        '<mass value="1e13"/>',
        r"link 'link2'.*value=10000000000000.0 kg exceeds .*MAX_MAGNITUDE",
    ),
    ('<mass value="10.236"/>', '<mass value="1e-300"/>', r"link 'link2'.*MIN_MASS"),
    ('<mass value="10.236"/>', "", r"link 'link2'.*no <mass"),
    ('ixx="0.07647586206896553"', 'ixx="nan"', r"link 'link2'.*ixx='nan'"),
    ('ixx="0.07647586206896553" ', "", r"link 'link2'.*ixx= is required"),
    (
        '<origin xyz="0.432 0 0" rpy="0 0 0"/>',
        '<origin xyz="0.432 0" rpy="0 0 0"/>',
        "'elbow'.*xyz",
    ),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 x"/>', r"joint 'waist' <axis>: xyz='0 0 x'"),
    ('effort="186.4"', 'effort="1e999"', r"joint 'shoulder' <limit>: effort='1e999'"),
    ('effort="186.4"', "", r"joint 'shoulder' <limit>: attribute effort= is required"),
    ('velocity="2.913873443945456"', 'velocity="-1"', r"joint 'shoulder': limit velocity=-1"),
    ('lower="-0.7853981633974483"', 'lower="-nan"', r"joint 'shoulder' <limit>: lower='-nan'"),
    ('damping="7.0"', 'damping="7,0"', r"joint 'shoulder' <dynamics>: damping='7,0'"),
    ('friction="10.0"', 'friction="-10"', r"joint 'shoulder': friction=-10.0 N m must be"),
    ('<dynamics damping="7.0" friction="10.0"/>', "<dynamics/>", r"'shoulder' <dynamics> has"),
    ('<box size="0.592 0.12 0.08"/>', '<box size="0.592 0.12"/>', r"link 'link2' <visual>.*size"),
    (
        '<dynamics damping="1.75" friction="2.5"/>',
        '<dynamics damping="1.75" friction="2.5"/><mimic joint="shoulder" multiplier="x"/>',
        r"joint 'elbow' <mimic>: multiplier='x'",
    ),
    (
        '<dynamics damping="1.75" friction="2.5"/>',
        '<dynamics damping="1.75" friction="2.5"/><safety_controller k_velocity="1e400"/>',
        r"joint 'elbow' <safety_controller>: k_velocity='1e400'",
    ),
]


@pytest.mark.parametrize("old,new,match", MALFORMED)
def test_malformed_numbers_raise_model_error_naming_element_attribute_value(
    tmp_path, old, new, match
):
    with pytest.raises(ModelError, match=match):
        puma_fuzzy.load_robot(_bad(tmp_path, old, new))


def test_issue_example_two_coordinate_com_names_the_fix(tmp_path):
    path = _bad(tmp_path, LINK2_COM, '<origin xyz="0.068 0.006"/>')
    with pytest.raises(ModelError, match="must hold exactly 3 numbers separated by spaces") as e:
        puma_fuzzy.load_robot(path)
    assert e.value.element == "link2"


def test_pinocchio_misreading_is_caught_after_the_build(tmp_path):
    """A literal tab: XML turns it into a space for us, urdfdom drops the inertial."""
    path = _bad(tmp_path, LINK2_COM, '<origin xyz="0.068\t0.006 0.0785" rpy="0 0 0"/>')
    with pytest.raises(ModelError, match=r"body of joint 'shoulder'.*mass 0.0 kg.*10.236 kg"):
        puma_fuzzy.load_robot(path)


def test_verify_model_accepts_the_example_robots(ur5, panda):
    for robot in (ur5, panda):
        text = robot.urdf_path.read_text()
        summary = urdf_check.check_urdf_text(text)
        urdf_check.verify_model(pin.buildModelFromXML(text), summary, "example")
        assert summary.dof == robot.nv


def test_non_unit_axis_is_normalised_and_verified(tmp_path):
    robot = puma_fuzzy.load_robot(_bad(tmp_path, '<axis xyz="0 0 1"/>', '<axis xyz="0 0 2.5"/>'))
    reference = puma_fuzzy.load_puma()
    q = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(robot.mass_matrix(q), reference.mass_matrix(q), rtol=1e-12)


# ---- invalid trees -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "old,new,match",
    [
        (
            '<child link="end_effector"/>',
            '<child link="link2"/>',
            "link 'link2' is the child of two",
        ),
        ('<child link="link3"/>', '<child link="link33"/>', "child link 'link33' is not defined"),
        ('<parent link="link2"/>', '<parent link="link3"/>', "parent and child are both"),
        ('<parent link="base_link"/>', '<parent link="link3"/>', "form a cycle|every link has"),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', r"joint 'waist' <axis>.*length 0"),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1e-9"/>', r"joint 'waist' <axis>.*length 1e-09"),
        ('name="elbow" type="revolute"', 'name="elbow" type="hinge"', "type='hinge' is not"),
        ('<parent link="link1"/>', '<parent link="link1x"/>', "parent link 'link1x'"),
    ],
)
def test_invalid_trees(tmp_path, old, new, match):
    with pytest.raises(ModelError, match=match):
        puma_fuzzy.load_robot(_bad(tmp_path, old, new))


def test_two_roots(tmp_path):
    text = GOOD.replace("</robot>", '<link name="orphan"/></robot>')
    with pytest.raises(ModelError, match=r"2 links have no parent joint \('base_link', 'orphan'"):
        puma_fuzzy.load_robot(_write(tmp_path, text))


def test_joint_moving_no_mass(tmp_path):
    text = re.sub(r'(<link name="link3">)\s*<inertial>.*?</inertial>', r"\1", GOOD, flags=re.S)
    with pytest.raises(ModelError, match=r"joint 'elbow' moves no mass \(M\[2, 2\] = 0.0"):
        puma_fuzzy.load_robot(_write(tmp_path, text))


# ---- extreme finite inputs -----------------------------------------------------------------
CALLS = {
    "mass_matrix": lambda r, x: r.mass_matrix([x, 0.0, 0.0]),
    "nonlinear_effects": lambda r, x: r.nonlinear_effects(np.zeros(3), [x, x, x]),
    "gravity": lambda r, x: r.gravity([0.0, x, 0.0]),
    "coriolis_matrix": lambda r, x: r.coriolis_matrix(np.zeros(3), [x, -x, x]),
    "friction": lambda r, x: r.friction([x, 0.0, -x]),
    "inverse_dynamics": lambda r, x: r.inverse_dynamics(np.zeros(3), [x] * 3, [x] * 3),
    "forward_dynamics": lambda r, x: r.forward_dynamics(np.zeros(3), np.zeros(3), [x] * 3),
    "frame_position": lambda r, x: r.frame_position([x, x, x]),
}


@pytest.mark.parametrize("method", CALLS)
@pytest.mark.parametrize("value", [1e160, 1e200, -1e308, 2 * STATE_LIMIT])
def test_extreme_inputs_raise_input_error(puma, method, value):
    with pytest.raises(InputError, match=r"exceeds \|(q|v|a|tau)\| <= 1e\+50.*STATE_LIMIT"):
        CALLS[method](puma, value)


@pytest.mark.parametrize("method", CALLS)
def test_inputs_at_the_bound_give_finite_results(puma, method):
    out = CALLS[method](puma, STATE_LIMIT)
    assert np.isfinite(out).all()


def test_batch_with_one_extreme_row(puma):
    v = np.zeros((4, 3))
    v[2, 1] = 1e200
    with pytest.raises(InputError, match=r"v = 1e\+200 at index \(2, 1\) exceeds"):
        puma.nonlinear_effects(np.zeros((4, 3)), v)


def test_non_finite_output_backstop_names_the_input(puma):
    """A model built without the URDF check (mass 1e308): gravity overflows, InputError."""
    model = pin.Model(puma.model)
    model.inertias[2] = pin.Inertia(1e308, model.inertias[2].lever, model.inertias[2].inertia)
    heavy = Robot(model, end_effector_frame="end_effector")
    with pytest.raises(InputError, match=r"gravity\(q\) is not finite.*max \|q\|"):
        heavy.gravity([0.0, 0.3, 0.0])
    with pytest.raises(InputError, match=r"inverse_dynamics\(q, v, a\) is not finite"):
        heavy.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3))


def test_perturbed_cannot_overflow_the_model(puma):
    with pytest.raises(InputError, match="MAX_MAGNITUDE"):
        puma.perturbed(mass_scale=1e300)
    with pytest.raises(InputError, match="payload_mass"):
        puma.perturbed(payload_mass=1e300)


# ---- bounded resources ---------------------------------------------------------------------
def _chain(n: int) -> str:
    inertial = (
        '<inertial><origin xyz="0 0 0.1"/><mass value="1"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    parts = ['<robot name="chain"><link name="l0"/>']
    for i in range(1, n + 1):
        parts.append(f'<link name="l{i}">{inertial}</link>')
        parts.append(
            f'<joint name="j{i}" type="continuous"><parent link="l{i - 1}"/>'
            f'<child link="l{i}"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/></joint>'
        )
    return "".join(parts) + "</robot>"


def test_too_many_degrees_of_freedom_are_refused_before_pinocchio(tmp_path, monkeypatch):
    path = _write(tmp_path, _chain(urdf_check.MAX_DOF + 1))

    def no_build(*args, **kwargs):  # pragma: no cover - must not be reached
        raise AssertionError("Pinocchio was asked to build an oversized model")

    monkeypatch.setattr(robot_module.pin, "buildModelFromUrdf", no_build)
    with pytest.raises(ModelError, match=r"201 degrees of freedom exceed the limit of 200"):
        puma_fuzzy.load_robot(path)


def test_size_limits_are_keywords(tmp_path):
    path = _write(tmp_path, _chain(12))
    with pytest.raises(ModelError, match="12 degrees of freedom exceed the limit of 10.*max_dof"):
        puma_fuzzy.load_robot(path, max_dof=10)
    with pytest.raises(ModelError, match="12 joints exceed the limit of 5.*max_joints"):
        puma_fuzzy.load_robot(path, max_joints=5)
    with pytest.raises(ModelError, match="13 links exceed the limit of 12.*max_links"):
        puma_fuzzy.load_robot(path, max_links=12)
    robot = puma_fuzzy.load_robot(path, max_dof=12)
    assert robot.nv == 12
    assert robot.total_mass() == pytest.approx(12.0, rel=1e-12)


def test_file_size_is_checked_before_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(urdf_check, "MAX_URDF_BYTES", 1000)
    path = _write(tmp_path, GOOD)
    with pytest.raises(ModelError, match=rf"{path.stat().st_size} bytes exceed MAX_URDF_BYTES"):
        puma_fuzzy.load_robot(path)


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.urdf"
    path.write_bytes(GOOD.replace("puma600", "pum\xe4").encode("latin-1"))
    with pytest.raises(ModelError, match="not UTF-8"):
        puma_fuzzy.load_robot(path)


# ---- property-based: mutate every number of the Puma URDF -----------------------------------
NUMERIC_ATTRS = (
    "xyz",
    "rpy",
    "value",
    "ixx",
    "ixy",
    "ixz",
    "iyy",
    "iyz",
    "izz",
    "lower",
    "upper",
    "velocity",
    "effort",
    "damping",
    "friction",
    "size",
    "radius",
    "length",
)
_ATTR = re.compile(r"\b(" + "|".join(NUMERIC_ATTRS) + r')="([^"]*)"')
SITES = [m.span(2) for m in _ATTR.finditer(GOOD)]
BAD_TOKENS = ["nan", "inf", "-inf", "1e400", "1e-400", "1_0", "0x10", "1,5", "1.2.3", "e5", "+",
              "", "5.", ".5", "-0", "1e-320", "1E2", " 7", "7 "]  # fmt: skip

_float_token = st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr)
_small_float = st.floats(-1e3, 1e3, allow_nan=False).map(lambda x: repr(x))
_token = st.one_of(
    _small_float,
    _float_token,
    st.sampled_from(BAD_TOKENS),
    st.text(alphabet="0123456789.eE+-_, ", max_size=8),
)
_value = st.one_of(
    _token,
    st.lists(_token, min_size=0, max_size=4).flatmap(
        lambda toks: st.sampled_from([" ", "  ", "\t"]).map(lambda sep: sep.join(toks))
    ),
)


def _canonical(text: str) -> str:
    """Every numeric attribute rewritten as repr floats separated by single spaces."""

    def fix(m: re.Match) -> str:
        parts = m.group(2).split()
        return f'{m.group(1)}="{" ".join(repr(float(p)) for p in parts)}"'

    return _ATTR.sub(fix, text)


def _check_load(path, text: str) -> None:
    try:
        robot = puma_fuzzy.load_robot(path)
    except ModelError:
        return
    # loaded: the model is the one the numbers describe
    masses = [float(v) for v in re.findall(r'<mass value="([^"]*)"', text)]
    total = robot.total_mass() + robot.model.inertias[0].mass
    assert total == pytest.approx(math.fsum(masses), rel=1e-12, abs=1e-300)
    reference = pin.buildModelFromXML(_canonical(text))
    data = reference.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, robot.nq)
    v = rng.uniform(-1.0, 1.0, robot.nv)
    M_ref = pin.crba(reference, data, q)
    M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
    try:
        M = robot.mass_matrix(q)
        h = robot.nonlinear_effects(q, v)
        a = robot.forward_dynamics(q, v, np.zeros(robot.nv))
    except InputError:  # a typed refusal of an extreme (but accepted) model is fine
        return
    np.testing.assert_allclose(M, M_ref, rtol=1e-9, atol=1e-12 * np.abs(M_ref).max())
    np.testing.assert_allclose(
        h, pin.nonLinearEffects(reference, data, q, v), rtol=1e-9, atol=1e-9 * np.abs(h).max()
    )
    assert np.isfinite(a).all()
    for info in urdf_check.check_urdf_text(text).joints.values():
        assert info.damping >= 0 and info.friction >= 0


@settings(
    max_examples=120,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(site=st.sampled_from(SITES), value=_value)
def test_mutated_number_gives_a_correct_model_or_a_model_error(tmp_path, site, value):
    start, end = site
    text = GOOD[:start] + value + GOOD[end:]
    _check_load(_write(tmp_path, text), text)


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    sites=st.lists(st.sampled_from(SITES), min_size=2, max_size=4, unique=True),
    values=st.lists(st.one_of(_small_float, _float_token), min_size=4, max_size=4),
)
def test_several_valid_looking_numbers_change_the_model_consistently(tmp_path, sites, values):
    """Finite floats in every shape: masses, inertias and lengths that may be impossible."""
    text = GOOD
    for (start, end), value in sorted(zip(sites, values, strict=False), reverse=True):
        n = len(GOOD[start:end].split())
        text = text[:start] + " ".join([value] * n) + text[end:]
    _check_load(_write(tmp_path, text), text)


LINKS = ["base_link", "link1", "link2", "link3", "end_effector", "ghost"]


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    changes=st.lists(st.tuples(st.integers(0, 7), st.sampled_from(LINKS)), min_size=1, max_size=3),
    axis=st.sampled_from(["0 0 1", "0 0 0", "1 1 0", "0 0 -3", "1e-7 0 0"]),
)
def test_rewired_trees_give_a_valid_model_or_a_model_error(tmp_path, changes, axis):
    """Parent/child links rewired at random: a tree loads with nv = its moving joints."""
    ends = list(re.finditer(r'<(parent|child) link="([^"]*)"/>', GOOD))
    text = GOOD
    for k, link in sorted(changes, reverse=True):
        m = ends[k]
        text = text[: m.start(2)] + link + text[m.end(2) :]
        ends = list(re.finditer(r'<(parent|child) link="([^"]*)"/>', text))
    text = text.replace('<axis xyz="0 0 1"/>', f'<axis xyz="{axis}"/>', 1)
    path = _write(tmp_path, text)
    try:
        robot = puma_fuzzy.load_robot(path)
    except ModelError:
        return
    assert robot.nv == 3
    M = robot.mass_matrix(np.zeros(3))
    eig = np.linalg.eigvalsh(M)
    if eig.min() <= 1e-12 * eig.max():
        # a rewired arm can be singular at q = 0 (two axes moving the same body the same way):
        # forward dynamics then refuses when the result is not finite, never returns NaN
        try:
            a = robot.forward_dynamics(np.zeros(3), np.zeros(3), np.ones(3))
        except InputError as exc:
            assert "not finite for these inputs" in str(exc)
        else:
            assert np.isfinite(a).all()
    else:
        assert np.isfinite(robot.forward_dynamics(np.zeros(3), np.zeros(3), np.ones(3))).all()
    assert robot.total_mass() + robot.model.inertias[0].mass == pytest.approx(TOTAL_MASS)
