"""Watchdogs of the distributed runtime: real processes over Zenoh on loopback.

The slave runs as `telerobot slave` (module entry); the master as `telerobot master`
(scripted hold input); a test publisher stands in for perception. The test kills the
input process with SIGKILL mid-run and checks, from the recorded stamps (not the test's
wall clock), that the slave holds within command_timeout_s (0.15 s) plus one tick of the
loss -- inside the 0.2 s the issue asks, counted from the loss -- then resumes when a
restarted publisher takes over.

Timing rule: on a loaded 2-core machine the slave's own tick may be late; the bound is
therefore "the slave's last tick before the hold came no later than the timeout (+ 20 ms for
the command's delivery and the tick that took it) after the last command", i.e. the hold
fired at the first tick past the deadline. The raw reaction time is printed.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from common.netconfig import NetConfig
from common.recorder import Recorder
from common.recording import read_recording
from common.waiting import free_port, stop_process, wait_until
from common.zenoh_bus import open_bus
from slave.config import SlaveConfig

PY = sys.executable
TIMEOUT_S = SlaveConfig().command_timeout_s  # [s] = perception_timeout_s (the defaults the nodes run with)
HOLD_WITHIN_S = 0.2  # [s] issue #8: the slave holds within 0.2 s of losing the input
DELIVERY_S = 0.02  # [s] allowance for delivery of the last input + the slave tick that took it


def net_args(port: int, listen: bool) -> list[str]:
    if listen:
        return ["--listen", f"tcp/127.0.0.1:{port}"]
    return ["--listen", "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}"]


class Watch:
    """Recorder + live event watch in the test process."""

    def __init__(self, port: int, path) -> None:
        self.bus = open_bus(  # as `telerobot record` opens it: samples stamped on arrival (the log times)
            NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",)),
            arrival_stamps=True,
        )
        self.path = str(path)
        self.rec = Recorder(self.bus, self.path, {"scenario": "watchdog test"})
        self.events = self.bus.subscribe("slave/event", mode="fifo")
        self.state = self.bus.subscribe("slave/state", mode="latest")
        self.kinds: list[str] = []

    def kind_count(self, kind: str) -> int:
        self.kinds.extend(e.kind for e in self.events.take())
        return self.kinds.count(kind)

    def latest_state(self):
        self.state.take()
        return self.state.last

    def close(self):
        self.rec.close()
        self.bus.close()
        return read_recording(self.path)


def stop(p: subprocess.Popen) -> None:
    assert stop_process(p, log_path=p.logname) == 0, open(p.logname).read()[-3000:]  # type: ignore[attr-defined]


def hold_reaction(rec, input_topic: str, t_kill_log_ns: int) -> dict:
    """From the recording: stamps of the last input before the kill, the hold event and states."""
    last_in = max(m.stamp_ns for _, log_ns, m in rec.messages(input_topic) if log_ns < t_kill_log_ns)
    holds = [m for _, _, m in rec.messages("slave/event") if m.kind == "hold" and m.stamp_ns > last_in]
    assert holds, "no slave/event hold after the input stopped"
    hold_ev = holds[0]
    st = [(m.stamp_ns, m.holding) for _, _, m in rec.messages("slave/state") if m.stamp_ns > last_in]
    stamps = np.array([s for s, _ in st])
    holding = np.array([h for _, h in st])
    first = int(np.argmax(holding))
    assert holding[first], "slave/state never says holding after the input stopped"
    prev = stamps[first - 1] if first > 0 else last_in
    return {
        "last_input_ns": last_in,
        "hold_event_ns": hold_ev.stamp_ns,
        "reaction_s": (stamps[first] - last_in) / 1e9,
        "event_reaction_s": (hold_ev.stamp_ns - last_in) / 1e9,
        "prev_tick_after_s": (prev - last_in) / 1e9,
        "tick_gap_s": (stamps[first] - prev) / 1e9,
    }


def check_reaction(r: dict, what: str) -> None:
    print(
        f"{what}: hold {r['reaction_s'] * 1e3:.1f} ms after the last input "
        f"(event {r['event_reaction_s'] * 1e3:.1f} ms; slave tick gap at the hold {r['tick_gap_s'] * 1e3:.2f} ms)"
    )
    assert r["reaction_s"] >= TIMEOUT_S, "held before the timeout"
    # the hold fired at the first slave tick past the deadline
    assert r["prev_tick_after_s"] <= TIMEOUT_S + DELIVERY_S, r
    assert r["reaction_s"] - r["tick_gap_s"] <= TIMEOUT_S + DELIVERY_S, r
    assert TIMEOUT_S + DELIVERY_S <= HOLD_WITHIN_S


@pytest.mark.slow
def test_master_killed_slave_holds_then_restarted_master_takes_over(procs, tmp_path):
    port = free_port()
    slave = procs.start(
        "slave",
        [
            "-m",
            "telerobot",
            "slave",
            "--scenario",
            "idle",
            "--metrics",
            str(tmp_path / "slave.json"),
            *net_args(port, True),
        ],
    )
    watch = Watch(port, tmp_path / "rec.mcap")
    try:
        wait_until(lambda: watch.latest_state() is not None, 60, "slave/state", [slave])
        master_args = ["-m", "telerobot", "master", "--input", "hold", "--keep-running", *net_args(port, False)]
        m1 = procs.start("master", master_args)
        wait_until(lambda: (watch.latest_state().cmd_seq or 0) > 30, 60, "commands reaching the slave", [m1, slave])
        t_kill = time.time_ns()
        m1.kill()
        m1.wait(timeout=10)
        wait_until(lambda: watch.kind_count("hold") >= 1, 30, "slave hold event", [slave])
        wait_until(lambda: watch.latest_state().holding, 30, "slave/state holding", [slave])
        m2 = procs.start("master", master_args)
        wait_until(lambda: watch.kind_count("resume") >= 1, 60, "slave resume event", [m2, slave])
        wait_until(lambda: not watch.latest_state().holding, 30, "slave/state not holding", [slave])
        stop(m2)
        stop(slave)
    finally:
        rec = watch.close()
    r = hold_reaction(rec, "master/command", t_kill)
    check_reaction(r, "master SIGKILL")
    kinds = [m.kind for _, _, m in rec.messages("slave/event")]
    assert kinds.index("resume", kinds.index("hold")) > 0
    # the resume came with the new master's commands (its seq restarted at 1)
    st = [m for _, _, m in rec.messages("slave/state") if m.stamp_ns > r["hold_event_ns"] and not m.holding]
    assert st and st[0].cmd_seq < 16
    metrics = json.loads((tmp_path / "slave.json").read_text())
    assert metrics["node_metrics"]["holds"] >= 1 and metrics["stop_reason"] == "SIGTERM"


COLLISION_PUBLISHER = """
import sys, time
from common.messages import ArmCollision, CollisionInfo
from common.netconfig import NetConfig
from common.zenoh_bus import open_bus
from slave.config import SlaveConfig
port = int(sys.argv[1])
bus = open_bus(NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",)))
pub = bus.publisher("perception/collision")
t0 = time.monotonic()
k = 0
while True:
    pub.publish(CollisionInfo(frame_stamp_ns=time.time_ns(), arms={"right": ArmCollision()}))
    k += 1
    time.sleep(max(0.0, t0 + k / 30.0 - time.monotonic()))
"""


@pytest.mark.slow
def test_perception_killed_slave_holds_then_resumes(procs, tmp_path):
    port = free_port()
    slave = procs.start(
        "slave",
        ["-m", "telerobot", "slave", "--scenario", "idle", "--set", "perception.source=kinect", *net_args(port, True)],
    )
    watch = Watch(port, tmp_path / "rec.mcap")
    try:
        wait_until(lambda: watch.latest_state() is not None, 60, "slave/state", [slave])
        # no perception at all yet: the perception watchdog holds from the start
        wait_until(lambda: watch.latest_state().stale_perception, 30, "stale perception", [slave])
        p1 = procs.start("perception", ["-c", COLLISION_PUBLISHER, str(port)])
        wait_until(
            lambda: (watch.latest_state().collision_seq or 0) > 30, 60, "collision info at the slave", [p1, slave]
        )
        assert not watch.latest_state().holding
        t_kill = time.time_ns()
        p1.kill()
        p1.wait(timeout=10)
        wait_until(lambda: watch.latest_state().holding, 30, "slave/state holding", [slave])
        resumes = watch.kind_count("resume")
        p2 = procs.start("perception", ["-c", COLLISION_PUBLISHER, str(port)])
        wait_until(lambda: watch.kind_count("resume") > resumes, 60, "slave resume", [p2, slave])
        wait_until(lambda: not watch.latest_state().holding, 30, "not holding", [slave])
        stop(slave)
    finally:
        rec = watch.close()
    r = hold_reaction(rec, "perception/collision", t_kill)
    check_reaction(r, "perception SIGKILL")
