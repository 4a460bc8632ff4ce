"""`telerobot run`: a real in-process run writing a real MCAP and metrics.json; CLI errors."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from common.messages import TOPIC_TYPES


@pytest.mark.slow
def test_run_idle_writes_a_valid_recording_and_metrics(tmp_path, cli):
    out = tmp_path / "idle"
    r = cli("run", "idle", "--out", str(out), "--set", "duration_s=1.0", "--no-figures")
    assert r.returncode == 0, r.stderr
    with open(out / "recording.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = [ch.topic for ch in summary.channels.values()]
        assert len(topics) == len(set(topics))  # one channel per topic
        assert {"slave/state", "world/state", "slave/heartbeat", "slave/event"} <= set(topics)
        for ch in summary.channels.values():
            sch = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "msgpack" and sch.encoding == "jsonschema"
            assert json.loads(sch.data)["title"] == sch.name.split(".")[-1]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        counts = json.loads(meta["counts"]["messages"])
        assert (
            counts["slave/state"]
            == summary.statistics.channel_message_counts[
                next(c for c, ch in summary.channels.items() if ch.topic == "slave/state")
            ]
        )
        assert counts["slave/state"] >= 1000  # 1 kHz for 1 s
        assert json.loads(meta["counts"]["seq_gaps"]) == {}
        assert meta["telerobot"]["scenario"] == "idle"
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "duration_s",
        "wall_s",
        "realtime_factor",
        "ee_error_rms_m",
        "joint_error_rms_rad",
        "messages",
        "seq_gaps",
        "rejected",
        "holds",
        "contacts",
    ):
        assert key in m, key
    assert abs(m["duration_s"] - 1.0) < 0.01
    assert m["seq_gaps"]["slave/state"] == 0 and m["holds"] == 0
    assert max(m["joint_error_rms_rad"]) < 1e-3  # the hold keeps the posture
    assert set(TOPIC_TYPES) >= {t for t in m["messages"] if "/" in t and not t.endswith(("event", "heartbeat"))}


@pytest.mark.slow
def test_same_seed_same_messages(tmp_path, cli):
    # heartbeats carry the pid, which differs between processes; everything else must match
    from common.recording import read_recording

    outs = []
    for i in range(2):
        out = tmp_path / f"r{i}"
        assert cli("run", "idle", "--out", str(out), "--set", "duration_s=0.3", "--no-figures").returncode == 0
        rec = read_recording(out / "recording.mcap")
        outs.append([(t, lt, pt, d) for t, lt, pt, d in rec.raw() if not t.endswith("heartbeat")])
    assert outs[0] == outs[1]


@pytest.mark.parametrize(
    "args, needle",
    [
        (("run", "no_such_scenario"), "idle"),
        (("run", "idle", "--set", "controller.nope=1"), "valid keys"),
        (("run", "idle", "--set", "controller.mode=flying"), "full, hold"),
        (("run", "idle", "--set", "nope=1"), "valid top-level keys"),
        (("run", "idle", "--set", "sim.payload_kg=heavy"), "sim.payload_kg"),
    ],
)
def test_bad_scenario_or_override_exits_2_naming_valid_choices(tmp_path, args, needle, cli):
    r = cli(*args, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_help_explains_every_subcommand(cli):
    r = cli("--help")
    assert r.returncode == 0 and "run" in r.stdout
    from telerobot.cli.app import COMMANDS

    for name in COMMANDS:
        h = cli(name, "--help")
        assert h.returncode == 0 and len(h.stdout) > 200, name


def test_version_names_ours_and_the_parts_a_bug_report_needs(cli):
    r = cli("--version")
    assert r.returncode == 0, r.stderr
    from importlib.metadata import version

    assert r.stdout.startswith(f"telerobot {version('telerobot')} (")
    for part in ("zenoh", "mujoco", "pinocchio", "mcap", "python"):
        assert part in r.stdout


def test_every_option_with_a_value_shows_its_default(cli):
    from telerobot.cli.app import build_parser

    parser = build_parser()
    sub = parser._subparsers._group_actions[0]
    missing = []
    for name, p in sub.choices.items():
        fmt = p._get_formatter()  # the formatter argparse prints this command's help with
        for a in p._actions:
            if a.option_strings and a.nargs != 0 and a.default not in (None, [], "", False):
                if "default" not in fmt._get_help_string(a):
                    missing.append(f"{name} {a.option_strings[-1]}")
    assert missing == []
    demo = cli("demo", "--help").stdout
    assert "(default: 180.0)" in " ".join(demo.split()), "demo --startup-timeout"
    render = " ".join(cli("render", "--help").stdout.split())
    assert "(default: oblique)" in render, "render --camera"
