"""StopFlag: a signal handler may set it wherever the main thread was interrupted."""
from __future__ import annotations

import os
import signal
import threading
import time

from common.stopflag import StopFlag, signals_handled


def test_set_from_signal_takes_no_lock():
    # the hang CI hit: the handler ran while the main thread held the Event's own lock
    # (inside Event.wait); Event.set() there blocks forever. Here that lock is held too.
    flag = StopFlag()
    done = threading.Event()

    def interrupted_inside_wait():
        with flag._event._cond:
            flag.set_from_signal(signal.SIGTERM)
        done.set()

    threading.Thread(target=interrupted_inside_wait, daemon=True).start()
    assert done.wait(5.0), "set_from_signal blocked on a lock"
    assert flag.is_set() and flag.reason == "SIGTERM"


def test_a_real_signal_ends_wait_within_poll_and_handlers_are_restored():
    flag = StopFlag(poll_s=0.02)
    before = signal.getsignal(signal.SIGUSR2)
    with signals_handled(flag.set_from_signal, (signal.SIGUSR2,)):
        threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGUSR2)).start()
        t0 = time.monotonic()
        assert flag.wait(10.0)
        waited = time.monotonic() - t0
    assert flag.reason == "SIGUSR2"
    assert waited < 5.0, waited  # seen at the first poll after the signal, not at the timeout
    assert signal.getsignal(signal.SIGUSR2) is before


def test_first_reason_wins_and_wait_times_out_when_unset():
    flag = StopFlag(poll_s=0.01)
    t0 = time.monotonic()
    assert not flag.wait(0.05)
    assert time.monotonic() - t0 >= 0.05
    flag.set("duration")
    flag.set_from_signal(signal.SIGINT)
    flag.set("done")
    assert flag.reason == "duration" and flag.wait(0)
