"""Accuracy table on simulated sessions: nominal, urdfcal, and the best the data allows.

Per arm and seed: 4 points × 12 orientations, 0.1 mm touch and 20 µrad encoder noise, one known
distance. Held-out tip error (RMS over 500 random configurations, base aligned) of
- nominal: the URDF with the pivot TCP,
- urdfcal: the default (MAP) calibration, and urdfcal --no-prior (ML),
- truth-ML: the maximum-likelihood fit started from the truth (the best the data allows),
- plain: scipy LM over 6-DoF placement errors with a finite-difference Jacobian,
plus a noise-free run of urdfcal, urdfcal with the stated tolerances held fixed (``fixed``), and
``pred/act``: the predicted workspace error (``predicted_workspace_rms_mm``) over the measured one
(range over seeds), ``worse``: seeds where urdfcal is not below nominal.

``--errors 5`` simulates arms 5x out of tolerance; ``--short`` sessions of 2 points x 10
orientations tilted at most 25 deg, where ``floor`` is the MAP fit under the generating prior
(fixed tolerances) started at the truth.

Usage: python scripts/accuracy.py [--seeds 5] [--arms ur5,panda] [--errors 5] [--short]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from plain_lm import plain_calibrate

from urdfcal.design import simulate
from urdfcal.fit.calibration import Prior, calibrate
from urdfcal.model.robot import load_robot

ARMS = ["ur5", "panda", "kinova", "z1", "bravo7_no_ee"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--errors", type=float, default=1.0, help="true error scale (1: within tolerance)")
    ap.add_argument("--short", action="store_true", help="2 points x 10 orientations, tilt <= 25 deg")
    args = ap.parse_args()
    kw = dict(points=2, orientations=10, max_tilt=np.deg2rad(25.0)) if args.short else {}
    what = "short sessions (2 x 10, tilt 25 deg)" if args.short else "4 x 12 sessions"
    print(f"held-out tip error, RMS mm (mean over seeds), {what}, true errors x{args.errors:g}; "
          "ratio = urdfcal / truth-ML (short: / floor)")
    print(f"{'arm':<13} {'nominal':>8} {'urdfcal':>8} {'fixed':>8} {'urdf-ML':>8} {'truth-ML':>8} {'floor':>8} {'plain':>8} "
          f"{'ratio':>6} {'pred/act mean (range)':>21} {'noisefree um':>12} {'t_urdfcal s':>11} {'t_plain s':>9} {'worse':>5}")
    for name in args.arms.split(","):
        robot = load_robot(name)
        rows = []
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 + seed)
            s = simulate.simulate_session(robot, rng, error_scale=args.errors, **kw)
            s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
            ev = lambda tips: simulate.held_out_error(robot, tips, s.truth, np.random.default_rng(7))["rms"] * 1e3  # noqa: E731
            t0 = time.perf_counter()
            res = calibrate(robot, s.dataset)
            t_ours = time.perf_counter() - t0
            fixed = calibrate(robot, s.dataset, prior=Prior(adaptive=False)) if args.errors == 1 else res
            ml = calibrate(robot, s.dataset, prior=Prior(enabled=False))
            start = simulate.truth_parameters(robot, s.truth, rng)
            tml = calibrate(robot, s.dataset, prior=Prior(enabled=False), start=start)
            floor = calibrate(robot, s.dataset, prior=Prior(adaptive=False), start=start) if args.errors == 1 else tml
            t0 = time.perf_counter()
            plain, _ = plain_calibrate(robot, s.dataset)
            t_plain = time.perf_counter() - t0
            clean = simulate.simulate_session(robot, np.random.default_rng(2000 + seed), touch_sigma=0.0, encoder_sigma=0.0,
                                              error_scale=args.errors, **kw)
            clean.dataset = clean.dataset.with_distances(simulate.all_distances(clean)[:1])
            cres = calibrate(robot, clean.dataset)
            noisefree = simulate.held_out_error(robot, simulate.dh_tips(cres.model.chain, cres.model.params, cres.model.tcp), clean.truth, np.random.default_rng(7))["rms"] * 1e6
            ours = ev(simulate.dh_tips(res.model.chain, res.model.params, res.model.tcp))
            rows.append([
                ev(simulate.dh_tips(res.model.chain, res.model.chain.params, res.model.tcp_nominal)),
                ours,
                ev(simulate.dh_tips(fixed.model.chain, fixed.model.params, fixed.model.tcp)),
                ev(simulate.dh_tips(ml.model.chain, ml.model.params, ml.model.tcp)),
                ev(simulate.dh_tips(tml.model.chain, tml.model.params, tml.model.tcp)),
                ev(simulate.dh_tips(floor.model.chain, floor.model.params, floor.model.tcp)),
                ev(lambda a: plain.tips(robot, a)),
                res.quality.predicted_workspace_rms * 1e3 / ours,
                noisefree, t_ours, t_plain,
            ])
        R = np.array(rows)
        m = R.mean(axis=0)
        ref = m[5] if args.short else m[4]
        pa = f"{R[:, 7].mean():.2f} ({R[:, 7].min():.2f}-{R[:, 7].max():.2f})"
        worse = int(np.sum(R[:, 1] >= R[:, 0]))  # sessions where the calibration is not below nominal
        print(f"{name:<13} {m[0]:8.3f} {m[1]:8.3f} {m[2]:8.3f} {m[3]:8.3f} {m[4]:8.3f} {m[5]:8.3f} {m[6]:8.3f} "
              f"{m[1] / ref:6.3f} {pa:>17} {R[:, 8].max():12.2e} {m[9]:11.3f} {m[10]:9.2f} {worse:>5}")


if __name__ == "__main__":
    main()
