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


def _import_helper(path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _urdf_tips(urdf, helper, angles):
    """Tips (N, 3) [m] of the written URDF's ``tcp`` frame at chain angles, by Pinocchio alone."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    data, frame = model.createData(), model.getFrameId("tcp")
    out = []
    for row in angles:
        q = helper.q0.copy()
        for value, joint in zip(row, helper._chain):
            q[joint.idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        out.append(data.oMf[frame].translation.copy())
    return np.array(out)


def test_compliance_written_beside_the_urdf_predicts_the_true_arm(panda, tmp_path, capsys):
    """CLI: with compliance kept, <out>.compliance.json and <out>_compliance.py are written; the
    written URDF evaluated (Pinocchio only) at the helper's model angles is urdfcal's own model to
    1e-9 m, and it predicts the simulated true arm's tips better than the URDF alone."""
    from urdfcal.cli.main import main
    from urdfcal.session.data import write_csv

    s, ds, c = _compliant_session(panda, 11)
    data = tmp_path / "s.csv"
    write_csv(data, ds, panda.joint_names)
    d = ds.distances[0]
    argv = ["calibrate", "panda", "--data", data, "--distance", d.a, d.b, repr(d.metres), "--compliance",
            "--out", tmp_path / "cal.urdf"]
    assert main([str(a) for a in argv]) == 0
    out = capsys.readouterr().out
    assert "wrote " + str(tmp_path / "cal.compliance.json") in out
    helper = _import_helper(tmp_path / "cal_compliance.py").Compliance()
    model = calibrate(panda, ds, compliance=True).model
    np.testing.assert_allclose(helper.c, model.compliance, rtol=1e-9, atol=1e-15)

    angles = panda.random_angles(np.random.default_rng(7), 200)
    ours = _urdf_tips(tmp_path / "cal.urdf", helper, helper.model_angles(angles))
    np.testing.assert_allclose(ours, model.tips(angles), atol=1e-9)
    np.testing.assert_allclose(helper.encoder_angles(helper.model_angles(angles)), angles, atol=1e-12)

    truth = s.truth.tips(panda, angles + c * panda.gravity_torques(angles))
    with_c = np.sqrt(np.mean(simulate.aligned_error(ours, truth) ** 2))
    alone = np.sqrt(np.mean(simulate.aligned_error(_urdf_tips(tmp_path / "cal.urdf", helper, angles), truth) ** 2))
    assert with_c < 0.7 * alone, (with_c, alone)

    # an export of that calibration says the compliance is not in it
    assert main(["export", "panda", "--calibrated", str(tmp_path / "cal.urdf"), "--format", "origins",
                 "--out", str(tmp_path / "o.yaml")]) == 0
    assert "geometry alone: apply the compliance to joint angles with cal_compliance.py" in capsys.readouterr().out

    # an existing table without --force: exit 2, nothing new written, the old table untouched
    (tmp_path / "cal2.compliance.json").write_text("mine")
    argv[-1] = tmp_path / "cal2.urdf"
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and "cal2.compliance.json" in err and "Traceback" not in err
    assert not (tmp_path / "cal2.urdf").exists() and (tmp_path / "cal2.compliance.json").read_text() == "mine"


def test_no_compliance_files_without_compliance(panda, tmp_path):
    from urdfcal.cli.main import main
    from urdfcal.session.data import write_csv

    s = simulate.simulate_session(panda, np.random.default_rng(12), points=5, orientations=12)
    data = tmp_path / "s.csv"
    write_csv(data, s.dataset, panda.joint_names)
    d = simulate.all_distances(s)[0]
    assert main(["calibrate", "panda", "--data", str(data), "--distance", d.a, d.b, repr(d.metres), "--compliance",
                 "--out", str(tmp_path / "cal.urdf")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.urdf", "s.csv"]
