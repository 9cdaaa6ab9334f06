"""Is the verdict honest? Simulated sessions of several sizes, with and without a known distance:
how often a result that is not weak (``calibrate`` would exit 0) is worse than half the nominal
error against the truth (``bad`` — the target is none), and how often a clearly good result
(< 0.35x nominal) is called weak (``cautious``).

Usage: python scripts/verdict.py [--seeds 6] [--arms panda,ur5,kinova,z1]
"""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

SHAPES = ((2, 10, 25.0), (3, 8, 40.0), (4, 12, 40.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--arms", default="panda,ur5,kinova,z1")
    args = ap.parse_args()
    print(f"{'arm':<8} {'session':<14} {'distance':>8} {'runs':>5} {'weak':>5} {'bad':>4} {'cautious':>8} "
          f"{'actual/nominal median':>22}")
    total_bad = 0
    for arm in args.arms.split(","):
        robot = load_robot(arm)
        for points, orientations, tilt in SHAPES:
            for with_distance in (False, True):
                weak = bad = cautious = 0
                ratios = []
                for seed in range(args.seeds):
                    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points,
                                                  orientations=orientations, max_tilt=np.deg2rad(tilt))
                    ds = s.dataset.with_distances(simulate.all_distances(s)[:1] if with_distance else [])
                    r = calibrate(robot, ds)

                    def held_out(tips):
                        return simulate.held_out_error(robot, tips, s.truth, np.random.default_rng(7), 400)["rms"]

                    ratio = held_out(r.model.tips) / held_out(r.model.nominal_tips)
                    ratios.append(ratio)
                    weak += r.quality.weak
                    bad += (not r.quality.weak) and ratio > 0.5
                    cautious += r.quality.weak and ratio < 0.35
                total_bad += bad
                print(f"{arm:<8} {f'{points} x {orientations}, {tilt:.0f} deg':<14} {'yes' if with_distance else 'no':>8} "
                      f"{args.seeds:5d} {weak:5d} {bad:4d} {cautious:8d} {np.median(ratios):22.2f}")
    print(f"exit 0 with an arm worse than half nominal: {total_bad}")


if __name__ == "__main__":
    main()
