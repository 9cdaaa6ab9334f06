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
  ``time,<joint names>``; the first non-blank, non-``#`` line decides which. The one text-stream
  parser, :func:`stream_messages` (also ``import-stream``'s), tries the layouts of :data:`LAYOUTS`.
- :class:`FrankaSource` (``--source franka:HOST``): reads the state of a Franka arm through
  ``franky-control`` (the ``franka`` extra), read-only: it never commands motion.

:class:`UnitCheck` refuses a stream in degrees or with stamps in milliseconds before any
sample is used. (The growing output file is :class:`urdfcal.files.GrowingFile`.)

Errors are :class:`~urdfcal.errors.DataError`, one line naming the source and its line.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, TextIO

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


def missing_message(where: str, missing: list[str], names) -> str:
    """The one line for a stream or bag whose messages lack chain joints."""
    have = ", ".join(list(names)[:12]) or "none"
    return (f"{where}: chain joint(s) {', '.join(missing)} not in the joint states (they name: {have}); "
            "record the arm's joints or pick the right --topic / --tool-frame")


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
            if len(index) != len(msg.names):
                twice = next(n for n in msg.names if msg.names.count(n) > 1)
                raise DataError(f"{msg.where}: joint {_quote(twice)} is named twice in one message")
            present = [j for j in self.joint_names if j in index]
            if not present and msg.header:  # every message will name the same joints: say so now
                raise DataError(missing_message(msg.header, list(self.joint_names), msg.names))
            if not present:
                order = None
            elif len(present) < len(self.joint_names):
                missing = [j for j in self.joint_names if j not in index]
                raise DataError(missing_message(msg.where, missing, msg.names))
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
            raise DataError(f"{msg.where}: joint {bad} is not finite ({float(values[self.joint_names.index(bad)])!r})")
        if not math.isfinite(msg.time):
            raise DataError(f"{msg.where}: time {float(msg.time)!r} is not finite")
        if self._last is not None and msg.time <= self._last:
            raise DataError(f"{msg.where}: time {float(msg.time)!r} does not increase (previous {float(self._last)!r})")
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
            raise DataError(missing_message(f"{self.source}: {self.messages} message(s) and none names the chain",
                                             list(self.joint_names), self._seen_names))


def _stamp(value, where: str) -> float:
    if isinstance(value, dict):
        sec = value.get("sec")
        nanosec = value["nanosec"] if "nanosec" in value else value.get("nsec", 0)
        if not (_is_number(sec) and _is_number(nanosec)):
            raise DataError(f"{where}: 'stamp' {_quote(json.dumps(value))} is not seconds nor {{sec, nanosec}}")
        return float(sec) + 1e-9 * float(nanosec)  # type: ignore[arg-type]  # checked numbers
    if not _is_number(value):
        raise DataError(f"{where}: 'stamp' {_quote(value)} is not a number of seconds")
    return float(value)


def _is_number(value) -> bool:
    """A JSON number (not a boolean, not a string of digits)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _quote(value) -> str:
    from ..files import quoted

    return quoted(value)


# --- stream layouts --------------------------------------------------------------------------------
#
# A layout is a function ``layout(first_line, where, wanted) -> LineParser | None``: given the first
# non-blank, non-``#`` line of a text stream (BOM removed), it returns a parser if it recognises the
# layout, else None. A parser has ``header`` (True when the first line was a header, consumed) and
# ``parse(line, where) -> JointMessage``. ``wanted`` is the chain's joint names (a CSV layout then
# converts only those columns and time: extra columns are ignored, whatever they hold) or None
# (all columns). :data:`LAYOUTS` lists the layouts tried, in order; a new one (e.g. ``rostopic echo
# -p`` output) is a function of the same signature added to it before :func:`time_csv` (which
# takes any line with a ``time`` column).


@dataclass(frozen=True)
class LineParser:
    """How to read the lines of one stream layout (see above)."""

    header: bool
    parse: Callable[[str, str], JointMessage]


def json_lines(first: str, where: str, wanted: list[str] | None) -> LineParser | None:
    """``{"name": [...], "position": [...], "stamp": t}`` per line (``stamp`` in s, or
    ``{"sec": s, "nanosec": ns}``); ``position`` a list of numbers or null (not finite)."""
    if not first.startswith("{"):
        return None

    def parse(line: str, where: str) -> JointMessage:
        try:
            doc = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataError(f"{where}: not a JSON message ({exc.msg} at column {exc.colno})") from None
        except RecursionError:
            raise DataError(f"{where}: not a joint-state message (nested too deep)") from None
        if not isinstance(doc, dict) or "name" not in doc or "position" not in doc:
            raise DataError(f"{where}: a message needs 'name', 'position' and 'stamp' (got {_quote(line)})")
        if "stamp" not in doc:
            raise DataError(f"{where}: no 'stamp' (time [s]) in the message")
        names, positions = doc["name"], doc["position"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(f"{where}: 'name' must be a list of joint names")
        if not isinstance(positions, list) or not all(v is None or _is_number(v) for v in positions):
            raise DataError(f"{where}: 'position' must be a list of numbers (got {_quote(positions)})")
        values = np.array([float("nan") if v is None else float(v) for v in positions], dtype=float)
        return JointMessage(tuple(names), values, _stamp(doc["stamp"], where), where)

    return LineParser(False, parse)


def time_csv(first: str, where: str, wanted: list[str] | None) -> LineParser | None:
    """CSV with the header ``time,<joint names>`` (any order; extra columns ignored, comma-separated)."""
    header = [h.strip() for h in first.split(",")]
    if "time" not in header:
        return None
    if len(set(header)) != len(header):
        raise DataError(f"{where}: duplicate column {_quote(next(h for h in header if header.count(h) > 1))}")
    header_where = where
    k_time = header.index("time")
    if wanted is not None and any(j not in header for j in wanted):
        raise DataError(missing_message(where, [j for j in wanted if j not in header],
                                         [h for h in header if h != "time"]))
    cols = [i for i, h in enumerate(header) if i != k_time and (wanted is None or h in wanted)]
    names = tuple(header[i] for i in cols)

    def number(text: str, column: str, where: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise DataError(f"{where}: column {_quote(column)}: {_quote(text)} is not a number") from None

    def parse(line: str, where: str) -> JointMessage:
        fields = [f.strip() for f in line.split(",")]
        if len(fields) != len(header):
            raise DataError(f"{where}: {len(fields)} fields, header has {len(header)}")
        values = np.array([number(fields[i], header[i], where) for i in cols])
        return JointMessage(names, values, number(fields[k_time], "time", where), where, header_where)

    return LineParser(True, parse)


LAYOUTS: tuple[Callable[[str, str, list[str] | None], LineParser | None], ...] = (json_lines, time_csv)
"""The stream layouts :func:`stream_messages` tries, in order (see above)."""


def stream_messages(lines: Iterable[str], name: str, wanted: list[str] | None = None, line_ends: bool = True,
                    where_of: Callable[[int], str] | None = None,
                    layouts: tuple[Callable[[str, str, list[str] | None], LineParser | None], ...] = LAYOUTS,
                    ) -> Iterator[JointMessage]:
    """Joint messages of a text stream (``record --source stdin``, ``import-stream``): the one parser.

    Args:
        lines: the stream's lines, each with its line end (as a file iterates).
        name: the source, for messages (``stdin``, a file name).
        wanted: the chain's joint names (see :data:`LAYOUTS`), or None.
        line_ends: a live stream: a last line without its line end is refused (the source went
            away mid-line; a number cut short would still read as a number). A file is read as
            saved (its last line may lack the line end).
        where_of: ``lineno -> text`` naming a line in messages (default ``"{name} line {lineno}"``).
        layouts: the layouts tried on the first line, in order (default :data:`LAYOUTS`; a module
            of another layer or a sibling can pass its own without this module importing it).

    A byte-order mark is dropped, blank and ``#`` lines skipped; the first other line picks the
    layout. Raises DataError, one line naming the source and line.
    """
    where_of = where_of or (lambda k: f"{name} line {k}")
    parser: LineParser | None = None
    for lineno, raw in enumerate(lines, start=1):
        if lineno == 1:
            raw = raw.removeprefix("\ufeff")
        where = where_of(lineno)
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line_ends and not raw.endswith("\n"):
            raise DataError(f"{where}: the stream ended in the middle of a line (the source dropped?)")
        if parser is None:
            parser = next((p for p in (layout(line, where, wanted) for layout in layouts) if p is not None), None)
            if parser is None:
                raise DataError(f"{where}: neither a JSON message nor a CSV header 'time,<joint names>' "
                                f"(got {_quote(line)})")
            if parser.header:
                continue
        yield parser.parse(line, where)


class TextSource:
    """JSON lines or ``time,<joint names>`` CSV from a text stream (see :func:`stream_messages`)."""

    def __init__(self, stream: TextIO, name: str = "stdin", wanted: list[str] | None = None, layouts=LAYOUTS):
        self.stream, self.name, self.wanted, self.layouts = stream, name, wanted, tuple(layouts)

    def messages(self) -> Iterator[JointMessage]:
        return stream_messages(self.stream, self.name, self.wanted, layouts=self.layouts)


# --- units ------------------------------------------------------------------------------------------

UNIT_SAMPLES = 20
"""Chain samples a stream's time stamps are judged on before any is used."""

DEGREE_HINT = 2 * np.pi + 0.5
"""rad: a revolute value beyond this, outside the URDF limits, is degrees (``calibrate``'s hint)."""

MAX_STEP_S = 0.5
"""s: the largest median step between a stream's first time stamps: a joint-state stream
publishes at 10 Hz or faster, and a hold (0.5 s) needs several samples; stamps in ms (a
100 Hz stream stepping 10 'seconds') or ns step far more."""


class UnitCheck:
    """The units of a joint stream, checked where it enters: angles in radians (``calibrate``'s
    degree rule: a revolute value beyond ±4π cannot be an angle in radians, and one beyond
    2π + 0.5 outside the URDF limits is degrees) and stamps in seconds (the median step of the
    first :data:`UNIT_SAMPLES` samples at most :data:`MAX_STEP_S`).

    Feed every chain sample to :meth:`sample`; :attr:`passed` turns True once the stamps are
    judged (hold the samples back until then); call :meth:`finish` at the end of the stream.
    """

    def __init__(self, joint_names: list[str], prismatic=None, lower=None, upper=None, source: str = "stream"):
        n = len(joint_names)
        self.joint_names, self.source = list(joint_names), source
        self.revolute = ~np.asarray(prismatic if prismatic is not None else np.zeros(n, dtype=bool), dtype=bool)
        self.lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=float)
        self.upper = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=float)
        self._times: list[float] = []
        self._first_where = ""
        self.passed = False

    def sample(self, t: float, q: np.ndarray, where: str = "") -> None:
        """Check one chain sample (time [s], values (n,)); DataError naming ``where``."""
        if max(map(abs, q.tolist())) > DEGREE_HINT:  # rare: the full rule only then (it costs 10x)
            self.values(q[None, :], [where])
        if not self.passed:
            if not self._times:
                self._first_where = where
            self._times.append(float(t))
            if len(self._times) >= UNIT_SAMPLES:
                self.finish()

    def values(self, q: np.ndarray, wheres) -> None:
        """The degree rule on samples (T, n) at once; ``wheres[k]`` names sample k in the error."""
        from .data import LIMIT_MARGIN, MAX_ANGLE

        a = np.abs(q)
        wild = self.revolute & ((a > MAX_ANGLE) | ((a > DEGREE_HINT) & ((q < self.lower - LIMIT_MARGIN) |
                                                                       (q > self.upper + LIMIT_MARGIN))))
        if wild.any():
            row, k = (int(v) for v in np.argwhere(wild)[0])
            raise DataError(f"{wheres[row] or self.source}: joint '{self.joint_names[k]}' = {float(q[row, k]):.6g} "
                            "cannot be a joint angle in radians — the stream looks like degrees: send radians "
                            "(nothing recorded)")

    def times(self, t: np.ndarray, first_where: str = "") -> None:
        """The stamp rule on a whole stream's times (T,) at once."""
        if not self.passed:
            self._first_where = first_where
            self._times = [float(v) for v in t[:UNIT_SAMPLES]]
            self.finish()

    def finish(self) -> None:
        """Judge the stamps seen (at the end of a short stream); DataError for non-seconds."""
        if self.passed:
            return
        if len(self._times) >= 3:
            step = float(np.median(np.diff(self._times)))
            if step > MAX_STEP_S:
                unit = "milliseconds" if step < 1e5 else "nanoseconds"
                raise DataError(f"{self._first_where or self.source}: the time stamps step {step:.6g} per sample "
                                f"(median of the first {len(self._times)}): {unit}? give time in seconds "
                                "(nothing recorded)")
        self.passed = True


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
