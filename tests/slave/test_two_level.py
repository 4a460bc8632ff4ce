"""TwoLevelController's watchdog hold: x_d frozen while holding, a bounded catch-up after."""
from __future__ import annotations

import numpy as np

from common.messages import MasterCommand
from common.robot_model import NATURAL_POSTURE
from slave.config import ControllerConfig
from slave.two_level import TwoLevelController

DT = 1e-3  # [s]
V = np.array([0.0, -0.05, 0.0])  # [m/s] the operator's target velocity


def test_hold_freezes_x_d_and_resume_catches_up_at_the_set_speed():
    cfg = ControllerConfig(avoidance=False, restoration=False, resume_speed_m_s=0.1)
    c = TwoLevelController(cfg, NATURAL_POSTURE.copy(), dt=DT)
    x0 = c.x_e.copy()
    q, dq = NATURAL_POSTURE.copy(), np.zeros(7)
    xs, holding_at = [], []
    for k in range(1500):  # 0.3 s follow, 0.5 s hold (commands keep coming), 0.7 s after
        t = k * DT
        hold = 300 <= k < 800
        cmd = MasterCommand(x_d=x0 + V * t, xdot_d=V)
        c.step(t, q, dq, cmd, None, holding=hold)
        xs.append(c.x_d.copy())
        holding_at.append(hold)
    xs = np.array(xs)
    held = xs[300:800]
    assert np.ptp(held, axis=0).max() == 0.0  # frozen at the last target before the hold
    np.testing.assert_allclose(held[0], x0 + V * 0.299, atol=1e-12)
    steps = np.linalg.norm(np.diff(xs[799:], axis=0), axis=1)
    # per tick: the target's own motion plus at most resume_speed · dt (1e-12 m rounding)
    assert steps.max() <= (np.linalg.norm(V) + 0.1) * DT + 1e-12
    # the gap at resume is 0.5 s × 0.05 m/s = 25 mm; closed at 0.1 m/s in 0.25 s
    live = x0 + V * (np.arange(1500) * DT)[:, None]
    gap = np.linalg.norm(xs - live, axis=1)
    assert 0.024 < gap[800] < 0.026
    assert gap[800 + 230] > 1e-3 and gap[800 + 260] < 1e-12  # caught up, then follows exactly


def test_without_a_hold_x_d_is_the_command():
    c = TwoLevelController(ControllerConfig(avoidance=False, restoration=False), NATURAL_POSTURE.copy(), dt=DT)
    x0 = c.x_e.copy()
    for k in range(50):
        cmd = MasterCommand(x_d=x0 + V * k * DT, xdot_d=V)
        c.step(k * DT, NATURAL_POSTURE.copy(), np.zeros(7), cmd, None)
        np.testing.assert_array_equal(c.x_d, cmd.x_d)
