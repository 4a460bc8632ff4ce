"""The slave node: Baxter simulation plus the paper's controller, wired to the bus
(docs/ARCHITECTURE.md, Nodes and runtimes).

Per tick (1 / slave.rate_hz): read the newest command and collision info (latest-wins),
apply the watchdogs, run the controller on the measured ``q``/``dq`` (never the sim's
model), step the sim with the torque (it moves the obstacles along their paths), and
publish ``slave/state`` (every ``state_decimation`` ticks, with the controller's
``mode``), ``world/state`` (60 Hz), ``slave/learning`` (10 Hz), a rate-limited
``clamp`` event when the target envelope limited the operator's target, and, with
``perception.source = "truth"``, ``perception/collision`` from the sim geometry (30 Hz).
"""

from __future__ import annotations

import logging

import numpy as np

from common.config import digest, from_dict
from common.messages import (
    NO_OBSTACLE_DISTANCE_M,
    ArmCollision,
    CollisionInfo,
    MasterCommand,
    Obstacle,
    SlaveState,
    WorldState,
)
from common.node import Inbox, Node, Outbox, Sub
from common.robot_model import NATURAL_POSTURE
from common.scenario import Scenario
from common.schema import copy_with
from slave.config import ControllerConfig, SimSection, SlaveConfig, obstacles_from_list
from slave.controller import Controller, make_controller
from slave.obstacle_prediction import ObstaclePredictor
from slave.sim import BaxterSim, SimConfig

log = logging.getLogger(__name__)


class SlaveNode(Node):
    name = "slave"

    def __init__(
        self,
        slave: SlaveConfig,
        controller: ControllerConfig,
        sim: SimSection,
        obstacles=(),
        collision_source: str = "kinect",
    ) -> None:
        self.cfg = slave
        self.ccfg = controller
        self.simcfg = sim
        self.rate_hz = slave.rate_hz
        self.collision_source = collision_source
        extra = {} if sim.initial_q is None else {"initial_q": list(sim.initial_q)}
        self.sim = BaxterSim(
            SimConfig(
                timestep=1.0 / slave.rate_hz,
                gravity_compensation=sim.gravity_compensation,
                payload_mass_kg=sim.payload_at(0.0),
                obstacles=tuple(obstacles),
                actuators=sim.actuators,
                sea=dict(sim.sea),
                **extra,
            )
        )
        self.obstacles = tuple(obstacles)
        q_ref0 = NATURAL_POSTURE.copy() if controller.reference_start == "natural" else self.sim.q.copy()
        self.controller: Controller = make_controller(controller, q_ref0, 1.0 / slave.rate_hz)
        self._digest = digest({"slave": slave, "controller": controller, "sim": sim})
        self._tick = 0
        self._world_every = max(1, int(round(slave.rate_hz / slave.world_rate_hz)))
        self._learn_every = max(1, int(round(slave.rate_hz / slave.learning_rate_hz)))
        self._truth_every = max(1, int(round(slave.rate_hz / slave.truth_rate_hz)))
        self._payload = sim.payload_at(0.0)
        self._cmd: MasterCommand | None = None
        self._cmd_ns: int | None = None
        self._col: CollisionInfo | None = None
        self._col_ns: int | None = None
        self._prediction = ObstaclePredictor(slave.obstacle_prediction)
        self._col_now: CollisionInfo | None = None  # self._col as predicted for now (or itself)
        self._holding = False
        self.holds = 0
        self._world_min = NO_OBSTACLE_DISTANCE_M
        self.min_distance = NO_OBSTACLE_DISTANCE_M
        self.contact_steps = 0
        self.saturated_steps = 0
        self.motor_saturated_steps = 0
        self._start_ns = 0
        self._stale_cmd = self._stale_per = False
        self._clamps_reported = dict(self.controller.clamp_counts)
        self._clamp_event_ns: int | None = None  # when the last clamp event went out
        self._report_ns = int(controller.envelope.report_s * 1e9)
        self._state0 = SlaveState()  # slave/state is built from it by copy_with: no constructor per tick

    @classmethod
    def from_scenario(cls, sc: Scenario) -> SlaveNode:
        source = sc.section("perception").get("source", "kinect")
        return cls(
            from_dict(SlaveConfig, sc.section("slave"), "slave"),
            from_dict(ControllerConfig, sc.section("controller"), "controller"),
            from_dict(SimSection, sc.section("sim"), "sim"),
            obstacles_from_list(sc.section("obstacles")),
            collision_source=source,
        )

    # -- node interface -----------------------------------------------------------
    def subscriptions(self) -> list[Sub]:
        subs = [Sub("master/command", "latest")]
        if self.collision_source != "none":
            subs.append(Sub("perception/collision", "latest"))
        return subs

    def publications(self) -> list[str]:
        pubs = ["slave/state", "world/state", "slave/learning"]
        if self.collision_source == "truth":
            pubs.append("perception/collision")
        return pubs

    def config_digest(self) -> str:
        return self._digest

    def start(self, now_ns: int) -> Outbox:
        self._start_ns = now_ns
        return [("world/state", self._world_state())]

    def stop(self, now_ns: int) -> Outbox:
        return self._clamp_event(now_ns, final=True)

    def step(self, now_ns: int, inbox: Inbox) -> Outbox:
        out: Outbox = []
        t = self.sim.t
        for msg in inbox.new("master/command"):
            self._cmd, self._cmd_ns = msg, now_ns
        if self.collision_source != "none":
            for msg in inbox.new("perception/collision"):
                self._col, self._col_ns = msg, now_ns
                self._col_now = self._prediction.frame(msg, now_ns)
        out.extend(self._watchdogs(now_ns))

        q, dq = self.sim.q, self.sim.dq
        tau = self.controller.step(t, q, dq, self._cmd, self._col_now, holding=self._holding)
        for ev in self.controller.relax_events():  # declared envelope relaxed/restored
            out.append(self.event("relax", ev.reason, ev.detail))
        payload = self.simcfg.payload_at(t)
        if payload != self._payload:
            self.sim.set_payload_mass(payload)
            self._payload = payload
            out.append(self.event("info", "payload", f"payload {payload:.3f} kg at t={t:.3f} s"))
        # the controller clips at the effort limits itself, so the sim never sees more
        saturated = self.sim.step(tau) or self.controller.saturated
        out.extend(self._clamp_event(now_ns))
        contacts = self.sim.contacts() if self.obstacles else 0
        if contacts:
            self.contact_steps += 1
        if saturated:
            self.saturated_steps += 1
        if self.sim.motor_saturated:  # the SEA's torque loop clipped (plant-internal)
            self.motor_saturated_steps += 1
        if self.obstacles:
            d = self._true_distance()
            self._world_min = min(self._world_min, d)
            self.min_distance = min(self.min_distance, d)

        self._tick += 1
        if self._tick % self.cfg.state_decimation == 0:
            out.append(("slave/state", self._state(q, dq, tau, saturated)))
        if self._tick % self._world_every == 0:
            out.append(("world/state", self._world_state()))
        if self._tick % self._learn_every == 0:
            learning = self.controller.learning(self.sim.t)
            if learning is not None:
                out.append(("slave/learning", learning))
        if self.collision_source == "truth" and self._tick % self._truth_every == 0:
            out.append(("perception/collision", self._truth_collision(now_ns)))
        return out

    def metrics(self) -> dict:
        return {
            "obstacle_prediction": self._prediction.stats(),
            "holds": self.holds,
            "contacts": self.contact_steps,
            "saturated_steps": self.saturated_steps,
            "motor_saturated_steps": self.motor_saturated_steps,
            "min_distance_m": self.min_distance,
            "clamps": dict(self.controller.clamp_counts),
        }

    # -- pieces -------------------------------------------------------------------
    def _watchdogs(self, now_ns: int) -> Outbox:
        """Command and perception watchdogs: hold the last target while inputs are stale."""
        cmd_stale = self._cmd is not None and now_ns - self._cmd_ns > self.cfg.command_timeout_s * 1e9
        per_stale = (
            self.collision_source != "none"
            and self.cfg.hold_on_stale_perception
            and now_ns - (self._col_ns if self._col_ns is not None else self._start_ns)
            > self.cfg.perception_timeout_s * 1e9
        )
        self._stale_cmd, self._stale_per = cmd_stale, per_stale
        hold = cmd_stale or per_stale
        out: Outbox = []
        if hold and not self._holding:
            self.holds += 1
            why = ", ".join(
                w for w, s in (("no master/command", cmd_stale), ("no perception/collision", per_stale)) if s
            )
            out.append(self.event("hold", "watchdog", f"{why} for more than the timeout; holding the last target"))
        elif self._holding and not hold:
            out.append(self.event("resume", "watchdog", "inputs fresh again"))
        self._holding = hold
        return out

    def _clamp_event(self, now_ns: int, final: bool = False) -> Outbox:
        """One ``clamp`` event for the clamps since the last one, at most one per
        envelope.report_s (the first at once; the counts in metrics are exact)."""
        counts = self.controller.clamp_counts
        if counts == self._clamps_reported:
            return []
        if not final and self._clamp_event_ns is not None and now_ns - self._clamp_event_ns < self._report_ns:
            return []
        new = {k: n - self._clamps_reported.get(k, 0) for k, n in counts.items()}
        self._clamps_reported = dict(counts)
        self._clamp_event_ns = now_ns
        what = ", ".join(f"{k} {n}" for k, n in new.items() if n)
        since = "" if final else f" (at most one report per {self._report_ns / 1e9:g} s)"
        return [
            self.event(
                "clamp",
                "target envelope",
                f"limited the operator's target: {what}{since}; last: {self.controller.last_clamp}",
            )
        ]

    def _state(self, q, dq, tau, saturated: bool) -> SlaveState:
        c = self.controller
        return copy_with(
            self._state0,
            t=self.sim.t,
            q=q,
            dq=dq,
            tau=tau,
            q_d=c.q_d,
            dq_d=c.dq_d,
            e_theta=c.e_theta,
            rho=c.rho,
            rho_paper=c.rho_paper,
            q_p=c.q_p,
            x_e=c.x_e,
            x_d=c.x_d,
            alpha=c.alpha,
            d=c.d,
            cmd_seq=self._cmd.seq if self._cmd is not None else 0,
            collision_seq=self._col.seq if self._col is not None else 0,
            holding=self._holding,
            stale_command=self._stale_cmd,
            stale_perception=self._stale_per,
            saturated=bool(saturated),
            mode=c.mode,
        )

    def _true_distance(self) -> float:
        """True arm-obstacle distance [m], clamped to [0, NO_OBSTACLE_DISTANCE_M] for messages."""
        if not self.obstacles:
            return NO_OBSTACLE_DISTANCE_M
        return float(min(max(self.sim.min_distance(), 0.0), NO_OBSTACLE_DISTANCE_M))

    def _world_state(self) -> WorldState:
        ws = self.sim.world_state()
        obstacles = tuple(
            Obstacle(
                name=o["name"],
                shape=o["shape"],
                size=np.array((list(o["size"]) + [0.0, 0.0])[:3]),
                pos=np.asarray(o["pos"], float),
                quat=np.asarray(o["quat"], float),
            )
            for o in ws["obstacles"]
        )
        now_d = self._true_distance()
        window, self._world_min = min(self._world_min, now_d), NO_OBSTACLE_DISTANCE_M
        return WorldState(
            t=self.sim.t,
            q_right=np.asarray(ws["arms"]["right"]["q"], float),
            q_left=np.asarray(ws["arms"]["left"]["q"], float),
            obstacles=obstacles,
            payload_kg=self._payload,
            min_distance=now_d,
            min_distance_window=window,
            contacts_total=self.contact_steps,
        )

    def _truth_collision(self, now_ns: int) -> CollisionInfo:
        """The true closest pair and, per link, each link's closest obstacle point (as
        perception sends them; a link with none within the sim's cutoff: distance
        NO_OBSTACLE_DISTANCE_M, point 0)."""
        res = self.sim.closest_points_per_link() if self.obstacles else None
        if res is None or not np.isfinite(res[0][0]).all():
            return CollisionInfo(frame_stamp_ns=now_ns, arms={"right": ArmCollision()})
        (p_cr, p_co, d, l), link_d, _, link_p_co = res
        seen = np.isfinite(link_p_co).all(axis=1)
        link_d = np.where(seen, np.clip(link_d, 0.0, NO_OBSTACLE_DISTANCE_M), NO_OBSTACLE_DISTANCE_M)
        link_p_co = np.where(seen[:, None], link_p_co, 0.0)
        arm = ArmCollision(
            p_cr=p_cr,
            p_co=p_co,
            d=float(min(max(d, 0.0), NO_OBSTACLE_DISTANCE_M)),
            links_above=int(l),
            obstacle=True,
            link_d=link_d,
            link_p_co=link_p_co,
        )
        return CollisionInfo(frame_stamp_ns=now_ns, arms={"right": arm})
