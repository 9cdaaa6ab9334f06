"""Franka kinematics in and out (issue 32 item 1), checked against franka_description's own xacro.

tests/data/franka_description/ is an unmodified copy of franka_description's xacro and YAML files
(Apache-2.0, see its COPIED.md). Each test expands that package's ``robots/<arm>/<arm>.urdf.xacro``
with the ``xacro`` package itself, after putting urdfcal's ``kinematics.yaml`` in a temporary copy
of the package, and compares Pinocchio's forward kinematics of the result with the calibrated URDF.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from urdfcal.cli.main import main
from urdfcal.design.simulate import perturb
from urdfcal.model.robot import LoadOptions, load_robot
from urdfcal.model.urdf_writer import render_model_urdf

VENDOR = Path(__file__).parent / "data" / "franka_description"
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def expand_vendor_xacro(package: Path, arm: str) -> str:
    """franka_description's ``<arm>.urdf.xacro`` expanded by xacro, ``$(find franka_description)``
    being ``package`` (xacro's own lookup needs ament_index, absent here)."""
    xacro = pytest.importorskip("xacro")
    from xacro import substitution_args

    original = substitution_args._eval_find
    substitution_args._eval_find = lambda pkg: str(package)
    try:
        doc = xacro.process_file(str(package / "robots" / arm / f"{arm}.urdf.xacro"), mappings={})
    finally:
        substitution_args._eval_find = original
    return doc.toprettyxml(indent="  ")


def vendor_with(tmp_path: Path, arm: str, kinematics: Path | None) -> Path:
    """A copy of the vendor package with ``robots/<arm>/kinematics.yaml`` replaced."""
    package = tmp_path / "franka_description"
    if not package.exists():
        shutil.copytree(VENDOR, package)
    if kinematics is not None:
        shutil.copyfile(kinematics, package / "robots" / arm / "kinematics.yaml")
    return package


def chain_poses(model: pin.Model, names: list[str], base: str, tool: str, angles: np.ndarray) -> np.ndarray:
    """T_base_tool (N, 4, 4) of a Pinocchio model, the chain joints set by name."""
    data = model.createData()
    out = []
    for q_chain in angles:
        q = pin.neutral(model)
        for name, value in zip(names, q_chain):
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        out.append((data.oMf[model.getFrameId(base)].inverse() * data.oMf[model.getFrameId(tool)]).homogeneous)
    return np.array(out)


def worst(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    pos = float(np.max(np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)))
    ang = max(float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3]))) for a, b in zip(A, B))
    return pos, ang


def calibrated_urdf(robot, path: Path, seed: int) -> Path:
    """A URDF as calibrate writes it, of a true arm drawn in joint-origin space (translations,
    rotations and zero offsets: urdfcal.design.simulate.perturb)."""
    truth = perturb(robot, np.random.default_rng(seed))
    T_jointn_tool = truth.model.frames[robot.tool_frame_id].placement.homogeneous
    path.write_bytes(render_model_urdf(robot, truth.model, T_jointn_tool, truth.tcp, path,
                                       provenance="urdfcal: test arm"))
    return path


# --- the profiles are franka_description's arms -------------------------------------------------

@pytest.mark.parametrize("arm", ["fr3", "fer", "fp3"])
def test_profile_is_the_vendor_xacro(arm, tmp_path):
    """The fr3 / fer / fp3 profiles (no URDF) give the chain and limits of franka_description's xacro."""
    robot = load_robot(arm)
    assert (robot.base_frame, robot.tool_frame) == (f"{arm}_link0", f"{arm}_link8")
    assert robot.joint_names == [f"{arm}_joint{k}" for k in range(1, 8)]
    vendor = pin.buildModelFromXML(expand_vendor_xacro(vendor_with(tmp_path, arm, None), arm))
    angles = robot.random_angles(np.random.default_rng(1), 50)
    pos, ang = worst(robot.frame_poses(angles),
                     chain_poses(vendor, robot.joint_names, robot.base_frame, robot.tool_frame, angles))
    assert pos < 1e-12 and ang < 1e-12
    lo, hi = robot.joint_limits()
    limits = yaml.safe_load((VENDOR / "robots" / arm / "joint_limits.yaml").read_text())
    assert lo.tolist() == [limits[f"joint{k}"]["limit"]["lower"] for k in range(1, 8)]
    assert hi.tolist() == [limits[f"joint{k}"]["limit"]["upper"] for k in range(1, 8)]


def test_plan_runs_on_the_fr3_profile(tmp_path, capsys):
    rc, out, err = run(["plan", "fr3", "--tcp", "0", "0", "0.1", "--points", "2", "--orientations", "5", "--pool", "20",
                        "--no-collision", "--out", tmp_path / "plan.csv"], capsys)
    assert rc == 0, err
    header = (tmp_path / "plan.csv").read_text().splitlines()[0].split(",")
    assert [f"fr3_joint{k}" for k in range(1, 8)] == [h for h in header if h.startswith("fr3_")]


# --- out: the written kinematics.yaml rebuilds the calibrated chain in the vendor's xacro -------

@pytest.mark.parametrize("robot_name, arm, seed", [("fr3", "fr3", 1), ("fp3", "fp3", 2), ("panda", "fer", 3)])
def test_exported_yaml_reproduces_the_calibrated_chain_in_the_vendor_xacro(robot_name, arm, seed, tmp_path, capsys):
    nominal = load_robot(robot_name)
    prefix = nominal.base_frame[: -len("link0")]
    cal = calibrated_urdf(nominal, tmp_path / "cal.urdf", seed)
    out = tmp_path / "kinematics.yaml"
    rc, stdout, err = run(["export", robot_name, "--calibrated", cal, "--format", "franka-kinematics", "--out", out], capsys)
    assert rc == 0, err
    assert "within" in stdout and "TCP 'tcp'" in stdout
    doc = yaml.safe_load(out.read_text())
    assert list(doc) == [f"joint{k}" for k in range(1, 9)]
    assert all(list(doc[e]["kinematic"]) == list(KEYS) for e in doc)
    urdf = expand_vendor_xacro(vendor_with(tmp_path, arm, out), arm)
    vendor = pin.buildModelFromXML(urdf)
    calibrated = load_robot(str(cal), nominal.base_frame, nominal.tool_frame)
    angles = calibrated.random_angles(np.random.default_rng(7), 200)
    names = [f"{arm}_joint{k}" for k in range(1, 8)]
    pos, ang = worst(calibrated.frame_poses(angles),
                     chain_poses(vendor, names, f"{arm}_link0", f"{arm}_link8", angles))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    # and the calibration is really in it: the vendor's own file is millimetres off
    plain = pin.buildModelFromXML(expand_vendor_xacro(vendor_with(tmp_path / "plain", arm, None), arm))
    gap, _ = worst(calibrated.frame_poses(angles), chain_poses(plain, names, f"{arm}_link0", f"{arm}_link8", angles))
    assert gap > 1e-3
    assert prefix in calibrated.joint_names[0]


def test_nominal_export_is_the_vendor_file(tmp_path, capsys):
    out = tmp_path / "kinematics.yaml"
    rc, _, err = run(["export", "fr3", "--format", "franka-kinematics", "--out", out], capsys)
    assert rc == 0, err
    mine, theirs = yaml.safe_load(out.read_text()), yaml.safe_load((VENDOR / "robots/fr3/kinematics.yaml").read_text())
    for entry in theirs:
        for key in KEYS:
            assert mine[entry]["kinematic"][key] == pytest.approx(theirs[entry]["kinematic"][key], abs=1e-14)


# --- in: --kinematics takes the file as the nominal robot --------------------------------------

def test_kinematics_in_gives_the_calibrated_urdfs_chain(tmp_path, capsys):
    nominal = load_robot("fr3")
    cal = calibrated_urdf(nominal, tmp_path / "cal.urdf", 5)
    out = tmp_path / "kinematics.yaml"
    assert run(["export", "fr3", "--calibrated", cal, "--format", "franka-kinematics", "--out", out], capsys)[0] == 0
    taken = load_robot("fr3", options=LoadOptions(ur_kinematics=out))
    calibrated = load_robot(str(cal), "fr3_link0", "fr3_link8")
    angles = calibrated.random_angles(np.random.default_rng(3), 200)
    pos, ang = worst(taken.frame_poses(angles), calibrated.frame_poses(angles))
    assert pos <= 1e-9 and ang <= 1e-9
    assert out.resolve() in taken.source_files  # an input: outputs never replace it
    rc, stdout, err = run(["dh", "fr3", "--kinematics", out], capsys)
    assert rc == 0 and "fr3_joint7" in stdout, err
    # the vendor's own file gives the profile's chain
    vendor = load_robot("fr3", options=LoadOptions(ur_kinematics=VENDOR / "robots/fr3/kinematics.yaml"))
    assert worst(vendor.frame_poses(angles), nominal.frame_poses(angles))[0] < 1e-15


def _broken(tmp_path: Path, edit) -> Path:
    doc = yaml.safe_load((VENDOR / "robots/fr3/kinematics.yaml").read_text())
    edit(doc)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("edit, says", [
    (lambda d: d.pop("joint5"), "joint5"),
    (lambda d: d["joint3"]["kinematic"].update(y="far"), "joint3 kinematic y"),
    (lambda d: d["joint3"]["kinematic"].update(y=-0.516), "another arm model"),
])
def test_bad_kinematics_yaml_is_one_line(edit, says, tmp_path, capsys):
    rc, out, err = run(["dh", "fr3", "--kinematics", _broken(tmp_path, edit)], capsys)
    assert rc == 2 and out == "" and err.count("\n") == 1 and says in err, err


def test_kinematics_of_the_other_vendor_is_refused(tmp_path, capsys):
    ur = tmp_path / "ur.yaml"
    assert run(["export", "ur5e", "--format", "ur-kinematics", "--out", ur], capsys)[0] == 0
    rc, _, err = run(["dh", "fr3", "--kinematics", ur], capsys)
    assert rc == 2 and err.count("\n") == 1 and "joint1: kinematic" in err
    rc, _, err = run(["dh", "ur5e", "--kinematics", VENDOR / "robots/fr3/kinematics.yaml"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "kinematics:" in err


def test_franka_export_refuses_another_chain(tmp_path, capsys):
    rc, out, err = run(["export", "ur5e", "--format", "franka-kinematics", "--out", tmp_path / "k.yaml"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "joint1 ... joint7" in err
    assert not (tmp_path / "k.yaml").exists()
    rc, out, err = run(["export", "fr3", "--tool-frame", "fr3_link7", "--format", "franka-kinematics",
                        "--out", tmp_path / "k.yaml"], capsys)
    assert rc == 2 and "--tool-frame fr3_link8" in err and not (tmp_path / "k.yaml").exists()
