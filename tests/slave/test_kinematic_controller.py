"""Kinematic level (slave.kinematic): (4)-(21), Lemma 1, avoidance, restoration, joint
limits, the departures, and the compiled kernel against the numpy reference. Kinematic
integration only (θ = θ_d, as Lemma 1 assumes), dt = 1 ms unless stated, seeded.

Tolerances are stated at each assertion.
"""

import math

import numpy as np
import pytest

from common.errors import ConfigError
from common.kinematics import ArmKinematics
from common.messages import ArmCollision
from common.robot_model import JOINT_LOWER, JOINT_UPPER, NATURAL_POSTURE, RESTORATION_POINTS, VELOCITY_LIMITS
from slave.fk_kernel import ArmFK
from slave.kinematic import (
    KinematicController,
    KinematicInputError,
    KinematicParams,
    arm_radii,
    bench_kinematic_tick_us,
    kinematic_params,
    paper,
    reference,
)
from slave.kinematic.other_links import avoidance_z, stacked_z
from slave.kinematic.row_damping import damped_reduced_z
from slave.kinematic.speed_caps import base_speed_cap

DT = 1e-3  # [s]
INF7 = np.full(7, math.inf)  # no joint speed limit (reference.epsilon2's vmax)


def rows_params(damping, floor, z_max=math.inf, vmax=INF7):
    """The row parameters as reference.epsilon2 takes them."""
    return (damping, floor, z_max, vmax)


def default_rows():
    p = KinematicParams()
    return rows_params(
        p.rows.damping, p.rows.velocity_floor, p.rows.z_max, p.joint_limits.velocity_fraction * VELOCITY_LIMITS
    )


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("right")


def sphere_collision(kin, q, c, r):
    """Closest point of the arm skeleton (segments between joint points) to a sphere of
    centre c and radius r, as perception reports it (segment k -> links_above = k)."""
    pts = kin.joint_points(q)
    best = None
    for k in range(1, 8):
        a, ab = pts[k - 1], pts[k] - pts[k - 1]
        p = a + np.clip((c - a) @ ab / (ab @ ab), 0.0, 1.0) * ab
        dist = float(np.linalg.norm(c - p))
        if best is None or dist < best[0]:
            best = (dist, p, k)
    dist, p, k = best
    return ArmCollision(p_cr=p, p_co=c + r * (p - c) / dist, d=max(dist - r, 0.0), links_above=k, obstacle=True)


def make(kin, **kw):
    return KinematicController(kinematic_params(kw.pop("params", {})), kin, NATURAL_POSTURE, **kw)


NO_ONSET = {"onset": {"tau_s": 0.0}}  # (8) at once, without the onset ramp


# --- configuration -----------------------------------------------------------------
def test_params_from_tables_and_validation():
    p = kinematic_params({"k_e": 10, "d_c": 0.09, "approach": {"d_s": 0.12}, "onset": {"tau_s": 0.1}})
    assert p.k_e == 10.0 and p.d_c == 0.09 and p.d_o == 0.25
    assert p.approach.d_s == 0.12 and p.approach.d_s_band == 0.03 and p.onset.tau_s == 0.1
    assert KinematicParams().k_e == 25.0 and KinematicParams().ee_speed.xdot_max == 1.0
    with pytest.raises(ConfigError, match="d_r"):
        kinematic_params({"d_r": 0.3})
    with pytest.raises(ConfigError, match="d_c"):
        kinematic_params({"d_c": 0.3})
    with pytest.raises(ConfigError, match=r"controller\.kinematic\.gain"):
        kinematic_params({"gain": 1.0})
    with pytest.raises(ConfigError, match=r"controller\.kinematic\.approach\.speed_ref must be > 0"):
        kinematic_params({"approach": {"speed_ref": 0.0}})
    with pytest.raises(ConfigError, match=r"controller\.kinematic\.rows\.dampin\b"):
        kinematic_params({"rows": {"dampin": 0.1}})  # a typo inside a table names the table's keys
    with pytest.raises(ConfigError, match="approach.d_s"):  # across tables: d_c <= d_s
        kinematic_params({"d_c": 0.14})
    with pytest.raises(ConfigError):
        kinematic_params({"k_e": -1.0})


@pytest.mark.parametrize(
    "old, new",
    [("onset_s", "onset.tau_s"), ("row_damping", "rows.damping"), ("multi_link", "other_links.enabled"),
     ("hand_omega_max", "hand_cap.omega_max"), ("joint_margin", "joint_limits.margin")],
)  # fmt: skip
def test_old_flat_key_names_its_new_place(old, new):
    """Scenario files written for the one-table layout fail with the key to use instead."""
    with pytest.raises(ConfigError, match=rf"controller\.kinematic\.{old} -> controller\.kinematic\.{new}"):
        kinematic_params({old: 0.1, "k_e": 20.0})


def test_scenario_sets_the_nested_keys():
    """--set reaches a departure's table; an old flat key through --set gets the new name."""
    from common import scenario
    from common.config import from_dict
    from slave.config import ControllerConfig

    def params(overrides):
        sc = scenario.load("restoration", overrides)
        return kinematic_params(from_dict(ControllerConfig, sc.section("controller"), "controller").kinematic)

    assert params(["controller.kinematic.onset.tau_s=0.05"]).onset.tau_s == 0.05
    with pytest.raises(ConfigError, match=r"controller\.kinematic\.onset\.tau_s"):
        params(["controller.kinematic.onset_s=0.05"])


# --- Jacobians ---------------------------------------------------------------------
def _fd(f, q, h=1e-6):
    cols = []
    for j in range(7):
        e = np.zeros(7)
        e[j] = h
        cols.append((f(q + e) - f(q - e)) / (2 * h))
    return np.array(cols).T


def test_jacobians_match_finite_differences(kin):
    """The kernel's point Jacobians (paper.point_jacobian on the compiled FK) vs central FD
    of the FK and vs Pinocchio: EE, S1/E1/W1 and an arbitrary p_cr on each link; 1e-6
    against FD, 1e-12 against Pinocchio."""
    rng = np.random.default_rng(4)
    fk = ArmFK(kin)
    for q in [NATURAL_POSTURE.copy()] + [rng.uniform(JOINT_LOWER, JOINT_UPPER) for _ in range(4)]:
        fk.update(q)
        pts = kin.joint_points(q)
        assert np.abs(fk.A - pts).max() < 1e-12
        je = paper.point_jacobian(fk.J6, fk.A[7], 7)
        assert np.abs(je - _fd(lambda x: kin.ee_position(x), q)).max() < 1e-6
        assert np.abs(je - kin.ee_jacobian(q)).max() < 1e-12
        for i in RESTORATION_POINTS:
            jr = paper.point_jacobian(fk.J6, pts[i], i)
            assert np.abs(jr - _fd(lambda x, i=i: kin.joint_points(x)[i], q)).max() < 1e-6
        for link in range(7):  # J_o: a world point rigidly attached to the link after joint `link`
            R0, t0 = kin.link_pose(q, link)
            p = t0 + R0 @ rng.normal(scale=0.05, size=3)
            local = R0.T @ (p - t0)

            def moved(x, link=link, local=local):
                R, t = kin.link_pose(x, link)
                return R @ local + t

            jo = paper.point_jacobian(fk.J6, p, link + 1)
            assert np.abs(jo - _fd(moved, q)).max() < 1e-6
            assert np.abs(jo - kin.point_jacobian(q, link, p)).max() < 1e-12
            assert np.all(jo[:, link + 1 :] == 0.0)


# --- dimension reduction (10) with a rank-2 J_o --------------------------------------
def test_rank2_collision_point_still_avoids_through_10(kin):
    rng = np.random.default_rng(5)
    q = NATURAL_POSTURE.copy()
    pts = kin.joint_points(q)
    p_cr = 0.5 * (pts[1] + pts[2])  # on segment S1-E0: moved by s0, s1 only, l = 2
    u, sv, _ = np.linalg.svd(kin.point_jacobian(q, 1, p_cr))
    # a generic direction, well out of the 2-D range of J_o: half along its left null vector
    n = u[:, 2] + u[:, :2] @ rng.normal(size=2) / np.sqrt(2.0)
    n /= np.linalg.norm(n)
    d = 0.12  # < d_r: alpha = 1, full avoidance; < d_o - so |xdot_o| = gamma v_max
    col = ArmCollision(p_cr=p_cr, p_co=p_cr - d * n, d=d, links_above=2, obstacle=True)
    # slow enough that no joint-velocity scaling interferes; (8) at once, no onset ramp
    params = kinematic_params({"v_max": 0.05, **NO_ONSET})
    xdot_o = params.v_max * (params.d_o - d) / (params.d_o - params.d_c) * n

    j_o = kin.point_jacobian(q, 1, p_cr)
    assert np.linalg.matrix_rank(j_o, tol=1e-9) == 2
    sol, *_ = np.linalg.lstsq(j_o, xdot_o, rcond=None)
    assert np.linalg.norm(j_o @ sol - xdot_o) > 0.05 * np.linalg.norm(xdot_o)  # (7) has no solution

    xdot_d = np.array([0.02, -0.01, 0.01])  # [m/s] the EE task runs at the same time
    for ref in (False, True):
        ctl = KinematicController(params, kin, q, restoration=False, reference=ref)
        _, dq = ctl.step(DT, kin.ee_position(q), xdot_d, col)
        assert ctl.alpha == 1.0
        assert np.all(np.abs(dq) < 0.9 * VELOCITY_LIMITS)  # no scaling interfered
        assert np.abs(kin.ee_jacobian(q) @ dq - xdot_d).max() < 1e-9  # EE task unaffected
        v_cr = j_o @ dq
        # (10): x_o'^T x_o = x_o'^T J_o dq up to the row damping, the fraction
        # |r|^2/(|r|^2 + row_damping^2) of the push: p_cr close to the shoulder moves
        # ~0.07 m along n per rad of null-space motion, so 0.73 of it at 0.04 m/rad
        # (0.003 without avoidance): p_cr moves away along x_o
        assert v_cr @ xdot_o > 0.65 * (xdot_o @ xdot_o)
        free = KinematicController(params, kin, q, avoidance=False, restoration=False, reference=ref)
        _, dq_free = free.step(DT, kin.ee_position(q), xdot_d, col)
        assert (j_o @ dq_free) @ xdot_o < 0.5 * (xdot_o @ xdot_o)


def test_reduced_solution_meets_scalar_constraint(kin):
    """(15)-(17) as the paper writes them (paper.reduced_row, reduced_solution with ε = 0):
    vᵀ J_o (θ̇_0 + N z) = vᵀ v to 1e-9 relative, and z moves the EE by nothing (J N z < 1e-9);
    the damped kernel form (row_damping) at a vanishing damping gives the same z (1e-6)."""
    rng = np.random.default_rng(6)
    q = NATURAL_POSTURE.copy()
    J = kin.ee_jacobian(q)
    jp = np.linalg.pinv(J)
    N = np.eye(7) - jp @ J
    dq0 = jp @ rng.normal(scale=0.05, size=3)
    for l in (2, 4, 7):
        p = 0.5 * (kin.joint_points(q)[l - 1] + kin.joint_points(q)[l])  # mid-segment, not the EE
        jo = kin.point_jacobian(q, l - 1, p)
        v = rng.normal(scale=0.2, size=3)
        row, rr, s = paper.reduced_row(v @ jo, float(v @ v), N, dq0)
        z = paper.reduced_solution(row, rr, s, 0.0)
        assert v @ jo @ (dq0 + N @ z) == pytest.approx(v @ v, rel=1e-9)  # (15)
        assert np.abs(J @ N @ z).max() < 1e-9
        zk = damped_reduced_z(v @ jo, float(v @ v), N, dq0, 1e-9, 0.0, 1e9, INF7)
        assert np.abs(zk - z).max() < 1e-6 * max(1.0, np.abs(z).max())


# --- Lemma 1 -----------------------------------------------------------------------
@pytest.mark.parametrize("offset", [(0.08, 0.0, 0.0), (0.0, -0.06, 0.04), (-0.05, 0.05, -0.05)])
def test_lemma1_held_target_reached(kin, offset):
    ctl = make(kin)
    target = ctl.x_e + np.array(offset)
    errs = []
    for _ in range(2000):  # 2 s
        ctl.step(DT, target, None, None)
        errs.append(np.linalg.norm(ctl.e_x))
    errs = np.array(errs)
    t_1mm = (np.argmax(errs < 1e-3) + 1) * DT
    assert errs[-1] < 1e-6 and t_1mm < 2.0, f"reached 1 mm at {t_1mm:.3f} s"
    assert np.all(np.diff(errs) <= 1e-12)  # V = e^T K e / 2 never increases (Lemma 1)
    assert np.abs(ctl.theta_d - ctl.q_p).max() < 1e-9  # no obstacle: parallel system = arm


def test_hold_without_command_and_last_target(kin):
    ctl = make(kin)
    x0 = ctl.x_e.copy()
    for _ in range(100):
        q, dq = ctl.step(DT, None, None, None)
    assert np.abs(q - NATURAL_POSTURE).max() < 1e-12 and np.abs(dq).max() < 1e-12
    target = x0 + np.array([0.0, 0.0, 0.05])
    ctl.step(DT, target, None, None)
    for _ in range(1000):
        ctl.step(DT, None, None, None)  # keeps going to the last target
    assert np.linalg.norm(ctl.x_e - target) < 1e-4 and np.allclose(ctl.x_d, target)


def test_bad_input_rejected_state_untouched(kin):
    ctl = make(kin)
    ctl.step(DT, ctl.x_e + 0.01, None, None)
    q = ctl.theta_d.copy()
    bad = [
        (DT, [np.nan, 0, 0], None, None),
        (0.0, ctl.x_e, None, None),
        (DT, np.zeros(2), None, None),
        (DT, ctl.x_e, [0, np.inf, 0], None),
        (DT, ctl.x_e, None, ArmCollision(p_cr=np.array([np.nan, 0, 0]), d=0.1, links_above=2, obstacle=True)),
    ]
    for args in bad:
        with pytest.raises(KinematicInputError):
            ctl.step(*args)
    assert np.array_equal(ctl.theta_d, q)


# --- avoidance and restoration -------------------------------------------------------
def _obstacle_run(kin, avoidance, restoration=True, leave_s=3.0, total_s=8.0, ref=False):
    """EE held; a 5 cm sphere comes from 0.45 m to 0.16 m beside the elbow (E1) in 1 s,
    stays until leave_s, then goes back out in 0.5 s."""
    ctl = make(kin, avoidance=avoidance, restoration=restoration, reference=ref)
    x0 = ctl.x_e.copy()
    e1 = kin.joint_points(NATURAL_POSTURE)[3]
    far, near = e1 + np.array([0.0, -0.45, 0.0]), e1 + np.array([0.0, -0.16, 0.0])
    log = []
    for k in range(int(round(total_s / DT))):
        t = k * DT
        if t < 1.0:
            c = far + (near - far) * t
        elif t < leave_s:
            c = near
        else:
            c = near + (far - near) * min((t - leave_s) / 0.5, 1.0)
        col = sphere_collision(kin, ctl.theta_d, c, 0.05)
        q, _ = ctl.step(DT, x0, np.zeros(3), col)
        elbow_d = np.linalg.norm(kin.joint_points(q)[3] - c) - 0.05
        log.append((t, col.d, np.linalg.norm(ctl.x_e - x0), np.abs(q - ctl.q_p).max(), ctl.alpha, elbow_d))
    return np.array(log)


def test_obstacle_near_elbow_is_avoided_with_ee_held(kin):
    on = _obstacle_run(kin, avoidance=True, total_s=3.0)
    off = _obstacle_run(kin, avoidance=False, total_s=3.0)
    hold = (on[:, 0] >= 1.5) & (on[:, 0] < 3.0)
    assert off[hold, 1].min() < 0.115  # without avoidance the sphere gets to 0.11 m
    assert on[:, 1].min() > 0.14  # with it the arm never lets it closer than 0.14 m (d_c = 0.10)
    assert on[hold, 5].min() > off[hold, 5].max() + 0.05  # the elbow itself moved away (> 5 cm)
    assert on[:, 2].max() < 1e-2  # EE error < 1 cm throughout (in fact ~1e-5 m)
    assert on[:, 4].max() > 0.5  # alpha engaged


@pytest.mark.slow
def test_restoration_after_obstacle_leaves(kin):
    log = _obstacle_run(kin, avoidance=True, restoration=True, leave_s=3.0, total_s=9.0)
    t, gap, ee = log[:, 0], log[:, 3], log[:, 2]
    assert gap[(t > 2.5) & (t < 3.0)].min() > 0.15  # the posture really deviated
    gone = np.argmax((t > 3.0) & (log[:, 1] > KinematicParams().d_o))  # first tick with d > d_o
    back = gone + np.argmax(gap[gone:] < 0.05)
    assert gap[back] < 0.05 and (back - gone) * DT < 5.0, f"restored in {(back - gone) * DT:.2f} s"
    assert gap[-1] < 0.01
    assert ee.max() < 5e-3  # the EE stays put while the posture changes twice
    # without restoration the deviation stays
    stay = _obstacle_run(kin, avoidance=True, restoration=False, leave_s=3.0, total_s=6.0)
    assert stay[-1, 3] > 0.15


@pytest.mark.slow
def test_kernel_matches_reference_over_a_run(kin):
    """2.5 s of the elbow run (approach, avoidance, restoration): compiled kernel and numpy
    reference give the same trajectory, to 1e-9 (m, rad, and α)."""
    a = _obstacle_run(kin, avoidance=True, leave_s=1.5, total_s=2.5)
    b = _obstacle_run(ArmKinematics("right"), avoidance=True, leave_s=1.5, total_s=2.5, ref=True)
    assert np.abs(a - b).max() < 1e-9


# --- joint limits --------------------------------------------------------------------
@pytest.mark.slow
def test_joint_limits_never_violated_random_targets(kin):
    """20 s of random targets (some unreachable) every 0.4 s, random obstacles, starting
    with e1 close to its lower limit: θ_d stays inside the box, θ̇_d inside 0.9 x limits."""
    rng = np.random.default_rng(7)
    q0 = NATURAL_POSTURE.copy()
    q0[3] = 0.05  # e1 lower limit -0.05
    ctl = KinematicController(kinematic_params(NO_ONSET), kin, q0)  # obstacles hit at once: harder
    lo, hi = JOINT_LOWER + 0.02 - 1e-12, JOINT_UPPER - 0.02 + 1e-12
    vcap = 0.9 * VELOCITY_LIMITS + 1e-9
    target, c = ctl.x_e.copy(), None
    worst = np.inf  # [rad] closest approach of any joint to its URDF limit
    for k in range(20000):
        if k % 400 == 0:
            target = rng.uniform([0.2, -1.1, -0.5], [1.2, 0.4, 0.9])
            c = rng.uniform([0.2, -0.9, -0.2], [0.9, 0.0, 0.8]) if rng.random() < 0.5 else None
        col = sphere_collision(kin, ctl.theta_d, c, 0.05) if c is not None else None
        q, dq = ctl.step(DT, target, None, col)
        assert np.all(q >= lo) and np.all(q <= hi), f"limit at tick {k}: {q}"
        assert np.all(np.abs(dq) <= vcap), f"velocity at tick {k}: {dq}"
        assert np.all(np.isfinite(ctl.q_p)) and np.all(ctl.q_p >= lo) and np.all(ctl.q_p <= hi)
        worst = min(worst, float(np.min(np.minimum(q - JOINT_LOWER, JOINT_UPPER - q))))
    assert worst < 0.03  # the run did drive some joint onto the box (w1, here), so this tested something


# --- speed: measured by `telerobot bench` (kinematic_tick_us), not asserted here --------
def test_kinematic_bench_reports_a_median():
    """The bench workload runs the whole active tick (obstacle near, restoration on); a
    time bound would fail on a slow shared host (it did: 121 µs on one, 31 µs on another)."""
    us = bench_kinematic_tick_us(repeats=50, warmup=10)
    assert math.isfinite(us) and us > 0.0


# --- several links at once (multi_link) ------------------------------------------------
def _rows(kin, rng, n_extra):
    q = NATURAL_POSTURE + rng.uniform(-0.3, 0.3, 7)
    jac = kin.ee_jacobian(q)
    jp = jac.T @ np.linalg.inv(jac @ jac.T)
    nproj = np.eye(7) - jp @ jac
    dq0 = jp @ rng.uniform(-0.1, 0.1, 3)
    pts = kin.joint_points(q)
    v = rng.uniform(-0.2, 0.2, 3)
    j_main = kin.point_jacobian(q, 3, pts[3] + 0.05 * (pts[4] - pts[3]))
    extra = [
        (rng.uniform(-0.2, 0.2, 3), kin.point_jacobian(q, k, 0.5 * (pts[k] + pts[k + 1]))) for k in (1, 5, 6)[:n_extra]
    ]
    return v, j_main, extra, nproj, dq0


def test_other_link_rows_are_inequalities_met_by_the_active_set(kin):
    """The active set (other_links.avoidance_z): the closest point's row of (10) as an
    equality, the other links' rows as v_kᵀ J_k θ̇ ≥ v_kᵀ v_k. Checked on random postures
    and rows (2 other links: W2 spins in the null space without moving points on the arm's
    axis, so three rows are what it can meet), nearly undamped, with the numpy reference:
    with every other row already met by (17) alone it is exactly (17); otherwise the rows
    the single-row solution violated end up met (to 1e-6 relative) whenever the stack is
    solvable; and the compiled avoidance_z gives the reference's z (to 1e-12 rad/s at the
    default damping)."""
    rng = np.random.default_rng(3)
    undamped = rows_params(1e-6, 0.0)
    n_active = n_met = 0
    for _ in range(100):
        v, jm, extra, nproj, dq0 = _rows(kin, rng, 2)
        z = reference.avoidance_z(v, jm, extra, nproj, dq0, undamped)
        z1 = reference.reduced_z(v, jm, nproj, dq0, undamped)
        dq, dq1 = dq0 + nproj @ z, dq0 + nproj @ z1
        ratio = np.array([float(vk @ jk @ dq) / float(vk @ vk) for vk, jk in extra])
        ratio1 = np.array([float(vk @ jk @ dq1) / float(vk @ vk) for vk, jk in extra])
        if (ratio1 >= 1.0).all():
            assert np.array_equal(z, z1)
        else:
            n_active += 1
            R = np.vstack([v @ jm @ nproj] + [vk @ jk @ nproj for vk, jk in extra])
            if np.linalg.svd(R, compute_uv=False)[-1] > 1e-3:  # the full stack is solvable
                n_met += 1
                assert abs(float(v @ jm @ dq) - float(v @ v)) < 1e-6 * float(v @ v)  # closest point: equality
                assert ratio[ratio1 < 1.0].min() > 1.0 - 1e-6, (ratio, ratio1)
        # the compiled version, at the default damping (nearly undamped the stack is too
        # ill-conditioned for two solvers to agree to 1e-12)
        rp = default_rows()
        z = reference.avoidance_z(v, jm, extra, nproj, dq0, rp)
        vj_x = np.array([vk @ jk for vk, jk in extra])
        vv_x = np.array([float(vk @ vk) for vk, _ in extra])
        zk = avoidance_z(v @ jm, float(v @ v), vj_x, vv_x, len(extra), nproj, dq0, *rp)
        assert np.abs(zk - z).max() < 1e-12
    assert n_active >= 20 and n_met >= 10, (n_active, n_met)  # the active set really did something


def test_active_set_keeps_no_row_that_holds_its_link_back(kin):
    """A row the single-row (17) violates may be met once another row joined; as an
    equality it would then hold its link back to exactly its asked speed (a negative
    multiplier), and whether it joined flipped with the order rows were checked
    (docs/decisions.md, "Active set, one row at a time"). The result is the fixed point
    of the penalty form: z is the stack of exactly the rows it leaves short (g < 0), every
    other row is met, at default damping, to 1e-9 rad/s; compiled = numpy to 1e-12."""
    rng = np.random.default_rng(11)
    rp = default_rows()
    n_multi = 0
    for _ in range(200):
        v, jm, extra, nproj, dq0 = _rows(kin, rng, 3)
        extra = [(0.3 * vk, jk) for vk, jk in extra]  # weaker rows than the closest point's: more are met
        z = reference.avoidance_z(v, jm, extra, nproj, dq0, rp)
        dq = dq0 + nproj @ z
        g = np.array([float(vk @ jk @ dq) - float(vk @ vk) for vk, jk in extra])
        short = [k for k in range(len(extra)) if g[k] < 0.0]
        n_multi += len(short) >= 1 and len(short) < len(extra)
        vjs = np.array([v @ jm] + [extra[k][0] @ extra[k][1] for k in short])
        vvs = np.array([float(v @ v)] + [float(extra[k][0] @ extra[k][0]) for k in short])
        z_fix = reference.stacked_z(vjs, vvs, nproj, dq0, rp) if short else reference.reduced_z(v, jm, nproj, dq0, rp)
        assert np.abs(z - z_fix).max() < 1e-9, (g, short)
        vj_x = np.array([vk @ jk for vk, jk in extra])
        vv_x = np.array([float(vk @ vk) for vk, _ in extra])
        zk = avoidance_z(v @ jm, float(v @ v), vj_x, vv_x, len(extra), nproj, dq0, *rp)
        assert np.abs(zk - z).max() < 1e-12
    assert n_multi >= 10, n_multi  # cases where some, not all, rows were needed


def test_poorly_placed_row_asks_at_most_row_z_max(kin):
    """A point the null space hardly moves along v (|vᵀJN| ~ 1e-3 |v| m/rad, far below
    the damping): (17) alone would answer with |z| up to |v|/(2 damping) = 15 rad/s at
    v = 0.3 m/s and damping 0.01; rows.z_max bounds it (here 5 rad/s, to 1e-12), and a
    well-placed row is unchanged by the bound (to 10 %)."""
    rng = np.random.default_rng(11)
    q = NATURAL_POSTURE
    jac = kin.ee_jacobian(q)
    jp = jac.T @ np.linalg.inv(jac @ jac.T)
    nproj = np.eye(7) - jp @ jac
    v = np.array([0.0, 0.0, 0.3])
    j_good = kin.point_jacobian(q, 3, kin.joint_points(q)[3])
    d = nproj @ rng.normal(size=7)
    j_bad = np.outer(v / 0.3, d / np.linalg.norm(d)) * 0.01 + 1e-3 * rng.normal(size=(3, 7)) @ (np.eye(7) - nproj)
    unbounded, bounded = rows_params(0.01, 0.002), rows_params(0.01, 0.002, 5.0)
    z_inf = reference.reduced_z(v, j_bad, nproj, np.zeros(7), unbounded)
    z_cap = reference.reduced_z(v, j_bad, nproj, np.zeros(7), bounded)
    assert np.linalg.norm(z_inf) > 9.0  # unbounded: far beyond what the joints can do
    assert np.linalg.norm(z_cap) <= 5.0 + 1e-12
    good_inf = reference.reduced_z(v, j_good, nproj, np.zeros(7), unbounded)
    good_cap = reference.reduced_z(v, j_good, nproj, np.zeros(7), bounded)
    assert np.linalg.norm(good_inf) < 5.0
    assert 0.9 * np.linalg.norm(good_inf) <= np.linalg.norm(good_cap) <= np.linalg.norm(good_inf)


def test_row_asks_no_joint_beyond_its_speed_limit(kin):
    """With the joints' speed limits given (row_damping.row_speed_cap), a single reduced row
    asks no joint for more than its vmax (to 1e-12 rad/s), whatever the row's placement: a
    point near the shoulder (link 2, moved by s0 and s1 only, ~0.01-0.03 m/rad) that
    z_max = 5 rad/s alone let drive s0 at 3-5 rad/s against its 1.35 rad/s. A row that
    needs only a fraction of the limits is left as it was (to 1 %). The compiled
    damped_reduced_z and stacked_z give the reference's values (to 1e-12 rad/s)."""
    rng = np.random.default_rng(12)
    rp = default_rows()
    vmax = rp[3]
    no_joints = rows_params(*rp[:3])
    n_capped = 0
    for _ in range(200):
        v, jm, extra, nproj, dq0 = _rows(kin, rng, 1)
        pts = kin.joint_points(NATURAL_POSTURE)
        j_sh = kin.point_jacobian(NATURAL_POSTURE, 1, pts[2])  # link 2: two joints above it
        for jac in (jm, j_sh, extra[0][1]):
            z = reference.reduced_z(v, jac, nproj, dq0, rp)
            z5 = reference.reduced_z(v, jac, nproj, dq0, no_joints)
            assert np.all(np.abs(z) <= vmax + 1e-12)
            if np.all(np.abs(z5) <= 0.2 * vmax):
                assert np.linalg.norm(z - z5) <= 0.01 * np.linalg.norm(z5)
            n_capped += bool(np.any(np.abs(z5) > vmax))
            zk = damped_reduced_z(v @ jac, float(v @ v), nproj, dq0, *rp)
            assert np.abs(zk - z).max() < 1e-12
        vjs = np.array([v @ jm, v @ j_sh])
        vvs = np.array([float(v @ v)] * 2)
        zs = reference.stacked_z(vjs, vvs, nproj, dq0, rp)
        zsk = stacked_z(vjs, vvs, 2, nproj, dq0, *rp)
        assert np.abs(zsk - zs).max() < 1e-12
    assert n_capped >= 20, n_capped  # the bound really acted


# --- the hand (link 7) and its roll w2 ---------------------------------------------------
def _hand_collision(ctl, lever, d=0.15):
    """A collision point on link 7 ``lever`` m from the EE of θ_d, the obstacle d m away
    sideways (a point of the gripper beside the held EE)."""
    x_e = ctl.x_e
    p_cr = x_e + np.array([0.0, 0.0, lever])
    return ArmCollision(p_cr=p_cr, p_co=p_cr + np.array([0.0, d, 0.0]), d=d, links_above=7, obstacle=True)


@pytest.mark.parametrize("ref", [False, True])
def test_hand_point_is_asked_at_most_omega_times_its_lever(kin, ref):
    """A point on link 7 can only move by the hand turning about the held EE: its (8)
    speed is capped at hand_cap.omega_max × its distance from the EE (0.3 m/s × γ otherwise)."""
    for lever in (0.03, 0.08):
        ctl = make(kin, reference=ref, params=NO_ONSET)  # the first tick's (8), no ramp
        ctl.step(DT, ctl.x_e, np.zeros(3), _hand_collision(ctl, lever, d=0.09))
        sp = float(np.linalg.norm(ctl.xdot_o))
        assert sp == pytest.approx(KinematicParams().hand_cap.omega_max * lever, rel=1e-6)
        free = make(kin, reference=ref, params={"hand_cap": {"omega_max": 100.0}, **NO_ONSET})
        free.step(DT, free.x_e, np.zeros(3), _hand_collision(free, lever, d=0.09))
        assert float(np.linalg.norm(free.xdot_o)) == pytest.approx(KinematicParams().v_max)  # d < d_c: v_max


def _w2_run(kin, ref, total_s=3.0):
    ctl = make(kin, reference=ref)
    rolled = NATURAL_POSTURE + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    ctl.reset(rolled, q_parallel=NATURAL_POSTURE)  # the hand rolled (as avoidance at the gripper does); θ_r did not
    x0 = kin.ee_position(rolled)
    out = []
    for _ in range(int(round(total_s / DT))):
        q, _ = ctl.step(DT, x0, np.zeros(3), None)
        out.append([abs(q[6] - ctl.q_p[6]), np.linalg.norm(kin.ee_position(q) - x0), *q])
    return np.array(out)


def test_w2_is_restored_in_joint_space(kin):
    """S1, E1, W1 and the EE leave w2 free, so (14) alone never brings a rolled hand back;
    the joint-space term does, with the EE still held."""
    log = _w2_run(kin, ref=False)
    assert log[0, 0] > 0.29
    assert log[-1, 0] < 0.01  # k_r = 2/s: 0.3 rad -> < 0.01 rad within 3 s
    assert log[:, 1].max() < 1e-4  # EE held throughout
    assert np.abs(_w2_run(kin, ref=True) - log).max() < 1e-9  # the reference agrees


# --- onset ramp of (8) ------------------------------------------------------------------
@pytest.mark.parametrize("ref", [False, True])
def test_obstacle_first_seen_inside_d_o_ramps_in(kin, ref):
    """A static obstacle reported 0.12 m from the elbow link from the first tick (inside
    d_s: the gate is fully open): |ẋ_o| rises as γ(d) v_max (1 − e^(−t/onset.tau_s)) instead
    of stepping; a dropped 33 ms frame costs that frame's worth of ramp, not a restart;
    onset.tau_s = 0 gives the paper's (8) on the first tick."""
    p = KinematicParams()
    d = 0.12
    full = p.v_max * (p.d_o - d) / (p.d_o - p.d_c)  # [m/s] (8), linear γ
    pts = kin.joint_points(NATURAL_POSTURE)
    p_cr = 0.5 * (pts[2] + pts[3])  # mid upper arm (link 3)
    col = ArmCollision(p_cr=p_cr, p_co=p_cr + np.array([0.0, d, 0.0]), d=d, links_above=3, obstacle=True)
    ctl = make(kin, reference=ref)
    speeds = []
    for _ in range(100):
        ctl.step(DT, None, None, col)
        speeds.append(float(np.linalg.norm(ctl.xdot_o)))
    k = np.arange(1, 101)
    assert np.allclose(speeds, full * (1.0 - np.exp(-k * DT / p.onset.tau_s)), rtol=1e-9, atol=0.0)
    before = speeds[-1]
    for _ in range(33):  # one perception frame lost
        ctl.step(DT, None, None, None)
    ctl.step(DT, None, None, col)
    assert float(np.linalg.norm(ctl.xdot_o)) > 0.8 * before
    at_once = make(kin, reference=ref, params=NO_ONSET)
    at_once.step(DT, None, None, col)
    assert float(np.linalg.norm(at_once.xdot_o)) == pytest.approx(full, rel=1e-12)


# --- per-link collision data (two obstacles at two links) -----------------------------
def _two_spheres(kin):
    """Sphere A 14 cm outside the elbow link (3), sphere B 19 cm inside the forearm
    (link 5, the other side): bending the elbow away from A swings the forearm to B."""
    R, pts = arm_radii(), kin.joint_points(NATURAL_POSTURE)

    def place(k, gap, side):
        a, b = pts[k], pts[k + 1]
        n = np.cross(b - a, [0.0, 0.0, 1.0])
        n *= side * np.sign(n[1]) / np.linalg.norm(n)
        return 0.5 * (a + b) + n * (R[k] + gap + 0.05)

    return R, [(place(2, 0.14, -1.0), 0.05), (place(4, 0.19, 1.0), 0.05)]


def _per_link_truth(pts, R, spheres):
    """(7,) surface distance of each link to its nearest sphere, (7, 3) that sphere's
    point, (7, len(spheres)) every link-sphere distance."""
    d, pc, dd = np.full(7, 10.0), np.zeros((7, 3)), np.zeros((7, len(spheres)))
    for k in range(7):
        a, ab = pts[k], pts[k + 1] - pts[k]
        for i, (c, r) in enumerate(spheres):
            p = a + np.clip((c - a) @ ab / (ab @ ab), 0.0, 1.0) * ab
            dd[k, i] = np.linalg.norm(c - p) - r - R[k]
            if dd[k, i] < d[k]:
                d[k], pc[k] = dd[k, i], c + r * (p - c) / np.linalg.norm(p - c)
    return d, pc, dd


def _two_sphere_run(kin, per_link, ref, far_links=False, ticks=1500):
    R, spheres = _two_spheres(kin)
    ctl = make(kin, reference=ref, params=NO_ONSET)  # both spheres there from tick 0: no ramp
    x0 = ctl.x_e.copy()
    ee = 0.0
    for _ in range(ticks):
        pts = kin.joint_points(ctl.theta_d)
        d, pc, _ = _per_link_truth(pts, R, spheres)
        k = int(np.argmin(d))  # the main pair: the nearest link and sphere only
        a, ab = pts[k], pts[k + 1] - pts[k]
        p = a + np.clip((pc[k] - a) @ ab / (ab @ ab), 0.0, 1.0) * ab
        n = (p - pc[k]) / np.linalg.norm(p - pc[k])
        kw = {}
        if per_link:
            kw = dict(link_d=np.full(7, 10.0) if far_links else d, link_p_co=pc)
        col = ArmCollision(p_cr=pc[k] + d[k] * n, p_co=pc[k], d=float(d[k]), links_above=k + 1, obstacle=True, **kw)
        ctl.step(DT, x0, None, col)
        ee = max(ee, float(np.linalg.norm(ctl.x_e - x0)))
    return ctl, _per_link_truth(kin.joint_points(ctl.theta_d), R, spheres)[2], ee


@pytest.mark.slow
@pytest.mark.parametrize("ref", [False, True])
def test_per_link_data_gives_both_links_their_rows(kin, ref):
    """Two obstacles at two links, perception's main pair always naming the nearer (A at
    link 3): without per-link data link 5 gets no row against B and the elbow's escape
    from A drives it 1.5+ cm towards B; with it link 5 moves away from B too (> 3 mm)
    while link 3 still moves away from A (> 1.5 cm), both within 1.5 s, EE held < 0.1 mm."""
    R, spheres = _two_spheres(kin)
    start = _per_link_truth(kin.joint_points(NATURAL_POSTURE), R, spheres)[2]
    assert start[2, 0] == pytest.approx(0.14, abs=1e-9) and start[4, 1] == pytest.approx(0.19, abs=1e-9)
    _, without, ee0 = _two_sphere_run(kin, per_link=False, ref=ref)
    _, with_, ee1 = _two_sphere_run(kin, per_link=True, ref=ref)
    assert without[4, 1] < start[4, 1] - 0.015  # the failure: link 5 pushed into B
    assert with_[4, 1] > start[4, 1] + 0.003  # link 5 now moves away from B
    assert with_[4, 1] > without[4, 1] + 0.015
    assert with_[2, 0] > start[2, 0] + 0.015 and without[2, 0] > start[2, 0] + 0.015  # link 3 away from A
    assert ee0 < 1e-4 and ee1 < 1e-4


def test_per_link_data_beyond_d_o_changes_nothing(kin):
    """Per-link data with every link beyond d_o remembers nothing: θ_d bitwise as without."""
    a, _, _ = _two_sphere_run(kin, per_link=False, ref=False, ticks=300)
    b, _, _ = _two_sphere_run(kin, per_link=True, ref=False, far_links=True, ticks=300)
    assert np.array_equal(a.theta_d, b.theta_d) and np.array_equal(a.dtheta_d, b.dtheta_d)


def test_base_speed_cap_is_what_s0_can_give_along_n():
    """Link 1 (S0 → S1) moves only by s0: along n a point p gets at most
    omega |n · (axis × (p − origin))| [m/s], checked against the s0 column of the Jacobian
    (finite-difference-checked elsewhere) at a random posture; 0 along the axis and on it."""
    kin = ArmKinematics("right")
    rng = np.random.default_rng(5)
    q = NATURAL_POSTURE + rng.uniform(-0.3, 0.3, 7)
    rot, origin = kin.link_pose(q, 0)
    axis = rot[:, 2]
    s1 = kin.joint_points(q)[1]
    for frac in (0.2, 0.6, 1.0):
        p = origin + frac * (s1 - origin)
        col = kin.point_jacobian(q, 0, p)[:, 0]  # [m/rad] velocity of p per rad/s of s0
        for _ in range(5):
            n = rng.standard_normal(3)
            n /= np.linalg.norm(n)
            cap = base_speed_cap(1.0, p, n, origin, axis, 0.7)
            assert cap == pytest.approx(min(1.0, 0.7 * abs(n @ col)), abs=1e-12)
        assert base_speed_cap(1.0, p, axis, origin, axis, 0.7) == pytest.approx(0.0, abs=1e-12)
    assert base_speed_cap(1.0, origin + 0.1 * axis, np.array([1.0, 0, 0]), origin, axis, 0.7) == pytest.approx(
        0.0, abs=1e-12
    )


# --- the compiled kernel against the numpy reference, tick by tick ----------------------
def _random_collision(kin, q, rng):
    """A collision as perception might report it near q: a point on a random link l
    (sometimes the hand or link 1), an obstacle point 0.05-0.3 m away, sometimes per-link
    data for every link."""
    pts = kin.joint_points(q)
    l = int(rng.choice([1, 2, 3, 4, 5, 6, 7, 7, 1]))
    p_cr = pts[l - 1] + rng.uniform(0.1, 0.9) * (pts[l] - pts[l - 1])
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    d = float(rng.uniform(0.05, 0.3))
    kw = {}
    if rng.random() < 0.4:
        link_d = rng.uniform(0.05, 0.4, 7)
        kw = dict(link_d=link_d, link_p_co=pts[:7] + rng.normal(scale=0.15, size=(7, 3)))
    return ArmCollision(p_cr=p_cr, p_co=p_cr - d * n, d=d, links_above=l, obstacle=True, **kw)


def test_kernel_matches_reference_on_random_ticks(kin):
    """Seeded random states and inputs (postures, some near a joint limit, θ_r apart from
    θ_d, targets, collisions on every link with and without per-link data, missing
    collisions, dt from 0.1 to 5 ms), each ticked by the compiled kernel and by the numpy
    reference from the same records: θ_d, θ̇_d, θ_r and every diagnostic agree to 1e-9
    (rad, rad/s, m, m/s). The cases exercise avoidance, the other links' rows, clamping
    and restoration (counted)."""
    rng = np.random.default_rng(21)
    ref_tick = reference.ReferenceTick(kin)
    fields = ("q", "dq", "qr", "x_e", "e_x", "xdot_e", "xdot_o", "z_o", "z_r", "alpha", "beta", "beta_close", "onset",
              "mem", "mem_age", "speed", "manipulability", "damping")  # fmt: skip
    seen = {"avoid": 0, "restore": 0, "clamped": 0}
    for case in range(300):
        variant = [{}, NO_ONSET, {"approach": {"enabled": False}}, {"other_links": {"enabled": False}}][case % 4]
        q0 = NATURAL_POSTURE + rng.uniform(-0.4, 0.4, 7)
        if case % 5 == 0:
            j = int(rng.integers(7))
            q0[j] = (JOINT_LOWER[j] + 0.03) if rng.random() < 0.5 else (JOINT_UPPER[j] - 0.03)
        ctl = make(kin, params=variant)
        ctl.reset(q0, q_parallel=q0 + rng.normal(scale=0.05, size=7))
        sv = ctl._st[0]
        sv["beta_close"], sv["onset"] = rng.uniform(0, 1), rng.uniform(0, 1)
        sv["mem"], sv["mem_age"] = kin.joint_points(q0)[:7] + rng.normal(scale=0.2, size=(7, 3)), rng.uniform(0, 0.5, 7)
        for _ in range(int(rng.integers(1, 4))):  # a few ticks, so the carried state is the kernel's own
            col = _random_collision(kin, ctl.theta_d, rng) if rng.random() < 0.85 else None
            x_d = ctl.x_e + rng.normal(scale=0.03, size=3)
            dt = float(rng.choice([1e-4, 5e-4, 1e-3, 2e-3, 5e-3]))
            st_before = ctl._st.copy()
            q_k, dq_k = ctl.step(dt, x_d, rng.normal(scale=0.05, size=3), col)
            st_k = ctl._st.copy()
            st_r = st_before.copy()
            q_r, dq_r = ref_tick(ctl._arm, ctl._prm, st_r, ctl._inp)
            assert np.abs(q_k - q_r).max() < 1e-9 and np.abs(dq_k - dq_r).max() < 1e-9
            for f in fields:
                a, b = np.asarray(st_k[0][f], float), np.asarray(st_r[0][f], float)
                both_inf = np.isinf(a) & np.isinf(b)  # a memory never set: age inf in both
                diff = np.subtract(a, b, out=np.zeros_like(a), where=~both_inf)
                assert np.all(np.abs(diff) < 1e-9), (case, f, a, b)
            assert st_k[0]["l"] == st_r[0]["l"]
            seen["avoid"] += float(np.linalg.norm(st_k[0]["xdot_o"])) > 0.0
            seen["restore"] += float(np.linalg.norm(st_k[0]["z_r"])) > 0.0
            lo, hi = JOINT_LOWER + 0.02, JOINT_UPPER - 0.02
            seen["clamped"] += bool(
                np.any((q_k <= lo + 1e-9) | (q_k >= hi - 1e-9) | (np.abs(dq_k) >= 0.9 * VELOCITY_LIMITS - 1e-9))
            )
    assert seen["avoid"] > 100 and seen["restore"] > 100 and seen["clamped"] > 5, seen


# --- with every departure neutralised the kernel is the paper's (5)-(21) ----------------
PAPER_ONLY = {
    "approach": {"enabled": False},  # β = onset ramp = 1
    "onset": {"tau_s": 0.0},
    "other_links": {"enabled": False},  # one collision point, (8)-(10)
    "hand_cap": {"omega_max": 1e9},
    "base_cap": {"omega_max": 1e9},
    "rows": {"damping": 1e-12, "velocity_floor": 0.0, "z_max": 1e9},  # (17), (18) exact ...
    "joint_limits": {"margin": 0.0, "velocity_fraction": 1.0, "brake": 1e9},  # ... and no limit acting
    "limit_strip": {"gain": 0.0},
    "w2_restore": {"speed_max": 0.0},
    "pinv_damping": {"w0": 1e-9},  # λ = 0: the exact pseudo-inverse
    "parallel": {"k_p": 0.0},  # (11) open loop
    "ee_speed": {"xdot_max": 1e9},
}


def test_without_departures_the_kernel_is_the_paper(kin):
    """One tick with every departure switched off or made inactive (PAPER_ONLY) against the
    paper's equations written out with np.linalg.pinv: (5); J_e†, N of (6); (8) at
    d_c < d < d_o; (17) with J_o of p_cr; (14), (18) for S1, E1, W1; α of (20); (21); and
    (11) for θ_r. Random postures away from the limits and singularities, slow enough that
    the rows' joint-speed bound, which costs a row the fraction (z/2c)² of its z, is below
    1e-7 here: θ̇_d and θ̇_r to 1e-6 relative."""
    rng = np.random.default_rng(31)
    p = kinematic_params({"v_max": 1e-4, "k_r": 0.01, **PAPER_ONLY})
    pinv = np.linalg.pinv
    checked = 0
    for _ in range(60):
        q = NATURAL_POSTURE + rng.uniform(-0.3, 0.3, 7)
        qr = q + rng.normal(scale=0.01, size=7)
        J = kin.ee_jacobian(q)
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.05:
            continue
        pts, pts_r = kin.joint_points(q), kin.joint_points(qr)
        x_d = pts[7] + rng.normal(scale=1e-6, size=3)
        xdot_d = rng.normal(scale=1e-6, size=3)
        l = int(rng.integers(2, 7))
        p_cr = pts[l - 1] + rng.uniform(0.2, 0.8) * (pts[l] - pts[l - 1])
        d = float(rng.uniform(p.d_c + 0.01, p.d_o - 0.01))
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        col = ArmCollision(p_cr=p_cr, p_co=p_cr - d * n, d=d, links_above=l, obstacle=True)

        ctl = KinematicController(p, kin, q)
        ctl.reset(q, q_parallel=qr)
        _, dq = ctl.step(DT, x_d, xdot_d, col)

        Jp = pinv(J)
        N = np.eye(7) - Jp @ J
        xdot_e = xdot_d + p.k_e * (x_d - pts[7])  # (5)
        xdot_o = p.v_max * (p.d_o - d) / (p.d_o - p.d_c) * n  # (8)
        J_o = kin.point_jacobian(q, l - 1, p_cr)
        vo = xdot_o @ J_o
        z_o = pinv((vo @ N)[None, :]) @ np.array([xdot_o @ xdot_o - vo @ Jp @ xdot_e])  # (17)
        J_r = np.vstack([kin.point_jacobian(q, i - 1, pts[i]) for i in RESTORATION_POINTS])
        xdot_r = p.k_r * (pts_r[list(RESTORATION_POINTS)] - pts[list(RESTORATION_POINTS)]).reshape(-1)  # (14)
        vr = xdot_r @ J_r
        z_r = pinv((vr @ N)[None, :]) @ np.array([xdot_r @ xdot_r - vr @ Jp @ xdot_e])  # (18)
        alpha = (p.d_o - d) / (p.d_o - p.d_r) if d > p.d_r else 1.0  # (20)
        dq_paper = Jp @ xdot_e + N @ (alpha * z_o + (1 - alpha) * z_r)  # (21)
        qr_paper = qr + DT * pinv(kin.ee_jacobian(qr)) @ xdot_e  # (11)

        assert ctl.alpha == pytest.approx(alpha, rel=1e-12)
        assert np.abs(dq - dq_paper).max() < 1e-6 * np.abs(dq_paper).max()
        dqr, dqr_paper = (ctl.q_p - qr) / DT, (qr_paper - qr) / DT
        assert np.abs(dqr - dqr_paper).max() < 1e-6 * np.abs(dqr_paper).max()
        checked += 1
    assert checked >= 40, checked


# --- the caller's time step -------------------------------------------------------------
@pytest.mark.parametrize("dt", [5e-4, 1e-3, 2e-3])
def test_level_integrates_with_the_dt_it_is_given(kin, dt):
    """The level has no step of its own: at 2 kHz, 1 kHz and 500 Hz (the slave's
    1 / rate_hz) it follows the same time course. The EE error of a held target decays as
    explicit Euler of (5) predicts, |e_x(t)| = (1 − k_e dt)^(t/dt) |e_x(0)|, to 2 % at
    t = 0.1 s; the onset ramp of (8) reaches γ v_max (1 − e^(−t/τ)) at t = 60 ms
    whatever dt (1e-9 relative); the per-link memory fades in seconds, not ticks."""
    p = KinematicParams()
    ctl = make(kin)
    e0 = np.array([0.004, -0.004, 0.002])  # [m] slow enough that no speed limit acts
    target = ctl.x_e + e0
    n = int(round(0.1 / dt))
    for _ in range(n):
        ctl.step(dt, target, None, None)
    expected = (1.0 - p.k_e * dt) ** n * np.linalg.norm(e0)
    assert np.linalg.norm(target - kin.ee_position(ctl.theta_d)) == pytest.approx(expected, rel=0.02)

    pts = kin.joint_points(NATURAL_POSTURE)
    p_cr = 0.5 * (pts[2] + pts[3])
    d = 0.12  # inside d_s: the gate's distance part is open, only the ramp shapes (8)
    col = ArmCollision(p_cr=p_cr, p_co=p_cr + np.array([0.0, d, 0.0]), d=d, links_above=3, obstacle=True)
    ramp = make(kin)
    for _ in range(int(round(0.06 / dt))):
        ramp.step(dt, None, None, col)
    full = p.v_max * (p.d_o - d) / (p.d_o - p.d_c)
    assert float(np.linalg.norm(ramp.xdot_o)) == pytest.approx(full * (1 - math.exp(-0.06 / p.onset.tau_s)), rel=1e-9)
    for _ in range(int(round(0.15 / dt))):  # 0.15 s after link 3 was last the reported one ...
        ramp.step(
            dt, None, None, ArmCollision(p_cr=pts[5], p_co=pts[5] + [0, 0.2, 0], d=0.2, links_above=6, obstacle=True)
        )
    w = ramp.link_weights()
    assert w[2] == pytest.approx(0.5, abs=1e-9) and w[5] == pytest.approx(1.0)  # ... its point weighs 1 − 0.15/0.3
