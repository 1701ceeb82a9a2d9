"""The IROS'23 gaze-only box (gazeteach/localisation/gazebox.py) and the headset's scene hits it
is made from (sim/person/headset.py's spatial mesh)."""

import numpy as np
import pytest

from gazeteach.config import SegmentConfig
from gazeteach.localisation.gazebox import GazeBoxError, gaze_box


def test_median_and_three_iqr_on_known_points():
    rng = np.random.default_rng(0)
    # quartiles known exactly: each axis takes the values c - 2a, c - a, c + a, c + 2a equally often
    c, a = np.array([0.5, 0.1, 0.06]), np.array([0.02, 0.01, 0.015])
    steps = np.array([-2.0, -1.0, 1.0, 2.0])
    pts = c + np.stack([rng.permutation(np.repeat(steps, 25)) for _ in range(3)], axis=1) * a
    est = gaze_box(pts, SegmentConfig())
    iqr = np.percentile(pts, 75, axis=0) - np.percentile(pts, 25, axis=0)
    assert np.allclose(est.center[:2], np.median(pts, axis=0)[:2]) and np.allclose(est.center[:2], c[:2])
    assert np.allclose(est.extent[:2], 3 * iqr[:2])
    # it stands on the table top (z = 0) and reaches 1.5 IQR above the median
    assert est.aabb_min[2] == 0.0 and np.isclose(est.aabb_max[2], c[2] + 1.5 * iqr[2])
    assert np.allclose(est.object_extent[:2], 2 * iqr[:2])  # the object's own size: 2 x IQR
    assert est.source == "gaze" and est.votes == 100 and est.table_z == 0.0


def test_glances_off_the_table_are_dropped_and_the_box_stands_on_the_table():
    rng = np.random.default_rng(1)
    on = np.array([0.5, 0.0, 0.01]) + rng.normal(0, [0.02, 0.02, 0.005], (200, 3))  # a flat knife's hits
    off = np.concatenate([rng.uniform([1.3, -1, 0], [2, 1, 1], (40, 3)), rng.uniform(-1, 1, (20, 3)) - [0, 0, 1]])
    nan = np.full((30, 3), np.nan)  # samples whose ray met nothing
    est = gaze_box(np.concatenate([on, off, nan]), SegmentConfig())
    assert est.votes == 200
    assert est.aabb_min[2] == 0.0  # not under the table top
    assert est.extent[2] >= SegmentConfig().gaze_box.min_extent_m
    assert np.allclose(est.center[:2], [0.5, 0.0], atol=0.01)


def test_a_frisbee_covered_evenly_gets_its_own_size_and_an_arc_the_arm_can_circle():
    from gazeteach.arc import arc_radius
    from gazeteach.config import ArcConfig

    rng = np.random.default_rng(4)
    r, a = 0.135 * np.sqrt(rng.uniform(0, 1, 2000)), rng.uniform(0, 2 * np.pi, 2000)  # even over a 27 cm disc
    pts = np.column_stack([0.45 + r * np.cos(a), r * np.sin(a), rng.uniform(0.0, 0.03, 2000)])
    est = gaze_box(pts, SegmentConfig())
    # a disc's quartiles along a diameter D lie at +-0.202 D (the semicircle law): 3 x IQR = 1.21 D
    assert np.allclose(est.extent[:2], 3 * 0.404 * 0.27, rtol=0.06)
    own = est.object_extent  # 2 x IQR = 0.81 D, the object's size up to its shape
    assert np.allclose(own[:2], 2 * 0.404 * 0.27, rtol=0.06) and 0.02 < own[2] < 0.04
    assert est.aabb_min[2] == 0.0 and np.all(est.aabb_min[:2] < 0.45 - own[:2] / 2)
    # the arc circles the shown box, as the seed's, but no wider than the cap: 1.5 x the box's 0.47 m
    # diagonal would be 0.71 m; the cap holds it at radius_max_m, and leaves a small object's arc alone
    wide = ArcConfig(radius_max_m=0.0)
    assert arc_radius(est.extent, wide) > 0.7 and arc_radius(est.extent, ArcConfig()) == ArcConfig().radius_max_m
    assert arc_radius(np.array([0.1, 0.05, 0.03]), ArcConfig()) == arc_radius(np.array([0.1, 0.05, 0.03]), wide)


def test_too_few_points_and_too_large_a_box_ask_to_look_again():
    cfg = SegmentConfig()
    with pytest.raises(GazeBoxError, match="look at the object again") as e:
        gaze_box(np.full((100, 3), np.nan), cfg, samples=100)
    assert e.value.reason == "few_gaze_points" and "only 0 of 100" in str(e.value)
    with pytest.raises(GazeBoxError) as e:
        gaze_box(np.zeros((0, 3)), cfg)
    assert e.value.reason == "few_gaze_points"
    rng = np.random.default_rng(2)
    spread = np.column_stack([rng.uniform(0.3, 0.9, 300), rng.uniform(-0.4, 0.4, 300), rng.uniform(0, 0.05, 300)])
    with pytest.raises(GazeBoxError, match="more than one object the arm can circle") as e:
        gaze_box(spread, cfg)
    assert e.value.reason == "box_too_large"


def test_the_box_outline_in_the_body_camera():
    from gazeteach.geometry import look_at
    from sim.world import CameraSpec

    spec = CameraSpec(640, 480, 50.0, 0.1, 3.0)
    T = look_at(np.array([-0.12, 0.0, 1.0]), np.array([0.62, 0.0, 0.0]))
    rng = np.random.default_rng(3)
    pts = np.array([0.6, 0.0, 0.04]) + rng.normal(0, 0.02, (200, 3))
    est = gaze_box(pts, SegmentConfig(), T_base_cam=T, intrinsics=spec.intrinsics)
    x0, y0, x1, y1 = est.box2d
    assert 0 <= x0 < 320 < x1 <= 640 and 0 <= y0 < y1 <= 480
