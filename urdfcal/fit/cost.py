"""Computed tool tips, the pivot residuals, and their analytic Jacobians.

Pinocchio is the kinematics engine. A DH parameter change is a screw motion of a joint
placement: θ_k turns joint k's placement about DH axis z_{k−1}; d_k, a_k, α_k, β_k displace the
next joint's placement along / about the DH axes of link k (the last link's displace the tool
frame). Each is a constant twist of a Pinocchio joint placement (:func:`placement_twists`), and
Pinocchio's kinematic regressor (``computeJointKinematicRegressor``) gives the tool frame's
response to every placement twist at a sample. So one evaluation with Jacobian is, per sample,
one ``forwardKinematics`` and one regressor; the rest (shifting to the tip, the parameter
map, centring) is batched numpy. In the notation of the method notes this is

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

import copy

import numpy as np
import pinocchio as pin

from .._records import record
from ..model import dh
from ..model.robot import Robot, reduced_chain_model
from ..session.data import Dataset

_E = np.eye(3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (length 3); np.cross costs more on these small stacks."""
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _inverse_transport(M: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Ad(M⁻¹)·(v, ω) = (Rᵀ(v + ω × p), Rᵀω) for rigid transforms M = (R, p) (..., 4, 4) and
    twists (v, ω) (..., 3) each; returns (..., 6), ordered (v, ω) as in Pinocchio."""
    Rt = np.swapaxes(M[..., :3, :3], -1, -2)
    p = M[..., :3, 3]
    lin = (Rt @ (v + _cross(w, p))[..., None])[..., 0]
    return np.concatenate([lin, (Rt @ w[..., None])[..., 0]], axis=-1)


class _Record:
    """Named fields set once, in ``__slots__`` order (a frozen dataclass's generated code costs
    about 1.5 ms of a process's imports; these records are internal and need none of it)."""

    __slots__: tuple[str, ...] = ()

    def __init__(self, *values):
        for name, value in zip(self.__slots__, values, strict=True):
            object.__setattr__(self, name, value)


class TwistLayout(_Record):
    """What :func:`placement_twists` needs of a chain that does not depend on its parameters:
    where each link's twists go in Xi and Z, and the θ (and prismatic d) twists, which are
    Ad(K⁻¹) of the joint axis for the constant placement K = ``T_dh_joint``. Built once per
    :class:`ChainKinematics` (the twists are asked for at every kinematics pass)."""

    __slots__ = ("n", "fixed_rows", "fixed_cols", "fixed_values", "link_rows", "link_cols", "link_field", "link_link",
                 "tool_cols", "tool_field", "onward_K", "E")
    n: int
    fixed_rows: np.ndarray  # (F,) rows of Xi of the constant twists
    fixed_cols: np.ndarray  # (F,) their columns
    fixed_values: np.ndarray  # (F,) their values
    link_rows: np.ndarray  # (L, 6) rows of Xi (link k + 1's placement slot) of the moved twists
    link_cols: np.ndarray  # (L, 1) their columns 5k + f
    link_field: np.ndarray  # (L,) the field's index i into the moved twists (A, α, β, d)
    link_link: np.ndarray  # (L,) the link k
    tool_cols: np.ndarray  # (T,) columns 5(n−1) + f of Z (the last link's twists of the tool frame)
    tool_field: np.ndarray  # (T,) their field index i
    onward_K: np.ndarray  # (n − 1, 4, 4) T_dh_joint of links 1 … n−1
    E: np.ndarray  # (4, 4) T_dhn_tool

    @staticmethod
    def of(chain: dh.DHChain) -> "TwistLayout":
        n = chain.n
        K = chain.T_dh_joint
        zero = np.zeros((n, 3))
        ez = np.broadcast_to(_E[2], (n, 3))
        links = np.arange(n)
        slot = 6 * links[:, None] + np.arange(6)  # (n, 6): rows of link k's own joint placement
        rows, cols, values = [slot], [np.broadcast_to((5 * links + dh.THETA)[:, None], (n, 6))], \
            [_inverse_transport(K, zero, ez)]  # Ad(K⁻¹)·ω_z
        prismatic = np.asarray(chain.prismatic, dtype=bool)
        if prismatic.any():
            k = links[prismatic]
            rows.append(slot[k])
            cols.append(np.broadcast_to((5 * k + dh.D)[:, None], (len(k), 6)))
            values.append(_inverse_transport(K[prismatic], ez[prismatic], zero[prismatic]))
        link_rows, link_cols, link_field, link_link, tool_cols, tool_field = [], [], [], [], [], []
        for i, f in enumerate(_LINK_FIELDS):
            use = ~prismatic if f == dh.D else np.ones(n, dtype=bool)
            for k in links[:-1][use[:-1]]:
                link_rows.append(slot[k + 1])
                link_cols.append([5 * k + f])
                link_field.append(i)
                link_link.append(k)
            if use[-1]:
                tool_cols.append(5 * (n - 1) + f)
                tool_field.append(i)
        return TwistLayout(
            n, np.concatenate([r.ravel() for r in rows]), np.concatenate([c.ravel() for c in cols]),
            np.concatenate([v.ravel() for v in values]),
            np.array(link_rows, dtype=int).reshape(-1, 6), np.array(link_cols, dtype=int).reshape(-1, 1),
            np.array(link_field, dtype=int), np.array(link_link, dtype=int),
            np.array(tool_cols, dtype=int), np.array(tool_field, dtype=int), K[1:], chain.T_dhn_tool)


_LINK_FIELDS = (dh.A, dh.ALPHA, dh.BETA, dh.D)
"""The fields whose twists act at the end of link k's part L_k, in the order of the moved twists."""


def placement_twists(chain: dh.DHChain, params: np.ndarray,
                     layout: TwistLayout | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Twists (6, ·) that each DH parameter applies, per unit, to a Pinocchio placement.

    Returns:
        Xi (6n, 5n): column 5k+f is the twist of the joint placements (joint slot blocks of 6,
            right-local: P ← P·exp(ξ)) caused by parameter f of link k; zero for last-link
            d, a, α, β, which move the tool frame instead;
        Z (6, 5n): the tool frame's own local twist per parameter (non-zero only for the last
            link's d, a, α, β).

    ``layout``: the chain's :class:`TwistLayout` if already built. Batched over the links (once
    per kinematics pass: a loop over the links cost more than the pass's Pinocchio calls at 48
    samples).
    """
    layout = TwistLayout.of(chain) if layout is None else layout
    n = layout.n
    Xi = np.zeros((6 * n, 5 * n))
    Z = np.zeros((6, 5 * n))
    Xi[layout.fixed_rows, layout.fixed_cols] = layout.fixed_values
    moved = _moved_twists(chain, params, layout)
    Xi[layout.link_rows, layout.link_cols] = moved[layout.link_field, layout.link_link]
    Z[:, layout.tool_cols] = moved[layout.tool_field, -1].T
    return Xi, Z


def _moved_twists(chain: dh.DHChain, params: np.ndarray, layout: TwistLayout) -> np.ndarray:
    """(4, n, 6): the twists of link k's a, α, β, d (``_LINK_FIELDS``) at the end of its link part
    L_k = [Tz(d)] Tx(a) Rx(α) Ry(β), carried to the next joint's placement frame (links
    0..n−2) or to the tool frame (last link): Ad(onward⁻¹)·(v, ω) for the twists (v, ω) at L_k's
    end — rows of the rotations: Ad((Rx Ry)⁻¹)·v_x = ((Rx Ry)ᵀ x̂, 0), Ad(Ry⁻¹)·ω_x = (0, Ryᵀ x̂),
    Tx(a) moves no direction — with (Rx Ry)ᵀ x̂ = Ryᵀ x̂ = (cβ, 0, sβ) (a, and α's axis) and
    (Rx Ry)ᵀ ẑ = (−cα sβ, sα, cα cβ) (d); β's axis is ŷ."""
    n = layout.n
    ca, sa = np.cos(params[:, dh.ALPHA]), np.sin(params[:, dh.ALPHA])
    cb, sb = np.cos(params[:, dh.BETA]), np.sin(params[:, dh.BETA])
    onward = np.concatenate([dh.joint_part(params[1:], chain.prismatic[1:]) @ layout.onward_K, layout.E[None]])
    Rt = np.swapaxes(onward[:, :3, :3], -1, -2)
    p0, p1, p2 = onward[:, 0, 3], onward[:, 1, 3], onward[:, 2, 3]
    # Ad(M⁻¹)·(v, ω) = (Rᵀ(v + ω × p), Rᵀω): the four linear parts, then β's angular part ŷ
    # (α's angular part is Rᵀ(cβ, 0, sβ), a's linear part)
    arg = np.zeros((5, n, 3))
    arg[0, :, 0], arg[0, :, 2] = cb, sb  # a: v = (cβ, 0, sβ)
    arg[1, :, 0], arg[1, :, 1], arg[1, :, 2] = -(sb * p1), sb * p0 - cb * p2, cb * p1  # α: ω × p, ω = (cβ, 0, sβ)
    arg[2, :, 0], arg[2, :, 2] = p2, -p0  # β: ŷ × p
    arg[3, :, 0], arg[3, :, 1], arg[3, :, 2] = -(ca * sb), sa, ca * cb  # d: v = (−cα sβ, sα, cα cβ)
    arg[4, :, 1] = 1.0  # β: ω = ŷ
    turned = (Rt @ arg[..., None])[..., 0]  # (5, n, 3)
    moved = np.zeros((4, n, 6))
    moved[:, :, :3] = turned[:4]
    moved[1, :, 3:] = turned[0]
    moved[2, :, 3:] = turned[4]
    return moved


class ChainKinematics:
    """Tool poses, tips and ∂tip/∂φ of a robot's chain at a fixed set of joint samples.

    φ is ``params.ravel()`` (n × 5: θ, d, a, α, β per link) followed by the tip p (3), so the
    full Jacobian has 5n + 3 columns. All results are in the base frame.
    """

    def __init__(self, robot: Robot, chain: dh.DHChain, angles: np.ndarray):
        self.robot, self.chain = robot, chain
        full = robot.model
        # Pinocchio model of the chain alone: joints outside it locked at their reference values
        self.model = reduced_chain_model(robot)
        self.data = self.model.createData()
        self.joint_ids = [self.model.getJointId(name) for name in robot.joint_names]
        self.q = self._configurations(np.atleast_2d(angles))
        # the first placement also carries what the locked joints above the chain contribute
        j1 = self.joint_ids[0]
        self._first_offset = self.model.jointPlacements[j1].homogeneous @ dh.inverse_transform(
            full.jointPlacements[robot.joint_ids[0]].homogeneous
        )
        root = full.frames[robot.base_frame_id].parentJoint
        data_full = full.createData()
        pin.forwardKinematics(full, data_full, robot.q_reference)
        T_world_root = data_full.oMi[root].homogeneous
        pin.forwardKinematics(self.model, self.data, self.q[0])
        T_parent = self.data.oMi[self.model.parents[j1]].homogeneous  # world pose of j1's parent (fixed)
        # base ← reduced world: base ← root (chain) ← full world ← reduced parent frame
        T_root_parent = dh.inverse_transform(T_world_root) @ data_full.oMi[full.parents[robot.joint_ids[0]]].homogeneous
        self.T_base_world = chain.T_base_root @ T_root_parent @ dh.inverse_transform(T_parent)
        # the recent tool poses, regressors and tip Jacobians, by parameters (a stage often asks
        # again for a point an earlier one evaluated); bounded in memory: the regressor is the bulk
        # of it, 6 × 6n doubles per sample
        self._poses = _Recent(POSE_ENTRIES, CACHE_BYTES)
        self._regressor = _Recent(REGRESSOR_ENTRIES, CACHE_BYTES)
        self._tips = _Recent(TIPS_ENTRIES, CACHE_BYTES)
        self._angle_values = np.atleast_2d(np.asarray(angles, dtype=float))
        self._angles_token = (self._angle_values + 0.0).tobytes()
        self._twists = TwistLayout.of(chain)
        self._plans: dict[bytes | None, _ColumnPlan] = {}
        self._placements = dh.PlacementConstants.of(chain)
        self._placement_slots = self.model.jointPlacements
        self._last_joint_pose = self.data.oMi[self.joint_ids[-1]]
        self._rotate_regressor = not np.array_equal(self.T_base_world[:3, :3], _E)

    def with_angles(self, angles: np.ndarray) -> "ChainKinematics":
        """The same chain at other samples (N', n): shares this one's Pinocchio model and data
        (every pass sets all chain placements before its forward kinematics, so passes of the
        two do not interfere; not for use from two threads at once) and what is fixed per chain;
        caches of its own."""
        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        return self._sharing(angles, self._configurations(angles))

    def rows(self, rows: np.ndarray) -> "ChainKinematics":
        """:meth:`with_angles` of some of these samples (indices), its caches seeded with those rows
        of this one's poses and regressors (each sample's kinematics is its own: the same values)."""
        rows = np.asarray(rows, dtype=int)
        other = self._sharing(self._angle_values[rows], self.q[rows])
        for mine, theirs in ((self._poses, other._poses), (self._regressor, other._regressor)):
            for token, value in mine.items():
                part = value[rows]
                part.setflags(write=False)
                theirs.put(token, part, part.nbytes)
        return other

    def recall(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(tool poses, regressor) of a pass at ``params`` this one has made, if still kept."""
        token = (params + 0.0).tobytes()
        T, reg = self._poses.get(token), self._regressor.get(token)
        return None if T is None or reg is None else (T, reg)

    def remember(self, params: np.ndarray, pass_: tuple[np.ndarray, np.ndarray]) -> None:
        """Keep ``pass_`` = :meth:`recall` of another ChainKinematics of the same chain and samples
        at ``params`` as if this one had made it (read-only arrays)."""
        token = (params + 0.0).tobytes()
        T, reg = pass_
        self._poses.put(token, T, T.nbytes)
        self._regressor.put(token, reg, reg.nbytes)

    def _sharing(self, angles: np.ndarray, q: np.ndarray) -> "ChainKinematics":
        other = copy.copy(self)
        other.q, other._angle_values, other._angles_token = q, angles, (angles + 0.0).tobytes()
        other._poses = _Recent(POSE_ENTRIES, CACHE_BYTES)
        other._regressor = _Recent(REGRESSOR_ENTRIES, CACHE_BYTES)
        other._tips = _Recent(TIPS_ENTRIES, CACHE_BYTES)
        return other

    def set_angles(self, angles: np.ndarray) -> None:
        """Move the samples to new chain angles (N, n) (e.g. compliance-corrected); clears the caches."""
        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        token = (angles + 0.0).tobytes()
        if token == self._angles_token:
            return
        self.q = self._configurations(angles)
        self._angle_values, self._angles_token = angles, token
        for cache in (self._poses, self._regressor, self._tips):
            cache.clear()

    def _configurations(self, angles: np.ndarray) -> np.ndarray:
        q = np.zeros((len(angles), self.model.nq))
        for k, (jid, kind) in enumerate(zip(self.joint_ids, self.robot.joint_types)):
            iq = self.model.joints[jid].idx_q
            if kind == "continuous":
                q[:, iq], q[:, iq + 1] = np.cos(angles[:, k]), np.sin(angles[:, k])
            else:
                q[:, iq] = angles[:, k]
        return q

    @property
    def n_params(self) -> int:
        return 5 * self.chain.n + 3

    def _frames(self, params: np.ndarray, jacobian: bool):
        """(T_base_tool (N, 4, 4), tool regressor (N, 6, 6n) in LOCAL_WORLD_ALIGNED or None)."""
        token = (params + 0.0).tobytes()  # + 0.0 folds −0.0 into 0.0
        T, reg = self._poses.get(token), self._regressor.get(token)
        if T is not None and (reg is not None or not jacobian):
            return T, reg
        placements, T_jn_tool = dh.joint_placements(self.chain, params, self._placements)
        placements[0] = self._first_offset @ placements[0]
        model, data = self.model, self.data
        slots = self._placement_slots
        for jid, M in zip(self.joint_ids, placements):
            slots[jid] = pin.SE3(M)
        jn = self.joint_ids[-1]
        tool = pin.SE3(T_jn_tool)
        last = self._last_joint_pose  # data.oMi[jn], held: forwardKinematics updates it in place
        N = len(self.q)
        T = np.empty((N, 4, 4))
        fk = pin.forwardKinematics
        if jacobian:
            reg = np.empty((N, 6, 6 * (model.njoints - 1)))
            regressor, lwa = pin.computeJointKinematicRegressor, pin.LOCAL_WORLD_ALIGNED
            for i, q in enumerate(self.q):
                fk(model, data, q)
                T[i] = last.homogeneous
                reg[i] = regressor(model, data, jn, lwa, tool)
            if model.njoints - 1 != len(self.joint_ids):
                reg = reg[:, :, np.concatenate([np.arange(6 * (j - 1), 6 * j) for j in self.joint_ids])]
            if self._rotate_regressor:  # linear and angular parts turned at once
                halves = reg.reshape(N, 2, 3, -1)
                halves[...] = self.T_base_world[:3, :3] @ halves
            reg.setflags(write=False)
            self._regressor.put(token, reg, reg.nbytes)
        else:
            reg = None
            for i, q in enumerate(self.q):
                fk(model, data, q)
                T[i] = last.homogeneous
        T = self.T_base_world @ T @ T_jn_tool
        T.setflags(write=False)
        self._poses.put(token, T, T.nbytes)
        return T, reg

    def tool_poses(self, params: np.ndarray, keep_jacobian: bool = False) -> np.ndarray:
        """T_base_tool (N, 4, 4) at the samples (read-only); ``keep_jacobian`` also computes the
        regressor in the same pass, for a following :meth:`tips` at these parameters."""
        return self._frames(params, jacobian=keep_jacobian)[0]

    def tips(self, params: np.ndarray, tcp: np.ndarray, jacobian: bool = True, columns: np.ndarray | None = None):
        """Tips x (N, 3) in the base frame [m] and, if asked, ∂x/∂φ (N, 3, 5n + 3) (read-only).

        ``columns`` restricts the Jacobian to those columns of φ (in that order). Recent results
        with a Jacobian are kept, so asking again at the same point costs nothing.
        """
        key = None
        if jacobian:
            point = ((params + 0.0).tobytes(), (np.asarray(tcp, dtype=float) + 0.0).tobytes())
            key = (point, None if columns is None else np.asarray(columns).tobytes())
            known = self._tips.get(key)
            if known is not None:
                return known
            full = self._tips.get((point, None)) if columns is not None else None
            if full is not None:  # the full Jacobian at this point is at hand
                return full[0], full[1][:, :, np.asarray(columns)]
        T, reg = self._frames(params, jacobian)
        R_tool = T[:, :3, :3]
        lever = R_tool @ tcp  # tool origin → tip
        x = lever + T[:, :3, 3]
        if not jacobian:
            return x, None
        plan = self._plan(columns)
        # tip response to each placement twist: v + ω × lever, mapped to the parameters
        N = len(x)
        lay = self._twists
        Xi = np.zeros((6 * lay.n, len(plan.kin_cols)))  # placement_twists' Xi[:, kin_cols], built as such
        Xi[plan.fixed_rows, plan.fixed_pos] = plan.fixed_values
        moved = _moved_twists(self.chain, params, lay)
        Xi[plan.link_rows, plan.link_pos] = moved[plan.link_field, plan.link_link]
        VW = (reg.reshape(N * 6, -1) @ Xi).reshape(N, 6, -1)
        times_lever = _skew(-lever)  # times_lever @ w = w × lever
        Jk = VW[:, :3] + times_lever @ VW[:, 3:]
        if len(plan.tool):  # the last link's d, a, α, β twist the tool frame itself (placement_twists' Z)
            z = np.ascontiguousarray(moved[plan.tool_field, -1].T)
            Jk[:, :, plan.tool] += R_tool @ z[:3] + times_lever @ (R_tool @ z[3:])
        J = np.empty((N, 3, len(plan.kin_mask)))
        J[:, :, plan.kin_mask] = Jk
        J[:, :, ~plan.kin_mask] = R_tool[:, :, plan.tcp_cols]
        x.setflags(write=False)
        J.setflags(write=False)
        self._tips.put(key, (x, J), x.nbytes + J.nbytes)
        return x, J


    def _plan(self, columns: np.ndarray | None) -> "_ColumnPlan":
        """The bookkeeping of a Jacobian on ``columns`` (None: all), made once per column set."""
        key = None if columns is None else np.asarray(columns).tobytes()
        plan = self._plans.get(key)
        if plan is None:
            cols = np.arange(self.n_params) if columns is None else np.asarray(columns)
            plan = self._plans[key] = _ColumnPlan.of(self._twists, cols, 5 * self.chain.n)
        return plan


class _ColumnPlan(_Record):
    """Where the twists of :class:`TwistLayout` go in a Jacobian restricted to some columns of φ:
    ``kin_mask`` (len(cols),) the kinematic ones (< 5n), the others' tool-tip axes ``tcp_cols``;
    the constant and moved twists' (row, position in the kinematic columns) pairs, and ``tool``
    the positions of the last link's twists of the tool frame (with their ``tool_field``)."""

    __slots__ = ("kin_cols", "kin_mask", "tcp_cols", "fixed_rows", "fixed_pos", "fixed_values", "link_rows",
                 "link_pos", "link_field", "link_link", "tool", "tool_field")
    kin_cols: np.ndarray
    kin_mask: np.ndarray
    tcp_cols: np.ndarray
    fixed_rows: np.ndarray
    fixed_pos: np.ndarray
    fixed_values: np.ndarray
    link_rows: np.ndarray
    link_pos: np.ndarray
    link_field: np.ndarray
    link_link: np.ndarray
    tool: np.ndarray
    tool_field: np.ndarray

    @staticmethod
    def of(layout: TwistLayout, cols: np.ndarray, n_link: int) -> "_ColumnPlan":
        kin_mask = cols < n_link
        kin_cols = cols[kin_mask]
        # (entry, position) pairs: a column may be asked for twice (a compliance's θ column)
        fixed, fixed_pos = np.nonzero(layout.fixed_cols[:, None] == kin_cols[None, :])
        link, link_pos = np.nonzero(layout.link_cols[:, :1] == kin_cols[None, :])
        tool, tool_pos = np.nonzero(layout.tool_cols[:, None] == kin_cols[None, :])
        order = np.argsort(tool_pos, kind="stable")  # in the order of the columns
        return _ColumnPlan(
            kin_cols, kin_mask, cols[~kin_mask] - n_link,
            layout.fixed_rows[fixed], fixed_pos, layout.fixed_values[fixed],
            layout.link_rows[link], link_pos[:, None], layout.link_field[link], layout.link_link[link],
            tool_pos[order], layout.tool_field[tool[order]])


POSE_ENTRIES = 32
"""Tool-pose sets a :class:`ChainKinematics` keeps (the recent parameters it was evaluated at)."""

REGRESSOR_ENTRIES = 4
"""Regressors it keeps (a workspace's calibrated and nominal arm, and the fit's last points)."""

TIPS_ENTRIES = 32
"""Tip Jacobians it keeps: the cross-validation's refits evaluate a dozen points between the MAP
solution's own evaluation and the posterior that asks for it again."""

CACHE_BYTES = 4 * 2**20
"""Memory each of those caches may hold; the most recent entry is always kept (a streamed
session's regressor alone is 16 MB). A long session (above the cross-validation's
``CROSSVAL_SAMPLES``) is cross-validated on kinematics of its own, so its few entries suffice."""


class _Recent:
    """The most recent ``entries`` values by key, within ``budget`` bytes (oldest dropped first)."""

    def __init__(self, entries: int, budget: int):
        self.entries, self.budget = entries, budget
        self._values: dict = {}
        self._sizes: dict = {}

    def get(self, key):
        return self._values.get(key)

    def items(self):
        return list(self._values.items())

    def put(self, key, value, size: int) -> None:
        self._values.pop(key, None)
        self._sizes.pop(key, None)
        self._values[key], self._sizes[key] = value, size
        while len(self._values) > 1 and (len(self._values) > self.entries or sum(self._sizes.values()) > self.budget):
            oldest = next(iter(self._values))
            del self._values[oldest], self._sizes[oldest]

    def clear(self) -> None:
        self._values.clear()
        self._sizes.clear()


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices: ``_skew(v)[i] @ w = v[i] × w``."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return S


@record
class PivotProblem:
    """Residual structure of a dataset: group averaging and known-distance pairs."""

    group: np.ndarray
    counts: np.ndarray
    mean_op: np.ndarray  # (G, N): row g averages the samples of point g (weighted)
    pairs: np.ndarray  # (D, 2) point indices
    lengths: np.ndarray  # (D,) known distances [m]
    pair_weights: np.ndarray  # (D,) 1/√(1/m_a + 1/m_b)
    row_weights: np.ndarray | None = None  # (N,) √w_j on the tip rows, None for w ≡ 1

    @staticmethod
    def from_dataset(ds: Dataset, weights: np.ndarray | None = None) -> "PivotProblem":
        """Residual structure of ``ds``; optional per-sample ``weights`` in [0, 1] (robust fits)."""
        index = {lab: i for i, lab in enumerate(ds.labels)}
        pairs = np.array([(index[d.a], index[d.b]) for d in ds.distances], dtype=int).reshape(-1, 2)
        lengths = np.array([d.metres for d in ds.distances], dtype=float)
        return PivotProblem._build(ds.group, ds.n_points, pairs, lengths, weights)

    def reweighted(self, weights: np.ndarray | None) -> "PivotProblem":
        """The same samples and distances with per-sample ``weights`` (None: unweighted)."""
        return PivotProblem._build(self.group, self.n_points, self.pairs, self.lengths, weights)

    @staticmethod
    def _build(group, n_points, pairs, lengths, weights) -> "PivotProblem":
        N = len(group)
        w = np.ones(N) if weights is None else np.asarray(weights, dtype=float)
        counts = np.bincount(group, weights=w, minlength=n_points)
        mean_op = np.zeros((n_points, N))
        mean_op[group, np.arange(N)] = w / counts[group]
        pw = 1.0 / np.sqrt(1.0 / counts[pairs[:, 0]] + 1.0 / counts[pairs[:, 1]]) if len(pairs) else np.zeros(0)
        return PivotProblem(group, counts, mean_op, pairs, lengths, pw, None if weights is None else np.sqrt(w))

    @property
    def n_tip_rows(self) -> int:
        """Number of tip residual rows (3N); the distance rows follow them."""
        return 3 * len(self.group)

    def distances(self, x: np.ndarray) -> np.ndarray:
        """(D,) distances [m] between the point means of each known-distance pair at tips ``x``."""
        xbar = self.means(x)
        return np.linalg.norm(xbar[self.pairs[:, 0]] - xbar[self.pairs[:, 1]], axis=1)

    @property
    def n_points(self) -> int:
        return len(self.counts)

    def means(self, x: np.ndarray) -> np.ndarray:
        """Per-point mean tips (G, 3)."""
        return self.mean_op @ x

    def residuals(self, x: np.ndarray, J: np.ndarray | None = None):
        """Stacked residuals (3N + D,) at tips x (N, 3) and, if J (N, 3, P) is given, their
        Jacobian (3N + D, P)."""
        xbar = self.means(x)
        r_pts = x - xbar[self.group]
        if self.row_weights is not None:
            r_pts = r_pts * self.row_weights[:, None]
        r_pts = r_pts.reshape(-1)
        delta = xbar[self.pairs[:, 0]] - xbar[self.pairs[:, 1]]
        dist = np.linalg.norm(delta, axis=1)
        r_dist = self.pair_weights * (dist - self.lengths)
        r = np.concatenate([r_pts, r_dist])
        if J is None:
            return r, None
        Jc = J
        N, _, P = Jc.shape
        Jbar = (self.mean_op @ Jc.reshape(N, 3 * P)).reshape(-1, 3, P)
        J_pts = Jc - Jbar[self.group]
        if self.row_weights is not None:
            J_pts = J_pts * self.row_weights[:, None, None]
        J_pts = J_pts.reshape(3 * N, P)
        if len(self.pairs):
            u = delta / dist[:, None]
            dJ = Jbar[self.pairs[:, 0]] - Jbar[self.pairs[:, 1]]
            J_dist = self.pair_weights[:, None] * np.einsum("di,dip->dp", u, dJ)
        else:
            J_dist = np.zeros((0, P))
        return r, np.vstack([J_pts, J_dist])

    def offsets(self, x: np.ndarray) -> np.ndarray:
        """Unweighted tip offsets x_j − x̄_g (N, 3) from the (weighted) point means [m]."""
        return x - self.means(x)[self.group]

    def criterion(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The seed's J = Σ_g Σ_{j<l∈g} ‖x_j − x_l‖² [m²] and per-point RMS distance to the mean [m]."""
        xbar = self.means(x)
        sq = np.sum((x - xbar[self.group]) ** 2, axis=1)
        per_point = np.bincount(self.group, weights=sq, minlength=self.n_points)
        J = float(np.sum(self.counts * per_point))  # Σ_{j<l} ‖x_j − x_l‖² = m Σ_j ‖x_j − x̄‖²
        return J, np.sqrt(per_point / self.counts)


def model_tips(robot: Robot, chain: dh.DHChain, params: np.ndarray, tcp: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Tool tips (N, 3) [m, base frame] of ``robot`` with DH parameters ``params`` (n, 5) and tip
    ``tcp`` [m, tool frame] at chain angles (N, n): the one helper for "a model's tips at the data"."""
    return ChainKinematics(robot, chain, np.atleast_2d(angles)).tips(params, np.asarray(tcp, dtype=float), jacobian=False)[0]
