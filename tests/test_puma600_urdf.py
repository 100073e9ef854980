"""The committed Puma 600 URDF against Table I, [CA94], a second parser (yourdfpy) and geometry."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

import puma_fuzzy
from puma_fuzzy.model import puma600
from puma_fuzzy.model.puma600 import Puma600Parameters, puma600_urdf

# Table I of the paper (values typed from the paper, not from our code).
TABLE_I_MASSES = {"link1": 10.521, "link2": 10.236, "link3": 8.767}  # kg
TABLE_I_VISCOUS = {"waist": 2.52, "shoulder": 7.0, "elbow": 1.75}  # N m s/rad
TABLE_I_DRY = {"waist": 3.6, "shoulder": 10.0, "elbow": 2.5}  # N m
R2, D3, A = 0.149, 0.432, 0.431  # m
BASE_HEIGHT = 0.672  # m, Robotics Toolbox Puma560 "mounting surface to shoulder axis"


@pytest.fixture(scope="module")
def root() -> ET.Element:
    return ET.parse(puma_fuzzy.PUMA_URDF).getroot()


def _joint(root: ET.Element, name: str) -> ET.Element:
    (joint,) = [j for j in root.findall("joint") if j.get("name") == name]
    return joint


def _xyz(elem: ET.Element | None, attr: str = "xyz") -> np.ndarray:
    assert elem is not None
    return np.array([float(x) for x in elem.get(attr, "0 0 0").split()])


def test_puma_urdf_path_resolves_to_the_source_tree():
    assert puma_fuzzy.PUMA_URDF.is_file()
    assert puma_fuzzy.PUMA_URDF.name == "puma600.urdf"
    assert puma_fuzzy.PUMA_URDF.parent.name == "urdf"


def test_committed_file_equals_a_fresh_generation():
    assert puma_fuzzy.PUMA_URDF.read_text(encoding="utf-8") == puma600_urdf()


def test_check_flag(tmp_path, capsys):
    out = tmp_path / "p.urdf"
    assert puma600.main(["--output", str(out), "--check"]) == 1  # missing file differs
    assert puma600.main(["--output", str(out)]) == 0
    assert puma600.main(["--output", str(out), "--check"]) == 0
    out.write_text(out.read_text().replace("10.236", "10.237"))
    assert puma600.main(["--output", str(out), "--check"]) == 1
    assert "out of date" in capsys.readouterr().err


def test_masses_are_table_i(root):
    for link in root.findall("link"):
        mass = link.find("inertial/mass")
        if link.get("name") in TABLE_I_MASSES:
            assert float(mass.get("value")) == TABLE_I_MASSES[link.get("name")]
        else:
            assert mass is None  # base and end-effector frame carry no mass


def test_lengths_are_table_i(root):
    np.testing.assert_allclose(_xyz(_joint(root, "waist").find("origin")), [0, 0, BASE_HEIGHT])
    np.testing.assert_allclose(_xyz(_joint(root, "shoulder").find("origin")), [0, -R2, 0])
    np.testing.assert_allclose(_xyz(_joint(root, "elbow").find("origin")), [D3, 0, 0])
    np.testing.assert_allclose(_xyz(_joint(root, "wrist_center").find("origin")), [0, A, 0])


def test_friction_is_table_i(root):
    for name in TABLE_I_VISCOUS:
        dyn = _joint(root, name).find("dynamics")
        assert float(dyn.get("damping")) == TABLE_I_VISCOUS[name]
        assert float(dyn.get("friction")) == TABLE_I_DRY[name]


def test_joint_ranges_are_robotics_toolbox_qlim(root):
    # Robotics Toolbox Puma560 qlim, degrees (Wang & Chen 1991): same zero and sign as ours.
    qlim_deg = {"waist": (-160, 160), "shoulder": (-45, 225), "elbow": (-225, 45)}
    for name, (lo, hi) in qlim_deg.items():
        lim = _joint(root, name).find("limit")
        assert float(lim.get("lower")) == pytest.approx(math.radians(lo), rel=1e-15)
        assert float(lim.get("upper")) == pytest.approx(math.radians(hi), rel=1e-15)
        assert float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0


def test_inertias_are_physical_and_link1_keeps_ca94_axial_moment(root):
    for link in root.findall("link"):
        inertia = link.find("inertial/inertia")
        if inertia is None:
            continue
        g = {k: float(inertia.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
        tensor = np.array(
            [
                [g["ixx"], g["ixy"], g["ixz"]],
                [g["ixy"], g["iyy"], g["iyz"]],
                [g["ixz"], g["iyz"], g["izz"]],
            ]
        )
        principal = np.linalg.eigvalsh(tensor)
        assert principal.min() > 0
        assert principal[0] + principal[1] >= principal[2]
    link1 = [lk for lk in root.findall("link") if lk.get("name") == "link1"][0]
    com = _xyz(link1.find("inertial/origin"))
    assert com[0] == 0 and com[1] == 0  # on the joint-1 axis: Izz about the axis is the COM's
    assert float(link1.find("inertial/inertia").get("izz")) == 0.35  # [CA94]


def test_link2_and_link3_keep_ca94_radii_of_gyration(root):
    # [CA94] (17.4 kg, 4.8 kg): Izz about the joint-parallel axis 0.539 and 0.086 kg m^2.
    links = {lk.get("name"): lk for lk in root.findall("link")}
    for name, ca94_mass, ca94_izz in (("link2", 17.4, 0.539), ("link3", 4.8, 0.086)):
        izz = float(links[name].find("inertial/inertia").get("izz"))
        assert izz / TABLE_I_MASSES[name] == pytest.approx(ca94_izz / ca94_mass, rel=1e-12)


def test_geometry_is_primitives_coloured_per_link(root):
    materials = {m.get("name"): m.find("color").get("rgba") for m in root.findall("material")}
    assert len(set(materials.values())) == len(materials) >= 5
    assert root.find(".//mesh") is None
    for link in root.findall("link"):
        visuals = link.findall("visual")
        assert visuals, link.get("name")
        assert len(link.findall("collision")) == len(visuals)
        for visual in visuals:
            (shape,) = list(visual.find("geometry"))
            assert shape.tag in ("box", "cylinder", "sphere")
            assert visual.find("material").get("name") in materials


def test_yourdfpy_forward_kinematics_equals_pinocchio(rng):
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(puma_fuzzy.PUMA_URDF), load_meshes=False)
    model = pin.buildModelFromUrdf(str(puma_fuzzy.PUMA_URDF))
    data = model.createData()
    assert list(urdf.actuated_joint_names) == ["waist", "shoulder", "elbow"]
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        urdf.update_cfg(q)
        pin.framesForwardKinematics(model, data, q)
        for link in ("link1", "link2", "link3", "end_effector"):
            expected = urdf.get_transform(link, "base_link")
            got = data.oMf[model.getFrameId(link)].homogeneous
            np.testing.assert_allclose(got, expected, atol=1e-12)


def test_wrist_centre_at_analytic_positions(puma):
    # q = 0: "L" pose, upper arm along +x, forearm up; (0, 90, -90) deg: arm straight up;
    # waist at 90 deg turns the L about z.
    np.testing.assert_allclose(
        puma.frame_position([0, 0, 0]), [D3, -R2, BASE_HEIGHT + A], atol=1e-12
    )
    np.testing.assert_allclose(
        puma.frame_position([0, np.pi / 2, -np.pi / 2]), [0, -R2, BASE_HEIGHT + D3 + A], atol=1e-12
    )
    np.testing.assert_allclose(
        puma.frame_position([np.pi / 2, 0, 0]), [R2, D3, BASE_HEIGHT + A], atol=1e-12
    )
    # positive shoulder rotation lifts the upper arm: the elbow rises by d3 sin(q2)
    elbow = puma.frame_position([0, 0.3, 0], frame="link3")
    np.testing.assert_allclose(
        elbow, [D3 * np.cos(0.3), -R2, BASE_HEIGHT + D3 * np.sin(0.3)], atol=1e-12
    )


def test_armature_adds_reflected_motor_inertia_to_the_diagonal(rng):
    plain = puma_fuzzy.load_puma()
    geared = puma_fuzzy.load_puma(armature=True)
    # [CA94]: Jm = 200e-6 kg m^2 and gear ratios 62.6111, 107.815, 53.7063.
    jm_g2 = 200e-6 * np.array([62.6111, 107.815, 53.7063]) ** 2
    q = rng.uniform(-1, 1, 3)
    np.testing.assert_allclose(
        geared.mass_matrix(q) - plain.mass_matrix(q), np.diag(jm_g2), atol=1e-12
    )
    assert plain.model.armature.tolist() == [0.0, 0.0, 0.0]


def test_parameters_default_is_the_generated_file():
    assert puma_fuzzy.load_puma().parameters == Puma600Parameters()
    assert puma_fuzzy.load_puma().urdf_path == puma_fuzzy.PUMA_URDF


def test_yourdfpy_validates_the_file():
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(puma_fuzzy.PUMA_URDF), load_meshes=False)
    assert urdf.validate()
    masses = {name: link.inertial.mass for name, link in urdf.link_map.items() if link.inertial}
    assert masses == TABLE_I_MASSES
