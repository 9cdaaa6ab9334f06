"""Live capture of a pivot session: each held pose (from :class:`urdfcal.session.holds.HoldTracker`)
becomes one labelled row, is screened at once, and the session so far is assessed.

Labels:

- with a plan (:class:`urdfcal.design.rehearsal.PlanTargets`), the planned point whose nominal tip
  (the plan's TCP) lies within ``tol`` of the hold's, and among that point's rows the planned one
  whose orientation is closest (a pose held twice is that row twice); a hold near no planned point is
  *off plan* (kept as a comment, not a row);
- without a plan, :func:`urdfcal.session.holds.label_sequential` over all holds so far, as
  ``import-stream`` has it; a hold it leaves out for now (a new point's first holds, fewer than
  ``min_poses``) is labelled as the next point, provisionally. :meth:`Capture.final_labels` is the
  labelling of the whole recording.

A row is flagged as a likely mis-seat when the screening of all rows so far
(:func:`urdfcal.fit.screen.screen_rows`, the test ``calibrate`` applies) flags it.

After each row, the one judge (:func:`urdfcal.fit.judge.judge_session`, what ``calibrate`` says)
judges the rows so far; its expected workspace error is kept per row for the live plot.

No I/O and no printing: the command writes the rows and prints the events.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import UrdfcalError
from ..fit.calibration import Prior
from ..fit.judge import Judged, judge_session
from ..fit.screen import screen_rows
from ..model.robot import Robot
from ..session import holds
from ..session.data import Dataset, Distance
from .plan import Noise
from .rehearsal import PlanTargets

JUDGE_MIN_ROWS = 3
"""The rows so far are judged once two points have this many each (a pivot fit needs three
orientations a point)."""

SCREEN_MIN_ROWS = 3
"""A point's rows are screened once it has this many (a pivot fit needs three)."""


@dataclass(frozen=True)
class Captured:
    """One captured row: ``label``, ``planned`` row index (-1 without a plan), ``angles`` (n,),
    ``hold`` the hold it came from (None for rows read back by ``--resume``), ``distance`` of its
    nominal tip from the planned point [m] (nan without a plan), ``misseat`` (why it looks like
    one, or '')."""

    label: str
    planned: int
    angles: np.ndarray
    hold: holds.Hold | None
    distance: float
    misseat: str = ""


@dataclass(frozen=True)
class OffPlan:
    """A hold whose nominal tip is near no planned point: its angles and nearest point."""

    hold: holds.Hold
    nearest: str
    distance: float  # m


@dataclass
class Capture:
    """The rows captured so far and what they are worth (see the module docstring)."""

    robot: Robot
    targets: PlanTargets | None = None
    tol: float = 20e-3
    min_poses: int = 4
    noise: Noise = Noise()
    distances: list[Distance] = field(default_factory=list)
    rows: list[Captured] = field(default_factory=list)
    history: list[tuple[int, float]] = field(default_factory=list)  # (rows, expected RMS [m])
    last: Judged | None = None
    prior: Prior = Prior()

    # --- labels -------------------------------------------------------------------------

    def done(self) -> set[int]:
        """Planned rows already captured (a row flagged as a mis-seat does not count: redo it)."""
        return {c.planned for c in self.rows if c.planned >= 0 and not c.misseat}

    def next_planned(self) -> int | None:
        """The first planned row not yet captured (None without a plan, or when all are)."""
        if self.targets is None:
            return None
        left = sorted(set(range(self.targets.n_rows)) - self.done())
        return left[0] if left else None

    def match(self, angles: np.ndarray) -> tuple[int, int, float]:
        """(point index, planned row, tip distance [m]) of a pose against the plan; point -1 when
        no planned point lies within ``tol``."""
        t = self.targets
        assert t is not None
        T = self.robot.frame_poses(np.asarray(angles, dtype=float)[None])
        tip = t.tips(T)[0]
        d = np.linalg.norm(t.points - tip, axis=1)
        g = int(np.argmin(d))
        if d[g] > self.tol:
            return -1, -1, float(d[g])
        rows = np.flatnonzero(t.group == g)
        R = T[0, :3, :3]
        turn = np.array([np.arccos(np.clip((np.trace(t.T[r, :3, :3].T @ R) - 1) / 2, -1.0, 1.0)) for r in rows])
        return g, int(rows[int(np.argmin(turn))]), float(d[g])

    def _sequential_label(self, angles: np.ndarray) -> str:
        """The provisional label of a new hold without a plan (module docstring)."""
        A = np.array([c.angles for c in self.rows] + [angles])
        labels = holds.label_sequential(self.robot.frame_poses(A), tol=self.tol, min_poses=self.min_poses)
        g = int(labels.group[-1])
        if g >= 0:
            return f"p{g}"
        kept = labels.group[labels.group >= 0]
        return f"p{int(kept.max()) + 1 if len(kept) else 0}"

    def final_labels(self) -> list[str]:
        """Labels of all rows: the plan's, or the sequential labelling of the whole recording
        (rows it leaves out keep their provisional label)."""
        if self.targets is not None or not self.rows:
            return [c.label for c in self.rows]
        A = np.array([c.angles for c in self.rows])
        labels = holds.label_sequential(self.robot.frame_poses(A), tol=self.tol, min_poses=self.min_poses)
        return [f"p{g}" if g >= 0 else c.label for g, c in zip(labels.group, self.rows)]

    # --- capture ------------------------------------------------------------------------

    def add(self, hold: holds.Hold | None, angles: np.ndarray | None = None, label: str | None = None) -> Captured | OffPlan:
        """Capture a hold (or, for ``--resume``, a row read back with its ``label``)."""
        a = np.asarray(hold.angles if hold is not None else angles, dtype=float)
        planned, distance = -1, float("nan")
        if self.targets is not None:
            g, planned, distance = self.match(a)
            if g < 0:
                if hold is None:  # a row of the file being resumed: keep its own label
                    planned = -1
                else:
                    names = self.targets.names
                    T = self.robot.frame_poses(a[None])
                    d = np.linalg.norm(self.targets.points - self.targets.tips(T)[0], axis=1)
                    return OffPlan(hold, names[int(np.argmin(d))], float(d.min()))
            else:
                label = self.targets.names[g]
        if label is None:
            label = self._sequential_label(a)
        row = Captured(label, planned, a, hold, distance)
        self.rows.append(row)
        misseat = self._screen()
        if misseat:
            row = Captured(row.label, row.planned, row.angles, row.hold, row.distance, misseat)
            self.rows[-1] = row
        return row

    def dataset(self) -> Dataset:
        ds = Dataset.from_arrays(np.array([c.angles for c in self.rows]), [c.label for c in self.rows])
        known = [d for d in self.distances if d.a in ds.labels and d.b in ds.labels]
        return ds.with_distances(known) if known else ds

    def _screen(self) -> str:
        """Why the latest row looks like a mis-seat (the screening flags it), or ''."""
        ds = self.dataset()
        g = ds.group[-1]
        counts = ds.counts()
        if counts[g] < SCREEN_MIN_ROWS or len(ds.angles) < 2 * SCREEN_MIN_ROWS:
            return ""
        keep = counts[ds.group] >= SCREEN_MIN_ROWS
        sub = ds.subset(keep)
        try:
            s = screen_rows(self.robot.frame_poses(sub.angles), sub.group, sub.n_points)
        except (UrdfcalError, np.linalg.LinAlgError):
            return ""
        if not s.flagged[-1]:
            return ""
        return (f"its tip is {s.distances[-1] * 1e3:.1f} mm from {ds.labels[g]}'s other tips (the screening flags rows "
                f"beyond {s.radius * 1e3:.1f} mm): re-seat the tip and hold this pose again")

    def judge(self) -> Judged | None:
        """The verdict ``calibrate`` would give on the rows so far (:func:`urdfcal.fit.judge.judge_session`,
        the one judge), or None while no fit can be tried (fewer than ``JUDGE_MIN_ROWS`` rows per
        point on two points); the expected error of each judged session is kept in :attr:`history`."""
        ds = self.dataset()
        enough = ds.counts() >= JUDGE_MIN_ROWS
        if np.sum(enough) < 2:
            return None
        ds = ds.subset(enough[ds.group])  # a point just begun is judged once it has its first orientations
        judged = judge_session(self.robot, ds, self.prior, data_errors_refuse=True)
        self.last = judged
        if judged.result is not None:
            self.history.append((len(self.rows), judged.result.quality.predicted_workspace_rms))
        return judged
