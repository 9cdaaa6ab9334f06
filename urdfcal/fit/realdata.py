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

from ..model.robot import Robot
from ..session.data import Dataset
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


PLAIN_UNITS = 1e-3
"""Solver unit of the plain fit's unknowns: 1 mm for translations and the tool tip, 1 mrad for
rotations and zero offsets (it sets which minimum-norm solution the redundant set lands on)."""
PLAIN_RCOND = 1e-8
"""Singular values below this fraction of the largest are the plain fit's redundant directions
(left where they start: the minimum-norm step)."""


@dataclass(frozen=True)
class PlainFit:
    """A plain joint-origin least-squares calibration (:func:`plain_joint_origin_fit`).

    Attributes:
        origins: (n, 6) twist (v [m], ω [rad]) applied to each chain joint's placement in its
            parent frame (placement ← placement · exp(twist)).
        offsets: (n,) zero offsets [rad] added to the joint angles.
        tcp: (3,) tool tip in the tool frame [m].
        rms: RMS residual norm of the fitted rows [m]; iterations: Gauss–Newton steps taken.
    """

    robot: Robot
    origins: np.ndarray
    offsets: np.ndarray
    tcp: np.ndarray
    rms: float
    iterations: int

    def tips(self, angles: np.ndarray) -> np.ndarray:
        """Tips (N, 3) [m, base frame] at chain angles (N, n)."""
        return _plain_tips(self.robot, self.origins, self.offsets, self.tcp, np.asarray(angles, dtype=float))


def _plain_tips(robot: Robot, origins: np.ndarray, offsets: np.ndarray, tcp: np.ndarray, angles: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    model = robot.model.copy()
    for jid, d in zip(robot.joint_ids, origins):
        model.jointPlacements[jid] = robot.model.jointPlacements[jid] * pin.exp6(pin.Motion(d[:3], d[3:]))
    T = robot.frame_poses(angles + offsets, model)
    return T[:, :3, :3] @ tcp + T[:, :3, 3]


def plain_joint_origin_fit(robot: Robot, dataset: Dataset, iterations: int = 30) -> PlainFit:
    """The simplest calibrator, as a reference: 6 parameters per chain joint origin (a twist of its
    placement), a zero offset per joint and the tool tip, fitted by Gauss–Newton to the pivot
    residuals of ``dataset`` (tips about their point means, plus its known distances) — no prior,
    no robust weights, no screening, no cross-validation. The Jacobian is by central differences;
    each step is the minimum-norm one in ``PLAIN_UNITS`` (the redundant directions stay at zero),
    so the result does not depend on the solver's path. Revolute joints only."""
    from .cost import PivotProblem
    from .pivot import pivot_tcp

    problem = PivotProblem.from_dataset(dataset)
    n = robot.n_joints
    angles = dataset.angles
    tcp0, _, _ = pivot_tcp(robot.frame_poses(angles), dataset.group, dataset.n_points)
    z = np.concatenate([np.zeros(7 * n), tcp0 / PLAIN_UNITS])

    def residuals(z):
        x = z * PLAIN_UNITS
        return problem.residuals(_plain_tips(robot, x[: 6 * n].reshape(n, 6), x[6 * n: 7 * n], x[7 * n:], angles))[0]

    r = residuals(z)
    steps = 0
    for steps in range(1, iterations + 1):
        h = 1e-4  # solver units: 0.1 µm, 0.1 µrad
        J = np.empty((len(r), len(z)))
        for i in range(len(z)):
            e = np.zeros(len(z))
            e[i] = h
            J[:, i] = (residuals(z + e) - residuals(z - e)) / (2.0 * h)
        step = -np.linalg.pinv(J, rcond=PLAIN_RCOND) @ r
        z = z + step
        new = residuals(z)
        done = abs(float(r @ r) - float(new @ new)) <= 1e-10 * float(r @ r)
        r = new
        if done:
            break
    x = z * PLAIN_UNITS
    tips = _plain_tips(robot, x[: 6 * n].reshape(n, 6), x[6 * n: 7 * n], x[7 * n:], angles)
    rms = float(np.sqrt(np.mean(np.sum(problem.offsets(tips) ** 2, axis=1))))
    return PlainFit(robot, x[: 6 * n].reshape(n, 6), x[6 * n: 7 * n], x[7 * n:], rms, steps)
