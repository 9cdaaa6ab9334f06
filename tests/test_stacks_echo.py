"""ROS echo files read as they come (issue 32 item 3): ``rostopic echo -p``, ``ros2 topic echo
--csv`` and per-joint position/velocity/effort CSVs of a simulated UR5 pivot recording.

The files are written here the way those tools write them: ROS 1 rostopic's plot format (one
header from the first message, ``%time`` and stamps in integer nanoseconds, arrays flattened as
``field.name0…``), ROS 2 ``rosidl_runtime_py.message_to_csv`` (no header; the fields of the
JointState flattened in order, an empty array one empty cell, ``--include-message-info``'s numbers
in front). The publisher changes its joint order, and carries a gripper joint. Ground truth: the
simulated held poses (urdfcal.design.recording), found each exactly once.
"""

from __future__ import annotations

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import recording, simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import read_csv

GRIPPER = "robotiq_finger_joint"
JITTER = 20e-6
T0_NS = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def robot():
    return load_robot("ur5")


class Recording:
    def __init__(self, robot, seed=21):
        rng = np.random.default_rng(seed)
        self.session = simulate.simulate_session(robot, rng, points=3, orientations=6)
        self.angles = self.session.dataset.angles
        self.rec = recording.simulate_recording(self.angles, rng, rate_hz=50.0, move_speed=1.0, jitter=JITTER,
                                                glitches=0, pauses=0, extra=1)
        self.names = robot.joint_names + [GRIPPER]
        m = len(self.names)
        perms = np.array([rng.permutation(m) for _ in range(3)])
        self.orders = perms[(np.arange(len(self.rec.times)) // 301) % 3]
        self.ns = T0_NS + np.round(self.rec.times * 1e9).astype(np.int64)

    def messages(self):
        """(stamp ns, names, positions, velocities) per message, in the publisher's order."""
        for k, ns in enumerate(self.ns.tolist()):
            o = self.orders[k]
            yield ns, [self.names[i] for i in o], self.rec.values[k][o], self.rec.velocities[k][o]


@pytest.fixture(scope="module")
def rec(robot):
    return Recording(robot)


def write_ros1(path, rec, velocities=True):
    """rostopic echo -p: the header of the first message, then one row per message."""
    with open(path, "w") as f:
        for k, (ns, names, pos, vel) in enumerate(rec.messages()):
            m = len(names)
            if k == 0:
                cols = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id"]
                cols += [f"field.name{i}" for i in range(m)] + [f"field.position{i}" for i in range(m)]
                if velocities:
                    cols += [f"field.velocity{i}" for i in range(m)]
                f.write(",".join(cols) + "\n")
            cells = [str(ns + 1_500_000), str(k), str(ns), ""] + names + [str(float(v)) for v in pos]
            if velocities:
                cells += [str(float(v)) for v in vel]
            f.write(",".join(cells) + "\n")


def message_to_csv_row(sec, nanosec, frame_id, names, pos, vel, eff) -> str:
    """rosidl_runtime_py.message_to_csv of a JointState: fields in order, each array's items
    joined by ',' (an empty array: an empty string), the whole joined by ','."""
    fields = [str(sec), str(nanosec), frame_id, ",".join(names), ",".join(str(float(v)) for v in pos),
              ",".join(str(float(v)) for v in vel), ",".join(str(float(v)) for v in eff)]
    return ",".join(fields)


def write_ros2(path, rec, frame_id="", velocities=True, info=False):
    with open(path, "w") as f:
        for k, (ns, names, pos, vel) in enumerate(rec.messages()):
            row = message_to_csv_row(ns // 10**9, ns % 10**9, frame_id, names, pos, vel if velocities else [], [])
            if info:  # --include-message-info: source and received timestamps (and sequence numbers) in front
                row = f"{ns},{ns + 2_000_000},{k},{k}," + row
            f.write(row + "\n")


def write_columns(path, rec, suffix="_position"):
    names = rec.names
    with open(path, "w") as f:
        f.write(",".join(["time"] + [n + suffix for n in names] + [n + "_velocity" for n in names]
                         + [n + "_effort" for n in names]) + "\n")
        for t, pos, vel in zip(rec.rec.times, rec.rec.values, rec.rec.velocities):
            f.write(",".join([repr(100.0 + float(t))] + [repr(float(v)) for v in pos] + [repr(float(v)) for v in vel]
                             + ["0.0"] * len(names)) + "\n")


def check_poses(robot, rec, csv_path):
    ds = read_csv(csv_path, robot.joint_names)
    dist = np.abs(ds.angles[:, None, :] - rec.angles[None]).max(axis=2)
    match = dist.argmin(axis=1)
    assert dist[np.arange(len(match)), match].max() < 5 * JITTER
    assert sorted(match.tolist()) == list(range(len(rec.angles)))  # each held pose once
    return ds


WRITERS = {
    "ros1": lambda p, r: write_ros1(p, r),
    "ros1-no-velocity": lambda p, r: write_ros1(p, r, velocities=False),
    "ros2": lambda p, r: write_ros2(p, r),
    "ros2-frame-id": lambda p, r: write_ros2(p, r, frame_id="base_link", velocities=False),
    "ros2-numeric-frame-id": lambda p, r: write_ros2(p, r, frame_id="0"),
    "ros2-message-info": lambda p, r: write_ros2(p, r, info=True),
    "columns-position": lambda p, r: write_columns(p, r, "_position"),
    "columns-plain": lambda p, r: write_columns(p, r, ""),
}


@pytest.mark.parametrize("kind", list(WRITERS))
def test_echo_layouts_import(kind, robot, rec, tmp_path, capsys):
    path = tmp_path / "js.csv"
    WRITERS[kind](path, rec)
    out = tmp_path / "session.csv"
    rc = main(["import-stream", "ur5", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    check_poses(robot, rec, out)


def test_echo_stream_values_and_times(robot, rec, tmp_path):
    """The stream read is the recording itself: times to the nanosecond, values in chain order."""
    from urdfcal.session.ros_echo import read_echo

    for kind in ("ros1", "ros2", "columns-position"):
        path = tmp_path / f"{kind}.csv"
        WRITERS[kind](path, rec)
        s = read_echo(path, robot.joint_names)
        assert s is not None and len(s.times) == len(rec.rec.times)
        n = robot.n_joints
        assert np.array_equal(s.values, rec.rec.values[:, :n])
        assert np.abs(s.times - (rec.rec.times - rec.rec.times[0])).max() < 2e-9
        assert s.velocities is not None and np.array_equal(s.velocities, rec.rec.velocities[:, :n])


def test_plain_stream_is_not_an_echo(robot, tmp_path):
    from urdfcal.session.ros_echo import read_echo

    path = tmp_path / "s.csv"
    path.write_text("time," + ",".join(robot.joint_names) + "\n0.0" + ",0.1" * 6 + "\n")
    assert read_echo(path, robot.joint_names) is None


def _edit_ros2(rec, tmp_path, change):
    path = tmp_path / "js.csv"
    write_ros2(path, rec)
    lines = path.read_text().splitlines()
    lines[40] = change(lines[40])
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("change, says", [
    (lambda line: line.replace("elbow_joint", "elbow_joint_x"), "elbow_joint"),  # a joint missing
    (lambda line: line.replace("wrist_1_joint", "wrist_2_joint"), "'wrist_2_joint' is named 2 times"),
    (lambda line: line.replace("wrist_1_joint", "wrist_2_joint"), ":41"),
])
def test_echo_joint_missing_or_duplicated_is_one_line(change, says, rec, tmp_path, capsys):
    path = _edit_ros2(rec, tmp_path, change)
    out = tmp_path / "session.csv"
    rc = main(["import-stream", "ur5", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and says in err, err
    assert not out.exists()


def test_ros1_and_columns_missing_joint_is_one_line(rec, tmp_path, capsys):
    p1 = tmp_path / "r1.csv"
    write_ros1(p1, rec)
    lines = p1.read_text().splitlines()
    lines[5] = lines[5].replace("shoulder_pan_joint", "shoulder_pan")
    p1.write_text("\n".join(lines) + "\n")
    rc = main(["import-stream", "ur5", str(p1), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and f"{p1}:6" in err and "shoulder_pan_joint" in err
    p2 = tmp_path / "c.csv"
    write_columns(p2, rec)
    text = p2.read_text().replace("wrist_3_joint_position", "wrist_3_joint_pos", 1)
    p2.write_text(text)
    rc = main(["import-stream", "ur5", str(p2), "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "wrist_3_joint" in err and not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("kind", ["ros1", "ros2", "columns-position"])
def test_calibrate_points_at_import_stream(kind, rec, tmp_path, capsys):
    path = tmp_path / "js.csv"
    WRITERS[kind](path, rec)
    rc = main(["calibrate", "ur5", "--data", str(path), "--out", str(tmp_path / "cal.urdf")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "urdfcal import-stream ROBOT" in err, err
    assert not (tmp_path / "cal.urdf").exists()


@pytest.mark.parametrize("kind", ["ros1", "ros2", "ros2-message-info", "columns-position", "columns-plain"])
def test_record_from_stdin_reads_the_echo_layouts_as_import_stream_does(kind, robot, rec, tmp_path, monkeypatch,
                                                                        capsys):
    """The same echo output piped into ``record --source stdin`` (one stream parser: the layouts are
    line parsers too) gives the rows import-stream gives: each held pose once."""
    import io
    import sys

    path = tmp_path / "js.csv"
    WRITERS[kind](path, rec)
    monkeypatch.setattr(sys, "stdin", io.StringIO(path.read_text()))
    out = tmp_path / "live.csv"
    rc = main(["record", "ur5", "--source", "stdin", "--out", str(out), "--min-poses", "3"])
    err = capsys.readouterr().err
    assert rc == 0, err
    live = check_poses(robot, rec, out)
    assert main(["import-stream", "ur5", str(path), "--out", str(tmp_path / "file.csv"), "--min-poses", "3"]) == 0
    filed = read_csv(tmp_path / "file.csv", robot.joint_names)
    assert np.abs(np.sort(live.angles, axis=0) - np.sort(filed.angles, axis=0)).max() < JITTER  # hold windows differ by a sample
