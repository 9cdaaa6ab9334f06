"""What a person or another stack reads: the 3-D viewer, the HTML report page, plots and vendor exports.

Owns the meshcat viewer and its static page and local server (``viz``), the live recording page
(``record_page``), the report page (``report_page``), the PNG plots (``plots``) and UR kinematics YAML / Craig DH / origin exports
(``exports``), and the joint compliance a URDF cannot carry (``compliance``). Files are published
through :mod:`urdfcal.files`.

May import: :mod:`urdfcal.fit` and everything below it. Not :mod:`urdfcal.design` or the CLI.
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    "build_scene": "viz",
    "static_page": "viz",
    "serve": "viz",
    "render_report_page": "report_page",
    "render_plots": "plots",
    "ur_kinematics": "exports",
    "craig_table": "exports",
    "compliance_table": "compliance",
    "compliance_helper": "compliance",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
