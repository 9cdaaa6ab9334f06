"""The part of a calibration a URDF cannot carry: joint compliance under gravity, written beside it.

When ``calibrate(..., compliance=True)`` keeps compliance (the evidence favours it,
:mod:`urdfcal.fit.calibration`), the model is ``q_model = q + c ⊙ τ_g(q)``: each chain joint
yields to gravity by its compliance c [rad/Nm; m/N for a prismatic joint] times its gravity torque
τ_g [Nm; N] from the URDF's inertias on the *nominal* joint placements, as the fit computes it
(gravity along −z of the URDF's root, Pinocchio's ``computeGeneralizedGravity``; joints outside
the chain at urdfcal's reference values), and the
URDF's geometry is evaluated at ``q_model``. The corrected URDF is that geometry; the compliances
go into two files beside it:

- ``<stem>.compliance.json``: the joints (chain order), c and its standard deviation, the
  nominal chain joint placements the torques are computed on (xyz + quaternion x y z w), the
  reference values of the other joints, the URDF they belong with and the model's formula;
- ``<stem>_compliance.py``: a standalone Pinocchio helper (numpy, pinocchio, json; no urdfcal)
  with ``Compliance().model_angles(q)`` (encoder angles → the angles the URDF's kinematics take)
  and ``Compliance().encoder_angles(q_model)`` (the inverse, by fixed-point iteration: what to
  command for a pose solved on the URDF).

Pure functions: text out; the CLI publishes it (:mod:`urdfcal.files`).
"""

from __future__ import annotations

import json
from pathlib import Path

import pinocchio as pin

from ..fit.result import CalibrationResult
from ..model.robot import Robot

FORMULA = "q_model = q + c * tau_g(q)"
"""The model the files describe (c per chain joint, τ_g the URDF's gravity torques at q)."""


def compliance_names(out: Path) -> tuple[Path, Path]:
    """The JSON table and the helper written beside the corrected URDF ``out``."""
    return out.with_name(f"{out.stem}.compliance.json"), out.with_name(f"{out.stem}_compliance.py")


def compliance_table(robot: Robot, result: CalibrationResult, urdf_name: str) -> str:
    """The JSON text of the compliance kept by ``result`` (which must have one), for the corrected
    URDF named ``urdf_name`` (a file name, read beside the table)."""
    choice = result.quality.compliance
    c = result.model.compliance
    if c is None or choice is None or not choice.used:
        raise ValueError("compliance_table: this calibration kept no joint compliance")
    chain = set(robot.joint_ids)
    model = robot.model
    others = {}
    for jid in range(1, model.njoints):
        if jid in chain or model.joints[jid].nq == 0:
            continue
        iq, nq = model.joints[jid].idx_q, model.joints[jid].nq
        others[model.names[jid]] = [float(v) for v in robot.q_reference[iq: iq + nq]]
    nominal = {}
    for jid in robot.joint_ids:
        M = model.jointPlacements[jid]
        nominal[model.names[jid]] = [float(v) for v in M.translation] + [float(v) for v in pin.Quaternion(M.rotation).coeffs()]
    table = {
        "written_by": "urdfcal",
        "robot": robot.name,
        "urdf": urdf_name,
        "model": FORMULA,
        "gravity": "the URDF's inertias on the nominal joint placements below (the fit's), gravity 9.81 m/s^2 "
                   "along -z of the URDF's root (Pinocchio's computeGeneralizedGravity)",
        "gravity_placements": nominal,
        "units": "rad/Nm (m/N for a prismatic joint)",
        "joints": list(robot.joint_names),
        "compliance": {name: float(v) for name, v in zip(robot.joint_names, c)},
        "std": {name: (float(choice.std[name]) if name in choice.std else None) for name in robot.joint_names},
        "fitted": sorted(choice.values, key=list(robot.joint_names).index),
        "log_bayes_factor": choice.log_bayes_factor,
        "other_joints": others,
    }
    return json.dumps(table, indent=2) + "\n"


def compliance_helper(table_name: str, helper_name: str) -> str:
    """The text of the standalone helper ``helper_name`` that reads the table ``table_name``
    beside it (file names)."""
    return _HELPER.replace("@TABLE@", table_name).replace("@MODULE@", Path(helper_name).stem)


_HELPER = '''"""Joint compliance a URDF cannot carry, written by urdfcal beside the corrected URDF.

The calibrated model is q_model = q + c * tau_g(q): each joint of the chain yields to gravity by
its compliance c [rad/Nm] times its gravity torque tau_g [Nm] (the URDF's inertias on the nominal
joint placements the fit used, stored in the table; gravity along -z of the URDF's root), and the
URDF's kinematics are evaluated at q_model. Needs numpy and pinocchio.

    from @MODULE@ import Compliance
    comp = Compliance()                     # the table @TABLE@ and its URDF, beside this file
    q_model = comp.model_angles(q)          # encoder angles (n,) or (N, n), chain order -> URDF angles
    q = comp.encoder_angles(q_model)        # the inverse: the angles to command for a URDF solution
"""

import json
from pathlib import Path

import numpy as np
import pinocchio as pin

HERE = Path(__file__).resolve().parent


class Compliance:
    def __init__(self, table=HERE / "@TABLE@", urdf=None):
        spec = json.loads(Path(table).read_text())
        self.joints = spec["joints"]
        self.c = np.array([spec["compliance"][j] for j in self.joints])
        self.model = pin.buildModelFromUrdf(str(urdf or Path(table).parent / spec["urdf"]))
        for name, (x, y, z, *quat) in spec["gravity_placements"].items():  # the fit's torques: nominal origins
            self.model.jointPlacements[self.model.getJointId(name)] = pin.SE3(pin.Quaternion(np.array(quat)),
                                                                               np.array([x, y, z]))
        self.data = self.model.createData()
        self.q0 = pin.neutral(self.model)
        for name, value in spec["other_joints"].items():
            j = self.model.joints[self.model.getJointId(name)]
            self.q0[j.idx_q: j.idx_q + j.nq] = value
        self._chain = [self.model.joints[self.model.getJointId(j)] for j in self.joints]

    def gravity_torques(self, q):
        """(N, n) gravity torques [Nm] on the chain joints at chain angles (N, n) [rad] (the fit's:
        self.model has the nominal joint placements; use the URDF itself for its kinematics)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.empty_like(q)
        for i, row in enumerate(q):
            full = self.q0.copy()
            for k, j in enumerate(self._chain):
                if j.nq == 2:  # a continuous joint: (cos, sin)
                    full[j.idx_q: j.idx_q + 2] = np.cos(row[k]), np.sin(row[k])
                else:
                    full[j.idx_q] = row[k]
            tau = pin.computeGeneralizedGravity(self.model, self.data, full)
            out[i] = [tau[j.idx_v] for j in self._chain]
        return out

    def model_angles(self, q):
        """Encoder angles (n,) or (N, n) -> the angles the URDF's kinematics take."""
        q = np.asarray(q, dtype=float)
        return (np.atleast_2d(q) + self.c * self.gravity_torques(q)).reshape(q.shape)

    def encoder_angles(self, q_model, iterations=50, tol=1e-13):
        """The inverse of model_angles: encoder angles whose model angles are q_model."""
        target = np.atleast_2d(np.asarray(q_model, dtype=float))
        q = target.copy()
        for _ in range(iterations):
            new = target - self.c * self.gravity_torques(q)
            done = np.max(np.abs(new - q)) < tol
            q = new
            if done:
                break
        return q.reshape(np.shape(q_model))
'''

