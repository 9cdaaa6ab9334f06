"""record --move-to-hover's motion (issue 32 item 5) against franky-sim: the arm goes to the hover
pose only after a yes, slowly, and gets there; a target outside the limits or a refusal moves
nothing; an error in the motion stops the arm and is one line."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from urdfcal.errors import DataError
from urdfcal.model.robot import load_robot


def _free(port: int, host: str) -> bool:
    with socket.socket() as s:
        return s.connect_ex((host, port)) != 0


@pytest.fixture
def sim(tmp_path):
    pytest.importorskip("franky", reason="franky-control not installed (pip install 'urdfcal[franka-sim]')")
    exe = shutil.which("franky-sim") or str(Path(sys.executable).with_name("franky-sim"))
    if not Path(exe).exists():
        pytest.skip("franky-sim not installed")
    # libfranka's port is fixed (1337): another loopback address when 127.0.0.1's is taken
    host = next((f"127.0.0.{k}" for k in range(1, 40) if _free(1337, f"127.0.0.{k}")), None)
    if host is None:
        pytest.skip("port 1337 (libfranka's) is taken on every loopback address tried")
    log_path = tmp_path / "franky-sim.log"
    with open(log_path, "w") as log:
        p = subprocess.Popen([exe, "-s", "mujoco", "--hostname", host], stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + 60
    while (_free(1337, host) or "Press Ctrl+C" not in log_path.read_text()) and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
    if _free(1337, host):
        p.kill()
        p.wait()
        pytest.skip(f"franky-sim did not start: {log_path.read_text()[-300:]}")
    time.sleep(1.0)
    p.host = host
    yield p
    p.terminate()
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def test_hover_move_on_franky_sim(sim):
    import franky

    from urdfcal.session.franka_motion import HoverMover

    panda = load_robot("panda")
    lo, hi = panda.joint_limits()
    robot = franky.Robot(sim.host, realtime_config=franky.RealtimeConfig.Ignore)
    start = np.asarray(robot.current_joint_positions, dtype=float)
    target = np.clip(start + np.array([0.15, -0.1, 0.1, 0.15, 0.0, 0.1, -0.1]), lo + 0.1, hi - 0.1)
    asked = []
    mover = HoverMover(robot, lo, hi, confirm=lambda q: asked.append(q) or False, name="franka:127.0.0.1")
    assert mover.move_to(target, "p0") is False  # the operator said no: nothing moved
    assert "p0" in asked[0] and "10% speed" in asked[0]
    time.sleep(0.5)
    assert np.abs(np.asarray(robot.current_joint_positions) - start).max() < 0.02
    with pytest.raises(DataError, match="outside its limits"):
        mover.move_to(np.where(np.arange(7) == 3, hi[3] + 0.2, target), "p1")
    mover.confirm = lambda q: True
    t0 = time.monotonic()
    assert mover.move_to(target, "p0") is True
    took = time.monotonic() - t0
    time.sleep(1.0)
    reached = np.asarray(robot.current_joint_positions, dtype=float)
    assert np.abs(reached - target).max() < 0.05, reached - target  # (impedance control in the sim sags a little)
    assert took > 0.5  # slow: a 0.15 rad move at 10% of the limits takes seconds, not milliseconds
    # an error in the motion (the simulator gone) stops and is one line
    sim.terminate()
    sim.wait(10)
    with pytest.raises(DataError) as info:
        mover.move_to(start, "p2")
    assert "\n" not in str(info.value) and "p2" in str(info.value)


def test_record_moves_to_each_points_hover_once_before_its_first_row(tmp_path, capsys):
    """record --move-to-hover's wiring, with the sim operator and a stand-in for the arm's mover:
    one move per point, announced before that point's first capture, in the plan's order; the
    flag without franka:HOST and a plan is one line, exit 2, nothing created."""
    import argparse

    from urdfcal.cli import record_commands
    from urdfcal.cli.main import main

    plan = tmp_path / "plan.csv"
    assert main(["plan", "ur5", "--points", "2", "--orientations", "4", "--tcp", "0", "0", "0.1", "--no-collision",
                 "--out", str(plan)]) == 0
    capsys.readouterr()
    calls = []

    def mover(label, say):
        calls.append(label)
        say(f"  [hover] {label}")

    parser = argparse.ArgumentParser()
    record_commands.register(parser.add_subparsers())
    out = tmp_path / "rec.csv"
    args = parser.parse_args(["record", "ur5", "--source", "sim", "--plan", str(plan), "--out", str(out)])
    assert record_commands.record(args, mover=mover) == 0
    lines = capsys.readouterr().out.splitlines()
    assert calls == ["p0", "p1"]
    for label in calls:
        hover = lines.index(f"  [hover] {label}")
        first = next(i for i, line in enumerate(lines) if line.startswith(f"captured {label} "))
        assert hover < first
    assert main(["record", "ur5", "--source", "sim", "--plan", str(plan), "--out", str(tmp_path / "x.csv"),
                 "--move-to-hover"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--move-to-hover needs --source franka:HOST" in err[0]
    assert not (tmp_path / "x.csv").exists()
