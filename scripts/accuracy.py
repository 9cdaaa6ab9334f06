"""Accuracy table on simulated sessions: nominal, urdfcal, and the best the data allows.

Per arm and seed: 4 points × 12 orientations, 0.1 mm touch and 20 µrad encoder noise, one known
distance. Held-out tip error (RMS over 500 random configurations, base aligned) of
- nominal: the URDF with the pivot TCP,
- urdfcal: the default (MAP) calibration, and urdfcal --no-prior (ML),
- truth-ML: the maximum-likelihood fit started from the truth (the best the data allows),
- plain: scipy LM over 6-DoF placement errors with a finite-difference Jacobian,
plus a noise-free run of urdfcal. Usage: python scripts/accuracy.py [--seeds 5] [--arms ur5,panda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from plain_lm import plain_calibrate
from urdfcal import simulate
from urdfcal.calibrate import Prior, calibrate
from urdfcal.robot import load_robot

ARMS = ["ur5", "panda", "kinova", "z1", "bravo7_no_ee"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default=",".join(ARMS))
    args = ap.parse_args()
    print("held-out tip error, RMS mm (mean over seeds); ratio = urdfcal / truth-ML")
    print(f"{'arm':<13} {'nominal':>8} {'urdfcal':>8} {'urdf-ML':>8} {'truth-ML':>8} {'plain':>8} {'ratio':>6} "
          f"{'noisefree um':>12} {'t_urdfcal s':>11} {'t_plain s':>9}")
    for name in args.arms.split(","):
        robot = load_robot(name)
        rows = []
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 + seed)
            s = simulate.simulate_session(robot, rng)
            s.dataset.distances = simulate.all_distances(s)[:1]
            ev = lambda tips: simulate.held_out_error(robot, tips, s.truth, np.random.default_rng(7))["rms"] * 1e3  # noqa: E731
            t0 = time.perf_counter()
            res = calibrate(robot, s.dataset)
            t_ours = time.perf_counter() - t0
            ml = calibrate(robot, s.dataset, prior=Prior(enabled=False))
            start = simulate.truth_parameters(robot, s.truth, rng)
            tml = calibrate(robot, s.dataset, prior=Prior(enabled=False), start=start)
            t0 = time.perf_counter()
            plain, _ = plain_calibrate(robot, s.dataset)
            t_plain = time.perf_counter() - t0
            clean = simulate.simulate_session(robot, np.random.default_rng(2000 + seed), touch_sigma=0.0, encoder_sigma=0.0)
            clean.dataset.distances = simulate.all_distances(clean)[:1]
            cres = calibrate(robot, clean.dataset)
            noisefree = simulate.held_out_error(robot, simulate.dh_tips(cres.chain, cres.params, cres.tcp), clean.truth, np.random.default_rng(7))["rms"] * 1e6
            rows.append([
                ev(simulate.dh_tips(res.chain, res.chain.params, res.tcp_nominal)),
                ev(simulate.dh_tips(res.chain, res.params, res.tcp)),
                ev(simulate.dh_tips(ml.chain, ml.params, ml.tcp)),
                ev(simulate.dh_tips(tml.chain, tml.params, tml.tcp)),
                ev(lambda a: plain.tips(robot, a)),
                noisefree, t_ours, t_plain,
            ])
        m = np.mean(rows, axis=0)
        print(f"{name:<13} {m[0]:8.3f} {m[1]:8.3f} {m[2]:8.3f} {m[3]:8.3f} {m[4]:8.3f} {m[1] / m[3]:6.3f} "
              f"{np.max(np.array(rows)[:, 5]):12.2e} {m[6]:11.3f} {m[7]:9.2f}")


if __name__ == "__main__":
    main()
