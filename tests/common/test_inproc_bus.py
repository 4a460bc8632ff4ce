"""The in-process bus: sim-time delay, seeded jitter and loss, receive semantics, rejections."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.errors import ConfigError, MessageError
from common.inproc_bus import InProcessBus, LinkSpec
from common.messages import MasterCommand

MS = 1_000_000


def _cmd(x: float) -> MasterCommand:
    return MasterCommand(x_d=np.array([x, 0.0, 0.0]))


def test_delivery_waits_for_the_configured_delay_in_sim_time():
    bus = InProcessBus({"master/command": {"ms": 20}})
    sub = bus.subscribe("master/command", mode="fifo")
    pub = bus.publisher("master/command")
    bus.advance(5 * MS)
    pub.publish(_cmd(1.0))
    bus.advance(24 * MS)
    assert sub.take() == []  # 19 ms after publishing: not yet
    bus.advance(25 * MS)
    got = sub.take()
    assert len(got) == 1 and got[0].stamp_ns == 5 * MS and got[0].seq == 1
    assert sub.last_recv_ns == 25 * MS


@pytest.mark.slow
def test_loss_rate_is_statistically_right_and_seeded():
    n, p = 20_000, 0.1
    counts = []
    for seed in (1, 1, 2):
        bus = InProcessBus({"master/command": {"loss": p}}, seed=seed)
        sub = bus.subscribe("master/command", mode="fifo")
        pub = bus.publisher("master/command")
        for _ in range(n):
            pub.publish(_cmd(0.0))
        counts.append(len(sub.take()))
    assert counts[0] == counts[1]  # same seed, same drops
    # binomial: 5 sigma bounds
    sigma = math.sqrt(n * p * (1 - p))
    for c in counts:
        assert abs((n - c) - n * p) < 5 * sigma


def test_jitter_spreads_delivery_around_the_mean_delay():
    bus = InProcessBus({"slave/state": {"ms": 50, "jitter_ms": 5}}, seed=3)
    sub = bus.subscribe("slave/state", mode="fifo")
    pub = bus.publisher("slave/state")
    from common.messages import SlaveState

    for _ in range(2000):
        pub.publish(SlaveState())
    arrivals = []
    for t in range(0, 100 * MS, MS // 10):
        bus.advance(t)
        arrivals += [t] * len(sub.take())
    a = np.array(arrivals) / MS
    assert len(a) == 2000
    assert abs(a.mean() - 50.0) < 0.5 and 3.5 < a.std() < 6.5


def test_latest_wins_discards_stale_and_fifo_keeps_all():
    bus = InProcessBus()
    latest = bus.subscribe("master/command", mode="latest")
    fifo = bus.subscribe("master/command", mode="fifo")
    pub = bus.publisher("master/command")
    for i in range(5):
        pub.publish(_cmd(float(i)))
    got = latest.take()
    assert len(got) == 1 and got[0].x_d[0] == 4.0
    assert [m.seq for m in fifo.take()] == [1, 2, 3, 4, 5]
    # an older seq of the same publisher arriving late (reordering) is stale for latest-wins
    old = dataclasses.replace(_cmd(9.0), seq=2, stamp_ns=0, src=bus.src).to_bytes()
    bus.send_raw("master/command", old)
    assert latest.take() == [] and latest.stale == 1
    # the same from another publisher is not stale: it is another publisher's, not followed
    bus.send_raw("master/command", dataclasses.replace(_cmd(9.0), seq=2, src=bus.src + 1).to_bytes())
    assert latest.take() == [] and latest.stale == 1 and latest.other == 1
    assert [m.x_d[0] for m in fifo.take()] == [9.0, 9.0]


def test_sessions_have_their_own_seeded_src_and_tokens_go_with_them():
    a, b = InProcessBus(seed=4), InProcessBus(seed=4)
    sa, sb = a.node_session(), b.node_session()
    assert a.src == b.src and sa.src == sb.src and sa.src != a.src  # seeded: a rerun is the same
    assert InProcessBus(seed=5).src != a.src
    seen = []
    a.watch_tokens(lambda k, alive: seen.append((k, alive)))
    sa.declare_token(f"@node/slave/{sa.src}/0/start/1")
    assert a.src_gone(sa.src) is False
    sa.close()
    assert seen == [(f"@node/slave/{sa.src}/0/start/1", True), (f"@node/slave/{sa.src}/0/start/1", False)]
    assert a.src_gone(sa.src) is True
    pub = sa.publisher("master/command")
    assert pub is sa.publisher("master/command") and pub.src == sa.src


def test_garbage_is_rejected_counted_and_reported_and_the_bus_keeps_working():
    bus = InProcessBus()
    seen: list[MessageError] = []
    sub = bus.subscribe("master/command", mode="fifo", on_reject=lambda t, e: seen.append(e))
    bus.send_raw("master/command", b"\x00garbage")
    bus.send_raw("master/command", _cmd(float("nan")).to_bytes())
    bus.publisher("master/command").publish(_cmd(1.0))
    got = sub.take()
    assert len(got) == 1 and got[0].x_d[0] == 1.0
    assert sum(sub.rejected.values()) == 2 and len(seen) == 2
    assert {e.reason for e in seen} == {"not msgpack", "not finite"}


def test_taps_see_every_payload_undelayed():
    bus = InProcessBus({"master/command": {"ms": 100, "loss": 0.5}}, seed=0)
    tapped = []
    bus.tap(lambda topic, data, now: tapped.append((topic, now)))
    pub = bus.publisher("master/command")
    for _ in range(100):
        pub.publish(_cmd(0.0))
    assert len(tapped) == 100 and all(now == 0 for _, now in tapped)


def test_bad_link_specs_are_config_errors():
    for bad in ({"ms": -1}, {"loss": 1.5}, {"jitter": 3}, {"ms": float("nan")}, 5):
        with pytest.raises(ConfigError):
            InProcessBus({"master/command": bad})
    assert LinkSpec.parse("x", {"ms": 3}).ms == 3


def test_in_process_the_same_role_rules_a_second_slave_is_refused_a_master_may_take_over():
    from common.host import NodeHost
    from common.node import Node
    from common.presence import RoleTaken

    class Fake(Node):
        def __init__(self, name: str) -> None:
            self.name = name

        def subscriptions(self):
            return []

        def publications(self):
            return []

        def step(self, now_ns, inbox):
            return []

    bus = InProcessBus(seed=1)
    events = []
    bus.tap(lambda t, d, r: events.append((t, d)), "*")
    NodeHost(Fake("slave"), bus).start(0)
    with pytest.raises(RoleTaken, match="another slave is running for robot 'baxter'"):
        NodeHost(Fake("slave"), bus).start(0)
    m1 = NodeHost(Fake("master"), bus)
    m1.start(0)
    with pytest.raises(RoleTaken, match="--takeover"):
        NodeHost(Fake("master"), bus).start(0)
    m2 = NodeHost(Fake("master"), bus, takeover=True)
    m2.start(MS)
    assert m1.presence.lost == f"taken over by master {m2.bus.src} (pid {m1.presence.me.pid})"
    assert m2.presence.lost is None and [t.src for t in m2.presence.replaced] == [m1.bus.src]
    # deterministic: the same seed gives the same publisher ids
    again = InProcessBus(seed=1)
    assert NodeHost(Fake("slave"), again).bus.src == NodeHost(Fake("x"), InProcessBus(seed=1)).bus.src
