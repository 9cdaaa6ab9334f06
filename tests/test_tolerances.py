"""Tolerances in URDF terms: the origin Jacobian A of the DH conversion against central differences
of ``chain_from_robot`` itself and against the true arm's kinematics, Σ_φ = A Σ_p Aᵀ against the
empirical covariance of perturbed arms, and the flags and profile tables that state them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from urdfcal.cli.main import main
from urdfcal.design import simulate
from urdfcal.errors import CalibrationError, RobotError
from urdfcal.fit.calibration import Prior
from urdfcal.fit.tolerances import OriginTolerances, PriorCovariance, origin_jacobian, whitening
from urdfcal.model import dh
from urdfcal.model.robot import load_robot

ANGLE_FIELDS = np.array([True, False, False, True, True])


def _wrap(a):
    return np.remainder(a + np.pi, 2 * np.pi) - np.pi


def _default_tolerances(n):
    return OriginTolerances(np.full(n, 1e-3), np.full(n, np.deg2rad(0.1)), np.full(n, np.deg2rad(0.3)))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_origin_jacobian_matches_central_differences_of_chain_from_robot(name):
    """Each column of A against (chain_from_robot(origin·exp6(+εe)) − chain_from_robot(origin·exp6(−εe)))/2ε."""
    robot = load_robot(name)
    chain = dh.chain_from_robot(robot)
    A = origin_jacobian(robot, chain)
    n, eps = robot.n_joints, 1e-6
    mask = chain.structural_mask().ravel()
    worst = 0.0
    for k, jid in enumerate(robot.joint_ids):
        for i in range(6):
            out = []
            for sign in (1.0, -1.0):
                e = np.zeros(6)
                e[i] = sign * eps
                model = robot.model.copy()
                model.jointPlacements[jid] = model.jointPlacements[jid] * pin.exp6(pin.Motion(e))
                out.append(dh.chain_from_robot(dataclasses.replace(robot, model=model)).params.ravel())
            d = out[0] - out[1]
            ang = np.tile(ANGLE_FIELDS, n)
            d[ang] = _wrap(d[ang])
            fd = np.where(mask, d / (2 * eps), 0.0)
            worst = max(worst, float(np.max(np.abs(fd - A[:, 7 * k + i]))))
    assert worst < 1e-7
    assert np.max(np.abs(A)) > 0.1  # not trivially zero


@pytest.mark.parametrize("name", ["kinova", "z1"])
def test_origin_jacobian_reproduces_the_perturbed_arm(name):
    """Arms whose common normals sit at 90° (θ = ±90°, where chain_from_robot may flip a normal):
    the nominal chain with φ₀ + A p reproduces the tool poses of the arm whose origins are off by
    p, up to the base and tool transforms chain_from_robot finds for it, to second order."""
    robot = load_robot(name)
    chain = dh.chain_from_robot(robot)
    A = origin_jacobian(robot, chain)
    rng = np.random.default_rng(5)
    truth = simulate.perturb(robot, rng, scale=0.01)  # 10 µm, 0.001°: second order ~1e-10
    p = np.concatenate([[*e["translation"], *e["rotation"], e["offset"]] for e in truth.errors.values()])
    true_chain = dh.chain_from_robot(dataclasses.replace(robot, model=truth.model))
    angles = robot.random_angles(rng, 20)
    T_true = robot.frame_poses(angles, truth.model)
    params = chain.params + (A @ p).reshape(-1, 5)
    left = true_chain.T_base_dh0 @ np.linalg.inv(chain.T_base_dh0)
    right = np.linalg.inv(chain.T_dhn_tool) @ true_chain.T_dhn_tool
    T_lin = left @ dh.forward_kinematics(chain, params, angles) @ right
    T_nom = left @ dh.forward_kinematics(chain, chain.params, angles) @ right
    first = np.max(np.abs(T_nom - T_true)[:, :3, :])
    second = np.max(np.abs(T_lin - T_true)[:, :3, :])
    assert first > 1e-5
    assert second < 1e-3 * first


def test_prior_covariance_matches_perturbed_draws_ur5():
    """Σ_φ against the covariance of chain_from_robot over perturb's draws (the issue's UR5 figures:
    d spreads 1.0–2.2 mm, θ 0.33–0.41° over 400 draws), and its values from A."""
    robot = load_robot("ur5")
    chain = dh.chain_from_robot(robot)
    n = robot.n_joints
    S = PriorCovariance.of(origin_jacobian(robot, chain), _default_tolerances(n)).total()
    rng = np.random.default_rng(0)
    draws = np.array([dh.chain_from_robot(dataclasses.replace(robot, model=simulate.perturb(robot, rng).model)).params.ravel()
                      for _ in range(300)])
    D = draws - chain.params.ravel()
    ang = np.tile(ANGLE_FIELDS, n)
    D[:, ang] = _wrap(D[:, ang])
    emp = np.cov(D.T)
    moved = np.sqrt(np.diag(S)) > 1e-7
    ratio = np.sqrt(np.diag(emp)[moved] / np.diag(S)[moved])
    assert np.all((ratio > 0.85) & (ratio < 1.15))  # 300 draws: a std's sampling error is ~4 %
    sd = np.sqrt(np.diag(S)).reshape(n, 5)
    d = sd[~chain.hayati, dh.D] * 1e3
    theta = np.rad2deg(sd[:, dh.THETA])
    assert 0.95 < d.min() and d.max() < 2.1 and 0.3 < theta.min() and theta.max() < 0.4
    corr_emp = emp[np.ix_(moved, moved)] / np.sqrt(np.outer(np.diag(emp)[moved], np.diag(emp)[moved]))
    corr = S[np.ix_(moved, moved)] / np.sqrt(np.outer(np.diag(S)[moved], np.diag(S)[moved]))
    assert np.max(np.abs(corr - corr_emp)) < 0.25  # 300 draws: correlation's sampling error ≈ 0.06
    assert np.max(np.abs(corr - np.eye(len(corr)))) > 0.15  # correlated (UR5: up to 0.17), not diagonal


def test_whitening_inverts_and_holds_unspanned_directions():
    rng = np.random.default_rng(1)
    B = rng.normal(size=(5, 5))
    C = B @ B.T + 0.1 * np.eye(5)
    W, Lam = whitening(C)
    assert np.allclose(Lam, np.linalg.inv(C), rtol=1e-8, atol=1e-10)
    assert np.allclose(W @ C @ W.T, np.eye(5), atol=1e-8)
    v = np.array([1.0, -1.0, 0.0])  # C2 does not span v
    C2 = np.eye(3) - np.outer(v, v) / 2
    _, Lam2 = whitening(C2)
    assert v @ Lam2 @ v / 2 > 1e5  # held near nominal, not freed


def test_prior_resolves_profile_and_overrides(tmp_path):
    toml = tmp_path / "ur5_tol.toml"
    toml.write_text('urdf = "ur5"\nbase_frame = "base"\ntool_frame = "tool0"\n'
                    '[tolerances]\nxyz_mm = 2.0\n[tolerances.joints.elbow_joint]\nrpy_deg = 0.5\n')
    robot = load_robot(str(toml))
    tol = Prior().origin_tolerances(robot)
    assert np.allclose(tol.translation, 2e-3)
    assert np.allclose(tol.rotation, np.deg2rad([0.1, 0.1, 0.5, 0.1, 0.1, 0.1]))
    tol = Prior(xyz=5e-4, joints={"wrist_1_joint": {"offset": 1e-3}}).origin_tolerances(robot)
    assert np.allclose(tol.translation, 5e-4) and tol.offset[3] == 1e-3 and tol.offset[0] == pytest.approx(np.deg2rad(0.3))
    with pytest.raises(RobotError, match="no joint of the chain.*shoulder_pan_joint"):
        Prior(joints={"elbow": {"xyz": 1e-3}}).origin_tolerances(robot)
    for bad in (0.0, -1e-3, float("nan"), float("inf"), 1e-9):
        with pytest.raises(CalibrationError, match="xyz"):
            Prior(xyz=bad)


@pytest.mark.parametrize("table, message", [
    ("[tolerances.joints.elbow]\nxyz_mm = 1.0\n", r"'elbow', which is no joint of the chain \(chain joints: shoulder_pan_joint"),
    ("[tolerances]\nxyz = 1.0\n", "unknown key 'xyz'"),
    ("[tolerances]\nrpy_deg = -0.1\n", "rpy_deg = -0.1: a tolerance must be a positive finite number"),
    ("[tolerances]\noffset_deg = 1e-9\n", "below 1e-06"),
    ("[tolerances.joints.elbow_joint]\ntwist = 1\n", "unknown key 'twist'"),
])
def test_profile_tolerance_errors(tmp_path, table, message):
    toml = tmp_path / "bad.toml"
    toml.write_text('urdf = "ur5"\nbase_frame = "base"\ntool_frame = "tool0"\n' + table)
    with pytest.raises(RobotError, match=message):
        load_robot(str(toml))


@pytest.mark.parametrize("argv, message", [
    (["--tolerance-xyz-mm", "0"], "--tolerance-xyz-mm 0: a tolerance must be a positive finite number"),
    (["--tolerance-rpy-deg", "-1"], "--tolerance-rpy-deg -1: a tolerance must be"),
    (["--tolerance-offset-deg", "nan"], "--tolerance-offset-deg nan: a tolerance must be"),
    (["--tolerance-xyz-mm", "inf"], "--tolerance-xyz-mm inf: a tolerance must be"),
    (["--tolerance-xyz-mm", "1e-6"], "--tolerance-xyz-mm 1e-06: below 1e-06"),
    (["--prior-length-mm", "2"], "--prior-length-mm is gone.*use --tolerance-xyz-mm"),
    (["--prior-twist-deg", "0.1"], "use --tolerance-rpy-deg"),
    (["--prior-offset-deg", "0.3"], "use --tolerance-offset-deg"),
])
def test_tolerance_flags(tmp_path, capsys, argv, message):
    data = tmp_path / "data.csv"
    data.write_text("point,a\n")
    out = tmp_path / "out.urdf"
    try:
        rc = main(["calibrate", "ur5", "--data", str(data), "--out", str(out), *argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and not out.exists()
    import re

    assert re.search(message, err[0]), err[0]


def test_planner_uses_the_fits_prior_and_asks_for_two_pairs():
    """The planner's prior information is Σ_SS⁻¹ of the fit's own Σ_φ; three or more points get two
    distances (p0-p1, p1-p2), each adding its information."""
    from urdfcal.design.plan import Design, distance_information, distance_pairs
    from urdfcal.fit.calibration import PriorModel

    robot = load_robot("ur5")
    chain = dh.chain_from_robot(robot)
    design = Design.of(robot, chain, Prior(), has_distance=True)
    model = PriorModel.of(robot, chain, Prior())
    k = design.kinematic
    cols = design.columns[k]
    C = model.covariance.total()[np.ix_(cols, cols)] / np.outer(model.scales[cols], model.scales[cols])
    moved = np.diag(C) > 1e-6  # the last link's a, α: no origin error moves them (held)
    info = design.prior[np.ix_(k, k)]
    assert np.allclose(np.linalg.inv(info)[np.ix_(moved, moved)], C[np.ix_(moved, moved)], rtol=1e-5, atol=1e-8)
    assert distance_pairs(2) == [(0, 1)] and distance_pairs(3) == [(0, 1), (1, 2)]
    rng = np.random.default_rng(0)
    pts, means = rng.normal(size=(3, 3)), [rng.normal(size=(3, 4)) for _ in range(3)]
    both = distance_information(pts, means, [5, 5, 5], 1e-4, [(0, 1), (1, 2)])
    one = distance_information(pts, means, [5, 5, 5], 1e-4, [(0, 1)]) + distance_information(pts, means, [5, 5, 5], 1e-4,
                                                                                              [(1, 2)])
    assert np.allclose(both, one) and np.linalg.matrix_rank(both) == 2
