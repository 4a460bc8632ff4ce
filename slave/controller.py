"""What the slave node asks of a controller (:class:`Controller`), the joint hold for idle
runs, and :func:`make_controller` (docs/ARCHITECTURE.md, Nodes and runtimes).

A controller sees only what a real Baxter gives: measured ``q``, ``dq`` and the
messages. The paper's two-level controller (``slave.two_level``) and
:class:`HoldController` both satisfy the protocol (mypy checks it in make_controller).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np

from common.kinematics import ArmKinematics
from common.messages import NO_OBSTACLE_DISTANCE_M, CollisionInfo, Learning, MasterCommand
from slave.config import ControllerConfig
from slave.target_envelope import CLAMP_KINDS


class Controller(Protocol):
    """One slave tick: measured state and the newest messages in, joint torque out."""

    @property
    def q_d(self) -> np.ndarray: ...  # (7,) reference θ_d [rad]
    @property
    def dq_d(self) -> np.ndarray: ...  # (7,) reference θ̇_d [rad/s]
    @property
    def rho(self) -> np.ndarray: ...  # (7,) declared performance envelope [rad], 0 = none
    @property
    def rho_paper(self) -> np.ndarray: ...  # (7,) the paper's ρ(t) (28) [rad]; = rho unless relaxed
    @property
    def q_p(self) -> np.ndarray: ...  # (7,) parallel-system posture θ_r [rad]
    @property
    def e_theta(self) -> np.ndarray: ...  # (7,) θ − θ_d of the last step [rad]
    @property
    def x_e(self) -> np.ndarray: ...  # (3,) measured end effector [m]
    @property
    def x_d(self) -> np.ndarray: ...  # (3,) target in use [m]
    @property
    def alpha(self) -> float: ...  # avoidance/restoration blend (20)
    @property
    def d(self) -> float: ...  # [m] estimated obstacle distance
    @property
    def saturated(self) -> bool: ...  # a torque was clipped at its effort limit this tick
    @property
    def mode(self) -> str: ...  # SlaveState.mode (common.messages.SLAVE_MODES)
    @property
    def clamp_counts(self) -> Mapping[str, int]: ...  # target-envelope clamps so far, per kind
    @property
    def last_clamp(self) -> str: ...  # what the latest clamp limited ("" if none)

    def step(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        cmd: MasterCommand | None,
        col: CollisionInfo | None,
        holding: bool = False,
    ) -> np.ndarray:
        """Torque (7,) [N m] at time t [s]; ``holding``: the watchdog holds the target."""
        ...

    def learning(self, t: float) -> Learning | None:
        """slave/learning telemetry, None when there is none."""
        ...

    def relax_events(self) -> list:
        """Relaxations of the declared envelope since the last call (slave.envelope_relaxation)."""
        ...


class HoldController:
    """Joint-space PD hold of the initial posture (on top of the sim's gravity compensation).

    The scenario's own input: master/command is not followed (mode ``idle``)."""

    mode = "idle"
    saturated = False
    last_clamp = ""

    def __init__(self, cfg: ControllerConfig, q0: np.ndarray) -> None:
        self.kp, self.kd = cfg.hold_kp, cfg.hold_kd
        self.q_d = np.array(q0, dtype=float)
        self.dq_d = np.zeros(7)
        self.q_p = self.q_d.copy()
        self.rho = np.zeros(7)
        self.rho_paper = self.rho
        self.alpha = 0.0
        self.d = NO_OBSTACLE_DISTANCE_M
        self.clamp_counts = dict.fromkeys(CLAMP_KINDS, 0)
        self._kin = ArmKinematics("right")
        self.x_e = self._kin.ee_position(self.q_d)
        self.x_d = self.x_e.copy()
        self._q = self.q_d  # the last measured q (e_theta)

    def step(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        cmd: MasterCommand | None,
        col: CollisionInfo | None,
        holding: bool = False,
    ) -> np.ndarray:
        self.x_e = self._kin.ee_position_fk(q)
        self._q = q
        return self.kp * (self.q_d - q) - self.kd * dq

    @property
    def e_theta(self) -> np.ndarray:
        return self._q - self.q_d

    def learning(self, t: float) -> Learning | None:
        return None

    def relax_events(self) -> list:
        return []


def make_controller(cfg: ControllerConfig, q0: np.ndarray, dt: float) -> Controller:
    """The controller of ``cfg.mode`` starting from the reference posture q0 [rad]; dt [s]
    is the slave's tick (1 / slave.rate_hz), the step every integrator of it uses."""
    if cfg.mode == "hold":
        return HoldController(cfg, q0)
    from slave.two_level import TwoLevelController

    return TwoLevelController(cfg, q0, dt)
