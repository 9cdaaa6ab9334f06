"""How well the text of ``urdfcal dh`` (standard convention) describes each chain: the printed
table, base and tool lines are parsed back, the chain rebuilt as
base · Π Rz(θ+q) Tz(d) Tx(a) Rx(α) Ry(β) · tool, and compared with Pinocchio's FK of the URDF
at 200 random configurations. Also the UR e-Series profiles against UR's published DH tables.

Usage: python scripts/dh_text_check.py
"""

from __future__ import annotations

import contextlib
import io
import re

import numpy as np

from urdfcal.cli.main import main
from urdfcal.model.robot import load_robot

CASES = [
    ("ur5", None, None), ("ur5", "world", "ee_link"), ("ur10", "world", "tool0"), ("panda", None, None),
    ("kinova", None, None), ("xarm7", None, None), ("z1", None, None), ("talos_arm", None, None),
    ("bravo7_no_ee", None, None), ("ur3e", None, None), ("ur5e", "base_link", "tool0"), ("ur16e", "base_link", "flange"),
]

NUMBER = r"-?\d+\.\d+"

UR_PUBLISHED = {  # Universal Robots, "DH parameters for calculations of kinematics and dynamics"
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], [-sp, cp * sr, cp * cr]])


def _h(R=np.eye(3), t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _rz(a):
    return _h(np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]))


def _rx(a):
    return _h(np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]))


def _ry(a):
    return _h(np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]))


def parse(text: str):
    rows, frames = [], {}
    for line in text.splitlines():
        m = re.match(rf"# (base|tool) \(.*\): xyz ({NUMBER}) ({NUMBER}) ({NUMBER})  rpy ({NUMBER}) ({NUMBER}) ({NUMBER})$", line)
        if m:
            v = [float(x) for x in m.groups()[1:]]
            frames[m.group(1)] = _h(_rpy(*v[3:]), v[:3])
        elif not line.startswith("#") and line.split()[:2] != ["joint", "type"]:
            f = line.split()
            rows.append((f[1], *[float(x) for x in f[2:6]], 0.0 if f[6] == "-" else float(f[6])))
    return rows, frames["base"], frames["tool"]


def text_fk(rows, base, tool, q):
    T = base
    for (kind, theta, d, a, alpha, beta), qk in zip(rows, q):
        J = _rz(theta) @ _h(t=(0, 0, d + qk)) if kind == "prismatic" else _rz(theta + qk) @ _h(t=(0, 0, d))
        T = T @ J @ _h(t=(a, 0, 0)) @ _rx(alpha) @ _ry(beta)
    return T @ tool


def published_fk(model, q):
    d1, a2, a3, d4, d5, d6 = UR_PUBLISHED[model]
    d, a, alpha = [d1, 0, 0, d4, d5, d6], [0, a2, a3, 0, 0, 0], [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    T = np.eye(4)
    for k in range(6):
        T = T @ _rz(q[k]) @ _h(t=(0, 0, d[k])) @ _h(t=(a[k], 0, 0)) @ _rx(alpha[k])
    return T


def main_table() -> None:
    print("| robot | base -> tool | base offset [m] | max position error [m] | max rotation error |")
    print("|---|---|---|---|---|")
    for spec, base, tool in CASES:
        argv = ["dh", spec] + (["--base-frame", base] if base else []) + (["--tool-frame", tool] if tool else [])
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(argv) == 0
        rows, T_base, T_tool = parse(out.getvalue())
        robot = load_robot(spec, base, tool)
        q = robot.random_angles(np.random.default_rng(0), 200)
        truth = robot.frame_poses(q)
        built = np.array([text_fk(rows, T_base, T_tool, qi) for qi in q])
        pos = np.abs(built[:, :3, 3] - truth[:, :3, 3]).max()
        rot = np.abs(built[:, :3, :3] - truth[:, :3, :3]).max()
        offset = np.linalg.norm(T_base[:3, 3])
        print(f"| {spec} | {robot.base_frame} -> {robot.tool_frame} | {offset:.4f} | {pos:.1e} | {rot:.1e} |")
    print()
    print("| profile | max |T - T_published| over 200 random q (base -> tool0) |")
    print("|---|---|")
    for model in UR_PUBLISHED:
        robot = load_robot(model)
        q = np.random.default_rng(1).uniform(-np.pi, np.pi, (200, 6))
        gap = max(np.abs(T - published_fk(model, qi)).max() for qi, T in zip(q, robot.frame_poses(q)))
        print(f"| {model} | {gap:.1e} |")


if __name__ == "__main__":
    main_table()
