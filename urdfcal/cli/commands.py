"""Sub-commands ``calibrate``, ``simulate`` and ``demo``: argument parsing, files and printing.

The library calls they wrap return plain results; everything written or printed happens here.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import CalibrationError, DataError, UrdfcalError
from .arguments import (
    add_distance_tolerance_arg,
    add_robot_args,
    add_tolerance_args,
    load_session,
    nonnegative_float,
    nonnegative_int,
    output_file,
    positive_float,
    positive_int,
    prior_from_args,
    robot_options,
)

PLOTS_HELP = ("folder for the plots (scatter, clouds, convergence; created if missing): SVG drawn directly, or PNG "
              "with --plots-format png")
PLOTS_FORMAT_HELP = ("svg (default: scatter.svg, clouds.svg, convergence.svg, no extra library) or png (scatter.png, "
                     "clouds.png, convergence.png through matplotlib, about a second more)")


def _register_dh(sub) -> None:
    p = sub.add_parser("dh", help="print the DH/Hayati table of a robot's chain")
    add_robot_args(p, html=False)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--convention", choices=("standard", "craig"), default="standard",
                   help="standard DH (default) or Craig's modified DH (row k holds a(k-1), alpha(k-1))")
    p.set_defaults(func=cmd_dh)


def _register_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="calibrate a robot from a pivot CSV and write the corrected URDF")
    add_robot_args(p)
    _add_calibration_args(p)
    p.add_argument("--out", required=True, type=output_file, help="corrected URDF to write")
    p.add_argument("--report", type=output_file, help="JSON report to write")
    p.add_argument("--tcp-frame", "--tcp-name", dest="tcp_frame", default="tcp",
                   help="name of the TCP link added to the URDF (default tcp; --tcp-name is the old spelling)")
    p.add_argument("--force", action="store_true", help="replace existing output files (regular files that are not inputs)")
    _add_view_args(p)
    p.add_argument("--plots", type=Path, help=PLOTS_HELP)
    p.add_argument("--plots-format", choices=PLOT_FORMATS, default=None, help=PLOTS_FORMAT_HELP)
    p.add_argument("--report-html", type=output_file, help="one self-contained HTML report: numbers, plots and the 3-D view")
    p.add_argument("--verbose", action="store_true",
                   help="print each accepted LM step on stderr (stage, kinematics passes, cost); without it a "
                        "terminal shows one progress line")
    p.set_defaults(func=cmd_calibrate)


def _register_view(sub) -> None:
    p = sub.add_parser("view", help="before/after scene in the browser (offline HTML or live on 127.0.0.1)")
    add_robot_args(p)
    _add_calibrated_args(p)
    _add_view_args(p)
    p.add_argument("--serve", action="store_true", help="serve the live viewer on 127.0.0.1 until Ctrl-C")
    p.add_argument("--force", action="store_true", help="replace an existing --html file")
    p.set_defaults(func=cmd_view, distance=[], distances=None)


def _register_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a pivot session on a perturbed robot (data.csv, true.urdf, truth.json)")
    add_robot_args(p, html=False)
    p.add_argument("--out", required=True, type=Path, help="output folder")
    _add_simulation_args(p)
    p.add_argument("--plan", type=Path, help="instead of random points: what an operator would record for this plan "
                                             "(pivot CSV from urdfcal plan; --points/--orientations/--max-tilt-deg unused)")
    p.add_argument("--force", action="store_true", help="replace existing files in the output folder")
    p.set_defaults(func=cmd_simulate)


def _register_import_sockets(sub) -> None:
    p = sub.add_parser("import-sockets", help="turn folders of hole_<k>.csv socket recordings into a pivot CSV")
    p.add_argument("folders", nargs="+", type=Path, help="one folder per placement of the socket plate")
    p.add_argument("--joints", required=True, help="comma-separated URDF joint names, in the files' column order")
    p.add_argument("--distance", type=float, help="known spacing of sockets 0 and 1 [m] (e.g. 0.05)")
    p.add_argument("--out", required=True, type=output_file, help="pivot CSV to write")
    p.add_argument("--distances-out", type=output_file, help="also write the known distances as CSV (for --distances)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.set_defaults(func=cmd_import_sockets)


def _register_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="consistency and distortion of nominal vs calibrated model on pivot data")
    add_robot_args(p, html=False)
    _add_calibrated_args(p)
    _add_distance_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_evaluate)


def _register_demo(sub) -> None:
    p = sub.add_parser("demo", help="simulate a UR5 session, calibrate it and compare with the truth")
    p.add_argument("--robot", default="ur5", help="robot to simulate (default ur5)")
    p.add_argument("--base-frame", help="frame the chain starts at (default: the profile's or the URDF root)")
    p.add_argument("--tool-frame", help="frame the tool is fixed to (default: the profile's)")
    p.add_argument("--package-dir", action="append", default=[], metavar="NAME=DIR", help="folder of ROS package NAME (repeatable)")
    p.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE", help="argument of a .xacro robot (repeatable)")
    p.add_argument("--real", action="store_true",
                   help="instead: calibrate the shipped real Franka Panda recording (MUKCa) and print the held-out table")
    p.add_argument("--record", action="store_true",
                   help="instead: plan a 3 x 8 session, record it live from a simulated arm and operator, calibrate it")
    p.add_argument("--out", type=Path, help="folder for the demo's files (default: a new temporary folder)")
    p.add_argument("--force", action="store_true", help="replace existing files in the --out folder")
    _add_simulation_args(p)
    p.set_defaults(func=cmd_demo)


REGISTER = {
    "dh": _register_dh,
    "calibrate": _register_calibrate,
    "view": _register_view,
    "simulate": _register_simulate,
    "import-sockets": _register_import_sockets,
    "evaluate": _register_evaluate,
    "demo": _register_demo,
}
"""Sub-command name -> the function that adds it (``main.build_parser`` adds only the one that runs:
all seven parsers cost 3.2 ms, the calibrate one 0.7 ms)."""


def register(sub) -> None:
    """Add the sub-commands to an argparse sub-parser collection."""
    for add in REGISTER.values():
        add(sub)


def _add_calibration_args(p) -> None:
    p.add_argument("--data", required=True, type=Path, help="pivot CSV: point,<joint names>")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    _add_distance_args(p)
    add_tolerance_args(p, retired=True)
    p.add_argument("--no-prior", action="store_true", help="plain least squares (no manufacturing-tolerance prior)")
    p.add_argument("--compliance", action="store_true",
                   help="also consider joint compliance under gravity (used only if the evidence favours it)")
    p.add_argument("--fixed-prior", action="store_true",
                   help="hold the tolerances as stated (default: the data may widen them, per family)")
    p.add_argument("--write-not-better", action="store_true",
                   help="also write a NOT-BETTER result, one that might not improve on nominal (default: exit 2, "
                        "nothing written; GOOD and WEAK results are written)")
    p.add_argument("--accept-weak", action="store_true", dest="accept_weak", help=argparse.SUPPRESS)
    p.add_argument("--require-good", action="store_true",
                   help="exit 2 and write nothing unless the verdict is GOOD (for pipelines)")


def _add_calibrated_args(p) -> None:
    p.add_argument("--data", required=True, type=Path, help="pivot CSV")
    p.add_argument("--degrees", action="store_true", help="the CSV's revolute angles are in degrees")
    p.add_argument("--calibrated", required=True, type=Path, help="URDF written by urdfcal calibrate")
    p.add_argument("--tcp-frame", "--tcp-name", dest="tcp_frame", default="tcp",
                   help="TCP link of the calibrated URDF (default tcp; --tcp-name is an alias)")


def _load_calibrated(args, robot):
    """The calibrated URDF as a Robot whose tool frame is its TCP link, chain checked."""
    from ..model.robot import load_robot

    calibrated = load_robot(str(args.calibrated), robot.base_frame, args.tcp_frame, robot_options(args))
    if calibrated.joint_names != robot.joint_names:
        raise UrdfcalError(f"{args.calibrated}: its chain ({', '.join(calibrated.joint_names)}) differs from {robot.name}'s")
    return calibrated


def _add_view_args(p) -> None:
    p.add_argument("--html", type=output_file, help="write a self-contained before/after page (meshcat, offline)")
    p.add_argument("--sample", type=nonnegative_int, default=0, help="sample whose configuration the robots show (default 0)")


def _add_distance_args(p) -> None:
    p.add_argument(
        "--distance", nargs=3, action="append", default=[], metavar=("A", "B", "METRES"),
        help="known distance between fixed points A and B (repeatable)",
    )
    p.add_argument("--distances", type=Path, help="CSV of known distances a,b,metres (from import-sockets)")
    add_distance_tolerance_arg(p)


def _add_simulation_args(p) -> None:
    p.add_argument("--points", type=positive_int, default=4, help="fixed points (default 4)")
    p.add_argument("--orientations", type=positive_int, default=12, help="orientations per point (default 12)")
    p.add_argument("--touch-mm", type=nonnegative_float, default=0.1, help="touch noise per axis (default 0.1 mm)")
    p.add_argument("--encoder-urad", type=nonnegative_float, default=20.0, help="encoder noise (default 20 urad)")
    p.add_argument("--errors", type=nonnegative_float, default=1.0, help="geometric error scale (1: 1 mm, 0.1 deg, 0.3 deg offsets)")
    p.add_argument("--max-tilt-deg", type=positive_float, default=40.0, help="largest tool tilt (default 40 deg)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")


def _prior(args):
    return prior_from_args(args, enabled=not args.no_prior, adaptive=not args.fixed_prior)


def _inputs(robot, *paths) -> list:
    """Every file a command reads: the robot's source files and the given paths (None skipped)."""
    return [*robot.source_files, *(p for p in paths if p is not None)]


PLOT_FORMATS = ("svg", "png")
"""``--plots-format`` choices; the first is the default."""


def _plots_format(args) -> str:
    """The format of ``--plots`` (svg unless ``--plots-format png``); the format without the folder
    is refused (it would do nothing)."""
    if args.plots_format is not None and args.plots is None:
        raise UrdfcalError(f"--plots-format {args.plots_format}: give --plots DIR too (the folder the plots go to)")
    return args.plots_format or PLOT_FORMATS[0]


def _declare_plots(plan, folder: Path | None, fmt: str) -> list[Path]:
    """Declare the files of ``--plots FOLDER`` in format ``fmt`` (svg or png; the folder is
    created if missing)."""
    if folder is None:
        return []
    if fmt == "png":
        from ..outputs.plots import PLOT_FILES as names
    else:
        from ..outputs.svg_plots import SVG_FILES as names

    plan.folder(folder, "--plots")
    return [plan.file(folder / name, "--plots") for name in names]


def _check_sample(sample: int, ds) -> None:
    if not 0 <= sample < ds.n_samples:
        raise DataError(f"--sample {sample}: the data has {ds.n_samples} samples (give 0 to {ds.n_samples - 1})")


def _static_page(robot, model, scene, data_name: str) -> str:
    """The offline page, any failure to build it (meshes, viewer) as one UrdfcalError line."""
    from ..outputs import viz

    try:
        return viz.static_page(robot, model, scene, viz.page_title(robot, data_name))
    except (RuntimeError, ValueError, OSError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UrdfcalError(f"--html: cannot build the page for {robot.urdf_path} ({first})") from None


def version_text() -> str:
    """``urdfcal --version``: the package's version and those of the libraries its numbers rest on
    (read from the installed metadata, nothing imported). Hook (cli/main.py, build_parser):
    ``parser.add_argument("--version", action="version", version=commands.version_text())``."""
    import platform
    from importlib import metadata

    from .. import __version__

    def installed(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    libs = ", ".join(f"{name} {installed(dist)}" for name, dist in (("pinocchio", "pin"), ("numpy", "numpy")))
    return f"urdfcal {__version__} (Python {platform.python_version()}; {libs})"


def _provenance(data_name: str, report: dict) -> str:
    """One line for the corrected URDF: who wrote it, when, from what, and how good it is."""
    from .. import __version__

    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())  # UTC (datetime costs 1-2 ms to import)
    return (f"urdfcal {__version__}, {now}; data {data_name}: {report['samples']} samples on {report['points']} points; "
            f"RMS scatter {report['rms_scatter_before_mm']:.4f} -> {report['rms_scatter_after_mm']:.4f} mm; "
            f"predicted tip error {report['predicted_tip_rms_mm']:.4f} mm RMS")


class _FitProgress:
    """calibrate's progress: with ``verbose`` a stderr line per accepted LM step (stage, the
    kinematics passes so far, the cost); otherwise a bar on a terminal (cli.progress)."""

    def __init__(self, verbose: bool = False):
        from .progress import StageBar

        self.verbose, self.bar = verbose, StageBar("calibrate")
        if verbose:
            print("[stage] kinematics passes so far (all stages), cost = 1/2 sum of squared residuals after each "
                  "accepted LM step", file=sys.stderr)

    def __call__(self, stage: str, passes: int, cost: float) -> None:
        if self.verbose:
            print(f"[{stage}] pass {passes:3d}  cost {cost:.6e}", file=sys.stderr)
        else:
            self.bar.update(f"{stage} stage", detail=f"{passes} kinematics passes, cost {cost:.3g}")


def cmd_calibrate(args) -> int:
    from ..files import OutputPlan
    from ..fit.report import build_report, summary_lines
    from ..fit.report import dumps as report_dumps
    from ..model.robot import load_robot
    from ..model.urdf_writer import calibrated_model, check_tcp_name, render_model_urdf

    prior = _prior(args)  # flags first: a bad tolerance is reported before any file is read
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    check_tcp_name(args.tcp_frame, robot)
    with OutputPlan(_inputs(robot, args.data, args.distances), force=args.force) as plan:
        plan.file(args.out, "--out")
        for path, what in ((args.report, "--report"), (args.html, "--html"), (args.report_html, "--report-html")):
            if path is not None:
                plan.file(path, what)
        plot_format = _plots_format(args)
        plot_paths = _declare_plots(plan, args.plots, plot_format)
        ds = load_session(args, robot)
        if args.html or args.plots or args.report_html:
            _check_sample(args.sample, ds)
        _write_not_better(args)
        if args.write_not_better and args.require_good:
            raise UrdfcalError("--write-not-better and --require-good contradict each other: give one of them")
        progress = _FitProgress(getattr(args, "verbose", False))
        result = _judged(robot, ds, prior, args, progress)
        report = build_report(robot, ds, result)
        _check_verdict(args, result.quality)
        model, T_jointn_tool = calibrated_model(robot, result.model.chain, result.model.params)
        plan.stage(args.out, render_model_urdf(robot, model, T_jointn_tool, result.model.tcp, args.out, args.tcp_frame,
                                               provenance=_provenance(args.data.name, report)))
        if args.report:
            plan.stage(args.report, report_dumps(report))
        sidecars = _stage_compliance(plan, robot, result, args.out)
        if args.html or args.report_html:
            from ..outputs import viz

            progress.bar.update("the 3-D page")
            sample = min(args.sample, result.dataset.n_samples - 1)  # outlier rows may have gone
            scene, model = viz.scene_data(robot, result.dataset, result=result, sample=sample)
            page = _static_page(robot, model, scene, args.data.name)
            if args.html:
                plan.stage(args.html, page)
        svgs: dict[str, bytes] = {}
        if (args.plots and plot_format == "svg") or args.report_html:
            from ..outputs.svg_plots import render_svg_plots

            progress.bar.update("the plots")
            svgs = render_svg_plots(*_plot_arguments(result))  # drawn directly: no matplotlib
        if args.plots:
            figures = _plot_pngs(result) if plot_format == "png" else svgs
            for path in plot_paths:
                plan.stage(path, figures[path.name])
        if args.report_html:
            from ..outputs.report_page import render_report_page
            from ..outputs.viz import page_title

            plan.stage(args.report_html, render_report_page(report, svgs, page, page_title(robot, args.data.name)))
        plan.publish()
    progress.bar.close()
    for line in summary_lines(report, str(args.report) if args.report else None):
        print(line)
    print(f"wrote {args.out}" + (f" and {args.report}" if args.report else ""))
    if sidecars:
        print(f"wrote {sidecars[0]} and {sidecars[1]} (the joint compliance {args.out} cannot carry, and a Pinocchio "
              "helper that applies it to joint angles)")
    if robot.urdf_path.suffix.lower() == ".xacro":
        print(f"note: {robot.urdf_path.name} is xacro; {args.out} is the expanded, corrected plain URDF")
    if args.html:
        from ..outputs import viz

        print(f"wrote {args.html} (open it in a browser; it needs no network)")
        for note in viz.mesh_notes(robot):
            print(note, file=sys.stderr)
    if plot_paths:
        print(f"wrote {', '.join(str(p) for p in plot_paths)}")
    if args.report_html:
        from ..outputs import viz

        print(f"wrote {args.report_html} (one self-contained report page)")
        if not args.html:
            for note in viz.mesh_notes(robot):
                print(note, file=sys.stderr)
    return 0


def _stage_compliance(plan, robot, result, out) -> tuple:
    """With joint compliance kept, its table and helper beside the URDF ``out`` (declared now: the
    fit decided; an existing file without --force, or an input, refuses the whole run)."""
    choice = result.quality.compliance
    if choice is None or not choice.used:
        return ()
    from ..outputs.compliance import compliance_helper, compliance_names, compliance_table

    table, helper = compliance_names(out)
    for path in (table, helper):
        plan.file(path, "--compliance (beside --out)")
    plan.stage(table, compliance_table(robot, result, out.name))
    plan.stage(helper, compliance_helper(table.name, helper.name))
    return table, helper


def _judged(robot, ds, prior, args, progress=None):
    """The calibration and its verdict, as every command judges (:mod:`urdfcal.fit.judge`); a
    session calibrate refuses is the verdict ``REFUSED`` (exit 2, nothing written)."""
    from ..fit.judge import judge_session

    judged = judge_session(robot, ds, prior, compliance=args.compliance, progress=progress)
    if judged.result is None:
        raise CalibrationError(f"{args.data}: verdict: {judged.line()}")
    return judged.result


def _check_verdict(args, quality) -> None:
    """Refuse to write what the verdict does not allow: NOT-BETTER without --write-not-better,
    anything short of GOOD with --require-good (exit 2, nothing written)."""
    if args.require_good and not quality.good:
        raise UrdfcalError(f"{args.data}: verdict: {quality.verdict()} (nothing written: --require-good)")
    if not quality.improves and not args.write_not_better:
        raise UrdfcalError(f"{args.data}: verdict: {quality.verdict()} (nothing written; --write-not-better writes it "
                           "anyway)")


def _write_not_better(args) -> None:
    """The retired spelling ``--accept-weak`` still works, with one line saying its new name."""
    if getattr(args, "accept_weak", False):
        print("urdfcal: warning: --accept-weak is renamed --write-not-better (it writes a NOT-BETTER result; WEAK "
              "results are written anyway)", file=sys.stderr)
        args.write_not_better = True


def _plot_arguments(result) -> tuple:
    """What the plots draw of a calibration result (the one place the plots read result fields)."""
    angles = result.dataset.angles
    return (result.dataset.labels, result.scatter.rms_before, result.scatter.rms_after, result.model.nominal_tips(angles),
            result.model.tips(angles), result.dataset.group, result.solve.history)


def _plot_pngs(result) -> dict[str, bytes]:
    """The PNG plots of a calibration result (``--plots-format png``: matplotlib, Agg)."""
    from ..outputs.plots import render_plots

    return render_plots(*_plot_arguments(result))


def cmd_view(args) -> int:
    from ..files import OutputPlan
    from ..model.robot import load_robot
    from ..outputs import viz

    if not args.html and not args.serve:
        raise UrdfcalError("view: give --html FILE, --serve, or both")
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    with OutputPlan(_inputs(robot, args.data, args.calibrated), force=args.force) as plan:
        if args.html:
            plan.file(args.html, "--html")
        calibrated = _load_calibrated(args, robot)
        ds = load_session(args, robot)
        _check_sample(args.sample, ds)
        scene, model = viz.scene_data(robot, ds, calibrated=calibrated, sample=args.sample)
        if args.html:
            plan.stage(args.html, _static_page(robot, model, scene, args.data.name))
            plan.publish()
            print(f"wrote {args.html} (open it in a browser; it needs no network)")
    for note in viz.mesh_notes(robot):
        print(note, file=sys.stderr)
    if args.serve:
        def ready(url):
            print(f"meshcat viewer at {url} (listening on 127.0.0.1 only; Ctrl-C to stop)", flush=True)

        viz.serve(robot, model, scene, ready, viz.page_title(robot, args.data.name))
        print("viewer stopped")
    return 0


def cmd_import_sockets(args) -> int:
    from ..files import OutputPlan
    from ..session.data import write_csv
    from ..session.sockets import distances_csv, read_socket_folders

    joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    if not joints:
        raise DataError(f"--joints: no joint names in '{args.joints}'")
    if len(set(joints)) != len(joints):
        raise DataError(f"--joints: duplicate joint name in '{args.joints}'")
    if args.distance is not None and not (np.isfinite(args.distance) and args.distance > 0):
        raise DataError(f"--distance: {args.distance} is not a positive finite length in metres")
    # every file in the recording folders is protected (and a folder named like a recording refused)
    recordings = [p for f in args.folders if f.is_dir() for p in f.iterdir() if p.suffix == ".csv" or not p.is_dir()]
    with OutputPlan(recordings, force=args.force) as plan:
        plan.file(args.out, "--out")
        if args.distances_out:
            plan.file(args.distances_out, "--distances-out")
        ds = read_socket_folders(args.folders, len(joints), args.distance)
        plan.stage_with(args.out, lambda tmp: write_csv(tmp, ds, joints))
        if args.distances_out:
            plan.stage(args.distances_out, distances_csv(ds.distances))
        plan.publish()
    print(f"wrote {args.out}: {ds.n_samples} samples on {ds.n_points} points from {len(args.folders)} placement(s)")
    if ds.distances:
        print("known distances to pass to calibrate / evaluate:")
        print(" ".join(f"--distance {d.a} {d.b} {d.metres!r}" for d in ds.distances))
        if args.distances_out:
            print(f"(or --distances {args.distances_out})")
    return 0


def cmd_evaluate(args) -> int:
    from ..fit.evaluate import consistency, model_tips
    from ..model.robot import load_robot

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    calibrated = _load_calibrated(args, robot)
    ds = load_session(args, robot)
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
        import json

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
    from ..files import OutputPlan
    from ..model.robot import load_robot
    from ..model.urdf_writer import check_tcp_name

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    check_tcp_name("tcp", robot)  # true.urdf gets a tcp link
    with OutputPlan(_inputs(robot, args.plan), force=args.force) as plan:
        files = _declare_session(plan, args.out)
        session, truth_doc = _simulate(robot, args) if args.plan is None else _record_commands().simulate_plan(robot, args)
        _stage_session(plan, robot, session, truth_doc, args.out)
        plan.publish()
    d = truth_doc["distances"][0] if truth_doc["distances"] else None
    print(f"wrote {', '.join(str(f) for f in files)}: {session.dataset.n_samples} samples on {session.dataset.n_points} points")
    if d:
        print(f"known distance to pass: --distance {d['a']} {d['b']} {d['metres']!r}")
    return 0


def _record_commands():
    from . import record_commands  # simulate --plan and demo --record live there

    return record_commands


def _simulate(robot, args):
    from ..design import simulate

    rng = np.random.default_rng(args.seed)
    session = simulate.simulate_session(
        robot, rng, points=args.points, orientations=args.orientations,
        touch_sigma=args.touch_mm * 1e-3, encoder_sigma=args.encoder_urad * 1e-6,
        error_scale=args.errors, max_tilt=np.deg2rad(args.max_tilt_deg),
    )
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


SESSION_FILES = ("data.csv", "true.urdf", "truth.json")


def _declare_session(plan, folder: Path) -> list[Path]:
    plan.folder(folder, "--out")
    return [plan.file(folder / name, "--out") for name in SESSION_FILES]


def _stage_session(plan, robot, session, truth_doc, folder: Path) -> None:
    from .. import __version__
    from ..model.urdf_writer import render_model_urdf
    from ..session.data import write_csv

    plan.stage_with(folder / "data.csv", lambda tmp: write_csv(tmp, session.dataset, robot.joint_names))
    tool = session.truth.model.frames[robot.tool_frame_id].placement.homogeneous
    note = f"urdfcal {__version__} simulate: the simulated true robot (seed {truth_doc['seed']})"
    plan.stage(folder / "true.urdf", render_model_urdf(robot, session.truth.model, tool, session.truth.tcp,
                                                       folder / "true.urdf", provenance=note))
    import json

    plan.stage(folder / "truth.json", json.dumps(truth_doc, indent=2) + "\n")


def cmd_demo(args) -> int:
    from ..design import simulate
    from ..files import OutputPlan
    from ..fit.calibration import calibrate
    from ..fit.report import build_report, summary_lines
    from ..fit.report import dumps as report_dumps
    from ..model.robot import load_robot
    from ..model.urdf_writer import calibrated_model, check_tcp_name, render_model_urdf
    from ..session.data import Distance

    if args.real:
        return cmd_demo_real(args)
    if args.record:
        return _record_commands().demo_record(args)
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    check_tcp_name("tcp", robot)
    folder = args.out or Path(tempfile.mkdtemp(prefix="urdfcal-demo-"))
    try:
        with OutputPlan(_inputs(robot), force=args.force) as plan:
            _declare_session(plan, folder)
            out, report_path = plan.file(folder / "calibrated.urdf"), plan.file(folder / "report.json")
            session, truth_doc = _simulate(robot, args)
            _stage_session(plan, robot, session, truth_doc, folder)
            # the two distances plan --known-distance asks for (p0-p1, p1-p2): they check each other
            pairs = {(d["a"], d["b"]): d for d in truth_doc["distances"]}
            chosen = [pairs[p] for p in (("p0", "p1"), ("p1", "p2")) if p in pairs] or truth_doc["distances"][:1]
            ds = session.dataset.with_distances([Distance(d["a"], d["b"], d["metres"]) for d in chosen])
            print(f"simulated {robot.name}: {ds.n_samples} samples on {ds.n_points} points, "
                  f"touch noise {args.touch_mm} mm, encoder noise {args.encoder_urad} urad; known distance(s) "
                  + ", ".join(f"{d['a']}-{d['b']}" for d in chosen))
            result = calibrate(robot, ds, progress=None)
            report = build_report(robot, ds, result)
            for line in summary_lines(report, str(report_path)):
                print(line)
            rng = np.random.default_rng(12345)
            nominal = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.chain.params, result.model.tcp_nominal), session.truth, rng)
            rng = np.random.default_rng(12345)
            calibrated = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp), session.truth, rng)
            print("held-out tool-tip error against the truth (500 random configurations, base aligned):")
            print(f"  nominal    RMS {nominal['rms'] * 1e3:8.4f} mm   max {nominal['max'] * 1e3:8.4f} mm")
            print(f"  calibrated RMS {calibrated['rms'] * 1e3:8.4f} mm   max {calibrated['max'] * 1e3:8.4f} mm")
            model, T_jointn_tool = calibrated_model(robot, result.model.chain, result.model.params)
            plan.stage(out, render_model_urdf(robot, model, T_jointn_tool, result.model.tcp, out,
                                              provenance=_provenance("data.csv (simulated)", report)))
            plan.stage(report_path, report_dumps(report))
            plan.publish()
    finally:
        if args.out is None and not any(folder.iterdir()):
            folder.rmdir()  # the temporary folder we made, left empty by a failure
    print(f"files in {folder}: data.csv, true.urdf, truth.json, calibrated.urdf, report.json")
    return 0


def cmd_demo_real(args) -> int:
    """``demo --real``: the shipped real Panda recording, calibrated on two placements and
    judged on the seven others (consistency / distortion, mm)."""
    import time

    from ..fit import realdata
    from ..fit.calibration import calibrate
    from ..model.robot import load_robot

    robot = load_robot("panda", args.base_frame, args.tool_frame, robot_options(args))
    train_names = list(realdata.DEFAULT_TRAIN)
    test_names = [p for p in realdata.placements() if p not in train_names]
    train = realdata.read_placements(train_names)
    print(f"real Franka Panda recording ({realdata.DATA_DIR.name}, MUKCa, MIT): sockets {realdata.SOCKET_SPACING} m apart; "
          f"train on {' + '.join(train_names)} ({train.n_samples} samples), hold out {len(test_names)} placements")
    joints = ",".join(robot.joint_names)
    d = realdata.DATA_DIR
    print(f"the recording: {d} (a folder per placement, hole_0.csv / hole_1.csv in it); to calibrate it yourself:")
    print(f"  urdfcal import-sockets {d / train_names[0]} {d / train_names[1]} --joints {joints} "
          f"--distance {realdata.SOCKET_SPACING} --out panda_sockets.csv --distances-out panda_distances.csv")
    print("  urdfcal calibrate panda --data panda_sockets.csv --distances panda_distances.csv --out panda_cal.urdf")
    t0 = time.perf_counter()
    result = calibrate(robot, train, progress=None)
    wall = time.perf_counter() - t0
    models = {
        "nominal": result.model.nominal_tips,
        "calibrated": result.model.tips,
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


def cmd_dh(args) -> int:
    from ..model import dh
    from ..model.robot import load_robot

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    chain = dh.chain_from_robot(robot)
    if args.convention == "craig":
        from .export_commands import cmd_dh_convention

        return cmd_dh_convention(args, robot, chain)
    rows = dh.table(chain)
    if args.json:
        import json

        print(json.dumps({"joints": rows, "base": chain.T_base_dh0.tolist(), "tool": chain.T_dhn_tool.tolist()}, indent=2))
        return 0
    from .arguments import dh_cell, transform_text
    from .export_commands import DH_WIDTH as w

    print(f"# {robot.name}: {robot.base_frame} -> {robot.tool_frame}  (standard DH; m, rad; beta on Hayati links)")
    print("# T(q) = base * prod_k Rz(theta_k + q_k) Tz(d_k) Tx(a_k) Rx(alpha_k) Ry(beta_k) * tool"
          "  (prismatic: q_k adds to d_k); rpy as in URDF")
    print(f"{'joint':<24} {'type':<9} {'theta':>{w}} {'d':>{w}} {'a':>{w}} {'alpha':>{w}} {'beta':>{w}}")
    for r in rows:
        print(
            f"{r['name']:<24} {r['type']:<9} {dh_cell(r['theta']):>{w}} {dh_cell(r['d']):>{w}} "
            f"{dh_cell(r['a']):>{w}} {dh_cell(r['alpha']):>{w}} {dh_cell(r['beta']):>{w}}"
        )
    print(f"# base ({robot.base_frame} -> frame 0): {transform_text(chain.T_base_dh0)}")
    print(f"# tool (frame {chain.n} -> {robot.tool_frame}): {transform_text(chain.T_dhn_tool)}")
    return 0
