"""`telerobot replay --resimulate`: in-process recordings to the last bit, distributed ones
explained (real processes over Zenoh on loopback for the latter).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from common import scenario as scenarios
from common.netconfig import NetConfig
from common.recording import read_recording
from common.waiting import free_port, stop_process, wait_until
from common.zenoh_bus import open_bus
from telerobot.recordings.resim import SlaveTicks, _used_ticks, resimulate, watchdog_edges
from telerobot.runtime.inproc import InProcessRuntime

PY = sys.executable


@pytest.mark.slow
def test_inprocess_recording_resimulates_to_the_last_bit(tmp_path):
    # injected delay, jitter and loss on the command link: drawn again from the same seed
    sc = scenarios.load(
        "tracking",
        [
            "duration_s=1.0",
            'delay."master/command".ms=15',
            'delay."master/command".jitter_ms=4',
            'delay."master/command".loss=0.05',
        ],
    )
    rec = read_recording(InProcessRuntime(sc).run(tmp_path).recording)
    r = resimulate(rec)
    assert r.runtime == "in-process" and r.recorded == r.compared == 1001
    assert r.max_abs_q_diff_rad == 0.0 and r.per_joint_max_rad == [0.0] * 7
    assert r.feeds[0].mismatch == {"holding": 0, "cmd_seq": 0, "collision_seq": 0}
    assert "to the last bit" in r.explanation[0]
    out = subprocess.run(
        [PY, "-m", "telerobot", "replay", str(tmp_path / "recording.mcap"), "--resimulate"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "max |q_new - q_recorded| = 0.000e+00 rad" in out.stdout and "to the last bit" in out.stdout


def _ticks(state_k, stamps_ns, step_ns=200_000) -> SlaveTicks:
    k = np.asarray(state_k)
    return SlaveTicks(
        dt_s=1e-3,
        tick_ns=np.interp(np.arange(1, k[-1] + 1), k, stamps_ns).astype(np.int64) - step_ns,
        start_ns=0,
        state_k=k,
        state_rows=np.arange(len(k)),
        step_ns=step_ns,
        wall_s=1.0,
        restarts=0,
    )


def test_inputs_placed_in_the_window_the_states_report():
    # states every 2 ticks (2, 4, ..., 12) reporting the command in use
    ticks = _ticks([2, 4, 6, 8, 10, 12], [2e6, 4e6, 6e6, 8e6, 10e6, 12e6])
    used = np.array([0, 1, 1, 3, 3, 4])  # seq 2 superseded between states; 4 reported at tick 12
    seqs = np.array([1, 2, 3, 4, 5])
    recv = np.array([1, 5, 5, 12, 12])  # receive ticks (1-based)
    out, seen, never, missing = _used_ticks(ticks, used, seqs, recv, pins=[11])
    assert list(seen) == [True, False, True, True, False] and never == 2 and missing == []
    # 1: window (2, 4], receive 1 -> 3; 3: window (6, 8], receive 5 -> 7; 4: pinned to 11 (a hold ended there)
    # 2: never reported -> inside seq 3's window, at most its tick; 5: after the last state
    assert list(out) == [3, 7, 7, 11, 13]


def test_hold_events_land_on_their_ticks():
    recorded = {
        "t": np.array([0.002, 0.004, 0.006]),
        "stamp_ns": np.array([2_000_000, 4_000_000, 6_000_000]),
    }
    ticks = _ticks([2, 4, 6], recorded["stamp_ns"])
    events = [
        (3_999_990, "hold", "no perception/collision for more than the timeout"),  # just before the state of 4
        (5_000_000, "resume", "inputs fresh again"),  # a tick before the state of 6
    ]
    assert watchdog_edges(ticks, recorded, events) == [(4, True, (False, True)), (5, False, (False, False))]


@pytest.mark.slow
def test_distributed_recording_explained(tmp_path):
    """slave, master and recorder as processes (tracking, 3 s, every tick's state
    published): fed at the ticks the slave reports, the run is reproduced to the last bit,
    and the output says what the receive-time feed misses."""
    port = free_port()
    out = tmp_path / "rec.mcap"
    sc = ["--scenario", "tracking", "--set", "duration_s=3"]
    listen = ["--listen", f"tcp/127.0.0.1:{port}"]
    connect = ["--listen", "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}"]
    procs = {}
    logs = {}

    def start(name, args):
        logs[name] = tmp_path / f"{name}.log"
        procs[name] = subprocess.Popen(
            [PY, "-m", "telerobot", *args], stdout=open(logs[name], "wb"), stderr=subprocess.STDOUT
        )
        return procs[name]

    bus = None
    try:
        start("slave", ["slave", *sc, *listen])
        start("record", ["record", *sc, "--out", str(out), *connect])
        bus = open_bus(NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",)))
        state = bus.subscribe("slave/state", mode="latest")
        last = []

        def newest():
            got = state.take()
            if got:
                last[:] = got[-1:]
            return last[0] if last else None

        wait_until(lambda: newest() is not None, 180, "the slave's first state", procs.values())
        start("master", ["master", *sc, "--keep-running", *connect])
        wait_until(
            lambda: (s := newest()) is not None and s.t >= 3.0 and s.cmd_seq > 0, 300, "3 s of sim time", procs.values()
        )
        for name in ("master", "slave"):
            stop_process(procs[name], signal.SIGINT, 60, logs[name])
        time.sleep(0.3)  # their last messages on the way to the recorder
        assert stop_process(procs["record"], signal.SIGINT, 60, logs["record"]) == 0
    finally:
        if bus is not None:
            bus.close()
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    rec = read_recording(out)
    assert rec.complete and rec.metadata["telerobot"]["runtime"] == "distributed"
    r = resimulate(rec)
    rcv, used = r.feeds
    print("\n".join(r.explanation))
    print(f"receive feed {rcv.max_abs_q_diff_rad:.3e} rad, used feed {used.max_abs_q_diff_rad:.3e} rad")
    assert r.runtime == "distributed" and r.compared == r.recorded > 500
    assert used.max_abs_q_diff_rad == 0.0 and used.mismatch == {"holding": 0, "cmd_seq": 0, "collision_seq": 0}
    assert np.isfinite(rcv.max_abs_q_diff_rad) and rcv.compared == r.recorded
    assert r.max_abs_q_diff_rad == rcv.max_abs_q_diff_rad  # the headline is the receive-time feed
    text = "\n".join(r.explanation)
    assert "distributed recording: the slave ran" in text and "master/command:" in text
    assert "reproduced to the last bit" in text
