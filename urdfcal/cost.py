"""Computed tool tips, the pivot residuals, and their analytic Jacobians.

Pinocchio is the kinematics engine: one ``forwardKinematics`` per sample per evaluation gives
the URDF joint frames; the DH frames are fixed offsets of those, and everything else (screw
columns, centring, assembly) is batched numpy over samples.

Columns of ∂x/∂φ for link k, with (o_{k−1}, z_{k−1}) frame k−1's origin and z axis, x'_k the x
axis right after the joint part, o_k the origin after Tx(a_k), y_k the y axis after Rx(α_k):

    ∂x/∂θ_k = z_{k−1} × (x − o_{k−1})   (joint k's Jacobian column at the tip)
    ∂x/∂d_k = z_{k−1}      ∂x/∂a_k = x'_k
    ∂x/∂α_k = x'_k × (x − o_k)          ∂x/∂β_k = y_k × (x − o_k)
    ∂x/∂p   = R_tool

Residuals (the solver's form): for sample j of point g, r_j = x_j − x̄_g (3 rows). Their sum of
squares is Σ_g J_g / m_g, where J_g = Σ_{j<l∈g} ‖x_j − x_l‖² is the seed's criterion for point g
(m_g samples); with equal m_g this is J/m. A known distance D between points a and b adds
(‖x̄_a − x̄_b‖ − D) / √(1/m_a + 1/m_b), which has the noise level of a tip residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.sparse as sp

from . import dh
from .data import Dataset
from .robot import Robot, with_joint_placements


class ChainKinematics:
    """Tool poses, tips and ∂tip/∂φ of a robot's chain at a fixed set of joint samples.

    φ is ``params.ravel()`` (n × 5: θ, d, a, α, β per link) followed by the tip p (3), so the
    full Jacobian has 5n + 3 columns.
    """

    def __init__(self, robot: Robot, chain: dh.DHChain, angles: np.ndarray):
        self.robot, self.chain = robot, chain
        self.q = robot.configurations(angles)
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.root = robot.model.frames[robot.base_frame_id].parentJoint
        self.K_inv = dh.inverse_transform(chain.T_dh_joint)

    @property
    def n_params(self) -> int:
        return 5 * self.chain.n + 3

    def joint_frames(self, params: np.ndarray) -> np.ndarray:
        """URDF joint frames of the chain in base coordinates, (N, n, 4, 4): one FK per sample."""
        placements, _ = dh.joint_placements(self.chain, params)
        for jid, M in zip(self.robot.joint_ids, placements):
            self.model.jointPlacements[jid] = pin.SE3(M[:3, :3], M[:3, 3])
        ids = self.robot.joint_ids
        N, n = len(self.q), len(ids)
        W = np.empty((N, n, 4, 4))
        oMi = self.data.oMi
        root_inv = None
        for i, q in enumerate(self.q):
            pin.forwardKinematics(self.model, self.data, q)
            for k, j in enumerate(ids):
                W[i, k] = oMi[j].homogeneous
            if self.root != 0 and root_inv is None:
                root_inv = oMi[self.root].inverse().homogeneous  # constant: above the chain
        T = self.chain.T_base_root if root_inv is None else self.chain.T_base_root @ root_inv
        return T @ W

    def tool_poses(self, params: np.ndarray) -> np.ndarray:
        """T_base_tool (N, 4, 4) at the samples."""
        A_last = self.joint_frames(params)[:, -1] @ self.K_inv[-1]
        L = dh.link_part(params[-1], self.chain.prismatic[-1])
        return A_last @ L @ self.chain.T_dhn_tool

    def tips(self, params: np.ndarray, tcp: np.ndarray, jacobian: bool = True):
        """Tips x (N, 3) in the base frame [m] and, if asked, ∂x/∂φ (N, 3, 5n + 3)."""
        chain = self.chain
        A = self.joint_frames(params) @ self.K_inv  # frame k−1 after joint k's part
        L = dh.link_part(params, chain.prismatic)
        T_tool = A[:, -1] @ L[-1] @ chain.T_dhn_tool
        R_tool = T_tool[:, :3, :3]
        x = R_tool @ tcp + T_tool[:, :3, 3]
        if not jacobian:
            return x, None
        z, xp, yp, o = A[..., :3, 2], A[..., :3, 0], A[..., :3, 1], A[..., :3, 3]
        d_rev = np.where(chain.prismatic, 0.0, params[:, dh.D])
        a, alpha = params[:, dh.A], params[:, dh.ALPHA]
        o_k = o + z * d_rev[:, None] + xp * a[:, None]
        y_k = np.cos(alpha)[:, None] * yp + np.sin(alpha)[:, None] * z
        lever = x[:, None, :] - o
        lever_k = x[:, None, :] - o_k
        cols = np.empty(x.shape[:1] + (chain.n, 5, 3))
        cols[:, :, dh.THETA] = np.cross(z, lever)
        cols[:, :, dh.D] = z
        cols[:, :, dh.A] = xp
        cols[:, :, dh.ALPHA] = np.cross(xp, lever_k)
        cols[:, :, dh.BETA] = np.cross(y_k, lever_k)
        J = np.concatenate([cols.reshape(len(x), 5 * chain.n, 3).transpose(0, 2, 1), R_tool], axis=2)
        return x, J


@dataclass
class PivotProblem:
    """Residual structure of a dataset: group averaging and known-distance pairs."""

    group: np.ndarray
    counts: np.ndarray
    mean_op: sp.csr_matrix  # (G, N): row g averages the samples of point g
    pairs: np.ndarray  # (D, 2) point indices
    lengths: np.ndarray  # (D,) known distances [m]
    pair_weights: np.ndarray  # (D,) 1/√(1/m_a + 1/m_b)

    @staticmethod
    def from_dataset(ds: Dataset) -> "PivotProblem":
        counts = ds.counts()
        N, G = ds.n_samples, ds.n_points
        mean_op = sp.csr_matrix((1.0 / counts[ds.group], (ds.group, np.arange(N))), shape=(G, N))
        index = {lab: i for i, lab in enumerate(ds.labels)}
        pairs = np.array([(index[d.a], index[d.b]) for d in ds.distances], dtype=int).reshape(-1, 2)
        lengths = np.array([d.metres for d in ds.distances], dtype=float)
        w = 1.0 / np.sqrt(1.0 / counts[pairs[:, 0]] + 1.0 / counts[pairs[:, 1]]) if len(pairs) else np.zeros(0)
        return PivotProblem(ds.group, counts, mean_op, pairs, lengths, w)

    @property
    def n_points(self) -> int:
        return len(self.counts)

    def means(self, x: np.ndarray) -> np.ndarray:
        """Per-point mean tips (G, 3)."""
        return self.mean_op @ x

    def residuals(self, x: np.ndarray, J: np.ndarray | None = None, columns: np.ndarray | None = None):
        """Stacked residuals (3N + D,) and, if J is given, their Jacobian on ``columns`` of J."""
        xbar = self.means(x)
        r_pts = (x - xbar[self.group]).reshape(-1)
        delta = xbar[self.pairs[:, 0]] - xbar[self.pairs[:, 1]]
        dist = np.linalg.norm(delta, axis=1)
        r_dist = self.pair_weights * (dist - self.lengths)
        r = np.concatenate([r_pts, r_dist])
        if J is None:
            return r, None
        Jc = J if columns is None else J[:, :, columns]
        N, _, P = Jc.shape
        Jbar = (self.mean_op @ Jc.reshape(N, 3 * P)).reshape(-1, 3, P)
        J_pts = (Jc - Jbar[self.group]).reshape(3 * N, P)
        if len(self.pairs):
            u = delta / dist[:, None]
            dJ = Jbar[self.pairs[:, 0]] - Jbar[self.pairs[:, 1]]
            J_dist = self.pair_weights[:, None] * np.einsum("di,dip->dp", u, dJ)
        else:
            J_dist = np.zeros((0, P))
        return r, np.vstack([J_pts, J_dist])

    def criterion(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The seed's J = Σ_g Σ_{j<l∈g} ‖x_j − x_l‖² [m²] and per-point RMS distance to the mean [m]."""
        xbar = self.means(x)
        sq = np.sum((x - xbar[self.group]) ** 2, axis=1)
        per_point = np.bincount(self.group, weights=sq, minlength=self.n_points)
        J = float(np.sum(self.counts * per_point))  # Σ_{j<l} ‖x_j − x_l‖² = m Σ_j ‖x_j − x̄‖²
        return J, np.sqrt(per_point / self.counts)
