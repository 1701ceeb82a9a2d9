"""Gaze-distilled location proposals (IROS'20, seed-pipeline.md §1.4-§1.7).

Class-agnostic boxes come from selective search (OpenCV contrib's ximgproc, "quality" mode as in
the seed [L2366]); distillation keeps, in their original order, only the boxes that contain the
gaze point, bounds inclusive [L2229, SYN L920]. The metrics are the seed's (§1.7): position
index, IoU >= 0.7 as "sufficient" [L2384-L2385], precision = share of sufficient boxes.
"""

from __future__ import annotations

import numpy as np

from ..failures import Reason, TeachingError
from ..geometry import box_iou

SUFFICIENT_IOU = 0.7  # seed [L2384-L2385]: 0.5 is loose, 0.9 strict


class ProposalError(TeachingError):
    """No proposal to show (``reason``: a ``Reason`` member)."""


def selective_search(image_rgb: np.ndarray, mode: str = "quality", threads: int = 0) -> np.ndarray:
    """Boxes (N, 4) as (x0, y0, x1, y1) in pixel coordinates, in selective search's hierarchical
    output order (the seed's "position index" is the 1-based row). ``mode``: quality (the seed's,
    ~1600 boxes and ~5 s on a 640x480 sim image on this 2-core CPU) or fast (~500 boxes, ~1.5 s)."""
    import cv2

    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or min(img.shape[:2]) < 8:
        raise ProposalError(
            Reason.BAD_IMAGE, f"selective search needs an 8-bit RGB image, got shape {img.shape} {img.dtype}"
        )
    if not hasattr(cv2, "ximgproc"):
        raise ProposalError(
            Reason.NO_XIMGPROC,
            "OpenCV's contrib modules are missing (cv2.ximgproc); install "
            "opencv-contrib-python-headless instead of opencv-python-headless",
        )
    if threads:
        cv2.setNumThreads(int(threads))
    ss = cv2.ximgproc.segmentation.createSelectiveSearchSegmentation()
    ss.setBaseImage(np.ascontiguousarray(img[:, :, ::-1]))
    if mode == "quality":
        ss.switchToSelectiveSearchQuality()
    elif mode == "fast":
        ss.switchToSelectiveSearchFast()
    else:
        raise ValueError(f"selective search mode must be 'quality' or 'fast', not {mode!r}")
    r = np.asarray(ss.process(), float).reshape(-1, 4)
    return np.stack([r[:, 0], r[:, 1], r[:, 0] + r[:, 2], r[:, 1] + r[:, 3]], 1)


def dedup(boxes: np.ndarray, iou: float) -> np.ndarray:
    """Drop near-duplicates, keeping the earliest of each group: the order of what is kept is
    unchanged. Selective search's quality mode merges regions under 8 strategies and colour
    spaces, so one region comes back many times, a pixel apart (our choice; the seed says nothing
    of duplicates, §1.4). ``torchvision.ops.nms`` with the earlier box scoring higher; ``iou``
    >= 1 keeps everything."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    if iou >= 1.0 or len(b) < 2:
        return b
    import torch
    from torchvision.ops import nms

    keep = nms(torch.as_tensor(b, dtype=torch.float64), -torch.arange(len(b), dtype=torch.float64), float(iou))
    return b[np.sort(keep.numpy())]


def distil(boxes: np.ndarray, gaze_xy) -> np.ndarray:
    """Indices (into ``boxes``, ascending: order preserved) of the boxes holding the gaze point,
    bounds inclusive (IROS'20 [L2229]). A non-finite gaze point keeps nothing."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    g = np.asarray(gaze_xy, float).reshape(2)
    if not np.all(np.isfinite(g)):
        return np.zeros(0, int)
    x, y = g
    keep = (b[:, 0] <= x) & (x <= b[:, 2]) & (b[:, 1] <= y) & (y <= b[:, 3])
    return np.flatnonzero(keep)


def distil_segment(boxes: np.ndarray, p0, p1) -> np.ndarray:
    """Indices (ascending: order preserved) of the boxes the segment ``p0``-``p1`` (pixels) passes
    through, bounds inclusive: ``distil`` for a gaze known only up to a stretch of its ray
    (``markers.gaze_ray_segment``). With ``p0 == p1`` it is ``distil``. Liang-Barsky clipping,
    by hand: a dozen lines of numpy over every box at once (no library we use clips a segment
    against many boxes)."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    a, e = np.asarray(p0, float).reshape(2), np.asarray(p1, float).reshape(2)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(e))):
        return np.zeros(0, int)
    lo, hi = np.zeros(len(b)), np.ones(len(b))
    ok = np.ones(len(b), bool)
    for k in range(2):
        d = e[k] - a[k]
        if abs(d) < 1e-12:
            ok &= (b[:, k] <= a[k]) & (a[k] <= b[:, k + 2])
            continue
        t0, t1 = (b[:, k] - a[k]) / d, (b[:, k + 2] - a[k]) / d
        lo, hi = np.maximum(lo, np.minimum(t0, t1)), np.minimum(hi, np.maximum(t0, t1))
    return np.flatnonzero(ok & (lo <= hi))


def gaze_point(pixels, weights=None) -> np.ndarray:
    """One gaze point from the mapped fixation pixels: their (weighted) coordinate-wise median.
    The seed distils with one gaze point and leaves combining several open (§1.5); the median
    ignores a stray glance that the mean would follow (our choice). NaN when none is finite."""
    p = np.asarray(pixels, float).reshape(-1, 2)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, float).reshape(-1)
    ok = np.all(np.isfinite(p), axis=1) & np.isfinite(w) & (w > 0)
    if not ok.any():
        return np.full(2, np.nan)
    p, w = p[ok], w[ok]
    out = []
    for k in range(2):
        o = np.argsort(p[:, k])
        c = np.cumsum(w[o])
        out.append(p[o[np.searchsorted(c, c[-1] / 2.0)], k])
    return np.array(out)


def proposal_metrics(
    boxes: np.ndarray, kept: np.ndarray, truth, first_k: int = 3, sufficient: float = SUFFICIENT_IOU
) -> dict:
    """The seed's per-item figures (§1.7/§1.8) for one gaze point: indices are 1-based."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    iou = np.array([box_iou(tuple(x), truth) for x in b]) if len(b) else np.zeros(0)
    kept = np.asarray(kept, int)
    ik = iou[kept]
    n_suff_full = int((iou >= sufficient).sum())
    n_suff_dist = int((ik >= sufficient).sum())
    best = int(np.argmax(iou)) if len(iou) else -1
    best_k = int(np.argmax(ik)) if len(ik) else -1
    first_suff = np.flatnonzero(ik >= sufficient)
    p_full = n_suff_full / len(b) if len(b) else 0.0
    p_dist = n_suff_dist / len(kept) if len(kept) else 0.0
    return {
        "proposals_before": int(len(b)),
        "proposals_after": int(len(kept)),
        "best_index_before": best + 1,  # of the best box in the full set
        "best_iou": float(iou[best]) if best >= 0 else 0.0,
        # of the best distilled box in the distilled list: the full set's best when it holds the gaze
        "best_index_after": best_k + 1,
        "best_iou_after": float(ik[best_k]) if best_k >= 0 else 0.0,
        "first_sufficient_after": int(first_suff[0]) + 1 if len(first_suff) else 0,
        "best_of_k_iou": float(ik[:first_k].max()) if len(ik) else 0.0,
        "precision_before": p_full,
        "precision_after": p_dist,
        "recall_after": n_suff_dist / n_suff_full if n_suff_full else float("nan"),
    }


def lift_box_to_table(box2d, T_base_cam: np.ndarray, K, table_z: float = 0.0):
    """A 3D box (aabb_min, aabb_max, base_link) for a 2D box of an object standing on the table,
    from one RGB camera whose pose is known: the box's bottom edge meets the table (the near
    bottom of the object), its width there gives the footprint (taken square), and its top edge
    meets the vertical plane through the far side. Our choice for robots without depth (the seed's
    2D system stopped at the image box); None when the box's bottom does not look down at the table."""
    x0, y0, x1, y1 = map(float, box2d)
    R, o = T_base_cam[:3, :3], T_base_cam[:3, 3]

    def ray(u, v):
        d = R @ np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
        return d / np.linalg.norm(d)

    def on_table(u, v):
        d = ray(u, v)
        if d[2] >= -1e-6:
            return None
        s = (table_z - o[2]) / d[2]
        return o + s * d if s > 0 else None

    pl, pr, pc = on_table(x0, y1), on_table(x1, y1), on_table((x0 + x1) / 2, y1)
    if pl is None or pr is None or pc is None:
        return None
    width = float(np.linalg.norm(pr[:2] - pl[:2]))
    away = pc[:2] - o[:2]
    away /= max(np.linalg.norm(away), 1e-9)
    centre = pc[:2] + away * width / 2
    far = np.append(pc[:2] + away * width, table_z)
    # top edge: the ray through the top centre meets the vertical plane through the far side
    d = ray((x0 + x1) / 2, y0)
    n = np.append(away, 0.0)
    den = d @ n
    height = width
    if abs(den) > 1e-6:
        s = ((far - o) @ n) / den
        if s > 0:
            height = float(np.clip((o + s * d)[2] - table_z, 0.01, 1.0))
    lo = np.array([centre[0] - width / 2, centre[1] - width / 2, table_z])
    hi = np.array([centre[0] + width / 2, centre[1] + width / 2, table_z + height])
    return lo, hi


def lifted_size(box2d, T_base_cam: np.ndarray, K, table_z: float = 0.0) -> float:
    """The larger of the footprint width and the height (m) of a 2D box lifted onto the table
    (``lift_box_to_table``); inf when it cannot be lifted (its bottom does not look down at the table)."""
    lifted = lift_box_to_table(box2d, T_base_cam, K, table_z)
    if lifted is None:
        return float("inf")
    e = lifted[1] - lifted[0]
    return float(max(e[0], e[2]))


def plausible(
    boxes: np.ndarray, kept: np.ndarray, T_base_cam: np.ndarray, K, table_z: float, max_object_m: float
) -> np.ndarray:
    """Of the distilled indices ``kept``, those (order preserved) whose box, lifted onto the table,
    is no larger than ``max_object_m``: a box holding the gaze that spans a table top, a row of
    objects or the robot is not one object the arm can circle. Our addition to the seed's
    distillation (IROS'20 kept every box holding the gaze); ``max_object_m`` <= 0 keeps them all
    but those that cannot be lifted at all."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    kept = np.asarray(kept, int)
    limit = float(max_object_m) if max_object_m and max_object_m > 0 else float("inf")
    ok = [i for i in kept if lifted_size(b[i], T_base_cam, K, table_z) <= limit]
    return np.asarray(ok, int)


def box_face_points(lo, hi, samples: int = 8) -> np.ndarray:
    """Points on the six faces of the box (lo, hi), ``samples`` x ``samples`` per face: the
    ``points`` of an estimate that has a box and no surface, so that arc planning and projection
    labels work on it as on a segmented cloud."""
    s = np.linspace(0.0, 1.0, samples)
    a, b = np.meshgrid(s, s)
    a, b = a.ravel(), b.ravel()
    faces = []
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        for side in (0.0, 1.0):
            f = np.zeros((len(a), 3))
            f[:, axis], f[:, u], f[:, v] = side, a, b
            faces.append(f)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + np.concatenate(faces) * (hi - lo)


def estimate_from_box(box2d, T_base_cam: np.ndarray, K, table_z: float = 0.0, samples: int = 8):
    """An ObjectEstimate for a 2D box on an RGB-only robot: the box lifted onto the table
    (``lift_box_to_table``); its ``points`` sample the lifted box's faces so the later phases
    (arc planning, projection labels) work as they do on a segmented cloud. None when the box
    cannot be lifted."""
    from ..types import ObjectEstimate

    lifted = lift_box_to_table(box2d, T_base_cam, K, table_z)
    if lifted is None:
        return None
    lo, hi = lifted
    return ObjectEstimate(
        box_face_points(lo, hi, samples),
        lo,
        hi,
        (lo + hi) / 2,
        hi - lo,
        0.0,
        tuple(float(x) for x in box2d),
        table_z=float(table_z),
        source="proposals",
    )


def gaze_proposals(
    frame, view, fixations, T_base_headset: np.ndarray, cfg, board: dict | None = None, exclude=(), check=None
) -> dict:
    """IROS'20 end to end on one body-camera RGB image: the fixations' directions as the headset
    scene camera's pixels, mapped into the body image by the table markers, one gaze point,
    selective search distilled by it (or by the gaze ray's stretch over the table,
    ``cfg.proposal.gaze_top_m``: ``distil_segment``), the boxes too large for one table-top object dropped
    (``plausible``), the first ``cfg.proposal.choices`` lifted to estimates. ``cfg``:
    SegmentConfig. ``exclude``: 2D boxes the person rejected; a proposal overlapping one by
    ``cfg.reject_iou2d`` (IoU) is not offered again. ``check``: called between stages (a cancelled
    job raises from it). Raises MappingError / ProposalError with a reason."""
    check = check or (lambda: None)
    from .markers import MappingError, detect_markers, gaze_pixels, gaze_ray_segment, plane_homography

    if not fixations:
        raise ProposalError(Reason.NO_GAZE_POINTS, "there are no fixations to map; look at the object")
    R = np.asarray(T_base_headset, float)[:3, :3]
    d_head = np.array([R.T @ f.direction for f in fixations]).reshape(-1, 3)
    w = np.array([max(f.n_samples, 1) for f in fixations], float)
    spx = gaze_pixels(d_head, view.T_headset_cam, view.intrinsics)
    if not np.isfinite(spx).all(axis=1).any():
        raise MappingError(
            Reason.GAZE_OUTSIDE_SCENE_CAMERA,
            "the gaze fell outside the headset camera's image; look at the object on the table",
        )
    board = board or {}
    height = cfg.proposal.map_height_m if board else 0.0
    seen_s, seen_b = detect_markers(view.rgb), detect_markers(frame.rgb)
    h = plane_homography(seen_s, seen_b, board, view.intrinsics, frame.intrinsics, height)
    bpx = h.map(spx)
    g = gaze_point(bpx, w)
    K = frame.intrinsics
    # the seed's one gaze point, or the stretch of the gaze ray over the table (proposal.gaze_top_m)
    seg = np.stack([g, g])
    if board and cfg.proposal.gaze_top_m > 0:
        seg = gaze_ray_segment(seen_s, seen_b, board, view.intrinsics, K, gaze_point(spx, w), cfg.proposal.gaze_top_m)
    image = np.array([[0.0, 0.0, K.width, K.height]])
    if not len(distil_segment(image, seg[0], seg[1])):
        raise MappingError(
            Reason.GAZE_OUTSIDE_IMAGE,
            f"the mapped gaze {np.round(seg, 1).tolist()} is outside "
            f"the robot camera's {K.width}x{K.height} image; look at an object the robot can see",
        )
    check()
    boxes = dedup(selective_search(frame.rgb, cfg.proposal.mode), cfg.proposal.dedup_iou)
    check()
    distilled = distil_segment(boxes, seg[0], seg[1])
    if not len(distilled):
        raise ProposalError(
            Reason.NO_PROPOSALS, f"none of the {len(boxes)} proposals holds the gaze; look at the object again"
        )
    table_z = float(np.mean([c[:, 2].mean() for c in board.values()])) if board else 0.0
    kept = plausible(boxes, distilled, frame.T_base_cam, K, table_z, cfg.proposal.max_object_m)
    if not len(kept):
        size = f" under {cfg.proposal.max_object_m:g} m" if cfg.proposal.max_object_m > 0 else ""
        raise ProposalError(
            Reason.NO_PROPOSALS,
            f"none of the {len(distilled)} boxes holding the gaze is an object standing "
            f"on the table{size}; look at the object again",
        )
    if len(exclude):
        n = len(kept)
        kept = np.array(
            [
                i
                for i in kept
                if all(box_iou(tuple(boxes[i]), tuple(r)) < cfg.reject_iou2d for r in exclude if r is not None)
            ],
            int,
        )
        if not len(kept):
            raise ProposalError(
                Reason.ALL_REJECTED,
                f"you rejected every box ({n}) I find where you look; look at the object you want to teach",
            )
    cands = [
        (int(i) + 1, estimate_from_box(boxes[i], frame.T_base_cam, K, table_z)) for i in kept[: cfg.proposal.choices]
    ]
    return {
        "candidates": [e for _, e in cands],
        "indices": [i for i, _ in cands],
        "gaze_px": g.tolist(),
        "gaze_segment_px": seg.tolist(),
        "proposals": int(len(boxes)),
        "distilled": int(len(distilled)),
        "plausible": int(len(kept)),
        "markers": h.marker_ids,
        "homography_rms_px": h.rms_px,
    }
