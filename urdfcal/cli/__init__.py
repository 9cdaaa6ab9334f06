"""The command line: the parser and ``main`` (``main``), shared arguments (``arguments``), one module per topic.

``commands`` (calibrate, view, evaluate, simulate, demo, dh, import-sockets), ``export_commands``,
``bag_commands`` (import-bag, import-stream), ``plan_commands`` (plan, assess), ``record_commands``
(record). A sub-command's
module is imported only when that command runs. The CLI prints and handles files; the work is
done by the library.

May import everything. Nothing imports it.
"""

from __future__ import annotations

from .main import main

__all__ = ["main"]
