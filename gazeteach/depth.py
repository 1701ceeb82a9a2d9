"""Temporal depth fusion: a static camera's depth frames become one, less noisy.

A stereo depth camera's error is mostly new in every frame (RealSense cameras ship a temporal
filter in their SDK for that reason). Track Gaze collects the body camera's frames while the
person looks (segment.depth_frames of them) and the segmentation takes their per-pixel median of
the returns: the median of n independent normal errors has about 1.25 / sqrt(n) of their spread,
and a flying pixel or a dropout of one frame is outvoted. A pixel with returns in fewer than
``min_share`` of the frames has none. Written here because it is a few lines of numpy: open3d and
OpenCV filter one image, not a stack.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .types import RGBDFrame

SAME_POSE_M = 1e-3  # m; frames whose camera moved more than this (or SAME_POSE_RAD) are not fused
SAME_POSE_RAD = 2e-3  # rad (0.11 deg), the rotation part's largest element difference


def fuse_depth(depths, min_share: float = 0.25) -> np.ndarray:
    """Per-pixel median of the returns (> 0 and finite) of several depth images of one shape; 0
    where fewer than ``min_share`` of them (at least one) have a return."""
    if not 0.0 < min_share <= 1.0:
        raise ValueError(f"min_share must be in (0, 1], not {min_share}")
    d = np.stack([np.asarray(x, np.float32) for x in depths], axis=-1)  # (H, W, n): each pixel's series contiguous
    n_frames = d.shape[-1]
    valid = np.isfinite(d) & (d > 0)
    n = valid.sum(axis=-1)
    d[~valid] = np.inf  # sorted after every return
    d.sort(axis=-1)
    lower = np.take_along_axis(d, (np.maximum(n - 1, 0) // 2)[..., None], axis=-1)[..., 0]
    upper = np.take_along_axis(d, np.minimum(n // 2, n_frames - 1)[..., None], axis=-1)[..., 0]
    med = np.where(n % 2 == 1, lower, 0.5 * (lower + upper))
    keep = n >= max(1, int(np.ceil(min_share * n_frames)))
    return np.where(keep, med, 0.0).astype(np.float32)


def same_view(a: RGBDFrame, b: RGBDFrame) -> bool:
    """Two frames of one camera that did not move between them (so their pixels can be fused)."""
    Ta, Tb = np.asarray(a.T_base_cam, float), np.asarray(b.T_base_cam, float)
    return (
        a.depth.shape == b.depth.shape
        and a.intrinsics == b.intrinsics
        and float(np.linalg.norm(Ta[:3, 3] - Tb[:3, 3])) <= SAME_POSE_M
        and float(np.abs(Ta[:3, :3] - Tb[:3, :3]).max()) <= SAME_POSE_RAD
    )


def fuse_frames(frames, min_share: float = 0.25) -> RGBDFrame:
    """The first frame with the fused depth of it and every later frame of the same view (see
    ``same_view``; others are left out). One frame comes back as it is."""
    frames = [f for f in frames if f is not None]
    if not frames:
        raise ValueError("no frames to fuse")
    first = frames[0]
    same = [f for f in frames if same_view(first, f)]
    if len(same) == 1:
        return first
    fused = fuse_depth([f.depth for f in same], min_share)
    return replace(first, depth=fused, extras={**first.extras, "fused": len(same)})


def depth_returns(points, frame: RGBDFrame, tol_m: float) -> dict:
    """How much of what the person looked at a depth camera sees: of the gaze hit points (base_link,
    NaN rows ignored) in front of the camera and inside its image, how many have a depth return
    at their pixel within ``tol_m`` of their own depth. A black, chrome or thin surface returns
    nothing there, or the table behind it. ``share`` is None when no point is in view."""
    from .geometry import invert, project, transform_points

    p = np.asarray(points if points is not None else np.zeros((0, 3)), float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    K = frame.intrinsics
    uv, z = project(transform_points(invert(np.asarray(frame.T_base_cam, float)), p), K)
    ok = np.all(np.isfinite(uv), axis=1)
    col, row = (
        np.floor(np.nan_to_num(uv[:, 0], nan=-1)).astype(int),
        np.floor(np.nan_to_num(uv[:, 1], nan=-1)).astype(int),
    )
    ok &= (z > 0) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
    d = np.asarray(frame.depth, float)[row[ok], col[ok]]
    returned = int(np.sum(np.isfinite(d) & (d > 0) & (np.abs(d - z[ok]) <= tol_m)))
    n = int(ok.sum())
    return {"in_view": n, "returned": returned, "share": returned / n if n else None}
