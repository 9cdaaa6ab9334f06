"""Every example-robot-data serial chain: simulate a pivot session, calibrate, judge held out.

For each robot the chain is its profile's (urdfcal/robots/*.toml) where one exists, otherwise the
longest root-to-link path of 1-DoF joints of its URDF that has no mimic joint (urdfcal refuses
those: the recorded angles would not be independent). Chains with
fewer than ``--min-joints`` joints are left out. Session: 4 points × 12 orientations, 0.1 mm
touch and 20 µrad encoder noise, one known distance; held-out error: RMS tip error over 500
random configurations after aligning the base (mm), nominal (URDF + pivot TCP) → calibrated.

Usage: python scripts/robots_table.py [--min-joints 5] [--seed 0] [--only a,b]
"""

from __future__ import annotations

import argparse
import time
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from urdfcal.design import simulate
from urdfcal.errors import UrdfcalError
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import PROFILES_DIR, bundled_names, bundled_urdf, list_profiles, load_robot, read_profile


def longest_chain(name: str) -> tuple[str, str, int] | None:
    """(base link, link, joint count) of the longest path of 1-DoF joints without mimic joints."""
    path = bundled_urdf(name)
    model = pin.buildModelFromUrdf(str(path))
    mimics = {j.get("name") for j in ET.parse(path).getroot().iter("joint") if j.find("mimic") is not None}
    best = None
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        j, count = frame.parentJoint, 0
        while j != 0:
            if model.joints[j].nv != 1 or model.names[j] in mimics:
                count = -1
                break
            count += 1
            j = model.parents[j]
        if count > 0 and (best is None or count > best[2]):
            best = (model.frames[1].name, frame.name, count)
    return best


# chains worth a row of their own: the 5-joint arms without their gripper joint, a planar arm
EXTRA = [
    ("so100 (arm)", "so100", "base", "gripper"),  # link 'gripper' and joint 'gripper' share a name
    ("so101 (arm)", "so101", "base_link", "gripper_frame_link"),
    ("hextilt (arm)", "hextilt", "flying_arm_5__base_link", "flying_arm_5__gripper"),
    ("baxter (arm)", "baxter", "base", "left_hand_link"),  # its longest chain ends in a finger
    ("double_pendulum", "double_pendulum", None, "link2"),  # planar: refused
]


def chains(min_joints: int, only: list[str] | None):
    """(label, ROBOT spec, base, tool) for profiles, bundled robots without one, and EXTRA."""
    profiled = {read_profile(PROFILES_DIR / f"{p}.toml").urdf for p in list_profiles()}
    for p in list_profiles():
        if not only or p in only:
            yield p, p, None, None
    for name in bundled_names():
        if name in profiled or (only and name not in only):
            continue
        try:
            found = longest_chain(name)
        except (RuntimeError, ValueError) as exc:
            yield name, name, None, f"! Pinocchio: {str(exc).splitlines()[0][:40]}"
            continue
        if found is not None and found[2] >= min_joints:
            yield name, name, found[0], found[1]
    for label, spec, base, tool in EXTRA:
        if not only or spec in only:
            yield label, spec, base, tool


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--min-joints", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", help="comma-separated names")
    args = ap.parse_args()
    only = args.only.split(",") if args.only else None
    print(f"{'robot':<26} {'base -> tool':<58} {'n':>2} {'ident':>5} {'4n-3':>4} {'nominal':>8} {'calib':>7} {'time s':>6}  note")
    for label, spec, base, tool in chains(args.min_joints, only):
        if tool is not None and tool.startswith("!"):
            print(f"{label:<26} {'-':<58} {'':>2} {'':>5} {'':>4} {'':>8} {'':>7} {'':>6}  {tool[2:]}")
            continue
        t0, robot = time.perf_counter(), None
        try:
            robot = load_robot(spec, base, tool)
            frames = f"{robot.base_frame} -> {robot.tool_frame}"
            s = simulate.simulate_session(robot, np.random.default_rng(args.seed))
            s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
            result = calibrate(robot, s.dataset)
        except UrdfcalError as exc:
            n = "" if robot is None else str(robot.n_joints)
            print(f"{label:<26} {(base or '') + ' -> ' + (tool or ''):<58} {n:>2} {'':>5} {'':>4} {'':>8} {'':>7} "
                  f"{time.perf_counter() - t0:6.2f}  refused: {str(exc).rsplit('.urdf: ', 1)[-1][:100]}")
            continue
        elapsed = time.perf_counter() - t0
        errs = [simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, p, tcp), s.truth, np.random.default_rng(1))["rms"]
                for p, tcp in ((result.model.chain.params, result.model.tcp_nominal), (result.model.params, result.model.tcp))]
        n = robot.n_joints
        print(f"{label:<26} {frames:<58} {n:>2} {len(result.selection.identified):>5} {4 * n - 3:>4} "
              f"{errs[0] * 1e3:8.3f} {errs[1] * 1e3:7.3f} {elapsed:6.2f}  {len(result.outliers)} rejected")


if __name__ == "__main__":
    main()
