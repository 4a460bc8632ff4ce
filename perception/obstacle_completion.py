"""Complete obstacles the Kinect sees only from the front.

A depth camera sees the front surface of an obstacle. When the obstacle is between the
camera and the arm, the surface facing the arm is hidden and the distance from the arm
to the *visible* points overestimates d by up to the obstacle's thickness. Obstacles in
the scenarios (boxes, spheres, capsules) - and most compact objects - are centrally
symmetric, so reflecting the visible points through the object's centre c
(p -> 2c - p) recreates the hidden back surface. The work is estimating c:

- curved objects (spheres, capsules, cylinders): fit a sphere-swept segment
  (Gauss-Newton on sum (dist(p, [a, b]) - r)^2); if it explains the points to within the
  sensor noise, c = (a + b) / 2;
- otherwise (boxes, polyhedra): c is the mean of the silhouette-boundary points, whose
  rim curve is centrally symmetric about c under (near-)orthographic viewing.

Components whose silhouette is cut by a nearer occluder (the arm in front) or by the
image border are not completed: their symmetry centre cannot be estimated, and only the
visible points are used.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numba as nb
import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CompletionConfig:
    """Obstacle completion settings."""

    enabled: bool = True
    link_distance: float = 0.05  # [m] neighbours closer than this are one object
    occluder_step: float = 0.03  # [m] a neighbour this much nearer the camera occludes
    max_cut_fraction: float = 0.15  # boundary fraction cut by occluders/border -> no completion
    curved_rms_factor: float = 1.6  # accept the curved fit if RMS < this x expected noise
    noise_floor: float = 0.003  # [m] lower bound of the expected per-point noise
    box_fraction: float = 0.9  # points on <= 3 orthogonal planes for the box model
    sample_spacing: float = 0.008  # [m] spacing of model surface / axis samples
    min_fit_points: int = 30  # [points] fewer are too few for a curved-surface fit
    min_points: int = 12  # [points] smaller components are left as they are
    fit_points: int = 400  # [points] subsample for the curved fit


@nb.njit(cache=True)
def components(lab, pts, valid, link2):
    """8-connected components of lab == 2 pixels whose 3-D neighbours are closer than
    sqrt(link2). Returns the (gh, gw) component image (-1 elsewhere) and the count."""
    gh, gw = lab.shape
    comp = np.full((gh, gw), -1, np.int32)
    stack = np.empty((gh * gw, 2), np.int32)
    n = 0
    for i0 in range(gh):
        for j0 in range(gw):
            if lab[i0, j0] != 2 or comp[i0, j0] >= 0:
                continue
            comp[i0, j0] = n
            top = 0
            stack[0, 0] = i0
            stack[0, 1] = j0
            top = 1
            while top > 0:
                top -= 1
                i = stack[top, 0]
                j = stack[top, 1]
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        a = i + di
                        b = j + dj
                        if a < 0 or b < 0 or a >= gh or b >= gw:
                            continue
                        if lab[a, b] != 2 or comp[a, b] >= 0:
                            continue
                        dx = pts[a, b, 0] - pts[i, j, 0]
                        dy = pts[a, b, 1] - pts[i, j, 1]
                        dz = pts[a, b, 2] - pts[i, j, 2]
                        if dx * dx + dy * dy + dz * dz < link2:
                            comp[a, b] = n
                            stack[top, 0] = a
                            stack[top, 1] = b
                            top += 1
            n += 1
    return comp, n


@nb.njit(cache=True)
def boundary(comp, c, zc, valid, occ_step):
    """Boundary pixels of component c and whether each is cut (a valid neighbour outside
    the component is nearer the camera by occ_step, or the image border)."""
    gh, gw = comp.shape
    out = []
    cut = []
    for i in range(gh):
        for j in range(gw):
            if comp[i, j] != c:
                continue
            edge = False
            occl = False
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    if di == 0 and dj == 0:
                        continue
                    a = i + di
                    b = j + dj
                    if a < 0 or b < 0 or a >= gh or b >= gw:
                        edge = True
                        occl = True
                        continue
                    if comp[a, b] != c:
                        edge = True
                        if valid[a, b] and zc[a, b] < zc[i, j] - occ_step:
                            occl = True
            if edge:
                out.append(i * gw + j)
                cut.append(occl)
    return np.array(out, np.int64), np.array(cut, np.bool_)


def fit_swept_segment(P: np.ndarray, view_dir: np.ndarray, iters: int = 15):
    """Least-squares capsule (a, b, r) to surface points P; returns (a, b, r, rms)."""
    m = P.mean(axis=0)
    X = P - m
    w, V = np.linalg.eigh(X.T @ X / len(P))
    e1 = V[:, 2]
    r0 = max(1e-3, 2.0 * np.sqrt(max(w[1], 1e-12)))
    h0 = max(0.0, np.sqrt(3.0 * w[2]) - r0)
    c0 = m + view_dir * (0.5 * r0)
    x = np.concatenate([c0 - h0 * e1, c0 + h0 * e1, [r0]])
    lam = 1e-3
    def resid(x):
        a, b, r = x[:3], x[3:6], x[6]
        u = b - a
        uu = float(u @ u)
        t = np.clip(((P - a) @ u) / uu, 0.0, 1.0) if uu > 1e-12 else np.zeros(len(P))
        q = a + t[:, None] * u
        v = P - q
        dist = np.linalg.norm(v, axis=1)
        return dist - r, t, v / np.maximum(dist, 1e-12)[:, None]
    res, t, n = resid(x)
    cost = float(res @ res)
    for _ in range(iters):
        J = np.empty((len(P), 7))
        J[:, 0:3] = -(1.0 - t)[:, None] * n
        J[:, 3:6] = -t[:, None] * n
        J[:, 6] = -1.0
        H = J.T @ J
        g = J.T @ res
        step = np.linalg.solve(H + lam * (np.diag(np.diag(H)) + 1e-9 * np.eye(7)), -g)
        xn = x + step
        rn, tn, nn = resid(xn)
        cn = float(rn @ rn)
        if cn < cost:
            x, res, t, n, cost = xn, rn, tn, nn, cn
            lam *= 0.3
            if np.linalg.norm(step) < 1e-6:
                break
        else:
            lam *= 10.0
    return x[:3], x[3:6], float(x[6]), float(np.sqrt(cost / len(P)))


def _ransac_plane(P, rng, tol, n_hyp, normal_perp=None):
    """Best plane (n, offset, inlier mask) by RANSAC; with ``normal_perp`` the normal is
    constrained perpendicular to it (2-point hypotheses)."""
    m = P.shape[0]
    i = rng.integers(0, m, (n_hyp, 3))
    if normal_perp is None:
        n = np.cross(P[i[:, 1]] - P[i[:, 0]], P[i[:, 2]] - P[i[:, 0]])
    else:
        n = np.cross(normal_perp, P[i[:, 1]] - P[i[:, 0]])
    nn = np.linalg.norm(n, axis=1)
    ok = nn > 1e-9
    if not ok.any():
        return None
    n = n[ok] / nn[ok, None]
    off = np.einsum("ij,ij->i", n, P[i[ok, 0]])
    inl = np.abs(P @ n.T - off) < tol  # (m, hyp)
    best = int(np.argmax(inl.sum(axis=0)))
    mask = inl[:, best]
    Q = P[mask]
    if Q.shape[0] < 3:
        return None
    if normal_perp is None:
        # refine on the inliers (least-squares plane)
        _, _, Vt = np.linalg.svd(Q - Q.mean(axis=0), full_matrices=False)
        nb_ = Vt[2]
    else:
        nb_ = n[best]
    return nb_, float(Q.mean(axis=0) @ nb_), np.abs(P @ nb_ - Q.mean(axis=0) @ nb_) < tol


def fit_box_centre(P: np.ndarray, view_dir: np.ndarray, rng, tol: float,
                   min_face: int = 10, n_hyp: int = 64):
    """Centre of a box from its visible faces (1-3 planes found by RANSAC), and the
    fraction of points on those faces. Along an axis spanned by another visible face the
    extent is observed, so the centre is mid-span; with a single face the hidden depth
    is assumed equal to the mean visible half-size."""
    f1 = _ransac_plane(P, rng, tol, n_hyp)
    if f1 is None or f1[2].sum() < min_face:
        return None, 0.0, np.inf
    n1, o1, in1 = f1
    planes = [(n1, o1)]
    rest = ~in1
    axes = [n1]
    covered = in1.copy()
    if rest.sum() >= min_face:
        f2 = _ransac_plane(P[rest], rng, tol, n_hyp, normal_perp=n1)
        if f2 is not None and f2[2].sum() >= min_face:
            n2 = f2[0] - (f2[0] @ n1) * n1
            n2 /= np.linalg.norm(n2)
            axes.append(n2)
            planes.append((n2, float(np.median(P[rest][f2[2]] @ n2))))
            sub = np.flatnonzero(rest)
            covered[sub[f2[2]]] = True
            n3 = np.cross(n1, n2)
            in3 = np.abs(P @ n3 - np.median(P[~covered] @ n3)) < tol if (~covered).sum() else None
            if in3 is not None and (in3 & ~covered).sum() >= min_face:
                covered |= in3
                planes.append((n3, float(np.median(P[in3] @ n3))))
            axes.append(n3)
    frac = float(covered.mean())
    res = np.min(np.abs(np.stack([P @ n - o for n, o in planes])), axis=0)
    rms = float(np.sqrt(np.mean(res ** 2)))
    if len(axes) == 1:
        Q = P[in1]
        c_face = Q.mean(axis=0)
        X = Q - c_face
        w, V = np.linalg.eigh(X.T @ X / len(Q))
        e2 = V[:, 2] - (V[:, 2] @ n1) * n1
        e2 /= np.linalg.norm(e2)
        R = np.column_stack([n1, e2, np.cross(n1, e2)])
        hb = np.sqrt(3.0 * max(w[2], 0.0))
        hc = np.sqrt(3.0 * max(w[1], 0.0))
        ha = 0.5 * (hb + hc)
        s = 1.0 if n1 @ view_dir > 0 else -1.0
        return (c_face + s * n1 * ha, R, np.array([ha, hb, hc])), frac, rms
    R = np.column_stack(axes)
    proj = P[covered] @ R
    lo, hi = np.percentile(proj, 1.0, axis=0), np.percentile(proj, 99.0, axis=0)
    return (R @ (0.5 * (lo + hi)), R, 0.5 * (hi - lo)), frac, rms


def box_surface_samples(centre: np.ndarray, R: np.ndarray, h: np.ndarray,
                        spacing: float) -> np.ndarray:
    """Points on the surface of the box (centre, axes R columns, half-sizes h)."""
    out = []
    for ax in range(3):
        o1, o2 = [a for a in range(3) if a != ax]
        n1 = max(2, int(np.ceil(2 * h[o1] / spacing)) + 1)
        n2 = max(2, int(np.ceil(2 * h[o2] / spacing)) + 1)
        u, v = np.meshgrid(np.linspace(-h[o1], h[o1], n1), np.linspace(-h[o2], h[o2], n2))
        for sgn in (-1.0, 1.0):
            loc = np.zeros((u.size, 3))
            loc[:, ax] = sgn * h[ax]
            loc[:, o1] = u.ravel()
            loc[:, o2] = v.ravel()
            out.append(loc)
    return np.vstack(out) @ R.T + centre


class ObstacleCompleter:
    """Adds the reflected (hidden) back surfaces of the obstacle components."""

    def __init__(self, config: CompletionConfig | None = None, noise_sigma=None) -> None:
        self.config = config or CompletionConfig()
        # expected per-point depth noise [m] at depth z (sensor noise + quantisation)
        self._noise = noise_sigma or (lambda z: 0.0012 + 0.0019 * (z - 0.4) ** 2
                                      + 0.0009 * z ** 2)
        self.last_kinds: list[str] = []
        self._rng = np.random.default_rng(0)

    def complete(self, point_labels: np.ndarray, pts: np.ndarray, valid: np.ndarray,
                 zc: np.ndarray, cam_origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Obstacle points, their radii [m] and whether each is a (noise-free) model
        sample ((M, 3), (M,), (M,) bool): the visible points
        (radius 0) plus, per completed component, its model (capsule: axis samples with
        the capsule radius; box: surface samples; otherwise the reflected points).
        ``zc`` is the camera depth grid [m], ``cam_origin`` the Kinect position (robot
        frame)."""
        cfg = self.config
        visible = pts[point_labels == 2]
        self.last_kinds = []
        pieces = [(visible, np.zeros(visible.shape[0]))]
        if cfg.enabled and visible.shape[0] > 0:
            comp, n = components(point_labels, pts, valid, cfg.link_distance ** 2)
            for c in range(n):
                model = self._complete_one(comp, c, pts, valid, zc, cam_origin)
                if model is not None:
                    pieces.append(model)
        exact = np.concatenate([np.full(p.shape[0], i > 0) for i, (p, _) in enumerate(pieces)])
        if len(pieces) == 1:
            return pieces[0][0], pieces[0][1], exact
        return (np.vstack([p for p, _ in pieces]), np.concatenate([r for _, r in pieces]), exact)

    def _complete_one(self, comp, c, pts, valid, zc, cam_origin):
        cfg = self.config
        P = pts[comp == c]
        if P.shape[0] < cfg.min_points:
            self.last_kinds.append("small")
            return None
        idx, cut = boundary(comp, c, zc, valid, cfg.occluder_step)
        # a cut silhouette spoils the spans and the rim, not a curved-surface fit
        whole = idx.size > 0 and cut.mean() <= cfg.max_cut_fraction
        m = P.mean(axis=0)
        view = m - cam_origin
        view /= np.linalg.norm(view)
        sub = P if P.shape[0] <= cfg.fit_points else P[:: int(np.ceil(P.shape[0] / cfg.fit_points))]
        a, b, r, rms = fit_swept_segment(sub, view)
        sig = max(cfg.noise_floor, self._noise(float(np.linalg.norm(m - cam_origin))))
        box, box_frac, box_rms = fit_box_centre(sub, view, self._rng, 2.0 * sig)
        # a curved model must explain the points to within the noise and stay inside
        # the visible extent (a fit to a nearly flat patch runs off to huge radii)
        ext = float(np.max(np.linalg.norm(P - m, axis=1)))
        curved_ok = (rms < cfg.curved_rms_factor * sig and 0.0 < r <= 1.1 * ext
                     and max(np.linalg.norm(a - m), np.linalg.norm(b - m)) <= 1.1 * ext
                     and P.shape[0] >= cfg.min_fit_points)
        if curved_ok and not (box is not None and box_rms < rms):
            kind, centre = "curved", 0.5 * (a + b)
        elif not whole:
            self.last_kinds.append("occluded")
            return None
        elif box is not None and box_frac >= cfg.box_fraction:
            kind, centre = "box", box[0]
        else:
            kind, centre = "rim", pts.reshape(-1, 3)[idx].mean(axis=0)
        # the centre must lie behind the visible surface, as seen from the camera
        if float((centre - m) @ view) <= 0.0:
            self.last_kinds.append("rejected")
            return None
        self.last_kinds.append(kind)
        if kind == "curved":
            k = max(2, int(np.ceil(np.linalg.norm(b - a) / cfg.sample_spacing)) + 1)
            t = np.linspace(0.0, 1.0, k)[:, None]
            return a + t * (b - a), np.full(k, r)
        if kind == "box":
            S = box_surface_samples(box[0], box[1], box[2], cfg.sample_spacing)
            return S, np.zeros(S.shape[0])
        M = 2.0 * centre - P
        return M, np.zeros(M.shape[0])
