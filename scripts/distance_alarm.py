"""Known distances on simulated sessions: correct ones refused (false alarms), the scale's predicted
σ against its spread, and slips caught.

Per arm, seed and error scale (×1, ×2 of perturb's 1 mm / 0.1° / 0.3° origin errors): a clean
4 × 12 session (0.1 mm touch, 20 µrad encoders) calibrated
- with the true distance of the longest pair alone (``one``): refused (|z| > 3.3), noted (2 < |z| ≤ 3.3) or
  accepted; z = (given − predicted)/σ of the scale test (refused ones included). If σ is right, z
  has unit spread: ``std z`` is actual/predicted (target 0.7–1.4);
  ``WEAK``: of those, how many calibrate's verdict calls WEAK (a noted distance puts the scale
  error a slip would leave into the bound);
- with it and the longest pair sharing a point with it (``two``), which check each other
  (leave-one-out);
- with ``--slip-mm`` added to the longest (``one+slip``, ``two+slip``): caught (refused), noted, or silent.

Usage: python scripts/distance_alarm.py [--seeds 10] [--arms ur5,panda] [--scales 1,2] [--slip-mm 3]
"""

from __future__ import annotations

import argparse
import re
from dataclasses import replace

import numpy as np

from urdfcal.design import simulate
from urdfcal.errors import DataError
from urdfcal.fit import checks
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

ARMS = ["ur5", "panda", "kinova", "z1", "xarm7"]


def _run(robot, dataset):
    """('refused' | 'noted' | 'ok', z values, relative σ of the tests, first note or error, WEAK verdict)."""
    try:
        res = calibrate(robot, dataset)
    except DataError as exc:
        found = re.search(r"\(([+-][0-9.]+) sigma", str(exc))
        return "refused", [float(found.group(1))] if found else [], [], str(exc), False
    tests = res.quality.distance_tests
    z = [t.z for t in tests]
    rel = [t.std / t.given for t in tests]
    flagged = [n for n in res.quality.notes if "sigma from" in n]
    return ("noted" if flagged else "ok"), z, rel, (flagged[0] if flagged else ""), bool(res.quality.weak)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--scales", default="1,2", help="error scales of the true arms")
    ap.add_argument("--slip-mm", type=float, default=3.0)
    args = ap.parse_args()
    scales = [float(v) for v in args.scales.split(",")]
    print(f"clean 4 x 12 sessions, {args.seeds} seeds x errors {args.scales}; refuse |z| > {checks.DISTANCE_Z_LIMIT}, "
          f"note |z| > {checks.DISTANCE_Z_WARN}; slip +{args.slip_mm:g} mm on the longest pair")
    print(f"{'arm':<8} {'x':>3} {'one: refused/noted/n':>21} {'WEAK':>4} {'std z':>6} {'pred sigma %':>12} "
          f"{'two: refused/noted':>19} {'one+slip: caught/noted':>23} {'two+slip: caught/noted':>23}")
    totals = np.zeros(3, dtype=int)
    example = ""
    for a, name in enumerate(args.arms.split(",")):
        robot = load_robot(name)
        for i, scale in enumerate(scales):
            one, two, slip1, slip2 = [], [], [], []
            zs, rels, weak = [], [], 0
            for seed in range(args.seeds):
                # a stream of its own per arm and error scale: the same draws at x1 and x2 (or on two
                # similar arms) would make one unusual true arm count several times
                s = simulate.simulate_session(robot, np.random.default_rng([3000 + seed, a, i]), error_scale=scale)
                d = simulate.all_distances(s)
                d01 = max(d, key=lambda x: x.metres)  # the longest pair (~1 m on the UR5)
                d12 = max((x for x in d if x != d01 and {x.a, x.b} & {d01.a, d01.b}), key=lambda x: x.metres)
                slipped = replace(d01, metres=d01.metres + args.slip_mm * 1e-3)
                out, z, rel, _, is_weak = _run(robot, s.dataset.with_distances([d01]))
                one.append(out)
                weak += is_weak
                zs += z
                rels += rel
                two.append(_run(robot, s.dataset.with_distances([d01, d12]))[0])
                o, _, _, text, _ = _run(robot, s.dataset.with_distances([slipped]))
                slip1.append(o)
                if name == "ur5" and not example:
                    example = f"ur5 seed {seed} x{scale:g}, one distance {d01.metres:.4f} m + {args.slip_mm:g} mm: {o}: {text}"
                slip2.append(_run(robot, s.dataset.with_distances([slipped, d12]))[0])
            n = len(one)
            totals += [one.count("refused") + two.count("refused"), 2 * n, one.count("noted") + two.count("noted")]
            zs_arr = np.array(zs)
            print(f"{name:<8} {scale:3g} {one.count('refused'):>9}/{one.count('noted')}/{n:<9} {weak:4d} {np.std(zs_arr):6.2f} "
                  f"{100 * np.mean(rels):12.3f} {two.count('refused'):>12}/{two.count('noted'):<6} "
                  f"{slip1.count('refused'):>15}/{slip1.count('noted'):<7} "
                  f"{slip2.count('refused'):>15}/{slip2.count('noted'):<7}")
    print(f"correct distances refused: {totals[0]} of {totals[1]} sessions ({100 * totals[0] / max(totals[1], 1):.1f} %), "
          f"noted {totals[2]}")
    if example:
        print(example)


if __name__ == "__main__":
    main()
