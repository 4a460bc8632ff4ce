"""The paper's controller (Fig. 1): kinematic level -> (θ_d, θ̇_d) -> dynamic level -> τ
(docs/ARCHITECTURE.md, Kinematic level and Dynamic level).

The operator's command first passes the slave's own target envelope
(``slave.target_envelope``): x_d stays inside the arm's box, at most ``speed_max`` fast
and ``accel_max`` abrupt, carried on between the master's 100 Hz commands, braked to a
stop while the watchdog holds (the hold may be for stale perception: moving blind is what
it prevents) or the operator's enable is off, and brought to a live target that is far
away (at start, after a hold, a jump of more than ``target_jump_m``: a stalled slave
catching up its ticks while the operator went on in wall time made x_d step 25 mm,
torque saturation, 12 envelope violations in a demo on a loaded host) at
``resume_speed_m_s`` on top of the target's own velocity. The kinematic level turns x_d,
ẋ_d and the collision points into a joint reference (21); the dynamic level tracks it
with the RBF networks and the prescribed performance transformation (36).

Every integrator (θ_d, the collision filter, the learning law (46), the envelope) steps
by ``dt``, the slave's tick 1 / slave.rate_hz: there is no default.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from common.config import from_dict
from common.errors import ConfigError
from common.kinematics import ArmKinematics
from common.messages import NO_OBSTACLE_DISTANCE_M, CollisionInfo, Learning, MasterCommand
from common.robot_model import RIGHT_ARM_JOINTS
from slave.collision_filter import CollisionFilter
from slave.config import ControllerConfig
from slave.dynamic_controller import DynamicController, DynamicParams, NonFiniteTorqueError
from slave.fk_kernel import ArmFK
from slave.kinematic import KinematicController, kinematic_params
from slave.target_envelope import TargetEnvelope

log = logging.getLogger(__name__)


class TwoLevelController:
    """Kinematic + dynamic level for the right arm; sees only q, dq and the messages."""

    def __init__(self, cfg: ControllerConfig, q0: np.ndarray, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0.0 < dt <= 0.01):
            raise ConfigError(f"controller dt must be the slave's tick in (0, 0.01] s, got {dt!r}")
        self.cfg = cfg
        self.dt = float(dt)
        dyn = dict(cfg.dynamic)
        dyn.setdefault("neural", cfg.neural)
        dyn.setdefault("error_transform", cfg.error_transform)
        self.dynamic = DynamicController(
            from_dict(DynamicParams, dyn, "controller.dynamic"), joint_names=RIGHT_ARM_JOINTS
        )
        self.kin = ArmKinematics("right")
        self._fk = ArmFK(self.kin)  # x_e of the measured arm: compiled, not Pinocchio
        self.kinematic = KinematicController(
            kinematic_params(cfg.kinematic),
            self.kin,
            np.array(q0, float),
            avoidance=cfg.avoidance,
            restoration=cfg.restoration,
        )
        self.q_d = np.array(q0, float)
        self.dq_d = np.zeros(7)
        self._x_e = self.kin.ee_position(self.q_d)
        self._q_meas: np.ndarray | None = None  # the q of the last step, whose x_e is not computed yet
        self._q_last = self.q_d  # the q of the last step (e_theta, when the dynamic level has none)
        self._e_from_dynamic = False
        self.x_d = self._x_e.copy()
        self.xdot_d = np.zeros(3)
        self.envelope = TargetEnvelope(cfg.envelope, self.x_d, cfg.resume_speed_m_s, cfg.target_jump_m)
        self._cmd_seen: MasterCommand | None = None
        self._started = False  # the envelope starts from the first measured e(0), see step()
        self.collision_filter = CollisionFilter()
        self.nn_failures = 0

    # read-only views for slave/state
    @property
    def rho(self) -> np.ndarray:
        r = self.dynamic.diag.rho
        return r if len(r) else np.zeros(7)

    @property
    def rho_paper(self) -> np.ndarray:
        """The paper's rho(t) (28); ``rho`` is the declared envelope (relaxed under saturation)."""
        r = self.dynamic.diag.rho_paper
        return r if len(r) else np.zeros(7)

    def relax_events(self) -> list:
        return self.dynamic.relax_events()

    @property
    def e_theta(self) -> np.ndarray:
        """θ − θ_d of the last step [rad]: the dynamic level's own (the same subtraction),
        or computed here when that step did not finish (a diverged network)."""
        if self._e_from_dynamic:
            return self.dynamic.diag.e_theta
        return self._q_last - self.q_d

    @property
    def x_e(self) -> np.ndarray:
        """The measured arm's end effector [m] at the last step's q (at the start, θ_d's):
        computed when read, so ticks that publish no slave/state skip it."""
        if self._q_meas is not None:
            self._x_e, self._q_meas = self._fk.ee_position(self._q_meas), None
        return self._x_e

    @property
    def q_p(self) -> np.ndarray:
        return self.kinematic.q_p

    @property
    def alpha(self) -> float:
        return float(self.kinematic.alpha)

    @property
    def saturated(self) -> bool:
        """The dynamic level clipped a torque at its effort limit this tick."""
        return bool(self.dynamic.diag.saturated)

    @property
    def d(self) -> float:
        return float(min(self.kinematic.d, NO_OBSTACLE_DISTANCE_M))

    @property
    def mode(self) -> str:
        """follow / resume / hold / disabled (the envelope's, see slave.target_envelope)."""
        return self.envelope.mode

    @property
    def clamp_counts(self) -> dict[str, int]:
        return self.envelope.counts

    @property
    def last_clamp(self) -> str:
        return self.envelope.last_clamp

    def step(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        cmd: MasterCommand | None,
        col: CollisionInfo | None,
        holding: bool = False,
    ) -> np.ndarray:
        if cmd is not None and cmd is not self._cmd_seen:
            self._cmd_seen = cmd
            self.envelope.command(t, cmd)
        self.x_d, self.xdot_d = self.envelope.step(t, self.dt, holding)
        if not self._started:
            # branches of (26)-(27) and rho0 follow the sign and size of e(0) = q(0) - theta_d(0)
            self.dynamic.reset(t, q, self.q_d)
            self._started = True
        arm = self.collision_filter.step(self.dt, col.arms.get("right") if col is not None else None)
        self.q_d, self.dq_d = self.kinematic.step(self.dt, self.x_d, self.xdot_d, arm)
        self._q_meas = self._q_last = q  # x_e on demand (the property); the caller never mutates q
        self._e_from_dynamic = False
        try:
            tau = self.dynamic.step(t, self.dt, q, dq, self.q_d, self.dq_d)
            self._e_from_dynamic = True
            return tau
        except NonFiniteTorqueError:
            # the network diverged and was reset: hold with the plain feedback part this tick
            self.nn_failures += 1
            return np.zeros(7)

    def learning(self, t: float) -> Learning | None:
        tau_nn, norms, wg = self.dynamic.learning_snapshot()
        return Learning(
            t=t,
            tau_nn=tau_nn if len(tau_nn) else np.zeros(7),
            w_g_col_norms=wg,
            w_norms=np.array([norms["M"], norms["C"], norms["G"], norms["f"]]),
        )
