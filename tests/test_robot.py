"""Loading robots: identity, ABA/RNEA consistency, limits, and every documented error."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.resources import example_robot_data_dir


def test_import_python_snippet_from_readme(two_link):
    np.testing.assert_allclose(
        two_link.mass_matrix([0.1, 0.2]), p.TwoLinkArm.paper().mass_matrix([0.1, 0.2]), rtol=1e-12
    )


UR5_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def _urdf_moving_mass(robot: p.Robot) -> float:
    """Sum of <mass> over links that some non-fixed joint moves: an independent count.

    Links welded to the root (the base) do not move and Pinocchio leaves them out.
    """
    from lxml import etree

    root = etree.fromstring(robot.urdf_xml.encode())
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), j.get("type")) for j in root.findall("joint")}

    def moves(link: str) -> bool:
        while link in parent:
            link, kind = parent[link]
            if kind != "fixed":
                return True
        return False

    return sum(
        float(link.find("inertial/mass").get("value"))
        for link in root.findall("link")
        if link.find("inertial/mass") is not None and moves(link.get("name"))
    )


@pytest.mark.parametrize(
    "name, joints, mass",
    [("two_link", ["joint1", "joint2"], 15.0), ("ur5", UR5_JOINTS, 16.994), ("panda", PANDA_JOINTS, 16.822)],
    ids=["two_link", "ur5", "panda"],
)
def test_loaded_robot_is_the_right_one(name, joints, mass):
    robot = p.load_robot(name)
    assert robot.joint_names == joints
    assert robot.nq == robot.nv == len(joints)
    assert robot.total_mass == pytest.approx(mass, abs=5e-3)
    assert robot.total_mass == pytest.approx(_urdf_moving_mass(robot), rel=1e-9)


def test_panda_fingers_locked_by_default_and_on_request(panda):
    assert "panda_finger_joint1" not in panda.joint_names
    assert set(panda.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    # finger 2 mimics finger 1: it cannot be an independent joint, so it is refused by name unless locked.
    with pytest.raises(p.UnsupportedJointError, match="'panda_finger_joint2' mimics joint 'panda_finger_joint1'"):
        p.load_robot("panda", locked_joints=[])
    full = p.load_robot("panda", locked_joints=["panda_finger_joint2"])
    assert full.nv == 8 and full.joint_names[-1] == "panda_finger_joint1"
    explicit = p.load_robot("panda", locked_joints={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})
    assert explicit.nv == 7
    # Locking keeps the fingers' mass on the hand.
    assert explicit.total_mass == pytest.approx(full.total_mass, rel=1e-12)


@pytest.mark.parametrize("fixture", ["ur5", "panda", "two_link"])
def test_aba_and_rnea_invert_each_other(request, fixture):
    robot = request.getfixturevalue(fixture)
    rng = np.random.default_rng(11)
    lower, upper = robot.position_limits
    lo, hi = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    for _ in range(100):
        q = rng.uniform(lo, hi)
        v = rng.uniform(-2, 2, robot.nv)
        tau = rng.uniform(-50, 50, robot.nv)
        a = robot.forward_dynamics(q, v, tau)
        np.testing.assert_allclose(robot.inverse_dynamics(q, v, a), tau, rtol=1e-9, atol=1e-8)
        m = robot.mass_matrix(q)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=0)
        np.testing.assert_allclose(robot.inverse_mass_matrix(q) @ m, np.eye(robot.nv), atol=1e-9)
        np.testing.assert_allclose(m @ a + robot.nonlinear_effects(q, v), tau, rtol=1e-9, atol=1e-8)


def test_continuous_joints_load_as_angles():
    kinova = p.load_robot("kinova")
    assert kinova.nq == kinova.nv == 6
    assert set(kinova.continuous_joints) == {"j2s6s200_joint_1", "j2s6s200_joint_4", "j2s6s200_joint_6"}
    lower, upper = kinova.position_limits
    assert np.isinf(upper[0]) and np.isinf(lower[0]) and np.isfinite(upper[1])


CONTINUOUS_URDF = """<robot name="wheel">
  <link name="base"/>
  <link name="arm"><inertial><origin xyz="0.5 0 0"/><mass value="2.0"/>
    <inertia ixx="0.01" iyy="0.2" izz="0.2" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/></joint>
</robot>"""


def test_urdf_string_source_and_continuous_joint():
    robot = p.load_robot(CONTINUOUS_URDF)
    assert robot.nq == 1 and robot.joint_names == ["spin"]
    # Horizontal rotation about z: M = I_zz + m·c² = 0.2 + 2·0.25.
    assert robot.mass_matrix([3.0])[0, 0] == pytest.approx(0.7, rel=1e-12)


def test_gravity_override(two_link):
    flat = p.load_robot("two_link", gravity=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(flat.gravity_torque([0.3, 0.4]), 0.0, atol=1e-12)
    assert np.linalg.norm(two_link.gravity_torque([0.3, 0.4])) > 10


def test_available_robots_all_load():
    names = p.available_robots()
    assert names[0] == "two_link" and {"ur5", "panda"} <= set(names)
    for name in names:
        robot = p.load_robot(name)
        assert robot.nv >= 1 and robot.total_mass > 0


def test_example_robot_data_found():
    erd = example_robot_data_dir()
    assert erd is not None and (erd / "robots" / "ur_description").is_dir()


# -- errors -----------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(p.RobotFileNotFoundError, match="nope.urdf") as info:
        p.load_robot(missing)
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, p.PdtilcError)


def test_malformed_xml_reports_line(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x">\n  <link name="a">\n  <joint name="j"\n</robot>\n')
    with pytest.raises(p.URDFParseError, match=r"line \d+"):
        p.load_robot(bad)


def test_xml_that_is_not_urdf():
    with pytest.raises(p.URDFParseError, match="not <robot>"):
        p.load_robot("<html><body/></html>")


def test_unknown_robot_lists_valid_names():
    with pytest.raises(p.UnknownRobotError, match="unknown robot 'ur55'.*'two_link'.*'ur5'"):
        p.load_robot("ur55")


def test_no_actuated_joint():
    xml = '<robot name="rock"><link name="base"/></robot>'
    with pytest.raises(p.NoActuatedJointError, match="no actuated joint"):
        p.load_robot(xml)


def test_everything_locked_is_no_actuated_joint():
    with pytest.raises(p.NoActuatedJointError, match="after locking"):
        p.load_robot("two_link", locked_joints=["joint1", "joint2"])


def test_unknown_locked_joint_lists_joints():
    with pytest.raises(p.UnknownJointError, match="'elbow'.*'joint1', 'joint2'"):
        p.load_robot("two_link", locked_joints=["elbow"])


def test_floating_base_refused():
    xml = """<robot name="drone"><link name="world"/><link name="body"><inertial><mass value="1"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="float" type="floating"><parent link="world"/><child link="body"/></joint></robot>"""
    with pytest.raises(p.UnsupportedJointError, match="'float'"):
        p.load_robot(xml)


def test_planar_joint_refused():
    xml = """<robot name="slider"><link name="world"/><link name="body"><inertial><mass value="1"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="plane" type="planar"><parent link="world"/><child link="body"/><axis xyz="0 0 1"/>
      </joint></robot>"""
    with pytest.raises(p.UnsupportedJointError, match="multi-DoF"):
        p.load_robot(xml)


def test_pinocchio_failure_is_reraised_as_own_type():
    xml = (
        '<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
        '<child link="missing"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
        "</joint></robot>"
    )
    with pytest.raises(p.URDFParseError) as info:
        p.load_robot(xml)
    assert info.value.__cause__ is not None


@pytest.mark.parametrize(
    "method, args, expected",
    [
        ("mass_matrix", ([0.0],), r"q must have shape \(2,\), got shape \(1,\)"),
        ("nonlinear_effects", ([0.0, 0.0], [0.0, 0.0, 0.0]), r"v must have shape \(2,\)"),
        (
            "forward_dynamics",
            ([0.0, 0.0], [0.0, 0.0], [[1.0, 2.0]]),
            r"tau must have shape \(2,\), got shape \(1, 2\)",
        ),
        ("inverse_dynamics", ([0.0, 0.0], [0.0, 0.0], 3.0), r"a must have shape \(2,\), got shape \(\)"),
    ],
)
def test_wrong_shapes_name_expected_shape(two_link, method, args, expected):
    with pytest.raises(p.ShapeError, match=expected):
        getattr(two_link, method)(*args)
