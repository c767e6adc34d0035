"""Shared look of every report figure (matplotlib, Agg backend).

One style for screen and print: white background, dark text, 8-9 pt labels at the drawn size,
a colour-blind-safe palette (Okabe-Ito) for temperatures and series, markers that differ in
shape as well as colour.  Helpers keep the rules the reports promise: a line only through two
or more consecutive finite points (:func:`series`), a legend entry for every marker kind used
(:func:`legend`), error bars from standard errors (:func:`series` with *err*).
"""
from __future__ import annotations

import io
from typing import Any, Sequence

import numpy as np

#: Okabe-Ito palette (distinct in colour-blind vision and in greyscale print order).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")

RC = {
    "font.size": 8.5, "axes.titlesize": 9, "axes.labelsize": 8.5, "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5, "ytick.labelsize": 7.5, "axes.grid": True, "grid.alpha": 0.3,
    "grid.linewidth": 0.5, "axes.spines.top": False, "axes.spines.right": False,
    "lines.linewidth": 1.2, "lines.markersize": 4, "legend.frameon": False,
    "figure.facecolor": "white", "axes.facecolor": "white", "savefig.facecolor": "white",
    "svg.fonttype": "none", "svg.hashsalt": "cyclerkit", "pdf.fonttype": 3,
    "axes.formatter.use_mathtext": False, "figure.constrained_layout.use": False,
    "figure.subplot.left": 0.11, "figure.subplot.right": 0.97, "figure.subplot.bottom": 0.14,
    "figure.subplot.top": 0.96,
}


def plt():
    """pyplot with the Agg backend (never opens a window)."""
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as _plt
    return _plt


def rc() -> dict[str, Any]:
    from cycler import cycler
    d = dict(RC)
    d["axes.prop_cycle"] = cycler(color=list(PALETTE))
    return d


def colour(k: int) -> str:
    return PALETTE[k % len(PALETTE)]


def temperature_label(t_C: float) -> str:
    return f"{t_C:.0f} °C" if abs(t_C - round(t_C)) < 0.05 else f"{t_C:.1f} °C"


def envelope(values: list, n_buckets: int = 2000) -> np.ndarray:
    """Row indices keeping the minimum and maximum of each of *values* in each of *n_buckets*
    equal runs of rows (every row when there are few): a long trace drawn at full height.

    :func:`cyclerkit.characterisation.report_data.envelope_indices`; that module imports only
    numpy and pandas (the characterisation package is lazy), so a vehicle report pulls in no
    fitting code."""
    from ..characterisation.report_data import envelope_indices
    return envelope_indices(values, n_buckets=n_buckets)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in *mask*."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False]))
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def series(ax, x, y, *, colour: str, marker: str = "o", label: str | None = None, err=None,
           hollow=None, ms: float = 4.0, lw: float = 1.2, ls: str = "-", zorder: float = 2.0) -> bool:
    """Plot *y* vs *x*: markers at every finite point, a line only through runs of two or more
    consecutive finite points, error bars from *err* (same units as *y*) where finite, and
    hollow markers where *hollow* is True.  Returns whether anything was drawn."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return False
    if ls and ls != "none":
        for a, b in runs(ok):
            if b - a >= 2:
                ax.plot(x[a:b], y[a:b], ls=ls, lw=lw, color=colour, zorder=zorder)
    hol = np.zeros(x.size, bool) if hollow is None else np.asarray(hollow, bool)
    filled = ok & ~hol
    if err is not None:
        e = np.asarray(err, float)
        eb = ok & np.isfinite(e) & (e > 0)
        if eb.any():
            ax.errorbar(x[eb], y[eb], yerr=e[eb], fmt="none", ecolor=colour, elinewidth=0.8, capsize=1.8,
                        alpha=0.8, zorder=zorder)
    if filled.any():
        ax.plot(x[filled], y[filled], ls="none", marker=marker, ms=ms, color=colour, zorder=zorder + 0.1,
                label=label)
    if (ok & hol).any():
        ax.plot(x[ok & hol], y[ok & hol], ls="none", marker=marker, ms=ms, mfc="white", mec=colour,
                mew=1.0, zorder=zorder + 0.1, label=None if filled.any() else label)
    return True


def proxy(**kw):
    """A legend handle (a Line2D not drawn on any axes)."""
    from matplotlib.lines import Line2D
    kw.setdefault("color", "0.25")
    kw.setdefault("ls", "none")
    return Line2D([], [], **kw)


def legend(target, handles: Sequence, labels: Sequence[str] | None = None, **kw):
    """A legend from explicit handles (their labels unless *labels* is given); nothing if empty."""
    handles = list(handles)
    if not handles:
        return None
    labels = [h.get_label() for h in handles] if labels is None else list(labels)
    kw.setdefault("fontsize", 7.5)
    return target.legend(handles, labels, **kw)


def legend_below(fig, handles: Sequence, ncol: int = 2, *, top: float | None = None) -> None:
    """A figure legend under the axes, with the bottom margin (in inches, so the same at any figure
    height) that leaves the x label and the legend clear of each other."""
    handles = list(handles)
    if not handles:
        return
    rows = int(np.ceil(len(handles) / ncol))
    h_in = fig.bbox.height / fig.figure.dpi
    legend(fig, handles, loc="lower center", ncol=ncol, bbox_to_anchor=(0.5, 0.0))
    kw = {"bottom": min(0.6, (0.5 + 0.16 * rows) / h_in)}
    if top is not None:
        kw["top"] = top
    fig.subplots_adjust(**kw)


def hide_empty(axes) -> None:
    """Turn off axes that hold no data (a panel whose quantity was not measured gets a note)."""
    for ax in np.ravel(axes):
        if not ax.lines and not ax.collections and not ax.patches and not ax.images and not ax.texts:
            ax.axis("off")


def note(ax, text: str) -> None:
    """Centered grey note on an empty panel (e.g. 'not measured')."""
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.35",
            wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)


def plain_log(ax, which: str = "both") -> None:
    """Plain tick labels (0.01, 1, 100) on log axes: mathtext 10^n labels cost most of the
    drawing time of a report and read no better at these ranges."""
    from matplotlib.ticker import FuncFormatter, NullFormatter
    for name in ("x", "y") if which == "both" else (which,):
        axis = getattr(ax, f"{name}axis")
        if axis.get_scale() == "log":
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())


def to_svg(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def to_png(fig, dpi: int = 130) -> bytes:
    return render_png(fig, dpi)[0]


#: zlib level of the figure PNGs: level 2 is about half the time of the default (6) and, with
#: PNG's per-row filters on plots of flat colour, within 2 % of its size
PNG_COMPRESS_LEVEL = 2


def render_png(fig, dpi: int = 130) -> tuple[bytes, np.ndarray]:
    """Draw *fig* with Agg at *dpi*: its PNG (RGB, no alpha: the figures are opaque white) and
    the pixels it holds, an ``(height, width, 3)`` uint8 array (the PDF places these, so the
    figure is neither drawn twice nor decoded again).

    No ``bbox_inches="tight"``: it draws the figure twice; the margins are set by RC and the
    draw functions."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3])
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL, dpi=(dpi, dpi))
    return buf.getvalue(), rgb
