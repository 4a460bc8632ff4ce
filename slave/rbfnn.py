"""Gaussian RBF networks of the dynamic level, (22)-(24) and (38)-(46).

Two implementations of the same maths live here:

* ``ReferenceNetworks`` -- the paper written out literally: explicit node centres and
  (23) for every node, explicit weight matrices W_M (nl x n), W_C (2nl x n), W_G (nl x n,
  block diagonal), W_f (4nl x n, block diagonal) per (39), explicit Z matrices (40),
  estimates (42) and Euler steps of the learning law (46). Slow, readable, the oracle.
* ``RBFNetworks`` -- the fast kernel used at 1 kHz (docs/ARCHITECTURE.md, Dynamic level). Separable
  Gaussians on a grid make every Z a Kronecker product of seven 3-vectors; the four
  networks share one feature vector

      phi = [v_dot_d (x) Z_th,  v_d (x) [Z_th; Z_dth],  Z_th,  Z_bar]   (3nl + 5l)

  so that (M^ v_dot_d + C^ v_d + G^ + f^)_i = w_i . phi with w_i row i of one
  n x (3nl + 5l) row-major matrix, and (46) becomes, per block b in (M, C, G, f),

      w_i <- (1 - Gamma_b sigma_b dt) w_i - Gamma_b dt e_v,i phi_b.

  The leak factor is kept as one float64 scale per block (w = scale_b v), so a tick
  touches each stored v once, with an add; the store is float32 by default (see
  ``RBFNetworks``).

  phi is never materialised. Per row the kernel makes one streaming pass over the
  weights: read w, accumulate its contribution to w . phi with the OLD weights, write
  the updated w. The contributions are gathered per node into four l-vectors u (one per
  Z type: sum_j c_j w_j, c_j = v_dot_d[j], v_d[j] or 1) and dotted with Z at the end
  of the row, because an element-wise loop vectorises without fastmath while an FP
  reduction does not. The four Z vectors and u stay in L1/L2; only W streams.

Row layout of the fast matrix (l = 3^n nodes):
  [0, nl)            W_M^T      (column i of W_M; block j multiplies v_dot_d[j] Z_th)
  [nl, 3nl)          W_C^T      (block j, 2l long, multiplies v_d[j] [Z_th; Z_dth])
  [3nl, 3nl + l)     W_G,i      (the diagonal block of column i of W_G)
  [3nl + l, 3nl+5l)  W_f,i      (the diagonal block of column i of W_f, against Z_bar)

Sign convention (checked against the closed loop, not only copied): with
e_v = dtheta - v_d and tau containing +T_NN, (37)/(43) give
M e_v' + ... = -W~^T Z ... with W~ = W - W^, so e_v^T M e_v' contributes
-tr(W~^T Z e_v^T) to V2'. Since W~' = -W^', the learning term is
-tr(W~^T (Z e_v^T + Q W^')), which (46), W^' = -Q^-1 (Z e_v^T + sigma W^), turns into
+sigma tr(W~^T W^) <= -sigma/2 |W~|^2 + sigma/2 |W|^2 (49). (The paper's (45) prints
"Q W~'" where Q W^' is meant; (46) itself is right.) Physically: a payload makes the
arm lag (e_v < 0 where it should rise), the update raises w . phi, T_NN grows toward
the missing torque.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from common.errors import ConfigError

log = logging.getLogger(__name__)

N_CENTRES = 3  # centres per input dimension (the paper's grid)
BLOCKS = ("M", "C", "G", "f")


@dataclass(frozen=True)
class RBFGrid:
    """Separable Gaussian grid over an m-dimensional input.

    ``centres[d]`` are the 3 centres of dimension d, ``widths[d]`` the eta of (23) for
    that dimension (the paper's eta_i, allowed to differ per dimension so that angles and
    velocities can share one network). Node k = sum_d k_d 3^(m-1-d): the first
    dimension is the most significant, exactly np.kron(g_0, np.kron(g_1, ...)).
    """

    centres: np.ndarray  # (m, 3) [input unit]
    widths: np.ndarray  # (m,) [input unit]

    def __post_init__(self) -> None:
        c = np.ascontiguousarray(self.centres, dtype=np.float64)
        w = np.ascontiguousarray(self.widths, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != N_CENTRES:
            raise ConfigError(f"RBFGrid.centres must be (m, {N_CENTRES}), got {c.shape}")
        if w.shape != (c.shape[0],):
            raise ConfigError(f"RBFGrid.widths must be ({c.shape[0]},), got {w.shape}")
        if not (np.isfinite(c).all() and np.isfinite(w).all() and (w > 0).all()):
            raise ConfigError("RBFGrid centres must be finite and widths finite and > 0")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "widths", w)

    @classmethod
    def symmetric(cls, mid, spacing, width=None) -> RBFGrid:
        """Centres mid - spacing, mid, mid + spacing per dimension; width defaults to
        spacing, which keeps sum_k g_k^2 within about 1.1-1.3 over the span (features
        neither vanish between centres nor pile up)."""
        mid = np.atleast_1d(np.asarray(mid, dtype=np.float64))
        spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), mid.shape)
        width = spacing if width is None else np.broadcast_to(np.asarray(width, float), mid.shape)
        centres = mid[:, None] + spacing[:, None] * np.array([-1.0, 0.0, 1.0])
        return cls(centres=centres, widths=np.array(width, dtype=np.float64))

    @property
    def dim(self) -> int:
        return self.centres.shape[0]

    @property
    def size(self) -> int:
        return N_CENTRES**self.dim

    def node_centres(self) -> np.ndarray:
        """All l node centres mu_i (l, m), in kron order."""
        return np.array(list(itertools.product(*self.centres)), dtype=np.float64)

    def features_reference(self, x: np.ndarray) -> np.ndarray:
        """Z(x) by (23) node by node (diagonal widths): the slow oracle."""
        mu = self.node_centres()
        d2 = (((np.asarray(x, float)[None, :] - mu) / self.widths[None, :]) ** 2).sum(axis=1)
        return np.exp(-d2)

    def features(self, x: np.ndarray) -> np.ndarray:
        """Z(x) as a Kronecker product of per-dimension Gaussians (same values as (23))."""
        g = np.exp(-(((np.asarray(x, float)[:, None] - self.centres) / self.widths[:, None]) ** 2))
        z = np.ones(1)
        for gd in g:
            z = np.kron(z, gd)
        return z


# --------------------------------------------------------------------------- reference


class ReferenceNetworks:
    """(38)-(46) written out with explicit matrices; for tests and reading, not speed."""

    def __init__(self, grids: tuple[RBFGrid, RBFGrid, RBFGrid, RBFGrid], n: int = 7) -> None:
        self.grids = grids
        self.n = n
        self.l = l = grids[0].size
        self.W_M = np.zeros((n * l, n))
        self.W_C = np.zeros((2 * n * l, n))
        self.W_G = np.zeros((n * l, n))
        self.W_f = np.zeros((4 * n * l, n))
        # (39): W_G and W_f are block diagonal; (46) is applied on those free entries only.
        self.mask_G = np.kron(np.eye(n), np.ones((l, 1)))
        self.mask_f = np.kron(np.eye(n), np.ones((4 * l, 1)))

    def z_matrices(self, theta, dtheta, v_d, a_d):
        n = self.n
        gt, gd, gv, ga = self.grids
        Zt, Zd = gt.features_reference(theta), gd.features_reference(dtheta)
        Zv, Za = gv.features_reference(v_d), ga.features_reference(a_d)
        Zbar = np.concatenate([Zt, Zd, Zv, Za])
        Z_M = np.kron(np.eye(n), Zt[:, None])  # diag(Z_th, ..., Z_th)   nl x n
        Z_C = np.kron(np.eye(n), np.concatenate([Zt, Zd])[:, None])  # 2nl x n
        Z_G = np.tile(Zt, n)  # [Z_th; ...; Z_th]  nl (a column: see (40))
        Z_f = np.tile(Zbar, n)  # [Z_bar; ...]     4nl
        return Z_M, Z_C, Z_G, Z_f

    def forward(self, theta, dtheta, v_d, a_d) -> dict:
        Z_M, Z_C, Z_G, Z_f = self.z_matrices(theta, dtheta, v_d, a_d)
        M_hat = self.W_M.T @ Z_M  # (42)
        C_hat = self.W_C.T @ Z_C
        G_hat = self.W_G.T @ Z_G
        f_hat = self.W_f.T @ Z_f
        tau = M_hat @ a_d + C_hat @ v_d + G_hat + f_hat
        return dict(M=M_hat, C=C_hat, G=G_hat, f=f_hat, tau_nn=tau)

    def update(self, theta, dtheta, v_d, a_d, e_v, dt, gamma, sigma) -> None:
        """One explicit-Euler step of (46); gamma = Q^-1 and sigma per block (M, C, G, f)."""
        Z_M, Z_C, Z_G, Z_f = self.z_matrices(theta, dtheta, v_d, a_d)
        e = np.asarray(e_v, float)[None, :]
        gM, gC, gG, gf = gamma
        sM, sC, sG, sf = sigma
        dW_M = -gM * ((Z_M @ a_d)[:, None] @ e + sM * self.W_M)
        dW_C = -gC * ((Z_C @ v_d)[:, None] @ e + sC * self.W_C)
        dW_G = -gG * (Z_G[:, None] @ e + sG * self.W_G) * self.mask_G
        dW_f = -gf * (Z_f[:, None] @ e + sf * self.W_f) * self.mask_f
        self.W_M += dt * dW_M
        self.W_C += dt * dW_C
        self.W_G += dt * dW_G
        self.W_f += dt * dW_f

    def to_rows(self) -> np.ndarray:
        """The same weights in the fast kernel's row layout (n, 3nl + 5l)."""
        n, l = self.n, self.l
        rows = np.empty((n, 3 * n * l + 5 * l))
        for i in range(n):
            rows[i, : n * l] = self.W_M[:, i]
            rows[i, n * l : 3 * n * l] = self.W_C[:, i]
            rows[i, 3 * n * l : 3 * n * l + l] = self.W_G[i * l : (i + 1) * l, i]
            rows[i, 3 * n * l + l :] = self.W_f[4 * i * l : 4 * (i + 1) * l, i]
        return rows

    def load_rows(self, rows: np.ndarray) -> None:
        n, l = self.n, self.l
        self.W_G[:] = 0.0
        self.W_f[:] = 0.0
        for i in range(n):
            self.W_M[:, i] = rows[i, : n * l]
            self.W_C[:, i] = rows[i, n * l : 3 * n * l]
            self.W_G[i * l : (i + 1) * l, i] = rows[i, 3 * n * l : 3 * n * l + l]
            self.W_f[4 * i * l : 4 * (i + 1) * l, i] = rows[i, 3 * n * l + l :]


# --------------------------------------------------------------------------- fast kernel


@njit(cache=True, fastmath=False, nogil=True)
def _kron_features(x, centres, inv_w2, out):
    """out <- kron_d exp(-(x_d - c_dk)^2 / eta_d^2), expanded in place from the back."""
    m = x.shape[0]
    out[0] = 1.0
    size = 1
    for d in range(m):
        g0 = np.exp(-((x[d] - centres[d, 0]) ** 2) * inv_w2[d])
        g1 = np.exp(-((x[d] - centres[d, 1]) ** 2) * inv_w2[d])
        g2 = np.exp(-((x[d] - centres[d, 2]) ** 2) * inv_w2[d])
        for j in range(size - 1, -1, -1):  # descending: 3j >= j never clobbers unread z[j'<j]
            z = out[j]
            out[3 * j + 2] = z * g2
            out[3 * j + 1] = z * g1
            out[3 * j] = z * g0
        size *= 3


@njit(cache=True, fastmath=False, nogil=True)
def _seg4(s0, s1, s2, s3, z, c, h, m, u):
    """Four weight segments that share one Z: u += sum_j c_j v_j (OLD v), then
    v_j <- v_j + h_j z (the decay lives in the block scale, see ``_nn_tick``).

    Element-wise on purpose: an FP reduction cannot be vectorised without fastmath
    reassociation, so w . (c z) is deferred -- summing c_j v_j per node into u and taking
    u . z once per Z type gives the same value, and this loop vectorises (AVX). Four
    segments per pass cut the traffic on u, which makes the pass memory-bound. Every
    operand has the weights' dtype: a float32 store with float64 arithmetic costs a
    conversion per element and runs at float64 speed.
    """
    c0, c1, c2, c3 = c[m], c[m + 1], c[m + 2], c[m + 3]
    h0, h1, h2, h3 = h[m], h[m + 1], h[m + 2], h[m + 3]
    for k in range(z.shape[0]):
        zk = z[k]
        w0 = s0[k]
        w1 = s1[k]
        w2 = s2[k]
        w3 = s3[k]
        u[k] += (c0 * w0 + c1 * w1) + (c2 * w2 + c3 * w3)
        s0[k] = w0 + h0 * zk
        s1[k] = w1 + h1 * zk
        s2[k] = w2 + h2 * zk
        s3[k] = w3 + h3 * zk


@njit(cache=True, fastmath=False, nogil=True)
def _seg8(s0, s1, s2, s3, s4, s5, s6, s7, z, c, h, m, u):
    """Two groups of four (``_seg4``'s) in one pass: u gets the first group's sum, then
    the second's, exactly as two passes would add them (the same roundings in the same
    order: the result is bit for bit that of two ``_seg4`` calls), with half the traffic
    on u and z. Eight streams still vectorise; sixteen did not (too many aliasing checks
    for LLVM: 4x slower)."""
    c0, c1, c2, c3, c4, c5, c6, c7 = c[m], c[m + 1], c[m + 2], c[m + 3], c[m + 4], c[m + 5], c[m + 6], c[m + 7]
    h0, h1, h2, h3, h4, h5, h6, h7 = h[m], h[m + 1], h[m + 2], h[m + 3], h[m + 4], h[m + 5], h[m + 6], h[m + 7]
    for k in range(z.shape[0]):
        zk = z[k]
        w0 = s0[k]
        w1 = s1[k]
        w2 = s2[k]
        w3 = s3[k]
        w4 = s4[k]
        w5 = s5[k]
        w6 = s6[k]
        w7 = s7[k]
        a = u[k] + ((c0 * w0 + c1 * w1) + (c2 * w2 + c3 * w3))
        u[k] = a + ((c4 * w4 + c5 * w5) + (c6 * w6 + c7 * w7))
        s0[k] = w0 + h0 * zk
        s1[k] = w1 + h1 * zk
        s2[k] = w2 + h2 * zk
        s3[k] = w3 + h3 * zk
        s4[k] = w4 + h4 * zk
        s5[k] = w5 + h5 * zk
        s6[k] = w6 + h6 * zk
        s7[k] = w7 + h7 * zk


@njit(cache=True, fastmath=False, nogil=True)
def _seg1(s0, z, c0, h0, u):
    for k in range(z.shape[0]):
        w0 = s0[k]
        u[k] += c0 * w0
        s0[k] = w0 + h0 * z[k]


@njit(cache=True, fastmath=False, nogil=True)
def _stream(row, offs, c, h, z, u):
    """All segments of one row that multiply the same Z, in groups of four (eight per
    pass where two groups follow), then one at a time: u's sum is the same for any n."""
    l = z.shape[0]
    cnt = offs.shape[0]
    o = offs
    m = 0
    while m + 8 <= cnt:
        _seg8(
            row[o[m] : o[m] + l],
            row[o[m + 1] : o[m + 1] + l],
            row[o[m + 2] : o[m + 2] + l],
            row[o[m + 3] : o[m + 3] + l],
            row[o[m + 4] : o[m + 4] + l],
            row[o[m + 5] : o[m + 5] + l],
            row[o[m + 6] : o[m + 6] + l],
            row[o[m + 7] : o[m + 7] + l],
            z,
            c,
            h,
            m,
            u,
        )
        m += 8
    while m + 4 <= cnt:
        o0, o1, o2, o3 = offs[m], offs[m + 1], offs[m + 2], offs[m + 3]
        _seg4(row[o0 : o0 + l], row[o1 : o1 + l], row[o2 : o2 + l], row[o3 : o3 + l], z, c, h, m, u)
        m += 4
    while m < cnt:
        o0 = offs[m]
        _seg1(row[o0 : o0 + l], z, c[m], h[m], u)
        m += 1


@njit(cache=True, fastmath=False, nogil=True)
def _dot(u, z, t):
    """u . z in float64 by pairwise folding in scratch t (float64, len >= len(z)//2):
    t <- the products u z element-wise, then t[:h] += t[h:2h] until 16 remain, odd ends
    peeled into a scalar. A fixed order (deterministic) made of element-wise loops, which
    vectorise without fastmath where a running sum would not. The products go straight
    into the first fold (t[k] = p_k + p_{k+h}: the same sums, one pass fewer), and each
    fold is a loop here, not a call (a call per fold cost more than the small folds)."""
    m = z.shape[0]
    tail = 0.0
    if m > 16:
        if m % 2 == 1:
            m -= 1
            tail += np.float64(u[m]) * np.float64(z[m])
        h = m // 2
        for k in range(h):
            t[k] = np.float64(u[k]) * np.float64(z[k]) + np.float64(u[k + h]) * np.float64(z[k + h])
        m = h
    else:
        for k in range(m):
            t[k] = np.float64(u[k]) * np.float64(z[k])
    while m > 16:
        if m % 2 == 1:
            m -= 1
            tail += t[m]
        h = m // 2
        a = t[:h]
        b = t[h : 2 * h]
        for k in range(h):
            a[k] = a[k] + b[k]
        m = h
    s = 0.0
    for k in range(m):
        s += t[k]
    return s + tail


@njit(cache=True, fastmath=False, nogil=True)
def _nn_tick(W, X, centres, inv_w2, Z, U, T, e_v, gain_dt, decay, scale, learn, out):
    """One control tick of all four networks.

    The weights of block b are scale[b] * W[:, block b]: the sigma-leak of (46) is one
    float64 multiply of scale[b] per tick instead of a rounding of every stored weight
    (in float32, 1 - Gamma sigma dt = 1 - 1e-6 is 8 ulp: the leak would be quantised),
    and the update adds h z / scale[b]. A block is folded back (W *= scale, scale = 1)
    when its scale falls below 0.5, which keeps W's magnitude that of the weights.

    X (4, n): theta, dtheta, v_d, v_dot_d. centres (4, n, 3), inv_w2 (4, n). Z, U (4, l)
    scratch of W's dtype, T (l,) float64 scratch. gain_dt[b] = Gamma_b dt, decay[b] =
    1 - Gamma_b sigma_b dt in (0, 1]. out (n,) <- T_NN computed with the weights before
    this tick's update. learn=False: h = 0, scale unchanged, weights rewritten unchanged.
    """
    n = W.shape[0]
    l = Z.shape[1]
    nl = n * l
    dt_w = W.dtype
    for q in range(4):
        _kron_features(X[q], centres[q], inv_w2[q], Z[q])
    v_d = X[2]
    a_d = X[3]
    s_new = np.empty(4)
    for b in range(4):
        s_new[b] = scale[b] * decay[b] if learn else scale[b]
    # Segment tables per Z type. Z_th: M_j (7), C_j,th (7), G, f_th. Z_dth: C_j,dth (7), f_dth.
    # c folds in the OLD scale (forward), h the NEW one (update); both in W's dtype.
    ot = np.empty(2 * n + 2, np.int64)
    ct = np.empty(2 * n + 2, dt_w)
    ht = np.empty(2 * n + 2, dt_w)
    od = np.empty(n + 1, np.int64)
    cd = np.empty(n + 1, dt_w)
    hd = np.empty(n + 1, dt_w)
    o1 = np.empty(1, np.int64)
    c1 = np.empty(1, dt_w)
    h1 = np.empty(1, dt_w)
    for j in range(n):
        ot[j] = j * l
        ct[j] = a_d[j] * scale[0]
        ot[n + j] = nl + 2 * j * l
        ct[n + j] = v_d[j] * scale[1]
        od[j] = nl + 2 * j * l + l
        cd[j] = v_d[j] * scale[1]
    ot[2 * n] = 3 * nl
    ct[2 * n] = scale[2]
    ot[2 * n + 1] = 3 * nl + l
    ct[2 * n + 1] = scale[3]
    od[n] = 3 * nl + 2 * l
    cd[n] = scale[3]
    c1[0] = scale[3]
    for i in range(n):
        U[:] = 0.0
        row = W[i]
        g0 = g1 = g2 = g3 = 0.0
        if learn:
            g0 = -gain_dt[0] * e_v[i] / s_new[0]
            g1 = -gain_dt[1] * e_v[i] / s_new[1]
            g2 = -gain_dt[2] * e_v[i] / s_new[2]
            g3 = -gain_dt[3] * e_v[i] / s_new[3]
        for j in range(n):
            ht[j] = g0 * a_d[j]
            ht[n + j] = g1 * v_d[j]
            hd[j] = g1 * v_d[j]
        ht[2 * n] = g2
        ht[2 * n + 1] = g3
        hd[n] = g3
        _stream(row, ot, ct, ht, Z[0], U[0])
        _stream(row, od, cd, hd, Z[1], U[1])
        h1[0] = g3
        o1[0] = 3 * nl + 3 * l
        _stream(row, o1, c1, h1, Z[2], U[2])
        o1[0] = 3 * nl + 4 * l
        _stream(row, o1, c1, h1, Z[3], U[3])
        out[i] = (_dot(U[0], Z[0], T) + _dot(U[1], Z[1], T)) + (_dot(U[2], Z[2], T) + _dot(U[3], Z[3], T))
    bounds = (0, nl, 3 * nl, 3 * nl + l, 3 * nl + 5 * l)
    for b in range(4):
        s = s_new[b]
        if s < 0.5:
            for i in range(n):
                for k in range(bounds[b], bounds[b + 1]):
                    W[i, k] = W[i, k] * s
            s = 1.0
        scale[b] = s


@njit(cache=True, fastmath=False, nogil=True)
def _row_block_sumsq(W, bounds, out):
    """out[i, b] = sum of W[i, bounds[b]:bounds[b+1]]^2: one read pass, no temporaries."""
    for i in range(W.shape[0]):
        for b in range(bounds.shape[0] - 1):
            s0 = 0.0
            s1 = 0.0
            k = bounds[b]
            end = bounds[b + 1]
            while k + 2 <= end:
                x0 = np.float64(W[i, k])
                x1 = np.float64(W[i, k + 1])
                s0 += x0 * x0
                s1 += x1 * x1
                k += 2
            while k < end:
                x0 = np.float64(W[i, k])
                s0 += x0 * x0
                k += 1
            out[i, b] = s0 + s1


PRECISIONS = {"float32": np.float32, "float64": np.float64}


class RBFNetworks:
    """The four networks of (38) in one n x (3nl + 5l) weight store, zero-initialised.

    ``tick`` returns T_NN = M^ v_dot_d + C^ v_d + G^ + f^ (with the weights before the
    update) and, if ``learn``, applies one Euler step of (46). ``gamma`` = Q_b^-1 and
    ``sigma`` are per block (M, C, G, f).

    ``precision`` is the dtype of the stored weights and of the streaming arithmetic.
    float32 (default) halves the 3.2 MB of traffic per tick and runs ~2x faster; the
    torque it gives differs from float64's by ~1e-7 relative (tests/slave/test_rbfnn.py
    bounds it against the reference), far below the controller's own noise. float64
    equals the literal reference to 1e-9. The stored values are ``W`` times a float64
    scale per block (see ``_nn_tick``); ``weights()`` gives the true weights.
    """

    def __init__(
        self,
        grids: tuple[RBFGrid, RBFGrid, RBFGrid, RBFGrid],
        gamma: tuple[float, float, float, float],
        sigma: tuple[float, float, float, float],
        n: int = 7,
        warm_up: bool = True,
        precision: str = "float32",
    ) -> None:
        if len(grids) != 4 or any(g.dim != n for g in grids):
            raise ConfigError(f"RBFNetworks needs 4 grids (theta, dtheta, v_d, v_dot_d) of dim {n}")
        if precision not in PRECISIONS:
            raise ConfigError(f"RBF precision {precision!r}: choose one of {', '.join(PRECISIONS)}")
        self.n = n
        self.l = l = grids[0].size
        self.grids = grids
        self.precision = precision
        dtype = PRECISIONS[precision]
        self.gamma = np.asarray(gamma, dtype=np.float64)
        self.sigma = np.asarray(sigma, dtype=np.float64)
        if self.gamma.shape != (4,) or self.sigma.shape != (4,):
            raise ConfigError("gamma and sigma need one value per block (M, C, G, f)")
        if (self.gamma < 0).any() or (self.sigma < 0).any():
            raise ConfigError("gamma and sigma must be >= 0")
        self._W = np.zeros((n, 3 * n * l + 5 * l), dtype=dtype)
        self._scale = np.ones(4)
        self._centres = np.ascontiguousarray(np.stack([g.centres for g in grids]))
        self._inv_w2 = np.ascontiguousarray(np.stack([1.0 / g.widths**2 for g in grids]))
        self._X = np.zeros((4, n))
        self._Z = np.zeros((4, l), dtype=dtype)
        self._U = np.zeros((4, l), dtype=dtype)
        self._T = np.zeros(l)
        self._out = np.zeros(n)
        self._dt = -1.0
        self._gain_dt = np.zeros(4)
        self._decay = np.ones(4)
        if warm_up:  # compile (or load the cache) now, not on the first control tick
            self._sumsq()
            _nn_tick(
                self._W,
                self._X,
                self._centres,
                self._inv_w2,
                self._Z,
                self._U,
                self._T,
                np.zeros(n),
                self._gain_dt,
                self._decay,
                self._scale,
                False,
                self._out,
            )

    @property
    def size(self) -> int:
        """Number of weights (398,034 at the paper's sizes)."""
        return self._W.size

    @property
    def shape(self) -> tuple[int, int]:
        return self._W.shape

    def weights(self) -> np.ndarray:
        """The true weights (n, 3nl + 5l) as a float64 copy, in the row layout above."""
        w = self._W.astype(np.float64)
        for b, sl in enumerate(self.block_slices().values()):
            w[:, sl] *= self._scale[b]
        return w

    def set_weights(self, w: np.ndarray) -> None:
        """Load true weights (n, 3nl + 5l), rounded to the store's precision."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape != self._W.shape:
            raise ConfigError(f"weights must have shape {self._W.shape}, got {w.shape}")
        self._W[:] = w
        self._scale[:] = 1.0

    # block slices of a row, for norms and tests
    def block_slices(self) -> dict[str, slice]:
        n, l = self.n, self.l
        return {
            "M": slice(0, n * l),
            "C": slice(n * l, 3 * n * l),
            "G": slice(3 * n * l, 3 * n * l + l),
            "f": slice(3 * n * l + l, 3 * n * l + 5 * l),
        }

    @property
    def features(self) -> np.ndarray:
        """Z_th, Z_dth, Z_vd, Z_vdot of the last tick (4, l)."""
        return self._Z

    def _set_dt(self, dt: float) -> None:
        decay = 1.0 - self.gamma * self.sigma * dt
        if not (decay > 0.0).all():
            raise ConfigError(
                f"Gamma * sigma * dt must be < 1 per block (an explicit Euler step of the "
                f"leak that overshoots zero); got {self.gamma * self.sigma * dt} at dt={dt}"
            )
        self._dt = dt
        self._gain_dt = self.gamma * dt
        self._decay = decay

    def tick(self, theta, dtheta, v_d, a_d, e_v, dt: float, learn: bool = True) -> np.ndarray:
        X = self._X
        X[0] = theta
        X[1] = dtheta
        X[2] = v_d
        X[3] = a_d
        if dt != self._dt:
            self._set_dt(dt)
        _nn_tick(
            self._W,
            X,
            self._centres,
            self._inv_w2,
            self._Z,
            self._U,
            self._T,
            np.asarray(e_v, np.float64),
            self._gain_dt,
            self._decay,
            self._scale,
            learn,
            self._out,
        )
        return self._out.copy()

    def kernel_args(self, dt: float) -> tuple:
        """Arguments of ``_nn_tick`` after X, for callers that fuse the tick into their
        own compiled step (slave/dynamic_controller.py): (W, X, centres, inv_w2, Z, U, T,
        gain_dt, decay, scale). The arrays are this object's own; gains are set for dt."""
        self._set_dt(dt)
        return (
            self._W,
            self._X,
            self._centres,
            self._inv_w2,
            self._Z,
            self._U,
            self._T,
            self._gain_dt,
            self._decay,
            self._scale,
        )

    def _sumsq(self) -> np.ndarray:
        sl = self.block_slices()
        bounds = np.array([sl["M"].start] + [sl[b].stop for b in BLOCKS], dtype=np.int64)
        out = np.zeros((self.n, 4))
        _row_block_sumsq(self._W, bounds, out)
        return out * self._scale**2

    def block_norms(self) -> dict[str, float]:
        """Frobenius norm of each network's weights (W_M, W_C, W_G, W_f). One pass over
        the weights (~0.1-0.2 ms): meant for the 10 Hz learning topic, not every tick."""
        ss = self._sumsq().sum(axis=0)
        return {b: float(np.sqrt(v)) for b, v in zip(BLOCKS, ss)}

    def wg_column_norms(self) -> np.ndarray:
        """|column i of W_G| per joint (Fig. 15): the diagonal block of row i."""
        return np.sqrt(self._sumsq()[:, 2])

    def norms(self) -> tuple[dict[str, float], np.ndarray]:
        """(block_norms, wg_column_norms) from a single pass."""
        ss = self._sumsq()
        return {b: float(np.sqrt(v)) for b, v in zip(BLOCKS, ss.sum(axis=0))}, np.sqrt(ss[:, 2])

    def reset(self) -> None:
        self._W[:] = 0.0
        self._scale[:] = 1.0


def default_grids(
    n: int = 7, theta_mid=0.0, theta_spacing=1.0, dtheta_spacing=1.0, vd_spacing=1.0, vdot_spacing=2.0
) -> tuple[RBFGrid, RBFGrid, RBFGrid, RBFGrid]:
    """theta grid around theta_mid [rad]; dtheta, v_d [rad/s] and v_dot_d [rad/s^2] around 0."""
    z = np.zeros(n)
    return (
        RBFGrid.symmetric(np.broadcast_to(theta_mid, (n,)), theta_spacing),
        RBFGrid.symmetric(z, dtheta_spacing),
        RBFGrid.symmetric(z, vd_spacing),
        RBFGrid.symmetric(z, vdot_spacing),
    )


def bench(repeats: int = 200, n: int = 7, seed: int = 0) -> dict:
    """Median wall time of one full-size learning tick (default float32 store, and
    float64) vs numpy ``a += b`` over the same number of float64 values (the memory
    floor), interleaved in this run so that load on the machine hits all three. [us]"""
    rng = np.random.default_rng(seed)
    nets = {
        p: RBFNetworks(default_grids(n), gamma=(1.0, 1.0, 1.0, 1.0), sigma=(1e-3,) * 4, n=n, precision=p)
        for p in PRECISIONS
    }
    size = nets["float32"].size
    a = np.zeros(size)
    b = np.full(size, 1e-9)
    floor: list[float] = []
    tick: dict[str, list[float]] = {p: [] for p in nets}
    inputs = [rng.normal(0.0, 0.5, (5, n)) for _ in range(8)]
    for r in range(repeats):
        t0 = time.perf_counter()
        a += b
        floor.append(time.perf_counter() - t0)
        x = inputs[r % 8]
        for p, net in nets.items():
            t0 = time.perf_counter()
            net.tick(x[0], x[1], x[2], x[3], x[4] * 1e-3, 1e-3)
            tick[p].append(time.perf_counter() - t0)
    res = dict(
        nn_tick_us=float(np.median(tick["float32"]) * 1e6),
        nn_tick_f64_us=float(np.median(tick["float64"]) * 1e6),
        memory_floor_us=float(np.median(floor) * 1e6),
        weights=int(size),
    )
    log.info("rbfnn bench: %s", res)
    return res
