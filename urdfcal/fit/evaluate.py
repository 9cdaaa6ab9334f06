"""Judging a model on pivot data when no truth exists (real recordings).

Consistency: per point, the RMS distance of the computed tips to their mean [m]. Distortion:
per known distance, the distance between the two points' mean tips minus the known value [m].
"""

from __future__ import annotations

import numpy as np

from .._records import record
from ..model import dh
from ..model.robot import Robot
from ..session.data import Dataset
from .cost import ChainKinematics, PivotProblem
from .pivot import pivot_tcp


@record(frozen=True)
class Consistency:
    """Consistency and distortion of a model on a session (:func:`consistency`)."""

    rms: np.ndarray  # (G,) per point [m]
    distance_errors: np.ndarray  # (D,) signed, per known distance [m]


def consistency(tips: np.ndarray, dataset: Dataset) -> Consistency:
    """Consistency and distortion of tips (N, 3) [m] computed for ``dataset``'s samples."""
    problem = PivotProblem.from_dataset(dataset)
    _, rms = problem.criterion(tips)
    means = problem.means(tips)
    index = {lab: i for i, lab in enumerate(dataset.labels)}
    err = np.array(
        [np.linalg.norm(means[index[d.a]] - means[index[d.b]]) - d.metres for d in dataset.distances], dtype=float
    )
    return Consistency(rms, err)


def model_tips(robot: Robot, dataset: Dataset, tcp: np.ndarray | None = None) -> np.ndarray:
    """Tips of ``robot``'s tool frame (plus ``tcp`` [m, tool frame]; pivot-fitted if None)."""
    chain = dh.chain_from_robot(robot)
    kin = ChainKinematics(robot, chain, dataset.angles)
    if tcp is None:
        tcp, _, _ = pivot_tcp(kin.tool_poses(chain.params), dataset.group, dataset.n_points)
    return kin.tips(chain.params, np.asarray(tcp, dtype=float), jacobian=False)[0]
