"""PNG plots of a calibration for ``--plots-format png`` (matplotlib on its Agg canvas, imported
only here, without pyplot): per-point scatter before and after, each point's tip cloud in 2-D, and
the LM convergence curve. ``--plots`` (by default) and the report page draw the same figures as
SVG without matplotlib (:mod:`urdfcal.outputs.svg_plots`).

The plots are rendered to bytes; the caller writes them (see :mod:`urdfcal.outputs`). Point
labels are shown as literal text: matplotlib's math parsing is off, so a label like ``$\\foo{$``
cannot break the rendering.
"""

from __future__ import annotations

import io

import numpy as np

PLOT_FILES = ("scatter.png", "clouds.png", "convergence.png")

_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def power_of_ten_text(value: float) -> str:
    """A log-axis tick as plain text: ``10⁻⁵``, ``2×10⁻⁵`` (Unicode superscripts). With math
    parsing off (labels literal), matplotlib's own log labels would show as ``$\\mathdefault{…}$``."""
    if not (np.isfinite(value) and value > 0):
        return ""
    exponent = int(np.floor(np.log10(value) + 1e-9))
    mantissa = value / 10.0**exponent
    power = "10" + str(exponent).translate(_SUPERSCRIPT)
    return power if abs(mantissa - 1.0) < 1e-6 else f"{mantissa:.2g}\u00d7{power}"


def plain_log_ticks(ax) -> None:
    """Label a log y axis with :func:`power_of_ten_text` (1, 2, 5 steps when it spans under two
    decades, so that at least two ticks are labelled); minor ticks unlabelled."""
    from matplotlib import ticker

    lo, hi = ax.get_ylim()
    subs = (1.0, 2.0, 5.0) if hi < 100.0 * lo else (1.0,)
    ax.yaxis.set_major_locator(ticker.LogLocator(base=10.0, subs=subs))
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _pos: power_of_ten_text(v)))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


def _png(fig) -> bytes:
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _subplots(nrows: int = 1, ncols: int = 1, **kwargs):
    """A figure on the Agg canvas and its axes, without pyplot (its import and figure manager
    cost a second or more and nothing here shows a window)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=kwargs.pop("figsize", None))
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def render_plots(labels, rms_before, rms_after, tips_before, tips_after, group, history) -> dict[str, bytes]:
    """PNG bytes of scatter.png, clouds.png and convergence.png (keys: :data:`PLOT_FILES`).

    rms_* per point [m]; tips_* (N, 3) [m, base frame]; history of (stage, iteration, cost).
    """
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False, "text.usetex": False}):
        return _render([str(lab) for lab in labels], rms_before, rms_after, tips_before, tips_after, group, history)


def _render(labels, rms_before, rms_after, tips_before, tips_after, group, history) -> dict[str, bytes]:
    pngs = []

    fig, ax = _subplots(figsize=(max(6, 0.5 * len(labels) + 2), 4))
    idx = np.arange(len(labels))
    ax.bar(idx - 0.2, np.asarray(rms_before) * 1e3, 0.4, label="nominal", color="#d62728")
    ax.bar(idx + 0.2, np.asarray(rms_after) * 1e3, 0.4, label="calibrated", color="#2ca02c")
    ax.set_xticks(idx, labels, rotation=45, ha="right")
    ax.set_ylabel("RMS distance to point mean [mm]")
    ax.set_title("Tip scatter per fixed point")
    ax.legend()
    pngs.append(_png(fig))

    cols = min(len(labels), 4)
    rows = int(np.ceil(len(labels) / cols))
    fig, axes = _subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for g, lab in enumerate(labels):
        ax = axes[g // cols][g % cols]
        for tips, color, name in ((tips_before, "#d62728", "nominal"), (tips_after, "#2ca02c", "calibrated")):
            cloud = tips[group == g]
            d = (cloud - cloud.mean(axis=0)) * 1e3  # each model around its own point estimate
            ax.scatter(d[:, 0], d[:, 1], s=10, color=color, label=name, alpha=0.8)
        ax.set_title(lab, fontsize=9)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
    for k in range(len(labels), rows * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Computed tips around each point estimate (x-y projection, base frame)")
    pngs.append(_png(fig))

    fig, ax = _subplots(figsize=(6, 4))
    for stage in dict.fromkeys(s for s, _, _ in history):
        pts = [(i, c) for s, i, c in history if s == stage]
        ax.semilogy([i for i, _ in pts], [2 * c for _, c in pts], "o-", label=stage)
    plain_log_ticks(ax)
    from matplotlib import ticker

    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))
    ax.set_xlabel("LM iteration")
    ax.set_ylabel("sum of squared residuals")
    ax.set_title("Convergence")
    ax.legend()
    pngs.append(_png(fig))
    return dict(zip(PLOT_FILES, pngs))
