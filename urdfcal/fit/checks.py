"""Checks that keep a calibration honest: every given number against the data, every solution
against the nominal arm, and the final result against the nominal model it replaces.

A calibration is a claim about a real robot. Each check here either passes, or names what is
wrong and how to fix it (the caller raises or reports). All functions are arrays in, values out;
lengths in m, angles in rad, solver units as in :mod:`urdfcal.fit.objective`.

- :func:`distance_at_nominal`: a known distance must agree with the nominal model's distance
  between the two points' (screened) centres to within the nominal model's few-millimetre error;
  a factor of 1000 is a unit mistake.
- :func:`implausible_change`: the fitted parameters must stay a plausible perturbation of nominal
  (bounds ``MAX_LENGTH_CHANGE`` / ``MAX_ANGLE_CHANGE``); the pivot criterion has degenerate
  zero-scatter solutions far from it (method notes §10).
- :func:`prior_test`: the stated tolerances must not contradict the data: the misfit the prior
  would force on the data, in noise units, must stay below the ``PRIOR_TEST_ALPHA`` quantile of
  χ²_P (see the function).
- :func:`scale_test` / :func:`distance_tests`: one known distance against the scale the nominal
  link lengths imply; several, each against the others (leave-one-out); a tape-measure slip
  contradicts the arm's own scale.
- workspace accuracy (:func:`projected_rms`, :func:`aligned_rms`): expected tool-tip error over
  random configurations within the limits, base frame aligned, of the calibrated model
  (posterior covariance) against the nominal one's (the correction the fit made there).
- :func:`posterior_covariance`: the identified parameters' posterior covariance, as the report gives it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._records import record
from .tolerances import whitening

MAX_LENGTH_CHANGE = 0.05
"""m: largest change of a DH length (d, a) or of the tool tip from its pivot estimate that is
still a plausible correction of a URDF; beyond it the fit found a degenerate model."""

MAX_ANGLE_CHANGE = np.deg2rad(10.0)
"""rad: largest change of a DH angle (θ offset, α, β) that is still a plausible correction."""

MIN_KNOWN_DISTANCE = 0.01
"""m: shortest known distance accepted; it sets the length scale and must separate two distinct
points by much more than the touch noise."""

NOMINAL_DISTANCE_SLACK = (0.25, 0.01)
"""(relative, m): a known distance may differ from the nominal model's by at most
0.25·D_nominal + 0.01 m before it is refused as a unit or label mistake."""

PRIOR_TEST_ALPHA = 1e-6
"""Tail probability of the prior-consistency test (a clean session is refused once in 10⁶)."""

DISTANCE_Z_LIMIT = 3.3
"""A known distance this many standard deviations from what the data and nominal lengths say
without it is refused: a stated false-alarm rate of 0.1 % (two-sided normal) for a correct one;
measured over simulated sessions in ``scripts/distance_alarm.py``."""

DISTANCE_Z_RATE_TEXT = "a correct distance is refused about once in 1000"
"""What the refusal message claims of ``DISTANCE_Z_LIMIT``; ``scripts/false_alarms.py`` measures it."""

DISTANCE_Z_WARN = 2.0
"""Beyond this many standard deviations a known distance is flagged in the notes."""

SPREAD_TRIGGER = 2.0
"""When the fitted lengths (rescaled) miss the nominal ones by more than this many standard
deviations (Mahalanobis RMS under Σ_φ), the arm is further off than stated and that spread widens
the scale's prior."""

SIGMA_FLOOR = 1e-5
"""m: noise level used in the tests when the data are (nearly) exact, so that they weigh the
nominal lengths against the data at all."""

MIN_POINTS = 2
"""Fewest fixed points for a result that is not weak."""

WEAK_RATIO = 0.5
"""The calibrated model must be expected to be at most this fraction of the nominal error."""

PRIOR_DOUBT = 2.0
"""Factor on the tolerances in the predicted accuracy: where only the prior holds a direction,
the prediction assumes errors up to twice the stated tolerances."""

WORKSPACE_SAMPLES = 200
"""Random configurations (within the limits) over which workspace accuracy is predicted."""

UNIT_HINTS = ((1000.0, "millimetres? give metres"), (100.0, "centimetres? give metres"),
              (25.4, "inches? give metres"), (0.001, "kilometres? give metres"))


def distance_at_nominal(a: str, b: str, given: float, nominal: float) -> str | None:
    """None if ``given`` [m] agrees with the nominal model's distance, else the reason."""
    if given < MIN_KNOWN_DISTANCE:
        return (f"{given:g} m is below {MIN_KNOWN_DISTANCE} m: a known distance sets the length scale and must "
                f"separate two distinct points (one physical point under two labels? use one label)")
    rel, absolute = NOMINAL_DISTANCE_SLACK
    if abs(given - nominal) <= rel * nominal + absolute:
        return None
    ratio = given / nominal if nominal > 0 else math.inf
    hint = next((h for f, h in UNIT_HINTS if 0.8 * f <= ratio <= 1.25 * f), None)
    what = f"{ratio:.4g}x the nominal distance {nominal:.4f} m" if math.isfinite(ratio) else "far from the nominal distance"
    return f"{given:g} m is {what} between these points" + (f" — {hint}" if hint else
                                                           " — wrong value or wrong point labels?")


def implausible_change(names: list[str], columns: np.ndarray, delta: np.ndarray, n_link: int) -> tuple[str, float] | None:
    """The identified parameter whose change ``delta`` (φ units, on ``columns``) is largest
    relative to its bound, if any exceeds it: (name, change)."""
    worst, worst_ratio = None, 1.0
    for i, d in zip(columns, delta):
        field = int(i) % 5 if i < n_link else None
        bound = MAX_ANGLE_CHANGE if field in (0, 3, 4) else MAX_LENGTH_CHANGE
        ratio = abs(float(d)) / bound
        if ratio > worst_ratio:
            worst, worst_ratio = (names[int(i)], float(d)), ratio
    return worst


def kinematic_information(J: np.ndarray, sigma: float, kinematic: np.ndarray) -> np.ndarray:
    """Data information JᵀJ/σ² on the kinematic columns, the other (tool-tip) columns marginalised."""
    F = J.T @ J / sigma**2
    k = kinematic
    rest = np.ones(J.shape[1], dtype=bool)  # not np.setdiff1d: its np.unique imports numpy.ma (~25 ms)
    rest[k] = False
    t = np.flatnonzero(rest)
    Fk = F[np.ix_(k, k)]
    if len(t):
        Fk = Fk - F[np.ix_(k, t)] @ np.linalg.pinv(F[np.ix_(t, t)]) @ F[np.ix_(t, k)]
    return 0.5 * (Fk + Fk.T)


def chi2_sf(x: float, dof: int) -> float:
    """P(χ²_dof > x): the regularised upper incomplete gamma Q(dof/2, x/2) (series below a + 1,
    Lentz's continued fraction above; Numerical Recipes §6.2)."""
    a, z = 0.5 * dof, 0.5 * x
    if z <= 0.0:
        return 1.0
    log_front = a * math.log(z) - z - math.lgamma(a)
    if z < a + 1.0:
        term = total = 1.0 / a
        k = a
        for _ in range(10000):
            k += 1.0
            term *= z / k
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return max(0.0, 1.0 - total * math.exp(log_front))
    tiny = 1e-300
    b = z + 1.0 - a
    c, d = 1.0 / tiny, 1.0 / b
    h = d
    for i in range(1, 10000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        step = d * c
        h *= step
        if abs(step - 1.0) < 1e-16:
            break
    return math.exp(log_front) * h


def invert_sf(sf, pdf, p: float, hi: float, rtol: float = 1e-15) -> float:
    """x ≥ 0 with ``sf(x)`` = p for a decreasing survival function ``sf`` with density ``pdf``:
    Newton steps kept inside a bracket [lo, hi] that each evaluation narrows (a step leaving it
    bisects instead), until a step moves x by at most ``rtol``·x or the bracket closes. About 6
    evaluations where plain bisection to the same precision takes 40–60 (scipy is not on this path)."""
    lo = 0.0
    while sf(hi) > p:
        lo, hi = hi, 2.0 * hi
    x = 0.5 * (lo + hi)
    for _ in range(200):
        s = sf(x)
        if s > p:
            lo = x
        else:
            hi = x
        d = pdf(x)
        step = (s - p) / d if d > 0.0 else math.inf
        x_new = x + step
        if not lo < x_new < hi:
            x_new = 0.5 * (lo + hi)
        if abs(x_new - x) <= rtol * abs(x_new) or x_new in (lo, hi):
            return x_new
        x = x_new
    return x


def chi2_pdf(x: float, dof: int) -> float:
    """Density of χ²_dof at x > 0."""
    a = 0.5 * dof
    return math.exp((a - 1.0) * math.log(0.5 * x) - 0.5 * x - math.lgamma(a)) * 0.5 if x > 0.0 else 0.0


def chi2_isf(p: float, dof: int) -> float:
    """x with P(χ²_dof > x) = p (:func:`invert_sf` of :func:`chi2_sf`; scipy is not on this path)."""
    return invert_sf(lambda x: chi2_sf(x, dof), lambda x: chi2_pdf(x, dof), p, float(dof) + 10.0)


@record(frozen=True)
class PriorTest:
    """How much the tolerance prior forces the data to fit worse: statistic, dof, bound."""

    statistic: float
    dof: int
    bound: float

    @property
    def passed(self) -> bool:
        return self.statistic <= self.bound


def prior_test(J: np.ndarray, sigma: float, kinematic: np.ndarray, u: np.ndarray,
               whiten: np.ndarray | None = None, information: np.ndarray | None = None) -> PriorTest:
    """The data-misfit the prior imposes, in noise units, at the data-only estimate ``u``.

    In whitened units v = W u_k (W = L⁻¹, L Lᵀ = Σ_SS the prior covariance in solver units,
    ``whiten``; identity if None) the prior is N(0, I) and the data information is
    F̃ = Lᵀ F L. Linearised, the MAP estimate is v_map = (F̃ + I)⁻¹ F̃ v and it raises the data's
    sum of squares by σ²·S with S = vᵀ (F̃ + I)⁻¹ F̃ (F̃ + I)⁻¹ v = Σ_i λ_i/(λ_i + 1)² (e_iᵀv)²
    (λ_i, e_i the eigenpairs of F̃). When the arm is within the tolerances, E[S] = Σ 1/(λ_i + 1) ≤ P
    and S is stochastically below χ²_P; a larger S means the tolerances contradict the data (the
    fit would be pulled to nominal and its predicted accuracy be wrong). Exact data (σ → 0) give
    S → 0: the prior has no weight. ``information``: F if already computed
    (:func:`kinematic_information` of J at max(σ, 1e-15)).
    """
    k = len(kinematic)
    W = np.eye(k) if whiten is None else np.asarray(whiten, dtype=float)
    L = np.linalg.solve(W, np.eye(k))
    F = kinematic_information(J, max(sigma, 1e-15), kinematic) if information is None else information
    Fk = L.T @ F @ L
    lam, V = np.linalg.eigh(0.5 * (Fk + Fk.T))
    lam = np.clip(lam, 0.0, None)
    proj = V.T @ (W @ u[kinematic])
    S = float(np.sum(lam / (lam + 1.0) ** 2 * proj**2))
    return PriorTest(S, k, chi2_isf(PRIOR_TEST_ALPHA, k))


FAMILIES = ("translation", "rotation", "offset")
"""Families of joint-origin errors whose prior scale the evidence chooses (:mod:`urdfcal.fit.tolerances`)."""

MAX_PRIOR_SCALE = 1000.0
"""Largest evidence-chosen widening of a tolerance (beyond it the prior has no weight anyway)."""

EVIDENCE_MARGIN = 3.0
"""Log-evidence gain needed before the data's prior scales replace the stated tolerances."""

MIN_GAMMA = 1.0
"""A family whose parameters the data determine less than this in all (γ) keeps its stated scale."""


def prior_information(blocks: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Λ = Σ(τ)⁻¹ (k, k) of the prior Σ(τ) = Σ_f τ_f² blocks[f] (solver units), directions it
    does not span held by the floor of :func:`urdfcal.fit.tolerances.whitening`."""
    return whitening(np.einsum("f,fij->ij", np.asarray(tau, dtype=float) ** 2, blocks))[1]


FREE_SCALE_VARIANCE = 1e3
"""Prior variance (solver units, along the unit scale direction) that makes the length scale
effectively free in the evidence when only the scale test can check it (see :func:`evidence_scales`)."""


def evidence_scales(J: np.ndarray, sigma: float, kinematic: np.ndarray, blocks: np.ndarray, u: np.ndarray,
                    rounds: int = 100, free: np.ndarray | None = None,
                    information: np.ndarray | None = None) -> np.ndarray:
    """Prior scale τ_f ≥ 1 of each family (multiplying its stated origin tolerances) that
    maximises the linearised evidence (method notes §12–13).

    Around the data-only estimate u (solver units; u_k its kinematic part) the data term is
    (v − u_k)ᵀF(v − u_k), F the information with the tool tip marginalised. The prior is
    v ~ N(0, C(τ)), C(τ) = Σ_f τ_f² C_f with C_f = ``blocks[f]`` (Σ_SS of origin family f,
    solver units: correlated, not diagonal), Λ = C⁻¹. With A = F + Λ and the posterior mean
    m = A⁻¹F u_k, the evidence's stationarity in τ_f² gives the fixed point (MacKay's, for a
    prior that is a sum of families)

        γ_f = tr(Λ D_f) − tr(Λ A⁻¹ Λ D_f),   τ_f² ← τ_f² · mᵀ Λ D_f Λ m / γ_f,   D_f = τ_f² C_f,

    which for a diagonal C is γ_f = Σ_{i∈f}(1 − (A⁻¹)_ii/τ_f²), τ_f² = ‖m_f‖²/γ_f. A family with
    γ_f < ``MIN_GAMMA`` keeps τ = 1; τ stays within [1, ``MAX_PRIOR_SCALE``]: the stated
    tolerances are how exact the user says the URDF is at best. The widened scales are used only
    when they raise the log evidence log p(u_k | τ), u_k ~ N(0, F⁻¹ + C(τ)), by at least
    ``EVIDENCE_MARGIN`` over the stated ones (a Bayes factor of e³ ≈ 20, "strong").

    ``free`` (k,), solver units: a direction the evidence must not judge, added to C(τ) with a
    variance of ``FREE_SCALE_VARIANCE``: the uniform length scale when one known distance (or, without
    one, the held length) sets it. A wrong distance scales every fitted length and would
    otherwise read as "the arm is further off than stated", widen the translations and so hide
    itself from the scale test that is there to catch it.

    Args:
        blocks: (len(FAMILIES), k, k) the prior covariance per family at τ = 1.
        information: F if already computed (:func:`kinematic_information` of J at max(σ, 1e-15)).
    Returns:
        (len(FAMILIES),) τ per family.
    """
    if free is not None and np.linalg.norm(free) > 0:
        g = np.asarray(free, dtype=float) / np.linalg.norm(free)
        blocks = np.concatenate([blocks, FREE_SCALE_VARIANCE * np.outer(g, g)[None]])
        return evidence_scales(J, sigma, kinematic, blocks, u, rounds, information=information)[: len(FAMILIES)]
    F = kinematic_information(J, max(sigma, 1e-15), kinematic) if information is None else information
    uk = u[kinematic]
    Fu = F @ uk
    present = np.array([np.trace(b) > 0 for b in blocks])
    present[len(FAMILIES):] = False  # a fixed extra block (``free``) keeps τ = 1
    # Λ(τ) and the γ at each τ, kept: the fixed point usually stops at its first τ (ones), and
    # the evidence compares the result with the stated scales
    known: dict[tuple[str, bytes], object] = {}

    def information_at(t: np.ndarray) -> np.ndarray:
        key = ("lam", t.tobytes())
        if key not in known:
            known[key] = prior_information(blocks, t)
        return known[key]  # type: ignore[return-value]

    def log_evidence(t: np.ndarray) -> float:
        # u_k ~ N(0, F⁻¹ + C): up to a constant, with A = F + Λ (Woodbury and the determinant
        # lemma, no inverse of a possibly singular F); log det C = −log det Λ
        key = ("evidence", t.tobytes())
        if key not in known:
            Lam = information_at(t)
            sign_l, logdet_l = np.linalg.slogdet(Lam)
            sign, logdet = np.linalg.slogdet(F + Lam)
            quad = float(uk @ Fu - Fu @ np.linalg.lstsq(F + Lam, Fu, rcond=None)[0])
            known[key] = -0.5 * (-logdet_l + logdet + quad)
        return known[key]  # type: ignore[return-value]

    def gammas(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = ("gammas", t.tobytes())
        if key not in known:
            Lam = information_at(t)
            cov = np.linalg.pinv(F + Lam)
            m = cov @ Fu
            g, num = np.zeros(len(t)), np.zeros(len(t))
            for f in np.flatnonzero(present):
                D = t[f] ** 2 * blocks[f]
                LD = Lam @ D
                g[f] = float(np.trace(LD) - np.trace(Lam @ cov @ LD))
                num[f] = float(m @ LD @ Lam @ m)
            known[key] = (g, num, m)
        g, num, m = known[key]  # type: ignore[misc]
        return g.copy(), num.copy(), m

    tau = np.ones(len(blocks))
    for _ in range(rounds):
        g, num, _ = gammas(tau)
        new = tau.copy()
        for f in np.flatnonzero(present):
            new[f] = float(np.clip(tau[f] * np.sqrt(num[f] / g[f]), 1.0, MAX_PRIOR_SCALE)) if g[f] > 1e-12 else 1.0
        if np.max(np.abs(np.log(new) - np.log(tau))) < 1e-4:
            tau = new
            break
        tau = new
    g, _, _ = gammas(tau)
    tau[g < MIN_GAMMA] = 1.0  # families the data barely determine keep their stated scale
    if log_evidence(tau) - log_evidence(np.ones(len(blocks))) < EVIDENCE_MARGIN:
        return np.ones(len(blocks))  # the data do not clearly say the arm is further off
    return tau


def extra_log_bayes_factor(J: np.ndarray, sigma: float, extra: np.ndarray, u: np.ndarray) -> float:
    """Log evidence for a model with the ``extra`` columns of J (solver units, prior N(0, 1)
    each) against the same model without them, linearised at the estimate ``u`` of the larger one.

    The data measure the extra unknowns with precision F (the information on them, the other
    columns marginalised) and estimate û = u[extra]. Under the larger model û ~ N(0, I + F⁻¹),
    under the smaller û ~ N(0, F⁻¹); so log BF = Σ_i −½ log(1 + λ_i) + ½ λ_i²/(1 + λ_i)·(v_iᵀû)²
    with λ_i, v_i the eigenpairs of F. Positive favours the extra unknowns; their cost in
    evidence (the first term) grows with how precisely the data pin them down.
    """
    F = kinematic_information(J, max(sigma, 1e-15), extra)
    lam, V = np.linalg.eigh(F)
    lam = np.clip(lam, 0.0, None)
    p = V.T @ u[extra]
    return float(np.sum(-0.5 * np.log1p(lam) + 0.5 * lam**2 / (1.0 + lam) * p**2))


@record(frozen=True)
class DistanceTest:
    """A known distance [m] against the data and nominal lengths without it."""

    a: str
    b: str
    given: float
    predicted: float
    std: float

    @property
    def z(self) -> float:
        return (self.given - self.predicted) / self.std if self.std > 0 else math.inf

    @property
    def passed(self) -> bool:
        return abs(self.z) <= DISTANCE_Z_LIMIT


def length_scale(fitted: np.ndarray, nominal: np.ndarray, prior_cov: np.ndarray,
                 fitted_cov: np.ndarray | None = None, trigger: float = SPREAD_TRIGGER) -> tuple[float, float]:
    """The scale k of fitted lengths L' relative to the nominal L, and its variance.

    k̂ = Σ L'L / Σ L², a linear functional of the lengths: the nominal ones are off from the truth
    by δL ~ N(0, Σ_LL) (``prior_cov``, the lengths' block of Σ_φ, correlations included: method
    notes §13), so var k̂ = s²·Lᵀ Σ_LL L / (Σ L²)² + Lᵀ C L / (Σ L²)², with C the fitted lengths'
    posterior covariance ``fitted_cov`` (a short session leaves them uncertain) and s the lengths'
    Mahalanobis RMS misfit √(rᵀ Σ_LL⁺ r / len), r = L'/k̂ − L, when above ``trigger`` (an arm
    further off than stated), else 1.
    """
    L, Lp = np.asarray(nominal, dtype=float), np.asarray(fitted, dtype=float)
    S = np.asarray(prior_cov, dtype=float)
    norm2 = float(L @ L)
    k = float(Lp @ L) / norm2
    r = Lp / k - L
    misfit = float(np.sqrt(max(r @ np.linalg.pinv(S) @ r, 0.0) / len(L))) if len(L) else 0.0
    spread = misfit if misfit > trigger else 1.0
    var_k = spread**2 * float(L @ S @ L) / norm2**2
    if fitted_cov is not None:
        var_k += float(L @ fitted_cov @ L) / norm2**2
    return k, var_k


def scale_test(a: str, b: str, given: float, fitted: np.ndarray, nominal: np.ndarray, prior_cov: np.ndarray,
               extra_var: float, fitted_cov: np.ndarray | None = None) -> DistanceTest:
    """The only known distance against the scale the nominal link lengths imply.

    Pivot data see shape, not size: with one distance, the fitted arm takes its scale from it, so
    a distance wrong by a factor k scales every fitted length by k; :func:`length_scale` estimates
    k from the fitted and nominal lengths (``prior_cov``: the nominal lengths' covariance from
    Σ_φ). The distance the lengths predict is given / k̂, its variance given²·var k̂ / k̂⁴ +
    ``extra_var``.
    """
    k, var_k = length_scale(fitted, nominal, prior_cov, fitted_cov)
    predicted = given / k
    std = math.sqrt(given**2 * var_k / k**4 + extra_var)
    return DistanceTest(a, b, float(given), float(predicted), std)


def distance_tests(J_tips: np.ndarray, r_tips: np.ndarray, J_dist: np.ndarray, r_dist: np.ndarray,
                   pair_weights: np.ndarray, d_now: np.ndarray, u: np.ndarray, kinematic: np.ndarray, sigma: float,
                   mean_var: np.ndarray, pairs: list[tuple[str, str]], given: np.ndarray,
                   whiten: np.ndarray | None = None) -> list[DistanceTest]:
    """Each of several known distances against the estimate without it (leave-one-out).

    From the solution ``u`` (solver units), one Gauss–Newton step of the tip rows (J_tips,
    r_tips), the *other* distance rows (J_dist, r_dist, weighted by ``pair_weights``; they carry
    the scale) and the tolerance prior (rows W·u_k, W = ``whiten`` the prior's whitening in
    solver units, identity if None; noise units, as the other rows ÷ σ) gives the estimate without distance
    k; its distance is ``d_now[k] + g δ`` (g = ∂distance/∂u) with variance
    σ² g (AᵀA)⁻¹ gᵀ + ``mean_var[k]`` (the point means' own error, m²). A scale every distance
    agrees on is thus not held against them; a single slip stands out. (One distance alone is
    checked by :func:`scale_test`.)
    """
    w = max(sigma, SIGMA_FLOOR)
    P = J_tips.shape[1]
    G = J_dist / pair_weights[:, None]
    Wp = np.eye(len(kinematic)) if whiten is None else np.asarray(whiten, dtype=float)
    Jp = np.zeros((len(kinematic), P))
    Jp[:, kinematic] = Wp
    out = []
    for k, (a, bb) in enumerate(pairs):
        others = np.arange(len(pairs)) != k
        A = np.vstack([J_tips / w, J_dist[others] / w, Jp])
        b = np.concatenate([r_tips / w, r_dist[others] / w, Wp @ u[kinematic]])
        delta = -np.linalg.lstsq(A, b, rcond=None)[0]
        g = G[k]
        var = float(g @ np.linalg.pinv(A.T @ A) @ g) + float(mean_var[k])
        out.append(DistanceTest(a, bb, float(given[k]), float(d_now[k] + g @ delta), math.sqrt(max(var, 0.0))))
    return out


def alignment_basis(x: np.ndarray, scale: bool) -> np.ndarray:
    """Orthonormal basis (3K, 6 or 7) of the tip-space motions that aligning away the base frame
    removes at tips ``x`` (K, 3): translations, small rotations about the centroid (and scale)."""
    c = x - x.mean(axis=0)
    K = len(x)
    M = np.zeros((K, 3, 7 if scale else 6))  # rows (configuration, axis), as the tips' Jacobian rows
    M[:, [0, 1, 2], [0, 1, 2]] = 1.0  # translations
    c0, c1, c2 = c[:, 0], c[:, 1], c[:, 2]
    # e_i × c with np.cross's products (0·c_j − 1·c_k: the signed zeros too, they steer QR's reflections)
    M[:, 0, 3], M[:, 1, 3], M[:, 2, 3] = 0.0 * c2 - 0.0 * c1, 0.0 * c0 - 1.0 * c2, 1.0 * c1 - 0.0 * c0
    M[:, 0, 4], M[:, 1, 4], M[:, 2, 4] = 1.0 * c2 - 0.0 * c1, 0.0 * c0 - 0.0 * c2, 0.0 * c1 - 1.0 * c0
    M[:, 0, 5], M[:, 1, 5], M[:, 2, 5] = 0.0 * c2 - 1.0 * c1, 1.0 * c0 - 0.0 * c2, 0.0 * c1 - 0.0 * c0
    if scale:
        M[:, :, 6] = c
    Q, _ = np.linalg.qr(M.reshape(3 * K, -1))
    return Q


def aligned_rms(estimate: np.ndarray, truth: np.ndarray, scale: bool = False) -> float:
    """RMS distance [m] of tips (K, 3) after the best rigid (+ uniform scale) alignment of
    ``estimate`` onto ``truth`` (Kabsch / Umeyama)."""
    ce, ct = estimate.mean(axis=0), truth.mean(axis=0)
    E, T = estimate - ce, truth - ct
    U, s, Vt = np.linalg.svd(T.T @ E)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    E_rot = E @ R.T
    k = float(np.sum(E_rot * T) / np.sum(E_rot * E_rot)) if scale else 1.0
    return float(np.sqrt(np.mean(np.sum((k * E_rot - T) ** 2, axis=1))))


def projected_rms(J: np.ndarray, cov: np.ndarray, Q: np.ndarray, projected: np.ndarray | None = None) -> float:
    """RMS tip error [m] over K configurations of a parameter error with covariance ``cov``
    (solver units), tip Jacobian J (3K, P), with the directions Q aligned away; ``projected``:
    J − Q QᵀJ if already computed (several covariances through one Jacobian)."""
    Jp = J - Q @ (Q.T @ J) if projected is None else projected
    K = J.shape[0] // 3
    return float(np.sqrt(max(np.sum((Jp @ cov) * Jp), 0.0) / K))


def posterior_covariance(jac: np.ndarray, sigma: float, std: np.ndarray, identified: Sequence[int] | np.ndarray) -> np.ndarray:
    """The calibration's posterior covariance of its identified parameters (P, P) [φ units: m,
    rad], from its final Jacobian ``jac`` (solver units, data rows then prior rows: JᵀJ is the
    posterior information over σ̂²), its noise level ``sigma`` and the standard deviations
    ``std`` (5n + 3,) it reports, which fix each solver unit's size (std = unit·√diag)."""
    P = len(identified)
    cov_u = sigma**2 * np.linalg.pinv(jac.T @ jac)[:P, :P]  # compliances (if any) marginalised
    diag = np.sqrt(np.clip(np.diag(cov_u), 1e-300, None))
    unit = np.asarray(std, dtype=float)[np.asarray(identified, dtype=int)] / diag
    return cov_u * np.outer(unit, unit)
