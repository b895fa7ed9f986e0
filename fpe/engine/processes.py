"""Worker process pools that stop cleanly on Ctrl-C and SIGTERM (standard library only).

Ctrl-C in a terminal sends SIGINT to every process of the foreground group, so
each worker of a pool would raise its own ``KeyboardInterrupt`` and print a
traceback.  Workers started inside :func:`workers_ignore_sigint` (or with
:func:`ignore_sigint` as initializer) leave the interrupt to the driver, which
stops the pool with :func:`terminate_pool`:
``ProcessPoolExecutor.shutdown(cancel_futures=True)`` alone waits for the tasks
already running, so an interrupted run would keep its workers computing.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

__all__ = ["ignore_sigint", "terminate_pool", "workers_ignore_sigint"]


@contextmanager
def workers_ignore_sigint() -> Iterator[None]:
    """Processes started inside this block ignore SIGINT from their first instruction.

    An ignored signal stays ignored across ``exec`` and Python then installs no
    ``KeyboardInterrupt`` handler, so a spawned worker still importing when Ctrl-C
    arrives exits no traceback (an initializer runs only after the imports).  The
    driver ignores Ctrl-C only while it starts the processes (pool creation and
    submission); outside the main thread the block does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def ignore_sigint() -> None:
    """Pool initializer: this worker ignores SIGINT (the driver handles Ctrl-C)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def terminate_pool(pool: ProcessPoolExecutor, *, join_s: float = 5.0) -> None:
    """Cancel the queued tasks of ``pool`` and terminate its running workers now.

    Parameters
    ----------
    pool : ProcessPoolExecutor
        The pool; its results of finished tasks are unaffected.
    join_s : float
        Seconds to wait for each terminated worker to exit.
    """
    # No public terminate before Python 3.14 (terminate_workers), and shutdown() forgets the
    # processes, so they are taken first.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=join_s)
