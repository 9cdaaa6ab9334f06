"""How far one session's error may fall from its own expectation: the spread a prediction cannot remove.

``quality.predicted_workspace_rms`` is an expectation: the RMS workspace tip error over arms drawn
from the tolerances and over the touch noise, for the session as recorded. One session's actual
error is one draw of that. When the error lives in a few directions (a short session: what the two
points leave open is carried by the prior), the draw scatters as √(χ²_k/k) for small k, and no
prediction can put 90 % of single sessions within 0.5–2× of their actual error.

This script measures that spread directly. Per arm and design (the points, orientations and TCP
one seed draws), it simulates ``--draws`` sessions of that same design on arms drawn afresh from
the tolerances (``simulate.perturb``, the TCP held; the touch noise redrawn), calibrates each with
one true known distance (none with ``--no-distance``), and takes their held-out errors (RMS over 500 random configurations,
base aligned). E = the RMS of those errors: the design's expected error, what a perfect
prediction would say. Columns:

- ``pred/E``: urdfcal's prediction over E (median over the draws, range over designs);
- ``act/E in``: fraction of single sessions whose actual error is within 0.5–2× of E — the best
  any prediction can do on single seeds (E from all the design's draws, the session's own
  included: with few draws this flatters the perfect prediction, which then knows part of the
  answer);
- ``LOO in``: the same with E taken from the design's other draws only (a prediction that does
  not see the session it predicts; with few draws E's own sampling error then costs it a little);
- ``pred/act in``: the same fraction for urdfcal's own prediction (what ``accuracy.py`` counts);
- ``k``: the effective number of directions, 2 / var(act²/E²) (χ²_k/k has variance 2/k).

Usage: python scripts/prediction_spread.py [--designs 3] [--draws 20] [--arms ur5,panda,kinova,z1,bravo7_no_ee]
       [--ordinary] [--no-distance]
(--ordinary: 4 points x 12 orientations instead of the short 2 x 10 tilted at most 25 deg;
--no-distance: calibrated without the known distance, the length scale then one direction the
nominal lengths carry.)
"""

from __future__ import annotations

import argparse

import numpy as np

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=3)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--arms", default="ur5,panda,kinova,z1,bravo7_no_ee")
    ap.add_argument("--ordinary", action="store_true")
    ap.add_argument("--no-distance", action="store_true", help="no known distance (the scale from the nominal lengths)")
    args = ap.parse_args()
    kw = {} if args.ordinary else dict(points=2, orientations=10, max_tilt=np.deg2rad(25.0))
    what = "4 x 12 sessions" if args.ordinary else "short sessions (2 x 10, tilt 25 deg)"
    print(f"{what}, {'no known distance' if args.no_distance else 'one known distance'}; per design {args.draws} arms drawn from the tolerances; "
          f"{args.designs} designs per arm")
    print(f"{'arm':<13} {'sessions':>8} {'pred/E median (range)':>22} {'act/E in 0.5-2':>15} {'LOO in':>7} "
          f"{'pred/act in 0.5-2':>18} {'k':>6}")
    totals = {"best": [], "loo": [], "ours": []}
    for name in args.arms.split(","):
        robot = load_robot(name)
        pred_e, best_in, loo_in, ours_in, ks, n = [], [], [], [], [], 0
        for design in range(args.designs):
            tcp = simulate.perturb(robot, np.random.default_rng(5000 + design)).tcp
            act, pred = [], []
            for draw in range(args.draws):
                truth = simulate.perturb(robot, np.random.default_rng(9000 + 100 * design + draw), tcp=tcp)
                try:
                    s = simulate.simulate_session(robot, np.random.default_rng(5000 + design), truth=truth, **kw)
                    ds = s.dataset if args.no_distance else s.dataset.with_distances(simulate.all_distances(s)[:1])
                    r = calibrate(robot, ds)
                except UrdfcalError:
                    continue
                act.append(simulate.held_out_error(robot, r.model.tips, s.truth, np.random.default_rng(7))["rms"])
                pred.append(r.quality.predicted_workspace_rms)
            if len(act) < 3:
                continue
            act, pred = np.array(act), np.array(pred)
            E = float(np.sqrt(np.mean(act**2)))
            pred_e.append(float(np.median(pred / E)))
            best_in += list((act / E >= 0.5) & (act / E <= 2.0))
            E_loo = np.sqrt((np.sum(act**2) - act**2) / (len(act) - 1))
            loo_in += list((act / E_loo >= 0.5) & (act / E_loo <= 2.0))
            ratio = pred / act
            ours_in += list((ratio >= 0.5) & (ratio <= 2.0))
            v = float(np.var(act**2 / E**2))
            ks.append(2.0 / v if v > 0 else np.inf)
            n += len(act)
        totals["best"] += best_in
        totals["loo"] += loo_in
        totals["ours"] += ours_in
        rng_text = f"{np.median(pred_e):.2f} ({min(pred_e):.2f}-{max(pred_e):.2f})" if pred_e else "-"
        print(f"{name:<13} {n:8d} {rng_text:>22} {np.mean(best_in):15.0%} {np.mean(loo_in):7.0%} {np.mean(ours_in):18.0%} "
              f"{np.median(ks) if ks else np.nan:6.1f}", flush=True)
    n_all = len(totals["ours"])
    print(f"all ({n_all} sessions): single sessions within 0.5-2x of their expected error {np.mean(totals['best']):.1%} "
          f"(a perfect prediction; {np.mean(totals['loo']):.1%} with E from the other draws); of urdfcal's prediction "
          f"{np.mean(totals['ours']):.1%} (binomial standard error {np.sqrt(np.mean(totals['ours']) * (1 - np.mean(totals['ours'])) / max(n_all, 1)):.1%})")


if __name__ == "__main__":
    main()
