"""Socket-fixture import, evaluate, and the held-out result on the real Panda recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.fit import realdata
from urdfcal.fit.calibration import calibrate
from urdfcal.fit.cost import ChainKinematics
from urdfcal.fit.evaluate import consistency
from urdfcal.model import dh
from urdfcal.model.robot import load_robot
from urdfcal.session.data import read_csv
from urdfcal.session.sockets import read_socket_folders

DATA = realdata.DATA_DIR  # shipped as package data (urdfcal/data/mukca-panda_2)
PANDA_JOINTS = ",".join(f"panda_joint{i}" for i in range(1, 8))


def _write_socket_folder(folder: Path, angles_by_hole):
    folder.mkdir(parents=True)
    for k, angles in enumerate(angles_by_hole):
        np.savetxt(folder / f"hole_{k}.csv", angles, delimiter=",")


@pytest.fixture
def simulated_plates(tmp_path):
    """Two simulated placements of a two-socket plate on the true (perturbed) Panda."""
    robot = load_robot("panda")
    s = simulate.simulate_session(robot, np.random.default_rng(4), points=4, orientations=12)
    ds = s.dataset
    for placement in range(2):
        _write_socket_folder(tmp_path / f"plate{placement}",
                             [ds.angles[ds.group == 2 * placement + k] for k in range(2)])
    return tmp_path, s


def test_import_sockets_labels_and_distances(simulated_plates, tmp_path, capsys):
    folder, s = simulated_plates
    out, dist = tmp_path / "data.csv", tmp_path / "dist.csv"
    argv = ["import-sockets", str(folder / "plate0"), str(folder / "plate1"), "--joints", PANDA_JOINTS,
            "--distance", "0.05", "--out", str(out), "--distances-out", str(dist)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "--distance plate0/0 plate0/1 0.05 --distance plate1/0 plate1/1 0.05" in printed
    ds = read_csv(out, [f"panda_joint{i}" for i in range(1, 8)])
    assert ds.labels == ["plate0/0", "plate0/1", "plate1/0", "plate1/1"]
    np.testing.assert_array_equal(ds.angles, s.dataset.angles)  # full precision round trip
    assert dist.read_text().splitlines() == ["a,b,metres", "plate0/0,plate0/1,0.05", "plate1/0,plate1/1,0.05"]
    assert main(argv) == 2 and "--force" in capsys.readouterr().err


def test_import_sockets_bad_file(tmp_path, capsys):
    folder = tmp_path / "p"
    _write_socket_folder(folder, [np.zeros((3, 7)), np.zeros((3, 7))])
    (folder / "hole_1.csv").write_text("0,0,0,0,0,0,0\n0,0,0,0,0,0\n")
    out = tmp_path / "o.csv"
    assert main(["import-sockets", str(folder), "--joints", PANDA_JOINTS, "--out", str(out)]) == 2
    assert "hole_1.csv:2: 6 values, expected 7" in capsys.readouterr().err and not out.exists()


def test_evaluate_matches_library_and_truth(tmp_path, capsys):
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(8))
    from urdfcal.session.data import write_csv

    data = tmp_path / "data.csv"
    write_csv(data, s.dataset, robot.joint_names)
    d = simulate.all_distances(s)[0]
    cal = tmp_path / "cal.urdf"
    assert main(["calibrate", "ur5", "--data", str(data), "--distance", d.a, d.b, repr(d.metres), "--out", str(cal)]) == 0
    capsys.readouterr()
    assert main(["evaluate", "ur5", "--calibrated", str(cal), "--data", str(data),
                 "--distance", d.a, d.b, repr(d.metres), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # calibrated consistency on its own data is at the simulated noise level; nominal is not
    assert doc["calibrated"]["mean_rms_mm"] < 0.25 < doc["nominal"]["mean_rms_mm"]
    assert abs(doc["calibrated"]["distances"][0]["error_mm"]) < 0.05
    # and the printed figures are the library's
    kin = ChainKinematics(robot, dh.chain_from_robot(robot), s.dataset.angles)
    nominal = consistency(kin.tips(kin.chain.params, calibrate(robot, s.dataset).model.tcp_nominal, jacobian=False)[0], s.dataset)
    assert doc["nominal"]["mean_rms_mm"] == pytest.approx(nominal.rms.mean() * 1e3, rel=1e-9)


def test_real_panda_held_out_beats_published_tool():
    """Train on front_center + front_left, test on the other seven placements (MUKCa protocol).

    The dataset authors' tool reaches 0.526 mm consistency / 0.162 mm distortion held out."""
    robot = load_robot("panda")
    chain = dh.chain_from_robot(robot)
    places = sorted(p.name for p in DATA.iterdir() if p.is_dir())
    train = read_socket_folders([DATA / "front_center", DATA / "front_left"], 7, 0.05)
    result = calibrate(robot, train)
    cons, dist, cons_nominal = [], [], []
    for name in places:
        if name in ("front_center", "front_left"):
            continue
        ds = read_socket_folders([DATA / name], 7, 0.05)
        kin = ChainKinematics(robot, chain, ds.angles)
        c = consistency(kin.tips(result.model.params, result.model.tcp, jacobian=False)[0], ds)
        cn = consistency(kin.tips(chain.params, result.model.tcp_nominal, jacobian=False)[0], ds)
        cons.append(c.rms.mean())
        dist.append(abs(c.distance_errors[0]))
        cons_nominal.append(cn.rms.mean())
    assert len(cons) == 7
    assert np.mean(cons) < 0.526e-3 and np.mean(dist) < 0.162e-3
    assert np.mean(cons_nominal) > 5e-3  # the nominal model really is millimetres off


def test_shipped_recording_is_the_published_one():
    """The package data is the MUKCa recording with its licence: 9 placements, 7 joints."""
    assert "MIT License" in (DATA / "LICENSE").read_text() and "platonics" in (DATA / "LICENSE").read_text()
    assert realdata.placements() == ["back_left", "back_right", "front_center", "front_left", "front_right",
                                     "high", "mid-high", "mid_left", "mid_right"]
    ds = realdata.read_placements(realdata.placements())
    assert ds.angles.shape[1] == 7 and ds.n_points == 18 and len(ds.distances) == 9


def test_demo_real_prints_the_held_out_table(capsys):
    assert main(["demo", "--real"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out
            if line.split() and line.split()[0] in realdata.placements() + ["mean"]}
    assert len(rows) == 8 and "front_left" not in rows  # 7 held-out placements + mean
    nominal_cons, cal_cons, nominal_dist, cal_dist = rows["mean"]
    assert cal_cons < 0.526 < 5.0 < nominal_cons  # below the dataset authors' tool, nominal mm off
    assert cal_dist < 0.162 < nominal_dist
    assert np.mean([v[1] for k, v in rows.items() if k != "mean"]) == pytest.approx(cal_cons, abs=1e-3)


@pytest.fixture(scope="module")
def real_splits():
    """Each shipped split: (recording, urdfcal result, held-out rows for urdfcal and plain LSQ)."""
    robot = load_robot("panda")
    out = {}
    for rec in realdata.RECORDINGS:
        train = realdata.read_placements(rec.train, rec.folder)
        result = calibrate(robot, train)
        plain = realdata.plain_joint_origin_fit(robot, train)
        rows = realdata.held_out({"u": result.model.tips, "p": plain.tips}, rec.held_out, rec.folder)
        out[rec.name] = (rec, result, {c: (np.mean([r.consistency[c] for r in rows]),
                                           np.mean([r.distortion[c] for r in rows])) for c in ("u", "p")})
    return out


def test_panda_7_held_out_is_below_the_published_calibration(real_splits):
    """Train on front, judge on right: the dataset authors' own calibration scores 0.324 / 0.090 mm.
    Its large rows lie along the sockets' approach axis on both sides (a depth error, not
    mis-touches), so the robust weights are not used and the session says why (0.389 / 0.022 mm
    when they were)."""
    rec, result, held = real_splits["panda_7"]
    cons, dist = held["u"]
    assert cons <= 0.320e-3 and dist <= 0.090e-3
    assert result.robust.depth is not None and result.robust.depth.found and not result.robust.reweighted
    assert np.all(result.robust.weights == 1.0) and result.rejections == []
    assert any(n.startswith("robust weights not used") for n in result.quality.notes)


def test_panda_2_mistouches_are_still_named(real_splits):
    """The two rows of front_left/1 (CSV lines 113 and 114 of the training set) are balls lifted out of
    their socket (1.4 and 1.9 mm, pointing out of it): still weighed as mis-touches, the depth test
    quiet, and the held-out consistency below the dataset authors' 0.526 mm."""
    rec, result, held = real_splits["panda_2"]
    rw, ds = result.robust, result.dataset
    low = np.flatnonzero(rw.weights < 0.1)
    assert [(ds.labels[ds.group[j]], int(ds.lines[j])) for j in low] == [("front_left/1", 113), ("front_left/1", 114)]
    assert rw.reweighted and not rw.depth.found
    assert held["u"][0] < 0.49e-3 < 0.526e-3


@pytest.mark.parametrize("name", [r.name for r in realdata.RECORDINGS])
def test_never_worse_than_a_plain_least_squares_calibrator(real_splits, name):
    """On every shipped real split urdfcal's held-out consistency is within 2 % of a plain joint-origin
    least-squares fit of the same training rows (measured: 0.93x on panda_2, 0.95x on panda_7)."""
    _, _, held = real_splits[name]
    assert held["u"][0] <= 1.02 * held["p"][0]


def test_plain_fit_recovers_a_simulated_arm():
    """The plain reference is a calibrator: on noise-free simulated touches (true errors drawn in
    joint-origin space, its own model) it predicts other points of the same true arm to < 1 µm."""
    robot = load_robot("panda")
    s = simulate.simulate_session(robot, np.random.default_rng(11), touch_sigma=0.0, encoder_sigma=0.0)
    d = simulate.all_distances(s)[0]
    fit = realdata.plain_joint_origin_fit(robot, s.dataset.with_distances([d]))
    assert fit.rms < 1e-7
    other = simulate.simulate_session(robot, np.random.default_rng(12), touch_sigma=0.0, encoder_sigma=0.0,
                                      truth=s.truth)
    held = consistency(fit.tips(other.dataset.angles), other.dataset.with_distances(simulate.all_distances(other)))
    nominal = consistency(realdata.plain_joint_origin_fit(robot, s.dataset, iterations=0).tips(other.dataset.angles),
                          other.dataset)
    assert held.rms.max() < 1e-6 and np.abs(held.distance_errors).max() < 1e-6
    assert nominal.rms.mean() > 1e-3  # nominal is millimetres off: the test can fail


def test_shipped_panda_7_is_the_published_recording():
    """Package data: MUKCa panda_7 with its licence, two placements, the joint files' row counts,
    and every file covered by pyproject's package-data globs (so the wheel carries it)."""
    import fnmatch
    import tomllib

    folder = realdata.PANDA_7_DIR
    assert "MIT License" in (folder / "LICENSE").read_text() and "platonics" in (folder / "LICENSE").read_text()
    assert realdata.placements(folder) == ["front", "right"]
    counts = [read_socket_folders([folder / p], 7, 0.05).counts().tolist() for p in ("front", "right")]
    assert counts == [[31, 30], [29, 30]]
    globs = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())[
        "tool"]["setuptools"]["package-data"]["urdfcal"]
    package = folder.parents[1]
    for path in folder.rglob("*"):
        if path.is_file():
            assert any(fnmatch.fnmatch(path.relative_to(package).as_posix(), g) for g in globs), path
