"""Collision points: accuracy against exact geometry, links_above, no-obstacle case."""
import numpy as np
import pytest

from common.kinematics import skeleton
from common.robot_model import NATURAL_POSTURE
from perception.collision_points import CollisionPointFinder
from perception.evaluation import accuracy_sweep, summarize
from perception.kinect import KinectConfig, SyntheticKinect
from perception.pipeline import FramePipeline, arm_chain


def test_exact_points_give_exact_surface_distance():
    # noise-free points on a sphere next to the forearm: d equals the analytic distance
    # between the sphere and the forearm capsule (tolerance 1 mm, the point spacing
    # effect) and |p_cr - p_co| = d with p_cr on the capsule surface (1e-9)
    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    mid = 0.5 * (J[4] + J[5])
    u = J[5] - J[4]
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    centre, r = mid + n * (R[4] + 0.1 + 0.05), 0.05
    rng = np.random.default_rng(0)
    v = rng.standard_normal((20000, 3))
    pts = centre + r * v / np.linalg.norm(v, axis=1, keepdims=True)
    est = CollisionPointFinder().find(pts, J, R)
    assert est.obstacle and est.links_above == 5
    assert est.d == pytest.approx(0.1, abs=1e-3)
    assert np.linalg.norm(est.p_co - est.p_cr) == pytest.approx(est.d, abs=1e-9)
    t = np.clip((est.p_cr - J[4]) @ u / (u @ u), 0, 1)
    assert np.linalg.norm(est.p_cr - (J[4] + t * u)) == pytest.approx(R[4], abs=1e-9)


def test_noise_band_averages_noise_not_an_edge_stepping_away():
    """Measured points beside the forearm at analytic distances: an edge whose samples
    step away by a 1.5 cm pixel pitch (0.10, 0.115, 0.13, 0.145 m) gives d = 0.10 m (the
    nearest alone: the others are not within 2 x 5 mm of it; averaging all 4 gave
    0.1225); a noisy face (0.100, 0.103, 0.106, 0.108 m) is averaged as before
    (0.10425 m). Tolerance 1e-9 m (exact arithmetic)."""
    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    mid = 0.5 * (J[4] + J[5])
    n = np.cross(J[5] - J[4], [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    finder = CollisionPointFinder()
    for dists, want in (([0.10, 0.115, 0.13, 0.145], 0.10),
                        ([0.100, 0.103, 0.106, 0.108], 0.10425)):
        pts = np.array([mid + n * (R[4] + d) for d in dists])
        est = finder.find(pts, J, R, point_sigma=np.full(len(pts), 0.005))
        assert est.d == pytest.approx(want, abs=1e-9)
    est = finder.find(pts, J, R)  # no noise figures: the plain mean of the k nearest
    assert est.d == pytest.approx(0.10425, abs=1e-9)


def test_no_obstacle_points_means_no_obstacle():
    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    est = CollisionPointFinder().find(np.zeros((0, 3)), J, R)
    assert not est.obstacle and est.links_above == 0


@pytest.mark.parametrize("link", range(1, 8))
def test_links_above_for_an_obstacle_next_to_each_link(link):
    """A sphere 3 cm from link k gives links_above == k (l = k: a point on segment k
    moves with joints 1..k). Its place along and direction around the link are the ones,
    among those facing the Kinect (so the sphere is seen), farthest from the other links
    (Baxter's links 2, 4 and 6 are short, 10-12 cm, so the margin there is a few mm)."""
    cam = SyntheticKinect(KinectConfig(seed=link))
    caps = skeleton(NATURAL_POSTURE)
    right = [i for i, c in enumerate(caps) if c.name.startswith("right_")]
    J, R = arm_chain(caps, "right")
    a, b = J[link - 1], J[link]
    u = (b - a) / np.linalg.norm(b - a)
    r, gap = 0.04, 0.03
    best = None
    for t, ang in [(t, ang) for t in (0.35, 0.5, 0.65) for ang in np.radians(np.arange(-80, 81, 10))]:
        mid = a + t * (b - a)
        to_cam = cam.T_robot_kinect[:3, 3] - mid
        e1 = to_cam - (to_cam @ u) * u
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        n = np.cos(ang) * e1 + np.sin(ang) * e2
        obs = [{"name": "s", "shape": "sphere", "size": (r, 0, 0),
                "pos": tuple(mid + n * (R[link - 1] + gap + r)), "quat": (1, 0, 0, 0)}]
        cam._pose_scene(caps, obs)
        d_links = [cam.true_distance(i, 0) for i in right]
        body = min(cam.true_distance(i, 0) for i in range(len(caps)))
        margin = min(d for k, d in enumerate(d_links) if k != link - 1) - d_links[link - 1]
        if body > 0.01 and (best is None or margin > best[0]):
            best = (margin, obs, d_links)
    margin, obs, d_links = best
    assert margin > 0.005  # the geometry is what the test says: link k is the closest
    pl = FramePipeline(cam.T_robot_kinect, cam.intrinsics)
    for _ in range(3):
        res = pl.process(cam.render(caps, obs).depth_mm, caps)
    est = res.arms["right"]
    assert est.obstacle and est.links_above == link
    assert est.d == pytest.approx(min(d_links), abs=0.02)


def test_accuracy_sweep_against_exact_geometry():
    """150 seeded samples: sphere/box/capsule obstacles, random size and orientation,
    next to a random right-arm link in a random direction, d_true uniform in
    0.03..0.6 m, arm in random postures around the natural one.

    Target (issue): |d_est - d_true| <= 0.02 m at the 95th percentile over all seen
    samples (obstacle completion fits solids to what the single Kinect sees). Parts the
    robot hides from the Kinect cannot be measured, so on the samples with <= 10 % of
    the obstacle hidden by the robot the median is also bounded (<= 6 mm) and >= 95 %
    of them must be seen."""
    samples = accuracy_sweep(150, seed=0)
    clear = summarize(samples, max_occluded=0.1)
    everything = summarize(samples)
    assert clear["n"] >= 100
    assert clear["seen_fraction"] >= 0.95
    assert clear["abs_err_p50_m"] <= 0.006
    assert clear["abs_err_p95_m"] <= 0.02, clear
    assert everything["abs_err_p95_m"] <= 0.02, everything
