"""Mis-touch rejection against simulated truth (which samples were touched 5 mm off)."""

from __future__ import annotations

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot


def _held_out(robot, result, truth):
    tips = simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(1), 400)["rms"]


@pytest.mark.parametrize("seed", [0, 3])
def test_four_mistouches_found(seed):
    """UR5, 4 points × 12 orientations, 4 samples displaced by 5 mm."""
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(seed), mistouches=4)
    ds = s.dataset
    ds = ds.with_distances(simulate.all_distances(s)[:1])
    assert len(s.mistouched) == 4
    result = calibrate(robot, ds)
    flagged = set(np.flatnonzero(np.isin(ds.lines, result.outliers)).tolist())
    assert set(s.mistouched.tolist()) <= flagged
    assert len(flagged) <= 5
    assert result.outliers == sorted(result.outliers)
    clean = calibrate(robot, ds.subset(~np.isin(np.arange(ds.n_samples), s.mistouched)), reject_outliers=False)
    polluted = calibrate(robot, ds, reject_outliers=False)
    ours, reference = _held_out(robot, result, s.truth), _held_out(robot, clean, s.truth)
    assert ours <= 1.3 * reference
    assert _held_out(robot, polluted, s.truth) > 2 * ours  # the rejection is what made the difference


def test_clean_data_is_untouched():
    robot = load_robot("panda")
    s = simulate.simulate_session(robot, np.random.default_rng(5))
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    with_rejection = calibrate(robot, s.dataset)
    without = calibrate(robot, s.dataset, reject_outliers=False)
    assert with_rejection.outliers == []
    np.testing.assert_allclose(with_rejection.model.params, without.model.params, atol=1e-12)


def test_outlier_lines_are_csv_line_numbers(tmp_path, capsys):
    import json

    from urdfcal.cli.main import main
    from urdfcal.session.data import write_csv

    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0), mistouches=4)
    path = tmp_path / "data.csv"
    write_csv(path, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    rep = tmp_path / "r.json"
    assert main(["calibrate", "ur5", "--data", str(path), "--distance", d.a, d.b, str(d.metres),
                 "--out", str(tmp_path / "c.urdf"), "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    lines = report["outliers"]
    assert set((s.mistouched + 2).tolist()) <= set(lines)  # header is line 1
    assert all(o["stage"] == "fit" and "mis-touch" in o["reason"] for o in report["rejections"])
    assert "rejected rows (CSV lines)" in capsys.readouterr().out
    assert sum(p["samples"] for p in report["per_point"]) == 48 - len(report["outliers"])


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_noise_free_rows_are_never_flagged(name):
    """At rounding-level residuals the robust scale is meaningless: nothing may be rejected."""
    robot = load_robot(name)
    s = simulate.simulate_session(robot, np.random.default_rng(3), touch_sigma=0.0, encoder_sigma=0.0, error_scale=5.0)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(robot, s.dataset)
    assert result.outliers == []
    assert _held_out(robot, result, s.truth) < 1e-9


@pytest.mark.parametrize("p, nu", [(0.5, 4.0), (0.01 / 48, 4.0), (0.01 / 7, 4.0), (1e-6, 3.0), (0.9, 12.0)])
def test_t3_norm_isf_stops_where_the_full_bisection_ends(p, nu):
    """The early stop (bracket unchanged by a halving) returns what 100 halvings return, bit for bit."""
    from urdfcal.fit import outliers

    lo, hi = 0.0, 1.0
    while outliers.t3_norm_survival(hi, nu) > p:
        lo, hi = hi, 2.0 * hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if outliers.t3_norm_survival(mid, nu) > p else (lo, mid)
    assert outliers.t3_norm_isf.__wrapped__(p, nu) == 0.5 * (lo + hi)
