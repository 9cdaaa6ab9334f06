"""Joint-state recordings in: ROS 1 ``.bag``, ROS 2 bags (sqlite3 or mcap, a folder or the file
itself) read with the pure-Python ``rosbags`` package, and timestamped joint-stream CSV files.

Both readers return a :class:`JointStream` in the chain's joint order. Extra joints in the
messages (grippers, other arms) are ignored; the name order may change from one message to the
next; a message that names none of the chain joints is skipped (another publisher on the topic);
a message that names only some of them is an error naming the missing ones.

Errors are :class:`~urdfcal.errors.DataError`, one line naming the file (and topic or line).
:func:`write_joint_states` writes bags (used by the tests and ``scripts/bag_benchmark.py``).
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError

JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")


@dataclass
class JointStream:
    """Joint values over time, chain order.

    Attributes:
        times: (T,) seconds since the first sample (increasing).
        values: (T, n) joint values [rad, or m].
        velocities: (T, n) from the messages, or None when they carry none.
        t0: absolute time of the first sample [s] (message header stamps, or the recording
            clock), so a hold at ``t`` is at ``t0 + t`` in the bag.
        source: the file read.
        messages: messages (or CSV rows) read on the topic, skipped ones included.
    """

    times: np.ndarray
    values: np.ndarray
    velocities: np.ndarray | None
    t0: float
    source: Path
    messages: int


def _missing_message(where: str, missing: list[str], names) -> str:
    from .live import missing_message

    return missing_message(where, missing, names)


def _bag_errors() -> tuple:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    # a file that is no bag at all: rosbags decodes the ROS 1 magic line as UTF-8 first
    # a file cut short inside a record: the mcap reader's ord() of an empty read (TypeError), or
    # a length field beyond the data (ValueError, IndexError)
    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError, sqlite3.Error, struct.error, EOFError, OSError,
            UnicodeDecodeError, TypeError, ValueError, IndexError)


def read_bag(path: Path, topic: str, joint_names: list[str]) -> JointStream:
    """sensor_msgs/JointState messages on ``topic`` of a ROS 1 or ROS 2 bag, in chain order.

    Time stamps are the message header stamps when every message has one, else the
    recording time. Raises DataError (one line) for a missing, empty, truncated or unreadable
    bag, a topic that is absent or of another type, or missing chain joints.
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag (give a ROS 1 .bag file, or a ROS 2 bag folder, .mcap or .db3 file)")
    import os
    import stat

    mode = os.stat(path).st_mode
    if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode)):  # a FIFO would block, a device never end
        raise DataError(f"{path}: is not a regular file nor a folder; give a bag file or a ROS 2 bag folder")
    if path.is_file() and path.stat().st_size == 0:
        raise DataError(f"{path}: empty file, not a bag")
    errors = _bag_errors()
    try:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                topics = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
                raise DataError(f"{path}: no topic {topic} in the bag (topics: {', '.join(topics) or 'none'})")
            wrong = [c.msgtype for c in conns if c.msgtype not in JOINT_STATE_TYPES]
            if wrong:
                raise DataError(f"{path}: topic {topic} carries {wrong[0]}, not sensor_msgs/JointState")
            return _collect(reader, conns, path, topic, joint_names)
    except DataError:
        raise
    except errors as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise DataError(f"{path}: unreadable bag, truncated or damaged? ({type(exc).__name__}: {first[:200]})") from None


def _collect(reader, conns, path: Path, topic: str, joint_names: list[str]) -> JointStream:
    n = len(joint_names)
    orders: dict[tuple, np.ndarray | None] = {}
    stamps, recorded, rows, vels = [], [], [], []
    has_velocity = True
    messages = 0
    where = f"{path}: topic {topic}"
    for conn, timestamp, raw in reader.messages(connections=conns):
        messages += 1
        msg = reader.deserialize(raw, conn.msgtype)
        names = tuple(msg.name)
        order = orders.get(names, False)
        if order is False:
            index = {name: i for i, name in enumerate(names)}
            present = [j for j in joint_names if j in index]
            if not present:
                order = None
            elif len(present) < n:
                missing = [j for j in joint_names if j not in index]
                raise DataError(_missing_message(f"{where} message {messages}", missing, names))
            else:
                order = np.array([index[j] for j in joint_names])
            orders[names] = order
        if order is None:
            continue
        position = np.asarray(msg.position, dtype=float)
        if len(position) != len(names):
            raise DataError(f"{where} message {messages}: {len(names)} names but {len(position)} positions")
        rows.append(position[order])
        velocity = np.asarray(msg.velocity, dtype=float)
        if has_velocity and len(velocity) == len(names):
            vels.append(velocity[order])
        else:
            has_velocity = False
        stamp = msg.header.stamp
        stamps.append(stamp.sec + stamp.nanosec * 1e-9)
        recorded.append(timestamp * 1e-9)
    expected = sum(c.msgcount for c in conns)
    if messages < expected:
        raise DataError(f"{where}: {messages} messages read, the bag's index lists {expected} (truncated?)")
    if not rows:
        if messages == 0:
            raise DataError(f"{where}: no messages (an empty recording)")
        missing = list(joint_names)
        raise DataError(_missing_message(f"{where}", missing, next(iter(orders))))
    stamp_array = np.array(stamps)
    clock = stamp_array if np.all(stamp_array > 0) else np.array(recorded)
    return joint_stream(clock, np.array(rows), np.array(vels) if has_velocity else None, path, messages, where)


def joint_stream(clock: np.ndarray, values: np.ndarray, velocities, path: Path, messages: int, where: str) -> JointStream:
    """Refuse time stamps that jump backwards (as the stream CSV does), drop exact duplicate
    stamps (a message logged twice), and check values."""
    back = np.flatnonzero(np.diff(clock) < 0)
    if len(back):
        k = int(back[0]) + 1
        raise DataError(f"{where}: sample {k + 1}: time {float(clock[k]):.9f} s is before the previous sample's "
                        f"{float(clock[k - 1]):.9f} s ({len(back)} backward jump(s)); time stamps must not decrease "
                        "(two publishers on the topic, or a clock reset?)")
    order = np.argsort(clock, kind="stable")
    clock, values = clock[order], values[order]
    if velocities is not None:
        velocities = velocities[order]
    keep = np.concatenate([[True], np.diff(clock) > 0])
    clock, values = clock[keep], values[keep]
    if velocities is not None:
        velocities = velocities[keep]
        if not np.all(np.isfinite(velocities)):
            velocities = None
    bad = ~np.all(np.isfinite(values), axis=1)
    if bad.any():
        raise DataError(f"{where}: {int(bad.sum())} sample(s) with a non-finite joint value (first at "
                        f"{clock[bad][0]:.3f} s)")
    t0 = float(clock[0])
    return JointStream(clock - t0, values, velocities, t0, path, messages)


def read_stream_csv(path: Path, joint_names: list[str]) -> JointStream:
    """A joint stream CSV: header ``time,<joint names>`` (extra columns ignored, any order),
    time in seconds, ``#`` lines are comments; read by the parser ``record --source stdin``
    uses (:func:`urdfcal.session.live.stream_messages`), JSON lines included, and its stamps
    checked to be seconds (:class:`~urdfcal.session.live.UnitCheck`). Errors name the file and line."""
    from .data import read_text
    from .live import ChainReader, UnitCheck, stream_messages

    path = Path(path)
    lines = read_text(path, "stream").splitlines(keepends=True)
    if not any(line.strip() and not line.lstrip().startswith("#") for line in lines):
        raise DataError(f"{path}: empty file (expected a header 'time,<joint names>')")
    reader = ChainReader(list(joint_names), str(path))
    units = UnitCheck(list(joint_names), source=str(path))
    times, rows, wheres = [], [], []
    for msg in stream_messages(lines, str(path), list(joint_names), line_ends=False, where_of=lambda k: f"{path}:{k}"):
        sample = reader.convert(msg)
        if sample is None:
            continue
        times.append(sample[0])
        rows.append(sample[1])
        wheres.append(msg.where)
    if not rows and reader.messages == 0:
        raise DataError(f"{path}: header only, no samples")
    reader.fail_if_unused()
    t = np.array(times)
    units.values(np.array(rows), wheres)
    units.times(t, wheres[0])
    return JointStream(t - t[0], np.array(rows), None, float(t[0]), path, len(rows))


# --- writing (tests, benchmark) ---------------------------------------------------------------

BAG_KINDS = ("mcap", "sqlite3", "ros1")


def write_joint_states(path: Path, kind: str, topic: str, times_ns: np.ndarray, names: list[str],
                       positions: np.ndarray, velocities: np.ndarray | None = None,
                       orders: np.ndarray | None = None, header_ns: np.ndarray | None = None) -> None:
    """Write sensor_msgs/JointState messages to a new bag.

    Args:
        path: a new folder for ``kind`` 'mcap' / 'sqlite3' (ROS 2), a new ``.bag`` file for 'ros1'.
        times_ns: (T,) integer time stamps [ns] (header stamp and recording time).
        names: joint names of every message; positions, velocities: (T, len(names)).
        orders: (T, len(names)) column order of each message (a permutation), or None.
        header_ns: (T,) header stamps [ns] when they differ from the recording time (a
            publisher's clock jumping), or None.
    """
    from rosbags.typesys import Stores, get_typestore

    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    prefix = "sensor_msgs/msg/"
    JointState = store.types[prefix + "JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    empty = np.zeros(0)
    writer: Any
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(Path(path))
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[kind]
        writer = Writer2(Path(path), version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        conn = writer.add_connection(topic, JointState.__msgtype__, typestore=store)
        header_kw = {"seq": 0} if ros1 else {}
        stamps = np.asarray(times_ns if header_ns is None else header_ns, dtype=np.int64).tolist()
        for k, ns in enumerate(np.asarray(times_ns, dtype=np.int64).tolist()):
            hs = stamps[k]
            header = Header(stamp=Time(sec=hs // 1_000_000_000, nanosec=hs % 1_000_000_000), frame_id="", **header_kw)
            o = orders[k] if orders is not None else slice(None)
            msg = JointState(header=header, name=[str(x) for x in np.asarray(names)[o]], position=positions[k][o],
                             velocity=velocities[k][o] if velocities is not None else empty, effort=empty)
            writer.write(conn, ns, serialize(msg, JointState.__msgtype__))
