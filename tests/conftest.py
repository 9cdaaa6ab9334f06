"""Shared fixtures: bundled arm list, a synthetic URDF with unusual joint axes."""

from __future__ import annotations

import os

# one BLAS thread, as the CLI runs (urdfcal.cli.main.BLAS_THREADS): the suite's products are small,
# and on a shared 2-core machine OpenBLAS's threads made a 48-sample calibration twice as slow
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# the suite's decimated meshes (urdfcal.outputs.viz.mesh_cache_dir) go to a folder of its own, not the user's
if "URDFCAL_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["URDFCAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="urdfcal-test-cache-")
    atexit.register(shutil.rmtree, os.environ["URDFCAL_CACHE_DIR"], ignore_errors=True)

# A suite started in the background by a non-interactive shell (`cmd &`) inherits SIGINT ignored,
# and so would every urdfcal process the tests start: the Ctrl-C tests (view --serve, record, the
# plots' clean-up) would wait for an exit that never comes. A handler of our own here makes exec
# give the children the default disposition back, as in a terminal.
import signal  # noqa: E402

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import numpy as np  # noqa: E402
import pinocchio as pin
import pytest

from urdfcal.model.robot import Robot, load_robot

BUNDLED = ["ur5", "ur10", "panda", "kinova", "xarm7", "z1", "bravo7_no_ee", "talos_arm"]

SYNTHETIC_URDF = """<?xml version="1.0"?>
<robot name="odd_axes">
  <!-- a chain with x, y, -z, skewed and prismatic axes, and a continuous joint -->
  <link name="base"/>
  <link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="l5"/><link name="l6"/>
  <link name="flange"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.01 0.02 0.3" rpy="0.1 -0.05 0.2"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.0 0.25 0.05" rpy="0 0.3 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0.0 0.0" rpy="0 0 0.4"/><axis xyz="0 0 -1"/>
    <limit lower="-0.2" upper="0.2" effort="1" velocity="1"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.0 0.1 0.2" rpy="1.2 0 0"/><axis xyz="0 0.6 0.8"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0.15 0.0 0.0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="l5"/><child link="l6"/>
    <origin xyz="0.0 0.0 0.12" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="flange_fixed" type="fixed">
    <parent link="l6"/><child link="flange"/>
    <origin xyz="0.0 0.08 0.0" rpy="-1.5707963267948966 0 0"/>
  </joint>
</robot>
"""


@pytest.fixture
def synthetic_urdf(tmp_path):
    path = tmp_path / "odd_axes.urdf"
    path.write_text(SYNTHETIC_URDF)
    return path


def tool_poses_pinocchio(robot: Robot, angles: np.ndarray, model: pin.Model | None = None, frame: str | None = None):
    """T_base_tool (N, 4, 4) computed by Pinocchio on the full model (the reference kinematics)."""
    return robot.frame_poses(angles, model, frame)


@pytest.fixture(scope="session")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="session")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="session")
def sim_csv(tmp_path_factory):
    """A small simulated UR5 pivot session (3 points x 10 orientations) as a CSV file."""
    from urdfcal.design import simulate
    from urdfcal.session.data import write_csv

    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(7), points=3, orientations=10)
    path = tmp_path_factory.mktemp("sim") / "data.csv"
    write_csv(path, s.dataset, robot.joint_names)
    return path
