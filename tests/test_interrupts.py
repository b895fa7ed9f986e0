"""Ctrl-C at start-up: while the CLI loads its settings, and while a driver starts its worker processes."""

from __future__ import annotations

import signal
import threading

import pytest

import fpe.app.cli as cli
from fpe.engine.processes import workers_ignore_sigint

posix_only = pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="signal masks are POSIX")


@pytest.fixture(autouse=True)
def _python_sigint_handler():
    """Python's own Ctrl-C handler, also when pytest was started with SIGINT ignored (a background job)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@posix_only
def test_ctrl_c_while_workers_start_is_raised_after_the_block_not_lost():
    """A SIGINT arriving while the driver starts its workers raises KeyboardInterrupt when it is done."""
    reached_end_of_block = False
    with pytest.raises(KeyboardInterrupt):
        with workers_ignore_sigint():
            # Aimed at the main thread: os.kill could be handed to any other thread of the test process
            # (tqdm's monitor, say), whose handler may run only after the block.
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            reached_end_of_block = True  # held back: the start-up is not interrupted half-way
    assert reached_end_of_block
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())


@posix_only
def test_ctrl_c_handed_to_another_thread_is_held_too():
    """The kernel may give a process-wide SIGINT to any thread that does not block it."""
    ready, release = threading.Event(), threading.Event()
    other = threading.Thread(target=lambda: (ready.set(), release.wait(10)))
    other.start()  # started before the block: SIGINT is not blocked in it
    ready.wait(10)
    try:
        with pytest.raises(KeyboardInterrupt):
            with workers_ignore_sigint():
                signal.pthread_kill(other.ident, signal.SIGINT)
                release.set()
                other.join(10)
    finally:
        release.set()
        other.join(10)


@posix_only
def test_block_restores_the_callers_mask_and_handler():
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        with workers_ignore_sigint():
            assert signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set())
        assert signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set())  # still the caller's choice
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_outside_the_main_thread_the_block_changes_nothing():
    seen = []

    def body():
        with workers_ignore_sigint():
            seen.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [signal.default_int_handler]


@pytest.mark.parametrize(("argv", "prefix"), [(["mc", "--L", "20"], "fpe mc: "), ([], "fpe: ")])
def test_ctrl_c_while_the_cli_loads_is_one_line(monkeypatch, capsys, argv, prefix):
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(argv) == cli.EXIT_INTERRUPTED
    err = capsys.readouterr().err
    assert err.splitlines() == [prefix + "interrupted by Ctrl-C (SIGINT)"]
