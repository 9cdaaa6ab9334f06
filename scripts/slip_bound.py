"""One known distance, right or slipped: what the verdict says and whether its bound holds.

Per arm and seed a clean 4 × 12 session (true arm drawn in joint-origin space) is calibrated with
the true distance of the longest pair alone, and with that distance ``--slip-mm`` too long. Against
the simulated truth (held-out tip error, base aligned): the bound's coverage and bound / actual,
the words, and for the slipped ones how many are refused, NOT-BETTER, WEAK or GOOD, and how many
written ones break their claim (actual above the bound, or above the true nominal error).

Usage: python scripts/slip_bound.py [--arms ur5,panda,z1,kinova,xarm7] [--seeds 20] [--slip-mm 10]
"""

from __future__ import annotations

import argparse
import os
from multiprocessing import get_context

import numpy as np


def _one(job):
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    arm, seed, slip = job
    import urdfcal
    from urdfcal.design import simulate

    robot = urdfcal.load_robot(arm)
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=4, orientations=12)
    d = max(simulate.all_distances(s), key=lambda d: d.metres)
    out = {}
    for key, extra in (("right", 0.0), ("slip", slip)):
        try:
            r = urdfcal.calibrate(robot, s.dataset.with_distances([(d.a, d.b, d.metres + extra)]))
        except urdfcal.DataError:
            out[key] = {"word": "REFUSED"}
            continue
        except urdfcal.CalibrationError:
            out[key] = {"word": "REFUSED"}
            continue
        rng = np.random.default_rng(seed + 99)
        actual = simulate.held_out_error(robot, r.model.tips, s.truth, rng)["rms"]
        nominal = simulate.held_out_error(robot, r.model.nominal_tips, s.truth, np.random.default_rng(seed + 99))["rms"]
        out[key] = {"word": r.quality.verdict_outcome(), "bound": r.quality.bound, "actual": actual,
                    "nominal": nominal, "z": r.quality.distance_tests[0].z}
    return arm, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="ur5,panda,z1,kinova,xarm7")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--slip-mm", type=float, default=10.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    arms = args.arms.split(",")
    jobs = [(arm, seed, args.slip_mm * 1e-3) for arm in arms for seed in range(args.seeds)]
    with get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(_one, jobs, chunksize=2)
    print(f"{args.seeds} seeds per arm, 4 x 12, the longest pair's distance; slipped: +{args.slip_mm:g} mm")
    print(f"{'arm':<8} | {'right: covered':>14} {'bound/actual':>12} {'GOOD/WEAK/NB/ref':>17} | "
          f"{'slipped: ref/NB/WEAK/GOOD':>26} {'written, claim broken':>21} {'GOOD, claim broken':>18}")
    for arm in [*arms, "all"]:
        sub = [o for a, o in rows if a == arm or arm == "all"]
        right = [o["right"] for o in sub if "actual" in o["right"]]
        cov = np.mean([r["actual"] <= r["bound"] for r in right]) if right else float("nan")
        ratio = np.median([r["bound"] / r["actual"] for r in right]) if right else float("nan")
        words = [o["right"]["word"] for o in sub]
        slipped = [o["slip"] for o in sub]
        sw = [o["word"] for o in slipped]
        written = [o for o in slipped if o["word"] in ("GOOD", "WEAK")]
        broken = sum(1 for o in written if o["actual"] > o["bound"] or o["actual"] > o["nominal"])
        good_broken = sum(1 for o in written if o["word"] == "GOOD" and (o["actual"] > o["bound"]))
        print(f"{arm:<8} | {cov * 100:>13.0f}% {ratio:>12.2f} "
              f"{words.count('GOOD'):>5}/{words.count('WEAK')}/{words.count('NOT-BETTER')}/{words.count('REFUSED'):<4} | "
              f"{sw.count('REFUSED'):>11}/{sw.count('NOT-BETTER')}/{sw.count('WEAK')}/{sw.count('GOOD'):<8} "
              f"{broken:>21} {good_broken:>18}")


if __name__ == "__main__":
    main()
