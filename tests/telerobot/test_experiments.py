"""`telerobot experiments`: the "better" logic and the table on synthetic metrics, and a real
quick suite (B and D, in-process runs in a process pool) checked against its run folders."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from common.errors import ConfigError
from telerobot.analysis import experiments as ex
from telerobot.cli import experiments as cmd_experiments


def _cli(*argv: str) -> int:
    # the lead registers the command in telerobot/cli.py; this parser is the same register()
    p = argparse.ArgumentParser(prog="telerobot")
    cmd_experiments.register(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(["experiments", *argv])
    return args.func(args)


# ------------------------------------------------------------------ better / format
@pytest.mark.parametrize(
    "w, wo, sense, expect",
    [
        (0.1, 0.2, ex.LOWER, "with"),
        (0.3, 0.2, ex.LOWER, "without"),
        (0.2, 0.2, ex.LOWER, "equal"),
        (0, 12, ex.LOWER, "with"),  # contacts
        (0.05, 0.0, ex.HIGHER, "with"),  # min distance: higher is better
        (-0.01, 0.02, ex.HIGHER, "without"),
        (1.2, "inf", ex.LOWER, "with"),  # restored vs never restored
        ("inf", 1.2, ex.LOWER, "without"),
        ("inf", "inf", ex.LOWER, "equal"),
        (math.inf, "inf", ex.LOWER, "equal"),
        (True, False, ex.TRUE, "with"),
        (False, True, ex.TRUE, "without"),
        (True, True, ex.TRUE, "equal"),
        ("9/9", "3/9", ex.HIGHER, "with"),  # cycles whose RMS fell
        (None, 0.2, ex.LOWER, "n/a"),
        (0.2, None, ex.LOWER, "n/a"),
        ("FAILED", 0.2, ex.LOWER, "n/a"),
        ("nan", 0.2, ex.LOWER, "n/a"),
        (float("nan"), 0.2, ex.LOWER, "n/a"),
    ],
)
def test_better(w, wo, sense, expect):
    assert ex.better(w, wo, sense) == expect


def test_better_within_a_resolution_is_equal():
    # B's transformed run swings 2e-7 rad past zero: within the overshoot row's 1e-4 rad
    assert ex.better(1.96e-7, 0.0, ex.LOWER, 1e-4) == "equal"
    assert ex.better(2e-4, 0.0, ex.LOWER, 1e-4) == "without"
    assert ex.better(1.96e-7, 0.0, ex.LOWER) == "without"
    overshoot = next(m for m in ex.TRANSFORM_MEASURES if m.key == "overshoot_rad")
    assert overshoot.resolution == 1e-4


def test_better_rejects_an_unknown_sense():
    with pytest.raises(ConfigError, match="lower"):
        ex.better(1, 2, "smaller")


@pytest.mark.parametrize(
    "v, text",
    [
        (None, "—"),
        (True, "yes"),
        (False, "no"),
        (0, "0"),
        (17, "17"),
        (0.0012345678, "0.001235"),
        (2.0, "2"),
        ("inf", "∞ (never)"),
        (math.inf, "∞"),
        ("3/9", "3/9"),
        ("FAILED", "FAILED"),
    ],
)
def test_fmt(v, text):
    assert ex.fmt(v) == text


def _run(metrics: dict, derived: dict | None = None) -> dict:
    return {"status": "ok", "metrics": metrics, "derived": derived or {}}


def _exp(eid: str) -> ex.Experiment:
    return next(e for e in ex.EXPERIMENTS if e.id == eid)


def test_B_note_holds_the_loops_are_damped_at_the_start():
    """The B note's claim: with M̂ = 0 each joint's loop has ζ_i = ½√(k2_i/(M_ii K_p)) at
    the tracking scenario's start posture, K_p = k1 (baseline) or 2k1 + p (transformed);
    the default gains give ζ_i ≥ 0.91 transformed and ≥ 1.38 baseline."""
    import numpy as np
    import pinocchio as pin

    from common import scenario
    from common.kinematics import ArmKinematics
    from slave.dynamic_controller import DynamicParams

    assert "ζ_i" in _exp("B").note
    kin = ArmKinematics("right")
    model = kin.model
    q = pin.neutral(model)
    ids = [model.getJointId(n) for n in kin.joint_names]
    for i, qi in zip(ids, scenario.load("tracking", []).section("sim")["initial_q"]):
        q[model.joints[i].idx_q] = qi
    m = pin.crba(model, model.createData(), q)
    m_ii = np.array([m[model.joints[i].idx_v, model.joints[i].idx_v] for i in ids])
    p = DynamicParams()
    k2 = np.asarray(p.k2, dtype=float)
    zeta_base = 0.5 * np.sqrt(k2 / (m_ii * float(p.k1)))
    zeta_tr = 0.5 * np.sqrt(k2 / (m_ii * (2.0 * float(p.k1) + p.p)))
    assert zeta_tr.min() >= 0.91 - 5e-3 and zeta_base.min() >= 1.38 - 5e-3, (zeta_tr, zeta_base)


def test_rows_for_A_ratio_and_falls():
    on_m = {"cycle_rms_rad": [0.004, 0.002, 0.0015, 0.001]}
    off_m = {"cycle_rms_rad": [0.010, 0.0064, 0.0065, 0.0064]}
    on = _run(on_m, ex.derived_from_metrics(on_m))
    off = _run(off_m, ex.derived_from_metrics(off_m))
    assert on["derived"]["cycle_rms_falls"] == "3/3" and off["derived"]["cycle_rms_falls"] == "2/3"
    rows = {r.key: r for r in ex.rows_for(_exp("A"), on, off)}
    assert rows["cycle_rms_last"].with_value == 0.001 and rows["cycle_rms_last"].better == "with"
    assert rows["cycle_rms_falls"].better == "with"
    ratio = rows["cycle_rms_ratio"]
    assert ratio.with_value == pytest.approx(0.001 / 0.0064) and ratio.without_value == 1.0
    assert ratio.target_met is True and ratio.with_better is True
    # a ratio above the target is reported as not met
    off2 = _run({}, {"cycle_rms_last": 0.002})
    r2 = {r.key: r for r in ex.rows_for(_exp("A"), on, off2)}["cycle_rms_ratio"]
    assert r2.with_value == pytest.approx(0.5) and r2.target_met is False


def test_rows_for_D_inf_and_missing():
    on = _run(
        {"restore_time_s": 1.13, "ee_deviation_max_m": 0.004, "contacts": 0}, {"posture_deviation_final_rad": 1e-4}
    )
    off = _run(
        {"restore_time_s": "inf", "ee_deviation_max_m": 0.003, "contacts": 0}, {"posture_deviation_final_rad": 0.37}
    )
    rows = {r.key: r for r in ex.rows_for(_exp("D"), on, off)}
    assert rows["restore_time_s"].better == "with" and rows["restore_time_s"].target_met is True
    assert rows["posture_deviation_final_rad"].better == "with"
    assert rows["ee_deviation_max_m"].better == "without" and rows["ee_deviation_max_m"].with_better is False
    assert rows["contacts"].better == "equal" and rows["contacts"].target_met is True
    # never restored with the method: target not met; restore time missing: n/a
    on_bad = _run({"restore_time_s": "inf"})
    r = {r.key: r for r in ex.rows_for(_exp("D"), on_bad, _run({}))}
    assert r["restore_time_s"].target_met is False and r["restore_time_s"].better == "n/a"
    assert r["restore_time_s"].with_better is None
    assert r["restore_time_s"].without_value is None


def test_rows_for_a_failed_run_shows_failed_and_na():
    failed = {"status": "failed", "metrics": {}, "derived": {}, "error": "ConfigError: boom"}
    rows = ex.rows_for(_exp("S"), failed, _run({"contacts": 3, "min_distance_m": -0.01}))
    assert all(r.with_value == "FAILED" and r.better == "n/a" for r in rows)
    assert rows[0].without_value == 3


def test_markdown_table_escapes_pipes_and_marks_targets():
    rows = ex.rows_for(
        _exp("B"),
        _run(
            {
                "overshoot_rad": 0.03,
                "settling_time_s": 0.9,
                "envelope_violations": 0,
                "envelope_ratio_max": 0.3,
                "tracking_error_max_rad": 0.001,
            }
        ),
        _run(
            {
                "overshoot_rad": 0.09,
                "settling_time_s": "inf",
                "envelope_violations": 40,
                "envelope_ratio_max": 1.7,
                "tracking_error_max_rad": 0.004,
            }
        ),
    )
    table = ex.markdown_table(rows)
    lines = table.splitlines()
    assert len(lines) == 2 + len(_exp("B").measures)
    n_cols = lines[0].count(" | ") + 1
    for line in lines[2:]:  # a '|' inside a measure name must not add a column
        assert line.replace("\\|", "").count("|") == n_cols + 1, line
    assert (
        "| B | rigid | error transformation | overshoot (swing of e_i past zero) [rad] | 0.03 | 0.09 | yes (with) |  |"
        in table
    )
    assert "∞ (never)" in table and "0 ✓" in table and "< 1 ✓" in table
    assert "better" in ex.verdict(rows) and "targets met 2/2" in ex.verdict(rows)


def test_select_and_plan(tmp_path):
    assert [e.id for e in ex.select("")] == [e.id for e in ex.EXPERIMENTS]
    assert [e.id for e in ex.select("C")] == ["C", "C-truth"]
    assert [e.id for e in ex.select("b,c-truth")] == ["B", "B-payload", "C-truth"]
    with pytest.raises(ConfigError, match="valid: A,B,C,D,S"):
        ex.select("A,E")
    specs = ex.plan(ex.select("C-truth"), tmp_path, quick=True, overrides=("duration_s=1",))
    assert [s.name for s in specs] == ["C-truth-avoidance-on", "C-truth-avoidance-off"]
    assert specs[0].overrides == (
        "sim.actuators=rigid",
        "perception.source=truth",
        "controller.avoidance=true",
        "duration_s=9.0",
        "duration_s=1",
    )  # the user's --set comes last and wins
    both = ex.plan(ex.select("B"), tmp_path, plants=ex.parse_plants("both"))
    assert [(s.name, s.plant) for s in both] == [
        ("B-transform-on", "rigid"),
        ("B-transform-off", "rigid"),
        ("B-payload-transform-on", "rigid"),
        ("B-payload-transform-off", "rigid"),
        ("B-transform-on-sea", "sea"),
        ("B-transform-off-sea", "sea"),
        ("B-payload-transform-on-sea", "sea"),
        ("B-payload-transform-off-sea", "sea"),
    ]
    assert both[4].overrides[0] == "sim.actuators=sea"
    assert ex.parse_plants("sea, rigid") == ("rigid", "sea") and ex.parse_plants(["sea"]) == ("sea",)
    for bad in ("soft", "", "rigid,flexible"):
        with pytest.raises(ConfigError, match="--plant"):
            ex.parse_plants(bad)
    with pytest.raises(ConfigError, match="--plant"):
        ex.SuiteConfig(out=tmp_path, plants="hydraulic")
    with pytest.raises(ConfigError, match="jobs"):
        ex.SuiteConfig(out=tmp_path, jobs=0)
    with pytest.raises(ConfigError, match="unknown experiment"):
        ex.SuiteConfig(out=tmp_path, only="Z")


# ---------------------------------------------------------------- real runs
def test_failed_runs_exit_1_with_the_error_in_the_table(tmp_path, capsys):
    # a master input that does not exist passes the scenario's top-level check and fails in the run
    rc = _cli(
        "--out",
        str(tmp_path),
        "--only",
        "S",
        "--quick",
        "--jobs",
        "1",
        "--no-figures",
        "--set",
        "master.input=joystick",
    )
    assert rc == 1
    md = (tmp_path / "results.md").read_text()
    assert "## Failed runs" in md and "S-avoidance-on" in md and "joystick" in md
    res = json.loads((tmp_path / "results.json").read_text())
    assert [r["status"] for r in res["runs"]] == ["failed", "failed"]
    assert all("joystick" in r["error"] for r in res["runs"])
    assert "FAILED" in capsys.readouterr().err


def test_bad_set_key_is_a_usage_error_before_any_run(tmp_path):
    with pytest.raises(ConfigError, match="unknown key"):
        _cli("--out", str(tmp_path), "--only", "B", "--set", "nosuchkey=1")
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_quick_suite_B_D(tmp_path, capsys):
    out = tmp_path / "exp"
    t0 = time.perf_counter()
    # the suite's plumbing is under test, not perception: D's Kinect pipeline (~1 s of CPU per
    # simulated second) made this the slowest test of the suite; C and the demo cover it
    rc = _cli("--out", str(out), "--quick", "--only", "B,D", "--jobs", "2", "--set", "perception.source=truth")
    elapsed = time.perf_counter() - t0
    assert rc == 0
    err = capsys.readouterr().err
    names = [
        "B-transform-on",
        "B-transform-off",
        "B-payload-transform-on",
        "B-payload-transform-off",
        "D-restoration-on",
        "D-restoration-off",
    ]
    for n in names:
        assert f"started  {n}" in err and f"finished {n}" in err
        d = out / n
        for f in ("recording.mcap", "metrics.json", "derived.json", "joint_errors.png"):
            assert (d / f).is_file(), d / f
    assert (out / "D-restoration-on" / "posture_series.png").is_file()

    md = (out / "results.md").read_text()
    assert "Quick mode" in md
    table = [line for line in md.splitlines() if line.startswith(("| B |", "| B-payload |", "| D |"))]
    assert len(table) == 2 * len(ex.TRANSFORM_MEASURES) + len(_exp("D").measures)
    assert "![B with: envelope.png](B-transform-on/envelope.png)" in md
    assert "**Paper:**" in md and "**Measured:**" in md

    res = json.loads((out / "results.json").read_text())
    assert res["quick"] is True and [r["name"] for r in res["runs"]] == names
    runs = {r["name"]: r for r in res["runs"]}
    for n in names:  # the JSON carries exactly what each run's metrics.json says
        assert runs[n]["status"] == "ok"
        assert runs[n]["metrics"] == json.loads((out / n / "metrics.json").read_text())
        assert runs[n]["derived"] == json.loads((out / n / "derived.json").read_text())
    rows = {(r["experiment"], r["key"]): r for r in res["rows"]}
    on = runs["B-transform-on"]["metrics"]
    assert on["envelope_violations"] == 0  # the transformation keeps e inside rho
    assert rows[("B", "envelope_violations")]["with_value"] == 0
    assert rows[("B", "overshoot_rad")]["with_value"] == on["overshoot_rad"]
    assert rows[("B", "overshoot_rad")]["without_value"] == runs["B-transform-off"]["metrics"]["overshoot_rad"]
    assert rows[("B", "tracking_error_max_rad")]["with_value"] == on["tracking_error_max_rad"]  # quick B tracks too
    d_on, d_off = runs["D-restoration-on"], runs["D-restoration-off"]
    assert rows[("D", "restore_time_s")]["with_value"] == d_on["metrics"].get("restore_time_s")
    assert rows[("D", "posture_deviation_final_rad")]["with_value"] == d_on["derived"]["posture_deviation_final_rad"]
    assert (
        rows[("D", "posture_deviation_final_rad")]["without_value"] == d_off["derived"]["posture_deviation_final_rad"]
    )
    resolution = {(e.id, m.key): m.resolution for e in ex.EXPERIMENTS for m in e.measures}
    for r in res["rows"]:
        assert r["better"] == ex.better(
            r["with_value"], r["without_value"], r["sense"], resolution.get((r["experiment"], r["key"]), 0.0)
        )
    print(f"quick B,D suite: {elapsed:.1f} s")


@pytest.mark.slow
def test_ctrl_c_stops_the_pool_and_writes_what_finished(tmp_path):
    # the process group gets SIGINT, as from a terminal; the workers ignore it, the parent stops them
    # a shell's background job inherits SIGINT ignored; a terminal's foreground job does not
    code = (
        "import argparse, signal, sys\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "from telerobot.cli import experiments as cmd_experiments\n"
        "p = argparse.ArgumentParser(prog='telerobot')\n"
        "cmd_experiments.register(p.add_subparsers(dest='command'))\n"
        "a = p.parse_args(sys.argv[1:])\n"
        "sys.exit(a.func(a))\n"
    )
    out = tmp_path / "exp"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "experiments", "--out", str(out), "--only", "S", "--jobs", "1", "--no-figures"],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        line = proc.stderr.readline()  # "[ 0.0 s] started  S-avoidance-on"
        assert "started" in line, line
        time.sleep(3.0)  # let the worker get into its run
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 130
    md = (out / "results.md").read_text()
    assert "Interrupted" in md
    res = json.loads((out / "results.json").read_text())
    assert res["interrupted"] is True
    assert [r["status"] for r in res["runs"]] == ["interrupted", "not run"]


@pytest.mark.slow
def test_A_learning_falls_cycle_by_cycle_on_the_sea_plant(tmp_path):
    """Experiment A (quick: 1 s approach + 4 cycles) on the series-elastic plant, through
    the suite's own worker: the cycle RMS falls every cycle, nothing leaves the declared
    envelope, and the run reports its slave tick time."""
    spec = next(s for s in ex.plan([_exp("A")], tmp_path, quick=True, figures=False, plants=("sea",)) if s.on)
    assert spec.name == "A-neural-on-sea" and "sim.actuators=sea" in spec.overrides
    rec = ex.run_one(spec)
    assert rec["status"] == "ok", rec.get("traceback")
    c = rec["metrics"]["cycle_rms_rad"]
    assert len(c) == 4 and all(b < a for a, b in zip(c, c[1:])), c
    assert rec["metrics"]["envelope_violations"] == 0
    assert 0 < rec["derived"]["slave_tick_us"] <= rec["derived"]["slave_tick_p99_us"]
    assert json.loads((tmp_path / spec.name / "derived.json").read_text()) == rec["derived"]
