"""Robot names and profiles, bundled-name traps (UR3/UR5/UR10 against published DH tables),
URDFs with a link and a joint of the same name, mimic and zero-axis joints, small arms."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import SYNTHETIC_URDF

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import CalibrationError
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.cost import ChainKinematics
from urdfcal.model import dh
from urdfcal.model.robot import PROFILES_DIR, bundled_urdf, load_robot


def tool_poses_pinocchio(robot, angles):
    """T_base_tool (N, 4, 4) from Pinocchio's full model, frames chosen as links (by type)."""
    data = robot.model.createData()
    out = []
    for q in robot.configurations(angles):
        pin.framesForwardKinematics(robot.model, data, q)
        out.append((data.oMf[robot.base_frame_id].inverse() * data.oMf[robot.tool_frame_id]).homogeneous)
    return np.array(out)

# Universal Robots' published DH parameters (UR support article "DH parameters for calculations
# of kinematics and dynamics", CB-series UR3/UR5/UR10), metres: d1, a2, a3, d4, d5, d6.
UR_PUBLISHED = {
    "ur3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "ur5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "ur10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
}
UR_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


def _one_line_error(capsys, argv, expected: str):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and err.startswith("urdfcal: error:")
    assert expected in err, err
    return err


def test_profiles_are_package_data():
    import importlib.util
    from pathlib import Path

    import urdfcal

    # the top-level robots/ folder is the package urdfcal.robots (mapped by pyproject's package-dir);
    # a checkout's urdfcal/ imported as it is (beside a wheel install it shadows) reads its robots/
    spec = importlib.util.find_spec("urdfcal.robots")
    if spec is not None:
        assert PROFILES_DIR == Path(spec.origin).parent
    else:
        assert PROFILES_DIR == Path(urdfcal.__file__).resolve().parents[1] / "robots"
    assert {"ur5", "panda", "kinova"} <= {p.stem for p in PROFILES_DIR.glob("*.toml")}
    robot = load_robot("ur5")
    assert (PROFILES_DIR / "ur5.toml").resolve() in robot.source_files
    assert robot.urdf_path.resolve() in robot.source_files


@pytest.mark.parametrize("ur", ["ur3", "ur5", "ur10"])
def test_ur_names_give_their_published_dh_table(ur, capsys):
    """``dh ur3`` is the UR3 (example-robot-data's own ur3 loader reads the UR5 file)."""
    assert main(["dh", ur, "--base-frame", "base", "--tool-frame", "tool0", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["joints"]
    d1, a2, a3, d4, d5, d6 = UR_PUBLISHED[ur]
    np.testing.assert_allclose([r["d"] for r in rows], [d1, 0, 0, d4, d5, d6], atol=1e-12)
    np.testing.assert_allclose([r["a"] for r in rows], [0, a2, a3, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose([r["alpha"] for r in rows], UR_ALPHA, atol=1e-9)
    np.testing.assert_allclose([r["theta"] for r in rows], 0, atol=1e-9)
    assert bundled_urdf(ur).name == f"{ur}_robot.urdf"


def test_names_match_case_insensitively_or_hint(capsys):
    assert load_robot("UR5").joint_names == load_robot("ur5").joint_names  # profile
    assert load_robot("Ur3", "base", "tool0").urdf_path.name == "ur3_robot.urdf"  # bundled name
    _one_line_error(capsys, ["dh", "pandaa"], "did you mean 'panda'?")
    _one_line_error(capsys, ["dh", "zzzzqqq"], "'zzzzqqq' is neither a URDF file")


# --- a link and a joint sharing a name (valid URDF; example-robot-data's so100 and b1_z1) ----------

def test_link_joint_name_clash_kinematics_match_pinocchio():
    """so100's link 'gripper' and joint 'gripper': the chain kinematics (reduced model) agree with
    Pinocchio's full model, with the same-named joint outside the chain and locked."""
    robot = load_robot("so100", "base", "gripper")
    assert robot.model.frames[robot.tool_frame_id].type == pin.FrameType.BODY
    assert robot.joint_names == ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
    chain = dh.chain_from_robot(robot)
    angles = robot.random_angles(np.random.default_rng(1), 25)
    kin = ChainKinematics(robot, chain, angles)
    np.testing.assert_allclose(kin.tool_poses(chain.params), tool_poses_pinocchio(robot, angles), atol=1e-12)


def test_link_joint_name_clash_cli_end_to_end(tmp_path, capsys):
    """simulate → calibrate → evaluate → view → dh on so100 with tool frame 'gripper'."""
    frames = ["--base-frame", "base", "--tool-frame", "gripper"]
    sim = tmp_path / "sim"
    assert main(["simulate", "so100", *frames, "--out", str(sim), "--points", "3", "--orientations", "10"]) == 0
    d = json.loads((sim / "truth.json").read_text())["distances"][0]
    dist = ["--distance", d["a"], d["b"], repr(d["metres"])]
    cal = tmp_path / "cal.urdf"
    assert main(["calibrate", "so100", *frames, "--data", str(sim / "data.csv"), *dist, "--out", str(cal)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "so100", *frames, "--calibrated", str(cal), "--data", str(sim / "data.csv"), *dist, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["calibrated"]["mean_rms_mm"] < 0.25 < doc["nominal"]["mean_rms_mm"]
    page = tmp_path / "v.html"
    assert main(["view", "so100", *frames, "--calibrated", str(cal), "--data", str(sim / "data.csv"), "--html", str(page)]) == 0
    assert page.stat().st_size > 100_000
    assert main(["dh", "so100", *frames]) == 0 and "wrist_roll" in capsys.readouterr().out


def test_b1_z1_arm_on_a_quadruped():
    robot = load_robot("b1_z1", "link00", "gripperStator")
    assert robot.joint_names == [f"joint{i}" for i in range(1, 7)]
    chain = dh.chain_from_robot(robot)
    angles = robot.random_angles(np.random.default_rng(2), 10)
    kin = ChainKinematics(robot, chain, angles)
    np.testing.assert_allclose(kin.tool_poses(chain.params), tool_poses_pinocchio(robot, angles), atol=1e-12)


def _edited_synthetic(tmp_path, old: str, new: str):
    assert old in SYNTHETIC_URDF
    path = tmp_path / "edited.urdf"
    path.write_text(SYNTHETIC_URDF.replace(old, new, 1))
    return str(path)


def test_mimic_joint_in_chain_is_refused(tmp_path, capsys):
    path = _edited_synthetic(tmp_path, '<axis xyz="0 0 -1"/>\n    <limit lower="-3" upper="3" effort="1" velocity="1"/>\n  </joint>\n  <joint name="j6"',
                             '<axis xyz="0 0 -1"/><mimic joint="j4" multiplier="2" offset="0.1"/>\n    <limit lower="-3" upper="3" effort="1" velocity="1"/>\n  </joint>\n  <joint name="j6"')
    _one_line_error(capsys, ["dh", path, "--tool-frame", "flange"], "chain joint 'j5' mimics 'j4'")
    # above the mimic joint the chain is independent joints only, and accepted
    assert main(["dh", path, "--tool-frame", "l4"]) == 0


def test_zero_joint_axis_is_refused(tmp_path, capsys):
    path = _edited_synthetic(tmp_path, '<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>')
    _one_line_error(capsys, ["dh", path, "--tool-frame", "flange"], "joint 'j2' has axis '0 0 0'")
    path = _edited_synthetic(tmp_path, '<axis xyz="0 1 0"/>', '<axis xyz="0 one 0"/>')
    _one_line_error(capsys, ["dh", path, "--tool-frame", "flange"], "joint 'j2': axis xyz='0 one 0' is not three numbers")


def test_bad_package_dir_and_xacro_arg_are_one_line(tmp_path, capsys):
    _one_line_error(capsys, ["dh", "ur5", "--package-dir", "just_a_name"], "--package-dir 'just_a_name': expected NAME=DIR")
    _one_line_error(capsys, ["dh", "ur5", "--package-dir", f"p={tmp_path / 'none'}"], "is not a folder")
    _one_line_error(capsys, ["demo", "--robot", "ur5", "--xacro-arg", "x=1"], "--xacro-arg 'x=1': expected NAME:=VALUE")


# --- small arms -----------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", [("so101", "base_link", "gripper_frame_link"),
                                  ("hextilt", "flying_arm_5__base_link", "flying_arm_5__gripper")])
def test_five_joint_arm_simulated_and_calibrated_quickly(spec):
    t0 = time.perf_counter()
    robot = load_robot(*spec)
    assert robot.n_joints == 5
    s = simulate.simulate_session(robot, np.random.default_rng(0))
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(robot, s.dataset)
    elapsed = time.perf_counter() - t0
    assert len(result.selection.identified) == 4 * 5 - 3
    nominal = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.chain.params, result.model.tcp_nominal),
                                      s.truth, np.random.default_rng(7))
    calibrated = simulate.held_out_error(robot, simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp),
                                         s.truth, np.random.default_rng(7))
    assert calibrated["rms"] < 0.5 * nominal["rms"]
    assert elapsed < 120.0  # a bound for a hang (about 1 s quiet), generous under load
    # every sample touches its point on the true arm, in its own orientation
    tips = s.truth.tips(robot, s.dataset.angles)
    assert np.abs(tips - s.points[s.dataset.group]).max() < 6 * 1e-4
    R = s.truth.tool_poses(robot, s.dataset.angles)[:, :3, :3]
    spread = max(np.degrees(np.arccos(np.clip((np.trace(R[s.dataset.group == g][0].T @ R[s.dataset.group == g], axis1=1, axis2=2) - 1) / 2, -1, 1))).max()
                 for g in range(s.dataset.n_points))
    assert spread > 10.0


def test_planar_arm_cannot_make_a_pivot_session(tmp_path, capsys):
    robot = load_robot("double_pendulum", tool_frame="link2")
    with pytest.raises(CalibrationError, match="cannot be pivot-calibrated"):
        simulate.simulate_session(robot, np.random.default_rng(0))
    out = tmp_path / "sim"
    _one_line_error(capsys, ["simulate", "double_pendulum", "--tool-frame", "link2", "--out", str(out)],
                    "can turn the tool about no axis")
    assert not (out / "data.csv").exists()


def test_planar_three_joint_arm_is_refused(tmp_path):
    """Three parallel axes: with the tip held still the tool can only turn about that axis."""
    links = "".join(f'<link name="l{i}"/>' for i in range(4))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        for i in range(1, 4))
    path = tmp_path / "planar.urdf"
    path.write_text(f'<robot name="planar">{links}{joints}</robot>')
    robot = load_robot(str(path), tool_frame="l3")
    assert simulate.pivot_turn_rank(robot, robot.model, np.array([0.1, 0.0, 0.0])) == 1
    with pytest.raises(CalibrationError, match="one axis only"):
        simulate.simulate_session(robot, np.random.default_rng(0))


def test_demo_takes_frames_like_every_command(capsys):
    assert main(["demo", "--robot", "so100", "--base-frame", "base", "--tool-frame", "gripper",
                 "--points", "3", "--orientations", "10"]) == 0
    out = capsys.readouterr().out
    rms = {line.split()[0]: float(line.split()[2]) for line in out.splitlines() if line.strip().startswith(("nominal", "calibrated"))}
    assert rms["calibrated"] < rms["nominal"]


def test_demo_without_tool_frame_says_how(capsys):
    _one_line_error(capsys, ["demo", "--robot", "so101"], "no tool frame given (use --tool-frame")


def test_source_files_name_the_inputs(synthetic_urdf):
    robot = load_robot(str(synthetic_urdf), tool_frame="flange")
    assert robot.source_files == (synthetic_urdf.resolve(),)
    assert isinstance(robot.model, pin.Model) and robot.urdf_xml == synthetic_urdf.read_bytes()


def test_mistyped_frame_and_joint_names_get_did_you_mean(capsys, tmp_path):
    """One line, exit 2, naming the closest real names (the URDF's frames, the chain's joints)."""
    _one_line_error(capsys, ["dh", "ur5", "--tool-frame", "tool00"], "unknown frame 'tool00' in robot 'ur5'; did you mean 'tool0'?")
    _one_line_error(capsys, ["dh", "panda", "--base-frame", "panda_lnk0"], "did you mean 'panda_link0'")
    csv = tmp_path / "bad.csv"
    examples = Path(__file__).resolve().parents[1] / "examples"
    csv.write_text((examples / "ur5_pivots.csv").read_text().replace("elbow_joint", "elbow_jiont", 1))
    err = _one_line_error(capsys, ["calibrate", "ur5", "--data", str(csv), "--out", str(tmp_path / "o.urdf")],
                          "unknown column 'elbow_jiont'")
    assert err.endswith("did you mean 'elbow_joint'?") and not (tmp_path / "o.urdf").exists()
