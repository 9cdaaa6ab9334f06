"""A calibrated description package for a ROS 2 workspace: the texts of its files, pure functions.

``export --format ros-package --out my_arm_calibration/`` writes (see :mod:`urdfcal.cli.ros_package`)

    my_arm_calibration/
      package.xml          format 3 (REP 149), ament_cmake, exec_depend on the mesh package
      CMakeLists.txt       installs urdf/ config/ meshes/ to share/<package>
      urdf/<robot>.urdf    the calibrated URDF, mesh URIs as package:// of the vendor package or of this one
      config/              the vendor's kinematics YAML of the calibrated arm, where it has one
      meshes/              copies of the meshes (only without --mesh-package)
      README.md            how to point robot_description / MoveIt / the driver at it

Mesh URIs are matched to the vendor package by path: a mesh ``…/meshes/visual/link1.dae`` becomes
the vendor file whose path ends with the longest run of the same trailing components
(``visual/link1.dae``); a tie between vendor files is refused, naming them (narrow the search
with ``--mesh-package NAME/SUBFOLDER``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

PACKAGE_NAME = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_))*[a-z0-9]$")
"""REP 144 package names: lowercase letters, digits and single underscores, starting with a
letter, at least two characters (and, as ROS 2's tools require, not ending with '_')."""


def package_name_problem(name: str) -> str | None:
    """Why ``name`` is not a valid ROS package name (REP 144), or None."""
    if PACKAGE_NAME.match(name):
        return None
    return ("a ROS package name has lowercase letters, digits and single underscores, starts with a letter, has at "
            "least two characters and does not end with '_'")


@dataclass(frozen=True)
class PackageText:
    """What the package states about itself.

    Attributes:
        name: the package name (the --out folder's name).
        robot: the robot's name (the URDF is ``urdf/<robot>.urdf``).
        description: one sentence for package.xml.
        mesh_package: the vendor package the meshes point at, or None (copied into meshes/).
        kinematics: (file name in config/, what it is, how the vendor stack takes it) or None.
        folders: the folders CMakeLists.txt installs.
    """

    name: str
    robot: str
    description: str
    mesh_package: str | None
    kinematics: tuple[str, str, str] | None
    folders: tuple[str, ...]


def package_xml(p: PackageText, maintainer: str, email: str) -> str:
    """package.xml, format 3: name, version, description first (REP 149's order), then maintainer,
    license, the build tool and the run dependencies, and the ament_cmake build type."""
    deps = [p.mesh_package] if p.mesh_package else []
    lines = ['<?xml version="1.0"?>',
             '<?xml-model href="http://download.ros.org/schema/package_format3.xsd" '
             'schematypens="http://www.w3.org/2001/XMLSchema"?>',
             '<package format="3">',
             f"  <name>{escape(p.name)}</name>",
             "  <version>0.1.0</version>",
             f"  <description>{escape(p.description)}</description>",
             f"  <maintainer email={quoteattr(email)}>{escape(maintainer)}</maintainer>",
             "  <license>TODO: License declaration</license>",
             "",
             "  <buildtool_depend>ament_cmake</buildtool_depend>"]
    lines += [f"  <exec_depend>{escape(d)}</exec_depend>" for d in deps]
    lines += ["", "  <export>", "    <build_type>ament_cmake</build_type>", "  </export>", "</package>", ""]
    return "\n".join(lines)


def cmakelists(p: PackageText) -> str:
    """CMakeLists.txt: an ament_cmake package that installs its folders to share/<name>."""
    return "\n".join(["cmake_minimum_required(VERSION 3.8)", f"project({p.name})", "",
                      "find_package(ament_cmake REQUIRED)", "",
                      f"install(DIRECTORY {' '.join(p.folders)}", "  DESTINATION share/${PROJECT_NAME})", "",
                      "ament_package()", ""])


def readme(p: PackageText, provenance: list[str]) -> str:
    """README.md: what is in the package and how to use it."""
    urdf = f"urdf/{p.robot}.urdf"
    out = [f"# {p.name}", "", f"The calibrated kinematic description of the robot `{p.robot}`, written by urdfcal.", ""]
    out += [f"- {line}" for line in provenance]
    out += ["", "## Build", "", "Put this folder in your workspace's `src/` and build it:", "", "```sh",
            f"colcon build --packages-select {p.name}", "source install/setup.bash", "```", ""]
    if p.mesh_package:
        out += [f"The URDF's meshes are `package://{p.mesh_package}/...`: the workspace (or the installed ROS "
                f"distribution) must hold `{p.mesh_package}`.", ""]
    else:
        out += [f"The URDF's meshes are copies in `meshes/` (`package://{p.name}/meshes/...`).", ""]
    out += ["## robot_description", "", "Publish the calibrated URDF as `robot_description` (launch file, Python):",
            "", "```python", "import os", "from ament_index_python.packages import get_package_share_directory", "",
            f"urdf = os.path.join(get_package_share_directory('{p.name}'), '{urdf}')",
            "with open(urdf) as f:", "    robot_description = {'robot_description': f.read()}",
            "# Node(package='robot_state_publisher', executable='robot_state_publisher', parameters=[robot_description])",
            "```", "", "## MoveIt", "",
            "In a MoveIt configuration package (MoveIt Setup Assistant, or `moveit_configs_utils`), use this URDF:", "",
            "```python", "from moveit_configs_utils import MoveItConfigsBuilder", "",
            f"config = (MoveItConfigsBuilder('{p.robot}', package_name='<your>_moveit_config')",
            f"          .robot_description(file_path=os.path.join(get_package_share_directory('{p.name}'), '{urdf}'))",
            "          .to_moveit_configs())", "```", "",
            "The link and joint names are those of the URDF it was calibrated from, so the SRDF, controllers "
            "and kinematics solvers of that configuration apply unchanged.", ""]
    if p.kinematics is not None:
        file, what, use = p.kinematics
        out += ["## The vendor's kinematics file", "", f"`config/{file}` is {what} for the calibrated arm. {use}", ""]
    return "\n".join(out)


def rewrite_mesh_uris(text: str, mapping: dict[str, str]) -> str:
    """``text`` with every ``filename="OLD"`` (either quote) of ``mapping`` set to its new value;
    all else unchanged."""
    def swap(m: re.Match) -> str:
        quote, value = m.group(1), m.group(2)
        new = mapping.get(value)
        return m.group(0) if new is None else f"filename={quote}{new}{quote}"

    return re.sub(r"""filename\s*=\s*(["'])(.*?)\1""", swap, text)


def match_mesh(parts: tuple[str, ...], candidates: list[tuple[str, ...]]) -> tuple[str, ...] | list[tuple[str, ...]] | None:
    """The candidate path (components) sharing the longest trailing run of components with
    ``parts`` (the file name at least); a list of the tied ones when several share the longest
    run; None when none has the file name."""
    def common(c: tuple[str, ...]) -> int:
        n = 0
        while n < min(len(c), len(parts)) and c[-1 - n] == parts[-1 - n]:
            n += 1
        return n

    scored = [(common(c), c) for c in candidates]
    best = max((s for s, _ in scored), default=0)
    if best == 0:
        return None
    top = [c for s, c in scored if s == best]
    return top[0] if len(top) == 1 else top
