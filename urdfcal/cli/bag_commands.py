"""Sub-commands ``import-bag`` and ``import-stream``: a joint-state recording → a labelled pivot CSV.

Reads the recording (:mod:`urdfcal.session.bags`), finds the held poses and their points
(:mod:`urdfcal.session.holds`), writes the CSV through an :class:`~urdfcal.files.OutputPlan` and prints
a review. The CSV is plain ``calibrate`` input; each row is preceded by a comment line with the
hold's time span, and left-out holds are listed as comments.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError

ORDERS = ("sequential", "any")


def register(sub) -> None:
    """Add ``import-bag`` and ``import-stream`` to an argparse sub-parser collection."""
    from .arguments import add_robot_args

    p = sub.add_parser("import-bag", help="find the held poses and points in a ROS joint-state bag, write a pivot CSV")
    add_robot_args(p, html=False)
    p.add_argument("bag", type=Path, help="ROS 1 .bag file, or ROS 2 bag folder / .mcap / .db3 file")
    p.add_argument("--topic", default="/joint_states", help="sensor_msgs/JointState topic (default /joint_states)")
    _add_import_args(p)
    p.set_defaults(func=cmd_import_bag)

    p = sub.add_parser("import-stream", help="the same for a joint stream CSV (header time,<joint names>), "
                       "'rostopic echo -p' or 'ros2 topic echo --csv' output of /joint_states")
    add_robot_args(p, html=False)
    p.add_argument("stream", type=Path, help="CSV: time [s],<joint names> (extra columns ignored)")
    _add_import_args(p)
    p.set_defaults(func=cmd_import_stream)


def _add_import_args(p) -> None:
    from .arguments import output_file
    from .commands import nonnegative_float, positive_float, positive_int

    p.add_argument("--out", required=True, type=output_file, help="pivot CSV to write")
    p.add_argument("--min-hold-s", type=positive_float, default=0.5, help="shortest hold (default 0.5 s)")
    p.add_argument("--max-speed", type=positive_float,
                   help="joint speed below which the arm is held [rad/s] (default: 10x the encoder jitter's, at least 0.002)")
    p.add_argument("--trim-s", type=nonnegative_float, default=0.1, help="time dropped at each end of a hold (default 0.1 s)")
    p.add_argument("--order", choices=ORDERS, default="sequential",
                   help="sequential: points visited one after another (default); any: search for the TCP "
                        "(or give --tcp)")
    p.add_argument("--tcp", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="rough tool tip in the tool frame [m] (a CAD guess within a few cm): cluster the tips, any order")
    p.add_argument("--tol-mm", type=positive_float, default=20.0,
                   help="largest distance of a hold's nominal tip from its point's own pivot fit (default 20 mm; "
                        "points must lie farther apart than about 3x this)")
    p.add_argument("--min-poses", type=positive_int, default=4, help="fewest holds per point (default 4)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the --order any search (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")


def cmd_import_bag(args) -> int:
    from ..session.bags import read_bag

    inputs = sorted(p for p in args.bag.rglob("*") if p.is_file()) if args.bag.is_dir() else [args.bag]
    return _import(args, inputs, lambda names: read_bag(args.bag, args.topic, names), f"messages on {args.topic}")


def cmd_import_stream(args) -> int:
    from ..session.bags import read_stream_csv
    from ..session.ros_echo import read_echo  # ROS 1 / ROS 2 echo files, per-joint columns; else None

    return _import(args, [args.stream], lambda names: read_echo(args.stream, names) or read_stream_csv(args.stream, names),
                   "rows")


def _import(args, recording_files, read, what: str) -> int:
    from ..files import OutputPlan
    from ..model.robot import load_robot
    from .arguments import robot_options

    robot = load_robot(args.robot, args.base_frame, args.tool_frame, robot_options(args))
    if args.min_poses < 3:
        raise DataError(f"--min-poses {args.min_poses}: a point needs at least 3 holds for a pivot fit")
    with OutputPlan([*robot.source_files, *recording_files], force=args.force) as plan:
        plan.file(args.out, "--out")
        stream = read(robot.joint_names)
        found, labels = _find(robot, stream, args)
        plan.stage(args.out, _csv_text(robot.joint_names, stream, found.holds, labels))
        plan.publish()
    for line in _review(stream, found, labels, what):
        print(line)
    print(f"wrote {args.out}: {int((labels.group >= 0).sum())} poses on {labels.n_points} points")
    return 0


def _find(robot, stream, args):
    """Holds and labels of a stream, with the command's options; errors when nothing usable."""
    from ..model import dh
    from ..session import holds

    found = holds.find_holds(stream.times, stream.values, stream.velocities, min_hold_s=args.min_hold_s,
                             max_speed=args.max_speed, trim_s=args.trim_s)
    where = f"{stream.source}"
    if len(found.holds) < args.min_poses:
        raise DataError(f"{where}: {len(found.holds)} held pose(s) found (speed threshold {found.max_speed:.4g} rad/s, "
                        f"at least {args.min_hold_s:g} s); hold each pose still longer, or raise --max-speed")
    chain = dh.chain_from_robot(robot)
    T = dh.forward_kinematics(chain, chain.params, np.array([h.angles for h in found.holds]))
    tol = args.tol_mm * 1e-3
    if args.tcp is not None:
        tcp = np.array(args.tcp, dtype=float)
        if not np.all(np.isfinite(tcp)):
            raise DataError(f"--tcp {' '.join(map(str, args.tcp))}: not finite")
        labels = holds.label_by_tcp(T, tcp, tol=tol, min_poses=args.min_poses)
    elif args.order == "any":
        labels = holds.label_by_search(T, np.random.default_rng(args.seed), tol=tol, min_poses=args.min_poses)
    else:
        labels = holds.label_sequential(T, tol=tol, min_poses=args.min_poses)
    if labels.n_points == 0:
        hint = ("if the points were visited out of order, use --order any or a rough --tcp X Y Z; else check --tol-mm"
                if args.tcp is None and args.order == "sequential" else "check --tcp and --tol-mm")
        raise DataError(f"{where}: {len(found.holds)} holds found, but no {args.min_poses} of them touch one point "
                        f"within {args.tol_mm:g} mm ({hint})")
    return found, labels


def _span(stream, hold) -> str:
    return f"{hold.start:.2f}-{hold.end:.2f} s (stamp {stream.t0 + hold.start:.3f}-{stream.t0 + hold.end:.3f})"


def _csv_text(joint_names, stream, hold_list, labels) -> str:
    """The pivot CSV: header, then per kept hold a time-span comment and its row (time order);
    left-out holds as comments at the end."""
    source = str(stream.source).replace("\n", " ").replace("\r", " ").replace(",", " ")  # a comment, never a sample
    lines = ["# urdfcal import from " + source, "point," + ",".join(joint_names)]
    for hold, g in zip(hold_list, labels.group):
        if g < 0:
            continue
        lines.append(f"# p{g} hold {_span(stream, hold)}")
        lines.append(f"p{g}," + ",".join(repr(float(v)) for v in hold.angles))
    for hold, g, reason in zip(hold_list, labels.group, labels.reasons):
        if g < 0:
            lines.append(f"# left out: hold {_span(stream, hold)}: {reason}")
    return "\n".join(lines) + "\n"


def _review(stream, found, labels, what: str) -> list[str]:
    duration = float(stream.times[-1]) if len(stream.times) else 0.0
    rate = (len(stream.times) - 1) / duration if duration > 0 else 0.0
    out = [f"read {stream.messages} {what} ({duration:.1f} s, {rate:.0f} Hz) from {stream.source}",
           f"holds: {len(found.holds)} (speed threshold {found.max_speed:.4g} rad/s; jitter {found.jitter * 1e6:.1f} urad)",
           f"nominal TCP of the pivot fit: {' '.join(f'{v:.4f}' for v in labels.tcp)} m",
           f"{'point':<6} {'poses':>5} {'scatter mm':>10}  first-last hold [s]"]
    for g in range(labels.n_points):
        members = [h for h, lab in zip(found.holds, labels.group) if lab == g]
        out.append(f"p{g:<5} {len(members):5d} {labels.scatter[g] * 1e3:10.3f}  {members[0].start:.2f}-{members[-1].end:.2f}")
    left = [(h, r, d) for h, lab, r, d in zip(found.holds, labels.group, labels.reasons, labels.distance) if lab < 0]
    if left:
        out.append(f"left out ({len(left)}):")
        for hold, reason, dist in left:
            near = f"; nearest point {dist * 1e3:.1f} mm" if np.isfinite(dist) else ""
            out.append(f"  hold {_span(stream, hold)}: {reason}{near}")
    return out
