"""View benchmark: what ``--html`` costs against the calibration itself, and the page's size.

For each arm: a simulated default session (4 points x 12 orientations, seed 0, one known
distance). Prints the in-process calibration time (best of 3), the in-process page build
(scene + meshes + HTML, best of 3), their ratio, the page size, the mesh triangles sent
(after decimation) against the URDF's, and the whole ``urdfcal calibrate`` process with and
without ``--html`` (best of 3 each) and the time ``--html`` adds, over the command's own time
(added/CLI) and over the in-process fit alone (added/fit).
Target (issue 15, UR5): page <= 6 MB, ``--html`` adds <= 3x the calibration's time.

Usage: python scripts/view_benchmark.py [--arms ur5,panda]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.outputs import viz
from urdfcal.session.data import write_csv


def best(fn, n=3):
    times, out = [], None
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def triangles(robot):
    geom = viz.visual_geometry(robot, robot.model, ghost=False)
    meshes = [viz._mesh_of(o.geometry) for o in geom.geometryObjects]
    return sum(len(m.faces) for m in meshes if m is not None), meshes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", default="ur5,panda")
    args = ap.parse_args()
    print(f"{'arm':<8} {'calib s':>8} {'page s':>7} {'ratio':>6} {'MB':>6} {'tris sent':>10} {'tris URDF':>10} "
          f"{'CLI s':>6} {'CLI+html s':>10} {'added/CLI':>9} {'added/fit':>9}")
    for arm in args.arms.split(","):
        robot = load_robot(arm)
        s = simulate.simulate_session(robot, np.random.default_rng(0))
        s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
        t_cal, result = best(lambda: calibrate(robot, s.dataset))

        def page():
            scene, model = viz.scene_data(robot, result.dataset, result=result)
            return viz.static_page(robot, model, scene, viz.page_title(robot, "data.csv"))

        t_page, html = best(page)
        built = viz.build_scene(robot, *reversed(viz.scene_data(robot, result.dataset, result=result)))
        sent = 0
        for c in built.commands:
            obj = c.get("object", {})
            for g in obj.get("geometries", []):
                index = g.get("data", {}).get("index")
                if index is not None:
                    sent += len(index["array"].data) // (2 if index["type"] == "Uint16Array" else 4) // 3
        urdf_tris, _ = triangles(robot)
        with tempfile.TemporaryDirectory() as tmp:
            data = Path(tmp) / "data.csv"
            write_csv(data, s.dataset, robot.joint_names)
            d = s.dataset.distances[0]
            base = [sys.executable, "-m", "urdfcal", "calibrate", arm, "--data", str(data),
                    "--distance", d.a, d.b, repr(d.metres), "--out", str(Path(tmp) / "o.urdf"), "--force"]
            run = lambda extra: subprocess.run(base + extra, check=True, capture_output=True)  # noqa: E731
            t_cli, _ = best(lambda: run([]))
            t_html, _ = best(lambda: run(["--html", str(Path(tmp) / "v.html")]))
        print(f"{arm:<8} {t_cal:8.3f} {t_page:7.3f} {t_page / t_cal:6.2f} {len(html.encode()) / 1e6:6.2f} {sent:10d} "
              f"{urdf_tris:10d} {t_cli:6.2f} {t_html:10.2f} {(t_html - t_cli) / t_cli:9.2f} {(t_html - t_cli) / t_cal:9.1f}")


if __name__ == "__main__":
    main()
