"""Designing sessions before a robot is touched: simulated arms and sessions, and planning.

Owns the simulated truth (``simulate``: perturbed arms, sessions, held-out errors), simulated joint
streams (``recording``), the session planner and linearised assessment (``plan``), and live
recording: capturing held poses against a plan (``capture``) and the simulated operator that
rehearses a plan (``rehearsal``).

May import: :mod:`urdfcal.fit` and everything below it. Not :mod:`urdfcal.outputs` or the CLI.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "simulate_session": "simulate",
    "held_out_error": "simulate",
    "perturb": "simulate",
    "TrueRobot": "simulate",
    "simulate_recording": "recording",
    "plan_session": "plan",
    "PlanRequest": "plan",
    "assess": "plan",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
