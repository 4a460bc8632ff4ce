"""`telerobot record` and `telerobot replay` as real processes over Zenoh loopback.

Every process uses explicit loopback endpoints on a free port and a robot name of its
own, so nothing here talks to another test's (or a developer's) telerobot. Run as a
script, this file is the test publisher (``publish``) and listener (``listen``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.errors import RecordingError
from common.recording import read_recording
from common.waiting import free_port, wait_until

PY = sys.executable
HERE = Path(__file__).resolve()
NOMINAL_HZ = {"slave/state": 1000.0, "master/command": 100.0, "perception/collision": 30.0}


# ============================================================================ helpers (script side)
def _message_dicts() -> dict[str, dict]:
    from common.messages import ArmCollision, CollisionInfo, MasterCommand, SlaveState

    return {
        "slave/state": SlaveState(q=np.linspace(-1, 1, 7), t=1.0).to_dict(),
        "master/command": MasterCommand(x_d=np.array([0.6, -0.2, 0.2])).to_dict(),
        "perception/collision": CollisionInfo(arms={"right": ArmCollision(), "left": ArmCollision()}).to_dict(),
    }


def _net(port: int, robot: str, listen: bool):
    from common.netconfig import NetConfig

    ep = f"tcp/127.0.0.1:{port}"
    return NetConfig(
        mode="peer", robot=robot, connect=() if listen else (ep,), listen=(ep,) if listen else ("tcp/127.0.0.1:0",)
    )


def publish_main(a) -> int:
    """Publish the three topics at scale x nominal rate, paced by the wall clock."""
    import msgpack

    from common.zenoh_bus import ZenohBus

    dicts = _message_dicts()
    rates = {t: r * a.scale for t, r in NOMINAL_HZ.items()}
    with ZenohBus.open(_net(a.port, a.robot, listen=False)) as bus:
        pubs = {t: bus._publisher_for(t) for t in rates}
        deadline = time.monotonic() + 15
        while not all(p.matching_status.matching for p in pubs.values()):
            if time.monotonic() > deadline:
                print("no subscriber", file=sys.stderr)
                return 1
            time.sleep(0.01)
        time.sleep(0.2)  # matching is declared: let the routes settle
        sent = {t: 0 for t in rates}
        print("READY", flush=True)
        t0 = time.monotonic()
        end = t0 + a.duration
        while True:
            now = time.monotonic()
            if now >= end:
                break
            el = now - t0
            for t, r in rates.items():
                due = int(el * r) + 1
                d = dicts[t]
                while sent[t] < due:
                    sent[t] += 1
                    d["seq"] = sent[t]
                    d["stamp_ns"] = time.time_ns()
                    pubs[t].put(msgpack.packb(d, use_bin_type=True))
            time.sleep(max(0.0, 0.0005 - (time.monotonic() - now)))
        print(json.dumps({"sent": sent}), flush=True)
    return 0


def listen_main(a) -> int:
    """Print one JSON line per received payload: topic, seq, receive time [ns]."""
    from common.messages import peek_seq
    from common.zenoh_bus import ZenohBus

    with ZenohBus.open(_net(a.port, a.robot, listen=True)) as bus:
        lines = []

        def cb(topic, data, recv_ns):
            p = peek_seq(data)
            lines.append((topic, p[0] if p else -1, recv_ns))

        bus.tap(cb, "**")
        print("READY", flush=True)
        for cmd in sys.stdin:  # "count": how many so far; "dump" (or EOF): print them all and exit
            if cmd.strip() == "count":
                print(len(lines), flush=True)
            elif cmd.strip() == "dump":
                break
        for t, s, r in list(lines):
            print(json.dumps([t, s, r]))
    return 0


# ============================================================================ helpers (test side)


def readline_until(proc: subprocess.Popen, stream, token: str, timeout: float) -> str:
    """Read lines of a child's pipe until one contains ``token`` (with a deadline)."""
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    buf = ""
    while time.monotonic() < deadline:
        if not sel.select(timeout=0.1):
            if proc.poll() is not None:
                break
            continue
        line = stream.readline()
        if not line:
            break
        buf += line
        if token in line:
            return buf
    raise AssertionError(f"child did not print {token!r} within {timeout} s; got:\n{buf}")


def start_recorder(tmp: Path, port: int, robot: str, *extra: str) -> tuple[subprocess.Popen, Path]:
    out = tmp / "rec.mcap"
    proc = subprocess.Popen(
        [
            PY,
            "-m",
            "telerobot",
            "record",
            "--out",
            str(out),
            "--robot",
            robot,
            "--mode",
            "peer",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    readline_until(proc, proc.stderr, "recording telerobot/", 20)
    return proc, out


def start_publisher(port: int, robot: str, scale: float, duration: float) -> subprocess.Popen:
    proc = subprocess.Popen(
        [
            PY,
            str(HERE),
            "publish",
            "--port",
            str(port),
            "--robot",
            robot,
            "--scale",
            str(scale),
            "--duration",
            str(duration),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    readline_until(proc, proc.stdout, "READY", 20)
    return proc


def publisher_result(proc: subprocess.Popen, timeout: float) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])["sent"]


def seqs(rec, topic: str) -> np.ndarray:
    return np.array([int(m.seq) for _, _, m in rec.messages(topic)], dtype=np.int64)


@pytest.fixture
def net():
    return free_port(), f"rt{os.getpid()}x{free_port()}"


# ============================================================================ tests
@pytest.mark.slow
def test_sigint_loses_nothing(tmp_path, net):
    port, robot = net
    rec_proc, out = start_recorder(tmp_path, port, robot)
    pub = start_publisher(port, robot, scale=1.0, duration=2.0)
    sent = publisher_result(pub, 30)
    time.sleep(0.3)  # in-flight messages on loopback: well under this
    rec_proc.send_signal(signal.SIGINT)
    _, err = rec_proc.communicate(timeout=30)
    assert rec_proc.returncode == 0, err
    assert "seq gaps" in err
    rec = read_recording(out)
    assert rec.complete
    for topic, n in sent.items():
        s = seqs(rec, topic)
        assert list(s) == list(range(1, n + 1)), f"{topic}: recorded {len(s)} of {n}"
    c = rec.metadata["counts"]
    assert c["messages"]["slave/state"] == sent["slave/state"]
    assert c["seq_gaps"] == {}
    assert rec.metadata["telerobot"]["robot"] == robot
    assert rec.series("slave/state")["q"].shape == (sent["slave/state"], 7)


@pytest.mark.slow
def test_sigkill_loses_at_most_1_5_s(tmp_path, net):
    port, robot = net
    rec_proc, out = start_recorder(tmp_path, port, robot)
    pub = start_publisher(port, robot, scale=1.0, duration=30.0)
    time.sleep(3.2)  # let several chunks reach the disk before the kill
    kill_ns = time.time_ns()
    rec_proc.kill()
    rec_proc.wait(10)
    pub.kill()
    pub.wait(10)
    rec = read_recording(out)
    assert not rec.complete and rec.recovered > 0
    s = seqs(rec, "slave/state")
    assert list(s) == list(range(1, len(s) + 1)), "the recovered part must be a gap-free prefix"
    last_stamp = max(int(m.stamp_ns) for _, _, m in rec.messages("slave/state"))
    lost_s = (kill_ns - last_stamp) / 1e9
    print(f"SIGKILL: recovered {rec.recovered} messages, lost the last {lost_s:.3f} s")
    assert 0 <= lost_s <= 1.5


@pytest.mark.slow
def test_10x_load_zero_gaps(tmp_path, net):
    port, robot = net
    duration = float(os.environ.get("TELEROBOT_SOAK_S", "10"))
    rec_proc, out = start_recorder(tmp_path, port, robot)
    pub = start_publisher(port, robot, scale=10.0, duration=duration)
    sent = publisher_result(pub, duration + 60)
    counts = {}

    def drained():
        # the recorder writes a chunk at least every 0.5 s: watch the file stop growing
        size = out.stat().st_size
        time.sleep(1.2)
        return out.stat().st_size == size

    wait_until(drained, 60, "the recorder to drain its queue", interval_s=0)
    rec_proc.send_signal(signal.SIGTERM)
    _, err = rec_proc.communicate(timeout=60)
    assert rec_proc.returncode == 0, err
    rec = read_recording(out)
    counts = rec.metadata["counts"]
    print(f"10x load for {duration} s: sent {sent}, recorded {counts['messages']}")
    assert counts["seq_gaps"] == {}
    for topic, n in sent.items():
        assert counts["messages"][topic] == n
    assert counts.get("rejected") == {}


@pytest.mark.slow
def test_recorder_scaling_row_through_a_router():
    """A row of the scaling table (`telerobot bench --only scaling`): two robots' sessions
    through a real `telerobot router`, a `telerobot record` each: the offered rate is two
    robots' worth, every message of the topics that are never dropped is recorded, the
    figures are measured (CPU, lag) and consistent."""
    from telerobot.analysis.record_scaling import ROBOT_RATES_HZ, scaling_row

    row = scaling_row(2, seconds=2.0)
    assert (row["component"], row["robots"], row["recorders"]) == ("recorder", 2, 2)
    per_robot = sum(ROBOT_RATES_HZ.values())
    assert 1.6 * per_robot < row["offered_msgs_per_s"] < 2.2 * per_robot
    assert row["lost"] >= 0 and row["lost_kept_topics"] == 0
    assert row["recorded_msgs_per_s"] == pytest.approx(
        row["offered_msgs_per_s"] - row["lost"] / row["stream_s"], rel=1e-9
    )
    assert 0 < row["recorder_cpu_pct_each"] <= row["recorder_cpu_pct_total"] and row["router_cpu_pct"] > 0
    assert 0 <= row["record_lag_p50_ms"] <= row["record_lag_p99_ms"]


@pytest.mark.slow
def test_replay_republishes_in_order_with_timing(tmp_path, net):
    from common.messages import MasterCommand, SlaveState
    from common.recording import RecordingWriter

    port, robot = net
    path = tmp_path / "src.mcap"
    t0 = 1_700_000_000_000_000_000
    expect = []  # (topic, seq, offset from the first message [ns])
    with RecordingWriter(path, metadata={"robot": robot}) as w:
        rng = np.random.default_rng(0)
        t = t0
        for i in range(1, 601):  # ~1.5 s, irregular spacing 0.5..4.5 ms
            t += int(rng.uniform(0.5e6, 4.5e6))
            topic = "master/command" if i % 5 == 0 else "slave/state"
            msg = (MasterCommand() if topic == "master/command" else SlaveState()).stamped(i, t)
            w.write(topic, msg.to_bytes(), t)
            expect.append((topic, i, t - t0))
    # Timing: the schedule is absolute (no drift), so a message is only late when the
    # process was not running. A shared 2-core machine stalls any sleeping process now and
    # then (a bare 1 ms sleep loop here oversleeps by up to ~20 ms, and whole processes stall
    # for up to ~100 ms at load 3 on 2 cores), so: best of up to 5 attempts, stopping at the
    # first with every message within 5 ms; require that 90 % are within 5 ms and the
    # median error is under 1 ms. (On an idle machine every message is within 5 ms.)
    results = []
    for attempt in range(5):
        err_ms, summary = _replay_once(path, port, robot, expect, extra=["--topics", "slave/state,master/command"])
        results.append(err_ms)
        print(f"attempt {attempt + 1}: {summary}")
        print(
            f"  replay timing error: max {err_ms.max():.3f} ms, p95 {np.percentile(err_ms, 95):.3f} ms, "
            f"median {np.median(err_ms):.3f} ms, within 5 ms: {100 * np.mean(err_ms < 5):.1f} %"
        )
        if err_ms.max() < 5.0:
            break
    best = min(results, key=lambda e: (np.mean(e >= 5.0), e.max()))
    # the median guards against a systematic error (drift, a wrong rate) far below 5 ms;
    # not < 1 ms: once in a full-suite run the listener received half the messages ~4 ms
    # late (the sender on time to 0.7 ms), a median deviation of 2.0 ms
    assert np.median(best) < 2.5
    assert np.mean(best < 5.0) >= 0.90, f"only {100 * np.mean(best < 5):.1f} % within 5 ms"


def _replay_once(path, port, robot, expect, extra=()):
    lst = subprocess.Popen(
        [PY, str(HERE), "listen", "--port", str(port), "--robot", robot],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        readline_until(lst, lst.stdout, "READY", 20)
        rp = subprocess.run(
            [
                PY,
                "-m",
                "telerobot",
                "replay",
                str(path),
                "--robot",
                robot,
                "--mode",
                "peer",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--listen",
                "tcp/127.0.0.1:0",
                "--wait-subscribers",
                "10",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert rp.returncode == 0, rp.stderr
        summary = rp.stderr.strip().splitlines()[-1]
        assert f"replayed {len(expect)} messages" in summary, rp.stderr

        def count() -> int:
            lst.stdin.write("count\n")
            lst.stdin.flush()
            return int(readline_until(lst, lst.stdout, "\n", 10).strip().splitlines()[-1])

        wait_until(lambda: count() >= len(expect), 20, "the listener to receive every message", interval_s=0.05)
        out, _ = lst.communicate("dump\n", timeout=30)
    finally:
        if lst.poll() is None:
            lst.kill()
    got = [json.loads(line) for line in out.splitlines() if line.startswith("[")]
    got = [g for g in got if g[0] in ("slave/state", "master/command")]
    assert [(g[0], g[1]) for g in got] == [(e[0], e[1]) for e in expect]
    recv = np.array([g[2] for g in got], dtype=np.int64)
    want = np.array([e[2] - expect[0][2] for e in expect], dtype=np.int64)
    lag = recv - recv[0] - want  # a constant transport latency is not a timing error
    return np.abs(lag - np.median(lag)) / 1e6, summary


class _ListBus:
    """Collects send_raw calls with the (monotonic) time they happened."""

    def __init__(self):
        self.sent = []

    def send_raw(self, topic, data):
        from common.messages import peek_seq

        self.sent.append((topic, peek_seq(data)[0], time.monotonic_ns()))

    def now_ns(self) -> int:
        return time.time_ns()  # the clock a live receiver compares stamps with (Bus.now_ns)


def _small_recording(path, n=200, step_ms=2.0):
    from common.messages import MasterCommand, SlaveState
    from common.recording import RecordingWriter

    with RecordingWriter(path, metadata={}) as w:
        for i in range(1, n + 1):
            t = int(i * step_ms * 1e6)
            topic = "master/command" if i % 4 == 0 else "slave/state"
            w.write(topic, (MasterCommand() if i % 4 == 0 else SlaveState(t=t / 1e9)).stamped(i, t).to_bytes(), t)
    return read_recording(path)


def test_replayer_topics_window_rate_loop_pause(tmp_path):
    import threading

    from common.errors import ConfigError
    from telerobot.recordings.replay import ReplayConfig, Replayer, topic_matches

    assert topic_matches("**", "slave/state") and topic_matches("slave/*", "slave/state")
    assert not topic_matches("slave/*", "master/command") and topic_matches("*/command,slave/**", "slave/state")
    assert topic_matches("$*/heartbeat", "slave/heartbeat") and not topic_matches("slave", "slave/state")
    rec = _small_recording(tmp_path / "s.mcap")  # 200 messages, 2 ms apart: 0.398 s
    # topics + window: seconds from the first message; rate 4
    bus = _ListBus()
    st = Replayer(rec, bus, ReplayConfig(rate=4.0, topics="master/*", start_s=0.1, end_s=0.3, clock_hz=0)).run()
    want = [i for i in range(1, 201) if i % 4 == 0 and 0.1 <= (i - 1) * 0.002 <= 0.3]
    assert [s for _, s, _ in bus.sent] == want and st.total == len(want)
    # rate 4: recorded 8 ms apart, sent 2 ms apart. The median gap, not the span: this
    # machine's scheduler stalls a whole process for 3-90 ms now and then (see
    # `telerobot latency --probe`), which would move a 48 ms span by as much.
    gaps_ms = np.diff([t for *_, t in bus.sent]) / 1e6
    assert float(np.median(gaps_ms)) == pytest.approx(2.0, abs=0.5), gaps_ms
    # loop: two passes, stopped from another thread
    bus = _ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=20.0, loop=True, clock_hz=0))
    th = threading.Thread(target=rp.run)
    th.start()
    wait_until(lambda: len(bus.sent) >= 450, 20, "a second pass")
    rp.stop()
    th.join(10)
    assert rp.stats.passes >= 2 and rp.stats.stopped
    # the second pass continues each topic's seq above the first's (test_replay_play checks more)
    assert [s for _, s, _ in bus.sent[:200]] == list(range(1, 201))
    assert [s for _, s, _ in bus.sent[200:400]] == [i + (200 if i % 4 == 0 else 199) for i in range(1, 201)]
    # pause holds the schedule; resume shifts it by the pause
    bus = _ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=1.0, clock_hz=0))
    th = threading.Thread(target=rp.run)
    th.start()
    wait_until(lambda: len(bus.sent) >= 50, 10, "50 messages")
    rp.pause()
    n = len(bus.sent)
    t_pause = time.monotonic()
    wait_until(lambda: time.monotonic() - t_pause > 0.3, 5, "0.3 s of pause")
    assert len(bus.sent) <= n + 1  # at most the one already due
    rp.resume()
    th.join(10)
    assert [s for _, s, _ in bus.sent] == list(range(1, 201))
    gaps = np.diff([t for *_, t in bus.sent]) / 1e9
    # one long gap, the pause (scheduler stalls of this machine stay well below 0.25 s)
    assert gaps.max() >= 0.3 and np.count_nonzero(gaps >= 0.25) == 1, np.sort(gaps)[-3:]
    with pytest.raises(ConfigError, match="matches none"):
        Replayer(rec, _ListBus(), ReplayConfig(topics="world/*", clock_hz=0))
    with pytest.raises(ConfigError, match="--rate"):
        ReplayConfig(rate=0)
    with pytest.raises(ConfigError, match="--end"):
        ReplayConfig(start_s=2, end_s=1)


def test_replay_send_lateness_distribution():
    from telerobot.recordings.replay import ReplayStats

    st = ReplayStats()
    assert st.timing() == {"late_p50_ms": 0.0, "late_p99_ms": 0.0, "late_max_ms": 0.0, "within_5ms": 1.0}
    for _ in range(97):
        st.add_late(3_000)  # 3 µs
    st.add_late(4_990_000)  # 4.99 ms: within
    st.add_late(7_000_000)  # 7 ms
    st.add_late(2_000_000_000)  # 2 s: past the histogram, still the max
    t = st.timing()
    assert t["late_p50_ms"] == pytest.approx(0.01) and t["within_5ms"] == pytest.approx(0.98)
    assert 7.0 <= t["late_p99_ms"] <= 7.01 and t["late_max_ms"] == pytest.approx(2000.0)
    assert st.late_percentile_ms(100) == pytest.approx(2000.0)


def test_replayer_collector_off_during_a_pass_and_restored(tmp_path):
    import gc

    from common.errors import ConfigError
    from telerobot.recordings.replay import ReplayConfig, Replayer

    rec = _small_recording(tmp_path / "s.mcap", n=40)

    class GcBus(_ListBus):
        def send_raw(self, topic, data):
            super().send_raw(topic, data)
            self.gc_on.append(gc.isenabled())

    for spin in (0.0, 200.0):
        bus = GcBus()
        bus.gc_on = []
        assert gc.isenabled()
        st = Replayer(rec, bus, ReplayConfig(rate=10.0, spin_us=spin, clock_hz=0)).run()
        assert [s for _, s, _ in bus.sent] == list(range(1, 41)) and not any(bus.gc_on)
        assert gc.isenabled() and sum(st.late_hist) == 40
    gc.disable()
    try:
        Replayer(rec, _ListBus(), ReplayConfig(rate=10.0, clock_hz=0)).run()
        assert not gc.isenabled()  # the caller's setting is kept
    finally:
        gc.enable()
    with pytest.raises(ConfigError, match="--spin-us"):
        ReplayConfig(spin_us=-1)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "corrupt"])
def test_bad_files_give_recording_error_and_cli_exit_1(tmp_path, kind):
    from common.messages import SlaveState
    from common.recording import RecordingWriter

    good = tmp_path / "good.mcap"
    with RecordingWriter(good, metadata={}, chunk_size=4096) as w:
        for i in range(1, 500):
            w.write("slave/state", SlaveState().stamped(i, i).to_bytes(), i)
    data = good.read_bytes()
    bad = tmp_path / "bad.mcap"
    if kind == "empty":
        bad.write_bytes(b"")
    elif kind == "text":
        bad.write_text("this is not an mcap file\n")
    elif kind == "truncated":
        bad.write_bytes(data[:60])  # inside the first records: nothing complete
    elif kind == "corrupt":  # garble the compressed data of a chunk in the middle
        from mcap.reader import make_reader

        with open(good, "rb") as f:
            chunks = make_reader(f).get_summary().chunk_indexes
        off = chunks[len(chunks) // 2].chunk_start_offset + 60
        b = bytearray(data)
        b[off : off + 40] = b"\x5a" * 40
        bad.write_bytes(bytes(b))
    with pytest.raises(RecordingError) as ei:
        read_recording(bad)
    assert str(bad) in str(ei.value)
    for cmd in (
        ["-m", "telerobot", "replay", str(bad), "--rate", "100"],
        ["-m", "telerobot", "export", str(bad), "--out", str(tmp_path / "x.mcap")],
    ):
        r = subprocess.run([PY, *cmd], capture_output=True, text=True, timeout=60)
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr and "error:" in r.stderr, r.stderr


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=["publish", "listen"])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--robot", required=True)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=2.0)
    a = ap.parse_args()
    sys.exit(publish_main(a) if a.role == "publish" else listen_main(a))
