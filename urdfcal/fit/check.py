"""Checking a calibration on a short session: does it still hold, and where is the tool's tip?

A check session touches one fixed point (or a few) in ~8 orientations after a calibration. Under
the calibrated chain, sample j's tool pose (R_j, t_j) [base frame] and the tip p [tool frame]
put the tip at R_j p + t_j, which should be the point X_g. The tip and the points are fitted
linearly (the pivot fit of :mod:`urdfcal.fit.pivot`, on the calibrated chain): a new tool is
not drift, so p is always re-estimated. A point whose calibrated position is known (a fixture
that has not moved) enters as three more observations X_g = X̂_g with their own standard
deviation, which lets the check see a change of the base or of joint 1 too.

The test. With per-axis tip noise σ (the calibration's own noise level σ̂, estimated on ν
degrees of freedom), plus the calibrated model's own error at a new point (``model``, per
axis), the whitened residual sum of squares S of a correct calibration is σ²χ²_d with
d = 3N − 3 − 3·(points not known) degrees of freedom; since σ̂² is itself χ²_ν/ν-distributed,
T = S / (d σ̂²) is F(d, ν). A zero change of one joint concentrates in one direction, which a
second test sees sooner: the drop of S when that joint's change is fitted (below) is F(1, ν)
for an unchanged joint. The check says HOLDS when T is at most its F(d, ν) quantile at
1 − α/2 and every seen joint's drop at most its F(1, ν) quantile at 1 − α/(2m) (m joints seen;
α = ``false_alarm``: by Bonferroni a correct calibration is DRIFTED at most α), DRIFTED
otherwise; the rate at which correct calibrations are called DRIFTED is measured by
``scripts/check_rates.py``.

What changed. A zero change δ_k of chain joint k (the joint is at reading + δ_k) moves the tip
by c_jk δ_k with c_jk = ∂x_j/∂q_k = w_k × (x_j − o_k) (axis w_k through o_k, base frame; w_k
for a prismatic joint). Each joint in turn is added to the linear fit as one more unknown:
δ̂_k with its σ, and the statistic left after it. A joint whose change leaves a statistic within
its limit, and whose own drop of S is significant at α, explains the drift; when one alone does, the check names it; when several do, it says
the check cannot tell them apart; when none does, that no single zero change explains it.
Some changes no check of this kind can see: the part of c_k that a shifted point or a new tip
absorbs (joint 1 about a new point; the last joint, whose zero turns the tool about its axis,
exactly like a new tool) — their detectable change is infinite.

Sensitivity. With c_k's part outside the fit's span (whitened) of squared norm h_k, a change δ
gives the noncentrality λ = δ² h_k in both tests; the smallest change detected with
probability ``DETECT_POWER`` is √(λ*/h_k), λ* the smaller of the two tests' (noncentral F,
Patnaik's approximation): either test calling it is enough.

Arrays in, values out; lengths in m, angles in rad; the tip in the tool frame of the
calibrated model, points and tips in its base frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.dh import DHChain
from ..model.robot import Robot, joint_axes_local
from .checks import posterior_covariance as posterior_covariance  # the report's (in checks: calibrate needs no check module)
from .crossval import f_isf, f_sf

FALSE_ALARM = 0.01
"""Default probability that a correct calibration is called DRIFTED (the limit is set for it)."""

DETECT_POWER = 0.95
"""The smallest detectable change is the one called DRIFTED with this probability."""

STATED_DOF = 1e4
"""Degrees of freedom of a stated (not estimated) noise level: F(d, 10⁴) is χ²_d / d to 0.1 %."""

INVISIBLE = 1e-6
"""A joint's zero change whose tip motion keeps less than this share (norm) outside the span of
the tip and the free points cannot be seen by the check at all."""


@dataclass(frozen=True)
class CheckNoise:
    """What a correct calibration's check tips scatter by, per axis [m].

    Attributes:
        sigma: the touch noise level (the calibration's σ̂, or a stated one).
        dof: degrees of freedom of ``sigma`` (:data:`STATED_DOF` for a stated one).
        model: the calibrated model's own error per axis at the check's samples, added in
            quadrature (from the calibration's predicted accuracy).
        source: where the figures come from, in words.
    """

    sigma: float
    dof: float
    model: float = 0.0
    source: str = ""

    @property
    def std(self) -> float:
        """Per-axis standard deviation of one check tip about its point [m]."""
        return float(math.hypot(self.sigma, self.model))


@dataclass(frozen=True)
class KnownPoint:
    """A point of the check whose position is known: ``group`` (its index in the check's
    points), ``position`` (3,) [m, base frame of the calibrated model] and its per-axis ``std`` [m]."""

    group: int
    position: np.ndarray
    std: float


@dataclass(frozen=True)
class JointChange:
    """One joint's zero change fitted from the check alone.

    Attributes:
        joint: index in the chain.
        estimate: δ̂ [rad, m for a prismatic joint]: the joint is at its reading + δ̂ under the
            calibration (nan when the check cannot see it).
        std: its standard deviation (inf when the check cannot see it), scaled by the root of
            ``statistic`` when that is above 1.
        statistic: T left after fitting it (nan when invisible); ``limit`` its limit.
        detectable: smallest change the check detects with :data:`DETECT_POWER` (inf: never).
        reduction: how much fitting it lowers S (whitened: F(1, ν) for an unchanged joint, nan when
            invisible); ``reduction_limit`` its F(1, ν) quantile at 1 − false_alarm: a joint is
            named only if its change is itself that significant.
    """

    joint: int
    estimate: float
    std: float
    statistic: float
    limit: float
    detectable: float
    reduction: float = math.nan
    reduction_limit: float = math.inf

    @property
    def visible(self) -> bool:
        return bool(np.isfinite(self.detectable))

    @property
    def explains(self) -> bool:
        """A change of this joint's zero alone accounts for the scatter, and is significant."""
        return self.visible and self.statistic <= self.limit and self.reduction > self.reduction_limit


@dataclass(frozen=True)
class PointMove:
    """The known points set free: the statistic that leaves and the points' fitted shift [m]."""

    statistic: float
    limit: float
    shift: np.ndarray

    @property
    def explains(self) -> bool:
        return self.statistic <= self.limit


@dataclass(frozen=True)
class CheckResult:
    """The check of one session against a calibrated model.

    Attributes:
        tcp: (3,) tip re-estimated [m, tool frame of the calibrated model]; ``tcp_cov`` (3, 3) [m²].
        points: (G, 3) fitted points [m, base frame].
        residuals: (N, 3) tips minus their points [m] under the fitted tip.
        statistic: T = S / (d σ²), S the whitened residual sum of squares; ``dof`` d.
        limit: T's limit (F(d, ν) at 1 − ``false_alarm``/2).
        joint_statistic: the largest drop of S one joint's zero makes (F(1, ν) each);
            ``joint_limit`` its limit, F(1, ν) at 1 − ``false_alarm``/(2m) for the m joints seen
            (Bonferroni: with T's half, a correct calibration is DRIFTED at most ``false_alarm``).
        noise: the noise the test assumes.
        changes: one :class:`JointChange` per chain joint, in chain order.
        point_move: with known points, the fit with them set free (None without).
    """

    tcp: np.ndarray
    tcp_cov: np.ndarray
    points: np.ndarray
    residuals: np.ndarray
    statistic: float
    dof: int
    limit: float
    false_alarm: float
    noise: CheckNoise
    changes: list[JointChange] = field(default_factory=list)
    point_move: PointMove | None = None
    joint_statistic: float = 0.0
    joint_limit: float = math.inf

    @property
    def holds(self) -> bool:
        return self.statistic <= self.limit and self.joint_statistic <= self.joint_limit

    @property
    def verdict(self) -> str:
        return "HOLDS" if self.holds else "DRIFTED"

    @property
    def tcp_std(self) -> np.ndarray:
        """(3,) per-axis standard deviation of ``tcp`` [m]."""
        return np.sqrt(np.maximum(np.diag(self.tcp_cov), 0.0))

    @property
    def explained_by(self) -> list[int]:
        """Chain indices of the joints whose zero change alone explains a drift (empty if it holds)."""
        return [] if self.holds else [c.joint for c in self.changes if c.explains]


def chain_screws(robot: Robot, angles: np.ndarray, model=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tool poses and joint axes of ``robot``'s chain (under Pinocchio ``model``, default the
    robot's) at chain angles (N, n): T_base_tool (N, 4, 4), each joint's axis direction
    (N, n, 3) and a point on it (N, n, 3), all in the base frame [m]."""
    import pinocchio as pin

    model = robot.model if model is None else model
    data = model.createData()
    local = joint_axes_local(robot)
    bid, fid = robot.base_frame_id, robot.tool_frame_id
    angles = np.atleast_2d(angles)
    n = robot.n_joints
    T = np.empty((len(angles), 4, 4))
    axes = np.empty((len(angles), n, 3))
    origins = np.empty((len(angles), n, 3))
    for i, q in enumerate(robot.configurations(angles)):
        pin.framesForwardKinematics(model, data, q)
        base_inv = data.oMf[bid].inverse()
        T[i] = (base_inv * data.oMf[fid]).homogeneous
        for k, jid in enumerate(robot.joint_ids):
            M = base_inv * data.oMi[jid]
            axes[i, k] = M.rotation @ local[k]
            origins[i, k] = M.translation
    return T, axes, origins


def zero_columns(T: np.ndarray, tcp: np.ndarray, axes: np.ndarray, origins: np.ndarray,
                 prismatic: np.ndarray) -> np.ndarray:
    """∂x_j/∂q_k (N, 3, n) [m per rad, or per m]: the tip x_j = R_j tcp + t_j moved by each
    joint's zero, from the axes and axis points of :func:`chain_screws`."""
    tips = T[:, :3, :3] @ tcp + T[:, :3, 3]
    rotary = np.cross(axes, tips[:, None, :] - origins)
    cols = np.where(np.asarray(prismatic, dtype=bool)[None, :, None], axes, rotary)
    return np.transpose(cols, (0, 2, 1))


def _design(T: np.ndarray, group: np.ndarray, n_groups: int, std: float, known: list[KnownPoint],
            model_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened linear system (rows: 3N tips, then 3 per known point; unknowns p, X_0..X_G-1),
    and the whitening of the tip rows (3N, 3N): the tips' covariance is std²·I plus ``model_cov``."""
    N = len(T)
    A = np.zeros((3 * N + 3 * len(known), 3 + 3 * n_groups))
    b = np.zeros(len(A))
    for j in range(N):
        rows = slice(3 * j, 3 * j + 3)
        A[rows, :3] = T[j, :3, :3]
        g = 3 + 3 * int(group[j])
        A[rows, g:g + 3] = -np.eye(3)
        b[rows] = -T[j, :3, 3]
    cov = std**2 * np.eye(3 * N) + (0.0 if model_cov is None else model_cov)
    W = np.linalg.inv(np.linalg.cholesky(0.5 * (cov + cov.T)))
    A[: 3 * N], b[: 3 * N] = W @ A[: 3 * N], W @ b[: 3 * N]
    for i, kp in enumerate(known):
        rows = slice(3 * N + 3 * i, 3 * N + 3 * i + 3)
        g = 3 + 3 * kp.group
        A[rows, g:g + 3] = np.eye(3) / kp.std
        b[rows] = np.asarray(kp.position, dtype=float) / kp.std
    return A, b, W


def _solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = A @ theta - b
    return theta, r, float(r @ r)


@functools.lru_cache(maxsize=256)
def detection_noncentrality(dof: int, noise_dof: float, limit: float, power: float = DETECT_POWER) -> float:
    """λ with P(T > ``limit``) = ``power`` when S/σ² is noncentral χ²(dof, λ) over σ̂²/σ² ~ χ²_ν/ν
    (Patnaik: χ²(d, λ) ≈ c·χ²_h, c = (d + 2λ)/(d + λ), h = (d + λ)²/(d + 2λ)); for one degree of
    freedom √T is a noncentral t, whose normal approximation (t(1 − 1/4ν) − √λ)/√(1 + t²/2ν) is
    closer (Patnaik's put 94.0 % where 95 % was asked, on ν = 50)."""
    if dof == 1:
        t = math.sqrt(limit)
        z = _normal_quantile(power)
        return (t * (1.0 - 1.0 / (4.0 * noise_dof)) + z * math.sqrt(1.0 + t * t / (2.0 * noise_dof))) ** 2

    def power_of(lam: float) -> float:
        c = (dof + 2 * lam) / (dof + lam)
        h = (dof + lam) ** 2 / (dof + 2 * lam)
        return f_sf(limit * dof / (c * h), h, noise_dof)

    lo, hi = 0.0, 10.0 * dof + 100.0
    while power_of(hi) < power:
        lo, hi = hi, 2.0 * hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if power_of(mid) < power else (lo, mid)
    return 0.5 * (lo + hi)


def _normal_quantile(p: float) -> float:
    """z with P(Z < z) = p (bisection of erfc)."""
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 0.5 * math.erfc(-mid / math.sqrt(2.0)) < p else (lo, mid)
    return 0.5 * (lo + hi)


@functools.lru_cache(maxsize=256)
def limit_for(dof: int, noise_dof: float, false_alarm: float = FALSE_ALARM) -> float:
    """T's limit: the F(dof, ν) quantile at 1 − ``false_alarm``."""
    return float(f_isf(false_alarm, dof, noise_dof))


def sensitivity(T: np.ndarray, group: np.ndarray, n_groups: int, columns: np.ndarray, noise: CheckNoise,
                known: Sequence[KnownPoint] = (), false_alarm: float = FALSE_ALARM,
                model_cov: np.ndarray | None = None) -> np.ndarray:
    """Smallest zero change per joint (n,) [rad or m] a check with these poses detects with
    :data:`DETECT_POWER` (inf where it cannot see it); ``columns`` (N, 3, n) from
    :func:`zero_columns`. Needs no tips: this is what a planner ranks candidate poses by."""
    A, _, W = _design(T, group, n_groups, noise.std, list(known), model_cov)
    dof = len(A) - A.shape[1]
    h, share = _outside_span(A, columns, W)
    visible = share > INVISIBLE
    lam = _detection(dof, noise.dof, false_alarm, int(np.sum(visible)))
    return np.where(visible, np.sqrt(lam / np.maximum(h, 1e-300)), np.inf)


def _split(false_alarm: float, seen: int) -> tuple[float, float]:
    """The false-alarm rate of T's test and of each of the ``seen`` joints' tests (Bonferroni)."""
    return (false_alarm / 2.0, false_alarm / (2.0 * seen)) if seen else (false_alarm, 0.0)


def _detection(dof: int, noise_dof: float, false_alarm: float, seen: int) -> float:
    """The noncentrality a single joint's change needs to be DRIFTED with :data:`DETECT_POWER`:
    the smaller of T's test and that joint's own (either one calls it)."""
    a_all, a_joint = _split(false_alarm, seen)
    lam = detection_noncentrality(dof, noise_dof, limit_for(dof, noise_dof, a_all))
    if seen:
        lam = min(lam, detection_noncentrality(1, noise_dof, limit_for(1, noise_dof, a_joint)))
    return lam


def _whitened_columns(A: np.ndarray, columns: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(rows of A, n) the joint columns (N, 3, n) whitened like the tip rows, zero on the point rows."""
    N = columns.shape[0]
    C = np.zeros((len(A), columns.shape[2]))
    C[: 3 * N] = W @ columns.reshape(3 * N, -1)
    return C


def _outside_span(A: np.ndarray, columns: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: squared norm of the whitened column outside A's span, and its share of the column's norm."""
    C = _whitened_columns(A, columns, W)
    Q, s, _ = np.linalg.svd(A, full_matrices=False)
    Q = Q[:, s > s[0] * 1e-12]
    perp = C - Q @ (Q.T @ C)
    h = np.sum(perp**2, axis=0)
    total = np.sum(C**2, axis=0)
    share = np.sqrt(h / np.maximum(total, 1e-300))
    # a joint that does not move the tip at all (its axis through the tip) is not seen either
    return h, np.where(total > 1e-18 * max(float(total.max()), 1e-300), share, 0.0)


@dataclass(frozen=True)
class Screws:
    """The chain's joint axes at the check's samples (:func:`chain_screws`): ``axes`` and
    ``origins`` (N, n, 3) [base frame, m], ``prismatic`` (n,) bool."""

    axes: np.ndarray
    origins: np.ndarray
    prismatic: np.ndarray

    def columns(self, T: np.ndarray, tcp: np.ndarray) -> np.ndarray:
        """(N, 3, n) tip motion per joint zero for tip ``tcp`` (:func:`zero_columns`)."""
        return zero_columns(T, tcp, self.axes, self.origins, self.prismatic)

    def columns_at(self, points: np.ndarray) -> np.ndarray:
        """(N, 3, n) the same with each sample's tip exactly on its fitted point ``points`` (N, 3)."""
        rotary = np.cross(self.axes, points[:, None, :] - self.origins)
        cols = np.where(np.asarray(self.prismatic, dtype=bool)[None, :, None], self.axes, rotary)
        return np.transpose(cols, (0, 2, 1))


def check_session(T: np.ndarray, group: np.ndarray, n_groups: int, screws: Screws, noise: CheckNoise,
                  known: Sequence[KnownPoint] = (), false_alarm: float = FALSE_ALARM,
                  model_cov=None) -> CheckResult:
    """Check a session against the calibrated chain.

    Args:
        T: (N, 4, 4) T_base_tool of the calibrated chain at the check's readings.
        group: (N,) point index of each sample; ``n_groups`` the number of points.
        screws: the chain's joint axes at the samples (the zero changes' tip motion is taken at
            the re-estimated tip).
        noise: the noise a correct calibration's check has.
        known: points whose calibrated position is known.
        false_alarm: the rate of DRIFTED for a correct calibration the limit is set for.
        model_cov: the calibrated model's own tip error at the samples: a (3N, 3N) covariance
            [m²], or a function of the re-estimated tip (3,) [tool frame] giving it (the
            calibration's posterior propagated, :func:`tip_covariance`); None: noise only.
    """
    known = list(known)
    group = np.asarray(group, dtype=int)
    std = noise.std
    A, b, W = _design(T, group, n_groups, std, known)
    dof = len(A) - A.shape[1]
    if dof < 1:
        raise ValueError(f"{len(T)} samples on {n_groups} point(s) leave no degree of freedom to test")
    theta, r, S = _solve(A, b)
    if model_cov is not None:  # at the tip just found: its lever sets how the model's errors move it
        M = model_cov(theta[:3]) if callable(model_cov) else np.asarray(model_cov)
        # a known point was placed by the same model near there: its error is of the model's size too
        # (its correlation with the check's, which would shrink the difference, is not counted)
        var = np.diag(M).reshape(-1, 3).mean(axis=1)
        known = [replace(kp, std=float(math.sqrt(kp.std**2 + var[group == kp.group].mean()))) for kp in known]
        A, b, W = _design(T, group, n_groups, std, known, M)
        theta, r, S = _solve(A, b)
    cov = np.linalg.pinv(A.T @ A)
    N = len(T)
    residuals = (np.linalg.solve(W, r[: 3 * N])).reshape(N, 3)
    columns = screws.columns(T, theta[:3])
    h, share = _outside_span(A, columns, W)
    # what no check of this kind sees is exact only for noise-free tips: joint 1 moves a tip on
    # its point by a constant (so at the points), the last joint turns the tip with the tool (so
    # at the tips); either form being in the fit's span makes the joint invisible
    share = np.minimum(share, _outside_span(A, screws.columns_at(theta[3:].reshape(n_groups, 3)[group]), W)[1])
    C = _whitened_columns(A, columns, W)
    seen = int(np.sum(share > INVISIBLE))
    a_all, a_joint = _split(false_alarm, seen)
    limit = limit_for(dof, noise.dof, a_all)
    joint_limit = limit_for(1, noise.dof, a_joint) if seen else math.inf
    lam = _detection(dof, noise.dof, false_alarm, seen)
    changes = []
    limit_1 = limit_for(dof - 1, noise.dof, false_alarm) if dof > 1 else math.inf
    named = limit_for(1, noise.dof, false_alarm)
    for k in range(columns.shape[2]):
        detectable = math.sqrt(lam / h[k]) if share[k] > INVISIBLE else math.inf
        if not math.isfinite(detectable) or dof < 2:
            changes.append(JointChange(k, math.nan, math.inf, math.nan, limit_1, detectable))
            continue
        Ak = np.hstack([A, C[:, k:k + 1]])
        theta_k, _, S_k = _solve(Ak, b)
        # σ scaled by the scatter left (when above the noise): a 0.5° change is already curved at
        # the tips by ~0.02 mm, and the model's own error is not all in the noise model
        var = np.linalg.pinv(Ak.T @ Ak)[-1, -1] * max(1.0, S_k / (dof - 1))
        changes.append(JointChange(k, float(theta_k[-1]), float(math.sqrt(max(var, 0.0))),
                                   S_k / (dof - 1), limit_1, detectable, S - S_k, named))
    point_move = None
    if known:
        A_free, b_free = A[: 3 * N], b[: 3 * N]
        free_dof = len(A_free) - A_free.shape[1]
        if free_dof >= 1:
            theta_f, _, S_f = _solve(A_free, b_free)
            shift = np.array([theta_f[3 + 3 * kp.group: 6 + 3 * kp.group] - kp.position for kp in known])
            point_move = PointMove(S_f / free_dof, limit_for(free_dof, noise.dof, false_alarm), shift)
    return CheckResult(tcp=theta[:3], tcp_cov=cov[:3, :3], points=theta[3:].reshape(n_groups, 3), residuals=residuals,
                       statistic=S / dof, dof=dof, limit=limit, false_alarm=false_alarm, noise=noise,
                       changes=changes, point_move=point_move,
                       joint_statistic=max((c.reduction for c in changes if c.visible), default=0.0),
                       joint_limit=joint_limit)


def frame_tip(robot: Robot, frame: str) -> np.ndarray:
    """Position (3,) [m] of ``frame`` (the calibrated URDF's TCP link) in ``robot``'s tool frame;
    ValueError if it is not fixed to the tool frame (it moves between two configurations)."""
    angles = robot.spread_angles(2)
    T_tool = robot.frame_poses(angles)
    T_frame = robot.frame_poses(angles, frame=frame)
    rel = np.linalg.inv(T_tool) @ T_frame
    if np.max(np.abs(rel[0] - rel[1])) > 1e-9:
        raise ValueError(f"frame '{frame}' is not fixed to the tool frame '{robot.tool_frame}'")
    return rel[0, :3, 3]


def tip_covariance(T_dh: np.ndarray, jacobian_at, cov: np.ndarray, T_tool: np.ndarray):
    """A function of a tip p (3,) [m, tool frame of ``T_tool``] giving the calibrated model's tip
    error covariance (3N, 3N) [m²] at the samples: J Σ Jᵀ with ``jacobian_at(p_dh)`` (N, 3, P)
    the tips' Jacobian in the calibration's own parametrisation at the same tip given in its own
    tool frame (``T_dh`` (N, 4, 4); ``T_tool`` the same samples' tool poses of the URDF)."""

    def covariance(p: np.ndarray) -> np.ndarray:
        x = T_tool[:, :3, :3] @ p + T_tool[:, :3, 3]
        p_dh = np.mean(np.einsum("nji,nj->ni", T_dh[:, :3, :3], x - T_dh[:, :3, 3]), axis=0)
        J = jacobian_at(p_dh).reshape(-1, len(cov))
        return J @ cov @ J.T

    return covariance


@dataclass(frozen=True)
class ReportModel:
    """The calibrated chain in the calibration's own parametrisation, from its JSON report:
    the nominal robot's DH ``chain`` with ``params`` (n, 5) and ``tcp`` (3,) [m, its tool frame],
    the identified flat φ ``columns`` and their posterior ``cov`` (P, P) [m, rad]."""

    chain: DHChain
    params: np.ndarray
    tcp: np.ndarray
    columns: np.ndarray
    cov: np.ndarray


def report_model(robot: Robot, report: dict) -> ReportModel:
    """The calibrated model a calibrate report describes (``parameters``, ``tcp``, ``identified``,
    ``covariance``), on ``robot``'s nominal DH chain.

    Raises:
        ValueError: a key is missing or names no parameter of this robot's chain (the message says which).
    """
    from ..model.dh import chain_from_robot
    from .identify import parameter_names

    chain = chain_from_robot(robot)
    names = parameter_names(chain)
    index = {name: i for i, name in enumerate(names)}
    phi = np.concatenate([chain.params.ravel(), np.zeros(3)])
    for entry in report["parameters"]:
        if entry["name"] not in index:
            raise ValueError(f"parameter '{entry['name']}' is no parameter of {robot.name}'s chain")
        phi[index[entry["name"]]] = float(entry["estimate"])
    missing = [name for name in report["identified"] if name not in index]
    if missing:
        raise ValueError(f"identified parameter '{missing[0]}' is no parameter of {robot.name}'s chain")
    columns = np.array([index[name] for name in report["identified"]], dtype=int)
    cov = np.array(report["covariance"], dtype=float)
    if cov.shape != (len(columns), len(columns)) or not np.all(np.isfinite(cov)):
        raise ValueError(f"'covariance' is not a {len(columns)} x {len(columns)} matrix of numbers (one row and "
                         "column per 'identified' parameter)")
    tcp = np.array(report["tcp"], dtype=float)
    if tcp.shape != (3,) or not np.all(np.isfinite(tcp)):
        raise ValueError("'tcp' is not three numbers [m]")
    return ReportModel(chain, phi[:-3].reshape(chain.n, 5), tcp, columns, cov)


def report_tip_covariance(robot: Robot, model: ReportModel, angles: np.ndarray, T_tool: np.ndarray,
                          tolerance: float = 1e-6):
    """:func:`tip_covariance` of a report's model at chain ``angles`` (N, n), whose tool poses
    under the calibrated URDF are ``T_tool`` (N, 4, 4).

    Raises:
        ValueError: the report's chain is not the URDF's (its tool frame is not fixed to the
            URDF's to ``tolerance`` [m, and rad]): the report is of another calibration.
    """
    from .cost import ChainKinematics

    kin = ChainKinematics(robot, model.chain, angles)
    origin = kin.tips(model.params, np.zeros(3), jacobian=False)[0]
    T_dh = np.tile(np.eye(4), (len(origin), 1, 1))
    T_dh[:, :3, 3] = origin
    for i in range(3):
        T_dh[:, :3, i] = kin.tips(model.params, np.eye(3)[i], jacobian=False)[0] - origin
    rel = np.linalg.inv(T_tool) @ T_dh
    if np.max(np.abs(rel - rel[0])) > tolerance:
        worst = float(np.max(np.linalg.norm(rel[:, :3, 3] - rel[0, :3, 3], axis=1)))
        raise ValueError(f"its calibrated chain is not this URDF's (their tool frames differ by up to "
                         f"{worst * 1e3:.3f} mm between samples)")

    def jacobian_at(p_dh: np.ndarray) -> np.ndarray:
        return kin.tips(model.params, p_dh, columns=model.columns)[1]

    return tip_covariance(T_dh, jacobian_at, model.cov, T_tool)


def report_noise(report: dict, source: str = "the calibration report") -> CheckNoise:
    """The per-axis touch noise of a calibration from its report: the calibrated tips' scatter
    about their points over all fitted rows (``rms_scatter_after_mm``, 3-D RMS over
    ``samples``) on 3·samples − 3·points − identified degrees of freedom. Not the fit's own
    ``noise_sigma_mm``: after robust re-weighting that is the core's scale of heavy-tailed
    weights (0.07 mm for 0.1 mm Gaussian touches in one simulated Panda session), and a check's
    scatter is a plain sum of squares."""
    samples, points = int(report["samples"]), int(report["points"])
    dof = max(3 * samples - 3 * points - len(report["identified"]), 1)
    rms = float(report.get("rms_scatter_after_mm", report["noise_sigma_mm"] * math.sqrt(3.0))) * 1e-3
    sigma = math.sqrt(samples * rms**2 / dof)
    return CheckNoise(sigma, float(dof), 0.0, f"{source}: the calibrated tips' scatter, {dof} degrees of freedom")
