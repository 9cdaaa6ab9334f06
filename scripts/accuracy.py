"""Accuracy table on simulated sessions: nominal, urdfcal, and independent references.

Per arm and seed: 4 points × 12 orientations, 0.1 mm touch and 20 µrad encoder noise, one known
distance. Held-out tip error (RMS over 500 random configurations, base aligned) of
- nominal: the URDF with the pivot TCP,
- urdfcal: the default (MAP) calibration; ``fixed``: with the stated tolerances held fixed;
  ``urdf-ML``: urdfcal --no-prior (maximum likelihood),
- truth-ML: urdfcal's maximum-likelihood fit started from the truth (the best the data allow
  without a prior),
- floor: urdfcal's own MAP objective (fixed tolerances) started from the truth. It is urdfcal's
  objective again, only started elsewhere, so urdfcal / floor is 1.000 by construction whenever
  both starts reach the same minimum: it measures the optimiser, not the objective. It is kept
  for comparison; the short-session reference is now ``Bayes``,
- Bayes: the MAP fit in joint-origin space under the prior the truth was drawn from
  (``simulate.perturb``'s σ's: 1 mm, 0.1°, 0.3° per joint times ``--errors``; 6-DoF origin
  error + zero offset per joint, tool tip and points free, exact noise model), started at
  nominal and solved by scipy.optimize.least_squares on models built by
  ``with_joint_placements`` (scripts/bench_harness.py ``bayes_fit``): independent of urdfcal's
  DH parametrisation, its prior and its LM,
- plain: scipy LM over 6-DoF placement errors with a finite-difference Jacobian, no prior,
plus ``u/tML`` and ``u/Bayes``: median over seeds of the per-seed ratio urdfcal / truth-ML and
urdfcal / Bayes (range in brackets; nan where a calibrate refused), ``pred/act``: the predicted workspace error
(``predicted_workspace_rms``) over the measured one (mean and range over seeds),
``noisefree um``: urdfcal on the same session shape without noise, ``worse``: seeds where
urdfcal is not below nominal, ``refused``: seeds where urdfcal's calibrate raised (counted as
not below nominal; the other columns are then means over the seeds that gave a result).

``--errors 5`` simulates arms 5x out of tolerance (the Bayes prior is 5x wider too); ``--short``
sessions of 2 points x 10 orientations tilted at most 25 deg.

Targets (issue 23; a line is printed for each one violated):
- 4 x 12 sessions: median urdfcal / truth-ML <= 0.95 (over all sessions);
- --errors 5: median urdfcal / truth-ML <= 1.10;
- --short: median urdfcal / Bayes <= 1.01 (redefined from 1.0: Bayes is told the true noise level,
  and the prior's shrinkage with an estimated one costs O(var σ̂²) that no rescaling removes);
- pred/act within 0.5-2 in every row (the row's mean, and 90 % of its seeds).

Usage: python scripts/accuracy.py [--seeds 5] [--arms ur5,panda] [--errors 5] [--short]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_harness import Attempt, attempt, bayes_fit, held_out, nominal_tips
from plain_lm import plain_calibrate

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit.calibration import Prior, calibrate
from urdfcal.model.robot import load_robot

ARMS = ["ur5", "panda", "kinova", "z1", "bravo7_no_ee"]


SHORT_BAYES_LIMIT = 1.01
"""Target of --short: median urdfcal / Bayes (the Bayes fit knows the true noise level)."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--errors", type=float, default=1.0, help="true error scale (1: within tolerance)")
    ap.add_argument("--short", action="store_true", help="2 points x 10 orientations, tilt <= 25 deg")
    args = ap.parse_args()
    kw = dict(points=2, orientations=10, max_tilt=np.deg2rad(25.0)) if args.short else {}
    what = "short sessions (2 x 10, tilt 25 deg)" if args.short else "4 x 12 sessions"
    print(f"held-out tip error, RMS mm (mean over {args.seeds} seeds), {what}, true errors x{args.errors:g}, "
          "one known distance")
    print(f"{'arm':<13} {'nominal':>8} {'urdfcal':>8} {'fixed':>8} {'urdf-ML':>8} {'truth-ML':>8} {'floor':>8} "
          f"{'Bayes':>8} {'plain':>8} {'u/tML (range)':>18} {'u/Bayes (range)':>18} {'pred/act mean (range)':>21} "
          f"{'noisefree um':>12} {'t_urdfcal s':>11} {'t_Bayes s':>9} {'t_plain s':>9} {'worse':>5} {'refused':>7}")
    all_tml, all_bayes, violations, n_refused = [], [], [], 0
    for name in args.arms.split(","):
        robot = load_robot(name)
        rows = []
        refused = 0
        for seed in range(args.seeds):
            rng = np.random.default_rng(1000 + seed)
            s = simulate.simulate_session(robot, rng, error_scale=args.errors, **kw)
            s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])

            def ev(tips, truth=s.truth):
                return held_out(robot, tips, truth) * 1e3

            def ev_fit(run):  # a calibrate that refused (raised) counts as nan
                return ev(run.result.model.tips) if run.result is not None else np.nan

            t0 = time.perf_counter()
            res = attempt(calibrate, robot, s.dataset)
            t_ours = time.perf_counter() - t0
            refused += res.result is None
            fixed = attempt(calibrate, robot, s.dataset, prior=Prior(adaptive=False)) if args.errors == 1 else res
            ml = attempt(calibrate, robot, s.dataset, prior=Prior(enabled=False))
            try:
                start = simulate.truth_parameters(robot, s.truth, rng)
            except UrdfcalError:
                start = None
            tml = attempt(calibrate, robot, s.dataset, prior=Prior(enabled=False), start=start) if start else Attempt(None)
            floor = (attempt(calibrate, robot, s.dataset, prior=Prior(adaptive=False), start=start) if start else Attempt(None)) \
                if args.errors == 1 else tml
            t0 = time.perf_counter()
            bayes = bayes_fit(robot, s.dataset, error_scale=args.errors)
            t_bayes = time.perf_counter() - t0
            t0 = time.perf_counter()
            plain, _ = plain_calibrate(robot, s.dataset)
            t_plain = time.perf_counter() - t0
            clean = simulate.simulate_session(robot, np.random.default_rng(2000 + seed), touch_sigma=0.0, encoder_sigma=0.0,
                                              error_scale=args.errors, **kw)
            clean.dataset = clean.dataset.with_distances(simulate.all_distances(clean)[:1])
            cres = attempt(calibrate, robot, clean.dataset)
            noisefree = ev(cres.result.model.tips, clean.truth) * 1e3 if cres.result is not None else np.nan
            ours = ev_fit(res)
            predicted = res.result.quality.predicted_workspace_rms * 1e3 if res.result is not None else np.nan
            rows.append([
                ev(nominal_tips(robot, s.dataset)),
                ours, ev_fit(fixed), ev_fit(ml), ev_fit(tml), ev_fit(floor),
                ev(lambda a: bayes.tips(robot, a)),
                ev(lambda a: plain.tips(robot, a)),
                predicted / ours,
                noisefree, t_ours, t_bayes, t_plain,
            ])
        R = np.array(rows)
        m = np.nanmean(R, axis=0)
        u_tml, u_bayes, pa = R[:, 1] / R[:, 4], R[:, 1] / R[:, 6], R[:, 8]
        all_tml += list(u_tml)
        all_bayes += list(u_bayes)
        n_refused += refused
        worse = int(np.sum(~(R[:, 1] < R[:, 0])))  # sessions where the calibration is not below nominal
        print(f"{name:<13} {m[0]:8.3f} {m[1]:8.3f} {m[2]:8.3f} {m[3]:8.3f} {m[4]:8.3f} {m[5]:8.3f} {m[6]:8.3f} {m[7]:8.3f} "
              f"{_median_range(u_tml):>18} {_median_range(u_bayes):>18} "
              f"{f'{np.nanmean(pa):.2f} ({np.nanmin(pa):.2f}-{np.nanmax(pa):.2f})':>21} {np.nanmax(R[:, 9]):12.2e} "
              f"{m[10]:11.3f} {m[11]:9.2f} {m[12]:9.2f} {worse:>5} {refused:>7}")
        inside = np.mean((pa >= 0.5) & (pa <= 2.0))
        if not 0.5 <= np.nanmean(pa) <= 2.0 or inside < 0.9:
            violations.append(f"{name}: pred/act mean {np.nanmean(pa):.2f}, {inside:.0%} of seeds within 0.5-2 "
                              "(target: mean within 0.5-2 and >= 90 % of seeds)")
    med_tml, med_bayes = np.nanmedian(all_tml), np.nanmedian(all_bayes)
    print(f"all sessions: median urdfcal / truth-ML {med_tml:.3f}, median urdfcal / Bayes {med_bayes:.3f} "
          f"({len(all_tml)} sessions)")
    if args.short:
        if not med_bayes <= SHORT_BAYES_LIMIT:
            violations.append(f"short sessions: median urdfcal / Bayes {med_bayes:.3f} > {SHORT_BAYES_LIMIT}")
    else:
        limit = 0.95 if args.errors == 1 else 1.10 if args.errors == 5 else None
        if limit is not None and not med_tml <= limit:
            violations.append(f"median urdfcal / truth-ML {med_tml:.3f} > {limit:.2f}")
    if n_refused:
        violations.append(f"urdfcal refused (raised) on {n_refused} clean sessions")
    for v in violations:
        print("target violated: " + v)
    if not violations:
        print("targets met")


def _median_range(x: np.ndarray) -> str:
    return f"{np.median(x):.3f} ({x.min():.2f}-{x.max():.2f})"


if __name__ == "__main__":
    main()
