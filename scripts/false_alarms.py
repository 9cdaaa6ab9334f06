"""False alarms measured: how often each test refuses or flags a *correct* session, beside the rate
it claims; and the verdict's bound on the same sessions (coverage, bound / actual).

Sessions: simulated clean pivot sessions (``--points`` × ``--orientations``, 0.1 mm touch, 20 µrad
encoders) on true arms drawn in joint-origin space (:func:`urdfcal.design.simulate.perturb`: each
joint origin's translation, rotation and zero off by 1 mm / 0.1° / 0.3° × ``--errors``), the
arms cycling through ``--arms``. Each session is calibrated twice, with the true distance of the
longest pair alone (``one``) and with it and the longest pair sharing a point with it (``two``).

Tests (a correct session must pass each; the claimed rate is the one the code states):
- ``distance refused (one)``: the single distance's scale test, |z| > DISTANCE_Z_LIMIT; the
  refusal message says "about once in 1000".
- ``distance refused (two)``: either of two distances (leave-one-out), the same limit each.
- ``distance flagged (one)``: |z| > DISTANCE_Z_WARN, a note (two-sided normal: 4.6 %).
- ``point dropped / rows left out by the cross-validation``: crossval's ALPHA per session (an upper
  bound: the structure factor makes the test stricter).
- ``rows left out as gross errors`` (fit stage) and ``rows left out at screening``: outliers'
  ALPHA per session for a heavy-tailed session (an upper bound for Gaussian noise).
- ``NOT-BETTER for noise beyond NOISE_LIMIT``: never expected at 0.1 mm.

Then the bound of the ``one`` sessions against the truth (held-out tip error, base aligned, 500
configurations): coverage (actual ≤ bound) and the median bound / actual.

Usage: python scripts/false_alarms.py [--sessions 1000] [--arms ur5,panda,z1,kinova,xarm7] [--errors 1]
                                      [--points 4] [--orientations 12] [--jobs 2]
"""

from __future__ import annotations

import argparse
import math
import os
import re
from multiprocessing import get_context

import numpy as np

ARMS = ["ur5", "panda", "z1", "kinova", "xarm7"]


def _session(args_tuple):
    """One session: (arm, seed) → dict of what fired and the bound figures."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    arm, seed, errors, points, orientations = args_tuple
    from urdfcal.design import simulate
    from urdfcal.errors import CalibrationError, DataError
    from urdfcal.fit import checks, verdict
    from urdfcal.fit.calibration import calibrate
    from urdfcal.model.robot import load_robot

    robot = _ROBOTS.setdefault(arm, load_robot(arm))
    rng = np.random.default_rng(seed)
    truth = simulate.perturb(robot, rng, errors)
    s = simulate.simulate_session(robot, rng, points=points, orientations=orientations, truth=truth)
    dists = sorted(simulate.all_distances(s), key=lambda d: -d.metres)
    first = dists[0]
    second = next(d for d in dists[1:] if {d.a, d.b} & {first.a, first.b})
    out = {"arm": arm}
    for key, chosen in (("one", [first]), ("two", [first, second])):
        ds = s.dataset.with_distances(chosen)
        try:
            r = calibrate(robot, ds)
        except DataError as exc:
            out[key] = {"refused": "disagrees with" in str(exc), "error": str(exc)[:200]}
            z = re.search(r"\(([+-][0-9.]+) sigma", str(exc))
            out[key]["z"] = [float(z.group(1))] if z else []
            continue
        except CalibrationError as exc:
            out[key] = {"refused": False, "error": str(exc)[:200], "z": []}
            continue
        q = r.quality
        stages = {rej.stage for rej in r.rejections}
        rec = {"refused": False, "z": [t.z for t in q.distance_tests], "word": q.verdict_outcome(),
               "crossval": "crossval" in stages, "gross": "fit" in stages, "screen": "screen" in stages,
               "noise": r.uncertainty.sigma > verdict.NOISE_LIMIT, "bound": q.bound,
               "expected": q.predicted_workspace_rms, "nominal": q.nominal_workspace_rms,
               "flagged": any(abs(t.z) > checks.DISTANCE_Z_WARN for t in q.distance_tests)}
        if key == "one":
            rec["actual"] = simulate.held_out_error(robot, r.model.tips, truth, np.random.default_rng(seed + 7))["rms"]
        out[key] = rec
    return out


_ROBOTS: dict = {}


def _upper(k: int, n: int) -> float:
    """One-sided 95 % upper bound of a rate from k events in n (Wilson score)."""
    if n == 0:
        return math.nan
    p, z = k / n, 1.645
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre + half) / (1 + z * z / n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=1000)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--errors", type=float, default=1.0)
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--orientations", type=int, default=12)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed0", type=int, default=0)
    args = ap.parse_args()
    from urdfcal.fit import checks, crossval, outliers

    arms = args.arms.split(",")
    jobs = [(arms[i % len(arms)], args.seed0 + i, args.errors, args.points, args.orientations)
            for i in range(args.sessions)]
    with get_context("fork").Pool(args.jobs) as pool:
        rows = pool.map(_session, jobs, chunksize=4)
    n = len(rows)

    def count(key, field):
        return sum(1 for r in rows if r[key].get(field))

    one_refused = count("one", "refused")
    two_refused = count("two", "refused")
    print(f"{n} correct sessions ({args.points} x {args.orientations}, errors x{args.errors:g}, arms {args.arms}); "
          "each calibrated with one and with two true distances")
    print(f"{'test':<58} {'claimed':>9} {'fired':>7} {'observed':>9} {'95% upper':>9}")
    table = [
        (f"distance refused, one distance (|z| > {checks.DISTANCE_Z_LIMIT})", "0.10 %", one_refused),
        (f"distance refused, two distances (either, |z| > {checks.DISTANCE_Z_LIMIT})", "0.20 %", two_refused),
        (f"distance flagged in the notes, one distance (|z| > {checks.DISTANCE_Z_WARN})", "4.55 %",
         count("one", "flagged")),
        ("cross-validation left rows or a point out (one distance)", f"<= {crossval.ALPHA * 100:.2f} %",
         count("one", "crossval")),
        ("rows left out as gross errors after the fit (one distance)", f"<= {outliers.ALPHA * 100:.2f} %",
         count("one", "gross")),
        ("rows left out at screening (one distance)", "~0", count("one", "screen")),
        ("NOT-BETTER: noise beyond the limit (one distance)", "0", count("one", "noise")),
        ("other refusals (CalibrationError), one distance", "0",
         sum(1 for r in rows if "error" in r["one"] and not r["one"]["refused"])),
    ]
    for name, claimed, k in table:
        print(f"{name:<58} {claimed:>9} {k:>7d} {100 * k / n:>8.2f}% {100 * _upper(k, n):>8.2f}%")
    z = np.array([v for r in rows for v in r["one"].get("z", [])])
    if len(z):
        print(f"single-distance z: std {z.std():.3f} (1 if its sigma is right), |z| > 3.3 in {np.mean(np.abs(z) > 3.3) * 100:.2f} %, "
              f"> 2 in {np.mean(np.abs(z) > 2) * 100:.2f} %")
    judged = [r["one"] for r in rows if "actual" in r["one"]]
    if judged:
        ratio = np.array([j["bound"] / j["actual"] for j in judged])
        covered = np.mean([j["actual"] <= j["bound"] for j in judged])
        words = {w: sum(1 for j in judged if j["word"] == w) for w in ("GOOD", "WEAK", "NOT-BETTER")}
        worse = sum(1 for j in judged if j["word"] != "NOT-BETTER" and j["actual"] > j["nominal"])
        print(f"one distance, {len(judged)} judged: bound covers the actual error in {covered * 100:.1f} %; bound / actual "
              f"median {np.median(ratio):.2f} (p90 {np.percentile(ratio, 90):.2f}); words {words}; written but worse "
              f"than the nominal reference: {worse}")
        for arm in arms:
            sub = [j for r, j in zip([r for r in rows if "actual" in r["one"]], judged) if r["arm"] == arm]
            if sub:
                rr = np.array([j["bound"] / j["actual"] for j in sub])
                print(f"  {arm:<8} {len(sub):4d} sessions: covered {np.mean([j['actual'] <= j['bound'] for j in sub]) * 100:5.1f} %, "
                      f"bound/actual median {np.median(rr):.2f}")


if __name__ == "__main__":
    main()
