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


