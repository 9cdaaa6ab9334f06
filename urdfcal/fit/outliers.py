"""Mis-touches: samples whose tip is far from their point's other touches.

A sample where the ball was not seated is millimetres off and drags its point's mean. After
the plain fit, the residual norms ‖x_j − x̄_g‖ are compared with a threshold from their own
robust scale (σ̂ = median / 1.538, the median of a χ₃ variable, and a Bonferroni χ²₃ quantile
at total false-alarm probability ``alpha``). If any row exceeds it, an iteratively re-weighted
fit (Huber weights on the sample's residual norm, weighted point means) removes the outliers'
pull, rows beyond the threshold are rejected, and the caller refits plainly on the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .objective import ML_FTOL, Objective


def chi2_3_survival(x: float) -> float:
    """P(X > x) for X ~ χ²₃: erfc(√(x/2)) + √(2x/π)·e^(−x/2) (closed form for 3 degrees of freedom)."""
    return math.erfc(math.sqrt(x / 2.0)) + math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)


def chi2_3_isf(p: float) -> float:
    """x with P(X > x) = p for X ~ χ²₃, by bisection of the (monotone) survival function.

    The calibration path does not import scipy (see :mod:`urdfcal.lm`); the tests compare this
    with ``scipy.stats.chi2``.
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"tail probability must be in (0, 1), got {p}")
    lo, hi = 0.0, 1.0
    while chi2_3_survival(hi) > p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if chi2_3_survival(mid) > p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def chi2_3_quantile(q: float) -> float:
    """x with P(X ≤ x) = q for X ~ χ²₃."""
    return chi2_3_isf(1.0 - q)


CHI3_MEDIAN = float(np.sqrt(chi2_3_quantile(0.5)))
ALPHA = 0.01
"""Probability that a clean session has any row rejected (Bonferroni over its rows)."""
HUBER = 2.0
"""Huber corner of the re-weighted fit, in robust scales."""
WEIGHT_TOLERANCE = 1e-3
"""Largest change of any Huber weight at which the re-weighting has converged."""
MIN_THRESHOLD = 1e-5
"""m: no row closer than this to its point is a mis-touch (noise-free data has residuals at
rounding level, whose robust scale would otherwise flag rows at random)."""


def robust_sigma(norms: np.ndarray) -> float:
    """Per-axis noise level [m] from 3-D residual norms, insensitive to a minority of outliers."""
    n = len(norms)
    middle = np.partition(norms, [(n - 1) // 2, n // 2])  # the median without np.median's numpy.ma import
    return float(0.5 * (middle[(n - 1) // 2] + middle[n // 2]) / CHI3_MEDIAN)


def threshold(sigma: float, n_samples: int, alpha: float = ALPHA) -> float:
    """Residual norm [m] that an inlier exceeds with probability alpha / N (at least MIN_THRESHOLD)."""
    return max(float(sigma * np.sqrt(chi2_3_isf(alpha / max(n_samples, 1)))), MIN_THRESHOLD)


@dataclass(frozen=True)
class Outliers:
    """Rows rejected after the fit (N,), the robust solution (solver units), each row's distance
    [m] to its point's (weighted) mean there, and the rejection threshold [m]."""

    rejected: np.ndarray
    u: np.ndarray
    distances: np.ndarray
    threshold: float


def find_outliers(objective: Objective, u: np.ndarray, max_passes: int, alpha: float = ALPHA, rounds: int = 10) -> Outliers:
    """Mis-touches after a data-only fit ``u`` of ``objective`` (unweighted problem).

    Returns the rejected rows, the robust solution (solver units) and each row's distance to its
    point at that solution, with the threshold used. The robust stages' passes are counted in
    ``objective.counter`` under the stage name ``robust``.
    """
    problem, group, n_points = objective.problem, objective.problem.group, objective.problem.n_points
    n = len(group)

    def norms_at(u, problem):
        return np.linalg.norm(problem.offsets(objective.tips(u)), axis=1)

    norms = norms_at(u, problem)
    sigma = robust_sigma(norms)
    limit = threshold(sigma, n, alpha)
    if sigma == 0.0 or norms.max() <= limit:
        return Outliers(np.zeros(n, dtype=bool), u, norms, limit)
    weights = np.ones(n)
    for _ in range(rounds):
        new = np.minimum(1.0, HUBER * sigma / np.maximum(norms, 1e-300))
        problem = objective.problem.reweighted(new)
        robust = replace(objective, problem=problem, prior_weight=0.0, stage="robust")
        u = robust.solve(u, max_passes, ML_FTOL).x
        norms = norms_at(u, problem)
        sigma = robust_sigma(norms)
        done = np.max(np.abs(new - weights)) < WEIGHT_TOLERANCE
        weights = new
        if done:
            break
    limit = threshold(sigma, n, alpha)
    rejected = norms > limit
    kept = np.bincount(group[~rejected], minlength=n_points)
    return Outliers(rejected | (kept[group] < 2), u, norms, limit)
