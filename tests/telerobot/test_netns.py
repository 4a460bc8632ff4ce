"""Several machines: three network namespaces on a private bridge (10.77.0.0/24), one
process per "machine" over Zenoh (peers, explicit --listen/--connect on the namespace
addresses, multicast off), then the recording is read back.

Layout: slave namespace (bridge + slave, listens on tcp/10.77.0.1:7447), master namespace
(`telerobot master`, scripted), perception namespace (`telerobot perception` when
perception/node.py exists, else the slave publishes truth collision info, and
`telerobot record`). Skips with the reason when not root or namespaces cannot be made;
the namespaces are deleted and the processes killed in every case.
"""

from __future__ import annotations

import importlib.util
import signal
import subprocess
import sys

import numpy as np
import pytest

from common import scenario as scenarios
from common.recording import read_recording
from telerobot.analysis.latency import latency_stats
from telerobot.runtime.netns import Testbed, leftover_namespaces, netem_unavailable_reason, unavailable_reason

PY = sys.executable
PORT = 7447
RUN_S = 6.0  # [s] slave run time


@pytest.fixture
def testbed():
    why = unavailable_reason()
    if why:
        pytest.skip(why)
    tb = Testbed(("slave", "master", "perception"))
    procs: list[subprocess.Popen] = []
    try:
        tb.up()
    except Exception as exc:
        tb.close()
        pytest.skip(f"could not build the namespaces: {exc}")
    tb.procs = procs  # type: ignore[attr-defined]
    try:
        yield tb
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
        prefix = tb.prefix
        tb.close()
        assert leftover_namespaces(prefix) == []


def start(tb, host: str, name: str, args: list[str], tmp_path) -> subprocess.Popen:
    log = open(tmp_path / f"{name}.log", "wb")
    p = subprocess.Popen(tb[host].cmd(PY, *args), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    p.logname = log.name  # type: ignore[attr-defined]
    tb.procs.append(p)
    return p


def finish(p: subprocess.Popen, timeout_s: float = 60.0) -> None:
    try:
        rc = p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError(f"{p.args} did not finish: {open(p.logname).read()[-2000:]}")  # type: ignore[attr-defined]
    assert rc == 0, f"{p.args} -> {rc}: {open(p.logname).read()[-2000:]}"  # type: ignore[attr-defined]


def scenario_name() -> str:
    return "collision_avoidance" if "collision_avoidance" in scenarios.builtin_names() else "idle"


def run_three_machines(tb, tmp_path, slave_extra: list[str] = ()) -> tuple:
    sc_name = scenario_name()
    sc = scenarios.load(sc_name)
    have_perception = importlib.util.find_spec("perception.node") is not None
    overrides: list[str] = []
    if sc.section("perception").get("source") == "kinect" and not have_perception:
        overrides = ["--set", "perception.source=truth"]  # perception/node.py not there yet
    slave_ep = tb["slave"].endpoint(PORT)

    def peer(host: str) -> list[str]:
        return ["--listen", tb[host].endpoint(0), "--connect", slave_ep]

    rec_path = tmp_path / "netns.mcap"
    rec = start(
        tb,
        "perception",
        "record",
        ["-m", "telerobot", "record", "--out", str(rec_path), "--scenario", sc_name, *peer("perception")],
        tmp_path,
    )
    slave = start(
        tb,
        "slave",
        "slave",
        [
            "-m",
            "telerobot",
            "slave",
            "--scenario",
            sc_name,
            *overrides,
            "--duration",
            str(RUN_S),
            "--listen",
            slave_ep,
            *slave_extra,
        ],
        tmp_path,
    )
    master = start(
        tb,
        "master",
        "master",
        ["-m", "telerobot", "master", "--input", "hold", "--keep-running", "--run-for", str(RUN_S), *peer("master")],
        tmp_path,
    )
    perception = None
    if have_perception and sc.section("perception").get("source") == "kinect":
        perception = start(
            tb,
            "perception",
            "perception",
            ["-m", "telerobot", "perception", "--scenario", sc_name, "--duration", str(RUN_S), *peer("perception")],
            tmp_path,
        )
    finish(slave)
    finish(master)
    if perception is not None:
        finish(perception)
    rec.send_signal(signal.SIGINT)
    finish(rec)
    return read_recording(rec_path), sc_name, perception is not None


@pytest.mark.slow
def test_three_namespaces_slave_master_recorder(testbed, tmp_path):
    rec, sc_name, ran_perception = run_three_machines(testbed, tmp_path)
    topics = rec.topics()
    print(f"scenario {sc_name}, perception process: {ran_perception}; topics {topics}")
    # every machine was heard by the recorder on the third one
    assert rec.counts["slave/state"] > 100 and rec.counts["world/state"] > 10
    assert rec.counts["master/command"] > 50 and "master/heartbeat" in topics
    assert "recorder/event" in topics or "perception/collision" in topics
    if ran_perception:
        assert rec.counts["perception/collision"] > 10
    # the commands crossed the bridge to the slave, which acted on them
    st = rec.series("slave/state")
    assert st["cmd_seq"].max() > 50
    ws = rec.series("world/state")
    assert int(ws["contacts_total"][-1]) == 0
    lat = latency_stats(rec)
    print({t: {k: round(v, 3) for k, v in s.items()} for t, s in lat.items() if t in ("master/command", "slave/state")})
    assert lat["master/command"]["n"] > 50


def test_netem_delay_on_the_master_link(testbed, tmp_path):
    why = netem_unavailable_reason(testbed["master"].ns, testbed["master"].dev)
    if why:
        pytest.skip(f"tc netem: {why}")
    testbed.netem("master", delay_ms=50)
    rec, _, _ = run_three_machines(testbed, tmp_path)
    lat = latency_stats(rec)
    assert lat["master/command"]["p50_ms"] >= 50.0
    assert lat["slave/state"]["p50_ms"] < 50.0
    st = rec.series("slave/state")
    assert np.count_nonzero(st["holding"]) == 0  # 50 ms is well inside the 0.15 s watchdog
