"""Heavy-tailed touch noise: urdfcal against the fit that is told which rows were bad.

Per arm, ν and seed: a 4 points × 12 orientations session whose touch noise is multivariate
Student-t with ν degrees of freedom and the default scale (0.1 mm; ``simulate_session(...,
noise_df=ν)``), 20 µrad encoders, one true known distance (``--no-distance``: none, and the
held-out error is taken after a similarity alignment). Held-out tool-tip error (RMS over 500
random configurations, base aligned, mm, mean over seeds) of

- nominal: the URDF with the pivot TCP;
- plain: ``calibrate(..., reject_outliers=False)`` (no screening, no robust stage);
- urdfcal: the default ``calibrate``;
- oracle: ``calibrate(..., reject_outliers=False)`` on the session without the rows whose actual
  tip error (the true arm's tip at the recorded angles, minus the true point) exceeds
  ``--oracle-k`` × 0.1 mm: it is told which rows are bad and trusts the rest (the default
  ``calibrate`` would down-weight the rest's largest rows too, and so make the oracle worse and
  the ratio look better; before the Student-t weights both gave the same figures, as the
  Gaussian gate rarely opened on the truncated rows);
- ideal: the default ``calibrate`` whose robust stage is given the true ν and the true t-scale
  (``outliers.robust_fit(..., nu=ν, known_scale=0.1 mm)``): the Student-t maximum-likelihood fit
  with nothing left to estimate about the noise, what robust weights can at best do.

``ratio`` is urdfcal / oracle (of the means; per-seed range in brackets); ``rej`` the rows
rejected and ``dw`` the rows down-weighted below 0.5 (means per session); ``pred/act`` urdfcal's
predicted workspace error (``quality.predicted_workspace_rms``, a root-mean-square expectation)
over the RMS over seeds of its measured one, base aligned (with and without a distance: the
prediction includes the length scale's uncertainty), and in brackets the range of single seeds.
(Not the mean of per-seed ratios: without a distance 97 % of the predicted variance is the one
scale direction, the error of one session is |z| times its expectation, and E[1/|z|] diverges.) A session that any of
the three fits refuses (exit 2 in the CLI) is left out of the means and counted in ``refused``
(as ``urdfcal/oracle/plain``).

``ideal/o`` is ideal / oracle; ``u/ideal`` urdfcal / ideal (of the means; ± its standard error
from the paired seeds, by the delta method): the issue-30 target is ≤ 1.05. Eight seeds leave
this ratio a ±4–5 % sampling error (the 8-seed UR5 figures 1.06–1.11 became 1.01–1.04 with 24
seeds), hence the default of 24.

``--mistouch MM,...``: instead of Student-t noise, Gaussian touch noise (0.1 mm per axis) with
``--mistouched`` rows (4 of 48) touched MM mm off their point in a random direction
(``simulate_session(..., mistouches=, mistouch_distance=)``, an unseated ball). The oracle is
then told exactly which rows were mis-touched and fits the rest; there is no t model to be
ideal for, so that column is empty.

Usage: python scripts/heavy_tails.py [--seeds 24] [--arms ur5,panda] [--nu 3,4,5] [--oracle-k 3] [--no-distance]
       [--mistouch 0.3,0.5,1,5] [--mistouched 4]
"""

from __future__ import annotations

import argparse
import functools
import math

import numpy as np

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit import calibration, outliers
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

TOUCH_SIGMA = 1e-4


def _down_weighted(result) -> int:
    robust = getattr(result, "robust", None)  # absent in versions without robust weights
    return 0 if robust is None else int(np.sum(robust.weights < 0.5))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=24)
    ap.add_argument("--arms", default="ur5,panda")
    ap.add_argument("--nu", default="3,4,5")
    ap.add_argument("--oracle-k", type=float, default=3.0)
    ap.add_argument("--no-distance", action="store_true")
    ap.add_argument("--mistouch", default="", metavar="MM,...",
                    help="instead of Student-t noise: Gaussian noise and --mistouched rows this far off their point")
    ap.add_argument("--mistouched", type=int, default=4, help="rows mis-touched per session with --mistouch")
    args = ap.parse_args()
    mistouch = [float(v) * 1e-3 for v in args.mistouch.split(",") if v]
    similarity = args.no_distance
    noise = (f"Gaussian touch noise ({TOUCH_SIGMA * 1e3:g} mm) and {args.mistouched} rows mis-touched" if mistouch
             else f"Student-t touch noise (scale {TOUCH_SIGMA * 1e3:g} mm)")
    told = ("oracle leaves out the mis-touched rows" if mistouch else
            f"oracle leaves out rows with tip error > {args.oracle_k:g} x {TOUCH_SIGMA * 1e3:g} mm")
    print(f"held-out tip error, RMS mm (mean over {args.seeds} seeds), 4 x 12 sessions, {noise}, "
          f"{'no known distance' if similarity else 'one known distance'}; {told}"
          + ("; pred/act against the error with the base aligned (the scale error included)" if similarity else "")
          + "; pred/act = predicted RMS / RMS over seeds of the actual (single seeds in brackets)")
    print(f"{'arm':<7} {'mm' if mistouch else 'nu':>3} {'nominal':>8} {'plain':>8} {'urdfcal':>8} {'oracle':>8} {'ratio (range)':>20} "
          f"{'left out':>8} {'rej':>5} {'dw':>5} {'pred/act (range)':>17} {'refused':>8} {'ideal':>8} {'ideal/o':>8} {'u/ideal':>13}")
    for name in args.arms.split(","):
        robot = load_robot(name)
        for nu in (mistouch or [float(v) for v in args.nu.split(",")]):
            rows = []
            refused = {"ours": 0, "oracle": 0, "plain": 0}
            for seed in range(args.seeds):
                rng = np.random.default_rng(2000 + seed)
                s = (simulate.simulate_session(robot, rng, mistouches=args.mistouched, mistouch_distance=nu)
                     if mistouch else simulate.simulate_session(robot, rng, noise_df=nu))
                ds = s.dataset if similarity else s.dataset.with_distances(simulate.all_distances(s)[:1])

                def ev(result, nominal=False, aligned=similarity):
                    m = result.model
                    tips = simulate.dh_tips(m.chain, m.chain.params if nominal else m.params,
                                            m.tcp_nominal if nominal else m.tcp)
                    return simulate.held_out_error(robot, tips, s.truth, np.random.default_rng(7),
                                                   similarity=aligned)["rms"] * 1e3

                if mistouch:
                    bad = np.isin(np.arange(ds.n_samples), s.mistouched)
                else:
                    error = np.linalg.norm(s.truth.tips(robot, ds.angles) - s.points[ds.group], axis=1)
                    bad = error > args.oracle_k * TOUCH_SIGMA
                fits = {}
                for key, data, kw in (("ours", ds, {}), ("oracle", ds.subset(~bad), {"reject_outliers": False}),
                                      ("plain", ds, {"reject_outliers": False})):
                    try:
                        fits[key] = calibrate(robot, data, **kw)
                    except UrdfcalError:
                        refused[key] += 1
                if len(fits) < 3:
                    continue
                ideal = np.nan  # no Student-t model to be ideal for with --mistouch
                if not mistouch:
                    calibration.robust_fit = functools.partial(outliers.robust_fit, loss="t", nu=nu,
                                                               known_scale=TOUCH_SIGMA)
                    try:
                        ideal = ev(calibrate(robot, ds))
                    except UrdfcalError:
                        pass
                    finally:
                        calibration.robust_fit = outliers.robust_fit
                ours, plain, oracle = fits["ours"], fits["plain"], fits["oracle"]
                rows.append((ev(ours, nominal=True), ev(plain), ev(ours), ev(oracle), int(bad.sum()),
                             len(ours.outliers), _down_weighted(ours),
                             ours.quality.predicted_workspace_rms * 1e3, ideal, ev(ours, aligned=False)))
            a = np.array(rows, dtype=float)
            per_seed = a[:, 2] / a[:, 3]
            mean = a.mean(axis=0)
            ratio = f"{mean[2] / mean[3]:.3f} ({per_seed.min():.2f}-{per_seed.max():.2f})"
            single = a[:, 7] / a[:, 9]
            pred = (f"{np.sqrt(np.mean(a[:, 7] ** 2) / np.mean(a[:, 9] ** 2)):.2f} "
                    f"({single.min():.2f}-{single.max():.2f})")
            refusals = "/".join(map(str, refused.values()))
            ideal_mean = float(np.mean(a[:, 8])) if np.isfinite(a[:, 8]).any() else math.nan
            if mistouch or not math.isfinite(ideal_mean):
                ideal_text = "       -        -             -"
            else:
                both = np.isfinite(a[:, 8])
                u, i = a[both, 2], a[both, 8]
                r = float(u.mean() / i.mean())
                se = float(np.std(u - r * i, ddof=1) / (np.sqrt(len(u)) * i.mean())) if len(u) > 1 else math.nan
                ideal_text = f"{ideal_mean:8.3f} {ideal_mean / mean[3]:8.3f} {r:7.3f}±{se:.3f}"
            print(f"{name:<7} {nu * 1e3 if mistouch else nu:3g} {mean[0]:8.3f} {mean[1]:8.3f} {mean[2]:8.3f} {mean[3]:8.3f} {ratio:>20} "
                  f"{mean[4]:8.1f} {mean[5]:5.1f} {mean[6]:5.1f} {pred:>17} {refusals:>8} {ideal_text}", flush=True)


if __name__ == "__main__":
    main()
