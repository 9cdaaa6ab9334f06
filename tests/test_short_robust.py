"""Short sessions keep the plain fit in the robust stage (outliers.MIN_RESIDUAL_SHARE): with few
rows per unknown, Gaussian residuals look heavy-tailed and a Student-t re-weighting collapsed the
noise level. Judged against the simulated truth of one such session."""

import numpy as np

from urdfcal.design import simulate
from urdfcal.fit import outliers
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot


def _short_ur5_session():
    """UR5, 2 points x 10 orientations tilted <= 25 deg, seed 1008 of ``accuracy.py --short``:
    Gaussian noise (0.1 mm touch, 20 urad encoders) with one genuine 4.2-sigma row."""
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(1008), points=2, orientations=10,
                                  max_tilt=np.deg2rad(25.0))
    return robot, s, s.dataset.with_distances(simulate.all_distances(s)[:1])


def test_short_clean_session_keeps_a_true_noise_level():
    robot, s, ds = _short_ur5_session()
    err = np.linalg.norm(s.truth.tips(robot, ds.angles) - s.points[ds.group], axis=1)
    assert np.sort(err)[-1] > 4 * 1e-4  # the case: one row beyond 4 noise levels, by chance
    result = calibrate(robot, ds)  # was refused: "p0 disagrees with p1 ... against a noise of 0.010 mm"
    assert not result.robust.reweighted
    assert 0.7e-4 < result.uncertainty.sigma < 1.4e-4
    actual = simulate.held_out_error(robot, result.model.tips, s.truth, np.random.default_rng(7))["rms"]
    assert actual <= result.quality.predicted_workspace_bound  # the bound is a bound again


def test_the_share_rule_is_what_keeps_it_plain():
    """The same session with the rule off chooses a t and re-weights (the former behaviour)."""
    robot, _, ds = _short_ur5_session()
    keep = outliers.MIN_RESIDUAL_SHARE
    try:
        outliers.MIN_RESIDUAL_SHARE = 0.0
        weighted = calibrate(robot, ds, cross_validate=False)
    finally:
        outliers.MIN_RESIDUAL_SHARE = keep
    assert weighted.robust.reweighted
    assert weighted.uncertainty.sigma < 0.5e-4  # the collapse the rule prevents
