"""Structural and physical checks of a URDF, stricter than Pinocchio's parser.

Pinocchio's URDF parser (urdfdom) drops an ``<inertial>`` whose numbers it cannot read with
only a line on stderr (``<origin xyz="0.068 0.006"/>``, ``nan``, ``1e400``, a trailing
space after a mass, ``1_0``), and it loads some impossible descriptions without complaint
(a link with two parent joints, a joint axis of zero length, an inertia breaking the
triangle inequality). :func:`check_urdf_text` parses the XML itself (``xml.etree``) and
raises :class:`~puma_fuzzy.errors.ModelError` naming the link or joint, the attribute, the
value and the fix. It also returns what the toolkit needs from the file and Pinocchio does
not keep faithfully: per-joint limits (``inf`` where the URDF gives none),
``<dynamics damping= friction=>``, and the rigid bodies Pinocchio should build (link
inertias merged across fixed joints), which :func:`verify_model` compares with the model
Pinocchio actually built.

Rules (SI units):
    * size: at most :data:`MAX_URDF_BYTES` bytes, :data:`MAX_LINKS` links,
      :data:`MAX_JOINTS` joints and :data:`MAX_DOF` degrees of freedom (Pinocchio's
      workspace grows much faster than linearly with the joint count);
    * the file is well-formed XML whose root is ``<robot>``; link and joint names are unique;
    * the links and joints form one tree: every joint's parent and child name existing,
      distinct links; no link is the child of two joints; exactly one root link; no cycle;
    * every number Pinocchio reads for the dynamics is a plain decimal (``[+-]digits[.digits]
      [e[+-]digits]``, as urdfdom reads it; no ``nan``, ``inf``, ``_``, ``,`` or trailing
      space) that fits a double: origins (``xyz``, ``rpy``: exactly 3 numbers separated by
      spaces), mass, the six inertia entries (all required), joint axes (3 numbers, length
      >= :data:`MIN_AXIS_NORM`), limits, dynamics, mimic, safety controller, calibration,
      and the visual/collision origins and primitive sizes;
    * lengths, masses and inertias have magnitude <= :data:`MAX_MAGNITUDE` (so that the
      terms of the dynamics at inputs within :data:`puma_fuzzy.model.robot.STATE_LIMIT`
      stay far below the double range);
    * an ``<inertial>`` has ``<mass value=>`` and ``<inertia>``; its mass m is
      >= :data:`MIN_MASS` (or
      exactly 0 with an all-zero tensor: the common way of writing a massless link);
    * its inertia tensor I (about the centre of mass) is symmetric positive definite and
      its principal moments satisfy the triangle inequalities
      I1 + I2 >= I3 (all permutations), i.e. it is the inertia of some real mass distribution
      (an all-zero tensor, a point mass, is accepted);
    * ``damping`` (viscous, N m s/rad) and ``friction`` (Coulomb, N m) are finite and >= 0;
    * revolute and prismatic joints have a ``<limit>``; a ``<limit>`` has ``effort`` and
      ``velocity`` (urdfdom requires them); ``lower <= upper``; ``velocity``, ``effort`` >= 0.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ModelError

#: Relative tolerance of the triangle-inequality and definiteness tests (rounding in files).
INERTIA_RTOL = 1e-9
#: Largest URDF accepted, bytes (the Puma's is 7 kB, example-robot-data's panda 20 kB).
MAX_URDF_BYTES = 10_000_000
#: Most ``<link>`` elements accepted.
MAX_LINKS = 1000
#: Most ``<joint>`` elements accepted (fixed joints included).
MAX_JOINTS = 1000
#: Most degrees of freedom accepted: Pinocchio's ``createData`` takes 0.3 s at 200 joints
#: and over 4 s at 300 (a chain, 2 cores), and grows faster than n^3.
MAX_DOF = 200
#: Largest magnitude of a length (m), mass (kg) or inertia (kg m^2) in a URDF.
MAX_MAGNITUDE = 1e12
#: Smallest positive mass accepted, kg (below it Pinocchio's centre of mass underflows to 0).
MIN_MASS = 1e-100
#: Shortest joint axis accepted (it is normalised; a zero axis moves nothing).
MIN_AXIS_NORM = 1e-6

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_MOVING_TYPES = ("revolute", "continuous", "prismatic")
_DOF = {"revolute": 1, "continuous": 1, "prismatic": 1, "fixed": 0, "floating": 6, "planar": 3}

# How urdfdom reads a double (std::istringstream, C locale, whole string consumed).
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_FIX = "write a plain decimal such as 0.25 or -2.5e-3 (no nan/inf, '_', ',' or trailing space)"


@dataclass(frozen=True)
class JointInfo:
    """What the checker read about one moving joint (SI units; inf where absent)."""

    name: str
    type: str
    parent: str
    child: str
    lower: float
    upper: float
    velocity: float
    effort: float
    damping: float
    friction: float


@dataclass(frozen=True)
class BodyInertia:
    """Inertia of one rigid body as Pinocchio should build it (links merged across fixed joints).

    Attributes:
        mass: kg.
        com: centre of mass in the body frame (the frame of the joint that moves it), m.
        inertia: 3x3 rotational inertia about the centre of mass, kg m^2.
        links: the links rigidly attached to the body.

    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    links: tuple[str, ...]


@dataclass(frozen=True)
class UrdfSummary:
    """Result of a successful check.

    Attributes:
        name: robot name.
        links: link names in file order.
        joints: moving joints (revolute, continuous, prismatic) in file order.
        bodies: expected rigid body per non-fixed joint name, and ``""`` for the root body.
        placements: per non-fixed joint, its placement (4x4) in its parent body's frame.
        axes: per non-fixed joint, its unit axis in its own frame.
        dof: degrees of freedom (Pinocchio's nv for a fixed base).
        mimic: per joint with a ``<mimic>``, the joint it mimics.

    """

    name: str
    links: tuple[str, ...]
    joints: dict[str, JointInfo]
    bodies: dict[str, BodyInertia] = field(default_factory=dict)
    placements: dict[str, np.ndarray] = field(default_factory=dict)
    axes: dict[str, np.ndarray] = field(default_factory=dict)
    joint_types: dict[str, str] = field(default_factory=dict)
    dof: int = 0
    mimic: dict[str, str] = field(default_factory=dict)


# ------------------------------------------------------------------------------ numbers


def _number(
    raw: str, where: str, attr: str, element: str | None, whole: str | None = None
) -> float:
    """Parse one double exactly as strictly as urdfdom (leading whitespace allowed).

    ``whole`` is the full attribute value when ``raw`` is one component of a vector.
    """
    text = raw.lstrip(" \t\n\r")
    shown = f"{attr}={raw!r}" if whole is None else f"{attr}={whole!r} (component {raw!r})"
    if not _NUMBER.fullmatch(text):
        raise ModelError(f"{where}: {shown} is not a number; {_FIX}", element=element)
    value = float(text)
    if not math.isfinite(value):
        raise ModelError(
            f"{where}: {shown} overflows a double (|x| > 1.8e308); give a finite value",
            element=element,
        )
    return value


def _float_attr(
    elem: ET.Element, attr: str, default: float | None, where: str, element: str | None
) -> float:
    raw = elem.get(attr)
    if raw is None:
        if default is None:
            raise ModelError(
                f"{where}: attribute {attr}= is required (Pinocchio's parser rejects or drops "
                f'the element without it); add {attr}="..."',
                element=element,
            )
        return default
    return _number(raw, where, attr, element)


def _vector_attr(
    elem: ET.Element | None,
    attr: str,
    n: int,
    where: str,
    element: str | None,
    default: tuple[float, ...] | None = None,
) -> np.ndarray:
    if elem is None or elem.get(attr) is None:
        return np.array(default if default is not None else (0.0,) * n, dtype=float)
    raw = elem.get(attr, "")
    if any(c in raw for c in "\t\n\r"):
        raise ModelError(
            f"{where}: {attr}={raw!r} separates its numbers by a tab or newline; "
            "Pinocchio's parser reads only spaces: separate them by spaces",
            element=element,
        )
    parts = [p for p in raw.split(" ") if p]
    if len(parts) != n:
        raise ModelError(
            f"{where}: {attr}={raw!r} must hold exactly {n} numbers separated by spaces; "
            f"got {len(parts)}",
            element=element,
        )
    return np.array([_number(p, where, attr, element, whole=raw) for p in parts])


def _bounded(values: Any, where: str, attr: str, element: str | None, unit: str) -> None:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    big = np.abs(arr) > MAX_MAGNITUDE
    if big.any():
        raise ModelError(
            f"{where}: {attr}={float(arr[big][0])!r} {unit} exceeds |x| <= {MAX_MAGNITUDE:g} "
            "(puma_fuzzy.model.urdf_check.MAX_MAGNITUDE); check the units (SI: m, kg, kg m^2)",
            element=element,
        )


def _origin(parent: ET.Element, where: str, element: str | None) -> np.ndarray:
    """4x4 transform of the ``<origin xyz= rpy=>`` child of ``parent`` (identity if absent)."""
    elem = parent.find("origin")
    xyz = _vector_attr(elem, "xyz", 3, f"{where} <origin>", element)
    rpy = _vector_attr(elem, "rpy", 3, f"{where} <origin>", element)
    _bounded(xyz, f"{where} <origin>", "xyz", element, "m")
    T = np.eye(4)
    T[:3, :3] = _rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# ------------------------------------------------------------------------------ inertia


def check_inertia(name: str, mass: float, inertia: Any) -> None:
    """Raise ModelError unless (mass, 3x3 inertia about the COM) is physically possible.

    Two conventions of real URDFs are accepted: a massless link written as mass 0 with an
    all-zero tensor (ur5 ``ee_link``, panda ``panda_link8``), and a point mass (mass > 0,
    all-zero tensor). Anything else must have mass > 0 and a positive definite tensor whose
    principal moments satisfy the triangle inequalities.

    Args:
        name: link name used in the message.
        mass: kg.
        inertia: 3x3 symmetric matrix, kg m^2, about the centre of mass.

    """
    inertia = np.asarray(inertia, dtype=float)
    if not math.isfinite(mass) or not np.isfinite(inertia).all():
        raise ModelError(
            f"link '{name}': mass {mass!r} kg and inertia {inertia.tolist()} must be finite",
            element=name,
        )
    zero_tensor = not inertia.any()
    if mass < 0.0 or (mass == 0.0 and not zero_tensor):
        raise ModelError(
            f"link '{name}': mass {mass!r} kg must be > 0 (a massless link may only be "
            "written with mass 0 and an all-zero inertia, or without <inertial>)",
            element=name,
        )
    if zero_tensor:
        return
    if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * np.abs(inertia).max()):
        raise ModelError(
            f"link '{name}': inertia {inertia.tolist()} is not symmetric", element=name
        )
    principal = np.linalg.eigvalsh(inertia)
    if principal.min() <= 0.0:
        raise ModelError(
            f"link '{name}': inertia tensor with principal moments {principal.tolist()} kg m^2 "
            "is not positive definite (every principal moment must be > 0)",
            element=name,
        )
    i1, i2, i3 = principal  # ascending: the binding inequality is i1 + i2 >= i3
    if i1 + i2 < i3 * (1.0 - INERTIA_RTOL):
        raise ModelError(
            f"link '{name}': principal moments {principal.tolist()} kg m^2 break the triangle "
            f"inequality I1 + I2 >= I3 ({i1 + i2:.6g} < {i3:.6g}); no mass distribution has "
            "this inertia: raise the smaller moments or lower the largest",
            element=name,
        )


_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _inertial(link: ET.Element, name: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, 4x4 COM frame in the link frame, 3x3 inertia about the COM in that frame)."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.eye(4), np.zeros((3, 3))
    where = f"link '{name}' <inertial>"
    frame = _origin(inertial, where, name)
    mass_elem = inertial.find("mass")
    if mass_elem is None:
        raise ModelError(
            f"{where} has no <mass value=...>; Pinocchio's parser would drop the whole "
            '<inertial> (the link\'s mass would be lost): add <mass value="..."/> or remove '
            "the <inertial>",
            element=name,
        )
    mass = _float_attr(mass_elem, "value", None, f"{where} <mass>", name)
    _bounded(mass, f"{where} <mass>", "value", name, "kg")
    if 0.0 < mass < MIN_MASS:
        raise ModelError(
            f"{where} <mass>: value={mass!r} kg is below MIN_MASS = {MIN_MASS:g} kg (Pinocchio "
            "loses the centre of mass): write 0 for a massless link or check the units",
            element=name,
        )
    inertia_elem = inertial.find("inertia")
    if inertia_elem is None:
        raise ModelError(
            f"{where} has no <inertia ixx= ... izz=>; Pinocchio's parser would drop the whole "
            "<inertial>: add the six entries (kg m^2, about the centre of mass)",
            element=name,
        )
    get = {k: _float_attr(inertia_elem, k, None, f"{where} <inertia>", name) for k in _INERTIA_KEYS}
    _bounded(list(get.values()), f"{where} <inertia>", "entry", name, "kg m^2")
    inertia = np.array(
        [
            [get["ixx"], get["ixy"], get["ixz"]],
            [get["ixy"], get["iyy"], get["iyz"]],
            [get["ixz"], get["iyz"], get["izz"]],
        ]
    )
    check_inertia(name, mass, inertia)
    return mass, frame, inertia


def _check_geometry(link: ET.Element, name: str) -> None:
    """Visual and collision origins and primitive sizes: finite numbers of the right count."""
    for kind in ("visual", "collision"):
        for i, elem in enumerate(link.findall(kind)):
            where = f"link '{name}' <{kind}> {i}"
            _origin(elem, where, name)
            geom = elem.find("geometry")
            if geom is None:
                continue
            for shape, attrs in (
                ("box", (("size", 3),)),
                ("cylinder", (("radius", 1), ("length", 1))),
                ("sphere", (("radius", 1),)),
                ("mesh", (("scale", 3),)),
            ):
                prim = geom.find(shape)
                if prim is None:
                    continue
                for attr, n in attrs:
                    if prim.get(attr) is None:
                        continue
                    vals = _vector_attr(prim, attr, n, f"{where} <{shape}>", name)
                    _bounded(vals, f"{where} <{shape}>", attr, name, "m")
                    if shape != "mesh" and (vals < 0).any():
                        raise ModelError(
                            f"{where} <{shape}>: {attr}={prim.get(attr)!r} must be >= 0 (m)",
                            element=name,
                        )


# ------------------------------------------------------------------------------ joints


def _nonnegative(value: float, where: str, label: str, unit: str, why: str, name: str) -> None:
    if value < 0.0:
        raise ModelError(f"{where}: {label}={value!r} {unit} must be >= 0 ({why})", element=name)


def _joint_numbers(joint: ET.Element, name: str, jtype: str) -> dict[str, Any]:
    """Read and check every number of one joint; returns limits, friction, origin and axis."""
    where = f"joint '{name}'"
    out: dict[str, Any] = {"origin": _origin(joint, where, name)}
    axis_elem = joint.find("axis")
    axis = _vector_attr(axis_elem, "xyz", 3, f"{where} <axis>", name, (1.0, 0.0, 0.0))
    big = float(np.abs(axis).max())
    norm = big * float(np.sqrt(np.sum((axis / big) ** 2))) if big > 0 else 0.0  # no overflow
    if jtype in (*_MOVING_TYPES, "planar") and not norm >= MIN_AXIS_NORM:
        raw = axis_elem.get("xyz") if axis_elem is not None else None
        raise ModelError(
            f"{where} <axis>: xyz={raw!r} has length {norm:.3g} "
            f"(< {MIN_AXIS_NORM:g}): a {jtype} joint needs a direction; give a non-zero axis, "
            'e.g. xyz="0 0 1"',
            element=name,
        )
    out["axis"] = axis / norm if norm > 0 else axis

    dyn = joint.find("dynamics")
    damping = friction = 0.0
    if dyn is not None:
        if dyn.get("damping") is None and dyn.get("friction") is None:
            raise ModelError(
                f"{where} <dynamics> has neither damping= nor friction= (Pinocchio's parser "
                "rejects it); give one or remove the element",
                element=name,
            )
        damping = _float_attr(dyn, "damping", 0.0, f"{where} <dynamics>", name)
        friction = _float_attr(dyn, "friction", 0.0, f"{where} <dynamics>", name)
        for label, value, unit in (
            ("damping", damping, "N m s/rad"),
            ("friction", friction, "N m"),
        ):
            if value < 0.0:
                raise ModelError(
                    f"joint '{name}': {label}={value!r} {unit} must be finite and >= 0 "
                    "(friction dissipates energy; a negative coefficient injects it)",
                    element=name,
                )
    out["damping"], out["friction"] = damping, friction

    lim = joint.find("limit")
    inf = math.inf
    lower, upper, velocity, effort = -inf, inf, inf, inf
    if lim is None and jtype in ("revolute", "prismatic"):
        raise ModelError(
            f"{where}: a {jtype} joint needs <limit effort=... velocity=...> (Pinocchio's "
            "parser rejects it otherwise); add one, or make the joint continuous",
            element=name,
        )
    if lim is not None:
        lw = f"{where} <limit>"
        velocity = _float_attr(lim, "velocity", None, lw, name)  # urdfdom requires both
        effort = _float_attr(lim, "effort", None, lw, name)
        raw_lower = _float_attr(lim, "lower", 0.0, lw, name)
        raw_upper = _float_attr(lim, "upper", 0.0, lw, name)
        if jtype != "continuous":
            lower, upper = raw_lower, raw_upper
            if lim.get("lower") is None and lim.get("upper") is None:
                lower, upper = -inf, inf
        if lower > upper:
            raise ModelError(
                f"joint '{name}': limit lower={lower} > upper={upper}; swap them",
                element=name,
            )
        for label, value in (("velocity", velocity), ("effort", effort)):
            if value < 0.0:
                raise ModelError(
                    f"joint '{name}': limit {label}={value!r} must be >= 0", element=name
                )
    out.update(lower=lower, upper=upper, velocity=velocity, effort=effort)

    for tag, attrs in (
        ("safety_controller", ("soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity")),
        ("calibration", ("rising", "falling", "reference_position")),
        ("mimic", ("multiplier", "offset")),
    ):
        elem = joint.find(tag)
        if elem is not None:
            for attr in attrs:
                _float_attr(elem, attr, 0.0, f"{where} <{tag}>", name)
    return out


# ------------------------------------------------------------------------------ tree


def _tree(
    names: list[str], joints: list[tuple[str, str, str]], source: str
) -> tuple[str, dict[str, list[int]]]:
    """Check that (parent, child) joints form one tree over ``names``; return root, children."""
    parent_of: dict[str, str] = {}
    children: dict[str, list[int]] = {n: [] for n in names}
    for k, (jname, parent, child) in enumerate(joints):
        if parent == child:
            raise ModelError(
                f"joint '{jname}': parent and child are both link '{child}' (a cycle); "
                "a joint connects two different links",
                element=jname,
            )
        if child in parent_of:
            raise ModelError(
                f"link '{child}' is the child of two joints, '{parent_of[child]}' and "
                f"'{jname}'; a URDF is a tree (each link has at most one parent joint): "
                "remove one joint or give it another child link",
                element=child,
            )
        parent_of[child] = jname
        children[parent].append(k)
    roots = [n for n in names if n not in parent_of]
    if not roots:
        raise ModelError(
            f"{source}: every link has a parent joint, so the joints form a cycle; "
            "a URDF is a tree with one root link: remove a joint of the cycle"
        )
    if len(roots) > 1:
        shown = ", ".join(f"'{r}'" for r in roots[:6])
        raise ModelError(
            f"{source}: {len(roots)} links have no parent joint ({shown}"
            f"{', ...' if len(roots) > 6 else ''}); a URDF is one tree with one root link: "
            "connect them with joints",
            element=roots[1],
        )
    seen = {roots[0]}
    stack = [roots[0]]
    while stack:
        link = stack.pop()
        for k in children[link]:
            child = joints[k][2]
            seen.add(child)
            stack.append(child)
    lost = [n for n in names if n not in seen]
    if lost:
        cyc = [j for j, p, c in joints if c in lost]
        raise ModelError(
            f"{source}: joints {', '.join(repr(j) for j in cyc[:6])} form a cycle (links "
            f"{', '.join(repr(n) for n in lost[:6])} cannot be reached from the root "
            f"'{roots[0]}'); a URDF is a tree: remove a joint of the cycle",
            element=cyc[0] if cyc else None,
        )
    return roots[0], children


def _spatial_sum(
    parts: list[tuple[float, np.ndarray, np.ndarray]],
) -> tuple[float, np.ndarray, np.ndarray]:
    """Combine (mass, COM, inertia about COM) expressed in one frame."""
    m = float(sum(p[0] for p in parts))
    if m <= 0.0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = np.sum([p[0] * p[1] for p in parts], axis=0) / m
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        d = ci - c
        inertia += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return m, c, inertia


def check_urdf_text(
    text: str,
    source: str = "<string>",
    *,
    max_dof: int = MAX_DOF,
    max_joints: int = MAX_JOINTS,
    max_links: int = MAX_LINKS,
) -> UrdfSummary:
    """Check URDF text; return its summary or raise ModelError.

    Args:
        text: the URDF XML.
        source: file path or label used in messages.
        max_dof: most degrees of freedom (default :data:`MAX_DOF`).
        max_joints: most ``<joint>`` elements (default :data:`MAX_JOINTS`).
        max_links: most ``<link>`` elements (default :data:`MAX_LINKS`).

    """
    if len(text) > MAX_URDF_BYTES:
        raise ModelError(
            f"{source}: URDF text of {len(text)} characters exceeds MAX_URDF_BYTES = "
            f"{MAX_URDF_BYTES} (puma_fuzzy.model.urdf_check); is this really a robot?"
        )
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"{source}: malformed URDF XML ({exc}); fix the XML syntax") from exc
    if root.tag != "robot":
        raise ModelError(f"{source}: root element is <{root.tag}>, a URDF needs <robot>")
    link_elems = root.findall("link")
    joint_elems = root.findall("joint")
    for what, count, limit, kw in (
        ("links", len(link_elems), max_links, "max_links"),
        ("joints", len(joint_elems), max_joints, "max_joints"),
    ):
        if count > limit:
            raise ModelError(
                f"{source}: {count} {what} exceed the limit of {limit} (Pinocchio's model and "
                f"workspace grow fast with size); raise {kw}= if this is intended"
            )

    links: list[str] = []
    inertials: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    for link in link_elems:
        name = link.get("name")
        if not name:
            raise ModelError(f"{source}: a <link> has no name attribute")
        if name in inertials:
            raise ModelError(f"{source}: link '{name}' is defined twice", element=name)
        links.append(name)
        inertials[name] = _inertial(link, name)
        _check_geometry(link, name)

    link_set = set(links)
    joints: dict[str, JointInfo] = {}
    numbers: dict[str, dict[str, Any]] = {}
    edges: list[tuple[str, str, str]] = []
    types: dict[str, str] = {}
    for joint in joint_elems:
        name = joint.get("name")
        if not name:
            raise ModelError(f"{source}: a <joint> has no name attribute")
        if name in numbers:
            raise ModelError(f"{source}: joint '{name}' is defined twice", element=name)
        jtype = joint.get("type", "")
        if jtype not in JOINT_TYPES:
            raise ModelError(
                f"joint '{name}': type={jtype!r} is not a URDF joint type; use one of "
                f"{', '.join(JOINT_TYPES)}",
                element=name,
            )
        ends = {}
        for role in ("parent", "child"):
            elem = joint.find(role)
            target = elem.get("link") if elem is not None else None
            if target not in link_set:
                raise ModelError(
                    f"joint '{name}': {role} link {target!r} is not defined in {source} "
                    f"(links: {', '.join(links[:8])}{', ...' if len(links) > 8 else ''}); "
                    "add the <link> or fix the name",
                    element=name,
                )
            ends[role] = str(target)
        nums = _joint_numbers(joint, name, jtype)
        numbers[name] = nums
        types[name] = jtype
        edges.append((name, ends["parent"], ends["child"]))
        if jtype in _MOVING_TYPES:
            joints[name] = JointInfo(
                name,
                jtype,
                ends["parent"],
                ends["child"],
                nums["lower"],
                nums["upper"],
                nums["velocity"],
                nums["effort"],
                nums["damping"],
                nums["friction"],
            )
    mimics: dict[str, str] = {}
    for joint in joint_elems:
        mimic = joint.find("mimic")
        if mimic is not None and mimic.get("joint") not in numbers:
            raise ModelError(
                f"joint '{joint.get('name')}' <mimic>: joint={mimic.get('joint')!r} is not "
                "defined; name an existing joint",
                element=joint.get("name"),
            )
        if mimic is not None:
            mimics[str(joint.get("name"))] = str(mimic.get("joint"))
    dof = sum(_DOF[t] for t in types.values())
    if dof > max_dof:
        raise ModelError(
            f"{source}: {dof} degrees of freedom exceed the limit of {max_dof} (Pinocchio's "
            "workspace grows faster than n^3: 0.3 s at 200, 4 s at 300); raise max_dof= if "
            "this is intended"
        )
    if not links:
        raise ModelError(f"{source}: the URDF has no <link>; a robot needs at least one")
    root_link, children = _tree(links, edges, source)

    # rigid bodies as Pinocchio builds them: each non-fixed joint (and the root) starts a
    # body; links behind fixed joints are merged into it with the fixed joints' placements
    bodies: dict[str, BodyInertia] = {}
    placements: dict[str, np.ndarray] = {}
    stack: list[tuple[str, str, np.ndarray]] = [("", root_link, np.eye(4))]
    parts: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {"": []}
    members: dict[str, list[str]] = {"": []}
    while stack:
        body, lname, T = stack.pop()
        m, F, I_com = inertials[lname]
        members[body].append(lname)
        if m > 0.0:
            R = T[:3, :3] @ F[:3, :3]
            parts[body].append((m, T[:3, :3] @ F[:3, 3] + T[:3, 3], R @ I_com @ R.T))
        for k in children[lname]:
            jname, _, child = edges[k]
            origin = numbers[jname]["origin"]
            if types[jname] == "fixed":
                stack.append((body, child, T @ origin))
            else:
                placements[jname] = T @ origin
                parts[jname], members[jname] = [], []
                stack.append((jname, child, np.eye(4)))
    for body, plist in parts.items():
        m, c, inertia = _spatial_sum(plist)
        bodies[body] = BodyInertia(m, c, inertia, tuple(members[body]))
    axes = {j: numbers[j]["axis"] for j in placements}
    return UrdfSummary(
        root.get("name", ""),
        tuple(links),
        joints,
        bodies=bodies,
        placements=placements,
        axes=axes,
        joint_types={j: types[j] for j in placements},
        dof=dof,
        mimic=mimics,
    )


def check_urdf_file(path: str | Path, **limits: int) -> UrdfSummary:
    """Check a URDF file; FileNotFoundError if it does not exist, ModelError if it is bad.

    The file size is checked (:data:`MAX_URDF_BYTES`) before it is read; ``limits`` are
    passed to :func:`check_urdf_text`.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF file not found: {str(path)!r}; check the path")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise ModelError(
            f"{path}: {size} bytes exceed MAX_URDF_BYTES = {MAX_URDF_BYTES} "
            "(puma_fuzzy.model.urdf_check); is this really a robot description?"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ModelError(
            f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); save the URDF as UTF-8"
        ) from exc
    return check_urdf_text(text, source=str(path), **limits)


# ------------------------------------------------------------------------------ joint types

#: What to do with a joint the toolkit does not simulate (by URDF type).
_REFUSED_FIX = {
    "floating": "a free-floating base is not simulated (the toolkit controls fixed-base arms)",
    "planar": "a planar joint (x, y, yaw) is not simulated",
}


MIMIC_OPTIONS = ("refuse", "independent")


def check_supported_joints(summary: UrdfSummary, source: str, mimic: str = "refuse") -> None:
    """Raise UnsupportedJointError for a floating, planar or mimic joint of a checked URDF.

    The toolkit simulates fixed-base arms whose joints each have one coordinate: revolute,
    prismatic, and continuous (loaded as an unbounded revolute joint,
    :func:`unbounded_revolute_text`). A ``<mimic>`` joint would be simulated as an independent
    joint by Pinocchio's default parser, which silently changes the robot: it is refused
    unless ``mimic="independent"`` asks for exactly that (panda's second finger).
    """
    if mimic not in MIMIC_OPTIONS:
        raise ModelError(f"mimic={mimic!r}; expected one of {MIMIC_OPTIONS}")
    from ..errors import UnsupportedJointError

    for name, jtype in summary.joint_types.items():
        if jtype in _REFUSED_FIX:
            raise UnsupportedJointError(
                f"{source}: joint '{name}' is {jtype}: {_REFUSED_FIX[jtype]}; make it "
                f'type="fixed" in the URDF (lock it) or load a fixed-base model of the robot',
                element=name,
                joint_type=jtype,
            )
    for name, target in summary.mimic.items():
        if mimic == "independent":
            break
        raise UnsupportedJointError(
            f"{source}: joint '{name}' mimics joint '{target}' (<mimic>); mimic joints are "
            "not simulated: pass mimic='independent' to load_robot to simulate it as an "
            f"independent joint, remove the <mimic> element, or make '{name}' fixed",
            element=name,
            joint_type="mimic",
        )


def unbounded_revolute_text(text: str, summary: UrdfSummary) -> str:
    """Return the URDF with every continuous joint written as a revolute joint.

    Pinocchio models a continuous joint by (cos q, sin q) (``JointModelRUB*``: nq = 2,
    nv = 1); the same joint as a revolute one has the angle itself as its coordinate
    (nq = nv = 1) and identical dynamics, so every part of the toolkit works unchanged and
    angles are unwrapped by construction. Velocity and effort limits are kept; the position
    limits written here (+-1e300) are replaced by +-inf after the build
    (:func:`unbounded_limits`). The text is returned unchanged without continuous joints.
    """
    continuous = [j for j, t in summary.joint_types.items() if t == "continuous"]
    if not continuous:
        return text
    root = ET.fromstring(text)
    for joint in root.findall("joint"):
        if joint.get("type") != "continuous":
            continue
        joint.set("type", "revolute")
        lim = joint.find("limit")
        if lim is None:
            lim = ET.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
        lim.set("lower", "-1e300")
        lim.set("upper", "1e300")
    return ET.tostring(root, encoding="unicode")


def unbounded_limits(model: Any, summary: UrdfSummary) -> None:
    """Set the position limits of the joints that were continuous in the file to +-inf."""
    for j in range(1, model.njoints):
        if summary.joint_types.get(model.names[j]) == "continuous":
            iq = model.idx_qs[j]
            model.lowerPositionLimit[iq] = -math.inf
            model.upperPositionLimit[iq] = math.inf


# ------------------------------------------------------------------------------ model


def verify_model(model: Any, summary: UrdfSummary, source: str, data: Any = None) -> None:
    """Compare the model Pinocchio built with what the file says; ModelError on a difference.

    A backstop behind :func:`check_urdf_text`: whatever urdfdom silently dropped or misread
    (an ``<inertial>``, a joint) shows up here as a wrong mass, centre of mass, inertia,
    joint placement, axis or joint count. Tolerance: 1e-9 relative to each quantity's scale.
    ``data`` (a ``model.createData()``, costly for large models) is made when not given.
    """
    import pinocchio as pin

    dropped = (
        "; Pinocchio's URDF parser dropped or misread a number of the file (its message is "
        "on stderr): write every number as a plain decimal and vectors as 3 numbers "
        "separated by single spaces"
    )
    names = [model.names[j] for j in range(1, model.njoints)]
    expected = sorted(summary.placements)
    if sorted(names) != expected or int(model.nv) != summary.dof:
        raise ModelError(
            f"{source}: Pinocchio built joints {names} (nv={model.nv}); the file has "
            f"{expected} (nv={summary.dof}){dropped}"
        )
    for j in range(model.njoints):
        jname = "" if j == 0 else model.names[j]
        body = summary.bodies[jname]
        got = model.inertias[j]
        label = f"body of joint '{jname}'" if j else "root body"
        label += f" (links {', '.join(body.links)})"
        scale_m = max(body.mass, 1e-300)
        if abs(got.mass - body.mass) > 1e-9 * scale_m + 1e-15:
            raise ModelError(
                f"{source}: {label}: Pinocchio has mass {got.mass!r} kg, the file says "
                f"{body.mass!r} kg{dropped}",
                element=body.links[0],
            )
        if body.mass > 0.0:
            scale_c = max(np.abs(body.com).max(), 1e-3)
            scale_i = max(np.abs(body.inertia).max(), 1e-12 * body.mass)
            if np.abs(got.lever - body.com).max() > 1e-9 * scale_c or (
                np.abs(got.inertia - body.inertia).max() > 1e-9 * scale_i
            ):
                raise ModelError(
                    f"{source}: {label}: Pinocchio has centre of mass {got.lever.tolist()} m "
                    f"and inertia {got.inertia.tolist()} kg m^2, the file says "
                    f"{body.com.tolist()} and {body.inertia.tolist()}{dropped}",
                    element=body.links[0],
                )
    data = model.createData() if data is None else data
    pin.computeJointJacobians(model, data, pin.neutral(model))
    for j in range(1, model.njoints):
        jname = model.names[j]
        placement = model.jointPlacements[j]
        T = summary.placements[jname]
        scale = max(np.abs(T[:3, 3]).max(), 1.0)
        if (
            np.abs(placement.rotation - T[:3, :3]).max() > 1e-9
            or np.abs(placement.translation - T[:3, 3]).max() > 1e-9 * scale
        ):
            raise ModelError(
                f"{source}: joint '{jname}': Pinocchio places it at "
                f"{placement.translation.tolist()} m, the file at {T[:3, 3].tolist()}{dropped}",
                element=jname,
            )
        jtype = summary.joint_types[jname]
        if jtype in _MOVING_TYPES:
            J = np.reshape(pin.getJointJacobian(model, data, j, pin.LOCAL), (6, -1))
            S = J[:, model.idx_vs[j]]  # eigenpy returns (6,) for nv = 1
            a = summary.axes[jname]
            want = np.concatenate([np.zeros(3), a] if jtype != "prismatic" else [a, np.zeros(3)])
            if np.abs(S - want).max() > 1e-9:
                raise ModelError(
                    f"{source}: joint '{jname}': Pinocchio moves it along {S.tolist()}, the "
                    f"file's axis is {a.tolist()}{dropped}",
                    element=jname,
                )
