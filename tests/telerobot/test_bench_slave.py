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


def test_tick_floor_ratio_holds_while_the_host_speed_moves(monkeypatch):
    """The ratio is taken per block, tick against the floor timed right after it: on a fake
    clock where the tick costs twice the floor and the host runs 4x slower every other
    block, it is exactly 2, where the ratio of the overall medians would not be."""
    import types

    from telerobot.analysis import bench

    clock = {"t": 0.0, "ticks": 0, "floors": 0}
    per_block = 50  # -> 10 floor repetitions per block
    monkeypatch.setattr(bench, "time", types.SimpleNamespace(perf_counter=lambda: clock["t"]))

    def speed() -> float:  # the host's speed moves between blocks
        return 4.0 if (clock["floors"] // 10) % 2 else 1.0

    def tick() -> None:
        s = speed()
        clock["ticks"] += 1
        clock["t"] += 2.0 * s

    def floor() -> None:
        clock["t"] += 1.0 * speed()
        clock["floors"] += 1

    tick_us, floor_us, ratio = bench._interleaved_us(tick, floor, blocks=4, per_block=per_block)
    assert ratio == 2.0
    assert tick_us == 5e6 and floor_us == 2.5e6  # medians over both speeds: (2+8)/2, (1+4)/2 [s -> us]
    assert clock["ticks"] == 4 * (20 + per_block)  # 20 re-warm ticks per block, not timed


def test_slave_bench_reports_the_tick_its_floor_and_their_ratio():
    from telerobot.analysis.bench import bench_slave_tick

    r = bench_slave_tick(repeats=40, blocks=2)
    for k in ("slave_tick_us", "memory_floor_slave_us", "slave_tick_floor_ratio", "slave_tick_obstacle_us"):
        assert math.isfinite(r[k]) and r[k] > 0, k
