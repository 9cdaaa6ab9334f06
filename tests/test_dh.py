"""DH/Hayati conversion: exact round trip against Pinocchio, UR5 published table, conditioning."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import BUNDLED, tool_poses_pinocchio

from urdfcal.cli.main import main
from urdfcal.errors import RobotError
from urdfcal.model import dh
from urdfcal.model.robot import load_robot


@pytest.mark.parametrize("name", BUNDLED)
def test_round_trip_bundled(name):
    robot = load_robot(name)
    chain = dh.chain_from_robot(robot)
    angles = robot.random_angles(np.random.default_rng(0), 100)
    err = np.abs(dh.forward_kinematics(chain, chain.params, angles) - tool_poses_pinocchio(robot, angles)).max()
    assert err <= 1e-12
    placements, tool = dh.joint_placements(chain, chain.params)
    for k, jid in enumerate(robot.joint_ids):
        assert np.allclose(placements[k], robot.model.jointPlacements[jid].homogeneous, atol=1e-12)
    assert np.allclose(tool, robot.model.frames[robot.tool_frame_id].placement.homogeneous, atol=1e-12)


def test_round_trip_unusual_axes(synthetic_urdf):
    robot = load_robot(str(synthetic_urdf), tool_frame="flange")
    assert robot.joint_types == ["revolute", "revolute", "prismatic", "continuous", "revolute", "revolute"]
    chain = dh.chain_from_robot(robot)
    angles = robot.random_angles(np.random.default_rng(1), 100)
    err = np.abs(dh.forward_kinematics(chain, chain.params, angles) - tool_poses_pinocchio(robot, angles)).max()
    assert err <= 1e-12


def test_ur5_matches_published_table():
    """UR's published UR5 DH table (d1, a2, a3, d4, d5, d6 and the twists), θ offsets zero."""
    rows = dh.table(dh.chain_from_robot(load_robot("ur5")))
    d = [r["d"] for r in rows]
    a = [r["a"] for r in rows]
    alpha = [r["alpha"] for r in rows]
    np.testing.assert_allclose(d, [0.089159, 0, 0, 0.10915, 0.09465, 0.0823], atol=1e-12)
    np.testing.assert_allclose(a, [0, -0.425, -0.39225, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(alpha, np.array([1, 0, 0, 1, -1, 0]) * np.pi / 2, atol=1e-10)
    np.testing.assert_allclose([r["theta"] for r in rows], 0, atol=1e-10)  # the URDF rounds pi/2 to 1.57079632679
    assert [r["beta"] is not None for r in rows] == [False, True, True, False, False, False]


def test_cli_dh_json_ur5(capsys):
    assert main(["dh", "ur5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [j["name"] for j in out["joints"]][0] == "shoulder_pan_joint"
    assert out["joints"][1]["a"] == pytest.approx(-0.425, abs=1e-12)
    assert out["joints"][0]["beta"] is None and out["joints"][1]["beta"] == pytest.approx(0, abs=1e-12)
    assert np.array(out["base"]).shape == (4, 4) and np.array(out["tool"]).shape == (4, 4)


def test_cli_dh_table_text(capsys):
    assert main(["dh", "ur5"]) == 0
    text = capsys.readouterr().out
    assert "-0.392250" in text and "0.109150" in text


def _tilted_ur5(tmp_path, joint: str, angle: float):
    """UR5 URDF with joint ``joint``'s origin tilted by ``angle`` about its x axis."""
    robot = load_robot("ur5")
    tree = ET.parse(robot.urdf_path)
    for j in tree.getroot().findall("joint"):
        if j.get("name") == joint:
            origin = j.find("origin")
            rpy = [float(v) for v in origin.get("rpy").split()]
            rpy[0] += angle
            origin.set("rpy", " ".join(repr(v) for v in rpy))
    path = tmp_path / f"ur5_tilted_{joint}.urdf"
    tree.write(path)
    return path


@pytest.mark.parametrize("joint", ["elbow_joint", "wrist_1_joint"])
def test_near_parallel_axes_give_small_parameter_change(tmp_path, joint):
    nominal = dh.chain_from_robot(load_robot("ur5"))
    tilted_robot = load_robot(str(_tilted_ur5(tmp_path, joint, 1e-4)), "base", "tool0")
    tilted = dh.chain_from_robot(tilted_robot)
    assert np.array_equal(tilted.hayati, nominal.hayati)
    change = np.abs(tilted.params - nominal.params).max()
    assert 1e-5 < change < 1e-3  # the tilt is seen, as a tiny parameter
    # and the tilted model still round-trips exactly
    angles = tilted_robot.random_angles(np.random.default_rng(2), 20)
    err = np.abs(dh.forward_kinematics(tilted, tilted.params, angles) - tool_poses_pinocchio(tilted_robot, angles)).max()
    assert err <= 1e-12


def test_standard_dh_would_blow_up_on_parallel_axes(tmp_path):
    """The reason for Hayati: forcing standard DH on the tilted UR5 gives d of hundreds of metres."""
    robot = load_robot(str(_tilted_ur5(tmp_path, "elbow_joint", 1e-4)), "base", "tool0")
    chain = dh.chain_from_robot(robot, parallel_tolerance=1e-6)
    assert np.abs(chain.params[:, dh.D]).max() > 100.0


def test_unknown_frame_and_wrong_order_are_named():
    with pytest.raises(RobotError, match="unknown frame 'nowhere'"):
        load_robot("ur5", tool_frame="nowhere")
    with pytest.raises(RobotError, match="not below base frame 'tool0'"):
        load_robot("ur5", base_frame="tool0", tool_frame="shoulder_link")


def test_console_script_dh():
    out = subprocess.run([sys.executable, "-m", "urdfcal", "dh", "panda"], capture_output=True, text=True, check=True)
    assert "panda_joint7" in out.stdout and "0.107000" in out.stdout
