"""The paper's experiments A-D and the shoulder case, run for real in-process (MuJoCo,
both controller levels, the bus, MCAP), checked against what the issues require.

Each run is cached per module so a comparison and its baseline are computed once.
"""

from __future__ import annotations

import functools
import math
import tempfile

import pytest

from common import scenario
from telerobot.analysis.results import finish_run
from telerobot.runtime.inproc import InProcessRuntime

D_C = 0.10  # [m] controller.kinematic.d_c default
_OUT = tempfile.TemporaryDirectory(prefix="tr-scenarios-")  # removed at exit: ~10 MB of MCAP a run


@functools.cache
def run(name: str, *overrides: str) -> dict:
    out = tempfile.mkdtemp(prefix=f"{name}-", dir=_OUT.name)
    sc = scenario.load(name, list(overrides))
    return finish_run(InProcessRuntime(sc).run(out), figures=False)


def _num(v) -> float:
    return math.inf if v == "inf" else float(v)


@pytest.mark.slow
def test_A_learning_reduces_the_error_cycle_by_cycle():
    on = run("neural_learning")
    off = run("neural_learning", "controller.neural=false")
    r_on, r_off = on["cycle_rms_rad"], off["cycle_rms_rad"]
    assert len(r_on) >= 8
    assert all(b < a for a, b in zip(r_on, r_on[1:])), r_on  # falls cycle by cycle
    assert r_on[-1] <= 0.3 * r_off[-1], (r_on[-1], r_off[-1])
    assert on["envelope_violations"] == 0


@pytest.mark.slow
def test_A_float32_weights_track_like_float64():
    """The float32 weight store (the default, for speed) against float64 in the same
    closed loop: two cycles of A; the cycle RMS agree to 1e-4 relative (measured ~2e-7
    over the full ten cycles)."""
    short = ("duration_s=6.0",)
    f32 = run("neural_learning", *short)
    f64 = run("neural_learning", *short, "controller.dynamic.nn_precision=float64")
    a, b = f32["cycle_rms_rad"], f64["cycle_rms_rad"]
    assert len(a) == len(b) >= 2
    assert all(abs(x - y) <= 1e-4 * y for x, y in zip(a, b)), (a, b)


@pytest.mark.slow
@pytest.mark.parametrize("payload, period", [(0.0, 2.0), (2.0, 2.0), (2.0, 4.0), (0.7, 3.1)])
def test_A_guarantee_holds_for_other_payloads_and_periods(payload, period):
    m = run(
        "neural_learning",
        f"sim.payload_kg={payload}",
        f"master.period_s={period}",
        f"metrics.period_s={period}",
        f"duration_s={1.0 + 3 * period}",
    )
    assert m["envelope_violations"] == 0 and m["envelope_ratio_max"] < 1.0
    assert m["contacts"] == 0


QUICK_A = "duration_s=11.2"  # [s] 1 s approach + 4 cycles (+ 0.2 s: the last one ends inside the run at any rate)


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [500.0, 2000.0])
def test_A_learns_at_other_slave_rates(rate_hz):
    """The controller integrates with the slave's tick (1 / slave.rate_hz): at 500 Hz and
    2 kHz the networks learn as at 1 kHz. With dt fixed at 1 ms, A at 500 Hz ended its
    last cycle at 25.5 mrad RMS against about 1 mrad at 1 kHz."""
    at_1k = run("neural_learning", QUICK_A)["cycle_rms_rad"]
    m = run("neural_learning", QUICK_A, f"slave.rate_hz={rate_hz}")
    r = m["cycle_rms_rad"]
    assert len(r) >= 4
    assert all(b < a for a, b in zip(r, r[1:])), r  # falls cycle by cycle
    assert r[-1] <= 1.5 * at_1k[-1], (r, at_1k)
    assert m["envelope_violations"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [500.0, 2000.0])
def test_C_avoids_at_other_slave_rates(rate_hz):
    m = run("collision_avoidance", "perception.source=truth", f"slave.rate_hz={rate_hz}")
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C
    assert m["waypoints_reached"]


@pytest.mark.slow
def test_B_transformation_bounds_the_transient():
    on = run("tracking")
    off = run("tracking", "controller.error_transform=false")
    assert on["envelope_violations"] == 0
    # the transformation's extra gain (2 k1 rho eta + rho_dot/rho e) settles the start
    # transient faster (0.29 vs 0.60 s when measured); with k2 damping that faster loop
    # (zeta >= 0.91) it swings no further past zero than the overdamped baseline (2e-7 and
    # 0 rad when measured; 1e-4 rad is the experiments table's resolution for overshoot)
    assert _num(on["settling_time_s"]) < _num(off["settling_time_s"])
    assert on["overshoot_rad"] <= off["overshoot_rad"] + 1e-4
    # and along the line the transformed loop lags less (0.27 vs 0.77 mrad when measured)
    assert on["tracking_error_max_rad"] < 0.7 * off["tracking_error_max_rad"]


@pytest.mark.slow
def test_B_without_networks_the_transformation_is_the_guarantee():
    # an unknown 1.3 kg payload and no learning: the plain loop leaves rho(t), the
    # transformed one stays inside it, with less overshoot and a finite settling time
    on = run("tracking", "sim.payload_kg=1.3", "controller.neural=false")
    off = run("tracking", "sim.payload_kg=1.3", "controller.neural=false", "controller.error_transform=false")
    assert on["envelope_violations"] == 0 and off["envelope_violations"] > 0
    assert on["overshoot_rad"] < off["overshoot_rad"]
    assert _num(on["settling_time_s"]) < _num(off["settling_time_s"])


@pytest.mark.slow
def test_C_avoidance_with_ground_truth():
    on = run("collision_avoidance", "perception.source=truth")
    off = run("collision_avoidance", "perception.source=truth", "controller.avoidance=false")
    assert on["contacts"] == 0
    assert on["min_distance_m"] >= D_C
    assert on["waypoints_reached"] and len(on["waypoint_errors_m"]) >= 3
    assert off["contacts"] > 0  # so the comparison means something


@pytest.mark.slow
def test_C_avoidance_with_perception():
    m = run("collision_avoidance")  # perception.source = "kinect", the default
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C - 0.02
    assert m["waypoints_reached"]


@pytest.mark.slow
@pytest.mark.parametrize("source", ["truth", "kinect"])
def test_D_restoration(source):
    m = run("restoration", f"perception.source={source}")
    assert m["contacts"] == 0
    assert m["ee_deviation_max_m"] <= 0.01
    assert _num(m["restore_time_s"]) <= 5.0


TWO_BALLS = """
name = "two_balls"
description = "held EE; one ball comes to the elbow from the outside, one down onto the forearm, both near at once"
duration_s = 10.0
[master]
input = "hold"
[[obstacles]]
name = "ball"
shape = "sphere"
size = [0.06]
path = [[0.0, 0.32, -0.95, 0.69], [2.0, 0.32, -0.95, 0.69], [5.5, 0.32, -0.60, 0.69],
        [7.0, 0.32, -0.60, 0.69], [9.0, 0.32, -1.10, 0.69]]
[[obstacles]]
name = "ball2"
shape = "sphere"
size = [0.05]
path = [[0.0, 0.50, -0.20, 1.05], [2.0, 0.50, -0.20, 1.05], [5.5, 0.50, -0.20, 0.80],
        [7.0, 0.50, -0.20, 0.80], [9.0, 0.50, -0.20, 1.10]]
[controller]
avoidance = true
restoration = true
[perception]
source = "truth"
"""


@pytest.mark.slow
def test_two_obstacles_at_two_links_are_both_avoided(tmp_path):
    # with only the single closest pair the reported link hopped between the balls:
    # 225 envelope violations, min distance 0.089 m, EE 36.5 mm (truth) before per-link points
    path = tmp_path / "two_balls.toml"
    path.write_text(TWO_BALLS)
    m = run(str(path))
    assert m["contacts"] == 0
    assert m["envelope_violations"] == 0
    assert m["min_distance_m"] >= D_C
    assert m["ee_deviation_max_m"] <= 0.01


@pytest.mark.slow
def test_shoulder_obstacle_is_avoided():
    m = run("shoulder", "perception.source=truth")
    off = run("shoulder", "perception.source=truth", "controller.avoidance=false")
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C
    assert off["contacts"] > 0  # the obstacle really is in the upper arm's way
