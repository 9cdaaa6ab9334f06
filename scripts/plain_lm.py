"""The straightforward method, as a reference: scipy LM over 6-DoF errors of every chain joint
placement plus the tip, finite-difference Jacobian, same residuals as urdfcal (centred tips and
known-distance rows). Used by scripts/accuracy.py and scripts/benchmark.py."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from urdfcal.design.simulate import TrueRobot
from urdfcal.fit.cost import PivotProblem
from urdfcal.fit.pivot import pivot_tcp
from urdfcal.model.robot import Robot
from urdfcal.session.data import Dataset


def _model(robot: Robot, delta: np.ndarray) -> pin.Model:
    model = robot.model.copy()
    for jid, d in zip(robot.joint_ids, delta):
        model.jointPlacements[jid] = robot.model.jointPlacements[jid] * pin.exp6(pin.Motion(d[:3], d[3:]))
    return model


def plain_calibrate(robot: Robot, ds: Dataset, max_nfev: int | None = None):
    """Fit; returns (TrueRobot-like estimate with .tips(robot, angles), scipy result)."""
    problem = PivotProblem.from_dataset(ds)
    n = robot.n_joints
    tcp0, _, _ = pivot_tcp(robot.frame_poses(ds.angles), ds.group, ds.n_points)

    def residuals(z):
        T = robot.frame_poses(ds.angles, _model(robot, z[: 6 * n].reshape(n, 6)))
        x = T[:, :3, :3] @ z[6 * n :] + T[:, :3, 3]
        return problem.residuals(x)[0]

    z0 = np.concatenate([np.zeros(6 * n), tcp0])
    sol = least_squares(residuals, z0, method="lm", jac="2-point", max_nfev=max_nfev)
    model = _model(robot, sol.x[: 6 * n].reshape(n, 6))
    return TrueRobot(model, sol.x[6 * n :], {}), sol
