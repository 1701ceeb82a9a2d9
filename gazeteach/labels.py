"""Label phase: a 2D box per recorded frame, either by projecting the teach-time segmented cloud
through the frame's own camera pose (HRI'23; the original used the *latest* TF and did not clip)
or from the teaching's gaze points seen from the frame, refined by gaze-assisted saliency and
cut with Otsu (IROS'23 GA-GBVS / DGA-GBVS)."""

from __future__ import annotations

import numpy as np

from .geometry import Intrinsics, clip_box, invert, project, transform_points


def projection_roi(
    points_base: np.ndarray,
    T_base_cam: np.ndarray,
    K: Intrinsics,
    depth: np.ndarray | None = None,
    min_visible: int = 20,
    occlusion_margin_m: float | None = None,
):
    """Box (x0, y0, x1, y1) of the cloud's projection, clipped to the image; None when fewer than
    ``min_visible`` points land in the image unoccluded.

    Occlusion: a point counts as visible when its depth is at most the rendered depth plus
    ``occlusion_margin_m``. The margin is the object's own size, because the teach-time cloud
    holds only the side the body camera saw: from behind, those points are hidden by the object
    itself, yet still inside its silhouette. Something in front of the object hides it by more.
    """
    pts = np.asarray(points_base, float)
    if len(pts) == 0:
        return None, {"visible": 0, "in_front": 0}
    cam = transform_points(invert(T_base_cam), pts)
    uv, z = project(cam, K)
    front = z > 1e-3
    if not front.any():
        return None, {"visible": 0, "in_front": 0}
    uv, z = uv[front], z[front]
    col = np.floor(uv[:, 0]).astype(int)
    row = np.floor(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
    visible = inside.copy()
    if depth is not None and occlusion_margin_m is not None and inside.any():
        d = np.asarray(depth, float)[row[inside], col[inside]]
        ok = (d <= 0) | ~np.isfinite(d) | (z[inside] <= d + occlusion_margin_m)
        visible[np.flatnonzero(inside)[~ok]] = False
    n_vis = int(visible.sum())
    info = {"visible": n_vis, "in_front": int(front.sum()), "inside": int(inside.sum())}
    if n_vis < min_visible:
        return None, info
    # the box spans the visible points plus the in-front points that fall outside the image
    # (the object continues past the border), then is clipped
    use = visible | ~inside
    u, v = uv[use, 0], uv[use, 1]
    return clip_box((float(u.min()), float(v.min()), float(u.max()), float(v.max())), K.width, K.height), info


def free_space_fraction(
    points_base: np.ndarray, T_base_cam: np.ndarray, K: Intrinsics, depth: np.ndarray, gap_m: float
) -> float:
    """Of the object's cloud points that land in the image on a valid depth, the fraction lying
    more than ``gap_m`` in front of the measured surface: in empty space, where the object cannot
    be. Near 0 while the object stays where it was segmented; large once it has been moved."""
    pts = np.asarray(points_base, float)
    if len(pts) == 0:
        return 0.0
    uv, z = project(transform_points(invert(T_base_cam), pts), K)
    col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (z > 1e-3) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
    if not inside.any():
        return 0.0
    d = np.asarray(depth, float)[row[inside], col[inside]]
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return 0.0
    return float(np.mean(z[inside][ok] < d[ok] - gap_m))


def gaze_in_view(points_base: np.ndarray, T_base_cam: np.ndarray, K: Intrinsics) -> np.ndarray:
    """The 3D gaze points seen from a camera: (N, 3) rows of pixel u, v and depth, only points in
    front of the camera and inside the image (IROS'23 §3.2: transformed into the moving camera's
    frame, projected with its intrinsics)."""
    g = np.asarray(points_base, float).reshape(-1, 3)
    g = g[np.all(np.isfinite(g), axis=1)]
    if not len(g):
        return np.zeros((0, 3))
    uv, z = project(transform_points(invert(T_base_cam), g), K)
    ok = (z > 1e-3) & (uv[:, 0] >= 0) & (uv[:, 0] < K.width) & (uv[:, 1] >= 0) & (uv[:, 1] < K.height)
    return np.column_stack([uv[ok], z[ok]])


def gbvs_config(cfg):
    """The GBVS settings of a LabelConfig."""
    from .saliency.gbvs import GBVSConfig

    return GBVSConfig(
        map_width=cfg.saliency.map_width,
        sigma_frac=cfg.saliency.sigma_frac,
        k=cfg.saliency.k,
        graph=cfg.saliency.graph,
        bins=cfg.saliency.bins,
    )


def saliency_roi(rgb: np.ndarray, gaze_px, method: str, cfg):
    """Box (x0, y0, x1, y1) from the GA-/DGA-GBVS map of the view and the Otsu foreground near
    the gaze, or None with the reason: ``no_gaze_in_view`` (no gaze point projects into the
    image in front of the camera) or ``flat_map`` (nothing stands out). ``cfg``: LabelConfig.
    Where a map was made, the info holds it too (``map``: the lattice's values in [0, 1])."""
    from .saliency.gbvs import otsu_roi, saliency_maps

    g = np.asarray(gaze_px if gaze_px is not None else [], float)
    g = g.reshape(-1, g.shape[-1]) if g.size else np.zeros((0, 2))
    h, w = np.asarray(rgb).shape[:2]
    ok = np.all(np.isfinite(g), axis=1) & (g[:, 0] >= 0) & (g[:, 0] < w) & (g[:, 1] >= 0) & (g[:, 1] < h)
    if g.shape[1] >= 3:
        ok &= g[:, 2] > 0
    g = g[ok]
    if not len(g):
        return None, {"reason": "no_gaze_in_view", "gaze": 0}
    s = saliency_maps(rgb, gbvs_config(cfg), g, method)
    box = otsu_roi(s, (h, w), g[:, :2], cfg.stray_gap * max(h, w))
    if box is None:
        return None, {"reason": "flat_map", "gaze": int(len(g)), "map": s}
    return box, {"gaze": int(len(g)), "map": s}
