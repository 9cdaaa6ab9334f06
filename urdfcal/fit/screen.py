"""Screening a session at the nominal model, before any fit: gross errors stand out there.

The nominal model is already within millimetres of the real arm, so at nominal (with the pivot
tool tip) a point's computed tips spread by a few millimetres. A wrong label, an encoder glitch
or a far mis-touch puts a tip centimetres to decimetres away. Left in, such a row makes the
consistent solution expensive and a degenerate one (an arm whose tip does not move) free, and a
least-squares fit walks into it (method notes §10). So rows are screened first, robustly:

1. **Robust pivot.** The linear pivot fit (:mod:`urdfcal.fit.pivot`) is least squares, and one row
   500 mm off moves its tool tip by centimetres. Candidate tips come from least-squares pivot
   fits on small subsets (each point alone, and evenly spread triples of samples within a
   point); each is scored by the median distance of all tips to their point's coordinate-wise
   median (least median of squares); the best is refined by re-fitting on the rows it accepts.
2. **Flagging.** A row is flagged when its tip lies farther from its point's centre than
   ``SCREEN_FACTOR`` times the session's robust scale (the median tip distance, taken at least
   ``SCREEN_SCALE_FLOOR``). Nominal model errors are smooth in the configuration and bounded by a
   few millimetres; the factor leaves clean rows alone with a wide margin (``scripts/mistakes.py``
   measures it). A flagged row whose tip lies within that radius of *another* point's centre is
   named as a likely label swap.

Everything here is arrays in, arrays out; the caller turns flags into report entries.
"""

from __future__ import annotations

import numpy as np

from .._records import record
from .pivot import group_means

SCREEN_FACTOR = 10.0
"""A row farther from its point's centre than this many robust scales (median tip distance) is
flagged. Clean sessions at nominal reach at most 6.2 (UR5, Panda, Kinova, Z1, Bravo 7, errors 1x and
5x the tolerances; ``python scripts/mistakes.py --margins --seeds 6 --arms ...``)."""

SCREEN_SCALE_FLOOR = 2e-3
"""m: smallest robust scale used; at nominal, model errors alone spread tips by millimetres, and a
nearly exact nominal model must not make millimetre touches look gross."""

MAX_CANDIDATES = 64
"""Subset pivot fits tried per session (spread over the points)."""

MAX_SCORE_ROWS = 2000
"""Candidates are scored on at most this many rows, spread evenly within each point."""

REFINE_ROUNDS = 5


@record(frozen=True)
class Screening:
    """Result of :func:`screen_rows`. Lengths in m, positions in the base frame.

    Attributes:
        tcp: (3,) robust tool tip in the tool frame.
        centres: (G, 3) each point's centre from its accepted rows.
        distances: (N,) each row's tip distance to its point's centre.
        scale: robust scale [m] (median tip distance, at least ``SCREEN_SCALE_FLOOR``).
        radius: flagging radius [m] = ``SCREEN_FACTOR`` · scale.
        flagged: (N,) rows beyond ``radius``.
        nearest: (N,) for each row, the index of the point whose centre is nearest its tip
            (its own point for clean rows).
        nearest_distance: (N,) distance [m] of the tip to that centre.
    """

    tcp: np.ndarray
    centres: np.ndarray
    distances: np.ndarray
    scale: float
    radius: float
    flagged: np.ndarray
    nearest: np.ndarray
    nearest_distance: np.ndarray

    def likely_swapped(self, group: np.ndarray) -> np.ndarray:
        """(N,) flagged rows whose tip sits on another point's centre (within ``radius``)."""
        return self.flagged & (self.nearest != group) & (self.nearest_distance <= self.radius)


def _pivot_lstsq(R: np.ndarray, t: np.ndarray, group: np.ndarray, n_groups: int, rows: np.ndarray) -> np.ndarray | None:
    """Least-squares tool tip from the given rows (their points' means eliminated), or None."""
    g = group[rows]
    present = np.flatnonzero(np.bincount(g, minlength=n_groups))  # np.unique would import numpy.ma (~25 ms)
    remap = np.zeros(n_groups, dtype=int)
    remap[present] = np.arange(len(present))
    g = remap[g]
    Rs, ts = R[rows], t[rows]
    A = (Rs - group_means(Rs, g, len(present))[g]).reshape(-1, 3)
    b = -(ts - group_means(ts, g, len(present))[g]).reshape(-1)
    s = np.linalg.svd(A, compute_uv=False)
    if s[-1] <= 1e-9 * max(s[0], 1e-300):
        return None
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _triple_pivots(R: np.ndarray, t: np.ndarray, triples: np.ndarray) -> np.ndarray:
    """:func:`_pivot_lstsq` of many three-row subsets of one point each at once: (C, 3) tool tips,
    NaN where the rows do not determine one. ``triples`` (C, 3) row indices."""
    Rs, ts = R[triples], t[triples]  # (C, 3, 3, 3), (C, 3, 3)
    A = (Rs - Rs.sum(axis=1, keepdims=True) / 3.0).reshape(len(triples), 9, 3)
    b = -(ts - ts.sum(axis=1, keepdims=True) / 3.0).reshape(len(triples), 9)
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    ok = sv[:, -1] > 1e-9 * np.maximum(sv[:, 0], 1e-300)
    coef = np.einsum("cij,ci->cj", U, b) / np.where(ok[:, None], sv, 1.0)
    return np.where(ok[:, None], np.einsum("cji,cj->ci", Vt, coef), np.nan)


def _scores(R: np.ndarray, t: np.ndarray, group: np.ndarray, n_groups: int, tips: np.ndarray) -> np.ndarray:
    """(C,) each candidate tool tip's median distance of the tips to their point's coordinate-wise
    median (least median of squares), for the candidates ``tips`` (C, 3) at once; inf where NaN."""
    y = np.einsum("nij,cj->cni", R, tips) + t  # (C, N, 3)
    centres = np.zeros((len(tips), n_groups, 3))
    for g in range(n_groups):
        members = np.flatnonzero(group == g)
        if len(members):
            m = len(members)
            part = np.partition(y[:, members], [(m - 1) // 2, m // 2], axis=1)
            centres[:, g] = 0.5 * (part[:, (m - 1) // 2] + part[:, m // 2])
    dist = np.linalg.norm(y - centres[:, group], axis=2)
    m = dist.shape[1]
    part = np.partition(dist, [(m - 1) // 2, m // 2], axis=1)
    score = 0.5 * (part[:, (m - 1) // 2] + part[:, m // 2])
    return np.where(np.isnan(score), np.inf, score)


def _median_centres(y: np.ndarray, group: np.ndarray, n_groups: int, rows: np.ndarray | None = None) -> np.ndarray:
    centres = np.zeros((n_groups, 3))
    for g in range(n_groups):
        members = np.flatnonzero(group == g) if rows is None else rows[group[rows] == g]
        if len(members) == 0:
            members = np.flatnonzero(group == g)
        centres[g] = _median_rows(y[members])
    return centres


def _median_rows(v: np.ndarray) -> np.ndarray:
    """Coordinate-wise median of (m, 3) rows (np.median pulls in numpy.ma: not on this path)."""
    m = len(v)
    part = np.partition(v, [(m - 1) // 2, m // 2], axis=0)
    return 0.5 * (part[(m - 1) // 2] + part[m // 2])


def _median(v: np.ndarray) -> float:
    return float(_median_rows(np.asarray(v, dtype=float).reshape(-1, 1))[0])


def _spread_rows(group: np.ndarray, n_groups: int, count: int) -> np.ndarray:
    """All rows, or about ``count`` of them spread evenly within each point (sorted)."""
    if len(group) <= count:
        return np.arange(len(group))
    per_point = max(3, count // max(n_groups, 1))
    rows = [m[np.linspace(0, len(m) - 1, min(per_point, len(m))).astype(int)]
            for m in (np.flatnonzero(group == g) for g in range(n_groups))]
    return np.sort(np.concatenate(rows))


def _candidate_subsets(group: np.ndarray, n_groups: int) -> list[np.ndarray]:
    """Each point alone, then evenly spread triples within points, ``MAX_CANDIDATES`` in all."""
    members = [np.flatnonzero(group == g) for g in range(n_groups)]
    subsets = [m for m in members if len(m) >= 3]
    per_point = max(1, (MAX_CANDIDATES - len(subsets)) // max(n_groups, 1))
    for m in members:
        k = len(m)
        if k < 3:
            continue
        step = max(1, k // 3)
        starts = np.linspace(0, k - 1, min(per_point, k)).astype(int)
        subsets.extend(m[(starts[:, None] + step * np.arange(3)) % k])  # rows: (start + i·step) mod k, i < 3
    return subsets[:MAX_CANDIDATES]


def screen_rows(T_base_tool: np.ndarray, group: np.ndarray, n_groups: int, factor: float = SCREEN_FACTOR,
                tcp: np.ndarray | None = None) -> Screening:
    """Robust pivot fit and gross-error flags at the given (nominal) tool poses.

    Args:
        T_base_tool: (N, 4, 4) tool poses in the base frame at the samples.
        group: (N,) point index of each sample.
        n_groups: number of points G.
        factor: flagging radius in robust scales.
        tcp: the least-squares pivot of all rows (:func:`urdfcal.fit.pivot.pivot_tcp`'s tip, the
            same solve as the first candidate's) if already computed.
    """
    R, t = T_base_tool[:, :3, :3], T_base_tool[:, :3, 3]
    N = len(group)
    everything = np.arange(N)
    first = _pivot_lstsq(R, t, group, n_groups, everything) if tcp is None else np.asarray(tcp, dtype=float)
    subsets = _candidate_subsets(group, n_groups)
    triples = [i for i, rows in enumerate(subsets) if len(rows) == 3]  # one point each: batched
    tips = np.full((len(subsets), 3), np.nan)
    if triples:
        tips[triples] = _triple_pivots(R, t, np.array([subsets[i] for i in triples]))
    for i, rows in enumerate(subsets):
        if len(rows) != 3:
            p = _pivot_lstsq(R, t, group, n_groups, rows)
            tips[i] = np.nan if p is None else p
    tips = tips[np.all(np.isfinite(tips), axis=1)]
    candidates = tips if first is None else np.vstack([first, tips])
    scored = _spread_rows(group, n_groups, MAX_SCORE_ROWS)
    score = _scores(R[scored], t[scored], group[scored], n_groups, candidates)
    # the first candidate with the lowest finite score (none: the origin)
    p = candidates[int(np.argmin(score))] if len(score) and np.isfinite(score.min()) else np.zeros(3)

    accepted = everything
    for _ in range(REFINE_ROUNDS):
        y = R @ p + t
        centres = _median_centres(y, group, n_groups, accepted)
        dist = np.linalg.norm(y - centres[group], axis=1)
        scale = max(_median(dist), SCREEN_SCALE_FLOOR)
        keep = np.flatnonzero(dist <= factor * scale)
        refit: np.ndarray | None = first  # all rows: the first candidate's solve
        if len(keep) != N or first is None:
            refit = _pivot_lstsq(R, t, group, n_groups, keep) if len(keep) >= 3 else None
        if refit is None:
            break
        p = refit
        if np.array_equal(keep, accepted):
            break
        accepted = keep

    y = R @ p + t
    centres = np.zeros((n_groups, 3))
    for g in range(n_groups):
        rows = accepted[group[accepted] == g]
        centres[g] = y[rows].mean(axis=0) if len(rows) else _median_rows(y[group == g])
    dist = np.linalg.norm(y - centres[group], axis=1)
    scale = max(_median(dist[accepted]) if len(accepted) else _median(dist), SCREEN_SCALE_FLOOR)
    radius = factor * scale
    to_centres = np.linalg.norm(y[:, None, :] - centres[None, :, :], axis=2)
    nearest = np.argmin(to_centres, axis=1)
    return Screening(
        tcp=p, centres=centres, distances=dist, scale=scale, radius=radius, flagged=dist > radius,
        nearest=nearest, nearest_distance=to_centres[np.arange(N), nearest],
    )
