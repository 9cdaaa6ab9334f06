"""Benchmark of ``urdfcal record --source sim``: per arm and seed, plan a 3 x 8 session (known
distance p0-p1), record it from the simulated arm and operator, and compare with the truth.

Columns: wall time of the record loop [s] (unpaced), stream time it covered [s], rows captured,
labels right (point and planned row, against the order the operator visited them), capture
latency (wall time from the first sample after a hold ended to its capture; at --speed 1 it is
the real-time latency, unpaced it is processing only), held-out RMS error [mm] of the calibrated
recording and of the same poses written by hand (``simulate --plan``), their ratio.

    nice -n 10 .venv/bin/python scripts/record_benchmark.py --arms panda ur5 --seeds 3 [--speed 1]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from urdfcal.cli import record_commands
from urdfcal.design import simulate
from urdfcal.design.plan import PlanRequest, plan_session
from urdfcal.design.rehearsal import rehearse
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Distance, read_csv, write_csv


def held_out(robot, ds, truth) -> float:
    result = calibrate(robot, ds)
    tips = simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7))["rms"]


def one(arm: str, seed: int, speed: float, folder: Path) -> dict:
    robot = load_robot(arm)
    req = PlanRequest(tcp=np.array([0.0, 0.0, 0.1]), orientations=8, n_points=3, known_distance=True)
    plan = plan_session(robot, req, np.random.default_rng(seed)).dataset()
    plan_path, out = folder / f"{arm}-{seed}-plan.csv", folder / f"{arm}-{seed}-recorded.csv"
    write_csv(plan_path, plan, robot.joint_names)
    args = argparse.Namespace(robot=arm, base_frame=None, tool_frame=None, package_dir=[], xacro_arg=[],
                              allow_mesh_dir=[], source="sim", plan=plan_path, out=out, distance=[], serve=False,
                              resume=False, force=True, tol_mm=20.0, min_hold_s=0.5, max_speed=None, trim_s=0.1,
                              min_poses=4, speed=speed, seed=seed, touch_mm=0.1, encoder_urad=20.0, errors=1.0)
    if out.exists():
        out.unlink()
    printed = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(printed):
        record_commands.record(args)
    wall = time.perf_counter() - t0
    text = printed.getvalue()
    stream = float(re.search(r"\(([\d.]+) s of stream", text).group(1))
    lat = re.search(r"latency after the hold ended: median ([\d.]+) s, max ([\d.]+) s", text)
    got = read_csv(out, robot.joint_names)
    rows = [int(r) for r in re.findall(r"^# p\d+ planned row (\d+)", out.read_text(), re.M)]
    right = sum(1 for k, (lab, r) in enumerate(zip([got.labels[g] for g in got.group], rows))
                if r == k + 1 and lab == plan.labels[plan.group[k]])
    r = rehearse(robot, plan, np.random.default_rng(seed))
    d = simulate.all_distances(r.session)[0]
    known = [Distance(d.a, d.b, d.metres)]
    recorded = held_out(robot, got.with_distances(known), r.session.truth)
    by_hand = held_out(robot, r.session.dataset.with_distances(known), r.session.truth)
    return {"arm": arm, "seed": seed, "wall": wall, "stream": stream, "rows": len(got.angles), "right": right,
            "planned": len(plan.angles), "lat_med": float(lat.group(1)), "lat_max": float(lat.group(2)),
            "recorded": recorded * 1e3, "by_hand": by_hand * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", nargs="+", default=["panda", "ur5"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--speed", type=float, default=0.0, help="sim pacing (0: unpaced; 1: real time)")
    a = ap.parse_args()
    print(f"{'arm':<7} {'seed':>4} {'wall s':>7} {'stream s':>8} {'rows':>5} {'labels':>7} {'lat med':>7} {'lat max':>7} "
          f"{'rec mm':>7} {'hand mm':>7} {'ratio':>6}")
    ratios, walls = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for arm in a.arms:
            for seed in range(a.seeds):
                r = one(arm, seed, a.speed, Path(tmp))
                ratios.append(r["recorded"] / r["by_hand"])
                walls.append(r["wall"])
                print(f"{r['arm']:<7} {r['seed']:>4} {r['wall']:7.1f} {r['stream']:8.1f} {r['rows']:5d} "
                      f"{r['right']:>3}/{r['planned']:<3} {r['lat_med']:7.3f} {r['lat_max']:7.3f} {r['recorded']:7.3f} "
                      f"{r['by_hand']:7.3f} {ratios[-1]:6.3f}", flush=True)
    print(f"ratio recorded/by hand: median {np.median(ratios):.3f}, max {max(ratios):.3f}; "
          f"record loop wall time: median {np.median(walls):.1f} s, max {max(walls):.1f} s")


if __name__ == "__main__":
    main()
