"""Sub-commands ``calibrate``, ``simulate`` and ``demo``: argument parsing, files and printing.

The library calls they wrap return plain results; everything written or printed happens here.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from .cli import robot_options
from .errors import DataError, UrdfcalError


def register(sub) -> None:
    """Add the calibration sub-commands to an argparse sub-parser collection."""
    from .cli import _add_robot_args

    p = sub.add_parser("calibrate", help="calibrate a robot from a pivot CSV and write the corrected URDF")
    _add_robot_args(p)
    _add_calibration_args(p)
    p.add_argument("--out", required=True, type=Path, help="corrected URDF to write")
    p.add_argument("--report", type=Path, help="JSON report to write")
    p.add_argument("--tcp-name", default="tcp", help="name of the TCP link added to the URDF (default tcp)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    _add_view_args(p)
    p.add_argument("--plots", type=Path, help="folder for PNG plots (scatter, clouds, convergence)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("view", help="before/after scene in the browser (offline HTML or live on 127.0.0.1)")
    _add_robot_args(p)
    _add_calibrated_args(p)
    _add_view_args(p)
    p.add_argument("--serve", action="store_true", help="serve the live viewer on 127.0.0.1 until Ctrl-C")
    p.add_argument("--force", action="store_true", help="replace an existing --html file")
    p.set_defaults(func=cmd_view, distance=[], distances=None)

    p = sub.add_parser("simulate", help="simulate a pivot session on a perturbed robot (data.csv, true.urdf, truth.json)")
    _add_robot_args(p)
    p.add_argument("--out", required=True, type=Path, help="output folder")
    _add_simulation_args(p)
    p.add_argument("--force", action="store_true", help="replace existing files in the output folder")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("import-sockets", help="turn folders of hole_<k>.csv socket recordings into a pivot CSV")
    p.add_argument("folders", nargs="+", type=Path, help="one folder per placement of the socket plate")
    p.add_argument("--joints", required=True, help="comma-separated URDF joint names, in the files' column order")
    p.add_argument("--distance", type=float, help="known spacing of sockets 0 and 1 [m] (e.g. 0.05)")
    p.add_argument("--out", required=True, type=Path, help="pivot CSV to write")
    p.add_argument("--distances-out", type=Path, help="also write the known distances as CSV (for --distances)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.set_defaults(func=cmd_import_sockets)

    p = sub.add_parser("evaluate", help="consistency and distortion of nominal vs calibrated model on pivot data")
    _add_robot_args(p)
    _add_calibrated_args(p)
    _add_distance_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("demo", help="simulate a UR5 session, calibrate it and compare with the truth")
    p.add_argument("--robot", default="ur5", help="robot to simulate (default ur5)")
    p.add_argument("--base-frame", help="frame the chain starts at (default: the profile's or the URDF root)")
    p.add_argument("--tool-frame", help="frame the tool is fixed to (default: the profile's)")
    p.add_argument("--package-dir", action="append", default=[], metavar="NAME=DIR", help="folder of ROS package NAME (repeatable)")
    p.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE", help="argument of a .xacro robot (repeatable)")
    p.add_argument("--real", action="store_true",
                   help="instead: calibrate the shipped real Franka Panda recording (MUKCa) and print the held-out table")
    p.add_argument("--out", type=Path, help="folder for the demo's files (default: a new temporary folder)")
    _add_simulation_args(p)
    p.set_defaults(func=cmd_demo)


def _add_calibration_args(p) -> None:
    p.add_argument("--data", required=True, type=Path, help="pivot CSV: point,<joint names>")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    _add_distance_args(p)
    p.add_argument("--prior-length-mm", type=float, default=1.0, help="tolerance of d and a (default 1 mm)")
    p.add_argument("--prior-twist-deg", type=float, default=0.1, help="tolerance of alpha and beta (default 0.1 deg)")
    p.add_argument("--prior-offset-deg", type=float, default=0.3, help="tolerance of joint offsets (default 0.3 deg)")
    p.add_argument("--no-prior", action="store_true", help="plain least squares (no manufacturing-tolerance prior)")
    p.add_argument("--fixed-prior", action="store_true",
                   help="hold the tolerances as stated (default: the data may widen them, per family)")
    p.add_argument("--accept-weak", action="store_true",
                   help="write the result even when it is not clearly better than nominal (default: refuse, exit 2)")


def _add_calibrated_args(p) -> None:
    p.add_argument("--data", required=True, type=Path, help="pivot CSV")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    p.add_argument("--calibrated", required=True, type=Path, help="URDF written by urdfcal calibrate")
    p.add_argument("--tcp-frame", default="tcp", help="TCP link of the calibrated URDF (default tcp)")


def _load_calibrated(args, robot):
    """The calibrated URDF as a Robot whose tool frame is its TCP link, chain checked."""
    from .robot import load_robot

    calibrated = load_robot(str(args.calibrated), robot.base_frame, args.tcp_frame, robot_options(args))
    if calibrated.joint_names != robot.joint_names:
        raise UrdfcalError(f"{args.calibrated}: its chain ({', '.join(calibrated.joint_names)}) differs from {robot.name}'s")
    return calibrated


def _add_view_args(p) -> None:
    p.add_argument("--html", type=Path, help="write a self-contained before/after page (meshcat, offline)")
    p.add_argument("--sample", type=int, default=0, help="sample whose configuration the robots show (default 0)")


def _add_distance_args(p) -> None:
    p.add_argument(
        "--distance", nargs=3, action="append", default=[], metavar=("A", "B", "METRES"),
        help="known distance between fixed points A and B (repeatable)",
    )
    p.add_argument("--distances", type=Path, help="CSV of known distances a,b,metres (from import-sockets)")


def _load_data(args, robot):
    """The dataset of --data with --distance / --distances, validated against the robot."""
    from .data import check_distances, read_csv
    from .sockets import read_distances

    ds = read_csv(args.data, robot.joint_names, degrees=args.degrees, prismatic=robot.prismatic, limits=robot.joint_limits())
    given = _distances(args.distance) + (read_distances(args.distances) if args.distances else [])
    ds.distances = check_distances(ds, given)
    for warning in ds.warnings:
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return ds


def _add_simulation_args(p) -> None:
    p.add_argument("--points", type=int, default=4, help="fixed points (default 4)")
    p.add_argument("--orientations", type=int, default=12, help="orientations per point (default 12)")
    p.add_argument("--touch-mm", type=float, default=0.1, help="touch noise per axis (default 0.1 mm)")
    p.add_argument("--encoder-urad", type=float, default=20.0, help="encoder noise (default 20 urad)")
    p.add_argument("--errors", type=float, default=1.0, help="geometric error scale (1: 1 mm, 0.1 deg, 0.3 deg offsets)")
    p.add_argument("--max-tilt-deg", type=float, default=40.0, help="largest tool tilt (default 40 deg)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _distances(raw) -> list:
    from .data import Distance

    out = []
    for a, b, value in raw:
        try:
            metres = float(value)
        except ValueError:
            raise DataError(f"--distance {a} {b}: '{value}' is not a number of metres") from None
        out.append(Distance(a, b, metres, origin=f"--distance {a} {b} {value}"))
    return out


def _prior(args):
    from .calibrate import Prior

    for flag, value in (("--prior-length-mm", args.prior_length_mm), ("--prior-twist-deg", args.prior_twist_deg),
                        ("--prior-offset-deg", args.prior_offset_deg)):
        if not (np.isfinite(value) and value > 0):
            raise DataError(f"{flag} {value:g}: a tolerance must be a positive finite number")
    try:
        return Prior(
            length=args.prior_length_mm * 1e-3,
            twist=float(np.deg2rad(args.prior_twist_deg)),
            offset=float(np.deg2rad(args.prior_offset_deg)),
            enabled=not args.no_prior,
            adaptive=not args.fixed_prior,
        )
    except UrdfcalError as exc:
        raise DataError(f"--prior-*: {exc}") from None


def _check_output(path: Path, inputs: list[Path], force: bool) -> None:
    for inp in inputs:
        if path.exists() and inp is not None and Path(inp).exists() and path.resolve() == Path(inp).resolve():
            raise UrdfcalError(f"{path}: refusing to overwrite an input file")
    if path.exists() and not force:
        raise UrdfcalError(f"{path}: exists (use --force to replace it)")
    if not path.parent.exists():
        raise UrdfcalError(f"{path}: folder {path.parent} does not exist")


def _progress(stage: str, iteration: int, cost: float) -> None:
    print(f"[{stage}] iteration {iteration:3d}  cost {cost:.6e}", file=sys.stderr)


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate
    from .report import build_report, summary_lines
    from .robot import load_robot
    from .urdf_writer import write_calibrated_urdf, write_text_atomically

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    outputs = [args.out] + [p for p in (args.report, args.html) if p is not None]
    for out in outputs:
        _check_output(out, [robot.urdf_path, args.data], args.force)
    if len({p.resolve() for p in outputs}) != len(outputs):
        raise UrdfcalError(f"{args.out}: --out, --report and --html must name different files")
    ds = _load_data(args, robot)
    result = calibrate(robot, ds, prior=_prior(args), progress=_progress)
    report = build_report(robot, ds, result)
    if result.quality.weak and not args.accept_weak:
        raise UrdfcalError(f"{args.data}: {result.quality.verdict()} (nothing written; --accept-weak writes it anyway)")
    write_calibrated_urdf(robot, result.chain, result.params, result.tcp, args.out, args.tcp_name, force=args.force)
    if args.report:
        write_text_atomically(args.report, json.dumps(report, indent=2) + "\n")
    for line in summary_lines(report):
        print(line)
    print(f"wrote {args.out}" + (f" and {args.report}" if args.report else ""))
    if robot.urdf_path.suffix.lower() == ".xacro":
        print(f"note: {robot.urdf_path.name} is xacro; {args.out} is the expanded, corrected plain URDF")
    if args.html or args.plots:
        from . import viz

        scene, model = viz.scene_data(robot, result.dataset, result=result, sample=min(args.sample, result.dataset.n_samples - 1))
        if args.html:
            write_text_atomically(args.html, viz.static_page(robot, model, scene))
            print(f"wrote {args.html} (open it in a browser; it needs no network)")
            for note in viz.mesh_notes(robot):
                print(note, file=sys.stderr)
        if args.plots:
            from .cost import ChainKinematics
            from .plots import write_plots

            kin = ChainKinematics(robot, result.chain, result.dataset.angles)
            before = kin.tips(result.chain.params, result.tcp_nominal, jacobian=False)[0]
            after = kin.tips(result.params, result.tcp, jacobian=False)[0]
            paths = write_plots(args.plots, result.dataset.labels, result.rms_before, result.rms_after,
                                before, after, result.dataset.group, result.history)
            print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def cmd_view(args) -> int:
    from . import viz
    from .robot import load_robot
    from .urdf_writer import write_text_atomically

    if not args.html and not args.serve:
        raise UrdfcalError("view: give --html FILE, --serve, or both")
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    if args.html:
        _check_output(args.html, [robot.urdf_path, args.data, args.calibrated], args.force)
    calibrated = _load_calibrated(args, robot)
    ds = _load_data(args, robot)
    scene, model = viz.scene_data(robot, ds, calibrated=calibrated, sample=args.sample)
    if args.html:
        write_text_atomically(args.html, viz.static_page(robot, model, scene))
        print(f"wrote {args.html} (open it in a browser; it needs no network)")
    for note in viz.mesh_notes(robot):
        print(note, file=sys.stderr)
    if args.serve:
        def ready(url):
            print(f"meshcat viewer at {url} (listening on 127.0.0.1 only; Ctrl-C to stop)", flush=True)

        viz.serve(robot, model, scene, ready)
        print("viewer stopped")
    return 0


def cmd_import_sockets(args) -> int:
    from .data import write_csv
    from .sockets import distances_csv, read_socket_folders
    from .urdf_writer import write_text_atomically

    joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    if len(set(joints)) != len(joints):
        raise DataError(f"--joints: duplicate joint name in '{args.joints}'")
    outputs = [args.out] + ([args.distances_out] if args.distances_out else [])
    for out in outputs:
        _check_output(out, list(args.folders), args.force)
    if args.distance is not None and not (np.isfinite(args.distance) and args.distance > 0):
        raise DataError(f"--distance: {args.distance} is not a positive finite length in metres")
    ds = read_socket_folders(args.folders, len(joints), args.distance)
    write_csv(args.out, ds, joints)
    if args.distances_out:
        write_text_atomically(args.distances_out, distances_csv(ds.distances))
    print(f"wrote {args.out}: {ds.n_samples} samples on {ds.n_points} points from {len(args.folders)} placement(s)")
    if ds.distances:
        print("known distances to pass to calibrate / evaluate:")
        print(" ".join(f"--distance {d.a} {d.b} {d.metres!r}" for d in ds.distances))
        if args.distances_out:
            print(f"(or --distances {args.distances_out})")
    return 0


def cmd_evaluate(args) -> int:
    from .evaluate import consistency, model_tips
    from .robot import load_robot

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    calibrated = _load_calibrated(args, robot)
    ds = _load_data(args, robot)
    results = {
        "nominal": consistency(model_tips(robot, ds), ds),
        "calibrated": consistency(model_tips(calibrated, ds, np.zeros(3)), ds),
    }
    doc = {
        name: {
            "points": [{"label": lab, "samples": int(c), "rms_mm": float(v * 1e3)}
                       for lab, c, v in zip(ds.labels, ds.counts(), res.rms)],
            "mean_rms_mm": float(res.rms.mean() * 1e3),
            "distances": [{"a": d.a, "b": d.b, "metres": d.metres, "error_mm": float(e * 1e3)}
                          for d, e in zip(ds.distances, res.distance_errors)],
            "mean_abs_distance_error_mm": float(np.abs(res.distance_errors).mean() * 1e3) if ds.distances else None,
        }
        for name, res in results.items()
    }
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(f"{ds.n_samples} samples on {ds.n_points} points (nominal: URDF + pivot TCP fitted on this data)")
    print(f"{'point':<24} {'samples':>7} {'nominal mm':>11} {'calibrated mm':>14}")
    for g, lab in enumerate(ds.labels):
        print(f"{lab:<24} {ds.counts()[g]:7d} {results['nominal'].rms[g] * 1e3:11.4f} {results['calibrated'].rms[g] * 1e3:14.4f}")
    print(f"{'mean':<24} {'':7} {doc['nominal']['mean_rms_mm']:11.4f} {doc['calibrated']['mean_rms_mm']:14.4f}")
    for k, d in enumerate(ds.distances):
        print(f"distance {d.a}-{d.b} {d.metres:.4f} m: error {results['nominal'].distance_errors[k] * 1e3:+.4f} mm nominal, "
              f"{results['calibrated'].distance_errors[k] * 1e3:+.4f} mm calibrated")
    return 0


def cmd_simulate(args) -> int:
    from .robot import load_robot

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    args.out.mkdir(parents=True, exist_ok=True)
    files = [args.out / "data.csv", args.out / "true.urdf", args.out / "truth.json"]
    for f in files:
        _check_output(f, [robot.urdf_path], args.force)
    session, truth_doc = _simulate(robot, args)
    _write_session(robot, session, truth_doc, args.out, force=args.force)
    d = truth_doc["distances"][0] if truth_doc["distances"] else None
    print(f"wrote {', '.join(str(f) for f in files)}: {session.dataset.n_samples} samples on {session.dataset.n_points} points")
    if d:
        print(f"known distance to pass: --distance {d['a']} {d['b']} {d['metres']!r}")
    return 0


def _simulate(robot, args):
    from . import simulate

    rng = np.random.default_rng(args.seed)
    try:
        session = simulate.simulate_session(
            robot, rng, points=args.points, orientations=args.orientations,
            touch_sigma=args.touch_mm * 1e-3, encoder_sigma=args.encoder_urad * 1e-6,
            error_scale=args.errors, max_tilt=np.deg2rad(args.max_tilt_deg),
        )
    except RuntimeError as exc:
        raise UrdfcalError(str(exc)) from None
    truth_doc = {
        "robot": robot.name,
        "base_frame": robot.base_frame,
        "tool_frame": robot.tool_frame,
        "tcp": session.truth.tcp.tolist(),
        "points": {lab: X.tolist() for lab, X in zip(session.dataset.labels, session.points)},
        "distances": [{"a": d.a, "b": d.b, "metres": d.metres} for d in simulate.all_distances(session)],
        "errors": session.truth.errors,
        "noise": {"touch_m": args.touch_mm * 1e-3, "encoder_rad": args.encoder_urad * 1e-6},
        "seed": args.seed,
    }
    return session, truth_doc


def _write_session(robot, session, truth_doc, folder: Path, force: bool) -> None:
    from .data import write_csv
    from .urdf_writer import write_model_urdf, write_text_atomically

    write_csv(folder / "data.csv", session.dataset, robot.joint_names)
    tool = session.truth.model.frames[robot.tool_frame_id].placement.homogeneous
    write_model_urdf(robot, session.truth.model, tool, session.truth.tcp, folder / "true.urdf", force=force)
    write_text_atomically(folder / "truth.json", json.dumps(truth_doc, indent=2) + "\n")


def cmd_demo(args) -> int:
    from . import simulate
    from .calibrate import calibrate
    from .data import Distance
    from .report import build_report, summary_lines
    from .robot import load_robot
    from .urdf_writer import write_calibrated_urdf, write_text_atomically

    if args.real:
        return cmd_demo_real(args)
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    folder = args.out or Path(tempfile.mkdtemp(prefix="urdfcal-demo-"))
    folder.mkdir(parents=True, exist_ok=True)
    session, truth_doc = _simulate(robot, args)
    _write_session(robot, session, truth_doc, folder, force=True)
    d = truth_doc["distances"][0]
    ds = session.dataset
    ds.distances = [Distance(d["a"], d["b"], d["metres"])]
    print(f"simulated {robot.name}: {ds.n_samples} samples on {ds.n_points} points, "
          f"touch noise {args.touch_mm} mm, encoder noise {args.encoder_urad} urad; known distance {d['a']}-{d['b']}")
    result = calibrate(robot, ds, progress=_progress)
    report = build_report(robot, ds, result)
    for line in summary_lines(report):
        print(line)
    rng = np.random.default_rng(12345)
    nominal = simulate.held_out_error(robot, simulate.dh_tips(result.chain, result.chain.params, result.tcp_nominal), session.truth, rng)
    rng = np.random.default_rng(12345)
    calibrated = simulate.held_out_error(robot, simulate.dh_tips(result.chain, result.params, result.tcp), session.truth, rng)
    print("held-out tool-tip error against the truth (500 random configurations, base aligned):")
    print(f"  nominal    RMS {nominal['rms'] * 1e3:8.4f} mm   max {nominal['max'] * 1e3:8.4f} mm")
    print(f"  calibrated RMS {calibrated['rms'] * 1e3:8.4f} mm   max {calibrated['max'] * 1e3:8.4f} mm")
    out = folder / "calibrated.urdf"
    write_calibrated_urdf(robot, result.chain, result.params, result.tcp, out, force=True)
    write_text_atomically(folder / "report.json", json.dumps(report, indent=2) + "\n")
    print(f"files in {folder}: data.csv, true.urdf, truth.json, calibrated.urdf, report.json")
    return 0


def cmd_demo_real(args) -> int:
    """``demo --real``: the shipped real Panda recording, calibrated on two placements and
    judged on the seven others (consistency / distortion, mm)."""
    import time

    from . import dh, realdata
    from .calibrate import calibrate
    from .robot import load_robot

    robot = load_robot("panda", args.base_frame, args.tool_frame, robot_options(args))
    chain = dh.chain_from_robot(robot)
    train_names = list(realdata.DEFAULT_TRAIN)
    test_names = [p for p in realdata.placements() if p not in train_names]
    train = realdata.read_placements(train_names)
    print(f"real Franka Panda recording ({realdata.DATA_DIR.name}, MUKCa, MIT): sockets {realdata.SOCKET_SPACING} m apart; "
          f"train on {' + '.join(train_names)} ({train.n_samples} samples), hold out {len(test_names)} placements")
    t0 = time.perf_counter()
    result = calibrate(robot, train, progress=_progress)
    wall = time.perf_counter() - t0
    models = {
        "nominal": realdata.dh_tips(robot, chain, chain.params, result.tcp_nominal),
        "calibrated": realdata.dh_tips(robot, chain, result.params, result.tcp),
    }
    rows = realdata.held_out(models, test_names)
    print(f"calibrated in {wall:.2f} s ({len(result.outliers)} rows rejected); held-out consistency / distortion in mm "
          "(nominal = URDF + pivot TCP fitted on the training placements):")
    print(f"{'placement':<14} {'nominal cons':>12} {'calib cons':>11} {'nominal dist':>12} {'calib dist':>11}")
    table = np.array([[r.consistency["nominal"], r.consistency["calibrated"], r.distortion["nominal"], r.distortion["calibrated"]]
                      for r in rows]) * 1e3
    for r, v in zip(rows, table):
        print(f"{r.placement:<14} {v[0]:12.3f} {v[1]:11.3f} {v[2]:12.3f} {v[3]:11.3f}")
    m = table.mean(axis=0)
    print(f"{'mean':<14} {m[0]:12.3f} {m[1]:11.3f} {m[2]:12.3f} {m[3]:11.3f}")
    return 0
