"""Student-t weights (outliers.t_scale, t_log_likelihood, t_profile) against scipy's multivariate t."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, stats

from urdfcal.fit import outliers


def _t_scale_by_scipy(r, nu):
    """The t-scale maximising scipy's multivariate-t likelihood of residuals with norms r (N,)."""
    x = np.zeros((len(r), 3))
    x[:, 0] = r  # isotropic: only the norms matter

    def nll(log_s):
        return -stats.multivariate_t(np.zeros(3), np.exp(2 * log_s) * np.eye(3), df=nu).logpdf(x).sum()

    return float(np.exp(optimize.minimize_scalar(nll, bounds=(np.log(r.min() + 1e-12), np.log(r.max())),
                                                 method="bounded", options={"xatol": 1e-10}).x))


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


