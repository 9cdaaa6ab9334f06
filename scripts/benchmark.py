"""Speed benchmark: calibration time against session size, and the reference passes.

For ur5 and panda: simulated sessions of 48, 480, 4,800 and 48,000 samples (4 points × 12
poses; the larger sessions hold each pose for many encoder reads, as a hand-guided arm streaming
joint states does). Prints wall time (best of 3 below 10,000 samples), LM iterations (each is
one evaluation of residuals and Jacobian, i.e. one kinematics pass; the first reuses the pass at
nominal that also serves the TCP and the identifiability test), time per iteration, peak traced
memory (tracemalloc: numpy and Python allocations) and
the log-log slope of time against samples. In the same run it times (a) one plain Python pass of
Pinocchio FK + frame Jacobian over 9,600 samples, (b) the plain scipy LM over 6-DoF placement
errors with finite differences on the 48-sample session, and (c) the whole ``urdfcal calibrate``
process on those 48 samples, against the import floor (a process that only imports numpy and
pinocchio), best of 5 each in the same run. The process is timed as a user runs it: with urdfcal's
bytecode cached. A wheel install has it (pip compiles every module), a checkout writes
``__pycache__`` on its first run; but a shell with PYTHONDONTWRITEBYTECODE=1 (some sandboxes and
containers) never writes it, and every run would then compile all of urdfcal's modules again
(about 80 ms) while numpy and pinocchio load theirs from site-packages. So the script first
byte-compiles the package (``compileall``, the step pip does) before timing.

BLAS threads: the ``urdfcal`` CLI runs numpy's OpenBLAS on one thread (unless the user sets
OPENBLAS_NUM_THREADS; see ``urdfcal.cli.main.BLAS_THREADS``), and the in-process rows here do
the same, set before numpy is imported: on this shared 2-core machine OpenBLAS's threads made a
9,600-sample calibration 13x slower under load (6.65 s against 0.49 s). Both processes are
started with the caller's environment; the floor is also timed with one BLAS thread (it then
starts no thread pool), and both ratios are printed.

Usage: python scripts/benchmark.py [--arms ur5,panda] [--sizes 48,480,4800,48000]
"""

from __future__ import annotations

import argparse
import compileall
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

USER_ENV = dict(os.environ)  # the processes timed below run as the user's shell would start them
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: in-process rows as the CLI runs

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from plain_lm import plain_calibrate  # noqa: E402

import urdfcal  # noqa: E402
from urdfcal.design import simulate  # noqa: E402
from urdfcal.fit.calibration import calibrate  # noqa: E402
from urdfcal.model.robot import load_robot  # noqa: E402
from urdfcal.session.data import Dataset, write_csv  # noqa: E402


def streamed(session, repeats: int, rng, encoder_sigma=20e-6) -> Dataset:
    """Each recorded pose held for ``repeats`` encoder reads with fresh encoder noise."""
    ds = session.dataset
    angles = np.repeat(ds.angles, repeats, axis=0)
    angles = angles + rng.normal(0.0, encoder_sigma, angles.shape)
    labels = np.repeat(np.array(ds.labels)[ds.group], repeats)
    return Dataset.from_arrays(angles, labels, ds.distances)


def best_of(repeats: int, fn) -> float:
    """Shortest wall time [s] of ``repeats`` calls (shared machines are noisy)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def fk_jacobian_pass(robot, angles) -> float:
    model, data = robot.model, robot.model.createData()
    fid = robot.tool_frame_id
    t0 = time.perf_counter()
    for q in robot.configurations(angles):
        pin.framesForwardKinematics(model, data, q)
        pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="ur5,panda")
    ap.add_argument("--sizes", default="48,480,4800,48000")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    for name in args.arms.split(","):
        robot = load_robot(name)
        rng = np.random.default_rng(0)
        session = simulate.simulate_session(robot, rng)
        session.dataset = session.dataset.with_distances(simulate.all_distances(session)[:1])
        print(f"\n## {name}")
        print(f"{'samples':>8} {'wall s':>8} {'iters':>6} {'s/iter':>8} {'peak MB':>8}")
        times = []
        for size in sizes:
            ds = streamed(session, size // session.dataset.n_samples, np.random.default_rng(size))
            calibrate(robot, session.dataset)  # warm-up
            res = calibrate(robot, ds)
            wall = best_of(3 if size <= 10_000 else 1, lambda: calibrate(robot, ds))
            tracemalloc.start()
            calibrate(robot, ds)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            times.append(wall)
            print(f"{ds.n_samples:8d} {wall:8.3f} {res.solve.passes:6d} {wall / res.solve.passes:8.4f} {peak:8.1f}")
        slope = np.polyfit(np.log(sizes[1:]), np.log(times[1:]), 1)[0] if len(sizes) > 2 else float("nan")
        print(f"log-log slope of time vs samples (from {sizes[1] if len(sizes) > 1 else sizes[0]} up): {slope:.3f}")

        ds9600 = streamed(session, 200, np.random.default_rng(1))
        t_fk = min(fk_jacobian_pass(robot, ds9600.angles) for _ in range(5))
        t_cal = best_of(3, lambda: calibrate(robot, ds9600))
        print(f"9,600 samples: one FK+frame-Jacobian pass {t_fk:.3f} s; calibration {t_cal:.3f} s = {t_cal / t_fk:.1f} passes")

        t0 = time.perf_counter()
        plain_calibrate(robot, session.dataset)
        t_plain = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            csv = Path(tmp) / "data.csv"
            write_csv(csv, session.dataset, robot.joint_names)
            d = session.dataset.distances[0]
            cmd = [sys.executable, "-m", "urdfcal", "calibrate", name, "--data", str(csv),
                   "--distance", d.a, d.b, repr(d.metres), "--out", str(Path(tmp) / "cal.urdf"), "--force"]
            floor_cmd = [sys.executable, "-c", "import numpy, pinocchio"]
            for folder in urdfcal.__path__:  # the bytecode a wheel install has (see the docstring)
                compileall.compile_dir(folder, quiet=1)
            one_thread = dict(USER_ENV, OPENBLAS_NUM_THREADS="1")
            subprocess.run(cmd, check=True, capture_output=True, env=USER_ENV)  # warm the file cache
            t_floor = best_of(5, lambda: subprocess.run(floor_cmd, check=True, capture_output=True, env=USER_ENV))
            t_floor1 = best_of(5, lambda: subprocess.run(floor_cmd, check=True, capture_output=True, env=one_thread))
            t_proc = best_of(5, lambda: subprocess.run(cmd, check=True, capture_output=True, env=USER_ENV))
        print(f"48 samples: plain 6-DoF FD LM {t_plain:.3f} s; whole urdfcal calibrate process {t_proc:.3f} s "
              f"= {t_proc / t_plain:.3f}x the plain method, {t_proc / t_floor:.2f}x the import floor "
              f"(python -c 'import numpy, pinocchio': {t_floor:.3f} s; urdfcal's bytecode cached, as installed), "
              f"{t_proc / t_floor1:.2f}x the floor with one BLAS thread ({t_floor1:.3f} s)")


if __name__ == "__main__":
    main()
