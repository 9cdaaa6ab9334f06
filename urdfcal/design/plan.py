"""Experiment design for pivot sessions: judge a session before fitting it, and plan one.

Both rest on the linearised posterior of the calibration at the nominal model. For samples j
with tool tips x_j and tip Jacobians ∂x_j/∂φ (N, 3, P) — φ the DH parameters and the tool tip,
in units of their prior standard deviations (:class:`urdfcal.fit.calibration.PriorModel`) — the pivot
residuals r_j = x_j − x̄_g give the data information

    F = Σ_g Σ_{j∈g} (J_j − J̄_g)ᵀ (J_j − J̄_g) / σ²

(σ the per-axis tip noise: touch, plus the encoders through ∂x/∂θ), and the posterior
H = F + Λ with the prior Λ = Σ_SS⁻¹ on the kinematic parameters (the covariance the joint-origin
tolerances imply, :mod:`urdfcal.fit.tolerances`: the fit's own) and none on the tip. The gauge
is handled as in the fit (:mod:`urdfcal.fit.identify`): the global-rotation
directions of residual space are projected out of the Jacobian, and without a known distance
the length that holds the scale is not estimated (its tolerance enters the prediction as is).

- The *predicted workspace accuracy* is the RMS tool-tip error of the posterior covariance
  H⁻¹ propagated to :data:`urdfcal.fit.checks.WORKSPACE_SAMPLES` configurations within the limits,
  base frame aligned away (:func:`urdfcal.fit.checks.projected_rms`); the *nominal* error is the
  same with the prior alone.
- *Weak directions* are eigen-directions of the kinematic information (tool tip
  marginalised) where the data give less information than the tolerances.
- The *planner* draws, per fixed point, a pool of configurations that put the nominal tip on
  the point with the tool's z axis within a tilt of −z of the base frame (inverse kinematics
  from several seeds, random tilt axes and spins), then picks the rows greedily by
  D-optimality: each pick maximises log det H. Adding sample s to a point with m samples and
  mean Jacobian J̄ raises F by m/(m+1)·dᵀd/σ² with d = J_s − J̄ (Welford's update), so the
  gain of every candidate is log det(I₃ + m/(m+1)/σ² · d H⁻¹ dᵀ), a 3 × 3 determinant.

Arrays in, dataclasses out; no printing. Lengths in m, angles in rad, frames: base frame for
points and tips, tool frame for the TCP.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from ..errors import UrdfcalError
from ..fit import checks, identify
from ..fit.calibration import Prior, PriorModel
from ..fit.cost import ChainKinematics, PivotProblem
from ..fit.tolerances import whitening
from ..model import dh
from ..model.robot import Robot
from ..session.data import Dataset
from .simulate import angles_from_configurations, solve_ik, solve_ik_batch, solve_position_ik

TCP_PRIOR = 1e-6
"""Prior information on the tool tip (solver units of 1 cm): practically none, but it keeps
log det H finite before a point has its second sample."""

LIMIT_MARGIN = float(np.deg2rad(3.0))
"""rad: planned configurations stay this far inside the joint limits (a quarter of a short range)."""

WEAK_RATIO = 1.0
"""A direction is weak when the data give it less information than the tolerances (ratio < 1)."""

SEEDS_PER_POINT = 4
"""Tool-down IK solutions per point the candidate orientations start from."""

SEED_TRIES = 40
"""Random starts tried per point for those seeds."""

MIN_ORIENTATIONS = 3
"""Fewest feasible orientations a point must offer to be planned at all."""

MIN_HEIGHT = 0.05
"""m: points the planner chooses lie at least this far above the base frame's xy plane (the
fixture stands on the table the arm is mounted on, the tool points down at it)."""


@dataclass(frozen=True)
class Noise:
    """Measurement noise: touch per axis [m] and encoders [rad] (prismatic joints: none)."""

    touch: float = 1e-4
    encoder: float = 20e-6

    def tip_sigma(self, J_theta: np.ndarray) -> float:
        """Per-axis tip noise [m] for joint-angle Jacobians ∂x/∂q (N, 3, n) at the samples: the
        touch noise plus the encoder noise each joint carries to the tip, averaged over samples."""
        if not J_theta.size:
            return self.touch
        enc = self.encoder**2 * float(np.mean(np.sum(J_theta**2, axis=(1, 2)))) / 3.0
        return float(np.sqrt(self.touch**2 + enc))


@dataclass(frozen=True)
class Design:
    """The parameters a session estimates and the prior on them.

    columns: estimated φ columns (structural, minus the held scale length without a distance);
    prior: (P, P) prior information on them in solver units: Σ_SS⁻¹ of the joint-origin
    tolerances (:mod:`urdfcal.fit.tolerances`, the same Σ_φ as the fit's) on the kinematic
    columns, ``TCP_PRIOR`` on the tip; held_scale: held φ columns whose prior still enters the
    prediction; prior_cov: (P + h, P + h) prior covariance on columns and held (tip rows 0: the
    nominal model is judged with the tip known); tolerances: (5n + 3,) solver units of φ (prior σ).
    """

    chain: dh.DHChain
    columns: np.ndarray
    prior: np.ndarray
    held_scale: np.ndarray
    tolerances: np.ndarray
    names: list[str]
    prior_cov: np.ndarray

    @staticmethod
    def of(robot: Robot, chain: dh.DHChain, prior: Prior, has_distance: bool) -> "Design":
        n = chain.n
        model = PriorModel.of(robot, chain, prior)
        tol = model.scales
        structural = np.concatenate([chain.structural_mask().ravel(), np.ones(3, dtype=bool)])
        cols = np.flatnonzero(structural)
        held = np.zeros(0, dtype=int)
        if not has_distance:
            held = np.array([identify.scale_length(chain)])
            cols = cols[cols != held[0]]
        ext = np.concatenate([cols, held]).astype(int)
        kin_ext = np.flatnonzero(ext < 5 * n)
        cov = np.zeros((len(ext), len(ext)))
        cov[np.ix_(kin_ext, kin_ext)] = model.covariance.restricted(ext[kin_ext], tol[ext[kin_ext]]).sum(axis=0)
        kin = np.flatnonzero(cols < 5 * n)
        info = np.zeros((len(cols), len(cols)))
        info[np.ix_(kin, kin)] = whitening(cov[np.ix_(kin, kin)])[1]
        tip = np.flatnonzero(cols >= 5 * n)
        info[tip, tip] = TCP_PRIOR
        return Design(chain, cols, info, held, tol, identify.parameter_names(chain), cov)

    @property
    def kinematic(self) -> np.ndarray:
        """Positions in ``columns`` of the kinematic (non-tip) parameters."""
        return np.flatnonzero(self.columns < 5 * self.chain.n)

    def scaled(self, J: np.ndarray) -> np.ndarray:
        """Tip Jacobian (N, 3, 5n + 3) → on the estimated columns, in solver units."""
        return J[:, :, self.columns] * self.tolerances[self.columns]


@dataclass(frozen=True)
class Workspace:
    """Tip Jacobian over workspace configurations, for predicted accuracies."""

    J: np.ndarray  # (3K, len(columns) + len(held_scale)) solver units
    Q: np.ndarray  # alignment basis (3K, 6)
    n_estimated: int
    prior_cov: np.ndarray  # the design's prior covariance on columns + held

    @staticmethod
    def of(robot: Robot, design: Design, tcp: np.ndarray) -> "Workspace":
        ext = np.concatenate([design.columns, design.held_scale]).astype(int)
        kin = ChainKinematics(robot, design.chain, robot.spread_angles(checks.WORKSPACE_SAMPLES))
        x, Jw = kin.tips(design.chain.params, tcp, columns=ext)
        return Workspace((Jw * design.tolerances[ext]).reshape(-1, len(ext)), checks.alignment_basis(x, scale=False),
                         len(design.columns), design.prior_cov)

    def rms(self, cov: np.ndarray) -> float:
        """Predicted RMS tip error [m] of an estimate with covariance ``cov`` (estimated columns);
        the held scale length keeps its prior variance."""
        P = self.n_estimated
        full = np.zeros((self.J.shape[1],) * 2)
        full[:P, :P] = cov
        full[P:, P:] = self.prior_cov[P:, P:]
        return checks.projected_rms(self.J, full, self.Q)

    def nominal_rms(self, design: Design) -> float:
        """Expected RMS tip error [m] of the nominal model from the tolerances alone (tip known):
        the prior-predictive error of Σ_φ."""
        return checks.projected_rms(self.J, self.prior_cov, self.Q)


def data_information(Js: np.ndarray, group: np.ndarray, n_points: int, sigma: float,
                     gauge: np.ndarray | None = None) -> np.ndarray:
    """F (P, P) of scaled tip Jacobians ``Js`` (N, 3, P) grouped by point, noise ``sigma`` [m];
    ``gauge`` (3N, k) residual-space directions to project out first."""
    N, _, P = Js.shape
    means = np.zeros((n_points, 3, P))
    np.add.at(means, group, Js)
    counts = np.bincount(group, minlength=n_points)
    means /= np.maximum(counts, 1)[:, None, None]
    D = (Js - means[group]).reshape(3 * N, P)
    if gauge is not None and gauge.shape[1]:
        D = D - gauge @ (gauge.T @ D)
    return D.T @ D / sigma**2


@dataclass(frozen=True)
class WeakDirection:
    """A parameter combination the data barely observe: ``data_to_prior`` < 1, its largest
    components (name, weight), and optionally the advice which extra poses help most."""

    data_to_prior: float
    components: list[tuple[str, float]]
    advice: str = ""

    def describe(self) -> str:
        name, _ = self.components[0]
        joint, _, fld = name.rpartition(".")
        words = {"theta": "joint offset", "d": "offset along its axis (d)", "a": "link length (a)",
                 "alpha": "twist (alpha)", "beta": "twist about y (beta)"}.get(fld, fld)
        others = ", ".join(n for n, _ in self.components[1:])
        text = (f"{joint} {words} barely observed (data/prior {self.data_to_prior:.2f}"
                + (f", with {others})" if others else ")"))
        return text + (f": {self.advice}" if self.advice else "")


def _kinematic_part(F: np.ndarray, design: Design) -> np.ndarray:
    """F on the kinematic columns with the tool tip marginalised (no prior on it)."""
    k = design.kinematic
    t = np.setdiff1d(np.arange(len(design.columns)), k)
    Fk = F[np.ix_(k, k)]
    if len(t):
        Fk = Fk - F[np.ix_(k, t)] @ np.linalg.pinv(F[np.ix_(t, t)]) @ F[np.ix_(t, k)]
    return 0.5 * (Fk + Fk.T)


def observable_basis(robot: Robot, design: Design) -> np.ndarray:
    """Orthonormal basis (len(kinematic), r) of the kinematic directions a rich session observes:
    the range of the information of generic configurations (as :func:`identify.structural_count`),
    global rotations projected out. The rest (base gauge, what the tool tip absorbs) no session sees."""
    angles = robot.spread_angles(48)
    group = np.repeat(np.arange(6), 8)
    kin = ChainKinematics(robot, design.chain, angles)
    x, J = kin.tips(design.chain.params, np.array([0.01, 0.02, 0.1]))
    ds = Dataset.from_arrays(angles, [f"g{g}" for g in group])
    r, _ = PivotProblem.from_dataset(ds).residuals(x)
    F = data_information(design.scaled(J), group, 6, 1.0, identify.gauge_directions(r, 0))
    w, V = np.linalg.eigh(_kinematic_part(F, design))
    return V[:, w > identify.RANK_TOLERANCE * w[-1]]


def weak_directions(F: np.ndarray, design: Design, basis: np.ndarray, top: int = 3) -> list[tuple[WeakDirection, np.ndarray]]:
    """Weak kinematic directions of data information ``F`` (estimated columns, solver units),
    tip marginalised, within the observable ``basis``, against the prior information Σ_SS⁻¹
    (``design.prior``): the generalised eigenproblem Bᵀ F B v = λ Bᵀ Λ B v, λ the data/prior
    ratio. Each comes with its vector over the estimated columns, scaled to unit prior
    information (vᵀΛv = 1, so that a pose's added information along it is in prior units),
    weakest first."""
    k = design.kinematic
    Fk = basis.T @ _kinematic_part(F, design) @ basis
    Pk = basis.T @ design.prior[np.ix_(k, k)] @ basis
    Li = np.linalg.inv(np.linalg.cholesky(0.5 * (Pk + Pk.T)))
    M = Li @ Fk @ Li.T
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    out = []
    for lam, e in zip(w, V.T):
        if lam >= WEAK_RATIO:
            break
        vk = basis @ (Li.T @ e)
        unit = vk / np.linalg.norm(vk)
        order = np.argsort(-np.abs(unit))[:top]
        comps = [(design.names[design.columns[k[i]]], float(unit[i])) for i in order]
        full = np.zeros(len(design.columns))
        full[k] = vk
        out.append((WeakDirection(float(max(lam, 0.0)), comps), full))
    return out


# --- what a recorded session determines ---------------------------------------------------------


@dataclass(frozen=True)
class Assessment:
    """The linearised design view of a recorded session at nominal: what it determines, the
    workspace error that predicts and its weak directions, for advice. It gives no verdict: the one
    judge (:func:`urdfcal.fit.judge.judge_session`, what ``calibrate`` says) does."""

    n_samples: int
    n_points: int
    identified: int
    structural: int
    sigma: float  # m, per-axis tip noise assumed
    predicted_rms: float  # m, workspace, calibrated
    nominal_rms: float  # m, workspace, nominal model, from the tolerances
    weak: list[WeakDirection] = field(default_factory=list)

    @property
    def ratio(self) -> float:
        return self.predicted_rms / self.nominal_rms if self.nominal_rms > 0 else float("inf")


def session_jacobians(robot: Robot, chain: dh.DHChain, dataset: Dataset, tcp: np.ndarray | None = None):
    """(tips (N, 3), ∂x/∂φ (N, 3, 5n + 3), tcp) at nominal; the tip from the pivot fit if not given."""
    from ..fit.pivot import pivot_tcp

    kin = ChainKinematics(robot, chain, dataset.angles)
    if tcp is None:
        tcp = pivot_tcp(kin.tool_poses(chain.params, keep_jacobian=True), dataset.group, dataset.n_points)[0]
    x, J = kin.tips(chain.params, np.asarray(tcp, dtype=float))
    return x, J, np.asarray(tcp, dtype=float)


def theta_jacobian(J: np.ndarray, chain: dh.DHChain) -> np.ndarray:
    """∂x/∂q (N, 3, revolute joints) from the full tip Jacobian: ∂x/∂θ_k is joint k's column."""
    rev = np.flatnonzero(~np.asarray(chain.prismatic))
    return J[:, :, 5 * rev + dh.THETA]


def assess(robot: Robot, dataset: Dataset, noise: Noise = Noise(), prior: Prior = Prior(),
           sigma: float | None = None, tcp: np.ndarray | None = None,
           max_tilt: float = float(np.deg2rad(40.0)), advise: bool = True,
           basis: np.ndarray | None = None) -> Assessment:
    """Judge ``dataset`` at the nominal model before fitting it.

    ``sigma`` [m] overrides the per-axis tip noise from ``noise`` (e.g. a fit's σ̂); ``tcp``
    [m, tool frame] the pivot estimate. Each weak direction carries advice: at which point an
    extra orientation, the point's first recorded orientation tilted about the base frame's x or
    y axis by ``max_tilt``·¾, adds most information to it; ``advise=False`` skips that search
    (inverse kinematics, most of the time: ``record`` assesses after every captured row), and
    ``basis`` is :func:`observable_basis` of the robot and design when already computed.
    """
    chain = dh.chain_from_robot(robot)
    has_distance = len(dataset.distances) > 0
    design = Design.of(robot, chain, prior, has_distance)
    x, J, tcp = session_jacobians(robot, chain, dataset, tcp)
    problem = PivotProblem.from_dataset(dataset)
    r, Jr = problem.residuals(x, J)
    m = problem.n_tip_rows
    tol = design.tolerances
    identified = len(identify.select(chain, Jr, r, m, tol, has_distance).identified)
    structural = identify.structural_count(robot, chain, tol, has_distance)
    s = noise.tip_sigma(theta_jacobian(J, chain)) if sigma is None else float(sigma)
    gauge = identify.gauge_directions(r[:m], 0)
    Jc = Jr[:, design.columns] * tol[design.columns]
    Jc[:m] -= gauge @ (gauge.T @ Jc[:m])
    F = Jc.T @ Jc / s**2
    ws = Workspace.of(robot, design, tcp)
    weak = []
    if basis is None:
        basis = observable_basis(robot, design)
    for w, v in weak_directions(F, design, basis):
        advice = _advice(robot, dataset, design, x, design.scaled(J), tcp, v, s, 0.75 * max_tilt) if advise else ""
        weak.append(replace(w, advice=advice))
    return Assessment(dataset.n_samples, dataset.n_points, identified, structural, s,
                      ws.rms(np.linalg.inv(F + design.prior)), ws.nominal_rms(design), weak)


MIN_ADVICE_GAIN = 0.05
"""Smallest rise of data/prior per extra pose worth advising (it prints as 0.05; below it the
pose would change nothing a user could see)."""


def _advice(robot: Robot, ds: Dataset, design: Design, x: np.ndarray, Js: np.ndarray, tcp: np.ndarray,
            v: np.ndarray, sigma: float, tilt: float) -> str:
    """Which extra pose (point, tilt axis of the base frame) adds most information along ``v``, in
    words; poses that raise data/prior by less than :data:`MIN_ADVICE_GAIN` are no advice."""
    best = (MIN_ADVICE_GAIN, "")
    for g, label in enumerate(ds.labels):
        rows = np.flatnonzero(ds.group == g)
        X = x[rows].mean(axis=0)
        starts = list(robot.configurations(ds.angles[rows[:3]]))
        R0 = robot.frame_poses(ds.angles[rows[:1]])[0][:3, :3]
        mean, count = Js[rows].mean(axis=0), len(rows)
        for name, axis in (("x", np.array([1.0, 0, 0])), ("y", np.array([0, 1.0, 0]))):
            for sign in (1.0, -1.0):
                # exp3 on the left: the tool turns about an axis of the base frame (through the tip)
                a = pose_at(robot, robot.model, X, tcp, pin.exp3(sign * tilt * axis) @ R0, starts)
                if a is None:
                    continue
                _, Ja = ChainKinematics(robot, design.chain, a[None]).tips(design.chain.params, tcp)
                d = design.scaled(Ja)[0] - mean
                gain = count / (count + 1.0) * float(np.sum((d @ v) ** 2)) / sigma**2
                if gain >= best[0]:
                    best = (gain, f"add orientations at {label} tilted about the base {name} axis ({name} of frame "
                                  f"'{robot.base_frame}', {'+' if sign > 0 else '-'}{np.rad2deg(tilt):.0f} deg; each such "
                                  f"pose raises data/prior by about {gain:.2f})")
    return best[1] or "add points elsewhere in the workspace (no extra orientation at these points helps)"


# --- planning --------------------------------------------------------------------------------


def tool_down(spin: float) -> np.ndarray:
    """R_base_tool with the tool's z axis along −z of the base frame, turned by ``spin`` about it."""
    return np.diag([1.0, -1.0, -1.0]) @ pin.exp3(np.array([0.0, 0.0, spin]))


def tilted(rng: np.random.Generator, max_tilt: float) -> np.ndarray:
    """A random tool orientation: tool z within ``max_tilt`` of −z (uniform over the cap's area
    in tilt², uniform azimuth), any spin about the tool axis."""
    az = rng.uniform(0.0, 2.0 * np.pi)
    tilt = max_tilt * np.sqrt(rng.uniform())
    axis = np.array([np.cos(az), np.sin(az), 0.0])
    return pin.exp3(axis * tilt) @ tool_down(rng.uniform(-np.pi, np.pi))


def tilt_of(R_base_tool: np.ndarray) -> np.ndarray:
    """Angle [rad] between the tool's z axis and −z of the base frame, (N,) for (N, 3, 3)."""
    return np.arccos(np.clip(-np.asarray(R_base_tool)[..., 2, 2], -1.0, 1.0))


def within_margin(robot: Robot, angles: np.ndarray, margin: float = LIMIT_MARGIN) -> np.ndarray:
    """(N,) rows of chain ``angles`` inside the limits by ``margin`` (a quarter of short ranges)."""
    lo, hi = robot.joint_limits()
    inset = np.minimum(margin, 0.25 * (hi - lo))
    a = np.atleast_2d(angles)
    return np.all((a >= lo + inset) & (a <= hi - inset), axis=1)


def _pose(R: np.ndarray, point: np.ndarray, tcp: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, point - R @ tcp
    return T


def pose_at(robot: Robot, model: pin.Model, point: np.ndarray, tcp: np.ndarray, R: np.ndarray,
            starts: list[np.ndarray], margin: float = LIMIT_MARGIN) -> np.ndarray | None:
    """Chain angles (n,) putting the tip ``tcp`` on ``point`` in orientation ``R`` (base frame),
    inside the limits by the margin, by IK from each of ``starts`` (Pinocchio q) in turn; or None."""
    for q0 in starts:
        q = solve_ik(robot, model, _pose(R, point, tcp), q0)
        if q is None:
            continue
        a = angles_from_configurations(robot, q)[0]
        if within_margin(robot, a[None], margin)[0]:
            return a
    return None


def seeds_at(robot: Robot, point: np.ndarray, tcp: np.ndarray, rng: np.random.Generator,
             count: int = SEEDS_PER_POINT, tries: int = SEED_TRIES) -> list[np.ndarray]:
    """Up to ``count`` tool-down configurations (Pinocchio q) with the nominal tip on ``point``:
    from random starts, the tip moved onto the point first (position IK, which converges from
    far), then the tool turned down about it (pose IK) keeping its spin."""
    out = []
    for _ in range(tries):
        start = robot.configurations(robot.random_angles(rng, 1, margin=0.3))[0]
        q1 = solve_position_ik(robot, robot.model, point, tcp, start, iterations=100, tolerance=1e-6)
        if q1 is None:
            continue
        R1 = robot.frame_poses(angles_from_configurations(robot, q1))[0][:3, :3]
        spin = float(np.arctan2(-R1[1, 0], R1[0, 0]))  # tool x's azimuth, as tool_down(spin) has it
        turn = pin.log3(tool_down(spin) @ R1.T)  # turned down in steps (continuation)
        a = None
        for t in (0.25, 0.5, 0.75, 1.0):
            a = pose_at(robot, robot.model, point, tcp, pin.exp3(t * turn) @ R1, [q1], margin=0.0)
            if a is None:
                break
            q1 = robot.configurations(a)[0]
        if a is not None and within_margin(robot, a[None])[0]:
            out.append(robot.configurations(a)[0])
            if len(out) >= count:
                break
    return out


def chain_joints_between(robot: Robot, joint_a: int, joint_b: int) -> list[int]:
    """Chain indices (0 … n−1) of the chain joints on the kinematic-tree path between the bodies of
    Pinocchio joints ``joint_a`` and ``joint_b``: the joints that move those two bodies against
    each other (joints outside the chain are held, so they move nothing)."""
    def ancestors(j: int) -> set[int]:
        out = set()
        while j > 0:
            out.add(j)
            j = robot.model.parents[j]
        return out

    chain = {int(j): k for k, j in enumerate(robot.joint_ids)}
    return sorted(chain[j] for j in ancestors(joint_a) ^ ancestors(joint_b) if j in chain)


class CollisionChecker:
    """Self-collision of the robot's collision geometry (Pinocchio + coal).

    Which pairs of bodies are checked is decided once per checker, from the kinematic tree, a
    spread of ``samples`` configurations and the joint limits. Not checked:

    - pairs that no chain joint moves against each other (one body, or bodies joined by fixed
      joints or joints held outside the chain, as a hand and its fingers): their contact never
      changes, always (overlapping meshes) or never;
    - pairs that touch in most of the spread (meshes overlapping at a joint);
    - pairs that a single chain joint moves against each other (neighbouring links and what is
      fixed to them, an SRDF's "Adjacent" pairs) and that touch nowhere on a sample of that
      joint's range: the spread and the joint's two limits, inset by ``LIMIT_MARGIN`` (where two
      sides of a joint fold onto each other). Their meshes meet at the joint, so coal descends
      to their finest level on every check: they took 95 % of a Panda's check time. A pair that
      touches near a limit (a Kinova's link 4 and 5 within 18 deg of joint 5's) stays checked.

    ``n_pairs`` pairs are checked; ``n_neighbours`` more, which do not overlap in most of the
    spread, were left out by the first and last rules.
    """

    def __init__(self, robot: Robot, geom: pin.GeometryModel, samples: int = 24):
        self.robot, self.geom = robot, geom
        geom.addAllCollisionPairs()
        parent = [o.parentJoint for o in geom.geometryObjects]
        moving = [chain_joints_between(robot, parent[p.first], parent[p.second]) for p in geom.collisionPairs]
        data = pin.GeometryData(geom)
        mdata = robot.model.createData()
        hits = np.zeros(len(geom.collisionPairs))
        configs = robot.configurations(robot.spread_angles(samples))
        for q in configs:
            pin.computeCollisions(robot.model, mdata, geom, data, q, False)
            hits += [r.isCollision() for r in data.collisionResults]
        lo, hi = robot.joint_limits()
        inset = np.minimum(LIMIT_MARGIN, 0.25 * (hi - lo))
        middle = robot.spread_angles(1)[0]
        for j in sorted({m[0] for m in moving if len(m) == 1}):
            pairs = [k for k, m in enumerate(moving) if m == [j] and not hits[k]]
            for limit in (lo[j] + inset[j], hi[j] - inset[j]):
                if not np.isfinite(limit):
                    continue
                angles = middle.copy()
                angles[j] = limit
                pin.updateGeometryPlacements(robot.model, mdata, geom, data, robot.configurations(angles)[0])
                for k in pairs:
                    hits[k] += pin.computeCollision(geom, data, k)
        overlapping = hits > 0.5 * len(configs)
        neighbours = [not overlapping[k] and (not m or (len(m) == 1 and not hits[k])) for k, m in enumerate(moving)]
        self.n_neighbours = int(sum(neighbours))
        kept = [pin.CollisionPair(p.first, p.second) for k, p in enumerate(geom.collisionPairs)
                if not (neighbours[k] or overlapping[k])]  # copies: the list's own entries go with it
        geom.removeAllCollisionPairs()
        for pair in kept:
            geom.addCollisionPair(pair)
        self.data = pin.GeometryData(geom)
        self.mdata = robot.model.createData()

    @property
    def n_pairs(self) -> int:
        return len(self.geom.collisionPairs)

    def collides(self, angles: np.ndarray) -> bool:
        q = self.robot.configurations(angles)[0]
        return bool(pin.computeCollisions(self.robot.model, self.mdata, self.geom, self.data, q, True))


MESHES_NAMED = 3
"""Unloadable collision meshes named in the refusal (the count says how many in all)."""


def load_collision_checker(robot: Robot) -> CollisionChecker | None:
    """The self-collision checker of the URDF's declared collision geometry; None only when the
    URDF declares no ``<collision>`` element at all.

    Meshes are resolved with the robot's package rules (``--package-dir``); visual geometry is
    not loaded.

    Raises:
        RobotError: a declared collision mesh cannot be found (unknown package or missing file)
            or read, naming the meshes, ``--package-dir`` and ``--no-collision``: a plan must not
            silently skip the check it was asked for.
    """
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from ..errors import RobotError
    from ..model.packages import package_name

    root = robot.urdf_root()
    collisions = list(root.iter("collision"))
    if not collisions:
        return None
    unfound: list[str] = []
    packages: list[str] = []
    for collision in collisions:
        for mesh in collision.iter("mesh"):
            uri = mesh.get("filename", "")
            path = robot.packages.resolve(uri) if uri else None
            if path is None or not Path(path).is_file():
                unfound.append(uri or "(empty filename)")
                if path is None and uri.startswith("package://"):
                    packages.append(package_name(uri)[0])
                continue
            mesh.set("filename", str(path))
    skip = "or give --no-collision to plan without the self-collision check"
    if unfound:
        shown = ", ".join(dict.fromkeys(unfound[:MESHES_NAMED]))
        more = f" and {len(unfound) - MESHES_NAMED} more" if len(unfound) > MESHES_NAMED else ""
        hint = (f"give --package-dir {packages[0]}=DIR" if packages else
                "give --package-dir NAME=DIR if the package resolves to the wrong folder")
        raise RobotError(f"{robot.urdf_path}: {len(unfound)} collision mesh(es) cannot be found ({shown}{more}): "
                         f"{hint}, {skip}")
    for parent in list(root.iter()):  # only collision geometry is loaded
        for visual in [c for c in parent if c.tag == "visual"]:
            parent.remove(visual)
    try:
        geom = pin.buildGeomFromUrdfString(robot.model, ET.tostring(root, encoding="unicode"), pin.GeometryType.COLLISION)
    except (RuntimeError, ValueError) as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        said = next((ln.removeprefix("message: ") for ln in lines if ln.startswith("message:")), lines[0] if lines else "")
        raise RobotError(f"{robot.urdf_path}: the collision geometry cannot be loaded ({said or 'unreadable geometry'}): "
                         f"fix the mesh, {skip}") from None
    if not geom.ngeoms:
        raise RobotError(f"{robot.urdf_path}: {len(collisions)} <collision> element(s) but no loadable geometry: "
                         f"fix them, {skip}")
    return CollisionChecker(robot, geom)


@dataclass(frozen=True)
class Plan:
    """A planned session: ``angles`` (N, n) with ``labels`` (N,) on ``points`` (G, 3) [m, base]."""

    angles: np.ndarray
    labels: list[str]
    points: np.ndarray
    sigma: float
    predicted_rms: float  # m, planned session
    random_rms: float  # m, median over random picks of the same size from the same pool
    nominal_rms: float  # m
    weak: list[WeakDirection]
    infeasible: list[str]
    pool_sizes: list[int]
    collision_pairs: int | None  # None: no collision geometry checked

    def dataset(self) -> Dataset:
        return Dataset.from_arrays(self.angles, self.labels)


@dataclass(frozen=True)
class PlanRequest:
    """What to plan: ``orientations`` per point at ``points`` (G, 3) [m, base] or ``n_points``
    chosen within reach; tool tip ``tcp`` [m, tool frame]; tilt limit [rad]; pool per point."""

    tcp: np.ndarray
    orientations: int
    n_points: int = 3
    points: np.ndarray | None = None
    max_tilt: float = float(np.deg2rad(40.0))
    noise: Noise = Noise()
    prior: Prior = Prior()
    pool: int = 60
    min_separation: float = 0.15
    known_distance: bool = False  # the distances of distance_pairs will be measured (p0-p1, p1-p2)


def candidate_pool(robot: Robot, point: np.ndarray, tcp: np.ndarray, seeds: list[np.ndarray], rng, max_tilt: float,
                   count: int, collisions: CollisionChecker | None = None) -> tuple[np.ndarray, int]:
    """Up to ``count`` feasible configurations (K, n) with the nominal tip on ``point`` and the tool
    within ``max_tilt`` of −z; also how many orientations were tried."""
    # as pose_at per orientation in turn (try t from seed t, then seed t + 1), but the IK of a
    # chunk of orientations solved at once (solve_ik_batch); the generator is rewound to where
    # the one-by-one loop would have stopped, so the same orientations are drawn either way
    chain = dh.chain_from_robot(robot)  # (a few ms)
    starts = angles_from_configurations(robot, np.array(seeds))
    rows: list[np.ndarray] = []
    tried = 0
    while len(rows) < count and tried < 3 * count:
        state = rng.bit_generator.state
        m = min(3 * count - tried, 2 * (count - len(rows)) + 8)
        T = np.array([_pose(tilted(rng, max_tilt), point, tcp) for _ in range(m)])
        t = tried + 1 + np.arange(m)
        a, ok = solve_ik_batch(robot, chain, T, starts[t % len(starts)])
        ok &= within_margin(robot, a)
        if len(starts) > 1 and not ok.all():
            redo = np.flatnonzero(~ok)
            a2, ok2 = solve_ik_batch(robot, chain, T[redo], starts[(t[redo] + 1) % len(starts)])
            a[redo], ok[redo] = a2, ok2 & within_margin(robot, a2)
        used = m
        for j in np.flatnonzero(ok):
            if collisions is not None and collisions.collides(a[j]):
                continue
            rows.append(a[j])
            if len(rows) >= count:
                used = int(j) + 1
                break
        if used < m:
            rng.bit_generator.state = state
            for _ in range(used):
                tilted(rng, max_tilt)
        tried += used
    return np.array(rows).reshape(-1, robot.n_joints), tried


POINT_CANDIDATES = 3
"""The planner considers this many times the asked number of points (reachable, spread) and
keeps the subset whose greedy plan predicts the smallest workspace error."""

POINT_SUBSETS = 60
"""At most this many subsets of the candidate points are planned and compared."""


def _candidate_points(robot: Robot, req: PlanRequest, rng, collisions, progress=None) -> tuple[list, list, int]:
    """Up to ``POINT_CANDIDATES`` × ``n_points`` fixed points within reach, above the base plane,
    spread (farthest-first), each with its pool of at least 2 × orientations configurations;
    also how many tried points were skipped (not reachable tool-down, or too few orientations)."""
    want = POINT_CANDIDATES * req.n_points
    points: list[np.ndarray] = []
    pools: list[np.ndarray] = []
    angles = robot.random_angles(rng, 40 * want, margin=0.4)
    T = robot.frame_poses(angles)
    tips = T[:, :3, :3] @ req.tcp + T[:, :3, 3]
    tips = tips[tips[:, 2] >= MIN_HEIGHT]
    if not len(tips):
        raise UrdfcalError(f"no tip position of random configurations lies {MIN_HEIGHT} m above the base frame's xy "
                           "plane: give the fixture points with --point")
    remaining = list(range(len(tips)))
    pools_reported: list[int] = []
    nxt = int(rng.integers(len(tips)))
    skipped = 0
    for tried in range(4 * want):
        remaining.remove(nxt)
        X = tips[nxt]
        seeds = seeds_at(robot, X, req.tcp, rng, tries=8)
        if seeds:
            pool, _ = candidate_pool(robot, X, req.tcp, seeds, rng, req.max_tilt, req.pool, collisions)
            if len(pool) >= max(2 * req.orientations, MIN_ORIENTATIONS):
                points.append(X)
                pools.append(pool)
            else:
                skipped += 1
        else:
            skipped += 1
        if progress is not None and len(points) > len(pools_reported):
            pools_reported.append(len(pools[-1]))
            progress(f"candidate point {len(points)} of {want} ({tried + 1} tried, {len(pools[-1])} configurations)",
                     len(points), want)
        if len(points) >= want or not remaining:
            break
        ref = np.array(points) if points else X[None]
        rem = np.array(remaining)
        dist = np.min(np.linalg.norm(tips[rem][:, None] - ref[None], axis=2), axis=1)
        ok = rem[dist >= req.min_separation]
        nxt = int(rng.choice(ok)) if len(ok) and tried % 2 else int(rem[np.argmax(dist)])
    if len(points) < req.n_points:
        raise UrdfcalError(f"could find only {len(points)} of {req.n_points} fixed points reachable in "
                           f"{2 * req.orientations} orientations within {np.rad2deg(req.max_tilt):.0f} deg of -z: "
                           "ask for fewer points or orientations, or a larger --max-tilt-deg (the planner "
                           "takes the tool's z axis as its approach direction)")
    return points, pools, skipped


def _subsets(n: int, k: int, rng) -> list[tuple[int, ...]]:
    """All k-subsets of range(n), or ``POINT_SUBSETS`` random ones (the first k always included)."""
    from itertools import combinations
    from math import comb

    if comb(n, k) <= POINT_SUBSETS:
        return list(combinations(range(n), k))
    out = {tuple(range(k))}
    while len(out) < POINT_SUBSETS:
        out.add(tuple(sorted(rng.choice(n, size=k, replace=False).tolist())))
    return sorted(out)


def distance_pairs(n_points: int) -> list[tuple[int, int]]:
    """The pairs whose distance a planned session measures: p0-p1, and p1-p2 when there are three
    or more points, so that the two check each other (method notes §13)."""
    return [(0, 1), (1, 2)] if n_points >= 3 else [(0, 1)] if n_points >= 2 else []


def distance_information(points: np.ndarray, means: list[np.ndarray], counts: list[int], sigma: float,
                         pairs: list[tuple[int, int]] | None = None) -> np.ndarray:
    """Information (P, P) of known distances between points (positions (G, 3) [m]; ``pairs``,
    default p0-p1) with mean scaled Jacobians ``means[g]`` (3, P) over ``counts[g]`` samples: the
    residuals (‖x̄_a − x̄_b‖ − D)/√(1/m_a + 1/m_b) of :class:`urdfcal.fit.cost.PivotProblem`."""
    out = np.zeros((means[0].shape[-1],) * 2)
    for a, b in ([(0, 1)] if pairs is None else pairs):
        u = (points[a] - points[b]) / np.linalg.norm(points[a] - points[b])
        row = u @ (means[a] - means[b]) / np.sqrt(1.0 / counts[a] + 1.0 / counts[b])
        out += np.outer(row, row) / sigma**2
    return out


def _det3(M: np.ndarray) -> np.ndarray:
    """Determinants (K,) of 3 x 3 matrices (K, 3, 3), written out (slogdet's LU costs 10x more here)."""
    return (M[:, 0, 0] * (M[:, 1, 1] * M[:, 2, 2] - M[:, 1, 2] * M[:, 2, 1])
            - M[:, 0, 1] * (M[:, 1, 0] * M[:, 2, 2] - M[:, 1, 2] * M[:, 2, 0])
            + M[:, 0, 2] * (M[:, 1, 0] * M[:, 2, 1] - M[:, 1, 1] * M[:, 2, 0]))


def greedy_d_optimal(Js: list[np.ndarray], quota: int, sigma: float,
                     prior: np.ndarray, start: np.ndarray | None = None) -> list[list[int]]:
    """Greedy log-det selection of ``quota`` rows per point from candidate Jacobians ``Js[g]``
    (K_g, 3, P) (solver units), noise ``sigma`` [m], prior information (P, P) (or its diagonal (P,)), and a fixed
    information ``start`` (P, P) (a known distance's) added to it. Returns the chosen indices per point, in pick order."""
    G = len(Js)
    prior = np.asarray(prior, dtype=float)
    H = (np.diag(prior) if prior.ndim == 1 else prior.copy()) + (0.0 if start is None else start)
    chosen: list[list[int]] = [[] for _ in range(G)]
    means = [J.mean(axis=0) for J in Js]  # before a point's first pick: the pool's mean
    alive = [np.ones(len(J), dtype=bool) for J in Js]
    counts = [0] * G
    total = sum(min(quota, len(J)) for J in Js)
    while sum(counts) < total:
        Hinv = np.linalg.inv(H)
        best = (-np.inf, -1, -1)
        for g in range(G):
            if counts[g] >= quota or not alive[g].any():
                continue
            D = Js[g] - means[g]
            w = (counts[g] / (counts[g] + 1.0) if counts[g] else 1.0) / sigma**2
            M = np.eye(3) + w * (D @ Hinv) @ D.transpose(0, 2, 1)
            det = _det3(M)  # (M is I + positive semi-definite: det >= 1; a candidate whose Jacobian is not finite is none)
            with np.errstate(invalid="ignore", divide="ignore"):
                gain = np.where(np.isfinite(det) & (det > 0.0), np.log(np.where(det > 0.0, det, 1.0)), -np.inf)
            gain[~alive[g]] = -np.inf
            k = int(np.argmax(gain))
            if gain[k] > best[0]:
                best = (float(gain[k]), g, k)
        _, g, k = best
        if g < 0:
            break
        alive[g][k] = False
        m = counts[g]
        d = Js[g][k] - means[g]
        if m:
            H = H + (m / (m + 1.0)) * d.T @ d / sigma**2
            means[g] = means[g] + d / (m + 1.0)
        else:
            means[g] = Js[g][k].copy()
        counts[g] += 1
        chosen[g].append(k)
    return chosen


def information_of(Js: list[np.ndarray], picks: list[list[int]], sigma: float,
                   points: np.ndarray | None = None) -> np.ndarray:
    """Data information F of the picked rows (see :func:`data_information`), plus the known
    distances of :func:`distance_pairs` when the ``points`` (G, 3) are given."""
    J = np.concatenate([Js[g][idx] for g, idx in enumerate(picks)])
    group = np.concatenate([np.full(len(idx), g) for g, idx in enumerate(picks)])
    F = data_information(J, group, len(picks), sigma)
    if points is not None:
        F = F + distance_information(points, [Js[g][idx].mean(axis=0) for g, idx in enumerate(picks)],
                                     [len(idx) for idx in picks], sigma, distance_pairs(len(picks)))
    return F


RANDOM_DRAWS = 9
"""Random sessions drawn from the same pools to compare the plan with (median)."""


def plan_session(robot: Robot, req: PlanRequest, rng: np.random.Generator,
                 collisions: CollisionChecker | None = None, progress: Callable[..., None] | None = None) -> Plan:
    """Plan a pivot session (see the module docstring). ``progress`` (optional) is called with a
    line of text at each stage (candidate points found, subsets compared), and how far the stage
    is (found, wanted) where it counts.

    Raises:
        UrdfcalError: a given point is not reachable tool-down, or too few points are.
    """
    if not (0.0 < req.max_tilt <= np.pi / 2):
        raise UrdfcalError(f"max tilt {np.rad2deg(req.max_tilt):g} deg: give an angle in (0, 90] deg")
    if req.orientations < MIN_ORIENTATIONS:
        raise UrdfcalError(f"{req.orientations} orientations per point: a pivot point needs at least "
                           f"{MIN_ORIENTATIONS} (8 or more recommended)")
    tcp = np.asarray(req.tcp, dtype=float)
    chain = dh.chain_from_robot(robot)
    design = Design.of(robot, chain, req.prior, has_distance=req.known_distance)
    infeasible: list[str] = []
    if req.points is not None:
        points, pools = [], []
        for i, X in enumerate(np.atleast_2d(req.points)):
            where = f"--point {' '.join(f'{v:g}' for v in X)}"
            seeds = seeds_at(robot, X, tcp, rng)
            if not seeds:
                raise UrdfcalError(f"{where}: not reachable with the tool pointing down (tool z along -z of "
                                   f"{robot.base_frame}) inside the joint limits: give a point within reach")
            pool, tried = candidate_pool(robot, X, tcp, seeds, rng, req.max_tilt, req.pool, collisions)
            if len(pool) < MIN_ORIENTATIONS:
                raise UrdfcalError(f"{where}: only {len(pool)} of {tried} orientations within "
                                   f"{np.rad2deg(req.max_tilt):.0f} deg of -z are reachable there: move the point "
                                   "or allow a larger --max-tilt-deg")
            if len(pool) < req.pool:
                infeasible.append(f"p{i}: {tried - len(pool)} of {tried} tried orientations infeasible "
                                  "(IK, limits or collision)")
            points.append(X)
            pools.append(pool)
    else:
        points, pools, skipped = _candidate_points(robot, req, rng, collisions, progress)
        if skipped:
            infeasible.append(f"{skipped} candidate point(s) skipped: not reachable tool-down within the limits, or "
                              f"fewer than {2 * req.orientations} feasible orientations there")
    Jfull, thetas = [], []
    for X, pool in zip(points, pools):
        kin = ChainKinematics(robot, chain, pool)
        _, J = kin.tips(chain.params, tcp)
        Jfull.append(J)
        thetas.append(theta_jacobian(J, chain))
    sigma = req.noise.tip_sigma(np.concatenate(thetas))
    Js_all = [design.scaled(J) for J in Jfull]
    ws = Workspace.of(robot, design, tcp)
    subsets = [tuple(range(len(points)))] if req.points is not None else _subsets(len(points), req.n_points, rng)
    best = None
    if progress is not None:
        progress(f"choosing {req.orientations} orientations per point: comparing {len(subsets)} point subset(s)")
    for subset in subsets:
        Js = [Js_all[i] for i in subset]
        pts = np.array([points[i] for i in subset]) if req.known_distance and len(subset) > 1 else None
        start = None if pts is None else distance_information(pts, [J.mean(axis=0) for J in Js],
                                                               [req.orientations] * len(Js), sigma,
                                                               distance_pairs(len(Js)))
        picks = greedy_d_optimal(Js, req.orientations, sigma, design.prior, start)
        F = information_of(Js, picks, sigma, pts)
        predicted = ws.rms(np.linalg.inv(F + design.prior))
        if best is None or predicted < best[0]:
            best = (predicted, subset, picks, F, pts)
    assert best is not None  # subsets is never empty
    predicted, subset, picks, F, pts = best
    points, pools, Js = [points[i] for i in subset], [pools[i] for i in subset], [Js_all[i] for i in subset]
    for g, idx in enumerate(picks):
        if len(idx) < req.orientations:
            infeasible.append(f"p{g}: only {len(idx)} of {req.orientations} orientations feasible")
    randoms = []
    for _ in range(RANDOM_DRAWS):
        rp = [list(rng.choice(len(J), size=min(req.orientations, len(J)), replace=False)) for J in Js]
        randoms.append(ws.rms(np.linalg.inv(information_of(Js, rp, sigma, pts) + design.prior)))
    angles = np.concatenate([pools[g][idx] for g, idx in enumerate(picks)])
    labels = [f"p{g}" for g, idx in enumerate(picks) for _ in idx]
    weak = [w for w, _ in weak_directions(F, design, observable_basis(robot, design))]
    return Plan(angles, labels, np.array(points), sigma, predicted, float(np.median(randoms)), ws.nominal_rms(design),
                weak, infeasible, [len(p) for p in pools], None if collisions is None else collisions.n_pairs)
