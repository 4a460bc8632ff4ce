"""StopFlag: a signal handler may set it wherever the main thread was interrupted."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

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


@pytest.mark.slow
def test_survives_a_signal_storm_while_waiting(tmp_path):
    # the same storm deadlocks the old pattern (handler calling Event.set() while the loop
    # waits on that Event) within seconds here: 2 ms between signals, for 3 s
    import faulthandler
    import subprocess
    import sys

    faulthandler.dump_traceback_later(60, exit=True)  # a deadlock must fail the run, not hang it
    flag = StopFlag(poll_s=0.0005)
    got = [0]

    def handler(signum, frame):
        got[0] += 1
        flag.set_from_signal(signum, frame)

    with signals_handled(handler, (signal.SIGUSR2,)):
        storm = subprocess.Popen(
            [
                sys.executable,
                "-c",
                (
                    "import os, signal, time\n"
                    "t = time.monotonic()\n"
                    f"while time.monotonic() - t < 3.0:\n    os.kill({os.getpid()}, signal.SIGUSR2); time.sleep(0.002)\n"
                ),
            ]
        )
        woke = 0
        deadline = time.monotonic() + 30.0
        while storm.poll() is None and time.monotonic() < deadline:
            if flag.wait(0.0005):
                flag.reason = None
                woke += 1
        assert storm.wait(10) == 0
    faulthandler.cancel_dump_traceback_later()
    assert got[0] > 100 and woke > 100, (got[0], woke)
