"""The slave's workloads of `telerobot bench`: the scaling rows are there, shaped like the
others, and the slave in them sees its obstacles (no timing is asserted)."""

import math

from telerobot.analysis.bench import SCALING, SLAVE_SCALING_OBSTACLES, slave_scaling


def test_slave_scaling_rows_have_every_obstacle_count_and_fresh_perception():
    assert "slave" in SCALING
    rows = slave_scaling(ticks=30, warmup=170)  # past the 0.15 s perception timeout
    assert [r["obstacles"] for r in rows] == list(SLAVE_SCALING_OBSTACLES) == [1, 4, 16]
    for r in rows:
        assert r["component"] == "slave"
        assert all(
            math.isfinite(r[k]) and r[k] > 0 for k in ("slave_tick_us", "slave_tick_p99_us", "slave_tick_mean_us")
        )
        assert r["slave_tick_p99_us"] >= r["slave_tick_us"]
        # its own perception/collision came back at 30 Hz: the watchdog never held
        assert r["holds"] == 0


def test_the_demo_tick_sees_its_ball_and_encodes_what_it_publishes():
    """slave_tick_demo_us ticks the README demo's scenario from 7 s on: by then its ball is
    in the arm's way and the avoidance blend is on, with the collision points fed back."""
    from common import scenario
    from slave.node import SlaveNode
    from telerobot.analysis.bench import _slave_ticker, bench_slave_tick

    node = SlaveNode.from_scenario(scenario.load("demo", ["perception.source=truth"]))
    tick = _slave_ticker(node, feedback=True, encode=True)
    for _ in range(7000):
        tick()
    assert node.holds == 0  # its own perception/collision kept the watchdog quiet
    assert node.controller.d < 0.3 and node.controller.alpha > 0.0, (node.controller.d, node.controller.alpha)
    r = bench_slave_tick(repeats=20, demo_from_s=0.5)
    for k in ("slave_tick_us", "slave_tick_obstacle_us", "slave_tick_demo_us"):
        assert math.isfinite(r[k]) and r[k] > 0, k
