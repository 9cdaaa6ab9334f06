"""Is the verdict honest? Clean simulated 4 x 12 sessions (0.1 mm touch, 20 µrad encoders), with
and without a known distance, arms within (x1) and twice (x2) their tolerances; every session is
calibrated in process (``urdfcal.calibrate``, the same code and verdict as ``urdfcal calibrate``)
and judged against the simulated truth (held-out tip error over 400 random configurations, base
aligned; ``nominal`` is the URDF with the pivot TCP on the same configurations).

Columns ``GOOD``, ``WEAK``, ``other``: the verdict's first word (``result.quality.verdict()``,
read through scripts/bench_harness.py; ``other`` is a third word such as REFUSED); ``raised``:
``calibrate`` refused with an error (e.g. a distance); ``written`` / ``refused``: how the CLI
would end without flags (exit 0 with a URDF, or exit 2) — today only GOOD is written; once the
CLI has ``--require-good`` (three outcomes) GOOD and WEAK are. Then:
- ``false ref``: refused although the calibrated model beats nominal on the held-out truth;
- ``withheld``: refused although the result's own bound (the verdict's "up to" figure) is below
  its own nominal figure — a sure improvement by the verdict's own numbers (method §15: write it);
- ``>nom``: written and not better than nominal (target 0); ``>0.5x``: written and worse than
  half nominal (allowed for WEAK); ``GOOD>0.5x``: GOOD but worse than half nominal (a wrong claim);
- ``act<=bound``: the actual error is within the "up to" figure (target >= 95 % with and without
  a distance; over every session that returned a result, written or not);
- ``dist ref``: a correct distance refused (target <= 1 %);
- ``act/nom``, ``act/bnd``: median actual / nominal error, actual / bound.
Targets (issue 23): correct distances refused <= 1 %; clean no-distance sessions written >= 95 %;
written results worse than nominal: 0; actual <= bound >= 95 %. A line is printed per violation,
also for any session where the outcome read from the verdict differs from the exit status of
``urdfcal calibrate`` itself on the same data (``--cli-check`` seeds per arm and scale).

Runs 5 arms x 10 seeds x errors x1, x2 x with/without a distance = 200 calibrations in about two
minutes on a quiet 2-core machine.

Usage: python scripts/verdict.py [--seeds 10] [--arms ur5,panda,kinova,z1,xarm7] [--errors 1,2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict

import numpy as np
from bench_harness import attempt, bound, cli_calibrate, held_out, nominal_reference, nominal_tips, three_outcomes

from urdfcal.design import simulate
from urdfcal.errors import CalibrationError
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot

ARMS = "ur5,panda,kinova,z1,xarm7"
COLUMNS = ("runs", "GOOD", "WEAK", "other", "raised", "written", "refused", "false ref", "withheld", ">nom", ">0.5x", "GOOD>0.5x",
           "act<=bound", "dist ref")


def judge(robot, ds, truth) -> dict:
    """One session: outcome, its figures and the truth's."""
    run = attempt(calibrate, robot, ds)
    nominal = held_out(robot, nominal_tips(robot, ds), truth, 400)
    row = {"outcome": run.outcome, "word": run.word, "raised": run.result is None, "message": run.error, "nominal": nominal,
           "distance": bool(ds.distances)}
    if run.result is not None:
        q = run.result.quality
        row.update(actual=held_out(robot, run.result.model.tips, truth, 400), bound=bound(q),
                   own_nominal=nominal_reference(q))
    return row


def counts(rows: list[dict]) -> dict:
    c = defaultdict(int)
    for r in rows:
        c["runs"] += 1
        if r["word"] is not None:
            c[r["word"] if r["word"] in ("GOOD", "WEAK") else "other"] += 1
        c["raised"] += r["raised"]
        has = "actual" in r
        refused, written = r["outcome"] == "refused", r["outcome"] != "refused"
        c["written"] += written
        c["refused"] += refused
        c["false ref"] += refused and has and r["actual"] < r["nominal"]
        c["withheld"] += refused and has and r["bound"] < r["own_nominal"]
        c[">nom"] += written and r["actual"] >= r["nominal"]
        c[">0.5x"] += written and r["actual"] > 0.5 * r["nominal"]
        c["GOOD>0.5x"] += written and r["word"] == "GOOD" and r["actual"] > 0.5 * r["nominal"]
        c["with bound"] += has
        c["act<=bound"] += has and r["actual"] <= r["bound"]
        c["dist ref"] += r["distance"] and r["raised"] and "distance" in r["message"].lower()
        c["with distance"] += r["distance"]
    return c


def line(label: str, distance: str, rows: list[dict]) -> str:
    c = counts(rows)
    ratios = [r["actual"] / r["nominal"] for r in rows if "actual" in r]
    to_bound = [r["actual"] / r["bound"] for r in rows if "actual" in r]
    cells = [f"{c[k]:>{max(len(k), 4)}d}" for k in COLUMNS[:-2]]
    cells.append(f"{c['act<=bound']:>4d}/{c['with bound']:<5d}")
    cells.append(f"{c['dist ref']:>8d}")
    med = f"{np.median(ratios):7.2f}" if ratios else "    nan"
    med_bound = f"{np.median(to_bound):7.2f}" if to_bound else "    nan"
    return f"{label:<7} {distance:<8} " + " ".join(cells) + f" {med} {med_bound}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--arms", default=ARMS)
    ap.add_argument("--errors", default="1,2", help="true error scales, comma separated (default 1,2)")
    ap.add_argument("--cli-check", type=int, default=1,
                    help="seeds per arm and scale also run through `urdfcal calibrate` to check the outcome (default 1)")
    args = ap.parse_args()
    scales = [float(x) for x in args.errors.split(",")]
    t0 = time.perf_counter()
    rows: dict[tuple[str, bool], list[dict]] = defaultdict(list)
    skipped, disagree, checked = [], [], 0
    tmp = tempfile.TemporaryDirectory()
    for arm in args.arms.split(","):
        robot = load_robot(arm)
        for scale in scales:
            for seed in range(args.seeds):
                try:
                    s = simulate.simulate_session(robot, np.random.default_rng([seed, int(round(10 * scale))]),
                                                  error_scale=scale)
                except CalibrationError as exc:
                    skipped.append(f"{arm} x{scale:g} seed {seed}: {str(exc).splitlines()[0]}")
                    continue
                for with_distance in (False, True):
                    ds = s.dataset.with_distances(simulate.all_distances(s)[:1] if with_distance else [])
                    r = judge(robot, ds, s.truth)
                    r.update(arm=arm, scale=scale, seed=seed)
                    rows[(arm, with_distance)].append(r)
                    if seed < args.cli_check:  # the adapter's reading against the CLI itself
                        rc, wrote, msg = cli_calibrate(robot, ds, tmp.name, f"{arm}-{scale:g}-{seed}-{with_distance}")
                        checked += 1
                        if (rc == 0) != (r["outcome"] != "refused") or wrote != (rc == 0):
                            disagree.append(f"{arm} x{scale:g} seed {seed} distance {with_distance}: predicted "
                                            f"{r['outcome']}, CLI exit {rc} ({msg[:100]})")
    rule = "GOOD, WEAK written; refused exit 2" if three_outcomes() else "GOOD written; WEAK and refused exit 2"
    print(f"verdict on clean 4 x 12 sessions: {len(args.arms.split(','))} arms x {args.seeds} seeds x errors "
          f"{', '.join(f'x{s:g}' for s in scales)} x with/without a distance (this CLI: {rule})")
    header = " ".join(f"{k:>{max(len(k), 4)}}" for k in COLUMNS[:-2])
    print(f"{'arm':<7} {'distance':<8} {header} {'act<=bound':>10} {'dist ref':>8} {'act/nom':>7} {'act/bnd':>7}")
    everything: list[dict] = []
    for (arm, with_distance), group in rows.items():
        print(line(arm, "yes" if with_distance else "no", group))
        everything += group
    for with_distance in (False, True):
        print(line("all", "yes" if with_distance else "no", [r for r in everything if r["distance"] == with_distance]))
    print(line("all", "both", everything))
    raised = [r for r in everything if r["raised"]]
    for r in raised[:12]:
        print(f"  raised: {r['arm']} x{r['scale']:g} seed {r['seed']} distance {'yes' if r['distance'] else 'no'}: "
              f"{r['message'][:150]}")
    for s in skipped:
        print("  skipped: " + s)
    print(f"{len(everything)} calibrations in {time.perf_counter() - t0:.0f} s; outcome checked against the CLI's exit "
          f"status on {checked}: {len(disagree)} disagree")
    tmp.cleanup()

    violations = []
    c_all, c_no = counts(everything), counts([r for r in everything if not r["distance"]])
    c_yes = counts([r for r in everything if r["distance"]])
    if c_yes["with distance"] and c_yes["dist ref"] > 0.01 * c_yes["with distance"]:
        violations.append(f"correct distances refused {c_yes['dist ref']}/{c_yes['with distance']} (target <= 1 %)")
    written_no = c_no["runs"] - c_no["refused"]
    if c_no["runs"] and written_no < 0.95 * c_no["runs"]:
        violations.append(f"clean no-distance sessions written {written_no}/{c_no['runs']} (target >= 95 %)")
    if c_all[">nom"]:
        violations.append(f"written results not better than nominal: {c_all['>nom']} (target 0)")
    if c_all["GOOD>0.5x"]:
        violations.append(f"GOOD results worse than 0.5x nominal (a wrong claim): {c_all['GOOD>0.5x']}")
    for name, c in (("without", c_no), ("with", c_yes)):
        if c["with bound"] and c["act<=bound"] < 0.95 * c["with bound"]:
            violations.append(f"actual <= bound {c['act<=bound']}/{c['with bound']} {name} a distance (target >= 95 %)")
    violations += [f"the outcome read from the verdict differs from the CLI: {d}" for d in disagree]
    for v in violations:
        print("target violated: " + v)
    if not violations:
        print("targets met")


if __name__ == "__main__":
    main()
