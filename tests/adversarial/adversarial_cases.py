"""Adversarial cases of issue 34, as a user or an attacker would produce the files: each builds
its files in a fresh folder, runs one ``urdfcal`` process (``python -m urdfcal``, with the code
of ``code`` first on the path, so the same cases measure an older checkout) and judges the run.

A case passes when the process ends within its deadline (10 s unless said) with the expected
exit status (2 for bad input, with exactly one stderr line matching ``message``; 0 for a
documented success), printed no traceback, created none of ``absent`` and left every file of
``untouched`` byte-identical (and still a regular file or link as it was). Peak memory (the
child's maximum RSS, from ``wait4``) is reported and must stay under 200 MB above the
interpreter's baseline. ``tests/adversarial/test_adversarial.py`` runs them; ``python
tests/adversarial/table.py [--code DIR]`` prints the case -> outcome table.
"""

from __future__ import annotations

import json
import os
import re
import resource
import selectors
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DEADLINE_S = 10.0
MEMORY_LIMIT = 3 << 30
"""Address-space limit [bytes] of each child (a billion-laughs or /dev/zero case of old code must
not take the shared machine down); RSS is what is judged."""
RSS_BUDGET_MB = 200.0


@dataclass
class Run:
    code: int | None  # None: killed at the deadline
    out: str
    err: str
    seconds: float
    rss_mb: float


@dataclass
class Case:
    name: str
    argv: list[str]
    expect: int = 2
    message: str = ""  # regex on the one stderr line (exit 2) or on stdout (exit 0)
    stdin: bytes | None = None
    absent: list[Path] = field(default_factory=list)
    untouched: list[Path] = field(default_factory=list)
    deadline: float = DEADLINE_S
    during: Callable[[subprocess.Popen, str], str] | None = None
    """Called with the process and its stdout so far once ``wait_for`` appears in it; returns a
    verdict text ('' when fine), e.g. the open ports of the live page."""
    wait_for: str = ""


def _snapshot(paths: list[Path]) -> dict:
    snap = {}
    for p in paths:
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            snap[p] = None
            continue
        data = p.read_bytes() if os.path.isfile(p) and not p.is_symlink() else os.readlink(p) if p.is_symlink() else None
        snap[p] = (st.st_mode & 0o170000, data)
    return snap


def _limit():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    os.setsid()


def run_process(argv: list[str], code_dir: Path, cwd: Path, stdin: bytes | None = None, deadline: float = DEADLINE_S,
                wait_for: str = "", during=None) -> tuple[Run, str]:
    """One ``python -m urdfcal ARGV`` with ``code_dir`` first on sys.path; (run, during's verdict)."""
    env = dict(os.environ, PYTHONPATH=str(code_dir), OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "urdfcal", *argv], cwd=cwd, env=env, preexec_fn=_limit,
                            stdin=subprocess.PIPE if stdin is not None else subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if stdin is not None:  # fed from a thread: a process that reads slowly must not stall the deadline
        import threading

        def feed():
            try:
                assert proc.stdin is not None
                proc.stdin.write(stdin)
                proc.stdin.close()
            except (BrokenPipeError, OSError, ValueError):
                pass

        threading.Thread(target=feed, daemon=True).start()
    sel = selectors.DefaultSelector()
    assert proc.stdout is not None and proc.stderr is not None
    sel.register(proc.stdout, selectors.EVENT_READ, "out")
    sel.register(proc.stderr, selectors.EVENT_READ, "err")
    chunks = {"out": b"", "err": b""}
    verdict = ""
    called = False
    killed = False
    open_streams = 2
    while open_streams:
        left = deadline - (time.monotonic() - start)
        if left <= 0:
            os.killpg(proc.pid, signal.SIGKILL)
            killed = True
            break
        for key, _ in sel.select(timeout=min(left, 0.2)):
            data = os.read(key.fileobj.fileno(), 65536)  # type: ignore[union-attr]
            if not data:
                sel.unregister(key.fileobj)
                open_streams -= 1
                continue
            chunks[key.data] += data[: 1 << 20]  # a 2 GB error line is cut here, not in memory
        if during is not None and not called and wait_for and wait_for in chunks["out"].decode("utf-8", "replace"):
            called = True
            verdict = during(proc, chunks["out"].decode("utf-8", "replace"))
            os.killpg(proc.pid, signal.SIGINT)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.monotonic() - start
    code = None if killed else (os.waitstatus_to_exitcode(status))
    return Run(code, chunks["out"].decode("utf-8", "replace"), chunks["err"].decode("utf-8", "replace"), seconds,
               usage.ru_maxrss / 1024.0), verdict


def judge(case: Case, code_dir: Path, cwd: Path) -> tuple[bool, str, Run]:
    """(passed, one-line outcome, run) of one case."""
    before = _snapshot(case.untouched)
    run, verdict = run_process(case.argv, code_dir, cwd, case.stdin, case.deadline, case.wait_for, case.during)
    problems = []
    # not judged: pyzmq's deprecation warning, and meshcat's own "Port: 6000 in use, trying
    # another..." (its ZMQ port search, printed before urdfcal closes that port; other processes
    # on a shared machine hold the first ones)
    err_lines = [line for line in run.err.splitlines() if line.strip() and "DeprecationWarning" not in line
                 and "import zmq.eventloop" not in line and not re.match(r"Port: \d+ in use, trying another", line)]
    if run.code is None:
        problems.append(f"still running after {case.deadline:.0f} s (killed)")
    elif run.code != case.expect:
        problems.append(f"exit {run.code}")
    if "Traceback" in run.err:
        last = next((line for line in reversed(err_lines) if line.strip()), "")
        problems.append(f"traceback ({last.strip()[:90]})")
    elif case.expect == 2 and run.code == 2:
        if len(err_lines) != 1:
            problems.append(f"{len(err_lines)} stderr lines ({' / '.join(x.strip()[:60] for x in err_lines[:3])})")
        elif case.message and not re.search(case.message, err_lines[0]):
            problems.append(f"message: {err_lines[0][:140]}")
    elif case.expect == 0 and run.code == 0 and case.message and not re.search(case.message, run.out):
        problems.append("expected output missing")
    if len(run.err) > 4000 and "Traceback" not in run.err:
        problems.append(f"{len(run.err)} characters on stderr")
    for p in case.absent:
        if os.path.lexists(p):
            problems.append(f"left {p.name}")
    after = _snapshot(case.untouched)
    for p in case.untouched:
        if before[p] != after[p]:
            problems.append(f"changed {p.name}")
    if verdict:
        problems.append(verdict)
    if run.rss_mb > RSS_BUDGET_MB + 450:  # the interpreter with numpy, scipy and pinocchio is ~250-400 MB
        problems.append(f"{run.rss_mb:.0f} MB peak")
    first = err_lines[0] if err_lines else (run.out.strip().splitlines() or [""])[-1]
    first = first.removeprefix("urdfcal: error: ")
    outcome = "; ".join(problems) if problems else f"exit {run.code}: {first[:110]}"
    return not problems, outcome, run


# --- files --------------------------------------------------------------------------------------

UR_KINEMATICS = """kinematics:
  shoulder: {x: 0, y: 0, z: 0.1625, roll: 0, pitch: 0, yaw: 0}
  upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796327, pitch: 0, yaw: 0}
  forearm: {x: -0.425, y: 0, z: 0, roll: 0, pitch: 0, yaw: 0}
  wrist_1: {x: -0.3922, y: 0, z: 0.1333, roll: 0, pitch: 0, yaw: 0}
  wrist_2: {x: 0, y: -0.0997, z: 0, roll: 1.570796327, pitch: 0, yaw: 0}
  wrist_3: {x: 0, y: 0.0996, z: 0, roll: 1.570796326589793, pitch: 3.141592653589793, yaw: 3.141592653589793}
"""


def billion_laughs() -> str:
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for k in range(1, 9):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    lines.append("kinematics:\n  shoulder:\n    x: *a8")
    return "\n".join(lines) + "\n"


def ur5_urdf() -> str:
    from urdfcal.model.robot import load_robot

    return load_robot("ur5").urdf_xml.decode("utf-8")


def _stream_poses(robot, seed: int, n: int = 6):
    rng = np.random.default_rng(seed)
    return robot.random_angles(rng, n, margin=0.3)


def stream_csv(robot, seed: int = 0, holds: int = 6, scale: float = 1.0, time_scale: float = 1.0,
               extra_column: str | None = None) -> str:
    """A 100 Hz ``time,<joints>`` stream visiting ``holds`` poses (values x ``scale``, stamps x
    ``time_scale``), as a logger writes it."""
    from urdfcal.design.rehearsal import operator_stream

    times, values, _ = operator_stream(_stream_poses(robot, seed, holds), np.random.default_rng(seed))
    head = "time," + ",".join(robot.joint_names) + ("," + extra_column if extra_column else "")
    rows = [f"{float(t) * time_scale!r}," + ",".join(repr(float(v) * scale) for v in q) + (",ok" if extra_column else "")
            for t, q in zip(times, values)]
    return head + "\n" + "\n".join(rows) + "\n"


def nominal_plan(robot, seed: int = 3, points: int = 3, orientations: int = 8):
    """Plan-like rows whose nominal tips (TCP 0.1 m along tool z) sit exactly on points."""
    from urdfcal.design import simulate
    from urdfcal.design.plan import within_margin

    truth = simulate.TrueRobot(robot.model, np.array([0.0, 0.0, 0.1]), {})
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points, orientations=2 * orientations,
                                  touch_sigma=0.0, encoder_sigma=0.0, truth=truth, max_tilt=np.deg2rad(35))
    ds = s.dataset
    ok = within_margin(robot, ds.angles, np.deg2rad(5.0))
    keep = np.concatenate([np.flatnonzero((ds.group == g) & ok)[:orientations] for g in range(points)])
    return ds.subset(keep)


def plan_stream(robot, plan, scale: float = 1.0) -> str:
    from urdfcal.design.rehearsal import operator_stream

    times, values, _ = operator_stream(plan.angles, np.random.default_rng(0))
    return "time," + ",".join(robot.joint_names) + "\n" + "\n".join(
        f"{float(t)!r}," + ",".join(repr(float(v) * scale) for v in q) for t, q in zip(times, values)) + "\n"


def _mkfifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _listening_ports(pid: int) -> set[int]:
    """TCP ports the process ``pid`` listens on (its socket inodes matched in /proc/net/tcp*)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:
                    ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- the cases ----------------------------------------------------------------------------------

CASE_NAMES = (
    '5 calibrate --html with a non-UTF-8 data file name',
    '1 --kinematics: billion laughs (2 KB of aliases)',
    '1 --kinematics: [[[...]]] 20,000 deep',
    '1 --kinematics: a FIFO',
    '1 --kinematics: a symlink to /dev/zero',
    '1 --kinematics: a 900 KB value is not quoted whole',
    '1 --kinematics: a 2 MB file',
    '1 xacro load_yaml of a billion-laughs file',
    '1 URDF: a symlink to /dev/zero',
    '1 profile: a FIFO',
    '2 record --force on a hard link: the other name keeps its content',
    '2 record --out a symlink (with --force)',
    '3 record: a stream in degrees, with a plan',
    '3 record: a stream in degrees, no plan',
    '3 record: millisecond stamps (20 holds)',
    '3 import-stream: millisecond stamps',
    '4 assess --data FIFO',
    '4 evaluate --data FIFO',
    '4 record --plan FIFO',
    '5 import-bag: an 8-byte .mcap (its magic only)',
    '5 xacro: a macro that calls itself',
    '5 xacro: ${9**9**9}',
    '6 record --serve: listening ports while recording',
    '7 record stdin: the last line cut inside its number',
    '7 record stdin: "position": "123456"',
    '7 record stdin: true as a position',
    '7 record stdin: a joint named twice in one message',
    '7 record stdin: an extra text column (documented: ignored)',
    '7 record stdin: a byte-order mark',
    '7 record stdin: NaN shown as nan',
    '8 record: a run that captured nothing leaves no --out',
    '8 record --plan: only holds off the plan leave no --out',
    '8 record --source sim --serve TAKEN_PORT leaves no truth files',
    '8 record --source sim --resume with another --seed',
    '9 URDF: a revolute <limit> without lower/upper',
    '9 URDF: lower > upper',
    '9 URDF: a revolute joint without <limit>',
    '9 URDF: a default xmlns on <robot> (Pinocchio loads it)',
    "9 unknown frame 'tool' when 'tool0' exists",
    '10 export: a joint axis turned 90 deg',
    '10 export: a joint axis reversed',
    '10 export: a joint axis scaled x2',
    '10 export: the tool frame moved 10 mm on its joint',
    '10 export: a --tcp-frame typo',
    '10 export ur5e --kinematics Y --calibrated C (C of that arm)',
)
"""The cases :func:`build_cases` builds, in :func:`order` (pytest collects them by name without
building the files; ``test_every_case_is_collected`` keeps the two in step)."""


def build_cases(d: Path) -> list[Case]:
    """Every case of issue 34, its files built in the folder ``d`` (which must be empty)."""
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import write_csv

    ur5, panda = load_robot("ur5"), load_robot("panda")
    cases: list[Case] = []

    def add(name, argv, **kw):
        cases.append(Case(name, [str(a) for a in argv], **kw))

    # 1. --kinematics YAML read without limits
    (d / "laughs.yaml").write_text(billion_laughs())
    add("1 --kinematics: billion laughs (2 KB of aliases)", ["dh", "ur5e", "--kinematics", d / "laughs.yaml"],
        message=r"laughs\.yaml:\d+: YAML anchors and aliases .* are refused")
    (d / "deep.yaml").write_text("kinematics: " + "[" * 20000 + "]" * 20000 + "\n")
    add("1 --kinematics: [[[...]]] 20,000 deep", ["dh", "ur5e", "--kinematics", d / "deep.yaml"],
        message=r"deep\.yaml:1: YAML nested more than 32 levels deep")
    add("1 --kinematics: a FIFO", ["dh", "ur5e", "--kinematics", _mkfifo(d / "kin.fifo")],
        message=r"kin\.fifo: is a FIFO; give a regular --kinematics YAML file")
    os.symlink("/dev/zero", d / "zero.yaml")
    add("1 --kinematics: a symlink to /dev/zero", ["dh", "ur5e", "--kinematics", d / "zero.yaml"],
        message=r"zero\.yaml: is a character device; give a regular")
    (d / "big.yaml").write_text(UR_KINEMATICS.replace("x: 0, y: 0, z: 0.1625", "x: '" + "x" * 900_000 + "', y: 0, z: 0.1625"))
    add("1 --kinematics: a 900 KB value is not quoted whole", ["dh", "ur5e", "--kinematics", d / "big.yaml"],
        message=r"must be a finite number \(got 'x{10,80}\.\.\.'\)$")

    (d / "kin_laughs").mkdir()
    (d / "kin_laughs" / "k.yaml").write_text(billion_laughs())
    (d / "kin_laughs" / "r.urdf.xacro").write_text(
        '<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">\n'
        '  <xacro:property name="k" value="${xacro.load_yaml(\'k.yaml\')}"/>\n  <link name="a${len(str(k))}"/>\n</robot>\n')
    (d / "huge.yaml").write_bytes(b"kinematics: {}\n" + b"#" * (2 << 20) + b"\n")
    add("1 --kinematics: a 2 MB file", ["dh", "ur5e", "--kinematics", d / "huge.yaml"],
        message=r"huge\.yaml: 2\.0 MB, more than the 1\.0 MB urdfcal reads as a --kinematics YAML file")
    add("1 xacro load_yaml of a billion-laughs file", ["dh", d / "kin_laughs" / "r.urdf.xacro", "--tool-frame", "a"],
        message=r"load_yaml\('k\.yaml'\) refused: .*anchors and aliases")
    os.symlink("/dev/zero", d / "zero.urdf")
    add("1 URDF: a symlink to /dev/zero", ["dh", d / "zero.urdf", "--tool-frame", "tool0"],
        message=r"zero\.urdf: is a character device; give a regular URDF file")
    add("1 profile: a FIFO", ["dh", _mkfifo(d / "prof.toml"), "--tool-frame", "tool0"],
        message=r"prof\.toml: is a FIFO; give a regular profile file")

    # 2. the growing --out of record (the two-recorder race is test_two_recorders_on_one_out)
    stream = stream_csv(ur5).encode()
    (d / "victim.txt").write_text("precious\n")
    (d / "old.csv").write_text("old rows\n")
    os.link(d / "old.csv", d / "other_name.csv")
    add("2 record --force on a hard link: the other name keeps its content",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "old.csv", "--force"],
        stdin=stream, expect=0, message=r"stream ended: 6 rows", untouched=[d / "other_name.csv"])
    os.symlink(d / "victim.txt", d / "link.csv")
    add("2 record --out a symlink (with --force)",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "link.csv", "--force"],
        stdin=stream, message=r"link\.csv: is a symbolic link", untouched=[d / "victim.txt", d / "link.csv"])

    # 3. units of the stream
    plan = nominal_plan(panda)
    write_csv(d / "plan.csv", plan, panda.joint_names)
    add("3 record: a stream in degrees, with a plan",
        ["record", "panda", "--source", "stdin", "--plan", d / "plan.csv", "--out", d / "deg_plan.csv"],
        stdin=plan_stream(panda, plan, scale=180 / np.pi).encode(), absent=[d / "deg_plan.csv"],
        message=r"stdin line \d+: joint 'panda_joint\d' = .* looks like degrees: send radians")
    add("3 record: a stream in degrees, no plan",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "deg.csv"],
        stdin=stream_csv(ur5, scale=180 / np.pi).encode(), absent=[d / "deg.csv"], message=r"looks like degrees")
    add("3 record: millisecond stamps (20 holds)",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "ms.csv"],
        stdin=stream_csv(ur5, holds=20, time_scale=1000.0).encode(), absent=[d / "ms.csv"],
        message=r"stdin line 2: the time stamps step 10 per sample .*milliseconds\? give time in seconds")
    (d / "ms_stream.csv").write_text(stream_csv(ur5, time_scale=1000.0))
    add("3 import-stream: millisecond stamps",
        ["import-stream", "ur5", "--tool-frame", "tool0", d / "ms_stream.csv", "--out", d / "ms_import.csv"],
        absent=[d / "ms_import.csv"], message=r"ms_stream\.csv:2: the time stamps step 10 per sample")

    # 4. FIFOs
    add("4 assess --data FIFO", ["assess", "ur5", "--tool-frame", "tool0", "--data", _mkfifo(d / "a.fifo")],
        message=r"a\.fifo: is a FIFO; give a regular data file")
    add("4 evaluate --data FIFO", ["evaluate", "ur5", "--tool-frame", "tool0", "--calibrated", d / "cal.urdf",
                                   "--data", _mkfifo(d / "e.fifo")], message=r"e\.fifo: is a FIFO")
    (d / "ur5.urdf").write_text(ur5_urdf())
    add("4 record --plan FIFO", ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--plan",
                                 _mkfifo(d / "p.fifo"), "--out", d / "fifo_out.csv"], stdin=b"",
        absent=[d / "fifo_out.csv"], message=r"p\.fifo: is a FIFO")

    # 5. tracebacks
    (d / "magic.mcap").write_bytes(b"\x89MCAP0\r\n")
    add("5 import-bag: an 8-byte .mcap (its magic only)",
        ["import-bag", "ur5", "--tool-frame", "tool0", d / "magic.mcap", "--out", d / "bag.csv"],
        absent=[d / "bag.csv"], message=r"magic\.mcap: unreadable bag, truncated or damaged\?")
    (d / "self.urdf.xacro").write_text('<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" '
                                       'name="r">\n  <xacro:macro name="m"><xacro:m/></xacro:macro>\n  <xacro:m/>\n'
                                       '  <link name="a"/>\n</robot>\n')
    add("5 xacro: a macro that calls itself", ["dh", d / "self.urdf.xacro", "--tool-frame", "a"],
        message=r"self\.urdf\.xacro: xacro: macros or includes nested too deep")
    (d / "pow.urdf.xacro").write_text('<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" '
                                      'name="r">\n  <link name="a"><inertial><mass value="${9**9**9}"/><inertia ixx="1" '
                                      'ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>\n</robot>\n')
    add("5 xacro: ${9**9**9}", ["dh", d / "pow.urdf.xacro", "--tool-frame", "a"],
        message=r"expression '\$\{9\*\*9\*\*9\}' refused: an integer power of more than 4096 bits")
    from urdfcal.design import simulate

    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=4, orientations=12)
    name = os.fsdecode(b"d\xff.csv")
    write_csv(d / name, s.dataset, ur5.joint_names)
    from urdfcal.fit.calibration import calibrate

    calibrate(ur5, s.dataset).write_urdf(d / "cal.urdf", write_not_better=True)  # for the export and evaluate cases
    add("5 calibrate --html with a non-UTF-8 data file name",
        ["calibrate", "ur5", "--data", d / name, "--out", d / "cal2.urdf", "--html", d / "cal.html",
         "--report-html", d / "rep.html", "--write-not-better"], expect=0, message=r"wrote .*rep\.html", deadline=60.0)

    # 6. record --serve: one port, meshcat's ZMQ port closed
    def ports(proc, out):
        m = re.search(r"live page: http://127\.0\.0\.1:(\d+)/", out)
        if not m:
            return "no live page line"
        for _ in range(30):  # a closed ZMQ socket is unbound by zmq's I/O thread: allow it 3 s
            extra = _listening_ports(proc.pid) - {int(m.group(1))}
            if not extra:
                return ""
            time.sleep(0.1)
        return f"also listening on {sorted(extra)} (ZMQ)"

    add("6 record --serve: listening ports while recording",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "sim", "--plan", d / "ur5_plan.csv", "--serve",
         "--speed", "0.2", "--out", d / "serve.csv"], wait_for="live page:", during=ports, expect=0,
        deadline=40.0)
    write_csv(d / "ur5_plan.csv", nominal_plan(ur5), ur5.joint_names)

    # 7. stream parsing
    head = "time," + ",".join(ur5.joint_names)
    cut = stream.decode().rstrip("\n")[:-3]
    add("7 record stdin: the last line cut inside its number",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "cut.csv"], stdin=cut.encode(),
        message=r"stdin line \d+: the stream ended in the middle of a line")

    def json_stream(position) -> bytes:
        return (json.dumps({"name": ur5.joint_names, "position": position, "stamp": 0.0}) + "\n").encode()

    add("7 record stdin: \"position\": \"123456\"",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "j1.csv"],
        stdin=json_stream("123456"), absent=[d / "j1.csv"], message=r"stdin line 1: 'position' must be a list of numbers")
    add("7 record stdin: true as a position",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "j2.csv"],
        stdin=json_stream([True, 0, 0, 0, 0, 0]), absent=[d / "j2.csv"], message=r"'position' must be a list of numbers")
    twice = (json.dumps({"name": [*ur5.joint_names, ur5.joint_names[0]], "position": [0.0] * 7, "stamp": 0.0})
             + "\n").encode()
    add("7 record stdin: a joint named twice in one message",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "j3.csv"], stdin=twice,
        absent=[d / "j3.csv"], message=r"joint 'shoulder_pan_joint' is named twice in one message")
    add("7 record stdin: an extra text column (documented: ignored)",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "extra.csv"],
        stdin=stream_csv(ur5, extra_column="status").encode(), expect=0, message=r"stream ended: 6 rows")
    add("7 record stdin: a byte-order mark",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "bom.csv"],
        stdin=b"\xef\xbb\xbf" + stream, expect=0, message=r"stream ended: 6 rows")
    nan = (head + "\n0.0," + ",".join(["nan"] * 6) + "\n").encode()
    add("7 record stdin: NaN shown as nan",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "nan.csv"], stdin=nan,
        absent=[d / "nan.csv"], message=r"stdin line 2: joint shoulder_pan_joint is not finite \(nan\)$")

    # 8. leftovers
    add("8 record: a run that captured nothing leaves no --out",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--out", d / "nothing.csv"],
        stdin=(head + "\n" + "\n".join(f"{k * 0.01!r}," + ",".join([repr(0.001 * k)] * 6) for k in range(50))
               + "\n").encode(), expect=0, absent=[d / "nothing.csv"], message=r"stream ended: 0 rows")
    add("8 record --plan: only holds off the plan leave no --out",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "stdin", "--plan", d / "ur5_plan.csv", "--out",
         d / "offplan.csv"], stdin=stream, expect=0, absent=[d / "offplan.csv"], message=r"stream ended: 0 rows")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    taken = busy.getsockname()[1]
    add("8 record --source sim --serve TAKEN_PORT leaves no truth files",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "sim", "--plan", d / "ur5_plan.csv", "--serve",
         str(taken), "--out", d / "port.csv"], message=rf"cannot serve on 127\.0\.0\.1:{taken}",
        absent=[d / "port.csv", d / "port.truth.json", d / "port.true.urdf"], deadline=30.0)
    cases[-1].__dict__["keep_alive"] = busy
    (d / "first.csv").write_text("")  # filled by the case's setup below
    add("8 record --source sim --resume with another --seed",
        ["record", "ur5", "--tool-frame", "tool0", "--source", "sim", "--plan", d / "ur5_plan.csv", "--resume",
         "--seed", "7", "--out", d / "first.csv"], message=r"first\.truth\.json describes another simulated arm "
        r"\(seed 0\): its seed differs", untouched=[d / "first.csv", d / "first.truth.json", d / "first.true.urdf"],
        deadline=30.0)
    cases[-1].__dict__["setup"] = ["record", "ur5", "--tool-frame", "tool0", "--source", "sim", "--plan",
                                   str(d / "ur5_plan.csv"), "--out", str(d / "first.csv"), "--force"]

    # 9. URDF limits and odd files
    text = ur5_urdf()
    first = '<joint name="shoulder_lift_joint"'
    lift = text.index(first)
    limit_at = text.index("<limit", lift)
    limit_end = text.index("/>", limit_at) + 2
    (d / "nolower.urdf").write_text(text[:limit_at] + '<limit effort="150" velocity="3.15"/>' + text[limit_end:])
    add("9 URDF: a revolute <limit> without lower/upper",
        ["simulate", d / "nolower.urdf", "--tool-frame", "tool0", "--out", d / "sim1"], absent=[d / "sim1"],
        message=r"revolute joint 'shoulder_lift_joint': <limit> has no lower or upper")
    (d / "swapped.urdf").write_text(text[:limit_at] + '<limit lower="1.0" upper="-1.0" effort="150" velocity="3.15"/>'
                                    + text[limit_end:])
    add("9 URDF: lower > upper", ["simulate", d / "swapped.urdf", "--tool-frame", "tool0", "--out", d / "sim2"],
        absent=[d / "sim2"], message=r"'shoulder_lift_joint': <limit> lower 1 > upper -1; swap them")
    (d / "nolimit.urdf").write_text(text[:limit_at] + text[limit_end:])
    add("9 URDF: a revolute joint without <limit>", ["dh", d / "nolimit.urdf", "--tool-frame", "tool0"],
        message=r"revolute joint 'shoulder_lift_joint' has no <limit>")
    (d / "xmlns.urdf").write_text(text.replace("<robot ", '<robot xmlns="http://www.ros.org" ', 1))
    add("9 URDF: a default xmlns on <robot> (Pinocchio loads it)", ["dh", d / "xmlns.urdf", "--tool-frame", "tool0"],
        expect=0, message=r"wrist_3_joint")
    add("9 unknown frame 'tool' when 'tool0' exists", ["dh", "ur5", "--tool-frame", "tool"],
        message=r"unknown frame 'tool' .*did you mean 'tool0'")

    # 10. export
    (d / "nominal_ur5.urdf").write_text(text)

    def axis_variant(new_axis: str, file: str) -> Path:
        j = text.index('<joint name="elbow_joint"')
        a = text.index("<axis", j)
        e = text.index("/>", a) + 2
        (d / file).write_text(text[:a] + f'<axis xyz="{new_axis}"/>' + text[e:])
        return d / file

    for label, axis, file in (("turned 90 deg", "1 0 0", "axis90.urdf"), ("reversed", "0 -1 0", "axisrev.urdf"),
                              ("scaled x2", "0 2 0", "axis2.urdf")):
        add(f"10 export: a joint axis {label}",
            ["export", "ur5", "--calibrated", axis_variant(axis, file), "--format", "origins", "--out",
             d / f"o_{file}.yaml"], absent=[d / f"o_{file}.yaml"], message=r"joint 'elbow_joint' has axis")
    (d / "flange.urdf").write_text(text.replace('<origin rpy="-1.57079632679 0 0" xyz="0 0.0823 0"/>',
                                                '<origin rpy="-1.57079632679 0 0" xyz="0 0.0923 0"/>', 1))
    add("10 export: the tool frame moved 10 mm on its joint",
        ["export", "ur5", "--tool-frame", "tool0", "--calibrated", d / "flange.urdf", "--format", "origins", "--out",
         d / "o_flange.yaml"], absent=[d / "o_flange.yaml"], message=r"its tool frame tool0 sits 10\.000 mm")
    add("10 export: a --tcp-frame typo",
        ["export", "ur5", "--calibrated", d / "cal.urdf", "--format", "origins", "--tcp-frame", "tpc", "--out",
         d / "tcp.yaml"], absent=[d / "tcp.yaml"], message=r"--tcp-frame tpc: .* has no TCP link 'tpc'.*did you mean 'tcp'")
    (d / "ur5e_kin.yaml").write_text(UR_KINEMATICS)
    from urdfcal.model.robot import LoadOptions

    (d / "ur5e.urdf").write_text(load_robot("ur5e", options=LoadOptions(ur_kinematics=d / "ur5e_kin.yaml"))
                                 .urdf_xml.decode())
    add("10 export ur5e --kinematics Y --calibrated C (C of that arm)",
        ["export", "ur5e", "--kinematics", d / "ur5e_kin.yaml", "--calibrated", d / "ur5e.urdf", "--format",
         "ur-kinematics", "--out", d / "ur5e_out.yaml"], expect=0, message=r"wrote .*ur5e_out\.yaml")
    return cases


def prepare(case: Case, code_dir: Path, cwd: Path) -> None:
    """A case's own set-up run (e.g. the first part of a resumed recording), with the same code."""
    setup = case.__dict__.get("setup")
    if setup:
        run, _ = run_process(setup, code_dir, cwd, deadline=60.0)
        assert run.code == 0, run.err


def order(cases: list[Case]) -> list[Case]:
    """Cases whose files other cases build (the calibrated URDF) first."""
    return sorted(cases, key=lambda c: 0 if "non-UTF-8" in c.name else 1)
