"""Franka arms (FR3, FER / Panda, FP3) built from franka_description's joint values: URDF text
generated here, and franka_description's ``kinematics.yaml`` read and written.

franka_description (frankaemika/franka_description, Apache-2.0) builds each arm from
``robots/<arm>/kinematics.yaml``: entries ``joint1`` … ``joint8``, each
``kinematic: {x, y, z, roll, pitch, yaw}``, the ``<origin>`` of joint k (URDF convention: xyz [m],
rpy [rad], R = Rz(yaw)·Ry(pitch)·Rx(roll)), loaded by ``robots/common/franka_arm.xacro``:

    base --fixed--> <arm>_link0 --O_1, Rz(q_1)--> <arm>_link1 --O_2, Rz(q_2)--> … --O_7, Rz(q_7)-->
    <arm>_link7 --O_8 (fixed)--> <arm>_link8 (the flange)

Every joint turns about the z axis of its own frame (``<axis xyz="0 0 1"/>``), so

    T_link0_link8(q) = O_1·Rz(q_1)·O_2·Rz(q_2) ⋯ O_7·Rz(q_7)·O_8.

The file has no zero offsets: a calibrated zero is a turn of O_k about its z axis.

A profile with a ``[franka]`` table (``robots/fr3.toml``, ``fer.toml``, ``fp3.toml``) holds the
arm's prefix, the eight origins (franka_description's values), the joint limits and the link
masses and centres of mass of its ``inertials.yaml``; :func:`urdf_text` builds the URDF from
them, or from a ``kinematics.yaml`` (``--kinematics``) checked against them. Visuals are plain
cylinders; inertias are placeholders of the right order (only gravity is ever used).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RobotError

ENTRIES = tuple(f"joint{k}" for k in range(1, 9))
"""The kinematics YAML's entries, base to flange (joint8 is the fixed link7 → link8 joint)."""
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")

PLAUSIBLE_FLANGE_DEVIATION = 0.02
"""[m] largest link8 distance between a kinematics YAML and the profile's values (over spread
configurations) accepted as the same arm model: a calibration moves the flange by millimetres."""


@dataclass(frozen=True)
class FrankaTable:
    """A Franka arm as its profile states it.

    Attributes:
        arm: the frame prefix (``fr3`` gives ``fr3_link0`` … ``fr3_link8``, ``fr3_joint1`` …).
        values: (8, 6) x y z [m] roll pitch yaw [rad] of joint1 … joint8's origins.
        lower, upper: (7,) joint limits [rad].
        effort: (7,) [Nm]; velocity: (7,) [rad/s].
        mass: (8,) link0 … link7 masses [kg]; com: (8, 3) their centres of mass [m] in the link frame.
    """

    arm: str
    values: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray
    mass: np.ndarray
    com: np.ndarray


def _numbers(raw, key: str, count: int, where: str) -> np.ndarray:
    v = raw.get(key)
    if (not isinstance(v, list) or len(v) != count
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise RobotError(f"{where}: [franka] {key} must be a list of {count} finite numbers")
    return np.array(v, dtype=float)


def read_table(raw: object, where: str) -> FrankaTable:
    """The ``[franka]`` table of a profile: ``arm`` (prefix), ``joint1`` … ``joint8`` (six numbers
    each: x y z roll pitch yaw), ``lower``, ``upper``, ``effort``, ``velocity`` (seven each),
    ``mass`` (eight: link0 … link7) and ``com`` (24: x y z per link)."""
    if not isinstance(raw, dict):
        raise RobotError(f"{where}: [franka] must be a table with keys arm, joint1 ... joint8, lower, upper, ...")
    arm = raw.get("arm")
    if not isinstance(arm, str) or not arm.isidentifier():
        raise RobotError(f"{where}: [franka] arm must be the frame prefix (e.g. \"fr3\")")
    values = np.array([_numbers(raw, e, 6, where) for e in ENTRIES])
    lower, upper = _numbers(raw, "lower", 7, where), _numbers(raw, "upper", 7, where)
    if not np.all(lower < upper):
        raise RobotError(f"{where}: [franka] lower must be below upper for every joint")
    return FrankaTable(arm, values, lower, upper, _numbers(raw, "effort", 7, where), _numbers(raw, "velocity", 7, where),
                       _numbers(raw, "mass", 8, where), _numbers(raw, "com", 24, where).reshape(8, 3))


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll) (3, 3)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def origins(values: np.ndarray) -> np.ndarray:
    """The origins O_1 … O_8 (8, 4, 4) of (8, 6) x y z roll pitch yaw values."""
    out = np.tile(np.eye(4), (len(values), 1, 1))
    for k, v in enumerate(values):
        out[k, :3, :3] = rpy_matrix(*v[3:])
        out[k, :3, 3] = v[:3]
    return out


def chain_forward(O: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """T_link0_link8 (N, 4, 4) of origins (8, 4, 4) at joint angles (N, 7) [rad] (module docstring)."""
    angles = np.atleast_2d(np.asarray(angles, dtype=float))
    T = np.tile(np.eye(4), (len(angles), 1, 1))
    for k in range(7):
        c, s = np.cos(angles[:, k]), np.sin(angles[:, k])
        Rz = np.tile(np.eye(4), (len(angles), 1, 1))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        T = T @ O[k] @ Rz
    return T @ O[7]


def read_kinematics_yaml(path: Path) -> np.ndarray:
    """The (8, 6) values of a franka_description ``kinematics.yaml`` (``joint1`` … ``joint8``,
    each ``kinematic:`` with x y z [m] roll pitch yaw [rad]); one-line RobotError naming the entry."""
    from ..files import SMALL_INPUT_LIMIT, load_yaml, quoted, read_input_text

    # the one input layer: a regular file of at most 1 MB, YAML without anchors, aliases or deep nesting
    text = read_input_text(path, "--kinematics YAML", RobotError, SMALL_INPUT_LIMIT)
    doc = load_yaml(text, f"--kinematics {path}", RobotError)
    if not isinstance(doc, dict):
        raise RobotError(f"--kinematics {path}: expected franka_description's kinematics.yaml (joint1 ... joint8)")
    values = np.empty((8, 6))
    for k, entry in enumerate(ENTRIES):
        kin = doc.get(entry)
        kin = kin.get("kinematic") if isinstance(kin, dict) else None
        if not isinstance(kin, dict):
            raise RobotError(f"--kinematics {path}: no '{entry}: kinematic:' entry (franka_description's layout: "
                             f"{', '.join(ENTRIES)}, each with kinematic: {{x, y, z, roll, pitch, yaw}})")
        for i, key in enumerate(KEYS):
            v = kin.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RobotError(f"--kinematics {path}: {entry} kinematic {key} must be a finite number (got {quoted(v)})")
            values[k, i] = float(v)
    return values


def check_plausible(values: np.ndarray, table: FrankaTable, path: Path, name: str) -> None:
    """Refuse a kinematics YAML whose arm is not the profile's model (link8 more than
    :data:`PLAUSIBLE_FLANGE_DEVIATION` from the profile's at fixed spread configurations)."""
    grid = np.linspace(0.0, 1.0, 7)
    unit = np.array([[grid[(3 * i + k * (i // 7 + 1)) % 7] for k in range(7)] for i in range(49)])
    angles = table.lower + (table.upper - table.lower) * unit
    gap = np.linalg.norm(chain_forward(origins(values), angles)[:, :3, 3]
                         - chain_forward(origins(table.values), angles)[:, :3, 3], axis=1).max()
    if gap > PLAUSIBLE_FLANGE_DEVIATION:
        raise RobotError(f"--kinematics {path}: its {table.arm}_link8 is up to {gap * 1e3:.0f} mm from the {name} "
                         "profile's (a calibration moves it by millimetres); is it another arm model's file?")


def _num(v: float) -> str:
    v = float(v) + 0.0
    return repr(v)


def _matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.cos(pitch) < 1e-9:
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _cylinder(p: np.ndarray) -> str:
    """A visual cylinder from the link's origin to the point ``p`` (3,) [m] ("" when p ≈ 0)."""
    length = float(np.linalg.norm(p))
    if length < 1e-6:
        return ""
    d = p / length
    axis = np.cross([0.0, 0.0, 1.0], d)
    s, c = float(np.linalg.norm(axis)), float(d[2])
    if s < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) / s
        R = np.eye(3) + s * K + (1 - c) * K @ K
    xyz = " ".join(_num(v / 2.0) for v in p)
    rpy = " ".join(_num(v) for v in _matrix_rpy(R))
    return (f'<visual><origin xyz="{xyz}" rpy="{rpy}"/><geometry><cylinder radius="0.045" length="{length!r}"/>'
            "</geometry></visual>")


def urdf_text(name: str, table: FrankaTable, values: np.ndarray, source: str) -> str:
    """URDF text of the arm with joint origin values (8, 6) (the profile's, or a kinematics
    YAML's), in franka_description's layout and names; ``source`` is said in a comment."""
    a = table.arm
    out = ['<?xml version="1.0"?>', f'<robot name="{name}">',
           f"  <!-- generated by urdfcal from {source}; link layout of franka_description's franka_arm.xacro -->",
           '  <link name="base"/>',
           f'  <joint name="{a}_base_joint" type="fixed"><parent link="base"/><child link="{a}_link0"/>'
           '<origin xyz="0 0 0" rpy="0 0 0"/></joint>']
    for k in range(8):
        m = float(table.mass[k])
        inertia = m * 0.01  # [kg m²] a placeholder of the right order (only gravity is used)
        com = " ".join(_num(v) for v in table.com[k])
        visual = _cylinder(values[k, :3])  # to the next joint (joint k+1's origin)
        out.append(f'  <link name="{a}_link{k}"><inertial><origin xyz="{com}" rpy="0 0 0"/><mass value="{m!r}"/>'
                   f'<inertia ixx="{inertia!r}" iyy="{inertia!r}" izz="{inertia!r}" ixy="0" ixz="0" iyz="0"/>'
                   f"</inertial>{visual}</link>")
    out.append(f'  <link name="{a}_link8"/>')
    for k in range(8):
        xyz = " ".join(_num(v) for v in values[k, :3])
        rpy = " ".join(_num(v) for v in values[k, 3:])
        origin = f'<origin xyz="{xyz}" rpy="{rpy}"/>'
        links = f'<parent link="{a}_link{k}"/><child link="{a}_link{k + 1}"/>'
        if k == 7:
            out.append(f'  <joint name="{a}_joint8" type="fixed">{origin}{links}</joint>')
            continue
        out.append(f'  <joint name="{a}_joint{k + 1}" type="revolute">{origin}{links}<axis xyz="0 0 1"/>'
                   f'<limit lower="{float(table.lower[k])!r}" upper="{float(table.upper[k])!r}" '
                   f'effort="{float(table.effort[k])!r}" velocity="{float(table.velocity[k])!r}"/></joint>')
    out += ["</robot>", ""]
    return "\n".join(out)


def render_kinematics_yaml(values: np.ndarray, comment_lines: list[str]) -> str:
    """franka_description's ``kinematics.yaml`` text of (8, 6) values (shortest round-trip
    decimals, which xacro writes back unchanged), ``comment_lines`` as ``#`` lines on top."""
    out = [f"# {line}" for line in comment_lines]
    for k, entry in enumerate(ENTRIES):
        if k == 7:
            out.append("# Joint to tool origin")
        out += [f"{entry}:", "  kinematic:"]
        out += [f"    {key}: {_num(v)}" for key, v in zip(KEYS, values[k])]
        out.append("")
    return "\n".join(out)


def franka_description(name: str, table: FrankaTable, profile_path: Path, kinematics: Path | None) -> tuple[bytes, tuple[Path, ...]]:
    """URDF bytes of a ``[franka]`` profile (its values, or a kinematics YAML checked against
    them) and the files read for it."""
    if kinematics is None:
        return urdf_text(name, table, table.values, f"the values of {profile_path.name}").encode("utf-8"), (profile_path,)
    values = read_kinematics_yaml(kinematics)
    check_plausible(values, table, kinematics, name)
    text = urdf_text(name, table, values, f"the kinematics file {Path(kinematics).name} ({profile_path.name}'s limits "
                                          "and masses)")
    return text.encode("utf-8"), (profile_path, Path(kinematics))
