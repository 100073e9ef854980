"""Every joint type Pinocchio's URDF parser makes: loaded and simulated, or refused by name.

Random chains of 1..8 revolute / prismatic / continuous joints with fixed links between them
(hypothesis) are loaded with ``load_robot`` and checked against Pinocchio's own model of the
same file: its ABA and RNEA (continuous joints there are ``JointModelRUB*`` with the
configuration (cos q, sin q)), its ``integrate`` for the simulated steps. Floating, planar and
mimic joints are refused with :class:`~puma_fuzzy.errors.UnsupportedJointError`.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import puma_fuzzy as pf
from puma_fuzzy.errors import ModelError, UnsupportedJointError
from puma_fuzzy.sim.trajectory import CallableTrajectory

# ---------------------------------------------------------------------------- generator

_num = st.floats(-0.5, 0.5, allow_nan=False).map(lambda x: round(x, 6))
_angle = st.floats(-math.pi, math.pi, allow_nan=False).map(lambda x: round(x, 6))


def _fmt(xs: list[float]) -> str:
    return " ".join(repr(float(x)) for x in xs)


@st.composite
def _link(draw: st.DrawFn, name: str) -> str:
    """A link with a physically valid inertia: a solid box of random size, mass, pose."""
    m = draw(st.floats(0.1, 10.0).map(lambda x: round(x, 4)))
    a, b, c = (draw(st.floats(0.05, 1.0).map(lambda x: round(x, 4))) for _ in range(3))
    ixx, iyy, izz = m * (b * b + c * c) / 12, m * (a * a + c * c) / 12, m * (a * a + b * b) / 12
    xyz = [draw(_num) for _ in range(3)]
    rpy = [draw(_angle) for _ in range(3)]
    return (
        f'<link name="{name}"><inertial><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
        f'<mass value="{m!r}"/><inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" '
        f'izz="{izz!r}"/></inertial></link>'
    )


@st.composite
def urdf_chains(draw: st.DrawFn) -> tuple[str, list[str]]:
    """(URDF text, joint types) of a chain of 1..8 moving joints, fixed links in between."""
    n = draw(st.integers(1, 8))
    types = [draw(st.sampled_from(("revolute", "prismatic", "continuous"))) for _ in range(n)]
    parts = ['<robot name="gen"><link name="base"/>']
    parent = "base"
    for i, jtype in enumerate(types):
        if draw(st.booleans()):  # a fixed link in between (merged into the parent's body)
            parts.append(draw(_link(f"fixed{i}")))
            xyz = [draw(_num) for _ in range(3)]
            rpy = [draw(_angle) for _ in range(3)]
            parts.append(
                f'<joint name="fix{i}" type="fixed"><parent link="{parent}"/>'
                f'<child link="fixed{i}"/><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/></joint>'
            )
            parent = f"fixed{i}"
        parts.append(draw(_link(f"l{i}")))
        axis = [draw(st.floats(-1, 1).map(lambda x: round(x, 3))) for _ in range(3)]
        if max(abs(x) for x in axis) < 0.1:
            axis[i % 3] = 1.0
        xyz = [draw(_num) for _ in range(3)]
        rpy = [draw(_angle) for _ in range(3)]
        if jtype == "continuous":
            limit = '<limit effort="50" velocity="10"/>' if draw(st.booleans()) else ""
        else:
            limit = '<limit lower="-2" upper="2" effort="50" velocity="10"/>'
        damping = draw(st.sampled_from(("", '<dynamics damping="0.5" friction="0.2"/>')))
        parts.append(
            f'<joint name="j{i}" type="{jtype}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><axis xyz="{_fmt(axis)}"/>'
            f"{limit}{damping}</joint>"
        )
        parent = f"l{i}"
    parts.append("</robot>")
    return "".join(parts), types


def _write(text: str) -> Path:
    path = Path(tempfile.mkdtemp()) / "robot.urdf"
    path.write_text(text)
    return path


def _load(text: str) -> pf.Robot:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "gen.urdf"
        path.write_text(text)
        return pf.load_robot(path)


def _sine(n: int, amp: float) -> CallableTrajectory:
    """q_d = amp sin t on every joint (rad or m)."""
    one = np.ones(n)
    return CallableTrajectory(
        lambda t: (amp * np.sin(t) * one, amp * np.cos(t) * one, -amp * np.sin(t) * one), n
    )


def _pin_q(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Configuration of Pinocchio's own model for our coordinates (continuous: cos, sin)."""
    out = []
    for j in range(1, model.njoints):
        x = float(q[model.idx_vs[j]])
        out.extend([math.cos(x), math.sin(x)] if model.nqs[j] == 2 else [x])
    return np.array(out)


# ---------------------------------------------------------------------------- properties


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(urdf_chains(), st.integers(0, 2**32 - 1))
def test_generated_chains_match_pinocchios_own_model(chain, seed):
    text, types = chain
    robot = _load(text)
    ref = pin.buildModelFromXML(text)  # continuous joints: JointModelRUB*, nq = nv + count
    data = ref.createData()
    n = len(types)
    assert robot.nq == robot.nv == ref.nv == n
    assert ref.nq == n + types.count("continuous")
    for j, jtype in enumerate(types):
        unbounded = jtype == "continuous"
        assert np.isinf(robot.q_min[j]) == unbounded and np.isinf(robot.q_max[j]) == unbounded
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q = rng.uniform(-2 * math.pi, 2 * math.pi, n)  # beyond +-pi: angles are unwrapped
        v, tau, a = rng.normal(size=(3, n))
        want_a = pin.aba(ref, data, _pin_q(ref, q), v, tau)
        got_a = robot.forward_dynamics(q, v, tau, friction=False)
        np.testing.assert_allclose(got_a, want_a, rtol=1e-9, atol=1e-9 * np.abs(want_a).max())
        want_tau = pin.rnea(ref, data, _pin_q(ref, q), v, a)
        got_tau = robot.inverse_dynamics(q, v, a, friction=False)
        scale = np.abs(want_tau).max()
        np.testing.assert_allclose(got_tau, want_tau, rtol=1e-12, atol=1e-12 * scale)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(urdf_chains(), st.sampled_from(("ctc", "fuzzy", "pd")))
def test_generated_chains_simulate_as_pinocchio_says(chain, kind):
    """Each logged step: a = ABA of Pinocchio's model, q_{k+1} = integrate(q_k, dt v_{k+1})."""
    text, types = chain
    robot = _load(text)
    ref = pin.buildModelFromXML(text)
    data = ref.createData()
    n = len(types)
    make = {"ctc": pf.classical_ctc, "fuzzy": pf.fuzzy_ctc, "pd": pf.pd_gravity}[kind]
    traj = _sine(n, 0.3)
    dt = 1e-3
    # Pinocchio's bindings as the dynamics stage: generated code would build one library per
    # random structure
    with mock.patch.dict(os.environ, {"PUMA_FUZZY_NATIVE": "0"}):
        res = pf.simulate(robot, make(robot), traj, t_final=0.02, dt=dt, divergence_limit=1e8)
    assert res.meta["plant_dynamics"] == "native step off (PUMA_FUZZY_NATIVE=0)"
    assert res.q.shape == (21, n)
    for k in range(res.t.size - 1):
        tau = res.tau[k] - robot.friction(res.v[k])
        want = pin.aba(ref, data, _pin_q(ref, res.q[k]), res.v[k], tau)
        np.testing.assert_allclose(res.a[k], want, rtol=1e-8, atol=1e-8 * np.abs(want).max())
        q_next = pin.integrate(ref, _pin_q(ref, res.q[k]), dt * res.v[k + 1])
        np.testing.assert_allclose(_pin_q(ref, res.q[k + 1]), q_next, rtol=0, atol=1e-12)
    metrics = pf.compute_metrics(res)
    assert metrics.rms_error.shape == (n,) and np.isfinite(metrics.rms_error).all()


# ---------------------------------------------------------------------------- one joint

_PENDULUM = """<robot name="pendulum"><link name="base"/>
<link name="bob"><inertial><origin xyz="0 0 -0.5"/><mass value="1"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
<joint name="swing" type="{type}"><parent link="base"/><child link="bob"/>
<axis xyz="0 1 0"/>{limit}</joint></robot>"""


def _pendulum(jtype: str, limit: str = '<limit lower="-3" upper="3" effort="20" velocity="30"/>'):
    return _PENDULUM.format(type=jtype, limit=limit)


@pytest.mark.parametrize("jtype", ["revolute", "prismatic", "continuous"])
def test_a_one_joint_robot_loads_and_runs_every_controller_and_the_batch(jtype):
    limit = '<limit effort="20" velocity="30"/>' if jtype == "continuous" else None
    robot = _load(_pendulum(jtype, limit) if limit else _pendulum(jtype))
    assert robot.nq == robot.nv == 1 and robot.joint_names == ("swing",)
    traj = _sine(1, 1.0)
    for make in (pf.classical_ctc, pf.fuzzy_ctc, pf.pd_gravity):
        res = pf.simulate(robot, make(robot), traj, t_final=0.2, dt=1e-3)
        assert np.isfinite(pf.compute_metrics(res).rms_error).all()
    plants = [robot.perturbed(mass_scale=s) for s in (0.8, 1.0, 1.2)]
    batch = pf.simulate_batch(plants, pf.classical_ctc(robot), traj, t_final=0.2, dt=1e-3)
    assert batch.metrics["rms_error"].shape == (3, 1)
    assert robot.mass_matrix([0.0]).shape == (1, 1)
    assert robot.frame_position([0.3]).shape == (3,)


def test_a_continuous_joint_passes_the_wrap_angle_unwrapped():
    """A pendulum spun from the bottom goes over the top: q grows through pi, 2 pi smoothly."""
    text = _pendulum("continuous", '<limit effort="20" velocity="30"/>')
    robot = _load(text)
    ref = pin.buildModelFromXML(text)
    assert ref.joints[1].shortname().startswith("JointModelRUB")  # Pinocchio's own: (cos, sin)
    data = ref.createData()
    for theta in np.linspace(-7.0, 7.0, 15):  # our angle vs Pinocchio's (cos, sin) model
        q_rub = np.array([math.cos(theta), math.sin(theta)])
        v, tau = np.array([1.3]), np.array([0.4])
        np.testing.assert_allclose(
            robot.forward_dynamics([theta], v, tau, friction=False),
            pin.aba(ref, data, q_rub, v, tau),
            rtol=1e-12,
            atol=1e-12,
        )
        np.testing.assert_allclose(
            robot.inverse_dynamics([theta], v, tau, friction=False),
            pin.rnea(ref, data, q_rub, v, tau),
            rtol=1e-12,
            atol=1e-12,
        )
    # tracking a ramp through +-pi: the error stays small (no 2 pi jump) and q passes 2 pi
    traj = CallableTrajectory(lambda t: (np.array([3.0 * t]), np.array([3.0]), np.array([0.0])), 1)
    res = pf.simulate(robot, pf.classical_ctc(robot), traj, t_final=3.0, dt=1e-3)
    assert res.q[-1, 0] > 2 * math.pi
    assert np.abs(np.diff(res.q[:, 0])).max() < 0.01  # smooth: no jump at the wrap angle
    assert np.abs(res.e[res.t > 0.5]).max() < 1e-3
    assert np.isfinite(pf.compute_metrics(res).settling_time).all()


# ---------------------------------------------------------------------------- refused


@pytest.mark.parametrize("jtype", ["floating", "planar"])
def test_floating_and_planar_joints_are_refused_naming_the_joint_and_the_fix(jtype):
    text = _pendulum(jtype, "").replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 1"/>')
    want = f"joint 'swing' is {jtype}.*type=\"fixed\""
    with pytest.raises(UnsupportedJointError, match=want) as err:
        _load(text)
    assert err.value.element == "swing" and err.value.joint_type == jtype
    assert isinstance(err.value, ModelError) and isinstance(err.value, ValueError)


def test_a_mimic_joint_is_refused_naming_both_joints():
    text = _pendulum("revolute").replace(
        "</robot>",
        '<link name="bob2"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" '
        'iyy="0.01" iyz="0" izz="0.01"/></inertial></link><joint name="follower" '
        'type="revolute"><parent link="bob"/><child link="bob2"/><axis xyz="0 1 0"/>'
        '<limit lower="-3" upper="3" effort="20" velocity="30"/><mimic joint="swing" '
        'multiplier="2"/></joint></robot>',
    )
    with pytest.raises(
        UnsupportedJointError, match="joint 'follower' mimics joint 'swing'.*mimic='independent'"
    ):
        _load(text)
    with tempfile.TemporaryDirectory() as d:  # asked for: simulated as an independent joint
        path = Path(d) / "mimic.urdf"
        path.write_text(text)
        robot = pf.load_robot(path, mimic="independent")
    assert robot.joint_names == ("swing", "follower")
    with pytest.raises(ModelError, match="mimic='lock'; expected one of"):
        pf.load_robot(_write(text), mimic="lock")


def test_panda_is_refused_by_default_for_its_mimic_finger():
    with pytest.raises(
        UnsupportedJointError, match="'panda_finger_joint2' mimics joint 'panda_finger_joint1'"
    ):
        pf.load_robot("panda")


def test_a_pinocchio_model_whose_configuration_is_not_its_coordinates_is_refused():
    rub = pin.buildModelFromXML(_pendulum("continuous", '<limit effort="20" velocity="30"/>'))
    want = "joint 'swing' is a JointModelRUBY.*load_robot"
    with pytest.raises(UnsupportedJointError, match=want):
        pf.Robot(rub)
    free = pin.buildSampleModelHumanoidRandom()
    with pytest.raises(UnsupportedJointError, match="joint 'root_joint' is a JointModelFreeFlyer"):
        pf.Robot(free)


def test_unsupported_joint_error_pickles_whole():
    import pickle

    err = UnsupportedJointError("msg", element="j", joint_type="planar")
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.element, back.joint_type) == ("msg", "j", "planar")


def test_a_continuous_joint_robot_through_monte_carlo_and_the_viewer(tmp_path):
    """The rest of the pipeline on a one-joint continuous robot: Monte Carlo, HTML export."""
    from puma_fuzzy.studies.uncertainty import PlantUncertainty, Uniform
    from puma_fuzzy.viz import viewer as V

    text = _pendulum("continuous", '<limit effort="20" velocity="30"/>').replace(
        '<link name="bob">',
        '<link name="bob"><visual><origin xyz="0 0 -0.5"/><geometry><sphere radius="0.05"/>'
        "</geometry></visual>",
    )
    robot = _load(text)
    traj = CallableTrajectory(lambda t: (np.array([4.0 * t]), np.array([4.0]), np.array([0.0])), 1)
    unc = PlantUncertainty(mass_scale=Uniform(0.8, 1.2))
    mc = pf.monte_carlo(
        robot, pf.fuzzy_ctc(robot), traj, 1.0, 1e-3, unc, 4, 0, progress=False, transient=0.5
    )
    assert mc.batch.n_plants == 4 and np.isfinite(mc.batch.metrics["rms_error"]).all()
    assert mc.batch.q[-1, :, 0].min() > math.pi  # past the wrap angle, unwrapped
    res = pf.simulate(robot, pf.classical_ctc(robot), traj, t_final=1.0, dt=1e-3)
    path = V.export_html(res, tmp_path / "spin.html", robot, fps=10.0)
    assert path.stat().st_size > 10_000


def test_example_robot_datas_continuous_double_pendulum_loads_unbounded():
    robot = pf.load_robot("double_pendulum_continuous")
    ref = robot_loaders()["double_pendulum_continuous"]().robot.model
    assert [ref.joints[j].shortname() for j in (1, 2)] == ["JointModelRUBX"] * 2
    assert robot.nq == robot.nv == 2 and np.isinf(robot.q_min).all()
    assert robot.visual_model is not None and robot.visual_model.ngeoms > 0
    data = ref.createData()
    q, v, tau = np.array([2.5, -4.0]), np.array([0.3, -1.0]), np.array([0.1, 0.2])
    np.testing.assert_allclose(
        robot.forward_dynamics(q, v, tau, friction=False),
        pin.aba(ref, data, _pin_q(ref, q), v, tau),
        rtol=1e-12,
        atol=1e-12,
    )


def robot_loaders():
    from example_robot_data import robots_loader

    return robots_loader.ROBOTS
