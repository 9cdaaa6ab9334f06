"""One self-contained HTML report of a calibration: the JSON report's numbers in readable form,
the plots (SVG, :mod:`urdfcal.outputs.svg_plots`; PNG also shown) and the 3-D view (inlined),
no network needed.

Pure text in, text out: :func:`render_report_page` takes the report dict of
:func:`urdfcal.fit.report.build_report`, the plots' bytes and the view's HTML.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path


def _e(v) -> str:
    return html.escape(str(v))


def _mm(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def _table(head: list[str], rows: list[list], cls: str = "") -> str:
    th = "".join(f"<th>{_e(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><tr>{th}</tr>{body}</table>'


def _damped_words(d: dict) -> str:
    """A damped direction in words: its main parameters and how much the data saw of it."""
    parts = [f"{_e(c['name'])} ({c['weight']:+.2f})" for c in d["components"]]
    return (f"the data carry {d['data_to_prior']:.2f}&times; the prior's information along "
            + " + ".join(parts) + ": held near nominal by the tolerances")


PAGE_CSS = """
body { font-family: sans-serif; margin: 20px auto; max-width: 1100px; color: #222; }
h1 { font-size: 22px; } h2 { font-size: 17px; margin-top: 26px; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 13px; margin: 6px 0; }
td, th { border: 1px solid #ddd; padding: 3px 8px; text-align: right; }
td:first-child, th:first-child { text-align: left; }
.verdict { font-size: 16px; padding: 8px 12px; border-radius: 6px; background: #e8f5e9; }
.verdict.weak { background: #fdecea; }
img { max-width: 100%; border: 1px solid #eee; margin: 4px 0; }
iframe { width: 100%; height: 640px; border: 1px solid #ccc; }
.small { font-size: 12px; color: #555; }
table.left td, table.left th { text-align: left; }
"""


def shown_path(path: str, folder: Path) -> str:
    """A path as a mailed page shows it: relative to ``folder`` (the working folder) when inside
    it, else the file name alone (no home folders or virtual environments in a report)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(folder.resolve()))
    except (ValueError, OSError):
        return p.name


def render_report_page(report: dict, figures: dict[str, bytes], view_html: str, title: str,
                       folder: Path | None = None) -> str:
    """The report page (HTML text). ``figures``: plot file name -> its bytes, SVG (``.svg``) or
    PNG (shown in order);
    ``view_html``: the self-contained 3-D page, embedded as an iframe's ``srcdoc``; ``folder``:
    paths are shown relative to it (default the working folder), see :func:`shown_path`."""
    r = report
    folder = Path.cwd() if folder is None else folder
    v = r["verdict"]
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_e(title)}</title><style>{PAGE_CSS}</style></head><body>",
           f"<h1>{_e(title)}</h1>",
           f"<p class='small'>robot {_e(r['robot'])} ({_e(shown_path(r['urdf'], folder))}), "
           f"chain {_e(r['base_frame'])} &rarr; {_e(r['tool_frame'])}; "
           f"{r['samples']} samples on {r['points']} points</p>",
           f"<p class='verdict{' weak' if v['weak'] else ''}' id='verdict'>{_e(v['text'])}</p>",
           "<h2>Before / after</h2>",
           _table(["quantity", "nominal", "calibrated"], [
               ["RMS scatter [mm]", _mm(r["rms_scatter_before_mm"]), _mm(r["rms_scatter_after_mm"])],
               ["criterion J [m&sup2;]", f"{r['criterion_before']:.6e}", f"{r['criterion_after']:.6e}"],
               ["predicted workspace RMS [mm]", _mm(r["nominal_workspace_rms_mm"]), _mm(r["predicted_workspace_rms_mm"])],
           ]),
           f"<p>predicted tip error {_mm(r['predicted_tip_rms_mm'])} mm RMS; noise estimate {_mm(r['noise_sigma_mm'])} mm per axis; "
           f"{'converged' if r['converged'] else 'NOT converged'} in {r['iterations']} iterations, condition number "
           f"{r['condition_number']:.3g}; TCP in {_e(r['tool_frame'])}: [{', '.join(f'{x:.6f}' for x in r['tcp'])}] m</p>",
           "<h2>Per point</h2>",
           _table(["point", "samples", "RMS before [mm]", "RMS after [mm]"],
                  [[_e(p["label"]), p["samples"], _mm(p["rms_before_mm"]), _mm(p["rms_after_mm"])] for p in r["per_point"]])]
    out.append("<h2>Known distances</h2>")
    if r["distances"]:
        out.append(_table(["points", "given [m]", "error before [mm]", "error after [mm]"],
                          [[f"{_e(d['a'])} &ndash; {_e(d['b'])}", f"{d['metres']:.6f}", f"{d['error_before_mm']:+.4f}",
                            f"{d['error_after_mm']:+.4f}"] for d in r["distances"]]))
    else:
        out.append("<p>none given (the overall scale rests on the nominal lengths)</p>")
    out.append("<h2>Parameters</h2>")
    out.append(f"<p>scale: {_e(r['scale'])}; identified ({len(r['identified'])}): {_e(', '.join(r['identified']))}</p>")
    if r["fixed"]:
        out.append(_table(["held parameter", "reason"], [[_e(f["name"]), _e(f["reason"])] for f in r["fixed"]], "left"))
    out.append(_table(["parameter", "nominal [m or rad]", "estimate", "std"],
                      [[_e(p["name"]), f"{p['nominal']:.6g}", f"{p['estimate']:.6g}", f"{p['std']:.3g}"] for p in r["parameters"]]))
    if r.get("prior_scale"):
        out.append("<p>prior scale (chosen by the data, &times; the stated tolerances): "
                   + ", ".join(f"{_e(k)} {val:.2f}" for k, val in r["prior_scale"].items()) + "</p>")
    out.append("<h2>Weakly observed directions</h2>")
    out.append("<ul>" + "".join(f"<li>{_damped_words(d)}</li>" for d in r["damped"]) + "</ul>" if r["damped"]
               else "<p>none: the data determine every identified direction better than the prior</p>")
    out.append("<h2>Rejected rows</h2>")
    if r["rejections"]:
        out.append(_table(["CSV line", "point", "stage", "distance [mm]", "reason"],
                          [[o["line"], _e(o["point"]), _e(o["stage"]), f"{o['distance_mm']:.4f}", _e(o["reason"])]
                           for o in r["rejections"]], "left"))
    else:
        out.append("<p>none</p>")
    if r["notes"]:
        out.append("<h2>Notes</h2><ul>" + "".join(f"<li>{_e(n)}</li>" for n in r["notes"]) + "</ul>")
    out.append("<h2>Plots</h2>")
    for name, data in figures.items():
        mime = "image/svg+xml" if name.lower().endswith(".svg") else "image/png"
        out.append(f"<div><img alt='{_e(name)}' src='data:{mime};base64,{base64.b64encode(data).decode('ascii')}'></div>")
    out.append("<h2>3-D view</h2><p class='small'>drag to rotate, scroll to zoom; the slider in its legend sets the magnification</p>")
    out.append(f"<iframe title='3-D view' srcdoc=\"{html.escape(view_html, quote=True)}\"></iframe>")
    out.append("</body></html>\n")
    return "\n".join(out)
