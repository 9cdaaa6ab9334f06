"""Command-line interface: the parser and ``main`` (one-line errors, exit codes, signals).

The sub-commands live in one module per topic (``COMMANDS`` maps each to its module, which is
imported only when its command runs; arguments shared by them in :mod:`urdfcal.cli.arguments`);
they call the library and do all files and printing.
Errors on bad input are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import signal
import sys

from ..errors import UrdfcalError


class Terminated(BaseException):
    """SIGTERM or SIGHUP, raised in the main thread so every ``with`` block (temporary outputs)
    unwinds; ``signum`` is the signal."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = signum


TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))
"""Signals turned into :class:`Terminated` while a command runs (SIGINT is KeyboardInterrupt)."""


class _Parser(argparse.ArgumentParser):
    """argparse with the house error format: one line, exit status 2."""

    def error(self, message):
        self.exit(2, f"urdfcal: error: {message} (see {self.prog} --help)\n")


class _Version(argparse.Action):
    """``--version``: the text is made only when asked for (it reads installed metadata)."""

    def __call__(self, parser, namespace, values, option_string=None):
        from .commands import version_text

        print(version_text())
        parser.exit(0)


COMMANDS = {
    "calibrate": "commands", "view": "commands", "evaluate": "commands", "simulate": "commands",
    "demo": "commands", "dh": "commands", "import-sockets": "commands",
    "export": "export_commands",
    "import-bag": "bag_commands", "import-stream": "bag_commands",
    "plan": "plan_commands", "assess": "plan_commands",
    "record": "record_commands",
    "check": "check_commands",
}
"""Sub-command name -> the module in this package that registers and runs it."""


WORKFLOW = ("plan", "record", "assess", "calibrate", "check", "view", "export", "evaluate", "import-bag",
            "import-stream", "import-sockets", "simulate", "demo", "dh")
"""The order ``urdfcal --help`` lists the sub-commands in: a session's workflow, then the tools."""

EXAMPLES = {
    "plan": "urdfcal plan ur5e --tcp 0 0 0.1 --points 3 --orientations 8 --out plan.csv",
    "record": "urdfcal record ur5e --source stdin --plan plan.csv --out session.csv < joint_states.csv",
    "assess": "urdfcal assess ur5e --data session.csv --distance p0 p1 0.05",
    "calibrate": "urdfcal calibrate ur5e --data session.csv --distance p0 p1 0.05 --out calibrated.urdf --report-html report.html",
    "check": "urdfcal check ur5e --calibrated calibrated.urdf --calibration-report report.json --data check.csv",
    "view": "urdfcal view ur5e --data session.csv --calibrated calibrated.urdf --html view.html",
    "export": "urdfcal export ur5e --calibrated calibrated.urdf --format ur-kinematics --out calibration.yaml",
    "evaluate": "urdfcal evaluate ur5e --data other_session.csv --calibrated calibrated.urdf --distance p0 p1 0.05",
    "import-bag": "urdfcal import-bag ur5e session.bag --topic /joint_states --out session.csv",
    "import-stream": "urdfcal import-stream ur5e joint_states.csv --out session.csv",
    "import-sockets": "urdfcal import-sockets plate_a plate_b --joints j1,j2,j3,j4,j5,j6 --distance 0.05 --out session.csv "
                      "--distances-out distances.csv",
    "simulate": "urdfcal simulate ur5e --out sim   (then: urdfcal calibrate ur5e --data sim/data.csv ...)",
    "demo": "urdfcal demo",
    "dh": "urdfcal dh ur5e --convention craig",
}
"""One example per sub-command, shown at the end of its --help."""


def _in_workflow_order(sub, parsers: dict) -> None:
    """List the sub-commands in WORKFLOW order (help and usage) and give each its example."""
    rank = {name: k for k, name in enumerate(WORKFLOW)}
    key = lambda name: (rank.get(name, len(rank)), name)  # noqa: E731
    sub._choices_actions.sort(key=lambda action: key(action.dest))
    ordered = sorted(parsers.items(), key=lambda item: key(item[0]))
    parsers.clear()
    parsers.update(ordered)  # the same dict argparse reads the usage line and the commands from
    for name, command in parsers.items():
        if name in EXAMPLES and command.epilog is None:
            command.epilog = f"example:\n  {EXAMPLES[name]}"
            command.formatter_class = argparse.RawDescriptionHelpFormatter


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a sub-command, only that command's module is imported
    (a ``calibrate`` process loads nothing of the bag reader, the planner or the viewer)."""
    parser = _Parser(prog="urdfcal", description="Calibrate a serial arm's kinematics (URDF) from pivot touches recorded by its joint encoders.")
    parser.add_argument("--version", action=_Version, nargs=0, help="print urdfcal's version and its libraries', then exit")
    sub = parser.add_subparsers(dest="command", required=True)
    named = next((a for a in (argv or []) if not a.startswith("-")), None)
    modules = [COMMANDS[named]] if named in COMMANDS else list(dict.fromkeys(COMMANDS.values()))
    for name in modules:
        module = importlib.import_module(f".{name}", __package__)
        # a module of many commands may add just the one that runs (its REGISTER table)
        getattr(module, "REGISTER", {}).get(named, module.register)(sub)
    _in_workflow_order(sub, sub.choices)
    return parser


def _terminate(signum, frame):
    raise Terminated(signum)


def _say(message: str) -> None:
    from .progress import clear_progress

    try:
        clear_progress()  # a progress line on the terminal: the message starts a clean line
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


BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "1")
"""Set (unless the user set it) before the first numpy import of a CLI process: numpy's OpenBLAS
otherwise runs every product above a few thousand elements on all cores, and the calibration's
products are small (a pass's 1,200 × 36 regressor times 36 × 30 twists): on a 2-core machine
shared with other work, waking the threads made a 48-sample calibration 2× slower (114 ms against
59 ms in process) and one 200-configuration Jacobian 60× (5.7 ms against 0.09 ms)."""


def main(argv: list[str] | None = None) -> int:
    own_process = "numpy" not in sys.modules
    if own_process:  # only a process of its own: a caller's numpy keeps its threads
        os.environ.setdefault(*BLAS_THREADS)
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):  # a name a C locale cannot print must not crash the run
            stream.reconfigure(errors="backslashreplace")
    if argv is None:
        argv = sys.argv[1:]
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, its one line already printed)
        return exc.code if isinstance(exc.code, int) else 0
    previous = {}
    try:  # handlers can be set in the main thread only (ValueError elsewhere): asked so, not of threading (~1 ms to import)
        for signum in TERMINATING:
            previous[signum] = signal.signal(signum, _terminate)
    except ValueError:  # main() called from another thread: the signals stay as they are
        pass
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
    except Terminated as exc:
        _say("urdfcal: terminated" if exc.signum == signal.SIGTERM else
             f"urdfcal: terminated ({signal.Signals(exc.signum).name})")
        return 128 + int(exc.signum)
    except BrokenPipeError:
        _quiet_stdout()
        return 128 + signal.SIGPIPE
    finally:
        for signum, handler in previous.items():
            if handler is not None:
                signal.signal(signum, handler)
        if own_process:
            gc.freeze()  # the process ends here: its exit need not search numpy's, Pinocchio's and our objects for cycles


if __name__ == "__main__":
    sys.exit(main())
