"""Gaze rays -> robot frame -> fixations -> 3D points on the scene (HRI'22, IROS'23).

Fixations use I-DT (dispersion threshold; Salvucci & Goldberg 2000), written here in a few lines:
a window of valid samples is a fixation while (max-min yaw) + (max-min pitch) stays below the
threshold for at least the minimum duration. pymovements does this too but pulls polars and a
data-frame layer for one function; this is the whole algorithm.
"""

from __future__ import annotations

import numpy as np

from .config import GazeConfig
from .geometry import rotate_vectors, transform_points
from .types import Fixation, GazeBatch


def rays_to_base(batch: GazeBatch, T_base_headset: np.ndarray):
    return transform_points(T_base_headset, batch.origin), rotate_vectors(T_base_headset, batch.direction)


def detect_fixations(
    t: np.ndarray,
    direction: np.ndarray,
    valid: np.ndarray,
    dispersion_deg: float,
    min_duration_s: float,
    max_gap_s: float = 0.1,
):
    """I-DT over unit direction vectors. Returns [(i0, i1)] index ranges (i1 exclusive).

    Invalid samples (blinks, NaN) and gaps longer than ``max_gap_s`` end a fixation.
    """
    t = np.asarray(t, float)
    d = np.asarray(direction, float)
    ok = np.asarray(valid, bool) & np.all(np.isfinite(d), axis=1) & np.isfinite(t)
    if len(t) == 0:
        return []
    n = np.linalg.norm(np.where(ok[:, None], d, 1.0), axis=1)
    d = np.where(ok[:, None], d / np.where(n > 0, n, 1.0)[:, None], 0.0)
    yaw = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    pitch = np.degrees(np.arcsin(np.clip(d[:, 2], -1, 1)))
    out = []
    # split into runs of valid, contiguous samples
    # a non-finite time is not ok and ends its run anyway: zeroed, it breaks the gap test without inf - inf
    breaks = np.flatnonzero(~ok | np.r_[True, np.diff(np.where(ok, t, 0.0)) > max_gap_s])
    runs, start = [], None
    for i in range(len(t)):
        if not ok[i]:
            if start is not None:
                runs.append((start, i))
                start = None
            continue
        if start is None:
            start = i
        elif i in breaks:
            runs.append((start, i))
            start = i
    if start is not None:
        runs.append((start, len(t)))

    def disp(a, b):
        return (yaw[a:b].max() - yaw[a:b].min()) + (pitch[a:b].max() - pitch[a:b].min())

    for r0, r1 in runs:
        i = r0
        while i < r1:
            j = i + 1
            while j < r1 and t[j - 1] - t[i] < min_duration_s:
                j += 1
            if t[j - 1] - t[i] < min_duration_s:
                break
            if disp(i, j) <= dispersion_deg:
                while j < r1 and disp(i, j + 1) <= dispersion_deg:
                    j += 1
                out.append((i, j))
                i = j
            else:
                i += 1
    return out


def merge_fixations(ranges, t, dirs, max_gap_s: float, max_deg: float):
    """Join consecutive fixations that are one fixation cut in two by a noisy sample: less than
    ``max_gap_s`` apart in time and ``max_deg`` apart in mean direction (Tobii's I-VT filter merges
    adjacent fixations the same way, defaults 75 ms and 0.5 deg; Olsen 2012)."""
    out = []
    for i0, i1 in ranges:
        if out:
            j0, j1 = out[-1]
            a = _unit(np.nanmean(dirs[j0:j1], axis=0))
            b = _unit(np.nanmean(dirs[i0:i1], axis=0))
            if t[i0] - t[j1 - 1] <= max_gap_s and np.degrees(np.arccos(np.clip(a @ b, -1, 1))) <= max_deg:
                out[-1] = (j0, i1)
                continue
        out.append((i0, i1))
    return out


def _unit(v):
    return v / np.linalg.norm(v)


def ray_cloud_hit(origin, direction, points: np.ndarray, tol: float):
    """First point of the cloud within ``tol`` of the ray (in front of the origin), or None.

    Returns the mean of the near points within 2*tol (along the ray) of the first one, which
    is steadier than the single nearest point.
    """
    if points is None or len(points) == 0:
        return None
    o, dvec = np.asarray(origin, float), np.asarray(direction, float)
    nrm = np.linalg.norm(dvec)
    if not np.isfinite(nrm) or nrm == 0:
        return None
    dvec = dvec / nrm
    v = points - o
    s = v @ dvec
    perp2 = np.einsum("ij,ij->i", v, v) - s * s
    near = (s > 0) & (perp2 <= tol * tol)
    if not near.any():
        return None
    s_near = s[near]
    first = s_near.min()
    sel = s_near <= first + 2 * tol
    return points[near][sel].mean(axis=0)


class DepthMeshScene:
    """open3d ray casting against the triangle mesh of a depth image (in base_link).

    Neighbouring pixels are joined even across depth jumps. Those "skirt" triangles stand for the
    surfaces the camera cannot see (behind an object's rim), so a gaze ray from the person's side
    stops near the object instead of passing through the occlusion shadow to the floor.
    """

    def __init__(self, frame, stride: int = 2):
        import open3d as o3d

        depth = np.asarray(frame.depth, float)[::stride, ::stride]
        K = frame.intrinsics
        h, w = depth.shape
        rows, cols = np.mgrid[0:h, 0:w]
        u = cols * stride + stride / 2.0
        v = rows * stride + stride / 2.0
        z = depth
        pts = np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], -1).reshape(-1, 3)
        pts = transform_points(frame.T_base_cam, pts)
        ok = (np.isfinite(z) & (z > 0)).reshape(-1)
        idx = np.arange(h * w).reshape(h, w)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        tris = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
        tris = tris[ok[tris].all(axis=1)]
        self.scene = o3d.t.geometry.RaycastingScene()
        self.n_triangles = len(tris)
        if len(tris):
            self.scene.add_triangles(o3d.core.Tensor(pts.astype(np.float32)), o3d.core.Tensor(tris.astype(np.uint32)))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Hit points (N, 3); NaN rows where a ray misses."""
        import open3d as o3d

        if self.n_triangles == 0 or len(origins) == 0:
            return np.full((len(origins), 3), np.nan)
        rays = np.concatenate([origins, directions], 1).astype(np.float32)
        t = self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
        hit = origins + directions * t[:, None]
        hit[~np.isfinite(t)] = np.nan
        return hit


def fixations_from_gaze(batch: GazeBatch, T_base_headset: np.ndarray, scene, cfg: GazeConfig) -> list[Fixation]:
    """Fixations in base_link with their 3D points where the rays meet ``scene`` (a
    DepthMeshScene, or an (N, 3) cloud for nearest-point-to-ray; None where the ray misses)."""
    if len(batch) == 0:
        return []
    origins, dirs = rays_to_base(batch, T_base_headset)
    fixes = []
    ranges = detect_fixations(batch.t, batch.direction, batch.valid, cfg.idt_dispersion_deg, cfg.idt_min_duration_s)
    ranges = merge_fixations(ranges, batch.t, dirs, cfg.merge_gap_s, cfg.merge_deg)
    for i0, i1 in ranges:
        ok = np.all(np.isfinite(dirs[i0:i1]), axis=1)  # a merged fixation may span a lost sample
        d = dirs[i0:i1][ok].mean(axis=0)
        d /= np.linalg.norm(d)
        o = origins[i0:i1][ok].mean(axis=0)
        fixes.append(Fixation(float(batch.t[i0]), float(batch.t[i1 - 1]), o, d, None, i1 - i0))
    if fixes and scene is not None:
        O = np.array([f.origin for f in fixes])
        D = np.array([f.direction for f in fixes])
        if isinstance(scene, DepthMeshScene):
            hits = scene.cast(O, D)
        else:
            hits = np.array([ray_cloud_hit(o, d, scene, cfg.ray_tolerance_m) for o, d in zip(O, D)], dtype=object)
            hits = np.array([h if h is not None else np.full(3, np.nan) for h in hits], float)
        for f, h in zip(fixes, hits):
            f.point = h if np.all(np.isfinite(h)) else None
    return fixes


def summarise_gaze(batch: GazeBatch) -> dict:
    n = len(batch)
    finite = np.all(np.isfinite(batch.direction), axis=1) if n else np.zeros(0, bool)
    return {"samples": n, "valid": int((batch.valid & finite).sum()) if n else 0}
