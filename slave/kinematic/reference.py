"""The kinematic level's tick written plainly with numpy and Pinocchio: the oracle the
compiled ``kernel`` is checked against (``KinematicController(reference=True)`` runs it).

Same records, same steps, same order as ``kernel.tick``; the linear algebra here is
numpy's (``np.linalg.inv``, ``np.linalg.solve``, explicit selection matrix W), the
Jacobians Pinocchio's (``ArmKinematics.point_jacobian``), the FK Pinocchio's. Only the
scalar formulas of the departures (a cap, a gate, a ramp: one line each, with their own
tests) are the units' functions themselves. About 15 times slower than the kernel.
"""

from __future__ import annotations

import math

import numpy as np

from common.kinematics import ArmKinematics
from common.messages import NO_OBSTACLE_DISTANCE_M
from common.robot_model import N_JOINTS
from slave.kinematic.approach import gate_filter, near_gate
from slave.kinematic.joint_limits import VIOLATION_TOL
from slave.kinematic.onset import onset_step
from slave.kinematic.paper import avoiding_speed, blend_alpha
from slave.kinematic.pinv_damping import damping
from slave.kinematic.speed_caps import base_speed_cap, hand_speed_cap
from slave.kinematic.w2_restore import w2_restoring_speed

EE = N_JOINTS


def pinv_nullspace(jac: np.ndarray, w0: float, lambda_max: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(J† (7, 3), N (7, 7), w, λ) of (6) with the damping of ``pinv_damping``."""
    g = jac @ jac.T
    w = math.sqrt(max(float(np.linalg.det(g)), 0.0))
    lam = float(damping(w, w0, lambda_max))
    jp = jac.T @ np.linalg.inv(g + lam * lam * np.eye(3))
    return jp, np.eye(jac.shape[1]) - jp @ jac, w, lam


def row_speed_cap(row: np.ndarray, z_max: float, vmax: np.ndarray) -> float:
    """``row_damping.row_speed_cap``: min(z_max, min_j vmax_j |r| / |r_j|)."""
    a = np.abs(row)
    per_joint = np.divide(vmax * np.linalg.norm(row), a, out=np.full(len(a), math.inf), where=a > 0.0)
    return min(z_max, float(per_joint.min()))


def epsilon2(row: np.ndarray, s: float, vv: float, rp) -> float:
    """ε² of ``row_damping`` for one row; rp = (damping, v_floor, z_max, vmax)."""
    dmp, v_floor, z_max, vmax = rp
    cap = row_speed_cap(row, z_max, vmax)
    return max(dmp * dmp * (vv + v_floor * v_floor), s * s / (4.0 * cap * cap))


def reduced_z(v: np.ndarray, jac: np.ndarray, nproj: np.ndarray, dq0: np.ndarray, rp) -> np.ndarray:
    """(15)-(18), damped: the minimum-norm z with vᵀ J (θ̇_0 + N z) = vᵀ v."""
    vv = float(v @ v)
    vj = v @ jac
    row = vj @ nproj
    s = vv - float(vj @ dq0)
    return row * (s / (float(row @ row) + epsilon2(row, s, vv, rp)))


def stacked_z(vjs: np.ndarray, vvs: np.ndarray, nproj: np.ndarray, dq0: np.ndarray, rp) -> np.ndarray:
    """(17) for several rows: z = Rᵀ (R Rᵀ + E)⁻¹ s, R = vj N, s = vv − vj θ̇_0, E_ii = ε_i²."""
    R = vjs @ nproj
    s = vvs - vjs @ dq0
    E = np.diag([epsilon2(R[i], float(s[i]), float(vvs[i]), rp) for i in range(len(s))])
    return R.T @ np.linalg.solve(R @ R.T + E, s)


def avoidance_z(v, jac, extra, nproj, dq0, rp) -> np.ndarray:
    """z_o: the reported row (v, jac) an equality, the other rows ``extra`` [(v_k, J_k)]
    inequalities v_kᵀ J_k θ̇ ≥ v_kᵀ v_k, by the primal active set of ``other_links``."""
    z = reduced_z(v, jac, nproj, dq0, rp)
    if not extra:
        return z
    rows = [(vk @ jk, float(vk @ vk)) for vk, jk in extra]
    active = [False] * len(rows)
    for _ in range(2 * len(rows) + 1):
        dq = dq0 + nproj @ z
        g = [(float(vj @ dq) - vv) / math.sqrt(vv) for vj, vv in rows]  # [m/s] beyond the asked speed
        drop = [k for k in range(len(rows)) if active[k] and g[k] > 0.0]
        add = [k for k in range(len(rows)) if not active[k] and g[k] < 0.0]
        if drop:
            active[max(drop, key=lambda k: g[k])] = False
        elif add:
            active[min(add, key=lambda k: g[k])] = True
        else:
            break
        on = [k for k in range(len(rows)) if active[k]]
        z = stacked_z(
            np.array([v @ jac] + [rows[k][0] for k in on]),
            np.array([float(v @ v)] + [rows[k][1] for k in on]),
            nproj,
            dq0,
            rp,
        )
    return z


def other_link_rows(
    kin, q, pts, radii, l, d, p_co, mem, mem_w, beta, prm, s0, axis
) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(v_k, J_k)] of the links other than l (``other_links.other_link_rows``)."""
    out = []
    for j in range(N_JOINTS):
        if j + 1 == l:
            continue
        best = None
        a, ab = pts[j], pts[j + 1] - pts[j]
        den = float(ab @ ab)
        for o, w in ((p_co, 1.0), (mem[j], float(mem_w[j]))):
            if w <= 0.0:
                continue
            t = min(max(float((o - a) @ ab) / den, 0.0), 1.0) if den > 0 else 0.0
            p = a + t * ab
            nrm = float(np.linalg.norm(p - o))
            if nrm < 1e-9:
                continue
            sp = avoiding_speed(max(nrm - radii[j], d), prm["d_o"], prm["d_c"], prm["v_max"])
            if j + 1 == N_JOINTS:
                sp = hand_speed_cap(sp, p, pts[N_JOINTS], prm["hand_cap_omega_max"])
            elif j == 0:
                sp = base_speed_cap(sp, p, (p - o) / nrm, s0, axis, prm["base_cap_omega_max"])
            sp *= w * beta
            if sp > 0.0 and (best is None or sp > best[0]):
                best = (sp, p, (p - o) / nrm)
        if best is not None:
            out.append((best[0] * best[2], kin.point_jacobian(q, j, best[1])))
    return out


def clamped_solve(jac, xdot, push, lb, ub, vmax, w0, lambda_max, null=None) -> np.ndarray:
    """``joint_limits.clamped_solve`` with W = diag(free): θ̇ = θ̇_sat + (J W)†(ẋ − J θ̇_sat)
    + N_W push + s N_W null(N_W, θ̇_0), or θ̇_0 / ratio when the task alone is too fast."""
    free = np.ones(N_JOINTS, dtype=bool)
    dq_sat = np.zeros(N_JOINTS)
    dq = np.zeros(N_JOINTS)
    for _ in range(N_JOINTS + 1):
        W = np.diag(free.astype(float))
        jp, nfull, _, _ = pinv_nullspace(jac @ W, w0, lambda_max)
        nw = nfull @ W
        dq0 = dq_sat + jp @ (xdot - jac @ dq_sat) + nw @ push
        ratio = float(np.max(np.abs(dq0) / vmax))
        if ratio > 1.0:
            dq = dq0 / ratio
        else:
            zn = nw @ null(nw, dq0) if null is not None else np.zeros(N_JOINTS)
            s = 1.0  # largest s in [0, 1] with |dq0 + s zn| <= vmax
            for i in range(N_JOINTS):
                if zn[i] > 0.0:
                    s = min(s, max(vmax[i] - dq0[i], 0.0) / zn[i])
                elif zn[i] < 0.0:
                    s = min(s, max(vmax[i] + dq0[i], 0.0) / -zn[i])
            dq = dq0 + s * zn
        over = free & ((dq < lb - VIOLATION_TOL) | (dq > ub + VIOLATION_TOL))
        if not over.any():
            break
        dq_sat = np.where(over, np.clip(dq, lb, ub), dq_sat)
        free = free & ~over
    return dq


class ReferenceTick:
    """``kernel.tick`` in numpy: ``ReferenceTick(kin)(arm, prm, st, inp)`` updates st the
    same way (θ_d, θ̇_d in st.q, st.dq, which the controller reads) and also returns them."""

    def __init__(self, kin: ArmKinematics) -> None:
        self._kin = kin

    def _obstacle(self, arm, prm, st, inp) -> float:
        """``kernel.obstacle_stage``: returns the onset factor."""
        dt = float(inp["dt"])
        st["mem_age"] = st["mem_age"] + dt
        st["l"], st["speed"], st["beta_near"], st["alpha"] = 0, 0.0, 0.0, 0.0
        if not inp["obstacle"]:
            st["d"], st["mem_age"] = NO_OBSTACLE_DISTANCE_M, math.inf
        else:
            d, l = float(inp["d"]), int(inp["l"])
            st["d"] = d
            if prm["avoidance"]:
                if inp["has_links"]:
                    near = inp["link_d"] < prm["d_o"]
                    st["mem"][near] = inp["link_p_co"][near]
                    st["mem_age"][near] = 0.0
                if l >= 1:
                    st["mem"][l - 1], st["mem_age"][l - 1] = inp["p_co"], 0.0
                st["alpha"] = blend_alpha(d, prm["d_o"], prm["d_r"])
                speed = avoiding_speed(d, prm["d_o"], prm["d_c"], prm["v_max"])
                if l == N_JOINTS and speed > 0.0:
                    speed = hand_speed_cap(speed, inp["p_cr"], st["x_e"], prm["hand_cap_omega_max"])
                elif l == 1 and speed > 0.0 and inp["has_n"]:
                    speed = base_speed_cap(
                        speed, inp["p_cr"], inp["n"], arm["s0_origin"], arm["s0_axis"], prm["base_cap_omega_max"]
                    )
                if speed > 0.0 and inp["has_n"]:
                    st["speed"], st["l"] = speed, l
                    st["beta_near"] = (
                        near_gate(d, prm["approach_d_s"], prm["approach_d_s_band"]) if prm["approach_enabled"] else 1.0
                    )
        if prm["onset_tau_s"] <= 0.0:
            return 1.0
        st["onset"] = onset_step(float(st["onset"]), dt, bool(st["speed"] > 0.0), float(prm["onset_tau_s"]))
        return float(st["onset"])

    def __call__(self, arm_rec, prm_rec, st_rec, inp_rec) -> tuple[np.ndarray, np.ndarray]:
        arm, prm, st, inp = arm_rec[0], prm_rec[0], st_rec[0], inp_rec[0]
        kin = self._kin
        dt = float(inp["dt"])
        q, qr = st["q"].copy(), st["qr"].copy()
        lo, hi, vmax = arm["lower"], arm["upper"], arm["vmax"]
        band, gain = float(prm["limit_strip_band"]), float(prm["limit_strip_gain"])
        w0, lmax = float(prm["pinv_damping_w0"]), float(prm["pinv_damping_lambda_max"])
        brake = float(prm["joint_limits_brake"])
        rp = (float(prm["rows_damping"]), float(prm["rows_velocity_floor"]), float(prm["rows_z_max"]), vmax)
        ridx = [int(i) for i in arm["ridx"]]
        onset = self._obstacle(arm, prm, st, inp)
        alpha = float(st["alpha"])

        pts = kin.joint_points(q)
        jac = kin.ee_jacobian(q)
        x_e = pts[EE].copy()
        e_x = inp["x_d"] - x_e
        xdot_e = inp["xdot_d"] + prm["k_e"] * e_x  # (5)
        sp = float(np.linalg.norm(xdot_e))
        if sp > prm["ee_speed_xdot_max"]:
            xdot_e = xdot_e * (prm["ee_speed_xdot_max"] / sp)
        push = gain * (np.maximum(lo + band - q, 0.0) - np.maximum(q - (hi - band), 0.0))
        restore = bool(prm["restoration"]) and alpha < 1.0 and prm["k_r"] > 0.0
        if restore:
            push[6] += w2_restoring_speed(q[6], qr[6], prm["k_r"], 1.0 - alpha, prm["w2_restore_speed_max"])
        jp, nproj, w, lam = pinv_nullspace(jac, w0, lmax)
        dq_task = jp @ xdot_e + nproj @ push

        l, speed, n = int(st["l"]), float(st["speed"]), inp["n"]
        avoid = l >= 1 and speed > 0.0
        b_close, j_o = 0.0, None
        if avoid:
            j_o = kin.point_jacobian(q, l - 1, inp["p_cr"])  # p_cr on link l of the θ_d arm
            c = float(inp["v_obs_n"]) - float(n @ j_o @ dq_task)  # closing speed
            b_close = min(max(c / prm["approach_speed_ref"], 0.0), 1.0)
        st["beta_close"] = gate_filter(
            float(st["beta_close"]), b_close, dt, prm["approach_rise_s"], prm["approach_release_s"]
        )
        beta = max(float(st["beta_near"]), float(st["beta_close"])) * onset
        st["beta"] = beta
        xdot_o = (beta * speed) * n if avoid else np.zeros(3)
        extra: list[tuple[np.ndarray, np.ndarray]] = []
        if prm["other_links_enabled"] and float(xdot_o @ xdot_o) > 0.0:
            mem_w = np.maximum(0.0, 1.0 - st["mem_age"] / prm["other_links_memory_s"])
            extra = other_link_rows(
                kin, q, pts, arm["radii"], l, float(st["d"]), inp["p_co"], st["mem"], mem_w, beta, prm,
                arm["s0_origin"], arm["s0_axis"],
            )  # fmt: skip
        j_r = np.vstack([kin.point_jacobian(q, i - 1, pts[i]) for i in ridx]) if restore else None

        # the parallel system (11)
        pts_r = kin.joint_points(qr)
        jac_r = kin.ee_jacobian(qr)
        v_r = xdot_e + prm["parallel_k_p"] * (x_e - pts_r[EE])
        push_r = gain * (np.maximum(lo + band - qr, 0.0) - np.maximum(qr - (hi - band), 0.0))
        lbr, ubr = -brake * np.maximum(qr - lo, 0.0), brake * np.maximum(hi - qr, 0.0)
        dqr = clamped_solve(jac_r, v_r, push_r, lbr, ubr, vmax, w0, lmax)
        st["qr"] = np.clip(qr + dt * dqr, lo, hi)
        xdot_r = prm["k_r"] * (pts_r[ridx] - pts[ridx]).reshape(-1) if restore else None  # (14)

        zs = {"o": np.zeros(N_JOINTS), "r": np.zeros(N_JOINTS)}

        def null(nw, dq0):  # (19): α z_o (17) + (1 − α) z_r (18), on the free joints
            z = np.zeros(N_JOINTS)
            if j_o is not None and float(xdot_o @ xdot_o) > 0.0:
                zs["o"] = avoidance_z(xdot_o, j_o, extra, nw, dq0, rp)
                z = z + alpha * zs["o"]
            if xdot_r is not None and j_r is not None and float(xdot_r @ xdot_r) > 0.0:
                zs["r"] = reduced_z(xdot_r, j_r, nw, dq0, rp)
                z = z + (1.0 - alpha) * zs["r"]
            return z

        lb, ub = -brake * np.maximum(q - lo, 0.0), brake * np.maximum(hi - q, 0.0)
        dq = clamped_solve(jac, xdot_e, push, lb, ub, vmax, w0, lmax, null)  # (21) under the limits
        q_int = q + dt * dq
        q_new = np.clip(q_int, lo, hi)
        dq = np.where(q_new != q_int, (q_new - q) / dt, dq)
        st["q"], st["dq"], st["x_e"], st["e_x"], st["xdot_e"], st["xdot_o"] = q_new, dq, x_e, e_x, xdot_e, xdot_o
        st["z_o"], st["z_r"], st["manipulability"], st["damping"] = zs["o"], zs["r"], w, lam
        return q_new, dq
