"""The plots of a calibration as SVG text, drawn directly (no matplotlib: its import and layout cost
a second or more, and these are three simple charts): per-point scatter before and after, each
point's tip cloud in 2-D, and the LM convergence curve. The report page and ``--plots`` (its
default format) show these; :mod:`urdfcal.outputs.plots` draws the same figures as PNGs for
``--plots-format png``.

Arrays in, SVG text out (UTF-8 bytes, keyed by file name). Lengths on the charts in mm; tips in
the robot's base frame. Labels are written as escaped text, never markup.
"""

from __future__ import annotations

import html
import re

import numpy as np

SVG_FILES = ("scatter.svg", "clouds.svg", "convergence.svg")
NOMINAL = "#d62728"
CALIBRATED = "#2ca02c"
STAGE_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b")
FONT = "font-family='sans-serif'"
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _text(value) -> str:
    """Text safe inside an SVG element (escaped; characters XML cannot hold dropped)."""
    return html.escape(_NOT_XML.sub("", str(value)), quote=True)


def nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """Ticks at a 1-2-5 step covering [lo, hi] with about ``count`` intervals."""
    if not hi > lo:
        hi = lo + (abs(lo) if lo else 1.0)
    raw = (hi - lo) / count
    power = 10.0 ** np.floor(np.log10(raw))
    step = power * min((m for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw), default=10.0)
    return np.arange(np.floor(lo / step), np.ceil(hi / step) + 0.5) * step


def _fmt(v: float) -> str:
    return f"{v:.6g}" if abs(v) >= 1e-12 else "0"


class _Axes:
    """A linear (or log10) data box mapped onto a pixel rectangle (x0, y0, width, height)."""

    def __init__(self, box, xlim, ylim, logy: bool = False):
        self.x0, self.y0, self.w, self.h = box
        self.xlim, self.ylim, self.logy = xlim, ylim, logy

    def X(self, x) -> np.ndarray:
        lo, hi = self.xlim
        return self.x0 + (np.asarray(x, dtype=float) - lo) / (hi - lo) * self.w

    def Y(self, y) -> np.ndarray:
        lo, hi = self.ylim
        y = np.log10(np.asarray(y, dtype=float)) if self.logy else np.asarray(y, dtype=float)
        return self.y0 + self.h - (y - lo) / (hi - lo) * self.h

    def frame(self) -> str:
        return f"<rect x='{self.x0:.1f}' y='{self.y0:.1f}' width='{self.w:.1f}' height='{self.h:.1f}' fill='none' stroke='#444'/>"

    def yticks(self, ticks, labels) -> str:
        out = []
        for t, lab in zip(ticks, labels):
            y = float(self.Y(t))
            out.append(f"<line x1='{self.x0 - 4:.1f}' x2='{self.x0:.1f}' y1='{y:.1f}' y2='{y:.1f}' stroke='#444'/>"
                       f"<line x1='{self.x0:.1f}' x2='{self.x0 + self.w:.1f}' y1='{y:.1f}' y2='{y:.1f}' stroke='#eee'/>"
                       f"<text x='{self.x0 - 6:.1f}' y='{y + 4:.1f}' text-anchor='end' font-size='11' {FONT}>{_text(lab)}</text>")
        return "".join(out)

    def xticks(self, ticks, labels) -> str:
        y = self.y0 + self.h
        return "".join(f"<line x1='{float(self.X(t)):.1f}' x2='{float(self.X(t)):.1f}' y1='{y:.1f}' y2='{y + 4:.1f}' stroke='#444'/>"
                       f"<text x='{float(self.X(t)):.1f}' y='{y + 16:.1f}' text-anchor='middle' font-size='11' {FONT}>"
                       f"{_text(lab)}</text>" for t, lab in zip(ticks, labels))


def _svg(width: float, height: float, body: list[str], title: str) -> bytes:
    head = (f"<svg xmlns='http://www.w3.org/2000/svg' width='{width:.0f}' height='{height:.0f}' "
            f"viewBox='0 0 {width:.0f} {height:.0f}'><rect width='100%' height='100%' fill='white'/>"
            f"<text x='{width / 2:.1f}' y='18' text-anchor='middle' font-size='14' {FONT}>{_text(title)}</text>")
    return (head + "".join(body) + "</svg>\n").encode("utf-8")


def _legend(x: float, y: float, entries) -> str:
    return "".join(f"<rect x='{x:.1f}' y='{y + 16 * i - 9:.1f}' width='12' height='10' fill='{c}'/>"
                   f"<text x='{x + 16:.1f}' y='{y + 16 * i:.1f}' font-size='11' {FONT}>{_text(name)}</text>"
                   for i, (name, c) in enumerate(entries))


def scatter_svg(labels, rms_before, rms_after) -> bytes:
    """Bars of each point's RMS distance to its mean [m in, mm drawn], nominal and calibrated."""
    before, after = np.asarray(rms_before, dtype=float) * 1e3, np.asarray(rms_after, dtype=float) * 1e3
    G = len(labels)
    width = max(520.0, 46.0 * G + 120)
    ticks = nice_ticks(0.0, float(max(before.max(initial=0), after.max(initial=0))) * 1.05 or 1.0)
    ax = _Axes((70, 34, width - 90, 240), (-0.5, G - 0.5), (0.0, float(ticks[-1])))
    body = [ax.frame(), ax.yticks(ticks, [_fmt(t) for t in ticks])]
    bar = 0.4 * ax.w / max(G, 1)
    for g, lab in enumerate(labels):
        for value, colour, shift, model in ((before[g], NOMINAL, -1, "nominal"), (after[g], CALIBRATED, 0, "calibrated")):
            x, top = float(ax.X(g)) + shift * bar, float(ax.Y(value))
            body.append(f"<rect class='bar {model}' data-mm='{value:.6g}' x='{x:.2f}' y='{top:.2f}' width='{bar:.2f}' "
                        f"height='{ax.y0 + ax.h - top:.2f}' fill='{colour}'/>")
        x, y = float(ax.X(g)), ax.y0 + ax.h + 12
        body.append(f"<text x='{x:.1f}' y='{y:.1f}' font-size='11' text-anchor='end' transform='rotate(-45 {x:.1f} {y:.1f})' "
                    f"{FONT}>{_text(lab)}</text>")
    body.append(f"<text x='16' y='{ax.y0 + ax.h / 2:.1f}' font-size='11' text-anchor='middle' "
                f"transform='rotate(-90 16 {ax.y0 + ax.h / 2:.1f})' {FONT}>RMS distance to point mean [mm]</text>")
    body.append(_legend(ax.x0 + ax.w - 90, ax.y0 + 14, (("nominal", NOMINAL), ("calibrated", CALIBRATED))))
    longest = max((len(str(lab)) for lab in labels), default=1)
    return _svg(width, ax.y0 + ax.h + 24 + 6.0 * min(longest, 30), body, "Tip scatter per fixed point")


def clouds_svg(labels, tips_before, tips_after, group) -> bytes:
    """Each point's computed tips about their own mean, x-y projection [m in, mm drawn], one
    panel per point with equal axes, nominal and calibrated."""
    group = np.asarray(group)
    G = len(labels)
    cols = max(min(G, 4), 1)
    rows = int(np.ceil(G / cols)) if G else 1
    size, pad = 200.0, 58.0
    body = []
    for g, lab in enumerate(labels):
        clouds = [(np.asarray(t, dtype=float)[group == g] - np.asarray(t, dtype=float)[group == g].mean(axis=0)) * 1e3
                  for t in (tips_before, tips_after)]
        half = max(float(np.abs(np.vstack(clouds)[:, :2]).max(initial=0)) * 1.1, 1e-3)
        ticks = nice_ticks(-half, half, 4)
        ticks = ticks[np.abs(ticks) <= half * 1.0001]
        x0, y0 = pad + (g % cols) * (size + pad), 44 + (g // cols) * (size + pad)
        ax = _Axes((x0, y0, size, size), (-half, half), (-half, half))
        body += [f"<g class='panel' data-point='{_text(lab)}'>", ax.frame(), ax.yticks(ticks, [_fmt(t) for t in ticks]),
                 ax.xticks(ticks, [_fmt(t) for t in ticks]),
                 f"<text x='{x0 + size / 2:.1f}' y='{y0 - 6:.1f}' text-anchor='middle' font-size='12' {FONT}>{_text(lab)}</text>"]
        for d, colour, model in ((clouds[0], NOMINAL, "nominal"), (clouds[1], CALIBRATED, "calibrated")):
            xs, ys = ax.X(d[:, 0]), ax.Y(d[:, 1])
            body += [f"<circle class='tip {model}' cx='{x:.2f}' cy='{y:.2f}' r='3' fill='{colour}' fill-opacity='0.8'/>"
                     for x, y in zip(xs, ys)]
        body.append("</g>")
    width, height = cols * (size + pad) + 20, 44 + rows * (size + pad) + 24
    body.append(_legend(width - 110, height - 26, (("nominal", NOMINAL), ("calibrated", CALIBRATED))))
    body.append(f"<text x='{width / 2:.1f}' y='{height - 8:.1f}' text-anchor='middle' font-size='11' {FONT}>"
                "x [mm] across, y [mm] up</text>")
    return _svg(width, height, body, "Computed tips around each point estimate (x-y projection, base frame)")


def convergence_svg(history) -> bytes:
    """The sum of squared residuals (2 x cost) per LM iteration, log scale, one line per stage;
    ``history``: (stage, iteration, cost)."""
    from .plots import power_of_ten_text

    stages = list(dict.fromkeys(s for s, _, _ in history))
    its = np.array([i for _, i, _ in history], dtype=float)
    vals = np.array([2.0 * c for _, _, c in history], dtype=float)
    positive = vals[vals > 0]
    lo, hi = (np.log10(positive.min()), np.log10(positive.max())) if len(positive) else (-1.0, 0.0)
    lo, hi = np.floor(lo - 0.05), np.ceil(hi + 0.05)
    hi = max(hi, lo + 1)
    xmin, xmax = (float(its.min()), float(its.max())) if len(its) else (0.0, 1.0)
    xmax = max(xmax, xmin + 1)
    ax = _Axes((80, 34, 440, 250), (xmin - 0.3, xmax + 0.3), (float(lo), float(hi)), logy=True)
    decades = 10.0 ** np.arange(lo, hi + 0.5)
    ticks = decades if len(decades) > 2 else np.sort(np.concatenate([decades, 2 * decades[:-1], 5 * decades[:-1]]))
    step = max(1, int(np.ceil((xmax - xmin) / 10)))
    xt = np.arange(np.ceil(xmin), xmax + 0.5, step)
    body = [ax.frame(), ax.yticks(ticks, [power_of_ten_text(t) for t in ticks]), ax.xticks(xt, [f"{int(t)}" for t in xt])]
    for k, stage in enumerate(stages):
        pts = [(i, 2.0 * c) for s, i, c in history if s == stage and c > 0]
        colour = STAGE_COLOURS[k % len(STAGE_COLOURS)]
        xs, ys = ax.X([p[0] for p in pts]), ax.Y([p[1] for p in pts])
        body.append(f"<polyline class='stage' data-stage='{_text(stage)}' fill='none' stroke='{colour}' stroke-width='1.5' "
                    f"points='{' '.join(f'{x:.2f},{y:.2f}' for x, y in zip(xs, ys))}'/>")
        body += [f"<circle cx='{x:.2f}' cy='{y:.2f}' r='3' fill='{colour}'/>" for x, y in zip(xs, ys)]
    body.append(_legend(ax.x0 + ax.w - 70, ax.y0 + 14, [(s, STAGE_COLOURS[k % len(STAGE_COLOURS)]) for k, s in enumerate(stages)]))
    body.append(f"<text x='{ax.x0 + ax.w / 2:.1f}' y='{ax.y0 + ax.h + 34:.1f}' text-anchor='middle' font-size='11' {FONT}>"
                "LM iteration</text>")
    body.append(f"<text x='16' y='{ax.y0 + ax.h / 2:.1f}' font-size='11' text-anchor='middle' "
                f"transform='rotate(-90 16 {ax.y0 + ax.h / 2:.1f})' {FONT}>sum of squared residuals</text>")
    return _svg(560, ax.y0 + ax.h + 46, body, "Convergence")


def render_svg_plots(labels, rms_before, rms_after, tips_before, tips_after, group, history) -> dict[str, bytes]:
    """SVG bytes of scatter.svg, clouds.svg and convergence.svg (keys: :data:`SVG_FILES`), the
    arguments as :func:`urdfcal.outputs.plots.render_plots` takes them."""
    labels = [str(lab) for lab in labels]
    return dict(zip(SVG_FILES, (scatter_svg(labels, rms_before, rms_after),
                                clouds_svg(labels, tips_before, tips_after, group), convergence_svg(history))))
