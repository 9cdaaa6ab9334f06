"""The robot model: a URDF or xacro in, the serial chain, its DH/Hayati parameters, a URDF out.

Owns loading (``robot``: files, profiles, example-robot-data names, ``packages``: package:// paths,
``xacro_input``: expressions checked before xacro runs them, ``xmlsafe``: XML that cannot hurt),
UR arms built from their published DH tables (``ur_dh``), the chain's Denavit–Hartenberg
description (``dh``) and the faithful URDF writer (``urdf_writer``).

May import: :mod:`urdfcal.errors`, :mod:`urdfcal.files`. Nothing of sessions, fits or outputs.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "Robot": "robot",
    "LoadOptions": "robot",
    "load_robot": "robot",
    "list_profiles": "robot",
    "DHChain": "dh",
    "chain_from_robot": "dh",
    "PackageResolver": "packages",
    "write_calibrated_urdf": "urdf_writer",
    "render_model_urdf": "urdf_writer",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
