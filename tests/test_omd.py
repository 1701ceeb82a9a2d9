"""OMD's ten classes (sim/omd.py): real sizes, flat ones lying flat, dark and glossy instances
that a depth camera fails on; and the gaze box that does not need the depth."""

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.geometry import aabb_iou, transform_points
from gazeteach.localisation.gazebox import gaze_box
from gazeteach.segmentation import SegmentationError, segment_object
from gazeteach.types import GazeBatch
from sim.objects import CLASS_SETS, FAMILIES, make_object
from sim.omd import FLAT
from sim.scenes import gaze_fixations
from sim.world import SimWorld, WorldConfig

OMD = "fork frisbee gamepad hole_puncher knife scissors shuttlecock stapler table_tennis_ball toothbrush".split()


def test_the_ten_classes_at_real_sizes_with_four_different_instances():
    assert sorted(CLASS_SETS["omd"]) == OMD and CLASS_SETS["simomd"] == tuple(FAMILIES)  # the old set stays
    for cls in OMD:
        models = [make_object(cls, i) for i in range(4)]
        sizes = [np.ptp(m.points, axis=0) for m in models]
        looks = {(tuple(np.round(s, 3)), tuple(np.round(m.colors[-1], 2))) for s, m in zip(sizes, models)}
        assert len(looks) == 4, cls  # each instance differs in shape or colour
        if cls in FLAT:
            assert all(s[2] <= 0.025 for s in sizes), (cls, sizes)  # lying flat
    assert np.allclose(np.ptp(make_object("table_tennis_ball", 0).points, axis=0), 0.04, atol=0.001)  # ITTF's 40 mm
    assert 0.25 <= np.ptp(make_object("frisbee", 1).points, axis=0)[0] <= 0.28
    knives = [make_object("knife", i) for i in range(4)]
    assert [k.specular for k in knives] == [True, False, True, False]  # stainless and plastic-handled
    dark = [make_object(c, 0).colors[0] for c in ("gamepad", "stapler", "hole_puncher")]
    assert all(np.mean(c[:3]) < 0.08 for c in dark)


def _scene(cls, inst, depth_model="exact"):
    w = SimWorld(WorldConfig(depth_model=depth_model))
    w.add_object("target", cls, inst, (0.55, 0.05), yaw=0.4)
    w.settle(0.5)
    return w


def _gaze_points(person, T_est, seconds=10.0):
    b = person.gaze(0.0, seconds)
    ok = b.valid & np.all(np.isfinite(b.direction), axis=1)
    return transform_points(T_est, GazeBatch.select(b, ok).hits())


def cfg_confirm_iou():
    from sim.person import PersonConfig

    return PersonConfig().confirm_iou


def _footprint_covered(est, lo, hi):
    """Share of the true box's footprint (x, y) inside the estimate's."""
    a = np.clip(np.minimum(est.aabb_max[:2], hi[:2]) - np.maximum(est.aabb_min[:2], lo[:2]), 0, None)
    return float(np.prod(a) / np.prod(hi[:2] - lo[:2]))


def _inside(est, world, name="target"):
    lo, hi = (np.asarray(v) for v in world.object_aabb(name))
    c = (lo + hi) / 2
    return bool(np.all(c >= est.aabb_min - 0.01) and np.all(c <= est.aabb_max + 0.01))


def test_a_flat_knife_fails_segmentation_honestly_and_the_gaze_box_finds_it():
    w = _scene("knife", 1)  # a 1.4 cm handle and a 2 mm blade, even with exact depth
    try:
        cfg = SessionConfig()
        frame, _, fixes, person, T_est = gaze_fixations(w, "target", np.random.default_rng(0), cfg, 0, True)
        pts, rgb = frame.colored_cloud(stride=cfg.segment.cloud_stride)
        lo, hi = (np.asarray(v) for v in w.object_aabb("target"))
        try:  # the blade lies inside the table plane's 5 mm band: at most the handle stands out
            est = segment_object(
                pts, fixes, cfg.segment, T_base_cam=frame.T_base_cam, intrinsics=frame.intrinsics, colors=rgb
            )
            iou = aabb_iou(est.aabb_min, est.aabb_max, lo, hi)
        except SegmentationError as e:
            assert str(e)  # a message the person is told
            iou = 0.0
        assert iou < cfg_confirm_iou()  # a box the person rejects (0.20 measured: the handle)
        box = gaze_box(_gaze_points(person, T_est), cfg.segment)
        assert _inside(box, w) and _footprint_covered(box, lo, hi) > 0.7
    finally:
        w.close()


def test_a_black_glossy_stapler_leaves_holes_in_the_depth_and_the_gaze_box_still_finds_it():
    w = _scene("stapler", 2, "d435")  # chrome arm, black base
    try:
        cfg = SessionConfig()
        frame, seg, _, person, T_est = gaze_fixations(w, "target", np.random.default_rng(1), cfg, 1, True)
        mask = seg == w.objects["target"].uid
        assert mask.sum() > 500 and (frame.depth[mask] > 0).mean() < 0.05  # no return on it
        table = (seg >= 0) & ~mask
        assert (frame.depth[table] > 0).mean() > 0.9  # the table around it is measured
        box = gaze_box(_gaze_points(person, T_est), cfg.segment)  # the headset's mesh is not the robot's depth
        assert _inside(box, w) and _footprint_covered(box, *(np.asarray(v) for v in w.object_aabb("target"))) > 0.7
    finally:
        w.close()
