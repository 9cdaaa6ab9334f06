"""Command-line interface: ``urdfcal dh | calibrate | simulate | demo``.

All I/O lives here: the library functions take and return arrays and dataclasses.
Errors on bad input are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import json
import os
import signal
import sys
import threading

from .errors import UrdfcalError


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so every ``with`` block (temporary outputs) unwinds."""


class _Parser(argparse.ArgumentParser):
    """argparse with the house error format: one line, exit status 2."""

    def error(self, message):
        self.exit(2, f"urdfcal: error: {message} (see {self.prog} --help)\n")


def _add_robot_args(p: argparse.ArgumentParser, tool_required: bool = False) -> None:
    p.add_argument("robot", help="URDF or xacro path, profile (urdfcal/robots/*.toml or its name) or example-robot-data name")
    p.add_argument("--base-frame", help="frame the chain starts at (default: the profile's or the URDF root)")
    p.add_argument("--tool-frame", required=tool_required, help="frame the tool is fixed to (default: the profile's)")
    p.add_argument("--package-dir", action="append", default=[], metavar="NAME=DIR",
                   help="folder of ROS package NAME, for package://NAME/... and $(find NAME) (repeatable)")
    p.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                   help="argument of a .xacro robot (repeatable)")
    p.add_argument("--allow-mesh-dir", action="append", default=[], type=Path, metavar="DIR",
                   help="also inline meshes from DIR in an --html page (repeatable)")


def robot_options(args):
    """The LoadOptions of --package-dir / --xacro-arg / --allow-mesh-dir and the ROS environment."""
    import os

    from .errors import RobotError
    from .packages import parse_package_dir
    from .robot import LoadOptions

    xacro_args = []
    for text in getattr(args, "xacro_arg", []):
        name, sep, value = text.partition(":=")
        if not sep or not name.strip():
            raise RobotError(f"--xacro-arg '{text}': expected NAME:=VALUE")
        xacro_args.append((name.strip(), value))
    env = tuple((k, os.environ[k]) for k in ("ROS_PACKAGE_PATH", "AMENT_PREFIX_PATH") if k in os.environ)
    return LoadOptions(tuple(parse_package_dir(t) for t in getattr(args, "package_dir", [])), tuple(xacro_args),
                       tuple(getattr(args, "allow_mesh_dir", [])), env)


def _fmt(v) -> str:
    if v is None:
        return "-"
    v = 0.0 if abs(v) < 5e-7 else v
    return f"{v: .6f}"


def cmd_dh(args) -> int:
    from . import dh
    from .robot import load_robot

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    chain = dh.chain_from_robot(robot)
    rows = dh.table(chain)
    if args.json:
        print(json.dumps({"joints": rows, "base": chain.T_base_dh0.tolist(), "tool": chain.T_dhn_tool.tolist()}, indent=2))
        return 0
    print(f"# {robot.name}: {robot.base_frame} -> {robot.tool_frame}  (m, rad; beta on Hayati links)")
    print(f"{'joint':<24} {'type':<9} {'theta':>10} {'d':>10} {'a':>10} {'alpha':>10} {'beta':>10}")
    for r in rows:
        print(
            f"{r['name']:<24} {r['type']:<9} {_fmt(r['theta']):>10} {_fmt(r['d']):>10} "
            f"{_fmt(r['a']):>10} {_fmt(r['alpha']):>10} {_fmt(r['beta']):>10}"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="urdfcal", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("dh", help="print the DH/Hayati table of a robot's chain")
    _add_robot_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_dh)

    from . import commands

    commands.register(sub)
    from . import bag_commands; bag_commands.register(sub)
    return parser


def _terminate(signum, frame):
    raise Terminated()


def _say(message: str) -> None:
    try:
        print(message, file=sys.stderr, flush=True)
    except (BrokenPipeError, ValueError):
        pass


def _quiet_stdout() -> None:
    """After a closed pipe (``... | head``): send what is left in stdout's buffer nowhere."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):  # a name a C locale cannot print must not crash the run
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, its one line already printed)
        return exc.code if isinstance(exc.code, int) else 0
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except UrdfcalError as exc:
        _say("urdfcal: error: " + " ".join(str(exc).splitlines()))
        return 2
    except KeyboardInterrupt:
        _say("urdfcal: interrupted")
        return 130
    except Terminated:
        _say("urdfcal: terminated")
        return 128 + signal.SIGTERM
    except BrokenPipeError:
        _quiet_stdout()
        return 128 + signal.SIGPIPE
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
