"""`telerobot demo`: real processes over Zenoh on loopback, start to finish and interrupted."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from common.recording import read_recording
from common.waiting import free_port, wait_until


def _children_left(port: int) -> list[str]:
    """The demo's children: every one of them names the demo's router endpoint."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid,stat,args"], capture_output=True, text=True).stdout
    return [
        line
        for line in out.splitlines()
        if f"127.0.0.1:{port}" in line and "-m telerobot " in line and " Z" not in line
    ]


def _demo(out, port, *extra):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "telerobot",
            "demo",
            "--out",
            str(out),
            "--no-view",
            "-q",
            "--port",
            str(port),
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


@pytest.mark.slow
def test_demo_runs_to_completion_and_reports(tmp_path):
    port = free_port()
    proc = _demo(tmp_path, port, "--set", "duration_s=4")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert "telerobot demo summary (complete)" in out
    for row in ("contacts (sim steps)", "envelope violations", "latency master/command", "seq gaps"):
        assert row in out, row
    # each loop's own rate and late ticks, from its --metrics file (figures, not judged: a shared host)
    loop = re.search(r"slave loop\s+([\d.]+) Hz, ([\d,]+) of ([\d,]+) ticks late", out)
    assert loop and float(loop[1]) > 0 and 0 <= int(loop[2].replace(",", "")) <= int(loop[3].replace(",", "")), out
    assert re.search(r"perception loop\s+[\d.]+ Hz", out), out
    recs = list(tmp_path.glob("demo-*.mcap"))
    assert len(recs) == 1
    rec = read_recording(recs[0])
    topics = set(rec.topics())
    assert {"master/command", "perception/collision", "slave/state", "world/state"} <= topics
    # the operator starts only once the arm is live and perception sees (no x_d jump on resume)
    master_start = next(m.stamp_ns for _, _, m in rec.messages("master/event") if m.kind == "start")
    first = {t: next(m.stamp_ns for _, _, m in rec.messages(t)) for t in ("slave/state", "perception/collision")}
    assert all(ns < master_start for ns in first.values()), (first, master_start)
    report = recs[0].with_suffix("")
    assert (report / "report.md").is_file() and (report / "metrics.json").is_file()
    assert not _children_left(port)


@pytest.mark.slow
def test_sigterm_stops_every_child_and_keeps_the_recording(tmp_path):
    port = free_port()
    proc = _demo(tmp_path, port, "--set", "duration_s=60")
    wait_until(
        lambda: len(_children_left(port)) >= 4 or proc.poll() is not None, timeout_s=240, what="the demo's processes"
    )
    assert len(_children_left(port)) >= 4  # router, recorder, slave, perception (master once up)
    try:
        # the slave is up once the recorder has written its first chunks of slave/state
        wait_until(
            lambda: any(p.stat().st_size > 200_000 for p in tmp_path.glob("demo-*.mcap")),
            timeout_s=240,
            what="the demo to record",
            procs=(proc,),
        )
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert "telerobot demo summary (interrupted)" in out
    rec = read_recording(next(tmp_path.glob("demo-*.mcap")))
    assert rec.complete and rec.counts["slave/state"] > 0
    deadline = time.monotonic() + 10
    while _children_left(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _children_left(port)


def test_loop_figures_count_skipped_ticks_as_due_and_late(tmp_path):
    """A stalled loop skips deadlines (common.realtime): they are late and they were due,
    so the line never shows more late ticks than ticks (it once said '8331 of 4,081')."""
    from telerobot.cli.demo import _loop_figures

    f = tmp_path / "slave-metrics.json"
    f.write_text(json.dumps({"achieved_hz": 424.4, "ticks": 4081, "skipped_ticks": 5000, "deadline_misses": 8331}))
    assert _loop_figures(f) == "424.4 Hz, 8,331 of 9,081 ticks late (91.74 %), 5,000 of them skipped"
    f.write_text(json.dumps({"achieved_hz": 997.3, "ticks": 24224, "skipped_ticks": 0, "deadline_misses": 72}))
    assert _loop_figures(f) == "997.3 Hz, 72 of 24,224 ticks late (0.30 %)"
    f.write_text("{")  # the node died mid-write: no line, the log says why
    assert _loop_figures(f) == ""
