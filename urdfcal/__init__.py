"""urdfcal: kinematic calibration of serial arms from pivot (fixed-point) touches.

Lengths are in metres and angles in radians throughout the library.
"""

__version__ = "0.1.0"
