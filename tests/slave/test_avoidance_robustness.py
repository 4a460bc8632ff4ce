"""Avoidance beyond the shipped scenarios: obstacle paths, speeds, shapes and directions
the scenario files do not contain, run for real in-process (MuJoCo, both controller
levels, ground-truth perception) with shortened durations.

Requirements checked (the issue's): contacts == 0 and the true arm-obstacle distance
never below d_c (d_c − 0.02 m with the Kinect pipeline); with the EE held (experiment D type) the EE deviation while the
obstacle is within d_o stays ≤ 1 cm and the posture is restored (max |q − q_p| < 0.05
rad) within 5 s of the obstacle leaving; in experiment C, A and B are reached within
1 cm on every pass. The stop points are where the obstacle would be d_c = 0.10 m from
the arm surface in the natural posture, i.e. the arm has to give way.
"""

from __future__ import annotations

import json
import math
import tempfile

import pytest

from common import scenario
from telerobot.analysis.results import finish_run
from telerobot.runtime.inproc import InProcessRuntime

D_C = 0.10  # [m] controller.kinematic.d_c default


def run(name: str, overrides: list[str], source: str = "truth") -> dict:
    sc = scenario.load(name, overrides + [f"perception.source={source}"])
    return finish_run(InProcessRuntime(sc).run(tempfile.mkdtemp(prefix=f"tr-rob-{name}-")), figures=False)


def approach(shape: str, size: list[float], far: list[float], stop: list[float], speed: float) -> list[str]:
    """Overrides for one obstacle: still at ``far`` 0.5 s, to ``stop`` at ``speed`` [m/s],
    1.5 s there, back to ``far``, then 4 s for the restoration to finish."""
    t_move = math.dist(far, stop) / speed
    t1, t2 = 0.5 + t_move, 2.0 + t_move
    path = [[0.0, *far], [0.5, *far], [t1, *stop], [t2, *stop], [t2 + t_move, *far]]
    path = [[round(v, 4) for v in row] for row in path]
    return [
        f"obstacles.0.shape={shape}",
        f"obstacles.0.size={json.dumps(size)}",
        f"obstacles.0.path={json.dumps(path)}",
        f"duration_s={round(t2 + t_move + 4.0, 3)}",
    ]


def assert_held_ee_case(m: dict, d_min: float = D_C) -> None:
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= d_min, m["min_distance_m"]
    assert m["ee_deviation_max_m"] <= 0.01, m["ee_deviation_max_m"]
    rt = math.inf if m["restore_time_s"] == "inf" else float(m["restore_time_s"])
    assert rt <= 5.0, rt


# Elbow E1 of the natural posture is at (0.324, -0.397, 0.693) m; the upper arm near the
# shoulder, 35 % of the way from S1 to E1, at (0.189, -0.336, 0.502) m. The far points
# are 0.36 m (beyond d_o) from the arm surface, the stop points 0.10 m.
CASES = {
    # experiment D type: a box from the side at the top speed
    "elbow-box-side-0.3": (
        "restoration",
        approach("box", [0.05, 0.05, 0.05], [0.3244, -0.8716, 0.6928], [0.3244, -0.6116, 0.6928], 0.3),
    ),
    # a capsule from above
    "elbow-capsule-above-0.3": (
        "restoration",
        approach("capsule", [0.04, 0.08], [0.3244, -0.3966, 1.1678], [0.3244, -0.3966, 0.9078], 0.3),
    ),
    # a large sphere from the front (over the forearm)
    "elbow-sphere10-front-0.2": (
        "restoration",
        approach("sphere", [0.10], [0.8408, -0.3966, 0.8477], [0.5676, -0.3966, 0.7657], 0.2),
    ),
    # the shoulder: rank-2 J_o, a sphere from above at the top speed
    "shoulder-sphere06-above-0.3": (
        "shoulder",
        approach("sphere", [0.06], [0.1893, -0.3363, 1.1546], [0.1893, -0.3363, 0.8623], 0.3),
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_held_ee_obstacle_is_avoided_and_posture_restored(case):
    name, overrides = CASES[case]
    assert_held_ee_case(run(name, overrides))


@pytest.mark.slow
def test_C_other_obstacle_on_the_forearm_path():
    """Experiment C with a bigger ball further along the forearm's way to B (hit without
    avoidance: 6530 contact steps in the sweep)."""
    m = run(
        "collision_avoidance", ["obstacles.0.size=[0.06]", "obstacles.0.pos=[0.60, -0.50, 0.45]", "duration_s=12.0"]
    )
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C, m["min_distance_m"]
    assert m["waypoints_reached"] and len(m["waypoint_errors_m"]) >= 3, m["waypoint_errors_m"]


@pytest.mark.slow
def test_box_from_the_side_at_top_speed_with_the_kinect():
    """The elbow-box-side-0.3 case through the synthetic Kinect pipeline. Its distance
    alternates by ±4 cm from frame to frame with single frames up to 9 cm too close;
    followed raw, each low frame was a full-v_max impulse: EE deviation 12.6 mm. The
    collision filter's outlier rejection (median of 5 frames, two in a row pass) brings
    it to ~5 mm (bound 10 mm)."""
    assert_held_ee_case(run("restoration", CASES["elbow-box-side-0.3"][1], source="kinect"), d_min=D_C - 0.02)


@pytest.mark.slow
def test_C_capsule_along_the_forearm_keeps_the_ee_and_the_envelope():
    """A vertical capsule (r 0.04 m, half-length 0.08 m) beside the forearm in experiment
    C: links 4, 5 and 6 are about equally close, and with one avoidance row at the closest
    point p_cr hopped between them (13 cm jumps at 4-10 Hz): 55 mm EE deviation and 533
    envelope violations. With a row per nearby link (stacked, active set) ~9 mm, none."""
    m = run(
        "collision_avoidance",
        ["obstacles.0.shape=capsule", "obstacles.0.size=[0.04, 0.08]", "obstacles.0.pos=[0.66, -0.40, 0.52]"],
    )
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C, m["min_distance_m"]
    assert m["waypoints_reached"] and len(m["waypoint_errors_m"]) >= 3, m["waypoint_errors_m"]
    assert m["envelope_violations"] == 0, m["envelope_violations"]
    assert m["ee_deviation_max_m"] <= 0.01, m["ee_deviation_max_m"]


@pytest.mark.slow
def test_sphere_rising_below_the_elbow_past_the_shoulder_keeps_the_envelope():
    """A sphere (r = 0.06 m) rising at 0.2 m/s from below the shoulder to 0.10 m below the
    elbow, the EE held (sweep case D9). A known limit, not the issue's requirement: the
    sphere passes within d_o of links 1-2, which the null space moves only 0.01-0.03 m per
    rad, and following the posture family the arm starts in (s0 turning away from it
    first), a quasi-static clearance search with the EE fixed finds less than 0.10 m with
    the sphere 0.38-0.43 m high (0.093 m at best), so the true distance dips to ~0.09 m. Checked: no contact, clearance within 1.5 cm of d_c,
    and no envelope violation (84 before rows were bounded by the joints' speed limits,
    when the shoulder rows drove s0 at 3-5 rad/s against 1.35 rad/s). 5 s: the closest
    pass is at 1.7 s, the obstacle is back at its start at 4.6 s."""
    m = run(
        "restoration",
        approach("sphere", [0.06], [0.3244, -0.3966, 0.2078], [0.3244, -0.3966, 0.4678], 0.2)[:-1] + ["duration_s=5.0"],
    )
    assert m["contacts"] == 0
    assert m["min_distance_m"] >= D_C - 0.015, m["min_distance_m"]
    assert m["envelope_violations"] == 0, m["envelope_violations"]
