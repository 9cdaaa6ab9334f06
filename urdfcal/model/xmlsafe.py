"""Safe reading of URDF (XML) text before any third-party parser sees it.

The bytes are decoded first, by their byte-order mark, the UTF-16/32 null-byte pattern or the
XML declaration's ``encoding`` (UTF-8 when none), so every check below sees characters, not a
particular encoding's bytes. DTDs are refused outright, both by a search of the decoded text
and by an expat parse whose DOCTYPE and ENTITY handlers refuse: a URDF never needs one, and a
DTD is how entity expansion ("billion laughs") and external entities get in.
"""

from __future__ import annotations

import codecs
import re
import xml.etree.ElementTree as ET
import xml.parsers.expat
from pathlib import Path

from ..errors import RobotError

_DTD = re.compile(r"<!DOCTYPE|<!ENTITY", re.IGNORECASE)
_DECLARED = re.compile(rb"""^<\?xml[^>]*?\sencoding\s*=\s*["']([A-Za-z][A-Za-z0-9._-]*)["']""")
_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32-le"),
    (codecs.BOM_UTF32_BE, "utf-32-be"),
    (codecs.BOM_UTF8, "utf-8"),
    (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


class XmlText:
    """A decoded XML file: ``text.encode(codec)`` gives back the original bytes exactly
    (a byte-order mark stays in ``text`` as U+FEFF)."""

    __slots__ = ("text", "codec")

    def __init__(self, text: str, codec: str) -> None:
        self.text = text
        self.codec = codec


def detect_codec(data: bytes, where: str = "XML") -> str:
    """Python codec of XML bytes: BOM, then the UTF-16/32 null pattern, then the declaration."""
    for bom, codec in _BOMS:
        if data.startswith(bom):
            return codec
    head = data[:4]
    if len(head) == 4:
        if head[1:] == b"\0\0\0" and head[0]:
            return "utf-32-le"
        if head[:3] == b"\0\0\0" and head[3]:
            return "utf-32-be"
        if head[0] and not head[1]:
            return "utf-16-le"
        if not head[0] and head[1]:
            return "utf-16-be"
    m = _DECLARED.match(data)
    if not m:
        return "utf-8"
    name = m.group(1).decode("ascii")
    try:
        codec = codecs.lookup(name).name
    except LookupError:
        raise RobotError(f"{where}: unknown encoding '{name}' in the XML declaration") from None
    if codec.startswith(("utf-16", "utf-32")):
        raise RobotError(f"{where}: the XML declaration says {name} but the bytes are not {name} (no byte-order mark or null bytes)")
    if codec == "utf-8-sig":
        codec = "utf-8"
    return codec


def decode_xml(data: bytes, where: str = "XML") -> XmlText:
    """Decode XML bytes (see :func:`detect_codec`), refusing bytes invalid in that encoding."""
    codec = detect_codec(data, where)
    try:
        return XmlText(data.decode(codec), codec)
    except UnicodeDecodeError as exc:
        raise RobotError(f"{where}: byte {exc.start} is not valid {codec} text (fix the file or its XML declaration)") from None


def _refuse_dtd(*_args) -> None:
    raise _DtdFound


class _DtdFound(Exception):
    pass


def check_no_dtd(text: str, where: str = "XML") -> None:
    """Refuse decoded XML text that has a DOCTYPE or ENTITY declaration (any encoding)."""
    message = f"{where}: URDF contains a DTD or entity declaration; refused (unsafe XML)"
    if _DTD.search(text):
        raise RobotError(message)
    parser = xml.parsers.expat.ParserCreate()
    parser.StartDoctypeDeclHandler = _refuse_dtd
    parser.EntityDeclHandler = _refuse_dtd
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    try:
        parser.Parse(text, True)
    except _DtdFound:
        raise RobotError(message) from None
    except xml.parsers.expat.ExpatError as exc:
        raise RobotError(f"{where}: malformed XML ({exc})") from None


def read_urdf(path: Path) -> XmlText:
    """The decoded text of a URDF file after checking it is readable, DTD-free, well-formed XML."""
    from ..files import read_input

    path = Path(path)
    data = read_input(path, "URDF", RobotError)  # a regular file (a FIFO or device would block or never end)
    doc = decode_xml(data, str(path))
    check_no_dtd(doc.text, str(path))
    return doc


_DECLARED_TEXT = re.compile(r"""^(<\?xml[^>]*?\sencoding\s*=\s*)(["'])[^"']*\2""")


def read_urdf_utf8(path: Path) -> bytes:
    """A checked URDF file as UTF-8 bytes (whatever its encoding): BOM dropped and the XML
    declaration's encoding, if any, set to UTF-8, for parsers that read bytes."""
    text = read_urdf(path).text.removeprefix("\ufeff")
    return _DECLARED_TEXT.sub(r"\1\2UTF-8\2", text, count=1).encode("utf-8")


def read_urdf_text(path: Path) -> bytes:
    """Return the bytes of a URDF file after checking it is readable, DTD-free XML."""
    doc = read_urdf(path)
    return doc.text.encode(doc.codec)


def parse_robot_xml(text: str | bytes, where: str, what: str = "", keep_pis: bool = True) -> ET.Element:
    """The ``<robot>`` element of checked URDF text (comments kept, and processing instructions
    unless ``keep_pis`` is False); ``what`` names the text in errors (e.g. "xacro output")."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True, insert_pis=keep_pis))
    label = f"{what} " if what else ""
    try:
        parser.feed(text)
        root = parser.close()
    except ET.ParseError as exc:
        raise RobotError(f"{where}: {label}malformed XML ({exc})") from None
    except RecursionError:
        raise RobotError(f"{where}: {label}elements nested too deep for a URDF") from None
    if isinstance(root.tag, str) and root.tag.startswith("{"):  # a default xmlns (Pinocchio ignores it)
        for element in root.iter():
            if isinstance(element.tag, str) and element.tag.startswith("{"):
                element.tag = element.tag.split("}", 1)[1]
    if root.tag != "robot":
        raise RobotError(f"{where}: {label}root element is <{root.tag}>, expected <robot>")
    return root


def parse_urdf_tree(path: Path) -> ET.ElementTree:
    """Parse a URDF into an ElementTree that keeps comments, refusing DTDs and bad XML."""
    return ET.ElementTree(parse_robot_xml(read_urdf(path).text, str(path)))


_PI = re.compile(r"<\?(?!xml[\s?])[A-Za-z_][^?]*(?:\?(?!>)[^?]*)*\?>")


def without_processing_instructions(text: str) -> str:
    """``text`` with every processing instruction (``<?xml-stylesheet …?>``, ``<?foo?>``) removed,
    the XML declaration kept; for parsers (urdfdom's tinyxml2) that refuse them after the first
    node. Comments and CDATA are not looked into (a URDF carries no data in them)."""
    return _PI.sub("", text)
