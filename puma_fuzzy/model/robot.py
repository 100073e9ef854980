"""A URDF robot with its joint-space dynamics, computed by Pinocchio, plus joint friction.

Equation of motion (SI units: rad, rad/s, N m):

    tau = M(q) a + C(q, v) v + G(q) + F(v),      F(v) = Fv v + Fc sign(v)

M, C v + G (= h), G come from Pinocchio (CRBA, RNEA, ABA). Pinocchio reads the URDF's
``<dynamics damping= friction=>`` into ``model.damping``/``model.friction`` but never applies
them; :class:`Robot` applies F(v) itself. A smooth variant ``Fc tanh(v / v_s)`` is chosen per
Robot with ``friction_model="tanh"`` and ``friction_velocity_scale=v_s`` (rad/s).

Input range: the validated methods accept finite q, v, a, tau with every entry of magnitude
<= :data:`STATE_LIMIT` (1e50, SI units) and raise :class:`~puma_fuzzy.errors.InputError`
beyond it. With the URDF check's bound on lengths, masses and inertias (<= 1e12,
:data:`~puma_fuzzy.model.urdf_check.MAX_MAGNITUDE`) the largest term, about
m (l + q)^2 v^2 <= 1e12 * 1e100 * 1e100, stays far below the double range (1.8e308). As a
backstop, a non-finite result (a model built another way, a singular M(q) in
:meth:`Robot.forward_dynamics`) raises InputError naming the input of largest magnitude;
no validated method returns NaN or inf.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .._validation import finite_array, per_joint, state_array
from ..errors import InputError, ModelError, UnsupportedJointError
from .friction import FRICTION_MODELS, JointFriction
from .urdf_check import (
    MAX_DOF,
    MAX_JOINTS,
    MAX_LINKS,
    MAX_MAGNITUDE,
    UrdfSummary,
    check_supported_joints,
    check_urdf_file,
    unbounded_limits,
    unbounded_revolute_text,
    verify_model,
)

#: example-robot-data names tested with this toolkit (any name of its loaders also works).
EXAMPLE_ROBOTS = ("ur5", "panda", "double_pendulum")


#: Largest magnitude of any entry of q (rad or m), v (rad/s, m/s), a (rad/s^2) and tau
#: (N m, N) accepted by the validated dynamics methods (see the module docstring).
STATE_LIMIT = 1e50


_READONLY = ("viscous_friction", "coulomb_friction", "q_min", "q_max", "v_max", "tau_max")


def _readonly(x: Any) -> np.ndarray:
    arr = np.array(x, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def check_coordinates(model: pin.Model) -> None:
    """Raise UnsupportedJointError for a joint whose configuration is not its coordinates.

    The toolkit integrates q' = v and forms errors q_d - q on vectors: every joint needs
    nq = nv (revolute, prismatic, helical, Euclidean multi-DoF joints). A free flyer, a
    quaternion spherical joint, a planar joint or Pinocchio's (cos, sin) continuous joint
    (``JointModelRUB*``) is refused, naming the joint.
    """
    for j in range(1, model.njoints):
        nq, nv = int(model.nqs[j]), int(model.nvs[j])
        if nq != nv:
            kind = model.joints[j].shortname()
            name = model.names[j]
            fix = (
                "load the URDF with puma_fuzzy.load_robot, which models a continuous joint as "
                "an unbounded revolute joint (the angle itself as its coordinate)"
                if kind.startswith("JointModelRUB")
                else 'make it type="fixed" in the URDF (lock it) or load a fixed-base model'
            )
            raise UnsupportedJointError(
                f"joint '{name}' is a {kind} (nq={nq}, nv={nv}): the toolkit simulates joints "
                f"whose configuration is their coordinates (nq = nv); {fix}",
                element=name,
                joint_type=kind,
            )


class Robot:
    """Rigid-body model (Pinocchio) + joint friction + limits of one robot.

    Attributes:
        model, visual_model, collision_model: Pinocchio model and geometry models (or None).
        name, urdf_path: robot name and URDF source (None when built from text).
        nq, nv: configuration and velocity dimensions.
        joint_names: moving joints in velocity order.
        q_min, q_max: position limits, shape (nq,), rad (inf where the URDF gives none).
        v_max, tau_max: velocity (rad/s) and effort (N m) limits, shape (nv,).
        viscous_friction, coulomb_friction: Fv (N m s/rad), Fc (N m), shape (nv,).
        friction_model: "sign" (Fc sign(v)) or "tanh" (Fc tanh(v / friction_velocity_scale)).
        end_effector_frame: name of the frame used by :meth:`frame_position` by default.
        parameters: the Puma600Parameters it was generated from (None for other robots).

    Methods accept one state (shape (n,)) or a batch (B, n); the batch results stack along
    the first axis. Arrays returned are new (never views of internal buffers).

    """

    def __init__(
        self,
        model: pin.Model,
        visual_model: pin.GeometryModel | None = None,
        collision_model: pin.GeometryModel | None = None,
        *,
        name: str | None = None,
        urdf_path: str | Path | None = None,
        viscous_friction: Any = None,
        coulomb_friction: Any = None,
        q_min: Any = None,
        q_max: Any = None,
        v_max: Any = None,
        tau_max: Any = None,
        end_effector_frame: str | None = None,
        friction_model: str = "sign",
        friction_velocity_scale: float = 0.01,
        parameters: Any = None,
    ):
        if friction_model not in FRICTION_MODELS:
            raise InputError(
                f"friction_model={friction_model!r}; expected one of {FRICTION_MODELS}"
            )
        scale = float(friction_velocity_scale)
        if not (math.isfinite(scale) and scale > 0):
            raise InputError(
                f"friction_velocity_scale={friction_velocity_scale!r} rad/s must be finite and > 0"
            )
        check_coordinates(model)
        self.model = model
        self.visual_model = visual_model
        self.collision_model = collision_model
        self.name = name if name is not None else model.name
        self.urdf_path = Path(urdf_path) if urdf_path is not None else None
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        self.joint_names = tuple(model.names[i] for i in range(1, model.njoints))
        nv, nq = self.nv, self.nq
        fv = model.damping if viscous_friction is None else viscous_friction
        fc = model.friction if coulomb_friction is None else coulomb_friction
        self.viscous_friction = _readonly(per_joint("viscous_friction", fv, nv, nonnegative=True))
        self.coulomb_friction = _readonly(per_joint("coulomb_friction", fc, nv, nonnegative=True))
        self.q_min = _readonly(model.lowerPositionLimit if q_min is None else q_min)
        self.q_max = _readonly(model.upperPositionLimit if q_max is None else q_max)
        self.v_max = _readonly(model.velocityLimit if v_max is None else v_max)
        self.tau_max = _readonly(model.effortLimit if tau_max is None else tau_max)
        for label, arr, n in (
            ("q_min", self.q_min, nq),
            ("q_max", self.q_max, nq),
            ("v_max", self.v_max, nv),
            ("tau_max", self.tau_max, nv),
        ):
            if arr.shape != (n,):
                raise InputError(f"{label} must have shape ({n},); got {arr.shape}")
        self.friction_model = friction_model
        self.friction_velocity_scale = scale
        if end_effector_frame is None:
            bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            end_effector_frame = bodies[-1] if bodies else model.frames[-1].name
        self._frame_id(end_effector_frame)
        self.end_effector_frame = end_effector_frame
        self.parameters = parameters
        self._pin_data: Any = None  # made on first use (50 kB for the Puma): see _data
        self._fv = np.array(self.viscous_friction)
        self._fc = np.array(self.coulomb_friction)
        self._friction_law = JointFriction(self._fv, self._fc, friction_model, scale)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the pin.Data workspace (about 89 kB for the Puma); see __setstate__."""
        state = dict(self.__dict__)
        state["_pin_data"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore the attributes (the pin.Model pickles exactly) and a fresh workspace."""
        self.__dict__.update(state)
        for name in _READONLY:  # numpy unpickles arrays writeable
            self.__dict__[name] = _readonly(state[name])
        self.__dict__.setdefault("_pin_data", None)

    @property
    def _data(self) -> Any:
        """Pinocchio's workspace, made on first use.

        A plant of a batch never calls it (the batch has its own stacked models), so
        20,000 Monte Carlo plants do not hold 20,000 workspaces (about 50 kB each for the Puma).
        """
        if self._pin_data is None:
            self._pin_data = self.model.createData()
        return self._pin_data

    def __repr__(self) -> str:
        return (
            f"Robot(name={self.name!r}, nq={self.nq}, nv={self.nv}, "
            f"joints={list(self.joint_names)}, friction_model={self.friction_model!r})"
        )

    # ------------------------------------------------------------------ unchecked fast paths

    def _rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """M(q) a + C(q, v) v + G(q) (no friction, no validation; float64 (n,) arrays)."""
        return pin.rnea(self.model, self._data, q, v, a)

    def _aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """M(q)^-1 (tau - C(q, v) v - G(q)) (no friction, no validation)."""
        return pin.aba(self.model, self._data, q, v, tau)

    def _friction(self, v: np.ndarray) -> np.ndarray:
        """F(v) = Fv v + Fc sign(v) (or Fc tanh(v / v_s)), no validation (model/friction.py)."""
        return self._friction_law(v)

    # ------------------------------------------------------------------ validation helpers

    def _states(self, **arrays: tuple[Any, int]) -> tuple[int | None, list[np.ndarray]]:
        """Validate named arrays; return (batch size or None, arrays as (B, n) or (n,))."""
        checked = [state_array(name, x, n) for name, (x, n) in arrays.items()]
        for name, arr in zip(arrays, checked, strict=True):
            if arr.size and np.abs(arr).max() > STATE_LIMIT:
                index = np.unravel_index(int(np.abs(arr).argmax()), arr.shape)
                where = index[0] if len(index) == 1 else tuple(int(i) for i in index)
                raise InputError(
                    f"{name} = {float(arr[index])!r} at index {where} exceeds |{name}| <= "
                    f"{STATE_LIMIT:g} (puma_fuzzy.model.robot.STATE_LIMIT, SI units); "
                    "dynamics that large overflow a double: scale the input down"
                )
        batch = {arr.shape[0] for arr in checked if arr.ndim == 2}
        if len(batch) > 1:
            shapes = {name: arr.shape for name, arr in zip(arrays, checked, strict=True)}
            raise InputError(f"batch sizes differ: {shapes}; give every argument the same B")
        if not batch:
            return None, checked
        b = batch.pop()
        return b, [
            arr if arr.ndim == 2 else np.broadcast_to(arr, (b, arr.shape[0])) for arr in checked
        ]

    def _map(
        self, fn: Callable[..., np.ndarray], batch: int | None, arrays: list[np.ndarray]
    ) -> np.ndarray:
        if batch is None:
            return np.array(fn(*arrays))
        return (
            np.stack([np.array(fn(*row)) for row in zip(*arrays, strict=True)])
            if batch
            else np.empty((0,) + np.shape(fn(*[np.zeros(a.shape[1]) for a in arrays])))
        )

    @staticmethod
    def _finite(method: str, out: np.ndarray, **inputs: np.ndarray) -> np.ndarray:
        """Return ``out`` if finite, else raise InputError naming the largest input."""
        if np.isfinite(out).all():
            return out
        sizes = {k: float(np.abs(v).max()) if v.size else 0.0 for k, v in inputs.items()}
        worst = max(sizes, key=lambda k: sizes[k])
        shown = ", ".join(f"max |{k}| = {v:.3g}" for k, v in sizes.items())
        raise InputError(
            f"{method}({', '.join(inputs)}) is not finite for these inputs ({shown}); the "
            f"largest is {worst}: values that large overflow this model's dynamics (or M(q) "
            f"is singular there); scale {worst} down"
        )

    def _frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ModelError(
                f"frame {frame!r} is not in model {self.model.name!r}; frames: "
                f"{', '.join(names[-8:])}{' (last 8 shown)' if len(names) > 8 else ''}",
                element=frame,
            )
        return int(self.model.getFrameId(frame))

    # ------------------------------------------------------------------ dynamics terms

    def mass_matrix(self, q: Any) -> np.ndarray:
        """Joint-space inertia M(q) (CRBA, symmetrised), shape (nv, nv) or (B, nv, nv), kg m^2."""
        batch, arrays = self._states(q=(q, self.nq))

        def one(qi: np.ndarray) -> np.ndarray:
            M = pin.crba(self.model, self._data, qi)
            return np.triu(M) + np.triu(M, 1).T

        return self._finite("mass_matrix", self._map(one, batch, arrays), q=arrays[0])

    def nonlinear_effects(self, q: Any, v: Any) -> np.ndarray:
        """Return h(q, v) = C(q, v) v + G(q), N m (no friction)."""
        batch, arrays = self._states(q=(q, self.nq), v=(v, self.nv))
        out = self._map(
            lambda qi, vi: pin.nonLinearEffects(self.model, self._data, qi, vi), batch, arrays
        )
        return self._finite("nonlinear_effects", out, q=arrays[0], v=arrays[1])

    def gravity(self, q: Any) -> np.ndarray:
        """G(q) = dV/dq, the torque that holds the arm still, N m."""
        batch, arrays = self._states(q=(q, self.nq))
        out = self._map(
            lambda qi: pin.computeGeneralizedGravity(self.model, self._data, qi), batch, arrays
        )
        return self._finite("gravity", out, q=arrays[0])

    def coriolis_matrix(self, q: Any, v: Any) -> np.ndarray:
        """C(q, v) with C v the Coriolis/centrifugal torque and dM/dt - 2C skew-symmetric."""
        batch, arrays = self._states(q=(q, self.nq), v=(v, self.nv))
        out = self._map(
            lambda qi, vi: pin.computeCoriolisMatrix(self.model, self._data, qi, vi), batch, arrays
        )
        return self._finite("coriolis_matrix", out, q=arrays[0], v=arrays[1])

    def friction(self, v: Any) -> np.ndarray:
        """F(v) = Fv v + Fc sign(v) (or Fc tanh(v / v_s) with friction_model="tanh"), N m."""
        (v_arr,) = self._states(v=(v, self.nv))[1]
        return self._finite("friction", np.array(self._friction(v_arr)), v=v_arr)

    def inverse_dynamics(self, q: Any, v: Any, a: Any, friction: bool = True) -> np.ndarray:
        """Return tau = M(q) a + C(q, v) v + G(q) [+ F(v)] (RNEA), N m."""
        batch, arrays = self._states(q=(q, self.nq), v=(v, self.nv), a=(a, self.nv))
        tau = self._map(self._rnea, batch, arrays)
        out = tau + self._friction(arrays[1]) if friction else tau
        return self._finite("inverse_dynamics", out, q=arrays[0], v=arrays[1], a=arrays[2])

    def forward_dynamics(self, q: Any, v: Any, tau: Any, friction: bool = True) -> np.ndarray:
        """Return the acceleration a = M(q)^-1 (tau - C(q, v) v - G(q) [- F(v)]) (ABA), rad/s^2."""
        batch, arrays = self._states(q=(q, self.nq), v=(v, self.nv), tau=(tau, self.nv))
        given = list(arrays)
        if friction:
            arrays[2] = arrays[2] - self._friction(arrays[1])
        out = self._map(self._aba, batch, arrays)
        return self._finite("forward_dynamics", out, q=given[0], v=given[1], tau=given[2])

    def frame_position(self, q: Any, frame: str | None = None) -> np.ndarray:
        """World position (m) of ``frame`` (default: the end-effector frame), (3,) or (B, 3)."""
        fid = self._frame_id(self.end_effector_frame if frame is None else frame)
        batch, arrays = self._states(q=(q, self.nq))

        def one(qi: np.ndarray) -> np.ndarray:
            pin.framesForwardKinematics(self.model, self._data, qi)
            return self._data.oMf[fid].translation.copy()

        return self._finite("frame_position", self._map(one, batch, arrays), q=arrays[0])

    def total_mass(self) -> float:
        """Sum of the link masses, kg."""
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    # ------------------------------------------------------------------ plant/model mismatch

    def perturbed(
        self,
        mass_scale: Any = 1.0,
        inertia_scale: Any = None,
        friction_scale: Any = 1.0,
        payload_mass: float = 0.0,
        payload_com: Any = None,
    ) -> Robot:
        """Return a new Robot with scaled inertial parameters and friction, and a payload.

        Args:
            mass_scale: > 0, scalar or one per moving body (njoints - 1): m_i -> s_i m_i,
                centre of mass unchanged.
            inertia_scale: > 0, scalar or per body: rotational inertia about the COM
                I_i -> s_i I_i. None (default) uses mass_scale (uniform density change).
            friction_scale: > 0, scalar or per joint (nv): Fv, Fc -> s Fv, s Fc.
            payload_mass: >= 0 kg, a point mass rigidly fixed to the end-effector frame's body.
            payload_com: (3,) position of the payload in the end-effector frame, m (default 0).

        The original Robot is not modified.

        """
        nb = self.model.njoints - 1
        s_m = per_joint("mass_scale", mass_scale, nb, positive=True)
        s_i = (
            s_m
            if inertia_scale is None
            else per_joint("inertia_scale", inertia_scale, nb, positive=True)
        )
        s_f = per_joint("friction_scale", friction_scale, self.nv, positive=True)
        payload = float(finite_array("payload_mass", payload_mass))
        if not 0 <= payload <= MAX_MAGNITUDE:
            raise InputError(
                f"payload_mass must be >= 0 kg and <= {MAX_MAGNITUDE:g} kg; got {payload_mass!r}"
            )
        com = np.zeros(3) if payload_com is None else finite_array("payload_com", payload_com)
        if com.shape != (3,):
            raise InputError(
                f"payload_com must have shape (3,) (m, in the end-effector frame); "
                f"got shape {com.shape}"
            )
        if np.abs(com).max() > MAX_MAGNITUDE:
            raise InputError(
                f"payload_com must be within {MAX_MAGNITUDE:g} m of the frame; got {com.tolist()}"
            )
        model = pin.Model(self.model)
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            mass, rot = inertia.mass * s_m[j - 1], inertia.inertia * s_i[j - 1]
            if not (mass <= MAX_MAGNITUDE and np.abs(rot).max() <= MAX_MAGNITUDE):
                raise InputError(
                    f"mass_scale/inertia_scale make body {j} ({model.names[j]!r}) {mass:.3g} kg "
                    f"with inertia up to {np.abs(rot).max():.3g} kg m^2, beyond "
                    f"{MAX_MAGNITUDE:g} (puma_fuzzy.model.urdf_check.MAX_MAGNITUDE); "
                    "use smaller scales"
                )
            model.inertias[j] = pin.Inertia(mass, inertia.lever.copy(), rot)
        if payload > 0:
            frame = model.frames[self._frame_id(self.end_effector_frame)]
            lever = frame.placement.act(com)
            joint = frame.parentJoint
            if joint == 0:
                raise ModelError(
                    f"end-effector frame {self.end_effector_frame!r} is fixed to the world; "
                    "a payload there would not move",
                    element=self.end_effector_frame,
                )
            model.inertias[joint] = model.inertias[joint] + pin.Inertia(
                payload, lever, np.zeros((3, 3))
            )
        fv = self.viscous_friction * s_f
        fc = self.coulomb_friction * s_f
        model.damping[:] = fv
        model.friction[:] = fc
        return Robot(
            model,
            self.visual_model,
            self.collision_model,
            name=self.name,
            urdf_path=self.urdf_path,
            viscous_friction=fv,
            coulomb_friction=fc,
            q_min=self.q_min,
            q_max=self.q_max,
            v_max=self.v_max,
            tau_max=self.tau_max,
            end_effector_frame=self.end_effector_frame,
            friction_model=self.friction_model,
            friction_velocity_scale=self.friction_velocity_scale,
            parameters=self.parameters,
        )


# ---------------------------------------------------------------------------- loaders


def urdf_limits(model: pin.Model, summary: UrdfSummary) -> dict[str, Any]:
    """Per-joint limits from the checked URDF (inf where absent), in Pinocchio's order."""
    q_min = np.full(model.nq, -np.inf)
    q_max = np.full(model.nq, np.inf)
    v_max = np.full(model.nv, np.inf)
    tau_max = np.full(model.nv, np.inf)
    for j in range(1, model.njoints):
        info = summary.joints.get(model.names[j])
        if info is None:
            continue
        iq, nqj = model.idx_qs[j], model.nqs[j]
        iv, nvj = model.idx_vs[j], model.nvs[j]
        # continuous joints (cos, sin) keep +-inf; lower == upper (exporters write 0 0 for
        # "none") means no position limit; velocity or effort 0 means "not given".
        if nqj == nvj and info.lower < info.upper:
            q_min[iq : iq + nqj] = info.lower
            q_max[iq : iq + nqj] = info.upper
        v_max[iv : iv + nvj] = info.velocity if info.velocity > 0 else np.inf
        tau_max[iv : iv + nvj] = info.effort if info.effort > 0 else np.inf
    return {"q_min": q_min, "q_max": q_max, "v_max": v_max, "tau_max": tau_max}


def urdf_friction(model: pin.Model, summary: UrdfSummary) -> tuple[np.ndarray, np.ndarray]:
    """(Fv, Fc) per joint from the URDF's ``<dynamics damping= friction=>`` (0 if absent)."""
    fv, fc = np.zeros(model.nv), np.zeros(model.nv)
    for j in range(1, model.njoints):
        info = summary.joints.get(model.names[j])
        if info is not None:
            sl = slice(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])
            fv[sl], fc[sl] = info.damping, info.friction
    return fv, fc


def _geometry(
    model: pin.Model, path: Path, kind: Any, dirs: list[Path] | None = None
) -> pin.GeometryModel | None:
    package_dirs = [str(d) for d in (dirs or [path.parent])]
    try:
        return pin.buildGeomFromUrdf(model, str(path), kind, package_dirs=package_dirs)
    except Exception as exc:  # meshes that cannot be found: dynamics still work
        warnings.warn(f"no {kind} geometry for {path}: {exc}", RuntimeWarning, stacklevel=3)
        return None


def check_moves_mass(model: pin.Model, source: str, data: Any = None) -> None:
    """Raise ModelError if some joint moves no inertia (a zero row of M, NaN accelerations).

    Checked at the neutral configuration: ``M[i, i] = 0`` means the subtree the joint
    carries has no mass and no rotational inertia about the joint.
    """
    M = pin.crba(model, model.createData() if data is None else data, pin.neutral(model))
    diag = np.diag(M)
    for j in range(1, model.njoints):
        sl = slice(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])
        if not (diag[sl] > 0).all():
            raise ModelError(
                f"{source}: joint '{model.names[j]}' moves no mass (M[{sl.start}, {sl.start}] "
                f"= {float(diag[sl].min())!r} at the neutral configuration), so its "
                "acceleration is undefined: give a link it carries an <inertial> with mass > 0, "
                "or make the joint fixed",
                element=model.names[j],
            )


def build_checked_model(
    summary: UrdfSummary,
    source: str,
    *,
    path: Path | None = None,
    text: str | None = None,
    mimic: str = "refuse",
) -> pin.Model:
    """Build the Pinocchio model of a checked URDF and verify it (ModelError on any mismatch).

    Continuous joints become unbounded revolute joints (nq = nv = 1, the angle itself as the
    coordinate; :func:`~puma_fuzzy.model.urdf_check.unbounded_revolute_text`); floating,
    planar and mimic joints raise :class:`~puma_fuzzy.errors.UnsupportedJointError`.
    """
    check_supported_joints(summary, source, mimic)
    continuous = "continuous" in summary.joint_types.values()
    if continuous and text is None and path is not None:
        text = path.read_text(encoding="utf-8")  # checked as UTF-8 by check_urdf_file
    try:
        if text is not None:
            model = pin.buildModelFromXML(unbounded_revolute_text(text, summary))
        else:
            model = pin.buildModelFromUrdf(str(path))
    except Exception as exc:
        raise ModelError(f"{source}: Pinocchio could not build a model ({exc})") from exc
    unbounded_limits(model, summary)
    data = model.createData()  # 0.3 s at MAX_DOF joints: made once for both checks
    verify_model(model, summary, source, data)
    check_moves_mass(model, source, data)
    return model


def robot_from_file(
    path: Path,
    *,
    max_dof: int = MAX_DOF,
    max_joints: int = MAX_JOINTS,
    max_links: int = MAX_LINKS,
    mimic: str = "refuse",
    **options: Any,
) -> Robot:
    """Check and load a URDF file into a :class:`Robot` (size limits as in ``urdf_check``)."""
    summary = check_urdf_file(path, max_dof=max_dof, max_joints=max_joints, max_links=max_links)
    model = build_checked_model(summary, str(path), path=path, mimic=mimic)
    visual = _geometry(model, path, pin.GeometryType.VISUAL)
    collision = _geometry(model, path, pin.GeometryType.COLLISION)
    fv, fc = urdf_friction(model, summary)
    return Robot(
        model,
        visual,
        collision,
        name=summary.name or model.name,
        urdf_path=path,
        viscous_friction=fv,
        coulomb_friction=fc,
        **urdf_limits(model, summary),
        **options,
    )


def _robot_from_name(name: str, mimic: str = "refuse", **options: Any) -> Robot:
    from example_robot_data import robots_loader

    loaders = robots_loader.ROBOTS
    if name not in loaders:
        raise ModelError(
            f"no URDF file and no example-robot-data robot named {name!r}; give a path to a "
            f".urdf file or one of: {', '.join(EXAMPLE_ROBOTS)} "
            f"(all: {', '.join(sorted(loaders)[:12])}, ...)",
            element=name,
        )
    loader = loaders[name]()
    path = Path(loader.df_path)
    summary = check_urdf_file(path)
    check_supported_joints(summary, str(path), mimic)
    wrapper = loader.robot
    model, visual, collision = wrapper.model, wrapper.visual_model, wrapper.collision_model
    names = sorted(model.names[j] for j in range(1, model.njoints))
    if names == sorted(summary.placements):  # fixed base, as the file describes it
        if "continuous" in summary.joint_types.values():  # (cos, sin) joints: rebuild
            model = build_checked_model(summary, str(path), path=path, mimic=mimic)
            root = Path(loader.model_path)  # .../share/example-robot-data/robots
            dirs = [root.parent.parent, root, path.parent]  # package://example-robot-data/...
            visual, collision = (
                _geometry(model, path, kind, dirs)
                for kind in (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION)
            )
        else:
            verify_model(model, summary, str(path))
            check_moves_mass(model, str(path))
    fv, fc = urdf_friction(model, summary)
    return Robot(
        model,
        visual,
        collision,
        name=name,
        urdf_path=path,
        viscous_friction=fv,
        coulomb_friction=fc,
        **urdf_limits(model, summary),
        **options,
    )


def load_robot(
    source: str | Path,
    *,
    friction_model: str = "sign",
    friction_velocity_scale: float = 0.01,
    max_dof: int = MAX_DOF,
    max_joints: int = MAX_JOINTS,
    max_links: int = MAX_LINKS,
    mimic: str = "refuse",
) -> Robot:
    """Robot from a URDF path or an example-robot-data name ("ur5", "panda", "double_pendulum").

    The URDF is checked first (:mod:`puma_fuzzy.urdf_check`); friction comes from its
    ``<dynamics damping= friction=>`` (zero if absent); limits from ``<limit>`` (inf if
    absent; ``lower == upper`` and a zero velocity or effort, as URDF exporters write for
    "unspecified", also give inf). Models are kept as loaded (panda keeps its two finger
    joints: nq = 9).

    Joints: revolute and prismatic as in the file; a ``continuous`` joint becomes an
    unbounded revolute joint (its angle is the coordinate, nq = nv = 1, unwrapped; the
    dynamics are those of Pinocchio's (cos, sin) joint); ``floating`` and ``planar`` joints
    are refused (:class:`~puma_fuzzy.errors.UnsupportedJointError`: lock them, or load a
    fixed-base model). A ``<mimic>`` joint is refused unless ``mimic="independent"`` asks to
    simulate it as an independent joint (panda's second finger joint mimics the first).

    ``max_dof``, ``max_joints`` and ``max_links`` bound the size of a URDF file (defaults
    :data:`~puma_fuzzy.model.urdf_check.MAX_DOF` = 200, ``MAX_JOINTS`` = ``MAX_LINKS`` =
    1000), checked before Pinocchio builds anything; the file size is bounded by
    ``MAX_URDF_BYTES`` (10 MB), checked before it is read. After Pinocchio builds the
    model its bodies (mass, centre of mass, inertia), joint placements and axes are
    compared with the file, and every joint must move some mass.

    Raises:
        FileNotFoundError: ``source`` looks like a path (has a suffix or a separator) that
            does not exist.
        ModelError: the URDF is malformed, too large or physically impossible; Pinocchio
            read it differently from the file; unknown robot name.
        UnsupportedJointError (a ModelError): a floating, planar or (by default) mimic joint.

    """
    options: dict[str, Any] = {
        "friction_model": friction_model,
        "friction_velocity_scale": friction_velocity_scale,
        "mimic": mimic,
    }
    if isinstance(source, Path) or any(s in str(source) for s in ("/", "\\", ".")):
        return robot_from_file(
            Path(source), max_dof=max_dof, max_joints=max_joints, max_links=max_links, **options
        )
    return _robot_from_name(str(source), **options)
