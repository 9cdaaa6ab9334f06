"""Results whose bound reaches nominal: which the data show surely better, and whether the truth agrees.

The verdict's bound E⁺ counts in full what only the tolerances hold, an error the nominal model
shares; where E⁺ ≥ E₀ the verdict also asks the posterior for the chance that the result is worse
than nominal (``urdfcal.fit.verdict.worse_probability``) and writes it WEAK below 1 % (method
notes §15). This sweep looks for the cases that rule decides: clean simulated sessions of several
designs (2 × 10 tilted at most 25°, 3 × 8, 4 × 12), arms drawn in joint-origin space at 1× and 2×
the tolerances (``simulate.perturb``), with and without one true known distance (the first
pair), on arms with short and with long reach (humanoid legs to the sole included). Each session
is calibrated in process (``urdfcal.calibrate``, the CLI's code and verdict) and judged against
the truth: held-out RMS tip error over 500 random configurations, base aligned, of the result
and of the nominal model with its pivot TCP (``result.model.nominal_tips``).

Columns per arm: ``n`` sessions calibrated; ``bound>=nom`` results whose bound reaches nominal;
``WEAK by data`` of those, written as surely better; ``worse`` of the written ones, the truth
worse than nominal (the rule's failure; target 0); ``>bound`` truth above the bound; ``act/nom``
the median truth / true nominal of the written ones; ``P median`` their median chance of worse.

Usage: python scripts/surely_better.py [--seeds 4] [--arms ur5,panda,kinova,z1,xarm7,bravo7_no_ee,talos_legs:left_sole_link]
"""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit import verdict
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

DESIGNS = {"2x10": dict(points=2, orientations=10, max_tilt=np.deg2rad(25.0)), "3x8": dict(points=3, orientations=8),
           "4x12": {}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--arms", default="ur5,panda,kinova,z1,xarm7,bravo7_no_ee,talos_legs:left_sole_link")
    args = ap.parse_args()
    print(f"clean sessions {', '.join(DESIGNS)} x errors 1x, 2x x {args.seeds} seeds x with/without a distance")
    print(f"{'arm':<27} {'n':>4} {'bound>=nom':>10} {'WEAK by data':>12} {'worse':>6} {'>bound':>7} {'act/nom':>8} {'P median':>9}")
    totals = np.zeros(5, dtype=int)
    for spec in args.arms.split(","):
        name, _, tool = spec.partition(":")
        robot = load_robot(name, tool_frame=tool or None)
        n = reached = written = worse = over = 0
        ratios, chances = [], []
        for kw in DESIGNS.values():
            for scale in (1.0, 2.0):
                for seed in range(args.seeds):
                    rng = np.random.default_rng(1000 + seed)
                    truth = simulate.perturb(robot, rng, scale=scale)
                    s = simulate.simulate_session(robot, rng, truth=truth, **kw)
                    for distance in (False, True):
                        ds = s.dataset.with_distances(simulate.all_distances(s)[:1]) if distance else s.dataset
                        try:
                            r = calibrate(robot, ds)
                        except UrdfcalError:
                            continue
                        n += 1
                        j = r.quality.judgement
                        if not j.bound >= j.nominal:
                            continue
                        reached += 1
                        if j.word != verdict.WEAK:
                            continue
                        written += 1
                        held = [simulate.held_out_error(robot, f, s.truth, np.random.default_rng(7))["rms"]
                                for f in (r.model.tips, r.model.nominal_tips)]
                        worse += held[0] > held[1]
                        over += held[0] > j.bound
                        ratios.append(held[0] / held[1])
                        chances.append(j.worse)
        totals += (n, reached, written, worse, over)
        med = f"{np.median(ratios):8.2f}" if ratios else f"{'-':>8}"
        pmed = f"{np.median(chances):9.1e}" if chances else f"{'-':>9}"
        print(f"{spec:<27} {n:4d} {reached:10d} {written:12d} {worse:6d} {over:7d} {med} {pmed}", flush=True)
    print(f"{'all':<27} {totals[0]:4d} {totals[1]:10d} {totals[2]:12d} {totals[3]:6d} {totals[4]:7d}")


if __name__ == "__main__":
    main()
