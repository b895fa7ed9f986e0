"""Progress bars for long Monte Carlo runs, switched on by the application around its calls.

:func:`progress_bars` sets a context-local default: every
:func:`~langevin_check.simulate_first_passage` call made inside it (and
without its own ``progress`` callback) shows a tqdm bar on stderr with the
particles finished, the rate and the ETA.  The bar appears only once a run
has taken longer than ``delay`` seconds, so short runs stay silent.  Library
calls outside the context never print.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

from tqdm import tqdm

__all__ = ["open_bar", "progress_bars"]

_SETTINGS: ContextVar[dict | None] = ContextVar("langevin_check_progress", default=None)


@contextmanager
def progress_bars(enabled: bool = True, *, delay: float = 3.0) -> Iterator[None]:
    """Within this context, Monte Carlo runs longer than ``delay`` s show a progress bar on stderr."""
    token = _SETTINGS.set({"delay": float(delay)} if enabled else None)
    try:
        yield
    finally:
        _SETTINGS.reset(token)


def open_bar(total: int, label: str) -> tuple[Callable[[int], None] | None, Callable[[], None]]:
    """``(update, close)`` for a run of ``total`` particles, or ``(None, no-op)`` outside :func:`progress_bars`."""
    settings = _SETTINGS.get()
    if settings is None or total <= 0:
        return None, lambda: None

    bar = tqdm(total=total, desc=label, unit="particle", delay=settings["delay"], file=sys.stderr,
               dynamic_ncols=True, leave=False)
    return bar.update, bar.close
