"""Exports: UR's kinematics YAML against UR's published files and an independent rebuild of the
ur_description macro, Craig DH against Franka's published table, joint origins pasted back."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from urdfcal.cli.main import main
from urdfcal.model.robot import load_robot

PI, HALF = np.pi, np.pi / 2
SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def ur_defaults(d1, a2, a3, d4, d5, d6):
    """The layout of ur_description's config/<type>/default_kinematics.yaml (ROS 2,
    Universal_Robots_ROS2_Description): every entry 0 except the values below."""
    return {
        "shoulder": {"z": d1},
        "upper_arm": {"roll": HALF},
        "forearm": {"x": a2},
        "wrist_1": {"x": a3, "z": d4},
        "wrist_2": {"y": -d5, "roll": HALF},
        "wrist_3": {"y": d6, "roll": HALF, "pitch": PI, "yaw": PI},
    }


# Values of UR's shipped files (ur_description config/ur3, ur5, ur10, ur5e /default_kinematics.yaml;
# the same numbers as UR's published DH tables: d1, a2, a3, d4, d5, d6).
PUBLISHED = {
    "ur3": ur_defaults(0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "ur5": ur_defaults(0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "ur10": ur_defaults(0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
    "ur5e": ur_defaults(0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
}


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def read_kinematics(path: Path) -> dict:
    doc = yaml.safe_load(path.read_text())
    assert set(doc) == {"kinematics"}
    kin = doc["kinematics"]
    assert set(kin) == set(SEGMENTS) | {"hash"}
    assert isinstance(kin["hash"], str) and kin["hash"].startswith("calib_")
    return kin


def assert_published(kin: dict, published: dict, tol=1e-6):
    for seg in SEGMENTS:
        for key in KEYS:
            assert kin[seg][key] == pytest.approx(published[seg].get(key, 0.0), abs=tol), (seg, key)


# --- an independent rebuild of ur_description's ur_macro.xacro chain -------------------------

def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def tf(R=np.eye(3), t=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def urdf_origin(xyz, rpy):
    """A URDF <origin>: translation, then R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return tf(rz(rpy[2]) @ ry(rpy[1]) @ rx(rpy[0]), xyz)


def macro_tool0(kin: dict, q: np.ndarray) -> np.ndarray:
    """base_link -> tool0 as ur_macro.xacro builds it: base_link_inertia (rpy 0 0 pi), the six
    joint origins from the YAML, each joint turning about its z, wrist_3_link -> flange
    (rpy 0 -pi/2 -pi/2) -> tool0 (rpy pi/2 0 pi/2)."""
    T = urdf_origin((0, 0, 0), (0, 0, PI))
    for k, seg in enumerate(SEGMENTS):
        e = kin[seg]
        T = T @ urdf_origin((e["x"], e["y"], e["z"]), (e["roll"], e["pitch"], e["yaw"])) @ tf(rz(q[k]))
    return T @ urdf_origin((0, 0, 0), (0, -HALF, -HALF)) @ urdf_origin((0, 0, 0), (HALF, 0, HALF))


def pinocchio_tool0(urdf: Path, q: np.ndarray, base="base_link", tool="tool0") -> np.ndarray:
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    config = pin.neutral(model)
    for name, v in zip(names, q):
        config[model.joints[model.getJointId(name)].idx_q] = v
    pin.framesForwardKinematics(model, data, config)
    oMb = data.oMf[model.getFrameId(base)].homogeneous
    return np.linalg.inv(oMb) @ data.oMf[model.getFrameId(tool)].homogeneous


def ros2_ur_urdf(values: dict, flange_xyz="0 0 0") -> str:
    """The joint/link skeleton ur_macro.xacro expands to (ROS 2 ur_description, e-Series too)."""
    def v(seg, key):
        return values[seg].get(key, 0.0)

    names = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
    links = ["base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link"]
    out = ['<robot name="ur5e">'] + [f'<link name="{n}"/>' for n in ["base_link", *links, "base", "flange", "tool0"]]
    out.append('<joint name="base_link-base_link_inertia" type="fixed"><parent link="base_link"/>'
               f'<child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 {PI!r}"/></joint>')
    for k, seg in enumerate(SEGMENTS):
        out.append(f'<joint name="{names[k]}_joint" type="revolute"><parent link="{links[k]}"/><child link="{links[k + 1]}"/>'
                   f'<origin xyz="{v(seg, "x")} {v(seg, "y")} {v(seg, "z")}" rpy="{v(seg, "roll")} {v(seg, "pitch")} {v(seg, "yaw")}"/>'
                   '<axis xyz="0 0 1"/><limit lower="-6.28" upper="6.28" effort="1" velocity="1"/></joint>')
    out.append('<joint name="base_link-base_fixed_joint" type="fixed"><parent link="base_link"/><child link="base"/>'
               f'<origin xyz="0 0 0" rpy="0 0 {PI!r}"/></joint>')
    out.append('<joint name="wrist_3-flange" type="fixed"><parent link="wrist_3_link"/><child link="flange"/>'
               f'<origin xyz="{flange_xyz}" rpy="0 {-HALF!r} {-HALF!r}"/></joint>')
    out.append('<joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/>'
               f'<origin xyz="0 0 0" rpy="{HALF!r} 0 {HALF!r}"/></joint>')
    return "\n".join(out + ["</robot>"])


# --- fixtures -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A simulated UR5 session (with 5x the default errors for a second, truer chain), calibrated."""
    folder = tmp_path_factory.mktemp("ur5session")
    assert main(["simulate", "ur5", "--out", str(folder / "sim")]) == 0
    truth = json.loads((folder / "sim" / "truth.json").read_text())
    d = truth["distances"][0]
    assert main(["calibrate", "ur5", "--data", str(folder / "sim" / "data.csv"), "--distance", d["a"], d["b"],
                 repr(d["metres"]), "--out", str(folder / "cal.urdf")]) == 0
    assert main(["simulate", "ur5", "--errors", "5", "--seed", "3", "--out", str(folder / "sim5")]) == 0
    return folder


# --- UR kinematics --------------------------------------------------------------------------------

@pytest.mark.parametrize("robot,frames", [("ur5", []), ("ur10", []), ("ur3", ["--base-frame", "base", "--tool-frame", "tool0"]),
                                          ("ur5", ["--base-frame", "base_link"])])
def test_nominal_ur_reproduces_the_published_files(robot, frames, tmp_path, capsys):
    out = tmp_path / "k.yaml"
    rc, stdout, err = run(["export", robot, *frames, "--format", "ur-kinematics", "--out", out], capsys)
    assert rc == 0, err
    text = out.read_text()
    assert text.startswith("# urdfcal ") and "kinematics_params_file" in text
    assert_published(read_kinematics(out), PUBLISHED[robot])
    # the mapping of example-robot-data's base_link / tool0 onto ur_description's, independently:
    # the macro built from UR's published values is example-robot-data's arm
    urdf = load_robot(robot, "base", "tool0").urdf_path
    for q in np.random.default_rng(1).uniform(-PI, PI, size=(20, 6)):
        assert np.allclose(macro_tool0(_published_as_kin(robot), q), pinocchio_tool0(urdf, q), atol=1e-6)


def test_ros2_layout_e_series_from_base_link_and_flange(tmp_path, capsys):
    urdf = tmp_path / "ur5e.urdf"
    urdf.write_text(ros2_ur_urdf(PUBLISHED["ur5e"]))
    for tool in ("tool0", "flange"):
        out = tmp_path / f"k_{tool}.yaml"
        rc, _, err = run(["export", urdf, "--base-frame", "base_link", "--tool-frame", tool, "--format", "ur-kinematics",
                          "--out", out], capsys)
        assert rc == 0, err
        assert_published(read_kinematics(out), PUBLISHED["ur5e"])
    # a flange off wrist_3's axis cannot be written in this layout: refused, nothing written
    urdf.write_text(ros2_ur_urdf(PUBLISHED["ur5e"], flange_xyz="0.01 0 0"))
    rc, _, err = run(["export", urdf, "--base-frame", "base_link", "--tool-frame", "tool0", "--format", "ur-kinematics",
                      "--out", tmp_path / "off.yaml"], capsys)
    assert rc == 2 and err.startswith("urdfcal: error:") and err.count("\n") == 1 and "off" in err
    assert not (tmp_path / "off.yaml").exists()


@pytest.mark.parametrize("source,near", [("cal.urdf", (0.005, 0.01)), ("sim5/true.urdf", (0.02, 0.07))])
def test_calibrated_ur_file_rebuilds_the_chain(source, near, session, tmp_path, capsys):
    """cal.urdf: a calibration (~1 mm changes); true.urdf of a --errors 5 session: joints moved by up
    to 17 mm and 0.05 rad (base included), where a common-normal construction on the near-parallel
    axes 2-4 would put frames metres away."""
    urdf = session / source
    out = tmp_path / "cal.yaml"
    rc, _, err = run(["export", "ur5", "--calibrated", urdf, "--format", "ur-kinematics", "--out", out], capsys)
    assert rc == 0, err
    kin = read_kinematics(out)
    rng = np.random.default_rng(7)
    worst_pos = worst_rot = nominal_pos = 0.0
    for q in rng.uniform(-PI, PI, size=(100, 6)):
        A, B = macro_tool0(kin, q), pinocchio_tool0(urdf, q)
        worst_pos = max(worst_pos, np.linalg.norm(A[:3, 3] - B[:3, 3]))
        worst_rot = max(worst_rot, np.linalg.norm(A[:3, :3] - B[:3, :3]))
        nominal_pos = max(nominal_pos, np.linalg.norm(macro_tool0(_published_as_kin("ur5"), q)[:3, 3] - B[:3, 3]))
    assert worst_pos < 1e-6 and worst_rot < 1e-6
    assert nominal_pos > 1e-3  # the calibrated chain is not the nominal one: the check can fail
    # origins stay near UR's defaults (no metre-long offsets from the near-parallel axes 2-4)
    for seg in SEGMENTS:
        for key in KEYS:
            delta = kin[seg][key] - PUBLISHED["ur5"][seg].get(key, 0.0)
            if key in ("roll", "pitch", "yaw"):
                delta = (delta + PI) % (2 * PI) - PI
            assert abs(delta) < (near[0] if key in "xyz" else near[1]), (seg, key, kin[seg][key])
    assert kin["hash"] != read_kinematics(_nominal_file(tmp_path, capsys))["hash"]


def _published_as_kin(robot):
    return {seg: {k: PUBLISHED[robot][seg].get(k, 0.0) for k in KEYS} for seg in SEGMENTS}


def _nominal_file(tmp_path, capsys):
    out = tmp_path / "nominal.yaml"
    assert run(["export", "ur5", "--format", "ur-kinematics", "--out", out], capsys)[0] == 0
    return out


def test_export_refusals_and_output_rules(session, tmp_path, capsys):
    cal = session / "cal.urdf"
    before = cal.read_bytes()
    other = session / "ros2_ur5e.urdf"  # same joint names, other links: its origins do not paste into ur5
    other.write_text(ros2_ur_urdf(PUBLISHED["ur5e"]))
    cases = [
        (["export", "ur5", "--calibrated", other, "--format", "origins", "--out", tmp_path / "o.yaml"], "not the same robot"),
        (["export", "panda", "--format", "ur-kinematics", "--out", tmp_path / "p.yaml"], "ur-kinematics needs"),
        (["export", "ur5", "--format", "origins", "--out", tmp_path / "o.yaml"], "--calibrated"),
        (["export", "ur5", "--calibrated", cal, "--format", "origins", "--out", tmp_path / "o.txt"], ".yaml"),
        (["export", "ur5", "--calibrated", cal, "--format", "ur-kinematics", "--out", cal, "--force"], "input"),
        (["export", "ur5", "--calibrated", cal, "--format", "origins", "--out", tmp_path / "no" / "o.yaml"], "does not exist"),
        (["export", "ur5", "--calibrated", session / "sim" / "data.csv", "--format", "origins", "--out", tmp_path / "o.json"], ""),
    ]
    for argv, words in cases:
        rc, _, err = run(argv, capsys)
        assert rc == 2 and err.startswith("urdfcal: error:") and err.count("\n") == 1 and words in err, (argv, err)
    assert cal.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    existing = tmp_path / "k.yaml"
    existing.write_text("mine\n")
    rc, _, err = run(["export", "ur5", "--format", "ur-kinematics", "--out", existing], capsys)
    assert rc == 2 and "--force" in err and existing.read_text() == "mine\n"
    assert run(["export", "ur5", "--format", "ur-kinematics", "--out", existing, "--force"], capsys)[0] == 0
    assert_published(read_kinematics(existing), PUBLISHED["ur5"])
    assert [p.name for p in tmp_path.iterdir()] == ["k.yaml"]  # no temporary files left


# --- joint origins ------------------------------------------------------------------------------

def test_origins_pasted_into_the_nominal_urdf_give_the_calibrated_arm(session, tmp_path, capsys):
    cal = session / "cal.urdf"
    docs = {}
    for suffix in (".yaml", ".json", ".xml"):
        out = tmp_path / f"origins{suffix}"
        rc, stdout, err = run(["export", "ur5", "--calibrated", cal, "--format", "origins", "--out", out], capsys)
        assert rc == 0, err
        assert '<origin xyz="' in stdout
        if suffix == ".yaml":
            docs[suffix] = yaml.safe_load(out.read_text())
        elif suffix == ".json":
            docs[suffix] = json.loads(out.read_text())["joints"]
        else:
            root = ET.parse(out).getroot()
            docs[suffix] = {j.get("name"): {"xyz": j.find("origin").get("xyz"), "rpy": j.find("origin").get("rpy")}
                            for j in root.iter("joint")}
    chain = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    for doc in docs.values():
        assert list(doc) == chain + ["tcp_joint"]
        assert {k: (v["xyz"], v["rpy"]) for k, v in doc.items()} == {k: (v["xyz"], v["rpy"]) for k, v in docs[".yaml"].items()}
    nominal_path = load_robot("ur5").urdf_path
    tree = ET.parse(nominal_path)
    nominal_origins = {}
    for joint in tree.getroot().findall("joint"):
        name = joint.get("name")
        if name in chain:
            o = joint.find("origin")
            nominal_origins[name] = (o.get("xyz"), o.get("rpy"))
            o.set("xyz", docs[".yaml"][name]["xyz"])
            o.set("rpy", docs[".yaml"][name]["rpy"])
    for name in chain:  # the nominal values are reported as the nominal URDF has them
        xyz = np.array(docs[".yaml"][name]["nominal_xyz"].split(), float)
        assert np.allclose(xyz, np.array(nominal_origins[name][0].split(), float), atol=1e-12)
    pasted = tmp_path / "pasted.urdf"
    tree.write(pasted)
    rng = np.random.default_rng(3)
    moved = 0.0
    for q in rng.uniform(-PI, PI, size=(30, 6)):
        A, B = pinocchio_tool0(pasted, q, "base", "tool0"), pinocchio_tool0(cal, q, "base", "tool0")
        assert np.allclose(A, B, atol=1e-9)
        moved = max(moved, np.linalg.norm(pinocchio_tool0(nominal_path, q, "base", "tool0")[:3, 3] - B[:3, 3]))
    assert moved > 1e-3
    tcp = docs[".yaml"]["tcp_joint"]
    assert tcp["parent"] == "tool0" and "nominal_xyz" not in tcp


# --- Craig DH -----------------------------------------------------------------------------------

def test_panda_craig_table_is_frankas(capsys):
    rc, out, err = run(["dh", "panda", "--convention", "craig", "--json"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    rows = doc["joints"]
    # Franka Emika, "Robot and interface specifications": Denavit-Hartenberg parameters (Craig)
    assert [r["a"] for r in rows] == pytest.approx([0, 0, 0, 0.0825, -0.0825, 0, 0.088], abs=1e-9)
    assert [r["d"] for r in rows] == pytest.approx([0.333, 0, 0.316, 0, 0.384, 0, 0], abs=1e-9)
    assert [r["alpha"] for r in rows] == pytest.approx([0, -HALF, HALF, HALF, -HALF, HALF, HALF], abs=1e-9)
    assert [r["theta"] for r in rows] == pytest.approx([0] * 7, abs=1e-9)
    assert all(set(r) == {"name", "type", "theta", "d", "a", "alpha", "beta"} and r["beta"] is None for r in rows)
    assert np.allclose(doc["tool"], tf(t=(0, 0, 0.107)), atol=1e-9)  # the flange
    assert np.allclose(doc["base"], np.eye(4), atol=1e-12)
    rc, text, _ = run(["dh", "panda", "--convention", "craig"], capsys)
    assert rc == 0 and "a(k-1)" in text and "xyz 0.000000000000 0.000000000000 0.107000000000" in text
    line = next(l for l in text.splitlines() if l.startswith("panda_joint5"))
    assert [float(v) for v in line.split()[2:6]] == pytest.approx([0.0, 0.384, -0.0825, -HALF], abs=1e-12)


def craig_forward(doc: dict, q: np.ndarray) -> np.ndarray:
    """Craig's link transform Rx(alpha_{k-1}) Tx(a_{k-1}) [Ry(beta_{k-1})] Rz(theta_k + q_k) Tz(d_k)."""
    T = np.array(doc["base"])
    for r, qk in zip(doc["joints"], q):
        T = T @ tf(rx(r["alpha"])) @ tf(t=(r["a"], 0, 0)) @ tf(ry(r["beta"] or 0.0)) @ tf(rz(r["theta"] + qk)) @ tf(t=(0, 0, r["d"]))
    return T @ np.array(doc["tool"])


@pytest.mark.parametrize("convention", ["craig", "standard"])
def test_dh_of_a_calibrated_urdf(convention, session, capsys):
    cal = session / "cal.urdf"
    rc, out, err = run(["dh", cal, "--base-frame", "base", "--tool-frame", "tool0", "--json", "--convention", convention],
                       capsys)
    assert rc == 0, err
    doc = json.loads(out)
    for q in np.random.default_rng(5).uniform(-PI, PI, size=(20, 6)):
        if convention == "craig":
            A = craig_forward(doc, q)
        else:  # standard: Rz(theta + q) Tz(d) Tx(a) Rx(alpha) Ry(beta)
            A = np.array(doc["base"])
            for r, qk in zip(doc["joints"], q):
                A = A @ tf(rz(r["theta"] + qk)) @ tf(t=(0, 0, r["d"])) @ tf(t=(r["a"], 0, 0)) @ tf(rx(r["alpha"])) @ tf(ry(r["beta"] or 0.0))
            A = A @ np.array(doc["tool"])
        assert np.allclose(A, pinocchio_tool0(cal, q, "base", "tool0"), atol=1e-9)
    if convention == "craig":  # near-parallel axes 2-4 keep small numbers (Hayati rows carry beta)
        assert all(abs(r["d"]) < 0.2 and abs(r["a"]) < 0.5 for r in doc["joints"])
        assert [r["beta"] is not None for r in doc["joints"]] == [False, False, True, True, False, False]


def test_craig_table_of_skewed_prismatic_continuous_chain(synthetic_urdf, capsys):
    """Axes along x, y, -z, skewed, a prismatic (q into d) and a continuous joint: the Craig table
    rebuilds Pinocchio's base -> flange transform."""
    rc, out, err = run(["dh", synthetic_urdf, "--base-frame", "base", "--tool-frame", "flange", "--json",
                        "--convention", "craig"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    robot = load_robot(str(synthetic_urdf), "base", "flange")
    model, data = robot.model, robot.model.createData()
    angles = robot.random_angles(np.random.default_rng(2), 10)
    for q, config in zip(angles, robot.configurations(angles)):
        T = np.array(doc["base"])
        for r, qk in zip(doc["joints"], q):
            slide = qk if r["type"] == "prismatic" else 0.0
            T = (T @ tf(rx(r["alpha"])) @ tf(t=(r["a"], 0, 0)) @ tf(ry(r["beta"] or 0.0))
                 @ tf(rz(r["theta"] + qk - slide)) @ tf(t=(0, 0, r["d"] + slide)))
        T = T @ np.array(doc["tool"])
        pin.framesForwardKinematics(model, data, config)
        ref = np.linalg.inv(data.oMf[robot.base_frame_id].homogeneous) @ data.oMf[robot.tool_frame_id].homogeneous
        assert np.allclose(T, ref, atol=1e-9)


def test_calibrated_e_series_in_the_ros2_layout(tmp_path, capsys):
    """A UR5e as ur_description (ROS 2) expands it, simulated and calibrated from base_link: the
    exported file through the macro is the calibrated URDF (base_link -> tool0)."""
    urdf = tmp_path / "ur5e.urdf"
    urdf.write_text(ros2_ur_urdf(PUBLISHED["ur5e"]))
    frames = ["--base-frame", "base_link", "--tool-frame", "tool0"]
    assert run(["simulate", urdf, *frames, "--seed", "4", "--out", tmp_path / "sim"], capsys)[0] == 0
    d = json.loads((tmp_path / "sim" / "truth.json").read_text())["distances"][0]
    rc, _, err = run(["calibrate", urdf, *frames, "--data", tmp_path / "sim" / "data.csv", "--distance", d["a"], d["b"],
                      repr(d["metres"]), "--out", tmp_path / "cal.urdf"], capsys)
    assert rc == 0, err
    out = tmp_path / "k.yaml"
    rc, _, err = run(["export", urdf, *frames, "--calibrated", tmp_path / "cal.urdf", "--format", "ur-kinematics",
                      "--out", out], capsys)
    assert rc == 0, err
    kin = read_kinematics(out)
    moved = 0.0
    for q in np.random.default_rng(8).uniform(-PI, PI, size=(50, 6)):
        B = pinocchio_tool0(tmp_path / "cal.urdf", q)
        assert np.allclose(macro_tool0(kin, q), B, atol=1e-6)
        moved = max(moved, np.linalg.norm(macro_tool0(_published_as_kin("ur5e"), q)[:3, 3] - B[:3, 3]))
    assert moved > 1e-3


MACRO_XACRO = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="ur">
  <!-- the chain of ur_description's ur_macro.xacro, reading the file as its ur_common.xacro does -->
  <xacro:arg name="kinematics_params" default=""/>
  <xacro:property name="kin" value="${xacro.load_yaml('$(arg kinematics_params)')['kinematics']}"/>
  <xacro:macro name="ur_joint" params="name seg parent child">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/><child link="${child}"/>
      <origin xyz="${kin[seg]['x']} ${kin[seg]['y']} ${kin[seg]['z']}" rpy="${kin[seg]['roll']} ${kin[seg]['pitch']} ${kin[seg]['yaw']}"/>
      <axis xyz="0 0 1"/><limit lower="-6.28" upper="6.28" effort="1" velocity="1"/>
    </joint>
  </xacro:macro>
  <link name="base_link"/><link name="base_link_inertia"/><link name="shoulder_link"/><link name="upper_arm_link"/>
  <link name="forearm_link"/><link name="wrist_1_link"/><link name="wrist_2_link"/><link name="wrist_3_link"/>
  <link name="flange"/><link name="tool0"/>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/><child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 ${pi}"/>
  </joint>
  <xacro:ur_joint name="shoulder_pan_joint" seg="shoulder" parent="base_link_inertia" child="shoulder_link"/>
  <xacro:ur_joint name="shoulder_lift_joint" seg="upper_arm" parent="shoulder_link" child="upper_arm_link"/>
  <xacro:ur_joint name="elbow_joint" seg="forearm" parent="upper_arm_link" child="forearm_link"/>
  <xacro:ur_joint name="wrist_1_joint" seg="wrist_1" parent="forearm_link" child="wrist_1_link"/>
  <xacro:ur_joint name="wrist_2_joint" seg="wrist_2" parent="wrist_1_link" child="wrist_2_link"/>
  <xacro:ur_joint name="wrist_3_joint" seg="wrist_3" parent="wrist_2_link" child="wrist_3_link"/>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/><child link="flange"/><origin xyz="0 0 0" rpy="0 ${-pi/2.0} ${-pi/2.0}"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/><child link="tool0"/><origin xyz="0 0 0" rpy="${pi/2.0} 0 ${pi/2.0}"/>
  </joint>
</robot>
"""


def test_xacro_reads_the_file_as_ur_description_does(session, tmp_path, capsys):
    """The written YAML through the real xacro processor (load_yaml, as ur_common.xacro reads it)
    gives a URDF whose arm is the calibrated one."""
    import xacro

    out = tmp_path / "cal.yaml"
    assert run(["export", "ur5", "--calibrated", session / "cal.urdf", "--format", "ur-kinematics", "--out", out],
               capsys)[0] == 0
    macro = tmp_path / "ur_macro.xacro"
    macro.write_text(MACRO_XACRO)
    expanded = tmp_path / "expanded.urdf"
    expanded.write_text(xacro.process_file(str(macro), mappings={"kinematics_params": str(out)}).toxml())
    for q in np.random.default_rng(9).uniform(-PI, PI, size=(30, 6)):
        assert np.allclose(pinocchio_tool0(expanded, q), pinocchio_tool0(session / "cal.urdf", q), atol=1e-6)
