"""The fit: from a session to calibrated parameters, and the judgement of them.

Owns the pivot TCP (``pivot``), the tip model and its Jacobian (``cost``), the objective and
Levenberg–Marquardt (``objective``, ``lm``), what is identifiable (``identify``), screening and
robust weights (``screen``, ``outliers``), a plan is not a recording (``plausible``), the prior
in URDF terms (``tolerances``: Σ_φ from joint-origin tolerances), the statistical checks and
evidence (``checks``), leave-one-point-out cross-validation (``crossval``), the three-outcome
verdict (``verdict``: the one rule), the judge every command asks (``judge``), the calibration pipeline (``calibration``), its grouped result
(``result``), the JSON report built from a result (``report``) and consistency figures for real
data (``evaluate``, ``realdata``).

May import: :mod:`urdfcal.session`, :mod:`urdfcal.model`, :mod:`urdfcal.files`, :mod:`urdfcal.errors`.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "calibrate": "calibration",
    "judge_session": "judge",
    "Judged": "judge",
    "Judgement": "verdict",
    "Prior": "calibration",
    "CalibrationResult": "result",
    "pivot_tcp": "pivot",
    "PivotProblem": "cost",
    "ChainKinematics": "cost",
    "model_tips": "cost",
    "consistency": "evaluate",
    "Consistency": "evaluate",
    "build_report": "report",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
