"""`telerobot latency`: the cases and their verdicts (a run that never brings the obstacle
near is *not exercised*, not ok), the boundary, the operator-side figures against known
signals, a real in-process sweep (slow), and the loopback probe as real commands.

In-process, delays are exact in simulated time: the slave applies a message within one
1 ms tick of its injected delay, so the lag of the end effector behind the operator's
command is the command delay plus the arm's own response (a few ms), and what the operator
sees lags by the feedback delay more.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from common import scenario as scenarios
from common.errors import ConfigError
from telerobot.analysis import latency, operator_view
from telerobot.analysis import latency_grid as grid
from telerobot.analysis.latency_report import boundary_table, write_report
from telerobot.analysis.loopback import probe_loopback


def _row(side, delay, speed, verdict, predict=False, **kw):
    return {
        "side": side,
        "delay_ms": delay,
        "speed": speed,
        "predict": predict,
        "jitter_ms": 0.0,
        "verdict": verdict,
        **kw,
    }


# -- verdicts and the boundary ---------------------------------------------------------------
def test_verdicts():
    d_c, d_o = 0.10, 0.25
    assert grid.obstacle_verdict(0.30, 0, d_c, d_o) == grid.NOT_EXERCISED  # never within d_o
    assert grid.obstacle_verdict(None, 0, d_c, d_o) == grid.NOT_EXERCISED
    assert grid.obstacle_verdict(0.20, 0, d_c, d_o) == grid.OK
    assert grid.obstacle_verdict(0.05, 0, d_c, d_o) == grid.BELOW_D_C
    assert grid.obstacle_verdict(0.0, 12, d_c, d_o) == grid.CONTACT
    assert grid.operator_verdict(0.004, 0.8, 0.01) == grid.OK
    assert grid.operator_verdict(0.030, 0.8, 0.01) == grid.OFF_COMMAND
    assert grid.operator_verdict(0.0, 0.005, 0.01) == grid.NOT_EXERCISED  # the command never moved


def test_boundary_is_the_largest_delay_below_the_first_failure():
    rows = [
        _row("obstacle", 0, 0.2, grid.OK),
        _row("obstacle", 100, 0.2, grid.OK),
        _row("obstacle", 200, 0.2, grid.BELOW_D_C),
        _row("obstacle", 400, 0.2, grid.OK),  # ok again: reported, not taken as safe
        _row("obstacle", 0, 0.4, grid.CONTACT),
        _row("obstacle", 100, 0.4, grid.CONTACT),
        _row("obstacle", 0, 0.1, grid.OK),
        _row("obstacle", 500, 0.1, grid.OK),
        _row("obstacle", 0, 0.0, grid.NOT_EXERCISED),
        _row("obstacle", 500, 0.0, grid.NOT_EXERCISED),
        _row("obstacle", 0, 0.2, grid.OK, predict=True),
        _row("obstacle", 400, 0.2, grid.OK, predict=True),
    ]
    b = {x.speed: x for x in grid.boundary(rows, "obstacle")}
    assert (b[0.2].largest_safe_ms, b[0.2].first_fail_ms, b[0.2].ok_again) == (100, 200, True)
    assert b[0.2].text() == "100 ms (ok again beyond)"
    assert b[0.4].largest_safe_ms is None and b[0.4].text() == "none (fails at 0 ms)"
    assert b[0.1].text() == "≥ 500 ms (all ok)"
    assert not b[0.0].exercised and b[0.0].text() == "not exercised"
    on = grid.boundary(rows, "obstacle", predict=True)
    assert [(x.speed, x.text()) for x in on] == [(0.2, "≥ 400 ms (all ok)")]
    table = "\n".join(boundary_table(rows))
    assert "| 0.2 | 100 ms (ok again beyond) | 200 ms | ≥ 400 ms (all ok) | – |" in table
    assert "| 0 | not exercised | – | – | – |" in table


def test_realtime_is_compared_at_the_delay_its_slave_felt():
    """A real-time slave at 75 % of its rate ran its sim (and the obstacle) at 75 % of wall
    time: 400 ms of wall-clock delay was 300 ms for it, and that is what it is compared at."""
    ip = [
        _row("obstacle", d, 0.4, v, d_c_m=0.1, min_distance_m=m, runtime="in-process")
        for d, m, v in (
            (0, 0.124, grid.OK),
            (200, 0.082, grid.BELOW_D_C),
            (300, 0.056, grid.BELOW_D_C),
            (400, 0.033, grid.BELOW_D_C),
        )
    ]

    def rt(m, frac):
        return _row(
            "obstacle", 400, 0.4, grid.BELOW_D_C, case="c", d_c_m=0.1, min_distance_m=m, slave_rate_fraction=frac
        )

    (c,) = latency.compare(ip, [rt(0.058, 0.75)])
    assert (
        not c["kept_rate"] and c["sim_delay_ms"] == pytest.approx(300) and c["inproc_at_felt"] == pytest.approx(0.056)
    )
    assert c["agree"]  # 25 mm from the same-delay row, 2 mm from the row at the delay it felt
    (c,) = latency.compare(ip, [rt(0.058, 1.0)])
    assert c["kept_rate"] and not c["agree"]  # it kept its rate: 25 mm is a disagreement
    (c,) = latency.compare(ip, [rt(0.090, 0.75)])
    assert not c["agree"]  # neither at 400 nor at 300 ms
    assert latency.compare(ip, [_row("obstacle", 150, 0.4, grid.OK)]) == []  # not run in-process: nothing to compare


# -- scenarios of the cases --------------------------------------------------------------------
def test_retimed_path_moves_at_the_speed_and_keeps_pauses():
    rows = [[0.0, 0.85, -0.5, 0.69], [0.5, 0.85, -0.5, 0.69], [5.5, -0.15, -0.5, 0.69], [6.0, -0.15, -0.5, 0.69]]
    new, end = grid.retime_path(rows, 0.4)
    assert new[1][0] == 0.5 and new[2][0] == pytest.approx(0.5 + 1.0 / 0.4) and end == pytest.approx(3.5)
    assert new[3][0] - new[2][0] == pytest.approx(0.5)  # the pause kept
    assert grid.retime_path(rows, 0.0) == ([rows[0]], 0.0)


def test_case_scenarios():
    base = latency.base_scenarios()
    ob = grid.case_scenario(base["obstacle"], grid.Case("obstacle", 150, 0.4, predict=True))
    assert ob.tree["delay"]["perception/collision"] == {"ms": 150, "jitter_ms": 0}
    assert ob.tree["slave"]["obstacle_prediction"]["enabled"] is True
    path = ob.tree["obstacles"][0]["path"]
    seg = math.dist(path[1][1:], path[2][1:]) / (path[2][0] - path[1][0])
    assert seg == pytest.approx(0.4, rel=1e-4)
    assert ob.duration_s == pytest.approx(path[-1][0] + base["obstacle"].duration_s - 5.5)
    still = grid.case_scenario(base["obstacle"], grid.Case("obstacle", 0, 0.0))
    assert len(still.tree["obstacles"][0]["path"]) == 1 and still.duration_s == pytest.approx(2.5)
    op = grid.case_scenario(base["operator"], grid.Case("operator", 50, 0.1, jitter_ms=5))
    assert op.tree["master"]["move_s"] == pytest.approx(4.0)  # 0.4 m at 0.1 m/s
    assert op.tree["delay"]["slave/state"] == op.tree["delay"]["master/command"] == {"ms": 50, "jitter_ms": 5}
    assert op.duration_s == pytest.approx(base["operator"].duration_s + 2 * (4.0 - 2.0))
    capped = grid.case_scenario(base["obstacle"], grid.Case("obstacle", 0, 0.1), cap_s=5.0)
    assert capped.duration_s == 5.0
    with pytest.raises(ConfigError):
        grid.Case("sideways", 0, 0.1)


def test_quick_preset_still_crosses_the_arm():
    """Every obstacle speed of --quick moves the ball through its whole crossing."""
    base = latency.base_scenarios()["obstacle"]
    for c in grid.cases(grid.PRESETS["quick"], ("obstacle",)):
        sc = grid.case_scenario(base, c)
        assert c.speed > 0 and sc.duration_s > sc.tree["obstacles"][0]["path"][-1][0]


# -- operator-side figures on known signals -----------------------------------------------------
def test_lag_and_error_to_the_current_command_on_a_known_delay():
    t = np.arange(0.0, 6.0, 0.01)  # 100 Hz commands
    x = np.stack([0.6 + 0 * t, -0.2 - 0.2 * (1 - np.cos(np.pi * t / 3)), 0.2 + 0 * t], axis=1)
    ts = np.arange(0.0, 6.0, 0.001)  # the arm at 1 kHz, 123 ms behind
    xs = np.stack([np.interp(ts - 0.123, t, x[:, k]) for k in range(3)], axis=1)
    assert operator_view.best_lag(t, x, ts, xs) == pytest.approx(0.123, abs=1e-3)
    e = operator_view.error_to_command(t, x, ts, xs)
    peak = 0.2 * np.pi / 3  # [m/s]
    assert e.max() == pytest.approx(peak * 0.123, rel=0.1)
    s = operator_view.summary(t, x, ts, xs, t, np.where((t >= 0.3)[:, None], xs[::10], np.nan))
    assert s["lag_s"] == pytest.approx(0.123, abs=1e-3) and s["lag_seen_s"] == pytest.approx(0.123, abs=1e-3)
    assert s["command_travel_m"] == pytest.approx(0.8, rel=1e-3)  # there and back
    assert s["err_seen_max_m"] == pytest.approx(peak * 0.123, rel=0.1)
    assert operator_view.best_lag(t, np.ones((len(t), 3)), ts, xs) is None  # a still command: no lag to find


# -- real runs -----------------------------------------------------------------------------------
def test_a_run_cut_before_the_obstacle_is_near_is_not_exercised(tmp_path):
    """The issue's `--duration` case: a run that ends before the crossing says so."""
    base = latency.base_scenarios()
    rows = latency.sweep(base, [grid.Case("obstacle", 0, 0.4)], tmp_path, cap_s=0.6)
    (r,) = rows
    assert r["verdict"] == grid.NOT_EXERCISED and r["min_distance_m"] > r["d_o_m"] and r["contacts"] == 0
    assert json.loads((tmp_path / "rows.jsonl").read_text())["verdict"] == grid.NOT_EXERCISED
    assert not (tmp_path / "runs" / r["slug"] / "recording.mcap").exists()  # measured, then removed
    md = write_report(rows, tmp_path).read_text()
    assert "| 0.4 | not exercised |" in md and "| 0.4 | 0 | paper | 0.3" in md
    assert (tmp_path / "latency_boundary.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def sweep_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("latency")
    cases = [
        grid.Case("obstacle", 0, 0.4),
        grid.Case("obstacle", 200, 0.4),
        grid.Case("obstacle", 200, 0.4, predict=True),
        grid.Case("operator", 0, 0.4),
        grid.Case("operator", 100, 0.4),
    ]
    return out, latency.sweep(latency.base_scenarios(), cases, out)


@pytest.mark.slow
def test_sweep_finds_the_perception_limit_and_the_delay_aware_slave_moves_it(sweep_rows):
    out, rows = sweep_rows
    base, late, pred = rows[:3]
    assert 199.0 <= late["applied_perception_p50_ms"] <= 201.5  # the injected delay, within a tick
    assert base["verdict"] == grid.OK and base["min_distance_m"] >= 0.10
    # 200 ms late at 0.4 m/s the slave sees the ball 8 cm behind where it is: below d_c
    assert late["verdict"] in (grid.BELOW_D_C, grid.CONTACT) and late["min_distance_m"] < base["min_distance_m"] - 0.02
    assert pred["verdict"] == grid.OK and pred["min_distance_m"] > late["min_distance_m"] + 0.02
    assert 0 < pred["max_shift_m"] <= 0.10 + 1e-12 and pred["predicted_frames"] > 10  # bounded


@pytest.mark.slow
def test_sweep_reports_what_the_operator_sees(sweep_rows, tmp_path):
    out, rows = sweep_rows
    now, late = rows[3:]
    # the delay plus the arm's response, less a hair: between commands the slave carries the
    # target on at the command's own velocity (slave.target_envelope, extrapolate_s)
    assert now["lag_s"] <= 0.015 and 0.095 <= late["lag_s"] <= 0.115
    assert late["lag_seen_s"] == pytest.approx(late["lag_s"] + 0.100, abs=0.012)  # and the feedback delay
    assert late["rtt_p50_ms"] == pytest.approx(200.0, abs=6.0) and now["rtt_p50_ms"] <= 8.0  # ± 5 ms resolution
    # the slave's own error (against the target it got late) is the same with the delay as
    # without: it hides what the operator lives with
    assert abs(late["slave_ee_error_max_m"] - now["slave_ee_error_max_m"]) < 0.001
    assert late["slave_ee_error_max_m"] < 0.2 * late["err_cmd_max_m"] and late["err_cmd_max_m"] > 0.05
    assert late["err_seen_max_m"] > late["err_cmd_max_m"] and late["verdict"] == grid.OFF_COMMAND
    md = write_report(rows, tmp_path, view_speed=0.4).read_text()
    assert "Operator: delay each way" in md and "| 0.4 | 100 | " in md
    assert (tmp_path / "latency_operator.png").stat().st_size > 10_000


@pytest.mark.slow
def test_realtime_run_delays_the_feedback_too(tmp_path):
    """The operator case as processes over Zenoh: the master's slave/state is delayed
    here (common.delay), the command in the slave process; the round trip shows both."""
    sc = grid.case_scenario(latency.base_scenarios()["operator"], grid.Case("operator", 100, 0.4))
    r = latency.run_realtime(sc, grid.Case("operator", 100, 0.4), tmp_path)
    assert r["runtime"] == "real time" and r["rtt_n"] > 100
    # 2 × 100 ms plus the wire and the slave's tick; on a loaded machine the slave runs
    # below 1 kHz (slave_achieved_hz) and its arm lags more, so only lower bounds on that
    assert 195.0 <= r["rtt_p50_ms"] <= 300.0 and r["applied_command_p50_ms"] >= 99.0
    assert r["lag_s"] >= 0.095 and 0.08 <= r["lag_seen_s"] - r["lag_s"] <= 0.2  # the feedback delay on top


def test_cli_refuses_bad_arguments():
    from telerobot.cli.app import main

    with pytest.raises((ConfigError, SystemExit)):
        main(["latency", "--resume"])
    with pytest.raises(SystemExit):
        main(["latency", "--delays", "-5"])


# -- loopback probe: real processes ---------------------------------------------------------------
def test_floor_sleeper_is_a_real_command():
    out = subprocess.run(
        [sys.executable, "-m", "telerobot.analysis.loopback", "floor", "20"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    late = json.loads(out.stdout)
    assert len(late) == 20 and min(late) >= 0.0


@pytest.mark.slow
def test_loopback_probe(tmp_path):
    s = probe_loopback(tmp_path / "probe.mcap", n=500, rate_hz=200.0)
    f = s["floor"]
    print(
        f"loopback one-way latency: p50 {s['p50_ms']:.3f} ms, p99 {s['p99_ms']:.3f} ms, max {s['max_ms']:.3f} ms; "
        f"floor: bare sleeper late p99 {f['p99_ms']:.3f} ms, over 5 ms {100 * f['over_5ms']:.2f} %"
    )
    assert s["n"] == 500
    assert 0.0 < s["p50_ms"] < 1.0  # the tail (p99) depends on the machine's load: reported, not asserted
    assert math.isfinite(s["p99_ms"]) and 0.0 <= s["over_1ms"] <= 1.0
    # the floor process slept to one 1 ms deadline per ms of the probe (2.5 s)
    assert f["n"] == 2500 and f["p50_ms"] >= 0.0 and 0.0 <= f["over_5ms"] <= f["over_1ms"] <= 1.0
    md = write_report([], tmp_path, probe=s).read_text()
    assert f"p99 {s['p99_ms']:.3f} ms" in md and f"p99 {f['p99_ms']:.3f} ms" in md
    assert json.loads((tmp_path / "latency.json").read_text())["loopback_probe"]["n"] == 500


def test_loopback_probe_with_a_busy_receiver_restores_the_switch_interval(tmp_path):
    old = sys.getswitchinterval()
    s = probe_loopback(tmp_path / "busy.mcap", n=100, rate_hz=200.0, floor=False, busy_us=300.0, switch_interval_ms=5.0)
    assert s["n"] == 100 and s["busy_us"] == 300.0 and s["switch_interval_ms"] == 5.0 and "floor" not in s
    assert sys.getswitchinterval() <= old  # set back (open_bus may only have shortened it)


def test_builtin_latency_scenarios_exist():
    names = scenarios.builtin_names()
    assert grid.OBSTACLE_SCENARIO in names and grid.OPERATOR_SCENARIO in names


def test_master_cli_delays_what_the_master_receives():
    """`telerobot master --delay slave/state=...` (and the scenario's [delay] with
    --scenario): only the master's own subscriptions are delayed there."""
    import argparse

    from master.config import MasterConfig
    from master.node import MasterNode
    from telerobot.cli.master import _received_delays

    node = MasterNode(MasterConfig(input="hold"))
    sets = ['delay."slave/state"={ms=30}', 'delay."master/command"={ms=70}']
    args = argparse.Namespace(scenario="operator_motion", overrides=sets, delay=[])
    links, seed = _received_delays(node, args)
    assert set(links) == {"slave/state"} and links["slave/state"].ms == 30 and seed == 0
    args.delay = ["slave/state=80,5"]
    assert _received_delays(node, args)[0]["slave/state"].jitter_ms == 5
    args.scenario, args.delay = None, ["slave/state=oops"]
    with pytest.raises(ConfigError):
        _received_delays(node, args)
