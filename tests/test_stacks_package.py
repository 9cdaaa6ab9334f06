"""export --format ros-package (issue 32 item 2): a calibrated description package that a ROS 2
workspace holding the vendor package builds and resolves.

The workspace is a temporary folder: src/<the exported package> beside src/franka_description
(tests/data/franka_description, Apache-2.0, with empty files where its meshes are: the meshes
are not copied into this repository, and only their paths matter here). package:// URIs are
resolved the way ROS does (package name → the folder of the package.xml naming it), by a
resolver written here, not urdfcal's.
"""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from urdfcal.cli.main import main
from urdfcal.design.simulate import perturb
from urdfcal.model.robot import load_robot
from urdfcal.model.urdf_writer import render_model_urdf

VENDOR = Path(__file__).parent / "data" / "franka_description"
LINKS = [f"link{k}" for k in range(8)] + ["hand", "finger"]


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def workspace(tmp_path) -> Path:
    """ws/src/franka_description with its xacro/YAML files and (empty) meshes of fer and fr3."""
    src = tmp_path / "ws" / "src"
    vendor = src / "franka_description"
    shutil.copytree(VENDOR, vendor)
    for arm in ("fer", "fr3"):
        for kind, suffix in (("visual", ".dae"), ("collision", ".stl")):
            folder = vendor / "meshes" / "robot_arms" / arm / kind
            folder.mkdir(parents=True)
            for link in LINKS:
                (folder / f"{link}{suffix}").write_bytes(b"")
    return src


def calibrated(robot, path: Path, seed: int) -> Path:
    truth = perturb(robot, np.random.default_rng(seed))
    T = truth.model.frames[robot.tool_frame_id].placement.homogeneous
    path.write_bytes(render_model_urdf(robot, truth.model, T, truth.tcp, path, provenance="urdfcal: test arm"))
    return path


def ros_packages(src: Path) -> dict[str, Path]:
    """Package name → folder, as colcon / ament find them: every package.xml under src/."""
    out = {}
    for xml in src.rglob("package.xml"):
        out[ET.parse(xml).getroot().findtext("name").strip()] = xml.parent
    return out


def resolve(uri: str, packages: dict[str, Path]) -> Path:
    m = re.fullmatch(r"package://([^/]+)/(.+)", uri)
    assert m, f"not a package:// URI: {uri}"
    assert m.group(1) in packages, f"{uri}: no package {m.group(1)} in the workspace"
    return packages[m.group(1)] / m.group(2)


def check_format3(path: Path, name: str) -> ET.Element:
    """The rules of REP 149 (package format 3) that can be checked without its schema file."""
    root = ET.parse(path).getroot()
    assert root.tag == "package" and root.get("format") == "3"
    tags = [c.tag for c in root]
    assert tags[:3] == ["name", "version", "description"]  # the schema's sequence
    allowed = {"name", "version", "description", "maintainer", "license", "url", "author", "depend", "build_depend",
               "build_export_depend", "buildtool_depend", "buildtool_export_depend", "exec_depend", "doc_depend",
               "test_depend", "conflict", "replace", "group_depend", "member_of_group", "export"}
    assert set(tags) <= allowed
    assert root.findtext("name") == name and re.fullmatch(r"[a-z](?:[a-z0-9]|_(?!_))*[a-z0-9]", name)
    assert re.fullmatch(r"\d+\.\d+\.\d+", root.findtext("version"))
    assert root.findtext("description").strip()
    maintainers = root.findall("maintainer")
    assert maintainers and all(re.fullmatch(r"[^@\s]+@[^@\s]+\.[^@\s]+", m.get("email", "")) for m in maintainers)
    assert root.findall("license") and all(x.text.strip() for x in root.findall("license"))
    assert tags.count("export") == 1 and root.find("export").findtext("build_type") == "ament_cmake"
    assert [d.text for d in root.findall("buildtool_depend")] == ["ament_cmake"]
    return root


def test_package_for_panda_with_franka_description_meshes(workspace, tmp_path, capsys):
    nominal = load_robot("panda")
    cal = calibrated(nominal, tmp_path / "cal.urdf", 4)
    out = workspace / "my_arm_calibration"
    rc, stdout, err = run(["export", "panda", "--calibrated", cal, "--format", "ros-package", "--out", f"{out}/",
                           "--mesh-package", "franka_description/meshes/robot_arms/fer",
                           "--package-dir", f"franka_description={workspace / 'franka_description'}"], capsys)
    assert rc == 0, err
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "CMakeLists.txt", "README.md", "config/kinematics.yaml", "package.xml", "urdf/panda.urdf"]
    root = check_format3(out / "package.xml", "my_arm_calibration")
    assert [d.text for d in root.findall("exec_depend")] == ["franka_description"]
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    parsed = catkin_pkg.parse_package(str(out / "package.xml"))
    parsed.validate()
    assert parsed.package_format == 3 and parsed.get_build_type() == "ament_cmake"
    cmake = (out / "CMakeLists.txt").read_text()
    assert "project(my_arm_calibration)" in cmake and "install(DIRECTORY urdf config" in cmake
    # every package:// resolves in the workspace, to the vendor's file of the same link and kind
    urdf = (out / "urdf" / "panda.urdf").read_text()
    packages = ros_packages(workspace)
    uris = re.findall(r'filename="([^"]+)"', urdf)
    meshes = [u for u in uris if u.endswith((".dae", ".stl"))]
    assert len(set(meshes)) == 19
    for uri in meshes:
        path = resolve(uri, packages)
        assert path.is_file(), uri
        assert path.parent.parent.name == "fer"
    originals = re.findall(r'filename="([^"]+\.(?:dae|stl))"', cal.read_text())
    assert [Path(u).name for u in originals] == [Path(u).name for u in meshes]
    assert [Path(u).parent.name for u in originals] == [Path(u).parent.name for u in meshes]
    # Pinocchio loads it with the calibrated URDF's forward kinematics (and nothing else moved)
    exported, original = pin.buildModelFromXML(urdf), pin.buildModelFromXML(cal.read_text())
    assert urdf.replace("package://franka_description/meshes/robot_arms/fer/", "") == \
        re.sub(r"package://example-robot-data/robots/panda_description/meshes/", "", cal.read_text())
    d1, d2 = exported.createData(), original.createData()
    for _ in range(50):
        q = pin.randomConfiguration(original)
        pin.framesForwardKinematics(exported, d1, q)
        pin.framesForwardKinematics(original, d2, q)
        for name in ("panda_link8", "tcp"):
            a, b = d1.oMf[exported.getFrameId(name)], d2.oMf[original.getFrameId(name)]
            assert np.abs(a.homogeneous - b.homogeneous).max() < 1e-12
    kin = yaml.safe_load((out / "config" / "kinematics.yaml").read_text())
    assert list(kin) == [f"joint{k}" for k in range(1, 9)]


def test_package_with_copied_meshes_resolves_in_itself(workspace, tmp_path, capsys):
    nominal = load_robot("panda")
    cal = calibrated(nominal, tmp_path / "cal.urdf", 5)
    out = workspace / "panda_cal"
    rc, _, err = run(["export", "panda", "--calibrated", cal, "--format", "ros-package", "--out", out], capsys)
    assert rc == 0, err
    packages = ros_packages(workspace)
    urdf = (out / "urdf" / "panda.urdf").read_text()
    meshes = re.findall(r'filename="(package://[^"]+)"', urdf)
    assert len(set(meshes)) == 19 and all(m.startswith("package://panda_cal/meshes/") for m in meshes)
    for uri in meshes:
        path = resolve(uri, packages)
        original = nominal.packages.resolve(f"package://example-robot-data/robots/panda_description/meshes/"
                                            f"{path.parent.name}/{path.name}")
        assert path.read_bytes() == original.read_bytes()
    assert "meshes" in (out / "CMakeLists.txt").read_text()


def test_ur_package_carries_the_ur_kinematics(tmp_path, capsys):
    nominal = load_robot("ur5e")
    cal = calibrated(nominal, tmp_path / "cal.urdf", 6)
    out = tmp_path / "ur5e_calibration"
    rc, _, err = run(["export", "ur5e", "--calibrated", cal, "--format", "ros-package", "--out", out], capsys)
    assert rc == 0, err
    check_format3(out / "package.xml", "ur5e_calibration")
    kin = yaml.safe_load((out / "config" / "kinematics.yaml").read_text())
    assert set(kin["kinematics"]) >= {"shoulder", "wrist_3", "hash"}
    assert "kinematics_params_file" in (out / "README.md").read_text()


@pytest.mark.parametrize("args, says", [
    (["--out", "{tmp}/My-Arm"], "package name"),
    (["--out", "{tmp}/arm_cal", "--mesh-package", "franka_description"], "--package-dir franka_description=DIR"),
    (["--out", "{tmp}/arm_cal", "--mesh-package", "franka_description", "--package-dir",
      "franka_description={ws}/franka_description"], "narrow it"),
])
def test_package_errors_are_one_line_and_write_nothing(args, says, workspace, tmp_path, capsys):
    argv = ["export", "panda", "--format", "ros-package"] + [a.format(tmp=tmp_path, ws=workspace) for a in args]
    before = sorted(tmp_path.iterdir())
    rc, out, err = run(argv, capsys)
    assert rc == 2 and err.count("\n") == 1 and says in err, err
    assert sorted(tmp_path.iterdir()) == before
