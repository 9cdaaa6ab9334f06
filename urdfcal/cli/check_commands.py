"""Sub-command ``check``: is a calibration still good, and where is a new tool's tip?

Argument parsing, files and printing around :mod:`urdfcal.fit.check` (the math). Exit 0 HOLDS,
1 DRIFTED, 2 bad input (one line).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import DataError, RobotError, UrdfcalError
from .arguments import add_robot_args, output_file, positive_float, robot_options

TOUCH_MM_RANGE = (1e-3, 5.0)
"""A stated touch noise [mm] outside this is refused: 0.1 mm given in µm (100) or in m (0.0001)."""

UNIT_RATIO = 100.0
"""A known point this many times farther from (or nearer to) the base than the check's own fit
of it is a unit slip (mm for m), refused before any work."""

DRIFTED = 1
"""Exit status of a check that finds the arm changed."""


def register(sub) -> None:
    """Add ``check`` to an argparse sub-parser collection."""
    p = sub.add_parser("check", help="is a calibration still good? HOLDS or DRIFTED from a short session "
                                     "(one point, ~8 orientations), and the tool's tip on the calibrated model")
    add_robot_args(p, html=False)
    p.add_argument("--calibrated", required=True, type=Path, help="URDF written by urdfcal calibrate")
    p.add_argument("--data", required=True, type=Path, help="the check session's pivot CSV: point,<joint names>")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    p.add_argument("--calibration-report", type=Path, metavar="R.json",
                   help="calibrate's JSON report (--report) of that calibration: its noise level and uncertainty")
    p.add_argument("--point-from", nargs=2, metavar=("REPORT.json", "NAME"),
                   help="the check re-touches point NAME of that calibration (fixture unmoved): use its calibrated "
                        "position, so the check also sees the base and joint 1 (the report also serves as "
                        "--calibration-report)")
    p.add_argument("--touch-mm", type=positive_float,
                   help="without a calibration report: the touch noise per axis to assume [mm] (the calibrated "
                        "model's own error is then not counted)")
    p.add_argument("--false-alarm", type=float, default=None, metavar="P",
                   help="rate of DRIFTED for a correct calibration the limit is set for (default 0.01)")
    p.add_argument("--tcp-name", "--tcp-frame", dest="tcp_name", default="tcp",
                   help="TCP link of the calibrated URDF (default tcp)")
    p.add_argument("--report", type=output_file, help="JSON report of the check to write")
    p.add_argument("--out", type=output_file,
                   help="write the calibrated URDF with the re-estimated tip as its TCP, nothing else changed "
                        "(only when the check HOLDS)")
    p.add_argument("--force", action="store_true", help="replace existing output files (regular files that are not inputs)")
    p.set_defaults(func=cmd_check)


def _read_report(path: Path) -> dict:
    """A calibrate JSON report, checked for what the check reads (DataError naming the file)."""
    from ..files import quoted, read_input_text

    text = read_input_text(path, "calibration report", DataError)  # the one input layer: a regular file, size-limited
    try:
        report = json.loads(text)
    except ValueError as exc:
        raise DataError(f"{path}: not a JSON report of urdfcal calibrate ({quoted(str(exc))})") from None
    except RecursionError:
        raise DataError(f"{path}: not a JSON report of urdfcal calibrate (nested too deep)") from None
    need = ("noise_sigma_mm", "samples", "points", "identified", "parameters", "tcp", "per_point")
    missing = [k for k in need if not isinstance(report, dict) or k not in report]
    if missing:
        raise DataError(f"{path}: no '{missing[0]}' key: give the JSON report urdfcal calibrate --report wrote")
    sigma = report["noise_sigma_mm"]
    if not isinstance(sigma, (int, float)) or not (1e-4 <= sigma <= 10.0):
        raise DataError(f"{path}: noise_sigma_mm = {quoted(sigma)} is not a touch noise level in mm (1e-4 to 10)")
    return report


def _noise(args, report: dict | None, report_path: Path | None):
    from ..fit.check import STATED_DOF, CheckNoise, report_noise

    if report is not None:
        return report_noise(report, str(report_path))
    return CheckNoise(args.touch_mm * 1e-3, STATED_DOF, 0.0, "--touch-mm (stated)")


def _check_flags(args) -> float:
    """The flags' own sense, before any file is read; returns the false-alarm rate."""
    from ..fit.check import FALSE_ALARM

    alpha = FALSE_ALARM if args.false_alarm is None else args.false_alarm
    if not (math.isfinite(alpha) and 0.0 < alpha <= 0.5):
        raise UrdfcalError(f"--false-alarm {alpha:g}: give a rate in (0, 0.5], e.g. 0.01")
    if args.touch_mm is not None:
        lo, hi = TOUCH_MM_RANGE
        if not lo <= args.touch_mm <= hi:
            unit = "in micrometres" if args.touch_mm > hi else "in metres"
            raise UrdfcalError(f"--touch-mm {args.touch_mm:g}: a touch noise of {args.touch_mm:g} mm is not plausible "
                               f"(given {unit}?); give it in mm, e.g. 0.1")
    if args.calibration_report is None and args.point_from is None and args.touch_mm is None:
        raise UrdfcalError("the check needs the calibration's noise level: give --calibration-report R.json "
                           "(calibrate --report wrote it), or state one with --touch-mm")
    return alpha


def _known_point(report: dict, path: Path, name: str, ds, sigma: float):
    """The KnownPoint ``name`` of a calibration report, and the check's group it is."""
    from ..fit.check import KnownPoint

    entry = next((p for p in report["per_point"] if p.get("label") == name), None)
    if entry is None:
        labels = ", ".join(str(p.get("label")) for p in report["per_point"])
        raise DataError(f"--point-from {path} {name}: the calibration has no point '{name}' (its points: {labels})")
    position = np.array(entry.get("position", []), dtype=float)
    if position.shape != (3,) or not np.all(np.isfinite(position)):
        raise DataError(f"{path}: point '{name}' has no 'position': calibrate the session again with this "
                        "version of urdfcal (its reports carry the points' positions)")
    if name in ds.labels:
        group = ds.labels.index(name)
    elif ds.n_points == 1:
        group = 0
    else:
        raise DataError(f"--point-from {path} {name}: {ds.n_points} points in the check data and none is named "
                        f"'{name}'; name the re-touched point '{name}' in the CSV")
    samples = max(int(entry.get("samples", 1)), 1)
    return KnownPoint(group, position, sigma / math.sqrt(samples))


def _check_units(kp, fitted: np.ndarray, path: Path, name: str) -> None:
    """Refuse a known point 1000× off from where the check puts it (a position in mm for m)."""
    a, b = float(np.linalg.norm(kp.position)), float(np.linalg.norm(fitted))
    if b > 0 and (a > UNIT_RATIO * b or a < b / UNIT_RATIO):
        raise DataError(f"{path}: point '{name}' is at {a:.4g} from the base but the check touches it at {b:.4g} m: "
                        "a position in mm for m? The report's positions are in metres")


def _explain(robot, result) -> list[str]:
    """What the check says changed, in words."""
    from ..fit.check import DETECT_POWER

    def amount(k, value) -> str:
        return f"{value * 1e3:+.3f} mm" if robot.joint_types[k] == "prismatic" else f"{np.rad2deg(value):+.3f} deg"

    lines: list[str] = []
    if result.holds:
        return lines
    names = [robot.joint_names[k] for k in result.explained_by]
    move = result.point_move
    if len(names) == 1:
        k = result.explained_by[0]
        c = result.changes[k]
        lines.append(f"what changed: the zero of {names[0]} (joint {k + 1}): {amount(k, c.estimate)} "
                     f"± {amount(k, c.std).lstrip('+')} (at its reading + this it is where the calibration has it); "
                     "no other single joint's zero explains the check")
    elif names:
        lines.append("what changed: the check cannot tell which: a zero change of any one of " + ", ".join(
            f"{robot.joint_names[k]} ({amount(k, result.changes[k].estimate)} ± "
            f"{amount(k, result.changes[k].std).lstrip('+')})" for k in result.explained_by)
                     + " explains it; a check in other orientations (plan --check) or a calibration tells them apart")
    else:
        lines.append("what changed: no single joint's zero change explains the scatter: more than one thing changed, "
                     "or something a zero cannot (a bent link, a loose tool or fixture, a mis-touch): recalibrate")
    if move is not None and move.explains:
        shift = np.linalg.norm(move.shift, axis=1).max()
        lines.append(f"or the fixture (or the arm's base) moved by {shift * 1e3:.3f} mm: with the point set free the "
                     f"check holds ({move.statistic:.2f} <= {move.limit:.2f})")
    invisible = [robot.joint_names[c.joint] for c in result.changes if not c.visible]
    if invisible:
        lines.append(f"not seen by this check: {', '.join(invisible)} (a shifted point or a new tip absorbs their "
                     f"zero; detection at {DETECT_POWER:.0%} power)")
    return lines


def _doc(robot, result, noise, tcp_old, known, data_path, notes) -> dict:
    def per_joint(c) -> dict:
        unit = "m" if robot.joint_types[c.joint] == "prismatic" else "rad"
        finite = (lambda v: float(v) if math.isfinite(v) else None)  # noqa: E731
        return {"name": robot.joint_names[c.joint], "unit": unit, "estimate": finite(c.estimate), "std": finite(c.std),
                "statistic": finite(c.statistic), "limit": finite(c.limit), "reduction": finite(c.reduction),
                "explains": c.explains,
                "detectable": finite(c.detectable)}

    return {
        "robot": robot.name, "data": str(data_path), "verdict": result.verdict, "statistic": result.statistic,
        "dof": result.dof, "limit": result.limit, "false_alarm": result.false_alarm,
        "joint_statistic": result.joint_statistic,
        "joint_limit": result.joint_limit if math.isfinite(result.joint_limit) else None,
        "noise": {"sigma_mm": noise.sigma * 1e3, "dof": noise.dof, "source": noise.source},
        "tool_frame": robot.tool_frame, "tcp": result.tcp.tolist(), "tcp_std": result.tcp_std.tolist(),
        "tcp_calibrated": tcp_old.tolist(), "tcp_change": (result.tcp - tcp_old).tolist(),
        "tcp_change_mm": float(np.linalg.norm(result.tcp - tcp_old) * 1e3),
        "points": [{"index": g, "position": X.tolist(), "known": any(kp.group == g for kp in known)}
                   for g, X in enumerate(result.points)],
        "rms_mm": float(np.sqrt(np.mean(result.residuals**2)) * 1e3),
        "joints": [per_joint(c) for c in result.changes],
        "explained_by": [robot.joint_names[k] for k in result.explained_by],
        "point_move": None if result.point_move is None else {
            "statistic": result.point_move.statistic, "limit": result.point_move.limit,
            "shift_mm": (result.point_move.shift * 1e3).tolist(), "explains": result.point_move.explains},
        "notes": notes,
    }


def cmd_check(args) -> int:
    from ..files import OutputPlan
    from ..fit import check
    from ..fit.report import dumps
    from ..model.robot import load_robot
    from ..model.urdf_writer import with_joint_xyz
    from .arguments import load_session

    alpha = _check_flags(args)
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    try:
        calibrated = load_robot(str(args.calibrated), robot.base_frame, robot.tool_frame, robot_options(args))
    except RobotError as exc:
        raise RobotError(f"--calibrated {args.calibrated}: {exc} (give the URDF calibrate wrote for {robot.name})") from None
    if calibrated.joint_names != robot.joint_names:
        raise UrdfcalError(f"{args.calibrated}: its chain ({', '.join(calibrated.joint_names)}) is not {robot.name}'s "
                           f"({', '.join(robot.joint_names)})")
    if not any(f.name == args.tcp_name for f in calibrated.model.frames):
        raise UrdfcalError(f"{args.calibrated}: no link '{args.tcp_name}': give the URDF urdfcal calibrate wrote "
                           "(or its TCP link's name with --tcp-name)")
    try:
        tcp_old = check.frame_tip(calibrated, args.tcp_name)
    except ValueError as exc:
        raise UrdfcalError(f"{args.calibrated}: {exc}") from None
    report_path = args.calibration_report or (Path(args.point_from[0]) if args.point_from else None)
    point_path = Path(args.point_from[0]) if args.point_from else None
    inputs = [*robot.source_files, args.data, args.calibrated, report_path, point_path]
    notes: list[str] = []
    with OutputPlan(inputs, force=args.force) as plan:  # the outputs checked before any work
        for path, what in ((args.out, "--out"), (args.report, "--report")):
            if path is not None:
                plan.file(path, what)
        report = _read_report(report_path) if report_path is not None else None
        point_report = report if point_path == report_path else (_read_report(point_path) if point_path else None)
        ds = load_session(args, robot)
        noise = _noise(args, report, report_path)
        T, axes, origins = check.chain_screws(calibrated, ds.angles)
        known = []
        if point_report is not None and point_path is not None:
            kp = _known_point(point_report, point_path, args.point_from[1], ds, noise.sigma)
            from ..fit.pivot import group_means

            rough = group_means(T[:, :3, :3] @ tcp_old + T[:, :3, 3], ds.group, ds.n_points)[kp.group]
            _check_units(kp, rough, point_path, args.point_from[1])
            known = [kp]
        free = ds.n_points - len(known)
        if 3 * ds.n_samples - 3 - 3 * free < 6:
            raise DataError(f"{args.data}: {ds.n_samples} samples on {ds.n_points} point(s) are too few to check: "
                            "touch the point in at least 4 orientations (8 recommended: plan --check)")
        if not known:
            from ..fit.pivot import pivot_tcp

            pivot_tcp(T, ds.group, ds.n_points)  # refuses orientations that cannot fix the tip (one line)
        model_cov = None
        if report is not None and "covariance" in report:
            try:
                model_cov = check.report_tip_covariance(robot, check.report_model(robot, report), ds.angles, T)
            except (ValueError, KeyError, TypeError) as exc:
                raise DataError(f"{report_path}: {exc}; give the report of the calibration that wrote "
                                f"{args.calibrated}") from None
        elif report is not None:
            notes.append(f"{report_path} has no 'covariance' (an older urdfcal): the calibrated model's own error is "
                         "not counted, so a weak calibration may read as DRIFTED")
        else:
            notes.append("no calibration report: the noise is the stated --touch-mm and the calibrated model's own "
                         "error is not counted; give --calibration-report for the calibrated false-alarm rate")
        result = check.check_session(T, ds.group, ds.n_points, check.Screws(axes, origins, robot.prismatic), noise,
                                     known, alpha, model_cov)
    doc = _doc(robot, result, noise, tcp_old, known, args.data, notes)
    written = args.out is not None and result.holds  # a TCP on a drifted model would be wrong
    with OutputPlan(inputs, force=args.force) as plan:
        if args.report is not None:
            plan.file(args.report, "--report")
            plan.stage(args.report, dumps(doc))
        if written:
            plan.file(args.out, "--out")
            parent = _tcp_parent(calibrated, args.tcp_name)
            T_parent = calibrated.frame_poses(np.zeros((1, robot.n_joints)), frame=parent)[0]
            T_tool = calibrated.frame_poses(np.zeros((1, robot.n_joints)))[0]
            rel = np.linalg.inv(T_parent) @ T_tool
            xyz = rel[:3, :3] @ result.tcp + rel[:3, 3]
            plan.stage(args.out, with_joint_xyz(args.calibrated, f"{args.tcp_name}_joint", xyz))
        plan.publish()
    _print(robot, result, noise, tcp_old, ds, notes)
    if written:
        print(f"wrote {args.out} (the calibrated URDF with the new TCP; nothing else changed)")
    elif args.out is not None:
        print(f"not written: {args.out} (the arm drifted: a TCP on a drifted model would be wrong; recalibrate)")
    if args.report is not None:
        print(f"wrote {args.report}")
    return 0 if result.holds else DRIFTED


def _tcp_parent(calibrated, tcp_name: str) -> str:
    """The link the TCP link is fixed to (the parent of ``<tcp_name>_joint``)."""
    model = calibrated.model
    frame = next(f for f in model.frames if f.name == tcp_name)
    joint_frame = model.frames[frame.parentFrame]
    return model.frames[joint_frame.parentFrame].name if joint_frame.name == f"{tcp_name}_joint" else joint_frame.name


def _print(robot, result, noise, tcp_old, ds, notes) -> None:
    mm = lambda v: " ".join(f"{x * 1e3:+.3f}" for x in v)  # noqa: E731
    print(f"{ds.n_samples} samples on {ds.n_points} point(s); noise {noise.sigma * 1e3:.4f} mm per axis from {noise.source}")
    print(f"tip scatter under the calibrated model: {np.sqrt(np.mean(result.residuals**2)) * 1e3:.4f} mm RMS per axis")
    print(f"statistic {result.statistic:.3f} (F-distributed with {result.dof} and {noise.dof:.0f} degrees of freedom), "
          f"limit {result.limit:.3f}; largest drop one joint's zero makes {result.joint_statistic:.2f} (F with 1 and "
          f"{noise.dof:.0f}), limit {result.joint_limit:.2f}; together set for a false-alarm rate of {result.false_alarm:.1%}")
    print(f"TCP in {robot.tool_frame}: [{', '.join(f'{v:.6f}' for v in result.tcp)}] m "
          f"(± {mm(result.tcp_std).replace('+', '')} mm); change from the calibrated URDF's: {mm(result.tcp - tcp_old)} mm "
          f"({np.linalg.norm(result.tcp - tcp_old) * 1e3:.3f} mm)")
    detect = []
    for c in result.changes:
        if c.visible:
            unit = f"{c.detectable * 1e3:.3f} mm" if robot.joint_types[c.joint] == "prismatic" else f"{np.rad2deg(c.detectable):.3f} deg"
            detect.append(f"{robot.joint_names[c.joint]} {unit}")
        else:
            detect.append(f"{robot.joint_names[c.joint]} -")
    print("smallest zero change this check detects (95%): " + ", ".join(detect))
    for line in _explain(robot, result):
        print(line)
    for note in notes:
        print(f"note: {note}")
    print(f"verdict: {result.verdict}" + (": the calibration holds (a new tool is not drift)" if result.holds
                                          else ": the arm is not the calibrated one"))


def cmd_plan_check(args) -> int:
    """``plan ROBOT --check``: ~8 orientations at one point that make a check most sensitive to
    every joint's zero, written as a pivot CSV, with the smallest change it detects per joint."""
    from ..design.check_plan import detectable_drift, plan_check
    from ..design.plan import Noise, load_collision_checker
    from ..files import OutputPlan
    from ..fit.check import STATED_DOF, CheckNoise
    from ..model.robot import load_robot
    from ..session.data import write_csv

    if not (0.0 < args.max_tilt_deg <= 90.0) or not np.isfinite(args.max_tilt_deg):
        raise UrdfcalError(f"--max-tilt-deg {args.max_tilt_deg:g}: give an angle in (0, 90] deg")
    tcp = np.array(args.tcp, dtype=float)
    if not np.all(np.isfinite(tcp)) or not 1e-3 <= np.linalg.norm(tcp) <= 2.0:
        raise UrdfcalError(f"--tcp {' '.join(map(str, args.tcp))}: give the tool tip in metres (three finite "
                           "numbers, e.g. 0 0 0.1; a tip in mm would be 1000x too far)")
    if len(args.point) > 1:
        raise UrdfcalError(f"plan --check plans one point; {len(args.point)} --point given")
    point = np.array(args.point[0], dtype=float) if args.point else None
    if point is not None and (not np.all(np.isfinite(point)) or np.linalg.norm(point) > 5.0):
        raise UrdfcalError("--point: give three finite numbers in metres (the base frame)")
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    noise = Noise(touch=args.touch_mm * 1e-3, encoder=args.encoder_urad * 1e-6)
    with OutputPlan(list(robot.source_files), force=args.force) as out:
        out.file(args.out, "--out")
        collisions = None if args.no_collision else load_collision_checker(robot)
        plan = plan_check(robot, tcp, np.random.default_rng(args.seed), point, args.orientations, args.pool,
                          float(np.deg2rad(args.max_tilt_deg)), noise, collisions=collisions)
        ds = plan.dataset("c0")
        out.stage_with(args.out, lambda tmp: write_csv(tmp, ds, robot.joint_names))
        out.publish()
    known = detectable_drift(robot, plan.angles, tcp, CheckNoise(plan.sigma, STATED_DOF), True, plan.point)

    def cells(values) -> str:
        return ", ".join(f"{name} {'-' if not np.isfinite(v) else (f'{v * 1e3:.3f} mm' if kind == 'prismatic' else f'{np.rad2deg(v):.3f} deg')}"
                         for name, kind, v in zip(robot.joint_names, robot.joint_types, values))

    X = plan.point
    print(f"planned a check of {len(plan.angles)} orientations at {X[0]: .4f} {X[1]: .4f} {X[2]: .4f} m (base frame "
          f"{robot.base_frame}) from {plan.pool} feasible candidates -> {args.out}")
    print(f"self-collision: {'not checked (--no-collision)' if args.no_collision else 'not checked: no collision geometry' if collisions is None else 'checked'}")
    print(f"noise: {plan.sigma * 1e3:.3f} mm per axis at the tip (touch + encoders)")
    print(f"smallest zero change it detects (95%, 1% false alarms), a new point: {cells(plan.detectable)}")
    print(f"  a random {len(plan.angles)} of the same candidates (median): {cells(plan.random)}")
    print(f"  the point re-touched (check --point-from, its calibrated position known): {cells(known)}")
    print("  '-': no check of this kind sees it (joint 1 at a new point: the point absorbs it; the last joint: "
          "a new tip absorbs it)")
    return 0
