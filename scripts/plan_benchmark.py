"""Planned vs random pivot sessions against a simulated truth (issue 16).

For each arm and seed: a true arm (``urdfcal.design.simulate.perturb``, its tool tip the user's TCP);
(a) a random session of P points x M orientations (``simulate_session``), (b) the session
``urdfcal.design.plan.plan_session`` plans on the nominal model, executed on the TRUE arm: each planned
configuration moved to the nearest one that puts the true tip on its point (position IK on the
true model from the planned configuration), with touch and encoder noise. Both are calibrated
by ``urdfcal.calibrate`` (with the true distance p0-p1 when ``--distance``) and scored by the
held-out tip error over 500 random configurations (base frame aligned). ``--collision`` plans
with the self-collision check of the robot's collision geometry, as ``urdfcal plan`` does (the
default plans without it).

    python scripts/plan_benchmark.py [--seeds 5] [--points 3] [--orientations 8] [--distance] [--collision]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import urdfcal
from urdfcal.design.plan import PlanRequest, load_collision_checker, plan_session, tilt_of, within_margin
from urdfcal.design.simulate import (
    all_distances,
    angles_from_configurations,
    held_out_error,
    perturb,
    simulate_session,
    solve_position_ik,
)
from urdfcal.errors import CalibrationError
from urdfcal.session.data import Dataset, Distance

TOUCH, ENCODER = 1e-4, 20e-6


def execute(robot, truth, plan, rng) -> Dataset:
    """The planned session recorded on the true arm (see the module docstring)."""
    rows, labels = [], []
    for a, label in zip(plan.angles, plan.labels):
        X = plan.points[int(label[1:])] + rng.normal(0.0, TOUCH, 3)
        q = solve_position_ik(robot, truth.model, X, truth.tcp, robot.configurations(a)[0])
        if q is None:
            continue
        rows.append(angles_from_configurations(robot, q)[0])
        labels.append(label)
    angles = np.array(rows) + rng.normal(0.0, ENCODER, (len(rows), robot.n_joints)) * ~robot.prismatic
    return Dataset.from_arrays(angles, labels)


def score(robot, ds, truth, rng) -> float:
    try:
        result = urdfcal.calibrate(robot, ds)
    except CalibrationError:
        return float("nan")
    return held_out_error(robot, result.model.tips, truth, rng)["rms"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=["ur5", "panda"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--points", type=int, default=3)
    ap.add_argument("--orientations", type=int, default=8)
    ap.add_argument("--distance", action="store_true", help="both sessions get the true distance p0-p1")
    ap.add_argument("--collision", action="store_true", help="plan with the self-collision check (as urdfcal plan)")
    args = ap.parse_args()
    print(f"{args.points} points x {args.orientations} orientations, touch {TOUCH * 1e3:g} mm, encoders "
          f"{ENCODER * 1e6:g} urad, {'with' if args.distance else 'without'} a known distance, "
          f"{'with' if args.collision else 'without'} the self-collision check; held-out RMS [mm]")
    print(f"{'robot':7s} {'seed':>4s} {'random':>8s} {'planned':>8s} {'ratio':>6s} {'pred.plan':>9s} "
          f"{'plan s':>6s} {'max tilt':>8s} {'in limits':>9s}")
    for name in args.robots:
        robot = urdfcal.load_robot(name)
        ratios = []
        t0 = time.perf_counter()
        collisions = load_collision_checker(robot) if args.collision else None
        t_checker = time.perf_counter() - t0
        for seed in range(args.seeds):
            rng = np.random.default_rng(seed)
            truth = perturb(robot, rng)
            session = simulate_session(robot, rng, args.points, args.orientations, TOUCH, ENCODER, truth=truth)
            ds_r = session.dataset
            t0 = time.perf_counter()
            plan = plan_session(robot, PlanRequest(tcp=truth.tcp, orientations=args.orientations, n_points=args.points,
                                                   known_distance=args.distance), np.random.default_rng(100 + seed),
                                collisions)
            t_plan = time.perf_counter() - t0 + (t_checker if seed == 0 else 0.0)  # the checker is built once
            ds_p = execute(robot, truth, plan, rng)
            if args.distance:
                ds_r = ds_r.with_distances(all_distances(session)[:1])
                d01 = float(np.linalg.norm(plan.points[0] - plan.points[1]))
                ds_p = ds_p.with_distances([Distance("p0", "p1", d01)])
            e_r, e_p = score(robot, ds_r, truth, rng), score(robot, ds_p, truth, rng)
            ratios.append(e_p / e_r)
            T = robot.frame_poses(plan.angles)
            print(f"{name:7s} {seed:4d} {e_r * 1e3:8.3f} {e_p * 1e3:8.3f} {e_p / e_r:6.2f} "
                  f"{plan.predicted_rms * 1e3:9.3f} {t_plan:6.1f} {np.rad2deg(tilt_of(T[:, :3, :3]).max()):8.1f} "
                  f"{str(bool(within_margin(robot, plan.angles).all())):>9s}")
        print(f"{name:7s} median planned/random {np.nanmedian(ratios):.2f}")


if __name__ == "__main__":
    main()
