"""RBF networks: Kronecker features vs (23), fast kernel vs the literal (38)-(46).

Tolerances: features 1e-14 absolute (values <= 1); float64 kernel vs reference 1e-9
absolute on torques (|tau| ~ 1-10 N m) and weights after several learning ticks; the
float32 store (the default) within F32_REL of the largest |value| (float32 carries ~6e-8
relative; measured ~6e-8 on torques and ~3e-7 on weights after 12 strongly leaking ticks).
"""

import numpy as np
import pytest

from common.errors import ConfigError
from slave.rbfnn import RBFGrid, RBFNetworks, ReferenceNetworks, bench, default_grids

N = 7
GAMMA = (0.7, 1.3, 20.0, 5.0)
SIGMA = (0.02, 0.01, 0.0005, 0.002)
F32_REL = 3e-6


def test_kron_features_equal_explicit_gaussians():
    rng = np.random.default_rng(0)
    grid = RBFGrid(centres=np.sort(rng.normal(0, 1, (N, 3)), axis=1), widths=rng.uniform(0.5, 2.0, N))
    assert grid.size == 3**N == 2187
    for _ in range(5):
        x = rng.normal(0, 1, N)
        assert np.allclose(grid.features(x), grid.features_reference(x), atol=1e-14, rtol=0)


def test_feature_vector_length_and_weight_count():
    net = RBFNetworks(default_grids(N), GAMMA, SIGMA, n=N)
    l = 2187
    assert net.shape == (N, 3 * N * l + 5 * l) == (7, 56862)
    assert net.size == 398034 and net.precision == "float32"
    w = net.weights()
    assert w.dtype == np.float64 and not w.any()  # weights initialised to zero


def _inputs(rng):
    return (
        rng.normal(0.0, 0.8, N),
        rng.normal(0.0, 0.5, N),
        rng.normal(0.0, 0.5, N),
        rng.normal(0.0, 1.5, N),
        rng.normal(0.0, 0.3, N),
    )


def _compare_with_reference(precision, gamma, sigma, dt, ticks, seed):
    """Drive the fast kernel and the literal (38)-(46) with the same inputs; return the
    worst torque and weight differences relative to the largest |value| seen."""
    rng = np.random.default_rng(seed)
    grids = default_grids(N, theta_mid=0.2, theta_spacing=0.9)
    fast = RBFNetworks(grids, gamma, sigma, n=N, precision=precision)
    ref = ReferenceNetworks(grids, n=N)
    w0 = rng.normal(0.0, 0.05, fast.shape)
    fast.set_weights(w0)
    ref.load_rows(fast.weights())  # the store's rounding of w0: both start equal
    assert np.array_equal(ref.to_rows(), fast.weights())
    d_tau = d_w = 0.0
    for _ in range(ticks):
        th, dth, vd, ad, ev = _inputs(rng)
        out_ref = ref.forward(th, dth, vd, ad)
        ref.update(th, dth, vd, ad, ev, dt, gamma, sigma)
        tau = fast.tick(th, dth, vd, ad, ev, dt)  # forward with the OLD weights, then (46)
        d_tau = max(d_tau, np.abs(tau - out_ref["tau_nn"]).max())
        d_w = max(d_w, np.abs(fast.weights() - ref.to_rows()).max())
    scale_tau = max(1.0, np.abs(out_ref["tau_nn"]).max())
    return fast, ref, d_tau, d_w, scale_tau, np.abs(ref.to_rows()).max()


def test_fast_kernel_matches_reference_forward_and_update():
    fast, ref, d_tau, d_w, _, _ = _compare_with_reference("float64", GAMMA, SIGMA, 1e-3, 4, 42)
    assert d_tau < 1e-9 and d_w < 1e-9
    # the structural zeros of (39) stay zero in the reference
    assert not (ref.W_G * (1 - ref.mask_G)).any() and not (ref.W_f * (1 - ref.mask_f)).any()
    # norms agree with the explicit matrices (Fig. 15: columns of W_G)
    assert np.allclose(fast.wg_column_norms(), np.linalg.norm(ref.W_G, axis=0), rtol=1e-12)
    norms = fast.block_norms()
    for b, W in zip("MCGf", (ref.W_M, ref.W_C, ref.W_G, ref.W_f)):
        assert norms[b] == pytest.approx(np.linalg.norm(W), rel=1e-12)


def test_strong_leak_folds_the_block_scale_without_changing_the_weights():
    # Gamma sigma dt = 0.1 per tick: each block's scale falls below 0.5 after 7 ticks and is
    # folded back into the store; 12 ticks cross that point once, the result must not move.
    gamma, sigma = (1.0, 2.0, 4.0, 5.0), (10.0, 5.0, 2.5, 2.0)
    _, _, d_tau, d_w, _, _ = _compare_with_reference("float64", gamma, sigma, 1e-2, 12, 1)
    assert d_tau < 1e-9 and d_w < 1e-9


@pytest.mark.parametrize(
    "gamma,sigma,dt,ticks", [(GAMMA, SIGMA, 1e-3, 4), ((1.0, 2.0, 4.0, 5.0), (10.0, 5.0, 2.5, 2.0), 1e-2, 12)]
)
def test_float32_store_matches_reference_to_float32_precision(gamma, sigma, dt, ticks):
    fast, _, d_tau, d_w, s_tau, s_w = _compare_with_reference("float32", gamma, sigma, dt, ticks, 42)
    assert d_tau < F32_REL * s_tau and d_w < F32_REL * s_w, (d_tau, s_tau, d_w, s_w)
    assert d_tau > 0.0  # it really ran in float32 (float64 would agree to ~1e-15)
    norms = fast.block_norms()
    assert all(np.isfinite(v) for v in norms.values())


def _tree_dot(u, z):
    """_dot's pairwise order in float64: products, folds t[:h] += t[h:2h] to 16, odd ends peeled."""
    t = u.astype(np.float64) * z.astype(np.float64)
    tail, m = 0.0, len(t)
    while m > 16:
        if m % 2:
            m -= 1
            tail += t[m]
        h = m // 2
        t[:h] = t[:h] + t[h : 2 * h]
        m = h
    s = 0.0
    for v in t[:m]:
        s += v
    return s + tail


def _exact_order_tick(net, th, dth, vd, ad, ev, dt):
    """The kernel's arithmetic in numpy float32, in its order: per row and Z type, the
    segments in groups of four (u += (c0 w0 + c1 w1) + (c2 w2 + c3 w3)), the rest one at
    a time; T_NN from the OLD weights. The contract that keeps recorded runs the same
    bytes when the kernel is restructured (slave/rbfnn.py, _seg8)."""
    n, l, f32 = net.n, net.l, np.float32
    W, scale = net._W.copy(), net._scale.copy()
    gain, decay = net.gamma * dt, 1.0 - net.gamma * net.sigma * dt
    net.tick(th, dth, vd, ad, ev, dt, learn=False)  # the kernel's own features Z (weights unchanged)
    Z = net.features.copy()
    s_new = scale * decay
    segs = [  # (segment index in the row, Z type, block)
        [(j, "M") for j in range(n)] + [(n + 2 * j, "C") for j in range(n)] + [(3 * n, "G"), (3 * n + 1, "f")],
        [(n + 2 * j + 1, "C") for j in range(n)] + [(3 * n + 2, "f")],
        [(3 * n + 3, "f")],
        [(3 * n + 4, "f")],
    ]
    mult = {"M": ad, "C": vd}
    out = np.zeros(n)
    for i in range(n):
        g = {b: -gain[k] * ev[i] / s_new[k] for k, b in enumerate("MCGf")}
        dots = []
        for q, seg in enumerate(segs):
            u = np.zeros(l, f32)
            cs, hs, ws = [], [], []
            for s_idx, b in seg:
                k = "MCGf".index(b)
                j = (s_idx if b == "M" else (s_idx - n) // 2) if b in mult else None
                cs.append(f32(mult[b][j] * scale[k]) if j is not None else f32(scale[k]))
                hs.append(f32(g[b] * mult[b][j]) if j is not None else f32(g[b]))
                ws.append(W[i, s_idx * l : (s_idx + 1) * l])
            m = 0
            while m + 4 <= len(seg):
                c, w = cs[m : m + 4], ws[m : m + 4]
                u = u + ((c[0] * w[0] + c[1] * w[1]) + (c[2] * w[2] + c[3] * w[3]))
                m += 4
            for c, w in zip(cs[m:], ws[m:]):
                u = u + c * w
            for h, w in zip(hs, ws):
                w[:] = w + h * Z[q]
            dots.append(_tree_dot(u, Z[q]))
        out[i] = (dots[0] + dots[1]) + (dots[2] + dots[3])
    return out, W


@pytest.mark.parametrize("n", [5, 7])  # n = 5: groups of 8, 4 and single segments; 7: of 8 only
def test_kernel_is_bit_for_bit_its_documented_order(n):
    rng = np.random.default_rng(n)
    net = RBFNetworks(default_grids(n), GAMMA, SIGMA, n=n)
    net.set_weights(rng.normal(0.0, 0.05, net.shape))
    for _ in range(3):
        th, dth, vd, ad, ev = (rng.normal(0.0, 0.6, n) for _ in range(5))
        want_tau, want_w = _exact_order_tick(net, th, dth, vd, ad, ev, 1e-3)
        tau = net.tick(th, dth, vd, ad, ev, 1e-3)
        assert np.array_equal(tau, want_tau) and np.array_equal(net._W, want_w)


def test_bad_precision_and_overshooting_leak_raise():
    with pytest.raises(ConfigError, match="precision"):
        RBFNetworks(default_grids(N), GAMMA, SIGMA, n=N, precision="float16")
    net = RBFNetworks(default_grids(N), (1.0, 1.0, 1.0, 1.0), (2.0, 0.0, 0.0, 0.0), n=N)
    x = np.zeros(N)
    with pytest.raises(ConfigError, match="sigma"):
        net.tick(x, x, x, x, x, 0.5)  # Gamma sigma dt = 1: the leak step overshoots zero


def test_reference_forward_is_the_sum_of_the_four_estimates():
    rng = np.random.default_rng(3)
    grids = default_grids(N)
    ref = ReferenceNetworks(grids, n=N)
    ref.load_rows(rng.normal(0.0, 0.1, (N, 56862)))
    th, dth, vd, ad, _ = _inputs(rng)
    out = ref.forward(th, dth, vd, ad)
    assert out["M"].shape == (N, N) and out["C"].shape == (N, N)
    assert np.allclose(out["tau_nn"], out["M"] @ ad + out["C"] @ vd + out["G"] + out["f"])


def test_learn_false_leaves_weights_and_gives_same_forward():
    rng = np.random.default_rng(5)
    net = RBFNetworks(default_grids(N), GAMMA, SIGMA, n=N)
    net.set_weights(rng.normal(0.0, 0.05, net.shape))
    w = net.weights()
    th, dth, vd, ad, ev = _inputs(rng)
    a = net.tick(th, dth, vd, ad, ev, 1e-3, learn=False)
    assert np.array_equal(net.weights(), w)
    b = net.tick(th, dth, vd, ad, ev, 1e-3, learn=True)
    assert np.array_equal(a, b) and not np.array_equal(net.weights(), w)


def test_update_direction_reduces_ev():
    # e_v < 0 on joint 2 (the arm lags): T_NN on joint 2 must grow, the others stay 0
    net = RBFNetworks(default_grids(N), GAMMA, SIGMA, n=N)
    x = np.zeros(N)
    ev = np.zeros(N)
    ev[2] = -0.1
    net.tick(x, x, x, x, ev, 1e-3)
    tau = net.tick(x, x, x, x, np.zeros(N), 1e-3, learn=False)
    assert tau[2] > 0 and np.count_nonzero(tau) == 1


def test_learning_fits_gravity_like_function_on_compact_set():
    """(46) with e = T_NN - target is LMS; the G block fits a_i sin(theta_i) over theta in
    mid +- 0.8 rad. Held-out RMS error < 15 % of the function's RMS (zero weights: 100 %);
    three centres per dimension leave an approximation floor of about 6-10 % here."""
    rng = np.random.default_rng(7)
    mid = np.array([0.08, -1.0, 1.19, 1.94, -0.67, 1.03, -0.5])
    amp = np.array([3.0, 15.0, 6.0, 10.0, 1.0, 1.0, 0.3])
    grids = default_grids(N, theta_mid=mid, theta_spacing=0.8)
    net = RBFNetworks(grids, gamma=(0.0, 0.0, 5.0, 0.0), sigma=(0.0, 0.0, 1e-4, 0.0), n=N)
    zero = np.zeros(N)
    target = lambda th: amp * np.sin(th)
    for _ in range(6000):
        th = mid + rng.uniform(-0.8, 0.8, N)
        y = net.tick(th, zero, zero, zero, zero, 1e-2, learn=False)
        net.tick(th, zero, zero, zero, y - target(th), 1e-2)
    test = mid + rng.uniform(-0.8, 0.8, (200, N))
    err = np.array([net.tick(th, zero, zero, zero, zero, 1e-2, learn=False) - target(th) for th in test])
    ref = np.array([target(th) for th in test])
    rel = np.sqrt((err**2).mean(axis=0)) / np.sqrt((ref**2).mean(axis=0))
    assert (rel < 0.15).all(), rel


def test_bad_grids_and_gains_raise():
    with pytest.raises(ConfigError):
        RBFGrid(centres=np.zeros((7, 2)), widths=np.ones(7))
    with pytest.raises(ConfigError):
        RBFGrid(centres=np.zeros((7, 3)), widths=np.zeros(7))
    with pytest.raises(ConfigError):
        RBFNetworks(default_grids(N), (1.0, -1.0, 1.0, 1.0), SIGMA, n=N)
    with pytest.raises(ConfigError):
        RBFNetworks(default_grids(3), GAMMA, SIGMA, n=N)


def test_bench_reports_both_numbers():
    r = bench(repeats=5)
    assert r["nn_tick_us"] > 0 and r["nn_tick_f64_us"] > 0 and r["memory_floor_us"] > 0
    assert r["weights"] == 398034
