"""Tables for issue 32 (into the stacks people run): how exactly each export reaches the vendor's
own description, and what the ROS echo readers and the pendant sheet give. Prints tables.

    python scripts/stacks_check.py [--seeds 3] [--plans 10]

1. franka-kinematics: a calibrated URDF (the real Panda recording mukca-panda_2 calibrated by
   ``urdfcal calibrate``, and simulated arms: true arms drawn in joint-origin space,
   ``urdfcal.design.simulate``, calibrated from a simulated session) exported, put into
   franka_description's package (the copy in tests/data), its ``<arm>.urdf.xacro`` expanded by the
   ``xacro`` package and compared with the calibrated URDF over 200 random configurations; and the
   same file read back with ``--kinematics``.
2. ros-package: Pinocchio's FK of the package's URDF against the calibrated URDF.
3. ROS echo layouts: held poses found of the simulated recording's.
4. ur-pendant: the largest joint change between consecutive poses of a point, before and after
   unwinding.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parent.parent
VENDOR = ROOT / "tests" / "data" / "franka_description"
REAL = Path("/work/shared/data/mukca-panda_2")


def urdfcal(*argv) -> str:
    from urdfcal.cli.main import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = main([str(a) for a in argv])
    if rc != 0:
        raise SystemExit(f"urdfcal {' '.join(map(str, argv))}: exit {rc}")
    return out.getvalue()


def vendor_model(tmp: Path, arm: str, kinematics: Path) -> pin.Model:
    import xacro
    from xacro import substitution_args

    package = Path(tempfile.mkdtemp(dir=tmp)) / "franka_description"
    shutil.copytree(VENDOR, package)
    shutil.copyfile(kinematics, package / "robots" / arm / "kinematics.yaml")
    substitution_args._eval_find = lambda pkg: str(package)
    return pin.buildModelFromXML(xacro.process_file(str(package / "robots" / arm / f"{arm}.urdf.xacro")).toprettyxml())


def chain(model: pin.Model, names, base: str, tool: str, angles: np.ndarray) -> np.ndarray:
    data = model.createData()
    out = []
    for a in angles:
        q = pin.neutral(model)
        for n, v in zip(names, a):
            q[model.joints[model.getJointId(n)].idx_q] = v
        pin.framesForwardKinematics(model, data, q)
        out.append((data.oMf[model.getFrameId(base)].inverse() * data.oMf[model.getFrameId(tool)]).homogeneous)
    return np.array(out)


def gap(A, B) -> tuple[float, float]:
    pos = float(np.max(np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)))
    ang = max(float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3]))) for a, b in zip(A, B))
    return pos, ang


def simulated_calibration(robot_name: str, seed: int, path: Path) -> Path:
    from urdfcal.design import simulate
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import write_csv

    robot = load_robot(robot_name)
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=4, orientations=10)
    data = path.with_suffix(".csv")
    write_csv(data, s.dataset, robot.joint_names)
    d = s.points
    urdfcal("calibrate", robot_name, "--data", data, "--distance", "p0", "p1", repr(float(np.linalg.norm(d[0] - d[1]))),
            "--out", path, "--force")
    return path


def real_calibration(tmp: Path) -> Path:
    joints = ",".join(f"panda_joint{k}" for k in range(1, 8))
    urdfcal("import-sockets", *sorted(p for p in REAL.iterdir() if p.is_dir()), "--joints", joints, "--distance", "0.05",
            "--out", tmp / "real.csv", "--distances-out", tmp / "real_d.csv")
    urdfcal("calibrate", "panda", "--data", tmp / "real.csv", "--distances", tmp / "real_d.csv", "--out",
            tmp / "real_cal.urdf")
    return tmp / "real_cal.urdf"


def franka_table(tmp: Path, seeds: int) -> None:
    from urdfcal.model.robot import LoadOptions, load_robot

    cases = []
    if REAL.is_dir():
        cases.append(("panda", "fer", "real Panda (mukca-panda_2)", real_calibration(tmp)))
    for name, arm in (("fr3", "fr3"), ("fp3", "fp3"), ("panda", "fer")):
        for seed in range(seeds):
            cases.append((name, arm, f"simulated {name} seed {seed}",
                          simulated_calibration(name, seed, tmp / f"{name}_{seed}.urdf")))
    print("franka-kinematics: the exported kinematics.yaml in franka_description's own xacro vs the calibrated URDF")
    print("(200 random configurations; link0 -> link8; --kinematics: the profile read with the file vs the URDF)")
    print(f"{'case':<28} {'vendor xacro':<15} {'robot':<6} {'xacro max pos':>14} {'max rot':>10} "
          f"{'--kinematics pos':>17} {'calib. vs vendor':>17}")
    for name, arm, what, cal in cases:
        nominal = load_robot(name)
        kin = tmp / f"{cal.stem}_kinematics.yaml"
        urdfcal("export", name, "--calibrated", cal, "--format", "franka-kinematics", "--out", kin, "--force")
        calibrated = load_robot(str(cal), nominal.base_frame, nominal.tool_frame)
        angles = calibrated.random_angles(np.random.default_rng(1), 200)
        names = [f"{arm}_joint{k}" for k in range(1, 8)]
        vendor = chain(vendor_model(tmp, arm, kin), names, f"{arm}_link0", f"{arm}_link8", angles)
        pos, ang = gap(vendor, calibrated.frame_poses(angles))
        taken = load_robot(arm, options=LoadOptions(ur_kinematics=kin))
        kpos, _ = gap(taken.frame_poses(angles), calibrated.frame_poses(angles))
        plain = chain(vendor_model(tmp, arm, VENDOR / "robots" / arm / "kinematics.yaml"), names, f"{arm}_link0",
                      f"{arm}_link8", angles)
        moved, _ = gap(plain, calibrated.frame_poses(angles))
        print(f"{what:<28} {arm + '.urdf.xacro':<15} {name:<6} {pos:>12.1e} m {ang:>6.1e} rad {kpos:>15.1e} m "
              f"{moved * 1e3:>14.2f} mm")
    print()


def package_table(tmp: Path) -> None:
    from urdfcal.model.robot import load_robot

    print("ros-package: Pinocchio FK of the package's URDF vs the calibrated URDF (all frames, 100 configurations)")
    print(f"{'robot':<8} {'meshes':<44} {'max |dT|':>10}")
    cal = simulated_calibration("panda", 0, tmp / "pkg_cal.urdf")
    ws = tmp / "ws"
    vendor = ws / "franka_description"
    shutil.copytree(VENDOR, vendor)
    for kind, suffix in (("visual", ".dae"), ("collision", ".stl")):
        (vendor / "meshes/robot_arms/fer" / kind).mkdir(parents=True)
        for link in [f"link{k}" for k in range(8)] + ["hand", "finger"]:
            (vendor / "meshes/robot_arms/fer" / kind / f"{link}{suffix}").write_bytes(b"")
    for label, extra in (("copied (package://<pkg>/meshes/...)", []),
                         ("franka_description/meshes/robot_arms/fer", ["--mesh-package",
                                                                       "franka_description/meshes/robot_arms/fer",
                                                                       "--package-dir", f"franka_description={vendor}"])):
        out = ws / f"panda_calibration_{len(extra)}"
        urdfcal("export", "panda", "--calibrated", cal, "--format", "ros-package", "--out", out, *extra)
        a, b = pin.buildModelFromXML((out / "urdf/panda.urdf").read_text()), load_robot(str(cal), "panda_link0",
                                                                                          "panda_link8").model
        da, db = a.createData(), b.createData()
        worst = 0.0
        for _ in range(100):
            q = pin.randomConfiguration(b)
            pin.framesForwardKinematics(a, da, q)
            pin.framesForwardKinematics(b, db, q)
            worst = max(worst, max(float(np.abs(x.homogeneous - y.homogeneous).max()) for x, y in zip(da.oMf, db.oMf)))
        print(f"{'panda':<8} {label:<44} {worst:>10.1e}")
    print()


def echo_and_pendant_tables(seeds: int) -> None:
    print("ROS echo layouts and ur-pendant: run the tests that write those files the way the tools do")
    cmd = [sys.executable, "-m", "pytest", "-q", str(ROOT / "tests/test_stacks_echo.py"),
           str(ROOT / "tests/test_stacks_pendant.py")]
    print("  " + " ".join(Path(c).name if c.endswith(".py") else c for c in cmd[2:]) + ": "
          + subprocess.run(cmd, capture_output=True, text=True).stdout.strip().splitlines()[-1])
    from urdfcal.design import pendant
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import read_csv

    robot = load_robot("ur5e")
    print("largest joint change between consecutive poses of a point (plan: 3 points x 8 orientations)")
    print(f"{'ur5e plan seed':<16} {'rows':>5} {'raw rows':>10} {'unwound':>10} {'sheet (ordered + unwound)':>26}")
    with tempfile.TemporaryDirectory() as d:
        for seed in range(seeds):
            path = Path(d) / f"plan{seed}.csv"
            urdfcal("plan", "ur5e", "--tcp", "0", "0", "0.1", "--points", "3", "--orientations", "8", "--pool", "40",
                    "--no-collision", "--seed", seed, "--out", path)
            ds = read_csv(path, robot.joint_names)
            labels = [ds.labels[g] for g in ds.group]
            raw = pendant.largest_jumps(ds.angles, labels).max()
            unwound = pendant.largest_jumps(pendant.unwind(robot, ds.angles, labels), labels).max()
            order = pendant.visiting_order(robot, ds.angles, labels)
            a, lab = ds.angles[order], [labels[i] for i in order]
            ordered = pendant.largest_jumps(pendant.unwind(robot, a, lab), lab).max()
            print(f"{seed:<16} {len(labels):>5} {np.rad2deg(raw):>6.0f} deg {np.rad2deg(unwound):>6.0f} deg "
                  f"{np.rad2deg(ordered):>22.0f} deg")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="simulated arms per Franka profile (default 3)")
    p.add_argument("--plans", type=int, default=10, help="UR5e plans for the pendant table (default 10)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        franka_table(Path(d), args.seeds)
        package_table(Path(d))
    echo_and_pendant_tables(args.plans)


if __name__ == "__main__":
    main()
