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

Implementation: the per-joint arithmetic above, the v_dot_d filter, the NN tick
(slave.rbfnn._nn_tick) and (36) run as one compiled call (``_fused_step``) on a packed
work array, because a dozen numpy calls on 7-vectors cost more than the arithmetic;
slave.error_transform holds the same formulas in readable numpy and the reset policy,
and the tests check that the two agree.

Output torque is clipped to +-tau_max (Baxter effort limits by default); ``saturated``
says so. While a command exceeds its limit the declared envelope rho = rho(t) + lambda is
relaxed by the auxiliary system of slave/envelope_relaxation.py and given back after;
rho and eta above use the declared envelope, ``diag.rho_paper`` is the paper's (28), and
without saturation the two are equal. ``reset`` checks the first command against the
limits (the start-time feasibility check) and ``relax_events`` reports both. The torque is never non-finite: non-finite inputs raise ControllerInputError
before any state changes; a non-finite result (diverged weights) resets the network,
raises NonFiniteTorqueError, and the caller is expected to hold.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from common.errors import ConfigError, TelerobotError
from slave.envelope_relaxation import RelaxationLog, RelaxationParams, feasibility, initial_torque
from slave.error_transform import EnvelopeParams, ErrorTransform
from slave.rbfnn import PRECISIONS, RBFGrid, RBFNetworks, _nn_tick

log = logging.getLogger(__name__)

# Baxter right arm, from the URDF of example-robot-data (docs/ARCHITECTURE.md, Robot model).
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
    # [N m s/rad] velocity loop (36). With M^ = 0 each joint is ë = -(k2/M_ii)(ė + K_p e),
    # K_p ~ 2 k1 + p for the transformed loop (30), k1 for the baseline; these k2 damp the
    # transformed loop (zeta = ½√(k2/(M_ii K_p)) >= 0.91 at B's start posture), so the
    # velocity loop, not the envelope, sets the transient. Half of them left it at zeta 0.65
    # on S0 and the S0/E0 inertia coupling swung e past zero by 15 % of e(0).
    k2: float | tuple = (60.0, 60.0, 40.0, 40.0, 12.0, 12.0, 8.0)
    k_eta: float | tuple = 0.1  # [N m rad] barrier weight; the paper's (36) is 1 (see module doc)
    # Gamma_b = Q_b^-1 of (46), scalar per block. Units: [N m/rad] over the squared unit
    # of the block's multiplier (v_dot_d [rad/s^2] for M, v_d [rad/s] for C, none for G, f).
    # Tuned on the MuJoCo Baxter (experiment A): the gravity network carries the payload,
    # so it learns fast; M, C and f see products with v_d, v_dot_d whose excitation is
    # large and noisy, and at gains near G's they wound up (T_NN grew cycle by cycle to
    # +-100 N m against 15 N m wrists). Small gains let them add the dynamic part safely.
    gamma_M: float = 0.05
    gamma_C: float = 0.1
    gamma_G: float = 60.0
    gamma_f: float = 0.5
    # sigma-modification of (46); leak rate Gamma_b sigma_b [1/s]: 1e-3 for M, C, f
    # (an unexcited weight forgets in ~17 min) and 0.03 for G (~33 s).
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
    # the auxiliary system of slave/envelope_relaxation.py: the declared envelope is relaxed
    # while a commanded torque exceeds tau_max (only with error_transform on)
    relax_on_saturation: bool = True
    relax_gain: float = 1.0  # [rad/s] per unit relative excess (beta), see slave/envelope_relaxation.py
    relax_rate: float = 3.0  # [1/s] give-back rate (kappa)
    relax_max: float = 1.0  # [rad] cap of the relaxation
    # store and stream the weights in float32 (2x faster per tick, torque within ~1e-7
    # relative of float64) or float64 (equal to the literal reference to 1e-9)
    nn_precision: str = "float32"

    def __post_init__(self) -> None:
        positive = (
            "k1",
            "k2",
            "k_eta",
            "tau_max",
            "theta_spacing",
            "dtheta_spacing",
            "vd_spacing",
            "vd_dot_spacing",
            "vd_dot_cutoff_hz",
        )
        nonneg = ("gamma_M", "gamma_C", "gamma_G", "gamma_f", "sigma_M", "sigma_C", "sigma_G", "sigma_f")
        for name in positive + nonneg + ("theta_mid",):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim > 1 or a.size == 0 or not np.isfinite(a).all():
                raise ConfigError(f"DynamicParams.{name} must be finite scalar(s), got {getattr(self, name)!r}")
            if name in positive and (a <= 0).any():
                raise ConfigError(f"DynamicParams.{name} must be > 0, got {getattr(self, name)!r}")
            if name in nonneg and (a < 0).any():
                raise ConfigError(f"DynamicParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.nn_precision not in PRECISIONS:
            raise ConfigError(
                f"DynamicParams.nn_precision {self.nn_precision!r}: choose one of {', '.join(PRECISIONS)}"
            )
        for name in ("neural", "error_transform", "relax_on_saturation"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"DynamicParams.{name} must be True or False, got {getattr(self, name)!r}")
        self.envelope()  # validates delta, rho0, rho_inf, p, initial_margin, ratio_eps
        self.relaxation()  # validates relax_*

    def envelope(self) -> EnvelopeParams:
        return EnvelopeParams(
            delta=self.delta,
            rho0=self.rho0,
            rho_inf=self.rho_inf,
            p=self.p,
            initial_margin=self.initial_margin,
            ratio_eps=self.ratio_eps,
        )

    def relaxation(self) -> RelaxationParams:
        return RelaxationParams(
            enabled=self.relax_on_saturation, gain=self.relax_gain, rate=self.relax_rate, max_rad=self.relax_max
        )

    def grids(self, n: int) -> tuple[RBFGrid, RBFGrid, RBFGrid, RBFGrid]:
        z = np.zeros(n)
        return (
            RBFGrid.symmetric(_vec("theta_mid", self.theta_mid, n), _vec("theta_spacing", self.theta_spacing, n)),
            RBFGrid.symmetric(z, self.dtheta_spacing),
            RBFGrid.symmetric(z, self.vd_spacing),
            RBFGrid.symmetric(z, self.vd_dot_spacing),
        )


# the per-joint rows of the diagnostics, in the work array's order from _E on (below)
_DIAG_ROWS = (
    ("e_theta", "[rad]"),
    ("rho", "[rad] declared envelope per joint"),
    ("eta", "[-]"),
    ("v_d", "[rad/s]"),
    ("v_d_dot", "[rad/s^2]"),
    ("e_v", "[rad/s]"),
    ("tau_barrier", "[N m] k_eta P' eta / rho"),
    ("tau_nn", "[N m] T_NN (Fig. 12)"),
    ("tau", "[N m] after the clip"),
    ("rho_paper", "[rad] the paper's (28)"),
    ("relax", "[rad] rho - rho_paper this tick"),
    ("tau_cmd", "[N m] (36) before the clip"),
    ("tau_envelope", "[N m] the terms of tau_cmd that diverge at the envelope, -k2 k1 rho eta - barrier"),
)


class DynamicDiagnostics:
    """What the last step computed, for slave/state and slave/learning. The per-joint
    figures (``_DIAG_ROWS``: e_theta, rho, ..., each (n,), empty before the first step)
    are rows of one copy of the work array taken per step, read on demand: assigning
    thirteen attributes a tick cost more than the step's own arithmetic."""

    def __init__(self) -> None:
        self.rows = np.zeros((len(_DIAG_ROWS), 0))  # never mutated after a step stores it
        self.t = 0.0  # [s]
        self.relax_next_max = 0.0  # [rad] largest relaxation the next tick will have
        self.envelope_ratio = 0.0  # [-] max_i |e_i| / rho_i
        self.clipped = False  # e/rho had to be clipped this tick (envelope violation)
        self.clip_count = 0  # clipped ticks since reset
        self.saturated = False  # some |tau_i| hit tau_max


for _i, (_name, _unit) in enumerate(_DIAG_ROWS):
    setattr(DynamicDiagnostics, _name, property(lambda self, i=_i: self.rows[i], doc=f"(n,) {_unit}"))


# Rows of the per-joint work array: inputs, gains, branch/rho0, filter and relaxation
# state, outputs (from _E on: copied into the diagnostics each tick, in this order).
(
    _Q,
    _DQ,
    _QD,
    _DQD,
    _K1,
    _K2,
    _KETA,
    _TMAX,
    _LO,
    _HI,
    _RHO0,
    _VPREV,
    _APREV,
    _LAM,
    _E,
    _RHO,
    _ETA,
    _VD,
    _AD,
    _EV,
    _BAR,
    _TNN,
    _TAU,
    _RHOP,
    _RELAX,
    _TRAW,
    _TENV,
) = range(27)
_ROWS = 27
_OK, _BAD_INPUT, _BAD_TORQUE = 0, 1, 2


# The constant parameters of _fused_step, packed in one float64 array (one argument, not
# twelve: numba's dispatch costs per argument); switches are 0.0 / 1.0.
(
    _P_T0,
    _P_RHO_INF,
    _P_RATE,
    _P_EPS,
    _P_TAU_F,
    _P_TRANSFORM,
    _P_NN,
    _P_RELAX,
    _P_RELAX_RATE,
    _P_RELAX_GAIN,
    _P_RELAX_FLOOR,
    _P_RELAX_MAX,
) = range(12)


@njit(cache=True, fastmath=False, nogil=True)
def _fused_step(
    V,
    P,
    t,
    dt,
    has_prev,
    q,
    dq,
    q_d,
    dq_d,
    W,
    X,
    centres,
    inv_w2,
    Z,
    U,
    T,
    gain_dt,
    decay,
    scale,
    flags,
):
    """(28)-(30), the v_dot_d filter, the NN tick, (36) and the auxiliary system of
    slave.envelope_relaxation in one compiled call: the same formulas as ErrorTransform,
    relax_step and step's documentation, fused because a dozen numpy calls on 7-vectors
    cost more than the arithmetic. Returns _OK, or _BAD_INPUT before touching any state,
    or _BAD_TORQUE (the network has already learnt this tick). q, dq, q_d, dq_d go into
    V's input rows first; P holds the constants (_P_*)."""
    n = V.shape[1]
    for i in range(n):
        V[_Q, i] = q[i]
        V[_DQ, i] = dq[i]
        V[_QD, i] = q_d[i]
        V[_DQD, i] = dq_d[i]
    t0 = P[_P_T0]
    rho_inf = P[_P_RHO_INF]
    p_rate = P[_P_RATE]
    eps = P[_P_EPS]
    tau_f = P[_P_TAU_F]
    use_transform = P[_P_TRANSFORM] != 0.0
    use_nn = P[_P_NN] != 0.0
    use_relax = P[_P_RELAX] != 0.0
    relax_rate = P[_P_RELAX_RATE]
    relax_gain = P[_P_RELAX_GAIN]
    relax_floor = P[_P_RELAX_FLOOR]
    relax_max = P[_P_RELAX_MAX]
    for r in range(4):
        for i in range(n):
            if not np.isfinite(V[r, i]):
                return _BAD_INPUT
    decay_t = math.exp(-p_rate * max(t - t0, 0.0))
    alpha = dt / (tau_f + dt)
    clipped = False
    ratio = 0.0
    for i in range(n):
        e = V[_Q, i] - V[_QD, i]
        span = (V[_RHO0, i] - rho_inf) * decay_t
        lam = V[_LAM, i]
        rho_p = span + rho_inf
        rho = rho_p + lam  # declared envelope: the paper's (28) plus the relaxation
        rho_dot = -p_rate * span - relax_rate * lam
        if use_transform:
            lo = V[_LO, i]
            hi = V[_HI, i]
            x = e / rho
            if x <= lo + eps:
                x = lo + eps
                clipped = True
            elif x >= hi - eps:
                x = hi - eps
                clipped = True
            d_lo = x - lo
            d_hi = hi - x
            eta = math.log(d_lo / d_hi)  # (29)
            p_dot = (hi - lo) / (d_lo * d_hi)
            v_d = V[_DQD, i] - V[_K1, i] * rho * eta + (rho_dot / rho) * e  # (30)
            bar = V[_KETA, i] * p_dot * eta / rho
            # the part of (36) that grows without bound at the envelope: the barrier and
            # eta's share of -k2 e_v through (30); it drives the relaxation
            V[_TENV, i] = -V[_K2, i] * V[_K1, i] * rho * eta - bar
        else:
            eta = 0.0
            v_d = V[_DQD, i] - V[_K1, i] * e
            bar = 0.0
            V[_TENV, i] = 0.0
        a_d = V[_APREV, i]
        if has_prev:
            a_d = a_d + alpha * ((v_d - V[_VPREV, i]) / dt - a_d)
        V[_E, i] = e
        V[_RHO, i] = rho
        V[_RHOP, i] = rho_p
        V[_RELAX, i] = lam
        V[_ETA, i] = eta
        V[_VD, i] = v_d
        V[_AD, i] = a_d
        V[_EV, i] = V[_DQ, i] - v_d
        V[_BAR, i] = bar
        ratio = max(ratio, abs(e) / rho)
    if use_nn:
        for i in range(n):
            X[0, i] = V[_Q, i]
            X[1, i] = V[_DQ, i]
            X[2, i] = V[_VD, i]
            X[3, i] = V[_AD, i]
        _nn_tick(W, X, centres, inv_w2, Z, U, T, V[_EV], gain_dt, decay, scale, True, V[_TNN])
    saturated = False
    lam_max = 0.0
    keep = math.exp(-relax_rate * dt)
    for i in range(n):
        tau = V[_TNN, i] - V[_K2, i] * V[_EV, i] - V[_BAR, i]  # (36)
        if not np.isfinite(tau):
            return _BAD_TORQUE
        V[_TRAW, i] = tau
        lim = V[_TMAX, i]
        excess = 0.0
        if tau >= lim:
            excess = tau - lim
            tau = lim
            saturated = True
        elif tau <= -lim:
            excess = -lim - tau
            tau = -lim
            saturated = True
        V[_TAU, i] = tau
        if use_relax:  # the auxiliary system: lambda for the next tick
            # driven by the excess the envelope's own terms ask for (same sign as the command)
            t_env = V[_TENV, i]
            if t_env * V[_TRAW, i] > 0.0:
                excess = min(excess, abs(t_env))
            else:
                excess = 0.0
            lam = V[_LAM, i] * keep + relax_gain * dt * excess / lim
            if lam < relax_floor and excess == 0.0:
                lam = 0.0
            elif lam > relax_max:
                lam = relax_max
            V[_LAM, i] = lam
            lam_max = max(lam_max, lam)
    for i in range(n):
        V[_VPREV, i] = V[_VD, i]
        V[_APREV, i] = V[_AD, i]
    flags[0] = ratio
    flags[1] = 1.0 if clipped else 0.0
    flags[2] = 1.0 if saturated else 0.0
    flags[3] = lam_max
    return _OK


class DynamicController:
    """(29)-(46) for n joints. Call ``reset`` once with the initial state, then ``step``."""

    def __init__(self, params: DynamicParams = DynamicParams(), n: int = 7, joint_names=None) -> None:
        self.params = params
        self.n = n
        self.k1 = _vec("k1", params.k1, n)
        self.k2 = _vec("k2", params.k2, n)
        self.k_eta = _vec("k_eta", params.k_eta, n)
        self.tau_max = _vec("tau_max", params.tau_max, n)
        self.transform = ErrorTransform(params.envelope(), n)
        self.relaxation = params.relaxation()
        # relaxing needs an envelope the controller holds e in: not the baseline's
        self._use_relax = self.relaxation.enabled and params.error_transform
        self.relax_log = RelaxationLog(tuple(joint_names) if joint_names else tuple(f"joint {i}" for i in range(n)))
        self.nn = None
        if params.neural:
            self.nn = RBFNetworks(
                params.grids(n),
                gamma=(params.gamma_M, params.gamma_C, params.gamma_G, params.gamma_f),
                sigma=(params.sigma_M, params.sigma_C, params.sigma_G, params.sigma_f),
                n=n,
                precision=params.nn_precision,
            )
        self._tau_f = 1.0 / (2.0 * math.pi * params.vd_dot_cutoff_hz)  # [s]
        V = np.zeros((_ROWS, n))
        V[_K1], V[_K2], V[_KETA], V[_TMAX] = self.k1, self.k2, self.k_eta, self.tau_max
        self._V = V
        self._flags = np.zeros(4)
        self._has_prev = False
        self._dt = -1.0
        self._kernel = None
        if self.nn is None:  # dummies with the kernel's types; never read
            self._kernel_off = (
                np.zeros((n, 1)),
                np.zeros((4, n)),
                np.zeros((4, n, 3)),
                np.ones((4, n)),
                np.zeros((4, 1)),
                np.zeros((4, 1)),
                np.zeros(1),
                np.zeros(4),
                np.ones(4),
                np.ones(4),
            )
        self.diag = DynamicDiagnostics()
        self._ready = False
        self._warm_up()
        log.info("DynamicController n=%d params=%s", n, params)

    def _warm_up(self) -> None:
        """Compile (or load) the fused step now, not on the first control tick."""
        V = self._V
        saved = V.copy()
        w = None if self.nn is None else self.nn.weights()
        V[_LO], V[_HI], V[_RHO0] = -1.0, 1.0, 1.0
        self._has_prev = False
        zero = np.zeros(self.n)
        self._P = self._params()
        self._call(0.0, 1e-3, zero, zero, zero, zero)
        V[:] = saved
        if w is not None:
            self.nn.set_weights(w)

    def _params(self) -> np.ndarray:
        """_fused_step's constants (``_P_*``) as they are now (t0 changes at ``reset``)."""
        pr, rl = self.transform.params, self.relaxation
        return np.array(
            [
                self.transform.t0,
                pr.rho_inf,
                pr.p,
                pr.ratio_eps,
                self._tau_f,
                float(self.params.error_transform),
                float(self.nn is not None),
                float(self._use_relax),
                rl.rate,
                rl.gain,
                rl.floor,
                rl.max_rad,
            ]
        )

    def _call(self, t: float, dt: float, q, dq, q_d, dq_d) -> int:
        if self.nn is not None:
            if dt != self._dt or self._kernel is None:
                self._kernel = self.nn.kernel_args(dt)
                self._dt = dt
            k = self._kernel
        else:
            k = self._kernel_off
        return _fused_step(self._V, self._P, t, dt, self._has_prev, q, dq, q_d, dq_d, *k, self._flags)

    def reset(self, t0: float, q, q_d) -> None:
        """Start (or restart) at time t0 [s]: branches and rho0 from e(0) = q - q_d.
        Learnt weights are kept; ``clear_weights`` drops them."""
        q = self._check("q", q)
        q_d = self._check("q_d", q_d)
        if not math.isfinite(t0):
            raise ControllerInputError(f"t0 must be finite, got {t0!r}")
        self.transform.reset(t0, q - q_d)
        self._P = self._params()
        V = self._V
        V[_LO], V[_HI], V[_RHO0] = self.transform.lo, self.transform.hi, self.transform.rho0
        V[_VPREV] = 0.0
        V[_APREV] = 0.0
        V[_LAM] = 0.0
        self._has_prev = False
        self._ready = True
        self.relax_log.reset()
        if self._use_relax:
            tr = self.transform
            tau0 = initial_torque(
                q - q_d, tr.rho0, tr.params.rho_inf, tr.params.p, tr.lo, tr.hi, self.k1, self.k2, self.k_eta
            )
            ev = feasibility(tau0, self.tau_max, self.relax_log.joint_names)
            if ev is not None:
                log.info("%s", ev.detail)  # also a slave/event (relax, infeasible start)
                self.relax_log.pending.append(ev)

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
        if not (dt > 0.0 and math.isfinite(dt) and math.isfinite(t)):
            raise ControllerInputError(f"need finite t and finite dt > 0, got t={t!r} dt={dt!r}")
        n = self.n
        f64 = np.float64  # no copies of float arrays: the step copies them into its work array
        q, dq, q_d, dq_d = np.asarray(q, f64), np.asarray(dq, f64), np.asarray(q_d, f64), np.asarray(dq_d, f64)
        if not (q.shape == dq.shape == q_d.shape == dq_d.shape == (n,)):
            for name, v in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d)):
                self._check(name, v)
        V = self._V
        code = self._call(t, dt, q, dq, q_d, dq_d)
        if code == _BAD_INPUT:
            for name, v in (("q", q), ("dq", dq), ("q_d", q_d), ("dq_d", dq_d)):
                self._check(name, v)
            raise ControllerInputError("non-finite input")  # pragma: no cover (the loop raises)
        if code == _BAD_TORQUE:
            self.clear_weights()
            log.error("non-finite torque (tau_nn %s); network reset", V[_TNN])
            raise NonFiniteTorqueError("non-finite torque; network weights reset")
        self._has_prev = True
        f = self._flags
        clipped = f[1] != 0.0
        if clipped:
            self.transform.clip_count += 1
        d = self.diag
        d.t = t
        d.rows = rows = V[_E:].copy()  # one copy per tick; never mutated later
        d.envelope_ratio = float(f[0])
        d.clipped = clipped
        d.clip_count = self.transform.clip_count
        d.saturated = f[2] != 0.0
        d.relax_next_max = float(f[3])
        if d.relax_next_max > 0.0 or self.relax_log.open:  # the common path: one compare
            self.relax_log.update(t, d.relax, V[_LAM], d.tau_cmd, self.tau_max)
        return rows[_TAU - _E].copy()

    def relax_events(self) -> list:
        """Relaxation events since the last call (slave.envelope_relaxation.RelaxEvent)."""
        return self.relax_log.drain()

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

    def learning_snapshot(self) -> tuple[np.ndarray, dict[str, float], np.ndarray]:
        """(tau_nn, weight_norms, wg_column_norms) for slave/learning, one weight pass."""
        if self.nn is None:
            return self.diag.tau_nn.copy(), self.weight_norms(), np.zeros(self.n)
        norms, wg = self.nn.norms()
        return self.diag.tau_nn.copy(), norms, wg
