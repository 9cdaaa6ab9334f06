"""A planned session for the operator at a UR teach pendant: joint angles in degrees as the
pendant shows them, each turn said in words, and a URScript program to the hover poses.

- **Unwinding.** A revolute joint at q and at q ± 2π is the same pose; the plan's rows are
  whatever branch the inverse kinematics found (6.1 rad where the pendant shows −10°). Here each
  point's rows are put on the turns, within the joint limits, along which no joint turns more
  than 180° between consecutive poses (where the limits allow; else it is said), with the least
  turning, the first pose nearest 0.
- **Order.** A point's poses are listed from the plan's first one in an order along which every
  joint fits its limits turning at most 180° between poses (nearest neighbour, then swaps):
  ``record`` labels a hold by its nearest planned point, so the order within a point is free; a
  UR joint's ±360° can otherwise force a turn the long way round.
- **Tilt and spin in words.** The tool's tilt is the angle between its z axis (flange → tip) and
  −z of the base frame; the flange leans toward the horizontal direction opposite the tip's
  offset, said as a direction of the base frame (+x, +x+y, …) and its azimuth. The spin is the
  turn about the tool axis from the point's first pose, after taking the tilt out (clockwise or
  counter-clockwise seen from above the base).
- **Hover poses.** For each point, the point's first pose backed off along the tool axis by
  ``hover`` [m] (the tip above the point, the same orientation), by inverse kinematics from that
  pose; the URScript program moves there with ``movej`` (joint angles, so it does not depend on
  the TCP set on the controller) at low speed, then waits in freedrive for the operator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.robot import Robot
from .plan import pose_at

TWO_PI = 2.0 * np.pi


def unwind(robot: Robot, angles: np.ndarray, labels: list[str]) -> np.ndarray:
    """The rows (N, n) [rad] with each revolute joint moved by whole turns (within the limits) so
    that, along each point's rows in order, no joint turns more than 180° from one row to the next
    where the limits allow it (a UR joint's ±360° can force a first row off its nearest-0 turn),
    then with the least total turning, then with the first row nearest 0 (a shortest-path choice
    over the few turns each value has within the limits, per joint and point)."""
    lo, hi = robot.joint_limits()
    out = np.array(angles, dtype=float)
    for label in dict.fromkeys(labels):
        rows = [i for i, lab in enumerate(labels) if lab == label]
        for k, kind in enumerate(robot.joint_types):
            if kind != "prismatic":
                out[rows, k] = _turns_path(out[rows, k], lo[k], hi[k])
    return out


LONG_WAY = 1e3
"""Cost [rad] added to a joint change beyond π: any path without one beats every path with one."""


def _turns_path(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Each value moved by whole turns within [lo, hi] (kept as it is if no turn fits, the value
    itself included), minimising Σ (change + LONG_WAY if change > π) + 1e-3·|first|."""
    options = []
    for v in values:
        c = v + TWO_PI * np.arange(-3, 4)
        c = c[(c >= lo - 1e-12) & (c <= hi + 1e-12)]
        options.append(c if len(c) else np.array([v]))
    cost = 1e-3 * np.abs(options[0])
    back: list[np.ndarray] = []
    for prev, cur in zip(options[:-1], options[1:]):
        step = np.abs(cur[:, None] - prev[None, :])
        total = cost[None, :] + step + LONG_WAY * (step > np.pi + 1e-12)
        back.append(np.argmin(total, axis=1))
        cost = total.min(axis=1)
    pick = [int(np.argmin(cost))]
    for b in reversed(back):
        pick.append(int(b[pick[-1]]))
    pick.reverse()
    return np.array([options[i][j] for i, j in enumerate(pick)])


def _order_cost(rows: np.ndarray, revolute: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """(how far the rows (m, n), visited in order, miss fitting the limits [rad], largest change
    [rad]): each step taken the shorter way round (≤ π per revolute joint), the order fits when
    for every joint a turn of the first value puts the whole excursion within [lo, hi]."""
    d = np.diff(rows, axis=0)
    d[:, revolute] = (d[:, revolute] + np.pi) % TWO_PI - np.pi
    path = np.vstack([np.zeros(rows.shape[1]), np.cumsum(d, axis=0)])
    a = lo - path.min(axis=0) - rows[0]  # the first value's turn 2πk must lie in [a, b]
    b = hi - path.max(axis=0) - rows[0]
    k = TWO_PI * np.arange(-3, 4)[:, None]
    miss = (np.maximum(a - k, 0.0) + np.maximum(k - b, 0.0)).min(axis=0)
    return float(np.where(revolute & np.isfinite(miss), miss, 0.0).sum()), float(np.abs(d).max()) if len(d) else 0.0


def visiting_order(robot: Robot, angles: np.ndarray, labels: list[str], swaps: int = 3000) -> list[int]:
    """Row indices, point by point (in order of first appearance), each point's rows from its
    first one (the hover pose's) in an order along which no joint needs to turn more than 180°
    between consecutive poses within its limits, with the smallest largest change: nearest
    neighbour first (each joint the shorter way round), then pairwise swaps that lower
    (excess over the limits, largest change) — a fixed, seeded search. A plan's rows of a point
    are a set (``record`` labels a hold by its nearest planned point), so the operator may take
    them in this order."""
    lo, hi = robot.joint_limits()
    revolute = np.array([t != "prismatic" for t in robot.joint_types])
    rng = np.random.default_rng(0)
    order: list[int] = []
    for label in dict.fromkeys(labels):
        rest = [i for i, lab in enumerate(labels) if lab == label]
        walk = [rest.pop(0)]
        while rest:
            d = angles[rest] - angles[walk[-1]]
            d[:, revolute] = (d[:, revolute] + np.pi) % TWO_PI - np.pi
            walk.append(rest.pop(int(np.argmin(np.abs(d).max(axis=1)))))
        best = _order_cost(angles[walk], revolute, lo, hi)
        if len(walk) > 2:
            idle = 0
            for _ in range(swaps):
                i, j = rng.integers(1, len(walk), 2)
                if i == j:
                    continue
                walk[i], walk[j] = walk[j], walk[i]
                cost = _order_cost(angles[walk], revolute, lo, hi)
                if cost < best:
                    best, idle = cost, 0
                else:
                    walk[i], walk[j] = walk[j], walk[i]
                    idle += 1
                    if idle > 300 and best[0] == 0.0:
                        break
        order += walk
    return order


def arrange(robot: Robot, angles: np.ndarray, labels: list[str]) -> tuple[list[int], np.ndarray, list[str]]:
    """(visiting order, its rows unwound (N, n) [rad], their labels): what the sheet lists."""
    order = visiting_order(robot, angles, labels)
    ordered_labels = [labels[i] for i in order]
    return order, unwind(robot, np.asarray(angles)[order], ordered_labels), ordered_labels


def largest_jumps(angles: np.ndarray, labels: list[str]) -> np.ndarray:
    """(N,) largest joint change [rad] of each row from the previous row of its point (0 for a first row)."""
    jumps = np.zeros(len(angles))
    previous: dict[str, np.ndarray] = {}
    for i, label in enumerate(labels):
        if label in previous:
            jumps[i] = float(np.abs(angles[i] - previous[label]).max())
        previous[label] = angles[i]
    return jumps


DIRECTIONS = ("+x", "+x+y", "+y", "-x+y", "-x", "-x-y", "-y", "+x-y")


def _direction(azimuth: float) -> str:
    return DIRECTIONS[int(np.round(azimuth / (np.pi / 4))) % 8]


def tilt_and_spin(R: np.ndarray) -> tuple[float, float, float]:
    """(tilt [rad], lean azimuth [rad] of the flange in the base xy plane, spin [rad]) of a tool
    orientation R_base_tool (3, 3); the spin is that of ``plan.tool_down`` after the tilt is taken out."""
    z = R[:, 2]
    tilt = float(np.arccos(np.clip(-z[2], -1.0, 1.0)))
    lean = float(np.arctan2(-z[1], -z[0])) if np.hypot(z[0], z[1]) > 1e-12 else 0.0
    axis = np.cross(z, [0.0, 0.0, -1.0])
    s = float(np.linalg.norm(axis))
    untilt = pin.exp3(axis / s * np.arctan2(s, -z[2])) if s > 1e-12 else np.eye(3)
    R0 = untilt @ R
    spin = float(np.arctan2(-R0[1, 0], R0[0, 0]))
    return tilt, lean, spin


def _wrap(a: float) -> float:
    return float((a + np.pi) % TWO_PI - np.pi)


def describe(R: np.ndarray, R_first: np.ndarray, base: str) -> str:
    """The tilt and spin of a pose in words (relative spin to the point's first pose ``R_first``)."""
    tilt, lean, spin = tilt_and_spin(R)
    words = "tool straight down" if np.rad2deg(tilt) < 0.5 else (
        f"tilt {np.rad2deg(tilt):.0f} deg, the flange leaning toward {_direction(lean)} of {base} "
        f"(azimuth {np.rad2deg(lean):.0f} deg)")
    turn = np.rad2deg(_wrap(spin - tilt_and_spin(R_first)[2]))
    if abs(turn) < 0.5:
        return words + "; no spin from the point's first pose"
    sense = "clockwise" if turn > 0 else "counter-clockwise"
    return words + f"; turned {abs(turn):.0f} deg {sense} about the tool axis (seen from above) from the point's first pose"


@dataclass(frozen=True)
class Hover:
    """A hover pose: ``angles`` (n,) [rad] with the tip ``height`` [m] back along the tool axis
    from ``point`` (3,) [m, base], in the orientation of the point's first pose; None if unreachable."""

    label: str
    point: np.ndarray
    angles: np.ndarray | None
    height: float


def hover_poses(robot: Robot, angles: np.ndarray, labels: list[str], points: np.ndarray, tcp: np.ndarray,
                height: float) -> list[Hover]:
    """One hover pose per point (in label order p0, p1, …), above the sheet's first pose of the
    point (:func:`arrange`), each joint on the turn nearest that pose's."""
    _, rows, ordered = arrange(robot, angles, labels)
    lo, hi = robot.joint_limits()
    out = []
    for g, X in enumerate(points):
        label = f"p{g}"
        first = rows[ordered.index(label)]  # the sheet's first pose of the point, on its turns
        R = robot.frame_poses(first[None])[0][:3, :3]
        a = pose_at(robot, robot.model, X - height * R[:, 2], tcp, R, [robot.configurations(first[None])[0]], margin=0.0)
        if a is not None:  # each joint on its turn nearest the first pose's
            for k, kind in enumerate(robot.joint_types):
                if kind != "prismatic":
                    c = a[k] + TWO_PI * np.arange(-3, 4)
                    c = c[(c >= lo[k] - 1e-12) & (c <= hi[k] + 1e-12)]
                    a[k] = c[np.argmin(np.abs(c - first[k]))] if len(c) else a[k]
        out.append(Hover(label, np.asarray(X, dtype=float), a, height))
    return out


def sheet(robot: Robot, angles: np.ndarray, labels: list[str], points: np.ndarray, tcp: np.ndarray,
          hovers: list[Hover] | None = None) -> str:
    """The pendant sheet: per point, its rows in visiting order (:func:`visiting_order`), in degrees
    (unwound: see :func:`unwind`) with the
    tilt and spin in words, the largest joint change from the previous pose, and the radians."""
    _, rows, labels = arrange(robot, angles, labels)
    jumps = largest_jumps(rows, labels)
    poses = robot.frame_poses(rows)
    deg = np.rad2deg(rows)
    prismatic = robot.prismatic
    names = robot.joint_names
    out = [f"# urdfcal plan for the teach pendant: {robot.name}, {len(rows)} poses on {len(points)} points",
           f"# joint angles in degrees as the pendant shows them ({', '.join(names)}); each joint on the turn that",
           "# keeps it within 180 deg of the previous pose of its point, within its limits; the tilt is the tool axis's angle",
           f"# from straight down (-z of {robot.base_frame}); the spin is the turn about the tool axis from the",
           f"# point's first pose; tool tip {' '.join(f'{v:g}' for v in tcp)} m in {robot.tool_frame}", ""]
    hover_of = {h.label: h for h in hovers or []}
    for g, X in enumerate(points):
        label = f"p{g}"
        members = [i for i, lab in enumerate(labels) if lab == label]
        out.append(f"== {label}: point {X[0]:.4f} {X[1]:.4f} {X[2]:.4f} m ({robot.base_frame}), {len(members)} poses")
        h = hover_of.get(label)
        if h is not None:
            where = ("unreachable" if h.angles is None else
                     "  ".join(f"{v:8.2f}" for v in np.rad2deg(h.angles)))
            out.append(f"   hover ({h.height * 1e3:.0f} mm above, along the tool axis of pose 1): {where}")
        R_first = poses[members[0]][:3, :3]
        for n, i in enumerate(members, start=1):
            cells = "  ".join(f"{v * 1e3:8.1f}mm" if prismatic[k] else f"{v:8.2f}" for k, v in enumerate(deg[i]))
            change = "" if n == 1 else f"  (largest joint change {np.rad2deg(jumps[i]):.0f} deg)"
            if jumps[i] > np.pi + 1e-9:
                change += " (the long way round: the joint limits allow no nearer turn)"
            out.append(f"   {label}.{n}  {cells}{change}")
            out.append(f"         {describe(poses[i][:3, :3], R_first, robot.base_frame)}")
            out.append(f"         rad: {' '.join(repr(round(float(v), 6)) for v in rows[i])}")
        out.append("")
    return "\n".join(out)


def urscript(robot: Robot, hovers: list[Hover], speed: float = 0.25, acceleration: float = 0.5) -> str:
    """A URScript program visiting each reachable hover pose with ``movej`` (joint speed
    ``speed`` [rad/s], acceleration [rad/s²]), then in freedrive until the operator continues."""
    lines = [f"# urdfcal: hover poses of a planned pivot session, {robot.name}",
             "# each movej is a pose above a fixture point; guide the tip onto the point in freedrive, record the",
             "# poses of that point, then press Continue",
             "def urdfcal_hover():"]
    for h in hovers:
        if h.angles is None:
            lines.append(f"  # {h.label}: no reachable hover pose {h.height * 1e3:.0f} mm above it; go there by hand")
            continue
        q = ", ".join(repr(round(float(v), 9)) for v in h.angles)
        lines += [f"  # {h.label}: tip {h.height * 1e3:.0f} mm above the point "
                  f"{' '.join(f'{v:.4f}' for v in h.point)} m along the tool axis",
                  f"  movej([{q}], a={acceleration!r}, v={speed!r})",
                  "  freedrive_mode()",
                  f'  popup("{h.label}: guide the tip onto the point and record its poses; then Continue", '
                  '"urdfcal", False, False, blocking=True)',
                  "  end_freedrive_mode()"]
    lines += ["end", "urdfcal_hover()", ""]
    return "\n".join(lines)
