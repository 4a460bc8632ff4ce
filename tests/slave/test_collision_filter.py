"""The 30 Hz -> 1 kHz collision filter: continuous, never later than the raw data when an
obstacle comes closer, slow to let go."""
import numpy as np

from common.messages import NO_OBSTACLE_DISTANCE_M, ArmCollision
from slave.collision_filter import CollisionFilter, CollisionFilterParams

DT = 1e-3


def _arm(d, x=0.0):
    return ArmCollision(p_cr=np.array([x, 0.0, 0.0]), p_co=np.array([x, d, 0.0]), d=d, links_above=3, obstacle=True)


def test_decreases_pass_at_once_increases_are_released_slowly():
    f = CollisionFilter(CollisionFilterParams(tau_s=0.04, release_speed=1.0))
    assert f.step(DT, None) is None
    assert f.step(DT, _arm(0.3)).d == 0.3
    assert f.step(DT, _arm(0.2)).d == 0.2  # closer: immediately
    out = [f.step(DT, _arm(0.3)).d for _ in range(100)]  # farther: at most 1 m/s
    assert np.allclose(out[:99], 0.2 + DT * np.arange(1, 100)) and out[-1] == 0.3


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
