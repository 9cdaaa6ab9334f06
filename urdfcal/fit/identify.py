"""Which parameters a pivot session can identify; the rest are held at nominal.

Pivot data cannot see the base frame (only relative positions enter the residuals) nor,
without a known distance, the length scale. The rotation part of the base gauge is subtle
numerically: rotating the whole arm leaves every ‖r_j‖ unchanged but turns the residual vectors,
so at an inconsistent (nominal) model its Jacobian column is ω × r_j, small but not zero. Those
three directions of residual space are projected out before the rank test, which then sees the
structural nulls exactly. Scale without a known distance is fixed by holding the longest nominal
length (θ_1, d_1 and the last link, which are never identifiable, are not candidates).

Selection: QR with column pivoting (:func:`pivoted_qr`, the factorisation of
``scipy.linalg.qr(..., pivoting=True)``, which the calibration path does not import: see
:mod:`urdfcal.fit.lm`) on the Jacobian with columns scaled by the parameter tolerances; rank r where
|R_ii| > tol·|R_11|; the first r pivots are identified.
"""

from __future__ import annotations

import math

import numpy as np

from .._records import record
from ..model import dh

RANK_TOLERANCE = 1e-8

REASON_BASE = "base frame gauge: pivot data sees only relative positions"
REASON_TCP = "redundant with the tool tip (TCP)"
REASON_SCALE = "holds the length scale (no known distance)"
REASON_OTHER = "not identifiable from this session"
REASON_STRUCTURE = "not part of this link's parametrisation"


@record(frozen=True)
class Selection:
    """Identified columns of φ (indices into params.ravel() ++ tcp) and why the others are held."""

    identified: np.ndarray
    fixed: dict[int, str]
    scale: str


def pivoted_qr(A: np.ndarray, rank_tolerance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """R and column order ``piv`` of A[:, piv] = QR with column pivoting (Q is not formed).

    Businger–Golub: at step k the remaining column of largest norm is moved to position k and
    reduced by a Householder reflection. A is first reduced to its triangular factor by an
    unpivoted QR (LAPACK, through numpy); pivoting that small factor gives the same R and pivots
    as pivoting A, since Q preserves the column norms and inner products the pivots depend on.

    ``rank_tolerance``: stop at the first |R_kk| ≤ rank_tolerance·|R_00| (the pivots' |R_kk| do
    not increase, so the rank test of :func:`select` is decided there); the rows of R from k on
    are then zero and the remaining pivots in the order the swaps left them.
    """
    R = np.array(np.linalg.qr(A, mode="r"), dtype=float)
    m, P = R.shape
    piv = np.arange(P)
    first = 0.0
    for k in range(min(m, P)):
        S = R[k:, k:]
        j = k + int(np.argmax(np.sqrt(np.add.reduce(S * S, axis=0))))  # np.linalg.norm(S, axis=0)
        if j != k:
            column = R[:, k].copy()
            R[:, k] = R[:, j]
            R[:, j] = column
            piv[k], piv[j] = piv[j], piv[k]
        v = R[k:, k].copy()
        norm = math.sqrt(float(v.dot(v)))  # np.linalg.norm(R[k:, k]) (sqrt is correctly rounded in both)
        if norm == 0.0:
            break  # the remaining columns are all zero
        v[0] += math.copysign(norm, float(v[0]))
        S -= v[:, None] * ((2.0 / (v @ v)) * (v @ S))  # np.outer's products
        R[k + 1 :, k] = 0.0
        if k == 0:
            first = abs(R[0, 0])
        if rank_tolerance is not None and first > 0 and abs(R[k, k]) / first <= rank_tolerance:
            R[k:, k:] = 0.0
            break
    return np.triu(R), piv


def parameter_names(chain: dh.DHChain) -> list[str]:
    return chain.parameter_names() + ["tcp.x", "tcp.y", "tcp.z"]


def gauge_directions(r_points: np.ndarray, n_extra_rows: int) -> np.ndarray:
    """Orthonormal basis (M, ≤3) of the residual-space directions ω × r_j of a global rotation."""
    r = r_points.reshape(-1, 3)
    cols = []
    for axis in np.eye(3):  # axis × r with np.cross's products (signed zeros too: they steer the SVD)
        g = dh.cross(np.broadcast_to(axis, r.shape), r).reshape(-1)
        cols.append(np.concatenate([g, np.zeros(n_extra_rows)]))
    G = np.column_stack(cols)
    if np.linalg.norm(G) == 0:
        return np.zeros((G.shape[0], 0))
    U, s, _ = np.linalg.svd(G, full_matrices=False)
    return U[:, s > 1e-12 * s[0]]


def scale_length(chain: dh.DHChain) -> int:
    """Flat index of the longest nominal length that can carry the scale (not d_1, not link n)."""
    mask = chain.structural_mask()
    best, best_len = -1, -1.0
    for k in range(chain.n - 1):
        for f in (dh.D, dh.A):
            if not mask[k, f] or (k == 0 and f == dh.D):
                continue
            length = abs(chain.params[k, f])
            if length > best_len:
                best, best_len = 5 * k + f, length
    return best


def selection_weights(n_links: int, tolerances: np.ndarray) -> np.ndarray:
    """Column weights (5n + 3,) of the rank test: the tolerances, each at most the change a
    plausible calibration can make (:data:`checks.MAX_LENGTH_CHANGE` for d and a,
    :data:`checks.MAX_ANGLE_CHANGE` for the angles; the TCP columns as given).

    A tolerance beyond that bound says "unconstrained", as no prior does; taken literally (a
    1 km length tolerance against 0.1 deg twists) it would push the angle columns below the
    rank tolerance and report a rich session as unable to determine them.
    """
    from .checks import MAX_ANGLE_CHANGE, MAX_LENGTH_CHANGE

    per_link = np.array([MAX_ANGLE_CHANGE, MAX_LENGTH_CHANGE, MAX_LENGTH_CHANGE, MAX_ANGLE_CHANGE, MAX_ANGLE_CHANGE])
    bound = np.concatenate([np.tile(per_link, n_links), np.full(len(tolerances) - 5 * n_links, np.inf)])
    return np.minimum(np.asarray(tolerances, dtype=float), bound)


def select(
    chain: dh.DHChain,
    jacobian: np.ndarray,
    residuals: np.ndarray,
    n_points_rows: int,
    tolerances: np.ndarray,
    has_distance: bool,
    rank_tolerance: float = RANK_TOLERANCE,
) -> Selection:
    """Choose the identified parameters from the full residual Jacobian at the start point.

    Args:
        jacobian: (M, 5n + 3) residual Jacobian on every column of φ.
        residuals: (M,) residuals at the same point (their first ``n_points_rows`` are tip rows).
        tolerances: (5n + 3,) parameter scales used to weigh the columns (m or rad), each
            capped at a plausible calibration's change (:func:`selection_weights`).
        has_distance: a known distance fixes the scale.
    """
    n = chain.n
    structural = np.concatenate([chain.structural_mask().ravel(), np.ones(3, dtype=bool)])
    candidates = np.flatnonzero(structural)
    fixed: dict[int, str] = {int(i): REASON_STRUCTURE for i in np.flatnonzero(~structural)}
    if has_distance:
        scale = "known distance(s) between fixed points"
    else:
        held = scale_length(chain)
        fixed[held] = REASON_SCALE
        candidates = candidates[candidates != held]
        scale = f"held {parameter_names(chain)[held]} at its nominal {chain.params.ravel()[held]:.6g} m (no known distance)"

    Q = gauge_directions(residuals[:n_points_rows], len(residuals) - n_points_rows)
    Jc = jacobian[:, candidates] * selection_weights(n, tolerances)[candidates]
    Jc = Jc - Q @ (Q.T @ Jc)
    R, piv = pivoted_qr(Jc, rank_tolerance)
    diag = np.abs(np.diag(R))
    rel = diag / diag[0] if diag[0] > 0 else diag
    rank = int(np.sum(rel > rank_tolerance))
    identified = np.sort(candidates[piv[:rank]])
    for i in candidates[piv[rank:]]:
        k, f = divmod(int(i), 5)
        if i >= 5 * n:
            reason = REASON_OTHER
        elif k == 0 and f in (dh.THETA, dh.D):
            reason = REASON_BASE
        elif k == n - 1:
            reason = REASON_TCP
        else:
            reason = REASON_OTHER
        fixed[int(i)] = reason
    return Selection(identified, dict(sorted(fixed.items())), scale)


STRUCTURAL_SAMPLES = 48
"""Generic configurations (:meth:`Robot.spread_angles`) the structural count is taken on."""


def structural_count(robot, chain: dh.DHChain, tolerances: np.ndarray, has_distance: bool, kinematics=None) -> int:
    """How many parameters a rich session would identify: the selection on generic configurations.

    Six pseudo-points of eight configurations each (:meth:`Robot.spread_angles`); at such an inconsistent model the
    gauge projection of :func:`select` still sees the structural nulls exactly. ``kinematics``: a
    :class:`~urdfcal.fit.cost.ChainKinematics` of ``robot.spread_angles(STRUCTURAL_SAMPLES)`` if at
    hand (the workspace's first rows are those configurations: a low-discrepancy point depends on
    its index alone).
    """
    from ..session.data import Dataset, Distance
    from .cost import ChainKinematics, PivotProblem

    count = STRUCTURAL_SAMPLES
    labels = [f"g{i // 8}" for i in range(count)]
    if kinematics is None:
        kinematics = ChainKinematics(robot, chain, robot.spread_angles(count))
    ds = Dataset.from_arrays(kinematics._angle_values, labels, [Distance("g0", "g1", 1.0)] if has_distance else [])
    x, J = kinematics.tips(chain.params, np.array([0.01, 0.02, 0.1]))
    r, Jr = PivotProblem.from_dataset(ds).residuals(x, J)
    return len(select(chain, Jr, r, 3 * count, tolerances, has_distance).identified)
