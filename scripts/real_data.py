"""Held-out evaluation on the real Franka Panda socket recording shipped in urdfcal/data/mukca-panda_2.

Calibrate on some placements (default front_center + front_left), then on every held-out
placement report consistency (mean over its two sockets of the RMS distance of the computed ball
centres to the socket mean, mm) and distortion (|distance between the socket means − 0.050 m|,
mm), for the nominal model (URDF + pivot TCP fitted on the training placements) and urdfcal.

--compliance adds the columns of ``calibrate(..., compliance=True)``: q_eff = q + c·τ_g(q) with
τ_g from Pinocchio's computeGeneralizedGravity on the URDF inertias, one c per loaded joint,
fitted with the geometry and kept when the evidence favours it (the decision is printed).

Usage: python scripts/real_data.py [--data DIR] [--train a,b] [--compliance]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from urdfcal.fit import realdata
from urdfcal.fit.calibration import calibrate
from urdfcal.model.robot import load_robot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=realdata.DATA_DIR)
    ap.add_argument("--train", default=",".join(realdata.DEFAULT_TRAIN))
    ap.add_argument("--compliance", action="store_true")
    args = ap.parse_args()
    robot = load_robot("panda")
    train_names = args.train.split(",")
    test_names = [p for p in realdata.placements(args.data) if p not in train_names]
    train = realdata.read_placements(train_names, args.data)

    t0 = time.perf_counter()
    result = calibrate(robot, train)
    wall = time.perf_counter() - t0
    models = {"nominal": result.model.nominal_tips, "urdfcal": result.model.tips}
    if args.compliance:
        compliant = calibrate(robot, train, compliance=True)
        models["+compl"] = compliant.model.tips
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
        choice = compliant.quality.compliance
        print(f"compliance {'used' if choice.used else 'not used'} ({choice.reason}, log Bayes factor "
              f"{choice.log_bayes_factor:+.1f}); c [rad/Nm]: "
              + ", ".join(f"{k} {v:+.2e} ± {choice.std.get(k, float('nan')):.1e}" for k, v in choice.values.items()))


if __name__ == "__main__":
    main()
