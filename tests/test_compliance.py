"""Joint compliance as a model choice: the evidence adds it when the arm deflects under gravity,
leaves it out when it does not, and the compliant model is judged against simulated truth."""

from __future__ import annotations

import numpy as np

from urdfcal.design import simulate
from urdfcal.fit.calibration import calibrate

C_TRUE = {1: 8e-5, 2: -1.2e-4, 3: 1.0e-4}  # rad/Nm on panda_joint2..4 (index into the chain)


def _compliant_session(robot, seed):
    """A simulated Panda session whose true joints deflect: the encoders read q_rec while the arm
    sits at q_act = q_rec + c ⊙ τ_g(q_rec) (solved for q_rec by fixed-point iteration)."""
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=5, orientations=12)
    c = np.zeros(robot.n_joints)
    for k, v in C_TRUE.items():
        c[k] = v
    q_act = s.dataset.angles
    q_rec = q_act.copy()
    for _ in range(20):
        q_rec = q_act - c * robot.gravity_torques(q_rec)
    ds = type(s.dataset).from_arrays(q_rec, [s.dataset.labels[g] for g in s.dataset.group],
                                     simulate.all_distances(s)[:1])
    return s, ds, c


def _held_out(robot, tips, truth, c):
    def true_tips(angles):
        return truth.tips(robot, angles + c * robot.gravity_torques(angles))

    angles = robot.random_angles(np.random.default_rng(7), 300)
    err = simulate.aligned_error(tips(angles), true_tips(angles))
    return float(np.sqrt(np.mean(err**2)))


def test_compliance_found_when_the_arm_deflects(panda):
    s, ds, c = _compliant_session(panda, 11)
    plain = calibrate(panda, ds)
    with_c = calibrate(panda, ds, compliance=True)
    choice = with_c.quality.compliance
    assert choice.used and choice.log_bayes_factor > 3
    for k, v in C_TRUE.items():
        name = panda.joint_names[k]
        assert abs(choice.values[name] - v) < max(4 * choice.std[name], 0.3 * abs(v)), (name, choice.values[name], v)
    ours = _held_out(panda, with_c.model.tips, s.truth, c)
    assert ours < 0.7 * _held_out(panda, plain.model.tips, s.truth, c)
    assert plain.quality.compliance is None


def test_no_compliance_when_the_arm_is_stiff(panda):
    s = simulate.simulate_session(panda, np.random.default_rng(12), points=5, orientations=12)
    ds = s.dataset.with_distances(simulate.all_distances(s)[:1])
    result = calibrate(panda, ds, compliance=True)
    assert result.quality.compliance.used is False and result.model.compliance is None
    plain = calibrate(panda, ds)
    np.testing.assert_allclose(result.model.params, plain.model.params, atol=1e-12)


def test_real_panda_with_compliance_no_worse():
    """Shipped MUKCa recording: held-out consistency / distortion with --compliance no worse than
    without (0.488 / 0.151 mm); the published tool reaches 0.526 / 0.162 mm."""
    from urdfcal.fit import realdata
    from urdfcal.model.robot import load_robot

    robot = load_robot("panda")
    train = realdata.read_placements(list(realdata.DEFAULT_TRAIN))
    test = [p for p in realdata.placements() if p not in realdata.DEFAULT_TRAIN]
    figures = {}
    for flag in (False, True):
        r = calibrate(robot, train, compliance=flag)
        rows = realdata.held_out({"c": r.model.tips}, test)
        figures[flag] = (np.mean([x.consistency["c"] for x in rows]), np.mean([x.distortion["c"] for x in rows]))
    assert figures[True][0] <= figures[False][0] * 1.01 and figures[True][1] <= figures[False][1] * 1.01
    assert figures[True][0] < 0.526e-3 and figures[True][1] < 0.162e-3
