"""``telerobot bench`` workload of the perception process.

perception_frame_ms: depth image in hand -> encoded perception/collision message out
(cloud, superpixels, self-identification, obstacle completion, collision points, the
CollisionInfo built and encoded), QVGA, right arm moving, a ball next to it.
depth_synth_ms: one synthetic Kinect frame (ray casting, noise, quantisation).
Both are medians over ``frames`` frames after a warm-up (numba compilation, first cold
k-means).
"""
from __future__ import annotations

import time

import numpy as np


def bench(frames: int = 60, warmup: int = 5, seed: int = 0) -> dict:
    from common.kinematics import skeleton
    from common.messages import ArmCollision, CollisionInfo
    from common.robot_model import NATURAL_POSTURE
    from perception.kinect import KinectConfig, SyntheticKinect
    from perception.pipeline import FramePipeline

    cam = SyntheticKinect(KinectConfig(seed=seed))
    pl = FramePipeline(cam.T_robot_kinect, cam.intrinsics)
    ball = [{"name": "ball", "shape": "sphere", "size": (0.08, 0.0, 0.0),
             "pos": (0.75, -0.55, 0.35), "quat": (1.0, 0.0, 0.0, 0.0)}]
    synth, frame = [], []
    for i in range(warmup + frames):
        q = NATURAL_POSTURE + 0.3 * np.sin(2 * np.pi * 0.2 * i / 30.0)
        caps = skeleton(q)
        t0 = time.perf_counter()
        img = cam.render(caps, ball).depth_mm
        t1 = time.perf_counter()
        res = pl.process(img, caps)
        arms = {a: (ArmCollision(p_cr=e.p_cr, p_co=e.p_co, d=min(e.d, 10.0),
                                 links_above=e.links_above, obstacle=True)
                    if e.obstacle else ArmCollision()) for a, e in res.arms.items()}
        CollisionInfo(frame_stamp_ns=i, arms=arms).to_bytes()
        t2 = time.perf_counter()
        if i >= warmup:
            synth.append((t1 - t0) * 1e3)
            frame.append((t2 - t1) * 1e3)
    return {"perception_frame_ms": float(np.median(frame)),
            "depth_synth_ms": float(np.median(synth))}
