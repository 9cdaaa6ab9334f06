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
says which. One rule, :func:`decide`, turns the figures into GOOD (E⁺ ≤ ``GOOD_RATIO``·E₀), WEAK
(E⁺ < E₀, a sure improvement, written) or NOT-BETTER (it might make the arm worse; also a would-be
WEAK result of a session that lost a whole point, and a session that cannot be judged), with the
one reason that decided it; :class:`Judgement` is that verdict with its figures, the bound in parts
(:class:`BoundParts`) and a single known distance's slip line (:func:`slip_share`: how much of a
possible slip the bound carries). :mod:`urdfcal.fit.judge` is where every command asks for it.

Arrays in, values out; lengths in m; tips in the base frame.
"""

from __future__ import annotations

import math

import numpy as np

from .._records import record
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


@record(frozen=True)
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


MIN_SPREAD = 1e-3
"""m: a workspace whose tips spread less than this about their centroid cannot be judged: the
verdict integrates the error over configurations within the joint limits, and limits of [0, 0]
(a URDF ``<limit>`` without ``lower``/``upper``) collapse them onto one pose, where every error
is zero and any result would look GOOD."""

MIN_NOMINAL = 1e-6
"""m: a nominal reference below this is empty (nothing to improve on, or nothing measured)."""


@record(frozen=True)
class BoundParts:
    """What the bound is made of [m]: its four mean-square shares, each scaled so that the parts
    add in quadrature to the bound (a part is bound·√(its share of the mean square)).

    Attributes:
        noise: the touch and encoder noise propagated through the fit (σ²H⁻¹AH⁻¹, A = JᵀJ).
        prior: directions the data see weakly and the tolerance prior holds (σ²H⁻¹PH⁻¹ and
            the prior's pull on the estimate, P the prior information).
        scale: the length scale: without a known distance the nominal lengths' (× the scale
            doubt), with one the distance's stated tolerance.
        slip: a possible slip of a single known distance, in proportion to the evidence for one.
    """

    noise: float = 0.0
    prior: float = 0.0
    scale: float = 0.0
    slip: float = 0.0

    @staticmethod
    def of(bound: float, noise_ms: float, prior_ms: float, scale_ms: float, slip_ms: float) -> "BoundParts":
        """Parts of ``bound`` in proportion to the mean squares [m²] of each source."""
        total = noise_ms + prior_ms + scale_ms + slip_ms
        if not (total > 0.0 and bound > 0.0):
            return BoundParts()
        f = bound / math.sqrt(total)
        return BoundParts(*(f * math.sqrt(max(v, 0.0)) for v in (noise_ms, prior_ms, scale_ms, slip_ms)))

    def describe(self) -> str:
        """One line: the parts in mm."""
        names = (("noise", self.noise), ("weakly observed directions held by the prior", self.prior),
                 ("length scale", self.scale), ("a possible slip of the known distance", self.slip))
        return ("the 'up to' figure is made of (mm, adding in quadrature): "
                + ", ".join(f"{name} {value * 1e3:.3f}" for name, value in names if value > 0.0 or name == "noise"))


SLIP_PRIOR = 0.02
"""Prior probability that a single known distance was measured wrong by more than its stated
tolerance (a tape read off by a graduation, the wrong pair of points): the slip test's evidence
(:func:`slip_probability`) updates it."""

SLIP_WIDTH = 5.0
"""A slip is taken to be this many test standard deviations in size (RMS): slips are tape
graduations and mis-read digits, much larger than what the arm's own scale resolves."""


def slip_probability(z: float) -> float:
    """Posterior probability that a single known distance with test statistic ``z`` is a slip:
    z ~ N(0, 1) if it is right, N(0, 1 + SLIP_WIDTH²) if it slipped, prior SLIP_PRIOR.
    0.026 at |z| = 2, 0.24 at 3, 0.43 at the refusal limit 3.3."""
    if not math.isfinite(z):
        return 1.0
    k2 = SLIP_WIDTH**2
    log_lr = 0.5 * z * z * k2 / (1.0 + k2) - 0.5 * math.log1p(k2)
    odds = SLIP_PRIOR / (1.0 - SLIP_PRIOR) * math.exp(min(log_lr, 700.0))
    return odds / (1.0 + odds)


def slip_share(z: float) -> float:
    """How much of a single known distance's possible slip the bound carries, 0–1, from its test
    ``z``: the slip's probability (:func:`slip_probability`) against the bound's tail
    1 − ``BOUND_QUANTILE``, so that a slip likelier than the tail enters whole and a less likely one
    in proportion: 0.03 at |z| = 0.5, 0.12 at 1, 0.53 at 2, whole from 2.3. A correct distance
    (|z| < 1 in two sessions of three) carries little of it; a 10 mm slip on a Panda's longest pair
    that its test sees (z = 2.2–3.3, below the refusal) nearly all or all of it. (Leaving an
    unlikely slip out and raising the quantile instead, the exact mixture quantile, let a +2.6σ
    slip be GOOD at 0.8x nominal.)"""
    return min(1.0, slip_probability(z) / (1.0 - BOUND_QUANTILE))


SLIP_UPPER = 1.645
"""The slip a test statistic z implies is taken at its one-sided 95 % upper value, |z| + this
standard deviations of the test (given − predicted underestimates a slip when the nominal lengths
happen to err the same way: a 10 mm slip on a Panda read as 6.3 mm at +2.3σ)."""


@record(frozen=True)
class Judgement:
    """The verdict on one calibrated session: the one sentence a user acts on.

    Attributes:
        word: ``GOOD``, ``WEAK`` or ``NOT-BETTER``.
        expected: predicted workspace RMS tip error of the calibrated model [m] (base aligned).
        bound: the ``BOUND_QUANTILE`` quantile of that error [m], the figure compared with nominal.
        nominal: the nominal model's reference error [m] (``reference`` says where it comes from).
        reason: why the word is not GOOD, said once ("" for GOOD).
        advice: what would make it better ("" for GOOD).
        parts: what the bound is made of.
        points: fixed points the result rests on.
        reference: both nominal figures and which one is used (None when not computed).
        slip: the line on a single known distance's possible slip (None with 0 or ≥ 2 distances).
        worse: the chance that the result is worse than nominal (:func:`worse_probability`; None
            when not computed).
    """

    word: str
    expected: float
    bound: float
    nominal: float
    reason: str = ""
    advice: str = ""
    parts: BoundParts = BoundParts()
    points: int = 0
    reference: NominalReference | None = None
    slip: str | None = None
    worse: float | None = None

    @property
    def ratio(self) -> float:
        """bound / nominal, from the printed figures (3 decimals in mm), so the line agrees with itself."""
        bound, nom = float(f"{self.bound * 1e3:.3f}"), float(f"{self.nominal * 1e3:.3f}")
        return bound / nom if nom > 0 else math.inf

    @property
    def written(self) -> bool:
        """GOOD or WEAK: a sure improvement, written by default."""
        return self.word != NOT_BETTER

    def figures(self) -> str:
        source = f" from {self.reference.used}" if self.reference is not None else ""
        return (f"expected {self.expected * 1e3:.3f} mm (up to {self.bound * 1e3:.3f} mm; nominal "
                f"{self.nominal * 1e3:.3f} mm{source}; {self.ratio:.2f}x)")

    def line(self) -> str:
        """``WORD: figures[: reason; advice]``."""
        if self.word == GOOD:
            return f"{GOOD}: {self.figures()}"
        tail = "; ".join(t for t in (self.reason, self.advice) if t)
        return f"{self.word}: {self.figures()}" + (f": {tail}" if tail else "")


def decide(bound: float, nominal: float, points: int, widened: bool = False, crossval_agrees: bool = True,
           dropped: tuple[str, ...] | list[str] = (), noise: float = 0.0,
           spread: float = math.inf, worse: float = 1.0, change: float = math.inf) -> tuple[str, str]:
    """The one rule: (word, reason) for a calibrated session (reason "" for GOOD).

    In order: a degenerate workspace (tips spread < ``MIN_SPREAD``) or an empty nominal reference
    cannot be judged; fewer than :data:`checks.MIN_POINTS` points leave nothing to check the fit
    away from its point; tips still scattering beyond ``NOISE_LIMIT`` [m per axis, ``noise``] are
    not one arm and one tool; a bound not below nominal might make the arm worse; a prior the
    evidence widened beyond ``WIDENED_PRIOR`` (``widened``) with fewer than ``CROSSVAL_POINTS``
    points is unchecked — one glitched row of a 2 × 10 Panda session widened the rotations 6× and
    was written WEAK "up to 6.8 mm" at 16.4 mm. GOOD when bound ≤ ``GOOD_RATIO``·nominal (unless
    a widened prior is not confirmed by the cross-validation); otherwise a session that lost a
    whole point (``dropped``: another tool, a moved fixture) is NOT-BETTER, as the bound describes
    the model and the session has shown an error it does not; else WEAK.

    A bound that reaches nominal is still a sure improvement (WEAK, never GOOD) when the chance
    that the result is worse than nominal, ``worse`` (:func:`worse_probability`), is below
    ``WORSE_ALPHA`` and the fit's RMS ``change`` of the workspace tips [m] is within the bound plus
    the nominal figure (a change beyond both is not what the tolerances and the noise allow: a
    wrong fit inflates it). The bound counts in full what only the tolerances hold, and the nominal
    model shares that error: humanoid legs (talos, 4 x 12) came out NOT-BETTER at a bound of
    2.5 mm against 1.5 mm nominal while the result was 0.56 mm against 1.4 mm.
    """
    if not spread >= MIN_SPREAD:
        return NOT_BETTER, (f"cannot be judged: the configurations within the joint limits hold the tool tip within "
                            f"{spread * 1e3:.3f} mm of one place (joint limits of zero width, e.g. a <limit> without "
                            "lower/upper?), so every error over them is zero")
    if not nominal >= MIN_NOMINAL:
        return NOT_BETTER, "cannot be judged: the nominal model's reference error is zero, so nothing shows an improvement"
    if points < checks.MIN_POINTS:
        return NOT_BETTER, f"{points} fixed point only: nothing checks the fit away from it"
    if noise > NOISE_LIMIT:
        return NOT_BETTER, (f"the calibrated tips still scatter {noise * 1e3:.3f} mm per axis about their points, more "
                            f"than touch noise (limit {NOISE_LIMIT * 1e3:g} mm): the points are not met by one arm and "
                            "one tool")
    by_data = False
    if not bound < nominal:
        if not (worse < WORSE_ALPHA and change <= bound + nominal):
            return NOT_BETTER, "the calibrated arm might be worse than nominal"
        by_data = True
    if widened and points < CROSSVAL_POINTS:
        return NOT_BETTER, ("better than nominal by the bound, but the data put the arm beyond its tolerances and no "
                            "point checks the others, so not surely")
    if bound <= GOOD_RATIO * nominal and not (widened and not crossval_agrees):
        return GOOD, ""
    if dropped:
        return NOT_BETTER, (f"better than nominal by the bound, but the session lost point(s) {', '.join(dropped)}, "
                            "so not surely")
    if widened and not crossval_agrees:
        return WEAK, ("a sure improvement, but the data put the arm beyond its tolerances and the cross-validation "
                      "does not confirm it, so at best WEAK")
    if by_data:
        return WEAK, (f"a sure improvement by the data (they move the arm {change * 1e3:.3f} mm from nominal; the "
                      f"chance that it is worse than nominal is {_percent(worse)}), though the 'up to' figure reaches "
                      "nominal: it counts in full the directions only the tolerances hold, whose error the nominal "
                      "model shares")
    return WEAK, "a sure improvement, not yet a good one"


def _percent(p: float) -> str:
    """A small probability in words: "0.4 %", "below 0.1 %"."""
    return "below 0.1 %" if p < 1e-3 else f"{p * 100:.1f} %"


def outcome(bound: float, nominal: float, points: int, widened: bool = False, crossval_agrees: bool = True,
            dropped: bool = False, noise: float = 0.0) -> str:
    """The word of :func:`decide` alone (``dropped``: whether a point was lost)."""
    return decide(bound, nominal, points, widened, crossval_agrees, ("a point",) if dropped else (), noise)[0]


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


WORSE_ALPHA = 0.01
"""A calibration whose bound reaches nominal is still a sure improvement (WEAK) when the data put
the chance that it is worse than nominal (:func:`worse_probability`) below this."""


def worse_probability(change: np.ndarray, J: np.ndarray, cov: np.ndarray, bias: np.ndarray, Q: np.ndarray,
                      directions: tuple[np.ndarray, ...] | list[np.ndarray] = ()) -> float:
    """Probability that the calibrated model's workspace error exceeds the nominal model's.

    ``change`` (3K,): the calibrated tips minus the nominal model's over K configurations [m]
    (base frame; the directions Q (3K, q) are aligned away). The calibrated model's error e (the
    truth's tips minus its own) is J_⊥δ with δ ~ N(±``bias``, ``cov``) (solver units, J (3K, P) the
    tip Jacobian), plus independent errors along ``directions`` (each (3K,), its one-σ effect on
    the tips [m]: the length scale, a known distance's slip). The nominal model's error is then
    e + d (d = ``change``, aligned), so the result is the worse of the two only if
    ‖e‖² > ‖e + d‖², i.e. ⟨d, e⟩ < −‖d‖²/2, where ⟨d, e⟩ is normal with variance
    (J_⊥ᵀd)ᵀ cov (J_⊥ᵀd) + Σ⟨d, g_i⟩². The prior's pull is counted against the result: its mean is
    taken as −|⟨d, J_⊥ bias⟩| (the pull leaves the estimate short of the truth along the change,
    which would help, but the estimate stands in for the truth in it).

    Unlike the bound, this reads how far the data move the arm from nominal: where only the
    tolerances hold a direction, the nominal and the calibrated model share its error, which the
    bound counts against the result in full. :func:`decide` uses it only after its other checks
    (tips that meet their points, enough points), with the fit's change within reach of the bound
    and the nominal figure (a wrong fit inflates the change).
    """
    d = change - Q @ (Q.T @ change)
    dd = float(d @ d)
    if not dd > 0.0:
        return 1.0
    Jp = J - Q @ (Q.T @ J)
    v = Jp.T @ d
    var = float(v @ cov @ v)
    for g in directions:
        var += float((g - Q @ (Q.T @ g)) @ d) ** 2
    margin = dd / 2.0 - abs(float(d @ (Jp @ bias)))
    if not var > 0.0:
        return 0.0 if margin > 0.0 else 1.0
    return 0.5 * math.erfc(margin / math.sqrt(2.0 * var))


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
