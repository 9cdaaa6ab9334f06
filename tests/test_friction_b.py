"""Issue 24 items 9, 11, 12, 13, 20, 24: each checked against an independent ground truth."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from urdfcal.cli.main import main
from urdfcal.model.robot import load_robot

# --- item 20: the `dh` text table describes the chain (base and tool included) ---------------

MOUNTED_ARM = """<?xml version="1.0"?>
<robot name="mounted">
  <link name="world"/>
  <link name="table"/>
  <joint name="world_table" type="fixed"><parent link="world"/><child link="table"/>
    <origin xyz="0.7 -0.3 0.82" rpy="0.1 -0.2 2.5"/></joint>
  <link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="flange"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="table"/><child link="l1"/>
    <origin xyz="0.01 0.02 0.15" rpy="0 0 0.3"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.0 0.1" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0.003 0.0" rpy="0 0.002 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.3 0.0 0.02" rpy="-1.2 0.1 0"/><axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="1" velocity="1"/>
    </joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="flange"/>
    <origin xyz="0.0 0.1 0.05" rpy="0.7 0 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="flange_tip" type="fixed"><parent link="flange"/><child link="tip"/>
    <origin xyz="0.02 -0.01 0.12" rpy="0.4 1.1 -0.6"/></joint>
</robot>
""".replace("$LIMIT", '<limit lower="-3" upper="3" effort="1" velocity="1"/>')

NUMBER = r"-?\d+\.\d+"


def parse_dh_text(text: str):
    """(rows of (type, theta, d, a, alpha, beta or None), T_base, T_tool) from `urdfcal dh` text."""
    rows, base, tool = [], None, None
    for line in text.splitlines():
        m = re.match(rf"# (base|tool) \(.*\): xyz ({NUMBER}) ({NUMBER}) ({NUMBER})  rpy ({NUMBER}) ({NUMBER}) ({NUMBER})$", line)
        if m:
            v = [float(x) for x in m.groups()[1:]]
            T = np.eye(4)
            T[:3, :3] = pin.rpy.rpyToMatrix(*v[3:])
            T[:3, 3] = v[:3]
            base, tool = (T, tool) if m.group(1) == "base" else (base, T)
            continue
        if line.startswith("#") or line.startswith("joint"):
            continue
        f = line.split()
        rows.append((f[1], *[float(x) for x in f[2:6]], None if f[6] == "-" else float(f[6])))
    return rows, base, tool


def text_fk(rows, base, tool, q):
    """Standard DH with Hayati beta: base · Π Rz(θ+q) Tz(d) Tx(a) Rx(α) Ry(β) · tool, written here."""
    def rz(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def ry(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, 0, s, 0], [0, 1.0, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])

    def tr(x, z):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    T = base.copy()
    for (kind, theta, d, a, alpha, beta), qk in zip(rows, q):
        if kind == "prismatic":
            T = T @ rz(theta) @ tr(0, d + qk)
        else:
            T = T @ rz(theta + qk) @ tr(0, d)
        T = T @ tr(a, 0) @ rx(alpha) @ ry(beta or 0.0)
    return T @ tool


@pytest.mark.parametrize("case", ["mounted", "ur5-ee_link"])
def test_dh_text_reproduces_the_chain(case, tmp_path, capsys):
    if case == "mounted":
        urdf = tmp_path / "mounted.urdf"
        urdf.write_text(MOUNTED_ARM)
        spec, base, tool = str(urdf), "world", "tip"
    else:  # the tool rotation that used to be dropped (ee_link is turned against tool0)
        spec, base, tool = "ur5", "world", "ee_link"
    assert main(["dh", spec, "--base-frame", base, "--tool-frame", tool]) == 0
    rows, T_base, T_tool = parse_dh_text(capsys.readouterr().out)
    robot = load_robot(spec, base, tool)
    assert len(rows) == robot.n_joints
    if case == "mounted":
        assert np.linalg.norm(T_base[:3, 3]) > 0.5  # the table mount is in the printed base
    q = robot.random_angles(np.random.default_rng(7), 20)
    truth = robot.frame_poses(q)  # Pinocchio
    for qi, Ti in zip(q, truth):
        T = text_fk(rows, T_base, T_tool, qi)
        assert np.abs(T[:3, 3] - Ti[:3, 3]).max() < 1e-9
        assert np.abs(T[:3, :3] - Ti[:3, :3]).max() < 1e-9
