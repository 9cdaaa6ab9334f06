"""Where a ``urdfcal calibrate`` process spends its time: the CLI's steps, timed one by one.

Simulates the 48-sample session of scripts/benchmark.py (4 points x 12, one known distance),
writes it as a pivot CSV, then in a fresh process follows ``cmd_calibrate`` step by step:
importing numpy and pinocchio (the import floor's work), the CLI package and its parser, the
library modules calibrate uses, ``load_robot``, reading the session, ``calibrate()`` (by stage:
screening at nominal, the fit (setup and the ML LM), the robust stage, the MAP stage, the
cross-validation, and the judging: uncertainty and verdict) and the report and URDF text (write). Each phase is the best of
``--repeats`` fresh processes (cold: the first calibration of the process, as the CLI runs it), in
ms; the warm column is the median of ``--warm`` more calibrations in each process with the same
robot object (what calibrate keeps of an arm between calibrations in play, as in the record
loop), best of the processes. As the CLI runs: one BLAS thread, urdfcal's bytecode cached
(compiled first, as pip does).

Usage: python scripts/process_phases.py [--arm ur5] [--repeats 5] [--warm 5]
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import os, sys, time
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
csv, arm, a, b, metres, out, warm = sys.argv[1:8]
t = [time.perf_counter()]
import numpy, pinocchio
t.append(time.perf_counter())
from urdfcal.cli.main import build_parser
argv = ["calibrate", arm, "--data", csv, "--distance", a, b, metres, "--out", out, "--force"]
args = build_parser(argv).parse_args(argv)
t.append(time.perf_counter())
from urdfcal.cli.arguments import load_session, robot_options
from urdfcal.fit import calibration
from urdfcal.fit.report import build_report, summary_lines
from urdfcal.model.robot import load_robot
from urdfcal.model.urdf_writer import calibrated_model, render_model_urdf
t.append(time.perf_counter())
robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
t.append(time.perf_counter())
ds = load_session(args, robot)
t.append(time.perf_counter())
from urdfcal.fit import crossval
inner = {}
for module, name in ((calibration, "screen_rows"), (calibration, "robust_fit"), (calibration, "_map_stage"),
                     (calibration, "_finish"), (crossval, "cross_validate")):
    f = getattr(module, name)
    def timed(*p, _f=f, _n=name, **k):
        s = time.perf_counter()
        try:
            return _f(*p, **k)
        finally:
            inner[_n] = inner.get(_n, 0.0) + time.perf_counter() - s
    setattr(module, name, timed)
def run():
    inner.clear()
    s0 = time.perf_counter()
    out = calibration.calibrate(robot, ds)
    whole = time.perf_counter() - s0
    g = lambda n: inner.get(n, 0.0)
    return out, whole, [g("screen_rows"), whole - g("screen_rows") - g("robust_fit") - g("_finish"), g("robust_fit"),
                        g("_map_stage"), g("cross_validate"), g("_finish") - g("_map_stage") - g("cross_validate")]
result, whole, stages = run()
t.append(time.perf_counter())
report = build_report(robot, ds, result)
model, T = calibrated_model(robot, result.model.chain, result.model.params)
render_model_urdf(robot, model, T, result.model.tcp, args.out, args.tcp_frame, provenance="x")
summary_lines(report)
t.append(time.perf_counter())
steps = [1e3 * (y - x) for x, y in zip(t, t[1:])]
again = [run()[1:] for _ in range(int(warm))]  # the same robot object: what calibrate keeps of the arm is used
mid = lambda v: sorted(v)[len(v) // 2]
warm_ms = [1e3 * mid([a[0] for a in again])] + [1e3 * mid([a[1][i] for a in again]) for i in range(len(stages))]
import json
print(json.dumps(steps + [1e3 * x for x in stages] + warm_ms))
"""

PHASES = ["import numpy + pinocchio", "CLI package + parser", "library imports", "load_robot", "read session",
          "calibrate()", "report + URDF text (write)", "  calibrate: screen at nominal", "  calibrate: fit (setup + ML LM)",
          "  calibrate: robust (weights, gross rows)", "  calibrate: MAP stage", "  calibrate: cross-validation",
          "  calibrate: judge (uncertainty, verdict)"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", default="ur5")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warm", type=int, default=5, help="calibrations after the first in each process")
    args = ap.parse_args()
    import numpy as np

    import urdfcal
    from urdfcal.design import simulate
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import write_csv

    for folder in urdfcal.__path__:
        compileall.compile_dir(folder, quiet=1)
    robot = load_robot(args.arm)
    session = simulate.simulate_session(robot, np.random.default_rng(0))
    d = simulate.all_distances(session)[0]
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "data.csv"
        write_csv(csv, session.dataset.with_distances([d]), robot.joint_names)
        cmd = [sys.executable, "-c", CHILD, str(csv), args.arm, d.a, d.b, repr(d.metres), str(Path(tmp) / "o.urdf"),
               str(max(args.warm, 1))]
        runs = [json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=tmp,
                                          env=dict(os.environ)).stdout) for _ in range(args.repeats)]
    best = np.min(np.array(runs), axis=0)
    cold, warm = best[: len(PHASES)], best[len(PHASES):]
    print(f"{args.arm}, 48 samples: phases of a calibrate process [ms], best of {args.repeats} fresh processes; "
          f"warm: median of {max(args.warm, 1)} more calibrations in the process")
    print(f"{'':<42} {'cold':>8} {'warm':>8}")
    first_stage = PHASES.index("calibrate()")
    for i, (name, ms) in enumerate(zip(PHASES, cold)):
        w = warm[i - first_stage] if i == first_stage else warm[i - first_stage - 1] if i > first_stage + 1 else None
        print(f"{name:<42} {ms:8.1f} {'' if w is None else f'{w:8.1f}'}")
    print(f"{'urdfcal on top of the floor':<42} {cold[1:7].sum():8.1f}")


if __name__ == "__main__":
    main()
