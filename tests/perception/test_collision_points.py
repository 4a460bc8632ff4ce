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
    for dists, want in (([0.10, 0.115, 0.13, 0.145], 0.10), ([0.100, 0.103, 0.106, 0.108], 0.10425)):
        pts = np.array([mid + n * (R[4] + d) for d in dists])
        est = finder.find(pts, J, R, point_sigma=np.full(len(pts), 0.005))
        assert est.d == pytest.approx(want, abs=1e-9)
    est = finder.find(pts, J, R)  # no noise figures: the plain mean of the k nearest
    assert est.d == pytest.approx(0.10425, abs=1e-9)


def test_direction_of_a_noisy_face_along_the_link_is_its_normal():
    """A flat face 0.1 m from the forearm capsule, parallel to the link, seen as 400
    points with 5 mm depth noise (seeded, 40 frames): the direction p_cr -> p_co is the
    face normal to within 5 degrees in every frame when taken to the near patch
    (patch_band 2 cm); to the nearest point alone it wanders over the face, > 10
    degrees in some frame. d is the same either way (1e-12 m)."""
    from perception.collision_points import CollisionConfig

    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    a, b = J[4], J[5]
    u = (b - a) / np.linalg.norm(b - a)
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    w = np.cross(n, u)
    mid = 0.5 * (a + b)
    rng = np.random.default_rng(7)
    patch, nearest = CollisionPointFinder(), CollisionPointFinder(CollisionConfig(patch_band=0.0))
    worst = {"patch": 0.0, "nearest": 0.0}
    for _ in range(40):
        s_u, s_w = rng.uniform(-0.05, 0.05, (2, 400))
        pts = mid + (R[4] + 0.1 + rng.normal(0.0, 0.005, 400))[:, None] * n + s_u[:, None] * u + s_w[:, None] * w
        sigma = np.full(400, 0.005)
        for name, finder in (("patch", patch), ("nearest", nearest)):
            est = finder.find(pts, J, R, point_sigma=sigma)
            assert est.links_above == 5
            dirn = (est.p_co - est.p_cr) / est.d
            worst[name] = max(worst[name], float(np.degrees(np.arccos(np.clip(dirn @ n, -1, 1)))))
        assert patch.find(pts, J, R, point_sigma=sigma).d == pytest.approx(
            nearest.find(pts, J, R, point_sigma=sigma).d, abs=1e-12
        )
    assert worst["patch"] < 5.0 and worst["nearest"] > 10.0, worst


@pytest.mark.parametrize("band", [-0.01, float("nan")])
def test_patch_band_must_be_a_length(band):
    from common.errors import ConfigError
    from perception.collision_points import CollisionConfig

    with pytest.raises(ConfigError, match="patch_band"):
        CollisionConfig(patch_band=band)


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
        obs = [
            {
                "name": "s",
                "shape": "sphere",
                "size": (r, 0, 0),
                "pos": tuple(mid + n * (R[link - 1] + gap + r)),
                "quat": (1, 0, 0, 0),
            }
        ]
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


@pytest.mark.slow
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


def _random_rotation(rng):
    Q, Rr = np.linalg.qr(rng.standard_normal((3, 3)))
    return Q * np.sign(np.diag(Rr))


@pytest.mark.slow
def test_segment_box_distance_matches_dense_sampling():
    """Property test, 400 seeded random boxes (half-sizes 5 mm - 1 m, random axes) and
    segments (0-1.2 m, some degenerate to a point, some through the box): the closed
    form never exceeds the brute-force minimum and is within its discretisation of it.
    (a) Segment at 20001 points, exact point-box distance: brute - L / 20000 <= d <=
    brute + 1e-12 m (the distance is |d/dt| <= L Lipschitz). (b) Box surface at 1 cm,
    segment distance (outside the box only): d <= brute <= d + 1 cm / sqrt(2) + 1e-12
    (a face point is within half a grid diagonal of a sample). The returned closest
    points are consistent: |x(t) - q| = d (1e-9 m), q in the box (1e-9 m)."""
    from perception.collision_points import segment_box_distance
    from perception.completion.box import box_surface_samples
    from perception.self_identification import _seg_dist

    rng = np.random.default_rng(42)
    for it in range(400):
        h = rng.uniform(0.005, 1.0, 3) if it % 2 else rng.uniform(0.005, 0.2, 3)
        R = _random_rotation(rng)
        c = rng.uniform(-1.0, 1.0, 3)
        p = c + rng.uniform(-1.5, 1.5, 3)
        q = p if it % 10 == 0 else p + rng.normal(0.0, 0.5, 3)
        d, t, cp = segment_box_distance(p, q, c, R, h)
        L = float(np.linalg.norm(q - p))
        ts = np.linspace(0.0, 1.0, 20001)
        X = (p + ts[:, None] * (q - p) - c) @ R
        brute = float(np.sqrt((np.maximum(np.abs(X) - h, 0.0) ** 2).sum(axis=1)).min())
        assert brute - L / 20000 - 1e-12 <= d <= brute + 1e-12
        assert 0.0 <= t <= 1.0
        assert abs(np.linalg.norm(p + t * (q - p) - cp) - d) < 1e-9
        assert np.all(np.abs((cp - c) @ R) <= h + 1e-9)
        if it < 120 and d > 0.0:
            S = box_surface_samples(c, R, h, 0.01)
            bs = min(_seg_dist(s[0], s[1], s[2], p, q)[0] for s in S)
            assert d - 1e-12 <= bs <= d + 0.01 / np.sqrt(2.0) + 1e-12


def test_segment_box_distance_cases():
    """Hand cases (unit cube centred at the origin, tolerance 1e-12 m): a segment parallel
    to a face 0.3 m above it (0.3); the segment x + y = 2, z = 0, passing the vertical
    edge x = y = 0.5 (sqrt(2)/2 at its midpoint, closest box point on the edge); one
    through the box (0); a point on a corner's diagonal (sqrt(3)/2)."""
    from perception.collision_points import segment_box_distance

    c, R, h = np.zeros(3), np.eye(3), np.full(3, 0.5)
    d, t, q = segment_box_distance(np.array([-2.0, 0.0, 0.8]), np.array([2.0, 0.0, 0.8]), c, R, h)
    assert d == pytest.approx(0.3, abs=1e-12) and q[2] == pytest.approx(0.5, abs=1e-12)
    # the line x + y = 2 at z = 0: nearest the edge x = y = 0.5 at distance sqrt(2)/2
    d, t, q = segment_box_distance(np.array([2.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), c, R, h)
    assert d == pytest.approx(np.sqrt(2.0) / 2.0, abs=1e-12) and t == pytest.approx(0.5, abs=1e-12)
    assert np.allclose(q, [0.5, 0.5, 0.0], atol=1e-12)
    d, t, q = segment_box_distance(np.array([-1.0, 0.1, 0.2]), np.array([1.0, -0.1, 0.0]), c, R, h)
    assert d == 0.0
    p = np.array([1.0, 1.0, 1.0])
    d, t, q = segment_box_distance(p, p, c, R, h)
    assert d == pytest.approx(np.sqrt(3.0) / 2.0, abs=1e-12) and np.allclose(q, 0.5)


def test_finder_measures_a_box_model_in_closed_form():
    """A 2 m x 1 m x 5 cm table top under the arm, passed as a fitted box: d is the
    lowest capsule's height above it (6 cm; 1e-9 m) however big the box, p_co on the
    top face, |p_cr - p_co| = d, l the lowest capsule's link; with a measured point
    farther than the box, the box (exact) wins, and a measured point nearer wins."""
    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    low = np.minimum(J[:-1, 2], J[1:, 2]) - R  # lowest capsule-surface height per link
    k = int(np.argmin(low))
    h = np.array([1.0, 0.5, 0.025])
    top = low[k] - 0.06
    centre = np.array([0.6, -0.2, top - h[2]])  # spans x 0.6 +- 1, y -0.2 +- 0.5
    boxes = (centre[None], np.eye(3)[None], h[None])
    finder = CollisionPointFinder()
    est = finder.find(np.zeros((0, 3)), J, R, boxes=boxes)
    assert est.obstacle and est.d == pytest.approx(0.06, abs=1e-9) and est.links_above == k + 1
    assert est.p_co[2] == pytest.approx(top, abs=1e-9)
    assert np.linalg.norm(est.p_co - est.p_cr) == pytest.approx(est.d, abs=1e-9)
    far = np.array([[1.5, -1.5, 1.0]])  # > 0.9 m from every capsule
    est2 = finder.find(far, J, R, point_sigma=np.full(1, 0.003), boxes=boxes)
    assert est2.d == pytest.approx(0.06, abs=1e-9)
    a, b = J[4], J[5]
    n = np.cross(b - a, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    near = np.array([0.5 * (a + b) + n * (R[4] + 0.03)])
    est3 = finder.find(near, J, R, point_sigma=np.full(1, 0.003), boxes=boxes)
    assert est3.d == pytest.approx(0.03, abs=1e-9) and est3.links_above == 5


def _brute_link_minima(pts, J, R):
    """(7, M) surface distance of every point to every arm segment, by plain numpy."""
    out = np.empty((7, len(pts)))
    for k in range(7):
        a, ab = J[k], J[k + 1] - J[k]
        t = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
        out[k] = np.linalg.norm(pts - (a + t[:, None] * ab), axis=1) - R[k]
    return out


def _two_obstacle_cloud(seed):
    """Points on two spheres: one 10 cm from the forearm (link 5), one 15 cm from the
    upper arm (link 3); each link's closest point is on one of them."""
    J, R = arm_chain(skeleton(NATURAL_POSTURE), "right")
    rng = np.random.default_rng(seed)
    clouds = []
    for k, gap, r in ((4, 0.10, 0.05), (2, 0.15, 0.04)):
        mid = 0.5 * (J[k] + J[k + 1])
        n = np.cross(J[k + 1] - J[k], [0.0, 0.0, 1.0])
        n /= np.linalg.norm(n)
        v = rng.standard_normal((3000, 3))
        clouds.append(mid + n * (R[k] + gap + r) + r * v / np.linalg.norm(v, axis=1, keepdims=True))
    return J, R, np.vstack(clouds)


def test_per_link_minima_match_brute_force_on_two_obstacles():
    """Exact (model) points on two spheres near links 5 and 3: per link, link_d is the
    brute-force minimum surface distance over all points (1e-9 m), link_p_co that very
    point, link_p_cr on the link's capsule surface with |p_cr - p_co| = d; the main pair
    is the nearer sphere's (link 5) and appears as link 5's entry. Measured points: the
    mean of the k = 4 nearest to each segment (brute force, 1e-9 m)."""
    J, R, pts = _two_obstacle_cloud(3)
    D = _brute_link_minima(pts, J, R)
    finder = CollisionPointFinder()
    est = finder.find(pts, J, R, exact=np.ones(len(pts), bool))
    assert est.links_above == 5 and est.d == pytest.approx(0.10, abs=2e-3)
    assert est.link_d.shape == (7,) and est.link_p_co.shape == (7, 3) and est.link_p_cr.shape == (7, 3)
    np.testing.assert_allclose(est.link_d, D.min(axis=1), atol=1e-9)
    np.testing.assert_allclose(est.link_p_co, pts[D.argmin(axis=1)], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(est.link_p_co - est.link_p_cr, axis=1), est.link_d, atol=1e-9)
    for k in range(7):  # p_cr on the capsule surface of link k+1
        a, ab = J[k], J[k + 1] - J[k]
        t = np.clip((est.link_p_cr[k] - a) @ ab / (ab @ ab), 0, 1)
        assert np.linalg.norm(est.link_p_cr[k] - (a + t * ab)) == pytest.approx(R[k], abs=1e-9)
    np.testing.assert_allclose(est.link_p_co[4], est.p_co, atol=1e-12)
    assert est.link_d[4] == est.d
    # the second obstacle is link 3's nearest, ~0.15 m away (not the reported one)
    assert est.link_d[2] == pytest.approx(0.15, abs=2e-3) and np.linalg.norm(est.link_p_co[2] - est.p_co) > 0.2
    # measured points: each link's d is the mean of its own k nearest
    est_m = finder.find(pts, J, R)
    k_mean = np.sort(D, axis=1)[:, : finder.config.k_nearest].mean(axis=1)
    np.testing.assert_allclose(np.delete(est_m.link_d, 4), np.delete(k_mean, 4), atol=1e-9)
    assert est_m.link_d[4] == est_m.d and est_m.links_above == 5


def test_per_link_minima_with_a_box_match_a_dense_brute_force():
    """Points of one sphere by the forearm plus a fitted table box under the arm: per
    link the nearer of the two, the box distance checked against a dense sampling of
    each segment (1e-4 m: 20000 samples per segment)."""
    J, R, pts = _two_obstacle_cloud(4)
    pts = pts[:3000]  # the forearm sphere only
    low = np.minimum(J[:-1, 2], J[1:, 2]) - R
    h = np.array([1.0, 0.6, 0.02])
    centre = np.array([0.6, -0.2, low.min() - 0.12 - h[2]])
    est = CollisionPointFinder().find(
        pts, J, R, exact=np.ones(len(pts), bool), boxes=(centre[None], np.eye(3)[None], h[None])
    )
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    box = np.empty(7)
    for k in range(7):
        s = J[k] + t * (J[k + 1] - J[k])
        box[k] = np.linalg.norm(np.maximum(np.abs(s - centre) - h, 0.0), axis=1).min() - R[k]
    want = np.minimum(_brute_link_minima(pts, J, R).min(axis=1), box)
    np.testing.assert_allclose(est.link_d, want, atol=1e-4)
    assert (box < _brute_link_minima(pts, J, R).min(axis=1)).any()  # the box is some link's nearest
    assert (box > _brute_link_minima(pts, J, R).min(axis=1)).any()  # and the sphere another's
    np.testing.assert_allclose(np.linalg.norm(est.link_p_co - est.link_p_cr, axis=1), est.link_d, atol=1e-9)
