"""One user mistake in a good session: caught, repaired or refused — judged against simulated truth.

Every case starts from a simulated session whose true arm is known, makes the mistake a user
makes, and checks the outcome: a refusal (exit 2, one line, no file), or a written arm whose
held-out tool-tip error against the truth is at most half the nominal error and within 1.3x of
the fit of the same session without the mistake.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import CalibrationError, DataError
from urdfcal.fit import checks
from urdfcal.fit.calibration import Prior, calibrate
from urdfcal.model import dh
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset, Distance, parse_csv, read_csv, write_csv
from urdfcal.session.sockets import read_distances


@pytest.fixture(scope="module")
def ur5_session(ur5):
    return simulate.simulate_session(ur5, np.random.default_rng(1000))


def _labels(ds):
    return [ds.labels[g] for g in ds.group]


def _held_out(robot, result, truth):
    tips = simulate.dh_tips(result.model.chain, result.model.params, result.model.tcp)
    return simulate.held_out_error(robot, tips, truth, np.random.default_rng(7), 400)["rms"]


def _nominal(robot, truth):
    chain = dh.chain_from_robot(robot)
    return simulate.held_out_error(robot, simulate.dh_tips(chain, chain.params, truth.tcp), truth,
                                   np.random.default_rng(7), 400)["rms"]


def _cli(capsys, tmp_path, robot, labels, angles, *extra):
    data = tmp_path / "data.csv"
    write_csv(data, Dataset.from_arrays(angles, labels), robot.joint_names)
    out, rep = tmp_path / "out.urdf", tmp_path / "r.json"
    rc = main(["calibrate", robot.name, "--data", str(data), "--out", str(out), "--report", str(rep), *extra])
    err = [l for l in capsys.readouterr().err.splitlines() if not l.startswith("[")]
    if rc != 0:
        assert not out.exists() and not rep.exists()
        assert len(err) == 1 and "Traceback" not in err[0], err
        return rc, err[0], None
    return rc, "", json.loads(rep.read_text())


@pytest.mark.parametrize("with_distance", [False, True])
@pytest.mark.parametrize("mistake", ["wrong label", "encoder glitch"])
def test_gross_row_is_left_out_and_named(ur5, ur5_session, mistake, with_distance):
    s = ur5_session
    labels, angles = _labels(s.dataset), s.dataset.angles.copy()
    row = 4 if mistake == "wrong label" else 17
    if mistake == "wrong label":
        labels[row] = "p1"  # a p0 touch labelled p1 (CSV line 6)
    else:
        angles[row, 1] += 0.5  # one dropped encoder packet
    dist = simulate.all_distances(s)[:1] if with_distance else []
    result = calibrate(ur5, Dataset.from_arrays(angles, labels, dist))
    assert result.outliers == [row]  # row index = line number for arrays
    (rej,) = result.rejections
    assert rej.stage == "screen" and rej.distance > 0.1
    if mistake == "wrong label":
        assert "wrong label" in rej.reason and "sits on point p0" in rej.reason
    keep = np.arange(len(labels)) != row
    clean = calibrate(ur5, Dataset.from_arrays(s.dataset.angles[keep], np.array(_labels(s.dataset))[keep], dist))
    ours = _held_out(ur5, result, s.truth)
    assert ours <= 1.3 * _held_out(ur5, clean, s.truth)
    assert ours <= 0.5 * _nominal(ur5, s.truth)


def test_far_mistouch_is_left_out(panda):
    s = simulate.simulate_session(panda, np.random.default_rng(1001), mistouches=1, mistouch_distance=0.2)
    result = calibrate(panda, s.dataset)
    assert result.outliers == s.mistouched.tolist()
    assert _held_out(panda, result, s.truth) <= 0.5 * _nominal(panda, s.truth)


def test_without_screening_a_degenerate_fit_is_refused(ur5, ur5_session):
    """The second line of defence: a fit that collapses into a zero-scatter arm is never a result."""
    labels = _labels(ur5_session.dataset)
    labels[4] = "p1"
    with pytest.raises(CalibrationError, match="degenerate model"):
        calibrate(ur5, Dataset.from_arrays(ur5_session.dataset.angles, labels), reject_outliers=False)


def test_hook_smoke_case_cli(capsys, tmp_path, ur5):
    """The project's smoke test: simulate ur5 seed 7, CSV line 6 relabelled p0 -> p1, no distance."""
    folder = tmp_path / "s"
    assert main(["simulate", "ur5", "--out", str(folder), "--seed", "7"]) == 0
    lines = (folder / "data.csv").read_text().splitlines()
    assert lines[5].startswith("p0,")
    lines[5] = "p1," + lines[5][3:]
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    rep = tmp_path / "r.json"
    assert main(["calibrate", "ur5", "--data", str(bad), "--out", str(tmp_path / "c.urdf"), "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    assert report["outliers"] == [6] and report["rejections"][0]["line"] == 6
    assert report["noise_sigma_mm"] > 0.05  # the 0.1 mm touch noise, not a collapsed zero
    assert "line 6:" in capsys.readouterr().out


@pytest.mark.parametrize("value, message", [
    (lambda d: d * 1000, "is it in millimetres"),
    (lambda d: d * 100, "centimetres"),
    (lambda d: 1e9, "farther apart than any two points"),
    (lambda d: 1e-300, "below 0.01 m"),
    (lambda d: d * 1.01, "disagrees with the arm's own scale"),
    (lambda d: d + 0.010, "disagrees with the arm's own scale"),
])
def test_wrong_distance_is_refused(capsys, tmp_path, ur5, ur5_session, value, message):
    d = simulate.all_distances(ur5_session)[0]
    rc, err, _ = _cli(capsys, tmp_path, ur5, _labels(ur5_session.dataset), ur5_session.dataset.angles,
                      "--distance", d.a, d.b, repr(value(d.metres)))
    assert rc == 2 and message in err, err


def test_right_distance_passes_its_test(ur5, ur5_session):
    ds = ur5_session.dataset
    d = simulate.all_distances(ur5_session)[0]
    result = calibrate(ur5, Dataset.from_arrays(ds.angles, _labels(ds), [d]))
    (t,) = result.quality.distance_tests
    assert abs(t.z) < 2 and abs(t.predicted - d.metres) < 3 * t.std and 5e-4 < t.std < 5e-3


def test_coincident_labels_with_tiny_distance_refused(capsys, tmp_path, ur5, ur5_session):
    labels = _labels(ur5_session.dataset)
    for j in np.flatnonzero(ur5_session.dataset.group == 2)[::2]:
        labels[j] = "p2b"
    rc, err, _ = _cli(capsys, tmp_path, ur5, labels, ur5_session.dataset.angles, "--distance", "p2", "p2b", "0.0001")
    assert rc == 2 and "one physical point under two labels" in err


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e-6"])
def test_bad_prior_refused(capsys, tmp_path, ur5, ur5_session, value):
    rc, err, _ = _cli(capsys, tmp_path, ur5, _labels(ur5_session.dataset), ur5_session.dataset.angles,
                      "--tolerance-xyz-mm", value)
    assert rc == 2 and "--tolerance-xyz-mm" in err


def test_tolerances_the_data_contradict(ur5, ur5_session):
    """0.01 mm on the joint origins while the arm is millimetres off: the data widen them
    (evidence), and the result is as accurate as with honest tolerances; held fixed, refused."""
    ds = ur5_session.dataset
    data = Dataset.from_arrays(ds.angles, _labels(ds), simulate.all_distances(ur5_session)[:1])
    honest = _held_out(ur5, calibrate(ur5, data), ur5_session.truth)
    widened = calibrate(ur5, data, prior=Prior(xyz=1e-5))
    assert widened.quality.prior_scale["translation"] > 20
    assert _held_out(ur5, widened, ur5_session.truth) <= 1.1 * honest
    with pytest.raises(CalibrationError, match="Widen the joint-origin tolerances"):
        calibrate(ur5, data, prior=Prior(xyz=1e-5, adaptive=False))
    for bad in (0.0, -1e-3, math.nan, math.inf, 1e-9):
        with pytest.raises(CalibrationError, match="prior tolerance"):
            Prior(xyz=bad)


def test_evidence_widens_for_an_arm_five_times_out_of_tolerance(panda):
    """True errors 5x the tolerances: the evidence widens the prior and the fit is within 1.1x of
    the maximum-likelihood fit started from the truth; an in-tolerance arm keeps the stated scale."""
    s = simulate.simulate_session(panda, np.random.default_rng(1001), error_scale=5.0)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(panda, s.dataset)
    assert max(result.quality.prior_scale.values()) > 2
    start = simulate.truth_parameters(panda, s.truth, np.random.default_rng(1))
    truth_ml = calibrate(panda, s.dataset, prior=Prior(enabled=False), start=start)
    assert _held_out(panda, result, s.truth) <= 1.1 * _held_out(panda, truth_ml, s.truth)
    inside = simulate.simulate_session(panda, np.random.default_rng(1001))
    inside.dataset = inside.dataset.with_distances(simulate.all_distances(inside)[:1])
    assert calibrate(panda, inside.dataset).quality.prior_scale == {"translation": 1.0, "rotation": 1.0, "offset": 1.0}


def test_prior_test_statistic_matches_monte_carlo():
    """E[S] = Σ 1/(λ+1) when u ~ N(0, I + F⁻¹) (an arm within its tolerances): checked by sampling."""
    rng = np.random.default_rng(3)
    P, M = 6, 40
    J = rng.normal(size=(M, P)) * np.array([3.0, 1.0, 0.5, 0.2, 0.05, 0.01])
    sigma = 0.3
    F = J.T @ J / sigma**2
    lam = np.linalg.eigvalsh(F)
    cov = np.eye(P) + np.linalg.inv(F)
    L = np.linalg.cholesky(cov)
    stats = [checks.prior_test(J, sigma, np.arange(P), L @ rng.normal(size=P)).statistic for _ in range(4000)]
    assert np.mean(stats) == pytest.approx(np.sum(1.0 / (lam + 1.0)), rel=0.05)
    bound = checks.prior_test(J, sigma, np.arange(P), np.zeros(P)).bound
    assert np.mean(np.array(stats) > bound) < 1e-3


def test_chi2_isf_against_scipy():
    from scipy.stats import chi2

    for dof in (1, 3, 10, 22, 40, 120):
        for p in (0.5, 1e-2, 1e-6, 1e-12):
            assert checks.chi2_isf(p, dof) == pytest.approx(chi2.isf(p, dof), rel=1e-9)
        for x in (0.1, dof, 3.0 * dof + 20):
            assert checks.chi2_sf(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-9)


def test_aligned_rms_against_scipy_rotation():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    truth = rng.normal(size=(50, 3))
    R = Rotation.from_rotvec([0.3, -0.2, 0.5])
    estimate = R.apply(truth) + [0.1, 0.2, -0.3] + rng.normal(scale=1e-3, size=truth.shape)
    rot, _ = Rotation.align_vectors(truth - truth.mean(0), estimate - estimate.mean(0))
    reference = np.sqrt(np.mean(np.sum((rot.apply(estimate - estimate.mean(0)) - (truth - truth.mean(0))) ** 2, axis=1)))
    assert checks.aligned_rms(estimate, truth) == pytest.approx(reference, rel=1e-9)
    rot, _ = Rotation.align_vectors(truth - truth.mean(0), 1.01 * (estimate - estimate.mean(0)))
    E = rot.apply(1.01 * (estimate - estimate.mean(0)))
    T = truth - truth.mean(0)
    k = np.sum(E * T) / np.sum(E * E)
    reference = np.sqrt(np.mean(np.sum((k * E - T) ** 2, axis=1)))
    assert checks.aligned_rms(1.01 * estimate, truth, scale=True) == pytest.approx(reference, rel=1e-9)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_predicted_accuracy_is_honest(name):
    """Predicted workspace errors against the truth's: calibrated within 0.4x–2.5x (median
    0.5x–2x), nominal (the URDF with its pivot TCP; an expectation from the tolerances and the
    nominal scatter, not the fit's own change) within 0.5x–2x (median 0.7x–1.4x)."""
    robot = load_robot(name)
    calibrated, nominal = [], []
    for seed in range(4):
        s = simulate.simulate_session(robot, np.random.default_rng(2000 + seed))
        s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
        result = calibrate(robot, s.dataset)
        calibrated.append(result.quality.predicted_workspace_rms / _held_out(robot, result, s.truth))
        tips = simulate.dh_tips(result.model.chain, result.model.chain.params, result.model.tcp_nominal)
        actual_nominal = simulate.held_out_error(robot, tips, s.truth, np.random.default_rng(7), 400)["rms"]
        nominal.append(result.quality.nominal_workspace_rms / actual_nominal)
        assert not result.quality.weak
    assert 0.4 <= min(calibrated) and max(calibrated) <= 2.5 and 0.5 <= np.median(calibrated) <= 2.0, calibrated
    assert 0.5 <= min(nominal) and max(nominal) <= 2.0 and 0.7 <= np.median(nominal) <= 1.4, nominal


@pytest.mark.parametrize("seed", [1, 3])
def test_short_sessions_that_do_not_help_are_weak(panda, seed):
    """One or two points: wherever the truth says the result is not clearly better than nominal,
    the verdict says weak (the converse may fail: the verdict is conservative)."""
    for points, orientations, tilt in ((1, 40, 40), (2, 10, 25)):
        s = simulate.simulate_session(panda, np.random.default_rng(seed), points=points, orientations=orientations,
                                      max_tilt=np.deg2rad(tilt))
        s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:1])
        result = calibrate(panda, s.dataset)
        tips = simulate.dh_tips(result.model.chain, result.model.chain.params, result.model.tcp_nominal)
        nominal = simulate.held_out_error(panda, tips, s.truth, np.random.default_rng(7), 400)["rms"]
        if _held_out(panda, result, s.truth) > 0.5 * nominal:
            assert result.quality.weak, (points, seed)


def test_one_point_session_is_weak(capsys, tmp_path, ur5):
    """One point: nothing cross-checks the fit — NOT-BETTER, refused unless --write-not-better."""
    s = simulate.simulate_session(ur5, np.random.default_rng(5), points=1, orientations=40)
    result = calibrate(ur5, s.dataset)
    assert result.quality.weak and not result.quality.improves and "1 fixed point only" in result.quality.verdict()
    rc, err, _ = _cli(capsys, tmp_path, ur5, _labels(s.dataset), s.dataset.angles)
    assert rc == 2 and "NOT-BETTER" in err and "--write-not-better" in err
    rc, _, report = _cli(capsys, tmp_path, ur5, _labels(s.dataset), s.dataset.angles, "--write-not-better")
    assert rc == 0 and report["verdict"]["weak"] is True


def test_label_whitespace_is_stripped(ur5, ur5_session):
    ds = ur5_session.dataset
    header = "point," + ",".join(ur5.joint_names)
    rows = [f"{' ' + lab + ' ' if i == 7 else lab},{','.join(repr(float(v)) for v in a)}"
            for i, (lab, a) in enumerate(zip(_labels(ds), ds.angles))]
    parsed = parse_csv("\n".join([header, *rows]), ur5.joint_names)
    assert parsed.labels == ds.labels and np.array_equal(parsed.group, ds.group)


def test_csv_as_people_save_it(tmp_path, ur5, ur5_session):
    """BOM + CRLF, semicolons, tabs: the same dataset as the plain file."""
    plain = tmp_path / "plain.csv"
    write_csv(plain, ur5_session.dataset, ur5.joint_names)
    text = plain.read_text()
    reference = read_csv(plain, ur5.joint_names)
    variants = {
        "bom_crlf.csv": b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode(),
        "semicolon.csv": text.replace(",", ";").encode(),
        "tab.csv": text.replace(",", "\t").encode(),
    }
    for name, data in variants.items():
        (tmp_path / name).write_bytes(data)
        ds = read_csv(tmp_path / name, ur5.joint_names)
        assert ds.labels == reference.labels and np.array_equal(ds.angles, reference.angles), name
    decimal_comma = text.replace(",", ";").replace(".", ",")
    (tmp_path / "dc.csv").write_text(decimal_comma)  # German Excel: ';' makes the decimal comma unambiguous
    ds = read_csv(tmp_path / "dc.csv", ur5.joint_names)
    assert ds.labels == reference.labels and np.array_equal(ds.angles, reference.angles)
    (tmp_path / "dc.csv").write_text(decimal_comma.replace(",", ",5,", 1))  # '1,5,2' is no number
    with pytest.raises(DataError, match=r"dc.csv:2: .*decimal comma"):
        read_csv(tmp_path / "dc.csv", ur5.joint_names)
    (tmp_path / "d.csv").write_bytes(b"\xef\xbb\xbfa,b,metres\r\np0,p1,0.5\r\n")
    assert read_distances(tmp_path / "d.csv") == [Distance("p0", "p1", 0.5)]
    (tmp_path / "d2.csv").write_text("p0,nope,0.5\n")
    with pytest.raises(DataError, match=r"d2.csv:1: unknown point label 'nope'"):
        reference = reference.with_distances([])
        from urdfcal.session.data import check_distances

        check_distances(reference, read_distances(tmp_path / "d2.csv"))


def test_out_of_limit_values_warn_not_refuse(capsys, tmp_path, ur5, ur5_session):
    """URDF limits are often tighter than the robot's: a value beyond them is kept with a warning."""
    ds = ur5_session.dataset
    lo, hi = ur5.joint_limits()
    angles = ds.angles.copy()
    angles[[3, 9], 0] = hi[0] + 0.3
    data = tmp_path / "data.csv"
    write_csv(data, Dataset.from_arrays(angles, _labels(ds)), ur5.joint_names)
    out = tmp_path / "o.urdf"
    assert main(["calibrate", "ur5", "--data", str(data), "--out", str(out), "--write-not-better"]) == 0 and out.exists()
    err = capsys.readouterr().err
    assert "warning:" in err and "shoulder_pan_joint" in err and "(2 row(s))" in err


def test_real_data_distances_pass_and_a_slip_is_caught():
    """Real Panda sockets 0.050 m apart: every distance passes its leave-one-out test; one typed as
    0.051 m (a 1 mm slip) among three placements is refused."""
    from urdfcal.fit.realdata import DATA_DIR as data
    from urdfcal.session.sockets import read_socket_folders

    robot = load_robot("panda")
    folders = [data / n for n in ("front_center", "front_left", "high")]
    ds = read_socket_folders(folders, 7, 0.05)
    result = calibrate(robot, ds)
    assert all(abs(t.z) < checks.DISTANCE_Z_LIMIT for t in result.quality.distance_tests)
    ds = ds.with_distances([Distance(d.a, d.b, 0.051 if k == 1 else d.metres) for k, d in enumerate(ds.distances)])
    with pytest.raises(DataError, match="front_left/0-front_left/1 = 0.051 m disagrees"):
        calibrate(robot, ds)
