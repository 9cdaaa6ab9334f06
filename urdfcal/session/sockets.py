"""Socket-fixture recordings: folders of headerless ``hole_<k>.csv`` files, one folder per
placement of a plate carrying sockets at a known spacing (e.g. the MUKCa recordings).

Each row is one joint vector (chain order, radians) with the ball seated in socket k. Points
are labelled ``<folder name>/<k>``; a known spacing applies to sockets 0 and 1 of every folder.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from ..errors import DataError
from .data import Dataset, Distance, check_distances, read_text

_HOLE = re.compile(r"^hole_(\d+)\.csv$")


def read_socket_folders(folders: list[Path], n_joints: int, spacing: float | None = None) -> Dataset:
    """Dataset of all folders' sockets (angles in the files' column order), with known spacings."""
    angles, labels, distances = [], [], []
    seen: dict[str, Path] = {}
    for folder in map(Path, folders):
        if not folder.is_dir():
            raise DataError(f"{folder}: not a folder")
        if folder.name in seen:
            raise DataError(f"{folder}: placement name '{folder.name}' already used by {seen[folder.name]}")
        seen[folder.name] = folder
        holes = sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := _HOLE.match(p.name)))
        if not holes:
            raise DataError(f"{folder}: no hole_<k>.csv files")
        for k, path in holes:
            rows = _read_rows(path, n_joints)
            angles.extend(rows)
            labels.extend([f"{folder.name}/{k}"] * len(rows))
        ks = [k for k, _ in holes]
        if spacing is not None and 0 in ks and 1 in ks:
            distances.append(Distance(f"{folder.name}/0", f"{folder.name}/1", float(spacing)))
    ds = Dataset.from_arrays(np.array(angles), labels, lines=np.arange(2, len(labels) + 2))
    ds = ds.with_distances(check_distances(ds, distances))
    return ds


def _read_rows(path: Path, n_joints: int) -> list[list[float]]:
    rows = []
    for lineno, fields in enumerate(csv.reader(io.StringIO(read_text(path, "socket"))), start=1):
        if not fields or fields[0].lstrip().startswith("#"):
            continue
        if len(fields) != n_joints:
            raise DataError(f"{path}:{lineno}: {len(fields)} values, expected {n_joints} joint angles")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise DataError(f"{path}:{lineno}: not a number in '{','.join(fields)}'") from None
        if not all(math.isfinite(v) for v in values):
            raise DataError(f"{path}:{lineno}: value is not finite")
        rows.append(values)
    if len(rows) < 2:
        raise DataError(f"{path}: {len(rows)} sample(s); each socket needs several orientations")
    return rows


def read_distances(path: Path) -> list[Distance]:
    """Known distances from a CSV ``a,b,metres`` (header optional, ``#`` comments)."""
    out = []
    text = read_text(Path(path), "distances")
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise DataError(f"{path}: unreadable CSV ({str(exc)[:200]})") from None
    for lineno, fields in enumerate(rows, start=1):
        fields = [f.strip() for f in fields]
        if not fields or not any(fields) or fields[0].startswith("#") or fields == ["a", "b", "metres"]:
            continue
        if len(fields) != 3:
            raise DataError(f"{path}:{lineno}: expected 'a,b,metres' (comma-separated)")
        try:
            out.append(Distance(fields[0], fields[1], float(fields[2]), origin=f"{path}:{lineno}"))
        except ValueError:
            raise DataError(f"{path}:{lineno}: '{fields[2][:200]}' is not a number of metres") from None
    return out


def distances_csv(distances: list[Distance]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["a", "b", "metres"])
    for d in distances:
        w.writerow([d.a, d.b, repr(d.metres)])
    return buf.getvalue()
