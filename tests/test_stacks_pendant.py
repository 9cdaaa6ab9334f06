"""plan --format ur-pendant and --urscript (issue 32 item 4): the sheet read back against the
plan's own CSV (same seed) and Pinocchio's forward kinematics; the URScript program parsed
back and its movej poses checked to hover above the points along the tool axis."""

from __future__ import annotations

import re

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import pendant
from urdfcal.model.robot import load_robot
from urdfcal.session.data import read_csv

TCP = (0.0, 0.0, 0.1)
PLAN = ["--tcp", *map(str, TCP), "--points", "2", "--orientations", "6", "--pool", "24", "--no-collision", "--seed", "3"]


@pytest.fixture(scope="module")
def ur5e():
    return load_robot("ur5e")


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    d = tmp_path_factory.mktemp("pendant")
    assert main(["plan", "ur5e", *PLAN, "--out", str(d / "plan.csv")]) == 0
    assert main(["plan", "ur5e", *PLAN, "--format", "ur-pendant", "--out", str(d / "sheet.txt"),
                 "--urscript", str(d / "hover.script"), "--hover-mm", "40"]) == 0
    return d


def parse_sheet(text: str):
    """{label: [(degrees (6,), tilt_deg or 0, radians (6,))]} and the points."""
    rows: dict[str, list] = {}
    points = {}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"== (p\d+): point (\S+) (\S+) (\S+) m", line)
        if m:
            points[m.group(1)] = np.array([float(m.group(k)) for k in (2, 3, 4)])
        m = re.match(r"\s+(p\d+)\.(\d+)\s+(.*?)(\s+\(largest.*)?$", line)
        if m:
            degrees = np.array([float(v) for v in m.group(3).split()])
            words = lines[i + 1].strip()
            t = re.match(r"tilt (\d+) deg", words)
            tilt = float(t.group(1)) if t else 0.0
            rad = np.array([float(v) for v in lines[i + 2].split("rad:")[1].split()])
            rows.setdefault(m.group(1), []).append((degrees, tilt, rad, words))
    return rows, points


def test_sheet_is_the_plan_in_pendant_degrees(ur5e, planned):
    ds = read_csv(planned / "plan.csv", ur5e.joint_names)
    rows, points = parse_sheet((planned / "sheet.txt").read_text())
    assert sum(len(v) for v in rows.values()) == ds.n_samples
    for g, label in enumerate(ds.labels):
        mine = [r for r in rows[label]]
        theirs = ds.angles[ds.group == g]
        assert len(mine) == len(theirs)
        previous = None
        used = []
        for degrees, tilt, rad, _ in mine:
            # the plan's row of this pose (the sheet lists a point's rows in its own visiting order)
            turns_all = (rad[None] - theirs) / (2 * np.pi)
            k = int(np.argmin(np.abs(turns_all - np.round(turns_all)).max(axis=1)))
            used.append(k)
            row = theirs[k]
            assert np.abs(degrees - np.rad2deg(rad)).max() < 0.006  # two decimals of the same value
            # the same pose: each joint a whole number of turns from the plan's row
            turns = (rad - row) / (2 * np.pi)
            assert np.abs(turns - np.round(turns)).max() < 1e-6
            T_sheet, T_plan = ur5e.frame_poses(rad[None])[0], ur5e.frame_poses(row[None])[0]
            assert np.abs(T_sheet - T_plan).max() < 1e-5  # radians printed to 6 decimals
            # the tilt in words is the tool axis's angle from straight down (Pinocchio FK)
            true_tilt = np.rad2deg(np.arccos(-T_plan[2, 2]))
            assert abs(tilt - true_tilt) <= 0.5 + 1e-9
            assert np.abs(degrees).max() <= 360.0
            if previous is not None:
                assert np.abs(degrees - previous).max() <= 180.0  # no jump > 180 deg within a point
            previous = degrees
        assert sorted(used) == list(range(len(theirs)))  # every planned row once
        assert used[0] == 0  # from the plan's first pose (the hover pose's)
    assert set(points) == {"p0", "p1"}


def test_raw_plan_rows_do_jump_and_unwinding_removes_it(ur5e):
    """The unwinding is doing the work: rows 2 pi apart on a joint (as IK finds them) come out
    on the nearest turn, and a first row at 6.1 rad is shown as -10.5 deg."""
    rows = np.array([[6.1, -1.0, 1.0, -1.0, -1.5, 0.2],
                     [6.2, -1.1, 1.1, -1.0, -1.5, 0.2 + 2 * np.pi - 0.3],
                     [-0.2, -1.2, 1.0, -1.1, -1.4, -0.1 - 2 * np.pi]])
    out = pendant.unwind(ur5e, rows, ["p0"] * 3)
    assert np.rad2deg(out[0, 0]) == pytest.approx(np.rad2deg(6.1 - 2 * np.pi))
    assert pendant.largest_jumps(rows, ["p0"] * 3).max() > np.pi
    assert pendant.largest_jumps(out, ["p0"] * 3).max() < 0.5
    assert np.allclose(ur5e.frame_poses(out), ur5e.frame_poses(rows), atol=1e-12)


def test_tilt_and_spin_words_against_constructed_orientations():
    import pinocchio as pin

    from urdfcal.design.plan import tool_down

    R0 = tool_down(0.3)
    # turned 20 deg about the base x axis: the tool axis (flange -> tip) points to +y, the flange leans to -y
    R = pin.exp3(np.array([np.deg2rad(20.0), 0.0, 0.0])) @ tool_down(0.3 + np.deg2rad(45.0))
    tilt, lean, spin = pendant.tilt_and_spin(R)
    assert np.rad2deg(tilt) == pytest.approx(20.0)
    assert np.rad2deg(lean) == pytest.approx(-90.0)
    words = pendant.describe(R, R0, "base")
    assert "tilt 20 deg" in words and "toward -y of base" in words
    assert "turned 45 deg clockwise" in words
    assert "no spin" in pendant.describe(R0, R0, "base") and "straight down" in pendant.describe(R0, R0, "base")


def test_urscript_hovers_above_each_point(ur5e, planned):
    text = (planned / "hover.script").read_text()
    assert text.count("def urdfcal_hover():") == 1 and re.search(r"^end$", text, re.M) and text.rstrip().endswith(
        "urdfcal_hover()")
    moves = [np.array([float(v) for v in m.split(",")]) for m in re.findall(r"movej\(\[([^\]]+)\]", text)]
    ds = read_csv(planned / "plan.csv", ur5e.joint_names)
    sheet_rows, points = parse_sheet((planned / "sheet.txt").read_text())
    assert len(moves) == 2 and len(re.findall(r"^  freedrive_mode\(\)$", text, re.M)) == 2 and text.count("end_freedrive_mode()") == 2
    lo, hi = ur5e.joint_limits()
    for g, q in enumerate(moves):
        assert np.all(q >= lo) and np.all(q <= hi)
        T = ur5e.frame_poses(q[None])[0]
        tip = T[:3, :3] @ np.array(TCP) + T[:3, 3]
        X = points[f"p{g}"]
        gap = X - tip
        assert np.linalg.norm(gap) == pytest.approx(0.040, abs=2e-4)  # points printed to 0.1 mm
        assert np.dot(gap / np.linalg.norm(gap), T[:3, 2]) > 0.999  # along the tool axis, tip above
        # on the turns of the sheet's first pose of the point: going on to it turns no joint far
        assert np.abs(np.rad2deg(q) - sheet_rows[f"p{g}"][0][0]).max() < 90.0
        first = ds.angles[ds.group == ds.labels.index(f"p{g}")][0]
        R_first = ur5e.frame_poses(first[None])[0][:3, :3]
        assert np.abs(R_first - T[:3, :3]).max() < 1e-6  # the orientation of the point's first pose
        for speed in re.findall(r"v=([0-9.]+)\)", text):
            assert float(speed) <= 0.25


def test_pendant_output_refusals_write_nothing(tmp_path, capsys):
    rc = main(["plan", "ur5e", *PLAN, "--format", "ur-pendant", "--out", str(tmp_path / "s.txt"),
               "--urscript", str(tmp_path / "h.script") + "/"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "ends with '/'" in err
    assert list(tmp_path.iterdir()) == []
