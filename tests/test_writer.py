"""Corrected-URDF writer: only chain origins change, TCP added, two independent FKs agree."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yourdfpy
from conftest import tool_poses_pinocchio

from urdfcal.errors import OutputError, RobotError
from urdfcal.model import dh
from urdfcal.model.robot import load_robot
from urdfcal.model.urdf_writer import write_calibrated_urdf

EXTRA_BLOCKS = """
  <!-- a comment the writer must keep -->
  <ros2_control name="UR5System" type="system">
    <hardware><plugin>mock_components/GenericSystem</plugin></hardware>
    <joint name="elbow_joint"><command_interface name="position"/></joint>
  </ros2_control>
  <my_vendor_tag answer="42"><nested>text</nested></my_vendor_tag>
"""


@pytest.fixture
def rich_ur5(tmp_path):
    """The bundled UR5 URDF (comments, transmissions, gazebo) plus ros2_control and an unknown tag."""
    src = load_robot("ur5").urdf_path.read_text()
    text = src.replace("</robot>", EXTRA_BLOCKS + "</robot>")
    path = tmp_path / "ur5_rich.urdf"
    path.write_text(text)
    return path


def _perturbed(chain, seed=0, scale=1e-3):
    rng = np.random.default_rng(seed)
    return chain.params + rng.normal(0, scale, chain.params.shape) * chain.structural_mask()


def _canonical(elem):
    """Element as nested tuples (tag, attributes, stripped text, children); comments included."""
    tag = "#comment" if elem.tag is ET.Comment else elem.tag
    return (tag, dict(elem.attrib), (elem.text or "").strip(), [_canonical(c) for c in elem])


def _parse(path):
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return ET.parse(path, parser).getroot()


def test_only_origins_change_and_tcp_added(rich_ur5, tmp_path):
    robot = load_robot(str(rich_ur5), "base", "tool0")
    chain = dh.chain_from_robot(robot)
    out = write_calibrated_urdf(robot, chain, _perturbed(chain), np.array([0.0, 0.01, 0.12]), tmp_path / "cal.urdf")
    before, after = _parse(rich_ur5), _parse(out)
    a_children = list(after)
    added = a_children[len(before) :]
    assert [_canonical(e)[0] for e in added] == ["#comment", "link", "joint"]
    assert added[1].get("name") == "tcp" and added[2].get("name") == "tcp_joint"
    assert added[2].find("parent").get("link") == "tool0"
    changed = []
    for b, a in zip(before, a_children):
        if _canonical(b) == _canonical(a):
            continue
        # the only permitted difference: the <origin> of a chain joint
        assert b.tag == "joint" and b.get("name") in robot.joint_names
        bc = [_canonical(c) for c in b if c.tag != "origin"]
        ac = [_canonical(c) for c in a if c.tag != "origin"]
        assert bc == ac
        changed.append(b.get("name"))
    assert sorted(changed) == sorted(robot.joint_names)
    text = out.read_text()
    assert "ros2_control" in text and "my_vendor_tag" in text and "a comment the writer must keep" in text


@pytest.mark.parametrize("name", ["ur5", "panda", "kinova", "z1"])
def test_pinocchio_and_yourdfpy_reproduce_the_dh_tips(name, tmp_path):
    robot = load_robot(name)
    chain = dh.chain_from_robot(robot)
    params = _perturbed(chain, seed=3)
    tcp = np.array([0.02, -0.01, 0.15])
    out = write_calibrated_urdf(robot, chain, params, tcp, tmp_path / f"{name}_cal.urdf")
    angles = robot.random_angles(np.random.default_rng(4), 30)
    T = dh.forward_kinematics(chain, params, angles)
    expected = T[:, :3, :3] @ tcp + T[:, :3, 3]

    written = load_robot(str(out), robot.base_frame, "tcp")
    tips_pin = tool_poses_pinocchio(written, angles)[:, :3, 3]
    assert np.abs(tips_pin - expected).max() <= 1e-9

    urdf = yourdfpy.URDF.load(str(out), load_meshes=False, load_collision_meshes=False)
    tips_yd = []
    for q in angles:
        urdf.update_cfg(dict(zip(robot.joint_names, q)))
        tips_yd.append(urdf.get_transform("tcp", robot.base_frame)[:3, 3])
    assert np.abs(np.array(tips_yd) - expected).max() <= 1e-9
    # and the calibrated tool-tip orientation matches the DH tool frame
    R_pin = tool_poses_pinocchio(written, angles)[:, :3, :3]
    assert np.abs(R_pin - T[:, :3, :3]).max() <= 1e-9


def test_nominal_parameters_reproduce_the_input_kinematics(tmp_path):
    robot = load_robot("panda")
    chain = dh.chain_from_robot(robot)
    out = write_calibrated_urdf(robot, chain, chain.params, np.zeros(3), tmp_path / "same.urdf")
    angles = robot.random_angles(np.random.default_rng(5), 10)
    written = load_robot(str(out), robot.base_frame, "tcp")
    np.testing.assert_allclose(tool_poses_pinocchio(written, angles), tool_poses_pinocchio(robot, angles), atol=1e-12)


def test_refuses_input_existing_and_taken_names(rich_ur5, tmp_path):
    robot = load_robot(str(rich_ur5), "base", "tool0")
    chain = dh.chain_from_robot(robot)
    original = rich_ur5.read_text()
    with pytest.raises(OutputError, match="refusing to overwrite an input file"):
        write_calibrated_urdf(robot, chain, chain.params, np.zeros(3), rich_ur5, force=True)
    assert rich_ur5.read_text() == original
    with pytest.raises(RobotError, match="already a link or joint"):
        write_calibrated_urdf(robot, chain, chain.params, np.zeros(3), tmp_path / "x.urdf", tcp_name="tool0")
    assert not (tmp_path / "x.urdf").exists()
    existing = tmp_path / "exists.urdf"
    existing.write_text("keep me")
    with pytest.raises(OutputError, match="--force"):
        write_calibrated_urdf(robot, chain, chain.params, np.zeros(3), existing)
    assert existing.read_text() == "keep me"
    write_calibrated_urdf(robot, chain, chain.params, np.zeros(3), existing, force=True, tcp_name="probe")
    assert "probe_joint" in existing.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["ur5_rich.urdf", "exists.urdf"])
