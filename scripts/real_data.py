"""Held-out evaluation on the real Franka Panda socket recording shipped in urdfcal/data/mukca-panda_2.

Calibrate on some placements (default front_center + front_left), then on every held-out
placement report consistency (mean over its two sockets of the RMS distance of the computed ball
centres to the socket mean, mm) and distortion (|distance between the socket means − 0.050 m|,
mm), for the nominal model (URDF + pivot TCP fitted on the training placements) and urdfcal.

--compliance adds the classic joint-compliance experiment: q_eff = q + c·τ_g(q) with τ_g from
Pinocchio's computeGeneralizedGravity on the URDF inertias, one c per joint (not joint 1, whose
axis is vertical, nor the last), fitted jointly with the identified geometry on the kept rows.

Usage: python scripts/real_data.py [--data DIR] [--train a,b] [--compliance]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from urdfcal import dh, realdata
from urdfcal.calibration import Prior, calibrate
from urdfcal.cost import ChainKinematics, PivotProblem
from urdfcal.robot import load_robot


def gravity_torques(robot, angles):
    model, data = robot.model, robot.model.createData()
    cols = [model.joints[j].idx_v for j in robot.joint_ids]
    return np.array([pin.computeGeneralizedGravity(model, data, q)[cols] for q in robot.configurations(angles)])


def fit_compliance(robot, result, prior_scale=1e-3):
    """ML fit of geometry (identified set) + per-joint compliance [rad/Nm], from the calibration."""
    chain, ds = result.model.chain, result.dataset
    n, cols = chain.n, result.selection.identified
    joints = np.arange(1, n - 1)
    tau = gravity_torques(robot, ds.angles)
    problem = PivotProblem.from_dataset(ds)
    scales = Prior().tolerances(n)[cols]
    phi0 = result.model.phi

    def unpack(z):
        phi = phi0.copy()
        phi[cols] += scales * z[: len(cols)]
        c = np.zeros(n)
        c[joints] = z[len(cols) :] * prior_scale
        return phi, c

    def evaluate(z, jacobian):
        phi, c = unpack(z)
        kin = ChainKinematics(robot, chain, ds.angles + tau * c)
        x, J = kin.tips(phi[: 5 * n].reshape(n, 5), phi[5 * n :], jacobian)
        if not jacobian:
            return problem.residuals(x)[0]
        Jc = J[:, :, 5 * joints] * tau[:, None, joints] * prior_scale  # ∂x/∂c_k = τ_k ∂x/∂θ_k
        return problem.residuals(x, np.concatenate([J[:, :, cols] * scales, Jc], axis=2))[1]

    z0 = np.zeros(len(cols) + len(joints))
    sol = least_squares(lambda z: evaluate(z, False), z0, jac=lambda z: evaluate(z, True), method="lm")
    phi, c = unpack(sol.x)
    return phi[: 5 * n].reshape(n, 5), phi[5 * n :], c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=realdata.DATA_DIR)
    ap.add_argument("--train", default=",".join(realdata.DEFAULT_TRAIN))
    ap.add_argument("--compliance", action="store_true")
    args = ap.parse_args()
    robot = load_robot("panda")
    chain = dh.chain_from_robot(robot)
    train_names = args.train.split(",")
    test_names = [p for p in realdata.placements(args.data) if p not in train_names]
    train = realdata.read_placements(train_names, args.data)

    t0 = time.perf_counter()
    result = calibrate(robot, train)
    wall = time.perf_counter() - t0
    models = {
        "nominal": realdata.dh_tips(robot, chain, chain.params, result.model.tcp_nominal),
        "urdfcal": realdata.dh_tips(robot, chain, result.model.params, result.model.tcp),
    }
    if args.compliance:
        params, tcp, c = fit_compliance(robot, result)
        rigid = realdata.dh_tips(robot, chain, params, tcp)
        models["+compl"] = lambda angles: rigid(angles + gravity_torques(robot, angles) * c)
    rows = realdata.held_out(models, test_names, args.data)

    print(f"train: {', '.join(train_names)} ({train.n_samples} samples, {len(result.outliers)} rejected); "
          f"calibration wall time {wall:.2f} s")
    print("consistency / distortion in mm")
    print(f"{'held-out placement':<18} " + " ".join(f"{m + ' cons':>12} {m + ' dist':>12}" for m in models))
    table = np.array([[v for m in models for v in (r.consistency[m], r.distortion[m])] for r in rows]) * 1e3
    for r, values in zip(rows, table):
        print(f"{r.placement:<18} " + " ".join(f"{v:12.3f}" for v in values))
    print(f"{'mean':<18} " + " ".join(f"{v:12.3f}" for v in table.mean(axis=0)))
    if args.compliance:
        print("compliance c [rad/Nm] per joint:", np.array2string(c, precision=2))


if __name__ == "__main__":
    main()
