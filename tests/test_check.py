"""`urdfcal check` against simulated truth: a calibrated Panda, checks of its true arm unchanged,
re-zeroed, with a new tool; the test's statistics against Monte Carlo; the command's exits."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

import urdfcal
from urdfcal.cli.main import main
from urdfcal.design.check_plan import rezeroed, simulate_check, with_tool
from urdfcal.design.simulate import all_distances, simulate_session
from urdfcal.fit import check as ck
from urdfcal.fit.report import dumps
from urdfcal.model.robot import load_robot
from urdfcal.session.data import write_csv


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    """A GOOD Panda calibration from 4 x 12 simulated touches, written and reported as calibrate does."""
    folder = tmp_path_factory.mktemp("check")
    robot = urdfcal.load_robot("panda")
    rng = np.random.default_rng(3)
    s = simulate_session(robot, rng, points=4, orientations=12)
    result = urdfcal.calibrate(robot, s.dataset.with_distances(all_distances(s)[:1]))
    assert result.quality.good
    urdf = folder / "cal.urdf"
    result.model.write_urdf(urdf)
    report = folder / "cal.json"
    report.write_text(dumps(result.report()))
    cal = load_robot(str(urdf), robot.base_frame, robot.tool_frame)
    return {"robot": robot, "session": s, "result": result, "urdf": urdf, "report": report, "cal": cal,
            "doc": json.loads(report.read_text()), "tcp": ck.frame_tip(cal, "tcp"), "folder": folder}


def _check(c, ds, known_label=None):
    robot, cal, doc = c["robot"], c["cal"], c["doc"]
    T, axes, origins = ck.chain_screws(cal, ds.angles)
    noise = ck.report_noise(doc)
    known = []
    if known_label:
        entry = next(p for p in doc["per_point"] if p["label"] == known_label)
        known = [ck.KnownPoint(0, np.array(entry["position"]), noise.sigma / math.sqrt(entry["samples"]))]
    cov = ck.report_tip_covariance(robot, ck.report_model(robot, doc), ds.angles, T)
    return ck.check_session(T, ds.group, ds.n_points, ck.Screws(axes, origins, robot.prismatic), noise, known,
                            model_cov=cov)


def test_report_carries_positions_and_posterior(calibration):
    """The report's point positions are the calibrated tips' means at the true points (base
    frame aligned to 1 mm: the fit's gauge) and its covariance reproduces the reported σ."""
    doc, s = calibration["doc"], calibration["session"]
    positions = np.array([p["position"] for p in doc["per_point"]])
    gaps = np.linalg.norm(positions - positions[0], axis=1)
    true_gaps = np.linalg.norm(s.points - s.points[0], axis=1)
    assert np.allclose(gaps, true_gaps, atol=1e-3)
    cov = np.array(doc["covariance"])
    std = {p["name"]: p["std"] for p in doc["parameters"]}
    assert np.allclose(np.sqrt(np.diag(cov)), [std[n] for n in doc["identified"]], rtol=1e-9)


def test_zero_columns_match_finite_differences(calibration):
    """∂tip/∂q_k from the joint axes equals a central difference of the calibrated URDF's tips."""
    cal, robot = calibration["cal"], calibration["robot"]
    angles = robot.random_angles(np.random.default_rng(0), 3, margin=0.3)
    tcp = calibration["tcp"]
    T, axes, origins = ck.chain_screws(cal, angles)
    cols = ck.zero_columns(T, tcp, axes, origins, robot.prismatic)
    h = 1e-6
    for k in range(robot.n_joints):
        e = np.zeros(robot.n_joints)
        e[k] = h
        Tp, Tm = cal.frame_poses(angles + e), cal.frame_poses(angles - e)
        fd = ((Tp[:, :3, :3] - Tm[:, :3, :3]) @ tcp + Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        assert np.allclose(cols[:, :, k], fd, atol=1e-7)


def test_same_arm_holds_with_its_tcp(calibration):
    """Unchanged arm and tool: HOLDS, and the re-estimated tip is the calibrated one within 4 σ."""
    rng = np.random.default_rng(11)
    for _ in range(3):
        res = _check(calibration, simulate_check(calibration["robot"], calibration["session"].truth, rng))
        assert res.holds, res.statistic
        assert np.all(np.abs(res.tcp - calibration["tcp"]) < 4 * res.tcp_std + 2e-5)


def test_rezeroed_joint_is_named_with_its_change(calibration):
    """Joint 3 re-zeroed by 0.5 deg: DRIFTED, joint 3 alone explains it, its estimate within 4 σ
    of the truth, σ under 0.1 deg."""
    robot, s = calibration["robot"], calibration["session"]
    delta = np.deg2rad(0.5)
    res = _check(calibration, simulate_check(robot, rezeroed(robot, s.truth, 2, delta), np.random.default_rng(5)))
    assert not res.holds
    assert res.explained_by == [2]
    c = res.changes[2]
    assert abs(c.estimate - delta) < 4 * c.std and c.std < np.deg2rad(0.1)


def test_new_tool_holds_and_its_tip_change_is_the_true_one(calibration):
    """A tip moved by 30 mm is not drift: HOLDS, and new − calibrated TCP is the true change to 0.5 mm and 4 σ."""
    robot, s = calibration["robot"], calibration["session"]
    change = np.array([0.012, -0.02, 0.018])
    res = _check(calibration, simulate_check(robot, with_tool(s.truth, s.truth.tcp + change), np.random.default_rng(6)))
    assert res.holds
    err = (res.tcp - calibration["tcp"]) - change
    assert np.linalg.norm(err) < 5e-4
    assert np.all(np.abs(err) < 4 * res.tcp_std + 5e-5)


def test_joint1_is_seen_only_at_a_known_point(calibration):
    """Joint 1 re-zeroed by 0.5 deg: a new point cannot see it (HOLDS, detectable inf); re-touching
    calibrated point p1 (its position from the report) says DRIFTED and names joint 1 (or the base)."""
    robot, s = calibration["robot"], calibration["session"]
    drifted = rezeroed(robot, s.truth, 0, np.deg2rad(0.5))
    rng = np.random.default_rng(8)
    res = _check(calibration, simulate_check(robot, drifted, rng))
    assert res.holds and not res.changes[0].visible and not res.changes[-1].visible
    ref = s.dataset.angles[s.dataset.group == 1][0]
    res = _check(calibration, simulate_check(robot, drifted, rng, point=s.points[1], reference=ref, label="p1"), "p1")
    assert not res.holds
    assert 0 in res.explained_by and res.point_move is not None and res.point_move.explains


def _synthetic(rng, n=8, sigma=1e-4):
    """Poses of a pivot about X with tip p, tips with Gaussian noise σ, and one joint-like column."""
    import pinocchio as pin

    p, X = np.array([0.01, -0.02, 0.1]), np.array([0.4, 0.1, 0.3])
    T = np.tile(np.eye(4), (n, 1, 1))
    for j in range(n):
        T[j, :3, :3] = pin.exp3(rng.normal(0, 0.4, 3))
        T[j, :3, 3] = X - T[j, :3, :3] @ p
    axes = np.tile(np.array([0.0, 1.0, 0.0]), (n, 1, 1))
    origins = np.tile(np.array([0.0, 0.0, 0.3]), (n, 1, 1)) + rng.normal(0, 0.05, (n, 1, 3))
    return T, ck.Screws(axes, origins, np.array([False])), p


def test_false_alarm_and_detection_rates_match_monte_carlo():
    """Exact Gaussian data, a noise level estimated on 50 degrees of freedom: each test's limit is
    called on its share of correct checks (T on 0.5 %, the one joint's drop on 0.5 %, both together
    at most 1 %), and a change of the 'detectable' size is called by the better test alone on 95 %
    (4.5σ binomial bounds over 20000 draws; the statistics of each draw are projections outside
    the fit's span, checked against check_session on some)."""
    rng = np.random.default_rng(0)
    T, screws, p = _synthetic(rng)
    sigma, n = 1e-4, len(T)
    noise = ck.CheckNoise(sigma, 50.0)
    group = np.zeros(n, dtype=int)
    cols = screws.columns(T, p)
    detectable = ck.sensitivity(T, group, 1, cols, noise)[0]
    A = np.zeros((3 * n, 6))
    A[:, :3] = T[:, :3, :3].reshape(3 * n, 3)
    A[:, 3:] = np.tile(-np.eye(3), (n, 1))
    Q = np.linalg.qr(A)[0]
    c = cols[:, :, 0].reshape(-1)
    c_perp = c - Q @ (Q.T @ c)
    trials = 20000
    e = rng.normal(0, sigma, (trials, 3 * n))
    s_hat = sigma * np.sqrt(rng.chisquare(noise.dof, trials) / noise.dof)  # the estimated level's own scatter

    def statistics(r, s2):
        perp = r - (r @ Q) @ Q.T
        return np.sum(perp**2, axis=-1) / (3 * n - 6) / s2, (perp @ c_perp) ** 2 / (c_perp @ c_perp) / s2

    ref = ck.check_session(T, group, 1, screws, noise)
    drift = -c * detectable  # the calibrated model's tip at reading + δ is on X
    for k in range(3):  # the projections are check_session's statistics
        v = e[k] + drift
        Tn = T.copy()
        Tn[:, :3, 3] += v.reshape(n, 3)
        res = ck.check_session(Tn, group, 1, screws, ck.CheckNoise(s_hat[k], noise.dof))
        t_all, t_joint = statistics(v, s_hat[k] ** 2)
        assert res.statistic == pytest.approx(t_all, rel=1e-9)
        assert res.joint_statistic == pytest.approx(t_joint, rel=0.02)  # its column at the tip it fits

    def bound(p):
        return 4.5 * math.sqrt(p * (1 - p) / trials)

    t_all, t_joint = statistics(e, s_hat**2)
    assert abs(np.mean(t_all > ref.limit) - 0.005) < bound(0.005)
    assert abs(np.mean(t_joint > ref.joint_limit) - 0.005) < bound(0.005)
    assert np.mean((t_all > ref.limit) | (t_joint > ref.joint_limit)) < 0.01 + bound(0.01)
    t_all, t_joint = statistics(e + drift, s_hat**2)
    best = max(np.mean(t_all > ref.limit), np.mean(t_joint > ref.joint_limit))
    assert abs(best - 0.95) < bound(0.95)


def test_report_of_another_calibration_is_refused(calibration):
    robot = calibration["robot"]
    doc = dict(calibration["doc"])
    doc["parameters"] = [dict(p, estimate=p["estimate"] + (1e-3 if p["name"].endswith(".a") else 0.0))
                         for p in doc["parameters"]]
    angles = robot.random_angles(np.random.default_rng(0), 4, margin=0.3)
    T = calibration["cal"].frame_poses(angles)
    with pytest.raises(ValueError, match="not this URDF"):
        ck.report_tip_covariance(robot, ck.report_model(robot, doc), angles, T)


# -- the command -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sessions(calibration):
    robot, s, folder = calibration["robot"], calibration["session"], calibration["folder"]
    rng = np.random.default_rng(21)
    files = {}
    for name, truth in (("same", s.truth), ("drift", rezeroed(robot, s.truth, 3, np.deg2rad(-0.5))),
                        ("tool", with_tool(s.truth, s.truth.tcp + np.array([0.0, 0.025, -0.01])))):
        files[name] = folder / f"{name}.csv"
        write_csv(files[name], simulate_check(robot, truth, rng), robot.joint_names)
    return files


def _run(capsys, *argv):
    code = main(["check", "panda", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_holds_drifted_and_new_tcp(calibration, sessions, capsys, tmp_path):
    urdf, report = calibration["urdf"], calibration["report"]
    code, out, _ = _run(capsys, "--calibrated", urdf, "--data", sessions["same"], "--calibration-report", report)
    assert code == 0 and "verdict: HOLDS" in out and "false-alarm rate of 1.0%" in out
    code, out, _ = _run(capsys, "--calibrated", urdf, "--data", sessions["drift"], "--calibration-report", report,
                        "--out", tmp_path / "x.urdf")
    assert code == 1 and "verdict: DRIFTED" in out and "panda_joint4" in out.split("what changed")[1].splitlines()[0]
    assert not (tmp_path / "x.urdf").exists()
    new = tmp_path / "new.urdf"
    code, out, _ = _run(capsys, "--calibrated", urdf, "--data", sessions["tool"], "--calibration-report", report,
                        "--out", new, "--report", tmp_path / "r.json")
    assert code == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    assert np.linalg.norm(np.array(doc["tcp_change"]) - [0.0, 0.025, -0.01]) < 5e-4
    old_lines, new_lines = urdf.read_text().splitlines(), new.read_text().splitlines()
    changed = [i for i, (a, b) in enumerate(zip(old_lines, new_lines)) if a != b]
    assert len(old_lines) == len(new_lines) and len(changed) == 1 and "<origin xyz=" in new_lines[changed[0]]
    robot = calibration["robot"]
    reread = load_robot(str(new), robot.base_frame, robot.tool_frame)
    assert np.allclose(ck.frame_tip(reread, "tcp"), doc["tcp"], atol=1e-12)


@pytest.mark.parametrize("extra, says", [
    (["--touch-mm", "100"], "--touch-mm 100"),
    ([], "needs the calibration's noise level"),
    (["--calibration-report", "missing.json"], "missing.json"),
    (["--point-from", "REPORT", "p9"], "no point 'p9'"),
    (["--point-from", "MM_REPORT", "p1"], "in mm for m"),
    (["--false-alarm", "2"], "--false-alarm"),
])
def test_cli_bad_input_is_one_line_exit_2(calibration, sessions, capsys, tmp_path, extra, says):
    doc = json.loads(calibration["report"].read_text())
    for p in doc["per_point"]:
        p["position"] = [v * 1e3 for v in p["position"]]
    mm = tmp_path / "mm.json"
    mm.write_text(json.dumps(doc))
    extra = [str(calibration["report"]) if a == "REPORT" else str(mm) if a == "MM_REPORT" else a for a in extra]
    code, out, err = _run(capsys, "--calibrated", calibration["urdf"], "--data", sessions["same"], *extra,
                          "--out", tmp_path / "o.urdf")
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o.urdf").exists()


def test_plan_check_rows_touch_one_point_and_see_joints_2_to_6(capsys, tmp_path):
    """plan --check: 8 rows whose nominal tips are one point (to 1e-6 m), detecting a 0.5 deg zero
    change of joints 2-6 at a new point (printed), joint 1 and 7 marked unseen."""
    out = tmp_path / "check_plan.csv"
    code = main(["plan", "panda", "--check", "--tcp", "0.02", "0.01", "0.1", "--no-collision", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    robot = urdfcal.load_robot("panda")
    ds = urdfcal.read_session(out, robot)
    assert ds.n_samples == 8 and ds.n_points == 1
    T = robot.frame_poses(ds.angles)
    tips = T[:, :3, :3] @ np.array([0.02, 0.01, 0.1]) + T[:, :3, 3]
    assert np.max(np.linalg.norm(tips - tips.mean(axis=0), axis=1)) < 1e-6
    line = next(ln for ln in text.splitlines() if ln.startswith("smallest zero change it detects"))
    cells = dict(re.findall(r"(panda_joint\d) (-|[0-9.]+)", line.split(": ", 1)[1]))
    assert cells["panda_joint1"] == "-" and cells["panda_joint7"] == "-"
    assert all(0 < float(cells[f"panda_joint{k}"]) < 0.5 for k in range(2, 7))
