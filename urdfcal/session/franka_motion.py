"""Robot-assisted recording on a Franka arm: franky moves the arm to a hover pose above the next
fixture point, slowly and only after the operator confirms; the operator then guides the tip the
last centimetres by hand (the arm's guiding mode, all six directions free) and the sample is
taken as a hand-guided one.

Safety: every move is a joint-space move (franky's ``JointMotion``) at ``speed`` times the arm's
limits (default 0.1), refused before it starts unless the target has seven finite angles inside
the joint limits and the operator answered yes; it runs asynchronously and is watched, so any
error the controller reports, a lost connection, or Ctrl-C stops the arm at once
(``Robot.stop``) and ends the recording with one line (DataError); nothing moves afterwards
until the operator confirms again. The hover angles come from the plan (see
:func:`urdfcal.design.pendant.hover_poses`).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..errors import DataError

SPEED = 0.1
"""Fraction of the arm's velocity, acceleration and jerk limits a hover move uses."""
MOVE_TIMEOUT = 120.0
"""[s] a hover move still running after this is stopped (at SPEED a move takes seconds)."""


class HoverMover:
    """Moves a franky ``Robot`` to hover poses (see the module docstring).

    Args:
        robot: a connected ``franky.Robot`` (the record loop may read the same connection).
        lower, upper: (7,) joint limits [rad] the target must lie within.
        confirm: asks the operator a yes/no question (the CLI prompts on the terminal); True moves.
        speed: the relative dynamics factor of the moves, in (0, 0.3].
        name: the source, named in messages (``franka:HOST``).
    """

    def __init__(self, robot, lower: np.ndarray, upper: np.ndarray, confirm: Callable[[str], bool],
                 speed: float = SPEED, name: str = "franka"):
        import franky

        if not 0.0 < speed <= 0.3:
            raise DataError(f"hover speed {speed:g}: give a fraction of the arm's limits in (0, 0.3]")
        self._franky, self.robot = franky, robot
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.confirm, self.speed, self.name = confirm, speed, name

    def move_to(self, angles: np.ndarray, what: str) -> bool:
        """Move to ``angles`` (7,) [rad] after the operator confirms (``what`` names the pose);
        True when the arm got there, False when the operator declined. Any error stops the arm and
        raises a one-line DataError."""
        q = np.asarray(angles, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise DataError(f"{self.name}: hover pose for {what} is not seven finite joint angles; nothing moved")
        outside = np.flatnonzero((q < self.lower) | (q > self.upper))
        if len(outside):
            k = int(outside[0])
            raise DataError(f"{self.name}: hover pose for {what}: joint {k + 1} at {q[k]:.4f} rad is outside its limits "
                            f"[{self.lower[k]:.4f}, {self.upper[k]:.4f}]; nothing moved")
        if not self.confirm(f"move the arm to the hover pose of {what} at {self.speed * 100:.0f}% speed? "
                            "(keep the enabling device at hand) [y/N] "):
            return False
        franky = self._franky
        try:
            self.robot.relative_dynamics_factor = self.speed
            self.robot.move(franky.JointMotion(q.tolist()), asynchronous=True)
            deadline = time.monotonic() + MOVE_TIMEOUT
            while not self.robot.join_motion(0.05):  # (poll_motion can say "not moving" before the move starts)
                if time.monotonic() > deadline:
                    self._halt()
                    raise DataError(f"{self.name}: the move to the hover pose of {what} took over {MOVE_TIMEOUT:.0f} s; "
                                    "stopped the arm")
                time.sleep(0.01)
        except KeyboardInterrupt:
            self._halt()
            raise DataError(f"{self.name}: interrupted: stopped the arm on its way to the hover pose of {what}") from None
        except (franky.Exception, RuntimeError) as exc:
            self._halt()
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise DataError(f"{self.name}: the move to the hover pose of {what} failed ({first[:160]}); stopped the "
                            "arm: clear the error on the arm (or its Desk) and record again") from None
        return True

    def _halt(self) -> None:
        """Stop every motion; a connection already gone cannot move the arm either."""
        try:
            self.robot.stop()
        except (self._franky.Exception, RuntimeError):
            pass
