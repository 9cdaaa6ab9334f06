"""urdfcal: kinematic calibration of serial arms from pivot (fixed-point) touches.

Five lines from a URDF and a pivot CSV to a corrected URDF (run from the repository: the CSV is
``examples/ur5_pivots.csv``, a simulated UR5 session)::

    import urdfcal
    robot = urdfcal.load_robot("ur5")  # or load_robot("arm.urdf", base_frame="base_link", tool_frame="tool0")
    session = urdfcal.read_session("examples/ur5_pivots.csv", robot, distances=[("p0", "p1", 1.0621186059199124), ("p1", "p2", 0.5590437336043317)])
    result = urdfcal.calibrate(robot, session)
    result.write_urdf("ur5_calibrated.urdf")
    print(result.summary())

Conventions, once for the whole library: lengths in metres, angles in radians; ``T_a_b`` is the
4×4 homogeneous pose of frame b expressed in frame a (``T_a_c = T_a_b @ T_b_c``); tips and fixed
points are in the robot's base frame, the tool tip (TCP) in the tool frame; arrays of samples
are (N, ...) with N the number of samples, chain angles (N, n) in the chain's joint order.

The names in ``__all__`` are the public API; they are imported on first use, so ``import
urdfcal`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    # robots
    "load_robot": "model.robot", "Robot": "model.robot", "LoadOptions": "model.robot", "list_profiles": "model.robot",
    # sessions
    "read_session": "session.data", "Dataset": "session.data", "Distance": "session.data", "read_csv": "session.data", "write_csv": "session.data",
    "read_socket_folders": "session.sockets",
    # calibration
    "calibrate": "fit.calibration", "Prior": "fit.calibration",
    "judge_session": "fit.judge", "Judged": "fit.judge", "Judgement": "fit.verdict",
    "CalibrationResult": "fit.result", "CalibratedModel": "fit.result", "Uncertainty": "fit.result", "SolveSummary": "fit.result",
    "Scatter": "fit.result", "Quality": "fit.result", "Rejection": "fit.result",
    # kinematics and DH
    "DHChain": "model.dh", "chain_from_robot": "model.dh", "dh_table": "model.dh", "model_tips": "fit.cost",
    # judging a model
    "consistency": "fit.evaluate", "Consistency": "fit.evaluate",
    "simulate_session": "design.simulate", "held_out_error": "design.simulate",
    # errors
    "UrdfcalError": "errors", "RobotError": "errors", "DataError": "errors", "CalibrationError": "errors",
}
_RENAMED = {"dh_table": "table"}

__all__ = sorted(_EXPORTS) + ["__version__"]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time names load lazily
    from .design.simulate import held_out_error, simulate_session
    from .errors import CalibrationError, DataError, RobotError, UrdfcalError
    from .fit.calibration import Prior, calibrate
    from .fit.cost import model_tips
    from .fit.evaluate import Consistency, consistency
    from .fit.judge import Judged, judge_session
    from .fit.result import CalibratedModel, CalibrationResult, Quality, Rejection, Scatter, SolveSummary, Uncertainty
    from .fit.verdict import Judgement
    from .model.dh import DHChain, chain_from_robot
    from .model.dh import table as dh_table
    from .model.robot import LoadOptions, Robot, list_profiles, load_robot
    from .session.data import Dataset, Distance, read_csv, read_session, write_csv
    from .session.sockets import read_socket_folders


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'urdfcal' has no attribute '{name}'")
    value = getattr(importlib.import_module(f".{module}", __name__), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
