"""The verdict's reference: how wrong the nominal model is, from a figure no fit can inflate.

A calibration is judged by its predicted workspace error E (and the bound E⁺) against the
nominal model's error E₀ (method notes §15). E₀ must not be the change the fit itself makes:
exactly the fits that are wrong (a point recorded with another tool, a fixture that moved) bend
the arm far from nominal and would make that change look like a large error corrected. Here E₀
comes from two figures that do not depend on the fitted parameters:

- **from the tolerances** (:func:`prior_predictive_rms`): the RMS tool-tip error over the
  workspace of an arm whose parameters are off by the prior, δφ ~ N(0, Σ), base frame aligned
  away and the tool tip re-fitted (the nominal model a user has is the URDF with the pivot TCP,
  which absorbs what only moves the tip within the last frame). Σ is whatever prior the fit used
  (diagonal tolerances × the evidence's family scales today; any covariance works).
- **from the data at nominal** (:func:`scatter_scale`): the nominal model's pivot scatter in the
  session, against the scatter the same prior predicts for this session. Their ratio κ says how
  far off the arm really is relative to the prior, so κ times the shape part of E₀(prior), with
  its size (uniform scale) part kept — scatter cannot see size — is the data's figure.

The smaller of the two is used (a claim of improvement must hold against both), and the result
says which. Three outcomes follow (:func:`outcome`): GOOD when E⁺ ≤ ``GOOD_RATIO``·E₀, WEAK when
E⁺ < E₀ (a sure improvement, written), NOT-BETTER otherwise (it might make the arm worse) — and
also a would-be WEAK result of a session that lost a whole point (another tool, a moved fixture).

Arrays in, values out; lengths in m; tips in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import checks

GOOD = "GOOD"
WEAK = "WEAK"
NOT_BETTER = "NOT-BETTER"
OUTCOMES = (GOOD, WEAK, NOT_BETTER)
"""The three outcomes, best first."""

GOOD_RATIO = 0.5
"""GOOD when the bound is at most this fraction of the nominal error."""

WIDENED_PRIOR = 3.0
"""A family whose prior the evidence widened beyond this many times the stated tolerances makes
the result WEAK unless the cross-validation agrees (the data may be bending the arm), and
NOT-BETTER in a session of fewer than ``CROSSVAL_POINTS`` points, which nothing can check."""

NOISE_LIMIT = 4e-4
"""m per axis: a calibrated session whose tips still scatter more than this about their points is
NOT-BETTER. Touch noise is 0.05–0.3 mm (a ball in a socket, a point in a divot; the shipped real
Panda recording 0.14–0.18 mm); beyond it the points are not met by one arm and one tool, and
everything the verdict reads from the data (the noise level, the evidence's widening of the
prior, the nominal scatter) has absorbed the mistake: two of four points touched with a second
tool 5–20 mm off left 0.46–4.7 mm (64 simulated UR5 and Panda sessions,
``scripts/structured_mistakes.py``), and 13 of them were written with a claim the truth broke —
one WEAK "up to 21 mm" at 33 mm, 6.6x the nominal arm, its nominal reference inflated to 24 mm by
the nominal scatter the second tool caused."""

CROSSVAL_POINTS = 3
"""Points needed for the leave-one-point-out cross-validation (each predicted by at least two)."""

FROM_TOLERANCES = "the tolerances"
FROM_SCATTER = "the nominal scatter in the session"


@dataclass(frozen=True)
class NominalReference:
    """The nominal model's expected workspace error [m] the verdict compares with.

    Attributes:
        from_tolerances: prior-predictive RMS tip error over the workspace (base aligned).
        from_scatter: what the nominal model's pivot scatter in the session implies (κ × the
            former), None when the session cannot tell (no model error above the noise seen).
        scatter_ratio: κ, observed / prior-predicted nominal scatter (model part, noise removed).
        used: which one is used (``FROM_TOLERANCES`` or ``FROM_SCATTER``).
    """

    from_tolerances: float
    from_scatter: float | None
    scatter_ratio: float | None
    used: str

    @property
    def value(self) -> float:
        """The figure used [m]."""
        return self.from_scatter if self.used == FROM_SCATTER and self.from_scatter is not None else self.from_tolerances

    def describe(self) -> str:
        """One line: both figures and which is used."""
        tol = f"{self.from_tolerances * 1e3:.3f} mm from the tolerances"
        if self.from_scatter is None:
            return (f"error of the nominal model: {tol} (the session's nominal scatter shows no model error above its "
                    "noise to check it)")
        data = (f"{self.from_scatter * 1e3:.3f} mm from the nominal scatter in the session "
                f"({self.scatter_ratio:.2f}x the tolerances')")
        return f"error of the nominal model: {tol}, {data}: the smaller ({self.used}) is used"


def prior_predictive_rms(J_kin: np.ndarray, cov: np.ndarray, x: np.ndarray, J_tip: np.ndarray | None = None,
                         scale: bool = False) -> float:
    """RMS tip error [m] over K workspace configurations of parameter errors δφ ~ N(0, ``cov``).

    Args:
        J_kin: (3K, p) ∂tip/∂φ on the kinematic parameters the prior covers [m per φ unit].
        cov: (p, p) prior covariance of those parameters [φ units²] (any positive semi-definite).
        x: (K, 3) tips at the configurations [m, base frame]: the base-frame alignment acts there.
        J_tip: (3K, 3) ∂tip/∂p of the tool tip, or None: its directions are re-fitted (projected
            out with the alignment), as the pivot TCP of the nominal model absorbs them.
        scale: also align a uniform scale away (the shape part of the error only).
    """
    Q = checks.alignment_basis(x, scale=scale)
    if J_tip is not None:
        M = np.column_stack([Q, J_tip - Q @ (Q.T @ J_tip)])
        U, s, _ = np.linalg.svd(M, full_matrices=False)
        Q = U[:, s > 1e-10 * s[0]]
    return checks.projected_rms(J_kin, cov, Q)


def scatter_scale(r0: np.ndarray, Jr_kin: np.ndarray, Jr_tip: np.ndarray, cov: np.ndarray, sigma: float,
                  noise_dof: int) -> float | None:
    """κ: how many times the prior's error the nominal model's pivot scatter shows, or None.

    At nominal with the pivot TCP the residuals (linearised) are r₀ = M (J δφ + e): M removes what
    the TCP fit absorbs, e the noise (σ per axis). So E‖r₀‖² = tr(M J Σ Jᵀ M) + σ²·``noise_dof``
    under the prior Σ, and κ² = (‖r₀‖² − σ²·noise_dof) / tr(M J Σ Jᵀ M). None when the scatter is
    within the noise (the session does not see the model error) or the prior predicts none.

    Args:
        r0: (M,) residuals at nominal (tip rows) [m].
        Jr_kin: (M, p) their Jacobian on the prior's parameters; Jr_tip: (M, 3) on the tool tip.
        cov: (p, p) prior covariance; sigma: per-axis noise [m]; noise_dof: residual dof of noise.
    """
    return scatter_scale_of(scatter_terms(r0, Jr_kin, Jr_tip), cov, sigma, noise_dof)


def scatter_terms(r0: np.ndarray, Jr_kin: np.ndarray, Jr_tip: np.ndarray) -> tuple[float, np.ndarray]:
    """The parts of :func:`scatter_scale` that need no prior: (‖r₀‖² [m²], G = (MJ)ᵀ(MJ) (p, p)),
    so that tr(M J Σ Jᵀ M) = Σ_ij Σ_ij G_ij for any prior Σ; the arguments as there."""
    U, s, _ = np.linalg.svd(Jr_tip, full_matrices=False)
    U = U[:, s > 1e-10 * max(s[0], 1e-300)] if len(s) else U
    JM = Jr_kin - U @ (U.T @ Jr_kin)
    return float(r0 @ r0), JM.T @ JM


def scatter_scale_of(terms: tuple[float, np.ndarray], cov: np.ndarray, sigma: float, noise_dof: int) -> float | None:
    """:func:`scatter_scale` from its :func:`scatter_terms` ``terms``."""
    r0r0, G = terms
    predicted = float(np.sum(cov * G))
    model_part = r0r0 - sigma**2 * noise_dof
    if predicted <= 0.0 or model_part <= 0.0:
        return None
    return math.sqrt(model_part / predicted)


def nominal_reference(from_tolerances: float, kappa: float | None, shape: float | None = None) -> NominalReference:
    """The reference the verdict uses: the smaller of the tolerances' figure and the data's.

    ``shape`` [m] is the part of ``from_tolerances`` that is not a uniform scale error (the
    prior-predictive error with a similarity alignment): pivot scatter cannot see size, so κ scales
    only that part, and the scale part stays as the tolerances give it.
    """
    shape = from_tolerances if shape is None else min(shape, from_tolerances)
    size2 = from_tolerances**2 - shape**2
    from_scatter = None if kappa is None else math.sqrt((kappa * shape) ** 2 + size2)
    used = FROM_SCATTER if from_scatter is not None and from_scatter < from_tolerances else FROM_TOLERANCES
    return NominalReference(from_tolerances, from_scatter, kappa, used)


def outcome(bound: float, nominal: float, points: int, widened: bool = False, crossval_agrees: bool = True,
            dropped: bool = False, noise: float = 0.0) -> str:
    """GOOD, WEAK or NOT-BETTER (see the module docstring).

    ``points`` below :data:`checks.MIN_POINTS` is NOT-BETTER (nothing checks the fit away from its
    one point); ``widened`` (a prior family beyond ``WIDENED_PRIOR``) without the cross-validation
    agreeing caps the outcome at WEAK, and with fewer than ``CROSSVAL_POINTS`` points (no point can
    be predicted from the others) makes it NOT-BETTER: one glitched row of a 2 × 10 Panda session
    widened the rotations 6× and was written WEAK "up to 6.8 mm" at 16.4 mm, 2.8× the nominal arm. ``dropped`` (a whole point of the session had to be left
    out: another tool, a moved fixture) makes a WEAK result NOT-BETTER: the bound describes the
    model, and the session has shown an error the model does not; only a GOOD one is sure enough.
    ``noise`` [m per axis], the calibrated session's noise level, beyond :data:`NOISE_LIMIT` is
    NOT-BETTER: the data do not fit one arm and one tool.
    """
    if points < checks.MIN_POINTS or not (nominal > 0) or not bound < nominal or noise > NOISE_LIMIT:
        return NOT_BETTER
    if widened and points < CROSSVAL_POINTS:
        return NOT_BETTER  # the data say the arm is far off its URDF, and no point can check the others
    if bound <= GOOD_RATIO * nominal and not (widened and not crossval_agrees):
        return GOOD
    return NOT_BETTER if dropped else WEAK


FAMILY_WORDS = {
    "translation": ("joint-origin translations", "--tolerance-xyz-mm; Prior(xyz=...)"),
    "rotation": ("joint-origin rotations", "--tolerance-rpy-deg; Prior(rpy=...)"),
    "offset": ("joint zero offsets", "--tolerance-offset-deg; Prior(offset=...)"),
}
"""Each prior family in words, and where its tolerance is stated (CLI flag; Python argument)."""


BOUND_QUANTILE = 0.95
"""The bound is this quantile of the predicted workspace RMS error, not its root mean square: a
random parameter error concentrated in a few directions exceeds its RMS expectation by 1.3–1.5x in
one session of ten (simulated 4 x 12 sessions with a known distance: the expectation-based bound
held in 44 of 50)."""


def rms_quantile(J: np.ndarray, cov: np.ndarray, bias: np.ndarray, Q: np.ndarray, p: float = BOUND_QUANTILE) -> float:
    """The ``p`` quantile of the RMS tip error [m] over K configurations of a parameter error
    δ ~ N(``bias``, ``cov``) (solver units), tip Jacobian J (3K, P), directions Q aligned away.

    ‖e‖² with e = J_⊥ δ is a weighted sum of (non-central) χ²₁ terms; it is matched by its first two
    moments to a·χ²_ν (Satterthwaite): with B = J_⊥ᵀJ_⊥·cov and μ = J_⊥·bias, mean m = tr B + ‖μ‖²,
    variance v = 2 tr B² + 4 (J_⊥ᵀμ)ᵀ cov (J_⊥ᵀμ); a = v / 2m, ν = 2m² / v.
    """
    Jp = J - Q @ (Q.T @ J)
    K = J.shape[0] // 3
    A = Jp.T @ Jp
    B = A @ cov
    mu = Jp @ bias
    g = Jp.T @ mu
    mean = float(np.trace(B)) + float(mu @ mu)
    var = 2.0 * float(np.sum(B * B.T)) + 4.0 * float(g @ cov @ g)
    if mean <= 0.0 or var <= 0.0:
        return math.sqrt(max(mean, 0.0) / K)
    a, nu = var / (2.0 * mean), 2.0 * mean**2 / var
    return math.sqrt(a * checks.chi2_isf(1.0 - p, nu) / K)  # type: ignore[arg-type]
