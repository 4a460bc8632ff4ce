"""The perception bench workload reports its two medians (the 10 ms budget is measured by
`telerobot bench`, not asserted here: the machine is shared and timing tests are noisy)."""

import math

import pytest

from perception.bench import bench

KEYS = {"perception_frame_ms", "depth_synth_ms", "depth_synth_node_ms", "depth_synth_reference_ms"}


@pytest.mark.slow
def test_bench_reports_positive_medians():
    out = bench(frames=10, warmup=2)
    assert set(out) == KEYS
    assert all(math.isfinite(v) and v > 0.0 for v in out.values()), out


def test_bench_runs_the_big_obstacle_scenes():
    from perception.bench import SCENES

    assert {"ball", "box_0.5m", "table_2x1m"} <= set(SCENES)
    out = bench(frames=2, warmup=1, scene="table_2x1m", reference=False)
    assert set(out) == KEYS - {"depth_synth_reference_ms"} and out["perception_frame_ms"] > 0.0


def test_scaling_rows_cover_the_obstacles_and_resolutions():
    """The scaling table (telerobot bench --scaling): one row per 1, 4, 16 obstacles x
    QVGA, VGA, each with positive synthesis and pipeline medians that add to total_ms,
    and its counted work: VGA casts 4x the rays of QVGA (at least 4x the ray tests),
    more obstacles more tests, completion within its budget."""
    from perception.bench import scaling
    from perception.completion.completer import CompletionConfig

    rows = scaling(frames=2, warmup=1)
    assert [(r["obstacles"], r["depth"].split()[0]) for r in rows] == [
        (n, res) for res in ("QVGA", "VGA") for n in (1, 4, 16)
    ]
    for r in rows:
        assert r["component"] == "perception" and r["depth_synth_ms"] > 0 and r["perception_frame_ms"] > 0
        assert math.isclose(r["total_ms"], r["depth_synth_ms"] + r["perception_frame_ms"])
    for q, v in zip(rows[:3], rows[3:], strict=True):
        assert v["ray_tests"] >= 4 * 160 * 120 and v["ray_tests"] > 3.5 * q["ray_tests"]
    assert rows[0]["ray_tests"] < rows[1]["ray_tests"] < rows[2]["ray_tests"]
    assert all(0 < r["completed"] <= min(r["components"], CompletionConfig().max_completed) for r in rows)
