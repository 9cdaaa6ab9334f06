"""Exception classes. Each carries a one-line message naming what is at fault."""


class UrdfcalError(Exception):
    """Base class of every error urdfcal raises on bad input or an impossible task."""


class RobotError(UrdfcalError):
    """The URDF, profile, frames or chain cannot be used."""


class DataError(UrdfcalError):
    """A dataset (CSV) or a known distance is malformed or inconsistent with the robot."""


class CalibrationError(UrdfcalError):
    """The session cannot determine what was asked (TCP, parameters)."""


class OutputError(UrdfcalError):
    """An output path cannot be written as asked (exists, is an input, not a regular file...)."""
