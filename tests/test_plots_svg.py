"""calibrate --plots: the SVG figures (the default format, drawn without matplotlib) show the
calibration's numbers, read back from the drawing itself (pixels through the axis ticks), against
forward kinematics of the nominal robot and of the written URDF; --plots-format png draws the
same three figures through matplotlib."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv

SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A clean simulated UR5 session (3 points x 8), calibrated with --plots (SVG) and --report."""
    work = tmp_path_factory.mktemp("plots")
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(3), points=3, orientations=8)
    write_csv(work / "data.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    argv = ["calibrate", "ur5", "--data", str(work / "data.csv"), "--distance", d.a, d.b, repr(d.metres),
            "--out", str(work / "o.urdf"), "--report", str(work / "r.json"), "--plots", str(work / "plots")]
    assert main(argv) == 0
    return work, robot, s.dataset, json.loads((work / "r.json").read_text()), argv


def _ticks(element, anchor: str, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """(pixel, value) of the numeric tick labels of ``element`` with text-anchor ``anchor``: the
    y labels ('end') sit 4 px below their tick, the x labels ('middle') at the tick."""
    px, val = [], []
    for t in element.iter(f"{SVG}text"):
        try:
            value = float(t.text or "")
        except ValueError:
            continue
        if t.get("text-anchor") == anchor and t.get("transform") is None:
            px.append(float(t.get(axis)) - (4.0 if axis == "y" else 0.0))
            val.append(value)
    return np.array(px), np.array(val)


def _pixel_to_value(px: np.ndarray, val: np.ndarray):
    """The axis' linear map, fitted through its ticks (at least two)."""
    assert len(px) >= 2 and np.ptp(px) > 0
    slope, offset = np.polyfit(px, val, 1)
    assert np.allclose(slope * px + offset, val, atol=1e-6 * np.ptp(val))  # the ticks lie on one line
    return lambda p: slope * np.asarray(p, dtype=float) + offset


def _tips(robot, angles, tcp) -> np.ndarray:
    T = robot.frame_poses(angles)
    return T[:, :3, :3] @ tcp + T[:, :3, 3]


def _pivot_tip(robot, angles, group, n_points) -> np.ndarray:
    """The linear pivot fit (tip t in the tool frame, points X_g): R_i t - X_g = -p_i, least squares."""
    T = robot.frame_poses(angles)
    A = np.zeros((3 * len(angles), 3 + 3 * n_points))
    for i, (R, g) in enumerate(zip(T[:, :3, :3], group)):
        A[3 * i:3 * i + 3, :3] = R
        A[3 * i:3 * i + 3, 3 + 3 * g:6 + 3 * g] = -np.eye(3)
    return np.linalg.lstsq(A, -T[:, :3, 3].ravel(), rcond=None)[0][:3]


def _rms_about_mean(tips, group, n_points) -> np.ndarray:
    return np.array([np.sqrt(np.mean(np.sum((tips[group == g] - tips[group == g].mean(axis=0)) ** 2, axis=1)))
                     for g in range(n_points)])


def test_svg_plots_carry_the_calibration_numbers(calibrated):
    work, robot, ds, report, _ = calibrated
    assert sorted(p.name for p in (work / "plots").iterdir()) == ["clouds.svg", "convergence.svg", "scatter.svg"]
    # the truth, computed here: tips of the nominal robot with its own pivot tip, and of the written URDF
    nominal = _tips(robot, ds.angles, _pivot_tip(robot, ds.angles, ds.group, ds.n_points))
    written = load_robot(str(work / "o.urdf"), base_frame=robot.base_frame, tool_frame="tcp")
    after = written.frame_poses(ds.angles)[:, :3, 3]
    rms = {"nominal": _rms_about_mean(nominal, ds.group, ds.n_points) * 1e3,
           "calibrated": _rms_about_mean(after, ds.group, ds.n_points) * 1e3}
    for model, key in (("nominal", "rms_before_mm"), ("calibrated", "rms_after_mm")):
        np.testing.assert_allclose(rms[model], [p[key] for p in report["per_point"]], rtol=1e-3)

    scatter = ET.parse(work / "plots" / "scatter.svg").getroot()
    value = _pixel_to_value(*_ticks(scatter, "end", "y"))
    for model in ("nominal", "calibrated"):
        bars = [b for b in scatter.iter(f"{SVG}rect") if b.get("class") == f"bar {model}"]
        top = np.array([float(b.get("y")) for b in bars])
        drawn = value(top) - value(top + np.array([float(b.get("height")) for b in bars]))
        np.testing.assert_allclose(drawn, rms[model], rtol=2e-3, atol=1e-4)

    clouds = ET.parse(work / "plots" / "clouds.svg").getroot()
    panels = [g for g in clouds.iter(f"{SVG}g") if g.get("class") == "panel"]
    assert [p.get("data-point") for p in panels] == list(ds.labels)
    for g, panel in enumerate(panels):
        x_of, y_of = _pixel_to_value(*_ticks(panel, "middle", "x")), _pixel_to_value(*_ticks(panel, "end", "y"))
        for model, tips in (("nominal", nominal), ("calibrated", after)):
            dots = [c for c in panel.iter(f"{SVG}circle") if c.get("class") == f"tip {model}"]
            drawn = np.column_stack([x_of([float(c.get("cx")) for c in dots]), y_of([float(c.get("cy")) for c in dots])])
            cloud = tips[ds.group == g]
            truth = (cloud - cloud.mean(axis=0))[:, :2] * 1e3  # mm about the point's own mean, x-y
            np.testing.assert_allclose(drawn, truth, atol=2e-3 * np.abs(truth).max())

    convergence = ET.parse(work / "plots" / "convergence.svg").getroot()
    lines = [pl for pl in convergence.iter(f"{SVG}polyline")]
    assert lines and all(pl.get("data-stage") for pl in lines)
    assert sum(len(pl.get("points").split()) for pl in lines) >= report["iterations"]


def test_png_format_draws_the_same_figures_through_matplotlib(calibrated, tmp_path):
    work, _, _, _, argv = calibrated
    png = tmp_path / "png"
    code = ("import sys; from urdfcal.cli.main import main; rc = main(sys.argv[1:]); "
            "print(rc, 'matplotlib' in sys.modules)")
    fmt = ["--plots-format", "png"]
    runs = {name: subprocess.run([sys.executable, "-c", code, *argv[:-1], str(folder), *extra, "--force"],
                                 capture_output=True, text=True, check=True).stdout.split()[-2:]
            for name, folder, extra in (("svg", tmp_path / "svg", []), ("png", png, fmt))}
    assert runs == {"svg": ["0", "False"], "png": ["0", "True"]}  # matplotlib only for PNGs
    assert sorted(p.name for p in png.iterdir()) == ["clouds.png", "convergence.png", "scatter.png"]
    assert all((png / n).read_bytes().startswith(b"\x89PNG") for n in ("clouds.png", "convergence.png", "scatter.png"))
    assert [p.read_bytes() for p in sorted((tmp_path / "svg").iterdir())] == \
        [p.read_bytes() for p in sorted((work / "plots").iterdir())]  # the same session draws the same SVGs


def test_plots_format_without_a_folder_is_refused(calibrated, capsys):
    _, _, _, _, argv = calibrated
    rc = main(argv[:-2] + ["--plots-format", "png", "--force"])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip().splitlines() == ["urdfcal: error: --plots-format png: give --plots DIR too (the "
                                                    "folder the plots go to)"]
