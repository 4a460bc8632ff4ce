"""Bounded work for any valid input (issue 17.5): what a world/state may put in a frame,
what one frame may cost (counted work, not timings), no compilation after start-up."""

from __future__ import annotations

import importlib
import multiprocessing
import pkgutil

import numpy as np
import pytest

from common.kinematics import skeleton
from common.messages import Obstacle, WorldState
from common.robot_model import LEFT_NATURAL_POSTURE, NATURAL_POSTURE
from perception.bench import scattered_obstacles
from perception.completion.box import box_surface_samples
from perception.completion.capsule import capsule_surface_samples
from perception.completion.completer import CompletionConfig
from perception.kinect import KinectConfig, SyntheticKinect
from perception.pipeline import FramePipeline
from perception.scene_bounds import SceneBounds, SceneFilter, _distance_to_robot


def _ob(shape, size, pos, quat=(1.0, 0.0, 0.0, 0.0), name="o"):
    return {"name": name, "shape": shape, "size": tuple(size), "pos": tuple(pos), "quat": tuple(quat)}


def _absurd_worlds(rng, n):
    """Schema-valid world/state obstacle lists no robot cell holds: a 100 m box around
    everything, 63 random obstacles near and far, 63 boxes of 1-100 m anywhere within
    +-500 m, sub-millimetre bodies, a ball around the Kinect (63: a ball may join them
    within the schema's 64). Zero sizes and zero quaternions are refused on the wire
    (common.messages, Obstacle): test_a_degenerate_world_is_refused_and_the_next_imaged."""
    out = []
    for k in range(n):
        c = k % 5
        if c == 0:
            obs = [_ob("box", (100, 100, 100), (0, 0, 0))]
        elif c == 1:
            obs = [
                _ob(str(rng.choice(["box", "sphere", "capsule"])), rng.uniform(0.01, 0.5, 3), p, rng.uniform(-1, 1, 4))
                for p in rng.uniform([-0.5, -1.5, -1.0], [2.0, 1.0, 1.5], (63, 3))
            ]
        elif c == 2:
            obs = [_ob("box", rng.uniform(1, 100, 3), rng.uniform(-500, 500, 3)) for _ in range(63)]
        elif c == 3:
            obs = [_ob("sphere", (5e-4, 0.0, 0.0), (0.8, -0.5, 0.3)), _ob("box", (0.1, 0.1, 2e-4), (0.9, -0.4, 0.3))]
        else:
            obs = [_ob("sphere", (0.3, 0.0, 0.0), KinectConfig().position)]
        out.append(obs)
    return out


def test_scene_filter_drops_and_counts_what_the_scene_cannot_hold():
    """One obstacle per reason, each dropped with its reason counted; a ball next to the
    arm is kept; of 20 balls in view the 16 nearest the robot are kept, 4 over budget."""
    kcfg = KinectConfig()
    f = SceneFilter.for_kinect(SceneBounds(), kcfg)
    caps = skeleton(NATURAL_POSTURE)
    ball = _ob("sphere", (0.05, 0, 0), (0.75, -0.55, 0.35), name="ball")
    cases = {
        "degenerate size": _ob("capsule", (0.05, 0.0, 0.0), (0.8, -0.5, 0.3)),
        "bad orientation": _ob("box", (0.1, 0.1, 0.1), (0.8, -0.5, 0.3), (0.0, 0.0, 0.0, 0.0)),
        "too large": _ob("box", (100.0, 100.0, 100.0), (0.0, 0.0, 0.0)),
        "encloses the sensor": _ob("sphere", (0.3, 0, 0), kcfg.position),
        "out of view": _ob("sphere", (0.2, 0, 0), (-500.0, 300.0, 20.0)),
    }
    for reason, o in cases.items():
        adm = f.admit([ball, o], caps)
        assert adm.kept == [ball] and dict(adm.rejected) == {reason: 1}, (reason, adm.rejected)
        assert reason in adm.examples
    # behind the camera and beyond its range are out of view; beside the arm is not
    assert f.admit([_ob("sphere", (0.1, 0, 0), (3.5, -1.0, 1.0))], caps).rejected["out of view"] == 1
    assert f.admit([_ob("sphere", (0.1, 0, 0), (-3.0, 0.6, -0.5))], caps).rejected["out of view"] == 1
    near = [_ob("sphere", (0.03, 0, 0), (0.75, -0.55 + 0.02 * i, 0.35 + 0.02 * i), name=f"b{i}") for i in range(20)]
    adm = f.admit(near[::-1], caps)
    assert dict(adm.rejected) == {"over budget": 4} and len(adm.kept) == 16
    d = _distance_to_robot(np.array([o["pos"] for o in near]), caps)
    nearest = {near[i]["name"] for i in np.argsort(d)[:16]}
    assert {o["name"] for o in adm.kept} == nearest
    assert [o["name"] for o in adm.kept] == [o["name"] for o in near[::-1] if o["name"] in nearest]  # in order


def test_worst_valid_frame_work_is_bounded():
    """Counted work of whole frames (synthesis and pipeline) on the worst inputs we can
    build: the absurd worlds (after the scene filter), 16 obstacles crowding the arm,
    and depth images of random depths over the workspace (thousands of obstacle
    components). The synthesis tests each ray against at most 1 + robot + 16 bodies;
    completion works on at most ``max_completed`` components, each with at most
    ``fit_points`` points fitted, 7 models checked of at most 1.5 x
    ``max_check_samples`` samples (+ a rim of at most the component's pixels) and a
    continuation window of at most the grid."""
    rng = np.random.default_rng(0)
    kcfg = KinectConfig(ray_stride=2)
    cam = SyntheticKinect(kcfg)
    pl = FramePipeline(cam.T_robot_kinect, cam.intrinsics)
    f = SceneFilter.for_kinect(SceneBounds(), kcfg)
    caps = skeleton(NATURAL_POSTURE, LEFT_NATURAL_POSTURE)
    ccfg = pl.completer.config
    gh, gw = pl._rays_r.shape[:2]
    n_rays = cam._dirs_grid.shape[0] * cam._dirs_grid.shape[1]
    frames = [f.admit(obs, caps).kept for obs in _absurd_worlds(rng, 10)]
    frames.append(scattered_obstacles(64, seed=1))  # in view, near the arm: 16 kept
    frames[-1] = f.admit(frames[-1], caps).kept
    assert len(frames[-1]) == 16
    worst = {"components": 0, "completed": 0}
    for obs in frames:
        img = cam.render(caps, obs).depth_mm
        assert cam.last_ray_tests <= n_rays * (1 + len(caps) + SceneBounds().max_obstacles)
        pl.process(img, caps)
        _check(pl.completer.last_work, ccfg, gh * gw, worst)
    for _ in range(4):  # random depths over the workspace: every pixel its own object
        img = (rng.uniform(0.6, 3.5, (kcfg.height, kcfg.width)) * 1000).astype(np.uint16)
        pl.process(img, caps)
        _check(pl.completer.last_work, ccfg, gh * gw, worst)
    assert worst["components"] > 10 * ccfg.max_completed  # the budget was what bounded it
    assert worst["completed"] == ccfg.max_completed


def _check(work, ccfg: CompletionConfig, grid: int, worst: dict) -> None:
    k = ccfg.max_completed
    assert work["completed"] <= k
    assert work["fit_points"] <= k * ccfg.fit_points
    assert work["check_samples"] <= k * (7 * 1.5 * ccfg.max_check_samples + grid)
    assert work["continuation_points"] <= work["window_pixels"] <= k * grid
    for key in worst:
        worst[key] = max(worst[key], work[key])


@pytest.mark.parametrize(
    "shape",
    [
        ("box", (100.0, 0.001, 0.001)),
        ("box", (3.0, 3.0, 0.0005)),
        ("capsule", (0.0005, 50.0)),
        ("sphere", (2.5,)),
    ],
)
def test_model_samples_stay_under_the_cap_whatever_the_proportions(shape):
    """Needles, slivers and big spheres get at most 1.5 x max_check_samples surface
    samples (their edge rows or rings alone would exceed the area's share), still
    spanning the whole model (a box's bounding box is the box's, a capsule's samples lie
    on its surface from end to end; 1e-9 m)."""
    cap = CompletionConfig().max_check_samples
    kind, size = shape
    if kind == "box":
        h = np.array(size)
        S = box_surface_samples(np.zeros(3), np.eye(3), h, 0.012, cap)
        assert np.allclose(S.max(axis=0), h, atol=1e-9) and np.allclose(S.min(axis=0), -h, atol=1e-9)
    elif kind == "capsule":
        a, b = np.zeros(3), np.array([0.0, 0.0, 2 * size[1]])
        S = capsule_surface_samples(a, b, size[0], 0.012, cap)
        t = np.clip(S[:, 2], 0.0, 2 * size[1])
        assert np.allclose(np.linalg.norm(S - t[:, None] * [0, 0, 1], axis=1), size[0], atol=1e-9)
        assert S[:, 2].min() <= 0.0 and S[:, 2].max() >= 2 * size[1]
    else:
        S = capsule_surface_samples(np.zeros(3), np.zeros(3), size[0], 0.012, cap)
    assert len(S) <= 1.5 * cap


class _Rig:
    """A PerceptionNode hosted on the in-process bus, fed world/states by a publisher."""

    def __init__(self) -> None:
        from common.host import NodeHost
        from common.inproc_bus import InProcessBus
        from perception.node import PerceptionNode

        self.bus = InProcessBus()
        self.node = PerceptionNode()
        self.host = NodeHost(self.node, self.bus, heartbeat_hz=0)
        self.col = self.bus.subscribe("perception/collision", mode="fifo")
        self.events = self.bus.subscribe("perception/event", mode="fifo")
        self.world = self.bus.publisher("world/state")
        self.now = 0
        self.host.start(0)
        self.events.take()  # the start event

    def frame(self, obstacles, q=NATURAL_POSTURE) -> tuple[list, list]:
        """One world/state with ``obstacles`` (dicts), one tick: (collision msgs, events)."""
        obs = tuple(
            Obstacle(
                name=o["name"],
                shape=o["shape"],
                size=np.array(o["size"], float),
                pos=np.array(o["pos"], float),
                quat=np.array(o["quat"], float),
            )
            for o in obstacles
        )
        self.bus.advance(self.now)
        self.world.publish(WorldState(t=self.now / 1e9, q_right=q, q_left=LEFT_NATURAL_POSTURE, obstacles=obs))
        self.bus.advance(self.now)
        self.host.tick(self.now)
        self.now += 33_333_333
        return self.col.take(), self.events.take()


def test_node_drops_absurd_obstacles_counts_them_and_keeps_imaging_the_real_ones():
    """A PerceptionNode fed the absurd worlds with a ball next to the arm in each: every
    world gives a frame that sees the ball (perception/collision, obstacle found), each
    reason is announced once (a perception/event 'rejected') and counted in metrics."""
    rig = _Rig()
    ball = _ob("sphere", (0.06, 0, 0), (0.75, -0.55, 0.35), name="ball")
    events, seen = [], 0
    worlds = _absurd_worlds(np.random.default_rng(2), 10)
    for obs in worlds:
        col, ev = rig.frame([ball, *obs])
        events += ev
        assert len(col) == 1
        seen += col[0].arms["right"].obstacle
    assert seen == len(worlds)
    rejected = rig.node.metrics()["perception_obstacles_rejected"]
    assert {"too large", "degenerate size", "encloses the sensor", "out of view", "over budget"} <= set(rejected)
    reasons = [e.reason for e in events if e.kind == "rejected"]
    assert sorted(reasons) == sorted(f"obstacle {r}" for r in rejected)  # once per reason


def _signatures() -> dict[str, int]:
    import numba

    import perception

    out = {}
    for m in pkgutil.walk_packages(perception.__path__, "perception."):
        mod = importlib.import_module(m.name)
        for k, v in vars(mod).items():
            if isinstance(v, numba.core.registry.CPUDispatcher) and v.__module__ == mod.__name__:
                out[f"{mod.__name__}.{k}"] = len(v.signatures)
    return out


def _compiled_after_warm_up() -> dict:
    """In a fresh interpreter: the kernels compiled by a node's start-up, then by frames of
    the accuracy sweeps' obstacles, the absurd worlds, an empty scene (what changed)."""
    from perception.evaluation import _large_obstacle, _varied_obstacle

    rig = _Rig()
    before = _signatures()
    rng = np.random.default_rng(0)
    worlds = _absurd_worlds(rng, 10) + [[]]
    for _ in range(40):
        obs = []
        for _ in range(int(rng.integers(1, 4))):
            shape, size, quat = (_varied_obstacle if rng.random() < 0.7 else _large_obstacle)(rng)
            obs.append(_ob(shape, size, rng.uniform([0.2, -1.2, -0.6], [1.4, 0.4, 0.9]), quat))
        worlds.append(obs)
    for obs in worlds:
        rig.frame(obs, q=NATURAL_POSTURE + rng.uniform(-0.4, 0.4, 7))
    after = _signatures()
    return {
        "frames": rig.node.metrics()["perception_frames"],
        "uncompiled": [k for k, n in before.items() if n == 0],
        "new": {k: after[k] - before[k] for k in after if after[k] != before[k]},
    }


def test_a_degenerate_world_is_refused_and_the_next_imaged():
    """A zero-size body or a zero quaternion makes the whole world/state invalid on the wire
    (MuJoCo refuses such a geom: a perception process once died on one): the node counts the
    rejection, publishes no frame for it, and images the next valid world."""
    rig = _Rig()
    ball = _ob("sphere", (0.06, 0, 0), (0.75, -0.55, 0.35), name="ball")
    for bad in (_ob("sphere", (0.0, 0.0, 0.0), (0.8, -0.5, 0.3)), _ob("box", (0.1,) * 3, (0.9, -0.4, 0.3), (0.0,) * 4)):
        col, _ = rig.frame([ball, bad])
        assert col == []
        col, _ = rig.frame([ball])
        assert len(col) == 1 and col[0].arms["right"].obstacle
    assert rig.host.rejected == {"world/state: degenerate": 2}


@pytest.mark.slow
def test_no_kernel_compiles_after_start_up():
    """A fresh process (nothing compiled by earlier tests): after PerceptionNode's start-up,
    51 frames of varied, large, absurd and empty scenes compile no kernel (a compile
    mid-run costs up to seconds: issue 17's 12.5 s stall). Kernels without a signature
    of their own are those only other kernels call (compiled into them)."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        res = pool.apply(_compiled_after_warm_up)
    assert res["frames"] == 51 and res["new"] == {}, res
    assert "perception.raycast.cast" not in res["uncompiled"] and "perception.kinect._finish" not in res["uncompiled"]
