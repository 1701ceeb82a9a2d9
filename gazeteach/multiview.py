"""One object, one shape, every view: the object's 3D extent carved from all its wrist views
together, then projected into each frame as its label.

Each recorded wrist frame has a depth image and a camera pose in base_link. A voxel of the
object's prior box (the gaze box or the segmented box, grown by a margin, from just above the
table up) is free space when some view measures a surface behind it along its ray: the depth at
its pixel is more than ``depth_margin_m`` beyond it. What no view can see through stays: the
object, and whatever hides behind it. Pixels without a depth return (a black or chrome surface,
an edge) are unknown and carve nothing, so a dark object keeps the visual hull of where depth
did not return, its silhouette; a surface that returns depth is carved down to that surface.
Space carving in the sense of Kutulakos & Seitz (2000) with depth as the photo-consistency test.

Written by hand (project every voxel centre into every view, a few numpy lines): open3d's
``VoxelGrid.carve_depth_map`` keeps a voxel when any of its corners lies behind the surface and
has no margin for sensor noise, and it gives no per-view counts, which the checks below need.

The estimate is refused, and the per-frame labels stand, when fewer than ``min_views`` views
see the box, when nothing is left, or when the views disagree: the share of each view's depth
points over the table inside the prior box that lie in the carved box (an object moved during
the recording carves both of its places away, and its points then lie outside what is left).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .geometry import backproject, box_iou, invert, project, transform_points


@dataclass
class Hull:
    """The carved object: ``points`` the occupied voxels' centres (base_link; for a box fitted to the
    frames' boxes, points on its surface), ``lo``/``hi`` the box of the voxels down to the table, or
    ``fallback`` the reason there is none (then the arrays are empty)."""

    points: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    voxel_m: float
    table_z: float
    info: dict = field(default_factory=dict)
    fallback: str | None = None

    def label_points(self) -> np.ndarray:
        """Points whose projection is the object's label in a frame: ``points`` and the footprint of
        the lowest of them on the table (the voxels start just above it). For a carved hull these
        are the occupied voxels' centres, not their corners: a voxel stays when its centre is within
        ``depth_margin_m`` in front of a surface, so the outermost centres already lie about that
        margin less half a voxel outside it, and the corners would add half a voxel more. Seed 0's
        20 kept OMD sessions, label IoU: corners 0.888, centres 0.916 (measured offline; a 4 cm ball
        0.78 -> 0.87)."""
        if self.fallback or not len(self.points):
            return np.zeros((0, 3))
        foot = self.points[self.points[:, 2] <= self.points[:, 2].min() + self.voxel_m].copy()
        foot[:, 2] = self.table_z
        return np.concatenate([self.points, foot])


def _grid(lo: np.ndarray, hi: np.ndarray, voxel_m: float, max_voxels: int):
    """Voxel centres filling [lo, hi] (x slowest), the voxel grown until there are at most
    ``max_voxels``; and the grid's shape."""
    v = voxel_m
    while True:
        n = np.maximum(1, np.ceil((hi - lo) / v)).astype(int)
        if int(np.prod(n)) <= max_voxels:
            break
        v *= 1.25
    axes = [lo[k] + (np.arange(n[k]) + 0.5) * v for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), v, tuple(n)


def _largest_component(alive: np.ndarray, shape) -> np.ndarray:
    """The largest 6-connected set of occupied voxels: a neighbour's corner inside the prior box,
    apart by a voxel of free space, is not the object."""
    from scipy import ndimage

    labels, n = ndimage.label(alive.reshape(shape))
    if n <= 1:
        return alive
    sizes = np.bincount(labels.ravel())[1:]
    return (labels == 1 + int(np.argmax(sizes))).ravel()


def _free_depth(depth: np.ndarray, px: int) -> np.ndarray:
    """The depth beyond which a ray is free, per pixel: the nearest valid depth within ``px`` pixels
    (a voxel covers a few pixels; an edge's far side must not carve the object's near side), 0
    where any pixel around has no return (unknown carves nothing)."""
    import cv2

    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.erode(d, k)  # min filter: 0 (unknown) wins, so unknown neighbourhoods never carve


def _lower_unseen_roof(alive: np.ndarray, seen: np.ndarray, shape):
    """Silhouettes alone bound a top from above only: seen from a ring at elevation e, the hull
    over a point of a box's footprint rises tan(e) x its distance to the outline above the true
    top (a roof). Where no view measured depth on a column's top voxel (a black object), that
    column is cut at the median height of all such columns' tops (our choice: a box's roof is
    cut near its true top plus half its rise; a round top loses a little). Returns the voxels
    kept and the share of columns cut this way."""
    a, sn = alive.reshape(shape), seen.reshape(shape)
    nz = shape[2]
    has = a.any(axis=2)
    if not has.any():
        return alive, 0.0
    top = nz - 1 - np.argmax(a[:, :, ::-1], axis=2)  # the highest occupied voxel of each column
    top_seen = np.take_along_axis(sn, top[:, :, None], axis=2)[:, :, 0]
    blind = has & ~top_seen
    if not blind.any():
        return alive, 0.0
    cap = int(np.median(top[blind]))
    a = a.copy()
    a[blind[:, :, None] & (np.arange(nz)[None, None, :] > cap)] = False
    return a.ravel(), round(float(blind.sum() / has.sum()), 3)


def _seen_top(views, lo, hi, table_z: float, cfg) -> float | None:
    """How high the views see something over the footprint of the box [lo, hi]: per view, the
    ``cfg.min_points``-th highest depth point over the table within the footprint and at most
    ``cfg.max_rise_m`` over the box (a few flying pixels, or the gripper, reach higher); then the
    ``cfg.min_views``-th highest of those, so that many views see the object that high. None when
    fewer views see anything there."""
    tops = []
    for depth, T_base_cam, K in views:
        pts, _ = backproject(np.asarray(depth, float), K)
        if not len(pts):
            continue
        z = transform_points(np.asarray(T_base_cam, float), pts)
        z = z[np.all((z[:, :2] >= lo[:2]) & (z[:, :2] <= hi[:2]), axis=1), 2]
        z = z[(z > table_z + cfg.above_table_m) & (z <= hi[2] + cfg.max_rise_m)]
        if len(z) >= cfg.min_points:
            tops.append(float(np.partition(z, len(z) - cfg.min_points)[len(z) - cfg.min_points]))
    return sorted(tops)[-cfg.min_views] if len(tops) >= cfg.min_views else None


def carve(views, prior_lo, prior_hi, table_z: float, cfg) -> Hull:
    """The object carved from ``views`` ((depth m, T_base_cam, Intrinsics) per wrist frame) inside
    its prior box [prior_lo, prior_hi] grown by ``cfg.margin_m``, from ``cfg.above_table_m`` over
    ``table_z`` up. The box's top is raised to what the views see over its footprint (``_seen_top``)
    plus the margin where that is higher: a gaze box's top is where the gaze points landed, on the
    object's front, and an upright shuttlecock or a ball stands above it. ``cfg``: a MultiviewConfig
    (gazeteach/config/label.py)."""
    t0 = time.perf_counter()
    lo = np.asarray(prior_lo, float) - cfg.margin_m
    hi = np.asarray(prior_hi, float) + cfg.margin_m
    lo[2] = table_z + cfg.above_table_m
    empty = np.zeros((0, 3))
    top = _seen_top(views, lo, hi, table_z, cfg)
    raised = 0.0 if top is None else float(np.clip(top + cfg.margin_m - hi[2], 0.0, cfg.max_rise_m))
    hi[2] += raised

    def refuse(why: str, info: dict) -> Hull:
        info["seconds"] = round(time.perf_counter() - t0, 3)
        return Hull(empty, empty[:0, 0], empty[:0, 0], cfg.voxel_m, table_z, info, fallback=why)

    info: dict = {"views": len(views), "top_raised_m": round(raised, 4)}
    if hi[2] <= lo[2]:
        return refuse("the prior box does not reach above the table", info)
    centres, v, shape = _grid(lo, hi, cfg.voxel_m, cfg.max_voxels)
    info.update(voxel_m=round(v, 4), voxels=len(centres))
    free = np.zeros(len(centres), np.int32)  # views that see each voxel in free space
    seen = np.zeros(len(centres), np.int32)
    used = 0
    for depth, T_base_cam, K in views:
        cam = transform_points(invert(np.asarray(T_base_cam, float)), centres)
        uv, z = project(cam, K)
        uv = np.where(np.isfinite(uv), uv, -1.0)  # behind the camera: no pixel
        col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (z > 1e-3) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
        if inside.mean() < cfg.min_in_view:  # the box is (mostly) out of this view, or the wrist too close
            continue
        d = _free_depth(np.asarray(depth, float), cfg.edge_px)[row[inside], col[inside]]
        idx = np.flatnonzero(inside)
        known = d > 0
        if not known.any():
            continue
        used += 1
        seen[idx[known]] += 1
        free[idx[known & (z[inside] < d - cfg.depth_margin_m)]] += 1
    info["views_used"] = used
    alive = free < cfg.min_free_views
    if used < cfg.min_views:
        return refuse(f"{used} wrist views see the object's box; at least {cfg.min_views} are needed", info)
    alive = _largest_component(alive, shape)
    alive, info["unseen_tops"] = _lower_unseen_roof(alive, seen > 0, shape)
    pts = centres[alive]
    if len(pts) < cfg.min_voxels:
        return refuse(f"the views carve the box empty ({len(pts)} voxels left): the object moved?", info)
    h = v / 2
    box_lo, box_hi = pts.min(0) - h, pts.max(0) + h
    box_lo[2] = table_z  # the object rests on the table: the box reaches down to it, never below
    agree = _agreement(views, box_lo, box_hi, table_z, cfg)
    info.update(
        voxels_left=int(alive.sum()),
        agreement=None if agree is None else round(agree, 3),
        extent_m=[round(float(x), 4) for x in box_hi - box_lo],
    )
    if agree is not None and agree < cfg.min_agreement:
        return refuse(
            f"the views disagree: a median {agree:.2f} of what each sees of the object lies in the carved box "
            f"(at least {cfg.min_agreement} expected): the object moved?",
            info,
        )
    info["seconds"] = round(time.perf_counter() - t0, 3)
    return Hull(pts, box_lo, box_hi, v, table_z, info)


def _agreement(views, box_lo, box_hi, table_z, cfg) -> float | None:
    """The median over the views of the share of their depth points near the carved box (within
    ``margin_m``, over the table) that lie in it (within ``depth_margin_m`` and a voxel): near 1 for
    an object that stayed; an object that moved was carved down to where its two places overlap,
    and what each view sees of it sticks out (None: no view measured any)."""
    shares = []
    g = cfg.depth_margin_m + cfg.voxel_m
    near_lo, near_hi = box_lo - cfg.margin_m, box_hi + cfg.margin_m
    for depth, T_base_cam, K in views:
        pts, _ = backproject(np.asarray(depth, float), K)
        if not len(pts):
            continue
        p = transform_points(np.asarray(T_base_cam, float), pts)
        p = p[np.all((p >= near_lo) & (p <= near_hi), axis=1) & (p[:, 2] > table_z + cfg.above_table_m)]
        if len(p) >= cfg.min_points:
            shares.append(float(np.mean(np.all((p >= box_lo - g) & (p <= box_hi + g), axis=1))))
    return float(np.median(shares)) if shares else None


def _box_corners(p: np.ndarray, table_z: float) -> np.ndarray:
    """The 8 corners (base_link) of the box p = (cx, cy, width, depth, height, yaw) on the table."""
    cx, cy, w, dp, h, yaw = p
    x, y = np.array([-w, w, w, -w]) / 2, np.array([-dp, -dp, dp, dp]) / 2
    c, s = np.cos(yaw), np.sin(yaw)
    ring = np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)
    return np.concatenate([np.c_[ring, np.full(4, table_z)], np.c_[ring, np.full(4, table_z + h)]])


def _boxes_of(corners: np.ndarray, cams) -> np.ndarray:
    """Each view's 2D box (x0, y0, x1, y1) of the corners, clipped to its image, as a label is."""
    out = []
    for R_t, t, K in cams:
        uv, _ = project(corners @ R_t.T + t, K)
        lo, hi = uv.min(0), uv.max(0)
        out.append([*np.clip(lo, 0, [K.width, K.height]), *np.clip(hi, 0, [K.width, K.height])])
    return np.array(out)


def carve_boxes(views, prior_lo, prior_hi, table_z: float, cfg) -> Hull:
    """One box fitted to the object's per-frame 2D labels, for an object whose depth cannot be
    carved (``carve`` refused: a shuttlecock's feathers return the table behind them): ``views``
    ((box x0 y0 x1 y1, T_base_cam, Intrinsics) per frame, the boxes GA-GBVS made each frame on its
    own). The box stands on the table, turned about the vertical (centre, width, depth, height,
    yaw), and its projection's 2D box is fitted to every view's box at once by robust least squares
    (scipy's ``least_squares``, soft-L1 loss with a scale of ``cfg.box_loss_scale`` of each box's
    diagonal), so the views whose salient blob took half the object, or some table, weigh little:
    the issue's "per-frame GA-GBVS labels made consistent by a robust 3D box fitted to all of them".
    Refused when fewer than ``cfg.min_views`` boxes are given, or when under ``cfg.box_agreement``
    of them overlap the fitted box's projection by IoU 0.5 (an object that moved)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    lo = np.asarray(prior_lo, float) - cfg.margin_m
    hi = np.asarray(prior_hi, float) + cfg.margin_m
    empty = np.zeros((0, 3))
    info: dict = {"views": len(views), "from": "boxes"}

    def refuse(why: str) -> Hull:
        info["seconds"] = round(time.perf_counter() - t0, 3)
        return Hull(empty, empty[:0, 0], empty[:0, 0], cfg.voxel_m, table_z, info, fallback=why)

    if len(views) < cfg.min_views:
        return refuse(f"{len(views)} frames have a box of their own; at least {cfg.min_views} are needed")
    if hi[2] <= table_z + cfg.above_table_m:
        return refuse("the prior box does not reach above the table")
    cams = []
    for _, T, K in views:
        T_cam = invert(np.asarray(T, float))
        cams.append((T_cam[:3, :3], T_cam[:3, 3], K))
    obs = np.array([np.asarray(b, float) for b, _, _ in views])
    scale = np.hypot(obs[:, 2] - obs[:, 0], obs[:, 3] - obs[:, 1]).clip(1.0)[:, None]

    def residuals(p):
        return ((_boxes_of(_box_corners(p, table_z), cams) - obs) / scale).ravel()

    size = hi - lo
    lower = [lo[0], lo[1], cfg.voxel_m, cfg.voxel_m, cfg.voxel_m, -np.pi / 2]
    upper = [hi[0], hi[1], size[0] + size[1], size[0] + size[1], hi[2] - table_z, np.pi / 2]
    best = None
    for yaw in (0.0, np.pi / 4):  # two starts: a box turned 45 degrees is a local minimum from 0
        p0 = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, size[0] / 2, size[1] / 2, (hi[2] - table_z) / 2, yaw]
        r = least_squares(
            residuals, np.clip(p0, lower, upper), bounds=(lower, upper), loss="soft_l1", f_scale=cfg.box_loss_scale
        )
        best = r if best is None or r.cost < best.cost else best
    p = best.x
    ious = [box_iou(a, b) for a, b in zip(_boxes_of(_box_corners(p, table_z), cams), obs)]
    agree = float(np.mean(np.array(ious) >= 0.5))
    info.update(
        box_agreement=round(agree, 3),
        box_iou_median=round(float(np.median(ious)), 3),
        extent_m=[round(float(x), 4) for x in p[2:5]],
        yaw_deg=round(float(np.degrees(p[5])), 1),
    )
    if agree < cfg.box_agreement:
        return refuse(
            f"the frames' boxes disagree with one box: {agree:.2f} of them overlap its projection by IoU 0.5 "
            f"(at least {cfg.box_agreement} expected): the object moved?"
        )
    # points on the box's surface, at most voxel_m apart along each axis (its corners and edges included),
    # so their projection is the fitted box's
    n = np.maximum(1, np.ceil(p[2:5] / cfg.voxel_m).astype(int))
    g = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, k + 1) for k in n], indexing="ij"), -1).reshape(-1, 3)
    local = g[np.any(np.abs(g) >= 0.5 - 1e-9, axis=1)] * p[2:5]
    c, s_ = np.cos(p[5]), np.sin(p[5])
    pts = np.c_[
        p[0] + c * local[:, 0] - s_ * local[:, 1],
        p[1] + s_ * local[:, 0] + c * local[:, 1],
        table_z + p[4] / 2 + local[:, 2],
    ]
    corners = _box_corners(p, table_z)
    info["seconds"] = round(time.perf_counter() - t0, 3)
    return Hull(pts, corners.min(0), corners.max(0), float(np.min(p[2:5] / n)), table_z, info)
