"""The recorder over real Zenoh sessions: drained in batches, stamped on arrival, gaps per publisher."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from common.bus import SeqTracker
from common.messages import MasterCommand, SlaveState
from common.netconfig import NetConfig
from common.recorder import Recorder
from common.recording import read_recording
from common.waiting import free_port, wait_until
from common.zenoh_bus import open_bus


def raw(msg, seq: int, src: int, stamp: int = 1) -> bytes:
    return dataclasses.replace(msg, seq=seq, src=src, stamp_ns=stamp).to_bytes()


def test_seq_tracker_counts_gaps_per_publisher():
    t = SeqTracker()
    for seq in (1, 2, 3, 5):  # publisher 7: one gap (4)
        t.add("master/command", raw(MasterCommand(), seq, 7))
    for seq in (1, 2, 1000):  # publisher 8 interleaved: 997 of its own, none of 7's
        t.add("master/command", raw(MasterCommand(), seq, 8))
    t.add("master/command", raw(MasterCommand(), 6, 7))  # 7 goes on: no gap against 8's 1000
    t.add("master/command", raw(MasterCommand(), 3, 7))  # a duplicate/old one is not a gap either
    assert t.counts["master/command"] == 9 and t.publishers["master/command"] == 2
    assert t.gaps["master/command"] == 1 + 997
    assert t.add("master/command", b"\xc1garbage") is None and t.unreadable["master/command"] == 1
    t.add("master/command", raw(MasterCommand(), 2**63 - 1, 7))  # an absurd seq: a jump, not 2**63 gaps
    assert t.gaps["master/command"] == 998 and t.jumps["master/command"] == 1


def test_zenoh_recorder_drains_everything_with_arrival_stamps(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    n = 3000
    with open_bus(NetConfig(mode="peer", listen=(ep,), connect=()), direct_callbacks=False) as rbus:
        assert rbus.arrival_stamps
        rec = Recorder(rbus, str(tmp_path / "r.mcap"), {"scenario": "test"})
        with open_bus(NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(ep,))) as a:
            assert a.wait_for_subscribers("slave/state")
            pub = a.publisher("slave/state")
            for i in range(n):
                pub.publish(SlaveState(t=i * 1e-3, q=np.full(7, 0.1)))
            # a second publisher on the same topic: its own sequence, no "gaps" in the first's
            a2 = open_bus(NetConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(ep,)))
            assert a2.wait_for_subscribers("slave/state")
            for _ in range(10):
                a2.publisher("slave/state").publish(SlaveState())
            wait_until(lambda: rec.writer.tracker.counts["slave/state"] == n + 10, 30, "every state recorded")
            a2.close()
        counts = rec.close()
    assert counts["messages"]["slave/state"] == n + 10 and counts["seq_gaps"].get("slave/state", 0) == 0
    assert counts["publishers"]["slave/state"] == 2 and counts["dropped"] == 0
    r = read_recording(tmp_path / "r.mcap")
    lag = [(log - pub_t) / 1e6 for _, log, pub_t, _ in r.raw("slave/state")]
    # log_time is the arrival at the recorder's session, after the send and never long after it
    assert min(lag) >= 0.0 and np.median(lag) < 500.0, (min(lag), np.median(lag))


@pytest.mark.slow
def test_recorder_process_loses_nothing_at_10k_msgs_per_s(tmp_path):
    """`telerobot record` (its own process, as users run it) against a 10 k msg/s stream of
    slave/state-sized messages, 20 s (TELEROBOT_STREAM_S=60 for the issue's minute; the
    closing note of issue 18 has that figure): every published message is in the file."""
    import json
    import signal
    import subprocess
    import sys

    from common.waiting import stop_process

    duration = float(os.environ.get("TELEROBOT_STREAM_S", "20"))  # [s]
    port = free_port()
    out = tmp_path / "r.mcap"
    log = open(tmp_path / "record.log", "wb")
    rec = subprocess.Popen(
        [sys.executable, "-m", "telerobot", "record", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        wait_until(lambda: out.exists(), 60, "the recorder's file", [rec])
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "telerobot.analysis.flood",
                f"tcp/127.0.0.1:{port}",
                "--stream",
                "--rate",
                "10000",
                "--duration",
                str(duration),
            ],
            capture_output=True,
            text=True,
            timeout=duration + 120,
        )
        assert res.returncode == 0, res.stderr[-2000:]
        sent = json.loads(res.stdout.strip().splitlines()[-1])
        assert stop_process(rec, signal.SIGINT, log_path=tmp_path / "record.log") == 0
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    r = read_recording(out)
    seqs = [m.seq for _, _, m in r.messages("launcher/event") if m.src == sent["src"]]
    print(f"published {sent['sent']} at {sent['rate_hz']:.0f} msg/s, recorded {len(seqs)}")
    assert sent["rate_hz"] >= 9000 and sent["sent"] >= 9000 * duration
    assert seqs == list(range(1, sent["sent"] + 1))
