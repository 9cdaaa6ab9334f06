"""Tolerances in URDF terms, and the one prior covariance Σ_φ of the DH/Hayati parameters they imply.

A URDF is wrong joint origin by joint origin (method notes §13): each chain joint's ``<origin>``
is off by a small translation δt and rotation δr (both in that joint's own frame, as
:func:`urdfcal.design.simulate.perturb` draws them) and its zero by δθ (rad; m for a prismatic
joint). Stacked per joint, p = (δt_k (3), δr_k (3), δθ_k)_k (7n), with prior covariance
Σ_p = diag(σ_t,k² I₃, σ_r,k² I₃, σ_θ,k²).

The fit's parameters φ (``params.ravel()``, 5n: θ, d, a, α, β per link) are a smooth function of
the origins, the URDF→DH/Hayati conversion of :func:`urdfcal.model.dh.chain_from_robot`. To first
order φ − φ₀ = A p with A = ∂φ/∂p at nominal, so the prior on φ is N(φ₀, Σ_φ),
Σ_φ = A Σ_p Aᵀ. It is neither diagonal nor the stated tolerances (UR5, 1 mm / 0.1° / 0.3°:
d spreads 1.0–2.2 mm, θ 0.33–0.41°, correlated).

A is computed by central differences of the conversion itself, batched: every perturbation
composes joint k's origin with exp6(±ε e_i) (e_i a unit twist, linear part first as in
Pinocchio), which moves joint k, every joint after it and the tool frame by the same rigid
motion; the DH frames of all 12n perturbed arms are then found at once by
:func:`batched_dh_parameters`, the vectorised twin of :func:`urdfcal.model.dh.from_axes` (same
frame conventions; the sign of each common normal follows the nominal one, so that a normal at
exactly 90° to the previous x cannot flip between +ε and −ε). The offset columns are the
rotation (revolute) or translation (prismatic) columns along the joint axis: a zero offset is a
rotation of the origin about the joint's own axis. Cost: one batched conversion, a few ms.

Families: the evidence multipliers τ (method notes §12) scale Σ_p per family (translation,
rotation, offset), so Σ_φ(τ) = Σ_f τ_f² Σ_φ,f with Σ_φ,f = A_f Σ_p,f A_fᵀ kept per family.

Arrays in, arrays out; lengths in m, angles in rad, frames as in :mod:`urdfcal.model.dh`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._records import record
from ..model import dh
from ..model.robot import Robot, joint_axes_local

FAMILIES = ("translation", "rotation", "offset")
"""Families of origin errors whose prior scale the evidence chooses."""

STEP = 1e-6
"""Central-difference step of the origin twists [m or rad]."""

RIDGE = 1e-6
"""Relative floor of Σ_SS's eigenvalues (see :func:`whitening`)."""

DEFAULT_TRANSLATION = 1e-3
DEFAULT_ROTATION = float(np.deg2rad(0.1))
DEFAULT_OFFSET = float(np.deg2rad(0.3))
"""Default tolerances per joint origin: 1 mm and 0.1° per axis, 0.3° zero offset (prismatic: 1 mm),
the distribution :func:`urdfcal.design.simulate.perturb` draws true arms from."""


@record(frozen=True)
class OriginTolerances:
    """Standard deviations per chain joint: ``translation`` [m per axis], ``rotation`` [rad per
    axis] of the joint origin, ``offset`` of the joint zero [rad; m for a prismatic joint]; (n,)
    each, base to tool."""

    translation: np.ndarray
    rotation: np.ndarray
    offset: np.ndarray

    def variances(self) -> np.ndarray:
        """(7n,) diagonal of Σ_p, ordered (δt (3), δr (3), δθ) per joint."""
        n = len(self.translation)
        out = np.empty((n, 7))
        out[:, :3] = np.asarray(self.translation)[:, None] ** 2
        out[:, 3:6] = np.asarray(self.rotation)[:, None] ** 2
        out[:, 6] = np.asarray(self.offset) ** 2
        return out.ravel()


def family_of_origin(n: int) -> np.ndarray:
    """(7n,) family index (``FAMILIES``) of each origin error in p."""
    return np.tile(np.array([0, 0, 0, 1, 1, 1, 2]), n)


class _Geometry:
    """What the conversion reads from the robot at zero chain angles, in the base frame."""

    __slots__ = ("T_joint", "axes", "T_tool", "prismatic")

    def __init__(self, T_joint: np.ndarray, axes: np.ndarray, T_tool: np.ndarray, prismatic: np.ndarray) -> None:
        self.T_joint = T_joint  # (n, 4, 4) chain joint frames
        self.axes = axes  # (n, 3) joint axes in their own frames
        self.T_tool = T_tool  # (4, 4) tool frame
        self.prismatic = prismatic  # (n,)


def _geometry(robot: Robot) -> _Geometry:
    model, data = robot.model, robot.model.createData()
    q0 = robot.configurations(np.zeros(robot.n_joints))[0]
    pin.framesForwardKinematics(model, data, q0)
    T_base_world = dh.inverse_transform(data.oMf[robot.base_frame_id].homogeneous)
    T_joint = np.array([T_base_world @ data.oMi[j].homogeneous for j in robot.joint_ids])
    T_tool = T_base_world @ data.oMf[robot.tool_frame_id].homogeneous
    return _Geometry(T_joint, joint_axes_local(robot), T_tool, robot.prismatic)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _perp(v: np.ndarray, z: np.ndarray) -> np.ndarray:
    return v - _dot(v, z)[..., None] * z


def _signed(x_from: np.ndarray, x_to: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.arctan2(_dot(dh.cross(x_from, x_to), z), _dot(x_from, x_to))


def batched_dh_parameters(points: np.ndarray, directions: np.ndarray, T_tool: np.ndarray, hayati: np.ndarray,
                          reference_x: np.ndarray | str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """DH/Hayati parameters of B arms at once, by the conventions of :func:`urdfcal.model.dh.from_axes`.

    Args:
        points: (B, n, 3) a point on each joint axis [m, base frame] (the joint origins).
        directions: (B, n, 3) unit axis directions.
        T_tool: (B, 4, 4) tool frame at zero configuration.
        hayati: (n,) link types (the nominal chain's: perturbed arms keep them, as the fit does).
        reference_x: (n, 3) the x axis chosen for each link's normal on the nominal arm; each arm
            takes the sign closest to it (``None``: closest to the previous frame's x, as
            ``from_axes`` does; ``"first"``: arm 0 is the nominal, by the previous frame's x, and
            the others take the sign closest to its choice — one call instead of two).

    Returns:
        params (B, n, 5), and the chosen x axes (B, n, 3).
    """
    B, n, _ = points.shape
    params = np.zeros((B, n, 5))
    chosen = np.zeros((B, n, 3))
    z = _unit(directions[:, 0])
    o = points[:, 0] - _dot(points[:, 0], z)[:, None] * z
    x = _perp(np.broadcast_to([1.0, 0.0, 0.0], z.shape), z)
    fallback = np.linalg.norm(x, axis=1) < 1e-6
    x[fallback] = _perp(np.broadcast_to([0.0, 1.0, 0.0], z.shape), z)[fallback]
    x = _unit(x)
    for k in range(n):
        if k == n - 1:
            t = T_tool[:, :3, 3]
            c = o + _dot(t - o, z)[:, None] * z
            xn = _perp(T_tool[:, :3, 0], z)
            small = np.linalg.norm(xn, axis=1) < 1e-6
            xn[small] = _perp(T_tool[:, :3, 1], z)[small]
            xn = _unit(xn)
            params[:, k, dh.THETA] = _signed(x, xn, z)
            params[:, k, dh.D] = _dot(c - o, z)
            chosen[:, k] = xn
            continue
        p, u = points[:, k + 1], _unit(directions[:, k + 1])
        first = isinstance(reference_x, str)
        ref = x if reference_x is None or first else np.broadcast_to(reference_x[k], x.shape)
        if hayati[k]:
            c = p + (_dot(o - p, z) / _dot(u, z))[:, None] * u
            offset = c - o
            norm = np.linalg.norm(offset, axis=1)
            xk = np.where((norm < 1e-12)[:, None], x, offset / np.maximum(norm, 1e-300)[:, None])
            xk = np.where((_dot(_first_reference(ref, xk) if first else ref, xk) >= -1e-12)[:, None], xk, -xk)
            yk = dh.cross(z, xk)
            params[:, k, dh.THETA] = _signed(x, xk, z)
            params[:, k, dh.A] = _dot(offset, xk)
            beta = np.arcsin(np.clip(_dot(u, xk), -1.0, 1.0))
            alpha = np.arctan2(-_dot(u, yk), _dot(u, z))
            params[:, k, dh.BETA], params[:, k, dh.ALPHA] = beta, alpha
            # frame k+1 = [xk yk z]·Rx(α)·Ry(β): its x and z axes
            ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
            y_rot = ca[:, None] * yk + sa[:, None] * z
            z_rot = -sa[:, None] * yk + ca[:, None] * z
            x_next = cb[:, None] * xk - sb[:, None] * z_rot
            z_next = sb[:, None] * xk + cb[:, None] * z_rot
            del y_rot
            chosen[:, k] = xk
            o, x, z = c, x_next, z_next
        else:
            nrm = _unit(dh.cross(z, u))
            w = p - o
            rhs = w - _dot(w, nrm)[:, None] * nrm
            # o + s z + a nrm = p + t u: least squares of [z, −u] (s, t) = rhs (2 × 2 normal equations)
            zz, zu, uu = _dot(z, z), _dot(z, u), _dot(u, u)
            bz, bu = _dot(z, rhs), -_dot(u, rhs)
            det = zz * uu - zu * zu
            s = (uu * bz + zu * bu) / det
            t = (zu * bz + zz * bu) / det
            xk = np.where((_dot(_first_reference(ref, nrm) if first else ref, nrm) >= -1e-12)[:, None], nrm, -nrm)
            ck, ck1 = o + s[:, None] * z, p + t[:, None] * u
            params[:, k, dh.THETA] = _signed(x, xk, z)
            params[:, k, dh.D] = s
            params[:, k, dh.A] = _dot(ck1 - ck, xk)
            params[:, k, dh.ALPHA] = _signed(z, u, xk)
            chosen[:, k] = xk
            o, x, z = ck1, xk, u
    return params, chosen


def _first_reference(x: np.ndarray, candidate: np.ndarray) -> np.ndarray:
    """The references of ``batched_dh_parameters(reference_x="first")`` at one link: arm 0's own
    previous x for itself, and for the others arm 0's chosen ±candidate."""
    ref = np.empty_like(candidate)
    ref[0] = x[0]
    ref[1:] = np.where((_dot(x[:1], candidate[:1]) >= -1e-12)[:, None], candidate[:1], -candidate[:1])
    return ref


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.remainder(angle + np.pi, 2.0 * np.pi) - np.pi


def origin_jacobian(robot: Robot, chain: dh.DHChain, step: float = STEP) -> np.ndarray:
    """A = ∂φ/∂p (5n, 7n) of the URDF→DH conversion at nominal (see the module docstring).

    Column 7k + i: i < 3 translation of joint k's origin along its own axis i [per m], 3 ≤ i < 6
    its rotation about axis i − 3 [per rad], i = 6 its zero offset [per rad; per m prismatic].
    Rows: ``params.ravel()`` (θ, d, a, α, β per link); fields a link does not have are zero rows.
    """
    geo = _geometry(robot)
    n = len(geo.axes)
    deltas = []  # ±step along / about each local axis, ordered (axis, sign)
    for i in range(6):
        for sign in (1.0, -1.0):
            e = np.zeros(6)
            e[i] = sign * step
            deltas.append(pin.exp6(pin.Motion(e)).homogeneous)
    moved = np.repeat(np.arange(n), len(deltas))  # arm b moves joint moved[b] by deltas[b % 12]
    # joint k and all after it move by C = T_k · δ · T_k⁻¹ (all 12n arms at once)
    C = geo.T_joint[moved] @ np.tile(np.array(deltas), (n, 1, 1)) @ dh.inverse_transform(geo.T_joint)[moved]
    after = np.arange(n)[None, :] >= moved[:, None]  # (B, n)
    T_joint = np.where(after[:, :, None, None], C[:, None] @ geo.T_joint[None], geo.T_joint[None])
    T_tool = C @ geo.T_tool
    # the nominal arm first: each perturbed arm's normals keep its sign
    T_joint = np.concatenate([geo.T_joint[None], T_joint])
    T_tool = np.concatenate([geo.T_tool[None], T_tool])
    dirs = np.einsum("bkij,kj->bki", T_joint[:, :, :3, :3], geo.axes)
    params = batched_dh_parameters(T_joint[:, :, :3, 3], dirs, T_tool, chain.hayati, "first")[0][1:]
    diff = params[0::2] - params[1::2]  # (6n, n, 5): +step minus −step
    for f in (dh.THETA, dh.ALPHA, dh.BETA):
        diff[..., f] = _wrap(diff[..., f])
    twist_cols = (diff / (2.0 * step)).reshape(6 * n, 5 * n).T  # (5n, 6n), joint-major
    twist_cols[~chain.structural_mask().ravel()] = 0.0
    A = np.zeros((5 * n, 7 * n))
    for k in range(n):
        A[:, 7 * k : 7 * k + 6] = twist_cols[:, 6 * k : 6 * k + 6]
        axis_part = twist_cols[:, 6 * k : 6 * k + 3] if geo.prismatic[k] else twist_cols[:, 6 * k + 3 : 6 * k + 6]
        A[:, 7 * k + 6] = axis_part @ geo.axes[k]
    return A


@record(frozen=True)
class PriorCovariance:
    """Σ_φ per family at τ = 1: ``blocks`` (3, 5n, 5n) with Σ_φ(τ) = Σ_f τ_f² blocks[f] [m², m·rad, rad²]."""

    blocks: np.ndarray

    @staticmethod
    def of(A: np.ndarray, tolerances: OriginTolerances) -> "PriorCovariance":
        """Σ_φ,f = A_f Σ_p,f A_fᵀ for the origin Jacobian ``A`` (5n, 7n) and per-joint tolerances."""
        var = tolerances.variances()
        fam = family_of_origin(A.shape[1] // 7)
        return PriorCovariance(np.array([(A[:, fam == f] * var[fam == f]) @ A[:, fam == f].T
                                         for f in range(len(FAMILIES))]))

    def total(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Σ_φ(τ) (5n, 5n); τ (3,) per family, default 1."""
        tau = np.ones(len(FAMILIES)) if tau is None else np.asarray(tau, dtype=float)
        return np.einsum("f,fij->ij", tau**2, self.blocks)

    def std(self) -> np.ndarray:
        """(5n,) prior standard deviation of each φ (0 for fields a link does not have)."""
        return np.sqrt(np.clip(np.diag(self.total()), 0.0, None))

    def restricted(self, columns: np.ndarray, scales: np.ndarray) -> np.ndarray:
        """Family blocks (3, k, k) on φ ``columns`` (all < 5n) in solver units (÷ ``scales``)."""
        sub = self.blocks[:, columns][:, :, columns]
        return sub / np.outer(scales, scales)[None]


def whitening(C: np.ndarray, ridge: float = RIDGE) -> tuple[np.ndarray, np.ndarray]:
    """(W, Λ) for a prior covariance ``C`` (k, k): prior residual rows W·v with WᵀW = Λ = C_r⁻¹.

    C is Σ_SS (the identified block, solver units). Σ_φ has rank ≤ 7n but a block can still be
    numerically singular: a parameter combination that no origin error moves to first order.
    Those directions are *held*, not freed: the conversion says the URDF cannot be wrong there,
    so the prior keeps them at nominal with a standard deviation of √``ridge`` times the largest
    one (eigenvalues floored at ``ridge``·max). Freeing them instead would leave combinations
    that the data see weakly unpenalised, which is what the prior exists to prevent; the floor
    keeps the Cholesky factor finite (κ(W) ≤ 10³) so that second-order effects of far-off arms
    (``--errors 5``) cost a finite misfit and the evidence can widen the family that carries them.
    W = L⁻¹ with L the Cholesky factor of the floored C (eigen-decomposition then Cholesky).
    """
    C = 0.5 * (C + C.T)
    w, V = np.linalg.eigh(C)
    floor = ridge * max(float(w[-1]), 1e-300)
    Cr = (V * np.maximum(w, floor)) @ V.T
    L = np.linalg.cholesky(0.5 * (Cr + Cr.T))
    W = np.linalg.solve(L, np.eye(len(C)))
    return W, W.T @ W
