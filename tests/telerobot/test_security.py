"""--secure: per-role certificates, Zenoh mutual TLS and access control, over real sessions.

Negative checks ("never received") are made deterministic by ordering: the forger sends
its forged messages and then a marker on the same link at the same priority
(perception/collision, like master/command: express, interactive-high); once the marker
has arrived, anything sent before it on that link would have too.
"""

from __future__ import annotations

import json
import shutil
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from common.errors import BusError, ConfigError
from common.messages import ArmCollision, CollisionInfo, MasterCommand, SlaveState, peek_seq
from common.netconfig import NetConfig
from common.security import ROLES, access_control, certificate_cn, make_certs, owners, secure_settings, tls_endpoint
from common.waiting import free_port, stop_process, wait_until
from common.zenoh_bus import open_bus

PY = sys.executable
FORGED_SEQ = 10**6


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certs(d)
    return d


def secure(role: str, certs, listen=(), connect=()) -> NetConfig:
    return NetConfig(
        mode="peer", listen=tuple(listen) or ("tcp/127.0.0.1:0",), connect=tuple(connect), secure=str(certs), role=role
    )


# -- certificates -------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["cryptography", "openssl"])
def test_certs_roles_modes_and_chain(tmp_path, backend):
    if backend == "openssl" and shutil.which("openssl") is None:
        pytest.skip("openssl command line tool not installed")
    if backend == "cryptography":
        pytest.importorskip("cryptography", reason="the cryptography package is not installed")
    d = tmp_path / "c"
    made = make_certs(d, backend=backend, sans=["10.77.0.1"])
    assert set(made) == set(ROLES)
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for role in ROLES:
        assert stat.S_IMODE((d / f"{role}.key").stat().st_mode) == 0o600
        assert certificate_cn(d / f"{role}.pem") == f"telerobot-{role}"
    assert stat.S_IMODE((d / "ca.key").stat().st_mode) == 0o600
    if shutil.which("openssl"):
        res = subprocess.run(
            ["openssl", "verify", "-CAfile", str(d / "ca.pem"), *[str(d / f"{r}.pem") for r in ROLES]],
            capture_output=True,
            text=True,
        )
        assert res.returncode == 0, res.stdout + res.stderr
    # reusing the CA: a re-made role is still signed by the same CA
    ca = (d / "ca.pem").read_bytes()
    make_certs(d, ["slave"], backend=backend)
    assert (d / "ca.pem").read_bytes() == ca


def test_config_pieces_and_errors(certs, tmp_path):
    assert tls_endpoint("tcp/10.0.0.1:7447") == "tls/10.0.0.1:7447"
    with pytest.raises(ConfigError):
        tls_endpoint("udp/10.0.0.1:7447")
    acl = access_control()
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["master puts"]["key_exprs"] == ["telerobot/*/master/**"]
    assert all(r["flows"] == ["ingress"] for k, r in rules.items() if k.endswith(" puts"))
    assert "router forwards" not in rules and "router forwards" in {
        r["id"] for r in access_control(mode="client")["rules"]
    }
    assert owners("master/command") == ("master",) and owners("perception/collision") == ("perception", "slave")
    assert owners("world/state") == ("slave",) and owners("view/event") == () and owners("new/topic") == ()
    s = secure_settings(certs, "slave", ["tcp/127.0.0.1:1"], {"peer": ["tcp/127.0.0.1:2"]})
    assert s["listen/endpoints"] == ["tls/127.0.0.1:1"] and s["connect/endpoints"] == {"peer": ["tls/127.0.0.1:2"]}
    assert s["transport/link/tls/enable_mtls"] is True
    with pytest.raises(Exception, match="telerobot certs"):
        secure("slave", tmp_path).to_zenoh_config()  # empty dir: says how to make them
    with pytest.raises(ConfigError):
        secure("intruder", certs).to_zenoh_config()


# -- sessions -------------------------------------------------------------------------
def command(x: float) -> MasterCommand:
    return MasterCommand(x_d=np.array([x, -0.4, 0.2]))


def test_mtls_and_access_control_between_sessions(certs, tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    slave = open_bus(secure("slave", certs, listen=[ep]))
    master = open_bus(secure("master", certs, connect=[ep]))
    forger = open_bus(secure("perception", certs, connect=[ep]))
    got: dict[str, list[bytes]] = {"master/command": [], "slave/state": [], "perception/collision": []}
    for t in got:
        slave.tap(lambda topic, data, _t, t=t: got[t].append(data) if topic == t else None, t)
    try:
        wait_until(
            lambda: master.has_subscribers("master/command") and forger.has_subscribers("perception/collision"),
            20,
            "secure links up",
        )
        # legit: the master's commands arrive
        pm = master.publisher("master/command")
        for i in range(20):
            pm.publish(command(0.5))
        wait_until(lambda: len(got["master/command"]) == 20, 20, "legit commands")
        # forged: a valid perception certificate publishes master/command and slave/state
        forged_cmd = command(0.9).stamped(FORGED_SEQ, time.time_ns()).to_bytes()
        for _ in range(20):
            forger.send_raw("master/command", forged_cmd)
        for _ in range(5):
            forger.send_raw("slave/state", SlaveState().stamped(FORGED_SEQ, time.time_ns()).to_bytes())
        forger.publisher("perception/collision").publish(CollisionInfo(arms={"right": ArmCollision()}))
        wait_until(lambda: len(got["perception/collision"]) == 1, 20, "the forger's marker (legit topic)")
        assert len(got["master/command"]) == 20
        assert all(peek_seq(b)[0] < FORGED_SEQ for b in got["master/command"])
        assert got["slave/state"] == []
        # and the master may not publish slave/state either
        master.send_raw("slave/state", SlaveState().stamped(FORGED_SEQ, time.time_ns()).to_bytes())
        pm.publish(command(0.5))  # marker: same link, same priority (both express, interactive-high)
        wait_until(lambda: len(got["master/command"]) == 21, 20, "master marker")
        assert got["slave/state"] == []

        # intruders: no certificate, plain TCP, a certificate from another CA
        other = tmp_path / "other-ca"
        make_certs(other, ["master"])
        for name, conf in [
            (
                "no client certificate",
                {
                    "transport/link/tls/root_ca_certificate": str(certs / "ca.pem"),
                    "connect/endpoints": [f"tls/127.0.0.1:{port}"],
                },
            ),
            ("plain tcp", {"connect/endpoints": [f"tcp/127.0.0.1:{port}"]}),
            (
                "certificate from another CA",
                {
                    "transport/link/tls/root_ca_certificate": str(certs / "ca.pem"),
                    "transport/link/tls/connect_certificate": str(other / "master.pem"),
                    "transport/link/tls/connect_private_key": str(other / "master.key"),
                    "transport/link/tls/verify_name_on_connect": False,
                    "connect/endpoints": [f"tls/127.0.0.1:{port}"],
                },
            ),
        ]:
            net = NetConfig(mode="client", connect=(), listen=(), extra=conf)
            with pytest.raises(BusError, match="could not open"):
                open_bus(net).close()
            assert len(got["master/command"]) == 21, name
    finally:
        forger.close()
        master.close()
        slave.close()


@pytest.mark.slow
def test_secure_processes_forged_commands_never_reach_the_slave(certs, tmp_path):
    port = free_port()
    logs = []
    procs = []

    def start(name, args):
        f = open(tmp_path / f"{name}.log", "wb")
        logs.append(f.name)
        p = subprocess.Popen([PY, *args], stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(p)
        return p

    sec = ["--secure", str(certs)]
    slave = start(
        "slave",
        [
            "-m",
            "telerobot",
            "slave",
            "--scenario",
            "idle",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--metrics",
            str(tmp_path / "slave.json"),
            *sec,
        ],
    )
    rec = open_bus(secure("recorder", certs, connect=[f"tcp/127.0.0.1:{port}"]))
    forger = None
    try:
        state = rec.subscribe("slave/state")
        commands = rec.subscribe("master/command", mode="fifo")

        def last_state():
            state.take()
            return state.last

        wait_until(lambda: last_state() is not None, 60, "slave/state over mTLS", [slave])
        master = start(
            "master",
            [
                "-m",
                "telerobot",
                "master",
                "--input",
                "hold",
                "--keep-running",
                "--listen",
                "tcp/127.0.0.1:0",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                *sec,
            ],
        )
        wait_until(lambda: last_state().cmd_seq > 20, 60, "legit commands acted on", [slave, master])
        forger = open_bus(secure("perception", certs, connect=[f"tcp/127.0.0.1:{port}"]))
        wait_until(lambda: forger.has_subscribers("master/command"), 20, "forger linked")
        forged = command(0.9).stamped(FORGED_SEQ, time.time_ns()).to_bytes()
        for _ in range(50):
            forger.send_raw("master/command", forged)
        forger.publisher("perception/collision").publish(CollisionInfo(arms={"right": ArmCollision()}))
        seen = last_state().cmd_seq
        wait_until(lambda: last_state().cmd_seq > seen + 20, 30, "more legit commands", [slave, master])
        assert stop_process(master, log_path=logs[1]) == 0, open(logs[1]).read()[-2000:]
        assert stop_process(slave, log_path=logs[0]) == 0, open(logs[0]).read()[-2000:]
        assert all(m.seq < FORGED_SEQ for m in commands.take())
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
        if forger is not None:
            forger.close()
        rec.close()
    m = json.loads((tmp_path / "slave.json").read_text())
    sub = m["subscriptions"]["master/command"]
    assert sub["received"] > 20 and sub["stale"] == 0  # a forged seq 10**6 would have made later ones stale


# -- the put matrix: every role's certificate putting every topic -----------------------------
MATRIX_TOPICS = (
    "master/command",
    "master/event",
    "perception/collision",
    "perception/superpixels",
    "slave/state",
    "slave/event",
    "slave/learning",
    "world/state",
    "recorder/event",
    "replay/clock",
    "view/event",
    "router/event",
    "brand/new",  # nobody's: deny by default
)


def put_matrix(receiver, senders: dict, robot: str) -> dict[tuple[str, str], bool]:
    """Each sender puts every topic (payload "<role>|<topic>"), then asks the receiver's
    queryable on the same link at the same priority: once it answers, every put before it
    has arrived or was dropped by access control."""
    import zenoh

    got: set[tuple[str, str]] = set()
    prefix = f"telerobot/{robot}/"

    def on_put(sample) -> None:
        role, _, topic = sample.payload.to_bytes().decode().partition("|")
        got.add((role, topic))

    markers: list[str] = []

    def on_query(query) -> None:
        markers.append(str(query.key_expr))
        query.reply(query.key_expr, b"ok")

    sub = receiver.session.declare_subscriber(prefix + "**", zenoh.handlers.Callback(on_put))
    qbl = receiver.session.declare_queryable(prefix + "marker/*", zenoh.handlers.Callback(on_query))
    try:
        for role, bus in senders.items():
            wait_until(lambda b=bus: b.has_subscribers("master/event"), 20, f"{role} linked")
        for role, bus in senders.items():
            for topic in MATRIX_TOPICS:
                bus.session.put(
                    prefix + topic,
                    f"{role}|{topic}".encode(),
                    priority=zenoh.Priority.DATA,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )

            def answered(b=bus, role=role) -> bool:  # the queryable may not be known to b yet: ask again
                replies = b.session.get(
                    prefix + f"marker/{role}",
                    priority=zenoh.Priority.DATA,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    timeout=2,
                )
                return any(getattr(r, "ok", None) is not None for r in replies)

            wait_until(answered, 30, f"the marker reply for {role}")
        assert set(markers) == {prefix + f"marker/{r}" for r in senders}
    finally:
        qbl.undeclare()
        sub.undeclare()
    return {(role, topic): (role, topic) in got for role in senders for topic in MATRIX_TOPICS}


def show(matrix: dict, roles, title: str) -> str:
    w = max(len(t) for t in MATRIX_TOPICS)
    lines = [title, " " * (w + 2) + " ".join(f"{r:>10}" for r in roles)]
    for t in MATRIX_TOPICS:
        lines.append(f"{t:<{w}}  " + " ".join(f"{'PASS' if matrix[(r, t)] else '-':>10}" for r in roles))
    text = "\n".join(lines)
    print(text)
    return text


def test_put_matrix_peers_only_the_owner_gets_through(certs):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    robot = "baxter"
    receiver = open_bus(secure("view", certs, listen=[ep]))
    senders = {r: open_bus(secure(r, certs, connect=[ep])) for r in ROLES}
    try:
        m = put_matrix(receiver, senders, robot)
    finally:
        for b in senders.values():
            b.close()
        receiver.close()
    show(m, ROLES, "puts accepted by a peer (PASS), per sender certificate:")
    expected = {(r, t): r in owners(t) for r in ROLES for t in MATRIX_TOPICS}
    assert m == expected
    assert not any(m[("router", t)] or m[("view", t)] for t in MATRIX_TOPICS)  # they put nothing


def test_put_matrix_through_a_router_only_the_owner_gets_through(certs):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = open_bus(NetConfig(mode="router", listen=(ep,), connect=(), secure=str(certs), role="router"))

    def client(role):
        return open_bus(NetConfig(mode="client", connect=(ep,), listen=(), secure=str(certs), role=role))

    receiver = client("view")
    senders = {r: client(r) for r in ROLES}  # "router": a session holding the router's certificate
    try:
        m = put_matrix(receiver, senders, "baxter")
    finally:
        for b in senders.values():
            b.close()
        receiver.close()
        router.close()
    show(m, ROLES, "puts forwarded by the router to a client (PASS), per sender certificate:")
    assert m == {(r, t): r in owners(t) for r in ROLES for t in MATRIX_TOPICS}


@pytest.mark.slow
def test_presence_tokens_only_from_their_role(certs):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    receiver = open_bus(secure("view", certs, listen=[ep]))
    seen: set[str] = set()
    receiver.watch_tokens(lambda k, alive: seen.add(k) if alive else None)
    senders = {r: open_bus(secure(r, certs, connect=[ep])) for r in ("master", "slave", "perception")}
    try:
        for role, bus in senders.items():
            bus.declare_token(f"@node/{role}/1/0/start/1")
            for other in ("master", "slave", "perception"):
                if other != role:
                    bus.declare_token(f"@node/{other}/{hash(role) % 1000 + 2}/0/start/1")
        wait_until(lambda: {f"@node/{r}/1/0/start/1" for r in senders} <= seen, 20, "each role's own token")
        time.sleep(0.5)  # declarations are not ordered against data; the own tokens came long after these
    finally:
        for b in senders.values():
            b.close()
        receiver.close()
    assert seen == {f"@node/{r}/1/0/start/1" for r in senders}, seen
