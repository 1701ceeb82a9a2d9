"""The Segment leaf on bad input (ticked alone, py_trees style) and gaze-to-box on known sim scenes."""

import time

import numpy as np
import pytest
from py_trees.common import Status

from behaviours.segment import Segment
from gazeteach.config import SessionConfig
from gazeteach.geometry import Intrinsics, look_at
from gazeteach.types import Fixation, RGBDFrame

from fakes import FakeBackend, leaf_blackboard, tick


def _table_frame(depth_fn=None):
    """A 640x480 body frame looking at a flat table 1 m below with a 10 cm box on it."""
    K = Intrinsics.from_fov(640, 480, 50.0)
    T = look_at([-0.12, 0.0, 1.0], [0.62, 0.0, 0.0])
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u + 0.5 - K.cx) / K.fx, (v + 0.5 - K.cy) / K.fy, np.ones_like(u, float)], -1)
    d_base = rays @ T[:3, :3].T
    t_table = -T[2, 3] / d_base[..., 2]  # ray meets z = 0
    # a 10 cm box standing at x = 0.55 (ray-box slab test)
    lo, hi = np.array([0.5, -0.05, 0.0]), np.array([0.6, 0.05, 0.1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - T[:3, 3]) / d_base, (hi - T[:3, 3]) / d_base
    t_near = np.minimum(t0, t1).max(axis=-1)
    t_far = np.maximum(t0, t1).min(axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    depth = np.where(hit, np.minimum(t_near, t_table), t_table).astype(np.float32)
    if depth_fn:
        depth = depth_fn(depth)
    rgb = np.full((480, 640, 3), 180, np.uint8)
    return RGBDFrame(rgb, depth, K, T, 0.0, "body_camera_optical")


def _fixations(points):
    eye = np.array([1.35, 0.0, 0.8])
    out = []
    for k, p in enumerate(points):
        p = None if p is None else np.asarray(p, float)
        d = (np.array([0.55, 0.0, 0.05]) if p is None else p) - eye
        out.append(Fixation(k * 0.3, k * 0.3 + 0.2, eye.copy(), d / np.linalg.norm(d), p, 10))
    return out


def _tick_segment(frame, fixes):
    backend = FakeBackend()
    bb = leaf_blackboard(backend, SessionConfig(), teach__gaze_frame=frame, teach__fixations=fixes)
    leaf = Segment("Segment")
    leaf.setup()
    status = Status.RUNNING
    t_end = time.monotonic() + 60
    while status == Status.RUNNING and time.monotonic() < t_end:
        tick(leaf)
        status = leaf.status
        time.sleep(0.01)
    failure = bb.get("/teach/failure") if bb.exists("/teach/failure") else None
    return status, failure, backend.teacher


@pytest.mark.parametrize(
    "name, depth_fn, points, reason",
    [
        ("nan cloud", lambda d: np.full_like(d, np.nan), [[0.55, 0.0, 0.05]] * 4, "empty_cloud"),
        ("no depth at all", lambda d: np.zeros_like(d), [[0.55, 0.0, 0.05]] * 4, "empty_cloud"),
        ("no fixation on the scene", None, [None] * 4, "no_gaze_points"),
        ("gaze on the bare table", None, [[0.85, 0.3, 0.0]] * 4, "gaze_on_table"),
        ("all fixations off the table", None, [[2.5, 1.5, -0.75]] * 4, "gaze_off_table"),
    ],
)
def test_segment_leaf_reports_bad_input_to_the_person(name, depth_fn, points, reason):
    status, failure, teacher = _tick_segment(_table_frame(depth_fn), _fixations(points))
    assert status == Status.FAILURE, name
    assert failure["reason"] == reason and failure["retryable"], (name, failure)
    assert failure["phase"] == "Segment" and failure["message"] and not teacher.shown  # the tree's Look Again says it


def test_segment_leaf_shows_the_box_of_a_good_segmentation():
    status, failure, teacher = _tick_segment(_table_frame(), _fixations([[0.55, 0.0, 0.09]] * 4))
    assert status == Status.SUCCESS and len(teacher.shown) == 1
    assert abs(teacher.shown[0].center[0] - 0.55) < 0.02
    assert abs(teacher.shown[0].extent[2] - 0.1) < 0.02


# Scenes of `gazeteach bench segmentation` (seed 0) with what they test; the floors are well below
# what they measure (0.88-0.95) so that only a real regression fails them.
@pytest.mark.parametrize(
    "index, what",
    [
        (2, "a separate mug among five objects"),
        (15, "a can touching a box, merged by DBSCAN, split by colour"),
        (25, "a ball touching another, split"),
        (0, "a can whose gaze lands on the taller mug in front of it"),
    ],
)
def test_known_sim_scenes(index, what):
    import numpy as np

    from gazeteach.geometry import aabb_iou, box_iou, mask_box
    from gazeteach.segmentation import segment_object
    from sim.scenes import build_scene, gaze_fixations

    cfg = SessionConfig()
    rng = np.random.default_rng([0, index])  # the benchmark's seed-0 stream for this scene
    world, target, _ = build_scene(rng, index)
    try:
        frame, seg, fixes = gaze_fixations(world, target, rng, cfg, index)
        gt_lo, gt_hi = world.object_aabb(target)
        gt_2d = mask_box(seg == world.objects[target].uid)
    finally:
        world.close()
    pts, rgb = frame.colored_cloud(stride=cfg.segment.cloud_stride)
    est = segment_object(pts, fixes, cfg.segment, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb)
    iou3d, iou2d = aabb_iou(est.aabb_min, est.aabb_max, gt_lo, gt_hi), box_iou(est.box2d, gt_2d)
    assert iou3d >= 0.7 and iou2d >= 0.6, (what, iou3d, iou2d)


@pytest.mark.parametrize(
    "method,gaze,box",
    [
        ("cloud", "TrackGaze", "Segment"),
        ("proposals", "TrackGazeOnImage", "ProposeBox"),
        ("gaze", "ObserveGaze", "GazeBox"),
    ],
)
def test_each_segment_method_builds_its_own_leaves(method, gaze, box):
    """One leaf per method, picked by the builder: no leaf branches on segment.method."""
    import dataclasses

    from trees.redetect import create_redetect_tree
    from trees.teach import create_teach_tree

    base = SessionConfig()
    cfg = dataclasses.replace(
        base,
        segment=dataclasses.replace(base.segment, method=method),
        tree=dataclasses.replace(base.tree, dialogue="iros23" if method == "gaze" else "hri23"),
    )
    kinds = {type(n).__name__ for n in create_teach_tree(cfg).iterate()}
    assert gaze in kinds and box in kinds
    others = {"TrackGaze", "TrackGazeOnImage", "ObserveGaze", "Segment", "ProposeBox", "GazeBox"} - {gaze, box}
    assert not (kinds & others), kinds & others
    assert gaze in {type(n).__name__ for n in create_redetect_tree(cfg).iterate()}
