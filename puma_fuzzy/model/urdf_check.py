"""Structural and physical checks of a URDF, stricter than Pinocchio's parser.

Pinocchio and yourdfpy load some impossible descriptions without complaint (a joint
naming a missing link, an inertia breaking the triangle inequality). :func:`check_urdf_text`
parses the XML itself (``xml.etree``) and raises :class:`~puma_fuzzy.errors.ModelError`
naming the link or joint, the value and the rule broken. It also returns what the
toolkit needs from the file and Pinocchio does not keep faithfully: per-joint limits
(``inf`` where the URDF gives none) and ``<dynamics damping= friction=>``.

Rules (SI units):
    * the file is well-formed XML whose root is ``<robot>``; link and joint names are unique;
    * every joint's ``<parent link=>`` and ``<child link=>`` name an existing link;
    * an ``<inertial>``'s mass m is finite and > 0 (or exactly 0 with an all-zero tensor: the
      common way of writing a massless link);
    * its inertia tensor I (about the centre of mass) is symmetric positive definite and
      its principal moments satisfy the triangle inequalities
      I1 + I2 >= I3 (all permutations), i.e. it is the inertia of some real mass distribution
      (an all-zero tensor, a point mass, is accepted);
    * ``damping`` (viscous, N m s/rad) and ``friction`` (Coulomb, N m) are finite and >= 0;
    * ``<limit lower= upper=>`` have lower <= upper; ``velocity`` and ``effort`` are >= 0.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ModelError

#: Relative tolerance of the triangle-inequality and definiteness tests (rounding in files).
INERTIA_RTOL = 1e-9

_MOVING_TYPES = ("revolute", "continuous", "prismatic")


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
class UrdfSummary:
    """Result of a successful check: robot name, link names, moving joints in file order."""

    name: str
    links: tuple[str, ...]
    joints: dict[str, JointInfo]


def _float_attr(elem: ET.Element, attr: str, default: float, where: str) -> float:
    raw = elem.get(attr)
    if raw is None:
        return default
    try:
        return float(raw)
    except ValueError as exc:
        raise ModelError(
            f"{where}: attribute {attr}={raw!r} is not a number; write a decimal value",
            element=where.split("'")[1] if "'" in where else None,
        ) from exc


def _vector_attr(elem: ET.Element | None, attr: str, n: int, where: str) -> np.ndarray:
    if elem is None or elem.get(attr) is None:
        return np.zeros(n)
    parts = elem.get(attr, "").split()
    try:
        values = np.array([float(p) for p in parts])
    except ValueError as exc:
        raise ModelError(f"{where}: {attr}={elem.get(attr)!r} is not {n} numbers") from exc
    if values.shape != (n,):
        raise ModelError(f"{where}: {attr}={elem.get(attr)!r} must hold {n} numbers")
    return values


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


def _inertia_matrix(elem: ET.Element) -> np.ndarray:
    get = {k: float(elem.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array(
        [
            [get["ixx"], get["ixy"], get["ixz"]],
            [get["ixy"], get["iyy"], get["iyz"]],
            [get["ixz"], get["iyz"], get["izz"]],
        ]
    )


def check_urdf_text(text: str, source: str = "<string>") -> UrdfSummary:
    """Check URDF text; return its summary or raise ModelError.

    Args:
        text: the URDF XML.
        source: file path or label used in messages.

    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"{source}: malformed URDF XML ({exc}); fix the XML syntax") from exc
    if root.tag != "robot":
        raise ModelError(f"{source}: root element is <{root.tag}>, a URDF needs <robot>")

    links: list[str] = []
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise ModelError(f"{source}: a <link> has no name attribute")
        if name in links:
            raise ModelError(f"{source}: link '{name}' is defined twice", element=name)
        links.append(name)
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_elem = inertial.find("mass")
        mass = (
            _float_attr(mass_elem, "value", 0.0, f"link '{name}'") if mass_elem is not None else 0.0
        )
        inertia_elem = inertial.find("inertia")
        try:
            inertia = (
                _inertia_matrix(inertia_elem) if inertia_elem is not None else np.zeros((3, 3))
            )
        except ValueError as exc:
            raise ModelError(
                f"link '{name}': inertia attributes must be numbers", element=name
            ) from exc
        check_inertia(name, mass, inertia)

    link_set = set(links)
    joints: dict[str, JointInfo] = {}
    seen: set[str] = set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        if not name:
            raise ModelError(f"{source}: a <joint> has no name attribute")
        if name in seen:
            raise ModelError(f"{source}: joint '{name}' is defined twice", element=name)
        seen.add(name)
        jtype = joint.get("type", "")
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
            ends[role] = target
        where = f"joint '{name}'"
        dyn = joint.find("dynamics")
        damping = friction = 0.0
        if dyn is not None:
            damping = _float_attr(dyn, "damping", 0.0, where)
            friction = _float_attr(dyn, "friction", 0.0, where)
            for label, value, unit in (
                ("damping", damping, "N m s/rad"),
                ("friction", friction, "N m"),
            ):
                if not math.isfinite(value) or value < 0.0:
                    raise ModelError(
                        f"joint '{name}': {label}={value!r} {unit} must be finite and >= 0 "
                        "(friction dissipates energy; a negative coefficient injects it)",
                        element=name,
                    )
        lim = joint.find("limit")
        inf = math.inf
        lower, upper, velocity, effort = -inf, inf, inf, inf
        if lim is not None:
            if jtype != "continuous":
                lower = _float_attr(lim, "lower", -inf if jtype != "revolute" else 0.0, where)
                upper = _float_attr(lim, "upper", inf if jtype != "revolute" else 0.0, where)
                if jtype == "revolute" and lim.get("lower") is None and lim.get("upper") is None:
                    lower, upper = -inf, inf
            velocity = _float_attr(lim, "velocity", inf, where)
            effort = _float_attr(lim, "effort", inf, where)
            if lower > upper:
                raise ModelError(
                    f"joint '{name}': limit lower={lower} > upper={upper}; swap them",
                    element=name,
                )
            for label, value in (("velocity", velocity), ("effort", effort)):
                if math.isnan(value) or value < 0.0:
                    raise ModelError(
                        f"joint '{name}': limit {label}={value!r} must be >= 0", element=name
                    )
        if jtype in _MOVING_TYPES:
            joints[name] = JointInfo(
                name,
                jtype,
                ends["parent"],
                ends["child"],
                lower,
                upper,
                velocity,
                effort,
                damping,
                friction,
            )
    return UrdfSummary(root.get("name", ""), tuple(links), joints)


def check_urdf_file(path: str | Path) -> UrdfSummary:
    """Check a URDF file; FileNotFoundError if it does not exist, ModelError if it is bad."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF file not found: {str(path)!r}; check the path")
    return check_urdf_text(path.read_text(encoding="utf-8"), source=str(path))
