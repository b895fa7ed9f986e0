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
    """Processes started inside this block never see SIGINT; a Ctrl-C meanwhile reaches the driver after it.

    The block is the driver's worker start-up (pool creation and submission).  On
    POSIX the driver's main thread blocks SIGINT in it: the signal mask survives
    ``fork`` and ``exec``, so a spawned worker still importing cannot receive a
    Ctrl-C and print a traceback (its initializer :func:`ignore_sigint` then ignores
    SIGINT for good).  The driver itself holds a Ctrl-C back rather than losing it:
    one aimed at the blocked main thread stays pending until the block ends, one the
    kernel hands to another thread is recorded as soon as that thread has run the C
    handler, and either is raised through the handler that was in place
    (KeyboardInterrupt if that was the default) as soon as the block ends normally.
    (If the other thread runs it only after the block, the restored handler gets it.)
    If the block raises, that exception wins and a held Ctrl-C is dropped.  Threads
    started inside the block (a pool's manager thread) keep SIGINT blocked, which is
    harmless: the kernel delivers it to another thread.  Where there are no signal
    masks, SIGINT is ignored during the block instead, which spawned workers inherit
    through ``exec``.  Outside the main thread the block does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if not hasattr(signal, "pthread_sigmask"):
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)
        return
    held: list[int] = []
    # The recorder first: signal.signal and pthread_sigmask run pending Python handlers, and once
    # the recorder is in place none of them can raise, so SIGINT is never left blocked.  (A Ctrl-C
    # pending before the first call raises here, with nothing changed yet.)
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    mask = None
    try:
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        yield
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a SIGINT pending on this thread is recorded
        # None: the handler was not installed from Python; the default is the nearest one Python can set.
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
    if held and callable(previous):
        previous(signal.SIGINT, None)
    elif held and previous == signal.SIG_DFL:
        raise KeyboardInterrupt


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
