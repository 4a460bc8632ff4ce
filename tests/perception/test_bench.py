"""The perception bench workload: keys, and the frame budget (<= 10 ms median, QVGA)."""
from perception.bench import bench


def test_bench_reports_medians_within_budget():
    out = bench(frames=30, warmup=5)
    assert set(out) == {"perception_frame_ms", "depth_synth_ms"}
    assert 0.0 < out["perception_frame_ms"] <= 10.0, out  # measured ~4.4 ms on the 2-core dev box
    assert 0.0 < out["depth_synth_ms"] < 200.0, out
