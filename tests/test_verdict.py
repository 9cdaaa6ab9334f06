"""The three-way verdict, its nominal reference, and leave-one-point-out cross-validation, each
judged against the simulated truth (held-out error of the written model, base aligned)."""

from __future__ import annotations

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import CalibrationError, OutputError
from urdfcal.fit import crossval, verdict
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset, read_session, write_csv


@pytest.fixture(scope="module")
def z1():
    return load_robot("z1")


def _held_out(robot, tips, truth) -> float:
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7), 400)["rms"]


def _truth_ratio(robot, result, truth) -> float:
    """Calibrated / nominal held-out error against the truth."""
    return _held_out(robot, result.model.tips, truth) / _held_out(robot, result.model.nominal_tips, truth)


def _session(robot, seed, points, orientations, tilt_deg, distance):
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points, orientations=orientations,
                                  max_tilt=np.deg2rad(tilt_deg))
    return s, s.dataset.with_distances(simulate.all_distances(s)[:1] if distance else [])


def _other_tool(robot, seed, offset, distance):
    """4 x 12 session whose point p3 is touched with a tool tip ``offset`` [m] off the others'."""
    rng = np.random.default_rng(seed)
    good = simulate.simulate_session(robot, rng, points=3, orientations=12)
    d = rng.normal(size=3)
    other = simulate.TrueRobot(good.truth.model, good.truth.tcp + offset * d / np.linalg.norm(d), good.truth.errors)
    odd = simulate.simulate_session(robot, rng, points=1, orientations=12, truth=other)
    labels = [good.dataset.labels[g] for g in good.dataset.group] + ["p3"] * 12
    ds = Dataset.from_arrays(np.vstack([good.dataset.angles, odd.dataset.angles]), labels)
    return good, ds.with_distances(simulate.all_distances(good)[:1] if distance else [])


def test_good_session_is_good_and_truly_at_most_half_nominal(ur5):
    """A good session: 4 x 12, the two distances plan --known-distance asks for (p0-p1, p1-p2;
    with one alone at -2 sigma its possible slip would rightly keep it from GOOD)."""
    s, ds = _session(ur5, 0, 4, 12, 40, False)
    ds = ds.with_distances([d for d in simulate.all_distances(s) if (d.a, d.b) in (("p0", "p1"), ("p1", "p2"))])
    r = calibrate(ur5, ds)
    q = r.quality
    assert q.verdict_outcome() == verdict.GOOD and q.good and q.improves
    assert q.bound <= 0.5 * q.nominal_workspace_rms
    assert _truth_ratio(ur5, r, s.truth) <= 0.5
    assert _held_out(ur5, r.model.tips, s.truth) <= q.bound  # the bound holds
    assert q.verdict().startswith("GOOD: expected ")
    assert q.crossval is not None and q.crossval.agrees and len(q.crossval.points) == 4


def test_weak_session_is_a_sure_improvement_not_a_good_one(z1):
    """4 x 12 without a distance (Z1 seed 0): the truth puts it at 0.5-1x nominal, and so does the verdict."""
    s, ds = _session(z1, 0, 4, 12, 40, False)
    r = calibrate(z1, ds)
    q = r.quality
    ratio = _truth_ratio(z1, r, s.truth)
    assert 0.5 < ratio < 1.0, ratio
    assert q.verdict_outcome() == verdict.WEAK and q.improves and not q.good
    assert 0.5 * q.nominal_workspace_rms < q.bound < q.nominal_workspace_rms
    text = q.verdict()
    assert text.startswith("WEAK: expected ") and "up to" in text and "nominal" in text
    # the ratio printed is computed from the figures printed next to it (issue 24 item 10)
    bound_mm = float(text.split("up to ")[1].split(" mm")[0])
    nominal_mm = float(text.split("nominal ")[1].split(" mm")[0])
    assert f"{bound_mm / nominal_mm:.2f}x" in text
    # a weak no-distance result says which pair to measure, and its nominal distance
    means = [s.points[g] for g in range(4)]
    assert "measure the distance p" in text and "(nominal " in text
    pair = text.split("measure the distance ")[1].split(" ")[0]
    a, b = (int(p[1:]) for p in pair.split("-"))
    given = float(text.split("(nominal ")[1].split(" m)")[0])
    assert given == pytest.approx(np.linalg.norm(means[a] - means[b]), abs=5e-3)  # nominal is mm-close to the truth


def test_not_better_session_is_withheld_and_truly_no_clear_gain(ur5, tmp_path):
    """2 x 10 at 25 deg without a distance (UR5 seed 5): the truth says the calibration does not help."""
    s, ds = _session(ur5, 5, 2, 10, 25, False)
    r = calibrate(ur5, ds)
    q = r.quality
    assert _truth_ratio(ur5, r, s.truth) > 0.8
    assert q.verdict_outcome() == verdict.NOT_BETTER and not q.improves
    assert q.bound >= q.nominal_workspace_rms
    assert q.verdict().startswith("NOT-BETTER: expected ")
    out = tmp_path / "cal.urdf"
    with pytest.raises(CalibrationError, match=r"write_not_better=True"):
        r.write_urdf(out)
    assert not out.exists()
    assert r.write_urdf(out, write_not_better=True) == out and out.exists()
    with pytest.raises(CalibrationError, match=r"require_good=True"):
        r.write_urdf(tmp_path / "other.urdf", require_good=True)


def test_nominal_reference_is_not_the_fit_change(ur5):
    """The nominal figure comes from the tolerances or the nominal scatter, whichever is smaller,
    and is within 0.5-2x of the true nominal error; the prior-predictive figure matches a Monte
    Carlo of perturbed parameters."""
    s, ds = _session(ur5, 1, 4, 12, 40, True)
    r = calibrate(ur5, ds)
    ref = r.quality.nominal
    assert ref is not None and r.quality.nominal_workspace_rms == ref.value
    assert ref.value == min(ref.from_tolerances, ref.from_scatter or np.inf)
    actual = _held_out(ur5, r.model.nominal_tips, s.truth)
    assert 0.5 <= ref.value / actual <= 2.0
    # prior_predictive_rms against sampling: tips of parameter draws, aligned and TCP re-fitted
    rng = np.random.default_rng(0)
    J = rng.normal(size=(3 * 50, 6))
    x = rng.normal(size=(50, 3))
    cov = np.diag([1.0, 2.0, 0.5, 1.0, 3.0, 0.1]) * 1e-6
    Q = np.linalg.qr(np.column_stack([*(np.tile(e, 50) for e in np.eye(3)),
                                      *(np.cross(e, x - x.mean(0)).reshape(-1) for e in np.eye(3))]))[0]
    draws = rng.multivariate_normal(np.zeros(6), cov, 4000) @ J.T
    draws -= (draws @ Q) @ Q.T
    mc = np.sqrt(np.mean(np.sum(draws**2, axis=1)) / 50)
    assert verdict.prior_predictive_rms(J, cov, x) == pytest.approx(mc, rel=0.03)


def test_a_point_touched_with_another_tool_is_named_and_dropped(ur5):
    """20 mm off: the outlier stage rejects most of its rows, so it goes whole; without row
    rejection the cross-validation names it. Either way what is written is <= 0.5x nominal."""
    good, ds = _other_tool(ur5, 3, 0.02, distance=True)
    r = calibrate(ur5, ds)
    assert "p3" not in r.dataset.labels and r.dataset.n_points == 3
    assert any(n.startswith("point p3 dropped whole: the fit rejected") and "another tool" in n for n in r.quality.notes)
    assert sorted(x.line for x in r.rejections) == list(range(36, 48))
    assert r.quality.improves and _truth_ratio(ur5, r, good.truth) <= 0.5
    r = calibrate(ur5, ds, reject_outliers=False)  # the cross-validation alone
    assert "p3" not in r.dataset.labels and r.dataset.n_points == 3
    note = next(n for n in r.quality.notes if "disagrees" in n)
    assert note.startswith("point p3 disagrees with p0, p1, p2: recorded with another tool, or the fixture moved?")
    dropped = [x for x in r.rejections if x.stage == "crossval"]
    assert len(dropped) == 12 and {x.point for x in dropped} == {"p3"}
    assert sorted(x.line for x in dropped) == list(range(36, 48))
    # what is written is at most half the nominal error against the truth
    assert r.quality.improves and _truth_ratio(ur5, r, good.truth) <= 0.5
    # without either, the same session bends the arm to the odd point
    bent = calibrate(ur5, ds, cross_validate=False, reject_outliers=False)
    assert _truth_ratio(ur5, bent, good.truth) > 2 * _truth_ratio(ur5, r, good.truth)


def test_cross_validation_passes_clean_points_and_fails_the_odd_one(ur5):
    """S_g statistics: clean points well inside their limit, the odd point far outside."""
    good, ds = _other_tool(ur5, 4, 0.01, distance=False)
    bent = calibrate(ur5, ds, cross_validate=False, reject_outliers=False)
    captured = {}
    real = crossval.cross_validate

    def spy(*args, **kwargs):
        cv = real(*args, **kwargs)
        captured.setdefault("first", cv)
        return cv

    try:
        crossval.cross_validate = spy
        calibrate(ur5, ds, reject_outliers=False)
    finally:
        crossval.cross_validate = real
    cv = captured["first"]
    by_label = {t.label: t for t in cv.points}
    assert cv.worst is not None and cv.worst.label == "p3" and by_label["p3"].excess > 5
    assert all(by_label[p].passed for p in ("p0", "p1", "p2"))
    assert all(t.dof == 33 for t in cv.points)
    assert bent.dataset.n_points == 4


def test_a_mostly_rejected_point_is_dropped_whole(ur5):
    """Screening rejects 8 of p3's 12 rows (a gross encoder error on them): the other 4 go too."""
    s, ds = _session(ur5, 2, 4, 12, 40, True)
    angles = ds.angles.copy()
    rows = np.flatnonzero(ds.group == 3)[:8]
    rng = np.random.default_rng(0)
    angles[rows, rng.integers(0, 3, 8)] += rng.choice([-1.0, 1.0], 8) * rng.uniform(0.2, 0.4, 8)  # glitches: dm off
    bad = Dataset.from_arrays(angles, [ds.labels[g] for g in ds.group], ds.distances)
    r = calibrate(ur5, bad)
    assert "p3" not in r.dataset.labels
    assert sorted(x.line for x in r.rejections) == list(range(36, 48))
    assert any(n.startswith("point p3 dropped whole: screening at nominal rejected") for n in r.quality.notes)
    assert r.quality.verdict_outcome() != verdict.WEAK  # a session that lost a point is written only when GOOD
    assert not r.quality.improves or _truth_ratio(ur5, r, s.truth) <= 0.5
    # the rule itself: 8 of 12 rows flagged -> all 12 left out, the other points untouched
    from urdfcal.fit.calibration import _left_out

    flagged = np.zeros(ds.n_samples, dtype=bool)
    flagged[rows] = True
    flagged[0] = True  # one row of p0: only that row goes
    notes: list[str] = []
    out = _left_out(ds, flagged, notes, "screening at nominal")
    assert np.array_equal(np.flatnonzero(out), np.r_[0, 36:48])
    assert notes == ["point p3 dropped whole: screening at nominal rejected 8 of its 12 rows, and the rest cannot be "
                     "trusted either (recorded with another tool, or the fixture moved?)"]


def test_a_two_point_session_that_loses_one_is_refused(ur5):
    rng = np.random.default_rng(11)
    good = simulate.simulate_session(ur5, rng, points=1, orientations=20)
    other = simulate.TrueRobot(good.truth.model, good.truth.tcp + np.array([0.0, 0.03, 0.0]), good.truth.errors)
    odd = simulate.simulate_session(ur5, rng, points=1, orientations=20, truth=other)
    ds = Dataset.from_arrays(np.vstack([good.dataset.angles, odd.dataset.angles]), ["a"] * 20 + ["b"] * 20)
    with pytest.raises(CalibrationError, match=r"disagrees with .*1 point is left"):
        calibrate(ur5, ds)


def test_write_urdf_never_replaces_the_session_csv(ur5, tmp_path):
    s, ds = _session(ur5, 0, 4, 12, 40, True)
    csv = tmp_path / "data.csv"
    write_csv(csv, s.dataset, ur5.joint_names)
    before = csv.read_bytes()
    r = calibrate(ur5, read_session(csv, ur5, distances=ds.distances))
    with pytest.raises(OutputError, match="data.csv"):
        r.write_urdf(csv, force=True)
    assert csv.read_bytes() == before
    assert r.write_urdf(tmp_path / "cal.urdf").exists()


@pytest.mark.parametrize("flags, code", [((), 0), (("--require-good",), 2), (("--write-not-better", "--require-good"), 2)])
def test_require_good_exit_code_on_a_weak_session(z1, tmp_path, capsys, flags, code):
    """The WEAK session of the test above (truth: 0.5-1x nominal): written by default, exit 2 and
    nothing written with --require-good."""
    s, ds = _session(z1, 0, 4, 12, 40, False)
    data, out = tmp_path / "data.csv", tmp_path / "cal.urdf"
    write_csv(data, ds, z1.joint_names)
    rc = main(["calibrate", "z1", "--data", str(data), "--out", str(out), *flags])
    captured = capsys.readouterr()
    assert rc == code and out.exists() == (code == 0)
    if code == 0:
        assert "verdict: WEAK: expected" in captured.out
    else:
        err = [line for line in captured.err.splitlines() if not line.startswith("[")]
        assert len(err) == 1 and ("--require-good" in err[0])


def test_not_better_cli_exit_2_unless_write_not_better(ur5, tmp_path, capsys):
    s, ds = _session(ur5, 5, 2, 10, 25, False)
    data, out = tmp_path / "data.csv", tmp_path / "cal.urdf"
    write_csv(data, ds, ur5.joint_names)
    assert main(["calibrate", "ur5", "--data", str(data), "--out", str(out)]) == 2 and not out.exists()
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("[")]
    assert len(err) == 1 and "verdict: NOT-BETTER" in err[0] and "--write-not-better" in err[0]
    assert main(["calibrate", "ur5", "--data", str(data), "--out", str(out), "--write-not-better"]) == 0 and out.exists()


def test_f_quantile_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for d1, d2, p in ((33, 100, 0.0025), (3, 10, 0.05), (66, 300, 1e-4)):
        assert crossval.f_isf(p, d1, d2) == pytest.approx(stats.f.isf(p, d1, d2), rel=1e-9)


@pytest.mark.parametrize("points, orientations, outcome", [(4, 12, verdict.GOOD), (2, 20, verdict.NOT_BETTER)])
def test_a_widened_prior_is_said_and_needs_cross_validation(ur5, points, orientations, outcome):
    """An arm 5x further off than the tolerances: the evidence widens the origin families beyond 3x, the
    note says so in words; with 4 points the cross-validation agrees (GOOD allowed), with 2 it
    cannot, and the result is not written (NOT-BETTER; --write-not-better writes it): a glitched row in a
    two-point session widens the prior the same way and was written WEAK at 2.8x the nominal arm
    (tests/test_short_robust.py). The truth agrees with GOOD; the withheld one would have improved."""
    s = simulate.simulate_session(ur5, np.random.default_rng(0), points=points, orientations=orientations,
                                  error_scale=5.0)
    # two distances where there are two (a lone distance 2-3 sigma off the scale of nominal lengths
    # 5x off would cap the result at WEAK by itself, whatever the cross-validation says)
    r = calibrate(ur5, s.dataset.with_distances(simulate.all_distances(s)[:2]))
    q = r.quality
    assert max(q.prior_scale.values()) > verdict.WIDENED_PRIOR  # the origins' translations/rotations
    note = next(n for n in q.notes if n.startswith("the data put the arm further from its URDF"))
    assert "joint-origin" in note and "--tolerance-" in note and "another tool" in note
    assert q.crossval.agrees == (points >= 3) and q.verdict_outcome() == outcome
    assert ("the cross-validation agrees with the widened prior" in note) == (points >= 3)
    assert _truth_ratio(ur5, r, s.truth) <= (0.5 if outcome == verdict.GOOD else 1.0)
    assert ("no point checks the others" in q.verdict()) == (points < 3)


def test_each_known_distance_is_predicted_by_the_fit_without_it(ur5):
    """Three true distances: each predicted by the others' fit to within its stated sd (and a
    half millimetre; measured 0.07-0.14 mm, sd 0.13-0.25 mm), none flagged."""
    s = simulate.simulate_session(ur5, np.random.default_rng(1))
    truth = simulate.all_distances(s)
    r = calibrate(ur5, s.dataset.with_distances(truth[:3]))
    tests = r.quality.crossval.distances
    assert [(t.a, t.b) for t in tests] == [(d.a, d.b) for d in truth[:3]]
    for t, d in zip(tests, truth[:3]):
        assert t.given == d.metres and abs(t.predicted - d.metres) < 5e-4 and abs(t.z) < 3.0 and 0 < t.std < 5e-4
    assert not r.quality.crossval.failed_distances


@pytest.mark.parametrize("weighted", [False, True])
def test_point_statistic_equals_the_dense_covariance_solve(weighted):
    """The Woodbury form of the cross-validation statistic against the dense definition
    S = rᵀ (σ²·(A Aᵀ + ννᵀ) ⊗ I₃ + J H⁻¹ Jᵀ)⁻¹ r on centred weighted rows (method notes §14)."""
    rng = np.random.default_rng(5)
    m, P = 9, 7
    w = rng.uniform(0.05, 1.0, m) if weighted else np.ones(m)
    e = rng.normal(size=(m, 3))
    a = w / w.sum()
    r = (np.sqrt(w)[:, None] * (e - a @ e)).reshape(-1)
    J = rng.normal(size=(3 * m, P))
    G = rng.normal(size=(P, P))
    H = G @ G.T + P * np.eye(P)
    A = np.sqrt(w)[:, None] * (np.eye(m) - np.outer(np.ones(m), a))
    nu = np.sqrt(w) / np.linalg.norm(np.sqrt(w))
    C = 0.3 * np.kron(A @ A.T + np.outer(nu, nu), np.eye(3)) + J @ np.linalg.solve(H, J.T)
    dense = float(r @ np.linalg.solve(C, r))
    assert crossval.point_statistic(r, J, w, 0.3, H) == pytest.approx(dense, rel=1e-9)


def test_a_doubted_single_distance_widens_the_bound_instead_of_claiming_good():
    """A 10 mm slip on a Panda's only distance (0.8 % of it, 2-3 sigma of the nominal lengths'
    scale: too small to refuse) is not claimed GOOD: the 'up to' figure includes the slip, the
    truth stays within it, and the advice is the second distance; the true distance stays GOOD."""
    from urdfcal.model.robot import load_robot
    from urdfcal.session.data import Distance

    panda = load_robot("panda")
    s = simulate.simulate_session(panda, np.random.default_rng(1000))
    d = simulate.all_distances(s)[0]
    slipped = calibrate(panda, s.dataset.with_distances([Distance(d.a, d.b, d.metres + 0.010)]))
    q = slipped.quality
    actual = simulate.held_out_error(panda, slipped.model.tips, s.truth, np.random.default_rng(7))["rms"]
    assert q.verdict_outcome() != verdict.GOOD and actual <= q.bound
    assert "second pair" in q.advice
    right = calibrate(panda, s.dataset.with_distances([d]))
    assert right.quality.verdict_outcome() == verdict.GOOD


def test_retired_accept_weak_still_writes_with_one_deprecation_line(ur5, tmp_path, capsys):
    """``--accept-weak`` (the old name of --write-not-better) writes the same NOT-BETTER result and
    says once what it is called now."""
    s, ds = _session(ur5, 5, 2, 10, 25, False)
    data, out = tmp_path / "data.csv", tmp_path / "cal.urdf"
    write_csv(data, ds, ur5.joint_names)
    assert main(["calibrate", "ur5", "--data", str(data), "--out", str(out), "--accept-weak"]) == 0 and out.exists()
    err = [line for line in capsys.readouterr().err.splitlines() if "--accept-weak" in line]
    assert len(err) == 1 and "renamed --write-not-better" in err[0]


def _orthonormal(rng, rows, cols):
    q, _ = np.linalg.qr(rng.normal(size=(rows, cols)))
    return q


@pytest.mark.parametrize("with_bias, size_std", [(False, 0.0), (True, 0.0), (True, 3e-3)])
def test_worse_probability_matches_sampling_the_posterior(with_bias, size_std):
    """verdict.worse_probability against a direct count: draw the calibrated error from its
    Gaussian (the pull taken against the result, the scale error along the tips' spread), and
    count the draws whose error exceeds the nominal model's, ‖e‖ > ‖e + d‖."""
    rng = np.random.default_rng(4)
    K, P = 40, 9
    J = rng.normal(size=(3 * K, P)) * 1e-1
    Q = _orthonormal(rng, 3 * K, 6)
    L = rng.normal(size=(P, P)) * 2e-3
    cov = L @ L.T
    bias = rng.normal(size=P) * 2e-3 if with_bias else np.zeros(P)
    size = rng.normal(size=3 * K) * 0.3
    Jp, sp = J - Q @ (Q.T @ J), size - Q @ (Q.T @ size)
    d = Jp @ (rng.normal(size=P) * 1.5e-3)
    p = verdict.worse_probability(d, J, cov, bias, Q, [size * size_std])
    assert 0.01 < p < 0.6, p  # a case where the count can tell
    n = 200_000
    mean = bias if float(d @ (Jp @ bias)) < 0 else -bias  # the pull against the result
    delta = rng.multivariate_normal(mean, cov, size=n)
    e = delta @ Jp.T + rng.normal(0.0, size_std, size=(n, 1)) * sp
    worse = np.mean(np.sum(e**2, axis=1) > np.sum((e + d) ** 2, axis=1))
    assert abs(worse - p) < 4 * np.sqrt(p * (1 - p) / n) + 1e-4, (worse, p)


def test_a_bound_reaching_nominal_is_weak_only_when_the_data_say_surely_better():
    """decide(): bound ≥ nominal is NOT-BETTER unless the chance of worse is below WORSE_ALPHA and
    the fit's change is within the bound plus nominal; then WEAK (never GOOD), still NOT-BETTER for
    a session that lost a point or has too few points."""
    nominal, bound = 1.5e-3, 2.5e-3
    sure = dict(worse=0.004, change=1.43e-3)
    word, reason = verdict.decide(bound, nominal, 4, **sure)
    assert word == verdict.WEAK and "0.4 %" in reason and "1.430 mm" in reason
    assert verdict.decide(bound, nominal, 4)[0] == verdict.NOT_BETTER  # no figure from the data
    assert verdict.decide(bound, nominal, 4, worse=0.02, change=1.43e-3)[0] == verdict.NOT_BETTER
    assert verdict.decide(bound, nominal, 4, worse=1e-6, change=4.1e-3)[0] == verdict.NOT_BETTER  # > bound + nominal
    assert verdict.decide(bound, nominal, 4, dropped=["p3"], **sure)[0] == verdict.NOT_BETTER
    assert verdict.decide(bound, nominal, 1, **sure)[0] == verdict.NOT_BETTER
    assert verdict.decide(bound, nominal, 4, noise=5e-4, **sure)[0] == verdict.NOT_BETTER


def test_legs_whose_bound_reaches_nominal_are_written_when_the_data_show_them_better():
    """Humanoid legs (talos, sole as the tool), 4 x 12 with one distance: the bound (2.46 mm) reaches
    the nominal figure (1.49 mm) because it counts in full what only the tolerances hold; the chance
    of being worse than nominal is 0.6 %, so WEAK and written — and on the truth the result is
    better than nominal (0.56 against 1.4 mm)."""
    robot = load_robot("talos_legs", tool_frame="left_sole_link")
    rng = np.random.default_rng(0)
    truth = simulate.perturb(robot, rng)
    s = simulate.simulate_session(robot, rng, truth=truth)
    r = calibrate(robot, s.dataset.with_distances(simulate.all_distances(s)[:1]))
    j = r.quality.judgement
    assert j.bound >= j.nominal and j.worse is not None and j.worse < verdict.WORSE_ALPHA
    assert j.word == verdict.WEAK and "by the data" in j.reason
    assert _held_out(robot, r.model.tips, s.truth) < 0.5 * _held_out(robot, r.model.nominal_tips, s.truth)
