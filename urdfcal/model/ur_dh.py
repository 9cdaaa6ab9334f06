"""Universal Robots arms built from a DH table or a UR kinematics YAML: URDF text generated here.

A profile with a ``[ur_dh]`` table (the UR e-Series profiles in ``robots/``) describes the arm by
UR's published standard DH parameters (Universal Robots, "DH parameters for calculations of
kinematics and dynamics"): link k maps DH frame k−1 to frame k by

    Rz(q_k) · Tz(d_k) · Tx(a_k) · Rx(α_k)        (θ_k = 0 for every UR arm)

The URDF generated from it has the layout of ``ur_description``'s ROS 2 macro
(``urdf/ur_macro.xacro``), so that ``export --format ur-kinematics`` and a UR driver read it:

    base_link --Rz(π)--> base_link_inertia --O_1--> shoulder_link --O_2--> upper_arm_link --O_3-->
    forearm_link --O_4--> wrist_1_link --O_5--> wrist_2_link --O_6--> wrist_3_link
    --rpy(0, −π/2, −π/2)--> flange --rpy(π/2, 0, π/2)--> tool0

plus the ROS-Industrial ``base`` frame (base_link turned by π about z: UR's DH frame 0). Each
joint turns about the z axis of the frame after its origin O_k. From the DH table the joint
frame k is DH frame k−1 moved by Tz(d_k), so O_1 = Tz(d_1) and O_k = Tx(a_{k−1})·Rx(α_{k−1})·Tz(d_k)
(k = 2 … 6); tool0 is then DH frame 6 (a_6 = α_6 = 0).

A UR kinematics YAML (``kinematics: {shoulder: {x, y, z, roll, pitch, yaw}, upper_arm: …}``: the
controller's factory calibration as ur_robot_driver's calibration tool writes it, and what
``export --format ur-kinematics`` writes) gives the six origins O_k directly (URDF rpy).

Masses are UR's published link masses, each centre of mass at the middle of its link (a rough
figure: only ``--compliance`` uses it); no collision geometry. Visuals are plain cylinders from
each joint to the next, or, for a profile with a ``[ur_meshes]`` table when the caller found
ur_description (``--package-dir ur_description=DIR``, or ROS's package paths), ur_description's
own visual meshes (``package://ur_description/meshes/<model>/visual/*.dae``, none copied here)
placed as its macro places them (:data:`VISUAL_RPY`, :func:`visual_origins`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._records import record
from ..errors import RobotError

SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
"""The kinematics YAML's entries, base to tool (ur_description's names)."""
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
LINKS = ("base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
         "wrist_3_link")
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")

PLAUSIBLE_TOOL_DEVIATION = 0.02
"""[m] largest tool0 distance between a kinematics YAML and the profile's DH table (over random
configurations) accepted as the same arm model: factory calibrations move tool0 by millimetres;
another model's file (a UR10e's for a UR5e) by decimetres."""


@record(frozen=True)
class URTable:
    """A UR arm's standard DH table (θ_k = 0) and link masses.

    Attributes:
        d, a, alpha: (6,) DH d_k [m], a_k [m], α_k [rad].
        mass: (6,) link masses [kg], shoulder to wrist 3.
        limit: joint range ±limit [rad] (the same for all joints).
    """

    d: np.ndarray
    a: np.ndarray
    alpha: np.ndarray
    mass: np.ndarray
    limit: float = 2.0 * math.pi


VISUAL_RPY = ((0.0, 0.0, math.pi), (0.0, 0.0, math.pi), (math.pi / 2, 0.0, -math.pi / 2), (math.pi / 2, 0.0, -math.pi / 2),
              (math.pi / 2, 0.0, 0.0), (0.0, 0.0, 0.0), (math.pi / 2, 0.0, 0.0))
"""URDF rpy [rad] of each link's visual mesh in its link frame, base_link_inertia then shoulder_link
… wrist_3_link (:data:`LINKS`), as ur_description's ``urdf/ur_macro.xacro`` places them (the same
for every model; the translations along z are the profile's ``[ur_meshes] offsets``)."""


@record(frozen=True)
class URMeshes:
    """Where an arm's visual meshes are in ur_description and how far along z its macro shifts them.

    Attributes:
        files: (7,) mesh paths inside the package, for :data:`LINKS` in order (its
            ``config/<model>/visual_parameters.yaml`` ``mesh: path:`` entries).
        offsets: (5,) [m] shifts along the link's z axis of the upper arm and forearm meshes
            (``shoulder_offset``, ``elbow_offset`` of its ``physical_parameters.yaml``) and of the
            three wrist meshes (``visual_offset`` of its ``visual_parameters.yaml``).
        package: the ROS package they are in.
    """

    files: tuple[str, ...]
    offsets: tuple[float, ...]
    package: str = "ur_description"


def read_meshes(raw: object, where: str) -> URMeshes:
    """The ``[ur_meshes]`` table of a profile: ``files`` (7 paths inside the package), ``offsets``
    (5 numbers [m]) and optionally ``package`` (default ur_description)."""
    if not isinstance(raw, dict):
        raise RobotError(f"{where}: [ur_meshes] must be a table with keys files, offsets")
    files, offsets, package = raw.get("files"), raw.get("offsets"), raw.get("package", "ur_description")
    if (not isinstance(files, list) or len(files) != len(LINKS)
            or not all(isinstance(f, str) and f and not f.startswith("/") and ".." not in f.split("/") for f in files)):
        raise RobotError(f"{where}: [ur_meshes] files must be a list of {len(LINKS)} paths inside the package "
                         f"(for {', '.join(LINKS)})")
    if (not isinstance(offsets, list) or len(offsets) != 5
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in offsets)):
        raise RobotError(f"{where}: [ur_meshes] offsets must be a list of 5 finite numbers [m] (shoulder, elbow, "
                         "wrist 1-3)")
    if not isinstance(package, str) or not package or "/" in package:
        raise RobotError(f"{where}: [ur_meshes] package must be a ROS package name")
    return URMeshes(tuple(files), tuple(float(x) for x in offsets), package)


def visual_origins(meshes: URMeshes) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(xyz [m], rpy [rad]) of each link's visual mesh in its link frame (:data:`LINKS` in order)."""
    shifts = (0.0, 0.0, *meshes.offsets)
    return [((0.0, 0.0, z), rpy) for z, rpy in zip(shifts, VISUAL_RPY)]


def read_table(raw: object, where: str) -> URTable:
    """The ``[ur_dh]`` table of a profile (keys d, a, alpha, mass: six numbers each, optional limit)."""
    if not isinstance(raw, dict):
        raise RobotError(f"{where}: [ur_dh] must be a table with keys d, a, alpha, mass")
    values = {}
    for key in ("d", "a", "alpha", "mass"):
        v = raw.get(key)
        if (not isinstance(v, list) or len(v) != 6 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                or not all(math.isfinite(x) for x in v)):
            raise RobotError(f"{where}: [ur_dh] {key} must be a list of 6 finite numbers")
        values[key] = np.array(v, dtype=float)
    limit = raw.get("limit", 2.0 * math.pi)
    if not isinstance(limit, (int, float)) or not 0 < limit <= 4 * math.pi:
        raise RobotError(f"{where}: [ur_dh] limit must be a number in (0, 4 pi] rad")
    return URTable(values["d"], values["a"], values["alpha"], values["mass"], float(limit))


def _tz(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _tx_rx(a: float, alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0, 0, a], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def origins_from_table(table: URTable) -> np.ndarray:
    """The macro's joint origins O_1 … O_6 (6, 4, 4) of a DH table (see the module docstring)."""
    placements = np.empty((6, 4, 4))
    placements[0] = _tz(table.d[0])
    for k in range(1, 6):
        placements[k] = _tx_rx(table.a[k - 1], table.alpha[k - 1]) @ _tz(table.d[k])
    return placements


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy of a rotation (pitch in [−π/2, π/2])."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.cos(pitch) < 1e-9:  # gimbal lock: put everything in yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def read_kinematics_yaml(path: Path) -> np.ndarray:
    """The six joint origins O_k (6, 4, 4) of a UR kinematics YAML (``kinematics:`` with the
    segments of :data:`SEGMENTS`, each x y z [m] roll pitch yaw [rad]; ``hash`` is ignored)."""
    from ..files import SMALL_INPUT_LIMIT, load_yaml, quoted, read_input_text

    text = read_input_text(path, "--kinematics YAML", RobotError, SMALL_INPUT_LIMIT)
    doc = load_yaml(text, f"--kinematics {path}", RobotError)
    kin = doc.get("kinematics") if isinstance(doc, dict) else None
    if not isinstance(kin, dict):
        raise RobotError(f"--kinematics {path}: no 'kinematics:' mapping (expected UR's calibration YAML with "
                         f"{', '.join(SEGMENTS)})")
    placements = np.empty((6, 4, 4))
    for k, seg in enumerate(SEGMENTS):
        entry = kin.get(seg)
        if not isinstance(entry, dict):
            raise RobotError(f"--kinematics {path}: no 'kinematics: {seg}:' entry (needs {', '.join(SEGMENTS)})")
        values = []
        for key in KEYS:
            v = entry.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RobotError(f"--kinematics {path}: kinematics {seg} {key} must be a finite number (got {quoted(v)})")
            values.append(float(v))
        placements[k] = np.eye(4)
        placements[k][:3, :3] = _rpy_matrix(*values[3:])
        placements[k][:3, 3] = values[:3]
    return placements


def chain_forward(origins: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """T_base_link_inertia_tool0 (N, 4, 4) of joint origins (6, 4, 4) at angles (N, 6) [rad]."""
    angles = np.atleast_2d(angles)
    out = np.empty((len(angles), 4, 4))
    for i, q in enumerate(angles):
        T = np.eye(4)
        for origin, qk in zip(origins, q):
            c, s = math.cos(qk), math.sin(qk)
            T = T @ origin @ np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])
        out[i] = T
    return out


def check_plausible(origins: np.ndarray, table: URTable, path: Path, name: str) -> None:
    """Refuse a kinematics YAML whose arm is not the profile's model (tool0 more than
    :data:`PLAUSIBLE_TOOL_DEVIATION` from the DH table's at fixed spread configurations)."""
    grid = np.linspace(-math.pi, math.pi, 7)
    angles = np.array([[grid[(3 * i + k * (i // 7 + 1)) % 7] for k in range(6)] for i in range(49)])
    gap = np.linalg.norm(chain_forward(origins, angles)[:, :3, 3] - chain_forward(origins_from_table(table), angles)[:, :3, 3],
                         axis=1).max()
    if gap > PLAUSIBLE_TOOL_DEVIATION:
        raise RobotError(f"--kinematics {path}: its tool0 is up to {gap * 1e3:.0f} mm from the {name} DH table's "
                         f"(a factory calibration moves it by millimetres); is it another arm model's file?")


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(repr(float(v) + 0.0) for v in T[:3, 3])
    rpy = " ".join(repr(float(v) + 0.0) for v in _matrix_rpy(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _mesh_visual(meshes: URMeshes, k: int) -> str:
    """The ``<visual>`` of link :data:`LINKS` [k]: ur_description's mesh where its macro puts it."""
    xyz, rpy = visual_origins(meshes)[k]
    return (f'<visual><origin xyz="{" ".join(repr(v + 0.0) for v in xyz)}" rpy="{" ".join(repr(v + 0.0) for v in rpy)}"/>'
            f'<geometry><mesh filename="package://{meshes.package}/{meshes.files[k]}"/></geometry></visual>')


def urdf_text(name: str, table: URTable, origins: np.ndarray, source: str, meshes: URMeshes | None = None) -> str:
    """URDF text of the arm with joint origins (6, 4, 4) (from :func:`origins_from_table` or
    :func:`read_kinematics_yaml`); ``source`` is said in a comment. Visuals: ur_description's
    meshes (``meshes``), else cylinders."""
    base_visual = (_mesh_visual(meshes, 0) if meshes is not None else
                   '<visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></visual>')
    drawn = f"visual meshes of {meshes.package}" if meshes is not None else "cylinders as visuals"
    out = ['<?xml version="1.0"?>', f'<robot name="{name}">',
           f"  <!-- generated by urdfcal from {source}; link layout of ur_description's ur_macro.xacro; {drawn} -->",
           '  <link name="base_link"/>', '  <link name="base"/>',
           '  <joint name="base_link-base_fixed_joint" type="fixed"><parent link="base_link"/><child link="base"/>'
           f'<origin xyz="0 0 0" rpy="0 0 {math.pi!r}"/></joint>',
           f'  <link name="base_link_inertia">{base_visual}</link>',
           '  <joint name="base_link-base_link_inertia" type="fixed"><parent link="base_link"/>'
           f'<child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 {math.pi!r}"/></joint>']
    next_origins = list(origins[1:]) + [np.eye(4)]
    for k in range(6):
        link = LINKS[k + 1]
        # centre of mass halfway to the next joint's origin (a rough figure, see the module docstring)
        com = " ".join(repr(float(v) / 2.0 + 0.0) for v in next_origins[k][:3, 3])
        length = max(float(np.linalg.norm(next_origins[k][:3, 3])), 0.05)
        visual = ""
        if meshes is not None:
            visual = _mesh_visual(meshes, k + 1)
        elif np.linalg.norm(next_origins[k][:3, 3]) > 1e-6:
            p = next_origins[k][:3, 3]
            direction = p / np.linalg.norm(p)
            # a cylinder (along its z) from this joint to the next: turn z onto the direction
            axis = np.cross([0.0, 0.0, 1.0], direction)
            angle = math.acos(max(-1.0, min(1.0, float(direction[2]))))
            R = np.eye(3) if np.linalg.norm(axis) < 1e-12 else _axis_angle(axis / np.linalg.norm(axis), angle)
            if np.linalg.norm(axis) < 1e-12 and direction[2] < 0:
                R = np.diag([1.0, -1.0, -1.0])
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p / 2.0
            visual = f"<visual>{_origin(T)}<geometry><cylinder radius=\"0.04\" length=\"{length!r}\"/></geometry></visual>"
        m = float(table.mass[k])
        inertia = m * 0.01  # [kg m²] a placeholder of the right order (only gravity is ever used)
        out.append(f'  <link name="{link}"><inertial><origin xyz="{com}"/><mass value="{m!r}"/>'
                   f'<inertia ixx="{inertia!r}" iyy="{inertia!r}" izz="{inertia!r}" ixy="0" ixz="0" iyz="0"/>'
                   f"</inertial>{visual}</link>")
        out.append(f'  <joint name="{JOINTS[k]}" type="revolute"><parent link="{LINKS[k]}"/><child link="{link}"/>'
                   f'{_origin(origins[k])}<axis xyz="0 0 1"/>'
                   f'<limit lower="{-table.limit!r}" upper="{table.limit!r}" effort="150" velocity="3.14"/></joint>')
    out += ['  <link name="flange"/>',
            '  <joint name="wrist_3-flange" type="fixed"><parent link="wrist_3_link"/><child link="flange"/>'
            f'<origin xyz="0 0 0" rpy="0 {-math.pi / 2!r} {-math.pi / 2!r}"/></joint>',
            '  <link name="tool0"/>',
            '  <joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/>'
            f'<origin xyz="0 0 0" rpy="{math.pi / 2!r} 0 {math.pi / 2!r}"/></joint>',
            "</robot>", ""]
    return "\n".join(out)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
