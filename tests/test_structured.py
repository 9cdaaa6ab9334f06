"""Structured mistakes the robust weights could hide from the cross-validation, judged on
simulated truth (the sessions of scripts/structured_mistakes.py, which also prints the battery)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.fit import crossval, verdict
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import structured_mistakes as battery  # noqa: E402


def _moved(robot, seed: int, mm: float):
    s = simulate.simulate_session(robot, np.random.default_rng(3000 + seed))
    ed = battery.moved_fixture(robot, s, seed % 4, mm * 1e-3, np.random.default_rng([seed, 1, int(mm * 10)]))
    return s, Dataset.from_arrays(ed.angles, ed.labels, [simulate.all_distances(s)[0]]), ed


def _held_out(robot, result, s) -> float:
    return simulate.held_out_error(robot, result.model.tips, s.truth, np.random.default_rng(7))["rms"]


def test_a_fixture_moved_half_way_through_a_point_is_dropped():
    """UR5 seed 3: point p3's last six rows touch a point 2 mm away. The Student-t stage
    down-weights nearly all of p3's rows; read as precisions those weights would hide the error
    (S = 28 against a limit of 196, written GOOD at 2.8 mm for a bound of 1.39 mm). Read as
    sampling weights the point fails, is named and dropped, and the result keeps its claim."""
    robot = load_robot("ur5")
    s, ds, ed = _moved(robot, 3, 2.0)
    assert set(ed.bad) == set(np.flatnonzero(ds.group == 3)[6:])  # the case: the moved half
    result = calibrate(robot, ds)
    assert "p3" not in result.dataset.labels
    assert any(r.stage == "crossval" and r.point == "p3" for r in result.rejections)
    assert _held_out(robot, result, s) <= result.quality.bound
    keep = crossval.point_statistic
    try:  # the precision reading of the same weights, for contrast
        crossval.point_statistic = lambda r, J, w, v, H: keep(r, J, np.ones_like(w), v, H)
        hidden = calibrate(robot, ds)
    finally:
        crossval.point_statistic = keep
    assert "p3" in hidden.dataset.labels
    assert _held_out(robot, hidden, s) > hidden.quality.bound


@pytest.mark.parametrize("seed", [0, 5])
def test_clean_controls_of_the_battery_keep_every_point(seed):
    """The same sessions without the move: no point dropped, the truth within the bound."""
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(3000 + seed))
    result = calibrate(robot, s.dataset.with_distances(simulate.all_distances(s)[:1]))
    assert result.dataset.n_points == 4 and not any(r.stage == "crossval" for r in result.rejections)
    assert _held_out(robot, result, s) <= result.quality.bound


def test_two_points_with_a_second_tool_are_withheld_on_the_noise_they_leave():
    """Panda seed 0: points p2 and p3 touched with a tool 20 mm off the true one, one known
    distance. The fit cannot meet the points (noise 2.9 mm per axis against 0.1 true), the
    evidence widens the prior 9x and the nominal scatter reads 24 mm, and the result was written
    WEAK "up to 21 mm" at 33 mm, 6.6x the nominal arm. Now NOT-BETTER, noted and advised."""
    robot = load_robot("panda")
    s = simulate.simulate_session(robot, np.random.default_rng(3000))
    ed = battery.two_tools(robot, s, [2, 3], 20e-3, np.random.default_rng([0, 2, 20]))
    ds = Dataset.from_arrays(ed.angles, ed.labels, [simulate.all_distances(s)[0]])
    result = calibrate(robot, ds)
    assert result.uncertainty.sigma > verdict.NOISE_LIMIT
    assert result.quality.outcome == verdict.NOT_BETTER
    assert "more than touch noise" in result.quality.verdict()  # the reason, said once
    assert "another tool" in result.quality.advice
    nominal = battery.nominal_error(robot, s.truth)
    assert _held_out(robot, result, s) > nominal  # withholding it is right: it is worse than the URDF


def test_noise_beyond_the_limit_is_not_better_whatever_the_bound():
    assert verdict.outcome(1e-4, 5e-3, 4, noise=verdict.NOISE_LIMIT * 1.01) == verdict.NOT_BETTER
    assert verdict.outcome(1e-4, 5e-3, 4, noise=verdict.NOISE_LIMIT * 0.99) == verdict.GOOD


def test_mistouched_rows_of_a_failed_point_go_before_the_point():
    """UR5 (heavy_tails.py --mistouch 1, seed 1): Gaussian 0.1 mm touches with four rows 1 mm
    off, three of them on p1. p1 fails the cross-validation on those rows; they are left out
    (named, stage crossval), p1 passes without them, and the session is written near the oracle
    that is told the four rows — instead of p1 dropped whole and the session withheld."""
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(2001), mistouches=4, mistouch_distance=1e-3)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    assert sorted(s.mistouched.tolist()) == [14, 15, 16, 46]  # the case
    result = calibrate(robot, ds)
    crossval_lines = sorted(r.line for r in result.rejections if r.stage == "crossval")
    assert crossval_lines == sorted(int(ds.lines[j]) for j in (14, 15, 16))
    assert result.dataset.n_points == 4 and result.quality.outcome != verdict.NOT_BETTER
    bad = np.isin(np.arange(ds.n_samples), s.mistouched)
    oracle = calibrate(robot, ds.subset(~bad), reject_outliers=False)
    assert _held_out(robot, result, s) < 1.2 * _held_out(robot, oracle, s)
    assert _held_out(robot, result, s) <= result.quality.bound
