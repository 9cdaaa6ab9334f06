"""Bad input: one-line message naming the file/line/joint, exit status 2, no output written."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv

JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory):
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=3, orientations=10)
    path = tmp_path_factory.mktemp("data") / "good.csv"
    write_csv(path, s.dataset, robot.joint_names)
    return path


def _run(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


def _calibrate(capsys, tmp_path, data, *extra, robot="ur5"):
    out = tmp_path / "out.urdf"
    rc, err = _run(capsys, ["calibrate", robot, "--data", str(data), "--out", str(out), *extra])
    assert not out.exists(), "no output file on failure"
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return rc, err


def _edited(tmp_path, good_csv, edit):
    lines = good_csv.read_text().splitlines()
    lines = edit(lines)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


CSV_CASES = {
    "unknown column": (lambda L: [L[0] + ",gripper"] + [l + ",0" for l in L[1:]], "unknown column 'gripper'"),
    "missing joint": (lambda L: [",".join(l.split(",")[:-1]) for l in L], "chain joint 'wrist_3_joint' has no column"),
    "nan": (lambda L: L[:5] + [L[5].rsplit(",", 1)[0] + ",nan"] + L[6:], "bad.csv:6: column 'wrist_3_joint': value nan is not finite"),
    "inf": (lambda L: L[:3] + [L[3].rsplit(",", 1)[0] + ",inf"] + L[4:], "bad.csv:4: column 'wrist_3_joint': value inf is not finite"),
    "non-numeric": (lambda L: L[:2] + [L[2].rsplit(",", 1)[0] + ",1.2.3"] + L[3:], "bad.csv:3: column 'wrist_3_joint': '1.2.3' is not a number"),
    "header only": (lambda L: L[:1], "header only, no samples"),
    "empty": (lambda L: ["# nothing here"], "empty file"),
    "single sample point": (lambda L: L + ["lonely," + L[1].split(",", 1)[1]], "point 'lonely' has a single sample"),
    "duplicate header": (lambda L: [L[0].replace("wrist_2_joint", "wrist_3_joint")] + L[1:], "duplicate column 'wrist_3_joint'"),
    "column count": (lambda L: L[:7] + [L[7] + ",0.1"] + L[8:], "bad.csv:8: 8 fields, header has 7"),
    "not an angle": (lambda L: L[:4] + [L[4].split(",", 1)[0] + ",13.0," + L[4].split(",", 2)[2]] + L[5:],
                     "bad.csv:5: joint 'shoulder_pan_joint' = 13 cannot be a joint angle in radians"),
    "hash label": (lambda L: L[:4] + ["#" + L[4]] + L[5:], "bad.csv:5: this line reads as a sample whose point label starts with '#'"),
    "huge field": (lambda L: L[:4] + [L[4].split(",", 1)[0] + "," + "9" * 200000 + "," + L[4].split(",", 2)[2]] + L[5:],
                   "bad.csv:5: unreadable CSV line"),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv(case, capsys, tmp_path, good_csv):
    edit, message = CSV_CASES[case]
    rc, err = _calibrate(capsys, tmp_path, _edited(tmp_path, good_csv, edit))
    assert rc == 2 and message in err, err


def test_degrees_hint(capsys, tmp_path, good_csv):
    def to_degrees(L):
        out = [L[0]]
        for l in L[1:]:
            label, *vals = l.split(",")
            out.append(",".join([label] + [repr(float(np.rad2deg(float(v)))) for v in vals]))
        return out

    path = _edited(tmp_path, good_csv, to_degrees)
    rc, err = _calibrate(capsys, tmp_path, path)
    assert rc == 2 and "use --degrees" in err
    out = tmp_path / "deg.urdf"
    # (a 3 x 10 session without a distance: weak, truthfully — written on request)
    assert main(["calibrate", "ur5", "--data", str(path), "--degrees", "--out", str(out), "--write-not-better"]) == 0
    assert out.exists()


def test_missing_data_file(capsys, tmp_path):
    rc, err = _calibrate(capsys, tmp_path, tmp_path / "nope.csv")
    assert rc == 2 and "nope.csv: no such data file" in err


def _session_csv(tmp_path, **kw):
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(1), **kw)
    path = tmp_path / "session.csv"
    write_csv(path, s.dataset, robot.joint_names)
    return path


def test_same_orientation_session(capsys, tmp_path):
    path = _session_csv(tmp_path, points=3, orientations=8, max_tilt=0.0, max_spin=0.0)
    rc, err = _calibrate(capsys, tmp_path, path)
    assert rc == 2 and "TCP" in err and "tilted" in err


def test_fewer_samples_than_parameters(capsys, tmp_path):
    path = _session_csv(tmp_path, points=2, orientations=4)
    rc, err = _calibrate(capsys, tmp_path, path)
    assert rc == 2 and "fewer than the 20 identifiable parameters" in err and "record more" in err


ROBOT_CASES = {
    "missing urdf": ("missing.urdf", None, "missing.urdf: no such URDF file"),
    "malformed xml": ("bad.urdf", "<robot name='x'><link name='a'>", "bad.urdf: malformed XML"),
    "not a robot": ("bad.urdf", "<model/>", "root element is <model>"),
    "billion laughs": (
        "laughs.urdf",
        '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;">]>'
        "<robot name='x'><link name='&lol2;'/></robot>",
        "DTD or entity declaration; refused",
    ),
    "external entity": (
        "xxe.urdf",
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>',
        "refused (unsafe XML)",
    ),
}


@pytest.mark.parametrize("case", sorted(ROBOT_CASES))
def test_bad_robot(case, capsys, tmp_path, good_csv):
    fname, text, message = ROBOT_CASES[case]
    path = tmp_path / fname
    if text is not None:
        path.write_text(text)
    t0 = time.perf_counter()
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--tool-frame", "tool0", robot=str(path))
    assert time.perf_counter() - t0 < 30.0  # refused, not parsed: a bound for a hang, generous under load
    assert rc == 2 and message in err, err


FLOATING_URDF = """<robot name="f">
  <link name="base"/><link name="a"/><link name="b"/>
  <joint name="float" type="floating"><parent link="base"/><child link="a"/></joint>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_frames_and_chain_errors(capsys, tmp_path, good_csv):
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--tool-frame", "nowhere")
    assert rc == 2 and "unknown frame 'nowhere'" in err
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--base-frame", "tool0", "--tool-frame", "base_link")
    assert rc == 2 and "is not below base frame 'tool0'" in err
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--base-frame", "tool0", "--tool-frame", "tool0")
    assert rc == 2 and "no moving joint between" in err
    path = tmp_path / "floating.urdf"
    path.write_text(FLOATING_URDF)
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--base-frame", "base", "--tool-frame", "b", robot=str(path))
    assert rc == 2 and "chain joint 'float' is not a 1-DoF" in err


@pytest.mark.parametrize(
    "args, message",
    [
        (["p0", "zz", "0.1"], "unknown point label 'zz'"),
        (["p0", "p1", "-0.1"], "not a positive finite length"),
        (["p0", "p1", "nan"], "not a positive finite length"),
        (["p0", "p1", "abc"], "'abc' is not a number"),
        (["p0", "p0", "0.1"], "'p0' to itself"),
    ],
)
def test_bad_distance(args, message, capsys, tmp_path, good_csv):
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--distance", *args)
    assert rc == 2 and message in err, err


def test_same_pair_twice_with_different_values(capsys, tmp_path, good_csv):
    rc, err = _calibrate(capsys, tmp_path, good_csv, "--distance", "p0", "p1", "0.1", "--distance", "p1", "p0", "0.2")
    assert rc == 2 and "given twice with different values" in err


def test_outputs_never_overwrite_inputs(capsys, tmp_path, good_csv):
    data_copy = tmp_path / "data.csv"
    data_copy.write_text(good_csv.read_text())
    before = data_copy.read_text()
    rc, err = _run(capsys, ["calibrate", "ur5", "--data", str(data_copy), "--out", str(data_copy), "--force"])
    assert rc == 2 and "refusing to overwrite an input file" in err and data_copy.read_text() == before
    robot = load_robot("ur5")
    rc, err = _run(capsys, ["calibrate", "ur5", "--data", str(good_csv), "--out", str(robot.urdf_path), "--force"])
    assert rc == 2 and "refusing to overwrite" in err


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupted_csv_calibrates_or_fails_cleanly(data, good_csv, tmp_path_factory, capsys):
    text = good_csv.read_text()
    chars = list(text)
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["delete", "insert", "replace", "drop_line", "dup_line"]))
        lines = "".join(chars).split("\n")
        if op in ("drop_line", "dup_line") and len(lines) > 1:
            i = data.draw(st.integers(0, len(lines) - 1))
            lines = lines[:i] + lines[i + 1 :] if op == "drop_line" else lines[: i + 1] + lines[i:]
            chars = list("\n".join(lines))
        elif chars:
            i = data.draw(st.integers(0, len(chars) - 1))
            c = data.draw(st.sampled_from(list(",.-e0123456789#\n ax\"") + ["nan", "inf"]))
            if op == "delete":
                del chars[i]
            elif op == "insert":
                chars[i:i] = list(c)
            else:
                chars[i : i + 1] = list(c)
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "fuzz.csv"
    path.write_text("".join(chars))
    out = folder / "out.urdf"
    rc = main(["calibrate", "ur5", "--data", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc in (0, 2)
    assert "Traceback" not in err
    if rc == 2:
        assert not out.exists()
        assert len([l for l in err.splitlines() if l.startswith("urdfcal: error")]) == 1
    else:
        assert out.exists()


def test_unknown_robot_name_lists_profiles(capsys, tmp_path, good_csv):
    rc, err = _calibrate(capsys, tmp_path, good_csv, robot="ur55")
    assert rc == 2 and "'ur55' is neither a URDF file" in err and "panda" in err
