"""Whole-process timings of the commands a new user runs first, as ratios to plain ``calibrate``.

One simulated UR5 session (4 points x 12 orientations, seed 0, one known distance) is written to
a temporary folder; each command then runs as its own process (``python -m urdfcal ...``, one
BLAS thread, urdfcal's bytecode compiled first as pip does). After one warm-up round (which also
fills the mesh cache, urdfcal.outputs.viz.mesh_cache_dir, here a folder of the run's own), the
commands run ``--runs`` rounds, interleaved so that the load of a shared machine falls on all
alike; the table gives each command's median [s] and its ratio to the median of plain calibrate
in the same run. The first ``--html`` with an empty mesh cache is timed apart (cold).

Targets (issue 35): --html / --report-html / --plots <= 1.5x plain calibrate; view --html
<= 1.5 s; plan ur5e 3x8 <= 2 s; plan fr3 3x8 <= 3 s, and plan panda 3x8 (a 7-joint arm like the
FR3, with collision meshes: the FR3 profile has none) too. ``--plots`` draws SVG;
``--plots-format png`` (matplotlib) is timed for comparison.

Usage: python scripts/speed_benchmark.py [--runs 5]
"""

from __future__ import annotations

import argparse
import compileall
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def timed(cmd: list[str], env: dict, cwd: Path) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env, cwd=cwd)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()

    import urdfcal
    from urdfcal.design import simulate
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import write_csv

    for folder in urdfcal.__path__:
        compileall.compile_dir(folder, quiet=1)
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0))
    d = simulate.all_distances(s)[0]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        data = tmp / "data.csv"
        write_csv(data, s.dataset.with_distances([d]), robot.joint_names)
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", URDFCAL_CACHE_DIR=str(tmp / "cache"))
        py = [sys.executable, "-m", "urdfcal"]
        cal = py + ["calibrate", "ur5", "--data", str(data), "--distance", d.a, d.b, repr(d.metres), "--out",
                    str(tmp / "o.urdf"), "--force"]
        commands = {
            "import numpy, pinocchio": [sys.executable, "-c", "import numpy, pinocchio"],
            "calibrate": cal,
            "calibrate --html": cal + ["--html", str(tmp / "v.html")],
            "calibrate --report-html": cal + ["--report-html", str(tmp / "r.html")],
            "calibrate --plots": cal + ["--plots", str(tmp / "plots")],
            "calibrate --plots png": cal + ["--plots", str(tmp / "png"), "--plots-format", "png"],
            "view --html": py + ["view", "ur5", "--data", str(data), "--calibrated", str(tmp / "o.urdf"), "--html",
                                 str(tmp / "w.html"), "--force"],
            "plan ur5e 3x8": py + ["plan", "ur5e", "--points", "3", "--orientations", "8", "--tcp", "0", "0", "0.1",
                                   "--out", str(tmp / "p1.csv"), "--force"],
            "plan fr3 3x8": py + ["plan", "fr3", "--points", "3", "--orientations", "8", "--tcp", "0", "0", "0.1",
                                  "--out", str(tmp / "p3.csv"), "--force"],
            "plan panda 3x8": py + ["plan", "panda", "--points", "3", "--orientations", "8", "--tcp", "0", "0", "0.1",
                                    "--out", str(tmp / "p2.csv"), "--force"],
        }
        timed(cal, env, tmp)  # o.urdf for view
        cold = timed(commands["calibrate --html"], env, tmp)  # the mesh cache is empty
        for cmd in commands.values():
            timed(cmd, env, tmp)
        times: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.runs):
            for name, cmd in commands.items():
                times[name].append(timed(cmd, env, tmp))
    med = {name: float(np.median(v)) for name, v in times.items()}
    base = med["calibrate"]
    print(f"whole-process times, median of {args.runs} interleaved runs after a warm-up (48-sample UR5 session)")
    print(f"{'command':<26} {'median s':>9} {'/ calibrate':>12}   runs [s]")
    for name, v in times.items():
        print(f"{name:<26} {med[name]:9.3f} {med[name] / base:12.2f}   " + " ".join(f"{x:.2f}" for x in v))
    print(f"{'calibrate --html, cold':<26} {cold:9.3f} {cold / base:12.2f}   (empty mesh cache, one run)")


if __name__ == "__main__":
    main()
