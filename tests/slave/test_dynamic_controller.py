"""Dynamic controller (29)/(30)/(36)/(46) on a small test plant of our own.

Plant: 7 decoupled joints, I_i qdd + b qd + d_i(q) = sat(tau), with Baxter-like joint
inertias (the diagonal of M at the authors' posture, from the URDF), URDF damping 0.7,
and an unknown gravity/payload-like torque d(q) the controller never sees (the sim
compensates nominal gravity; the payload is what is left). Semi-implicit Euler, 1 ms.
Tolerances are stated at each assertion; no timing asserts.
"""

import numpy as np
import pytest

from common.errors import ConfigError
from slave.dynamic_controller import ControllerInputError, DynamicController, DynamicParams, NonFiniteTorqueError

I = np.array([1.6, 1.1, 0.8, 0.7, 0.09, 0.09, 0.04])  # [kg m^2]
B = 0.7  # [N m s/rad]
TAU_MAX = np.array([50, 50, 50, 50, 15, 15, 15.0])  # [N m]
Q0 = np.array([0.08, -1.0, 1.19, 1.94, -0.67, 1.03, -0.5])  # [rad]
LOAD = np.array([3.0, 15.0, 6.0, 10.0, 1.0, 1.0, 0.3])  # [N m]
DT = 1e-3  # [s]
PERIOD = 2.5  # [s]


def simulate(params, duration, ref, disturbance, q_init=Q0, dt=DT):
    """Returns (t, e (N,7), rho (N,7), ctrl)."""
    c = DynamicController(params)
    q, dq = np.array(q_init, float), np.zeros(7)
    q_d0, _ = ref(0.0)
    c.reset(0.0, q, q_d0)
    n = int(round(duration / dt))
    es, rhos = np.empty((n, 7)), np.empty((n, 7))
    for k in range(n):
        t = k * dt
        q_d, dq_d = ref(t)
        tau = c.step(t, dt, q, dq, q_d, dq_d)
        assert np.isfinite(tau).all() and (np.abs(tau) <= TAU_MAX).all()
        es[k], rhos[k] = q - q_d, c.diag.rho
        acc = (np.clip(tau, -TAU_MAX, TAU_MAX) - B * dq - disturbance(q)) / I
        dq = dq + dt * acc
        q = q + dt * dq
    return np.arange(n) * dt, es, rhos, c


def periodic(t, amp=0.3):
    w = 2 * np.pi / PERIOD
    return Q0 + amp * np.sin(w * t), np.full(7, amp * w * np.cos(w * t))


def fixed(t):
    return Q0, np.zeros(7)


def payload(q):
    return LOAD * np.cos(q)


def cycle_rms(e):
    per = int(round(PERIOD / DT))
    return np.array([np.sqrt((e[i * per : (i + 1) * per] ** 2).mean()) for i in range(len(e) // per)])


@pytest.mark.slow
def test_constant_unknown_torque_is_learnt():
    d = np.array([2.0, -12.0, 5.0, -8.0, 1.0, -1.0, 0.3])  # [N m]
    _, e_nn, _, c = simulate(DynamicParams(), 6.0, fixed, lambda q: d)
    _, e_pd, _, _ = simulate(DynamicParams(neural=False), 6.0, fixed, lambda q: d)
    last = slice(-1000, None)
    # T_NN approaches the missing torque (within 5 % of its size per joint)
    assert np.allclose(c.diag.tau_nn, d, rtol=0.05, atol=0.05)
    # and the steady error is at least 10x smaller than without learning
    assert (np.abs(e_nn[last]).max(axis=0) < 0.1 * np.abs(e_pd[last]).max(axis=0)).all()


# learning gains for this decoupled test plant (the defaults are tuned on the MuJoCo arm,
# whose M, C, f excitation is much larger)
PLANT_GAINS = dict(gamma_M=0.5, gamma_C=1.0, gamma_G=20.0, gamma_f=5.0)


@pytest.mark.slow
def test_error_falls_cycle_by_cycle_on_periodic_reference():
    _, e, _, c = simulate(DynamicParams(**PLANT_GAINS), 5 * PERIOD, periodic, payload)
    _, e_pd, _, _ = simulate(DynamicParams(neural=False), 5 * PERIOD, periodic, payload)
    r, r_pd = cycle_rms(e), cycle_rms(e_pd)
    assert (np.diff(r) < 0).all(), r  # strictly falling, cycle by cycle
    assert r[-1] < 0.1 * r_pd[-1], (r, r_pd)  # learning beats the same loop without it 10x
    assert c.diag.clip_count == 0 and c.diag.envelope_ratio < 1
    norms = c.weight_norms()
    assert set(norms) == {"M", "C", "G", "f"} and all(np.isfinite(v) and v > 0 for v in norms.values())
    assert c.wg_column_norms().shape == (7,) and (c.wg_column_norms() > 0).all()
    tau_nn, norms2, wg = c.learning_snapshot()
    assert np.array_equal(tau_nn, c.diag.tau_nn) and np.array_equal(wg, c.wg_column_norms())
    assert norms2 == pytest.approx(norms, rel=1e-12)


@pytest.mark.parametrize("delta", [1.0, 0.5])
def test_error_stays_inside_envelope_from_nonzero_initial_error(delta):
    e0 = np.array([0.1, -0.12, 0.05, -0.05, 0.08, -0.1, 0.12])  # [rad], all < rho0 / 1.2
    params = DynamicParams(delta=delta)
    _, e, rho, c = simulate(params, 4.0, periodic, payload, q_init=Q0 + e0)
    pos = e0 >= 0
    lo = np.where(pos, -delta, -1.0) * rho  # (32)
    hi = np.where(pos, 1.0, delta) * rho
    assert ((e > lo) & (e < hi)).all()
    assert c.diag.clip_count == 0
    assert np.allclose(rho[0], params.rho0)  # rho0 not raised: |e(0)| < rho0 / margin


def test_initial_error_larger_than_rho0_is_still_guaranteed():
    e0 = np.array([0.3, -0.25, 0.0, 0.2, -0.3, 0.25, -0.2])  # [rad] > rho0 = 0.15 on most joints
    _, e, rho, c = simulate(DynamicParams(), 3.0, fixed, payload, q_init=Q0 + e0)
    assert np.allclose(rho[0], np.maximum(0.15, 1.2 * np.abs(e0)))  # the documented policy
    assert (np.abs(e) < rho).all() and c.diag.clip_count == 0
    assert (np.abs(e[-1]) < 0.02).all()  # inside rho_inf at the end


def test_transform_off_is_the_papers_baseline():
    p = DynamicParams(error_transform=False, neural=False, k1=4.0)
    c = DynamicController(p)
    q, q_d = Q0 + 0.01, Q0
    c.reset(0.0, q, q_d)
    dq, dq_d = np.full(7, 0.2), np.full(7, 0.1)
    tau = c.step(0.0, DT, q, dq, q_d, dq_d)
    v_d = dq_d - 4.0 * (q - q_d)
    assert np.allclose(c.diag.v_d, v_d, atol=1e-15)
    assert not c.diag.tau_barrier.any() and not c.diag.tau_nn.any()
    assert np.allclose(tau, np.clip(-c.k2 * (dq - v_d), -TAU_MAX, TAU_MAX), atol=1e-12)
    assert c.weight_norms() == {"M": 0.0, "C": 0.0, "G": 0.0, "f": 0.0}


def test_transform_on_matches_equations_30_and_36():
    p = DynamicParams(neural=False)
    c = DynamicController(p)
    e0 = np.linspace(-0.05, 0.05, 7)
    c.reset(1.0, Q0 + e0, Q0)
    t = 1.4
    dq, dq_d = np.full(7, 0.1), np.full(7, -0.1)
    tau = c.step(t, DT, Q0 + e0, dq, Q0, dq_d)
    rho = (0.15 - 0.02) * np.exp(-1.5 * 0.4) + 0.02
    rho_dot = -1.5 * (0.15 - 0.02) * np.exp(-1.5 * 0.4)
    x = e0 / rho
    lo, hi = np.where(e0 >= 0, -1.0, -1.0), np.where(e0 >= 0, 1.0, 1.0)
    eta = np.log((x - lo) / (hi - x))
    p_dot = 1 / (x - lo) + 1 / (hi - x)
    v_d = -p.k1 * rho * eta + dq_d + rho_dot / rho * e0
    assert np.allclose(c.diag.v_d, v_d, atol=1e-12)
    expected = -c.k2 * (dq - v_d) - p.k_eta * p_dot * eta / rho
    assert np.allclose(tau, np.clip(expected, -TAU_MAX, TAU_MAX), atol=1e-9)
    assert c.diag.envelope_ratio == pytest.approx(np.abs(x).max())


def test_non_finite_input_raises_and_leaves_state():
    c = DynamicController(DynamicParams())
    with pytest.raises(ControllerInputError):
        c.step(0.0, DT, Q0, np.zeros(7), Q0, np.zeros(7))  # before reset
    c.reset(0.0, Q0, Q0)
    c.step(0.0, DT, Q0, np.zeros(7), Q0, np.zeros(7))
    w = c.nn.weights()
    bad = np.zeros(7)
    bad[3] = np.nan
    for args in [
        (Q0, bad, Q0, np.zeros(7)),
        (Q0 + bad, np.zeros(7), Q0, np.zeros(7)),
        (Q0, np.zeros(7), Q0, np.full(7, np.inf)),
    ]:
        with pytest.raises(ControllerInputError):
            c.step(0.001, DT, *args)
    with pytest.raises(ControllerInputError):
        c.step(0.001, 0.0, Q0, np.zeros(7), Q0, np.zeros(7))
    with pytest.raises(ControllerInputError):
        c.step(0.001, DT, Q0[:6], np.zeros(6), Q0[:6], np.zeros(6))
    assert np.array_equal(c.nn.weights(), w)
    assert np.isfinite(c.step(0.001, DT, Q0, np.zeros(7), Q0, np.zeros(7))).all()


def test_diverged_weights_raise_typed_error_and_reset_network():
    c = DynamicController(DynamicParams())
    c.reset(0.0, Q0, Q0)
    w = c.nn.weights()
    w[2, 5] = np.inf  # what a diverged learning law would leave
    c.nn.set_weights(w)
    with pytest.raises(NonFiniteTorqueError):
        c.step(0.0, DT, Q0, np.zeros(7), Q0, np.zeros(7))
    assert not c.nn.weights().any()
    assert np.isfinite(c.step(0.001, DT, Q0, np.zeros(7), Q0, np.zeros(7))).all()


@pytest.mark.parametrize(
    "kw",
    [
        dict(k1=-1.0),
        dict(k2=0.0),
        dict(gamma_G=-1.0),
        dict(sigma_f=-0.1),
        dict(neural=1),
        dict(error_transform="yes"),
        dict(rho0=0.01),
        dict(k2=(1.0, float("nan"))),
        dict(vd_dot_cutoff_hz=0.0),
        dict(p=0.0),
    ],
)
def test_bad_params_raise_config_error(kw):
    with pytest.raises(ConfigError):
        DynamicParams(**kw)


def test_per_joint_lengths_checked_against_n():
    with pytest.raises(ConfigError):
        DynamicController(DynamicParams(k2=(1.0, 2.0, 3.0)), n=7)
    c = DynamicController(
        DynamicParams(neural=False, k2=(1.0, 2.0), tau_max=10.0, theta_mid=0.0, theta_spacing=1.0), n=2
    )
    c.reset(0.0, np.zeros(2), np.zeros(2))
    assert c.step(0.0, DT, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)).shape == (2,)


def test_fused_step_agrees_with_readable_error_transform():
    """The compiled step computes (29)/(30) like slave.error_transform does (1e-12)."""
    from slave.error_transform import ErrorTransform

    p = DynamicParams(neural=False, delta=0.7)
    c = DynamicController(p)
    rng = np.random.default_rng(11)
    e0 = rng.uniform(-0.1, 0.1, 7)
    c.reset(0.0, Q0 + e0, Q0)
    et = ErrorTransform(p.envelope(), 7)
    et.reset(0.0, e0)
    for k, t in enumerate([0.0, 0.3, 1.1]):
        e = e0 * (1 - 0.3 * k)
        c.step(t, DT, Q0 + e, np.zeros(7), Q0, np.zeros(7))
        rho, rho_dot = et.rho(t)
        eta, p_dot, _, _ = et.transform(e, rho)
        assert np.allclose(c.diag.rho, rho, atol=1e-12, rtol=0)
        assert np.allclose(c.diag.eta, eta, atol=1e-12, rtol=0)
        assert np.allclose(c.diag.tau_barrier, p.k_eta * p_dot * eta / rho, atol=1e-9, rtol=1e-12)
        assert np.allclose(c.diag.v_d, -p.k1 * rho * eta + rho_dot / rho * e, atol=1e-12, rtol=0)


def test_compiled_step_releases_the_gil():
    # The 1 kHz step must not hold the GIL for its ~0.1 ms: Zenoh's receive callbacks
    # (which stamp the arrival time) would wait for it and the latency tail would grow.
    from slave.dynamic_controller import _fused_step
    from slave.rbfnn import _nn_tick

    assert _fused_step.targetoptions.get("nogil") and _nn_tick.targetoptions.get("nogil")
