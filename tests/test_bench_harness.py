"""The benchmark harness (scripts/bench_harness.py) against independent truth: the simulator's own
perturbed arms, the CLI's own parser and exit status, and noise-free sessions."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot, with_joint_placements

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import bench_harness as H  # noqa: E402


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _delta(robot, truth):
    return np.array([[*truth.errors[n]["translation"], *truth.errors[n]["rotation"], truth.errors[n]["offset"]]
                     for n in robot.joint_names])


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_origin_errors_reproduce_perturbs_true_arm(arm):
    robot = load_robot(arm)
    truth = simulate.perturb(robot, np.random.default_rng(3), scale=5.0)
    model = with_joint_placements(robot, H.origin_placements(robot, _delta(robot, truth)))
    angles = robot.random_angles(np.random.default_rng(4), 20)
    got, want = robot.frame_poses(angles, model), truth.tool_poses(robot, angles)
    assert np.abs(got - want).max() < 1e-12
    assert np.abs(robot.frame_poses(angles) - want)[:, :3, 3].max() > 1e-3  # the errors do move the tool


def test_generating_sigmas_are_perturbs_spread(ur5):
    rng = np.random.default_rng(5)
    draws = np.array([_delta(ur5, simulate.perturb(ur5, rng, scale=2.0)) for _ in range(300)])  # (300, n, 7)
    spread = draws.reshape(-1, ur5.n_joints, 7).std(axis=0)
    ratio = spread / H.generating_sigmas(ur5, 2.0)
    assert 0.85 < ratio.min() and ratio.max() < 1.15


def test_bayes_fit_recovers_a_noise_free_arm(ur5):
    s = simulate.simulate_session(ur5, np.random.default_rng(11), touch_sigma=0.0, encoder_sigma=0.0)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    fit = H.bayes_fit(ur5, ds, touch_sigma=1e-5, encoder_sigma=1e-6)
    nominal = H.held_out(ur5, lambda a: ur5.frame_poses(a)[:, :3, 3] + ur5.frame_poses(a)[:, :3, :3] @ s.truth.tcp,
                         s.truth, 200)
    err = H.held_out(ur5, lambda a: fit.tips(ur5, a), s.truth, 200)
    assert nominal > 2e-3
    assert err < 0.02 * nominal  # (the tip itself is not identifiable: it trades with the last origin)


def test_another_tool_moves_one_point_by_the_offset(ur5):
    s = simulate.simulate_session(ur5, np.random.default_rng(12))
    ds, shift = H.another_tool(ur5, s, 3, 0.02, np.random.default_rng(1), touch_sigma=0.0, encoder_sigma=0.0)
    assert abs(np.linalg.norm(shift) - 0.02) < 1e-12
    rows = ds.group == 3
    assert rows.sum() == 12 and np.array_equal(ds.angles[~rows], s.dataset.angles[s.dataset.group != 3])
    T = s.truth.tool_poses(ur5, ds.angles[rows])
    with_other = T[:, :3, :3] @ (s.truth.tcp + shift) + T[:, :3, 3]
    with_true = T[:, :3, :3] @ s.truth.tcp + T[:, :3, 3]
    assert np.linalg.norm(with_other - s.points[3], axis=1).max() < 1e-8
    assert np.linalg.norm(with_true - with_true.mean(axis=0), axis=1).max() > 5e-3  # the true tip scatters


def test_verdict_words():
    assert H.verdict_word("GOOD: expected 1 mm") == "GOOD"
    assert H.verdict_word("  WEAK: expected") == "WEAK"
    assert H.verdict_word("NOT-BETTER: might be worse") == "NOT-BETTER"
    assert H.verdict_word("verdict: WEAK: expected 2 mm") == "WEAK"
    assert H.outcome_label(None) == "refused" and H.outcome_label("REFUSED") == "refused"
    assert H.outcome_label("GOOD") == "GOOD"


def test_outcome_matches_the_cli(ur5, tmp_path):
    for seed, with_distance in ((0, False), (1, True)):
        s = simulate.simulate_session(ur5, np.random.default_rng([seed, 10]))
        ds = s.dataset.with_distances(simulate.all_distances(s)[:1] if with_distance else [])
        run = H.attempt(calibrate, ur5, ds)
        rc, wrote, _ = H.cli_calibrate(ur5, ds, tmp_path, f"s{seed}")
        assert (rc == 0) == (run.outcome != "refused") == wrote
        assert rc in (0, 2)


def test_tolerance_flag_is_the_clis(ur5, tmp_path):
    s = simulate.simulate_session(ur5, np.random.default_rng(2))
    flag = H.tolerance_flag("translation")
    for value in ("0", "nan"):
        rc, wrote, message = H.cli_calibrate(ur5, s.dataset, tmp_path, "t", (flag, value))
        assert rc == 2 and not wrote and flag in message
    assert H.tolerance_flag("rotation") in H.cli_flags() and H.tolerance_flag("offset") in H.cli_flags()
