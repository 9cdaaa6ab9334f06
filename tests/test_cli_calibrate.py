"""The calibrate / simulate / demo commands, end to end through files."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import tool_poses_pinocchio

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.model.robot import load_robot

REPORT_KEYS = {
    "tcp", "criterion_before", "criterion_after", "rms_scatter_before_mm", "rms_scatter_after_mm",
    "per_point", "identified", "fixed", "scale", "parameters", "iterations", "converged",
    "condition_number", "samples", "points", "outliers",
}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "ur5", "--out", str(folder), "--seed", "3"]) == 0
    return folder


def test_simulate_writes_consistent_truth(simulated):
    truth = json.loads((simulated / "truth.json").read_text())
    robot = load_robot("ur5")
    true_robot = load_robot(str(simulated / "true.urdf"), "base", "tcp")
    from urdfcal.session.data import read_csv

    ds = read_csv(simulated / "data.csv", robot.joint_names)
    assert ds.n_samples == 48 and ds.labels == ["p0", "p1", "p2", "p3"]
    tips = tool_poses_pinocchio(true_robot, ds.angles)[:, :3, 3]
    for g, lab in enumerate(ds.labels):
        spread = np.linalg.norm(tips[ds.group == g] - truth["points"][lab], axis=1)
        assert spread.max() < 1e-3  # touch noise 0.1 mm per axis, encoder noise 20 µrad
    d = truth["distances"][0]
    assert d["metres"] == pytest.approx(np.linalg.norm(np.subtract(truth["points"][d["a"]], truth["points"][d["b"]])))


def test_calibrate_command_writes_urdf_and_report(simulated, tmp_path, capsys):
    truth = json.loads((simulated / "truth.json").read_text())
    d = truth["distances"][0]
    out, rep = tmp_path / "cal.urdf", tmp_path / "report.json"
    argv = ["calibrate", "ur5", "--data", str(simulated / "data.csv"), "--tool-frame", "tool0",
            "--distance", d["a"], d["b"], repr(d["metres"]), "--out", str(out), "--report", str(rep)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "RMS scatter" in captured.out  # no terminal: no progress line
    assert main(argv + ["--force", "--verbose"]) == 0
    steps = re.findall(r"^\[(fit|map)\] pass +(\d+)  cost (\S+)$", capsys.readouterr().err, flags=re.M)
    passes = [int(k) for _, k, _ in steps]
    assert {"fit", "map"} <= {s for s, _, _ in steps} and passes == sorted(passes)  # passes count up over the stages
    report = json.loads(rep.read_text())
    assert REPORT_KEYS <= set(report)
    assert len(report["identified"]) == 21 and report["converged"] and report["outliers"] == []
    assert report["criterion_after"] < report["criterion_before"] / 10
    assert {p["label"] for p in report["per_point"]} == {"p0", "p1", "p2", "p3"}
    assert any(f["name"] == "shoulder_pan_joint.theta" for f in report["fixed"])

    # the written URDF is the calibrated model: compare with the truth on held-out configurations
    robot = load_robot("ur5")
    written = load_robot(str(out), "base", "tcp")
    true_robot = load_robot(str(simulated / "true.urdf"), "base", "tcp")
    angles = robot.random_angles(np.random.default_rng(0), 300)
    est = tool_poses_pinocchio(written, angles)[:, :3, 3]
    true = tool_poses_pinocchio(true_robot, angles)[:, :3, 3]
    nominal_T = tool_poses_pinocchio(robot, angles)
    nominal = nominal_T[:, :3, :3] @ np.array(report["tcp_pivot_nominal"]) + nominal_T[:, :3, 3]
    err = simulate.aligned_error(est, true)
    err_nominal = simulate.aligned_error(nominal, true)
    assert np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(err_nominal**2)) / 3

    # a second run refuses to overwrite without --force, and leaves the files alone
    before = out.read_text()
    assert main(argv) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == before
    assert main(argv + ["--force"]) == 0


def test_calibrate_refuses_unknown_distance_label(simulated, tmp_path, capsys):
    out = tmp_path / "x.urdf"
    rc = main(["calibrate", "ur5", "--data", str(simulated / "data.csv"), "--distance", "p0", "zz", "0.1", "--out", str(out)])
    assert rc == 2 and "unknown point label 'zz'" in capsys.readouterr().err and not out.exists()


def test_demo_runs_and_reports_held_out_error(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    rms = {}
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] in ("nominal", "calibrated") and "RMS" in parts:
            rms[parts[0]] = float(parts[2])
    assert rms["calibrated"] < rms["nominal"] / 3
    assert {p.name for p in tmp_path.iterdir()} >= {"data.csv", "true.urdf", "truth.json", "calibrated.urdf", "report.json"}


def test_report_json_keeps_value_lists_on_one_line():
    """``report.dumps`` is plain JSON (round trip equal) with lists of values on one line."""
    import json

    from urdfcal.fit.report import dumps

    doc = {"outliers": [6, 9], "tcp": [0.1, -2e-05, 0.3], "labels": ["a, b", "c"], "nested": [{"x": [1, 2]}], "e": []}
    text = dumps(doc)
    assert json.loads(text) == doc
    assert '"outliers": [6, 9]' in text and '"labels": ["a, b", "c"]' in text and '"x": [1, 2]' in text
