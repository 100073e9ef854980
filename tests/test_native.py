"""The generated dynamics against Pinocchio's Python bindings and closed forms.

``native.dynamics_for(model)`` loads the C code generated from Pinocchio's RNEA and ABA on
``casadi::SX`` for the model's structure; ``native.parameters(model)`` is the model's row of
inertial parameters, armature and gravity. The references are ``pin.rnea`` and ``pin.aba`` on
the original model (the bindings, an independent path: a dropped axis, a transposed
rotation, a lost armature or gravity would show), and, for the two joints with a free axis
(revolute and prismatic about any unit vector), the closed-form gravity torque and
acceleration of one body. Tolerance: 1e-12 of the reference's scale (measured: about 3e-14).

Also: which models are refused and why, what runs instead, pickling, and the switches (no
compiler, ``PUMA_FUZZY_NATIVE=0``). The cache's faults are in tests/test_native_cache.py.
"""

from __future__ import annotations

import pickle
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
TOL = 1e-12  # of the reference's scale, 1 + max |x|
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


# ---------------------------------------------------------------------------- helpers
class Gen:
    """A model's generated dynamics, called like Pinocchio's (one state (n,))."""

    def __init__(self, model: pin.Model):
        self.dyn = native.dynamics_for(model)
        self.p = native.parameters(model)
        self.nv = self.dyn.nv

    def rnea(self, q, v, a):
        return self.dyn.rnea(self.p, q, v, a)

    def aba(self, q, v, tau):
        return self.dyn.aba(self.p, q, v, tau)


def assert_close(got, ref, tol=TOL):
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol * (1 + np.abs(ref).max()))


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
def test_rnea_and_aba_agree_with_pinocchio(models, name):
    """rnea and aba of the generated code equal the bindings' (LOCAL and WORLD) to 1e-12."""
    model = models[name]
    assert native.unsupported_reason(model) is None
    gen = Gen(model)
    assert gen.nv == model.nv and gen.p.shape == (11 * (model.njoints - 1) + 3,)
    data = model.createData()
    for q, v, a in random_states(model, seed=len(name)):
        assert_close(gen.rnea(q, v, a), pin.rnea(model, data, q, v, a))
        local = pin.aba(model, data, q, v, a, pin.Convention.LOCAL).copy()
        world = pin.aba(model, data, q, v, a, pin.Convention.WORLD).copy()
        assert_close(gen.aba(q, v, a), local)
        assert_close(gen.aba(q, v, a), world)


def test_one_structure_serves_every_plant_of_it(models):
    """A perturbed Puma and one with armature use the Puma's library; other arms their own."""
    lib = native.dynamics_for(models["puma"])
    assert native.dynamics_for(models["puma_perturbed"]) is lib
    assert native.dynamics_for(models["puma_armature"]) is lib
    assert native.dynamics_for(models["ur5_tilted_gravity"]) is native.dynamics_for(models["ur5"])
    assert native.dynamics_for(models["ur5"]) is not lib


def test_the_variants_really_differ(models):
    """Guard: perturbation, armature and gravity each change the numbers the library returns."""
    pairs = [
        ("puma", "puma_perturbed"),
        ("puma", "puma_armature"),
        ("ur5", "ur5_tilted_gravity"),
    ]
    assert np.abs(models["puma_armature"].armature).min() > 0.1  # kg m^2
    for base, other in pairs:
        a, b = Gen(models[base]), Gen(models[other])
        for q, v, acc in random_states(models[base], seed=3, count=3):
            assert np.abs(a.rnea(q, v, acc) - b.rnea(q, v, acc)).max() > 1e-3, (base, other)
            assert np.abs(a.aba(q, v, acc) - b.aba(q, v, acc)).max() > 1e-3, (base, other)


def test_panda_finger_joints_are_prismatic_with_their_urdf_axes(panda):
    """Panda's fingers: a PY and a PrismaticUnaligned along -y, the axes of its URDF file.

    A unit force on one finger, the rest held against gravity, accelerates that finger by
    (M^-1)_jj > 0 (M positive definite, from pin.crba).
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
    gen = Gen(m)
    data = m.createData()
    q = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5, 0.01, 0.02])  # rad, m (fingers)
    z = np.zeros(m.nv)
    g = gen.rnea(q, z, z)
    U = pin.crba(m, data, q).copy()  # upper triangle only
    M_inv = np.linalg.inv(np.triu(U) + np.triu(U, 1).T)
    for j in (7, 8):
        tau = g.copy()
        tau[j] += 1.0  # N
        acc = gen.aba(q, z, tau)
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
    gen = Gen(model)
    q = rng.uniform(-1, 1, 1)
    z = np.zeros(1)
    tau_g = -body.mass * g @ u  # N
    np.testing.assert_allclose(gen.rnea(q, z, z), [tau_g], rtol=1e-13)
    tau = np.array([4.0])  # N
    expected = (tau - tau_g) / (body.mass + 0.3)
    np.testing.assert_allclose(gen.aba(q, z, tau), expected, rtol=1e-13)
    # the opposite axis flips the gravity torque: the axis really is the one given
    flipped = pin.Model()
    jid = flipped.addJoint(0, pin.JointModelPrismaticUnaligned(-u), pin.SE3.Identity(), "s")
    flipped.appendBodyToJoint(jid, body, pin.SE3.Identity())
    flipped.gravity = model.gravity
    np.testing.assert_allclose(Gen(flipped).rnea(q, z, z), [-tau_g], rtol=1e-13)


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
    gen = Gen(model)
    z = np.zeros(1)
    np.testing.assert_allclose(gen.rnea(q, z, z), [tau_g], rtol=1e-12, atol=1e-13)
    tau = np.array([2.5])  # N m
    expected = (tau - tau_g) / (u @ I_o @ u + 0.05)
    np.testing.assert_allclose(gen.aba(q, z, tau), expected, rtol=1e-12)


# ---------------------------------------------------------------------------- rows
def test_rows_of_distinct_models_keep_their_own_parameters(puma):
    """NativeRows of 4 plants (one repeated): each row's address points at its own parameters.

    Interleaved calls through the rows' addresses give each plant's own numbers: nothing
    leaks from one row to the next, whatever the order of the calls.
    """
    plants = [
        puma.perturbed(mass_scale=s, payload_mass=p)
        for s, p in ((0.7, 0.0), (1.3, 2.0), (1.0, 1.0))
    ]
    ms = [p.model for p in plants] + [plants[0].model]
    fv = np.stack([p.viscous_friction for p in plants + plants[:1]])
    rows = native.NativeRows.of(ms, fv, fv, world=True)
    assert rows.handles.shape == (4,) and rows.handles[3] == rows.handles[0]
    assert len(set(rows.handles.tolist())) == 3  # one parameter row per distinct pin.Model
    assert rows.params.shape == (3, 36) and rows.Fv.shape == (4, 3) and rows.world == 1
    stride = rows.params.shape[1] * 8
    datas = [m.createData() for m in ms]
    order = [2, 0, 3, 1, 1, 2, 0]
    for k, (q, v, a) in enumerate(random_states(puma.model, seed=5, count=len(order) * 3)):
        i = order[k % len(order)]
        row = (int(rows.handles[i]) - rows.params.ctypes.data) // stride
        np.testing.assert_array_equal(rows.params[row], native.parameters(ms[i]))
        p = rows.params[row]
        assert_close(rows.dynamics.rnea(p, q, v, a), pin.rnea(ms[i], datas[i], q, v, a))
        assert_close(rows.dynamics.aba(p, q, v, a), pin.aba(ms[i], datas[i], q, v, a))


def test_rows_of_two_structures_are_refused(puma, ur5):
    other = pf.load_puma(armature=True)
    native.NativeRows.of([puma.model, other.model], np.zeros(3), np.zeros(3), True)  # one
    moved = pin.Model(puma.model)
    moved.jointPlacements[2] = pin.SE3(np.eye(3), np.array([0.0, 0.2, 0.0]))
    with pytest.raises(ConfigurationError, match="differ in structure"):
        native.NativeRows.of([puma.model, moved], np.zeros(3), np.zeros(3), True)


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
        (pin.JointModelHZ(0.1), "JointModelHZ"),  # helical: one DoF, but not generated
    ],
)
def test_a_joint_without_generated_dynamics_is_named(joint, kind):
    model = _one_joint_model(joint, "odd")
    assert model.nq == model.nv  # Euclidean: the joint type alone is the reason
    reason = native.unsupported_reason(model)
    assert reason is not None and "'odd'" in reason and kind in reason
    with pytest.raises(
        ConfigurationError, match=f"no generated dynamics for this model: joint 'odd' is a {kind}"
    ):
        native.dynamics_for(model)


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
    assert reason == (
        f"joint {name!r} is a {kind} (generated dynamics: revolute or prismatic joints only)"
    )
    with pytest.raises(
        ConfigurationError, match=f"no generated dynamics for this model: joint '{name}'"
    ):
        native.dynamics_for(model)


def test_angular_gravity_is_refused(puma):
    m = pin.Model(puma.model)
    m.gravity = pin.Motion(np.array([0.0, 0.0, -9.81, 0.1, 0.0, 0.0]))
    assert "angular part" in native.unsupported_reason(m)


@pytest.fixture(scope="module")
def ball_robot():
    """A three-DoF arm without generated dynamics (one SphericalZYX joint: nq = nv = 3)."""
    return pf.Robot(_one_joint_model(pin.JointModelSphericalZYX(), "ball"), name="ball")


@pytest.fixture(scope="module")
def rz_robot():
    """A three-DoF arm of revolute joints (three RZ joints in a chain), for a controller."""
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


def test_a_refused_model_runs_through_pinocchio_in_the_kernel_and_says_why(ball_robot, rz_robot):
    ref = pf.QuinticTrajectory([0.0, 0.0, 0.0], [0.2, -0.1, 0.3], 0.2)
    kw = dict(dt=1e-3, t_final=0.05, **QUIET)
    why = "joint 'ball' is a JointModelSphericalZYX"
    for plant, ctrl_robot in ((ball_robot, ball_robot), (ball_robot, rz_robot)):
        res = pf.simulate(plant, pf.classical_ctc(ctrl_robot), ref, **kw)
        assert res.meta["plant_dynamics"].startswith(why)
        assert res.meta["law"] == "compiled"
        assert np.abs(res.q).max() > 1e-4  # it moved
        # the log is self-consistent: a[k] is pin.aba at (q[k], v[k], tau[k] - F(v[k]))
        k = 30
        model, data = plant.model, plant.model.createData()
        f = plant.viscous_friction * res.v[k] + plant.coulomb_friction * np.sign(res.v[k])
        a = pin.aba(model, data, res.q[k], res.v[k], res.tau[k] - f)
        np.testing.assert_allclose(res.a[k], a, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    ok = pf.simulate(rz_robot, pf.classical_ctc(rz_robot), ref, **kw)
    assert ok.meta["plant_dynamics"] == "generated" and ok.meta["method"] == "native"


# ---------------------------------------------------------------------------- pickling
def test_generated_dynamics_do_not_pickle(puma):
    with pytest.raises(TypeError, match="process-local library; pickle the pin.Model"):
        pickle.dumps(native.dynamics_for(puma.model))
    rows = native.NativeRows.of([puma.model], puma.viscous_friction, puma.coulomb_friction, True)
    with pytest.raises(TypeError, match="process-local library"):
        pickle.dumps(rows)


def test_robot_dynamics_pickle_and_rebuild_their_native_rows(puma):
    plants = [puma, puma.perturbed(mass_scale=1.4, friction_scale=0.5)]
    dyn = RobotDynamics.per_row(plants, convention="world")
    rows = dyn.native_rows()
    assert isinstance(rows, native.NativeRows)
    copy = pickle.loads(pickle.dumps(dyn))
    again = copy.native_rows()
    assert isinstance(again, native.NativeRows)
    assert again.params is not rows.params  # rebuilt, not copied
    np.testing.assert_array_equal(again.params, rows.params)
    np.testing.assert_array_equal(again.Fv, rows.Fv)
    np.testing.assert_array_equal(again.Fc, rows.Fc)
    for i, p in enumerate(plants):
        np.testing.assert_array_equal(again.params[i], native.parameters(p.model))


def test_an_unpickled_robot_runs_the_compiled_step_to_the_same_numbers(puma):
    plant = puma.perturbed(mass_scale=[1.2, 0.9, 1.1], friction_scale=1.5)
    copy = pickle.loads(pickle.dumps(plant))
    ctrl = pf.fuzzy_ctc(puma)
    a = pf.simulate(plant, ctrl, "paper", 0.1, 1e-3, **QUIET)
    b = pf.simulate(copy, pickle.loads(pickle.dumps(ctrl)), "paper", 0.1, 1e-3, **QUIET)
    assert a.meta["plant_dynamics"] == b.meta["plant_dynamics"] == "generated"
    for name in ("q", "v", "a", "tau", "Kp", "Kv"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)


# ---------------------------------------------------------------------------- switches
def test_native_off_by_environment(monkeypatch, puma):
    on = pf.simulate(puma, pf.fuzzy_ctc(puma), "paper", 0.2, 1e-3, **QUIET)
    monkeypatch.setenv("PUMA_FUZZY_NATIVE", "0")
    assert not native.available()
    assert native.status() == "native step off (PUMA_FUZZY_NATIVE=0)"
    off = pf.simulate(puma, pf.fuzzy_ctc(puma), "paper", 0.2, 1e-3, **QUIET)
    assert off.meta["plant_dynamics"] == "native step off (PUMA_FUZZY_NATIVE=0)"
    assert on.meta["plant_dynamics"] == "generated"
    # Pinocchio's bindings (a callback stage) and the generated code: one loop, same run
    for name in ("q", "v", "a", "tau", "Kp"):
        x, y = getattr(on, name), getattr(off, name)
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * np.abs(x).max(), err_msg=name)
    monkeypatch.setenv("PUMA_FUZZY_NATIVE", "1")
    assert native.available()
    assert native.status().startswith("generated dynamics ready: ")
