"""Pivot datasets: which fixed point each sample touched, and the chain's joint values.

CSV format: header ``point,<joint name>,…`` (the chain's URDF joint names, any order), one row
per touch, angles in radians (``degrees=True`` to read degrees; prismatic joints in metres),
``point`` a label naming the fixed point.

Rules (as people save CSV files): a UTF-8 byte-order mark is ignored; the delimiter is a comma,
or a semicolon or tab when the header uses one (then a decimal comma, ``0,25``, is read as
``0.25``: German Excel); CRLF line ends are fine; a trailing delimiter (an empty last column, as
Excel writes) is ignored. Columns naming URDF joints outside the chain (fingers, another arm) and
time-like columns (``time``, ``stamp``, ``header…``, ``%time``, ``field.header…``, ``seq``,
``frame_id``: a ``/joint_states`` export) are ignored, with one note in ``Dataset.warnings``;
any other column is refused. Labels are exact strings
after stripping surrounding whitespace (``p0`` and `` p0 `` are one point, ``P0`` another). A line
whose first non-blank character is ``#`` is a comment, except that after the header a ``#`` line
that reads as a sample (the header's field count, numeric joint values) is refused: a label may
not start with ``#``, and a sample is never dropped silently.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import field, replace
from pathlib import Path

import numpy as np

from .._records import record
from ..errors import DataError, did_you_mean


@record(frozen=True)
class Distance:
    """A known distance [m] between the fixed points labelled ``a`` and ``b``."""

    a: str
    b: str
    metres: float
    origin: str = field(default="--distance", compare=False)
    """Where it was given (``--distance``, or ``file:line``), for error messages."""
    tolerance: float = 0.0
    """m: its standard uncertainty as measured (``--distance-tolerance``); 0 takes it as exact (a
    caliper on a machined plate). The distance's test and the bound's scale part carry it."""


class FrozenList(list):
    """A list that cannot be changed (equal to a list of the same items): ``Dataset``'s labels,
    distances and warnings. Changing it raises TypeError; ``list(x)`` gives a changeable copy."""

    def _refuse(self, *_args, **_kwargs):
        raise TypeError("a Dataset is immutable: copy it (list(...)) or build a new Dataset")

    __setitem__ = __delitem__ = __iadd__ = __imul__ = _refuse
    append = extend = insert = pop = remove = clear = sort = reverse = _refuse

    def __hash__(self):  # type: ignore[override]
        return hash(tuple(self))


def _array(value, dtype, name: str, where: str) -> np.ndarray:
    """A fresh numeric array of ``value`` (a copy: the caller's array stays theirs), or DataError
    naming the argument."""
    try:
        out = np.array(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: {name}= is not a numeric array ({str(exc)[:120]})") from None
    if out.dtype == object or not (np.issubdtype(out.dtype, np.number) or out.dtype == bool):
        raise DataError(f"{where}: {name}= is not a numeric array (dtype {out.dtype})")
    return out


@record(frozen=True)
class Dataset:
    """Pivot samples (a session), validated on construction and immutable: the arrays are
    read-only copies, the lists :class:`FrozenList`.

    Attributes:
        angles: (N, n) chain joint values in the robot's chain order [rad, or m for prismatic].
        group: (N,) index of the fixed point each sample touched (into ``labels``).
        labels: fixed-point labels, in order of first appearance.
        lines: (N,) line number of each sample in its CSV file (header is line 1), or row index.
        distances: known distances between fixed points (validated, de-duplicated).
        source: the file the data came from, if any.
        warnings: things the reader noticed but accepted (e.g. values beyond URDF limits).

    Raises:
        DataError: arguments of the wrong type (naming the argument), non-finite or
            mis-shaped angles, groups out of range or unused, empty,
            duplicate or space-padded labels, or a known distance that names no point, joins a
            point to itself, or is not a positive finite length.
    """

    angles: np.ndarray
    group: np.ndarray
    labels: list[str]
    lines: np.ndarray
    distances: list[Distance] = field(default_factory=list)
    source: Path | None = None
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self):
        where = str(self.source) if self.source is not None else "dataset"
        angles = _array(self.angles, float, "angles", where)
        group = _array(self.group, None, "group", where)
        lines = _array(self.lines, None, "lines", where)
        if group.size and not (np.issubdtype(group.dtype, np.integer) or
                               (np.issubdtype(group.dtype, np.floating) and np.all(group == np.round(group)))):
            raise DataError(f"{where}: group= must hold integer point indices (got dtype {group.dtype})")
        group = group.astype(int)
        if angles.ndim != 2 or len(angles) != len(group) or group.ndim != 1 or len(lines) != len(group):
            raise DataError(f"{where}: angles (N, n), group (N,) and lines (N,) must agree in N "
                            f"(got angles {angles.shape}, group {group.shape}, lines {lines.shape})")
        if not np.all(np.isfinite(angles)):
            row = int(np.argwhere(~np.isfinite(angles))[0][0])
            raise DataError(f"{where}: row {lines[row]}: joint values must be finite")
        if isinstance(self.labels, (str, bytes)) or not isinstance(self.labels, (list, tuple)):
            raise DataError(f"{where}: labels= must be a list of point labels (strings), not {type(self.labels).__name__}")
        labels = list(self.labels)
        for lab in labels:
            if not isinstance(lab, str) or not lab or lab != lab.strip():
                raise DataError(f"{where}: point label {lab!r} must be a non-empty string without surrounding spaces")
        if len(set(labels)) != len(labels):
            raise DataError(f"{where}: duplicate point labels")
        if len(group) and (group.min() < 0 or group.max() >= len(labels)):
            raise DataError(f"{where}: group index outside the {len(labels)} labels")
        if len(labels) and np.any(np.bincount(group, minlength=len(labels)) == 0):
            raise DataError(f"{where}: a label has no samples")
        if isinstance(self.distances, (str, bytes)) or not isinstance(self.distances, (list, tuple)):
            raise DataError(f"{where}: distances= must be a list of Distance or (a, b, metres), "
                            f"not {type(self.distances).__name__}")
        if isinstance(self.warnings, (str, bytes)) or not isinstance(self.warnings, (list, tuple)):
            raise DataError(f"{where}: warnings= must be a list of strings")
        for name, value in (("angles", angles), ("group", group), ("lines", lines)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "labels", FrozenList(labels))
        object.__setattr__(self, "warnings", FrozenList(self.warnings))
        object.__setattr__(self, "distances", FrozenList(check_distances(self, list(self.distances))))

    @property
    def n_samples(self) -> int:
        return len(self.group)

    @property
    def n_points(self) -> int:
        return len(self.labels)

    def counts(self) -> np.ndarray:
        return np.bincount(self.group, minlength=self.n_points)

    def with_distances(self, distances) -> "Dataset":
        """The same samples with these known distances (``Distance`` or ``(a, b, metres)``), validated."""
        return replace(self, distances=list(distances))

    def subset(self, keep: np.ndarray) -> "Dataset":
        """The samples where ``keep`` (bool mask or indices) holds, with groups re-indexed."""
        keep = np.asarray(keep)
        if keep.dtype == bool:
            keep = np.flatnonzero(keep)
        used = np.flatnonzero(np.bincount(self.group[keep], minlength=self.n_points))  # sorted, present
        remap = -np.ones(self.n_points, dtype=int)
        remap[used] = np.arange(len(used))
        labels = [self.labels[i] for i in used]
        dist = [d for d in self.distances if d.a in labels and d.b in labels]
        return Dataset(self.angles[keep], remap[self.group[keep]], labels, self.lines[keep], dist, self.source,
                       list(self.warnings))

    @staticmethod
    def from_arrays(angles, point_labels, distances=(), lines=None, source=None) -> "Dataset":
        """Build a dataset from (N, n) angles and N point labels (stripped of surrounding spaces)."""
        if isinstance(point_labels, (str, bytes)) or not hasattr(point_labels, "__iter__"):
            raise DataError(f"point_labels= must be a list of N point labels, not {type(point_labels).__name__}")
        labels: list[str] = []
        index: dict[str, int] = {}
        group = []
        for lab in point_labels:
            lab = str(lab).strip()
            if lab not in index:
                index[lab] = len(labels)
                labels.append(lab)
            group.append(index[lab])
        lines = np.arange(len(group)) if lines is None else np.asarray(lines)
        return Dataset(angles, np.array(group, dtype=int), labels, lines, list(distances),
                       Path(source) if source is not None else None)


def read_text(path: Path, what: str) -> str:
    """A UTF-8 text input (a byte-order mark dropped) through the input layer
    (:func:`urdfcal.files.read_input`: a regular file, size-limited); one-line errors naming the
    file and ``what`` it is (``data``, ``stream``, ``distances``)."""
    from ..files import read_input_text

    return read_input_text(Path(path), what, DataError)


def read_session(path, robot, distances=(), degrees: bool = False) -> Dataset:
    """A pivot CSV for ``robot``'s chain, fully checked: columns, numbers, labels, values that
    cannot be joint values (refused), values beyond the URDF limits (``Dataset.warnings``), and
    the known ``distances`` (``Distance`` or ``(a, b, metres)``) against the labels.

    Args:
        path: CSV file (see the module docstring for the format).
        robot: a :class:`urdfcal.model.robot.Robot`; its chain's joint names are the columns.
        degrees: the revolute columns are in degrees.
    """
    import os

    from ..errors import RobotError
    from ..model.robot import Robot

    if not isinstance(path, (str, os.PathLike)):
        raise DataError(f"path= must be a file path (str or Path), not {type(path).__name__}")
    if not isinstance(robot, Robot):
        raise RobotError(f"robot= must be a Robot (from urdfcal.load_robot), not {type(robot).__name__}")
    if not isinstance(degrees, (bool, np.bool_)):
        raise DataError(f"degrees={degrees!r}: give True or False")
    if isinstance(distances, (str, bytes)) or not hasattr(distances, "__iter__"):
        raise DataError(f"distances= must be a list of Distance or (a, b, metres), not {type(distances).__name__}")
    others = [name for name in robot.model.names[1:] if name not in robot.joint_names]
    ds = read_csv(Path(path), robot.joint_names, degrees=degrees, prismatic=robot.prismatic, limits=robot.joint_limits(),
                  other_joints=others)
    ds = ds.with_distances(distances)
    check_distance_units(robot, ds.distances)
    return ds


TOOL_ALLOWANCE = 0.5
"""m: how far beyond the tool frame a pointer may reach, on each of the two points (a long
probe): the largest distance two touched points can be apart is the tool frame's workspace
diameter plus twice this."""


def reach_limit(robot) -> float:
    """The largest distance [m] two points the arm touches can be apart, whatever its joint limits:
    twice the chain's length from its first joint to the tool frame (the sum of the joint
    placements' translations, the tool frame's offset and each prismatic joint's travel), plus
    2·``TOOL_ALLOWANCE`` for the probe."""
    model = robot.model
    length = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in robot.joint_ids[1:])
    length += float(np.linalg.norm(model.frames[robot.tool_frame_id].placement.translation))
    lo, hi = robot.joint_limits()
    prismatic = np.asarray(robot.prismatic, dtype=bool)
    travel = np.maximum(np.abs(lo), np.abs(hi))[prismatic]
    length += float(np.sum(travel[np.isfinite(travel)]))
    return 2.0 * length + 2.0 * TOOL_ALLOWANCE


MIN_DISTANCE_GUESS = 0.01
"""m: no unit is suggested that would make the distance shorter than this (the shortest accepted)."""

UNIT_FACTORS = ((1000.0, "millimetres"), (100.0, "centimetres"))
"""(factor to metres, unit name) of the units a distance typed for metres is likely in."""


def check_distance_units(robot, distances) -> None:
    """Refuse, before any work, a known distance no two points of this arm can be apart: a value in
    millimetres (or centimetres, inches) given for metres. The message names where it was given
    and the value in metres it probably meant.

    Raises:
        DataError: one line naming the distance's origin (``--distance A B V`` or ``file:line``).
    """
    limit = None
    for d in distances:
        if not isinstance(d, Distance) or not (math.isfinite(d.metres) and d.metres > 0):
            continue  # Dataset.with_distances refuses those, naming them
        if limit is None:
            limit = reach_limit(robot)
        if d.metres <= limit:
            continue
        guesses = [f"{unit} ({d.metres / f:.6g} m)" for f, unit in UNIT_FACTORS
                   if MIN_DISTANCE_GUESS <= d.metres / f <= limit]
        hint = (f"is it in {' or '.join(guesses)}? Give it in metres" if guesses else "give the distance in metres")
        raise DataError(f"{d.origin}: {d.metres:g} m is farther apart than any two points robot '{robot.name}' can "
                        f"touch (at most {limit:.2f} m): {hint}")


LIMIT_MARGIN = float(np.deg2rad(2.0))
"""rad: how far a revolute value may lie outside the URDF limits before it is reported: URDF
limits are often tighter than the real robot's, so values beyond are a warning."""

PRISMATIC_LIMIT_MARGIN = 0.0035
"""m: the same for a prismatic joint."""

MAX_ANGLE = 4.0 * np.pi
"""rad: a revolute value beyond ±this cannot be a joint angle in radians (degrees, or a glitch)."""

MAX_FIELD = 1000
"""Characters of a field shown in an error message."""


def read_csv(path: Path, joint_names: list[str], degrees: bool = False, prismatic=None, limits=None,
             other_joints=()) -> Dataset:
    """Read a pivot CSV for a chain with joints ``joint_names`` (in chain order).

    ``limits`` = (lower, upper) arrays: values that cannot be angles are refused, values outside
    the limits by more than ``LIMIT_MARGIN`` are listed in ``Dataset.warnings``. Columns named in
    ``other_joints`` (the URDF's joints outside the chain) are ignored.
    """
    path = Path(path)
    text = read_text(path, "data")
    ds = parse_csv(text, joint_names, degrees=degrees, prismatic=prismatic, source=path, other_joints=other_joints)
    if limits is not None:
        ds = replace(ds, warnings=ds.warnings + check_limits(ds, joint_names, limits[0], limits[1], prismatic, degrees))
    return ds


def check_limits(ds: Dataset, joint_names, lower, upper, prismatic=None, degrees=False) -> list[str]:
    """Refuse values that cannot be joint values; return warnings for values outside the limits.

    Raises:
        DataError: a revolute value beyond ±``MAX_ANGLE`` (names line and joint; says when the
            file looks like degrees), or a prismatic value outside the limits by more than the
            joint's whole range.
    """
    prismatic = np.zeros(len(joint_names), dtype=bool) if prismatic is None else np.asarray(prismatic)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    span = np.where(np.isfinite(upper - lower), upper - lower, np.inf)
    impossible = np.where(prismatic, (ds.angles < lower - span) | (ds.angles > upper + span), np.abs(ds.angles) > MAX_ANGLE)
    revolute = ds.angles[:, ~prismatic]
    looks_degrees = not degrees and revolute.size and np.abs(revolute).max() > 2 * np.pi + 0.5
    if impossible.any():
        row, k = (int(v) for v in np.argwhere(impossible)[0])
        hint = " — the file looks like degrees: use --degrees (degrees=True)" if looks_degrees else ""
        what = "cannot be a joint angle in radians" if not prismatic[k] else (
            f"is far outside its limits [{lower[k]:.6g}, {upper[k]:.6g}] m")
        raise DataError(f"{_where(ds, row)}: joint '{joint_names[k]}' = {ds.angles[row, k]:.6g} {what} "
                        f"({int(impossible.sum())} value(s) in {int(impossible.any(axis=1).sum())} row(s)){hint}")
    margin = np.where(prismatic, PRISMATIC_LIMIT_MARGIN, LIMIT_MARGIN)
    bad = (ds.angles < lower - margin) | (ds.angles > upper + margin)
    warnings: list[str] = []
    for k in map(int, np.flatnonzero(bad.any(axis=0))):
        rows = np.flatnonzero(bad[:, k])
        warnings.append(
            f"{_where(ds, rows[0])}: joint '{joint_names[k]}' = {ds.angles[rows[0], k]:.6g} is outside its URDF limits "
            f"[{lower[k]:.6g}, {upper[k]:.6g}] ({len(rows)} row(s)); kept — URDF limits are often tighter than the robot's"
            + (" — the file looks like degrees: use --degrees (degrees=True)" if looks_degrees else "")
        )
    return warnings


def _where(ds: Dataset, row: int) -> str:
    return f"{ds.source}:{ds.lines[row]}" if ds.source is not None else f"row {ds.lines[row]}"


def _short(text: str) -> str:
    return text if len(text) <= MAX_FIELD else text[:MAX_FIELD] + f"... ({len(text)} characters)"


def _delimiter(line: str) -> str:
    """The header's delimiter: a comma, else a semicolon or a tab if the header uses one."""
    if "," in line:
        return ","
    for d in (";", "\t"):
        if d in line:
            return d
    return ","


def _split(line: str, delimiter: str, where: str, lineno: int) -> list[str]:
    try:
        return [f.strip() for f in next(csv.reader([line], delimiter=delimiter))]
    except csv.Error as exc:
        raise DataError(f"{where}:{lineno}: unreadable CSV line ({_short(str(exc))})") from None


TIME_COLUMN = re.compile(r"^(%?time|times?tamps?|stamp|t|sec|secs|nsec|nsecs|nanosec|seq|frame_id|date|"
                         r"(field\.)?header([._].*)?|.*[._](stamp|sec|secs|nsec|nsecs|nanosec|time)|.*[._]frame_id)$",
                         re.IGNORECASE)
"""Header names taken for time stamps or message bookkeeping (ignored in a pivot CSV)."""


def _number(field: str, delimiter: str) -> float:
    """A CSV field as a number; with a ``;`` or tab delimiter a decimal comma is a point."""
    if delimiter != "," and "," in field and "." not in field and field.count(",") == 1:
        field = field.replace(",", ".")
    return float(field)


def parse_csv(text: str, joint_names: list[str], degrees: bool = False, prismatic=None, source=None,
              other_joints=()) -> Dataset:
    """Parse pivot CSV text (see module docstring); errors name the file and line.

    ``other_joints``: names of the URDF's joints outside the chain; their columns are ignored.
    """
    where = str(source) if source is not None else "<data>"
    prismatic = np.zeros(len(joint_names), dtype=bool) if prismatic is None else np.asarray(prismatic)
    text = text.lstrip("\ufeff")
    header = None
    delimiter = ","
    order: list[int] = []  # column of each chain joint, from the header
    rows, labels, lines = [], [], []
    trailing = False  # the header ends with a delimiter (an empty last column)
    header_line = 1
    notes: list[str] = []
    for lineno, line in enumerate(io.StringIO(text), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if header is not None and _reads_as_sample(stripped, delimiter, len(header), order):
                raise DataError(f"{where}:{lineno}: this line reads as a sample whose point label starts with '#', "
                                "which would make it a comment: rename the point (labels may not start with '#')")
            continue
        if header is None:
            delimiter = _delimiter(stripped)
            header = _split(stripped, delimiter, where, lineno)
            trailing = len(header) > 1 and header[-1] == ""
            if trailing:
                header = header[:-1]
            notes = _check_header(header, joint_names, where, lineno, set(other_joints))
            header_line = lineno
            order = [header.index(j) for j in joint_names]
            continue
        fields = _split(stripped, delimiter, where, lineno)
        if len(fields) == len(header) + 1 and fields[-1] == "":
            fields = fields[:-1]  # the trailing delimiter, on this row too
        if len(fields) != len(header):
            raise DataError(f"{where}:{lineno}: {len(fields)} fields, header has {len(header)}")
        values = []
        for col in order:
            try:
                v = _number(fields[col], delimiter)
            except ValueError:
                hint = " (decimal comma? use a point)" if delimiter != "," and "," in fields[col] else ""
                raise DataError(f"{where}:{lineno}: column '{header[col]}': '{_short(fields[col])}' is not a number{hint}") from None
            if not math.isfinite(v):
                raise DataError(f"{where}:{lineno}: column '{header[col]}': value {fields[col]} is not finite")
            values.append(v)
        label = fields[header.index("point")]
        if label == "":
            raise DataError(f"{where}:{lineno}: empty point label")
        rows.append(values)
        labels.append(label)
        lines.append(lineno)
    if header is None:
        raise DataError(f"{where}: empty file (expected a header 'point,<joint names>')")
    if not rows:
        raise DataError(f"{where}: header only, no samples")
    angles = np.array(rows)
    if degrees:
        angles[:, ~prismatic] = np.deg2rad(angles[:, ~prismatic])
    ds = Dataset.from_arrays(angles, labels, lines=np.array(lines), source=source)
    if notes:
        ds = replace(ds, warnings=[f"{where}:{header_line}: {note}" for note in notes])
    counts = ds.counts()
    for g, c in enumerate(counts):
        if c < 2:
            line = ds.lines[ds.group == g][0]
            raise DataError(f"{where}:{line}: point '{_short(ds.labels[g])}' has a single sample; each point needs several orientations")
    return ds


def _reads_as_sample(line: str, delimiter: str, n_fields: int, order: list[int]) -> bool:
    try:
        fields = next(csv.reader([line], delimiter=delimiter))
    except csv.Error:
        return False
    if len(fields) == n_fields + 1 and fields[-1].strip() == "":
        fields = fields[:-1]
    if len(fields) != n_fields:
        return False
    try:
        [_number(fields[c].strip(), delimiter) for c in order]
    except ValueError:
        return False
    return True


def _check_header(header, joint_names, where, lineno, other_joints=frozenset()) -> list[str]:
    """Refuse a header that is not ``point`` + the chain's joints (+ ignorable columns); returns
    the note naming the ignored columns (none or one line)."""
    seen = set()
    for name in header:
        if name in seen:
            raise DataError(f"{where}:{lineno}: duplicate column '{_short(name)}'")
        seen.add(name)
    if "point" not in header:
        raise DataError(f"{where}:{lineno}: no 'point' column in header (expected 'point,<joint names>', comma-separated)")
    extra = [h for h in header if h != "point" and h not in joint_names]
    others = [h for h in extra if h in other_joints]
    timelike = [h for h in extra if h not in other_joints and TIME_COLUMN.match(h)]
    unknown = [h for h in extra if h not in other_joints and not TIME_COLUMN.match(h)]
    if unknown:
        named = ", ".join(f"'{_short(u)}'" for u in unknown[:5]) + (f" and {len(unknown) - 5} more" if len(unknown) > 5 else "")
        word = "column" if len(unknown) == 1 else "columns"
        raise DataError(f"{where}:{lineno}: unknown {word} {named}: neither a chain joint, another joint of the URDF "
                        f"nor a time column (chain joints: {', '.join(joint_names)})"
                        f"{did_you_mean(unknown[0], [*joint_names, *other_joints])}")
    missing = [j for j in joint_names if j not in header]
    if missing:
        raise DataError(f"{where}:{lineno}: chain joint '{missing[0]}' has no column")
    parts = []
    if others:
        parts.append(f"{len(others)} column(s) of URDF joints outside the chain ({', '.join(others)})")
    if timelike:
        parts.append(f"time-like column(s) {', '.join(timelike)}")
    return [f"ignored {' and '.join(parts)}"] if parts else []


def check_distances(ds: Dataset, distances: list[Distance]) -> list[Distance]:
    """Validate known distances against the dataset's labels; returns them de-duplicated."""
    out: dict[frozenset, Distance] = {}
    for d in distances:
        if not isinstance(d, Distance):
            try:
                a, b, metres = d
                d = Distance(str(a), str(b), float(metres))
            except (TypeError, ValueError):
                raise DataError(f"known distance {d!r}: expected (a, b, metres)") from None
        for lab in (d.a, d.b):
            if lab not in ds.labels:
                raise DataError(f"{d.origin}: unknown point label '{_short(lab)}' (points: {', '.join(ds.labels[:10])})")
        if d.a == d.b:
            raise DataError(f"{d.origin}: '{d.a}' to itself")
        if not (math.isfinite(d.metres) and d.metres > 0):
            raise DataError(f"{d.origin}: {d.a} {d.b} {d.metres} is not a positive finite length in metres")
        if not (isinstance(d.tolerance, (int, float)) and math.isfinite(d.tolerance) and 0.0 <= d.tolerance < d.metres):
            raise DataError(f"{d.origin}: tolerance {d.tolerance!r} is not a standard uncertainty in metres "
                            "(finite, >= 0, below the distance)")
        key = frozenset((d.a, d.b))
        if key in out and out[key].metres != d.metres:
            raise DataError(f"{d.origin}: {d.a} {d.b} given twice with different values ({out[key].metres}, {d.metres})")
        out[key] = d
    return list(out.values())


def write_csv(path: Path, ds: Dataset, joint_names: list[str]) -> None:
    """Write a dataset in the project's CSV format (full float precision)."""
    from ..files import write_atomically

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["point", *joint_names])
    for g, row in zip(ds.group, ds.angles):
        w.writerow([ds.labels[g], *(repr(float(v)) for v in row)])
    write_atomically(Path(path), buf.getvalue(), force=True)
