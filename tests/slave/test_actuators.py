"""Series-elastic Baxter (sim.actuators = "sea"): the spring, its resonance, the torque
loop, and the sim's link-side view. Real MuJoCo throughout; tolerances at each assertion."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError
from common.robot_model import EFFORT_LIMITS, NATURAL_POSTURE
from slave.actuators import ROTOR_SUFFIX, SeaParams, TorqueLoop, add_sea, natural_frequency_hz
from slave.sim import BaxterSim, SimConfig

DT = 1e-3  # [s]


def _one_joint(i_link: float, k: float, b: float, d: float = 0.0, limit: float = 100.0):
    """A single link of inertia i_link [kg m^2] about its hinge, series-elastic, no gravity."""
    spec = mujoco.MjSpec()
    spec.option.timestep = DT
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    link = spec.worldbody.add_body(name="link")
    link.explicitinertial = True
    link.mass = 1.0
    link.inertia = [i_link] * 3
    link.add_joint(name="j", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0])
    add_sea(spec, "j", limit, k, b, d)
    m = spec.compile()
    return m, mujoco.MjData(m)


def _frequency_hz(x: np.ndarray, dt: float = DT) -> float:
    """Mean frequency of x from its upward zero crossings (linearly interpolated)."""
    s = np.sign(x)
    idx = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    frac = -x[idx] / (x[idx + 1] - x[idx])
    times = (idx + frac) * dt
    return 1.0 / float(np.diff(times).mean())


@pytest.mark.parametrize("k, b, i_link", [(250.0, 0.01, 0.05), (800.0, 0.1, 0.7), (800.0, 0.1, 1e6)])
def test_natural_frequency_matches_k_and_the_inertias(k, b, i_link):
    m, d = _one_joint(i_link, k, b)
    rotor = m.joint("j" + ROTOR_SUFFIX).qposadr[0]
    d.qpos[rotor] = 0.01  # [rad] deflect the spring, release
    x = []
    for _ in range(3000):
        mujoco.mj_step(m, d)
        x.append(d.qpos[rotor] - d.qpos[0])
    f = _frequency_hz(np.asarray(x))
    expected = float(natural_frequency_hz(k, b, i_link))
    # semi-implicit Euler at 1 ms: the frequency error is O((w dt)^2) ~ 0.3 % at 25 Hz
    assert f == pytest.approx(expected, rel=5e-3), (f, expected)


def test_spring_torque_is_k_times_the_deflection_and_carries_gravity_at_rest():
    sim = BaxterSim(SimConfig(actuators="sea"))
    for _ in range(500):
        sim.step(np.zeros(7))
    m, d = sim._model, sim._data  # white-box: MuJoCo's own spring force on the links
    assert np.abs(sim.dq).max() < 1e-9  # [rad/s] at rest
    k = np.asarray(SeaParams().stiffness)
    tau_s = k * (sim.motor_q - sim.q)
    np.testing.assert_allclose(sim.spring_torque, tau_s, rtol=0, atol=1e-12)
    # MuJoCo's tendon spring on the link DOFs: +k (th_m - th) (damping adds nothing at rest)
    np.testing.assert_allclose(d.qfrc_spring[:7], tau_s, rtol=1e-9, atol=1e-9)
    # statics: the springs carry the nominal arm's gravity, which the motors supply
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(tau_s, d.qfrc_gravcomp[:7], rtol=1e-6, atol=1e-6)
    assert np.abs(tau_s).max() > 5.0  # [N m] a real load, not a trivially zero torque


def test_constant_command_is_reached_through_the_spring():
    """The torque loop drives the measured spring torque to the command (link held by a
    very large inertia): within 2 % after 0.1 s, never past 1.3x the step on the way."""
    p = SeaParams()
    k, b = p.stiffness[6], p.motor_inertia[6]
    m, d = _one_joint(1e6, k, b, float(p.damping[6]), limit=15.0)
    loop = TorqueLoop(p, [15.0], joints=slice(6, 7))
    rotor = m.joint("j" + ROTOR_SUFFIX).qposadr[0]
    cmd = np.array([5.0])  # [N m]
    seen = []
    for _ in range(100):
        th_m, dth_m = d.qpos[rotor : rotor + 1], d.qvel[rotor : rotor + 1]
        u, _ = loop.command(cmd, np.zeros(1), th_m, d.qpos[:1], dth_m, d.qvel[:1])
        d.ctrl[:] = u
        mujoco.mj_step(m, d)
        seen.append(float(loop.spring_torque(d.qpos[rotor], d.qpos[0])[0]))
    assert seen[-1] == pytest.approx(5.0, rel=0.02)
    assert max(seen) < 1.3 * 5.0


def test_the_sim_reports_the_link_side_and_holds_still():
    rigid = BaxterSim(SimConfig())
    sea = BaxterSim(SimConfig(actuators="sea"))
    assert sea.q.shape == sea.dq.shape == (7,) and sea._model.nq == 14  # arm, then the rotors
    np.testing.assert_array_equal(sea.q, rigid.q)
    ws = sea.world_state()
    assert len(ws["q_right"]) == 7 and ws["q_right"] == sea.q.tolist()
    np.testing.assert_allclose(sea.joint_points(), rigid.joint_points(), atol=1e-12)
    for _ in range(1000):  # 1 s at zero command: gravity compensated through the springs
        assert sea.step(np.zeros(7)) is False
    assert np.abs(sea.q - NATURAL_POSTURE).max() < 1e-9  # [rad]
    with pytest.raises(ValueError):
        sea.step(np.full(7, np.nan))


def test_the_links_get_the_command_plus_gravity_while_the_arm_moves():
    """0.5 s of a small constant torque from rest: after the first 50 ms the springs give
    the links the command plus the nominal gravity to within 0.25 N m, 0.5 % of the large
    joints' limit (a P-D torque loop lags a gravity load changing at g' by about
    K_d g'/(1 + K_p): 0.074 s x ~10 N m/s / 5 on S1), and the arm moves as the rigid one
    does to within 20 %."""
    tau = np.array([1.0, -1.0, 0.5, 0.5, 0.2, -0.2, 0.1])  # [N m]
    ends, worst = [], 0.0
    for act in ("rigid", "sea"):
        s = BaxterSim(SimConfig(actuators=act))
        for k in range(500):
            s.step(tau)
            if act == "sea" and k >= 50:  # after the torque loop's step response (32-56 Hz)
                mujoco.mj_forward(s._model, s._data)
                worst = max(worst, float(np.abs(s.spring_torque - tau - s._data.qfrc_gravcomp[:7]).max()))
        ends.append(s.q - NATURAL_POSTURE)
    rigid, sea = ends
    assert np.abs(rigid).max() > 0.05  # [rad] it did move
    assert 1e-4 < worst < 0.25, worst  # [N m]: the spring is there, and the loop holds the torque
    assert np.abs(sea - rigid).max() < 0.2 * np.abs(rigid).max()


def test_the_motor_saturates_at_the_effort_limit():
    s = BaxterSim(SimConfig(actuators="sea"))
    assert not s.motor_saturated
    # the command is within the limits (not "saturated"), but the torque loop's answer to the
    # step asks for more than the motors have: clipped inside the joints
    assert s.step(EFFORT_LIMITS * 0.99) is False and s.motor_saturated
    assert (np.abs(s.motor_torque) <= EFFORT_LIMITS).all()
    assert np.abs(s.motor_torque).max() == pytest.approx(EFFORT_LIMITS[np.argmax(np.abs(s.motor_torque))])


@pytest.mark.parametrize(
    "kw",
    [
        dict(actuators="hydraulic"),
        dict(actuators="sea", sea={"stiffness": -1.0}),
        dict(actuators="sea", sea={"stiffness": (1.0, 2.0)}),
        dict(actuators="sea", sea={"springs": 3}),
        dict(actuators="sea", sea={"torque_kp": math.nan}),
    ],
)
def test_bad_actuator_config_is_a_config_error(kw):
    with pytest.raises(ConfigError):
        SimConfig(**kw)


@pytest.mark.slow
def test_scenario_key_selects_the_plant():
    from common import scenario
    from slave.node import SlaveNode

    node = SlaveNode.from_scenario(scenario.load("tracking", ["sim.actuators=sea", "sim.sea.torque_kp=3.0"]))
    assert node.sim.actuators == "sea" and node.sim._loop.kp == 3.0
    with pytest.raises(ConfigError, match="sim.actuators"):
        SlaveNode.from_scenario(scenario.load("tracking", ["sim.actuators=soft"]))
