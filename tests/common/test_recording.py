"""RecordingWriter / read_recording / Recorder on real MCAP files (no network)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from common.errors import RecordingError
from common.inproc_bus import InProcessBus
from common.messages import ArmCollision, CollisionInfo, MasterCommand, SlaveState
from common.recorder import Recorder, format_counts
from common.recording import RecordingWriter, read_recording


def write_sample(path, n=2000, chunk_size=64 * 1024, gap_at=None):
    with RecordingWriter(path, metadata={"scenario": "unit", "config": {"k": [1, 2]}}, chunk_size=chunk_size) as w:
        seq = 0
        for i in range(1, n + 1):
            seq += 1
            if gap_at is not None and i == gap_at:
                seq += 3  # three messages never arrived
            w.write(
                "slave/state",
                SlaveState(t=i * 1e-3, q=np.full(7, i * 1e-4)).stamped(seq, 10 * i).to_bytes(),
                1_000_000 * i,
            )
            if i % 10 == 0:
                w.write(
                    "master/command",
                    MasterCommand(x_d=np.array([0.6, 0, 0.2])).stamped(i // 10, 10 * i).to_bytes(),
                    1_000_000 * i,
                )
        w.write("master/command", b"\x00garbage", 1_000_000 * (n + 1))
        w.reject("slave/state", "not finite")
    return path


def test_layout_follows_design(tmp_path):
    p = write_sample(tmp_path / "a.mcap")
    with open(p, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == ""
        summary = reader.get_summary()
        chans = {c.topic: c for c in summary.channels.values()}
        assert set(chans) == {"slave/state", "master/command"}
        for c in chans.values():
            assert c.message_encoding == "msgpack"
            s = summary.schemas[c.schema_id]
            assert s.encoding == "jsonschema" and json.loads(s.data)["type"] == "object"
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert len(summary.chunk_indexes) > 1  # chunk_size is honoured
        first = next(reader.iter_messages(topics=["slave/state"]))
        assert first[2].publish_time == 10 and first[2].sequence == 1 and first[2].log_time == 1_000_000


def test_read_back_metadata_counts_series(tmp_path):
    rec = read_recording(write_sample(tmp_path / "a.mcap", gap_at=700))
    assert rec.complete and rec.damage == ""
    assert rec.topics() == ["master/command", "slave/state"]
    meta = rec.metadata["telerobot"]
    assert meta["scenario"] == "unit" and meta["config"] == {"k": [1, 2]} and meta["robot"] == "baxter"
    assert set(meta["versions"]) >= {"telerobot", "python", "zenoh", "mujoco", "numpy"} and meta["started_at"]
    c = rec.metadata["counts"]
    assert c["messages"] == {"master/command": 200, "slave/state": 2000}
    assert c["seq_gaps"] == {"slave/state": 3}
    assert c["unreadable"] == {"master/command": 1}
    assert c["rejected"] == {"slave/state": {"not finite": 1}}
    s = rec.series("slave/state")
    assert s["q"].shape == (2000, 7) and s["log_time_ns"].shape == (2000,)
    np.testing.assert_allclose(s["q"][:, 0], np.arange(1, 2001) * 1e-4)
    assert s["holding"].dtype == bool
    assert rec.duration_s == pytest.approx(1.999)
    topics = [t for t, *_ in rec.raw()]
    assert topics.count("master/command") == 200
    assert [m.seq for _, _, m in rec.messages("master/command")] == list(range(1, 201))


def test_series_flattens_keyed_records(tmp_path):
    p = tmp_path / "c.mcap"
    with RecordingWriter(p, metadata={}) as w:
        for i in range(1, 4):
            m = CollisionInfo(arms={"right": ArmCollision(d=0.1 * i), "left": ArmCollision()}).stamped(i, i)
            w.write("perception/collision", m.to_bytes(), i)
    s = read_recording(p).series("perception/collision")
    np.testing.assert_allclose(s["arms.right.d"], [0.1, 0.2, 0.3])
    assert s["arms.right.p_cr"].shape == (3, 3)


@pytest.mark.slow
def test_killed_writer_file_readable_to_last_chunk(tmp_path):
    """A writer process SIGKILLed mid-run: every flushed chunk is readable, nothing after."""
    p = tmp_path / "k.mcap"
    code = f"""
import sys, time, numpy as np
from common.recording import RecordingWriter
from common.messages import SlaveState
w = RecordingWriter({str(p)!r}, metadata={{}}, flush_interval_s=0.2)
b = SlaveState().stamped(1, 1)
i = 0
t0 = time.monotonic()
while True:
    i += 1
    w.write("slave/state", SlaveState(t=float(i)).stamped(i, time.time_ns()).to_bytes(), time.time_ns())
    if i == 500:
        print("GO", flush=True)
    time.sleep(0.0005)
"""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "GO"
    # wait (on a condition) until a few chunks are on disk, then kill
    import time

    deadline = time.monotonic() + 20
    while os.path.getsize(p) < 60_000 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    rec = read_recording(p)
    assert not rec.complete and "without a footer" in rec.damage
    seqs = [m.seq for _, _, m in rec.messages()]
    assert seqs == list(range(1, len(seqs) + 1)) and rec.recovered == len(seqs) > 0
    assert "telerobot" in rec.metadata and "counts" not in rec.metadata


def test_truncation_at_every_point_is_clean(tmp_path):
    data = write_sample(tmp_path / "a.mcap", n=400, chunk_size=8 * 1024).read_bytes()
    bad = tmp_path / "t.mcap"
    last = -1
    for cut in range(0, len(data), max(1, len(data) // 97)):
        bad.write_bytes(data[:cut])
        try:
            rec = read_recording(bad)
        except RecordingError as exc:
            assert str(bad) in str(exc)
            continue
        assert rec.recovered >= last  # monotone in the cut point
        last = rec.recovered
        assert len(list(rec.raw())) == rec.recovered
    assert last > 0


@pytest.mark.parametrize(
    "content, phrase",
    [
        (None, "no such recording"),
        (b"", "empty"),
        (b"PK\x03\x04 a zip file", "not an MCAP file"),
        (b"\x89MCAP0\r\n\x01\x02", "not a readable MCAP"),
    ],
)
def test_unreadable_files(tmp_path, content, phrase):
    p = tmp_path / "x.mcap"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(RecordingError, match=phrase):
        read_recording(p)


def test_corrupt_middle_raises_unless_salvage(tmp_path):
    p = write_sample(tmp_path / "a.mcap", chunk_size=16 * 1024)
    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    b = bytearray(p.read_bytes())
    mid = chunks[len(chunks) // 2]
    b[mid.chunk_start_offset + 60 : mid.chunk_start_offset + 100] = b"\xee" * 40
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    with pytest.raises(RecordingError, match="corrupt"):
        read_recording(bad)
    rec = read_recording(bad, salvage=True)
    assert 0 < rec.recovered < 2200 and not rec.complete


def test_writer_finishes_file_on_exception(tmp_path):
    p = tmp_path / "e.mcap"
    with pytest.raises(ZeroDivisionError):
        with RecordingWriter(p, metadata={}) as w:
            w.write("slave/state", SlaveState().stamped(1, 1).to_bytes(), 1)
            1 / 0
    rec = read_recording(p)
    assert rec.complete and rec.counts["slave/state"] == 1
    with pytest.raises(RecordingError, match="cannot create"):
        RecordingWriter(tmp_path / "e.mcap" / "sub.mcap", metadata={})


@pytest.mark.parametrize("threaded", [True, False])
def test_recorder_on_inproc_bus(tmp_path, threaded):
    bus = InProcessBus(robot="unit")
    rec = Recorder(bus, str(tmp_path / "r.mcap"), {"scenario": "s"}, threaded=threaded)
    state, cmd = bus.publisher("slave/state"), bus.publisher("master/command")
    for i in range(500):
        bus.advance(i * 1_000_000)
        state.publish(SlaveState(t=i * 1e-3))
        if i % 10 == 0:
            cmd.publish(MasterCommand())
    bus.send_raw("master/command", b"\xc1not msgpack")
    bus.send_raw("master/command", MasterCommand(x_d=np.array([np.inf, 0, 0])).to_bytes())
    bus.send_raw("master/command", MasterCommand(x_d=np.array([np.nan, 0, 0])).to_bytes())
    assert rec.wait_idle(10)
    counts = rec.close()
    assert counts["messages"]["slave/state"] == 500 and counts["messages"]["master/command"] == 50
    assert counts["rejected"]["master/command"] == {"not msgpack": 1, "not finite": 2}
    assert "seq gaps" in format_counts(counts)
    r = read_recording(tmp_path / "r.mcap")
    events = [m for _, _, m in r.messages("recorder/event")]
    # one event per (topic, reason) first seen; repeats within 1 s are only counted
    assert sorted(e.reason for e in events) == ["not finite", "not msgpack"]
    assert all(e.kind == "rejected" and "master/command" in e.detail for e in events)
    assert r.metadata["telerobot"]["robot"] == "unit"
    assert [m.seq for _, _, m in r.messages("master/command")] == list(range(1, 51))
    log_ns = r.series("slave/state")["log_time_ns"]
    np.testing.assert_array_equal(log_ns, np.arange(500) * 1_000_000)  # receive time = bus clock at the tap


def test_metadata_names_the_git_revision(tmp_path):
    from common.recording import git_revision

    rev = git_revision()
    assert rev == "unknown" or len(rev.split("+")[0]) == 40
    rec = read_recording(write_sample(tmp_path / "a.mcap", n=20))
    assert rec.metadata["telerobot"]["git_revision"] == rev


def test_raw_from_a_start_time_reads_from_its_chunk(tmp_path):
    p = write_sample(tmp_path / "a.mcap", n=3000, chunk_size=8 * 1024)
    rec = read_recording(p)
    assert len(rec._chunks) > 10
    every = list(rec.raw())
    for start in (0, 1_000_000, 1_234_567_890, 2_500_000_000, 3_000_000_000, 9_000_000_000):
        want = [m for m in every if m[1] >= start]
        assert list(rec.raw(start_ns=start)) == want
        assert list(rec.raw("master/command", start_ns=start)) == [m for m in want if m[0] == "master/command"]
    # an incomplete file (no chunk index) reads from its start and filters
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    part = read_recording(cut)
    assert part._chunks == [] and list(part.raw(start_ns=1_000_000_000)) == [
        m for m in part.raw() if m[1] >= 1_000_000_000
    ]


def _writer_calls(seed: int) -> list[tuple]:
    """A random session of writer calls: schemas and channels appearing over time (one
    never used), messages out of log-time order, empty and full chunks, metadata between."""
    import random

    rng = random.Random(seed)
    calls: list[tuple] = [("schema", "telerobot.A", b"{}"), ("channel", "a", 1, {"type": "A"})]
    channels = 1
    for i in range(3000):
        r = rng.random()
        if r < 0.004:
            calls.append(("flush",))
        elif r < 0.006:
            calls.append(("metadata", f"m{i}", {"k": str(i), "empty": ""}))
        elif r < 0.008 and channels < 6:
            calls.append(("schema", f"telerobot.S{i}", b'{"type": "object"}'))
            channels += 1
            calls.append(("channel", f"t/{i}", channels, {}))
        else:
            data = rng.randbytes(rng.choice([0, 1, 40, 800, 5000]))
            calls.append(
                (
                    "message",
                    rng.randint(1, channels),
                    rng.randint(0, 2**62),
                    data,
                    rng.randint(0, 2**62),
                    rng.randint(0, 2**32 - 1),
                )
            )
    calls += [("flush",), ("flush",), ("schema", "telerobot.Late", b""), ("channel", "unused", channels + 1, {})]
    return calls


def _replay(w, calls: list[tuple]) -> None:
    for c in calls:
        if c[0] == "schema":
            w.register_schema(name=c[1], encoding="jsonschema", data=c[2])
        elif c[0] == "channel":
            w.register_channel(topic=c[1], message_encoding="msgpack", schema_id=c[2], metadata=c[3])
        elif c[0] == "message":
            w.add_message(channel_id=c[1], log_time=c[2], data=c[3], publish_time=c[4], sequence=c[5])
        elif c[0] == "metadata":
            w.add_metadata(c[1], c[2])
        else:
            w.flush()
    w.finish()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chunked_writer_writes_the_bytes_mcaps_writer_writes(seed):
    """The recorder's writer against the mcap library's for the same calls: the same file
    (chunks, message and chunk indexes, statistics, summary, CRCs), byte for byte."""
    import io

    from mcap.writer import CompressionType, Writer

    from common.mcap_writer import ChunkedWriter

    calls = _writer_calls(seed)
    ref = io.BytesIO()
    w = Writer(ref, chunk_size=1 << 62, compression=CompressionType.ZSTD)  # chunks closed by flush() only
    w.start(profile="", library="telerobot")
    _replay(w, calls)
    ours = io.BytesIO()
    _replay(ChunkedWriter(ours, profile="", library="telerobot", zstd_level=3), calls)  # mcap's level
    assert ours.getvalue() == ref.getvalue()


def test_recording_reads_back_exactly_through_the_indexed_reader(tmp_path):
    """Every message's bytes, log_time, publish_time and sequence as given, through the
    standard summary-indexed reader; statistics and message indexes agree with them."""
    from mcap.records import MessageIndex
    from mcap.stream_reader import StreamReader

    p = tmp_path / "r.mcap"
    sent = []
    with RecordingWriter(p, metadata={}, chunk_size=16 * 1024) as w:
        for i in range(1, 3001):
            topic = "slave/state" if i % 3 else "master/command"
            msg = (SlaveState(t=i * 1e-3) if i % 3 else MasterCommand()).stamped(i + 2**32, 5 * i)
            data = dataclasses.replace(msg, src=7).to_bytes()
            log = 10**18 + 1000 * i - (500 if i % 7 == 0 else 0)  # not monotonic
            assert w.write(topic, data, log)
            sent.append((topic, data, log, 5 * i, (i + 2**32) & 0xFFFFFFFF))
    with open(p, "rb") as f:
        reader = make_reader(f)
        got = [
            (c.topic, bytes(m.data), m.log_time, m.publish_time, m.sequence)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]
        stats = reader.get_summary().statistics
    assert got == sent
    assert stats.message_count == 3000 and sorted(stats.channel_message_counts.values()) == [1000, 2000]
    assert (stats.message_start_time, stats.message_end_time) == (min(s[2] for s in sent), max(s[2] for s in sent))
    with open(p, "rb") as f:
        indexed = [
            t for r in StreamReader(f, validate_crcs=True).records if isinstance(r, MessageIndex) for t, _ in r.records
        ]
    assert sorted(indexed) == sorted(s[2] for s in sent)
