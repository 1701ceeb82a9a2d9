"""Label phase: a 2D box per recorded frame by projecting the teach-time segmented cloud through
the frame's own camera pose (HRI'23; the original used the *latest* TF and did not clip)."""
from __future__ import annotations

import numpy as np

from .geometry import Intrinsics, clip_box, invert, project, transform_points


def projection_roi(points_base: np.ndarray, T_base_cam: np.ndarray, K: Intrinsics,
                   depth: np.ndarray | None = None, min_visible: int = 20,
                   occlusion_margin_m: float | None = None):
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
