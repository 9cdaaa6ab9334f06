"""Loading a robot and extracting the serial chain between a base frame and a tool frame.

A ``ROBOT`` argument is one of
- a path to a URDF file,
- a path to a profile (TOML) or the name of a profile in the project's ``robots/`` folder,
- the name of an example-robot-data robot (``ur5``, ``panda``, ...).

The chain is the ordered list of 1-DoF joints on the kinematic-tree path from the body that
carries the base frame down to the body that carries the tool frame. Joints outside it are held
at a reference configuration (neutral, or the profile's values).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import RobotError
from .xmlsafe import parse_urdf_tree, read_urdf

PROFILES_DIR = Path(__file__).resolve().parent.parent / "robots"

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}


@dataclass(frozen=True)
class Profile:
    """What a profile file says: where the URDF is and which frames delimit the chain."""

    urdf: str
    base_frame: str | None = None
    tool_frame: str | None = None
    joint_values: dict[str, float] = field(default_factory=dict)
    source: Path | None = None


@dataclass
class Robot:
    """A Pinocchio model plus the description of its calibrated chain.

    Attributes:
        name: Display name (profile, bundled name or file stem).
        urdf_path: The URDF file the model was built from.
        package_dirs: Folders that resolve ``package://`` mesh URIs (for visualisation).
        model: Full Pinocchio model of the URDF (fixed base).
        base_frame, tool_frame: Frame names delimiting the chain.
        joint_ids: Pinocchio joint indices of the chain, base to tool.
        joint_names: URDF names of the chain joints.
        joint_types: ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per chain joint.
        q_reference: Full Pinocchio configuration used for joints outside the chain.
        source_files: Files the robot was read from (URDF, profile): inputs no output may replace.
    """

    name: str
    urdf_path: Path
    package_dirs: list[str]
    model: pin.Model
    base_frame: str
    tool_frame: str
    joint_ids: list[int]
    joint_names: list[str]
    joint_types: list[str]
    q_reference: np.ndarray
    source_files: tuple[Path, ...] = ()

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
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise RobotError(f"unknown frame '{name}' in robot '{model.name}'")
    bodies = [i for i in matches if model.frames[i].type == pin.FrameType.BODY]
    return (bodies or matches)[0]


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


def bundled_urdf(name: str) -> tuple[Path, list[str]] | None:
    """URDF path and package folders of an example-robot-data robot, or None if unknown."""
    from example_robot_data.robots_loader import ROBOTS, getModelPath

    loader = ROBOTS.get(name)
    if loader is None or not loader.urdf_filename:
        return None
    sub = f"{loader.path}/{loader.urdf_subpath}/{loader.urdf_filename}"
    root = Path(getModelPath(sub)).resolve()
    return root / sub, [str(root.parent.parent), str(root.parent)]


def read_profile(path: Path) -> Profile:
    """Read a robot profile (TOML: ``urdf``, ``base_frame``, ``tool_frame``, ``[joints]``)."""
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise RobotError(f"{path}: profile is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise RobotError(f"{path}: cannot read profile ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{path}: malformed profile ({exc})") from None
    if "urdf" not in raw:
        raise RobotError(f"{path}: profile has no 'urdf' key")
    joints = raw.get("joints", {})
    if not all(isinstance(v, (int, float)) for v in joints.values()):
        raise RobotError(f"{path}: [joints] values must be numbers")
    return Profile(
        urdf=str(raw["urdf"]),
        base_frame=raw.get("base_frame"),
        tool_frame=raw.get("tool_frame"),
        joint_values={k: float(v) for k, v in joints.items()},
        source=Path(path),
    )


def list_profiles() -> list[str]:
    """Names of the profiles shipped in ``robots/``."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def _resolve_urdf(spec: str, relative_to: Path | None) -> tuple[Path, list[str], str]:
    path = Path(spec)
    if relative_to is not None and not path.is_absolute():
        candidate = relative_to.parent / path
        if candidate.exists():
            path = candidate
    if path.suffix.lower() in {".urdf", ".xml"} or path.exists():
        return path, [str(path.parent)], path.stem
    bundled = bundled_urdf(spec)
    if bundled is None:
        raise RobotError(
            f"'{spec}' is neither a URDF file, a profile in robots/ ({', '.join(list_profiles())}), "
            "nor an example-robot-data robot"
        )
    return bundled[0], bundled[1], spec


def load_robot(spec: str, base_frame: str | None = None, tool_frame: str | None = None) -> Robot:
    """Load ``spec`` (URDF path, profile path or name, bundled robot name) and extract its chain.

    ``base_frame`` / ``tool_frame`` override the profile's. The base frame defaults to the
    URDF's root link; the tool frame must come from the profile or the caller.
    """
    profile = None
    path = Path(spec)
    if path.suffix.lower() == ".toml":
        profile = read_profile(path)
    elif not path.exists() and (PROFILES_DIR / f"{spec}.toml").exists():
        profile = read_profile(PROFILES_DIR / f"{spec}.toml")
    if profile is not None:
        urdf_path, package_dirs, _ = _resolve_urdf(profile.urdf, profile.source)
        name = profile.source.stem
    else:
        urdf_path, package_dirs, name = _resolve_urdf(spec, None)
        profile = Profile(urdf=str(urdf_path))

    parse_urdf_tree(urdf_path)  # readable, DTD-free, well-formed XML before Pinocchio sees it
    text = read_urdf(urdf_path).text  # decoded by its BOM / XML declaration (ISO-8859-1 too)
    try:
        model = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "parse error"
        raise RobotError(f"{urdf_path}: Pinocchio cannot build the model ({first})") from None
    model.name = name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")  # C locale: undecoded file names
    base = base_frame or profile.base_frame or model.frames[1].name
    tool = tool_frame or profile.tool_frame
    if tool is None:
        raise RobotError(f"robot '{name}': no tool frame given (use --tool-frame)")
    robot = _make_robot(name, urdf_path, package_dirs, model, base, tool, profile.joint_values)
    robot.source_files = tuple(p for p in (Path(urdf_path), profile.source) if p is not None)
    return robot


def _make_robot(name, urdf_path, package_dirs, model, base, tool, joint_values) -> Robot:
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
            raise RobotError(f"profile sets unknown joint '{jname}'")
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
        package_dirs=package_dirs,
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
        jac = pin.computeJointJacobian(model, data, q, jid)  # LOCAL frame, rows [v; w]
        col = jac[:, model.joints[jid].idx_v]
        axes.append(col[:3] if kind == "prismatic" else col[3:])
    return np.array(axes)


def with_joint_placements(robot: Robot, joint_placements: np.ndarray) -> pin.Model:
    """A copy of the robot's model with new chain joint placements ((n, 4, 4), Pinocchio's sense)."""
    model = robot.model.copy()
    for jid, placement in zip(robot.joint_ids, joint_placements):
        model.jointPlacements[jid] = pin.SE3(placement[:3, :3], placement[:3, 3])
    return model
