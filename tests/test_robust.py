"""Robust weights for heavy-tailed touches (method notes §16), against independent ground truth:
the Student-t weight recomputed from the model's own tips with scipy's multivariate t, scipy's F
distribution and quadrature, a Monte Carlo spread, and simulated truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from urdfcal.design import simulate
from urdfcal.fit import outliers
from urdfcal.fit.calibration import Prior, calibrate
from urdfcal.model.robot import load_robot


def _held_out(robot, result, truth):
    m = result.model
    return simulate.held_out_error(robot, simulate.dh_tips(m.chain, m.params, m.tcp), truth, np.random.default_rng(7))["rms"]


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def test_constants_give_95_percent_gaussian_efficiency_in_3d():
    """(E[w + w'R/3])² / E[w²R²/3] over R ~ χ₃, by scipy quadrature (2.385 / 4.685 in 1-D)."""

    def efficiency(w, dw):
        f = stats.chi(3).pdf
        a = integrate.quad(lambda r: (w(r) + dw(r) * r / 3) * f(r), 0, np.inf)[0]
        b = integrate.quad(lambda r: w(r) ** 2 * r**2 / 3 * f(r), 0, np.inf)[0]
        return a * a / b

    c = outliers.CAUCHY_C
    cauchy = efficiency(lambda r: 1 / (1 + (r / c) ** 2), lambda r: -2 * r / c**2 / (1 + (r / c) ** 2) ** 2)
    assert cauchy == pytest.approx(0.95, abs=2e-4)
    t = outliers.TUKEY_C
    assert efficiency(lambda r: (1 - (r / t) ** 2) ** 2 * (r < t),
                      lambda r: -4 * r / t**2 * (1 - (r / t) ** 2) * (r < t)) == pytest.approx(0.95, abs=2e-4)


@pytest.mark.parametrize("nu", [3.0, 4.0, 5.0])
def test_student_t_norm_tail_matches_scipy(nu):
    for x in (0.5, 2.0, 7.0, 30.0):
        assert outliers.t3_norm_survival(x, nu) == pytest.approx(stats.f(3, nu).sf(x * x / 3), rel=1e-6)
    p = 0.01 / 48
    assert outliers.t3_norm_isf(p, nu) == pytest.approx(np.sqrt(3 * stats.f(3, nu).isf(p)), rel=1e-6)


def _t_scale_by_scipy(r, nu):
    """The t-scale maximising scipy's multivariate-t likelihood of residuals with norms r (N,)."""
    x = np.zeros((len(r), 3))
    x[:, 0] = r  # isotropic: only the norms matter

    def nll(log_s):
        return -stats.multivariate_t(np.zeros(3), np.exp(2 * log_s) * np.eye(3), df=nu).logpdf(x).sum()

    return float(np.exp(optimize.minimize_scalar(nll, bounds=(np.log(r.min() + 1e-12), np.log(r.max())),
                                                 method="bounded", options={"xatol": 1e-10}).x))


def test_fitted_weights_are_the_student_t_weights_of_the_fitted_residuals(panda):
    """At convergence each row's weight is 1/(1 + r²/(ν s²)) of its own distance r to its point's
    weighted mean, recomputed here from the calibrated model's tips, s maximising scipy's
    multivariate-t likelihood at the chosen ν."""
    s = simulate.simulate_session(panda, np.random.default_rng(2003), noise_df=3.0)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(panda, ds, prior=Prior(enabled=False))
    rw = result.robust
    assert rw.reweighted and rw.loss == "t" and 1.0 <= rw.c**2 <= 10.0
    x = result.model.tips(ds.angles)
    w = rw.weights
    means = np.array([np.sum(w[ds.group == g, None] * x[ds.group == g], axis=0) / w[ds.group == g].sum()
                      for g in range(ds.n_points)])
    r = np.linalg.norm(x - means[ds.group], axis=1)
    nu = rw.c**2
    scale = _t_scale_by_scipy(r, nu)
    assert rw.scale == pytest.approx(scale, rel=2e-3)
    expected = np.where(r > outliers.MIN_THRESHOLD, 1 / (1 + r**2 / (nu * scale**2)), 1.0)  # rows at 10 um keep 1
    np.testing.assert_allclose(w, expected, atol=2e-3)
    assert w.min() < 0.2  # the tail was really down-weighted


@pytest.mark.parametrize("nu", [3.0, 4.0, 8.0])
def test_t_scale_and_likelihood_match_scipy(nu):
    rng = np.random.default_rng(1)
    x = 2e-4 * rng.normal(size=(60, 3)) / np.sqrt(rng.chisquare(nu, size=(60, 1)) / nu)
    r = np.linalg.norm(x, axis=1)
    assert outliers.t_scale(r, nu) == pytest.approx(_t_scale_by_scipy(r, nu), rel=1e-5)
    s = 1.7e-4
    expected = stats.multivariate_t(np.zeros(3), s * s * np.eye(3), df=nu).logpdf(x).sum()
    assert outliers.t_log_likelihood(r, s, nu) == pytest.approx(expected, rel=1e-9)
    assert outliers.t_log_likelihood(r, s, np.inf) == pytest.approx(stats.norm(0, s).logpdf(x).sum(), rel=1e-9)


def test_t_profile_finds_the_degrees_of_freedom():
    """4000 rows of ν = 4 touches: ν within the grid's neighbours of 4 and the scale within 3 %;
    Gaussian rows: ν = inf (or ≥ 30) and the scale their standard deviation."""
    rng = np.random.default_rng(2)
    z = 1e-4 * rng.normal(size=(4000, 3))
    nu, s = outliers.t_profile(np.linalg.norm(z / np.sqrt(rng.chisquare(4.0, size=(4000, 1)) / 4.0), axis=1))
    assert nu in (3.5, 4.0, 5.0) and s == pytest.approx(1e-4, rel=0.03)
    nu, s = outliers.t_profile(np.linalg.norm(z, axis=1))
    assert nu >= 30 and s == pytest.approx(1e-4, rel=0.03)


@pytest.mark.parametrize("nu", [3.0, None])
def test_effective_dof_gives_the_monte_carlo_spread_of_a_robust_mean(nu):
    """A 3-D location from 48 rows of Student-t (ν = 3) or Gaussian noise: the Cauchy IRLS mean's
    variance predicted as σ_eff² / Σw per axis (σ_eff² = Σw r² / effective dof) against its spread
    over 2000 draws. On Gaussian rows the plain count (3N − 3) would understate it by ~19 %."""
    rng = np.random.default_rng(0)
    n, draws = 48, 2000
    x = rng.normal(size=(draws, n, 3))
    if nu is not None:
        x = x / np.sqrt(rng.chisquare(nu, size=(draws, n, 1)) / nu)
    mu = np.median(x, axis=1)
    for _ in range(30):
        r = np.linalg.norm(x - mu[:, None], axis=2)
        w = np.array([outliers.cauchy_weights(rk, outliers.robust_sigma(rk)) for rk in r])
        mu = np.sum(w[:, :, None] * x, axis=1) / w.sum(axis=1)[:, None]
    r = np.linalg.norm(x - mu[:, None], axis=2)
    dof = np.array([outliers.effective_dof("cauchy", wk, rk, outliers.robust_sigma(rk), 3 * n - 3) for wk, rk in zip(w, r)])
    pred = np.sum(w * r**2, axis=1) / dof / w.sum(axis=1)
    naive = np.sum(w * r**2, axis=1) / (3 * n - 3) / w.sum(axis=1)
    actual = np.var(mu, axis=0).mean()
    assert np.mean(pred) == pytest.approx(actual, rel=0.06)
    if nu is None:
        assert np.mean(naive) < 0.88 * actual
    assert outliers.effective_dof("cauchy", np.ones(n), r[0], 1.0, 3 * n - 3) == 3 * n - 3


def test_heavy_tailed_sessions_beat_the_plain_fit_and_near_the_oracle():
    """UR5, Student-t ν = 3 touches, 4 seeds: urdfcal better than least squares on all rows (0.82x
    measured; 0.87x with the former gated Cauchy weights) and within 1.38x of the fit told which
    rows had a tip error above 0.3 mm (1.35x measured here, 1.41x before; scripts/heavy_tails.py:
    1.33x over 8 other seeds)."""
    robot = load_robot("ur5")
    ours, oracle, plain = [], [], []
    for seed in (2000, 2001, 2002, 2003):
        s = simulate.simulate_session(robot, np.random.default_rng(seed), noise_df=3.0)
        ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
        error = np.linalg.norm(s.truth.tips(robot, ds.angles) - s.points[ds.group], axis=1)
        ours.append(_held_out(robot, calibrate(robot, ds), s.truth))
        oracle.append(_held_out(robot, calibrate(robot, ds.subset(error <= 3e-4)), s.truth))
        plain.append(_held_out(robot, calibrate(robot, ds, reject_outliers=False), s.truth))
    assert np.mean(ours) <= 0.85 * np.mean(plain)
    assert np.mean(ours) <= 1.38 * np.mean(oracle)


def test_five_mm_mistouch_is_still_named_among_heavy_tailed_rows(panda):
    s = simulate.simulate_session(panda, np.random.default_rng(2001), noise_df=4.0, mistouches=2)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(panda, ds)
    named = {r.line: r for r in result.rejections}
    assert set(ds.lines[s.mistouched].tolist()) <= set(named)
    for line in ds.lines[s.mistouched]:
        assert named[line].stage == "fit" and "mis-touch" in named[line].reason and named[line].distance > 4e-3
    assert len(named) <= 3  # heavy-tailed rows are weighted, not amputated
    report = result.report()
    assert report["robust"]["gross_limit_mm"] < 5.0
    assert {r["line"] for r in report["rejections"]} == set(result.outliers)


@pytest.mark.parametrize("name, seed", [("ur5", 3000), ("panda", 3001), ("panda", 3002), ("ur5", 3003)])
def test_clean_gaussian_sessions_are_left_alone_by_the_likelihood(name, seed):
    """Gaussian touches: the Student-t likelihood does not beat the Gaussian's by ½ ln N, so the
    fit is exactly the plain one (with Akaike's 1 instead of ½ ln N, and an earlier noise-level
    count, ur5 seed 3000 chose a t and came out 1.08x the plain fit held out)."""
    robot = load_robot(name)
    s = simulate.simulate_session(robot, np.random.default_rng(seed))
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(robot, ds)
    plain = calibrate(robot, ds, reject_outliers=False)
    assert result.outliers == []
    assert not result.robust.reweighted and result.report()["robust"]["weights"] == []
    assert _held_out(robot, result, s.truth) == pytest.approx(_held_out(robot, plain, s.truth), rel=1e-6)
    assert result.uncertainty.sigma == pytest.approx(plain.uncertainty.sigma, rel=1e-9)


def test_report_and_summary_list_the_down_weighted_rows(panda):
    s = simulate.simulate_session(panda, np.random.default_rng(2003), noise_df=3.0)
    result = calibrate(panda, s.dataset.with_distances(simulate.all_distances(s)[:1]))
    report = result.report()
    rows = report["robust"]["weights"]
    assert len(rows) == result.dataset.n_samples
    assert [r["line"] for r in rows] == result.dataset.lines.tolist()
    np.testing.assert_allclose([r["weight"] for r in rows], result.robust.weights)
    low = [r for r in rows if r["weight"] < 0.5]
    assert report["robust"]["down_weighted"] == len(low) > 0
    text = result.summary()
    assert f"{len(low)} of {len(rows)} rows below 0.5" in text
    worst = min(rows, key=lambda r: r["weight"])
    assert f"line {worst['line']}: weight {worst['weight']:.3f}" in text


def test_noise_df_is_checked(panda):
    from urdfcal.errors import CalibrationError

    with pytest.raises(CalibrationError, match="noise_df"):
        simulate.simulate_session(panda, np.random.default_rng(0), noise_df=0.0)


def test_depth_score_of_isotropic_rows_is_standard_normal():
    """The depth test's null: for rows in random directions (noise, mis-touches) cos² with a fixed
    axis is Beta(1/2, 1) (scipy: mean 1/3, variance 4/45), so z over k rows has mean 0 and
    standard deviation 1 (Monte Carlo, 4000 sets of 20 rows), and the one-sided limit is rarely
    passed."""
    assert stats.beta(0.5, 1.0).mean() == pytest.approx(1.0 / 3.0)
    assert stats.beta(0.5, 1.0).var() == pytest.approx(4.0 / 45.0)
    rng = np.random.default_rng(5)
    axes = np.tile([0.0, 0.0, 1.0], (20, 1))
    def rows():  # multivariate Student-t (ν = 3): a Gaussian row over one √(χ²/ν) per row, isotropic
        return rng.standard_normal((20, 3)) / np.sqrt(rng.chisquare(3.0, (20, 1)) / 3.0)

    z = np.array([outliers.depth_structure(rows(), axes, np.zeros(20)).z for _ in range(4000)])
    assert abs(z.mean()) < 0.05 and z.std() == pytest.approx(1.0, abs=0.05)
    assert np.mean(z > outliers.DEPTH_Z) < 0.004  # α = 0.001 nominal; the Beta's skew adds a little


def test_depth_error_on_both_sides_is_found_and_lifted_balls_are_not():
    """Rows far out along their approach axis into and out of the socket are a shared depth error;
    the same rows all outward are balls lifted out of their sockets (mis-touches)."""
    rng = np.random.default_rng(6)
    axes = np.tile([0.0, 0.0, 1.0], (24, 1))
    along = rng.normal(scale=0.1, size=(24, 3)) + np.outer(rng.choice([-1.0, 1.0], 24) * 0.8, [0, 0, 1])
    both = outliers.depth_structure(along, axes, np.zeros(24))
    assert both.found and both.z > 6 and 0.25 < both.inward < 0.75
    lifted = along.copy()
    lifted[:, 2] = np.abs(lifted[:, 2])
    assert not outliers.depth_structure(lifted, axes, np.zeros(24)).found
    assert not outliers.depth_structure(along[:4], axes[:4], np.zeros(4)).found  # too few rows
    weights = np.where(np.arange(24) < 20, 1.0, 0.0)  # only the down-weighted rows count
    assert outliers.depth_structure(along, axes, weights).rows == 4


def test_approach_axes_point_from_the_tip_back_to_the_tool_frame():
    """Per point, the mean unit direction tip → tool origin (two points, hand-made rows)."""
    tips = np.zeros((4, 3))
    origins = np.array([[0.0, 0.0, 0.2], [0.1, 0.0, 0.1732], [0.0, 0.3, 0.0], [0.0, 0.2, 0.0]])
    axes = outliers.approach_axes(origins, tips, np.array([0, 0, 1, 1]), 2)
    expected = np.array([0.5, 0.0, 1.0 + 0.866]) / np.linalg.norm([0.5, 0.0, 1.866])
    np.testing.assert_allclose(axes[:2], [expected, expected], atol=1e-4)
    np.testing.assert_allclose(axes[2:], [[0, 1, 0], [0, 1, 0]], atol=1e-12)
