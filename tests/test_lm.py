"""urdfcal.fit.lm against scipy.optimize.least_squares (MINPACK's LM) on the same problems, and the
scipy-free helpers of the calibration path against scipy."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.stats

from urdfcal.fit import lm
from urdfcal.fit.identify import pivoted_qr
from urdfcal.fit.outliers import chi2_3_isf, chi2_3_quantile


def rosenbrock(x):
    r = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])
    J = np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])
    return r, J


def _exponential_data(seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, 40)
    y = 2.5 * np.exp(-1.3 * t) + 0.5 + rng.normal(0.0, 0.02, t.shape)
    return t, y


def exponential(x, t, y):
    """y ≈ a·exp(−b t) + c: a residual that stays non-zero at the optimum."""
    a, b, c = x
    e = np.exp(-b * t)
    return a * e + c - y, np.column_stack([e, -a * t * e, np.ones_like(t)])


def _scipy(fun, x0):
    return scipy.optimize.least_squares(lambda x: fun(x)[0], x0, jac=lambda x: fun(x)[1], method="lm",
                                        xtol=1e-12, ftol=1e-12, gtol=1e-12)


def test_rosenbrock_reaches_the_minimum():
    res = lm.least_squares(rosenbrock, [-1.2, 1.0])
    assert res.success and res.status in (1, 2, 3)
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-8)
    assert res.cost < 1e-20
    np.testing.assert_allclose(res.fun, rosenbrock(res.x)[0])
    np.testing.assert_allclose(res.jac, rosenbrock(res.x)[1])


def test_non_zero_residual_matches_scipy():
    t, y = _exponential_data()
    fun = lambda x: exponential(x, t, y)
    ours = lm.least_squares(fun, [1.0, 0.5, 0.0], ftol=1e-12, xtol=1e-12, gtol=1e-12)
    ref = _scipy(fun, np.array([1.0, 0.5, 0.0]))
    assert ours.success
    np.testing.assert_allclose(ours.x, ref.x, rtol=1e-8)
    assert ours.cost == pytest.approx(ref.cost, rel=1e-12)
    assert ours.nfev <= ref.nfev + ref.njev


def test_default_tolerances_stop_at_the_scipy_optimum():
    """Default ftol: the remaining predicted decrease is below 1e-8 of the cost, so the cost agrees
    with the fully converged one to that order and the parameters to about its square root."""
    t, y = _exponential_data(1)
    fun = lambda x: exponential(x, t, y)
    ours = lm.least_squares(fun, [1.0, 0.5, 0.0])
    ref = _scipy(fun, np.array([1.0, 0.5, 0.0]))
    assert ours.status == 2
    assert ours.cost == pytest.approx(ref.cost, rel=1e-8)
    np.testing.assert_allclose(ours.x, ref.x, rtol=1e-3)


def test_invariant_to_variable_units():
    """The same problem with x in units 10⁴ times smaller gives the same solution and evaluations."""
    t, y = _exponential_data()
    scale = np.array([1e4, 1.0, 1e-4])

    def scaled(z):
        r, J = exponential(z / scale, t, y)
        return r, J / scale

    a = lm.least_squares(lambda x: exponential(x, t, y), [1.0, 0.5, 0.0])
    b = lm.least_squares(scaled, np.array([1.0, 0.5, 0.0]) * scale)
    np.testing.assert_allclose(b.x / scale, a.x, rtol=1e-9)
    assert a.nfev == b.nfev


def test_damping_recovers_from_a_bad_gauss_newton_step():
    """From far away the Gauss–Newton step overshoots: λ must rise, and the solve still converges."""
    t, y = _exponential_data()
    fun = lambda x: exponential(x, t, y)
    seen = []
    res = lm.least_squares(fun, [10.0, 8.0, -3.0], callback=lambda k, c: seen.append(c), max_nfev=200)
    ref = _scipy(fun, np.array([10.0, 8.0, -3.0]))
    assert res.success and res.cost == pytest.approx(ref.cost, rel=1e-7)
    assert res.nfev > res.iterations  # some trial steps were rejected
    assert all(b < a for a, b in itertools.pairwise(seen))  # accepted steps only lower the cost


def test_rank_deficient_jacobian():
    """r depends on x0 + x1 only: the minimum-norm step keeps the solve well defined."""
    def fun(x):
        s = x[0] + x[1]
        return np.array([s - 1.0, 2.0 * (s - 1.0)]), np.array([[1.0, 1.0], [2.0, 2.0]])

    res = lm.least_squares(fun, [3.0, 1.0])
    assert res.success and res.cost < 1e-25
    np.testing.assert_allclose(res.x, [1.5, -0.5], atol=1e-12)  # x0 moved along the row space only


def test_budget_and_first_evaluation():
    calls = []

    def fun(x):
        calls.append(x.copy())
        return rosenbrock(x)

    res = lm.least_squares(fun, [-1.2, 1.0], max_nfev=3)
    assert res.status == 0 and not res.success and res.nfev == 3 == len(calls)
    assert "maximum number" in res.message
    calls.clear()
    x0 = np.array([-1.2, 1.0])
    res = lm.least_squares(fun, x0, first=rosenbrock(x0))
    assert res.success and not any(np.array_equal(c, x0) for c in calls) and res.nfev == len(calls)


def test_pivoted_qr_matches_lapack():
    rng = np.random.default_rng(3)
    for M, P, rank in [(60, 12, 12), (300, 28, 21), (9, 14, 9)]:
        A = rng.normal(size=(M, rank)) @ rng.normal(size=(rank, P)) * np.logspace(0, -4, P)
        R, piv = pivoted_qr(A)
        _, R_ref, piv_ref = scipy.linalg.qr(A, mode="economic", pivoting=True)
        np.testing.assert_array_equal(piv[:rank], piv_ref[:rank])
        np.testing.assert_allclose(np.abs(np.diag(R))[:rank], np.abs(np.diag(R_ref))[:rank], rtol=1e-9)
        assert np.all(np.abs(np.diag(R))[rank:] < 1e-12 * abs(R[0, 0]))
        # A Π = Q R with orthonormal Q: equal Gram matrices
        np.testing.assert_allclose(R.T @ R, A[:, piv].T @ A[:, piv], atol=1e-10 * np.abs(A).max() ** 2)


@pytest.mark.parametrize("q", [1e-4, 0.05, 0.5, 0.9, 0.999])
def test_chi2_3_quantile_matches_scipy(q):
    assert chi2_3_quantile(q) == pytest.approx(scipy.stats.chi2.ppf(q, 3), rel=1e-9)


@pytest.mark.parametrize("p", [1e-3, 1e-7, 1e-12])
def test_chi2_3_tail_matches_scipy(p):
    assert chi2_3_isf(p) == pytest.approx(scipy.stats.chi2.isf(p, 3), rel=1e-12)


def test_calibrate_command_does_not_import_scipy(tmp_path):
    """Importing scipy costs 0.25–0.5 s here, more than calibrating a hand-recorded session; nor
    should the command load plotting or viewer packages."""
    from urdfcal.design import simulate
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import write_csv

    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(0))
    write_csv(tmp_path / "data.csv", s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    cmd = [sys.executable, "-X", "importtime", "-m", "urdfcal", "calibrate", "ur5", "--data",
           str(tmp_path / "data.csv"), "--distance", d.a, d.b, repr(d.metres), "--out", str(tmp_path / "cal.urdf")]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
    imported = {line.split("|")[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "urdfcal.fit.calibration" in imported and "pinocchio" in imported  # the trace is real
    heavy = sorted(m for m in imported if m.split(".")[0] in ("scipy", "matplotlib", "meshcat", "trimesh", "yourdfpy"))
    assert heavy == [], heavy
