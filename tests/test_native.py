"""The native library of the compiled step against Pinocchio's Python bindings and closed forms.

``NativeModel(model)`` rebuilds a ``pin.Model`` from its numbers inside a small C++ library and
runs ``pinocchio::rnea`` / ``pinocchio::aba`` there. The references are ``pin.rnea`` and
``pin.aba`` on the original model (the bindings, an independent path: a dropped axis, a
transposed rotation, a lost armature or gravity would show), and, for the two joints with a
free axis (revolute and prismatic about any unit vector), the closed-form gravity torque and
acceleration of one body. Measured here: every comparison with the bindings is BITWISE
(max |difference| = 0, pin 4.1.0, g++ 12 -O3), so the tests ask for exact equality.

Also: which models the library refuses and why, what runs instead, pickling, and the switches
(no compiler, no build, ``PUMA_FUZZY_NATIVE=0``).
"""

from __future__ import annotations

import pickle
import re
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

import puma_fuzzy as pf
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.model import native
from puma_fuzzy.model.dynamics import RobotDynamics

pytestmark = pytest.mark.usefixtures("native_lib")

G0 = 9.81  # m/s^2
N_STATES = 40  # random states per model
QUIET = dict(progress=False)


# ---------------------------------------------------------------------------- models
def _inertia(rng: np.random.Generator) -> pin.Inertia:
    """A physically valid random body: mass, centre of mass, rotated principal inertia."""
    principal = rng.uniform(0.05, 0.5, 3)
    principal[2] = min(principal[2], principal[0] + principal[1] - 1e-3)  # triangle inequality
    R = Rotation.random(random_state=rng).as_matrix()
    return pin.Inertia(
        rng.uniform(0.5, 3.0), rng.uniform(-0.3, 0.3, 3), R @ np.diag(principal) @ R.T
    )


def _unit(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=3)
    return x / np.linalg.norm(x)


def every_joint_tree() -> pin.Model:
    """All eight joint types the library holds, in a branching tree, random placements.

    Parents are not a chain (joint 4 hangs on joint 1, joint 5 on the universe, ...), the
    unaligned axes are random unit vectors, armature is non-zero and gravity is not along z.
    """
    rng = np.random.default_rng(31)
    joints = [
        pin.JointModelRX(),
        pin.JointModelRY(),
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(_unit(rng)),
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelPrismaticUnaligned(_unit(rng)),
    ]
    parents = [0, 1, 2, 1, 0, 5, 3, 6]
    m = pin.Model()
    for i, (jm, parent) in enumerate(zip(joints, parents, strict=True)):
        R = Rotation.random(random_state=rng).as_matrix()
        jid = m.addJoint(parent, jm, pin.SE3(R, rng.uniform(-0.4, 0.4, 3)), f"j{i}")
        m.appendBodyToJoint(jid, _inertia(rng), pin.SE3.Identity())
    m.armature = rng.uniform(0.01, 0.2, m.nv)
    m.gravity = pin.Motion(np.array([0.7, -1.3, -9.6, 0.0, 0.0, 0.0]))
    return m


def with_gravity(model: pin.Model, g: np.ndarray) -> pin.Model:
    out = pin.Model(model)
    out.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
    return out


@pytest.fixture(scope="module")
def models(puma, ur5, panda):
    """name -> pin.Model: the robots of the project, a perturbed Puma, armature, gravity."""
    out = {
        "puma": puma.model,
        "ur5": ur5.model,
        "panda": panda.model,
        "double_pendulum": pf.load_robot("double_pendulum").model,
        "puma_perturbed": puma.perturbed(
            mass_scale=[1.3, 0.7, 1.1], inertia_scale=[0.8, 1.2, 1.4], payload_mass=2.0
        ).model,
        "puma_armature": pf.load_puma(armature=True).model,
        "ur5_tilted_gravity": with_gravity(ur5.model, np.array([1.5, -2.0, -9.5])),
        "every_joint_tree": every_joint_tree(),
    }
    return out


def random_states(model: pin.Model, seed: int, count: int = N_STATES):
    rng = np.random.default_rng(seed)
    n = model.nv
    for _ in range(count):
        yield rng.uniform(-2.5, 2.5, n), rng.uniform(-3.0, 3.0, n), rng.uniform(-20.0, 20.0, n)


# ---------------------------------------------------------------------------- against pin
MODEL_NAMES = [
    "puma",
    "ur5",
    "panda",
    "double_pendulum",
    "puma_perturbed",
    "puma_armature",
    "ur5_tilted_gravity",
    "every_joint_tree",
]


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_rnea_and_aba_are_bitwise_pinocchio(models, name):
    """rnea, aba LOCAL and aba WORLD of the rebuilt model equal the bindings' bit for bit."""
    model = models[name]
    assert native.unsupported_reason(model) is None
    nm = native.NativeModel(model)
    assert nm.nv == model.nv
    data = model.createData()
    for q, v, a in random_states(model, seed=len(name)):
        np.testing.assert_array_equal(nm.rnea(q, v, a), pin.rnea(model, data, q, v, a))
        local = pin.aba(model, data, q, v, a, pin.Convention.LOCAL).copy()
        world = pin.aba(model, data, q, v, a, pin.Convention.WORLD).copy()
        np.testing.assert_array_equal(nm.aba(q, v, a, world=False), local)
        np.testing.assert_array_equal(nm.aba(q, v, a, world=True), world)
        np.testing.assert_array_equal(nm.aba(q, v, a), world)  # WORLD is the default
        # the two conventions differ by rounding only (a transposed frame would not)
        np.testing.assert_allclose(local, world, rtol=0, atol=1e-9 * (1 + np.abs(world).max()))


def test_the_variants_really_differ(models):
    """Guard: perturbation, armature and gravity each change the numbers the library returns."""
    pairs = [
        ("puma", "puma_perturbed"),
        ("puma", "puma_armature"),
        ("ur5", "ur5_tilted_gravity"),
    ]
    assert np.abs(models["puma_armature"].armature).min() > 0.1  # kg m^2
    for base, other in pairs:
        a, b = native.NativeModel(models[base]), native.NativeModel(models[other])
        for q, v, acc in random_states(models[base], seed=3, count=3):
            assert np.abs(a.rnea(q, v, acc) - b.rnea(q, v, acc)).max() > 1e-3, (base, other)
            assert np.abs(a.aba(q, v, acc) - b.aba(q, v, acc)).max() > 1e-3, (base, other)


def test_panda_finger_joints_are_prismatic_with_their_urdf_axes(panda):
    """Panda's fingers: a PY and a PrismaticUnaligned along -y, the axes of its URDF file.

    The bitwise test above then shows the library moves them along those axes; here a unit
    force on one finger, the rest held against gravity, accelerates that finger by
    (M^-1)_jj > 0 (M positive definite) and no other finger joint's sign convention is lost.
    """
    m = panda.model
    kinds = [m.joints[j].shortname() for j in range(1, m.njoints)]
    assert kinds[-2:] == ["JointModelPY", "JointModelPrismaticUnaligned"]
    urdf = ElementTree.parse(panda.urdf_path).getroot()
    axes = {
        j.get("name"): np.array(j.find("axis").get("xyz").split(), dtype=float)
        for j in urdf.iter("joint")
        if j.get("type") == "prismatic"
    }
    np.testing.assert_array_equal(axes["panda_finger_joint1"], [0.0, 1.0, 0.0])  # PY
    np.testing.assert_array_equal(
        m.joints[m.njoints - 1].extract().axis, axes["panda_finger_joint2"]
    )
    nm = native.NativeModel(m)
    data = m.createData()
    q = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5, 0.01, 0.02])  # rad, m (fingers)
    z = np.zeros(m.nv)
    g = nm.rnea(q, z, z)
    U = pin.crba(m, data, q).copy()  # upper triangle only
    M_inv = np.linalg.inv(np.triu(U) + np.triu(U, 1).T)
    for j in (7, 8):
        tau = g.copy()
        tau[j] += 1.0  # N
        acc = nm.aba(q, z, tau)
        np.testing.assert_allclose(acc, M_inv[:, j], rtol=1e-9, atol=1e-9)
        assert acc[j] > 0.0


# ---------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_prismatic_about_any_axis_matches_the_closed_form(seed):
    r"""One body of mass m on a prismatic joint along unit u, armature J_a:

    .. math:: \tau_G = -m\,g\cdot u,\qquad \ddot x = (\tau - \tau_G)/(m + J_a)
    """
    rng = np.random.default_rng(seed)
    u = _unit(rng)
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelPrismaticUnaligned(u), pin.SE3.Identity(), "slide")
    body = _inertia(rng)
    model.appendBodyToJoint(jid, body, pin.SE3.Identity())
    model.armature = np.array([0.3])
    g = np.array([0.5, -1.0, -G0])
    model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
    nm = native.NativeModel(model)
    q = rng.uniform(-1, 1, 1)
    z = np.zeros(1)
    tau_g = -body.mass * g @ u  # N
    np.testing.assert_allclose(nm.rnea(q, z, z), [tau_g], rtol=1e-13)
    tau = np.array([4.0])  # N
    expected = (tau - tau_g) / (body.mass + 0.3)
    np.testing.assert_allclose(nm.aba(q, z, tau, world=False), expected, rtol=1e-13)
    np.testing.assert_allclose(nm.aba(q, z, tau, world=True), expected, rtol=1e-13)
    # the opposite axis flips the gravity torque: the axis really is the one given
    flipped = pin.Model()
    jid = flipped.addJoint(0, pin.JointModelPrismaticUnaligned(-u), pin.SE3.Identity(), "s")
    flipped.appendBodyToJoint(jid, body, pin.SE3.Identity())
    flipped.gravity = model.gravity
    np.testing.assert_allclose(native.NativeModel(flipped).rnea(q, z, z), [-tau_g], rtol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_revolute_about_any_axis_matches_the_closed_form(seed):
    r"""One body on a revolute joint about unit u through the origin, at angle q:

    .. math::
        c(q) = R_u(q)\,c_0,\quad \tau_G = u\cdot\big(c(q)\times(-m g)\big),\quad
        \ddot q = (\tau - \tau_G)/(u^T I_O(q) u + J_a)

    with :math:`I_O = R (I_c + m(|c_0|^2 1 - c_0 c_0^T)) R^T` (parallel axes, scipy's
    rotation, not Pinocchio's).
    """
    rng = np.random.default_rng(10 + seed)
    u = _unit(rng)
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelRevoluteUnaligned(u), pin.SE3.Identity(), "hinge")
    body = _inertia(rng)
    model.appendBodyToJoint(jid, body, pin.SE3.Identity())
    model.armature = np.array([0.05])
    g = np.array([0.0, 0.0, -G0])
    q = rng.uniform(-3, 3, 1)
    R = Rotation.from_rotvec(u * q[0]).as_matrix()
    m, c0, Ic = body.mass, np.asarray(body.lever), np.asarray(body.inertia)
    tau_g = u @ np.cross(R @ c0, -m * g)
    I_o = R @ (Ic + m * (c0 @ c0 * np.eye(3) - np.outer(c0, c0))) @ R.T
    nm = native.NativeModel(model)
    z = np.zeros(1)
    np.testing.assert_allclose(nm.rnea(q, z, z), [tau_g], rtol=1e-12, atol=1e-13)
    tau = np.array([2.5])  # N m
    expected = (tau - tau_g) / (u @ I_o @ u + 0.05)
    np.testing.assert_allclose(nm.aba(q, z, tau, world=False), expected, rtol=1e-12)
    np.testing.assert_allclose(nm.aba(q, z, tau, world=True), expected, rtol=1e-12)


# ---------------------------------------------------------------------------- rows
def test_rows_of_distinct_models_keep_their_own_parameters(puma):
    """NativeRows of 4 plants (one repeated): interleaved calls give each plant's own numbers.

    A batch's plants may share scratch memory inside the library; the numbers must not leak
    from one row to the next, whatever the order of the calls.
    """
    plants = [
        puma.perturbed(mass_scale=s, payload_mass=p)
        for s, p in ((0.7, 0.0), (1.3, 2.0), (1.0, 1.0))
    ]
    ms = [p.model for p in plants] + [plants[0].model]
    fv = np.stack([p.viscous_friction for p in plants + plants[:1]])
    rows = native.NativeRows.of(ms, fv, fv, world=True)
    assert rows.handles.shape == (4,) and rows.handles[3] == rows.handles[0]
    assert len(set(rows.handles.tolist())) == 3  # one library model per distinct pin.Model
    assert rows.Fv.shape == (4, 3) and rows.world == 1
    datas = [m.createData() for m in ms]
    order = [2, 0, 3, 1, 1, 2, 0]
    for k, (q, v, a) in enumerate(random_states(puma.model, seed=5, count=len(order) * 3)):
        i = order[k % len(order)]
        np.testing.assert_array_equal(
            rows.models[i].rnea(q, v, a), pin.rnea(ms[i], datas[i], q, v, a)
        )
        ref = pin.aba(ms[i], datas[i], q, v, a, pin.Convention.WORLD)
        np.testing.assert_array_equal(rows.models[i].aba(q, v, a), ref)


# ---------------------------------------------------------------------------- refused models
def _one_joint_model(joint: object, name: str) -> pin.Model:
    m = pin.Model()
    jid = m.addJoint(0, joint, pin.SE3.Identity(), name)
    m.appendBodyToJoint(
        jid,
        pin.Inertia(2.0, np.array([0.1, 0.2, 0.3]), np.diag([0.1, 0.2, 0.25])),
        pin.SE3.Identity(),
    )
    m.addBodyFrame(f"{name}_link", jid, pin.SE3.Identity(), 0)
    return m


@pytest.mark.parametrize(
    ("joint", "kind"),
    [
        (pin.JointModelSphericalZYX(), "JointModelSphericalZYX"),
        (pin.JointModelTranslation(), "JointModelTranslation"),
        (pin.JointModelHZ(0.1), "JointModelHZ"),  # helical: one DoF, but not in the library
    ],
)
def test_a_joint_the_library_does_not_hold_is_named(joint, kind):
    model = _one_joint_model(joint, "odd")
    assert model.nq == model.nv  # Euclidean: the joint type alone is the reason
    reason = native.unsupported_reason(model)
    assert reason is not None and "'odd'" in reason and kind in reason
    with pytest.raises(
        ConfigurationError, match=f"cannot hold this model: joint 'odd' is a {kind}"
    ):
        native.NativeModel(model)


@pytest.mark.parametrize(
    ("model", "name", "kind"),
    [
        (pin.buildSampleModelHumanoidRandom(), "root_joint", "JointModelFreeFlyer"),  # nq = nv + 1
        (_one_joint_model(pin.JointModelSpherical(), "ball"), "ball", "JointModelSpherical"),
    ],
    ids=["free_flyer", "spherical"],
)
def test_a_non_euclidean_joint_is_named(model, name, kind):
    assert model.nq != model.nv  # a quaternion in the configuration
    reason = native.unsupported_reason(model)
    assert reason == f"joint {name!r} is a {kind} (native step: revolute or prismatic only)"
    with pytest.raises(ConfigurationError, match=f"cannot hold this model: joint '{name}'"):
        native.NativeModel(model)


@pytest.fixture(scope="module")
def ball_robot():
    """A three-DoF arm the library cannot hold (one SphericalZYX joint: nq = nv = 3)."""
    return pf.Robot(_one_joint_model(pin.JointModelSphericalZYX(), "ball"), name="ball")


@pytest.fixture(scope="module")
def rz_robot():
    """A three-DoF arm the library holds (three RZ joints in a chain), for a controller."""
    m = pin.Model()
    parent = 0
    for i in range(3):
        parent = m.addJoint(
            parent, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.3, 0, 0])), f"z{i}"
        )
        m.appendBodyToJoint(
            parent,
            pin.Inertia(1.0, np.array([0.1, 0.0, 0.0]), np.diag([0.01] * 3)),
            pin.SE3.Identity(),
        )
    m.addBodyFrame("tip", parent, pin.SE3.Identity(), 0)
    return pf.Robot(m, name="rz3")


def test_a_refused_model_runs_the_python_loop_and_compiled_says_why(ball_robot, rz_robot):
    ref = pf.QuinticTrajectory([0.0, 0.0, 0.0], [0.2, -0.1, 0.3], 0.2)
    kw = dict(dt=1e-3, t_final=0.05, **QUIET)
    for plant, ctrl_robot, prefix in (
        (ball_robot, ball_robot, "controller model"),  # the controller's model is asked first
        (ball_robot, rz_robot, "plant"),
    ):
        ctrl = pf.classical_ctc(ctrl_robot)
        auto = pf.simulate(plant, ctrl, ref, **kw)
        why = f"{prefix}: joint 'ball' is a JointModelSphericalZYX"
        assert auto.meta["engine"].startswith(f"python ({why}")
        python = pf.simulate(plant, ctrl, ref, engine="python", **kw)
        np.testing.assert_array_equal(auto.q, python.q)
        assert np.abs(auto.q).max() > 1e-4  # it moved
        with pytest.raises(ConfigurationError, match=f"does not apply to this run: {why}"):
            pf.simulate(plant, ctrl, ref, engine="compiled", **kw)
    # the library holds the controller's arm: that run is compiled
    ok = pf.simulate(rz_robot, pf.classical_ctc(rz_robot), ref, **kw)
    assert ok.meta["engine"] == "compiled" and ok.meta["method"] == "native"


# ---------------------------------------------------------------------------- pickling
def test_a_native_model_does_not_pickle(puma):
    nm = native.NativeModel(puma.model)
    with pytest.raises(TypeError, match="process-local handle; pickle the pin.Model"):
        pickle.dumps(nm)
    rows = native.NativeRows.of([puma.model], puma.viscous_friction, puma.coulomb_friction, True)
    with pytest.raises(TypeError, match="process-local handle"):
        pickle.dumps(rows)


def test_robot_dynamics_pickle_and_rebuild_their_native_rows(puma):
    plants = [puma, puma.perturbed(mass_scale=1.4, friction_scale=0.5)]
    dyn = RobotDynamics.per_row(plants, convention="world")
    rows = dyn.native_rows()
    assert isinstance(rows, native.NativeRows)
    copy = pickle.loads(pickle.dumps(dyn))
    again = copy.native_rows()
    assert isinstance(again, native.NativeRows)
    assert not set(again.handles.tolist()) & set(rows.handles.tolist())  # rebuilt, not copied
    np.testing.assert_array_equal(again.Fv, rows.Fv)
    np.testing.assert_array_equal(again.Fc, rows.Fc)
    assert again.world == 1
    for i, p in enumerate(plants):
        data = p.model.createData()
        for q, v, a in random_states(p.model, seed=20 + i, count=5):
            np.testing.assert_array_equal(
                again.models[i].rnea(q, v, a), pin.rnea(p.model, data, q, v, a)
            )
            np.testing.assert_array_equal(
                again.models[i].aba(q, v, a), pin.aba(p.model, data, q, v, a, pin.Convention.WORLD)
            )


def test_an_unpickled_robot_runs_the_compiled_step_to_the_same_numbers(puma):
    plant = puma.perturbed(mass_scale=[1.2, 0.9, 1.1], friction_scale=1.5)
    copy = pickle.loads(pickle.dumps(plant))
    ctrl = pf.fuzzy_ctc(puma)
    a = pf.simulate(plant, ctrl, "paper", 0.1, 1e-3, engine="compiled", **QUIET)
    b = pf.simulate(
        copy, pickle.loads(pickle.dumps(ctrl)), "paper", 0.1, 1e-3, engine="compiled", **QUIET
    )
    for name in ("q", "v", "a", "tau", "Kp", "Kv"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)


# ---------------------------------------------------------------------------- switches
@pytest.fixture
def fresh_library_state(monkeypatch):
    """An empty cache of the loaded library for one test (the session's is restored after)."""
    monkeypatch.setattr(native, "_LOADED", {})
    return monkeypatch


def _assert_python_with_reason(robot, reason):
    ctrl = pf.classical_ctc(robot)
    res = pf.simulate(robot, ctrl, "paper", 0.02, 1e-3, **QUIET)
    assert res.meta["engine"] == f"python ({reason})"
    with pytest.raises(ConfigurationError, match="engine='compiled' does not apply"):
        pf.simulate(robot, ctrl, "paper", 0.02, 1e-3, engine="compiled", **QUIET)


def test_build_without_a_compiler_names_it(fresh_library_state, tmp_path, puma):
    mp = fresh_library_state
    missing = tmp_path / "no-such-c++"
    mp.setenv("CXX", str(missing))
    mp.setenv("PUMA_FUZZY_CACHE_DIR", str(tmp_path / "cache"))
    mp.delenv("PUMA_FUZZY_NATIVE", raising=False)
    with pytest.raises(
        native.NativeBuildError, match=re.escape(f"compiler '{missing}' does not run")
    ):
        native.build()
    assert isinstance(native.NativeBuildError("x"), ConfigurationError)
    assert not native.available()
    assert native.library() is None
    status = native.status()
    assert status.startswith("native step unavailable") and str(missing) in status
    with pytest.raises(ConfigurationError, match="native step unavailable"):
        native.NativeModel(puma.model)
    _assert_python_with_reason(puma, status)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").glob("*.so"))


def test_an_empty_cache_is_not_built_and_says_how_to_build(fresh_library_state, tmp_path, puma):
    mp = fresh_library_state
    mp.setenv("PUMA_FUZZY_CACHE_DIR", str(tmp_path))
    mp.delenv("PUMA_FUZZY_NATIVE", raising=False)
    assert not native.available()
    status = native.status()
    assert status.startswith("native step not built; run `puma-fuzzy build-native`")
    assert str(tmp_path) in status and str(native.library_path()) in status
    _assert_python_with_reason(puma, status)


def test_native_off_by_environment(fresh_library_state, puma):
    mp = fresh_library_state
    mp.setenv("PUMA_FUZZY_NATIVE", "0")
    assert not native.available() and native.library() is None
    assert native.status() == "native step off (PUMA_FUZZY_NATIVE=0)"
    with pytest.raises(ConfigurationError, match="PUMA_FUZZY_NATIVE=0"):
        native.NativeModel(puma.model)
    _assert_python_with_reason(puma, "native step off (PUMA_FUZZY_NATIVE=0)")
    mp.setenv("PUMA_FUZZY_NATIVE", "1")
    assert native.available()  # the built library is found again
    assert native.status().startswith("native step built: ")
