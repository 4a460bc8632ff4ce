"""ZenohBus and NetConfig over real Zenoh sessions on loopback.

Every session here has multicast scouting off and explicit endpoints on a free loopback
port, so tests neither see nor disturb anything else on the machine or the LAN. Waits are
on conditions with timeouts; nothing asserts timing.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from common.errors import BusError, ConfigError
from common.messages import Event, MasterCommand, SlaveState
from common.netconfig import NetConfig, add_connection_args, validate_endpoint
from common.waiting import free_port, wait_until
from common.zenoh_bus import ZenohBus, open_bus

log = logging.getLogger(__name__)
PY = sys.executable


def server_conf(port: int, robot: str = "baxter") -> NetConfig:
    return NetConfig(mode="peer", listen=(f"tcp/127.0.0.1:{port}",), connect=(), robot=robot)


def client_conf(port: int, robot: str = "baxter") -> NetConfig:
    return NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",), robot=robot)


@pytest.fixture
def pair():
    port = free_port()
    a = open_bus(server_conf(port))
    b = open_bus(client_conf(port))
    yield a, b
    b.close()
    a.close()


# -- netconfig -----------------------------------------------------------------------
def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_connection_args(p)
    return p.parse_args(argv)


@pytest.mark.parametrize(
    "ep",
    [
        "foo",
        "tcp//1.2.3.4:7447",
        "tcp/127.0.0.1",
        "tcp/127.0.0.1:99999",
        "tcpx/1.2.3.4:5",
        "tcp/::1:7447",
        "tcp/300.1.1.1:7447",
        "tcp/host name:1",
        "",
    ],
)
def test_bad_connect_endpoint_is_a_config_error(ep):
    with pytest.raises(ConfigError, match="--connect .*expected <protocol>/<host>:<port>"):
        NetConfig.from_args(parse(["--connect", ep]))


@pytest.mark.parametrize(
    "ep",
    [
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:7447",
        "udp/192.168.1.2:7448",
        "tcp/robot.local:7447",
        "tcp/0.0.0.0:0",
        "tcp/10.0.0.1:7447#iface=eth0",
        "unixsock-stream//tmp/zenoh.sock",
    ],
)
def test_good_endpoints(ep):
    assert validate_endpoint(ep) == ep


def test_bad_listen_mode_robot():
    with pytest.raises(ConfigError, match="--listen"):
        NetConfig(listen=("nope",))
    with pytest.raises(ConfigError, match="choose one of peer, client, router"):
        NetConfig(mode="broker")
    with pytest.raises(ConfigError, match="robot name"):
        NetConfig(robot="a/b")
    with pytest.raises(ConfigError, match="no such file"):
        NetConfig(config_file="/nonexistent/zenoh.json5")
    with pytest.raises(SystemExit):
        parse(["--mode", "broker"])


def test_defaults_are_loopback_only_with_multicast_off():
    nc = NetConfig.from_args(parse([]))
    conf = nc.to_zenoh_config()
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    listen = json.loads(conf.get_json("listen/endpoints"))
    assert listen and all(ep.startswith("tcp/127.0.0.1:") for ep in listen)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("mode")) == "peer"
    router = NetConfig(mode="router").to_zenoh_config()
    assert json.loads(router.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    client = NetConfig(mode="client").to_zenoh_config()
    assert json.loads(client.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_config_file_then_flags(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.1.2.3:7447"] }, // a comment\n }')
    conf = NetConfig.from_args(parse(["--config", str(f)])).to_zenoh_config()
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/10.1.2.3:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    conf = NetConfig.from_args(
        parse(["--config", str(f), "--mode", "peer", "--connect", "tcp/10.9.9.9:1"])
    ).to_zenoh_config()
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/10.9.9.9:1"]
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="not a valid Zenoh config"):
        NetConfig(config_file=str(bad)).to_zenoh_config()


# -- bus ------------------------------------------------------------------------------
def gather(sub, n: int, what: str = "messages", timeout_s: float = 30.0) -> list:
    """take() until ``sub`` has received ``n`` payloads (a drained subscription counts at take)."""
    got: list = []
    wait_until(lambda: got.extend(sub.take()) or sub.received >= n, timeout_s=timeout_s, what=what)
    return got


def test_latest_vs_fifo(pair):
    a, b = pair
    latest = b.subscribe("master/command", mode="latest")
    fifo = b.subscribe("master/command", mode="fifo")
    pub = a.publisher("master/command")
    assert a.wait_for_subscribers("master/command")
    for i in range(50):
        pub.publish(MasterCommand(x_m=np.array([float(i), 0.0, 0.0])))
    got = gather(fifo, 50, "50 commands")  # both rings are fed by the same arrival of each sample
    assert [m.seq for m in got] == list(range(1, 51))
    assert [m.x_m[0] for m in got] == [float(i) for i in range(50)]
    assert all(m.src == a.src for m in got)
    newest = latest.take()
    assert len(newest) == 1 and newest[0].seq == 50
    assert latest.stats()["superseded"] == 49  # the 49 older ones were never decoded
    assert latest.take() == [] and fifo.take() == []
    # an older seq of the same publisher (a reordered or replayed message) is stale for latest, kept by fifo
    a.send_raw("master/command", MasterCommand(src=a.src).stamped(40, a.now_ns() - 1_000_000_000).to_bytes())
    assert [m.seq for m in gather(fifo, 51, "the stale command")] == [40]
    wait_until(lambda: latest.take() == [] and latest.received == 51, what="the stale command (latest)")
    assert latest.stale == 1


def test_garbage_is_rejected_and_the_subscription_keeps_working(pair):
    a, b = pair
    seen = []
    sub = b.subscribe("master/command", mode="fifo", on_reject=lambda t, e: seen.append((t, e.reason)))
    assert a.wait_for_subscribers("master/command")
    a.send_raw("master/command", b"\xc1 definitely not msgpack")
    a.send_raw("master/command", MasterCommand(x_d=np.array([np.nan, 0, 0])).stamped(1, a.now_ns()).to_bytes())
    pub = a.publisher("master/command")
    pub.publish(MasterCommand())
    msgs = gather(sub, 3, "three payloads")
    assert [m.seq for m in msgs] == [1]
    assert sub.stats()["rejected"] == {"not msgpack": 1, "not finite": 1}
    assert seen == [("master/command", "not msgpack"), ("master/command", "not finite")]
    pub.publish(MasterCommand())
    assert [m.seq for m in gather(sub, 4, "the next good command")] == [2]


def test_every_put_carries_a_msgpack_encoding_with_the_schema_name(pair):
    a, b = pair
    import zenoh

    got = []
    zsub = b.session.declare_subscriber("telerobot/baxter/**", zenoh.handlers.Callback(lambda s: got.append(s)))
    try:
        assert a.wait_for_subscribers("slave/state") and a.wait_for_subscribers("master/event")
        a.publisher("slave/state").publish(SlaveState())
        a.publisher("master/event").publish(Event(node="master"))
        a.send_raw("master/command", MasterCommand().to_bytes())
        wait_until(lambda: len(got) == 3, what="three samples")
    finally:
        zsub.undeclare()
    enc = {str(s.key_expr): str(s.encoding) for s in got}
    assert enc == {
        "telerobot/baxter/slave/state": "application/msgpack;SlaveState",
        "telerobot/baxter/master/event": "application/msgpack;Event",
        "telerobot/baxter/master/command": "application/msgpack;MasterCommand",
    }


def test_tap_sees_relative_topics_of_its_robot_only():
    port = free_port()
    with (
        open_bus(server_conf(port)) as a,
        open_bus(client_conf(port)) as b,
        open_bus(client_conf(port, robot="other")) as c,
    ):
        taps = []
        b.tap(lambda topic, data, recv_ns: taps.append((topic, data, recv_ns)))
        only_slave = []
        b.tap(lambda topic, data, recv_ns: only_slave.append(topic), "slave/*")
        assert a.wait_for_subscribers("slave/state") and not c.has_subscribers("slave/state")
        a.publisher("slave/state").publish(SlaveState())
        a.publisher("master/event").publish(Event(node="master"))
        c.publisher("slave/state").publish(SlaveState())
        wait_until(lambda: len(taps) == 2, what="two tapped payloads")
        time.sleep(0.1)  # the other robot's message would have arrived by now: check it didn't
        assert sorted(t for t, _, _ in taps) == ["master/event", "slave/state"]
        assert only_slave == ["slave/state"]
        assert all(isinstance(d, bytes) and r > 0 for _, d, r in taps)


def test_open_shortens_the_gil_switch_interval_and_never_lengthens_it():
    # the callbacks' receive stamps wait for the GIL: a session opens with it at 0.5 ms at most
    from common.realtime import SWITCH_INTERVAL_S

    old = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.005)
        with open_bus(server_conf(free_port())):
            assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        sys.setswitchinterval(0.0001)
        with open_bus(server_conf(free_port())):
            assert sys.getswitchinterval() == pytest.approx(0.0001)
    finally:
        sys.setswitchinterval(old)


def test_callbacks_are_direct_no_python_thread_in_between():
    # a local publication is delivered inside put, in the publishing thread; a remote one on
    # a Zenoh thread (a thread Python did not start), not on a Python thread fed by a channel
    import threading

    port = free_port()
    with open_bus(server_conf(port)) as a, open_bus(client_conf(port)) as b:
        where = []
        a.tap(lambda t, d, r: where.append((t, threading.get_ident(), threading.current_thread())), "**")
        a.publisher("slave/state").publish(SlaveState())
        assert [(t, i) for t, i, _ in where] == [("slave/state", threading.get_ident())]
        assert b.wait_for_subscribers("master/command")
        b.publisher("master/command").publish(MasterCommand())
        wait_until(lambda: len(where) == 2, what="the remote command")
        topic, ident, th = where[1]
        assert topic == "master/command" and ident != threading.get_ident()
        assert isinstance(th, threading._DummyThread)


def test_indirect_callbacks_run_on_a_python_thread():
    # the recorder's bus: Zenoh queues samples to a Python thread it started
    import threading

    port = free_port()
    with open_bus(server_conf(port), direct_callbacks=False) as a, open_bus(client_conf(port)) as b:
        where = []
        a.tap(lambda t, d, r: where.append(threading.current_thread()), "**")
        assert b.wait_for_subscribers("master/command")
        b.publisher("master/command").publish(MasterCommand())
        wait_until(lambda: len(where) == 1, what="the remote command")
        assert not isinstance(where[0], threading._DummyThread) and where[0] is not threading.current_thread()


def test_closed_bus_refuses_and_close_is_idempotent():
    port = free_port()
    bus = open_bus(server_conf(port))
    assert isinstance(bus, ZenohBus) and bus.key("slave/state") == "telerobot/baxter/slave/state"
    bus.close()
    bus.close()
    with pytest.raises(BusError):
        bus.publisher("slave/state").publish(SlaveState())


CHILD_PUBLISHER = r"""
import sys, time
import numpy as np
from common.messages import MasterCommand
from common.netconfig import NetConfig
from common.zenoh_bus import open_bus

port, n, hz = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
nc = NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",))
with open_bus(nc) as bus:
    pub = bus.publisher("master/command")
    if not bus.wait_for_subscribers("master/command", 15):
        sys.exit(3)
    t0 = time.monotonic()
    for i in range(n):
        pub.publish(MasterCommand(x_m=np.array([float(i), 0.0, 0.0])))
        if hz > 0:
            wait = t0 + (i + 1) / hz - time.monotonic()
            if wait > 0:
                time.sleep(wait)
    print(f"sent {n} in {time.monotonic() - t0:.3f} s", flush=True)
    sys.stdin.readline()  # keep the session until the parent has everything
"""


def test_two_processes_1000_commands_none_lost_in_order():
    n = 1000
    port = free_port()
    with open_bus(server_conf(port)) as bus:
        sub = bus.subscribe("master/command", mode="fifo")
        lat_us = []
        bus.tap(
            lambda t, data, recv_ns: lat_us.append((recv_ns - MasterCommand.from_bytes(data).stamp_ns) / 1e3),
            "master/command",
        )
        child = subprocess.Popen(
            [PY, "-c", CHILD_PUBLISHER, str(port), str(n), "1000"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            msgs = []
            wait_until(
                lambda: msgs.extend(sub.take()) or sub.received >= n or child.poll() is not None,
                timeout_s=30,
                what=f"{n} commands",
            )
            assert child.poll() is None, child.stderr.read()
            child.stdin.close()
            assert child.wait(timeout=10) == 0
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    assert [m.seq for m in msgs] == list(range(1, n + 1))
    assert [int(m.x_m[0]) for m in msgs] == list(range(n))
    st = sub.stats()
    assert {k: st[k] for k in ("received", "accepted", "stale", "overflow", "rejected")} == {
        "received": n,
        "accepted": n,
        "stale": 0,
        "overflow": 0,
        "rejected": {},
    }
    assert len(st["publishers"]) == 1 and next(iter(st["publishers"].values())) == {"received": n, "accepted": n}
    log.info(
        "one-way latency over %d msgs at 1 kHz: p50 %.0f us, p99 %.0f us",
        len(lat_us),
        np.percentile(lat_us, 50),
        np.percentile(lat_us, 99),
    )


def test_explicit_empty_connect_means_none():
    conf = NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=()).to_zenoh_config()
    assert json.loads(conf.get_json("connect/endpoints")) == []
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]


ROUTER = r"""
import argparse, sys
from telerobot.cli import router as cmd_router
p = argparse.ArgumentParser()
cmd_router.register(p.add_subparsers())
args = p.parse_args(["router", "--listen", f"tcp/127.0.0.1:{sys.argv[1]}", "--duration", "30"])
sys.exit(args.func(args))
"""


def test_router_command_routes_between_clients():
    port = free_port()
    router = subprocess.Popen([PY, "-c", ROUTER, str(port)], stderr=subprocess.PIPE, text=True)
    try:
        assert "telerobot router" in router.stderr.readline()
        client = NetConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
        with open_bus(client) as a, open_bus(client) as b:
            sub = b.subscribe("slave/state", mode="fifo")
            assert a.wait_for_subscribers("slave/state")
            pub = a.publisher("slave/state")
            for _ in range(100):
                pub.publish(SlaveState())
            assert [m.seq for m in gather(sub, 100, "100 states through the router")] == list(range(1, 101))
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=10) == 0
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()


def test_ingress_limit_drops_a_fast_topic_on_arrival_and_keeps_the_others():
    from common.zenoh_bus import with_ingress_limits

    port = free_port()
    limited = with_ingress_limits(client_conf(port), {"slave/state": 50.0})
    with open_bus(server_conf(port)) as a, open_bus(limited) as b:
        got = {"slave/state": 0, "master/command": 0}
        b.tap(lambda t, d, r: got.__setitem__(t, got[t] + 1), "**")
        assert a.wait_for_subscribers("slave/state") and a.wait_for_subscribers("master/command")
        n = 400
        t0 = time.monotonic()
        for _ in range(n):  # ~2 kHz
            a.publisher("slave/state").publish(SlaveState())
            a.publisher("master/command").publish(MasterCommand())
            time.sleep(0.0005)
        elapsed = time.monotonic() - t0
        wait_until(lambda: got["master/command"] == n, what="every command")
        time.sleep(0.2)
    # at most one state per 20 ms got through (plus the first), every command did
    assert 1 <= got["slave/state"] <= elapsed * 50.0 + 2, (got, elapsed)
    assert got["slave/state"] < n / 4


def test_ingress_limits_reject_bad_rates_and_leave_no_limit_alone():
    from common.zenoh_bus import with_ingress_limits

    conf = client_conf(free_port())
    assert with_ingress_limits(conf, {}) is conf
    for bad in (0.0, -1.0, float("nan"), "fast"):
        with pytest.raises(ConfigError, match="slave/state"):
            with_ingress_limits(conf, {"slave/state": bad})


def test_node_subscriptions_become_ingress_limits_only_for_latest():
    from common.node import Sub

    port = free_port()
    with open_bus(
        server_conf(port),
        subscriptions=[Sub("slave/state", "latest", max_rate_hz=100.0), Sub("master/command", "latest")],
    ) as bus:
        assert isinstance(bus, ZenohBus)
    with pytest.raises(ConfigError, match="fifo"):
        open_bus(server_conf(free_port()), subscriptions=[Sub("slave/event", "fifo", max_rate_hz=10.0)])


# -- errors in our words ------------------------------------------------------------------
def test_a_client_with_nothing_at_its_endpoint_is_told_so_in_our_words(caplog):
    port = free_port()
    with caplog.at_level("INFO", logger="common.zenoh_bus"):
        with pytest.raises(BusError) as err:
            open_bus(NetConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), listen=()))
    text = str(err.value)
    assert f"nothing listens at tcp/127.0.0.1:{port}; is the router up?" in text
    assert ".rs:" not in text and "cargo" not in text  # no Rust source paths
    raw = [r.getMessage() for r in caplog.records if "zenoh.open failed" in r.getMessage()]
    assert raw and "Unable to connect" in raw[0]  # the raw text is kept for -v


@pytest.mark.slow
def test_a_peer_whose_connect_nobody_answers_warns_once(monkeypatch, caplog):
    import common.zenoh_bus as zb

    monkeypatch.setattr(zb, "NO_PEER_WARNING_S", 0.3)
    port = free_port()
    with caplog.at_level("WARNING", logger="common.zenoh_bus"):
        with open_bus(client_conf(port)):
            wait_until(lambda: any("no Zenoh peer" in r.getMessage() for r in caplog.records), 10, "the warning")
            time.sleep(0.5)
    lines = [r.getMessage() for r in caplog.records if "no Zenoh peer" in r.getMessage()]
    assert len(lines) == 1 and f"nothing answers at tcp/127.0.0.1:{port}" in lines[0]
    caplog.clear()
    monkeypatch.setattr(zb, "NO_PEER_WARNING_S", 2.0)
    with open_bus(server_conf(port)), open_bus(client_conf(port)) as b:  # someone answers: no warning
        wait_until(b.connected, 10, "the link")
        time.sleep(2.5)
    assert not [r for r in caplog.records if "no Zenoh peer" in r.getMessage()]
