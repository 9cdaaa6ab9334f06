"""`urdfcal check` on the real Panda recordings: calibrate on some placements, check each socket of
the held-out ones (same arm, same tool: a correct check says HOLDS), as `urdfcal check` runs.

Each held-out socket is one check session (20-40 orientations); the check is also run on its
first 8 rows (a short check). The socket's TCP must come out as the calibration's.

Run:  OPENBLAS_NUM_THREADS=1 python scripts/check_real.py
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

import urdfcal
from urdfcal.fit import check as ck
from urdfcal.fit.report import dumps
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset
from urdfcal.session.sockets import read_socket_folders

DATA = Path("/work/shared/data")
SESSIONS = [("mukca-panda_2", ["front_center", "front_left", "front_right", "back_left", "back_right"],
             ["high", "mid-high", "mid_left", "mid_right"]),
            ("mukca-panda_7", ["front"], ["right"])]


def main() -> None:
    robot = urdfcal.load_robot("panda")
    folder = Path(tempfile.mkdtemp())
    print(f"{'session':<14} {'held-out socket':<18} {'rows':>4} {'T':>7} {'limit':>6} {'joint':>7} {'limit':>6} "
          f"{'verdict':<8} {'TCP change mm':>13} {'8 rows: verdict':>16}")
    counts = {"HOLDS": 0, "DRIFTED": 0}
    for name, calib, held in SESSIONS:
        ds = read_socket_folders([DATA / name / p for p in calib], robot.n_joints, spacing=0.05)
        result = urdfcal.calibrate(robot, ds)
        path = folder / f"{name}.urdf"
        result.model.write_urdf(path, force=True)
        report = json.loads(dumps(result.report()))
        cal = load_robot(str(path), robot.base_frame, robot.tool_frame)
        tcp_old = ck.frame_tip(cal, "tcp")
        noise = ck.report_noise(report)
        print(f"{name}: calibrated on {len(calib)} placements, {report['verdict']['outcome']}, "
              f"noise {noise.sigma * 1e3:.3f} mm per axis")
        test = read_socket_folders([DATA / name / p for p in held], robot.n_joints)
        for g, label in enumerate(test.labels):
            rows = test.angles[test.group == g]
            out = []
            for subset in (rows, rows[:8]):
                one = Dataset.from_arrays(subset, [label] * len(subset))
                T, axes, origins = ck.chain_screws(cal, one.angles)
                cov = ck.report_tip_covariance(robot, ck.report_model(robot, report), one.angles, T)
                out.append(ck.check_session(T, one.group, 1, ck.Screws(axes, origins, robot.prismatic), noise,
                                            model_cov=cov))
            res, short = out
            counts[res.verdict] += 1
            counts[short.verdict] += 1
            change = np.linalg.norm(res.tcp - tcp_old) * 1e3
            print(f"{name:<14} {label:<18} {len(rows):4d} {res.statistic:7.2f} {res.limit:6.2f} "
                  f"{res.joint_statistic:7.2f} {res.joint_limit:6.2f} {res.verdict:<8} {change:13.3f} "
                  f"{short.verdict:>16}")
    print(f"all checks (full and 8-row): HOLDS {counts['HOLDS']}, DRIFTED {counts['DRIFTED']}")


if __name__ == "__main__":
    main()
