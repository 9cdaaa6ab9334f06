"""Rehearsing a plan without a robot: an imaginary operator records a planned session on a
simulated true arm (the ``sim`` source of ``urdfcal record``, and ``simulate --plan``).

The true arm is the nominal one perturbed (:func:`urdfcal.design.simulate.perturb`); its tool tip
is the plan's (the pivot fit of the planned rows at nominal) off by ``tcp_sigma`` per axis; the
fixture's points are where the plan put them. For each planned row, in order, the operator

1. seats the tip on the row's point (touch noise ``touch_sigma`` per axis) in the planned
   orientation turned by a random *wander* (``wander`` [rad] per axis), solved by inverse
   kinematics on the true arm from the planned configuration (where a planned row lies so near a
   singularity that the true arm cannot take its orientation, the tip alone is seated and the
   orientation is what the arm ends up in);
2. moves there from the previous pose along a minimum-jerk path (peak joint speed
   ``move_speed``), overshoots and *settles* (a decaying 4 Hz oscillation of ``settle_amplitude``
   [rad], time constant 0.1 s), holds still for ``hold_s`` and moves on.

The joint stream (encoder jitter ``encoder_sigma`` on every sample, ``rate_hz``) is what a
recording would show; the held angles plus one encoder-noise draw are what a careful operator
would have written down by hand (the same poses).

Arrays in, dataclasses out; angles in rad (m for prismatic joints), lengths in m, base frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import CalibrationError
from ..fit.pivot import pivot_tcp
from ..model.robot import Robot
from ..session.data import Dataset
from .recording import min_jerk
from .simulate import Session, TrueRobot, angles_from_configurations, perturb, solve_ik, solve_position_ik

WANDER = float(np.deg2rad(2.0))
"""rad per axis: how far the operator's orientation strays from the planned one."""

SETTLE_HZ = 4.0
SETTLE_TAU = 0.1  # s


@dataclass(frozen=True)
class PlanTargets:
    """A plan's rows as targets: ``angles`` (N, n), ``labels`` (N,), ``group`` (N,) into
    ``names`` (G,), ``T`` (N, 4, 4) nominal tool poses, ``tcp`` (3,) [m, tool frame] and
    ``points`` (G, 3) [m, base frame] from the pivot fit of the planned rows at nominal."""

    angles: np.ndarray
    labels: list[str]
    group: np.ndarray
    names: list[str]
    T: np.ndarray
    tcp: np.ndarray
    points: np.ndarray

    @staticmethod
    def of(robot: Robot, plan: Dataset) -> "PlanTargets":
        T = robot.frame_poses(plan.angles)
        tcp, points, _ = pivot_tcp(T, plan.group, plan.n_points)
        return PlanTargets(plan.angles, [plan.labels[g] for g in plan.group], plan.group, list(plan.labels), T,
                           tcp, points)

    @property
    def n_rows(self) -> int:
        return len(self.angles)

    def tips(self, T: np.ndarray) -> np.ndarray:
        """Nominal tips (N, 3) [m] of tool poses (N, 4, 4) with the plan's TCP."""
        return T[:, :3, :3] @ self.tcp + T[:, :3, 3]

    def describe(self, row: int) -> str:
        """'p1 orientation 3/8: tilt 30° about +x, spin +45°': the planned row in words (tilt of
        the tool's z axis from −z of the base frame, about which horizontal axis; spin of the
        tool's x axis about the vertical)."""
        g = self.group[row]
        rows = np.flatnonzero(self.group == g)
        k = int(np.searchsorted(rows, row)) + 1
        R = self.T[row, :3, :3]
        z = R[:, 2]
        down = np.array([0.0, 0.0, -1.0])
        tilt = float(np.degrees(np.arccos(np.clip(z @ down, -1.0, 1.0))))
        axis = np.cross(down, z)
        if np.linalg.norm(axis) > 1e-9 and tilt >= 1.0:
            az = float(np.degrees(np.arctan2(axis[1], axis[0])))
            names = {0: "+x", 90: "+y", 180: "-x", -180: "-x", -90: "-y"}
            near = min(names, key=lambda a: abs(a - az))
            about = names[near] if abs(near - az) <= 10 else f"the axis {az:+.0f}° from +x"
            words = f"tilt {tilt:.0f}° about {about}"
        else:
            words = "tool straight down"
        spin = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
        return f"{self.names[g]} orientation {k}/{len(rows)}: {words}, spin {spin:+.0f}°"


@dataclass(frozen=True)
class Rehearsal:
    """The imaginary operator's session: ``session`` (the hand-written rows: held angles plus one
    encoder-noise draw, labelled as planned; its truth and points), ``held`` (N, n) the exact
    held angles, and the joint stream ``times`` (T,) [s], ``values`` (T, n) with ``holds`` (N, 2)
    the time span each row is held still (after settling) [s]."""

    session: Session
    held: np.ndarray
    times: np.ndarray
    values: np.ndarray
    holds: np.ndarray


def seat_ik(robot: Robot, model: pin.Model, T_base_target: np.ndarray, q0: np.ndarray, iterations: int = 100):
    """Pose IK of the tool frame from ``q0`` next to the solution (a planned configuration, the
    target off by millimetres): :func:`~urdfcal.design.simulate.solve_ik` with a damping that grows
    near a singularity and steps of at most 0.2 rad (plain Gauss-Newton jumps away at a wrist
    singularity). Returns q within the joint limits, or None."""
    return solve_ik(robot, model, T_base_target, q0, iterations, damping=1e-8, damping_per_error=1e-3, max_step=0.2,
                    tol=1e-11)


def seat_rows(robot: Robot, targets: PlanTargets, truth: TrueRobot, rng: np.random.Generator,
              touch_sigma: float = 1e-4, wander: float = WANDER) -> np.ndarray:
    """Held angles (N, n) on the true arm, one per planned row (see the module docstring).

    Raises:
        CalibrationError: a planned row the true arm cannot reach (even without wander).
    """
    out = np.empty_like(targets.angles)
    for r in range(targets.n_rows):
        q0 = robot.configurations(targets.angles[r])[0]
        X = targets.points[targets.group[r]]
        R_plan = targets.T[r, :3, :3]
        q = None
        for scale in (1.0, 0.5, 0.0):  # less wander if the wandered pose is out of reach
            R = pin.exp3(rng.normal(0.0, wander * scale, 3)) @ R_plan
            tip = X + rng.normal(0.0, touch_sigma, 3)
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, tip - R @ truth.tcp
            q = seat_ik(robot, truth.model, T, q0)
            if q is not None:
                break
        if q is None:  # near a singularity the planned orientation is out of reach: seat the tip, keep the rest
            q = solve_position_ik(robot, truth.model, X + rng.normal(0.0, touch_sigma, 3), truth.tcp, q0)
        if q is None:
            raise CalibrationError(f"planned row {r + 1} ({targets.describe(r)}): the simulated true arm cannot "
                                   "reach it within its joint limits")
        out[r] = angles_from_configurations(robot, q)[0]
    return out


def operator_stream(held: np.ndarray, rng: np.random.Generator, rate_hz: float = 100.0, hold_s=(1.0, 1.6),
                    move_speed: float = 1.0, min_move_s: float = 0.5, settle_amplitude: float = 2e-3,
                    settle_s: float = 0.4, encoder_sigma: float = 20e-6, prismatic: np.ndarray | None = None):
    """(times (T,), values (T, n), holds (N, 2)): the joint stream of visiting ``held`` in order,
    starting from a pose 0.2 rad off the first (see the module docstring)."""
    held = np.asarray(held, dtype=float)
    N, n = held.shape
    dt = 1.0 / rate_hz
    pieces: list[np.ndarray] = []
    spans = np.zeros((N, 2))
    t = 0.0
    current = held[0] + 0.2 * np.sign(rng.normal(size=n))
    for r in range(N):
        b = held[r]
        span = float(np.abs(b - current).max())
        duration = max(min_move_s, 1.875 * span / move_speed)
        k = max(int(round(duration * rate_hz)), 1)
        s = (np.arange(1, k + 1) / (k + 1))[:, None]
        pos, _ = min_jerk(s)
        pieces.append(current + (b - current) * pos)
        t += k * dt
        m = int(round(settle_s * rate_hz))
        tau = np.arange(m)[:, None] * dt
        direction = np.asarray(rng.normal(size=n), dtype=float)
        direction /= np.linalg.norm(direction)
        pieces.append(b + settle_amplitude * direction * np.exp(-tau / SETTLE_TAU) * np.cos(2 * np.pi * SETTLE_HZ * tau))
        t += m * dt
        h = int(round(rng.uniform(*hold_s) * rate_hz))
        pieces.append(np.tile(b, (h, 1)))
        spans[r] = (t, t + (h - 1) * dt)
        t += h * dt
        current = b
    # a last move away, so the last hold ends as the others do
    k = int(round(min_move_s * rate_hz))
    s = (np.arange(1, k + 1) / (k + 1))[:, None]
    pieces.append(current + 0.2 * min_jerk(s)[0])
    values = np.concatenate(pieces)
    noise = rng.normal(0.0, encoder_sigma, values.shape)
    if prismatic is not None:
        noise[:, np.asarray(prismatic, dtype=bool)] = 0.0
    return np.arange(len(values)) * dt, values + noise, spans


def rehearse(robot: Robot, plan: Dataset, rng: np.random.Generator, touch_sigma: float = 1e-4,
             encoder_sigma: float = 20e-6, error_scale: float = 1.0, tcp_sigma: float = 1e-3,
             wander: float = WANDER, rate_hz: float = 100.0) -> Rehearsal:
    """The imaginary operator records ``plan`` on a simulated true arm (module docstring)."""
    targets = PlanTargets.of(robot, plan)
    truth = perturb(robot, rng, error_scale, tcp=targets.tcp + rng.normal(0.0, tcp_sigma, 3))
    held = seat_rows(robot, targets, truth, rng, touch_sigma, wander)
    written = held + rng.normal(0.0, encoder_sigma, held.shape) * ~robot.prismatic
    times, values, spans = operator_stream(held, rng, rate_hz=rate_hz, encoder_sigma=encoder_sigma,
                                           prismatic=robot.prismatic)
    ds = Dataset.from_arrays(written, targets.labels)
    session = Session(ds, truth, targets.points.copy(), np.zeros(0, dtype=int))
    return Rehearsal(session, held, times, values, spans)


def restream(rehearsal: Rehearsal, rows: np.ndarray, rng: np.random.Generator, rate_hz: float = 100.0,
             encoder_sigma: float = 20e-6) -> Rehearsal:
    """The same rehearsal with a new joint stream visiting only the planned ``rows`` (in the
    given order), e.g. those a resumed recording still lacks; ``holds`` stays indexed by planned
    row (nan for rows not visited)."""
    rows = np.asarray(rows, dtype=int)
    spans = np.full((len(rehearsal.held), 2), np.nan)
    if not len(rows):
        return Rehearsal(rehearsal.session, rehearsal.held, np.zeros(0), np.zeros((0, rehearsal.held.shape[1])), spans)
    times, values, sub = operator_stream(rehearsal.held[rows], rng, rate_hz=rate_hz, encoder_sigma=encoder_sigma)
    spans[rows] = sub
    return Rehearsal(rehearsal.session, rehearsal.held, times, values, spans)


class SimSource:
    """The ``sim`` source of ``urdfcal record``: the rehearsal's joint stream as
    :class:`~urdfcal.session.live.JointMessage` s, paced at ``speed`` x real time (0: as fast as
    they can be consumed). :attr:`emitted` holds, per sample, the wall-clock time it was handed
    out (``time.perf_counter``), for latency measurements."""

    def __init__(self, rehearsal: Rehearsal, joint_names: list[str], speed: float = 0.0):
        self.rehearsal, self.names, self.speed = rehearsal, tuple(joint_names), float(speed)
        self.name = "sim"
        self.emitted = np.full(len(rehearsal.times), np.nan)

    def messages(self):
        import time

        from ..session.live import JointMessage

        start = time.perf_counter()
        for k, (t, q) in enumerate(zip(self.rehearsal.times, self.rehearsal.values)):
            if self.speed > 0:
                delay = start + t / self.speed - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            self.emitted[k] = time.perf_counter()
            yield JointMessage(self.names, q, float(t), f"sim sample {k + 1}")
