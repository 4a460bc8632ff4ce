"""The compiled tick of the kinematic level: the paper's steps (``paper``) and the
departures (one module each) composed in one numba call, on named records.

    tick(arm, prm, st, inp) -> (θ_d, θ̇_d)

* ``arm`` (ARM_DTYPE): the arm as the level sees it, fixed per controller: the FK chain
  (``slave.fk_kernel``), the joint box and speed limits, capsule radii, s0's axis;
* ``prm`` (``param_record``): every parameter by name, the paper's as ``prm.k_e``, a
  departure's as ``prm.<table>_<key>`` (``prm.approach_d_s`` is
  ``controller.kinematic.approach.d_s``);
* ``st`` (STATE_DTYPE): what carries over between ticks (θ_d, θ_r, the gates' filters,
  the per-link obstacle memory) and this tick's diagnostics;
* ``inp`` (INPUT_DTYPE): this tick's dt, x_d, ẋ_d and collision.

The same steps written with numpy are ``slave.kinematic.reference``; the tests run both
on seeded random inputs. Compiled because at 3×7 sizes every numpy call costs ~1 µs of
dispatch and a tick makes a few hundred of them (the reference ~320 µs a tick on the
shared test host, this ~20 µs: ``telerobot bench --only kinematic``).
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
from numba import njit

from common.kinematics import ArmKinematics
from common.messages import NO_OBSTACLE_DISTANCE_M
from common.robot_model import JOINT_LOWER, JOINT_UPPER, N_JOINTS, RESTORATION_POINTS, VELOCITY_LIMITS
from slave.fk_kernel import ArmFK, fk_chain
from slave.kinematic.approach import closing_gate, gate_filter, near_gate
from slave.kinematic.ee_speed import cap_ee_velocity
from slave.kinematic.joint_limits import NullRows, clamp_to_box, clamped_solve, no_rows, position_bounds
from slave.kinematic.limit_strip import effective_band, limit_push
from slave.kinematic.onset import onset_step
from slave.kinematic.other_links import link_weights, other_link_rows, remember
from slave.kinematic.paper import (
    avoiding_speed,
    blend_alpha,
    ee_velocity,
    gram,
    manipulability,
    matvec,
    pinv_nullspace,
    point_jacobian,
    restoring_rows,
    row_times,
)
from slave.kinematic.parallel import parallel_ee_velocity
from slave.kinematic.params import KinematicParams
from slave.kinematic.pinv_damping import damping
from slave.kinematic.speed_caps import base_speed_cap, hand_speed_cap
from slave.kinematic.w2_restore import w2_restoring_speed

EE = N_JOINTS  # row of the EE in the joint points A (8, 3): S0..W2, then the EE
F8, I8, B1 = np.float64, np.int64, np.bool_
N_R = len(RESTORATION_POINTS)

ARM_DTYPE = np.dtype(
    [
        ("rot_p", F8, (N_JOINTS, 3, 3)),  # FK chain: joint placements (slave.fk_kernel)
        ("pos_p", F8, (N_JOINTS, 3)),  # [m]
        ("ee_local", F8, 3),  # [m] EE in the last joint's frame
        ("lower", F8, N_JOINTS),  # [rad] the joint box (URDF shrunk by joint_limits.margin)
        ("upper", F8, N_JOINTS),  # [rad]
        ("vmax", F8, N_JOINTS),  # [rad/s] joint speed limits (URDF × joint_limits.velocity_fraction)
        ("radii", F8, N_JOINTS),  # [m] capsule radius of each arm segment (other_links)
        ("s0_origin", F8, 3),  # [m] a point on s0's axis (base_cap)
        ("s0_axis", F8, 3),  # s0's axis, a unit vector fixed in the world
        ("ridx", I8, N_R),  # joint points restored by (14): S1, E1, W1
    ],
    align=True,
)

STATE_DTYPE = np.dtype(
    [
        ("q", F8, N_JOINTS),  # [rad] θ_d
        ("dq", F8, N_JOINTS),  # [rad/s] θ̇_d of the last tick
        ("qr", F8, N_JOINTS),  # [rad] θ_r, the parallel system (11)
        ("x_e", F8, 3),  # [m] EE of θ_d at the start of the last tick
        ("e_x", F8, 3),  # [m] (5)
        ("xdot_e", F8, 3),  # [m/s] (5), capped (ee_speed)
        ("xdot_o", F8, 3),  # [m/s] (8) through the gate
        ("z_o", F8, N_JOINTS),  # [rad/s] (17)
        ("z_r", F8, N_JOINTS),  # [rad/s] (18)
        ("alpha", F8),  # (20)
        ("d", F8),  # [m] the collision's distance (NO_OBSTACLE_DISTANCE_M: none)
        ("l", I8),  # link whose point gets the row of (10), 0: none this tick
        ("speed", F8),  # [m/s] |ẋ_o| of (8) after the caps, before the gate
        ("beta_near", F8),  # the distance part of the approach gate
        ("beta_close", F8),  # its filtered closing part (carries over)
        ("beta", F8),  # the whole gate of (8), onset ramp included
        ("onset", F8),  # the onset ramp's level (carries over)
        ("mem", F8, (N_JOINTS, 3)),  # [m] per link: its last obstacle point (other_links)
        ("mem_age", F8, N_JOINTS),  # [s] since then
        ("manipulability", F8),  # [m³/rad³] of J_e
        ("damping", F8),  # [m/rad] λ of J_e†
    ],
    align=True,
)

INPUT_DTYPE = np.dtype(
    [
        ("dt", F8),  # [s] this tick's step
        ("x_d", F8, 3),  # [m] target
        ("xdot_d", F8, 3),  # [m/s] its feed-forward velocity
        ("obstacle", B1),  # the collision reports an obstacle
        ("d", F8),  # [m] its distance
        ("l", I8),  # links above p_cr (1..7)
        ("p_cr", F8, 3),  # [m] closest point on the arm
        ("p_co", F8, 3),  # [m] closest point on the obstacle
        ("has_n", B1),  # a direction n is known (p_cr ≠ p_co now or before)
        ("n", F8, 3),  # (p_cr − p_co)/d, the direction of (8)
        ("v_obs_n", F8),  # [m/s] n · the obstacle point's velocity (approach gate)
        ("has_links", B1),  # per-link data below are valid
        ("link_d", F8, N_JOINTS),  # [m] each link's own obstacle distance
        ("link_p_co", F8, (N_JOINTS, 3)),  # [m] and point
    ],
    align=True,
)


def _flat_fields(params: KinematicParams) -> dict[str, tuple[type, bool | int | float]]:
    """{record field: (declared type, value)}: the paper's fields by name, a departure's
    as <table>_<key>."""
    out: dict[str, tuple[type, bool | int | float]] = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if dataclasses.is_dataclass(v):
            hints = typing.get_type_hints(type(v))
            for g in dataclasses.fields(v):
                out[f"{f.name}_{g.name}"] = (hints[g.name], getattr(v, g.name))
        else:
            out[f.name] = (typing.get_type_hints(type(params))[f.name], v)
    return out


def param_record(params: KinematicParams, avoidance: bool, restoration: bool) -> np.ndarray:
    """(1,) record of every parameter by name (module docstring), with the level's
    switches ``avoidance`` and ``restoration`` ([controller] avoidance / restoration)."""
    flat = _flat_fields(params) | {"avoidance": (bool, avoidance), "restoration": (bool, restoration)}
    lower, upper = _box(params)
    flat["limit_strip_band"] = (float, effective_band(params.limit_strip.band, lower, upper))
    kinds = {bool: B1, int: I8, float: F8}
    rec = np.zeros(1, np.dtype([(k, kinds[tp]) for k, (tp, _) in flat.items()]))
    rec[0] = tuple(tp(v) for tp, v in flat.values())
    return rec


def _box(params: KinematicParams) -> tuple[np.ndarray, np.ndarray]:
    m = params.joint_limits.margin
    return JOINT_LOWER + m, JOINT_UPPER - m


def arm_record(kin: ArmKinematics, params: KinematicParams, radii: np.ndarray) -> np.ndarray:
    """(1,) ARM_DTYPE record of arm ``kin`` under ``params`` (box and speed limits)."""
    fk = ArmFK(kin)
    rot0, s0 = kin.link_pose(np.zeros(N_JOINTS), 0)  # s0 turns about a fixed world axis
    lower, upper = _box(params)
    rec = np.zeros(1, ARM_DTYPE)
    rec[0] = (
        fk.rot_p,
        fk.pos_p,
        fk.ee_local,
        lower,
        upper,
        params.joint_limits.velocity_fraction * VELOCITY_LIMITS,
        radii,
        s0,
        rot0[:, 2],
        np.array(RESTORATION_POINTS, dtype=np.int64),
    )
    return rec


@njit(cache=True)
def fk(arm, q):
    """(A (8, 3): joint points S0..W2 and the EE [m], J6 (6, 7): world spatial Jacobian) at q."""
    A = np.empty((N_JOINTS + 1, 3))
    R = np.empty((3, 3))
    J6 = np.empty((6, N_JOINTS))
    fk_chain(arm.rot_p, arm.pos_p, arm.ee_local, q, A, R, J6, True)
    return A, J6


@njit(cache=True)
def obstacle_stage(arm, prm, st, inp):
    """This tick's collision as (8) and (20) read it, through the departures that act on
    them: st.d, st.alpha (20); the per-link memory (other_links); st.speed = |ẋ_o| of (8)
    capped on the hand and link 1 (speed_caps); st.l the link that gets the row of (10)
    (0: none); st.beta_near (approach). Advances the onset ramp and returns its factor.
    The hand cap uses st.x_e, the EE of the last tick."""
    dt = inp.dt
    for j in range(N_JOINTS):
        st.mem_age[j] += dt
    st.l = 0
    st.speed = 0.0
    st.beta_near = 0.0
    st.alpha = 0.0
    if not inp.obstacle:
        st.d = NO_OBSTACLE_DISTANCE_M
        st.mem_age[:] = np.inf
    else:
        st.d = inp.d
        if prm.avoidance:
            remember(st.mem, st.mem_age, inp.l, inp.p_co, inp.has_links, inp.link_d, inp.link_p_co, prm.d_o)
            st.alpha = blend_alpha(inp.d, prm.d_o, prm.d_r)
            speed = avoiding_speed(inp.d, prm.d_o, prm.d_c, prm.v_max)
            if inp.l == N_JOINTS and speed > 0.0:
                speed = hand_speed_cap(speed, inp.p_cr, st.x_e, prm.hand_cap_omega_max)
            elif inp.l == 1 and speed > 0.0 and inp.has_n:
                speed = base_speed_cap(speed, inp.p_cr, inp.n, arm.s0_origin, arm.s0_axis, prm.base_cap_omega_max)
            if speed > 0.0 and inp.has_n:
                st.speed = speed
                st.l = inp.l
                st.beta_near = (
                    near_gate(inp.d, prm.approach_d_s, prm.approach_d_s_band) if prm.approach_enabled else 1.0
                )
    if prm.onset_tau_s <= 0.0:
        return 1.0
    st.onset = onset_step(st.onset, dt, st.speed > 0.0, prm.onset_tau_s)
    return st.onset


@njit(cache=True)
def tick(arm_rec, prm_rec, st_rec, inp_rec):
    """One tick of the kinematic level and of the parallel system (module docstring).
    Updates st in place: (θ_d, θ̇_d) after the tick are st.q, st.dq [rad], [rad/s]
    (nothing returned: boxing two new arrays cost ~1 µs a tick)."""
    arm, prm, st, inp = arm_rec[0], prm_rec[0], st_rec[0], inp_rec[0]
    dt = inp.dt
    q = st.q.copy()
    qr = st.qr.copy()
    Ad, J6d = fk(arm, q)
    Ar, J6r = fk(arm, qr)
    onset = obstacle_stage(arm, prm, st, inp)  # (8), (20) and what acts on them; the onset ramp
    alpha = st.alpha

    x_e = Ad[EE].copy()
    e_x, xdot_e = ee_velocity(inp.x_d, inp.xdot_d, x_e, prm.k_e)  # (5)
    xdot_e = cap_ee_velocity(xdot_e, prm.ee_speed_xdot_max)  # ee_speed
    je = point_jacobian(J6d, x_e, N_JOINTS)
    restore = prm.restoration and alpha < 1.0 and prm.k_r > 0.0
    push = limit_push(q, arm.lower, arm.upper, prm.limit_strip_band, prm.limit_strip_gain)  # z_lim: limit_strip
    if restore:  # w2_restore
        push[N_JOINTS - 1] += w2_restoring_speed(
            q[N_JOINTS - 1], qr[N_JOINTS - 1], prm.k_r, 1.0 - alpha, prm.w2_restore_speed_max
        )
    g = gram(je)
    w = manipulability(g)
    lam = damping(w, prm.pinv_damping_w0, prm.pinv_damping_lambda_max)  # pinv_damping
    jp, nproj = pinv_nullspace(je, g, lam)  # (6) unclamped: diagnostics and the closing speed
    dq_task = matvec(jp, xdot_e) + matvec(nproj, push)

    # (8) through the approach gate (approach, onset), the row of (10), the other links' rows
    avoid = st.l >= 1 and st.speed > 0.0
    jo = np.zeros((3, N_JOINTS))
    b_close = 0.0
    if avoid:
        jo = point_jacobian(J6d, inp.p_cr, st.l)  # J_o: p_cr on link l of the θ_d arm
        b_close = closing_gate(inp.n, jo, dq_task, inp.v_obs_n, prm.approach_speed_ref)
    st.beta_close = gate_filter(st.beta_close, b_close, dt, prm.approach_rise_s, prm.approach_release_s)
    st.beta = max(st.beta_near, st.beta_close) * onset
    xdot_o = np.zeros(3)
    vj_o = np.zeros(N_JOINTS)
    if avoid:
        xdot_o = (st.beta * st.speed) * inp.n
        vj_o = row_times(xdot_o, jo)
    vv_o = xdot_o[0] ** 2 + xdot_o[1] ** 2 + xdot_o[2] ** 2
    ex_vj = np.zeros((N_JOINTS, N_JOINTS))
    ex_vv = np.zeros(N_JOINTS)
    nx = 0
    if prm.other_links_enabled and vv_o > 0.0:
        ex_vj, ex_vv, nx = other_link_rows(
            Ad,
            J6d,
            arm.radii,
            st.l,
            st.d,
            inp.p_co,
            st.mem,
            link_weights(st.mem_age, prm.other_links_memory_s),
            st.beta,
            prm.d_o,
            prm.d_c,
            prm.v_max,
            prm.hand_cap_omega_max,
            prm.base_cap_omega_max,
            arm.s0_origin,
            arm.s0_axis,
        )

    # the parallel system (11), its EE closed on θ_d's (parallel), under the same limits
    x_e_r = Ar[EE].copy()
    lbr, ubr = position_bounds(qr, arm.lower, arm.upper, prm.joint_limits_brake)
    dqr, _, _ = clamped_solve(
        point_jacobian(J6r, x_e_r, N_JOINTS),
        parallel_ee_velocity(xdot_e, x_e, x_e_r, prm.parallel_k_p),
        limit_push(qr, arm.lower, arm.upper, prm.limit_strip_band, prm.limit_strip_gain),
        lbr,
        ubr,
        arm.vmax,
        prm,
        no_rows(),
    )
    st.qr[:] = clamp_to_box(qr + dt * dqr, arm.lower, arm.upper)

    vj_r = np.zeros(N_JOINTS)
    vv_r = 0.0
    if restore:  # (14): S1, E1, W1 of θ_r (before this tick's step) against θ_d's
        vj_r, vv_r = restoring_rows(Ar, Ad, J6d, arm.ridx, prm.k_r)
    rows = NullRows(vj_o, vv_o, ex_vj, ex_vv, nx, vj_r, vv_r, alpha)

    lb, ub = position_bounds(q, arm.lower, arm.upper, prm.joint_limits_brake)
    dq, z_o, z_r = clamped_solve(je, xdot_e, push, lb, ub, arm.vmax, prm, rows)  # (21) under the limits
    q_int = q + dt * dq
    q_new = clamp_to_box(q_int, arm.lower, arm.upper)
    for i in range(N_JOINTS):
        if q_new[i] != q_int[i]:
            dq[i] = (q_new[i] - q[i]) / dt
    st.q[:] = q_new
    st.dq[:] = dq
    st.x_e[:] = x_e
    st.e_x[:] = e_x
    st.xdot_e[:] = xdot_e
    st.xdot_o[:] = xdot_o
    st.z_o[:] = z_o
    st.z_r[:] = z_r
    st.manipulability = w
    st.damping = lam
