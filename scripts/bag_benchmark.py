"""Benchmark of ``urdfcal import-bag`` / ``import-stream`` on simulated recordings.

Table 1 (scale): a ~10-minute UR5 session recorded at 500 Hz (>= 300,000 JointState messages,
plus a gripper joint) written with the rosbags writer as ROS 2 mcap, ROS 2 sqlite3, ROS 1 and a
stream CSV; each is imported by the CLI in a fresh process (wall time and peak memory include
starting Python and loading the robot).

Table 2 (accuracy): sessions at 100 Hz over several seeds, in order without a hint, in random
order with a TCP guess 2.5 cm off, in random order with the pivot search; columns: holds found
/ true, label accuracy (poses with the right point, up to renaming), and the held-out error of
calibrating the import divided by that of calibrating the hand-labelled CSV (same true holds,
true labels), judged against the simulated truth.

Usage: python scripts/bag_benchmark.py [--rate 500] [--minutes 10] [--seeds 3]
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from urdfcal.design import recording, simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session import bags
from urdfcal.session.data import Dataset, read_csv

GRIPPER = "robotiq_finger_joint"


def session_for(robot, rng, minutes: float, rate: float):
    """A 5-point session whose recording lasts about ``minutes`` (holds lengthened to fit)."""
    s = simulate.simulate_session(robot, rng, points=5, orientations=12)
    state = rng.bit_generator.state
    longest = 3.0
    for _ in range(6):
        rng.bit_generator.state = state
        rec = recording.simulate_recording(s.dataset.angles, rng, rate_hz=rate, hold_s=(1.5, longest), glitches=20,
                                           pauses=2, extra=1)
        if abs(rec.times[-1] - 60 * minutes) < 10:
            break
        longest = max(1.6, longest + 2 * (60 * minutes - rec.times[-1]) / len(rec.holds))
    return s, rec


def write_stream_csv(path: Path, names, rec) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *names])
        for t, row in zip(rec.times, rec.values):
            w.writerow([f"{t:.6f}", *(repr(float(v)) for v in row)])


def run_cli(args: list[str]) -> tuple[float, float, str]:
    """Wall time [s], peak RSS [MB] and stdout of ``urdfcal ARGS`` in a fresh process."""
    code = ("import resource, sys; from urdfcal.cli.main import main; rc = main(sys.argv[1:]); "
            "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"import failed: {proc.stderr.strip()}")
    rss = next(float(line.split()[1]) for line in proc.stderr.splitlines() if line.startswith("MAXRSS")) / 1024
    return wall, rss, proc.stdout


def label_accuracy(robot, angles, labels, csv_path):
    """(holds found once, poses labelled right up to renaming) of an imported CSV."""
    ds = read_csv(csv_path, robot.joint_names)
    dist = np.abs(ds.angles[:, None, :] - angles[None]).max(axis=2)
    match = dist.argmin(axis=1)
    close = dist[np.arange(len(match)), match] < 1e-4  # a row at a true held pose (not a pause)
    found = len(set(match[close].tolist()))
    # each imported point maps to its majority true point; a true point split in two counts its
    # larger part only
    mapping = {}
    for g in range(ds.n_points):
        truth = labels[match[(ds.group == g) & close]]
        if not len(truth):
            continue
        t = int(np.bincount(truth).argmax())
        mapping.setdefault(t, []).append(int(np.bincount(truth).max()))
    correct = sum(max(v) for v in mapping.values())
    return ds, found, correct


def held_out(robot, ds, truth) -> float:
    r = calibrate(robot, ds)
    tips = simulate.dh_tips(r.model.chain, r.model.params, r.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(99), 500)["rms"]


def scale_table(robot, args, tmp: Path) -> None:
    rng = np.random.default_rng(0)
    s, rec = session_for(robot, rng, args.minutes, args.rate)
    names = robot.joint_names + [GRIPPER]
    ns = 1_700_000_000 * 10**9 + np.round(rec.times * 1e9).astype(np.int64)
    n_true = int((rec.pose >= 0).sum())
    print(f"scale: {len(rec.times)} messages, {rec.times[-1] / 60:.1f} min at {args.rate:g} Hz, "
          f"{len(rec.holds)} holds ({n_true} on {s.dataset.n_points} points, {len(rec.holds) - n_true} pauses), "
          f"{args.cpus} CPU(s) visible")
    print("| recording | write s | size MB | import s | peak MB | holds found | poses kept | label accuracy |")
    print("|---|---|---|---|---|---|---|---|")
    for kind in (*bags.BAG_KINDS, "stream-csv"):
        path = tmp / ("big.bag" if kind == "ros1" else "big.csv" if kind == "stream-csv" else "big_" + kind)
        t0 = time.perf_counter()
        if kind == "stream-csv":
            write_stream_csv(path, names, rec)
        else:
            bags.write_joint_states(path, kind, "/joint_states", ns, names, rec.values, rec.velocities)
        write_s = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size
        out = tmp / f"{kind}.csv"
        command = ["import-stream", "ur5", str(path)] if kind == "stream-csv" else ["import-bag", "ur5", str(path)]
        wall, rss, stdout = run_cli([*command, "--out", str(out)])
        holds_line = next(line for line in stdout.splitlines() if line.startswith("holds:"))
        _, found, correct = label_accuracy(robot, s.dataset.angles, s.dataset.group, out)
        print(f"| {kind} | {write_s:.1f} | {size / 2**20:.0f} | {wall:.1f} | {rss:.0f} | {holds_line.split()[1]} / {len(rec.holds)} "
              f"| {found} / {n_true} | {correct / n_true:.1%} |")


def accuracy_table(robot, args, tmp: Path) -> None:
    print()
    print(f"accuracy: UR5, 4 points x 12 orientations, 100 Hz, {args.seeds} seeds per scenario "
          "(jitter 20 urad, 5 one-sample glitches, one pause in transit, gripper joint)")
    print("| scenario | held poses found | label accuracy | calibration ratio (import / hand-labelled), worst | import s |")
    print("|---|---|---|---|---|")
    scenarios = [("in order, no hint", False, []), ("random order, --tcp 2.5 cm off", True, ["--tcp"]),
                 ("random order, --order any (no TCP)", True, ["--order", "any"])]
    names = robot.joint_names + [GRIPPER]
    for title, shuffle, extra in scenarios:
        found_all, true_all, correct_all, ratios, times = 0, 0, 0, [], []
        for seed in range(args.seeds):
            rng = np.random.default_rng(100 + seed)
            s = simulate.simulate_session(robot, rng, points=4, orientations=12)
            order = rng.permutation(s.dataset.n_samples) if shuffle else np.arange(s.dataset.n_samples)
            angles, labels = s.dataset.angles[order], s.dataset.group[order]
            rec = recording.simulate_recording(angles, rng, rate_hz=100.0, glitches=5, pauses=1, extra=1)
            bag = tmp / f"acc_{seed}_{shuffle}_{len(extra)}"
            bags.write_joint_states(bag, "mcap", "/joint_states", np.round(rec.times * 1e9).astype(np.int64) + 10**18,
                                    names, rec.values, rec.velocities)
            opts = list(extra)
            if opts == ["--tcp"]:
                off = rng.normal(size=3)
                opts = ["--tcp", *map(str, s.truth.tcp + 0.025 * off / np.linalg.norm(off))]
            out = tmp / f"acc_{seed}_{shuffle}_{len(extra)}.csv"
            from urdfcal.cli.main import main

            t0 = time.perf_counter()
            with open(os.devnull, "w") as devnull:
                stdout, sys.stdout = sys.stdout, devnull
                try:
                    rc = main(["import-bag", "ur5", str(bag), "--out", str(out), *opts])
                finally:
                    sys.stdout = stdout
            times.append(time.perf_counter() - t0)
            if rc != 0:
                true_all += len(angles)
                ratios.append(np.inf)
                continue
            ds, found, correct = label_accuracy(robot, angles, labels, out)
            hand = Dataset.from_arrays(angles, [f"p{g}" for g in labels])
            ratios.append(held_out(robot, ds, s.truth) / held_out(robot, hand, s.truth))
            found_all += found
            true_all += len(angles)
            correct_all += correct
        print(f"| {title} | {found_all} / {true_all} | {correct_all / true_all:.1%} | "
              f"{np.mean(ratios):.3f} mean, {np.max(ratios):.3f} worst | {np.mean(times):.2f} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--skip-scale", action="store_true")
    args = p.parse_args()
    args.cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    robot = load_robot("ur5")
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_scale:
            scale_table(robot, args, Path(tmp))
        accuracy_table(robot, args, Path(tmp))


if __name__ == "__main__":
    main()
