"""Dynamic-level controller of Yang et al. 2017, section IV: (29), (30), (36), (46).

Per tick, with e_theta = theta - theta_d:

    eta   = P(e_theta / rho)                                     (29)
    v_d   = -k1 rho eta + dtheta_d + (rho_dot / rho) e_theta       (30)
    e_v   = dtheta - v_d
    tau   = -k2 e_v + T_NN - k_eta P'(eta) eta / rho                (36)
    T_NN  = M^ v_dot_d + C^ v_d + G^ + f^, learnt by (46)          (42)

``error_transform=False`` (the paper's baseline): v_d = dtheta_d - k1 e_theta and no
barrier term. ``neural=False``: T_NN = 0 and no learning.

k_eta [N m rad] scales V1 = k_eta/2 eta^T eta; the paper's (36) is k_eta = 1. Any
k_eta > 0 cancels the cross term of (33) in V' exactly the same way, and it fixes the
unit mismatch of P' eta / rho [1/rad] in a torque. The default is much smaller than 1:
near x = 0, P' eta / rho ~ 4 e / rho^2, i.e. a stiffness of 4 k_eta / rho_inf^2 =
1e4 k_eta N m/rad at rho_inf = 0.02 rad, which at k_eta = 1 is beyond what a 1 kHz
loop can hold on the wrist (I ~ 0.04 kg m^2). The barrier still diverges at the
envelope, so the guarantee is unchanged.

v_dot_d (needed by M^ v_dot_d and by Z_vdot) is the finite difference of v_d through a
first-order low-pass of cut-off ``vd_dot_cutoff_hz``; it is zero on the first tick after
``reset``. The finite difference is taken on the already-computed v_d, so it includes
the rho/eta dynamics exactly as (30) defines them.

Sign conventions: e_theta = theta - theta_d, e_v = dtheta - v_d; tau positive along the
joint axis as the plant (35) sees it. Learning decreases e_v: see slave/rbfnn.py.

Output torque is clipped to +-tau_max (Baxter effort limits by default); ``saturated``
says so. The torque is never non-finite: non-finite inputs raise ControllerInputError
before any state changes; a non-finite result (diverged weights) resets the network,
raises NonFiniteTorqueError, and the caller is expected to hold.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from common.errors import ConfigError, TelerobotError
from slave.error_transform import EnvelopeParams, ErrorTransform
from slave.rbfnn import RBFGrid, RBFNetworks

log = logging.getLogger(__name__)

# Baxter right arm, from the URDF of example-robot-data (DESIGN.md section 4).
BAXTER_Q_LOWER = (-1.7017, -2.147, -3.0542, -0.05, -3.059, -1.5708, -3.059)  # [rad]
BAXTER_Q_UPPER = (1.7017, 1.047, 3.0542, 2.618, 3.059, 2.094, 3.059)  # [rad]
BAXTER_EFFORT = (50.0, 50.0, 50.0, 50.0, 15.0, 15.0, 15.0)  # [N m]
_MID = tuple(round(0.5 * (a + b), 4) for a, b in zip(BAXTER_Q_LOWER, BAXTER_Q_UPPER))
_QUARTER = tuple(round(0.25 * (b - a), 4) for a, b in zip(BAXTER_Q_LOWER, BAXTER_Q_UPPER))


class ControllerInputError(TelerobotError, ValueError):
    """A step() input is non-finite, of the wrong shape, or dt <= 0; state untouched."""


class NonFiniteTorqueError(TelerobotError, ArithmeticError):
    """The torque came out non-finite; the network was reset. Hold the arm."""


def _vec(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ConfigError(f"DynamicParams.{name} must be a scalar or {n} values, got shape {a.shape}")
    return a


@dataclass(frozen=True)
class DynamicParams:
    """Gains and switches of the dynamic level; scalars or one value per joint."""

    k1: float | tuple = 5.0  # [1/s] position loop (30); the loop gain is ~2 k1 at delta=1
    k2: float | tuple = (30.0, 30.0, 20.0, 20.0, 6.0, 6.0, 4.0)  # [N m s/rad] velocity loop (36)
    k_eta: float | tuple = 0.1  # [N m rad] barrier weight; the paper's (36) is 1 (see module doc)
    # Gamma_b = Q_b^-1 of (46), scalar per block. Units: [N m/rad] over the squared unit
    # of the block's multiplier (v_dot_d [rad/s^2] for M, v_d [rad/s] for C, none for G, f).
    gamma_M: float = 0.5
    gamma_C: float = 1.0
    gamma_G: float = 20.0
    gamma_f: float = 5.0
    # sigma-modification of (46); leak rate Gamma_b sigma_b [1/s] = 0.01 by default, i.e.
    # an unexcited weight forgets with a 100 s time constant.
    sigma_M: float = 0.02
    sigma_C: float = 0.01
    sigma_G: float = 0.0005
    sigma_f: float = 0.002
    # envelope (28) and transform options
    delta: float = 1.0  # [-]
    rho0: float = 0.15  # [rad]
    rho_inf: float = 0.02  # [rad]
    p: float = 1.5  # [1/s]
    initial_margin: float = 1.2  # [-] rho0_i >= margin |e_i(0)|
    ratio_eps: float = 1e-3  # [-] clip of e/rho away from the interval ends
    vd_dot_cutoff_hz: float = 20.0  # [Hz] low-pass on the finite difference of v_d
    tau_max: float | tuple = BAXTER_EFFORT  # [N m] output clip
    # RBF grids (23): theta centres mid +- spacing, width = spacing; others around 0.
    theta_mid: float | tuple = _MID  # [rad]
    theta_spacing: float | tuple = _QUARTER  # [rad]
    dtheta_spacing: float = 1.0  # [rad/s]
    vd_spacing: float = 1.0  # [rad/s]
    vd_dot_spacing: float = 2.0  # [rad/s^2]
    neural: bool = True
    error_transform: bool = True

    def __post_init__(self) -> None:
        positive = ("k1", "k2", "k_eta", "tau_max", "theta_spacing", "dtheta_spacing",
                    "vd_spacing", "vd_dot_spacing", "vd_dot_cutoff_hz")
        nonneg = ("gamma_M", "gamma_C", "gamma_G", "gamma_f", "sigma_M", "sigma_C", "sigma_G", "sigma_f")
        for name in positive + nonneg + ("theta_mid",):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim > 1 or a.size == 0 or not np.isfinite(a).all():
                raise ConfigError(f"DynamicParams.{name} must be finite scalar(s), got {getattr(self, name)!r}")
            if name in positive and (a <= 0).any():
                raise ConfigError(f"DynamicParams.{name} must be > 0, got {getattr(self, name)!r}")
            if name in nonneg and (a < 0).any():
                raise ConfigError(f"DynamicParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("neural", "error_transform"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"DynamicParams.{name} must be True or False, got {getattr(self, name)!r}")
        self.envelope()  # validates delta, rho0, rho_inf, p, initial_margin, ratio_eps

    def envelope(self) -> EnvelopeParams:
        return EnvelopeParams(delta=self.delta, rho0=self.rho0, rho_inf=self.rho_inf, p=self.p,
                              initial_margin=self.initial_margin, ratio_eps=self.ratio_eps)

    def grids(self, n: int) -> tuple[RBFGrid, RBFGrid, RBFGrid, RBFGrid]:
        z = np.zeros(n)
        return (RBFGrid.symmetric(_vec("theta_mid", self.theta_mid, n), _vec("theta_spacing", self.theta_spacing, n)),
                RBFGrid.symmetric(z, self.dtheta_spacing),
                RBFGrid.symmetric(z, self.vd_spacing),
                RBFGrid.symmetric(z, self.vd_dot_spacing))


@dataclass
class DynamicDiagnostics:
    """What the last step computed, for slave/state and slave/learning."""

    t: float = 0.0  # [s]
    e_theta: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [rad]
    rho: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [rad] per joint
    eta: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [-]
    v_d: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [rad/s]
    v_d_dot: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [rad/s^2]
    e_v: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [rad/s]
    tau_nn: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [N m] T_NN (Fig. 12)
    tau_barrier: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [N m] k_eta P' eta / rho
    tau: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [N m] after the clip
    envelope_ratio: float = 0.0  # [-] max_i |e_i| / rho_i
    clipped: bool = False  # e/rho had to be clipped this tick (envelope violation)
    clip_count: int = 0  # clipped ticks since reset
    saturated: bool = False  # some |tau_i| hit tau_max


class DynamicController:
    """(29)-(46) for n joints. Call ``reset`` once with the initial state, then ``step``."""

    def __init__(self, params: DynamicParams = DynamicParams(), n: int = 7) -> None:
        self.params = params
        self.n = n
        self.k1 = _vec("k1", params.k1, n)
        self.k2 = _vec("k2", params.k2, n)
        self.k_eta = _vec("k_eta", params.k_eta, n)
        self.tau_max = _vec("tau_max", params.tau_max, n)
        self.transform = ErrorTransform(params.envelope(), n)
        self.nn = None
        if params.neural:
            self.nn = RBFNetworks(params.grids(n),
                                  gamma=(params.gamma_M, params.gamma_C, params.gamma_G, params.gamma_f),
                                  sigma=(params.sigma_M, params.sigma_C, params.sigma_G, params.sigma_f), n=n)
        self._tau_f = 1.0 / (2.0 * math.pi * params.vd_dot_cutoff_hz)  # [s]
        self._v_d_prev = None
        self._a_d = np.zeros(n)
        self._zero = np.zeros(n)
        self.diag = DynamicDiagnostics()
        self._ready = False
        log.info("DynamicController n=%d params=%s", n, params)

    def reset(self, t0: float, q, q_d) -> None:
        """Start (or restart) at time t0 [s]: branches and rho0 from e(0) = q - q_d.
        Learnt weights are kept; ``clear_weights`` drops them."""
        q = self._check("q", q)
        q_d = self._check("q_d", q_d)
        if not math.isfinite(t0):
            raise ControllerInputError(f"t0 must be finite, got {t0!r}")
        self.transform.reset(t0, q - q_d)
        self._v_d_prev = None
        self._a_d = np.zeros(self.n)
        self._ready = True

    def clear_weights(self) -> None:
        if self.nn is not None:
            self.nn.reset()

    def _check(self, name: str, v) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (self.n,):
            raise ControllerInputError(f"{name} must have shape ({self.n},), got {a.shape}")
        if not np.isfinite(a).all():
            raise ControllerInputError(f"{name} is not finite: {a}")
        return a

    def step(self, t: float, dt: float, q, dq, q_d, dq_d) -> np.ndarray:
        """Joint torque (n,) [N m] for state (q [rad], dq [rad/s]) and reference (q_d, dq_d)."""
        if not self._ready:
            raise ControllerInputError("DynamicController.step before reset")
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        q_d = np.asarray(q_d, dtype=np.float64)
        dq_d = np.asarray(dq_d, dtype=np.float64)
        # one cheap scalar test on the hot path; the detailed check only when it fails
        if not (math.isfinite(q.sum() + dq.sum() + q_d.sum() + dq_d.sum()) and dt > 0.0 and math.isfinite(dt + t)
                and q.shape == dq.shape == q_d.shape == dq_d.shape == (self.n,)):
            for name, v in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d)):
                self._check(name, v)
            raise ControllerInputError(f"need finite t and finite dt > 0, got t={t!r} dt={dt!r}")
        p = self.params
        e = q - q_d
        rho, rho_dot = self.transform.rho(t)
        if p.error_transform:
            eta, p_dot, _, clipped = self.transform.transform(e, rho)
            v_d = dq_d - self.k1 * rho * eta + (rho_dot / rho) * e
            barrier = self.k_eta * p_dot * eta / rho
        else:
            eta = self._zero
            clipped = False
            v_d = dq_d - self.k1 * e
            barrier = self._zero
        if self._v_d_prev is None:
            a_d = self._a_d
        else:
            alpha = dt / (self._tau_f + dt)
            a_d = self._a_d + alpha * ((v_d - self._v_d_prev) / dt - self._a_d)
        e_v = dq - v_d
        if self.nn is not None:
            tau_nn = self.nn.tick(q, dq, v_d, a_d, e_v, dt)
        else:
            tau_nn = self._zero
        tau = tau_nn - self.k2 * e_v - barrier
        if not math.isfinite(tau.sum()):
            self.clear_weights()
            log.error("non-finite torque %s (tau_nn %s); network reset", tau, tau_nn)
            raise NonFiniteTorqueError(f"non-finite torque {tau}; network weights reset")
        self._v_d_prev = v_d
        self._a_d = a_d
        out = np.clip(tau, -self.tau_max, self.tau_max)
        d = self.diag
        d.t = t
        d.e_theta = e
        d.rho = rho
        d.eta = eta
        d.v_d = v_d
        d.v_d_dot = a_d
        d.e_v = e_v
        d.tau_nn = tau_nn
        d.tau_barrier = barrier
        d.tau = out
        d.envelope_ratio = float(np.max(np.abs(e) / rho))
        d.clipped = clipped
        d.clip_count = self.transform.clip_count
        d.saturated = bool((np.abs(tau) >= self.tau_max).any())
        return out

    # on demand (each costs a pass over the weights): publish at 10 Hz, not 1 kHz
    def weight_norms(self) -> dict[str, float]:
        """Frobenius norm per network, keys 'M', 'C', 'G', 'f' (zeros when neural is off)."""
        if self.nn is None:
            return {b: 0.0 for b in ("M", "C", "G", "f")}
        return self.nn.block_norms()

    def wg_column_norms(self) -> np.ndarray:
        """|column i of W_G| per joint (Fig. 15)."""
        if self.nn is None:
            return np.zeros(self.n)
        return self.nn.wg_column_norms()
