"""How `urdfcal check` does on simulated checks of simulated calibrations: its false-alarm rate,
its detection of a re-zeroed joint, and the new tool's TCP.

For each arm and seed, a calibration session (4 points x 12 orientations, one known distance,
errors drawn in joint-origin space by urdfcal.design.simulate) is calibrated as `urdfcal
calibrate` does, its URDF written and read back and its JSON report round-tripped; then check
sessions of 8 orientations are simulated on the *true* arm and checked as `urdfcal check` does:

- same arm, same tool, at a new point (and, with --point-from, re-touching calibration point p1),
  with the calibration report (noise and posterior) and with only a stated --touch-mm 0.1;
- one of joints 2-5 re-zeroed by --drift-deg (0.5) after the calibration, at a new point;
- a new tool (tip moved 20-40 mm in a random direction), same arm, at a new point.

Run:  OPENBLAS_NUM_THREADS=1 python scripts/check_rates.py            (about 2.5 min of CPU)
      python scripts/check_rates.py --arms panda --calibrations 2 --checks 8   (a quick look)
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

import urdfcal
from urdfcal.design.check_plan import plan_check, rezeroed, simulate_check, simulate_planned_check, tool_change, with_tool
from urdfcal.design.simulate import all_distances, simulate_session
from urdfcal.errors import UrdfcalError
from urdfcal.fit import check as ck
from urdfcal.fit.report import dumps
from urdfcal.model.robot import load_robot


def calibrated(robot, rng, folder: Path):
    """A simulated calibration: (session, calibrated URDF robot, its TCP, report dict)."""
    s = simulate_session(robot, rng, points=4, orientations=12)
    ds = s.dataset.with_distances(all_distances(s)[:1])
    result = urdfcal.calibrate(robot, ds)
    path = folder / f"{robot.name}.urdf"
    result.model.write_urdf(path, force=True)
    report = json.loads(dumps(result.report()))
    cal = load_robot(str(path), robot.base_frame, robot.tool_frame)
    return s, cal, ck.frame_tip(cal, "tcp"), report


def run(robot, cal, report, ds, known_label=None, stated=None):
    """The check as `urdfcal check` runs it (report: noise and posterior; ``stated``: touch noise only)."""
    T, axes, origins = ck.chain_screws(cal, ds.angles)
    if stated is not None:
        noise, model_cov = ck.CheckNoise(stated, ck.STATED_DOF), None
    else:
        noise = ck.report_noise(report)
        model_cov = ck.report_tip_covariance(robot, ck.report_model(robot, report), ds.angles, T)
    known = []
    if known_label is not None:
        entry = next(p for p in report["per_point"] if p["label"] == known_label)
        known = [ck.KnownPoint(0, np.array(entry["position"]), noise.sigma / math.sqrt(entry["samples"]))]
    return ck.check_session(T, ds.group, ds.n_points, ck.Screws(axes, origins, robot.prismatic), noise, known,
                            model_cov=model_cov)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="panda,ur5e,kinova,xarm7")
    ap.add_argument("--calibrations", type=int, default=8, help="calibrations per arm (seeds)")
    ap.add_argument("--checks", type=int, default=48, help="same-arm new-point checks per calibration")
    ap.add_argument("--drift-deg", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp())
    rows = []
    t_start = time.process_time()
    for arm in args.arms.split(","):
        robot = urdfcal.load_robot(arm)
        r = {"arm": arm, "same": [], "stated": [], "known": [], "drift": [], "tool": [], "detect": [], "named": [],
             "ambiguous": [], "tcp_err": [], "grades": [], "tool_known": [], "tcp_err_known": [],
             "planned_same": [], "planned_drift": [], "planned_named": [], "wrong": [], "by_T": [], "by_joint": [], "z": []}
        for c in range(args.calibrations):
            rng = np.random.default_rng([args.seed, c, sum(map(ord, arm))])
            try:
                s, cal, tcp_old, report = calibrated(robot, rng, folder)
            except UrdfcalError as exc:
                print(f"  {arm} seed {c}: calibration refused ({exc}); skipped")
                continue
            r["grades"].append(report["verdict"]["outcome"])
            for _ in range(args.checks):
                ds = simulate_check(robot, s.truth, rng)
                res = run(robot, cal, report, ds)
                r["same"].append(res.holds)
                r["by_T"].append(res.statistic > res.limit)
                r["by_joint"].append(res.joint_statistic > res.joint_limit)
                r["stated"].append(run(robot, cal, report, ds, stated=1e-4).holds)
                r["detect"].append([x.detectable for x in res.changes])
            g = 1  # re-touched about the point's middle orientation
            rows_g = s.dataset.angles[s.dataset.group == g]
            z = robot.frame_poses(rows_g)[:, :3, 2]
            ref = rows_g[int(np.argmax(z @ z.mean(axis=0)))]
            for _ in range(max(args.checks // 4, 1)):
                ds = simulate_check(robot, s.truth, rng, point=s.points[g], reference=ref, label="p1")
                r["known"].append(run(robot, cal, report, ds, known_label="p1").holds)
            # the planned check: designed on the nominal arm for the pointer's design tip (1 mm off the true one)
            planned = plan_check(robot, s.truth.tcp + rng.normal(0.0, 1e-3, 3), rng, pool=40).dataset()
            for _ in range(max(args.checks // 8, 1)):
                r["planned_same"].append(run(robot, cal, report, simulate_planned_check(robot, s.truth, rng, planned)).holds)
            for joint in (1, 2, 3, 4):  # joints 2-5
                for _ in range(max(args.checks // 8, 1)):
                    delta = np.deg2rad(args.drift_deg) * rng.choice([-1.0, 1.0])
                    drifted = rezeroed(robot, s.truth, joint, delta)
                    res = run(robot, cal, report, simulate_check(robot, drifted, rng))
                    r["drift"].append(not res.holds)
                    r["named"].append(res.explained_by == [joint])
                    r["ambiguous"].append(joint in res.explained_by and len(res.explained_by) > 1)
                    r["wrong"].append(bool(res.explained_by) and joint not in res.explained_by)
                    if res.explained_by == [joint]:
                        change = res.changes[joint]
                        r["z"].append((change.estimate - delta) / change.std)
                    res = run(robot, cal, report, simulate_planned_check(robot, drifted, rng, planned))
                    r["planned_drift"].append(not res.holds)
                    r["planned_named"].append(res.explained_by == [joint])
                    r["wrong"].append(bool(res.explained_by) and joint not in res.explained_by)
            for _ in range(max(args.checks // 4, 1)):
                change = tool_change(rng)
                ds = simulate_check(robot, with_tool(s.truth, s.truth.tcp + change), rng)
                res = run(robot, cal, report, ds)
                r["tool"].append(res.holds)
                r["tcp_err"].append(float(np.linalg.norm((res.tcp - tcp_old) - change)))
                ds = simulate_check(robot, with_tool(s.truth, s.truth.tcp + change), rng, point=s.points[g], reference=ref,
                                    label="p1")
                res = run(robot, cal, report, ds, known_label="p1")
                r["tool_known"].append(res.holds)
                r["tcp_err_known"].append(float(np.linalg.norm((res.tcp - tcp_old) - change)))
            print(f"  {arm} seed {c}: {report['verdict']['outcome']}, {time.process_time() - t_start:.0f} s CPU so far",
                  flush=True)
        rows.append(r)

    def rate(v) -> str:
        return f"{100 * np.mean(v):.1f}% of {len(v)}" if len(v) else "-"

    print("\nSame arm, same tool: HOLDS (limit set for a 1.0% false-alarm rate)")
    print(f"{'arm':<8} {'calibrations':<22} {'new point, report':>22} {'p1 re-touched':>18} {'planned':>16} "
          f"{'stated 0.1 mm only':>20}")
    for r in rows:
        grades = ", ".join(f"{g} {r['grades'].count(g)}" for g in sorted(set(r["grades"])))
        print(f"{r['arm']:<8} {grades:<22} {rate(r['same']):>22} {rate(r['known']):>18} {rate(r['planned_same']):>16} "
              f"{rate(r['stated']):>20}")
    every = [h for r in rows for h in r["same"] + r["known"] + r["planned_same"]]
    fa = 1.0 - float(np.mean(every))
    half = 1.96 * math.sqrt(max(fa * (1 - fa), 1e-12) / len(every))
    print(f"all, with the report: observed false-alarm rate {100 * fa:.2f}% of {len(every)} checks "
          f"(95% interval {100 * max(fa - half, 0):.2f}-{100 * (fa + half):.2f}%), stated 1.00%")
    by_t, by_j = (float(np.mean([x for r in rows for x in r[k]])) for k in ("by_T", "by_joint"))
    print(f"new point: DRIFTED by the scatter's test {100 * by_t:.2f}% (set for 0.50%), by a joint's own test "
          f"{100 * by_j:.2f}% (set for 0.50%)")

    print(f"\nOne of joints 2-5 re-zeroed by {args.drift_deg:g} deg (8 orientations at a new point: random, or "
          "planned by plan --check)")
    print(f"{'arm':<8} {'random: DRIFTED':>18} {'joint named':>16} {'among several':>16} {'planned: DRIFTED':>18} "
          f"{'joint named':>16} {'another named':>16}")
    for r in rows:
        print(f"{r['arm']:<8} {rate(r['drift']):>18} {rate(r['named']):>16} {rate(r['ambiguous']):>16} "
              f"{rate(r['planned_drift']):>18} {rate(r['planned_named']):>16} {rate(r['wrong']):>16}")
    print("(another named: the joints the check says could explain it leave out the one re-zeroed; random and "
          "planned checks together)")
    z = np.array([x for r in rows for x in r["z"]])
    print(f"named alone (random checks): the estimated change minus the true one, over its σ: mean {z.mean():+.2f}, "
          f"RMS {np.sqrt(np.mean(z**2)):.2f}, within 3σ {100 * np.mean(np.abs(z) <= 3):.1f}% of {len(z)}")

    print("\nNew tool (tip 20-40 mm elsewhere), same arm: HOLDS, and |reported TCP change - true change|")
    print(f"{'arm':<8} {'point':<12} {'HOLDS':>16} {'median mm':>10} {'95% mm':>8} {'max mm':>8} {'<= 0.5 mm':>16}")
    for r in rows:
        for where, holds, err in (("new", r["tool"], r["tcp_err"]), ("p1 (known)", r["tool_known"], r["tcp_err_known"])):
            e = np.array(err) * 1e3
            print(f"{r['arm']:<8} {where:<12} {rate(holds):>16} {np.median(e):10.3f} {np.percentile(e, 95):8.3f} "
                  f"{e.max():8.3f} {rate(e <= 0.5):>16}")

    print("\nSmallest zero change detected with 95% power by a random 8-orientation check at a new point "
          "(median over the checks, deg; '-': never seen)")
    for r in rows:
        d = np.rad2deg(np.median(np.array(r["detect"]), axis=0))
        print(f"{r['arm']:<8} " + " ".join(f"j{k + 1} {'-' if not np.isfinite(v) else f'{v:.3f}'}" for k, v in enumerate(d)))
    print(f"\n{time.process_time() - t_start:.0f} s CPU")


if __name__ == "__main__":
    main()
