"""import-bag / import-stream against simulated sessions recorded as ROS bags and stream CSVs.

Every bag is written with the ``rosbags`` writer from a simulated UR5 pivot session: held poses
with encoder jitter and 1-sample glitches, minimum-jerk moves between them, a pause in transit
that touches no point, an extra gripper joint, name order changing between messages, and no
labels. Ground truth: the session's held angles, labels and true robot.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import recording, simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session import bags, holds
from urdfcal.session.data import Dataset, read_csv, write_csv

TOPIC = "/joint_states"
GRIPPER = "robotiq_finger_joint"
JITTER = 20e-6
T0_NS = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def robot():
    return load_robot("ur5")


def _held_out(robot, result, truth) -> float:
    """Held-out RMS tip error [m] of a calibration result against the simulated truth (the one
    place this file reads the result's model fields)."""
    tips = simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(99), 400)["rms"]


class Case:
    """A simulated session, the order its poses were visited in, and its recording."""

    def __init__(self, robot, seed: int, shuffle: bool):
        rng = np.random.default_rng(seed)
        self.session = simulate.simulate_session(robot, rng, points=4, orientations=10)
        n = self.session.dataset.n_samples
        self.order = rng.permutation(n) if shuffle else np.arange(n)
        self.angles = self.session.dataset.angles[self.order]
        self.labels = self.session.dataset.group[self.order]
        self.rec = recording.simulate_recording(self.angles, rng, rate_hz=100.0, move_speed=1.0, jitter=JITTER,
                                                glitches=6, pauses=1, extra=1)
        self.names = robot.joint_names + [GRIPPER]
        m = len(self.names)
        # the publisher changes its name order now and then
        perms = np.array([rng.permutation(m) for _ in range(4)])
        self.orders = perms[(np.arange(len(self.rec.times)) // 997) % 4]

    def write_bag(self, path, kind):
        ns = T0_NS + np.round(self.rec.times * 1e9).astype(np.int64)
        bags.write_joint_states(path, kind, TOPIC, ns, self.names, self.rec.values, self.rec.velocities, self.orders)
        return path

    def hand_labelled_error(self, robot, tmp_path) -> float:
        """Held-out error of calibrating the hand-labelled CSV (true holds, true labels)."""
        path = tmp_path / "hand.csv"
        ds = Dataset.from_arrays(self.angles, [f"p{g}" for g in self.labels])
        write_csv(path, ds, robot.joint_names)
        return _held_out(robot, calibrate(robot, read_csv(path, robot.joint_names)), self.session.truth)


@pytest.fixture(scope="module")
def in_order(robot):
    return Case(robot, 11, shuffle=False)


@pytest.fixture(scope="module")
def shuffled(robot):
    return Case(robot, 12, shuffle=True)


def _check_import(robot, case, csv_path):
    """Every held pose found once (pauses left out), labels = truth up to renaming; the dataset."""
    ds = read_csv(csv_path, robot.joint_names)  # exactly what calibrate reads
    # each imported row is the median of a jittered hold: within a few jitter sigmas of its pose
    dist = np.abs(ds.angles[:, None, :] - case.angles[None]).max(axis=2)
    match = dist.argmin(axis=1)
    assert dist[np.arange(len(match)), match].max() < 5 * JITTER
    assert sorted(match.tolist()) == list(range(len(case.angles)))  # each pose exactly once
    pairs = {(int(g), int(case.labels[k])) for g, k in zip(ds.group, match)}
    assert len(pairs) == ds.n_points == case.session.dataset.n_points  # a bijection of labels
    assert len({a for a, _ in pairs}) == len({b for _, b in pairs}) == len(pairs)
    return ds


def _import(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def _pause_span(case, text):
    """The review and the CSV name the pause (a hold touching no point) by its time span."""
    k = int(np.flatnonzero(case.rec.pose < 0)[0])
    start, end = case.rec.holds[k]
    line = next(line for line in text.splitlines() if "left out: hold" in line or line.startswith("  hold"))
    got_start = float(line.split("hold ")[1].split("-")[0])
    assert start <= got_start <= start + 0.2
    assert "fits no point" in line or "near no point" in line


def test_in_order_mcap_no_hint_calibrates_like_hand_labels(robot, in_order, tmp_path, capsys):
    bag = in_order.write_bag(tmp_path / "session_mcap", "mcap")
    out_csv = tmp_path / "data.csv"
    out = _import(["import-bag", "ur5", str(bag), "--topic", TOPIC, "--out", str(out_csv)], capsys)
    ds = _check_import(robot, in_order, out_csv)
    _pause_span(in_order, out)
    _pause_span(in_order, out_csv.read_text())
    assert "# p0 hold " in out_csv.read_text()
    imported = _held_out(robot, calibrate(robot, ds), in_order.session.truth)
    reference = in_order.hand_labelled_error(robot, tmp_path)
    assert imported <= 1.10 * reference
    # and the CLI calibrates it unchanged
    code = main(["calibrate", "ur5", "--data", str(out_csv), "--out", str(tmp_path / "cal.urdf")])
    capsys.readouterr()
    assert code == 0


@pytest.mark.parametrize("kind", ["sqlite3", "ros1"])
def test_other_formats_read_the_same_stream(robot, in_order, tmp_path, kind):
    path = tmp_path / ("s.bag" if kind == "ros1" else "s_" + kind)
    in_order.write_bag(path, kind)
    stream = bags.read_bag(path, TOPIC, robot.joint_names)
    assert stream.velocities is not None
    np.testing.assert_array_equal(stream.values, in_order.rec.values[:, :6])  # gripper dropped, names reordered
    np.testing.assert_allclose(stream.times, in_order.rec.times, atol=1e-6)
    assert stream.t0 == pytest.approx(T0_NS * 1e-9)


def test_ros1_import_end_to_end(robot, in_order, tmp_path, capsys):
    bag = in_order.write_bag(tmp_path / "session.bag", "ros1")
    _import(["import-bag", "ur5", str(bag), "--out", str(tmp_path / "d.csv")], capsys)
    _check_import(robot, in_order, tmp_path / "d.csv")


def test_random_order_with_rough_tcp(robot, shuffled, tmp_path, capsys):
    bag = shuffled.write_bag(tmp_path / "session_db3", "sqlite3")
    rng = np.random.default_rng(5)
    off = rng.normal(size=3)
    guess = shuffled.session.truth.tcp + 0.025 * off / np.linalg.norm(off)  # 2.5 cm off
    out_csv = tmp_path / "data.csv"
    _import(["import-bag", "ur5", str(bag), "--out", str(out_csv), "--tcp", *map(str, guess)], capsys)
    ds = _check_import(robot, shuffled, out_csv)
    imported = _held_out(robot, calibrate(robot, ds), shuffled.session.truth)
    assert imported <= 1.10 * shuffled.hand_labelled_error(robot, tmp_path)


def test_random_order_without_tcp_by_pivot_search(robot, shuffled, tmp_path, capsys):
    bag = shuffled.write_bag(tmp_path / "session_mcap", "mcap")
    _import(["import-bag", "ur5", str(bag), "--out", str(tmp_path / "d.csv"), "--order", "any"], capsys)
    _check_import(robot, shuffled, tmp_path / "d.csv")


def test_sequential_split_of_shuffled_visits_is_refused(robot, shuffled, tmp_path, capsys):
    """Out-of-order holds read as sequential: no run of 4 fits one pivot, so no points are
    claimed; the one-line error says what to do."""
    bag = shuffled.write_bag(tmp_path / "session_mcap", "mcap")
    line = _refused(capsys, ["import-bag", "ur5", str(bag), "--out", str(tmp_path / "d.csv")],
                    "41 holds found", "--order any", "--tcp")
    assert not (tmp_path / "d.csv").exists(), line


def test_stream_csv(robot, in_order, tmp_path, capsys):
    rec = in_order.rec
    path = tmp_path / "stream.csv"
    columns = [GRIPPER, *robot.joint_names[::-1]]  # any column order, extra column
    index = [in_order.names.index(c) for c in columns]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *columns])
        for t, row in zip(rec.times, rec.values):
            w.writerow([repr(1000.0 + float(t)), *(repr(float(row[k])) for k in index)])
    out_csv = tmp_path / "data.csv"
    _import(["import-stream", "ur5", str(path), "--out", str(out_csv)], capsys)
    ds = _check_import(robot, in_order, out_csv)
    imported = _held_out(robot, calibrate(robot, ds), in_order.session.truth)
    assert imported <= 1.10 * in_order.hand_labelled_error(robot, tmp_path)


def test_find_holds_glitches_and_velocities(in_order):
    rec = in_order.rec
    for velocities in (None, rec.velocities[:, :6]):
        found = holds.find_holds(rec.times, rec.values[:, :6], velocities)
        assert len(found.holds) == len(rec.holds)
        for h, (a, b), pose in zip(found.holds, rec.holds, rec.pose):
            # the true hold, give or take the slow start of a long minimum-jerk move (a 10 rad move
            # stays within the jitter band for ~0.25 s, indistinguishable from holding still)
            assert a - 0.3 <= h.start <= a + 0.2 and b - 0.2 <= h.end <= b + 0.3
            if pose >= 0:  # median of the jittered hold: glitches ignored
                assert np.abs(h.angles - in_order.angles[pose]).max() < 5 * JITTER
        assert 18e-6 < found.jitter < 22e-6  # the jitter estimate is the simulated 20 urad


def test_sequential_revisit_becomes_one_point(robot, in_order):
    """A -> B -> A: the second visit to A joins the first (same place within tol)."""
    from urdfcal.model import dh

    chain = dh.chain_from_robot(robot)
    T = dh.forward_kinematics(chain, chain.params, in_order.angles)
    g = in_order.labels
    a, b = np.flatnonzero(g == 0), np.flatnonzero(g == 1)
    order = np.concatenate([a[:5], b, a[5:]])
    labels = holds.label_sequential(T[order])
    assert labels.n_points == 2
    np.testing.assert_array_equal(labels.group, (np.concatenate([g[a[:5]], g[b], g[a[5:]]]) == 1).astype(int))


def test_sequential_pause_inside_a_visit_is_left_out(robot):
    """A stop between two orientations of one point touches nothing: it is left out, and the
    point's holds on both sides of it stay one point. (Without the run cost and the TCP
    agreement check, 2 of these 98 stops were fitted into a short run of their own.) A stop
    whose tip happens to pass within 4 cm of a point is not drawn: at nominal it is a touch."""
    from urdfcal.model import dh

    chain = dh.chain_from_robot(robot)
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=5, orientations=12)
    angles, labels = s.dataset.angles, s.dataset.group
    rng = np.random.default_rng(1)
    tested = 0
    for _ in range(100):
        k = int(rng.integers(1, len(angles) - 1))
        pause = 0.5 * (angles[k - 1] + angles[k]) + rng.normal(0, 0.2, robot.n_joints)
        if np.linalg.norm(s.points - s.truth.tips(robot, pause[None])[0], axis=1).min() < 0.04:
            continue
        tested += 1
        found = holds.label_sequential(dh.forward_kinematics(chain, chain.params, np.insert(angles, k, pause, axis=0)))
        truth = np.insert(labels, k, -1)
        assert found.group[k] == -1 and found.reasons[k]
        kept = truth >= 0
        pairs = set(zip(found.group[kept].tolist(), truth[kept].tolist()))
        assert len(pairs) == found.n_points == 5 and len({a for a, _ in pairs}) == 5
    assert tested >= 90


def test_sequential_labels_of_the_real_panda_recording():
    """Real data: the shipped MUKCa Panda recording (18 sockets, 5 cm apart in pairs, 559 rows in
    file order, socket after socket) is split into exactly its 18 sockets, no row lost, with the
    default tolerance and no TCP."""
    from pathlib import Path

    import urdfcal
    from urdfcal.model import dh
    from urdfcal.session.sockets import read_socket_folders

    panda = load_robot("panda")
    chain = dh.chain_from_robot(panda)
    root = Path(urdfcal.__file__).parent / "data" / "mukca-panda_2"
    ds = read_socket_folders(sorted(p for p in root.iterdir() if p.is_dir()), panda.n_joints)
    labels = holds.label_sequential(dh.forward_kinematics(chain, chain.params, ds.angles))
    assert labels.n_points == ds.n_points == 18
    np.testing.assert_array_equal(labels.group, ds.group)  # both number points by first row


# --- bad input: one line, exit 2, no output --------------------------------------------------

def _refused(capsys, args, *words):
    code = main(args)
    out, err = capsys.readouterr()
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("urdfcal: error: ") and "Traceback" not in err
    for w in words:
        assert w in lines[0]
    return lines[0]


def _short_bag(tmp_path, kind, names=None, count=200, name="short"):
    rng = np.random.default_rng(0)
    names = names or (["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                       "wrist_2_joint", "wrist_3_joint", GRIPPER])
    path = tmp_path / (name + (".bag" if kind == "ros1" else "_" + kind))
    ns = T0_NS + np.arange(count, dtype=np.int64) * 10_000_000
    bags.write_joint_states(path, kind, TOPIC, ns, names, rng.normal(0, 0.01, (count, len(names))))
    return path


@pytest.mark.parametrize("kind", bags.BAG_KINDS)
def test_bad_bags_refused(tmp_path, capsys, kind):
    out = tmp_path / "o.csv"
    bag = _short_bag(tmp_path, kind)
    _refused(capsys, ["import-bag", "ur5", str(bag), "--topic", "/joint_state", "--out", str(out)],
             "no topic /joint_state", str(bag))
    partial = _short_bag(tmp_path, kind, ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                          "wrist_1_joint", GRIPPER], name="partial")
    _refused(capsys, ["import-bag", "ur5", str(partial), "--out", str(out)], "wrist_2_joint, wrist_3_joint")
    empty = _short_bag(tmp_path, kind, count=0, name="empty")
    _refused(capsys, ["import-bag", "ur5", str(empty), "--out", str(out)], "no messages")
    # truncated: the data file cut in half
    files = [bag] if kind == "ros1" else [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    for f in files:
        raw = f.read_bytes()
        f.write_bytes(raw[: len(raw) // 2])
    _refused(capsys, ["import-bag", "ur5", str(bag), "--out", str(out)], str(bag))
    assert not out.exists()


def test_bad_stream_and_paths_refused(tmp_path, capsys):
    out = tmp_path / "o.csv"
    _refused(capsys, ["import-bag", "ur5", str(tmp_path / "nope.bag"), "--out", str(out)], "no such bag")
    zero = tmp_path / "zero.mcap"
    zero.write_bytes(b"")
    _refused(capsys, ["import-bag", "ur5", str(zero), "--out", str(out)], "empty file")
    s = tmp_path / "s.csv"
    s.write_text("time,shoulder_pan_joint,elbow_joint\n0,1,2\n")
    _refused(capsys, ["import-stream", "ur5", str(s), "--out", str(out)], "shoulder_lift_joint", f"{s}:1")
    s.write_text("time," + ",".join(load_robot("ur5").joint_names) + "\n0,1,2,3,4,5,6\n0.01,1,2,x,4,5,6\n")
    _refused(capsys, ["import-stream", "ur5", str(s), "--out", str(out)], f"{s}:3", "'x'")
    assert not out.exists()
