"""The user's own files: package:// lookup (ROS rules), meshes in the page, xacro input."""

from __future__ import annotations

import argparse
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli.arguments import robot_options
from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import RobotError
from urdfcal.model import dh
from urdfcal.model.packages import PackageResolver, is_inside, parse_package_dir
from urdfcal.model.robot import LoadOptions, bundled_urdf, load_robot
from urdfcal.outputs import viz
from urdfcal.session.data import write_csv

STL = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.05 0 0\nvertex 0 0.05 0\nendloop\nendfacet\nendsolid t\n"


def _package(root: Path, folder: str, name: str | None = None) -> Path:
    pkg = root / folder
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "a.stl").write_text(STL)
    if name is not None:
        (pkg / "package.xml").write_text(f"<package format='3'><name>{name}</name></package>")
    return pkg


# --- package lookup -------------------------------------------------------------------------------

def test_package_rules_in_order(tmp_path):
    ws = tmp_path / "ws" / "src"
    mine = _package(ws, "my_robot_description", "my_robot_description")
    (mine / "urdf").mkdir()
    urdf = mine / "urdf" / "r.urdf"
    renamed = _package(ws, "checkout_of_tools", "tools_description")  # folder name ≠ package name
    sibling = _package(ws, "sibling_description", "sibling_description")
    ros = _package(tmp_path / "ros" / "src" / "group", "ros_only", "ros_only")
    ament = _package(tmp_path / "install" / "share", "ament_only", "ament_only")
    given = _package(tmp_path / "elsewhere", "given_pkg")
    env = {"ROS_PACKAGE_PATH": f"{tmp_path / 'nothing'}:{tmp_path / 'ros' / 'src'}", "AMENT_PREFIX_PATH": str(tmp_path / "install")}
    r = PackageResolver.from_environment(urdf, [("given_pkg", given), ("my_robot_description", given)], env)
    assert r.package_root("my_robot_description") == given.resolve()  # --package-dir wins
    r = PackageResolver.from_environment(urdf, [("given_pkg", given)], env)
    assert r.package_root("my_robot_description") == mine  # ancestor named NAME
    assert r.package_root("sibling_description") == sibling  # ancestor containing NAME/package.xml
    assert r.package_root("ros_only") == ros.resolve()  # ROS_PACKAGE_PATH (one level down)
    assert r.package_root("ament_only") == ament.resolve()  # AMENT_PREFIX_PATH/share/NAME
    assert r.package_root("given_pkg") == given.resolve()
    assert r.package_root("nope") is None
    assert r.resolve("package://ros_only/meshes/a.stl") == ros.resolve() / "meshes" / "a.stl"
    assert r.resolve("package://nope/x.stl") is None
    assert r.resolve("../meshes/a.stl") == mine / "urdf" / ".." / "meshes" / "a.stl"
    assert r.resolve(f"file://{given}/meshes/a.stl") == given / "meshes" / "a.stl"
    # a package.xml that declares another name: found by its declared name from inside it
    (renamed / "urdf").mkdir()
    inner = PackageResolver.from_environment(renamed / "urdf" / "t.urdf")
    assert inner.package_root("tools_description") == renamed


def test_package_dir_argument(tmp_path, monkeypatch):
    assert parse_package_dir(f"foo={tmp_path}") == ("foo", tmp_path)
    for bad in ["foo", f"={tmp_path}", "foo=/no/such/dir", f"a/b={tmp_path}"]:
        with pytest.raises(RobotError, match="--package-dir"):
            parse_package_dir(bad)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path))
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    args = argparse.Namespace(package_dir=[f"foo={tmp_path}"], xacro_arg=["a:=1", "b:=x:=y"], allow_mesh_dir=[tmp_path])
    opts = robot_options(args)
    assert opts.package_dirs == (("foo", tmp_path),) and opts.xacro_args == (("a", "1"), ("b", "x:=y"))
    assert opts.environ == (("ROS_PACKAGE_PATH", str(tmp_path)),) and opts.mesh_dirs == (tmp_path,)
    with pytest.raises(RobotError, match="--xacro-arg 'novalue': expected NAME:=VALUE"):
        robot_options(argparse.Namespace(xacro_arg=["novalue"]))


# --- meshes in the page ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ur5_copy(tmp_path_factory):
    """example-robot-data's UR5 URDF copied out of its package tree, with a simulated session."""
    folder = tmp_path_factory.mktemp("copied")
    urdf = folder / "ur5_robot.urdf"
    shutil.copy(bundled_urdf("ur5"), urdf)
    robot = load_robot(str(urdf), "base", "tool0")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=4, orientations=10)
    write_csv(folder / "data.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    return urdf, folder / "data.csv", ["--distance", d.a, d.b, repr(d.metres)]


def test_copied_urdf_viewed_without_its_package(ur5_copy, tmp_path, capsys):
    """package://example-robot-data meshes cannot be found: the page draws spheres and one note
    line names the meshes (the issue: a traceback after the URDF was written)."""
    urdf, data, dist = ur5_copy
    robot = load_robot(str(urdf), "base", "tool0")
    desc = viz.visual_description(robot)
    assert len(desc.missing) == 7 and all(m.startswith("package://example-robot-data/") for m in desc.missing)
    visual = [g for v in ET.fromstring(desc.xml).iter("visual") for g in v.iter("geometry")]
    assert len(visual) == 7 and all(g.find("sphere") is not None and g.find("mesh") is None for g in visual)
    out, page = tmp_path / "cal.urdf", tmp_path / "v.html"
    argv = ["calibrate", str(urdf), "--base-frame", "base", "--tool-frame", "tool0", "--data", str(data), *dist,
            "--out", str(out), "--html", str(page)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if line.startswith("view:")]
    assert len(notes) == 1 and "7 mesh(es) not found" in notes[0] and "package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae" in notes[0]
    assert "Traceback" not in err and page.exists() and out.exists()


def test_copied_urdf_with_package_dir_finds_meshes(ur5_copy, tmp_path, capsys):
    urdf, data, dist = ur5_copy
    share = bundled_urdf("ur5").parents[3]  # …/share/example-robot-data
    frames = ["--base-frame", "base", "--tool-frame", "tool0"]
    cal = tmp_path / "cal.urdf"
    assert main(["calibrate", str(urdf), *frames, "--data", str(data), *dist, "--out", str(cal)]) == 0
    pages = {}
    for name, extra in (("spheres", []), ("meshes", ["--package-dir", f"example-robot-data={share}"])):
        capsys.readouterr()
        pages[name] = tmp_path / f"{name}.html"
        assert main(["view", str(urdf), *frames, *extra, "--data", str(data), "--calibrated", str(cal),
                     "--html", str(pages[name])]) == 0
        notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("view:")]
        assert len(notes) == (1 if name == "spheres" else 0)
    # the UR5's meshes are inlined (~1 MB once decimated) only when their package is found
    assert pages["meshes"].stat().st_size > pages["spheres"].stat().st_size + 500_000
    robot = load_robot(str(urdf), "base", "tool0", LoadOptions(package_dirs=(("example-robot-data", share),)))
    desc = viz.visual_description(robot)
    assert desc.missing == () and desc.outside == () and "<sphere" not in desc.xml
    meshes = [m.get("filename") for v in ET.fromstring(desc.xml).iter("visual") for m in v.iter("mesh")]
    assert len(meshes) == 7 and all(Path(m).is_file() and is_inside(Path(m), [share.resolve()]) for m in meshes)
    # the same by the ROS environment instead of --package-dir
    env = LoadOptions(environ=(("AMENT_PREFIX_PATH", str(share.parents[1])),))
    assert viz.visual_description(load_robot(str(urdf), "base", "tool0", env)).missing == ()


def _mesh_robot(tmp_path, filenames):
    robot_dir = tmp_path / "robot"
    robot_dir.mkdir()
    visuals = "".join(f'<link name="l{i}"><visual><geometry><mesh filename="{f}"/></geometry></visual></link>'
                      for i, f in enumerate(filenames))
    joints = "".join(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<origin xyz="0 0 0.1"/><axis xyz="0 {i % 2} {1 - i % 2}"/>'
                     f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>' for i in range(1, len(filenames)))
    path = robot_dir / "r.urdf"
    path.write_text(f'<robot name="r">{visuals}{joints}</robot>')
    return path


def test_page_inlines_only_meshes_under_the_urdf_or_its_packages(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.stl").write_text(STL)
    path = _mesh_robot(tmp_path, ["meshes/ok.stl", "../outside/secret.stl", str(outside / "secret.stl"),
                                  "link.stl", "missing.stl"])
    (path.parent / "meshes").mkdir()
    (path.parent / "meshes" / "ok.stl").write_text(STL)
    (path.parent / "link.stl").symlink_to(outside / "secret.stl")  # a link inside pointing outside
    robot = load_robot(str(path), tool_frame="l4")
    desc = viz.visual_description(robot)
    assert desc.outside == ("../outside/secret.stl", str(outside / "secret.stl"), "link.stl")
    assert desc.missing == ("missing.stl",)
    assert [m.get("filename") for m in ET.fromstring(desc.xml).iter("mesh")] == [str(path.parent / "meshes" / "ok.stl")]
    notes = viz.mesh_notes(robot)
    assert len(notes) == 2 and "--allow-mesh-dir" in notes[1] and "secret.stl" in notes[1]
    allowed = load_robot(str(path), tool_frame="l4", options=LoadOptions(mesh_dirs=(outside,)))
    assert viz.visual_description(allowed).outside == ()
    geom = viz.visual_geometry(allowed, allowed.model, ghost=False)  # Pinocchio loads what the page will show
    assert len(geom.geometryObjects) == 5


# --- xacro ----------------------------------------------------------------------------------------

MACROS = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="link_joint" params="n parent z roll:=0 axis">
    <link name="l${n}"/>
    <joint name="j${n}" type="revolute">
      <parent link="${parent}"/><child link="l${n}"/>
      <origin xyz="0.01 0.02 ${z}" rpy="${roll} 0 ${pi/8}"/>
      <axis xyz="${axis}"/>
      <limit lower="-3" upper="3" effort="1" velocity="1"/>
    </joint>
  </xacro:macro>
</robot>
"""

ARM = """<?xml version="1.0"?>
<robot name="xacro_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="tool_length" default="0.1"/>
  <xacro:property name="upper" value="0.3"/>
  <xacro:property name="lower" value="${upper * 0.75}"/>
  <xacro:include filename="$(find arm_macros)/urdf/macros.xacro"/>
  <link name="base"/>
  <xacro:link_joint n="1" parent="base" z="0.15" axis="0 0 1"/>
  <xacro:link_joint n="2" parent="l1" z="0.05" roll="${pi/2}" axis="0 0 1"/>
  <xacro:link_joint n="3" parent="l2" z="${upper}" axis="0 1 0"/>
  <xacro:link_joint n="4" parent="l3" z="${lower}" axis="1 0 0"/>
  <xacro:link_joint n="5" parent="l4" z="0.08" roll="-0.3" axis="0 0 1"/>
  <xacro:link_joint n="6" parent="l5" z="0.07" axis="0 1 0"/>
  <link name="flange"/>
  <joint name="flange_fixed" type="fixed">
    <parent link="l6"/><child link="flange"/><origin xyz="0 0 $(arg tool_length)" rpy="0 0 0"/>
  </joint>
</robot>
"""


def _plain_arm(tool_length: float) -> str:
    """The URDF the xacro above means, written out by hand."""
    rows = [(1, "base", 0.15, 0.0, "0 0 1"), (2, "l1", 0.05, math.pi / 2, "0 0 1"), (3, "l2", 0.3, 0.0, "0 1 0"),
            (4, "l3", 0.225, 0.0, "1 0 0"), (5, "l4", 0.08, -0.3, "0 0 1"), (6, "l5", 0.07, 0.0, "0 1 0")]
    body = "".join(
        f'<link name="l{n}"/><joint name="j{n}" type="revolute"><parent link="{p}"/><child link="l{n}"/>'
        f'<origin xyz="0.01 0.02 {z!r}" rpy="{roll!r} 0 {math.pi / 8!r}"/><axis xyz="{axis}"/>'
        f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>' for n, p, z, roll, axis in rows)
    return (f'<robot name="plain_arm"><link name="base"/>{body}<link name="flange"/>'
            f'<joint name="flange_fixed" type="fixed"><parent link="l6"/><child link="flange"/>'
            f'<origin xyz="0 0 {tool_length!r}" rpy="0 0 0"/></joint></robot>')


@pytest.fixture
def xacro_files(tmp_path):
    macros = tmp_path / "macros_pkg"
    (macros / "urdf").mkdir(parents=True)
    (macros / "urdf" / "macros.xacro").write_text(MACROS)
    arm = tmp_path / "arm_description" / "urdf" / "arm.urdf.xacro"
    arm.parent.mkdir(parents=True)
    arm.write_text(ARM)
    plain = tmp_path / "plain.urdf"
    plain.write_text(_plain_arm(0.2))
    return arm, macros, plain


def test_xacro_matches_the_plain_urdf(xacro_files):
    arm, macros, plain = xacro_files
    opts = LoadOptions(package_dirs=(("arm_macros", macros),), xacro_args=(("tool_length", "0.2"),))
    a = load_robot(str(arm), tool_frame="flange", options=opts)
    b = load_robot(str(plain), tool_frame="flange")
    assert a.joint_names == b.joint_names == [f"j{i}" for i in range(1, 7)]
    for ja, jb in zip(a.model.jointPlacements, b.model.jointPlacements):
        np.testing.assert_allclose(ja.homogeneous, jb.homogeneous, atol=1e-12)
    angles = a.random_angles(np.random.default_rng(0), 20)
    ca, cb = dh.chain_from_robot(a), dh.chain_from_robot(b)
    np.testing.assert_allclose(dh.forward_kinematics(ca, ca.params, angles), dh.forward_kinematics(cb, cb.params, angles), atol=1e-12)
    assert a.source_files == (arm.resolve(), (macros / "urdf" / "macros.xacro").resolve())
    # the default argument gives another tool length: the argument really is used
    default = load_robot(str(arm), tool_frame="flange", options=LoadOptions(package_dirs=(("arm_macros", macros),)))
    cd = dh.chain_from_robot(default)
    gap = dh.forward_kinematics(cb, cb.params, angles)[:, :3, 3] - dh.forward_kinematics(cd, cd.params, angles)[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(gap, axis=1), 0.1, atol=1e-12)


def test_xacro_calibrated_output_is_plain_urdf(xacro_files, tmp_path, capsys):
    arm, macros, plain = xacro_files
    flags = ["--tool-frame", "flange", "--package-dir", f"arm_macros={macros}", "--xacro-arg", "tool_length:=0.2"]
    robot = load_robot(str(plain), tool_frame="flange")
    s = simulate.simulate_session(robot, np.random.default_rng(3), points=3, orientations=10)
    write_csv(tmp_path / "d.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    out = tmp_path / "out" / "cal.urdf"
    out.parent.mkdir()
    assert main(["calibrate", str(arm), *flags, "--data", str(tmp_path / "d.csv"), "--distance", d.a, d.b, repr(d.metres),
                 "--out", str(out)]) == 0
    assert "plain URDF" in capsys.readouterr().out
    text = out.read_text()
    assert "xacro:" not in text and "xmlns:xacro" not in text and "$(" not in text and "${" not in text
    cal = load_robot(str(out), tool_frame="tcp")
    assert cal.joint_names == robot.joint_names


@pytest.mark.parametrize("edit, expected", [
    (("${upper * 0.75}", "${uper * 0.75}"), "xacro: name 'uper' is not defined"),
    (('<xacro:link_joint n="6"', '<xacro:link_jont n="6"'), "unknown macro name: xacro:link_jont"),
    (("$(arg tool_length)", "$(arg tool_len)"), "Undefined substitution argument tool_len"),
    (('<link name="base"/>', '<link name="base">'), "xacro: malformed XML"),
    (("$(find arm_macros)", "$(find other_macros)"), "package 'other_macros' not found (give --package-dir other_macros=DIR"),
])
def test_xacro_errors_are_one_line(xacro_files, capsys, edit, expected):
    arm, macros, _ = xacro_files
    arm.write_text(ARM.replace(*edit))
    assert main(["dh", str(arm), "--tool-frame", "flange", "--package-dir", f"arm_macros={macros}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and str(arm) in err and expected in err, err
