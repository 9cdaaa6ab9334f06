"""The real Franka Panda socket recordings shipped with urdfcal, and their held-out protocol.

``DATA_DIR`` is the MUKCa recording ``urdfcal/data/mukca-panda_2`` (MIT, see its LICENSE and
README): nine placements of a plate with two sockets 0.050 m apart, each a folder of
``hole_0.csv`` / ``hole_1.csv`` (7 joint angles per row, rad). ``PANDA_7_DIR`` is a second
Panda of the same project (``urdfcal/data/mukca-panda_7``): the same plate at two placements,
``front`` (trained on) and ``right`` (held out). ``RECORDINGS`` lists the splits judged on them.
The dataset authors' protocol:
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
PANDA_7_DIR = Path(str(resources.files("urdfcal") / "data" / "mukca-panda_7"))
SOCKET_SPACING = 0.05  # m between the two sockets of the plate
DEFAULT_TRAIN = ("front_center", "front_left")
JOINTS = 7


@dataclass(frozen=True)
class Recording:
    """One held-out split of a shipped recording: its name, folder and training placements (the
    other placements are held out); ``published`` the dataset authors' own held-out (consistency,
    distortion) [m] on that split, when they give one."""

    name: str
    folder: Path
    train: tuple[str, ...]
    published: tuple[float, float] | None = None

    @property
    def held_out(self) -> list[str]:
        return [p for p in placements(self.folder) if p not in self.train]


RECORDINGS = (
    Recording("panda_2", DATA_DIR, DEFAULT_TRAIN, (0.526e-3, 0.162e-3)),
    Recording("panda_7", PANDA_7_DIR, ("front",), (0.324e-3, 0.090e-3)),
)
"""The splits scripts/real_data.py judges: panda_2 trained on its two front placements (seven held
out), panda_7 trained on ``front`` and judged on ``right``."""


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
