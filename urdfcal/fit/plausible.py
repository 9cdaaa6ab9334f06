"""Is a session a recording at all? Checks on the tips at nominal, before any fit.

A planned session (``urdfcal plan``'s CSV) is computed from the nominal model: at nominal its
tips coincide exactly, and calibrating it "finds" the nominal robot with a zero residual and a
GOOD verdict, a claim about a robot nobody touched. A real touch scatters by at least the touch
noise and the encoders' quantisation, so rows whose tips coincide to less than
:data:`PLAN_SCATTER` (or less than the scatter :data:`ENCODER_RESOLUTION` alone would give at the
session's reach) cannot have been recorded.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from ..session.data import Dataset
from .pivot import pivot_tcp

PLAN_SCATTER = 1e-6
"""m: RMS tip scatter about the points below which rows are taken for a plan, not a recording."""

ENCODER_RESOLUTION = 1e-6
"""rad: finer than any arm encoder's step (a 22-bit encoder: 1.5 µrad); times the reach it bounds
the tip scatter a recording must show from quantisation alone."""


def tip_scatter(T_base_tool: np.ndarray, group: np.ndarray, n_points: int,
                pivot: tuple | None = None) -> tuple[float, float]:
    """RMS distance [m] of the pivot-fitted tips from their points, and the reach [m] (RMS
    distance of the tips from the base-frame origin), for tool poses (N, 4, 4) in the base frame;
    ``pivot``: :func:`pivot_tcp` of these poses if already computed.

    Raises:
        CalibrationError: (from :func:`pivot_tcp`) the orientations cannot give a TCP.
    """
    p, X, _ = pivot_tcp(T_base_tool, group, n_points) if pivot is None else pivot
    tips = T_base_tool[:, :3, :3] @ p + T_base_tool[:, :3, 3]
    scatter = float(np.sqrt(np.mean(np.sum((tips - X[group]) ** 2, axis=1))))
    reach = float(np.sqrt(np.mean(np.sum(tips ** 2, axis=1))))
    return scatter, reach


def check_recorded(T_nominal: np.ndarray, dataset: Dataset, pivot: tuple | None = None) -> None:
    """Refuse a session whose tips at nominal coincide too well to have been recorded.

    Args:
        T_nominal: (N, 4, 4) tool poses in the base frame of the dataset's rows, nominal model.
        dataset: the session (its ``group``, ``n_points`` and ``source`` are used).
        pivot: :func:`pivot_tcp` of ``T_nominal`` if already computed.

    Raises:
        DataError: "this looks like a plan (no measurement noise), not a recording", with the
            scatter found and the bound.
    """
    scatter, reach = tip_scatter(T_nominal, dataset.group, dataset.n_points, pivot)
    bound = max(PLAN_SCATTER, ENCODER_RESOLUTION * reach)
    if scatter < bound:
        where = str(dataset.source) if dataset.source is not None else "dataset"
        raise DataError(
            f"{where}: this looks like a plan (no measurement noise), not a recording: the tips of its "
            f"{dataset.n_samples} rows coincide at nominal to {scatter * 1e6:.3g} um RMS, below the "
            f"{bound * 1e6:.3g} um any touch and encoder scatter; jog the robot to these rows, touch the points "
            "and calibrate the recorded joint values"
        )
