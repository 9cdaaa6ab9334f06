"""Checks of a calibration: simulated ones (a known truth, drifted or with a new tool), and a
planned one.

A check session touches one point in a few orientations (:mod:`urdfcal.fit.check` tests it).
For the measured rates, a check is simulated on the calibration's *true* arm: unchanged, with one
joint re-zeroed (:func:`rezeroed`: at reading q the joint is at q + δ), or with a new tool
(:func:`with_tool`), at a new point or re-touching a calibrated one (:func:`simulate_check`).

The planner (:func:`plan_check`) draws a pool of orientations that put the nominal tip on one
point with the tool within a tilt of −z (the candidates of :mod:`urdfcal.design.plan`), and picks
rows greedily so that the check's smallest detectable zero change (:func:`urdfcal.fit.check.sensitivity`)
is as small as it can be for the joint that is seen worst.

Lengths in m, angles in rad; points in the base frame, the tip in the tool frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import UrdfcalError
from ..fit import check
from ..model.robot import Robot, joint_axes_local
from ..session.data import Dataset
from .plan import MIN_HEIGHT, Noise, candidate_pool, seeds_at
from .simulate import TrueRobot, angles_from_configurations, simulate_session, solve_ik, tilted_about


def rezeroed(robot: Robot, truth: TrueRobot, joint: int, delta: float) -> TrueRobot:
    """``truth`` with chain joint ``joint``'s zero changed: at reading q it is at q + ``delta``
    [rad, or m for a prismatic joint] (an encoder re-homed, a joint replaced)."""
    model = truth.model.copy()
    jid = robot.joint_ids[joint]
    axis = joint_axes_local(robot)[joint]
    turn = (pin.SE3(np.eye(3), axis * delta) if robot.joint_types[joint] == "prismatic"
            else pin.SE3(pin.exp3(axis * delta), np.zeros(3)))
    model.jointPlacements[jid] = model.jointPlacements[jid] * turn
    return TrueRobot(model, truth.tcp.copy(), dict(truth.errors))


def with_tool(truth: TrueRobot, tcp: np.ndarray) -> TrueRobot:
    """``truth`` holding another tool: its tip at ``tcp`` [m, tool frame]."""
    return TrueRobot(truth.model, np.asarray(tcp, dtype=float), truth.errors)


def tool_change(rng: np.random.Generator, low: float = 0.02, high: float = 0.04) -> np.ndarray:
    """A random tip change (3,) [m]: a uniform direction, a length uniform in [low, high]."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * rng.uniform(low, high)


def simulate_check(robot: Robot, truth: TrueRobot, rng: np.random.Generator, orientations: int = 8,
                   point: np.ndarray | None = None, reference: np.ndarray | None = None, label: str = "c0",
                   touch_sigma: float = 1e-4, encoder_sigma: float = 20e-6,
                   max_tilt: float = np.deg2rad(40.0), max_spin: float = np.deg2rad(90.0)) -> Dataset:
    """A check session of the true arm: ``orientations`` touches of one point, labelled ``label``.

    Without ``point``, a new reachable point (:func:`urdfcal.design.simulate.simulate_session`);
    with it (true position [m, base frame]), orientations about the tool pose of the true arm at
    chain angles ``reference`` (n,) (a calibration sample at that point), reached by inverse
    kinematics of the true arm (arms of 6 or more joints). Touch noise [m per axis] on the tip,
    encoder noise [rad] on the readings.

    Raises:
        UrdfcalError: the point cannot be reached in that many orientations.
    """
    if point is None:
        ds = simulate_session(robot, rng, points=1, orientations=orientations, touch_sigma=touch_sigma,
                              encoder_sigma=encoder_sigma, truth=truth, max_tilt=max_tilt, max_spin=max_spin).dataset
        return Dataset.from_arrays(ds.angles, [label] * len(ds.angles))
    if reference is None:
        raise UrdfcalError("simulate_check: a known point needs the reference angles of a sample at it")
    T_ref = truth.tool_poses(robot, np.asarray(reference)[None])[0]
    q_ref = robot.configurations(reference)[0]
    rows: list[np.ndarray] = []
    for _ in range(20 * orientations):
        R = tilted_about(T_ref[:3, :3], rng, max_tilt, max_spin)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = point + rng.normal(0.0, touch_sigma, 3) - R @ truth.tcp
        q = solve_ik(robot, truth.model, T, q_ref)
        if q is not None:
            rows.append(angles_from_configurations(robot, q)[0])
        if len(rows) == orientations:
            break
    if len(rows) < orientations:
        raise UrdfcalError(f"the point {np.round(point, 4)} was reached in {len(rows)} of {orientations} orientations")
    angles = np.array(rows) + rng.normal(0.0, encoder_sigma, (orientations, robot.n_joints)) * ~robot.prismatic
    return Dataset.from_arrays(angles, [label] * orientations)


def simulate_planned_check(robot: Robot, truth: TrueRobot, rng: np.random.Generator, plan: Dataset,
                           touch_sigma: float = 1e-4, encoder_sigma: float = 20e-6) -> Dataset:
    """What an operator records for a planned check (:func:`plan_check`) on the true arm: each
    planned orientation seated on the planned point by the true arm
    (:func:`urdfcal.design.rehearsal.seat_rows`), with touch [m] and encoder [rad] noise."""
    from .rehearsal import PlanTargets, seat_rows

    held = seat_rows(robot, PlanTargets.of(robot, plan), truth, rng, touch_sigma)
    written = held + rng.normal(0.0, encoder_sigma, held.shape) * ~robot.prismatic
    return Dataset.from_arrays(written, [plan.labels[g] for g in plan.group])


@dataclass(frozen=True)
class CheckPlan:
    """A planned check: chain ``angles`` (K, n) touching ``point`` [m, base frame]; the smallest
    zero change per joint it detects (``detectable`` (n,), rad or m; inf: invisible to a check
    at a new point), the same for a random pick of as many rows from the pool (``random``, the
    median over draws), the per-axis tip noise assumed ``sigma`` [m] and the pool's size."""

    angles: np.ndarray
    point: np.ndarray
    detectable: np.ndarray
    random: np.ndarray
    sigma: float
    pool: int

    def dataset(self, label: str = "c0") -> Dataset:
        return Dataset.from_arrays(self.angles, [label] * len(self.angles))


def detectable_drift(robot: Robot, rows: np.ndarray, tcp: np.ndarray, noise: check.CheckNoise, known: bool,
                     point: np.ndarray) -> np.ndarray:
    """Smallest zero change per joint (n,) [rad or m; inf: never seen] a check of chain angles
    ``rows`` (K, n) touching ``point`` with tip ``tcp`` detects with 95% power (nominal model;
    ``known``: the point's position known to the noise of 12 touches, as ``--point-from`` has it)."""
    T, axes, origins = check.chain_screws(robot, rows)
    cols = check.zero_columns(T, tcp, axes, origins, robot.prismatic)
    kp = [check.KnownPoint(0, point, noise.std / np.sqrt(12.0))] if known else []
    return check.sensitivity(T, np.zeros(len(rows), dtype=int), 1, cols, noise, kp)


def plan_check(robot: Robot, tcp: np.ndarray, rng: np.random.Generator, point: np.ndarray | None = None,
               orientations: int = 8, pool: int = 60, max_tilt: float = np.deg2rad(40.0),
               noise: Noise = Noise(), noise_dof: float = check.STATED_DOF, known: bool = False,
               collisions=None) -> CheckPlan:
    """Plan a check: ``orientations`` rows at ``point`` (or a reachable point above the base
    plane) picked greedily from a pool of ``pool`` feasible ones so that the worst-seen joint's
    smallest detectable zero change is smallest (``known``: the point's position is known, as
    with ``check --point-from``, which lets the first joint be seen; ``collisions``: a
    :class:`urdfcal.design.plan.CollisionChecker` the candidates must pass, or None).

    Raises:
        UrdfcalError: no point with at least ``orientations`` + 2 feasible orientations was found.
    """
    tcp = np.asarray(tcp, dtype=float)
    candidates = [np.asarray(point, dtype=float)] if point is not None else []
    if point is None:
        angles = robot.random_angles(rng, 400, margin=0.4)
        T = robot.frame_poses(angles)
        tips = T[:, :3, :3] @ tcp + T[:, :3, 3]
        tips = tips[tips[:, 2] >= MIN_HEIGHT]
        reach = np.linalg.norm(tips[:, :2], axis=1)
        order = np.argsort(np.abs(reach - np.median(reach)))  # mid-reach first: most orientations
        candidates = [tips[i] for i in order[:12]]
    found = None
    for X in candidates:
        seeds = seeds_at(robot, X, tcp, rng, tries=12)
        if not seeds:
            continue
        rows, _ = candidate_pool(robot, X, tcp, seeds, rng, max_tilt, pool, collisions)
        if len(rows) >= orientations + 2:
            found = (X, rows)
            break
    if found is None:
        where = "the given point" if point is not None else "any of 12 mid-reach points"
        raise UrdfcalError(f"plan --check: {where} cannot be touched in {orientations + 2} orientations within "
                           f"{np.rad2deg(max_tilt):.0f} deg of -z; give another --point or a larger --max-tilt-deg")
    X, rows = found
    T, axes, origins = check.chain_screws(robot, rows)
    sigma = noise.tip_sigma(check.zero_columns(T, tcp, axes, origins, robot.prismatic))  # ∂x/∂q: encoders' share
    cn = check.CheckNoise(sigma, noise_dof)

    def worst(idx: list[int]) -> float:
        d = detectable_drift(robot, rows[idx], tcp, cn, known, X)
        seen = d[np.isfinite(d)]
        return float(seen.max()) if len(seen) else np.inf

    # start from the three most different orientations (tool z axes farthest apart), then greedy
    z = T[:, :3, 2]
    first = [int(np.argmin(z @ z.mean(axis=0)))]
    while len(first) < 3:
        first.append(int(np.argmin(np.max(z @ z[first].T, axis=1))))
    picks = first
    while len(picks) < orientations:
        rest = [i for i in range(len(rows)) if i not in picks]
        scores = [worst(picks + [i]) for i in rest]
        picks.append(rest[int(np.argmin(scores))])
    detectable = detectable_drift(robot, rows[picks], tcp, cn, known, X)
    draws = [detectable_drift(robot, rows[rng.choice(len(rows), orientations, replace=False)], tcp, cn, known, X)
             for _ in range(20)]
    return CheckPlan(rows[picks], X, detectable, np.median(np.array(draws), axis=0), sigma, len(rows))
