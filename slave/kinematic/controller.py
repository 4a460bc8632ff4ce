"""The kinematic level at its edge: checks the inputs, estimates the obstacle's direction
and approach speed from the collision message, and runs the tick (``kernel``, or the
numpy ``reference``) on the level's records.
"""

from __future__ import annotations

import logging
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from common.errors import TelerobotError
from common.kinematics import ArmKinematics
from common.messages import NO_OBSTACLE_DISTANCE_M, ArmCollision
from common.robot_model import ARM_LINKS, N_JOINTS, NATURAL_POSTURE, capsules
from slave.kinematic import kernel
from slave.kinematic.approach import ObstacleVelocity
from slave.kinematic.joint_limits import clamp_to_box
from slave.kinematic.other_links import link_weights
from slave.kinematic.params import KinematicParams

log = logging.getLogger(__name__)

_ZERO3 = np.zeros(3)
_ZERO7 = np.zeros(N_JOINTS)
_ZERO73 = np.zeros((N_JOINTS, 3))
for _a in (_ZERO3, _ZERO7, _ZERO73):
    _a.setflags(write=False)

# (arm, prm, st, inp) records -> st.q, st.dq updated (θ_d, θ̇_d): kernel.tick, or a reference.ReferenceTick
Tick = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], object]


class KinematicInputError(TelerobotError, ValueError):
    """A step() input is non-finite, of the wrong shape, or dt <= 0; state untouched."""


def arm_radii(arm: str = "right") -> np.ndarray:
    """(7,) collision-capsule radius [m] of each arm link (segment joint point k → k+1,
    the last W2 → EE), from the model file: the sim's and perception's arm geometry."""
    by_link = {c.link: c.radius for c in capsules()}
    return np.array([by_link[f"{arm}_{name}"] for name in ARM_LINKS], dtype=float)


def _vec(x, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    # a sum is non-finite iff an element is (short of ~1e308 overflow, garbage anyway): one
    # scalar test per tick; Python's sum of a 3-list is ~6x cheaper than ndarray.sum()
    if a.shape != (n,) or not math.isfinite(sum(a.tolist())):
        raise KinematicInputError(f"{what} must be {n} finite numbers, got {x!r}")
    return a


class ObstacleEstimate:
    """The obstacle as the collision messages show it: the direction n of (8) (the last
    one defined: p_cr on p_co gives none) and the obstacle point's velocity along it
    (``approach.ObstacleVelocity``). Numpy, at the edge: these are estimates from the
    perception samples, the tick only reads them."""

    def __init__(self, tau_s: float, speed_max: float) -> None:
        self._v_co = ObstacleVelocity(tau_s, speed_max)
        self.reset()

    def reset(self) -> None:
        self._v_co.reset()
        self.n: np.ndarray | None = None
        self.v_obs_n = 0.0  # [m/s]

    def update(self, dt: float, p_cr: np.ndarray | None, p_co: np.ndarray | None) -> None:
        """Advance by dt [s] with this tick's points [m] (None: no obstacle)."""
        v_co = self._v_co.update(dt, p_co)
        if p_cr is None or p_co is None:
            return
        diff = p_cr - p_co
        nrm = math.sqrt(float(diff @ diff))
        if nrm > 1e-9:
            self.n = diff / nrm
        self.v_obs_n = float(self.n @ v_co) if self.n is not None else 0.0


class KinematicController:
    """The kinematic level: x_d, ẋ_d, collision → θ_d, θ̇_d (``slave.kinematic``).

    Diagnostics after each ``step`` (new arrays on every read): ``x_e`` EE of θ_d at the
    start of the tick [m] (so e_x = x_d − x_e), ``e_x`` [m], ``xdot_e`` [m/s], ``alpha``,
    ``d`` [m] (NO_OBSTACLE_DISTANCE_M without obstacle), ``q_p`` θ_r after the tick [rad],
    ``xdot_o`` [m/s], ``z_o``, ``z_r`` [rad/s], ``x_d`` the target in use [m],
    ``manipulability``, ``damping`` (λ of J_e†), ``beta`` the approach gate of (8).

    ``avoidance`` False: z_o = 0 and α = 0 (restoration is not weakened near an obstacle
    nobody avoids); ``restoration`` False: z_r = 0. ``reference`` True runs the numpy
    reference (``slave.kinematic.reference``, ~15x slower) instead of the compiled tick.
    """

    def __init__(
        self,
        params: KinematicParams,
        kin: ArmKinematics,
        q0=NATURAL_POSTURE,
        avoidance: bool = True,
        restoration: bool = True,
        reference: bool = False,
    ) -> None:
        self.params = params
        self.avoidance = bool(avoidance)
        self.restoration = bool(restoration)
        self._kin = kin
        self._arm = kernel.arm_record(kin, params, arm_radii(kin.arm))
        self._prm = kernel.param_record(params, self.avoidance, self.restoration)
        self._st = np.zeros(1, kernel.STATE_DTYPE)
        self._inp = np.zeros(1, kernel.INPUT_DTYPE)
        self._sv = self._st[0]
        # views of the fields read and written every tick: a structured scalar's field costs
        # ~0.5 µs a read, a record assigned from a tuple ~2-3 µs
        st, inp = self._st, self._inp
        self._q_view, self._dq_view, self._qr_view = st["q"][0], st["dq"][0], st["qr"][0]
        self._alpha_view, self._d_view = st["alpha"], st["d"]
        self._inp_dt, self._inp_x_d, self._inp_xdot_d = inp["dt"], inp["x_d"][0], inp["xdot_d"][0]
        self._inp_clear = False  # inp holds "no obstacle" in every field but dt, x_d, xdot_d
        self._estimate = ObstacleEstimate(params.approach.velocity_tau_s, params.approach.velocity_max)
        self._bad_links_logged = False  # per-link collision data unusable: warned once
        if reference:
            from slave.kinematic.reference import ReferenceTick

            self._tick: Tick = ReferenceTick(kin)
        else:
            self._tick = kernel.tick
        log.info(
            "kinematic level: %s, avoidance=%s, restoration=%s, reference=%s",
            params,
            self.avoidance,
            self.restoration,
            reference,
        )
        self.reset(q0)

    # -- state ------------------------------------------------------------------------
    def reset(self, q0, q_parallel=None) -> None:
        """Start again from posture q0 [rad] (clamped into the joint box), holding its EE;
        the parallel system from q_parallel [rad] (default q0)."""
        q0 = _vec(q0, N_JOINTS, "q0")
        arm = self._arm[0]
        q = clamp_to_box(q0, arm["lower"], arm["upper"])
        if not np.array_equal(q, q0):
            log.warning("q0 outside the joint box by up to %.3f rad: clamped", float(np.max(np.abs(q - q0))))
        qr = (
            q
            if q_parallel is None
            else clamp_to_box(_vec(q_parallel, N_JOINTS, "q_parallel"), arm["lower"], arm["upper"])
        )
        self._x_hold = self._kin.ee_position(q)
        self._st[0] = np.zeros((), kernel.STATE_DTYPE)
        sv = self._sv
        sv["q"], sv["qr"], sv["x_e"] = q, qr, self._x_hold
        sv["d"], sv["mem_age"] = NO_OBSTACLE_DISTANCE_M, math.inf
        self._q, self._dq = q.copy(), np.zeros(N_JOINTS)
        self._estimate.reset()
        self.x_d = self._x_hold.copy()

    @property
    def theta_d(self) -> np.ndarray:
        return self._q

    @property
    def dtheta_d(self) -> np.ndarray:
        return self._dq

    @property
    def q_p(self) -> np.ndarray:
        return self._qr_view.copy()

    # the per-tick diagnostics, read from the state record (copies: never mutated later)
    @property
    def x_e(self) -> np.ndarray:
        return self._sv["x_e"].copy()

    @property
    def e_x(self) -> np.ndarray:
        return self._sv["e_x"].copy()

    @property
    def xdot_e(self) -> np.ndarray:
        return self._sv["xdot_e"].copy()

    @property
    def xdot_o(self) -> np.ndarray:
        return self._sv["xdot_o"].copy()

    @property
    def z_o(self) -> np.ndarray:
        return self._sv["z_o"].copy()

    @property
    def z_r(self) -> np.ndarray:
        return self._sv["z_r"].copy()

    @property
    def alpha(self) -> float:
        return float(self._alpha_view[0])

    @property
    def d(self) -> float:
        return float(self._d_view[0])

    @property
    def beta(self) -> float:
        return float(self._sv["beta"])

    @property
    def manipulability(self) -> float:
        return float(self._sv["manipulability"])

    @property
    def damping(self) -> float:
        return float(self._sv["damping"])

    def link_weights(self) -> np.ndarray:
        """(7,) weight of each link's remembered obstacle point: 1 just after the link was
        the closest one, falling linearly to 0 over ``other_links.memory_s``."""
        return link_weights(self._sv["mem_age"], self.params.other_links.memory_s)

    # -- tick -------------------------------------------------------------------------
    def _check(self, dt, x_d, xdot_d, collision):
        try:
            ok = math.isfinite(float(dt)) and float(dt) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise KinematicInputError(f"dt must be a finite number > 0 [s], got {dt!r}")
        if collision is not None and collision.obstacle:
            _vec(collision.p_cr, 3, "collision.p_cr")
            _vec(collision.p_co, 3, "collision.p_co")
            if not (math.isfinite(collision.d) and collision.d >= 0):
                raise KinematicInputError(f"collision.d must be finite and >= 0, got {collision.d!r}")
            if not 0 <= int(collision.links_above) <= N_JOINTS:
                raise KinematicInputError(f"collision.links_above must be in 0..7, got {collision.links_above}")
        if x_d is None:
            return self._x_hold, _ZERO3
        x_d = _vec(x_d, 3, "x_d")
        xdot_d = _ZERO3 if xdot_d is None else _vec(xdot_d, 3, "xdot_d")
        return x_d, xdot_d

    def _links(self, collision: ArmCollision) -> tuple[bool, np.ndarray, np.ndarray]:
        """(valid, link_d, link_p_co) of the collision's per-link data."""
        if not collision.has_links:
            return False, _ZERO7, _ZERO73
        link_p_co = np.asarray(collision.link_p_co, dtype=float)
        link_d = np.asarray(collision.link_d, dtype=float)
        if (
            link_d.shape == (N_JOINTS,)
            and link_p_co.shape == (N_JOINTS, 3)
            and math.isfinite(link_p_co.sum() + link_d.sum())
        ):
            return True, link_d, link_p_co
        if not self._bad_links_logged:
            self._bad_links_logged = True
            log.warning(
                "collision per-link data of shape %s / %s or not finite: ignored", link_d.shape, link_p_co.shape
            )
        return False, _ZERO7, _ZERO73

    def step(self, dt: float, x_d, xdot_d, collision: ArmCollision | None):
        """One tick of dt [s] (the caller's step: the slave's 1 / rate_hz): target x_d [m]
        (None: hold the last one), feed-forward ẋ_d [m/s] (None: 0), the arm's collision
        points (None / obstacle False: none). Returns (θ_d (7,) [rad], θ̇_d (7,) [rad/s])
        after the tick. Raises KinematicInputError on bad input, before any state changes."""
        x_d, xdot_d = self._check(dt, x_d, xdot_d, collision)
        dt = float(dt)
        if x_d is not self._x_hold:
            self._x_hold = x_d.copy()
        est = self._estimate
        if collision is None or not collision.obstacle:
            est.update(dt, None, None)
            if self._inp_clear:  # the common case: only this tick's target changes
                self._inp_dt[0] = dt
                self._inp_x_d[:] = x_d
                self._inp_xdot_d[:] = xdot_d
            else:
                self._inp[0] = (
                    dt,
                    x_d,
                    xdot_d,
                    False,
                    0.0,
                    0,
                    _ZERO3,
                    _ZERO3,
                    False,
                    _ZERO3,
                    0.0,
                    False,
                    _ZERO7,
                    _ZERO73,
                )
                self._inp_clear = True
        elif not self.avoidance:
            self._inp_clear = False
            self._inp[0] = (
                dt,
                x_d,
                xdot_d,
                True,
                float(collision.d),
                0,
                _ZERO3,
                _ZERO3,
                False,
                _ZERO3,
                0.0,
                False,
                _ZERO7,
                _ZERO73,
            )
        else:
            p_cr = np.asarray(collision.p_cr, dtype=float)
            p_co = np.asarray(collision.p_co, dtype=float)
            est.update(dt, p_cr, p_co)
            has_n = est.n is not None
            links = self._links(collision)
            self._inp_clear = False
            self._inp[0] = (
                dt,
                x_d,
                xdot_d,
                True,
                float(collision.d),
                int(collision.links_above),
                p_cr,
                p_co,
                has_n,
                est.n if has_n else _ZERO3,
                est.v_obs_n,
                *links,
            )
        self._tick(self._arm, self._prm, self._st, self._inp)
        self._q, self._dq = self._q_view.copy(), self._dq_view.copy()
        self.x_d = x_d
        return self._q, self._dq


def bench_kinematic_tick_us(repeats: int = 3000, warmup: int = 300) -> float:
    """Median wall time [µs] of one full ``step`` with everything active: a moving
    target, an obstacle near the elbow with d_r < d < d_o (so z_o, z_r, α, the parallel
    system all run), FK + Jacobians included."""
    ctl = KinematicController(KinematicParams(), ArmKinematics("right"), NATURAL_POSTURE)
    x0 = ctl.x_e.copy()
    elbow = ArmKinematics("right").joint_points(NATURAL_POSTURE)[3]
    col = ArmCollision(p_cr=elbow, p_co=elbow + np.array([0.0, 0.0, 0.2]), d=0.2, links_above=3, obstacle=True)
    times = []
    for k in range(warmup + repeats):
        t = k * 1e-3
        x = x0 + np.array([0.0, 0.05 * math.sin(2 * math.pi * t / 2.5), 0.0])
        v = np.array([0.0, 0.05 * 2 * math.pi / 2.5 * math.cos(2 * math.pi * t / 2.5), 0.0])
        t0 = time.perf_counter()
        ctl.step(1e-3, x, v, col)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[warmup:]) * 1e6
