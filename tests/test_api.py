"""The public API: every exported name resolves, and the five-line notebook example works and
agrees with the command line on the same session (simulated truth judges both)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import urdfcal
from urdfcal.design import simulate


def test_every_public_name_resolves():
    for name in urdfcal.__all__:
        assert getattr(urdfcal, name) is not None, name
    with pytest.raises(AttributeError):
        urdfcal.no_such_name  # noqa: B018


def test_import_is_cheap():
    """``import urdfcal`` loads no Pinocchio, scipy or matplotlib (names load on first use)."""
    code = "import sys, urdfcal; print(sorted(m for m in ('pinocchio', 'scipy', 'matplotlib', 'numpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_five_line_example(tmp_path, ur5):
    s = simulate.simulate_session(ur5, np.random.default_rng(1000))
    csv = tmp_path / "pivots.csv"
    urdfcal.write_csv(csv, s.dataset, ur5.joint_names)
    d = simulate.all_distances(s)[0]
    out = tmp_path / "ur5_calibrated.urdf"

    robot = urdfcal.load_robot("ur5")
    session = urdfcal.read_session(csv, robot, distances=[(d.a, d.b, d.metres)])
    result = urdfcal.calibrate(robot, session)
    result.write_urdf(out)
    text = result.summary()

    assert "verdict: GOOD: expected" in text and out.exists()
    # the written URDF is the calibrated model: its tips equal result.model.tips to 1e-9 m
    cal = urdfcal.load_robot(str(out), robot.base_frame, "tcp")
    chain = urdfcal.chain_from_robot(cal)
    angles = robot.random_angles(np.random.default_rng(3), 50)
    np.testing.assert_allclose(urdfcal.model_tips(cal, chain, chain.params, np.zeros(3), angles),
                               result.model.tips(angles), atol=1e-9)
    truth = simulate.held_out_error(robot, result.model.tips, s.truth, np.random.default_rng(7))["rms"]
    nominal = simulate.held_out_error(robot, result.model.nominal_tips, s.truth, np.random.default_rng(7))["rms"]
    assert truth < 0.2 * nominal
    with pytest.raises(urdfcal.UrdfcalError, match="exists"):
        result.write_urdf(out)  # no overwrite without force
    assert result.write_urdf(out, force=True) == out


def test_session_is_frozen_and_validated(ur5):
    ds = urdfcal.Dataset.from_arrays(np.zeros((4, 6)), ["p0", "p0", " p1", "p1 "])
    assert ds.labels == ["p0", "p1"]
    with pytest.raises(AttributeError):
        ds.distances = []  # frozen: use with_distances
    with pytest.raises(urdfcal.DataError, match="unknown point label 'nope'"):
        ds.with_distances([("p0", "nope", 0.5)])
    with pytest.raises(urdfcal.DataError, match="finite"):
        urdfcal.Dataset.from_arrays(np.full((2, 6), np.nan), ["p0", "p0"])
    assert ds.with_distances([("p0", "p1", 0.5)]).distances == [urdfcal.Distance("p0", "p1", 0.5)]


def test_package_is_clean_under_mypy():
    """The package type-checks with the configuration in pyproject.toml (and ships py.typed)."""
    from pathlib import Path

    pytest.importorskip("mypy")
    root = Path(__file__).resolve().parents[1]
    assert (root / "urdfcal" / "py.typed").exists()
    run = subprocess.run([sys.executable, "-m", "mypy"], cwd=root, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:]


def test_write_urdf_refusal_names_the_path_once(tmp_path, ur5):
    s = simulate.simulate_session(ur5, np.random.default_rng(4), points=3, orientations=8)
    d = simulate.all_distances(s)[0]
    result = urdfcal.calibrate(ur5, s.dataset.with_distances([d]))
    out = tmp_path / "cal.urdf"
    out.write_text("mine")
    with pytest.raises(urdfcal.UrdfcalError) as err:
        result.write_urdf(out)
    assert str(err.value).count(str(out)) == 1 and "exists" in str(err.value) and out.read_text() == "mine"
