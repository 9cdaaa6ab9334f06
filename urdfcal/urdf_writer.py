"""Writing a corrected URDF: only the chain's moving-joint origins change, plus a TCP link.

Everything else in the file (comments, transmissions, gazebo and ros2_control blocks, meshes,
limits, unknown tags) is carried over as parsed. Each URDF body keeps its placement relative to
the joint that moves it, so meshes and inertias stay attached to their bodies.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import dh
from .errors import RobotError
from .robot import Robot, carrying_link, with_joint_placements


def calibrated_model(robot: Robot, chain: dh.DHChain, params: np.ndarray) -> tuple[pin.Model, np.ndarray]:
    """Pinocchio model with the corrected chain, and the tool frame's placement in joint n's frame."""
    placements, T_jointn_tool = dh.joint_placements(chain, params)
    return with_joint_placements(robot, placements), T_jointn_tool


def joint_origins(robot: Robot, model: pin.Model, T_jointn_tool: np.ndarray, tcp: np.ndarray, parents: dict[str, str]):
    """URDF ``<origin>`` transforms of the chain joints and of the TCP joint, from a Pinocchio model.

    Args:
        model: the robot's model with (corrected or perturbed) chain joint placements.
        T_jointn_tool: tool frame in the last chain joint's frame under that model.
        tcp: tool tip in the tool frame [m].
        parents: URDF parent link name of each chain joint.

    Returns:
        (dict joint name → 4×4 origin relative to its parent link, TCP parent link, 4×4 TCP origin)
    """
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.configurations(np.zeros(robot.n_joints))[0])
    origins = {}
    for jid, name in zip(robot.joint_ids, robot.joint_names):
        T_world_parent = data.oMf[_link_frame(model, parents[name])].homogeneous
        origins[name] = dh.inverse_transform(T_world_parent) @ data.oMi[jid].homogeneous
    link = carrying_link(model, robot.tool_frame_id)
    T_world_link = data.oMf[_link_frame(model, link)].homogeneous
    T_world_tool = data.oMi[robot.joint_ids[-1]].homogeneous @ T_jointn_tool
    T_tool_tcp = np.eye(4)
    T_tool_tcp[:3, 3] = tcp
    return origins, link, dh.inverse_transform(T_world_link) @ T_world_tool @ T_tool_tcp


def _link_frame(model: pin.Model, link: str) -> int:
    for i, f in enumerate(model.frames):
        if f.name == link and f.type == pin.FrameType.BODY:
            return i
    raise RobotError(f"link '{link}' not found in the model")


def _origin_attributes(T: np.ndarray) -> dict[str, str]:
    rpy = pin.rpy.matrixToRpy(T[:3, :3])
    return {"xyz": " ".join(repr(float(v)) for v in T[:3, 3]), "rpy": " ".join(repr(float(v)) for v in rpy)}


def write_calibrated_urdf(
    robot: Robot,
    chain: dh.DHChain,
    params: np.ndarray,
    tcp: np.ndarray,
    out_path: Path,
    tcp_name: str = "tcp",
    force: bool = False,
) -> Path:
    """Write the URDF of DH parameters ``params`` (n, 5) and tool tip ``tcp`` [m, tool frame].

    Atomic; refuses to write onto the input URDF, over an existing file unless ``force``, or
    with a ``tcp_name`` already used by a link or joint.
    """
    model, T_jointn_tool = calibrated_model(robot, chain, params)
    return write_model_urdf(robot, model, T_jointn_tool, tcp, out_path, tcp_name, force)


def write_model_urdf(
    robot: Robot,
    model: pin.Model,
    T_jointn_tool: np.ndarray,
    tcp: np.ndarray,
    out_path: Path,
    tcp_name: str = "tcp",
    force: bool = False,
) -> Path:
    """Write the robot's URDF with the chain joint origins of ``model`` and a TCP link (see above)."""
    out_path = Path(out_path)
    if out_path.exists() and out_path.resolve() == Path(robot.urdf_path).resolve():
        raise RobotError(f"{out_path}: refusing to overwrite the input URDF")
    if out_path.exists() and not force:
        raise RobotError(f"{out_path}: exists (use --force to replace it)")
    tree = robot.urdf_tree()  # the plain URDF the model was read from (xacro expanded)
    root = tree.getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {l.get("name") for l in root.findall("link")}
    tcp_joint = f"{tcp_name}_joint"
    if tcp_name in links or tcp_name in joints or tcp_joint in joints or tcp_joint in links:
        raise RobotError(f"TCP name '{tcp_name}' is already used in {robot.urdf_path} (choose another with --tcp-name)")
    parents = {}
    for name in robot.joint_names:
        elem = joints.get(name)
        if elem is None or elem.find("parent") is None:
            raise RobotError(f"{robot.urdf_path}: joint '{name}' has no <parent> element")
        parents[name] = elem.find("parent").get("link")
    origins, tcp_parent, T_tcp = joint_origins(robot, model, T_jointn_tool, tcp, parents)

    for name, T in origins.items():
        elem = joints[name]
        origin = elem.find("origin")
        if origin is None:
            origin = ET.Element("origin")
            origin.tail = elem.find("parent").tail
            elem.insert(0, origin)
        origin.attrib.update(_origin_attributes(T))

    indent = _child_indent(root)
    comment = ET.Comment(f" urdfcal: calibrated tool tip, fixed to {tcp_parent} ")
    link = ET.Element("link", {"name": tcp_name})
    joint = ET.Element("joint", {"name": tcp_joint, "type": "fixed"})
    inner = indent + "  "
    for child in (
        ET.Element("origin", _origin_attributes(T_tcp)),
        ET.Element("parent", {"link": tcp_parent}),
        ET.Element("child", {"link": tcp_name}),
    ):
        child.tail = inner
        joint.append(child)
    joint.text = inner
    joint[-1].tail = indent
    last = root[-1] if len(root) else None
    for elem in (comment, link, joint):
        elem.tail = indent
        root.append(elem)
    if last is not None:
        last.tail = indent
    joint.tail = "\n"

    text = ET.tostring(root, encoding="unicode")
    write_text_atomically(out_path, '<?xml version="1.0" ?>\n' + text + "\n")
    return out_path


def _child_indent(root: ET.Element) -> str:
    if root.text and root.text.strip() == "":
        return root.text
    return "\n  "


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
