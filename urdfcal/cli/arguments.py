"""Command-line arguments shared by the sub-commands, and their parsing into library objects.

Only the command modules (:mod:`urdfcal.cli.commands`, :mod:`urdfcal.cli.export_commands`, …) use this;
the library itself takes plain values.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from ..errors import RobotError


def _number(kind, test, what):
    """An argparse ``type=``: parse with ``kind``, accept only values passing ``test``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not {what}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"'{text}' is not {what}")
        return value

    parse.__name__ = what  # argparse names the type in its message
    return parse


positive_float = _number(float, lambda v: np.isfinite(v) and v > 0, "a positive finite number")
nonnegative_float = _number(float, lambda v: np.isfinite(v) and v >= 0, "a finite number >= 0")
positive_int = _number(int, lambda v: v > 0, "a positive integer")
nonnegative_int = _number(int, lambda v: v >= 0, "an integer >= 0")


def output_file(text: str) -> Path:
    """An argparse ``type=`` for an output *file*: ``cal.urdf/`` (a trailing slash names a
    folder; ``Path`` would silently drop it) is refused."""
    if text.endswith(("/", os.sep)) or (os.altsep and text.endswith(os.altsep)):
        raise argparse.ArgumentTypeError(f"'{text}' ends with '/', which names a folder: give a file name "
                                         f"(e.g. {text.rstrip('/' + os.sep) or 'out'} without the slash)")
    return Path(text)


output_file.__name__ = "an output file"


def port_number(text: str) -> int:
    """An argparse ``type=`` for a TCP port to serve on (1024–65535: no privileged port)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a port number (an integer 1024-65535)") from None
    if not 1024 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is outside 1024-65535")
    return port


port_number.__name__ = "a port number"


def add_robot_args(p: argparse.ArgumentParser, html: bool = True) -> None:
    """The robot positional argument, its frames and the file-resolution options
    (``--allow-mesh-dir`` only where the command can write an HTML page: ``html``)."""
    p.add_argument("robot", help="URDF or xacro path, profile (urdfcal/robots/*.toml or its name) or example-robot-data name")
    g = p.add_argument_group("robot model", "how ROBOT is read (the defaults suit the shipped profiles)")
    g.add_argument("--base-frame", help="frame the chain starts at (default: the profile's or the URDF root)")
    g.add_argument("--tool-frame", help="frame the tool is fixed to (default: the profile's)")
    g.add_argument("--package-dir", action="append", default=[], metavar="NAME=DIR",
                   help="folder of ROS package NAME, for package://NAME/... and $(find NAME) (repeatable)")
    g.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                   help="argument of a .xacro robot (repeatable)")
    if html:
        g.add_argument("--allow-mesh-dir", action="append", default=[], type=Path, metavar="DIR",
                       help="also inline meshes from DIR in an --html page (repeatable)")
    g.add_argument("--kinematics", type=Path, metavar="YAML",
                   help="UR profiles (e-Series and ur3, ur5, ur10): the controller's factory calibration (UR kinematics "
                        "YAML, as export --format ur-kinematics writes); fr3 / fer / fp3 profiles: franka_description's "
                        "kinematics.yaml (as export --format franka-kinematics writes): the nominal robot")


def robot_options(args):
    """The LoadOptions of --package-dir / --xacro-arg / --allow-mesh-dir / --kinematics and the ROS environment."""
    from ..model.packages import parse_package_dir
    from ..model.robot import LoadOptions

    xacro_args = []
    for text in getattr(args, "xacro_arg", []):
        name, sep, value = text.partition(":=")
        if not sep or not name.strip():
            raise RobotError(f"--xacro-arg '{text}': expected NAME:=VALUE")
        xacro_args.append((name.strip(), value))
    env = tuple((k, os.environ[k]) for k in ("ROS_PACKAGE_PATH", "AMENT_PREFIX_PATH") if k in os.environ)
    return LoadOptions(tuple(parse_package_dir(t) for t in getattr(args, "package_dir", [])), tuple(xacro_args),
                       tuple(getattr(args, "allow_mesh_dir", [])), env, getattr(args, "kinematics", None))


def format_cell(v) -> str:
    """A table cell: 6 decimals, '-' for None, |v| < 5e-7 as 0."""
    if v is None:
        return "-"
    v = 0.0 if abs(v) < 5e-7 else v
    return f"{v: .6f}"


DH_DECIMALS = 12
"""Decimals of ``urdfcal dh`` text cells: the printed table rebuilds the chain to ~1e-11 m."""


def dh_cell(v) -> str:
    """A DH table cell: fixed 12 decimals (enough to reproduce the chain to 1e-9 m), '-' for None,
    |v| < 5e-13 as 0 (no "-0.000…")."""
    if v is None:
        return "-"
    v = 0.0 if abs(v) < 0.5 * 10.0 ** -DH_DECIMALS else float(v)
    return f"{v: .{DH_DECIMALS}f}"


def transform_text(T) -> str:
    """``xyz X Y Z  rpy R P Y`` of a 4×4 transform (m, rad; rpy as URDF: R = Rz(Y)·Ry(P)·Rx(R)),
    to :data:`DH_DECIMALS` decimals."""
    import pinocchio as pin

    T = np.asarray(T, dtype=float)
    xyz = " ".join(dh_cell(v).strip() for v in T[:3, 3])
    rpy = " ".join(dh_cell(v).strip() for v in pin.rpy.matrixToRpy(T[:3, :3]))
    return f"xyz {xyz}  rpy {rpy}"


def distances_from_args(raw) -> list:
    """``--distance A B METRES`` triples as :class:`urdfcal.session.data.Distance` (metres parsed here)."""
    from ..errors import DataError
    from ..session.data import Distance

    out = []
    for a, b, value in raw:
        try:
            metres = float(value)
        except ValueError:
            raise DataError(f"--distance {a} {b}: '{value}' is not a number of metres") from None
        out.append(Distance(a, b, metres, origin=f"--distance {a} {b} {value}"))
    return out


def add_distance_tolerance_arg(p: argparse.ArgumentParser) -> None:
    """``--distance-tolerance-mm``: the known distances' standard uncertainty as measured."""
    p.add_argument("--distance-tolerance-mm", type=float, default=None, metavar="MM",
                   help="standard uncertainty of each known distance as measured (default 0: exact, a caliper on a "
                        "machined plate; a tape measure: 0.5). Its test and the bound's scale part carry it")


def distance_tolerance(args) -> float:
    """``--distance-tolerance-mm`` in metres (0 when not given); a bad value is one DataError line."""
    from ..errors import DataError

    given = getattr(args, "distance_tolerance_mm", None)
    if given is None:
        return 0.0
    if not (np.isfinite(given) and 0.0 <= given <= MAX_DISTANCE_TOLERANCE_MM):
        raise DataError(f"--distance-tolerance-mm {given:g}: give the distance's standard uncertainty in millimetres, "
                        f"0 to {MAX_DISTANCE_TOLERANCE_MM:g}")
    return given * 1e-3


MAX_DISTANCE_TOLERANCE_MM = 50.0
"""mm: a larger uncertainty is no known distance (or metres typed for millimetres)."""


def with_tolerance(distances: list, tolerance: float) -> list:
    """The distances with ``tolerance`` [m] as their stated uncertainty."""
    from dataclasses import replace

    return [replace(d, tolerance=tolerance) for d in distances] if tolerance else list(distances)


def load_session(args, robot):
    """The session of ``--data`` (``--degrees``) with ``--distance`` / ``--distances``, fully checked
    for ``robot`` (:func:`urdfcal.session.data.read_session`); its warnings go to stderr."""
    import sys

    from ..errors import DataError
    from ..session.data import read_session
    from ..session.ros_echo import session_pointer

    given = distances_from_args(getattr(args, "distance", []))
    if getattr(args, "distances", None):
        from ..session.sockets import read_distances

        given += read_distances(args.distances)
    given = with_tolerance(given, distance_tolerance(args))
    if (pointer := session_pointer(args.data, robot.joint_names)) is not None:  # a ROS echo file: import-stream
        raise DataError(pointer)
    ds = read_session(args.data, robot, distances=given, degrees=args.degrees)
    for warning in ds.warnings:
        print(f"urdfcal: warning: {warning}", file=sys.stderr)
    return ds


TOLERANCE_FLAGS = (("--tolerance-xyz-mm", "xyz", 1e-3, "translation of each chain joint's <origin> per axis (default 1 mm, "
                    "or the profile's [tolerances])"),
                   ("--tolerance-rpy-deg", "rpy", float(np.pi / 180.0), "rotation of each chain joint's <origin> per axis "
                    "(default 0.1 deg, or the profile's)"),
                   ("--tolerance-offset-deg", "offset", float(np.pi / 180.0), "zero offset of each revolute joint "
                    "(default 0.3 deg, or the profile's; prismatic joints: the xyz tolerance)"))
"""(flag, Prior field, SI per unit, help) of the joint-origin tolerance flags."""

RETIRED_PRIOR_FLAGS = {"--prior-length-mm": "--tolerance-xyz-mm", "--prior-twist-deg": "--tolerance-rpy-deg",
                       "--prior-offset-deg": "--tolerance-offset-deg"}
"""Flags of the DH-parameter prior, replaced by the joint-origin tolerances."""


def add_tolerance_args(p: argparse.ArgumentParser, retired: bool = False) -> None:
    """``--tolerance-xyz-mm``, ``--tolerance-rpy-deg``, ``--tolerance-offset-deg`` (and, hidden,
    the retired ``--prior-*`` flags, which only say what replaced them)."""
    for flag, _, _, text in TOLERANCE_FLAGS:
        p.add_argument(flag, type=float, default=None, metavar="VALUE", help=text)
    if retired:
        for flag in RETIRED_PRIOR_FLAGS:
            p.add_argument(flag, default=None, help=argparse.SUPPRESS)


def prior_from_args(args, enabled: bool = True, adaptive: bool = True):
    """The :class:`urdfcal.fit.calibration.Prior` of the tolerance flags (``None``: the profile's or
    the default). Bad values give one DataError line naming the flag."""
    from ..errors import DataError
    from ..fit.calibration import MIN_TOLERANCE, Prior

    for flag, new in RETIRED_PRIOR_FLAGS.items():
        if getattr(args, flag[2:].replace("-", "_"), None) is not None:
            raise DataError(f"{flag} is gone: tolerances are now stated per joint origin, in URDF terms; use {new} "
                            "(see --help)")
    values = {}
    for flag, field, unit, _ in TOLERANCE_FLAGS:
        given = getattr(args, flag[2:].replace("-", "_"), None)
        if given is None:
            continue
        if not (np.isfinite(given) and given > 0):
            raise DataError(f"{flag} {given:g}: a tolerance must be a positive finite number")
        if given * unit < MIN_TOLERANCE:
            raise DataError(f"{flag} {given:g}: below {MIN_TOLERANCE:g} m or rad — no URDF is that exact, "
                            "and it would freeze the parameters")
        values[field] = given * unit
    return Prior(**values, enabled=enabled, adaptive=adaptive)
