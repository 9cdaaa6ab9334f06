"""Live joint states for ``urdfcal record``: one interface, one small adapter per source, and the
crash-safe file the captured rows go to.

Every source yields :class:`JointMessage` (names, positions, time): the joint names it reports,
their values [rad, or m], and a time stamp [s]. :class:`ChainReader` turns messages into the
chain's joint order, as the bag reader does (:mod:`urdfcal.session.bags`): extra joints are
ignored, a message naming none of the chain joints is skipped (another publisher), one naming
only some of them is an error; time stamps must increase and values be finite.

Adapters (the simulated arm, ``sim``, is a design-layer source: :mod:`urdfcal.design.rehearsal`):

- :class:`TextSource` (``--source stdin``): JSON lines ``{"name": [...], "position": [...],
  "stamp": t}`` (``stamp`` in s, or ``{"sec": s, "nanosec": ns}``), or CSV with the header
  ``time,<joint names>``; the first non-blank, non-``#`` line decides which.
- :class:`FrankaSource` (``--source franka:HOST``): reads the state of a Franka arm through
  ``franky-control`` (the ``franka`` extra), read-only: it never commands motion.

:class:`RowLog` appends lines to the output file with one ``write`` each and an ``fsync``, so a
kill leaves every captured row and never a half line.

Errors are :class:`~urdfcal.errors.DataError`, one line naming the source and its line.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, TextIO

import numpy as np

from ..errors import DataError

SKIPPED_LIMIT = 2000
"""Messages naming none of the chain joints after which, with none yet naming them, the stream
is refused (instead of waiting forever on the wrong topic)."""


@dataclass(frozen=True)
class JointMessage:
    """One joint-state message: ``names`` (k,), ``positions`` (k,) [rad, or m], ``time`` [s];
    ``where`` names it in messages (e.g. ``stdin line 12``)."""

    names: tuple[str, ...]
    positions: np.ndarray
    time: float
    where: str
    header: str = ""
    """Where the names were given once for every message (a CSV header line), or ''."""


def _missing_message(where: str, missing: list[str], names) -> str:
    """The one line for a stream whose messages lack chain joints (what they name instead)."""
    have = ", ".join(list(names)[:12]) or "none"
    return (f"{where}: chain joint(s) {', '.join(missing)} not in the joint states (they name: {have}); "
            "send the arm's joint states, or pick the chain's --base-frame / --tool-frame")


class ChainReader:
    """Messages → (time [s], chain-order values (n,)) with the checks of the module docstring."""

    def __init__(self, joint_names: list[str], source: str):
        self.joint_names, self.source = list(joint_names), source
        self._orders: dict[tuple[str, ...], np.ndarray | None] = {}
        self.messages = 0
        self.used = 0
        self._last: float | None = None
        self.first = 0.0  # time stamp of the first chain sample [s]
        self._seen_names: tuple[str, ...] = ()

    def convert(self, msg: JointMessage) -> tuple[float, np.ndarray] | None:
        """The chain sample of ``msg``, or None for a message naming no chain joint."""
        self.messages += 1
        order = self._orders.get(msg.names, False)
        if order is False:
            index = {name: i for i, name in enumerate(msg.names)}
            present = [j for j in self.joint_names if j in index]
            if not present and msg.header:  # every message will name the same joints: say so now
                raise DataError(_missing_message(msg.header, list(self.joint_names), msg.names))
            if not present:
                order = None
            elif len(present) < len(self.joint_names):
                missing = [j for j in self.joint_names if j not in index]
                raise DataError(_missing_message(msg.where, missing, msg.names))
            else:
                order = np.array([index[j] for j in self.joint_names])
            self._orders[msg.names] = order
        if order is None:
            self._seen_names = msg.names
            if self.used == 0 and self.messages >= SKIPPED_LIMIT:
                self.fail_if_unused()
            return None
        if len(msg.positions) != len(msg.names):
            raise DataError(f"{msg.where}: {len(msg.names)} names but {len(msg.positions)} positions")
        values = np.asarray(msg.positions, dtype=float)[order]
        if not np.all(np.isfinite(values)):
            bad = self.joint_names[int(np.flatnonzero(~np.isfinite(values))[0])]
            raise DataError(f"{msg.where}: joint {bad} is not finite ({values[self.joint_names.index(bad)]!r})")
        if not math.isfinite(msg.time):
            raise DataError(f"{msg.where}: time {msg.time!r} is not finite")
        if self._last is not None and msg.time <= self._last:
            raise DataError(f"{msg.where}: time {msg.time!r} does not increase (previous {self._last!r})")
        if self._last is None:
            self.first = msg.time
        self._last = msg.time
        self.used += 1
        return msg.time, values

    def fail_if_unused(self) -> None:
        """At the end of a stream (or after many messages): refuse a stream that never named the chain."""
        if self.used == 0:
            if self.messages == 0:
                raise DataError(f"{self.source}: no joint states arrived (an empty stream)")
            raise DataError(_missing_message(f"{self.source}: {self.messages} message(s) and none names the chain",
                                             list(self.joint_names), self._seen_names))


def _stamp(value, where: str) -> float:
    if isinstance(value, dict):
        try:
            nanosec = value["nanosec"] if "nanosec" in value else value.get("nsec", 0)
            return float(value["sec"]) + 1e-9 * float(nanosec)
        except (KeyError, TypeError, ValueError):
            raise DataError(f"{where}: 'stamp' {json.dumps(value)[:80]} is not seconds nor {{sec, nanosec}}") from None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise DataError(f"{where}: 'stamp' {str(value)[:80]!r} is not a number of seconds") from None


class TextSource:
    """JSON lines or ``time,<joint names>`` CSV from a text stream (see the module docstring)."""

    def __init__(self, stream: TextIO, name: str = "stdin"):
        self.stream, self.name = stream, name

    def messages(self) -> Iterator[JointMessage]:
        header: list[str] | None = None
        header_where = ""
        kind = None
        lineno = 0
        for raw in self.stream:
            lineno += 1
            where = f"{self.name} line {lineno}"
            complete = raw.endswith("\n")
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            if kind is None:
                kind = "json" if line.startswith("{") else "csv"
                if kind == "csv":
                    header = [h.strip() for h in line.split(",")]
                    if "time" not in header:
                        raise DataError(f"{where}: neither a JSON message nor a CSV header 'time,<joint names>' "
                                        f"(got '{line[:80]}')")
                    if len(set(header)) != len(header):
                        raise DataError(f"{where}: duplicate column '{next(h for h in header if header.count(h) > 1)}'")
                    header_where = where
                    continue
            try:
                msg = self._json(line, where) if kind == "json" else self._csv(line, header or [], where, header_where)
            except DataError:
                if not complete:  # the last line, cut off: the source went away mid-message
                    raise DataError(f"{where}: the stream ended in the middle of a line (the source dropped?)") from None
                raise
            yield msg

    @staticmethod
    def _json(line: str, where: str) -> JointMessage:
        try:
            doc = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataError(f"{where}: not a JSON message ({exc.msg} at column {exc.colno})") from None
        if not isinstance(doc, dict) or "name" not in doc or "position" not in doc:
            raise DataError(f"{where}: a message needs 'name', 'position' and 'stamp' (got {line[:80]})")
        if "stamp" not in doc:
            raise DataError(f"{where}: no 'stamp' (time [s]) in the message")
        names, positions = doc["name"], doc["position"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(f"{where}: 'name' must be a list of joint names")
        try:
            values = np.array([float("nan") if v is None else float(v) for v in positions], dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"{where}: 'position' must be a list of numbers") from None
        return JointMessage(tuple(names), values, _stamp(doc["stamp"], where), where)

    @staticmethod
    def _csv(line: str, header: list[str], where: str, header_where: str) -> JointMessage:
        fields = [f.strip() for f in line.split(",")]
        if len(fields) != len(header):
            raise DataError(f"{where}: {len(fields)} fields, header has {len(header)}")
        values = []
        for name, text in zip(header, fields):
            try:
                values.append(float(text))
            except ValueError:
                raise DataError(f"{where}: column '{name}': '{text[:80]}' is not a number") from None
        k = header.index("time")
        names = tuple(h for i, h in enumerate(header) if i != k)
        return JointMessage(names, np.array([v for i, v in enumerate(values) if i != k]), values[k], where, header_where)


FRANKA_EXTRA = "pip install 'urdfcal[franka]'"


class FrankaSource:
    """The joint positions of a Franka arm (FR3 / Panda) through franky-control, polled at
    ``rate_hz``; time stamps from the host's monotonic clock [s]. Read-only: no motion is ever
    commanded. ``joint_names``: the chain's 7 joints, in the arm's order (joint1 … joint7)."""

    def __init__(self, host: str, joint_names: list[str], rate_hz: float = 100.0, robot=None):
        self.host, self.joint_names, self.rate_hz = host, tuple(joint_names), rate_hz
        self.name = f"franka:{host}"
        if len(joint_names) != 7:
            raise DataError(f"--source {self.name}: the chain has {len(joint_names)} joints, a Franka arm 7 "
                            "(pick the arm's --base-frame / --tool-frame)")
        try:
            import franky
        except ImportError:
            raise DataError(f"--source {self.name} needs franky-control: {FRANKA_EXTRA}") from None
        self._franky = franky
        self._stop = False
        if robot is not None:  # a connection the caller already holds (the arm takes one client at a time)
            self.robot = robot
            return
        try:
            self.robot = franky.Robot(host, realtime_config=franky.RealtimeConfig.Ignore)
        except (franky.Exception, RuntimeError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise DataError(f"--source {self.name}: cannot connect ({first[:160]}); is the arm (or franky-sim) "
                            "up, FCI enabled and the host right?") from None

    def messages(self) -> Iterator[JointMessage]:
        period = 1.0 / self.rate_hz
        k = 0
        next_t = time.monotonic()
        while not self._stop:
            try:
                q = np.asarray(self.robot.current_joint_positions, dtype=float)
            except (self._franky.Exception, RuntimeError) as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise DataError(f"{self.name}: the connection dropped after {k} states ({first[:160]})") from None
            k += 1
            yield JointMessage(self.joint_names, q, time.monotonic(), f"{self.name} state {k}")
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()


    def close(self) -> None:
        """End the stream (from another thread): :meth:`messages` returns after its current sample."""
        self._stop = True


class RowLog:
    """Lines appended to ``path``, each with a single ``os.write`` followed by ``fsync``: a kill
    loses no appended line and leaves no half line. Created on the first append (``header``
    lines first), so a run that captures nothing leaves no file."""

    def __init__(self, path: Path, header: list[str], exists: bool = False):
        self.path, self.header = Path(path), list(header)
        self._fd: int | None = None
        self._exists = exists

    def append(self, lines: list[str]) -> None:
        if self._fd is None:
            flags = os.O_WRONLY | os.O_APPEND | (0 if self._exists else os.O_CREAT | os.O_TRUNC)
            self._fd = os.open(self.path, flags, 0o644)
            if not self._exists:
                lines = self.header + lines
                self._exists = True
        data = "".join(line.rstrip("\n") + "\n" for line in lines).encode("utf-8")
        os.write(self._fd, data)
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def complete_lines(path: Path) -> tuple[str, int]:
    """(text of ``path`` up to its last complete line, bytes dropped after it): what ``--resume``
    continues from, should a power cut have left a partial last line."""
    data = Path(path).read_bytes()
    end = data.rfind(b"\n") + 1
    try:
        return data[:end].decode("utf-8"), len(data) - end
    except UnicodeDecodeError:
        raise DataError(f"{path}: not UTF-8 text (not a file urdfcal record wrote?)") from None
