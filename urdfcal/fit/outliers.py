"""Moderate residuals get robust weights; only gross ones are rejected (method notes §7, §16).

Real touch noise is heavy-tailed: a ball pressed into a socket at an extreme pose seats a little
differently, so rows 3–6 noise levels from their point are common and carry information, while a
true mis-touch (a socket missed) is millimetres off. After the data-only fit:

1. **Is the noise heavy-tailed?** On the plain fit's residual norms r_j (each row's distance to
   its point's mean) the likelihood of isotropic multivariate Student-t noise, each ν of
   ``DF_GRID`` with its maximum-likelihood scale (EM), is compared with the Gaussian's; a t must
   win by Schwarz's ½ ln N for its extra parameter (:func:`t_profile`). When the Gaussian wins
   (most clean sessions) the fit is left exactly as it is (weights 1).
2. **M-estimator.** Otherwise an iteratively re-weighted fit (IRLS) with that ν held: each row
   gets the t weight w = 1/(1 + r²/(ν s²)) (the EM weight (ν + 3)/(ν + r²/s²) scaled to 1 at
   r = 0), the t-scale s re-estimated by EM at every round (s² = Σ w_EM r² / 3N), and weighted
   point means: the maximum-likelihood fit under the model. This needs no row beyond a Gaussian
   limit: on Student-t sessions part of its gain comes from rows 2–4 noise levels out, which no
   Gaussian test flags (a fit absorbs part of a row's error into the parameters). ν is not
   chosen again on the weighted fit's residuals: there it drifts down (the weights tighten the
   core, the tail looks heavier: 4, 2, 1.5 on a ν = 3 Panda session) and the rounds never
   converge. ``loss="cauchy"`` (the former default: Cauchy weights, c for 95 % Gaussian
   efficiency, scale from the median of the norms, run only when some row is beyond a
   Bonferroni χ²₃ limit at false-alarm ``ALPHA``) and ``"tukey"`` remain. √w multiplies the
   row's residual and Jacobian rows, so the later stages (MAP, uncertainty) fit the same
   weighted problem.
3. **Gross limit.** Rows beyond the norm that a row of a heavy-tailed noise model exceeds with
   probability ``ALPHA`` / N are rejected: multivariate Student-t touch noise with ``GROSS_DF``
   degrees of freedom, its scale from the median of the norms (:func:`gross_limit`). With N = 48
   rows that is 17.7 Gaussian noise levels (1.8 mm at 0.1 mm noise), so a 5 mm mis-touch is
   named and a 1 mm one only down-weighted.
4. **Model error is not a mis-touch** (:func:`depth_structure`). A ball that is not seated sits
   off its socket in any direction but *into* the fixture; noise and mis-touches have no
   preferred direction. When the rows the t weights push down (below ``DEPTH_WEIGHT``) lie along
   their point's approach axis (the mean direction from the tip back to the tool frame) far more
   than isotropic rows do, and on both sides of the socket, they are one depth error shared by
   many touches (tool length, the arm yielding to the pressing force, seating depth), which a
   held-out placement needs: the stage then keeps every row at weight 1 (rows beyond the gross
   limit are still rejected) and says why. Measured on the real recordings: the panda_7 ``front``
   placement's 24 such rows give z = +6.0 (half of them inward; down-weighting them cost 20 % held
   out), panda_2's two front placements +1.3 (two lifted balls and isotropic rows, kept), and
   simulated Student-t and mis-touch sessions −1.5…+0.5.
5. **Effective sample count.** The noise level that weighs the prior and scales the covariance
   is Huber's sandwich estimate for the M-estimator expressed as a weighted least-squares one:
   σ_eff² (J_wᵀJ_w)⁻¹ ≈ s² E[w²R²/3] / E[w + w′R/3]² (JᵀJ)⁻¹, R = r/s, c = √ν for the t
   weights. The caller divides the weighted cost by :attr:`RobustWeights.effective_dof`, which
   is the plain degrees of freedom for unit weights. (Counting the t weights as relative
   precisions instead, σ² = Σ w r² / (dof · mean w), made the noise level larger by
   1/√mean w: UR5 heavy-tailed sessions gained 5-8 % from the stronger prior, but a 1 mm slip
   on the real panda_2 distance passed the distance test.)
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from .._records import record
from . import lm
from .objective import Objective


def chi2_3_survival(x: float) -> float:
    """P(X > x) for X ~ χ²₃: erfc(√(x/2)) + √(2x/π)·e^(−x/2) (closed form for 3 degrees of freedom)."""
    return math.erfc(math.sqrt(x / 2.0)) + math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)


def chi2_3_isf(p: float) -> float:
    """x with P(X > x) = p for X ~ χ²₃, by bisection of the (monotone) survival function.

    The calibration path does not import scipy (see :mod:`urdfcal.fit.lm`); the tests compare this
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
"""Probability that a clean session has any row re-weighted (the Gaussian gate), and that a
session of the heavy-tailed model has any row rejected (the gross limit); Bonferroni over rows."""
CAUCHY_C = 2.6656
"""Cauchy constant (in noise scales per axis) for 95 % efficiency on 3-D Gaussian rows:
(E[w + w′R/3])² / E[w²R²/3] = 0.95 for R ~ χ₃ (2.385 is the 1-D value)."""
TUKEY_C = 5.4902
"""Tukey biweight constant for 95 % efficiency on 3-D Gaussian rows (4.685 in 1-D)."""
GROSS_DF = 4.0
"""Degrees of freedom of the heavy-tailed (multivariate Student-t) touch-noise model whose tail
sets the gross limit: the middle of ν = 3–5. The limit is then 17.7 Gaussian noise levels for
48 rows, 22.3 for 120 (1.8 and 2.2 mm at 0.1 mm noise), so a 5 mm mis-touch is named up to a
noise level of 0.22 mm per axis on 120 rows; ν = 3 would allow 35 levels for 48 rows."""
T_DF = GROSS_DF
"""Default degrees of freedom of :func:`t_weights` and :func:`t_scale` (``robust_fit`` chooses ν
by likelihood unless given one). Always applied, ν = 4 cost 10 % on clean sessions (Gaussian
efficiency 0.885 per row; 0.850 at ν = 3, 0.909 at 5)."""
T_C = math.sqrt(T_DF)
"""The t weights as Cauchy weights: 1/(1 + (r/(c·s))²) with c = √ν in units of the t-scale s."""
DF_GRID = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0, 15.0, 20.0, 30.0, 50.0, 100.0)
"""Degrees of freedom among which ``robust_fit(nu=None)`` chooses by likelihood (with the Gaussian)."""
DF_ROUNDS = 1
"""Re-weighting rounds at which ``robust_fit(nu=None)`` chooses ν (the first: the plain fit's
residuals); later rounds hold it (module docstring, item 2)."""
MIN_RESIDUAL_SHARE = 2.0 / 3.0
"""The Student-t stage chooses a tail only when the plain fit's noise degrees of freedom are at
least this share of the 3N residuals (4 × 12 sessions: 0.75–0.78; 2 × 10: 0.50–0.57); below it
the gated Cauchy stage runs instead. With fewer rows per unknown each row keeps on average less
than 2/3 of its noise, unevenly (its leverage), and that alone makes Gaussian residuals look
heavy-tailed: on a clean 2 × 10 UR5 session (``accuracy.py --short`` seed 8) a t with ν = 3 was
chosen, its re-weighted fit absorbed its high-weight rows, the noise level fell to 0.010 mm
(true 0.1) and the cross-validation refused the session. The plain fit alone is no answer
either: it absorbs a gross row (a 20 mm glitch left every residual mm-sized), which the gated
stage's re-weighting reveals and the gross limit names."""
SCALE_ROUNDS = 200
"""Most EM rounds for the t-scale (each is arithmetic on the N norms)."""
WEIGHT_TOLERANCE = 1e-3
"""Largest change of any weight at which the re-weighting has converged."""
ROUNDS = 20
"""Most re-weighting rounds (each a short data-only LM solve)."""
MIN_THRESHOLD = 1e-5
"""m: no row closer than this to its point is re-weighted or rejected (noise-free data has
residuals at rounding level, whose robust scale would otherwise flag rows at random)."""


def robust_sigma(norms: np.ndarray) -> float:
    """Per-axis noise level [m] from 3-D residual norms (N,), insensitive to a minority of
    outliers: their median over that of a χ₃ variable (the MAD about zero of the norms)."""
    return _median(norms) / CHI3_MEDIAN


def t_scale(norms: np.ndarray, nu: float = T_DF) -> float:
    """Maximum-likelihood scale s [m per axis] of 3-D multivariate Student-t residuals (ν = ``nu``)
    with norms ``norms`` (N,) [m], by EM: s² ← Σ w r² / 3N with w = (ν + 3)/(ν + r²/s²), from the
    median-based scale (0 for all-zero norms). A fixed point of the t likelihood in s."""
    r2 = np.asarray(norms, dtype=float) ** 2
    s2 = robust_sigma(np.asarray(norms, dtype=float)) ** 2
    if s2 <= 0.0:
        s2 = float(np.mean(r2)) / 3.0
    if s2 <= 0.0:
        return 0.0
    for _ in range(SCALE_ROUNDS):
        new = float(np.sum((nu + 3.0) / (nu + r2 / s2) * r2)) / (3.0 * len(r2))
        if abs(new - s2) <= 1e-12 * s2:
            return math.sqrt(new)
        s2 = new
    return math.sqrt(s2)


def t_log_likelihood(norms: np.ndarray, scale: float, nu: float) -> float:
    """Log-likelihood of 3-D residuals with norms ``norms`` (N,) [m] under isotropic multivariate
    Student-t noise (ν = ``nu``, per-axis scale ``scale`` [m]); ν = inf: Gaussian."""
    r2 = np.asarray(norms, dtype=float) ** 2 / scale**2
    n = len(r2)
    if math.isinf(nu):
        return float(-n * (1.5 * math.log(2.0 * math.pi) + 3.0 * math.log(scale)) - 0.5 * np.sum(r2))
    const = math.lgamma((nu + 3.0) / 2.0) - math.lgamma(nu / 2.0) - 1.5 * math.log(nu * math.pi) - 3.0 * math.log(scale)
    return float(n * const - (nu + 3.0) / 2.0 * np.sum(np.log1p(r2 / nu)))


def t_profile(norms: np.ndarray, grid: tuple[float, ...] = DF_GRID,
              penalty: float | None = None) -> tuple[float, float]:
    """(ν, s): the degrees of freedom in ``grid`` or the Gaussian (ν = inf) and the scale [m per
    axis] of largest likelihood for residual norms ``norms`` (N,) [m]; s by EM (:func:`t_scale`).
    A t must beat the Gaussian by ``penalty`` in log-likelihood; the default is Schwarz's price
    ½ ln N of its one more parameter ν (Akaike's 1 let 2 × 10 sessions of ``accuracy.py --short``
    choose a t by chance: a Panda seed at 2.96 mm instead of 2.21; 3 gave the heavy-tailed gain
    back)."""
    penalty = 0.5 * math.log(len(norms)) if penalty is None else penalty
    r2 = np.asarray(norms, dtype=float) ** 2
    gauss = math.sqrt(float(np.mean(r2)) / 3.0)
    if gauss <= 0.0:
        return math.inf, 0.0
    best = (t_log_likelihood(norms, gauss, math.inf) + penalty, math.inf, gauss)  # the t pays for ν
    for nu in grid:
        s = t_scale(norms, nu)
        if s > 0.0:
            ll = t_log_likelihood(norms, s, nu)
            if ll > best[0]:
                best = (ll, nu, s)
    return best[1], best[2]


def _median(v: np.ndarray) -> float:
    n = len(v)
    middle = np.partition(v, [(n - 1) // 2, n // 2])  # the median without np.median's numpy.ma import
    return float(0.5 * (middle[(n - 1) // 2] + middle[n // 2]))


def threshold(sigma: float, n_samples: int, alpha: float = ALPHA) -> float:
    """Residual norm [m] that a Gaussian inlier exceeds with probability alpha / N (at least
    MIN_THRESHOLD): the gate of the robust stage."""
    return max(float(sigma * np.sqrt(chi2_3_isf(alpha / max(n_samples, 1)))), MIN_THRESHOLD)


def cauchy_weights(norms: np.ndarray, scale: float, c: float = CAUCHY_C) -> np.ndarray:
    """Cauchy IRLS weights w = 1/(1 + (r/(c·s))²) of residual norms ``norms`` (N,) [m] at noise
    scale ``scale`` [m per axis]."""
    return 1.0 / (1.0 + (np.asarray(norms) / (c * scale)) ** 2)


def tukey_weights(norms: np.ndarray, scale: float, c: float = TUKEY_C) -> np.ndarray:
    """Tukey biweight IRLS weights w = (1 − (r/(c·s))²)² for r < c·s, else 0."""
    z = np.asarray(norms) / (c * scale)
    return np.where(z < 1.0, (1.0 - z**2) ** 2, 0.0)


def t_weights(norms: np.ndarray, scale: float, nu: float = T_DF) -> np.ndarray:
    """Student-t IRLS weights w = 1/(1 + r²/(ν s²)) of residual norms ``norms`` (N,) [m] at t-scale
    ``scale`` [m per axis]: the EM weights (ν + 3)/(ν + r²/s²) of the 3-D t likelihood, scaled
    to 1 at r = 0 (the Cauchy form with c = √ν)."""
    return cauchy_weights(norms, scale, math.sqrt(nu))


def _weight_slope(loss: str, norms: np.ndarray, scale: float, c: float | None = None) -> np.ndarray:
    """dw/dR at R = r/s (per row), for the sandwich's derivative term (``c``: the loss constant,
    default ``CONSTANTS[loss]``)."""
    R = np.asarray(norms) / scale
    c = CONSTANTS[loss] if c is None else c
    if loss in ("cauchy", "t"):
        return -2.0 * R / c**2 / (1.0 + (R / c) ** 2) ** 2
    z = R / c
    return np.where(z < 1.0, -4.0 * R / c**2 * (1.0 - z**2), 0.0)


LOSSES = {"t": t_weights, "cauchy": cauchy_weights, "tukey": tukey_weights}
CONSTANTS = {"t": T_C, "cauchy": CAUCHY_C, "tukey": TUKEY_C}
SCALES = {"t": t_scale, "cauchy": robust_sigma, "tukey": robust_sigma}
"""Per loss: its weight function, its constant c [scales] and the scale estimate it uses."""
GATED = ("cauchy", "tukey")
"""Losses that re-weight only when some row is beyond the Gaussian gate (the t likelihood runs
on every session with noise)."""


@functools.cache
def _gauss_legendre(order: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [−1, 1] by Golub–Welsch: the eigenvalues of the
    Jacobi matrix of the Legendre recurrence (off-diagonal k/√(4k² − 1)) and 2× the squared
    first components of its eigenvectors (numpy.polynomial's ``leggauss`` costs a 3–4 ms import
    in every calibrate process)."""
    k = np.arange(1, order)
    off = k / np.sqrt(4.0 * k * k - 1.0)
    nodes, vectors = np.linalg.eigh(np.diag(off, 1) + np.diag(off, -1))
    return nodes, 2.0 * vectors[0] ** 2


def t3_norm_survival(x: float, nu: float) -> float:
    """P(‖t‖ > x) for t a 3-D multivariate Student-t vector with ν degrees of freedom and unit
    scale (‖t‖²/3 ~ F(3, ν)).

    With U = ‖t‖²/(ν + ‖t‖²) ~ Beta(3/2, ν/2) and 1 − U = s^(2/ν) the tail integral is smooth:
    P = (2/ν) / B(3/2, ν/2) · ∫₀^S √(1 − s^(2/ν)) ds, S = (ν/(ν + x²))^(ν/2); 64-node
    Gauss–Legendre (the tests compare with ``scipy.stats.f``).
    """
    if x <= 0.0:
        return 1.0
    S = (nu / (nu + x * x)) ** (nu / 2.0)
    nodes, weights = _gauss_legendre()
    s = 0.5 * S * (nodes + 1.0)
    integral = 0.5 * S * float(weights @ np.sqrt(np.clip(1.0 - s ** (2.0 / nu), 0.0, None)))
    log_beta = math.lgamma(1.5) + math.lgamma(nu / 2.0) - math.lgamma(1.5 + nu / 2.0)
    return min(1.0, 2.0 / nu * integral / math.exp(log_beta))


@functools.lru_cache(maxsize=64)
def t3_norm_isf(p: float, nu: float) -> float:
    """x with P(‖t‖ > x) = p for the 3-D Student-t norm of :func:`t3_norm_survival` (kept per
    (p, ν): a bisection of tail integrals, asked for the same few values by every fit).

    At most 100 halvings; once the bracket is two neighbouring floats (after ~55) a halving
    leaves it as it is, and so would every one after it: the loop stops there, with the same
    bracket (half the tail integrals of a cold process, ~2 ms)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"tail probability must be in (0, 1), got {p}")
    lo, hi = 0.0, 1.0
    while t3_norm_survival(hi, nu) > p:
        lo, hi = hi, 2.0 * hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if t3_norm_survival(mid, nu) > p:
            if mid == lo:
                break
            lo = mid
        else:
            if mid == hi:
                break
            hi = mid
    return 0.5 * (lo + hi)


def gross_limit(norms: np.ndarray, alpha: float = ALPHA, nu: float = GROSS_DF) -> float:
    """Residual norm [m] beyond which a row is a gross error: the norm that a row of
    multivariate Student-t noise (ν = ``nu``) exceeds with probability alpha / N, its scale
    taken from the median of ``norms`` (N,) under that same model (at least MIN_THRESHOLD)."""
    n = len(norms)
    scale = _median(norms) / t3_norm_isf(0.5, nu)
    return max(scale * t3_norm_isf(alpha / max(n, 1), nu), MIN_THRESHOLD)


DEPTH_WEIGHT = 0.5
"""Rows the t weights put below this are the ones :func:`depth_structure` examines (the rows the
summary lists as down-weighted)."""
DEPTH_Z = 3.09
"""One-sided limit (α = 0.001) on the z score of those rows' mean squared cosine with their
approach axis against the isotropic 1/3 (variance 4/45 per row): beyond it they lie along the
axis."""
DEPTH_MIN_ROWS = 5
"""Fewer down-weighted rows than this are never read as a depth error (mis-touches are few)."""
DEPTH_INWARD = 0.25
"""At least this share of those rows must point into the fixture: rows all outward along the axis
are balls lifted out of their sockets, i.e. mis-touches."""


@record(frozen=True)
class DepthStructure:
    """Where the down-weighted rows of a robust fit point (:func:`depth_structure`).

    Attributes:
        rows: number of rows with weight below ``DEPTH_WEIGHT``.
        cos2: their mean squared cosine with their point's approach axis (1/3 for isotropic rows).
        z: (cos2 − 1/3) / √(4/45 / rows), the one-sided score against isotropic rows.
        inward: share of them pointing into the fixture (against the approach axis).
    """

    rows: int
    cos2: float
    z: float
    inward: float

    @property
    def found(self) -> bool:
        """Whether the rows are a depth error shared by many touches rather than mis-touches."""
        return self.rows >= DEPTH_MIN_ROWS and self.z > DEPTH_Z and self.inward >= DEPTH_INWARD

    def note(self) -> str:
        return (f"robust weights not used: the {self.rows} rows they would push down lie along their socket's "
                f"approach axis (mean cos² {self.cos2:.2f} against 1/3 for mis-touches and noise, z = {self.z:+.1f}), "
                f"{self.inward * 100:.0f}% of them into the fixture, where no mis-touch goes: a depth error shared by "
                "many touches (tool length, the arm yielding to the pressing force), kept at full weight")


def approach_axes(tool_origins: np.ndarray, tips: np.ndarray, group: np.ndarray, n_points: int) -> np.ndarray:
    """(N, 3) unit approach axis of each row's point [base frame]: the mean over the point's rows
    of the unit direction from the tip to the tool frame origin (both (N, 3) [m]); pointing out of
    the socket, towards the arm."""
    d = np.asarray(tool_origins, dtype=float) - np.asarray(tips, dtype=float)
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    mean = np.zeros((n_points, 3))
    np.add.at(mean, group, d)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-12)
    return mean[group]


def depth_structure(offsets: np.ndarray, axes: np.ndarray, weights: np.ndarray) -> DepthStructure:
    """Direction test of the rows a robust fit down-weights: ``offsets`` (N, 3) [m] each row's tip
    minus its point's mean, ``axes`` (N, 3) unit approach axes (:func:`approach_axes`),
    ``weights`` (N,) the robust weights. For isotropic rows (noise, mis-touches in any direction)
    the squared cosine with a fixed axis has mean 1/3 and variance 4/45."""
    low = np.asarray(weights) < DEPTH_WEIGHT
    k = int(low.sum())
    if k == 0:
        return DepthStructure(0, 1.0 / 3.0, 0.0, 0.0)
    e = np.asarray(offsets, dtype=float)[low]
    along = np.sum(e * np.asarray(axes)[low], axis=1)
    norms = np.linalg.norm(e, axis=1)
    cos = np.where(norms > 0, along / np.where(norms > 0, norms, 1.0), 0.0)
    cos2 = float(np.mean(cos**2))
    return DepthStructure(k, cos2, (cos2 - 1.0 / 3.0) / math.sqrt(4.0 / 45.0 / k), float(np.mean(cos < 0)))


@record(frozen=True)
class RobustWeights:
    """What the robust stage did to the rows it was given (N of them).

    Attributes:
        loss: ``"t"`` (Student-t likelihood, the default), ``"cauchy"`` or ``"tukey"``.
        c: the loss constant [noise scales] (√ν for ``"t"``; 0 when its likelihood chose the Gaussian).
        weights: (N,) final IRLS weights in [0, 1] (all 1 when the stage did not run).
        distances: (N,) each row's distance [m] to its point's (weighted) mean at the robust
            solution.
        scale: robust noise scale s [m per axis] (the t-scale by EM for ``"t"``, else from the
            median of the norms).
        gate: residual norm [m] that some row had to exceed for re-weighting: the Gaussian limit
            for the gated losses, ``MIN_THRESHOLD`` for ``"t"`` (any session with noise).
        limit: gross limit [m] (heavy-tailed model); rows beyond it are ``rejected``.
        rejected: (N,) rows beyond the gross limit (plus rows of points left with < 2).
        reweighted: whether the IRLS ran (some row beyond the gate).
        effective_dof: degrees of freedom that turn the weighted sum of squares into σ_eff²
            (equal to the plain ``dof`` for unit weights).
        depth: the direction test of the rows the t weights pushed down (None when the IRLS did
            not run); when it ``found`` a depth error the weights were not used (all 1,
            ``reweighted`` False).
    """

    loss: str
    c: float
    weights: np.ndarray
    distances: np.ndarray
    scale: float
    gate: float
    limit: float
    rejected: np.ndarray
    reweighted: bool
    effective_dof: float
    depth: DepthStructure | None = None

    @property
    def effective_samples(self) -> float:
        """Σ w: the number of rows the weighted fit counts."""
        return float(self.weights.sum())


def effective_dof(loss: str, weights: np.ndarray, distances: np.ndarray, scale: float, dof: float,
                  c: float | None = None) -> float:
    """Degrees of freedom d with Σ w r² / d = σ_eff², the M-estimator's sandwich noise level
    N · Σw · Σw²r² / (Σ(w + w′R/3))² / dof over the N rows (module docstring, item 3), so
    d = dof · Σwr² · (Σ(w + w′R/3))² / (N · Σw · Σw²r²); ``dof`` for w ≡ 1. ``c`` is the loss
    constant (default ``CONSTANTS[loss]``; √ν for ``"t"``)."""
    w = np.asarray(weights, dtype=float)
    r2 = np.asarray(distances, dtype=float) ** 2
    if scale <= 0 or np.all(w == 1.0):
        return float(dof)
    R = np.asarray(distances) / scale
    a = float(np.sum(w + _weight_slope(loss, distances, scale, c) * R / 3.0))
    wr2, w2r2 = float(np.sum(w * r2)), float(np.sum(w * w * r2))
    if a <= 0 or w2r2 <= 0:
        return float(dof)
    return float(dof * wr2 * a * a / (len(w) * float(np.sum(w)) * w2r2))


def robust_fit(objective: Objective, solution: lm.LeastSquaresResult, max_passes: int, ftol: float, dof: float,
               loss: str = "t", alpha: float = ALPHA, nu: float | None = None,
               known_scale: float | None = None) -> tuple[RobustWeights, Objective, lm.LeastSquaresResult]:
    """The robust stage after a data-only fit ``solution`` of ``objective`` (unweighted problem).

    Returns the weights and limits, the weighted objective (stage ``robust``; ``objective``
    itself when the stage does not run: noise-free rows, rows the likelihood finds Gaussian, or
    a gated loss with no row beyond the Gaussian limit) and its data-only solution, whose cost
    over ``RobustWeights.effective_dof`` is the noise level. ``dof`` is the plain degrees of
    freedom (3N + distances − 3G − unknowns). The passes are counted in ``objective.counter``.
    ``nu`` fixes the t weights' degrees of freedom (None: chosen by likelihood on the plain fit's
    residuals, :func:`t_profile`, then held) and ``known_scale`` [m per axis] gives a known t-scale instead of the EM
    one (``loss="t"`` only; scripts/heavy_tails.py gives the true ones for its ideal column).
    """
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {sorted(LOSSES)}, got {loss!r}")
    problem, group, n_points = objective.problem, objective.problem.group, objective.problem.n_points
    n = len(group)

    def norms_at(u, problem):
        return np.linalg.norm(problem.offsets(objective.tips(u)), axis=1)

    chosen: list[float] = []  # the t degrees of freedom chosen at each round

    def weigh(norms) -> tuple[np.ndarray, float, float]:
        """(weights, scale, c) at residual norms ``norms``."""
        if loss != "t":
            sigma = robust_sigma(norms)
            return LOSSES[loss](norms, max(sigma, MIN_THRESHOLD / CONSTANTS[loss])), sigma, CONSTANTS[loss]
        if nu is not None:
            df = nu
        elif len(chosen) < DF_ROUNDS:
            df = t_profile(norms)[0]
        else:
            df = chosen[-1]  # held: a choice flipping between neighbours of the grid would never converge
        chosen.append(df)
        scale = t_scale(norms, df) if not math.isinf(df) else math.sqrt(float(np.mean(norms**2)) / 3.0)
        if known_scale is not None:
            scale = float(known_scale)
        if math.isinf(df):
            return np.ones(n), scale, 0.0  # c = 0: the likelihood chose the Gaussian
        return t_weights(norms, max(scale, MIN_THRESHOLD), df), scale, math.sqrt(df)

    u = solution.x
    norms = norms_at(u, problem)
    if loss == "t" and nu is None and dof < MIN_RESIDUAL_SHARE * 3 * n:
        # too few rows per unknown to tell a heavy tail from the fit's uneven shrinking of the rows:
        # the former gated Cauchy stage, which re-weights only when some row is beyond the Gaussian
        # limit (a gross row the plain fit absorbed shows only once the others are re-weighted)
        loss = "cauchy"
    first, sigma, c = weigh(norms)
    gate = threshold(robust_sigma(norms), n, alpha) if loss in GATED else MIN_THRESHOLD
    if sigma == 0.0 or norms.max() <= gate or np.all(first == 1.0):
        ones = np.ones(n)
        return (RobustWeights(loss, c, ones, norms, sigma, gate, gross_limit(norms, alpha), np.zeros(n, dtype=bool),
                              False, float(dof)), objective, solution)
    weights = np.ones(n)
    robust, sol = objective, solution
    new = first
    for _ in range(ROUNDS):
        new = np.where(norms > MIN_THRESHOLD, new, 1.0)
        kept = np.bincount(group, weights=new, minlength=n_points)
        new = np.where(kept[group] > 0, new, 1.0)  # a point whose every row redescends to 0 keeps them
        robust = replace(objective, problem=problem.reweighted(new), prior_weight=0.0, stage="robust")
        sol = robust.solve(u, max_passes, ftol)
        u = sol.x
        norms = norms_at(u, robust.problem)
        done = np.max(np.abs(new - weights)) < WEIGHT_TOLERANCE
        weights = new
        if done:
            break
        new, sigma, c = weigh(norms)
    if loss != "t":
        sigma = robust_sigma(norms)  # the scale at the final norms, as the weights' convergence test saw them
    limit = gross_limit(norms, alpha)
    rejected = norms > limit
    kept_rows = np.bincount(group[~rejected], minlength=n_points)
    rejected = rejected | (kept_rows[group] < 2)
    params, _ = robust.split(u)
    tips = robust.tips(u)
    depth = depth_structure(robust.problem.offsets(tips), approach_axes(
        robust.kin.tool_poses(params)[:, :3, 3], tips, group, n_points), weights)
    if depth.found:  # model error along the approach axis, not mis-touches: the plain fit stands
        return (RobustWeights(loss, c, np.ones(n), norms_at(solution.x, problem), sigma, gate, limit, rejected, False,
                              float(dof), depth), objective, solution)
    eff = effective_dof(loss, weights, norms, sigma, dof, c if c > 0 else None)
    return RobustWeights(loss, c, weights, norms, sigma, gate, limit, rejected, True, eff, depth), robust, sol
