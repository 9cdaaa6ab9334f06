"""Issue 24 (items 1-7, 14-19, 21-23): safety, real-system input, API validation, no tracebacks.

Every case is checked against an independent fact: a marker file a payload would create, the
simulated truth of a session, the bytes of the input, or the exit status and one-line message.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.errors import RobotError
from urdfcal.model.robot import LoadOptions, load_robot

ONE_JOINT = """<?xml version="1.0"?>
<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">
  {extra}
  <link name="base"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="tip"/>
    <origin xyz="{x} 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


def _one_line_exit_2(capsys, argv) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# --- 3: a xacro is a program ------------------------------------------------------------------------

ESCAPES = {
    "comprehension to os.system": "${{[c.__init__.__globals__['system']('touch {marker}') for x in [()] "
                                  "for c in x.__class__.__base__.__subclasses__() if c.__name__=='_wrap_close'] and 0}}",
    "vars() to __subclasses__": "${{[s for t in [python.type(python.type)] for s in [python.vars(t)['_'+'_subclasses_'+'_']]] "
                                "and [open('{marker}', 'w') for o in [0]] and 0}}",
    "generator frame": "${{[g.gi_frame for g in [(x for x in [0])]] and 0 or '{marker}' and 0}}",
}


@pytest.mark.parametrize("case", sorted(ESCAPES))
def test_xacro_escape_is_refused_before_running(case, tmp_path, capsys):
    marker = tmp_path / "MARKER"
    path = tmp_path / "evil.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra="", x=ESCAPES[case].format(marker=marker)))
    err = _one_line_exit_2(capsys, ["dh", str(path), "--tool-frame", "tip"])
    assert "refused" in err.split(str(marker))[-1] and err.endswith("(expanding a xacro runs its expressions)"), err
    assert not marker.exists()
    with pytest.raises(RobotError, match=r"refused.*\(expanding a xacro runs its expressions\)$"):
        load_robot(str(path), tool_frame="tip")
    assert not marker.exists()


def test_unguarded_xacro_would_run_the_payload(tmp_path):
    """The payload is real: upstream xacro's own safe_eval runs it (so the refusal above matters)."""
    import xacro

    marker = tmp_path / "MARKER"
    path = tmp_path / "evil.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra="", x=ESCAPES["comprehension to os.system"].format(marker=marker)))
    xacro.process_file(str(path))
    assert marker.exists()


def test_load_yaml_only_inside_the_xacro_packages(tmp_path, capsys):
    secret = tmp_path / "outside" / "secret.yaml"
    secret.parent.mkdir()
    secret.write_text("x: 0.123456\n")
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "inside.yaml").write_text("x: 0.25\n")
    path = pkg / "r.urdf.xacro"
    path.write_text(ONE_JOINT.format(extra=f"<xacro:property name='c' value=\"${{xacro.load_yaml('{secret}')}}\"/>",
                                     x="${c['x']}"))
    err = _one_line_exit_2(capsys, ["dh", str(path), "--tool-frame", "tip"])
    assert "load_yaml" in err and "--package-dir" in err and "0.123456" not in err
    # the same file is read once its folder is given as a package
    robot = load_robot(str(path), tool_frame="tip", options=LoadOptions(package_dirs=(("outside", secret.parent),)))
    assert b"0.123456" in robot.urdf_xml
    # a yaml next to the xacro is fine
    path.write_text(ONE_JOINT.format(extra="<xacro:property name='c' value=\"${xacro.load_yaml('inside.yaml')}\"/>",
                                     x="${c['x']}"))
    assert b"0.25" in load_robot(str(path), tool_frame="tip").urdf_xml


def test_ordinary_xacro_expressions_still_work(tmp_path):
    path = tmp_path / "ok.urdf.xacro"
    expr = "${math.pi/4 + python.len([i*2 for i in range(3)]) - 3 + max(0, 1) - 1 + float('0.5') * 0}"
    path.write_text(ONE_JOINT.format(extra="", x=expr))
    robot = load_robot(str(path), tool_frame="tip")
    placement = robot.model.jointPlacements[robot.joint_ids[0]]
    assert placement.translation[0] == pytest.approx(np.pi / 4, abs=1e-12)


# --- 1: plan never skips the self-collision check silently ----------------------------------------

PLAN_SMALL = ["--base-frame", "base", "--tool-frame", "tool0", "--tcp", "0", "0", "0.1", "--points", "1",
              "--orientations", "4", "--pool", "12"]


@pytest.fixture(scope="module")
def ur5_elsewhere(tmp_path_factory):
    """The UR5 URDF copied out of its package: package://example-robot-data does not resolve."""
    import shutil

    from urdfcal.model.robot import bundled_urdf

    folder = tmp_path_factory.mktemp("ur5copy")
    shutil.copy(bundled_urdf("ur5"), folder / "ur5.urdf")
    return folder / "ur5.urdf", bundled_urdf("ur5").parents[3]


def test_plan_refuses_unloadable_collision_geometry(ur5_elsewhere, tmp_path, capsys):
    urdf, share = ur5_elsewhere
    before = urdf.read_bytes()
    out = tmp_path / "plan.csv"
    err = _one_line_exit_2(capsys, ["plan", str(urdf), *PLAN_SMALL, "--out", str(out)])
    assert "7 collision mesh(es) cannot be found" in err and "package://example-robot-data/" in err
    assert "--package-dir example-robot-data=DIR" in err and "--no-collision" in err
    assert not out.exists() and urdf.read_bytes() == before
    # given the package, the same command checks the pairs
    assert main(["plan", str(urdf), *PLAN_SMALL, "--package-dir", f"example-robot-data={share}", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "self-collision: checked (" in said and out.exists()
    out.unlink()
    assert main(["plan", str(urdf), *PLAN_SMALL, "--no-collision", "--out", str(out)]) == 0
    assert "self-collision: not checked (--no-collision)" in capsys.readouterr().out


def test_plan_names_a_corrupt_collision_mesh(ur5_elsewhere, tmp_path, capsys):
    urdf, _ = ur5_elsewhere
    (tmp_path / "m").mkdir()
    text = urdf.read_text().replace("package://example-robot-data/robots/ur_description/meshes/ur5/collision/", "m/")
    for name in ("base", "shoulder", "upperarm", "forearm", "wrist1", "wrist2", "wrist3"):
        (tmp_path / "m" / f"{name}.stl").write_bytes(b"\x92" + bytes(range(200)))
    (tmp_path / "c.urdf").write_text(text)
    out = tmp_path / "plan.csv"
    err = _one_line_exit_2(capsys, ["plan", str(tmp_path / "c.urdf"), *PLAN_SMALL, "--out", str(out)])
    assert "collision geometry cannot be loaded" in err and ".stl" in err and "--no-collision" in err
    assert not out.exists()


def test_no_collision_geometry_said_only_when_none_is_declared(ur5_elsewhere, tmp_path, capsys):
    import re

    urdf, _ = ur5_elsewhere
    text = re.sub(r"<collision>.*?</collision>", "", urdf.read_text(), flags=re.S)
    (tmp_path / "bare.urdf").write_text(text)
    out = tmp_path / "plan.csv"
    assert main(["plan", str(tmp_path / "bare.urdf"), *PLAN_SMALL, "--out", str(out)]) == 0
    assert "self-collision: no collision geometry in the URDF: not checked" in capsys.readouterr().out


# --- 2: a plan is not a recording ---------------------------------------------------------------

@pytest.fixture(scope="module")
def ur5_plan_and_recording(tmp_path_factory):
    """A plan CSV (exact nominal rows) and the recording of the same session on a simulated arm."""
    from urdfcal.design import simulate
    from urdfcal.session.data import write_csv

    folder = tmp_path_factory.mktemp("plan")
    robot = load_robot("ur5")
    assert main(["plan", "ur5", "--tcp", "0", "0", "0.1", "--points", "2", "--orientations", "6", "--pool", "16",
                 "--no-collision", "--out", str(folder / "plan.csv")]) == 0
    s = simulate.simulate_session(robot, np.random.default_rng(5), points=3, orientations=10)
    write_csv(folder / "rec.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    return robot, folder / "plan.csv", (folder / "rec.csv", ["--distance", d.a, d.b, repr(d.metres)])


def test_calibrating_a_plan_is_refused(ur5_plan_and_recording, tmp_path, capsys):
    from urdfcal.errors import DataError
    from urdfcal.fit.calibration import calibrate
    from urdfcal.session.data import read_session

    robot, plan, rec = ur5_plan_and_recording
    capsys.readouterr()
    out = tmp_path / "cal.urdf"
    err = _one_line_exit_2(capsys, ["calibrate", "ur5", "--data", str(plan), "--out", str(out)])
    assert "this looks like a plan (no measurement noise), not a recording" in err and "plan.csv" in err
    assert not out.exists()
    with pytest.raises(DataError, match="looks like a plan"):
        calibrate(robot, read_session(plan, robot))
    # the recorded session (perturbed arm, touch and encoder noise) is not refused
    assert main(["calibrate", "ur5", "--data", str(rec[0]), *rec[1], "--out", str(out)]) == 0 and out.exists()


def test_plan_check_bound_against_simulated_noise():
    """The bound sits between a plan (scatter ~1e-13 m) and the smallest noise a recording has:
    the true arm itself with only 1 urad encoder noise still scatters above it at nominal."""
    from urdfcal.design import simulate
    from urdfcal.fit import plausible

    robot = load_robot("panda")
    rng = np.random.default_rng(1)
    truth = simulate.perturb(robot, rng, 0.0)  # the nominal arm as truth: only the noise scatters
    s = simulate.simulate_session(robot, rng, points=3, orientations=8, touch_sigma=0.0, encoder_sigma=0.0, truth=truth)
    exact, reach = plausible.tip_scatter(robot.frame_poses(s.dataset.angles), s.dataset.group, s.dataset.n_points)
    assert exact < 1e-9 < plausible.PLAN_SCATTER
    noisy = s.dataset.angles + rng.normal(0.0, 5e-6, s.dataset.angles.shape)  # 5 urad: a good encoder's noise
    scatter, _ = plausible.tip_scatter(robot.frame_poses(noisy), s.dataset.group, s.dataset.n_points)
    assert scatter > max(plausible.PLAN_SCATTER, plausible.ENCODER_RESOLUTION * reach)


def test_assess_says_a_plan_is_a_plan(ur5_plan_and_recording, capsys):
    _, plan, _ = ur5_plan_and_recording
    capsys.readouterr()
    assert main(["assess", "ur5", "--data", str(plan), "--fit"]) == 0
    said = capsys.readouterr().out
    assert "note: " in said and "looks like a plan" in said and "calibrate would refuse this session" in said
    assert "expected verdict of a simulated recording of it: " in said  # the judge's word on a recording of it


# --- 4: export checks that the calibration belongs to the robot -----------------------------------

def test_export_refuses_another_robots_urdf(tmp_path, capsys):
    import shutil

    from urdfcal.model.robot import bundled_urdf

    ur10 = tmp_path / "ur10_robot.urdf"
    shutil.copy(bundled_urdf("ur10"), ur10)
    for fmt, name in (("ur-kinematics", "k.yaml"), ("origins", "o.yaml")):
        out = tmp_path / name
        err = _one_line_exit_2(capsys, ["export", "ur5", "--calibrated", str(ur10), "--format", fmt, "--out", str(out)])
        assert "not the same robot as ur5" in err and "elbow_joint" in err and "194 mm" in err
        assert not out.exists()


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_true_arms_of_simulations_pass_as_calibrations(arm):
    """Every simulated true arm (default errors and 5x them, several seeds) is a calibration of
    its nominal robot; the other arm of the same joint names is not."""
    from dataclasses import replace

    from urdfcal.design import simulate
    from urdfcal.outputs.exports import calibration_mismatch

    robot = load_robot(arm)
    for seed in range(4):
        for scale in (1.0, 5.0):
            truth = simulate.perturb(robot, np.random.default_rng(seed), scale)
            assert calibration_mismatch(robot, replace(robot, model=truth.model)) is None, (seed, scale)
    if arm == "ur5":
        assert "not the same robot" in calibration_mismatch(robot, load_robot("ur10"))
        assert "not the same robot" in calibration_mismatch(robot, load_robot("ur3", "base_link", "tool0"))


# --- 5, 6, 7: input as it comes from real systems ---------------------------------------------------

@pytest.fixture(scope="module")
def panda_session():
    from urdfcal.design import simulate

    robot = load_robot("panda")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=3, orientations=8)
    return robot, s


def _joint_states_export(path, robot, ds, delimiter=",", decimal=".", extra=("panda_finger_joint1", "time"), trailing=""):
    def num(v):
        return repr(float(v)).replace(".", decimal)

    with open(path, "w") as f:
        f.write(delimiter.join(["point", *robot.joint_names, *extra]) + trailing + "\n")
        for k, (g, row) in enumerate(zip(ds.group, ds.angles)):
            f.write(delimiter.join([ds.labels[g], *(num(v) for v in row), *(num(0.01 * k) for _ in extra)]) + trailing + "\n")


@pytest.mark.parametrize("extra", [("panda_finger_joint1", "panda_finger_joint2"), ("time",), ("%time", "field.header.stamp"),
                                   ("header.stamp.sec", "header.stamp.nanosec", "panda_finger_joint1")])
def test_joint_states_columns_ignored_with_one_note(extra, panda_session, tmp_path):
    from urdfcal.session.data import read_session

    robot, s = panda_session
    path = tmp_path / "js.csv"
    _joint_states_export(path, robot, s.dataset, extra=extra)
    ds = read_session(path, robot)
    assert np.array_equal(ds.angles, s.dataset.angles) and ds.labels == s.dataset.labels
    assert len(ds.warnings) == 1 and ds.warnings[0].startswith(f"{path}:1: ignored") and all(e in ds.warnings[0] for e in extra)


def test_unknown_columns_named_with_the_chain_joints(panda_session, tmp_path, capsys):
    robot, s = panda_session
    path = tmp_path / "js.csv"
    _joint_states_export(path, robot, s.dataset, extra=("gripper_width", "panda_finger_joint1", "temperature"))
    out = tmp_path / "cal.urdf"
    err = _one_line_exit_2(capsys, ["calibrate", "panda", "--data", str(path), "--out", str(out)])
    assert "unknown columns 'gripper_width', 'temperature'" in err and "chain joints: panda_joint1, panda_joint2" in err
    assert "panda_finger_joint1" not in err and not out.exists()


@pytest.mark.parametrize("delimiter,decimal,trailing", [(";", ",", ""), (";", ",", ";"), ("\t", ",", ""), (",", ".", ",")])
def test_excel_csv_variants_read_exactly(delimiter, decimal, trailing, panda_session, tmp_path):
    from urdfcal.session.data import read_session

    robot, s = panda_session
    path = tmp_path / "excel.csv"
    _joint_states_export(path, robot, s.dataset, delimiter=delimiter, decimal=decimal, extra=(), trailing=trailing)
    ds = read_session(path, robot)
    assert np.array_equal(ds.angles, s.dataset.angles) and ds.labels == s.dataset.labels and ds.warnings == []


def test_assess_reads_a_distances_file(tmp_path, capsys):
    from urdfcal.design import simulate
    from urdfcal.session.data import write_csv

    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(2), points=3, orientations=8)
    write_csv(tmp_path / "d.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    (tmp_path / "dist.csv").write_text(f"a,b,metres\n{d.a},{d.b},{d.metres!r}\n")
    assert main(["assess", "ur5", "--data", str(tmp_path / "d.csv"), "--distances", str(tmp_path / "dist.csv")]) == 0
    assert "3 points, 1 known distance(s)" in capsys.readouterr().out
    (tmp_path / "dist.csv").write_text(f"a,b,metres\n{d.a},nowhere,{d.metres!r}\n")
    argv = ["assess", "ur5", "--data", str(tmp_path / "d.csv"), "--distances", str(tmp_path / "dist.csv")]
    err = _one_line_exit_2(capsys, argv)
    assert "dist.csv:2" in err and "nowhere" in err


# --- 15: the Python API validates like the CLI ----------------------------------------------------

@pytest.fixture(scope="module")
def ur5_session():
    from urdfcal.design import simulate

    robot = load_robot("ur5")
    return robot, simulate.simulate_session(robot, np.random.default_rng(4), points=3, orientations=8).dataset


def test_dataset_is_read_only(ur5_session):
    _, ds = ur5_session
    before = ds.angles.copy()
    for array in (ds.angles, ds.group, ds.lines):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0
    with pytest.raises(TypeError, match="immutable"):
        ds.labels.append("p9")
    with pytest.raises(TypeError, match="immutable"):
        ds.labels[0] = "x"
    with pytest.raises(TypeError, match="immutable"):
        ds.distances.append(("p0", "p1", 0.1))
    assert np.array_equal(ds.angles, before) and ds.labels == ["p0", "p1", "p2"]
    # the caller's own array is copied, not frozen
    mine = np.array(ds.angles)
    from urdfcal.session.data import Dataset

    other = Dataset.from_arrays(mine, [ds.labels[g] for g in ds.group])
    mine[0, 0] = 99.0
    assert other.angles[0, 0] == before[0, 0]


@pytest.mark.parametrize("columns", [5, 7, "empty"])
def test_calibrate_refuses_a_dataset_of_another_shape(columns, ur5_session):
    from urdfcal.errors import DataError
    from urdfcal.fit.calibration import calibrate
    from urdfcal.session.data import Dataset

    robot, ds = ur5_session
    if columns == "empty":
        bad = Dataset.from_arrays(np.zeros((0, 6)), [])
        message = "no samples"
    else:
        angles = ds.angles[:, :5] if columns == 5 else np.hstack([ds.angles, np.zeros((ds.n_samples, 1))])
        bad = Dataset.from_arrays(angles, [ds.labels[g] for g in ds.group])
        message = f"dataset=: {columns} joint columns, but the chain of robot 'ur5' has 6 joints"
    with pytest.raises(DataError, match=message):
        calibrate(robot, bad)


def test_wrong_argument_types_name_the_argument(ur5_session, tmp_path):
    from urdfcal.errors import CalibrationError, DataError
    from urdfcal.fit.calibration import calibrate
    from urdfcal.session.data import Dataset, read_session

    robot, ds = ur5_session
    cases = [
        (lambda: calibrate("ur5", ds), RobotError, "robot= must be a Robot"),
        (lambda: calibrate(robot, ds.angles), DataError, "dataset= must be a Dataset"),
        (lambda: calibrate(robot, ds, prior=0.1), CalibrationError, "prior= must be a Prior"),
        (lambda: calibrate(robot, ds, max_iterations=0), CalibrationError, "max_iterations=0"),
        (lambda: read_session(123, robot), DataError, "path= must be a file path"),
        (lambda: read_session(tmp_path / "x.csv", "ur5"), RobotError, "robot= must be a Robot"),
        (lambda: read_session(tmp_path / "x.csv", robot, degrees="yes"), DataError, "degrees='yes'"),
        (lambda: read_session(tmp_path / "x.csv", robot, distances=0.05), DataError, "distances= must be a list"),
        (lambda: load_robot(5), RobotError, "spec= must be"),
        (lambda: load_robot("ur5", tool_frame=3), RobotError, "tool_frame= must be a frame name"),
        (lambda: load_robot("ur5", options={"package_dirs": ()}), RobotError, "options= must be a LoadOptions"),
        (lambda: Dataset.from_arrays([["a"] * 6] * 2, ["p0", "p0"]), DataError, "angles= is not a numeric array"),
        (lambda: Dataset(ds.angles, ds.group, "p0p1p2", ds.lines), DataError, "labels= must be a list"),
        (lambda: Dataset(ds.angles, ds.group + 0.5, ds.labels, ds.lines), DataError, "group= must hold integer"),
    ]
    for call, kind, message in cases:
        with pytest.raises(kind, match=message):
            call()
    assert load_robot(Path(load_robot("ur5").urdf_path), tool_frame="tool0").n_joints == 6  # a Path is a path


# --- 16, 19: bags and streams ---------------------------------------------------------------------

@pytest.mark.parametrize("head", [b"\x92", b"\x89MCAP0\r\n", b"SQLite format 3\x00", b"#ROSBAG V2.0\n"])
@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3"])
def test_garbage_bag_is_one_line(head, suffix, tmp_path, capsys):
    rng = np.random.default_rng(len(head) + len(suffix))
    bag = tmp_path / f"garbage{suffix}"
    bag.write_bytes(head + rng.bytes(2000))
    out = tmp_path / "o.csv"
    err = _one_line_exit_2(capsys, ["import-bag", "ur5", str(bag), "--out", str(out)])
    assert str(bag) in err and not out.exists()


def test_bag_time_stamps_jumping_back_are_refused_like_a_stream(tmp_path, capsys):
    from urdfcal.session import bags

    robot = load_robot("ur5")
    recorded = 1_700_000_000_000_000_000 + np.arange(300, dtype=np.int64) * 10_000_000
    ns = recorded.copy()
    ns[150:] -= 2_000_000_000  # the publisher's clock reset 1.5 s in: its stamps go back by 2 s
    positions = np.random.default_rng(0).normal(0, 0.01, (300, 6))
    bag = tmp_path / "back_mcap"
    bags.write_joint_states(bag, "mcap", "/joint_states", recorded, robot.joint_names, positions, header_ns=ns)
    out = tmp_path / "o.csv"
    err = _one_line_exit_2(capsys, ["import-bag", "ur5", str(bag), "--out", str(out)])
    assert "sample 151" in err and "before the previous" in err and not out.exists()
    stream = tmp_path / "s.csv"
    lines = ["time," + ",".join(robot.joint_names)] + [
        f"{float(t)!r}," + ",".join(repr(float(v)) for v in p) for t, p in zip((ns - ns[0]) * 1e-9, positions)]
    stream.write_text("\n".join(lines) + "\n")
    err = _one_line_exit_2(capsys, ["import-stream", "ur5", str(stream), "--out", str(out)])
    assert "does not increase" in err and "np.float64" not in err and f"{stream}:152" in err


# --- 17, 22: one clear line for a bad URDF; processing instructions load ---------------------------

def _ur5_text():
    from urdfcal.model.robot import bundled_urdf

    return bundled_urdf("ur5").read_text()


BAD_URDFS = {
    "duplicate joint": (lambda t: t.replace('name="wrist_2_joint"', 'name="wrist_1_joint"'),
                        "two <joint> elements are named 'wrist_1_joint'"),
    "duplicate link": (lambda t: t.replace('<link name="wrist_2_link">', '<link name="wrist_1_link">', 1),
                       "two <link> elements are named 'wrist_1_link'"),
    "nan origin": (lambda t: t.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159"/>',
                                       '<origin rpy="0.0 0.0 0.0" xyz="0.0 nan 0.089159"/>', 1),
                   "joint 'shoulder_pan_joint': origin xyz='0.0 nan 0.089159' is not three finite numbers"),
    "1e400 origin": (lambda t: t.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159"/>',
                                         '<origin rpy="0.0 1e400 0.0" xyz="0.0 0.0 0.089159"/>', 1),
                     "joint 'shoulder_pan_joint': origin rpy='0.0 1e400 0.0' is not three finite numbers"),
    "nan limit": (lambda t: t.replace('lower="-6.28318530718"', 'lower="nan"', 1), "limit lower='nan' is not a finite number"),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdf_named_in_one_line_before_pinocchio(case, tmp_path, capfd):
    edit, message = BAD_URDFS[case]
    text = _ur5_text()
    bad = edit(text)
    assert bad != text, "the edit must apply"
    path = tmp_path / "bad.urdf"
    path.write_text(bad)
    rc = main(["dh", str(path), "--base-frame", "base", "--tool-frame", "tool0"])
    captured = capfd.readouterr()  # file descriptors: urdfdom writes to the C stderr
    assert rc == 2 and captured.err.strip().count("\n") == 0, captured.err
    assert message in captured.err and "Pinocchio" not in captured.err


@pytest.mark.parametrize("where", ["before robot", "inside robot", "stylesheet first"])
def test_processing_instruction_kept_and_loaded(where, tmp_path, capsys):
    from urdfcal.design import simulate
    from urdfcal.session.data import write_csv

    text = _ur5_text()
    pi = '<?xml-stylesheet type="text/xsl" href="robot.xsl"?>'
    if where == "before robot":
        text = text.replace('<robot name="ur5"', pi + '\n<robot name="ur5"', 1)
    elif where == "inside robot":
        text = text.replace('<link name="world"/>', '<link name="world"/>' + pi, 1) if '<link name="world"/>' in text else \
            text.replace("<link name=\"base_link\">", pi + "<link name=\"base_link\">", 1)
    else:
        text = text.replace('<?xml version="1.0" encoding="utf-8"?>', '<?xml version="1.0" encoding="utf-8"?>' + pi, 1)
    assert pi in text
    path = tmp_path / "pi.urdf"
    path.write_text(text)
    robot = load_robot(str(path), "base", "tool0")
    assert robot.n_joints == 6
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=4, orientations=12)
    write_csv(tmp_path / "d.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    out = tmp_path / "cal.urdf"
    assert main(["calibrate", str(path), "--base-frame", "base", "--tool-frame", "tool0", "--data", str(tmp_path / "d.csv"),
                 "--distance", d.a, d.b, repr(d.metres), "--out", str(out)]) == 0
    assert pi in out.read_text()  # kept in the output
    assert load_robot(str(out), "base", "tool0").n_joints == 6


def test_corrupt_meshes_are_named_and_the_others_still_drawn(tmp_path):
    from urdfcal.outputs import viz

    stl = ("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.05 0 0\nvertex 0 0.05 0\nendloop\nendfacet\n"
           "endsolid t\n")
    (tmp_path / "good.stl").write_text(stl)
    (tmp_path / "bad.stl").write_bytes(b"\x92" + np.random.default_rng(0).bytes(500))
    (tmp_path / "bad.dae").write_bytes(b"<?xml version='1.0'?><notcollada/>")
    visual = '<visual><geometry><mesh filename="{}"/></geometry></visual>'
    text = f"""<robot name="m">
  <link name="base">{visual.format("good.stl")}</link>
  <link name="l1">{visual.format("bad.stl")}</link>
  <link name="tip">{visual.format("bad.dae")}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="tip"/><origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""
    (tmp_path / "m.urdf").write_text(text)
    robot = load_robot(str(tmp_path / "m.urdf"), tool_frame="tip")
    notes = viz.mesh_notes(robot)
    assert len(notes) == 1 and "2 mesh file(s) corrupt" in notes[0] and "bad.stl" in notes[0] and "bad.dae" in notes[0]
    geom = viz.visual_geometry(robot, robot.model, ghost=False)
    kinds = sorted(type(obj.geometry).__name__ for obj in geom.geometryObjects)
    assert kinds.count("Sphere") == 2 and len(kinds) == 3
    assert any(obj.meshPath.endswith("good.stl") for obj in geom.geometryObjects)


# --- 18: signals while outputs are created; huge URDFs -------------------------------------------

@pytest.fixture(scope="module")
def ur5_csv(tmp_path_factory):
    from urdfcal.design import simulate
    from urdfcal.session.data import write_csv

    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=4, orientations=12)
    path = tmp_path_factory.mktemp("sig") / "d.csv"
    write_csv(path, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    return path, ["--distance", d.a, d.b, repr(d.metres)]


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP", "SIGINT"])
@pytest.mark.parametrize("moment", ["folder created", "temporary file created"])
def test_signal_while_plots_are_created_leaves_nothing(signame, moment, ur5_csv, tmp_path, monkeypatch, capsys):
    """The signal is sent by the process to itself right after the folder (or the first temporary
    file) exists, the worst moment: nothing of the run may stay behind."""
    import os
    import signal
    import tempfile

    signum = getattr(signal, signame)
    data, dist = ur5_csv
    work = tmp_path / "work"
    work.mkdir()
    plots, out = work / "plots", work / "cal.urdf"
    sent = []
    if moment == "folder created":
        real_mkdir = Path.mkdir

        def mkdir(self, *args, **kwargs):
            real_mkdir(self, *args, **kwargs)
            if self == plots and not sent:
                sent.append(os.kill(os.getpid(), signum))
        monkeypatch.setattr(Path, "mkdir", mkdir)
    else:
        real_mkstemp = tempfile.mkstemp

        def mkstemp(*args, **kwargs):
            made = real_mkstemp(*args, **kwargs)
            if not sent:
                sent.append(os.kill(os.getpid(), signum))
            return made
        monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    rc = main(["calibrate", "ur5", "--data", str(data), *dist, "--out", str(out), "--plots", str(plots)])
    assert sent and rc == 128 + signum, (sent, rc, capsys.readouterr().err[-300:])
    assert sorted(p.name for p in work.iterdir()) == [], "no folder, temporary file or output left"


def test_urdf_with_too_many_links_refused_quickly(tmp_path, capsys):
    import time

    from urdfcal.model.robot import MAX_LINKS

    n = MAX_LINKS + 1
    parts = ['<robot name="scene">', '<link name="l0"/>']
    parts += [f'<link name="l{k}"/><joint name="f{k}" type="fixed"><parent link="l{k - 1}"/><child link="l{k}"/></joint>'
              for k in range(1, n)]
    (tmp_path / "big.urdf").write_text("\n".join(parts + ["</robot>"]))
    t0 = time.perf_counter()
    err = _one_line_exit_2(capsys, ["dh", str(tmp_path / "big.urdf"), "--tool-frame", "l5"])
    assert time.perf_counter() - t0 < 60.0  # refused before the chain is built: a bound for a hang, generous under load
    assert f"{n} links" in err and f"at most {MAX_LINKS}" in err


# --- 19: small ones ---------------------------------------------------------------------------------

@pytest.mark.parametrize("arm,seed", [("ur5", 0), ("ur5", 1), ("panda", 2)])
def test_huge_tolerance_is_accepted_like_no_prior(arm, seed):
    """A 1 km length tolerance (or 1e6 deg angles) means "unconstrained": the session whose plain
    least-squares fit is accepted must not be refused as unable to determine a parameter, and the
    fit's claim holds against the simulated truth."""
    from urdfcal.design import simulate
    from urdfcal.fit import identify
    from urdfcal.fit.calibration import Prior, calibrate

    robot = load_robot(arm)
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=4, orientations=12)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    plain = calibrate(robot, ds, Prior(enabled=False))
    for prior in (Prior(xyz=1e3), Prior(rpy=1e4, offset=1e4)):
        result = calibrate(robot, ds, prior)
        assert len(result.identified_names) == len(plain.identified_names)  # the same rank
        true_rms = simulate.held_out_error(robot, result.model.tips, s.truth, np.random.default_rng(7))["rms"]
        assert true_rms < 3 * result.quality.predicted_workspace_rms + 1e-4, (true_rms, result.quality.predicted_workspace_rms)
    from urdfcal.fit.calibration import PriorModel
    from urdfcal.model import dh

    scales = PriorModel.of(robot, dh.chain_from_robot(robot), Prior(xyz=1e3)).scales
    weights = identify.selection_weights(robot.n_joints, scales)
    assert weights.max() <= 0.2 and weights[1] == pytest.approx(0.05)


def test_trailing_slash_out_refused(tmp_path, capsys):
    from urdfcal.errors import OutputError
    from urdfcal.files import OutputPlan

    out = str(tmp_path / "cal.urdf") + "/"
    rc = main(["plan", "ur5", "--tcp", "0", "0", "0.1", "--no-collision", "--out", out])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "ends with '/'" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    with OutputPlan([]) as plan, pytest.raises(OutputError, match="names a folder"):
        plan.file(out)


def test_radians_file_given_degrees_gets_the_units_hint(ur5_session, tmp_path, capsys):
    from urdfcal.session.data import write_csv

    robot, ds = ur5_session
    write_csv(tmp_path / "rad.csv", ds, robot.joint_names)
    err = _one_line_exit_2(capsys, ["calibrate", "ur5", "--data", str(tmp_path / "rad.csv"), "--degrees",
                                    "--out", str(tmp_path / "c.urdf")])
    assert "tool tip (TCP) cannot be determined" in err and "drop --degrees" in err


# --- 21: package:///NAME (three slashes) -------------------------------------------------------------

def test_three_slash_package_uri_resolves_like_pinocchio(tmp_path):
    import os
    import xml.etree.ElementTree as ET

    from urdfcal.model.packages import PackageResolver, package_name
    from urdfcal.model.robot import bundled_urdf
    from urdfcal.outputs import viz

    assert package_name("package:///talos_data/meshes/x.stl") == ("talos_data", "meshes/x.stl")
    assert package_name("package://talos_data/meshes/x.stl") == ("talos_data", "meshes/x.stl")
    pkg = tmp_path / "ws" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    resolver = PackageResolver(tmp_path, (("my_robot", pkg),))
    assert resolver.resolve("package:///my_robot/meshes/a.stl") == pkg / "meshes" / "a.stl"
    # example-robot-data's talos_full: every mesh is found, as Pinocchio finds them
    robot = load_robot("talos_full", tool_frame="gripper_left_base_link")
    assert "package:///" in bundled_urdf("talos_full").read_text()
    assert viz.mesh_notes(robot) == []
    # Pinocchio's rule (and ROS's): each package folder + "/" + what follows package://
    share = str(bundled_urdf("talos_full").parents[4])  # …/share, holding example-robot-data/
    root = ET.parse(bundled_urdf("talos_full")).getroot()
    uris = [m.get("filename") for v in root.iter("visual") for m in v.iter("mesh")]
    ours = [m.get("filename") for v in ET.fromstring(viz.visual_description(robot).xml).iter("visual") for m in v.iter("mesh")]
    assert len(uris) == len(ours) > 20
    assert ours == [os.path.normpath(share + "/" + u[len("package://"):]) for u in uris]


# --- 23: simulate is bounded in time on every chain ----------------------------------------------------

def test_simulate_search_is_time_bounded_and_says_how_far_it_got(capsys):
    import time

    from urdfcal.design import simulate
    from urdfcal.errors import CalibrationError

    assert simulate.SEARCH_SECONDS <= 8.0  # the whole command stays within about 10 s
    robot = load_robot("romeo", "base_link", "r_sole")  # took 130 s before the bound
    t0 = time.process_time()
    with pytest.raises(CalibrationError, match=r"found 0 of 4 fixed points .* in 0\.5 s \(the best of \d+ candidate"):
        simulate.simulate_session(robot, np.random.default_rng(0), search_seconds=0.5)
    assert time.process_time() - t0 < 3.0
    # arms that work are far inside the bound
    ur5 = load_robot("ur5")
    t0 = time.process_time()
    simulate.simulate_session(ur5, np.random.default_rng(0), points=4, orientations=12)
    assert time.process_time() - t0 < simulate.SEARCH_SECONDS / 4


def test_viewer_zmq_port_is_unbound_once_the_page_is_built():
    import re
    import socket
    import time

    from urdfcal.outputs import viz

    with viz.LocalServer(page="<p>the page</p>") as server:
        zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
        web_port = int(re.search(r":(\d+)/", server.web_url).group(1))
        probe = socket.socket()
        with pytest.raises(OSError):  # bound while the scene may still be sent
            probe.bind(("127.0.0.1", zmq_port))
        probe.close()
        server.close_zmq()
        free = False
        for _ in range(50):  # libzmq releases the socket in its own I/O thread, shortly after
            probe = socket.socket()
            try:
                probe.bind(("127.0.0.1", zmq_port))  # free: no local process can command the viewer
                free = True
                break
            except OSError:
                time.sleep(0.1)
            finally:
                probe.close()
        assert free
        with socket.create_connection(("127.0.0.1", web_port), timeout=5) as s:  # the page is still served
            s.sendall(f"GET /view HTTP/1.1\r\nHost: 127.0.0.1:{web_port}\r\n\r\n".encode())
            assert b" 200 " in s.recv(200)
        assert server.zmq_url is None
        with pytest.raises(RuntimeError, match="ZMQ port"):
            server.visualizer()
