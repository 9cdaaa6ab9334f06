"""Leave-one-point-out cross-validation (method notes §14).

A point recorded with another tool, or a fixture that moved between touches of different
points, is a structured error: its rows agree with each other under a distorted arm, and the
fit bends the arm to them. Row-by-row screening cannot see it. So each point g is predicted from
the others: refit without g (warm start from the full fit, a few Levenberg–Marquardt steps of
the same objective — the prior, the compliance and any row weights included — with g's rows
weighted by ``LEFT_OUT_WEIGHT``, which removes them and the known distances that use them), then
test whether g's tips still meet within their noise:

    S_g = r_gᵀ C_g⁺ r_g,   C_g = σ̂²₋g · (centring of g's rows) + J_g Cov(u₋g) J_gᵀ

against χ²_{3(m_g−1)} at α/G (Bonferroni over the G points) — as σ̂²₋g is estimated, S_g/k
against F(k, dof₋g), k = 3(m_g − 1) (both degrees of freedom divided by the residuals' kurtosis
ratio κ when the touches are heavy-tailed, :func:`tail_factor`). r_g are g's centred tips at the
fit without it, J_g their Jacobian, Cov(u₋g) the posterior covariance of that fit (the
parameter uncertainty widens the test) and σ̂₋g its own noise level (a bad point must not widen
its own test). Each known distance gets the same test when another one carries the length scale
without it: d_ab predicted by the fit without it, z = (D − d̂)/sd against the normal α/n_d.

Arrays in, dataclasses out; lengths in m; solver units as in :mod:`urdfcal.fit.objective`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import field, replace

import numpy as np

from .._records import record
from . import checks
from .objective import FINAL_FTOL, Objective, PassCounter

ALPHA = 0.01
"""Probability that a clean session has any point (or distance) flagged (Bonferroni)."""

LEFT_OUT_WEIGHT = 1e-12
"""Row weight that leaves a point out while keeping the residual structure (its mean stays
defined; its rows and distances are scaled by √weight: nothing at double precision)."""

MODEL_ERROR = 1.0
"""Variance allowed for what the model does not describe, in units of the noise variance: a
point's scatter predicted by the others may be up to (1 + this)× the noise's before the test
counts it against the point. Real arms have small unmodelled effects that generalise less well
between points than the noise (the shipped real Panda recording: its two front_left sockets came
out at 1.04 and 1.17 of the pure-noise limit); a point touched with another tool 5 mm off is
tens of times beyond it."""

def tail_factor(r: np.ndarray) -> float:
    """κ ≥ 1: how much heavier than Gaussian the tails of the residuals ``r`` (any shape; one
    value per coordinate, zero mean) are, as the kurtosis ratio E[e⁴] / (3 E[e²]²).

    A sum of k squared residuals then varies κ times as much as χ²_k does, as χ²_{k/κ}·κ would
    (Box's correction): the test below compares S_g/k with F(k/κ, dof/κ). Gaussian rows give
    κ ≈ 1 and leave the test as it is; Student-t touches (ν = 3, even after the robust weights)
    give κ ≈ 1.5–3, where the plain F test named a good point in 3 of 8 simulated Panda sessions.
    """
    e2 = np.asarray(r, dtype=float).ravel() ** 2
    m2 = float(np.mean(e2)) if e2.size else 0.0
    return max(1.0, float(np.mean(e2 * e2)) / (3.0 * m2 * m2)) if m2 > 0 else 1.0


STRUCTURE_FACTOR = 2.5
"""A point fails only when its statistic exceeds this many times the F limit: the cross-validation
is for structured errors (a point touched with another tool or a moved fixture: 5 mm gives 4–30×
the limit on simulated UR5 and Panda sessions), not for how far the touch noise departs from the
Gaussian the F test assumes (Student-t touches, ν = 3, robustly weighted: up to 1.8×, which
dropped a good point in 3 of 8 simulated Panda sessions; real sockets come near 1.2×)."""


PASSES = 2
"""Kinematics passes per refit: two LM steps from the full fit (its residuals and Jacobian give
the first step without a pass; the fit without one point is a small move from the full one)."""

DISTANCE_Z = 3.29
"""Two-sided normal quantile at 0.1 %; with Bonferroni the limit is larger (see ``_normal_isf``)."""


@record(frozen=True)
class PointTest:
    """Point ``label``'s tips predicted by the fit without it.

    Attributes:
        samples: m_g.
        statistic: S_g (noise units, widened by the parameter uncertainty).
        dof: 3(m_g − 1).
        limit: ``STRUCTURE_FACTOR`` × the F quantile at α/G (see :func:`cross_validate`).
        rms: RMS distance [m] of its predicted tips to their mean.
        sigma: noise level [m] of the fit without it.
    """

    label: str
    samples: int
    statistic: float
    dof: int
    limit: float
    rms: float
    sigma: float

    @property
    def passed(self) -> bool:
        return self.statistic <= self.limit

    @property
    def excess(self) -> float:
        """statistic / limit (above 1: failed)."""
        return self.statistic / self.limit if self.limit > 0 else math.inf


@record(frozen=True)
class CrossValidation:
    """The leave-one-out tests of every point and (where testable) every known distance."""

    points: list[PointTest]
    distances: list[checks.DistanceTest] = field(default_factory=list)
    distance_limit: float = DISTANCE_Z

    @property
    def failed(self) -> list[PointTest]:
        return [t for t in self.points if not t.passed]

    @property
    def failed_distances(self) -> list[checks.DistanceTest]:
        return [t for t in self.distances if abs(t.z) > self.distance_limit]

    @property
    def worst(self) -> PointTest | None:
        """The failed point that disagrees most, if any."""
        return max(self.failed, key=lambda t: t.excess) if self.failed else None

    @property
    def agrees(self) -> bool:
        """Every point is predicted by the others, and there are enough to say so (three or more:
        with two, each is predicted from one point only)."""
        return len(self.points) >= 3 and not self.failed and not self.failed_distances


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (Numerical Recipes §6.4, Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (tiny if abs(d) < tiny else d)
    h = d
    for m in range(1, 10000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (tiny if abs(d) < tiny else d)
        c = 1.0 + aa / c
        c = tiny if abs(c) < tiny else c
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (tiny if abs(d) < tiny else d)
        c = 1.0 + aa / c
        c = tiny if abs(c) < tiny else c
        step = d * c
        h *= step
        if abs(step - 1.0) < 1e-15:
            break
    return h


def _beta_inc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def f_sf(f: float, d1: float, d2: float) -> float:
    """P(F > f) for F ~ F(d1, d2): I_{d2/(d2 + d1 f)}(d2/2, d1/2)."""
    if f <= 0.0:
        return 1.0
    return _beta_inc(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f))


def f_pdf(f: float, d1: float, d2: float) -> float:
    """Density of F(d1, d2) at f > 0."""
    if f <= 0.0:
        return 0.0
    log_beta = math.lgamma(0.5 * d1) + math.lgamma(0.5 * d2) - math.lgamma(0.5 * (d1 + d2))
    return math.exp(0.5 * d1 * math.log(d1 * f) + 0.5 * d2 * math.log(d2)
                    - 0.5 * (d1 + d2) * math.log(d1 * f + d2) - math.log(f) - log_beta)


@functools.lru_cache(maxsize=256)
def f_isf(p: float, d1: float, d2: float) -> float:
    """f with P(F(d1, d2) > f) = p, to 1e-12 relative (:func:`checks.invert_sf`; scipy is not on
    the calibration path; a limit needs no more digits than that). Kept by its arguments: the
    points of a session with as many samples each share their limit."""
    return checks.invert_sf(lambda f: f_sf(f, d1, d2), lambda f: f_pdf(f, d1, d2), p, 2.0, rtol=1e-12)


@functools.lru_cache(maxsize=64)
def _normal_isf(p: float) -> float:
    """z with P(|Z| > z) = p (bisection of erfc; scipy is not on the calibration path)."""
    lo, hi = 0.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.erfc(mid / math.sqrt(2.0)) > p else (lo, mid)
    return 0.5 * (lo + hi)


def _refit(objective: Objective, problem, u: np.ndarray, first: tuple[np.ndarray, np.ndarray], counter: PassCounter,
           passes: int):
    """A few LM steps of ``objective`` with ``problem`` from the full fit ``u`` (whose residuals
    and Jacobian for this problem are ``first``: no pass is spent on the start); the solve's
    status is not read, so it ends with its last pass."""
    trial = replace(objective, problem=problem, stage="crossval", counter=counter)
    return trial.solve(u, passes, FINAL_FTOL, first=first, stop_when_spent=True)


def _solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A⁻¹B for a symmetric positive (semi-)definite A (Cholesky; least squares if singular)."""
    A = 0.5 * (A + A.T)
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, B, rcond=None)[0]
    return np.linalg.solve(L.T, np.linalg.solve(L, B))


def point_statistic(r: np.ndarray, J: np.ndarray, w: np.ndarray, noise_var: float, H: np.ndarray) -> float:
    """S = rᵀ C⁻¹ r for one left-out point's centred, weighted tips ``r`` (3m,), their Jacobian
    ``J`` (3m, P), row weights ``w`` (m,), noise variance ``noise_var`` [m²] and the information
    ``H`` (P, P) of the fit without the point:

        C = noise_var · (N ⊗ I₃) + J H⁻¹ Jᵀ,   N = A Aᵀ + ν νᵀ,   A = D^½ (I − 1 aᵀ),  a = w/Σw,

    N the covariance of the centred, √w-weighted rows (D = diag w) with its one null direction
    per axis, ν = √w/‖√w‖, filled so that C can be inverted (r and J are orthogonal to it). N is
    D plus a rank-2 term, N = D + Q K Qᵀ with Q = [√w, w^{3/2}] and
    K = [[‖w‖²/s² + 1/s, −1/s], [−1/s, 0]] (s = Σw), so C is a diagonal plus a rank-(6 + P)
    term and Woodbury's identity gives S in O(m P²) instead of a dense (3m)³ solve (a point held
    for 1,200 encoder reads: a 3,600 × 3,600 factorisation per point).

    The weights are read as sampling weights (row variance w·σ²), so each row counts at its full
    residual, not as the precisions the t weights are (variance σ²/w) — deliberately. Read as
    precisions a row's contribution is bounded by its own residual (about ν + 3), and a structured
    error the weights absorb cannot fail the test: a fixture moved half-way through a point got
    ν = 2, eleven of its twelve rows below weight 0.3, S = 28 against a limit of 196, and a GOOD
    claim at 2.8 mm for a bound of 1.39 (S = 863 here, the point dropped). Over 768 simulated
    sessions with such mistakes (``scripts/structured_mistakes.py``, 17 Dec) the precision reading
    made 22 badly wrong claims (GOOD beyond half the nominal error, or beyond twice the bound)
    against 12, and a hybrid (precisions unless a point's mean weight is below half the others')
    15. The price, a point with two or more 1 mm mis-touches failing too (184 refusals of sessions
    an oracle calibrates, against 79 with the precision reading and 131 with the hybrid), is paid
    down by the caller: a failed point first loses its rows weighed as mis-touches and is tested
    again (``calibration.MISTOUCH_WEIGHT``)."""
    s = float(np.sum(w))
    u, b = np.sqrt(w), w ** 1.5
    K = np.array([[float(w @ w) / s**2 + 1.0 / s, -1.0 / s], [-1.0 / s, 0.0]])
    m, P = len(w), J.shape[1]
    axis = np.arange(3)
    U = np.zeros((3 * m, 6 + P))  # [Q | J]: Q = [√w, w^{3/2}] ⊗ I₃ (3m, 6), rows ordered (sample, axis) like r
    rows = (3 * np.arange(m)[:, None] + axis).ravel()
    U[rows, np.tile(axis, m)] = np.repeat(u, 3)
    U[rows, 3 + np.tile(axis, m)] = np.repeat(b, 3)
    U[:, 6:] = J
    d_inv = 1.0 / (noise_var * np.repeat(w, 3))
    NK = np.zeros((6, 6))  # noise_var · (K ⊗ I₃)
    for i in range(2):
        for j in range(2):
            NK[3 * i + axis, 3 * j + axis] = noise_var * K[i, j]
    inner = np.zeros((6 + P, 6 + P))
    inner[:6, :6] = np.linalg.inv(NK)
    inner[6:, 6:] = H
    inner += U.T @ (d_inv[:, None] * U)
    v = U.T @ (d_inv * r)
    return float(r @ (d_inv * r) - v @ np.linalg.solve(inner, v))


def _posterior_factor(jac: np.ndarray, n_data: int, s2: float, sigma: float) -> np.ndarray:
    """Information (solver units) of a fit whose data rows have noise s2 and whose prior rows
    (after ``n_data``) were weighted with ``sigma``; the prior's information is taken
    ``checks.PRIOR_DOUBT``² times smaller (as the verdict's bound does): where only the
    tolerances hold a direction, the test must not rest on them being exact."""
    Jd, Jp = jac[:n_data], jac[n_data:]
    H = Jd.T @ Jd / s2
    if len(Jp):
        H = H + Jp.T @ Jp / (sigma * checks.PRIOR_DOUBT) ** 2
    return H


def cross_validate(objective: Objective, u: np.ndarray, first: tuple[np.ndarray, np.ndarray], sigma: float, dof: float,
                   labels: list[str], counter: PassCounter | None = None, alpha: float = ALPHA,
                   passes: int = PASSES) -> CrossValidation:
    """Leave-one-point-out (and leave-one-distance-out) tests of the fit ``u`` of ``objective``.

    Args:
        objective: the final objective (prior, compliance and row weights as fitted).
        u: its solution (solver units); ``first``: its residuals and Jacobian there.
        sigma: the noise level the prior rows were weighted with [m] (the full fit's σ̂).
        dof: residual degrees of freedom of the full fit's data rows (3N + D − 3G − unknowns; effective
            when the rows are robustly weighted, see outliers.effective_dof).
        labels: point labels, in the problem's order.
        counter: kinematics passes are added to its count (its history is left alone).
        passes: kinematics passes per refit (each after a Gauss–Newton/LM step).
    """
    problem = objective.problem
    group, G = problem.group, problem.n_points
    N = len(group)
    n_tip = problem.n_tip_rows
    D = len(problem.pairs)
    n_data = n_tip + D
    r_full, J_full = first
    w0 = np.ones(N) if problem.row_weights is None else problem.row_weights**2
    private = PassCounter()
    floor = checks.SIGMA_FLOOR
    tests: list[PointTest] = []
    scale = math.sqrt(LEFT_OUT_WEIGHT)
    kappa = tail_factor(r_full[:n_tip])  # the (weighted) tip residuals of the full fit
    if G >= 2:
        for g in range(G):
            rows = np.flatnonzero(group == g)
            m = len(rows)
            weights = w0.copy()
            weights[rows] *= LEFT_OUT_WEIGHT
            reduced = problem.reweighted(weights)
            idx = (3 * rows[:, None] + np.arange(3)).reshape(-1)
            row_scale = np.ones(len(r_full))
            row_scale[idx] = scale  # the point means do not move: its rows only shrink
            if D:
                row_scale[n_tip:n_data] = reduced.pair_weights / problem.pair_weights
            sol = _refit(objective, reduced, u, (r_full * row_scale, J_full * row_scale[:, None]), private, passes)
            r_g, J_g = sol.fun[idx] / scale, sol.jac[idx] / scale
            others = np.ones(n_data, dtype=bool)
            others[idx] = False
            lost_pairs = np.flatnonzero(np.any(problem.pairs == g, axis=1)) if D else np.zeros(0, dtype=int)
            others[n_tip + lost_pairs] = False
            dof_g = dof - 3 * (m - 1) - len(lost_pairs)
            if dof_g <= 0:
                continue  # the others alone do not over-determine the fit: nothing to predict g with
            s2 = max(float(np.sum(sol.fun[:n_data][others] ** 2)) / dof_g, floor**2)
            H = _posterior_factor(sol.jac, n_data, s2, max(sigma, floor))
            w = w0[rows]
            S = point_statistic(r_g, J_g, w, s2 * (1.0 + MODEL_ERROR), H)
            k = 3 * (m - 1)
            rms = float(np.sqrt(np.sum(r_g**2) / max(np.sum(w), 1e-300)))
            # σ̂²₋g is itself estimated (dof_g): S/k follows F(k, dof_g), not χ²_k/k; heavy tails
            # widen both by κ (tail_factor)
            limit_g = STRUCTURE_FACTOR * k * f_isf(alpha / G, k / kappa, dof_g / kappa)
            tests.append(PointTest(labels[g], m, S, k, limit_g, rms, math.sqrt(s2)))
    distances: list[checks.DistanceTest] = []
    limit = _normal_isf(alpha / max(D, 1))
    if D >= 2:  # one distance alone carries the scale: it is tested against the nominal one elsewhere
        for k in range(D):
            keep = np.ones(D, dtype=bool)
            keep[k] = False
            reduced = replace(problem, pairs=problem.pairs[keep], lengths=problem.lengths[keep],
                              pair_weights=problem.pair_weights[keep])
            rows_kept = np.concatenate([np.arange(n_tip), n_tip + np.flatnonzero(keep), np.arange(n_data, len(r_full))])
            sol = _refit(objective, reduced, u, (r_full[rows_kept], J_full[rows_kept]), private, passes)
            n_red = n_data - 1
            s2 = max(float(np.sum(sol.fun[:n_red] ** 2)) / max(dof - 1, 1), floor**2)
            H = _posterior_factor(sol.jac, n_red, s2, max(sigma, floor))
            r_now, J_now = objective.data_rows(sol.x)
            a, b = problem.pairs[k]
            pw = problem.pair_weights[k]
            d_hat = float(r_now[n_tip + k] / pw + problem.lengths[k])
            grad = J_now[n_tip + k] / pw
            mean_var = s2 * (1.0 / problem.counts[a] + 1.0 / problem.counts[b])
            sd = math.sqrt(max(float(grad @ _solve_spd(H, grad)) + mean_var, 0.0))
            distances.append(checks.DistanceTest(labels[a], labels[b], float(problem.lengths[k]), d_hat, sd))
    if counter is not None:
        counter.passes += private.passes
    return CrossValidation(tests, distances, limit)


def others_text(labels: list[str], label: str, shown: int = 4) -> str:
    """The other points' labels in words ("p0, p1, p2"; "the 7 other points" when many)."""
    rest = [lab for lab in labels if lab != label]
    return ", ".join(rest) if len(rest) <= shown else f"the {len(rest)} other points"
