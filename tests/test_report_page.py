"""calibrate --report-html: the JSON report's numbers, the plots and the 3-D view in one page."""

from __future__ import annotations

import base64
import html
import json
import re
import xml.etree.ElementTree as ET

import numpy as np

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv

SVG = "{http://www.w3.org/2000/svg}"


def test_report_page_carries_the_json_report(tmp_path, capsys):
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), points=3, orientations=10, mistouches=2)
    data = tmp_path / "session.csv"
    write_csv(data, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    rc = main(["calibrate", "ur5", "--data", str(data), "--distance", d.a, d.b, repr(d.metres), "--out", str(tmp_path / "o.urdf"),
               "--report", str(tmp_path / "r.json"), "--report-html", str(tmp_path / "report.html")])
    out = capsys.readouterr().out
    assert rc == 0 and "report.html" in out
    report = json.loads((tmp_path / "r.json").read_text())
    page = (tmp_path / "report.html").read_text()
    text = html.unescape(re.sub(r"<[^>]+>", " ", page.split("<iframe")[0]))
    assert report["rejections"], "the two mis-touches should be rejected"
    numbers = [f"{report['rms_scatter_before_mm']:.4f}", f"{report['rms_scatter_after_mm']:.4f}",
               f"{report['predicted_workspace_rms_mm']:.4f}", f"{report['nominal_workspace_rms_mm']:.4f}"]
    numbers += [f"{p[k]:.4f}" for p in report["per_point"] for k in ("rms_before_mm", "rms_after_mm")]
    numbers += [f"{x[k]:+.4f}" for x in report["distances"] for k in ("error_before_mm", "error_after_mm")]
    numbers += [f"{p['estimate']:.6g}" for p in report["parameters"]]
    for n in numbers:
        assert n in text, n
    assert report["verdict"]["text"] in text
    for r in report["rejections"]:
        assert re.search(rf"\b{r['line']}\s+{re.escape(r['point'])}\b", text) and r["reason"] in text
    for f in report["fixed"]:
        assert f["name"] in text and f["reason"] in text
    for dd in report["damped"]:
        assert all(c["name"] in text for c in dd["components"])
    # the three plots as inline SVGs (drawn without matplotlib), the 3-D view inline: nothing is fetched
    svgs = [base64.b64decode(p) for p in re.findall(r"src='data:image/svg\+xml;base64,([^']+)'", page)]
    assert len(svgs) == 3 and "matplotlib" not in " ".join(svg.decode() for svg in svgs)
    scatter, clouds, convergence = (ET.fromstring(svg) for svg in svgs)
    bars = {(b.get("class"), round(float(b.get("data-mm")), 4)) for b in scatter.iter(f"{SVG}rect") if b.get("data-mm")}
    assert bars == {(f"bar {m}", round(p[f"rms_{w}_mm"], 4)) for p in report["per_point"]
                    for m, w in (("nominal", "before"), ("calibrated", "after"))}
    heights = {b.get("class"): [] for b in scatter.iter(f"{SVG}rect") if b.get("data-mm")}
    for b in scatter.iter(f"{SVG}rect"):
        if b.get("data-mm"):
            heights[b.get("class")].append(float(b.get("height")) / float(b.get("data-mm")))
    assert np.ptp(sum(heights.values(), [])) < 1e-3 * np.mean(sum(heights.values(), []))  # drawn to one scale
    tips = [c for c in clouds.iter(f"{SVG}circle") if "tip" in (c.get("class") or "")]
    assert len(tips) == 2 * report["samples"]
    assert [pl.get("data-stage") for pl in convergence.iter(f"{SVG}polyline")]  # a line per LM stage
    view = html.unescape(re.search(r'srcdoc="([^"]*)"', page).group(1))
    assert "urdfcal-legend" in view and "MeshCat.Viewer" in view and "session.csv" in view
    assert not re.search(r"<(script|img|link|iframe)[^>]+(src|href)=['\"]?https?:", page + view)
