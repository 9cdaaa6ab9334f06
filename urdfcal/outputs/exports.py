"""Exports of a (calibrated) chain to the formats other stacks read: pure functions, text out.

**UR kinematics YAML** (``ur_description``'s ``default_kinematics.yaml`` layout). The ROS 2
``ur_description`` macro (``urdf/ur_macro.xacro``) builds the arm as

    base_link --Rz(π)--> base_link_inertia --O_1--> shoulder_link --O_2--> upper_arm_link
    --O_3--> forearm_link --O_4--> wrist_1_link --O_5--> wrist_2_link --O_6--> wrist_3_link
    --rpy(0, −π/2, −π/2)--> flange --rpy(π/2, 0, π/2)--> tool0

where O_k is the origin of joint k, ``xyz = (x, y, z)``, ``rpy = (roll, pitch, yaw)`` of the
YAML's entry ``shoulder, upper_arm, forearm, wrist_1, wrist_2, wrist_3`` (URDF convention:
R = Rz(yaw)·Ry(pitch)·Rx(roll)), and every joint turns about the z axis of the frame after its
origin. The flange and tool0 joints compose to the identity: tool0 *is* the wrist_3_link frame.

So the YAML fixes a frame C_k on each joint axis (z along the axis, positive sense, origin on
it): C_0 = base_link_inertia, C_k = C_{k−1}·O_k, C_6 = tool0. Any such frames reproduce the
chain exactly (a rotation about an axis commutes with a frame on that axis); what is free is
each frame's origin along its axis and its turn about it. UR's own files take C_k on axis k at
the foot of the common normal to axis k+1, x along that normal (the UR DH frame k−1 moved by
d_k: C_k = F_{k−1}·Rz(θ_k)·Tz(d_k)), which gives the shipped values. For a calibrated arm the
common normal of the near-parallel axes 2–4 can move by metres, so here the frames are chosen
joint by joint, each in the previous chosen frame: C_k's origin is the point of the calibrated
axis k nearest the nominal O_k translation, its x the nominal O_k x projected perpendicular to
the axis. Each O_k is then as near UR's default as the calibrated axes allow (an upstream
error, which moves all downstream axes in base coordinates, does not leak into their origins),
and C_6 is the calibrated tool0.

**Craig (modified) DH** and **joint origins** for xacro users are here too.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import RobotError
from ..model import dh
from ..model.robot import Robot, find_frame, joint_axes_local

UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
"""The YAML's entries, base to tool."""
UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint")
"""The macro's joint names (after its ``tf_prefix``), matching ``UR_SEGMENTS``."""

T_BASELINK_INERTIA = dh.rot_z(np.pi)
"""base_link → base_link_inertia in the macro (UR's 'base' frame is base_link turned the same way)."""
T_FLANGE_TOOL0 = pin.rpy.rpyToMatrix(np.pi / 2, 0.0, np.pi / 2)
T_WRIST3_FLANGE = pin.rpy.rpyToMatrix(0.0, -np.pi / 2, -np.pi / 2)

ON_AXIS_TOLERANCE = 1e-6
"""[m, rad] how far tool0 may sit off (or tilt from) wrist_3's axis for the UR layout."""


def _homogeneous(R: np.ndarray, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


T_WRIST3_TOOL0 = _homogeneous(T_WRIST3_FLANGE @ T_FLANGE_TOOL0)
"""wrist_3_link → tool0 in the macro (the identity, to rounding)."""


# --- rpy ---------------------------------------------------------------------------------------

def _wrap(angle: float) -> float:
    """Angle in (−π, π], with values within 1e-9 of −π given as +π (UR's files write π)."""
    a = float(np.mod(angle + np.pi, 2.0 * np.pi) - np.pi)
    return np.pi if a <= -np.pi + 1e-9 else a


def rpy_branches(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two URDF rpy triples (R = Rz(y)·Ry(p)·Rx(r)) of a rotation, each in (−π, π]:
    the one with |pitch| ≤ π/2 and the other, (r + π, π − p, y + π)."""
    r, p, y = pin.rpy.matrixToRpy(np.asarray(R, dtype=float))
    first = np.array([_wrap(r), _wrap(p), _wrap(y)])
    second = np.array([_wrap(r + np.pi), _wrap(np.pi - p), _wrap(y + np.pi)])
    return first, second


def rpy_ur(R: np.ndarray) -> np.ndarray:
    """rpy as UR's files write it: the branch with roll in [0, π] (roll > −1e-6)."""
    first, second = rpy_branches(R)
    return first if first[0] > -1e-6 else second


def rpy_near(R: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """rpy of R on the branch, and with the 2π multiples, nearest to ``reference`` (3,)."""
    candidates = [reference + np.mod(c - reference + np.pi, 2.0 * np.pi) - np.pi for c in rpy_branches(R)]
    return min(candidates, key=lambda c: float(np.max(np.abs(c - reference))))


# --- UR kinematics -----------------------------------------------------------------------------

@dataclass(frozen=True)
class URKinematics:
    """The six joint origins of ``ur_description``'s macro.

    Attributes:
        xyz: (6, 3) origin translations [m], rows ``UR_SEGMENTS``.
        rpy: (6, 3) origin rotations (roll, pitch, yaw) [rad], URDF convention.
        prefix: the robot's ``tf_prefix`` (text before ``shoulder_pan_joint``).
    """

    xyz: np.ndarray
    rpy: np.ndarray
    prefix: str = ""

    def values(self) -> list[float]:
        """The 36 numbers in file order (per segment x, y, z, roll, pitch, yaw)."""
        return [float(v) for k in range(6) for v in (*self.xyz[k], *self.rpy[k])]

    def hash(self) -> str:
        """``calib_`` + the first 16 hex digits of SHA-256 over the 36 values as written
        (``repr`` of each, joined by single spaces, file order), as a decimal number."""
        text = " ".join(number_text(v) for v in self.values())
        return "calib_" + str(int(hashlib.sha256(text.encode("ascii")).hexdigest()[:16], 16))

    def origins(self) -> np.ndarray:
        """(6, 4, 4) the joint origins O_k as transforms."""
        return np.array([_homogeneous(pin.rpy.rpyToMatrix(*self.rpy[k]), self.xyz[k]) for k in range(6)])


def number_text(v: float) -> str:
    """Shortest round-trip decimal of a float, without "-0.0"."""
    v = 0.0 if v == 0.0 else float(v)
    return repr(v)


def tidy(values: np.ndarray) -> np.ndarray:
    """Values as the UR file writes them: 15 significant digits, |v| < 1e-10 as 0 (the
    URDF's 11-digit π/2 leaves ~1e-12 crumbs; both far below the 1e-6 the file is checked to)."""
    v = np.asarray(values, dtype=float)
    v = np.where(np.abs(v) < 1e-10, 0.0, v)
    return np.vectorize(lambda x: float(f"{x:.15g}"))(v) if v.size else v


def _check_ur_chain(robot: Robot) -> str:
    """The chain's tf_prefix; RobotError unless it is the six UR revolute joints."""
    names = list(robot.joint_names)
    prefix = names[0][: -len(UR_JOINTS[0])] if names and names[0].endswith(UR_JOINTS[0]) else None
    if (len(names) != 6 or prefix is None or [n[len(prefix):] for n in names] != list(UR_JOINTS)
            or not all(n.startswith(prefix) for n in names)):
        raise RobotError(f"robot '{robot.name}': ur-kinematics needs the six joints {', '.join(UR_JOINTS)} "
                         f"of a Universal Robots arm; its chain {robot.base_frame} -> {robot.tool_frame} has "
                         f"{len(names)} joint(s) ({', '.join(names)})")
    if any(t == "prismatic" for t in robot.joint_types):
        raise RobotError(f"robot '{robot.name}': ur-kinematics needs revolute joints; the chain has a prismatic one")
    return prefix


def _has_frame(robot: Robot, name: str) -> bool:
    return any(f.name == name for f in robot.model.frames)


def ur_reference_frames(robot: Robot, prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """World placements (q = 0 of the chain) of the macro's base_link_inertia and tool0 frames.

    base_link_inertia is that link if the URDF has it (ROS 2 ``ur_description``), else UR's
    ``base`` frame (example-robot-data, ROS 1 ``ur_description``; base_link turned by π), else
    ``base_link`` turned by π. tool0 is that frame, else ``flange`` with the macro's flange →
    tool0 turn. Both must be rigid with the chain's base and last link respectively.
    """
    model, data = robot.model, robot.model.createData()
    q0 = robot.configurations(np.zeros(robot.n_joints))[0]
    pin.framesForwardKinematics(model, data, q0)

    def placement(name: str) -> tuple[np.ndarray, int]:
        fid = find_frame(model, name)
        return data.oMf[fid].homogeneous, model.frames[fid].parentJoint

    if _has_frame(robot, prefix + "base_link_inertia"):
        base, base_joint = placement(prefix + "base_link_inertia")
    elif _has_frame(robot, prefix + "base"):
        base, base_joint = placement(prefix + "base")
    elif _has_frame(robot, prefix + "base_link"):
        T, base_joint = placement(prefix + "base_link")
        base = T @ T_BASELINK_INERTIA
    else:
        raise RobotError(f"robot '{robot.name}': no {prefix}base_link_inertia, {prefix}base or {prefix}base_link "
                         "frame to place the UR base on")
    if _has_frame(robot, prefix + "tool0"):
        tool, tool_joint = placement(prefix + "tool0")
    elif _has_frame(robot, prefix + "flange"):
        T, tool_joint = placement(prefix + "flange")
        tool = T @ _homogeneous(T_FLANGE_TOOL0)
    else:
        raise RobotError(f"robot '{robot.name}': no {prefix}tool0 or {prefix}flange frame (the UR flange)")
    if base_joint != model.frames[robot.base_frame_id].parentJoint:
        raise RobotError(f"robot '{robot.name}': the UR base frame is not fixed to the chain's base {robot.base_frame}")
    if tool_joint != robot.joint_ids[-1]:
        raise RobotError(f"robot '{robot.name}': {prefix}tool0 is not fixed to the link {robot.joint_names[-1]} moves")
    return base, tool


def _axes(robot: Robot, T_world_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chain joint axes at q = 0 in the frame ``T_world_ref``: points (n, 3), directions (n, 3)."""
    model, data = robot.model, robot.model.createData()
    q0 = robot.configurations(np.zeros(robot.n_joints))[0]
    pin.forwardKinematics(model, data, q0)
    T_ref_world = dh.inverse_transform(T_world_ref)
    T = np.array([T_ref_world @ data.oMi[j].homogeneous for j in robot.joint_ids])
    directions = np.einsum("kij,kj->ki", T[:, :3, :3], joint_axes_local(robot))
    return T[:, :3, 3], directions / np.linalg.norm(directions, axis=1, keepdims=True)


def _check_on_axis(robot: Robot, tool: np.ndarray, point: np.ndarray, direction: np.ndarray) -> None:
    off = tool[:3, 3] - point
    distance = np.linalg.norm(off - np.dot(off, direction) * direction)
    tilt = np.arccos(np.clip(np.dot(tool[:3, 2], direction), -1.0, 1.0))
    if distance > ON_AXIS_TOLERANCE or tilt > ON_AXIS_TOLERANCE:
        raise RobotError(f"robot '{robot.name}': tool0 is {distance * 1e3:.3f} mm off and {np.rad2deg(tilt):.4f} deg "
                         f"tilted from {robot.joint_names[-1]}'s axis; ur_description puts tool0 on it (z along it)")


def nominal_ur_frames(robot: Robot) -> tuple[np.ndarray, str]:
    """UR's joint frames C_1 … C_6 (6, 4, 4) of a robot, in base_link_inertia coordinates, and
    its tf_prefix: C_k = F_{k−1}·Rz(θ_k)·Tz(d_k) of the DH frames of the axes, C_6 = tool0."""
    prefix = _check_ur_chain(robot)
    base, tool = ur_reference_frames(robot, prefix)
    T_inertia_tool = dh.inverse_transform(base) @ tool
    points, directions = _axes(robot, base)
    _check_on_axis(robot, T_inertia_tool, points[-1], directions[-1])
    params, _, frames = dh.from_axes(points, directions, robot.prismatic, T_inertia_tool)
    C = np.array([frames[k] @ dh.rot_z(params[k, dh.THETA]) @ dh.trans_z(params[k, dh.D]) for k in range(6)])
    C[5] = T_inertia_tool @ dh.inverse_transform(T_WRIST3_TOOL0)
    return C, prefix


def calibrated_ur_origins(nominal: Robot, calibrated: Robot) -> np.ndarray:
    """The calibrated arm's joint origins O_1 … O_6 (6, 4, 4), each as near the nominal one as
    the calibrated axes allow.

    Built joint by joint in the previous joint's (already chosen) frame C_{k−1}: the calibrated
    axis k expressed there, C_k's origin its point nearest the nominal origin translation, its x
    the nominal x projected perpendicular to the axis; C_6 is the calibrated tool0. Working
    in the local frames (not in base coordinates) keeps an error upstream, which moves every
    downstream axis by centimetres, out of the downstream origins.
    """
    C_nom, prefix = nominal_ur_frames(nominal)
    O_nom = _origins_from_frames(C_nom)
    if _check_ur_chain(calibrated) != prefix:
        raise RobotError(f"robot '{calibrated.name}': its UR joints have another prefix than {nominal.name}'s")
    base, tool = ur_reference_frames(calibrated, prefix)
    T_inertia_tool = dh.inverse_transform(base) @ tool
    points, directions = _axes(calibrated, base)
    _check_on_axis(calibrated, T_inertia_tool, points[-1], directions[-1])
    O = np.empty_like(O_nom)
    C = np.eye(4)
    for k in range(5):
        Cinv = dh.inverse_transform(C)
        z = Cinv[:3, :3] @ directions[k]
        p = Cinv[:3, :3] @ points[k] + Cinv[:3, 3]
        t_nom, x_nom = O_nom[k][:3, 3], O_nom[k][:3, 0]
        x = x_nom - np.dot(x_nom, z) * z
        x /= np.linalg.norm(x)
        O[k] = np.eye(4)
        O[k][:3, 0], O[k][:3, 1], O[k][:3, 2], O[k][:3, 3] = x, np.cross(z, x), z, p + np.dot(t_nom - p, z) * z
        C = C @ O[k]
    O[5] = dh.inverse_transform(C) @ T_inertia_tool @ dh.inverse_transform(T_WRIST3_TOOL0)
    return O


def _origins_from_frames(C: np.ndarray) -> np.ndarray:
    """O_k = C_{k−1}^{-1}·C_k (C_0 = base_link_inertia, the identity here)."""
    O = np.empty_like(C)
    O[0] = C[0]
    for k in range(1, 6):
        O[k] = dh.inverse_transform(C[k - 1]) @ C[k]
    return O


def ur_kinematics(nominal: Robot, calibrated: Robot | None = None) -> URKinematics:
    """The YAML's values for the nominal robot, or for ``calibrated`` (the same chain, corrected).

    The nominal rotations are written on UR's branch (roll in [0, π]: the shipped files), the
    calibrated ones on the branch nearest the nominal values.
    """
    C_nom, prefix = nominal_ur_frames(nominal)
    O = _origins_from_frames(C_nom)
    rpy = tidy(np.array([rpy_ur(O[k][:3, :3]) for k in range(6)]))
    if calibrated is None:
        return URKinematics(tidy(O[:, :3, 3]), rpy, prefix)
    O_c = calibrated_ur_origins(nominal, calibrated)
    rpy_c = np.array([rpy_near(O_c[k][:3, :3], rpy[k]) for k in range(6)])
    return URKinematics(tidy(O_c[:, :3, 3]), tidy(rpy_c), prefix)


def ur_macro_forward(kin: URKinematics, angles: np.ndarray) -> np.ndarray:
    """T_base_link_tool0 (N, 4, 4) that the macro builds from ``kin`` at joint angles (N, 6) [rad]."""
    angles = np.atleast_2d(angles)
    O = kin.origins()
    T = np.broadcast_to(T_BASELINK_INERTIA, (len(angles), 4, 4)).copy()
    for k in range(6):
        T = T @ O[k] @ dh.rot_z(angles[:, k])
    return T @ T_WRIST3_TOOL0


def ur_chain_error(robot: Robot, kin: URKinematics, angles: np.ndarray) -> tuple[float, float]:
    """Largest tool0 position [m] and z-axis [rad] difference between the macro built from ``kin``
    and the robot's own kinematics (Pinocchio) at chain angles (N, 6), both from base_link_inertia."""
    base, _ = ur_reference_frames(robot, kin.prefix)
    model, data = robot.model, robot.model.createData()
    tool_id = find_frame(model, kin.prefix + "tool0") if _has_frame(robot, kin.prefix + "tool0") else None
    macro = dh.inverse_transform(T_BASELINK_INERTIA) @ ur_macro_forward(kin, angles)  # inertia -> tool0
    pos, ang = 0.0, 0.0
    for T_m, q in zip(macro, robot.configurations(angles)):
        pin.framesForwardKinematics(model, data, q)
        if tool_id is not None:
            T = data.oMf[tool_id].homogeneous
        else:
            T = data.oMf[find_frame(model, kin.prefix + "flange")].homogeneous @ _homogeneous(T_FLANGE_TOOL0)
        T = dh.inverse_transform(base) @ T
        pos = max(pos, float(np.linalg.norm(T[:3, 3] - T_m[:3, 3])))
        ang = max(ang, float(np.arctan2(np.linalg.norm(np.cross(T[:3, 2], T_m[:3, 2])), np.dot(T[:3, 2], T_m[:3, 2]))))
    return pos, ang


def render_ur_kinematics(kin: URKinematics, comment_lines: list[str]) -> str:
    """The YAML text (``kinematics:`` with the six entries and ``hash``), comments first."""
    out = [f"# {line}" for line in comment_lines]
    out.append("kinematics:")
    for k, seg in enumerate(UR_SEGMENTS):
        out.append(f"  {seg}:")
        for key, v in zip(("x", "y", "z", "roll", "pitch", "yaw"), (*kin.xyz[k], *kin.rpy[k])):
            out.append(f"    {key}: {number_text(v)}")
    out.append(f'  hash: "{kin.hash()}"')
    return "\n".join(out) + "\n"


# --- Craig (modified) DH -----------------------------------------------------------------------

@dataclass(frozen=True)
class CraigTable:
    """A chain in Craig's convention.

    Link k maps Craig frame k−1 to frame k by
    ``Rx(α_{k−1})·Tx(a_{k−1})·Ry(β_{k−1})·Rz(θ_k + q_k)·Tz(d_k)`` (q into d when prismatic; β only
    where the standard link k−1 is a Hayati link). ``T_base_tool(q) = base · Π_k link_k · tool``.

    Attributes:
        rows: ``{name, type, theta, d, a, alpha, beta}`` per joint; row k holds a_{k−1}, α_{k−1},
            β_{k−1} (None when that link has no β) with θ_k, d_k.
        base: (4, 4) base frame → Craig frame 0 (on axis 1).
        tool: (4, 4) Craig frame n → tool frame (the last revolute joint has d_n = 0, so a flange
            offset along the last axis is here).
    """

    rows: list[dict]
    base: np.ndarray
    tool: np.ndarray


def craig_table(chain: dh.DHChain, params: np.ndarray | None = None) -> CraigTable:
    """The Craig table of a DH chain (standard/Hayati ``params`` (n, 5), default nominal).

    Craig frame k is the standard frame k−1 moved by Rz(θ_k)·Tz(d_k): on axis k at the foot of
    the common normal to axis k+1. Hence row k = (θ_k, d_k) of standard row k with (a, α, β) of
    standard row k−1; the last standard (a_n, α_n, β_n), and d_n of a revolute last joint, go
    into ``tool``.
    """
    params = chain.params if params is None else params
    n = chain.n
    rows = []
    for k, row in enumerate(dh.table(chain, params)):
        prev = params[k - 1] if k > 0 else np.zeros(5)
        last_fixed = k == n - 1 and not chain.prismatic[k]
        rows.append({
            "name": row["name"], "type": row["type"],
            "theta": row["theta"], "d": 0.0 if last_fixed else row["d"],
            "a": float(prev[dh.A]), "alpha": float(prev[dh.ALPHA]),
            "beta": float(prev[dh.BETA]) if k > 0 and chain.hayati[k - 1] else None,
        })
    last = params[n - 1]
    shift = 0.0 if chain.prismatic[n - 1] else last[dh.D]
    tool = (dh.trans_z(shift) @ dh.trans_x(last[dh.A]) @ dh.rot_x(last[dh.ALPHA]) @ dh.rot_y(last[dh.BETA])
            @ chain.T_dhn_tool)
    return CraigTable(rows, chain.T_base_dh0.copy(), tool)


# --- joint origins for xacro users -------------------------------------------------------------

@dataclass(frozen=True)
class JointOrigin:
    """One joint's ``<origin>`` in a URDF: ``xyz`` [m] and ``rpy`` [rad] as (3,) arrays."""

    name: str
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    nominal_xyz: np.ndarray | None
    nominal_rpy: np.ndarray | None


def _parse_triple(text: str | None, where: str) -> np.ndarray:
    if text is None:
        return np.zeros(3)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = np.zeros(0)
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise RobotError(f"{where}: '{text}' is not three finite numbers")
    return values


def urdf_joint_origins(robot: Robot, names: list[str]) -> dict[str, tuple[str, str, np.ndarray, np.ndarray]]:
    """``name -> (parent, child, xyz, rpy)`` of the named joints of the robot's plain URDF."""
    found: dict[str, tuple[str, str, np.ndarray, np.ndarray]] = {}
    for joint in robot.urdf_root().findall("joint"):
        name = joint.get("name", "")
        if name not in names or name in found:
            continue
        origin = joint.find("origin")
        where = f"{robot.urdf_path}: joint '{name}' origin"
        xyz = _parse_triple(None if origin is None else origin.get("xyz"), where + " xyz")
        rpy = _parse_triple(None if origin is None else origin.get("rpy"), where + " rpy")
        parent, child = joint.find("parent"), joint.find("child")
        found[name] = (parent.get("link", "") if parent is not None else "", child.get("link", "") if child is not None else "",
                       xyz, rpy)
    missing = [n for n in names if n not in found]
    if missing:
        raise RobotError(f"{robot.urdf_path}: no joint '{missing[0]}'")
    return found


def joint_origins(nominal: Robot, calibrated: Robot, extra: tuple[str, ...] = ()) -> list[JointOrigin]:
    """The calibrated URDF's origins of the chain joints (and of ``extra`` joints it has, e.g. the
    TCP joint, nominal None when the nominal URDF lacks them), with the nominal ones."""
    names = list(calibrated.joint_names)
    cal_extra = [e for e in extra if e in {j.get("name") for j in calibrated.urdf_root().findall("joint")}]
    cal = urdf_joint_origins(calibrated, names + cal_extra)
    nom_names = {j.get("name") for j in nominal.urdf_root().findall("joint")}
    nom = urdf_joint_origins(nominal, [n for n in names + cal_extra if n in nom_names])
    out = []
    for name in names + cal_extra:
        parent, child, xyz, rpy = cal[name]
        nominal_values = nom.get(name)
        if nominal_values is not None and nominal_values[:2] != (parent, child):
            raise RobotError(f"{calibrated.urdf_path}: joint '{name}' joins {parent} -> {child}, but in "
                             f"{nominal.urdf_path} {nominal_values[0]} -> {nominal_values[1]}: not the same robot")
        out.append(JointOrigin(name, parent, child, xyz, rpy,
                               None if nominal_values is None else nominal_values[2],
                               None if nominal_values is None else nominal_values[3]))
    return out


def origin_attributes(xyz: np.ndarray, rpy: np.ndarray) -> tuple[str, str]:
    """The ``xyz`` and ``rpy`` attribute texts (shortest round-trip decimals, ``-0.0`` kept: the
    text ``calibrate`` wrote in the URDF, character for character)."""
    return " ".join(repr(float(v)) for v in xyz), " ".join(repr(float(v)) for v in rpy)


def origin_element(xyz: np.ndarray, rpy: np.ndarray) -> str:
    a, b = origin_attributes(xyz, rpy)
    return f'<origin xyz="{a}" rpy="{b}"/>'


def origins_document(origins: list[JointOrigin]) -> dict:
    """The YAML/JSON content: joint name → parent, child, xyz / rpy strings (the attribute
    texts), x y z roll pitch yaw numbers, origin (the element), nominal_xyz / nominal_rpy."""
    doc: dict[str, dict] = {}
    for o in origins:
        xyz, rpy = origin_attributes(o.xyz, o.rpy)
        entry: dict[str, str | float] = {"parent": o.parent, "child": o.child, "xyz": xyz, "rpy": rpy}
        entry.update({k: float(v) for k, v in zip(("x", "y", "z", "roll", "pitch", "yaw"), (*o.xyz, *o.rpy))})
        entry["origin"] = origin_element(o.xyz, o.rpy)
        if o.nominal_xyz is not None and o.nominal_rpy is not None:
            entry["nominal_xyz"], entry["nominal_rpy"] = origin_attributes(o.nominal_xyz, o.nominal_rpy)
        doc[o.name] = entry
    return doc


AXIS_TOLERANCE = 1e-9
"""Largest difference per component between a chain joint's ``<axis xyz>`` in the calibrated and
the nominal URDF (``calibrate`` copies axes: a turned, reversed or scaled axis is another robot)."""

FRAME_TOLERANCE = 1e-6
"""[m, rad] Largest change of the base or tool frame on its joint (``calibrate`` leaves links as
they are: a moved flange is another robot, or a hand edit)."""


def _urdf_axes(robot: Robot) -> dict[str, np.ndarray]:
    """``<axis xyz>`` of each chain joint as written in the URDF (default 1 0 0), not normalised."""
    axes = {name: np.array([1.0, 0.0, 0.0]) for name in robot.joint_names}
    for joint in robot.urdf_root().findall("joint"):
        name = joint.get("name")
        axis = joint.find("axis")
        if name in axes and axis is not None and axis.get("xyz") is not None:
            axes[name] = _parse_triple(axis.get("xyz"), f"{robot.urdf_path}: joint '{name}' axis xyz")
    return axes


def _frame_in_joint(robot: Robot, frame: str) -> np.ndarray | None:
    """The frame's placement (4, 4) on the joint that carries it, or None if the robot has no such frame."""
    if not any(f.name == frame for f in robot.model.frames):
        return None
    from ..model.robot import find_frame

    return robot.model.frames[find_frame(robot.model, frame)].placement.homogeneous


def calibration_mismatch(nominal: Robot, calibrated: Robot) -> str | None:
    """Why ``calibrated`` cannot be a calibration of ``nominal``, or None when it can be.

    It must have the same chain joints, and each chain joint's placement (its origin relative to
    the previous joint, Pinocchio's ``jointPlacements``) within what a plausible calibration
    changes: a translation of at most ``√2·MAX_LENGTH_CHANGE`` (d and a both at the bound) plus
    ``MAX_ANGLE_CHANGE`` times the nominal offset's length (an upstream angle correction swings
    it), and a rotation of at most ``√2·MAX_ANGLE_CHANGE`` (see :mod:`urdfcal.fit.checks`).
    A UR10 URDF given as the calibration of a UR5 moves the elbow by 194 mm and is named here.
    The chain joints must also have the same types and ``<axis>`` (as written, within
    :data:`AXIS_TOLERANCE`), and the base and tool frames the same place on their joints
    (:data:`FRAME_TOLERANCE`): ``calibrate`` changes joint origins and nothing else of the chain.
    """
    from ..fit.checks import MAX_ANGLE_CHANGE, MAX_LENGTH_CHANGE

    if list(calibrated.joint_names) != list(nominal.joint_names):
        return (f"its chain ({', '.join(calibrated.joint_names)}) differs from {nominal.name}'s "
                f"({', '.join(nominal.joint_names)})")
    if list(calibrated.joint_types) != list(nominal.joint_types):
        k = next(i for i, (a, b) in enumerate(zip(calibrated.joint_types, nominal.joint_types)) if a != b)
        return (f"not the same robot as {nominal.name}: joint '{nominal.joint_names[k]}' is {calibrated.joint_types[k]}, "
                f"{nominal.joint_types[k]} in {nominal.name}")
    axes_nominal, axes_calibrated = _urdf_axes(nominal), _urdf_axes(calibrated)
    for name in nominal.joint_names:
        a, b = axes_nominal[name], axes_calibrated[name]
        if not np.allclose(a, b, rtol=0.0, atol=AXIS_TOLERANCE):
            return (f"not the same robot as {nominal.name} (not a calibration of it): joint '{name}' has axis "
                    f"'{' '.join(number_text(v) for v in b)}', nominal '{' '.join(number_text(v) for v in a)}' "
                    "(a calibration changes origins, never an axis)")
    worst = None
    for name, jn, jc in zip(nominal.joint_names, nominal.joint_ids, calibrated.joint_ids):
        a, b = nominal.model.jointPlacements[jn], calibrated.model.jointPlacements[jc]
        shift = float(np.linalg.norm(b.translation - a.translation))
        bound = np.sqrt(2.0) * MAX_LENGTH_CHANGE + MAX_ANGLE_CHANGE * float(np.linalg.norm(a.translation))
        turn = float(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)))
        if shift > bound and (worst is None or shift / bound > worst[0]):
            worst = (shift / bound, f"joint '{name}' sits {shift * 1e3:.0f} mm from its nominal origin "
                                    f"(a calibration moves it by at most {bound * 1e3:.0f} mm)")
        elif turn > np.sqrt(2.0) * MAX_ANGLE_CHANGE and (worst is None or turn / (np.sqrt(2.0) * MAX_ANGLE_CHANGE) > worst[0]):
            worst = (turn / (np.sqrt(2.0) * MAX_ANGLE_CHANGE),
                     f"joint '{name}' is turned {np.rad2deg(turn):.1f} deg from its nominal origin "
                     f"(a calibration turns it by at most {np.rad2deg(np.sqrt(2.0) * MAX_ANGLE_CHANGE):.1f} deg)")
    if worst is not None:
        return f"not the same robot as {nominal.name} (not a calibration of it): {worst[1]}"
    for role, frame in (("base frame", nominal.base_frame), ("tool frame", nominal.tool_frame)):
        fa, fb = _frame_in_joint(nominal, frame), _frame_in_joint(calibrated, frame)
        if fa is None or fb is None:
            continue
        a, b = fa, fb
        shift = float(np.linalg.norm(b[:3, 3] - a[:3, 3]))
        turn = float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])))
        if shift > FRAME_TOLERANCE or turn > FRAME_TOLERANCE:
            return (f"not the same robot as {nominal.name} (not a calibration of it): its {role} {frame} sits "
                    f"{shift * 1e3:.3f} mm / {np.rad2deg(turn):.3f} deg from where {nominal.name}'s is on its joint "
                    "(a calibration moves joint origins only)")
    return None



# --- franka_description kinematics.yaml -------------------------------------------------------

def _franka_prefix(robot: Robot) -> str:
    """The chain's frame prefix (``fr3_``); RobotError unless it is franka_description's layout:
    seven revolute joints ``<prefix>joint1`` … ``joint7`` from ``<prefix>link0`` to ``<prefix>link8``."""
    names = list(robot.joint_names)
    prefix = names[0][: -len("joint1")] if names and names[0].endswith("joint1") else ""
    expected = [f"{prefix}joint{k}" for k in range(1, 8)]
    if names != expected or any(t == "prismatic" for t in robot.joint_types):
        raise RobotError(f"robot '{robot.name}': franka-kinematics needs the seven revolute joints joint1 ... joint7 "
                         f"of a Franka arm (fr3_joint1 ...); its chain {robot.base_frame} -> {robot.tool_frame} has "
                         f"{len(names)} joint(s) ({', '.join(names)})")
    for what, frame, want in (("base", robot.base_frame, f"{prefix}link0"), ("tool", robot.tool_frame, f"{prefix}link8")):
        if frame != want:
            raise RobotError(f"robot '{robot.name}': franka-kinematics describes {prefix}link0 -> {prefix}link8; the "
                             f"chain's {what} frame is {frame} (give --{what}-frame {want})")
    return prefix


def _axis_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking z onto the unit ``axis`` (the smallest turn; identity for z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, axis))
    v = np.cross(z, axis)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return pin.exp3(v / s * np.arctan2(s, c))


def franka_origins(robot: Robot) -> np.ndarray:
    """The joint origins O_1 … O_8 (8, 4, 4) franka_description's macro needs to build the robot's
    chain ``<prefix>link0 → <prefix>link8``: C_0 = link0, C_k = joint k's frame at q = 0 turned
    so that z is its axis (zero offsets are in it), O_k = C_{k−1}⁻¹·C_k, O_8 = C_7⁻¹·T_link8."""
    _franka_prefix(robot)
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.configurations(np.zeros(robot.n_joints))[0])
    C_prev = data.oMf[robot.base_frame_id].homogeneous
    axes = joint_axes_local(robot)
    O = np.empty((8, 4, 4))
    for k, jid in enumerate(robot.joint_ids):
        C = data.oMi[jid].homogeneous @ _homogeneous(_axis_frame(axes[k] / np.linalg.norm(axes[k])))
        O[k] = dh.inverse_transform(C_prev) @ C
        C_prev = C
    O[7] = dh.inverse_transform(C_prev) @ data.oMf[robot.tool_frame_id].homogeneous
    return O


def franka_kinematics(nominal: Robot, calibrated: Robot | None = None) -> np.ndarray:
    """The kinematics.yaml values (8, 6): x y z [m] roll pitch yaw [rad] of joint1 … joint8, for
    the nominal robot or for ``calibrated`` (rotations on the rpy branch nearest the nominal's)."""
    prefix = _franka_prefix(nominal)
    O_nom = franka_origins(nominal)
    rpy_nom = np.array([rpy_branches(O_nom[k][:3, :3])[0] for k in range(8)])
    if calibrated is None:
        return _crumbs(np.hstack([O_nom[:, :3, 3], rpy_nom]))
    if _franka_prefix(calibrated) != prefix:
        raise RobotError(f"robot '{calibrated.name}': its joints have another prefix than {nominal.name}'s")
    O = franka_origins(calibrated)
    rpy = np.array([rpy_near(O[k][:3, :3], rpy_nom[k]) for k in range(8)])
    return _crumbs(np.hstack([O[:, :3, 3], rpy]))


def _crumbs(values: np.ndarray) -> np.ndarray:
    """|v| < 1e-12 as 0 (rounding crumbs of a matrix → rpy round trip); all other digits kept."""
    return np.where(np.abs(values) < 1e-12, 0.0, values)


def franka_chain_error(robot: Robot, values: np.ndarray, angles: np.ndarray) -> tuple[float, float]:
    """Largest link8 position [m] and rotation [rad] difference between franka_description's
    chain built from ``values`` (8, 6) and the robot's own, at chain angles (N, 7)."""
    from ..model.franka_kinematics import chain_forward, origins

    A = chain_forward(origins(values), angles)
    B = robot.frame_poses(angles)
    pos = float(np.max(np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)))
    ang = max(float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3]))) for a, b in zip(A, B))
    return pos, ang
