"""calibrate --report-html: the JSON report's numbers, the plots and the 3-D view in one page."""

from __future__ import annotations

import base64
import html
import json
import re

import numpy as np

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv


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
    # the three plots as inline PNGs, the 3-D view inline: nothing is fetched
    pngs = re.findall(r"src='data:image/png;base64,([^']+)'", page)
    assert len(pngs) == 3 and all(base64.b64decode(p)[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    view = html.unescape(re.search(r'srcdoc="([^"]*)"', page).group(1))
    assert "urdfcal-legend" in view and "MeshCat.Viewer" in view and "session.csv" in view
    assert not re.search(r"<(script|img|link|iframe)[^>]+(src|href)=['\"]?https?:", page + view)
