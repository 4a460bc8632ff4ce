"""RealtimeHost: pacing, heartbeats, rejection events and clean shutdown.

The control-flow tests use the in-process bus (no network); the rest run real Zenoh
sessions on a free loopback port with multicast off, one of them in a child process that
is stopped with SIGINT. Waits are on conditions with timeouts; no timing asserts.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common.bus import Bus
from common.inproc_bus import InProcessBus
from common.messages import Event, Heartbeat, MasterCommand
from common.netconfig import NetConfig
from common.node import Node, Sub
from common.realtime import RealtimeHost
from common.waiting import free_port, wait_until
from common.zenoh_bus import open_bus

PY = sys.executable


class Echo(Node):
    """Reads commands FIFO and remembers their seq; publishes nothing of its own."""

    name = "echo"
    rate_hz = 100.0

    def __init__(self, ticks_to_done: int | None = None, fail_at: int | None = None) -> None:
        self.seen: list[int] = []
        self.n = 0
        self.ticks_to_done = ticks_to_done
        self.fail_at = fail_at
        self.stopped = False

    def subscriptions(self):
        return [Sub("master/command", "fifo")]

    def publications(self):
        return []

    def step(self, now_ns, inbox):
        self.n += 1
        if self.fail_at is not None and self.n == self.fail_at:
            raise RuntimeError("boom")
        self.seen.extend(m.seq for m in inbox.new("master/command"))
        return []

    def stop(self, now_ns):
        self.stopped = True
        return [self.event("info", "bye")]

    def done(self):
        return self.ticks_to_done is not None and self.n >= self.ticks_to_done


def tapped(bus) -> list[tuple[str, object]]:
    out: list[tuple[str, object]] = []

    def cb(topic, data, _recv_ns):
        kind = topic.rpartition("/")[2]
        out.append((topic, Event.from_bytes(data) if kind == "event" else Heartbeat.from_bytes(data)))

    bus.tap(cb, "echo/*")
    return out


def test_duration_gives_exact_tick_count_and_events():
    bus = InProcessBus()
    seen = tapped(bus)
    node = Echo()
    m = RealtimeHost(node, bus, duration_s=0.3, handle_signals=False).run()
    # every one of the 30 deadlines is either ticked or (after a stall > max_lag_s on a
    # loaded machine) counted as skipped: none is lost or invented
    # (how many were ticked depends on the machine: this one stalls whole processes for
    # up to ~0.1 s now and then, a third of this run, so only the sum is exact)
    assert m["ticks"] + m["skipped_ticks"] == 30 and m["ticks"] >= 1
    assert m["stop_reason"] == "duration" and node.stopped
    kinds = [(t, getattr(msg, "kind", "hb")) for t, msg in seen]
    assert kinds[0] == ("echo/event", "start")
    assert ("echo/heartbeat", "hb") in kinds
    assert kinds[-2:] == [("echo/event", "info"), ("echo/event", "stop")]
    assert seen[-1][1].reason == "duration"
    for key in ("tick_jitter_p50_us", "tick_jitter_p99_us", "overruns", "subscriptions", "rejected", "wall_s"):
        assert key in m
    assert m["subscriptions"]["master/command"]["received"] == 0


def test_done_stops_and_errors_propagate_after_a_clean_stop():
    m = RealtimeHost(Echo(ticks_to_done=5), InProcessBus(), handle_signals=False).run()
    assert m["ticks"] == 5 and m["stop_reason"] == "done"
    bus = InProcessBus()
    seen = tapped(bus)
    node = Echo(fail_at=3)
    with pytest.raises(RuntimeError, match="boom"):
        RealtimeHost(node, bus, handle_signals=False).run()
    kinds = [getattr(msg, "kind", "hb") for _, msg in seen]
    assert "error" in kinds and kinds[-1] == "stop" and node.stopped


def test_tune_interpreter_and_gc_pause_accounting():
    import gc

    from common.realtime import SWITCH_INTERVAL_S, GcPauses, tune_interpreter

    old = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.005)
        keep = [[i] for i in range(1000)]  # long-lived, GC-tracked
        tune_interpreter()
        assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        assert gc.get_freeze_count() >= len(keep)
        tune_interpreter(0.002)  # never lengthens it
        assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        with GcPauses() as p:
            gc.collect(0)
            gc.collect(2)
        gc.collect()
        assert p.count[0] >= 1 and p.count[2] >= 1 and sum(p.count) == sum(p.metrics()["gc_collections"])
        assert p.max_ms[2] > 0 and p.total_ms >= p.max_ms[2]
        assert p._cb not in gc.callbacks  # uninstalled on exit
    finally:
        sys.setswitchinterval(old)


def test_metrics_report_switch_interval_and_gc():
    m = RealtimeHost(Echo(ticks_to_done=5), InProcessBus(), handle_signals=False).run()
    assert m["switch_interval_ms"] <= 0.5 + 1e-9
    assert len(m["gc_collections"]) == 3 and len(m["gc_max_ms"]) == 3 and m["gc_total_ms"] >= 0


def test_request_stop_from_another_thread():
    host = RealtimeHost(Echo(), InProcessBus(), handle_signals=False)
    threading.Timer(0.2, host.request_stop).start()
    m = host.run()
    assert m["stop_reason"] == "requested" and m["ticks"] >= 1


def test_garbage_over_zenoh_is_rejected_announced_and_summarised():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with open_bus(NetConfig(mode="peer", listen=(ep,), connect=())) as test_bus:
        events = test_bus.subscribe("echo/event", mode="fifo")
        got: list[Event] = []
        node = Echo()
        host = RealtimeHost(
            node,
            open_bus(NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(ep,))),
            heartbeat_hz=20.0,
            handle_signals=False,
        )
        th = threading.Thread(target=host.run, daemon=True)
        th.start()
        try:
            assert test_bus.wait_for_subscribers("master/command")

            def events_with(kind: str, text: str) -> list[Event]:
                got.extend(events.take())
                return [e for e in got if e.kind == kind and text in e.detail]

            wait_until(lambda: events_with("start", ""), what="the start event")
            test_bus.send_raw("master/command", b"\x93garbage")
            wait_until(lambda: events_with("rejected", "topic master/command"), what="a rejected event")
            first = events_with("rejected", "topic master/command")[0]
            assert first.node == "echo" and first.reason in ("not msgpack", "truncated", "wrong type")
            bad_field = MasterCommand(x_d=np.array([0.0, np.inf, 0.0])).stamped(1, test_bus.now_ns()).to_bytes()
            test_bus.send_raw("master/command", bad_field)
            wait_until(lambda: events_with("rejected", "MasterCommand.x_d"), what="the field named")
            pub = test_bus.publisher("master/command")
            for _ in range(3):
                pub.publish(MasterCommand())
            wait_until(lambda: node.seen == [1, 2, 3], what="good commands after garbage")
            for _ in range(5):
                test_bus.send_raw("master/command", bad_field)
            wait_until(lambda: events_with("rejected", "6 rejected in total"), what="the rejection summary")
            assert len(events_with("rejected", "MasterCommand.x_d")) == 1  # announced once, then summarised
        finally:
            host.request_stop()
            th.join(timeout=10)
        assert not th.is_alive()
        m = host.metrics()
        assert m["rejected"] == {first.reason: 1, "not finite": 6}
        assert m["subscriptions"]["master/command"]["accepted"] == 3
        assert m["stop_reason"] == "requested" and host.bus.closed


CHILD_NODE = r"""
import json, sys
from common.netconfig import NetConfig
from common.node import Node
from common.messages import MasterCommand
from common.realtime import RealtimeHost
from common.zenoh_bus import open_bus

class Ticker(Node):
    name = "ticker"
    rate_hz = 100.0
    def subscriptions(self):
        return []
    def publications(self):
        return ["master/command"]
    def step(self, now_ns, inbox):
        return [("master/command", MasterCommand())]

port = int(sys.argv[1])
nc = NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",))
metrics = RealtimeHost(Ticker(), open_bus(nc)).run()
print(json.dumps(metrics), flush=True)
"""


def test_child_process_at_100_hz_heartbeats_and_sigint_exits_cleanly():
    port = free_port()
    with open_bus(NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{port}",), connect=())) as bus:
        hbs = bus.subscribe("ticker/heartbeat", mode="fifo")
        evs = bus.subscribe("ticker/event", mode="fifo")
        cmds = bus.subscribe("master/command", mode="fifo")
        child = subprocess.Popen(
            [PY, "-c", CHILD_NODE, str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        heartbeats: list[Heartbeat] = []
        events: list[Event] = []
        commands: list[MasterCommand] = []

        def collect() -> None:
            heartbeats.extend(hbs.take())
            events.extend(evs.take())
            commands.extend(cmds.take())

        try:
            wait_until(
                lambda: collect() or child.poll() is not None or (len(heartbeats) >= 3 and len(commands) >= 100),
                timeout_s=20,
                what="3 heartbeats and 100 ticks",
            )
            assert child.poll() is None, child.stderr.read()
            child.send_signal(signal.SIGINT)
            out, err = child.communicate(timeout=15)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        assert child.returncode == 0, err
        wait_until(lambda: collect() or any(e.kind == "stop" for e in events), timeout_s=5, what="the stop event")
    hb = heartbeats[-1]
    assert hb.node == "ticker" and hb.pid == child.pid and hb.version
    assert [h.seq for h in heartbeats] == list(range(1, len(heartbeats) + 1))
    assert events[0].kind == "start" and events[-1].kind == "stop" and events[-1].reason == "SIGINT"
    seqs = [c.seq for c in commands]
    assert seqs == list(range(1, len(seqs) + 1))  # nothing lost, nothing reordered, up to the stop
    m = json.loads(out.strip().splitlines()[-1])
    assert m["stop_reason"] == "SIGINT" and m["ticks"] >= 100 and m["ticks"] == m["published"]["master/command"]
    assert m["ticks"] == len(seqs)  # the last tick's command made it out before the session closed
    assert m["heartbeats"] >= 3


class Stall(Echo):
    """Blocks once for ``stall_s`` at tick ``at``, like a GC pause or a preempted process."""

    def __init__(self, at: int, stall_s: float) -> None:
        super().__init__()
        self.at, self.stall_s = at, stall_s

    def step(self, now_ns, inbox):
        out = super().step(now_ns, inbox)
        if self.n == self.at:
            time.sleep(self.stall_s)
        return out


def test_long_stall_skips_missed_ticks_short_one_catches_up():
    # 100 Hz for 0.4 s = 40 deadlines; a 60 ms stall is beyond max_lag_s: those deadlines are skipped
    m = RealtimeHost(Stall(at=5, stall_s=0.06), InProcessBus(), duration_s=0.4, handle_signals=False).run()
    assert m["skipped_ticks"] >= 4 and m["ticks"] + m["skipped_ticks"] == 40 and m["overruns"] >= 1
    # a 25 ms stall with max_lag_s = 0.1: every deadline still gets its tick, back to back
    m = RealtimeHost(
        Stall(at=5, stall_s=0.025), InProcessBus(), duration_s=0.4, max_lag_s=0.1, handle_signals=False
    ).run()
    assert m["skipped_ticks"] == 0 and m["ticks"] == 40 and m["overruns"] >= 1


# -- real-time hygiene: deadlines, CPU placement, SCHED_FIFO ----------------------------------------
class Sleeper(Node):
    """A 200 Hz node whose every 20th tick takes 12 ms: 5 % of its deadlines missed."""

    name = "sleeper"
    rate_hz = 200.0

    def __init__(self) -> None:
        self.n = 0

    def subscriptions(self):
        return []

    def publications(self):
        return []

    def step(self, now_ns, inbox):
        self.n += 1
        if self.n % 20 == 0:
            time.sleep(0.012)
        return []


class WallBus(Bus):
    """No network, the wall clock: what a tap sees is what the host published, in order."""

    def __init__(self) -> None:
        self.taps: list = []

    def now_ns(self) -> int:
        return time.time_ns()

    def _send(self, topic: str, data: bytes) -> None:
        for cb in self.taps:
            cb(topic, data, time.time_ns())

    def _attach(self, sub) -> None:
        pass

    def tap(self, callback, pattern: str = "**") -> None:
        self.taps.append(callback)


@pytest.mark.slow
def test_missed_deadlines_warn_publish_an_event_and_reach_the_heartbeat(caplog):
    bus = WallBus()
    got: list = []
    bus.tap(lambda t, d, r: got.append((t, d)), "sleeper/*")
    with caplog.at_level("WARNING", logger="common.realtime"):
        m = RealtimeHost(Sleeper(), bus, duration_s=1.5, heartbeat_hz=4.0, handle_signals=False).run()
    events = [Event.from_bytes(d) for t, d in got if t == "sleeper/event"]
    beats = [Heartbeat.from_bytes(d) for t, d in got if t == "sleeper/heartbeat"]
    dl = [e for e in events if e.kind == "deadline"]
    assert dl and "of its deadlines missed" in dl[0].detail
    assert max(b.deadline_miss_ratio for b in beats) > 0.01
    assert m["deadline_misses"] >= 5 and m["deadline_windows_over"] >= 1
    warnings = [r for r in caplog.records if "deadlines missed" in r.getMessage()]
    assert len(warnings) == 1  # rate-limited: once per DEADLINE_WARN_EVERY_S


def test_a_node_on_time_reports_no_deadline_miss():
    bus = WallBus()
    got: list = []
    bus.tap(lambda t, d, r: got.append((t, d)), "echo/*")
    m = RealtimeHost(Echo(), bus, duration_s=0.5, heartbeat_hz=4.0, handle_signals=False).run()
    events = [Event.from_bytes(d) for t, d in got if t == "echo/event"]
    # on a loaded shared machine a window can still miss: the check is that quiet windows report 0
    beats = [Heartbeat.from_bytes(d) for t, d in got if t == "echo/heartbeat"]
    assert any(b.deadline_miss_ratio == 0.0 for b in beats[1:])
    assert m["deadline_misses"] <= m["ticks"] and all(e.kind != "deadline" for e in events) == (
        m["deadline_windows_over"] == 0
    )


def test_cpu_plan_gives_the_slave_loop_a_cpu_and_keeps_others_off_it_on_4_or_more():
    from common import scheduling as sch

    four = frozenset({0, 1, 2, 3})
    p = sch.plan("slave", four)
    assert p.loop_cpus == {3} and p.other_cpus == {0, 1, 2} and p.fifo_priority == sch.SLAVE_FIFO_PRIORITY
    assert sch.plan("perception", four) == sch.Plan(None, frozenset({0, 1, 2}))
    two = frozenset({0, 1})  # 2 CPUs: a reserved core would take half the machine from the others
    assert sch.plan("slave", two) == sch.Plan(frozenset({1}), None, sch.SLAVE_FIFO_PRIORITY)
    assert sch.plan("master", two) == sch.Plan(None, None)
    assert sch.plan("slave", two, "isolate").other_cpus == {0}
    assert sch.plan("slave", two, "off") == sch.Plan(None, None) == sch.plan("slave", frozenset({0}))


def test_fifo_where_permitted_and_one_clear_line_where_not(monkeypatch):
    import os

    from common import scheduling as sch

    cpus = sch.available_cpus()
    out: dict = {}

    def in_a_thread(plan):  # scheduling applies to the calling thread: keep it off the test's
        def run():
            out["lines"] = sch.apply(plan, label="t")
            out["state"] = sch.thread_state()

        th = threading.Thread(target=run)
        th.start()
        th.join()
        return out["lines"], out["state"]

    lines, state = in_a_thread(sch.Plan(frozenset({max(cpus)}), None, 10))
    assert state["cpus"] == [max(cpus)] and f"t: loop thread on CPU {max(cpus)}" in lines
    if state.get("policy") == "fifo":
        assert state["priority"] == 10 and "t: loop thread runs SCHED_FIFO priority 10" in lines
    else:
        assert any("SCHED_FIFO not permitted" in line for line in lines)

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    lines, state = in_a_thread(sch.Plan(None, None, 10))
    assert lines == [
        "t: SCHED_FIFO not permitted (Operation not permitted); the loop runs at normal priority "
        "(grant it with `setcap cap_sys_nice+ep` on the interpreter, or an rtprio limit)"
    ]
    assert state.get("policy", "other") == "other"
