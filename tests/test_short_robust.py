"""Short sessions get the gated Cauchy robust stage, not the Student-t choice
(outliers.MIN_RESIDUAL_SHARE): with few rows per unknown, Gaussian residuals look heavy-tailed,
and a t chosen on them collapsed the noise level until the cross-validation refused a clean
session; the gated stage still finds a gross row the plain fit absorbed. Judged against the
simulated truth of the sessions."""

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.errors import CalibrationError
from urdfcal.fit import outliers
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset


def _short_session(arm: str, seed: int):
    """2 points x 10 orientations tilted <= 25 deg, one true distance (``accuracy.py --short``)."""
    robot = load_robot(arm)
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=2, orientations=10,
                                  max_tilt=np.deg2rad(25.0))
    return robot, s, s.dataset.with_distances(simulate.all_distances(s)[:1])


def _held_out(robot, result, s) -> float:
    return simulate.held_out_error(robot, result.model.tips, s.truth, np.random.default_rng(7))["rms"]


def test_clean_short_session_with_a_four_sigma_row_is_not_refused():
    """UR5 seed 1008: Gaussian noise with one genuine 4.2-sigma row. With the Student-t choice the
    noise level fell to 0.010 mm and calibrate refused it ("p0 disagrees with p1")."""
    robot, s, ds = _short_session("ur5", 1008)
    err = np.linalg.norm(s.truth.tips(robot, ds.angles) - s.points[ds.group], axis=1)
    assert np.sort(err)[-1] > 4 * 1e-4  # the case: one row beyond 4 noise levels, by chance
    result = calibrate(robot, ds)
    assert result.robust.loss == "cauchy"
    assert _held_out(robot, result, s) <= result.quality.predicted_workspace_bound
    keep = outliers.MIN_RESIDUAL_SHARE
    try:
        outliers.MIN_RESIDUAL_SHARE = 0.0  # the Student-t choice on this session
        with pytest.raises(CalibrationError, match="disagrees"):
            calibrate(robot, ds)
    finally:
        outliers.MIN_RESIDUAL_SHARE = keep


def test_short_session_gross_row_is_still_found():
    """UR5 seed 3002 with one row's shoulder reading 0.0375 rad off (the tip 20 mm away): the plain
    fit absorbs it (every residual mm-sized), the gated stage re-weights, finds and names it."""
    robot, s, ds = _short_session("ur5", 3002)
    angles = ds.angles.copy()
    angles[3, 1] += 0.0375
    bad = Dataset.from_arrays(angles, list(np.array(ds.labels)[ds.group]), ds.distances)
    result = calibrate(robot, bad)
    assert len(result.rejections) == 1 and result.rejections[0].stage == "fit"
    assert result.rejections[0].distance > 5e-3  # the glitched row, named with its CSV line
    clean = calibrate(robot, ds)
    assert _held_out(robot, result, s) < 1.3 * _held_out(robot, clean, s)


def test_widened_prior_in_a_two_point_session_is_not_written():
    """Panda seed 3001, 2 x 10, one row's joint-2 reading 6.25 mrad off (its tip 2.9 mm away): the
    fit absorbs the row, the evidence widens the rotations 6x, and with two points nothing can
    check the fit. It was written WEAK "up to 6.8 mm" at 16.4 mm, 2.8x the nominal arm; it must
    be NOT-BETTER, saying why and what to do."""
    robot, s, ds = _short_session("panda", 3001)
    angles = ds.angles.copy()
    angles[3, 1] += 5e-3 / 0.8
    bad = Dataset.from_arrays(angles, list(np.array(ds.labels)[ds.group]), ds.distances)
    result = calibrate(robot, bad)
    nominal = simulate.held_out_error(robot, lambda a: robot.frame_poses(a)[:, :3, :3] @ result.model.tcp_nominal
                                      + robot.frame_poses(a)[:, :3, 3], s.truth, np.random.default_rng(7))["rms"]
    assert _held_out(robot, result, s) > nominal  # the claim it made was wrong
    assert max(result.quality.prior_scale.values()) > 3.0
    text = result.quality.verdict()
    assert text.startswith("NOT-BETTER") and "touch at least 3 points" in text and "no point checks the others" in text
    assert not result.quality.improves
