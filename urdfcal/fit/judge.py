"""The one judge every command asks: the verdict on a session, as ``calibrate`` gives it.

``calibrate``, ``assess``, ``record`` (each live update and its last word) and the Python API say
the word of :func:`judge_session` and nothing else decides: it runs the calibration
(:func:`urdfcal.fit.calibration.calibrate`; a 48-row session takes a fraction of a second) and
returns its verdict (:class:`urdfcal.fit.verdict.Judgement`, decided by
:func:`urdfcal.fit.verdict.decide`), or the refusal calibrate would exit 2 with. Input mistakes
(a distance in millimetres, a label that names no point) are not a verdict: they raise, as they
do in calibrate, before any work.

The words: ``GOOD`` and ``WEAK`` (written), ``NOT-BETTER`` (not written unless asked), and
``REFUSED`` for a session calibrate refuses (too few points or orientations, a degenerate model,
a known distance the data contradict, …), with calibrate's own message.
"""

from __future__ import annotations

from .._records import record
from ..errors import CalibrationError, DataError
from ..model.robot import Robot
from ..session.data import Dataset
from .calibration import Prior, calibrate
from .objective import Progress
from .result import CalibrationResult

REFUSED = "REFUSED"
"""The word for a session calibrate refuses (exit 2, with calibrate's message)."""


@record(frozen=True)
class Judged:
    """A session's verdict: the calibration ``result`` (None when refused) or the ``refusal``
    (calibrate's one-line message)."""

    result: CalibrationResult | None
    refusal: str | None = None

    @property
    def word(self) -> str:
        """``GOOD``, ``WEAK``, ``NOT-BETTER`` or ``REFUSED``."""
        return REFUSED if self.result is None else self.result.quality.verdict_outcome()

    def line(self) -> str:
        """``WORD: …``: the verdict line calibrate prints (its error message when refused)."""
        if self.result is None:
            return f"{REFUSED}: {self.refusal}"
        return self.result.quality.verdict()


def judge_session(robot: Robot, dataset: Dataset, prior: Prior = Prior(), compliance: bool = False,
                  data_errors_refuse: bool = False, progress: Progress | None = None) -> Judged:
    """The verdict ``urdfcal calibrate`` gives on ``dataset`` (the same fit, checks and rule).

    Args:
        compliance: as calibrate's ``--compliance``; progress: as :func:`calibrate`'s.
        data_errors_refuse: a DataError found while fitting (a distance the data contradict, rows
            that are a plan) becomes a ``REFUSED`` verdict instead of being raised — for a live
            judgement of a session still being recorded. Argument errors always raise.

    Raises:
        RobotError, DataError, CalibrationError: the arguments are unusable (as calibrate's
            :func:`urdfcal.fit.calibration.check_arguments`), and a DataError of the data
            unless ``data_errors_refuse``.
    """
    from .calibration import check_arguments

    check_arguments(robot, dataset, prior)
    try:
        return Judged(calibrate(robot, dataset, prior=prior, compliance=compliance, progress=progress))
    except CalibrationError as exc:
        return Judged(None, " ".join(str(exc).split()))
    except DataError as exc:
        if not data_errors_refuse:
            raise
        return Judged(None, " ".join(str(exc).split()))
