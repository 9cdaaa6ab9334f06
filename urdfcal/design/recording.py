"""Simulated joint-state recordings of a pivot session (for tests and benchmarks).

A recording holds each pose of a session for a while, with encoder jitter on every sample, and
moves between consecutive holds along minimum-jerk paths (as a hand-guided or teach-pendant
motion). Arrays in and out; no files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Recording:
    """A simulated joint stream.

    Attributes:
        times: (T,) seconds from the start.
        values: (T, n) joint values [rad, or m] of the recorded joints.
        velocities: (T, n) their true (noise-free) velocities.
        holds: (H, 2) time span [s] during which each pose is held exactly (before jitter).
        pose: (H,) index of the held pose (into the ``angles`` given) of each hold; -1 for a pause
            that touches no point (a stop in transit).
    """

    times: np.ndarray
    values: np.ndarray
    velocities: np.ndarray
    holds: np.ndarray
    pose: np.ndarray


def min_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile 10s³ − 15s⁴ + 6s⁵ and its derivative, for s in [0, 1]."""
    return s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2


def simulate_recording(angles: np.ndarray, rng: np.random.Generator, rate_hz: float = 100.0,
                       hold_s=(1.0, 2.0), move_speed: float = 0.4, min_move_s: float = 0.8,
                       jitter: float = 20e-6, glitches: int = 0, pauses: int = 0,
                       extra: int = 0) -> Recording:
    """A recording that holds ``angles`` (H, n) in the given order.

    Args:
        rate_hz: sample rate.
        hold_s: (shortest, longest) hold [s], uniform.
        move_speed: peak joint speed of a move [rad/s]; a move lasts at least ``min_move_s``.
        jitter: encoder noise per sample [rad], normal.
        glitches: samples (inside holds) replaced by a value 0.05 rad off on one joint.
        pauses: moves that stop halfway for a hold that touches no point.
        extra: extra joints appended as columns (a gripper opening slowly, 0–0.04 m).
    """
    angles = np.asarray(angles, dtype=float)
    H, n = angles.shape
    dt = 1.0 / rate_hz
    pause_after = set(rng.choice(np.arange(H - 1), size=min(pauses, H - 1), replace=False).tolist()) if H > 1 else set()
    segments, holds, pose = [], [], []
    t = 0.0

    def hold(q, index):
        nonlocal t
        length = rng.uniform(*hold_s)
        k = int(round(length * rate_hz))
        segments.append((np.tile(q, (k, 1)), np.zeros((k, n))))
        holds.append((t, t + (k - 1) * dt))
        pose.append(index)
        t += k * dt

    def move(a, b):
        nonlocal t
        span = np.abs(b - a).max()
        duration = max(min_move_s, 1.875 * span / move_speed)
        k = int(round(duration * rate_hz))
        s = (np.arange(1, k + 1) / (k + 1))[:, None]
        pos, vel = min_jerk(s)
        segments.append((a + (b - a) * pos, (b - a) * vel / duration))
        t += k * dt

    for h in range(H):
        hold(angles[h], h)
        if h + 1 < H:
            if h in pause_after:
                mid = 0.5 * (angles[h] + angles[h + 1]) + rng.normal(0, 0.2, n)
                move(angles[h], mid)
                hold(mid, -1)
                move(mid, angles[h + 1])
            else:
                move(angles[h], angles[h + 1])
    values = np.concatenate([s[0] for s in segments])
    velocities = np.concatenate([s[1] for s in segments])
    T = len(values)
    times = np.arange(T) * dt
    values = values + rng.normal(0.0, jitter, values.shape)
    spans = np.array(holds)
    if glitches:
        inside = np.flatnonzero(np.any((times[:, None] >= spans[:, 0]) & (times[:, None] <= spans[:, 1]), axis=1))
        for k in rng.choice(inside, size=glitches, replace=False):
            values[k, rng.integers(n)] += 0.05
    if extra:
        gripper = 0.02 + 0.02 * np.sin(2 * np.pi * times / 37.0)[:, None] * np.ones(extra)
        values = np.hstack([values, gripper])
        velocities = np.hstack([velocities, np.zeros((T, extra))])
    return Recording(times, values, velocities, spans, np.array(pose))
