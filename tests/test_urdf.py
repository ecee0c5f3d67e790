"""URDF models: parsed by yourdfpy (a URDF parser from PyPI), joints and limits equal to
exo_sim's plants, the installed files current, and the forward kinematics against an
independent planar computation from the link lengths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from exo_msgs_py import topics
from exo_ros.robot_description import robot_description, urdf_path
from exo_sim.errors import ConfigError
from exo_sim.kinematics import joint_transforms, link_poses, parse_urdf, quaternion_matrix
from exo_sim.plants import make_plant
from exo_sim.plants.lle import LLELeg
from exo_sim.plants.rax1 import RAX1Nonlinear
from exo_sim.urdf import HIP_SPACING, URDF_ROBOTS, main, urdf_text

yourdfpy = pytest.importorskip("yourdfpy")



@pytest.mark.parametrize("robot", ["lle", "rax1", "rax1_linear"])
def test_urdf_parses_with_every_joint_and_the_plant_limits(robot):
    urdf = yourdfpy.URDF.load(str(urdf_path(robot)), load_meshes=False)
    assert urdf.validate()
    plant = make_plant(robot)
    # joint names = the joint states' names, in plant order
    assert tuple(urdf.actuated_joint_names) == topics.joint_names(robot) == plant.joint_names
    joints = {j.name: j for j in urdf.robot.joints}
    for lim in plant.limits:
        j = joints[lim.name]
        assert j.type == "revolute"
        assert j.limit.lower == lim.q_min and j.limit.upper == lim.q_max
        assert j.limit.velocity == lim.v_max
        if np.isfinite(lim.tau_max):
            assert j.limit.effort == lim.tau_max
    if robot == "rax1_linear":  # the linear model has no torque limit: the URDF has the motor's
        nl = RAX1Nonlinear()
        assert [joints[n].limit.effort for n in nl.joint_names] == [lim.tau_max
                                                                    for lim in nl.limits]


def test_lle_urdf_masses_lengths_and_sign_comment():
    text = robot_description("lle")
    urdf = yourdfpy.URDF.load(str(urdf_path("lle")), load_meshes=False)
    leg = LLELeg()
    links = {link.name: link for link in urdf.robot.links}
    for side in ("left", "right"):
        thigh, shank = links[f"{side}_thigh"], links[f"{side}_shank"]
        assert thigh.inertial.mass == leg.param("m1") and shank.inertial.mass == leg.param("m2")
        assert thigh.inertial.inertia[1, 1] == leg.param("I1")
        assert shank.inertial.inertia[1, 1] == leg.param("I2")
        assert thigh.inertial.origin[2, 3] == -leg.param("d1")
        assert shank.inertial.origin[2, 3] == -leg.param("d2")
    assert "KNEE FLEXION IS NEGATIVE" in text


def test_installed_urdf_files_are_the_generator_output():
    for robot in URDF_ROBOTS:
        assert robot_description(robot) == urdf_text(robot), (
            f"exo_ros/urdf/{robot}.urdf is stale: python -m exo_sim.urdf --write exo_ros/urdf")


def test_generator_cli_writes_files(tmp_path, capsys):
    assert main(["--write", str(tmp_path)]) == 0
    assert (tmp_path / "lle.urdf").read_text() == urdf_text("lle")
    assert main(["rax1"]) == 0
    assert capsys.readouterr().out.endswith(urdf_text("rax1"))


def _planar_leg(l1, l2, q1, q2):
    """Knee and ankle in the hip frame: x forward, z up, leg down at q = 0, flexion +q1,
    knee flexion −q2 (the shank rotates backward)."""
    knee = np.array([l1 * np.sin(q1), 0.0, -l1 * np.cos(q1)])
    ankle = knee + np.array([l2 * np.sin(q1 + q2), 0.0, -l2 * np.cos(q1 + q2)])
    return knee, ankle


def test_lle_forward_kinematics_against_planar_geometry():
    tree = parse_urdf(robot_description("lle"))
    leg = LLELeg()
    l1, l2 = leg.param("l1"), leg.param("l2")
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = {"left_hip": rng.uniform(-0.5, 2.0), "left_knee": rng.uniform(-2.0, 0.1),
             "right_hip": rng.uniform(-0.5, 2.0), "right_knee": rng.uniform(-2.0, 0.1)}
        poses = link_poses(tree, q)
        for side, y in (("left", HIP_SPACING / 2), ("right", -HIP_SPACING / 2)):
            hip = np.array([0.0, y, 0.0])
            knee, ankle = _planar_leg(l1, l2, q[f"{side}_hip"], q[f"{side}_knee"])
            np.testing.assert_allclose(poses[f"{side}_thigh"][:3, 3], hip, atol=1e-12)
            np.testing.assert_allclose(poses[f"{side}_shank"][:3, 3], hip + knee, atol=1e-12)
            np.testing.assert_allclose(poses[f"{side}_ankle"][:3, 3], hip + ankle, atol=1e-12)
            # the shank's axis points from the knee to the ankle
            axis = -poses[f"{side}_shank"][:3, 2]
            np.testing.assert_allclose(axis * l2, ankle - knee, atol=1e-12)


def test_knee_flexion_negative_moves_the_ankle_backward():
    tree = parse_urdf(robot_description("lle"))
    q = {"left_hip": 0.0, "left_knee": -0.5, "right_hip": 0.3, "right_knee": 0.0}
    poses = link_poses(tree, q)
    assert poses["left_ankle"][0, 3] < 0.0  # knee flexion: foot behind the knee
    assert poses["right_shank"][0, 3] > 0.0  # hip flexion: knee in front of the hip


def test_rax1_forward_kinematics_against_geometry():
    tree = parse_urdf(robot_description("rax1"))
    p = RAX1Nonlinear().param
    a1, a2, d1 = p("a1"), p("a2"), p("d1")
    rng = np.random.default_rng(5)
    for _ in range(50):
        q1, q2 = rng.uniform(-0.87, 1.57), rng.uniform(0.0, np.pi)
        poses = link_poses(tree, {"j1": q1, "j2": q2})
        radial = np.array([np.cos(q1), np.sin(q1), 0.0])
        elbow = a1 * radial + np.array([0.0, 0.0, d1])
        hand = elbow + a2 * (np.sin(q2) * radial - np.array([0.0, 0.0, np.cos(q2)]))
        np.testing.assert_allclose(poses["link2"][:3, 3], elbow, atol=1e-12)
        np.testing.assert_allclose(poses["hand"][:3, 3], hand, atol=1e-12)
        # link 2's centre of mass height gives the plant's potential m2 g ac2 (1 − cos q2)
        com_z = (poses["link2"] @ np.array([0.0, 0.0, -p("ac2"), 1.0]))[2]
        assert com_z - (d1 - p("ac2")) == pytest.approx(p("ac2") * (1 - np.cos(q2)), abs=1e-12)


def test_joint_transforms_are_unit_quaternions_and_agree_with_yourdfpy():
    urdf = yourdfpy.URDF.load(str(urdf_path("lle")), load_meshes=False)
    tree = parse_urdf(robot_description("lle"))
    q = {"left_hip": 0.4, "left_knee": -1.1, "right_hip": -0.2, "right_knee": -0.3}
    urdf.update_cfg(q)
    for parent, child, t, r in joint_transforms(tree, q):
        assert np.linalg.norm(r) == pytest.approx(1.0, abs=1e-14)
        expected = urdf.get_transform(child, parent)
        np.testing.assert_allclose(t, expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(quaternion_matrix(r), expected[:3, :3], atol=1e-12)


def test_parse_urdf_refuses_bad_input_naming_the_field():
    with pytest.raises(ConfigError, match="robot_description"):
        parse_urdf("<robot")
    bad_axis = robot_description("lle").replace('<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>', 1)
    with pytest.raises(ConfigError, match=r"joint\[left_hip\]\.axis\.xyz"):
        parse_urdf(bad_axis)
    tree = parse_urdf(robot_description("rax1"))
    with pytest.raises(ConfigError, match="j2"):
        joint_transforms(tree, {"j1": 0.0})
    with pytest.raises(ConfigError, match=r"positions\.j1"):
        joint_transforms(tree, {"j1": float("nan"), "j2": 0.0})


def test_urdf_files_are_installed_in_the_package_share_directory():
    """``<prefix>/share/exo_ros/urdf/*.urdf`` (data-files), found through the ament index as
    ``ros2 pkg prefix exo_ros`` finds it; the same bytes as the packaged files."""
    from ament_index_python import get_package_share_directory

    share = Path(get_package_share_directory("exo_ros")) / "urdf"
    for robot in URDF_ROBOTS:
        installed = share / f"{robot}.urdf"
        assert installed.read_bytes() == urdf_path(robot).read_bytes(), (
            f"{installed} is stale: run `make venv`")
