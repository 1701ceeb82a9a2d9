"""Segment the looked-at object from the body camera's cloud (HRI'22 / HRI'23, with open3d).

crop around the gaze -> voxel grid -> RANSAC plane whose normal is near "up" -> drop the table
-> DBSCAN clusters -> the cluster the fixations vote for -> boxes.
"""
from __future__ import annotations

import numpy as np

from .config import SegmentConfig
from .geometry import Intrinsics, clip_box, invert, project, transform_points
from .types import ObjectEstimate


class SegmentationError(Exception):
    """``reason``: short code (empty_cloud, no_gaze_points, no_plane, gaze_on_table, no_objects);
    the message tells the person what happened and what to do."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _o3d():
    import open3d as o3d  # lazy: 1 s import
    return o3d


def segment_object(points: np.ndarray, fixations, cfg: SegmentConfig,
                   up=(0.0, 0.0, 1.0), T_base_cam: np.ndarray | None = None,
                   intrinsics: Intrinsics | None = None) -> ObjectEstimate:
    """``points``: scene cloud (base_link); ``fixations``: Fixation objects (base_link rays and,
    where the ray met the cloud, their 3D points). The crop is centred on the median 3D point;
    each fixation votes for the cluster nearest to its ray in angle."""
    o3d = _o3d()
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 100:
        raise SegmentationError("empty_cloud", f"the body camera's cloud has only {len(pts)} valid points; "
                                "check the camera (is it covered, or the scene out of range?)")
    fixations = [f for f in fixations if np.all(np.isfinite(f.direction)) and np.all(np.isfinite(f.origin))]
    g = np.array([f.point for f in fixations if f.point is not None and np.all(np.isfinite(f.point))]).reshape(-1, 3)
    if len(g) == 0:
        raise SegmentationError("no_gaze_points", "none of your fixations landed on the scene; look at the object")
    up = np.asarray(up, float) / np.linalg.norm(up)
    center = np.median(g, axis=0)
    h = cfg.crop_half_m
    crop = pts[np.all(np.abs(pts - center) <= h, axis=1)]
    if len(crop) < 100:
        raise SegmentationError("empty_cloud", "there is almost nothing in the camera's view where you look; "
                                "look at an object on the table")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(crop))
    down = pcd.voxel_down_sample(cfg.voxel_m)
    # RANSAC plane constrained to "up": open3d's segment_plane has no axis constraint, so a
    # plane tilted more than plane_max_tilt_deg is taken out and the search repeated.
    plane = None
    rest = down
    for _ in range(3):
        if len(rest.points) < 50:
            break
        model, inl = rest.segment_plane(cfg.plane_distance_m, 3, cfg.plane_iterations)
        n = np.asarray(model[:3]) / np.linalg.norm(model[:3])
        if np.degrees(np.arccos(min(1.0, abs(float(n @ up))))) <= cfg.plane_max_tilt_deg:
            plane = np.asarray(model, float) / np.linalg.norm(model[:3])
            if plane[:3] @ up < 0:
                plane = -plane
            break
        rest = rest.select_by_index(inl, invert=True)
    if plane is None:
        raise SegmentationError("no_plane", "no table surface was found around where you look")
    vox = np.asarray(down.points)
    height = vox @ plane[:3] + plane[3]
    above = vox[height > cfg.plane_distance_m]
    if len(above) < cfg.cluster_min_points:
        raise SegmentationError("gaze_on_table", "there is only the table where you look; look at the object")
    objs = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above))
    labels = np.asarray(objs.cluster_dbscan(eps=cfg.cluster_eps_m, min_points=cfg.cluster_min_points))
    sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, int)
    keep = labels >= 0
    keep[keep] = sizes[labels[keep]] >= cfg.min_cluster_voxels
    if not keep.any():
        raise SegmentationError("no_objects", "no object stands out from the table where you look")
    voted = vote_clusters(above[keep], labels[keep], fixations, cfg.association_deg)
    if voted.size == 0:
        raise SegmentationError("gaze_on_table", "your gaze is on the table, not on an object; look at the object")
    votes = np.bincount(voted, minlength=labels.max() + 1)
    sizes_all = np.bincount(labels[labels >= 0], minlength=len(votes))
    best = int(max(range(len(votes)), key=lambda k: (votes[k], sizes_all[k])))  # most votes, then largest
    cluster = above[labels == best]
    # full-resolution points of the cluster: cropped points near its voxels, above the plane
    full_h = crop @ plane[:3] + plane[3]
    cand = crop[full_h > cfg.plane_distance_m]
    d, _ = cKDTree(cluster).query(cand, distance_upper_bound=cfg.voxel_m * 1.5)
    obj = cand[np.isfinite(d)]
    if len(obj) < len(cluster):
        obj = cluster
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    c_xy = (lo + hi) / 2
    # objects rest on the support plane: the box reaches down to it (the bottom rim is hidden
    # in the plane's inlier band)
    table_z = float(-(plane[0] * c_xy[0] + plane[1] * c_xy[1] + plane[3]) / plane[2])
    lo = lo.copy()
    lo[2] = min(lo[2], table_z)
    obb_c, obb_e, yaw = _yaw_box(obj, lo[2], hi[2])
    box2d = None
    if T_base_cam is not None and intrinsics is not None:
        uv, z = project(transform_points(invert(T_base_cam), obj), intrinsics)
        uv = uv[z > 0]
        if len(uv):
            box2d = clip_box((uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()),
                             intrinsics.width, intrinsics.height)
    return ObjectEstimate(obj, lo, hi, obb_c, obb_e, yaw, box2d, votes=int(votes[best]), table_z=table_z)


def vote_clusters(points: np.ndarray, labels: np.ndarray, fixations, max_angle_deg: float) -> np.ndarray:
    """For each fixation, the label of the cluster whose nearest point is closest in angle to the
    ray (if within ``max_angle_deg``). Returns the voted labels (one per voting fixation)."""
    out = []
    cos_thr = np.cos(np.radians(max_angle_deg))
    for f in fixations:
        v = points - f.origin
        cosang = (v @ f.direction) / np.linalg.norm(v, axis=1)
        i = int(np.argmax(cosang))
        if cosang[i] >= cos_thr:
            out.append(labels[i])
    return np.asarray(out, int)


def _yaw_box(points: np.ndarray, z0: float, z1: float):
    """Gravity-aligned oriented box: the minimum-area rectangle of the footprint (OpenCV)."""
    import cv2
    (cx, cy), (w, l), ang = cv2.minAreaRect(points[:, :2].astype(np.float32))
    return np.array([cx, cy, (z0 + z1) / 2]), np.array([w, l, z1 - z0]), float(np.radians(ang))
