"""The real Franka Panda socket recording shipped with urdfcal, and its held-out protocol.

``DATA_DIR`` is the MUKCa recording (``urdfcal/data/mukca-panda_2``, MIT, see its LICENSE and
README): nine placements of a plate with two sockets 0.050 m apart, each a folder of
``hole_0.csv`` / ``hole_1.csv`` (7 joint angles per row, rad). The dataset authors' protocol:
calibrate on some placements, then on each held-out placement report

- consistency: RMS distance of the computed ball centres to their socket's mean, averaged over
  the two sockets [m];
- distortion: | distance between the two socket means − 0.050 m | [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ..session.sockets import read_socket_folders
from .evaluate import consistency

DATA_DIR = Path(str(resources.files("urdfcal") / "data" / "mukca-panda_2"))
SOCKET_SPACING = 0.05  # m between the two sockets of the plate
DEFAULT_TRAIN = ("front_center", "front_left")
JOINTS = 7


def placements(folder: Path = DATA_DIR) -> list[str]:
    """Names of the placement folders of a recording, sorted."""
    return sorted(p.name for p in Path(folder).iterdir() if p.is_dir())


def read_placements(names, folder: Path = DATA_DIR):
    """The pivot dataset of the given placements (labels ``placement/0``, ``placement/1``,
    one known distance of ``SOCKET_SPACING`` per placement)."""
    return read_socket_folders([Path(folder) / n for n in names], JOINTS, SOCKET_SPACING)


@dataclass
class HeldOutRow:
    """One held-out placement: consistency and distortion [m] under each model (by column name)."""

    placement: str
    consistency: dict[str, float]
    distortion: dict[str, float]


def held_out(models: Mapping[str, Callable[[np.ndarray], np.ndarray]], names, folder: Path = DATA_DIR) -> list[HeldOutRow]:
    """Consistency and distortion of each tip model (name → angles (N, 7) ↦ tips (N, 3)) on
    each placement in ``names``."""
    rows = []
    for name in names:
        ds = read_placements([name], folder)
        cons, dist = {}, {}
        for column, tips in models.items():
            res = consistency(tips(ds.angles), ds)
            cons[column], dist[column] = float(res.rms.mean()), float(abs(res.distance_errors[0]))
        rows.append(HeldOutRow(name, cons, dist))
    return rows
