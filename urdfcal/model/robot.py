"""Loading a robot and extracting the serial chain between a base frame and a tool frame.

A ``ROBOT`` argument is one of
- a path to a URDF file, or a xacro file (``.xacro``; expanded with the ``xacro`` package),
- a path to a profile (TOML) or the name of a profile shipped in ``urdfcal/robots/``,
- the name of an example-robot-data robot (``ur5``, ``panda``, ...).
Names match case-insensitively; an unknown name gets a "did you mean" hint.

The chain is the ordered list of 1-DoF joints on the kinematic-tree path from the body that
carries the base frame down to the body that carries the tool frame. Joints outside it are held
at a reference configuration (neutral, or the profile's values).
"""

from __future__ import annotations

import importlib.util
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._records import record
from ..errors import RobotError, did_you_mean
from .packages import PackageResolver

if TYPE_CHECKING:  # the Franka and UR DH tables are read only for their profiles (~2 ms each to import)
    from .franka_kinematics import FrankaTable
    from .ur_dh import URMeshes, URTable
from .xmlsafe import (
    check_no_dtd,
    parse_robot_xml,
    parse_urdf_tree,
    read_urdf_text,
    read_urdf_utf8,
    without_processing_instructions,
)


def _package_dir(name: str, checkout: Path | None = None) -> Path:
    """The folder of an installed (non-zipped) package, found without importing it or
    importlib.resources (which brings zipfile and its readers: ~3 ms of every process).
    ``checkout``: where a source checkout keeps it, used when the package is not found (the
    checkout's ``urdfcal/`` imported as it is, e.g. the tests run from the checkout beside a
    wheel install, whose ``urdfcal`` the checkout's shadows)."""
    spec = importlib.util.find_spec(name)
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    if checkout is not None and (checkout / "__init__.py").is_file():
        return checkout
    raise RobotError(f"the package {name} is not installed: reinstall urdfcal")


PROFILES_DIR = _package_dir("urdfcal.robots", Path(__file__).resolve().parents[2] / "robots")
"""The robot profiles: the package ``urdfcal.robots`` (the top-level ``robots/`` of the source,
which the wheel and an editable install map there), or a checkout's ``robots/``."""

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}

# example-robot-data names whose loader reads another robot's URDF (its ``ur3`` loader is the
# UR5 one): the file that really describes the named robot, in the same folder.
_BUNDLED_FILE_FIXES = {"ur3": "ur3_robot.urdf"}


TOLERANCE_KEYS = {"xyz_mm": ("xyz", 1e-3), "rpy_deg": ("rpy", float(np.pi / 180.0)),
                  "offset_deg": ("offset", float(np.pi / 180.0))}
"""Keys of a profile's ``[tolerances]`` table: (field of :class:`ToleranceSpec`, SI per unit)."""

JOINT_TOLERANCE_KEYS = {**TOLERANCE_KEYS, "offset_mm": ("offset", 1e-3)}
"""Keys of ``[tolerances.joints.NAME]`` (``offset_mm`` for a prismatic joint's zero)."""

MIN_TOLERANCE = 1e-6
"""Smallest tolerance accepted [m or rad]: no URDF is that exact, and it would freeze the parameters."""


@record(frozen=True)
class ToleranceSpec:
    """Joint-origin tolerances (one standard deviation) stated for a robot, in SI units; ``None``
    where not stated. ``xyz`` [m per axis] and ``rpy`` [rad per axis] of each chain joint's
    ``<origin>``, ``offset`` [rad; m for a prismatic joint] of its zero; ``joints`` per-joint
    overrides ``{name: {"xyz" | "rpy" | "offset": value}}``."""

    xyz: float | None = None
    rpy: float | None = None
    offset: float | None = None
    joints: dict[str, dict[str, float]] = field(default_factory=dict)


def check_tolerance(value, where: str) -> float:
    """``value`` [m or rad] as a float, or a RobotError naming ``where`` (positive, finite, ≥ 1e-6)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise RobotError(f"{where} = {value!r}: a tolerance must be a positive finite number")
    if value < MIN_TOLERANCE:
        raise RobotError(f"{where} = {value:g} (SI {value:g} m or rad) is below {MIN_TOLERANCE:g}: no URDF is "
                         "that exact, and it would freeze the parameters")
    return float(value)


def _read_tolerances(raw, path: Path) -> ToleranceSpec:
    """A profile's ``[tolerances]`` table (mm, deg) as a ToleranceSpec (SI)."""
    if not isinstance(raw, dict):
        raise RobotError(f"{path}: 'tolerances' must be a table ([tolerances] with xyz_mm, rpy_deg, offset_deg)")
    glob: dict[str, float] = {}
    joints: dict[str, dict[str, float]] = {}
    for key, value in raw.items():
        if key == "joints":
            if not isinstance(value, dict):
                raise RobotError(f"{path}: [tolerances.joints] must hold tables [tolerances.joints.NAME]")
            for name, table in value.items():
                if not isinstance(table, dict):
                    raise RobotError(f"{path}: [tolerances.joints.{name}] must be a table (xyz_mm, rpy_deg, offset_deg)")
                joints[name] = {}
                for k, v in table.items():
                    if k not in JOINT_TOLERANCE_KEYS:
                        raise RobotError(f"{path}: [tolerances.joints.{name}] has unknown key '{k}' "
                                         f"(use {', '.join(JOINT_TOLERANCE_KEYS)})")
                    fld, unit = JOINT_TOLERANCE_KEYS[k]
                    joints[name][fld] = check_tolerance(v, f"{path}: [tolerances.joints.{name}] {k}") * unit
            continue
        if key not in TOLERANCE_KEYS:
            raise RobotError(f"{path}: [tolerances] has unknown key '{key}' (use {', '.join(TOLERANCE_KEYS)}, "
                             "and [tolerances.joints.NAME] tables)")
        fld, unit = TOLERANCE_KEYS[key]
        glob[fld] = check_tolerance(value, f"{path}: [tolerances] {key}") * unit
    return ToleranceSpec(joints=joints, **glob)


def check_tolerance_joints(spec: ToleranceSpec, joint_names: list[str], where: str) -> None:
    """Every per-joint override names a chain joint, else a RobotError naming it and the chain."""
    for name in spec.joints:
        if name not in joint_names:
            raise RobotError(f"{where}: tolerance override for '{name}', which is no joint of the chain "
                             f"(chain joints: {', '.join(joint_names)}){did_you_mean(name, joint_names)}")


@record(frozen=True)
class Profile:
    """What a profile file says: where the URDF is, which frames delimit the chain, and how far
    its joint origins may be off (``[tolerances]``)."""

    urdf: str
    base_frame: str | None = None
    tool_frame: str | None = None
    joint_values: dict[str, float] = field(default_factory=dict)
    source: Path | None = None
    ur_dh: "URTable | None" = None
    tolerances: ToleranceSpec = field(default_factory=ToleranceSpec)
    franka: "FrankaTable | None" = None
    generated: bool = False
    """True for a profile with a [ur_dh] table and no URDF: the URDF is generated from the table.
    A profile with both (the CB3 arms) loads its URDF, and its table checks a --kinematics file."""
    ur_meshes: "URMeshes | None" = None
    """ur_description's visual meshes for a URDF generated from [ur_dh] ([ur_meshes])."""


@record(frozen=True)
class LoadOptions:
    """How to read the user's files: ``--package-dir``, ``--xacro-arg``, ``--allow-mesh-dir``.

    Attributes:
        package_dirs: (name, folder) pairs that resolve ``package://name`` and ``$(find name)``.
        xacro_args: (name, value) pairs passed to xacro as ``name:=value``.
        mesh_dirs: extra folders whose meshes the viewer may inline in a page.
        environ: the ROS variables to use (``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH``).
        ur_kinematics: a kinematics YAML (``--kinematics``) whose joint origins replace a
            profile's nominal ones: UR's (the controller's factory calibration) for a UR DH
            profile, franka_description's ``kinematics.yaml`` for a ``[franka]`` profile.
    """

    package_dirs: tuple[tuple[str, Path], ...] = ()
    xacro_args: tuple[tuple[str, str], ...] = ()
    mesh_dirs: tuple[Path, ...] = ()
    environ: tuple[tuple[str, str], ...] = ()
    ur_kinematics: Path | None = None


@record
class Robot:
    """A Pinocchio model plus the description of its calibrated chain.

    Attributes:
        name: Display name (profile, bundled name or file stem).
        urdf_path: The URDF (or xacro) file the model was built from.
        urdf_xml: The plain URDF text the model was built from (xacro expanded), UTF-8 bytes.
        source_files: Every input file the robot was read from (URDF or xacro and its includes,
            the profile TOML); outputs must never replace them.
        packages: Resolves ``package://`` and relative file references of the URDF.
        model: Full Pinocchio model of the URDF (fixed base).
        base_frame, tool_frame: Frame names delimiting the chain.
        joint_ids: Pinocchio joint indices of the chain, base to tool.
        joint_names: URDF names of the chain joints.
        joint_types: ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per chain joint.
        q_reference: Full Pinocchio configuration used for joints outside the chain.
        tolerances: The profile's joint-origin tolerances (``[tolerances]``; empty without).
        visuals_note: One line for pages and commands when the visuals are stand-ins (a URDF
            generated from a profile's table draws cylinders), saying how to get meshes; or "".
    """

    name: str
    urdf_path: Path
    packages: PackageResolver
    model: pin.Model
    base_frame: str
    tool_frame: str
    joint_ids: list[int]
    joint_names: list[str]
    joint_types: list[str]
    q_reference: np.ndarray
    urdf_xml: bytes = b""
    source_files: tuple[Path, ...] = ()
    tolerances: ToleranceSpec = field(default_factory=ToleranceSpec)
    visuals_note: str = ""

    def urdf_tree(self) -> ET.ElementTree:
        """The plain URDF as an ElementTree (comments kept)."""
        return ET.ElementTree(self.urdf_root())

    def urdf_root(self) -> ET.Element:
        """The plain URDF's ``<robot>`` element (comments kept; processing instructions left out:
        the tree is for reading, and urdfdom cannot parse it back with them)."""
        return parse_robot_xml(self.urdf_xml, str(self.urdf_path), keep_pis=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_ids)

    @property
    def base_frame_id(self) -> int:
        return find_frame(self.model, self.base_frame)

    @property
    def tool_frame_id(self) -> int:
        return find_frame(self.model, self.tool_frame)

    @property
    def prismatic(self) -> np.ndarray:
        return np.array([t == "prismatic" for t in self.joint_types])

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the chain joints (rad or m); ±inf for continuous joints."""
        lo, hi = np.full(self.n_joints, -np.inf), np.full(self.n_joints, np.inf)
        for k, (jid, kind) in enumerate(zip(self.joint_ids, self.joint_types)):
            if kind != "continuous":
                iq = self.model.joints[jid].idx_q
                lo[k], hi[k] = self.model.lowerPositionLimit[iq], self.model.upperPositionLimit[iq]
        return lo, hi

    def configurations(self, angles: np.ndarray) -> np.ndarray:
        """Map chain angles (N, n) [rad, or m for prismatic] to Pinocchio configurations (N, nq)."""
        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        q = np.tile(self.q_reference, (angles.shape[0], 1))
        for k, (jid, kind) in enumerate(zip(self.joint_ids, self.joint_types)):
            iq = self.model.joints[jid].idx_q
            if kind == "continuous":
                q[:, iq] = np.cos(angles[:, k])
                q[:, iq + 1] = np.sin(angles[:, k])
            else:
                q[:, iq] = angles[:, k]
        return q

    def frame_poses(self, angles: np.ndarray, model: pin.Model | None = None, frame: str | None = None) -> np.ndarray:
        """T_base_frame (N, 4, 4) by Pinocchio's forward kinematics of the full ``model`` (default
        the robot's; any model with the same joints, e.g. a perturbed true arm) at chain angles
        (N, n); ``frame`` defaults to the tool frame. The one base→frame loop of the project."""
        model = self.model if model is None else model
        data = model.createData()
        fid = self.tool_frame_id if frame is None else find_frame(model, frame)
        bid = self.base_frame_id
        out = np.empty((len(np.atleast_2d(angles)), 4, 4))
        for i, q in enumerate(self.configurations(angles)):
            pin.framesForwardKinematics(model, data, q)
            out[i] = (data.oMf[bid].inverse() * data.oMf[fid]).homogeneous
        return out

    def gravity_torques(self, angles: np.ndarray) -> np.ndarray:
        """Gravity torques (N, n) [Nm, or N for prismatic joints] on the chain joints at chain
        angles (N, n), from the URDF's inertias (Pinocchio's ``computeGeneralizedGravity``; the
        base frame's parent as mounted in the URDF, gravity along its −z)."""
        model, data = self.model, self.model.createData()
        cols = [model.joints[j].idx_v for j in self.joint_ids]
        return np.array([pin.computeGeneralizedGravity(model, data, q)[cols] for q in self.configurations(angles)])

    def random_angles(self, rng: np.random.Generator, count: int, margin: float = 0.0) -> np.ndarray:
        """Uniform random chain angles within the joint limits less ``margin`` (±π for unbounded joints)."""
        return self.angles_in_limits(rng.uniform(size=(count, self.n_joints)), margin)

    def spread_angles(self, count: int) -> np.ndarray:
        """``count`` deterministic configurations spread over the joint ranges (Roberts' R_d
        low-discrepancy sequence), generic enough for rank tests and free of numpy.random."""
        d = self.n_joints
        g = 2.0
        for _ in range(60):  # the unique positive root of g^(d+1) = g + 1
            g = (1.0 + g) ** (1.0 / (d + 1))
        alpha = g ** -np.arange(1.0, d + 1.0)
        return self.angles_in_limits(np.mod(0.5 + np.outer(np.arange(1, count + 1), alpha), 1.0))

    def angles_in_limits(self, unit: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Map (count, n_joints) values in [0, 1) affinely onto the joint ranges less ``margin``."""
        lo, hi = self.joint_limits()
        lo = np.where(np.isfinite(lo), lo, -np.pi)
        hi = np.where(np.isfinite(hi), hi, np.pi)
        inset = np.minimum(margin, 0.25 * (hi - lo))  # short (e.g. prismatic) ranges keep half their span
        return lo + inset + (hi - lo - 2.0 * inset) * unit


def find_frame(model: pin.Model, name: str) -> int:
    """Index of frame ``name`` (a link preferred over a same-named joint frame)."""
    if model.existFrame(name, pin.FrameType.BODY):  # Pinocchio's own look-up: the first such link
        return int(model.getFrameId(name, pin.FrameType.BODY))
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise RobotError(f"unknown frame {_frame_text(name)} in robot '{model.name}'{frame_hint(model, name)}")
    bodies = [i for i in matches if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or matches)[0]


def _frame_text(name: str) -> str:
    return repr(name if len(name) <= 80 else name[:77] + "...")


def frame_hint(model: pin.Model, name: str) -> str:
    """'; did you mean ...?' for an unknown frame ``name`` (close names, or names containing it),
    or the links when none is close."""
    import difflib

    names = list(dict.fromkeys(f.name for f in model.frames if f.name != "universe"))
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    close += [n for n in names if name and name.lower() in n.lower() and n not in close][: 3 - len(close)]
    if close:
        return f"; did you mean {' or '.join(repr(c) for c in close)}?"
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.name != "universe"]
    shown = ", ".join(links[:12]) + (", ..." if len(links) > 12 else "")
    return f" (its links: {shown})"


def carrying_link(model: pin.Model, frame_id: int) -> str:
    """Name of the URDF link rigidly carrying a frame (the frame itself if it is a link)."""
    frame = model.frames[frame_id]
    if frame.type == pin.FrameType.BODY:
        return frame.name
    if frame.type == pin.FrameType.FIXED_JOINT:
        # the child link of a fixed joint shares its frame; Pinocchio adds it right after
        for i in range(frame_id + 1, len(model.frames)):
            f = model.frames[i]
            if f.type == pin.FrameType.BODY and f.parentFrame == frame_id:
                return f.name
    if frame.type == pin.FrameType.JOINT:
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentFrame == frame_id:
                return f.name
    return carrying_link(model, frame.parentFrame)


def bundled_names() -> list[str]:
    """Names of the example-robot-data robots that have a URDF."""
    from example_robot_data.robots_loader import ROBOTS

    return sorted(name for name, loader in ROBOTS.items() if loader.urdf_filename)


def bundled_urdf(name: str) -> Path | None:
    """Path of the URDF of example-robot-data robot ``name`` (exact name), or None if unknown.

    Resolved from the loader's folder and file name, except where the loader reads another
    robot's file (``_BUNDLED_FILE_FIXES``: example-robot-data's ``ur3`` loads the UR5).
    """
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    loader = ROBOTS.get(name)
    if loader is None or not loader.urdf_filename:
        return None
    folder = f"{loader.path}/{loader.urdf_subpath}"
    filename = _BUNDLED_FILE_FIXES.get(name, loader.urdf_filename)
    sub = f"{folder}/{filename}"
    return Path(getModelPath(sub)).resolve() / sub


def read_profile(path: Path) -> Profile:
    """Read a robot profile (TOML: ``urdf`` or a ``[ur_dh]`` table (:mod:`urdfcal.model.ur_dh`),
    ``base_frame``, ``tool_frame``, ``[joints]``, and optionally ``[tolerances]`` with ``xyz_mm``,
    ``rpy_deg``, ``offset_deg`` and per-joint ``[tolerances.joints.NAME]`` tables with the same
    keys, ``offset_mm`` for a prismatic joint)."""
    from ..files import SMALL_INPUT_LIMIT, read_input_text

    try:
        raw = tomllib.loads(read_input_text(path, "profile", RobotError, SMALL_INPUT_LIMIT))
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{path}: malformed profile ({exc})") from None
    table = meshes = None
    if "ur_dh" in raw:
        from .ur_dh import read_meshes, read_table

        table = read_table(raw["ur_dh"], str(path))
        meshes = read_meshes(raw["ur_meshes"], str(path)) if "ur_meshes" in raw else None
    elif "ur_meshes" in raw:
        raise RobotError(f"{path}: [ur_meshes] without a [ur_dh] table (the meshes are for the arm generated from it)")
    franka = None
    if "franka" in raw:
        from .franka_kinematics import read_table as read_franka

        franka = read_franka(raw["franka"], str(path))
    elif "ur_dh" not in raw and "urdf" not in raw:
        raise RobotError(f"{path}: profile has no 'urdf' key (nor a [ur_dh] or [franka] table)")
    joints = raw.get("joints", {})
    if not all(isinstance(v, (int, float)) for v in joints.values()):
        raise RobotError(f"{path}: [joints] values must be numbers")
    return Profile(
        urdf=str(raw.get("urdf", path)),
        base_frame=raw.get("base_frame"),
        tool_frame=raw.get("tool_frame"),
        joint_values={k: float(v) for k, v in joints.items()},
        source=Path(path),
        ur_dh=table,
        tolerances=_read_tolerances(raw["tolerances"], Path(path)) if "tolerances" in raw else ToleranceSpec(),
        franka=franka,
        generated=table is not None and "urdf" not in raw,
        ur_meshes=meshes,
    )


def list_profiles() -> list[str]:
    """Names of the profiles shipped in ``urdfcal/robots/``."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def _match_name(spec: str, names: list[str]) -> str | None:
    """``spec`` itself, or its case-insensitive match among ``names``."""
    if spec in names:
        return spec
    folded = [n for n in names if n.lower() == spec.lower()]
    return folded[0] if len(folded) == 1 else None


_FRANKA_NAMES = {"franka", "fr3", "franka_fr3", "frankaemika", "franka_emika", "franka_panda", "emika"}


def _unknown_robot(spec: str) -> RobotError:
    import re

    lowered = spec.lower().replace("-", "_")
    if lowered in _FRANKA_NAMES:
        return RobotError(
            f"'{spec}': the Franka arms are the profiles 'fr3', 'fer', 'fp3' (franka_description's values, "
            "<arm>_link0 -> <arm>_link8) and 'panda' (example-robot-data's Panda URDF); or give franka_description's "
            "robots/<arm>/<arm>.urdf.xacro with --package-dir franka_description=DIR")
    names = list(dict.fromkeys(list_profiles() + bundled_names()))
    by_lower = {n.lower(): n for n in names}
    import difflib  # only for this message

    close = difflib.get_close_matches(spec.lower(), list(by_lower), n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(by_lower[c]) for c in close)}?" if close else ""
    if re.fullmatch(r"ur\d+e?", lowered):  # no "did you mean": another UR model has other kinematics
        hint = (f"; the Universal Robots arms are {', '.join(ur_profiles())} (UR's DH tables; ur3, ur5, ur10 load "
                "example-robot-data's URDFs); for another model give its URDF (ur_description)")
    return RobotError(
        f"'{spec}' is neither a URDF file (.urdf, .xacro), a profile ({', '.join(list_profiles())}), "
        f"nor an example-robot-data robot name{hint}"
    )


def _is_file_spec(spec: str) -> bool:
    return Path(spec).exists() or Path(spec).suffix.lower() in {".urdf", ".xml", ".xacro", ".toml"} or "/" in spec


def _resolve_urdf(spec: str, relative_to: Path | None) -> tuple[Path, str]:
    """(URDF or xacro path, display name) of a profile's ``urdf`` value or a ROBOT argument."""
    path = Path(spec).expanduser()
    if relative_to is not None and not path.is_absolute():
        candidate = relative_to.parent / path
        if candidate.exists():
            path = candidate
    if path.exists() or _is_file_spec(spec):
        return path, Path(path.name.removesuffix(".xacro")).stem
    name = _match_name(spec, bundled_names())
    urdf = bundled_urdf(name) if name is not None else None
    if name is None or urdf is None:
        raise _unknown_robot(spec)
    return urdf, name


def _read_description(path: Path, options: LoadOptions, resolver: PackageResolver) -> tuple[bytes, tuple[Path, ...]]:
    """Plain URDF bytes of a URDF or xacro file, and every file read for it."""
    if path.suffix.lower() != ".xacro":
        parse_urdf_tree(path)  # readable, DTD-free, well-formed XML before Pinocchio sees it
        return read_urdf_utf8(path), (path,)  # any encoding (ISO-8859-1, UTF-16) as UTF-8
    from .xacro_input import expand_xacro

    read_urdf_text(path)  # readable and DTD-free
    text, includes = expand_xacro(path, dict(options.xacro_args), resolver.package_root,
                                  [folder for _, folder in options.package_dirs])
    check_no_dtd(text, f"{path} (xacro output)")  # an include may carry what the top file did not
    parse_robot_xml(text, str(path), "xacro output:")
    return text.encode("utf-8"), (path, *includes)


def ur_profiles() -> list[str]:
    """Names of the shipped profiles built from a UR DH table (``[ur_dh]``)."""
    return [name for name in list_profiles() if "[ur_dh]" in (PROFILES_DIR / f"{name}.toml").read_text(encoding="utf-8")]


UR_DESCRIPTION_SOURCES = ("a clone of github.com/UniversalRobots/Universal_Robots_ROS2_Description, or "
                          "/opt/ros/<distro>/share/ur_description")
"""Where a user gets ur_description (said when its meshes are not found)."""


def _ur_description(name: str, table: URTable, profile_path: Path, kinematics: Path | None,
                    meshes: URMeshes | None = None) -> tuple[bytes, tuple[Path, ...]]:
    """URDF bytes of a UR DH profile (its table, or a kinematics YAML checked against it; visuals
    ``meshes`` or cylinders) and the files read for it."""
    from . import ur_dh

    if kinematics is None:
        origins = ur_dh.origins_from_table(table)
        text = ur_dh.urdf_text(name, table, origins, f"the DH table of {profile_path.name}", meshes)
        return text.encode("utf-8"), (profile_path,)
    origins = ur_dh.read_kinematics_yaml(kinematics)
    ur_dh.check_plausible(origins, table, kinematics, name)
    text = ur_dh.urdf_text(name, table, origins, f"the kinematics file {Path(kinematics).name} ({profile_path.name}'s masses)",
                           meshes)
    return text.encode("utf-8"), (profile_path, Path(kinematics))


def _ur_visuals(name: str, profile: Profile, resolver: PackageResolver) -> tuple[URMeshes | None, str]:
    """The meshes a generated UR arm is drawn with (ur_description's, when the resolver finds the
    package) and, when it is drawn with cylinders instead, the line that says so."""
    meshes = profile.ur_meshes
    if meshes is not None and resolver.package_root(meshes.package) is not None:
        return meshes, ""
    if meshes is None:
        return None, f"{name} is drawn with plain cylinders: its URDF is generated from a DH table (no [ur_meshes] in its profile)"
    return None, (f"{name} is drawn with plain cylinders: its URDF is generated from a DH table; give --package-dir "
                  f"{meshes.package}=DIR for {meshes.package}'s meshes ({UR_DESCRIPTION_SOURCES})")


def load_robot(spec: str, base_frame: str | None = None, tool_frame: str | None = None,
               options: LoadOptions = LoadOptions()) -> Robot:
    """Load ``spec`` (URDF/xacro path, profile path or name, bundled robot name) and extract its chain.

    ``base_frame`` / ``tool_frame`` override the profile's. The base frame defaults to the
    URDF's root link; the tool frame must come from the profile or the caller.
    """
    import os

    if not isinstance(spec, (str, os.PathLike)):
        raise RobotError(f"spec= must be a URDF/xacro path, profile or robot name (str or Path), not {type(spec).__name__}")
    spec = os.fspath(spec)
    for what, frame in (("base_frame", base_frame), ("tool_frame", tool_frame)):
        if frame is not None and not isinstance(frame, str):
            raise RobotError(f"{what}= must be a frame name (str) or None, not {type(frame).__name__}")
    if not isinstance(options, LoadOptions):
        raise RobotError(f"options= must be a LoadOptions, not {type(options).__name__}")
    profile = None
    path = Path(spec)
    profile_name = None if _is_file_spec(spec) else _match_name(spec, list_profiles())
    if path.suffix.lower() == ".toml":
        profile = read_profile(path)
    elif profile_name is not None:
        profile = read_profile(PROFILES_DIR / f"{profile_name}.toml")
    if options.ur_kinematics is not None and (profile is None or (profile.ur_dh is None and profile.franka is None)):
        raise RobotError(f"--kinematics {options.ur_kinematics}: robot '{spec}' is not a UR DH profile nor a Franka profile; "
                         f"give one of {', '.join(ur_profiles())}, fr3, fer, fp3 (LoadOptions.ur_kinematics in Python)")
    if profile is not None and profile.franka is not None and profile.source is not None:
        from .franka_kinematics import franka_description

        name, urdf_path = profile.source.stem, profile.source  # the URDF is generated from its table
        resolver = PackageResolver.from_environment(urdf_path, options.package_dirs, dict(options.environ), options.mesh_dirs)
        xml, files = franka_description(name, profile.franka, profile.source, options.ur_kinematics)
        note = (f"{name} is drawn with plain cylinders: its URDF is generated from franka_description's values "
                "(for its meshes, load franka_description's xacro)")
    elif (profile is not None and profile.ur_dh is not None and profile.source is not None
            and (profile.generated or options.ur_kinematics is not None)):
        name = profile.source.stem
        urdf_path = profile.source  # the URDF is generated from its table
        resolver = PackageResolver.from_environment(urdf_path, options.package_dirs, dict(options.environ), options.mesh_dirs)
        meshes, note = _ur_visuals(name, profile, resolver)
        xml, files = _ur_description(name, profile.ur_dh, profile.source, options.ur_kinematics, meshes)
    else:
        note = ""
        if profile is not None:
            urdf_path, _ = _resolve_urdf(profile.urdf, profile.source)
            name = profile.source.stem if profile.source is not None else profile.urdf
        else:
            urdf_path, name = _resolve_urdf(spec, None)
            profile = Profile(urdf=str(urdf_path))
        resolver = PackageResolver.from_environment(urdf_path, options.package_dirs, dict(options.environ), options.mesh_dirs)
        xml, files = _read_description(urdf_path, options, resolver)
        if profile.source is not None:
            files = files + (profile.source,)
    _check_joint_elements(urdf_path, xml)
    try:
        # urdfdom (tinyxml2) fails on a processing instruction after the first node; it is kept
        # in urdf_xml (and in the outputs), and left out only of the text Pinocchio parses
        model = pin.buildModelFromXML(without_processing_instructions(xml.decode("utf-8", errors="replace")))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "parse error"
        raise RobotError(f"{urdf_path}: Pinocchio cannot build the model ({first})") from None
    model.name = name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")  # C locale: undecoded file names
    base = base_frame or profile.base_frame or model.frames[1].name
    tool = tool_frame or profile.tool_frame
    if tool is None:
        raise RobotError(f"robot '{name}': no tool frame given (use --tool-frame, tool_frame= in Python)")
    robot = _make_robot(name, urdf_path, resolver, model, base, tool, profile.joint_values)
    robot.urdf_xml, robot.source_files = xml, tuple(Path(f).resolve() for f in files)
    robot.visuals_note = note
    check_tolerance_joints(profile.tolerances, robot.joint_names, f"{profile.source}: [tolerances.joints]")
    robot.tolerances = profile.tolerances
    _check_mimic(robot, xml)
    _check_chain_limits(robot)
    return robot


def _check_chain_limits(robot: Robot) -> None:
    """Refuse a chain joint whose ``<limit>`` cannot be its range: a revolute or prismatic joint
    without ``lower`` or ``upper`` (URDF reads a missing one as 0, so the joint could not move)
    or with ``lower`` > ``upper``. (Joints outside the chain are held still: not checked.)"""
    chain = set(robot.joint_names)
    for joint in robot.urdf_root().findall("joint"):
        name, kind, limit = joint.get("name"), joint.get("type"), joint.find("limit")
        if name not in chain or kind not in {"revolute", "prismatic"} or limit is None:
            continue
        missing = [a for a in ("lower", "upper") if limit.get(a) is None]
        if missing:
            raise RobotError(f"{robot.urdf_path}: {kind} joint '{name}': <limit> has no {' or '.join(missing)} "
                             f"(URDF reads it as 0, so the joint could not move); give lower and upper")
        lower, upper = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
        if lower > upper:
            raise RobotError(f"{robot.urdf_path}: {kind} joint '{name}': <limit> lower {lower:g} > upper {upper:g}; "
                             "swap them")


MAX_LINKS = 5000
"""Links a URDF may have: beyond, Pinocchio's parse takes many seconds (quadratic in the count)
and a signal cannot stop it; real robots, humanoids included, have a few hundred at most."""


def _check_joint_elements(urdf_path: Path, xml: bytes) -> None:
    """Refuse, naming the element, what makes urdfdom print to stderr and Pinocchio fail with a
    generic message (or parse for minutes: more than :data:`MAX_LINKS` links): duplicate joint
    or link names, ``<origin>`` values that are not three finite numbers (NaN, ``1e400``),
    non-finite joint limits, and moving joints whose axis is the zero vector (Pinocchio cannot
    normalise it)."""
    root = parse_robot_xml(xml, str(urdf_path), keep_pis=False)
    links = len(root.findall("link"))
    if links > MAX_LINKS:
        raise RobotError(f"{urdf_path}: {links} links; urdfcal reads URDFs of at most {MAX_LINKS} links (Pinocchio's "
                         "parse time grows with the square of the count and cannot be interrupted): give the arm's "
                         "own URDF, without the scene")
    for kind in ("link", "joint"):
        seen: set[str] = set()
        for element in root.findall(kind):
            name = element.get("name")
            if name in seen:
                raise RobotError(f"{urdf_path}: two <{kind}> elements are named '{name}'; give each {kind} its own name")
            seen.add(str(name))
    for kind in ("link", "joint"):
        for element in root.findall(kind):
            owner = f"{kind} '{element.get('name')}'"
            for origin in element.iter("origin"):
                for attribute in ("xyz", "rpy"):
                    _finite_triple(urdf_path, owner, "origin", attribute, origin.get(attribute))
    for joint in root.findall("joint"):
        name = joint.get("name")
        limit = joint.find("limit")
        for attribute in ("lower", "upper", "effort", "velocity"):
            text = None if limit is None else limit.get(attribute)
            if text is not None and not _is_finite_number(text):
                raise RobotError(f"{urdf_path}: joint '{name}': limit {attribute}='{text[:40]}' is not a finite number")
        if joint.get("type") not in {"revolute", "continuous", "prismatic"}:
            continue
        if limit is None and joint.get("type") != "continuous":
            raise RobotError(f"{urdf_path}: {joint.get('type')} joint '{name}' has no <limit> (a URDF needs one: "
                             "<limit lower=... upper=... effort=... velocity=.../>)")
        axis = joint.find("axis")
        xyz = None if axis is None else axis.get("xyz")
        if xyz is None:
            continue
        values = _finite_triple(urdf_path, f"joint '{name}'", "axis", "xyz", xyz)
        if np.linalg.norm(values) < 1e-12:
            raise RobotError(f"{urdf_path}: joint '{name}' has axis '0 0 0'; give it a direction (e.g. xyz=\"0 0 1\")")


def _is_finite_number(text: str) -> bool:
    try:
        return bool(np.isfinite(float(text)))
    except ValueError:
        return False


def _finite_triple(urdf_path: Path, owner: str, element: str, attribute: str, text: str | None) -> np.ndarray:
    """Three finite numbers of an ``xyz``/``rpy`` attribute (zeros when absent), or RobotError."""
    if text is None:
        return np.zeros(3)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise RobotError(f"{urdf_path}: {owner}: {element} {attribute}='{text[:60]}' is not three numbers") from None
    if len(values) != 3 or not np.all(np.isfinite(values)):
        raise RobotError(f"{urdf_path}: {owner}: {element} {attribute}='{text[:60]}' is not three finite numbers")
    return values


def _check_mimic(robot: Robot, xml: bytes) -> None:
    """Refuse a chain whose joints mimic others: the recorded angles would not be independent."""
    root = parse_robot_xml(xml, str(robot.urdf_path), keep_pis=False)
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None and joint.get("name") in robot.joint_names:
            raise RobotError(
                f"{robot.urdf_path}: chain joint '{joint.get('name')}' mimics '{mimic.get('joint')}'; "
                "urdfcal calibrates independent joints only (choose a tool frame above it, or remove the <mimic>)"
            )


def _make_robot(name, urdf_path, packages, model, base, tool, joint_values) -> Robot:
    fb, ft = find_frame(model, base), find_frame(model, tool)
    jb, jt = model.frames[fb].parentJoint, model.frames[ft].parentJoint
    path = []
    j = jt
    while j != jb:
        if j == 0:
            raise RobotError(f"tool frame '{tool}' is not below base frame '{base}' in robot '{name}'")
        path.append(j)
        j = model.parents[j]
    path.reverse()
    if not path:
        raise RobotError(f"no moving joint between base frame '{base}' and tool frame '{tool}'")
    types = []
    for j in path:
        short = model.joints[j].shortname()
        if short in _REVOLUTE:
            types.append("revolute")
        elif short in _CONTINUOUS:
            types.append("continuous")
        elif short in _PRISMATIC:
            types.append("prismatic")
        else:
            raise RobotError(f"chain joint '{model.names[j]}' is not a 1-DoF revolute/prismatic joint ({short})")
    q_ref = pin.neutral(model)
    for jname, value in joint_values.items():
        if not model.existJointName(jname):
            raise RobotError(f"profile sets unknown joint '{jname}'{did_you_mean(jname, list(model.names)[1:])}")
        jid = model.getJointId(jname)
        if jid in path:
            continue
        jm = model.joints[jid]
        if jm.nq == 2 and jm.nv == 1:
            q_ref[jm.idx_q : jm.idx_q + 2] = np.cos(value), np.sin(value)
        elif jm.nq == 1:
            q_ref[jm.idx_q] = value
        else:
            raise RobotError(f"profile sets joint '{jname}', which is not 1-DoF")
    return Robot(
        name=name,
        urdf_path=Path(urdf_path),
        packages=packages,
        model=model,
        base_frame=base,
        tool_frame=tool,
        joint_ids=path,
        joint_names=[model.names[j] for j in path],
        joint_types=types,
        q_reference=q_ref,
    )


def joint_axes_local(robot: Robot) -> np.ndarray:
    """Unit axis of each chain joint in its own joint frame (n, 3): rotation axis or sliding direction."""
    model = robot.model
    data = model.createData()
    q = robot.configurations(np.zeros(robot.n_joints))[0]
    axes = []
    for jid, kind in zip(robot.joint_ids, robot.joint_types):
        # LOCAL frame, rows [v; w]; a model with one degree of freedom gives a vector
        jac = np.asarray(pin.computeJointJacobian(model, data, q, jid)).reshape(6, -1)
        col = jac[:, model.joints[jid].idx_v]
        axes.append(col[:3] if kind == "prismatic" else col[3:])
    return np.array(axes)


def with_joint_placements(robot: Robot, joint_placements: np.ndarray) -> pin.Model:
    """A copy of the robot's model with new chain joint placements ((n, 4, 4), Pinocchio's sense)."""
    model = robot.model.copy()
    for jid, placement in zip(robot.joint_ids, joint_placements):
        model.jointPlacements[jid] = pin.SE3(placement[:3, :3], placement[:3, 3])
    return model


def reduced_chain_model(robot: Robot) -> pin.Model:
    """The chain alone: a Pinocchio model with every joint outside the chain locked at
    ``q_reference``.

    A valid URDF may give a link and a joint the same name; ``buildReducedModel`` looks frames up
    by name alone and fails on such a pair. So in a copy, every frame that is not a link and
    shares its name is renamed ``NAME~joint`` / ``NAME~fixed`` / ... (and a locked joint with its
    joint frame). The chain joints keep their names, and links are never renamed.
    """
    full = robot.model
    lock = [j for j in range(1, full.njoints) if j not in robot.joint_ids]
    if not lock:
        return full.copy()
    model = full.copy()
    names = [f.name for f in model.frames]
    taken = set(names)
    for i, frame in enumerate(model.frames):
        if frame.type == pin.FrameType.BODY or names.count(frame.name) < 2:
            continue
        if frame.type == pin.FrameType.JOINT and frame.parentJoint not in lock:
            continue  # a chain joint: keeps its name (looked up by it)
        new = f"{frame.name}~{str(frame.type).rsplit('.', 1)[-1].lower()}"
        while new in taken:
            new += "~"
        taken.add(new)
        if frame.type == pin.FrameType.JOINT and model.names[frame.parentJoint] == frame.name:
            model.names[frame.parentJoint] = new
        frame.name = new
        model.frames[i] = frame
    return pin.buildReducedModel(model, lock, robot.q_reference)
