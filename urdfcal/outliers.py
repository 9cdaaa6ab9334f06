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

import numpy as np

from .cost import PivotProblem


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
HUBER = 2.0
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


def find_outliers(setup, objective, u: np.ndarray, max_iterations: int, alpha: float = ALPHA, rounds: int = 10):
    """Boolean mask (N,) of rejected samples and the robust solution (solver units), starting
    from a data-only solution ``u`` of ``objective``."""
    from .calibrate import ML_FTOL, _Objective, _solve

    ds, kin = setup.dataset, setup.kin
    n_link = 5 * setup.chain.n

    def norms_at(u, problem):
        phi = objective.phi(u)
        x, _ = kin.tips(phi[:n_link].reshape(-1, 5), phi[n_link:], jacobian=False)
        return np.linalg.norm(problem.offsets(x), axis=1)

    norms = norms_at(u, setup.problem)
    sigma = robust_sigma(norms)
    if sigma == 0.0 or norms.max() <= threshold(sigma, ds.n_samples, alpha):
        return np.zeros(ds.n_samples, dtype=bool), u
    weights = np.ones(ds.n_samples)
    for _ in range(rounds):
        new = np.minimum(1.0, HUBER * sigma / np.maximum(norms, 1e-300))
        problem = PivotProblem.from_dataset(ds, new)
        robust = _Objective(kin, problem, setup.base, setup.cols, setup.scales, setup.kinematic, 0.0, None, "robust", [])
        u = _solve(robust, u, max_iterations, ML_FTOL).x
        norms = norms_at(u, problem)
        sigma = robust_sigma(norms)
        done = np.max(np.abs(new - weights)) < 1e-3
        weights = new
        if done:
            break
    rejected = norms > threshold(sigma, ds.n_samples, alpha)
    kept = np.bincount(ds.group[~rejected], minlength=ds.n_points)
    return rejected | (kept[ds.group] < 2), u
