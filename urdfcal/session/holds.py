"""Held poses in a joint-state recording, and which fixed point each one touched.

Pure functions, arrays in and out (no files, no printing):

- :func:`find_holds`: stationary segments of a timestamped joint stream → one median joint
  vector per hold; :class:`HoldTracker` finds the same segments live, as the samples arrive.
- :func:`label_sequential`: points visited one after another — split the sequence of holds where
  a linear pivot fit of the nominal tool poses stops being consistent (no TCP needed).
- :func:`label_by_tcp`: any order, with a rough TCP guess — cluster the nominal tips, then refit
  the TCP and reassign.
- :func:`label_by_search`: any order, no TCP — hypothesise the TCP from triples of holds that
  are pivot-consistent (RANSAC), and keep the hypothesis that explains the most holds.

Every labelling ends in the same check (:func:`_finish`): each point is judged by its own linear
pivot fit (own TCP and point, so the nominal model's errors between distant points do not count);
a hold more than ``tol`` off its point's fit, or a point with fewer than ``min_poses`` holds, is
left out (label -1), and a left-out hold within ``tol`` of a point's fit joins it.

Units: times in s, joint values in rad (m for prismatic joints), poses T_base_tool (H, 4, 4)
in the base frame [m], tolerances in m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError

WINDOW_S = 0.1
"""s: speed is the change of the median-filtered joint values over this window."""

MEDIAN_SAMPLES = 5
"""Samples of the running median applied before differencing (removes 1–2 sample glitches)."""

SETTLE_SIGMAS = 8.0
"""A hold's ends are trimmed to samples within this many jitter sigmas of the hold's median."""

SPEED_FLOOR = 2e-3
"""rad/s (or m/s): the default ``max_speed`` is 10x the speed the jitter alone shows over the
window, but never below this (a noise-free or coarsely quantised stream)."""


GIVE_UP = 5.0
"""A run of holds is not grown further once 32 longer runs in a row are all off by > this x tol."""

TCP_AGREEMENT = 3.0
"""A point whose own pivot TCP lies farther than this x ``tol`` from the median of the points'
is dissolved (its holds may still join other points): a stop in transit fitted with a few real
holds needs a TCP of its own."""


@dataclass(frozen=True)
class Hold:
    """One stationary segment, after trimming.

    Attributes:
        start, end: first and last time stamp used [s, the stream's clock].
        first, last: their sample indices (inclusive).
        angles: (n,) median joint vector over the trimmed segment [rad, or m].
    """

    start: float
    end: float
    first: int
    last: int
    angles: np.ndarray


@dataclass(frozen=True)
class HoldSearch:
    """The result of :func:`find_holds`: the holds and the thresholds actually used."""

    holds: list[Hold]
    max_speed: float  # rad/s
    jitter: float  # rad: robust per-sample jitter estimate (largest joint)


@dataclass(frozen=True)
class Labels:
    """Point labels of holds.

    Attributes:
        group: (H,) point index per hold, -1 for a hold left out.
        reasons: (H,) why a hold was left out ('' when kept).
        tcp: (3,) TCP [m, tool frame] of the joint pivot fit of the kept holds (nominal model).
        points: (G, 3) fitted fixed points [m, base frame].
        scatter: (G,) RMS distance of each point's nominal tips from its centre [m].
        distance: (H,) each hold's nominal tip distance from its point's centre (nan when left out
            for lack of a point).
    """

    group: np.ndarray
    reasons: list[str]
    tcp: np.ndarray
    points: np.ndarray
    scatter: np.ndarray
    distance: np.ndarray

    @property
    def n_points(self) -> int:
        return len(self.points)


def _running_median(values: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(values) < width:
        return values
    from scipy.ndimage import median_filter

    return median_filter(values, size=(width, 1), mode="nearest")


def jitter_estimate(values: np.ndarray) -> np.ndarray:
    """(n,) robust per-sample noise [rad] of each joint: the MAD of third differences / sqrt(20)
    (third differences of smooth motion are tiny, so moves barely bias it)."""
    if len(values) < 4:
        return np.zeros(values.shape[1])
    d3 = np.diff(values, n=3, axis=0)
    mad = np.median(np.abs(d3 - np.median(d3, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(20.0)


def joint_speed(times: np.ndarray, values: np.ndarray, velocities: np.ndarray | None = None,
                window_s: float = WINDOW_S, filtered: np.ndarray | None = None) -> np.ndarray:
    """(T,) robust joint speed [rad/s]: the largest joint's change of the running-median values
    across ``window_s`` centred on each sample; with ``velocities`` (T, n), also their mean over
    the same window (whichever is larger). ``filtered``: the running median of ``values``, if
    already computed."""
    if filtered is None:
        filtered = _running_median(values, MEDIAN_SAMPLES)
    half = window_s / 2
    lo = np.searchsorted(times, times - half, side="left")
    hi = np.searchsorted(times, times + half, side="right") - 1
    dt = times[hi] - times[lo]
    safe = np.where(dt > 0, dt, np.inf)
    speed = np.max(np.abs(filtered[hi] - filtered[lo]), axis=1) / safe
    if velocities is not None:
        cum = np.vstack([np.zeros(velocities.shape[1]), np.cumsum(velocities, axis=0)])
        mean_v = (cum[hi + 1] - cum[lo]) / (hi - lo + 1)[:, None]
        speed = np.maximum(speed, np.max(np.abs(_running_median(mean_v, MEDIAN_SAMPLES)), axis=1))
    return speed


def speed_threshold(jitter: float, window_s: float = WINDOW_S) -> float:
    """The default ``max_speed`` [rad/s] for a per-sample ``jitter`` [rad] (largest joint): 10x
    the speed the jitter alone shows over ``window_s``, at least ``SPEED_FLOOR``."""
    return max(SPEED_FLOOR, 10.0 * np.sqrt(2.0) * jitter / window_s)


def _still_runs(still: np.ndarray) -> list[tuple[int, int]]:
    """Runs [a, b] (inclusive) of True in a boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2] - 1)]


def _hold_of_run(times: np.ndarray, values: np.ndarray, filtered: np.ndarray, band: np.ndarray, a: int, b: int,
                 min_hold_s: float, trim_s: float) -> Hold | None:
    """The hold of the still run [a, b], trimmed (see :func:`find_holds`), or None if too short."""
    if times[b] - times[a] < min_hold_s:
        return None
    i = int(np.searchsorted(times, times[a] + trim_s, side="left"))
    j = int(np.searchsorted(times, times[b] - trim_s, side="right")) - 1
    if j < i:
        return None
    # a move that starts (or ends) very slowly passes the speed test: keep the samples whose
    # filtered values stay within the jitter band of the hold's median, from each end inwards
    settled = np.all(np.abs(filtered[i:j + 1] - np.median(values[i:j + 1], axis=0)) <= band, axis=1)
    if settled.any():
        inside = np.flatnonzero(settled)
        i, j = i + int(inside[0]), i + int(inside[-1])
    return Hold(float(times[i]), float(times[j]), i, j, np.median(values[i:j + 1], axis=0))


def _check_times(times: np.ndarray, values: np.ndarray, offset: int = 0) -> None:
    if len(times) != len(values):
        raise DataError(f"{len(times)} time stamps for {len(values)} joint samples")
    if len(times) and np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise DataError(f"time stamps do not increase at sample {k + offset} ({times[k - 1]:.9f} then {times[k]:.9f} s)")
    if not np.all(np.isfinite(values)):
        k = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
        raise DataError(f"sample {k + offset}: a joint value is not finite")


def find_holds(times, values, velocities=None, min_hold_s: float = 0.5, max_speed: float | None = None,
               trim_s: float = 0.1, window_s: float = WINDOW_S) -> HoldSearch:
    """Stationary segments of a joint stream, one median joint vector each.

    Args:
        times: (T,) increasing time stamps [s].
        values: (T, n) joint values [rad, or m].
        velocities: (T, n) joint velocities from the messages, or None (differences only).
        min_hold_s: shortest hold [s] (measured before trimming).
        max_speed: speed threshold [rad/s]; None: :func:`speed_threshold` of the jitter.
        trim_s: time dropped at each end of a hold [s] (the robot settling or starting to move).
        window_s: speed window [s].

    The same segments, hold by hold and as the samples arrive, come from :class:`HoldTracker`.

    Raises:
        DataError: time stamps not increasing, or not finite values.
    """
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    _check_times(times, values)
    jitter = jitter_estimate(values) if len(values) else np.zeros(0)
    worst = float(jitter.max()) if jitter.size else 0.0
    if max_speed is None:
        max_speed = speed_threshold(worst, window_s)
    if len(times) < 2:
        return HoldSearch([], float(max_speed), worst)
    if velocities is not None:
        velocities = np.asarray(velocities, dtype=float)
        if not np.any(velocities):  # drivers that publish zeros carry no information
            velocities = None
    filtered = _running_median(values, MEDIAN_SAMPLES)
    still = joint_speed(times, values, velocities, window_s, filtered) <= max_speed
    band = np.maximum(SETTLE_SIGMAS * jitter, 1e-6)
    found = (_hold_of_run(times, values, filtered, band, a, b, min_hold_s, trim_s) for a, b in _still_runs(still))
    return HoldSearch([h for h in found if h is not None], float(max_speed), worst)


JITTER_SAMPLES = 20000
""":class:`HoldTracker` estimates the jitter from at most this many of the latest samples."""

JITTER_REFRESH = 500
"""... re-estimating it after at most this many new samples (sooner while the stream is short)."""


class HoldTracker:
    """:func:`find_holds`, incremental: samples arrive in time order (:meth:`push`), and each hold
    is reported as soon as it is over, i.e. once the sample after its still run has a full speed
    window (half of ``window_s`` later, and the running median's two samples) and is moving. The
    thresholds and the trimming are :func:`find_holds`' own (the same functions). Only the
    jitter differs when ``max_speed`` is not given: it is estimated from the samples so far (at
    most ``JITTER_SAMPLES``), not from the whole recording, so the threshold and the settling
    band may differ slightly from a batch run's. Velocities are not used.

    Hold indices and times are those of the whole stream (the first sample is index 0).
    """

    def __init__(self, n: int, min_hold_s: float = 0.5, max_speed: float | None = None, trim_s: float = 0.1,
                 window_s: float = WINDOW_S):
        self.n, self.min_hold_s, self.given_speed, self.trim_s, self.window_s = n, min_hold_s, max_speed, trim_s, window_s
        self._times = np.zeros(1024)
        self._values = np.zeros((1024, n))
        self._count = 0  # samples received
        self._done = 0  # samples before this index belong to holds already reported (or to moves)
        self.holds: list[Hold] = []
        self._jitter: tuple[int, np.ndarray] = (0, np.zeros(n))  # (samples it was estimated on, jitter)

    @property
    def samples(self) -> int:
        return self._count

    def _grow(self, extra: int) -> None:
        need = self._count + extra
        if need <= len(self._times):
            return
        size = max(need, 2 * len(self._times))
        times, values = np.zeros(size), np.zeros((size, self.n))
        times[:self._count], values[:self._count] = self._times[:self._count], self._values[:self._count]
        self._times, self._values = times, values

    def thresholds(self) -> tuple[float, np.ndarray]:
        """(max_speed [rad/s], jitter per joint [rad]) as used now."""
        seen, jitter = self._jitter
        if self._count > seen + min(JITTER_REFRESH, max(seen // 4, 16)):  # re-estimated as the stream grows
            lo = max(0, self._count - JITTER_SAMPLES)
            jitter = jitter_estimate(self._values[lo:self._count])
            self._jitter = (self._count, jitter)
        worst = float(jitter.max()) if jitter.size else 0.0
        speed = self.given_speed if self.given_speed is not None else speed_threshold(worst, self.window_s)
        return float(speed), jitter

    def push(self, times, values) -> list[Hold]:
        """Add samples (T,) times [s], (T, n) values; returns the holds that ended."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        values = np.asarray(values, dtype=float).reshape(len(times), self.n)
        if self._count and len(times) and times[0] <= self._times[self._count - 1]:
            raise DataError(f"time stamps do not increase at sample {self._count} "
                            f"({self._times[self._count - 1]:.9f} then {times[0]:.9f} s)")
        _check_times(times, values, self._count)
        self._grow(len(times))
        self._times[self._count:self._count + len(times)] = times
        self._values[self._count:self._count + len(times)] = values
        self._count += len(times)
        return self._update(final=False)

    def finish(self) -> list[Hold]:
        """The stream has ended: the hold it ends in, if any (as :func:`find_holds` has it)."""
        return self._update(final=True)

    def still_for(self) -> float:
        """How long [s] the arm has been still up to the latest judged sample (0 when moving)."""
        lo, still, _, _ = self._judge()
        if still is None or not len(still) or not still[-1]:
            return 0.0
        moving = np.flatnonzero(~still)
        first = lo + (int(moving[-1]) + 1 if len(moving) else 0)
        first = max(first, self._done)
        last = lo + len(still) - 1
        return float(self._times[last] - self._times[first]) if last >= first else 0.0

    def _judge(self, final: bool = False):
        """(first index, still flags of the judged samples from it, filtered values, band)."""
        count = self._count
        if count < 2:
            return self._done, None, None, None
        t = self._times[:count]
        # the speed at a sample needs half a window of samples either side, plus the median's
        lo = int(np.searchsorted(t, t[self._done] - 2 * self.window_s, side="left"))
        lo = max(0, lo - MEDIAN_SAMPLES)
        if final:
            judged = count
        else:
            # a sample's speed is final once the filtered values half a window later are: those
            # need the running median's MEDIAN_SAMPLES // 2 samples after them
            settled = count - 1 - MEDIAN_SAMPLES // 2
            if settled < 0:
                return self._done, None, None, None
            judged = int(np.searchsorted(t, t[settled] - self.window_s / 2, side="right"))
        if judged <= self._done:
            return self._done, None, None, None
        times, values = t[lo:], self._values[lo:count]
        max_speed, jitter = self.thresholds()
        filtered = _running_median(values, MEDIAN_SAMPLES)
        still = joint_speed(times, values, None, self.window_s, filtered) <= max_speed
        band = np.maximum(SETTLE_SIGMAS * jitter, 1e-6)
        return lo, still[:judged - lo], (times, values, filtered), band

    def _update(self, final: bool) -> list[Hold]:
        lo, still, arrays, band = self._judge(final)
        if still is None:
            return []
        times, values, filtered = arrays
        out = []
        start = self._done - lo
        for a, b in _still_runs(still[start:]):
            a, b = a + start, b + start
            if b == len(still) - 1 and not final:
                break  # still running: not over yet
            hold = _hold_of_run(times, values, filtered, band, a, b, self.min_hold_s, self.trim_s)
            if hold is not None:
                hold = Hold(hold.start, hold.end, hold.first + lo, hold.last + lo, hold.angles)
                self.holds.append(hold)
                out.append(hold)
            self._done = lo + b + 1
        if final:
            self._done = self._count
        elif not len(still) or not still[-1]:
            self._done = max(self._done, lo + len(still))
        return out


# --- labels ---------------------------------------------------------------------------------

def _max_residuals_from(R, t, i: int, min_poses: int, give_up: float = np.inf, block: int = 32) -> np.ndarray:
    """Largest tip distance [m] of the one-point pivot fit of poses i..j-1, for every j (nan
    where j - i < min_poses, or beyond the first block of ``block`` consecutive j whose runs all
    exceed ``give_up``: a run that contains a hold of another point stays inconsistent when it
    grows). Vectorised over j by cumulative normal equations."""
    H = len(R)
    out = np.full(H + 1, np.nan)
    js = np.arange(i + min_poses, H + 1)
    if not len(js):
        return out
    Rs, ts = R[i:], t[i:]
    cR = np.cumsum(Rs, axis=0)  # sum of R over i..j-1 at index j-i-1
    cRt = np.cumsum(np.einsum("hji,hj->hi", Rs, ts), axis=0)  # sum R^T t
    ct = np.cumsum(ts, axis=0)
    k = js - i - 1
    m = (js - i).astype(float)
    N = np.zeros((len(js), 6, 6))
    N[:, :3, :3] = m[:, None, None] * np.eye(3)
    N[:, 3:, 3:] = m[:, None, None] * np.eye(3)
    SR = cR[k]
    N[:, :3, 3:] = -np.transpose(SR, (0, 2, 1))
    N[:, 3:, :3] = -SR
    rhs = np.concatenate([-cRt[k], ct[k]], axis=1)
    # a nearly singular system (too little rotation) gets a tiny ridge; its residuals stay honest
    N += 1e-12 * np.eye(6)
    x = np.linalg.solve(N, rhs[..., None])[..., 0]
    p, X = x[:, :3], x[:, 3:]
    for start in range(0, len(js), block):
        sl = slice(start, start + block)
        L = int(k[sl][-1]) + 1  # poses i..i+L-1 cover the block's longest run
        tips = np.einsum("lab,jb->jla", Rs[:L], p[sl]) + ts[None, :L] - X[sl, None, :]
        d = np.linalg.norm(tips, axis=2)
        d[np.arange(L)[None, :] > k[sl][:, None]] = 0.0
        worst = d.max(axis=1)
        out[js[sl]] = worst
        if np.all(worst > give_up):
            break
    return out


def label_sequential(T: np.ndarray, tol: float = 20e-3, min_poses: int = 4) -> Labels:
    """Labels of holds visited point after point, from nominal tool poses alone.

    The holds (in time order) are split into runs, each run one point: a run is acceptable when
    the one-point linear pivot fit of its poses (own TCP and point) leaves every pose's tip within
    ``tol`` [m] of the point; a hold may also be left out. Among all splits, dynamic programming
    picks the cheapest, a left-out hold costing 1 and a run ``min_poses - 0.5`` (so a run of
    ``min_poses`` holds beats leaving them out, and a pause in the middle of a visit is left out
    instead of being fitted into a short run with its neighbours): a new point starts where
    adding the next hold would break the fit. Runs that touch the same place (a point visited
    twice) are merged in :func:`_finish`.

    Args:
        T: (H, 4, 4) nominal T_base_tool of each hold, in time order.
        tol: largest tip distance from its point within a run [m].
        min_poses: fewest holds per point.
    """
    T = np.asarray(T, dtype=float)
    H = len(T)
    R, t = T[:, :3, :3], T[:, :3, 3]
    ok = np.zeros((H + 1, H + 1), dtype=bool)  # ok[i, j]: run i..j-1 is consistent
    for i in range(H):
        ok[i] = _max_residuals_from(R, t, i, min_poses, give_up=GIVE_UP * tol) <= tol
    # cost = holds left out + RUN_COST x runs: a run is worth keeping when it has min_poses holds,
    # and a pause inside a point's visit is left out rather than fitted into a run of its own
    run_cost = min_poses - 0.5
    cost = np.full(H + 1, np.inf)
    back = [(-1, False)] * (H + 1)
    cost[0] = 0.0
    for j in range(1, H + 1):
        best, choice = cost[j - 1] + 1.0, (j - 1, False)
        for i in map(int, np.flatnonzero(ok[:j, j])):
            c = cost[i] + run_cost
            if c < best:
                best, choice = c, (int(i), True)
        cost[j], back[j] = best, choice
    group = -np.ones(H, dtype=int)
    runs = []
    j = H
    while j > 0:
        i, is_run = back[j]
        if is_run:
            runs.append((i, j))
        j = i
    for g, (i, j) in enumerate(reversed(runs)):
        group[i:j] = g
    reasons = ["" if g >= 0 else "fits no point's pivot" for g in group]
    return _finish(T, group, reasons, tol, min_poses, merge=True)


def _cluster(tips: np.ndarray, radius: float) -> np.ndarray:
    """Single-linkage clusters of tips (H, 3) at ``radius`` [m]: (H,) cluster index."""
    from scipy.cluster.hierarchy import fcluster, linkage

    if len(tips) == 1:
        return np.zeros(1, dtype=int)
    return fcluster(linkage(tips, method="single"), t=radius, criterion="distance") - 1


def _tips(T: np.ndarray, tcp: np.ndarray) -> np.ndarray:
    return T[:, :3, :3] @ tcp + T[:, :3, 3]


def _joint_pivot(T: np.ndarray, group: np.ndarray) -> np.ndarray | None:
    """TCP [m] of the joint pivot fit over the kept holds (group >= 0), or None if undetermined."""
    keep = group >= 0
    if keep.sum() < 3:
        return None
    _, inverse = np.unique(group[keep], return_inverse=True)
    R, t = T[keep, :3, :3], T[keep, :3, 3]
    G = inverse.max() + 1
    counts = np.bincount(inverse, minlength=G)
    Rm = np.zeros((G, 3, 3))
    np.add.at(Rm, inverse, R)
    tm = np.zeros((G, 3))
    np.add.at(tm, inverse, t)
    Rm /= counts[:, None, None]
    tm /= counts[:, None]
    A = (R - Rm[inverse]).reshape(-1, 3)
    b = -(t - tm[inverse]).reshape(-1)
    s = np.linalg.svd(A, compute_uv=False)
    if s[-1] < 1e-3 * max(s[0], 1e-12):
        return None
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _assign(tips: np.ndarray, radius: float, refine_radius: float, min_poses: int, T: np.ndarray, rounds: int = 5):
    """Cluster tips at ``radius``, then alternately refit the TCP jointly to the clusters and
    re-cluster the new tips at ``refine_radius``."""
    group = _cluster(tips, radius)
    group = _drop_small(group, min_poses)
    for _ in range(rounds):
        tcp = _joint_pivot(T, group)
        if tcp is None:
            break
        tips = _tips(T, tcp)
        new = _drop_small(_cluster(tips, refine_radius), min_poses)
        if np.array_equal(new, group):
            break
        group = new
    return group


def _drop_small(group: np.ndarray, min_poses: int) -> np.ndarray:
    """Clusters with fewer than ``min_poses`` members → -1; the rest renumbered by first hold."""
    out = -np.ones(len(group), dtype=int)
    valid = group >= 0
    labels, counts = np.unique(group[valid], return_counts=True)
    big = set(labels[counts >= min_poses].tolist())
    order = []
    for g in group:
        if g in big and g not in order:
            order.append(g)
    index = {g: k for k, g in enumerate(order)}
    for h, g in enumerate(group):
        if g in index:
            out[h] = index[g]
    return out


def label_by_tcp(T: np.ndarray, tcp_guess, tol: float = 20e-3, min_poses: int = 4, radius: float | None = None) -> Labels:
    """Labels of holds in any order, from a rough TCP guess (within a few cm).

    The nominal tips with the guessed TCP are clustered by single linkage at ``radius`` [m]
    (default ``2 tol``; a wrong TCP spreads one point's tips over about twice its error); then the
    TCP is refitted jointly to the clusters, tips recomputed, and clustered again until stable;
    :func:`_finish` then judges each point by its own pivot fit within ``tol``. Points must lie
    farther apart than ``radius`` plus the spread the guessed TCP's error gives one point's tips.
    """
    T = np.asarray(T, dtype=float)
    radius = 2 * tol if radius is None else radius
    group = _assign(_tips(T, np.asarray(tcp_guess, dtype=float)), radius, radius, min_poses, T)
    reasons = ["" if g >= 0 else "near no point" for g in group]
    return _finish(T, group, reasons, tol, min_poses)


def label_by_search(T: np.ndarray, rng: np.random.Generator, tol: float = 20e-3, min_poses: int = 4,
                    trials: int = 300) -> Labels:
    """Labels of holds in any order without a TCP: a RANSAC search for the TCP.

    Each trial draws 3 holds, fits one point and TCP to them (9 equations, 6 unknowns), and if
    their tips agree within ``tol`` clusters all nominal tips with that TCP at ``2 tol`` and
    refines as :func:`label_by_tcp`. The trial labelling most holds (then with the smallest
    scatter) wins. A triple from one point is drawn with probability ≈ 1/G² per trial for G
    equally visited points, so 300 trials fail with probability below 1e-8 for G ≤ 4
    (about 2e-4 for G = 6, 1 % for G = 8: pass more ``trials`` for many points).
    """
    T = np.asarray(T, dtype=float)
    H = len(T)
    best_group, best_key = -np.ones(H, dtype=int), (0, 0.0)
    R, t = T[:, :3, :3], T[:, :3, 3]
    seen = set()
    if H >= 3:
        for _ in range(trials):
            idx = np.sort(rng.choice(H, size=3, replace=False))
            A = np.zeros((9, 6))
            A[:, :3] = R[idx].reshape(-1, 3)
            A[:, 3:] = -np.tile(np.eye(3), (3, 1))
            x, *_ = np.linalg.lstsq(A, -t[idx].reshape(-1), rcond=None)
            if np.linalg.matrix_rank(A, tol=1e-3) < 6:
                continue
            if np.linalg.norm(R[idx] @ x[:3] + t[idx] - x[3:], axis=1).max() > tol:
                continue
            group = _assign(_tips(T, x[:3]), 2 * tol, 2 * tol, min_poses, T)
            key_groups = tuple(group.tolist())
            if key_groups in seen:
                continue
            seen.add(key_groups)
            kept = int((group >= 0).sum())
            if kept == 0:
                continue
            tcp = _joint_pivot(T, group)
            if tcp is None:
                continue
            spread = _scatter(T, group, tcp)
            key = (kept, -spread)
            if key > best_key:
                best_group, best_key = group, key
    reasons = ["" if g >= 0 else "near no point" for g in best_group]
    return _finish(T, best_group, reasons, tol, min_poses)


def _scatter(T, group, tcp) -> float:
    tips = _tips(T, tcp)
    keep = group >= 0
    d2 = 0.0
    for g in np.unique(group[keep]):
        x = tips[group == g]
        d2 += float(np.sum((x - x.mean(axis=0)) ** 2))
    return float(np.sqrt(d2 / max(keep.sum(), 1)))


def _point_fit(T: np.ndarray, members: np.ndarray):
    """One-point linear pivot fit (own TCP p and point X) of poses ``members``: (p, X), or None
    when fewer than 3 poses or too little rotation to determine p."""
    if len(members) < 3:
        return None
    R, t = T[members, :3, :3], T[members, :3, 3]
    m = len(members)
    A = np.zeros((3 * m, 6))
    A[:, :3] = R.reshape(-1, 3)
    A[:, 3:] = -np.tile(np.eye(3), (m, 1))
    s = np.linalg.svd(A, compute_uv=False)
    if s[-1] < 1e-3 * s[0]:
        return None
    x = np.linalg.lstsq(A, -t.reshape(-1), rcond=None)[0]
    return x[:3], x[3:]


def _distance_to(T: np.ndarray, fit, index) -> np.ndarray:
    p, X = fit
    return np.linalg.norm(T[index, :3, :3] @ p + T[index, :3, 3] - X, axis=-1)


def _finish(T, group, reasons, tol, min_poses, merge=False) -> Labels:
    """Shared check of any labelling, each point judged by its own pivot fit (own TCP and point,
    so the nominal model's errors between points do not count): while a point's worst hold lies
    beyond ``tol`` it is left out and the point refitted; a left-out hold within ``tol`` of a
    point's fit joins it; points with fewer than ``min_poses`` holds are left out; with ``merge``,
    two points whose union still fits within ``tol`` become one (a point visited twice)."""
    T = np.asarray(T, dtype=float)
    group = _drop_small(np.array(group, dtype=int), 1)
    reasons = list(reasons)
    H = len(group)
    for _ in range(10):
        changed = False
        G = int(group.max() + 1) if H else 0
        fits = {}
        for g in range(G):
            while True:
                members = np.flatnonzero(group == g)
                fit = _point_fit(T, members)
                if fit is None:
                    break
                d = _distance_to(T, fit, members)
                if d.max() <= tol:
                    fits[g] = fit
                    break
                worst = members[int(d.argmax())]
                group[worst] = -1
                reasons[worst] = f"off its point's pivot by {d.max() * 1e3:.1f} mm (tolerance {tol * 1e3:.1f} mm)"
                changed = True
        if len(fits) >= 3:  # a point whose own TCP disagrees with the others' is no point
            consensus = np.median(np.array([f[0] for f in fits.values()]), axis=0)
            for g in list(fits):
                off = float(np.linalg.norm(fits[g][0] - consensus))
                if off > TCP_AGREEMENT * tol:
                    for k in np.flatnonzero(group == g):
                        group[k] = -1
                        reasons[k] = f"its run's pivot TCP is {off * 1e3:.0f} mm from the other points'"
                    fits.pop(g)
                    changed = True
        if merge:
            for g in sorted(fits):
                for h in sorted(fits):
                    if h >= g or g not in fits or h not in fits:
                        continue
                    union = np.flatnonzero((group == g) | (group == h))
                    fit = _point_fit(T, union)
                    if fit is not None and _distance_to(T, fit, union).max() <= tol:
                        group[group == g] = h
                        fits.pop(g)
                        changed = True
        for k in np.flatnonzero(group < 0):
            best = min(((float(_distance_to(T, fit, k)), g) for g, fit in fits.items()), default=(np.inf, -1))
            if best[0] <= tol:
                group[k] = best[1]
                reasons[k] = ""
                changed = True
        before = group.copy()
        group = _drop_small(group, min_poses)
        for k in np.flatnonzero((before >= 0) & (group < 0)):
            reasons[k] = f"its point has fewer than {min_poses} holds"
            changed = True
        if not changed:
            break
    tcp = _joint_pivot(T, group)
    G = int(group.max() + 1) if H else 0
    if tcp is None:
        group[:] = -1
        reasons = [r or "the holds do not determine a TCP" for r in reasons]
        return Labels(group, reasons, np.full(3, np.nan), np.zeros((0, 3)), np.zeros(0), np.full(H, np.nan))
    tips = _tips(T, tcp)
    points = np.array([tips[group == g].mean(axis=0) for g in range(G)]).reshape(G, 3)
    scatter = np.array([np.sqrt(np.mean(np.sum((tips[group == g] - points[g]) ** 2, axis=1))) for g in range(G)])
    distance = np.full(H, np.nan)
    if G:
        nearest = np.linalg.norm(tips[:, None, :] - points[None], axis=2)
        distance = np.where(group >= 0, nearest[np.arange(H), np.maximum(group, 0)], nearest.min(axis=1))
    return Labels(group, reasons, tcp, points, scatter, distance)
