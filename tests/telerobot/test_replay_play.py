"""Replay controls against the recording's content: loop identities, rate, keys, pause and
step, seek, delay, exclude, merged files, replay/clock, and the view following a loop.

Most tests replay onto a list bus (every send kept with the monotonic time it happened),
so what was sent is compared with what was recorded message by message; the view test
and the CLI test run real Zenoh sessions on loopback.

Rates are measured as the slope of send time over log time between messages half the
span apart (the median over pairs): a scheduler stall of this shared machine delays a
few sends but does not tilt that slope.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common.bus import Publisher
from common.errors import ConfigError
from common.inproc_bus import InProcessBus
from common.messages import MasterCommand, ReplayClock, SlaveState, peek_header
from common.recording import RecordingWriter, read_recording
from common.waiting import free_port, wait_until
from telerobot.cli.replay import KeyDecoder, apply_key, keyboard
from telerobot.recordings.replay import (
    CLOCK_TOPIC,
    RATE_STEP,
    PlayClock,
    ReplayConfig,
    Replayer,
    restamp,
)

PY = sys.executable
HERE = Path(__file__).resolve().parent


class ListBus:
    """Keeps every send: (topic, payload, monotonic ns); publishes replay/clock the same way."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes, int]] = []
        self._lock = threading.Lock()

    def send_raw(self, topic: str, data: bytes) -> None:
        with self._lock:
            self.sent.append((topic, bytes(data), time.monotonic_ns()))

    def publisher(self, topic: str) -> Publisher:
        return Publisher(topic, self.send_raw, time.time_ns)

    def now_ns(self) -> int:
        return time.time_ns()  # what a live receiver compares stamps with (Bus.now_ns)

    def data(self) -> list[tuple[str, bytes, int]]:
        with self._lock:
            return [s for s in self.sent if s[0] != CLOCK_TOPIC]

    def clocks(self) -> list[tuple[ReplayClock, int]]:
        with self._lock:
            return [(ReplayClock.from_bytes(d), t) for topic, d, t in self.sent if topic == CLOCK_TOPIC]


def head(data: bytes) -> tuple[int, int, int]:
    """(seq, stamp_ns, src) of a payload."""
    src, seq, stamp = peek_header(data)
    return seq, stamp, src


def make_recording(path, n=200, step_ms=2.0, t0_ns=1_000_000_000, every_cmd=4, src=0, seq0=0):
    """n messages step_ms apart: master/command every ``every_cmd``-th, slave/state (t = log time)
    else; seq ``seq0 + i``."""
    with RecordingWriter(path, metadata={}) as w:
        for i in range(1, n + 1):
            t = t0_ns + int((i - 1) * step_ms * 1e6)
            if every_cmd and i % every_cmd == 0:
                msg = MasterCommand(x_d=np.array([0.6, 0.0, i * 1e-3]))
                topic = "master/command"
            else:
                msg = SlaveState(t=(t - t0_ns) / 1e9, q=np.full(7, i * 1e-3))
                topic = "slave/state"
            d = msg.stamped(seq0 + i, t).to_dict()
            if src:
                d["src"] = src
            w.write(topic, msgpack.packb(d, use_bin_type=True), t)
    return read_recording(path)


def run_in_thread(rp: Replayer) -> threading.Thread:
    th = threading.Thread(target=rp.run, daemon=True)
    th.start()
    return th


def recorded_log(rec, sent):
    """Log time of each sent payload, by its recorded seq (the seq offset removed per pass)."""
    by_seq = {head(d)[0]: log for _t, log, _p, d in rec.raw()}
    return by_seq


def robust_slope(x_ns, y_ns) -> float:
    """Median of (y_j - y_i) / (x_j - x_i) over pairs half the span apart."""
    x, y = np.asarray(x_ns, float), np.asarray(y_ns, float)
    h = len(x) // 2
    return float(np.median((y[h:] - y[: len(y) - h]) / (x[h:] - x[: len(x) - h])))


def played_rate(rec, sent) -> float:
    """Recording time per wall time over ``sent`` (messages of one continuous stretch)."""
    by_seq = recorded_log(rec, sent)
    logs = [by_seq[head(d)[0]] for _t, d, _w in sent]
    walls = [w for *_, w in sent]
    return robust_slope(walls, logs)


# ============================================================================ units
def test_keep_stamps_sends_the_recorded_stamps(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=40, step_ms=1.0)
    bus = ListBus()
    Replayer(rec, bus, ReplayConfig(rate=50.0, clock_hz=0, keep_stamps=True)).run()
    assert [head(d)[1] for _t, d, _w in bus.data()] == [head(d)[1] for *_, d in rec.raw()]


def test_restamp_rewrites_only_seq_and_src():
    m = SlaveState(t=1.5, q=np.linspace(0, 1, 7)).stamped(41, 999)
    out, seq = restamp(m.to_bytes(), 1000, 12345)
    back = SlaveState.from_bytes(out)
    assert seq == 1041 and back.seq == 1041 and back.src == 12345 and back.stamp_ns == 999
    assert back.t == 1.5 and np.array_equal(back.q, m.q)
    # a payload without src (recorded before publisher ids) gains one; other layouts work too
    d = m.to_dict()
    del d["src"]
    out, _ = restamp(msgpack.packb(d, use_bin_type=True), 0, 7)
    assert SlaveState.from_bytes(out).src == 7 and SlaveState.from_bytes(out).seq == 41
    odd = {k: d[k] for k in reversed(list(d))}
    out, _ = restamp(msgpack.packb(odd, use_bin_type=True), 1, 8)
    assert (SlaveState.from_bytes(out).seq, SlaveState.from_bytes(out).src) == (42, 8)
    with pytest.raises((ValueError, msgpack.UnpackException)):
        restamp(b"\xc1", 0, 1)


def test_play_clock_pause_rate_jump():
    pc = PlayClock(1000, 0, 2.0)
    assert pc.position(50) == 1100 and pc.due(1100) == 50
    pc.pause(50)
    assert pc.position(10_000) == 1100 and pc.due(2000) is None
    pc.resume(10_000)
    assert pc.position(10_050) == 1200
    pc.set_rate(0.5, 10_050)
    assert pc.position(10_250) == 1300 and pc.due(1400) == 10_450
    pc.jump(5000, 20_000)
    assert pc.position(20_000) == 5000 and pc.position(20_010) == 5005


def test_key_decoder_arrows_split_across_reads():
    dec = KeyDecoder()
    assert dec.feed(b" \x1b[A") == ["space", "up"]
    assert dec.feed(b"\x1b") == [] and dec.feed(b"[") == [] and dec.feed(b"B") == ["down"]
    assert dec.feed(b"\x1b[C\x1b[Dq[]+-x") == ["right", "left", "q", "[", "]", "up", "down"]


# ============================================================================ loop
def test_loop_is_one_live_publisher_that_a_latest_wins_subscriber_follows(tmp_path):
    """Each pass continues the seq of one publisher id per recorded publisher, stamped as a
    live publisher would (send time less the recorded latency): a latest-wins subscriber
    with the receive path's clock checks takes the second pass at once."""
    rec = make_recording(tmp_path / "s.mcap", n=200, step_ms=2.0)
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=20.0, loop=True, clock_hz=0))
    wall0 = time.time_ns()
    th = run_in_thread(rp)
    wait_until(lambda: len(bus.data()) >= 450, what="three passes started")
    rp.stop()
    th.join(10)
    sent = bus.data()
    recorded = list(rec.raw())
    assert rp.stats.passes >= 3 and rp.stats.stopped
    top = {}
    for t in ("slave/state", "master/command"):
        top[t] = max(head(d)[0] for topic, _l, _p, d in recorded if topic == t)
    srcs = []
    for k in range(2):
        chunk = sent[k * 200 : (k + 1) * 200]
        # the same messages in the same order, the header re-stamped
        assert [t for t, *_ in chunk] == [t for t, *_ in recorded]
        heads = [head(d) for _t, d, _w in chunk]
        # stamps: the send time on the wall clock (make_recording's latency is 0)
        assert all(wall0 <= h[1] <= time.time_ns() for h in heads)
        assert np.all(np.diff([h[1] for h in heads]) >= 0)
        for (topic, data, _w), (_t, _l, _p, orig) in zip(chunk, recorded, strict=True):
            seq0 = head(orig)[0]
            # pass k continues above the highest seq pass k-1 sent on that topic
            assert head(data)[0] == seq0 + k * top[topic]
            a, b = msgpack.unpackb(data), msgpack.unpackb(orig)
            assert {x: v for x, v in a.items() if x not in ("seq", "src", "stamp_ns")} == {
                x: v for x, v in b.items() if x not in ("seq", "src", "stamp_ns")
            }
        pass_src = {h[2] for h in heads}
        assert len(pass_src) == 1 and 0 not in pass_src  # one recorded publisher -> one id
        srcs.append(pass_src.pop())
    assert srcs[0] == srcs[1]  # the same publisher going on, not a new one to be taken up
    # a latest-wins subscriber polled now and then (as the view polls) takes the second pass
    inproc = InProcessBus()
    inproc.advance(time.time_ns())  # its clock where the stamps are: the replay's
    sub = inproc.subscribe("slave/state", mode="latest")
    seen = []
    for i, (topic, data, _w) in enumerate(sent[:400]):
        inproc.send_raw(topic, data)
        if i % 17 == 0:
            seen += [m.t for m in sub.take()]
    drop = next(i for i in range(1, len(seen)) if seen[i] < seen[i - 1])  # the second pass begins
    assert seen[drop - 1] > 0.35  # the first pass was taken to near its end (0.398 s)
    second = seen[drop:]
    assert len(second) >= 10 and second == sorted(second) and second[-1] - second[0] > 0.2


# ============================================================================ rate
@pytest.mark.slow
@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_rate_actually_played_within_2_percent(tmp_path, rate):
    rec = make_recording(tmp_path / "s.mcap", n=400, step_ms=2.5, every_cmd=0)  # 1 s
    bus = ListBus()
    st = Replayer(rec, bus, ReplayConfig(rate=rate, clock_hz=0)).run()
    sent = bus.data()
    assert st.total == len(sent) == 400
    assert [head(d)[0] for _t, d, _w in sent] == list(range(1, 401))
    got = played_rate(rec, sent)
    print(f"rate {rate}: played {got:.4f}")
    assert got == pytest.approx(rate, rel=0.02)


@pytest.mark.slow
def test_rate_keys_up_and_down_change_the_played_rate(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=1000, step_ms=2.0, every_cmd=0)  # 2 s
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=1.0, clock_hz=0))
    th = run_in_thread(rp)
    wait_until(lambda: len(bus.data()) >= 150, what="0.3 s of play")
    i_up = len(bus.data())
    notes = [apply_key(rp, "up") for _ in range(7)]
    assert notes[-1] == f"rate {RATE_STEP**7:.3g}x" and rp.rate == pytest.approx(RATE_STEP**7)
    wait_until(lambda: len(bus.data()) >= i_up + 350, what="0.35 s of recording at the higher rate")
    i_down = len(bus.data())
    for _ in range(7):
        apply_key(rp, "down")
    assert rp.rate == pytest.approx(1.0, rel=1e-12)
    th.join(20)
    sent = bus.data()
    assert [head(d)[0] for _t, d, _w in sent] == list(range(1, 1001))  # nothing lost or repeated
    margin = 15  # messages around a key press: the rate changes between two of them
    r1 = played_rate(rec, sent[:i_up])
    r2 = played_rate(rec, sent[i_up + margin : i_down])
    r3 = played_rate(rec, sent[i_down + margin :])
    print(f"played rates: {r1:.4f}, {r2:.4f}, {r3:.4f}")
    assert r1 == pytest.approx(1.0, rel=0.02)
    assert r2 == pytest.approx(RATE_STEP**7, rel=0.02)
    assert r3 == pytest.approx(1.0, rel=0.02)


# ============================================================================ pause, step
def test_start_paused_then_step_then_resume(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=100, step_ms=5.0)  # 0.5 s
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(start_paused=True, clock_hz=50))
    assert rp.paused
    th = run_in_thread(rp)
    t_start = time.monotonic()
    wait_until(lambda: len(bus.clocks()) >= 1 and time.monotonic() - t_start > 0.3, what="0.3 s paused")
    assert bus.data() == []  # paused before the first message
    assert all(c.paused for c, _ in bus.clocks())
    assert apply_key(rp, "right") is None
    wait_until(lambda: len(bus.data()) == 1, what="one step")
    rp.step()
    rp.step()
    wait_until(lambda: len(bus.data()) == 3, what="two more steps")
    t_steps = time.monotonic()
    wait_until(lambda: time.monotonic() - t_steps > 0.2, what="0.2 s after the steps")
    assert len(bus.data()) == 3 and rp.stats.stepped == 3 and rp.paused  # still paused
    # the clock says where the steps went: at the third message's log time, paused
    third_log = list(rec.raw())[2][1]
    clock, _ = bus.clocks()[-1]
    assert clock.paused and clock.recording_ns == third_log
    assert apply_key(rp, "space") == "playing"
    t_resume = time.monotonic_ns()
    th.join(10)
    sent = bus.data()
    assert [head(d)[0] for _t, d, _w in sent] == list(range(1, 101))
    # after resume the schedule continues from the third message: the rest takes its recorded span
    span = (list(rec.raw())[-1][1] - third_log) / 1e9
    took = (sent[-1][2] - t_resume) / 1e9
    assert took == pytest.approx(span, rel=0.05, abs=0.01), (took, span)
    assert apply_key(rp, "right") == "step: pause first (space)"


def test_pause_holds_and_resume_keeps_the_remaining_wait(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=200, step_ms=2.0)
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=1.0, clock_hz=0))
    th = run_in_thread(rp)
    wait_until(lambda: len(bus.data()) >= 50, what="50 messages")
    rp.pause()
    n = len(bus.data())
    t_pause = time.monotonic()
    wait_until(lambda: time.monotonic() - t_pause > 0.3, what="0.3 s of pause")
    assert len(bus.data()) <= n + 1  # at most the one already due
    rp.resume()
    th.join(10)
    sent = bus.data()
    assert [head(d)[0] for _t, d, _w in sent] == list(range(1, 201))
    gaps = np.diff([w for *_, w in sent]) / 1e9
    assert gaps.max() >= 0.3 and np.count_nonzero(gaps >= 0.25) == 1, np.sort(gaps)[-3:]


# ============================================================================ seek, delay
def test_seek_keys_jump_5_s_and_seq_goes_on(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=600, step_ms=20.0, every_cmd=0)  # 12 s
    t0 = rec.start_ns
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=10.0, clock_hz=0))
    th = run_in_thread(rp)

    def last_pos():  # every message is a slave/state whose t is its log time
        d = bus.data()
        return SlaveState.from_bytes(d[-1][1]).t if d else 0.0

    wait_until(lambda: last_pos() >= 2.0, what="2 s of recording")
    assert apply_key(rp, "]") == "seek +5 s"
    wait_until(lambda: last_pos() >= 8.0, what="play after the forward seek")
    assert apply_key(rp, "[") == "seek -5 s"
    th.join(20)
    sent = bus.data()
    heads = [head(d) for _t, d, _w in sent]
    logs = np.array([t0 + round(SlaveState.from_bytes(d).t * 1e9) for _t, d, _w in sent])
    jumps = np.diff(logs) / 1e9
    fwd, back = np.flatnonzero(jumps > 1.0), np.flatnonzero(jumps < 0)
    assert len(fwd) == 1 and len(back) == 1 and fwd[0] < back[0]
    assert 4.9 <= jumps[fwd[0]] <= 5.2 and -5.2 <= jumps[back[0]] <= -4.8
    # one publisher identity through the seeks; seq and stamps only ever grow
    assert len({h[2] for h in heads}) == 1
    assert all(np.diff([h[0] for h in heads]) > 0) and all(np.diff([h[1] for h in heads]) >= 0)
    assert rp.stats.seeks == 2 and logs[-1] == rec.end_ns  # played to the end after the seeks


def test_delay_waits_before_each_pass(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=50, step_ms=2.0)  # 0.1 s
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=2.0, loop=True, delay_s=0.25, clock_hz=0))
    t_run = time.monotonic_ns()
    th = run_in_thread(rp)
    wait_until(lambda: len(bus.data()) >= 120, timeout_s=20, what="a third pass")
    rp.stop()
    th.join(10)
    sent = bus.data()
    walls = np.array([w for *_, w in sent])
    assert (walls[0] - t_run) / 1e9 >= 0.25
    gaps = np.diff(walls[:100]) / 1e9
    assert gaps[49] >= 0.25 and np.count_nonzero(gaps >= 0.2) == 1  # only between the passes


# ============================================================================ selection, merging
def test_exclude_leaves_topics_out(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=200, step_ms=1.0)
    bus = ListBus()
    st = Replayer(rec, bus, ReplayConfig(rate=10.0, exclude="master/*", clock_hz=0)).run()
    assert {t for t, *_ in bus.data()} == {"slave/state"} and st.total == 150
    assert [head(d)[0] for _t, d, _w in bus.data()] == [i for i in range(1, 201) if i % 4]
    with pytest.raises(ConfigError, match="--exclude"):
        Replayer(rec, ListBus(), ReplayConfig(exclude="**"))
    with pytest.raises(ConfigError, match="matches none"):
        Replayer(rec, ListBus(), ReplayConfig(topics="slave/*", exclude="slave/state,master/command"))


def test_several_files_merged_in_time_order(tmp_path):
    a = make_recording(tmp_path / "a.mcap", n=100, step_ms=2.0, t0_ns=1_000_000_000, every_cmd=0)
    with RecordingWriter(tmp_path / "b.mcap", metadata={}) as w:  # odd ms, starting 11 ms later
        for i in range(1, 101):
            t = 1_011_000_000 + (i - 1) * 2_000_000
            w.write("master/command", MasterCommand().stamped(i, t).to_bytes(), t)
    b = read_recording(tmp_path / "b.mcap")
    bus = ListBus()
    rp = Replayer([b, a], bus, ReplayConfig(rate=4.0, clock_hz=0, start_s=0.01))
    assert rp.first_ns == a.start_ns and rp.t0 == a.start_ns + 10_000_000
    st = rp.run()
    sent = bus.data()
    want = sorted(
        [(log, t, head(d)[0]) for r in (a, b) for t, log, _p, d in r.raw() if log >= rp.t0],
        key=lambda x: x[0],
    )
    assert [(t, head(d)[0]) for t, d, _w in sent] == [(t, s) for _l, t, s in want]
    assert st.total == len(want) == 95 + 100
    assert len({head(d)[2] for t, d, _w in sent if t == "slave/state"}) == 1
    assert {head(d)[2] for t, d, _w in sent if t == "master/command"}.isdisjoint(
        {head(d)[2] for t, d, _w in sent if t == "slave/state"}
    )  # two files of unknown publishers: two publishers


# ============================================================================ replay/clock
def test_replay_clock_follows_recording_time_passes_rate_and_pause(tmp_path):
    rec = make_recording(tmp_path / "s.mcap", n=200, step_ms=2.0)  # 0.4 s
    bus = ListBus()
    rp = Replayer(rec, bus, ReplayConfig(rate=1.0, loop=True, clock_hz=50))
    th = run_in_thread(rp)
    wait_until(lambda: rp.pass_index >= 1 and len(bus.data()) >= 260, what="the second pass")
    apply_key(rp, "up")
    wait_until(lambda: any(c.rate > 1.05 for c, _ in bus.clocks()), what="a clock at the new rate")
    rp.pause()
    wait_until(lambda: bus.clocks()[-1][0].paused, what="a paused clock")
    rp.stop()
    th.join(10)
    clocks = bus.clocks()
    first = [c for c, _ in clocks if c.pass_index == 0]
    assert len(first) >= 10 and {c.pass_index for c, _ in clocks} >= {0, 1}
    pos = [c.recording_ns for c in first]
    assert pos == sorted(pos) and rec.start_ns <= pos[0] and pos[-1] <= rec.end_ns
    # each clock tells the time of the messages being sent: the last one sent is at most
    # one clock period (x rate) behind it
    # each clock of the first pass lies between the log times of the messages sent around it
    by_seq = recorded_log(rec, None)
    checked = within = 0
    last = None
    first_pass = [
        (t, d)
        for t, d, _w in bus.sent[
            : next(
                i
                for i, (t, d, _w) in enumerate(bus.sent)
                if t == CLOCK_TOPIC and ReplayClock.from_bytes(d).pass_index == 1
            )
        ]
    ]
    for i, (topic, data) in enumerate(first_pass):
        if topic != CLOCK_TOPIC:
            last = by_seq[head(data)[0]]
            continue
        nxt = next((by_seq[head(d)[0]] for t, d in first_pass[i + 1 :] if t != CLOCK_TOPIC), None)
        if last is None or nxt is None:
            continue
        c = ReplayClock.from_bytes(data).recording_ns
        checked += 1
        within += last <= c <= nxt + 5_000_000  # [ns] 5 ms: a send delayed by this machine's scheduler
    assert checked >= 10 and within >= 0.95 * checked, (within, checked)
    assert clocks[-1][0].paused and clocks[-1][0].rate == pytest.approx(RATE_STEP)


# ============================================================================ keys on a terminal
def test_keyboard_on_a_pseudo_terminal(tmp_path):
    import pty

    rec = make_recording(tmp_path / "s.mcap", n=20)
    rp = Replayer(rec, ListBus(), ReplayConfig(clock_hz=0))
    master_fd, slave_fd = pty.openpty()
    done = threading.Event()
    notes: list[str] = []
    try:
        th = keyboard(rp, done, fd=slave_fd, say=notes.append)
        assert th is not None
        os.write(master_fd, b" ")
        wait_until(lambda: rp.paused, what="space pauses")
        os.write(master_fd, b"\x1b[A")
        wait_until(lambda: rp.rate == pytest.approx(RATE_STEP), what="up raises the rate")
        os.write(master_fd, b"\x1b")
        os.write(master_fd, b"[B")
        wait_until(lambda: rp.rate == pytest.approx(1.0), what="down lowers it")
        os.write(master_fd, b"\x1b[C")
        wait_until(lambda: rp._steps == 1, what="right steps while paused")
        os.write(master_fd, b"q")
        wait_until(lambda: rp._stopped, what="q stops")
        assert notes[:3] == ["paused (space resumes, right steps)", f"rate {RATE_STEP:.3g}x", "rate 1x"]
    finally:
        done.set()
        th.join(2)
        os.close(master_fd)
        os.close(slave_fd)
    assert keyboard(rp, threading.Event(), fd=os.open(os.devnull, os.O_RDONLY)) is None  # not a terminal


# ============================================================================ real Zenoh
def _zenoh_pair(robot: str):
    from common.netconfig import NetConfig
    from common.zenoh_bus import open_bus

    ep = f"tcp/127.0.0.1:{free_port()}"
    a = open_bus(NetConfig(mode="peer", robot=robot, listen=(ep,), connect=()))
    b = open_bus(NetConfig(mode="peer", robot=robot, listen=("tcp/127.0.0.1:0",), connect=(ep,)))
    return a, b


def test_the_view_follows_a_looping_replay(tmp_path):
    """LiveView (the view's own subscriptions, latest-wins) on one Zenoh session, polled at
    30 Hz as a frame loop does, the replayer on another: the shown time t climbs, drops at
    the end of the pass, and climbs again through the second pass. (Sent as recorded, the
    second pass is stale to the view: its seq start below the last one of the first pass;
    the recording starts at seq 1001, as one whose recorder joined a running session.)"""
    from telerobot.viz.view import LiveView

    rec = make_recording(tmp_path / "s.mcap", n=600, step_ms=1.0, every_cmd=0, seq0=1000)  # 1 kHz, 0.6 s
    view_bus, replay_bus = _zenoh_pair(f"vw{os.getpid()}x{free_port()}")
    try:
        view = LiveView(view_bus)
        clock_sub = view_bus.subscribe(CLOCK_TOPIC, mode="fifo")
        pub = replay_bus._publisher_for("slave/state")
        wait_until(lambda: pub.matching_status.matching, what="the view's subscription")
        rp = Replayer(rec, replay_bus, ReplayConfig(rate=1.0, loop=True, clock_hz=20))
        th = run_in_thread(rp)
        shown: list[tuple[int, float]] = []  # (pass of the newest replay/clock, shown t)
        passes = [0]

        def second_pass_advanced() -> bool:
            view.poll()
            for c in clock_sub.take():
                passes[0] = max(passes[0], c.pass_index)
            t = view.state.status()["t"]
            if t is not None:
                shown.append((passes[0], t))
            assert passes[0] <= 1, f"the second pass ended and the view did not follow it: {shown[-5:]}"
            second = [t for p, t in shown if p == 1]
            return len(second) > 5 and max(second) - min(second) > 0.3

        try:
            deadline = time.monotonic() + 30
            while not second_pass_advanced():  # the view's frame loop
                assert time.monotonic() < deadline, f"the view's time did not advance in the second pass: {shown[-5:]}"
                time.sleep(1 / 30)
        finally:
            rp.stop()
            th.join(10)
    finally:
        view_bus.close()
        replay_bus.close()
    first = [t for p, t in shown if p == 0]
    second = [t for p, t in shown if p == 1]
    assert max(first) > 0.4  # the first pass was shown to near its end
    drop = second.index(min(second))
    assert min(second) < 0.2 and second[drop:] == sorted(second[drop:])  # back to the start, then forward
    print(f"view: first pass up to t={max(first):.3f} s, second pass {min(second):.3f} -> {max(second):.3f} s")


@pytest.mark.slow
def test_replay_cli_two_files_exclude_delay_and_clock(tmp_path):
    """`telerobot replay A B --exclude ... --delay ... --clock-hz ...` as a process, heard
    by the listener of test_record_replay."""
    port, robot = free_port(), f"rc{os.getpid()}x{free_port()}"
    a = make_recording(tmp_path / "a.mcap", n=120, step_ms=3.0, t0_ns=2_000_000_000)
    make_recording(tmp_path / "b.mcap", n=80, step_ms=3.0, t0_ns=2_001_500_000, src=99)
    b = read_recording(tmp_path / "b.mcap")
    lst = subprocess.Popen(
        [PY, str(HERE / "test_record_replay.py"), "listen", "--port", str(port), "--robot", robot],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sys.path.insert(0, str(HERE))
    from test_record_replay import readline_until

    try:
        readline_until(lst, lst.stdout, "READY", 20)
        t_start = time.monotonic()
        r = subprocess.run(
            [PY, "-m", "telerobot", "replay", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]
            + ["--exclude", "master/*", "--delay", "0.5", "--rate", "2", "--clock-hz", "20"]
            + ["--robot", robot, "--mode", "peer", "--connect", f"tcp/127.0.0.1:{port}"]
            + ["--listen", "tcp/127.0.0.1:0", "--wait-subscribers", "10"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        took = time.monotonic() - t_start
        assert r.returncode == 0, r.stderr
        out, _ = lst.communicate("dump\n", timeout=30)
    finally:
        if lst.poll() is None:
            lst.kill()
    got = [json.loads(line) for line in out.splitlines() if line.startswith("[")]
    states = [g for g in got if g[0] == "slave/state"]
    want = sorted(
        [(log, head(d)[0]) for rec in (a, b) for t, log, _p, d in rec.raw() if t == "slave/state"],
    )
    assert [s for _t, s, _r in states] == [s for _l, s in want]  # merged by log time, nothing else
    assert not [g for g in got if g[0] == "master/command"]
    assert len([g for g in got if g[0] == CLOCK_TOPIC]) >= 3
    assert f"replayed {len(want)} messages" in r.stderr
    assert took >= 0.5  # the delay
