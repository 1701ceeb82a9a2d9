"""The object carved from all its wrist views (gazeteach/multiview.py), on synthetic views with
known cameras: a box on a table at z = 0, its depth rendered exactly by ray casting."""

import dataclasses

import numpy as np
import pytest

from gazeteach.config import SessionConfig
from gazeteach.geometry import Intrinsics, aabb_iou, look_at
from gazeteach.multiview import carve

K = Intrinsics.from_fov(160, 120, 45.0)
CFG = SessionConfig().label.multiview


def render_depth(T_base_cam, lo, hi, dark=False):
    """Depth (m along the optical axis) of the table z = 0 and the box [lo, hi]; ``dark``: the box
    returns no depth (0), as a black object does to a D435."""
    rows, cols = np.mgrid[0 : K.height, 0 : K.width]
    d_cam = np.stack([(cols + 0.5 - K.cx) / K.fx, (rows + 0.5 - K.cy) / K.fy, np.ones(cols.shape)], -1)
    d = d_cam @ T_base_cam[:3, :3].T  # base-frame ray per unit of optical depth
    o = T_base_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t1, t2 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (t_near <= t_far) & (t_far > 0)
    depth = np.where(hit & (t_near < t_table), 0.0 if dark else t_near, t_table)
    return np.where(np.isfinite(depth), depth, 0.0)


def ring(lo, hi, n=16, elevations=(45.0, 70.0), distance=0.35, moved_after=None, shift=(0.0, 0.0), dark=False):
    """Views of the box from a ring around it; after ``moved_after`` views the box is shifted."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = (lo + hi) / 2
    views = []
    for e in elevations:
        for k in range(n):
            a = 2 * np.pi * k / n
            eye = c + distance * np.array([np.cos(a) * np.cos(np.radians(e)), np.sin(a) * np.cos(np.radians(e)), 0])
            eye[2] = distance * np.sin(np.radians(e))
            T = look_at(eye, c)
            off = np.r_[shift, 0.0] if moved_after is not None and len(views) >= moved_after else 0.0
            views.append((render_depth(T, lo + off, hi + off, dark), T, K))
    return views


KNIFE = (np.array([0.50, -0.10, 0.0]), np.array([0.52, 0.10, 0.02]))  # 2 x 20 x 2 cm: flat and thin


def loose(lo, hi, k=1.5):
    """A gaze-like prior: the box grown about its centre (the gaze box is about 1.5 x the object)."""
    c, h = (lo + hi) / 2, (hi - lo) / 2 * k
    return c - h, np.r_[c[:2] + h[:2], hi[2] + 0.02]


def test_a_thin_flat_box_is_carved_within_5_mm_on_every_side():
    lo, hi = KNIFE
    hull = carve(ring(lo, hi), *loose(lo, hi), 0.0, CFG)
    assert hull.fallback is None, hull.fallback
    assert np.abs(hull.lo - lo).max() <= 0.005 and np.abs(hull.hi - hi).max() <= 0.005, (hull.lo, hull.hi)
    assert hull.lo[2] == 0.0  # down to the table, never into it
    assert hull.info["views_used"] == 32 and hull.info["agreement"] > 0.9, hull.info


def test_a_black_object_without_depth_is_boxed_by_its_silhouettes():
    lo, hi = np.array([0.45, 0.0, 0.0]), np.array([0.53, 0.06, 0.05])
    hull = carve(ring(lo, hi, dark=True), *loose(lo, hi), 0.0, CFG)
    assert hull.fallback is None, hull.fallback
    assert hull.info["agreement"] is None  # no depth on the object: nothing to agree on
    assert aabb_iou(hull.lo, hull.hi, lo, hi) >= 0.6


def test_an_object_that_moves_between_views_falls_back():
    lo, hi = np.array([0.45, 0.0, 0.0]), np.array([0.53, 0.06, 0.05])
    prior = (lo - [0.06, 0.06, 0.0], hi + [0.06, 0.06, 0.02])
    hull = carve(ring(lo, hi, moved_after=16, shift=(0.04, 0.0)), *prior, 0.0, CFG)
    assert hull.fallback is not None and "moved" in hull.fallback
    assert len(hull.points) == 0 and len(hull.label_points()) == 0


@pytest.mark.parametrize(
    "views, why",
    [
        (lambda lo, hi: ring(lo, hi)[:4], "4 wrist views see the object's box; at least 5"),
        # the wrist too close: nothing returns depth, no view carves
        (lambda lo, hi: [(np.zeros((K.height, K.width)), T, K) for _, T, _ in ring(lo, hi)], "0 wrist views"),
        # the box out of every view
        (lambda lo, hi: [(d, look_at(T[:3, 3], T[:3, 3] + [0, 0, 1.0]), K) for d, T, _ in ring(lo, hi)], "0 wrist"),
    ],
)
def test_too_few_views_fall_back_and_say_why(views, why):
    lo, hi = KNIFE
    hull = carve(views(lo, hi), *loose(lo, hi), 0.0, CFG)
    assert hull.fallback is not None and why in hull.fallback


def _label_ious(hull, views, lo, hi):
    """Each view's IoU of the hull's label with the true box's projection."""
    from gazeteach.geometry import box_corners, box_iou, invert, project, transform_points
    from gazeteach.labels import projection_roi

    out = []
    for depth, T, _ in views:
        box, _ = projection_roi(hull.label_points(), T, K, depth, 20, 0.2)
        uv, _ = project(transform_points(invert(T), box_corners(lo, hi)), K)
        lo_px, hi_px = np.clip(uv.min(0), 0, [K.width, K.height]), np.clip(uv.max(0), 0, [K.width, K.height])
        out.append(box_iou(box, (*lo_px, *hi_px)))
    return np.array(out)


def test_the_label_points_project_to_the_object_in_every_view():
    lo, hi = KNIFE
    views = ring(lo, hi)
    hull = carve(views, *loose(lo, hi), 0.0, CFG)
    ious = _label_ious(hull, views, lo, hi)
    assert min(ious) >= 0.75 and np.median(ious) >= 0.85, (min(ious), np.median(ious))


def test_a_small_object_gets_a_tight_label_from_the_voxel_centres():
    # a 4 cm cube (a table-tennis ball's size): the voxels' corners would widen each side of its label
    # by half a voxel on top of the depth margin (median IoU 0.86 measured); their centres do not
    lo, hi = np.array([0.48, -0.02, 0.0]), np.array([0.52, 0.02, 0.04])
    views = ring(lo, hi)
    hull = carve(views, *loose(lo, hi), 0.0, CFG)
    assert hull.fallback is None, hull.fallback
    ious = _label_ious(hull, views, lo, hi)
    assert np.median(ious) >= 0.9 and ious.min() >= 0.85, (np.median(ious), ious.min())


def test_an_upright_object_taller_than_its_gaze_box_is_carved_up_to_its_top():
    # a 9 cm-tall upright shuttlecock's gaze box ends at 5.5 cm, where the gaze landed on its front
    lo, hi = np.array([0.48, -0.02, 0.0]), np.array([0.52, 0.02, 0.09])
    views = ring(lo, hi)
    prior_lo, prior_hi = loose(lo, hi)
    prior_hi[2] = 0.055
    hull = carve(views, prior_lo, prior_hi, 0.0, CFG)
    assert hull.fallback is None, hull.fallback
    assert hull.info["top_raised_m"] > 0.0
    assert np.abs(hull.lo - lo).max() <= 0.005 and np.abs(hull.hi - hi).max() <= 0.005, (hull.lo, hull.hi)
    # never raised: the grid's top cuts the object, and what the views see above it disagrees
    cut = carve(views, prior_lo, prior_hi, 0.0, dataclasses.replace(CFG, max_rise_m=0.0))
    assert cut.fallback is not None and "disagree" in cut.fallback, cut.info


def _object_dir(tmp_path, views, lo, hi, prior):
    """An object directory as Record writes it (frames, poses, camera_info.json, object.json)."""
    import os

    from gazeteach.storage import atomic_write_bytes, atomic_write_json, depth_to_mm, encode_png

    d = tmp_path / "mug" / "mug00"
    for sub in ("rgb", "depth", "pose", "roi"):
        os.makedirs(d / sub, exist_ok=True)
    atomic_write_json(str(d / "camera_info.json"), K.to_dict())
    for i, (depth, T, _) in enumerate(views):
        atomic_write_bytes(str(d / "rgb" / f"{i:04d}.png"), encode_png(np.full((K.height, K.width, 3), 128, np.uint8)))
        atomic_write_bytes(str(d / "depth" / f"{i:04d}.png"), encode_png(depth_to_mm(depth)))
        atomic_write_json(str(d / "pose" / f"{i:04d}.json"), {"T_base_cam": T.tolist()})
    cloud = np.random.default_rng(0).uniform(lo, hi, size=(200, 3))  # the segmented cloud (source cloud)
    np.save(d / "cloud.npy", cloud.astype(np.float32))
    meta = {"class": "mug", "status": "complete", "source": "cloud"}
    meta |= {"aabb_min": [float(x) for x in prior[0]], "aabb_max": [float(x) for x in prior[1]]}
    atomic_write_json(str(d / "object.json"), meta)
    return str(d)


def test_label_refine_multiview_labels_every_frame_by_the_one_shape_and_falls_back_when_it_cannot(tmp_path):
    from gazeteach.dataset import hull_object, label_object_dir, load_object
    from gazeteach.geometry import box_corners, box_iou, invert, project, transform_points
    from gazeteach.storage import read_json

    lo, hi = np.array([0.45, 0.0, 0.0]), np.array([0.53, 0.06, 0.05])
    views = ring(lo, hi, n=8)
    d = _object_dir(tmp_path, views, lo, hi, loose(lo, hi))
    cfg = SessionConfig().label
    assert hull_object(d, cfg) is None  # label.refine none: the seed's per-frame labels
    cfg.refine = "multiview"
    hull = hull_object(d, cfg)
    assert hull["ok"] and hull["views_used"] == 16 and read_json(f"{d}/object.json")["hull"] == hull
    obj = load_object(d)
    assert len(obj["hull_points"]) > 0
    r = label_object_dir(d, [obj], cfg)
    assert r["labelled"] == r["frames"] == 16
    for i, (_, T, _) in enumerate(views):
        (lab,) = read_json(f"{d}/roi/{i:04d}.json")["labels"]
        uv, _ = project(transform_points(invert(T), box_corners(lo, hi)), K)
        assert lab["method"] == "multiview" and box_iou(lab["box"], (*uv.min(0), *uv.max(0))) > 0.8
    # four views only: the per-frame labels stand, and object.json says why
    d2 = _object_dir(tmp_path / "few", views[:4], lo, hi, loose(lo, hi))
    hull = hull_object(d2, cfg)
    assert not hull["ok"] and "at least 5" in hull["why"]
    obj2 = load_object(d2)
    assert "hull_points" not in obj2
    label_object_dir(d2, [obj2], cfg)
    assert read_json(f"{d2}/roi/0000.json")["labels"][0]["method"] == "projection"


def test_a_multiview_label_is_never_reused_as_a_saliency_one(tmp_path):
    """A frame's file written with label.refine multiview holds the hull's labels: relabelled without
    the one shape, they must be made again, not taken for GA-GBVS's (dataset._reusable)."""
    from gazeteach.dataset import _reusable
    from gazeteach.storage import atomic_write_json

    p = str(tmp_path / "0000.json")
    labels = [
        {"object": "mug/mug00", "box": [1, 2, 3, 4], "method": "multiview"},
        {"object": "cup/cup00", "box": [5, 6, 7, 8], "method": "ga-gbvs"},
        {"object": "box/box00", "box": [0, 0, 9, 9], "method": "projection", "fallback": "no gaze point in view"},
    ]
    atomic_write_json(p, {"method": "ga-gbvs", "labels": labels})
    assert set(_reusable(p, "ga-gbvs")) == {("cup/cup00", "ga-gbvs"), ("box/box00", "ga-gbvs")}


def _true_box(lo, hi, T):
    from gazeteach.geometry import box_corners, invert, project, transform_points

    uv, _ = project(transform_points(invert(T), box_corners(lo, hi)), K)
    return [*np.clip(uv.min(0), 0, [K.width, K.height]), *np.clip(uv.max(0), 0, [K.width, K.height])]


SHUTTLECOCK = (np.array([0.47, 0.02, 0.0]), np.array([0.53, 0.08, 0.08]))  # 6 x 6 x 8 cm, its depth unusable


def _saliency_like(lo, hi, views, bad_every=5):
    """Each view's 2D box as GA-GBVS gives it: the object's own box, but every ``bad_every``-th view's
    blob is only the object's top half (the cork, not the skirt) or spreads a third wider."""
    out = []
    for k, (_, T, _) in enumerate(views):
        x0, y0, x1, y1 = _true_box(lo, hi, T)
        if k % bad_every == 1:
            y1 = (y0 + y1) / 2
        elif k % bad_every == 3:
            w = (x1 - x0) / 6
            x0, x1 = x0 - w, x1 + w
        out.append(([x0, y0, x1, y1], T, K))
    return out


def test_one_shape_from_the_frames_boxes_outvotes_the_bad_ones_and_labels_every_view():
    from gazeteach.geometry import box_iou
    from gazeteach.labels import projection_roi
    from gazeteach.multiview import carve_boxes

    lo, hi = SHUTTLECOCK
    views = ring(lo, hi)
    boxes = _saliency_like(lo, hi, views)
    hull = carve_boxes(boxes, *loose(lo, hi), 0.0, CFG)
    assert hull.fallback is None, hull.fallback
    assert hull.lo[2] == 0.0 and aabb_iou(hull.lo, hull.hi, lo, hi) >= 0.9, (hull.lo, hull.hi)
    assert hull.info["from"] == "boxes" and hull.info["box_agreement"] >= 0.7, hull.info  # 1 in 5 only half
    ious = [box_iou(projection_roi(hull.label_points(), T, K, None, 1)[0], _true_box(lo, hi, T)) for _, T, _ in views]
    bad = [box_iou(b, _true_box(lo, hi, T)) for b, T, _ in boxes]
    assert np.median(ious) >= 0.95 and min(ious) > 0.9 > np.mean(bad), (np.median(ious), min(ious), np.mean(bad))


def test_the_boxes_of_an_object_that_moved_disagree_and_the_per_frame_labels_stand():
    from gazeteach.multiview import carve_boxes

    lo, hi = SHUTTLECOCK
    views = ring(lo, hi)
    moved = np.array([0.05, 0.0, 0.0])  # after half the views, 5 cm along x
    boxes = [
        (_true_box(lo + (moved if k >= 16 else 0), hi + (moved if k >= 16 else 0), T), T, K)
        for k, (_, T, _) in enumerate(views)
    ]
    prior = (lo - [0.03, 0.03, 0.0], hi + [0.08, 0.03, 0.02])
    hull = carve_boxes(boxes, *prior, 0.0, CFG)
    assert hull.fallback is not None and "moved" in hull.fallback, hull.info
    assert len(hull.label_points()) == 0
    few = carve_boxes(boxes[:4], *prior, 0.0, CFG)
    assert few.fallback is not None and "at least 5" in few.fallback


def test_where_the_carving_was_refused_the_saliency_boxes_far_from_the_fitted_box_get_its_projection(tmp_path):
    from gazeteach.dataset import consistent_boxes
    from gazeteach.geometry import box_iou
    from gazeteach.storage import atomic_write_json, read_json

    lo, hi = SHUTTLECOCK
    views = ring(lo, hi, n=8)
    d = _object_dir(tmp_path, views, lo, hi, loose(lo, hi))
    meta = read_json(f"{d}/object.json")
    meta["hull"] = {"ok": False, "why": "the views disagree: a median 0.70 ...", "table_z": 0.0}  # carve's refusal
    atomic_write_json(f"{d}/object.json", meta)
    boxes = []
    for i, (_, T, _) in enumerate(views):  # Label's per-frame GA-GBVS boxes: every fifth one a blob off the object
        x0, y0, x1, y1 = _true_box(lo, hi, T)
        w = x1 - x0
        boxes.append([x1, y0, x1 + w, y1] if i % 5 == 2 else [x0 - 1, y0, x1 + 1, y1])
        lab = {"object": "mug/mug00", "own": True, "box": boxes[-1], "method": "ga-gbvs"}
        atomic_write_json(f"{d}/roi/{i:04d}.json", {"method": "ga-gbvs", "labels": [lab]})
    cfg = SessionConfig().label
    cfg.refine, cfg.method = "multiview", "ga-gbvs"
    cfg.multiview.boxes = False
    assert consistent_boxes(d, cfg) is None  # off: the per-frame labels stand
    cfg.multiview.boxes = True
    out = consistent_boxes(d, cfg)
    assert out["ok"] and out["frames"] == 16 and out["replaced"] == 3, out  # frames 2, 7 and 12
    assert read_json(f"{d}/object.json")["hull"]["boxes"] == out and consistent_boxes(d, cfg) is None  # once
    # killed before object.json said so: a resumed Label fits again from the saliency boxes, to the same frames
    rois = [read_json(f"{d}/roi/{i:04d}.json") for i in range(len(views))]
    meta = read_json(f"{d}/object.json")
    del meta["hull"]["boxes"]
    atomic_write_json(f"{d}/object.json", meta)
    again = consistent_boxes(d, cfg)
    assert again["replaced"] == 3 and [read_json(f"{d}/roi/{i:04d}.json") for i in range(len(views))] == rois
    for i, (_, T, _) in enumerate(views):
        (lab,) = read_json(f"{d}/roi/{i:04d}.json")["labels"]
        truth = _true_box(lo, hi, T)
        if i % 5 == 2:  # the blob beside the object: replaced by the fitted box's projection
            assert lab["replaced_by_fit"] and lab["saliency_box"] == boxes[i] and box_iou(lab["box"], truth) > 0.85
        else:  # the frames that agree keep their own label
            assert "replaced_by_fit" not in lab and lab["box"] == boxes[i]
