"""UR kinematics export, measured: nominal files against UR's published values, and calibrated /
simulated-true arms against the URDF they describe.

For each arm and seed, ``urdfcal simulate`` (errors ×1 and ×5) and ``urdfcal calibrate`` run in
process (real files in a temporary folder), then ``exports.ur_kinematics`` on the calibrated URDF
and on the simulated true URDF. Columns:
- ``chain m`` / ``axis rad``: largest tool0 position / z-axis difference between the
  ur_description macro built from the values and Pinocchio on that URDF, 500 random
  configurations, base_link_inertia aligned;
- ``dxyz mm`` / ``drpy mrad``: largest change of an x/y/z or roll/pitch/yaw value from the
  nominal file (how near UR's defaults the calibrated file stays);
- nominal rows: ``dxyz``/``drpy`` against UR's published default_kinematics.yaml values.

Usage: python scripts/exports_table.py [--seeds 3] [--arms ur5,ur10]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path

import numpy as np

from urdfcal.cli.main import main as cli
from urdfcal.model.robot import load_robot
from urdfcal.outputs import exports

# ur_description config/<type>/default_kinematics.yaml (d1, a2, a3, d4, d5, d6 of UR's DH tables)
PUBLISHED = {"ur3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
             "ur5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
             "ur10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922)}


def published(arm: str) -> tuple[np.ndarray, np.ndarray]:
    d1, a2, a3, d4, d5, d6 = PUBLISHED[arm]
    xyz = np.array([[0, 0, d1], [0, 0, 0], [a2, 0, 0], [a3, 0, d4], [0, -d5, 0], [0, d6, 0]], float)
    h = np.pi / 2
    rpy = np.array([[0, 0, 0], [h, 0, 0], [0, 0, 0], [0, 0, 0], [h, 0, 0], [h, np.pi, np.pi]], float)
    return xyz, rpy


def deviation(kin, xyz, rpy) -> tuple[float, float]:
    d_ang = (kin.rpy - rpy + np.pi) % (2 * np.pi) - np.pi
    return float(np.abs(kin.xyz - xyz).max() * 1e3), float(np.abs(d_ang).max() * 1e3)


def quiet(argv) -> int:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return cli([str(a) for a in argv])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--arms", default="ur5,ur10")
    args = ap.parse_args()
    print(f"{'arm':<6} {'source':<22} {'chain m':>9} {'axis rad':>9} {'dxyz mm':>8} {'drpy mrad':>9}")
    for arm in ["ur3", *[a for a in args.arms.split(",") if a != "ur3"]]:
        robot = load_robot(arm, "base", "tool0")
        nominal = exports.ur_kinematics(robot)
        rng = np.random.default_rng(0)
        pos, ang = exports.ur_chain_error(robot, nominal, robot.random_angles(rng, 500))
        dx, dr = deviation(nominal, *published(arm))
        print(f"{arm:<6} {'nominal vs published':<22} {pos:9.1e} {ang:9.1e} {dx:8.5f} {dr:9.5f}")
        if arm not in args.arms.split(","):
            continue
        for seed in range(args.seeds):
            with tempfile.TemporaryDirectory() as tmp:
                tmp = Path(tmp)
                for errors in (1, 5):
                    sim = tmp / f"sim{errors}"
                    assert quiet(["simulate", arm, "--errors", errors, "--seed", seed, "--out", sim]) == 0
                    sources = [(f"true x{errors} seed {seed}", sim / "true.urdf")]
                    if errors == 1:
                        d = json.loads((sim / "truth.json").read_text())["distances"][0]
                        rc = quiet(["calibrate", arm, "--data", sim / "data.csv", "--distance", d["a"], d["b"],
                                    repr(d["metres"]), "--out", tmp / "cal.urdf"])
                        if rc == 0:
                            sources.insert(0, (f"calibrated seed {seed}", tmp / "cal.urdf"))
                    for label, path in sources:
                        cal = load_robot(str(path), "base", "tool0")
                        kin = exports.ur_kinematics(robot, cal)
                        pos, ang = exports.ur_chain_error(cal, kin, cal.random_angles(np.random.default_rng(1), 500))
                        dx, dr = deviation(kin, nominal.xyz, nominal.rpy)
                        print(f"{arm:<6} {label:<22} {pos:9.1e} {ang:9.1e} {dx:8.3f} {dr:9.3f}")


if __name__ == "__main__":
    main()
