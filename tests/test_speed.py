"""The speed work changes no result: what each shortcut replaces, checked against independent truth."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.fit import calibration
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.cost import ChainKinematics, PivotProblem
from urdfcal.model import dh
from urdfcal.model.robot import load_robot
from urdfcal.model.urdf_writer import _NOT_XML_CHAR
from urdfcal.session.data import Dataset


def test_a_calibration_imports_no_numpy_ma():
    """np.unique (via setdiff1d) and np.median import numpy.ma (~25 ms of a calibrate process)."""
    code = ("import sys, numpy as np\n"
            "from urdfcal.design import simulate\n"
            "from urdfcal.fit.calibration import calibrate\n"
            "from urdfcal.model.robot import load_robot\n"
            "robot = load_robot('ur5')\n"
            "s = simulate.simulate_session(robot, np.random.default_rng(0))\n"
            "r = calibrate(robot, s.dataset)\n"
            "r.report(); r.summary()\n"
            "print(r.quality.verdict().split(':')[0], 'numpy.ma' in sys.modules, 'zipfile' in sys.modules,\n"
            "      'numpy.polynomial' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    assert out[0] in ("GOOD", "WEAK") and out[1:] == ["False", "False", "False"]


def test_gauss_legendre_rule_matches_numpys():
    """The gross limit's quadrature (Golub-Welsch, to spare numpy.polynomial's import) against
    numpy's leggauss, and integrating a degree-127 polynomial exactly."""
    from urdfcal.fit import outliers

    nodes, weights = outliers._gauss_legendre()
    ref_nodes, ref_weights = np.polynomial.legendre.leggauss(64)
    assert np.max(np.abs(nodes - ref_nodes)) < 1e-13 and np.max(np.abs(weights - ref_weights)) < 1e-13
    assert abs(weights @ nodes**126 - 2.0 / 127.0) < 1e-13


def test_not_xml_char_is_the_complement_of_the_xml_char_production():
    """XML 1.0 §2.2: Char ::= #x9 | #xA | #xD | [#x20-#xD7FF] | [#xE000-#xFFFD] | [#x10000-#x10FFFF]."""
    code = np.arange(sys.maxunicode + 1)
    allowed = np.isin(code, [0x9, 0xA, 0xD]) | ((code >= 0x20) & (code <= 0xD7FF)) | \
        ((code >= 0xE000) & (code <= 0xFFFD)) | (code >= 0x10000)
    text = "".join(map(chr, range(sys.maxunicode + 1)))
    found = np.array([ord(c) for c in _NOT_XML_CHAR.findall(text)])
    assert np.array_equal(found, code[~allowed])


def test_jacobian_of_prismatic_and_skewed_axes_matches_central_differences(synthetic_urdf):
    """The batched placement twists on a chain with x, y, −z, skewed, prismatic and continuous
    joints (the bundled arms have no prismatic joint): ∂tip/∂φ against central differences."""
    robot = load_robot(str(synthetic_urdf), tool_frame="flange")
    chain = dh.chain_from_robot(robot)
    assert chain.prismatic.any()
    rng = np.random.default_rng(3)
    angles = robot.spread_angles(7)
    params = chain.params + rng.normal(0.0, 0.01, chain.params.shape) * chain.structural_mask()
    tcp = np.array([0.02, -0.01, 0.13])
    kin = ChainKinematics(robot, chain, angles)
    _, J = kin.tips(params, tcp)
    phi = np.concatenate([params.ravel(), tcp])
    h = 1e-6
    for c in range(len(phi)):
        up, down = phi.copy(), phi.copy()
        up[c] += h
        down[c] -= h
        x_up = ChainKinematics(robot, chain, angles).tips(up[:-3].reshape(-1, 5), up[-3:], jacobian=False)[0]
        x_down = ChainKinematics(robot, chain, angles).tips(down[:-3].reshape(-1, 5), down[-3:], jacobian=False)[0]
        np.testing.assert_allclose(J[:, :, c], (x_up - x_down) / (2 * h), atol=2e-8)


def _streamed(ds: Dataset, repeats: int, rng: np.random.Generator) -> Dataset:
    """Each pose held for ``repeats`` encoder reads (20 µrad noise each), as a streaming arm gives."""
    angles = np.repeat(ds.angles, repeats, axis=0) + rng.normal(0.0, 20e-6, (repeats * ds.n_samples, ds.angles.shape[1]))
    return Dataset.from_arrays(angles, list(np.repeat(np.array(ds.labels)[ds.group], repeats)), ds.distances)


@pytest.fixture(scope="module")
def ur5_arm():
    return load_robot("ur5")


def test_a_large_session_is_cross_validated_on_a_spread_subset(ur5_arm):
    """Above CROSSVAL_SAMPLES rows the leave-one-point-out test runs on a spread subset: a clean
    streamed session still agrees, and a point touched with a tool 5 mm off is still named and
    dropped by the cross-validation alone (row rejection off), as in a 4 x 12 session."""
    rng = np.random.default_rng(5)
    good = simulate.simulate_session(ur5_arm, rng, points=3, orientations=12)
    d = rng.normal(size=3)
    other = simulate.TrueRobot(good.truth.model, good.truth.tcp + 0.005 * d / np.linalg.norm(d), good.truth.errors)
    odd = simulate.simulate_session(ur5_arm, rng, points=1, orientations=12, truth=other)
    labels = [good.dataset.labels[g] for g in good.dataset.group] + ["p3"] * 12
    mixed = Dataset.from_arrays(np.vstack([good.dataset.angles, odd.dataset.angles]), labels,
                                simulate.all_distances(good)[:1])
    repeats = calibration.CROSSVAL_SAMPLES // good.dataset.n_samples + 10  # 2,300+ rows
    clean = _streamed(good.dataset.with_distances(simulate.all_distances(good)[:1]), repeats, rng)
    r = calibrate(ur5_arm, clean, reject_outliers=False)
    assert clean.n_samples > calibration.CROSSVAL_SAMPLES
    assert r.dataset.n_points == 3 and r.quality.crossval is not None and r.quality.crossval.agrees
    assert sum(t.samples for t in r.quality.crossval.points) <= calibration.CROSSVAL_SAMPLES + 3
    bad = _streamed(mixed, repeats, rng)
    r = calibrate(ur5_arm, bad, reject_outliers=False)
    assert "p3" not in r.dataset.labels and r.dataset.n_points == 3
    assert any(n.startswith("point p3 disagrees with p0, p1, p2") for n in r.quality.notes)


def test_crossval_subset_keeps_the_objective_and_scales_the_dof(ur5_arm):
    """The subset problem: the same prior, weights and solution, rows spread within each point,
    its degrees of freedom 3 per row fewer (unit weights) and residuals as a fresh problem gives."""
    s = simulate.simulate_session(ur5_arm, np.random.default_rng(2))
    ds = _streamed(s.dataset.with_distances(simulate.all_distances(s)[:1]), 60, np.random.default_rng(2))
    captured = {}
    original = calibration._crossval_problem

    def spy(setup, robot, objective, final, m):
        out = original(setup, robot, objective, final, m)
        captured.update(setup=setup, objective=objective, final=final, m=m, out=out)
        return out

    calibration._crossval_problem = spy
    try:
        calibrate(ur5_arm, ds, reject_outliers=False)
    finally:
        calibration._crossval_problem = original
    setup, final, (trial, (r, J), dof) = captured["setup"], captured["final"], captured["out"]
    rows = calibration._spread_subset(setup.dataset, calibration.CROSSVAL_SAMPLES)
    sub = setup.dataset.subset(rows)
    assert len(trial.problem.group) == len(rows) <= calibration.CROSSVAL_SAMPLES + 3
    assert np.array_equal(np.bincount(sub.group), np.full(4, len(rows) // 4))  # spread evenly within each point
    assert dof == pytest.approx(setup.dof - captured["m"] - 3 * (ds.n_samples - len(rows)), rel=1e-12)
    assert trial.prior_matrix is captured["objective"].prior_matrix and np.array_equal(trial.columns, setup.cols)
    # its first residuals are the subset's own at the solution: tips of its rows, centred on its means
    x, _ = ChainKinematics(ur5_arm, setup.chain, sub.angles).tips(*trial.split(final.x), jacobian=False)
    r_fresh, _ = PivotProblem.from_dataset(sub).residuals(x)
    np.testing.assert_allclose(r[: len(r_fresh)], r_fresh, rtol=0, atol=1e-15)
    assert J.shape == (len(r), len(final.x))




def _session(robot, seed=0, pairs=1):
    s = simulate.simulate_session(robot, np.random.default_rng(seed))
    return s.dataset.with_distances(simulate.all_distances(s)[:pairs])


def _same_result(a, b) -> None:
    """Two calibrations agree to the last bit: the model, uncertainty, scatter, verdict and notes."""
    assert np.array_equal(a.model.params, b.model.params) and np.array_equal(a.model.tcp, b.model.tcp)
    assert np.array_equal(a.uncertainty.std, b.uncertainty.std) and a.uncertainty.sigma == b.uncertainty.sigma
    assert a.scatter.criterion_after == b.scatter.criterion_after
    assert a.quality.predicted_workspace_bound == b.quality.predicted_workspace_bound
    assert a.quality.nominal_workspace_rms == b.quality.nominal_workspace_rms
    assert a.quality.verdict() == b.quality.verdict() and a.quality.notes == b.quality.notes
    assert a.solve.history == b.solve.history


def test_what_calibrate_keeps_of_an_arm_gives_the_fresh_results(ur5_arm):
    """A second calibration of the same Robot object (its chain, prior model, structural count
    and nominal workspace pass kept) gives bit for bit what a freshly loaded robot gives, with and
    without a known distance and with another prior; a robot changed in place (a joint origin
    moved) is calibrated afresh: as a freshly loaded robot changed the same way."""
    import pinocchio as pin

    from urdfcal.fit.calibration import Prior

    robot = load_robot("ur5")
    for ds, prior in ((_session(robot, 0), Prior()), (_session(robot, 1, pairs=0), Prior()),
                      (_session(robot, 0), Prior(xyz=2e-3))):
        kept = calibrate(robot, ds, prior=prior)
        _same_result(kept, calibrate(robot, ds, prior=prior))
        _same_result(kept, calibrate(load_robot("ur5"), ds, prior=prior))
    ds = _session(robot, 0)
    moved = pin.SE3(np.eye(3), np.array([0.0, 0.002, 0.0]))
    jid = robot.joint_ids[2]
    before = calibrate(robot, ds)
    robot.model.jointPlacements[jid] = robot.model.jointPlacements[jid] * moved
    fresh = load_robot("ur5")
    fresh.model.jointPlacements[jid] = fresh.model.jointPlacements[jid] * moved
    after = calibrate(robot, ds)
    _same_result(after, calibrate(fresh, ds))
    assert not np.array_equal(after.model.chain.params, before.model.chain.params)


def test_shared_kinematics_match_their_own(ur5_arm):
    """ChainKinematics.with_angles (the model shared) and .rows (caches seeded with those rows)
    give the tips and Jacobians a ChainKinematics of those samples computes itself, also after
    the original has moved to other parameters; a Jacobian asked with a column twice (a
    compliance's θ) has that column twice, as the full Jacobian sliced."""
    chain = dh.chain_from_robot(ur5_arm)
    rng = np.random.default_rng(4)
    angles, other = ur5_arm.spread_angles(30), ur5_arm.spread_angles(7) + 0.1
    params = chain.params + rng.normal(0.0, 1e-3, chain.params.shape) * chain.structural_mask()
    tcp = np.array([0.02, -0.01, 0.1])
    kin = ChainKinematics(ur5_arm, chain, angles)
    x_own, J_own = ChainKinematics(ur5_arm, chain, other).tips(params, tcp)
    kin.tips(chain.params, tcp)  # the shared model now holds other placements
    x, J = kin.with_angles(other).tips(params, tcp)
    assert np.array_equal(x, x_own) and np.array_equal(J, J_own)
    kin.tool_poses(params, keep_jacobian=True)
    rows = np.array([0, 3, 4, 17, 29])
    part = kin.rows(rows)
    x_rows, J_rows = ChainKinematics(ur5_arm, chain, angles[rows]).tips(params, tcp)
    x, J = part.tips(params, tcp)
    assert np.array_equal(x, x_rows) and np.array_equal(J, J_rows)
    columns = np.array([2, 7, 5 * 5 + 2, 7, 31, 0])
    _, J_full = ChainKinematics(ur5_arm, chain, angles).tips(params, tcp)
    _, J_cols = ChainKinematics(ur5_arm, chain, angles).tips(params, tcp, columns=columns)
    assert np.array_equal(J_cols, J_full[:, :, columns])


def test_a_solve_that_stops_when_spent_ends_at_the_same_point():
    """lm.least_squares(stop_when_spent=True) returns the point, residuals and Jacobian of the
    solve that goes on to its status (a Rosenbrock-like problem and a linear one), only sooner."""
    from urdfcal.fit import lm

    def rosen(x):
        r = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0], 0.3 * x[2] ** 2 + x[2] - 0.5])
        J = np.array([[-20.0 * x[0], 10.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.6 * x[2] + 1.0]])
        return r, J

    A = np.random.default_rng(1).normal(size=(9, 3))
    for fun in (rosen, lambda x: (A @ x - 1.0, A)):
        for budget in (1, 2, 3, 5):
            x0 = np.array([-1.2, 1.0, 2.0])
            a = lm.least_squares(fun, x0, max_nfev=budget, first=fun(x0))
            b = lm.least_squares(fun, x0, max_nfev=budget, first=fun(x0), stop_when_spent=True)
            assert np.array_equal(a.x, b.x) and np.array_equal(a.fun, b.fun) and np.array_equal(a.jac, b.jac)
            assert (a.nfev, a.iterations, a.cost) == (b.nfev, b.iterations, b.cost)


def test_the_rank_test_stops_where_the_full_pivoted_qr_would_decide(ur5_arm):
    """identify.pivoted_qr(rank_tolerance=...) stops at the rank test's decision: the same rank
    and the same first pivots (the identified set) as the full factorisation, on the bundled arms'
    selection matrices and on random rank-deficient ones."""
    from urdfcal.fit.identify import RANK_TOLERANCE, pivoted_qr

    rng = np.random.default_rng(0)
    mats = [rng.normal(size=(40, 12)) @ np.diag([1.0] * 8 + [1e-12] * 4) @ rng.normal(size=(12, 12)) for _ in range(3)]
    for arm in ("ur5", "panda", "kinova"):
        robot = load_robot(arm)
        chain = dh.chain_from_robot(robot)
        kin = ChainKinematics(robot, chain, robot.spread_angles(48))
        x, J = kin.tips(chain.params, np.array([0.01, 0.02, 0.1]))
        ds = Dataset.from_arrays(robot.spread_angles(48), [f"g{i // 8}" for i in range(48)])
        _, Jr = PivotProblem.from_dataset(ds).residuals(x, J)
        mats.append(Jr[:, np.flatnonzero(np.concatenate([chain.structural_mask().ravel(), np.ones(3, bool)]))])
    for A in mats:
        R_full, piv_full = pivoted_qr(A)
        R_stop, piv_stop = pivoted_qr(A, RANK_TOLERANCE)
        rank_full = int(np.sum(np.abs(np.diag(R_full)) / abs(R_full[0, 0]) > RANK_TOLERANCE))
        rank_stop = int(np.sum(np.abs(np.diag(R_stop)) / abs(R_stop[0, 0]) > RANK_TOLERANCE))
        assert rank_full == rank_stop < A.shape[1]
        assert np.array_equal(piv_full[:rank_full], piv_stop[:rank_stop])
        assert sorted(piv_full) == sorted(piv_stop)


def test_one_conversion_call_with_the_nominal_first_is_the_two_calls():
    """tolerances.batched_dh_parameters(reference_x="first") — the nominal arm as arm 0, the others
    keeping the sign of its normals — gives bit for bit the two calls it replaces (the nominal
    alone, then the others against its chosen x axes), on arms with normals at exactly 90° to the
    previous x (kinova, z1) and randomly moved joint origins (the arrays laid out as
    origin_jacobian lays them out)."""
    from urdfcal.fit import tolerances

    rng = np.random.default_rng(3)
    for arm in ("ur5", "kinova", "z1", "panda"):
        robot = load_robot(arm)
        chain = dh.chain_from_robot(robot)
        geo = tolerances._geometry(robot)
        B = 9
        T_joint = np.repeat(geo.T_joint[None], B + 1, axis=0)
        T_joint[1:, :, :3, 3] += rng.normal(0.0, 1e-3, (B, len(geo.axes), 3))
        T_tool = np.repeat(geo.T_tool[None], B + 1, axis=0)
        dirs = np.einsum("bkij,kj->bki", T_joint[:, :, :3, :3], geo.axes)
        params0, ref = tolerances.batched_dh_parameters(T_joint[:1, :, :3, 3], dirs[:1], T_tool[:1], chain.hayati)
        two, _ = tolerances.batched_dh_parameters(T_joint[1:, :, :3, 3], dirs[1:], T_tool[1:], chain.hayati, ref[0])
        one, chosen = tolerances.batched_dh_parameters(T_joint[:, :, :3, 3], dirs, T_tool, chain.hayati, "first")
        assert np.array_equal(one[1:], two) and np.array_equal(one[0], params0[0]) and np.array_equal(chosen[0], ref[0])


def test_written_out_cross_products_are_np_cross_to_the_signed_zero():
    """dh.cross against np.cross, signed zeros included (a zero's sign steers the sign of LAPACK's
    reflections, and so the last bit of what a QR or an SVD gives): on stacks, broadcast unit
    axes (the alignment basis and the gauge directions) and vectors with zero components."""
    rng = np.random.default_rng(0)
    c = rng.normal(size=(40, 3))
    c[:5] = [[0.0, -0.0, 1.0], [-0.0, 2.0, -0.0], [0.0, 0.0, 0.0], [-1.0, -0.0, 0.0], [3.0, 0.0, -0.0]]
    for a, b in ((rng.normal(size=(40, 3)), c), (c, c[::-1]), *((np.broadcast_to(e, c.shape), c) for e in np.eye(3))):
        mine, numpy_ = dh.cross(a, b), np.cross(a, b)
        assert np.array_equal(mine, numpy_) and np.array_equal(np.signbit(mine), np.signbit(numpy_))
    for v, w in zip(c[:5], c[5:10]):
        assert np.array_equal(np.signbit(dh._cross(v, w)), np.signbit(np.cross(v, w)))
        assert np.array_equal(dh._cross(v, w), np.cross(v, w))


def test_the_alignment_basis_is_the_one_np_cross_and_column_stack_give():
    """checks.alignment_basis against its plain construction (np.tile translations, np.cross
    rotations, np.column_stack, QR): the same basis to the signed zero, with and without scale,
    also when the centred z coordinates are exactly zero."""
    from urdfcal.fit import checks

    def plain(x, scale):
        c = x - x.mean(axis=0)
        cols = [np.tile(e, len(x)) for e in np.eye(3)] + [np.cross(e, c).reshape(-1) for e in np.eye(3)]
        return np.linalg.qr(np.column_stack(cols + ([c.reshape(-1)] if scale else [])))[0]

    rng = np.random.default_rng(6)
    for K in (2, 9, 200):
        x = rng.normal(size=(K, 3))
        if K == 9:
            x[:, 2] = 0.25  # every centred z exactly zero
        for scale in (False, True):
            a, b = plain(x, scale), checks.alignment_basis(x, scale)
            assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))
