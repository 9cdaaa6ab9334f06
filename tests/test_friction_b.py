"""Issue 24 items 9, 11, 12, 13, 20, 24: each checked against an independent ground truth."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from urdfcal.cli.main import main
from urdfcal.model.robot import load_robot

# --- item 20: the `dh` text table describes the chain (base and tool included) ---------------

MOUNTED_ARM = """<?xml version="1.0"?>
<robot name="mounted">
  <link name="world"/>
  <link name="table"/>
  <joint name="world_table" type="fixed"><parent link="world"/><child link="table"/>
    <origin xyz="0.7 -0.3 0.82" rpy="0.1 -0.2 2.5"/></joint>
  <link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="flange"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="table"/><child link="l1"/>
    <origin xyz="0.01 0.02 0.15" rpy="0 0 0.3"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.0 0.1" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0.003 0.0" rpy="0 0.002 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.3 0.0 0.02" rpy="-1.2 0.1 0"/><axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="1" velocity="1"/>
    </joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="flange"/>
    <origin xyz="0.0 0.1 0.05" rpy="0.7 0 0"/><axis xyz="0 0 1"/>$LIMIT</joint>
  <joint name="flange_tip" type="fixed"><parent link="flange"/><child link="tip"/>
    <origin xyz="0.02 -0.01 0.12" rpy="0.4 1.1 -0.6"/></joint>
</robot>
""".replace("$LIMIT", '<limit lower="-3" upper="3" effort="1" velocity="1"/>')

NUMBER = r"-?\d+\.\d+"


def parse_dh_text(text: str):
    """(rows of (type, theta, d, a, alpha, beta or None), T_base, T_tool) from `urdfcal dh` text."""
    rows, base, tool = [], None, None
    for line in text.splitlines():
        m = re.match(rf"# (base|tool) \(.*\): xyz ({NUMBER}) ({NUMBER}) ({NUMBER})  rpy ({NUMBER}) ({NUMBER}) ({NUMBER})$", line)
        if m:
            v = [float(x) for x in m.groups()[1:]]
            T = np.eye(4)
            T[:3, :3] = pin.rpy.rpyToMatrix(*v[3:])
            T[:3, 3] = v[:3]
            base, tool = (T, tool) if m.group(1) == "base" else (base, T)
            continue
        if line.startswith("#") or line.split()[:2] == ["joint", "type"]:
            continue
        f = line.split()
        rows.append((f[1], *[float(x) for x in f[2:6]], None if f[6] == "-" else float(f[6])))
    return rows, base, tool


def text_fk(rows, base, tool, q):
    """Standard DH with Hayati beta: base · Π Rz(θ+q) Tz(d) Tx(a) Rx(α) Ry(β) · tool, written here."""
    def rz(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def ry(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, 0, s, 0], [0, 1.0, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])

    def tr(x, z):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    T = base.copy()
    for (kind, theta, d, a, alpha, beta), qk in zip(rows, q):
        if kind == "prismatic":
            T = T @ rz(theta) @ tr(0, d + qk)
        else:
            T = T @ rz(theta + qk) @ tr(0, d)
        T = T @ tr(a, 0) @ rx(alpha) @ ry(beta or 0.0)
    return T @ tool


@pytest.mark.parametrize("case", ["mounted", "ur5-ee_link"])
def test_dh_text_reproduces_the_chain(case, tmp_path, capsys):
    if case == "mounted":
        urdf = tmp_path / "mounted.urdf"
        urdf.write_text(MOUNTED_ARM)
        spec, base, tool = str(urdf), "world", "tip"
    else:  # the tool rotation that used to be dropped (ee_link is turned against tool0)
        spec, base, tool = "ur5", "world", "ee_link"
    assert main(["dh", spec, "--base-frame", base, "--tool-frame", tool]) == 0
    rows, T_base, T_tool = parse_dh_text(capsys.readouterr().out)
    robot = load_robot(spec, base, tool)
    assert len(rows) == robot.n_joints
    if case == "mounted":
        assert np.linalg.norm(T_base[:3, 3]) > 0.5  # the table mount is in the printed base
    q = robot.random_angles(np.random.default_rng(7), 20)
    truth = robot.frame_poses(q)  # Pinocchio
    for qi, Ti in zip(q, truth):
        T = text_fk(rows, T_base, T_tool, qi)
        assert np.abs(T[:3, 3] - Ti[:3, 3]).max() < 1e-9
        assert np.abs(T[:3, :3] - Ti[:3, :3]).max() < 1e-9


# --- item 11: UR e-Series from UR's published DH tables; a UR kinematics YAML as the nominal ---

# Universal Robots, "DH parameters for calculations of kinematics and dynamics" (standard DH,
# theta = 0, alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]): d1, a2, a3, d4, d5, d6 in metres.
UR_PUBLISHED = {
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}


def published_fk(model: str, q: np.ndarray) -> np.ndarray:
    """UR's standard DH forward kinematics, base -> flange (tool0), written out here."""
    d1, a2, a3, d4, d5, d6 = UR_PUBLISHED[model]
    d, a = [d1, 0, 0, d4, d5, d6], [0, a2, a3, 0, 0, 0]
    alpha = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    T = np.eye(4)
    for k in range(6):
        ct, st, ca, sa = np.cos(q[k]), np.sin(q[k]), np.cos(alpha[k]), np.sin(alpha[k])
        T = T @ np.array([[ct, -st * ca, st * sa, a[k] * ct], [st, ct * ca, -ct * sa, a[k] * st],
                          [0, sa, ca, d[k]], [0, 0, 0, 1]])
    return T


@pytest.mark.parametrize("model", sorted(UR_PUBLISHED))
def test_ur_e_series_profiles_match_the_published_dh_table(model):
    robot = load_robot(model)
    assert robot.joint_names[0] == "shoulder_pan_joint" and robot.n_joints == 6
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (25, 6))
    for qi, T in zip(q, robot.frame_poses(q)):
        np.testing.assert_allclose(T, published_fk(model, qi), atol=1e-12)


# ur_description's config/ur5e/default_kinematics.yaml (UR's own layout of the same table)
UR5E_DEFAULT_KINEMATICS = """kinematics:
  shoulder: {x: 0, y: 0, z: 0.1625, roll: -0, pitch: 0, yaw: -0}
  upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796327, pitch: 0, yaw: -0}
  forearm: {x: -0.425, y: 0, z: 0, roll: -0, pitch: 0, yaw: -0}
  wrist_1: {x: -0.3922, y: 0, z: 0.1333, roll: -0, pitch: 0, yaw: -0}
  wrist_2: {x: 0, y: -0.0997, z: -2.044881182297852e-11, roll: 1.570796327, pitch: 0, yaw: -0}
  wrist_3: {x: 0, y: 0.09959999999999999, z: -2.042830148012698e-11, roll: 1.570796326589793,
            pitch: 3.141592653589793, yaw: 3.141592653589793}
  hash: calib_12788084448423163542
"""


def test_ur_default_kinematics_yaml_is_the_dh_table(tmp_path):
    from urdfcal.model.robot import LoadOptions

    path = tmp_path / "default_kinematics.yaml"
    path.write_text(UR5E_DEFAULT_KINEMATICS)
    robot = load_robot("ur5e", options=LoadOptions(ur_kinematics=path))
    assert path.resolve() in robot.source_files  # an input: never overwritten
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (25, 6))
    for qi, T in zip(q, robot.frame_poses(q)):
        np.testing.assert_allclose(T, published_fk("ur5e", qi), atol=2e-9)  # the file rounds pi/2 to 1e-9


def test_factory_calibration_becomes_the_nominal_robot(tmp_path, capsys):
    """simulate a perturbed ur5e, write its true geometry as UR's YAML, load it back: FK = the truth."""
    sim, yaml_path = tmp_path / "sim", tmp_path / "factory.yaml"
    assert main(["simulate", "ur5e", "--out", str(sim), "--seed", "2", "--points", "3", "--orientations", "6"]) == 0
    assert main(["export", "ur5e", "--calibrated", str(sim / "true.urdf"), "--format", "ur-kinematics",
                 "--out", str(yaml_path)]) == 0
    from urdfcal.model.robot import LoadOptions

    true = load_robot(str(sim / "true.urdf"), "base", "tool0")
    nominal = load_robot("ur5e")
    factory = load_robot("ur5e", options=LoadOptions(ur_kinematics=yaml_path))
    q = nominal.random_angles(np.random.default_rng(5), 30)
    gap = np.abs(factory.frame_poses(q)[:, :3, 3] - true.frame_poses(q)[:, :3, 3]).max()
    nominal_gap = np.abs(nominal.frame_poses(q)[:, :3, 3] - true.frame_poses(q)[:, :3, 3]).max()
    assert gap < 1e-9 < 1e-4 < nominal_gap  # the YAML carries the (mm-sized) error exactly
    capsys.readouterr()
    # another model's file is refused, one line naming the flag, exit 2
    other = tmp_path / "ur10e.yaml"
    other.write_text(UR5E_DEFAULT_KINEMATICS.replace("-0.425", "-0.6127").replace("-0.3922", "-0.57155"))
    assert main(["dh", "ur5e", "--kinematics", str(other)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--kinematics" in err and "another arm model" in err
    assert main(["dh", "ur5", "--kinematics", str(yaml_path)]) == 2  # a UR5e's file for a UR5 (CB3): another model
    assert "another arm model" in capsys.readouterr().err
    assert main(["dh", "panda", "--kinematics", str(yaml_path)]) == 2  # not a UR arm: said so
    assert "UR DH profile" in capsys.readouterr().err


@pytest.mark.parametrize("model", ["ur3", "ur5", "ur10"])
def test_cb3_factory_calibration_becomes_the_nominal_robot(model, tmp_path, capsys):
    """The CB3 arms take their controller's YAML too: a perturbed arm (simulate) written as UR's
    YAML and loaded back with --kinematics has the true arm's FK, against example-robot-data's
    URDF (the default nominal) off by millimetres; the profile's table is UR's published one."""
    from urdfcal.model.robot import LoadOptions

    sim, yaml_path = tmp_path / "sim", tmp_path / "factory.yaml"
    assert main(["simulate", model, "--out", str(sim), "--seed", "2", "--points", "3", "--orientations", "6"]) == 0
    assert main(["export", model, "--calibrated", str(sim / "true.urdf"), "--format", "ur-kinematics",
                 "--out", str(yaml_path)]) == 0
    true = load_robot(str(sim / "true.urdf"), "base", "tool0")
    nominal = load_robot(model)
    factory = load_robot(model, options=LoadOptions(ur_kinematics=yaml_path))
    assert nominal.urdf_path.name == f"{model}_robot.urdf" and yaml_path.resolve() in factory.source_files
    assert factory.joint_names == nominal.joint_names
    q = nominal.random_angles(np.random.default_rng(5), 30)
    gap = np.abs(factory.frame_poses(q)[:, :3, 3] - true.frame_poses(q)[:, :3, 3]).max()
    nominal_gap = np.abs(nominal.frame_poses(q)[:, :3, 3] - true.frame_poses(q)[:, :3, 3]).max()
    assert gap < 1e-9 < 1e-4 < nominal_gap
    from urdfcal.model.robot import PROFILES_DIR, read_profile

    table = read_profile(PROFILES_DIR / f"{model}.toml").ur_dh
    from test_robots import UR_PUBLISHED as CB3_PUBLISHED

    d1, a2, a3, d4, d5, d6 = CB3_PUBLISHED[model]
    np.testing.assert_allclose(table.d, [d1, 0, 0, d4, d5, d6], atol=1e-12)
    np.testing.assert_allclose(table.a, [0, a2, a3, 0, 0, 0], atol=1e-12)
    capsys.readouterr()


@pytest.mark.parametrize("name, expect", [("ur5e", None), ("UR10E", None), ("franka", "'fr3'"), ("fr3", None),
                                          ("ur20", "ur5e")])
def test_robot_names_get_a_useful_answer(name, expect, capsys):
    code = main(["dh", name])
    err = capsys.readouterr().err
    if expect is None:
        assert code == 0
    else:
        assert code == 2 and expect in err and "did you mean" not in err


# --- item 9: advice names the frame of its tilt axis, and is not given when it changes nothing ---

def _assess_weak(min_gain, monkeypatch):
    from urdfcal.design import plan, simulate

    monkeypatch.setattr(plan, "MIN_ADVICE_GAIN", min_gain)
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(3), points=2, orientations=6)
    return plan.assess(robot, s.dataset).weak


def test_advice_names_the_base_axis_and_skips_useless_poses(monkeypatch):
    weak = _assess_weak(0.05, monkeypatch)
    advised = [w for w in weak if w.advice.startswith("add orientations")]
    assert advised, "this thin session should get pose advice"
    for w in advised:
        assert re.search(r"tilted about the base [xy] axis \([xy] of frame 'base'", w.advice)
        assert float(re.search(r"by about (\d+\.\d+)\)", w.advice).group(1)) >= 0.05
    # a pose worth less than the threshold is never advised: with a threshold above every gain,
    # only the fallback is left
    gains = [float(re.search(r"by about (\d+\.\d+)\)", w.advice).group(1)) for w in advised]
    weak_hi = _assess_weak(max(gains) + 1.0, monkeypatch)
    assert all(not w.advice.startswith("add orientations") for w in weak_hi)


# --- item 13: CLI consistency ---------------------------------------------------------------

def test_version_text_is_the_installed_version():
    from importlib import metadata

    from urdfcal.cli.commands import version_text

    text = version_text()
    assert text.startswith(f"urdfcal {metadata.version('urdfcal')} (") and f"pinocchio {pin.__version__}" in text


@pytest.mark.parametrize("command", ["calibrate", "view", "evaluate", "export"])
@pytest.mark.parametrize("flag", ["--tcp-frame", "--tcp-name"])
def test_one_tcp_option_name_everywhere(command, flag):
    from urdfcal.cli.main import build_parser

    extra = {"calibrate": ["--data", "d.csv", "--out", "o.urdf"], "view": ["--data", "d.csv", "--calibrated", "c.urdf"],
             "evaluate": ["--data", "d.csv", "--calibrated", "c.urdf"],
             "export": ["--format", "origins", "--out", "o.yaml", "--calibrated", "c.urdf"]}[command]
    args = build_parser().parse_args([command, "ur5", *extra, flag, "probe"])
    assert args.tcp_frame == "probe"


@pytest.mark.parametrize("command, has", [("calibrate", True), ("view", True), ("dh", False), ("simulate", False),
                                          ("evaluate", False), ("export", False), ("plan", False), ("assess", False),
                                          ("import-stream", False)])
def test_allow_mesh_dir_only_where_html_is_written(command, has):
    from urdfcal.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    assert any("--allow-mesh-dir" in a.option_strings for a in sub._actions) == has


def test_damped_line_refers_to_a_report_only_when_one_is_written():
    from urdfcal.fit.report import summary_lines

    report = {"samples": 10, "points": 2, "identified": [], "scale": "s", "tool_frame": "t", "tcp": [0, 0, 0],
              "criterion_before": 1.0, "criterion_after": 0.5, "rms_scatter_before_mm": 1.0, "rms_scatter_after_mm": 0.1,
              "noise_sigma_mm": 0.1, "predicted_tip_rms_mm": 0.2, "per_point": [], "distances": [],
              "damped": [{"data_to_prior": 0.1, "components": [{"name": "j2.a", "weight": 0.9}]}],
              "converged": True, "iterations": 3, "condition_number": 10.0, "outliers": [], "notes": [],
              "verdict": {"text": "GOOD"}}
    without = next(line for line in summary_lines(report) if "weakly observed" in line)
    assert "report" not in without and "j2.a" in without
    with_report = next(line for line in summary_lines(report, "r.json") if "weakly observed" in line)
    assert "see r.json 'damped'" in with_report


def test_plan_reports_progress_and_its_time(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "ur5", "--tcp", "0", "0", "0.1", "--points", "2", "--orientations", "6", "--pool", "20",
                 "--no-collision", "--out", str(out), "--verbose"]) == 0
    captured = capsys.readouterr()
    stages = [line for line in captured.err.splitlines() if line.startswith("plan: ")]
    assert any("candidate point 1 of" in s for s in stages) and any("comparing" in s for s in stages)
    assert re.search(r"planned 12 rows on 2 points in \d+\.\d s", captured.out)


def test_demo_real_says_where_the_recording_is(capsys):
    from pathlib import Path

    assert main(["demo", "--real"]) == 0
    out = capsys.readouterr().out
    folder = Path(re.search(r"the recording: (\S+) ", out).group(1))
    assert (folder / "front_center" / "hole_0.csv").is_file()
    assert f"urdfcal import-sockets {folder / 'front_center'}" in out


# --- items 12 and 24: plots, report page, 3-D view ------------------------------------------

def test_log_ticks_are_plain_text():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from urdfcal.outputs.plots import plain_log_ticks, power_of_ten_text

    assert [power_of_ten_text(v) for v in (1e-5, 2e-6, 1.0, 5e3)] == ["10⁻⁵", "2×10⁻⁶", "10⁰", "5×10³"]
    for lo, hi in ((3e-6, 4e-4), (9e-7, 3e-5), (1e-9, 1e-1)):
        with matplotlib.rc_context({"text.parse_math": False}):  # as render_plots draws
            fig, ax = plt.subplots()
            ax.semilogy([1, 2], [lo, hi])
            plain_log_ticks(ax)
            fig.canvas.draw()
            shown = [(t.get_position()[1], t.get_text()) for t in ax.get_yticklabels()
                     if t.get_text() and lo <= t.get_position()[1] <= hi]
            plt.close(fig)
        assert len(shown) >= 2 and all("$" not in text and "mathdefault" not in text for _, text in shown)
        for value, text in shown:  # the label reads back as the tick's value
            mantissa, _, power = text.rpartition("10")
            exponent = int(power.translate(str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789")))
            assert float(mantissa.rstrip("×") or 1) * 10.0**exponent == pytest.approx(value, rel=1e-9)


def test_report_page_shows_no_absolute_paths(tmp_path):
    from pathlib import Path

    from urdfcal.outputs.report_page import shown_path

    venv_file = load_robot("ur5").urdf_path
    assert shown_path(str(venv_file), tmp_path) == "ur5_robot.urdf"  # outside the folder: the name only
    inside = tmp_path / "robots" / "arm.urdf"
    assert shown_path(str(inside), tmp_path) == str(Path("robots") / "arm.urdf")


def test_calibrate_report_html_has_no_venv_path(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "ur5", "--out", "sim", "--points", "3", "--orientations", "8", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    distance = re.search(r"--distance (\S+) (\S+) (\S+)", out).groups()
    assert main(["calibrate", "ur5", "--data", "sim/data.csv", "--distance", *distance, "--out", "cal.urdf",
                 "--report-html", "report.html"]) == 0
    page = (tmp_path / "report.html").read_text()
    assert "(ur5_robot.urdf)" in page and "site-packages" not in page and str(tmp_path) not in page


TABLE_ARM = """<?xml version="1.0"?>
<robot name="on_table">
  <link name="world"/>
  <link name="table"><visual><origin xyz="0 0 -0.05"/><geometry><box size="1 1 0.1"/></geometry></visual></link>
  <joint name="world_table" type="fixed"><parent link="world"/><child link="table"/></joint>
  <link name="l1"><visual><geometry><cylinder radius="0.05" length="0.3"/></geometry></visual></link>
  <link name="l2"><visual><geometry><box size="0.3 0.05 0.05"/></geometry></visual></link>
  <link name="tip"><visual><geometry><sphere radius="0.02"/></geometry></visual></link>
  <link name="side"><visual><geometry><mesh filename="package://my_arm/meshes/side.stl"/></geometry></visual></link>
  <link name="lost"><visual><geometry><mesh filename="package://nowhere_pkg/meshes/lost.stl"/></geometry></visual></link>
  <joint name="j1" type="revolute"><parent link="table"/><child link="l1"/><origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="tip"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="table_side" type="fixed"><parent link="table"/><child link="side"/><origin xyz="0.4 0 0"/></joint>
  <joint name="table_lost" type="fixed"><parent link="table"/><child link="lost"/><origin xyz="-0.4 0 0"/></joint>
</robot>
"""


def test_links_outside_the_chain_are_neutral_and_mesh_hints_fit(tmp_path):
    from urdfcal.model.robot import LoadOptions
    from urdfcal.outputs import viz

    (tmp_path / "my_arm" / "meshes").mkdir(parents=True)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(TABLE_ARM)
    options = LoadOptions(package_dirs=(("my_arm", tmp_path / "my_arm"),))  # package found, side.stl is not in it
    robot = load_robot(str(urdf), "table", "tip", options)
    moved = viz.moved_by_chain(robot)
    by_link = {robot.model.names[j]: bool(moved[j]) for j in range(1, robot.model.njoints)}
    assert by_link == {"j1": True, "j2": True, "j3": True}  # fixed joints are merged: only the chain moves
    from urdfcal.session.data import Dataset

    angles = robot.random_angles(np.random.default_rng(0), 8)
    ds = Dataset(angles=angles, group=np.repeat([0, 1], 4), labels=["a", "b"], lines=np.arange(2, 10))
    scene, model = viz.scene_data(robot, ds, calibrated=robot)
    built = viz.build_scene(robot, model, scene)
    objects = [c for c in built.commands if c["type"] == "set_object"]
    other = [c["path"] for c in objects if c["path"].startswith("/meshcat/other/")]
    arm = [c["path"] for c in objects if c["path"].startswith("/meshcat/calibrated/")]
    assert any("table" in p for p in other) and not any("table" in p for p in arm)
    assert {g["name"] for g in built.data["ghost"]} == {p.rsplit("/", 1)[1] for p in arm}  # no ghost of the table
    colours = {c["path"]: c["object"]["materials"][0]["color"] for c in objects if c["path"].startswith("/meshcat/other/")}
    assert set(colours.values()) == {viz.OTHER_COLOR} and viz.OTHER_COLOR not in (viz.GHOST_COLOR, viz.CALIBRATED_COLOR)
    notes = viz.mesh_notes(robot)
    unknown = next(n for n in notes if "nowhere_pkg" in n)
    absent = next(n for n in notes if "side.stl" in n)
    assert "--package-dir nowhere_pkg=DIR" in unknown
    assert "--package-dir" not in absent and str(tmp_path / "my_arm" / "meshes" / "side.stl") in absent


@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_view_frames_every_cloud_and_labels_it(robot_name, tmp_path):
    """Headless Chromium at 1200x900 and 1000x800: every tip marker lies inside the window and
    right of the legend; each point's label (its legend row's name) is inside the window, right
    of its cloud's centre."""
    import shutil

    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium")
    if not chromium:
        pytest.skip("no Chromium on this machine")
    from urdfcal.design import simulate
    from urdfcal.fit.calibration import calibrate
    from urdfcal.outputs import viz

    robot = load_robot(robot_name)
    s = simulate.simulate_session(robot, np.random.default_rng(1), points=4, orientations=8)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(robot, s.dataset)
    scene, model = viz.scene_data(robot, s.dataset, result=result)
    page_path = tmp_path / "view.html"
    page_path.write_text(viz.static_page(robot, model, scene))
    measure = """() => {
      const THREE = MeshCat.THREE, rect = viewer.renderer.domElement.getBoundingClientRect();
      const screen = (o) => { const p = new THREE.Vector3(); o.getWorldPosition(p); p.project(viewer.camera);
        return [(p.x + 1) / 2 * rect.width, (1 - p.y) / 2 * rect.height]; };
      const tips = [];
      for (const model of ["nominal", "calibrated"]) {
        const c = viewer.scene_tree.find(["meshcat", "tips", model]).children;
        for (const k of Object.keys(c)) tips.push([Number(k), ...screen(c[k].object)]);
      }
      const pts = Object.keys(viewer.scene_tree.find(["meshcat", "points"]).children).map(
        (g) => screen(viewer.scene_tree.find(["meshcat", "points", g]).object));
      const legend = document.getElementById("urdfcal-legend").getBoundingClientRect();
      const labels = window.urdfcal.labels.map((el) => { const r = el.getBoundingClientRect();
        return [el.textContent, r.left, r.top, r.right, r.bottom]; });
      return {tips, pts, legend: legend.right, labels, w: window.innerWidth, h: window.innerHeight};
    }"""
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--headless", "--no-sandbox", "--disable-gpu",
                                                                     "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        for w, h in ((1200, 900), (1000, 800)):
            page = browser.new_page(viewport={"width": w, "height": h})
            page.route("**/*", lambda r: r.continue_() if r.request.url.startswith(("file:", "data:")) else r.abort())
            page.goto(page_path.as_uri())
            page.wait_for_function("() => window.urdfcal !== undefined", timeout=120_000)
            page.wait_for_timeout(300)
            m = page.evaluate(measure)
            page.close()
            xy = np.array([t[1:] for t in m["tips"]])
            assert xy[:, 0].min() > m["legend"] and xy[:, 0].max() < w and 0 < xy[:, 1].min() and xy[:, 1].max() < h, (w, m)
            assert [lab[0] for lab in m["labels"]] == list(s.dataset.labels)
            for g, (text, left, top, right, bottom) in enumerate(m["labels"]):
                assert 0 <= left and right <= w and 0 <= top and bottom <= h, (w, text, m["labels"])
                assert left > m["pts"][g][0], (text, left, m["pts"][g])
        browser.close()


@pytest.mark.parametrize("text, expect", [
    ("kinematics:\n  shoulder: {x: 0\n", "is not valid YAML"),
    ("kinematics:\n  shoulder: {x: 0, y: 0, z: 0.16, roll: 0, pitch: 0, yaw: 0}\n", "no 'kinematics: upper_arm:' entry"),
    ("kinematics:\n  shoulder: {x: a, y: 0, z: 0.16, roll: 0, pitch: 0, yaw: 0}\n",
     "kinematics shoulder x must be a finite number"),
    ("- 1\n- 2\n", "no 'kinematics:' mapping"),
])
def test_bad_kinematics_files_get_one_line(text, expect, tmp_path, capsys):
    path = tmp_path / "k.yaml"
    path.write_text(text)
    out = tmp_path / "cal.urdf"
    assert main(["calibrate", "ur5e", "--kinematics", str(path), "--data", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--kinematics {path}" in err and expect in err and not out.exists()


def test_version_flag_prints_the_version_text(capsys):
    from urdfcal.cli.commands import version_text
    from urdfcal.cli.main import main

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == version_text()
