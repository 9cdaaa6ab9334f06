"""End-to-end calibration against simulated truth."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import BUNDLED

from urdfcal.design import simulate
from urdfcal.errors import CalibrationError
from urdfcal.fit.calibration import Prior, calibrate
from urdfcal.fit.identify import REASON_SCALE
from urdfcal.model import dh
from urdfcal.model.robot import load_robot

ARMS = ["ur5", "panda", "kinova", "z1", "bravo7_no_ee"]


def _session(robot, seed, distances=1, **kw):
    s = simulate.simulate_session(robot, np.random.default_rng(seed), **kw)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:distances])
    return s


def _held_out(robot, result, truth, params=None, tcp=None, similarity=False):
    params = result.model.params if params is None else params
    tcp = result.model.tcp if tcp is None else tcp
    tips = simulate.dh_tips(result.model.chain, params, tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(99), 400, similarity)["rms"]


@pytest.mark.parametrize("name", BUNDLED)
def test_identified_counts(name):
    robot = load_robot(name)
    n = robot.n_joints
    s = _session(robot, 0, points=3, orientations=8)
    with_distance = calibrate(robot, s.dataset)
    s.dataset = s.dataset.with_distances([])
    without = calibrate(robot, s.dataset)
    assert len(with_distance.selection.identified) == 4 * n - 3
    assert len(without.selection.identified) == 4 * n - 4
    # never identified: the base gauge (θ1, d1); the last link is carried by the TCP
    names = with_distance.identified_names
    first, last = robot.joint_names[0], robot.joint_names[-1]
    assert f"{first}.theta" not in names and f"{first}.d" not in names
    assert not any(nm.startswith(last + ".") for nm in names)
    assert {"tcp.x", "tcp.y", "tcp.z"} <= set(names)


@pytest.mark.parametrize("name", ARMS)
def test_end_to_end_against_truth(name):
    robot = load_robot(name)
    s = _session(robot, 1)
    result = calibrate(robot, s.dataset)
    assert result.solve.converged
    nominal = _held_out(robot, result, s.truth, result.model.chain.params, result.model.tcp_nominal)
    calibrated = _held_out(robot, result, s.truth)
    assert calibrated < nominal / 3
    assert result.scatter.criterion_after < result.scatter.criterion_before / 10
    # the fit from nominal reaches the same optimum as one started from the truth
    start = simulate.truth_parameters(robot, s.truth, np.random.default_rng(7))
    from_truth = calibrate(robot, s.dataset, start=start)
    assert calibrated == pytest.approx(_held_out(robot, from_truth, s.truth), rel=0.01)
    ml = calibrate(robot, s.dataset, prior=Prior(enabled=False))
    ml_truth = calibrate(robot, s.dataset, prior=Prior(enabled=False), start=start)
    assert _held_out(robot, ml, s.truth) == pytest.approx(_held_out(robot, ml_truth, s.truth), rel=0.01)
    assert result.uncertainty.predicted_tip_rms > 0 and np.all(result.uncertainty.std[result.selection.identified] > 0)


@pytest.mark.parametrize("name", ["ur5", "panda", "xarm7", "talos_arm"])
def test_noise_free_is_exact(name):
    robot = load_robot(name)
    s = _session(robot, 2, touch_sigma=0.0, encoder_sigma=0.0)
    result = calibrate(robot, s.dataset)
    assert _held_out(robot, result, s.truth) <= 1e-6
    assert result.scatter.rms_after.max() <= 1e-9 and result.uncertainty.sigma <= 1e-9


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_converges_from_large_errors(name, monkeypatch):
    """5 mm lengths, 0.5° twists, 2° joint offsets, and a TCP start 5 cm off."""
    monkeypatch.setattr(simulate, "ERROR_OFFSET", np.deg2rad(2.0) / 5.0)
    robot = load_robot(name)
    s = _session(robot, 3, touch_sigma=0.0, encoder_sigma=0.0, error_scale=5.0)
    chain = dh.chain_from_robot(robot)
    tcp_start = s.truth.tcp + np.array([0.05, 0.0, 0.0])
    result = calibrate(robot, s.dataset, start=(chain.params, tcp_start))
    assert _held_out(robot, result, s.truth, chain.params, result.model.tcp_nominal) > 5e-3  # really far off
    assert _held_out(robot, result, s.truth) <= 1e-6
    # progress is reported at accepted points only: within a stage the cost never rises
    for stage in {h[0] for h in result.solve.history}:
        costs = [c for st, _, c in result.solve.history if st == stage]
        assert all(b <= a for a, b in itertools.pairwise(costs)), (stage, costs)
    assert result.solve.history[-1][1] <= result.solve.passes  # a last, rejected trial still counts as a pass


def test_without_distance_the_scale_is_held():
    """The fit holds the longest length (UR5's a2) for the scale; the result then takes its scale
    from all the nominal lengths (a scale no pivot residual can see), and says so."""
    robot = load_robot("ur5")
    s = _session(robot, 4, distances=0)
    result = calibrate(robot, s.dataset)
    held = [i for i, why in result.selection.fixed.items() if why == REASON_SCALE]
    assert len(held) == 1
    i = held[0]
    nominal = result.model.chain.params.ravel()[i]
    assert abs(nominal) == pytest.approx(0.425)  # UR5's a2
    assert "elbow" not in result.selection.scale and "0.425" in result.selection.scale
    # the calibrated lengths have the nominal lengths' scale: sum L'L / sum L^2 = 1 over the fitted lengths
    idx = [j for j in list(result.selection.identified) + held if j < 5 * robot.n_joints and j % 5 in (dh.D, dh.A)]
    fitted, nom = result.model.params.ravel()[idx], result.model.chain.params.ravel()[idx]
    assert float(fitted @ nom / (nom @ nom)) == pytest.approx(1.0, abs=1e-12)
    assert any("no known distance" in note for note in result.quality.notes)
    lengths = lambda P: np.abs(P[:, [dh.D, dh.A]]).sum()  # noqa: E731
    assert lengths(result.model.params) == pytest.approx(lengths(result.model.chain.params), rel=0.01)
    nominal_err = _held_out(robot, result, s.truth, result.model.chain.params, result.model.tcp_nominal, similarity=True)
    assert _held_out(robot, result, s.truth, similarity=True) < nominal_err / 3
    assert np.isfinite(_held_out(robot, result, s.truth)) and _held_out(robot, result, s.truth) < 5e-3


def test_short_sessions_never_worse_than_nominal():
    """2 points × 10 orientations, tilts ≤ 25°: MAP stays below nominal, ≤1.25× a truth-started MAP."""
    robot = load_robot("ur5")
    ratios, rows = [], []
    for seed in range(3):
        s = _session(robot, 10 + seed, points=2, orientations=10, max_tilt=np.deg2rad(25))
        result = calibrate(robot, s.dataset)
        start = simulate.truth_parameters(robot, s.truth, np.random.default_rng(seed))
        from_truth = calibrate(robot, s.dataset, start=start)
        nominal = _held_out(robot, result, s.truth, result.model.chain.params, result.model.tcp_nominal)
        ours = _held_out(robot, result, s.truth)
        rows.append((nominal, ours))
        ratios.append(ours / _held_out(robot, from_truth, s.truth))
        assert result.uncertainty.damped  # weak directions were reported
    nominal, ours = np.array(rows).T
    assert np.all(ours < nominal)
    assert np.mean(ratios) <= 1.25


def test_same_orientation_refused_with_advice():
    robot = load_robot("ur5")
    s = _session(robot, 5, points=2, orientations=4, max_tilt=0.0, max_spin=0.0)
    with pytest.raises(CalibrationError, match="cannot be determined.*tilted"):
        calibrate(robot, s.dataset)


def test_too_few_samples_refused():
    robot = load_robot("panda")
    s = _session(robot, 6, points=2, orientations=4)
    with pytest.raises(CalibrationError, match="fewer than the 25 identifiable parameters"):
        calibrate(robot, s.dataset)


def test_prismatic_continuous_and_skewed_axes_chain(synthetic_urdf):
    """A chain with x/y/−z, skewed, prismatic and continuous joints is recovered exactly."""
    robot = load_robot(str(synthetic_urdf), tool_frame="flange")
    s = _session(robot, 0, touch_sigma=0.0, encoder_sigma=0.0)
    result = calibrate(robot, s.dataset)
    nominal = _held_out(robot, result, s.truth, result.model.chain.params, result.model.tcp_nominal)
    assert nominal > 1e-3 and _held_out(robot, result, s.truth) < 1e-9
    # the prismatic joint's axis position is unobservable: fewer than the all-revolute 4n − 3
    assert len(result.selection.identified) < 4 * robot.n_joints - 3


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_map_optimum_matches_scipy(name):
    """urdfcal's LM reaches the minimum scipy's MINPACK LM finds for the same MAP objective."""
    import scipy.optimize

    from urdfcal.fit import checks
    from urdfcal.fit.calibration import PriorModel, _Setup
    from urdfcal.fit.objective import PassCounter
    from urdfcal.fit.tolerances import whitening

    robot = load_robot(name)
    s = _session(robot, 8)
    result = calibrate(robot, s.dataset, reject_outliers=False)
    chain = result.model.chain
    setup = _Setup.prepare(robot, chain, s.dataset, PriorModel.of(robot, chain, Prior()), None)
    tau = np.array([result.quality.prior_scale[f] for f in checks.FAMILIES])
    # the MAP objective written out: data rows plus σ̂·L⁻¹ u_k, L Lᵀ = Σ_SS(τ) (solver units)
    W, _ = whitening(np.einsum("f,fij->ij", tau**2, setup.prior_blocks()))
    data = setup.objective(PassCounter(), "fit")
    k, sig = setup.kinematic, result.uncertainty.sigma

    def residuals(u):
        r, J = data.data_rows(u)
        Jp = np.zeros((len(k), len(u)))
        Jp[:, k] = sig * W
        return np.concatenate([r, sig * W @ u[k]]), np.vstack([J, Jp])

    ref = scipy.optimize.least_squares(lambda u: residuals(u)[0], setup.u0, jac=lambda u: residuals(u)[1],
                                       method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    assert ref.success
    std_u = result.uncertainty.std[setup.cols] / setup.scales  # posterior standard deviations in solver units
    assert np.max(np.abs(result.solve.x - ref.x) / std_u) < 1e-4
    assert result.solve.cost == pytest.approx(ref.cost, rel=1e-10)
