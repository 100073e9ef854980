"""Parameters of the paper's Puma 600 (first three joints) and the URDF generated from them.

One typed source: :class:`Puma600Parameters` holds Table I of the paper (masses, lengths,
friction) and the values the paper does not give (centres of mass, inertias, limits,
geometry), each with its source in the field comment and in ``docs/model.md``.
:func:`puma600_urdf` turns it into URDF text. ``python -m puma_fuzzy.puma600`` writes
``urdf/puma600.urdf``; ``--check`` exits 1 when the committed file differs from a fresh
generation.

Frames (world z up; at q = 0 the arm is an "L": upper arm horizontal along +x, forearm
vertical up; positive q2, q3 lift the arm; the same zero and signs as the Robotics Toolbox
``Puma560`` [CA94] model, so its joint ranges apply unchanged):

* ``base_link`` (fixed pedestal) -> joint ``waist`` at height ``base_height``, axis z;
* ``link1`` (trunk) -> joint ``shoulder`` at (0, -r2, 0), rotated rpy (pi/2, 0, 0), so the
  joint axis z2 is world -y and y2 is world +z at q = 0;
* ``link2`` (upper arm, along x2) -> joint ``elbow`` at (d3, 0, 0), axis z2 (parallel);
* ``link3`` (forearm, along y3) -> fixed joint ``wrist_center`` at (0, a, 0) ->
  ``end_effector`` (massless frame at the wrist centre).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from .._files import atomic_write_text
from ..errors import ModelError

Vec3 = tuple[float, float, float]
#: (ixx, iyy, izz, ixy, ixz, iyz) about the centre of mass, in the link frame, kg m^2.
Inertia6 = tuple[float, float, float, float, float, float]
RGBA = tuple[float, float, float, float]

_DEG = math.pi / 180.0

# --- [CA94] (Corke & Armstrong-Helouvry 1994, Robotics Toolbox Puma560) values used below ---
_CA94_M2, _CA94_M3 = 17.4, 4.8  # kg
# Link 2 about its COM, DH frame {2} axes == our link2 axes: (along arm, "up", joint axis).
_CA94_I2 = (0.13, 0.524, 0.539)
# Link 3 about its COM in DH frame {3} is (0.066, 0.086, 0.0125) = (in-plane normal, joint
# axis, along forearm); in our link3 axes (x3 in-plane normal, y3 along forearm, z3 joint
# axis) that is (0.066, 0.0125, 0.086). It breaks the triangle inequality
# (0.066 + 0.0125 < 0.086), so the axial moment is raised to 0.025 (second moment of 0.0025
# kg m^2 across the forearm's thickness, a 0.08 m wide bar) keeping the two others.
_CA94_I3_FIXED = (0.066, 0.025, 0.086)
_CA94_D3 = 0.15005  # m, [CA94] lateral offset of the forearm from the joint-1 axis
_TABLE_R2 = 0.149  # m, Table I


def _scaled(inertia: tuple[float, float, float], ratio: float) -> Inertia6:
    """Principal moments scaled by a mass ratio (same shape, Table I mass), no products."""
    return (inertia[0] * ratio, inertia[1] * ratio, inertia[2] * ratio, 0.0, 0.0, 0.0)


def _trunk_inertia(mass: float, izz: float, height: float) -> Inertia6:
    """Uniform solid cylinder of given mass and height whose axial moment is izz."""
    radius_sq = 2.0 * izz / mass
    ixx = mass * (3.0 * radius_sq + height**2) / 12.0
    return (ixx, ixx, izz, 0.0, 0.0, 0.0)


_M1, _M2, _M3 = 10.521, 10.236, 8.767  # kg, Table I
_TRUNK_HEIGHT = 0.25  # m, visual trunk below the shoulder axis (our choice)


@dataclass(frozen=True)
class Puma600Parameters:
    """Physical and visual parameters of the three-joint Puma (SI units).

    Link frames are described in the module docstring; COMs and inertias are expressed in
    them (inertia about the COM, axes of the link frame).
    """

    name: str = "puma600"
    # Table I of the paper (masses, kg; lengths, m).
    m1: float = _M1
    m2: float = _M2
    m3: float = _M3
    r2: float = _TABLE_R2  # lateral shoulder offset, along the joint-2 axis
    d3: float = 0.432  # upper arm, joint-2 axis to joint-3 axis
    a: float = 0.431  # forearm, joint-3 axis to the wrist centre
    # Table I friction: viscous Fv (N m s/rad) and dry (Coulomb) Fc (N m), per joint.
    viscous_friction: Vec3 = (2.52, 7.0, 1.75)
    coulomb_friction: Vec3 = (3.6, 10.0, 2.5)
    # Not in the paper. Shoulder-axis height above the mounting surface: [CA94]/RTB 0.672 m.
    base_height: float = 0.672
    # Link 1: COM on the joint-1 axis (it then adds nothing to gravity or coupling), Izz about
    # the axis = 0.35 kg m^2 [CA94]; Ixx = Iyy of a uniform cylinder with that Izz and the
    # Table I mass, 0.25 m high (they never enter the 3-joint dynamics: link 1 only spins
    # about z).
    com1: Vec3 = (0.0, 0.0, -_TRUNK_HEIGHT / 2.0)
    inertia1: Inertia6 = _trunk_inertia(_M1, 0.35, _TRUNK_HEIGHT)
    # Link 2: [CA94] COM kept at the same place relative to the joint axes (0.068 m along the
    # arm from the shoulder axis, AKB86; 0.006 m "up"; 0.2275 m lateral from the joint-1
    # axis, i.e. 0.2275 - r2 from our link2 origin); [CA94] principal moments scaled by
    # m2 / 17.4 (same radii of gyration, Table I mass).
    com2: Vec3 = (0.068, 0.006, 0.2275 - _TABLE_R2)
    inertia2: Inertia6 = _scaled(_CA94_I2, _M2 / _CA94_M2)
    # Link 3: [CA94] COM (0.070 m up the forearm from the elbow axis, 0.0141 m lateral beyond
    # the [CA94] forearm plane at 0.15005 m); moments _CA94_I3_FIXED scaled by m3 / 4.8.
    com3: Vec3 = (0.0, 0.070, 0.0141 + _CA94_D3 - _TABLE_R2)
    inertia3: Inertia6 = _scaled(_CA94_I3_FIXED, _M3 / _CA94_M3)
    # Reflected motor (rotor) inertia Jm G^2 at the link side, [CA94] Jm = 200e-6 kg m^2,
    # G = -62.6111, 107.815, -53.7063. Applied to Pinocchio's model.armature only when
    # armature=True (off by default: the paper's model (1) has no rotor term, and a URDF
    # cannot carry it, so load_robot(PUMA_URDF) and load_puma() agree).
    armature: bool = False
    motor_inertia: Vec3 = (200e-6 * 62.6111**2, 200e-6 * 107.815**2, 200e-6 * 53.7063**2)
    # Joint ranges (rad): Robotics Toolbox Puma560 qlim (Wang & Chen 1991), same zero/sign.
    q_min: Vec3 = (-160.0 * _DEG, -45.0 * _DEG, -225.0 * _DEG)
    q_max: Vec3 = (160.0 * _DEG, 225.0 * _DEG, 45.0 * _DEG)
    # Velocity limits (rad/s): assumed motor top speed 3000 rpm / |G| of [CA94] (assumption,
    # see docs/model.md).
    v_max: Vec3 = (
        3000.0 * 2 * math.pi / 60 / 62.6111,
        3000.0 * 2 * math.pi / 60 / 107.815,
        3000.0 * 2 * math.pi / 60 / 53.7063,
    )
    # Effort limits (N m): peak joint torques quoted for the Puma 560 (97.6, 186.4, 89.4),
    # about 1.6-1.7 N m of motor torque times |G| of [CA94] (see docs/model.md).
    tau_max: Vec3 = (97.6, 186.4, 89.4)
    # Colours (RGBA) of pedestal, trunk, upper arm, forearm, wrist marker.
    colors: tuple[RGBA, RGBA, RGBA, RGBA, RGBA] = (
        (0.25, 0.25, 0.28, 1.0),
        (0.80, 0.80, 0.82, 1.0),
        (0.85, 0.45, 0.10, 1.0),
        (0.15, 0.40, 0.75, 1.0),
        (0.85, 0.10, 0.10, 1.0),
    )

    def __post_init__(self) -> None:
        from .urdf_check import check_inertia

        def fail(field: str, value: object, rule: str) -> None:
            raise ModelError(f"Puma600Parameters.{field}={value!r}: {rule}", element=field)

        for field in ("m1", "m2", "m3", "r2", "d3", "a", "base_height"):
            value = getattr(self, field)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                fail(field, value, "must be a finite number > 0 (kg or m)")
        vectors = (
            "viscous_friction",
            "coulomb_friction",
            "com1",
            "com2",
            "com3",
            "motor_inertia",
            "q_min",
            "q_max",
            "v_max",
            "tau_max",
        )
        for field in vectors:
            value = getattr(self, field)
            if len(value) != 3 or not all(math.isfinite(float(x)) for x in value):
                fail(field, value, "must be 3 finite numbers (one per joint or x, y, z)")
        for field in ("viscous_friction", "coulomb_friction", "motor_inertia"):
            if min(getattr(self, field)) < 0:
                fail(field, getattr(self, field), "must be >= 0 for every joint")
        for field in ("v_max", "tau_max"):
            if min(getattr(self, field)) <= 0:
                fail(field, getattr(self, field), "must be > 0 for every joint")
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max, strict=True)):
            fail("q_min", self.q_min, f"must be < q_max={self.q_max} for every joint")
        for i in (1, 2, 3):
            inertia = getattr(self, f"inertia{i}")
            if len(inertia) != 6:
                fail(f"inertia{i}", inertia, "must be (ixx, iyy, izz, ixy, ixz, iyz), kg m^2")
            check_inertia(f"link{i}", getattr(self, f"m{i}"), _matrix(inertia))
        if len(self.colors) != 5 or any(len(c) != 4 for c in self.colors):
            fail("colors", self.colors, "must be 5 RGBA tuples")


def _matrix(i: Inertia6) -> list[list[float]]:
    ixx, iyy, izz, ixy, ixz, iyz = (float(x) for x in i)
    return [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]


class UnknownParameterError(ModelError, TypeError):
    """An override names no field of :class:`Puma600Parameters`."""


def parameter_names() -> tuple[str, ...]:
    """Names of the fields that ``load_puma(**overrides)`` accepts."""
    return tuple(f.name for f in dataclasses.fields(Puma600Parameters))


def make_parameters(**overrides: object) -> Puma600Parameters:
    """Default parameters with some fields replaced; unknown names raise UnknownParameterError."""
    valid = parameter_names()
    unknown = sorted(set(overrides) - set(valid))
    if unknown:
        raise UnknownParameterError(
            f"unknown Puma600Parameters field(s) {', '.join(map(repr, unknown))}; "
            f"valid fields: {', '.join(valid)}",
            element=unknown[0],
        )
    return dataclasses.replace(Puma600Parameters(), **overrides)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- URDF text


def _f(x: float) -> str:
    """Shortest round-trip decimal of x (deterministic across runs)."""
    x = float(x)
    return "0" if x == 0 else repr(x)


def _v(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(_f(x) for x in values)


def _box(size: Vec3) -> str:
    return f'<box size="{_v(size)}"/>'


def _cyl(radius: float, length: float) -> str:
    return f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/>'


def _sphere(radius: float) -> str:
    return f'<sphere radius="{_f(radius)}"/>'


def _shapes(shapes: list[tuple[str, str, Vec3, Vec3]], material: str) -> list[str]:
    """Visual + collision elements for (label, geometry, xyz, rpy) shapes."""
    out = []
    for label, geometry, xyz, rpy in shapes:
        origin = f'<origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>'
        out.append(
            f'    <visual name="{label}">\n      {origin}\n      <geometry>{geometry}</geometry>\n'
            f'      <material name="{material}"/>\n    </visual>'
        )
        out.append(
            f'    <collision name="{label}">\n      {origin}\n'
            f"      <geometry>{geometry}</geometry>\n    </collision>"
        )
    return out


def _inertial(mass: float, com: Vec3, inertia: Inertia6) -> str:
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_v(com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" '
        f'iyy="{_f(iyy)}" iyz="{_f(iyz)}" izz="{_f(izz)}"/>\n'
        "    </inertial>"
    )


def _link(name: str, body: list[str]) -> str:
    return f'  <link name="{name}">\n' + "\n".join(body) + "\n  </link>"


def _revolute(
    p: Puma600Parameters, i: int, name: str, parent: str, child: str, xyz: Vec3, rpy: Vec3
) -> str:
    j = i - 1
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
        '    <axis xyz="0 0 1"/>\n'
        f'    <limit lower="{_f(p.q_min[j])}" upper="{_f(p.q_max[j])}" '
        f'velocity="{_f(p.v_max[j])}" effort="{_f(p.tau_max[j])}"/>\n'
        f'    <dynamics damping="{_f(p.viscous_friction[j])}" '
        f'friction="{_f(p.coulomb_friction[j])}"/>\n'
        "  </joint>"
    )


def puma600_urdf(params: Puma600Parameters | None = None) -> str:
    """URDF text of the three-joint Puma for ``params`` (defaults: Table I + documented choices).

    Visual and collision geometry are primitives (no meshes). ``damping``/``friction`` carry
    Fv and Fc; Pinocchio reads but never applies them (the toolkit's Robot does).
    """
    p = params if params is not None else Puma600Parameters()
    half_pi = math.pi / 2.0
    r_x90: Vec3 = (half_pi, 0.0, 0.0)  # cylinder axis z -> -y (shoulder housing in link1)
    none: Vec3 = (0.0, 0.0, 0.0)
    pedestal_len = max(p.base_height - _TRUNK_HEIGHT, 0.05)
    upper_lat = p.com2[2]  # upper arm drawn around its COM plane (outside the forearm)
    mats = ["pedestal", "trunk", "upper_arm", "forearm", "wrist"]

    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by `python -m puma_fuzzy.puma600` from Puma600Parameters; do not edit."
        " Sources of every value: docs/model.md. -->",
        f'<robot name="{p.name}">',
    ]
    for mat, rgba in zip(mats, p.colors, strict=True):
        lines.append(f'  <material name="{mat}">\n    <color rgba="{_v(rgba)}"/>\n  </material>')

    lines.append(
        _link(
            "base_link",
            _shapes(
                [
                    ("floor_plate", _box((0.45, 0.45, 0.02)), (0.0, 0.0, 0.01), none),
                    ("pedestal", _cyl(0.1, pedestal_len), (0.0, 0.0, pedestal_len / 2.0), none),
                ],
                "pedestal",
            ),
        )
    )
    lines.append(_revolute(p, 1, "waist", "base_link", "link1", (0.0, 0.0, p.base_height), none))

    lines.append(
        _link(
            "link1",
            [_inertial(p.m1, p.com1, p.inertia1)]
            + _shapes(
                [
                    ("trunk", _cyl(0.09, _TRUNK_HEIGHT), (0.0, 0.0, -_TRUNK_HEIGHT / 2.0), none),
                    (
                        "shoulder_housing",
                        _cyl(0.1, p.r2 + 0.06),
                        (0.0, -(p.r2 - 0.06) / 2.0, 0.0),
                        r_x90,
                    ),
                ],
                "trunk",
            ),
        )
    )
    lines.append(_revolute(p, 2, "shoulder", "link1", "link2", (0.0, -p.r2, 0.0), r_x90))

    lines.append(
        _link(
            "link2",
            [_inertial(p.m2, p.com2, p.inertia2)]
            + _shapes(
                [
                    (
                        "upper_arm",
                        _box((p.d3 + 0.16, 0.12, 0.08)),
                        (p.d3 / 2.0, 0.0, upper_lat),
                        none,
                    ),
                    (
                        "shoulder_disc",
                        _cyl(0.09, upper_lat + 0.08),
                        (0.0, 0.0, upper_lat / 2.0),
                        none,
                    ),
                    (
                        "elbow_disc",
                        _cyl(0.065, upper_lat + 0.08),
                        (p.d3, 0.0, upper_lat / 2.0),
                        none,
                    ),
                ],
                "upper_arm",
            ),
        )
    )
    lines.append(_revolute(p, 3, "elbow", "link2", "link3", (p.d3, 0.0, 0.0), none))

    lines.append(
        _link(
            "link3",
            [_inertial(p.m3, p.com3, p.inertia3)]
            + _shapes(
                [
                    (
                        "forearm",
                        _box((0.07, p.a + 0.08, 0.07)),
                        (0.0, (p.a - 0.08) / 2.0, 0.0),
                        none,
                    ),
                ],
                "forearm",
            ),
        )
    )
    lines.append(
        '  <joint name="wrist_center" type="fixed">\n'
        '    <parent link="link3"/>\n    <child link="end_effector"/>\n'
        f'    <origin xyz="0 {_f(p.a)} 0" rpy="0 0 0"/>\n'
        "  </joint>"
    )
    lines.append(
        _link("end_effector", _shapes([("wrist_marker", _sphere(0.05), none, none)], "wrist"))
    )
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- command line


def default_urdf_path() -> Path:
    """``<repo>/urdf/puma600.urdf`` (the committed file, in a source checkout)."""
    return Path(__file__).resolve().parents[2] / "urdf" / "puma600.urdf"


def main(argv: list[str] | None = None) -> int:
    """Write (or with --check, compare) the committed URDF. Returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m puma_fuzzy.model.puma600",
        description="Generate urdf/puma600.urdf from Puma600Parameters.",
    )
    parser.add_argument("--output", type=Path, default=default_urdf_path(), help="URDF path")
    parser.add_argument(
        "--check",
        action="store_true",
        help="do not write; exit 1 if the file differs from a fresh generation",
    )
    args = parser.parse_args(argv)
    text = puma600_urdf()
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.is_file() else None
        if current != text:
            print(
                f"{args.output} is out of date; run `python -m puma_fuzzy.model.puma600`",
                file=sys.stderr,
            )
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.output, text, what="URDF file")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
