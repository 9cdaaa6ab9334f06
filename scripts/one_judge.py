"""One word for one session: ``assess``, ``calibrate`` and ``record`` on the same data, through the CLI.

1. A sweep of simulated sessions (arms × 4 × 12 and 2 × 10 × with and without the true p0-p1
   distance × seeds, true arms drawn in joint-origin space): the verdict word ``assess`` prints and
   the one ``calibrate`` prints (or exits 2 with) on the same CSV.
2. ``record --source sim`` of a planned 3 × 8 session per arm and seed, with and without the true
   distance: its last word against ``calibrate``'s on the CSV it wrote.
3. A distance typed in millimetres (1000 × the true metres): refused by every command that takes
   one, before any work (record: before the first pose, nothing created).

Usage: python scripts/one_judge.py [--arms ur5,panda,z1] [--seeds 2] [--record-arms ur5,panda,kinova] [--record-seeds 2]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import tempfile
from pathlib import Path

import numpy as np

from urdfcal.cli import main as cli_main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv

WORD = re.compile(r"verdict: ([A-Z][A-Z-]+)")


def _run(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli_main(argv)
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue() + err.getvalue()


def _word(text: str) -> str:
    words = WORD.findall(text)
    return words[-1] if words else "-"


def sweep(arms, seeds, folder: Path) -> None:
    print("1. assess vs calibrate on the same CSV")
    print(f"{'arm':<7} {'session':<8} {'distance':<8} {'seed':>4} {'assess':>11} {'calibrate':>11} {'same':>5}")
    same = total = 0
    for arm in arms:
        robot = load_robot(arm)
        for points, orientations in ((4, 12), (2, 10)):
            for with_distance in (True, False):
                for seed in range(seeds):
                    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points,
                                                  orientations=orientations)
                    path = folder / f"{arm}-{points}x{orientations}-{seed}.csv"
                    write_csv(path, s.dataset, robot.joint_names)
                    d = simulate.all_distances(s)[0]
                    dist = ["--distance", d.a, d.b, repr(d.metres)] if with_distance else []
                    _, a_text = _run(["assess", arm, "--data", str(path), *dist])
                    _, c_text = _run(["calibrate", arm, "--data", str(path), *dist, "--out", str(folder / "c.urdf"),
                                      "--force"])
                    wa, wc = _word(a_text), _word(c_text)
                    total += 1
                    same += wa == wc
                    print(f"{arm:<7} {points}x{orientations:<6} {'yes' if with_distance else 'no':<8} {seed:>4} {wa:>11} "
                          f"{wc:>11} {'yes' if wa == wc else 'NO':>5}")
    print(f"same word: {same} of {total}")


def records(arms, seeds, folder: Path) -> None:
    """``record --source sim`` of a 3 x 8 plan per arm (arms the planner cannot place three points
    for with a 0.1 m pointer are skipped and said)."""
    print("\n2. record's last word vs calibrate on the CSV it wrote")
    print(f"{'arm':<7} {'seed':>4} {'distance':<8} {'rows':>4} {'record':>11} {'calibrate':>11} {'same':>5}")
    same = total = 0
    for arm in arms:
        plan = folder / f"{arm}-plan.csv"
        code, text = _run(["plan", arm, "--points", "3", "--orientations", "8", "--tcp", "0.02", "0.01", "0.1",
                           "--known-distance", "--seed", "0", "--out", str(plan), "--force"])
        if code:
            print(f"{arm}: plan failed: {text.strip().splitlines()[-1]}")
            continue
        for seed in range(seeds):
            for with_distance in (False, True):
                out = folder / f"{arm}-rec-{seed}-{int(with_distance)}.csv"
                dist: list[str] = []
                if with_distance:  # the true distance, as the sim prints it
                    _, probe = _run(["simulate", arm, "--plan", str(plan), "--seed", str(seed), "--out",
                                     str(folder / f"probe-{arm}-{seed}"), "--force"])
                    found = re.search(r"--distance (\S+) (\S+) (\S+)", probe)
                    dist = ["--distance", *found.groups()] if found else []
                code, r_text = _run(["record", arm, "--source", "sim", "--plan", str(plan), "--seed", str(seed),
                                     "--out", str(out), "--force", *dist])
                rows = sum(1 for line in out.read_text().splitlines() if line and not line.startswith(("#", "point")))
                _, c_text = _run(["calibrate", arm, "--data", str(out), *dist, "--out", str(folder / "c.urdf"), "--force"])
                wr, wc = _word(r_text), _word(c_text)
                total += 1
                same += wr == wc
                print(f"{arm:<7} {seed:>4} {'yes' if dist else 'no':<8} {rows:>4} {wr:>11} {wc:>11} "
                      f"{'yes' if wr == wc else 'NO':>5}")
    print(f"same word: {same} of {total}")


def millimetres(arm: str, folder: Path) -> None:
    print("\n3. a distance typed in millimetres (1000 x the metres)")
    robot = load_robot(arm)
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=4, orientations=12)
    data = folder / "mm.csv"
    write_csv(data, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    mm = ["--distance", d.a, d.b, f"{d.metres * 1000:.1f}"]
    plan = folder / f"{arm}-plan.csv"
    _run(["calibrate", arm, "--data", str(data), "--distance", d.a, d.b, repr(d.metres), "--out",
          str(folder / "ok.urdf"), "--force"])
    cases = {
        "calibrate": ["calibrate", arm, "--data", str(data), *mm, "--out", str(folder / "mm.urdf")],
        "assess": ["assess", arm, "--data", str(data), *mm],
        "evaluate": ["evaluate", arm, "--data", str(data), *mm, "--calibrated", str(folder / "ok.urdf")],
        "record (sim, plan)": ["record", arm, "--source", "sim", "--plan", str(plan), *mm, "--out",
                               str(folder / "mm-rec.csv")],
        "record (stdin, no plan)": ["record", arm, "--source", "stdin", *mm, "--out", str(folder / "mm-rec2.csv")],
    }
    print(f"{'command':<24} {'exit':>4} {'created':>7}  message")
    for name, argv in cases.items():
        outs = [Path(a) for a in argv if a.endswith((".urdf", "-rec.csv", "-rec2.csv"))]
        existed = {p: p.exists() for p in outs}
        code, text = _run(argv)
        created = any(p.exists() and not existed[p] for p in outs)
        line = next((t for t in text.splitlines() if "error" in t), text.strip().splitlines()[-1] if text.strip() else "")
        print(f"{name:<24} {code:>4} {'yes' if created else 'no':>7}  {line[:150]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="ur5,panda,z1")
    ap.add_argument("--record-arms", default="ur5,panda,kinova")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--record-seeds", type=int, default=2)
    args = ap.parse_args()
    arms = args.arms.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sweep(arms, args.seeds, folder)
        records(args.record_arms.split(","), args.record_seeds, folder)
        millimetres(arms[0], folder)


if __name__ == "__main__":
    main()
