"""MuJoCo simulation of the torque-controlled Baxter right arm (docs/ARCHITECTURE.md, Simulation).

``BaxterSim`` is the robot as the controller sees it: ``step(tau)`` takes the commanded
joint torques [N·m] (saturated at the URDF effort limits), and ``q`` / ``dq`` are the
measured right-arm joint angles [rad] / velocities [rad/s]. Like Baxter in torque mode,
gravity of the *nominal* arm is compensated on top of the command (option); the payload
is not. Everything else (true distances, contacts, the world state for the synthetic
Kinect) is ground truth for perception and metrics; the model itself stays inside.

``SimConfig.actuators = "sea"`` makes every joint series-elastic (``slave.actuators``):
the command goes to the joint's torque loop, a motor drives the link through a spring,
the nominal gravity reaches the links through the springs, and ``q`` / ``dq`` stay the
link side, as Baxter's joint sensors report it.

Frames: world = robot base frame [m]. Time: sim time ``t`` [s], advanced by
``timestep`` per ``step``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numba import njit

from common.errors import ConfigError
from common.robot_model import (
    EFFORT_LIMITS,
    LEFT_ARM_JOINTS,
    PAYLOAD_LINK,
    RIGHT_ARM_JOINTS,
)
from slave.actuators import ROTOR_SUFFIX, TorqueLoop
from slave.obstacles import ObstaclePath, ObstacleSpec
from slave.scene import NO_BITS, ROBOT_BITS, arm_body_names, build_spec
from slave.sim_config import SimConfig, check_posture

log = logging.getLogger(__name__)

DISTANCE_CUTOFF = 3.0  # [m] min_distance() reports this when nothing is closer
# [m] a pair whose lower bound is within this of the best distance is still measured:
# mj_geomDistance may be off by its solver tolerance for non-analytic pairs (boxes)
_BOUND_SLACK = 1e-5
_POINT_BODIES = {  # bodies whose origins are S0..W2 and the EE
    arm: [
        f"{arm}_{n}"
        for n in (
            "upper_shoulder",
            "lower_shoulder",
            "upper_elbow",
            "lower_elbow",
            "upper_forearm",
            "lower_forearm",
            "wrist",
            "gripper",
        )
    ]
    for arm in ("right", "left")
}


class BaxterSim:
    """The simulated robot. One ``step`` = one ``timestep`` of physics."""

    joint_names = RIGHT_ARM_JOINTS
    effort_limits = EFFORT_LIMITS

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        self._model = build_spec(self.config).compile()
        self._data = mujoco.MjData(self._model)
        d = self._data
        # views of what every tick reads or writes: an MjData attribute builds a new array
        # at each access (~0.5 us); its buffers live as long as the MjData
        self._qpos_arm, self._qvel_arm, self._ctrl = d.qpos[:7], d.qvel[:7], d.ctrl
        self._qpos_motor, self._qvel_motor = d.qpos[7:14], d.qvel[7:14]  # the SEA's rotors (empty if rigid)
        m = self._model
        self._sea = self.config.actuators == "sea"
        names = RIGHT_ARM_JOINTS + (tuple(n + ROTOR_SUFFIX for n in RIGHT_ARM_JOINTS) if self._sea else ())
        jids = [m.joint(n).id for n in names]
        if (
            m.nq != len(names)
            or m.nv != len(names)
            or [int(m.jnt_qposadr[j]) for j in jids] != list(range(len(names)))
            or [int(m.jnt_dofadr[j]) for j in jids] != list(range(len(names)))
        ):
            raise ConfigError("unexpected MuJoCo model layout: the right arm (then its rotors) must be the only DOFs")
        self._loop = TorqueLoop(self.config.sea, EFFORT_LIMITS) if self._sea else None
        self._payload_body = m.body(PAYLOAD_LINK).id
        self._payload_geom = m.geom("right_payload").id
        self._obstacles = {o.name: o for o in self.config.obstacles}
        self._mocap = {o.name: int(m.body_mocapid[m.body(o.name).id]) for o in self.config.obstacles}
        self._obs_geoms = np.array([m.geom(o.name).id for o in self.config.obstacles], dtype=int)
        arm_bodies = {m.body(n).id for n in arm_body_names("right")}
        self._arm_geoms_base = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in arm_bodies], dtype=int)
        self._links_above = np.zeros(m.ngeom, dtype=int)  # l of the paper per arm geom
        for g in self._arm_geoms_base:
            b = int(m.geom_bodyid[g])
            while m.body_jntnum[b] == 0:  # the welded hand/gripper bodies ride on W2's link
                b = int(m.body_parentid[b])
            self._links_above[g] = RIGHT_ARM_JOINTS.index(m.joint(int(m.body_jntadr[b])).name) + 1
        self._is_obs = np.zeros(m.ngeom, dtype=bool)
        self._is_obs[self._obs_geoms] = True
        self._point_bodies = {a: np.array([m.body(n).id for n in b]) for a, b in _POINT_BODIES.items()}
        self._fromto = np.zeros(6)
        _peak_ratio(np.zeros(7), EFFORT_LIMITS)  # compile (or load the cache) now, not on the first step
        self.reset()
        log.info(
            "BaxterSim: %d bodies, %d geoms, dt=%.4g s, gravcomp=%s, %d obstacles, %s actuators",
            m.nbody,
            m.ngeom,
            m.opt.timestep,
            self.config.gravity_compensation,
            len(self._obstacles),
            self.config.actuators,
        )

    # -- state ------------------------------------------------------------------------
    def reset(self, q: Sequence[float] | None = None) -> None:
        """Back to t = 0: right arm at q (default config.initial_q) at rest, obstacles
        at the start of their paths (paths re-attached), payload mass from the config."""
        q0 = check_posture(self.config.initial_q if q is None else q, "q")
        mujoco.mj_resetData(self._model, self._data)
        self._data.qpos[:7] = q0
        self._moving = [(self._mocap[n], o.path) for n, o in self._obstacles.items() if len(o.path.waypoints) > 1]
        for name, o in self._obstacles.items():
            self._data.mocap_pos[self._mocap[name]] = o.path(0.0)
        self.set_payload_mass(self.config.payload_mass_kg)
        self._tau = np.zeros(7)
        self._saturated = False
        mujoco.mj_forward(self._model, self._data)
        if self._sea:  # springs pre-deflected to carry the compensated gravity: the arm starts at rest
            self._data.qpos[7:] = q0 + self._gravity() / self._loop.k
            mujoco.mj_forward(self._model, self._data)
        self._u = np.zeros(7)
        self._motor_saturated = False
        self._kin_fresh = True

    @property
    def t(self) -> float:
        """Sim time [s]."""
        return float(self._data.time)

    @property
    def q(self) -> np.ndarray:
        """(7,) right-arm joint angles [rad] (the link side of a series-elastic joint)."""
        return self._qpos_arm.copy()

    @property
    def dq(self) -> np.ndarray:
        """(7,) right-arm joint velocities [rad/s]."""
        return self._qvel_arm.copy()

    @property
    def actuators(self) -> str:
        return self.config.actuators

    @property
    def motor_q(self) -> np.ndarray:
        """(7,) motor-side angles of the series-elastic joints [rad] (= q on the rigid plant)."""
        return self._qpos_motor.copy() if self._sea else self.q

    @property
    def spring_torque(self) -> np.ndarray:
        """(7,) the joint torque the springs measure, k (th_m - th) [N m] (rigid: the applied torque)."""
        return self._loop.spring_torque(self._qpos_motor, self._qpos_arm) if self._sea else self._tau.copy()

    @property
    def motor_torque(self) -> np.ndarray:
        """(7,) the motors' torque in the last step [N m]: the torque loop's output on the
        series-elastic plant, the applied torque on the rigid one."""
        return self._u.copy() if self._sea else self._tau.copy()

    @property
    def tau(self) -> np.ndarray:
        """(7,) torque applied in the last step (after saturation) [N·m]."""
        return self._tau.copy()

    @property
    def saturated(self) -> bool:
        """Whether the last step's command exceeded an effort limit."""
        return self._saturated

    @property
    def motor_saturated(self) -> bool:
        """Whether a series-elastic joint's torque loop asked its motor for more than the
        effort limit in the last step (inside the joint, as on Baxter: not in ``saturated``)."""
        return self._motor_saturated

    @property
    def payload_mass(self) -> float:
        return float(self._model.body_mass[self._payload_body])

    # -- stepping ---------------------------------------------------------------------
    def step(self, tau: Sequence[float]) -> bool:
        """Apply torque tau [N·m] (7,) for one timestep; returns True if it was saturated
        at the effort limits. Scripted obstacles are placed at their path(t) first."""
        cmd = np.asarray(tau, dtype=float)
        if cmd.shape != (7,):
            raise ValueError(f"tau must have shape (7,), got {cmd.shape}")
        peak = _peak_ratio(cmd, EFFORT_LIMITS)  # NaN propagates, inf stays inf
        if not math.isfinite(peak):  # never integrate NaN, and never clip inf to a limit
            raise ValueError(f"tau must be finite, got {cmd.tolist()}")
        # one compiled reduction on the common path (no clip needed): this runs at 1 kHz
        self._saturated = peak > 1.0
        applied = np.clip(cmd, -EFFORT_LIMITS, EFFORT_LIMITS) if self._saturated else cmd.copy()
        d = self._data
        self._tau = applied
        if self._moving:
            t = d.time
            for mocap, path in self._moving:
                d.mocap_pos[mocap] = path(t)
        if self._sea:
            self._step_sea(applied)
        else:
            self._ctrl[:] = applied
            mujoco.mj_step(self._model, d)
        self._kin_fresh = False
        return self._saturated

    def _gravity(self) -> np.ndarray:
        """(7,) the nominal arm's gravity compensation at the current state [N m] (MuJoCo's
        gravcomp, computed on the links by the position/velocity stage), 0 when off."""
        if not self.config.gravity_compensation:
            return np.zeros(7)
        return self._data.qfrc_gravcomp[:7].copy()

    def _step_sea(self, tau_cmd: np.ndarray) -> None:
        """One step of the series-elastic plant: MuJoCo's first stage (positions,
        velocities, passive forces incl. gravcomp on the links), then the gravity moved to
        the motors and the torque loop's output as the motors' control, then integration."""
        m, d = self._model, self._data
        mujoco.mj_step1(m, d)
        g = self._gravity()
        d.qfrc_applied[:7] = -g  # the links get gravity's compensation through the springs
        d.qfrc_applied[7:14] = g
        u, clipped = self._loop.command(tau_cmd, g, self._qpos_motor, self._qpos_arm, self._qvel_motor, self._qvel_arm)
        self._motor_saturated = clipped
        self._u = u
        self._ctrl[:] = u
        mujoco.mj_step2(m, d)

    # -- run-time changes -------------------------------------------------------------
    def set_payload_mass(self, kg: float) -> None:
        """Attach (kg > 0) or detach (kg = 0) the payload: a solid sphere of
        config.payload_radius_m at the end effector, not gravity-compensated."""
        if not (isinstance(kg, (int, float)) and math.isfinite(kg) and kg >= 0):
            raise ConfigError(f"payload mass must be a finite number >= 0 kg, got {kg!r}")
        m = self._model
        r = self.config.payload_radius_m
        m.body_mass[self._payload_body] = kg
        m.body_inertia[self._payload_body] = 0.4 * kg * r * r  # solid sphere
        present = kg > 0
        m.geom_contype[self._payload_geom], m.geom_conaffinity[self._payload_geom] = ROBOT_BITS if present else NO_BITS
        m.geom_rgba[self._payload_geom, 3] = 1.0 if present else 0.0
        self._arm_geoms = (
            self._arm_geoms_base if present else self._arm_geoms_base[self._arm_geoms_base != self._payload_geom]
        )
        self._is_arm = np.zeros(m.ngeom, dtype=bool)
        self._is_arm[self._arm_geoms] = True

    def set_obstacle_position(self, name: str, pos: Sequence[float]) -> None:
        """Move an obstacle to pos [m]; this detaches it from its path until reset()."""
        if name not in self._mocap:
            raise ConfigError(f"unknown obstacle {name!r}; valid: {sorted(self._mocap)}")
        p = np.asarray(pos, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ConfigError(f"obstacle position must be 3 finite numbers [m], got {pos!r}")
        mocap = self._mocap[name]
        if self._moving and any(mc == mocap for mc, _ in self._moving):
            self._moving = [(mc, pa) for mc, pa in self._moving if mc != mocap]
        self._data.mocap_pos[mocap] = p
        self._kin_fresh = False

    # -- ground truth -----------------------------------------------------------------
    def _sync(self) -> None:
        # after mj_step the poses are those of the step's start; refresh for queries, with
        # the scripted obstacles where the next step will put them (their path at t now)
        if not self._kin_fresh:
            d = self._data
            if self._moving:
                t = d.time
                for mocap, path in self._moving:
                    d.mocap_pos[mocap] = path(t)
            mujoco.mj_kinematics(self._model, d)
            self._kin_fresh = True

    def contacts(self) -> int:
        """Arm–obstacle contacts found in the last step (right arm incl. gripper and
        an attached payload; evaluated at the step's start state)."""
        d = self._data
        if d.ncon == 0 or self._obs_geoms.size == 0:
            return 0
        g = d.contact.geom[: d.ncon]
        a, o = self._is_arm[g], self._is_obs[g]
        return int(((a[:, 0] & o[:, 1]) | (a[:, 1] & o[:, 0])).sum())

    def closest_points(self) -> tuple[np.ndarray, np.ndarray, float, int] | None:
        """(p on arm, p on obstacle [m], signed distance [m], links_above) of the closest
        arm–obstacle pair at the current state, None without obstacles. Negative distance
        = penetration; links_above = the paper's l, joints between the base and the arm
        point (1 = on S0's link … 7 = on the wrist/gripper/payload). Beyond
        DISTANCE_CUTOFF the distance is the cutoff, the points NaN and links_above 0."""
        res = self._closest(per_link=False)
        return None if res is None else res[0]

    def closest_points_per_link(self) -> tuple[tuple, np.ndarray, np.ndarray, np.ndarray] | None:
        """(``closest_points()``, link_d (7,), link_p_arm (7, 3), link_p_obs (7, 3)) in
        one pass over the arm–obstacle geom pairs, None without obstacles: per link j =
        1..7 (index j-1, numbered like links_above) the signed distance from its geoms
        to the nearest obstacle, over all obstacles, and that pair of points; a link
        with nothing within DISTANCE_CUTOFF has the cutoff and NaN points."""
        res = self._closest(per_link=True)
        return None if res is None else (res[0], res[1], res[2][:, :3], res[2][:, 3:])

    def _closest(self, per_link: bool):
        """The pass over the geom pairs behind both: (closest pair, link_d, link fromto
        (7, 6)); the per-link arrays only when asked (closest_points runs every tick).

        Without per-link arrays, only the pairs that can be the closest are measured:
        in order of a lower bound of their distance (:meth:`_lower_bounds`), until the
        next bound is above the best distance found (the same pair and figures as
        measuring all of them; 1 mj_geomDistance instead of 7 for a ball near the arm;
        docs/decisions.md, Simulation)."""
        if self._obs_geoms.size == 0:
            return None
        self._sync()
        m, d, ft = self._model, self._data, self._fromto
        link_d = np.full(7, DISTANCE_CUTOFF) if per_link else None
        link_ft = np.full((7, 6), np.nan) if per_link else None
        best, best_ft, best_g = DISTANCE_CUTOFF, np.full(6, np.nan), -1
        arm, obs = self._arm_geoms, self._obs_geoms
        if per_link:
            for ga in arm:
                j = int(self._links_above[ga]) - 1
                for go in obs:
                    ft[:] = 0.0
                    dist = mujoco.mj_geomDistance(m, d, int(ga), int(go), DISTANCE_CUTOFF, ft)
                    if dist < best:
                        best, best_ft, best_g = dist, ft.copy(), int(ga)
                    if 0 <= j < 7 and dist < link_d[j]:
                        link_d[j], link_ft[j] = dist, ft
        else:
            lb = self._lower_bounds().ravel()
            n_obs, best_i = len(obs), -1
            for i in np.argsort(lb, kind="stable"):
                if lb[i] > best + _BOUND_SLACK:
                    break
                ga = int(arm[i // n_obs])
                ft[:] = 0.0
                dist = mujoco.mj_geomDistance(m, d, ga, int(obs[i % n_obs]), DISTANCE_CUTOFF, ft)
                # the full pass keeps the first pair of the smallest distance: so do ties here
                if dist < best or (dist == best and best_g >= 0 and i < best_i):
                    best, best_ft, best_g, best_i = dist, ft.copy(), ga, int(i)
        links = int(self._links_above[best_g]) if best_g >= 0 else 0
        return (best_ft[:3], best_ft[3:], float(best), links), link_d, link_ft

    def _lower_bounds(self) -> np.ndarray:
        """(arm geoms, obstacles) lower bounds of each pair's distance [m]: from the
        obstacle's bounding sphere to the arm geom's capsule segment (a sphere: its
        centre; another shape: its bounding sphere), minus both radii. Exact for a
        sphere against a capsule; never above the true distance (tests/slave/test_sim.py)."""
        arm = self._arm_geoms
        if getattr(self, "_bound_geoms", None) is not arm:  # set_payload_mass changes the arm geoms
            m = self._model
            capsule = m.geom_type[arm] == mujoco.mjtGeom.mjGEOM_CAPSULE
            sphere = m.geom_type[arm] == mujoco.mjtGeom.mjGEOM_SPHERE
            self._bound_half = np.where(capsule, m.geom_size[arm, 1], 0.0)
            self._bound_r = np.where(capsule | sphere, m.geom_size[arm, 0], m.geom_rbound[arm])
            self._bound_obs_r = m.geom_rbound[self._obs_geoms].copy()
            self._bound_out = np.empty((len(arm), len(self._obs_geoms)))
            self._bound_geoms = arm
        d = self._data
        _pair_lower_bounds(
            d.geom_xpos,
            d.geom_xmat,
            arm,
            self._obs_geoms,
            self._bound_half,
            self._bound_r,
            self._bound_obs_r,
            self._bound_out,
        )
        return self._bound_out

    def min_distance(self) -> float:
        """True arm–obstacle distance [m] (signed), math.inf without obstacles."""
        cp = self.closest_points()
        return math.inf if cp is None else cp[2]

    def joint_points(self, arm: str = "right") -> np.ndarray:
        """(8, 3) S0..W2 joint origins and EE of an arm [m], from the sim's kinematics."""
        if arm not in self._point_bodies:
            raise ConfigError(f"unknown arm {arm!r}; valid: {sorted(self._point_bodies)}")
        self._sync()
        return self._data.xpos[self._point_bodies[arm]].copy()

    def world_state(self) -> dict[str, Any]:
        """Ground truth for the synthetic sensor, plain Python types (lists, floats):
        ``t`` [s]; ``q_right``, ``q_left`` [rad] (7 each); ``arms``: {"right"|"left":
        {"joints", "q" [rad], "points" 8x3 [m]: S0..W2 origins and EE}}; ``head_pan`` [rad]; ``obstacles``: [{"name", "shape", "size" [m], "pos" [m],
        "quat" (w,x,y,z)}]; ``payload_mass_kg``; ``payload_radius_m``."""
        self._sync()
        d = self._data
        obstacles = []
        for name, o in self._obstacles.items():
            mc = self._mocap[name]
            obstacles.append(
                {
                    "name": name,
                    "shape": o.shape,
                    "size": list(o.size),
                    "pos": d.mocap_pos[mc].tolist(),
                    "quat": d.mocap_quat[mc].tolist(),
                }
            )
        return {
            "t": self.t,
            "q_right": self.q.tolist(),
            "q_left": list(self.config.left_arm_posture),
            "arms": {
                "right": {
                    "joints": list(RIGHT_ARM_JOINTS),
                    "q": self.q.tolist(),
                    "points": self.joint_points("right").tolist(),
                },
                "left": {
                    "joints": list(LEFT_ARM_JOINTS),
                    "q": list(self.config.left_arm_posture),
                    "points": self.joint_points("left").tolist(),
                },
            },
            "head_pan": 0.0,
            "obstacles": obstacles,
            "payload_mass_kg": self.payload_mass,
            "payload_radius_m": self.config.payload_radius_m,
        }


@njit(cache=True, nogil=True)
def _peak_ratio(cmd, limits):
    """max_i |cmd_i / limits_i|, NaN if any is NaN: numpy's ``np.abs(cmd / limits).max()``
    in one call (three numpy calls cost ~5 µs in the tick, right after the networks'
    stream has evicted the caches)."""
    peak = abs(cmd[0] / limits[0])
    for i in range(1, cmd.shape[0]):
        r = abs(cmd[i] / limits[i])
        if r > peak or r != r:
            peak = r
        if peak != peak:
            return peak
    return peak


@njit(cache=True, nogil=True)
def _pair_lower_bounds(xpos, xmat, arm, obs, half, radius, obs_radius, out):
    """out[a, o] = distance from obstacle o's centre to arm geom a's segment (its local z
    axis, ``half`` long each side of its centre) - radius[a] - obs_radius[o] [m]: compiled,
    the same in numpy took longer than the six mj_geomDistance calls it saves."""
    for a in range(arm.shape[0]):
        g = arm[a]
        for o in range(obs.shape[0]):
            h = obs[o]
            w0 = xpos[h, 0] - xpos[g, 0]
            w1 = xpos[h, 1] - xpos[g, 1]
            w2 = xpos[h, 2] - xpos[g, 2]
            s = w0 * xmat[g, 2] + w1 * xmat[g, 5] + w2 * xmat[g, 8]  # along the local z axis
            s = min(max(s, -half[a]), half[a])
            e0 = w0 - s * xmat[g, 2]
            e1 = w1 - s * xmat[g, 5]
            e2 = w2 - s * xmat[g, 8]
            out[a, o] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - radius[a] - obs_radius[o]


def bench_step_us(steps: int = 5000, with_obstacle: bool = True) -> float:
    """Mean wall time of one BaxterSim.step [µs] (zero torque, one moving obstacle)."""
    obstacles = ()
    if with_obstacle:
        obstacles = (
            ObstacleSpec(
                "bench_ball", "sphere", (0.08,), ObstaclePath([(0.0, (0.9, -0.3, 0.3)), (10.0, (0.6, -0.3, 0.3))])
            ),
        )
    sim = BaxterSim(SimConfig(payload_mass_kg=1.3, obstacles=obstacles))
    tau = np.zeros(7)
    for _ in range(200):
        sim.step(tau)
    start = time.perf_counter()
    for _ in range(steps):
        sim.step(tau)
    return (time.perf_counter() - start) / steps * 1e6
