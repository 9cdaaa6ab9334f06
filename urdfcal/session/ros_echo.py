"""Joint-state text files as ROS's command-line tools write them, read as they come.

Three layouts, each matched to the chain's joints **by name** (never by column position):

- **ROS 1** ``rostopic echo -p /joint_states > js.csv``: a header line
  ``%time,field.header.seq,field.header.stamp,field.header.frame_id,field.name0,…,field.nameN-1,
  field.position0,…,field.velocity0,…,field.effort0,…`` (an empty array has no columns), then one
  row per message: times in integer nanoseconds, the joint names in the ``field.nameK`` cells.
  The time of a row is its header stamp, or ``%time`` (the receive time) when the stamp is 0.
- **ROS 2** ``ros2 topic echo --csv /joint_states > js.csv``: no header; each row is
  ``rosidl_runtime_py.message_to_csv`` of a JointState, its fields flattened in order:
  ``sec,nanosec,frame_id,name…,position…,velocity…,effort…``, an empty array leaving one empty
  cell (``--include-message-info`` puts its numbers in front). The names are found in the row:
  the first run of cells that are not numbers is frame_id and the N names (frame_id may also be
  a number, or empty), followed by N positions and N or no velocities and efforts.
- **Per-joint columns**: a header ``time`` + for each joint ``<joint>`` or ``<joint>_position``,
  and optionally ``<joint>_velocity``, ``<joint>_effort`` (as many loggers and ``ros2 bag``
  converters write them); times in seconds.

A row naming none of the chain joints is skipped (another publisher on the topic); a row naming
only some, or one twice, is an error naming the line and the joint. :func:`read_echo` returns
``None`` for any other file, which the plain stream reader (``time,<joint names>``) then reads.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError

if TYPE_CHECKING:
    from .bags import JointStream

ROS1_HEADER = re.compile(r"^%time,field\.")
ROS1_ARRAY = re.compile(r"^field\.(name|position|velocity|effort)(\d+)$")
POSITION_SUFFIX, VELOCITY_SUFFIX, EFFORT_SUFFIX = "_position", "_velocity", "_effort"


def _lines(text: str) -> list[tuple[int, str]]:
    return [(k, line.strip()) for k, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def layout(text: str, joint_names: list[str]) -> str | None:
    """``"ros1"``, ``"ros2"``, ``"columns"`` (per-joint position/velocity/effort columns) or None."""
    first = next((line.strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")), None)
    if first is None:
        return None
    if ROS1_HEADER.match(first):
        return "ros1"
    cells = [c.strip() for c in first.split(",")]
    if re.fullmatch(r"\d+", cells[0]) and any(not _is_number(c) and c for c in cells[1:]):
        return "ros2"
    if "time" in cells and any(f"{j}{s}" in cells for j in joint_names
                               for s in (POSITION_SUFFIX, VELOCITY_SUFFIX, EFFORT_SUFFIX)):
        return "columns"
    return None


def describe(kind: str) -> str:
    return {"ros1": "a ROS 1 'rostopic echo -p' file", "ros2": "a ROS 2 'ros2 topic echo --csv' file",
            "columns": "a joint-state CSV with per-joint position/velocity/effort columns"}[kind]


def read_echo(path: Path, joint_names: list[str]) -> "JointStream | None":
    """The joint stream of an echo file (chain order), or None when ``path`` is none of the layouts."""
    from .data import read_text

    path = Path(path)
    text = read_text(path, "stream")
    kind = layout(text, joint_names)
    if kind is None:
        return None
    reader = {"ros1": _read_ros1, "ros2": _read_ros2, "columns": _read_columns}[kind]
    return reader(path, _lines(text), joint_names)


def _pick(path: Path, lineno: int, names: list[str], joint_names: list[str]) -> list[int] | None:
    """Index of each chain joint among a row's names; None when the row names none of them."""
    from .live import missing_message

    where = f"{path}:{lineno}"
    for j in joint_names:
        if names.count(j) > 1:
            raise DataError(f"{where}: joint '{j}' is named {names.count(j)} times in this message; a joint state "
                            "names each joint once (two publishers merged into one message?)")
    if not any(j in names for j in joint_names):
        return None
    missing = [j for j in joint_names if j not in names]
    if missing:
        raise DataError(missing_message(where, missing, names))
    return [names.index(j) for j in joint_names]


def _floats(path: Path, lineno: int, cells: list[str], what: str) -> np.ndarray:
    try:
        return np.array([float(c) for c in cells])
    except ValueError:
        bad = next(c for c in cells if not _is_number(c))
        raise DataError(f"{path}:{lineno}: {what}: '{bad[:80]}' is not a number") from None


def _finish(path, stamps_ns: list[int] | None, seconds: list[float] | None, values, velocities, messages: int) -> "JointStream":
    """A JointStream of the rows read (integer-nanosecond stamps kept exact before converting)."""
    from .bags import joint_stream

    if not values:
        raise DataError(f"{path}: no message names the chain joints")
    if stamps_ns is not None:
        base = stamps_ns[0]
        clock = np.array([(s - base) * 1e-9 for s in stamps_ns])
        offset = base * 1e-9
    else:
        clock, offset = np.asarray(seconds, dtype=float), 0.0
    vel = np.array(velocities) if velocities and all(v is not None for v in velocities) else None
    stream = joint_stream(clock, np.array(values), vel, path, messages, str(path))
    return replace(stream, t0=stream.t0 + offset)


def _read_ros1(path: Path, lines: list[tuple[int, str]], joint_names: list[str]) -> "JointStream":
    head_line, head = lines[0]
    header = [h.strip() for h in head.split(",")]
    columns: dict[str, list[int]] = {"name": [], "position": [], "velocity": [], "effort": []}
    for i, h in enumerate(header):
        m = ROS1_ARRAY.match(h)
        if m:
            columns[m.group(1)].append(i)
    n = len(columns["name"])
    if n == 0 or len(columns["position"]) != n:
        raise DataError(f"{path}:{head_line}: a 'rostopic echo -p' header without field.name0... and as many "
                        "field.position0... columns: is it a sensor_msgs/JointState topic?")
    stamp_col = header.index("field.header.stamp") if "field.header.stamp" in header else None
    has_vel = len(columns["velocity"]) == n
    stamps, values, velocities, messages = [], [], [], 0
    for lineno, line in lines[1:]:
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            raise DataError(f"{path}:{lineno}: {len(cells)} fields, header has {len(header)} (a message with another "
                            "number of joints: record one publisher's topic)")
        messages += 1
        order = _pick(path, lineno, [cells[i] for i in columns["name"]], joint_names)
        if order is None:
            continue
        try:
            stamp = int(cells[stamp_col]) if stamp_col is not None else 0
            stamps.append(stamp if stamp > 0 else int(cells[0]))
        except ValueError:
            raise DataError(f"{path}:{lineno}: time '{cells[0][:40]}' is not integer nanoseconds") from None
        pos = _floats(path, lineno, [cells[columns["position"][k]] for k in order], "position")
        values.append(pos)
        velocities.append(_floats(path, lineno, [cells[columns["velocity"][k]] for k in order], "velocity")
                          if has_vel else None)
    return _finish(path, stamps, None, values, velocities, messages)


def _split_ros2(path: Path, lineno: int, cells: list[str]) -> tuple[int, list[str], list[str], list[str] | None]:
    """(stamp [ns], names, positions, velocities or None) of one message_to_csv row."""
    start = next((i for i, c in enumerate(cells) if i >= 2 and (not c or not _is_number(c))), None)
    if start is None:
        raise DataError(f"{path}:{lineno}: no joint names in this row (expected ros2 topic echo --csv of a "
                        "sensor_msgs/msg/JointState topic)")
    end = start
    while end < len(cells) and (not cells[end] or not _is_number(cells[end])):
        end += 1
    # cells[start:end] is frame_id and the names (frame_id not a number), or the names alone
    # (frame_id a number, then the cell before the run); the tail decides which
    for frame_first, n in ((True, end - start - 1), (False, end - start)):
        tail = len(cells) - end
        if n <= 0 or tail not in (3 * n, 2 * n + 1, n + 2):  # positions, velocities (N or one empty), efforts
            continue
        names = cells[end - n:end]
        sec_at = (start if frame_first else start - 1) - 2
        if sec_at < 0:
            continue
        try:
            stamp = int(cells[sec_at]) * 1_000_000_000 + int(cells[sec_at + 1])
        except ValueError:
            continue
        positions = cells[end:end + n]
        rest = cells[end + n:]
        velocities = rest[:n] if len(rest) >= n and rest[0] != "" else None  # an empty array: one empty cell
        return stamp, names, positions, velocities
    raise DataError(f"{path}:{lineno}: {len(cells)} cells do not read as a JointState (stamp, frame_id, N names, N "
                    "positions, N or no velocities and efforts)")


def _read_ros2(path: Path, lines: list[tuple[int, str]], joint_names: list[str]) -> "JointStream":
    stamps, values, velocities, messages = [], [], [], 0
    for lineno, line in lines:
        cells = [c.strip() for c in line.split(",")]
        messages += 1
        stamp, names, positions, vel = _split_ros2(path, lineno, cells)
        order = _pick(path, lineno, names, joint_names)
        if order is None:
            continue
        stamps.append(stamp)
        values.append(_floats(path, lineno, [positions[k] for k in order], "position"))
        velocities.append(None if vel is None else _floats(path, lineno, [vel[k] for k in order], "velocity"))
    return _finish(path, stamps, None, values, velocities, messages)


def _read_columns(path: Path, lines: list[tuple[int, str]], joint_names: list[str]) -> "JointStream":
    head_line, head = lines[0]
    header = [h.strip() for h in head.split(",")]
    where = f"{path}:{head_line}"
    pos_cols, vel_cols = [], []
    for j in joint_names:
        given = [c for c in (j, j + POSITION_SUFFIX) if c in header]
        for c in given + [j + VELOCITY_SUFFIX]:
            if header.count(c) > 1:
                raise DataError(f"{where}: column '{c}' appears {header.count(c)} times; name each column once")
        if len(given) == 2:
            raise DataError(f"{where}: joint '{j}' has two position columns ('{j}' and '{j}{POSITION_SUFFIX}'); keep one")
        if not given:
            from .live import missing_message

            raise DataError(missing_message(where, [j], header))
        pos_cols.append(header.index(given[0]))
        vel_cols.append(header.index(j + VELOCITY_SUFFIX) if j + VELOCITY_SUFFIX in header else None)
    if header.count("time") > 1:
        raise DataError(f"{where}: column 'time' appears {header.count('time')} times")
    t_col = header.index("time")
    seconds, values, velocities = [], [], []
    has_vel = all(c is not None for c in vel_cols)
    for lineno, line in lines[1:]:
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            raise DataError(f"{path}:{lineno}: {len(cells)} fields, header has {len(header)}")
        seconds.append(float(_floats(path, lineno, [cells[t_col]], "column 'time'")[0]))
        values.append(_floats(path, lineno, [cells[c] for c in pos_cols], "position"))
        velocities.append(_floats(path, lineno, [cells[c] for c in vel_cols if c is not None], "velocity")
                          if has_vel else None)
    return _finish(path, None, seconds, values, velocities, len(lines) - 1)


def session_pointer(path: Path, joint_names: list[str]) -> str | None:
    """For ``calibrate --data``: one line saying that the file is a joint-state recording and
    what reads it, or None when it is none of the layouts (or unreadable: the pivot CSV reader
    then says why). Reads the first lines only."""
    head: list[str] = []
    if not Path(path).is_file():  # a FIFO or device would block; the pivot CSV reader refuses it
        return None
    try:
        with open(path, encoding="utf-8-sig") as f:
            for line in f:
                head.append(line)
                if line.strip() and not line.lstrip().startswith("#"):
                    break
    except (OSError, UnicodeDecodeError):
        return None
    kind = layout("".join(head), joint_names)
    if kind is None:
        return None
    return (f"{path}: this is {describe(kind)} (a recording of joint states, not a pivot CSV); turn it into one with "
            f"'urdfcal import-stream ROBOT {path} --out session.csv', then calibrate that")


# --- the same layouts line by line, for a live stream (record --source stdin) -----------------------
#
# Each is a stream layout of :mod:`urdfcal.session.live` (``layout(first_line, where, wanted) ->
# LineParser | None``): ``record`` passes them to its text source before the plain ones, so what
# ``import-stream`` reads from a file ``record`` reads from a pipe (``rostopic echo -p
# /joint_states | urdfcal record ROBOT --source stdin …``). A message gives its joints by name; the
# chain reader matches them, skips a message of another publisher and refuses a joint named twice.


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.split(",")]


def _numbers(where: str, cells: list[str], what: str) -> np.ndarray:
    try:
        return np.array([float(c) for c in cells])
    except ValueError:
        bad = next(c for c in cells if not _is_number(c))
        raise DataError(f"{where}: {what}: '{bad[:80]}' is not a number") from None


def ros1_lines(first: str, where: str, wanted: list[str] | None):
    """``rostopic echo -p`` output (header ``%time,field.…``), line by line; times [s] from the
    integer-nanosecond header stamp (``%time`` when it is 0)."""
    from .live import JointMessage, LineParser

    if not ROS1_HEADER.match(first):
        return None
    header = _cells(first)
    columns: dict[str, list[int]] = {"name": [], "position": []}
    for i, h in enumerate(header):
        m = ROS1_ARRAY.match(h)
        if m and m.group(1) in columns:
            columns[m.group(1)].append(i)
    if not columns["name"] or len(columns["position"]) != len(columns["name"]):
        raise DataError(f"{where}: a 'rostopic echo -p' header without field.name0... and as many field.position0... "
                        "columns: is it a sensor_msgs/JointState topic?")
    stamp_col = header.index("field.header.stamp") if "field.header.stamp" in header else None

    def parse(line: str, where: str):
        cells = _cells(line)
        if len(cells) != len(header):
            raise DataError(f"{where}: {len(cells)} fields, header has {len(header)} (a message with another number "
                            "of joints: record one publisher's topic)")
        try:
            stamp = int(cells[stamp_col]) if stamp_col is not None else 0
            ns = stamp if stamp > 0 else int(cells[0])
        except ValueError:
            raise DataError(f"{where}: time '{cells[0][:40]}' is not integer nanoseconds") from None
        names = tuple(cells[i] for i in columns["name"])
        return JointMessage(names, _numbers(where, [cells[i] for i in columns["position"]], "position"), ns * 1e-9, where)

    return LineParser(True, parse)


def ros2_lines(first: str, where: str, wanted: list[str] | None):
    """``ros2 topic echo --csv`` output (no header; names inside each row), line by line."""
    from .live import JointMessage, LineParser

    cells = _cells(first)
    if not (re.fullmatch(r"\d+", cells[0]) and any(c and not _is_number(c) for c in cells[1:])):
        return None

    def parse(line: str, where: str):
        path, _, lineno = where.rpartition(":")
        stamp, names, positions, _ = _split_ros2(Path(path or where), int(lineno) if lineno.isdigit() else 0, _cells(line))
        return JointMessage(tuple(names), _numbers(where, positions, "position"), stamp * 1e-9, where)

    return LineParser(False, parse)


def columns_lines(first: str, where: str, wanted: list[str] | None):
    """A header ``time`` + per joint ``<joint>`` or ``<joint>_position`` (velocity and effort columns
    ignored), line by line; None unless some wanted joint is given as ``<joint>_position``."""
    from .live import JointMessage, LineParser

    header = _cells(first)
    if wanted is None or "time" not in header or not any(j + POSITION_SUFFIX in header for j in wanted):
        return None
    cols = []
    for j in wanted:
        given = [c for c in (j, j + POSITION_SUFFIX) if c in header]
        if len(given) != 1 or header.count(given[0]) > 1:
            from .live import missing_message

            if not given:
                raise DataError(missing_message(where, [j], header))
            raise DataError(f"{where}: joint '{j}' has {'two position columns' if len(given) == 2 else 'a column named twice'}"
                            "; keep one")
        cols.append(header.index(given[0]))
    t_col = header.index("time")
    names = tuple(wanted)

    def parse(line: str, where: str):
        cells = _cells(line)
        if len(cells) != len(header):
            raise DataError(f"{where}: {len(cells)} fields, header has {len(header)}")
        t = float(_numbers(where, [cells[t_col]], "column 'time'")[0])
        return JointMessage(names, _numbers(where, [cells[c] for c in cols], "position"), t, where)

    return LineParser(True, parse)


LINE_LAYOUTS = (ros1_lines, ros2_lines, columns_lines)
"""The echo layouts as stream layouts, tried before :data:`urdfcal.session.live.LAYOUTS`."""
