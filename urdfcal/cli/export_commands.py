"""Sub-command ``export`` (UR kinematics YAML, joint origins) and ``dh --convention craig``:
argument parsing, files and printing. The conversions are in :mod:`urdfcal.outputs.exports`."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np

from ..errors import RobotError, UrdfcalError
from .arguments import add_robot_args, dh_cell, output_file, robot_options, transform_text

FORMATS = ("ur-kinematics", "origins", "franka-kinematics", "ros-package")
ORIGIN_SUFFIXES = {".yaml": "yaml", ".yml": "yaml", ".json": "json", ".xml": "xml", ".xacro": "xml"}
CHECK_CONFIGURATIONS = 200
"""Configurations on which the written UR file is checked against the robot it describes."""
CHECK_TOLERANCE = 1e-6
"""[m, rad] largest tool0 position / axis difference allowed between the macro and the URDF."""
FRANKA_CHECK_TOLERANCE = 1e-9
"""[m, rad] largest link8 position / rotation difference allowed between franka_description's
chain from the written kinematics.yaml and the URDF."""


def register(sub) -> None:
    """Add ``export`` to an argparse sub-parser collection."""
    p = sub.add_parser("export", help="write the (calibrated) chain for UR's driver (kinematics YAML) or xacro users (origins)")
    add_robot_args(p, html=False)
    p.add_argument("--calibrated", type=Path, help="URDF written by urdfcal calibrate (default: export the nominal ROBOT)")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="ur-kinematics: ur_description's kinematics YAML; origins: the chain joints' <origin> "
                        "(.yaml/.yml, .json, or .xml/.xacro snippets, by --out's suffix); franka-kinematics: "
                        "franka_description's robots/<arm>/kinematics.yaml; ros-package: a description package "
                        "folder (package.xml, CMakeLists.txt, urdf/, config/, README.md)")
    p.add_argument("--mesh-package", metavar="NAME",
                   help="ros-package: point the URDF's meshes at the installed vendor package NAME "
                        "(franka_description, ur_description; found by --package-dir NAME=DIR or the ROS "
                        "environment), matching each mesh by its folder and file name; default: copy the meshes")
    p.add_argument("--out", required=True, help="file to write (ros-package: the package folder; its name is the package's)")
    p.add_argument("--maintainer", help="ros-package: maintainer name in package.xml (default 'urdfcal user')")
    p.add_argument("--maintainer-email", help="ros-package: maintainer e-mail in package.xml (default user@example.com)")
    p.add_argument("--tcp-frame", "--tcp-name", dest="tcp_frame", default=None,
                   help="TCP link of the calibrated URDF, exported with origins (default tcp when it has one; "
                        "--tcp-name is an alias)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (a regular file that is not an input)")
    p.set_defaults(func=cmd_export)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _load_calibrated(args, robot):
    """The --calibrated URDF with the nominal robot's base and tool frames: the same chain, each
    joint within a plausible calibration's change (``exports.calibration_mismatch``)."""
    import dataclasses

    from ..model.robot import load_robot
    from ..outputs.exports import calibration_mismatch

    # --kinematics describes ROBOT (a UR DH profile), not the calibrated URDF
    options = dataclasses.replace(robot_options(args), ur_kinematics=None)
    calibrated = load_robot(str(args.calibrated), robot.base_frame, robot.tool_frame, options)
    mismatch = calibration_mismatch(robot, calibrated)
    if mismatch is not None:
        raise UrdfcalError(f"{args.calibrated}: {mismatch}; give the URDF that urdfcal calibrate wrote for this "
                           "robot, or name the robot it was calibrated from")
    return calibrated


def _urdfcal_comment(robot) -> str | None:
    """The provenance comment urdfcal calibrate left in a URDF (its text), if any."""
    for node in robot.urdf_tree().getroot().iter():
        if callable(node.tag) and node.text and node.text.strip().startswith("urdfcal:"):
            return " ".join(node.text.split())
    return None


def cmd_export(args) -> int:
    from ..files import OutputPlan
    from ..model.robot import load_robot

    if args.format == "ros-package":
        args.out = Path(args.out)
    else:
        import argparse

        try:
            args.out = output_file(args.out)
        except argparse.ArgumentTypeError as exc:
            raise UrdfcalError(f"--out: {exc}") from None
    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    if args.format == "origins" and args.calibrated is None:
        raise UrdfcalError("export --format origins: give --calibrated CAL.urdf (the origins it corrected)")
    if args.format == "origins" and args.out.suffix.lower() not in ORIGIN_SUFFIXES:
        raise UrdfcalError(f"--out {args.out}: give a .yaml, .yml, .json, .xml or .xacro file for --format origins")
    inputs = list(robot.source_files) + ([args.calibrated] if args.calibrated else [])
    with OutputPlan(inputs, force=args.force) as plan:
        if args.format != "ros-package":
            plan.file(args.out, "--out")
        calibrated = _load_calibrated(args, robot) if args.calibrated else None
        if args.format == "ros-package":
            from .ros_package import stage_package

            lines = stage_package(args, robot, calibrated, plan)
            plan.publish()
            for line in lines + _compliance_lines(args):
                print(line)
            return 0
        if args.format == "ur-kinematics":
            text, lines = _ur_kinematics(args, robot, calibrated)
        elif args.format == "franka-kinematics":
            text, lines = _franka_kinematics(args, robot, calibrated)
        else:
            text, lines = _origins(args, robot, calibrated)
        plan.stage(args.out, text)
        plan.publish()
    for line in lines + _compliance_lines(args):
        print(line)
    return 0


def _compliance_lines(args) -> list[str]:
    """A note when CAL.urdf has a joint compliance table beside it (calibrate --compliance): the
    export, like the URDF, is the geometry alone."""
    if args.calibrated is None:
        return []
    from ..outputs.compliance import compliance_names

    table, helper = compliance_names(args.calibrated)
    if not table.is_file():
        return []
    return [f"note: {table} beside {args.calibrated} holds the joint compliance this calibration kept; the export, "
            f"like the URDF, is the geometry alone: apply the compliance to joint angles with {helper.name}"]


def _ur_kinematics(args, robot, calibrated) -> tuple[str, list[str]]:
    from .. import __version__
    from ..outputs import exports

    kin = exports.ur_kinematics(robot, calibrated)
    target = calibrated or robot
    angles = target.random_angles(np.random.default_rng(0), CHECK_CONFIGURATIONS)
    pos, ang = exports.ur_chain_error(target, kin, angles)
    if not (pos <= CHECK_TOLERANCE and ang <= CHECK_TOLERANCE):  # never write a file that misdescribes the arm
        raise RobotError(f"{args.calibrated or robot.urdf_path}: the ur_description chain from the exported values is "
                         f"{pos * 1e3:.4f} mm / {ang:.2e} rad off the URDF's tool0; nothing written")
    source = f"calibrated URDF {args.calibrated.name}" if calibrated else f"nominal {robot.urdf_path.name}"
    comment = [
        f"urdfcal {__version__} export (format ur-kinematics), {_now()}",
        f"robot {robot.name} ({robot.base_frame} -> {robot.tool_frame}); values from the {source}",
    ]
    note = _urdfcal_comment(calibrated) if calibrated else None
    if note:
        comment.append(f"calibration: {note}")
    comment += [
        f"checked: ur_description's macro with these values matches the URDF's tool0 within {pos:.1e} m / {ang:.1e} rad",
        f"  over {CHECK_CONFIGURATIONS} random configurations (base_link_inertia aligned)",
        "hash: calib_ + SHA-256 of the 36 values (repr, space-separated, file order), first 16 hex digits as decimal;",
        "  it is not the controller's checksum, so ur_robot_driver logs a calibration mismatch (expected)",
        "use: ros2 launch ur_robot_driver ur_control.launch.py ... kinematics_params_file:=<this file>",
    ]
    text = exports.render_ur_kinematics(kin, comment)
    lines = [f"wrote {args.out}: ur_description kinematics ({source}); macro vs URDF tool0 within {pos:.1e} m, "
             f"hash {kin.hash()}",
             f"pass it as kinematics_params_file:={args.out} (ur_robot_driver / ur_description)"]
    return text, lines


def _franka_kinematics(args, robot, calibrated) -> tuple[str, list[str]]:
    from .. import __version__
    from ..model.franka_kinematics import render_kinematics_yaml
    from ..outputs import exports

    values = exports.franka_kinematics(robot, calibrated)
    target = calibrated or robot
    angles = target.random_angles(np.random.default_rng(0), CHECK_CONFIGURATIONS)
    pos, ang = exports.franka_chain_error(target, values, angles)
    if not (pos <= FRANKA_CHECK_TOLERANCE and ang <= FRANKA_CHECK_TOLERANCE):  # never misdescribe the arm
        raise RobotError(f"{args.calibrated or robot.urdf_path}: franka_description's chain from the exported values is "
                         f"{pos:.2e} m / {ang:.2e} rad off the URDF's {robot.tool_frame}; nothing written")
    source = f"calibrated URDF {args.calibrated.name}" if calibrated else f"nominal {robot.urdf_path.name}"
    comment = [f"urdfcal {__version__} export (format franka-kinematics), {_now()}",
               f"robot {robot.name} ({robot.base_frame} -> {robot.tool_frame}); values from the {source}"]
    note = _urdfcal_comment(calibrated) if calibrated else None
    if note:
        comment.append(f"calibration: {note}")
    comment += [f"checked: franka_description's franka_arm.xacro chain with these values matches the URDF's "
                f"{robot.tool_frame} within {pos:.1e} m / {ang:.1e} rad",
                f"  over {CHECK_CONFIGURATIONS} random configurations; zero offsets are folded into the joint origins",
                "use: replace franka_description/robots/<arm>/kinematics.yaml with this file (or pass it to the "
                "franka_robot macro's kinematics parameter)"]
    tcp = _tcp_note(calibrated, args.tcp_frame or "tcp") if calibrated else None
    if tcp:
        comment.append(tcp)
    text = render_kinematics_yaml(values, comment)
    lines = [f"wrote {args.out}: franka_description kinematics ({source}); xacro chain vs URDF "
             f"{robot.tool_frame} within {pos:.1e} m / {ang:.1e} rad"]
    if tcp:
        lines.append(tcp)
    return text, lines


def _tcp_note(calibrated, tcp_frame: str | None) -> str | None:
    """Where the calibrated URDF's TCP sits on link8 (the YAML has no place for it), or None."""
    if not tcp_frame or not any(f.name == tcp_frame for f in calibrated.model.frames):
        return None
    T = calibrated.frame_poses(np.zeros((1, calibrated.n_joints)), frame=tcp_frame)[0]
    T = np.linalg.inv(calibrated.frame_poses(np.zeros((1, calibrated.n_joints)))[0]) @ T
    return (f"the calibrated TCP '{tcp_frame}' is at {' '.join(f'{v:.6f}' for v in T[:3, 3])} m in "
            f"{calibrated.tool_frame} (not in this file: set it as the tool / hand TCP)")


def _origins(args, robot, calibrated) -> tuple[str, list[str]]:
    from .. import __version__
    from ..outputs import exports

    tcp_joint = _tcp_joint(args, calibrated)
    extra = (tcp_joint,) if tcp_joint else ()
    origins = exports.joint_origins(robot, calibrated, extra)
    doc = exports.origins_document(origins)
    note = _urdfcal_comment(calibrated)
    header = [f"urdfcal {__version__} export (format origins), {_now()}",
              f"robot {robot.name}: corrected joint origins from {args.calibrated.name}"]
    if note:
        header.append(f"calibration: {note}")
    kind = ORIGIN_SUFFIXES[args.out.suffix.lower()]
    if kind == "json":
        text = json.dumps({"comment": header, "joints": doc}, indent=2) + "\n"
    elif kind == "yaml":
        text = _origins_yaml(header, doc)
    else:
        text = _origins_xml(header, origins)
    lines = [f"wrote {args.out}: the <origin> of {len(origins)} joints"]
    lines += [f'  <joint name="{o.name}">  {exports.origin_element(o.xyz, o.rpy)}' for o in origins]
    return text, lines


def _tcp_joint(args, calibrated) -> str | None:
    """The TCP joint exported with the origins: ``<tcp-frame>_joint``, which the calibrated URDF
    must have when --tcp-frame is given (the default 'tcp' only when it has it)."""
    from ..model.robot import frame_hint

    name = args.tcp_frame or "tcp"
    joints = {j.get("name") for j in calibrated.urdf_root().findall("joint")}
    if f"{name}_joint" in joints:
        return f"{name}_joint"
    if args.tcp_frame is None:
        return None
    raise RobotError(f"--tcp-frame {args.tcp_frame}: {args.calibrated} has no TCP link '{args.tcp_frame}' (joint "
                     f"'{args.tcp_frame}_joint'){frame_hint(calibrated.model, args.tcp_frame)}")


def _origins_yaml(header: list[str], doc: dict) -> str:
    """YAML written by hand (keys in chain order; strings JSON-quoted, which YAML reads as is)."""
    from ..outputs.exports import number_text

    out = [f"# {line}" for line in header]
    out += ["# xacro: <xacro:property name=\"cal\" value=\"${xacro.load_yaml('THIS_FILE')}\"/> then",
            "#   <origin xyz=\"${cal['JOINT']['xyz']}\" rpy=\"${cal['JOINT']['rpy']}\"/>"]
    for name, entry in doc.items():
        out.append(f"{json.dumps(name)}:")
        for key, value in entry.items():
            out.append(f"  {key}: {json.dumps(value) if isinstance(value, str) else number_text(value)}")
    return "\n".join(out) + "\n"


def _origins_xml(header: list[str], origins) -> str:
    from xml.sax.saxutils import quoteattr

    from ..outputs import exports

    body = " ".join(header)
    while "--" in body:  # not allowed inside an XML comment
        body = body.replace("--", "- -")
    out = ['<?xml version="1.0" encoding="UTF-8"?>', f"<!-- {body} -->",
           "<!-- paste each <origin> into the joint of the same name in your URDF / xacro -->", "<origins>"]
    for o in origins:
        out.append(f"  <joint name={quoteattr(o.name)} parent={quoteattr(o.parent)} child={quoteattr(o.child)}>")
        out.append(f"    {exports.origin_element(o.xyz, o.rpy)}")
        out.append("  </joint>")
    out.append("</origins>")
    return "\n".join(out) + "\n"


# --- dh --convention craig ---------------------------------------------------------------------

DH_WIDTH = 16
"""Column width of the ``dh`` text tables (12 decimals, sign and up to 2 integer digits)."""

def print_dh_craig(robot, chain) -> int:
    """Print the Craig table of the robot's chain (text); see :func:`urdfcal.outputs.exports.craig_table`."""
    from ..outputs.exports import craig_table

    t = craig_table(chain)
    print(f"# {robot.name}: {robot.base_frame} -> {robot.tool_frame}  (Craig / modified DH: row k holds a(k-1), "
          "alpha(k-1), beta(k-1) with theta(k), d(k); m, rad)")
    w = DH_WIDTH
    print(f"{'joint':<24} {'type':<9} {'theta':>{w}} {'d':>{w}} {'a(k-1)':>{w}} {'alpha(k-1)':>{w}} {'beta(k-1)':>{w}}")
    for r in t.rows:
        print(f"{r['name']:<24} {r['type']:<9} {dh_cell(r['theta']):>{w}} {dh_cell(r['d']):>{w}} "
              f"{dh_cell(r['a']):>{w}} {dh_cell(r['alpha']):>{w}} {dh_cell(r['beta']):>{w}}")
    print(f"# base ({robot.base_frame} -> frame 0): {transform_text(t.base)}")
    print(f"# tool (frame {chain.n} -> {robot.tool_frame}): {transform_text(t.tool)}")
    return 0


def dh_json_craig(chain) -> dict:
    """The ``dh --json --convention craig`` document (same keys as the standard one, plus convention)."""
    from ..outputs.exports import craig_table

    t = craig_table(chain)
    return {"convention": "craig", "joints": t.rows, "base": t.base.tolist(), "tool": t.tool.tolist()}


def cmd_dh_convention(args, robot, chain) -> int:
    """``dh --convention craig`` (text or --json), called from commands.cmd_dh."""
    if args.json:
        print(json.dumps(dh_json_craig(chain), indent=2))
        return 0
    return print_dh_craig(robot, chain)
