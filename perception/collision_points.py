"""Collision points p_cr (robot) and p_co (obstacle), their distance d and l, per arm.

The arm is its skeleton: segment k (k = 1..7) joins joint point k-1 to joint point k of
``joint_points`` = (S0, S1, E0, E1, W0, W1, W2, EE), with a capsule radius. A point on
segment k is rigidly attached to the link that joint k drives (S0-S1 lies on the link
after s0, ..., W2-EE on the link after w2), so it moves with joints 1..k only and the
paper's J_o is the first l = k columns of J_e evaluated at p_cr: ``links_above = k``.

d is measured to the capsule *surface* (distance to the segment minus the radius), so it
compares with the simulator's geometric distance; p_cr is the surface point facing p_co
and |p_cr - p_co| = d.

Estimation from noisy front-surface points: the raw minimum over many noisy points is
biased low (the extreme of the noise), so d is the mean of the ``k_nearest`` smallest
distances - of those within ``noise_band`` x the point noise of the nearest, since near
an edge or a thin part the next-nearest points step away by the pixel pitch (1-2 cm at
1.5-3 m) and their mean lifted d by up to that - and p_co is moved along the p_cr -> p_co
direction to match it. Samples of a
fitted obstacle model (``exact``) are noise-free and taken as they are.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numba as nb
import numpy as np

from common.errors import ConfigError
from perception.self_identification import _seg_dist

log = logging.getLogger(__name__)

N_SEGMENTS = 7


@dataclass(frozen=True)
class CollisionConfig:
    """Collision-point estimation settings."""

    k_nearest: int = 4  # [points] averaged for d (noise de-biasing)
    noise_band: float = 2.0  # of the k nearest, only those within this x the point noise
    # sigma of the nearest are averaged (0: all k); farther ones are other geometry
    max_distance: float = 10.0  # [m] d reported when no obstacle is seen

    def __post_init__(self) -> None:
        if self.k_nearest < 1:
            raise ConfigError("CollisionConfig.k_nearest must be >= 1")


@dataclass(frozen=True)
class ArmCollisionEstimate:
    """Closest robot/obstacle pair for one arm (robot base frame)."""

    p_cr: np.ndarray  # (3,) [m] on the arm capsule surface
    p_co: np.ndarray  # (3,) [m] on the obstacle
    d: float  # [m] |p_cr - p_co|
    links_above: int  # l: number of joints above p_cr (1..7), 0 when no obstacle
    obstacle: bool  # an obstacle point was seen


@nb.njit(cache=True)
def arm_distances(pts, prad, J, R, dist, seg, tpar):
    """For each point (a sphere of radius prad, 0 for a plain point): surface distance
    to the arm, the segment index (0-based) and the segment parameter of the closest
    axis point."""
    for n in range(pts.shape[0]):
        best = np.inf
        bk = -1
        bt = 0.0
        for k in range(J.shape[0] - 1):
            d, t = _seg_dist(pts[n, 0], pts[n, 1], pts[n, 2], J[k], J[k + 1])
            d -= R[k] + prad[n]
            if d < best:
                best = d
                bk = k
                bt = t
        dist[n] = best
        seg[n] = bk
        tpar[n] = bt


class CollisionPointFinder:
    """Per-arm closest-pair search over obstacle points."""

    def __init__(self, config: CollisionConfig | None = None) -> None:
        self.config = config or CollisionConfig()

    def none(self) -> ArmCollisionEstimate:
        z = np.zeros(3)
        return ArmCollisionEstimate(z, z.copy(), self.config.max_distance, 0, False)

    def find(self, obstacle_points: np.ndarray, joint_points: np.ndarray,
             radii: np.ndarray, point_radii: np.ndarray | None = None,
             exact: np.ndarray | None = None,
             point_sigma: np.ndarray | None = None) -> ArmCollisionEstimate:
        """``obstacle_points`` (M, 3) [m] (optionally spheres of ``point_radii`` (M,)
        [m], for fitted obstacle models; ``exact`` (M,) marks such noise-free model
        samples), ``joint_points`` (8, 3) [m], arm ``radii`` (7,) [m]; ``point_sigma``
        (M,) [m] the expected depth noise of each point (None: no noise band)."""
        J = np.ascontiguousarray(joint_points, dtype=np.float64)
        R = np.ascontiguousarray(radii, dtype=np.float64)
        if J.shape != (N_SEGMENTS + 1, 3) or R.shape != (N_SEGMENTS,):
            raise ValueError(f"joint_points must be (8, 3) and radii (7,), got {J.shape}, {R.shape}")
        m = obstacle_points.shape[0]
        if m == 0:
            return self.none()
        P = np.ascontiguousarray(obstacle_points, dtype=np.float64)
        prad = (np.zeros(m) if point_radii is None
                else np.ascontiguousarray(point_radii, dtype=np.float64))
        dist = np.empty(m)
        seg = np.empty(m, np.int64)
        tpar = np.empty(m)
        arm_distances(P, prad, J, R, dist, seg, tpar)
        i = int(np.argmin(dist))
        if exact is not None and exact[i]:
            d = float(max(0.0, dist[i]))
        else:
            # measured points: mean of the k nearest measured ones (noise de-biasing)
            meas = np.flatnonzero(~exact) if exact is not None else np.arange(m)
            k = min(self.config.k_nearest, meas.size)
            dm = dist[meas]
            near = np.argpartition(dm, k - 1)[:k] if k < meas.size else np.arange(meas.size)
            if point_sigma is not None and self.config.noise_band > 0.0:
                # the k nearest of a face turned to the arm differ by noise; those of an
                # edge or a thin part coming towards the arm step away by the pixel
                # pitch (1-2 cm at 1.5-3 m) and would lift d by it: average only those
                # within the noise band of the nearest
                j = near[np.argmin(dm[near])]
                band = self.config.noise_band * float(point_sigma[meas[j]])
                near = near[dm[near] <= dm[j] + band]
            d = float(max(0.0, np.mean(dm[near])))
        s = int(seg[i])
        axis_pt = J[s] + tpar[i] * (J[s + 1] - J[s])
        v = P[i] - axis_pt
        nv = np.linalg.norm(v)
        n = v / nv if nv > 1e-12 else np.array([0.0, 0.0, 1.0])
        p_cr = axis_pt + R[s] * n
        p_co = p_cr + d * n
        return ArmCollisionEstimate(p_cr, p_co, d, s + 1, True)
