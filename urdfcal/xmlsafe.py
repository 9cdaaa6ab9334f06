"""Safe reading of URDF (XML) text before any third-party parser sees it.

DTDs are refused outright: a URDF never needs one, and a DTD is how entity expansion
("billion laughs") and external entities get in.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from .errors import RobotError

_DTD = re.compile(rb"<!DOCTYPE|<!ENTITY", re.IGNORECASE)


def read_urdf_text(path: Path) -> bytes:
    """Return the bytes of a URDF file after checking it is readable, DTD-free XML."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RobotError(f"{path}: no such URDF file") from None
    except OSError as exc:
        raise RobotError(f"{path}: cannot read URDF ({exc.strerror})") from None
    if _DTD.search(data):
        raise RobotError(f"{path}: URDF contains a DTD or entity declaration; refused (unsafe XML)")
    return data


def parse_urdf_tree(path: Path) -> ET.ElementTree:
    """Parse a URDF into an ElementTree that keeps comments, refusing DTDs and bad XML."""
    data = read_urdf_text(path)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True, insert_pis=True))
    try:
        parser.feed(data)
        root = parser.close()
    except ET.ParseError as exc:
        raise RobotError(f"{path}: malformed XML ({exc})") from None
    if root.tag != "robot":
        raise RobotError(f"{path}: root element is <{root.tag}>, expected <robot>")
    return ET.ElementTree(root)
