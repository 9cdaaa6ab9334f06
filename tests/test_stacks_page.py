"""The live record page frames the robot (issue 32 item 6): in headless Chromium, every link of
the arm over the planned poses and every fixture point is on screen right of the panel, and the
scene fills most of that room; the background is the offline viewer's neutral one."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design.rehearsal import PlanTargets
from urdfcal.model.robot import load_robot
from urdfcal.outputs.record_page import LivePage
from urdfcal.session.data import read_csv

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--no-first-run"]

MEASURE = """() => {
  const THREE = MeshCat.THREE, rect = viewer.renderer.domElement.getBoundingClientRect();
  const screen = (p) => { const v = new THREE.Vector3(p[0], p[2], -p[1]); v.project(viewer.camera);
    return [(v.x + 1) / 2 * rect.width, (1 - v.y) / 2 * rect.height]; };
  const D = JSON.parse(document.getElementById("urdfcal-data").textContent);
  const panel = document.getElementById("urdfcal-live").getBoundingClientRect();
  return {frame: D.camera.frame.map(screen), w: rect.width, h: rect.height, panel: panel.right,
          background: viewer.scene_tree.find(["Background"]).object ? true : false};
}"""


@pytest.mark.parametrize("robot_name", ["panda", "ur5e"])
def test_live_page_frames_the_arm_and_points(robot_name, tmp_path, capsys):
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("no Chromium on this machine")
    robot = load_robot(robot_name)
    plan = tmp_path / "plan.csv"
    assert main(["plan", robot_name, "--tcp", "0.02", "0.01", "0.1", "--points", "3", "--orientations", "5",
                 "--pool", "20", "--no-collision", "--out", str(plan)]) == 0
    capsys.readouterr()
    targets = PlanTargets.of(robot, read_csv(plan, robot.joint_names))
    page_file = tmp_path / "live.html"
    page_file.write_text(LivePage(robot, targets).html())
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 700})
            page.goto(page_file.as_uri())
            page.wait_for_function("() => window.urdfcal !== undefined", timeout=60_000)
            m = page.evaluate(MEASURE)
        finally:
            browser.close()
    P = np.array(m["frame"])
    # every framing point (links over the planned poses, fixture points) on screen, right of the panel
    assert P[:, 0].min() >= m["panel"] and P[:, 0].max() <= m["w"], (P[:, 0].min(), P[:, 0].max(), m["panel"])
    assert P[:, 1].min() >= 0 and P[:, 1].max() <= m["h"]
    # and the scene fills the room: it spans most of the free width or height (it was ~40%)
    fill = max((P[:, 0].max() - P[:, 0].min()) / (m["w"] - m["panel"]), (P[:, 1].max() - P[:, 1].min()) / m["h"])
    assert fill > 0.7, fill


def test_live_page_background_is_neutral():
    robot = load_robot("ur5e")
    text = LivePage(robot).html()
    import base64
    import json
    import re

    import umsgpack

    data = json.loads(re.search(r'<script type="application/json" id="urdfcal-data">(.*?)</script>', text, re.S).group(1))
    commands = [umsgpack.unpackb(base64.b64decode(c)) for c in data["commands"]]
    colours = {c["property"]: c["value"] for c in commands if c.get("path") == "/Background"}
    assert colours == {"top_color": [0.97, 0.97, 0.98], "bottom_color": [0.80, 0.83, 0.87]}
    frame = np.array(data["camera"]["frame"])
    reach = np.linalg.norm(frame - frame[0], axis=1).max()
    assert 0.8 < reach < 1.3  # the UR5e's reach (0.85 m to the flange) over spread configurations
