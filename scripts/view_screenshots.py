"""Screenshot of the ``--html`` page in its default view (headless Chromium, 1000x800, no network)
for the README: docs/view_after.png. Same session as the browser test (UR5, 3 points x 10
orientations, seed 0, one known distance). docs/view_before.png was taken the same way from the
page of commit 09cd401 (before issue 15).

Usage: python scripts/view_screenshots.py [--out docs/view_after.png]
"""

from __future__ import annotations

import argparse
import io
import shutil
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.outputs import viz

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def small_png(png: bytes, colours: int = 256) -> bytes:
    """A palette PNG (a few tens of kB instead of hundreds)."""
    out = io.BytesIO()
    Image.open(io.BytesIO(png)).convert("RGB").quantize(colours, method=Image.Quantize.FASTOCTREE).save(out, "PNG", optimize=True)
    return out.getvalue()


def main() -> None:
    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/view_after.png"))
    args = ap.parse_args()
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=3, orientations=10)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(robot, s.dataset)
    scene, model = viz.scene_data(robot, s.dataset, result=result)
    with tempfile.TemporaryDirectory() as tmp:
        page_path = Path(tmp) / "view.html"
        page_path.write_text(viz.static_page(robot, model, scene, viz.page_title(robot, "data.csv")))
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            page.route("**/*", lambda r: r.continue_() if r.request.url.startswith(("file:", "data:")) else r.abort())
            page.goto(page_path.as_uri())
            page.wait_for_function("() => window.urdfcal !== undefined", timeout=60_000)
            page.wait_for_timeout(500)
            png = page.screenshot()
            browser.close()
    args.out.write_bytes(small_png(png))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
