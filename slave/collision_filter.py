"""Collision information between perception frames: from 30 Hz steps to a 1 kHz signal.

Perception reports p_cr, p_co and d once per frame (30 Hz) with centimetre-level noise
(the Kinect sees one side of the obstacle). Fed raw into (8) every 1 ms tick, each new
frame is a step in the avoiding velocity, and the null-space motion chatters at the
frame rate — enough to saturate joint torques. This filter makes the signal continuous:

* the points move towards the newest frame with a first-order lag ``tau_s``;
* the distance follows a *decrease* at once (never later than the raw data: the safety
  side) and a rise at most at ``release_speed`` (an obstacle seen farther away for one
  noisy frame does not switch avoidance off and on; one really leaving at up to that
  speed is followed exactly);
* "no obstacle" is a distance rising at that speed, so α and γ(d) fade out over a few
  tens of milliseconds instead of dropping to zero; past ``forget_m`` it is None.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import NO_OBSTACLE_DISTANCE_M, ArmCollision


@dataclass(frozen=True)
class CollisionFilterParams:
    tau_s: float = 0.04  # [s] lag of p_cr, p_co towards the newest frame
    release_speed: float = 1.0  # [m/s] fastest rise of d (decreases pass at once)
    forget_m: float = 1.0  # [m] a filtered distance beyond this is "no obstacle"


class CollisionFilter:
    """Per-tick smoothing of one arm's collision information."""

    def __init__(self, params: CollisionFilterParams = CollisionFilterParams()) -> None:
        self.p = params
        self._p_cr: np.ndarray | None = None
        self._p_co: np.ndarray | None = None
        self._d = NO_OBSTACLE_DISTANCE_M
        self._links = 0

    def step(self, dt: float, raw: ArmCollision | None) -> ArmCollision | None:
        """The filtered collision for this tick (None while nothing was ever seen near)."""
        seen = raw is not None and raw.obstacle
        d_raw = float(raw.d) if seen else NO_OBSTACLE_DISTANCE_M
        if seen:
            if self._p_cr is None:
                self._p_cr, self._p_co = np.array(raw.p_cr, float), np.array(raw.p_co, float)
            else:
                a = 1.0 - math.exp(-dt / self.p.tau_s) if self.p.tau_s > 0 else 1.0
                self._p_cr += a * (raw.p_cr - self._p_cr)
                self._p_co += a * (raw.p_co - self._p_co)
            self._links = int(raw.links_above)
        self._d = min(d_raw, self._d + self.p.release_speed * dt)
        if self._p_cr is None or self._d > self.p.forget_m:
            self._d = max(self._d, self.p.forget_m)  # and stays forgotten until something is near
            return None
        return ArmCollision(p_cr=self._p_cr.copy(), p_co=self._p_co.copy(), d=self._d, links_above=self._links, obstacle=True)
