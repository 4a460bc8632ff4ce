"""The 30 Hz -> 1 kHz collision filter: continuous, at most one frame later than the raw
data when an obstacle comes closer (a single too-close frame is an outlier), slow to let go."""
import numpy as np

from common.messages import NO_OBSTACLE_DISTANCE_M, ArmCollision
from slave.collision_filter import CollisionFilter, CollisionFilterParams

DT = 1e-3


def _arm(d, x=0.0):
    return ArmCollision(p_cr=np.array([x, 0.0, 0.0]), p_co=np.array([x, d, 0.0]), d=d, links_above=3, obstacle=True)


def test_decreases_pass_on_the_second_frame_increases_are_released_slowly():
    f = CollisionFilter(CollisionFilterParams(tau_s=0.04, release_speed=1.0))
    assert f.step(DT, None) is None
    assert f.step(DT, _arm(0.3)).d == 0.3  # a new obstacle: at once
    assert f.step(DT, _arm(0.2)).d == 0.3  # one frame closer: not yet (could be an outlier)
    assert f.step(DT, _arm(0.2)).d == 0.2  # the second frame in a row: at once
    out = [f.step(DT, _arm(0.3)).d for _ in range(100)]  # farther: at most 1 m/s
    assert np.allclose(out[:99], 0.2 + DT * np.arange(1, 100)) and out[-1] == 0.3


def test_single_outlier_frames_and_alternating_noise_are_not_followed():
    """Kinect-like d: 0.18 m ± 0.04 m alternating frame to frame, with one frame at 0.07 m
    (seen in a box's side approach): the filter follows the median, never the outlier."""
    f = CollisionFilter(CollisionFilterParams(tau_s=0.04, release_speed=1.0, median_frames=5))
    frames = [0.18, 0.14, 0.22, 0.14, 0.22, 0.07, 0.22, 0.14, 0.22, 0.14]
    out = []
    for d in frames:
        fr = _arm(d)
        out += [f.step(DT, fr).d for _ in range(33)]  # one 30 Hz frame is 33 ticks
    assert min(out) >= 0.14 - 1e-12  # the 0.07 m frame never shows
    assert min(out[5 * 33:]) >= 0.14 - 1e-12 and max(out[6 * 33:]) <= 0.22 + 1e-12
    # a real approach, frame after frame 1 cm closer, is followed one frame late
    g = CollisionFilter(CollisionFilterParams(median_frames=5))
    seen = [g.step(DT, _arm(0.30 - 0.01 * k)).d for k in range(8)]
    assert seen[0] == 0.30 and np.allclose(seen[1:], 0.30 - 0.01 * np.arange(0, 7))


def test_points_move_continuously_and_no_obstacle_fades_out():
    f = CollisionFilter(CollisionFilterParams(tau_s=0.04, release_speed=1.0))
    f.step(DT, _arm(0.2, x=0.0))
    steps = [f.step(DT, _arm(0.2, x=0.1)).p_cr[0] for _ in range(200)]
    assert max(np.diff([0.0, *steps])) < 0.1 * DT / 0.04 * 1.01  # no jump: bounded by the lag
    assert abs(steps[-1] - 0.1) < 0.1 * np.exp(-200 * DT / 0.04) + 1e-9
    d = [f.step(DT, None) for _ in range(1000)]
    assert d[0] is not None and d[0].d < 0.25  # still avoiding right after the obstacle vanished
    assert d[49] is not None and abs(d[49].d - 0.25) < 1e-9  # past d_o = 0.25 m after 50 ms
    assert d[-1] is None and NO_OBSTACLE_DISTANCE_M > 1.0
    assert f.step(DT, _arm(0.5)).d == 0.5  # a new obstacle is taken at once
