"""Stop signals: a request inside a trainer's loop (which saves, then stops), KeyboardInterrupt
where asked, and every handler put back afterwards. Python runs a handler as soon as the
os.kill to its own process returns."""

import os
import signal
import threading

import pytest

from mtsearch.interrupts import as_interrupt, stop_requests


def test_a_stop_signal_in_the_loop_is_a_request_not_an_exception():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with stop_requests() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)  # a second SIGTERM changes nothing
        assert stop.requested and stop.signum == signal.SIGTERM
        assert str(stop.interrupt("after training episode 9")) == (
            "stopped by SIGTERM after training episode 9"
        )
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_second_ctrl_c_stops_at_once():
    # A process that a shell starts in the background ignores SIGINT; here Ctrl-C is live.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with stop_requests() as stop:
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.signum == signal.SIGINT
            with pytest.raises(KeyboardInterrupt, match="twice"):
                os.kill(os.getpid(), signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with stop_requests() as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            assert not stop.requested
    finally:
        signal.signal(signal.SIGINT, previous)


def test_off_the_main_thread_nothing_is_installed():
    seen = []

    def worker():
        with stop_requests() as stop, as_interrupt(signal.SIGTERM):
            seen.append((stop.requested, signal.getsignal(signal.SIGTERM)))

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert seen == [(False, signal.SIG_DFL)]


def test_sigterm_as_interrupt_raises_then_is_put_back():
    with pytest.raises(KeyboardInterrupt, match="stopped by SIGTERM"):
        with as_interrupt(signal.SIGTERM):
            os.kill(os.getpid(), signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
