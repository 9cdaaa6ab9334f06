"""Writing a corrected URDF: only the chain's moving-joint origins change, plus a TCP link.

The output is the input file's text (for a xacro robot: the expanded plain URDF) with targeted
edits, so it is byte-identical everywhere else: XML declaration and encoding (ISO-8859-1 stays ISO-8859-1), byte-order mark, comments and
processing instructions before ``<robot>``, namespace prefixes and declarations, transmissions,
gazebo / ros2_control blocks, unknown tags, whitespace and line endings. The edits are

- the ``xyz`` / ``rpy`` attribute values of each chain joint's first ``<origin>`` (an origin
  element is inserted where a chain joint has none);
- relative mesh / texture ``filename`` attributes, rewritten so they resolve from the output's
  folder (``package://``, ``file://`` and absolute paths are kept as they are);
- one provenance comment, the TCP link (zero-mass ``<inertial>``) and its fixed joint, inserted
  before ``</robot>``.

Each URDF body keeps its placement relative to the joint that moves it, so meshes and inertias
stay attached to their bodies. Positions come from an expat parse of the decoded text.
"""

from __future__ import annotations

import os
import re
import xml.parsers.expat
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import RobotError
from ..files import write_atomically
from . import dh
from .robot import Robot, carrying_link, with_joint_placements
from .xmlsafe import XmlText, read_urdf

_ATTRIBUTE = re.compile(r"""\s+([^\s=/>]+)\s*=\s*("[^"]*"|'[^']*')""")
# what XML 1.0 does not allow (the complement of #x9 | #xA | #xD | [#x20-#xD7FF] | [#xE000-#xFFFD] |
# [#x10000-#x10FFFF]); spelled as the forbidden ranges, which compiles in 1 ms instead of 17
_NOT_XML_CHAR = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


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


# -- positions in the source text --------------------------------------------------------------

class _Joint:
    """A joint element's place in the source."""

    __slots__ = ("start", "end", "parent", "origin", "first_child")

    def __init__(self, start: int, end: int, parent: str | None = None, origin: tuple[int, int] | None = None,
                 first_child: int | None = None) -> None:
        self.start = start  # byte offsets (UTF-8 of the decoded text) of the start tag: [start, end)
        self.end = end
        self.parent = parent
        self.origin = origin  # first <origin> start tag
        self.first_child = first_child  # offset of the first child element's '<'


class _Layout:
    """Where things are in the source: byte offsets into ``source`` (UTF-8)."""

    __slots__ = ("source", "robot_end", "child_indent", "joints", "links", "filenames")

    def __init__(self, source: bytes) -> None:
        self.source = source
        self.robot_end = -1  # offset of '</robot>'
        self.child_indent: str | None = None
        self.joints: dict[str, _Joint] = {}
        self.links: set[str] = set()
        self.filenames: list[tuple[int, int, str]] = []  # mesh/texture start tags, filename


_TAG = re.compile(rb"""[^"'>]*(?:(?:"[^"]*"|'[^']*')[^"'>]*)*>""")
"""A tag from its '<' to the '>' that closes it: quoted attribute values may hold '>'."""


def _tag_end(source: bytes, start: int) -> int:
    """Offset just past the '>' closing the tag that starts at ``start`` (quotes respected)."""
    m = _TAG.match(source, start)
    if m is None:
        raise RobotError("unterminated tag")
    return m.end()


_LAYOUTS: dict[str, _Layout] = {}
"""The last text's layout: a calibrate checks the TCP name and writes the URDF from one text (read-only)."""


def _layout(text: str, where: str) -> _Layout:
    cached = _LAYOUTS.get(text)
    if cached is not None:
        return cached
    source = text.encode("utf-8")
    layout = _Layout(source)
    parser = xml.parsers.expat.ParserCreate()
    stack: list[str] = []
    current: list[_Joint | None] = [None]

    def start(name, attrs):
        pos = parser.CurrentByteIndex
        end = _tag_end(source, pos)
        depth = len(stack)
        if depth == 1:
            if layout.child_indent is None:
                before = source[:pos].rsplit(b"\n", 1)
                indent = before[-1].decode("utf-8") if len(before) == 2 else ""
                layout.child_indent = indent if indent.strip() == "" else ""
            if name == "joint" and "name" in attrs:
                joint = _Joint(pos, end)
                layout.joints.setdefault(attrs["name"], joint)
                current[0] = joint
            elif name == "link" and "name" in attrs:
                layout.links.add(attrs["name"])
        elif depth == 2 and stack[1] == "joint" and current[0] is not None:
            joint = current[0]
            if joint.first_child is None:
                joint.first_child = pos
            if name == "origin" and joint.origin is None:
                joint.origin = (pos, end)
            elif name == "parent" and joint.parent is None:
                joint.parent = attrs.get("link")
        if "filename" in attrs and name in ("mesh", "texture"):
            layout.filenames.append((pos, end, attrs["filename"]))
        stack.append(name)

    def end_(name):
        stack.pop()
        if len(stack) == 1 and name == "joint":
            current[0] = None
        if not stack:
            layout.robot_end = parser.CurrentByteIndex

    parser.StartElementHandler = start
    parser.EndElementHandler = end_
    try:
        parser.Parse(text, True)
    except xml.parsers.expat.ExpatError as exc:
        raise RobotError(f"{where}: malformed XML ({exc})") from None
    if layout.robot_end < 0 or source[layout.robot_end : layout.robot_end + 2] != b"</":
        raise RobotError(f"{where}: the <robot> element has no end tag to add the TCP before")
    _LAYOUTS.clear()
    _LAYOUTS[text] = layout
    return layout


def _set_attributes(tag: str, values: dict[str, str]) -> str:
    """A start tag's text with attribute values replaced (or added after the last attribute)."""
    m = re.match(r"<[^\s/>]+", tag)
    assert m is not None, "not a start tag"
    pos, found = m.end(), {}
    out, last = [tag[: m.end()]], m.end()
    while True:
        a = _ATTRIBUTE.match(tag, pos)
        if a is None:
            break
        name = a.group(1)
        if name in values and name not in found:
            quote = a.group(2)[0]
            out.append(tag[last : a.start(2)] + quote + _attr(values[name], quote) + quote)
            last = a.end()
            found[name] = True
        pos = a.end()
    out.append(tag[last:pos])
    out.extend(f' {k}="{_attr(v)}"' for k, v in values.items() if k not in found)
    out.append(tag[pos:])
    return "".join(out)


def _attr(value: str, quote: str = '"') -> str:
    # xml.sax.saxutils.escape would do, but importing it loads urllib and http.client (~25 ms)
    text = value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return text.replace('"', "&quot;") if quote == '"' else text.replace("'", "&apos;")


def _comment(text: str) -> str:
    """Text safe inside ``<!-- -->``: no '--', no trailing '-', only XML characters."""
    text = _NOT_XML_CHAR.sub("?", text)
    while "--" in text:
        text = text.replace("--", "- -")
    return text + " " if text.endswith("-") else text


def source_text(robot: Robot) -> XmlText:
    """The text the corrected URDF is made from: the URDF file itself (bytes, encoding and all),
    or for a xacro robot (or one generated from a profile's DH table) the plain URDF the model was
    built from (UTF-8)."""
    if Path(robot.urdf_path).suffix.lower() in {".xacro", ".toml"}:
        return XmlText(robot.urdf_xml.decode("utf-8"), "utf-8")
    return read_urdf(robot.urdf_path)


def check_tcp_name(name: str, robot: Robot) -> None:
    """Refuse a TCP link name that is empty, not XML text, or already a link or joint (also ``<name>_joint``)."""
    if not name or name.strip() != name or _NOT_XML_CHAR.search(name):
        raise RobotError(f"TCP link name '{name}': give a non-empty name without surrounding spaces or control characters")
    layout = _layout(source_text(robot).text, str(robot.urdf_path))
    taken = layout.links | set(layout.joints)
    for candidate in (name, f"{name}_joint"):
        if candidate in taken:
            raise RobotError(f"TCP name '{name}': '{candidate}' is already a link or joint in {robot.urdf_path} "
                             "(choose another TCP link name)")


def _mesh_path(value: str, source_dir: str, out_dir: str) -> str:
    if not value.strip() or _SCHEME.match(value) or os.path.isabs(value) or source_dir == out_dir:
        return value
    target = os.path.realpath(os.path.join(source_dir, value))
    try:
        return os.path.relpath(target, out_dir)
    except ValueError:  # another drive (Windows)
        return target


def render_model_urdf(
    robot: Robot,
    model: pin.Model,
    T_jointn_tool: np.ndarray,
    tcp: np.ndarray,
    out_path: Path,
    tcp_name: str = "tcp",
    provenance: str | None = None,
) -> bytes:
    """Bytes of the robot's URDF with the chain joint origins of ``model`` and a TCP link.

    Args:
        model: the robot's Pinocchio model with corrected (or perturbed) chain joint placements.
        T_jointn_tool: 4×4 tool frame in the last chain joint's frame under ``model``.
        tcp: (3,) tool tip in the tool frame [m].
        out_path: where the bytes will be written (relative mesh paths are made to resolve from
            its folder); nothing is written here.
        tcp_name: name of the new link (its fixed joint is ``<tcp_name>_joint``).
        provenance: free text for the comment before the TCP link (made comment-safe here).
    """
    check_tcp_name(tcp_name, robot)
    doc = source_text(robot)
    where = str(robot.urdf_path)
    layout = _layout(doc.text, where)
    src = layout.source
    nl = "\r\n" if b"\r\n" in src else "\n"
    parents = {}
    for name in robot.joint_names:
        joint = layout.joints.get(name)
        if joint is None or joint.parent is None:
            raise RobotError(f"{where}: joint '{name}' has no <parent> element")
        parents[name] = joint.parent
    origins, tcp_parent, T_tcp = joint_origins(robot, model, T_jointn_tool, tcp, parents)

    edits: list[tuple[int, int, str]] = []  # (start, end, replacement) in src offsets
    for name, T in origins.items():
        joint = layout.joints[name]
        values = _origin_attributes(T)
        if joint.origin is not None:
            s, e = joint.origin
            edits.append((s, e, _set_attributes(src[s:e].decode("utf-8"), values)))
        else:
            at = joint.first_child if joint.first_child is not None else joint.end
            gap = src[joint.end : at].decode("utf-8")
            element = f'<origin xyz="{values["xyz"]}" rpy="{values["rpy"]}"/>'
            edits.append((at, at, element + (gap if gap.strip() == "" else "")))
    source_dir = os.path.realpath(Path(robot.urdf_path).parent)
    out_dir = os.path.realpath(Path(out_path).parent)
    for s, e, filename in layout.filenames:
        new = _mesh_path(filename, source_dir, out_dir)
        if new != filename:
            edits.append((s, e, _set_attributes(src[s:e].decode("utf-8"), {"filename": new})))

    indent = layout.child_indent if layout.child_indent is not None else "  "
    step = indent if indent else "  "
    tcp_attrs = _origin_attributes(T_tcp)
    note = f" urdfcal: calibrated tool tip, fixed to {tcp_parent}" + (f"; {provenance}" if provenance else "") + " "
    lines = [
        f"<!--{_comment(note)}-->",
        f'<link name="{_attr(tcp_name)}">',
        f"{step}<inertial>",
        f'{step}{step}<origin xyz="0 0 0" rpy="0 0 0"/>',
        f'{step}{step}<mass value="0"/>',
        f'{step}{step}<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
        f"{step}</inertial>",
        "</link>",
        f'<joint name="{_attr(tcp_name + "_joint")}" type="fixed">',
        f'{step}<origin xyz="{tcp_attrs["xyz"]}" rpy="{tcp_attrs["rpy"]}"/>',
        f'{step}<parent link="{_attr(tcp_parent)}"/>',
        f'{step}<child link="{_attr(tcp_name)}"/>',
        "</joint>",
    ]
    block = "".join(indent + line + nl for line in lines)
    at = layout.robot_end
    line_start = src.rfind(b"\n", 0, at) + 1
    if line_start > 0 and src[line_start:at].strip() == b"":
        at = line_start  # '</robot>' starts a line: insert whole lines before it
    else:
        block = nl + block
    edits.append((at, at, block))

    out, last = [], 0
    for s, e, new in sorted(edits, key=lambda t: (t[0], t[1])):
        out.append(src[last:s])
        out.append(new.encode("utf-8"))
        last = e
    out.append(src[last:])
    return b"".join(out).decode("utf-8").encode(doc.codec, errors="xmlcharrefreplace")


def write_calibrated_urdf(
    robot: Robot,
    chain: dh.DHChain,
    params: np.ndarray,
    tcp: np.ndarray,
    out_path: Path,
    tcp_name: str = "tcp",
    force: bool = False,
    provenance: str | None = None,
) -> Path:
    """Write the URDF of DH parameters ``params`` (n, 5) and tool tip ``tcp`` [m, tool frame].

    Atomic; refuses to write onto the robot's source files, over an existing file unless
    ``force`` (and never over anything but a regular file), or with a ``tcp_name`` already used.
    """
    model, T_jointn_tool = calibrated_model(robot, chain, params)
    data = render_model_urdf(robot, model, T_jointn_tool, tcp, out_path, tcp_name, provenance)
    return write_atomically(out_path, data, inputs=robot.source_files or (robot.urdf_path,), force=force)


def with_joint_xyz(path: Path, joint: str, xyz: np.ndarray) -> bytes:
    """The bytes of URDF file ``path`` with only the ``xyz`` of ``joint``'s first ``<origin>``
    replaced by ``xyz`` (3,) [m] (byte-identical everywhere else: a new tool's tip in a
    calibrated URDF, ``urdfcal check --out``)."""
    doc = read_urdf(path)
    layout = _layout(doc.text, str(path))
    found = layout.joints.get(joint)
    if found is None or found.origin is None:
        raise RobotError(f"{path}: no joint '{joint}' with an <origin> (the TCP joint calibrate writes)")
    s, e = found.origin
    src = layout.source
    tag = _set_attributes(src[s:e].decode("utf-8"), {"xyz": " ".join(repr(float(v)) for v in xyz)})
    return (src[:s] + tag.encode("utf-8") + src[e:]).decode("utf-8").encode(doc.codec, errors="xmlcharrefreplace")
