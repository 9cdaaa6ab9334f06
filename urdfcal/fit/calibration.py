"""The calibration: screening, pivot TCP, identifiable set, Levenberg–Marquardt ML then MAP fit,
and the checks that keep the result honest.

0. Screening at nominal (:mod:`urdfcal.fit.screen`): rows centimetres off their point (wrong label,
   encoder glitch, far mis-touch) are left out and reported; known distances are checked against
   the nominal model (:func:`urdfcal.fit.checks.distance_at_nominal`).
1. TCP by linear pivot calibration on the nominal model.
2. Identified parameters by pivoted QR at the start point (:mod:`urdfcal.fit.identify`).
3. A data-only Levenberg–Marquardt fit (:mod:`urdfcal.fit.lm`, analytic Jacobian) of the
   identified parameters from nominal; its scatter gives the noise level σ̂² = ‖r‖² / dof.
   If its residuals are likelier Student-t than Gaussian, Student-t weights by IRLS, rows
   beyond a heavy-tailed limit left out (:mod:`urdfcal.fit.outliers`); the later stages fit the
   weighted rows and take the noise level with an effective number of degrees of freedom.
4. A MAP fit adding prior residuals σ̂·(φ − φ_nominal)/σ_prior for the kinematic parameters
   (manufacturing tolerances). With clean data σ̂ → 0 and the prior vanishes; with a short
   session it holds the weak combinations near nominal instead of fitting noise into them.
5. Uncertainty σ̂²(JᵀJ + prior)⁻¹ and the tip error it predicts, in the session and over the
   workspace.
6. Checks (:mod:`urdfcal.fit.checks`): a plausible perturbation of nominal (else a degenerate model:
   refused), tolerances consistent with the data, known distances consistent with the arm's own
   scale; leave-one-point-out cross-validation (:mod:`urdfcal.fit.crossval`: a point the others
   disagree with is named and dropped, and everything redone); and the verdict
   (:mod:`urdfcal.fit.verdict`): GOOD, WEAK or NOT-BETTER against a nominal error taken from the
   tolerances and the nominal scatter, never from the fit's own change.

Variables are solved in units of their tolerance (u = (φ − φ_nominal)/σ), so the problem is well
scaled for LM whatever the mix of metres and radians.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from dataclasses import fields as dataclass_fields

import numpy as np

from .._records import record
from ..errors import CalibrationError, DataError, RobotError
from ..model import dh
from ..model.robot import MIN_TOLERANCE, Robot, ToleranceSpec, check_tolerance, check_tolerance_joints
from ..session.data import Dataset, check_distance_units
from . import checks, crossval, identify, lm, plausible, verdict
from .cost import ChainKinematics, PivotProblem
from .objective import FINAL_FTOL, ML_FTOL, Compliance, Objective, PassCounter, Progress
from .outliers import RobustWeights, robust_fit
from .pivot import pivot_tcp
from .result import CalibratedModel, CalibrationResult, ComplianceChoice, Quality, Rejection, Scatter, SolveSummary, Uncertainty
from .screen import Screening, screen_rows
from .tolerances import (
    DEFAULT_OFFSET,
    DEFAULT_ROTATION,
    DEFAULT_TRANSLATION,
    OriginTolerances,
    PriorCovariance,
    origin_jacobian,
    whitening,
)

__all__ = ["Prior", "PriorModel", "MIN_TOLERANCE", "calibrate", "CalibrationResult", "Rejection", "Quality"]

TCP_SCALE = 0.01
"""m: solver unit for the tip coordinates (no prior on the tip)."""

@record(frozen=True)
class Prior:
    """Tolerances (one standard deviation) of the URDF's chain joint origins, in SI units.

    ``xyz`` [m per axis] and ``rpy`` [rad per axis] of each chain joint's ``<origin>``, ``offset``
    [rad; a prismatic joint's in m] of its zero; ``joints`` per-joint overrides
    ``{"elbow_joint": {"xyz": 2e-3, "rpy": ..., "offset": ...}}``. ``None`` takes the robot
    profile's ``[tolerances]`` (:class:`urdfcal.model.robot.ToleranceSpec`), else the defaults
    1 mm, 0.1°, 0.3° (1 mm for a prismatic zero): the distribution
    :func:`urdfcal.design.simulate.perturb` draws true arms from. A per-joint value (profile or
    ``joints``) wins over a global one; ``joints`` wins over the profile. The fit's prior is the
    covariance these imply for the DH/Hayati parameters (:mod:`urdfcal.fit.tolerances`).

    ``enabled=False`` gives the plain least-squares fit. With ``adaptive`` (the default) the
    tolerances are the starting scale: the data widen each family's (translation, rotation,
    offset; :func:`checks.evidence_scales`) when the arm is further off than stated;
    ``adaptive=False`` keeps them fixed (and refuses data that contradict them).
    """

    xyz: float | None = None
    rpy: float | None = None
    offset: float | None = None
    joints: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    enabled: bool = True
    adaptive: bool = True

    def __post_init__(self):
        for name in ("xyz", "rpy", "offset"):
            value = getattr(self, name)
            if value is not None:
                _check_tolerance(value, f"prior tolerance '{name}'")
        for joint, table in dict(self.joints).items():
            for key, value in dict(table).items():
                if key not in ("xyz", "rpy", "offset"):
                    raise CalibrationError(f"prior tolerance override for joint '{joint}': unknown key '{key}' "
                                           "(use xyz, rpy, offset)")
                _check_tolerance(value, f"prior tolerance '{key}' of joint '{joint}'")

    def origin_tolerances(self, robot: Robot) -> OriginTolerances:
        """Per chain joint (n,) translation [m], rotation [rad] and offset [rad; m prismatic] σ."""
        spec = robot.tolerances
        check_tolerance_joints(ToleranceSpec(joints={k: dict(v) for k, v in self.joints.items()}),
                               robot.joint_names, "Prior(joints=...)")
        glob = {
            "xyz": self.xyz if self.xyz is not None else spec.xyz if spec.xyz is not None else DEFAULT_TRANSLATION,
            "rpy": self.rpy if self.rpy is not None else spec.rpy if spec.rpy is not None else DEFAULT_ROTATION,
        }
        rev_offset = self.offset if self.offset is not None else spec.offset if spec.offset is not None else DEFAULT_OFFSET
        n = robot.n_joints
        out = {"xyz": np.empty(n), "rpy": np.empty(n), "offset": np.empty(n)}
        for k, (name, prismatic) in enumerate(zip(robot.joint_names, robot.prismatic)):
            own = {**spec.joints.get(name, {}), **dict(self.joints.get(name, {}))}
            out["xyz"][k] = own.get("xyz", glob["xyz"])
            out["rpy"][k] = own.get("rpy", glob["rpy"])
            out["offset"][k] = own.get("offset", out["xyz"][k] if prismatic else rev_offset)
        return OriginTolerances(out["xyz"], out["rpy"], out["offset"])


def _check_tolerance(value, what: str) -> None:
    """The profile's tolerance rule (:func:`urdfcal.model.robot.check_tolerance`) for a ``Prior``
    argument: a CalibrationError naming ``what``."""
    try:
        check_tolerance(value, what)
    except RobotError as exc:
        raise CalibrationError(str(exc)) from None


FALLBACK_SCALE = (float(np.deg2rad(0.1)), 1e-3, 1e-3, float(np.deg2rad(0.1)), float(np.deg2rad(0.1)))
"""Solver unit per DH field (θ, d, a, α, β) for a parameter no origin error moves (prior σ 0)."""


@record(frozen=True)
class PriorModel:
    """The prior of one robot/chain under one :class:`Prior`, computed once per calibration:
    the per-joint origin tolerances, Σ_φ per family (:class:`tolerances.PriorCovariance`) and the
    solver unit of every φ (5n + 3): its prior σ (√diag Σ_φ), ``TCP_SCALE`` for the tool tip."""

    origin: OriginTolerances
    covariance: PriorCovariance
    scales: np.ndarray

    @staticmethod
    def of(robot: Robot, chain: dh.DHChain, prior: Prior) -> "PriorModel":
        origin = prior.origin_tolerances(robot)
        cov = PriorCovariance.of(origin_jacobian(robot, chain), origin)
        std = cov.std()
        fallback = np.tile(FALLBACK_SCALE, chain.n)
        scales = np.concatenate([np.where(std > MIN_TOLERANCE, std, fallback), np.full(3, TCP_SCALE)])
        return PriorModel(origin, cov, scales)


def calibrate(
    robot: Robot,
    dataset: Dataset,
    prior: Prior = Prior(),
    progress: Progress | None = None,
    max_iterations: int = 100,
    chain: dh.DHChain | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    reject_outliers: bool = True,
    compliance: bool = False,
    cross_validate: bool = True,
) -> CalibrationResult:
    """Calibrate ``robot``'s chain from a pivot ``dataset``.

    Args:
        prior: manufacturing tolerances (MAP); ``Prior(enabled=False)`` for plain least squares.
        progress: called as ``progress(stage, passes, cost)`` at each stage's start and after
            each accepted LM step; ``passes`` counts kinematics passes so far (all stages).
        max_iterations: kinematics passes allowed per LM stage.
        start: optional (params, tcp) to start from instead of nominal + pivot TCP (the prior
            stays centred on nominal); used to compare with fits started from the truth.
        reject_outliers: screen rows at nominal (:mod:`urdfcal.fit.screen`) and leave out gross
            errors; after the fit, give rows Student-t weights when the residuals are likelier
            Student-t than Gaussian and leave out those beyond the heavy-tailed limit
            (:mod:`urdfcal.fit.outliers`; ``result.robust`` has the weights).
        compliance: also consider joint compliance (q + c·τ_gravity per loaded joint); it is
            used only if the evidence favours it (``result.quality.compliance`` says).
        cross_validate: predict each point from the others (:mod:`urdfcal.fit.crossval`); a point
            they disagree with is named, dropped and the fit redone (``result.quality.crossval``).

    Raises:
        RobotError, DataError, CalibrationError: an argument of the wrong type or shape
            (:func:`check_arguments`, naming it).
        DataError: a known distance contradicts the data (unit, slip, labels), or the rows are a
            plan, not a recording (:mod:`urdfcal.fit.plausible`).
        CalibrationError: the session cannot determine the TCP or the parameters, the fit found
            a degenerate model, the tolerances contradict the data, or too little is left once
            the points the others disagree with are dropped.
    """
    check_arguments(robot, dataset, prior, max_iterations)
    memo = _arm_memo(robot) if chain is None else None  # a chain of the caller's: nothing kept
    if memo is not None:
        chain = memo.chain
    assert chain is not None
    shared = _Shared(robot, chain, prior, memo=memo)
    carried: tuple[list[Rejection], list[str]] = ([], [])
    current = dataset
    thinned: set[str] = set()  # points whose mis-touched rows were left out once already
    while True:
        try:
            return _calibrate_session(robot, chain, current, prior, progress, max_iterations, start, reject_outliers,
                                      compliance, cross_validate, carried, shared)
        except _Disagrees as exc:
            if exc.test.label not in thinned and (thin := _mistouched_rows(current, exc, carried)) is not None:
                thinned.add(exc.test.label)
                current = thin
            else:
                current = _drop_point(current, exc.test, exc.cv, carried)


class _Shared:
    """What the sessions of one :func:`calibrate` call share (a point the cross-validation drops,
    or rows the fit rejects, redo the session on the same arm): the prior model, the structural
    parameter count per "has a known distance", and the workspace configurations' kinematics —
    each computed when first asked for, then kept. ``kinematics``: a session's, whose Pinocchio
    model and chain constants the workspace's share (:meth:`ChainKinematics.with_angles`; set by
    the first session); ``memo``: what earlier calibrations of this robot kept
    (:func:`_arm_memo`), if the chain is its own. (Plain classes here and in :class:`_ArmMemo`:
    a dataclass's generated code costs a process's imports ~0.4 ms each.)"""

    def __init__(self, robot: Robot, chain: dh.DHChain, prior: Prior, memo: "_ArmMemo | None" = None):
        self.robot, self.chain, self.prior, self.memo = robot, chain, prior, memo
        self._prior_model: PriorModel | None = None
        self._structural: dict[bool, int] = {}
        self._workspace: ChainKinematics | None = None
        self.kinematics: ChainKinematics | None = None

    def prior_model(self) -> PriorModel:
        """Σ_φ once per calibration: one batched conversion (:meth:`PriorModel.of`); kept with the
        arm between calibrations."""
        if self._prior_model is None:
            key = _prior_key(self.prior)
            known = self.memo.prior_models.get(key) if self.memo is not None else None
            self._prior_model = PriorModel.of(self.robot, self.chain, self.prior) if known is None else known
            if self.memo is not None:
                self.memo.prior_models[key] = self._prior_model
        return self._prior_model

    def structural_count(self, has_distance: bool) -> int:
        """:func:`identify.structural_count` at the prior model's scales, on the workspace's first
        configurations (the same generic ones) with the workspace's nominal regressor, which the
        nominal reference needs anyway."""
        if has_distance not in self._structural:
            key = (_prior_key(self.prior), has_distance)
            known = self.memo.structural.get(key) if self.memo is not None else None
            if known is None:
                kinematics = None
                if checks.WORKSPACE_SAMPLES >= identify.STRUCTURAL_SAMPLES:
                    workspace = self.workspace()
                    workspace.tool_poses(self.chain.params, keep_jacobian=True)
                    kinematics = workspace.rows(np.arange(identify.STRUCTURAL_SAMPLES))
                known = identify.structural_count(self.robot, self.chain, self.prior_model().scales, has_distance,
                                                  kinematics)
                if self.memo is not None:
                    self.memo.structural[key] = known
            self._structural[has_distance] = known
        return self._structural[has_distance]

    def workspace(self) -> ChainKinematics:
        """Kinematics of the ``checks.WORKSPACE_SAMPLES`` workspace configurations (the spread, the
        nominal reference and the accuracy are predicted there)."""
        if self._workspace is None:
            angles = self.robot.spread_angles(checks.WORKSPACE_SAMPLES)
            self._workspace = (ChainKinematics(self.robot, self.chain, angles) if self.kinematics is None
                               else self.kinematics.with_angles(angles))
            if self.memo is not None:
                if self.memo.workspace_nominal is None:  # the nominal arm's pass there, kept with the arm
                    self._workspace.tool_poses(self.chain.params, keep_jacobian=True)
                    self.memo.workspace_nominal = self._workspace.recall(self.chain.params)
                else:
                    self._workspace.remember(self.chain.params, self.memo.workspace_nominal)
        return self._workspace


ARM_MEMORY = 4
"""Robots whose arm-only results (:class:`_ArmMemo`) are kept between calibrations (most recent)."""


class _ArmMemo:
    """What a calibration computes from the arm (and the prior) alone, kept between calibrations
    of one Robot object — the record loop judges its session after every row: the DH chain, the
    prior model and the structural count by prior (and "has a known distance"), and the
    workspace configurations' nominal poses and regressor. Valid while the robot's
    ``fingerprint`` (:func:`_arm_fingerprint`) is unchanged."""

    def __init__(self, fingerprint: bytes, chain: dh.DHChain):
        self.fingerprint, self.chain = fingerprint, chain
        self.prior_models: dict[str, PriorModel] = {}
        self.structural: dict[tuple[str, bool], int] = {}
        self.workspace_nominal: tuple[np.ndarray, np.ndarray] | None = None


_ARMS: dict[int, tuple] = {}
"""id(robot) → (weak reference to it, its :class:`_ArmMemo`), oldest first."""


def _arm_memo(robot: Robot) -> _ArmMemo:
    """The :class:`_ArmMemo` of ``robot``: the one kept from an earlier calibration if the robot is
    the same object and unchanged (:func:`_arm_fingerprint`), else a new one with its chain."""
    import weakref

    fingerprint = _arm_fingerprint(robot)
    held = _ARMS.pop(id(robot), None)
    if held is not None and held[0]() is robot and held[1].fingerprint == fingerprint:
        memo = held[1]
    else:
        memo = _ArmMemo(fingerprint, dh.chain_from_robot(robot))
    _ARMS[id(robot)] = (weakref.ref(robot), memo)
    while len(_ARMS) > ARM_MEMORY:
        _ARMS.pop(next(iter(_ARMS)))
    return memo


def _arm_fingerprint(robot: Robot) -> bytes:
    """What the arm-only results depend on, as bytes: the names, frames, joints and tolerances, the
    reference configuration, the URDF text, the model object and every joint placement, joint
    limit and the base and tool frames' placements (a model changed in place changes it)."""
    model = robot.model
    parts = [repr((robot.name, robot.base_frame, robot.tool_frame, list(robot.joint_ids), list(robot.joint_names),
                   list(robot.joint_types), robot.tolerances, id(model), hash(robot.urdf_xml))).encode(),
             np.asarray(robot.q_reference, dtype=float).tobytes(),
             np.asarray(model.lowerPositionLimit).tobytes(), np.asarray(model.upperPositionLimit).tobytes()]
    parts += [model.jointPlacements[i].homogeneous.tobytes() for i in range(model.njoints)]
    parts += [model.frames[i].placement.homogeneous.tobytes() for i in (robot.base_frame_id, robot.tool_frame_id)]
    return b"".join(parts)


def _prior_key(prior: Prior) -> str:
    """A key for what :meth:`PriorModel.of` reads of a prior (its tolerances and overrides)."""
    return repr((prior.xyz, prior.rpy, prior.offset,
                 sorted((k, sorted(dict(v).items())) for k, v in dict(prior.joints).items())))


class _Disagrees(Exception):
    """Internal: the cross-validation names a point the others disagree with (caught in calibrate).
    ``robust`` and ``dataset``: the robust stage's weights and the rows they belong to (None when
    the stage did not run)."""

    def __init__(self, test: crossval.PointTest, cv: crossval.CrossValidation):
        super().__init__(test.label)
        self.test, self.cv = test, cv
        self.robust: RobustWeights | None = None
        self.dataset: Dataset | None = None


MISTOUCH_WEIGHT = 0.1
"""A row the robust stage weighs below this (a t weight: 3√ν t-scales out, 5.2 at ν = 3) counts as a
mis-touch when its point fails the cross-validation: those rows are left out and the point is
tested again before it is dropped whole. Two or three 1 mm mis-touches among a point's twelve rows
otherwise cost the whole point and withhold the session (44 of 576 battery sessions an oracle
calibrates, ``scripts/structured_mistakes.py``); a structured error (a second tool, a fixture that
moved) either has no such rows or fails again without them."""


MISTOUCH_SHARE = 1.0 / 3.0
"""At most this share of a failed point's rows is left out as mis-touches before the point is
tested again (four of twelve); a point with more such rows is dropped whole: half of a point's
rows weighed as mis-touches is a fixture that moved half-way, and leaving out the low-weight half
kept some of the moved rows at moderate weights and under-stated the bound (10 more claims the
truth broke in 192 moved-fixture sessions at one half, against 30 fewer refusals)."""


def _mistouched_rows(ds: Dataset, exc: _Disagrees, carried: tuple[list[Rejection], list[str]]) -> Dataset | None:
    """``ds`` without the failed point's rows the robust stage weighed as mis-touches (at least one,
    at most ``MISTOUCH_SHARE`` of the point's rows), each reported in ``carried`` (stage ``crossval``); None when
    there are none to try."""
    robust, working, test = exc.robust, exc.dataset, exc.test
    if robust is None or working is None or len(robust.weights) != working.n_samples:
        return None
    rows = working.group == working.labels.index(test.label)
    low = np.flatnonzero(rows & (robust.weights < MISTOUCH_WEIGHT))
    if not 0 < len(low) <= int(rows.sum()) * MISTOUCH_SHARE:
        return None
    drop = np.isin(ds.lines, working.lines[low])
    if not drop.any():
        return None
    rejections, notes = carried
    for j in low:
        rejections.append(Rejection(
            int(working.lines[j]), test.label, "crossval", float(robust.distances[j]),
            f"{robust.distances[j] * 1e3:.2f} mm from its point, weight {robust.weights[j]:.2f}: a mis-touch? its point "
            f"{test.label} disagreed with the others (test {test.statistic:.0f} > {test.limit:.0f}); left out and the "
            "point tested again without it"))
    notes.append(f"point {test.label} disagreed with {crossval.others_text(working.labels, test.label)} (test "
                 f"{test.statistic:.0f} > {test.limit:.0f}); its {len(low)} row(s) weighed as mis-touches were left out "
                 "and the point tested again")
    return ds.subset(~drop)


def _drop_point(ds: Dataset, test: crossval.PointTest, cv: crossval.CrossValidation,
                carried: tuple[list[Rejection], list[str]]) -> Dataset:
    """``ds`` without the point the others disagree with (its rows reported), or a refusal when
    fewer than two points are left."""
    rejections, notes = carried
    label = test.label
    why = (f"{label} disagrees with {crossval.others_text(ds.labels, label)}: recorded with another tool, or the "
           f"fixture moved? (predicted from the others its tips scatter {test.rms * 1e3:.2f} mm RMS against a noise "
           f"of {test.sigma * 1e3:.3f} mm: test {test.statistic:.0f} > {test.limit:.0f})")
    g = ds.labels.index(label)
    rows = ds.group == g
    if ds.n_points - 1 < checks.MIN_POINTS:
        raise CalibrationError(f"{why}; without it {ds.n_points - 1} point is left, too little to calibrate: "
                               "record the points again with one tool and fixed fixtures")
    for j in np.flatnonzero(rows):
        rejections.append(Rejection(int(ds.lines[j]), label, "crossval", test.rms, f"its point {why}"))
    notes.append(f"point {why}: dropped, and the fit redone without it")
    sub = ds.subset(~rows)
    for d in ds.distances:
        if d not in sub.distances:
            notes.append(f"known distance {d.a}-{d.b} not used: its point {label} was dropped")
    return sub


def _calibrate_session(robot, chain, dataset, prior, progress, max_iterations, start, reject_outliers, compliance,
                       cross_validate, carried, shared: _Shared | None = None) -> CalibrationResult:
    """One calibration of ``dataset`` (see :func:`calibrate`); raises ``_Disagrees`` when the
    cross-validation names a point to drop. ``shared``: what the sessions of one calibrate call share."""
    shared = _Shared(robot, chain, prior) if shared is None else shared
    kin = ChainKinematics(robot, chain, dataset.angles) if shared.kinematics is None else \
        shared.kinematics.with_angles(dataset.angles)
    shared.kinematics = kin
    T_nominal = kin.tool_poses(chain.params, keep_jacobian=True)
    try:
        first_pivot = pivot_tcp(T_nominal, dataset.group, dataset.n_points)  # refuses orientations that cannot give a TCP
    except CalibrationError as exc:
        raise CalibrationError(f"{exc}{_units_hint(robot, dataset)}") from None
    pivot: tuple | None = first_pivot
    plausible.check_recorded(T_nominal, dataset, first_pivot)  # a plan's rows coincide exactly at nominal
    screening = screen_rows(T_nominal, dataset.group, dataset.n_points, tcp=first_pivot[0])
    _check_distances_at_nominal(dataset, screening)
    rejections: list[Rejection] = list(carried[0])
    notes: list[str] = list(carried[1])
    working = dataset
    if reject_outliers and screening.flagged.any():
        rejected = _left_out(dataset, screening.flagged, notes, "screening at nominal")
        rejections += _screen_rejections(dataset, screening, rejected)
        working = _subset(dataset, ~rejected, notes)
        _enough_points(dataset, working)
        kin = kin.with_angles(working.angles)
        pivot = None

    counter = PassCounter(progress=progress)
    prior_model = shared.prior_model()
    setup = _Setup.prepare(robot, chain, working, prior_model, start, kin, shared.structural_count, pivot)
    ml = setup.objective(counter, "fit")
    ml_ftol = ML_FTOL if prior.enabled else FINAL_FTOL
    sol = ml.solve(setup.u0, max_iterations, ml_ftol)
    robust: RobustWeights | None = None
    if reject_outliers:
        found, weighted, weighted_sol = robust_fit(ml, sol, max_iterations, ml_ftol, setup.dof)
        for _ in range(GROSS_PASSES):
            if not found.rejected.any():
                break
            rejected = _left_out(working, found.rejected, notes, "the fit")
            rejections += _fit_rejections(working, found, rejected)
            previous = setup.cols
            before = working
            working = _subset(working, ~rejected, notes)
            _enough_points(before, working)
            setup = _Setup.prepare(robot, chain, working, prior_model, start, setup.kin.with_angles(working.angles),
                                   counted=shared.structural_count)
            ml = setup.objective(counter, "refit")
            u_start = weighted_sol.x if np.array_equal(previous, setup.cols) else setup.u0
            sol = ml.solve(u_start, max_iterations, ml_ftol)
            found, weighted, weighted_sol = robust_fit(ml, sol, max_iterations, ml_ftol, setup.dof)
        # the later stages (compliance, MAP, uncertainty) fit the weighted rows, with the noise
        # level of the M-estimator (outliers.effective_dof); rows still beyond the gross limit
        # after GROSS_PASSES keep their (tiny) weights
        ml, sol, robust = weighted, weighted_sol, found
        setup = replace(setup, dof=found.effective_dof)
        if found.depth is not None and found.depth.found:
            notes.append(found.depth.note())
    choice = None
    if compliance:
        ml, sol, choice = _try_compliance(setup, robot, ml, sol, max_iterations, ml_ftol)
    try:
        result = _finish(setup, ml, sol, prior, counter, max_iterations, robot, rejections, notes, choice,
                         cross_validate, shared.workspace)
    except _Disagrees as exc:
        exc.robust, exc.dataset = robust, setup.dataset
        raise
    return result if robust is None else replace(result, robust=robust)


GROSS_PASSES = 3
"""Most rounds of gross rejection after the fit (each followed by a refit and a new robust stage)."""


SCALE_DOUBT = 2.0
"""Without a known distance, the bound takes the scale uncertainty of the nominal lengths this many
times larger (the one uncertainty no session reduces; on simulated arms 1.5 still let one session
in 48 through at 0.55x nominal)."""

COMPLIANCE_SCALE = 1e-4
"""rad/Nm: the compliance prior's standard deviation (and solver unit): industrial and
collaborative arms deflect 10⁻⁵–10⁻³ rad per Nm of gravity load."""

COMPLIANCE_MIN_TORQUE_SPREAD = 0.5
"""Nm: a joint whose gravity torque varies less than this (standard deviation over the samples)
gets no compliance: a constant torque only shifts its offset θ (e.g. a vertical first axis)."""


RADIANS_AS_DEGREES = np.deg2rad(2.0 * np.pi + 0.5)
"""rad: every revolute value within ±this (±6.8 deg) is what a radians file read as degrees gives."""


def _units_hint(robot: Robot, dataset: Dataset) -> str:
    """A clause for the TCP refusal when the revolute values look like radians read as degrees."""
    revolute = dataset.angles[:, ~robot.prismatic]
    if revolute.size and np.abs(revolute).max() <= RADIANS_AS_DEGREES:
        return (f" Every revolute value is within ±{np.rad2deg(RADIANS_AS_DEGREES):.1f} deg: is the file in radians "
                "but read as degrees? Then drop --degrees (degrees=False).")
    return ""


def check_arguments(robot, dataset, prior=Prior(), max_iterations: int = 100) -> None:
    """Refuse what :func:`calibrate` cannot be given, naming the argument (the CLI's checks,
    for Python callers): a non-Robot ``robot``, a non-Dataset ``dataset``, a dataset with no
    samples or with another number of joint columns than the chain, a non-Prior ``prior``, a
    ``max_iterations`` that is not a positive integer.

    Raises:
        RobotError, DataError, CalibrationError: one line naming the argument.
    """
    if not isinstance(robot, Robot):
        raise RobotError(f"robot= must be a Robot (from urdfcal.load_robot), not {type(robot).__name__}")
    if not isinstance(dataset, Dataset):
        raise DataError(f"dataset= must be a Dataset (from urdfcal.read_session or Dataset.from_arrays), "
                        f"not {type(dataset).__name__}")
    where = str(dataset.source) if dataset.source is not None else "dataset="
    if dataset.n_samples == 0:
        raise DataError(f"{where}: no samples")
    if dataset.angles.shape[1] != robot.n_joints:
        raise DataError(f"{where}: {dataset.angles.shape[1]} joint columns, but the chain of robot '{robot.name}' has "
                        f"{robot.n_joints} joints ({', '.join(robot.joint_names)}); give one column per chain joint, "
                        "in chain order")
    single = [lab for lab, c in zip(dataset.labels, dataset.counts()) if c < 2]
    if single:
        raise DataError(f"{where}: point '{single[0]}' has a single sample; each point needs several orientations")
    check_distance_units(robot, dataset.distances)  # a distance in mm for metres, before any work
    if not isinstance(prior, Prior):
        raise CalibrationError(f"prior= must be a Prior, not {type(prior).__name__}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise CalibrationError(f"max_iterations={max_iterations!r}: give a positive integer")


def _compliance_unknowns(robot: Robot, setup: "_Setup") -> Compliance | None:
    angles = setup.dataset.angles
    torques = robot.gravity_torques(angles)
    spread = torques.std(axis=0)
    joints = np.flatnonzero((spread > COMPLIANCE_MIN_TORQUE_SPREAD) & ~robot.prismatic)
    if not len(joints):
        return None
    return Compliance(angles=angles, torques=torques, joints=joints, scale=COMPLIANCE_SCALE,
                      theta_columns=5 * joints + dh.THETA)


def _try_compliance(setup: "_Setup", robot: Robot, ml: Objective, sol, max_iterations: int, ftol: float):
    """Fit geometry and compliance together; keep the compliance only if the evidence says so."""
    comp = _compliance_unknowns(robot, setup)
    if comp is None:
        return ml, sol, ComplianceChoice(False, None, {}, "no joint's gravity torque varies over the session")
    trial = replace(ml, compliance=comp, stage="compliance")
    P, m = len(sol.x), len(comp.joints)
    fit = trial.solve(np.concatenate([sol.x, np.zeros(m)]), max_iterations, ftol)
    sigma = float(np.sqrt(2.0 * fit.cost / max(setup.dof - m, 1)))
    log_bf = checks.extra_log_bayes_factor(fit.jac, sigma, np.arange(P, P + m), fit.x)
    values = {robot.joint_names[k]: float(v) for k, v in zip(comp.joints, comp.scale * fit.x[P:])}
    if log_bf > checks.EVIDENCE_MARGIN:
        return trial, fit, ComplianceChoice(True, log_bf, values, "the evidence favours it")
    setup.kin.set_angles(comp.angles)  # back to the recorded angles for the geometric model
    return ml, sol, ComplianceChoice(False, log_bf, values, "the evidence does not favour it")


MOST_ROWS = 0.5
"""A point with more than this fraction of its rows rejected is dropped whole: what is left of it
is the minority that happens to agree with a wrong arm (method notes §14), never kept in part."""


def _left_out(ds: Dataset, flagged: np.ndarray, notes: list[str] | None = None, stage: str = "") -> np.ndarray:
    """Flagged rows, plus every row of a point with most of its rows flagged or fewer than two
    left (a note says which points are dropped whole, and why)."""
    counts = ds.counts()
    bad = np.bincount(ds.group[flagged], minlength=ds.n_points)
    whole = bad > MOST_ROWS * counts
    if notes is not None:
        for g in np.flatnonzero(whole):
            notes.append(f"point {ds.labels[g]} dropped whole: {stage} rejected {bad[g]} of its {counts[g]} rows, and "
                         "the rest cannot be trusted either (recorded with another tool, or the fixture moved?)")
    kept = np.bincount(ds.group[~flagged], minlength=ds.n_points)
    return flagged | whole[ds.group] | (kept[ds.group] < 2)


def _enough_points(before: Dataset, after: Dataset) -> None:
    """Refuse a session that had several points and keeps fewer than two after rejections."""
    if before.n_points >= checks.MIN_POINTS > after.n_points:
        raise CalibrationError(
            f"after leaving out the rejected rows {after.n_points} of the {before.n_points} points is left, too "
            "little to calibrate (see the rejected rows above the error, or in --report): record the session again")


def _subset(ds: Dataset, keep: np.ndarray, notes: list[str]) -> Dataset:
    sub = ds.subset(keep)
    lost = [d for d in ds.distances if d not in sub.distances]
    for d in lost:
        notes.append(f"known distance {d.a}-{d.b} not used: one of its points has fewer than two samples left")
    for lab in ds.labels:
        if lab not in sub.labels and not any(n.startswith(f"point {lab} dropped whole") for n in notes):
            notes.append(f"point {lab} left out: fewer than two usable samples")
    return sub


def _screen_rejections(ds: Dataset, sc: Screening, rejected: np.ndarray) -> list[Rejection]:
    out = []
    swapped = sc.likely_swapped(ds.group)
    for j in np.flatnonzero(rejected):
        label, dist = ds.labels[ds.group[j]], float(sc.distances[j])
        if not sc.flagged[j]:
            reason = f"its point {label} is dropped whole after screening (see the notes)"
        elif swapped[j]:
            reason = (f"{dist * 1e3:.0f} mm from its point {label} at nominal — wrong label? "
                      f"(it sits on point {ds.labels[sc.nearest[j]]})")
        else:
            reason = (f"{dist * 1e3:.0f} mm from its point {label} at nominal (limit {sc.radius * 1e3:.0f} mm) — "
                      "encoder glitch, far mis-touch or wrong label?")
        out.append(Rejection(int(ds.lines[j]), label, "screen", dist, reason))
    return out


def _fit_rejections(ds: Dataset, found: RobustWeights, rejected: np.ndarray) -> list[Rejection]:
    out = []
    for j in np.flatnonzero(rejected):
        label, dist = ds.labels[ds.group[j]], float(found.distances[j])
        reason = (f"{dist * 1e3:.2f} mm from its point {label} after the fit (gross limit {found.limit * 1e3:.2f} mm, "
                  "beyond heavy-tailed touch noise) — mis-touch?" if found.rejected[j]
                  else f"its point {label} is dropped whole (see the notes)")
        out.append(Rejection(int(ds.lines[j]), label, "fit", dist, reason))
    return out


def _check_distances_at_nominal(ds: Dataset, sc: Screening) -> None:
    index = {lab: i for i, lab in enumerate(ds.labels)}
    for d in ds.distances:
        nominal = float(np.linalg.norm(sc.centres[index[d.a]] - sc.centres[index[d.b]]))
        reason = checks.distance_at_nominal(d.a, d.b, d.metres, nominal)
        if reason is not None:
            raise DataError(f"known distance {d.a}-{d.b}: {reason}")


def _check_plausible(setup: "_Setup", objective: Objective, u: np.ndarray, rejections: list[Rejection]) -> None:
    """Refuse a solution that is no plausible perturbation of nominal (a degenerate model)."""
    phi = objective.phi(u)
    nominal = np.concatenate([setup.chain.params.ravel(), setup.tcp_nominal])
    names = identify.parameter_names(setup.chain)
    worst = checks.implausible_change(names, setup.cols, phi[setup.cols] - nominal[setup.cols], 5 * setup.chain.n)
    if worst is None:
        return
    name, change = worst
    unit = f"{np.rad2deg(change):+.1f} deg" if not name.endswith((".d", ".a")) and not name.startswith("tcp") else f"{change * 1e3:+.0f} mm"
    screened = f"; {len(rejections)} row(s) already left out" if rejections else ""
    raise CalibrationError(
        f"the fit moved {name} by {unit} from nominal: that is a degenerate model, not a plausible correction "
        f"(the pivot criterion is also zero for arms whose tip does not move). Likely a gross error still in the "
        f"data — a wrong point label, an encoder glitch, a far mis-touch — or the wrong URDF, frames or units{screened}"
    )


SELECTION_SAMPLES = 2000
"""The identifiable set is chosen on at most this many samples, spread over every point."""


def _spread_subset(dataset: Dataset, count: int) -> np.ndarray:
    """Indices of about ``count`` samples, evenly spread within each point."""
    per_point = max(2, int(np.ceil(count / dataset.n_points)))
    idx = []
    for g in range(dataset.n_points):
        members = np.flatnonzero(dataset.group == g)
        take = np.linspace(0, len(members) - 1, min(per_point, len(members))).astype(int)  # increasing, distinct
        idx.append(members[take])
    return np.sort(np.concatenate(idx))


CROSSVAL_SAMPLES = 2000
"""A larger session is cross-validated on about this many of its rows, spread evenly within each
point (:func:`_crossval_problem`): a streamed session holds each pose for many encoder reads, and
the leave-one-point-out refits were most of its time (9,600 samples: 0.65 of 1.14 s)."""


def _crossval_problem(setup: "_Setup", robot: Robot, objective: Objective, final,
                      m: int) -> tuple[Objective, tuple[np.ndarray, np.ndarray], float]:
    """What the leave-one-point-out cross-validation runs on: the final objective, its residuals
    and Jacobian at the solution ``final`` and the data rows' degrees of freedom (``m``
    compliances) — for a session above ``CROSSVAL_SAMPLES`` rows the same objective (prior, row
    weights, compliance) on a spread subset of them, the degrees of freedom reduced by the rows
    left out (in the proportion of the effective ones to the plain ones when rows are weighted),
    and one pass (not counted) on the subset at the solution."""
    ds = setup.dataset
    dof = setup.dof - m
    if ds.n_samples <= CROSSVAL_SAMPLES:
        return objective, (final.fun, final.jac), dof
    rows = _spread_subset(ds, CROSSVAL_SAMPLES)
    sub = ds.subset(rows)
    w = objective.problem.row_weights
    comp = objective.compliance
    if comp is not None:
        comp = replace(comp, angles=comp.angles[rows], torques=comp.torques[rows])
    trial = replace(objective, kin=setup.kin.with_angles(sub.angles),
                    problem=PivotProblem.from_dataset(sub, None if w is None else w[rows] ** 2),
                    compliance=comp, counter=PassCounter())
    D, G, unknowns = len(setup.problem.pairs), ds.n_points, len(final.x)
    plain, plain_sub = 3 * ds.n_samples + D - 3 * G - unknowns, 3 * sub.n_samples + D - 3 * G - unknowns
    return trial, trial.evaluate(final.x), dof * plain_sub / plain


@record
class _Setup:
    """Everything fixed before the solve: kinematics, residual structure, identified set, start."""

    chain: dh.DHChain
    dataset: Dataset
    kin: ChainKinematics
    problem: PivotProblem
    tcp_nominal: np.ndarray
    tips_nominal: np.ndarray
    selection: identify.Selection
    cols: np.ndarray
    scales: np.ndarray
    kinematic: np.ndarray
    base: np.ndarray
    u0: np.ndarray
    dof: float  # degrees of freedom of the noise level (effective ones after robust weights)
    tolerances: np.ndarray
    prior_model: PriorModel
    nominal_scatter: tuple[float, np.ndarray]
    """The nominal pivot scatter in the session, for the verdict's nominal reference
    (:func:`verdict.scatter_terms` at nominal with the pivot TCP on the structural columns), taken
    from the pass at nominal this setup makes anyway."""

    def prior_blocks(self) -> np.ndarray:
        """Σ_SS per family (3, k, k) on the identified kinematic columns, solver units."""
        k = self.cols[self.kinematic]
        return self.prior_model.covariance.restricted(k, self.scales[self.kinematic])

    def objective(self, counter: PassCounter, stage: str, prior_weight: float = 0.0) -> Objective:
        return Objective(kin=self.kin, problem=self.problem, base=self.base, columns=self.cols, scales=self.scales,
                         prior_rows=self.kinematic, prior_weight=prior_weight, stage=stage, counter=counter)

    @staticmethod
    def prepare(robot, chain, dataset, prior_model: PriorModel, start, kin: ChainKinematics | None = None,
                counted: Callable[[bool], int] | None = None, pivot: tuple | None = None) -> "_Setup":
        """``counted``: the structural parameter count by "has a known distance" if known
        (:meth:`_Shared.structural_count`); ``pivot``: :func:`pivot_tcp` of ``kin``'s nominal poses
        if already computed."""
        n = chain.n
        kin = ChainKinematics(robot, chain, dataset.angles) if kin is None else kin
        problem = PivotProblem.from_dataset(dataset)
        N, G = dataset.n_samples, dataset.n_points
        T_nominal = kin.tool_poses(chain.params, keep_jacobian=True)
        tcp_nominal = (pivot_tcp(T_nominal, dataset.group, G) if pivot is None else pivot)[0]
        phi_nominal = np.concatenate([chain.params.ravel(), tcp_nominal])
        phi_start = phi_nominal if start is None else np.concatenate([np.asarray(start[0]).ravel(), start[1]])
        tol = prior_model.scales
        has_distance = len(dataset.distances) > 0
        # one pass with Jacobian at nominal (for the TCP, the selection and the fit's first
        # iteration); the rank structure needs no more than a few thousand of its rows
        x0, J0 = kin.tips(chain.params, tcp_nominal)
        rows = _spread_subset(dataset, SELECTION_SAMPLES) if N > SELECTION_SAMPLES else np.arange(N)
        sub = dataset.subset(rows) if len(rows) < N else dataset
        r0, Jr0 = PivotProblem.from_dataset(sub).residuals(x0[rows], J0[rows])
        selection = identify.select(chain, Jr0, r0, 3 * sub.n_samples, tol, has_distance)
        cols = selection.identified
        expected = (identify.structural_count(robot, chain, tol, has_distance) if counted is None
                    else counted(has_distance))
        equations = 3 * N + len(problem.pairs) - 3 * G
        if equations <= expected:
            raise CalibrationError(
                f"{N} samples on {G} points give {equations} independent equations, fewer than the "
                f"{expected} identifiable parameters (plus noise estimate): record more orientations "
                f"per point (at least {int(np.ceil((expected + 1 + 3 * G - len(problem.pairs)) / 3))} samples in all)"
            )
        if len(cols) < expected:
            raise CalibrationError(
                f"this session determines only {len(cols)} of the {expected} identifiable parameter "
                "combinations: touch more points spread over the workspace, each in orientations tilted "
                "in several directions"
            )
        scales = tol[cols]
        structural = _structural_columns(chain)
        r_nom, Jr_nom = PivotProblem.from_dataset(dataset.with_distances([])).residuals(
            x0, J0[:, :, np.concatenate([structural, 5 * n + np.arange(3)])])
        nominal_scatter = verdict.scatter_terms(r_nom, Jr_nom[:, : len(structural)], Jr_nom[:, len(structural):])
        base = phi_start.copy()  # nominal geometry with the start point's held values
        base[cols] = phi_nominal[cols]
        return _Setup(
            chain=chain, dataset=dataset, kin=kin, problem=problem, tcp_nominal=tcp_nominal, tips_nominal=x0,
            selection=selection, cols=cols, scales=scales, kinematic=np.flatnonzero(cols < 5 * n),
            base=base, u0=(phi_start[cols] - phi_nominal[cols]) / scales, dof=equations - len(cols), tolerances=tol,
            prior_model=prior_model, nominal_scatter=nominal_scatter,
        )


@dataclass
class _WhitenedObjective(Objective):
    """The MAP objective: the prior rows are ``prior_matrix``·u[prior_rows] (a full matrix, the
    whitened prior σ̂·L⁻¹ of Σ_SS, plus σ̂ on any compliances) instead of a weight per row."""

    prior_matrix: np.ndarray | None = None

    def with_prior(self, u: np.ndarray, r: np.ndarray, Jr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.prior_matrix is None:
            return super().with_prior(u, r, Jr)
        k = self.prior_rows
        Jp = np.zeros((len(k), len(u)))
        Jp[:, k] = self.prior_matrix
        return np.concatenate([r, self.prior_matrix @ u[k]]), np.vstack([Jr, Jp])


class _MapStage:
    """The MAP fit and what it was built from: noise level, prior scales per family, the
    whitening W = L⁻¹ of Σ_SS(τ) (solver units, kinematic columns), the prior test, the
    objective solved and its solution."""

    __slots__ = ("sigma", "tau", "whiten", "prior_check", "objective", "solution")

    def __init__(self, sigma: float, tau: np.ndarray, whiten: np.ndarray, prior_check: checks.PriorTest | None,
                 objective: Objective, solution: lm.LeastSquaresResult) -> None:
        self.sigma = sigma
        self.tau = tau
        self.whiten = whiten
        self.prior_check = prior_check
        self.objective = objective
        self.solution = solution


def _map_stage(setup: _Setup, ml: Objective, sol, prior: Prior, max_iterations: int) -> _MapStage:
    """Noise level from the data-only fit, the prior scales the evidence chooses (or the stated
    ones), the prior test, and the MAP fit from the data-only solution (none for ``--no-prior``
    or exact data). The prior residual is σ̂·L⁻¹(φ_S − φ₀,S), L Lᵀ = Σ_SS(τ) (method notes §13)."""
    cols, kinematic = setup.cols, setup.kinematic
    P, m = len(cols), len(sol.x) - len(cols)  # geometric unknowns, compliances
    sigma = float(np.sqrt(2.0 * sol.cost / (setup.dof - m)))
    blocks = setup.prior_blocks()
    tau = np.ones(len(checks.FAMILIES))
    # the data information with the tool tip marginalised: the evidence and the prior test both ask
    information = checks.kinematic_information(sol.jac, max(sigma, 1e-15), kinematic) if prior.enabled else None
    if prior.enabled and prior.adaptive and sigma > 0:
        free = None
        if len(setup.problem.pairs) <= 1:  # the scale is checked only by the scale test: the evidence must not see it
            k = cols[kinematic]
            free = np.where(np.isin(k % 5, (dh.D, dh.A)), setup.chain.params.ravel()[k], 0.0) / setup.scales[kinematic]
        tau = checks.evidence_scales(sol.jac, sigma, kinematic, blocks, sol.x, free=free, information=information)
    W, _ = whitening(np.einsum("f,fij->ij", tau**2, blocks))
    prior_check = None
    if prior.enabled:
        prior_check = checks.prior_test(sol.jac, sigma, kinematic, sol.x, W, information=information)
        if not prior_check.passed:
            raise CalibrationError(
                f"the data put the arm further from its URDF than the stated tolerances allow: keeping to them "
                f"would misfit the data by {prior_check.statistic:.0f} (noise units, bound {prior_check.bound:.0f} "
                f"for {prior_check.dof} parameters). Widen the joint-origin tolerances (--tolerance-xyz-mm, "
                "--tolerance-rpy-deg, --tolerance-offset-deg) to what this arm's URDF can be trusted to, or let "
                "the data choose them (no --fixed-prior)"
            )
    if not (prior.enabled and sigma > 0):
        return _MapStage(sigma, tau, W, prior_check, ml, sol)
    matrix = np.zeros((len(kinematic) + m, len(kinematic) + m))
    matrix[: len(kinematic), : len(kinematic)] = sigma * W
    matrix[len(kinematic):, len(kinematic):] = sigma * np.eye(m)
    fields_of = {f.name: getattr(ml, f.name) for f in dataclass_fields(ml)}
    fields_of.update(stage="map", prior_rows=np.concatenate([kinematic, np.arange(P, P + m)]), prior_weight=0.0,
                     prior_matrix=matrix)
    objective = _WhitenedObjective(**fields_of)
    final = objective.solve(sol.x, max_iterations, first=objective.with_prior(sol.x, sol.fun, sol.jac))
    return _MapStage(sigma, tau, W, prior_check, objective, final)


def _finish(setup: _Setup, ml: Objective, sol, prior: Prior, counter: PassCounter, max_iterations: int,
            robot: Robot, rejections: list[Rejection], notes: list[str],
            choice: ComplianceChoice | None = None, cross_validate: bool = True,
            workspace: Callable[[], ChainKinematics] | None = None) -> CalibrationResult:
    """The recipe after the data-only fit: MAP → plausibility → cross-validation → posterior →
    known distances → scale → judge → the result object (each a function below). ``workspace``
    gives the workspace configurations' kinematics (default: built here)."""
    stage = _map_stage(setup, ml, sol, prior, max_iterations)
    # on the final estimate: the data-only one may wander in weakly observed directions that the
    # prior then holds (PR2: a wrist roll 17 deg off, fine after MAP); a degenerate arm stays far
    _check_plausible(setup, stage.objective, stage.solution.x, rejections)
    cv = _cross_validation(setup, robot, stage, len(sol.x) - len(setup.cols)) if cross_validate else None
    post = _posterior(setup, ml, sol, stage, robot, choice)
    distance_checks = _checked_distances(setup, sol, stage, post)
    workspace_kin = (ChainKinematics(robot, setup.chain, robot.spread_angles(checks.WORKSPACE_SAMPLES))
                     if workspace is None else workspace())
    scaled = _length_scale(setup, post, stage, workspace_kin, notes)
    quality = _judge(setup, stage, post, scaled, workspace_kin, distance_checks, cv, prior, rejections, notes)
    return _result(setup, ml, sol, stage, post, scaled, quality, counter, robot, rejections)


def _cross_validation(setup: _Setup, robot: Robot, stage: _MapStage, m: int) -> crossval.CrossValidation:
    """Leave-one-point-out cross-validation of the MAP fit (``m`` compliances); raises
    ``_Disagrees`` when a point disagrees with the others (it is dropped and all redone)."""
    cv_objective, cv_first, cv_dof = _crossval_problem(setup, robot, stage.objective, stage.solution, m)
    cv = crossval.cross_validate(cv_objective, stage.solution.x, cv_first, stage.sigma, cv_dof, setup.dataset.labels)
    if cv.worst is not None:
        raise _Disagrees(cv.worst, cv)
    return cv


class _Posterior:
    """The MAP estimate and its uncertainty: DH ``params`` (n, 5) and ``tcp`` (3,), the session's
    tips ``x1`` (N, 3) and their ∂/∂φ ``J1``, the data rows' Jacobian ``Jr1`` (solver units), the
    prior information ``prior_info`` (Σ_SS(τ)⁻¹ = WᵀW, solver units, zeros on the tip),
    the covariance ``cov_all`` of all unknowns, parameter σ ``std`` (5n + 3) and predicted tip
    variances ``tip_var`` (N,), the compliance decision and values; ``information_inverse`` is
    (JᵀJ + σ̂²Λ)⁺ itself (cov_all / σ̂²: the workspace accuracy and the distance's effect use it)."""

    __slots__ = ("params", "tcp", "x1", "J1", "Jr1", "prior_info", "cov_all", "std", "tip_var", "choice",
                 "compliance_values", "information_inverse")

    def __init__(self, params: np.ndarray, tcp: np.ndarray, x1: np.ndarray, J1: np.ndarray, Jr1: np.ndarray,
                 prior_info: np.ndarray, cov_all: np.ndarray, std: np.ndarray, tip_var: np.ndarray,
                 choice: ComplianceChoice | None, compliance_values: np.ndarray | None,
                 information_inverse: np.ndarray | None = None) -> None:
        self.params = params
        self.tcp = tcp
        self.x1 = x1
        self.J1 = J1
        self.Jr1 = Jr1
        self.prior_info = prior_info
        self.cov_all = cov_all
        self.std = std
        self.tip_var = tip_var
        self.choice = choice
        self.compliance_values = compliance_values
        self.information_inverse = information_inverse


def _posterior(setup: _Setup, ml: Objective, sol, stage: _MapStage, robot: Robot,
               choice: ComplianceChoice | None) -> _Posterior:
    """The MAP estimate's parameters, covariance σ̂²(JᵀJ + σ̂²Λ)⁻¹ and tip variances."""
    cols, scales, kinematic, n = setup.cols, setup.scales, setup.kinematic, setup.chain.n
    objective, final, sigma, W = stage.objective, stage.solution, stage.sigma, stage.whiten
    P, m = len(cols), len(sol.x) - len(cols)  # geometric unknowns, compliances
    extra = np.arange(P, P + m)
    phi = objective.phi(final.x)
    params, tcp = phi[: 5 * n].reshape(n, 5), phi[5 * n :]
    x1 = objective.tips(final.x)  # at the compliance-deflected angles, if any
    _, J1 = setup.kin.tips(params, tcp, columns=cols)
    Jr1 = final.jac[: len(sol.fun)]  # the data rows (the prior rows follow them)
    prior_info = np.zeros((P + m, P + m))  # prior information Σ_SS(τ)⁻¹ = WᵀW (full), in solver units
    if objective is not ml:
        prior_info[np.ix_(kinematic, kinematic)] = W.T @ W
        prior_info[extra, extra] = 1.0
    information_inverse = np.linalg.pinv(Jr1.T @ Jr1 + sigma**2 * prior_info)
    cov_all = sigma**2 * information_inverse
    cov_u = cov_all[:P, :P]  # the geometry and tool tip (marginal)
    std = np.zeros(5 * n + 3)
    std[cols] = scales * np.sqrt(np.clip(np.diag(cov_u), 0.0, None))
    compliance_values = None
    comp = objective.compliance
    if comp is not None and choice is not None:
        compliance_values = np.zeros(n)
        compliance_values[comp.joints] = comp.scale * final.x[P:]
        choice = replace(choice, values={robot.joint_names[k]: float(v) for k, v in
                                         zip(comp.joints, compliance_values[comp.joints])},
                         std={robot.joint_names[k]: float(comp.scale * np.sqrt(max(cov_all[P + i, P + i], 0.0)))
                              for i, k in enumerate(comp.joints)})
    Jx = (J1 * scales).reshape(-1, len(cols))
    tip_var = np.sum((Jx @ cov_u) * Jx, axis=1).reshape(-1, 3).sum(axis=1)
    return _Posterior(params, tcp, x1, J1, Jr1, prior_info, cov_all, std, tip_var, choice, compliance_values,
                      information_inverse)


def _checked_distances(setup: _Setup, sol, stage: _MapStage, post: _Posterior) -> list[checks.DistanceTest]:
    """Each known distance tested; a DataError for one the data contradict (a slip, the wrong pair).

    One distance is tested on the data-only fit: the MAP prior pulls the lengths back toward
    nominal and so hides part of a slip from the very comparison with the nominal lengths
    (panda, a 1 % slip: +2.6 sigma on the MAP lengths, written at 6.4 mm)."""
    final, sigma = stage.solution, stage.sigma
    data_only = None
    if len(setup.problem.pairs) == 1:  # (only the scale test of a single distance reads it)
        J_ml = sol.jac[: len(sol.fun)]
        data_only = (sol.x, sigma**2 * np.linalg.pinv(J_ml.T @ J_ml))
    tests = _distance_tests(setup, final.x, post.Jr1, final.fun[: len(sol.fun)], post.x1, sigma, post.cov_all,
                            stage.tau, stage.whiten, data_only=data_only)
    for t in tests:
        if not t.passed:
            others = [f"{o.a}-{o.b}" for o in tests if o is not t]
            against = (f"the other known distance(s) {', '.join(others)}: with them the data give" if others else
                       "the arm's own scale: without it the data and the nominal link lengths give")
            advice = ("one of them is wrong (a measuring slip or the wrong pair of points): re-measure them" if others
                      else "a measuring slip or the wrong pair of points? Check it, or measure a second pair (e.g. "
                           "p1-p2) so that the distances check each other; widen --tolerance-xyz-mm if the URDF's "
                           "origins are not trusted")
            raise DataError(
                f"known distance {t.a}-{t.b} = {t.given:.6g} m disagrees with {against} {t.predicted:.4f} ± "
                f"{t.std:.4f} m ({t.z:+.1f} sigma, limit {checks.DISTANCE_Z_LIMIT}: {checks.DISTANCE_Z_RATE_TEXT}) "
                f"— {advice}"
            )
    return tests


class _Scaled:
    """The estimate after the length scale is settled: ``params``, ``tcp``, the session's tips and
    criterion, the relative scale σ without a known distance (0 with one), and ``reach`` [m], the
    RMS spread of the workspace tips about their centroid (a scale error s moves them s·reach)."""

    __slots__ = ("params", "tcp", "x1", "scale_std", "reach")

    def __init__(self, params: np.ndarray, tcp: np.ndarray, x1: np.ndarray, scale_std: float, reach: float) -> None:
        self.params = params
        self.tcp = tcp
        self.x1 = x1
        self.scale_std = scale_std
        self.reach = reach


def _length_scale(setup: _Setup, post: _Posterior, stage: _MapStage, workspace_kin: ChainKinematics,
                  notes: list[str]) -> _Scaled:
    """Without a known distance, the length scale of all nominal lengths instead of the held one
    (method notes §5), with a note; with one, the estimate as it is."""
    params, tcp, x1 = post.params, post.tcp, post.x1
    held_scale = [i for i, why in setup.selection.fixed.items() if why == identify.REASON_SCALE]
    # the workspace configurations' kinematics, shared by the spread, the nominal reference and the
    # accuracy (each pass is made once: the same values as one ChainKinematics each)
    reach = _workspace_spread(workspace_kin, params, tcp, keep_jacobian=not held_scale)
    scale_std = 0.0
    if held_scale:  # no known distance: take the length scale from all nominal lengths, not the held one
        params, tcp, scale_std = _scale_to_nominal_lengths(setup, params, tcp, held_scale, post.cov_all, stage.tau)
        x1 = setup.kin.tips(params, tcp, jacobian=False)[0]
        notes.append(f"no known distance: the length scale is that of the nominal link lengths (±{scale_std * 100:.2f}%, "
                     f"{scale_std * reach * 1e3:.2f} mm RMS over the workspace, included in the prediction); "
                     "measure one distance between two points for an absolute scale")
    return _Scaled(params, tcp, x1, scale_std, reach)


def _slip(tests: list[checks.DistanceTest], reach: float,
          per_metre: float) -> tuple[float, str | None, str | None, float]:
    """A single known distance's possible slip (nothing with 0 or ≥ 2 distances, which check each
    other): (its mean square in the bound [m²], the slip line, the distance's name when its test
    flags it, the slip's size the bound carries [m of the distance]). The apparent slip (given − predicted) moves the workspace tips by ``per_metre`` per
    metre of it (:func:`_distance_effect`), at least the uniform scale it implies (``reach`` the
    workspace tips' RMS spread). The slip enters the bound in proportion to the evidence for one
    (:func:`verdict.slip_share`): a correct distance does not make a result WEAK at 20x its error,
    and a slip the test cannot refuse is inside the bound."""
    if len(tests) != 1:
        return 0.0, None, None, 0.0
    t = tests[0]
    unnoticed = checks.DISTANCE_Z_LIMIT * t.std
    line = (f"if {t.a}-{t.b} is wrong by up to {unnoticed * 1e3:.1f} mm (what its test against the nominal link "
            f"lengths cannot tell: {checks.DISTANCE_Z_LIMIT} sigma of {t.std * 1e3:.1f} mm) this scales the arm by up to "
            f"{unnoticed / t.given * 100:.2f}%, {unnoticed / t.given * reach * 1e3:.1f} mm RMS over the workspace; "
            "a second distance (e.g. p1-p2) checks it")
    flagged = f"{t.a}-{t.b}" if abs(t.z) > checks.DISTANCE_Z_WARN else None
    size = abs(t.given - t.predicted) + verdict.SLIP_UPPER * t.std  # the slip's 95 % upper value [m]
    effect = size * max(reach / t.predicted, per_metre)  # at least the uniform scale it implies
    share = verdict.slip_share(t.z)
    return (share * effect) ** 2, line, flagged, share * size


def _judge(setup: _Setup, stage: _MapStage, post: _Posterior, scaled: _Scaled, workspace_kin: ChainKinematics,
           tests: list[checks.DistanceTest], cv, prior: Prior, rejections: list[Rejection],
           notes: list[str]) -> Quality:
    """The verdict's figures (expected error, its bound in parts, the nominal reference) and the
    one rule (:func:`verdict.decide`) that turns them into GOOD, WEAK or NOT-BETTER."""
    sigma, tau = stage.sigma, stage.tau
    for t in tests:
        if abs(t.z) > checks.DISTANCE_Z_WARN:
            rel = (t.given - t.predicted) / t.predicted
            notes.append(f"known distance {t.a}-{t.b} = {t.given:.6g} m is {t.z:+.1f} sigma from the arm's own scale "
                         f"({t.predicted:.4f} ± {t.std:.4f} m without it): check it — if it is wrong, the whole arm is "
                         f"scaled by {rel * 100:+.2f}%, {abs(rel) * scaled.reach * 1e3:.1f} mm RMS over the workspace")
    reference = _nominal_reference(setup, workspace_kin,
                                   _prior_covariance(setup, tau if prior.enabled else np.ones(len(tau))), sigma)
    accuracy = _workspace_accuracy(setup, workspace_kin, scaled.params, scaled.tcp, post.Jr1, sigma, post.prior_info,
                                   stage.solution.x, scaled.scale_std, _distance_tolerance(setup),
                                   information_inverse=post.information_inverse)
    slip_ms, slip_line, doubted, slip = _slip(tests, scaled.reach, accuracy.per_metre)
    bound = float(np.hypot(accuracy.bound, np.sqrt(slip_ms)))
    parts = verdict.BoundParts.of(bound, *accuracy.mean_squares, slip_ms)
    _compliance_note(post.choice, notes)
    prior_scale = dict(zip(checks.FAMILIES, map(float, tau))) if prior.enabled else None
    scale_share = (parts.scale / bound) ** 2 if bound > 0 else 0.0
    widened = _widened_notes(prior_scale, setup.prior_model.origin, cv)
    notes.extend(widened)
    if cv is not None:
        notes.extend(f"known distance {t.a}-{t.b} = {t.given:.6g} m disagrees with the other distances: the fit without "
                     f"it gives {t.predicted:.4f} ± {t.std:.4f} m ({t.z:+.1f} sigma) — a measuring slip?"
                     for t in cv.failed_distances)
    dropped = sorted({r.point for r in rejections} - set(setup.dataset.labels))
    agrees = cv is not None and cv.agrees
    worse = None
    if not bound < reference.value and accuracy.worse is not None:  # asked only where the bound reaches nominal
        worse = accuracy.worse.probability(slip, tests[0].predicted if len(tests) == 1 else 0.0)
    word, reason = verdict.decide(bound, reference.value, setup.dataset.n_points, bool(widened), agrees, dropped,
                                  sigma, accuracy.spread, 1.0 if worse is None else worse, accuracy.fit_change)
    doubted = doubted or (f"{tests[0].a}-{tests[0].b}" if len(tests) == 1 else None)
    advice = "" if word == verdict.GOOD else _advice(setup, scale_share, bool(widened) and not agrees, dropped,
                                                     doubted if parts.slip > 0.5 * bound else None,
                                                     sigma > verdict.NOISE_LIMIT, word)
    judgement = verdict.Judgement(word, accuracy.expected, bound, reference.value, reason, advice, parts,
                                  setup.dataset.n_points, reference, slip_line, worse)
    return Quality(accuracy.expected, reference.value, stage.prior_check, tests, notes, setup.dataset.n_points,
                   prior_scale, post.choice, bound, scale_share, outcome=word, nominal=reference, crossval=cv,
                   advice=advice, fit_change_rms=accuracy.fit_change, judgement=judgement)


def _compliance_note(choice: ComplianceChoice | None, notes: list[str]) -> None:
    if choice is not None:
        notes.append(f"joint compliance {'used' if choice.used else 'not used'}: {choice.reason}"
                     + (f" (log Bayes factor {choice.log_bayes_factor:+.1f})" if choice.log_bayes_factor is not None else "")
                     + ("; a URDF cannot carry it: the written URDF is the geometry, the compliances [rad/Nm] are "
                        "beside it (the CLI's <out>.compliance.json) and in the report" if choice.used else ""))


def _result(setup: _Setup, ml: Objective, sol, stage: _MapStage, post: _Posterior, scaled: _Scaled, quality: Quality,
            counter: PassCounter, robot: Robot, rejections: list[Rejection]) -> CalibrationResult:
    """The grouped result object."""
    problem, final, cols = setup.problem, stage.solution, setup.cols
    crit_before, rms_before = problem.criterion(setup.tips_nominal)
    crit_after, rms_after = problem.criterion(scaled.x1)
    col_norm = np.linalg.norm(post.Jr1, axis=0)
    sv = np.linalg.svd(post.Jr1 / np.where(col_norm > 0, col_norm, 1.0), compute_uv=False)
    names = identify.parameter_names(setup.chain)
    model = CalibratedModel(robot, setup.chain, scaled.params, scaled.tcp, setup.tcp_nominal, post.compliance_values)
    uncertainty = Uncertainty(
        std=post.std, sigma=stage.sigma, predicted_tip_rms=float(np.sqrt(np.mean(post.tip_var))),
        condition_number=float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        damped=(_damped_directions(post.Jr1, stage.sigma, setup.kinematic, cols, names, stage.whiten)
                if stage.objective is not ml else []),
    )
    solve = SolveSummary(x=final.x, cost=float(final.cost), jac=final.jac, status=int(final.status),
                         message=str(final.message), passes=counter.passes, history=counter.history)
    return CalibrationResult(
        model=model, uncertainty=uncertainty, solve=solve,
        scatter=Scatter(crit_before, crit_after, rms_before, rms_after), quality=quality,
        dataset=setup.dataset, selection=setup.selection, names=names,
        rejections=sorted(rejections, key=lambda r: r.line),
    )


def _length_columns(setup: "_Setup") -> np.ndarray:
    """Positions in u of the identified DH lengths (d, a)."""
    cols = setup.cols
    return np.flatnonzero((cols < 5 * setup.chain.n) & np.isin(cols % 5, (dh.D, dh.A)))


def _distance_tests(setup: _Setup, u: np.ndarray, Jr: np.ndarray, r: np.ndarray, x: np.ndarray,
                    sigma: float, cov_u: np.ndarray, tau: np.ndarray, W: np.ndarray,
                    data_only: tuple[np.ndarray, np.ndarray] | None = None) -> list[checks.DistanceTest]:
    """Each known distance against what the session says without it: one distance against the
    scale of the nominal lengths (their covariance from Σ_φ(τ), :func:`checks.scale_test`) on the
    data-only estimate and its covariance ``data_only`` (u, cov; default the MAP ones), several
    against each other (leave-one-out, :func:`checks.distance_tests`, prior whitened by W)."""
    problem = setup.problem
    if not len(problem.pairs):
        return []
    m = problem.n_tip_rows
    counts = problem.counts
    # the point means' noise, plus a systematic error of the residual scatter's size at each
    # point (unmodelled effects of real arms: the formal precision alone is too optimistic)
    mean_var = sigma**2 * (1.0 / counts[problem.pairs[:, 0]] + 1.0 / counts[problem.pairs[:, 1]] + 2.0)
    labels = setup.dataset.labels
    pairs = [(labels[a], labels[b]) for a, b in problem.pairs]
    stated = {(d.a, d.b): d.tolerance for d in setup.dataset.distances}
    mean_var = mean_var + np.array([stated.get(ab, stated.get(ab[::-1], 0.0)) ** 2 for ab in pairs])  # as measured
    if len(pairs) == 1:
        where = _length_columns(setup)  # into u
        lengths = setup.cols[where]
        if data_only is not None:
            u, cov_u = data_only
        fitted = setup.base.copy()
        fitted[setup.cols] += setup.scales * u[: len(setup.cols)]
        nominal = setup.chain.params.ravel()
        cov_lengths = cov_u[np.ix_(where, where)] * np.outer(setup.scales[where], setup.scales[where])
        prior_lengths = setup.prior_model.covariance.total(tau)[np.ix_(lengths, lengths)]
        (a, b), = pairs
        return [checks.scale_test(a, b, float(problem.lengths[0]), fitted[lengths], nominal[lengths],
                                  prior_lengths, float(mean_var[0]), cov_lengths)]
    return checks.distance_tests(Jr[:m], r[:m], Jr[m:], r[m:], problem.pair_weights, problem.distances(x), u,
                                 setup.kinematic, sigma, mean_var, pairs, problem.lengths, W)


def _scale_to_nominal_lengths(setup: "_Setup", params: np.ndarray, tcp: np.ndarray, held: list[int],
                              cov_all: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Rescale the arm (every DH length and the tool tip) so that its lengths best match all the
    nominal ones, instead of the one length held during the fit; returns (params, tcp, relative
    standard deviation of the scale). The pivot criterion cannot see a uniform scale, so this
    changes no residual but their size; with one held length the scale error is that length's
    error, averaged over all of them it is smaller (method notes §5). The nominal lengths'
    errors are correlated: their covariance is Σ_φ(τ)'s block (method notes §13)."""
    where = _length_columns(setup)  # into u
    lengths = np.concatenate([setup.cols[where], held]).astype(int)
    fitted, nominal = params.ravel()[lengths], setup.chain.params.ravel()[lengths]
    P = len(setup.cols)
    cov = np.zeros((len(lengths), len(lengths)))
    cov[: len(where), : len(where)] = cov_all[:P, :P][np.ix_(where, where)] * np.outer(setup.scales[where], setup.scales[where])
    prior_lengths = setup.prior_model.covariance.total(tau)[np.ix_(lengths, lengths)]
    k, var_k = checks.length_scale(fitted, nominal, prior_lengths, cov, trigger=1.0)
    out = params.copy()
    out[:, dh.D] /= k
    out[:, dh.A] /= k
    return out, tcp / k, float(np.sqrt(var_k) / k)


def _workspace_spread(kin: ChainKinematics, params: np.ndarray, tcp: np.ndarray, keep_jacobian: bool = False) -> float:
    """RMS distance [m] of the tips from their centroid over the workspace configurations ``kin``:
    a uniform scale error s moves the tips by s times this (base aligned). ``keep_jacobian``: the
    same pass also keeps the regressor for a following Jacobian at these parameters."""
    kin.tool_poses(params, keep_jacobian=keep_jacobian)
    x = kin.tips(params, tcp, jacobian=False)[0]
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))


class _Accuracy:
    """The predicted workspace RMS tip error [m] of the calibrated model (``expected``) and its
    bound (before a single distance's slip), the bound's mean squares [m²] by source (noise, prior,
    scale), the RMS tip change the fit makes (``fit_change``) and the workspace tips' RMS
    ``spread`` about their centroid [m].
    ``per_metre``: RMS workspace tip change [m] per metre of error in a single known distance (0 otherwise).
    ``worse``: What the chance that the result is worse than nominal needs (:class:`_WorseInputs`).
    """

    __slots__ = ("expected", "bound", "mean_squares", "fit_change", "spread", "per_metre", "worse")

    def __init__(self, expected: float, bound: float, mean_squares: tuple[float, float, float], fit_change: float,
                 spread: float, per_metre: float = 0.0, worse: "_WorseInputs | None" = None) -> None:
        self.expected = expected
        self.bound = bound
        self.mean_squares = mean_squares
        self.fit_change = fit_change
        self.spread = spread
        self.per_metre = per_metre
        self.worse = worse


class _WorseInputs:
    """What :func:`verdict.worse_probability` needs, at the bound's prior doubt: the calibrated minus
    the nominal model's workspace tips ``change`` (3K,) [m], the tip Jacobian ``J`` (3K, P), the
    estimate's error ``cov`` and ``bias`` (solver units), the alignment basis ``Q`` (3K, q), the
    tips about their centroid ``spread`` (3K,) [m] with the relative length-scale σ ``scale_sigma``,
    and the tips' change per metre of a single known distance ``per_metre`` (3K,) [m/m] (None
    without exactly one)."""

    __slots__ = ("change", "J", "cov", "bias", "Q", "spread", "scale_sigma", "per_metre")

    def __init__(self, change: np.ndarray, J: np.ndarray, cov: np.ndarray, bias: np.ndarray, Q: np.ndarray,
                 spread: np.ndarray, scale_sigma: float, per_metre: np.ndarray | None) -> None:
        self.change, self.J, self.cov, self.bias, self.Q = change, J, cov, bias, Q
        self.spread, self.scale_sigma, self.per_metre = spread, scale_sigma, per_metre

    def probability(self, slip: float = 0.0, distance: float = 0.0) -> float:
        """P(worse than nominal), with a single known distance ``distance`` [m] that may have
        slipped by ``slip`` [m, one σ: the share the bound carries], moving the tips along the
        fit's sensitivity to it or the uniform scale it implies, whichever moves along the change
        more (as :func:`_slip` takes the larger of the two)."""
        directions = [self.spread * self.scale_sigma] if self.scale_sigma > 0.0 else []
        if slip > 0.0 and self.per_metre is not None and distance > 0.0:
            d = self.change - self.Q @ (self.Q.T @ self.change)
            along = max((self.per_metre, self.spread / distance), key=lambda v: abs(float(d @ v)))
            directions.append(slip * along)
        return verdict.worse_probability(self.change, self.J, self.cov, self.bias, self.Q, directions)


def _workspace_accuracy(setup: _Setup, kin: ChainKinematics, params: np.ndarray, tcp: np.ndarray, J: np.ndarray,
                        sigma: float, prior_info: np.ndarray, u: np.ndarray,
                        scale_std: float = 0.0, distance_scale: float = 0.0,
                        information_inverse: np.ndarray | None = None) -> _Accuracy:
    """Predicted workspace RMS tip error of the calibrated model (expected, and the bound the
    verdict uses, in parts), and the nominal model's error as the data show it: how far the
    calibration moves the tips (base aligned); ``kin``: the kinematics of the workspace configurations.

    The prediction is the mean squared error of the estimate propagated to the tips of
    ``WORKSPACE_SAMPLES`` configurations: the posterior covariance σ̂²(JᵀJ + σ̂²Λ)⁻¹ with the
    prior information Λ (``prior_info``, solver units: Σ_SS(τ)⁻¹, full), plus the squared bias of the prior's pull,
    b = −σ̂²(JᵀJ + σ̂²Λ)⁻¹Λu with the estimate u standing in for the truth. The bound weakens the
    prior by ``PRIOR_DOUBT``² (Λ/d²): where only the tolerances hold a direction, a claim should
    not rest on them being exact. Without a known distance the scale's relative uncertainty
    ``scale_std`` adds a uniform scale error (× ``SCALE_DOUBT`` in the bound); with one, its stated
    tolerance ``distance_scale`` (relative) does. The bound's parts split the covariance exactly,
    σ²H⁻¹ = σ²H⁻¹AH⁻¹ (noise) + σ²H⁻¹(σ²Λ/d²)H⁻¹ (prior), the prior's pull counted with the prior.
    ``information_inverse``: (JᵀJ + σ̂²Λ)⁺ if already computed (the posterior's).
    """
    chain, cols = setup.chain, setup.cols
    ext = np.asarray(cols, dtype=int)
    x, Jw = kin.tips(params, tcp, columns=ext)
    Ju = (Jw * setup.tolerances[ext]).reshape(-1, len(ext))
    JtJ = J.T @ J
    P = len(cols)  # geometry and tip first; compliances (if any) follow and are marginalised
    Q = checks.alignment_basis(x, scale=False)
    Jp = Ju - Q @ (Q.T @ Ju)  # Ju with the alignment projected out, for every covariance below
    spread = float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))
    out, parts = [], (0.0, 0.0, 0.0)
    bound_error = (np.zeros((len(ext), len(ext))), np.zeros(len(ext)))
    for doubt in (1.0, checks.PRIOR_DOUBT):
        prior = sigma**2 * prior_info / doubt**2
        if doubt == 1.0 and information_inverse is not None:
            H_inv = information_inverse
        else:
            H_inv = np.linalg.pinv(JtJ + prior)
        if doubt == 1.0:
            information_inverse = H_inv
        bias = np.zeros(len(ext))
        bias[:P] = (-H_inv @ (prior @ u))[:P]
        cov = np.zeros((len(ext), len(ext)))
        cov[:P, :P] = (sigma**2 * H_inv)[:P, :P]
        scale = np.hypot((1.0 if doubt == 1.0 else SCALE_DOUBT) * scale_std, distance_scale) * spread
        if doubt == 1.0:
            geometric = checks.projected_rms(Ju, cov + np.outer(bias, bias), Q, Jp)
        else:
            geometric = verdict.rms_quantile(Ju, cov, bias, Q)  # the bound: a quantile, not the mean
            noise_cov = np.zeros_like(cov)
            noise_cov[:P, :P] = (sigma**2 * H_inv @ JtJ @ H_inv)[:P, :P]
            noise_ms = checks.projected_rms(Ju, noise_cov, Q, Jp) ** 2
            prior_ms = checks.projected_rms(Ju, cov - noise_cov + np.outer(bias, bias), Q, Jp) ** 2
            parts = (noise_ms, max(prior_ms, 0.0), scale**2)
            bound_error = (cov, bias)
        out.append(float(np.hypot(geometric, scale)))
    x_nominal = kin.tips(chain.params, setup.tcp_nominal, jacobian=False)[0]
    per_metre, along = _distance_effect(setup, J, sigma**2 * prior_info, Ju, Q, information_inverse, Jp)
    worse = _WorseInputs((x - x_nominal).ravel(), Ju, *bound_error, Q, (x - x.mean(axis=0)).ravel(),
                         float(np.hypot(SCALE_DOUBT * scale_std, distance_scale)), along)
    # a weaker prior pulls less: keep the larger
    return _Accuracy(out[0], max(out), parts, checks.aligned_rms(x_nominal, x), spread, per_metre, worse)


def _distance_effect(setup: _Setup, J: np.ndarray, prior: np.ndarray, Ju: np.ndarray, Q: np.ndarray,
                     information_inverse: np.ndarray | None = None,
                     projected: np.ndarray | None = None) -> tuple[float, np.ndarray | None]:
    """RMS workspace tip change [m] (base aligned) per metre of error in the single known distance
    (0 without exactly one), and that change itself (3K,) [m/m] (None): the fit's sensitivity to
    the given value, δu = H⁻¹ J_dᵀ w_d δd
    (Gauss–Newton at the MAP solution, H = JᵀJ + σ²Λ; the distance row is w_d (d(u) − given)),
    through the workspace Jacobian ``Ju``. A slipped distance scales the arm and, where the prior
    holds lengths near nominal, bends it too: more than the slip's uniform scale alone.
    ``information_inverse``: (JᵀJ + prior)⁺ if already computed; ``projected``: Ju − Q QᵀJu if so."""
    problem = setup.problem
    if len(problem.pairs) != 1:
        return 0.0, None
    m, P = problem.n_tip_rows, Ju.shape[1]
    row = J[m] * float(problem.pair_weights[0])
    H_inv = np.linalg.pinv(J.T @ J + prior) if information_inverse is None else information_inverse
    du = H_inv @ row
    return checks.projected_rms(Ju, np.outer(du[:P], du[:P]), Q, projected), Ju @ du[:P]


def _distance_tolerance(setup: _Setup) -> float:
    """The relative length-scale σ the known distances' stated tolerances leave (0 when they are
    taken as exact, or there are none): the distances combined as independent measurements."""
    ds = setup.dataset
    if not ds.distances or any(d.tolerance <= 0.0 for d in ds.distances):
        return 0.0
    return float(1.0 / np.sqrt(sum((d.metres / d.tolerance) ** 2 for d in ds.distances)))


def _prior_covariance(setup: _Setup, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The prior on the kinematic parameters the verdict's nominal reference uses: (flat φ columns,
    covariance [φ units²]) — Σ_φ(τ) of the joint-origin tolerances with the evidence's family
    scales ``tau`` (:mod:`urdfcal.fit.tolerances`), on the chain's structural columns."""
    cols = _structural_columns(setup.chain)
    return cols, setup.prior_model.covariance.total(tau)[np.ix_(cols, cols)]


def _structural_columns(chain: dh.DHChain) -> np.ndarray:
    """Flat φ columns of the parameters the chain's links have (:meth:`dh.DHChain.structural_mask`)."""
    return np.flatnonzero(chain.structural_mask().ravel())


def _nominal_reference(setup: _Setup, kin: ChainKinematics, prior: tuple[np.ndarray, np.ndarray],
                       sigma: float) -> verdict.NominalReference:
    """The nominal model's workspace error the verdict compares with (:mod:`urdfcal.fit.verdict`):
    prior-predictive over the workspace configurations ``kin``, checked against the nominal pivot
    scatter in the session (``setup.nominal_scatter``, on the structural columns ``prior[0]``)."""
    cols, cov = prior
    n_link = 5 * setup.chain.n
    ext = np.concatenate([cols, n_link + np.arange(3)])
    chain, tcp = setup.chain, setup.tcp_nominal
    x, Jw = kin.tips(chain.params, tcp, columns=ext)
    Jw = Jw.reshape(-1, len(ext))
    from_tolerances = verdict.prior_predictive_rms(Jw[:, : len(cols)], cov, x, Jw[:, len(cols):])
    shape = verdict.prior_predictive_rms(Jw[:, : len(cols)], cov, x, Jw[:, len(cols):], scale=True)
    ds = setup.dataset
    noise_dof = 3 * ds.n_samples - 3 * ds.n_points - 3
    kappa = verdict.scatter_scale_of(setup.nominal_scatter, cov, sigma, noise_dof)
    return verdict.nominal_reference(from_tolerances, kappa, shape)


def _median(v: np.ndarray) -> float:
    """The median of the values ``v`` (np.median's NaN check imports numpy.ma, ~25 ms a process)."""
    v = np.sort(np.ravel(v))
    return float(0.5 * (v[(len(v) - 1) // 2] + v[len(v) // 2]))


def _widened_notes(prior_scale: dict[str, float] | None, origin: OriginTolerances, cv) -> list[str]:
    """One note, in words a user can act on, when the evidence widened a prior family beyond
    ``verdict.WIDENED_PRIOR`` (none otherwise); ``origin`` gives the stated tolerances."""
    if not prior_scale:
        return []
    stated_of = {"translation": f"{_median(origin.translation) * 1e3:g} mm",
                 "rotation": f"{float(np.rad2deg(_median(origin.rotation))):g} deg",
                 "offset": f"{float(np.rad2deg(_median(origin.offset))):g} deg"}
    parts, flags = [], []
    for family, tau in prior_scale.items():
        if tau <= verdict.WIDENED_PRIOR:
            continue
        words, flag = verdict.FAMILY_WORDS[family]
        parts.append(f"{words} {tau:.1f}x the stated {stated_of[family]}")
        flags.append(flag)
    if not parts:
        return []
    agree = cv is not None and cv.agrees
    return [f"the data put the arm further from its URDF than the stated tolerances allow: {', '.join(parts)}. If this "
            f"URDF is a generic one or the arm was rebuilt, state tolerances it can be trusted to ({'; '.join(flags)}); "
            "otherwise suspect a point recorded with another tool or a fixture that moved — "
            + ("the cross-validation agrees with the widened prior (every point is predicted by the others)" if agree
               else "the result is at best WEAK until the cross-validation agrees (three or more points, each "
               "predicted by the others)")]


def _advice(setup: _Setup, scale_share: float, widened: bool, dropped: list[str], doubted: str | None = None,
            noisy: bool = False, word: str = verdict.WEAK) -> str:
    """What would make a result that is short of GOOD better, in words (the verdict's reason is
    said by the verdict itself, once)."""
    ds = setup.dataset
    if noisy:
        return ("were some points touched with another tool, did a fixture move, is it the right robot, or has the "
                "arm that much play? Record again with one tool and fixtures held still")
    if doubted:
        return (f"most of the bound is a possible slip of the only known distance {doubted}, which its test against the "
                "nominal link lengths cannot rule out: re-measure it, and measure a second pair (e.g. p1-p2) so that the "
                "two check each other")
    if dropped:
        return ("record the dropped point(s) again with the same tool and fixtures held still (the notes say why "
                "they were dropped), and calibrate again")
    if widened and ds.n_points < verdict.CROSSVAL_POINTS:
        return (f"touch at least {verdict.CROSSVAL_POINTS} points so that each is checked by the others (or state the "
                "tolerances this URDF can be trusted to)")
    if widened:
        return ("the prior had to be widened (see the notes): state the tolerances this URDF can be trusted to, "
                "or touch more points so that each is checked by the others")
    more = "record more points and orientations, tilted in several directions"
    if not ds.distances and ds.n_points >= 2:  # the pair farthest apart: the best lever on the scale
        means = PivotProblem.from_dataset(ds.with_distances([])).means(setup.tips_nominal)
        d = np.linalg.norm(means[:, None] - means[None], axis=2)
        a, b = sorted(np.unravel_index(int(np.argmax(d)), d.shape))
        measure = (f"measure the distance {ds.labels[a]}-{ds.labels[b]} (nominal {d[a, b]:.4f} m) and give it as "
                   f"--distance {ds.labels[a]} {ds.labels[b]} METRES")
        if scale_share > 0.5:
            return f"most of it is the length scale, which no session without a known distance can check: {measure}"
        return f"{measure}, and {more}"
    if ds.n_points < checks.MIN_POINTS:
        return f"touch at least {checks.MIN_POINTS} points spread over the workspace"
    return more


def _damped_directions(J, sigma, kinematic, cols, names, W, top=3) -> list[dict]:
    """Directions of the kinematic parameters where the prior outweighs the data.

    The data information F = JᵀJ/σ̂² (tip marginalised out) is compared with the prior's
    Σ_SS(τ)⁻¹ = WᵀW: in whitened units (L = W⁻¹) the eigen-directions of LᵀFL with a ratio below
    1 are reported, each mapped back to the parameters (L e, normalised).
    """
    L = np.linalg.solve(W, np.eye(len(W)))
    Ft = L.T @ checks.kinematic_information(J, sigma, kinematic) @ L
    w, V = np.linalg.eigh(0.5 * (Ft + Ft.T))
    out = []
    for lam, e in zip(w, V.T):
        if lam >= 1.0:
            break
        v = L @ e
        v = v / np.linalg.norm(v)
        order = np.argsort(-np.abs(v))[:top]
        out.append(
            {
                "data_to_prior": float(max(lam, 0.0)),
                "components": [{"name": names[cols[kinematic[i]]], "weight": float(v[i])} for i in order],
            }
        )
    return out
