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
from collections.abc import Iterator, Sequence
from typing import Any

import matplotlib as mpl
import numpy as np

__all__ = [
    "OKABE_ITO",
    "ONE_COLUMN",
    "TWO_COLUMN",
    "paper_style",
    "plot_arrival_density",
    "plot_mc_histogram",
    "plot_mc_survival",
    "plot_survival",
    "savefig",
]

#: Okabe & Ito (2008) colour-blind-safe palette (black first).
OKABE_ITO = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7")
ONE_COLUMN = 3.4
TWO_COLUMN = 7.0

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


def savefig(fig: Any, stem: str | Any, *, formats: Sequence[str] = ("pdf", "png")) -> list[str]:
    """Save ``fig`` as ``<stem>.pdf`` and ``<stem>.png`` atomically; returns the paths written."""
    import io
    from pathlib import Path

    from .io import atomic_write_bytes

    written = []
    for fmt in formats:
        buffer = io.BytesIO()
        fig.savefig(buffer, format=fmt)
        path = Path(f"{stem}.{fmt}")
        atomic_write_bytes(path, buffer.getvalue())
        written.append(str(path))
    return written
