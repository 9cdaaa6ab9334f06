"""Simulated pivot sessions with a known truth, and judging a calibration against it.

The true robot is the nominal one with each chain joint's placement perturbed (translation,
rotation) and a joint offset added (scale 1 ≈ 1 mm and 0.1° per axis per placement, 0.3° joint
offsets). Fixed points are reachable tip positions; for each, orientations tilted up to
``max_tilt`` from a reference and spun about the tool axis are reached by inverse kinematics on
the *true* robot, with touch noise on the tip and encoder noise on the recorded angles.

Arms with fewer than 6 joints cannot reach a demanded orientation at a point; for them each
sample starts from a random configuration near the point's reference, moves the tip onto the
point by position-only inverse kinematics, and keeps the orientation the arm ends up in (if
within ``max_tilt``). A chain whose tool cannot turn about two axes with its tip held still
(e.g. a planar arm) cannot make a pivot session: :func:`check_pivot_capable` refuses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import CalibrationError
from ..model import dh
from ..model.robot import Robot, joint_axes_local
from ..session.data import Dataset, Distance

EARLY_GIVE_UP = 60
"""Candidate points after which a chain that has not reached all the orientations at any of them
is refused (instead of trying 200 per point: a gripper-finger chain took 34 s to fail; the arms
in the benchmarks find their first point within a few candidates)."""

SEARCH_SECONDS = 6.0
"""CPU seconds the search for reachable fixed points may take before the session is refused,
saying how far it got (humanoid and wheeled chains took minutes; the benchmark arms need well
under one). CPU time of this process, so other load on the machine does not change the outcome."""

ERROR_LENGTH = 1e-3  # m per axis per placement at scale 1
ERROR_TWIST = np.deg2rad(0.1)  # rad per axis per placement
ERROR_OFFSET = np.deg2rad(0.3)  # rad joint offset


@dataclass
class TrueRobot:
    """The simulated arm: a Pinocchio model with perturbed chain placements and the true tip."""

    model: pin.Model
    tcp: np.ndarray  # tool tip in the tool frame [m]
    errors: dict  # per joint: translation [m], rotation vector [rad], offset [rad]

    def tool_poses(self, robot: Robot, angles: np.ndarray) -> np.ndarray:
        """T_base_tool (N, 4, 4) of the true arm at chain angles (N, n)."""
        return robot.frame_poses(angles, self.model)

    def tips(self, robot: Robot, angles: np.ndarray) -> np.ndarray:
        T = self.tool_poses(robot, angles)
        return T[:, :3, :3] @ self.tcp + T[:, :3, 3]


@dataclass
class Session:
    """A simulated session: the dataset as recorded plus the truth behind it."""

    dataset: Dataset
    truth: TrueRobot
    points: np.ndarray  # (G, 3) fixed points in the base frame [m]
    mistouched: np.ndarray  # indices of samples touched off their point


def perturb(robot: Robot, rng: np.random.Generator, scale: float = 1.0, tcp: np.ndarray | None = None) -> TrueRobot:
    """A true robot: nominal placements × (translation, small rotation, joint offset) errors."""
    model = robot.model.copy()
    axes = joint_axes_local(robot)
    errors = {}
    for jid, name, axis, kind in zip(robot.joint_ids, robot.joint_names, axes, robot.joint_types):
        dt = rng.normal(0.0, ERROR_LENGTH * scale, 3)
        dr = rng.normal(0.0, ERROR_TWIST * scale, 3)
        offset = rng.normal(0.0, ERROR_OFFSET * scale) if kind != "prismatic" else rng.normal(0.0, ERROR_LENGTH * scale)
        delta = pin.SE3(pin.exp3(dr), dt)
        if kind == "prismatic":
            delta = delta * pin.SE3(np.eye(3), axis * offset)
        else:
            delta = delta * pin.SE3(pin.exp3(axis * offset), np.zeros(3))
        model.jointPlacements[jid] = model.jointPlacements[jid] * delta
        errors[name] = {"translation": dt.tolist(), "rotation": dr.tolist(), "offset": float(offset)}
    if tcp is None:
        tcp = np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.08, 0.15)])
    return TrueRobot(model, np.asarray(tcp, dtype=float), errors)


def off_axis_tcp(robot: Robot, tcp: np.ndarray, lateral: float = 0.05) -> np.ndarray:
    """``tcp`` [m, tool frame] moved to at least ``lateral`` from the last joint's axis.

    A tip on the last axis only spins when that joint turns, so an arm with few joints holding
    it still has one turning direction fewer than it needs; a real pivot tool for such an arm is
    bent sideways for the same reason.
    """
    if robot.joint_types[-1] == "prismatic":
        return tcp
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.q_reference)
    T_joint_tool = data.oMi[robot.joint_ids[-1]].actInv(data.oMf[robot.tool_frame_id])
    axis = T_joint_tool.rotation.T @ joint_axes_local(robot)[-1]  # last axis direction, tool frame
    through = T_joint_tool.actInv(pin.SE3.Identity()).translation  # joint origin, tool frame
    rel = tcp - through
    radial = rel - (rel @ axis) * axis
    if np.linalg.norm(radial) >= lateral:
        return tcp
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    direction = radial if np.linalg.norm(radial) > 1e-6 else np.cross(axis, helper)
    return tcp - radial + lateral * direction / np.linalg.norm(direction)


def angles_from_configurations(robot: Robot, Q: np.ndarray) -> np.ndarray:
    """Chain angles (N, n) from Pinocchio configurations (N, nq)."""
    Q = np.atleast_2d(Q)
    out = np.empty((len(Q), robot.n_joints))
    for k, (jid, kind) in enumerate(zip(robot.joint_ids, robot.joint_types)):
        iq = robot.model.joints[jid].idx_q
        out[:, k] = np.arctan2(Q[:, iq + 1], Q[:, iq]) if kind == "continuous" else Q[:, iq]
    return out


def _within_limits(robot: Robot, q: np.ndarray) -> bool:
    """Whether configuration ``q`` has every chain joint within its limits (1e-9 rad slack)."""
    angles = angles_from_configurations(robot, q)[0]
    lo, hi = robot.joint_limits()
    return bool(np.all(angles >= lo - 1e-9) and np.all(angles <= hi + 1e-9))


def solve_ik(robot: Robot, model: pin.Model, T_base_target: np.ndarray, q0: np.ndarray, iterations: int = 60,
             damping: float = 1e-10, damping_per_error: float = 0.0, max_step: float | None = None,
             tol: float = 1e-12):
    """Damped least-squares IK of the tool frame on the chain joints; returns q within the joint
    limits, or None.

    The damping is ``damping`` + ``damping_per_error``·‖error‖ (growing away from the solution,
    which keeps a step near a singularity finite) and each step's largest joint change is at most
    ``max_step`` [rad] (None: no cap); it stops at an error below ``tol`` and fails above 1e-9.
    """
    data = model.createData()
    fid, bid = robot.tool_frame_id, robot.base_frame_id
    pin.framesForwardKinematics(model, data, q0)
    target = data.oMf[bid] * pin.SE3(T_base_target[:3, :3], T_base_target[:3, 3])
    cols = [model.joints[j].idx_v for j in robot.joint_ids]
    q = q0.copy()
    err = np.full(6, np.inf)
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[fid].actInv(target)).vector
        if np.linalg.norm(err) < tol:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[:, cols]
        mu = damping + damping_per_error * float(np.linalg.norm(err))
        step = J.T @ np.linalg.solve(J @ J.T + mu * np.eye(6), err)
        if max_step is not None:
            step *= min(1.0, max_step / max(float(np.abs(step).max()), 1e-12))
        v = np.zeros(model.nv)
        v[cols] = step
        q = pin.integrate(model, q, v)
    if np.linalg.norm(err) > 1e-9:
        return None
    return q if _within_limits(robot, q) else None


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (K, 3) of rotations (K, 3, 3) (Pinocchio's log3, batched)."""
    cos = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sin = np.sin(theta)
    small = theta < 1e-4
    factor = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    out = factor[:, None] * vee
    for k in np.flatnonzero(theta > np.pi - 1e-3):  # near a half turn the antisymmetric part vanishes
        out[k] = pin.log3(R[k])
    return out


def _log6(T: np.ndarray) -> np.ndarray:
    """Twists (K, 6) [linear, angular] of transforms (K, 4, 4) (Pinocchio's log6, batched)."""
    w = _log3(T[:, :3, :3])
    theta = np.linalg.norm(w, axis=1)
    W = pin_skew_batch(w)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    alpha = np.where(small, 1.0 / 12.0 + theta**2 / 720.0, (1.0 - t * np.sin(t) / (2.0 * (1.0 - np.cos(t)))) / t**2)
    V_inv = np.eye(3) - 0.5 * W + alpha[:, None, None] * (W @ W)
    return np.concatenate([np.einsum("kij,kj->ki", V_inv, T[:, :3, 3]), w], axis=1)


def pin_skew_batch(v: np.ndarray) -> np.ndarray:
    """Skew matrices (K, 3, 3) of vectors (K, 3): [v]x u = v x u."""
    S = np.zeros((len(v), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return S


def solve_ik_batch(robot: Robot, chain, T_base_target: np.ndarray, starts: np.ndarray, iterations: int = 60,
                   damping: float = 1e-10, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """:func:`solve_ik` for K targets at once, on the nominal DH model ``chain`` (the URDF's
    chain exactly, :func:`urdfcal.model.dh.chain_from_robot`): targets T_base_tool (K, 4, 4),
    starting chain angles (K, n). Returns (angles (K, n), ok (K,)): ok where the pose error fell
    below 1e-9 and the angles are within the limits (continuous joints wrapped to ±π).

    The same damped least-squares step as solve_ik (body-frame error, LOCAL Jacobian), each
    target on its own until its error is below ``tol``; numpy throughout, no Python loop over
    targets."""
    a = np.array(starts, dtype=float, copy=True)
    K, n = a.shape
    prismatic = np.asarray(chain.prismatic, dtype=bool)
    L = dh.link_part(chain.params, chain.prismatic)
    active = np.ones(K, dtype=bool)
    err = np.full((K, 6), np.inf)
    for _ in range(iterations):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        T = np.broadcast_to(chain.T_base_dh0, (len(idx), 4, 4)).copy()
        z = np.empty((len(idx), n, 3))
        o = np.empty((len(idx), n, 3))
        for k in range(n):
            z[:, k], o[:, k] = T[:, :3, 2], T[:, :3, 3]  # joint k turns about (slides along) z of this frame
            T = T @ dh.joint_part(chain.params[k], chain.prismatic[k], a[idx, k]) @ L[k]
        T = T @ chain.T_dhn_tool
        e = _log6(dh.inverse_transform(T) @ T_base_target[idx])
        err[idx] = e
        done = np.linalg.norm(e, axis=1) < tol
        active[idx[done]] = False
        keep = ~done
        idx, T, z, o, e = idx[keep], T[keep], z[keep], o[keep], e[keep]
        if not len(idx):
            break
        lever = T[:, None, :3, 3] - o
        v = np.where(prismatic[None, :, None], z, np.cross(z, lever))
        w = np.where(prismatic[None, :, None], 0.0, z)
        Rt = np.swapaxes(T[:, :3, :3], 1, 2)
        J = np.concatenate([Rt @ np.swapaxes(v, 1, 2), Rt @ np.swapaxes(w, 1, 2)], axis=1)  # (k, 6, n) LOCAL
        A = J @ np.swapaxes(J, 1, 2) + damping * np.eye(6)
        a[idx] += np.einsum("kji,kj->ki", J, np.linalg.solve(A, e[:, :, None])[:, :, 0])
    continuous = np.array([t == "continuous" for t in robot.joint_types])
    a[:, continuous] = np.arctan2(np.sin(a[:, continuous]), np.cos(a[:, continuous]))
    lo, hi = robot.joint_limits()
    ok = (np.linalg.norm(err, axis=1) <= 1e-9) & np.all((a >= lo - 1e-9) & (a <= hi + 1e-9), axis=1)
    return a, ok


def _tip_jacobian(robot: Robot, model: pin.Model, data, q: np.ndarray, tcp: np.ndarray):
    """(tip [m, base frame], position Jacobian (3, n), angular Jacobian (3, n)) in the base frame."""
    pin.framesForwardKinematics(model, data, q)
    R_wb = data.oMf[robot.base_frame_id].rotation
    oMt = data.oMf[robot.tool_frame_id]
    cols = [model.joints[j].idx_v for j in robot.joint_ids]
    J = pin.computeFrameJacobian(model, data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)[:, cols]
    lever = oMt.rotation @ tcp
    Jv = J[:3] - pin.skew(lever) @ J[3:]
    tip_world = oMt.translation + lever
    base = data.oMf[robot.base_frame_id]
    return R_wb.T @ (tip_world - base.translation), R_wb.T @ Jv, R_wb.T @ J[3:]


def pivot_turn_rank(robot: Robot, model: pin.Model, tcp: np.ndarray, samples: int = 8) -> int:
    """How many independent axes the tool can turn about with its tip held still (0–3), the
    largest over ``samples`` spread configurations: the rank of the angular velocities of the
    position Jacobian's null space."""
    data = model.createData()
    best = 0
    for angles in robot.spread_angles(samples):
        _, Jv, Jw = _tip_jacobian(robot, model, data, robot.configurations(angles)[0], tcp)
        _, sv, vt = np.linalg.svd(Jv)
        rank_v = int(np.sum(sv > 1e-6 * max(sv.max(), 1e-12)))
        null = vt[rank_v:].T
        if null.shape[1]:
            sw = np.linalg.svd(Jw @ null, compute_uv=False)
            best = max(best, int(np.sum(sw > 1e-6)))
    return best


def check_pivot_capable(robot: Robot, model: pin.Model, tcp: np.ndarray) -> None:
    """Refuse a chain that cannot make a pivot session (tool turns about < 2 axes at a fixed tip)."""
    rank = pivot_turn_rank(robot, model, tcp)
    if rank < 2:
        raise CalibrationError(
            f"robot '{robot.name}': with its tip held on a point the chain {robot.base_frame} -> {robot.tool_frame} "
            f"can turn the tool about {['no axis', 'one axis only'][rank]} (a planar arm?); a pivot session "
            "needs turns about 2 axes, so this chain cannot be pivot-calibrated"
        )


def solve_position_ik(robot: Robot, model: pin.Model, target: np.ndarray, tcp: np.ndarray, q0: np.ndarray,
                      iterations: int = 60, tolerance: float = 1e-10):
    """Damped least-squares IK moving the tip (``tcp`` in the tool frame) to ``target`` [m, base
    frame] on the chain joints, orientation free; returns q within the joint limits, or None."""
    data = model.createData()
    cols = [model.joints[j].idx_v for j in robot.joint_ids]
    q = q0.copy()
    for _ in range(iterations):
        tip, Jv, _ = _tip_jacobian(robot, model, data, q, tcp)
        err = target - tip
        if np.linalg.norm(err) < tolerance:
            break
        step = Jv.T @ np.linalg.solve(Jv @ Jv.T + 1e-8 * np.eye(3), err)
        v = np.zeros(model.nv)
        v[cols] = step
        q = pin.integrate(model, q, v)
    else:
        return None
    return q if _within_limits(robot, q) else None


def _reachable_rows(robot: Robot, truth: "TrueRobot", tip: np.ndarray, a_ref: np.ndarray, R_ref: np.ndarray,
                    rng, max_tilt: float, spread: float = 0.6):
    """One sample of a point for an arm with < 6 joints: a random start near ``a_ref`` moved onto
    ``tip`` by position IK; its angles, or None (not reached, or tilted over ``max_tilt``)."""
    start = a_ref + rng.normal(0.0, spread, robot.n_joints)
    start = np.clip(start, *robot.joint_limits())
    q = solve_position_ik(robot, truth.model, tip, truth.tcp, robot.configurations(start)[0])
    if q is None:
        return None
    angles = angles_from_configurations(robot, q)[0]
    R = truth.tool_poses(robot, angles[None])[0][:3, :3]
    tilt = np.arccos(np.clip(R[:, 2] @ R_ref[:, 2], -1.0, 1.0))
    return angles if tilt <= max_tilt + 1e-12 else None


def tilted_about(R_ref: np.ndarray, rng: np.random.Generator, max_tilt: float, max_spin: float) -> np.ndarray:
    """``R_ref`` tilted by up to ``max_tilt`` [rad] (uniform over the cap) about a random horizontal
    axis of the tool and spun up to ``max_spin`` [rad] about the tool axis."""
    approach = R_ref[:, 2]
    helper = np.array([1.0, 0, 0]) if abs(approach[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(approach, helper)
    u /= np.linalg.norm(u)
    phi = rng.uniform(0, 2 * np.pi)
    axis = np.cos(phi) * u + np.sin(phi) * np.cross(approach, u)
    tilt = max_tilt * np.sqrt(rng.uniform())
    spin = rng.uniform(-max_spin, max_spin)
    return pin.exp3(axis * tilt) @ R_ref @ pin.exp3(np.array([0, 0, spin]))


def simulate_session(
    robot: Robot,
    rng: np.random.Generator,
    points: int = 4,
    orientations: int = 12,
    touch_sigma: float = 1e-4,
    encoder_sigma: float = 20e-6,
    error_scale: float = 1.0,
    max_tilt: float = np.deg2rad(40.0),
    max_spin: float = np.deg2rad(90.0),
    truth: TrueRobot | None = None,
    min_separation: float = 0.15,
    mistouches: int = 0,
    mistouch_distance: float = 5e-3,
    noise_df: float | None = None,
    search_seconds: float = SEARCH_SECONDS,
) -> Session:
    """Simulate a pivot session (see module docstring). Point labels are ``p0``, ``p1``, ….

    Angles in rad, noise levels in m (touch, per axis) and rad (encoders). The dataset carries
    no known distances; :func:`all_distances` gives the true ones. ``mistouches`` random samples
    touch ``mistouch_distance`` [m] off their point in a random direction (unseated ball).

    ``noise_df`` = ν makes the touch noise heavy-tailed: each sample's 3-D touch error is
    multivariate Student-t with ν degrees of freedom and scale ``touch_sigma`` (a Gaussian draw
    divided by √(χ²_ν/ν), one divisor per sample: some touches seat worse than others). Its core
    has the Gaussian's width; its per-axis standard deviation is ``touch_sigma``·√(ν/(ν−2)).
    ``None`` (the default) keeps Gaussian noise and the random stream of earlier versions.

    Raises:
        CalibrationError: the chain cannot do pivots, or the points cannot be found: not one
            after ``EARLY_GIVE_UP`` candidates, not all after 200 per point, or not all within
            ``search_seconds`` of CPU time (the message says how many were found); a
            ``noise_df`` that is not a positive number.
    """
    import time

    if noise_df is not None and not (np.isfinite(noise_df) and noise_df > 0):
        raise CalibrationError(f"noise_df must be a positive number of degrees of freedom, got {noise_df!r}")

    started = time.process_time()
    few_joints = robot.n_joints < 6  # cannot reach a demanded orientation: keep the reachable ones
    if truth is None:
        truth = perturb(robot, rng, error_scale)
        if few_joints:
            truth.tcp = off_axis_tcp(robot, truth.tcp)
    p = truth.tcp
    check_pivot_capable(robot, robot.model, p)  # a property of the design, not of its small errors
    chosen: list[np.ndarray] = []
    rows_all: list[np.ndarray] = []
    labels: list[str] = []
    bad = set(rng.choice(points * orientations, size=mistouches, replace=False).tolist()) if mistouches else set()
    mistouched = []
    attempts = 0
    best = 0  # most orientations reached at one candidate point so far
    while len(chosen) < points:
        attempts += 1
        hopeless = not chosen and attempts > EARLY_GIVE_UP
        late = time.process_time() - started > search_seconds
        if attempts > 200 * points or hopeless or late:
            spent = f" in {search_seconds:g} s" if late else ""
            raise CalibrationError(f"robot '{robot.name}': found {len(chosen)} of {points} fixed points reachable in "
                                   f"{orientations} orientations within {np.rad2deg(max_tilt):.0f} deg of tilt{spent} "
                                   f"(the best of {attempts - 1} candidate points took {best}; try fewer --points / "
                                   "--orientations, a larger --max-tilt-deg, or a tool frame on the arm's last link)")
        a_ref = robot.random_angles(rng, 1, margin=0.4)[0]
        q_ref = robot.configurations(a_ref)[0]
        T_ref = truth.tool_poses(robot, a_ref[None])[0]
        X = T_ref[:3, :3] @ p + T_ref[:3, 3]
        sep = min_separation if attempts < 100 * points else 0.0
        if chosen and min(np.linalg.norm(X - c) for c in chosen) < sep:
            continue
        rows: list[np.ndarray] = []
        tries = 0
        while len(rows) < orientations and tries < 6 * orientations:
            if time.process_time() - started > search_seconds:
                break  # refused above, with what was found
            tries += 1
            R = None if few_joints else tilted_about(T_ref[:3, :3], rng, max_tilt, max_spin)
            draw = rng.normal(0.0, touch_sigma, 3)
            if noise_df is not None:
                draw = draw / np.sqrt(rng.chisquare(noise_df) / noise_df)
            tip = X + draw
            index = len(rows_all) + len(rows)
            if index in bad:
                off = rng.normal(size=3)
                tip = tip + mistouch_distance * off / np.linalg.norm(off)
            if few_joints:
                row = _reachable_rows(robot, truth, tip, a_ref, T_ref[:3, :3], rng, max_tilt)
            else:
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R, tip - R @ p
                q = solve_ik(robot, truth.model, T, q_ref)
                row = None if q is None else angles_from_configurations(robot, q)[0]
            if row is not None:
                rows.append(row)
                if index in bad:
                    mistouched.append(index)
        best = max(best, len(rows))
        if len(rows) < orientations:
            mistouched = [i for i in mistouched if i < len(rows_all)]
            continue
        label = f"p{len(chosen)}"
        chosen.append(X)
        rows_all.extend(rows)
        labels.extend([label] * orientations)
    angles = np.array(rows_all)
    angles = angles + rng.normal(0.0, encoder_sigma, angles.shape) * ~robot.prismatic
    ds = Dataset.from_arrays(angles, labels)
    return Session(ds, truth, np.array(chosen), np.array(sorted(set(mistouched)), dtype=int))


def all_distances(session: Session) -> list[Distance]:
    """True distances between every pair of the session's fixed points."""
    labels, X = session.dataset.labels, session.points
    return [
        Distance(labels[i], labels[j], float(np.linalg.norm(X[i] - X[j])))
        for i in range(len(labels))
        for j in range(i + 1, len(labels))
    ]


def aligned_error(estimate: np.ndarray, truth: np.ndarray, similarity: bool = False) -> np.ndarray:
    """Per-point distance [m] between ``estimate`` and ``truth`` (N, 3) after the best rigid
    (or, with ``similarity``, rigid + uniform scale) alignment of the estimate onto the truth."""
    from scipy.spatial.transform import Rotation  # here: scipy.spatial costs 0.4 s to import

    ce, ct = estimate.mean(axis=0), truth.mean(axis=0)
    E, T = estimate - ce, truth - ct
    rot, _ = Rotation.align_vectors(T, E)
    E_rot = rot.apply(E)
    s = float(np.sum(E_rot * T) / np.sum(E_rot * E_rot)) if similarity else 1.0
    return np.linalg.norm(s * E_rot - T, axis=1)


def dh_tips(chain: dh.DHChain, params: np.ndarray, tcp: np.ndarray):
    """Tip function angles (N, n) → tips (N, 3) [m, base frame] of a DH model with tip ``tcp``."""

    def tips(angles):
        T = dh.forward_kinematics(chain, params, angles)
        return T[:, :3, :3] @ tcp + T[:, :3, 3]

    return tips


def held_out_error(robot: Robot, estimate, truth: TrueRobot, rng: np.random.Generator, count: int = 500, similarity: bool = False) -> dict:
    """RMS and max tip error [m] of a model against the truth over random configurations,
    after aligning away the unobservable base frame (and scale with ``similarity``).

    ``estimate`` maps chain angles (N, n) to tips (N, 3), e.g. :func:`dh_tips`.
    """
    angles = robot.random_angles(rng, count)
    err = aligned_error(estimate(angles), truth.tips(robot, angles), similarity)
    return {"rms": float(np.sqrt(np.mean(err**2))), "max": float(err.max())}


def truth_parameters(robot: Robot, truth: TrueRobot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The true arm in urdfcal's parametrisation (held parameters at nominal), and its tip.

    Found by calibrating a large noise-free session of the true arm, which reproduces it to
    within numerical precision (up to the unobservable base frame).
    """
    from ..fit.calibration import Prior, calibrate

    session = simulate_session(robot, rng, points=6, orientations=12, touch_sigma=0.0, encoder_sigma=0.0, truth=truth)
    session.dataset = session.dataset.with_distances(all_distances(session)[:1])
    result = calibrate(robot, session.dataset, prior=Prior(enabled=False))
    return result.model.params, result.model.tcp
