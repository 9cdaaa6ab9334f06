"""Sub-commands ``plan`` and ``assess``: argument parsing, files and printing around
:mod:`urdfcal.design.plan` (the experiment-design math)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UrdfcalError
from .arguments import (
    add_distance_tolerance_arg,
    add_robot_args,
    add_tolerance_args,
    nonnegative_float,
    nonnegative_int,
    output_file,
    positive_float,
    positive_int,
    prior_from_args,
    robot_options,
)

WEAK_SHOWN = 3
"""Weak directions printed (weakest first)."""

SIGMA_FLOOR = 1e-5
"""m: the noise level ``assess --fit`` uses at least (a fit of exact data has σ̂ → 0)."""


def register(sub) -> None:
    """Add ``plan`` and ``assess`` to an argparse sub-parser collection."""
    p = sub.add_parser("assess", help="before fitting: what calibrating a recorded pivot session can be expected to give")
    add_robot_args(p, html=False)
    p.add_argument("--data", required=True, type=Path, help="pivot CSV: point,<joint names>")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    p.add_argument("--distance", nargs=3, action="append", default=[], metavar=("A", "B", "METRES"),
                   help="known distance between fixed points A and B (repeatable)")
    p.add_argument("--distances", type=Path, help="CSV of known distances a,b,metres (from import-sockets)")
    add_distance_tolerance_arg(p)
    _add_noise_args(p)
    p.add_argument("--max-tilt-deg", type=positive_float, default=40.0,
                   help="tilt of the extra orientations suggested is 3/4 of this (default 40 deg)")
    p.add_argument("--fit", action="store_true",
                   help="(always on now: assess runs calibrate's fit and gives its verdict)")
    add_tolerance_args(p)
    p.set_defaults(func=cmd_assess)

    p = sub.add_parser("plan", help="plan a pivot session: configurations to record, chosen for observability")
    add_robot_args(p, html=False)
    p.add_argument("--points", type=positive_int, default=3, help="fixed points to choose within reach, above the base frame's xy plane (default 3)")
    p.add_argument("--point", nargs=3, action="append", default=[], type=float, metavar=("X", "Y", "Z"),
                   help="a fixed point in the base frame [m] (repeatable; replaces --points)")
    p.add_argument("--orientations", type=positive_int, default=8, help="orientations per point (default 8)")
    p.add_argument("--tcp", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"),
                   help="tool tip in the tool frame [m] (the pointer's design value)")
    p.add_argument("--max-tilt-deg", type=float, default=40.0,
                   help="tool z axis within this angle of -z of the base frame (default 40 deg)")
    p.add_argument("--known-distance", action="store_true",
                   help="distances will be measured: p0-p1, and p1-p2 with three or more points (they fix the length "
                        "scale and check each other)")
    p.add_argument("--pool", type=positive_int, default=60, help="candidate orientations per point (default 60)")
    p.add_argument("--no-collision", action="store_true", help="skip the self-collision check")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    _add_noise_args(p)
    add_tolerance_args(p)
    p.add_argument("--out", required=True, type=output_file, help="pivot CSV to write (rows to record)")
    p.add_argument("--force", action="store_true", help="replace an existing output file (not an input)")
    _add_pendant_args(p)
    p.add_argument("--check", action="store_true", help="plan a check of a calibration instead (urdfcal check): "
                   "--orientations at one point, most sensitive to every joint's zero")
    p.add_argument("--verbose", action="store_true",
                   help="print each planning stage on stderr with the time so far (without it a terminal shows one "
                        "progress line)")
    p.set_defaults(func=cmd_plan)


def _add_pendant_args(p) -> None:
    p.add_argument("--format", choices=("csv", "ur-pendant"), default="csv",
                   help="--out as csv (the pivot CSV of rows to record, default) or ur-pendant (a sheet for the teach "
                        "pendant: degrees on the turn nearest the previous pose, tilt and spin in words)")
    p.add_argument("--urscript", type=output_file, metavar="FILE",
                   help="also write a URScript program that moves (movej, slowly) to a hover pose above each point")
    p.add_argument("--hover-mm", type=positive_float, default=30.0,
                   help="--urscript: the tip this far above the point along the tool axis (default 30 mm)")


def _stage_pendant(out, args, robot, plan, tcp) -> None:
    """The ur-pendant sheet (as --out) and the --urscript program, staged in ``out``."""
    from ..design import pendant

    hovers = pendant.hover_poses(robot, plan.angles, plan.labels, plan.points, tcp, args.hover_mm * 1e-3) \
        if args.urscript else None
    if args.format == "ur-pendant":
        out.stage(args.out, pendant.sheet(robot, plan.angles, plan.labels, plan.points, tcp, hovers))
    if hovers is not None:
        out.stage(args.urscript, pendant.urscript(robot, hovers))


def _add_noise_args(p) -> None:
    p.add_argument("--touch-mm", type=positive_float, default=0.1, help="touch noise per axis (default 0.1 mm)")
    p.add_argument("--encoder-urad", type=nonnegative_float, default=20.0, help="encoder noise (default 20 urad)")


def _noise(args):
    from ..design.plan import Noise

    return Noise(touch=args.touch_mm * 1e-3, encoder=args.encoder_urad * 1e-6)


def _load_robot(args):
    from ..model.robot import load_robot

    return load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))


def _print_weak(weak) -> None:
    if not weak:
        print("weak directions: none (the data outweigh the tolerances in every observable direction)")
        return
    print(f"weak directions ({len(weak)}; data/prior < 1, weakest first):")
    for w in weak[:WEAK_SHOWN]:
        print(f"  - {w.describe()}")
    if len(weak) > WEAK_SHOWN:
        print(f"  ... and {len(weak) - WEAK_SHOWN} more")


def cmd_assess(args) -> int:
    """``assess``: calibrate's verdict on the session (the same judge), with what the session
    determines and how to make it better. A plan (rows not yet recorded) gets the verdict of a
    simulated recording of it, said as "expected"."""
    from ..fit.judge import judge_session
    from .arguments import load_session

    prior = prior_from_args(args)
    robot = _load_robot(args)
    ds = load_session(args, robot)  # every input checked (distance units too) before any work
    planned = _plan_note(robot, ds)
    if planned is not None:
        print(f"note: {planned}; calibrate would refuse this session as it is")
        judged, what = _expected_judgement(robot, ds, args, prior), "expected verdict of a simulated recording of it"
    else:
        judged, what = judge_session(robot, ds, prior), "verdict"
    sigma = None if judged.result is None else max(judged.result.uncertainty.sigma, SIGMA_FLOOR)
    print(f"session {args.data}: {ds.n_samples} samples on {ds.n_points} points, {len(ds.distances)} known distance(s)")
    _print_design(robot, ds, args, prior, sigma, judged)
    print(f"{what}: {judged.line()}")
    if planned is None:
        print("calibrate would " + {"GOOD": "write the result (exit 0)",
                                    "WEAK": "write the result (exit 0); with --require-good it writes nothing (exit 2)",
                                    "NOT-BETTER": "write nothing (exit 2; --write-not-better writes it)",
                                    "REFUSED": "refuse the session (exit 2)"}[judged.word])
    return 2 if judged.word == "REFUSED" and planned is None else 0


def _print_design(robot, ds, args, prior, sigma, judged) -> None:
    """What the session determines and its weak directions (linearised at nominal, with the fit's
    noise level when there is a fit), for advice; the verdict is the judge's, not this."""
    from ..design.plan import assess
    from ..errors import CalibrationError

    try:
        a = assess(robot, ds, _noise(args), prior=prior, sigma=sigma, max_tilt=float(np.deg2rad(args.max_tilt_deg)))
    except CalibrationError as exc:  # no TCP from these orientations: the verdict says so
        print(f"design: {' '.join(str(exc).split())}")
        return
    print(f"identifiable parameters: {a.identified} of {a.structural} (a rich session's)")
    source = (f"the data's own after the fit, at least {SIGMA_FLOOR * 1e3:g} mm" if sigma is not None
              else "--touch-mm and --encoder-urad")
    print(f"noise: {a.sigma * 1e3:.3f} mm per axis ({source})")
    if not ds.distances:
        print("  no known distance: the length scale rests on the nominal link lengths — give one --distance")
    _print_weak(a.weak)
    q = None if judged.result is None else judged.result.quality
    if q is not None:
        if q.nominal is not None:
            print(q.nominal.describe())
        if q.judgement is not None:
            print(q.judgement.parts.describe())
            if q.judgement.slip:
                print(f"known distance: {q.judgement.slip}")


EXPECTED_DRAWS = 3
"""Simulated recordings of a plan ``assess`` judges; the worst word is said (an expectation must
not be more optimistic than calibrate on a recording)."""


def _expected_judgement(robot, plan_ds, args, prior):
    """The judge's verdict on simulated recordings of the plan ``plan_ds``: true arms drawn from
    the tolerances, the touch noise of --touch-mm; the worst of ``EXPECTED_DRAWS`` draws."""
    from ..design.rehearsal import rehearse
    from ..fit.judge import REFUSED, judge_session
    from ..fit.verdict import OUTCOMES

    order = {w: i for i, w in enumerate((*OUTCOMES, REFUSED))}
    worst = None
    for seed in range(EXPECTED_DRAWS):
        r = rehearse(robot, plan_ds.with_distances([]), np.random.default_rng(seed), touch_sigma=args.touch_mm * 1e-3,
                     encoder_sigma=args.encoder_urad * 1e-6)
        ds = r.session.dataset.with_distances(_same_pairs(plan_ds, r.session))
        judged = judge_session(robot, ds, prior, data_errors_refuse=True)
        if worst is None or order[judged.word] > order[worst.word]:
            worst = judged
    return worst


def _same_pairs(plan_ds, session) -> list:
    """The simulated session's true distances between the pairs the plan's distances name."""
    from ..design.simulate import all_distances

    wanted = {(d.a, d.b) for d in plan_ds.distances}
    return [d for d in all_distances(session) if (d.a, d.b) in wanted]


def _plan_note(robot, ds) -> str | None:
    """Why ``ds`` looks like a plan rather than a recording, or None (see :mod:`urdfcal.fit.plausible`)."""
    from ..errors import CalibrationError, DataError
    from ..fit.plausible import check_recorded

    try:
        check_recorded(robot.frame_poses(ds.angles), ds)
    except DataError as exc:
        return str(exc)
    except CalibrationError:
        return None  # no TCP from these orientations: assess says so itself
    return None


def cmd_plan(args) -> int:
    if args.check:
        from .check_commands import cmd_plan_check

        return cmd_plan_check(args)
    from ..design.plan import PlanRequest, plan_session
    from ..files import OutputPlan
    from ..session.data import write_csv

    if not (0.0 < args.max_tilt_deg <= 90.0) or not np.isfinite(args.max_tilt_deg):
        raise UrdfcalError(f"--max-tilt-deg {args.max_tilt_deg:g}: give an angle in (0, 90] deg (the tool must be "
                           "able to tilt to turn about the point)")
    tcp = np.array(args.tcp, dtype=float)
    if not np.all(np.isfinite(tcp)):
        raise UrdfcalError(f"--tcp {' '.join(map(str, args.tcp))}: give three finite numbers [m]")
    points = np.array(args.point, dtype=float) if args.point else None
    if points is not None and not np.all(np.isfinite(points)):
        raise UrdfcalError("--point: give three finite numbers [m] per point")
    n_points = len(points) if points is not None else args.points
    if args.known_distance and n_points < 2:
        raise UrdfcalError("--known-distance needs at least 2 points (it is the distance p0-p1)")
    prior = prior_from_args(args)
    robot = _load_robot(args)
    import time

    with OutputPlan(list(robot.source_files), force=args.force) as out:
        out.file(args.out, "--out")
        if args.urscript:
            out.file(args.urscript, "--urscript")
        t0 = time.perf_counter()
        collisions = None if args.no_collision else _collision_checker(robot)
        req = PlanRequest(tcp=tcp, orientations=args.orientations, n_points=n_points, points=points,
                          max_tilt=float(np.deg2rad(args.max_tilt_deg)), noise=_noise(args), prior=prior,
                          pool=args.pool, known_distance=args.known_distance)
        progress = _plan_progress(t0, args.verbose)
        plan = plan_session(robot, req, np.random.default_rng(args.seed), collisions, progress)
        progress.bar.close()
        elapsed = time.perf_counter() - t0
        ds = plan.dataset()
        if args.format == "csv":
            out.stage_with(args.out, lambda tmp: write_csv(tmp, ds, robot.joint_names))
        _stage_pendant(out, args, robot, plan, tcp)  # --format ur-pendant, --urscript
        out.publish()
    print(f"planned {len(plan.angles)} rows on {len(plan.points)} points in {elapsed:.1f} s -> {args.out}")
    for g, X in enumerate(plan.points):
        print(f"  p{g}: {X[0]: .4f} {X[1]: .4f} {X[2]: .4f} m (base frame {robot.base_frame}), "
              f"{plan.labels.count(f'p{g}')} orientations from {plan.pool_sizes[g]} feasible candidates")
    coll = ("not checked (--no-collision)" if args.no_collision else
            "no collision geometry in the URDF: not checked" if plan.collision_pairs is None else
            f"checked ({plan.collision_pairs} link pairs)")
    print(f"self-collision: {coll}")
    print(f"noise: {plan.sigma * 1e3:.3f} mm per axis at the tip (touch + encoders)")
    print(f"predicted workspace error after calibrating: planned {plan.predicted_rms * 1e3:.3f} mm, random session "
          f"of the same size {plan.random_rms * 1e3:.3f} mm (median), nominal {plan.nominal_rms * 1e3:.3f} mm")
    if args.known_distance:
        from ..design.plan import distance_pairs

        pairs = distance_pairs(len(plan.points))
        for a, b in pairs:
            d = float(np.linalg.norm(plan.points[a] - plan.points[b]))
            print(f"  measure the distance p{a}-p{b} (nominal {d:.4f} m) and give it as --distance p{a} p{b} METRES")
        if len(pairs) > 1:
            print("  (two distances check each other: a slip in one is caught, where one alone can only be checked "
                  "against the nominal link lengths)")
    else:
        print("  (no known distance: the held length scale floors both, and the prediction trusts one nominal length "
              "to its tolerance; --known-distance if you can measure p0-p1)")
    _print_weak(plan.weak)
    for note in plan.infeasible:
        print(f"infeasible: {note}")
    return 0


class _PlanProgress:
    """A progress callback for plan_session, ``(text, done, total)``: with ``verbose`` each stage
    as one stderr line with the time so far, otherwise a bar on a terminal (cli.progress). (A 3 x 8
    plan takes seconds: inverse kinematics and the collision check dominate.)"""

    def __init__(self, t0: float, verbose: bool):
        from .progress import StageBar

        self.t0, self.verbose, self.bar = t0, verbose, StageBar("plan")

    def __call__(self, text: str, done: int | None = None, total: int | None = None) -> None:
        import sys
        import time

        if self.verbose:
            print(f"plan: {time.perf_counter() - self.t0:5.1f} s  {text}", file=sys.stderr, flush=True)
        else:
            self.bar.update(text, done, total)


def _plan_progress(t0: float, verbose: bool = True) -> _PlanProgress:
    return _PlanProgress(t0, verbose)


def _collision_checker(robot):
    """Self-collision checker of the robot's collision geometry, or None if the URDF declares none
    (geometry that is declared but cannot be loaded is refused: see ``load_collision_checker``)."""
    from ..design.plan import load_collision_checker

    return load_collision_checker(robot)
