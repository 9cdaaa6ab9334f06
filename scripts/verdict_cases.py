"""The three-way verdict against simulated truth: clean sessions without a known distance, one
point recorded with another tool tip, and whether the predicted bound holds.

Tables (each row: sessions, outcomes, how the written ones compare with the truth):

- ``clean``: 4 x 12 sessions without a known distance on several arms: how many are written
  (GOOD or WEAK: exit 0), withheld (NOT-BETTER: exit 2), and written ones worse than nominal;
  ``clean-distance`` the same with the true distance p0-p1.
- ``other-tool``: one point of a 4 x 12 session touched with a tool tip 5-40 mm off the others'
  (the point simulated on the true arm with a different TCP), with and without a known distance
  between two other points: none may be written worse than half nominal.
- ``bound``: actual held-out error <= the verdict's bound, with and without a distance.

Usage: python scripts/verdict_cases.py [--seeds 5] [--arms ur5,panda,kinova,z1,xarm7]
       [--tables clean,clean-distance,other-tool,bound] [--offsets 5,10,20,40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset


def other_tool_session(robot, rng, offset: float, points: int = 4, orientations: int = 12):
    """A session whose last point is touched with a tool tip ``offset`` [m] (random direction) off
    the one of the others: (session of the good points' truth, dataset, index of the odd point)."""
    good = simulate.simulate_session(robot, rng, points=points - 1, orientations=orientations)
    direction = rng.normal(size=3)
    other = simulate.TrueRobot(good.truth.model, good.truth.tcp + offset * direction / np.linalg.norm(direction),
                               good.truth.errors)
    odd = simulate.simulate_session(robot, rng, points=1, orientations=orientations, truth=other)
    labels = good.dataset.labels
    names = [labels[g] for g in good.dataset.group] + [f"p{points - 1}"] * odd.dataset.n_samples
    angles = np.vstack([good.dataset.angles, odd.dataset.angles])
    return good, Dataset.from_arrays(angles, names), points - 1


def held_out(robot, tips, truth) -> float:
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7), 400)["rms"]


def judge(robot, ds, truth):
    """(outcome or 'refused: …', actual / nominal-actual, actual, bound, nominal figure used)."""
    try:
        r = calibrate(robot, ds)
    except UrdfcalError as exc:
        return "refused", None, None, None, None, str(exc)
    actual, nominal = held_out(robot, r.model.tips, truth), held_out(robot, r.model.nominal_tips, truth)
    q = r.quality
    return q.verdict_outcome(), actual / nominal, actual, q.bound, q.nominal_workspace_rms, r


def table_clean(arms, seeds, with_distance=False):
    print(f"clean 4 x 12 sessions {'with' if with_distance else 'without'} a known distance (exit 0 = GOOD or WEAK):")
    print(f"{'arm':<8} {'runs':>4} {'GOOD':>5} {'WEAK':>5} {'NOT-BETTER':>10} {'refused':>7} {'point dropped':>13} "
          f"{'written worse':>13} {'ratio median':>12} {'ratio max written':>17}")
    total = written = worse = 0
    for arm in arms:
        robot = load_robot(arm)
        counts = {"GOOD": 0, "WEAK": 0, "NOT-BETTER": 0, "refused": 0}
        ratios, written_ratios = [], []
        dropped = 0
        for seed in range(seeds):
            s = simulate.simulate_session(robot, np.random.default_rng(seed))
            ds = s.dataset.with_distances(simulate.all_distances(s)[:1] if with_distance else [])
            kind, ratio, *_, r = judge(robot, ds, s.truth)
            counts[kind] += 1
            dropped += kind != "refused" and r.dataset.n_points < s.dataset.n_points
            if ratio is not None:
                ratios.append(ratio)
                if kind in ("GOOD", "WEAK"):
                    written_ratios.append(ratio)
        bad = sum(r > 1.0 for r in written_ratios)
        total += seeds
        written += counts["GOOD"] + counts["WEAK"]
        worse += bad
        print(f"{arm:<8} {seeds:4d} {counts['GOOD']:5d} {counts['WEAK']:5d} {counts['NOT-BETTER']:10d} {counts['refused']:7d} "
              f"{dropped:13d} {bad:13d} {np.median(ratios):12.2f} {max(written_ratios, default=float('nan')):17.2f}")
    print(f"written {written} of {total} ({100 * written / total:.0f} %); written worse than nominal: {worse}")


def table_other_tool(arms, seeds, offsets):
    print("one point touched with another tool tip (4 x 12; distance between two good points):")
    print(f"{'arm':<8} {'offset mm':>9} {'distance':>8} {'runs':>4} {'odd dropped':>11} {'GOOD':>5} {'WEAK':>5} "
          f"{'NOT-BETTER':>10} {'refused':>7} {'written > 0.5x':>14} {'ratio max written':>17}")
    total = over = 0
    for arm in arms:
        robot = load_robot(arm)
        for offset in offsets:
            for with_distance in (False, True):
                counts = {"GOOD": 0, "WEAK": 0, "NOT-BETTER": 0, "refused": 0}
                dropped = bad = 0
                worst = float("nan")
                for seed in range(seeds):
                    rng = np.random.default_rng(1000 * offset + seed)
                    good, ds, odd = other_tool_session(robot, rng, offset * 1e-3)
                    if with_distance:
                        ds = ds.with_distances(simulate.all_distances(good)[:1])
                    kind, ratio, _, _, _, r = judge(robot, ds, good.truth)
                    counts[kind] += 1
                    if kind != "refused" and f"p{odd}" not in r.dataset.labels:
                        dropped += 1
                    if kind in ("GOOD", "WEAK"):
                        worst = ratio if np.isnan(worst) else max(worst, ratio)
                        bad += ratio > 0.5
                total += seeds
                over += bad
                print(f"{arm:<8} {offset:9d} {'yes' if with_distance else 'no':>8} {seeds:4d} {dropped:11d} "
                      f"{counts['GOOD']:5d} {counts['WEAK']:5d} {counts['NOT-BETTER']:10d} {counts['refused']:7d} "
                      f"{bad:14d} {worst:17.2f}")
    print(f"sessions: {total}; written worse than 0.5x nominal: {over}")


def table_bound(arms, seeds):
    print("does the bound hold? (4 x 12 sessions, every outcome; actual = held-out RMS against the truth)")
    print(f"{'arm':<8} {'distance':>8} {'runs':>4} {'actual <= bound':>15} {'actual/bound median':>19} {'max':>6}")
    held = runs = 0
    for arm in arms:
        robot = load_robot(arm)
        for with_distance in (False, True):
            ok, ratios = 0, []
            for seed in range(seeds):
                s = simulate.simulate_session(robot, np.random.default_rng(500 + seed))
                ds = s.dataset.with_distances(simulate.all_distances(s)[:1] if with_distance else [])
                kind, _, actual, bound, *_ = judge(robot, ds, s.truth)
                if actual is None:
                    continue
                ratios.append(actual / bound)
                ok += actual <= bound
            held += ok
            runs += len(ratios)
            print(f"{arm:<8} {'yes' if with_distance else 'no':>8} {len(ratios):4d} {ok:15d} {np.median(ratios):19.2f} "
                  f"{max(ratios):6.2f}")
    print(f"bound held in {held} of {runs} ({100 * held / max(runs, 1):.0f} %)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default="ur5,panda,kinova,z1,xarm7")
    ap.add_argument("--other-arms", default="ur5,panda")
    ap.add_argument("--offsets", default="5,10,20,40")
    ap.add_argument("--tables", default="clean,other-tool,bound")
    args = ap.parse_args()
    arms = args.arms.split(",")
    t0 = time.perf_counter()
    for name in args.tables.split(","):
        if name == "clean":
            table_clean(arms, args.seeds)
        elif name == "clean-distance":
            table_clean(arms, args.seeds, with_distance=True)
        elif name == "other-tool":
            table_other_tool(args.other_arms.split(","), args.seeds, [int(v) for v in args.offsets.split(",")])
        elif name == "bound":
            table_bound(arms, args.seeds)
        print()
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
