"""What a calibration returns: the calibrated model, its uncertainty, the solve, and the checks.

Conventions (the whole library): lengths in metres, angles in radians; ``T_a_b`` is the 4×4 pose
of frame b in frame a (so ``T_a_c = T_a_b @ T_b_c``); tips are in the robot's base frame.

:class:`CalibrationResult` groups

- ``model`` (:class:`CalibratedModel`): the corrected chain and tool tip, with ``tips(angles)``,
  ``write_urdf(path)`` and ``dh_table()``;
- ``uncertainty`` (:class:`Uncertainty`): parameter standard deviations, noise level, predicted
  tip error, conditioning, prior-dominated directions;
- ``solve`` (:class:`SolveSummary`): the solver's state and history;
- ``scatter`` (:class:`Scatter`): the pivot criterion and per-point scatter before and after;
- ``quality`` (:class:`Quality`): the checks and the verdict; ``rejections``: rows left out.
"""

from __future__ import annotations

import math
from dataclasses import field
from pathlib import Path

import numpy as np

from .._records import record
from ..model import dh
from ..model.robot import Robot
from ..session.data import Dataset
from . import checks, identify
from . import verdict as verdict_rules
from .crossval import CrossValidation
from .outliers import RobustWeights
from .verdict import GOOD, NOT_BETTER, NominalReference


@record(frozen=True)
class Rejection:
    """A row left out of the fit: CSV ``line``, its ``point`` label, the ``stage`` that found it
    (``screen``: at nominal, before the fit; ``fit``: after the data-only fit), its tip's distance
    [m] to the point, and the reason in words."""

    line: int
    point: str
    stage: str
    distance: float
    reason: str


@record(frozen=True)
class ComplianceChoice:
    """Whether joint compliance (q + c·τ_gravity) earned its parameters: ``used``, the log Bayes
    factor for it (None if not fitted), the fitted compliances [rad/Nm] per joint and their
    standard deviations (when used), and the reason in words."""

    used: bool
    log_bayes_factor: float | None
    values: dict[str, float]
    reason: str
    std: dict[str, float] = field(default_factory=dict)


@record(frozen=True)
class Quality:
    """What the checks found, and the verdict. Lengths in m.

    Attributes:
        predicted_workspace_rms: expected tool-tip error of the calibrated model over random
            configurations within the joint limits, base frame aligned (posterior mean squared
            error: covariance plus the prior's pull).
        nominal_workspace_rms: the nominal model's (URDF + pivot TCP) expected error over the
            same configurations, the verdict's reference: from the tolerances, or from the
            nominal scatter in the session when that is smaller (``nominal`` has both and says
            which); never the change the fit makes (which a wrong fit inflates).
        prior_test: misfit the tolerance prior imposes on the data (None without a prior).
        distance_tests: each known distance against the data and nominal lengths without it.
        notes: things the user should know (lines of text).
        predicted_workspace_bound: the prediction with the tolerances taken twice as loose where
            only they hold a direction; the verdict compares this with nominal.
        outcome: ``GOOD`` (bound ≤ 0.5 × nominal), ``WEAK`` (bound < nominal: a sure improvement,
            not yet a good one) or ``NOT-BETTER`` (bound ≥ nominal: it might make the arm worse;
            written only on request), see :mod:`urdfcal.fit.verdict`.
        nominal: both nominal figures and which one is used.
        crossval: the leave-one-point-out tests (None when not run).
        advice: what would make a result short of GOOD better, in words.
        fit_change_rms: the RMS tip change the calibration makes over the workspace (base
            aligned): information only, the verdict does not use it.
    """

    predicted_workspace_rms: float
    nominal_workspace_rms: float
    prior_test: checks.PriorTest | None
    distance_tests: list[checks.DistanceTest]
    notes: list[str] = field(default_factory=list)

    points: int = 0
    prior_scale: dict[str, float] | None = None
    """Evidence-chosen widening of the stated tolerances per family (None without a prior)."""
    compliance: ComplianceChoice | None = None
    """The compliance decision, when compliance was considered."""
    predicted_workspace_bound: float | None = None
    scale_share: float = 0.0
    """Fraction of the bound's variance that is the length scale (no known distance)."""
    outcome: str = ""
    nominal: NominalReference | None = None
    crossval: CrossValidation | None = None
    advice: str = ""
    fit_change_rms: float | None = None
    judgement: verdict_rules.Judgement | None = None
    """The verdict (:func:`urdfcal.fit.verdict.decide`): its word, figures, bound in parts and reason."""

    @property
    def bound(self) -> float:
        """The figure the verdict compares with nominal [m] (the bound, else the expectation)."""
        return self.predicted_workspace_rms if self.predicted_workspace_bound is None else self.predicted_workspace_bound

    def _figures(self) -> tuple[str, str, str, float]:
        """The printed figures (expected, bound, nominal in mm, 3 decimals) and their ratio,
        computed from the printed figures themselves."""
        pred, bound, nom = (f"{v * 1e3:.3f}" for v in (self.predicted_workspace_rms, self.bound,
                                                        self.nominal_workspace_rms))
        ratio = float(bound) / float(nom) if float(nom) > 0 else math.inf
        return pred, bound, nom, ratio

    @property
    def improvement(self) -> float:
        """Bound / nominal workspace error (as printed): ≤ 0.5 GOOD, < 1 WEAK, else NOT-BETTER."""
        return self._figures()[3]

    def verdict_outcome(self) -> str:
        """``GOOD``, ``WEAK`` or ``NOT-BETTER`` (recomputed from the figures if not set)."""
        if self.outcome:
            return self.outcome
        from .verdict import outcome

        return outcome(self.bound, self.nominal_workspace_rms, self.points)

    @property
    def good(self) -> bool:
        return self.verdict_outcome() == GOOD

    @property
    def weak(self) -> bool:
        """Anything short of GOOD (WEAK or NOT-BETTER); ``improves`` says whether it is written."""
        return not self.good

    @property
    def improves(self) -> bool:
        """The bound beats nominal (GOOD or WEAK): a sure improvement, written by default."""
        return self.verdict_outcome() != NOT_BETTER

    def verdict(self) -> str:
        """One line, ``GOOD: …``, ``WEAK: …`` or ``NOT-BETTER: …``: expected error, its bound and
        the nominal error over the workspace (mm), the bound's ratio to nominal, and for anything
        short of GOOD its reason and the advice that would make it better
        (:meth:`urdfcal.fit.verdict.Judgement.line`)."""
        if self.judgement is not None:
            return self.judgement.line()
        word = self.verdict_outcome()
        return verdict_rules.Judgement(word, self.predicted_workspace_rms, self.bound, self.nominal_workspace_rms,
                                       advice=self.advice, points=self.points, reference=self.nominal).line()


@record(frozen=True)
class CalibratedModel:
    """The calibrated chain of ``robot``: DH parameters ``params`` (n, 5) and the tool tip
    ``tcp`` [m, tool frame]; ``tcp_nominal`` is the pivot tip of the nominal model (the nominal
    model a user has without calibrating is ``chain.params`` with ``tcp_nominal``)."""

    robot: Robot
    chain: dh.DHChain
    params: np.ndarray
    tcp: np.ndarray
    tcp_nominal: np.ndarray
    compliance: np.ndarray | None = None
    """(n,) joint compliances [rad/Nm] (q_eff = q + c·τ_gravity), None if not used. A URDF
    cannot carry them: the written URDF is the geometry; use :meth:`tips` for the full model."""

    @property
    def phi(self) -> np.ndarray:
        """(5n + 3,) all parameters: params.ravel() followed by the tip."""
        return np.concatenate([self.params.ravel(), self.tcp])

    def tips(self, angles: np.ndarray) -> np.ndarray:
        """Tool tips (N, 3) [m, base frame] of the calibrated model at chain angles (N, n)
        (with the joint compliance under gravity, if the model has it)."""
        from .cost import model_tips

        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        if self.compliance is not None:
            angles = angles + self.compliance * self.robot.gravity_torques(angles)
        return model_tips(self.robot, self.chain, self.params, self.tcp, angles)

    def nominal_tips(self, angles: np.ndarray) -> np.ndarray:
        """Tool tips (N, 3) [m, base frame] of the nominal model with its pivot tip."""
        from .cost import model_tips

        return model_tips(self.robot, self.chain, self.chain.params, self.tcp_nominal, angles)

    def dh_table(self) -> list[dict]:
        """Rows ``{name, type, theta, d, a, alpha, beta}`` of the calibrated chain (m, rad)."""
        return dh.table(self.chain, self.params)

    def urdf(self, out_path: Path | str = "calibrated.urdf", tcp_name: str = "tcp", provenance: str | None = None) -> bytes:
        """The corrected URDF's bytes (mesh paths relative to ``out_path``'s folder)."""
        from ..model.urdf_writer import calibrated_model, check_tcp_name, render_model_urdf

        check_tcp_name(tcp_name, self.robot)
        model, T_jointn_tool = calibrated_model(self.robot, self.chain, self.params)
        return render_model_urdf(self.robot, model, T_jointn_tool, self.tcp, Path(out_path), tcp_name,
                                 provenance=provenance)

    def write_urdf(self, path: Path | str, tcp_name: str = "tcp", force: bool = False,
                   provenance: str | None = None, inputs: tuple = ()) -> Path:
        """Write the corrected URDF (atomically; the robot's files and ``inputs`` are never
        overwritten, an existing file only with ``force``). Returns the path."""
        from ..files import OutputPlan

        path = Path(path)
        with OutputPlan([*self.robot.source_files, *inputs], force=force) as plan:
            plan.file(path, "write_urdf")  # messages: "write_urdf PATH: ..." (the path once)
            plan.stage(path, self.urdf(path, tcp_name, provenance))
            plan.publish()
        return path


@record(frozen=True)
class Uncertainty:
    """How well the session determines the result.

    Attributes:
        std: (5n + 3,) standard deviation of each parameter [m or rad], 0 where held.
        sigma: noise level of the data-only fit [m per axis].
        predicted_tip_rms: RMS tip error [m] the covariance predicts at the session's samples.
        condition_number: of the column-normalised data Jacobian at the solution.
        damped: kinematic directions where the prior outweighs the data.
    """

    std: np.ndarray
    sigma: float
    predicted_tip_rms: float
    condition_number: float
    damped: list[dict] = field(default_factory=list)


@record(frozen=True)
class SolveSummary:
    """The final Levenberg–Marquardt stage: solution ``x`` (solver units: identified parameters
    / tolerance), ``cost`` (half the sum of squared residuals), Jacobian ``jac``, status and
    message (scipy's codes), kinematics ``passes`` of all stages, and the accepted points of
    every stage as ``(stage, passes, cost)``."""

    x: np.ndarray
    cost: float
    jac: np.ndarray
    status: int
    message: str
    passes: int
    history: list[tuple[str, int, float]] = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.status > 0


@record(frozen=True)
class Scatter:
    """The pivot criterion J = Σ_g Σ_{j<l} ‖x_j − x_l‖² [m²] and each point's RMS distance to its
    mean [m], at nominal (with the pivot tip) and calibrated, on the fitted rows."""

    criterion_before: float
    criterion_after: float
    rms_before: np.ndarray
    rms_after: np.ndarray


@record(frozen=True)
class CalibrationResult:
    """Outcome of :func:`urdfcal.calibrate` (see the module docstring for the groups)."""

    model: CalibratedModel
    uncertainty: Uncertainty
    solve: SolveSummary
    scatter: Scatter
    quality: Quality
    dataset: Dataset  # the rows fitted (rejected rows left out)
    selection: identify.Selection
    names: list[str]
    rejections: list[Rejection] = field(default_factory=list)
    robust: RobustWeights | None = None
    """The robust stage's weights per fitted row (``dataset`` order) and limits (None when
    ``reject_outliers=False``)."""

    @property
    def outliers(self) -> list[int]:
        """CSV line numbers of the rejected rows, sorted."""
        return sorted(r.line for r in self.rejections)

    @property
    def identified_names(self) -> list[str]:
        """Names (e.g. ``elbow_joint.a``) of the identified parameters, in φ order."""
        return [self.names[i] for i in self.selection.identified]

    def report(self) -> dict:
        """The JSON-ready report (keys: docs/data-formats.md, "JSON report")."""
        from .report import build_report

        return build_report(self.model.robot, self.dataset, self)

    def summary(self) -> str:
        """A short human-readable before/after summary, with the verdict."""
        from .report import summary_lines

        return "\n".join(summary_lines(self.report()))

    def write_urdf(self, path: Path | str, tcp_name: str = "tcp", force: bool = False, write_not_better: bool = False,
                   require_good: bool = False, accept_weak: bool | None = None) -> Path:
        """Write the corrected URDF (see :meth:`CalibratedModel.write_urdf`), as ``urdfcal
        calibrate`` would: a result that may not improve on nominal (NOT-BETTER) only with
        ``write_not_better=True``, anything short of GOOD not at all with ``require_good=True``; the
        session's own data file is never replaced (not even with ``force``). ``accept_weak`` is the
        old name of ``write_not_better`` (deprecated: it never concerned WEAK results).

        Raises:
            CalibrationError: the verdict does not allow writing (the message names the argument).
            OutputError: the path is an input, or exists without ``force``.
        """
        from ..errors import CalibrationError

        if accept_weak is not None:
            import warnings

            warnings.warn("write_urdf(accept_weak=...) is renamed write_not_better=...: it writes a NOT-BETTER result",
                          DeprecationWarning, stacklevel=2)
            write_not_better = write_not_better or bool(accept_weak)
        q = self.quality
        if require_good and not q.good:
            raise CalibrationError(f"verdict: {q.verdict()} (nothing written: require_good=True)")
        if not q.improves and not write_not_better:
            raise CalibrationError(f"verdict: {q.verdict()} (nothing written; write_not_better=True writes it anyway)")
        source = self.dataset.source
        return self.model.write_urdf(path, tcp_name, force, inputs=() if source is None else (source,))
