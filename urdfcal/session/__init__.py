"""Session data: what was recorded, as joint angles labelled by the point touched.

Owns the :class:`Dataset` and its CSV format (``data``), known distances, socket-plate folders
(``sockets``), ROS bags and joint streams (``bags``), the detection of held poses in a stream
(``holds``, batch and live) and live joint-state sources: stdin, a Franka arm (``live``).

May import: :mod:`urdfcal.model`, :mod:`urdfcal.files`, :mod:`urdfcal.errors`.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "Dataset": "data",
    "Distance": "data",
    "read_session": "data",
    "read_csv": "data",
    "write_csv": "data",
    "read_socket_folders": "sockets",
    "read_distances": "sockets",
    "JointStream": "bags",
    "read_bag": "bags",
    "read_stream_csv": "bags",
    "find_holds": "holds",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
