"""Denavit–Hartenberg description of a URDF chain, and back.

Link k (joining joint axis k, DH frame k−1's z, to axis k+1, frame k's z) maps frame k−1 to
frame k by

    T_{k−1,k}(q_k) = Rz(θ_k + q_k) · Tz(d_k) · Tx(a_k) · Rx(α_k) · Ry(β_k)

with q_k entering d_k instead of θ_k for a prismatic joint. A *standard* link has β_k ≡ 0; a
*Hayati* link (consecutive axes parallel or nearly so) has d_k ≡ 0 and uses β_k, so that a small
non-parallelism is a small parameter. The whole chain is

    T_base_tool(q) = T_base_dh0 · Π_k T_{k−1,k}(q_k) · T_dhn_tool

Parameter arrays are (n, 5) with columns ``THETA, D, A, ALPHA, BETA`` (rad, m, m, rad, rad).

Frame conventions (those of manufacturers' tables): frame 0's origin is the foot of the base
origin on axis 1 and its x axis the base x axis projected; x_k lies on the common normal of axes
k and k+1, with the sign that keeps |θ_k| ≤ 90°; frame n's origin is the foot of the tool origin
on the last axis, its x axis the tool x axis projected.

The URDF body of joint k keeps a fixed placement ``T_dh_joint[k]`` relative to frame k−1 rotated
by the joint, i.e. ``T_base_jointk(q) = F_{k−1}(q) · J_k(q_k) · T_dh_joint[k]`` where J_k is the
joint part (Rz(θ_k + q_k), or Rz(θ_k)·Tz(d_k + q_k)). Its origin stays on the joint axis whatever
the parameters, so a URDF can always express the corrected chain.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._records import record
from .robot import Robot, joint_axes_local

THETA, D, A, ALPHA, BETA = range(5)
FIELDS = ("theta", "d", "a", "alpha", "beta")

PARALLEL_TOLERANCE = np.deg2rad(10.0)
"""Consecutive axes closer than this to parallel (or anti-parallel) get a Hayati link."""


# --- elementary homogeneous transforms, batched over a leading axis ---------------------------

def rot_x(angle):
    c, s = np.cos(angle), np.sin(angle)
    T = _eye_like(angle)
    T[..., 1, 1], T[..., 1, 2], T[..., 2, 1], T[..., 2, 2] = c, -s, s, c
    return T


def rot_y(angle):
    c, s = np.cos(angle), np.sin(angle)
    T = _eye_like(angle)
    T[..., 0, 0], T[..., 0, 2], T[..., 2, 0], T[..., 2, 2] = c, s, -s, c
    return T


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    T = _eye_like(angle)
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
    return T


def trans_x(dist):
    T = _eye_like(dist)
    T[..., 0, 3] = dist
    return T


def trans_z(dist):
    T = _eye_like(dist)
    T[..., 2, 3] = dist
    return T


_EYE4 = np.eye(4)
_EYE4.setflags(write=False)


def _eye_like(x):
    shape = np.shape(x)
    if not shape:  # one transform: the common case in the per-link loops
        return _EYE4.copy()
    out = np.empty(shape + (4, 4))
    out[...] = _EYE4  # (a stack: cheaper than np.eye + broadcast_to + copy, once per elementary transform)
    return out


def inverse_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R, t = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ t[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


# --- the chain --------------------------------------------------------------------------------

@record(frozen=True)
class DHChain:
    """Nominal DH description of a robot's chain plus the offsets that tie it to the URDF.

    Attributes:
        joint_names: URDF names of the chain joints, base to tool.
        prismatic: (n,) True where the joint slides.
        hayati: (n,) True where link k uses β_k instead of d_k.
        params: (n, 5) nominal θ, d, a, α, β.
        T_base_dh0: Base frame → DH frame 0.
        T_dhn_tool: DH frame n → tool frame.
        T_dh_joint: (n, 4, 4) URDF joint frame k relative to frame k−1 after the joint part J_k.
        T_base_root: Frame of the Pinocchio joint carrying the base frame, in base coordinates.
    """

    joint_names: tuple[str, ...]
    prismatic: np.ndarray
    hayati: np.ndarray
    params: np.ndarray
    T_base_dh0: np.ndarray
    T_dhn_tool: np.ndarray
    T_dh_joint: np.ndarray
    T_base_root: np.ndarray

    @property
    def n(self) -> int:
        return len(self.joint_names)

    def structural_mask(self) -> np.ndarray:
        """(n, 5) True for the parameters each link actually has (β on Hayati links, d elsewhere)."""
        mask = np.ones((self.n, 5), dtype=bool)
        mask[~self.hayati, BETA] = False
        mask[self.hayati & ~self.prismatic, D] = False
        return mask

    def parameter_names(self) -> list[str]:
        """``joint.field`` names of the (n, 5) array, flattened row-major."""
        return [f"{j}.{f}" for j in self.joint_names for f in FIELDS]


def joint_part(params: np.ndarray, prismatic: np.ndarray, q: np.ndarray | float = 0.0) -> np.ndarray:
    """J_k(q_k): Rz(θ+q) for revolute links, Rz(θ)·Tz(d+q) for prismatic ones. Shapes broadcast."""
    if isinstance(q, float) and q == 0.0 and not np.any(prismatic):  # the placements' case: Rz(θ + 0), no shift
        return rot_z(params[..., THETA] + 0.0)
    q = np.asarray(q, dtype=float)
    theta = params[..., THETA] + np.where(prismatic, 0.0, q)
    T = rot_z(theta)
    shift = np.where(prismatic, params[..., D] + q, 0.0)
    T[..., :3, 3] = T[..., :3, 2] * shift[..., None]
    return T


def link_part(params: np.ndarray, prismatic: np.ndarray) -> np.ndarray:
    """L_k: Tz(d)·Tx(a)·Rx(α)·Ry(β) (no Tz(d) for prismatic links, where J_k carries d).

    Written out (each entry is the one product the matrix product of the four would round):
    rotation Rx(α)·Ry(β), translation (a, 0, d)."""
    d = np.where(prismatic, 0.0, params[..., D])
    ca, sa = np.cos(params[..., ALPHA]), np.sin(params[..., ALPHA])
    cb, sb = np.cos(params[..., BETA]), np.sin(params[..., BETA])
    T = _eye_like(d)
    T[..., 0, 0], T[..., 0, 2], T[..., 0, 3] = cb, sb, params[..., A]
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2] = sa * sb, ca, -(sa * cb)
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = -(ca * sb), sa, ca * cb, d
    return T


def forward_kinematics(chain: DHChain, params: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """T_base_tool (N, 4, 4) of the DH model at chain angles (N, n)."""
    angles = np.atleast_2d(angles)
    L = link_part(params, chain.prismatic)
    T = np.broadcast_to(chain.T_base_dh0, (angles.shape[0], 4, 4)).copy()
    for k in range(chain.n):
        T = T @ joint_part(params[k], chain.prismatic[k], angles[:, k]) @ L[k]
    return T @ chain.T_dhn_tool


class PlacementConstants:
    """The parts of :func:`joint_placements` that do not depend on the parameters: the first
    placement's fixed left factor T_base_root⁻¹·T_base_dh0 (4, 4), ``K`` = ``T_dh_joint`` and its
    inverses ``Kinv`` (n, 4, 4) (a kinematics pass asks for the placements every time; these are
    built once per chain; a plain class: a frozen dataclass costs ~0.5 ms of the imports)."""

    __slots__ = ("first", "K", "Kinv")

    def __init__(self, first: np.ndarray, K: np.ndarray, Kinv: np.ndarray):
        self.first, self.K, self.Kinv = first, K, Kinv

    @staticmethod
    def of(chain: "DHChain") -> "PlacementConstants":
        return PlacementConstants(inverse_transform(chain.T_base_root) @ chain.T_base_dh0, chain.T_dh_joint,
                                  inverse_transform(chain.T_dh_joint))


def joint_placements(chain: DHChain, params: np.ndarray,
                     constants: PlacementConstants | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio joint placements of the chain (n, 4, 4) and the tool frame in joint n's frame.

    Placement k is joint k's frame relative to its parent joint's frame at zero joint value
    (Pinocchio's ``model.jointPlacements``); for k = 1 the parent is the base frame's joint.
    ``constants``: the chain's :class:`PlacementConstants` if already built.
    """
    c = PlacementConstants.of(chain) if constants is None else constants
    J, L = joint_part(params, chain.prismatic), link_part(params, chain.prismatic)
    K, Kinv = c.K, c.Kinv
    out = np.empty((chain.n, 4, 4))
    out[0] = c.first @ J[0] @ K[0]
    out[1:] = Kinv[:-1] @ L[:-1] @ J[1:] @ K[1:]  # all links at once (once per kinematics pass)
    tool = Kinv[-1] @ L[-1] @ chain.T_dhn_tool
    return out, tool


def _unit(v):
    return v / np.linalg.norm(v)


def _project_perp(v, z):
    return v - np.dot(v, z) * z


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (length 3), broadcast: np.cross's own products and differences
    (the same values), without its overhead on small stacks."""
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _cross(a, b):
    """a × b of two 3-vectors (np.cross's products and differences, without its overhead)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _signed_angle(x_from, x_to, z):
    return float(np.arctan2(np.dot(_cross(x_from, x_to), z), np.dot(x_from, x_to)))


def _axis_x(frame_x, candidate):
    """Choose ±candidate, whichever is closer to the previous frame's x (|θ| ≤ 90°)."""
    return candidate if np.dot(frame_x, candidate) >= -1e-12 else -candidate


def from_axes(
    points: np.ndarray,
    directions: np.ndarray,
    prismatic: np.ndarray,
    T_base_tool: np.ndarray,
    parallel_tolerance: float = PARALLEL_TOLERANCE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal DH frames from joint axis lines at zero configuration, in base coordinates.

    Args:
        points: (n, 3) a point on each joint axis [m].
        directions: (n, 3) unit direction of each axis (the joint's positive sense).
        prismatic: (n,) sliding joints.
        T_base_tool: tool frame at zero configuration.
        parallel_tolerance: angle [rad] under which consecutive axes get a Hayati link.

    Returns:
        params (n, 5), hayati (n,), frames (n+1, 4, 4) F_0 … F_n.
    """
    n = len(points)
    params = np.zeros((n, 5))
    hayati = np.zeros(n, dtype=bool)
    frames = np.zeros((n + 1, 4, 4))

    z = _unit(directions[0])
    o = points[0] - np.dot(points[0], z) * z  # foot of the base origin on axis 1
    x = _project_perp(np.array([1.0, 0.0, 0.0]), z)
    if np.linalg.norm(x) < 1e-6:
        x = _project_perp(np.array([0.0, 1.0, 0.0]), z)
    x = _unit(x)
    frames[0] = _frame(o, x, _cross(z, x), z)

    for k in range(n):
        F = frames[k]
        o, x_prev, z = F[:3, 3], F[:3, 0], F[:3, 2]
        if k == n - 1:  # last frame: on the last axis, facing the tool
            t = T_base_tool[:3, 3]
            c = o + np.dot(t - o, z) * z
            xn = _project_perp(T_base_tool[:3, 0], z)
            if np.linalg.norm(xn) < 1e-6:
                xn = _project_perp(T_base_tool[:3, 1], z)
            xn = _unit(xn)
            params[k, THETA] = _signed_angle(x_prev, xn, z)
            params[k, D] = np.dot(c - o, z)
            frames[k + 1] = _frame(c, xn, _cross(z, xn), z)
            continue
        p, u = points[k + 1], _unit(directions[k + 1])
        cross = _cross(z, u)
        if np.linalg.norm(cross) < np.sin(parallel_tolerance):
            # Hayati: frame k's origin where axis k+1 meets the plane through o normal to z
            hayati[k] = True
            c = p + (np.dot(o - p, z) / np.dot(u, z)) * u
            offset = c - o
            if np.linalg.norm(offset) < 1e-12:
                xk = x_prev
            else:
                xk = _axis_x(x_prev, _unit(offset))
            yk = _cross(z, xk)
            params[k, THETA] = _signed_angle(x_prev, xk, z)
            params[k, A] = np.dot(offset, xk)
            ul = np.array([np.dot(u, xk), np.dot(u, yk), np.dot(u, z)])
            params[k, BETA] = np.arcsin(np.clip(ul[0], -1.0, 1.0))
            params[k, ALPHA] = np.arctan2(-ul[1], ul[2])
            R = np.column_stack([xk, yk, z]) @ rot_x(params[k, ALPHA])[:3, :3] @ rot_y(params[k, BETA])[:3, :3]
            frames[k + 1] = _frame(c, R[:, 0], R[:, 1], R[:, 2])
        else:
            # standard: common normal of axis k (o, z) and axis k+1 (p, u)
            nrm = _unit(cross)
            w = p - o
            # o + s z + a nrm = p + t u  →  solve for s, t along the normal-free directions
            M = np.column_stack([z, -u])
            s, t = np.linalg.lstsq(M, w - np.dot(w, nrm) * nrm, rcond=None)[0]
            xk = _axis_x(x_prev, nrm)
            ck, ck1 = o + s * z, p + t * u
            params[k, THETA] = _signed_angle(x_prev, xk, z)
            params[k, D] = s
            params[k, A] = np.dot(ck1 - ck, xk)
            params[k, ALPHA] = _signed_angle(z, u, xk)
            frames[k + 1] = _frame(ck1, xk, _cross(u, xk), u)
    return params, hayati, frames


def _frame(o, x, y, z):
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, o
    return T


def chain_from_robot(robot: Robot, parallel_tolerance: float = PARALLEL_TOLERANCE) -> DHChain:
    """Nominal DH chain of a robot (at zero chain angles, other joints at their reference)."""
    model, data = robot.model, robot.model.createData()
    q0 = robot.configurations(np.zeros(robot.n_joints))[0]
    pin.framesForwardKinematics(model, data, q0)
    T_world_base = data.oMf[robot.base_frame_id].homogeneous
    T_base_world = inverse_transform(T_world_base)
    T_base_joint = np.array([T_base_world @ data.oMi[j].homogeneous for j in robot.joint_ids])
    axes = joint_axes_local(robot)
    directions = np.einsum("kij,kj->ki", T_base_joint[:, :3, :3], axes)
    points = T_base_joint[:, :3, 3]
    T_base_tool = T_base_world @ data.oMf[robot.tool_frame_id].homogeneous
    prismatic = robot.prismatic
    params, hayati, frames = from_axes(points, directions, prismatic, T_base_tool, parallel_tolerance)
    J = joint_part(params, prismatic)
    T_dh_joint = inverse_transform(frames[:-1] @ J) @ T_base_joint
    root = model.frames[robot.base_frame_id].parentJoint
    return DHChain(
        joint_names=tuple(robot.joint_names),
        prismatic=prismatic,
        hayati=hayati,
        params=params,
        T_base_dh0=frames[0],
        T_dhn_tool=inverse_transform(frames[-1]) @ T_base_tool,
        T_dh_joint=T_dh_joint,
        T_base_root=T_base_world @ data.oMi[root].homogeneous,
    )


def table(chain: DHChain, params: np.ndarray | None = None) -> list[dict]:
    """Rows ``{name, type, theta, d, a, alpha, beta}`` (beta None on standard links)."""
    params = chain.params if params is None else params
    rows = []
    for k, name in enumerate(chain.joint_names):
        rows.append(
            {
                "name": name,
                "type": "prismatic" if chain.prismatic[k] else "revolute",
                "theta": float(params[k, THETA]),
                "d": float(params[k, D]),
                "a": float(params[k, A]),
                "alpha": float(params[k, ALPHA]),
                "beta": float(params[k, BETA]) if chain.hayati[k] else None,
            }
        )
    return rows
