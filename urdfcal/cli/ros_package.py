"""``export --format ros-package``: the files of a calibrated description package (texts from
:mod:`urdfcal.outputs.ros_package`), the vendor package's meshes found or copied, all staged in
one output plan (nothing is written unless everything is)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import RobotError, UrdfcalError

MESH_SUFFIXES = {".dae", ".stl", ".obj", ".ply", ".glb", ".gltf", ".mesh"}
"""Files of a vendor package considered as meshes when matching (case-insensitive)."""


def _mesh_uris(xml: bytes) -> list[str]:
    """The ``filename`` of every ``<mesh>`` and ``<texture>`` of a URDF, in order, once each."""
    root = ET.fromstring(xml)
    uris = [e.get("filename", "") for e in root.iter() if e.tag in ("mesh", "texture")]
    return list(dict.fromkeys(u for u in uris if u.strip()))


def _uri_parts(uri: str) -> tuple[str, ...]:
    path = uri.split("://", 1)[1] if "://" in uri else uri
    return tuple(p for p in path.replace("\\", "/").split("/") if p)


def _vendor_mapping(uris: list[str], spec: str, resolver) -> tuple[dict[str, str], str]:
    """package:// URIs of the vendor package (``NAME`` or ``NAME/SUBFOLDER``) for each mesh URI."""
    from ..outputs.ros_package import match_mesh

    name, _, sub = spec.partition("/")
    root = resolver.package_root(name)
    if root is None:
        raise UrdfcalError(f"--mesh-package {spec}: package '{name}' not found; give --package-dir {name}=DIR (its "
                           "folder, with package.xml) or source the ROS workspace that holds it")
    base = root / sub if sub else root
    if not base.is_dir():
        raise UrdfcalError(f"--mesh-package {spec}: no folder '{sub}' in {root}")
    files = sorted(p.relative_to(root).parts for p in base.rglob("*")
                   if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    mapping = {}
    for uri in uris:
        found = match_mesh(_uri_parts(uri), files)
        if found is None:
            raise UrdfcalError(f"--mesh-package {spec}: no file named '{_uri_parts(uri)[-1]}' (mesh {uri}) in {base}; "
                               "name the package that has the robot's meshes, or leave --mesh-package out to copy them")
        if isinstance(found, list):
            raise UrdfcalError(f"--mesh-package {spec}: mesh {uri} matches {len(found)} files equally well "
                               f"({', '.join('/'.join(f) for f in found[:3])}); narrow it, e.g. --mesh-package "
                               f"{name}/{'/'.join(found[0][:-2]) or 'SUBFOLDER'}")
        mapping[uri] = f"package://{name}/{'/'.join(found)}"
    return mapping, name


def _copied_mapping(uris: list[str], resolvers, package: str) -> tuple[dict[str, str], dict[Path, Path]]:
    """package://<package>/meshes/... URIs for each mesh, and the files to copy (source → meshes/ path)."""
    import os

    sources = {}
    for uri in uris:
        path = next((p for p in (r.resolve(uri) for r in resolvers) if p is not None and p.is_file()), None)
        if path is None:
            raise UrdfcalError(f"mesh {uri}: not found to copy; give --package-dir NAME=DIR for its package, or "
                               "--mesh-package NAME to point at an installed vendor package instead")
        sources[uri] = path.resolve()
    if not sources:
        return {}, {}
    common = Path(os.path.commonpath([str(p.parent) for p in sources.values()]))
    mapping, copies = {}, {}
    for uri, path in sources.items():
        rel = path.relative_to(common)
        mapping[uri] = f"package://{package}/meshes/{rel.as_posix()}"
        copies[path] = Path("meshes") / rel
    return mapping, copies


def _kinematics(args, robot, calibrated):
    """(file name, text, what it is, how to use it) of the vendor kinematics YAML, or None."""
    from ..model.franka_kinematics import render_kinematics_yaml
    from ..outputs import exports

    target = calibrated or robot
    angles = target.random_angles(np.random.default_rng(0), 200)
    try:
        values = exports.franka_kinematics(robot, calibrated)
    except RobotError:
        values = None
    if values is not None:
        pos, ang = exports.franka_chain_error(target, values, angles)
        if max(pos, ang) > 1e-9:
            raise RobotError(f"{args.calibrated or robot.urdf_path}: franka_description's chain from the exported values "
                             f"is {pos:.2e} m off; nothing written")
        text = render_kinematics_yaml(values, [f"urdfcal export (format ros-package): franka_description kinematics of "
                                               f"{robot.name}, checked to {pos:.1e} m / {ang:.1e} rad"])
        return ("kinematics.yaml", text, "franka_description's `robots/<arm>/kinematics.yaml`",
                "Use it in place of franka_description's own (the `kinematics` parameter of its `franka_robot` "
                "macro, or a copy of franka_description with this file) to get the calibrated arm with the vendor's "
                "meshes, hand and ros2_control tags.")
    try:
        kin = exports.ur_kinematics(robot, calibrated)
    except RobotError:
        return None
    pos, ang = exports.ur_chain_error(target, kin, angles)
    if max(pos, ang) > 1e-6:
        raise RobotError(f"{args.calibrated or robot.urdf_path}: the ur_description chain from the exported values is "
                         f"{pos * 1e3:.4f} mm off; nothing written")
    text = exports.render_ur_kinematics(kin, [f"urdfcal export (format ros-package): ur_description kinematics of "
                                              f"{robot.name}, checked to {pos:.1e} m / {ang:.1e} rad"])
    return ("kinematics.yaml", text, "ur_description's kinematics YAML (`kinematics_params_file`)",
            "Give it to the UR driver: `ros2 launch ur_robot_driver ur_control.launch.py ... "
            "kinematics_params_file:=$(ros2 pkg prefix --share <this package>)/config/kinematics.yaml` "
            "(the driver logs a calibration-checksum mismatch: expected).")


def stage_package(args, robot, calibrated, plan) -> list[str]:
    """Stage the package's files in ``plan`` (declared under ``args.out``); the lines to print."""
    from ..outputs.ros_package import PackageText, cmakelists, package_name_problem, package_xml, readme, rewrite_mesh_uris

    out = Path(args.out)
    name = out.resolve().name
    problem = package_name_problem(name)
    if problem is not None:
        raise UrdfcalError(f"--out {args.out}: '{name}' is the package name, and {problem} (e.g. my_arm_calibration)")
    target = calibrated or robot
    xml = target.urdf_xml
    uris = _mesh_uris(xml)
    copies: dict[Path, Path] = {}
    if args.mesh_package:
        mapping, mesh_package = _vendor_mapping(uris, args.mesh_package, target.packages)
    else:
        mapping, copies = _copied_mapping(uris, [target.packages, robot.packages], name)
        mesh_package = None
    kin = _kinematics(args, robot, calibrated)
    folders = ("urdf",) + (("config",) if kin else ()) + (("meshes",) if copies else ())
    source = f"calibrated URDF {Path(args.calibrated).name}" if calibrated else f"nominal {robot.urdf_path.name}"
    text = PackageText(name, robot.name, f"Calibrated kinematic description of {robot.name} (urdfcal)",
                       mesh_package, None if kin is None else kin[0:1] + kin[2:], folders)
    provenance = [f"`urdf/{robot.name}.urdf`: the {source} ({robot.base_frame} -> {robot.tool_frame}), "
                  f"{len(mapping)} mesh reference(s) rewritten"]
    plan.folder(out)
    staged = {"package.xml": package_xml(text, args.maintainer or "urdfcal user",
                                         args.maintainer_email or "user@example.com"),
              "CMakeLists.txt": cmakelists(text), "README.md": readme(text, provenance),
              f"urdf/{robot.name}.urdf": rewrite_mesh_uris(xml.decode("utf-8"), mapping)}
    if kin is not None:
        staged[f"config/{kin[0]}"] = kin[1]
    folders_needed = sorted({p for rel in [*staged, *(r.as_posix() for r in copies.values())]
                             for p in Path(rel).parents if str(p) != "."}, key=lambda p: len(p.parts))
    for folder in folders_needed:
        plan.folder(out / folder)
    for rel, content in staged.items():
        plan.file(out / rel, "--out")
        plan.stage(out / rel, content)
    for src, copy in copies.items():
        plan.file(out / copy, "--out")
        plan.stage(out / copy, src.read_bytes())
    lines = [f"wrote {args.out}: ROS package '{name}' (package.xml, CMakeLists.txt, README.md, urdf/{robot.name}.urdf"
             + (f", config/{kin[0]}" if kin else "") + (f", {len(copies)} mesh(es) in meshes/" if copies else "") + ")"]
    if mesh_package:
        lines.append(f"  meshes point at package://{mesh_package}/... ({len(mapping)} reference(s)); the workspace must "
                     f"hold {mesh_package}")
    lines.append(f"  build: colcon build --packages-select {name}; then see {out / 'README.md'}")
    return lines

