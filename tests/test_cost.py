"""Residuals, the seed's criterion and the analytic Jacobians against independent references."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from urdfcal.design import simulate
from urdfcal.fit.cost import ChainKinematics, PivotProblem
from urdfcal.fit.pivot import pivot_tcp
from urdfcal.model import dh
from urdfcal.model.robot import load_robot
from urdfcal.session.data import Dataset


def _session(name, seed=0, points=3, orientations=6):
    robot = load_robot(name)
    s = simulate.simulate_session(robot, np.random.default_rng(seed), points=points, orientations=orientations)
    s.dataset = s.dataset.with_distances(simulate.all_distances(s)[:2])
    return robot, s


def _perturbed_params(chain, rng):
    P = chain.params + rng.normal(0, 5e-3, chain.params.shape) * chain.structural_mask()
    P[chain.hayati, dh.BETA] += 3e-3  # off the β = 0 special case
    return P


def test_criterion_equals_brute_force_pairwise_sum():
    rng = np.random.default_rng(0)
    labels = ["a"] * 5 + ["b"] * 3 + ["c"] * 7
    x = rng.normal(size=(len(labels), 3))
    ds = Dataset.from_arrays(np.zeros((len(labels), 1)), labels)
    J, rms = PivotProblem.from_dataset(ds).criterion(x)
    brute = 0.0
    for lab in "abc":
        idx = [i for i, l in enumerate(labels) if l == lab]
        brute += sum(np.sum((x[i] - x[j]) ** 2) for i, j in itertools.combinations(idx, 2))
    assert J == pytest.approx(brute, rel=1e-12)
    idx_a = [i for i, l in enumerate(labels) if l == "a"]
    assert rms[0] == pytest.approx(np.sqrt(np.mean(np.sum((x[idx_a] - x[idx_a].mean(0)) ** 2, axis=1))), rel=1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda", "kinova", "bravo7_no_ee"])
def test_residual_jacobian_matches_central_differences(name):
    robot, s = _session(name)
    chain = dh.chain_from_robot(robot)
    rng = np.random.default_rng(1)
    params, tcp = _perturbed_params(chain, rng), np.array([0.02, -0.01, 0.13])
    kin = ChainKinematics(robot, chain, s.dataset.angles)
    problem = PivotProblem.from_dataset(s.dataset)
    x, J = kin.tips(params, tcp)
    r, Jr = problem.residuals(x, J)
    phi = np.concatenate([params.ravel(), tcp])
    h = 1e-6
    Jfd = np.empty_like(Jr)

    def residuals_at(p):
        xi, _ = kin.tips(p[:-3].reshape(params.shape), p[-3:], jacobian=False)
        return problem.residuals(xi)[0]

    for i in range(len(phi)):
        step = np.zeros_like(phi)
        step[i] = h
        Jfd[:, i] = (residuals_at(phi + step) - residuals_at(phi - step)) / (2 * h)
    scale = np.abs(Jfd).max(axis=0)
    live = scale > 1e-9
    err = np.abs(Jr - Jfd).max(axis=0)
    assert np.all(err[live] / scale[live] <= 1e-6)
    assert np.all(np.abs(Jr[:, ~live]) <= 1e-9)


def test_joint_columns_equal_pinocchio_frame_jacobian():
    """∂x/∂θ_k is joint k's Jacobian column at the tip (Pinocchio, LOCAL_WORLD_ALIGNED)."""
    robot = load_robot("panda")
    chain = dh.chain_from_robot(robot)
    tcp = np.array([0.01, 0.02, 0.1])
    angles = robot.random_angles(np.random.default_rng(2), 5)
    _, J = ChainKinematics(robot, chain, angles).tips(chain.params, tcp)
    model = robot.model.copy()
    fid = model.addFrame(
        pin.Frame("tip", robot.joint_ids[-1], robot.tool_frame_id,
                  model.frames[robot.tool_frame_id].placement * pin.SE3(np.eye(3), tcp), pin.FrameType.OP_FRAME)
    )
    data = model.createData()
    base = robot.base_frame_id
    cols = [model.joints[j].idx_v for j in robot.joint_ids]
    for i, q in enumerate(robot.configurations(angles)):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        Jf = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3, cols]
        R_base = data.oMf[base].rotation  # panda_link0 is the world frame, but be general
        np.testing.assert_allclose(J[i][:, dh.THETA : 5 * chain.n : 5], R_base.T @ Jf, atol=1e-12)


def test_pivot_recovers_true_tcp_and_points():
    robot = load_robot("ur5")
    s = simulate.simulate_session(robot, np.random.default_rng(3), touch_sigma=0.0, encoder_sigma=0.0)
    T = s.truth.tool_poses(robot, s.dataset.angles)
    p, X, spread = pivot_tcp(T, s.dataset.group, s.dataset.n_points)
    np.testing.assert_allclose(p, s.truth.tcp, atol=1e-9)
    np.testing.assert_allclose(X, s.points, atol=1e-9)
    assert spread > np.deg2rad(5)
