"""Sub-command ``record``: live, guided recording of a pivot session; also ``simulate --plan``
and ``demo --record`` (called from :mod:`urdfcal.cli.commands`).

The loop: a source's joint states (:mod:`urdfcal.session.live`, or the simulated operator of
:mod:`urdfcal.design.rehearsal`) → :class:`~urdfcal.session.holds.HoldTracker` → one labelled row
per held pose (:class:`~urdfcal.design.capture.Capture`), appended to ``--out`` crash-safe
(:class:`~urdfcal.files.GrowingFile`: created exclusively, locked, replaced only at the first row), one terminal line per event, the live page with
``--serve`` (:mod:`urdfcal.outputs.record_page`).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError, UrdfcalError
from .arguments import (
    add_distance_tolerance_arg,
    add_robot_args,
    add_tolerance_args,
    nonnegative_float,
    nonnegative_int,
    output_file,
    port_number,
    positive_float,
    positive_int,
    robot_options,
)

PUSH_WALL_S = 0.01
"""Samples are handed to the hold detector at least this often [s of wall time] (a live source:
about every sample at 100 Hz, ~0.5 ms each) ..."""

PUSH_STREAM_S = 0.05
"""... or every this much stream time [s] (a stream faster than real time: fewer, larger chunks)."""

HOLDING_CHECK_S = 0.1
"""How often [s of stream] the command looks whether the arm is being held still (the 'hold still' line)."""


def register(sub) -> None:
    """Add ``record`` to an argparse sub-parser collection."""
    p = sub.add_parser("record", help="record a pivot session live: capture each held pose, guided by a plan, "
                                      "and say when the session is good enough")
    add_robot_args(p)
    p.add_argument("--source", required=True,
                   help="stdin (JSON lines {\"name\", \"position\", \"stamp\"} or CSV time,<joint names>), "
                        "franka:HOST (franky-control, read-only) or sim (a simulated arm and operator; needs --plan)")
    p.add_argument("--plan", type=Path, help="pivot CSV from urdfcal plan: the rows to record, which label the captures")
    p.add_argument("--out", required=True, type=output_file, help="pivot CSV the captured rows are appended to")
    p.add_argument("--distance", nargs=3, action="append", default=[], metavar=("A", "B", "METRES"),
                   help="known distance between fixed points A and B, for the live verdict (repeatable)")
    add_distance_tolerance_arg(p)
    p.add_argument("--serve", nargs="?", const=0, default=None, type=port_number, metavar="PORT",
                   help="show the live page on 127.0.0.1 (the view --serve server; on PORT, or the first free port from 7000) "
                        "and keep serving it after the recording until Ctrl-C")
    p.add_argument("--resume", action="store_true", help="continue an --out file a previous run wrote")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--tol-mm", type=positive_float, default=20.0,
                   help="a hold belongs to the planned point whose nominal tip is within this (default 20 mm); without "
                        "a plan, the sequential labelling's tolerance (as import-stream)")
    p.add_argument("--min-hold-s", type=positive_float, default=0.5, help="shortest hold (default 0.5 s)")
    p.add_argument("--max-speed", type=positive_float,
                   help="joint speed below which the arm is held [rad/s] (default: 10x the encoder jitter's, at least 0.002)")
    p.add_argument("--trim-s", type=nonnegative_float, default=0.1, help="time dropped at each end of a hold (default 0.1 s)")
    p.add_argument("--min-poses", type=positive_int, default=4, help="fewest holds per point without a plan (default 4)")
    p.add_argument("--speed", type=nonnegative_float,
                   help="sim: stream seconds per wall second (default: as fast as possible, 1 with --serve)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="sim: random seed (default 0)")
    p.add_argument("--touch-mm", type=positive_float, default=0.1, help="touch noise per axis (sim, verdict; default 0.1 mm)")
    p.add_argument("--encoder-urad", type=nonnegative_float, default=20.0, help="encoder noise (sim, verdict; default 20 urad)")
    p.add_argument("--errors", type=nonnegative_float, default=1.0, help="sim: geometric error scale (default 1)")
    p.add_argument("--move-to-hover", action="store_true",
                   help="franka:HOST with --plan: before each point's first planned pose, franky moves the arm at 10%% "
                        "speed to a hover pose --hover-mm above it, after a yes on the terminal; guide the last "
                        "centimetres by hand (any error or Ctrl-C stops the arm)")
    p.add_argument("--hover-mm", type=positive_float, default=40.0,
                   help="--move-to-hover: how far back along the tool axis the hover pose holds the tip (default 40 mm)")
    add_tolerance_args(p)
    p.set_defaults(func=cmd_record)


def _load_robot(args):
    from ..model.robot import load_robot

    return load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))


def _read_plan(robot, path: Path):
    from ..design.rehearsal import PlanTargets
    from ..session.data import read_session

    ds = read_session(path, robot)
    try:
        return PlanTargets.of(robot, ds)
    except UrdfcalError as exc:
        raise DataError(f"--plan {path}: {' '.join(str(exc).splitlines())}") from None


def _rehearsal(robot, plan_path: Path, args):
    from ..design.rehearsal import rehearse
    from ..session.data import read_session

    plan = read_session(plan_path, robot)
    return rehearse(robot, plan, np.random.default_rng(args.seed), touch_sigma=args.touch_mm * 1e-3,
                    encoder_sigma=args.encoder_urad * 1e-6, error_scale=args.errors)


def _truth_doc(robot, session, args, plan_path: Path) -> dict:
    from ..design import simulate

    return {
        "robot": robot.name, "base_frame": robot.base_frame, "tool_frame": robot.tool_frame,
        "tcp": session.truth.tcp.tolist(),
        "points": {lab: X.tolist() for lab, X in zip(session.dataset.labels, session.points)},
        "distances": [{"a": d.a, "b": d.b, "metres": d.metres} for d in simulate.all_distances(session)],
        "errors": session.truth.errors,
        "noise": {"touch_m": args.touch_mm * 1e-3, "encoder_rad": args.encoder_urad * 1e-6},
        "seed": args.seed, "plan": str(plan_path),
    }


def _true_urdf(robot, session, path: Path, seed: int) -> str | bytes:
    from .. import __version__
    from ..model.urdf_writer import render_model_urdf

    tool = session.truth.model.frames[robot.tool_frame_id].placement.homogeneous
    note = f"urdfcal {__version__} rehearsal: the simulated true robot (seed {seed})"
    return render_model_urdf(robot, session.truth.model, tool, session.truth.tcp, path, provenance=note)


def simulate_plan(robot, args):
    """``simulate --plan``: (session, truth document) of what an operator would record for the plan
    (the hand-written rows of :func:`urdfcal.design.rehearsal.rehearse`)."""
    r = _rehearsal(robot, args.plan, args)
    return r.session, _truth_doc(robot, r.session, args, args.plan)


# --- the output file -------------------------------------------------------------------------

def _header(robot, source: str) -> list[str]:
    source = source.replace("\n", " ").replace(",", " ")
    return [f"# urdfcal record: {robot.name} from {source}", "point," + ",".join(robot.joint_names)]


def _read_back(log, robot) -> list[tuple[str, np.ndarray]]:
    """Rows of a file ``record`` wrote (for ``--resume``: the open, locked file's complete lines)."""
    path, text = log.path, log.old_text
    rows = []
    header = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = next(csv.reader([line]))
        if header is None:
            header = [f.strip() for f in fields]
            want = ["point", *robot.joint_names]
            if header != want:
                raise DataError(f"{path}:{lineno}: header is not 'point,{','.join(robot.joint_names)}' "
                                f"(not a recording of {robot.name}'s chain? give another --out or --force)")
            continue
        try:
            values = np.array([float(v) for v in fields[1:]])
        except ValueError:
            raise DataError(f"{path}:{lineno}: not a row of joint values") from None
        if len(values) != robot.n_joints or not np.all(np.isfinite(values)):
            raise DataError(f"{path}:{lineno}: not a row of {robot.n_joints} finite joint values")
        rows.append((fields[0].strip(), values))
    return rows


def _row_line(label: str, angles: np.ndarray) -> str:
    return f"{label}," + ",".join(repr(float(v)) for v in angles)


def _open_out(args, robot):
    """--out, taken for this run (:class:`~urdfcal.files.GrowingFile`: refused when it exists without
    --resume / --force, is an input or another recorder's; created exclusively and locked)."""
    from ..files import GrowingFile

    if args.resume and args.force:
        raise UrdfcalError("--resume and --force: give one (continue the file, or replace it)")
    inputs = [*robot.source_files, *([args.plan] if args.plan else [])]
    return GrowingFile(args.out, [], inputs, force=args.force, resume=args.resume, what="--out").open()


# --- the loop -------------------------------------------------------------------------------


@dataclass
class _Stats:
    start: float  # wall clock [s]
    off_plan: int = 0
    misseats: int = 0
    stream_s: float = 0.0
    latency: list[float] = field(default_factory=list)  # s, sim source only


class _Printer:
    """One terminal line per event (flushed: a pipe sees them live)."""

    def __init__(self, page=None):
        self.page = page

    def __call__(self, line: str) -> None:
        print(line, flush=True)
        if self.page is not None:
            self.page.event(line)


def _source(args, robot, rehearsal):
    from ..session.live import FrankaSource, TextSource

    spec = args.source
    if spec == "stdin":
        from ..session.live import LAYOUTS
        from ..session.ros_echo import LINE_LAYOUTS  # rostopic echo -p, ros2 topic echo --csv, per-joint columns

        return TextSource(sys.stdin, "stdin", robot.joint_names, layouts=(*LINE_LAYOUTS, *LAYOUTS))
    if spec == "sim":
        from ..design.rehearsal import SimSource

        speed = args.speed if args.speed is not None else (1.0 if args.serve is not None else 0.0)
        return SimSource(rehearsal, robot.joint_names, speed)
    if spec.startswith("franka:") and spec[len("franka:"):]:
        return FrankaSource(spec[len("franka:"):], robot.joint_names)
    raise UrdfcalError(f"--source {spec}: give stdin, sim or franka:HOST")


def cmd_record(args) -> int:
    return record(args)


def record(args, on_page=None, sim_distance: bool = False, source=None, mover=None) -> int:
    """The ``record`` command (``on_page(url)``: called once the live page is served, for tests;
    ``sim_distance``: the sim source's true p0-p1 and p1-p2 distances are the known ones, for the demo;
    ``source``: a source object to read instead of ``--source``'s, e.g. a
    :class:`~urdfcal.session.live.FrankaSource` sharing a connection).

    Every option is checked first (tolerances, a distance in millimetres, one that disagrees with
    the plan's points); then ``--out`` is taken (created exclusively and locked) before anything
    else happens and released at the end: removed if no row was captured; the sim source's truth
    files are staged and published only when ``--out`` holds rows."""
    from ..session.data import check_distance_units
    from .arguments import distance_tolerance, distances_from_args, prior_from_args, with_tolerance

    prior = prior_from_args(args)  # flags first: nothing is read or recorded with a bad one
    robot = _load_robot(args)
    if args.source == "sim" and args.plan is None:
        raise UrdfcalError("--source sim needs --plan (the simulated operator records a plan's rows)")
    if getattr(args, "move_to_hover", False) and (args.plan is None or not args.source.startswith("franka:")):
        raise UrdfcalError("--move-to-hover needs --source franka:HOST and --plan (franky moves the arm to a hover "
                           "pose above each planned point)")
    distances = with_tolerance(distances_from_args(args.distance), distance_tolerance(args))
    check_distance_units(robot, distances)  # a distance in mm for metres is refused before the first pose
    targets = _read_plan(robot, args.plan) if args.plan else None
    if targets is not None:
        _check_planned_distances(targets, distances)
    log = _open_out(args, robot)
    truth: list = []  # the sim source's staged truth files (an OutputPlan)
    try:
        return _record(args, robot, targets, log, truth, on_page, sim_distance, source, prior, distances, mover)
    finally:
        try:
            if log.written:
                for plan in truth:
                    plan.publish()
        finally:
            for plan in truth:
                plan.discard()
            log.close()


def _record(args, robot, targets, log, truth: list, on_page, sim_distance: bool, source, prior, distances,
            mover=None) -> int:
    from ..design.capture import Capture, OffPlan
    from ..design.plan import Noise
    from ..session.holds import HoldTracker
    from ..session.live import ChainReader, UnitCheck

    resumed = log.resumed
    noise = Noise(touch=args.touch_mm * 1e-3, encoder=args.encoder_urad * 1e-6)
    capture = Capture(robot, targets, tol=args.tol_mm * 1e-3, min_poses=args.min_poses, noise=noise, distances=distances,
                      prior=prior)
    rehearsal = None
    if args.source == "sim":  # (a resumed sim recording must be of the same simulated arm, complete or not)
        rehearsal = _write_truth(args, robot, truth)
        if sim_distance:  # the true distances plan --known-distance asks for (p0-p1, p1-p2)
            from ..design.simulate import all_distances

            capture.distances.extend(_chained(all_distances(rehearsal.session)))
    old_rows: list = []
    if resumed:
        old_rows = _read_back(log, robot)
        if log.dropped:
            log.cut_partial_line()
            print(f"{args.out}: dropped a partial last line ({log.dropped} bytes) before continuing")
        for label, values in old_rows:
            capture.add(None, values, label)
        if targets is not None and capture.next_planned() is None:  # nothing left: no stream to wait for
            print(f"{args.out}: the plan is complete ({len(capture.done())} of {targets.n_rows} planned rows "
                  f"captured); nothing left to record")
            print(f"verdict: {_final_judgement(args, capture, distances).line()}")
            print(f"next: {_calibrate_command(args, distances)}")
            return 0
    if rehearsal is not None and capture.done():  # the simulated operator goes on where the file stops
        from ..design.rehearsal import restream

        left = np.array(sorted(set(range(len(rehearsal.held))) - capture.done()), dtype=int)
        rehearsal = restream(rehearsal, left, np.random.default_rng(args.seed + 1), encoder_sigma=args.encoder_urad * 1e-6)
    source = source if source is not None else _source(args, robot, rehearsal)
    source_name = getattr(source, "name", args.source)
    if getattr(args, "move_to_hover", False) and mover is None:
        mover = _hover_mover(args, robot, targets, source)
    log.header = _header(robot, source_name)
    # with --force an existing file is replaced by the first captured row (a rename), not before:
    # a run that fails or captures nothing leaves it as it was
    page = None
    if args.serve is not None:
        from ..outputs.record_page import LivePage

        page = LivePage(robot, targets)
    say = _Printer(page)
    total = targets.n_rows if targets is not None else None
    say(f"recording {robot.name} ({', '.join(robot.joint_names)}) from {source_name} -> {args.out}"
        + (f"; plan {args.plan}: {total} rows on {len(targets.names)} points" if targets is not None else "")
        + (f"; resumed with {len(old_rows)} rows" if resumed else "") + "; Ctrl-C to stop")
    if page is not None:
        page.start(args.serve or None)
        assert page.server is not None, "started"
        page.server.close_zmq()  # as view --serve: the page polls /status, no local process may send scene commands
        say(f"live page: {page.url}")
        if on_page is not None:
            on_page(page.url)
    if resumed and capture.rows:
        _after_row(capture, say, page, quiet=True)
    _announce_next(capture, say, page, mover)
    reader = ChainReader(robot.joint_names, source_name)
    lower, upper = robot.joint_limits()
    units = UnitCheck(robot.joint_names, robot.prismatic, lower, upper, source=source_name)
    tracker = HoldTracker(robot.n_joints, min_hold_s=args.min_hold_s, max_speed=args.max_speed, trim_s=args.trim_s)
    stats = _Stats(time.perf_counter())
    pending_t: list[float] = []
    pending_q: list[np.ndarray] = []
    last_push = time.perf_counter()
    next_check = 0.0
    announced_hold = False
    interrupted = False
    complete = False

    def handle(new_holds):
        nonlocal announced_hold, complete
        for hold in new_holds:
            announced_hold = False
            item = capture.add(hold)
            held = f"held {hold.end - hold.start + 2 * args.trim_s:.1f} s"
            if isinstance(item, OffPlan):
                stats.off_plan += 1
                log.note([f"# off plan: hold {hold.start:.2f}-{hold.end:.2f} s, {item.distance * 1e3:.1f} mm from "
                            f"{item.nearest}: not a row"])
                say(f"  off plan ({held}): the tip is {item.distance * 1e3:.0f} mm from {item.nearest}, the nearest "
                    f"planned point (tolerance {args.tol_mm:g} mm): not captured; seat the tip on a planned point")
                continue
            where = (f"{targets.describe(item.planned)} (planned row {item.planned + 1}, tip "
                     f"{item.distance * 1e3:.1f} mm from it)" if targets is not None and item.planned >= 0 else item.label)
            log.append([f"# {item.label}" + (f" planned row {item.planned + 1}" if item.planned >= 0 else "")
                        + f" hold {hold.start:.2f}-{hold.end:.2f} s", _row_line(item.label, item.angles)])
            if rehearsal is not None and item.planned >= 0 and np.isfinite(rehearsal.holds[item.planned, 1]):
                first = int(np.searchsorted(rehearsal.times, rehearsal.holds[item.planned, 1], side="right"))
                stats.latency.append(time.perf_counter() - source.emitted[first])  # wall s since the hold ended
            if page is not None:
                page.captured(item.label, item.angles)
            say(f"captured {where} ({held})")
            if item.misseat:
                stats.misseats += 1
                say(f"  MIS-SEAT? {item.label}: {item.misseat}")
            _after_row(capture, say, page)
            if targets is not None and capture.next_planned() is None and not complete:
                complete = True
                say(f"plan complete: {len(capture.done())} of {total} planned rows captured")
            elif not complete:
                _announce_next(capture, say, page, mover)

    try:
        try:
            for msg in source.messages():
                sample = reader.convert(msg)
                if sample is None:
                    continue
                t, q = sample
                units.sample(t, q, msg.where)  # degrees, ms stamps: refused before any sample is used
                pending_t.append(t)
                pending_q.append(q)
                now = time.perf_counter()
                if units.passed and (now - last_push >= PUSH_WALL_S or pending_t[-1] - pending_t[0] >= PUSH_STREAM_S):
                    handle(tracker.push(np.array(pending_t), np.array(pending_q)))
                    stats.stream_s = t - reader.first
                    if page is not None:
                        page.live(q)
                    pending_t, pending_q, last_push = [], [], now
                    if t >= next_check and not complete:
                        next_check = t + HOLDING_CHECK_S
                        if not announced_hold and tracker.still_for() >= args.min_hold_s:
                            announced_hold = True
                            say("  hold still …")
                if complete and page is None and targets is not None and args.source != "stdin":
                    break  # a live source never ends: every planned row is in
            units.finish()
            if pending_t:
                handle(tracker.push(np.array(pending_t), np.array(pending_q)))
            handle(tracker.finish())
            reader.fail_if_unused()
        except KeyboardInterrupt:
            interrupted = True
        except DataError:
            _finish_file(args, capture, robot, source_name, log)
            raise
        _finish_file(args, capture, robot, source_name, log)
        hint = []
        if not capture.distances and rehearsal is not None:  # the sim's known distance, as printed at the start
            from ..design.simulate import all_distances

            hint = _chained(all_distances(rehearsal.session))
        _summary(capture, stats, say, args, interrupted, capture.distances, hint)
        if page is not None and not interrupted:
            say(f"serving the live page at {page.url} until Ctrl-C")
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
    finally:
        log.close()
        if page is not None:
            page.stop()
    return 0


TRUTH_KEYS = ("seed", "errors", "noise", "tcp", "points")
"""What a resumed sim recording must share with the first part's truth file (the same simulated arm)."""


def _write_truth(args, robot, staged: list):
    """The sim source's rehearsal, with its truth staged beside --out (``<out>.truth.json``,
    ``<out>.true.urdf``; appended to ``staged``, published by :func:`record` once --out holds
    rows) and the known distance to pass printed. With --resume, the first part's truth file
    must describe the same simulated arm (seed, errors, noise), and is kept."""
    from ..files import OutputPlan, read_input_text

    r = _rehearsal(robot, args.plan, args)
    doc = _truth_doc(robot, r.session, args, args.plan)
    truth_json, true_urdf = args.out.with_suffix(".truth.json"), args.out.with_suffix(".true.urdf")
    old = None
    if args.resume and truth_json.exists():
        try:
            old = json.loads(read_input_text(truth_json, "truth", DataError))
        except json.JSONDecodeError:
            raise DataError(f"{truth_json}: not the truth file record --source sim wrote (not JSON)") from None
        new = json.loads(json.dumps(doc))
        differ = [k for k in TRUTH_KEYS if not isinstance(old, dict) or old.get(k) != new.get(k)]
        if differ:
            was = f" (seed {old.get('seed')!r})" if isinstance(old, dict) and "seed" in old else ""
            raise UrdfcalError(f"--resume: {truth_json} describes another simulated arm{was}: its {differ[0]} differs; "
                               "give the first part's --seed, --errors, --touch-mm and --encoder-urad")
    if old is None:
        plan = OutputPlan([*robot.source_files, args.plan], force=args.force or args.resume)
        staged.append(plan)
        plan.file(truth_json, "--out")
        plan.file(true_urdf, "--out")
        plan.stage(truth_json, json.dumps(doc, indent=2) + "\n")
        plan.stage(true_urdf, _true_urdf(robot, r.session, true_urdf, args.seed))
    print(f"sim: a simulated true {robot.name} (seed {args.seed}); truth in {truth_json} and {true_urdf}")
    from ..design.simulate import all_distances

    chained = _chained(all_distances(r.session))
    if chained:
        print("known distance(s) to pass, as a tape would give them: "
              + " ".join(f"--distance {d.a} {d.b} {d.metres!r}" for d in chained))
    return r


def _chained(distances: list) -> list:
    """The pairs ``plan --known-distance`` asks to measure: p0-p1 and, with three or more points,
    p1-p2 (two distances check each other); the first pair when the labels are not p0, p1, ...."""
    by_pair = {(d.a, d.b): d for d in distances}
    chained = [by_pair[(f"p{k}", f"p{k + 1}")] for k in range(2) if (f"p{k}", f"p{k + 1}") in by_pair]
    return chained or distances[:1]


def _finish_file(args, capture, robot, source_name, log) -> None:
    """Without a plan: rewrite --out with the labelling of the whole recording, if it changed a label."""
    final = capture.final_labels()
    if capture.targets is not None or final == [c.label for c in capture.rows] or not log.written:
        return
    lines: list[str] = []
    for label, c in zip(final, capture.rows):
        if c.hold is not None:
            lines.append(f"# {label} hold {c.hold.start:.2f}-{c.hold.end:.2f} s")
        lines.append(_row_line(label, c.angles))
    log.replace_all(lines)
    capture.rows[:] = [type(c)(lab, c.planned, c.angles, c.hold, c.distance, c.misseat) for lab, c in zip(final, capture.rows)]


def _announce_next(capture, say, page, mover=None) -> None:
    r = capture.next_planned()
    if r is None:
        return
    t = capture.targets
    say(f"next: {t.describe(r)} (planned row {r + 1} of {t.n_rows}) — move there and hold still")
    if page is not None:
        page.next_pose(r)
    label = t.labels[r]
    if mover is not None and not any(c.label == label for c in capture.rows):
        mover(label, say)


class _Hover:
    """``--move-to-hover``: moves the arm once to each point's hover pose, before its first row
    (``mover``: a :class:`urdfcal.session.franka_motion.HoverMover`; ``hovers`` by label)."""

    def __init__(self, mover, hovers: dict):
        self.mover, self.hovers = mover, hovers
        self.done: set[str] = set()

    def __call__(self, label: str, say) -> None:
        if label in self.done:
            return
        self.done.add(label)
        hover = self.hovers.get(label)
        if hover is None or hover.angles is None:
            say(f"  no hover pose above {label} within the joint limits: guide the arm there by hand")
            return
        if self.mover.move_to(hover.angles, f"{label} ({hover.height * 1e3:.0f} mm above it)"):
            say(f"  at the hover pose above {label}: guide the tip the last {hover.height * 1e3:.0f} mm by hand")
        else:
            say(f"  not moved: guide the arm to {label} by hand")


def _hover_mover(args, robot, targets, source):
    """The ``--move-to-hover`` helper for a franka source with a plan (one line otherwise)."""
    from ..design.pendant import hover_poses
    from ..session.franka_motion import HoverMover

    hovers = hover_poses(robot, targets.angles, list(targets.labels), targets.points, targets.tcp, args.hover_mm * 1e-3)
    lo, hi = robot.joint_limits()
    return _Hover(HoverMover(source.robot, lo, hi, confirm=_ask_terminal, name=source.name), {h.label: h for h in hovers})


def _ask_terminal(question: str) -> bool:
    """yes/no on the terminal; no terminal (a pipe, CI) answers no: nothing moves unasked."""
    if not sys.stdin.isatty():
        print(f"{question}no (no terminal to confirm on)", flush=True)
        return False
    try:
        return input(question).strip().lower() in ("y", "yes")
    except EOFError:
        return False


def _after_row(capture, say, page, quiet: bool = False) -> None:
    """The word the rows so far would get from calibrate (the one judge), after each captured row."""
    was_good = capture.last is not None and capture.last.word == "GOOD"
    judged = capture.judge()
    k = len(capture.rows)
    total = capture.targets.n_rows if capture.targets is not None else None
    progress = f"{len(capture.done())}/{total}" if total else f"{k} rows"
    if judged is None:
        say(f"  [{progress}] verdict so far: not yet (calibrate needs two points with three orientations each)")
    else:
        say(f"  [{progress}] verdict so far: {judged.line()}")
        if judged.word == "GOOD" and not was_good and not quiet:
            rest = ("; the plan is not complete: go on" if capture.targets is not None and capture.next_planned() is not None
                    else "")
            say(f"the rows so far are GOOD{rest}")
    if page is not None:
        nominal = judged.result.quality.nominal_workspace_rms if judged is not None and judged.result else None
        page.progress(len(capture.done()) if total else k, total, judged.line() if judged else "not yet",
                      capture.history, nominal)


def _check_planned_distances(targets, distances) -> None:
    """A known distance between two planned points, against the plan's own distance between them
    (the nominal model's): a unit or label mistake is refused before the first pose."""
    from ..fit.checks import distance_at_nominal

    names = list(targets.names)
    for d in distances:
        if d.a in names and d.b in names:
            nominal = float(np.linalg.norm(targets.points[names.index(d.a)] - targets.points[names.index(d.b)]))
            reason = distance_at_nominal(d.a, d.b, d.metres, nominal)
            if reason is not None:
                raise DataError(f"{d.origin}: {reason} (the plan's points are {nominal:.4f} m apart)")


def _summary(capture, stats, say, args, interrupted: bool, distances, hint=()) -> None:
    """The recording's last lines: what was captured, calibrate's verdict on the CSV as written, and
    the calibrate command that gives it (every option given); ``hint``: distances to measure."""
    ds_rows = len(capture.rows)
    points = sorted({c.label for c in capture.rows})
    wall = time.perf_counter() - stats.start
    how = "stopped (Ctrl-C)" if interrupted else "stream ended"
    say(f"{how}: {ds_rows} rows on {len(points)} points in {args.out} ({stats.stream_s:.1f} s of stream, "
        f"{wall:.1f} s wall); {stats.misseats} flagged as mis-seats, {stats.off_plan} holds off plan")
    if stats.latency:
        lat = np.array(stats.latency)
        say(f"  capture latency after the hold ended: median {np.median(lat):.3f} s, max {lat.max():.3f} s (wall)")
    if capture.targets is not None:
        left = capture.targets.n_rows - len(capture.done())
        missing = sorted(set(capture.targets.names) - set(points))
        if left:
            say(f"  {left} planned rows not captured yet" + (f" (point(s) {', '.join(missing)} not touched at all)"
                                                             if missing else "") + ": run again with --resume to continue")
    used = [d for d in distances if d.a in points and d.b in points]
    for d in distances:
        if d not in used:
            say(f"  known distance {d.a}-{d.b} not used: its points are not both recorded")
    if ds_rows and args.out.exists():
        say(f"verdict: {_final_judgement(args, capture, used).line()}")
    say(f"next: {_calibrate_command(args, used)}")
    if hint:
        say("  with the known distance(s) measured (sim: the true ones): add "
            + " ".join(f"--distance {d.a} {d.b} {d.metres!r}" for d in hint))
    elif not used:
        say("  measure a distance between two points (e.g. p0-p1) and add --distance A B METRES for an absolute scale")


def _final_judgement(args, capture, distances):
    """calibrate's verdict on the CSV as written (read back as calibrate reads it: the same word)."""
    from ..fit.judge import judge_session
    from ..session.data import read_session

    ds = read_session(args.out, capture.robot, distances=distances)
    return judge_session(capture.robot, ds, capture.prior, data_errors_refuse=True)


def _calibrate_command(args, distances) -> str:
    """The calibrate command that judges this recording as record did: every robot-loading and
    tolerance option the user gave, and the known distances."""
    import shlex

    from .arguments import TOLERANCE_FLAGS

    words = ["urdfcal", "calibrate", args.robot]
    for flag, name in (("--base-frame", "base_frame"), ("--tool-frame", "tool_frame"), ("--kinematics", "kinematics")):
        if getattr(args, name, None) is not None:
            words += [flag, str(getattr(args, name))]
    for flag, name in (("--package-dir", "package_dir"), ("--xacro-arg", "xacro_arg")):
        for value in getattr(args, name, []) or []:
            words += [flag, value]
    words += ["--data", str(args.out)]
    for d in distances:
        words += ["--distance", d.a, d.b, repr(d.metres)]
    if getattr(args, "distance_tolerance_mm", None) is not None:
        words += ["--distance-tolerance-mm", f"{args.distance_tolerance_mm:g}"]
    for flag, _, _, _ in TOLERANCE_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value is not None:
            words += [flag, f"{value:g}"]
    return shlex.join([*words, "--out", "calibrated.urdf"])


DEMO_TCP = (0.0, 0.0, 0.1)
"""m, tool frame: the pointer of ``demo --record``."""


def demo_record(args) -> int:
    """``demo --record``: plan a 3 x 8 session, record it from the sim source, calibrate the
    recording with the true p0-p1 and p1-p2 distances and compare it with the truth (held-out error)."""
    import argparse
    import tempfile

    from ..design import simulate
    from ..design.plan import PlanRequest, plan_session
    from ..files import OutputPlan
    from ..fit.calibration import calibrate
    from ..session.data import read_session, write_csv

    robot = _load_robot(args)
    folder = args.out or Path(tempfile.mkdtemp(prefix="urdfcal-demo-record-"))
    plan_path, out = folder / "plan.csv", folder / "recorded.csv"
    with OutputPlan(list(robot.source_files), force=args.force) as files:
        files.folder(folder, "--out")
        files.file(plan_path, "--out")
        t0 = time.perf_counter()
        req = PlanRequest(tcp=np.array(DEMO_TCP), orientations=8, n_points=3, known_distance=True)
        planned = plan_session(robot, req, np.random.default_rng(args.seed))
        files.stage_with(plan_path, lambda tmp: write_csv(tmp, planned.dataset(), robot.joint_names))
        files.publish()
    print(f"planned {len(planned.angles)} rows on {len(planned.points)} points for {robot.name} "
          f"in {time.perf_counter() - t0:.1f} s -> {plan_path} (pointer tip {DEMO_TCP} m in {robot.tool_frame})")
    rec = argparse.Namespace(**vars(args))
    rec.__dict__.update(source="sim", plan=plan_path, out=out, distance=[], serve=None, resume=False, tol_mm=20.0,
                        min_hold_s=0.5, max_speed=None, trim_s=0.1, min_poses=4, speed=None, allow_mesh_dir=[])
    if out.exists() and args.force:
        out.unlink()
    record(rec, sim_distance=True)
    truth_doc = json.loads(out.with_suffix(".truth.json").read_text(encoding="utf-8"))
    from ..session.data import Distance

    chosen = _chained([Distance(d["a"], d["b"], d["metres"]) for d in truth_doc["distances"]])
    ds = read_session(out, robot, distances=chosen)
    r = _rehearsal(robot, plan_path, rec)
    result = calibrate(robot, ds)
    rng = np.random.default_rng(12345)
    nominal = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.chain.params,
                                                              result.model.tcp_nominal), r.session.truth, rng)
    rng = np.random.default_rng(12345)
    calibrated = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp),
                                         r.session.truth, rng)
    print(f"calibrated the recording ({ds.n_samples} rows, known distance(s) {', '.join(f'{d.a}-{d.b}' for d in chosen)}): "
          f"{result.quality.verdict()}")
    print("held-out tool-tip error against the truth (500 random configurations, base aligned):")
    print(f"  nominal    RMS {nominal['rms'] * 1e3:8.4f} mm   max {nominal['max'] * 1e3:8.4f} mm")
    print(f"  calibrated RMS {calibrated['rms'] * 1e3:8.4f} mm   max {calibrated['max'] * 1e3:8.4f} mm")
    print(f"files in {folder}: plan.csv, recorded.csv, recorded.truth.json, recorded.true.urdf")
    return 0
