"""Linear pivot calibration: the tool tip in the tool frame from fixed-point touches.

For sample j touching point g: R_j p + t_j = X_g, with (R_j, t_j) the tool pose in the base
frame. Subtracting each point's mean eliminates the unknown X_g:

    (R_j − R̄_g) p = −(t_j − t̄_g)

which is solved by linear least squares over all points jointly.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError

MIN_ROTATION_SPREAD = 0.02
"""Smallest acceptable RMS orientation spread [rad] along the worst direction (≈1.1°)."""


def group_means(values: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """Per-group mean of ``values`` (N, ...) → (G, ...)."""
    flat = values.reshape(len(values), -1)
    sums = np.zeros((n_groups, flat.shape[1]))
    np.add.at(sums, group, flat)
    counts = np.bincount(group, minlength=n_groups)
    return (sums / counts[:, None]).reshape((n_groups,) + values.shape[1:])


def pivot_tcp(T_base_tool: np.ndarray, group: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Tool tip p in the tool frame [m], the points X_g in the base frame, and the orientation spread.

    Raises:
        CalibrationError: if the orientations do not determine p (too little rotation, or
            rotation about one axis only).
    """
    R, t = T_base_tool[:, :3, :3], T_base_tool[:, :3, 3]
    A = R - group_means(R, group, n_groups)[group]
    b = -(t - group_means(t, group, n_groups)[group])
    A2, b2 = A.reshape(-1, 3), b.reshape(-1)
    s = np.linalg.svd(A2, compute_uv=False)
    dof = max(len(group) - n_groups, 1)
    spread = float(s[-1] / np.sqrt(dof))
    if spread < MIN_ROTATION_SPREAD:
        worst = "all samples share one orientation" if s[0] / np.sqrt(dof) < MIN_ROTATION_SPREAD else (
            "the tool was turned about one axis only"
        )
        raise CalibrationError(
            f"the tool tip (TCP) cannot be determined: {worst} (smallest orientation spread "
            f"{np.rad2deg(spread):.2f} deg). Record each point with the tool tilted at least "
            "±15 deg in two different directions, and spun about its axis."
        )
    p = np.linalg.lstsq(A2, b2, rcond=None)[0]
    X = group_means(R @ p + t, group, n_groups)
    return p, X, spread
