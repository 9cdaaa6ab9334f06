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


def did_you_mean(name: str, candidates) -> str:
    """``"; did you mean 'x'?"`` for the candidate names closest to a mistyped ``name`` (case
    ignored; up to two), or ``""`` when none is close. For the one-line messages above."""
    import difflib  # only for a message

    by_lower: dict[str, str] = {}
    for c in candidates:
        by_lower.setdefault(str(c).lower(), str(c))
    close = difflib.get_close_matches(str(name).lower(), list(by_lower), n=2, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(by_lower[c]) for c in close)}?" if close else ""
