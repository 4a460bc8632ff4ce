"""`telerobot info` and `telerobot repair` on real MCAP files, and `record`/`report` refusing bad input.

The SIGKILL case runs the real recorder (`telerobot record` over Zenoh on loopback, fed by
the publisher of test_record_replay) and kills it mid-run, as a crash or an OOM kill would.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from common.messages import Event, MasterCommand, SlaveState
from common.recording import RecordingWriter, read_recording
from common.waiting import free_port
from telerobot.recordings.info import describe, format_info

PY = sys.executable
SRC_A, SRC_B = 11, 22  # publisher ids of two publisher instances


def stamped(msg, seq: int, stamp: int, src: int):
    return dataclasses.replace(msg, seq=seq, stamp_ns=stamp, src=src)


def two_publisher_recording(path: Path) -> Path:
    """slave/state from publisher A (seq 1..300 with 5 lost after 100), then a restarted
    publisher B (seq from 1 again); master/command from A with one duplicate; events."""
    cfg = {"seed": 7, "duration_s": 1.0}
    meta = {"scenario": "unit", "runtime": "distributed", "config": cfg, "recorder": {"topics": "**"}}
    with RecordingWriter(path, metadata=meta, chunk_size=16 * 1024) as w:
        t = 1_000_000_000
        for seq in [*range(1, 101), *range(106, 301)]:  # 5 lost
            t += 1_000_000
            w.write("slave/state", stamped(SlaveState(t=seq * 1e-3), seq, t, SRC_A).to_bytes(), t)
        for seq in range(1, 101):  # publisher B: a restart is not a gap
            t += 1_000_000
            w.write("slave/state", stamped(SlaveState(), seq, t, SRC_B).to_bytes(), t)
        for seq in [1, 2, 3, 3, 4]:  # a duplicate: out of order
            t += 10_000_000
            w.write("master/command", stamped(MasterCommand(), seq, t, SRC_A).to_bytes(), t)
        w.write("slave/event", stamped(Event(node="slave", kind="start"), 1, t, SRC_A).to_bytes(), t)
        w.reject("master/command", "not finite")
        w.reject("master/command", "not finite")
    return path


def test_info_counts_per_publisher_and_run_metadata(tmp_path, cli):
    p = two_publisher_recording(tmp_path / "a.mcap")
    d = describe(p)
    assert d["complete"] and not d["needs_repair"] and d["damage"] is None
    s = d["topics"]["slave/state"]
    assert s["messages"] == 395 and s["seq_gaps"] == 5 and s["out_of_order"] == 0
    assert [(x["src"], x["messages"], x["first_seq"], x["last_seq"], x["seq_gaps"]) for x in s["publishers"]] == [
        (SRC_A, 295, 1, 300, 5),
        (SRC_B, 100, 1, 100, 0),
    ]
    assert s["rate_hz"] == pytest.approx(1000.0, rel=1e-6)  # 1 ms apart
    assert s["schema"] == "telerobot.SlaveState"
    rec = read_recording(p)
    assert s["payload_bytes"] == sum(len(b) for *_, b in rec.raw("slave/state"))
    c = d["topics"]["master/command"]
    assert c["messages"] == 5 and c["out_of_order"] == 1 and c["seq_gaps"] == 0
    assert c["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    assert d["rejected"] == {"master/command": {"not finite": 2}} and d["rejected_source"] == "counts"
    assert d["messages"] == 401 and d["duration_s"] == pytest.approx((rec.end_ns - rec.start_ns) / 1e9)
    run = d["run"]
    assert run["scenario"] == "unit" and run["seed"] == 7 and run["runtime"] == "distributed"
    assert run["git_revision"] and run["git_revision"] != "unknown"  # this test runs in a checkout
    assert run["versions"]["mcap"] and run["stopped_at"]
    text = format_info(d)
    assert "complete (summary, chunk indexes, statistics)" in text and "seed 7" in text
    assert "slave/state" in text and "1 out of order" in text and "master/command: 2 (not finite)" in text
    # the CLI: JSON array, one object per file; a missing file is an error that does not hide the others
    r = cli("info", "--json", str(p), str(tmp_path / "missing.mcap"))
    assert r.returncode == 1 and "no such recording" in r.stderr and "Traceback" not in r.stderr
    out = json.loads(r.stdout)
    assert len(out) == 1 and out[0]["topics"]["slave/state"]["seq_gaps"] == 5


def _kill_recorder_mid_run(tmp_path):
    """A real `telerobot record` fed at the nominal rates, SIGKILLed after several chunks."""
    sys.path.insert(0, str(Path(__file__).parent))
    from test_record_replay import start_publisher, start_recorder

    port, robot = free_port(), f"rp{os.getpid()}x{free_port()}"
    rec_proc, out = start_recorder(tmp_path, port, robot)
    pub = start_publisher(port, robot, scale=1.0, duration=30.0)
    try:
        deadline = time.monotonic() + 30
        while out.stat().st_size < 200_000 and time.monotonic() < deadline:  # a few chunks on disk
            time.sleep(0.05)
        kill_ns = time.time_ns()
        rec_proc.kill()
        rec_proc.wait(10)
    finally:
        pub.kill()
        pub.wait(10)
        if rec_proc.poll() is None:
            rec_proc.kill()
    return out, kill_ns


@pytest.mark.slow
def test_sigkilled_recorder_repaired_for_the_standard_indexed_reader(tmp_path, cli):
    from mcap.exceptions import McapError

    out, kill_ns = _kill_recorder_mid_run(tmp_path)
    # what the issue saw: the indexed reader gives up on the partial file
    with open(out, "rb") as f, pytest.raises((McapError, ValueError, EOFError)):
        list(make_reader(f).iter_messages())
    r = cli("info", str(out))
    assert r.returncode == 0, r.stderr
    assert "INCOMPLETE" in r.stdout and "telerobot repair" in r.stdout and "no counts record" in r.stdout
    partial = read_recording(out)
    fixed = tmp_path / "fixed.mcap"
    r = cli("repair", str(out), "--out", str(fixed))
    assert r.returncode == 0, r.stderr
    assert f"{partial.recovered} messages" in r.stdout
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages())
    assert summary.statistics.message_count == len(msgs) == partial.recovered
    assert len(summary.chunk_indexes) > 0 and summary.statistics.channel_message_counts
    by_topic = {}
    for _schema, channel, m in msgs:
        by_topic.setdefault(channel.topic, []).append(m)
    # every message kept, unchanged, with its times and sequence; gap-free prefixes
    want = list(partial.raw())
    got = sorted(((ch.topic, m.log_time, m.publish_time, m.data) for _s, ch, m in msgs), key=lambda x: x[1])
    assert sorted(want, key=lambda x: x[1]) == got
    for topic, ms in by_topic.items():
        seqs = [m.sequence for m in ms]
        assert seqs == list(range(1, len(seqs) + 1)), topic
    last_stamp = max(m.publish_time for m in by_topic["slave/state"])
    lost_s = (kill_ns - last_stamp) / 1e9
    print(f"SIGKILL: repaired {len(msgs)} messages, the last {lost_s:.3f} s before the kill lost")
    assert 0 <= lost_s <= 1.5
    # the repaired file says what it is
    rec = read_recording(fixed)
    assert rec.complete and rec.metadata["telerobot"] == partial.metadata["telerobot"]
    assert rec.metadata["repair"]["messages"] == len(msgs) and "footer" in rec.metadata["repair"]["damage"]
    counts = rec.metadata["counts"]
    assert counts["messages"] == {t: len(v) for t, v in by_topic.items()} and counts["seq_gaps"] == {}
    assert "reconstructed" in counts
    d = describe(fixed)
    assert d["complete"] and d["repaired"]["source"] == os.path.abspath(out)
    assert "counts reconstructed by telerobot repair" in format_info(d)


@pytest.mark.slow
def test_repair_refuses_without_leaving_files(tmp_path, cli):
    p = two_publisher_recording(tmp_path / "a.mcap")
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"keep me")
    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_text("hello\n")
    cases = [
        (["repair", str(cut), "--out", str(existing)], "exists"),
        (["repair", str(cut), "--out", str(cut)], "is the file being repaired"),
        (["repair", str(not_mcap), "--out", str(tmp_path / "x.mcap")], "not an MCAP file"),
        (["repair", str(cut), "--out", str(tmp_path / "no" / "dir" / "x.mcap")], "no folder"),
    ]
    before = sorted(os.listdir(tmp_path))
    for args, phrase in cases:
        r = cli(*args)
        assert r.returncode == 1 and phrase in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    assert sorted(os.listdir(tmp_path)) == before  # no temporary or partial file left
    assert existing.read_bytes() == b"keep me" and cut.read_bytes() == data[: len(data) // 2]
    r = cli("repair", str(cut), "--out", str(existing), "--force")
    assert r.returncode == 0, r.stderr
    assert read_recording(existing).complete and read_recording(existing).recovered == read_recording(cut).recovered


def test_record_pattern_matching_nothing_warns_and_exits_2(tmp_path, cli):
    out = tmp_path / "r.mcap"
    r = cli("record", "--topics", "[[", "--out", str(out), "--duration", "1", timeout=60)
    assert r.returncode == 2, r.stderr
    assert "warning" in r.stderr and "matches none of the robot's topics" in r.stderr and "slave/state" in r.stderr
    assert not out.exists()


def test_record_matching_pattern_is_accepted():
    from telerobot.cli.record import known_topics
    from telerobot.recordings.replay import topic_matches

    topics = known_topics()
    assert {"slave/state", "replay/clock", "slave/heartbeat", "master/event"} <= set(topics)
    for pattern in ("**", "slave/*", "*/heartbeat", "master/command,perception/*", "$*/event"):
        assert any(topic_matches(pattern, t) for t in topics), pattern
    for pattern in ("[[", "slave", "slave/stat", "telemetry/**"):
        assert not any(topic_matches(pattern, t) for t in topics), pattern


def test_report_on_missing_file_leaves_no_folder(tmp_path, cli):
    out = tmp_path / "report"
    r = cli("report", str(tmp_path / "missing.mcap"), "--out", str(out))
    assert r.returncode == 1 and "no such recording" in r.stderr
    assert not out.exists()
    # an existing folder is never removed
    out.mkdir()
    (out / "mine.txt").write_text("x")
    r = cli("report", str(tmp_path / "missing.mcap"), "--out", str(out))
    assert r.returncode == 1 and (out / "mine.txt").exists()


def test_info_json_of_a_partial_file(tmp_path, cli):
    p = two_publisher_recording(tmp_path / "a.mcap")
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = cli("info", "--json", str(cut))
    assert r.returncode == 0, r.stderr
    (d,) = json.loads(r.stdout)
    rec = read_recording(cut)
    assert not d["complete"] and d["needs_repair"] and "without a footer" in d["damage"]
    assert d["messages"] == rec.recovered and 0 < rec.recovered < 401
    assert d["run"]["stopped_at"] is None and d["rejected_source"].startswith("recorder events")
    assert np.isclose(d["duration_s"], rec.duration_s)
