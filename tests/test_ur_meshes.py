"""UR profiles draw ur_description's visual meshes when the user has the package
(``--package-dir ur_description=DIR``), placed as ur_description's macro places them; otherwise the
page and the command say in one line that they draw cylinders and how to get the meshes.

The package here is a tiny fake ur_description tree: one triangle per mesh file, each of another
size, so that a drawn triangle names the file it came from. The expected placements are
transcribed from UniversalRobots/Universal_Robots_ROS2_Description 2.4.5: the ``<visual><origin>``
of each link in ``urdf/ur_macro.xacro`` with ``config/<model>/physical_parameters.yaml``
(``shoulder_offset``, ``elbow_offset``) and ``visual_parameters.yaml`` (mesh paths, the wrists'
``visual_offset``).
"""

from __future__ import annotations

import re
from math import pi

import numpy as np
import pinocchio as pin
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import RobotError
from urdfcal.model.robot import LoadOptions, load_robot
from urdfcal.outputs import viz
from urdfcal.session.data import write_csv

UR5E = {  # link: (mesh path in the package, visual xyz [m], visual rpy [rad])
    "base_link_inertia": ("meshes/ur5e/visual/base.dae", (0, 0, 0), (0, 0, pi)),
    "shoulder_link": ("meshes/ur5e/visual/shoulder.dae", (0, 0, 0), (0, 0, pi)),
    "upper_arm_link": ("meshes/ur5e/visual/upperarm.dae", (0, 0, 0.138), (pi / 2, 0, -pi / 2)),
    "forearm_link": ("meshes/ur5e/visual/forearm.dae", (0, 0, 0.007), (pi / 2, 0, -pi / 2)),
    "wrist_1_link": ("meshes/ur5e/visual/wrist1.dae", (0, 0, -0.127), (pi / 2, 0, 0)),
    "wrist_2_link": ("meshes/ur5e/visual/wrist2.dae", (0, 0, -0.0997), (0, 0, 0)),
    "wrist_3_link": ("meshes/ur5e/visual/wrist3.dae", (0, 0, -0.0989), (pi / 2, 0, 0)),
}
UR16E = {  # the UR16e: the UR10e's base, shoulder and wrists, its own upper arm and forearm
    "base_link_inertia": ("meshes/ur10e/visual/base.dae", (0, 0, 0), (0, 0, pi)),
    "shoulder_link": ("meshes/ur10e/visual/shoulder.dae", (0, 0, 0), (0, 0, pi)),
    "upper_arm_link": ("meshes/ur16e/visual/upperarm.dae", (0, 0, 0.176), (pi / 2, 0, -pi / 2)),
    "forearm_link": ("meshes/ur16e/visual/forearm.dae", (0, 0, 0.040), (pi / 2, 0, -pi / 2)),
    "wrist_1_link": ("meshes/ur10e/visual/wrist1.dae", (0, 0, -0.135), (pi / 2, 0, 0)),
    "wrist_2_link": ("meshes/ur10e/visual/wrist2.dae", (0, 0, -0.12), (0, 0, 0)),
    "wrist_3_link": ("meshes/ur10e/visual/wrist3.dae", (0, 0, -0.1168), (pi / 2, 0, 0)),
}
UR5_CB3 = {"upper_arm_link": ("meshes/ur5/visual/upperarm.dae", (0, 0, 0.13585), (pi / 2, 0, -pi / 2)),
           "wrist_3_link": ("meshes/ur5/visual/wrist3.dae", (0, 0, -0.0818), (pi / 2, 0, 0))}

DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
<asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
<library_geometries><geometry id="m"><mesh>
<source id="p"><float_array id="pa" count="9">{v}</float_array><technique_common><accessor source="#pa" count="3" stride="3">
<param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
<vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
<triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p></triangles>
</mesh></geometry></library_geometries>
<library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#m"/></node></visual_scene></library_visual_scenes>
<scene><instance_visual_scene url="#s"/></scene></COLLADA>
"""


def _triangle(k: int) -> np.ndarray:
    """The triangle of the k-th fake mesh file (3, 3) [m]: its size says which file it is."""
    s = 0.01 * (k + 1)
    return np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [0.0, 0.3 * s, 0.7 * s]])


@pytest.fixture(scope="module")
def ur_description(tmp_path_factory):
    """A fake ur_description: package.xml and a one-triangle .dae at every path the profiles name."""
    root = tmp_path_factory.mktemp("ws") / "ur_description"
    paths = sorted({f for table in (UR5E, UR16E) for f, _, _ in table.values()}
                   | {f"meshes/ur5/visual/{n}.dae" for n in ("base", "shoulder", "upperarm", "forearm", "wrist1",
                                                              "wrist2", "wrist3")})
    for k, rel in enumerate(paths):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(DAE.format(v=" ".join(f"{x:g}" for x in _triangle(k).ravel())))
    (root / "package.xml").write_text("<package><name>ur_description</name></package>\n")
    return root, {rel: k for k, rel in enumerate(paths)}


def _options(root, **kwargs) -> LoadOptions:
    return LoadOptions(package_dirs=(("ur_description", root),), **kwargs)


def _check_meshes(robot, expected, root, index):
    """Every link of ``expected`` draws its file's triangle where ur_description's macro puts it
    (in the link frame), and the URDF names the package file."""
    xml = robot.urdf_xml.decode()
    parts = {robot.model.frames[obj.parentFrame].name: (obj, mesh) for obj, mesh in viz.visual_parts(robot, robot.model, False)}
    for link, (rel, xyz, rpy) in expected.items():
        assert re.search(rf'<link name="{link}">.*?<mesh filename="package://ur_description/{re.escape(rel)}"/>', xml)
        obj, mesh = parts[link]
        assert obj.meshPath == str((root / rel).resolve())
        truth = _triangle(index[rel]) @ pin.rpy.rpyToMatrix(*rpy).T + np.array(xyz)
        # the file's vertices placed by the geometry's placement (on its joint), seen from the link's frame
        M = robot.model.frames[obj.parentFrame].placement.inverse() * obj.placement
        drawn = mesh.vertices.astype(float) @ M.rotation.T + M.translation
        gaps = np.linalg.norm(drawn[:, None] - truth[None], axis=2)  # the loader may reorder the vertices
        assert len(drawn) == 3 and gaps.min(axis=0).max() < 1e-6 and gaps.min(axis=1).max() < 1e-6, (link, drawn, truth)


def test_ur5e_and_ur16e_draw_ur_descriptions_meshes_where_its_macro_puts_them(ur_description):
    root, index = ur_description
    for name, expected in (("ur5e", UR5E), ("ur16e", UR16E)):
        robot = load_robot(name, options=_options(root))
        assert robot.visuals_note == "" and viz.mesh_notes(robot) == []
        assert "cylinder" not in robot.urdf_xml.decode()
        _check_meshes(robot, expected, root, index)


def test_cb3_with_kinematics_draws_the_meshes_too(ur_description, tmp_path):
    root, index = ur_description
    rows = (("shoulder", "0 0 0.089159 0 0 0"), ("upper_arm", "0 0 0 1.570796327 0 0"), ("forearm", "-0.425 0 0 0 0 0"),
            ("wrist_1", "-0.39225 0 0.10915 0 0 0"), ("wrist_2", "0 -0.09465 0 1.570796327 0 0"),
            ("wrist_3", "0 0.0823 0 1.570796326589793 3.141592653589793 3.141592653589793"))  # ur_description's ur5 file
    (tmp_path / "cal.yaml").write_text("kinematics:\n" + "".join(
        f"  {seg}: {{{', '.join(f'{k}: {v}' for k, v in zip(('x', 'y', 'z', 'roll', 'pitch', 'yaw'), values.split()))}}}\n"
        for seg, values in rows))
    robot = load_robot("ur5", options=_options(root, ur_kinematics=tmp_path / "cal.yaml"))
    _check_meshes(robot, UR5_CB3, root, index)
    plain = load_robot("ur5", options=_options(root))  # without --kinematics: example-robot-data's URDF and meshes
    assert "package://example-robot-data/" in plain.urdf_xml.decode() and plain.visuals_note == ""


def test_without_the_package_the_page_says_it_draws_cylinders(ur_description, tmp_path, capsys):
    root, _ = ur_description
    robot = load_robot("ur5e")
    s = simulate.simulate_session(robot, np.random.default_rng(1), points=3, orientations=8)
    write_csv(tmp_path / "data.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    base = ["calibrate", "ur5e", "--data", str(tmp_path / "data.csv"), "--distance", d.a, d.b, repr(d.metres),
            "--out", str(tmp_path / "o.urdf"), "--force"]
    line = ("ur5e is drawn with plain cylinders: its URDF is generated from a DH table; give --package-dir "
            "ur_description=DIR for ur_description's meshes (a clone of github.com/UniversalRobots/"
            "Universal_Robots_ROS2_Description, or /opt/ros/<distro>/share/ur_description)")
    assert main(base + ["--html", str(tmp_path / "cyl.html")]) == 0
    err = capsys.readouterr().err
    assert f"view: {line}" in err.splitlines()
    page = (tmp_path / "cyl.html").read_text()
    assert page.count("urdfcal-visuals") == 1 and line.replace("'", "&#x27;").replace("<", "&lt;").replace(">", "&gt;") in page
    assert main(base + ["--html", str(tmp_path / "mesh.html"), "--package-dir", f"ur_description={root}"]) == 0
    assert "cylinders" not in capsys.readouterr().err
    assert "urdfcal-visuals" not in (tmp_path / "mesh.html").read_text()
    assert "package://ur_description/meshes/ur5e/visual/wrist3.dae" in (tmp_path / "o.urdf").read_text()


def test_a_missing_mesh_file_is_named(ur_description, tmp_path):
    root, _ = ur_description
    partial = tmp_path / "ur_description"
    for f in root.rglob("*"):
        if f.is_file() and f.name != "wrist2.dae":
            (partial / f.relative_to(root)).parent.mkdir(parents=True, exist_ok=True)
            (partial / f.relative_to(root)).write_bytes(f.read_bytes())
    notes = viz.mesh_notes(load_robot("ur5e", options=_options(partial)))
    assert len(notes) == 1 and "1 mesh file(s) not found" in notes[0] and "the package folder was found" in notes[0]
    assert "package://ur_description/meshes/ur5e/visual/wrist2.dae" in notes[0]


@pytest.mark.parametrize("table, words", [
    ('files = ["a.dae"]\noffsets = [0, 0, 0, 0, 0]', "files must be a list of 7 paths inside the package"),
    ('files = ["../x.dae", "b", "c", "d", "e", "f", "g"]\noffsets = [0, 0, 0, 0, 0]', "files must be a list of 7"),
    ('files = ["a", "b", "c", "d", "e", "f", "g"]\noffsets = [0, 0, 0]', "offsets must be a list of 5 finite numbers"),
])
def test_bad_ur_meshes_table_is_one_line(tmp_path, table, words):
    from urdfcal.model.robot import PROFILES_DIR

    text = (PROFILES_DIR / "ur5e.toml").read_text()
    profile = tmp_path / "mine.toml"
    profile.write_text(text[:text.index("[ur_meshes]")] + "[ur_meshes]\n" + table + "\n")
    with pytest.raises(RobotError) as info:
        load_robot(str(profile))
    assert words in str(info.value) and "\n" not in str(info.value) and str(profile) in str(info.value)
