"""Sub-commands beyond ``dh`` (calibration, simulation, demo); registered by :mod:`urdfcal.cli`."""

from __future__ import annotations


def register(sub) -> None:
    """Add the calibration sub-commands to an argparse sub-parser collection."""
