"""Publication plots: a package style and ax-in / artists-out plot functions.

This is the only module that imports matplotlib.  Every function takes an
``ax`` and returns the artists it created, so figures compose freely and
tests can check the plotted data.

The style needs no LaTeX: TrueType (Type 42) fonts embedded in PDF, the
Okabe--Ito colour-blind-safe palette, APS column widths (3.4 in one column,
7.0 in two columns).
"""

from __future__ import annotations

import contextlib
import io
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from matplotlib.ticker import FixedLocator, FuncFormatter, LogFormatterSciNotation, LogLocator, NullFormatter

from fpe.engine.io import atomic_write_bytes

__all__ = [
    "METHOD_STYLES",
    "OKABE_ITO",
    "ONE_COLUMN",
    "TWO_COLUMN",
    "color_cycle",
    "draw_circle",
    "legend_handle",
    "new_figure",
    "paper_style",
    "plot_arrival_density",
    "plot_convergence",
    "plot_curve",
    "plot_error_map",
    "plot_mc_histogram",
    "plot_mc_points",
    "plot_mc_survival",
    "plot_survival",
    "plot_trajectory",
    "savefig",
]

#: Okabe & Ito (2008) colour-blind-safe palette (black first).
OKABE_ITO = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7")
ONE_COLUMN = 3.4
TWO_COLUMN = 7.0

#: Line style of each theory, shared by every figure (colour encodes the parameter).
METHOD_STYLES: dict[str, dict[str, Any]] = {
    "self-consistent": {"linestyle": "-", "linewidth": 1.1},
    "linear": {"linestyle": "--", "linewidth": 1.0},
    "coarse-grained": {"linestyle": ":", "linewidth": 1.3},
    "paper": {"linestyle": "-", "linewidth": 0.6, "color": "0.55"},
    "true-orientation": {"linestyle": "-", "linewidth": 1.1},
    "estimated-orientation": {"linestyle": "--", "linewidth": 1.0},
}


def color_cycle(n: int, *, skip_yellow: bool = True) -> list[str]:
    """The first ``n`` Okabe--Ito colours (yellow, hard to see on white, skipped by default)."""
    colours = [c for c in OKABE_ITO if not (skip_yellow and c == "#F0E442")]
    return [colours[i % len(colours)] for i in range(n)]

_STYLE = {
    "font.size": 8.0,
    "axes.labelsize": 8.0,
    "axes.titlesize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans", "Arial", "Helvetica"],
    "mathtext.fontset": "dejavusans",
    "text.usetex": False,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "axes.prop_cycle": mpl.cycler(color=list(OKABE_ITO)),
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "lines.markersize": 3.5,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "legend.frameon": False,
    "figure.dpi": 150,
    "savefig.dpi": 300,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.02,
}


@contextlib.contextmanager
def paper_style() -> Iterator[None]:
    """Context manager applying the package's publication style."""
    with mpl.rc_context(_STYLE):
        yield


def plot_arrival_density(ax: Any, dist: Any, *, label: str | None = None, **kwargs: Any) -> list[Any]:
    """Plot an arrival-time density f(t) from an :class:`~fpe.ArrivalTimeDistribution`.

    Returns the list of Line2D artists.
    """
    t = np.asarray(dist.t)
    keep = t > 0
    return ax.plot(t[keep], np.asarray(dist.density)[keep], label=label, **kwargs)


def plot_survival(ax: Any, dist: Any, *, label: str | None = None, logy: bool = True, **kwargs: Any) -> list[Any]:
    """Plot the survival probability S(t); log y-axis by default."""
    lines = ax.plot(dist.t, dist.survival, label=label, **kwargs)
    if logy:
        ax.set_yscale("log")
    return lines


def plot_mc_histogram(ax: Any, times: Sequence[float], *, bins: int | Sequence[float] = 40,
                      label: str | None = None, n_total: int | None = None, **kwargs: Any) -> Any:
    """Histogram of Monte Carlo arrival times normalised as a density over all ``n_total`` particles.

    Censored particles (not in ``times``) count in the normalisation, so the
    histogram is comparable with the FPE density.  Returns the BarContainer.
    """
    times = np.asarray(times, dtype=float)
    total = len(times) if n_total is None else int(n_total)
    counts, edges = np.histogram(times, bins=bins)
    density = counts / (max(total, 1) * np.diff(edges))
    kwargs.setdefault("alpha", 0.35)
    kwargs.setdefault("color", "0.5")
    return ax.bar(edges[:-1], density, width=np.diff(edges), align="edge", label=label, linewidth=0, **kwargs)


def plot_mc_survival(ax: Any, times: Sequence[float], *, n_total: int | None = None, label: str | None = None,
                     **kwargs: Any) -> list[Any]:
    """Empirical survival 1 - F_n(t) of Monte Carlo arrival times (a step line)."""
    times = np.sort(np.asarray(times, dtype=float))
    total = len(times) if n_total is None else int(n_total)
    surv = 1.0 - np.arange(1, len(times) + 1) / max(total, 1)
    return ax.step(times, surv, where="post", label=label, **kwargs)


def plot_curve(ax: Any, x: Sequence[float], y: Sequence[float], *, method: str | None = None,
               label: str | None = None, **kwargs: Any) -> list[Any]:
    """A theory curve y(x) in the line style of ``method`` (see :data:`METHOD_STYLES`); returns the Line2D list."""
    style = dict(METHOD_STYLES.get(method or "", {}))
    style.update(kwargs)
    return ax.plot(np.asarray(x, dtype=float), np.asarray(y, dtype=float), label=label, **style)


def plot_mc_points(ax: Any, x: Sequence[float], y: Sequence[float], yerr: Sequence[float], *,
                   label: str | None = None, marker: str = "o", filled: bool = True, **kwargs: Any) -> Any:
    """Monte Carlo estimates with one-standard-error bars; returns the ErrorbarContainer.

    ``yerr`` is the standard error of each point (drawn as +- yerr).  Open
    symbols (``filled=False``) distinguish a second MC data set of the same colour.
    """
    color = kwargs.pop("color", None)
    kwargs.setdefault("markersize", 3.5)
    kwargs.setdefault("capsize", 1.5)
    kwargs.setdefault("elinewidth", 0.7)
    kwargs.setdefault("linestyle", "none")
    face = color if filled else "white"
    return ax.errorbar(np.asarray(x, dtype=float), np.asarray(y, dtype=float), yerr=np.asarray(yerr, dtype=float),
                       marker=marker, color=color, markerfacecolor=face, markeredgecolor=color,
                       markeredgewidth=0.7, label=label, **kwargs)


def plot_trajectory(ax: Any, x: Sequence[float], y: Sequence[float], *, offset: float = 0.0,
                    label: str | None = None, **kwargs: Any) -> list[Any]:
    """One trajectory y(x) (or x(t)), shifted by ``offset`` along the ordinate; NaN samples are dropped."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    kwargs.setdefault("linewidth", 0.5)
    return ax.plot(x[keep], y[keep] + offset, label=label, **kwargs)


def plot_convergence(ax: Any, h: Sequence[float], error: Sequence[float], *, label: str | None = None,
                     order: float | None = None, **kwargs: Any) -> list[Any]:
    """|error| against the grid spacing ``h`` on log-log axes; with ``order``, a dotted h^order guide
    through the first point.  Returns the Line2D list (data line first, guide second)."""
    h = np.asarray(h, dtype=float)
    err = np.abs(np.asarray(error, dtype=float))
    kwargs.setdefault("marker", "o")
    lines = ax.plot(h, err, label=label, **kwargs)
    if order is not None and len(h) and err[0] > 0:
        guide = err[0] * (h / h[0]) ** order
        lines += ax.plot(h, guide, linestyle=":", linewidth=0.7, color=lines[0].get_color())
    ax.set_xscale("log")
    ax.set_yscale("log")

    # Spans under a decade get minor-tick labels that collide: label the data spacings instead.
    ax.xaxis.set_major_locator(FixedLocator(np.unique(np.round(h, 3))))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
    ax.yaxis.set_minor_formatter(NullFormatter())
    return lines


def plot_error_map(ax: Any, values: Any, *, x_labels: Sequence[str], y_labels: Sequence[str], vmax: float = 1.0,
                   cmap: str = "PuOr_r", annotate: bool = True, fmt: str = "{:+.0f}") -> tuple[Any, list[Any]]:
    """A (rows = y, columns = x) map of relative errors, colour clipped at +-``vmax``.

    ``values`` are fractions (0.1 = 10 %); annotations print them in percent.
    PuOr is a colour-blind-safe diverging map.  Returns (AxesImage, list of Text).
    """
    values = np.asarray(values, dtype=float)
    image = ax.imshow(values, cmap=cmap, vmin=-vmax, vmax=vmax, origin="lower", aspect="auto",
                      interpolation="nearest")
    ax.set_xticks(range(len(x_labels)), labels=list(x_labels))
    ax.set_yticks(range(len(y_labels)), labels=list(y_labels))
    texts = []
    if annotate:
        for (i, j), v in np.ndenumerate(values):
            text = "n/a" if not np.isfinite(v) else fmt.format(100 * v)
            dark = np.isfinite(v) and abs(v) > 0.6 * vmax
            texts.append(ax.text(j, i, text, ha="center", va="center", fontsize=5.5,
                                 color="white" if dark else "black"))
    return image, texts


def savefig(fig: Any, stem: str | Any, *, formats: Sequence[str] = ("pdf", "png")) -> list[str]:
    """Save ``fig`` as ``<stem>.pdf`` and ``<stem>.png`` atomically; returns the paths written."""
    # fontTools (subsetting the embedded TrueType fonts) warns about DejaVu's old 'head' timestamps
    logging.getLogger("fontTools").setLevel(logging.ERROR)
    written = []
    for fmt in formats:
        buffer = io.BytesIO()
        fig.savefig(buffer, format=fmt)
        path = Path(f"{stem}.{fmt}")
        atomic_write_bytes(path, buffer.getvalue())
        written.append(str(path))
    return written


def new_figure(width: float, height: float, **kwargs: Any) -> Figure:
    """A matplotlib Figure of ``width`` x ``height`` inches without pyplot (no global state, nothing to
    close); it uses the active rc style (see :func:`paper_style`)."""
    return Figure(figsize=(width, height), **kwargs)


def legend_handle(**style: Any) -> Line2D:
    """An artist that exists only for a legend entry, drawn with ``style`` (Line2D keywords, e.g. label)."""
    return Line2D([], [], **style)


def draw_circle(ax: Any, centre: tuple[float, float], radius: float, **style: Any) -> Circle:
    """Add a circle outline (e.g. a target disk) of ``radius`` at ``centre`` to ``ax``; returns the patch."""
    patch = Circle(centre, radius, **{"facecolor": "none", **style})
    ax.add_patch(patch)
    return patch
