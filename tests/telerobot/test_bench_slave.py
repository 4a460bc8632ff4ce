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
