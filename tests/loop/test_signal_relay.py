"""`ncpost serve` stops the moment SIGTERM or SIGINT comes, not at the end of the loop's wait
(up to half a second: the signal's Python handler waits for the main thread to run Python
code again, and the main thread sits in the watcher's wait)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from ncpost.loop.run import SignalRelay


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_wakes_the_loop_from_another_thread(sig: signal.Signals) -> None:
    woke = threading.Event()
    handled: list[int] = []
    previous = signal.signal(sig, lambda signum, frame: handled.append(signum))
    relay = SignalRelay(woke.set)
    try:
        # from another thread, as a signal delivered to a thread other than the main one: the
        # main thread, blocked below, runs no Python handler until it wakes
        threading.Thread(target=os.kill, args=(os.getpid(), sig)).start()
        assert woke.wait(10)  # set by the relay's thread while the main thread waited
    finally:
        relay.close()
        signal.signal(sig, previous)
    assert handled == [sig]  # the service's own handler still runs


def test_other_signals_do_not_wake_it_and_close_puts_the_wakeup_back() -> None:
    woke = threading.Event()
    before = signal.set_wakeup_fd(-1)
    signal.set_wakeup_fd(before)
    previous = signal.signal(signal.SIGUSR1, lambda *_: None)
    relay = SignalRelay(woke.set)
    try:
        os.kill(os.getpid(), signal.SIGUSR1)
        assert not woke.wait(0.2)
    finally:
        relay.close()
        signal.signal(signal.SIGUSR1, previous)
    assert signal.set_wakeup_fd(-1) == before  # what was there before (pytest's, or none)
    signal.set_wakeup_fd(before)
