"""Ctrl-C (SIGINT) and SIGTERM (what `kill`, batch schedulers and `docker stop` send) stop
training alike, keeping its state.

Inside a trainer's loop (`stop_requests`) the first signal only asks the loop to stop after
the batch it is training, so the trainer saves its partial state there and then raises
KeyboardInterrupt; a second Ctrl-C stops at once. Elsewhere, within `as_interrupt(SIGTERM)`
(the command line, a pool worker's task), SIGTERM raises KeyboardInterrupt as Ctrl-C does, so
every `finally` runs (locks let go, files closed) and the command says what is kept.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


@contextlib.contextmanager
def as_interrupt(*signums: int) -> Iterator[None]:
    """Within the block these signals raise KeyboardInterrupt, as Ctrl-C does. Off the main
    thread (a Dask worker's task), where Python sets no handler, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _interrupt) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)


class StopRequest:
    """Whether a stop signal arrived inside `stop_requests`, and which."""

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def interrupt(self, where: str) -> KeyboardInterrupt:
        """The KeyboardInterrupt to raise once the state is saved `where`."""
        return KeyboardInterrupt(f"stopped by {signal.Signals(self.signum).name} {where}")


@contextlib.contextmanager
def stop_requests() -> Iterator[StopRequest]:
    """Within the block, SIGINT and SIGTERM set the returned request instead of raising; a
    second SIGINT raises KeyboardInterrupt at once. A signal the process ignores stays ignored.
    Off the main thread (a Dask worker's task) signals never reach the block: no effect."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def defer(signum: int, frame: object) -> None:
        if signum == signal.SIGINT and stop.signum == signal.SIGINT:
            raise KeyboardInterrupt("stopped by SIGINT, twice")
        if stop.signum is None:
            stop.signum = signum

    # None: a handler set outside Python, which could not be put back.
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    previous = {s: h for s, h in previous.items() if h not in (None, signal.SIG_IGN)}
    for s in previous:
        signal.signal(s, defer)
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
